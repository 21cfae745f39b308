/* raster.c: triangles -> fragments per layered depth pixel (the light's MDI): the count and fill
 * passes over raster.h's scan converter, which the camera pass shares. */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "raster.h"

/* ---- the MDI passes ------------------------------------------------------------------------ */

typedef struct count_ctx {
    int32_t *count;
    double dmin, dmax;
} count_ctx;

static void visit_count(void *c, const raster_tri *t, int64_t i, int64_t j, double d) {
    count_ctx *ctx = (count_ctx *)c;
    MDI_ATOMIC_ADD(&ctx->count[j * t->width + i], 1);
    if (d < ctx->dmin) ctx->dmin = d;
    if (d > ctx->dmax) ctx->dmax = d;
}

static int view_ok(const mdi_view *v) {
    return v && v->width > 0 && v->height > 0 && v->pixel_x > 0 && v->pixel_y > 0 &&
           v->width <= (1 << 20) && v->height <= (1 << 20);
}

mdi_status mdi_raster_count(const float *tris, int64_t ntris, const mdi_view *view, int32_t *count,
                            double *depth_min, double *depth_max, int nthreads) {
    if (!view_ok(view) || ntris < 0 || (ntris > 0 && !tris) || !count) return MDI_ERR_ARGUMENT;
    int64_t npix = view->width * view->height;
    memset(count, 0, sizeof(int32_t) * (size_t)npix);
    double dmin = INFINITY, dmax = -INFINITY;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        count_ctx ctx = {count, INFINITY, -INFINITY};
#pragma omp for schedule(dynamic, 256)
        for (int64_t k = 0; k < ntris; ++k)
            raster_triangle(view, tris + k * 9, 1, k, visit_count, &ctx);
#pragma omp critical
        {
            if (ctx.dmin < dmin) dmin = ctx.dmin;
            if (ctx.dmax > dmax) dmax = ctx.dmax;
        }
    }
    if (depth_min) *depth_min = dmin;
    if (depth_max) *depth_max = dmax;
    return MDI_OK;
}

typedef struct fill_ctx {
    const int32_t *offset, *count;
    int32_t *cursor;
    float *depth, *slope; /* slope: NULL when not asked for */
    void *mask;
    int wide; /* 64-bit masks */
    int64_t nbuckets;
    double base, inv_size;
} fill_ctx;

static void visit_fill(void *c, const raster_tri *t, int64_t i, int64_t j, double d) {
    fill_ctx *ctx = (fill_ctx *)c;
    int64_t idx = j * t->width + i;
    int32_t slot = MDI_ATOMIC_ADD(&ctx->cursor[idx], 1);
    if (slot >= ctx->count[idx]) return; /* count from another view: reported after the pass */
    ctx->depth[ctx->offset[idx] + slot] = (float)d;
    if (ctx->slope) {
        double dx = depth_at(t, (double)i + 1.5, (double)j + 0.5) - d;
        double dy = depth_at(t, (double)i + 0.5, (double)j + 1.5) - d;
        float s = (float)fmax(fabs(dx), fabs(dy));
        ctx->slope[ctx->offset[idx] + slot] = s >= 0.0f ? s : INFINITY; /* NaN: steep */
    }
}

/* The buckets of depth[begin .. end) as stored (floats), only those of slope steeper than
 * MDI_STEEP_SLOPE buckets a pixel when `slope` is given (NaN: steep): a layered depth pixel's
 * bitmask, what the fill sets and mdi_bucket_masks rebuilds from a deep EXR's depths alone (no
 * per-sample mask channel), or its steep mask. */
static inline uint64_t bucket_bits(const float *depth, const float *slope, int64_t begin,
                                   int64_t end, double base, double inv_size, int64_t nbuckets) {
    uint64_t bits = 0;
    for (int64_t i = begin; i < end; ++i)
        if (!slope || !((double)slope[i] * inv_size <= MDI_STEEP_SLOPE))
            bits |= 1ULL << mdi_bucket((double)depth[i], base, inv_size, nbuckets);
    return bits;
}

/* Store a mask in its width. */
static inline void put_bits(void *mask, int wide, int64_t p, uint64_t bits) {
    if (wide)
        ((uint64_t *)mask)[p] = bits;
    else
        ((uint32_t *)mask)[p] = (uint32_t)bits;
}

/* A layered depth pixel's bitmask, once all its depths are in: one write a pixel, where an atomic
 * OR a depth pixel during the scan cost as much as the depth's store. */
static void pixel_mask(const fill_ctx *c, int64_t p) {
    put_bits(c->mask, c->wide, p,
             bucket_bits(c->depth, NULL, c->offset[p], c->offset[p] + c->count[p], c->base,
                         c->inv_size, c->nbuckets));
}

/* A float's bits as an unsigned key in the floats' order (negatives flipped whole, positives
 * above them), and back. */
static inline uint32_t float_key(float f) {
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return (b & 0x80000000u) ? ~b : b | 0x80000000u;
}

static inline float key_float(uint32_t k) {
    uint32_t b = (k & 0x80000000u) ? k & 0x7fffffffu : ~k;
    float f;
    memcpy(&f, &b, sizeof f);
    return f;
}

/* Layered depth pixels of at most this many depths are sorted by insertion, deeper ones by
 * radix (measured on the production stage, whose pixels hold up to 646). */
#define INSERTION_DEPTHS 32

/* Does depth pixel a sort after (dv, sv): by depth, then by slope (s NULL: depth only)? */
static inline int sorts_after(const float *d, const float *s, int32_t a, float dv, float sv) {
    return d[a] > dv || (s && d[a] == dv && s[a] > sv);
}

/* Sort a layered depth pixel's depths ascending, equal depths by slope, carrying the slopes
 * along (s may be NULL). `key` and `tmp` hold n entries each (radix only): an LSD radix sort of
 * 64-bit keys (depth key high, slope key low), a byte a pass, skipping the bytes all keys share
 * (the exponent's, mostly: one pixel's depths lie close together; all of the slope's without
 * slopes). */
static void sort_depths(float *d, float *s, int32_t n, uint64_t *key, uint64_t *tmp) {
    if (n <= INSERTION_DEPTHS) {
        for (int32_t i = 1; i < n; ++i) {
            float v = d[i], sv = s ? s[i] : 0.0f;
            int32_t k = i - 1;
            while (k >= 0 && sorts_after(d, s, k, v, sv)) {
                d[k + 1] = d[k];
                if (s) s[k + 1] = s[k];
                --k;
            }
            d[k + 1] = v;
            if (s) s[k + 1] = sv;
        }
        return;
    }
    for (int32_t i = 0; i < n; ++i)
        key[i] = (uint64_t)float_key(d[i]) << 32 | (s ? float_key(s[i]) : 0u);
    for (int shift = s ? 0 : 32; shift < 64; shift += 8) {
        int32_t start[256] = {0};
        for (int32_t i = 0; i < n; ++i) ++start[(key[i] >> shift) & 255u];
        if (start[(key[0] >> shift) & 255u] == n) continue; /* one byte for all */
        int32_t sum = 0;
        for (int b = 0; b < 256; ++b) {
            int32_t c = start[b];
            start[b] = sum;
            sum += c;
        }
        for (int32_t i = 0; i < n; ++i) tmp[start[(key[i] >> shift) & 255u]++] = key[i];
        uint64_t *t = key;
        key = tmp;
        tmp = t;
    }
    for (int32_t i = 0; i < n; ++i) {
        d[i] = key_float((uint32_t)(key[i] >> 32));
        if (s) s[i] = key_float((uint32_t)key[i]);
    }
}

mdi_status mdi_raster_fill(const float *tris, int64_t ntris, const mdi_view *view,
                           const int32_t *offset, const int32_t *count, int64_t nbuckets,
                           double bucket_base, double bucket_size, void *mask, float *depth,
                           float *slope, int64_t ndepth, int nthreads) {
    if (!view_ok(view) || ntris < 0 || (ntris > 0 && !tris) || !offset || !count || !mask ||
        (nbuckets != 32 && nbuckets != 64) || !(bucket_size > 0) || (ndepth > 0 && !depth))
        return MDI_ERR_ARGUMENT;
    int64_t npix = view->width * view->height;
    int wide = nbuckets == 64;
    memset(mask, 0, (size_t)npix * (wide ? 8 : 4));
    int32_t *cursor = (int32_t *)calloc((size_t)npix, sizeof(int32_t));
    if (!cursor) return MDI_ERR_MEMORY;
    fill_ctx base = {offset, count, cursor,   depth,       slope,
                     mask,   wide,  nbuckets, bucket_base, 1.0 / bucket_size};
    int32_t deepest = 0;
    for (int64_t p = 0; p < npix; ++p) deepest = count[p] > deepest ? count[p] : deepest;
    int bad = 0, nomem = 0;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        fill_ctx ctx = base;
#pragma omp for schedule(dynamic, 256)
        for (int64_t k = 0; k < ntris; ++k)
            raster_triangle(view, tris + k * 9, 1, k, visit_fill, &ctx);
        /* The radix sort's two key arrays, for the deepest pixel. */
        uint64_t *keys = NULL;
        if (deepest > INSERTION_DEPTHS) {
            keys = (uint64_t *)malloc(sizeof(uint64_t) * 2 * (size_t)deepest);
            if (!keys) {
#pragma omp atomic write
                nomem = 1;
            }
        }
#pragma omp for schedule(dynamic, 1024) reduction(| : bad)
        for (int64_t p = 0; p < npix; ++p) {
            if (cursor[p] != count[p]) bad |= 1;
            if (count[p] > 1 && (keys || count[p] <= INSERTION_DEPTHS))
                sort_depths(depth + offset[p], slope ? slope + offset[p] : NULL, count[p], keys,
                            keys ? keys + deepest : NULL);
            if (count[p] > 0 && cursor[p] == count[p]) pixel_mask(&ctx, p);
        }
        free(keys);
    }
    free(cursor);
    return nomem ? MDI_ERR_MEMORY : bad ? MDI_ERR_ARGUMENT : MDI_OK;
}

/* Where each of npix layered depth pixels' depths start in a packed depth array: start[p] =
 * count[0] + .. + count[p - 1], npix + 1 entries (malloc'ed; the caller frees). */
static mdi_status pixel_starts(const int32_t *count, int64_t npix, int64_t **out) {
    int64_t *start = (int64_t *)malloc(sizeof(int64_t) * (size_t)(npix + 1));
    if (!start) return MDI_ERR_MEMORY;
    start[0] = 0;
    for (int64_t p = 0; p < npix; ++p) {
        if (count[p] < 0) {
            free(start);
            return MDI_ERR_ARGUMENT;
        }
        start[p + 1] = start[p] + count[p];
    }
    *out = start;
    return MDI_OK;
}

/* The masks of npix layered depth pixels from their packed depths: every bucket's bit, or when
 * `steep` only those of steep slopes (`slope` then required), ANDed with `within` (the MDI's own
 * masks) when not NULL. */
static mdi_status masks_from_depths(const float *depth, int steep, const float *slope,
                                    const int32_t *count, int64_t npix, int64_t nbuckets,
                                    double bucket_base, double bucket_size, const void *within,
                                    void *out, int nthreads) {
    if (npix < 0 || !count || !out || (nbuckets != 32 && nbuckets != 64) || !(bucket_size > 0))
        return MDI_ERR_ARGUMENT;
    int64_t *start = NULL;
    mdi_status st = pixel_starts(count, npix, &start);
    if (st != MDI_OK) return st;
    if (start[npix] > 0 && (!depth || (steep && !slope))) {
        free(start);
        return MDI_ERR_ARGUMENT;
    }
    double inv = 1.0 / bucket_size;
    int wide = nbuckets == 64;
#pragma omp parallel for schedule(static, 4096) num_threads(mdi_threads(nthreads))
    for (int64_t p = 0; p < npix; ++p) {
        uint64_t keep = !within ? ~0ULL
                        : wide  ? ((const uint64_t *)within)[p]
                                : ((const uint32_t *)within)[p];
        put_bits(
            out, wide, p,
            keep & bucket_bits(depth, slope, start[p], start[p + 1], bucket_base, inv, nbuckets));
    }
    free(start);
    return MDI_OK;
}

mdi_status mdi_bucket_masks(const float *depth, const int32_t *count, int64_t npix,
                            int64_t nbuckets, double bucket_base, double bucket_size, void *mask,
                            int nthreads) {
    return masks_from_depths(depth, 0, NULL, count, npix, nbuckets, bucket_base, bucket_size, NULL,
                             mask, nthreads);
}

mdi_status mdi_steep_masks(const float *depth, const float *slope, const int32_t *count,
                           int64_t npix, int64_t nbuckets, double bucket_base, double bucket_size,
                           const void *mask, void *steep, int nthreads) {
    return masks_from_depths(depth, 1, slope, count, npix, nbuckets, bucket_base, bucket_size, mask,
                             steep, nthreads);
}

mdi_status mdi_view_bounds(const float *tris, int64_t ntris, const mdi_view *view,
                           double screen_limit, double out[6], int nthreads) {
    if (!view || !out || ntris < 0 || (ntris > 0 && !tris)) return MDI_ERR_ARGUMENT;
    double b[6] = {INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY, -INFINITY};
    int64_t nv = ntris * 3;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        double l[6] = {INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY, -INFINITY};
#pragma omp for schedule(static)
        for (int64_t i = 0; i < nv; ++i) {
            double p[3] = {tris[i * 3], tris[i * 3 + 1], tris[i * 3 + 2]}, v[3];
            mdi_xform_point(view->world_to_view, p, v);
            double w = -v[2], sx = v[0], sy = v[1], d = w;
            if (view->perspective) {
                if (!(w > view->near_clip)) continue;
                sx = fmax(-screen_limit, fmin(screen_limit, sx / w));
                sy = fmax(-screen_limit, fmin(screen_limit, sy / w));
                d = sqrt(mdi_dot3(v, v));
            }
            /* As fmin/fmax do, a NaN never replaces a bound (comparisons with it are false). */
            if (sx < l[0]) l[0] = sx;
            if (sx > l[1]) l[1] = sx;
            if (sy < l[2]) l[2] = sy;
            if (sy > l[3]) l[3] = sy;
            if (d < l[4]) l[4] = d;
            if (d > l[5]) l[5] = d;
        }
#pragma omp critical
        for (int k = 0; k < 6; k += 2) {
            b[k] = fmin(b[k], l[k]);
            b[k + 1] = fmax(b[k + 1], l[k + 1]);
        }
    }
    if (!(b[0] <= b[1])) return MDI_ERR_ARGUMENT;
    for (int k = 0; k < 6; ++k) out[k] = b[k];
    return MDI_OK;
}
