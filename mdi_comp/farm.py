"""Scale-out on Dask distributed: every frame one task, on a cluster the user runs.

A task is :func:`mdi_comp.job.run_frame` itself, a pure function of (job, frame), so a frame
computed on a worker is bit-identical to one computed locally, and a task whose worker dies is
simply run again elsewhere (Dask reschedules it; ``allowed-failures`` bounds the retries).
Outputs are written by the workers: the output folder must be on a filesystem they share.
"""

from __future__ import annotations

import uuid

from .errors import MdiCompError
from .job import JobResult, _report, run_frame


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


def run_frames_on_dask(job, reporter, address: str) -> JobResult:
    """Submit each frame as a task, gather reports as they complete."""
    from distributed import as_completed

    client = connect(address)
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
