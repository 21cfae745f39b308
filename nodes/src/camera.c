/* camera.c: the camera pass. A z-buffer of subpixel x subpixel samples per camera pixel (one
 * 64-bit word per sample: the depth's bits over the triangle index, so an atomic minimum keeps the
 * nearest and breaks ties by index, whatever the thread count), then per pixel the visible
 * surfaces grouped into at most max_frags fragments with coverage, like the paper's A-buffer. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "raster.h"

/* Side of a tile of the hierarchical z (below), in sub-samples. */
#define HIZ_TILE 16

/* Tiles across n sub-samples (the last one partial). */
static inline int64_t hiz_tiles_across(int64_t n) { return (n + HIZ_TILE - 1) / HIZ_TILE; }

/* The z-buffer of a window of the camera's sub-sample grid: sub-samples x0 .. x0 + W - 1,
 * y0 .. y0 + H - 1 of the frame (W x H: the fine view's size). */
typedef struct zbuf_ctx {
    uint64_t *key;
    uint8_t *dirty; /* per tile of the hierarchical z, set where a key was lowered (or NULL) */
    int64_t tiles_x;
    int64_t x0, y0;
    double far_clip; /* sub-samples farther along the view axis are not seen */
} zbuf_ctx;

static inline uint64_t depth_key(double d, int64_t tri) {
    float f = (float)d;
    uint32_t bits;
    memcpy(&bits, &f, sizeof bits); /* positive floats order like their bits */
    return ((uint64_t)bits << 32) | (uint32_t)tri;
}

static void visit_zbuf(void *c, const raster_tri *t, int64_t i, int64_t j, double d) {
    const zbuf_ctx *z = (const zbuf_ctx *)c;
    if (d > z->far_clip) return; /* the far plane clips each sub-sample, as a GPU's depth clip */
    i -= z->x0;
    j -= z->y0;
    uint64_t *slot = &z->key[j * t->width + i];
    uint64_t k = depth_key(d, t->index), cur = __atomic_load_n(slot, __ATOMIC_RELAXED);
    while (k < cur) {
        if (__atomic_compare_exchange_n(slot, &cur, k, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
            if (z->dirty)
                __atomic_store_n(&z->dirty[(j / HIZ_TILE) * z->tiles_x + i / HIZ_TILE], 1,
                                 __ATOMIC_RELAXED);
            break;
        }
    }
}

/* ---- hierarchical z: triangles front to back, those hidden behind what is already drawn skipped.
 *
 * The z-buffer ends as the minimum key of every triangle at every sub-sample whatever the order,
 * so a triangle that cannot lower any key it covers may be left out: the result is the same, bit
 * for bit. Triangles are drawn nearest first, in phases; between phases each tile of sub-samples
 * gets the largest key it holds (empty sub-samples hold the largest of all). A triangle whose
 * smallest possible key exceeds the largest key of every tile its box touches is hidden. */

/* Tiles a triangle's box may touch and still be tested (larger ones are drawn). */
#define HIZ_MAX_TILES 16

/* Hierarchical z only where there is a triangle for every this many sub-samples or fewer (the
 * production stage has one for 6; the tree, the forest and the example stage, with one for 50
 * or more, were 20-30 % slower with it). */
#define HIZ_SAMPLES_PER_TRIANGLE 8

/* Vertices farther than this many image sides from the origin: no bound (always drawn). */
#define HIZ_REACH 3.0

/* The smallest depth a triangle's sub-samples can get (1/w is interpolated, so inside the
 * triangle w is at least its vertices' least), lowered by a relative 1e-5, as a key's upper half.
 * The margin is far above the interpolation's rounding wherever the vertices lie within a few
 * image widths and the triangle covers a hundredth of a sub-sample or more (its plane's rounding
 * grows with the coordinates over the triangle's height); elsewhere, and for a vertex at or
 * behind the near plane, the bound is 0: such triangles are always drawn. */
typedef struct hiz_tri {
    uint32_t near_key;
    int32_t tx0, ty0, tx1, ty1; /* its box's tiles, inclusive */
} hiz_tri;

static hiz_tri hiz_bound(const mdi_view *fine, int64_t ox, int64_t oy, const float *t) {
    hiz_tri h = {0, 0, 0, -1, -1};
    double lo = INFINITY, x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY, X[3], Y[3];
    for (int k = 0; k < 3; ++k) {
        double p[3] = {t[3 * k], t[3 * k + 1], t[3 * k + 2]}, v[3], px, py, d;
        mdi_xform_point(fine->world_to_view, p, v);
        if (!(-v[2] > fine->near_clip) || !mdi_project(fine, v, 0, &px, &py, &d) || !isfinite(px) ||
            !isfinite(py) || !(d > 0))
            return h;
        px -= (double)ox; /* in the window's sub-samples: its tiles */
        py -= (double)oy;
        if (fabs(px) > HIZ_REACH * (double)fine->width ||
            fabs(py) > HIZ_REACH * (double)fine->height)
            return h;
        X[k] = px;
        Y[k] = py;
        lo = mdi_min(lo, d);
        x0 = mdi_min(x0, px);
        x1 = mdi_max(x1, px);
        y0 = mdi_min(y0, py);
        y1 = mdi_max(y1, py);
    }
    if (!(0.5 * fabs((X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0])) >= 0.01))
        return h;
    int64_t ntx = hiz_tiles_across(fine->width), nty = hiz_tiles_across(fine->height);
    int64_t a = mdi_ifloor(x0) / HIZ_TILE, b = mdi_ifloor(x1) / HIZ_TILE;
    int64_t c = mdi_ifloor(y0) / HIZ_TILE, e = mdi_ifloor(y1) / HIZ_TILE;
    h.tx0 = (int32_t)(a < 0 ? 0 : a > ntx - 1 ? ntx - 1 : a);
    h.tx1 = (int32_t)(b < 0 ? 0 : b > ntx - 1 ? ntx - 1 : b);
    h.ty0 = (int32_t)(c < 0 ? 0 : c > nty - 1 ? nty - 1 : c);
    h.ty1 = (int32_t)(e < 0 ? 0 : e > nty - 1 ? nty - 1 : e);
    float f = (float)(lo * (1.0 - 1e-5));
    memcpy(&h.near_key, &f, sizeof f); /* positive: orders like its bits */
    return h;
}

/* Is the triangle behind everything drawn in every tile its box touches? */
static int hiz_hidden(const hiz_tri *h, const uint64_t *tile_max, int64_t ntx) {
    if (!h->near_key) return 0;
    if ((int64_t)(h->tx1 - h->tx0 + 1) * (h->ty1 - h->ty0 + 1) > HIZ_MAX_TILES) return 0;
    uint64_t near = (uint64_t)h->near_key << 32;
    for (int32_t y = h->ty0; y <= h->ty1; ++y)
        for (int32_t x = h->tx0; x <= h->tx1; ++x)
            if (tile_max[y * ntx + x] >= near) return 0;
    return 1;
}

/* The largest key of each tile where one was lowered since the last call. */
static void hiz_tiles(const uint64_t *keys, int64_t w, int64_t h, uint8_t *dirty,
                      uint64_t *tile_max, int nt) {
    int64_t ntx = hiz_tiles_across(w), nty = hiz_tiles_across(h);
#pragma omp parallel for schedule(static) num_threads(nt)
    for (int64_t ty = 0; ty < nty; ++ty)
        for (int64_t tx = 0; tx < ntx; ++tx) {
            if (!dirty[ty * ntx + tx]) continue;
            dirty[ty * ntx + tx] = 0;
            uint64_t m = 0;
            for (int64_t y = ty * HIZ_TILE; y < (ty + 1) * HIZ_TILE && y < h; ++y) {
                const uint64_t *row = keys + y * w;
                for (int64_t x = tx * HIZ_TILE; x < (tx + 1) * HIZ_TILE && x < w; ++x)
                    m = row[x] > m ? row[x] : m;
            }
            tile_max[ty * ntx + tx] = m;
        }
}

/* order[0 .. n): the triangles by ascending near key, to 16 bits of the keys' range (the order
 * only makes the skipping pay: any order gives the same z-buffer), then by index: one counting
 * pass. Triangles without a bound go first. */
static int hiz_order(const hiz_tri *h, int64_t n, uint32_t *order) {
    uint32_t lo = UINT32_MAX, hi = 0;
    for (int64_t i = 0; i < n; ++i)
        if (h[i].near_key) {
            lo = h[i].near_key < lo ? h[i].near_key : lo;
            hi = h[i].near_key > hi ? h[i].near_key : hi;
        }
    int shift = 0;
    while (hi > lo && ((hi - lo) >> shift) > 65534u) ++shift;
    int64_t *start = (int64_t *)calloc(65536, sizeof(int64_t));
    uint16_t *bin = (uint16_t *)malloc(sizeof(uint16_t) * (size_t)(n ? n : 1));
    if (!start || !bin) {
        free(start);
        free(bin);
        return 0;
    }
    for (int64_t i = 0; i < n; ++i) {
        bin[i] = h[i].near_key ? (uint16_t)(((h[i].near_key - lo) >> shift) + 1) : 0;
        ++start[bin[i]];
    }
    int64_t sum = 0;
    for (int b = 0; b < 65536; ++b) {
        int64_t c = start[b];
        start[b] = sum;
        sum += c;
    }
    for (int64_t i = 0; i < n; ++i) order[start[bin[i]]++] = (uint32_t)i;
    free(start);
    free(bin);
    return 1;
}

/* The z-buffer pass: every triangle, nearest first, in phases that end at these fractions of the
 * list; the hidden ones skipped (the production stage, 1.4M triangles at a depth complexity of
 * 22: 80 % skipped, the pass 0.60 -> 0.33 s on 2 threads; phases at 1/16, 1/4, 1 skip 49 %, and
 * thirteen phases cost more in tile passes than they save). */
static const double HIZ_PHASES[] = {1.0 / 16, 1.0 / 8, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0};

static mdi_status zbuffer_pass(const float *tris, int64_t ntris, const mdi_view *fine, int64_t ox,
                               int64_t oy, double far_clip, uint64_t *keys, int hiz, int nt) {
    zbuf_ctx zc = {keys, NULL, 0, ox, oy, far_clip};
    if (hiz < 0) hiz = ntris >= fine->width * fine->height / HIZ_SAMPLES_PER_TRIANGLE;
    if (!hiz) {
        /* Few triangles for the sub-samples: the phases' tile passes would cost more than the
         * skipping saves. */
#pragma omp parallel for schedule(dynamic, 256) num_threads(nt)
        for (int64_t k = 0; k < ntris; ++k)
            raster_triangle(fine, ox, oy, tris + k * 9, 0, k, visit_zbuf, &zc);
        return MDI_OK;
    }
    int64_t ntx = hiz_tiles_across(fine->width);
    int64_t nty = hiz_tiles_across(fine->height);
    hiz_tri *h = (hiz_tri *)malloc(sizeof(hiz_tri) * (size_t)(ntris ? ntris : 1));
    uint32_t *order = (uint32_t *)malloc(sizeof(uint32_t) * (size_t)(ntris ? ntris : 1));
    uint64_t *tile_max = (uint64_t *)malloc(sizeof(uint64_t) * (size_t)(ntx * nty));
    uint8_t *dirty = (uint8_t *)calloc((size_t)(ntx * nty), 1);
    int ok = h && order && tile_max && dirty;
    hiz_tri *hs = NULL; /* h in drawing order: the phases read it in a row */
    if (ok) {
#pragma omp parallel for schedule(static) num_threads(nt)
        for (int64_t k = 0; k < ntris; ++k) h[k] = hiz_bound(fine, ox, oy, tris + k * 9);
        ok = hiz_order(h, ntris, order);
        hs = ok ? (hiz_tri *)malloc(sizeof(hiz_tri) * (size_t)(ntris ? ntris : 1)) : NULL;
        ok = hs != NULL;
    }
    if (ok) {
#pragma omp parallel for schedule(static) num_threads(nt)
        for (int64_t i = 0; i < ntris; ++i) hs[i] = h[order[i]];
    }
    free(h);
    h = NULL;
    if (ok) {
        zc.dirty = dirty;
        zc.tiles_x = ntx;
        for (int64_t i = 0; i < ntx * nty; ++i) tile_max[i] = UINT64_MAX; /* nothing drawn yet */
        int64_t begin = 0;
        size_t nph = sizeof HIZ_PHASES / sizeof HIZ_PHASES[0];
        for (size_t ph = 0; ph < nph; ++ph) {
            int64_t end = ph + 1 == nph ? ntris : (int64_t)((double)ntris * HIZ_PHASES[ph]);
            if (ph > 0) hiz_tiles(keys, fine->width, fine->height, dirty, tile_max, nt);
#pragma omp parallel for schedule(dynamic, 256) num_threads(nt)
            for (int64_t i = begin; i < end; ++i) {
                int64_t k = order[i];
                if (!hiz_hidden(&hs[i], tile_max, ntx))
                    raster_triangle(fine, ox, oy, tris + k * 9, 0, k, visit_zbuf, &zc);
            }
            begin = end;
        }
    }
    free(h);
    free(hs);
    free(order);
    free(tile_max);
    free(dirty);
    return ok ? MDI_OK : MDI_ERR_MEMORY;
}

/* A group of sub-samples (or a merged fragment). */
typedef struct frag {
    int64_t tri; /* triangle of the largest contributor */
    int n;       /* sub-samples */
    int nmain;   /* sub-samples of `tri` */
    double p[3], nrm[3], col[3], depth;
} frag;

static void tri_normal(const float *t, double n[3]) {
    double e1[3], e2[3];
    for (int c = 0; c < 3; ++c) {
        e1[c] = t[3 + c] - t[c];
        e2[c] = t[6 + c] - t[c];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double l = sqrt(mdi_dot3(n, n));
    if (l > 0)
        for (int c = 0; c < 3; ++c) n[c] /= l;
}

/* Merge b into a; `average` moves the position (same surface), otherwise a keeps its own. */
static void merge(frag *a, const frag *b, int average) {
    double wa = a->n, wb = b->n, w = wa + wb;
    for (int c = 0; c < 3; ++c) {
        if (average) {
            a->p[c] = (a->p[c] * wa + b->p[c] * wb) / w;
            a->nrm[c] = a->nrm[c] * wa + b->nrm[c] * wb;
        }
        a->col[c] = (a->col[c] * wa + b->col[c] * wb) / w;
    }
    if (average) {
        a->depth = (a->depth * wa + b->depth * wb) / w;
        double l = sqrt(mdi_dot3(a->nrm, a->nrm));
        if (l > 0)
            for (int c = 0; c < 3; ++c) a->nrm[c] /= l;
    }
    if (b->nmain > a->nmain) {
        a->tri = b->tri;
        a->nmain = b->nmain;
    }
    a->n += b->n;
}

typedef struct pixel_ctx {
    const float *tris, *colors;
    const mdi_view *cam;
    double cam_to_world[16];
    int sub;
    int64_t x0, y0; /* the frame's pixel of the window's pixel (0, 0) */
} pixel_ctx;

/* The world point where the camera ray through (px, py) meets the triangle's plane. */
static void hit_on_plane(const pixel_ctx *c, const float *t, const double n[3], double px,
                         double py, double out[3], double *depth) {
    double o[3], d[3], ow[3], dw[3];
    mdi_pixel_ray(c->cam, px, py, o, d);
    mdi_xform_point(c->cam_to_world, o, ow);
    mdi_xform_dir(c->cam_to_world, d, dw);
    double v0[3] = {t[0], t[1], t[2]}, r[3];
    for (int k = 0; k < 3; ++k) r[k] = v0[k] - ow[k];
    double den = mdi_dot3(dw, n), s = den != 0 ? mdi_dot3(r, n) / den : 0;
    for (int k = 0; k < 3; ++k) out[k] = ow[k] + s * dw[k];
    double pv[3];
    mdi_xform_point(c->cam->world_to_view, out, pv);
    *depth = -pv[2];
}

/* Nearer first, then the lower triangle index (a pixel's groups are distinct triangles). */
static inline int frag_before(const frag *x, const frag *y) {
    return x->depth != y->depth ? x->depth < y->depth : x->tri < y->tri;
}

/* A pixel's groups (at most subpixel^2 = 64) in that order, by insertion. */
static void sort_frags(frag *g, int n) {
    for (int i = 1; i < n; ++i) {
        frag v = g[i];
        int k = i - 1;
        while (k >= 0 && frag_before(&v, &g[k])) {
            g[k + 1] = g[k];
            --k;
        }
        g[k + 1] = v;
    }
}

static int resolve_pixel(const pixel_ctx *c, const uint64_t *keys, int64_t x, int64_t y,
                         int64_t fine_w, int max_frags, frag *g) {
    int s = c->sub, ng = 0;
    /* Group sub-samples by triangle, accumulating their sub-pixel positions. */
    double sx[64], sy[64];
    for (int b = 0; b < s; ++b)
        for (int a = 0; a < s; ++a) {
            uint64_t k = keys[(y * s + b) * fine_w + (x * s + a)];
            if (k == UINT64_MAX) continue;
            int64_t tri = (int64_t)(uint32_t)(k & 0xffffffffu);
            int gi = 0;
            while (gi < ng && g[gi].tri != tri) ++gi;
            if (gi == ng) {
                g[ng].tri = tri;
                g[ng].n = 0;
                sx[ng] = sy[ng] = 0;
                ++ng;
            }
            g[gi].n++;
            sx[gi] += (double)((c->x0 + x) * s + a) + 0.5; /* the frame's sub-sample */
            sy[gi] += (double)((c->y0 + y) * s + b) + 0.5;
        }
    for (int i = 0; i < ng; ++i) {
        const float *t = c->tris + g[i].tri * 9;
        tri_normal(t, g[i].nrm);
        hit_on_plane(c, t, g[i].nrm, sx[i] / g[i].n / s, sy[i] / g[i].n / s, g[i].p, &g[i].depth);
        /* Face the camera. */
        double eye[3] = {0, 0, 0}, ew[3], toward[3];
        if (c->cam->perspective) {
            mdi_xform_point(c->cam_to_world, eye, ew);
            for (int k = 0; k < 3; ++k) toward[k] = ew[k] - g[i].p[k];
        } else {
            double back[3] = {0, 0, 1};
            mdi_xform_dir(c->cam_to_world, back, toward);
        }
        if (mdi_dot3(toward, g[i].nrm) < 0)
            for (int k = 0; k < 3; ++k) g[i].nrm[k] = -g[i].nrm[k];
        for (int k = 0; k < 3; ++k) g[i].col[k] = c->colors ? c->colors[g[i].tri * 3 + k] : 0.18;
        g[i].nmain = g[i].n;
    }
    sort_frags(g, ng);
    /* Neighbours in depth that are one surface (1 % apart, normals within ~25 degrees) merge. */
    int nf = 0;
    for (int i = 0; i < ng; ++i) {
        if (nf > 0 && fabs(g[i].depth - g[nf - 1].depth) <= 0.01 * g[nf - 1].depth &&
            mdi_dot3(g[i].nrm, g[nf - 1].nrm) > 0.9)
            merge(&g[nf - 1], &g[i], 1);
        else
            g[nf++] = g[i];
    }
    /* Too many: the smallest gives its coverage to its nearest neighbour in depth. */
    while (nf > max_frags) {
        int m = 0;
        for (int i = 1; i < nf; ++i)
            if (g[i].n < g[m].n) m = i;
        int into =
            m == 0 ? 1
            : m == nf - 1
                ? m - 1
                : (g[m].depth - g[m - 1].depth <= g[m + 1].depth - g[m].depth ? m - 1 : m + 1);
        merge(&g[into], &g[m], 0);
        memmove(&g[m], &g[m + 1], sizeof(frag) * (size_t)(nf - m - 1));
        --nf;
    }
    return nf;
}

static mdi_status camera_pass(const float *tris, const float *colors, int64_t ntris,
                              const mdi_view *camera, int64_t x0, int64_t y0, double far_clip,
                              int subpixel, int max_frags, const mdi_fragments *out, int hiz,
                              int nthreads);

mdi_status mdi_camera_pass(const float *tris, const float *colors, int64_t ntris,
                           const mdi_view *camera, int subpixel, int max_frags,
                           const mdi_fragments *out, int nthreads) {
    return camera_pass(tris, colors, ntris, camera, 0, 0, INFINITY, subpixel, max_frags, out, -1,
                       nthreads);
}

mdi_status mdi_camera_pass_window(const float *tris, const float *colors, int64_t ntris,
                                  const mdi_view *camera, int64_t x0, int64_t y0, double far_clip,
                                  int subpixel, int max_frags, const mdi_fragments *out,
                                  int nthreads) {
    return camera_pass(tris, colors, ntris, camera, x0, y0, far_clip, subpixel, max_frags, out, -1,
                       nthreads);
}

mdi_status mdi_camera_pass_hiz(const float *tris, const float *colors, int64_t ntris,
                               const mdi_view *camera, int subpixel, int max_frags,
                               const mdi_fragments *out, int hiz, int nthreads) {
    return camera_pass(tris, colors, ntris, camera, 0, 0, INFINITY, subpixel, max_frags, out, hiz,
                       nthreads);
}

static mdi_status camera_pass(const float *tris, const float *colors, int64_t ntris,
                              const mdi_view *camera, int64_t x0, int64_t y0, double far_clip,
                              int subpixel, int max_frags, const mdi_fragments *out, int hiz,
                              int nthreads) {
    if (!camera || !out || subpixel < 1 || subpixel > 8 || max_frags < 1 || max_frags > 64 ||
        ntris < 0 || (ntris > 0 && !tris) || ntris > (int64_t)UINT32_MAX - 1 || camera->width < 1 ||
        camera->height < 1 || !(camera->pixel_x > 0) || !(camera->pixel_y > 0) ||
        llabs(x0) > MDI_MAX_WINDOW_ORIGIN || llabs(y0) > MDI_MAX_WINDOW_ORIGIN ||
        !(far_clip > camera->near_clip))
        return MDI_ERR_ARGUMENT;
    pixel_ctx pc = {tris, colors, camera, {0}, subpixel, x0, y0};
    if (!mdi_invert4(camera->world_to_view, pc.cam_to_world)) return MDI_ERR_ARGUMENT;
    mdi_view fine = *camera;
    fine.width = camera->width * subpixel;
    fine.height = camera->height * subpixel;
    fine.pixel_x = camera->pixel_x / subpixel;
    fine.pixel_y = camera->pixel_y / subpixel;
    size_t nfine = (size_t)fine.width * (size_t)fine.height;
    uint64_t *keys = (uint64_t *)malloc(nfine * sizeof(uint64_t));
    if (!keys) return MDI_ERR_MEMORY;
    memset(keys, 0xff, nfine * sizeof(uint64_t));
    int nt = mdi_threads(nthreads);
    mdi_status zst =
        zbuffer_pass(tris, ntris, &fine, x0 * subpixel, y0 * subpixel, far_clip, keys, hiz, nt);
    if (zst != MDI_OK) {
        free(keys);
        return zst;
    }

    int64_t W = camera->width, H = camera->height;
    int failed = 0;
#pragma omp parallel num_threads(nt)
    {
        frag *g = (frag *)malloc(sizeof(frag) * (size_t)(subpixel * subpixel));
        if (!g) {
#pragma omp atomic write
            failed = 1;
        }
#pragma omp for schedule(dynamic, 16)
        for (int64_t y = 0; y < H; ++y) {
            if (!g) continue;
            for (int64_t x = 0; x < W; ++x) {
                int64_t pix = y * W + x;
                int nf = resolve_pixel(&pc, keys, x, y, fine.width, max_frags, g);
                out->nfrag[pix] = nf;
                double total = subpixel * subpixel;
                for (int f = 0; f < max_frags; ++f) {
                    int64_t o = pix * max_frags + f;
                    if (f < nf) {
                        for (int c = 0; c < 3; ++c) {
                            out->position[o * 3 + c] = (float)g[f].p[c];
                            out->normal[o * 3 + c] = (float)g[f].nrm[c];
                            out->color[o * 3 + c] = (float)g[f].col[c];
                        }
                        out->depth[o] = (float)g[f].depth;
                        out->coverage[o] = (float)(g[f].n / total);
                        out->prim[o] = (int32_t)g[f].tri;
                    } else {
                        for (int c = 0; c < 3; ++c)
                            out->position[o * 3 + c] = out->normal[o * 3 + c] =
                                out->color[o * 3 + c] = 0.0f;
                        out->depth[o] = 0.0f;
                        out->coverage[o] = 0.0f;
                        out->prim[o] = -1;
                    }
                }
            }
        }
        free(g);
    }
    free(keys);
    return failed ? MDI_ERR_MEMORY : MDI_OK;
}
