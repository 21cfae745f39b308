/* exr_zip.c: OpenEXR's ZIP(S) pre-pass over many deep scanlines at once, for the Python deep
 * writer (mdi_comp/exr_deep.py), which then deflates each line: numpy gathering each line's
 * channel slices, and reordering them, spent more time in the GIL than the compression. */
#include <stdlib.h>

#include "internal.h"

/* OpenEXR's reorder puts a line's bytes 0, 2, 4 ... first, then 1, 3, 5 ...; channel runs of
 * even length keep their parity, so each run splits straight into the two halves (restrict:
 * the three never overlap, which lets the compiler vectorise the split). */
static void reorder_run(const uint8_t *restrict in, int64_t n, uint8_t *restrict even,
                        uint8_t *restrict odd) {
    for (int64_t i = 0; i < n / 2; ++i) {
        even[i] = in[2 * i];
        odd[i] = in[2 * i + 1];
    }
}

/* The predictor: each byte replaced by its difference from the one before plus 128, mod 256.
 * Last byte first, so that each reads its predecessor before that is replaced: no carried
 * value, and the loop vectorises. */
static void predict(uint8_t *line, int64_t n) {
    for (int64_t i = n - 1; i >= 1; --i) line[i] = (uint8_t)(line[i] - line[i - 1] + 128);
}

static void zip_line(const uint8_t *const *channel, const int32_t *size, int nchannels,
                     int64_t first, int64_t count, uint8_t *out, int64_t nbytes) {
    uint8_t *even = out, *odd = out + nbytes / 2;
    for (int c = 0; c < nchannels; ++c) {
        int64_t run = count * size[c];
        reorder_run(channel[c] + first * size[c], run, even, odd);
        even += run / 2;
        odd += run / 2;
    }
    predict(out, nbytes);
}

mdi_status mdi_exr_zip_lines(const uint8_t *const *channel, const int32_t *size, int nchannels,
                             const int64_t *line_start, int64_t nlines, uint8_t *out,
                             int nthreads) {
    if (nlines < 0 || nchannels < 0 || (nlines > 0 && (!line_start || !out))) {
        return MDI_ERR_ARGUMENT;
    }
    int64_t item = 0;
    for (int c = 0; c < nchannels; ++c) {
        if (!channel[c] || size[c] <= 0 || size[c] % 2) return MDI_ERR_ARGUMENT;
        item += size[c];
    }
    for (int64_t l = 0; l < nlines; ++l)
        if (line_start[l + 1] < line_start[l] || line_start[l] < 0) return MDI_ERR_ARGUMENT;
#pragma omp parallel for schedule(dynamic, 16) num_threads(mdi_threads(nthreads))
    for (int64_t l = 0; l < nlines; ++l) {
        int64_t count = line_start[l + 1] - line_start[l];
        zip_line(channel, size, nchannels, line_start[l], count, out + line_start[l] * item,
                 count * item);
    }
    return MDI_OK;
}
