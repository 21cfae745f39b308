/* _core.c: the one file that knows Python. It checks buffers, releases the GIL around every
 * kernel and turns status codes into exceptions; all the work is in nodes/src. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "mdi/mdi.h"

/* Bytes of npix bitmasks (or steep masks) of an MDI of nbuckets buckets: 32 or 64 bits each. */
static Py_ssize_t mask_bytes(Py_ssize_t npix, int64_t nbuckets) {
    return npix * (nbuckets == 64 ? 8 : 4);
}

/* A contiguous buffer of exactly `nbytes` bytes (any size when nbytes < 0). */
static int get_buffer(PyObject *obj, Py_buffer *b, int writable, Py_ssize_t nbytes,
                      const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous%s buffer", name,
                     writable ? " writable" : "");
        return 0;
    }
    if (nbytes >= 0 && b->len != nbytes) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", name, nbytes, b->len);
        PyBuffer_Release(b);
        return 0;
    }
    return 1;
}

/* How the node decided its receivers, as a dict. */
static PyObject *counts_dict(const mdi_shadow_counts *c) {
    return Py_BuildValue("{sLsLsLsLsLsL}", "receivers", (long long)c->receivers, "facing_away",
                         (long long)c->facing_away, "lit", (long long)c->lit, "umbra",
                         (long long)c->umbra, "sampled", (long long)c->sampled, "rays",
                         (long long)c->rays);
}

static PyObject *status_error(mdi_status st) {
    PyErr_Format(st == MDI_ERR_MEMORY ? PyExc_MemoryError : PyExc_ValueError, "mdi core: %s",
                 mdi_status_string(st));
    return NULL;
}

#define RELEASE(...)                                                   \
    do {                                                               \
        Py_buffer *bufs_[] = {__VA_ARGS__};                            \
        for (size_t i_ = 0; i_ < sizeof bufs_ / sizeof bufs_[0]; ++i_) \
            if (bufs_[i_]->obj) PyBuffer_Release(bufs_[i_]);           \
    } while (0)

static PyObject *py_place_triangles(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *opts, *otri, *omats, *oflip, *oout, *ofin;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOOOOi", &opts, &otri, &omats, &oflip, &oout, &ofin, &nthreads))
        return NULL;
    Py_buffer pts = {0}, tri = {0}, mats = {0}, flip = {0}, out = {0}, fin = {0};
    if (!get_buffer(opts, &pts, 0, -1, "points") || !get_buffer(otri, &tri, 0, -1, "tri") ||
        !get_buffer(omats, &mats, 0, -1, "mats")) {
        RELEASE(&pts, &tri, &mats);
        return NULL;
    }
    Py_ssize_t np_ = pts.len / 24, nt = tri.len / 24, nk = mats.len / 128;
    if (pts.len % 24 || tri.len % 24 || mats.len % 128 || pts.itemsize != 8 || tri.itemsize != 8 ||
        mats.itemsize != 8) {
        RELEASE(&pts, &tri, &mats);
        PyErr_SetString(PyExc_ValueError,
                        "points, tri, mats: expected (V,3) f8, (T,3) i8, (K,4,4) f8");
        return NULL;
    }
    if (!get_buffer(oflip, &flip, 0, nk, "flip") ||
        !get_buffer(oout, &out, 1, nk * nt * 36, "out") ||
        !get_buffer(ofin, &fin, 1, nk * nt, "finite")) {
        RELEASE(&pts, &tri, &mats, &flip, &out, &fin);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st = mdi_place_triangles(
        (const double *)pts.buf, np_, (const int64_t *)tri.buf, nt, (const double *)mats.buf,
        (const uint8_t *)flip.buf, nk, (float *)out.buf, (uint8_t *)fin.buf, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&pts, &tri, &mats, &flip, &out, &fin);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_view_bounds(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otris, *oview;
    double limit;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOdi", &otris, &oview, &limit, &nthreads)) return NULL;
    Py_buffer tris = {0}, view = {0};
    if (!get_buffer(otris, &tris, 0, -1, "tris") ||
        !get_buffer(oview, &view, 0, sizeof(mdi_view), "view")) {
        RELEASE(&tris, &view);
        return NULL;
    }
    double b[6];
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st = mdi_view_bounds((const float *)tris.buf, tris.len / 36,
                                                (const mdi_view *)view.buf, limit, b, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&tris, &view);
    if (st != MDI_OK) Py_RETURN_NONE; /* nothing in front of the view */
    return Py_BuildValue("dddddd", b[0], b[1], b[2], b[3], b[4], b[5]);
}

#define SCAN_CAPSULE "mdi_comp._core.raster_scan"

static void scan_capsule_free(PyObject *cap) {
    mdi_raster_scan_free((mdi_raster_scan *)PyCapsule_GetPointer(cap, SCAN_CAPSULE));
}

static PyObject *py_raster_scan(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otris, *oview, *ocount;
    int slopes, nthreads;
    long long max_bytes;
    if (!PyArg_ParseTuple(args, "OOOpLi", &otris, &oview, &ocount, &slopes, &max_bytes, &nthreads))
        return NULL;
    Py_buffer tris = {0}, view = {0}, count = {0};
    if (!get_buffer(otris, &tris, 0, -1, "tris") ||
        !get_buffer(oview, &view, 0, sizeof(mdi_view), "view")) {
        RELEASE(&tris, &view);
        return NULL;
    }
    const mdi_view *v = (const mdi_view *)view.buf;
    if (!get_buffer(ocount, &count, 1, (Py_ssize_t)(v->width * v->height * 4), "count")) {
        RELEASE(&tris, &view);
        return NULL;
    }
    double dmin = 0, dmax = 0;
    mdi_raster_scan *scan = NULL;
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_raster_scan_begin((const float *)tris.buf, tris.len / 36, v, slopes,
                              (int32_t *)count.buf, &dmin, &dmax, max_bytes, &scan, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&tris, &view, &count);
    if (st != MDI_OK) return status_error(st);
    PyObject *cap = PyCapsule_New(scan, SCAN_CAPSULE, scan_capsule_free);
    if (!cap) {
        mdi_raster_scan_free(scan);
        return NULL;
    }
    return Py_BuildValue("ddN", dmin, dmax, cap);
}

static PyObject *py_raster_store(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ocap, *ooff, *ocount, *omask, *odepth, *oslope;
    long long nbuckets;
    double base, size;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOLddOOOi", &ocap, &ooff, &ocount, &nbuckets, &base, &size,
                          &omask, &odepth, &oslope, &nthreads))
        return NULL;
    mdi_raster_scan *scan = (mdi_raster_scan *)PyCapsule_GetPointer(ocap, SCAN_CAPSULE);
    if (!scan) return NULL;
    Py_buffer off = {0}, count = {0}, mask = {0}, depth = {0}, slope = {0};
    if (!get_buffer(ooff, &off, 0, -1, "offset") ||
        !get_buffer(ocount, &count, 0, off.len, "count") ||
        !get_buffer(omask, &mask, 1, mask_bytes(off.len / 4, nbuckets), "mask") ||
        !get_buffer(odepth, &depth, 1, -1, "depth") ||
        (oslope != Py_None && !get_buffer(oslope, &slope, 1, depth.len, "slope"))) {
        RELEASE(&off, &count, &mask, &depth, &slope);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_raster_store(scan, off.len / 4, (const int32_t *)off.buf, (const int32_t *)count.buf,
                         nbuckets, base, size, mask.buf, (float *)depth.buf,
                         slope.obj ? (float *)slope.buf : NULL, depth.len / 4, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&off, &count, &mask, &depth, &slope);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_camera_pass(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otris, *ocol, *oview, *o[7];
    int subpixel, max_frags, nthreads;
    long long x0, y0;
    double far_clip;
    if (!PyArg_ParseTuple(args, "OOO(LL)diiOOOOOOOi", &otris, &ocol, &oview, &x0, &y0, &far_clip,
                          &subpixel, &max_frags, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &nthreads))
        return NULL;
    Py_buffer tris = {0}, col = {0}, view = {0}, b[7] = {{0}};
    if (!get_buffer(otris, &tris, 0, -1, "tris") ||
        !get_buffer(oview, &view, 0, sizeof(mdi_view), "view")) {
        RELEASE(&tris, &view);
        return NULL;
    }
    Py_ssize_t ntris = tris.len / 36;
    if (!get_buffer(ocol, &col, 0, ntris * 12, "colors")) {
        RELEASE(&tris, &view);
        return NULL;
    }
    const mdi_view *v = (const mdi_view *)view.buf;
    Py_ssize_t nf = (Py_ssize_t)(v->width * v->height) * max_frags;
    Py_ssize_t sizes[7] = {nf * 12, nf * 12, nf * 4, nf * 4, nf * 12, nf * 4, nf / max_frags * 4};
    const char *names[7] = {"position", "normal", "depth", "coverage", "color", "prim", "nfrag"};
    for (int i = 0; i < 7; ++i)
        if (!get_buffer(o[i], &b[i], 1, sizes[i], names[i])) {
            for (int k = 0; k < i; ++k) PyBuffer_Release(&b[k]);
            RELEASE(&tris, &view, &col);
            return NULL;
        }
    mdi_fragments out = {(float *)b[0].buf,  (float *)b[1].buf, (float *)b[2].buf,
                         (float *)b[3].buf,  (float *)b[4].buf, (int32_t *)b[5].buf,
                         (int32_t *)b[6].buf};
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_camera_pass_window((const float *)tris.buf, (const float *)col.buf, ntris, v, x0, y0,
                               far_clip, subpixel, max_frags, &out, nthreads);
    Py_END_ALLOW_THREADS for (int i = 0; i < 7; ++i) PyBuffer_Release(&b[i]);
    RELEASE(&tris, &view, &col);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_footprints(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *opos, *onrm, *ocam, *olight, *oout;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOOOi", &opos, &onrm, &ocam, &olight, &oout, &nthreads))
        return NULL;
    Py_buffer pos = {0}, nrm = {0}, cam = {0}, light = {0}, out = {0};
    if (!get_buffer(opos, &pos, 0, -1, "position")) return NULL;
    Py_ssize_t n = pos.len / 12;
    if (!get_buffer(onrm, &nrm, 0, n * 12, "normal") ||
        !get_buffer(ocam, &cam, 0, sizeof(mdi_view), "camera") ||
        !get_buffer(olight, &light, 0, sizeof(mdi_view), "light") ||
        !get_buffer(oout, &out, 1, n * (Py_ssize_t)sizeof(mdi_receiver), "receivers")) {
        RELEASE(&pos, &nrm, &cam, &light, &out);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_footprints((const float *)pos.buf, (const float *)nrm.buf, n, (const mdi_view *)cam.buf,
                       (const mdi_view *)light.buf, (mdi_receiver *)out.buf, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&pos, &nrm, &cam, &light, &out);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

/* What both node entry points take: the MDI's four arrays (sized by the light view), the light
 * view, the parameters and the filter weights; zeroed buffers release as nothing. */
typedef struct node_inputs {
    Py_buffer off, count, mask, depth, steep, light, prm, w;
    mdi_image img;
} node_inputs;

static void release_node_inputs(node_inputs *in) {
    RELEASE(&in->off, &in->count, &in->mask, &in->depth, &in->steep, &in->light, &in->prm, &in->w);
}

/* The MDI's arrays; `osteep` is its steep masks or None. */
static int get_node_inputs(PyObject *ooff, PyObject *ocount, PyObject *omask, PyObject *odepth,
                           PyObject *osteep, long long nbuckets, double base, double size,
                           PyObject *olight, PyObject *oprm, PyObject *ow, node_inputs *in) {
    memset(in, 0, sizeof *in);
    if (!get_buffer(olight, &in->light, 0, sizeof(mdi_view), "light") ||
        !get_buffer(oprm, &in->prm, 0, sizeof(mdi_shadow_params), "params")) {
        release_node_inputs(in);
        return 0;
    }
    const mdi_view *v = (const mdi_view *)in->light.buf;
    const mdi_shadow_params *p = (const mdi_shadow_params *)in->prm.buf;
    Py_ssize_t npix = (Py_ssize_t)(v->width * v->height);
    if (!get_buffer(ooff, &in->off, 0, npix * 4, "offset") ||
        !get_buffer(ocount, &in->count, 0, npix * 4, "count") ||
        !get_buffer(omask, &in->mask, 0, mask_bytes(npix, nbuckets), "mask") ||
        !get_buffer(odepth, &in->depth, 0, -1, "depth") ||
        (osteep != Py_None &&
         !get_buffer(osteep, &in->steep, 0, mask_bytes(npix, nbuckets), "steep")) ||
        !get_buffer(ow, &in->w, 0, (Py_ssize_t)(p->n * p->n * 4), "weights")) {
        release_node_inputs(in);
        return 0;
    }
    mdi_image img = {v->width,
                     v->height,
                     nbuckets,
                     base,
                     size,
                     (const int32_t *)in->off.buf,
                     (const int32_t *)in->count.buf,
                     in->mask.buf,
                     (const float *)in->depth.buf,
                     in->steep.obj ? in->steep.buf : NULL};
    in->img = img;
    return 1;
}

static PyObject *py_shadow(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ooff, *ocount, *omask, *odepth, *osteep, *olight, *oprm, *ow, *orcv, *oids, *oout;
    long long nbuckets;
    double base, size;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOOOLddOOOOOOi", &ooff, &ocount, &omask, &odepth, &osteep,
                          &nbuckets, &base, &size, &olight, &oprm, &ow, &orcv, &oids, &oout,
                          &nthreads))
        return NULL;
    node_inputs in;
    if (!get_node_inputs(ooff, ocount, omask, odepth, osteep, nbuckets, base, size, olight, oprm,
                         ow, &in))
        return NULL;
    Py_buffer rcv = {0}, ids = {0}, out = {0};
    if (!get_buffer(orcv, &rcv, 0, -1, "receivers")) {
        release_node_inputs(&in);
        return NULL;
    }
    Py_ssize_t n = rcv.len / (Py_ssize_t)sizeof(mdi_receiver);
    if (!get_buffer(oids, &ids, 0, n * 8, "ids") || !get_buffer(oout, &out, 1, n * 4, "shadow")) {
        release_node_inputs(&in);
        RELEASE(&rcv, &ids, &out);
        return NULL;
    }
    mdi_status st;
    mdi_shadow_counts counts;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_shadow(&in.img, (const mdi_view *)in.light.buf, (const mdi_shadow_params *)in.prm.buf,
                   (const float *)in.w.buf, (const mdi_receiver *)rcv.buf,
                   (const uint64_t *)ids.buf, n, (float *)out.buf, &counts, nthreads);
    Py_END_ALLOW_THREADS release_node_inputs(&in);
    RELEASE(&rcv, &ids, &out);
    if (st != MDI_OK) return status_error(st);
    return counts_dict(&counts);
}

static PyObject *py_shadow_image(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ooff, *ocount, *omask, *odepth, *osteep, *olight, *oprm, *ow, *ocam, *onf, *opos,
        *onrm, *ocov, *opf, *oflat;
    long long nbuckets, width, height, k, y0, y1, kx0, ky0, kwidth;
    double base, size;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOOOLddOOOOLLLOOOO(LLL)LLOOi", &ooff, &ocount, &omask, &odepth,
                          &osteep, &nbuckets, &base, &size, &olight, &oprm, &ow, &ocam, &width,
                          &height, &k, &onf, &opos, &onrm, &ocov, &kx0, &ky0, &kwidth, &y0, &y1,
                          &opf, &oflat, &nthreads))
        return NULL;
    if (width < 0 || height < 0 || k < 1 || kwidth < 1) {
        PyErr_SetString(PyExc_ValueError, "shadow_image: bad image size or pixel key");
        return NULL;
    }
    const mdi_pixel_key key = {kx0, ky0, kwidth};
    node_inputs in;
    if (!get_node_inputs(ooff, ocount, omask, odepth, osteep, nbuckets, base, size, olight, oprm,
                         ow, &in))
        return NULL;
    Py_buffer cam = {0}, nf = {0}, pos = {0}, nrm = {0}, cov = {0}, pf = {0}, flat = {0};
    Py_ssize_t pix = (Py_ssize_t)(width * height), slots = pix * (Py_ssize_t)k;
    if (!get_buffer(ocam, &cam, 0, sizeof(mdi_view), "camera") ||
        !get_buffer(onf, &nf, 0, pix * 4, "nfrag") ||
        !get_buffer(opos, &pos, 0, slots * 12, "position") ||
        !get_buffer(onrm, &nrm, 0, slots * 12, "normal") ||
        !get_buffer(ocov, &cov, 0, slots * 4, "coverage") ||
        !get_buffer(opf, &pf, 1, slots * 4, "per_fragment") ||
        !get_buffer(oflat, &flat, 1, pix * 4, "flat")) {
        release_node_inputs(&in);
        RELEASE(&cam, &nf, &pos, &nrm, &cov, &pf, &flat);
        return NULL;
    }
    mdi_status st;
    mdi_shadow_counts counts;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_shadow_image(&in.img, (const mdi_view *)in.light.buf,
                         (const mdi_shadow_params *)in.prm.buf, (const float *)in.w.buf,
                         (const mdi_view *)cam.buf, width, height, k, (const int32_t *)nf.buf,
                         (const float *)pos.buf, (const float *)nrm.buf, (const float *)cov.buf,
                         &key, y0, y1, (float *)pf.buf, (float *)flat.buf, &counts, nthreads);
    Py_END_ALLOW_THREADS release_node_inputs(&in);
    RELEASE(&cam, &nf, &pos, &nrm, &cov, &pf, &flat);
    if (st != MDI_OK) return status_error(st);
    return counts_dict(&counts);
}

#define MAX_EXR_CHANNELS 256

static void release_all(Py_buffer *b, int n) {
    for (int i = 0; i < n; ++i)
        if (b[i].obj) PyBuffer_Release(&b[i]);
}

static PyObject *py_exr_zip_lines(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ochannels, *ostart, *oout;
    int nthreads;
    if (!PyArg_ParseTuple(args, "O!OOi", &PyTuple_Type, &ochannels, &ostart, &oout, &nthreads))
        return NULL;
    Py_ssize_t nch = PyTuple_GET_SIZE(ochannels);
    if (nch > MAX_EXR_CHANNELS) {
        PyErr_Format(PyExc_ValueError, "exr_zip_lines: more than %d channels", MAX_EXR_CHANNELS);
        return NULL;
    }
    Py_buffer ch[MAX_EXR_CHANNELS] = {{0}}, start = {0}, out = {0};
    const uint8_t *ptr[MAX_EXR_CHANNELS];
    int32_t size[MAX_EXR_CHANNELS];
    int64_t item = 0;
    for (Py_ssize_t c = 0; c < nch; ++c) {
        if (!get_buffer(PyTuple_GET_ITEM(ochannels, c), &ch[c], 0, -1, "channel")) {
            release_all(ch, (int)c);
            return NULL;
        }
        ptr[c] = (const uint8_t *)ch[c].buf;
        size[c] = (int32_t)ch[c].itemsize;
        item += ch[c].itemsize;
    }
    if (!get_buffer(ostart, &start, 0, -1, "line_start") || start.len < 8 || start.itemsize != 8) {
        if (start.obj && !PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "exr_zip_lines: line_start must be int64, not empty");
        release_all(ch, (int)nch);
        RELEASE(&start);
        return NULL;
    }
    int64_t nlines = (int64_t)(start.len / 8) - 1;
    int64_t samples = ((const int64_t *)start.buf)[nlines];
    int ok = samples >= 0;
    for (Py_ssize_t c = 0; ok && c < nch; ++c) ok = ch[c].len >= samples * ch[c].itemsize;
    if (!ok || !get_buffer(oout, &out, 1, (Py_ssize_t)(samples * item), "out")) {
        if (!ok) PyErr_SetString(PyExc_ValueError, "exr_zip_lines: lines past a channel's end");
        release_all(ch, (int)nch);
        RELEASE(&start);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st = mdi_exr_zip_lines(ptr, size, (int)nch, (const int64_t *)start.buf,
                                                  nlines, (uint8_t *)out.buf, nthreads);
    Py_END_ALLOW_THREADS release_all(ch, (int)nch);
    RELEASE(&start, &out);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_exr_unzip_chunks(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ochunks, *oform, *oline, *ostart, *ochannels;
    int nthreads;
    if (!PyArg_ParseTuple(args, "O!OOOO!i", &PyTuple_Type, &ochunks, &oform, &oline, &ostart,
                          &PyTuple_Type, &ochannels, &nthreads))
        return NULL;
    Py_ssize_t nch = PyTuple_GET_SIZE(ochannels), nk = PyTuple_GET_SIZE(ochunks);
    if (nch > MAX_EXR_CHANNELS) {
        PyErr_Format(PyExc_ValueError, "exr_unzip_chunks: more than %d channels", MAX_EXR_CHANNELS);
        return NULL;
    }
    Py_buffer ch[MAX_EXR_CHANNELS] = {{0}}, form = {0}, line = {0}, start = {0};
    uint8_t *ptr[MAX_EXR_CHANNELS];
    int32_t size[MAX_EXR_CHANNELS];
    Py_buffer *kb = (Py_buffer *)calloc((size_t)(nk ? nk : 1), sizeof(Py_buffer));
    const uint8_t **kp = (const uint8_t **)malloc(sizeof(uint8_t *) * (size_t)(nk ? nk : 1));
    int64_t *kn = (int64_t *)malloc(sizeof(int64_t) * (size_t)(nk ? nk : 1));
    Py_ssize_t got_ch = 0, got_k = 0;
    PyObject *result = NULL;
    if (!kb || !kp || !kn) {
        PyErr_NoMemory();
        goto done;
    }
    for (; got_ch < nch; ++got_ch) {
        if (!get_buffer(PyTuple_GET_ITEM(ochannels, got_ch), &ch[got_ch], 1, -1, "channel"))
            goto done;
        ptr[got_ch] = (uint8_t *)ch[got_ch].buf;
        size[got_ch] = (int32_t)ch[got_ch].itemsize;
    }
    for (; got_k < nk; ++got_k) {
        if (!get_buffer(PyTuple_GET_ITEM(ochunks, got_k), &kb[got_k], 0, -1, "chunk")) goto done;
        kp[got_k] = (const uint8_t *)kb[got_k].buf;
        kn[got_k] = (int64_t)kb[got_k].len;
    }
    if (!get_buffer(oform, &form, 0, nk, "form") ||
        !get_buffer(oline, &line, 0, (nk + 1) * 8, "chunk_line") ||
        !get_buffer(ostart, &start, 0, -1, "line_start"))
        goto done;
    if (start.len < 8 || start.itemsize != 8 || line.itemsize != 8) {
        PyErr_SetString(PyExc_ValueError,
                        "exr_unzip_chunks: line_start and chunk_line must be int64, not empty");
        goto done;
    }
    int64_t nlines = (int64_t)(start.len / 8) - 1, samples = ((const int64_t *)start.buf)[nlines];
    const int64_t *cl = (const int64_t *)line.buf;
    /* Chunk lines non-decreasing from 0 up to at most nlines: every line the core reads exists. */
    int ok = samples >= 0 && cl[0] >= 0 && cl[nk] <= nlines;
    for (Py_ssize_t k = 0; ok && k < nk; ++k) ok = cl[k + 1] >= cl[k];
    for (Py_ssize_t c = 0; ok && c < nch; ++c) ok = ch[c].len >= samples * ch[c].itemsize;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "exr_unzip_chunks: lines past the channels' ends");
        goto done;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_exr_unzip_chunks(kp, kn, (const uint8_t *)form.buf, cl, (int64_t)nk,
                             (const int64_t *)start.buf, size, (int)nch, ptr, nthreads);
    Py_END_ALLOW_THREADS if (st != MDI_OK) {
        status_error(st);
        goto done;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_all(ch, (int)got_ch);
    for (Py_ssize_t k = 0; k < got_k; ++k) PyBuffer_Release(&kb[k]);
    RELEASE(&form, &line, &start);
    free(kb);
    free(kp);
    free(kn);
    return result;
}

/* Do the int32 counts add up to the float depths' `depth_bytes`? Sets the error when not. */
static int counts_cover(const Py_buffer *count, Py_ssize_t depth_bytes, const char *who) {
    int64_t total = 0;
    for (Py_ssize_t p = 0; p < count->len / 4; ++p) total += ((const int32_t *)count->buf)[p];
    if (total * 4 == (int64_t)depth_bytes) return 1;
    PyErr_Format(PyExc_ValueError, "%s: counts do not add up to the depths", who);
    return 0;
}

static PyObject *py_bucket_masks(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *odepth, *ocount, *omask;
    long long nbuckets;
    double base, size;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOLddOi", &odepth, &ocount, &nbuckets, &base, &size, &omask,
                          &nthreads))
        return NULL;
    Py_buffer depth = {0}, count = {0}, mask = {0};
    if (!get_buffer(odepth, &depth, 0, -1, "depth") ||
        !get_buffer(ocount, &count, 0, -1, "count")) {
        RELEASE(&depth, &count);
        return NULL;
    }
    Py_ssize_t npix = count.len / 4;
    if (!get_buffer(omask, &mask, 1, mask_bytes(npix, nbuckets), "mask")) {
        RELEASE(&depth, &count, &mask);
        return NULL;
    }
    if (!counts_cover(&count, depth.len, "bucket_masks")) {
        RELEASE(&depth, &count, &mask);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_bucket_masks((const float *)depth.buf, (const int32_t *)count.buf, npix, nbuckets, base,
                         size, mask.buf, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&depth, &count, &mask);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_steep_masks(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *odepth, *oslope, *ocount, *omask, *osteep;
    long long nbuckets;
    double base, size;
    int nthreads;
    if (!PyArg_ParseTuple(args, "OOOLddOOi", &odepth, &oslope, &ocount, &nbuckets, &base, &size,
                          &omask, &osteep, &nthreads))
        return NULL;
    Py_buffer depth = {0}, slope = {0}, count = {0}, mask = {0}, steep = {0};
    if (!get_buffer(odepth, &depth, 0, -1, "depth") ||
        !get_buffer(oslope, &slope, 0, depth.len, "slope") ||
        !get_buffer(ocount, &count, 0, -1, "count")) {
        RELEASE(&depth, &slope, &count);
        return NULL;
    }
    Py_ssize_t npix = count.len / 4;
    if ((omask != Py_None && !get_buffer(omask, &mask, 0, mask_bytes(npix, nbuckets), "mask")) ||
        !get_buffer(osteep, &steep, 1, mask_bytes(npix, nbuckets), "steep")) {
        RELEASE(&depth, &slope, &count, &mask, &steep);
        return NULL;
    }
    if (!counts_cover(&count, depth.len, "steep_masks")) {
        RELEASE(&depth, &slope, &count, &mask, &steep);
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st = mdi_steep_masks(
        (const float *)depth.buf, (const float *)slope.buf, (const int32_t *)count.buf, npix,
        nbuckets, base, size, mask.obj ? mask.buf : NULL, steep.buf, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&depth, &slope, &count, &mask, &steep);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_filter_weights(PyObject *self, PyObject *args) {
    (void)self;
    int kind, n;
    PyObject *oout;
    if (!PyArg_ParseTuple(args, "iiO", &kind, &n, &oout)) return NULL;
    Py_buffer out = {0};
    if (!get_buffer(oout, &out, 1, (Py_ssize_t)n * n * 4, "weights")) return NULL;
    mdi_status st = mdi_filter_weights((mdi_filter)kind, n, (float *)out.buf);
    PyBuffer_Release(&out);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_filter_weights_resample(PyObject *self, PyObject *args) {
    (void)self;
    int n, m;
    PyObject *oin, *oout;
    if (!PyArg_ParseTuple(args, "OiiO", &oin, &n, &m, &oout)) return NULL;
    if (n < 1 || m < 1 || m > n) return status_error(MDI_ERR_ARGUMENT);
    Py_buffer in = {0}, out = {0};
    if (!get_buffer(oin, &in, 0, (Py_ssize_t)n * n * 4, "weights")) return NULL;
    if (!get_buffer(oout, &out, 1, (Py_ssize_t)m * m * 4, "out")) {
        PyBuffer_Release(&in);
        return NULL;
    }
    mdi_status st = mdi_filter_weights_resample((const float *)in.buf, n, m, (float *)out.buf);
    PyBuffer_Release(&in);
    PyBuffer_Release(&out);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyObject *py_coverage_samples(PyObject *self, PyObject *args) {
    (void)self;
    long long n;
    double c;
    if (!PyArg_ParseTuple(args, "Ld", &n, &c)) return NULL;
    if (n < 1) return status_error(MDI_ERR_ARGUMENT);
    return PyLong_FromLongLong((long long)mdi_coverage_samples((int64_t)n, c));
}

static PyObject *py_growth_finite(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *orcv, *olight, *ogx, *ogy;
    double ax, ay, base, size;
    int spherical, nb;
    if (!PyArg_ParseTuple(args, "OOddiddiOO", &orcv, &olight, &ax, &ay, &spherical, &base, &size,
                          &nb, &ogx, &ogy))
        return NULL;
    Py_buffer rcv = {0}, light = {0}, gx = {0}, gy = {0};
    if (nb < 0 || !get_buffer(orcv, &rcv, 0, sizeof(mdi_receiver), "receiver") ||
        !get_buffer(olight, &light, 0, sizeof(mdi_view), "light") ||
        !get_buffer(ogx, &gx, 1, (Py_ssize_t)nb * 8, "gx") ||
        !get_buffer(ogy, &gy, 1, (Py_ssize_t)nb * 8, "gy")) {
        RELEASE(&rcv, &light, &gx, &gy);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "nb must be >= 0");
        return NULL;
    }
    mdi_growth_finite_exact((const mdi_receiver *)rcv.buf, (const mdi_view *)light.buf, ax, ay,
                            spherical, base, size, nb, (double *)gx.buf, (double *)gy.buf);
    RELEASE(&rcv, &light, &gx, &gy);
    Py_RETURN_NONE;
}

static PyObject *py_growth_paper(PyObject *self, PyObject *args) {
    (void)self;
    double a, x, dx, dk, pixel;
    if (!PyArg_ParseTuple(args, "ddddd", &a, &x, &dx, &dk, &pixel)) return NULL;
    return PyFloat_FromDouble(mdi_growth_finite_paper(a, x, dx, dk, pixel));
}

static PyObject *py_denoise(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *os, *oa, *oz, *on, *oout;
    long long w, h;
    int iters, nthreads;
    double sz, sv;
    if (!PyArg_ParseTuple(args, "OOOOLLiddOi", &os, &oa, &oz, &on, &w, &h, &iters, &sz, &sv, &oout,
                          &nthreads))
        return NULL;
    Py_buffer s = {0}, a = {0}, z = {0}, n = {0}, out = {0};
    Py_ssize_t np_ = (Py_ssize_t)(w * h) * 4;
    if (w < 1 || h < 1 || !get_buffer(os, &s, 0, np_, "shadow") ||
        !get_buffer(oa, &a, 0, np_, "alpha") || !get_buffer(oz, &z, 0, np_, "depth") ||
        !get_buffer(on, &n, 0, np_ * 3, "normal") || !get_buffer(oout, &out, 1, np_, "out")) {
        RELEASE(&s, &a, &z, &n, &out);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "bad image size");
        return NULL;
    }
    mdi_status st;
    Py_BEGIN_ALLOW_THREADS st =
        mdi_denoise((const float *)s.buf, (const float *)a.buf, (const float *)z.buf,
                    (const float *)n.buf, w, h, iters, sz, sv, (float *)out.buf, nthreads);
    Py_END_ALLOW_THREADS RELEASE(&s, &a, &z, &n, &out);
    if (st != MDI_OK) return status_error(st);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"denoise", py_denoise, METH_VARARGS, "Edge-aware a-trous wavelet denoiser."},
    {"place_triangles", py_place_triangles, METH_VARARGS, "A mesh's triangles per instance."},
    {"view_bounds", py_view_bounds, METH_VARARGS, "Vertex bounds as a view sees them."},
    {"raster_scan", py_raster_scan, METH_VARARGS, "Count and keep the depth pixels in one scan."},
    {"raster_store", py_raster_store, METH_VARARGS, "Place a scan's depths, sorted, and masks."},
    {"camera_pass", py_camera_pass, METH_VARARGS, "Visible fragments per camera pixel."},
    {"footprints", py_footprints, METH_VARARGS, "Fragments -> MDI receivers with footprints."},
    {"shadow", py_shadow, METH_VARARGS,
     "The node: occluded fraction per receiver; returns how they were decided."},
    {"shadow_image", py_shadow_image, METH_VARARGS,
     "The node over an image of fragments (receivers made on the fly), rows y0..y1."},
    {"filter_weights", py_filter_weights, METH_VARARGS, "n x n filter weights of a shape."},
    {"filter_weights_resample", py_filter_weights_resample, METH_VARARGS,
     "n x n filter weights resampled to m x m (area-weighted)."},
    {"coverage_samples", py_coverage_samples, METH_VARARGS,
     "Samples per axis for a fragment of coverage c out of n."},
    {"bucket_masks", py_bucket_masks, METH_VARARGS, "Bucket bitmasks from sorted depths."},
    {"steep_masks", py_steep_masks, METH_VARARGS, "Steep masks from sorted depths and slopes."},
    {"exr_zip_lines", py_exr_zip_lines, METH_VARARGS,
     "OpenEXR's ZIP pre-pass (reorder + predictor) of many deep scanlines' channels."},
    {"exr_unzip_chunks", py_exr_unzip_chunks, METH_VARARGS,
     "Deep scanline chunks (raw, ZIP-inflated or RLE) into their channels."},
    {"growth_finite", py_growth_finite, METH_VARARGS, "Exact per-boundary filter growth."},
    {"growth_paper", py_growth_paper, METH_VARARGS, "The paper's closed-form filter growth."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_core",
                                    "The native core of mdi-comp (see nodes/include/mdi/mdi.h).",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__core(void) {
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    PyModule_AddIntConstant(m, "SIZEOF_VIEW", (long)sizeof(mdi_view));
    PyModule_AddIntConstant(m, "SIZEOF_RECEIVER", (long)sizeof(mdi_receiver));
    PyModule_AddIntConstant(m, "SIZEOF_SHADOW_PARAMS", (long)sizeof(mdi_shadow_params));
    return m;
}
