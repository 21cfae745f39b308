"""The bulk deep scanline writer, read back by both OpenEXR readers we ship with."""

from __future__ import annotations

import numpy as np
import pytest

from mdi_comp.exr_deep import write_deep_scanline


@pytest.mark.parametrize("threads", [1, 3])
def test_samples_come_back_through_openimageio(tmp_path, threads):
    import OpenImageIO as oiio

    rng = np.random.default_rng(3)
    w, h = 37, 23
    counts = rng.integers(0, 5, w * h)
    counts[:w] = 0  # an empty first line
    counts[-1] = 9
    n = int(counts.sum())
    z = (rng.random(n) * 10).astype(np.float32)
    a = rng.random(n).astype(np.float16)
    u = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
    path = str(tmp_path / "d.exr")
    write_deep_scanline(path, w, h, counts, [("Z", "float", z), ("A", "half", a),
                                             ("mdi.mask", "uint", u)], threads=threads)
    inp = oiio.ImageInput.open(path)
    spec = inp.spec()
    dd = inp.read_native_deep_image()
    inp.close()
    assert spec.deep and spec.get_string_attribute("compression") == "zips"
    assert spec.channelnames == ("A", "Z", "mdi.mask")  # OpenEXR lists channels by name
    got_counts = np.array([dd.samples(p) for p in range(w * h)])
    assert np.array_equal(got_counts, counts)
    pix = np.repeat(np.arange(w * h), counts)
    smp = np.arange(n) - np.concatenate([[0], np.cumsum(counts)[:-1]])[pix]
    back_z = np.array([dd.deep_value(p, 1, s) for p, s in zip(pix, smp, strict=True)])
    back_a = np.array([dd.deep_value(p, 0, s) for p, s in zip(pix, smp, strict=True)])
    back_u = np.array([dd.deep_value_uint(p, 2, s) for p, s in zip(pix, smp, strict=True)])
    assert np.array_equal(back_z.astype(np.float32), z)
    assert np.array_equal(back_a.astype(np.float16), a)
    assert np.array_equal(back_u, u)


def test_openexr_bindings_read_it(tmp_path):
    import OpenEXR

    counts = np.array([0, 1, 2, 3, 0, 1], np.int64)
    z = np.arange(7, dtype=np.float32)
    path = str(tmp_path / "d.exr")
    write_deep_scanline(path, 3, 2, counts, [("Z", "float", z)])
    f = OpenEXR.File(path, separate_channels=True)
    px = f.channels()["Z"].pixels
    assert px.shape == (2, 3)
    flat = [v for row in px for cell in row if cell is not None for v in np.atleast_1d(cell)]
    assert np.array_equal(np.asarray(flat, np.float32), z)
    assert f.header()["type"] == OpenEXR.deepscanline


def test_incompressible_lines_are_stored_raw(tmp_path):
    """A line whose zlib stream would be no smaller is stored as laid out (channel by channel,
    not reordered): readers tell the two apart by size, so it must read back the same."""
    import OpenImageIO as oiio

    rng = np.random.default_rng(11)
    w, h = 16, 3
    counts = np.repeat([2, 0, 1], w)  # line 0 random bits, line 2 zeros
    n = int(counts.sum())
    u = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
    u[2 * w:] = 0
    z = np.where(np.arange(n) < 2 * w, rng.random(n), 0.0).astype(np.float32)
    path = str(tmp_path / "raw.exr")
    write_deep_scanline(path, w, h, counts, [("u", "uint", u), ("Z", "float", z)])
    with open(path, "rb") as f:
        data = f.read()
    raw_line0 = z[:2 * w].tobytes() + u[:2 * w].tobytes()  # Z before u: name order
    assert raw_line0 in data  # stored raw, not predicted
    dd = oiio.ImageInput.open(path).read_native_deep_image()
    back_u = [dd.deep_value_uint(p, 1, s) for p in range(w * h) for s in range(dd.samples(p))]
    back_z = [dd.deep_value(p, 0, s) for p in range(w * h) for s in range(dd.samples(p))]
    assert np.array_equal(np.array(back_u, np.uint32), u)
    assert np.array_equal(np.array(back_z, np.float32), z)


def test_native_pre_pass_refuses_line_starts_that_are_not_int64():
    from mdi_comp import _core

    out = np.empty(8, np.uint8)
    with pytest.raises(ValueError, match="int64"):
        _core.exr_zip_lines((np.zeros(2, np.float32),), np.array([0, 2], np.int32), out, 1)


# One value of every type the header encoder takes, as the deep writers pass them.
_HEADER_VALUES = {
    "worldToCamera": np.arange(16, dtype=np.float32).reshape(4, 4) / 7,
    "mdi:cameraToWorld": np.arange(16, dtype=np.float64).reshape(4, 4) / 7,
    "mdi:m33": np.arange(9, dtype=np.float32).reshape(3, 3) / 3,
    "screenWindowCenter": np.array([0.25, -0.5], np.float32),
    "screenWindowWidth": 1.75,
    "mdi:windowMin": np.array([-0.3, 0.1], np.float64),
    "mdi:lightOrigin": np.array([1.0, 2.5, -3.0], np.float64),
    "mdi:v3f": np.array([1.0, 2.5, -3.0], np.float32),
    "mdi:near": np.array([0.1], np.float64),
    "mdi:window": [-0.5, 0.5, -0.25, 0.25],
    "mdi:lights": ["sun", "square"],
    "mdi:file": "shadow",
    "mdi:buckets": 32,
}


def test_header_is_encoded_as_the_openexr_bindings_encode_it(tmp_path):
    """Every attribute type the writers use, byte for byte what the bindings store for the same
    value (the bindings' own write of the same header, chunks copied), and a typed
    deepImageState."""
    import OpenEXR

    from mdi_comp.deep import _probe

    counts = np.array([1, 0, 2, 1, 1, 3])
    z = np.linspace(1, 2, int(counts.sum())).astype(np.float32)
    ours, plain, theirs = (str(tmp_path / f"{n}.exr") for n in ("ours", "plain", "theirs"))
    write_deep_scanline(ours, 3, 2, counts, [("Z", "float", z)], attributes=_HEADER_VALUES,
                        state=3)
    write_deep_scanline(plain, 3, 2, counts, [("Z", "float", z)])
    f = OpenEXR.File(plain, header_only=True)
    f.header().update(_HEADER_VALUES)
    f.write(theirs)
    a, b = _probe(ours).attrs, _probe(theirs).attrs
    assert a.pop("deepImageState") == ("deepImageState", bytes([3]))
    assert a == b


@pytest.mark.parametrize("attributes, error", [
    ({"mdi:bad": {"a": 1}}, TypeError),
    ({"mdi:bad": np.zeros(5)}, TypeError),
    ({"mdi:bad": np.zeros(2, np.int32)}, TypeError),
    ({"compression": "none"}, ValueError),
    ({"dataWindow": [0.0, 1.0]}, ValueError),
])
def test_header_refuses_values_it_cannot_store(tmp_path, attributes, error):
    path = tmp_path / "d.exr"
    with pytest.raises(error, match="compression|dataWindow|mdi:bad"):
        write_deep_scanline(str(path), 1, 1, np.array([1]), [("Z", "float", np.ones(1))],
                            attributes=attributes)
    assert not path.exists()  # refused before anything is written


def test_header_refuses_an_int_past_32_bits(tmp_path):
    with pytest.raises(ValueError, match="mdi:seed"):
        write_deep_scanline(str(tmp_path / "d.exr"), 1, 1, np.array([1]),
                            [("Z", "float", np.ones(1))], attributes={"mdi:seed": 2**31})
