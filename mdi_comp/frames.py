"""Frame ranges and frame tokens in output paths, as farms and compositors write them.

Frame specs: ``1001-1100``, ``1-10x2`` (every 2nd), ``5``, ``1,3,7`` and any comma-separated mix.
Path tokens, in the file name only (the last path component: a ``#`` in a folder is literal):
``####`` (zero-padded to the number of ``#``), ``%04d`` (printf), ``$F4`` (Houdini), and
``{light}`` for per-light files (anywhere in the path).
"""

from __future__ import annotations

import math
import numbers
import os
import re
from fractions import Fraction

from .errors import UsageError

_NUM = r"-?\d+(?:\.\d+)?"
_RANGE = re.compile(rf"^({_NUM})(?:-({_NUM})(?:x(\d+(?:\.\d+)?))?)?$")
# \x00 escapes a literal character (see literal()): paths never hold a NUL byte.
_TOKEN = re.compile(r"\x00(.)|#+|%0?(\d*)d|\$F(\d*)")
_ESCAPES = {"#": "h", "%": "p", "$": "s", "{": "b"}
_UNESCAPES = {v: k for k, v in _ESCAPES.items()}
MAX_FRAMES = 1_000_000
MAX_FRAME = 10 ** 15


def _frame_value(exact: Fraction, text: str) -> float | int:
    """The frame ``exact`` as USD takes it (a double; an int when whole), refused unless the
    double's shortest decimal is exactly ``exact``: its name then prints as it was asked for."""
    if not abs(exact) < MAX_FRAME:  # doubles hold integers exactly below 2^53 (USD times)
        raise UsageError(f"--frames: {text} is past the largest frame, {MAX_FRAME:.0e}")
    if exact.denominator == 1:
        return int(exact)
    value = float(exact)
    if Fraction(repr(value)) != exact:
        raise UsageError(f"--frames: {text} has more digits than a frame (a double) holds")
    return value


def parse_frames(spec: str) -> list[float | int]:
    """The frames of ``spec`` in order, without duplicates, each exactly the decimal asked for
    (a range's frames are first + i * step in exact arithmetic).

    Raises
    ------
    UsageError
        Naming ``--frames`` for an empty, malformed or reversed range, a zero step, or a frame
        with more digits than a double holds.
    """
    if spec is None or not str(spec).strip():
        raise UsageError("--frames: empty frame range")
    frames: list = []
    for part in str(spec).replace(" ", "").split(","):
        m = _RANGE.match(part)
        if not m:
            raise UsageError(f"--frames {spec}: cannot read {part!r} (use 1001-1100, 1-10x2, "
                             "5 or 1,3,7)")
        first = Fraction(m.group(1))
        if m.group(2) is None:
            frames.append(_frame_value(first, m.group(1)))
            continue
        last, step = Fraction(m.group(2)), Fraction(m.group(3) or "1")
        _frame_value(last, m.group(2))
        if step <= 0:
            raise UsageError(f"--frames {spec}: the step must be positive")
        if last < first:
            raise UsageError(f"--frames {spec}: {part} runs backwards")
        count = math.floor((last - first) / step) + 1
        if len(frames) + count > MAX_FRAMES:
            raise UsageError(f"--frames {spec}: more than {MAX_FRAMES} frames")
        frames.extend(_range(first, step, count, last, part))
    return dedupe(frames)


def _range(first: Fraction, step: Fraction, count: int, last: Fraction, part: str):
    """first + i * step for i < count, exactly: integers over 10^k (k: the decimals given)."""
    if first.denominator == 1 and step.denominator == 1:  # whole frames
        return range(int(first), int(first) + count * int(step), int(step))
    k = max(_decimals(first), _decimals(step))
    scale = 10 ** k
    a, b = int(first * scale), int(step * scale)
    if len(str(int(max(abs(first), abs(last))))) + k > 15:  # a double may not hold them all
        return [_frame_value(first + i * step, part) for i in range(count)]
    # At most 15 significant digits: the nearest double's shortest decimal is the frame's.
    return [n // scale if n % scale == 0 else n / scale
            for n in range(a, a + count * b, b)]


def _decimals(x: Fraction) -> int:
    """The decimals of a number read from decimal text (its denominator divides 10^k)."""
    k = 0
    while (x * 10 ** k).denominator != 1:
        k += 1
    return k


def dedupe(frames) -> list:
    """``frames`` in order, each once (1 and 1.0 are one frame)."""
    seen: set = set()
    return [f for f in frames if not (f in seen or seen.add(f))]


def check_frame(frame) -> float | int | None:
    """One frame given from Python (None: the stage's earliest time): a finite real number, as
    an int when whole. Raises UsageError naming ``frames`` otherwise."""
    if frame is None:
        return None
    if isinstance(frame, bool) or not isinstance(frame, numbers.Real):
        raise UsageError(f"frames: {frame!r} is not a number (give frame numbers, or a spec "
                         "string such as '1001-1100')")
    value = float(frame)
    if not math.isfinite(value):
        raise UsageError(f"frames: {frame!r} is not a finite frame")
    if not abs(value) < MAX_FRAME:
        raise UsageError(f"frames: {frame!r} is past the largest frame, {MAX_FRAME:.0e}")
    return int(value) if value.is_integer() else value


def literal(text: str) -> str:
    """``text`` escaped for a path pattern: its ``#``, ``%``, ``$`` and ``{`` are never tokens
    (a stage named ``sh#010.usda`` in the default outputs' names)."""
    return "".join(f"\x00{_ESCAPES[c]}" if c in _ESCAPES else c for c in text)


def shown(pattern: str) -> str:
    """``pattern`` as the user reads it (escapes removed), for messages."""
    return re.sub(r"\x00(.)", lambda m: _UNESCAPES.get(m.group(1), m.group(1)), pattern)


def _split(pattern: str) -> tuple[str, str]:
    """(folder part with its separator, file name)."""
    head, sep, tail = pattern.rpartition(os.sep)
    return head + sep, tail


def has_frame_token(pattern: str) -> bool:
    """Whether the file name of ``pattern`` holds a frame token."""
    return any(m.group(1) is None for m in _TOKEN.finditer(_split(pattern)[1]))


def frame_name(frame) -> str:
    """How ``frame`` prints (``1001``, ``1001.125``, ``default`` for None): exactly, never in
    exponent form."""
    if frame is None:
        return "default"
    if isinstance(frame, float) and not frame.is_integer():
        return _plain(frame)
    return str(int(frame))


def _plain(value: float) -> str:
    """The shortest decimal that reads back as ``value``, without an exponent."""
    text = repr(value)
    if "e" not in text:
        return text
    exact = Fraction(text)
    digits = 0
    while exact * 10 ** digits != int(exact * 10 ** digits):
        digits += 1
    return f"{float(exact):.{digits}f}" if digits < 30 else text


def _format(frame, width: int) -> str:
    """``frame`` padded as printf pads ``%0{width}d``: the sign counts in the width (-1 in four
    is ``-001``); a fraction keeps its exact decimals after the padded whole part."""
    if type(frame) is int:
        return str(frame).zfill(width)
    whole, dot, frac = frame_name(frame).partition(".")
    return whole.zfill(width) + dot + frac


def expander(pattern: str, light: str | None = None):
    """``frame -> expand(pattern, frame, light)``, the pattern read once (a check over every
    frame of a long range)."""
    head, tail = _split(pattern)
    if light is not None:
        head, tail = head.replace("{light}", light), tail.replace("{light}", light)
    parts: list = []  # the file name: literal text, and the widths of its frame tokens
    pos = 0
    for m in _TOKEN.finditer(tail):
        parts.append(tail[pos:m.start()])
        if m.group(1) is not None:  # an escaped literal
            parts.append(_UNESCAPES.get(m.group(1), m.group(1)))
        elif m.group(0).startswith("#"):
            parts.append(len(m.group(0)))
        else:
            parts.append(int(m.group(2) or m.group(3) or 0))
        pos = m.end()
    parts.append(tail[pos:])
    head = shown(head)
    plain = head + "".join(p for p in parts if isinstance(p, str))
    unexpanded = head + shown(tail)  # no frame: the tokens stay as written

    def run(frame) -> str:
        if frame is None:
            return unexpanded
        if len(parts) == 1:
            return plain
        if len(parts) == 3:  # one token, the usual name
            return f"{head}{parts[0]}{_format(frame, parts[1])}{parts[2]}"
        return head + "".join(p if isinstance(p, str) else _format(frame, p) for p in parts)

    return run


def expand(pattern: str, frame=None, light: str | None = None) -> str:
    """``pattern`` with the frame tokens of its file name replaced by ``frame`` and ``{light}``
    by ``light`` (None: left as it is); literal characters (:func:`literal`) unescaped."""
    return expander(pattern, light)(frame)


def check_pattern(flag: str, pattern: str, frames: list) -> None:
    """Several frames need a frame token, or every frame would overwrite one file."""
    if len(frames) > 1 and not has_frame_token(pattern):
        raise UsageError(f"{flag} {shown(pattern)}: {len(frames)} frames need a frame token "
                         "(#### or %04d) in the file name")
