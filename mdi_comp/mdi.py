"""The light's multi-layer depth image (MDI): every surface depth along every light ray.

Rasterised in C (``nodes/src/raster.c``) in two passes over the triangles, a count and a fill, so
that the compact MDI of the paper's §4.1 lands straight in numpy arrays: per layered depth pixel
an offset into one linear depth array (-1 when empty), a count and a bucket bitmask; the depths
sorted within each pixel. Its size is exactly ``P*Q*(R + 8) + 4*S`` bytes; the slope of each depth
pixel's surface and the steep masks made from them (what the node's rays need to tell a leaf from
a wall, ``nodes/include/mdi/mdi.h``) add ``P*Q*R + 4*S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core, memory
from .errors import MdiCompError
from .lights import LightModel
from .memory import check_memory
from .native import make_view
from .scene import transform_points
from .settings import BUCKET_COUNTS

# Steeper than this many buckets a pixel is steep (MDI_STEEP_SLOPE in nodes/include/mdi/mdi.h).
STEEP_SLOPE = 0.25

# Margin of the window around the geometry, in MDI pixels, and of the depth range, relative.
_WINDOW_MARGIN_PX = 1.0
_DEPTH_MARGIN = 1e-4


@dataclass
class MDI:
    """A compact MDI and the projection it was rendered with.

    Attributes
    ----------
    view : numpy.ndarray
        The ``mdi_view`` struct (light space, window, resolution).
    nbuckets : int
        N, 32 or 64.
    bucket_base, bucket_size : float
        B and D: bucket k holds depths in [B + kD, B + (k+1)D).
    offset, count : numpy.ndarray
        (Q, P) int32.
    mask : numpy.ndarray
        (Q, P) uint32 or uint64 bucket bitmasks.
    depth : numpy.ndarray
        (S,) float32, sorted within each layered depth pixel.
    slope : numpy.ndarray or None
        (S,) float32: the depth each depth pixel's surface gains over one MDI pixel (the larger
        of x and y). An MDI read from a file holds +inf or 0 (steep or not: the file keeps only
        that). None: no slopes (an MDI from depths alone).
    steep : numpy.ndarray or None
        (Q, P), typed as ``mask``: bit k is set where a depth pixel of bucket k is steeper than a
        quarter bucket a pixel (its slope over D). None: every surface counts as steep (the node
        then tests every surface along every run).
    """

    view: np.ndarray
    nbuckets: int
    bucket_base: float
    bucket_size: float
    offset: np.ndarray
    count: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    slope: np.ndarray | None = None
    steep: np.ndarray | None = None

    @property
    def width(self) -> int:
        return int(self.view["width"])

    @property
    def height(self) -> int:
        return int(self.view["height"])

    @property
    def nbytes(self) -> int:
        """Size of the paper's compact MDI: P*Q*(R + 8) + 4*S."""
        return self.offset.nbytes + self.count.nbytes + self.mask.nbytes + self.depth.nbytes

    @property
    def steep_nbytes(self) -> int:
        """Size of the slopes and steep masks: P*Q*R + 4*S (0 without them)."""
        return sum(a.nbytes for a in (self.slope, self.steep) if a is not None)

    def stats(self) -> dict:
        """Depth pixels, layers and size, as ``--stats`` reports them."""
        nonempty = self.count[self.count > 0]
        return {
            "depth_pixels": int(self.depth.size),
            "max_layers": int(self.count.max(initial=0)),
            "mean_layers": float(nonempty.mean()) if nonempty.size else 0.0,
            "bytes": int(self.nbytes),
            "steep_bytes": int(self.steep_nbytes),
        }


def mdi_bytes(width: int, height: int, nbuckets: int, depth_pixels: int) -> int:
    """The paper's memory formula PQ(R + 8) + 4S."""
    return width * height * (nbuckets // 8 + 8) + 4 * depth_pixels


def steep_bytes(width: int, height: int, nbuckets: int, depth_pixels: int) -> int:
    """What the slopes and steep masks add to the MDI: PQR + 4S."""
    return width * height * (nbuckets // 8) + 4 * depth_pixels


def bucket_masks(depth: np.ndarray, count: np.ndarray, nbuckets: int, base: float,
                 size: float, nthreads: int = 1) -> np.ndarray:
    """Bucket bitmasks from sorted depths, as the MDI's placing (``raster_store``) sets them.

    Parameters
    ----------
    depth : numpy.ndarray
        (S,) depths, pixel by pixel in row-major order.
    count : numpy.ndarray
        (Q, P) depth pixels per layered depth pixel.
    nbuckets, base, size : int, float, float
        N, B and D: bucket k holds [B + kD, B + (k+1)D); depths outside go to the end buckets.
    nthreads : int

    Returns
    -------
    numpy.ndarray
        (Q, P) uint32 (N = 32) or uint64 (N = 64).
    """
    mask = np.zeros(count.shape, np.uint64 if nbuckets == 64 else np.uint32)
    _core.bucket_masks(np.ascontiguousarray(depth, np.float32),
                       np.ascontiguousarray(count, np.int32), int(nbuckets), float(base),
                       float(size), mask, int(nthreads))
    return mask


def steep_flags(slope: np.ndarray, size: float) -> np.ndarray:
    """Per depth pixel, whether its surface is steep for bucket size D = ``size``: the steep
    masks' own test (slope / D above ``STEEP_SLOPE``, NaN steep), in the same double arithmetic.

    The test is monotonic in the float32 slope, so it is one float32 comparison against the
    largest float32 that passes (no float64 copy of the slopes: 70 MB on the production MDI)."""
    inv = 1.0 / float(size)
    limit = np.float32(STEEP_SLOPE / inv)
    while not float(limit) * inv <= STEEP_SLOPE:
        limit = np.nextafter(limit, np.float32(-np.inf))
    while float(np.nextafter(limit, np.float32(np.inf))) * inv <= STEEP_SLOPE:
        limit = np.nextafter(limit, np.float32(np.inf))
    return ~(np.asarray(slope, np.float32) <= limit)


def steep_masks(depth: np.ndarray, slope: np.ndarray, count: np.ndarray, nbuckets: int,
                base: float, size: float, mask: np.ndarray | None = None,
                nthreads: int = 1) -> np.ndarray:
    """The steep masks of sorted depths and their slopes (``mdi_steep_masks``): bit k of a layered
    depth pixel's is set where one of its depth pixels in bucket k is steeper than a quarter
    bucket a pixel; ANDed with ``mask`` when given (bitmasks not made from the depths, as a file
    may store).
    """
    steep = np.zeros(count.shape, np.uint64 if nbuckets == 64 else np.uint32)
    _core.steep_masks(np.ascontiguousarray(depth, np.float32),
                      np.ascontiguousarray(slope, np.float32),
                      np.ascontiguousarray(count, np.int32), int(nbuckets), float(base),
                      float(size), None if mask is None else np.ascontiguousarray(mask), steep,
                      int(nthreads))
    return steep


def fit_view(model: LightModel, triangles: np.ndarray, resolution: int,
             nthreads: int = 1) -> np.ndarray:
    """The MDI projection fitted to the geometry as seen from the light.

    Parallel: the square window around the geometry projected along the light, the image plane
    just in front of all of it. Perspective: the square window around the geometry's directions
    from the light centre, at most ``MAX_HALF_FOV_DEG`` off the axis (a spot's: its cone,
    ``LightModel.tan_half_fov``).
    """
    tris = np.ascontiguousarray(triangles, np.float32)
    n = int(resolution)
    w2l = model.world_to_light()
    lim = float(model.tan_half_fov)
    probe = make_view(w2l, 0.0, 0.0, 1.0, 1.0, 1, 1, model.perspective, 0.0)
    if model.perspective:
        b = _core.view_bounds(tris, probe, lim, nthreads)
        # Ignore what lies within a hair of the light's plane (it sees it edge-on).
        near = 1e-4 * max(b[5], 1e-6) if b else 1e-6
        probe["near_clip"] = near
        b = _core.view_bounds(tris, probe, lim, nthreads) if b else None
        # A light facing away from everything: an empty MDI, every receiver behind it.
        x0, x1, y0, y1 = b[:4] if b else (-1.0, 1.0, -1.0, 1.0)
    else:
        near = -1e300
        b = _core.view_bounds(tris, probe, lim, nthreads) or (-1.0, 1.0, -1.0, 1.0, 1.0, 1.0)
        x0, x1, y0, y1 = b[:4]
        shift = np.eye(4)
        shift[3, 2] = b[4] - 1.0  # depth' = depth - min depth + 1: all geometry in front
        w2l = w2l @ shift
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    extent = max(x1 - x0, y1 - y0, 1e-9)
    pixel = extent / (n - 2.0 * _WINDOW_MARGIN_PX)
    return make_view(w2l, cx - 0.5 * n * pixel, cy + 0.5 * n * pixel, pixel, pixel, n, n,
                     model.perspective, near)


def view_depths(view: np.ndarray, points: np.ndarray) -> np.ndarray:
    """MDI depths of world-space ``points`` ((M, 3)): -z for parallel, |p| for perspective."""
    p = transform_points(points, view["world_to_view"].reshape(4, 4))
    return np.linalg.norm(p, axis=1) if view["perspective"] else -p[:, 2]


def build_mdi(triangles: np.ndarray, view: np.ndarray, nbuckets: int = 32, nthreads: int = 1,
              receiver_depths: np.ndarray | None = None, slopes: bool = True) -> MDI:
    """Rasterise ``triangles`` ((T, 3, 3) float32, world space) into the MDI of ``view``, with
    each depth pixel's slope and the steep masks unless ``slopes`` is False.

    The buckets span the geometry's depth range, cut short at the farthest receiver when
    ``receiver_depths`` are given: nothing beyond the last receiver can shadow it, and thinner
    buckets round occluders less (the paper's shadow growth is one bucket at most).
    """
    if nbuckets not in BUCKET_COUNTS:
        raise MdiCompError(f"--buckets {nbuckets}: must be 32 or 64")
    tris = np.ascontiguousarray(triangles, dtype=np.float32)
    w, h = int(view["width"]), int(view["height"])
    count = np.zeros((h, w), np.int32)
    # One scan: the counts, the depth range, and the depth pixels kept until their places are
    # known, 12 bytes each, refused past 12 in 20 of the memory left (the MDI's own 8 follow).
    budget = memory.available_memory() * 12 // 20
    try:
        rmin, rmax, scan = _core.raster_scan(tris, view, count, slopes, budget, nthreads)
    except MemoryError:
        raise MdiCompError(f"--mdi-resolution {w}: the depth pixels need more than "
                           f"{budget / 2**30:.1f} GiB to scan, "
                           f"{memory.available_memory() / 2**30:.1f} GiB available") from None
    total = int(count.sum(dtype=np.int64))
    if total >= 2**31:
        raise MdiCompError(f"MDI of {total} depth pixels exceeds 32-bit offsets: lower "
                           "--mdi-resolution")
    # The depths (and slopes), and the placing's radix keys for the deepest pixel.
    check_memory("--mdi-resolution", f"{w} ({total} depth pixels)",
                 (8 if slopes else 4) * total + 16 * int(count.max(initial=0)) * nthreads)
    offset = np.zeros((h, w), np.int32)
    flat = count.reshape(-1)
    np.cumsum(flat[:-1], out=offset.reshape(-1)[1:])
    offset[count == 0] = -1
    # Depth pixels exist only at pixel centres: their range is the buckets' range.
    lo, hi = (rmin, rmax) if total else (0.0, 1.0)
    if receiver_depths is not None and np.size(receiver_depths):
        far = float(np.max(receiver_depths))
        if lo < far < hi:
            hi = far
    span = max(hi - lo, 1e-6)
    base = lo - _DEPTH_MARGIN * span
    size = span * (1.0 + 2.0 * _DEPTH_MARGIN) / nbuckets
    mask = np.zeros((h, w), np.uint64 if nbuckets == 64 else np.uint32)
    depth = np.zeros(total, np.float32)
    slope = np.zeros(total, np.float32) if slopes else None
    _core.raster_store(scan, offset, count, nbuckets, base, size, mask, depth, slope, nthreads)
    del scan
    steep = steep_masks(depth, slope, count, nbuckets, base, size, nthreads=nthreads) \
        if slopes else None
    return MDI(view, nbuckets, base, size, offset, count, mask, depth, slope, steep)
