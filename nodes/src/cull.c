/* cull.c: the OR pyramid of bucket bitmasks. */
#include <stdlib.h>
#include <string.h>

#include "cull.h"

void or_pyramid_free(or_pyramid *p) {
    for (int l = 0; l < p->levels; ++l) free(p->level[l]);
    p->levels = 0;
}

mdi_status or_pyramid_build(or_pyramid *p, const mdi_image *m, int nthreads) {
    memset(p, 0, sizeof *p);
    int64_t w = m->width, h = m->height;
    int nt = mdi_threads(nthreads);
    for (int l = 0; l < OR_PYRAMID_MAX_LEVELS; ++l) {
        p->width[l] = w;
        p->height[l] = h;
        p->level[l] = (uint64_t *)malloc(sizeof(uint64_t) * (size_t)(w * h));
        if (!p->level[l]) {
            or_pyramid_free(p);
            return MDI_ERR_MEMORY;
        }
        p->levels = l + 1;
        uint64_t *dst = p->level[l];
        if (l == 0) {
            int64_t n = w * h;
            if (m->nbuckets == 64)
                memcpy(dst, m->mask, sizeof(uint64_t) * (size_t)n);
            else {
                const uint32_t *src = (const uint32_t *)m->mask;
#pragma omp parallel for schedule(static) num_threads(nt)
                for (int64_t i = 0; i < n; ++i) dst[i] = src[i];
            }
        } else {
            const uint64_t *src = p->level[l - 1];
            int64_t sw = p->width[l - 1], sh = p->height[l - 1];
#pragma omp parallel for schedule(static) num_threads(nt)
            for (int64_t y = 0; y < h; ++y)
                for (int64_t x = 0; x < w; ++x) {
                    uint64_t v = 0;
                    for (int64_t dy = 0; dy < 2; ++dy)
                        for (int64_t dx = 0; dx < 2; ++dx) {
                            int64_t sx = 2 * x + dx, sy = 2 * y + dy;
                            if (sx < sw && sy < sh) v |= src[sy * sw + sx];
                        }
                    dst[y * w + x] = v;
                }
        }
        if (w == 1 && h == 1) break;
        w = (w + 1) / 2;
        h = (h + 1) / 2;
    }
    return MDI_OK;
}

uint64_t or_pyramid_query(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1) {
    int64_t W = p->width[0], H = p->height[0];
    if (x0 < 0) x0 = 0;
    if (y0 < 0) y0 = 0;
    if (x1 >= W) x1 = W - 1;
    if (y1 >= H) y1 = H - 1;
    if (x0 > x1 || y0 > y1) return 0;
    int l = 0;
    while (l + 1 < p->levels && (((x1 >> l) - (x0 >> l)) > 1 || ((y1 >> l) - (y0 >> l)) > 1)) ++l;
    uint64_t v = 0;
    const uint64_t *lv = p->level[l];
    int64_t w = p->width[l];
    for (int64_t y = y0 >> l; y <= (y1 >> l); ++y)
        for (int64_t x = x0 >> l; x <= (x1 >> l); ++x) v |= lv[y * w + x];
    return v;
}
