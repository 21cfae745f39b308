"""The node: MDI + camera fragments -> the soft-shadow AOV of one light (paper §3-4).

The work is ``mdi_shadow`` in ``nodes/src/shadow.c``; this module moves fragments into the MDI
(``mdi_footprints``), picks the filter weights for the light's shape and the depth bias, and
flattens the per-fragment result into the premultiplied AOV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _core
from .camera import View
from .errors import MdiCompError
from .fragments import Fragments
from .lights import LightModel
from .mdi import MDI
from .native import (
    FILTERS,
    METHODS,
    RECEIVER_DTYPE,
    SHADOW_PARAMS_DTYPE,
    SQUARES,
    camera_view_struct,
    filter_weights,
)
from .settings import samples_problem

# Default depth bias range, in units of the bucket size D. The z-test compares against the
# receiver's own plane, so the bias only has to absorb curvature and float rounding.
DEFAULT_BIAS = (0.02, 0.2)


@dataclass(frozen=True)
class NodeSettings:
    """Per-light settings of the node.

    samples : int
        Rays per receiver, a square number n*n (the paper uses 36).
    filter : str or None
        ``disk``, ``box``, ``corners`` or ``line``; None for the light's own shape.
    bias_min, bias_max : float or None
        Depth bias range in scene units; None for ``DEFAULT_BIAS`` times the bucket size.
    seed : int
    weights : numpy.ndarray or None
        Explicit (n, n) filter weights (the ``image`` filter); overrides ``filter``.
    method : str
        ``mdi`` (the paper), or a baseline: ``nobuckets``, ``pcf``, ``pcss``.
    pcf_radius : float
        ``pcf``: filter half size added to the footprint, in MDI pixels.
    slab_sides : bool
        ``mdi``: test every voxel (layered depth pixel x bucket) a ray passes through, so that no
        light slips through a wall steep in the MDI under a wide light (the paper's §5 "complete
        solution"); False keeps the paper's §3.2 test of two bits per boundary crossing. The two
        agree wherever a ray moves less than one MDI pixel per bucket.
    coverage_samples : bool
        Image path: a fragment of coverage c gets m x m samples, m = ceil(n sqrt(c)) (at least
        2), with the filter weights resampled to that grid, so that a pixel's fragments share
        about the n x n rays of one surface; its noise weighted by its coverage stays that of
        n x n rays. Fully covered fragments are unchanged. False gives every fragment n x n (a
        deep AOV's partial fragments then as clean as whole ones, at up to K times the rays).
    certificates : bool
        ``mdi``: decide the certain receivers (facing away, lit, umbra) without their samples.
        They are exact, so False gives bit-identical shadows, every receiver sampled (a check of
        the certificates, and of the ray test's independence of the order it tries buckets in).
    squares : str
        ``mdi``: when the culling's tables of ORed squares are built: ``"auto"`` once the
        searches promise enough to come, ``"never"`` (the OR pyramid answers every question) or
        ``"first"`` (before the first receiver). Answers are exact either way: the same bits,
        only the time differs (a check of the culling's two paths).
    independent_rays : bool
        ``mdi``: each sample's ray goes to a light cell of its own (a lattice pairing of the
        n x n cells of the transformed pixel and of the light, shifted at random per receiver),
        not to the cell that matches its place on the pixel (the paper's correlated rays, §3.2,
        which look smoother).
        Where a pixel's footprint is about as wide as the penumbra, correlated rays blur it by
        the sum of the two rather than their convolution: flat slats under a 0.53 degree sun,
        MAE 0.060 -> 0.032 against an area-sampled truth (the benchmark stages the same or
        lower: the fence 0.0029 -> 0.0024), at 3-8 % more node time. Filter weights follow the
        light cell.
    """

    samples: int = 36
    filter: str | None = None
    bias_min: float | None = None
    bias_max: float | None = None
    seed: int = 0
    weights: np.ndarray | None = None
    method: str = "mdi"
    pcf_radius: float = 1.5
    slab_sides: bool = True
    coverage_samples: bool = True
    certificates: bool = True
    squares: str = "auto"
    independent_rays: bool = False


def samples_per_axis(samples: int, what: str = "--samples") -> int:
    """n for n*n samples; refuses counts that make no grid (:func:`settings.samples_problem`),
    naming ``what``."""
    why = samples_problem(samples)
    if why:
        raise MdiCompError(f"{what} {samples}: {why}")
    return math.isqrt(int(samples))


def receivers(frags: Fragments, view: View, mdi: MDI, nthreads: int = 1,
              valid: np.ndarray | None = None) -> np.ndarray:
    """(M,) receivers of the fragments selected by ``valid`` (default: all valid ones)."""
    valid = frags.valid if valid is None else valid
    pos = np.ascontiguousarray(frags.position[valid], np.float32)
    nrm = np.ascontiguousarray(frags.normal[valid], np.float32)
    out = np.zeros(pos.shape[0], RECEIVER_DTYPE)
    _core.footprints(pos, nrm, camera_view_struct(view), mdi.view, out, nthreads)
    return out


def node_params(mdi: MDI, model: LightModel, settings: NodeSettings) -> tuple[np.ndarray,
                                                                               np.ndarray]:
    """The node's parameter struct and (n, n) filter weights for ``settings``."""
    n = samples_per_axis(settings.samples)
    if settings.weights is not None:
        weights = np.ascontiguousarray(settings.weights, np.float32)
        if weights.shape != (n, n) or not np.all(np.isfinite(weights)) or weights.min() < 0:
            raise MdiCompError(f"filter weights must be {n}x{n}, finite and >= 0")
    else:
        name = settings.filter or model.default_filter
        if name not in FILTERS:
            raise MdiCompError(f"filter {name!r}: expected one of {', '.join(FILTERS)} or image")
        weights = filter_weights(name, n)
    d = mdi.bucket_size
    bmin = DEFAULT_BIAS[0] * d if settings.bias_min is None else float(settings.bias_min)
    bmax = DEFAULT_BIAS[1] * d if settings.bias_max is None else float(settings.bias_max)
    if not (0.0 <= bmin <= bmax):
        raise MdiCompError(f"bias range [{bmin}, {bmax}] must satisfy 0 <= biasMin <= biasMax")
    prm = np.zeros((), SHADOW_PARAMS_DTYPE)
    prm["n"] = n
    prm["perspective"] = int(model.perspective)
    prm["spherical"] = int(model.spherical)
    prm["planar"] = int(model.planar)  # behind a rect or disk light: it emits only toward -Z
    prm["tan_half_angle"] = model.tan_half_angle
    prm["half_x"], prm["half_y"] = model.half_x, model.half_y
    prm["bias_min"], prm["bias_max"] = bmin, bmax
    prm["seed"] = np.uint64(settings.seed % 2**64)
    if settings.method not in METHODS:
        raise MdiCompError(f"--method {settings.method}: expected one of {', '.join(METHODS)}")
    prm["method"] = METHODS[settings.method]
    prm["pcf_radius"] = float(settings.pcf_radius)
    prm["slab_sides"] = int(bool(settings.slab_sides))
    prm["coverage_samples"] = int(bool(settings.coverage_samples))
    prm["certificates"] = int(bool(settings.certificates))
    prm["independent_rays"] = int(bool(settings.independent_rays))
    if settings.squares not in SQUARES:
        raise MdiCompError(f"squares {settings.squares!r}: expected one of {', '.join(SQUARES)}")
    prm["squares"] = SQUARES[settings.squares]
    return prm, weights


def add_counts(total: dict | None, part: dict) -> None:
    """Add the node's receiver counts ``part`` into ``total`` (see :data:`COUNTS`)."""
    if total is not None:
        for key, value in part.items():
            total[key] = total.get(key, 0) + value


#: What the node's ``counts`` hold: receivers shaded; of them, those facing away from the whole
#: light (or behind a planar one: 1), certainly lit (no bucket bit the rays can reach: 0),
#: certainly in umbra (every ray's run starts on a set bit, or every sample's z-test hits: 1) and
#: shaded by their samples; and the samples whose ray walked the MDI (not settled by the horizon
#: or the z-test). Sums: the same for any thread count or split into tiles.
COUNTS = ("receivers", "facing_away", "lit", "umbra", "sampled", "rays")


def shade(mdi: MDI, model: LightModel, rcv: np.ndarray, ids: np.ndarray,
          settings: NodeSettings, nthreads: int = 1, counts: dict | None = None) -> np.ndarray:
    """Occluded fraction of the light for each receiver, (M,) float32 in [0, 1]; how they were
    decided is added into ``counts`` when given (keys :data:`COUNTS`)."""
    prm, weights = node_params(mdi, model, settings)
    out = np.zeros(rcv.shape[0], np.float32)
    add_counts(counts, _core.shadow(mdi.offset, mdi.count, mdi.mask, mdi.depth, mdi.steep,
                                    mdi.nbuckets, mdi.bucket_base, mdi.bucket_size, mdi.view,
                                    prm, weights,
                                    np.ascontiguousarray(rcv),
                                    np.ascontiguousarray(ids, np.uint64), out, nthreads))
    return out


def shadow_aov(mdi: MDI, model: LightModel, frags: Fragments, view: View,
               settings: NodeSettings, nthreads: int = 1,
               rows: tuple[int, int] | None = None,
               counts: dict | None = None,
               key: tuple[int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The light's shadow AOV (only image rows [rows[0], rows[1]) when ``rows`` is given: a tile,
    bit-identical to the same rows of the whole image). How the rows' receivers were decided is
    added into ``counts`` when given (keys :data:`COUNTS`). ``key`` (x0, y0, width) places the
    image in the frame whose pixels key the random numbers (``mdi_pixel_key`` in mdi.h: a data
    window's origin in its display window, and the display window's width); None: the image is
    the frame, (0, 0, W).

    Returns
    -------
    flat : numpy.ndarray
        (H, W) float32: sum over the pixel's fragments of coverage * occluded fraction, i.e. the
        shadow premultiplied by the pixel's alpha.
    per_fragment : numpy.ndarray
        (H, W, K) float32 occluded fraction of each fragment (0 in unused slots).
    """
    h, w, k = frags.depth.shape
    key = (0, 0, w) if key is None else tuple(int(v) for v in key)
    y0, y1 = (0, h) if rows is None else (min(max(rows[0], 0), h), min(max(rows[1], 0), h))
    y1 = max(y0, y1)
    prm, weights = node_params(mdi, model, settings)
    # The kernel writes every slot of its rows: only rows outside a tile need zeros (and the
    # pages of a whole image are first touched by the kernel's threads, not here).
    alloc = np.empty if (y0, y1) == (0, h) else np.zeros
    per_fragment = alloc((h, w, k), np.float32)
    flat = alloc((h, w), np.float32)
    f32 = np.float32
    part = _core.shadow_image(mdi.offset, mdi.count, mdi.mask, mdi.depth, mdi.steep,
                              mdi.nbuckets, mdi.bucket_base, mdi.bucket_size, mdi.view, prm,
                              weights,
                              camera_view_struct(view), w, h, k,
                              np.ascontiguousarray(frags.nfrag, np.int32),
                              np.ascontiguousarray(frags.position, f32),
                              np.ascontiguousarray(frags.normal, f32),
                              np.ascontiguousarray(frags.coverage, f32), key, y0, y1,
                              per_fragment,
                              flat, nthreads)
    add_counts(counts, part)
    return flat, per_fragment
