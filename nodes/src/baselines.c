/* baselines.c: the methods the paper's node is measured against, on the same MDI, samples,
 * footprints, bias and horizon test, so that only the visibility query differs.
 *
 *   nobuckets: the correlated rays of the paper, but tested against the depth pixels themselves
 *              (a hit where a depth lies inside the ray's depth range across a layered depth
 *              pixel), as in Lischinski's image-based ray tracing: what the buckets replace.
 *   pcf:       a single-layer shadow map (each pixel's nearest depth) filtered over the
 *              footprint plus a fixed radius: hard shadows with soft edges.
 *   pcss:      percentage-closer soft shadows on the single layer: a blocker search over the
 *              light's reach, a penumbra width from the mean blocker depth, then PCF. */
#include <math.h>

#include "shade.h"

/* The nearest depth of a layered depth pixel (the single-layer shadow map), +inf if empty. */
static inline double nearest_depth(const mdi_image *m, int64_t ix, int64_t iy) {
    if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) return INFINITY;
    int64_t idx = iy * m->width + ix;
    return m->count[idx] > 0 ? (double)m->depth[m->offset[idx]] : INFINITY;
}

/* Light-space point of screen position (sx, sy) in MDI pixels at MDI depth d. */
static void light_point(const mdi_view *v, double sx, double sy, double d, double p[3]) {
    double x = v->x_left + sx * v->pixel_x, y = v->y_top - sy * v->pixel_y;
    if (v->perspective) {
        double len = sqrt(x * x + y * y + 1.0);
        p[0] = x * d / len;
        p[1] = y * d / len;
        p[2] = -d / len;
    } else {
        p[0] = x;
        p[1] = y;
        p[2] = -d;
    }
}

static inline double depth_of(const mdi_view *v, const double p[3]) {
    return v->perspective ? sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) : -p[2];
}

/* Any depth of pixel (ix, iy) in [lo, hi]? */
static int depth_in(const mdi_image *m, int64_t ix, int64_t iy, double lo, double hi) {
    if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) return 0;
    int64_t idx = iy * m->width + ix;
    int32_t n = m->count[idx];
    if (!n) return 0;
    const float *d = m->depth + m->offset[idx];
    int32_t i = lower_bound(d, n, lo);
    return i < n && (double)d[i] <= hi;
}

/* March the ray from the sample toward the light point, a half pixel at a time, testing each
 * layered depth pixel against the depth range the ray spans inside it. */
static int ray_hits_depths(const shade_ctx *c, const mdi_receiver *r, const light_axes *a,
                           double sx, double sy, double su, double sv, double zs, double bias) {
    const mdi_view *v = c->light;
    const mdi_image *m = c->mdi;
    double p0[3], p1[3];
    light_point(v, sx, sy, zs, p0);
    if (c->prm->perspective) {
        for (int k = 0; k < 3; ++k) p1[k] = su * a->ex[k] - sv * a->ey[k];
    } else {
        double t = zs - m->bucket_base; /* to the front of the MDI */
        for (int k = 0; k < 3; ++k) p1[k] = p0[k] + t * (su * a->ex[k] - sv * a->ey[k]);
        p1[2] = p0[2] + t;
    }
    if (c->prm->perspective) {
        /* Nothing lies nearer the light than B: end the ray on the shell |p| = B. */
        double e[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]}, b2 = m->bucket_base;
        double qa = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        double qb = 2.0 * (p0[0] * e[0] + p0[1] * e[1] + p0[2] * e[2]);
        double qc = p0[0] * p0[0] + p0[1] * p0[1] + p0[2] * p0[2] - b2 * b2;
        double disc = qb * qb - 4.0 * qa * qc, t = 0.999;
        if (qa > 0 && disc >= 0) {
            double root = (-qb - sqrt(disc)) / (2.0 * qa);
            if (root > 0 && root < t) t = root;
        }
        for (int k = 0; k < 3; ++k) p1[k] = p0[k] + t * e[k];
    }
    double x1 = 0, y1 = 0, d1 = 0;
    if (!mdi_project(v, p1, 1, &x1, &y1, &d1)) return 0;
    double len = hypot(x1 - sx, y1 - sy);
    int steps = (int)mdi_min(4096.0, ceil(2.0 * len) + 8.0);
    double prev_d = zs;
    for (int s = 1; s <= steps; ++s) {
        double t1 = (double)s / steps, tm = (s - 0.5) / steps, q[3], qm[3];
        for (int k = 0; k < 3; ++k) {
            q[k] = p0[k] + t1 * (p1[k] - p0[k]);
            qm[k] = p0[k] + tm * (p1[k] - p0[k]);
        }
        double d = depth_of(v, q), px, py, pd;
        if (!mdi_project(v, qm, 1, &px, &py, &pd)) break;
        /* Only what lies in front of the receiver's own plane occludes (its z-test's rule). */
        int64_t ix = mdi_ifloor(px), iy = mdi_ifloor(py);
        if (depth_in(m, ix, iy, d, mdi_min(prev_d, shade_plane_at(r, ix, iy) - bias))) return 1;
        prev_d = d;
    }
    return 0;
}

float shade_nobuckets(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                      shade_memo *memo) {
    ++memo->counts.sampled; /* a baseline samples every receiver it is given */
    const mdi_shadow_params *p = c->prm;
    light_axes axes = shade_axes(c, r);
    mdi_rng rng = mdi_rng_seed(p->seed, id);
    int64_t n = g->n;
    double sum_w = 0.0, sum_s = 0.0;
    shade_sample s;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            if (!shade_draw(c, g, r, &rng, i, j, r->ux, r->uy, r->vx, r->vy, NULL, &s)) continue;
            double zs = r->z - s.bias;
            int hit = !shade_above_horizon(&axes, s.su, s.sv) ||
                      shade_self_shadowed(c, r, s.sx, s.sy, s.bias, bucket_of(c, zs)) ||
                      ray_hits_depths(c, r, &axes, s.sx, s.sy, s.su, s.sv, zs, s.bias);
            sum_w += s.w;
            if (hit) sum_s += s.w;
        }
    return sum_w > 0 ? (float)(sum_s / sum_w) : 0.0f;
}

/* Percentage-closer filtering of the single layer over half sizes (hx, hy) around the receiver. */
static double pcf(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r,
                  const light_axes *a, double hx, double hy, mdi_rng *rng) {
    int64_t n = g->n;
    double sum_w = 0.0, sum_s = 0.0;
    shade_sample s;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            if (!shade_draw(c, g, r, rng, i, j, hx, 0.0, 0.0, hy, NULL, &s)) continue;
            int64_t ix = mdi_ifloor(s.sx), iy = mdi_ifloor(s.sy);
            int hit = !shade_above_horizon(a, s.su, s.sv) ||
                      nearest_depth(c->mdi, ix, iy) < shade_plane_at(r, ix, iy) - s.bias;
            sum_w += s.w;
            if (hit) sum_s += s.w;
        }
    return sum_w > 0 ? sum_s / sum_w : 0.0;
}

float shade_pcf(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                shade_memo *memo) {
    ++memo->counts.sampled; /* a baseline samples every receiver it is given */
    light_axes axes = shade_axes(c, r);
    mdi_rng rng = mdi_rng_seed(c->prm->seed, id);
    double k = c->prm->pcf_radius;
    return (float)pcf(c, g, r, &axes, r->fx + k, r->fy + k, &rng);
}

/* Half size, in MDI pixels, of the light's penumbra at blocker depth d for receiver r. */
static void penumbra_at(const shade_ctx *c, const mdi_receiver *r, double d, double *hx,
                        double *hy) {
    const mdi_shadow_params *p = c->prm;
    if (!p->perspective) {
        *hx = mdi_max(r->z - d, 0.0) * c->tan_x;
        *hy = mdi_max(r->z - d, 0.0) * c->tan_y;
        return;
    }
    mdi_growth_finite_exact(r, c->light, p->half_x, p->half_y, (int)p->spherical, d, 1.0, 1, hx,
                            hy);
}

float shade_pcss(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                 shade_memo *memo) {
    ++memo->counts.sampled; /* a baseline samples every receiver it is given */
    const mdi_shadow_params *p = c->prm;
    light_axes axes = shade_axes(c, r);
    mdi_rng rng = mdi_rng_seed(p->seed, id);
    /* Blocker search over everything the light can reach from the receiver. */
    double sx, sy;
    penumbra_at(c, r, c->mdi->bucket_base, &sx, &sy);
    sx += r->fx;
    sy += r->fy;
    int64_t n = g->n;
    double sum = 0.0;
    int found = 0;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            double ju = mdi_rng_uniform(&rng), jv = mdi_rng_uniform(&rng);
            int64_t ix = mdi_ifloor(r->x + (2.0 * (i + ju) / n - 1.0) * sx);
            int64_t iy = mdi_ifloor(r->y + (2.0 * (j + jv) / n - 1.0) * sy);
            double d = nearest_depth(c->mdi, ix, iy);
            if (d < shade_plane_at(r, ix, iy) - p->bias_max) {
                sum += d;
                ++found;
            }
        }
    if (!found) return (float)pcf(c, g, r, &axes, r->fx, r->fy, &rng);
    double hx, hy;
    penumbra_at(c, r, sum / found, &hx, &hy);
    return (float)pcf(c, g, r, &axes, r->fx + hx, r->fy + hy, &rng);
}
