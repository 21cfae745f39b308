/*
 * mdi.h: the public C API of the mdi-comp node.
 *
 * Keating & Max 1999, "Shadow Penumbras for Complex Objects by Depth-Dependent Filtering of
 * Multi-Layer Depth Images". The core knows nothing of USD, EXR or Python: arrays in, arrays out,
 * a status code back. Every kernel takes a thread count (below 1 read as 1, above
 * MDI_MAX_THREADS as MDI_MAX_THREADS); results do not depend on it.
 *
 * Conventions
 *   - Matrices are 4x4 doubles, row-major, row-vector convention (p' = p * M, translation in the
 *     last row), as in Gf and Imath.
 *   - Light space: the light sits at the origin looking down -z; x right, y up.
 *   - MDI pixel coordinates: px = (sx - x_left) / pixel, py = (y_top - sy) / pixel, so row 0 is
 *     the top row; the centre of layered depth pixel (i, j) is (i + 0.5, j + 0.5). The screen
 *     coordinate (sx, sy) is (x, y) for a parallel MDI and (x, y) / -z for a perspective one.
 *   - MDI depth: -z (distance along the light direction) for a parallel MDI, Euclidean distance
 *     from the light centre for a perspective MDI (the paper's §3.5).
 *   - Buckets: bucket k = [B + kD, B + (k+1)D), k = 0 nearest the light; depths outside the range
 *     are clamped into bucket 0 or N-1. Bit k of a layered depth pixel's bitmask is set iff one of
 *     its depth pixels (as stored, a float) lies in bucket k.
 */
#ifndef MDI_MDI_H
#define MDI_MDI_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The most threads a kernel runs (a larger count runs this many). */
#define MDI_MAX_THREADS 1024

/* Status codes: every entry point returns one; none aborts. */
typedef enum mdi_status {
    MDI_OK = 0,
    MDI_ERR_ARGUMENT = 1, /* a size, count or parameter out of its documented range */
    MDI_ERR_MEMORY = 2,   /* a scratch allocation failed */
    MDI_ERR_OVERFLOW = 3  /* more depth pixels than a 32-bit offset can address */
} mdi_status;

const char *mdi_status_string(mdi_status status);

/* A view: the light's MDI projection or the camera. All fields are doubles or int64 so that the
 * Python binding can hand a numpy structured scalar over without padding surprises. */
typedef struct mdi_view {
    double world_to_view[16]; /* world -> light/camera space, row-vector */
    double x_left, y_top;     /* screen coordinate of the window's left and top edges */
    double pixel_x, pixel_y;  /* screen size of one pixel (camera pixels may be non-square) */
    double near_clip;         /* geometry with -z < near_clip is clipped away */
    int64_t perspective;      /* 0 parallel / orthographic, 1 perspective */
    int64_t width, height;    /* P x Q pixels */
} mdi_view;

/* The compact MDI of §4.1, views over caller-owned arrays. Memory PQ(R + 8) + 4S bytes, with
 * R = 4 (32 buckets) or 8 (64 buckets) mask bytes per layered depth pixel; the steep masks add
 * PQR (and the slopes they come from, 4S, where the caller keeps them).
 *
 * Steep masks. A surface's slope at a depth pixel is the depth it gains over one MDI pixel
 * (mdi_raster_fill); divided by D it is in buckets a pixel, and a surface of slope s holds a
 * bucket over a band about 1 / s pixels wide. Bit k of a layered depth pixel's steep mask is set
 * when one of its depth pixels in bucket k is steeper than MDI_STEEP_SLOPE buckets a pixel (its
 * band is narrower than 4 pixels); the steep bits are a subset of the bitmask's. */
#define MDI_STEEP_SLOPE 0.25
typedef struct mdi_image {
    int64_t width, height; /* P x Q */
    int64_t nbuckets;      /* N: 32 or 64 */
    double bucket_base;    /* B */
    double bucket_size;    /* D */
    const int32_t *offset; /* [P*Q] into depth, -1 where the layered depth pixel is empty */
    const int32_t *count;  /* [P*Q] depth pixels per layered depth pixel */
    const void *mask;      /* [P*Q] uint32 (N = 32) or uint64 (N = 64) bucket bitmasks */
    const float *depth;    /* [S] depths, sorted ascending within each layered depth pixel */
    const void *steep;     /* [P*Q] steep masks, typed as `mask`; NULL: slopes unknown, every
                              surface counts as steep */
} mdi_image;

/* raster.c --------------------------------------------------------------------------------- */

/* The bitmasks that depths alone give (what mdi_raster_fill sets): for each of npix layered
 * depth pixels in order, holding count[p] consecutive depths, bit mdi_bucket(depth) of each. */
mdi_status mdi_bucket_masks(const float *depth, const int32_t *count, int64_t npix,
                            int64_t nbuckets, double bucket_base, double bucket_size, void *mask,
                            int nthreads);

/* The steep masks (see mdi_image) of npix layered depth pixels from their depths and slopes, laid
 * out as mdi_bucket_masks takes them (`steep` typed as `mask`); a slope that is NaN or negative
 * counts as steep. When `mask` is not NULL (the MDI's bitmasks), the steep masks are ANDed with
 * it. */
mdi_status mdi_steep_masks(const float *depth, const float *slope, const int32_t *count,
                           int64_t npix, int64_t nbuckets, double bucket_base, double bucket_size,
                           const void *mask, void *steep, int nthreads);

/* A mesh's triangles placed by each of ninst instance transforms (mats: ninst x 16, row-vector
 * affine): out[(k ntri + t) * 9 ..] holds triangle t of instance k, its three corners
 * points[tri[3t + c]] * mats[k] computed in double and stored as float, in reverse order where
 * flip[k] is non-zero; finite[k ntri + t] = 1 when all nine floats are finite. Every index must
 * lie in [0, npoints) (MDI_ERR_ARGUMENT otherwise, out untouched). */
mdi_status mdi_place_triangles(const double *points, int64_t npoints, const int64_t *tri,
                               int64_t ntri, const double *mats, const uint8_t *flip, int64_t ninst,
                               float *out, uint8_t *finite, int nthreads);

/* Bounds of the triangles' vertices as `view` sees them, ignoring its window: out[0..5] =
 * screen x min/max, screen y min/max (perspective: x/-z, y/-z, clamped to +-screen_limit, only
 * vertices with -z > near_clip), depth min/max (-z, or Euclidean for perspective). Returns
 * MDI_ERR_ARGUMENT when no vertex qualifies (out untouched). */
mdi_status mdi_view_bounds(const float *tris, int64_t ntris, const mdi_view *view,
                           double screen_limit, double out[6], int nthreads);

/* Count the depth pixels of every layered depth pixel: for each triangle (tris[T][3][3], world
 * space) and each pixel whose centre it covers (edges inclusive), count[py * P + px] += 1. Also
 * returns the nearest and farthest depth written (+inf / -inf when nothing was). */
mdi_status mdi_raster_count(const float *tris, int64_t ntris, const mdi_view *view, int32_t *count,
                            double *depth_min, double *depth_max, int nthreads);

/* Fill the depth array and the bucket bitmasks. offset/count come from mdi_raster_count (offset
 * the exclusive prefix sum of count, -1 where count is 0); depth has S entries; mask is zeroed
 * here. When slope is not NULL (S entries) it receives each depth pixel's slope: the larger of
 * |depth(px + 1, py) - depth(px, py)| and |depth(px, py + 1) - depth(px, py)| on its triangle's
 * depth surface (exact for a parallel view, whose depth is a plane over the pixels). Depths are
 * sorted within each layered depth pixel, equal depths by slope, so the result is independent of
 * nthreads. */
mdi_status mdi_raster_fill(const float *tris, int64_t ntris, const mdi_view *view,
                           const int32_t *offset, const int32_t *count, int64_t nbuckets,
                           double bucket_base, double bucket_size, void *mask, float *depth,
                           float *slope, int64_t ndepth, int nthreads);

/* The same in one scan of the triangles (what mdi_raster_fill does inside): the scan counts, as
 * mdi_raster_count does, and keeps each depth pixel (and its slope when `slopes`) in *out; the
 * caller makes offset from count and the arrays, and mdi_raster_store places them (npix: P * Q,
 * as scanned), as
 * mdi_raster_fill would have (the same bits). The depth pixels kept may take at most max_bytes
 * (12 a depth pixel; MDI_ERR_MEMORY beyond). *out is freed by mdi_raster_scan_free, stored or
 * not; mdi_raster_store gives its memory back as it places the depths. */
typedef struct mdi_raster_scan mdi_raster_scan;
mdi_status mdi_raster_scan_begin(const float *tris, int64_t ntris, const mdi_view *view, int slopes,
                                 int32_t *count, double *depth_min, double *depth_max,
                                 int64_t max_bytes, mdi_raster_scan **out, int nthreads);
mdi_status mdi_raster_store(mdi_raster_scan *scan, int64_t npix, const int32_t *offset,
                            const int32_t *count, int64_t nbuckets, double bucket_base,
                            double bucket_size, void *mask, float *depth, float *slope,
                            int64_t ndepth, int nthreads);
void mdi_raster_scan_free(mdi_raster_scan *scan);

/* camera.c --------------------------------------------------------------------------------- */

/* The camera pass: up to max_frags visible surface fragments per camera pixel, from
 * subpixel x subpixel samples (a regular grid, pixel centres at +0.5). Sub-samples that see the
 * same triangle form a group; groups whose depths lie within 1 % of each other and whose normals
 * agree merge; at most max_frags fragments remain, the smallest merged into the nearest in depth.
 * Per fragment f of pixel (x, y), at index (y * W + x) * max_frags + f:
 *   position[3]  world-space point (coverage-weighted mean of the groups' points on their planes)
 *   normal[3]    unit world-space geometric normal, facing the camera
 *   depth        distance along the camera's view axis (-z in camera space)
 *   coverage     fraction of the pixel's sub-samples
 *   color[3]     coverage-weighted mean of the triangles' colours
 *   prim         triangle index of the largest group, -1 for unused slots
 * nfrag[y * W + x] holds the number of fragments (0 .. max_frags), nearest first. */
typedef struct mdi_fragments {
    float *position, *normal, *depth, *coverage, *color;
    int32_t *prim;
    int32_t *nfrag;
} mdi_fragments;

mdi_status mdi_camera_pass(const float *tris, const float *colors, int64_t ntris,
                           const mdi_view *camera, int subpixel, int max_frags,
                           const mdi_fragments *out, int nthreads);

/* The camera pass over a window of the camera's frame (a crop, or an overscan past its edges):
 * `camera` holds the frame's pixel grid (x_left, y_top, pixel_x, pixel_y) and the window's size
 * (width x height); the window's pixel (x, y) is the frame's pixel (x0 + x, y0 + y). Every
 * sub-sample is placed and tested as the frame's own pass places it, so the window's fragments
 * are the frame's there, bit for bit. |x0|, |y0| <= MDI_MAX_WINDOW_ORIGIN. A sub-sample whose
 * depth along the view axis exceeds far_clip (> near_clip; INFINITY: none, mdi_camera_pass's) is
 * not seen: the camera's far clipping plane, per sub-sample like a GPU's depth clip. */
#define MDI_MAX_WINDOW_ORIGIN ((int64_t)1 << 30)
mdi_status mdi_camera_pass_window(const float *tris, const float *colors, int64_t ntris,
                                  const mdi_view *camera, int64_t x0, int64_t y0, double far_clip,
                                  int subpixel, int max_frags, const mdi_fragments *out,
                                  int nthreads);

/* footprint.c ------------------------------------------------------------------------------ */

/* A receiver as the node sees it (the paper's "pixel3D" and "pixelsize"), in MDI pixels. */
typedef struct mdi_receiver {
    double x, y;       /* MDI pixel coordinates of the surface point */
    double z;          /* its MDI depth */
    double fx, fy;     /* half extents of the camera pixel's footprint (>= 0.5) */
    double gx, gy;     /* receiver-plane depth gradient per MDI pixel (for the z-test) */
    double dist;       /* perspective: |p| (= z); parallel: unused */
    double lx, ly, lz; /* light-space position, for the finite-light filter growth */
    double nx, ny, nz; /* light-space unit normal, facing the camera (the horizon test) */
    /* The transformed pixel's half axes (MDI pixels): the node's samples lie at (x, y) +
     * su (ux, uy) + sv (vx, vy), su, sv in [-1, 1], the parallelogram the camera pixel's
     * corners make on the MDI (their mean axes: exact for an affine view of the pixel), filling
     * the box: ux, vy >= 0, fx = ux + |vx|, fy = |uy| + vy (a box, uy = vx = 0, where the box
     * is unbounded). su runs along the axis that moves x the more. */
    double ux, uy, vx, vy;
} mdi_receiver;

/* Transform n fragments (world position and normal) into the MDI of `light`: position, depth,
 * the camera pixel's footprint (its corners through `camera`, met on the fragment's tangent
 * plane, transformed into the MDI: their parallelogram's axes and its bounding box) and the
 * receiver-plane gradient. */
mdi_status mdi_footprints(const float *position, const float *normal, int64_t n,
                          const mdi_view *camera, const mdi_view *light, mdi_receiver *out,
                          int nthreads);

/* Per-boundary filter growth (half size, MDI pixels) of the ray volume from a receiver toward a
 * finite light of half size (ax, ay) at the boundary depth d_k, for k = 0 .. nb-1 with
 * d_k = B + k D. `spherical` lights face every receiver (SphereLight); planar ones lie in the
 * light's z = 0 plane (RectLight, DiskLight). Exact: each edge ray meets the shell |p| = d_k. */
void mdi_growth_finite_exact(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                             int spherical, double bucket_base, double bucket_size, int nb,
                             double *gx, double *gy);

/* The same at one depth dk (what the node calls for the boundaries its cull keeps). */
void mdi_growth_finite_at(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                          int spherical, double dk, double *gx, double *gy);

/* The same, and (ox, oy): where the centre of the edge rays' crossings lies off the receiver's
 * own MDI position, in MDI pixels (x right, y down). The crossings of the rays toward +-ax are
 * at r->x + ox +- gx along x (and likewise in y) for a planar light, exactly; off the light's
 * axis they are not symmetric about the receiver, by a part second order in the light's size. A
 * ray that meets no shell (the light point beyond it) counts as crossing at the receiver. */
void mdi_growth_finite_sides(const mdi_receiver *r, const mdi_view *light, double ax, double ay,
                             int spherical, double dk, double *gx, double *gy, double *ox,
                             double *oy);

/* An upper bound (bx, by) on a planar light's (spherical = 0) growth constant C at depth dm:
 * mdi_growth_finite_at(dm) / (r->dist / dm - 1) <= b for both axes, from the half sizes alone
 * (one division each, no shell crossing). Returns 0, b untouched, where there is none: the
 * receiver not in front of the light (r->lz >= 0) or dm not beyond the light's half sizes. */
int mdi_growth_bound(const mdi_receiver *r, const mdi_view *light, double ax, double ay, double dm,
                     double *bx, double *by);

/* The paper's closed form (§3.5), screensize/2 in MDI pixels at depth d_k for a planar light:
 * a cos(theta) b (d_x - d_k) / (d_x d_k) / 2 / pixel, b = 1. Kept to be checked against the
 * exact form (NOTES.md: on axis they agree, off axis the paper's cos(theta) should be 1/cos). */
double mdi_growth_finite_paper(double a, double screen_coord, double dx, double dk, double pixel);

/* weights.c -------------------------------------------------------------------------------- */

typedef enum mdi_filter {
    MDI_FILTER_DISK = 0,    /* the inscribed disk: distant, sphere and disk lights */
    MDI_FILTER_BOX = 1,     /* the full square: rect lights */
    MDI_FILTER_CORNERS = 2, /* four corner squares of 3/8 the side: four lights at once (§4.3) */
    MDI_FILTER_LINE = 3     /* one centred row: a linear light along the light's x */
} mdi_filter;

/* n x n filter weights, row-major (v major), each the area of its cell inside the filter shape,
 * so weights sum to the shape's area in cell units. Returns MDI_ERR_ARGUMENT for n < 1. */
mdi_status mdi_filter_weights(mdi_filter filter, int n, float *weights);

/* The same filter on a coarser m x m grid: each of the m x m weights is the area-weighted mean
 * of the n x n weights its cell overlaps (a weight being its cell's share inside the shape, and
 * that share taken as even over the cell), so a box stays all ones and the weights' sum over the
 * grid's area, sum(w) / n^2, is kept to float rounding. m = n copies. Returns MDI_ERR_ARGUMENT
 * unless 1 <= m <= n. */
mdi_status mdi_filter_weights_resample(const float *weights, int n, int m, float *out);

/* shadow.c --------------------------------------------------------------------------------- */

typedef struct mdi_shadow_params {
    int64_t n;                 /* samples per axis: n x n jittered samples and rays */
    int64_t perspective;       /* light kind: 0 parallel, 1 finite */
    int64_t spherical;         /* finite light that faces every receiver (SphereLight) */
    double tan_half_angle;     /* parallel: tan of the cone half-angle */
    double half_x, half_y;     /* finite: half size of the light along light x and y */
    double bias_min, bias_max; /* depth bias range, scene units, toward the light */
    uint64_t seed;
    int64_t method;           /* MDI_METHOD_* */
    double pcf_radius;        /* MDI_METHOD_PCF: filter half size added to the footprint, pixels */
    int64_t slab_sides;       /* MDI_METHOD_MDI: 1 tests every voxel (layered depth pixel x bucket)
                                 the ray passes through, the sides of the slabs as well as their
                                 tops and bottoms (the paper's §5 "complete solution"); 0 tests the
                                 two bits at each boundary crossing only (the paper's §3.2) */
    int64_t planar;           /* finite light that emits only toward its -Z (RectLight, DiskLight):
                                 receivers with lz >= 0 are fully shadowed */
    int64_t coverage_samples; /* mdi_shadow_image: 1 gives a fragment of coverage c an m x m grid,
                                 m = mdi_coverage_samples(n, c), with the weights resampled to it
                                 (mdi_filter_weights_resample); 0 gives every fragment n x n */
    int64_t certificates;     /* MDI_METHOD_MDI: 1 decides the certain receivers without samples
                                 (facing away, lit, umbra: exact, so the same answers as their
                                 samples would give); 0 samples every receiver, for tests */
    int64_t squares;          /* MDI_METHOD_MDI: when the culling's tables of ORed squares are
                                 built (MDI_SQUARES_*); answers are exact either way, so the
                                 output is the same bits, only the time differs */
    int64_t independent_rays; /* MDI_METHOD_MDI: 0 (the paper's correlated rays, §3.2): the ray
                                 of the sample in cell (i, j) of the transformed pixel goes to
                                 cell (i, j) of the light; 1: to a cell of its own, a lattice
                                 pairing of the n x n cells shifted at random per receiver (each
                                 light cell still gets one ray), jittered apart. The paper's rays
                                 cross every bucket in one pattern and look smoother; where a
                                 pixel's footprint is as wide as the penumbra they blur it by the
                                 two's sum, not their convolution (fine stripes: MAE 0.060 ->
                                 0.032), at 3-8 % more time. The filter weights follow the light
                                 cell. */
} mdi_shadow_params;

/* When mdi_shadow builds the squares that answer its culling questions in a few reads. */
enum {
    MDI_SQUARES_AUTO = 0,  /* once the searches so far promise enough to come (the default) */
    MDI_SQUARES_NEVER = 1, /* never: the OR pyramid answers every question */
    MDI_SQUARES_FIRST = 2  /* before the first receiver */
};

/* Samples per axis for a fragment of coverage c out of n: ceil(n sqrt(c) - 0.001), at least 2
 * (and at most n; the 0.001 keeps a coverage moved by float rounding off a whole n sqrt(c) on
 * its grid), so that m^2 ~ n^2 c and a pixel's fragments share about the n^2 rays of one surface
 * (a fragment's noise, weighted by its coverage in the pixel, stays that of n x n rays). A
 * coverage of 1, NaN or out of [0, 1] gives n. */
int64_t mdi_coverage_samples(int64_t n, double c);

/* Shadow methods: the paper's, and the baselines it is measured against. */
enum {
    MDI_METHOD_MDI = 0,       /* the paper: buckets, bitmasks, self-shadow z-test */
    MDI_METHOD_NOBUCKETS = 1, /* rays against depth pixels directly (Lischinski's image-based
                                 ray tracing): a hit where a depth lies within the ray's depth
                                 range across a layered depth pixel */
    MDI_METHOD_PCF = 2,       /* single-layer shadow map (nearest depths), percentage-closer
                                 filtering over the footprint plus pcf_radius pixels */
    MDI_METHOD_PCSS = 3       /* single-layer shadow map, percentage-closer soft shadows: blocker
                                 search, penumbra from the mean blocker depth, then PCF */
};

/* How the node decided its receivers: sums over receivers, the same for any thread count and
 * any split into calls (the certificates are exact, so each receiver takes the same path). */
typedef struct mdi_shadow_counts {
    int64_t receivers;   /* receivers shaded */
    int64_t facing_away; /* behind a planar light, or facing away from the whole light: 1 */
    int64_t lit;         /* no bucket bit the rays can reach, no z-test possible: 0, unsampled */
    int64_t umbra;       /* every ray's run starts on a set bit, or every sample's z-test hits: 1 */
    int64_t sampled;     /* shaded by their n x n samples (MDI method; the rest for baselines) */
    int64_t rays;        /* samples whose ray walked the MDI (not settled by horizon, z-test) */
} mdi_shadow_counts;

/* The node: for each receiver i, the occluded fraction of the light in [0, 1] (Fig. 5):
 * the receiver's bucket b; n x n jittered samples over its footprint, each with a random depth
 * bias in [bias_min, bias_max] (which may move it to bucket b - 1); the self-shadow z-test
 * against the real depths of buckets b and b - 1 at the sample's layered depth pixel (compared
 * with the receiver plane there); then the correlated ray toward the light point (u, v), stepping
 * boundary to boundary and testing the two bits of each crossing (slab_sides = 0), or, by default,
 * testing bit k at every layered depth pixel the ray passes while inside bucket k: the same test
 * wherever a ray moves less than a pixel per bucket, and no light through a wall steep in the MDI
 * that a ray moving many pixels per bucket would otherwise step over. With steep masks, a run of
 * 2 to 4 pixel steps tests every surface at its middle pixel and only steep ones (mdi_image) at
 * the others, so that a flat leaf is not widened by the run. A ray that leaves below the
 * receiver's tangent plane (its normal faces the camera) is shadowed by the receiver itself, as a
 * ray traced against the real surface would be. Culling ORs the bitmasks the
 * rays can reach (an OR pyramid, and where its exact searches go deep, squares of ORed masks:
 * up to 5 more tables of the MDI's size in its mask width, built during the call; without the
 * memory for them the call goes on, slower, with the same answers). Returns sum(w * shadowed) /
 * sum(w) over the rays of non-zero weight. The random numbers of receiver i derive from (seed,
 * id[i]) alone, so the output does not depend on nthreads or on how receivers are split into calls.
 * `counts` (may be NULL) receives how the receivers were decided. */
mdi_status mdi_shadow(const mdi_image *mdi, const mdi_view *light, const mdi_shadow_params *params,
                      const float *weights, const mdi_receiver *receivers, const uint64_t *ids,
                      int64_t n, float *shadow, mdi_shadow_counts *counts, int nthreads);

/* Where an image of fragments lies in the frame whose pixels key the receivers' random numbers
 * (an OpenEXR data window inside its display window): the image's pixel (x, y) is the frame's
 * pixel (x0 + x, y0 + y), in a frame `width` pixels wide; x0 and y0 may be negative (overscan).
 * A crop or an overscan render then gives every pixel it shares with the whole frame the
 * same random numbers, so, from the same fragments, the same shadow bit for bit. */
typedef struct mdi_pixel_key {
    int64_t x0, y0, width;
} mdi_pixel_key;

/* The same node over an image of fragments (the camera pass's layout), for image rows
 * [y0, y1): pixel (x, y) holds nfrag[y W + x] <= K fragments in slots k < nfrag, with world
 * position and normal (float[3]) and coverage at slot index i = (y W + x) K + k. Each fragment
 * becomes its receiver as mdi_footprints would make it, on the fly (no receiver array), with
 * receiver id ((key.y0 + y) key.width + key.x0 + x) K + k in uint64 arithmetic (`key` NULL:
 * {0, 0, W}, the id i). Writes, for the rows' pixels only, per_fragment[i] (its occluded fraction,
 * 0 in empty slots; equal to mdi_shadow's with params n = m and the weights resampled to m x m, m =
 * n unless coverage_samples) and flat[y W + x] = the float sum over k = 0 .. K-1, in slot order, of
 * coverage[i] * per_fragment[i] (the shadow premultiplied by the pixel's alpha).
 * `counts` (may be NULL) as for mdi_shadow, over the rows' fragments. */
mdi_status mdi_shadow_image(const mdi_image *mdi, const mdi_view *light,
                            const mdi_shadow_params *params, const float *weights,
                            const mdi_view *camera, int64_t width, int64_t height, int64_t k,
                            const int32_t *nfrag, const float *position, const float *normal,
                            const float *coverage, const mdi_pixel_key *key, int64_t y0, int64_t y1,
                            float *per_fragment, float *flat, mdi_shadow_counts *counts,
                            int nthreads);

/* denoise.c ------------------------------------------------------------------------------- */

/* The a-trous wavelet denoiser of the penumbra noise (the paper's planned post-process): in
 * `iterations` passes (steps 1, 2, 4, ...) of a 5 x 5 B3-spline kernel, each tap weighted by the
 * pixels' normals (dot^64), camera depths (exp(-|dz| / (sigma_depth * z * step))) and shadow
 * values (Gaussian of sigma_value). `shadow` is un-premultiplied, in [0, 1]; pixels with alpha 0
 * are copied. Deterministic for any thread count (each pass reads the previous one only). */
mdi_status mdi_denoise(const float *shadow, const float *alpha, const float *depth,
                       const float *normal, int64_t width, int64_t height, int iterations,
                       double sigma_depth, double sigma_value, float *out, int nthreads);

/* exr_zip.c ------------------------------------------------------------------------------ */

/* OpenEXR's ZIP / ZIPS pre-pass of nlines deep scanlines, laid out as the file stores a
 * line's sample data: channel by channel, each channel's samples of the line in pixel order.
 * Line l holds samples line_start[l] .. line_start[l+1] (nlines + 1 non-decreasing entries);
 * channel c's values are size[c] bytes each (2 or 4: half, float, uint), sample after sample
 * from channel[c]. The line's bytes go, reordered (even bytes, then odd) and predicted (each the
 * difference from the one before + 128, mod 256), to out + line_start[l] * (sum of sizes):
 * what a zlib stream of each line is then made from. A table of cumulative sample counts is
 * one 4-byte channel, width samples a line. */
mdi_status mdi_exr_zip_lines(const uint8_t *const *channel, const int32_t *size, int nchannels,
                             const int64_t *line_start, int64_t nlines, uint8_t *out, int nthreads);

/* The reverse, for a reader of deep scanline chunks. Chunk k holds lines chunk_line[k] ..
 * chunk_line[k + 1] - 1 (line_start's lines, as above; nchunks + 1 entries) as chunk_bytes[k]
 * bytes at chunk[k], in form form[k]: 0 as laid out (a chunk stored raw), 1 reordered and
 * predicted (what a ZIP / ZIPS chunk's zlib stream holds), 2 that, run-length coded (RLE). Each
 * line's channel runs go to channel[c] + line_start[l] * size[c]. MDI_ERR_ARGUMENT where a
 * chunk's bytes do not make exactly its lines' samples (a corrupt file). */
mdi_status mdi_exr_unzip_chunks(const uint8_t *const *chunk, const int64_t *chunk_bytes,
                                const uint8_t *form, const int64_t *chunk_line, int64_t nchunks,
                                const int64_t *line_start, const int32_t *size, int nchannels,
                                uint8_t *const *channel, int nthreads);

#ifdef __cplusplus
}
#endif

#endif /* MDI_MDI_H */
