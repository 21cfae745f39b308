/* weights.c: filter weights, the light's shape seen as a filter over the n x n samples (§3.3).
 * Each weight is the area of its cell inside the shape, measured on a 16 x 16 grid per cell, so
 * a disk's rim gets partial weights instead of a staircase. */
#include <math.h>

#include "internal.h"

#define CELL_GRID 16

/* Is (s, t) in [-1, 1]^2 inside the filter shape for n samples per axis? */
static int inside(mdi_filter f, int n, double s, double t) {
    switch (f) {
        case MDI_FILTER_DISK:
            return s * s + t * t <= 1.0;
        case MDI_FILTER_BOX:
            return 1;
        case MDI_FILTER_CORNERS: {
            /* The paper's 8 x 8 filter with 3 x 3 corners: corner squares 3/8 of the side. */
            double c = 1.0 - 2.0 * 3.0 / 8.0;
            return fabs(s) >= c && fabs(t) >= c;
        }
        case MDI_FILTER_LINE:
            return fabs(t) <= 1.0 / n; /* one cell-high row through the centre */
    }
    return 0;
}

mdi_status mdi_filter_weights(mdi_filter filter, int n, float *weights) {
    if (n < 1 || !weights || filter < MDI_FILTER_DISK || filter > MDI_FILTER_LINE)
        return MDI_ERR_ARGUMENT;
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
            int hits = 0;
            for (int b = 0; b < CELL_GRID; ++b)
                for (int a = 0; a < CELL_GRID; ++a) {
                    double u = (i + (a + 0.5) / CELL_GRID) / n, v = (j + (b + 0.5) / CELL_GRID) / n;
                    hits += inside(filter, n, 2 * u - 1, 2 * v - 1);
                }
            weights[j * n + i] = (float)hits / (CELL_GRID * CELL_GRID);
        }
    return MDI_OK;
}
