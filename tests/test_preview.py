"""Previews: the composite's arithmetic, the OCIO display pipeline, and the pyrender beauty
cross-checked against our own camera pass (skipped, with the reason, where EGL is absent)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scenes

from mdi_comp import preview
from mdi_comp.errors import MdiCompError
from mdi_comp.exr import read_flat
from mdi_comp.pipeline import RenderOptions, render_scene
from mdi_comp.scene import Camera

RES = (160, 96)
# The folder holding the imported package (installed or in-tree) and this tests folder.
REPO = os.path.dirname(os.path.dirname(os.path.abspath(preview.__file__)))
TESTS = os.path.dirname(os.path.abspath(__file__))


def _env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([REPO, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def gl():
    """Skip unless a pyrender OffscreenRenderer can be made. Probed in a subprocess first, so a
    GL driver that crashes outright skips these tests instead of killing the run."""
    probe = subprocess.run(
        [sys.executable, "-c", "from mdi_comp.preview import beauty_unavailable_reason as r\n"
                               "print('REASON', r() or 'OK')"],
        capture_output=True, text=True, env=_env(), cwd=REPO, timeout=120)
    lines = [ln for ln in probe.stdout.splitlines() if ln.startswith("REASON ")]
    if probe.returncode != 0 or not lines:
        tail = (probe.stderr.strip().splitlines() or ["no output"])[-1]
        pytest.skip(f"pyrender/EGL probe failed (exit {probe.returncode}): {tail}")
    if lines[-1] != "REASON OK":
        pytest.skip(f"no GL context for pyrender: {lines[-1][7:]}")
    reason = preview.beauty_unavailable_reason()
    if reason:
        pytest.skip(f"no GL context for pyrender: {reason}")


@pytest.fixture(scope="module")
def box_frame():
    scene = scenes.box_under_rect()
    return render_scene(scene, RenderOptions(resolution=RES, threads=2))


def _interior(frags, depth=None) -> np.ndarray:
    """Pixels fully covered by their nearest fragment, one pixel away from any that is not
    (silhouettes, depth edges), and hit by pyrender too."""
    m = (frags.nfrag >= 1) & (frags.coverage[..., 0] > 0.999)
    if depth is not None:
        m &= depth > 0
    d = frags.depth[..., 0]
    inner = m.copy()
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        nb = np.roll(np.roll(m, dy, 0), dx, 1)
        nd = np.roll(np.roll(d, dy, 0), dx, 1)
        inner &= nb & (np.abs(nd - d) <= 0.02 * d)
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
    return inner


# --------------------------------------------------------------------------------------------
# The composite's arithmetic


def halves(h=8, w=16, grey=0.5):
    """A uniform grey beauty, alpha 1, the right half fully shadowed."""
    rgb = np.full((h, w, 3), grey, np.float32)
    alpha = np.ones((h, w), np.float32)
    shadow = np.zeros((h, w), np.float32)
    shadow[:, w // 2:] = 1.0
    return rgb, alpha, shadow


def test_shadowed_half_clearly_darker():
    rgb, alpha, shadow = halves()
    out = preview.composite_preview(rgb, alpha, {"key": shadow}, {"key": (0.0, 0.0, 0.0)})
    lum = preview.luminance(out)
    lit, shadowed = lum[:, :8].mean(), lum[:, 8:].mean()
    assert lit == pytest.approx(preview.luminance(rgb[0, 0]), rel=1e-6)  # lit half untouched
    assert shadowed < 0.7 * lit
    # One light, default weight 1/(1 + AMBIENT): the shadow keeps the beauty's ambient.
    np.testing.assert_allclose(out[:, 8:], 0.5 * (1.0 - preview.default_weight(1)), rtol=1e-6)
    assert out.dtype == np.float32 and out.shape == rgb.shape


def test_shadow_colour_tints():
    rgb, alpha, shadow = halves()
    red = preview.composite_preview(rgb, alpha, {"key": shadow}, {"key": (1.0, 0.0, 0.0)},
                                    {"key": 1.0})
    np.testing.assert_allclose(red[:, 8:], np.broadcast_to([0.5, 0.0, 0.0], (8, 8, 3)), atol=1e-7)
    grey = preview.composite_preview(rgb, alpha, {"key": shadow}, {"key": (0.25, 0.5, 1.0)},
                                     {"key": 1.0})
    np.testing.assert_allclose(grey[0, -1], 0.5 * np.array([0.25, 0.5, 1.0]), rtol=1e-6)
    half = preview.composite_preview(rgb, alpha, {"key": 0.5 * shadow}, {"key": (0.0, 1, 0)},
                                     {"key": 1.0})
    np.testing.assert_allclose(half[0, -1], [0.25, 0.5, 0.25], rtol=1e-6)  # halfway there
    # A light without a colour entry shadows to black.
    black = preview.composite_preview(rgb, alpha, {"key": shadow}, None, {"key": 1.0})
    np.testing.assert_allclose(black[:, 8:], 0.0, atol=1e-7)


def test_alpha_zero_pixels_unchanged():
    rgb, alpha, shadow = halves()
    rgb[:2] = [0.1, 0.7, 0.3]  # a background with colour in it
    alpha[:2] = 0.0
    shadow[:2] = 0.8  # garbage where alpha is 0 must not matter
    out = preview.composite_preview(rgb, alpha, {"key": shadow}, {"key": (0, 0, 0)},
                                    {"key": 1.0})
    np.testing.assert_array_equal(out[:2], rgb[:2])
    assert np.all(out[2:, 8:] == 0.0)


def test_unpremultiply():
    h, w = 4, 4
    rgb = np.full((h, w, 3), 0.8, np.float32)
    shade = {"key": (0.0, 0.0, 0.0)}
    full = preview.composite_preview(rgb, np.ones((h, w), np.float32),
                                     {"key": np.full((h, w), 0.5, np.float32)}, shade, {"key": 1})
    # Half coverage, half shadowed: premultiplied 0.25 is s = 0.5 of the covered part.
    part = preview.composite_preview(rgb, np.full((h, w), 0.5, np.float32),
                                     {"key": np.full((h, w), 0.25, np.float32)}, shade,
                                     {"key": 1})
    np.testing.assert_allclose(full, 0.4, rtol=1e-6)
    np.testing.assert_allclose(part, full, rtol=1e-6)
    # s above 1 after the divide (a premultiplied value over alpha) is clipped, not amplified.
    over = preview.composite_preview(rgb, np.full((h, w), 0.5, np.float32),
                                     {"key": np.full((h, w), 0.75, np.float32)}, shade,
                                     {"key": 1})
    np.testing.assert_allclose(over, 0.0, atol=1e-7)


def test_weights_per_light_and_per_pixel():
    rgb, alpha, shadow = halves()
    both = {"a": shadow, "b": shadow}
    out = preview.composite_preview(rgb, alpha, both)
    w = preview.default_weight(2)
    assert w == pytest.approx(0.5 / (1.0 + preview.AMBIENT))
    np.testing.assert_allclose(out[0, -1], 0.5 * (1 - w) ** 2, rtol=1e-6)
    ramp = np.tile(np.linspace(0, 1, 16, dtype=np.float32), (8, 1))
    out = preview.composite_preview(rgb, alpha, {"a": np.ones_like(shadow)}, None, {"a": ramp})
    np.testing.assert_allclose(out[..., 0], 0.5 * (1 - ramp), rtol=1e-6, atol=1e-7)
    with pytest.raises(MdiCompError):
        preview.composite_preview(rgb, alpha, {"a": shadow[:, :4]})


def test_light_shares_match_the_beauty_model():
    """A distant light 60 degrees up: ground share = n.l / (AMBIENT + n.l), no GL needed."""
    scene = scenes.edge_over_plane()
    result = render_scene(scene, RenderOptions(resolution=(48, 48), threads=2))
    shares = preview.light_shares(scene, result.fragments)
    f = result.fragments
    ground = (f.nfrag == 1) & (np.abs(f.position[..., 0, 1]) < 1e-3) & (f.coverage[..., 0] > .999)
    assert ground.sum() > 100
    nl = np.sin(np.radians(60.0))
    np.testing.assert_allclose(shares["sun"][ground], nl / (preview.AMBIENT + nl), rtol=1e-4)
    assert np.all(shares["sun"][f.nfrag == 0] == 0)


# --------------------------------------------------------------------------------------------
# Colour


def test_ocio_config_and_scene_linear_name():
    OCIO = pytest.importorskip("PyOpenColorIO")
    cfg = OCIO.Config.CreateFromFile(preview.OCIO_CONFIG)
    assert preview.OCIO_CONFIG == "ocio://cg-config-v5.0.0_aces-v2.1_ocio-v2.6"
    assert preview.scene_linear_name() == cfg.getColorSpace(OCIO.ROLE_SCENE_LINEAR).getName()
    assert preview.scene_linear_name() == "ACEScg"
    display, view = preview.display_view()
    assert display == cfg.getDefaultDisplay() and view == cfg.getDefaultView(display)


def test_display_transform_of_mid_grey():
    OCIO = pytest.importorskip("PyOpenColorIO")
    ramp = np.array([[[0.0] * 3, [0.18] * 3, [0.5] * 3, [1.0] * 3, [16.0] * 3]], np.float32)
    out = preview.quantize(preview.to_display(ramp))[0, :, 1].astype(int)
    assert out[0] == 0 and np.all(np.diff(out) > 0)
    # The default view tone-maps (ACES 2.0 SDR: 0.18 -> ~89); a plain sRGB curve gives ~118.
    assert 75 <= out[1] <= 130
    cfg = preview.ocio_config()
    display = cfg.getDefaultDisplay()
    if "Un-tone-mapped" in list(cfg.getViews(display)):
        proc = cfg.getProcessor(OCIO.ROLE_SCENE_LINEAR, display, "Un-tone-mapped",
                                OCIO.TRANSFORM_DIR_FORWARD).getDefaultCPUProcessor()
        grey = np.full((1, 1, 3), 0.18, np.float32)
        proc.applyRGB(grey)
        assert abs(float(grey[0, 0, 1]) * 255 - 118) <= 2  # the display's sRGB encoding


def test_display_png_size_and_atomic(tmp_path):
    oiio = pytest.importorskip("OpenImageIO")
    rgb = np.zeros((24, 40, 3), np.float32)
    rgb[:, 20:] = 0.18
    path = tmp_path / "out" / "preview.png"
    img = preview.display_png(rgb, str(path))
    assert os.listdir(path.parent) == ["preview.png"]  # no temporary left beside it
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    assert (spec.width, spec.height, spec.nchannels) == (40, 24, 3)
    assert inp.format_name() == "png"
    back = inp.read_image(format=oiio.UINT8)
    inp.close()
    np.testing.assert_array_equal(back, img)
    assert back[0, 0, 0] == 0 and 75 <= back[0, -1, 0] <= 130


def test_png_write_failure_leaves_nothing(tmp_path, monkeypatch):
    oiio = pytest.importorskip("OpenImageIO")
    monkeypatch.setattr(oiio.ImageOutput, "create", staticmethod(lambda *a, **k: None))
    with pytest.raises(MdiCompError, match="PNG"):
        preview.display_png(np.zeros((4, 4, 3), np.float32), str(tmp_path / "x.png"))
    assert os.listdir(tmp_path) == []


def test_contact_sheet(tmp_path):
    imgs = [np.full((10, 12, 3), 40 * i, np.uint8) for i in range(4)]
    imgs.append(np.full((10, 12, 3), 0.5, np.float32))  # display-referred float
    preview.write_png(str(tmp_path / "f.png"), np.full((10, 12, 3), 250, np.uint8))
    imgs.append(str(tmp_path / "f.png"))  # a frame's preview on disk
    gap = 4
    sheet = preview.contact_sheet(imgs, str(tmp_path / "sheet.png"), columns=3)
    assert sheet.shape == (2 * 10 + 3 * gap, 3 * 12 + 4 * gap, 3)
    assert sheet[gap, gap + 12 + gap, 0] == 40  # second image, first row
    assert sheet[gap + 10 + gap, gap, 0] == 120  # fourth image starts the second row
    assert sheet[gap + 10 + gap, gap + 12 + gap, 0] == 128  # 0.5 -> 128
    assert sheet[-gap - 1, -gap - 1, 0] == 250
    back = preview.read_png(str(tmp_path / "sheet.png"))
    np.testing.assert_array_equal(back, sheet)
    big = [np.full((60, 80, 3), 200, np.uint8)] * 2
    labelled = preview.contact_sheet(big, str(tmp_path / "lab.png"), labels=["1001", "1002"])
    assert labelled.shape == (60 + 2 * gap, 2 * 80 + 3 * gap, 3)
    assert (labelled[gap:gap + 16, gap:gap + 30] != 200).any()  # the label drew something
    with pytest.raises(MdiCompError):
        preview.contact_sheet(big, str(tmp_path / "bad.png"), labels=["1001"])
    assert sorted(os.listdir(tmp_path)) == ["f.png", "lab.png", "sheet.png"]


# --------------------------------------------------------------------------------------------
# The pyrender beauty


def test_pyrender_depth_matches_camera_pass(gl, box_frame):
    """Two renderers, one projection: pyrender's z-buffer (24-bit, pixel centres: the beauty is
    single-sampled and supersampled 3x) against our camera pass's nearest fragment. Observed on
    Mesa llvmpipe: median 3e-5, max 6e-5 relative; pyrender's own 4x MSAA depth would be off by
    ~0.25 % (one sample, not the centre), which the median bound catches."""
    f = box_frame.fragments
    rgb, depth = preview.render_beauty(box_frame.scene, box_frame.view)
    assert rgb.shape == (RES[1], RES[0], 3) and rgb.dtype == np.float32
    assert depth.shape == (RES[1], RES[0]) and depth.dtype == np.float32
    m = _interior(f, depth)
    assert m.sum() > 0.5 * m.size
    ours = f.depth[..., 0][m]
    rel = np.abs(depth[m] - ours) / ours
    assert np.median(rel) < 1e-3, np.median(rel)
    assert np.percentile(rel, 99) < 5e-3, np.percentile(rel, 99)
    # Coverage agrees too: background where the camera pass saw nothing.
    assert np.all(depth[f.nfrag == 0] == 0)
    assert np.all(rgb[f.nfrag == 0] == 0)
    assert np.all(rgb[m] > 0)


def test_pyrender_depth_orthographic(gl):
    base = scenes.box_under_rect()
    cam = Camera("/ortho", scenes.look_at((0.0, 30.0, 26.0), (0.0, 0.0, 0.0)),
                 projection="orthographic", horizontal_aperture=400.0, vertical_aperture=240.0,
                 clipping_range=(0.5, 200.0))
    scene = scenes.make_scene(base.triangles, cam, base.lights)
    result = render_scene(scene, RenderOptions(resolution=(80, 48), threads=2))
    _, depth = preview.render_beauty(scene, result.view)
    m = _interior(result.fragments, depth)
    assert m.sum() > 0.5 * m.size
    ours = result.fragments.depth[..., 0][m]
    assert np.median(np.abs(depth[m] - ours) / ours) < 1e-3


def test_beauty_exr_header(gl, box_frame, tmp_path):
    path = tmp_path / "beauty.exr"
    rgb, _ = preview.render_beauty(box_frame.scene, box_frame.view, str(path))
    assert os.listdir(tmp_path) == ["beauty.exr"]
    channels, header = read_flat(str(path))
    name = preview.scene_linear_name()
    assert header["colorSpace"] == name
    # OpenImageIO reads its own attribute back as the colour interop ID of that space.
    assert header["oiio:ColorSpace"] in (name, header.get("colorInteropID", "lin_ap1_scene"))
    assert header["colorInteropID"] == "lin_ap1_scene"
    np.testing.assert_allclose(header["worldToCamera"], box_frame.view.exr_world_to_camera(),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(header["worldToNDC"], box_frame.view.exr_world_to_ndc(),
                               rtol=1e-5, atol=1e-5)
    assert set(channels) == {"R", "G", "B", "A"}
    np.testing.assert_array_equal(np.dstack([channels[c] for c in "RGB"]), rgb)
    f = box_frame.fragments
    np.testing.assert_allclose(channels["A"][_interior(f)], 1.0)
    assert np.all(channels["A"][f.nfrag == 0] == 0)


def test_composite_darkens_the_real_shadow(gl, box_frame, tmp_path):
    """The box's shadow on the ground: < 0.7x the lit ground's luminance nearby."""
    res = box_frame
    rgb, _ = preview.render_beauty(res.scene, res.view)
    comp = preview.composite_result(res, rgb)
    f = res.fragments
    m = _interior(f)
    p = f.position[..., 0, :]
    ground = m & (np.abs(p[..., 1]) < 1e-3) & (np.abs(p[..., 0]) < 10) & (np.abs(p[..., 2]) < 10)
    s = np.where(res.alpha > 0, res.lights[0].flat / np.maximum(res.alpha, 1e-6), 0)
    shadowed, lit = ground & (s > 0.95), ground & (s < 0.05)
    assert shadowed.sum() > 20 and lit.sum() > 100
    lum_c, lum_b = preview.luminance(comp), preview.luminance(rgb)
    assert np.median(lum_c[shadowed]) < 0.7 * np.median(lum_c[lit])
    assert np.median(lum_c[shadowed] / lum_b[shadowed]) < 0.2  # only the ambient is left
    np.testing.assert_allclose(comp[lit], rgb[lit], rtol=0.06)  # lit ground barely touched
    img = preview.display_png(comp, str(tmp_path / "preview.png"))
    assert img.shape == (RES[1], RES[0], 3)


def test_beauty_unavailable_in_subprocess(tmp_path):
    """An unusable PYOPENGL_PLATFORM: render_beauty raises BeautyUnavailable (no crash), and
    the frame's previews become one warning while the AOV is unaffected."""
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {TESTS!r})
        import scenes
        from mdi_comp import preview
        from mdi_comp.pipeline import RenderOptions, render_scene
        res = render_scene(scenes.box_under_rect(), RenderOptions(resolution=(32, 16)))
        try:
            preview.render_beauty(res.scene, res.view, {str(tmp_path / "b.exr")!r})
        except preview.BeautyUnavailable as exc:
            assert "\\n" not in str(exc)
            print("UNAVAILABLE", exc)
        paths, warnings = preview.write_frame_previews(res, {str(tmp_path / "b.exr")!r},
                                                       {str(tmp_path / "p.png")!r})
        assert paths == [] and len(warnings) == 1, (paths, warnings)
        assert preview.beauty_unavailable_reason()
        print("AOV", float(res.lights[0].flat.max()))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=_env(PYOPENGL_PLATFORM="no-such-platform"), cwd=str(tmp_path),
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "UNAVAILABLE" in proc.stdout and "no-such-platform" in proc.stdout
    aov = [ln for ln in proc.stdout.splitlines() if ln.startswith("AOV ")]
    assert aov and float(aov[0][4:]) > 0.5  # the box's shadow is in the AOV all the same
    assert os.listdir(tmp_path) == []


def test_cli_beauty_preview_and_contact_sheet(tmp_path):
    """--beauty, --preview and --contact-sheet from the command line; without GL, one warning
    and the AOV still written."""
    import usd_builders as ub

    from mdi_comp.cli.main import main

    stage = ub.plane_box_distant(tmp_path / "s.usda", resolution=(64, 48))
    args = [stage, "-o", str(tmp_path / "s.####.exr"), "--frames", "1,2", "--samples", "4",
            "--mdi-resolution", "64", "--beauty", str(tmp_path / "b.####.exr"), "--preview",
            str(tmp_path / "p.####.png"), "--contact-sheet", str(tmp_path / "sheet.png")]
    assert main(args) == 0
    assert (tmp_path / "s.0001.exr").exists() and (tmp_path / "s.0002.exr").exists()
    from mdi_comp.preview import beauty_unavailable_reason

    if beauty_unavailable_reason() is None:
        assert (tmp_path / "p.0001.png").exists() and (tmp_path / "sheet.png").exists()
        assert (tmp_path / "b.0002.exr").exists()


def test_contact_sheet_needs_preview(tmp_path):
    import usd_builders as ub

    from mdi_comp.cli.main import main

    stage = ub.plane_box_distant(tmp_path / "s.usda", resolution=(32, 24))
    assert main([stage, "-o", str(tmp_path / "o.exr"), "--contact-sheet",
                 str(tmp_path / "c.png")]) == 2
    assert not (tmp_path / "o.exr").exists()


def test_preview_shadowed_ground_is_clearly_darker(tmp_path):
    """The issue's acceptance on a stage: --beauty/--preview give a PNG of the requested size in
    which shadowed ground is below 0.7x the luminance of lit ground; the beauty names its
    colour space."""
    import usd_builders as ub

    from mdi_comp.cli.main import main
    from mdi_comp.exr import read_flat

    if preview.beauty_unavailable_reason():
        pytest.skip(preview.beauty_unavailable_reason())
    stage = ub.plane_box_distant(tmp_path / "s.usda", angle=1.0, resolution=(96, 64))
    out, beauty, png = tmp_path / "s.exr", tmp_path / "b.exr", tmp_path / "p.png"
    assert main([stage, "-o", str(out), "--beauty", str(beauty), "--preview", str(png),
                 "--samples", "16"]) == 0
    rgb = preview.read_png(str(png)).astype(np.float64) / 255.0
    assert rgb.shape[:2] == (64, 96)
    aov, _ = read_flat(str(out))
    header = read_flat(str(beauty))[1]
    assert header["colorSpace"] == preview.scene_linear_name()
    lum = rgb[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    # Ground pixels: covered, facing up (the beauty's flat ground), shadowed or fully lit.
    from mdi_comp.stage import read_scene

    scene = read_scene(stage)
    from mdi_comp.pipeline import RenderOptions, render_scene

    res = render_scene(scene, RenderOptions(resolution=(96, 64)))
    up = res.fragments.normal[..., 0, 1] > 0.99
    ground = up & (res.fragments.position[..., 0, 1] < 0.01)
    shadowed = ground & (aov["shadow.sun"] > 0.95)
    lit = ground & (aov["shadow.sun"] < 0.01)
    assert shadowed.sum() > 20 and lit.sum() > 20
    assert np.median(lum[shadowed]) < 0.7 * np.median(lum[lit])


def test_display_color_is_read_as_linear_rec709():
    """displayColor is linear Rec.709 (UsdColorSpaceAPI's fallback): pure Rec.709 red lands
    in ACEScg as the primaries' matrix has it, and neutrals stay neutral."""
    pytest.importorskip("PyOpenColorIO")
    out = preview.display_color_to_scene_linear(np.array([[1, 0, 0], [0.5, 0.5, 0.5]]))
    np.testing.assert_allclose(out[0], [0.6131, 0.0702, 0.0206], atol=2e-4)
    np.testing.assert_allclose(out[1], [0.5, 0.5, 0.5], atol=1e-5)
