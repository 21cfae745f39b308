"""A bulk writer (and reader) of deep scanline OpenEXR files from (and to) numpy arrays.

Neither binding installed with mdi-comp has a bulk path for deep samples: OpenImageIO's
``DeepData`` takes one call per sample value and OpenEXR's takes one Python object per pixel, so a
1024² MDI of millions of samples spent seconds in the GIL. This module lays the file out itself,
as the OpenEXR file layout document specifies it (single part, ``deepscanline``, one scanline a
chunk, ZIPS: the OpenEXR byte interleave and delta predictor, then a zlib stream). One native
pass lays out and predicts every line (``_core.exr_zip_lines``); ISA-L (the ``isal`` package)
compresses the lines in threads: standard zlib streams, which every OpenEXR reader inflates; on
the example shot's deep files 2.8x faster than libdeflate at OpenEXR's default level 4 for 3 %
more bytes, and, unlike zlib-ng's binding, it releases the GIL, so the threads compress side by
side.

The header is encoded here too, the attributes the file needs and the caller's: the values the
OpenEXR bindings take for their header dict (``int``, ``float``, ``str``, lists of floats or
strings, float32 / float64 numpy vectors and matrices), stored as the bindings would store them,
and the typed ``deepImageState``, which the bindings can only write as an opaque value (and then
cannot read back): each file is written once, with no copy under a header the bindings complete.

:func:`read_deep_scanline` reads such files back, ours or any writer's (one part; NONE, RLE or
ZIPS), the same way round: the whole file read, its chunks inflated by ISA-L in threads, one
native pass (``_core.exr_unzip_chunks``) undoing the predictor and interleave (and RLE) and laying
each line's channel runs into per-channel arrays.
"""

from __future__ import annotations

import mmap
import struct
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from isal import isal_zlib

from . import _core
from .native import default_threads

MAGIC = 20000630
VERSION_DEEP = 2 | 0x800  # file format 2, "non-image" (deep) bit
COMPRESSION_ZIPS = 2
PIXEL_TYPES = {"uint": (0, np.dtype("<u4")), "half": (1, np.dtype("<f2")),
               "float": (2, np.dtype("<f4"))}
ZIP_LEVEL = 2  # ISA-L's default, of its 0-3
# The count tables' lines are small (4 bytes a pixel) and the stream set-up of levels 1-3
# (dynamic Huffman tables) is most of their cost: level 0 packs the example's tables 4-5x faster
# for 25 % more table bytes, 2-3 % of a file.
TABLE_ZIP_LEVEL = 0
LINES_PER_TASK = 32  # scanlines compressed per thread-pool task


def _attr(name: str, kind: str, payload: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(payload)) \
        + payload


def _chlist(channels) -> bytes:
    out = b""
    for name, kind, _ in channels:
        out += name.encode() + b"\0" + struct.pack("<iB3xii", PIXEL_TYPES[kind][0], 0, 1, 1)
    return out + b"\0"


# numpy attribute values by shape: OpenEXR's type names for float32 and for float64 values.
_ARRAY_TYPES = {(1,): ("float", "double"), (2,): ("v2f", "v2d"), (3,): ("v3f", "v3d"),
                (3, 3): ("m33f", "m33d"), (4, 4): ("m44f", "m44d")}
# What the file's layout fixes: the caller cannot set these.
_RESERVED = {"channels", "chunkCount", "compression", "dataWindow", "displayWindow", "lineOrder",
             "maxSamplesPerPixel", "type", "version", "deepImageState", "name", "tiles"}


def _value(name: str, value) -> tuple[str, bytes]:
    """OpenEXR's type name and value bytes for a header value, typed as the OpenEXR bindings
    type it: ``int``, ``float`` (32-bit), ``str``, a list of floats (``floatvector``) or of
    strings (``stringvector``), a float32 / float64 array of shape (1,) (``float``/``double``),
    (2,), (3,), (3, 3) or (4, 4) (``v2f``/``v2d`` ... ``m44f``/``m44d``)."""
    if isinstance(value, bool | np.bool_):
        return "int", struct.pack("<i", int(value))
    if isinstance(value, int | np.integer):
        if not -2**31 <= int(value) < 2**31:
            raise ValueError(f"header attribute {name!r}: {value} does not fit an int attribute")
        return "int", struct.pack("<i", int(value))
    if isinstance(value, float):
        return "float", struct.pack("<f", value)
    if isinstance(value, str):
        return "string", value.encode()
    if isinstance(value, list | tuple) and value and all(isinstance(v, str) for v in value):
        return "stringvector", b"".join(struct.pack("<i", len(v.encode())) + v.encode()
                                        for v in value)
    if isinstance(value, list | tuple) and all(isinstance(v, float | int) for v in value):
        return "floatvector", struct.pack(f"<{len(value)}f", *value)
    if isinstance(value, np.ndarray) and value.dtype in (np.float32, np.float64):
        kinds = _ARRAY_TYPES.get(value.shape)
        if kinds:
            double = value.dtype == np.float64
            return kinds[double], np.ascontiguousarray(value, "<f8" if double else "<f4").tobytes()
    raise TypeError(f"header attribute {name!r}: cannot store a {type(value).__name__} "
                    f"{getattr(value, 'shape', '')}".rstrip())


def _header(width: int, height: int, channels, max_samples: int, attributes: dict | None = None,
            state: int | None = None, origin=(0, 0), display=None) -> bytes:
    ox, oy = (int(v) for v in origin)
    box = struct.pack("<4i", ox, oy, ox + width - 1, oy + height - 1)
    shown = box if display is None else struct.pack("<4i", *(int(v) for c in display for v in c))
    attrs = {
        "channels": ("chlist", _chlist(channels)),
        "chunkCount": ("int", struct.pack("<i", height)),
        "compression": ("compression", bytes([COMPRESSION_ZIPS])),
        "dataWindow": ("box2i", box),
        "displayWindow": ("box2i", shown),
        "lineOrder": ("lineOrder", bytes([0])),
        "maxSamplesPerPixel": ("int", struct.pack("<i", max_samples)),
        "pixelAspectRatio": ("float", struct.pack("<f", 1.0)),
        "screenWindowCenter": ("v2f", struct.pack("<2f", 0.0, 0.0)),
        "screenWindowWidth": ("float", struct.pack("<f", 1.0)),
        "type": ("string", b"deepscanline"),
        "version": ("int", struct.pack("<i", 1)),
    }
    for name, value in (attributes or {}).items():
        if name in _RESERVED:
            raise ValueError(f"header attribute {name!r} is fixed by the file's layout")
        attrs[name] = _value(name, value)
    if state is not None:
        attrs["deepImageState"] = ("deepImageState", bytes([state]))
    return (struct.pack("<ii", MAGIC, VERSION_DEEP)
            + b"".join(_attr(n, t, v) for n, (t, v) in sorted(attrs.items())) + b"\0")


def _packed_lines(channels: list[np.ndarray], line_start: np.ndarray,
                  threads: int, level: int = ZIP_LEVEL) -> list[bytes]:
    """OpenEXR's ZIP(S) packing of each line's samples ``line_start[l]:line_start[l+1]`` of
    ``channels`` (channel after channel): the layout, reorder and predictor of all lines in one
    native call, then a zlib stream per line (ISA-L ``level``, in threads); a line's raw bytes
    where that is no smaller (readers tell the two apart by size)."""
    item = sum(v.itemsize for v in channels)
    predicted = np.empty(int(line_start[-1]) * item, np.uint8)
    _core.exr_zip_lines(tuple(channels), line_start, predicted, threads)
    view = memoryview(predicted)
    offsets = (line_start * item).tolist()

    def pack(lo: int, hi: int) -> list[bytes]:
        out = []
        for y in range(lo, hi):
            a, b = offsets[y], offsets[y + 1]
            packed = isal_zlib.compress(view[a:b], level) if b > a else b""
            if len(packed) >= b - a:  # incompressible: stored as laid out, un-predicted
                s, e = line_start[y], line_start[y + 1]
                packed = b"".join(v[s:e].tobytes() for v in channels)
            out.append(packed)
        return out

    n = len(line_start) - 1
    starts = range(0, n, LINES_PER_TASK)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        parts = pool.map(lambda lo: pack(lo, min(lo + LINES_PER_TASK, n)), starts)
        return [p for part in parts for p in part]


def count_tables(counts: np.ndarray, width: int, height: int,
                 threads: int | None = None) -> list[bytes]:
    """Every line's packed table of cumulative sample counts, as :func:`write_deep_scanline`
    writes it (files of the same ``counts`` can share them)."""
    counts = np.ascontiguousarray(counts, np.int64).reshape(height, width)
    cumulative = np.cumsum(counts, axis=1, dtype=np.int64).astype("<i4").reshape(-1)
    return _packed_lines([cumulative], np.arange(height + 1, dtype=np.int64) * width,
                         threads or default_threads(), TABLE_ZIP_LEVEL)


def write_deep_scanline(path: str, width: int, height: int, counts: np.ndarray, channels,
                        threads: int | None = None, tables: list[bytes] | None = None,
                        attributes: dict | None = None, state: int | None = None,
                        origin=(0, 0), display=None) -> None:
    """Write a deep scanline EXR.

    Parameters
    ----------
    path : str
        The file to write (written in place: callers write to a temporary name).
    width, height : int
        Image size: the data window is ``origin - origin + (width-1, height-1)``.
    counts : numpy.ndarray
        ``(height * width,)`` samples per pixel, row-major.
    channels : list of (name, kind, values)
        ``kind`` is ``"float"``, ``"half"`` or ``"uint"``; ``values`` holds one value per sample,
        pixel by pixel in row-major order. Written in name order, as OpenEXR lists channels.
    threads : int, optional
        Threads compressing scanlines (default: all cores this process may use).
    tables : list of bytes, optional
        ``count_tables(counts, width, height)``, when the caller has them already.
    attributes : dict, optional
        More header attributes (see :func:`_value` for the types); they may replace
        ``pixelAspectRatio``, ``screenWindowCenter`` and ``screenWindowWidth``, not what the
        layout fixes (``ValueError``). A value of another type raises ``TypeError``.
    state : int, optional
        ``deepImageState`` (0 messy, 1 sorted, 2 non-overlapping, 3 tidy); none when omitted.
    origin : (int, int)
        The data window's top-left pixel.
    display : ((int, int), (int, int)), optional
        The display window, inclusive; the data window when omitted.
    """
    counts = np.ascontiguousarray(counts, np.int64).reshape(height, width)
    channels = sorted(((n, k, np.ascontiguousarray(v, PIXEL_TYPES[k][1]).reshape(-1))
                       for n, k, v in channels), key=lambda c: c[0])
    head = _header(width, height, channels, int(counts.max(initial=0)), attributes, state,
                   origin, display)
    line_start = np.zeros(height + 1, np.int64)
    np.cumsum(counts.sum(axis=1), out=line_start[1:])
    workers = threads or default_threads()
    if tables is None:
        tables = count_tables(counts, width, height, workers)
    elif len(tables) != height:
        raise ValueError(f"tables: {len(tables)} lines for an image of {height}")
    packed = _packed_lines([v for _, _, v in channels], line_start, workers)
    item = sum(v.itemsize for _, _, v in channels)
    data_off = line_start * item
    y0 = int(origin[1])
    chunks = [struct.pack("<iQQQ", y0 + y, len(tables[y]), len(packed[y]),
                          int(data_off[y + 1] - data_off[y])) + tables[y] + packed[y]
              for y in range(height)]
    offsets = np.zeros(height, "<u8")
    pos = len(head) + 8 * height
    for y, c in enumerate(chunks):
        offsets[y] = pos
        pos += len(c)
    with open(path, "wb") as f:
        f.write(head)
        f.write(offsets.tobytes())
        for c in chunks:
            f.write(c)


# ---------------------------------------------------------------------------------------------
# Reading: deep scanline files of any writer (one part; NONE, RLE or ZIPS: the compressions the
# OpenEXR library writes deep data with; it refuses ZIP's 16-line chunks for deep data, so such a
# file, and any other, is left to OpenImageIO).

_LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1}  # compression -> scanlines a chunk
_TYPE_OF = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_CHUNKS_A_BATCH = 256  # chunks inflated, then laid out, together


class CorruptDeep(ValueError):
    """The file's chunks do not hold what its header and tables say."""


def readable(attrs: dict, multipart: bool) -> bool:
    """Does :func:`read_deep_scanline` read a file of this first header (else OpenImageIO)?"""
    kind = attrs.get("type", ("", b""))[1]
    comp = attrs.get("compression", ("", b""))[1]
    return (not multipart and kind == b"deepscanline" and len(comp) == 1
            and comp[0] in _LINES_PER_CHUNK and attrs.get("chunkCount", ("", b""))[0] == "int"
            and attrs.get("dataWindow", ("", b""))[0] == "box2i")


def _channel_types(channels: dict) -> list[tuple[str, np.dtype]]:
    """(name, dtype) of each channel (name -> (type, x sampling, y sampling), in file order);
    CorruptDeep for an unknown type or a subsampled channel."""
    out = []
    for name, (kind, xs, ys) in channels.items():
        if kind not in _TYPE_OF or xs != 1 or ys != 1:
            raise CorruptDeep(f"channel {name!r}: type {kind}, sampling {xs} x {ys}")
        out.append((name, _TYPE_OF[kind]))
    return out


def _inflate(raw, size: int) -> bytes:
    try:
        out = isal_zlib.decompress(raw, bufsize=max(size, 1))
    except isal_zlib.error as exc:
        raise CorruptDeep(f"a chunk does not inflate: {exc}") from None
    if len(out) != size:
        raise CorruptDeep(f"a chunk inflates to {len(out)} bytes, not {size}")
    return out


def _decoded(comp: int, raw, size: int, workers: ThreadPoolExecutor):
    """Each chunk's bytes (raw: a list of buffers, size: their unpacked sizes) and its form for
    ``_core.exr_unzip_chunks``: stored (0), inflated (1) or still run-length coded (2)."""
    if comp == 0 and any(len(r) != s for r, s in zip(raw, size, strict=True)):
        raise CorruptDeep("an uncompressed chunk of the wrong size")
    forms = np.array([0 if len(r) == s else 2 if comp == 1 else 1
                      for r, s in zip(raw, size, strict=True)], np.uint8)
    zipped = [k for k in range(len(raw)) if forms[k] == 1]
    out = list(raw)
    for k, b in zip(zipped, workers.map(lambda k: _inflate(raw[k], size[k]), zipped),
                    strict=True):
        out[k] = b
    return tuple(out), forms


def read_deep_scanline(path: str, table_at: int, attrs: dict, channels: dict,
                       threads: int | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sample counts and channels of a deep scanline EXR whose first header is ``attrs`` (as
    ``deep_probe._parse_header`` gives them; :func:`readable` true), ``channels`` its channel list
    (``deep_probe._parse_chlist``), the headers ending at ``table_at``.

    Returns ``(counts, channels)``: ``(height * width,)`` int64 samples per pixel over the data
    window, row-major, and per channel name its values (``uint32``, ``float16`` or ``float32``)
    sample after sample, pixel by pixel. ``CorruptDeep`` where the chunks do not hold what the
    header and tables say; OSError as reading the file raises it.

    The file is mapped; its chunks are inflated by ISA-L in threads and laid out by one native
    pass (``_core.exr_unzip_chunks``): OpenImageIO's Python ``DeepData`` gives one value a
    call, 6 s for a 1920 x 1080 camera deep of 4M samples.
    """
    comp = attrs["compression"][1][0]
    x0, y0, x1, y1 = struct.unpack("<4i", attrs["dataWindow"][1])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width <= 0 or height <= 0:
        raise CorruptDeep(f"data window {width} x {height}")
    per = _LINES_PER_CHUNK[comp]
    nchunks = struct.unpack("<i", attrs["chunkCount"][1])[0]
    if nchunks != -(-height // per):
        raise CorruptDeep(f"{nchunks} chunks for {height} lines of {per}")
    channels = _channel_types(channels)
    with open(path, "rb") as f:  # mapped, not copied: the chunks are read where they lie
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    view = memoryview(data)
    table = np.frombuffer(data, "<u8", nchunks, table_at) if nchunks else np.zeros(0, "<u8")
    blocks: list = [None] * nchunks
    for off in table.tolist():
        if off + 28 > len(data):
            raise CorruptDeep("a chunk starts past the end of the file")
        y, counts_size, data_size, unpacked = struct.unpack_from("<iQQQ", data, off)
        k, rem = divmod(y - y0, per)
        if rem or not 0 <= k < nchunks or blocks[k] is not None:
            raise CorruptDeep(f"a chunk at line {y}")
        end = off + 28 + counts_size + data_size
        if end > len(data):
            raise CorruptDeep(f"the chunk of line {y} runs past the end of the file")
        blocks[k] = (view[off + 28:off + 28 + counts_size], view[off + 28 + counts_size:end],
                     unpacked)
    lines_of = np.minimum(np.arange(nchunks + 1, dtype=np.int64) * per, height)
    line_start = np.arange(height + 1, dtype=np.int64) * width  # the tables: width values a line
    workers = threads or default_threads()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        sizes = (np.diff(lines_of) * width * 4).tolist()
        raw, forms = _decoded(comp, [b[0] for b in blocks], sizes, pool)
        cumulative = np.empty(height * width, np.int32)
        _unzip(raw, forms, lines_of, line_start, (cumulative,), workers)
        cumulative = cumulative.reshape(height, width)
        counts = np.diff(cumulative, axis=1, prepend=0).astype(np.int64)
        if (counts < 0).any():
            raise CorruptDeep("a sample count table decreases")
        line_start = np.zeros(height + 1, np.int64)
        np.cumsum(cumulative[:, -1], out=line_start[1:])
        item = sum(dt.itemsize for _, dt in channels)
        want = np.diff(line_start[lines_of]) * item
        if [b[2] for b in blocks] != want.tolist():
            raise CorruptDeep("a chunk's unpacked size differs from its samples'")
        out = {name: np.empty(int(line_start[-1]), dt) for name, dt in channels}
        # The chunks inflated and laid out a batch at a time: the inflated bytes of only one
        # batch are held beside the file and the channels.
        for k0 in range(0, nchunks, _CHUNKS_A_BATCH):
            k1 = min(k0 + _CHUNKS_A_BATCH, nchunks)
            raw, forms = _decoded(comp, [b[1] for b in blocks[k0:k1]], want[k0:k1].tolist(),
                                  pool)
            _unzip(raw, forms, lines_of[k0:k1 + 1], line_start, tuple(out.values()), workers)
    return counts.reshape(-1), out


def _unzip(raw, forms, lines_of, line_start, channels, workers) -> None:
    try:
        _core.exr_unzip_chunks(raw, forms, lines_of, line_start, channels, workers)
    except ValueError as exc:
        raise CorruptDeep(f"chunks that do not hold their lines' samples ({exc})") from None
