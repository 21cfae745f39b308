"""``mdi-comp shadow``: the AOVs from files alone (MDIs + camera deep EXR) match the stage run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scenes
from click.testing import CliRunner
from test_deep import fragment_samples, write_foreign, write_samples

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


def test_a_crop_renders_aovs_that_line_up_with_its_plate(runs, tmp_path):
    """A renderer's crop (a data window inside the display window, OpenEXR's camera matrices
    of the full frame): both AOVs carry its windows and standard attributes, and their pixels
    are the full frame's there."""
    import OpenImageIO as oiio

    result = runs["fence"]
    mdis, _ = write_inputs(result, tmp_path)
    counts, channels = fragment_samples(result.fragments)
    h, w = counts.shape
    x0, y0, x1, y1 = 20, 10, 99, 61
    inside = np.zeros((h, w), bool)
    inside[y0:y1 + 1, x0:x1 + 1] = True
    keep = np.repeat(inside.reshape(-1), counts.reshape(-1))
    crop = tmp_path / "crop.exr"
    write_samples(crop, result.view, np.where(inside, counts, 0)[y0:y1 + 1, x0:x1 + 1],
                  {k: v[keep] for k, v in channels.items()}, dataWindow=((x0, y0), (x1, y1)),
                  displayWindow=((0, 0), (w - 1, h - 1)), pixelAspectRatio=1.0,
                  screenWindowCenter=np.array([0.25, -0.5], np.float32))
    out, dout = tmp_path / "shadow.exr", tmp_path / "deep_shadow.exr"
    res = invoke("--mdi", mdis[0], "--deep", crop, "-o", out, "--deep-output", dout,
                 "--samples", 16)
    assert res.exit_code == 0, repr(res.exception)
    name = f"shadow.{result.lights[0].light.name}"
    flat = oiio.ImageBuf(str(out))
    for buf in (flat, oiio.ImageBuf(str(dout))):
        spec = buf.spec()
        assert (spec.x, spec.y, spec.width, spec.height) == (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
        assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, w, h)
        assert spec.getattribute("screenWindowCenter") == (0.25, -0.5)
        assert np.allclose(np.asarray(spec.getattribute("worldToNDC")).reshape(4, 4),
                           result.view.exr_world_to_ndc(), atol=1e-6)
    flattened = oiio.ImageBufAlgo.flatten(oiio.ImageBuf(str(dout)))
    assert (flattened.roi.xbegin, flattened.roi.ybegin) == (x0, y0)
    chans = list(flat.spec().channelnames)
    deep_chans = list(flattened.spec().channelnames)
    assert np.abs(flattened.get_pixels(oiio.FLOAT)[..., deep_chans.index(name)]
                  - flat.get_pixels(oiio.FLOAT)[..., chans.index(name)]).max() < 1e-5
    # Against the whole frame's run of the same samples: a crop's pixels draw the whole frame's
    # random numbers (mdi_pixel_key), so they are its bits, but on the crop's edge, which
    # estimates its normals alone.
    whole = tmp_path / "whole.exr"
    write_samples(whole, result.view, counts, channels)
    res = invoke("--mdi", mdis[0], "--deep", whole, "-o", tmp_path / "full.exr", "--samples", 16)
    assert res.exit_code == 0, repr(res.exception)
    full = deep.read_flat_exr(str(tmp_path / "full.exr"))[0][name]
    cropped = deep.read_flat_exr(str(out))[0][name]
    assert cropped[1:-1, 1:-1].tobytes() == full[y0 + 1:y1, x0 + 1:x1].tobytes()
    assert np.abs(cropped[1:-1, 1:-1] - full[y0 + 2:y1 + 1, x0 + 1:x1]).max() > 0.1  # a row off


@pytest.mark.parametrize("settings, needle", [
    ({"samples": 5}, "mdi:settings:samples 5: must be a positive square"),
    ({"biasMin": 100.0}, "bias range [100.0,"),
])
def test_an_mdis_own_bad_setting_names_the_file_and_light(runs, tmp_path, settings, needle):
    result = runs["fence"]
    lr = result.lights[0]
    mdi = tmp_path / "mdi.exr"
    light = dataclasses.replace(lr.light, settings=settings)
    deep.write_mdi_exr(str(mdi), lr.mdi, dataclasses.replace(lr.model, light=light))
    _, cam = write_inputs(result, tmp_path)
    res = invoke("--mdi", mdi, "--deep", cam, "-o", tmp_path / "out.exr")
    assert isinstance(res.exception, MdiCompError)
    assert str(res.exception).startswith(f"{mdi}: {lr.light.path}: ")
    assert needle in str(res.exception) and "--" not in str(res.exception)


def test_light_from_an_empty_deep_file_is_refused(runs, tmp_path):
    import usd_builders as ub

    result = runs["fence"]
    fr = result.fragments
    empty = tmp_path / "empty.exr"
    deep.write_camera_deep(str(empty), dataclasses.replace(fr, nfrag=np.zeros_like(fr.nfrag)),
                           result.view)
    lights = ub.new_stage()
    ub.add_rect_light(lights, "/World/rect", center=(0.5, 5.0, 0.0), width=2.0, height=2.0)
    out = tmp_path / "out" / "shadow.exr"
    res = invoke("--deep", empty, "--light-from", ub.save(lights, tmp_path / "lights.usda"),
                 "-o", out)
    assert isinstance(res.exception, MdiCompError)
    assert str(res.exception).startswith(f"{empty}: no deep samples")
    assert not out.parent.exists() or not any(out.parent.iterdir())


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
