"""The EXR header: what a file is, before any reader touches a pixel, and its values.

:func:`_probe` reads the magic number, version flags, every part's header attributes (typed as
far as the readers need: strings, ints, floats, boxes, the channel list) and checks the chunk
offset table, so that not an EXR, a flat file where a deep one is expected, a missing
``worldToCamera`` or a truncated file give one MdiCompError line naming the file before the
OpenEXR bindings or OpenImageIO read anything (their own failures are tracebacks, hangs or
silently short images). Header values: typed for writing (:func:`_attr`, :func:`_m44f`,
:func:`_m44d`, :func:`_v`), plain Python when read (:func:`_py`).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from .errors import MdiCompError

_MAGIC = b"\x76\x2f\x31\x01"
_FLAG_DEEP, _FLAG_MULTIPART = 0x800, 0x1000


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


def _one_line(text) -> str:
    return " ".join(str(text).split()) or "unknown error"
