"""Deep EXR files: light MDIs, camera fragments and the deep shadow AOV (deep scanline OpenEXR).

With ``exr.py`` the only module that imports OpenImageIO. Three kinds of file, all deep scanline,
ZIPS-compressed, written atomically through :func:`exr.atomic_path`:

- **MDI** (:func:`write_mdi_exr`): one sample per depth pixel, ``Z`` = the MDI depth (no
  ``ZBack``: point samples, which deep readers take as ``ZBack`` = ``Z``), ``A`` = 1 (half),
  ``mdi.steep`` (half: 1 where the sample's surface is steep in the MDI, from which the node's
  steep masks are rebuilt), the light's camera matrices and ``mdi:*`` attributes that make the
  file enough to rebuild the MDI and the light model (:func:`read_mdi_exr`).
- **Camera deep** (:func:`write_camera_deep`): per pixel the camera fragments, nearest first:
  ``Z``, ``ZBack``, ``A``, premultiplied ``R, G, B``, normals ``N.X, N.Y, N.Z`` and world positions
  ``P.X, P.Y, P.Z`` (premultiplied by ``A`` like every deep channel).
  :func:`read_camera_deep` reads these, and any renderer's deep EXR that carries
  ``worldToCamera`` and ``worldToNDC``.
- **Deep shadow AOV** (:func:`write_deep_aov`): the camera samples with per-sample
  ``shadow.<light>`` channels premultiplied by ``A``.

Coverage and alpha. A fragment covers a fraction ``c_i`` of its pixel, disjoint from the other
fragments; a deep sample's ``A`` is an opacity that compositing applies with *over*, front to back:
the sample shows ``A_i * prod_{j<i}(1 - A_j)`` of the pixel. We write
``A_i = c_i / (1 - sum_{j<i} c_j)``, so a deep flatten of our files gives back exactly the
coverage-weighted sums of the flat AOV (``sum c_i s_i``), and we read every file, ours or a
renderer's, with ``c_i = A_i * prod_{j<i}(1 - A_j)`` (header ``mdi:alpha`` = ``"over"``).

Files are written in one pass by :mod:`mdi_comp.exr_deep` (a native layout pass, zlib streams in
threads, the whole header, typed ``deepImageState`` included), and deep scanline files of one
part (NONE, RLE or ZIPS, what the OpenEXR library writes deep data with: ours and renderers')
are read by it too: the file read whole, its chunks inflated in threads and laid out by one
native pass, 5x faster than OpenImageIO's ``DeepData`` on the production shot's files (one
C-level call per sample value, which the bindings offer no bulk path around). Anything else
(tiled or multi-part deep files) is read through ``DeepData``
(``np.fromiter(map(deep.deep_value, pixels, channels, samples))``); the header's values come from
OpenImageIO either way. The OpenEXR bindings' reader refuses a typed ``deepImageState``
("unsupported attribute type"), which every file here carries.

Every file is probed first (:func:`_probe`, our own header parser): not an EXR, a flat file
where a deep one is expected, a missing ``worldToCamera`` or a truncated chunk table give one
MdiCompError line naming the file before any pixel is read. The header values a reader builds on
are then checked (:func:`_check_camera_header`, :func:`_check_mdi_header`: typed, finite, in
range, matrices invertible), one line naming the file and the attribute.
"""

from __future__ import annotations

import itertools
import os
import struct
import threading
from dataclasses import dataclass

import numpy as np

from .camera import View
from .errors import MdiCompError
from .exr import Framing, atomic_path, camera_attributes
from .fragments import Fragments
from .lights import DEFAULT_FILTERS, LightModel
from .mdi import MDI, bucket_masks, steep_flags, steep_masks
from .native import default_threads, make_view
from .scene import Light, transform_points
from .settings import BUCKET_COUNTS

MAX_SAMPLES = 8
"""Largest K :func:`read_camera_deep` keeps per pixel: in a pixel of more samples the K most
visible keep a slot and every other gives its coverage to the kept one nearest in depth."""

_MAGIC = b"\x76\x2f\x31\x01"
_FLAG_DEEP, _FLAG_MULTIPART = 0x800, 0x1000
_SORTED, _TIDY = 1, 3
_FLIP_Z = np.diag([1.0, 1.0, -1.0, 1.0])


# ---------------------------------------------------------------------------------------------
# Header probe: what the file is, before the bindings read any pixel.


@dataclass
class _Probe:
    """The first header of an EXR file, read without the bindings.

    Attributes
    ----------
    path : str
    size : int
        File size in bytes.
    deep : bool
        A deep scanline or deep tiled part (of a multi-part file: its first deep part).
    attrs : dict
        Attribute name -> (type name, raw value bytes).
    channels : dict
        Channel name -> (pixel type (0 uint, 1 half, 2 float), x sampling, y sampling), in file
        order.
    """

    path: str
    size: int
    deep: bool
    attrs: dict
    channels: dict
    table_at: int = 0  # where the headers end (the chunk table starts)
    multipart: bool = False
    part: int = 0  # the part described: a multi-part file's first deep one

    def has(self, name: str) -> bool:
        return name in self.attrs


class _Short(Exception):
    """The header runs past the bytes read so far."""


def _cstr(buf: bytes, pos: int) -> tuple[str, int]:
    end = buf.find(b"\0", pos)
    if end < 0:
        raise _Short
    return buf[pos:end].decode("latin-1"), end + 1


def _parse_header(buf: bytes, multipart: bool):
    """Attributes of every part and the offset where the headers end."""
    pos, parts = 8, []
    while True:
        attrs = {}
        while True:
            name, pos = _cstr(buf, pos)
            if not name:
                break
            typ, pos = _cstr(buf, pos)
            if pos + 4 > len(buf):
                raise _Short
            (n,) = struct.unpack_from("<i", buf, pos)
            pos += 4
            if n < 0:
                raise ValueError(f"attribute {name!r} has negative size")
            if pos + n > len(buf):
                raise _Short
            attrs[name] = (typ, bytes(buf[pos:pos + n]))
            pos += n
        parts.append(attrs)
        if not multipart:
            break
        if pos >= len(buf):
            raise _Short
        if buf[pos] == 0:
            pos += 1
            break
    return parts, pos


def _deep_part(parts: list[dict]) -> int:
    """The first deep part (else 0): a multi-part file's deep image need not come first."""
    for i, attrs in enumerate(parts):
        if attrs.get("type", ("", b""))[1].startswith(b"deep"):
            return i
    return 0


def _parse_chlist(raw: bytes) -> dict[str, tuple[int, int, int]]:
    """Channel name -> (pixel type, x sampling, y sampling), in file order."""
    out, pos = {}, 0
    while pos < len(raw) and raw[pos] != 0:
        name, pos = _cstr(raw, pos)
        kind, xs, ys = struct.unpack_from("<i4xii", raw, pos)
        out[name] = (kind, xs, ys)
        pos += 16
    return out


def _open_error(path: str, exc: OSError) -> MdiCompError:
    if isinstance(exc, FileNotFoundError):
        return MdiCompError(f"{path}: no such file")
    return MdiCompError(f"{path}: cannot read: {exc.strerror or exc}")


def _probe(path: str) -> _Probe:
    """Read and check the header of ``path``; raise MdiCompError naming it if it is no EXR."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            buf = f.read(min(size, 1 << 16))
            if len(buf) < 8 or buf[:4] != _MAGIC:
                raise MdiCompError(f"{path}: not an OpenEXR file")
            version = struct.unpack_from("<I", buf, 4)[0]
            while True:
                try:
                    parts, end = _parse_header(buf, bool(version & _FLAG_MULTIPART))
                    part = _deep_part(parts)
                    attrs = parts[part]
                    break
                except _Short:
                    if len(buf) >= size:
                        raise MdiCompError(f"{path}: truncated EXR header") from None
                    buf += f.read(len(buf))
                except (ValueError, UnicodeDecodeError, struct.error) as exc:
                    raise MdiCompError(f"{path}: corrupt EXR header: {exc}") from None
            kind = attrs.get("type", ("", b""))[1].decode("latin-1")
            try:
                channels = _parse_chlist(attrs.get("channels", ("", b""))[1])
            except (_Short, ValueError, UnicodeDecodeError, struct.error) as exc:
                raise MdiCompError(f"{path}: corrupt EXR header: channel list {exc}") from None
            multipart = bool(version & _FLAG_MULTIPART)
            probe = _Probe(path, size, kind.startswith("deep") or (not multipart and bool(
                version & _FLAG_DEEP)), attrs, channels, end, multipart, part)
            if probe.deep and not multipart:
                _check_chunks(probe, f, end, kind == "deeptile")
    except OSError as exc:
        raise _open_error(path, exc) from exc
    return probe


def _check_chunks(probe: _Probe, f, table_at: int, tiled: bool) -> None:
    """Refuse a deep file whose chunk table or last chunk runs past its end (truncated)."""
    typ, raw = probe.attrs.get("chunkCount", ("", b""))
    if typ != "int":
        return
    n = struct.unpack("<i", raw)[0] if len(raw) == 4 else -1
    if n < 0:
        raise MdiCompError(f"{probe.path}: corrupt EXR header: chunkCount is "
                           f"{n if len(raw) == 4 else 'not a 4-byte int'}")
    f.seek(table_at)
    data = f.read(8 * n)
    table = np.frombuffer(data[:len(data) // 8 * 8], "<u8")  # a truncated table: short
    if table.size != n or (n and (table.min() < table_at + 8 * n or table.max() >= probe.size)):
        raise MdiCompError(f"{probe.path}: truncated or corrupt EXR (chunk table points past "
                           "the end of the file)")
    if n:
        lead = 40 if tiled else 28
        f.seek(int(table.max()))
        chunk = f.read(lead)
        sizes = struct.unpack_from("<QQ", chunk, lead - 24) if len(chunk) == lead else None
        if sizes is None or int(table.max()) + lead + sizes[0] + sizes[1] > probe.size:
            raise MdiCompError(f"{probe.path}: truncated EXR (its last chunk is incomplete)")


def _require_deep(probe: _Probe) -> None:
    if not probe.deep:
        raise MdiCompError(f"{probe.path}: not a deep EXR")
    if "Z" not in probe.channels:
        raise MdiCompError(f"{probe.path}: deep EXR without a Z channel")


# ---------------------------------------------------------------------------------------------
# Header checks: each attribute a reader builds on is typed, finite and in range, and each matrix
# invertible, else one MdiCompError line naming the file and the attribute (before an MDI, a view
# or a light is made of it). Values are OpenImageIO's (:func:`_header_of`).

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


# ---------------------------------------------------------------------------------------------
# Reading (mdi_comp.exr_deep, else OpenImageIO), writing with mdi_comp.exr_deep.


class _DeepFile:
    """A deep EXR as read: sample counts, header, channels (from OpenImageIO, on demand).

    OpenImageIO's ``DeepData`` has no bulk accessor: values come out one C-level call per sample
    (``np.fromiter(map(deep_value, pixels, channels, samples))``, no Python bytecode per sample),
    several times faster than the OpenEXR bindings' per-pixel arrays.

    Attributes
    ----------
    path : str
    width, height : int
        Of the data window.
    header : dict
        Attributes as :func:`_header_of` gives them, plus ``dataWindow`` and ``displayWindow``.
    names : dict
        Channel name -> channel index.
    counts : numpy.ndarray
        (P,) int64 samples per pixel, row-major over the data window.
    present : numpy.ndarray
        (P,) bool: the pixels holding samples.
    """

    def __init__(self, path: str, spec, counts: np.ndarray, names, deep=None, arrays=None):
        """From the counts and either OpenImageIO's ``deep`` (values on demand) or the channel
        ``arrays`` already read (exr_deep's reader)."""
        self.path = path
        self.width, self.height = int(spec.width), int(spec.height)
        self.header = _header_of(spec)
        self.names = {str(n): i for i, n in enumerate(names)}
        self.counts = np.asarray(counts, np.int64)
        self.present = self.counts > 0
        self.total = int(self.counts.sum())
        self._deep = deep
        self._arrays = arrays
        self._index = None
        self._read: dict = {}  # (name, dtype) -> values drawn from OpenImageIO already

    @classmethod
    def from_deepdata(cls, path: str, deep, spec) -> _DeepFile:
        npix = int(spec.width) * int(spec.height)
        counts = np.fromiter(map(deep.samples, range(npix)), np.int64, count=npix)
        return cls(path, spec, counts, spec.channelnames, deep=deep)

    def has(self, *names: str) -> bool:
        return all(n in self.names for n in names)

    def get(self, name: str, dtype=np.float32) -> np.ndarray:
        """(S,) values of one channel, in file order (pixel by pixel): a new array each call
        (OpenImageIO's, one call a sample, are drawn once)."""
        if self._deep is None:
            return self._arrays[name].astype(dtype)
        key = (name, np.dtype(dtype))
        if key not in self._read:
            self._read[key] = self._draw(name, dtype)
        return self._read[key].copy()

    def _draw(self, name: str, dtype) -> np.ndarray:
        if self._index is None:  # one (pixel, sample) pair per sample, as Python ints
            pix = _pixel_of_sample(self.counts)
            self._index = (pix.tolist(), (np.arange(self.total) - _starts(self.counts)[pix])
                           .tolist())
        pix, smp = self._index
        uint = np.dtype(dtype).kind == "u"
        value = self._deep.deep_value_uint if uint else self._deep.deep_value
        chan = itertools.repeat(self.names[name], self.total)
        return np.fromiter(map(value, pix, chan, smp), dtype, count=self.total)


def _header_of(spec) -> dict:
    """An ImageSpec's attributes as Python values (matrices as (4, 4) arrays, vectors as
    arrays), with OpenEXR's ``dataWindow``/``displayWindow`` as ((x0, y0), (x1, y1))."""
    out = {}
    for a in spec.extra_attribs:
        value = a.value
        if isinstance(value, tuple) and len(value) == 16 and "matrix" in str(a.type):
            value = np.asarray(value, np.float64).reshape(4, 4)
        elif isinstance(value, tuple) and value and not isinstance(value[0], str):
            value = np.asarray(value)
        out[a.name] = value
    x0, y0 = int(spec.x), int(spec.y)
    out["dataWindow"] = ((x0, y0), (x0 + int(spec.width) - 1, y0 + int(spec.height) - 1))
    fx, fy = int(spec.full_x), int(spec.full_y)
    out["displayWindow"] = ((fx, fy), (fx + int(spec.full_width) - 1,
                                       fy + int(spec.full_height) - 1))
    return out


def _read_deep(probe: _Probe) -> _DeepFile:
    """Read a probed deep file (MdiCompError naming the file on failure): one part of deep
    scanlines natively (``exr_deep.read_deep_scanline``), anything else (tiled, multi-part) with
    OpenImageIO; the header's values come from OpenImageIO either way."""
    import OpenImageIO as oiio

    from . import exr_deep

    inp = oiio.ImageInput.open(probe.path)
    if inp is None:
        raise MdiCompError(f"{probe.path}: cannot read EXR: {_one_line(oiio.geterror())}")
    try:
        if probe.part and not inp.seek_subimage(probe.part, 0):
            raise MdiCompError(f"{probe.path}: cannot read EXR part {probe.part}: "
                               f"{_one_line(inp.geterror() or oiio.geterror())}")
        spec = inp.spec()
        if exr_deep.readable(probe.attrs, probe.multipart):
            inp.close()
            try:
                counts, channels = exr_deep.read_deep_scanline(probe.path, probe.table_at,
                                                               probe.attrs, probe.channels)
            except exr_deep.CorruptDeep as exc:
                raise MdiCompError(f"{probe.path}: truncated or corrupt EXR ({exc})") from None
            except OSError as exc:
                raise _open_error(probe.path, exc) from exc
            return _DeepFile(probe.path, spec, counts, channels, arrays=channels)
        deep = inp.read_native_deep_image(probe.part, 0)
        if deep is None:
            raise MdiCompError(f"{probe.path}: truncated or corrupt EXR "
                               f"({_one_line(inp.geterror() or oiio.geterror())})")
        return _DeepFile.from_deepdata(probe.path, deep, spec)
    finally:
        inp.close()


def read_flat_exr(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """Channels ((H, W) float32 arrays) and header of a flat EXR, read with OpenImageIO (the
    OpenEXR bindings refuse a typed ``deepImageState``, which ``oiiotool --flatten`` keeps)."""
    import OpenImageIO as oiio

    probe = _probe(path)
    if probe.deep:
        raise MdiCompError(f"{path}: a deep EXR where a flat one is expected")
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise MdiCompError(f"{path}: cannot read EXR: {_one_line(oiio.geterror())}")
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
        if pixels is None:
            raise MdiCompError(f"{path}: truncated or corrupt EXR ({_one_line(inp.geterror())})")
    finally:
        inp.close()
    pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
    channels = {str(n): np.ascontiguousarray(pixels[..., i])
                for i, n in enumerate(spec.channelnames)}
    return channels, _header_of(spec)


def _one_line(text) -> str:
    return " ".join(str(text).split()) or "unknown error"


@dataclass
class _Channel:
    """One channel to write: its name, (S,) values in sample order, and OIIO type name."""

    name: str
    values: np.ndarray
    type: str = "float"


def _write_deep(path: str, shape: tuple[int, int], counts: np.ndarray,
                channels: list[_Channel], attributes: dict, extra: dict | None,
                state: int, tables: list[bytes] | None = None,
                framing: Framing | None = None) -> None:
    """Write a deep scanline EXR through :func:`atomic_path`, in one pass
    (:mod:`mdi_comp.exr_deep`: one native layout pass, zlib streams in threads, the header
    encoded there): our ``attributes`` as they are, the caller's ``extra`` through
    :func:`_attr`, and a typed ``deepImageState``. ``tables``: the packed count tables, when
    another file of the same samples made them (see :func:`mdi_comp.exr_deep.count_tables`).
    ``framing``: an input's windows and standard camera attributes, which then replace ours.
    """
    from .exr_deep import write_deep_scanline

    height, width = shape
    counts = np.asarray(counts, np.int64).reshape(-1)
    header = {**attributes, **(framing.attributes if framing else {}),
              **{k: _attr(v) for k, v in (extra or {}).items()}}
    place = {"origin": framing.origin, "display": framing.display_window} if framing else {}
    with atomic_path(path) as tmp:
        try:
            write_deep_scanline(tmp, width, height, counts,
                                [(c.name, c.type, c.values) for c in channels], tables=tables,
                                attributes=header, state=state, **place)
        except OSError as exc:
            raise MdiCompError(f"cannot write {path}: {_one_line(exc)}") from exc
        except (TypeError, ValueError) as exc:
            raise MdiCompError(f"cannot write {path}: {exc}") from exc


def _attr(value):
    """A header value the bindings store without loss: floats as doubles, bools as ints."""
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, float | np.floating):
        return np.array([value], np.float64)
    if isinstance(value, np.integer):
        return int(value)
    return value


def _m44f(m) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(m, np.float64), dtype=np.float32).reshape(4, 4)


def _m44d(m) -> np.ndarray:
    return np.ascontiguousarray(m, dtype=np.float64).reshape(4, 4)


def _v(values) -> np.ndarray:
    """A V2d / V3d attribute."""
    return np.asarray(values, np.float64).copy()


def _py(value):
    """A header value as plain Python: one-element arrays (doubles) as floats."""
    if isinstance(value, np.ndarray) and value.size == 1 and value.dtype.kind == "f":
        return float(value[0])
    return value


# ---------------------------------------------------------------------------------------------
# Bulk helpers over flat sample arrays.


def _starts(counts: np.ndarray) -> np.ndarray:
    starts = np.zeros(counts.size, np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    return starts


def _pixel_of_sample(counts: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(counts.size), counts)


def _sort_order(z: np.ndarray, counts: np.ndarray) -> np.ndarray | None:
    """Permutation sorting samples by Z within each pixel, or None when they already are."""
    if z.size < 2:
        return None
    pix = _pixel_of_sample(counts)
    if not np.any((z[1:] < z[:-1]) & (pix[1:] == pix[:-1])):
        return None
    return np.lexsort((z, pix))


def _sample_state(z: np.ndarray, counts: np.ndarray) -> int:
    """TIDY unless two samples of a pixel share a depth (then only SORTED)."""
    if z.size < 2:
        return _TIDY
    same = z[1:] == z[:-1]
    first = _starts(counts)[counts > 0]  # a pixel's first sample is not its neighbour's twin
    same[first[first > 0] - 1] = False
    return _SORTED if same.any() else _TIDY


# ---------------------------------------------------------------------------------------------
# Cameras: OpenEXR's matrices and back.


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


# ---------------------------------------------------------------------------------------------
# MDI files.


def _light_attributes(model: LightModel) -> dict:
    lt = model.light
    out = {
        "mdi:lightKind": lt.kind,
        "mdi:lightPath": lt.path,
        "mdi:lightName": lt.name,
        "mdi:lightOrigin": _v(model.origin),
        "mdi:lightAngle": np.array([model.tan_half_angle], np.float64),
        "mdi:lightHalfSize": _v([model.half_x, model.half_y]),
        "mdi:spherical": int(model.spherical),
        "mdi:planar": int(model.planar),
    }
    for key, value in lt.settings.items():
        if isinstance(value, str | bool | int | float | np.integer | np.floating):
            out[f"mdi:settings:{key}"] = _attr(value)
    return out


def _mdi_attributes(mdi: MDI) -> dict:
    v = mdi.view
    window = [float(v["x_left"]), float(v["y_top"]), float(v["pixel_x"]), float(v["pixel_y"])]
    lv = _light_view(mdi)
    return {
        "worldToCamera": _m44f(lv.exr_world_to_camera()),
        "worldToNDC": _m44f(lv.exr_world_to_ndc()),
        "mdi:file": "mdi",
        "mdi:projection": "perspective" if v["perspective"] else "parallel",
        "mdi:depth": "euclidean" if v["perspective"] else "planar",
        "mdi:window": window,
        "mdi:windowOrigin": _v(window[:2]),
        "mdi:pixelSize": _v(window[2:]),
        "mdi:nearClip": np.array([float(v["near_clip"])], np.float64),
        "mdi:worldToLight": _m44d(np.asarray(v["world_to_view"]).reshape(4, 4)),
        "mdi:bucketBase": np.array([mdi.bucket_base], np.float64),
        "mdi:bucketSize": np.array([mdi.bucket_size], np.float64),
        "mdi:buckets": int(mdi.nbuckets),
    }


def write_mdi_exr(path: str, mdi: MDI, model: LightModel, attributes: dict | None = None) -> None:
    """Write a light's MDI as a deep scanline EXR, one sample per depth pixel.

    Parameters
    ----------
    path : str
    mdi : MDI
    model : LightModel
        The light the MDI was rendered for; its shape and ``mdi:*`` settings go in the header.
    attributes : dict, optional
        More header attributes (``mdi:stage``, ``mdi:frame`` ...). Floats are stored as doubles.

    Notes
    -----
    Channels ``Z`` (float, the MDI depth: planar for parallel MDIs, Euclidean from the light
    centre for perspective ones; no ``ZBack``, which deep readers then take as equal to ``Z``:
    a copy of the depths took 45 % of the file and of its compression), ``A`` = 1 (half) and,
    when the MDI has slopes, ``mdi.steep`` (half, 1 or 0: whether the sample's surface gains
    more than a quarter of ``mdi:bucketSize`` of depth over one MDI pixel, the steep masks' test;
    a flag where the slope itself, a float of noise-like bits, would add 40 % to the file and its
    writing time). Rows are
    MDI rows, row 0 at the top. The rasteriser's bitmasks are those of the depths as stored; when
    an MDI's are not (one edited by hand, or read from a file written by an earlier mdi-comp),
    they are stored per sample in ``mdi.mask`` (and ``mdi.maskHi`` for 64 buckets), so that
    :func:`read_mdi_exr` gives back identical arrays.
    """
    counts = np.ascontiguousarray(mdi.count, np.int64).reshape(-1)
    depth = np.ascontiguousarray(mdi.depth, np.float32)
    channels = [_Channel("Z", depth), _Channel("A", np.ones(depth.size, np.float16), "half")]
    if mdi.slope is not None:
        # 0 or 1 as half bits (0x3C00 is 1.0): numpy's bool -> float16 cast took 0.05-0.15 s
        # on the production MDI's 8.7M samples.
        flags = (steep_flags(mdi.slope, mdi.bucket_size).astype(np.uint16) *
                 np.uint16(0x3C00)).view(np.float16)
        channels.append(_Channel("mdi.steep", flags, "half"))
    mask = np.asarray(mdi.mask)
    if not np.array_equal(mask, bucket_masks(depth, mdi.count, mdi.nbuckets, mdi.bucket_base,
                                             mdi.bucket_size, default_threads())):
        per_sample = np.repeat(mask.reshape(-1).astype(np.uint64), counts)
        channels.append(_Channel("mdi.mask", per_sample & 0xFFFFFFFF, "uint"))
        if mdi.nbuckets == 64:
            channels.append(_Channel("mdi.maskHi", per_sample >> 32, "uint"))
    _write_deep(path, (mdi.height, mdi.width), counts, channels,
                {**_mdi_attributes(mdi), **_light_attributes(model)}, attributes,
                _sample_state(depth, counts))


def _light_of(header: dict, path: str) -> tuple[LightModel, Light]:
    """The light model recorded in an MDI header, with a synthetic :class:`Light`."""
    w2l = np.asarray(header["mdi:worldToLight"], np.float64)
    frame = np.ascontiguousarray(w2l[:3, :3].T)
    origin = np.asarray(header.get("mdi:lightOrigin", np.zeros(3)), np.float64).copy()
    half_x, half_y = (float(v) for v in header.get("mdi:lightHalfSize", (0.0, 0.0)))
    tan_half = _py(header.get("mdi:lightAngle", 0.0))
    kind = str(header.get("mdi:lightKind", "distant" if not _perspective(header) else "sphere"))
    lpath = str(header.get("mdi:lightPath", "/" + os.path.splitext(os.path.basename(path))[0]))
    settings = {k[len("mdi:settings:"):]: _py(v) for k, v in header.items()
                if k.startswith("mdi:settings:")}
    l2w = np.eye(4)
    l2w[:3, :3], l2w[3, :3] = frame, origin
    light = Light(lpath, str(header.get("mdi:lightName", lpath.rsplit("/", 1)[-1])), kind, l2w,
                  angle=float(np.degrees(2.0 * np.arctan(tan_half))), width=2.0 * half_x,
                  height=2.0 * half_y, radius=half_x,
                  treat_as_point=kind == "sphere" and half_x == 0.0, settings=settings)
    model = LightModel(light, _perspective(header), bool(header.get("mdi:spherical", 0)),
                       bool(header.get("mdi:planar", 0)), frame, origin, half_x, half_y, tan_half)
    return model, light


def _perspective(header: dict) -> bool:
    return header.get("mdi:projection") == "perspective"


def read_mdi_exr(path: str) -> tuple[MDI, dict]:
    """Read an MDI written by :func:`write_mdi_exr`.

    Returns
    -------
    mdi : MDI
        Offsets, counts, sorted depths and bitmasks (recomputed from the depths with B and D, or
        read from ``mdi.mask`` when the file stores them); steep masks, and slopes of +inf or 0,
        when the file has ``mdi.steep`` (an MDI deep EXR without it, from another writer, gets
        none: the node then treats every surface as steep).
    info : dict
        ``model`` (LightModel), ``light`` (scene.Light), ``name`` (the channel name:
        ``mdi:lightName``, else the last component of ``mdi:lightPath``), ``path`` (the light's
        prim path), ``settings`` (its MdiShadowAPI settings) and ``attributes`` (every ``mdi:*``
        header attribute).

    Raises
    ------
    MdiCompError
        Missing, flat, truncated or corrupt file, one without the MDI attributes or with one
        of the wrong type or out of range (:func:`_check_mdi_header`), or NaN or infinite depths.
    """
    probe = _probe(path)
    _require_deep(probe)
    for key in ("mdi:projection", "mdi:worldToLight", "mdi:bucketBase", "mdi:bucketSize",
                "mdi:buckets", "mdi:windowOrigin", "mdi:pixelSize"):
        if not probe.has(key):
            raise MdiCompError(f"{path}: not an MDI deep EXR (no {key} attribute)")
    s = _read_deep(probe)
    header = s.header
    _check_mdi_header(path, _as_read(probe, header))
    depth = s.get("Z")
    _refuse_non_finite(s, "Z", depth)
    slope = None
    if s.has("mdi.steep"):
        slope = np.where(s.get("mdi.steep") > 0.5, np.float32(np.inf), np.float32(0.0))
    order = _sort_order(depth, s.counts)
    if order is not None:
        depth = depth[order]
        slope = None if slope is None else slope[order]
    shape = (s.height, s.width)
    count = s.counts.astype(np.int32).reshape(shape)
    offset = _starts(s.counts).astype(np.int32).reshape(shape)
    offset[count == 0] = -1
    nbuckets = int(header["mdi:buckets"])
    base, size = _py(header["mdi:bucketBase"]), _py(header["mdi:bucketSize"])
    (xl, yt), (px, py) = header["mdi:windowOrigin"], header["mdi:pixelSize"]
    view = make_view(header["mdi:worldToLight"], float(xl), float(yt), float(px), float(py),
                     shape[1], shape[0], _perspective(header),
                     _py(header.get("mdi:nearClip", -1e300)))
    stored = s.has("mdi.mask")
    mask = _stored_mask(s, nbuckets, shape) if stored else \
        bucket_masks(depth, count, nbuckets, base, size, default_threads())
    steep = None if slope is None else steep_masks(depth, slope, count, nbuckets, base, size,
                                                   mask if stored else None, default_threads())
    mdi = MDI(view, nbuckets, base, size, offset, count, mask, depth, slope, steep)
    model, light = _light_of(header, path)
    attrs = {k: _py(v) for k, v in header.items() if k.startswith("mdi:")}
    return mdi, {"model": model, "light": light, "name": light.name,
                 "path": light.path, "settings": dict(light.settings), "attributes": attrs}


def _stored_mask(s: _DeepFile, nbuckets: int, shape: tuple[int, int]) -> np.ndarray:
    first = _starts(s.counts)[s.present]
    lo = s.get("mdi.mask", np.uint32)[first].astype(np.uint64)
    if nbuckets == 64 and s.has("mdi.maskHi"):
        lo |= s.get("mdi.maskHi", np.uint32)[first].astype(np.uint64) << np.uint64(32)
    mask = np.zeros(shape, np.uint64 if nbuckets == 64 else np.uint32)
    mask.reshape(-1)[s.present] = lo.astype(mask.dtype)
    return mask


# ---------------------------------------------------------------------------------------------
# Camera deep files.


def coverage_to_alpha(coverage: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Deep sample opacities whose front-to-back *over* shows each fragment's coverage.

    ``A_i = c_i / (1 - sum_{j<i} c_j)`` over each pixel's samples (nearest first), clipped to
    [0, 1]; ``coverage`` holds them pixel by pixel, ``counts`` how many each pixel has. The
    inverse of :func:`_visible`.
    """
    c = np.asarray(coverage, np.float64)
    out = np.clip(c, 0.0, 1.0).astype(np.float32)  # a pixel's first sample: A = c / 1
    pix = np.flatnonzero(counts > 1)  # most pixels have one sample: only these need more
    starts = _starts(counts)[pix]
    cum = c[starts]
    for r in range(1, int(counts.max(initial=0))):
        keep = counts[pix] > r
        pix, starts, cum = pix[keep], starts[keep], cum[keep]
        cs = c[starts + r]
        cum += cs
        remaining = 1.0 - (cum - cs)  # the same sums as 1 - (cumsum(c) - c)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(remaining > 1e-9, cs / remaining, np.where(cs > 0, 1.0, 0.0))
        out[starts + r] = np.clip(a, 0.0, 1.0)
    return out


def _visible(alpha: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per sample (sorted, pixel by pixel) ``A_i * prod_{j<i}(1 - A_j)``: its coverage."""
    a = np.clip(alpha.astype(np.float64), 0.0, 1.0)
    out = np.empty_like(a)
    trans = np.ones(counts.size)
    starts = _starts(counts)
    for r in range(int(counts.max(initial=0))):
        pix = np.flatnonzero(counts > r)
        at = starts[pix] + r
        out[at] = a[at] * trans[pix]
        trans[pix] *= 1.0 - a[at]
    return out.astype(np.float32)


@dataclass
class _CameraSamples:
    """The fragments of a Fragments set as sorted deep samples (valid slots, pixel by pixel):
    what the camera deep and the deep AOV share, their depths and packed count tables too."""

    counts: np.ndarray
    index: np.ndarray
    alpha: np.ndarray
    z: np.ndarray
    state: int
    shape: tuple[int, int]  # (H, W) of the camera image
    _tables: list[bytes] | None = None

    def take(self, dense: np.ndarray) -> np.ndarray:
        """(S, ...) values of an (H, W, K, ...) per-slot array, in sample order."""
        h, w, k = dense.shape[:3]
        return dense.reshape((h * w * k,) + dense.shape[3:])[self.index]

    def tables(self) -> list[bytes]:
        """The files' packed count tables, made by the first writer that asks."""
        from .exr_deep import count_tables

        with _TABLES_LOCK:  # module-wide: a lock would stop Fragments pickling (Dask)
            if self._tables is None:
                self._tables = count_tables(self.counts, self.shape[1], self.shape[0])
            return self._tables


_SAMPLES_LOCK = threading.Lock()
_TABLES_LOCK = threading.Lock()


def _camera_samples(frags: Fragments) -> _CameraSamples:
    """Flat slot indices of the fragments sorted by depth within each pixel, and their alpha
    (computed once per Fragments: the camera deep and the deep AOV share them)."""
    with _SAMPLES_LOCK:  # the two writers may ask at once, from their threads
        cached = frags.__dict__.get("_deep_samples")
        if cached is None:
            cached = frags.__dict__["_deep_samples"] = _sorted_samples(frags)
    return cached


def _sorted_samples(frags: Fragments) -> _CameraSamples:
    counts = frags.nfrag.reshape(-1).astype(np.int64)
    index = np.flatnonzero(frags.valid)  # slot order: nearest first in the usual case
    z = frags.depth.reshape(-1)[index].astype(np.float32)
    order = _sort_order(z, counts)
    if order is not None:
        index, z = index[order], z[order]
    alpha = coverage_to_alpha(frags.coverage.reshape(-1)[index], counts)
    return _CameraSamples(counts, index, alpha, z, _sample_state(z, counts), frags.nfrag.shape)


def write_camera_deep(path: str, frags: Fragments, view: View, attributes: dict | None = None,
                      positions: bool = True, framing: Framing | None = None) -> None:
    """Write camera fragments as a deep scanline EXR, nearest sample first.

    Parameters
    ----------
    path : str
    frags : Fragments
    view : View
        The camera: ``worldToCamera``, ``worldToNDC``, the screen window and the exact
        ``mdi:*`` camera go in the header.
    attributes : dict, optional
        More header attributes.
    positions : bool
        Also store world positions ``P.X, P.Y, P.Z`` (premultiplied), so that a read gives the
        fragments' own points; without them they are rebuilt from the pixel centre and ``Z``
        (up to half a pixel off).
    framing : mdi_comp.exr.Framing, optional
        Windows and standard attributes (the render's ``pixelAspectRatio``) in place of ours.

    Notes
    -----
    Channels: ``Z`` = ``ZBack`` (depth along the view axis), ``A`` (the opacity that shows the
    fragment's coverage under *over*, see the module notes), ``R, G, B`` = colour * ``A``,
    ``N.X, N.Y, N.Z`` = world normal * ``A`` (``mdi:normalsPremultiplied`` = 1) and, with
    ``positions``, ``P.X, P.Y, P.Z`` = world position * ``A``.
    """
    cs = _camera_samples(frags)
    z = cs.z
    a = cs.alpha[:, None]
    rgb = cs.take(frags.color) * a
    channels = [_Channel(c, rgb[:, i]) for i, c in enumerate("RGB")]
    channels += [_Channel("A", cs.alpha), _Channel("Z", z), _Channel("ZBack", z)]
    groups = [("N", frags.normal)] + ([("P", frags.position)] if positions else [])
    for prefix, dense in groups:
        vals = cs.take(dense) * a
        channels += [_Channel(f"{prefix}.{axis}", vals[:, i]) for i, axis in enumerate("XYZ")]
    attrs = {**_camera_attributes(view), "mdi:file": "camera", "mdi:alpha": "over",
             "mdi:normalsPremultiplied": 1, "mdi:fragmentSlots": int(frags.depth.shape[2])}
    if positions:
        attrs["mdi:positionsPremultiplied"] = 1
    _write_deep(path, frags.nfrag.shape, cs.counts, channels, attrs, attributes, cs.state,
                cs.tables(), framing)


@dataclass
class CameraDeep:
    """A read camera deep EXR: its fragments, its view and its header (doubles as floats)."""

    fragments: Fragments
    view: View
    header: dict


def read_camera_deep(path: str, max_samples: int = MAX_SAMPLES) -> tuple[Fragments, View]:
    """Camera fragments and view from a scanline deep EXR (ours or another renderer's).

    Parameters
    ----------
    path : str
        A deep EXR (of a multi-part file, its first deep part) with ``worldToCamera`` and
        ``worldToNDC``, a float or half ``Z``; ``ZBack``, ``A`` (else ``AR, AG, AB``, else
        opaque), ``R, G, B``, ``N.*`` and ``P.*`` are optional; samples may be unsorted.
        Samples of zero alpha are left out.
    max_samples : int
        K at most: in a pixel of more samples the K most visible are kept and every other
        gives its coverage to the kept one nearest in depth.

    Returns
    -------
    fragments : Fragments
        (H, W, K) slots, nearest first; coverage from the samples' alpha under *over*;
        positions from ``P.*`` when present, else from the pixel centre's ray and ``Z``; normals
        from ``N.*`` when present, else from the neighbouring samples' positions.
    view : View
        From the exact ``mdi:*`` camera when present, else rebuilt from the two matrices.

    Raises
    ------
    MdiCompError
        Missing, flat, truncated or corrupt file, one without ``worldToCamera``/``worldToNDC``
        or whose camera attributes are unusable (:func:`_check_camera_header`: NaN, singular or
        no projection), or one with a NaN or infinite ``Z``, alpha, ``P.*`` or ``N.*``, or
        ``Z <= 0`` under a perspective camera.
    """
    cam = read_camera_deep_file(path, max_samples)
    return cam.fragments, cam.view


def read_camera_deep_file(path: str, max_samples: int = MAX_SAMPLES) -> CameraDeep:
    """:func:`read_camera_deep`, with the file's header."""
    probe = _probe(path)
    _require_deep(probe)
    if probe.has("mdi:worldToLight") or probe.attrs.get("mdi:file", ("", b""))[1] == b"mdi":
        raise MdiCompError(f"{path}: a light's MDI, not a camera deep EXR (an MDI is given with "
                           "--mdi)")
    for key in ("worldToCamera", "worldToNDC"):
        if not probe.has(key):
            raise MdiCompError(f"{path}: deep EXR has no {key} attribute: the camera of its "
                               "samples is unknown")
    s = _read_deep(probe)
    header = s.header
    _check_camera_header(path, _as_read(probe, header))
    z, alpha = s.get("Z"), _alpha(s)
    _refuse_non_finite(s, "Z", z)
    _refuse_non_finite(s, "A" if s.has("A") else "AR, AG, AB", alpha)
    for name in ("P.X", "P.Y", "P.Z", "N.X", "N.Y", "N.Z"):
        if s.has(name):
            _refuse_non_finite(s, name, s.get(name))
    sel, counts = _selection(z, alpha, s.counts)
    take = (lambda v: v) if sel is None else (lambda v: v[sel])
    z, alpha = take(z), take(alpha)
    view = _exact_view(header, s.width, s.height) or view_from_matrices(
        header["worldToCamera"], header["worldToNDC"], header["dataWindow"],
        header["displayWindow"], z)
    if not view.orthographic and z.size and not z.min() > 0:
        n = int(np.count_nonzero(~(z > 0)))
        raise MdiCompError(f"{path}: {n} deep sample{'s' * (n > 1)} with Z <= 0 (at or behind "
                           "the eye of a perspective camera)")
    frags = _fragments(s, view, header, counts, z, alpha, take, max_samples)
    return CameraDeep(frags, view, {k: _py(v) for k, v in header.items()})


def _alpha(s: _DeepFile) -> np.ndarray:
    """(S,) sample opacities in file order: ``A``; else the mean of OpenEXR's per-colour
    ``AR, AG, AB``; else opaque (a deep depth pass)."""
    if s.has("A"):
        return s.get("A")
    if s.has("AR", "AG", "AB"):
        total = s.get("AR", np.float64) + s.get("AG", np.float64) + s.get("AB", np.float64)
        return (total / 3.0).astype(np.float32)
    return np.ones(s.total, np.float32)


def _refuse_non_finite(s: _DeepFile, name: str, values: np.ndarray) -> None:
    """MdiCompError naming the file, how many samples and the first pixel, where a value of
    channel ``name`` is NaN or infinite."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    n = int(np.count_nonzero(bad))
    pix = int(np.searchsorted(np.cumsum(s.counts), np.flatnonzero(bad)[0], side="right"))
    (x0, y0), _ = s.header["dataWindow"]
    raise MdiCompError(f"{s.path}: {n} deep sample{'s' * (n > 1)} with a non-finite {name} "
                       f"(the first at pixel {x0 + pix % s.width}, {y0 + pix // s.width})")


def _selection(z: np.ndarray, alpha: np.ndarray, counts: np.ndarray):
    """The samples that are receivers, pixel by pixel nearest first, and their counts: indices
    into file order (None: all, already in order). A sample of zero opacity (a holdout's, an
    emitter's) covers nothing, so it receives no shadow and is no neighbour for the normals."""
    used = alpha > 0
    if used.all():
        return _sort_order(z, counts), counts
    idx = np.flatnonzero(used)
    pix = _pixel_of_sample(counts)[idx]
    idx = idx[np.lexsort((z[idx], pix))]
    return idx, np.bincount(pix, minlength=counts.size).astype(np.int64)


def _slots(z: np.ndarray, vis: np.ndarray, counts: np.ndarray, k: int):
    """Which sorted samples keep a fragment slot (``keep``) and the slot, ``pixel * k + rank``,
    that each sample's coverage goes to. A pixel of at most ``k`` samples keeps them all; in one
    of more, the ``k`` most visible keep theirs (the nearer first on ties) and every other gives
    its coverage to the kept sample nearest in depth (the nearer on ties): a veil of faint
    volume samples in front of a surface leaves the surface its place."""
    n = z.size
    pix = _pixel_of_sample(counts)
    start = _starts(counts)[pix]
    rank = np.arange(n) - start
    over = counts > k
    if not over.any():
        return np.ones(n, bool), pix * k + rank
    keep = rank < k
    idx = np.flatnonzero(over[pix])  # the samples of the full pixels, pixel by pixel
    order = idx[np.lexsort((rank[idx], -vis[idx], pix[idx]))]
    full = counts[over]
    keep[order] = np.arange(idx.size) - np.repeat(_starts(full), full) < k
    at = np.arange(n)
    prev = np.maximum.accumulate(np.where(keep, at, -1))
    nxt = np.minimum.accumulate(np.where(keep, at, n)[::-1])[::-1]
    has_prev, has_next = prev >= start, nxt < start + counts[pix]
    zd = z.astype(np.float64)
    nearer_prev = zd - zd[np.maximum(prev, 0)] <= zd[np.minimum(nxt, n - 1)] - zd
    target = np.where(keep, at, np.where(has_prev & (~has_next | nearer_prev), prev, nxt))
    before = np.cumsum(keep) - keep  # kept samples before each one
    return keep, pix * k + (before - before[start])[target]


def _fragments(s: _DeepFile, view: View, header: dict, counts: np.ndarray, z, alpha, take,
               max_samples) -> Fragments:
    """Scatter sorted samples (``counts`` a pixel) into (H, W, K) fragment slots."""
    h, w = view.height, view.width
    top = int(counts.max(initial=0))
    k = max(1, min(top, int(max_samples)), int(header.get("mdi:fragmentSlots", 0)))
    vis = _visible(alpha, counts)
    keep, slot = _slots(z, vis, counts, k)
    cov = np.bincount(slot, weights=vis, minlength=h * w * k)
    out = Fragments(
        position=np.zeros((h * w * k, 3), np.float32), normal=np.zeros((h * w * k, 3), np.float32),
        depth=np.zeros(h * w * k, np.float32), coverage=np.minimum(cov, 1.0).astype(np.float32),
        color=np.zeros((h * w * k, 3), np.float32), prim=np.full(h * w * k, -1, np.int32),
        nfrag=np.minimum(counts, k).astype(np.int32).reshape(h, w))
    ks = slot[keep]
    out.depth[ks] = z[keep]
    out.prim[ks] = 0
    a = alpha[keep]
    inv_a = np.where(a > 0, 1.0 / np.maximum(a, np.float32(1e-30)), 0.0).astype(np.float32)
    inv_a = inv_a[:, None]
    if s.has("R", "G", "B"):
        out.color[ks] = _stack(s, "RGB", "", take, keep) * inv_a
    pos = _positions(s, view, header, counts, z, take, keep, inv_a)
    out.position[ks] = pos
    has_n = s.has("N.X", "N.Y", "N.Z")
    if has_n:
        n = _stack(s, "XYZ", "N.", take, keep)
        if header.get("mdi:normalsPremultiplied", 1):
            n *= inv_a
        out.normal[ks] = _face_camera(_unit(n), pos, view)
    out = _reshape(out, h, w, k)
    if not has_n:
        out.normal[:] = estimate_normals(out.position, out.depth, out.valid, view)
    return out


def _stack(s: _DeepFile, axes: str, prefix: str, take, keep) -> np.ndarray:
    """(S_kept, 3) float32 of three channels, sorted, the kept samples."""
    out = np.empty((int(np.count_nonzero(keep)), len(axes)), np.float32)
    for i, c in enumerate(axes):
        out[:, i] = take(s.get(prefix + c))[keep]
    return out


def _positions(s, view, header, counts, z, take, keep, inv_a) -> np.ndarray:
    """World positions: ``P.*`` where present (and, if premultiplied, alpha > 0), else on the
    pixel centre's ray at depth ``Z``."""
    pix = _pixel_of_sample(counts)[keep]
    if not s.has("P.X", "P.Y", "P.Z"):
        return pixel_points(view, pix % view.width, pix // view.width, z[keep])
    p = _stack(s, "XYZ", "P.", take, keep)
    if not header.get("mdi:positionsPremultiplied", 1):
        return p
    p *= inv_a
    lost = inv_a[:, 0] == 0
    if np.any(lost):
        p[lost] = pixel_points(view, pix[lost] % view.width, pix[lost] // view.width,
                               z[keep][lost])
    return p


def pixel_points(view: View, px: np.ndarray, py: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """World points at ``depth`` along the view axis on the rays through pixel centres."""
    left, right, bottom, top = view.window
    sx = left + (np.asarray(px, np.float64) + 0.5) / view.width * (right - left)
    sy = top - (np.asarray(py, np.float64) + 0.5) / view.height * (top - bottom)
    d = np.asarray(depth, np.float64)
    scale = np.ones_like(d) if view.orthographic else d
    return transform_points(np.stack([sx * scale, sy * scale, -d], axis=1), view.camera_to_world)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return np.where(n > 0, v / np.where(n > 0, n, 1), 0).astype(v.dtype, copy=False)


def _reshape(f: Fragments, h: int, w: int, k: int) -> Fragments:
    return Fragments(f.position.reshape(h, w, k, 3), f.normal.reshape(h, w, k, 3),
                     f.depth.reshape(h, w, k), f.coverage.reshape(h, w, k),
                     f.color.reshape(h, w, k, 3), f.prim.reshape(h, w, k), f.nfrag)


def _toward_camera(position: np.ndarray, view: View) -> np.ndarray:
    """Unit vectors from ``position`` (..., 3) toward the camera."""
    if view.orthographic:
        back = np.asarray(view.camera_to_world, np.float64)[2, :3]
        return np.broadcast_to(back / np.linalg.norm(back), position.shape)
    eye = np.asarray(view.camera_to_world, np.float64)[3, :3]
    return _unit(eye - position)


def _face_camera(normal: np.ndarray, position: np.ndarray, view: View) -> np.ndarray:
    """(S, 3) normals flipped to face the camera; a zero normal becomes the view direction."""
    c2w = np.asarray(view.camera_to_world, np.float64)
    toward = (np.broadcast_to(c2w[2, :3], position.shape) if view.orthographic
              else c2w[3, :3] - position)
    zero = ~np.any(normal != 0, axis=-1)
    if np.any(zero):
        normal[zero] = _unit(toward[zero]).astype(normal.dtype)
    normal[np.einsum("ij,ij->i", normal, toward) < 0] *= -1
    return normal


def _neighbour_step(pos, depth, valid, axis: int, shift: int):
    """For each slot, the vector to the neighbouring pixel's sample nearest in depth, and the
    depth gap (inf where the neighbour has no sample)."""
    h, w, k = depth.shape
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    n = depth.shape[axis]
    src[axis] = slice(max(shift, 0), n + min(shift, 0))
    dst[axis] = slice(max(-shift, 0), n + min(-shift, 0))
    src, dst = tuple(src), tuple(dst)
    best_gap = np.full((h, w, k), np.inf, np.float32)
    best_vec = np.zeros((h, w, k, 3), np.float32)
    for j in range(k):
        nd = np.full((h, w), np.nan, np.float32)
        npos = np.zeros((h, w, 3), np.float32)
        nd[dst] = np.where(valid[src][..., j], depth[src][..., j], np.nan)
        npos[dst] = pos[src][..., j, :]
        gap = np.abs(nd[..., None] - depth)
        gap = np.where(np.isnan(gap), np.inf, gap)
        better = gap < best_gap
        best_gap = np.where(better, gap, best_gap)
        best_vec = np.where(better[..., None], (npos[..., None, :] - pos) * shift, best_vec)
    return best_vec, best_gap


def estimate_normals(position: np.ndarray, depth: np.ndarray, valid: np.ndarray,
                     view: View) -> np.ndarray:
    """Normals from neighbouring samples: the cross product of the steps to the right/down
    neighbours' samples nearest in depth (left/up where closer in depth), facing the camera.

    Slots without a neighbour along an axis get the direction toward the camera.
    """
    pos = np.asarray(position, np.float32)
    d = np.asarray(depth, np.float32)
    tangents = []
    for axis in (1, 0):
        fwd, gap_f = _neighbour_step(pos, d, valid, axis, 1)
        back, gap_b = _neighbour_step(pos, d, valid, axis, -1)
        use_b = gap_b < gap_f
        tangents.append((np.where(use_b[..., None], back, fwd), np.minimum(gap_f, gap_b)))
    (tx, gx), (ty, gy) = tangents
    with np.errstate(over="ignore", invalid="ignore"):  # steps between far-off samples
        n = _unit(np.cross(tx, -ty))  # x right, y down: right x up faces the camera
        bad = ~np.isfinite(gx) | ~np.isfinite(gy) | ~(np.linalg.norm(n, axis=-1) >= 0.5)
    toward = _toward_camera(pos, view)
    n = np.where(bad[..., None], toward, n)
    n = np.where(np.einsum("...i,...i->...", n, toward)[..., None] < 0, -n, n)
    return np.where(valid[..., None], n, 0.0).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# The deep shadow AOV.


def write_deep_aov(path: str, frags: Fragments, view: View, shadows: dict[str, np.ndarray],
                   attributes: dict | None = None, framing: Framing | None = None) -> None:
    """Write the deep shadow AOV: the camera samples with a ``shadow.<light>`` channel each.

    Parameters
    ----------
    path : str
    frags : Fragments
    view : View
    shadows : dict
        Light name -> (H, W, K) occluded fraction of each fragment (``node.shadow_aov``'s
        ``per_fragment``), in ``frags``' slot order.
    attributes : dict, optional
    framing : mdi_comp.exr.Framing, optional
        The windows and standard camera attributes of the input deep EXR the fragments came
        from (else the view's, at the origin).

    Notes
    -----
    Channels ``Z`` = ``ZBack``, ``A`` (as in the camera deep) and ``shadow.<light>`` = occluded
    fraction * ``A``. A deep flatten (front-to-back *over*) gives ``sum_i c_i s_i``, the flat
    AOV, because ``A`` is written so that *over* shows each fragment's coverage.
    """
    cs = _camera_samples(frags)
    z = cs.z
    channels = [_Channel("A", cs.alpha), _Channel("Z", z), _Channel("ZBack", z)]
    for name, per_fragment in shadows.items():
        per_fragment = np.asarray(per_fragment, np.float32)
        if per_fragment.shape != frags.depth.shape:
            raise MdiCompError(f"shadow.{name}: per-fragment shadow of shape "
                               f"{per_fragment.shape}, expected {frags.depth.shape}")
        channels.append(_Channel(f"shadow.{name}", cs.take(per_fragment) * cs.alpha))
    attrs = {**_camera_attributes(view), "mdi:file": "shadow", "mdi:alpha": "over",
             "mdi:lights": list(shadows) or [""]}
    _write_deep(path, frags.nfrag.shape, cs.counts, channels, attrs, attributes, cs.state,
                cs.tables(), framing)
