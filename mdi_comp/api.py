"""The Python API for pipeline hooks: ``mdi_comp.render(stage, frames=..., output=..., ...)``.

Nothing happens at import; every call is self-contained (no global state), so it is safe inside
a DCC's Python and from several threads.
"""

from __future__ import annotations

from .errors import UsageError
from .frames import check_frame, dedupe, parse_frames
from .job import Job, Outputs, run_job
from .pipeline import RenderOptions
from .progress import Reporter


def render(stage: str, frames=None, output: str = "shadow.exr", *, write_mdi: str | None = None,
           write_deep: str | None = None, deep_output: str | None = None,
           skip_existing: bool = False, scheduler: str | None = None, quiet: bool = True,
           **options) -> dict:
    """Render ``stage``'s shadow AOVs.

    Parameters
    ----------
    stage : str
        Path of the USD stage.
    frames : str, int, float, sequence or None
        A frame spec (``"1001-1100"``, ``"1-10x2"``, ``"1,3,7"``), one frame, a list of frames,
        or None for the stage's earliest time (``Usd.TimeCode.EarliestTime()``, as
        usdrecord).
    output : str
        AOV path; frame tokens ``####`` / ``%04d`` for several frames.
    write_mdi, write_deep, deep_output : str, optional
        Patterns of the light MDIs (with ``{light}``), the camera deep EXR and the deep AOV.
    skip_existing : bool
        Leave frames whose files exist.
    scheduler : str, optional
        A Dask scheduler address to run the frames on.
    quiet : bool
        No progress lines on stderr.
    **options
        :class:`~mdi_comp.pipeline.RenderOptions` fields: ``camera``, ``lights``,
        ``resolution`` ((w, h)), ``data_window_ndc`` ((xmin, ymin, xmax, ymax): a crop or an
        overscan), ``mdi_resolution``, ``buckets``, ``samples``, ``seed``, ``threads``,
        ``coverage_samples`` (False: every fragment all the samples), ``independent_rays``
        (True: each ray toward a light cell of its own, not the paper's correlated one).

    Returns
    -------
    dict
        ``{"paths": [...], "stats": {"frames": [...]}, "failures": {frame: message}}``.
    """
    frame_list = _frames(frames)
    job = Job(str(stage), tuple(frame_list),
              Outputs(str(output), write_mdi, write_deep, deep_output),
              RenderOptions(**options), skip_existing)
    reporter = Reporter(len(frame_list), verbosity=-1 if quiet else 0)
    try:
        result = run_job(job, reporter, scheduler)
    finally:
        reporter.close()
    return {"paths": result.paths, "stats": result.stats(), "failures": dict(result.failures)}


def _frames(frames) -> list:
    """The frames of ``render(frames=...)``: a spec string as ``--frames`` reads it, one frame,
    or a list of numbers, each a finite frame, once each (as the command line dedupes)."""
    if frames is None:
        return [None]
    if isinstance(frames, str):
        return parse_frames(frames)
    if isinstance(frames, (bytes, dict)) or not hasattr(frames, "__iter__"):
        return [check_frame(frames)]
    out = dedupe(check_frame(f) for f in frames)
    if not out:
        raise UsageError("frames: an empty list (None renders the stage's earliest time)")
    if None in out and len(out) > 1:
        raise UsageError("frames: None (the earliest time) among frame numbers")
    return out
