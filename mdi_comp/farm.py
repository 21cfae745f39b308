"""Scale-out on Dask distributed: every frame one task, or a large frame in tiles of rows.

A frame task is :func:`mdi_comp.job.run_frame` itself, a pure function of (job, frame), so a
frame computed on a worker is bit-identical to one computed locally, and a task whose worker dies
is simply run again elsewhere (Dask reschedules it; ``allowed-failures`` bounds the retries).
Frame outputs are written by the workers: the output folder must be on a filesystem they share.

With ``tiles`` > 1 each frame is split into bands of rows: a tile task runs the node on its rows
only (:func:`run_tile`), and this process builds the frame's camera pass and MDIs once, fills in
the tiles as they arrive and writes the files. A receiver's random numbers depend on its pixel
alone, so the tiles put together are bit-identical to the whole frame.

A task never raises a bad input (:class:`~mdi_comp.errors.MdiCompError`): it returns it as its
report, so Dask retries only what a retry can cure (a lost worker). An interrupted job sets its
Event (``Job.cancel_key``) and cancels its futures: a task still running then discards its files
instead of renaming them into place.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
import uuid

import numpy as np

from .atomic import signals_deferred
from .errors import MdiCompError
from .frames import frame_name
from .job import JobError, JobResult, _report, run_frame, run_frames, skipped_report, write_outputs
from .pipeline import render_frame


def connect(address: str):
    """A Dask client for ``address`` (``tcp://host:port``), with one clear error if unreachable."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - distributed is a dependency
        raise MdiCompError("--scheduler needs the 'distributed' package") from exc
    try:
        return Client(address, timeout="10s")
    except ValueError as exc:  # distributed's parse of the address
        raise MdiCompError(f"--scheduler {address}: not a scheduler address ({_line(exc)}); "
                           "expected tcp://host:port") from exc
    except Exception as exc:  # refused, timed out, TLS without its configuration (TypeError)
        raise MdiCompError(f"--scheduler {address}: cannot connect ({_line(exc)})") from exc


def _line(exc: BaseException) -> str:
    """An exception as one line of a message."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


class SchedulerLost(JobError):
    """The scheduler went away mid-job: the job's error, not one frame's."""


@contextlib.contextmanager
def _quiet_distributed():
    """distributed's own log lines (reconnects, lost comms: dozens when the scheduler dies) stay
    out of the job's stderr, which carries one line per problem."""
    with contextlib.suppress(ImportError):  # its import sets its loggers' levels: first
        import distributed  # noqa: F401
    loggers = [logging.getLogger("distributed")]  # and its children, which set own levels
    loggers += [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
                if name.startswith("distributed.")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _check_scheduler(client, address: str, exc: BaseException | None = None) -> None:
    """Raise :class:`SchedulerLost` when the client has lost its scheduler (``exc``: what a
    future raised; distributed cancels every future when the connection goes)."""
    if client.status != "running" or "scheduler-connection-lost" in str(exc or ""):
        raise SchedulerLost(f"--scheduler {address}: lost the scheduler mid-job; the frames "
                            "not reported written were not written") from None


def _cancel(client, futures, cancel_key: str | None = None) -> None:
    """Cancel ``futures`` (tasks waiting never start) and, for an interrupted job, set its
    Event ``cancel_key`` first (tasks running discard their files); whatever signals come
    meanwhile."""
    with signals_deferred(), contextlib.suppress(Exception):
        if client.status == "running":
            from distributed import Event

            if cancel_key:
                Event(cancel_key, client=client).set()
            client.cancel(list(futures), force=True)


def frame_task(job, frame) -> dict:
    """:func:`mdi_comp.job.run_frame` as a Dask task: a bad input is returned as the frame's
    report (``error``), not raised, so Dask does not retry what would fail again."""
    try:
        return run_frame(job, frame)
    except MdiCompError as exc:
        return {"frame": frame, "error": str(exc)}


def tile_rows(height: int, tiles: int) -> list[tuple[int, int]]:
    """``tiles`` bands of rows covering [0, height)."""
    edges = np.linspace(0, height, max(1, min(tiles, height)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def run_tile(job, frame, rows: tuple[int, int]) -> dict:
    """The node on rows [rows[0], rows[1]) of one frame: per light, those rows' per-fragment
    occluded fractions and how the node decided their receivers (``counts``)."""
    opts = dataclasses.replace(job.options, denoise=False)  # a whole-image filter: done after
    result = render_frame(job.stage, frame, opts, rows=rows)
    r0, r1 = rows
    return {"rows": rows, "seconds": result.seconds,
            "lights": {lr.light.name: lr.per_fragment[r0:r1] for lr in result.lights},
            "counts": {lr.light.name: lr.stats["receivers"] for lr in result.lights}}


def tile_task(job, frame, rows: tuple[int, int]) -> dict:
    """:func:`run_tile` as a Dask task: a bad input returned (``error``), not raised."""
    try:
        return run_tile(job, frame, rows)
    except MdiCompError as exc:
        return {"rows": rows, "error": str(exc)}


def _tile_result(fut, rows: tuple[int, int]) -> dict:
    """A tile's report; any failure (a bad input, a crash on the worker, a worker lost more
    often than the retries allow) one MdiCompError naming the rows."""
    try:
        part = fut.result()
    except MdiCompError:
        raise
    except Exception as exc:
        raise MdiCompError(f"rows {rows[0]}-{rows[1]}: {type(exc).__name__}: {_line(exc)}") \
            from exc
    if "error" in part:
        raise MdiCompError(part["error"])
    return part


def _tiled_frame(client, job, frame, tiles: int, reporter) -> dict:
    """One frame in tiles: this process builds the camera pass and MDIs, workers the node."""
    from .node import add_counts

    t0 = time.perf_counter()
    result = render_frame(job.stage, frame, job.options, node=False)
    h = result.view.height
    rows_of = {client.submit(tile_task, job, frame, rows, pure=False, retries=2,
                             key=f"mdi-comp-tile-{frame_name(frame)}-{rows[0]}-"
                                 f"{uuid.uuid4().hex[:8]}"): rows
               for rows in tile_rows(h, tiles)}
    shadow_s = 0.0
    try:
        for fut, (r0, r1) in rows_of.items():
            part = _tile_result(fut, (r0, r1))
            shadow_s = max(shadow_s, part["seconds"].get("shadow", 0.0))
            for lr in result.lights:
                lr.per_fragment[r0:r1] = part["lights"][lr.light.name]
                add_counts(lr.stats["receivers"], part["counts"][lr.light.name])
    except BaseException:
        _cancel(client, rows_of)  # the frame's other tiles are not needed
        raise
    frags = result.fragments
    for lr in result.lights:
        lr.flat = (lr.per_fragment * frags.coverage).sum(axis=2, dtype=np.float32)
        if job.options.denoise:
            from .denoise import denoise_aov

            lr.flat = denoise_aov(lr.flat, frags, nthreads=job.options.nthreads)
    t1 = time.perf_counter()
    paths = write_outputs(job, result, frame)
    sec = {**result.seconds, "shadow": shadow_s, "write": time.perf_counter() - t1,
           "total": time.perf_counter() - t0}
    return {"frame": frame, "paths": paths, "skipped": False, "seconds": sec,
            "lights": [lr.stats for lr in result.lights],
            "warnings": list(result.scene.warnings)}


def run_frames_on_dask(job, reporter, address: str, tiles: int = 1) -> JobResult:
    """Submit each frame as a task (or, with ``tiles`` > 1, each frame's tiles), gather reports
    as they complete."""
    with _quiet_distributed():
        client = connect(address)
        try:
            if tiles > 1:  # tile tasks write nothing: this process writes, and unwinds locally
                return _run_tiled(client, job, reporter, tiles, address)
            job = dataclasses.replace(job, cancel_key=f"mdi-comp-cancel-{uuid.uuid4().hex}")
            return _run_frame_tasks(client, job, reporter, address)
        finally:
            with contextlib.suppress(Exception):
                client.close(timeout=5)


def _run_frame_tasks(client, job, reporter, address: str) -> JobResult:
    """Every frame one task; on an interrupt (or a lost scheduler) the job is cancelled."""
    from distributed import as_completed

    futures = {}
    try:
        for frame in job.frames:
            reporter.frame_start(frame)
            key = f"mdi-comp-frame-{frame_name(frame)}-{uuid.uuid4().hex[:8]}"
            futures[client.submit(frame_task, job, frame, key=key, pure=False,
                                  retries=2)] = frame
        result, seen = JobResult(), set()
        for fut in as_completed(futures):
            _frame_done(fut, futures[fut], result, seen, reporter, client, address)
    except BaseException:  # an interrupt (or a lost scheduler): no task commits its files now
        _cancel(client, futures, job.cancel_key)
        raise
    order = {frame: i for i, frame in enumerate(job.frames)}  # not frames.index: n^2 a job
    result.reports.sort(key=lambda r: order[r["frame"]])
    return result


def _frame_done(fut, frame, result: JobResult, seen: set, reporter, client, address) -> None:
    """One finished frame task into the job's result: its report, or its failure."""
    try:
        report = fut.result()
    except Exception as exc:  # a worker-side crash the retries did not cure, or no scheduler
        _check_scheduler(client, address, exc)
        report = {"frame": frame, "error": f"{type(exc).__name__}: {_line(exc)}"}
    if "error" in report:
        result.failures[frame] = report["error"]
        reporter.frame_failed(frame, report["error"])
        return
    result.reports.append(report)
    _report(reporter, report, seen)


def _run_tiled(client, job, reporter, tiles: int, address: str) -> JobResult:
    """The frames in turn, each in tiles: a failed frame is reported and the others go on."""
    def one(job, frame):
        _check_scheduler(client, address)
        try:
            return skipped_report(job, frame) or _tiled_frame(client, job, frame, tiles,
                                                              reporter)
        except MdiCompError as exc:
            _check_scheduler(client, address, exc.__cause__)  # then the job's error
            raise

    return run_frames(job, reporter, one)
