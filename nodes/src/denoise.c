/* denoise.c: the paper's planned wavelet post-process (§5) for penumbra noise: an edge-aware
 * a-trous wavelet filter (Dammertz et al. 2010) over the shadow AOV, guided by the camera depth
 * and normal of each pixel's nearest fragment, so that penumbrae smooth while shadows stay on
 * their own surfaces. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

static const double B3[5] = {1.0 / 16, 4.0 / 16, 6.0 / 16, 4.0 / 16, 1.0 / 16};

/* One a-trous pass at `step`, rows [y0, y1) of dst from src. */
static void atrous_pass(const float *src, float *dst, const float *alpha, const float *depth,
                        const float *normal, int64_t w, int64_t h, int step, double sigma_depth,
                        double sigma_value, int64_t y0, int64_t y1) {
    for (int64_t y = y0; y < y1; ++y)
        for (int64_t x = 0; x < w; ++x) {
            int64_t p = y * w + x;
            if (!(alpha[p] > 0.0f)) {
                dst[p] = src[p];
                continue;
            }
            const float *np_ = normal + 3 * p;
            double zp = depth[p], sp = src[p], sum = 0.0, wsum = 0.0;
            for (int j = -2; j <= 2; ++j) {
                int64_t qy = y + (int64_t)j * step;
                if (qy < 0 || qy >= h) continue;
                for (int i = -2; i <= 2; ++i) {
                    int64_t qx = x + (int64_t)i * step;
                    if (qx < 0 || qx >= w) continue;
                    int64_t q = qy * w + qx;
                    if (!(alpha[q] > 0.0f)) continue;
                    const float *nq = normal + 3 * q;
                    double dn = np_[0] * nq[0] + np_[1] * nq[1] + np_[2] * nq[2];
                    if (dn <= 0.0) continue;
                    double dz = fabs(depth[q] - zp) / (sigma_depth * zp * step + 1e-12);
                    double ds = (src[q] - sp) / sigma_value;
                    double wn = pow(dn, 64.0);
                    double wgt = B3[i + 2] * B3[j + 2] * wn * exp(-dz - 0.5 * ds * ds);
                    sum += wgt * src[q];
                    wsum += wgt;
                }
            }
            dst[p] = wsum > 0 ? (float)(sum / wsum) : src[p];
        }
}

mdi_status mdi_denoise(const float *shadow, const float *alpha, const float *depth,
                       const float *normal, int64_t width, int64_t height, int iterations,
                       double sigma_depth, double sigma_value, float *out, int nthreads) {
    if (!shadow || !alpha || !depth || !normal || !out || width < 1 || height < 1 ||
        iterations < 0 || iterations > 8 || !(sigma_depth > 0) || !(sigma_value > 0))
        return MDI_ERR_ARGUMENT;
    size_t n = (size_t)(width * height);
    float *a = (float *)malloc(n * sizeof(float)), *b = (float *)malloc(n * sizeof(float));
    if (!a || !b) {
        free(a);
        free(b);
        return MDI_ERR_MEMORY;
    }
    memcpy(a, shadow, n * sizeof(float));
    int nt = mdi_threads(nthreads);
    for (int it = 0; it < iterations; ++it) {
        int step = 1 << it;
#pragma omp parallel for schedule(dynamic, 8) num_threads(nt)
        for (int64_t y = 0; y < height; ++y)
            atrous_pass(a, b, alpha, depth, normal, width, height, step, sigma_depth, sigma_value,
                        y, y + 1);
        float *t = a;
        a = b;
        b = t;
    }
    memcpy(out, a, n * sizeof(float));
    free(a);
    free(b);
    return MDI_OK;
}
