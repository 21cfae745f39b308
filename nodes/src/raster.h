/* raster.h: the scan converter shared by the MDI and the camera pass. */
#ifndef MDI_RASTER_H
#define MDI_RASTER_H

#include "internal.h"

/* A triangle set up for scanning: what a visitor may ask of it. */
typedef struct raster_tri {
    int perspective, euclidean;
    double x_left, y_top, pixel_x, pixel_y;
    int64_t width, height;
    int64_t index; /* the triangle's index in the input array */
    struct {
        double a, b, c;
    } q; /* the interpolant's plane over pixel coordinates (-z, or 1/w) */
} raster_tri;

/* Called for every pixel centre (i + 0.5, j + 0.5) inside the triangle with its depth there. */
typedef void (*raster_visit)(void *ctx, const raster_tri *t, int64_t i, int64_t j, double depth);

/* Transform, clip against the view's near plane, project and scan one triangle (9 floats).
 * Depth is Euclidean for perspective views when `euclidean`, else -z. */
void raster_triangle(const mdi_view *view, const float *tri, int euclidean, int64_t tri_index,
                     raster_visit visit, void *ctx);

#endif /* MDI_RASTER_H */
