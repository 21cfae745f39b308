"""The light's multi-layer depth image (MDI): every surface depth along every light ray.

Rasterised in C (``nodes/src/raster.c``) in two passes over the triangles, a count and a fill, so
that the compact MDI of the paper's §4.1 lands straight in numpy arrays: per layered depth pixel
an offset into one linear depth array (-1 when empty), a count and a bucket bitmask; the depths
sorted within each pixel. Its size is exactly ``P*Q*(R + 8) + 4*S`` bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core
from .errors import MdiCompError
from .lights import MAX_HALF_FOV_DEG, LightModel
from .native import make_view
from .scene import transform_points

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
    """

    view: np.ndarray
    nbuckets: int
    bucket_base: float
    bucket_size: float
    offset: np.ndarray
    count: np.ndarray
    mask: np.ndarray
    depth: np.ndarray

    @property
    def width(self) -> int:
        return int(self.view["width"])

    @property
    def height(self) -> int:
        return int(self.view["height"])

    @property
    def nbytes(self) -> int:
        """Size of the compact MDI: P*Q*(R + 8) + 4*S."""
        return self.offset.nbytes + self.count.nbytes + self.mask.nbytes + self.depth.nbytes

    def stats(self) -> dict:
        """Depth pixels, layers and size, as ``--stats`` reports them."""
        nonempty = self.count[self.count > 0]
        return {
            "depth_pixels": int(self.depth.size),
            "max_layers": int(self.count.max(initial=0)),
            "mean_layers": float(nonempty.mean()) if nonempty.size else 0.0,
            "bytes": int(self.nbytes),
        }


def mdi_bytes(width: int, height: int, nbuckets: int, depth_pixels: int) -> int:
    """The paper's memory formula PQ(R + 8) + 4S."""
    return width * height * (nbuckets // 8 + 8) + 4 * depth_pixels


def fit_view(model: LightModel, triangles: np.ndarray, resolution: int,
             nthreads: int = 1) -> np.ndarray:
    """The MDI projection fitted to the geometry as seen from the light.

    Parallel: the square window around the geometry projected along the light, the image plane
    just in front of all of it. Perspective: the square window around the geometry's directions
    from the light centre, at most ``MAX_HALF_FOV_DEG`` off the axis.
    """
    tris = np.ascontiguousarray(triangles, np.float32)
    n = int(resolution)
    w2l = model.world_to_light()
    lim = float(np.tan(np.radians(MAX_HALF_FOV_DEG)))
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
              receiver_depths: np.ndarray | None = None) -> MDI:
    """Rasterise ``triangles`` ((T, 3, 3) float32, world space) into the MDI of ``view``.

    The buckets span the geometry's depth range, cut short at the farthest receiver when
    ``receiver_depths`` are given: nothing beyond the last receiver can shadow it, and thinner
    buckets round occluders less (the paper's shadow growth is one bucket at most).
    """
    if nbuckets not in (32, 64):
        raise MdiCompError(f"--buckets {nbuckets}: must be 32 or 64")
    tris = np.ascontiguousarray(triangles, dtype=np.float32)
    w, h = int(view["width"]), int(view["height"])
    count = np.zeros((h, w), np.int32)
    rmin, rmax = _core.raster_count(tris, view, count, nthreads)
    total = int(count.sum(dtype=np.int64))
    if total >= 2**31:
        raise MdiCompError(f"MDI of {total} depth pixels exceeds 32-bit offsets: lower "
                           "--mdi-resolution")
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
    _core.raster_fill(tris, view, offset, count, nbuckets, base, size,
                      mask, depth, nthreads)
    return MDI(view, nbuckets, base, size, offset, count, mask, depth)
