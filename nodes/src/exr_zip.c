/* exr_zip.c: OpenEXR's ZIP(S) pre-pass over many deep scanlines at once, for the Python deep
 * writer (mdi_comp/exr_deep.py), which then deflates each line: numpy gathering each line's
 * channel slices, and reordering them, spent more time in the GIL than the compression. And
 * its reverse for the reader, which inflates each chunk first (and RLE, decoded here). */
#include <stdlib.h>
#include <string.h>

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

/* ---- the reader's side --------------------------------------------------------------------- */

/* OpenEXR's RLE: a signed count byte, then -count literal bytes, or one byte repeated count + 1
 * times. Returns 0 unless it makes exactly n bytes from exactly m. */
static int rle_decode(const uint8_t *in, int64_t m, uint8_t *out, int64_t n) {
    int64_t i = 0, o = 0;
    while (i < m) {
        int count = (int8_t)in[i++];
        if (count < 0) {
            if (i - count > m || o - count > n) return 0;
            memcpy(out + o, in + i, (size_t)-count);
            i -= count;
            o -= count;
        } else {
            if (i >= m || o + count + 1 > n) return 0;
            memset(out + o, in[i++], (size_t)count + 1);
            o += count + 1;
        }
    }
    return o == n;
}

/* The predictor and the reorder undone: `in` (n bytes, predicted) into `out` as laid out. */
static void unzip_bytes(uint8_t *in, int64_t n, uint8_t *out) {
    for (int64_t i = 1; i < n; ++i) in[i] = (uint8_t)(in[i - 1] + in[i] - 128);
    int64_t half = (n + 1) / 2;
    for (int64_t i = 0; i < n / 2; ++i) {
        out[2 * i] = in[i];
        out[2 * i + 1] = in[half + i];
    }
    if (n % 2) out[n - 1] = in[half - 1];
}

/* Chunk k's lines' channel runs, from its laid-out bytes, into the channels. */
static void scatter_chunk(const uint8_t *src, const int64_t *line_start, int64_t l0, int64_t l1,
                          const int32_t *size, int nchannels, uint8_t *const *channel) {
    for (int64_t l = l0; l < l1; ++l) {
        int64_t count = line_start[l + 1] - line_start[l];
        for (int c = 0; c < nchannels; ++c) {
            int64_t run = count * size[c];
            memcpy(channel[c] + line_start[l] * size[c], src, (size_t)run);
            src += run;
        }
    }
}

mdi_status mdi_exr_unzip_chunks(const uint8_t *const *chunk, const int64_t *chunk_bytes,
                                const uint8_t *form, const int64_t *chunk_line, int64_t nchunks,
                                const int64_t *line_start, const int32_t *size, int nchannels,
                                uint8_t *const *channel, int nthreads) {
    if (nchunks < 0 || nchannels < 0 ||
        (nchunks > 0 && (!chunk || !chunk_bytes || !form || !chunk_line || !line_start)))
        return MDI_ERR_ARGUMENT;
    int64_t item = 0, biggest = 0;
    for (int c = 0; c < nchannels; ++c) {
        if (!channel[c] || size[c] <= 0) return MDI_ERR_ARGUMENT;
        item += size[c];
    }
    for (int64_t k = 0; k < nchunks; ++k) {
        int64_t l0 = chunk_line[k], l1 = chunk_line[k + 1];
        if (l1 < l0 || l0 < 0 || form[k] > 2 || chunk_bytes[k] < 0 || (chunk_bytes[k] && !chunk[k]))
            return MDI_ERR_ARGUMENT;
        for (int64_t l = l0; l < l1; ++l)
            if (line_start[l + 1] < line_start[l] || line_start[l] < 0) return MDI_ERR_ARGUMENT;
        int64_t want = (line_start[l1] - line_start[l0]) * item;
        if (form[k] != 2 && chunk_bytes[k] != want) return MDI_ERR_ARGUMENT;
        biggest = want > biggest ? want : biggest;
    }
    int bad = 0, nomem = 0;
#pragma omp parallel num_threads(mdi_threads(nthreads))
    {
        /* Two scratch lines of the biggest chunk: the coded bytes worked on, then laid out. */
        uint8_t *work = (uint8_t *)malloc((size_t)(2 * biggest + 1));
        if (!work) {
#pragma omp atomic write
            nomem = 1;
        }
#pragma omp for schedule(dynamic, 4) reduction(| : bad)
        for (int64_t k = 0; k < nchunks; ++k) {
            if (!work) continue;
            int64_t l0 = chunk_line[k], l1 = chunk_line[k + 1];
            int64_t want = (line_start[l1] - line_start[l0]) * item;
            const uint8_t *laid = chunk[k];
            if (form[k] != 0) {
                uint8_t *coded = work, *out = work + biggest;
                if (form[k] == 2) {
                    if (!rle_decode(chunk[k], chunk_bytes[k], coded, want)) {
                        bad = 1;
                        continue;
                    }
                } else if (want) {
                    memcpy(coded, chunk[k], (size_t)want);
                }
                unzip_bytes(coded, want, out);
                laid = out;
            }
            scatter_chunk(laid, line_start, l0, l1, size, nchannels, channel);
        }
        free(work);
    }
    return nomem ? MDI_ERR_MEMORY : bad ? MDI_ERR_ARGUMENT : MDI_OK;
}
