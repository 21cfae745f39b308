/* camera.c: the camera pass. A z-buffer of subpixel x subpixel samples per camera pixel (one
 * 64-bit word per sample: the depth's bits over the triangle index, so an atomic minimum keeps the
 * nearest and breaks ties by index, whatever the thread count), then per pixel the visible
 * surfaces grouped into at most max_frags fragments with coverage, like the paper's A-buffer. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "raster.h"

typedef struct zbuf_ctx {
    uint64_t *key;
} zbuf_ctx;

static inline uint64_t depth_key(double d, int64_t tri) {
    float f = (float)d;
    uint32_t bits;
    memcpy(&bits, &f, sizeof bits); /* positive floats order like their bits */
    return ((uint64_t)bits << 32) | (uint32_t)tri;
}

static void visit_zbuf(void *c, const raster_tri *t, int64_t i, int64_t j, double d) {
    uint64_t *slot = &((zbuf_ctx *)c)->key[j * t->width + i];
    uint64_t k = depth_key(d, t->index), cur = __atomic_load_n(slot, __ATOMIC_RELAXED);
    while (k < cur &&
           !__atomic_compare_exchange_n(slot, &cur, k, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
    }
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
            sx[gi] += (double)(x * s + a) + 0.5;
            sy[gi] += (double)(y * s + b) + 0.5;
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

mdi_status mdi_camera_pass(const float *tris, const float *colors, int64_t ntris,
                           const mdi_view *camera, int subpixel, int max_frags,
                           const mdi_fragments *out, int nthreads) {
    if (!camera || !out || subpixel < 1 || subpixel > 8 || max_frags < 1 || max_frags > 64 ||
        ntris < 0 || (ntris > 0 && !tris) || ntris > (int64_t)UINT32_MAX - 1 || camera->width < 1 ||
        camera->height < 1 || !(camera->pixel_x > 0) || !(camera->pixel_y > 0))
        return MDI_ERR_ARGUMENT;
    pixel_ctx pc = {tris, colors, camera, {0}, subpixel};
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
    zbuf_ctx zc = {keys};
    int nt = mdi_threads(nthreads);
#pragma omp parallel for schedule(dynamic, 256) num_threads(nt)
    for (int64_t k = 0; k < ntris; ++k) raster_triangle(&fine, tris + k * 9, 0, k, visit_zbuf, &zc);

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
