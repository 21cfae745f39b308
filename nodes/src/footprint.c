/* footprint.c: a camera pixel's surface point and area moved into the light's MDI (the paper's
 * "transformed pixel" and its bounding box), and the filter growth per blocker image. */
#include <math.h>

#include "internal.h"

/* Longest a footprint corner may reach from its point, in world-space pixel widths: a surface
 * seen edge-on by the camera would otherwise stretch its footprint without bound. */
#define MAX_CORNER_REACH 4.0

/* A view-space point on the view's image plane (before the window and the pixel size); 0 when
 * it is behind a perspective view. */
static inline int image_plane(const mdi_view *v, const double p[3], double *x, double *y) {
    if (!v->perspective) {
        *x = p[0];
        *y = p[1];
        return 1;
    }
    double w = -p[2];
    if (w <= 1e-12) return 0;
    double inv = 1.0 / w;
    *x = p[0] * inv;
    *y = p[1] * inv;
    return 1;
}

/* Depth of the receiver's tangent plane along the MDI ray through (px, py); NaN if parallel. */
static double plane_depth(const mdi_view *light, const double pl[3], const double nl[3], double px,
                          double py) {
    double o[3], d[3], q[3], t;
    mdi_pixel_ray(light, px, py, o, d);
    if (!mdi_ray_plane(o, d, pl, nl, &t)) return NAN;
    for (int k = 0; k < 3; ++k) q[k] = o[k] + t * d[k];
    return light->perspective ? sqrt(mdi_dot3(q, q)) : -q[2];
}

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

/* The footprint's half sizes on the MDI's image plane (view units): the camera pixel's four
 * corner rays met with the fragment's tangent plane (each corner at most `reach` from p, world
 * units), projected into the light, their largest offsets from the fragment's own projection
 * (rx, ry). The pixel centre's ray, relative to p, is origin bo and direction bd (world, and _l
 * in the light's space); a corner adds a h_x + b h_y (a, b = +-1, half a camera pixel) to the
 * direction of a perspective camera's ray, to the origin of an orthographic one's. */
typedef struct corner_rays {
    double bo[3], bd[3], bo_l[3], bd_l[3];
    const double *h_x, *h_y, *h_x_l, *h_y_l;
    int shift_origin; /* orthographic: the half pixel moves the origin, not the direction */
} corner_rays;

static void corner_spread(const mdi_footprint_ctx *f, const corner_rays *c, const double n[3],
                          const double pl[3], double reach, double rx, double ry, double *sx,
                          double *sy) {
    const double bo_n = mdi_dot3(c->bo, n), bd_n = mdi_dot3(c->bd, n);
    const double hx_n = mdi_dot3(c->h_x, n), hy_n = mdi_dot3(c->h_y, n);
    const int so = c->shift_origin;
    /* Each phase over the four corners at once: their divisions overlap. */
    double t[4], q[4][3];
    int ok[4];
    for (int k = 0; k < 4; ++k) {
        /* Pixel x grows with +x; pixel y grows downward, toward -y. */
        double a = (k & 1) ? 1.0 : -1.0, b = (k & 2) ? -1.0 : 1.0;
        double on = so ? bo_n + a * hx_n + b * hy_n : bo_n;
        double dn = so ? bd_n : bd_n + a * hx_n + b * hy_n;
        ok[k] = fabs(dn) >= MDI_PARALLEL_EPS; /* else the ray runs along the plane */
        t[k] = -on / (ok[k] ? dn : 1.0);
        ok[k] &= t[k] > 0; /* else the plane is behind the camera there */
    }
    for (int k = 0; k < 4; ++k) {
        double a = (k & 1) ? 1.0 : -1.0, b = (k & 2) ? -1.0 : 1.0, e[3], el[3];
        for (int i = 0; i < 3; ++i) {
            double o = so ? c->bo[i] + a * c->h_x[i] + b * c->h_y[i] : c->bo[i];
            double d = so ? c->bd[i] : c->bd[i] + a * c->h_x[i] + b * c->h_y[i];
            double o_l = so ? c->bo_l[i] + a * c->h_x_l[i] + b * c->h_y_l[i] : c->bo_l[i];
            double d_l = so ? c->bd_l[i] : c->bd_l[i] + a * c->h_x_l[i] + b * c->h_y_l[i];
            e[i] = o + t[k] * d;
            el[i] = o_l + t[k] * d_l;
        }
        double len2 = mdi_dot3(e, e);
        if (ok[k] && len2 > reach * reach) { /* a grazing plane: pulled back to the reach */
            double s = reach / sqrt(len2);
            for (int i = 0; i < 3; ++i) el[i] *= s;
        }
        for (int i = 0; i < 3; ++i) q[k][i] = pl[i] + el[i];
    }
    for (int k = 0; k < 4; ++k) {
        if (!ok[k]) continue;
        double qx, qy;
        if (!image_plane(f->light, q[k], &qx, &qy)) qx = qy = 1e30; /* behind the light */
        *sx = mdi_max(*sx, fabs(qx - rx));
        *sy = mdi_max(*sy, fabs(qy - ry));
    }
}

void mdi_footprint_one(const mdi_footprint_ctx *f, const float *pos, const float *nrm,
                       mdi_receiver *r) {
    const mdi_view *camera = f->camera, *light = f->light;
    double p[3] = {pos[0], pos[1], pos[2]}, n[3] = {nrm[0], nrm[1], nrm[2]}, pl[3];
    /* The point in the MDI: its image-plane point (rx, ry) serves the corners too. */
    mdi_xform_point(light->world_to_view, p, pl);
    r->lx = pl[0];
    r->ly = pl[1];
    r->lz = pl[2];
    r->dist = sqrt(mdi_dot3(pl, pl));
    double rx, ry;
    if (image_plane(light, pl, &rx, &ry)) {
        r->x = (rx - light->x_left) / light->pixel_x;
        r->y = (light->y_top - ry) / light->pixel_y;
        r->z = light->perspective ? r->dist : -pl[2];
    } else { /* behind the light */
        r->x = r->y = -1e30;
        r->z = 0;
        rx = ry = 0.0;
    }
    /* The world size of a camera pixel at the point: only its depth in the camera is needed. */
    double pc[3];
    mdi_xform_point(camera->world_to_view, p, pc);
    double cd = -pc[2], fx = 0.5, fy = 0.5, sx = 0.0, sy = 0.0;
    if (!camera->perspective || cd > 1e-12) {
        double reach = MAX_CORNER_REACH * mdi_max(camera->pixel_x, camera->pixel_y) *
                       (camera->perspective ? cd : 1.0);
        corner_rays c = {.h_x = f->half_x,
                         .h_y = f->half_y,
                         .h_x_l = f->half_x_l,
                         .h_y_l = f->half_y_l,
                         .shift_origin = !camera->perspective};
        double inv_w = 1.0 / cd;
        for (int i = 0; i < 3; ++i) {
            if (camera->perspective) { /* from the eye: d = (p - eye) / w */
                c.bo[i] = f->eye[i] - p[i];
                c.bd[i] = (p[i] - f->eye[i]) * inv_w;
                c.bo_l[i] = f->eye_l[i] - pl[i];
                c.bd_l[i] = (pl[i] - f->eye_l[i]) * inv_w;
            } else { /* parallel, from the camera's plane z = 0, pc[2] behind p */
                c.bo[i] = pc[2] * f->axis[i];
                c.bd[i] = f->axis[i];
                c.bo_l[i] = pc[2] * f->axis_l[i];
                c.bd_l[i] = f->axis_l[i];
            }
        }
        corner_spread(f, &c, n, pl, reach, rx, ry, &sx, &sy);
    }
    r->fx = mdi_max(fx, sx / light->pixel_x);
    r->fy = mdi_max(fy, sy / light->pixel_y);
    /* Receiver-plane depth gradient per MDI pixel, for the self-shadow z-test. */
    double nl[3];
    mdi_xform_dir(light->world_to_view, n, nl);
    double nlen = sqrt(mdi_dot3(nl, nl)), inv_len = nlen > 0 ? 1.0 / nlen : 0.0;
    r->nx = nl[0] * inv_len;
    r->ny = nl[1] * inv_len;
    r->nz = nl[2] * inv_len;
    double zx = plane_depth(light, pl, nl, r->x + 1.0, r->y);
    double zy = plane_depth(light, pl, nl, r->x, r->y + 1.0);
    r->gx = isfinite(zx) ? zx - r->z : 0.0;
    r->gy = isfinite(zy) ? zy - r->z : 0.0;
}

mdi_status mdi_footprints(const float *position, const float *normal, int64_t n,
                          const mdi_view *camera, const mdi_view *light, mdi_receiver *out,
                          int nthreads) {
    if (!camera || !light || n < 0 || (n > 0 && (!position || !normal || !out)) ||
        !(light->pixel_x > 0) || !(light->pixel_y > 0))
        return MDI_ERR_ARGUMENT;
    mdi_footprint_ctx f;
    if (!mdi_footprint_begin(&f, camera, light)) return MDI_ERR_ARGUMENT;
#pragma omp parallel for schedule(static) num_threads(mdi_threads(nthreads))
    for (int64_t i = 0; i < n; ++i)
        mdi_footprint_one(&f, position + i * 3, normal + i * 3, &out[i]);
    return MDI_OK;
}

/* Where the ray from the receiver p toward the light point l meets the shell |q| = dk
 * (c = p.p - dk^2), on the view's image plane: view units, since the growth wants differences
 * only (the window's corner and the pixel size enter once, in half_span). */
static void shell_crossing(const mdi_view *light, const double p[3], double c, const double l[3],
                           double *x, double *y) {
    double e[3] = {l[0] - p[0], l[1] - p[1], l[2] - p[2]};
    double a = mdi_dot3(e, e), b = 2.0 * mdi_dot3(p, e);
    double disc = b * b - 4.0 * a * c, t = 1.0;
    if (a > 0 && disc >= 0) {
        t = (-b - sqrt(disc)) / (2.0 * a);
        if (!(t >= 0 && t <= 1)) t = 1.0;
    }
    double q[3] = {p[0] + t * e[0], p[1] + t * e[1], p[2] + t * e[2]};
    if (!image_plane(light, q, x, y)) *x = *y = 0.0; /* behind the light: no growth from it */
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

void mdi_growth_finite_at(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                          int spherical, double dk, double *gx, double *gy) {
    double p[3] = {r->lx, r->ly, r->lz}, ex[3], ey[3];
    if (dk >= r->dist || dk <= 0) {
        *gx = *gy = 0.0;
        return;
    }
    mdi_light_half_axes(p, ax, ay, spherical, ex, ey);
    double x0, y0, x1, y1, l[3], c2 = mdi_dot3(p, p) - dk * dk;
    for (int c = 0; c < 3; ++c) l[c] = ex[c];
    shell_crossing(light, p, c2, l, &x1, &y1);
    for (int c = 0; c < 3; ++c) l[c] = -ex[c];
    shell_crossing(light, p, c2, l, &x0, &y0);
    *gx = half_span(light, x0, y0, x1, y1);
    for (int c = 0; c < 3; ++c) l[c] = ey[c];
    shell_crossing(light, p, c2, l, &x1, &y1);
    for (int c = 0; c < 3; ++c) l[c] = -ey[c];
    shell_crossing(light, p, c2, l, &x0, &y0);
    *gy = half_span(light, x0, y0, x1, y1);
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
    *bx = ax / (w * light->pixel_x) * dm / (dm - ax) * (1.0 + 1e-9) + 1e-12;
    *by = ay / (w * light->pixel_y) * dm / (dm - ay) * (1.0 + 1e-9) + 1e-12;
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
