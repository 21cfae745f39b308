"""Shared fixtures: ground truth by Embree, and the node run the way the CLI runs it."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests/scenes.py, tests/usd_builders.py

from mdi_comp.metrics import compare, interior_pixels  # noqa: E402
from mdi_comp.pipeline import RenderOptions, render_scene  # noqa: E402

# Small images keep the default suite fast; the figures are per interior pixel.
TEST_RESOLUTION = (160, 96)


@pytest.fixture(scope="session")
def truth_cache():
    return {}


@pytest.fixture
def measure(truth_cache):
    """measure(name, scene, **options) -> (figures, result, truth) for the scene's first light,
    with the truth (256 stratified shadow rays over the light's true shape, 2x2 primary rays a
    pixel; ``truth_rays=(spp, subpixel)`` for others) cached per scene name, resolution and
    truth rays for the session. ``options`` are RenderOptions' (160 x 96, 2 threads unless
    given)."""
    gt = pytest.importorskip("mdi_comp.groundtruth")
    pytest.importorskip("embreex")

    def run(name, scene, light=0, truth_rays=(256, 2), **options):
        opts = RenderOptions(**{"resolution": TEST_RESOLUTION, "threads": 2, **options})
        result = render_scene(scene, opts)
        key = (name, light, opts.resolution, truth_rays)
        if key not in truth_cache:
            spp, subpixel = truth_rays
            truth_cache[key] = gt.trace_shadow(scene, result.view, scene.lights[light], spp=spp,
                                               subpixel=subpixel)
        truth = truth_cache[key]
        ours = result.lights[light].flat
        figures = compare(ours, truth["shadow"], interior_pixels(result.alpha, truth["interior"]))
        return figures, result, truth

    return run


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
