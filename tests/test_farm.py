"""Frames, progress, atomic outputs, resume, the Python API and Dask distributed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdLux

from mdi_comp.camera import data_window
from mdi_comp.exr import read_flat


def animated_stage(path, frames=4):
    """A box sliding over the ground under a sun: its shadow moves every frame."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(frames)
    g = UsdGeom.Mesh.Define(stage, "/World/ground")
    g.CreatePointsAttr([(-10, 0, -10), (10, 0, -10), (10, 0, 10), (-10, 0, 10)])
    g.CreateFaceVertexCountsAttr([4])
    g.CreateFaceVertexIndicesAttr([0, 3, 2, 1])
    g.CreateSubdivisionSchemeAttr("none")  # a flat polygon, not a subdivision cage
    box = UsdGeom.Cube.Define(stage, "/World/box")
    box.CreateSizeAttr(2.0)
    op = box.AddTranslateOp()
    for f in range(1, frames + 1):
        op.Set(Gf.Vec3d(-3.0 + 2.0 * f, 2.5, 0.0), f)
    sun = UsdLux.DistantLight.Define(stage, "/World/sun")
    sun.CreateAngleAttr(2.0)
    sun.AddRotateXOp().Set(-70.0)
    cam = UsdGeom.Camera.Define(stage, "/World/cam")
    cam.CreateFocalLengthAttr(24.0)
    cam.AddTranslateOp().Set(Gf.Vec3d(0, 18, 14))
    cam.AddRotateXOp().Set(-52.0)
    stage.GetRootLayer().Save()
    return str(path)


def cli(*args, cwd, env=None, **kw):
    import mdi_comp

    env = {**os.environ, **(env or {}),
           "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    return subprocess.run([sys.executable, "-m", "mdi_comp", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, **kw)


FAST = ["--resolution", "64x48", "--mdi-resolution", "128", "--samples", "9"]


@pytest.fixture
def anim(tmp_path):
    return animated_stage(tmp_path / "anim.usda")


def shadow(path):
    return read_flat(str(path))[0]["shadow.sun"]


def test_frames_write_one_file_each_and_move(tmp_path, anim):
    r = cli(anim, "--frames", "1-4", "--output", "s.####.exr", *FAST, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    files = [tmp_path / f"s.{f:04d}.exr" for f in range(1, 5)]
    assert all(f.exists() for f in files)
    images = [shadow(f) for f in files]
    for a, b in zip(images, images[1:], strict=False):
        assert np.abs(a - b).mean() > 1e-3  # the shadow moved
    assert "Progress: 100%" in r.stderr and "ALF_PROGRESS 100%" in r.stderr
    assert "Progress: 25%" in r.stderr


def test_printf_token_and_step(tmp_path, anim):
    r = cli(anim, "--frames", "1-4x2", "--output", "s.%04d.exr", *FAST, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["anim.usda", "s.0001.exr", "s.0003.exr"]


def test_json_log(tmp_path, anim):
    r = cli(anim, "--frames", "1,2", "-o", "s.####.exr", "--log-format", "json", *FAST,
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    events = [json.loads(ln) for ln in r.stderr.splitlines() if ln.startswith("{")]
    kinds = [e["event"] for e in events]
    assert kinds.count("frame_start") == 2 and kinds.count("frame_end") == 2
    ends = [e for e in events if e["event"] == "frame_end"]
    assert ends[0]["seconds"]["total"] > 0 and ends[0]["paths"]


def test_quiet(tmp_path, anim):
    r = cli(anim, "--frames", "1", "-o", "q.####.exr", "-q", *FAST, cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "" and r.stdout == ""


def test_skip_existing_rewrites_only_the_missing_frame(tmp_path, anim):
    assert cli(anim, "--frames", "1-3", "-o", "s.####.exr", *FAST, cwd=tmp_path).returncode == 0
    before = {f: os.stat(tmp_path / f"s.{f:04d}.exr").st_mtime_ns for f in (1, 3)}
    os.unlink(tmp_path / "s.0002.exr")
    time.sleep(0.05)
    r = cli(anim, "--frames", "1-3", "-o", "s.####.exr", "--skip-existing", *FAST, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "s.0002.exr").exists()
    for f, mtime in before.items():
        assert os.stat(tmp_path / f"s.{f:04d}.exr").st_mtime_ns == mtime


def test_several_frames_need_a_token(tmp_path, anim):
    r = cli(anim, "--frames", "1-2", "-o", "plain.exr", *FAST, cwd=tmp_path)
    assert r.returncode == 2 and "--output" in r.stderr
    assert not (tmp_path / "plain.exr").exists()


def test_a_failed_frame_exits_1_and_the_others_are_written(tmp_path, anim):
    # Frame 3 hides the camera: that frame fails, 1 and 2 still arrive.
    stage = Usd.Stage.Open(anim)
    UsdGeom.Imageable(stage.GetPrimAtPath("/World/cam")).GetVisibilityAttr().Set("inherited")
    stage.GetPrimAtPath("/World/cam").SetActive(True)
    sun = stage.GetPrimAtPath("/World/sun")
    UsdGeom.Imageable(sun).GetVisibilityAttr().Set("inherited", 1)
    UsdGeom.Imageable(sun).GetVisibilityAttr().Set("invisible", 3)
    stage.GetRootLayer().Save()
    r = cli(anim, "--frames", "1-3", "-o", "s.####.exr", *FAST, cwd=tmp_path)
    assert r.returncode == 1
    assert "frame 3" in r.stderr and "no light" in r.stderr
    assert (tmp_path / "s.0001.exr").exists() and (tmp_path / "s.0002.exr").exists()
    assert not (tmp_path / "s.0003.exr").exists()


def test_sigkill_leaves_only_complete_exrs(tmp_path, anim):
    import mdi_comp

    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    args = [sys.executable, "-m", "mdi_comp", anim, "--frames", "1-4", "-o", "k.####.exr",
            "--resolution", "320x240", "--mdi-resolution", "512", "--samples", "36"]
    for delay in (0.8, 1.6, 2.4):
        p = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        for name in os.listdir(tmp_path):
            if name.endswith(".exr"):
                read_flat(str(tmp_path / name))  # every .exr there is whole


def test_python_api(tmp_path, anim):
    import mdi_comp

    out = mdi_comp.render(anim, frames="1-2", output=str(tmp_path / "api.####.exr"),
                          resolution=(64, 48), mdi_resolution=128, samples=9)
    assert out["paths"] == [str(tmp_path / "api.0001.exr"), str(tmp_path / "api.0002.exr")]
    assert [f["frame"] for f in out["stats"]["frames"]] == [1, 2]
    assert out["failures"] == {}


def test_import_does_no_work():
    code = ("import sys, mdi_comp; "
            "assert 'pxr' not in sys.modules and 'mdi_comp.pipeline' not in sys.modules")
    import mdi_comp

    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def _local_cluster():
    """Two single-threaded worker processes on this machine, closed after the test(s)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def dask_cluster():
    yield from _local_cluster()


def test_dask_gives_identical_pixels(tmp_path, anim, dask_cluster):
    local = cli(anim, "--frames", "1-3", "-o", "l.####.exr", "--threads", "1", *FAST,
                cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    dist = cli(anim, "--frames", "1-3", "-o", "d.####.exr", "--scheduler",
               dask_cluster.scheduler_address, *FAST, cwd=tmp_path)
    assert dist.returncode == 0, dist.stderr
    for f in range(1, 4):
        a = read_flat(str(tmp_path / f"l.{f:04d}.exr"))[0]
        b = read_flat(str(tmp_path / f"d.{f:04d}.exr"))[0]
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    from distributed import Client

    with Client(dask_cluster.scheduler_address) as c:
        keys = c.run_on_scheduler(
            lambda dask_scheduler: [str(k) for k in dask_scheduler.tasks]
            + [str(t[0]) for t in getattr(dask_scheduler, "transition_log", [])])
    assert any("mdi-comp-frame" in k for k in keys)


def test_scheduler_from_environment(tmp_path, anim, dask_cluster):
    r = cli(anim, "--frames", "1", "-o", "e.####.exr", *FAST, cwd=tmp_path,
            env={"DASK_SCHEDULER_ADDRESS": dask_cluster.scheduler_address})
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "e.0001.exr").exists()


def test_unreachable_scheduler_is_one_line(tmp_path, anim):
    r = cli(anim, "--frames", "1", "-o", "u.####.exr", "--scheduler", "tcp://127.0.0.1:9",
            *FAST, cwd=tmp_path)
    assert r.returncode != 0
    assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1
    assert "--scheduler" in r.stderr


def test_a_worker_lost_mid_task_reruns_and_every_frame_arrives(tmp_path, anim, dask_cluster):
    """SIGKILL one worker while the frames run: its tasks run again elsewhere, all frames are
    written and equal the local ones."""
    from distributed import Client

    import mdi_comp

    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    args = [sys.executable, "-m", "mdi_comp", anim, "--frames", "1-4", "-o", "w.####.exr",
            "--resolution", "240x180", "--mdi-resolution", "512", "--samples", "36",
            "--scheduler", dask_cluster.scheduler_address]
    with Client(dask_cluster.scheduler_address) as c:
        pids = list(c.run(os.getpid).values())
        proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        # Kill a worker as soon as it is busy with a frame.
        deadline = time.time() + 60
        while time.time() < deadline:
            busy = c.run_on_scheduler(
                lambda dask_scheduler: [ws.address for ws in dask_scheduler.workers.values()
                                        if ws.processing])
            if busy:
                break
            time.sleep(0.05)
        os.kill(pids[0], signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    local = cli(anim, "--frames", "1-4", "-o", "l.####.exr", "--resolution", "240x180",
                "--mdi-resolution", "512", "--samples", "36", cwd=tmp_path)
    assert local.returncode == 0
    for f in range(1, 5):
        a = read_flat(str(tmp_path / f"w.{f:04d}.exr"))[0]
        b = read_flat(str(tmp_path / f"l.{f:04d}.exr"))[0]
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)


def test_tiles_of_one_frame_on_dask_are_identical(tmp_path, anim, dask_cluster):
    """One large frame split into row tiles, each a task: the same pixels as a local run,
    deep files included; the scheduler saw the tiles."""
    base = ["--frames", "2", "--resolution", "160x120", "--mdi-resolution", "256", "--samples",
            "16"]
    local = cli(anim, *base, "--output-dir", "local", cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    tiled = cli(anim, *base, "--output-dir", "tiled", "--scheduler",
                dask_cluster.scheduler_address, "--tiles", "4", cwd=tmp_path)
    assert tiled.returncode == 0, tiled.stderr
    a = read_flat(str(tmp_path / "local" / "anim.shadow.0002.exr"))[0]
    b = read_flat(str(tmp_path / "tiled" / "anim.shadow.0002.exr"))[0]
    assert a["shadow.sun"].max() > 0.5
    assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    for kind in ("deep_shadow", "camera_deep", "mdi.sun"):  # the deep files are all there
        assert (tmp_path / "tiled" / f"anim.{kind}.0002.exr").stat().st_size > 0
    # A crop of the frame in tiles: the frame's pixels there.
    crop = ["--data-window-ndc", "0.2", "0.1", "0.9", "0.8", "-o", "crop.exr"]
    tiled = cli(anim, *base, *crop, "--scheduler", dask_cluster.scheduler_address, "--tiles", "3",
                cwd=tmp_path)
    assert tiled.returncode == 0, tiled.stderr
    c = read_flat(str(tmp_path / "crop.exr"))[0]
    (x0, y0), (x1, y1) = data_window(160, 120, (0.2, 0.1, 0.9, 0.8))
    assert all(c[k].tobytes() == a[k][y0:y1 + 1, x0:x1 + 1].tobytes() for k in a)
    from distributed import Client

    with Client(dask_cluster.scheduler_address) as c:
        keys = c.run_on_scheduler(
            lambda dask_scheduler: [str(k) for k in dask_scheduler.tasks]
            + [str(t[0]) for t in getattr(dask_scheduler, "transition_log", [])])
    assert len({k for k in keys if "mdi-comp-tile" in k}) >= 2


def test_tiles_need_a_scheduler(tmp_path, anim):
    r = cli(anim, "--tiles", "4", "-o", "t.exr", *FAST, cwd=tmp_path)
    assert r.returncode == 2 and "--tiles" in r.stderr


SMALL = ["--resolution", "64x36", "--mdi-resolution", "128", "--samples", "4"]


@pytest.fixture(scope="module")
def shared_cluster():
    """One cluster for the tests that leave its workers as they found them."""
    yield from _local_cluster()


def test_skip_existing_renders_a_frame_missing_any_of_its_files(tmp_path, anim):
    """A frame whose MDI (a {light} file) is missing is not done: it is rendered again; a
    frame with every file is left alone."""
    assert cli(anim, "--frames", "1-2", "--output-dir", "o", *SMALL, cwd=tmp_path).returncode == 0
    o = tmp_path / "o"
    before = {p.name: p.stat().st_mtime_ns for p in o.iterdir()}
    os.unlink(o / "anim.mdi.sun.0002.exr")
    time.sleep(0.05)
    r = cli(anim, "--frames", "1-2", "--output-dir", "o", "--skip-existing", "-v", *SMALL,
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "frame 1: skipped" in r.stderr and "frame 2: skipped" not in r.stderr
    after = {p.name: p.stat().st_mtime_ns for p in o.iterdir()}
    assert set(after) == set(before)
    assert all(after[n] == t for n, t in before.items() if ".0001." in n)
    assert all(after[n] != t for n, t in before.items() if ".0002." in n)


def test_verbose_names_the_default_time(tmp_path, anim):
    r = cli(anim, "-o", "d.exr", "-v", *SMALL, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "frame default: started" in r.stderr and "frame None" not in r.stderr


def test_python_api_dedupes_frames(tmp_path, anim):
    import mdi_comp

    out = mdi_comp.render(anim, frames=[1, 1, 1.0], output=str(tmp_path / "api.####.exr"),
                          resolution=(64, 36), mdi_resolution=128, samples=4)
    assert out["paths"] == [str(tmp_path / "api.0001.exr")]
    assert [f["frame"] for f in out["stats"]["frames"]] == [1]


def test_a_tls_scheduler_without_its_configuration_is_one_line(tmp_path, anim):
    r = cli(anim, "--frames", "1", "-o", "u.####.exr", "--scheduler", "tls://127.0.0.1:9",
            *SMALL, cwd=tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1 and len(lines) == 1 and "--scheduler" in lines[0], r.stderr


def _failing_stage(path):
    """Frame 2 of four hides the sun: that frame has no light."""
    stage_path = animated_stage(path)
    stage = Usd.Stage.Open(stage_path)
    sun = UsdGeom.Imageable(stage.GetPrimAtPath("/World/sun"))
    sun.GetVisibilityAttr().Set("inherited", 1)
    sun.GetVisibilityAttr().Set("invisible", 2)
    sun.GetVisibilityAttr().Set("inherited", 3)
    stage.GetRootLayer().Save()
    return stage_path


def _processing_counts(client, needle: str) -> int:
    """How many times the scheduler started a task whose key holds ``needle``."""
    log = client.run_on_scheduler(
        lambda dask_scheduler: [(str(t[0]), t[2]) for t in dask_scheduler.transition_log])
    return sum(1 for key, finish in log if needle in key and finish == "processing")


def test_a_bad_input_on_dask_is_not_retried(tmp_path, shared_cluster):
    """A frame that fails on its input (no light at that frame) runs once, is reported once,
    and the others are written."""
    from distributed import Client

    stage = _failing_stage(tmp_path / "fail.usda")
    r = cli(stage, "--frames", "1-3", "-o", "s.####.exr", "--scheduler",
            shared_cluster.scheduler_address, *SMALL, cwd=tmp_path)
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "frame 2" in errors[0] and "no light" in errors[0], r.stderr
    assert (tmp_path / "s.0001.exr").exists() and (tmp_path / "s.0003.exr").exists()
    with Client(shared_cluster.scheduler_address) as c:
        assert _processing_counts(c, "mdi-comp-frame-2-") == 1


def test_a_tile_that_crashes_fails_its_frame_only(tmp_path, anim, shared_cluster):
    """An exception other than a bad input in one tile (a C-level failure, say): that frame is
    reported failed in one line, the others are written, exit 1."""
    from distributed import Client

    def patch(restore=False):
        import mdi_comp.farm as farm

        orig = getattr(farm, "_test_orig_run_tile", farm.run_tile)
        farm._test_orig_run_tile = orig

        def crashing(job, frame, rows):
            if frame == 2:
                raise RuntimeError("simulated worker-side failure")
            return orig(job, frame, rows)

        farm.run_tile = orig if restore else crashing

    with Client(shared_cluster.scheduler_address) as c:
        c.run(patch)
        try:
            r = cli(anim, "--frames", "1-3", "-o", "s.####.exr", "--scheduler",
                    shared_cluster.scheduler_address, "--tiles", "2", *SMALL, cwd=tmp_path)
        finally:
            c.run(patch, True)
    assert r.returncode == 1, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "frame 2" in errors[0] and "simulated" in errors[0], r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(f for f in os.listdir(tmp_path) if f.endswith(".exr")) == \
        ["s.0001.exr", "s.0003.exr"]


def test_tiled_stats_equal_local_ones(tmp_path, anim, shared_cluster):
    """--stats of a tiled frame: the receivers of every tile summed, the local run's counts."""
    base = ["--frames", "2", *SMALL, "-o", "x.####.exr"]
    assert cli(anim, *base, "--stats", "local.json", cwd=tmp_path).returncode == 0
    r = cli(anim, *base, "--stats", "tiled.json", "--scheduler",
            shared_cluster.scheduler_address, "--tiles", "3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr

    def receivers(name):
        doc = json.loads((tmp_path / name).read_text())
        return [lt["receivers"] for lt in doc["frames"][0]["lights"]]

    local = receivers("local.json")
    assert local[0]["receivers"] > 0 and receivers("tiled.json") == local


def test_an_interrupted_dask_job_commits_nothing_afterwards(tmp_path, shared_cluster):
    """SIGTERM the submitting process while workers render: it exits 143, and the tasks that
    were running discard their files instead of renaming them into place."""
    from distributed import Client

    import mdi_comp

    stage = animated_stage(tmp_path / "anim.usda")
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    args = [sys.executable, "-m", "mdi_comp", stage, "--frames", "1-2", "--output-dir", "o",
            "--resolution", "480x360", "--mdi-resolution", "1024", "--samples", "64",
            "--threads", "1", "--scheduler", shared_cluster.scheduler_address]
    with Client(shared_cluster.scheduler_address) as c:
        def executing():
            return sum(c.run(lambda dask_worker: dask_worker.state.executing_count).values())

        proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 120
        while time.time() < deadline and executing() == 0:
            time.sleep(0.02)
        assert executing() > 0, "no task started"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 128 + signal.SIGTERM, err
        deadline = time.time() + 180
        while time.time() < deadline and executing() > 0:  # the running tasks finish
            time.sleep(0.1)
        assert executing() == 0
    time.sleep(0.5)
    out = tmp_path / "o"
    assert not out.exists() or os.listdir(out) == []


def test_a_cancelled_task_discards_its_files(tmp_path, anim, shared_cluster):
    """The task's own check, just before its renames: its job's Event set, it writes
    nothing."""
    from distributed import Client, Event

    from mdi_comp.farm import frame_task
    from mdi_comp.job import Job, Outputs
    from mdi_comp.pipeline import RenderOptions

    job = Job(anim, (1,), Outputs(str(tmp_path / "c.####.exr")),
              RenderOptions(resolution=(64, 36), mdi_resolution=128, samples=4),
              cancel_key=f"mdi-comp-test-cancel-{os.getpid()}")
    with Client(shared_cluster.scheduler_address) as c:
        Event(job.cancel_key, client=c).set()
        report = c.submit(frame_task, job, 1, pure=False).result()
    assert "cancelled" in report["error"]
    assert [f for f in os.listdir(tmp_path) if f != "anim.usda"] == []


def test_losing_the_scheduler_is_one_line(tmp_path, anim):
    """The scheduler (and its workers) die mid-job: one line naming --scheduler, exit 1."""
    from distributed import Client

    import mdi_comp

    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    code = ("import distributed, time\n"
            "c = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, "
            "host='127.0.0.1', dashboard_address=None)\n"
            "print(c.scheduler_address, flush=True)\n"
            "while True: time.sleep(1)\n")
    # Started outside the source tree, whose mdi_comp has no built extension (its scheduler
    # unpickles the tasks, so it imports mdi_comp).
    cluster = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True, env=env, cwd=tmp_path)
    try:
        address = cluster.stdout.readline().strip()
        proc = subprocess.Popen(
            [sys.executable, "-m", "mdi_comp", anim, "--frames", "1-40", "-o", "s.####.exr",
             "--resolution", "480x360", "--mdi-resolution", "1024", "--samples", "64",
             "--threads", "1", "--scheduler", address],
            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        with Client(address) as c:  # kill it once a frame is being rendered
            deadline = time.time() + 60
            while time.time() < deadline and not c.run_on_scheduler(
                    lambda dask_scheduler: any(ws.processing for ws in
                                               dask_scheduler.workers.values())):
                time.sleep(0.05)
    finally:
        cluster.kill()
        cluster.wait()
    _, err = proc.communicate(timeout=180)
    lines = [ln for ln in err.splitlines() if ln.strip() and "PROGRESS" not in ln.upper()
             and "warning" not in ln]
    assert proc.returncode == 1 and len(lines) == 1, err
    assert "--scheduler" in lines[0] and "lost the scheduler" in lines[0]
