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


def _light_space(model: LightModel, triangles: np.ndarray) -> np.ndarray:
    pts = triangles.reshape(-1, 3).astype(np.float64)
    return (pts - model.origin) @ model.frame.T


def fit_view(model: LightModel, triangles: np.ndarray, resolution: int) -> np.ndarray:
    """The MDI projection fitted to the geometry as seen from the light.

    Parallel: the square window around the geometry projected along the light, the image plane
    in front of all of it. Perspective: the square window around the geometry's directions from
    the light centre, at most ``MAX_HALF_FOV_DEG`` off the axis.
    """
    p = _light_space(model, triangles)
    n = int(resolution)
    if model.perspective:
        w = -p[:, 2]
        diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) or 1.0
        near = 1e-4 * diag
        front = w > near
        lim = np.tan(np.radians(MAX_HALF_FOV_DEG))
        if np.any(front):
            sx = np.clip(p[front, 0] / w[front], -lim, lim)
            sy = np.clip(p[front, 1] / w[front], -lim, lim)
        else:  # the light faces away from everything: an empty MDI, every receiver behind it
            sx = sy = np.array([-1.0, 1.0])
        m = np.eye(4)
        origin_shift = np.zeros(3)
    else:
        near = -np.inf
        sx, sy = p[:, 0], p[:, 1]
        # Put the image plane just in front of the nearest geometry: depth = -z >= 0.
        origin_shift = np.array([0.0, 0.0, float(p[:, 2].max()) + 1.0])
        m = np.eye(4)
        m[3, :3] = -origin_shift
    cx, cy = 0.5 * (sx.min() + sx.max()), 0.5 * (sy.min() + sy.max())
    extent = max(float(sx.max() - sx.min()), float(sy.max() - sy.min()), 1e-9)
    pixel = extent / (n - 2.0 * _WINDOW_MARGIN_PX)
    w2l = model.world_to_light() @ m
    return make_view(w2l, cx - 0.5 * n * pixel, cy + 0.5 * n * pixel, pixel, pixel, n, n,
                     model.perspective, near if model.perspective else -1e300)


def _depth_range(view: np.ndarray, triangles: np.ndarray, raster_min: float,
                 raster_max: float) -> tuple[float, float]:
    pts = triangles.reshape(-1, 3).astype(np.float64)
    w2l = view["world_to_view"].reshape(4, 4)
    p = pts @ w2l[:3, :3] + w2l[3, :3]
    if view["perspective"]:
        front = -p[:, 2] > view["near_clip"]
        d = np.linalg.norm(p[front], axis=1)
    else:
        d = -p[:, 2]
    lo = min(float(d.min()) if d.size else raster_min, raster_min)
    hi = max(float(d.max()) if d.size else raster_max, raster_max)
    return lo, hi


def view_depths(view: np.ndarray, points: np.ndarray) -> np.ndarray:
    """MDI depths of world-space ``points`` ((M, 3)): -z for parallel, |p| for perspective."""
    w2l = view["world_to_view"].reshape(4, 4)
    p = np.asarray(points, np.float64).reshape(-1, 3) @ w2l[:3, :3] + w2l[3, :3]
    return np.linalg.norm(p, axis=1) if view["perspective"] else -p[:, 2]


def build_mdi(triangles: np.ndarray, view: np.ndarray, nbuckets: int = 32, extend: bool = True,
              nthreads: int = 1, receiver_depths: np.ndarray | None = None) -> MDI:
    """Rasterise ``triangles`` ((T, 3, 3) float32, world space) into the MDI of ``view``.

    The buckets span the geometry's depth range, cut short at the farthest receiver when
    ``receiver_depths`` are given: nothing beyond the last receiver can shadow it, and thinner
    buckets round occluders less (the paper's shadow growth is one bucket at most).
    ``extend`` also sets the bits of every bucket a surface spans inside a pixel, so that a steep
    wall is a solid column of buckets rather than one sample per pixel (fewer light leaks).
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
    lo, hi = _depth_range(view, tris, rmin, rmax) if tris.size else (0.0, 1.0)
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
                      _core.RASTER_EXTEND if extend else 0, mask, depth, nthreads)
    return MDI(view, nbuckets, base, size, offset, count, mask, depth)
