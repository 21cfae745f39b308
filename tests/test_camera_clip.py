"""The camera's clippingRange: geometry beyond the far plane is not seen (no receiver, no
coverage) yet still casts shadows, as UsdGeomCamera and a GL renderer's depth clip have it."""

from __future__ import annotations

import numpy as np
import usd_builders as ub

from mdi_comp.cli.main import main
from mdi_comp.exr import read_flat


def shot(path, far: float) -> str:
    """A camera 2 up looking along the ground (-Z); a 30-unit cube 45 to 75 away, under a low sun
    beyond it, throws its shadow over the whole ground in front of the camera."""
    stage = ub.new_stage()
    ub.add_mesh(stage, "/World/ground", [(-60, 0, 20), (60, 0, 20), (60, 0, -300),
                                         (-60, 0, -300)], [4], [0, 1, 2, 3])
    ub.add_box(stage, "/World/cube", center=(0.0, 15.0, -60.0), size=30.0)
    ub.add_camera(stage, "/World/camera", (0.0, 2.0, 0.0), (0.0, 0.0, -10.0),
                  clipping=(0.5, far))
    ub.add_distant_light(stage, "/World/sun", (0.0, 0.3, -1.0), 1.0)
    ub.add_render_settings(stage, "/World/camera", (64, 48))
    return ub.save(stage, path)


def render(stage, out) -> dict:
    assert main([str(stage), "-o", str(out), "--mdi-resolution", "512", "--samples", "4",
                 "--threads", "2"]) == 0
    return read_flat(str(out))[0]


def test_geometry_beyond_the_far_plane_is_not_seen_but_casts(tmp_path):
    seen = render(shot(tmp_path / "all.usda", 1000.0), tmp_path / "all.exr")
    clipped = render(shot(tmp_path / "clip.usda", 20.0), tmp_path / "clip.exr")
    kept = clipped["A"] > 0
    gone = (seen["A"] > 0) & ~kept
    assert kept.mean() > 0.2 and gone.mean() > 0.2  # the near ground stays, the rest is clipped
    assert clipped["shadow.sun"][~kept].max() == 0.0  # nothing beyond: no receiver
    full = kept & (clipped["A"] == 1.0)
    # The cube, beyond the far plane, still shades the ground the camera sees.
    assert np.array_equal(clipped["shadow.sun"][full], seen["shadow.sun"][full])
    assert clipped["shadow.sun"][full].min() > 0.99


def test_the_ground_truth_clips_at_the_far_plane_too(tmp_path):
    """The distributed ray tracer's primary rays see what the camera pass sees."""
    import pytest

    pytest.importorskip("embreex")
    from mdi_comp.camera import make_view
    from mdi_comp.fragments import camera_fragments
    from mdi_comp.groundtruth import _primary_block, _Tracer
    from mdi_comp.stage import read_scene

    scene = read_scene(shot(tmp_path / "clip.usda", 20.0))
    view = make_view(scene.camera, 64, 48)
    frags = camera_fragments(scene.triangles, scene.colors, view, 4, 4, 2)
    hits = _primary_block(_Tracer(scene.triangles), view, 0, 48, 4)
    covered = hits["mask"].reshape(48, 64, 16).mean(axis=2)
    assert np.abs(covered - frags.alpha).max() <= 1.0 / 16 + 1e-6
    assert (covered == 0).mean() > 0.2
