"""``mdi-comp [render] STAGE``: a stage's soft-shadow AOVs."""

from __future__ import annotations

import json
import os

import click

from ..errors import UsageError
from ..examples import example_path
from ..exr import atomic_path, write_flat_aov
from ..render import RenderOptions, render_frame
from .options import node_options, parse_resolution


def default_output(stage: str) -> str:
    return os.path.splitext(os.path.basename(stage))[0] + ".shadow.exr"


def write_stats(path: str, frames: list[dict]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump({"frames": frames}, f, indent=2)


@click.command("render")
@click.argument("stage", required=False)
@click.option("--example", type=click.Choice(["poles_and_bush"]), default=None,
              help="Render a bundled example stage instead of STAGE.")
@click.option("--camera", default=None, help="Camera prim [render settings' camera, else first].")
@click.option("--light", "lights", multiple=True, help="Light prim path or name (repeatable).")
@click.option("--resolution", default=None, help="Image size WxH [render settings, else "
              "1920x1080].")
@click.option("--output", "-o", default=None, help="Shadow AOV EXR [<stage>.shadow.exr].")
@click.option("--mdi-resolution", type=int, default=None, help="MDI size N (N x N) [1024].")
@click.option("--buckets", type=click.Choice(["32", "64"]), default=None,
              help="Depth buckets [32].")
@node_options
def render(stage, example, camera, lights, resolution, output, mdi_resolution, buckets, samples,
           seed, threads, stats_path):
    """Render STAGE's shadow AOVs: one channel shadow.<light> per light, premultiplied by A."""
    if example:
        stage = example_path(example)
    if not stage:
        raise UsageError("missing STAGE (or --example NAME)")
    opts = RenderOptions(camera=camera, lights=list(lights) or None,
                         resolution=parse_resolution(resolution), mdi_resolution=mdi_resolution,
                         buckets=int(buckets) if buckets else None, samples=samples, seed=seed,
                         threads=threads)
    output = output or default_output(stage)
    result = render_frame(stage, None, opts)
    import time

    t0 = time.perf_counter()
    attrs = {"mdi:stage": os.path.abspath(stage), "mdi:camera": result.scene.camera.path,
             "mdi:seed": int(seed)}
    write_flat_aov(output, result.channels(), result.view.exr_world_to_camera(),
                   result.view.exr_world_to_ndc(), attrs)
    sec = result.seconds
    sec["write"] = time.perf_counter() - t0
    sec["total"] = sum(sec[k] for k in ("load", "mdi", "camera", "shadow", "write"))
    if stats_path:
        write_stats(stats_path, [{"frame": None, "seconds": sec,
                                  "lights": [lr.stats for lr in result.lights]}])
    click.echo(output)
