"""Deep EXR files (``mdi_comp.deep``): MDI and camera round trips, OpenImageIO's deep tools on our
files, another renderer's conventions, and the refusals."""

from __future__ import annotations

import dataclasses
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import OpenEXR
import pytest
import scenes

from mdi_comp import deep
from mdi_comp.camera import make_view
from mdi_comp.errors import MdiCompError
from mdi_comp.fragments import Fragments
from mdi_comp.lights import light_model
from mdi_comp.mdi import build_mdi, fit_view, steep_flags, view_depths
from mdi_comp.metrics import interior_pixels
from mdi_comp.node import NodeSettings, shadow_aov
from mdi_comp.pipeline import RenderOptions, render_scene
from mdi_comp.scene import Camera

RES = (96, 64)


def oiiotool() -> str:
    exe = shutil.which("oiiotool") or os.path.join(os.path.dirname(sys.executable), "oiiotool")
    if not os.path.exists(exe):
        pytest.skip("oiiotool not installed")
    return exe


def run_oiiotool(*args) -> str:
    proc = subprocess.run([oiiotool(), *map(str, args)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def fence():
    return render_scene(scenes.fence_under_rect(),
                        RenderOptions(resolution=RES, mdi_resolution=256, threads=2))


@pytest.fixture(scope="module")
def foliage():
    return render_scene(scenes.foliage(leaves=600),
                        RenderOptions(resolution=RES, mdi_resolution=256, threads=2))


def plane_fragments(view, depth: float, coverage: float, color=(0.2, 0.4, 0.6)) -> Fragments:
    """One fragment per pixel on the plane at ``depth`` along the view axis."""
    h, w = view.height, view.width
    py, px = np.mgrid[0:h, 0:w]
    pos = deep.pixel_points(view, px.ravel(), py.ravel(), np.full(h * w, depth))
    back = np.asarray(view.camera_to_world)[2, :3]
    return Fragments(
        position=pos.reshape(h, w, 1, 3).astype(np.float32),
        normal=np.broadcast_to(back, (h, w, 1, 3)).astype(np.float32),
        depth=np.full((h, w, 1), depth, np.float32),
        coverage=np.full((h, w, 1), coverage, np.float32),
        color=np.broadcast_to(np.asarray(color, np.float32), (h, w, 1, 3)).copy(),
        prim=np.zeros((h, w, 1), np.int32), nfrag=np.ones((h, w), np.int32))


# ----------------------------------------------------------------------------------- MDI files


def assert_same_mdi(a, b):
    """Equal arrays; slopes equal as the file keeps them (steep or not: +inf or 0)."""
    for name in ("offset", "count", "mask", "depth", "slope", "steep"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if name == "slope":
            x, y = steep_flags(x, a.bucket_size), steep_flags(y, b.bucket_size)
            assert set(np.unique(getattr(b, name))) <= {0.0, np.inf}
        assert np.array_equal(x, y), name
    assert a.view.tobytes() == b.view.tobytes()
    assert (a.nbuckets, a.bucket_base, a.bucket_size) == (b.nbuckets, b.bucket_base,
                                                           b.bucket_size)


@pytest.mark.parametrize("size", [0.125, 1.0 / 3.0, 1.80731026552631, 7.0, 1e-3])
def test_steep_flags_are_the_steep_masks_double_test(size):
    """steep_flags compares float32 slopes with one float32 limit: the same answers as the C
    test (slope as a double times 1 / D, above STEEP_SLOPE, NaN steep), at the limit too."""
    from mdi_comp.mdi import STEEP_SLOPE

    rng = np.random.default_rng(3)
    lim = np.float32(STEEP_SLOPE * size)
    near = np.array([lim, np.nan, np.inf, 0.0, -1.0], np.float32)
    with np.errstate(over="ignore"):  # the floats around the limit (inf's neighbour: inf)
        for _ in range(3):
            near = np.concatenate([near, np.nextafter(near, np.float32(np.inf)),
                                   np.nextafter(near, np.float32(-np.inf))])
    s = np.concatenate([(rng.random(100_000) * 4 * STEEP_SLOPE * size).astype(np.float32), near])
    truth = ~(s.astype(np.float64) * (1.0 / size) <= STEEP_SLOPE)
    assert np.array_equal(steep_flags(s, size), truth)
    assert truth.any() and not truth.all()


@pytest.mark.parametrize("which", ["fence", "foliage"])
def test_mdi_round_trip(which, request, tmp_path):
    result = request.getfixturevalue(which)
    lr = result.lights[0]
    path = tmp_path / "light.exr"
    deep.write_mdi_exr(str(path), lr.mdi, lr.model, {"mdi:frame": 1001.0, "mdi:stage": "s.usda"})
    mdi, info = deep.read_mdi_exr(str(path))
    assert_same_mdi(lr.mdi, mdi)
    model = info["model"]
    for f in ("perspective", "spherical", "planar", "half_x", "half_y", "tan_half_angle"):
        assert getattr(model, f) == getattr(lr.model, f), f
    assert np.array_equal(model.frame, lr.model.frame)
    assert np.array_equal(model.origin, lr.model.origin)
    assert model.default_filter == lr.model.default_filter
    assert info["name"] == lr.light.name and info["path"] == lr.light.path
    assert info["attributes"]["mdi:frame"] == 1001.0
    assert info["attributes"]["mdi:projection"] == ("perspective" if which == "fence"
                                                    else "parallel")


def test_mdi_masks_follow_the_stored_depths_and_edited_ones_survive(fence, tmp_path):
    """The rasteriser's bitmasks are those of the depths as stored (a reader rebuilds them);
    masks that depths alone cannot give (set by hand, 64 buckets) are stored per sample and
    come back identical."""
    sc = scenes.fence_under_rect()
    model = light_model(sc.lights[0], 0.5 * (sc.bounds[0] + sc.bounds[1]))
    view = fit_view(model, sc.triangles, 128)
    frags = fence.fragments
    mdi = build_mdi(sc.triangles, view, 64, 2,
                    receiver_depths=view_depths(view, frags.position[frags.valid]))
    assert np.array_equal(mdi.mask, deep.bucket_masks(mdi.depth, mdi.count, 64,
                                                      mdi.bucket_base, mdi.bucket_size))
    mask = mdi.mask.copy()
    mask[mdi.count > 0] |= np.uint64(1) << np.uint64(40)  # a bit the depths do not give
    edited = dataclasses.replace(mdi, mask=mask)
    deep.write_mdi_exr(str(tmp_path / "l.exr"), edited, model)
    back, _ = deep.read_mdi_exr(str(tmp_path / "l.exr"))
    assert_same_mdi(edited, back)


def test_mdi_without_slopes_counts_every_surface_steep(foliage, tmp_path):
    """An MDI deep EXR without ``mdi.steep`` (another writer's) reads back without steep masks,
    and the node then tests every surface along every run: the same shadow as an MDI rendered
    without slopes, and not the same as with them (the foliage's sun is wide enough for runs of
    two pixels somewhere)."""
    lr = foliage.lights[0]
    assert lr.mdi.slope is not None and lr.mdi.steep is not None
    assert lr.mdi.slope.shape == lr.mdi.depth.shape and lr.mdi.steep.dtype == lr.mdi.mask.dtype
    assert not (lr.mdi.steep & ~lr.mdi.mask).any()  # a subset of the bitmasks
    bare = dataclasses.replace(lr.mdi, slope=None, steep=None)
    deep.write_mdi_exr(str(tmp_path / "bare.exr"), bare, lr.model)
    back, _ = deep.read_mdi_exr(str(tmp_path / "bare.exr"))
    assert_same_mdi(bare, back)
    view = foliage.view
    settings = NodeSettings(samples=36)
    flat_bare, _ = shadow_aov(back, lr.model, foliage.fragments, view, settings, 2)
    slopeless = dataclasses.replace(foliage.lights[0].mdi, steep=None)
    flat_none, _ = shadow_aov(slopeless, lr.model, foliage.fragments, view, settings, 2)
    flat_steep, _ = shadow_aov(lr.mdi, lr.model, foliage.fragments, view, settings, 2)
    assert flat_bare.tobytes() == flat_none.tobytes()
    assert flat_bare.tobytes() != flat_steep.tobytes()


def test_mdi_settings_travel(fence, tmp_path):
    lr = fence.lights[0]
    light = dataclasses.replace(lr.light, settings={"samples": 16, "filter": "disk",
                                                    "biasMin": 0.0125, "enable": True})
    model = dataclasses.replace(lr.model, light=light)
    deep.write_mdi_exr(str(tmp_path / "l.exr"), lr.mdi, model)
    _, info = deep.read_mdi_exr(str(tmp_path / "l.exr"))
    assert info["settings"] == {"samples": 16, "filter": "disk", "biasMin": 0.0125, "enable": 1}


def test_an_mdi_keeps_its_lights_channel_name(fence, tmp_path):
    """Lights that share a prim name render as lamp0_lamp, lamp1_lamp: their MDIs give
    ``mdi-comp shadow`` the same channels."""
    lr = fence.lights[0]
    light = dataclasses.replace(lr.light, path="/World/lamp1/lamp", name="lamp1_lamp")
    deep.write_mdi_exr(str(tmp_path / "l.exr"), lr.mdi, dataclasses.replace(lr.model, light=light))
    _, info = deep.read_mdi_exr(str(tmp_path / "l.exr"))
    assert (info["name"], info["path"]) == ("lamp1_lamp", "/World/lamp1/lamp")


def test_mdi_header_is_a_camera(fence, tmp_path):
    """worldToNDC maps the MDI window to [0, 1]^2 from the top-left, as OpenEXR wants."""
    lr = fence.lights[0]
    path = tmp_path / "l.exr"
    deep.write_mdi_exr(str(path), lr.mdi, lr.model)
    info = run_oiiotool("--info", "-v", path)
    for text in ("deep", "worldToCamera", "worldToNDC", "mdi:bucketBase", 'mdi:depth: "euclidean"'):
        assert text in info
    # Tidy (sorted, no two samples at one depth) unless some pixel holds a depth twice: point
    # samples at one depth are not in OpenEXR's strict SORTED order, so then messy.
    pix = np.repeat(np.arange(lr.mdi.count.size), lr.mdi.count.ravel())
    d = lr.mdi.depth
    twice = np.any((d[1:] == d[:-1]) & (pix[1:] == pix[:-1]))
    assert f'deepImageState: "{"messy" if twice else "tidy"}"' in info
    # The light's projection as OpenEXR's camera: the screen window is the MDI's window.
    lv = deep._light_view(lr.mdi)
    left, right, _, _ = lv.window
    width = float(info.split("screenWindowWidth:")[1].split()[0])
    assert width == pytest.approx(right - left, rel=1e-5) and width != 1.0  # printed to 6 digits
    v = lr.mdi.view
    w2v = np.asarray(v["world_to_view"]).reshape(4, 4)
    c2w = np.linalg.inv(w2v)
    # A point on the ray through pixel (i, j)'s centre, 10 units out.
    i, j = 37, 201
    sx = v["x_left"] + (i + 0.5) * v["pixel_x"]
    sy = v["y_top"] - (j + 0.5) * v["pixel_y"]
    p = (np.array([sx, sy, -1.0, 0.0]) * 10 + [0, 0, 0, 1]) @ c2w
    lv = deep._light_view(lr.mdi)
    ndc = p @ lv.exr_world_to_ndc()
    assert np.allclose(ndc[:2] / ndc[3], [(i + 0.5) / v["width"], (j + 0.5) / v["height"]])


# ---------------------------------------------------------------------------- camera deep files


@pytest.mark.parametrize("which", ["fence", "foliage"])
def test_camera_round_trip(which, request, tmp_path):
    result = request.getfixturevalue(which)
    fr, view = result.fragments, result.view
    path = tmp_path / "cam.exr"
    deep.write_camera_deep(str(path), fr, view, {"mdi:frame": 3.0})
    back, v2 = deep.read_camera_deep(str(path))
    assert v2 == dataclasses.replace(view, camera_to_world=v2.camera_to_world,
                                     world_to_camera=v2.world_to_camera)
    assert np.array_equal(v2.camera_to_world, view.camera_to_world)
    assert back.depth.shape == fr.depth.shape
    assert np.array_equal(back.nfrag, fr.nfrag)
    valid = fr.valid
    assert np.array_equal(back.valid, valid)
    scale = np.abs(fr.position[valid]).max()
    assert np.abs(back.position[valid] - fr.position[valid]).max() <= 1e-4 * scale
    assert np.abs(back.coverage - fr.coverage).max() < 1e-6
    assert np.abs(back.color[valid] - fr.color[valid]).max() < 1e-6
    assert np.abs(back.normal[valid] - fr.normal[valid]).max() < 1e-5
    assert np.array_equal(back.depth, fr.depth)
    assert np.abs(back.alpha - fr.alpha).max() < 1e-6


def test_coverage_alpha_over_gives_coverage():
    c = np.array([[0.25, 0.5, 0.25], [0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.125, 0.0625, 0.0]],
                 np.float32)
    counts = (c > 0).sum(axis=1)
    a = deep.coverage_to_alpha(c[c > 0], counts)
    assert np.all((a >= 0) & (a <= 1))
    assert a[0] == 0.25 and a[1] == np.float32(0.5 / 0.75) and a[2] == 1.0  # c / (1 - before)
    vis = deep._visible(a, counts)
    assert np.allclose(vis, c[c > 0], atol=1e-7)


def test_view_from_matrices(fence):
    view = fence.view
    dw = ((0, 0), (view.width - 1, view.height - 1))
    back = deep.view_from_matrices(view.exr_world_to_camera().astype(np.float32),
                                   view.exr_world_to_ndc().astype(np.float32), dw, dw)
    assert not back.orthographic and (back.width, back.height) == (view.width, view.height)
    assert np.allclose(back.window, view.window, atol=1e-5)
    assert np.allclose(back.camera_to_world, view.camera_to_world, atol=1e-5)
    assert back.near == pytest.approx(view.near, rel=1e-3)
    # A crop: the data window is the lower-right quarter of the display window.
    crop = ((view.width // 2, view.height // 2), (view.width - 1, view.height - 1))
    part = deep.view_from_matrices(view.exr_world_to_camera(), view.exr_world_to_ndc(), crop, dw)
    left, right, bottom, top = view.window
    assert np.allclose(part.window, (0.5 * (left + right), right, bottom, 0.5 * (bottom + top)),
                       atol=1e-6)


def test_view_from_matrices_orthographic():
    cam = Camera("/ortho", scenes.look_at((0, 20, 5), (0, 0, 0)), projection="orthographic",
                 horizontal_aperture=200.0, vertical_aperture=100.0, clipping_range=(1.0, 50.0))
    view = make_view(cam, 80, 40)
    dw = ((0, 0), (79, 39))
    back = deep.view_from_matrices(view.exr_world_to_camera(), view.exr_world_to_ndc(), dw, dw)
    assert back.orthographic
    assert np.allclose(back.window, view.window, atol=1e-9)
    assert (back.near, back.far) == pytest.approx((1.0, 50.0))


# ------------------------------------------------------------------ OpenImageIO's deep tools


def test_deep_aov_with_oiiotool(foliage, tmp_path):
    """oiiotool sees a deep file with the camera; its flatten is our flat AOV."""
    lr = foliage.lights[0]
    path = tmp_path / "deep_shadow.exr"
    deep.write_deep_aov(str(path), foliage.fragments, foliage.view,
                        {lr.light.name: lr.per_fragment})
    info = run_oiiotool("--info", "-v", path)
    assert "deep" in info and "worldToCamera" in info and "worldToNDC" in info
    assert f"shadow.{lr.light.name}" in info
    run_oiiotool(path, "--flatten", "-o", tmp_path / "flat.exr")
    flat, _ = deep.read_flat_exr(str(tmp_path / "flat.exr"))
    interior = interior_pixels(foliage.alpha, np.ones(foliage.alpha.shape, bool))
    diff = np.abs(flat[f"shadow.{lr.light.name}"] - lr.flat)
    assert diff[interior].mean() < 0.01
    assert diff.max() < 1e-5  # A is written so that over shows each fragment's coverage
    assert np.abs(flat["A"] - foliage.alpha).max() < 1e-5
    # Several fragments in some pixels: alpha = coverage would have flattened differently.
    assert (foliage.fragments.nfrag > 1).any()


def test_deepmerge_with_a_veil(fence, tmp_path):
    """A half-covering plane in front of everything, merged in: flat = 0.5 veil + 0.5 scene."""
    view = fence.view
    cam, veil = tmp_path / "cam.exr", tmp_path / "veil.exr"
    deep.write_camera_deep(str(cam), fence.fragments, view)
    near = float(fence.fragments.depth[fence.fragments.valid].min()) * 0.5
    deep.write_camera_deep(str(veil), plane_fragments(view, near, 0.5, (1.0, 0.0, 0.0)), view)
    run_oiiotool(cam, veil, "--deepmerge", "-o", tmp_path / "merged.exr")
    merged, _ = deep.read_camera_deep(str(tmp_path / "merged.exr"))
    assert np.array_equal(merged.nfrag, fence.fragments.nfrag + 1)
    run_oiiotool(tmp_path / "merged.exr", "--flatten", "-o", tmp_path / "flat.exr")
    flat, _ = deep.read_flat_exr(str(tmp_path / "flat.exr"))
    fr = fence.fragments
    red = (fr.color[..., 0] * fr.coverage).sum(axis=2)
    assert np.allclose(flat["A"], 0.5 + 0.5 * fence.alpha, atol=1e-5)
    assert np.allclose(flat["R"], 0.5 + 0.5 * red, atol=1e-5)


def test_deepholdout(fence, tmp_path):
    """OIIO keeps the samples up to the holdout's opaque frontier: by itself, all of them; by an
    opaque plane in front, none (zero alpha); by a plane mid-depth, those in front of it."""
    view, fr = fence.view, fence.fragments
    cam = tmp_path / "cam.exr"
    deep.write_camera_deep(str(cam), fr, view)
    run_oiiotool(cam, cam, "--deepholdout", "-o", tmp_path / "self.exr")
    kept, _ = deep.read_camera_deep(str(tmp_path / "self.exr"))
    assert np.array_equal(kept.nfrag, fr.nfrag)
    depths = fr.depth[fr.valid]
    for name, z in (("front", 0.5 * depths.min()), ("mid", float(np.median(depths)))):
        wall = tmp_path / f"{name}.exr"
        deep.write_camera_deep(str(wall), plane_fragments(view, z, 1.0), view)
        run_oiiotool(cam, wall, "--deepholdout", "-o", tmp_path / f"held_{name}.exr")
        run_oiiotool(tmp_path / f"held_{name}.exr", "--flatten", "-o", tmp_path / "f.exr")
        flat, _ = deep.read_flat_exr(str(tmp_path / "f.exr"))
        front = (fr.depth <= np.float32(z)) & fr.valid
        assert np.allclose(flat["A"], (fr.coverage * front).sum(axis=2), atol=1e-5), name
    assert np.count_nonzero(flat["A"]) > 0


# ------------------------------------------------------------------ another renderer's file


def write_foreign(path, fr, view, reverse=True, state=0):
    """A deep EXR in a renderer's usual shape: half R, G, B, A and float Z, no ZBack, no normals,
    samples in reverse depth order, a typed deepImageState (MESSY)."""
    h, w = fr.nfrag.shape
    z = np.full((h, w), None, object)
    rgba = np.full((h, w), None, object)
    alpha = np.zeros(fr.coverage.shape, np.float32)  # the fixture's slots: nearest first
    alpha[fr.valid] = deep.coverage_to_alpha(fr.coverage[fr.valid], fr.nfrag.reshape(-1))
    for y in range(h):
        for x in range(w):
            n = fr.nfrag[y, x]
            if n == 0:
                continue
            order = slice(None, None, -1) if reverse else slice(None)
            a = alpha[y, x, :n]
            z[y, x] = fr.depth[y, x, :n][order].astype(np.float32)
            rgba[y, x] = np.concatenate([fr.color[y, x, :n] * a[:, None], a[:, None]],
                                        axis=1)[order].astype(np.float16)
    header = {"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION,
              "worldToCamera": view.exr_world_to_camera().astype(np.float32),
              "worldToNDC": view.exr_world_to_ndc().astype(np.float32),
              "deepImageState": OpenEXR.OpaqueAttribute(bytes([state]), "deepImageState")}
    OpenEXR.File(header, {"Z": z, "RGBA": rgba}).write(str(path))


def test_another_renderers_deep_file(fence, tmp_path):
    fr, view = fence.fragments, fence.view
    path = tmp_path / "renderer.exr"
    write_foreign(path, fr, view)
    back, v2 = deep.read_camera_deep(str(path))
    assert np.allclose(v2.window, view.window, atol=1e-5)
    assert np.allclose(v2.camera_to_world, view.camera_to_world, atol=1e-5)
    assert np.array_equal(back.nfrag, fr.nfrag)
    valid = fr.valid
    assert np.array_equal(back.depth[valid], fr.depth[valid])  # sorted back, nearest first
    assert np.abs(back.coverage - fr.coverage).max() < 2e-3  # half alpha
    assert np.abs(back.color[valid] - fr.color[valid]).max() < 5e-3
    # Positions on the pixel centres' rays: within a pixel's footprint of the true points.
    pixel = (view.window[1] - view.window[0]) / view.width
    err = np.linalg.norm(back.position[valid] - fr.position[valid], axis=1)
    assert np.all(err <= pixel * fr.depth[valid] * 3.0)
    # Normals from the neighbours: the ground's interior faces up.
    ground = interior_pixels(fence.alpha, np.abs(fr.normal[..., 0, 1]) > 0.999, border=3)
    up = back.normal[..., 0, 1][ground]
    assert np.median(up) > 0.999 and np.mean(up > 0.99) > 0.9
    facing = np.einsum("...i,...i->...", back.normal, np.asarray(view.camera_to_world)[3, :3]
                       - back.position)
    assert np.all(facing[valid] >= 0)


def test_samples_beyond_k_give_their_coverage_to_the_most_visible(fence, tmp_path):
    fr = fence.fragments
    path = tmp_path / "renderer.exr"
    write_foreign(path, fr, fence.view, reverse=False)
    back, _ = deep.read_camera_deep(str(path), max_samples=1)
    assert back.depth.shape[2] == 1
    assert np.abs(back.coverage[..., 0] - fr.alpha).max() < 2e-3
    # The kept sample is the pixel's most visible one, the nearer on (half-alpha) ties.
    cov = np.where(fr.valid, fr.coverage, -1.0)
    most = np.take_along_axis(fr.depth, np.argmax(cov, axis=2)[..., None], axis=2)[..., 0]
    two = fr.nfrag > 1
    assert two.any()
    assert np.mean(back.depth[..., 0][two] == most[two]) > 0.9
    assert np.array_equal(back.depth[..., 0][~two], fr.depth[..., 0][~two])


# ----------------------------------------------------- samples as other renderers write them


def fragment_samples(fr):
    """The fixture's fragments as deep samples, nearest first: counts (H, W) and channels
    Z, A and premultiplied R, G, B, (S,) each."""
    cs = deep._camera_samples(fr)
    rgb = cs.take(fr.color) * cs.alpha[:, None]
    channels = {"Z": cs.z, "A": cs.alpha, **{c: rgb[:, i] for i, c in enumerate("RGB")}}
    return cs.counts.reshape(fr.nfrag.shape), channels


def write_samples(path, view, counts, channels, parts_before=(), **header):
    """A deep scanline EXR (with the OpenEXR bindings) of per-sample channels (name -> (S,)
    values, pixel by pixel) and the view's camera; ``header`` adds or replaces attributes;
    ``parts_before``: flat parts written ahead of it (a multi-part file)."""
    h, w = counts.shape
    flat = counts.reshape(-1)
    starts = np.concatenate([[0], np.cumsum(flat)])
    data = {}
    for name, values in channels.items():
        arr = np.full((h, w), None, object)
        for p in np.flatnonzero(flat):
            arr[p // w, p % w] = np.ascontiguousarray(values[starts[p]:starts[p + 1]], np.float32)
        data[name] = arr
    hdr = {"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION,
           "worldToCamera": view.exr_world_to_camera().astype(np.float32),
           "worldToNDC": view.exr_world_to_ndc().astype(np.float32), **header}
    if not parts_before:
        OpenEXR.File(hdr, data).write(str(path))
        return
    parts = [OpenEXR.Part({"type": OpenEXR.scanlineimage, "compression": OpenEXR.ZIP_COMPRESSION,
                           "worldToCamera": hdr["worldToCamera"], "worldToNDC": hdr["worldToNDC"]},
                          {c: np.full((h, w), 0.5, np.float32) for c in names}, f"flat{i}")
             for i, names in enumerate(parts_before)]
    OpenEXR.File(parts + [OpenEXR.Part(hdr, data, "deep")]).write(str(path))


def prepend(counts, channels, values: dict, where: np.ndarray):
    """One more sample ahead of the samples of each pixel ``where`` says, its channels from
    ``values`` (name -> (P,) a pixel; 0 for the others)."""
    flat = counts.reshape(-1)
    pix = np.repeat(np.arange(flat.size), flat)
    new = np.flatnonzero(where)
    order = np.lexsort((np.r_[np.ones(pix.size), np.zeros(new.size)], np.r_[pix, new]))
    out = {name: np.r_[v, values[name][new] if name in values else np.zeros(new.size)]
           .astype(np.float32)[order] for name, v in channels.items()}
    return counts + where.reshape(counts.shape), out


def same_fragments(a, b):
    for f in dataclasses.fields(a):
        assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


def test_zero_alpha_samples_are_not_receivers(fence, tmp_path):
    """A holdout's or emitter's samples (A = 0) cover nothing: the fragments, the normals
    estimated from the neighbours included, are those of the file without them."""
    counts, channels = fragment_samples(fence.fragments)
    write_samples(tmp_path / "plain.exr", fence.view, counts, channels)
    flat = counts.reshape(-1)
    z = np.zeros(flat.size, np.float32)
    z[flat > 0] = 0.9 * channels["Z"][deep._starts(flat)[flat > 0]]
    c2, ch2 = prepend(counts, channels, {"Z": z, "A": np.zeros(flat.size, np.float32)}, flat > 0)
    write_samples(tmp_path / "holdout.exr", fence.view, c2, ch2)
    plain, _ = deep.read_camera_deep(str(tmp_path / "plain.exr"))
    held, _ = deep.read_camera_deep(str(tmp_path / "holdout.exr"))
    assert int(c2.sum()) == int(counts.sum()) + int(np.count_nonzero(flat))
    same_fragments(plain, held)


def test_per_colour_alpha_is_read_as_its_mean(fence, tmp_path):
    counts, channels = fragment_samples(fence.fragments)
    write_samples(tmp_path / "a.exr", fence.view, counts, channels)
    a = channels.pop("A")
    channels.update(AR=a, AG=np.clip(a * 0.5, 0, 1), AB=np.clip(a * 1.5, 0, 1))
    write_samples(tmp_path / "rgb.exr", fence.view, counts, channels)
    ref, _ = deep.read_camera_deep(str(tmp_path / "a.exr"))
    per, _ = deep.read_camera_deep(str(tmp_path / "rgb.exr"))
    mean = (a + np.clip(a * 0.5, 0, 1) + np.clip(a * 1.5, 0, 1)) / 3
    assert np.abs(mean - a).max() > 0.1  # the channels differ: not a copy of A
    expect = deep._visible(mean.astype(np.float32), counts.reshape(-1))
    fr = per
    assert np.allclose(fr.coverage[fr.valid], expect, atol=1e-6)
    assert np.array_equal(per.depth, ref.depth)


def test_a_veil_of_faint_samples_leaves_the_surfaces_their_slots(fence, tmp_path):
    """Nine faint volume samples (A = 0.01) in front of every sample: the pixel's K = 8 slots
    go to its most visible samples, so its surfaces keep theirs (they used to give their
    coverage to the eighth nearest, a veil sample), and every sample's coverage is kept."""
    fr = fence.fragments
    counts, channels = fragment_samples(fr)
    # Nine veil samples ahead of each pixel's, from 0.3 to 0.46 of its nearest sample's depth.
    c, ch = counts, channels
    first = deep._starts(counts.reshape(-1))
    for i in range(9):
        near = ch["Z"][first[counts.reshape(-1) > 0]]
        z = np.zeros(c.size, np.float32)
        z[counts.reshape(-1) > 0] = (0.3 + 0.02 * i) * near
        c, ch = prepend(c, ch, {"Z": z, "A": np.full(c.size, 0.01, np.float32)},
                        counts.reshape(-1) > 0)
        first = deep._starts(c.reshape(-1))
    write_samples(tmp_path / "veil.exr", fence.view, c, ch)
    back, _ = deep.read_camera_deep(str(tmp_path / "veil.exr"))
    assert back.depth.shape[2] == deep.MAX_SAMPLES and int(c.max()) > deep.MAX_SAMPLES
    for y, x in zip(*np.nonzero(fr.nfrag), strict=True):
        kept = set(back.depth[y, x][back.valid[y, x]].tolist())
        assert set(fr.depth[y, x, :fr.nfrag[y, x]].tolist()) <= kept, (y, x)
    total = deep._visible(ch["A"], c.reshape(-1))
    pix = np.repeat(np.arange(c.size), c.reshape(-1))
    assert np.allclose(back.coverage.sum(axis=2).reshape(-1),
                       np.bincount(pix, weights=total, minlength=c.size), atol=1e-5)


def test_a_multi_part_files_first_deep_part_is_read(fence, tmp_path):
    counts, channels = fragment_samples(fence.fragments)
    write_samples(tmp_path / "one.exr", fence.view, counts, channels)
    write_samples(tmp_path / "parts.exr", fence.view, counts, channels,
                  parts_before=(("R", "G", "B", "A"), ("Z",)))
    same_fragments(deep.read_camera_deep(str(tmp_path / "one.exr"))[0],
                   deep.read_camera_deep(str(tmp_path / "parts.exr"))[0])


@pytest.mark.parametrize("compression", ["NO", "RLE", "ZIPS"])
def test_deep_scanlines_read_natively_as_openimageio_reads_them(compression, tmp_path,
                                                                 monkeypatch):
    """exr_deep's reader against OpenImageIO's, on files the OpenEXR bindings write: every
    compression the OpenEXR library writes deep scanlines with (it refuses ZIP), half, float and
    uint channels, empty pixels and an empty line, noise that does not compress (its chunks
    stored raw) and runs that do; a data window off the origin, lines written bottom up."""
    from mdi_comp import exr_deep

    rng = np.random.default_rng(5)
    h, w = 37, 23
    n = rng.integers(0, 4, (h, w))
    n[5] = 0  # a line without samples
    chans = {"Z": np.float32, "A": np.float16, "id": np.uint32, "R": np.float32}
    data = {c: np.full((h, w), None, object) for c in chans}
    for y in range(h):
        for x in range(w):
            if n[y, x]:
                for c, dt in chans.items():
                    v = (rng.integers(0, 2**32, n[y, x], dtype=np.uint64).astype(dt)
                         if dt is np.uint32 else rng.random(n[y, x]).astype(dt))
                    data[c][y, x] = np.full(n[y, x], dt(1), dt) if c == "A" else v
    header = {"type": OpenEXR.deepscanline,
              "compression": getattr(OpenEXR, f"{compression}_COMPRESSION"),
              "dataWindow": ((5, 3), (5 + w - 1, 3 + h - 1)), "displayWindow": ((0, 0), (63, 63)),
              "lineOrder": OpenEXR.DECREASING_Y}  # chunks placed by their own line numbers
    path = str(tmp_path / f"{compression}.exr")
    OpenEXR.File(header, data).write(path)
    probe = deep._probe(path)
    assert probe.attrs["compression"][1][0] == {"NO": 0, "RLE": 1, "ZIPS": 2}[compression]
    assert exr_deep.readable(probe.attrs, probe.multipart)
    native = deep._read_deep(probe)
    monkeypatch.setattr(exr_deep, "readable", lambda attrs, multipart: False)
    oiio = deep._read_deep(probe)
    assert oiio._deep is not None and native._deep is None
    assert np.array_equal(native.counts, oiio.counts) and native.counts.sum() > 1000
    assert set(native.names) == set(oiio.names) == set(chans)
    for c, dt in chans.items():
        kind = np.uint32 if dt is np.uint32 else np.float32
        assert np.array_equal(native.get(c, kind), oiio.get(c, kind)), c


def test_a_corrupt_deep_chunk_is_refused_naming_the_file(fence, tmp_path):
    """A chunk whose zlib stream is damaged (the file's size and tables intact): one line
    naming the file, from the native reader."""
    path = tmp_path / "cam.exr"
    deep.write_camera_deep(str(path), fence.fragments, fence.view)
    raw = bytearray(path.read_bytes())
    probe = deep._probe(str(path))
    table = np.frombuffer(bytes(raw), "<u8", 4, probe.table_at)
    mid = int(table[len(table) // 2]) if len(table) > 1 else int(table[0])
    y, counts_size, data_size, _ = struct.unpack_from("<iQQQ", raw, mid)
    start = mid + 28 + counts_size
    raw[start:start + min(data_size, 16)] = b"\xff" * min(data_size, 16)
    path.write_bytes(bytes(raw))
    with pytest.raises(MdiCompError, match=r"cam\.exr: truncated or corrupt EXR"):
        deep.read_camera_deep(str(path))


# ------------------------------------------------------------------------------------ refusals


def one_line_error(fn, *args) -> str:
    with pytest.raises(MdiCompError) as exc:
        fn(*args)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_refusals(fence, tmp_path):
    fr, view = fence.fragments, fence.view
    good = tmp_path / "cam.exr"
    deep.write_camera_deep(str(good), fr, view)
    # No worldToCamera.
    bare = tmp_path / "bare.exr"
    z = np.full(fr.nfrag.shape, None, object)
    z[0, 0] = np.ones(2, np.float32)
    OpenEXR.File({"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION,
                  "worldToNDC": np.eye(4, dtype=np.float32)}, {"Z": z}).write(str(bare))
    msg = one_line_error(deep.read_camera_deep, str(bare))
    assert "worldToCamera" in msg and str(bare) in msg
    # A flat file.
    flat = tmp_path / "flat.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION},
                 {"Z": np.ones((4, 4), np.float32)}).write(str(flat))
    assert one_line_error(deep.read_camera_deep, str(flat)) == f"{flat}: not a deep EXR"
    assert one_line_error(deep.read_mdi_exr, str(flat)) == f"{flat}: not a deep EXR"
    # Truncated: half the file, and only the start of its chunk table.
    data = good.read_bytes()
    for cut in (len(data) // 2, len(data) - 10, 600):
        bad = tmp_path / f"cut{cut}.exr"
        bad.write_bytes(data[:cut])
        assert str(bad) in one_line_error(deep.read_camera_deep, str(bad))
    # Not an EXR, a missing file, a camera deep where an MDI is expected.
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"not an image" * 20)
    assert one_line_error(deep.read_camera_deep, str(junk)) == f"{junk}: not an OpenEXR file"
    missing = tmp_path / "missing.exr"
    assert one_line_error(deep.read_camera_deep, str(missing)) == f"{missing}: no such file"
    assert "not an MDI" in one_line_error(deep.read_mdi_exr, str(good))


@pytest.mark.parametrize("channel, value, needle", [
    ("Z", np.nan, "non-finite Z"), ("Z", np.inf, "non-finite Z"), ("A", np.nan, "non-finite A"),
    ("Z", -1.0, "Z <= 0"), ("Z", 0.0, "Z <= 0")])
def test_bad_sample_values_are_refused(fence, tmp_path, channel, value, needle):
    counts, channels = fragment_samples(fence.fragments)
    channels[channel] = channels[channel].copy()
    channels[channel][100::400] = value
    path = tmp_path / "bad.exr"
    write_samples(path, fence.view, counts, channels)
    msg = one_line_error(deep.read_camera_deep, str(path))
    assert msg.startswith(f"{path}: ") and needle in msg


def test_an_mdi_with_non_finite_depths_is_refused(fence, tmp_path):
    lr = fence.lights[0]
    depth = lr.mdi.depth.copy()
    depth[len(depth) // 2] = np.nan
    path = tmp_path / "mdi.exr"
    deep.write_mdi_exr(str(path), dataclasses.replace(lr.mdi, depth=depth), lr.model)
    msg = one_line_error(deep.read_mdi_exr, str(path))
    assert msg.startswith(f"{path}: 1 deep sample with a non-finite Z")


def test_corrupt_chunk_named(fence, tmp_path):
    """Damage inside the pixel data (not caught by the chunk table) is still one line."""
    good = tmp_path / "cam.exr"
    deep.write_camera_deep(str(good), fence.fragments, fence.view)
    data = bytearray(good.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = b"\xff" * 64
    bad = tmp_path / "damaged.exr"
    bad.write_bytes(bytes(data))
    msg = one_line_error(deep.read_camera_deep, str(bad))
    assert msg.startswith(f"{bad}: ") and "corrupt" in msg
