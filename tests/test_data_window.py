"""UsdRender's dataWindowNDC (and --data-window-ndc): crops and overscan of a frame.

A crop renders the pixels whose centres the window holds, writes every file with OpenEXR's data
window inside the frame's display window (and the frame's camera matrices), and gives each
pixel the whole frame's value bit for bit: its MDIs are the frame's and its pixels draw the
frame's random numbers, so crops of a frame put together are the frame.
"""

from __future__ import annotations

import numpy as np
import pytest
import usd_builders as ub

from mdi_comp.camera import data_window
from mdi_comp.cli.main import main
from mdi_comp.errors import MdiCompError
from mdi_comp.exr import read_flat

RES = (64, 48)
FAST = ["--mdi-resolution", "256", "--samples", "16", "--threads", "2"]


def shot(path, window=None, product_window=None) -> str:
    """A box over a ground under a rect light, its RenderSettings at RES with ``window``."""
    stage = ub.new_stage()
    ub.add_ground(stage, "/World/ground", size=40.0, color=(0.5, 0.5, 0.5))
    ub.add_box(stage, "/World/box", center=(0.0, 1.0, 0.0), size=1.0, color=(0.8, 0.2, 0.2))
    ub.add_camera(stage, "/World/camera", (0.0, 6.0, 8.0), (0.0, 0.0, 0.0))
    ub.add_rect_light(stage, "/World/rect", (0.5, 4.0, 0.3), 1.5, 1.0)
    product = None if product_window is None else {"data_window_ndc": product_window}
    ub.add_render_settings(stage, "/World/camera", RES, data_window_ndc=window, product=product)
    return ub.save(stage, path)


def render(stage, out_dir, *extra) -> dict:
    """Run ``mdi-comp STAGE`` writing the flat AOV, camera deep and deep AOV into ``out_dir``."""
    out_dir.mkdir(exist_ok=True)
    paths = {k: str(out_dir / f"{k}.exr") for k in ("aov", "deep", "deep_aov")}
    rc = main([str(stage), "-o", paths["aov"], "--write-deep", paths["deep"], "--deep-output",
               paths["deep_aov"], *FAST, *extra])
    assert rc == 0
    return paths


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("whole")
    return render(shot(tmp / "shot.usda"), tmp / "out")


def windows_of(path):
    import OpenImageIO as oiio

    spec = oiio.ImageBuf(path).spec()
    return ((spec.x, spec.y), (spec.x + spec.width - 1, spec.y + spec.height - 1)), \
        ((spec.full_x, spec.full_y), (spec.full_x + spec.full_width - 1,
                                      spec.full_y + spec.full_height - 1)), spec


def test_data_window_holds_the_pixels_whose_centres_it_holds():
    assert data_window(64, 48, (0, 0, 1, 1)) == ((0, 0), (63, 47))
    assert data_window(64, 48, (0, 0, 0.5, 1)) == ((0, 0), (31, 47))
    # NDC (0, 0) is the bottom-left corner: the upper half is rows 0 to 23.
    assert data_window(64, 48, (0, 0.5, 1, 1)) == ((0, 0), (63, 23))
    assert data_window(64, 48, (0, 0, 1, 0.25)) == ((0, 36), (63, 47))
    assert data_window(64, 48, (-0.25, -0.125, 1.25, 1.0)) == ((-16, 0), (79, 53))
    # A centre on the left or bottom edge is in, on the right or top edge out.
    assert data_window(4, 4, (0.125, 0.125, 0.375, 0.375)) == ((0, 3), (0, 3))
    with pytest.raises(MdiCompError, match="holds no pixel centre"):
        data_window(64, 48, (0.1, 0.0, 0.1001, 1.0))


@pytest.mark.parametrize("size", [7, 64, 101, 1920])
def test_windows_sharing_an_edge_split_the_frame(size, rng):
    """Crops cut at any NDC lose no pixel and repeat none, across both axes."""
    for _ in range(50):
        cuts = np.sort(rng.uniform(0.0, 1.0, 3))
        edges = [0.0, *cuts, 1.0]
        cols, rows = [], []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            try:
                (x0, _), (x1, _) = data_window(size, 1, (a, 0.0, b, 1.0))
                cols += range(x0, x1 + 1)
            except MdiCompError:  # a sliver between two centres
                pass
            try:
                (_, y0), (_, y1) = data_window(1, size, (0.0, a, 1.0, b))
                rows += range(y0, y1 + 1)
            except MdiCompError:
                pass
        assert sorted(cols) == list(range(size)) and sorted(rows) == list(range(size))


def test_the_stage_data_window_is_read_and_checked(tmp_path):
    from pxr import Usd

    from mdi_comp.stage import read_render_settings

    rs = read_render_settings(Usd.Stage.Open(shot(tmp_path / "a.usda", (0.25, 0.0, 0.75, 0.5))))
    assert rs["dataWindowNDC"] == (0.25, 0.0, 0.75, 0.5)
    assert rs["dataWindowNDC:where"].endswith("a.usda: /Render/Settings: dataWindowNDC")
    # The product's overrides the settings'.
    rs = read_render_settings(Usd.Stage.Open(shot(tmp_path / "b.usda", (0.25, 0.0, 0.75, 0.5),
                                                  (0.0, 0.0, 0.5, 1.0))))
    assert rs["dataWindowNDC"] == (0.0, 0.0, 0.5, 1.0)
    for name, window, why in [("nan", (0.0, float("nan"), 1.0, 1.0), "four finite numbers"),
                              ("flat", (0.5, 0.0, 0.5, 1.0), "xmin < xmax"),
                              ("upside", (0.0, 0.75, 1.0, 0.25), "ymin < ymax")]:
        path = shot(tmp_path / f"{name}.usda", window)
        with pytest.raises(MdiCompError) as exc:
            read_render_settings(Usd.Stage.Open(path))
        msg = str(exc.value)
        assert f"{name}.usda: /Render/Settings: dataWindowNDC" in msg and why in msg, msg
        assert "\n" not in msg


def test_a_crop_is_the_frames_pixels_in_the_frames_place(tmp_path, whole):
    """The stage's crop: every file's data window is the crop inside the frame's display
    window, with the frame's camera matrices, and its pixels are the frame's, bit for bit."""
    import OpenImageIO as oiio

    paths = render(shot(tmp_path / "crop.usda", (0.25, 0.1, 0.8, 0.6)), tmp_path / "out")
    (x0, y0), (x1, y1) = box = data_window(*RES, (0.25, 0.1, 0.8, 0.6))
    full_ch, full_header = read_flat(whole["aov"])
    crop_ch, crop_header = read_flat(paths["aov"])
    for key in ("aov", "deep", "deep_aov"):
        data, display, spec = windows_of(paths[key])
        assert data == box and display == ((0, 0), (RES[0] - 1, RES[1] - 1)), key
        _, _, full_spec = windows_of(whole[key])
        for attr in ("worldToNDC", "worldToCamera", "screenWindowCenter", "screenWindowWidth"):
            assert spec.getattribute(attr) == full_spec.getattribute(attr), (key, attr)
    assert set(crop_ch) == set(full_ch) == {"A", "shadow.rect"}
    for name, values in crop_ch.items():
        assert values.shape == (y1 - y0 + 1, x1 - x0 + 1)
        assert values.tobytes() == full_ch[name][y0:y1 + 1, x0:x1 + 1].tobytes(), name
    assert crop_ch["shadow.rect"].max() > 0.5  # the box's shadow is in the crop
    # The deep AOV flattens onto the flat one, in the frame's place.
    flat = oiio.ImageBufAlgo.flatten(oiio.ImageBuf(paths["deep_aov"]))
    assert (flat.roi.xbegin, flat.roi.ybegin) == (x0, y0)


def test_crops_put_together_are_the_frame(tmp_path, whole):
    """Four crops of --data-window-ndc (which overrides the stage's window) tile the frame."""
    stage = shot(tmp_path / "shot.usda", (0.0, 0.0, 0.1, 0.1))
    full, _ = read_flat(whole["aov"])
    assembled = {name: np.full(RES[::-1], np.nan, np.float32) for name in full}
    for i, ndc in enumerate([(0, 0, 0.4, 0.7), (0.4, 0, 1, 0.7), (0, 0.7, 0.4, 1),
                             (0.4, 0.7, 1, 1)]):
        paths = render(stage, tmp_path / f"q{i}", "--data-window-ndc", *map(str, ndc))
        (x0, y0), (x1, y1) = windows_of(paths["aov"])[0]
        assert ((x0, y0), (x1, y1)) == data_window(*RES, ndc)
        for name, values in read_flat(paths["aov"])[0].items():
            assert np.isnan(assembled[name][y0:y1 + 1, x0:x1 + 1]).all()  # no pixel twice
            assembled[name][y0:y1 + 1, x0:x1 + 1] = values
    for name in full:
        assert assembled[name].tobytes() == full[name].tobytes(), name


def test_an_overscan_holds_the_frame_and_more(tmp_path, whole):
    paths = render(shot(tmp_path / "over.usda", (-0.125, -0.25, 1.125, 1.25)), tmp_path / "out")
    data, display, _ = windows_of(paths["aov"])
    assert data == ((-8, -12), (71, 59)) and display == ((0, 0), (63, 47))
    full, _ = read_flat(whole["aov"])
    over, _ = read_flat(paths["aov"])
    inner = {k: v[12:12 + RES[1], 8:8 + RES[0]] for k, v in over.items()}
    assert inner["A"].tobytes() == full["A"].tobytes()
    # The ground beyond the frame is farther from the light: the buckets end there, not at the
    # frame's farthest receiver, so the frame's pixels are its own up to the buckets' rounding.
    diff = np.abs(inner["shadow.rect"] - full["shadow.rect"])
    assert diff.mean() < 0.005  # here: 1.3 % of the pixels differ, by 0.0017 on average
    assert over["A"][-12:].min() > 0.99  # the ground goes on below the frame's bottom edge


def test_bad_windows_are_one_line_and_write_nothing(tmp_path, capsys):
    stage = shot(tmp_path / "shot.usda")
    out = tmp_path / "out"
    cases = [(["--data-window-ndc", "nan", "0", "1", "1"], "--data-window-ndc nan 0 1 1"),
             (["--data-window-ndc", "0.5", "0", "0.5", "1"], "XMIN < XMAX"),
             (["--data-window-ndc", "0.5", "0", "0.5001", "1"], "holds no pixel centre"),
             (["--data-window-ndc", "-2000", "-2000", "2000", "2000"], "--data-window-ndc")]
    for args, text in cases:
        rc = main([str(stage), "-o", str(out / "a.exr"), *FAST, *args])
        err = capsys.readouterr().err.strip()
        assert rc != 0 and text in err and "\n" not in err, err
        assert not out.exists() or not any(out.iterdir())
    stage = shot(tmp_path / "sliver.usda", (0.5, 0.0, 0.5001, 1.0))
    rc = main([str(stage), "-o", str(out / "a.exr"), *FAST])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and "sliver.usda: /Render/Settings: dataWindowNDC" in err, err
    assert "holds no pixel centre" in err and not out.exists()


def test_adjust_pixel_aspect_ratio_writes_the_pixels_it_makes(tmp_path):
    """aspectRatioConformPolicy adjustPixelAspectRatio keeps the 36 x 24 aperture over a square
    image: its pixels are 1.5 times as wide as tall, and every camera image says so."""
    stage = ub.new_stage()
    ub.add_ground(stage, "/World/ground", size=10.0)
    ub.add_camera(stage, "/World/camera", (0.0, 6.0, 8.0), (0.0, 0.0, 0.0))
    ub.add_rect_light(stage, "/World/rect", (0.5, 4.0, 0.3), 1.5, 1.0)
    ub.add_render_settings(stage, "/World/camera", (32, 32), pixel_aspect_ratio=1.0,
                           conform_policy="adjustPixelAspectRatio")
    paths = render(ub.save(stage, tmp_path / "par.usda"), tmp_path / "out")
    for key in ("aov", "deep", "deep_aov"):
        assert windows_of(paths[key])[2].getattribute("PixelAspectRatio") == pytest.approx(1.5)


def test_a_denoised_flat_aov_says_so(tmp_path):
    """--denoise filters the flat AOV alone: its header says so, the deep AOV's does not."""
    paths = render(shot(tmp_path / "s.usda"), tmp_path / "out", "--denoise")
    assert read_flat(paths["aov"])[1]["mdi:denoised"] == 1
    assert windows_of(paths["deep_aov"])[2].getattribute("mdi:denoised") is None
