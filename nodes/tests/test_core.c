/* test_core.c: C unit tests of the core, run by ctest (cmake -DMDI_BUILD_TESTS=ON). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/cull.h"
#include "../src/internal.h"
#include "mdi/mdi.h"

static int failures = 0;
#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
            ++failures;                                                              \
        }                                                                            \
    } while (0)

/* The tests' pseudo-random stream (a 64-bit LCG): the next state, and a uniform double in
 * [0, 1) from it. */
static uint64_t lcg_next(uint64_t *seed) {
    *seed = *seed * 6364136223846793005ULL + 1442695040888963407ULL;
    return *seed;
}

static double lcg_uniform(uint64_t *seed) { return (double)(lcg_next(seed) >> 11) * 0x1.0p-53; }

/* A view at the light-space origin looking down -z (identity world_to_view): its screen
 * window's top-left corner, pixel sizes and pixel counts. */
static mdi_view test_view(int perspective, double x_left, double y_top, double pixel_x,
                          double pixel_y, int64_t width, int64_t height) {
    mdi_view v;
    memset(&v, 0, sizeof v);
    for (int i = 0; i < 4; ++i) v.world_to_view[i * 5] = 1.0;
    v.perspective = perspective;
    v.x_left = x_left;
    v.y_top = y_top;
    v.pixel_x = pixel_x;
    v.pixel_y = pixel_y;
    v.width = width;
    v.height = height;
    return v;
}

static void test_weights(void) {
    float w[36];
    CHECK(mdi_filter_weights(MDI_FILTER_BOX, 6, w) == MDI_OK);
    for (int i = 0; i < 36; ++i) CHECK(w[i] == 1.0f);
    CHECK(mdi_filter_weights(MDI_FILTER_DISK, 6, w) == MDI_OK);
    double sum = 0;
    for (int i = 0; i < 36; ++i) sum += w[i];
    /* The inscribed disk covers pi/4 of the square, measured on a 16 x 16 grid per cell. */
    CHECK(fabs(sum / 36.0 - M_PI / 4.0) < 0.01);
    CHECK(w[0] < w[14]);
    CHECK(mdi_filter_weights(MDI_FILTER_DISK, 0, w) == MDI_ERR_ARGUMENT);
}

/* One triangle covering the whole window of a 4 x 4 parallel MDI at depth 2 - y: counts,
 * sorted depths and bitmasks. */
static void test_raster(void) {
    mdi_view v = test_view(0, 0.0, 4.0, 1.0, 1.0, 4, 4);
    v.near_clip = -1e300;
    /* Two big triangles at z = -1 and z = -3 (depths 1 and 3). */
    float tris[18] = {-10, -10, -1, 30, -10, -1, -10, 30, -1,
                      -10, -10, -3, 30, -10, -3, -10, 30, -3};
    int32_t count[16], offset[16];
    double dmin, dmax;
    CHECK(mdi_raster_count(tris, 2, &v, count, &dmin, &dmax, 2) == MDI_OK);
    CHECK(fabs(dmin - 1.0) < 1e-9 && fabs(dmax - 3.0) < 1e-9);
    int32_t total = 0;
    for (int i = 0; i < 16; ++i) {
        CHECK(count[i] == 2);
        offset[i] = total;
        total += count[i];
    }
    float depth[32];
    uint32_t mask[16];
    CHECK(mdi_raster_fill(tris, 2, &v, offset, count, 32, 0.0, 0.125, mask, depth, NULL, total,
                          2) == MDI_OK);
    for (int i = 0; i < 16; ++i) {
        CHECK(depth[offset[i]] == 1.0f && depth[offset[i] + 1] == 3.0f);
        CHECK(mask[i] == ((1u << 8) | (1u << 24)));
    }
    int32_t wrong[16];
    for (int i = 0; i < 16; ++i) wrong[i] = 1;
    CHECK(mdi_raster_fill(tris, 2, &v, offset, wrong, 32, 0.0, 0.125, mask, depth, NULL, total,
                          1) == MDI_ERR_ARGUMENT);
    /* The one-scan form: the same counts and placing; a store too short for them, or a budget
     * that holds no chunk of depth pixels, refused. */
    mdi_raster_scan *scan = NULL;
    int32_t again[16];
    CHECK(mdi_raster_scan_begin(tris, 2, &v, 0, again, &dmin, &dmax, INT64_MAX, &scan, 2) ==
          MDI_OK);
    CHECK(memcmp(again, count, sizeof count) == 0 && fabs(dmax - 3.0) < 1e-9);
    CHECK(mdi_raster_store(scan, 16, offset, count, 32, 0.0, 0.125, mask, depth, NULL, total - 1,
                           2) == MDI_ERR_ARGUMENT);
    CHECK(mdi_raster_store(scan, 15, offset, count, 32, 0.0, 0.125, mask, depth, NULL, total, 2) ==
          MDI_ERR_ARGUMENT);
    memset(depth, 0, sizeof depth);
    CHECK(mdi_raster_store(scan, 16, offset, count, 32, 0.0, 0.125, mask, depth, NULL, total, 2) ==
          MDI_OK);
    for (int i = 0; i < 16; ++i) CHECK(depth[offset[i]] == 1.0f && depth[offset[i] + 1] == 3.0f);
    /* Placed once: its depth pixels are gone, so a second store finds the counts short. */
    CHECK(mdi_raster_store(scan, 16, offset, count, 32, 0.0, 0.125, mask, depth, NULL, total, 2) ==
          MDI_ERR_ARGUMENT);
    mdi_raster_scan_free(scan);
    scan = NULL;
    CHECK(mdi_raster_scan_begin(tris, 2, &v, 0, again, NULL, NULL, 1000, &scan, 1) ==
          MDI_ERR_MEMORY);
    CHECK(scan == NULL);
}

/* Slopes and steep masks: a flat triangle at depth 2 and one whose depth climbs half a unit a
 * pixel (0.75 + 0.5 x), which meets it at column 2's centre; equal depths sort by slope, for any
 * thread count; only the sloped surface (4 buckets a pixel) is steep. */
static void test_slopes(void) {
    mdi_view v = test_view(0, 0.0, 4.0, 1.0, 1.0, 4, 4);
    v.near_clip = -1e300;
    float tris[18] = {-10, -10, -2,    30, -10, -2,      -10, 30, -2,
                      -10, -10, 4.25f, 30, -10, -15.75f, -10, 30, 4.25f};
    int32_t count[16], offset[16];
    CHECK(mdi_raster_count(tris, 2, &v, count, NULL, NULL, 1) == MDI_OK);
    for (int i = 0; i < 16; ++i) offset[i] = 2 * i;
    for (int nt = 1; nt <= 2; ++nt) {
        float depth[32], slope[32];
        uint32_t mask[16], steep[16];
        CHECK(mdi_raster_fill(tris, 2, &v, offset, count, 32, 0.0, 0.125, mask, depth, slope, 32,
                              nt) == MDI_OK);
        for (int y = 0; y < 4; ++y)
            for (int x = 0; x < 4; ++x) {
                int p = y * 4 + x, o = offset[p];
                float climb = 1.0f + 0.5f * (float)x, flat_first = climb >= 2.0f;
                CHECK(depth[o] == (flat_first ? 2.0f : climb));
                CHECK(depth[o + 1] == (flat_first ? climb : 2.0f));
                CHECK(slope[o] == (flat_first ? 0.0f : 0.5f));
                CHECK(slope[o + 1] == (flat_first ? 0.5f : 0.0f));
            }
        CHECK(mdi_steep_masks(depth, slope, count, 16, 32, 0.0, 0.125, mask, steep, nt) == MDI_OK);
        for (int p = 0; p < 16; ++p) CHECK(steep[p] == 1u << (int)(8.0 * (1.0 + 0.5 * (p % 4))));
    }
    /* Around the threshold (a quarter bucket a pixel), NaN steep; ANDed with a given mask. */
    float depth[4] = {0.5f, 1.5f, 2.5f, 3.5f}, slope[4] = {0.03125f, 0.0313f, NAN, 0.1f};
    int32_t one[4] = {1, 1, 1, 1};
    uint64_t steep[4], mask[4] = {~0ULL, ~0ULL, ~0ULL, 0};
    CHECK(mdi_steep_masks(depth, slope, one, 4, 64, 0.0, 0.125, mask, steep, 1) == MDI_OK);
    CHECK(steep[0] == 0 && steep[1] == 1ULL << 12 && steep[2] == 1ULL << 20 && steep[3] == 0);
    CHECK(mdi_steep_masks(depth, NULL, one, 4, 32, 0.0, 0.125, NULL, steep, 1) == MDI_ERR_ARGUMENT);
}

static void test_growth(void) {
    /* On the axis the paper's closed form and the exact shell crossing agree. */
    mdi_view v = test_view(1, -1.0, 1.0, 0.01, 0.01, 200, 200);
    mdi_receiver r;
    memset(&r, 0, sizeof r);
    r.lz = -20;
    r.dist = 20;
    r.x = r.y = 100;
    double gx[4], gy[4];
    mdi_growth_finite_exact(&r, &v, 1.0, 1.0, 0, 5.0, 5.0, 4, gx, gy);
    for (int k = 1; k < 4; ++k) {
        double paper = mdi_growth_finite_paper(2.0, 0.0, 20.0, 5.0 * (k + 1), 0.01);
        /* The paper's similar triangles are tangent to the shell: 1 % on axis. */
        CHECK(fabs(gx[k] - paper) <= 1e-2 * paper);
        CHECK(fabs(gy[k] - paper) <= 1e-2 * paper);
    }
    /* 45 degrees off axis (screen x = 1): the exact growth along x is the paper's over
     * cos^2(theta) = 1/2 (NOTES.md: the projection gives 1/cos, the paper wrote cos). */
    r.lx = 14.142135623730951;
    r.lz = -14.142135623730951;
    mdi_growth_finite_exact(&r, &v, 1.0, 1.0, 0, 5.0, 5.0, 4, gx, gy);
    double paper = mdi_growth_finite_paper(2.0, 1.0, 20.0, 10.0, 0.01);
    CHECK(fabs(gx[1] / paper - 2.0) < 0.05);
}

/* The OR pyramid's three queries against brute force over random sparse masks on an image whose
 * sides are not powers of two (with a dense bit and a block of another, so that the AND is not
 * empty): or_pyramid_query a superset of the OR, and_pyramid_all exact, or_pyramid_find exact with
 * a witness inside the rectangle. */
static void test_pyramid(void) {
    enum { W = 37, H = 23 };
    static uint64_t bits[W * H];
    static int32_t offset[W * H], count[W * H];
    uint64_t seed = 12345;
    for (int i = 0; i < W * H; ++i) {
        bits[i] = 0;
        for (int k = 0; k < 64; ++k) {
            lcg_next(&seed);
            if ((seed >> 58) < 3) bits[i] |= 1ULL << k; /* each bit set with p = 3/64 */
        }
        offset[i] = count[i] = 0;
    }
    for (int i = 0; i < W; ++i) bits[5 * W + i] |= 1ULL << 7; /* one full row of bit 7 */
    for (int i = 0; i < W * H; ++i) {
        lcg_next(&seed);
        if ((seed >> 60) != 0) bits[i] |= 1ULL << 9; /* bit 9 in 15 pixels of 16 */
        if (i % W >= 6 && i % W < 29 && i / W >= 3 && i / W < 19) bits[i] |= 1ULL << 11;
    }
    mdi_image m;
    memset(&m, 0, sizeof m);
    m.width = W;
    m.height = H;
    m.nbuckets = 64;
    m.mask = bits;
    m.offset = offset;
    m.count = count;
    or_pyramid p;
    CHECK(or_pyramid_build(&p, &m, 2) == MDI_OK);
    int found = 0, alls = 0;
    for (int t = 0; t < 3000; ++t) {
        lcg_next(&seed);
        int64_t x0 = (int64_t)((seed >> 20) % (W + 8)) - 4,
                y0 = (int64_t)((seed >> 30) % (H + 8)) - 4;
        int64_t x1 = x0 + (int64_t)((seed >> 40) % 24), y1 = y0 + (int64_t)((seed >> 50) % 16);
        uint64_t any = 0, all = ~0ULL;
        for (int64_t y = y0; y <= y1; ++y)
            for (int64_t x = x0; x <= x1; ++x) {
                if (x < 0 || y < 0 || x >= W || y >= H) continue;
                any |= bits[y * W + x];
                all &= bits[y * W + x];
            }
        int inside = x0 >= 0 && y0 >= 0 && x1 < W && y1 < H;
        CHECK((or_pyramid_query(&p, x0, y0, x1, y1) & any) == any);
        int k = (int)((seed >> 8) % 64);
        const int probe[4] = {7, 9, 11, k};
        for (int i = 0; i < 4; ++i) {
            int every = and_pyramid_all(&p, x0, y0, x1, y1, 1ULL << probe[i]);
            CHECK(every == (inside && ((all >> probe[i]) & 1)));
            alls += every;
        }
        int64_t cx0 = x0 < 0 ? 0 : x0, cy0 = y0 < 0 ? 0 : y0;
        int64_t cx1 = x1 >= W ? W - 1 : x1, cy1 = y1 >= H ? H - 1 : y1;
        int64_t wx = -1, wy = -1;
        int64_t cells = 0;
        int hit = or_pyramid_find(&p, cx0, cy0, cx1, cy1, 1ULL << k, &wx, &wy, &cells);
        CHECK(hit == (int)((any >> k) & 1));
        if (hit) {
            ++found;
            CHECK(wx >= cx0 && wx <= cx1 && wy >= cy0 && wy <= cy1);
            CHECK((bits[wy * W + wx] >> k) & 1);
        }
    }
    CHECK(found > 300); /* the test saw both answers */
    CHECK(alls > 100 && alls < 3000 * 4 - 100);
    or_pyramid_free(&p);
}

/* The squares' exact OR against brute force, in both mask widths, on an image whose sides are
 * not powers of two (wider than two of the largest square in x, narrower than two in y), from thin
 * rectangles to ones past OR_SQUARE_MAX_READS (refused, never wrong); and nothing answered
 * before they are built. */
static void test_squares(int nbuckets) {
    enum { W = 157, H = 100 };
    static uint64_t wide[W * H];
    static uint32_t narrow[W * H];
    uint64_t seed = 777;
    uint64_t keep = nbuckets == 32 ? 0xFFFFFFFFULL : ~0ULL;
    for (int i = 0; i < W * H; ++i) {
        lcg_next(&seed);
        /* a few bits in a few pixels: most rectangles hold some buckets, not all */
        uint64_t b = (seed >> 61) == 0 ? (1ULL << ((seed >> 20) % 64)) : 0;
        wide[i] = b & keep;
        narrow[i] = (uint32_t)(b & 0xFFFFFFFFULL);
    }
    mdi_image m;
    memset(&m, 0, sizeof m);
    m.width = W;
    m.height = H;
    m.nbuckets = nbuckets;
    m.mask = nbuckets == 32 ? (const void *)narrow : (const void *)wide;
    or_squares q;
    or_squares_init(&q, &m, 100, 0);
    uint64_t v = 0;
    CHECK(!or_squares_query(&q, 0, 0, 3, 3, &v)); /* not built: no answer */
    or_squares_note(&q, 60);
    CHECK(!or_squares_query(&q, 0, 0, 3, 3, &v)); /* 60 < 100 cells: still not */
    or_squares_note(&q, 60);
    CHECK(or_squares_query(&q, 0, 0, 3, 3, &v));
    int answered = 0, refused = 0;
    for (int t = 0; t < 4000; ++t) {
        lcg_next(&seed);
        int64_t x0 = (int64_t)((seed >> 20) % W), y0 = (int64_t)((seed >> 30) % H);
        int64_t x1 = x0 + (int64_t)((seed >> 40) % (W - x0)),
                y1 = y0 + (int64_t)((seed >> 50) % (H - y0));
        uint64_t any = 0;
        for (int64_t y = y0; y <= y1; ++y)
            for (int64_t x = x0; x <= x1; ++x)
                any |= nbuckets == 32 ? narrow[y * W + x] : wide[y * W + x];
        v = 0xDEADULL;
        if (or_squares_query(&q, x0, y0, x1, y1, &v)) {
            ++answered;
            CHECK(v == any);
        } else {
            ++refused;
            CHECK(v == 0xDEADULL);
        }
    }
    CHECK(answered > 2000 && refused > 0); /* the test saw both */
    or_squares_free(&q);
    /* Over a run of 100 units: built when the cells so far, scaled by the work left over the work
     * done, reach build_after; never past half the run. */
    or_squares_init(&q, &m, 1000, 100);
    or_squares_done(&q, 10);
    or_squares_note(&q, 50); /* 50 cells in a tenth: 450 to come */
    CHECK(!or_squares_query(&q, 0, 0, 3, 3, &v));
    or_squares_note(&q, 100); /* 150: 1350 to come */
    CHECK(or_squares_query(&q, 0, 0, 3, 3, &v));
    or_squares_free(&q);
    or_squares_init(&q, &m, 1000, 100);
    or_squares_done(&q, 60);
    or_squares_note(&q, 100000); /* past half the run */
    CHECK(!or_squares_query(&q, 0, 0, 3, 3, &v));
    or_squares_free(&q);
}

/* The camera pass with its hierarchical z on and off, over a pile of small triangles at random
 * depths (most hidden, some crossing the near plane, some slivers, some off screen, some huge):
 * every output array the same, byte for byte. */
enum { PILE_W = 24, PILE_H = 16, PILE_N = 3000 };

static void camera_pile(float *tris, float *colors) {
    enum { N = PILE_N };
    uint64_t seed = 99;
    for (int k = 0; k < N; ++k) {
        /* Half in 20 layers, half crossing each other in a thin band (where a bound a per cent
         * off would skip winners). */
        double z = k % 2 ? -(1.0 + 19.0 * (double)(k % 20) / 19.0) : -5.0, u[9];
        for (int i = 0; i < 9; ++i) {
            u[i] = lcg_uniform(&seed);
        }
        double cx = (u[0] - 0.5) * 1.4 * -z, cy = (u[1] - 0.5) * 1.0 * -z, r = 0.08 * -z;
        if (k % 97 == 0) r *= 40.0;  /* huge */
        if (k % 89 == 0) z = -0.3;   /* in front of the near plane */
        if (k % 83 == 0) cx += 50.0; /* off screen */
        for (int v = 0; v < 3; ++v) {
            tris[k * 9 + v * 3 + 0] = (float)(cx + r * (u[2 + 2 * v] - 0.5));
            tris[k * 9 + v * 3 + 1] =
                (float)(cy + r * (u[3 + 2 * v] - 0.5) * (k % 79 ? 1.0 : 1e-7));
            tris[k * 9 + v * 3 + 2] =
                (float)(z + (k % 2 ? 0.3 : 0.2) * (u[8] - 0.5) * (double)(v - 1));
        }
        for (int c = 0; c < 3; ++c) colors[k * 3 + c] = (float)u[c];
    }
}

static void test_camera_hiz(void) {
    enum { W = PILE_W, H = PILE_H, K = 4, SUB = 4, N = PILE_N };
    mdi_view cam = test_view(1, -0.6, 0.4, 1.2 / W, 0.8 / H, W, H);
    cam.near_clip = 0.5;
    static float tris[N * 9], colors[N * 3];
    camera_pile(tris, colors);
    static float pos[2][W * H * K * 3], nrm[2][W * H * K * 3], dep[2][W * H * K], cov[2][W * H * K],
        col[2][W * H * K * 3];
    static int32_t prim[2][W * H * K], nfrag[2][W * H];
    for (int hiz = 0; hiz < 2; ++hiz) {
        mdi_fragments out = {pos[hiz], nrm[hiz],  dep[hiz],  cov[hiz],
                             col[hiz], prim[hiz], nfrag[hiz]};
        CHECK(mdi_camera_pass_hiz(tris, colors, N, &cam, SUB, K, &out, hiz, 2) == MDI_OK);
    }
    CHECK(memcmp(pos[0], pos[1], sizeof pos[0]) == 0);
    CHECK(memcmp(nrm[0], nrm[1], sizeof nrm[0]) == 0);
    CHECK(memcmp(dep[0], dep[1], sizeof dep[0]) == 0);
    CHECK(memcmp(cov[0], cov[1], sizeof cov[0]) == 0);
    CHECK(memcmp(col[0], col[1], sizeof col[0]) == 0);
    CHECK(memcmp(prim[0], prim[1], sizeof prim[0]) == 0);
    CHECK(memcmp(nfrag[0], nfrag[1], sizeof nfrag[0]) == 0);
    int covered = 0;
    for (int i = 0; i < W * H; ++i) covered += nfrag[0][i] > 0;
    CHECK(covered > W * H / 2); /* the pile covers the image */
}

/* The camera pass over windows of the pile's frame (a crop, an overscan past every edge): at
 * each of the frame's pixels a window holds, every output the frame's, byte for byte. */
static void test_camera_window(void) {
    enum { W = PILE_W, H = PILE_H, K = 4, SUB = 4, N = PILE_N, MAXPIX = 40 * 30 };
    mdi_view cam = test_view(1, -0.6, 0.4, 1.2 / W, 0.8 / H, W, H);
    cam.near_clip = 0.5;
    static float tris[N * 9], colors[N * 3];
    camera_pile(tris, colors);
    static float pos[2][MAXPIX * K * 3], nrm[2][MAXPIX * K * 3], dep[2][MAXPIX * K],
        cov[2][MAXPIX * K], col[2][MAXPIX * K * 3];
    static int32_t prim[2][MAXPIX * K], nfrag[2][MAXPIX];
    mdi_fragments frame = {pos[0], nrm[0], dep[0], cov[0], col[0], prim[0], nfrag[0]};
    CHECK(mdi_camera_pass(tris, colors, N, &cam, SUB, K, &frame, 2) == MDI_OK);
    const int64_t windows[2][4] = {{5, 3, 11, 9}, {-4, -3, 34, 24}}; /* x0, y0, width, height */
    for (int w = 0; w < 2; ++w) {
        int64_t x0 = windows[w][0], y0 = windows[w][1];
        mdi_view win = cam;
        win.width = windows[w][2];
        win.height = windows[w][3];
        mdi_fragments out = {pos[1], nrm[1], dep[1], cov[1], col[1], prim[1], nfrag[1]};
        CHECK(mdi_camera_pass_window(tris, colors, N, &win, x0, y0, INFINITY, SUB, K, &out, 2) ==
              MDI_OK);
        int same = 1, shared = 0, beyond = 0;
        for (int64_t y = 0; y < win.height; ++y)
            for (int64_t x = 0; x < win.width; ++x) {
                int64_t fx = x0 + x, fy = y0 + y, a = fy * W + fx, b = y * win.width + x;
                if (fx < 0 || fy < 0 || fx >= W || fy >= H) {
                    beyond += nfrag[1][b] > 0;
                    continue;
                }
                ++shared;
                same &= nfrag[0][a] == nfrag[1][b];
                same &= memcmp(&pos[0][a * K * 3], &pos[1][b * K * 3], K * 12) == 0;
                same &= memcmp(&nrm[0][a * K * 3], &nrm[1][b * K * 3], K * 12) == 0;
                same &= memcmp(&col[0][a * K * 3], &col[1][b * K * 3], K * 12) == 0;
                same &= memcmp(&dep[0][a * K], &dep[1][b * K], K * 4) == 0;
                same &= memcmp(&cov[0][a * K], &cov[1][b * K], K * 4) == 0;
                same &= memcmp(&prim[0][a * K], &prim[1][b * K], K * 4) == 0;
            }
        CHECK(same);
        CHECK(shared == (w == 0 ? 11 * 9 : W * H));
        CHECK(w == 0 || beyond > 0); /* the overscan sees the pile past the frame's edges */
    }
    /* The far plane: no fragment beyond it, and what lay behind it is gone. */
    mdi_fragments clipped = {pos[1], nrm[1], dep[1], cov[1], col[1], prim[1], nfrag[1]};
    CHECK(mdi_camera_pass_window(tris, colors, N, &cam, 0, 0, 3.0, SUB, K, &clipped, 2) == MDI_OK);
    int deeper = 0, gone = 0;
    for (int64_t p = 0; p < W * H; ++p) {
        for (int f = 0; f < nfrag[1][p]; ++f) CHECK(dep[1][p * K + f] <= 3.0 * (1.0 + 1e-6));
        for (int f = 0; f < nfrag[0][p]; ++f) deeper += dep[0][p * K + f] > 3.5;
        gone += nfrag[1][p] < nfrag[0][p] || (nfrag[0][p] > 0 && dep[0][p * K] > 3.5);
    }
    CHECK(deeper > 0 && gone > 0);
    CHECK(mdi_camera_pass_window(tris, colors, N, &cam, 0, 0, cam.near_clip, SUB, K, &clipped, 2) ==
          MDI_ERR_ARGUMENT);
    mdi_view win = cam;
    mdi_fragments out = {pos[1], nrm[1], dep[1], cov[1], col[1], prim[1], nfrag[1]};
    CHECK(mdi_camera_pass_window(tris, colors, N, &win, MDI_MAX_WINDOW_ORIGIN + 1, 0, INFINITY, SUB,
                                 K, &out, 2) == MDI_ERR_ARGUMENT);
}

/* The ZIP pre-pass against the file layout done by hand: each line's channels one after the
 * other, bytes reordered even-then-odd, each minus the one before plus 128. */
static void test_exr_zip_lines(void) {
    enum { LINES = 5, MAXS = 64 };
    int64_t start[LINES + 1] = {0, 3, 3, 10, 11, 40};
    float z[MAXS];
    uint16_t a[MAXS];
    for (int i = 0; i < MAXS; ++i) {
        z[i] = 0.37f * (float)(i * i) - 5.0f;
        a[i] = (uint16_t)(40503u * (unsigned)i);
    }
    const uint8_t *ch[2] = {(const uint8_t *)a, (const uint8_t *)z};
    int32_t size[2] = {2, 4};
    uint8_t out[40 * 6], want[40 * 6], raw[40 * 6], ord[40 * 6];
    CHECK(mdi_exr_zip_lines(ch, size, 2, start, LINES, out, 2) == MDI_OK);
    for (int l = 0; l < LINES; ++l) {
        int64_t s0 = start[l], n = start[l + 1] - s0, nb = 6 * n;
        memcpy(raw, (const uint8_t *)a + 2 * s0, (size_t)(2 * n));
        memcpy(raw + 2 * n, (const uint8_t *)z + 4 * s0, (size_t)(4 * n));
        for (int64_t i = 0; i < (nb + 1) / 2; ++i) ord[i] = raw[2 * i];
        for (int64_t i = (nb + 1) / 2; i < nb; ++i) ord[i] = raw[2 * (i - (nb + 1) / 2) + 1];
        for (int64_t i = 0; i < nb; ++i)
            want[6 * s0 + i] = i ? (uint8_t)(ord[i] - ord[i - 1] + 128) : ord[0];
    }
    CHECK(memcmp(out, want, sizeof out) == 0);
    int32_t odd[2] = {3, 4};
    CHECK(mdi_exr_zip_lines(ch, odd, 2, start, LINES, out, 1) == MDI_ERR_ARGUMENT);
    int64_t back[3] = {0, 4, 2};
    CHECK(mdi_exr_zip_lines(ch, size, 2, back, 2, out, 1) == MDI_ERR_ARGUMENT);
}

/* Two instances of one triangle: a translation, and a mirror that reverses the corners; a NaN
 * point marks its triangle; an index out of range is refused. */
static void test_place_triangles(void) {
    const double pts[12] = {0, 0, 0, 1, 0, 0, 0, 1, 0, NAN, 0, 0};
    const int64_t tri[6] = {0, 1, 2, 0, 1, 3};
    double mats[32] = {0};
    for (int k = 0; k < 2; ++k)
        for (int i = 0; i < 4; ++i) mats[16 * k + 5 * i] = 1.0;
    mats[12] = 10.0; /* instance 0: x + 10 */
    mats[16] = -1.0; /* instance 1: x mirrored */
    const uint8_t flip[2] = {0, 1};
    float out[36];
    uint8_t fin[4];
    CHECK(mdi_place_triangles(pts, 4, tri, 2, mats, flip, 2, out, fin, 2) == MDI_OK);
    CHECK(out[0] == 10.0f && out[3] == 11.0f && out[7] == 1.0f); /* instance 0, triangle 0 */
    CHECK(fin[0] == 1 && fin[1] == 0 && fin[2] == 1 && fin[3] == 0);
    /* Instance 1, triangle 0: corners 2, 1, 0 mirrored. */
    CHECK(out[18] == 0.0f && out[19] == 1.0f && out[21] == -1.0f && out[24] == 0.0f);
    const int64_t bad[3] = {0, 1, 4};
    CHECK(mdi_place_triangles(pts, 4, bad, 1, mats, flip, 1, out, fin, 1) == MDI_ERR_ARGUMENT);
}

/* The bound on a planar light's growth holds for receivers all over a wide field of view, light
 * sizes up to near the shell's radius, and is within 2x of the exact value where a << d. */
static void test_growth_bound(void) {
    mdi_view v = test_view(1, -2.0, 1.5, 0.004, 0.003, 1000, 1000);
    unsigned seed = 7;
    int tight = 0, n = 0;
    for (int i = 0; i < 20000; ++i) {
        seed = seed * 1103515245u + 12345u;
        double u = (seed >> 8) / 16777216.0;
        seed = seed * 1103515245u + 12345u;
        double s = (seed >> 8) / 16777216.0;
        seed = seed * 1103515245u + 12345u;
        double q = (seed >> 8) / 16777216.0;
        mdi_receiver r;
        memset(&r, 0, sizeof r);
        r.lz = -(5.0 + 40.0 * u);
        r.lx = (4.0 * s - 2.0) * -r.lz; /* up to 63 degrees off axis */
        r.ly = (3.0 * q - 1.5) * -r.lz;
        r.dist = sqrt(r.lx * r.lx + r.ly * r.ly + r.lz * r.lz);
        double ax = 0.05 + 3.0 * q, ay = 0.05 + 2.0 * s, dm = 0.5 * (4.0 + r.dist);
        double gx, gy, bx, by;
        if (!mdi_growth_bound(&r, &v, ax, ay, dm, &bx, &by)) continue;
        mdi_growth_finite_at(&r, &v, ax, ay, 0, dm, &gx, &gy);
        double f = r.dist / dm - 1.0;
        CHECK(gx / f <= bx && gy / f <= by);
        ++n;
        if (ax < 0.1 * dm && ay < 0.1 * dm) tight += bx <= 2.0 * gx / f && by <= 2.0 * gy / f;
    }
    CHECK(n > 10000 && tight > 0);
}

/* A rotation about an axis through the origin then a translation, as a row-vector matrix. */
static void test_pose(double ax, double ay, double az, double angle, double tx, double ty,
                      double tz, double m[16]) {
    double len = sqrt(ax * ax + ay * ay + az * az), x = ax / len, y = ay / len, z = az / len;
    double c = cos(angle), s = sin(angle), t = 1.0 - c;
    const double r[9] = {t * x * x + c,     t * x * y + s * z, t * x * z - s * y,
                         t * x * y - s * z, t * y * y + c,     t * y * z + s * x,
                         t * x * z + s * y, t * y * z - s * x, t * z * z + c};
    memset(m, 0, 16 * sizeof(double));
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) m[i * 4 + j] = r[i * 3 + j];
    m[12] = tx;
    m[13] = ty;
    m[14] = tz;
    m[15] = 1.0;
}

/* A footprint's half size (MDI pixels, x then y) worked out plainly in double precision: each
 * corner ray of the fragment's camera pixel (the ray through p plus half a camera pixel, at unit
 * depth for a perspective camera) met with its tangent plane in world space, pulled back to
 * 4 camera pixels from p, transformed into the light and projected. */
static void reference_half_size(const mdi_footprint_ctx *f, const float *pf, const float *nf,
                                double out[3]) {
    const mdi_view *cam = f->camera, *light = f->light;
    double p[3] = {pf[0], pf[1], pf[2]}, n[3] = {nf[0], nf[1], nf[2]}, pc[3], pl[3];
    mdi_xform_point(cam->world_to_view, p, pc);
    mdi_xform_point(light->world_to_view, p, pl);
    double w = -pc[2], reach = 4.0 * (cam->pixel_x > cam->pixel_y ? cam->pixel_x : cam->pixel_y);
    out[0] = out[1] = 0.5;
    out[2] = 0.0;
    if (cam->perspective && !(w > 1e-12)) return; /* behind the camera: the least footprint */
    if (cam->perspective) reach *= w;
    double rx = 0.0, ry = 0.0;
    if (!light->perspective)
        rx = pl[0], ry = pl[1];
    else if (-pl[2] > 1e-12)
        rx = pl[0] / -pl[2], ry = pl[1] / -pl[2];
    double u[2] = {0.0, 0.0}, v[2] = {0.0, 0.0}, far = 0.0;
    for (int k = 0; k < 4; ++k) {
        double a = (k & 1) ? 1.0 : -1.0, b = (k & 2) ? -1.0 : 1.0, o[3], d[3];
        for (int c = 0; c < 3; ++c) {
            double h = a * f->half_x[c] + b * f->half_y[c];
            o[c] = cam->perspective ? f->eye[c] : p[c] + pc[2] * f->axis[c] + h;
            d[c] = cam->perspective ? (p[c] - f->eye[c]) / w + h : f->axis[c];
        }
        double dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
        if (fabs(dn) < 1e-12) continue;
        double t = ((p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]) / dn;
        if (!(t > 0)) continue;
        double x[3], len = 0.0;
        for (int c = 0; c < 3; ++c) x[c] = o[c] + t * d[c] - p[c], len += x[c] * x[c];
        len = sqrt(len);
        for (int c = 0; c < 3; ++c) x[c] = p[c] + (len > reach ? x[c] * reach / len : x[c]);
        double xl[3], qx = 1e30, qy = 1e30;
        mdi_xform_point(light->world_to_view, x, xl);
        if (!light->perspective)
            qx = xl[0], qy = xl[1];
        else if (-xl[2] > 1e-12)
            qx = xl[0] / -xl[2], qy = xl[1] / -xl[2];
        if (qx == 1e30) far = 1e30;
        /* the transformed pixel's mean half axes over the corners that met the plane */
        u[0] += 0.25 * a * (qx - rx), u[1] += 0.25 * a * (qy - ry);
        v[0] += 0.25 * b * (qx - rx), v[1] += 0.25 * b * (qy - ry);
    }
    double sx = far > 0 ? far : fabs(u[0]) + fabs(v[0]),
           sy = far > 0 ? far : fabs(u[1]) + fabs(v[1]);
    out[0] = sx / light->pixel_x > 0.5 ? sx / light->pixel_x : 0.5;
    out[1] = sy / light->pixel_y > 0.5 ? sy / light->pixel_y : 0.5;
    /* its area (MDI pixels), where no side was widened to the 0.5 minimum */
    if (far == 0 && out[0] > 0.5 && out[1] > 0.5)
        out[2] = fabs(u[0] * v[1] - u[1] * v[0]) / (light->pixel_x * light->pixel_y);
}

/* The footprints' two builds (AVX2 where the CPU has it, and the baseline) give the same
 * receivers bit for bit, and a batch the same as its fragments one at a time, for perspective
 * and orthographic cameras under perspective and parallel lights; among the fragments, some
 * behind the light, some seen edge-on by the camera, some facing away; and their half sizes
 * those of reference_half_size. */
static void test_footprint_builds(void) {
    enum { N = 203 };
    static float pos[N * 3], nrm[N * 3];
    uint64_t seed = 7;
    for (int i = 0; i < N; ++i) {
        double u[6];
        for (int k = 0; k < 6; ++k) {
            u[k] = lcg_uniform(&seed);
        }
        pos[3 * i + 0] = (float)(8.0 * (u[0] - 0.5));
        pos[3 * i + 1] = (float)(8.0 * (u[1] - 0.5));
        pos[3 * i + 2] = (float)(i % 17 == 0 ? 40.0 : 4.0 * (u[2] - 0.5)); /* past the light */
        double n[3] = {u[3] - 0.5, u[4] - 0.5, i % 5 ? 1.0 : u[5] - 0.5};
        if (i % 13 == 0) n[0] = n[1] = 0.0, n[2] = 1.0;
        if (i % 11 == 0) n[0] = 1.0, n[1] = n[2] = 0.0; /* edge-on to a camera along z */
        double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int k = 0; k < 3; ++k) nrm[3 * i + k] = (float)(n[k] / len);
    }
    static mdi_receiver a[N], b[N], one[N];
    int checked = 0, compared = 0, axes_compared = 0;
    for (int cam_persp = 0; cam_persp < 2; ++cam_persp)
        for (int light_persp = 0; light_persp < 2; ++light_persp) {
            mdi_view cam = test_view(cam_persp, -0.6, 0.4, 1.2 / 64, 0.8 / 48, 64, 48);
            mdi_view light = test_view(light_persp, -1.0, 1.0, 2.0 / 512, 2.0 / 512, 512, 512);
            if (!cam_persp) cam.x_left = -6.0, cam.y_top = 4.0, cam.pixel_x = cam.pixel_y = 0.19;
            if (!light_persp) light.x_left = -8.0, light.y_top = 8.0, light.pixel_x = 0.03;
            if (!light_persp) light.pixel_y = 0.03;
            test_pose(0.3, 1.0, 0.1, 0.4, 0.5, -0.2, -12.0, cam.world_to_view);
            test_pose(1.0, 0.2, -0.3, -0.5, -0.3, 0.4, -20.0, light.world_to_view);
            int was = mdi_footprint_simd(1);
            CHECK(mdi_footprints(pos, nrm, N, &cam, &light, a, 1) == MDI_OK);
            mdi_footprint_simd(0);
            CHECK(mdi_footprints(pos, nrm, N, &cam, &light, b, 2) == MDI_OK);
            for (int i = 0; i < N; ++i)
                CHECK(mdi_footprints(pos + 3 * i, nrm + 3 * i, 1, &cam, &light, &one[i], 1) ==
                      MDI_OK);
            mdi_footprint_simd(was);
            CHECK(memcmp(a, b, sizeof a) == 0);
            CHECK(memcmp(a, one, sizeof a) == 0);
            /* The corners are met in single precision: within 2e-3 of the plain double
             * answer (5e-4 seen on the benchmark stages), where a corner is in front of the
             * light (behind it, both say 1e30 / pixel). */
            mdi_footprint_ctx fp;
            CHECK(mdi_footprint_begin(&fp, &cam, &light));
            for (int i = 0; i < N; ++i) {
                double ref[3];
                reference_half_size(&fp, pos + 3 * i, nrm + 3 * i, ref);
                CHECK(fabs(a[i].fx - ref[0]) <= 2e-3 * ref[0]);
                CHECK(fabs(a[i].fy - ref[1]) <= 2e-3 * ref[1]);
                compared += ref[0] < 1e20 && ref[1] < 1e20;
                /* The axes fill the box (ux, vy >= 0) and span the transformed pixel's area. */
                CHECK(a[i].ux >= 0 && a[i].vy >= 0);
                CHECK(fabs(a[i].ux + fabs(a[i].vx) - a[i].fx) <= 1e-9 * a[i].fx);
                CHECK(fabs(fabs(a[i].uy) + a[i].vy - a[i].fy) <= 1e-9 * a[i].fy);
                if (ref[2] > 0 && ref[0] < 1e20 && ref[1] < 1e20) {
                    double det = fabs(a[i].ux * a[i].vy - a[i].uy * a[i].vx);
                    CHECK(fabs(det - ref[2]) <= 5e-3 * a[i].fx * a[i].fy);
                    axes_compared++;
                }
            }
            for (int i = 0; i < N; ++i) checked += isfinite(a[i].x) && a[i].fx >= 0.5;
        }
    CHECK(checked > 3 * N);       /* most fragments made ordinary receivers */
    CHECK(compared > 3 * N);      /* and their corners were compared */
    CHECK(axes_compared > 2 * N); /* and their axes, where no side was widened */
}

int main(void) {
    test_weights();
    test_pyramid();
    test_squares(32);
    test_squares(64);
    test_camera_hiz();
    test_camera_window();
    test_raster();
    test_slopes();
    test_growth();
    test_exr_zip_lines();
    test_place_triangles();
    test_growth_bound();
    test_footprint_builds();
    if (failures) {
        fprintf(stderr, "%d failed\n", failures);
        return 1;
    }
    printf("test_core: all passed\n");
    return 0;
}
