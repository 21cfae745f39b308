/* internal.h: helpers shared by the node's source files (not part of the public API). */
#ifndef MDI_INTERNAL_H
#define MDI_INTERNAL_H

#include <math.h>
#include <stdint.h>

#include "mdi/mdi.h"

#ifdef _OPENMP
#include <omp.h>
#endif

/* Relaxed atomics: the passes only need each update to land, ordering is restored by sorting. */
#define MDI_ATOMIC_ADD(p, v) __atomic_fetch_add((p), (v), __ATOMIC_RELAXED)
#define MDI_ATOMIC_OR(p, v) __atomic_fetch_or((p), (v), __ATOMIC_RELAXED)

/* A kernel's thread count, 1 to MDI_MAX_THREADS (OpenMP's runtime fails, or crashes,
 * creating tens of thousands). */
static inline int mdi_threads(int nthreads) {
    return nthreads < 1 ? 1 : nthreads > MDI_MAX_THREADS ? MDI_MAX_THREADS : nthreads;
}

/* camera.c: mdi_camera_pass with its hierarchical z forced on (1) or off (0), or chosen by the
 * triangle count (-1, what mdi_camera_pass does). The output is the same either way. */
mdi_status mdi_camera_pass_hiz(const float *tris, const float *colors, int64_t ntris,
                               const mdi_view *camera, int subpixel, int max_frags,
                               const mdi_fragments *out, int hiz, int nthreads);

/* Inlined into its callers whatever the compiler's estimate (the hot paths: the scan converter's
 * visitors, the node's culling). */
#if defined(__GNUC__) || defined(__clang__)
#define MDI_ALWAYS_INLINE __attribute__((always_inline))
#define MDI_NOINLINE __attribute__((noinline))
#else
#define MDI_ALWAYS_INLINE
#define MDI_NOINLINE
#endif

/* floor(x) as an integer, clamped to +-4e18 (NaN to the low end): inline, where floor() is a
 * library call on baseline x86-64; one roundsd where SSE4.1 is there (x86-64-v2, the build's
 * default). Both give the same integer. */
static inline int64_t mdi_ifloor(double x) {
    if (!(x > -4.0e18)) return INT64_C(-4000000000000000000);
    if (x > 4.0e18) return INT64_C(4000000000000000000);
#ifdef __SSE4_1__
    return (int64_t)__builtin_floor(x);
#else
    int64_t i = (int64_t)x;
    return i - (x < (double)i);
#endif
}

/* Does x have at most n bits set? (__builtin_popcountll is a library call on baseline x86-64.) */
static inline int mdi_bits_at_most(uint64_t x, int n) {
    for (int i = 0; i < n && x; ++i) x &= x - 1;
    return x == 0;
}

/* min / max of two non-NaN doubles, inline (fmin and fmax are calls that also order NaNs). */
static inline double mdi_min(double a, double b) { return a < b ? a : b; }
static inline double mdi_max(double a, double b) { return a > b ? a : b; }
static inline double mdi_clamp(double v, double lo, double hi) {
    return mdi_max(lo, mdi_min(v, hi));
}

/* p' = p * M for a point (w = 1), row-vector convention. */
static inline void mdi_xform_point(const double m[16], const double p[3], double out[3]) {
    for (int c = 0; c < 3; ++c)
        out[c] = p[0] * m[0 * 4 + c] + p[1] * m[1 * 4 + c] + p[2] * m[2 * 4 + c] + m[3 * 4 + c];
}

/* v' = v * M for a direction (w = 0). */
static inline void mdi_xform_dir(const double m[16], const double v[3], double out[3]) {
    for (int c = 0; c < 3; ++c)
        out[c] = v[0] * m[0 * 4 + c] + v[1] * m[1 * 4 + c] + v[2] * m[2 * 4 + c];
}

static inline double mdi_dot3(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* The light's half axes (ax along x, ay along y) as a receiver at light-space p sees them: the
 * light's own axes, or for a sphere (`spherical`) the disk facing the receiver. */
void mdi_light_half_axes(const double p[3], double ax, double ay, int spherical, double ex[3],
                         double ey[3]);

/* The bucket that holds depth d: floor((d - base) * inv_size), depths outside the range clamped
 * into the end buckets. The rasteriser sets the bits and the node finds receivers with this one
 * function (and deep.py's bucket_masks with the same arithmetic), so they agree at boundaries. */
static inline int64_t mdi_bucket(double d, double base, double inv_size, int64_t nbuckets) {
    int64_t k = mdi_ifloor((d - base) * inv_size);
    if (k < 0) return 0;
    if (k > nbuckets - 1) return nbuckets - 1;
    return k;
}

/* |d . n| below this: a ray (nearly) parallel to a plane, which it is taken not to meet. */
#define MDI_PARALLEL_EPS 1e-12

/* The ray o + t d against the plane through p with normal n: 0 when (nearly) parallel, else 1
 * and *t. */
static inline int mdi_ray_plane(const double o[3], const double d[3], const double p[3],
                                const double n[3], double *t) {
    double den = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
    if (fabs(den) < MDI_PARALLEL_EPS) return 0;
    *t = ((p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]) / den;
    return 1;
}

/* Invert a 4x4 matrix; returns 0 when singular. */
int mdi_invert4(const double m[16], double out[16]);

/* View-space point -> (px, py, depth) of an MDI or camera view. Returns 0 when the point is
 * behind a perspective view (w <= 0). Depth: -z for parallel views, Euclidean distance for
 * perspective ones when `euclidean`, else -z. */
static inline int mdi_project(const mdi_view *v, const double p[3], int euclidean, double *px,
                              double *py, double *depth) {
    double sx = p[0], sy = p[1], w = -p[2];
    if (v->perspective) {
        if (w <= 1e-12) return 0;
        sx /= w;
        sy /= w;
        *depth = euclidean ? sqrt(mdi_dot3(p, p)) : w;
    } else {
        *depth = w;
    }
    *px = (sx - v->x_left) / v->pixel_x;
    *py = (v->y_top - sy) / v->pixel_y;
    return 1;
}

/* The view-space ray through pixel coordinates (px, py): origin and (unnormalised) direction. */
static inline void mdi_pixel_ray(const mdi_view *v, double px, double py, double o[3],
                                 double d[3]) {
    double sx = v->x_left + px * v->pixel_x, sy = v->y_top - py * v->pixel_y;
    if (v->perspective) {
        o[0] = o[1] = o[2] = 0.0;
        d[0] = sx;
        d[1] = sy;
        d[2] = -1.0;
    } else {
        o[0] = sx;
        o[1] = sy;
        o[2] = 0.0;
        d[0] = d[1] = 0.0;
        d[2] = -1.0;
    }
}

/* Counter-based random numbers (splitmix64): a receiver's stream depends on (seed, id) only. */
typedef struct mdi_rng {
    uint64_t state;
} mdi_rng;

static inline uint64_t mdi_mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

static inline mdi_rng mdi_rng_seed(uint64_t seed, uint64_t id) {
    mdi_rng r = {mdi_mix64(seed * 0x9e3779b97f4a7c15ULL + mdi_mix64(id + 0x632be59bd9b4e019ULL))};
    return r;
}

/* The largest number mdi_rng_uniform3 draws: 21-bit multiples of 2^-21 below 1. */
#define MDI_RNG_UNIFORM3_MAX (1.0 - 0x1.0p-21)

/* Three uniform doubles in [0, 1) of 21 bits each from one draw (a sample's u and v jitter and
 * its depth bias: one mix instead of three). */
static inline void mdi_rng_uniform3(mdi_rng *r, double *a, double *b, double *c) {
    r->state += 0x9e3779b97f4a7c15ULL;
    uint64_t z = mdi_mix64(r->state);
    *a = (double)(z & 0x1FFFFFULL) * 0x1.0p-21;
    *b = (double)((z >> 21) & 0x1FFFFFULL) * 0x1.0p-21;
    *c = (double)(z >> 43) * 0x1.0p-21;
}

/* Uniform double in [0, 1). */
static inline double mdi_rng_uniform(mdi_rng *r) {
    r->state += 0x9e3779b97f4a7c15ULL;
    return (double)(mdi_mix64(r->state) >> 11) * 0x1.0p-53;
}

/* footprint.c: what the footprints of one camera in one light's MDI share. A camera pixel's
 * corner ray, relative to a fragment p, is (o - p) = bo + a ho_x + b ho_y, d = bd + a hd_x +
 * b hd_y (a, b = +-1): the h vectors are fixed per camera (half a pixel along the image's x and
 * y), kept in world space (the reach's lengths) and in the light's space (the projection). */
typedef struct mdi_footprint_ctx {
    const mdi_view *camera, *light;
    double half_x[3], half_y[3];     /* world: the camera's half pixel, +x and +y */
    double half_x_l[3], half_y_l[3]; /* the same in the light's space */
    double eye[3], eye_l[3];         /* perspective: the camera centre, world and light space */
    double axis[3], axis_l[3];       /* orthographic: the rays' direction (camera -z) */
} mdi_footprint_ctx;

/* Fill f; 0 when the camera's world_to_view is singular. */
int mdi_footprint_begin(mdi_footprint_ctx *f, const mdi_view *camera, const mdi_view *light);

/* Fragments frag[0 .. n) of pos and nrm (3 floats a fragment: world position and normal) ->
 * receivers in the MDI of f's light: what mdi_footprints does for each fragment. */
void mdi_footprint_batch(const mdi_footprint_ctx *f, const float *pos, const float *nrm,
                         const int64_t *frag, int64_t n, mdi_receiver *out);

/* Whether the footprints may use their AVX2 build (where the CPU has it; on by default): off,
 * the baseline build, which gives the same receivers bit for bit. Returns the setting before.
 * For tests: not to be changed while footprints are being made. */
int mdi_footprint_simd(int on);

#endif /* MDI_INTERNAL_H */
