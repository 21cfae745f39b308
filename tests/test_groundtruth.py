"""Analytic checks of the Embree ground truth (``mdi_comp.groundtruth``).

Scenes are built by hand: a ground plane at z = 0 made of two triangles, occluders above it, and
an orthographic camera looking straight down. The camera sits *below* the occluders (its rays
start on its image plane), so it sees the ground everywhere while the shadow rays still meet the
occluders.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from mdi_comp.camera import make_view
from mdi_comp.scene import Camera, Light, Scene

pytest.importorskip("embreex")

from mdi_comp import groundtruth as gt  # noqa: E402

# ------------------------------------------------------------------------------------------
# Builders
# ------------------------------------------------------------------------------------------


def quad(x0, x1, y0, y1, z):
    """Two triangles covering the axis-aligned rectangle [x0, x1] x [y0, y1] at height z."""
    a, b, c, d = [x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]
    return [[a, b, c], [a, c, d]]


def make_scene(*quads):
    tris = np.array([t for q in quads for t in q], dtype=np.float32)
    n = len(tris)
    return Scene(tris, np.full((n, 3), 0.18, np.float32), np.zeros(n, np.int32), ["/q"], None,
                 [])


GROUND = quad(-20.0, 20.0, -20.0, 20.0, 0.0)


def ortho_view(cx, cy, cz, width, height, res_x, res_y):
    """Orthographic camera at (cx, cy, cz) looking down -Z, seeing width x height units."""
    m = np.eye(4)
    m[3, :3] = [cx, cy, cz]
    cam = Camera("/cam", m, "orthographic", horizontal_aperture=10.0 * width,
                 vertical_aperture=10.0 * height, clipping_range=(0.001, 100.0))
    return make_view(cam, res_x, res_y)


def pixel_x(view, cx):
    """World x of the pixel centres of an ``ortho_view`` centred on x = cx."""
    left, right, _, _ = view.window
    return cx + left + (np.arange(view.width) + 0.5) / view.width * (right - left)


def pixel_y(view, cy):
    """World y of the pixel centres of an ``ortho_view`` (row 0 at the top)."""
    _, _, bottom, top = view.window
    return cy + top - (np.arange(view.height) + 0.5) / view.height * (top - bottom)


def xform(translate=(0.0, 0.0, 0.0), rows=None):
    """Row-vector 4x4 with the given local axes (rows) and translation."""
    m = np.eye(4)
    if rows is not None:
        m[:3, :3] = rows
    m[3, :3] = translate
    return m


def light(kind, matrix, **kw):
    return Light(f"/lights/{kind}", kind, kind, matrix, **kw)


def cone_edge_profile(x, h, alpha, n=4000):
    """Blocked fraction of a cone of half-angle ``alpha`` (uniform by solid angle, axis +Z) seen
    from a receiver at signed distance ``x`` outside a half-plane occluder edge at height ``h``.

    A direction (theta, phi) is blocked when x + h tan(theta) cos(phi) < 0, i.e. when
    cos(phi) < -(x / h) cot(theta); the phi fraction is 1 - arccos(c) / pi, integrated over theta
    with weight sin(theta) (midpoint rule).
    """
    theta = (np.arange(n) + 0.5) / n * alpha
    c = np.clip(-(np.asarray(x, float)[..., None] / h) / np.tan(theta), -1.0, 1.0)
    frac = 1.0 - np.arccos(c) / np.pi
    return (frac * np.sin(theta)).sum(axis=-1) * (alpha / n) / (1.0 - np.cos(alpha))


def crossing(x, y, level):
    """x where the decreasing samples y(x) cross ``level`` (linear interpolation)."""
    i = int(np.flatnonzero((y[:-1] >= level) & (y[1:] < level))[0])
    return x[i] + (y[i] - level) / (y[i] - y[i + 1]) * (x[i + 1] - x[i])


# ------------------------------------------------------------------------------------------
# Sampling
# ------------------------------------------------------------------------------------------


def test_cone_sampling_is_uniform_by_solid_angle():
    """Cone directions are unit, inside the cone, and cos(theta) is uniform on [cos(a), 1]."""
    u = np.random.default_rng(0).random((2, 200_000), np.float32)
    half = np.radians(20.0)
    x, y, z = gt._cone_local((u[0], u[1]), 1.0 - np.cos(half))
    np.testing.assert_allclose(x * x + y * y + z * z, 1.0, atol=1e-5)
    assert z.min() >= np.cos(half) - 1e-6
    hist, _ = np.histogram(z, bins=10, range=(np.cos(half), 1.0))
    np.testing.assert_allclose(hist / len(z), 0.1, atol=0.005)
    phi_hist, _ = np.histogram(np.arctan2(y, x), bins=8, range=(-np.pi, np.pi))
    np.testing.assert_allclose(phi_hist / len(z), 0.125, atol=0.005)


# ------------------------------------------------------------------------------------------
# (1) Distant light over a square occluder
# ------------------------------------------------------------------------------------------

H_OCC, HALF_OCC = 2.0, 1.5
OCCLUDER = quad(-HALF_OCC, HALF_OCC, -HALF_OCC, HALF_OCC, H_OCC)
SUN = light("distant", xform(), angle=10.0)  # straight down, 10 degree angular diameter


def test_distant_umbra_and_lit_exact():
    scene = make_scene(GROUND, OCCLUDER)
    view = ortho_view(0.0, 0.0, 1.0, 6.0, 6.0, 16, 16)
    res = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2)
    assert np.all(res["alpha"] == 1.0) and np.all(res["interior"])
    np.testing.assert_allclose(res["depth"], 1.0, atol=1e-5)
    ext = np.maximum.outer(np.abs(pixel_y(view, 0.0)), np.abs(pixel_x(view, 0.0)))
    pen = H_OCC * np.tan(np.radians(5.0)) + 0.5 * 6.0 / 16  # penumbra half-width + half a pixel
    umbra, lit = ext < HALF_OCC - pen, ext > HALF_OCC + pen
    assert umbra.sum() >= 16 and lit.sum() >= 16
    assert np.all(np.abs(res["shadow"][umbra] - 1.0) <= 1e-6)
    assert np.all(res["shadow"][lit] == 0.0)


def test_distant_penumbra_matches_cone_edge_profile():
    """10% / 50% / 90% points of the profile across the edge x = 1.5 within 0.002 units of the
    analytic cone-edge profile (0.2 pixel; 0.6% of the 2 h tan(5 deg) = 0.35 ramp), and the
    whole profile within 0.01 of it."""
    scene = make_scene(GROUND, OCCLUDER)
    view = ortho_view(HALF_OCC, 0.0, 1.0, 0.8, 0.04, 80, 4)
    res = gt.trace_shadow(scene, view, SUN, spp=256, subpixel=4)
    profile = res["shadow"].mean(axis=0)
    x = pixel_x(view, HALF_OCC)
    alpha = np.radians(5.0)
    expect = cone_edge_profile(x - HALF_OCC, H_OCC, alpha)
    assert np.max(np.abs(profile - expect)) < 0.01
    fine = np.linspace(-0.2, 0.2, 801)
    fine_profile = cone_edge_profile(fine, H_OCC, alpha)
    for level in (0.9, 0.5, 0.1):
        want = HALF_OCC + crossing(fine, fine_profile, level)
        assert abs(crossing(x, profile, level) - want) < 0.002, level
    # The ramp is about 2 h tan(alpha) wide and centred on the edge's projection.
    ramp = crossing(x, profile, 0.0 + 1e-3) - crossing(x, profile, 1.0 - 1e-3)
    assert ramp == pytest.approx(2 * H_OCC * np.tan(alpha), rel=0.1)


def test_distant_direction_is_light_plus_z():
    """Tilting the light's +Z toward +x moves the shadow toward -x by h tan(tilt)."""
    tilt = np.radians(10.0)
    rows = [[np.cos(tilt), 0, -np.sin(tilt)], [0, 1, 0], [np.sin(tilt), 0, np.cos(tilt)]]
    sun = light("distant", xform(rows=rows), angle=1.0)
    scene = make_scene(GROUND, OCCLUDER)
    edge = HALF_OCC - H_OCC * np.tan(tilt)
    view = ortho_view(edge, 0.0, 1.0, 0.4, 0.02, 40, 2)
    res = gt.trace_shadow(scene, view, sun, spp=64, subpixel=2)
    x = pixel_x(view, edge)
    assert abs(crossing(x, res["shadow"].mean(axis=0), 0.5) - edge) < 0.005


# ------------------------------------------------------------------------------------------
# (2) Rect / disk / sphere lights: occluded fractions with exact values
# ------------------------------------------------------------------------------------------

H_LIGHT = 2.0
BLOCKER = quad(-0.1, 0.1, -0.1, 0.1, 0.5 * H_LIGHT)  # 0.2 square halfway up
# From a receiver p on the ground, the blocker projects onto the light plane as a 0.4 square
# centred at -p: fully inside a 1 x 1 light (or a radius-1 disk) while |p| < 0.3.
BLOCKED_AREA = 0.4 * 0.4


def small_receiver_view():
    return ortho_view(0.0, 0.0, 0.25, 0.4, 0.4, 8, 8)


def test_rect_light_blocker_fraction():
    # 0.5 x 0.5 light scaled by 2 in X and Y: a 1 x 1 world square facing down.
    rect = light("rect", xform((0, 0, H_LIGHT), np.diag([2.0, 2.0, 1.0])), width=0.5,
                 height=0.5)
    res = gt.trace_shadow(make_scene(GROUND, BLOCKER), small_receiver_view(), rect, spp=256,
                          subpixel=2)
    want = BLOCKED_AREA / 1.0
    assert res["shadow"].mean() == pytest.approx(want, rel=0.02)
    np.testing.assert_allclose(res["shadow"], want, rtol=0.1)


def test_rect_light_width_is_local_x():
    """A half-plane x < -0.1 halfway up hides the light points with x < -0.2 from the receiver
    below the centre: (0.5 - 0.2) / 1 of a 1 (x) by 0.2 (y) rect, none of a 0.2 by 1 one."""
    blocker = quad(-5.0, -0.1, -5.0, 5.0, 0.5 * H_LIGHT)
    view = ortho_view(0.0, 0.0, 0.5, 0.001, 0.001, 1, 1)
    for width, height, want in ((1.0, 0.2, 0.3), (0.2, 1.0, 0.0)):
        rect = light("rect", xform((0, 0, H_LIGHT)), width=width, height=height)
        res = gt.trace_shadow(make_scene(GROUND, blocker), view, rect, spp=256, subpixel=2)
        assert res["shadow"][0, 0] == pytest.approx(want, abs=0.01)


def test_disk_light_blocker_fraction():
    disk = light("disk", xform((0, 0, H_LIGHT)), radius=1.0)
    res = gt.trace_shadow(make_scene(GROUND, BLOCKER), small_receiver_view(), disk, spp=256,
                          subpixel=4)
    assert res["shadow"].mean() == pytest.approx(BLOCKED_AREA / np.pi, rel=0.02)


@pytest.mark.parametrize("kind", ["distant", "rect", "disk", "sphere"])
def test_half_plane_through_axis_blocks_half(kind):
    """A half-plane occluder whose edge passes over the receiver blocks half of any light
    symmetric about the vertical (light centred straight above)."""
    half_plane = quad(-5.0, 0.0, -5.0, 5.0, 1.0)
    lights = {"distant": light("distant", xform(), angle=20.0),
              "rect": light("rect", xform((0, 0, 2)), width=1.0, height=0.6),
              "disk": light("disk", xform((0, 0, 2)), radius=0.5),
              "sphere": light("sphere", xform((0, 0, 2)), radius=0.5)}
    view = ortho_view(0.0, 0.0, 0.5, 0.001, 0.001, 1, 1)
    res = gt.trace_shadow(make_scene(GROUND, half_plane), view, lights[kind], spp=1024,
                          subpixel=4)
    assert res["shadow"][0, 0] == pytest.approx(0.5, abs=0.005)


def test_sphere_light_cone_and_scale():
    """A sphere of world radius 0.5 at height 2 subtends tan(half-angle) = 0.5 / sqrt(3.75) at
    the receiver, i.e. a radius of 0.258 at a blocker 1 unit up: a square blocker just larger
    blocks everything, one just inside the cone does not."""
    sphere = light("sphere", xform((0, 0, 2), np.eye(3) * 2.0), radius=0.25)
    view = ortho_view(0.0, 0.0, 0.5, 0.001, 0.001, 1, 1)
    cone_r = 0.5 / np.sqrt(2.0**2 - 0.5**2)
    big = gt.trace_shadow(make_scene(GROUND, quad(*[-1.01 * cone_r, 1.01 * cone_r] * 2, 1.0)),
                          view, sphere, spp=256, subpixel=1)
    assert big["shadow"][0, 0] == 1.0
    small = gt.trace_shadow(make_scene(GROUND, quad(*[-0.9 * cone_r, 0.9 * cone_r] * 2, 1.0)),
                            view, sphere, spp=256, subpixel=1)
    assert 0.5 < small["shadow"][0, 0] < 1.0
    point = light("sphere", xform((0, 0, 2), np.eye(3) * 2.0), radius=0.25, treat_as_point=True)
    tiny = gt.trace_shadow(make_scene(GROUND, quad(-0.01, 0.01, -0.01, 0.01, 1.0)), view,
                           point, spp=16, subpixel=1)
    assert tiny["shadow"][0, 0] == 1.0


# ------------------------------------------------------------------------------------------
# (3) Receivers behind one-sided lights
# ------------------------------------------------------------------------------------------


FACING_UP = np.diag([1.0, -1.0, -1.0])  # local -Z (the emission side) along world +Z


@pytest.mark.parametrize("kind", ["rect", "disk"])
def test_receiver_behind_planar_light_is_shadowed(kind):
    """A planar light emits toward its local -Z only. Above the ground and facing up, nothing
    is in the way yet the ground gets shadow 1; facing down it gets 0."""
    scene = make_scene(GROUND)
    view = ortho_view(0.0, 0.0, 0.5, 2.0, 2.0, 8, 8)
    kw = {"width": 1.0, "height": 1.0, "radius": 0.5}
    up = light(kind, xform((0, 0, 1), FACING_UP), **kw)
    np.testing.assert_array_equal(gt.trace_shadow(scene, view, up, spp=16)["shadow"], 1.0)
    down = light(kind, xform((0, 0, 1)), **kw)
    np.testing.assert_array_equal(gt.trace_shadow(scene, view, down, spp=16)["shadow"], 0.0)
    # Below the ground and facing up: the ground's upper side, which the camera sees, faces away.
    below = light(kind, xform((0, 0, -1), FACING_UP), **kw)
    np.testing.assert_array_equal(gt.trace_shadow(scene, view, below, spp=16)["shadow"], 1.0)


def test_vertical_rect_light_lights_one_side():
    """A rect light standing on the y axis, facing -x: the ground at x > 0 is behind it."""
    rows = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]  # local Z = world +X
    wall = light("rect", xform((0, 0, 1), rows), width=1.0, height=1.0)
    view = ortho_view(0.0, 0.0, 0.2, 2.0, 1.0, 8, 4)  # pixel edges at x = 0
    shadow = gt.trace_shadow(make_scene(GROUND), view, wall, spp=16, subpixel=2)["shadow"]
    np.testing.assert_array_equal(shadow[:, pixel_x(view, 0.0) > 0], 1.0)
    np.testing.assert_array_equal(shadow[:, pixel_x(view, 0.0) < 0], 0.0)


def test_rect_rays_stop_at_the_light():
    """Geometry behind a rect light, even touching it, casts no shadow through it."""
    view = ortho_view(0.0, 0.0, 0.5, 0.2, 0.2, 2, 2)
    ceiling = quad(-20.0, 20.0, -20.0, 20.0, 1.5)
    for height in (1.0, 1.5):  # below the ceiling, then in its plane
        rect = light("rect", xform((0, 0, height)), width=0.5, height=0.5)
        res = gt.trace_shadow(make_scene(GROUND, ceiling), view, rect, spp=64, subpixel=2)
        np.testing.assert_array_equal(res["shadow"], 0.0)


def test_sphere_rays_stop_at_the_near_surface():
    """Geometry inside a sphere light (here a square through its centre) casts no shadow."""
    sphere = light("sphere", xform((0, 0, 2)), radius=0.5)
    inside = quad(-0.3, 0.3, -0.3, 0.3, 2.0)
    view = ortho_view(0.0, 0.0, 0.5, 0.2, 0.2, 2, 2)
    res = gt.trace_shadow(make_scene(GROUND, inside), view, sphere, spp=64, subpixel=2)
    np.testing.assert_array_equal(res["shadow"], 0.0)


# ------------------------------------------------------------------------------------------
# (4) Determinism, rows, chunking
# ------------------------------------------------------------------------------------------


def penumbra_case():
    scene = make_scene(GROUND, OCCLUDER)
    view = ortho_view(HALF_OCC, 0.0, 1.0, 0.8, 0.4, 16, 8)
    return scene, view


def test_same_seed_same_result_and_seed_matters():
    scene, view = penumbra_case()
    a = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2, seed=3)
    b = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2, seed=3)
    for key in ("shadow", "alpha", "interior", "depth"):
        np.testing.assert_array_equal(a[key], b[key])
    assert a["shadow"].dtype == np.float32 and a["alpha"].dtype == np.float32
    assert a["depth"].dtype == np.float32 and a["interior"].dtype == bool
    assert a["shadow"].shape == (view.height, view.width)
    c = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2, seed=4)
    assert not np.array_equal(a["shadow"], c["shadow"])


def test_rows_and_chunking_do_not_change_values(monkeypatch):
    scene, view = penumbra_case()
    full = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2)
    part = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2, rows=(2, 5))
    np.testing.assert_array_equal(part["shadow"][2:5], full["shadow"][2:5])
    assert not part["shadow"][:2].any() and not part["shadow"][5:].any()
    assert not part["alpha"][:2].any() and part["alpha"][2:5].all()
    # Tiny chunks split every row into several Embree calls.
    chunked = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2, chunk_rays=1000)
    np.testing.assert_array_equal(chunked["shadow"], full["shadow"])
    # One row per primary block.
    monkeypatch.setattr(gt, "PRIMARY_RAYS", 8)
    blocked = gt.trace_shadow(scene, view, SUN, spp=64, subpixel=2)
    for key in ("shadow", "alpha", "interior", "depth"):
        np.testing.assert_array_equal(blocked[key], full[key])
    hits = gt.primary_hits(scene, view, subpixel=2)
    np.testing.assert_allclose(hits["t"].mean(axis=2), full["depth"], rtol=1e-6)


def test_workers_give_the_same_result():
    scene, view = penumbra_case()
    light_ = light("sphere", xform((2.0, 0.0, 3.0)), radius=0.5)
    one = gt.trace_shadow(scene, view, light_, spp=16, subpixel=2, rows=(1, 7))
    two = gt.trace_shadow(scene, view, light_, spp=16, subpixel=2, rows=(1, 7), workers=2)
    for key in ("shadow", "alpha", "interior", "depth"):
        np.testing.assert_array_equal(two[key], one[key])
    assert 0.0 < one["shadow"].mean() < 1.0


# ------------------------------------------------------------------------------------------
# Coverage, interior, depth, primary hits, errors
# ------------------------------------------------------------------------------------------


def test_coverage_interior_and_depth_from_above():
    """Camera above the occluder: its silhouette pixels are not interior, the ground's border
    gives partial coverage, and depth is the distance to the surface seen."""
    g = 2.1875  # the ground's border splits the outer ring of 0.625-unit pixels in half
    scene = make_scene(quad(-g, g, -g, g, 0.0), OCCLUDER)
    view = ortho_view(0.0, 0.0, 5.0, 5.0, 5.0, 8, 8)
    res = gt.trace_shadow(scene, view, SUN, spp=16, subpixel=4)
    ax, ay = np.abs(pixel_x(view, 0.0)), np.abs(pixel_y(view, 0.0))
    ext = np.maximum.outer(ay, ax)
    ring = np.isclose(ext, g)
    corner = np.isclose(np.minimum.outer(ay, ax), g)
    np.testing.assert_array_equal(res["alpha"][ring & ~corner], 0.5)
    np.testing.assert_array_equal(res["alpha"][corner], 0.25)
    np.testing.assert_allclose(res["depth"][ring], 5.0, atol=1e-5)
    assert not res["interior"][ring].any()
    assert np.all(res["shadow"][ring] <= res["alpha"][ring])  # premultiplied by coverage
    silhouette = np.isclose(ext, 1.5625)  # pixels across the occluder's edge at 1.5
    assert np.all(res["alpha"][silhouette] == 1.0) and not res["interior"][silhouette].any()
    inside = ext < 1.2
    assert res["interior"][inside].all()
    np.testing.assert_allclose(res["depth"][inside], 5.0 - H_OCC, atol=1e-5)
    np.testing.assert_array_equal(res["shadow"][inside], 0.0)  # the occluder's top is lit


def test_winding_does_not_matter():
    """Normals are flipped to face the camera, so a ground wound the other way (normal -Z)
    gives the same shadow."""
    flipped = [[t[0], t[2], t[1]] for t in GROUND]
    view = ortho_view(HALF_OCC, 0.0, 1.0, 0.8, 0.1, 16, 2)
    a = gt.trace_shadow(make_scene(GROUND, OCCLUDER), view, SUN, spp=16, subpixel=2)
    b = gt.trace_shadow(make_scene(flipped, OCCLUDER), view, SUN, spp=16, subpixel=2)
    np.testing.assert_array_equal(a["shadow"], b["shadow"])
    assert 0.0 < a["shadow"].mean() < 1.0
    hits = gt.primary_hits(make_scene(flipped), view)
    np.testing.assert_allclose(hits["normal"][..., 2], 1.0)


def test_crease_pixels_are_not_interior():
    """A shallow V (slopes +-0.5) seen from above: the pixels on the crease have nearly equal
    depths (ratio < 1.003) but normals 53 degrees apart."""
    a, b, c, d = [-1.0, -1.0, 0.5], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 1.0, 0.5]
    e, f = [1.0, -1.0, 0.5], [1.0, 1.0, 0.5]
    scene = make_scene([[a, b, c], [a, c, d]], [[b, e, f], [b, f, c]])
    view = ortho_view(0.0, 0.0, 5.0, 0.45, 0.1, 9, 2)  # the middle column straddles x = 0
    res = gt.trace_shadow(scene, view, SUN, spp=4, subpixel=4)
    x = pixel_x(view, 0.0)
    assert res["alpha"].min() == 1.0 and res["depth"].max() / res["depth"].min() < 1.02
    assert not res["interior"][:, np.abs(x) < 0.025].any()
    assert res["interior"][:, np.abs(x) > 0.025].all()


def test_primary_hits_perspective():
    m = np.eye(4)
    m[3, :3] = [0.0, 0.0, 4.0]
    cam = Camera("/cam", m, "perspective", focal_length=50.0, horizontal_aperture=20.0,
                 vertical_aperture=20.0)
    view = make_view(cam, 4, 4)
    hits = gt.primary_hits(make_scene(GROUND), view, subpixel=2)
    assert hits["mask"].shape == (4, 4, 4) and hits["mask"].all()
    np.testing.assert_allclose(hits["position"][..., 2], 0.0, atol=1e-5)
    np.testing.assert_allclose(hits["normal"], np.broadcast_to([0.0, 0.0, 1.0], (4, 4, 4, 3)))
    origins, dirs = view.pixel_rays(np.array([1.25]), np.array([1.75]))  # pixel (1, 1), a=0, b=1
    expect = origins[0] + (4.0 / -dirs[0, 2]) * dirs[0]
    np.testing.assert_allclose(hits["position"][1, 1, 2], expect, atol=1e-5)
    np.testing.assert_allclose(hits["t"][1, 1, 2], 4.0 / -dirs[0, 2], rtol=1e-6)


def test_bad_arguments():
    scene, view = penumbra_case()
    with pytest.raises(ValueError):
        gt.trace_shadow(scene, view, SUN, rows=(0, view.height + 1))
    with pytest.raises(ValueError):
        gt.trace_shadow(scene, view, SUN, spp=0)
    with pytest.raises(ValueError):
        gt.trace_shadow(scene, view, light("cylinder", xform()))


def test_missing_embreex_raises_clear_import_error(monkeypatch):
    for name in ("embreex", "embreex.rtcore_scene", "embreex.mesh_construction"):
        monkeypatch.setitem(sys.modules, name, None)
    scene, view = penumbra_case()
    with pytest.raises(ImportError, match="embreex"):
        gt.trace_shadow(scene, view, SUN, spp=4, subpixel=1)
