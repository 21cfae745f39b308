/* weights.c: filter weights, the light's shape seen as a filter over the n x n samples (§3.3).
 * Each weight is the area of its cell inside the shape, measured on a 16 x 16 grid per cell, so
 * a disk's rim gets partial weights instead of a staircase. */
#include <math.h>
#include <string.h>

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

/* The length of [a0, a1) inside [b0, b1). */
static double overlap(double a0, double a1, double b0, double b1) {
    return mdi_max(mdi_min(a1, b1) - mdi_max(a0, b0), 0.0);
}

mdi_status mdi_filter_weights_resample(const float *weights, int n, int m, float *out) {
    if (!weights || !out || m < 1 || m > n) return MDI_ERR_ARGUMENT;
    if (m == n) {
        memcpy(out, weights, (size_t)n * (size_t)n * sizeof *out);
        return MDI_OK;
    }
    for (int j = 0; j < m; ++j)
        for (int i = 0; i < m; ++i) {
            /* fine cells [a/n, (a+1)/n) against the coarse cell [i/m, (i+1)/m), in units of one
             * fine cell: [a, a+1) against [i n/m, (i+1) n/m) */
            double x0 = (double)i * n / m, x1 = (double)(i + 1) * n / m;
            double y0 = (double)j * n / m, y1 = (double)(j + 1) * n / m;
            double sum = 0.0;
            for (int b = (int)floor(y0); b < n && b < y1; ++b) {
                double oy = overlap(b, b + 1.0, y0, y1);
                for (int a = (int)floor(x0); a < n && a < x1; ++a)
                    sum += (double)weights[b * n + a] * overlap(a, a + 1.0, x0, x1) * oy;
            }
            out[j * m + i] = (float)(sum / ((x1 - x0) * (y1 - y0)));
        }
    return MDI_OK;
}
