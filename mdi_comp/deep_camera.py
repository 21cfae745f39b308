"""Cameras of the deep files: OpenEXR's ``worldToCamera`` / ``worldToNDC`` and back.

Writing puts the standard attributes (``exr.camera_attributes``) and our exact camera
(``mdi:window``, ``mdi:cameraToWorld``, near and far) in each header; reading takes the exact
camera when it is there (:func:`_exact_view`) and otherwise solves the screen window, the
projection and the clip planes from the two matrices (:func:`view_from_matrices`), so any
renderer's deep EXR that carries them can be shaded.
"""

from __future__ import annotations

import numpy as np

from .camera import View
from .deep_probe import _m44d, _py, _v
from .exr import camera_attributes
from .mdi import MDI

_FLIP_Z = np.diag([1.0, 1.0, -1.0, 1.0])


def _camera_attributes(view: View) -> dict:
    """Standard camera attributes plus the exact ``mdi:*`` camera of ``view``."""
    left, right, bottom, top = view.window
    return {
        **camera_attributes(view),
        "mdi:window": [float(v) for v in view.window],
        "mdi:windowMin": _v([left, bottom]),
        "mdi:windowMax": _v([right, top]),
        "mdi:cameraToWorld": _m44d(view.camera_to_world),
        "mdi:orthographic": int(view.orthographic),
        "mdi:near": np.array([view.near], np.float64),
        "mdi:far": np.array([view.far], np.float64),
    }


def _solve_axis(m: np.ndarray, axis: int, z0: float, t: float) -> float:
    """Screen coordinate along ``axis`` whose NDC is ``t``, on the plane z = z0 (camera space)."""
    w = z0 * m[2, 3] + m[3, 3]
    return (t * w - z0 * m[2, axis] - m[3, axis]) / m[0 if axis == 0 else 1, axis]


def view_from_matrices(world_to_camera, world_to_ndc, data_window, display_window,
                       depths: np.ndarray | None = None) -> View:
    """The :class:`View` of OpenEXR's ``worldToCamera`` and ``worldToNDC``.

    Parameters
    ----------
    world_to_camera, world_to_ndc : array_like
        (4, 4) row-vector matrices, camera space looking down +Z, NDC (0, 0) at the top-left
        corner of the display window.
    data_window, display_window : tuple
        ((x0, y0), (x1, y1)) inclusive pixel boxes; the view covers the data window.
    depths : numpy.ndarray, optional
        Sample depths, to pick a near and far plane when the matrix gives none.

    Returns
    -------
    View
        Orthographic when the NDC's w does not depend on depth.
    """
    w2c_exr = np.asarray(world_to_camera, np.float64).reshape(4, 4)
    m, ortho, (left, right, top, bottom) = _ndc_frame(w2c_exr, world_to_ndc)
    (dx0, dy0), (dx1, dy1) = (np.asarray(v, np.int64) for v in data_window)
    (x0, y0), (x1, y1) = (np.asarray(v, np.int64) for v in display_window)
    wd, hd = float(x1 - x0 + 1), float(y1 - y0 + 1)
    window = (left + (dx0 - x0) / wd * (right - left), left + (dx1 + 1 - x0) / wd * (right - left),
              top - (dy1 + 1 - y0) / hd * (top - bottom), top - (dy0 - y0) / hd * (top - bottom))
    near, far = _near_far(m, ortho, depths)
    w2c = w2c_exr @ _FLIP_Z
    return View(np.linalg.inv(w2c), w2c, bool(ortho), tuple(float(v) for v in window),
                int(dx1 - dx0 + 1), int(dy1 - dy0 + 1), near, far)


def _ndc_frame(w2c_exr: np.ndarray, world_to_ndc):
    """Camera space to NDC (``m``, normalised so that NDC = p @ m / w), whether it is
    orthographic, and the screen window (left, right, top, bottom) on the plane z = 1 (z = 0
    when orthographic); NaN or infinite where the matrices make no projection."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        m = np.linalg.inv(w2c_exr) @ np.asarray(world_to_ndc, np.float64).reshape(4, 4)
        ortho = bool(abs(m[2, 3]) <= 1e-6 * abs(m[3, 3]))
        m /= m[3, 3] if ortho else m[2, 3]
        z0 = 0.0 if ortho else 1.0
        left, right = _solve_axis(m, 0, z0, 0.0), _solve_axis(m, 0, z0, 1.0)
        top, bottom = _solve_axis(m, 1, z0, 0.0), _solve_axis(m, 1, z0, 1.0)
    return m, ortho, (left, right, top, bottom)


def _near_far(m: np.ndarray, ortho: bool, depths: np.ndarray | None) -> tuple[float, float]:
    """Clip planes where NDC z is -1 and +1 (OpenGL's convention), else around the samples."""
    with np.errstate(divide="ignore", invalid="ignore"):
        near, far = ((t * m[3, 3] - m[3, 2]) / (m[2, 2] - t * m[2, 3]) for t in (-1.0, 1.0))
    lo = float(depths.min()) if depths is not None and depths.size else 1.0
    hi = float(depths.max()) if depths is not None and depths.size else 1.0
    if not (np.isfinite(near) and np.isfinite(far) and near < far and (ortho or near > 0)):
        near, far = (lo - 1.0 if ortho else 0.5 * lo), 2.0 * hi + 1.0
    if not ortho and not near < lo:
        near = 0.5 * lo
    return float(near), float(max(far, hi))


_EXACT_CAMERA = ("mdi:cameraToWorld", "mdi:windowMin", "mdi:windowMax", "mdi:near", "mdi:far")


def _exact_view(header: dict, width: int, height: int) -> View | None:
    """The exact camera of our own files (``mdi:cameraToWorld`` and friends), if present."""
    if not all(k in header for k in _EXACT_CAMERA):
        return None
    c2w = np.asarray(header["mdi:cameraToWorld"], np.float64)
    (left, bottom), (right, top) = header["mdi:windowMin"], header["mdi:windowMax"]
    return View(c2w, np.linalg.inv(c2w), bool(header.get("mdi:orthographic", 0)),
                (float(left), float(right), float(bottom), float(top)), width, height,
                _py(header["mdi:near"]), _py(header["mdi:far"]))


def _light_view(mdi: MDI) -> View:
    """The MDI's projection as a :class:`View`, for its OpenEXR camera matrices."""
    v = mdi.view
    w2v = np.asarray(v["world_to_view"], np.float64).reshape(4, 4)
    left, top = float(v["x_left"]), float(v["y_top"])
    right = left + mdi.width * float(v["pixel_x"])
    bottom = top - mdi.height * float(v["pixel_y"])
    far = mdi.bucket_base + mdi.nbuckets * mdi.bucket_size
    if v["perspective"]:
        near = max(float(v["near_clip"]), 1e-6 * far)
    else:
        near = mdi.bucket_base
    far = max(far, near * (1 + 1e-6) + 1e-6)
    return View(np.linalg.inv(w2v), w2v, not bool(v["perspective"]), (left, right, bottom, top),
                mdi.width, mdi.height, near, far)
