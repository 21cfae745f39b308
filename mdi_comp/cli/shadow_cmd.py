"""``mdi-comp shadow``: shadow AOVs from files alone (light MDIs + a camera deep EXR), no stage.

The deep-compositing path: a renderer writes the camera deep EXR, ``mdi-comp STAGE --write-mdi``
(or any tool) writes the lights' MDIs, and this command runs the node on them. Every input is read
and checked before anything is written, so a bad input leaves no output file.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass, field

import click

from ..atomic import atomic_path, check_distinct, check_output, committed_together
from ..deep import read_camera_deep_file, read_mdi_exr, write_deep_aov
from ..errors import MdiCompError, UsageError
from ..exr import framing_of, header_int, write_flat_aov
from ..native import default_threads
from ..node import NodeSettings, samples_per_axis, shadow_aov
from ..pipeline import DEFAULT_SAMPLES, image_weights_for
from ..settings import RESOLUTION_RANGE
from .options import node_options

# Header attributes of the camera deep EXR that the AOV keeps (what shot and frame it is).
_CARRIED = ("mdi:stage", "mdi:camera", "mdi:frame")


@dataclass
class ShadowInputs:
    """What the node needs, read from files: camera fragments and view, and per light
    (MDI, info dict of :func:`deep.read_mdi_exr`)."""

    fragments: object
    view: object
    header: dict
    lights: list = field(default_factory=list)


def _lights_from(path: str):
    """The UsdLux lights of a USD layer (no geometry or camera needed)."""
    from ..stage import read_scene

    lights = read_scene(path).lights
    if not lights:
        raise MdiCompError(f"--light-from {path}: no UsdLux light in that layer")
    return lights


def load_inputs(mdi_paths: list[str], deep_path: str, light_from: str | None = None,
                mdi_resolution: int | None = None, threads: int | None = None) -> ShadowInputs:
    """Read and check the camera deep EXR and every MDI (MdiCompError on the first bad one);
    with ``light_from``, build the lights' MDIs from the camera's samples (``warp.py``)."""
    if not mdi_paths and not light_from:
        raise UsageError("--mdi: give at least one light MDI (or --light-from LIGHTS.usda)")
    cam = read_camera_deep_file(deep_path)
    inputs = ShadowInputs(cam.fragments, cam.view, cam.header)
    entries = [(path, *read_mdi_exr(path)) for path in mdi_paths]
    if light_from:
        from ..warp import mdis_from_deep

        lights = _lights_from(light_from)
        if not cam.fragments.valid.any():
            raise MdiCompError(f"{deep_path}: no deep samples, nothing for --light-from to build "
                               "the lights' MDIs from")
        try:  # the flag, else each light's MdiShadowAPI settings, checked as a stage render's
            warped = mdis_from_deep(cam.fragments, cam.view, lights, mdi_resolution, None,
                                    threads or default_threads())
        except MdiCompError as exc:
            raise type(exc)(f"--light-from {light_from}: {exc}") from None
        entries += [(light_from, mdi, info) for mdi, info in warped]
    seen: dict[str, str] = {}
    for path, mdi, info in entries:
        name = info["name"]
        if name in seen:
            raise MdiCompError(f"{path}: light {name!r} already given by {seen[name]} (one "
                               f"channel shadow.{name} per light)")
        seen[name] = path
        inputs.lights.append((mdi, {**info, "file": path}))
    return inputs


@contextlib.contextmanager
def _named(info: dict):
    """An error from a light's own settings (its MDI header's, its layer's) names the file and
    the light, not a flag that was not given."""
    try:
        yield
    except MdiCompError as exc:
        raise type(exc)(f"{info.get('file', '?')}: {info['path']}: {exc}") from exc


def node_settings(info: dict, samples: int | None, seed: int,
                  coverage_samples: bool = True, independent_rays: bool = False) -> NodeSettings:
    """The node's settings for one light: --samples > the light's MdiShadowAPI > 36, as
    ``mdi-comp STAGE`` picks them (the MDI header carries the light's settings)."""
    light = info["light"]
    st = info["settings"]
    n = int(samples if samples is not None else st.get("samples") or DEFAULT_SAMPLES)
    if samples is not None:
        samples_per_axis(n)
    else:
        with _named(info):
            samples_per_axis(n, "mdi:settings:samples")
    return NodeSettings(samples=n, filter=st.get("filter"), bias_min=st.get("biasMin"),
                        bias_max=st.get("biasMax"), seed=int(seed),
                        weights=image_weights_for(light, n), coverage_samples=coverage_samples,
                        independent_rays=independent_rays)


def shade_inputs(inputs: ShadowInputs, samples: int | None = None, seed: int = 0,
                 threads: int | None = None, coverage_samples: bool = True,
                 independent_rays: bool = False) -> list[dict]:
    """Run the node for every light. Returns per light: name, path, flat, per_fragment, stats."""
    nthreads = threads or default_threads()
    settings = [node_settings(info, samples, seed, coverage_samples, independent_rays)
                for _, info in inputs.lights]
    key = framing_of(inputs.header).pixel_key  # a crop's pixels: the whole frame's numbers
    out = []
    for (mdi, info), st in zip(inputs.lights, settings, strict=True):
        t0 = time.perf_counter()
        counts: dict = {}
        with _named(info):  # its bias, its filter
            flat, per_fragment = shadow_aov(mdi, info["model"], inputs.fragments, inputs.view,
                                            st, nthreads, counts=counts, key=key)
        out.append({"name": info["name"], "path": info["path"], "flat": flat,
                    "per_fragment": per_fragment,
                    "stats": {"name": info["name"], "path": info["path"], "samples": st.samples,
                              "coverage_samples": st.coverage_samples,
                              "independent_rays": st.independent_rays, **mdi.stats(),
                              "buckets": mdi.nbuckets,
                              "bucket_base": mdi.bucket_base, "bucket_size": mdi.bucket_size,
                              "receivers": counts, "seconds": time.perf_counter() - t0}})
    return out


def shadow_files(mdi_paths: list[str], deep_path: str, output: str,
                 deep_output: str | None = None, samples: int | None = None, seed: int = 0,
                 threads: int | None = None, light_from: str | None = None,
                 mdi_resolution: int | None = None, coverage_samples: bool = True,
                 stats_path: str | None = None, independent_rays: bool = False) -> dict:
    """The ``shadow`` command as a function: read, shade, write; returns a stats document.

    Writes the flat AOV ``output`` (``A`` and ``shadow.<light>``, premultiplied by ``A``, with
    the camera's ``worldToCamera``/``worldToNDC``), if given the deep AOV ``deep_output`` and
    the stats document ``stats_path``: all of them or none.
    """
    named = [("--output", output), ("--deep-output", deep_output), ("--stats", stats_path)]
    for flag, path in named:
        if path is not None:
            check_output(flag, path)
    check_distinct(named, [("--deep", deep_path), *(("--mdi", p) for p in mdi_paths),
                           ("--light-from", light_from)])
    t0 = time.perf_counter()
    inputs = load_inputs(list(mdi_paths), deep_path, light_from, mdi_resolution, threads)
    t1 = time.perf_counter()
    results = shade_inputs(inputs, samples, seed, threads, coverage_samples, independent_rays)
    t2 = time.perf_counter()
    with committed_together():  # the AOVs and the stats, or none of them
        _write(inputs, results, output, deep_output, deep_path, mdi_paths, seed)
        t3 = time.perf_counter()
        doc = {"inputs": {"deep": os.path.abspath(deep_path),
                          "mdi": [os.path.abspath(p) for p in mdi_paths]},
               "outputs": [p for p in (output, deep_output) if p],
               "seconds": {"read": t1 - t0, "shadow": t2 - t1, "write": t3 - t2,
                           "total": t3 - t0},
               "lights": [r["stats"] for r in results]}
        if stats_path:
            _write_stats(stats_path, doc)
    return doc


def _write(inputs: ShadowInputs, results: list[dict], output: str, deep_output: str | None,
           deep_path: str, mdi_paths, seed: int) -> None:
    """The flat and deep AOVs, inside :func:`shadow_files`' set of outputs renamed together."""
    attrs = {k: inputs.header[k] for k in _CARRIED if k in inputs.header}
    attrs.update({"mdi:deep": os.path.abspath(deep_path), "mdi:seed": header_int(seed)})
    if mdi_paths:  # none with --light-from alone (and EXR has no empty lists)
        attrs["mdi:mdis"] = [os.path.abspath(p) for p in mdi_paths]
    channels = {"A": inputs.fragments.alpha}
    channels.update({f"shadow.{r['name']}": r["flat"] for r in results})
    view = inputs.view
    framing = framing_of(inputs.header)  # the input's windows: the AOVs line up with its plate
    write_flat_aov(output, channels, view.exr_world_to_camera(), view.exr_world_to_ndc(), attrs,
                   framing)
    if deep_output:
        write_deep_aov(deep_output, inputs.fragments, view,
                       {r["name"]: r["per_fragment"] for r in results}, attrs, framing)


def _write_stats(path: str, doc: dict) -> None:
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(doc, f, indent=2)


@click.command("shadow")
@click.option("--mdi", "mdis", multiple=True, metavar="MDI.exr",
              help="A light's MDI deep EXR (repeatable): one shadow.<light> channel each.")
@click.option("--deep", "deep_path", required=True, metavar="CAMERA.exr",
              help="Camera deep EXR: ours, or any renderer's with worldToCamera and worldToNDC.")
@click.option("--output", "-o", required=True, metavar="OUT.exr", help="Flat shadow AOV EXR.")
@click.option("--deep-output", default=None, metavar="DEEP.exr", help="Deep shadow AOV EXR.")
@click.option("--light-from", default=None, metavar="LIGHTS.usda",
              help="Lights from a USD layer, their MDIs warped from the camera's deep samples "
              "(what the camera never saw casts no shadow).")
@click.option("--mdi-resolution", type=click.IntRange(*RESOLUTION_RANGE), default=None,
              help="With --light-from: the warped MDIs' size [schema, else 1024].")
@node_options
def shadow(mdis, deep_path, output, deep_output, light_from, mdi_resolution, samples, seed,
           full_fragment_samples, independent_rays, threads, stats_path):
    """Shadow AOVs from a camera deep EXR and light MDIs alone (no stage).

    \b
      mdi-comp shadow --mdi sun.exr --mdi area.exr --deep cam.exr -o shadow.exr
      mdi-comp shadow --deep cam.exr --light-from lights.usda -o shadow.exr
    """
    doc = shadow_files(list(mdis), deep_path, output, deep_output, samples, seed, threads,
                       light_from, mdi_resolution, not full_fragment_samples, stats_path,
                       independent_rays)
    for p in doc["outputs"]:
        click.echo(p)
