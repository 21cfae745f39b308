"""Light MDIs from the camera's deep samples alone (image-based casters), against ground truth.

Measured (160 x 96, 36 rays): where the camera sees the whole caster (a box under a rect light)
the warped MDI is as good as the geometry's (MAE 0.0021 against 0.0018); where it does not (the
back of a canopy, an occluder half out of frame) light leaks through what it never saw (foliage:
MAE 0.030, leaks 1.9 %; a plate half out of frame: leaks 0.5 %).
"""

from __future__ import annotations

import numpy as np
import scenes

from mdi_comp.node import NodeSettings, shadow_aov
from mdi_comp.warp import mdis_from_deep, surfel_triangles


def _warped(measure, name, scene):
    figures, result, truth = measure(name, scene)
    (mdi, info), = mdis_from_deep(result.fragments, result.view, scene.lights[:1], nthreads=2)
    flat, _ = shadow_aov(mdi, info["model"], result.fragments, result.view, NodeSettings(), 2)
    from mdi_comp.metrics import compare, interior_pixels

    return figures, compare(flat, truth["shadow"], interior_pixels(result.alpha,
                                                                     truth["interior"]))


def test_caster_in_view_matches_the_geometry(measure):
    geo, warped = _warped(measure, "box_under_rect", scenes.box_under_rect())
    assert warped["mae"] <= geo["mae"] + 0.003 and warped["leak_rate"] <= 0.002


def test_unseen_casters_leak_as_documented(measure):
    geo, warped = _warped(measure, "foliage", scenes.foliage())
    assert warped["mae"] > geo["mae"]  # the back of the canopy was never seen
    assert warped["mae"] <= 0.05 and warped["leak_rate"] <= 0.05


def test_surfels_cover_the_camera_samples(measure):
    _, result, _ = measure("box_under_rect", scenes.box_under_rect())
    frags = result.fragments
    tris = surfel_triangles(frags, result.view)
    m = int(frags.valid.sum())
    assert tris.shape == (2 * m, 3, 3) and np.isfinite(tris).all()
    # Each surfel lies on its sample's tangent plane, around the sample.
    p = frags.position[frags.valid]
    n = frags.normal[frags.valid]
    first = tris[:m]
    off = first - p[:, None, :]
    assert np.abs(np.einsum("mvk,mk->mv", off, n)).max() < 1e-3 * np.abs(p).max()
    centre = 0.5 * (first[:, 0] + first[:, 2])  # the diagonal a-c of the quad
    assert np.linalg.norm(centre - p, axis=1).max() < np.linalg.norm(off, axis=2).max()
