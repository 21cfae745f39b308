/* raster.h: the scan converter shared by the MDI and the camera pass.
 *
 * A triangle is moved into view space, clipped against the near plane, projected to pixel
 * coordinates and every pixel centre inside it (edges inclusive, so no pixel on a shared edge is
 * lost) is visited with its depth. Depth is interpolated exactly: -z is linear in screen space
 * for a parallel view, 1/w for a perspective one. Defined here, always inlined: each pass's
 * visitor (a static function of its own file) is then inlined into the pixel loop, not called
 * through a pointer (the camera pass 10-15 % faster, the MDI passes 7 %). */
#ifndef MDI_RASTER_H
#define MDI_RASTER_H

#include <math.h>
#include <string.h>

#include "internal.h"

/* A triangle set up for scanning: what a visitor may ask of it. */
typedef struct raster_tri {
    int perspective, euclidean;
    double x_left, y_top, pixel_x, pixel_y;
    int64_t width, height;
    int64_t x0, y0; /* the view's pixel of the scanned window's first column and row: pixels
                       x0 .. x0 + width - 1, y0 .. y0 + height - 1 are visited (0, 0: the view) */
    int64_t index;  /* the triangle's index in the input array */
    struct {
        double a, b, c;
    } q; /* the interpolant's plane over pixel coordinates (-z, or 1/w) */
} raster_tri;

/* Called for every pixel centre (i + 0.5, j + 0.5) inside the triangle with its depth there
 * (i, j in the view's pixels: the window's pixel is (i - t->x0, j - t->y0)). */
typedef void (*raster_visit)(void *ctx, const raster_tri *t, int64_t i, int64_t j, double depth);

/* Clip a view-space polygon against w = -z >= near (Sutherland-Hodgman, one plane). */
static inline int clip_near(const double in[][3], int n, double near, double out[][3]) {
    int m = 0;
    for (int i = 0; i < n; ++i) {
        const double *a = in[i], *b = in[(i + 1) % n];
        double da = -a[2] - near, db = -b[2] - near;
        if (da >= 0) {
            memcpy(out[m++], a, sizeof(double) * 3);
        }
        if ((da >= 0) != (db >= 0)) {
            double t = da / (da - db);
            for (int c = 0; c < 3; ++c) out[m][c] = a[c] + t * (b[c] - a[c]);
            ++m;
        }
    }
    return m;
}

/* Plane of an attribute over pixel coordinates: attr(px, py) = a*px + b*py + c. */
typedef struct plane2 {
    double a, b, c;
} plane2;

static inline plane2 attr_plane(const double X[3], const double Y[3], const double q[3],
                                double area) {
    plane2 p;
    p.a = ((q[1] - q[0]) * (Y[2] - Y[0]) - (q[2] - q[0]) * (Y[1] - Y[0])) / area;
    p.b = ((q[2] - q[0]) * (X[1] - X[0]) - (q[1] - q[0]) * (X[2] - X[0])) / area;
    p.c = q[0] - p.a * X[0] - p.b * Y[0];
    return p;
}

/* Depth at pixel coordinates from the interpolated quantity (see raster_setup). */
static inline double depth_at(const raster_tri *t, double px, double py) {
    double q = t->q.a * px + t->q.b * py + t->q.c;
    if (!t->perspective) return q;
    double w = 1.0 / q; /* q = 1/w */
    if (!t->euclidean) return w;
    double sx = t->x_left + px * t->pixel_x, sy = t->y_top - py * t->pixel_y;
    return w * sqrt(1.0 + sx * sx + sy * sy);
}

/* Is pixel centre (px, py) on the inner side of (or on) all three edges, no edge function
 * e_k = A_k px + B_k py + C_k below 0? */
static inline int edges_inside(const double A[3], const double B[3], const double C[3], double px,
                               double py) {
    return !(A[0] * px + B[0] * py + C[0] < 0) && !(A[1] * px + B[1] * py + C[1] < 0) &&
           !(A[2] * px + B[2] * py + C[2] < 0);
}

/* Scan one projected triangle (pixel coordinates X, Y; interpolant q per vertex). */
MDI_ALWAYS_INLINE static inline void scan(raster_tri *t, const double X[3], const double Y[3],
                                          const double q[3], raster_visit visit, void *ctx) {
    double area = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0]);
    if (!(fabs(area) > 1e-14)) return; /* edge-on or degenerate: covers no pixel centre */
    double xmin = mdi_min(X[0], mdi_min(X[1], X[2])), xmax = mdi_max(X[0], mdi_max(X[1], X[2]));
    double ymin = mdi_min(Y[0], mdi_min(Y[1], Y[2])), ymax = mdi_max(Y[0], mdi_max(Y[1], Y[2]));
    if (!(xmin == xmin && xmax == xmax && ymin == ymin && ymax == ymax)) return; /* NaN */
    int64_t i0 = -mdi_ifloor(0.5 - xmin), i1 = mdi_ifloor(xmax - 0.5);
    int64_t j0 = -mdi_ifloor(0.5 - ymin), j1 = mdi_ifloor(ymax - 0.5);
    if (i0 < t->x0) i0 = t->x0;
    if (j0 < t->y0) j0 = t->y0;
    if (i1 >= t->x0 + t->width) i1 = t->x0 + t->width - 1;
    if (j1 >= t->y0 + t->height) j1 = t->y0 + t->height - 1;
    if (i0 > i1 || j0 > j1) return;
    plane2 pl = attr_plane(X, Y, q, area);
    t->q.a = pl.a;
    t->q.b = pl.b;
    t->q.c = pl.c;
    double s = area > 0 ? 1.0 : -1.0;
    /* Edge functions e_k(px, py) = A_k px + B_k py + C_k, >= 0 inside (after the sign flip). */
    double A[3], B[3], C[3];
    for (int k = 0; k < 3; ++k) {
        int a = (k + 1) % 3, b = (k + 2) % 3;
        A[k] = s * (Y[a] - Y[b]);
        B[k] = s * (X[b] - X[a]);
        C[k] = s * (X[a] * Y[b] - X[b] * Y[a]);
    }
    for (int64_t j = j0; j <= j1; ++j) {
        double py = (double)j + 0.5;
        /* The span of this row inside all three half-planes, solved per edge. */
        double lo = (double)i0 + 0.5, hi = (double)i1 + 0.5;
        int empty = 0;
        for (int k = 0; k < 3 && !empty; ++k) {
            double r = B[k] * py + C[k];
            if (A[k] > 0) {
                double x = -r / A[k];
                if (x > lo) lo = x;
            } else if (A[k] < 0) {
                double x = -r / A[k];
                if (x < hi) hi = x;
            } else if (r < 0) {
                empty = 1;
            }
        }
        if (empty || lo > hi) continue;
        int64_t a = -mdi_ifloor(0.5 - lo), b = mdi_ifloor(hi - 0.5);
        if (a < i0) a = i0;
        if (b > i1) b = i1;
        /* The solved span can round past an edge by an ulp: its ends are re-tested exactly.
         * Along a row each edge function, as evaluated (a product, then two sums, each rounded
         * monotonically), never decreases in px where A > 0 and never increases where A < 0,
         * so the pixels that pass all three tests are one run: pixels inside two that pass
         * pass too, and only the ends need the test. */
        while (a <= b && !edges_inside(A, B, C, (double)a + 0.5, py)) ++a;
        while (b > a && !edges_inside(A, B, C, (double)b + 0.5, py)) --b;
        for (int64_t i = a; i <= b; ++i) visit(ctx, t, i, j, depth_at(t, (double)i + 0.5, py));
    }
}

/* Transform, clip against the view's near plane, project and scan one triangle (9 floats) over
 * the view's pixels x0 .. x0 + width - 1, y0 .. y0 + height - 1 (a window of the view's pixel
 * grid, whose samples are placed and tested exactly as the whole grid's). Depth is Euclidean for
 * perspective views when `euclidean`, else -z. */
MDI_ALWAYS_INLINE static inline void raster_triangle(const mdi_view *view, int64_t x0, int64_t y0,
                                                     const float *tri, int euclidean,
                                                     int64_t tri_index, raster_visit visit,
                                                     void *ctx) {
    double v[3][3], poly[4][3];
    for (int k = 0; k < 3; ++k) {
        double p[3] = {tri[k * 3 + 0], tri[k * 3 + 1], tri[k * 3 + 2]};
        mdi_xform_point(view->world_to_view, p, v[k]);
    }
    int n = clip_near((const double (*)[3])v, 3, view->near_clip, poly);
    if (n < 3) return;
    raster_tri t;
    t.perspective = (int)view->perspective;
    t.euclidean = euclidean;
    t.x_left = view->x_left;
    t.y_top = view->y_top;
    t.pixel_x = view->pixel_x;
    t.pixel_y = view->pixel_y;
    t.width = view->width;
    t.height = view->height;
    t.x0 = x0;
    t.y0 = y0;
    t.index = tri_index;
    double X[4], Y[4], Q[4];
    for (int k = 0; k < n; ++k) {
        double px = 0, py = 0, d = 0; /* d unused: depths come from the interpolant Q */
        mdi_project(view, poly[k], 0, &px, &py, &d); /* clipped: in front */
        X[k] = px;
        Y[k] = py;
        Q[k] = view->perspective ? 1.0 / (-poly[k][2]) : -poly[k][2];
    }
    for (int k = 1; k + 1 < n; ++k) {
        double x3[3] = {X[0], X[k], X[k + 1]}, y3[3] = {Y[0], Y[k], Y[k + 1]};
        double q3[3] = {Q[0], Q[k], Q[k + 1]};
        scan(&t, x3, y3, q3, visit, ctx);
    }
}

#endif /* MDI_RASTER_H */
