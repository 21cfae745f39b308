/* shade.h: what the paper's node (shadow.c) and its baselines (baselines.c) share. */
#ifndef MDI_SHADE_H
#define MDI_SHADE_H

#include <math.h>

#include "cull.h"

/* A receiver's grid of m x m jittered samples: the call's n x n, or a coarser one for a fragment
 * of partial coverage (mdi_coverage_samples), with the filter weights resampled to it. */
typedef struct shade_grid {
    int64_t n;            /* samples per axis */
    double inv_n;         /* 1 / n: cell size in [0, 1] */
    const float *weights; /* n x n, row-major */
} shade_grid;

/* A layered depth pixel's last two depths: `last` (+inf when it is empty) and `prev`, the one
 * before it (-inf when there is none). A receiver on the farthest surface there (the ground,
 * mostly) settles its z-test from these alone, without a search of the depth list. */
typedef struct depth_tail {
    float prev, last;
} depth_tail;

typedef struct shade_ctx {
    const mdi_image *mdi;
    const mdi_view *light;
    const mdi_shadow_params *prm;
    const or_pyramid *pyr;
    double tan_x, tan_y;     /* parallel: lateral MDI pixels per unit of depth toward the light */
    int any_weight;          /* some filter weight > 0 (else every receiver is 0) */
    const shade_grid *grid;  /* grid[m - 1]: the m x m grid, m = 1 .. n */
    double inv_boundary[65]; /* 1 / depth of boundary k where it is > 0, else 0 */
    double inv_bucket_size;  /* 1 / D, as the MDI's bitmasks were built with */
    or_squares *squares;     /* the exact OR's squares, built on demand (cull.h) */
    const uint64_t *steep;   /* the steep masks (mdi.h), NULL without them or slab sides: */
    int steep_shift;         /* bucket k's steep bit is bit k + steep_shift of steep[p] */
    int fixed_axes;          /* the light's half axes are the same for every receiver: */
    double ex[3], ey[3];     /* these (all but a spherical light's) */
    const depth_tail *tail;  /* per layered depth pixel (shadow.c:depth_tails_build); MDI only */
} shade_ctx;

static inline int64_t bucket_of(const shade_ctx *c, double d) {
    return mdi_bucket(d, c->mdi->bucket_base, c->inv_bucket_size, c->mdi->nbuckets);
}

static inline double boundary(const mdi_image *m, int64_t k) {
    return m->bucket_base + (double)k * m->bucket_size;
}

/* The receiver's tangent-plane depth at the centre of layered depth pixel (ix, iy). */
static inline double shade_plane_at(const mdi_receiver *r, int64_t ix, int64_t iy) {
    return r->z + r->gx * ((double)ix + 0.5 - r->x) + r->gy * ((double)iy + 0.5 - r->y);
}

/* Index of the first depth >= v in the sorted run d[0 .. n). */
static inline int32_t lower_bound(const float *d, int32_t n, double v) {
    int32_t lo = 0, hi = n;
    while (lo < hi) {
        int32_t mid = lo + (hi - lo) / 2;
        if ((double)d[mid] < v)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* The light point of sample (su, sv) relative to the light centre, in light space: +x for su > 0
 * and -y for sv > 0, because MDI rows run downward. Parallel lights give a direction instead. */
typedef struct light_axes {
    double ex[3], ey[3]; /* the light's half axes as the receiver sees them */
    /* The ray toward (su, sv) leaves above the receiver's tangent plane where
     * su hu - sv hv + h0 > 0 (the direction's dot product with the normal, linear in su, sv). */
    double hu, hv, h0;
} light_axes;

/* One of the n x n jittered samples (§3.1): its place (su, sv) in [-1, 1]^2, its position on a
 * footprint of half sizes (hx, hy) around the receiver, its depth bias and filter weight. */
typedef struct shade_sample {
    double su, sv, sx, sy, bias, w;
} shade_sample;

/* A sample's depth bias for the jitter jb in [0, 1): the largest any sample gets is
 * shade_bias(p, MDI_RNG_UNIFORM3_MAX), as rounded. */
static inline double shade_bias(const mdi_shadow_params *p, double jb) {
    return p->bias_min + jb * (p->bias_max - p->bias_min);
}

/* Independent rays (mdi_shadow_params.independent_rays): the sample in cell (i, j) of the
 * transformed pixel aims at light cell ((i + j + s) mod n, (2 i + j + t) mod n), a lattice that
 * pairs every cell once (its matrix has determinant -1, so for any n), shifted by (s, t) per
 * receiver, and jittered there from a stream of its own. A random shuffle of the cells instead
 * measured 0.038 on the slats of test_node_truth, the lattice 0.032 (correlated: 0.060). */
typedef struct shade_pairing {
    int64_t s, t;
    mdi_rng rng;
} shade_pairing;

static inline shade_pairing shade_pairing_begin(uint64_t seed, uint64_t id, int64_t n) {
    shade_pairing pr;
    pr.rng = mdi_rng_seed(seed ^ 0x2545f4914f6cdd1dULL, id);
    double a, b, unused;
    mdi_rng_uniform3(&pr.rng, &a, &b, &unused);
    pr.s = (int64_t)(a * (double)n); /* a < 1: 0 .. n - 1 */
    pr.t = (int64_t)(b * (double)n);
    return pr;
}

/* Draw sample (i, j) of grid g, on the parallelogram of half axes (ux, uy), (vx, vy) about the
 * receiver (the transformed pixel: the receiver's own axes; a box: (hx, 0), (0, hy)), its ray
 * toward light cell (i, j) (the paper's correlated rays) or the one `pair` gives it (NULL: the
 * paper's); the filter weight is the light cell's. Every sample's numbers are drawn, used or
 * not, so that the streams never shift; returns 0 for a sample of zero weight (skipped, as the
 * paper does). (su, sv) is the light point. */
static inline int shade_draw(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r,
                             mdi_rng *rng, int64_t i, int64_t j, double ux, double uy, double vx,
                             double vy, shade_pairing *pair, shade_sample *s) {
    const mdi_shadow_params *p = c->prm;
    double ju, jv, jb, lu = 0.0, lv = 0.0, unused;
    mdi_rng_uniform3(rng, &ju, &jv, &jb);
    int64_t n = g->n, li = i, lj = j;
    if (pair) {
        mdi_rng_uniform3(&pair->rng, &lu, &lv, &unused);
        li = (i + j + pair->s) % n;
        lj = (2 * i + j + pair->t) % n;
    }
    s->w = g->weights[lj * n + li];
    if (!(s->w > 0)) return 0;
    double pu = 2.0 * (((double)i + ju) * g->inv_n) - 1.0;
    double pv = 2.0 * (((double)j + jv) * g->inv_n) - 1.0;
    s->sx = r->x + pu * ux + pv * vx;
    s->sy = r->y + pu * uy + pv * vy;
    if (pair) {
        s->su = 2.0 * (((double)li + lu) * g->inv_n) - 1.0;
        s->sv = 2.0 * (((double)lj + lv) * g->inv_n) - 1.0;
    } else {
        s->su = pu;
        s->sv = pv;
    }
    s->bias = shade_bias(p, jb);
    return 1;
}

/* §3.4 self-shadow z-test at the sample's layered depth pixel (real depths, buckets bs, bs-1). */
int shade_self_shadowed(const shade_ctx *c, const mdi_receiver *r, double sx, double sy,
                        double bias, int64_t bs);

/* A receiver's rays toward a finite light at each bucket boundary k, in MDI pixels (§3.5): the
 * ray of sample (sx, sy) toward light point (su, sv) crosses boundary k at
 * (sx + ox[k] + su gx[k], sy + oy[k] + sv gy[k]). gx, gy: the growth; ox, oy: where the
 * crossings' centre lies off the sample, second order in the light's size (off the light's
 * axis the rays toward its near and far edges cross a shell unequally far from the receiver:
 * a 4 x 4 light 1.2 above the ground had put a halo of shadow far outside the penumbra). */
typedef struct shade_growth {
    double gx[65], gy[65], ox[65], oy[65];
} shade_growth;

/* ray.c: is the ray of a sample (bucket bs, depth zs) toward light point (su, sv) blocked in
 * buckets 0 .. bs - 2 of `live`? gr: the growth at each boundary (finite lights). *hint (a
 * bucket, or -1) is tested first and becomes the bucket that blocked: it orders the tests, the
 * answer does not depend on it. */
int shade_ray_blocked(const shade_ctx *c, double sx, double sy, double su, double sv, double zs,
                      int64_t bs, uint64_t live, const shade_growth *gr, int *hint);

/* The light's half axes as receiver r sees them (a direction offset for parallel lights). */
static inline light_axes shade_axes(const shade_ctx *c, const mdi_receiver *r) {
    const mdi_shadow_params *p = c->prm;
    light_axes a;
    if (c->fixed_axes) {
        for (int i = 0; i < 3; ++i) {
            a.ex[i] = c->ex[i];
            a.ey[i] = c->ey[i];
        }
    } else {
        double q[3] = {r->lx, r->ly, r->lz};
        mdi_light_half_axes(q, p->half_x, p->half_y, (int)p->spherical, a.ex, a.ey);
    }
    const double n[3] = {r->nx, r->ny, r->nz}, l[3] = {r->lx, r->ly, r->lz};
    a.hu = mdi_dot3(a.ex, n);
    a.hv = mdi_dot3(a.ey, n);
    a.h0 = p->perspective ? -mdi_dot3(l, n) : r->nz; /* toward a parallel light is +z */
    return a;
}

/* Does the ray toward light point (su, sv) leave above the receiver's tangent plane? */
static inline int shade_above_horizon(const light_axes *a, double su, double sv) {
    return su * a->hu - sv * a->hv + a->h0 > 0.0;
}

/* A thread's memory of its last culling answers: neighbouring receivers ask nearly the same
 * questions. Per question slot (bucket k's filter: slot k; its quadrant q: slot 64 + 4 k + q), a
 * rectangle known to hold no bit k and a layered depth pixel known to hold it. Answers stay exact
 * whatever it holds, so outputs do not depend on which thread shaded which receiver. */
#define SHADE_MEMO_SLOTS (64 * 5)
#define SHADE_FRONT_BITS 10
#define SHADE_FRONT_SLOTS (1 << SHADE_FRONT_BITS) /* 4096 and 16384 measured the same */
typedef struct shade_memo {
    int64_t empty[SHADE_MEMO_SLOTS][4]; /* x0, y0, x1, y1 (inclusive); x0 > x1 when none */
    int64_t seen[SHADE_MEMO_SLOTS][2];  /* x, y; -1 when none */
    mdi_shadow_counts counts;           /* and how the thread's receivers were decided */
    int last_quiet; /* the thread's last receiver past the horizon test had no live bucket */
    int hint;       /* the bucket that blocked the thread's last blocked ray (-1: none yet) */
    int64_t cells;  /* pyramid cells searched, not yet told to the squares */
    /* A rectangle around the last receivers' reach and the OR of its bitmasks (a superset of
     * the OR of any reach inside it), kept while it holds no bucket that those rays test. */
    int64_t reach_box[4]; /* x0 > x1 while none */
    uint64_t reach_bits;
    /* The z-test's depth lookups (the first depth of a layered depth pixel at or behind a
     * bucket's lower boundary), by pixel and bucket, direct-mapped: neighbouring receivers'
     * footprints share most of their pixels. key 0: empty. */
    uint64_t front_key[SHADE_FRONT_SLOTS];
    float front[SHADE_FRONT_SLOTS];
} shade_memo;

void shade_memo_init(shade_memo *m);

/* One receiver's occluded fraction over grid g, by method; each counts the path it took in
 * memo->counts (the baselines use no culling memo, and count every receiver as sampled). */
typedef float (*shade_method)(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r,
                              uint64_t id, shade_memo *memo);
float shade_mdi(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                shade_memo *memo);
float shade_nobuckets(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                      shade_memo *memo);
float shade_pcf(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                shade_memo *memo);
float shade_pcss(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                 shade_memo *memo);

#endif /* MDI_SHADE_H */
