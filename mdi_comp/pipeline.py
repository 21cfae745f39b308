"""One frame, end to end: stage -> scene -> light MDIs and camera fragments -> node -> AOV file.

``render_frame`` is a pure function of (stage, time, options): what makes frames safe to hand to
other processes or machines, and outputs identical across thread counts.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .camera import View, data_window, data_window_problem, make_view
from .errors import MdiCompError
from .fragments import camera_fragments
from .lights import light_model
from .mdi import build_mdi, fit_view, view_depths
from .memory import check_memory
from .native import default_threads
from .node import NodeSettings, samples_per_axis, shadow_aov
from .scene import Light, Scene
from .settings import BUCKET_COUNTS, RESOLUTION_RANGE

DEFAULT_RESOLUTION = (1920, 1080)
DEFAULT_MDI_RESOLUTION = 1024
DEFAULT_BUCKETS = 32
DEFAULT_SAMPLES = 36
MAX_PIXELS = 16384 * 16384
SUBPIXEL = 4
MAX_FRAGMENTS = 4


@dataclass
class RenderOptions:
    """What a run was asked for; None means "not given" (the schema, then the default, decide).

    Most attributes mirror the CLI flags of ``mdi-comp STAGE``. Beyond them:
    ``slab_sides=False`` keeps the paper's two-bits-per-crossing ray test,
    ``steep_masks=False`` renders the MDI without slopes (every surface then counts as steep: the
    slab sides widen leaves under wide lights, as they do with an MDI file of another writer) and
    ``coverage_samples=False`` gives every fragment all the samples and ``independent_rays``
    (``--independent-rays``) gives each ray a light cell of its own (see ``NodeSettings``),
    ``fit_depth`` ends the buckets at the farthest receiver (on: thinner buckets), ``subpixel``
    and ``max_fragments`` shape the camera pass (4 x 4 samples, 4 fragments a pixel).
    ``data_window_ndc`` (``--data-window-ndc``) overrides the stage's UsdRender
    ``dataWindowNDC``: a crop or an overscan of the frame.
    """

    camera: str | None = None
    lights: list[str] | None = None
    resolution: tuple[int, int] | None = None
    data_window_ndc: tuple[float, float, float, float] | None = None
    mdi_resolution: int | None = None
    buckets: int | None = None
    samples: int | None = None
    seed: int = 0
    threads: int | None = None
    fit_depth: bool = True
    method: str = "mdi"
    slab_sides: bool = True
    steep_masks: bool = True
    coverage_samples: bool = True
    independent_rays: bool = False
    refine: int = 0
    denoise: bool = False
    subpixel: int = SUBPIXEL
    max_fragments: int = MAX_FRAGMENTS

    @property
    def nthreads(self) -> int:
        return self.threads if self.threads else default_threads()


@dataclass
class LightResult:
    """One light's AOV, its MDI and what ``--stats`` reports of it."""

    light: Light
    flat: np.ndarray
    per_fragment: np.ndarray
    stats: dict
    mdi: object = None
    model: object = None
    settings: object = None  # the NodeSettings the node ran with


@dataclass
class FrameResult:
    """Everything one frame produced, before it is written.

    ``view`` is the camera bound to the rendered pixels (the data window), ``display`` to the
    whole frame (the display window; None: the same as ``view``), ``data_window`` where the
    first lies in the second (((x0, y0), (x1, y1)), inclusive).
    """

    scene: Scene
    view: object
    fragments: object
    lights: list[LightResult] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    display: View | None = None
    data_window: tuple | None = None

    @property
    def display_view(self) -> View:
        return self.view if self.display is None else self.display

    @property
    def window(self) -> tuple:
        """The data window, ((x0, y0), (x1, y1)) inclusive in the display window's pixels."""
        if self.data_window is not None:
            return self.data_window
        h, w = self.fragments.nfrag.shape
        return (0, 0), (w - 1, h - 1)

    @property
    def pixel_key(self) -> tuple[int, int, int]:
        """(x0, y0, display width): what keys each pixel's random numbers (mdi_pixel_key)."""
        (x0, y0), _ = self.window
        return x0, y0, self.display_view.width

    @property
    def alpha(self) -> np.ndarray:
        return self.fragments.alpha

    def channels(self) -> dict[str, np.ndarray]:
        """``A`` and one ``shadow.<light>`` channel per light, premultiplied by ``A``."""
        out = {"A": self.alpha}
        for lr in self.lights:
            out[f"shadow.{lr.light.name}"] = lr.flat
        return out


def _setting(flag, light: Light, key: str, default):
    """CLI flag > MdiShadowAPI attribute > default."""
    if flag is not None:
        return flag
    value = light.settings.get(key)
    return default if value is None else value


def _origin(flag: str, value, light: Light, key: str) -> str:
    """What to name for a setting's value: the flag when given, else the light's attribute."""
    return flag if value is not None or light.settings.get(key) is None else \
        f"{light.path}: mdi:{key}"


def check_int(value, name: str, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi], else one MdiCompError line naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise MdiCompError(f"{name} {value}: must be an integer in [{lo}, {hi}]")
    return int(value)


def image_weights_for(light: Light, samples: int):
    """The ``image`` filter: the light's shape from ``mdi:filterImage``."""
    if light.settings.get("filter") != "image":
        return None
    from .filter_image import image_weights

    path = light.settings.get("filterImage")
    if not path:
        raise MdiCompError(f"{light.path}: mdi:filter is 'image' but mdi:filterImage is not set")
    return image_weights(path, samples_per_axis(samples))


def select_lights(scene: Scene, opts: RenderOptions) -> list[Light]:
    """The lights that get a channel: all with shadows enabled, or those named with --light."""
    if opts.lights:
        return list(scene.lights)  # read_scene already kept only the named ones
    return [lt for lt in scene.lights if lt.shadow_enable and lt.settings.get("enable", True)]


def validate_scene(scene: Scene) -> None:
    """One clear error for a stage the node cannot shade."""
    where = scene.stage_path or "stage"
    if scene.camera is None:
        raise MdiCompError(f"{where}: no camera (add a UsdGeom.Camera or pass --camera)")
    if not scene.lights:
        raise MdiCompError(f"{where}: no light (add a UsdLux Distant/Rect/Sphere/DiskLight)")
    if scene.triangles.shape[0] == 0:
        raise MdiCompError(f"{where}: no geometry to cast or receive shadows")


def camera_bytes(w: int, h: int, opts: RenderOptions, triangles: int = 0) -> int:
    """Peak memory of the camera pass and the node's per-fragment arrays (and, for a dense
    asset, the camera pass's hierarchical z: 28 bytes a triangle)."""
    sub = opts.subpixel * opts.subpixel
    per_frag = 4 * (3 + 3 + 1 + 1 + 3 + 1) + 112 + 8 + 4 + 4  # fragments, receiver, id, out
    return w * h * (8 * sub + opts.max_fragments * per_frag + 4 + 8) + 28 * triangles


def mdi_bytes_before_depths(n: int, buckets: int) -> int:
    """The MDI's fixed part (offset, count, bitmask and steep mask: 8 + 2R), the fill's cursor,
    the OR pyramid (8 bytes a pixel at level 0, then an OR and an AND level of a quarter each
    time: 8 + 2 * 8/3), the node's depth tails (two floats a pixel: shade.h) and its squares
    (six levels in the mask's width, built when the culling searches deep: cull.h)."""
    return n * n * (4 + 4 + 2 * (buckets // 8) + 4 + 14 + 8 + 6 * (buckets // 8))


def resolution_of(scene: Scene, opts: RenderOptions) -> tuple[int, int]:
    """The frame's size (the display window): --resolution > the stage's > the default."""
    w, h = opts.resolution or scene.resolution or DEFAULT_RESOLUTION
    if w < 1 or h < 1 or w * h > MAX_PIXELS:
        raise MdiCompError(f"--resolution {w}x{h}: must be at least 1x1 and at most "
                           f"{MAX_PIXELS} pixels")
    return int(w), int(h)


def data_window_of(scene: Scene, opts: RenderOptions, w: int, h: int) -> tuple | None:
    """The pixels to render of the ``w`` x ``h`` frame, ((x0, y0), (x1, y1)) inclusive, from
    --data-window-ndc > the stage's ``dataWindowNDC`` (None: the whole frame), their camera pass
    within the memory left: one MdiCompError line naming the flag or the stage's attribute."""
    rs = scene.render_settings or {}
    ndc, where = opts.data_window_ndc, "--data-window-ndc"
    if ndc is None:
        ndc, where = rs.get("dataWindowNDC"), rs.get("dataWindowNDC:where", "dataWindowNDC")
    if ndc is not None:
        why = data_window_problem(ndc)
        if why:
            raise MdiCompError(f"{where} {tuple(ndc)}: {why}")
        ndc = tuple(float(v) for v in ndc)
        if ndc == (0.0, 0.0, 1.0, 1.0):
            ndc = None
    box = None if ndc is None else _pixels_of(where, ndc, w, h)
    (x0, y0), (x1, y1) = box or ((0, 0), (w - 1, h - 1))
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    name, value = ("--resolution", f"{w}x{h}") if box is None else (where, f"{ndc} ({bw}x{bh})")
    if bw * bh > MAX_PIXELS:
        raise MdiCompError(f"{name} {value}: more than {MAX_PIXELS} pixels")
    need = camera_bytes(bw, bh, opts, int(scene.triangles.shape[0]))
    if box is not None and opts.fit_depth:  # the whole frame's pass too (_frame_receivers)
        need += camera_bytes(w, h, opts, int(scene.triangles.shape[0]))
    check_memory(name, value, need)
    return box


def _pixels_of(where: str, ndc: tuple, w: int, h: int) -> tuple:
    try:
        box = data_window(w, h, ndc)
    except MdiCompError:
        raise MdiCompError(f"{where} {ndc}: holds no pixel centre of the {w}x{h} "
                           "frame") from None
    return None if box == ((0, 0), (w - 1, h - 1)) else box


def mdi_size(light: Light, resolution: int | None = None,
             buckets: int | None = None) -> tuple[int, int]:
    """(resolution, buckets) of ``light``'s MDI: the flag (None: not given) > its MdiShadowAPI
    attribute > the default; an integer resolution in [8, 65536], 32 or 64 buckets, and the
    MDI's buffers within the memory left: one MdiCompError line naming the flag or the light's
    attribute, before anything is allocated."""
    res_from = _origin("--mdi-resolution", resolution, light, "resolution")
    res = check_int(_setting(resolution, light, "resolution", DEFAULT_MDI_RESOLUTION),
                     res_from, *RESOLUTION_RANGE)
    nb = _setting(buckets, light, "buckets", DEFAULT_BUCKETS)
    if nb not in BUCKET_COUNTS:
        nb_from = _origin("--buckets", buckets, light, "buckets")
        raise MdiCompError(f"{nb_from} {nb}: must be 32 or 64"
                           + (f" ({light.path})" if nb_from == "--buckets" else ""))
    check_memory(res_from, str(res), mdi_bytes_before_depths(res, nb))
    return res, int(nb)


def shade_light(scene: Scene, light: Light, view, frags, opts: RenderOptions,
                seconds: dict, rows=None, node: bool = True, key=None,
                fit_to: np.ndarray | None = None) -> LightResult:
    """Build one light's MDI and run the node over the camera fragments (of ``rows`` only when
    given; not at all when ``node`` is False: the MDI alone, for a tiled frame's writer; ``key``
    as :func:`mdi_comp.node.shadow_aov`'s). The buckets end at the farthest of ``fit_to``
    (world points; None: the fragments' own)."""
    res, buckets = mdi_size(light, opts.mdi_resolution, opts.buckets)
    samples = int(_setting(opts.samples, light, "samples", DEFAULT_SAMPLES))
    samples_per_axis(samples, _origin("--samples", opts.samples, light, "samples"))
    lo, hi = scene.bounds
    center = 0.5 * (lo + hi)
    model = light_model(light, center)
    t0 = _time.perf_counter()
    mview = fit_view(model, scene.triangles, res, opts.nthreads)
    receivers = frags.position[frags.valid] if fit_to is None else fit_to
    casters = scene.triangles
    if light.shadow_excluded:  # light linking: these prims cast no shadow for this light
        casters = casters[~np.isin(scene.prim_ids, np.asarray(light.shadow_excluded))]
    mdi = build_mdi(casters, mview, buckets, opts.nthreads,
                    receiver_depths=view_depths(mview, receivers) if opts.fit_depth else None,
                    slopes=opts.steep_masks)
    t1 = _time.perf_counter()
    settings = NodeSettings(samples=samples, filter=light.settings.get("filter"),
                            bias_min=light.settings.get("biasMin"),
                            bias_max=light.settings.get("biasMax"), seed=opts.seed,
                            weights=image_weights_for(light, samples), method=opts.method,
                            slab_sides=opts.slab_sides, coverage_samples=opts.coverage_samples,
                            independent_rays=opts.independent_rays)
    counts: dict = {}
    if node:
        try:
            flat, per_fragment = shadow_aov(mdi, model, frags, view, settings, opts.nthreads,
                                            rows, counts, key)
        except MdiCompError as exc:  # a setting of this light's (its bias, its filter)
            raise MdiCompError(f"{light.path}: {exc}") from exc
    else:
        per_fragment = np.zeros(frags.depth.shape, np.float32)
        flat = np.zeros(frags.depth.shape[:2], np.float32)
    if opts.denoise and node:
        from .denoise import denoise_aov

        flat = denoise_aov(flat, frags, nthreads=opts.nthreads)
    t2 = _time.perf_counter()
    seconds["mdi"] = seconds.get("mdi", 0.0) + (t1 - t0)
    seconds["shadow"] = seconds.get("shadow", 0.0) + (t2 - t1)
    st = mdi.stats()
    stats = {"name": light.name, "path": light.path, "resolution": res, "buckets": buckets,
             "samples": samples, "coverage_samples": opts.coverage_samples,
             "independent_rays": opts.independent_rays, **st,
             "bucket_base": mdi.bucket_base,
             "bucket_size": mdi.bucket_size, "receivers": counts}
    return LightResult(light, flat, per_fragment, stats, mdi, model, settings)


def render_scene(scene: Scene, opts: RenderOptions, rows=None, node: bool = True) -> FrameResult:
    """Camera pass and every light's MDI and AOV for an already-read scene (see
    :func:`shade_light` for ``rows`` and ``node``)."""
    validate_scene(scene)
    w, h = resolution_of(scene, opts)
    box = data_window_of(scene, opts, w, h)
    rs = scene.render_settings or {}
    display = make_view(scene.camera, w, h,
                        rs.get("aspectRatioConformPolicy") or "expandAperture",
                        float(rs.get("pixelAspectRatio") or 1.0))
    view = display if box is None else display.crop(box)
    seconds: dict = {}
    t0 = _time.perf_counter()
    frags = camera_fragments(scene.triangles, scene.colors, view, opts.subpixel,
                             opts.max_fragments, opts.nthreads)
    fit_to = _frame_receivers(scene, opts, display, frags, box)
    seconds["camera"] = _time.perf_counter() - t0
    result = FrameResult(scene, view, frags, seconds=seconds,
                         display=None if box is None else display, data_window=box)
    for light in select_lights(scene, opts):
        result.lights.append(shade_light(scene, light, view, frags, opts, seconds, rows, node,
                                         result.pixel_key, fit_to))
    return result


def _frame_receivers(scene: Scene, opts: RenderOptions, display: View, frags,
                     box) -> np.ndarray | None:
    """The receivers the MDIs' buckets are fitted to when only a window of the frame is
    rendered: the whole frame's as well as the window's, so that a crop's MDIs are the whole
    frame's and its pixels the same (crops of a frame put together give the frame). None when
    the window holds the frame (its receivers are the frame's and more) or nothing is fitted."""
    if box is None or not opts.fit_depth:
        return None
    w, h = display.width, display.height
    (x0, y0), (x1, y1) = box
    if x0 <= 0 and y0 <= 0 and x1 >= w - 1 and y1 >= h - 1:
        return None
    whole = camera_fragments(scene.triangles, scene.colors, display, opts.subpixel,
                             opts.max_fragments, opts.nthreads)
    return np.concatenate([whole.position[whole.valid], frags.position[frags.valid]])



def render_frame(stage_path: str, time: float | None, opts: RenderOptions, rows=None,
                 node: bool = True) -> FrameResult:
    """Read ``stage_path`` at ``time`` and render it (see :func:`shade_light`)."""
    t0 = _time.perf_counter()
    # The only pxr user, imported when work starts: its import (a fifth of a second) is part of
    # what reading USD costs, so ``load`` counts it.
    from .stage import read_scene

    scene = read_scene(stage_path, time=time, camera=opts.camera, lights=opts.lights,
                       refine=opts.refine, nthreads=opts.nthreads)
    load = _time.perf_counter() - t0
    result = render_scene(scene, opts, rows, node)
    result.seconds = {"load": load, "mdi": 0.0, "camera": 0.0, "shadow": 0.0, **result.seconds}
    return result
