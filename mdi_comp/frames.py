"""Frame ranges and frame tokens in output paths, as farms and compositors write them.

Frame specs: ``1001-1100``, ``1-10x2`` (every 2nd), ``5``, ``1,3,7`` and any comma-separated mix.
Path tokens: ``####`` (zero-padded to the number of ``#``), ``%04d`` (printf), ``$F4``
(Houdini), and ``{light}`` for per-light files.
"""

from __future__ import annotations

import re

from .errors import UsageError

_RANGE = re.compile(r"^(-?\d+(?:\.\d+)?)(?:-(-?\d+(?:\.\d+)?)(?:x(\d+(?:\.\d+)?))?)?$")
_TOKEN = re.compile(r"#+|%0?(\d*)d|\$F(\d?)")
MAX_FRAMES = 1_000_000
MAX_FRAME = 1e15


def _number(text: str) -> float | int:
    v = float(text)
    if not abs(v) < MAX_FRAME:  # a double's integers are exact below 2^53; USD times are doubles
        raise UsageError(f"--frames: {text} is past the largest frame, {MAX_FRAME:.0e}")
    return int(v) if v.is_integer() else v


def parse_frames(spec: str) -> list[float | int]:
    """The frames of ``spec`` in order, without duplicates.

    Raises
    ------
    UsageError
        Naming ``--frames`` for an empty, malformed or reversed range, or a zero step.
    """
    if spec is None or not str(spec).strip():
        raise UsageError("--frames: empty frame range")
    frames: list = []
    for part in str(spec).replace(" ", "").split(","):
        m = _RANGE.match(part)
        if not m:
            raise UsageError(f"--frames {spec}: cannot read {part!r} (use 1001-1100, 1-10x2, "
                             "5 or 1,3,7)")
        first = _number(m.group(1))
        if m.group(2) is None:
            frames.append(first)
            continue
        last, step = _number(m.group(2)), _number(m.group(3) or "1")
        if step <= 0:
            raise UsageError(f"--frames {spec}: the step must be positive")
        if last < first:
            raise UsageError(f"--frames {spec}: {part} runs backwards")
        count = int((last - first) / step + 1e-9) + 1
        if len(frames) + count > MAX_FRAMES:
            raise UsageError(f"--frames {spec}: more than {MAX_FRAMES} frames")
        frames.extend(_number(f"{first + i * step:.6g}") for i in range(count))
    seen: set = set()
    return [f for f in frames if not (f in seen or seen.add(f))]


def has_frame_token(pattern: str) -> bool:
    return bool(_TOKEN.search(pattern))


def _format(frame, width: int) -> str:
    if isinstance(frame, float) and not frame.is_integer():
        whole, frac = f"{frame:.6g}".split(".") if "." in f"{frame:.6g}" else (f"{frame}", "")
        return whole.zfill(width) + (f".{frac}" if frac else "")
    return str(int(frame)).zfill(width) if frame >= 0 else "-" + str(-int(frame)).zfill(width)


def expand(pattern: str, frame=None, light: str | None = None) -> str:
    """``pattern`` with its frame tokens replaced by ``frame`` and ``{light}`` by ``light``."""
    out = pattern
    if light is not None:
        out = out.replace("{light}", light)
    if frame is None:
        return out

    def sub(m: re.Match) -> str:
        tok = m.group(0)
        if tok.startswith("#"):
            width = len(tok)
        elif tok.startswith("%"):
            width = int(m.group(1) or 0)
        else:
            width = int(m.group(2) or 0)
        return _format(frame, width)

    return _TOKEN.sub(sub, out)


def check_pattern(flag: str, pattern: str, frames: list) -> None:
    """Several frames need a frame token, or every frame would overwrite one file."""
    if len(frames) > 1 and not has_frame_token(pattern):
        raise UsageError(f"{flag} {pattern}: {len(frames)} frames need a frame token "
                         "(#### or %04d) in the path")
