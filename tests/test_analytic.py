"""The node against closed-form shadows.

1. A straight edge ``h`` above the ground under a distant light straight overhead: the penumbra
   is the disk-segment profile of the sun's disk, 2 h tan(alpha) wide (alpha = half-angle).
2. A box over the ground under a rect light of the same width: beside the box the occluded
   fraction of the light falls linearly, as similar triangles give it.
Receivers are read through an orthographic camera between the occluder and the ground.
"""

from __future__ import annotations

import numpy as np
import pytest
import scenes

from mdi_comp.camera import make_view
from mdi_comp.pipeline import RenderOptions, render_scene
from mdi_comp.scene import Camera


def ortho_down(center_x, height, width_units, depth_units, nx, ny):
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = [1, 0, 0], [0, 0, -1], [0, 1, 0]
    m[3, :3] = [center_x, height, 0.0]
    cam = Camera("/cam", m, "orthographic", horizontal_aperture=10 * width_units,
                 vertical_aperture=10 * depth_units, clipping_range=(0.01, 100.0))
    return cam, make_view(cam, nx, ny)


def disk_segment(s):
    """Occluded fraction of a unit disk by the half-plane x < s (|s| <= 1 inside the rim)."""
    s = np.clip(s, -1.0, 1.0)
    return 1.0 - (np.arccos(s) - s * np.sqrt(1.0 - s * s)) / np.pi


def test_straight_edge_penumbra_matches_disk_profile():
    h, angle = 10.0, 10.0
    plate = scenes.quad([-20, h, -20], [0, h, -20], [0, h, 20], [-20, h, 20])
    sun = scenes.distant("sun", (0.0, 1.0, 1e-9), angle)
    cam, view = ortho_down(0.0, 5.0, 4.0, 0.25, 256, 16)
    scene = scenes.make_scene(scenes.ground(40) + plate, cam, [sun])
    res = render_scene(scene, RenderOptions(resolution=(256, 16), threads=2, samples=64))
    profile = res.lights[0].flat[4:12].mean(axis=0)
    x = -2.0 + (np.arange(256) + 0.5) / 256 * 4.0
    half_width = h * np.tan(np.radians(angle / 2))  # 2 h tan(alpha) in all
    # The light's disk seen from x: the plate's edge covers it where the edge lies at s < x.
    expected = disk_segment(-x / half_width)
    assert np.abs(profile - expected).max() < 0.08
    assert np.abs(profile - expected).mean() < 0.02
    # 10 % .. 90 % width of the ramp against the analytic one (1.19 units). The method widens
    # it by the footprint's box (one MDI pixel, 80 / 1022 units) and by rounding the plate's
    # depth to a bucket boundary (up to D tan(alpha) a side, D = 10 / 32): at most 0.13.
    def width(p):
        return x[np.argmax(p < 0.1)] - x[np.argmax(p < 0.9)]

    assert width(expected) == pytest.approx(1.19, abs=0.01)
    assert abs(width(profile) - width(expected)) <= 80 / 1022 + 2 * (10 / 32) * np.tan(
        np.radians(angle / 2))


def test_box_beside_rect_light_is_linear():
    top, light_h, half = 5.0, 16.0, 2.0
    tris = scenes.ground(40) + scenes.box((0, 4, 0), (4, 2, 4))
    lt = scenes.rect("area", (0.0, light_h, 0.0), (0.0, 0.0, 0.0), 2 * half, 2 * half)
    cam, view = ortho_down(3.0, 2.5, 2.0, 0.25, 128, 16)
    scene = scenes.make_scene(tris, cam, [lt])
    res = render_scene(scene, RenderOptions(resolution=(128, 16), threads=2, samples=64))
    profile = res.lights[0].flat[4:12].mean(axis=0)
    x = 2.0 + (np.arange(128) + 0.5) / 128 * 2.0
    # Rays toward light points xl <= x - (x - 2) * light_h / top pass the box's top edge.
    threshold = x - (x - half) * light_h / top
    expected = np.clip((threshold + half) / (2 * half), 0.0, 1.0)
    inner = slice(8, 120)
    assert np.abs(profile[inner] - expected[inner]).mean() < 0.03
    assert np.abs(profile[inner] - expected[inner]).max() < 0.12
