/* embree_drt.c: the speed peer of the node, distributed ray tracing in C with Embree 3 on all
 * cores: BVH build, one primary ray per pixel centre, n x n stratified jittered shadow rays over
 * the light's true shape, each pixel's shadow rays given to Embree in one rtcOccluded1M stream
 * (incoherent: 1.2-1.8x faster than one rtcOccluded1 call a ray on the forest, tree, production
 * and fence stages, the same answers; 8-wide packets and whole-row streams were no faster).
 * Built and run by benchmarks/run.py when Embree's headers are installed (Debian:
 * libembree-dev):
 *
 *   cc -O3 -fopenmp embree_drt.c -lembree3 -lm -o embree_drt
 *
 *   embree_drt IN.bin OUT.bin     prints the seconds from BVH build to the last ray
 *
 * IN.bin (little endian): int32 W, H, n, light kind (0 distant, 1 rect, 2 sphere, 3 disk),
 * ortho; double camera_to_world[16], window[4] (left, right, bottom, top), light_to_world[16],
 * angle (degrees, diameter), width, height, radius; int64 T; float tris[T][9].
 * OUT.bin: float shadow[H][W] (0 where the primary ray misses). */
#include <embree3/rtcore.h>
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef struct {
    int32_t w, h, n, kind, ortho;
    double c2w[16], window[4], l2w[16], angle, width, height, radius;
} params;
_Static_assert(sizeof(params) == 344, "benchmarks/run.py packs this layout");

static void xf_point(const double m[16], const double p[3], double o[3]) {
    for (int c = 0; c < 3; ++c) o[c] = p[0] * m[c] + p[1] * m[4 + c] + p[2] * m[8 + c] + m[12 + c];
}
static void xf_dir(const double m[16], const double v[3], double o[3]) {
    for (int c = 0; c < 3; ++c) o[c] = v[0] * m[c] + v[1] * m[4 + c] + v[2] * m[8 + c];
}
static double dot(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static void normalize(double v[3]) {
    double l = sqrt(dot(v, v));
    if (l > 0)
        for (int k = 0; k < 3; ++k) v[k] /= l;
}
static uint64_t mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}
static double uni(uint64_t *s) {
    *s += 0x9e3779b97f4a7c15ULL;
    return (double)(mix(*s) >> 11) * 0x1.0p-53;
}
/* Concentric square -> disk mapping (Shirley-Chiu). */
static void disk(double u, double v, double *x, double *y) {
    double a = 2 * u - 1, b = 2 * v - 1, r, phi;
    if (a == 0 && b == 0) {
        *x = *y = 0;
        return;
    }
    if (fabs(a) > fabs(b)) {
        r = a;
        phi = M_PI / 4 * (b / a);
    } else {
        r = b;
        phi = M_PI / 2 - M_PI / 4 * (a / b);
    }
    *x = r * cos(phi);
    *y = r * sin(phi);
}
static void onb(const double w[3], double u[3], double v[3]) {
    double a[3] = {fabs(w[0]) > 0.9 ? 0 : 1, fabs(w[0]) > 0.9 ? 1 : 0, 0};
    u[0] = a[1] * w[2] - a[2] * w[1];
    u[1] = a[2] * w[0] - a[0] * w[2];
    u[2] = a[0] * w[1] - a[1] * w[0];
    normalize(u);
    v[0] = w[1] * u[2] - w[2] * u[1];
    v[1] = w[2] * u[0] - w[0] * u[2];
    v[2] = w[0] * u[1] - w[1] * u[0];
}

/* Direction (unit) and distance from p toward the light sample (u, v). */
static int light_ray(const params *P, const double p[3], double u, double v, double d[3],
                     double *tfar) {
    const double *m = P->l2w;
    double ax[3] = {m[0], m[1], m[2]}, ay[3] = {m[4], m[5], m[6]}, az[3] = {m[8], m[9], m[10]};
    double c[3] = {m[12], m[13], m[14]};
    if (P->kind == 0) { /* distant: uniform in the cone around +Z (toward the light) */
        double z[3] = {az[0], az[1], az[2]}, e1[3], e2[3], x, y;
        normalize(z);
        onb(z, e1, e2);
        double cosmax = cos(P->angle * M_PI / 360.0);
        disk(u, v, &x, &y);
        double r2 = x * x + y * y, cz = 1 - r2 * (1 - cosmax), s = sqrt(fmax(0, 1 - cz * cz));
        double rr = sqrt(r2) > 0 ? sqrt(r2) : 1;
        for (int k = 0; k < 3; ++k) d[k] = cz * z[k] + s * (x / rr * e1[k] + y / rr * e2[k]);
        *tfar = INFINITY;
        return 1;
    }
    double q[3];
    if (P->kind == 1 || P->kind == 3) { /* rect / disk: a point on the light's XY */
        double lx, ly;
        if (P->kind == 1) {
            lx = (u - 0.5) * P->width;
            ly = (v - 0.5) * P->height;
        } else {
            disk(u, v, &lx, &ly);
            lx *= P->radius;
            ly *= P->radius;
        }
        for (int k = 0; k < 3; ++k) q[k] = c[k] + lx * ax[k] + ly * ay[k];
        double to[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
        if (dot(to, az) >= 0) return 0; /* behind the emitting side: no light */
    } else {                            /* sphere: the cone it subtends */
        double w[3] = {c[0] - p[0], c[1] - p[1], c[2] - p[2]}, e1[3], e2[3], x, y;
        double dist = sqrt(dot(w, w)), r = P->radius;
        normalize(w);
        onb(w, e1, e2);
        double cosmax = dist > r ? sqrt(1 - r * r / (dist * dist)) : 0;
        disk(u, v, &x, &y);
        double r2 = x * x + y * y, cz = 1 - r2 * (1 - cosmax), s = sqrt(fmax(0, 1 - cz * cz));
        double rr = sqrt(r2) > 0 ? sqrt(r2) : 1;
        for (int k = 0; k < 3; ++k) d[k] = cz * w[k] + s * (x / rr * e1[k] + y / rr * e2[k]);
        *tfar = fmax(dist - r, 0) * 0.9999;
        return 1;
    }
    for (int k = 0; k < 3; ++k) d[k] = q[k] - p[k];
    *tfar = sqrt(dot(d, d)) * 0.9999;
    normalize(d);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: embree_drt IN.bin OUT.bin\n");
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    params P;
    int64_t T;
    if (!f || fread(&P, sizeof P, 1, f) != 1 || fread(&T, 8, 1, f) != 1) return 1;
    float *tris = malloc(sizeof(float) * 9 * (size_t)T);
    if (!tris || fread(tris, sizeof(float) * 9, (size_t)T, f) != (size_t)T) return 1;
    fclose(f);
    float *out = calloc((size_t)P.w * P.h, sizeof(float));
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    RTCDevice dev = rtcNewDevice(NULL);
    RTCScene scene = rtcNewScene(dev);
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
    float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                        3 * sizeof(float), (size_t)T * 3);
    unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(unsigned), (size_t)T);
    for (int64_t i = 0; i < T * 9; ++i) vb[i] = tris[i];
    for (int64_t i = 0; i < T * 3; ++i) ib[i] = (unsigned)i;
    rtcCommitGeometry(g);
    rtcAttachGeometry(scene, g);
    rtcReleaseGeometry(g);
    rtcCommitScene(scene);
    double eps = 1e-4;
#pragma omp parallel for schedule(dynamic, 4)
    for (int y = 0; y < P.h; ++y) {
        struct RTCIntersectContext ctx, shadow_ctx;
        rtcInitIntersectContext(&ctx);
        rtcInitIntersectContext(&shadow_ctx);
        shadow_ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
        struct RTCRay *rays = malloc(sizeof(struct RTCRay) * (size_t)P.n * (size_t)P.n);
        if (!rays) abort();
        for (int x = 0; x < P.w; ++x) {
            double sx = P.window[0] + (x + 0.5) / P.w * (P.window[1] - P.window[0]);
            double sy = P.window[3] - (y + 0.5) / P.h * (P.window[3] - P.window[2]);
            double oc[3] = {P.ortho ? sx : 0, P.ortho ? sy : 0, 0}, dc[3] = {0, 0, -1};
            if (!P.ortho) {
                dc[0] = sx;
                dc[1] = sy;
            }
            double o[3], d[3];
            xf_point(P.c2w, oc, o);
            xf_dir(P.c2w, dc, d);
            normalize(d);
            struct RTCRayHit rh = {0};
            rh.ray.org_x = o[0], rh.ray.org_y = o[1], rh.ray.org_z = o[2];
            rh.ray.dir_x = d[0], rh.ray.dir_y = d[1], rh.ray.dir_z = d[2];
            rh.ray.tnear = 0, rh.ray.tfar = INFINITY, rh.ray.mask = ~0u;
            rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
            rtcIntersect1(scene, &ctx, &rh);
            if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) continue;
            double n[3] = {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z};
            normalize(n);
            if (dot(n, d) > 0)
                for (int k = 0; k < 3; ++k) n[k] = -n[k];
            double p[3];
            for (int k = 0; k < 3; ++k) p[k] = o[k] + rh.ray.tfar * d[k] + eps * n[k];
            uint64_t seed = mix((uint64_t)y * P.w + x);
            int blocked = 0, total = P.n * P.n, nr = 0;
            for (int j = 0; j < P.n; ++j)
                for (int i = 0; i < P.n; ++i) {
                    double u = (i + uni(&seed)) / P.n, v = (j + uni(&seed)) / P.n, ld[3], tf;
                    if (!light_ray(&P, p, u, v, ld, &tf) || dot(ld, n) <= 0) {
                        ++blocked;
                        continue;
                    }
                    struct RTCRay *r = &rays[nr++];
                    *r = (struct RTCRay){0};
                    r->org_x = p[0], r->org_y = p[1], r->org_z = p[2];
                    r->dir_x = ld[0], r->dir_y = ld[1], r->dir_z = ld[2];
                    r->tnear = 0, r->tfar = tf, r->mask = ~0u;
                }
            rtcOccluded1M(scene, &shadow_ctx, rays, (unsigned)nr, sizeof(struct RTCRay));
            for (int q = 0; q < nr; ++q) blocked += rays[q].tfar < 0; /* occluded: -inf */
            out[(size_t)y * P.w + x] = (float)blocked / total;
        }
        free(rays);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.6f\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    rtcReleaseScene(scene);
    rtcReleaseDevice(dev);
    f = fopen(argv[2], "wb");
    if (!f || fwrite(out, sizeof(float), (size_t)P.w * P.h, f) != (size_t)P.w * P.h) return 1;
    fclose(f);
    return 0;
}
