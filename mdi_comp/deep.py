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

Every file is probed first (:mod:`mdi_comp.deep_probe`, our own header parser): not an EXR, a
flat file where a deep one is expected, a missing ``worldToCamera`` or a truncated chunk table
give one MdiCompError line naming the file before any pixel is read. The header values a reader
builds on are then checked (:mod:`mdi_comp.deep_headers`: typed, finite, in range, matrices
invertible), one line naming the file and the attribute; the cameras come from the header's
matrices (:mod:`mdi_comp.deep_camera`).
"""

from __future__ import annotations

import itertools
import os
import threading
from dataclasses import dataclass

import numpy as np

from .camera import View
from .deep_camera import _camera_attributes, _exact_view, _light_view, view_from_matrices
from .deep_headers import _as_read, _check_camera_header, _check_mdi_header
from .deep_probe import (
    _attr,
    _m44d,
    _one_line,
    _open_error,
    _Probe,
    _probe,
    _py,
    _require_deep,
    _v,
)
from .errors import MdiCompError
from .exr import Framing, atomic_path, camera_attributes
from .fragments import Fragments
from .lights import LightModel
from .mdi import MDI, bucket_masks, steep_flags, steep_masks
from .native import default_threads, make_view
from .scene import Light, transform_points

MAX_SAMPLES = 8
"""Largest K :func:`read_camera_deep` keeps per pixel: in a pixel of more samples the K most
visible keep a slot and every other gives its coverage to the kept one nearest in depth."""

_MESSY, _TIDY = 0, 3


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
    """TIDY (sorted nearest first, no two samples overlapping) unless two samples of a pixel
    share a depth: point samples (no ``ZBack``) at one depth are neither in OpenEXR's SORTED
    order (Z, then ZBack, strictly increasing) nor non-overlapping, so MESSY."""
    if z.size < 2:
        return _TIDY
    same = z[1:] == z[:-1]
    first = _starts(counts)[counts > 0]  # a pixel's first sample is not its neighbour's twin
    same[first[first > 0] - 1] = False
    return _MESSY if same.any() else _TIDY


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
        **camera_attributes(lv),  # the light's projection as OpenEXR's camera (screen window)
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
