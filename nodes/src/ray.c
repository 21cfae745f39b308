/* ray.c: a correlated shadow ray through the MDI's buckets (§3.2), and through the sides of its
 * voxel-like slabs (§5).
 *
 * The ray of a sample at (sx, sy), depth zs, toward light point (su, sv) crosses boundary k at
 * (sx + o_k + su g_k, sy + o'_k + sv g'_k) (parallel: g_k = (zs - d_k) tan and no offset, finite:
 * the receiver's growth and the offset of its crossings' centre, shade_growth); in
 * bucket k it runs between its crossings of boundaries k + 1 and k, a straight segment on the MDI
 * screen. The paper tests bits k-1 and k at each crossing pixel; with slab sides every layered
 * depth pixel of each run is tested for bit k (short runs over their bounding box, long ones by a
 * 2-D DDA), which is the same test wherever a run stays inside a pixel.
 *
 * The slab sides are there for surfaces steep in the MDI, whose band in a bucket is narrower than
 * the ray's run; a surface of slope s buckets a pixel holds the bucket over about 1 / s pixels.
 * With the MDI's steep masks, a run of 2 to 4 pixel steps tests every surface at its middle pixel
 * and only the steep ones (a band narrower than 4 pixels) at the others: a leaf under a wide light
 * is rounded to its bucket's middle depth, where testing it along the whole run would widen it by
 * the run's length, and a wall still stops every ray that crosses it. */
#include <math.h>
#include <stdlib.h>

#include "shade.h"

/* Where the ray of sample (sx, sy) toward light point (su, sv) crosses boundary k. */
static inline void crossing(const shade_ctx *c, double sx, double sy, double su, double sv,
                            double zs, int64_t k, const shade_growth *gr, double *x, double *y) {
    if (c->prm->perspective) {
        *x = sx + gr->ox[k] + su * gr->gx[k];
        *y = sy + gr->oy[k] + sv * gr->gy[k];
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

/* Does a run of `span` pixel steps test every surface at its middle pixel and only the steep
 * ones (mdi.h) at the others? Runs of 2 to 4 steps, where the MDI has steep masks: a surface
 * flatter than a quarter bucket a pixel holds the run's bucket over a band wider than the run. */
static inline int run_by_steepness(const shade_ctx *c, int64_t span) {
    return c->steep && span >= 2 && span <= 4;
}

/* Is pixel (x, y) inside the w x h image, with `test` set in its word? */
static inline int pixel_holds(const uint64_t *words, int64_t w, int64_t h, int64_t x, int64_t y,
                              uint64_t test) {
    return x >= 0 && y >= 0 && x < w && y < h && (words[y * w + x] & test);
}

/* Is `test` set in the word of a layered depth pixel the segment a -> b passes through (a 2-D
 * DDA)? `words` is the OR pyramid's level 0 (test: a bucket's bit) or the steep masks. */
static int walk_hits(const uint64_t *words, int64_t w, int64_t h, double ax, double ay, double bx,
                     double by, uint64_t test) {
    int64_t ix = mdi_ifloor(ax), iy = mdi_ifloor(ay);
    int64_t ex = mdi_ifloor(bx), ey = mdi_ifloor(by);
    double dx = bx - ax, dy = by - ay;
    int64_t stx = dx > 0 ? 1 : -1, sty = dy > 0 ? 1 : -1;
    double tdx = dx != 0.0 ? fabs(1.0 / dx) : INFINITY, tdy = dy != 0.0 ? fabs(1.0 / dy) : INFINITY;
    double tx = dx > 0   ? ((double)ix + 1.0 - ax) * tdx
                : dx < 0 ? (ax - (double)ix) * tdx
                         : INFINITY;
    double ty = dy > 0   ? ((double)iy + 1.0 - ay) * tdy
                : dy < 0 ? (ay - (double)iy) * tdy
                         : INFINITY;
    int64_t steps = llabs(ex - ix) + llabs(ey - iy);
    for (int64_t s = 0;; ++s) {
        if (pixel_holds(words, w, h, ix, iy, test)) return 1;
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

/* Runs at most this many pixel steps long are tested pixel by pixel over their bounding box
 * without asking the OR pyramid first. */
#define SHORT_RUN 4

/* Is `test` set in a layered depth pixel that the run a -> b (inside the image) passes through?
 * A segment is its line inside its bounding box, so the run passes a pixel of that box exactly
 * when the line meets the pixel's part of the box (the corners' sides of the line differ). Only
 * pixels holding the bit are looked at closer; most hold none. */
static inline int short_run_hits(const uint64_t *words, int64_t w, double ax, double ay, double bx,
                                 double by, uint64_t test) {
    double lx = mdi_min(ax, bx), hx = mdi_max(ax, bx), ly = mdi_min(ay, by), hy = mdi_max(ay, by);
    int64_t x0 = mdi_ifloor(lx), x1 = mdi_ifloor(hx), y0 = mdi_ifloor(ly), y1 = mdi_ifloor(hy);
    double dx = bx - ax, dy = by - ay;
    for (int64_t y = y0; y <= y1; ++y)
        for (int64_t x = x0; x <= x1; ++x) {
            if (!(words[y * w + x] & test)) continue;
            double rx0 = mdi_max(lx, (double)x) - ax, rx1 = mdi_min(hx, (double)x + 1.0) - ax;
            double ry0 = mdi_max(ly, (double)y) - ay, ry1 = mdi_min(hy, (double)y + 1.0) - ay;
            double f00 = rx0 * dy - ry0 * dx, f10 = rx1 * dy - ry0 * dx;
            double f01 = rx0 * dy - ry1 * dx, f11 = rx1 * dy - ry1 * dx;
            double lo = mdi_min(mdi_min(f00, f10), mdi_min(f01, f11));
            double hi = mdi_max(mdi_max(f00, f10), mdi_max(f01, f11));
            if (lo <= 0.0 && hi >= 0.0) return 1;
        }
    return 0;
}

/* The same, culled by the OR pyramid (`bit`: the bucket's bit, of which `test` in `words` is
 * the same bit or its steep one): a segment whose bounding box holds no `bit` is skipped, a
 * long one is halved until its pieces are short enough to walk. */
static int segment_hits(const or_pyramid *pyr, uint64_t bit, const uint64_t *words, uint64_t test,
                        double ax, double ay, double bx, double by) {
    int64_t x0 = mdi_ifloor(mdi_min(ax, bx)), x1 = mdi_ifloor(mdi_max(ax, bx));
    int64_t y0 = mdi_ifloor(mdi_min(ay, by)), y1 = mdi_ifloor(mdi_max(ay, by));
    if (!(or_pyramid_query(pyr, x0, y0, x1, y1) & bit)) return 0;
    if ((x1 - x0) + (y1 - y0) <= 8)
        return walk_hits(words, pyr->width[0], pyr->height[0], ax, ay, bx, by, test);
    double mx = 0.5 * (ax + bx), my = 0.5 * (ay + by);
    return segment_hits(pyr, bit, words, test, ax, ay, mx, my) ||
           segment_hits(pyr, bit, words, test, mx, my, bx, by);
}

/* A run of `span` >= 2 pixel steps, a -> n, from pixel (ix0, iy0) to (ix1, iy1): is `test` set
 * in `words` at a layered depth pixel it passes through (the pyramid's `bit` culls)? Short runs
 * inside the image by their bounding box, others clipped to the image and culled by the
 * pyramid. */
MDI_ALWAYS_INLINE static inline int run_hits(const shade_ctx *c, const uint64_t *words,
                                             uint64_t test, uint64_t bit, double ax, double ay,
                                             double nx, double ny, int64_t ix0, int64_t iy0,
                                             int64_t ix1, int64_t iy1, int64_t span) {
    int64_t w = c->mdi->width, h = c->mdi->height;
    double fw = (double)w, fh = (double)h;
    int inside =
        ix0 >= 0 && iy0 >= 0 && ix1 >= 0 && iy1 >= 0 && ix0 < w && iy0 < h && ix1 < w && iy1 < h;
    if (inside && span <= SHORT_RUN) return short_run_hits(words, w, ax, ay, nx, ny, test);
    if (!inside) {
        if (!clip_segment(fw, fh, &ax, &ay, &nx, &ny)) return 0;
        /* A run on the right or bottom edge of the image clips to x = w: step inside. */
        ax = mdi_min(ax, fw - 0.5);
        nx = mdi_min(nx, fw - 0.5);
        ay = mdi_min(ay, fh - 0.5);
        ny = mdi_min(ny, fh - 0.5);
    }
    return segment_hits(c->pyr, bit, words, test, ax, ay, nx, ny);
}

/* §3.2, and §5's voxel-like slabs: the ray from the sample (bucket bs) toward the light, tested
 * in buckets bs - 2 .. 0 (the receiver's own two buckets are the z-test's), farthest first.
 * Inside bucket k it runs from its crossing of boundary k + 1 to its crossing of boundary k.
 * With slab sides, bit k is tested at every layered depth pixel of that run; without, only the
 * paper's two bits at each crossing pixel. The two agree wherever a run stays within one pixel.
 * This walks the buckets of `todo` one by one; it returns 1 + a bucket that blocks, 0 for none.
 */
static int ray_buckets_hit(const shade_ctx *c, double sx, double sy, double su, double sv,
                           double zs, uint64_t todo, const shade_growth *gr) {
    const mdi_image *m = c->mdi;
    const uint64_t *mask = c->pyr->level[0];
    int64_t w = m->width, h = m->height;
    int64_t far_k = -1;
    double fx = 0.0, fy = 0.0;
    /* Bits owed by one layered depth pixel: runs that stay in a pixel (most of them, under a
     * small light) are tested together, one read for several buckets. */
    int64_t cur = -1;
    uint64_t owed = 0;
#define OWE(ix, iy, bits)                                                                       \
    do {                                                                                        \
        int64_t idx_ = ((ix) >= 0 && (iy) >= 0 && (ix) < w && (iy) < h) ? (iy) * w + (ix) : -1; \
        if (idx_ == cur) {                                                                      \
            owed |= (bits);                                                                     \
        } else {                                                                                \
            if (cur >= 0 && (mask[cur] & owed)) return 1 + __builtin_ctzll(mask[cur] & owed);   \
            cur = idx_;                                                                         \
            owed = (bits);                                                                      \
        }                                                                                       \
    } while (0)
    while (todo) {
        int k = 63 - __builtin_clzll(todo);
        todo &= ~(1ULL << k);
        uint64_t bit = 1ULL << k;
        double nx, ny, ax, ay;
        if (far_k != k + 1) crossing(c, sx, sy, su, sv, zs, k + 1, gr, &fx, &fy);
        crossing(c, sx, sy, su, sv, zs, k, gr, &nx, &ny);
        ax = fx;
        ay = fy;
        far_k = k; /* this run's near end is the next (nearer) bucket's far end */
        fx = nx;
        fy = ny;
        int64_t ix0 = mdi_ifloor(ax), iy0 = mdi_ifloor(ay), ix1 = mdi_ifloor(nx),
                iy1 = mdi_ifloor(ny);
        int64_t span = llabs(ix1 - ix0) + llabs(iy1 - iy0);
        if (!c->prm->slab_sides || span <= 1) {
            /* The paper's test (bit k at the pixels of boundaries k + 1 and k), which is also
             * every pixel of a run that reaches no further than a neighbour. */
            OWE(ix0, iy0, bit);
            OWE(ix1, iy1, bit);
            continue;
        }
        const uint64_t *words = mask;
        uint64_t test = bit;
        if (run_by_steepness(c, span)) { /* every surface at the middle, steep ones on the run */
            int64_t mx = mdi_ifloor(0.5 * (ax + nx)), my = mdi_ifloor(0.5 * (ay + ny));
            OWE(mx, my, bit);
            words = c->steep;
            test = bit << c->steep_shift;
        }
        if (run_hits(c, words, test, bit, ax, ay, nx, ny, ix0, iy0, ix1, iy1, span)) return 1 + k;
    }
#undef OWE
    return cur >= 0 && (mask[cur] & owed) ? 1 + __builtin_ctzll(mask[cur] & owed) : 0;
}

/* Rays whose path crosses more than this many pixels are first split by bucket ranges, each
 * culled by the OR of its bounding box (a ray-level hierarchy: a lit ray through sparse geometry
 * costs a few queries instead of a run per bucket). */
#define RAY_SPLIT_PIXELS 8

/* Rays with at most this many buckets to test skip the hierarchy: the culling of `live` is exact
 * over the filter, so a path query rarely removes one of a few buckets (measured on the
 * production, forest and closed-room stages). */
#define RAY_DIRECT_BUCKETS 4

/* The buckets `todo` (a contiguous-ish set) of one ray, culled by the OR pyramid over the
 * bounding box of the ray's path through them, halved until short. The same answer as
 * ray_buckets_hit over `todo` (1 + a blocking bucket, or 0): a cull only skips buckets whose
 * bit is nowhere on the path. */
static int ray_range_hit(const shade_ctx *c, double sx, double sy, double su, double sv, double zs,
                         uint64_t todo, const shade_growth *gr) {
    if (!todo) return 0;
    int lo = __builtin_ctzll(todo), hi = 63 - __builtin_clzll(todo);
    double ax, ay, bx, by;
    crossing(c, sx, sy, su, sv, zs, hi + 1, gr, &ax, &ay);
    crossing(c, sx, sy, su, sv, zs, lo, gr, &bx, &by);
    int64_t x0 = mdi_ifloor(mdi_min(ax, bx)), x1 = mdi_ifloor(mdi_max(ax, bx));
    int64_t y0 = mdi_ifloor(mdi_min(ay, by)), y1 = mdi_ifloor(mdi_max(ay, by));
    if (lo == hi || (x1 - x0) + (y1 - y0) <= RAY_SPLIT_PIXELS)
        return ray_buckets_hit(c, sx, sy, su, sv, zs, todo, gr);
    uint64_t q = or_pyramid_query(c->pyr, x0, y0, x1, y1) & todo;
    if (!q) return 0;
    /* Every bucket may be there (dense geometry): halving would only add queries. */
    if (q == todo) return ray_buckets_hit(c, sx, sy, su, sv, zs, todo, gr);
    /* Halve by bucket index; the far half (nearer the receiver) first. */
    int mid = (lo + hi + 1) / 2;
    uint64_t far = q & ~((1ULL << mid) - 1), near = q & ((1ULL << mid) - 1);
    int hit = ray_range_hit(c, sx, sy, su, sv, zs, far, gr);
    return hit ? hit : ray_range_hit(c, sx, sy, su, sv, zs, near, gr);
}

/* Does the ray's run in bucket k block (ray_buckets_hit over bucket k alone)? Its crossings are
 * found once and the pixel whose every surface every form of the test looks at is read first:
 * the pixel of its crossing of boundary k + 1, or, for a run tested by steepness, its middle
 * pixel. Under a canopy that pixel answers most blocked rays. */
MDI_ALWAYS_INLINE static inline int ray_bucket_hit(const shade_ctx *c, double sx, double sy,
                                                   double su, double sv, double zs, int64_t k,
                                                   const shade_growth *gr) {
    const uint64_t *mask = c->pyr->level[0];
    int64_t w = c->mdi->width, h = c->mdi->height;
    uint64_t bit = 1ULL << k;
    double ax, ay, nx, ny;
    crossing(c, sx, sy, su, sv, zs, k + 1, gr, &ax, &ay);
    crossing(c, sx, sy, su, sv, zs, k, gr, &nx, &ny);
    int64_t ix0 = mdi_ifloor(ax), iy0 = mdi_ifloor(ay), ix1 = mdi_ifloor(nx), iy1 = mdi_ifloor(ny);
    int64_t span = llabs(ix1 - ix0) + llabs(iy1 - iy0);
    int by_steepness = run_by_steepness(c, span);
    int64_t fx = by_steepness ? mdi_ifloor(0.5 * (ax + nx)) : ix0;
    int64_t fy = by_steepness ? mdi_ifloor(0.5 * (ay + ny)) : iy0;
    if (pixel_holds(mask, w, h, fx, fy, bit)) return 1;
    if (!c->prm->slab_sides || span <= 1) /* the paper's two pixels */
        return pixel_holds(mask, w, h, ix1, iy1, bit);
    /* By steepness the middle pixel was read for every surface: the rest for the steep ones. */
    const uint64_t *words = by_steepness ? c->steep : mask;
    uint64_t test = by_steepness ? bit << c->steep_shift : bit;
    return run_hits(c, words, test, bit, ax, ay, nx, ny, ix0, iy0, ix1, iy1, span);
}

/* §3.2, and §5's voxel-like slabs: the ray from the sample (bucket bs) toward the light, tested
 * in buckets bs - 2 .. 0 (the receiver's own two buckets are the z-test's). `live` holds the
 * buckets whose own filter holds their bit (the culling). A ray is blocked when any of its
 * buckets blocks it, so the order they are tested in changes the cost, never the answer: the
 * bucket that blocked the last blocked ray (`*hint`, kept across the samples and receivers of a
 * thread) is tested first, because under a canopy its neighbours are blocked in the same slab.
 */
int shade_ray_blocked(const shade_ctx *c, double sx, double sy, double su, double sv, double zs,
                      int64_t bs, uint64_t live, const shade_growth *gr, int *hint) {
    if (bs < 2) return 0;
    uint64_t todo = live & ((1ULL << (bs - 1)) - 1);
    if (*hint >= 0 && (todo >> *hint & 1)) {
        if (ray_bucket_hit(c, sx, sy, su, sv, zs, *hint, gr)) return 1;
        todo &= ~(1ULL << *hint);
    }
    if (!todo) return 0;
    int hit;
    if (!(todo & (todo - 1))) { /* one bucket left */
        int k = __builtin_ctzll(todo);
        hit = ray_bucket_hit(c, sx, sy, su, sv, zs, k, gr) ? 1 + k : 0;
    } else {
        hit = mdi_bits_at_most(todo, RAY_DIRECT_BUCKETS)
                  ? ray_buckets_hit(c, sx, sy, su, sv, zs, todo, gr)
                  : ray_range_hit(c, sx, sy, su, sv, zs, todo, gr);
    }
    if (hit) *hint = hit - 1;
    return hit != 0;
}
