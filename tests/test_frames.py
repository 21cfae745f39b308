"""Frame specs and output tokens."""

from __future__ import annotations

import pytest

from mdi_comp.errors import UsageError
from mdi_comp.frames import check_pattern, expand, has_frame_token, parse_frames


@pytest.mark.parametrize("spec, frames", [
    ("1001-1004", [1001, 1002, 1003, 1004]),
    ("1-10x2", [1, 3, 5, 7, 9]),
    ("5", [5]),
    ("1,3,7", [1, 3, 7]),
    ("1-3,2,9", [1, 2, 3, 9]),
    ("1.5", [1.5]),
    ("0-1x0.5", [0, 0.5, 1]),
])
def test_parse(spec, frames):
    assert parse_frames(spec) == frames


@pytest.mark.parametrize("spec", ["", "a-b", "5-1", "1-10x0", "1-", "1--", "x2"])
def test_bad_specs_name_the_flag(spec):
    with pytest.raises(UsageError, match="--frames"):
        parse_frames(spec)


def test_tokens():
    assert expand("s.####.exr", 7) == "s.0007.exr"
    assert expand("s.#.exr", 1001) == "s.1001.exr"
    assert expand("s.%04d.exr", 12) == "s.0012.exr"
    assert expand("s.%d.exr", 12) == "s.12.exr"
    assert expand("s.$F4.exr", 3) == "s.0003.exr"
    assert expand("mdi.{light}.####.exr", 2, light="sun") == "mdi.sun.0002.exr"
    assert expand("plain.exr", None) == "plain.exr"
    assert expand("s.####.exr", 1.5) == "s.0001.5.exr"
    assert has_frame_token("a.####.exr") and not has_frame_token("a.exr")


def test_several_frames_need_a_token():
    check_pattern("--output", "a.exr", [1])
    with pytest.raises(UsageError, match="--output"):
        check_pattern("--output", "a.exr", [1, 2])
