"""Outputs all or none: checked before any work, a frame's files renamed together, nothing left
behind by a failed, interrupted or terminated run, and files of an earlier run kept."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import usd_builders as ub
from test_cli import run_cli

from mdi_comp.atomic import atomic_path, check_distinct, check_output, committed_together
from mdi_comp.errors import MdiCompError, UsageError


@pytest.fixture
def stage(tmp_path):
    return ub.plane_box_distant(tmp_path / "scene.usda", angle=3.0, resolution=(48, 32))


def files_in(folder) -> list[str]:
    """Every file below ``folder``, hidden ones (temporary names) included."""
    return sorted(os.path.relpath(os.path.join(d, f), folder)
                  for d, _, fs in os.walk(folder) for f in fs)


def one_error_line(r) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode != 0 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


# ------------------------------------------------------------------- the module on its own


def test_a_set_is_renamed_together_or_not_at_all(tmp_path):
    old = tmp_path / "a.exr"
    old.write_text("earlier run")
    with pytest.raises(RuntimeError), committed_together():
        for name in ("a.exr", "b.exr"):
            with atomic_path(str(tmp_path / name)) as tmp, open(tmp, "w") as f:
                f.write("new")
            assert not (tmp_path / name).exists() or name == "a.exr"  # not renamed yet
        raise RuntimeError("the third writer failed")
    assert files_in(tmp_path) == ["a.exr"] and old.read_text() == "earlier run"
    with committed_together():
        for name in ("a.exr", "b.exr"):
            with atomic_path(str(tmp_path / name)) as tmp, open(tmp, "w") as f:
                f.write("new")
    assert files_in(tmp_path) == ["a.exr", "b.exr"] and old.read_text() == "new"


def test_a_set_inside_a_set_is_renamed_with_the_outer_one(tmp_path):
    with pytest.raises(RuntimeError), committed_together():
        with committed_together():
            with atomic_path(str(tmp_path / "a.exr")) as tmp, open(tmp, "w") as f:
                f.write("inner")
        assert files_in(tmp_path) != ["a.exr"]  # not yet: the outer set decides
        raise RuntimeError("the outer set failed")
    assert files_in(tmp_path) == []


def test_a_write_that_fails_is_one_line(tmp_path):
    with pytest.raises(MdiCompError, match=r"cannot write .*a\.json: No space left on device"):
        with atomic_path(str(tmp_path / "a.json")):
            raise OSError(28, "No space left on device")
    assert files_in(tmp_path) == []


def test_an_interrupt_leaves_no_file(tmp_path):
    with pytest.raises(KeyboardInterrupt), committed_together():
        with atomic_path(str(tmp_path / "a.exr")) as tmp, open(tmp, "w") as f:
            f.write("done")
        with atomic_path(str(tmp_path / "b.exr")) as tmp:
            raise KeyboardInterrupt
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("make, path, needle", [
    (lambda t: None, "", "empty path"),
    (lambda t: (t / "dir").mkdir(), "dir", "is a folder"),
    (lambda t: (t / "file").write_text(""), "file/x.exr", "is not a folder"),
    (lambda t: None, "x" * 250 + ".exr", "file name too long"),
    (lambda t: None, "/dev/null", "not a regular file"),
])
def test_check_output_refusals(tmp_path, make, path, needle):
    make(tmp_path)
    full = path if os.path.isabs(path) or not path else str(tmp_path / path)
    with pytest.raises(UsageError, match=needle):
        check_output("--output", full)


def test_check_distinct(tmp_path):
    a = str(tmp_path / "a.exr")
    check_distinct([("--output", a), ("--stats", str(tmp_path / "a.json"))])
    with pytest.raises(UsageError, match="the same file as --output"):
        check_distinct([("--output", a), ("--stats", os.path.join(str(tmp_path), ".", "a.exr"))])
    with pytest.raises(UsageError, match="the same file as input --deep"):
        check_distinct([("--output", a)], [("--deep", a)])


def test_a_device_is_never_replaced(tmp_path):
    with pytest.raises(MdiCompError, match="not a regular file"), atomic_path("/dev/null"):
        pass
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")


# ---------------------------------------------------------------------------- the commands


@pytest.mark.parametrize("flags, needle", [
    (["-o", "out/x.exr", "--write-deep", "afile/d.exr"], "--write-deep afile/d.exr"),
    (["-o", "out/x.exr", "--write-mdi", "afile/{light}.exr"], "--write-mdi"),
    (["-o", "out/x.exr", "--stats", "afile/s.json"], "--stats afile/s.json"),
    (["-o", "out/x.exr", "--stats", "out/x.exr"], "the same file as --output"),
    (["-o", "out/x.exr", "--write-deep", "out/x.exr"], "the same file as --output"),
    (["-o", "scene.usda"], "the same file as input STAGE"),
    (["-o", "/dev/null"], "not a regular file"),
    (["-o", ""], "empty path"),
    (["-o", "out/" + "m" * 250 + ".exr"], "file name too long"),
    (["-o", "out/x.exr", "--threads", "100000"], "--threads"),
    (["-o", "out/x.exr", "--example", "poles_and_bush"], "give one of them"),
])
def test_render_refuses_unwritable_outputs_before_work(tmp_path, stage, flags, needle):
    (tmp_path / "afile").write_text("")
    r = run_cli(stage, *flags, cwd=tmp_path)
    assert needle in one_error_line(r)
    assert files_in(tmp_path) == ["afile", "scene.usda"]


def test_one_failing_output_leaves_none_and_keeps_the_last_runs(tmp_path, stage):
    """An MDI whose path is a folder (found only when it is written): the frame's other files,
    written beside it, are not renamed into place, and the AOV of an earlier run stays."""
    (tmp_path / "out").mkdir()
    earlier = tmp_path / "out" / "x.exr"
    earlier.write_text("earlier run")
    (tmp_path / "out" / "sun.exr").mkdir()  # the light's MDI path
    r = run_cli(stage, "-o", "out/x.exr", "--write-deep", "out/cam.exr",
                "--write-mdi", "out/{light}.exr", "--deep-output", "out/deep.exr", cwd=tmp_path)
    assert "sun.exr: is a folder" in one_error_line(r)
    assert files_in(tmp_path / "out") == ["x.exr"] and earlier.read_text() == "earlier run"


def test_a_fifo_stage_is_refused_not_read(tmp_path):
    fifo = tmp_path / "stage.usda"
    os.mkfifo(fifo)
    r = run_cli(fifo, "-o", "x.exr", cwd=tmp_path)
    assert "not a regular file" in one_error_line(r)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_while_writing_leaves_no_file(tmp_path, sig):
    """Sent once the first temporary file appears: the run unwinds (128 + the signal) and
    unlinks every output it was writing."""
    import mdi_comp

    stage = ub.plane_box_distant(tmp_path / "s.usda", angle=3.0, resolution=(640, 480))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mdi_comp", str(stage), "--output-dir", str(out),
         "--mdi-resolution", "2048", "--samples", "4", "-q"],
        cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_dir() and any(f.endswith(".tmp") for f in os.listdir(out)):
            break
        time.sleep(0.002)
    assert proc.poll() is None, "the run ended before it wrote a file"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 128 + sig, err
    assert files_in(out) == [], err


def test_the_renders_pixel_aspect_ratio_reaches_every_camera_image(tmp_path):
    """An anamorphic shot (RenderSettings pixelAspectRatio 2): the flat AOV, the camera deep
    and the deep AOV say so, as a compositor's reader takes the plate's format from it."""
    import OpenImageIO as oiio
    from pxr import Usd, UsdRender

    path = ub.plane_box_distant(tmp_path / "ana.usda", angle=3.0, resolution=(48, 32))
    stage = Usd.Stage.Open(path)
    UsdRender.Settings(stage.GetPrimAtPath("/Render/Settings")).CreatePixelAspectRatioAttr(2.0)
    stage.GetRootLayer().Save()
    r = run_cli(path, "--output-dir", "out", "--samples", "4", "--mdi-resolution", "64",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for kind in ("shadow", "camera_deep", "deep_shadow"):
        spec = oiio.ImageInput.open(str(tmp_path / "out" / f"ana.{kind}.exr")).spec()
        assert spec.getattribute("PixelAspectRatio") == 2.0, kind
        assert (spec.x, spec.y, spec.full_width, spec.full_height) == (0, 0, 48, 32), kind


def test_a_lights_file_landing_on_another_output_or_the_stage_is_refused(tmp_path, stage):
    """Checked again once the lights have named their files ({light}): a light called sun and
    ``-o sun.exr --write-mdi {light}.exr`` would have overwritten one with the other."""
    r = run_cli(stage, "-o", "sun.exr", "--write-mdi", "{light}.exr", cwd=tmp_path)
    assert "the same file as output" in one_error_line(r)
    scene = os.path.join(str(tmp_path), "scene.usda")
    os.rename(scene, os.path.join(str(tmp_path), "sun.usda"))
    r = run_cli(tmp_path / "sun.usda", "-o", "x.exr", "--write-mdi", "{light}.usda", cwd=tmp_path)
    assert "the same file as input STAGE" in one_error_line(r)
    assert files_in(tmp_path) == ["sun.usda"]


def test_shadow_outputs_and_stats_all_or_none(tmp_path, stage, monkeypatch):
    """``mdi-comp shadow``: --stats may not be an input; a stats file that cannot be written
    leaves no AOV (and an earlier run's stays)."""
    from click.testing import CliRunner

    from mdi_comp.cli import shadow_cmd

    r = run_cli(stage, "--output-dir", "shot", "--samples", "4", "--mdi-resolution", "64",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    mdi, cam = tmp_path / "shot" / "scene.mdi.sun.exr", tmp_path / "shot" / "scene.camera_deep.exr"
    r = run_cli("shadow", "--mdi", mdi, "--deep", cam, "-o", "o.exr", "--stats", mdi,
                cwd=tmp_path)
    assert "the same file as input --mdi" in one_error_line(r)
    r = run_cli("shadow", "--mdi", mdi, "--deep", mdi, "-o", "o.exr", cwd=tmp_path)
    assert "a light's MDI, not a camera deep EXR" in one_error_line(r)
    out = tmp_path / "o.exr"
    out.write_text("earlier run")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(shadow_cmd.json, "dump", full_disk)
    res = CliRunner().invoke(shadow_cmd.shadow, ["--mdi", str(mdi), "--deep", str(cam), "-o",
                                                 str(out), "--stats", str(tmp_path / "s.json"),
                                                 "--samples", "4"])
    assert isinstance(res.exception, MdiCompError)
    assert "s.json: No space left on device" in str(res.exception)
    assert out.read_text() == "earlier run" and not (tmp_path / "s.json").exists()
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


FAST = ["--resolution", "64x36", "--mdi-resolution", "128", "--samples", "4"]


@pytest.mark.parametrize("flags, needle", [
    (["--stats", "s.0002.exr"], "--stats s.0002.exr: the same file as --output s.0002.exr "
                                "(frame 2)"),
    (["--preview", "p.####.png", "--contact-sheet", "p.0003.png"],
     "--contact-sheet p.0003.png: the same file as --preview p.0003.png (frame 3)"),
    (["--write-deep", "s.#.exr", "--frames", "999-1000"], "the same file as --output "
                                                          "s.1000.exr (frame 1000)"),
])
def test_a_file_that_is_one_frames_output_is_refused_before_work(tmp_path, stage, flags,
                                                                  needle):
    r = run_cli(stage, "--frames", "1-3", "-o", "s.####.exr", *FAST, *flags, cwd=tmp_path)
    assert r.returncode == 2 and needle in one_error_line(r)
    assert files_in(tmp_path) == ["scene.usda"]


def test_a_hash_in_a_folder_or_the_stage_name_is_literal(tmp_path, stage):
    """Frame tokens only in the file name: ``take#2/`` and a stage ``sh#010.usda`` keep their
    ``#``, each frame's files land in the one folder."""
    shot = tmp_path / "sh#010.usda"
    os.rename(stage, shot)
    r = run_cli(shot, "--frames", "1-2", "--no-deep", *FAST, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_cli(shot, "--frames", "1-2", "--output-dir", "take#2", "--no-deep", *FAST,
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert files_in(tmp_path) == ["sh#010.usda",
                                  "sh#010_mdi/sh#010.shadow.0001.exr",
                                  "sh#010_mdi/sh#010.shadow.0002.exr",
                                  "take#2/sh#010.shadow.0001.exr",
                                  "take#2/sh#010.shadow.0002.exr"]


@pytest.mark.parametrize("flags, needle", [
    (["--samples", "5"], "--samples 5: must be a positive square number"),
    (["--mdi-resolution", "7"], "--mdi-resolution 7: must be an integer in [8, 65536]"),
    (["--buckets", "16"], "--buckets"),
])
def test_node_flags_are_checked_once_before_the_stage(tmp_path, stage, flags, needle):
    """A bad --samples on a three-frame job: one line, exit 2, not three frame failures; the
    stage is not read (a stage that would fail to read does not get in first)."""
    r = run_cli(stage, "--frames", "1-3", "-o", "s.####.exr", *flags, cwd=tmp_path)
    assert r.returncode == 2 and needle in one_error_line(r)
    (tmp_path / "junk.usda").write_text("not a stage\n")
    r = run_cli(tmp_path / "junk.usda", "--frames", "1-3", "-o", "s.####.exr", *flags,
                cwd=tmp_path)
    assert r.returncode == 2 and needle in one_error_line(r)
    assert files_in(tmp_path) == ["junk.usda", "scene.usda"]


def test_a_second_signal_during_the_discard_leaves_no_temporary(tmp_path, monkeypatch):
    """SIGTERM sent twice (a farm's kill retried): the second one lands while the first one's
    unwinding unlinks the frame's temporaries; they are all unlinked, then it is raised."""
    from mdi_comp import atomic

    class Term(BaseException):
        pass

    def handler(signum, frame):
        raise Term

    real_unlink, sent = os.unlink, []

    def unlink(path, *args, **kwargs):
        if not sent:  # the second signal, before the first temporary is unlinked
            sent.append(path)
            os.kill(os.getpid(), signal.SIGTERM)
        return real_unlink(path, *args, **kwargs)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(Term), committed_together():
            for name in ("a.exr", "b.exr", "c.exr"):
                with atomic_path(str(tmp_path / name)) as tmp, open(tmp, "w") as f:
                    f.write("new")
            monkeypatch.setattr(atomic.os, "unlink", unlink)
            raise Term  # the first signal
    finally:
        monkeypatch.undo()
        signal.signal(signal.SIGTERM, old)
    assert sent and files_in(tmp_path) == []


def test_a_writer_that_finishes_after_the_discard_leaves_no_temporary(tmp_path):
    """A writer thread still running when an interrupt unwound its frame: its file, added to
    the set afterwards, is unlinked, not left behind."""
    import contextvars
    import threading

    started, release = threading.Event(), threading.Event()

    def late_writer():
        with atomic_path(str(tmp_path / "late.exr")) as tmp:
            started.set()
            release.wait(10)
            with open(tmp, "w") as f:
                f.write("late")

    with pytest.raises(KeyboardInterrupt), committed_together():
        t = threading.Thread(target=contextvars.copy_context().run, args=(late_writer,))
        t.start()
        started.wait(10)
        raise KeyboardInterrupt
    release.set()
    t.join(10)
    assert files_in(tmp_path) == []


def test_a_name_collision_is_reported_once_per_frame(tmp_path, stage):
    """A light named sun and ``-o sun.####.exr --write-mdi {light}.####.exr`` over two frames:
    one line a frame, the frame named once."""
    r = run_cli(stage, "--frames", "1-2", "-o", "sun.####.exr", "--write-mdi",
                "{light}.####.exr", *FAST, cwd=tmp_path)
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert r.returncode == 1 and len(errors) == 2, r.stderr
    assert all(ln.count("frame ") == 1 and "the same file as output" in ln for ln in errors)
