/* cull.h: the OR pyramid of bucket bitmasks (§3.2's culling, in constant time), and the
 * squares that make its exact question a few reads. */
#ifndef MDI_CULL_H
#define MDI_CULL_H

#include <stdatomic.h>

#include "internal.h"

#define OR_PYRAMID_MAX_LEVELS 24

/* The level at which [x0, x1] x [y0, y1] (x0 <= x1, y0 <= y1) spans at most 2 x 2 cells: the
 * first l with (x1 >> l) - (x0 >> l) <= 1 and the same in y. Below floor(log2(span)) - 1 the span
 * is at least 3 cells, so the search starts there. */
static inline int or_pyramid_level(int levels, int64_t x0, int64_t y0, int64_t x1, int64_t y1) {
    int64_t span = (x1 - x0) > (y1 - y0) ? (x1 - x0) : (y1 - y0);
    int l = span >= 2 ? 62 - __builtin_clzll((uint64_t)span) : 0;
    if (l > levels - 1) l = levels - 1;
    while (l + 1 < levels && (((x1 >> l) - (x0 >> l)) > 1 || ((y1 >> l) - (y0 >> l)) > 1)) ++l;
    return l;
}

/* Level 0 holds every layered depth pixel's bitmask widened to 64 bits (with 32 buckets and steep
 * masks, its steep mask in the upper half: every query below is asked for bucket bits); the cell
 * (i, j) of level l is the OR of the 2^l x 2^l block of level-0 masks it covers, and in `all`
 * their AND (level 0 is shared). */
typedef struct or_pyramid {
    int levels;
    int64_t width[OR_PYRAMID_MAX_LEVELS], height[OR_PYRAMID_MAX_LEVELS];
    uint64_t *level[OR_PYRAMID_MAX_LEVELS];
    uint64_t *all[OR_PYRAMID_MAX_LEVELS];
} or_pyramid;

mdi_status or_pyramid_build(or_pyramid *p, const mdi_image *m, int nthreads);
void or_pyramid_free(or_pyramid *p);

/* [x0, x1] x [y0, y1] clipped to the image, into out (x0 > x1 or y0 > y1 when it misses). */
static inline void or_pyramid_clip(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1,
                                   int64_t y1, int64_t out[4]) {
    out[0] = x0 < 0 ? 0 : x0;
    out[1] = y0 < 0 ? 0 : y0;
    out[2] = x1 >= p->width[0] ? p->width[0] - 1 : x1;
    out[3] = y1 >= p->height[0] ? p->height[0] - 1 : y1;
}

/* A superset of the OR of the bitmasks in pixels [x0, x1] x [y0, y1] (inclusive, clipped to the
 * image): the level at which the rectangle spans at most 2 x 2 cells, those cells ORed. */
static inline uint64_t or_pyramid_query(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1,
                                        int64_t y1) {
    int64_t box[4];
    or_pyramid_clip(p, x0, y0, x1, y1, box);
    x0 = box[0], y0 = box[1], x1 = box[2], y1 = box[3];
    if (x0 > x1 || y0 > y1) return 0;
    int l = or_pyramid_level(p->levels, x0, y0, x1, y1);
    uint64_t v = 0;
    const uint64_t *lv = p->level[l];
    int64_t w = p->width[l];
    for (int64_t y = y0 >> l; y <= (y1 >> l); ++y)
        for (int64_t x = x0 >> l; x <= (x1 >> l); ++x) v |= lv[y * w + x];
    return v;
}

/* Is `bit` set in some layered depth pixel of [x0, x1] x [y0, y1] (inclusive, within the image)?
 * Exact: the cells or_pyramid_query reads, refined into the children that hold the bit and meet
 * the rectangle. On a yes, (*wx, *wy) is such a pixel (a witness). The pyramid cells it looked at
 * are added to *cells (the search's cost). */
int or_pyramid_find(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1,
                    uint64_t bit, int64_t *wx, int64_t *wy, int64_t *cells);

/* Is `bit` set in every layered depth pixel of [x0, x1] x [y0, y1] (inclusive)? Exact: the
 * rectangle's corners and centre, then the `all` cells at the level where it spans at most 2 x 2
 * of them, refined along its edges into the children that meet it; 0 unless the rectangle lies
 * inside the image. */
int and_pyramid_all(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1,
                    uint64_t bit);

/* Squares tabled for the exact OR: sides 1, 2, 4, ... 64 layered depth pixels. Up to 64 since
 * the receivers' reach is asked of them too (its box is the widest): 5-6 % off the production
 * shot under a 12 x 12 light, the tree and forest unchanged, the small boxes stage 1-7 % slower
 * (one more level to build); the largest at 16 and 32 measured before that. */
#define OR_SQUARE_LEVELS 7

/* Squares an exact OR reads at most: rectangles whose short side is under 4 times the largest
 * square's (256 pixels); larger ones are left to or_pyramid_find (36 measured no better). */
#define OR_SQUARE_MAX_READS 16

/* The squares of ORed bitmasks: table[j][y * width + x] is the OR of the 2^j x 2^j layered depth
 * pixels from (x, y), for every square inside the image (x, y <= side - 2^j; the rest is never
 * read); table[0] is the MDI's own masks. In the MDI's own width (32 or 64 bits), so 24 MB for
 * a 1024 x 1024 MDI of 32 buckets.
 *
 * They cost a pass over the MDI per level, which pays only where the exact culling searches
 * deep (wide lights over porous geometry: a filter of tens of pixels whose edges cross many
 * pyramid cells holding the bit). So they are built during the node's run, on the thread whose
 * searches show that those still to come will visit `build_after` pyramid cells or more (the
 * cells so far, scaled by the work left over the work done), while the others go on searching;
 * never past half the run, when a thread alone building them would hold up the end. Answers are
 * exact either way, so outputs do not depend on when (or whether) they were built. */
typedef struct or_squares {
    const mdi_image *mdi;
    int levels;
    void *table[OR_SQUARE_LEVELS];
    int64_t build_after;
    int64_t work;              /* the run's units of work (0: unknown, build on the cells alone) */
    atomic_int_fast64_t done;  /* units done so far, all threads */
    atomic_int_fast64_t cells; /* pyramid cells searched so far, all threads */
    atomic_int state;          /* OR_SQUARES_NONE, _BUILDING, _READY or _FAILED */
} or_squares;

enum { OR_SQUARES_NONE, OR_SQUARES_BUILDING, OR_SQUARES_READY, OR_SQUARES_FAILED };

/* Not built yet; built once the searches to come promise `build_after` pyramid cells, over a run
 * of `work` units (see or_squares_done; with 0, once build_after cells have been searched). */
void or_squares_init(or_squares *q, const mdi_image *m, int64_t build_after, int64_t work);
void or_squares_free(or_squares *q);

/* A thread's `units` more of the run's work done. */
static inline void or_squares_done(or_squares *q, int64_t units) {
    atomic_fetch_add_explicit(&q->done, units, memory_order_relaxed);
}

/* A thread's searches of `cells` more pyramid cells: builds the squares (on this thread) when
 * they pay, as above, and no other thread has begun them. A failed allocation leaves them
 * unbuilt, which costs time, not answers. */
void or_squares_note(or_squares *q, int64_t cells);

/* Build the squares now, on nthreads threads, unless another thread has begun them. */
void or_squares_build_now(or_squares *q, int nthreads);

/* The OR of the squares of side s from (x0, y0) in steps of s, the last of each row and column
 * moved back to end on x1, y1, in a table of type T. */
#define OR_SQUARES_READ(T, table, w, x0, y0, x1, y1, s, v)  \
    do {                                                    \
        const T *t_ = (const T *)(table);                   \
        int64_t lx_ = (x1) - (s) + 1, ly_ = (y1) - (s) + 1; \
        for (int64_t y_ = (y0);; y_ += (s)) {               \
            int64_t yy_ = y_ < ly_ ? y_ : ly_;              \
            for (int64_t x_ = (x0);; x_ += (s)) {           \
                int64_t xx_ = x_ < lx_ ? x_ : lx_;          \
                (v) |= t_[yy_ * (w) + xx_];                 \
                if (xx_ == lx_) break;                      \
            }                                               \
            if (yy_ == ly_) break;                          \
        }                                                   \
    } while (0)

/* The exact OR of the bitmasks in pixels [x0, x1] x [y0, y1] (inclusive, within the image,
 * x0 <= x1, y0 <= y1), in *out: the rectangle covered by overlapping squares of the largest
 * tabled side that fits its short side (2 x 2 of them for a square). Returns 0, leaving *out
 * alone, while the squares are not built or when it would take more than OR_SQUARE_MAX_READS. */
static inline int or_squares_query(const or_squares *q, int64_t x0, int64_t y0, int64_t x1,
                                   int64_t y1, uint64_t *out) {
    if (atomic_load_explicit(&q->state, memory_order_acquire) != OR_SQUARES_READY) return 0;
    int64_t side = (x1 - x0) < (y1 - y0) ? (x1 - x0 + 1) : (y1 - y0 + 1);
    int j = 63 - __builtin_clzll((uint64_t)side);
    if (j > q->levels - 1) j = q->levels - 1;
    int64_t s = (int64_t)1 << j, w = q->mdi->width;
    if ((((x1 - x0) >> j) + 1) * (((y1 - y0) >> j) + 1) > OR_SQUARE_MAX_READS) return 0;
    uint64_t v = 0;
    if (q->mdi->nbuckets == 32)
        OR_SQUARES_READ(uint32_t, q->table[j], w, x0, y0, x1, y1, s, v);
    else
        OR_SQUARES_READ(uint64_t, q->table[j], w, x0, y0, x1, y1, s, v);
    *out = v;
    return 1;
}

#endif /* MDI_CULL_H */
