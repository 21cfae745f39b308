"""``mdi-comp shadow``: the AOVs from files alone (MDIs + camera deep EXR) match the stage run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scenes
from click.testing import CliRunner
from test_deep import write_foreign

from mdi_comp import deep
from mdi_comp.cli.shadow_cmd import shadow
from mdi_comp.errors import MdiCompError, UsageError
from mdi_comp.metrics import interior_pixels
from mdi_comp.pipeline import RenderOptions, render_scene

RES = (128, 80)


def render(scene_fn, **kw):
    return render_scene(scene_fn(**kw), RenderOptions(resolution=RES, mdi_resolution=384,
                                                      samples=16, threads=2))


@pytest.fixture(scope="module")
def runs():
    return {"fence": render(scenes.fence_under_rect), "foliage": render(scenes.foliage,
                                                                         leaves=600)}


def write_inputs(result, folder):
    """The stage run's MDIs and camera deep EXR, as ``mdi-comp STAGE --write-mdi`` writes them."""
    mdis = []
    for lr in result.lights:
        path = folder / f"mdi.{lr.light.name}.exr"
        deep.write_mdi_exr(str(path), lr.mdi, lr.model, {"mdi:frame": 7.0})
        mdis.append(str(path))
    cam = folder / "camera_deep.exr"
    deep.write_camera_deep(str(cam), result.fragments, result.view, {"mdi:frame": 7.0})
    return mdis, str(cam)


def invoke(*args):
    return CliRunner().invoke(shadow, [str(a) for a in args])


def interior(result):
    return interior_pixels(result.alpha, np.ones(result.alpha.shape, bool))


@pytest.mark.parametrize("which", ["fence", "foliage"])
def test_files_only_matches_stage_run(which, runs, tmp_path):
    result = runs[which]
    mdis, cam = write_inputs(result, tmp_path)
    out, dout, stats = tmp_path / "shadow.exr", tmp_path / "deep_shadow.exr", tmp_path / "s.json"
    args = [a for m in mdis for a in ("--mdi", m)]
    res = invoke(*args, "--deep", cam, "--output", out, "--deep-output", dout, "--samples", 16,
                 "--threads", 2, "--stats", stats)
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert res.output.split() == [str(out), str(dout)]
    channels, header = deep.read_flat_exr(str(out))
    lr = result.lights[0]
    name = f"shadow.{lr.light.name}"
    assert set(channels) == {"A", name}
    inside = interior(result)
    assert inside.sum() > 0.5 * inside.size
    diff = np.abs(channels[name] - lr.flat)
    assert diff[inside].mean() < 0.005
    assert np.allclose(channels["A"], result.alpha)
    assert np.allclose(header["worldToCamera"], result.view.exr_world_to_camera(), atol=1e-6)
    assert header["mdi:frame"] == 7.0
    # The deep AOV flattens to the same numbers.
    back, _ = deep.read_camera_deep(str(dout))
    assert np.array_equal(back.nfrag, result.fragments.nfrag)
    doc = json.loads(stats.read_text())
    assert doc["lights"][0]["name"] == lr.light.name and doc["seconds"]["total"] > 0
    assert doc["lights"][0]["receivers"] == lr.stats["receivers"]  # decided alike


def test_from_another_renderers_deep_file(runs, tmp_path):
    """A renderer's deep EXR (no normals, no positions, half alpha): positions on the pixel
    rays and normals from the neighbours still give the stage run's shadows."""
    result = runs["fence"]
    mdis, _ = write_inputs(result, tmp_path)
    cam = tmp_path / "renderer.exr"
    write_foreign(cam, result.fragments, result.view)
    out = tmp_path / "shadow.exr"
    res = invoke("--mdi", mdis[0], "--deep", cam, "-o", out, "--samples", 16)
    assert res.exit_code == 0, repr(res.exception)
    channels, _ = deep.read_flat_exr(str(out))
    lr = result.lights[0]
    diff = np.abs(channels[f"shadow.{lr.light.name}"] - lr.flat)
    assert diff[interior(result)].mean() < 0.02


def test_errors_write_nothing(runs, tmp_path):
    result = runs["fence"]
    mdis, cam = write_inputs(result, tmp_path)
    out = tmp_path / "out" / "shadow.exr"
    cases = [
        (["--mdi", cam, "--deep", cam], "not an MDI"),  # a camera deep given as an MDI
        (["--mdi", mdis[0], "--deep", mdis[0] + ".missing"], "no such file"),
        (["--mdi", mdis[0], "--mdi", mdis[0], "--deep", cam], "already given"),
        (["--mdi", mdis[0], "--deep", cam, "--samples", 35], "square"),
    ]
    for args, text in cases:
        res = invoke(*args, "--output", out, "--deep-output", tmp_path / "out" / "d.exr")
        assert res.exit_code != 0
        assert isinstance(res.exception, MdiCompError), res.exception
        msg = str(res.exception)
        assert text in msg and "\n" not in msg
        assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    res = invoke("--mdi", mdis[0], "--deep", cam, "--output", out, "--deep-output", out)
    assert isinstance(res.exception, MdiCompError) and "same file" in str(res.exception)
    res = invoke("--deep", cam, "--output", out)  # no --mdi and no --light-from
    assert isinstance(res.exception, UsageError) and "--mdi" in str(res.exception)


def test_light_from_usd_layer_warps_the_camera_samples(tmp_path):
    """`mdi-comp shadow --deep CAM.exr --light-from LIGHTS.usda`: no geometry, no MDI file; the
    lights come from a USD layer and their MDIs from the camera's deep samples."""
    import usd_builders as ub

    from mdi_comp.cli.main import main

    stage = ub.plane_box_rect(tmp_path / "s.usda", width=2.0, height=2.0,
                              light_center=(0.5, 5.0, 0.0), resolution=(96, 64))
    folder = tmp_path / "shot"
    assert main([stage, "--output-dir", str(folder), "--samples", "16"]) == 0
    lights = ub.new_stage()
    ub.add_rect_light(lights, "/World/rect", center=(0.5, 5.0, 0.0), width=2.0, height=2.0)
    lights_path = ub.save(lights, tmp_path / "lights.usda")
    out = tmp_path / "warped.exr"
    assert main(["shadow", "--deep", str(folder / "s.camera_deep.exr"), "--light-from",
                 lights_path, "--output", str(out), "--samples", "16"]) == 0
    from mdi_comp.exr import read_flat

    warped, _ = read_flat(str(out))
    stage_aov, _ = read_flat(str(folder / "s.shadow.exr"))
    full = stage_aov["A"] > 0.999
    assert warped["shadow.rect"].max() > 0.5  # the box the camera sees casts its shadow
    assert abs(warped["shadow.rect"] - stage_aov["shadow.rect"])[full].mean() < 0.02


def test_a_seed_past_32_bits_reaches_every_header_exactly(tmp_path):
    """EXR int attributes are 32-bit: a larger --seed is kept as its decimal string in every
    file (the flat AOV, the MDI and both deep files), never wrapped; every file names the stage."""
    import usd_builders as ub

    from mdi_comp.cli.main import main
    from mdi_comp.deep import _probe

    stage = ub.plane_box_rect(tmp_path / "s.usda", width=2.0, height=2.0,
                              light_center=(0.5, 5.0, 0.0), resolution=(32, 24))
    folder = tmp_path / "shot"
    assert main([stage, "--output-dir", str(folder), "--samples", "4", "--seed",
                 "5000000000", "-q"]) == 0
    files = sorted(folder.glob("*.exr"))
    assert len(files) == 4
    for path in files:
        attrs = _probe(str(path)).attrs
        assert attrs["mdi:seed"] == ("string", b"5000000000"), path.name
        assert attrs["mdi:stage"][1].decode().endswith("s.usda"), path.name
