"""``mdi-comp`` end to end on USD stages: outputs, stats, the example, and bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import usd_builders as ub

from mdi_comp.cli.main import main
from mdi_comp.exr import read_flat


def run_cli(*args, cwd):
    """Run the console entry point in a subprocess (as a user would), from ``cwd`` (never the
    source tree, whose ``mdi_comp`` has no built extension)."""
    import mdi_comp

    cmd = [sys.executable, "-m", "mdi_comp", *map(str, args)]
    # The same package this test imported, installed or in-tree.
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300, env=env)


@pytest.fixture
def stage(tmp_path):
    return ub.plane_box_distant(tmp_path / "scene.usda", angle=3.0, resolution=(64, 48))


def test_stage_to_aov_with_stats(tmp_path, stage):
    out, stats = tmp_path / "out.exr", tmp_path / "stats.json"
    assert main([str(stage), "--output", str(out), "--stats", str(stats), "--samples", "16",
                 "--mdi-resolution", "256"]) == 0
    channels, header = read_flat(str(out))
    assert set(channels) == {"A", "shadow.sun"}
    assert channels["A"].shape == (48, 64)
    assert 0.0 <= channels["shadow.sun"].min() and channels["shadow.sun"].max() <= 1.0
    assert np.all(channels["shadow.sun"] <= channels["A"] + 1e-6)  # premultiplied by A
    assert channels["shadow.sun"].max() > 0.5  # the box's shadow is in view
    assert header["worldToCamera"].shape == (4, 4) and header["worldToNDC"].shape == (4, 4)
    doc = json.loads(stats.read_text())
    frame = doc["frames"][0]
    assert set(frame["seconds"]) >= {"load", "mdi", "camera", "shadow", "write", "total"}
    light = frame["lights"][0]
    assert light["name"] == "sun" and light["resolution"] == 256 and light["samples"] == 16
    assert light["buckets"] == 32
    assert light["bytes"] == 256 * 256 * (4 + 8) + 4 * light["depth_pixels"]
    assert light["max_layers"] >= 1 and light["mean_layers"] >= 1.0
    decided = light["receivers"]  # how the node decided the fragments: they add up
    assert decided["receivers"] >= int((channels["A"] > 0).sum())  # a fragment a covered pixel
    assert decided["receivers"] == sum(decided[k] for k in ("facing_away", "lit", "umbra",
                                                            "sampled"))
    assert 0 < decided["sampled"] and decided["rays"] <= 16 * decided["sampled"]


def test_full_fragment_samples_flag(tmp_path, stage):
    """--full-fragment-samples gives every fragment all the rays: the stats say so, pixels of one
    whole fragment (most of the covered ones) keep their bits, edge fragments walk more rays."""
    runs = {}
    for flag in ([], ["--full-fragment-samples"]):
        out, stats = tmp_path / f"out{len(flag)}.exr", tmp_path / f"s{len(flag)}.json"
        assert main([str(stage), "--output", str(out), "--stats", str(stats), "--samples", "16",
                     "--mdi-resolution", "256", *flag]) == 0
        light = json.loads(stats.read_text())["frames"][0]["lights"][0]
        runs[bool(flag)] = (read_flat(str(out))[0], light)
    (by_cov, lc), (full, lf) = runs[False], runs[True]
    assert lc["coverage_samples"] is True and lf["coverage_samples"] is False
    whole = by_cov["A"] == 1.0  # one whole fragment, or edge fragments that add up to 1
    same = by_cov["shadow.sun"][whole] == full["shadow.sun"][whole]
    assert same.mean() > 0.9
    assert np.abs(by_cov["shadow.sun"] - full["shadow.sun"]).mean() < 0.01
    assert lc["receivers"]["sampled"] == lf["receivers"]["sampled"]
    assert lc["receivers"]["rays"] < lf["receivers"]["rays"]


def test_independent_rays_flag(tmp_path, stage):
    """--independent-rays pairs each ray with a light cell of its own: the stats say so, the
    same receivers are decided the same way (the certificates do not look at the pairing), the
    penumbra's pixels change within noise, and a second run gives the same bits."""
    runs = {}
    for name, flag in (("paper", []), ("indep", ["--independent-rays"]),
                       ("again", ["--independent-rays"])):
        out, stats = tmp_path / f"{name}.exr", tmp_path / f"{name}.json"
        assert main([str(stage), "--output", str(out), "--stats", str(stats), "--samples", "16",
                     "--mdi-resolution", "256", *flag]) == 0
        light = json.loads(stats.read_text())["frames"][0]["lights"][0]
        runs[name] = (read_flat(str(out))[0]["shadow.sun"], light)
    (paper, lp), (indep, li), (again, _) = runs["paper"], runs["indep"], runs["again"]
    assert lp["independent_rays"] is False and li["independent_rays"] is True
    assert indep.tobytes() == again.tobytes() and indep.tobytes() != paper.tobytes()
    assert lp["receivers"]["sampled"] == li["receivers"]["sampled"]
    assert np.abs(indep - paper).mean() < 0.01


def test_header_matrices_project_the_scene(tmp_path, stage):
    """worldToNDC sends a world point to its pixel: NDC (0,0) top-left, (1,1) bottom-right."""
    from mdi_comp.stage import read_scene

    out = tmp_path / "out.exr"
    assert main([str(stage), "--output", str(out), "--samples", "4",
                 "--mdi-resolution", "64"]) == 0
    _, header = read_flat(str(out))
    scene = read_scene(str(stage))
    cam = scene.camera.camera_to_world
    # A point straight ahead of the camera lands at the image centre, in front (z > 0).
    ahead = np.array([0.0, 0.0, -5.0, 1.0]) @ cam
    ndc = ahead @ header["worldToNDC"].astype(np.float64)
    assert ndc[:2] / ndc[3] == pytest.approx([0.5, 0.5], abs=1e-4)
    camz = ahead @ header["worldToCamera"].astype(np.float64)
    assert camz[2] == pytest.approx(5.0, rel=1e-4)


def test_identical_output_for_one_and_two_threads(tmp_path, stage):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    for path, threads in ((a, 1), (b, 2)):
        assert main([str(stage), "-o", str(path), "--threads", str(threads), "--samples", "9",
                     "--mdi-resolution", "128"]) == 0
    ca, cb = read_flat(str(a))[0], read_flat(str(b))[0]
    for k in ca:
        assert ca[k].tobytes() == cb[k].tobytes()


def test_example_runs_from_any_folder(tmp_path):
    r = run_cli("--example", "poles_and_bush", "--resolution", "96x54", "--mdi-resolution", "256",
                "--samples", "9", "--output", "pb.exr", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    channels, _ = read_flat(str(tmp_path / "pb.exr"))
    assert {"A", "shadow.sun", "shadow.square"} <= set(channels)
    assert channels["shadow.square"].max() > 0.5 and channels["shadow.sun"].max() > 0.5


def test_named_light_only(tmp_path):
    path = ub.plane_box_distant(tmp_path / "s.usda")
    out = tmp_path / "o.exr"
    assert main([str(path), "-o", str(out), "--light", "sun", "--samples", "4",
                 "--mdi-resolution", "64"]) == 0
    assert "shadow.sun" in read_flat(str(out))[0]


def _no_camera(tmp_path):
    st = ub.new_stage()
    ub.add_ground(st, "/World/ground")
    ub.add_distant_light(st, "/World/sun")
    return ub.save(st, tmp_path / "nocam.usda")


def _no_light(tmp_path):
    st = ub.new_stage()
    ub.add_ground(st, "/World/ground")
    ub.add_camera(st, "/World/cam", (0, 5, 5), (0, 0, 0))
    return ub.save(st, tmp_path / "nolight.usda")


def _not_usd(tmp_path):
    p = tmp_path / "junk.usda"
    p.write_text("this is not a stage\n")
    return p


def _empty(tmp_path):
    return ub.save(ub.new_stage(), tmp_path / "empty.usda")


@pytest.mark.parametrize("make, needle", [
    (lambda t: t / "missing.usda", "missing.usda"),
    (_not_usd, "junk.usda"),
    (_no_camera, "no camera"),
    (_no_light, "no light"),
    (_empty, "no camera"),
])
def test_bad_stage_one_line_no_output(tmp_path, make, needle):
    stage = make(tmp_path)
    out = tmp_path / "out.exr"
    r = run_cli(stage, "--output", out, cwd=tmp_path)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".exr")]


@pytest.mark.parametrize("flags, needle", [
    (["--samples", "10"], "--samples"),
    (["--samples", "0"], "--samples"),
    (["--resolution", "12"], "--resolution"),
    (["--buckets", "16"], "--buckets"),
    (["--mdi-resolution", "2"], "--mdi-resolution"),
    (["--resolution", "100000x100000"], "--resolution"),
    (["--resolution", "16000x16000"], "--resolution"),
    (["--mdi-resolution", "65536"], "--mdi-resolution"),
    (["--camera", "/World/nothing"], "--camera"),
    (["--frames", "5-1"], "--frames"),
    (["--frames", "one"], "--frames"),
    (["--frames", "1-10x0"], "--frames"),
    (["--light", "nolight"], "--light"),
    (["--frames", "1" * 400], "--frames"),
    (["--frames", "1-" + "9" * 20], "--frames"),
    (["--scheduler", "not a url"], "--scheduler"),
])
def test_bad_flags_one_line_no_output(tmp_path, stage, flags, needle):
    out = tmp_path / "out.exr"
    r = run_cli(stage, "--output", out, *flags, cwd=tmp_path)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def test_unreadable_asset_warns_once_and_renders(tmp_path):
    from pxr import Usd

    path = ub.plane_box_distant(tmp_path / "look.usda", resolution=(32, 24))
    (tmp_path / "look.mtlx").write_text('<?xml version="1.0"?><materialx version="1.38"/>')
    stage = Usd.Stage.Open(str(path))
    for name in ("lookA", "lookB"):
        stage.DefinePrim(f"/World/{name}").GetReferences().AddReference("./look.mtlx")
    stage.GetRootLayer().Save()
    r = run_cli(path, "-o", tmp_path / "o.exr", "--samples", "4", "--mdi-resolution", "64",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "look.mtlx" in warnings[0]
    assert (tmp_path / "o.exr").exists()


def test_nan_points_are_skipped_with_one_warning(tmp_path):
    from pxr import Usd, UsdGeom

    path = ub.plane_box_distant(tmp_path / "nan.usda", resolution=(32, 24))
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/ground"))
    pts = list(mesh.GetPointsAttr().Get())
    pts[0] = (float("nan"), 0.0, 0.0)
    mesh.GetPointsAttr().Set(pts)
    stage.GetRootLayer().Save()
    out = tmp_path / "o.exr"
    r = run_cli(path, "-o", out, "--samples", "4", "--mdi-resolution", "64", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "/World/ground" in r.stderr and "warning" in r.stderr
    channels, _ = read_flat(str(out))
    assert all(np.isfinite(v).all() for v in channels.values())
