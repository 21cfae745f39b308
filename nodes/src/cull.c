/* cull.c: the OR pyramid of bucket bitmasks, and its squares. */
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
            else if (m->steep) {
                const uint32_t *src = (const uint32_t *)m->mask,
                               *steep = (const uint32_t *)m->steep;
#pragma omp parallel for schedule(static) num_threads(nt)
                for (int64_t i = 0; i < n; ++i) dst[i] = src[i] | (uint64_t)steep[i] << 32;
            } else {
                const uint32_t *src = (const uint32_t *)m->mask;
#pragma omp parallel for schedule(static) num_threads(nt)
                for (int64_t i = 0; i < n; ++i) dst[i] = src[i];
            }
        } else {
            const uint64_t *src = p->level[l - 1], *src_all = p->all[l - 1];
            int64_t sw = p->width[l - 1], sh = p->height[l - 1];
            uint64_t keep = m->nbuckets == 64 ? ~0ULL : 0xffffffffULL; /* not the steep half */
#pragma omp parallel for schedule(static) num_threads(nt)
            for (int64_t y = 0; y < h; ++y)
                for (int64_t x = 0; x < w; ++x) {
                    uint64_t v = 0, a = ~0ULL;
                    for (int64_t dy = 0; dy < 2; ++dy)
                        for (int64_t dx = 0; dx < 2; ++dx) {
                            int64_t sx = 2 * x + dx, sy = 2 * y + dy;
                            if (sx < sw && sy < sh) {
                                v |= src[sy * sw + sx] & keep;
                                a &= src_all[sy * sw + sx] & keep;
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

/* Does cell (cx, cy) of level l (which meets box = {x0, y0, x1, y1}) hold `bit` in a pixel of
 * the box? Descends to that pixel, through the children nearest the box's centre first: a
 * witness near the centre stays inside the next, shifted, boxes that ask. */
static int cell_find(const or_pyramid *p, int l, int64_t cx, int64_t cy, const int64_t *box,
                     uint64_t bit, int64_t *wx, int64_t *wy, int64_t *cells) {
    ++*cells;
    if (!(p->level[l][cy * p->width[l] + cx] & bit)) return 0;
    if (l == 0) {
        *wx = cx;
        *wy = cy;
        return 1;
    }
    int64_t half = (int64_t)1 << (l - 1);
    int64_t fx = 2 * (2 * cx + 1) * half <= box[0] + box[2] ? 1 : 0; /* centre in the right half */
    int64_t fy = 2 * (2 * cy + 1) * half <= box[1] + box[3] ? 1 : 0;
    for (int64_t iy = 0; iy < 2; ++iy)
        for (int64_t ix = 0; ix < 2; ++ix) {
            int64_t dx = ix ^ fx, dy = iy ^ fy;
            int64_t qx = 2 * cx + dx, qy = 2 * cy + dy, qx0 = qx * half, qy0 = qy * half;
            if (qx < p->width[l - 1] && qy < p->height[l - 1] && qx0 <= box[2] && qy0 <= box[3] &&
                qx0 + half > box[0] && qy0 + half > box[1] &&
                cell_find(p, l - 1, qx, qy, box, bit, wx, wy, cells))
                return 1;
        }
    return 0;
}

int or_pyramid_find(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1,
                    uint64_t bit, int64_t *wx, int64_t *wy, int64_t *cells) {
    if (x0 < 0 || y0 < 0 || x1 >= p->width[0] || y1 >= p->height[0] || x0 > x1 || y0 > y1) return 0;
    int l = or_pyramid_level(p->levels, x0, y0, x1, y1);
    const int64_t box[4] = {x0, y0, x1, y1};
    for (int64_t y = y0 >> l; y <= (y1 >> l); ++y)
        for (int64_t x = x0 >> l; x <= (x1 >> l); ++x)
            if (cell_find(p, l, x, y, box, bit, wx, wy, cells)) return 1;
    return 0;
}

/* Does every pixel of cell (cx, cy) of level l that lies in box hold `bit`? The cell's AND says
 * yes for all of it; a cell inside the box without the bit in its AND has a pixel without it;
 * one across the box's edge asks its children that meet the box: those inside it first (one
 * read each, and a porous filter's answer is mostly there), then those across its edge. */
static int cell_all(const or_pyramid *p, int l, int64_t cx, int64_t cy, const int64_t *box,
                    uint64_t bit) {
    if (p->all[l][cy * p->width[l] + cx] & bit) return 1;
    if (l == 0) return 0;
    int64_t half = (int64_t)1 << (l - 1), across[4][2];
    int n = 0;
    for (int64_t dy = 0; dy < 2; ++dy)
        for (int64_t dx = 0; dx < 2; ++dx) {
            int64_t qx = 2 * cx + dx, qy = 2 * cy + dy, qx0 = qx * half, qy0 = qy * half;
            if (qx >= p->width[l - 1] || qy >= p->height[l - 1] || qx0 > box[2] || qy0 > box[3] ||
                qx0 + half <= box[0] || qy0 + half <= box[1])
                continue; /* outside the image or the box */
            if (qx0 >= box[0] && qy0 >= box[1] && qx0 + half - 1 <= box[2] &&
                qy0 + half - 1 <= box[3]) {
                if (!(p->all[l - 1][qy * p->width[l - 1] + qx] & bit)) return 0;
            } else {
                across[n][0] = qx;
                across[n++][1] = qy;
            }
        }
    for (int i = 0; i < n; ++i)
        if (!cell_all(p, l - 1, across[i][0], across[i][1], box, bit)) return 0;
    return 1;
}

int and_pyramid_all(const or_pyramid *p, int64_t x0, int64_t y0, int64_t x1, int64_t y1,
                    uint64_t bit) {
    if (x0 < 0 || y0 < 0 || x1 >= p->width[0] || y1 >= p->height[0] || x0 > x1 || y0 > y1) return 0;
    /* The corners and the centre first: where a blocker covers most of a filter, the pixels it
     * misses are mostly at the filter's edge, and one read each settles that. */
    const uint64_t *px = p->level[0];
    int64_t w = p->width[0], mx = x0 + (x1 - x0) / 2, my = y0 + (y1 - y0) / 2;
    if (!(px[y0 * w + x0] & px[y0 * w + x1] & px[y1 * w + x0] & px[y1 * w + x1] & px[my * w + mx] &
          bit))
        return 0;
    int l = or_pyramid_level(p->levels, x0, y0, x1, y1);
    const int64_t box[4] = {x0, y0, x1, y1};
    for (int64_t y = y0 >> l; y <= (y1 >> l); ++y)
        for (int64_t x = x0 >> l; x <= (x1 >> l); ++x)
            if (!cell_all(p, l, x, y, box, bit)) return 0;
    return 1;
}

void or_squares_init(or_squares *q, const mdi_image *m, int64_t build_after, int64_t work) {
    q->mdi = m;
    q->levels = 0;
    for (int j = 0; j < OR_SQUARE_LEVELS; ++j) q->table[j] = NULL;
    q->build_after = build_after;
    q->work = work;
    atomic_init(&q->done, 0);
    atomic_init(&q->cells, 0);
    atomic_init(&q->state, OR_SQUARES_NONE);
}

void or_squares_free(or_squares *q) {
    for (int j = 1; j < q->levels; ++j) free(q->table[j]);
    q->levels = 0;
}

/* Row y of the squares of side 2s: each the OR of the four of side s it is made of (rows y and
 * y + s of the table below). */
#define SQUARE_ROW(T, dst, src, w, y, s)                                  \
    do {                                                                  \
        const T *a_ = (const T *)(src) + (y) * (w), *b_ = a_ + (s) * (w); \
        T *d_ = (T *)(dst) + (y) * (w);                                   \
        for (int64_t x_ = 0; x_ <= (w) - 2 * (s); ++x_)                   \
            d_[x_] = a_[x_] | a_[x_ + (s)] | b_[x_] | b_[x_ + (s)];       \
    } while (0)

/* The squares of side 2^j for j = 1 .. while they fit, on nthreads threads. */
static mdi_status squares_build(or_squares *q, int nthreads) {
    const mdi_image *m = q->mdi;
    int64_t w = m->width, h = m->height;
    size_t cell = m->nbuckets == 32 ? sizeof(uint32_t) : sizeof(uint64_t);
    q->table[0] = (void *)m->mask;
    q->levels = 1;
    for (int j = 1; j < OR_SQUARE_LEVELS; ++j) {
        int64_t s = (int64_t)1 << j, half = s / 2;
        if (s > w || s > h) break;
        void *dst = malloc(cell * (size_t)(w * h));
        if (!dst) return MDI_ERR_MEMORY;
        q->table[j] = dst;
        q->levels = j + 1;
        const void *src = q->table[j - 1];
#pragma omp parallel for schedule(static) num_threads(mdi_threads(nthreads))
        for (int64_t y = 0; y <= h - s; ++y) {
            if (m->nbuckets == 32)
                SQUARE_ROW(uint32_t, dst, src, w, y, half);
            else
                SQUARE_ROW(uint64_t, dst, src, w, y, half);
        }
    }
    return MDI_OK;
}

/* Work done below this share of the run is counted as this share (the first searches say
 * little of the rest). */
#define SQUARES_MIN_SHARE 64

void or_squares_note(or_squares *q, int64_t cells) {
    int64_t total = atomic_fetch_add_explicit(&q->cells, cells, memory_order_relaxed) + cells;
    if (q->work > 0) {
        int64_t done = atomic_load_explicit(&q->done, memory_order_relaxed);
        if (2 * done > q->work) return; /* past half the run */
        int64_t floor = q->work / SQUARES_MIN_SHARE;
        double share = (double)(done > floor ? done : floor) / (double)q->work;
        if ((double)total * (1.0 - share) / share < (double)q->build_after) return;
    } else if (total < q->build_after) {
        return;
    }
    or_squares_build_now(q, 1);
}

void or_squares_build_now(or_squares *q, int nthreads) {
    int expected = OR_SQUARES_NONE;
    if (!atomic_compare_exchange_strong(&q->state, &expected, OR_SQUARES_BUILDING)) return;
    int ok = squares_build(q, nthreads) == MDI_OK;
    atomic_store_explicit(&q->state, ok ? OR_SQUARES_READY : OR_SQUARES_FAILED,
                          memory_order_release);
}
