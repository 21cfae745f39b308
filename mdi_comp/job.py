"""A job: one stage over a list of frames, each frame rendered and its files written.

``run_frame`` is a pure function of (job, frame): it reads the stage at that frame, renders, and
writes every output atomically, so it can run in this process, in a pool, or as a task on a Dask
worker, with identical files. ``run_job`` runs the frames (locally or on a cluster), reports
progress and collects what was written and what failed.
"""

from __future__ import annotations

import numbers
import os
import time
from dataclasses import dataclass, field, replace

from .atomic import committed_together, signals_deferred
from .errors import MdiCompError, UsageError
from .exr import header_int
from .frames import check_pattern, expand, expander, frame_name, has_frame_token, shown
from .native import default_threads
from .node import samples_per_axis
from .pipeline import RenderOptions, check_int, render_frame
from .settings import BUCKET_COUNTS, RESOLUTION_RANGE


class JobError(MdiCompError):
    """A failure of the whole job (the Dask scheduler lost), not of one frame: it ends the
    run even when other frames are left."""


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

    def named(self) -> list[tuple[str, str]]:
        """(flag, pattern) of every requested file."""
        return [(flag, p) for flag, p in (("--output", self.aov), ("--write-mdi", self.mdi),
                                          ("--write-deep", self.deep),
                                          ("--deep-output", self.deep_aov),
                                          ("--beauty", self.beauty), ("--preview", self.preview))
                if p]

    def check(self, frames: list, stage: str | None = None) -> None:
        """Each pattern fits the frames, and no two files of the job are one (see
        :func:`check_frame_files`)."""
        for flag, pattern in self.named():
            check_pattern(flag, pattern, frames)
        if self.mdi and "{light}" not in self.mdi:
            raise MdiCompError(f"--write-mdi {shown(self.mdi)}: needs {{light}} in the path")
        check_frame_files(self.named(), frames, [("STAGE", stage)] if stage else [])


def check_frame_files(named: list[tuple[str, str]], frames: list,
                      inputs: list[tuple[str, str]] = ()) -> None:
    """Refuse, before any work, two of a job's files that are one over all its frames: one
    pattern whose frames expand alike, two flags that meet at some frame (``--stats`` on a
    frame's AOV), or an output that is an input. ``{light}`` stays as written (a light's own
    name is checked once the frame has read its lights: :func:`_check_frame_paths`).

    Raises
    ------
    UsageError
        One line naming the flag, and the frames or the other flag.
    """
    seen: dict[str, tuple[str, str, object]] = {}
    for flag, path in inputs:
        if path:
            seen[os.path.realpath(path)] = ("input " + flag, path, None)
    for flag, pattern in named:
        if not pattern:
            continue
        if not has_frame_token(pattern):
            _claim(seen, os.path.realpath(expand(pattern)), flag, pattern, None)
            continue
        # Tokens are in the file name only: the folder is the same at every frame.
        folder = os.path.realpath(os.path.dirname(os.path.abspath(expand(pattern))))
        name_at = expander(pattern.rpartition(os.sep)[2])
        for frame in frames:
            _claim(seen, folder + os.sep + name_at(frame), flag, pattern, frame)


def _claim(seen: dict, key: str, flag: str, pattern: str, frame) -> None:
    """Record that ``flag`` writes ``key`` (at ``frame``), or refuse a second claim."""
    entry = (flag, pattern, frame)
    other = seen.setdefault(key, entry)
    if other is entry:
        return
    oflag, opattern, oframe = other
    path = expand(pattern, frame)
    if oflag == flag:
        raise UsageError(f"{flag} {path}: frames {frame_name(oframe)} and {frame_name(frame)} "
                         "both write this file")
    at = "" if oframe is None else f" (frame {frame_name(oframe)})"
    shown_other = opattern if oflag.startswith("input ") else expand(opattern, oframe)
    raise UsageError(f"{flag} {path}: the same file as {oflag} {shown_other}{at}")


def check_node_options(opts: RenderOptions) -> None:
    """The node's flags that need no stage (``--samples``, ``--mdi-resolution``,
    ``--buckets``), checked once for the job before any frame: one line, exit status 2."""
    try:  # the rules each light's own settings meet later (pipeline.mdi_size, the node)
        if opts.samples is not None:
            if not _is_int(opts.samples):
                raise MdiCompError(f"--samples {opts.samples}: must be an integer")
            samples_per_axis(opts.samples)
        if opts.mdi_resolution is not None:
            check_int(opts.mdi_resolution, "--mdi-resolution", *RESOLUTION_RANGE)
        if opts.buckets is not None and opts.buckets not in BUCKET_COUNTS:
            raise MdiCompError(f"--buckets {opts.buckets}: must be "
                               f"{' or '.join(map(str, BUCKET_COUNTS))}")
    except MdiCompError as exc:
        raise UsageError(str(exc)) from None


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


@dataclass(frozen=True)
class Job:
    """What to render: a stage, its frames (None: the stage's earliest time), outputs, options."""

    stage: str
    frames: tuple = (None,)
    outputs: Outputs = field(default_factory=lambda: Outputs("shadow.exr"))
    options: RenderOptions = field(default_factory=RenderOptions)
    skip_existing: bool = False
    cancel_key: str | None = None  # a Dask job's Event name, set when it is interrupted

    def absolute(self) -> Job:
        """The same job with absolute paths, so that workers in other folders agree."""
        o = self.outputs

        def ab(p):
            return os.path.abspath(p) if p else p

        return replace(self, stage=ab(self.stage),
                       outputs=Outputs(ab(o.aov), ab(o.mdi), ab(o.deep), ab(o.deep_aov),
                                       ab(o.beauty), ab(o.preview)))

    def frame_paths(self, frame, lights: list[str] = ()) -> list[str]:
        """Every requested file of ``frame``: the AOV, the camera deep, the deep AOV, the
        beauty, the preview, and one MDI for each of ``lights`` (names)."""
        o = self.outputs
        fixed = [expand(p, frame) for p in (o.aov, o.deep, o.deep_aov, o.beauty, o.preview)
                 if p]
        return fixed + [expand(o.mdi, frame, light=name) for name in lights if o.mdi]


def frame_done(job: Job, frame) -> list[str] | None:
    """Every requested file of ``frame`` exists (its MDIs by the names of the lights it
    renders at that frame): their paths, else None."""
    paths = job.frame_paths(frame)
    if not all(os.path.exists(p) for p in paths):
        return None
    if job.outputs.mdi:
        try:
            names = light_names(job.stage, frame, job.options)
        except MdiCompError:  # the render reports it
            return None
        paths = job.frame_paths(frame, names)
        if not names or not all(os.path.exists(p) for p in paths):
            return None
    return paths


def light_names(stage_path: str, frame, opts: RenderOptions) -> list[str]:
    """The names of the lights a render of ``frame`` gives a channel (and an MDI file), read
    from the lights alone (:func:`mdi_comp.stage.read_lights`)."""
    from .stage import read_lights

    lights = read_lights(stage_path, time=frame, lights=opts.lights)
    if not opts.lights:  # as pipeline.select_lights keeps them
        lights = [lt for lt in lights if lt.shadow_enable and lt.settings.get("enable", True)]
    return [lt.name for lt in lights]


def _attributes(job: Job, result, frame) -> dict:
    return {"mdi:stage": os.path.abspath(job.stage), "mdi:camera": result.scene.camera.path,
            "mdi:seed": header_int(job.options.seed),
            "mdi:frame": "earliest" if frame is None else float(frame)}


def _framing(result):
    """The camera images' windows (the data window: the frame, a crop or an overscan, in the
    display window: the frame) and the render's pixel aspect ratio, which a compositor's reader
    takes the plate's format from (an anamorphic 2.0 shot), with the frame's standard camera
    attributes, as OpenEXR defines them (worldToNDC maps onto the display window), in every
    camera image, a crop's too."""
    from .exr import Framing, camera_attributes

    rs = result.scene.render_settings or {}
    display = result.display_view
    par = float(rs.get("pixelAspectRatio") or 1.0)
    if rs.get("aspectRatioConformPolicy") == "adjustPixelAspectRatio":
        # The aperture kept whole over the image: its pixels are as wide as it makes them.
        left, right, bottom, top = display.window
        par = float(((right - left) / display.width) / ((top - bottom) / display.height))
    attrs = {"pixelAspectRatio": par, **camera_attributes(display)}
    return Framing(result.window, ((0, 0), (display.width - 1, display.height - 1)), attrs)


def _writers(job: Job, result, frame) -> list[tuple[str, object]]:
    """(path, write) for every requested file of one rendered frame, the flat AOV first."""
    from . import exr

    attrs = _attributes(job, result, frame)
    view, o = result.view, job.outputs
    framing = _framing(result)
    aov = expand(o.aov, frame)
    # The flat AOV alone is denoised: say so, since its deep AOV's flatten then differs.
    flat_attrs = {**attrs, "mdi:denoised": 1} if job.options.denoise else attrs
    out = [(aov, lambda: exr.write_flat_aov(aov, result.channels(), view.exr_world_to_camera(),
                                            view.exr_world_to_ndc(), flat_attrs, framing))]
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
    # The reporter names the frame: the message names only the file.
    check_distinct([("output", p) for p in paths + extra], [("STAGE", job.stage)])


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
    with committed_together(_cancel_check(job)):
        pool = ThreadPoolExecutor(max_workers=max(1, min(len(writers), cores)))
        try:
            futures = [pool.submit(contextvars.copy_context().run, write) for _, write in order]
            for fut in futures:
                fut.result()  # the first error, after every writer has finished or failed
        except BaseException:
            # Writers not started are dropped; those running finish (their temporaries join
            # the set, discarded with it) whatever signals come meanwhile.
            with signals_deferred():
                pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown()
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


def _cancel_check(job: Job):
    """What a Dask task asks just before its files are renamed into place: whether the job was
    interrupted meanwhile (its Event set by the submitting process); None locally."""
    if job.cancel_key is None:
        return None

    def cancelled() -> bool:
        try:
            from distributed import Event, get_client

            return Event(job.cancel_key, client=get_client()).is_set()
        except Exception:  # no scheduler to ask: nobody is left to take the frame
            return True

    return cancelled


def skipped_report(job: Job, frame) -> dict | None:
    """The report of a frame --skip-existing leaves alone, or None if it must be rendered."""
    paths = frame_done(job, frame) if job.skip_existing else None
    if paths is None:
        return None
    return {"frame": frame, "paths": paths, "skipped": True, "seconds": {}, "lights": [],
            "warnings": []}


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
    check_node_options(job.options)
    job.outputs.check(list(job.frames), job.stage)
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
            if len(job.frames) == 1 or isinstance(exc, JobError):
                raise
            result.failures[frame] = str(exc)
            reporter.frame_failed(frame, str(exc))
            continue
        result.reports.append(report)
        _report(reporter, report, seen)
    return result
