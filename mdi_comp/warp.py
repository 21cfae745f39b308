"""Light MDIs from the camera's deep samples alone: the paper's image-based objects (§1.1).

Each camera deep sample is a small surface element: the camera pixel's footprint on the sample's
tangent plane (shrunk to the sample's coverage), two triangles. Rasterised from each light, these
surfels make an MDI of everything the camera saw, and the node runs on it as on any other MDI.

Its limits, by construction: what the camera never saw casts no shadow (the far side of an object,
anything behind the camera or outside its frame, the underside of a canopy), so shadows from
off-screen casters are missing and thin casters seen edge-on lose their depth. Measured against
ground truth in ``tests/test_warp.py`` and reported in docs/results.md.
"""

from __future__ import annotations

import numpy as np

from .camera import View
from .fragments import Fragments
from .lights import light_model
from .mdi import MDI, build_mdi, fit_view, view_depths
from .pipeline import mdi_size
from .scene import Light

# A surfel corner reaches at most this many camera pixel widths from its sample (edge-on
# surfaces would otherwise stretch without bound), as the node's footprints do.
MAX_CORNER_REACH = 4.0


def surfel_triangles(frags: Fragments, view: View) -> np.ndarray:
    """(2M, 3, 3) float32 world-space triangles, two per valid camera sample."""
    valid = frags.valid
    ys, xs, _ = np.nonzero(valid)
    p = frags.position[valid].astype(np.float64)
    n = frags.normal[valid].astype(np.float64)
    cov = frags.coverage[valid].astype(np.float64)
    eye_dist = np.maximum(frags.depth[valid].astype(np.float64), 1e-9)
    left, right, bottom, top = view.window
    pixel = max((right - left) / view.width, (top - bottom) / view.height)
    reach = MAX_CORNER_REACH * pixel * (1.0 if view.orthographic else eye_dist)
    corners = []
    for dx, dy in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)):
        o, d = view.pixel_rays(xs + 0.5 + dx, ys + 0.5 + dy)
        den = np.einsum("ij,ij->i", d, n)
        safe = np.where(np.abs(den) > 1e-12, den, 1e-12)
        t = np.einsum("ij,ij->i", p - o, n) / safe
        q = o + t[:, None] * d
        e = q - p
        length = np.linalg.norm(e, axis=1)
        bad = ~np.isfinite(length) | (t <= 0)
        scale = np.where(length > reach, reach / np.maximum(length, 1e-300), 1.0)
        e = np.where(bad[:, None], 0.0, e * scale[:, None])
        corners.append(p + np.sqrt(cov)[:, None] * e)  # the covered part of the pixel
    a, b, c, d = corners
    tris = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
    return tris.astype(np.float32)


def mdis_from_deep(frags: Fragments, view: View, lights: list[Light],
                   resolution: int | None = None, buckets: int | None = None,
                   nthreads: int = 1) -> list[tuple[MDI, dict]]:
    """One (MDI, info) per light, built from the camera's samples; ``info`` as
    :func:`mdi_comp.deep.read_mdi_exr` gives it (name, path, model, light, settings).

    ``resolution`` and ``buckets`` are the command-line flags (None: not given); every light's
    are checked (:func:`mdi_comp.pipeline.mdi_size`) before any MDI is built."""
    sizes = [mdi_size(light, resolution, buckets) for light in lights]
    tris = surfel_triangles(frags, view)
    center = 0.5 * (tris.reshape(-1, 3).min(axis=0) + tris.reshape(-1, 3).max(axis=0))
    receivers = frags.position[frags.valid]
    out = []
    for light, (res, nb) in zip(lights, sizes, strict=True):
        model = light_model(light, center.astype(np.float64))
        mview = fit_view(model, tris, res, nthreads)
        mdi = build_mdi(tris, mview, nb, nthreads=nthreads,
                        receiver_depths=view_depths(mview, receivers))
        out.append((mdi, {"name": light.name, "path": light.path, "model": model,
                          "light": light, "settings": dict(light.settings)}))
    return out
