/* cull.c: the OR pyramid of bucket bitmasks. */
#include <stdlib.h>
#include <string.h>

#include "cull.h"

void or_pyramid_free(or_pyramid *p) {
    for (int l = 0; l < p->levels; ++l) {
        free(p->level[l]);
        if (l > 0) free(p->all[l]);
    }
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
        p->all[l] = l == 0 ? p->level[0] : (uint64_t *)malloc(sizeof(uint64_t) * (size_t)(w * h));
        if (!p->level[l] || !p->all[l]) {
            free(p->level[l]);
            if (l > 0) free(p->all[l]);
            or_pyramid_free(p);
            return MDI_ERR_MEMORY;
        }
        p->levels = l + 1;
        uint64_t *dst = p->level[l], *dst_all = p->all[l];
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
            const uint64_t *src = p->level[l - 1], *src_all = p->all[l - 1];
            int64_t sw = p->width[l - 1], sh = p->height[l - 1];
#pragma omp parallel for schedule(static) num_threads(nt)
            for (int64_t y = 0; y < h; ++y)
                for (int64_t x = 0; x < w; ++x) {
                    uint64_t v = 0, a = ~0ULL;
                    for (int64_t dy = 0; dy < 2; ++dy)
                        for (int64_t dx = 0; dx < 2; ++dx) {
                            int64_t sx = 2 * x + dx, sy = 2 * y + dy;
                            if (sx < sw && sy < sh) {
                                v |= src[sy * sw + sx];
                                a &= src_all[sy * sw + sx];
                            }
                        }
                    dst[y * w + x] = v;
                    dst_all[y * w + x] = a;
                }
        }
        if (w == 1 && h == 1) break;
        w = (w + 1) / 2;
        h = (h + 1) / 2;
    }
    return MDI_OK;
}
