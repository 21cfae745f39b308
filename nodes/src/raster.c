/* raster.c: triangles -> fragments per layered depth pixel (the light's MDI): one scan over
 * raster.h's scan converter (which the camera pass shares) keeps each depth pixel in its band of
 * rows and counts them; once the caller has laid the depth array out, the placing puts them in,
 * sorts each layered depth pixel and sets its bitmask, a band at a time. */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "raster.h"

/* ---- the MDI passes ------------------------------------------------------------------------ */

static int view_ok(const mdi_view *v) {
    return v && v->width > 0 && v->height > 0 && v->pixel_x > 0 && v->pixel_y > 0 &&
           v->width <= (1 << 20) && v->height <= (1 << 20);
}

/* Pixel rows a band holds. The scan sorts the depth pixels it finds into bands, and the placing
 * takes a band at a time: its layered depth pixels are one thread's, so they are counted and
 * placed without atomics, and sorted while they are in cache. */
#define BAND_ROWS 16

/* One depth pixel as the scan found it, before it is placed: its pixel within the band (view_ok's
 * width limit keeps BAND_ROWS rows of it within 32 bits), its depth and slope. */
typedef struct band_rec {
    uint32_t p;
    float d, s;
} band_rec;

/* Depth pixels of one band in chunks, never copied as they grow. The scan's threads each keep
 * their own chunks; a band's depth pixels arrive in any order, and the placing sorts each layered
 * depth pixel, so the MDI does not depend on it. */
#define CHUNK_RECS 2048
typedef struct band_chunk {
    struct band_chunk *next;
    int64_t n;
    band_rec rec[CHUNK_RECS];
} band_chunk;

typedef struct band_buf {
    band_chunk *first, *last;
} band_buf;

static void band_buf_free(band_buf *b) {
    for (band_chunk *c = b->first, *next; c; c = next) {
        next = c->next;
        free(c);
    }
    b->first = b->last = NULL;
}

/* b's chunks appended to `to`'s. */
static void band_buf_join(band_buf *to, band_buf *b) {
    if (!b->first) return;
    if (to->last)
        to->last->next = b->first;
    else
        to->first = b->first;
    to->last = b->last;
    b->first = b->last = NULL;
}

struct mdi_raster_scan {
    int64_t nbands, width, height;
    int slopes;
    band_buf *buf; /* per band */
};

typedef struct scan_ctx {
    double dmin, dmax;
    band_buf *buf; /* this thread's, per band */
    int slopes;
    int64_t *bytes; /* the depth pixels kept so far, in bytes, by all threads */
    int64_t max_bytes;
    int nomem;
} scan_ctx;

/* A new chunk at the end of band buffer b, within the call's budget. */
static int buf_grow(scan_ctx *c, band_buf *b) {
    int64_t more = (int64_t)sizeof(band_chunk);
    if (MDI_ATOMIC_ADD(c->bytes, more) + more > c->max_bytes) return 0;
    band_chunk *k = (band_chunk *)malloc(sizeof(band_chunk));
    if (!k) return 0;
    k->next = NULL;
    k->n = 0;
    band_buf_join(b, &(band_buf){k, k});
    return 1;
}

static void visit_scan(void *ctx, const raster_tri *t, int64_t i, int64_t j, double d) {
    scan_ctx *c = (scan_ctx *)ctx;
    if (d < c->dmin) c->dmin = d;
    if (d > c->dmax) c->dmax = d;
    band_buf *b = &c->buf[j / BAND_ROWS];
    if (c->nomem || ((!b->last || b->last->n == CHUNK_RECS) && !buf_grow(c, b))) {
        c->nomem = 1;
        return;
    }
    band_rec *r = &b->last->rec[b->last->n++];
    r->p = (uint32_t)((j % BAND_ROWS) * t->width + i);
    r->d = (float)d;
    r->s = 0.0f;
    if (c->slopes) {
        double dx = depth_at(t, (double)i + 1.5, (double)j + 0.5) - d;
        double dy = depth_at(t, (double)i + 0.5, (double)j + 1.5) - d;
        float sl = (float)fmax(fabs(dx), fabs(dy));
        r->s = sl >= 0.0f ? sl : INFINITY; /* NaN: steep */
    }
}

/* Band b's pixel range [*p0, *p1). */
static inline void band_pixels(int64_t width, int64_t npix, int64_t b, int64_t *p0, int64_t *p1) {
    *p0 = b * BAND_ROWS * width;
    *p1 = *p0 + BAND_ROWS * width < npix ? *p0 + BAND_ROWS * width : npix;
}

/* Scan every triangle once: each depth pixel kept in its band, the depth range; then count[]
 * from the bands. */
static mdi_status raster_scan(const float *tris, int64_t ntris, const mdi_view *view, int slopes,
                              int32_t *count, double *depth_min, double *depth_max,
                              int64_t max_bytes, mdi_raster_scan **out, int nthreads) {
    if (!view_ok(view) || ntris < 0 || (ntris > 0 && !tris) || !count || !out)
        return MDI_ERR_ARGUMENT;
    int64_t npix = view->width * view->height, nb = (view->height + BAND_ROWS - 1) / BAND_ROWS;
    mdi_raster_scan *scan = (mdi_raster_scan *)calloc(1, sizeof *scan);
    if (scan) scan->buf = (band_buf *)calloc((size_t)nb, sizeof(band_buf));
    if (!scan || !scan->buf) {
        mdi_raster_scan_free(scan);
        return MDI_ERR_MEMORY;
    }
    scan->nbands = nb;
    scan->width = view->width;
    scan->height = view->height;
    scan->slopes = slopes;
    double dmin = INFINITY, dmax = -INFINITY;
    int64_t bytes = 0;
    int nomem = 0;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        scan_ctx ctx = {INFINITY, -INFINITY, NULL, slopes, &bytes, max_bytes, 0};
        ctx.buf = (band_buf *)calloc((size_t)nb, sizeof(band_buf));
        ctx.nomem = !ctx.buf;
#pragma omp for schedule(dynamic, 256)
        for (int64_t k = 0; k < ntris; ++k)
            if (!ctx.nomem) raster_triangle(view, 0, 0, tris + k * 9, 1, k, visit_scan, &ctx);
#pragma omp critical
        {
            if (ctx.dmin < dmin) dmin = ctx.dmin;
            if (ctx.dmax > dmax) dmax = ctx.dmax;
            nomem |= ctx.nomem;
            if (ctx.buf)
                for (int64_t b = 0; b < nb; ++b) band_buf_join(&scan->buf[b], &ctx.buf[b]);
        }
        free(ctx.buf);
    }
    if (nomem) {
        mdi_raster_scan_free(scan);
        return MDI_ERR_MEMORY;
    }
    memset(count, 0, sizeof(int32_t) * (size_t)npix);
#pragma omp parallel for schedule(dynamic, 1) num_threads(mdi_threads(nthreads))
    for (int64_t b = 0; b < nb; ++b) {
        int64_t p0, p1;
        band_pixels(view->width, npix, b, &p0, &p1);
        for (const band_chunk *k = scan->buf[b].first; k; k = k->next)
            for (int64_t e = 0; e < k->n; ++e) ++count[p0 + k->rec[e].p];
    }
    if (depth_min) *depth_min = dmin;
    if (depth_max) *depth_max = dmax;
    *out = scan;
    return MDI_OK;
}

/* The counts alone: the scan's kept depth pixels are dropped (the package scans once and places
 * what it kept; this form serves callers that only count). */
mdi_status mdi_raster_count(const float *tris, int64_t ntris, const mdi_view *view, int32_t *count,
                            double *depth_min, double *depth_max, int nthreads) {
    mdi_raster_scan *scan = NULL;
    mdi_status st =
        raster_scan(tris, ntris, view, 0, count, depth_min, depth_max, INT64_MAX, &scan, nthreads);
    mdi_raster_scan_free(scan);
    return st;
}

mdi_status mdi_raster_scan_begin(const float *tris, int64_t ntris, const mdi_view *view, int slopes,
                                 int32_t *count, double *depth_min, double *depth_max,
                                 int64_t max_bytes, mdi_raster_scan **out, int nthreads) {
    if (!out) return MDI_ERR_ARGUMENT;
    *out = NULL;
    return raster_scan(tris, ntris, view, slopes != 0, count, depth_min, depth_max, max_bytes, out,
                       nthreads);
}

void mdi_raster_scan_free(mdi_raster_scan *scan) {
    if (!scan) return;
    if (scan->buf)
        for (int64_t b = 0; b < scan->nbands; ++b) band_buf_free(&scan->buf[b]);
    free(scan->buf);
    free(scan);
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

typedef struct place_ctx {
    const int32_t *offset, *count;
    float *depth, *slope; /* slope: NULL when not asked for */
    void *mask;
    int wide; /* 64-bit masks */
    int64_t nbuckets;
    double base, inv_size;
} place_ctx;

/* A layered depth pixel's bitmask, once all its depths are in. */
static void pixel_mask(const place_ctx *c, int64_t p) {
    put_bits(c->mask, c->wide, p,
             bucket_bits(c->depth, NULL, c->offset[p], c->offset[p] + c->count[p], c->base,
                         c->inv_size, c->nbuckets));
}

/* Band b's depth pixels into their places (cursor: the band's pixels, zeroed here), then each
 * of its layered depth pixels sorted and masked; returns 0 where the counts disagree. */
static int place_band(const place_ctx *c, band_buf *buf, int64_t p0, int64_t p1, int32_t *cursor,
                      uint64_t *keys, int32_t deepest) {
    int ok = 1;
    memset(cursor, 0, sizeof(int32_t) * (size_t)(p1 - p0));
    for (const band_chunk *k = buf->first; k; k = k->next)
        for (int64_t e = 0; e < k->n; ++e) {
            const band_rec *r = &k->rec[e];
            int64_t idx = p0 + r->p;
            int32_t slot = cursor[r->p]++;
            if (slot >= c->count[idx]) continue; /* counts of another scan: reported below */
            c->depth[c->offset[idx] + slot] = r->d;
            if (c->slope) c->slope[c->offset[idx] + slot] = r->s;
        }
    band_buf_free(buf); /* placed: the scan's memory goes back as the MDI's fills */
    for (int64_t p = p0; p < p1; ++p) {
        if (cursor[p - p0] != c->count[p]) ok = 0;
        if (c->count[p] > 1 && (keys || c->count[p] <= INSERTION_DEPTHS))
            sort_depths(c->depth + c->offset[p], c->slope ? c->slope + c->offset[p] : NULL,
                        c->count[p], keys, keys ? keys + deepest : NULL);
        if (c->count[p] > 0 && cursor[p - p0] == c->count[p]) pixel_mask(c, p);
    }
    return ok;
}

mdi_status mdi_raster_store(mdi_raster_scan *scan, int64_t npix, const int32_t *offset,
                            const int32_t *count, int64_t nbuckets, double bucket_base,
                            double bucket_size, void *mask, float *depth, float *slope,
                            int64_t ndepth, int nthreads) {
    if (!scan || npix != scan->width * scan->height || !offset || !count || !mask ||
        (nbuckets != 32 && nbuckets != 64) || !(bucket_size > 0) || (ndepth > 0 && !depth) ||
        (slope && !scan->slopes))
        return MDI_ERR_ARGUMENT;
    int wide = nbuckets == 64;
    memset(mask, 0, (size_t)npix * (wide ? 8 : 4));
    place_ctx c = {.offset = offset,
                   .count = count,
                   .depth = depth,
                   .slope = slope,
                   .mask = mask,
                   .wide = wide,
                   .nbuckets = nbuckets,
                   .base = bucket_base,
                   .inv_size = 1.0 / bucket_size};
    int32_t deepest = 0;
    for (int64_t p = 0; p < npix; ++p) {
        if (count[p] < 0 ||
            (count[p] > 0 && (offset[p] < 0 || (int64_t)offset[p] + count[p] > ndepth)))
            return MDI_ERR_ARGUMENT;
        deepest = count[p] > deepest ? count[p] : deepest;
    }
    int bad = 0, nomem = 0;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        /* The band's cursors, and the radix sort's two key arrays for the deepest pixel. */
        int32_t *cursor = (int32_t *)malloc(sizeof(int32_t) * (size_t)(BAND_ROWS * scan->width));
        uint64_t *keys = NULL;
        if (deepest > INSERTION_DEPTHS)
            keys = (uint64_t *)malloc(sizeof(uint64_t) * 2 * (size_t)deepest);
        if (!cursor || (deepest > INSERTION_DEPTHS && !keys)) {
#pragma omp atomic write
            nomem = 1;
        }
#pragma omp for schedule(dynamic, 1) reduction(| : bad)
        for (int64_t b = 0; b < scan->nbands; ++b) {
            if (!cursor) continue;
            int64_t p0, p1;
            band_pixels(scan->width, npix, b, &p0, &p1);
            bad |= !place_band(&c, &scan->buf[b], p0, p1, cursor, keys, deepest);
        }
        free(cursor);
        free(keys);
    }
    return nomem ? MDI_ERR_MEMORY : bad ? MDI_ERR_ARGUMENT : MDI_OK;
}

mdi_status mdi_raster_fill(const float *tris, int64_t ntris, const mdi_view *view,
                           const int32_t *offset, const int32_t *count, int64_t nbuckets,
                           double bucket_base, double bucket_size, void *mask, float *depth,
                           float *slope, int64_t ndepth, int nthreads) {
    if (!view_ok(view) || !offset || !count) return MDI_ERR_ARGUMENT;
    int32_t *own = (int32_t *)malloc(sizeof(int32_t) * (size_t)(view->width * view->height));
    if (!own) return MDI_ERR_MEMORY;
    mdi_raster_scan *scan = NULL;
    mdi_status st = mdi_raster_scan_begin(tris, ntris, view, slope != NULL, own, NULL, NULL,
                                          INT64_MAX, &scan, nthreads);
    free(own);
    if (st == MDI_OK)
        st = mdi_raster_store(scan, view->width * view->height, offset, count, nbuckets,
                              bucket_base, bucket_size, mask, depth, slope, ndepth, nthreads);
    mdi_raster_scan_free(scan);
    return st;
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
