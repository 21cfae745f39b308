"""A job: one stage over a list of frames, each frame rendered and its files written.

``run_frame`` is a pure function of (job, frame): it reads the stage at that frame, renders, and
writes every output atomically, so it can run in this process, in a pool, or as a task on a Dask
worker, with identical files. ``run_job`` runs the frames (locally or on a cluster), reports
progress and collects what was written and what failed.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace

from .atomic import committed_together
from .errors import MdiCompError
from .exr import header_int
from .frames import check_pattern, expand
from .native import default_threads
from .pipeline import RenderOptions, render_frame


@dataclass(frozen=True)
class Outputs:
    """Path patterns of a job's files (frame tokens allowed; ``{light}`` in ``mdi``).

    ``aov`` is the flat shadow AOV; ``mdi`` the light MDI deep EXRs, ``deep`` the camera deep
    EXR, ``deep_aov`` the deep shadow AOV, ``beauty`` the pyrender beauty EXR and ``preview``
    the composited PNG, each None when not written.
    """

    aov: str
    mdi: str | None = None
    deep: str | None = None
    deep_aov: str | None = None
    beauty: str | None = None
    preview: str | None = None

    def check(self, frames: list) -> None:
        for flag, pattern in (("--output", self.aov), ("--write-mdi", self.mdi),
                              ("--write-deep", self.deep), ("--deep-output", self.deep_aov),
                              ("--beauty", self.beauty), ("--preview", self.preview)):
            if pattern:
                check_pattern(flag, pattern, frames)
        if self.mdi and "{light}" not in self.mdi:
            raise MdiCompError(f"--write-mdi {self.mdi}: needs {{light}} in the path")


@dataclass(frozen=True)
class Job:
    """What to render: a stage, its frames (None: the stage's default time), outputs, options."""

    stage: str
    frames: tuple = (None,)
    outputs: Outputs = field(default_factory=lambda: Outputs("shadow.exr"))
    options: RenderOptions = field(default_factory=RenderOptions)
    skip_existing: bool = False

    def absolute(self) -> Job:
        """The same job with absolute paths, so that workers in other folders agree."""
        o = self.outputs

        def ab(p):
            return os.path.abspath(p) if p else p

        return replace(self, stage=ab(self.stage),
                       outputs=Outputs(ab(o.aov), ab(o.mdi), ab(o.deep), ab(o.deep_aov),
                                       ab(o.beauty), ab(o.preview)))

    def frame_paths(self, frame) -> list[str]:
        """The files of ``frame`` that do not depend on the lights (for --skip-existing)."""
        return [expand(p, frame) for p in (self.outputs.aov, self.outputs.deep,
                                           self.outputs.deep_aov) if p]


def frame_done(job: Job, frame) -> bool:
    """All of ``frame``'s fixed-name files exist (MDIs are named per light, known after reading)."""
    return all(os.path.exists(p) for p in job.frame_paths(frame))


def _attributes(job: Job, result, frame) -> dict:
    return {"mdi:stage": os.path.abspath(job.stage), "mdi:camera": result.scene.camera.path,
            "mdi:seed": header_int(job.options.seed),
            "mdi:frame": "default" if frame is None else float(frame)}


def _framing(result):
    """The camera images' windows (the data window: the frame, a crop or an overscan, in the
    display window: the frame) and the render's pixel aspect ratio, which a compositor's reader
    takes the plate's format from (an anamorphic 2.0 shot), with the frame's standard camera
    attributes, as OpenEXR defines them (worldToNDC maps onto the display window), in every
    camera image, a crop's too."""
    from .exr import Framing, camera_attributes

    par = float((result.scene.render_settings or {}).get("pixelAspectRatio") or 1.0)
    display = result.display_view
    attrs = {"pixelAspectRatio": par, **camera_attributes(display)}
    return Framing(result.window, ((0, 0), (display.width - 1, display.height - 1)), attrs)


def _writers(job: Job, result, frame) -> list[tuple[str, object]]:
    """(path, write) for every requested file of one rendered frame, the flat AOV first."""
    from . import exr

    attrs = _attributes(job, result, frame)
    view, o = result.view, job.outputs
    framing = _framing(result)
    aov = expand(o.aov, frame)
    out = [(aov, lambda: exr.write_flat_aov(aov, result.channels(), view.exr_world_to_camera(),
                                            view.exr_world_to_ndc(), attrs, framing))]
    if not (o.mdi or o.deep or o.deep_aov):
        return out
    from . import deep

    for lr in result.lights if o.mdi else ():
        used = {f"mdi:settings:{k}": lr.stats[k] for k in ("samples", "resolution", "buckets")}
        path = expand(o.mdi, frame, light=lr.light.name)
        out.append((path, lambda p=path, lr=lr, u=used: deep.write_mdi_exr(p, lr.mdi, lr.model,
                                                                            {**attrs, **u})))
    if o.deep:
        path = expand(o.deep, frame)
        out.append((path, lambda p=path: deep.write_camera_deep(p, result.fragments, view,
                                                                 attrs, framing=framing)))
    if o.deep_aov:
        path = expand(o.deep_aov, frame)
        shadows = {lr.light.name: lr.per_fragment for lr in result.lights}
        out.append((path, lambda p=path: deep.write_deep_aov(p, result.fragments, view,
                                                              shadows, attrs, framing)))
    return out


def _check_frame_paths(job: Job, frame, paths: list[str]) -> None:
    """No two of a frame's files, once its lights have named theirs (``{light}``), are one file,
    nor one the stage: a light called ``sun`` and ``-o sun.exr --write-mdi {light}.exr`` would
    overwrite one with the other."""
    from .atomic import check_distinct

    extra = [expand(p, frame) for p in (job.outputs.beauty, job.outputs.preview) if p]
    try:
        check_distinct([("output", p) for p in paths + extra], [("STAGE", job.stage)])
    except MdiCompError as exc:
        raise MdiCompError(f"frame {frame if frame is not None else 'default'}: {exc}") from None


def write_outputs(job: Job, result, frame) -> list[str]:
    """Write every requested file of one rendered frame, side by side (the deep writers spend
    their time in zlib, outside the GIL), renamed into place together once all are written (a
    failure or an interrupt in any leaves none); returns their paths."""
    import contextvars
    from concurrent.futures import ThreadPoolExecutor

    writers = _writers(job, result, frame)
    _check_frame_paths(job, frame, [p for p, _ in writers])
    # As many files at once as cores: each also compresses its scanlines on every core.
    cores = job.options.threads or default_threads()
    # The longest first (the camera deep, then the MDIs), the flat AOV last: a shorter frame.
    deep = expand(job.outputs.deep, frame) if job.outputs.deep else None
    order = sorted(writers[1:], key=lambda pw: pw[0] != deep) + writers[:1]
    with committed_together():
        with ThreadPoolExecutor(max_workers=max(1, min(len(writers), cores))) as pool:
            futures = [pool.submit(contextvars.copy_context().run, write) for _, write in order]
            for fut in futures:
                fut.result()  # the first error, after every writer has finished or failed
        paths = [p for p, _ in writers]
        if job.outputs.beauty or job.outputs.preview:
            paths += _previews(job, result, frame)
    return paths


def _previews(job: Job, result, frame) -> list[str]:
    """The beauty and the preview: never at the cost of the AOV (a missing GL is a warning)."""
    from . import preview

    o = job.outputs
    try:
        paths, warnings = preview.write_frame_previews(
            result, expand(o.beauty, frame) if o.beauty else None,
            expand(o.preview, frame) if o.preview else None, framing=_framing(result))
    except MdiCompError as exc:
        paths, warnings = [], [f"preview skipped: {exc}"]
    result.scene.warnings.extend(warnings)
    return paths


def skipped_report(job: Job, frame) -> dict | None:
    """The report of a frame --skip-existing leaves alone, or None if it must be rendered."""
    if job.skip_existing and frame_done(job, frame):
        return {"frame": frame, "paths": job.frame_paths(frame), "skipped": True,
                "seconds": {}, "lights": [], "warnings": []}
    return None


def run_frame(job: Job, frame) -> dict:
    """Render and write one frame. Returns its report: frame, paths, seconds, lights, warnings."""
    t0 = time.perf_counter()
    skipped = skipped_report(job, frame)
    if skipped:
        return skipped
    result = render_frame(job.stage, frame, job.options)
    t1 = time.perf_counter()
    paths = write_outputs(job, result, frame)
    sec = dict(result.seconds)
    sec["write"] = time.perf_counter() - t1
    sec["total"] = time.perf_counter() - t0
    return {"frame": frame, "paths": paths, "skipped": False, "seconds": sec,
            "lights": [lr.stats for lr in result.lights], "warnings": list(result.scene.warnings)}


@dataclass
class JobResult:
    """What a job wrote and what failed."""

    reports: list = field(default_factory=list)
    failures: dict = field(default_factory=dict)  # frame -> message

    @property
    def paths(self) -> list[str]:
        return [p for r in self.reports for p in r["paths"]]

    def stats(self) -> dict:
        """The ``--stats`` document."""
        return {"frames": [{k: r[k] for k in ("frame", "seconds", "lights")}
                           for r in self.reports if not r["skipped"]]}


def _report(reporter, report: dict, seen_warnings: set) -> None:
    for w in report["warnings"]:
        if w not in seen_warnings:  # once per cause, over the whole job
            seen_warnings.add(w)
            reporter.warning(w, frame=report["frame"])
    reporter.frame_end(report["frame"], report["seconds"], report["paths"], report["skipped"])


def run_job(job: Job, reporter, scheduler: str | None = None, tiles: int = 1) -> JobResult:
    """Run every frame of ``job``, locally or on the Dask scheduler at ``scheduler`` (each frame
    in ``tiles`` bands of rows when > 1)."""
    job.outputs.check(list(job.frames))
    job = job.absolute()
    if not os.path.exists(job.stage):  # once for the job, not once a frame
        raise MdiCompError(f"stage not found: {job.stage}")
    if not os.path.isfile(job.stage):  # a FIFO would hang USD's read, a folder fail in it
        raise MdiCompError(f"{job.stage}: not a regular file")
    try:  # USD takes paths as UTF-8
        job.stage.encode("utf-8")
    except UnicodeEncodeError:
        raise MdiCompError(f"{job.stage!r}: USD reads only UTF-8 file names") from None
    if scheduler:
        from .farm import run_frames_on_dask

        return run_frames_on_dask(job, reporter, scheduler, tiles)
    return run_frames(job, reporter, run_frame)


def run_frames(job: Job, reporter, render_one) -> JobResult:
    """``render_one(job, frame)`` for each frame in turn: a failed frame is reported and the
    others still run (but the error of a single-frame job is the run's error)."""
    result, seen = JobResult(), set()
    for frame in job.frames:
        reporter.frame_start(frame)
        try:
            report = render_one(job, frame)
        except MdiCompError as exc:
            if len(job.frames) == 1:
                raise
            result.failures[frame] = str(exc)
            reporter.frame_failed(frame, str(exc))
            continue
        result.reports.append(report)
        _report(reporter, report, seen)
    return result
