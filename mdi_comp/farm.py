"""Scale-out on Dask distributed: every frame one task, or a large frame in tiles of rows.

A frame task is :func:`mdi_comp.job.run_frame` itself, a pure function of (job, frame), so a
frame computed on a worker is bit-identical to one computed locally, and a task whose worker dies
is simply run again elsewhere (Dask reschedules it; ``allowed-failures`` bounds the retries).
Frame outputs are written by the workers: the output folder must be on a filesystem they share.

With ``tiles`` > 1 each frame is split into bands of rows: a tile task runs the node on its rows
only (:func:`run_tile`), and this process builds the frame's camera pass and MDIs once, fills in
the tiles as they arrive and writes the files. A receiver's random numbers depend on its pixel
alone, so the tiles put together are bit-identical to the whole frame.
"""

from __future__ import annotations

import dataclasses
import time
import uuid

import numpy as np

from .errors import MdiCompError
from .job import JobResult, _report, run_frame, run_frames, skipped_report, write_outputs
from .pipeline import render_frame


def connect(address: str):
    """A Dask client for ``address`` (``tcp://host:port``), with one clear error if unreachable."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - distributed is a dependency
        raise MdiCompError("--scheduler needs the 'distributed' package") from exc
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise MdiCompError(f"--scheduler {address}: cannot connect ({exc})") from exc
    except ValueError as exc:  # distributed's parse of the address
        raise MdiCompError(f"--scheduler {address}: not a scheduler address ({exc}); "
                           "expected tcp://host:port") from exc


def tile_rows(height: int, tiles: int) -> list[tuple[int, int]]:
    """``tiles`` bands of rows covering [0, height)."""
    edges = np.linspace(0, height, max(1, min(tiles, height)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def run_tile(job, frame, rows: tuple[int, int]) -> dict:
    """The node on rows [rows[0], rows[1]) of one frame: per light, those rows' per-fragment
    occluded fractions."""
    opts = dataclasses.replace(job.options, denoise=False)  # a whole-image filter: done after
    result = render_frame(job.stage, frame, opts, rows=rows)
    r0, r1 = rows
    return {"rows": rows, "seconds": result.seconds,
            "lights": {lr.light.name: lr.per_fragment[r0:r1] for lr in result.lights}}


def _tiled_frame(client, job, frame, tiles: int, reporter) -> dict:
    """One frame in tiles: this process builds the camera pass and MDIs, workers the node."""
    from distributed import wait

    t0 = time.perf_counter()
    result = render_frame(job.stage, frame, job.options, node=False)
    h = result.view.height
    futures = [client.submit(run_tile, job, frame, rows, pure=False, retries=2,
                             key=f"mdi-comp-tile-{frame}-{rows[0]}-{uuid.uuid4().hex[:8]}")
               for rows in tile_rows(h, tiles)]
    wait(futures)
    shadow_s = 0.0
    for fut in futures:
        part = fut.result()
        r0, r1 = part["rows"]
        shadow_s = max(shadow_s, part["seconds"].get("shadow", 0.0))
        for lr in result.lights:
            lr.per_fragment[r0:r1] = part["lights"][lr.light.name]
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
    from distributed import as_completed

    client = connect(address)
    if tiles > 1:
        try:
            return _run_tiled(client, job, reporter, tiles)
        finally:
            client.close()
    try:
        futures = {}
        for frame in job.frames:
            reporter.frame_start(frame)
            key = f"mdi-comp-frame-{frame}-{uuid.uuid4().hex[:8]}"
            futures[client.submit(run_frame, job, frame, key=key, pure=False, retries=2)] = frame
        result, seen = JobResult(), set()
        for fut in as_completed(futures):
            frame = futures[fut]
            try:
                report = fut.result()
            except MdiCompError as exc:
                result.failures[frame] = str(exc)
                reporter.frame_failed(frame, str(exc))
                continue
            except Exception as exc:  # a worker-side crash the retries did not cure
                result.failures[frame] = f"{type(exc).__name__}: {exc}"
                reporter.frame_failed(frame, result.failures[frame])
                continue
            result.reports.append(report)
            _report(reporter, report, seen)
        result.reports.sort(key=lambda r: job.frames.index(r["frame"]))
        return result
    finally:
        client.close()


def _run_tiled(client, job, reporter, tiles: int) -> JobResult:
    def one(job, frame):
        return skipped_report(job, frame) or _tiled_frame(client, job, frame, tiles, reporter)

    return run_frames(job, reporter, one)
