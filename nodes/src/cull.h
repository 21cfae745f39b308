/* cull.h: the OR pyramid of bucket bitmasks (§3.2's culling, in constant time). */
#ifndef MDI_CULL_H
#define MDI_CULL_H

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

/* Level 0 holds every layered depth pixel's bitmask widened to 64 bits; the cell (i, j) of level
 * l is the OR of the 2^l x 2^l block of level-0 masks it covers, and in `all` their AND (level 0
 * is shared). */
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
 * the rectangle. On a yes, (*wx, *wy) is such a pixel (a witness). */
int or_pyramid_find(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1,
                    uint64_t bit, int64_t *wx, int64_t *wy);

/* A subset of the AND of the bitmasks in pixels [x0, x1] x [y0, y1] (inclusive): the AND of the
 * same cells, 0 unless the rectangle lies inside the image. A bit set in it is set in every
 * pixel of the rectangle. */
static inline uint64_t and_pyramid_query(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1,
                                         int64_t y1) {
    if (x0 < 0 || y0 < 0 || x1 >= p->width[0] || y1 >= p->height[0] || x0 > x1 || y0 > y1) return 0;
    int l = or_pyramid_level(p->levels, x0, y0, x1, y1);
    uint64_t v = ~0ULL;
    const uint64_t *lv = p->all[l];
    int64_t w = p->width[l];
    for (int64_t y = y0 >> l; y <= (y1 >> l); ++y)
        for (int64_t x = x0 >> l; x <= (x1 >> l); ++x) v &= lv[y * w + x];
    return v;
}

#endif /* MDI_CULL_H */
