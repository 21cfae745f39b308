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
    pixel) cached per scene name for the session."""
    gt = pytest.importorskip("mdi_comp.groundtruth")
    pytest.importorskip("embreex")

    def run(name, scene, light=0, **options):
        opts = RenderOptions(resolution=TEST_RESOLUTION, threads=2, **options)
        result = render_scene(scene, opts)
        key = (name, light)
        if key not in truth_cache:
            truth_cache[key] = gt.trace_shadow(scene, result.view, scene.lights[light], spp=256,
                                               subpixel=2)
        truth = truth_cache[key]
        ours = result.lights[light].flat
        figures = compare(ours, truth["shadow"], interior_pixels(result.alpha, truth["interior"]))
        return figures, result, truth

    return run


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
