/* cull.h: the OR pyramid of bucket bitmasks (§3.2's culling, in constant time). */
#ifndef MDI_CULL_H
#define MDI_CULL_H

#include "internal.h"

#define OR_PYRAMID_MAX_LEVELS 24

/* Level 0 holds every layered depth pixel's bitmask widened to 64 bits; the cell (i, j) of level
 * l is the OR of the 2^l x 2^l block of level-0 masks it covers. */
typedef struct or_pyramid {
    int levels;
    int64_t width[OR_PYRAMID_MAX_LEVELS], height[OR_PYRAMID_MAX_LEVELS];
    uint64_t *level[OR_PYRAMID_MAX_LEVELS];
} or_pyramid;

mdi_status or_pyramid_build(or_pyramid *p, const mdi_image *m, int nthreads);
void or_pyramid_free(or_pyramid *p);

/* A superset of the OR of the bitmasks in pixels [x0, x1] x [y0, y1] (inclusive, clipped to the
 * image): the level at which the rectangle spans at most 2 x 2 cells, those cells ORed. */
uint64_t or_pyramid_query(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1);

#endif /* MDI_CULL_H */
