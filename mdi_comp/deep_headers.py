"""Header checks of the deep files: what a reader builds on, refused with one line if bad.

Each attribute a reader builds on is typed, finite and in range, and each matrix invertible,
else one MdiCompError line naming the file and the attribute, before an MDI, a view or a light is
made of it (:func:`_check_camera_header`, :func:`_check_mdi_header`). Values are OpenImageIO's
(``deep._header_of``); attributes it drops (types it does not know) are marked
:class:`_Unreadable` by :func:`_as_read` and refused rather than defaulted.
"""

from __future__ import annotations

import numpy as np

from .deep_camera import _EXACT_CAMERA, _ndc_frame
from .deep_probe import _one_line, _Probe, _py
from .errors import MdiCompError
from .lights import DEFAULT_FILTERS
from .settings import BUCKET_COUNTS

_PROJECTIONS = {"perspective": "euclidean", "parallel": "planar"}  # -> the MDI's mdi:depth
_MAX_FRAGMENT_SLOTS = 64  # the camera pass's limit (max_frags in camera.c)
# MdiShadowAPI settings an MDI header carries (mdi:settings:*) and the Python type each is read
# as (schema.ATTRIBUTES: bool as an int attribute, token and asset as strings).
_SETTING_TYPES = {"enable": int, "resolution": int, "buckets": int, "samples": int,
                  "biasMin": float, "biasMax": float, "filter": str, "filterImage": str}


class _Unreadable:
    """An attribute of the file that OpenImageIO left out of the header (of a size its type
    cannot have, say): its OpenEXR type and size, as an error line shows it."""

    def __init__(self, typ: str, size: int):
        self.typ, self.size = typ, size

    def __repr__(self) -> str:
        return f"an unreadable {self.typ} of {self.size} bytes"


def _as_read(probe: _Probe, header: dict) -> dict:
    """``header`` with the ``mdi:*`` and camera attributes the file has but OpenImageIO left
    out: an empty string as ``""`` (which OpenImageIO drops), anything else as
    :class:`_Unreadable`, so that the checks refuse them rather than take a default."""
    out = dict(header)
    for key, (typ, raw) in probe.attrs.items():
        if key in out or not (key.startswith("mdi:") or key in ("worldToCamera", "worldToNDC")):
            continue
        out[key] = "" if typ == "string" and not raw else _Unreadable(typ, len(raw))
    return out


def _bad_attr(path: str, key: str, why: str) -> MdiCompError:
    return MdiCompError(f"{path}: header attribute {key} {why}")


def _shown(value) -> str:
    """A header value as an error line shows it: one short line."""
    if isinstance(value, np.ndarray):
        text = np.array2string(value.reshape(-1), precision=6, separator=", ", threshold=8)
    else:
        text = repr(value)
    text = _one_line(text)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value) -> bool:
    return (isinstance(value, int | float | np.integer | np.floating)
            and not isinstance(value, bool | np.bool_))


def _attr_value(path: str, header: dict, key: str, default):
    """``header[key]`` (one-element arrays as scalars); when absent ``default``, which is
    checked like a value, except None (optional: the check gives None) and ``...`` (required).
    """
    if key in header:
        return _py(header[key])
    if default is ...:
        raise _bad_attr(path, key, "is missing or unreadable")
    return default


def _number_attr(path: str, header: dict, key: str, default=..., positive: bool = False,
                 non_negative: bool = False) -> float | None:
    """A finite number (an int, float or double attribute)."""
    value = _attr_value(path, header, key, default)
    if value is None:
        return None
    if not _is_number(value):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected a number")
    value = float(value)
    if not np.isfinite(value):
        raise _bad_attr(path, key, f"is {value}: expected a finite number")
    if positive and not value > 0:
        raise _bad_attr(path, key, f"is {value}: expected a number > 0")
    if non_negative and not value >= 0:
        raise _bad_attr(path, key, f"is {value}: expected a number >= 0")
    return value


def _int_attr(path: str, header: dict, key: str, default=..., choices=None,
              low: int | None = None, high: int | None = None) -> int | None:
    """An int attribute, one of ``choices`` or within [low, high] when given."""
    value = _attr_value(path, header, key, default)
    if value is None:
        return None
    if not isinstance(value, int | np.integer) or isinstance(value, bool | np.bool_):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected an int")
    value = int(value)
    if choices is not None and value not in choices:
        raise _bad_attr(path, key, f"is {value}: expected {' or '.join(map(str, choices))}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise _bad_attr(path, key, f"is {value}: expected an int in [{low}, {high}]")
    return value


def _str_attr(path: str, header: dict, key: str, default=..., choices=None) -> str | None:
    """A string attribute, one of ``choices`` when given."""
    value = _attr_value(path, header, key, default)
    if value is None:
        return None
    if not isinstance(value, str):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected a string")
    if choices is not None and value not in choices:
        raise _bad_attr(path, key, f"is {value!r}: expected "
                        f"{' or '.join(repr(c) for c in choices)}")
    return value


def _vector_attr(path: str, header: dict, key: str, n: int, default=..., positive: bool = False,
                 non_negative: bool = False) -> np.ndarray | None:
    """(n,) float64 of a finite v2f/v2d/v3f/v3d (or float vector) attribute."""
    value = _attr_value(path, header, key, default)
    if value is None:
        return None
    if (not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf"
            or value.shape != (n,)):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected {n} numbers")
    value = value.astype(np.float64)
    if not np.all(np.isfinite(value)):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected finite numbers")
    if positive and not np.all(value > 0):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected numbers > 0")
    if non_negative and not np.all(value >= 0):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected numbers >= 0")
    return value


def _invertible(m: np.ndarray) -> bool:
    """Whether a finite (4, 4) row-vector matrix has a usable inverse: an affine one's (last
    column 0, 0, 0, w != 0) 3x3 part, whatever its translation, else the whole matrix, has
    singular values within 1e12 of each other."""
    part = m[:3, :3] if not m[:3, 3].any() and m[3, 3] != 0 else m
    s = np.linalg.svd(part, compute_uv=False)
    return bool(s[-1] > 1e-12 * s[0])


def _matrix_attr(path: str, header: dict, key: str, invertible: bool = True) -> np.ndarray:
    """(4, 4) float64 of a finite (and, when asked, invertible) m44f/m44d attribute."""
    if key not in header:
        raise _bad_attr(path, key, "is missing or unreadable (expected a 4x4 matrix)")
    value = header[key]
    if (not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf"
            or value.shape != (4, 4)):
        raise _bad_attr(path, key, f"is {_shown(value)}: expected a 4x4 matrix")
    value = value.astype(np.float64)
    if not np.all(np.isfinite(value)):
        raise _bad_attr(path, key, "has NaN or infinite entries")
    if invertible and not _invertible(value):
        raise _bad_attr(path, key, "is a singular matrix (no inverse)")
    return value


def _check_camera_header(path: str, header: dict) -> None:
    """Refuse a camera deep EXR whose camera is unusable: ``worldToCamera`` and ``worldToNDC``
    finite, the first invertible, the two a projection with a screen window (what
    :func:`view_from_matrices` solves); our exact ``mdi:*`` camera, when present, finite with a
    window of some size and near < far; its alpha ``over``, its flags 0 or 1, its fragment
    slots 1 to 64; the standard framing attributes finite."""
    w2c = _matrix_attr(path, header, "worldToCamera")
    w2ndc = _matrix_attr(path, header, "worldToNDC", invertible=False)
    _, _, (left, right, top, bottom) = _ndc_frame(w2c, w2ndc)
    if not (np.all(np.isfinite((left, right, top, bottom))) and left != right and top != bottom):
        raise _bad_attr(path, "worldToNDC", "is no camera projection (with worldToCamera: no "
                        "finite screen window)")
    if all(k in header for k in _EXACT_CAMERA):
        _matrix_attr(path, header, "mdi:cameraToWorld")
        lo = _vector_attr(path, header, "mdi:windowMin", 2)
        hi = _vector_attr(path, header, "mdi:windowMax", 2)
        if not np.all(lo < hi):
            raise _bad_attr(path, "mdi:windowMax", f"is {_shown(hi)}: expected more than "
                            f"mdi:windowMin {_shown(lo)}")
        orthographic = _int_attr(path, header, "mdi:orthographic", 0, choices=(0, 1))
        near = _number_attr(path, header, "mdi:near", non_negative=not orthographic)
        far = _number_attr(path, header, "mdi:far")
        if not near < far:
            raise _bad_attr(path, "mdi:far", f"is {far}: expected more than mdi:near {near}")
    _str_attr(path, header, "mdi:alpha", None, choices=("over",))
    _int_attr(path, header, "mdi:fragmentSlots", None, low=1, high=_MAX_FRAGMENT_SLOTS)
    for key in ("mdi:normalsPremultiplied", "mdi:positionsPremultiplied"):
        _int_attr(path, header, key, None, choices=(0, 1))
    _vector_attr(path, header, "screenWindowCenter", 2, None)
    for key in ("screenWindowWidth", "PixelAspectRatio"):
        _number_attr(path, header, key, None, positive=True)


def _check_mdi_header(path: str, header: dict) -> None:
    """Refuse an MDI header that would not rebuild its MDI and its light: a known
    ``mdi:projection`` (and the ``mdi:depth`` it implies), an invertible ``mdi:worldToLight``,
    a window origin and positive pixel size, finite bucket base, positive bucket size and 32 or
    64 buckets whose range is finite, a known ``mdi:lightKind``, a light path naming the light,
    the light's shape finite (its angle >= 0) and settings of their schema types."""
    projection = _str_attr(path, header, "mdi:projection", choices=tuple(_PROJECTIONS))
    _str_attr(path, header, "mdi:depth", _PROJECTIONS[projection],
              choices=(_PROJECTIONS[projection],))
    _matrix_attr(path, header, "mdi:worldToLight")
    _vector_attr(path, header, "mdi:windowOrigin", 2)
    _vector_attr(path, header, "mdi:pixelSize", 2, positive=True)
    _number_attr(path, header, "mdi:nearClip", None)
    base = _number_attr(path, header, "mdi:bucketBase")
    size = _number_attr(path, header, "mdi:bucketSize", positive=True)
    buckets = _int_attr(path, header, "mdi:buckets", choices=BUCKET_COUNTS)
    if not np.isfinite(base + buckets * size):
        raise _bad_attr(path, "mdi:bucketSize", f"is {size}: the buckets end past the largest "
                        "double")
    _str_attr(path, header, "mdi:lightKind", None, choices=tuple(DEFAULT_FILTERS))
    lpath = _str_attr(path, header, "mdi:lightPath", None)
    if lpath is not None and not lpath.rsplit("/", 1)[-1]:
        raise _bad_attr(path, "mdi:lightPath", f"is {lpath!r}: expected a prim path ending in "
                        "the light's name")
    _str_attr(path, header, "mdi:lightName", None)
    _vector_attr(path, header, "mdi:lightOrigin", 3, None)
    _vector_attr(path, header, "mdi:lightHalfSize", 2, None, non_negative=True)
    _number_attr(path, header, "mdi:lightAngle", None, non_negative=True)
    for key in ("mdi:spherical", "mdi:planar"):
        _int_attr(path, header, key, None, choices=(0, 1))
    check = {int: _int_attr, float: _number_attr, str: _str_attr}
    for key, kind in _SETTING_TYPES.items():
        check[kind](path, header, f"mdi:settings:{key}", None)
