"""Deep EXR headers that would give a traceback or a useless result are refused in one line naming
the file and the attribute (``deep_headers._check_camera_header`` / ``_check_mdi_header``); the
warped MDIs of ``mdi-comp shadow --light-from`` are sized and checked as a stage render's."""

from __future__ import annotations

import dataclasses
import struct
import warnings

import numpy as np
import pytest
import scenes
from click.testing import CliRunner
from test_cli import run_cli
from test_deep import fragment_samples, write_samples

from mdi_comp import deep, deep_headers, memory, schema, warp
from mdi_comp.errors import MdiCompError
from mdi_comp.pipeline import RenderOptions, mdi_size, render_scene
from mdi_comp.scene import Light
from mdi_comp.warp import mdis_from_deep

NAN, INF = float("nan"), float("inf")


@pytest.fixture(scope="module")
def shot():
    """A box on a ground plane under a rect light (perspective MDI) and a sun (parallel MDI)."""
    scene = scenes.box_under_rect()
    scene.lights.append(scenes.distant("sun", np.array([0.3, 1.0, 0.2]), 1.0))
    return render_scene(scene, RenderOptions(resolution=(48, 32), mdi_resolution=64, threads=2))


def refused(fn, path) -> str:
    """The one-line MdiCompError of ``fn(path)``, raised with no warning on the way."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MdiCompError) as exc:
            fn(str(path))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{path}: "), msg
    return msg


def light_result(shot, kind: str):
    return next(lr for lr in shot.lights if lr.light.kind == kind)


# ------------------------------------------------------------------------------- camera deep


def m44f(value) -> np.ndarray:
    return np.full((4, 4), value, np.float32)


@pytest.mark.parametrize("key, value, needle", [
    ("worldToCamera", m44f(0.0), "worldToCamera is a singular matrix"),
    ("worldToCamera", m44f(NAN), "worldToCamera has NaN or infinite entries"),
    ("worldToCamera", m44f(INF), "worldToCamera has NaN or infinite entries"),
    ("worldToCamera", "identity", "worldToCamera is 'identity': expected a 4x4 matrix"),
    ("worldToNDC", m44f(0.0), "worldToNDC is no camera projection"),
    ("worldToNDC", m44f(NAN), "worldToNDC has NaN or infinite entries"),
    ("worldToNDC", m44f(INF), "worldToNDC has NaN or infinite entries"),
    ("mdi:cameraToWorld", np.zeros((4, 4)), "mdi:cameraToWorld is a singular matrix"),
    ("mdi:near", NAN, "mdi:near is nan: expected a finite number"),
    ("mdi:near", "x", "mdi:near is 'x': expected a number"),
    ("mdi:far", 0.0, "mdi:far is 0.0: expected more than mdi:near"),
    ("mdi:windowMin", np.array([5.0, 5.0]), "mdi:windowMax is"),
    ("mdi:windowMax", np.array([NAN, 1.0]), "mdi:windowMax is [nan, 1.]: expected finite"),
    ("mdi:alpha", "plus", "mdi:alpha is 'plus': expected 'over'"),
    ("mdi:fragmentSlots", 100000, "mdi:fragmentSlots is 100000: expected an int in [1, 64]"),
    ("screenWindowWidth", np.array([0.0], np.float32), "screenWindowWidth is 0.0: expected a "
     "number > 0"),
    ("screenWindowCenter", np.array([NAN, 0.0], np.float32), "screenWindowCenter is [nan, 0.]"),
])
def test_a_bad_camera_header_is_refused(shot, tmp_path, key, value, needle):
    path = tmp_path / "cam.exr"
    deep.write_camera_deep(str(path), shot.fragments, shot.view, {key: value})
    assert needle in refused(deep.read_camera_deep, path)


@pytest.mark.parametrize("key, value, needle", [
    ("worldToCamera", m44f(0.0), "worldToCamera is a singular matrix"),
    ("worldToNDC", m44f(0.0), "worldToNDC is no camera projection"),
    ("worldToNDC", np.diag([1.0, 1.0, 1.0, 0.0]).astype(np.float32),
     "worldToNDC is no camera projection"),
    ("worldToNDC", m44f(INF), "worldToNDC has NaN or infinite entries"),
])
def test_another_renderers_bad_camera_matrices_are_refused(shot, tmp_path, key, value, needle):
    """No exact ``mdi:*`` camera: the view comes from the two matrices alone."""
    counts, channels = fragment_samples(shot.fragments)
    path = tmp_path / "renderer.exr"
    write_samples(path, shot.view, counts, channels, **{key: value})
    assert needle in refused(deep.read_camera_deep, path)


def test_another_renderers_good_matrices_still_read(shot, tmp_path):
    counts, channels = fragment_samples(shot.fragments)
    path = tmp_path / "renderer.exr"
    write_samples(path, shot.view, counts, channels)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        frags, view = deep.read_camera_deep(str(path))
    assert np.allclose(view.camera_to_world, shot.view.camera_to_world, atol=1e-5)
    assert np.array_equal(frags.nfrag, shot.fragments.nfrag)


@pytest.mark.parametrize("field, channel", [("position", "P.X"), ("normal", "N.X")])
@pytest.mark.parametrize("value", [NAN, INF])
def test_non_finite_positions_and_normals_are_refused(shot, tmp_path, field, channel, value):
    fr = shot.fragments
    bad = getattr(fr, field).copy()
    bad[fr.valid] = np.where(np.arange(int(fr.valid.sum()))[:, None] % 50 == 7, value,
                             bad[fr.valid])
    path = tmp_path / "cam.exr"
    deep.write_camera_deep(str(path), dataclasses.replace(fr, **{field: bad}), shot.view)
    msg = refused(deep.read_camera_deep, path)
    assert f"with a non-finite {channel} (the first at pixel" in msg


def patched_int(path, out, name: str, value: int) -> None:
    """``path`` copied to ``out`` with the int attribute ``name`` set to ``value``."""
    data = path.read_bytes()
    key = name.encode() + b"\0int\0" + struct.pack("<i", 4)
    at = data.index(key) + len(key)
    out.write_bytes(data[:at] + struct.pack("<i", value) + data[at + 4:])


@pytest.mark.parametrize("reader", ["camera", "mdi"])
def test_a_negative_chunk_count_or_a_cut_chunk_table_is_refused(shot, tmp_path, reader):
    good = tmp_path / "good.exr"
    if reader == "camera":
        deep.write_camera_deep(str(good), shot.fragments, shot.view)
        read = deep.read_camera_deep
    else:
        lr = light_result(shot, "rect")
        deep.write_mdi_exr(str(good), lr.mdi, lr.model)
        read = deep.read_mdi_exr
    neg = tmp_path / "negative.exr"
    patched_int(good, neg, "chunkCount", -1)
    assert refused(read, neg).endswith("corrupt EXR header: chunkCount is -1")
    table_at = deep._probe(str(good)).table_at
    for cut in (table_at + 5, table_at + 8 * 3 + 5):  # within the table, mid-entry
        short = tmp_path / f"cut{cut}.exr"
        short.write_bytes(good.read_bytes()[:cut])
        assert "truncated" in refused(read, short)


# --------------------------------------------------------------------------------- light MDIs


MDI_CASES = [
    ("mdi:bucketSize", 0.0, "mdi:bucketSize is 0.0: expected a number > 0"),
    ("mdi:bucketSize", -1.0, "mdi:bucketSize is -1.0: expected a number > 0"),
    ("mdi:bucketSize", NAN, "mdi:bucketSize is nan: expected a finite number"),
    ("mdi:bucketSize", INF, "mdi:bucketSize is inf: expected a finite number"),
    ("mdi:bucketSize", 1e307, "mdi:bucketSize is 1e+307: the buckets end past"),
    ("mdi:bucketSize", "big", "mdi:bucketSize is 'big': expected a number"),
    ("mdi:bucketBase", NAN, "mdi:bucketBase is nan: expected a finite number"),
    ("mdi:buckets", 0, "mdi:buckets is 0: expected 32 or 64"),
    ("mdi:buckets", 16, "mdi:buckets is 16: expected 32 or 64"),
    ("mdi:buckets", "32", "mdi:buckets is '32': expected an int"),
    ("mdi:buckets", 32.0, "mdi:buckets is 32.0: expected an int"),
    ("mdi:lightKind", "laser", "mdi:lightKind is 'laser': expected 'distant' or"),
    ("mdi:lightKind", "", "mdi:lightKind is '': expected 'distant' or"),
    ("mdi:projection", "fisheye", "mdi:projection is 'fisheye': expected 'perspective' or"),
    ("mdi:depth", "weird", "mdi:depth is 'weird': expected"),
    ("mdi:pixelSize", np.zeros(2), "mdi:pixelSize is [0., 0.]: expected numbers > 0"),
    ("mdi:pixelSize", -np.ones(2), "mdi:pixelSize is [-1., -1.]: expected numbers > 0"),
    ("mdi:pixelSize", np.full(2, NAN), "mdi:pixelSize is [nan, nan]: expected finite numbers"),
    ("mdi:pixelSize", "1", "mdi:pixelSize is '1': expected 2 numbers"),
    ("mdi:windowOrigin", 1.0, "mdi:windowOrigin is 1.0: expected 2 numbers"),
    ("mdi:windowOrigin", np.full(2, NAN), "mdi:windowOrigin is [nan, nan]: expected finite"),
    ("mdi:worldToLight", "identity", "mdi:worldToLight is 'identity': expected a 4x4 matrix"),
    ("mdi:worldToLight", np.zeros((4, 4)), "mdi:worldToLight is a singular matrix"),
    ("mdi:worldToLight", np.full((4, 4), NAN), "mdi:worldToLight has NaN or infinite entries"),
    ("mdi:lightAngle", "x", "mdi:lightAngle is 'x': expected a number"),
    ("mdi:lightAngle", NAN, "mdi:lightAngle is nan: expected a finite number"),
    ("mdi:lightAngle", -5.0, "mdi:lightAngle is -5.0: expected a number >= 0"),
    ("mdi:lightHalfSize", np.full(2, NAN), "mdi:lightHalfSize is [nan, nan]: expected finite"),
    ("mdi:lightOrigin", np.array([0.0, INF, 0.0]), "mdi:lightOrigin is [ 0., inf, 0.]"),
    ("mdi:nearClip", "x", "mdi:nearClip is 'x': expected a number"),
    ("mdi:nearClip", NAN, "mdi:nearClip is nan: expected a finite number"),
    ("mdi:lightPath", "/", "mdi:lightPath is '/': expected a prim path ending in"),
    ("mdi:lightPath", "", "mdi:lightPath is '': expected a prim path ending in"),
    ("mdi:lightPath", 3, "mdi:lightPath is 3: expected a string"),
    ("mdi:settings:biasMin", "x", "mdi:settings:biasMin is 'x': expected a number"),
    ("mdi:settings:biasMax", NAN, "mdi:settings:biasMax is nan: expected a finite number"),
    ("mdi:settings:samples", 4.5, "mdi:settings:samples is 4.5: expected an int"),
    ("mdi:settings:filter", 2, "mdi:settings:filter is 2: expected a string"),
]


@pytest.mark.parametrize("kind", ["rect", "distant"])
@pytest.mark.parametrize("key, value, needle", MDI_CASES)
def test_a_bad_mdi_header_is_refused(shot, tmp_path, kind, key, value, needle):
    lr = light_result(shot, kind)
    path = tmp_path / "mdi.exr"
    deep.write_mdi_exr(str(path), lr.mdi, lr.model, {key: value})
    assert f": header attribute {needle}" in refused(deep.read_mdi_exr, path)


@pytest.mark.parametrize("kind", ["rect", "distant"])
def test_good_mdi_headers_still_read(shot, tmp_path, kind):
    """Our own files pass the checks, 64 buckets and an m44f worldToLight too."""
    lr = light_result(shot, kind)
    path = tmp_path / "mdi.exr"
    deep.write_mdi_exr(str(path), lr.mdi, lr.model, {"mdi:settings:biasMin": 0.01})
    mdi, info = deep.read_mdi_exr(str(path))
    assert np.array_equal(mdi.depth, lr.mdi.depth) and info["settings"]["biasMin"] == 0.01
    w2l = np.asarray(lr.mdi.view["world_to_view"]).reshape(4, 4).astype(np.float32)
    deep.write_mdi_exr(str(path), lr.mdi, lr.model, {"mdi:worldToLight": w2l})
    deep.read_mdi_exr(str(path))


def test_the_setting_types_follow_the_schema():
    as_read = {"bool": int, "int": int, "float": float, "token": str, "asset": str}
    assert deep_headers._SETTING_TYPES == {k: as_read[t] for k, (t, _) in schema.ATTRIBUTES.items()}


def test_the_cli_prints_one_line_and_writes_nothing(shot, tmp_path):
    """What a user sees: ``mdi-comp: error: FILE: header attribute ...``, exit 1, nothing on
    stderr before it (no traceback, no RuntimeWarning) and no output file."""
    cam = tmp_path / "cam.exr"
    deep.write_camera_deep(str(cam), shot.fragments, shot.view, {"worldToNDC": m44f(0.0)})
    lr = light_result(shot, "distant")
    mdi = tmp_path / "mdi.exr"
    deep.write_mdi_exr(str(mdi), lr.mdi, lr.model, {"mdi:bucketSize": 0.0})
    good_mdi = tmp_path / "good_mdi.exr"
    deep.write_mdi_exr(str(good_mdi), lr.mdi, lr.model)
    good_cam = tmp_path / "good_cam.exr"
    deep.write_camera_deep(str(good_cam), shot.fragments, shot.view)
    for args, bad, key in (((good_mdi, cam), cam, "worldToNDC"),
                           ((mdi, good_cam), mdi, "mdi:bucketSize")):
        out = tmp_path / "out" / "shadow.exr"
        # The package this test imported (installed, or built in place), as a user runs it.
        proc = run_cli("shadow", "--mdi", args[0], "--deep", args[1], "-o", out, "--samples", 4,
                       cwd=tmp_path)
        assert proc.returncode == 1
        lines = proc.stderr.splitlines()
        assert len(lines) == 1, proc.stderr
        assert lines[0].startswith(f"mdi-comp: error: {bad}: header attribute {key} ")
        assert not out.exists()


# ------------------------------------------------------------ warped MDIs (shadow --light-from)


def rect_light(**settings) -> Light:
    return dataclasses.replace(scenes.rect("rect", (0.0, 8.0, 0.0), (0.0, 0.0, 0.0), 2.0, 2.0),
                               path="/World/rect", settings=settings)


def test_warped_mdis_are_sized_as_a_stage_render_sizes_them(monkeypatch):
    assert mdi_size(rect_light()) == (1024, 32)
    assert mdi_size(rect_light(resolution=256, buckets=64)) == (256, 64)
    assert mdi_size(rect_light(resolution=256), resolution=128) == (128, 32)  # flag first
    with pytest.raises(MdiCompError, match=r"^/World/rect: mdi:resolution 3: must be an integer "
                       r"in \[8, 65536\]$"):
        mdi_size(rect_light(resolution=3))
    with pytest.raises(MdiCompError, match=r"^/World/rect: mdi:buckets 16: must be 32 or 64$"):
        mdi_size(rect_light(buckets=16))
    with pytest.raises(MdiCompError, match=r"^--buckets 8: must be 32 or 64 \(/World/rect\)$"):
        mdi_size(rect_light(buckets=64), buckets=8)
    with pytest.raises(MdiCompError, match=r"^--mdi-resolution 4: must be an integer"):
        mdi_size(rect_light(), resolution=4)
    with pytest.raises(MdiCompError, match=r"^/World/rect: mdi:resolution 60000: needs about "
                       r"221\.3 GiB, 1\.0 GiB available$"):
        monkeypatch.setattr(memory, "available_memory", lambda: 1 << 30)
        mdi_size(rect_light(resolution=60000))


def test_no_warped_mdi_is_built_past_the_memory_left(shot, monkeypatch):
    """Every light is checked before the first MDI is built."""
    monkeypatch.setattr(memory, "available_memory", lambda: 1 << 20)
    monkeypatch.setattr(warp, "surfel_triangles", None)  # would fail if reached
    with pytest.raises(MdiCompError, match="^/World/rect: mdi:resolution 512: needs about"):
        mdis_from_deep(shot.fragments, shot.view, [rect_light(resolution=64),
                                                   rect_light(resolution=512)])


def test_light_from_a_layer_asking_too_much_memory_is_one_line(shot, tmp_path, monkeypatch):
    import usd_builders as ub

    from mdi_comp.cli.shadow_cmd import shadow

    assert schema.is_known()  # registered on import, before this process's first stage
    cam = tmp_path / "cam.exr"
    deep.write_camera_deep(str(cam), shot.fragments, shot.view)
    stage = ub.new_stage()
    light = ub.add_rect_light(stage, "/World/rect", center=(0.0, 8.0, 0.0), width=2.0,
                              height=2.0)
    ub.apply_mdi_shadow(light, resolution=60000)
    layer = ub.save(stage, tmp_path / "lights.usda")
    monkeypatch.setattr(memory, "available_memory", lambda: 8 << 30)
    out = tmp_path / "out" / "shadow.exr"
    res = CliRunner().invoke(shadow, ["--deep", str(cam), "--light-from", layer, "-o", str(out),
                                      "--samples", "4"])
    assert isinstance(res.exception, MdiCompError)
    assert str(res.exception) == (f"--light-from {layer}: /World/rect: mdi:resolution 60000: "
                                  "needs about 221.3 GiB, 8.0 GiB available")
    assert not out.exists()
    # The flag comes first, as in a stage render.
    res = CliRunner().invoke(shadow, ["--deep", str(cam), "--light-from", layer, "-o", str(out),
                                      "--samples", "4", "--mdi-resolution", "64"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert out.exists()
    # --mdi-resolution takes what the render and the schema take (8 to 65536): a size past
    # 16384 goes to the memory check, one past 65536 is a usage error.
    for size, text in (("40000", "--mdi-resolution 40000: needs about"),
                       ("65537", "65537 is not in the range 8<=x<=65536")):
        res = CliRunner().invoke(shadow, ["--deep", str(cam), "--light-from", layer, "-o",
                                          str(out) + ".2", "--mdi-resolution", size])
        assert res.exit_code != 0 and text in str(res.exception) + res.output, res.output
