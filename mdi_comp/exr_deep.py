"""A bulk writer of deep scanline OpenEXR files from numpy arrays.

Neither binding installed with mdi-comp has a bulk path for deep samples: OpenImageIO's
``DeepData`` takes one call per sample value and OpenEXR's takes one Python object per pixel, so a
1024² MDI of millions of samples spent seconds in the GIL. This module lays the file out itself,
as the OpenEXR file layout document specifies it (single part, ``deepscanline``, one scanline a
chunk, ZIPS: the OpenEXR byte interleave and delta predictor, then zlib), with the samples moved
by numpy slicing and the scanlines compressed in threads (``zlib`` releases the GIL).

It writes only the attributes a deep scanline file needs; :mod:`mdi_comp.deep` then copies its
chunks under the full header with the OpenEXR bindings, which also checks what this wrote.
"""

from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

MAGIC = 20000630
VERSION_DEEP = 2 | 0x800  # file format 2, "non-image" (deep) bit
COMPRESSION_ZIPS = 2
PIXEL_TYPES = {"uint": (0, np.dtype("<u4")), "half": (1, np.dtype("<f2")),
               "float": (2, np.dtype("<f4"))}
ZIP_LEVEL = 4  # OpenEXR's default
LINES_PER_TASK = 32  # scanlines compressed per thread-pool task


def _attr(name: str, kind: str, payload: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(payload)) \
        + payload


def _chlist(channels) -> bytes:
    out = b""
    for name, kind, _ in channels:
        out += name.encode() + b"\0" + struct.pack("<iB3xii", PIXEL_TYPES[kind][0], 0, 1, 1)
    return out + b"\0"


def _header(width: int, height: int, channels, max_samples: int) -> bytes:
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    attrs = [
        _attr("channels", "chlist", _chlist(channels)),
        _attr("chunkCount", "int", struct.pack("<i", height)),
        _attr("compression", "compression", bytes([COMPRESSION_ZIPS])),
        _attr("dataWindow", "box2i", box),
        _attr("displayWindow", "box2i", box),
        _attr("lineOrder", "lineOrder", bytes([0])),
        _attr("maxSamplesPerPixel", "int", struct.pack("<i", max_samples)),
        _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        _attr("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
        _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)),
        _attr("type", "string", b"deepscanline"),
        _attr("version", "int", struct.pack("<i", 1)),
    ]
    return struct.pack("<ii", MAGIC, VERSION_DEEP) + b"".join(attrs) + b"\0"


def _zip(raw: bytes) -> bytes:
    """OpenEXR's ZIP(S) packing: bytes split even/odd, delta-coded, deflated; the raw bytes when
    that is no smaller (the reader tells the two apart by size)."""
    if not raw:
        return raw
    b = np.frombuffer(raw, np.uint8)
    t = np.concatenate([b[0::2], b[1::2]])
    d = np.empty_like(t)
    d[0] = t[0]
    d[1:] = t[1:] - t[:-1] + np.uint8(128)  # wraps modulo 256, as OpenEXR's predictor does
    packed = zlib.compress(d.tobytes(), ZIP_LEVEL)
    return packed if len(packed) < len(raw) else raw


def write_deep_scanline(path: str, width: int, height: int, counts: np.ndarray, channels,
                        threads: int | None = None) -> None:
    """Write a deep scanline EXR.

    Parameters
    ----------
    path : str
        The file to write (written in place: callers write to a temporary name).
    width, height : int
        Image size; the data and display windows are ``(0, 0) - (width-1, height-1)``.
    counts : numpy.ndarray
        ``(height * width,)`` samples per pixel, row-major.
    channels : list of (name, kind, values)
        ``kind`` is ``"float"``, ``"half"`` or ``"uint"``; ``values`` holds one value per sample,
        pixel by pixel in row-major order. Written in name order, as OpenEXR lists channels.
    threads : int, optional
        Threads compressing scanlines (default: all cores).
    """
    counts = np.ascontiguousarray(counts, np.int64).reshape(height, width)
    channels = sorted(((n, k, np.ascontiguousarray(v, PIXEL_TYPES[k][1]).reshape(-1))
                       for n, k, v in channels), key=lambda c: c[0])
    line_samples = counts.sum(axis=1)
    line_start = np.zeros(height + 1, np.int64)
    np.cumsum(line_samples, out=line_start[1:])
    cumulative = np.cumsum(counts, axis=1, dtype=np.int64).astype("<i4")

    def chunk(y: int) -> bytes:
        a, b = int(line_start[y]), int(line_start[y + 1])
        data = b"".join(v[a:b].tobytes() for _, _, v in channels)
        table, packed = _zip(cumulative[y].tobytes()), _zip(data)
        return struct.pack("<iQQQ", y, len(table), len(packed), len(data)) + table + packed

    def block(y0: int) -> list[bytes]:
        return [chunk(y) for y in range(y0, min(y0 + LINES_PER_TASK, height))]

    head = _header(width, height, channels, int(counts.max(initial=0)))
    workers = threads or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        chunks = [c for b in pool.map(block, range(0, height, LINES_PER_TASK)) for c in b]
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
