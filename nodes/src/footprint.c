/* footprint.c: a camera pixel's surface point and area moved into the light's MDI (the paper's
 * "transformed pixel": its axes, on which the node samples, and its bounding box, which its
 * filters hold), and the filter growth per blocker image. */
#include <math.h>

#include "internal.h"

/* The footprint batches are built twice on x86-64: for AVX2 (four lanes a vector instead of two)
 * and for the build's baseline, the one picked at run time where the CPU has AVX2. The lanes'
 * arithmetic is the same either way (no FMA: contraction is off), so are the results (a C test
 * compares the two). */
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
#define FOOTPRINT_AVX2 1
#else
#define FOOTPRINT_AVX2 0
#endif

static int footprint_simd = 1; /* the AVX2 build where the CPU has it (mdi_footprint_simd) */

/* Longest a footprint corner may reach from its point, in world-space pixel widths: a surface
 * seen edge-on by the camera would otherwise stretch its footprint without bound. */
#define MAX_CORNER_REACH 4.0

/* A view-space point (q0, q1, q2) on the image plane of a perspective (lp) or parallel view,
 * before the window and the pixel size, in (x, y); returns 0 when it is behind a perspective
 * view (x and y are then meaningless). Branch-free, so that the batches' loops over it
 * vectorise. Written once for double (image_plane) and float (image_plane_f, the corners). */
#define IMAGE_PLANE(name, T, SUFFIX)                                                 \
    MDI_ALWAYS_INLINE static inline int name(int lp, T q0, T q1, T q2, T *x, T *y) { \
        T w = -q2;                                                                   \
        int front = !(lp & (w <= 1e-12##SUFFIX));                                    \
        T inv = 1.0##SUFFIX / (lp & front ? w : 1.0##SUFFIX);                        \
        *x = lp ? q0 * inv : q0;                                                     \
        *y = lp ? q1 * inv : q1;                                                     \
        return front;                                                                \
    }
IMAGE_PLANE(image_plane, double, )
IMAGE_PLANE(image_plane_f, float, f)

int mdi_footprint_begin(mdi_footprint_ctx *f, const mdi_view *camera, const mdi_view *light) {
    double c2w[16];
    if (!mdi_invert4(camera->world_to_view, c2w)) return 0;
    f->camera = camera;
    f->light = light;
    const double hx[3] = {0.5 * camera->pixel_x, 0.0, 0.0},
                 hy[3] = {0.0, 0.5 * camera->pixel_y, 0.0};
    const double zero[3] = {0.0, 0.0, 0.0}, minus_z[3] = {0.0, 0.0, -1.0};
    mdi_xform_dir(c2w, hx, f->half_x);
    mdi_xform_dir(c2w, hy, f->half_y);
    mdi_xform_point(c2w, zero, f->eye);
    mdi_xform_dir(c2w, minus_z, f->axis);
    mdi_xform_dir(light->world_to_view, f->half_x, f->half_x_l);
    mdi_xform_dir(light->world_to_view, f->half_y, f->half_y_l);
    mdi_xform_point(light->world_to_view, f->eye, f->eye_l);
    mdi_xform_dir(light->world_to_view, f->axis, f->axis_l);
    return 1;
}

/* Receivers are made in batches of this many: each step of the footprint runs over the whole
 * batch, so the divisions and square roots of different receivers overlap (one receiver's are a
 * chain) and pair up in SIMD lanes. The arithmetic is the same, operation for operation, as one
 * receiver at a time: the results do not depend on the batching. */
#define FOOTPRINT_LANES 16

/* The batch's working values, one array per quantity. */
typedef struct footprint_lanes {
    double p[3][FOOTPRINT_LANES], n[3][FOOTPRINT_LANES], pl[3][FOOTPRINT_LANES];
    double nl[3][FOOTPRINT_LANES], rx[FOOTPRINT_LANES], ry[FOOTPRINT_LANES];
    double cd[FOOTPRINT_LANES], pc2[FOOTPRINT_LANES], sx[FOOTPRINT_LANES], sy[FOOTPRINT_LANES];
    /* the half axes on the image plane (view units) */
    double ux[FOOTPRINT_LANES], uy[FOOTPRINT_LANES], vx[FOOTPRINT_LANES], vy[FOOTPRINT_LANES];
} footprint_lanes;

/* The footprint on the MDI's image plane (view units): the camera pixel's four corner rays met
 * with the fragment's tangent plane (each corner at most `reach` from p, world units), projected
 * into the light; their offsets from the fragment's own projection (rx, ry) give the transformed
 * pixel's mean half axes L->u, L->v, whose parallelogram's box is L->sx, L->sy (the paper
 * samples the box: a pixel seen turned in the MDI blurs a shadow's edges over its diagonal,
 * and a venetian blind's slats under a sun by twice the truth's error at 30-45 degrees). The pixel
 * centre's ray, relative to p, has origin bo and direction bd (world, and _l in the light's space);
 * a corner adds a h_x + b h_y (a, b = +-1, half a camera pixel) to the direction of a perspective
 * camera's ray, to the origin of an orthographic one's (so). Each step runs over all lanes without
 * branches (so and lp, a perspective light, are constants of each copy), so that it compiles to
 * SIMD. The corners are met in single precision: they set only the half sizes of a box (within 5e-4
 * of its size; the receiver's own place, depth and plane keep double precision), and float
 * lanes are twice as many a vector (the footprints had been a third of the node on the tree;
 * they are 20-25 % faster). The vectors from p are formed in double first (the eye less p, both
 * far from the origin), then rounded. */
MDI_ALWAYS_INLINE static inline void corner_spread_v(const mdi_footprint_ctx *f, footprint_lanes *L,
                                                     const int so, const int lp) {
    const mdi_view *camera = f->camera;
    const double pix = MAX_CORNER_REACH * mdi_max(camera->pixel_x, camera->pixel_y);
    enum { N = FOOTPRINT_LANES };
    float h_x[3], h_y[3], h_x_l[3], h_y_l[3];
    for (int c = 0; c < 3; ++c) {
        h_x[c] = (float)f->half_x[c];
        h_y[c] = (float)f->half_y[c];
        h_x_l[c] = (float)f->half_x_l[c];
        h_y_l[c] = (float)f->half_y_l[c];
    }
    float bo[3][N], bd[3][N], bo_l[3][N], bd_l[3][N], pl[3][N], reach2[N], reach[N];
    float bo_n[N], bd_n[N], hx_n[N], hy_n[N], rx[N], ry[N];
    float ux[N], uy[N], vx[N], vy[N], behind[N];
    for (int i = 0; i < N; ++i) {
        double cd = L->cd[i];
        double rc = so ? pix : pix * cd;
        reach[i] = (float)rc;
        reach2[i] = (float)(rc * rc);
        double inv_w = 1.0 / (so | (cd > 1e-12) ? cd : 1.0);
        float n[3];
        for (int c = 0; c < 3; ++c) {
            /* perspective: from the eye, d = (p - eye) / w; parallel: from the camera's plane
             * z = 0, pc[2] behind p */
            bo[c][i] = (float)(so ? L->pc2[i] * f->axis[c] : f->eye[c] - L->p[c][i]);
            bd[c][i] = (float)(so ? f->axis[c] : (L->p[c][i] - f->eye[c]) * inv_w);
            bo_l[c][i] = (float)(so ? L->pc2[i] * f->axis_l[c] : f->eye_l[c] - L->pl[c][i]);
            bd_l[c][i] = (float)(so ? f->axis_l[c] : (L->pl[c][i] - f->eye_l[c]) * inv_w);
            pl[c][i] = (float)L->pl[c][i];
            n[c] = (float)L->n[c][i];
        }
        rx[i] = (float)L->rx[i];
        ry[i] = (float)L->ry[i];
        bo_n[i] = bo[0][i] * n[0] + bo[1][i] * n[1] + bo[2][i] * n[2];
        bd_n[i] = bd[0][i] * n[0] + bd[1][i] * n[1] + bd[2][i] * n[2];
        hx_n[i] = h_x[0] * n[0] + h_x[1] * n[1] + h_x[2] * n[2];
        hy_n[i] = h_y[0] * n[0] + h_y[1] * n[1] + h_y[2] * n[2];
        ux[i] = uy[i] = vx[i] = vy[i] = behind[i] = 0.0f;
    }
    for (int k = 0; k < 4; ++k) {
        /* Pixel x grows with +x; pixel y grows downward, toward -y. */
        const float a = (k & 1) ? 1.0f : -1.0f, b = (k & 2) ? -1.0f : 1.0f;
        float hx[3], hy[3], hx_l[3], hy_l[3];
        for (int c = 0; c < 3; ++c) {
            hx[c] = a * h_x[c];
            hy[c] = b * h_y[c];
            hx_l[c] = a * h_x_l[c];
            hy_l[c] = b * h_y_l[c];
        }
        for (int i = 0; i < N; ++i) {
            float on = so ? bo_n[i] + a * hx_n[i] + b * hy_n[i] : bo_n[i];
            float dn = so ? bd_n[i] : bd_n[i] + a * hx_n[i] + b * hy_n[i];
            int along = !(fabsf(dn) >= (float)MDI_PARALLEL_EPS); /* the ray runs along the plane */
            float t = -on / (along ? 1.0f : dn);
            int ok = !along & (t > 0); /* else the plane is behind the camera there */
            float e0, e1, e2, q0, q1, q2, el[3];
            {
                float o[3], d[3];
                for (int c = 0; c < 3; ++c) {
                    o[c] = so ? bo[c][i] + hx[c] + hy[c] : bo[c][i];
                    d[c] = so ? bd[c][i] : bd[c][i] + hx[c] + hy[c];
                    float o_l = so ? bo_l[c][i] + hx_l[c] + hy_l[c] : bo_l[c][i];
                    float d_l = so ? bd_l[c][i] : bd_l[c][i] + hx_l[c] + hy_l[c];
                    el[c] = o_l + t * d_l;
                }
                e0 = o[0] + t * d[0];
                e1 = o[1] + t * d[1];
                e2 = o[2] + t * d[2];
            }
            float len2 = e0 * e0 + e1 * e1 + e2 * e2;
            int grazing = ok & (len2 > reach2[i]); /* pulled back to the reach */
            float s = reach[i] / sqrtf(grazing ? len2 : 1.0f);
            q0 = pl[0][i] + (grazing ? el[0] * s : el[0]);
            q1 = pl[1][i] + (grazing ? el[1] * s : el[1]);
            q2 = pl[2][i] + (grazing ? el[2] * s : el[2]);
            float qx, qy; /* its image-plane point; 1e30 behind a perspective light */
            int front = image_plane_f(lp, q0, q1, q2, &qx, &qy);
            qx = front ? qx : 1e30f;
            qy = front ? qy : 1e30f;
            /* The corner (a, b) is +-u +-v: u = sum a e / 4, v = sum b e / 4 over the corners
             * that met the plane (exact for a parallelogram; a perspective quad's mean half
             * axes). One behind a perspective light makes the box unbounded. */
            float ex = qx - rx[i], ey = qy - ry[i];
            int good = ok & front & (fabsf(ex) < 1e30f) & (fabsf(ey) < 1e30f); /* not NaN */
            ex = good ? ex : 0.0f;
            ey = good ? ey : 0.0f;
            ux[i] += 0.25f * a * ex;
            uy[i] += 0.25f * a * ey;
            vx[i] += 0.25f * b * ex;
            vy[i] += 0.25f * b * ey;
            behind[i] = ok & !front ? 1.0f : behind[i];
        }
    }
    for (int i = 0; i < N; ++i) {
        int seen = so | (L->cd[i] > 1e-12);
        double far = behind[i] > 0 ? 1e30 : 0.0;
        L->sx[i] = seen ? mdi_max(far, fabs((double)ux[i]) + fabs((double)vx[i])) : 0.0;
        L->sy[i] = seen ? mdi_max(far, fabs((double)uy[i]) + fabs((double)vy[i])) : 0.0;
        L->ux[i] = seen ? ux[i] : 0.0f;
        L->uy[i] = seen ? uy[i] : 0.0f;
        L->vx[i] = seen ? vx[i] : 0.0f;
        L->vy[i] = seen ? vy[i] : 0.0f;
    }
}

/* Depth of the receiver's tangent plane (through pl, normal nl) along the MDI ray through
 * (px, py) of a perspective (lp) or parallel light; NaN where the ray runs along it. The same
 * arithmetic as mdi_pixel_ray and mdi_ray_plane. */
MDI_ALWAYS_INLINE static inline double plane_depth(const mdi_view *light, const int lp,
                                                   const double pl[3], const double nl[3],
                                                   double px, double py) {
    double sx = light->x_left + px * light->pixel_x, sy = light->y_top - py * light->pixel_y;
    double o[3] = {lp ? 0.0 : sx, lp ? 0.0 : sy, 0.0};
    double d[3] = {lp ? sx : 0.0, lp ? sy : 0.0, -1.0};
    double den = d[0] * nl[0] + d[1] * nl[1] + d[2] * nl[2];
    int along = fabs(den) < MDI_PARALLEL_EPS;
    double t = ((pl[0] - o[0]) * nl[0] + (pl[1] - o[1]) * nl[1] + (pl[2] - o[2]) * nl[2]) /
               (along ? 1.0 : den);
    double q0 = o[0] + t * d[0], q1 = o[1] + t * d[1], q2 = o[2] + t * d[2];
    double depth = lp ? sqrt(q0 * q0 + q1 * q1 + q2 * q2) : -q2;
    return along ? NAN : depth;
}

/* Receiver r's half axes in MDI pixels (rows down) from lane i (ix, iy: 1 / the pixel size):
 * su along the axis that moves x the more, ux, vy >= 0 (samples with su < 0 lie left of the
 * centre but for |vx|: the node's quadrants), widened to the box (its 0.5 minimum):
 * fx = ux + |vx|, fy = |uy| + vy. An unbounded box (a corner behind the light) keeps its own. */
static inline void footprint_axes(const footprint_lanes *L, int i, double ix, double iy,
                                  mdi_receiver *r) {
    /* Selects, not branches: a leaf's axes turn every way. */
    int bounded = L->sx[i] < 1e29 && L->sy[i] < 1e29;
    double ax = bounded ? L->ux[i] * ix : 0.0, ay = bounded ? -L->uy[i] * iy : 0.0;
    double bx = bounded ? L->vx[i] * ix : 0.0, by = bounded ? -L->vy[i] * iy : 0.0;
    int swap = fabs(ax) < fabs(bx);
    double ux = swap ? bx : ax, uy = swap ? by : ay, vx = swap ? ax : bx, vy = swap ? ay : by;
    uy = ux < 0 ? -uy : uy;
    vx = vy < 0 ? -vx : vx;
    r->ux = mdi_max(r->fx - fabs(vx), 0.0); /* >= 0 through the rounding of 1 / pixel too */
    r->uy = uy;
    r->vx = vx;
    r->vy = mdi_max(r->fy - fabs(uy), 0.0);
}

/* Receivers for the fragments frag[0 .. n) of pos and nrm (3 floats each), n <= the batch, for
 * an orthographic camera or not (so) and a perspective light or not (lp). */
MDI_ALWAYS_INLINE static inline void footprint_batch_v(const mdi_footprint_ctx *f, const float *pos,
                                                       const float *nrm, const int64_t *frag, int n,
                                                       mdi_receiver *out, const int so,
                                                       const int lp) {
    const mdi_view *light = f->light;
    const double *lm = light->world_to_view, *cm = f->camera->world_to_view;
    const double x_left = light->x_left, y_top = light->y_top;
    const double pixel_x = light->pixel_x, pixel_y = light->pixel_y;
    const double inv_px = 1.0 / pixel_x, inv_py = 1.0 / pixel_y;
    enum { N = FOOTPRINT_LANES };
    footprint_lanes L;
    for (int i = 0; i < N; ++i) { /* spare lanes repeat the first fragment */
        int64_t g = frag[i < n ? i : 0];
        for (int c = 0; c < 3; ++c) {
            L.p[c][i] = pos[3 * g + c];
            L.n[c][i] = nrm[3 * g + c];
        }
    }
    double x[N], y[N], z[N], dist[N];
    for (int i = 0; i < N; ++i) {
        double p0 = L.p[0][i], p1 = L.p[1][i], p2 = L.p[2][i];
        double n0 = L.n[0][i], n1 = L.n[1][i], n2 = L.n[2][i];
        for (int c = 0; c < 3; ++c) { /* mdi_xform_point and mdi_xform_dir, lane by lane */
            L.pl[c][i] = p0 * lm[c] + p1 * lm[4 + c] + p2 * lm[8 + c] + lm[12 + c];
            L.nl[c][i] = n0 * lm[c] + n1 * lm[4 + c] + n2 * lm[8 + c];
        }
        /* The world size of a camera pixel at the point: only its depth in the camera. */
        L.pc2[i] = p0 * cm[2] + p1 * cm[6] + p2 * cm[10] + cm[14];
        L.cd[i] = -L.pc2[i];
        /* The point in the MDI: its image-plane point (rx, ry) serves the corners too. */
        double pl0 = L.pl[0][i], pl1 = L.pl[1][i], pl2 = L.pl[2][i];
        dist[i] = sqrt(pl0 * pl0 + pl1 * pl1 + pl2 * pl2);
        double rx, ry;
        int front = image_plane(lp, pl0, pl1, pl2, &rx, &ry);
        x[i] = front ? (rx - x_left) / pixel_x : -1e30;
        y[i] = front ? (y_top - ry) / pixel_y : -1e30;
        z[i] = !front ? 0.0 : lp ? dist[i] : -pl2;
        L.rx[i] = front ? rx : 0.0; /* behind the light */
        L.ry[i] = front ? ry : 0.0;
    }
    corner_spread_v(f, &L, so, lp);
    double fx[N], fy[N], nx[N], ny[N], nz[N], gx[N], gy[N];
    for (int i = 0; i < N; ++i) {
        fx[i] = mdi_max(0.5, L.sx[i] / pixel_x);
        fy[i] = mdi_max(0.5, L.sy[i] / pixel_y);
        /* Receiver-plane depth gradient per MDI pixel, for the self-shadow z-test. */
        double nl[3] = {L.nl[0][i], L.nl[1][i], L.nl[2][i]};
        double pl[3] = {L.pl[0][i], L.pl[1][i], L.pl[2][i]};
        double nlen = sqrt(nl[0] * nl[0] + nl[1] * nl[1] + nl[2] * nl[2]);
        double inv_len = nlen > 0 ? 1.0 / (nlen > 0 ? nlen : 1.0) : 0.0;
        nx[i] = nl[0] * inv_len;
        ny[i] = nl[1] * inv_len;
        nz[i] = nl[2] * inv_len;
        double zx = plane_depth(light, lp, pl, nl, x[i] + 1.0, y[i]);
        double zy = plane_depth(light, lp, pl, nl, x[i], y[i] + 1.0);
        gx[i] = isfinite(zx) ? zx - z[i] : 0.0;
        gy[i] = isfinite(zy) ? zy - z[i] : 0.0;
    }
    for (int i = 0; i < n; ++i) {
        mdi_receiver *r = &out[i];
        r->x = x[i];
        r->y = y[i];
        r->z = z[i];
        r->fx = fx[i];
        r->fy = fy[i];
        r->gx = gx[i];
        r->gy = gy[i];
        r->dist = dist[i];
        r->lx = L.pl[0][i];
        r->ly = L.pl[1][i];
        r->lz = L.pl[2][i];
        r->nx = nx[i];
        r->ny = ny[i];
        r->nz = nz[i];
        footprint_axes(&L, i, inv_px, inv_py, r);
    }
}

#define FOOTPRINT_KINDS(f, pos, nrm, frag, n, out)                               \
    do {                                                                         \
        int so_ = !(f)->camera->perspective, lp_ = (f)->light->perspective != 0; \
        if (so_)                                                                 \
            lp_ ? footprint_batch_v(f, pos, nrm, frag, n, out, 1, 1)             \
                : footprint_batch_v(f, pos, nrm, frag, n, out, 1, 0);            \
        else                                                                     \
            lp_ ? footprint_batch_v(f, pos, nrm, frag, n, out, 0, 1)             \
                : footprint_batch_v(f, pos, nrm, frag, n, out, 0, 0);            \
    } while (0)

static void footprint_batch_base(const mdi_footprint_ctx *f, const float *pos, const float *nrm,
                                 const int64_t *frag, int n, mdi_receiver *out) {
    FOOTPRINT_KINDS(f, pos, nrm, frag, n, out);
}

#if FOOTPRINT_AVX2
__attribute__((target("avx2"))) static void footprint_batch_avx2(const mdi_footprint_ctx *f,
                                                                 const float *pos, const float *nrm,
                                                                 const int64_t *frag, int n,
                                                                 mdi_receiver *out) {
    FOOTPRINT_KINDS(f, pos, nrm, frag, n, out);
}
#endif

static void footprint_batch(const mdi_footprint_ctx *f, const float *pos, const float *nrm,
                            const int64_t *frag, int n, mdi_receiver *out) {
#if FOOTPRINT_AVX2
    if (footprint_simd && __builtin_cpu_supports("avx2")) {
        footprint_batch_avx2(f, pos, nrm, frag, n, out);
        return;
    }
#endif
    footprint_batch_base(f, pos, nrm, frag, n, out);
}

int mdi_footprint_simd(int on) {
    int was = footprint_simd;
    footprint_simd = on != 0;
    return was;
}

void mdi_footprint_batch(const mdi_footprint_ctx *f, const float *pos, const float *nrm,
                         const int64_t *frag, int64_t n, mdi_receiver *out) {
    for (int64_t i = 0; i < n; i += FOOTPRINT_LANES) {
        int m = n - i < FOOTPRINT_LANES ? (int)(n - i) : FOOTPRINT_LANES;
        footprint_batch(f, pos, nrm, frag + i, m, out + i);
    }
}

mdi_status mdi_footprints(const float *position, const float *normal, int64_t n,
                          const mdi_view *camera, const mdi_view *light, mdi_receiver *out,
                          int nthreads) {
    if (!camera || !light || n < 0 || (n > 0 && (!position || !normal || !out)) ||
        !(light->pixel_x > 0) || !(light->pixel_y > 0))
        return MDI_ERR_ARGUMENT;
    mdi_footprint_ctx f;
    if (!mdi_footprint_begin(&f, camera, light)) return MDI_ERR_ARGUMENT;
    int64_t batches = (n + FOOTPRINT_LANES - 1) / FOOTPRINT_LANES;
#pragma omp parallel for schedule(static) num_threads(mdi_threads(nthreads))
    for (int64_t b = 0; b < batches; ++b) {
        int64_t frag[FOOTPRINT_LANES], i0 = b * FOOTPRINT_LANES;
        int m = n - i0 < FOOTPRINT_LANES ? (int)(n - i0) : FOOTPRINT_LANES;
        for (int i = 0; i < m; ++i) frag[i] = i0 + i;
        footprint_batch(&f, position, normal, frag, m, out + i0);
    }
    return MDI_OK;
}

/* Half the distance between two image-plane points, in MDI pixels. */
static inline double half_span(const mdi_view *light, double x0, double y0, double x1, double y1) {
    double dx = (x1 - x0) / light->pixel_x, dy = (y1 - y0) / light->pixel_y;
    return 0.5 * sqrt(dx * dx + dy * dy);
}

void mdi_light_half_axes(const double p[3], double ax, double ay, int spherical, double ex[3],
                         double ey[3]) {
    ex[0] = ax;
    ex[1] = ex[2] = 0.0;
    ey[1] = ay;
    ey[0] = ey[2] = 0.0;
    if (!spherical) return;
    double len = sqrt(mdi_dot3(p, p));
    if (!(len > 0)) return;
    double u[3] = {p[0] / len, p[1] / len, p[2] / len};
    for (int axis = 0; axis < 2; ++axis) {
        double *e = axis ? ey : ex, s = axis ? ay : ax, dot = axis ? u[1] : u[0];
        e[0] = (axis ? 0.0 : 1.0) - dot * u[0];
        e[1] = (axis ? 1.0 : 0.0) - dot * u[1];
        e[2] = -dot * u[2];
        double el = sqrt(mdi_dot3(e, e));
        for (int c = 0; c < 3; ++c) e[c] = el > 0 ? e[c] * s / el : 0;
    }
}

/* Where the rays from the receiver p toward the light points l_j meet the shell |q| = dk
 * (c = p.p - dk^2), on the view's image plane (x_j, y_j): view units, since the growth wants
 * differences only (the window's corner and the pixel size enter once, in half_span). The four
 * crossings side by side, without branches, so that they overlap. A ray that meets no shell
 * (the light point beyond it) or crosses it behind the light gives the receiver's own place
 * (px, py): no growth from it. */
static void shell_crossings(const mdi_view *light, const double p[3], double c, const double lx[4],
                            const double ly[4], const double lz[4], double px, double py,
                            double x[4], double y[4]) {
    const int lp = light->perspective != 0;
    for (int j = 0; j < 4; ++j) {
        double e0 = lx[j] - p[0], e1 = ly[j] - p[1], e2 = lz[j] - p[2];
        double a = e0 * e0 + e1 * e1 + e2 * e2, b = 2.0 * (p[0] * e0 + p[1] * e1 + p[2] * e2);
        double disc = b * b - 4.0 * a * c;
        int ok = (a > 0) & (disc >= 0);
        double t = (-b - sqrt(ok ? disc : 0.0)) / (2.0 * (ok ? a : 1.0));
        int met = ok & (t >= 0) & (t <= 1);
        t = met ? t : 1.0;
        double q0 = p[0] + t * e0, q1 = p[1] + t * e1, q2 = p[2] + t * e2;
        int front = image_plane(lp, q0, q1, q2, &x[j], &y[j]);
        x[j] = front & met ? x[j] : px;
        y[j] = front & met ? y[j] : py;
    }
}

void mdi_growth_finite_sides(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                             int spherical, double dk, double *gx, double *gy, double *ox,
                             double *oy) {
    double p[3] = {r->lx, r->ly, r->lz}, ex[3], ey[3];
    *ox = *oy = 0.0;
    if (dk >= r->dist || dk <= 0) {
        *gx = *gy = 0.0;
        return;
    }
    mdi_light_half_axes(p, ax, ay, spherical, ex, ey);
    double c2 = mdi_dot3(p, p) - dk * dk, x[4], y[4], px, py;
    if (!image_plane(light->perspective != 0, p[0], p[1], p[2], &px, &py)) px = py = 0.0;
    /* the light points +ex, -ex, +ey, -ey */
    const double lx[4] = {ex[0], -ex[0], ey[0], -ey[0]}, ly[4] = {ex[1], -ex[1], ey[1], -ey[1]};
    const double lz[4] = {ex[2], -ex[2], ey[2], -ey[2]};
    shell_crossings(light, p, c2, lx, ly, lz, px, py, x, y);
    *gx = half_span(light, x[1], y[1], x[0], y[0]);
    *gy = half_span(light, x[3], y[3], x[2], y[2]);
    /* The centres of the two pairs off the receiver's own place, in MDI pixels (rows down). */
    *ox = (0.5 * (x[0] + x[1]) - px) / light->pixel_x;
    *oy = -(0.5 * (y[2] + y[3]) - py) / light->pixel_y;
}

void mdi_growth_finite_at(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                          int spherical, double dk, double *gx, double *gy) {
    double ox, oy;
    mdi_growth_finite_sides(r, light, ax, ay, spherical, dk, gx, gy, &ox, &oy);
}

/* The light's points l = (+-a, 0, 0) lie in the light-space plane z = 0, so the ray from the
 * receiver p toward l meets the shell |q| = d at q = (1 - t) p + t l, whose screen x is
 * p_x / w + t / (1 - t) a / w (w = -p_z; y does not move). As |q| <= (1 - t) D + t a (D = |p|),
 * the first crossing has t <= (D - d) / (D - a), so t / (1 - t) <= (D - d) / (d - a), and
 * C = half span / (D / d - 1) <= a d / ((d - a) w); a margin covers the rounding. */
int mdi_growth_bound(const mdi_receiver *r, const mdi_view *light, double ax, double ay, double dm,
                     double *bx, double *by) {
    double w = -r->lz;
    if (!(w > 0) || !(dm > 1.000001 * mdi_max(ax, ay))) return 0;
    /* One division an axis (the receiver's tests wait on it); the margin covers the rounding. */
    *bx = ax * dm / (w * light->pixel_x * (dm - ax)) * (1.0 + 1e-9) + 1e-12;
    *by = ay * dm / (w * light->pixel_y * (dm - ay)) * (1.0 + 1e-9) + 1e-12;
    return 1;
}

void mdi_growth_finite_exact(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                             int spherical, double bucket_base, double bucket_size, int nb,
                             double *gx, double *gy) {
    for (int k = 0; k < nb; ++k)
        mdi_growth_finite_at(r, light, ax, ay, spherical, bucket_base + k * bucket_size, &gx[k],
                             &gy[k]);
}

double mdi_growth_finite_paper(double a, double screen_coord, double dx, double dk, double pixel) {
    double cos_theta = 1.0 / sqrt(1.0 + screen_coord * screen_coord);
    return 0.5 * a * cos_theta * (dx - dk) / (dx * dk) / pixel;
}
