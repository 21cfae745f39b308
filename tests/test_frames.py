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


@pytest.mark.parametrize("spec, frames", [
    ("1000001-1000003", [1000001, 1000002, 1000003]),  # not rounded to 6 digits
    ("1001-1001.25x0.125", [1001, 1001.125, 1001.25]),
    ("0.1-0.3x0.1", [0.1, 0.2, 0.3]),  # exact decimals, not 0.30000000000000004
    ("1.1234567,1.1234568", [1.1234567, 1.1234568]),
    ("-1-1", [-1, 0, 1]),
])
def test_frames_are_exactly_the_ones_asked_for(spec, frames):
    assert parse_frames(spec) == frames


def test_frame_names_print_exactly():
    assert expand("s.####.exr", 1001.125) == "s.1001.125.exr"
    assert expand("s.####.exr", 1.1234567) == "s.0001.1234567.exr"
    assert expand("s.####.exr", 0.00005) == "s.0000.00005.exr"  # no exponent
    assert [expand("s.#.exr", f) for f in parse_frames("0.1-0.3x0.1")] == \
        ["s.0.1.exr", "s.0.2.exr", "s.0.3.exr"]


def test_a_frame_a_double_cannot_hold_is_refused():
    with pytest.raises(UsageError, match="--frames: 1.12345678901234567 has more digits"):
        parse_frames("1.12345678901234567")


def test_tokens_only_in_the_file_name():
    from mdi_comp.frames import literal

    assert expand("take#2/s.####.exr", 3) == "take#2/s.0003.exr"
    assert expand("a%04d/$F4/s.%04d.exr", 3) == "a%04d/$F4/s.0003.exr"
    assert not has_frame_token("take#2/s.exr") and has_frame_token("take#2/s.#.exr")
    assert expand(literal("sh#010") + ".shadow.####.exr", 7) == "sh#010.shadow.0007.exr"
    assert expand(literal("{light}") + ".{light}.exr", light="sun") == "{light}.sun.exr"
    with pytest.raises(UsageError, match="in the file name"):
        check_pattern("--output", "shot#/a.exr", [1, 2])


def test_padding_follows_printf():
    assert expand("s.%04d.exr", -1) == "s.-001.exr"  # the sign counts in the width
    assert expand("s.####.exr", -1) == "s.-001.exr"
    assert expand("s.####.exr", -12345) == "s.-12345.exr"
    assert expand("s.$F10.exr", 5) == "s.0000000005.exr"  # more than one digit of width


def test_two_frames_that_write_one_file_are_refused():
    from mdi_comp.job import check_frame_files

    with pytest.raises(UsageError, match=r"--output s\.0001\.exr: frames 1 and 1 both write"):
        check_frame_files([("--output", "s.####.exr")], [1, 1.0])
    with pytest.raises(UsageError, match=r"--write-deep a\.1000\.exr: the same file as "
                                         r"--output a\.1000\.exr \(frame 1000\)"):
        check_frame_files([("--output", "a.####.exr"), ("--write-deep", "a.#.exr")],
                          [999, 1000])
    check_frame_files([("--output", "a.####.exr"), ("--write-deep", "a.#.exr")], [999])


@pytest.mark.parametrize("frames, needle", [
    ([float("nan")], "not a finite frame"),
    ([float("inf")], "not a finite frame"),
    (["2"], "not a number"),
    ([True], "not a number"),
    ([], "empty"),
])
def test_python_frames_are_checked(tmp_path, frames, needle):
    import mdi_comp

    with pytest.raises(UsageError, match=needle):
        mdi_comp.render(str(tmp_path / "missing.usda"), frames=frames,
                        output=str(tmp_path / "s.####.exr"))
