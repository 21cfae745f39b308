/* shadow.c: the node, the paper's Fig. 5 for every receiver.
 *
 *   Find the bucket b that holds the receiver;
 *   for each of the n x n jittered samples over its footprint:
 *     draw a depth bias (it may move the sample to bucket b - 1);
 *     self-shadow: a depth pixel of bucket b or b - 1, in front of the receiver's plane at the
 *       sample's layered depth pixel, shadows it (real depths: the receiver's own bit would hit);
 *     a ray that leaves below the receiver's own tangent plane is shadowed by the receiver;
 *     else trace the correlated ray toward the light point (u, v) through the buckets between
 *       the receiver's two and the light (ray.c: every voxel it passes, or the paper's two bits
 *       at each boundary crossing);
 *   return the weighted fraction of shadowed rays.
 *
 * The bitmasks the rays can reach are ORed first (§3.2), through a pyramid of ORed bitmasks so
 * that the query costs four reads whatever the reach; buckets whose bit is clear under their own
 * filter (searched exactly down the pyramid, the answers remembered per thread) are never
 * visited. Two exact shortcuts skip the samples: nothing can shadow the
 * receiver (lit), or every ray is certainly blocked (umbra, from the AND pyramid). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "shade.h"

/* Slack on a filter's half size, in layered depth pixels: far above the rounding of the
 * crossings (|x| < 1e5, eps 1e-16), so a run's pixels never fall outside its filter. */
#define FILTER_SLACK 1e-6

/* Half size of the samples' crossings of boundary k about their centre (filter_centre): the
 * footprint and the growth at boundary k (|su|, |sv| <= 1). */
static inline void filter_half(const shade_ctx *c, const mdi_receiver *r, int64_t k,
                               const shade_growth *gr, double *hx, double *hy) {
    if (c->prm->perspective) {
        *hx = gr->gx[k];
        *hy = gr->gy[k];
    } else {
        *hx = mdi_max(r->z - boundary(c->mdi, k), 0.0) * c->tan_x;
        *hy = mdi_max(r->z - boundary(c->mdi, k), 0.0) * c->tan_y;
    }
    *hx += r->fx + FILTER_SLACK;
    *hy += r->fy + FILTER_SLACK;
}

/* The offset of the centre of the samples' crossings of boundary k from the receiver: none
 * toward a parallel light, the growth's offset toward a finite one (shade_growth). */
static inline void filter_centre(const shade_ctx *c, int64_t k, const shade_growth *gr, double *ox,
                                 double *oy) {
    int finite = c->prm->perspective != 0;
    *ox = finite ? gr->ox[k] : 0.0;
    *oy = finite ? gr->oy[k] : 0.0;
}

/* The layered depth pixels within half sizes (hx, hy) of the receiver moved by (ox, oy),
 * {x0, y0, x1, y1} inclusive (not clipped). */
static inline void half_box(const mdi_receiver *r, double ox, double oy, double hx, double hy,
                            int64_t box[4]) {
    box[0] = mdi_ifloor(r->x + ox - hx);
    box[1] = mdi_ifloor(r->y + oy - hy);
    box[2] = mdi_ifloor(r->x + ox + hx);
    box[3] = mdi_ifloor(r->y + oy + hy);
}

/* The layered depth pixels of bucket k's filter: the crossings of boundaries k and k + 1,
 * between which every sample's run inside bucket k lies. Toward a parallel light the filter of
 * k holds that of k + 1 (the growth widens toward the light, about one centre); toward a finite
 * one, whose crossings' centres move with the boundary, it is the box of both. */
static inline void filter_box(const shade_ctx *c, const mdi_receiver *r, int64_t k,
                              const shade_growth *gr, int64_t box[4]) {
    double hx, hy, ox, oy;
    filter_half(c, r, k, gr, &hx, &hy);
    filter_centre(c, k, gr, &ox, &oy);
    half_box(r, ox, oy, hx, hy, box);
    if (!c->prm->perspective) return;
    double kx, ky, px, py;
    int64_t near[4];
    filter_half(c, r, k + 1, gr, &kx, &ky);
    filter_centre(c, k + 1, gr, &px, &py);
    half_box(r, px, py, kx, ky, near);
    box[0] = box[0] < near[0] ? box[0] : near[0];
    box[1] = box[1] < near[1] ? box[1] : near[1];
    box[2] = box[2] > near[2] ? box[2] : near[2];
    box[3] = box[3] > near[3] ? box[3] : near[3];
}

void shade_memo_init(shade_memo *m) {
    for (int k = 0; k < SHADE_MEMO_SLOTS; ++k) {
        const int64_t none[4] = {1, 0, 0, 0}; /* x0 > x1: holds no rectangle */
        memcpy(m->empty[k], none, sizeof none);
        m->seen[k][0] = m->seen[k][1] = -1;
    }
    memset(&m->counts, 0, sizeof m->counts);
    m->last_quiet = 1;
    m->hint = -1;
    m->cells = 0;
    m->reach_box[0] = 1;
    m->reach_box[1] = m->reach_box[2] = m->reach_box[3] = 0;
    m->reach_bits = 0;
    memset(m->front_key, 0, sizeof m->front_key);
}

/* A rectangle asked about is first widened by this much of its size (and 2 pixels) so that an
 * empty answer covers the next receivers' rectangles too. */
#define MEMO_WIDEN 0.5

/* Pyramid cells a thread searches before it tells the squares (one atomic add per batch). */
#define CELLS_BATCH 4096

/* Does rectangle a = {x0, y0, x1, y1} (inclusive) lie within b? */
static inline int rect_within(const int64_t a[4], const int64_t b[4]) {
    return a[0] >= b[0] && a[2] <= b[2] && a[1] >= b[1] && a[3] <= b[3];
}

/* Rectangle a widened by MEMO_WIDEN of its size and 2 pixels, clipped to the image. */
MDI_ALWAYS_INLINE static inline void rect_widened(const or_pyramid *p, const int64_t a[4],
                                                  int64_t out[4]) {
    int64_t wx = 2 + (int64_t)(MEMO_WIDEN * (double)(a[2] - a[0]));
    int64_t wy = 2 + (int64_t)(MEMO_WIDEN * (double)(a[3] - a[1]));
    or_pyramid_clip(p, a[0] - wx, a[1] - wy, a[2] + wx, a[3] + wy, out);
}

/* A rectangle whose exact OR is known (a squares answer): a rectangle inside it holds no bit
 * that it lacks. The filters of one receiver are nested (the growth widens toward the light),
 * so asking them widest first lets one answer settle the narrower filters' buckets. */
typedef struct known_or {
    int64_t box[4]; /* clipped; x0 > x1 while none is known */
    uint64_t bits;
} known_or;

static inline void known_or_init(known_or *k) {
    k->box[0] = 1;
    k->box[1] = k->box[2] = k->box[3] = 0;
    k->bits = 0;
}

/* Does `known` say that the (clipped) rectangle `own` holds no `bit`? */
static inline int known_absent(const known_or *k, const int64_t own[4], uint64_t bit) {
    return !(k->bits & bit) && rect_within(own, k->box);
}

/* Does the rectangle `box` hold `bit` anywhere (the paper's culling, exact)? `known` (or NULL)
 * answers a rectangle inside its own that lacks the bit; then the memo's `slot`, when its pixel
 * lies in the rectangle or its empty rectangle holds it; then the squares once they are built
 * (their answer becomes `known`); before, the pyramid, on a widened rectangle first. */
static int bucket_live_in(const shade_ctx *c, shade_memo *memo, int64_t slot, uint64_t bit,
                          int64_t bx0, int64_t by0, int64_t bx1, int64_t by1, known_or *known) {
    const or_pyramid *p = c->pyr;
    int64_t own[4], big[4], px, py;
    or_pyramid_clip(p, bx0, by0, bx1, by1, own);
    int64_t x0 = own[0], y0 = own[1], x1 = own[2], y1 = own[3];
    if (x0 > x1 || y0 > y1) return 0;
    if (known && known_absent(known, own, bit)) return 0;
    const int64_t *e = memo->empty[slot], *s = memo->seen[slot];
    if (s[0] >= x0 && s[0] <= x1 && s[1] >= y0 && s[1] <= y1) return 1;
    if (rect_within(own, e)) return 0;
    uint64_t v;
    if (or_squares_query(c->squares, x0, y0, x1, y1, &v)) {
        if (!(v & bit)) memcpy(memo->empty[slot], own, sizeof own);
        if (known) {
            memcpy(known->box, own, sizeof own);
            known->bits = v;
        }
        return (v & bit) != 0;
    }
    if (memo->cells >= CELLS_BATCH) {
        or_squares_note(c->squares, memo->cells);
        memo->cells = 0;
    }
    rect_widened(p, own, big);
    const int64_t *empty = big;
    if (or_pyramid_find(p, big[0], big[1], big[2], big[3], bit, &px, &py, &memo->cells)) {
        if ((px >= x0 && px <= x1 && py >= y0 && py <= y1) ||
            or_pyramid_find(p, x0, y0, x1, y1, bit, &px, &py, &memo->cells)) {
            memo->seen[slot][0] = px;
            memo->seen[slot][1] = py;
            return 1;
        }
        empty = own;
    }
    memcpy(memo->empty[slot], empty, sizeof big);
    return 0;
}

/* The same for box = {x0, y0, x1, y1}, its corners read one by one: the box was just stored
 * that way, and a wider load of it would wait for the stores to land. */
MDI_ALWAYS_INLINE static inline int bucket_live(const shade_ctx *c, shade_memo *memo, int64_t slot,
                                                uint64_t bit, const int64_t box[4],
                                                known_or *known) {
    return bucket_live_in(c, memo, slot, bit, box[0], box[1], box[2], box[3], known);
}

/* Footprints of at most this many layered depth pixels get the z-test's table. */
#define ZTEST_TABLE_PIXELS 36

/* §3.4's z-test answered once per layered depth pixel of the footprint for the samples' two
 * possible buckets b_lo and b_lo + 1 (every sample lies in the footprint): the first depth at or
 * behind the bucket's lower boundary where its two bits allow one (else +inf), and the
 * receiver's plane depth there. A sample is self-shadowed exactly when that depth is in front
 * of both the bucket's upper boundary and the plane less its bias, as shade_self_shadowed says. */
typedef struct ztest_table {
    int valid; /* 0: footprint too large or the bias spans more buckets (test each sample) */
    int nb;    /* buckets tabled: b_lo, and b_lo + 1 when the bias reaches it */
    int every; /* every pixel and bucket hits even under the largest bias: every sample does */
    int64_t x0, y0, w, h, b_lo;
    double upper[2];
    double front[ZTEST_TABLE_PIXELS][2], plane[ZTEST_TABLE_PIXELS];
} ztest_table;

/* The first depth of pixel idx at or behind bucket bs's lower boundary, when its bits of buckets
 * bs and bs - 1 allow one (the paper's bitmask shortcut); +inf otherwise. */
static double front_depth(const shade_ctx *c, int64_t idx, int64_t bs) {
    const mdi_image *m = c->mdi;
    uint64_t two = bs > 0 ? (3ULL << (bs - 1)) : 1ULL;
    if (!(c->pyr->level[0][idx] & two)) return INFINITY;
    const float *d = m->depth + m->offset[idx];
    int32_t n = m->count[idx];
    double lower = bs >= 2 ? boundary(m, bs - 1) : -INFINITY;
    int32_t i = lower_bound(d, n, lower);
    return i < n ? (double)d[i] : INFINITY;
}

/* front_depth(idx, bs) through the thread's memo: a float holds it exactly (a stored depth, or
 * +inf). */
static double front_depth_memo(const shade_ctx *c, shade_memo *memo, int64_t idx, int64_t bs) {
    uint64_t key = ((uint64_t)idx << 7 | (uint64_t)bs) + 1; /* bs < 64 */
    uint64_t h = (key * 0x9E3779B97F4A7C15ULL) >> (64 - SHADE_FRONT_BITS);
    if (memo->front_key[h] != key) {
        memo->front_key[h] = key;
        memo->front[h] = (float)front_depth(c, idx, bs);
    }
    return (double)memo->front[h];
}

/* Is the receiver on the last surface of a layered depth pixel whose tail is t? When its depth
 * before the last lies in front of `lower` (the lower boundary of the z-test's buckets), its
 * front depth there is the last depth or none, and when the last is not in front of `up` (the
 * plane less the bias) no sample there can hit: exact, one read where the search reads four
 * arrays (a NaN `lower` never settles). */
static inline int tail_misses(depth_tail t, double lower, double up) {
    return (double)t.prev < lower && (double)t.last >= up;
}

/* The upper end of the z-test's two buckets bs - 1, bs: boundary bs + 1 (none for the last). */
static inline double ztest_upper(const mdi_image *m, int64_t bs) {
    return bs + 1 < m->nbuckets ? boundary(m, bs + 1) : INFINITY;
}

/* §3.4: is a depth pixel of bucket bs or bs - 1 in front of the receiver plane (less the bias)
 * at the sample's layered depth pixel? */
int shade_self_shadowed(const shade_ctx *c, const mdi_receiver *r, double sx, double sy,
                        double bias, int64_t bs) {
    const mdi_image *m = c->mdi;
    int64_t ix = mdi_ifloor(sx), iy = mdi_ifloor(sy);
    if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) return 0;
    int64_t idx = iy * m->width + ix;
    double up = shade_plane_at(r, ix, iy) - bias;
    /* The footprints too large for the table ask here for every sample. */
    if (c->tail && bs >= 2 && c->prm->certificates &&
        tail_misses(c->tail[idx], boundary(m, bs - 1), up))
        return 0;
    return front_depth(c, idx, bs) < mdi_min(ztest_upper(m, bs), up);
}

/* Do the tails settle every pixel of [x0, x1] x [y0, y1] inside the image (as they do for most
 * receivers on the ground under a fence or a canopy's gaps)? Asked before the table is filled,
 * which a yes makes unneeded; stops at the first pixel they do not settle. */
static int tails_settle(const shade_ctx *c, const mdi_receiver *r, int64_t x0, int64_t y0,
                        int64_t x1, int64_t y1, double lower) {
    const mdi_image *m = c->mdi;
    for (int64_t iy = y0; iy <= y1; ++iy)
        for (int64_t ix = x0; ix <= x1; ++ix) {
            if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) continue; /* no depth */
            double up = shade_plane_at(r, ix, iy) - c->prm->bias_min;
            if (!tail_misses(c->tail[iy * m->width + ix], lower, up)) return 0;
        }
    return 1;
}

/* Fill the table; returns whether the z-test can hit for some sample (always 1 without a table):
 * a superset of every sample's own test, so a "no" skips them exactly. */
static int ztest_build(const shade_ctx *c, const mdi_receiver *r, int64_t b_lo, int64_t b_hi,
                       ztest_table *t, shade_memo *memo) {
    const mdi_image *m = c->mdi;
    int64_t x0 = mdi_ifloor(r->x - r->fx), x1 = mdi_ifloor(r->x + r->fx);
    int64_t y0 = mdi_ifloor(r->y - r->fy), y1 = mdi_ifloor(r->y + r->fy);
    int outside = x0 < 0 || y0 < 0 || x1 >= m->width || y1 >= m->height;
    t->every = 0;
    if (outside && c->prm->certificates) {
        /* Only the image's pixels hold depths (a sample outside cannot hit), so the table covers
         * the footprint's part inside, and a footprint wholly outside cannot hit at all: the
         * ground beyond a finite light's MDI, whose footprints there are stretched past any
         * table (the fence stage's far ground: two in five of its sampled receivers). Exact. */
        int64_t in[4];
        or_pyramid_clip(c->pyr, x0, y0, x1, y1, in);
        x0 = in[0], y0 = in[1], x1 = in[2], y1 = in[3];
        if (x0 > x1 || y0 > y1) {
            t->valid = 0;
            return 0;
        }
    }
    t->x0 = x0;
    t->y0 = y0;
    t->w = x1 - x0 + 1;
    t->h = y1 - y0 + 1;
    t->b_lo = b_lo;
    t->nb = b_hi > b_lo ? 2 : 1;
    /* Sides first: a footprint that reaches the clamp of mdi_ifloor would overflow the area. */
    t->valid = b_hi - b_lo <= 1 && x1 - x0 < ZTEST_TABLE_PIXELS && y1 - y0 < ZTEST_TABLE_PIXELS &&
               (x1 - x0 + 1) * (y1 - y0 + 1) <= ZTEST_TABLE_PIXELS;
    if (!t->valid) return 1;
    /* every: each pixel so far hits in all nb buckets (a sample outside the image does not) */
    int nb = t->nb, any = 0, every = !outside;
    double most = shade_bias(c->prm, MDI_RNG_UNIFORM3_MAX); /* the largest bias drawn */
    for (int k = 0; k < 2; ++k) t->upper[k] = ztest_upper(m, b_lo + k);
    /* Pixels where the receiver lies on the last surface are settled from their tails (an exact
     * shortcut: without certificates every pixel is searched). */
    double lower = b_lo >= 2 && c->prm->certificates ? boundary(m, b_lo - 1) : NAN; /* NAN: never */
    if (tails_settle(c, r, x0, y0, x1, y1, lower))
        return 0; /* every pixel settled by its tail: no sample can hit, none reads the table */
    for (int64_t iy = y0; iy <= y1; ++iy)
        for (int64_t ix = x0; ix <= x1; ++ix) {
            int64_t e = (iy - y0) * t->w + (ix - x0);
            t->front[e][0] = t->front[e][1] = INFINITY;
            t->plane[e] = shade_plane_at(r, ix, iy);
            if (ix < 0 || iy < 0 || ix >= m->width || iy >= m->height) { /* no depth: no hit */
                every = 0;
                continue;
            }
            int64_t idx = iy * m->width + ix;
            double up = t->plane[e] - c->prm->bias_min;
            if (tail_misses(c->tail[idx], lower, up)) {
                every = 0;
                continue;
            }
            int hits = 0;
            for (int k = 0; k < nb; ++k) {
                t->front[e][k] = front_depth_memo(c, memo, idx, b_lo + k);
                any |= t->front[e][k] < mdi_min(t->upper[k], up);
                hits += t->front[e][k] < mdi_min(t->upper[k], t->plane[e] - most);
            }
            every &= hits == nb;
        }
    t->every = every;
    return any;
}

/* The z-test of a sample at (sx, sy) with depth bias `bias` in bucket bs. */
static inline int ztest_hit(const shade_ctx *c, const mdi_receiver *r, const ztest_table *t,
                            double sx, double sy, double bias, int64_t bs) {
    if (!t->valid) return shade_self_shadowed(c, r, sx, sy, bias, bs);
    int64_t k = bs - t->b_lo, ex = mdi_ifloor(sx) - t->x0, ey = mdi_ifloor(sy) - t->y0;
    if (k < 0 || k >= t->nb || ex < 0 || ey < 0 || ex >= t->w || ey >= t->h)
        return shade_self_shadowed(c, r, sx, sy, bias, bs); /* outside the table: ask directly */
    int64_t e = ey * t->w + ex;
    return t->front[e][k] < mdi_min(t->upper[k], t->plane[e] - bias);
}

/* How many buckets umbra_certain asks, nearest the receiver first: its exact question descends
 * along the filter's edges where a blocker covers it, and under a light wider than a closed room
 * every ray bucket's filter is so covered but none everywhere (one bucket: the fence's umbra
 * certified 30 % less; every bucket: the closed room 3-4 % slower). */
#define UMBRA_TRIES 2

/* Is every ray blocked? When some bucket k that every sample's ray tests (k <= b_lo - 2) has
 * its bit in every layered depth pixel where the rays enter it (their crossings of boundary
 * k + 1: the filter of k + 1, asked exactly of the AND pyramid: its 2 x 2 cells alone, wider than
 * the filter, let none of the fence's umbra through), each ray's run in bucket k starts on a set
 * bit: the receiver is in umbra, exactly as the samples would say. With steep masks a run of 2 to 4
 * pixel steps tests its middle pixel for every surface instead: the middle of its crossings of k +
 * 1 and k, which (the crossings being linear in the growth) lies in the box of the two filters'
 * mean half size, around the filter of k + 1. */
static int umbra_certain(const shade_ctx *c, const mdi_receiver *r, uint64_t live, int64_t b_lo,
                         const shade_growth *gr) {
    uint64_t todo = live & (b_lo >= 2 ? (1ULL << (b_lo - 1)) - 1 : 0);
    int middle = c->steep != NULL, tries = 0;
    while (todo && tries++ < UMBRA_TRIES) {
        int k = 63 - __builtin_clzll(todo);
        todo &= ~(1ULL << k);
        double hx, hy, ox, oy;
        filter_half(c, r, k + 1, gr, &hx, &hy);
        filter_centre(c, k + 1, gr, &ox, &oy);
        if (middle) {
            double kx, ky, px, py;
            filter_half(c, r, k, gr, &kx, &ky);
            filter_centre(c, k, gr, &px, &py);
            hx = 0.5 * (hx + kx);
            hy = 0.5 * (hy + ky);
            ox = 0.5 * (ox + px);
            oy = 0.5 * (oy + py);
        }
        int64_t box[4];
        half_box(r, ox, oy, hx, hy, box);
        if (and_pyramid_all(c->pyr, box[0], box[1], box[2], box[3], 1ULL << k)) return 1;
    }
    return 0;
}

/* Filters at least this many layered depth pixels across are culled by quadrant too (narrower
 * ones hold too few pixels per quadrant for the four questions to pay: fence, forest and
 * production stages measured at 6, 12 and 24). */
#define QUADRANT_PIXELS 24

/* The live buckets of each quadrant of the n x n rays. A ray's crossing of boundary k is the
 * receiver plus su (ux + g_k) + sv vx in x (footprint axes and growth), so the rays of samples
 * with su < 0 run in the left half of every filter (the receiver's own column included) but for
 * |vx|, those with su >= 0 in the right, and the same in y for sv (but for |uy|): live_q[q], q =
 * (su >= 0) + 2 (sv >= 0), drops the buckets whose bit is nowhere in that quadrant of their filter.
 * Exact, like the culling. */
static void quadrant_cull(const shade_ctx *c, const mdi_receiver *r, shade_memo *memo,
                          uint64_t live, const int64_t (*boxes)[4], const shade_growth *gr,
                          uint64_t live_q[4]) {
    for (int q = 0; q < 4; ++q) live_q[q] = live;
    /* The transformed pixel's cross terms: sv moves a sample along x by up to |vx|, su along y
     * by up to |uy| (mdi_receiver: ux, vy >= 0); independent rays leave a ray's place anywhere
     * on it, whatever its light point. */
    const int anywhere = c->prm->independent_rays != 0;
    const double cx = anywhere ? r->fx : fabs(r->vx), cy = anywhere ? r->fy : fabs(r->uy);
    known_or known[4];
    for (int q = 0; q < 4; ++q) known_or_init(&known[q]);
    while (live) { /* widest filter first (nearest the light) */
        int k = __builtin_ctzll(live);
        live &= live - 1;
        const int64_t *box = boxes[k];
        if (box[2] - box[0] < QUADRANT_PIXELS && box[3] - box[1] < QUADRANT_PIXELS) continue;
        /* The crossings' centres, off the receiver toward a finite light: su < 0 rays run left
         * of the run's two boundaries' centres, su >= 0 rays right of them. */
        double ox, oy, px, py;
        filter_centre(c, k, gr, &ox, &oy);
        filter_centre(c, k + 1, gr, &px, &py);
        int64_t lo_x = mdi_ifloor(r->x + mdi_min(ox, px) - cx),
                hi_x = mdi_ifloor(r->x + mdi_max(ox, px) + cx);
        int64_t lo_y = mdi_ifloor(r->y + mdi_min(oy, py) - cy),
                hi_y = mdi_ifloor(r->y + mdi_max(oy, py) + cy);
        for (int q = 0; q < 4; ++q) {
            int64_t part[4] = {(q & 1) ? lo_x : box[0], (q & 2) ? lo_y : box[1],
                               (q & 1) ? box[2] : hi_x, (q & 2) ? box[3] : hi_y};
            if (!bucket_live(c, memo, 64 + 4 * k + q, 1ULL << k, part, &known[q]))
                live_q[q] &= ~(1ULL << k);
        }
    }
}

/* The OR of the bitmasks in the clipped rectangle b: exact from the squares once they are built,
 * else the pyramid's superset. */
MDI_NOINLINE static uint64_t reach_or(const shade_ctx *c, const int64_t b[4]) {
    uint64_t v;
    if (or_squares_query(c->squares, b[0], b[1], b[2], b[3], &v)) return v;
    return or_pyramid_query(c->pyr, b[0], b[1], b[2], b[3]);
}

/* A bound on a planar light's growth C (mdi_growth_bound), at the depth shade_mdi measures C. */
static int growth_bound(const shade_ctx *c, const mdi_receiver *r, double *bx, double *by) {
    const mdi_shadow_params *p = c->prm;
    if (!p->perspective || p->spherical) return 0;
    double dm = 0.5 * (c->mdi->bucket_base + r->dist);
    return mdi_growth_bound(r, c->light, p->half_x, p->half_y, dm, bx, by);
}

/* The candidate buckets (in the reach of all rays, and tested by some sample's ray) whose bit
 * lies in their own filter (footprint + growth at their near boundary, which holds their whole
 * run): the paper's culling, bucket by bucket, exact. (cx, cy) is a finite light's C; fills the
 * growth table gx, gy and the candidates' filters. */
MDI_ALWAYS_INLINE static inline uint64_t live_buckets(const shade_ctx *c, const mdi_receiver *r,
                                                      shade_memo *memo, double cx, double cy,
                                                      double ocx, double ocy, int64_t b_hi,
                                                      shade_growth *gr, int64_t (*boxes)[4]) {
    const mdi_image *m = c->mdi;
    const mdi_shadow_params *p = c->prm;
    double reach_x, reach_y;
    if (p->perspective) {
        double front = mdi_max(m->bucket_base, 1e-6 * r->dist);
        double f = mdi_max(r->dist / front - 1.0, 0.0);
        reach_x = cx * f + mdi_min(fabs(ocx) * f / front, cx * f);
        reach_y = cy * f + mdi_min(fabs(ocy) * f / front, cy * f);
    } else {
        double t = r->z - m->bucket_base;
        reach_x = t * c->tan_x;
        reach_y = t * c->tan_y;
    }
    double ex = r->fx + reach_x + 1.0, ey = r->fy + reach_y + 1.0;
    /* The buckets any ray can reach: the squares' exact OR of the reach once they are built (the
     * pyramid's 2 x 2-cell superset let through candidates that each cost a filter's question:
     * 2-6 % of the node on the tree, forest, production and fence stages). */
    int64_t rb[4];
    uint64_t reach = 0;
    uint64_t ray_buckets = b_hi >= 2 ? (1ULL << (b_hi - 1)) - 1 : 0;
    or_pyramid_clip(c->pyr, mdi_ifloor(r->x - ex), mdi_ifloor(r->y - ey), mdi_ifloor(r->x + ex),
                    mdi_ifloor(r->y + ey), rb);
    if (rb[0] <= rb[2] && rb[1] <= rb[3]) {
        if (rect_within(rb, memo->reach_box) && !(memo->reach_bits & ray_buckets))
            return 0; /* no ray bucket anywhere around: no candidate */
        reach = reach_or(c, rb);
        if (!(reach & ray_buckets)) { /* remember a wider rectangle, if it too holds none */
            int64_t big[4];
            rect_widened(c->pyr, rb, big);
            uint64_t v = reach_or(c, big);
            if (!(v & ray_buckets)) {
                memcpy(memo->reach_box, big, sizeof big);
                memo->reach_bits = v;
            }
        }
    }
    uint64_t cand = reach & ray_buckets, live = 0;
    if (p->perspective) {
        /* The growth at the boundaries the rays of candidate buckets k use: k and k + 1. */
        uint64_t need = cand | (cand << 1);
        while (need) {
            int k = __builtin_ctzll(need);
            need &= need - 1;
            double ik = c->inv_boundary[k], f = ik > 0 ? mdi_max(r->dist * ik - 1.0, 0.0) : 0.0;
            gr->gx[k] = cx * f;
            gr->gy[k] = cy * f;
            /* Second order, f_k / d_k, and never past the growth: a planar light's rays toward
             * its two edges cross a shell on either side of the receiver. */
            gr->ox[k] = mdi_clamp(ocx * f * ik, -gr->gx[k], gr->gx[k]);
            gr->oy[k] = mdi_clamp(ocy * f * ik, -gr->gy[k], gr->gy[k]);
        }
    }
    known_or known;
    known_or_init(&known);
    while (cand) { /* widest filter first (nearest the light) */
        int k = __builtin_ctzll(cand);
        cand &= cand - 1;
        filter_box(c, r, k, gr, boxes[k]);
        if (bucket_live(c, memo, k, 1ULL << k, boxes[k], &known)) live |= 1ULL << k;
    }
    return live;
}

/* The samples of a receiver whose rays have no bucket to test and whose light is wholly above
 * it: each is shadowed by its z-test alone (a leaf under a canopy, shadowed in part by another
 * just in front of it: two in three of the forest's sampled receivers), what shade_mdi's loop
 * gives them. Whether a sample hits is a coin toss for the branch predictor, so nothing here
 * branches on it (5-7 % off the forest under 1 x 1). Not inlined: GCC's inliner then keeps its
 * choices in shade_mdi (reach_or out of line, rect_widened in, as they are marked now), which
 * it otherwise moved at the cost of 2-5 % on the fence and production shots. */
MDI_NOINLINE static float ztest_samples(const shade_ctx *c, const shade_grid *g,
                                        const mdi_receiver *r, uint64_t id, const ztest_table *zt,
                                        shade_memo *memo) {
    mdi_rng rng = mdi_rng_seed(c->prm->seed, id);
    int64_t n = g->n, unlit = 0;
    shade_pairing pr, *pair = NULL;
    if (c->prm->independent_rays) pr = shade_pairing_begin(c->prm->seed, id, n), pair = &pr;
    double sum_w = 0.0, sum_s = 0.0;
    shade_sample s;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            if (!shade_draw(c, g, r, &rng, i, j, r->ux, r->uy, r->vx, r->vy, pair, &s)) continue;
            int hit = ztest_hit(c, r, zt, s.sx, s.sy, s.bias, bucket_of(c, r->z - s.bias));
            sum_w += s.w;
            sum_s += s.w * (double)hit; /* w or +0, which leaves the sum as it was */
            unlit += !hit;              /* counted as rays, which find no bucket to test */
        }
    memo->counts.rays += unlit;
    return sum_w > 0 ? (float)(sum_s / sum_w) : 0.0f;
}

float shade_mdi(const shade_ctx *c, const shade_grid *g, const mdi_receiver *r, uint64_t id,
                shade_memo *memo) {
    const mdi_image *m = c->mdi;
    const mdi_shadow_params *p = c->prm;
    light_axes axes = shade_axes(c, r);
    /* Above or below the receiver's tangent plane is linear in (su, sv): the light's corners
     * decide for every light point. */
    int above = 0;
    for (int k = 0; k < 4; ++k)
        above += shade_above_horizon(&axes, (k & 1) ? 1.0 : -1.0, (k & 2) ? 1.0 : -1.0);
    int all_above = above == 4, certify = p->certificates != 0;
    if (above == 0 && certify) { /* it faces away from the whole light */
        ++memo->counts.facing_away;
        return c->any_weight ? 1.0f : 0.0f;
    }
    /* The samples' buckets after the bias; their rays test buckets 0 .. b_hi - 2. */
    int64_t b_lo = bucket_of(c, r->z - p->bias_max), b_hi = bucket_of(c, r->z - p->bias_min);
    shade_growth gr;
    double cx = 0.0, cy = 0.0, ocx = 0.0, ocy = 0.0, bx, by;
    int64_t boxes[64][4]; /* the filters of the candidate buckets */
    /* The z-test only where a depth of the receiver's buckets may lie in front of its plane;
     * where it hits every sample, the receiver is in umbra whatever the rays would say. */
    ztest_table zt;
    int ztest = ztest_build(c, r, b_lo, b_hi, &zt, memo);
    if (certify && zt.every) {
        memo->last_quiet = 0;
        ++memo->counts.umbra;
        return c->any_weight ? 1.0f : 0.0f;
    }
    /* Where the thread's last receiver had no live bucket and the whole light is above this
     * one, a bound on the growth is tried first: no live bucket under those wider filters is
     * none under the exact ones, and the exact growth (four shell crossings) is not needed. It
     * is then lit where its z-test cannot hit, and sampled by the z-test alone where it can. */
    int quiet = certify && all_above && memo->last_quiet && growth_bound(c, r, &bx, &by) &&
                !live_buckets(c, r, memo, bx, by, 0.0, 0.0, b_hi, &gr, boxes);
    uint64_t live = 0;
    if (!quiet) {
        if (p->perspective) {
            /* The growth toward a finite light is C (d_x / d_k - 1) to first order in the
             * light's size (§3.5, with NOTES.md's 1/cos), and the crossings' centre moves off
             * the receiver by O (d_x / d_k - 1) / d_k, the second order: C and O are measured
             * once per receiver by the exact shell crossings at a depth between it and the
             * light, then every boundary costs a few multiplications (by the tabled 1 / d_k). */
            double dm = 0.5 * (m->bucket_base + r->dist), gmx, gmy, omx, omy;
            /* Beyond the light's half size, where every edge ray meets the shell (a shell
             * inside the light's extent is missed by the rays toward its far edges). */
            if (!p->spherical)
                dm = mdi_max(dm, mdi_min(1.5 * mdi_max(p->half_x, p->half_y), 0.9 * r->dist));
            if (dm > 0 && r->dist > dm) {
                mdi_growth_finite_sides(r, c->light, p->half_x, p->half_y, (int)p->spherical, dm,
                                        &gmx, &gmy, &omx, &omy);
                double fm = r->dist / dm - 1.0;
                cx = gmx / fm;
                cy = gmy / fm;
                /* A sphere shows every receiver a disk centred on the ray toward its centre,
                 * which the MDI sees end on, at the receiver: its crossings have no offset. */
                ocx = p->spherical ? 0.0 : omx * dm / fm;
                ocy = p->spherical ? 0.0 : omy * dm / fm;
            }
        }
        live = live_buckets(c, r, memo, cx, cy, ocx, ocy, b_hi, &gr, boxes);
    }
    memo->last_quiet = certify && !live && all_above;
    if (memo->last_quiet && !ztest) { /* nothing between it and the light */
        ++memo->counts.lit;
        return 0.0f;
    }
    if (certify && umbra_certain(c, r, live, b_lo, &gr)) {
        ++memo->counts.umbra;
        return c->any_weight ? 1.0f : 0.0f;
    }
    ++memo->counts.sampled;

    /* Without certificates the loop below samples these too (the tests compare the two). */
    if (certify && !live && zt.valid && all_above && ztest)
        return ztest_samples(c, g, r, id, &zt, memo);
    uint64_t live_q[4];
    quadrant_cull(c, r, memo, live, (const int64_t (*)[4])boxes, &gr, live_q);

    mdi_rng rng = mdi_rng_seed(p->seed, id);
    int64_t n = g->n;
    shade_pairing pr, *pair = NULL;
    if (p->independent_rays) pr = shade_pairing_begin(p->seed, id, n), pair = &pr;
    double sum_w = 0.0, sum_s = 0.0;
    int hint = memo->hint;
    shade_sample s;
    for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < n; ++i) {
            if (!shade_draw(c, g, r, &rng, i, j, r->ux, r->uy, r->vx, r->vy, pair, &s)) continue;
            double zs = r->z - s.bias;
            int64_t bs = bucket_of(c, zs);
            uint64_t ray_live = live_q[(s.su >= 0.0) | ((s.sv >= 0.0) << 1)];
            int hit = (!all_above && !shade_above_horizon(&axes, s.su, s.sv)) ||
                      (ztest && ztest_hit(c, r, &zt, s.sx, s.sy, s.bias, bs));
            if (!hit) {
                ++memo->counts.rays;
                hit = shade_ray_blocked(c, s.sx, s.sy, s.su, s.sv, zs, bs, ray_live, &gr, &hint);
            }
            sum_w += s.w;
            if (hit) sum_s += s.w;
        }
    memo->hint = hint;
    return sum_w > 0 ? (float)(sum_s / sum_w) : 0.0f;
}

static int image_ok(const mdi_image *m) {
    return m && m->width > 0 && m->height > 0 && (m->nbuckets == 32 || m->nbuckets == 64) &&
           m->bucket_size > 0 && m->offset && m->count && m->mask;
}

static int params_ok(const mdi_image *mdi, const mdi_view *light, const mdi_shadow_params *p,
                     const float *weights) {
    return image_ok(mdi) && light && p && weights && p->n >= 1 && p->n <= 64 &&
           p->bias_max >= p->bias_min && p->bias_min >= 0 && p->method >= MDI_METHOD_MDI &&
           p->method <= MDI_METHOD_PCSS && p->pcf_radius >= 0 && p->squares >= MDI_SQUARES_AUTO &&
           p->squares <= MDI_SQUARES_FIRST &&
           (p->independent_rays == 0 || p->independent_rays == 1) && light->width == mdi->width &&
           light->height == mdi->height;
}

/* Pyramid cells still to be searched, per layered depth pixel of the MDI, for which the squares
 * are built. A squares answer is exact over the whole rectangle, so it also settles the buckets of
 * the receiver's narrower filters (known_or): with that, building them as soon as the searches
 * promise a sixteenth of a cell a pixel took 6-10 % off the forest, production, fence and 20°
 * tree stages, and cost the small-sun tree and the boxes nothing measurable (they were built at
 * 2 cells a pixel before, which only the fence reached). */
#define SQUARES_AFTER_CELLS_PER_PIXEL 0.0625

/* The node's per-call state: the OR/AND pyramid, its squares, the sample grids and the method. */
typedef struct node_run {
    shade_ctx c;
    or_pyramid pyr;
    or_squares squares;
    shade_grid grid[64]; /* m x m, m = 1 .. n (only n without coverage_samples) */
    float *grid_weights;
    depth_tail *tail;
    shade_method method;
} node_run;

/* Slack under the ceiling: a coverage that only float rounding moves off a value where
 * n sqrt(c) is whole (1/4 of a 4 x 4 sub-sample grid: 0.25 read back as 0.2500001) keeps its
 * grid, so the same fragment gets the same samples through an EXR round trip. */
#define COVERAGE_SLACK 1e-3

int64_t mdi_coverage_samples(int64_t n, double c) {
    if (!(c >= 0.0 && c < 1.0)) return n;
    double m = ceil((double)n * sqrt(c) - COVERAGE_SLACK);
    int64_t lo = n < 2 ? n : 2;
    if (m < (double)lo) return lo;
    return m > (double)n ? n : (int64_t)m;
}

/* The grids a call's receivers use: n x n always (the caller's weights), the coarser ones for
 * fragments of partial coverage. */
static mdi_status grids_build(node_run *run, const mdi_shadow_params *params,
                              const float *weights) {
    int64_t n = params->n, m0 = params->coverage_samples ? 1 : n, total = 0;
    for (int64_t m = m0; m < n; ++m) total += m * m;
    run->grid_weights = NULL;
    if (total > 0 && !(run->grid_weights = malloc((size_t)total * sizeof(float))))
        return MDI_ERR_MEMORY;
    float *next = run->grid_weights;
    for (int64_t m = 1; m <= n; ++m) {
        shade_grid *g = &run->grid[m - 1];
        g->n = m;
        g->inv_n = 1.0 / (double)m;
        g->weights = m == n ? weights : m >= m0 ? next : NULL;
        if (m < n && m >= m0) {
            mdi_filter_weights_resample(weights, (int)n, (int)m, next);
            next += m * m;
        }
    }
    return MDI_OK;
}

/* Every layered depth pixel's last two depths (depth_tail). */
static depth_tail *depth_tails_build(const mdi_image *m, int nthreads) {
    int64_t n = m->width * m->height;
    depth_tail *t = malloc(sizeof *t * (size_t)n);
    if (!t) return NULL;
#pragma omp parallel for schedule(static) num_threads(mdi_threads(nthreads))
    for (int64_t i = 0; i < n; ++i) {
        int32_t c = m->count[i];
        const float *d = m->depth + (c > 0 ? m->offset[i] : 0);
        t[i].last = c > 0 ? d[c - 1] : INFINITY;
        t[i].prev = c > 1 ? d[c - 2] : -INFINITY;
    }
    return t;
}

/* `work`: the run's units of work, which its loop reports done to the squares. */
static mdi_status node_begin(node_run *run, const mdi_image *mdi, const mdi_view *light,
                             const mdi_shadow_params *params, const float *weights, int64_t work,
                             int nthreads) {
    mdi_status st = grids_build(run, params, weights);
    if (st != MDI_OK) return st;
    st = or_pyramid_build(&run->pyr, mdi, nthreads);
    if (st != MDI_OK) {
        free(run->grid_weights);
        return st;
    }
    /* Only the paper's node reads the depth tails (its z-test table); the baselines do not. */
    run->tail = NULL;
    if (params->method == MDI_METHOD_MDI && !(run->tail = depth_tails_build(mdi, nthreads))) {
        or_pyramid_free(&run->pyr);
        free(run->grid_weights);
        return MDI_ERR_MEMORY;
    }
    int64_t build_after =
        params->squares == MDI_SQUARES_NEVER
            ? INT64_MAX
            : (int64_t)(SQUARES_AFTER_CELLS_PER_PIXEL * (double)(mdi->width * mdi->height));
    or_squares_init(&run->squares, mdi, build_after, work);
    if (params->squares == MDI_SQUARES_FIRST) or_squares_build_now(&run->squares, nthreads);
    int any_weight = 0;
    for (int64_t i = 0; i < params->n * params->n; ++i) any_weight |= weights[i] > 0;
    shade_ctx c = {mdi,
                   light,
                   params,
                   &run->pyr,
                   params->tan_half_angle / light->pixel_x,
                   params->tan_half_angle / light->pixel_y,
                   any_weight,
                   run->grid,
                   {0},
                   1.0 / mdi->bucket_size,
                   &run->squares,
                   NULL,
                   0,
                   !params->perspective || !params->spherical,
                   {0},
                   {0},
                   run->tail};
    if (c.fixed_axes) {
        double z[3] = {0, 0, -1}; /* unused: only a spherical light's axes turn */
        double ax = params->perspective ? params->half_x : params->tan_half_angle;
        double ay = params->perspective ? params->half_y : params->tan_half_angle;
        mdi_light_half_axes(z, ax, ay, 0, c.ex, c.ey);
    }
    if (mdi->steep && params->slab_sides && params->method == MDI_METHOD_MDI) {
        /* 32 buckets: the pyramid's level 0 holds the steep masks in its words' upper halves,
         * so a run reads one word a pixel either way. */
        c.steep = mdi->nbuckets == 64 ? (const uint64_t *)mdi->steep : run->pyr.level[0];
        c.steep_shift = mdi->nbuckets == 64 ? 0 : 32;
    }
    for (int64_t k = 0; k <= mdi->nbuckets; ++k) {
        double dk = boundary(mdi, k);
        c.inv_boundary[k] = dk > 0 ? 1.0 / dk : 0.0;
    }
    run->c = c;
    run->method = params->method == MDI_METHOD_NOBUCKETS ? shade_nobuckets
                  : params->method == MDI_METHOD_PCF     ? shade_pcf
                  : params->method == MDI_METHOD_PCSS    ? shade_pcss
                                                         : shade_mdi;
    return MDI_OK;
}

static void node_end(node_run *run) {
    free(run->grid_weights);
    free(run->tail);
    or_squares_free(&run->squares);
    or_pyramid_free(&run->pyr);
}

/* One receiver's occluded fraction over m x m samples; behind a planar light (it emits only
 * toward -Z) it is 1. */
static inline float node_shade(const node_run *run, int64_t m, const mdi_receiver *r, uint64_t id,
                               shade_memo *memo) {
    ++memo->counts.receivers;
    if (run->c.prm->planar && r->lz >= 0.0) {
        ++memo->counts.facing_away;
        return 1.0f;
    }
    return run->method(&run->c, &run->grid[m - 1], r, id, memo);
}

/* A thread's counts into the call's (integer sums: the same for any thread count). */
static void add_counts(mdi_shadow_counts *total, const mdi_shadow_counts *part) {
#pragma omp critical(mdi_shadow_counts)
    {
        total->receivers += part->receivers;
        total->facing_away += part->facing_away;
        total->lit += part->lit;
        total->umbra += part->umbra;
        total->sampled += part->sampled;
        total->rays += part->rays;
    }
}

mdi_status mdi_shadow(const mdi_image *mdi, const mdi_view *light, const mdi_shadow_params *params,
                      const float *weights, const mdi_receiver *receivers, const uint64_t *ids,
                      int64_t n, float *shadow, mdi_shadow_counts *counts, int nthreads) {
    if (!params_ok(mdi, light, params, weights) || n < 0 ||
        (n > 0 && (!receivers || !ids || !shadow)))
        return MDI_ERR_ARGUMENT;
    node_run run;
    mdi_status st = node_begin(&run, mdi, light, params, weights, n, nthreads);
    if (st != MDI_OK) return st;
    mdi_shadow_counts total = {0};
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        shade_memo memo;
        shade_memo_init(&memo);
#pragma omp for schedule(dynamic, 64)
        for (int64_t i = 0; i < n; ++i) {
            shadow[i] = node_shade(&run, params->n, &receivers[i], ids[i], &memo);
            if ((i & 63) == 63) or_squares_done(&run.squares, 64);
        }
        add_counts(&total, &memo.counts);
    }
    node_end(&run);
    if (counts) *counts = total;
    return MDI_OK;
}

/* Side of the square tiles of camera pixels the threads take in turn. */
#define TILE 16

/* Tiles a thread takes at once, at most (a 192 x 16 strip): its receivers stay neighbours, so its
 * memo and caches keep serving them (2 threads: 1.97x one on the tree, 1.89x with one tile a
 * grab). Small images take fewer, so that every thread gets 32 grabs or more to balance. */
#define TILES_PER_GRAB 12

/* Receivers made at once (mdi_footprint_batch), then shaded in order. */
#define RECEIVER_BATCH 16

/* Fragments the camera kept for pixel px (at most its k slots). */
static inline int64_t fragments_used(const int32_t *nfrag, int64_t px, int64_t k) {
    return nfrag[px] < 0 ? 0 : (nfrag[px] > k ? k : nfrag[px]);
}

/* Fragments frag[0 .. n): their receivers made, shaded in order into per_fragment. */
static void shade_batch(const node_run *run, const mdi_footprint_ctx *fp, const float *position,
                        const float *normal, const float *coverage, const int64_t *frag,
                        const uint64_t *id, int n, float *per_fragment, shade_memo *memo) {
    mdi_receiver r[RECEIVER_BATCH];
    int64_t samples = run->c.prm->n;
    mdi_footprint_batch(fp, position, normal, frag, n, r);
    for (int q = 0; q < n; ++q) {
        int64_t i = frag[q];
        int64_t m =
            run->c.prm->coverage_samples ? mdi_coverage_samples(samples, coverage[i]) : samples;
        per_fragment[i] = node_shade(run, m, &r[q], id[q], memo);
    }
}

/* Camera pixels px0 .. px1 - 1 of a row: each of their fragments made a receiver and shaded, in
 * order (pixel, then fragment), and each pixel's coverage-weighted sum its flat value. Pixel px0's
 * fragment s has receiver id id0 + s, the next pixel's id0 + k + s (mdi_pixel_key). */
static void shade_pixels(const node_run *run, const mdi_footprint_ctx *fp, int64_t k,
                         const int32_t *nfrag, const float *position, const float *normal,
                         const float *coverage, int64_t px0, int64_t px1, uint64_t id0,
                         float *per_fragment, float *flat, shade_memo *memo) {
    int64_t frag[RECEIVER_BATCH];
    uint64_t id[RECEIVER_BATCH];
    int queued = 0;
    for (int64_t px = px0; px < px1; ++px)
        for (int64_t s = 0; s < fragments_used(nfrag, px, k); ++s) {
            id[queued] = id0 + (uint64_t)((px - px0) * k + s);
            frag[queued++] = px * k + s;
            if (queued == RECEIVER_BATCH) {
                shade_batch(run, fp, position, normal, coverage, frag, id, queued, per_fragment,
                            memo);
                queued = 0;
            }
        }
    if (queued)
        shade_batch(run, fp, position, normal, coverage, frag, id, queued, per_fragment, memo);
    for (int64_t px = px0; px < px1; ++px) {
        int64_t used = fragments_used(nfrag, px, k);
        float sum = 0.0f;
        for (int64_t s = 0; s < k; ++s) {
            int64_t i = px * k + s;
            if (s >= used) per_fragment[i] = 0.0f;
            sum += per_fragment[i] * coverage[i];
        }
        flat[px] = sum;
    }
}

/* Prefetch the fragments and fragment counts of pixels px0 .. px1 - 1 (a tile's next row, a whole
 * image row further on: 16 pixels are too short a run for the hardware to prefetch; the
 * fragments took 3 % off the tree and the boxes, the counts, which every pixel's batch waits on,
 * 3-5 % more off the fence, forest and production shots). 16 floats a cache line. */
static inline void prefetch_pixels(int64_t k, const int32_t *nfrag, const float *position,
                                   const float *normal, const float *coverage, int64_t px0,
                                   int64_t px1) {
    for (int64_t i = px0 * k * 3; i < px1 * k * 3; i += 16) {
        __builtin_prefetch(position + i);
        __builtin_prefetch(normal + i);
    }
    for (int64_t i = px0 * k; i < px1 * k; i += 16) __builtin_prefetch(coverage + i);
    __builtin_prefetch(nfrag + px0);
}

mdi_status mdi_shadow_image(const mdi_image *mdi, const mdi_view *light,
                            const mdi_shadow_params *params, const float *weights,
                            const mdi_view *camera, int64_t width, int64_t height, int64_t k,
                            const int32_t *nfrag, const float *position, const float *normal,
                            const float *coverage, const mdi_pixel_key *key, int64_t y0, int64_t y1,
                            float *per_fragment, float *flat, mdi_shadow_counts *counts,
                            int nthreads) {
    if (!params_ok(mdi, light, params, weights) || !camera || width < 0 || height < 0 || k < 1 ||
        y0 < 0 || y1 > height || y0 > y1 || !(light->pixel_x > 0) || !(light->pixel_y > 0) ||
        (key && key->width < 1))
        return MDI_ERR_ARGUMENT;
    const mdi_pixel_key own = {0, 0, width};
    if (!key) key = &own;
    if (counts) memset(counts, 0, sizeof *counts);
    if (y0 == y1 || width == 0) return MDI_OK;
    if (!nfrag || !position || !normal || !coverage || !per_fragment || !flat)
        return MDI_ERR_ARGUMENT;
    mdi_footprint_ctx fp;
    if (!mdi_footprint_begin(&fp, camera, light)) return MDI_ERR_ARGUMENT;
    /* Camera pixels in tiles: neighbours in both directions read the same layered depth pixels
     * (the paper's own suggestion for MDI cache coherence) and ask the memo the same things. */
    int64_t tiles_x = (width + TILE - 1) / TILE, tiles_y = (y1 - y0 + TILE - 1) / TILE;
    node_run run;
    mdi_status st = node_begin(&run, mdi, light, params, weights, tiles_x * tiles_y, nthreads);
    if (st != MDI_OK) return st;
    int64_t grab = tiles_x * tiles_y / (32 * (int64_t)mdi_threads(nthreads));
    grab = grab < 1 ? 1 : grab > TILES_PER_GRAB ? TILES_PER_GRAB : grab;
    mdi_shadow_counts total = {0};
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        shade_memo memo;
        shade_memo_init(&memo);
#pragma omp for schedule(dynamic, grab)
        for (int64_t tile = 0; tile < tiles_x * tiles_y; ++tile) {
            int64_t tx = (tile % tiles_x) * TILE, ty = y0 + (tile / tiles_x) * TILE;
            int64_t x1 = tx + TILE < width ? tx + TILE : width;
            for (int64_t y = ty; y < ty + TILE && y < y1; ++y) {
                if (y + 1 < y1 && y + 1 < ty + TILE)
                    prefetch_pixels(k, nfrag, position, normal, coverage, (y + 1) * width + tx,
                                    (y + 1) * width + x1);
                uint64_t id0 =
                    ((uint64_t)(key->y0 + y) * (uint64_t)key->width + (uint64_t)(key->x0 + tx)) *
                    (uint64_t)k;
                shade_pixels(&run, &fp, k, nfrag, position, normal, coverage, y * width + tx,
                             y * width + x1, id0, per_fragment, flat, &memo);
            }
            or_squares_done(&run.squares, 1);
        }
        add_counts(&total, &memo.counts);
    }
    node_end(&run);
    if (counts) *counts = total;
    return MDI_OK;
}
