"""``mdi-comp [render] STAGE``: a stage's soft-shadow AOVs, and its deep files, over frames."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import click

from ..atomic import atomic_path, check_output
from ..errors import UsageError
from ..examples import example_path
from ..frames import expand, frame_name, literal, parse_frames
from ..job import Job, Outputs, check_frame_files, check_node_options, run_job
from ..pipeline import RenderOptions
from ..progress import Reporter
from .options import node_options, parse_data_window, parse_resolution


def default_outputs(stage: str, folder: str | None, frames: list, deep: bool) -> Outputs:
    """The main job's files: one folder per shot holding the AOV, the camera deep EXR, the deep
    AOV and one MDI per light, named after the stage (its name literal: a ``#`` in it is no
    frame token)."""
    stem = os.path.splitext(os.path.basename(stage))[0]
    folder = folder or f"{stem}_mdi"
    tok = ".####" if frames != [None] else ""

    def name(kind: str) -> str:
        return os.path.join(folder, f"{literal(stem)}.{kind}{tok}.exr")

    if not deep:
        return Outputs(name("shadow"))
    return Outputs(name("shadow"), mdi=name("mdi.{light}"), deep=name("camera_deep"),
                   deep_aov=name("deep_shadow"))


def choose_outputs(stage, output, output_dir, write_mdi, write_deep, deep_output, no_deep,
                   frames) -> Outputs:
    if output is None:
        base = default_outputs(stage, output_dir, frames, deep=not no_deep)
    else:
        folder = output_dir or ""
        base = Outputs(os.path.join(folder, output) if folder and not os.path.isabs(output)
                       else output)
    return Outputs(base.aov, mdi=write_mdi or base.mdi, deep=write_deep or base.deep,
                   deep_aov=deep_output or base.deep_aov)


def check_outputs(stage: str, outputs: Outputs, frames: list, stats_path: str | None,
                  contact_sheet: str | None) -> None:
    """Refuse, before the stage is read, outputs that could not be written (each flag's path at
    the first frame) and two outputs, or an output and the stage, that are one file at any
    frame (``--stats`` on one frame's AOV)."""
    named = [(f, p) for f, p in (("--output", outputs.aov), ("--write-mdi", outputs.mdi),
                                 ("--write-deep", outputs.deep),
                                 ("--deep-output", outputs.deep_aov),
                                 ("--beauty", outputs.beauty), ("--preview", outputs.preview))
             if p is not None]
    # --stats and --contact-sheet are single files: literal, whatever characters they hold.
    named += [(f, literal(p)) for f, p in (("--stats", stats_path),
                                           ("--contact-sheet", contact_sheet)) if p is not None]
    for flag, pattern in named:
        check_output(flag, expand(pattern, frames[0], light="light"))
    check_frame_files(named, frames, [("STAGE", stage)])


def write_contact_sheet(path: str, preview_pattern: str, frames: list) -> None:
    from .. import preview

    done = [f for f in frames if os.path.exists(expand(preview_pattern, f))]
    if done:
        preview.contact_sheet([expand(preview_pattern, f) for f in done], path,
                              labels=[frame_name(f) for f in done])


def write_stats(path: str, doc: dict) -> None:
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(doc, f, indent=2)


@click.command("render")
@click.argument("stage", required=False)
@click.option("--example", type=click.Choice(["poles_and_bush"]), default=None,
              help="Render a bundled example stage instead of STAGE.")
@click.option("--camera", default=None, help="Camera prim [render settings' camera, else first].")
@click.option("--light", "lights", multiple=True, help="Light prim path or name (repeatable).")
@click.option("--resolution", default=None,
              help="Image size WxH [render settings, else 1920x1080].")
@click.option("--data-window-ndc", type=float, nargs=4, default=None,
              metavar="XMIN YMIN XMAX YMAX",
              help="Render only this window of the frame, in NDC ((0, 0) bottom-left, (1, 1) "
              "top-right; beyond is overscan): a crop whose files keep their place in the "
              "frame [render settings' dataWindowNDC, else 0 0 1 1].")
@click.option("--frames", default=None, help="Frames: 1001-1100, 1-10x2, 5 or 1,3,7 "
              "[the stage's earliest time].")
@click.option("--output", "-o", default=None,
              help="Shadow AOV EXR (#### or %04d for the frame) [DIR/<stage>.shadow.exr].")
@click.option("--output-dir", default=None,
              help="Folder of the default outputs [<stage>_mdi].")
@click.option("--write-mdi", default=None, help="Light MDI deep EXRs ({light} = light name).")
@click.option("--write-deep", default=None, help="Camera deep EXR.")
@click.option("--deep-output", default=None, help="Deep shadow AOV EXR.")
@click.option("--no-deep", is_flag=True, help="Write no deep files in the default folder.")
@click.option("--beauty", default=None, help="pyrender beauty EXR (scene-linear ACEScg).")
@click.option("--preview", default=None, help="Composited preview PNG (beauty x shadows).")
@click.option("--contact-sheet", default=None, help="PNG grid of the frames' previews.")
@click.option("--mdi-resolution", type=int, default=None, help="MDI size N (N x N) [1024].")
@click.option("--buckets", type=click.Choice(["32", "64"]), default=None,
              help="Depth buckets [32].")
@click.option("--method", type=click.Choice(["mdi", "nobuckets", "pcf", "pcss"]), default="mdi",
              show_default=True, help="mdi: the paper; or a baseline to compare against.")
@click.option("--refine", type=click.IntRange(0, 4), default=0, show_default=True,
              help="Subdivision levels for meshes with a subdivisionScheme (0: the cage).")
@click.option("--denoise", is_flag=True,
              help="Edge-aware wavelet filter of the penumbra noise (flat AOV only).")
@click.option("--skip-existing", is_flag=True, help="Leave frames whose outputs exist.")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", default=None,
              help="Dask scheduler address: frames run as tasks on that cluster.")
@click.option("--tiles", type=click.IntRange(1, 4096), default=1, show_default=True,
              help="With --scheduler: split each frame into this many bands of rows, each a "
              "task (for one large frame).")
@click.option("--log-format", type=click.Choice(["text", "json"]), default="text",
              show_default=True, help="json: one JSON object per event.")
@click.option("-q", "--quiet", is_flag=True, help="Errors only.")
@click.option("-v", "--verbose", is_flag=True, help="Per-frame timings.")
@node_options
def render(stage, example, camera, lights, resolution, data_window_ndc, frames, output,
           output_dir, write_mdi, write_deep, deep_output, no_deep, beauty, preview,
           contact_sheet, mdi_resolution, buckets, method, refine, denoise, skip_existing,
           scheduler, tiles, log_format, quiet, verbose, samples, seed, full_fragment_samples,
           independent_rays, threads, stats_path):
    """Render STAGE's shadow AOVs: one channel shadow.<light> per light, premultiplied by A.

    Without --output, writes one folder per shot (<stage>_mdi/) holding the AOV, the camera deep
    EXR, the deep shadow AOV and each light's MDI; --no-deep leaves the deep files out.
    """
    if example:
        if stage:
            raise UsageError(f"STAGE {stage} and --example {example}: give one of them")
        stage = example_path(example)
    if not stage:
        raise UsageError("missing STAGE (or --example NAME)")
    frame_list = parse_frames(frames) if frames is not None else [None]
    opts = RenderOptions(camera=camera, lights=list(lights) or None,
                         resolution=parse_resolution(resolution),
                         data_window_ndc=parse_data_window(data_window_ndc),
                         mdi_resolution=mdi_resolution,
                         buckets=int(buckets) if buckets else None, samples=samples, seed=seed,
                         threads=threads, method=method, refine=refine, denoise=denoise,
                         coverage_samples=not full_fragment_samples,
                         independent_rays=independent_rays)
    check_node_options(opts)  # once for the job, before the stage is read
    if tiles > 1 and not scheduler:
        raise UsageError("--tiles needs --scheduler (tiles are Dask tasks)")
    if contact_sheet and not preview:
        raise UsageError("--contact-sheet needs --preview (the frames' previews it lays out)")
    outputs = choose_outputs(stage, output, output_dir, write_mdi, write_deep, deep_output,
                             no_deep, frame_list)
    outputs = replace(outputs, beauty=beauty, preview=preview)
    check_outputs(stage, outputs, frame_list, stats_path, contact_sheet)
    job = Job(stage, tuple(frame_list), outputs, opts, skip_existing)
    reporter = Reporter(len(frame_list), log_format, -1 if quiet else (1 if verbose else 0))
    try:
        result = run_job(job, reporter, scheduler, tiles)
    finally:
        reporter.close()
    if contact_sheet:
        write_contact_sheet(contact_sheet, outputs.preview, frame_list)
    if stats_path:
        write_stats(stats_path, result.stats())
    if log_format == "text" and not quiet:
        for p in result.paths:
            click.echo(p)
    if result.failures:
        raise click.exceptions.Exit(1)
