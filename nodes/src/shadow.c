/* shadow.c: the node, the paper's Fig. 5 for every receiver.
 *
 *   Find the bucket b that holds the receiver;
 *   for each of the n x n jittered samples over its footprint:
 *     draw a depth bias (it may move the sample to bucket b - 1);
 *     self-shadow: a depth pixel of bucket b or b - 1, in front of the receiver's plane at the
 *       sample's layered depth pixel, shadows it (real depths: the receiver's own bit would hit);
 *     a ray that leaves below the receiver's own tangent plane is shadowed by the receiver;
 *     else trace the correlated ray toward the light point (u, v): at every blocker image between
 *       the receiver's two buckets and the light, test the two bits of the crossing pixel;
 *   return the weighted fraction of shadowed rays.
 *
 * The bitmasks the rays can reach are ORed first (§3.2), through a pyramid of ORed bitmasks so
 * that the query costs four reads whatever the reach; boundaries whose two bits are clear in that
 * OR are never visited. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "shade.h"

/* §3.4: is a depth pixel of bucket bs or bs - 1 in front of the receiver plane (less the bias)
 * at the sample's layered depth pixel? */
int shade_self_shadowed(const shade_ctx *c, const mdi_receiver *r, double sx, double sy,
                         double bias, int64_t bs) {
    const mdi_image *m = c->mdi;
    int64_t ix = (int64_t)floor(sx), iy = (int64_t)floor(sy);
    if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) return 0;
    int64_t idx = iy * m->width + ix;
    uint64_t two = bs > 0 ? (3ULL << (bs - 1)) : 1ULL;
    if (!(c->pyr->level[0][idx] & two)) return 0; /* the paper's bitmask shortcut */
    double lower = bs >= 2 ? boundary(m, bs - 1) : -INFINITY;
    double upper = bs + 1 < m->nbuckets ? boundary(m, bs + 1) : INFINITY;
    double plane = r->z + r->gx * ((double)ix + 0.5 - r->x) + r->gy * ((double)iy + 0.5 - r->y);
    upper = fmin(upper, plane - bias);
    const float *d = m->depth + m->offset[idx];
    int32_t n = m->count[idx], i = lower_bound(d, n, lower);
    return i < n && (double)d[i] < upper;
}

/* Where the ray of sample (sx, sy) toward light point (su, sv) crosses boundary k. */
static inline void crossing(const shade_ctx *c, double sx, double sy, double su, double sv,
                            double zs, int64_t k, const double *gx, const double *gy, double *x,
                            double *y) {
    if (c->prm->perspective) {
        *x = sx + su * gx[k];
        *y = sy + sv * gy[k];
    } else {
        double t = zs - boundary(c->mdi, k);
        *x = sx + su * t * c->tan_x;
        *y = sy + sv * t * c->tan_y;
    }
}

/* Clip the segment a -> b to the rectangle [0, w] x [0, h] (Liang-Barsky); 0 when it misses. */
static int clip_segment(double w, double h, double *ax, double *ay, double *bx, double *by) {
    double t0 = 0.0, t1 = 1.0, dx = *bx - *ax, dy = *by - *ay;
    const double p[4] = {-dx, dx, -dy, dy}, q[4] = {*ax, w - *ax, *ay, h - *ay};
    for (int i = 0; i < 4; ++i) {
        if (p[i] == 0.0) {
            if (q[i] < 0.0) return 0;
            continue;
        }
        double t = q[i] / p[i];
        if (p[i] < 0.0) {
            if (t > t1) return 0;
            if (t > t0) t0 = t;
        } else {
            if (t < t0) return 0;
            if (t < t1) t1 = t;
        }
    }
    double x0 = *ax + t0 * dx, y0 = *ay + t0 * dy;
    *bx = *ax + t1 * dx;
    *by = *ay + t1 * dy;
    *ax = x0;
    *ay = y0;
    return 1;
}

/* Is `bit` set in a layered depth pixel the segment a -> b passes through (a 2-D DDA)? */
static int walk_hits(const or_pyramid *pyr, double ax, double ay, double bx, double by,
                     uint64_t bit) {
    const uint64_t *mask = pyr->level[0];
    int64_t w = pyr->width[0], h = pyr->height[0];
    int64_t ix = (int64_t)floor(ax), iy = (int64_t)floor(ay);
    int64_t ex = (int64_t)floor(bx), ey = (int64_t)floor(by);
    double dx = bx - ax, dy = by - ay;
    int64_t stx = dx > 0 ? 1 : -1, sty = dy > 0 ? 1 : -1;
    double tdx = dx != 0.0 ? fabs(1.0 / dx) : INFINITY, tdy = dy != 0.0 ? fabs(1.0 / dy) : INFINITY;
    double tx = dx > 0 ? ((double)ix + 1.0 - ax) * tdx : dx < 0 ? (ax - (double)ix) * tdx : INFINITY;
    double ty = dy > 0 ? ((double)iy + 1.0 - ay) * tdy : dy < 0 ? (ay - (double)iy) * tdy : INFINITY;
    int64_t steps = llabs(ex - ix) + llabs(ey - iy);
    for (int64_t s = 0;; ++s) {
        if (ix >= 0 && iy >= 0 && ix < w && iy < h && (mask[iy * w + ix] & bit)) return 1;
        if (s == steps) return 0;
        if (tx < ty) {
            tx += tdx;
            ix += stx;
        } else {
            ty += tdy;
            iy += sty;
        }
    }
}

/* The same, culled by the OR pyramid: a segment whose bounding box holds no `bit` is skipped,
 * a long one is halved until its pieces are short enough to walk. */
static int segment_hits(const or_pyramid *pyr, double ax, double ay, double bx, double by,
                        uint64_t bit) {
    int64_t x0 = (int64_t)floor(fmin(ax, bx)), x1 = (int64_t)floor(fmax(ax, bx));
    int64_t y0 = (int64_t)floor(fmin(ay, by)), y1 = (int64_t)floor(fmax(ay, by));
    if (!(or_pyramid_query(pyr, x0, y0, x1, y1) & bit)) return 0;
    if ((x1 - x0) + (y1 - y0) <= 8) return walk_hits(pyr, ax, ay, bx, by, bit);
    double mx = 0.5 * (ax + bx), my = 0.5 * (ay + by);
    return segment_hits(pyr, ax, ay, mx, my, bit) || segment_hits(pyr, mx, my, bx, by, bit);
}

/* §3.2, and §5's voxel-like slabs: the ray from the sample (bucket bs) toward the light, tested
 * in buckets bs - 2 .. 0 (the receiver's own two buckets are the z-test's), farthest first.
 * Inside bucket k it runs from its crossing of boundary k + 1 to its crossing of boundary k.
 * With slab sides, bit k is tested at every layered depth pixel of that run; without, only the
 * paper's two bits at each crossing pixel. The two agree wherever a run stays within one pixel.
 * `live` holds the buckets whose own filter holds their bit (the culling). */
static int ray_blocked(const shade_ctx *c, double sx, double sy, double su, double sv, double zs,
                       int64_t bs, uint64_t live, const double *gx, const double *gy) {
    if (bs < 2) return 0;
    const mdi_image *m = c->mdi;
    uint64_t todo = live & ((1ULL << (bs - 1)) - 1);
    const uint64_t *mask = c->pyr->level[0];
    double fw = (double)m->width, fh = (double)m->height;
    int64_t far_k = -1;
    double fx = 0.0, fy = 0.0;
    while (todo) {
        int k = 63 - __builtin_clzll(todo);
        todo &= ~(1ULL << k);
        uint64_t bit = 1ULL << k;
        double nx, ny, ax, ay;
        if (far_k != k + 1) crossing(c, sx, sy, su, sv, zs, k + 1, gx, gy, &fx, &fy);
        crossing(c, sx, sy, su, sv, zs, k, gx, gy, &nx, &ny);
        ax = fx;
        ay = fy;
        far_k = k; /* this run's near end is the next (nearer) bucket's far end */
        fx = nx;
        fy = ny;
        if (!c->prm->slab_sides) {
            /* The paper's test: bit k at the pixels of boundaries k + 1 and k. */
            for (int e = 0; e < 2; ++e) {
                double px = e ? nx : ax, py = e ? ny : ay;
                if (!(px >= 0 && py >= 0 && px < fw && py < fh)) continue;
                if (mask[(int64_t)py * m->width + (int64_t)px] & bit) return 1;
            }
            continue;
        }
        if (!clip_segment(fw, fh, &ax, &ay, &nx, &ny)) continue;
        /* A run on the right or bottom edge of the image clips to x = w: step inside. */
        ax = fmin(ax, fw - 0.5);
        nx = fmin(nx, fw - 0.5);
        ay = fmin(ay, fh - 0.5);
        ny = fmin(ny, fh - 0.5);
        if (segment_hits(c->pyr, ax, ay, nx, ny, bit)) return 1;
    }
    return 0;
}

light_axes shade_axes(const shade_ctx *c, const mdi_receiver *r) {
    const mdi_shadow_params *p = c->prm;
    light_axes a;
    if (!p->perspective) {
        double z[3] = {0, 0, -1};
        mdi_light_half_axes(z, p->tan_half_angle, p->tan_half_angle, 0, a.ex, a.ey);
    } else {
        double q[3] = {r->lx, r->ly, r->lz};
        mdi_light_half_axes(q, p->half_x, p->half_y, (int)p->spherical, a.ex, a.ey);
    }
    return a;
}

/* Does the ray toward light point (su, sv) leave above the receiver's tangent plane? */
int shade_above_horizon(const shade_ctx *c, const mdi_receiver *r, const light_axes *a,
                         double su, double sv) {
    double d[3];
    for (int k = 0; k < 3; ++k) d[k] = su * a->ex[k] - sv * a->ey[k];
    if (c->prm->perspective) {
        d[0] -= r->lx;
        d[1] -= r->ly;
        d[2] -= r->lz;
    } else {
        d[2] += 1.0; /* toward a parallel light is +z */
    }
    return d[0] * r->nx + d[1] * r->ny + d[2] * r->nz > 0.0;
}

float shade_mdi(const shade_ctx *c, const mdi_receiver *r, uint64_t id) {
    const mdi_image *m = c->mdi;
    const mdi_shadow_params *p = c->prm;
    int64_t b = bucket_of(m, r->z);
    double gx[65], gy[65], reach_x, reach_y, cx = 0.0, cy = 0.0;
    if (p->perspective) {
        /* The growth toward a finite light is C (d_x / d_k - 1) to first order in the light's
         * size (§3.5, with NOTES.md's 1/cos): C is measured once per receiver by the exact
         * shell crossing at a depth between it and the light, then every boundary costs a
         * division. */
        double dm = 0.5 * (m->bucket_base + r->dist), gmx, gmy;
        if (dm > 0 && r->dist > dm) {
            mdi_growth_finite_at(r, c->light, p->half_x, p->half_y, (int)p->spherical, dm, &gmx,
                                 &gmy);
            cx = gmx / (r->dist / dm - 1.0);
            cy = gmy / (r->dist / dm - 1.0);
        }
        double front = fmax(m->bucket_base, 1e-6 * r->dist);
        reach_x = cx * fmax(r->dist / front - 1.0, 0.0);
        reach_y = cy * fmax(r->dist / front - 1.0, 0.0);
    } else {
        double t = r->z - m->bucket_base;
        reach_x = t * c->tan_x;
        reach_y = t * c->tan_y;
    }
    double ex = r->fx + reach_x + 1.0, ey = r->fy + reach_y + 1.0;
    uint64_t reach = or_pyramid_query(c->pyr, (int64_t)floor(r->x - ex), (int64_t)floor(r->y - ey),
                                      (int64_t)floor(r->x + ex), (int64_t)floor(r->y + ey));
    uint64_t upto_b = b >= 63 ? ~0ULL : ((1ULL << (b + 1)) - 1);
    /* Per bucket, the OR of its own filter (footprint + growth at its near boundary, which holds
     * its whole run): a bucket whose bit is clear under its filter is never visited (the paper's
     * culling, bucket by bucket). */
    uint64_t cand = reach & upto_b, live = 0;
    if (p->perspective)
        for (int64_t k = 0; k <= b + 1 && k < 64; ++k) {
            double dk = boundary(m, k), f = dk > 0 ? fmax(r->dist / dk - 1.0, 0.0) : 0.0;
            gx[k] = cx * f;
            gy[k] = cy * f;
        }
    while (cand) {
        int k = 63 - __builtin_clzll(cand);
        cand &= ~(1ULL << k);
        double hx, hy;
        if (p->perspective) {
            hx = gx[k];
            hy = gy[k];
        } else {
            hx = fmax(r->z - boundary(m, k), 0.0) * c->tan_x;
            hy = fmax(r->z - boundary(m, k), 0.0) * c->tan_y;
        }
        hx += r->fx + 1.0;
        hy += r->fy + 1.0;
        uint64_t q = or_pyramid_query(c->pyr, (int64_t)floor(r->x - hx), (int64_t)floor(r->y - hy),
                                      (int64_t)floor(r->x + hx), (int64_t)floor(r->y + hy));
        if (q & (1ULL << k)) live |= 1ULL << k;
    }
    light_axes axes = shade_axes(c, r);
    /* Nothing between the receiver and the light, and all of the light above its horizon. */
    int all_above = 1;
    for (int k = 0; k < 4 && all_above; ++k)
        all_above = shade_above_horizon(c, r, &axes, (k & 1) ? 1.0 : -1.0, (k & 2) ? 1.0 : -1.0);
    if (!(reach & upto_b) && all_above) return 0.0f;

    mdi_rng rng = mdi_rng_seed(p->seed, id);
    int64_t n = p->n;
    double sum_w = 0.0, sum_s = 0.0;
    shade_sample s;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            if (!shade_draw(c, r, &rng, i, j, r->fx, r->fy, &s)) continue;
            double zs = r->z - s.bias;
            int64_t bs = bucket_of(m, zs);
            int hit = (!all_above && !shade_above_horizon(c, r, &axes, s.su, s.sv)) ||
                      shade_self_shadowed(c, r, s.sx, s.sy, s.bias, bs) ||
                      ray_blocked(c, s.sx, s.sy, s.su, s.sv, zs, bs, live, gx, gy);
            sum_w += s.w;
            if (hit) sum_s += s.w;
        }
    return sum_w > 0 ? (float)(sum_s / sum_w) : 0.0f;
}

static int image_ok(const mdi_image *m) {
    return m && m->width > 0 && m->height > 0 && (m->nbuckets == 32 || m->nbuckets == 64) &&
           m->bucket_size > 0 && m->offset && m->count && m->mask;
}

mdi_status mdi_shadow(const mdi_image *mdi, const mdi_view *light, const mdi_shadow_params *params,
                      const float *weights, const mdi_receiver *receivers, const uint64_t *ids,
                      int64_t n, float *shadow, int nthreads) {
    if (!image_ok(mdi) || !light || !params || !weights || params->n < 1 || params->n > 64 ||
        !(params->bias_max >= params->bias_min) || params->bias_min < 0 || n < 0 ||
        params->method < MDI_METHOD_MDI || params->method > MDI_METHOD_PCSS ||
        !(params->pcf_radius >= 0) ||
        (n > 0 && (!receivers || !ids || !shadow)) || light->width != mdi->width ||
        light->height != mdi->height)
        return MDI_ERR_ARGUMENT;
    or_pyramid pyr;
    mdi_status st = or_pyramid_build(&pyr, mdi, nthreads);
    if (st != MDI_OK) return st;
    shade_ctx c = {mdi, light, params, weights, &pyr, params->tan_half_angle / light->pixel_x,
                   params->tan_half_angle / light->pixel_y};
    float (*method)(const shade_ctx *, const mdi_receiver *, uint64_t) =
        params->method == MDI_METHOD_NOBUCKETS ? shade_nobuckets
        : params->method == MDI_METHOD_PCF     ? shade_pcf
        : params->method == MDI_METHOD_PCSS    ? shade_pcss
                                               : shade_mdi;
#pragma omp parallel for schedule(dynamic, 64) num_threads(mdi_threads(nthreads))
    for (int64_t i = 0; i < n; ++i) shadow[i] = method(&c, &receivers[i], ids[i]);
    or_pyramid_free(&pyr);
    return MDI_OK;
}
