"""The C structs of ``nodes/include/mdi/mdi.h`` as numpy structured scalars, and the views.

Everything that crosses into ``mdi_comp._core`` is built here, so the struct layouts live in one
Python file next to the one C header.
"""

from __future__ import annotations

import os

import numpy as np

from . import _core
from .camera import View

VIEW_DTYPE = np.dtype([
    ("world_to_view", "<f8", (16,)),
    ("x_left", "<f8"), ("y_top", "<f8"), ("pixel_x", "<f8"), ("pixel_y", "<f8"),
    ("near_clip", "<f8"), ("perspective", "<i8"), ("width", "<i8"), ("height", "<i8"),
])
RECEIVER_DTYPE = np.dtype([
    (name, "<f8") for name in ("x", "y", "z", "fx", "fy", "gx", "gy", "dist", "lx", "ly", "lz",
                               "nx", "ny", "nz", "ux", "uy", "vx", "vy")
])
SHADOW_PARAMS_DTYPE = np.dtype([
    ("n", "<i8"), ("perspective", "<i8"), ("spherical", "<i8"),
    ("tan_half_angle", "<f8"), ("half_x", "<f8"), ("half_y", "<f8"),
    ("bias_min", "<f8"), ("bias_max", "<f8"), ("seed", "<u8"), ("method", "<i8"),
    ("pcf_radius", "<f8"), ("slab_sides", "<i8"), ("planar", "<i8"),
    ("coverage_samples", "<i8"), ("certificates", "<i8"), ("squares", "<i8"),
    ("independent_rays", "<i8"),
])
METHODS = {"mdi": 0, "nobuckets": 1, "pcf": 2, "pcss": 3}
SQUARES = {"auto": 0, "never": 1, "first": 2}  # mdi.h MDI_SQUARES_*
for _dtype, _size in ((VIEW_DTYPE, _core.SIZEOF_VIEW), (RECEIVER_DTYPE, _core.SIZEOF_RECEIVER),
                      (SHADOW_PARAMS_DTYPE, _core.SIZEOF_SHADOW_PARAMS)):
    if _dtype.itemsize != _size:  # a build out of step with this file
        raise ImportError(f"mdi_comp._core struct size {_size} != {_dtype.itemsize}")

FILTERS = {"disk": 0, "box": 1, "corners": 2, "line": 3}


def default_threads() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def make_view(world_to_view, x_left, y_top, pixel_x, pixel_y, width, height, perspective,
              near_clip) -> np.ndarray:
    """An ``mdi_view`` struct."""
    v = np.zeros((), VIEW_DTYPE)
    v["world_to_view"] = np.asarray(world_to_view, np.float64).reshape(16)
    v["x_left"], v["y_top"] = x_left, y_top
    v["pixel_x"], v["pixel_y"] = pixel_x, pixel_y
    v["width"], v["height"] = width, height
    v["perspective"] = int(bool(perspective))
    v["near_clip"] = near_clip
    return v


def camera_view_struct(view: View) -> np.ndarray:
    """The camera as an ``mdi_view``: USD camera space, -z forward, near clip from the camera;
    a crop's on its frame's pixel grid (``View.grid``, with ``View.origin`` for the camera pass)."""
    left, top, pixel_x, pixel_y = view.pixel_grid()
    return make_view(view.world_to_camera, left, top, pixel_x, pixel_y, view.width, view.height,
                     not view.orthographic, view.near)


def filter_weights(name: str, n: int) -> np.ndarray:
    """n x n filter weights of a named light shape (``disk``, ``box``, ``corners``, ``line``)."""
    w = np.zeros((n, n), np.float32)
    _core.filter_weights(FILTERS[name], n, w)
    return w


def resample_weights(weights: np.ndarray, m: int) -> np.ndarray:
    """(n, n) filter weights on a coarser (m, m) grid, each the area-weighted mean of the
    weights its cell overlaps (the grid a fragment of partial coverage is sampled on)."""
    w = np.ascontiguousarray(weights, np.float32)
    out = np.zeros((m, m), np.float32)
    _core.filter_weights_resample(w, w.shape[0], m, out)
    return out


def coverage_samples(n: int, coverage: float) -> int:
    """Samples per axis the node gives a fragment of ``coverage`` out of n (see
    ``NodeSettings.coverage_samples``)."""
    return _core.coverage_samples(n, float(coverage))
