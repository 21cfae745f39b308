/* mesh.c: a mesh's triangles placed in the world, once per instance: every corner moved by the
 * instance's affine transform (in double, stored as float), the corners' order reversed where
 * the transform mirrors (so the winding stays the mesh's), and each triangle marked finite or
 * not (a NaN or an overflow in any of its nine coordinates). */
#include <math.h>

#include "internal.h"

/* Point p under the row-vector affine transform m, stored as floats in o[0..2]; 1 when all three
 * are finite. */
static inline int place_corner(const double *p, const double *m, float *o) {
    int ok = 1;
    for (int a = 0; a < 3; ++a) {
        double x = p[0] * m[a] + p[1] * m[4 + a] + p[2] * m[8 + a] + m[12 + a];
        o[a] = (float)x;
        ok &= isfinite(o[a]) != 0;
    }
    return ok;
}

mdi_status mdi_place_triangles(const double *points, int64_t npoints, const int64_t *tri,
                               int64_t ntri, const double *mats, const uint8_t *flip, int64_t ninst,
                               float *out, uint8_t *finite, int nthreads) {
    if (npoints < 0 || ntri < 0 || ninst < 0) return MDI_ERR_ARGUMENT;
    if (ntri == 0 || ninst == 0) return MDI_OK;
    if (!points || !tri || !mats || !flip || !out || !finite) return MDI_ERR_ARGUMENT;
    int64_t bad = 0;
#pragma omp parallel for schedule(static) reduction(| : bad) num_threads(mdi_threads(nthreads))
    for (int64_t i = 0; i < 3 * ntri; ++i) bad |= tri[i] < 0 || tri[i] >= npoints;
    if (bad) return MDI_ERR_ARGUMENT;
#pragma omp parallel for collapse(2) schedule(static) num_threads(mdi_threads(nthreads))
    for (int64_t k = 0; k < ninst; ++k)
        for (int64_t t = 0; t < ntri; ++t) {
            const double *m = mats + 16 * k;
            const int64_t *v = tri + 3 * t;
            float *o = out + 9 * (k * ntri + t);
            int ok = 1;
            for (int c = 0; c < 3; ++c)
                ok &= place_corner(points + 3 * v[flip[k] ? 2 - c : c], m, o + 3 * c);
            finite[k * ntri + t] = (uint8_t)ok;
        }
    return MDI_OK;
}
