/* exr_zip.c: OpenEXR's ZIP(S) pre-pass over many scanlines at once, for the Python deep writer
 * (mdi_comp/exr_deep.py), which then deflates each line: numpy per line spent more time in the
 * GIL than the compression itself. */
#include <stdlib.h>

#include "internal.h"

/* One line: bytes 0, 2, 4 ... then 1, 3, 5 ... (OpenEXR's reorder), then each byte replaced by
 * its difference from the one before plus 128, modulo 256 (its predictor). */
static void predict_line(const uint8_t *in, int64_t n, uint8_t *out) {
    if (n <= 0) return;
    int64_t half = (n + 1) / 2;
    for (int64_t i = 0; i < half; ++i) out[i] = in[2 * i];
    for (int64_t i = half; i < n; ++i) out[i] = in[2 * (i - half) + 1];
    uint8_t prev = out[0];
    for (int64_t i = 1; i < n; ++i) {
        uint8_t cur = out[i];
        out[i] = (uint8_t)(cur - prev + 128);
        prev = cur;
    }
}

mdi_status mdi_exr_zip_predict(const uint8_t *in, const int64_t *offsets, int64_t nlines,
                               uint8_t *out, int nthreads) {
    if (nlines < 0 || (nlines > 0 && (!in || !offsets || !out))) return MDI_ERR_ARGUMENT;
    for (int64_t l = 0; l < nlines; ++l)
        if (offsets[l + 1] < offsets[l] || offsets[l] < 0) return MDI_ERR_ARGUMENT;
#pragma omp parallel for schedule(dynamic, 16) num_threads(mdi_threads(nthreads))
    for (int64_t l = 0; l < nlines; ++l)
        predict_line(in + offsets[l], offsets[l + 1] - offsets[l], out + offsets[l]);
    return MDI_OK;
}
