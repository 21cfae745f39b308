"""Tests of mdi_comp.stage: USD stages written into tmp_path, read back into Scenes."""

from __future__ import annotations

import numpy as np
import pytest
import usd_builders as ub
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from mdi_comp.errors import MdiCompError
from mdi_comp.stage import (
    DEFAULT_COLOR,
    fan_triangulate,
    open_stage,
    read_scene,
    tessellate_capsule,
    tessellate_cone,
    tessellate_cylinder,
    tessellate_plane,
    tessellate_sphere,
)

QUAD_PENTAGON_POINTS = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0),
                        (3, 0, 0), (4, 1, 0), (3, 2, 0)]
QUAD_PENTAGON_COUNTS = [4, 4, 5, 2]  # the 2-vertex face makes no triangle
QUAD_PENTAGON_INDICES = [0, 1, 2, 3, 1, 4, 5, 2, 4, 6, 7, 8, 5, 0, 1]


def _scene(tmp_path, build, name="s.usda", **kwargs):
    """Build a stage with ``build(stage)`` on a fresh /World stage, save it and read it."""
    stage = ub.new_stage()
    build(stage)
    return read_scene(ub.save(stage, tmp_path / name), **kwargs)


def _signed_volume(tris: np.ndarray) -> float:
    t = tris.astype(np.float64)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def _single_mesh(stage, path=f"{ub.WORLD}/m", xform=None):
    return ub.add_mesh(stage, path, QUAD_PENTAGON_POINTS, QUAD_PENTAGON_COUNTS,
                       QUAD_PENTAGON_INDICES, xform=xform)


# ------------------------------------------------------------------------------------------
# Meshes


def test_fan_triangulation_of_quads_and_pentagon(tmp_path):
    scene = _scene(tmp_path, _single_mesh)
    assert scene.triangles.shape == (2 + 2 + 3, 3, 3)
    assert scene.triangles.dtype == np.float32
    assert scene.colors.shape == (7, 3) and scene.colors.dtype == np.float32
    assert scene.prim_ids.dtype == np.int32 and set(scene.prim_ids) == {0}
    assert scene.prim_paths == ["/World/m"]
    pts = np.asarray(QUAD_PENTAGON_POINTS, dtype=np.float32)
    fans = [(0, 1, 2), (0, 2, 3), (1, 4, 5), (1, 5, 2), (4, 6, 7), (4, 7, 8), (4, 8, 5)]
    np.testing.assert_array_equal(scene.triangles, pts[np.array(fans)])
    np.testing.assert_allclose(scene.colors, np.tile(DEFAULT_COLOR, (7, 1)), rtol=1e-6)


def test_fan_triangulate_corners_and_holes():
    corners, faces = fan_triangulate([3, 5, 1, 4], holes=[3])
    np.testing.assert_array_equal(corners, [[0, 1, 2], [3, 4, 5], [3, 5, 6], [3, 6, 7]])
    np.testing.assert_array_equal(faces, [0, 1, 1, 1])


def test_hole_indices_remove_faces(tmp_path):
    def build(stage):
        _single_mesh(stage).CreateHoleIndicesAttr([2])

    assert len(_scene(tmp_path, build).triangles) == 4


def test_nested_xforms_scale_rotate_translate(tmp_path):
    def build(stage):
        parent = UsdGeom.Xform.Define(stage, "/World/parent")
        parent.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
        parent.AddRotateZOp().Set(90.0)
        parent.AddScaleOp().Set(Gf.Vec3f(2, 2, 2))
        child = UsdGeom.Xform.Define(stage, "/World/parent/child")
        child.AddTranslateOp().Set(Gf.Vec3d(1, 0, 0))
        ub.add_mesh(stage, "/World/parent/child/tri", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [3],
                    [0, 1, 2])

    tri = _scene(tmp_path, build).triangles
    # child (1,0,0) -> scale 2 -> rotate +90 about Z -> translate (1,2,3)
    np.testing.assert_allclose(tri[0], [[1, 4, 3], [1, 6, 3], [-1, 4, 3]], atol=1e-5)


def test_time_samples_on_a_transform(tmp_path):
    def build(stage):
        xf = UsdGeom.Xform.Define(stage, "/World/anim")
        op = xf.AddTranslateOp()
        op.Set(Gf.Vec3d(0, 0, 0), 1.0)
        op.Set(Gf.Vec3d(10, 0, 0), 10.0)
        ub.add_box(stage, "/World/anim/box")

    path = ub.save(_build(build), tmp_path / "anim.usda")
    at1, at10, at5 = (read_scene(path, time=t) for t in (1, 10, 5.5))
    assert at1.time == 1.0 and at10.time == 10.0
    np.testing.assert_allclose(at10.triangles - at1.triangles, np.broadcast_to(
        [10, 0, 0], at1.triangles.shape), atol=1e-5)
    np.testing.assert_allclose(at5.bounds[0][0], -0.5 + 5.0, atol=1e-5)  # halfway
    # no time: USD's earliest time, as usdrecord renders, and scene.time says so
    assert read_scene(path).time == Usd.TimeCode.EarliestTime().GetValue()


def _build(build):
    stage = ub.new_stage()
    build(stage)
    return stage


def test_invisible_mesh_and_subtree_skipped(tmp_path):
    def build(stage):
        ub.add_box(stage, "/World/shown")
        UsdGeom.Imageable(ub.add_box(stage, "/World/hidden")).MakeInvisible()
        grp = UsdGeom.Xform.Define(stage, "/World/hidden_group")
        grp.MakeInvisible()
        ub.add_box(stage, "/World/hidden_group/child")

    scene = _scene(tmp_path, build)
    assert scene.prim_paths == ["/World/shown"]
    assert len(scene.triangles) == 12


def test_animated_visibility(tmp_path):
    def build(stage):
        vis = UsdGeom.Imageable(ub.add_box(stage, "/World/blink")).CreateVisibilityAttr()
        vis.Set(UsdGeom.Tokens.inherited, 1.0)
        vis.Set(UsdGeom.Tokens.invisible, 2.0)

    path = ub.save(_build(build), tmp_path / "blink.usda")
    assert len(read_scene(path, time=1).triangles) == 12
    assert len(read_scene(path, time=2).triangles) == 0


def test_guide_and_proxy_purpose_skipped(tmp_path):
    def build(stage):
        for name, purpose in [("guide", "guide"), ("proxy", "proxy"), ("render", "render"),
                              ("default", None)]:
            box = ub.add_box(stage, f"/World/{name}")
            if purpose:
                box.CreatePurposeAttr(purpose)
        grp = UsdGeom.Xform.Define(stage, "/World/guides")
        grp.CreatePurposeAttr("guide")
        ub.add_box(stage, "/World/guides/inherits_guide")

    scene = _scene(tmp_path, build)
    assert sorted(scene.prim_paths) == ["/World/default", "/World/render"]


# ------------------------------------------------------------------------------------------
# Instancing


def test_native_instances(tmp_path):
    asset = _build(lambda s: ub.add_box(s, "/World/box", size=1.0))
    ub.save(asset, tmp_path / "asset.usda")

    def build(stage):
        for i, x in enumerate((0.0, 5.0)):
            inst = UsdGeom.Xform.Define(stage, f"/World/inst{i}")
            inst.AddTranslateOp().Set(Gf.Vec3d(x, 0, 0))
            inst.GetPrim().GetReferences().AddReference("./asset.usda")
            inst.GetPrim().SetInstanceable(True)

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 24
    assert sorted(scene.prim_paths) == ["/World/inst0/box", "/World/inst1/box"]
    lo, hi = scene.bounds
    np.testing.assert_allclose(lo, [-0.5, -0.5, -0.5], atol=1e-6)
    np.testing.assert_allclose(hi, [5.5, 0.5, 0.5], atol=1e-6)
    assert scene.warnings == []


def _add_instancer(stage, path, positions, proto_paths, proto_indices, invisible=None):
    pi = UsdGeom.PointInstancer.Define(stage, path)
    pi.CreatePositionsAttr([Gf.Vec3f(*map(float, p)) for p in positions])
    pi.CreateProtoIndicesAttr(list(proto_indices))
    pi.CreatePrototypesRel().SetTargets([Sdf.Path(p) for p in proto_paths])
    if invisible is not None:
        pi.CreateInvisibleIdsAttr(list(invisible))
    return pi


def test_point_instancer_with_invisible_ids(tmp_path):
    def build(stage):
        world = UsdGeom.Xform.Get(stage, "/World")
        world.AddTranslateOp().Set(Gf.Vec3d(0, 10, 0))
        _add_instancer(stage, "/World/pi", [(0, 0, 0), (3, 0, 0), (6, 0, 0)],
                       ["/World/pi/protos/box"], [0, 0, 0], invisible=[1])
        UsdGeom.Scope.Define(stage, "/World/pi/protos")
        proto = ub.add_box(stage, "/World/pi/protos/box", size=1.0)
        UsdGeom.Xformable(proto).AddTranslateOp().Set(Gf.Vec3d(0, 0, 1))  # prototype root xform

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 24  # instance 1 hidden
    assert scene.prim_paths == ["/World/pi/protos/box"]
    centers = np.sort(np.unique(scene.triangles.reshape(-1, 12 * 3, 3).mean(axis=1), axis=0),
                      axis=0)
    np.testing.assert_allclose(centers, [[0, 10, 1], [6, 10, 1]], atol=1e-5)


def test_point_instancer_prototypes_outside_are_not_drawn_twice(tmp_path):
    def build(stage):
        _add_instancer(stage, "/World/pi", [(0, 0, 0), (3, 0, 0), (6, 0, 0)],
                       ["/World/protos/a", "/World/protos/b"], [0, 1, 0])
        ub.add_box(stage, "/World/protos/a")  # defined and visible: only drawn by the instancer
        UsdGeom.Sphere.Define(stage, "/World/protos/b")

    scene = _scene(tmp_path, build)
    sphere_tris = len(tessellate_sphere()[1])
    assert len(scene.triangles) == 2 * 12 + sphere_tris
    assert sorted(scene.prim_paths) == ["/World/protos/a", "/World/protos/b"]


def test_point_instancer_prototype_under_over(tmp_path):
    path = ub.write_usda(tmp_path / "over.usda", """
def Xform "World" {
    def PointInstancer "pi" {
        point3f[] positions = [(0, 0, 0), (4, 0, 0)]
        int[] protoIndices = [0, 0]
        rel prototypes = </World/pi/Protos/cube>
        over "Protos" {
            def Cube "cube" {
                double size = 1
            }
        }
    }
}
""")
    scene = read_scene(path)
    assert len(scene.triangles) == 24


def test_nested_point_instancers(tmp_path):
    def build(stage):
        _add_instancer(stage, "/World/outer", [(0, 0, 0), (0, 0, 10)],
                       ["/World/outer/row"], [0, 0])
        _add_instancer(stage, "/World/outer/row", [(0, 0, 0), (2, 0, 0), (4, 0, 0)],
                       ["/World/outer/row/box"], [0, 0, 0])
        ub.add_box(stage, "/World/outer/row/box", size=1.0)

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 6 * 12
    centers = scene.triangles.reshape(-1, 36, 3).mean(axis=1)
    expected = [(x, 0, z) for z in (0, 10) for x in (0, 2, 4)]
    np.testing.assert_allclose(np.unique(centers.round(4), axis=0),
                               np.unique(np.array(expected, float), axis=0), atol=1e-4)


# ------------------------------------------------------------------------------------------
# Implicit gprims


def test_cube_gprim(tmp_path):
    def build(stage):
        cube = UsdGeom.Cube.Define(stage, "/World/cube")
        cube.CreateSizeAttr(4.0)
        cube.AddTranslateOp().Set(Gf.Vec3d(1, 0, 0))

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 12
    lo, hi = scene.bounds
    np.testing.assert_allclose(lo, [-1, -2, -2])
    np.testing.assert_allclose(hi, [3, 2, 2])
    assert _signed_volume(scene.triangles) == pytest.approx(64.0)


def test_sphere_and_round_gprims(tmp_path):
    def build(stage):
        UsdGeom.Sphere.Define(stage, "/World/sphere").CreateRadiusAttr(3.0)
        cyl = UsdGeom.Cylinder.Define(stage, "/World/cyl")
        cyl.CreateAxisAttr("X")
        cyl.CreateHeightAttr(4.0)
        cyl.CreateRadiusAttr(0.5)
        UsdGeom.Cone.Define(stage, "/World/cone")
        cap = UsdGeom.Capsule.Define(stage, "/World/capsule")
        cap.CreateAxisAttr("Y")
        plane = UsdGeom.Plane.Define(stage, "/World/plane")
        plane.CreateAxisAttr("Y")
        plane.CreateWidthAttr(6.0)
        plane.CreateLengthAttr(8.0)

    scene = _scene(tmp_path, build)
    by_path = {p: scene.triangles[scene.prim_ids == i] for i, p in enumerate(scene.prim_paths)}

    def bounds(path):
        pts = by_path[path].reshape(-1, 3)
        return pts.min(axis=0), pts.max(axis=0)

    np.testing.assert_allclose(bounds("/World/sphere")[1], [3, 3, 3], atol=1e-5)
    np.testing.assert_allclose(bounds("/World/sphere")[0], [-3, -3, -3], atol=1e-5)
    assert len(by_path["/World/sphere"]) == 48 * 2 + 48 * 22 * 2
    np.testing.assert_allclose(bounds("/World/cyl")[1], [2, 0.5, 0.5], atol=1e-5)
    np.testing.assert_allclose(bounds("/World/capsule")[1], [0.5, 1.0, 0.5], atol=1e-5)
    np.testing.assert_allclose(bounds("/World/plane")[1], [3, 0, 4], atol=1e-6)
    assert len(by_path["/World/plane"]) == 2
    assert _signed_volume(by_path["/World/sphere"]) == pytest.approx(4 / 3 * np.pi * 27, 0.01)
    assert _signed_volume(by_path["/World/cyl"]) == pytest.approx(np.pi * 0.25 * 4, 0.01)
    assert _signed_volume(by_path["/World/cone"]) == pytest.approx(np.pi * 2 / 3, 0.01)


@pytest.mark.parametrize("shape", [
    tessellate_sphere(2.0),
    tessellate_cylinder(2.0, 1.0, axis="X"),
    tessellate_cylinder(2.0, 1.0, 0.25, axis="Y"),
    tessellate_cone(1.0, 0.5),
    tessellate_capsule(1.0, 0.5, axis="X"),
])
def test_tessellations_are_closed_and_outward(shape):
    points, tris = shape
    t = points[tris]
    # every edge is shared by exactly two triangles with opposite directions
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    forward = {tuple(e) for e in edges}
    assert len(forward) == len(edges)
    assert all((b, a) in forward for a, b in forward)
    assert _signed_volume(t) > 0


def test_plane_normal_is_its_axis():
    for axis, normal in (("X", 0), ("Y", 1), ("Z", 2)):
        points, tris = tessellate_plane(2.0, 4.0, axis)
        t = points[tris]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        assert (n[:, normal] > 0).all()


# ------------------------------------------------------------------------------------------
# Colours


def test_display_color_interpolations(tmp_path):
    quad = dict(points=[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], counts=[4],
                indices=[0, 1, 2, 3])

    def build(stage):
        ub.set_color(ub.add_mesh(stage, "/World/const", **quad), (1, 0, 0))
        ub.set_color(ub.add_mesh(stage, "/World/uniform", **quad), [(0, 1, 0)], "uniform")
        vertex = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)]
        ub.set_color(ub.add_mesh(stage, "/World/vertex", **quad), vertex, "vertex")
        # corner colours in corner order; the point indices differ so "vertex" would not match
        fv_quad = dict(quad, indices=[1, 2, 3, 0])
        ub.set_color(ub.add_mesh(stage, "/World/fv", **fv_quad), vertex, "faceVarying")
        ub.add_mesh(stage, "/World/none", **quad)
        grp = UsdGeom.Xform.Define(stage, "/World/grp")
        ub.set_color(grp, (0, 0, 1))
        ub.add_mesh(stage, "/World/grp/inherits", **quad)

    scene = _scene(tmp_path, build)
    col = {p: scene.colors[scene.prim_ids == i] for i, p in enumerate(scene.prim_paths)}
    np.testing.assert_allclose(col["/World/const"], [[1, 0, 0]] * 2)
    np.testing.assert_allclose(col["/World/uniform"], [[0, 1, 0]] * 2)
    # fan (0,1,2), (0,2,3)
    np.testing.assert_allclose(col["/World/vertex"], [[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 3, 2 / 3]],
                               rtol=1e-6)
    np.testing.assert_allclose(col["/World/fv"], col["/World/vertex"], rtol=1e-6)
    np.testing.assert_allclose(col["/World/none"], [DEFAULT_COLOR] * 2, rtol=1e-6)
    np.testing.assert_allclose(col["/World/grp/inherits"], [[0, 0, 1]] * 2)


# ------------------------------------------------------------------------------------------
# Cameras and render settings


def _cameras(stage, settings=None, on_product=False, metadata=True):
    ub.add_camera(stage, "/World/a_first", (0, 0, 10), (0, 0, 0))
    ub.add_camera(stage, "/World/b_render", (0, 5, 10), (0, 0, 0), focal=50.0, hap=20.0,
                  vap=10.0, clipping=(0.5, 500))
    ub.add_camera(stage, "/World/c_other", (10, 0, 0), (0, 0, 0))
    if settings:
        ub.add_render_settings(stage, "/World/b_render", (320, 240), on_product=on_product,
                               set_stage_metadata=metadata)


def test_camera_from_render_settings_metadata(tmp_path):
    scene = _scene(tmp_path, lambda s: _cameras(s, settings=True))
    cam = scene.camera
    assert cam.path == "/World/b_render"
    assert scene.resolution == (320, 240)
    assert (cam.focal_length, cam.horizontal_aperture, cam.vertical_aperture) == (50, 20, 10)
    assert cam.clipping_range == (0.5, 500.0)
    assert cam.projection == "perspective"
    assert cam.camera_to_world.shape == (4, 4) and cam.camera_to_world.dtype == np.float64
    np.testing.assert_allclose(cam.camera_to_world[3, :3], [0, 5, 10])
    forward = -cam.camera_to_world[2, :3]
    np.testing.assert_allclose(forward, -np.array([0, 5, 10]) / np.sqrt(125), atol=1e-9)


def test_camera_from_first_render_settings_and_product(tmp_path):
    scene = _scene(tmp_path, lambda s: _cameras(s, settings=True, on_product=True,
                                                metadata=False))
    assert scene.camera.path == "/World/b_render"
    assert scene.resolution == (320, 240)


def test_camera_argument_wins_and_first_camera_fallback(tmp_path):
    path = ub.save(_build(lambda s: _cameras(s, settings=True)), tmp_path / "c.usda")
    assert read_scene(path, camera="/World/c_other").camera.path == "/World/c_other"
    plain = ub.save(_build(_cameras), tmp_path / "plain.usda")
    scene = read_scene(plain)
    assert scene.camera.path == "/World/a_first"
    assert scene.resolution is None


@pytest.mark.parametrize("bad", ["/World/nope", "/World", "not a path"])
def test_camera_argument_not_a_camera(tmp_path, bad):
    path = ub.save(_build(_cameras), tmp_path / "c.usda")
    with pytest.raises(MdiCompError, match="no camera at that path") as info:
        read_scene(path, camera=bad)
    assert f"--camera {bad}" in str(info.value)


def test_no_camera_is_none(tmp_path):
    assert _scene(tmp_path, lambda s: ub.add_box(s, "/World/box")).camera is None


# ------------------------------------------------------------------------------------------
# Lights


def _all_lights(stage):
    ub.add_distant_light(stage, "/World/sun", (0, 1, 1), angle=2.5,
                         settings={"samples": 64, "softness": 0.5, "mode": "pcss",
                                   "tint": (1.0, 0.5, 0.25), "enabled": True})
    ub.add_rect_light(stage, "/World/rect", (0, 4, 0), width=2.0, height=3.0,
                      shadow_enable=False, shadow_color=(0.1, 0.2, 0.3))
    ub.add_sphere_light(stage, "/World/bulb", (1, 2, 3), radius=0.25, treat_as_point=True)
    ub.add_disk_light(stage, "/World/disk", (0, 3, 0), radius=0.75)
    UsdGeom.Imageable(ub.add_sphere_light(stage, "/World/off", (0, 1, 0))).MakeInvisible()


def test_light_kinds_and_attributes(tmp_path):
    scene = _scene(tmp_path, _all_lights)
    lights = {x.name: x for x in scene.lights}
    assert list(lights) == ["sun", "rect", "bulb", "disk"]  # invisible "off" skipped
    sun, rect, bulb, disk = lights.values()
    assert [x.kind for x in scene.lights] == ["distant", "rect", "sphere", "disk"]
    assert sun.path == "/World/sun" and sun.angle == pytest.approx(2.5)
    assert sun.settings == {"samples": 64, "softness": 0.5, "mode": "pcss",
                            "tint": (1.0, 0.5, 0.25), "enabled": True}
    assert sun.shadow_enable is True and sun.shadow_color == (0.0, 0.0, 0.0)
    # the distant light's -Z is the travel direction: away from (0, 1, 1)
    np.testing.assert_allclose(-sun.light_to_world[2, :3], -np.array([0, 1, 1]) / np.sqrt(2),
                               atol=1e-9)
    assert (rect.width, rect.height) == (2.0, 3.0)
    assert rect.shadow_enable is False
    np.testing.assert_allclose(rect.shadow_color, (0.1, 0.2, 0.3), rtol=1e-6)
    np.testing.assert_allclose(-rect.light_to_world[2, :3], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(rect.light_to_world[3, :3], [0, 4, 0])
    assert bulb.radius == 0.25 and bulb.treat_as_point is True
    np.testing.assert_allclose(bulb.light_to_world[3, :3], [1, 2, 3])
    assert disk.radius == 0.75 and disk.settings == {}
    assert all(x.light_to_world.dtype == np.float64 for x in scene.lights)


def test_light_defaults_and_pre_2105_names(tmp_path):
    path = ub.write_usda(tmp_path / "old.usda", """
def Xform "World" {
    def DistantLight "plain" {
    }
    def DistantLight "old_sun" {
        float angle = 4
        bool shadow:enable = 0
        color3f shadow:color = (1, 0, 0)
    }
    def RectLight "old_rect" {
        float width = 5
        float height = 6
    }
    def SphereLight "old_sphere" {
        float radius = 2
    }
    def SphereLight "both" {
        float radius = 2
        float inputs:radius = 3
    }
    def DiskLight "scaled" {
        double3 xformOp:scale = (2, 2, 2)
        uniform token[] xformOpOrder = ["xformOp:scale"]
    }
}
""")
    lights = {x.name: x for x in read_scene(path).lights}
    plain = lights["plain"]
    assert plain.angle == pytest.approx(0.53) and plain.shadow_enable is True
    assert lights["old_sun"].angle == 4.0
    assert lights["old_sun"].shadow_enable is False
    assert lights["old_sun"].shadow_color == (1.0, 0.0, 0.0)
    assert (lights["old_rect"].width, lights["old_rect"].height) == (5.0, 6.0)
    assert lights["old_sphere"].radius == 2.0
    assert lights["both"].radius == 3.0
    assert lights["both"].treat_as_point is False
    assert lights["scaled"].radius == 0.5
    np.testing.assert_allclose(np.diag(lights["scaled"].light_to_world), [2, 2, 2, 1])


def test_light_selection_by_path_or_name(tmp_path):
    path = ub.save(_build(_all_lights), tmp_path / "l.usda")
    scene = read_scene(path, lights=["rect", "/World/sun"])
    assert [x.name for x in scene.lights] == ["sun", "rect"]
    with pytest.raises(MdiCompError, match=r"--light moon: no UsdLux light with that path or name"):
        read_scene(path, lights=["moon"])
    with pytest.raises(MdiCompError, match="--light /World/off"):
        read_scene(path, lights=["/World/off"])


def test_lights_in_native_instances(tmp_path):
    asset = _build(lambda s: UsdLux.SphereLight.Define(s, "/World/lamp"))
    ub.save(asset, tmp_path / "lamp.usda")

    def build(stage):
        for i in range(2):
            prim = UsdGeom.Xform.Define(stage, f"/World/lamp{i}").GetPrim()
            prim.GetReferences().AddReference("./lamp.usda")
            prim.SetInstanceable(True)

    scene = _scene(tmp_path, build)
    assert [x.path for x in scene.lights] == ["/World/lamp0/lamp", "/World/lamp1/lamp"]
    # One channel and MDI file each: the names that tell them apart.
    assert [x.name for x in scene.lights] == ["lamp0_lamp", "lamp1_lamp"]
    assert [x.name for x in _scene(tmp_path, build, "one.usda",
                                   lights=["/World/lamp1/lamp"]).lights] == \
        ["lamp"]


# ------------------------------------------------------------------------------------------
# Opening stages, warnings


def test_materialx_and_missing_assets_warn_but_read(tmp_path):
    (tmp_path / "mat.mtlx").write_text(
        '<?xml version="1.0"?>\n<materialx version="1.38">\n'
        '  <standard_surface name="SR_red" type="surfaceshader">\n'
        '    <input name="base_color" type="color3" value="0.8, 0.1, 0.1" />\n'
        "  </standard_surface>\n</materialx>\n")
    path = ub.write_usda(tmp_path / "mx.usda", """
(
    subLayers = [@./missing_sub.usda@]
)
def Xform "World" {
    def Scope "mtl" (references = @./mat.mtlx@</MaterialX>) {
    }
    def Scope "mtl2" (references = @./mat.mtlx@</MaterialX>) {
    }
    def Scope "gone" (references = @./missing.mtlx@) {
    }
    def Cube "cube" (prepend apiSchemas = ["MaterialBindingAPI"]) {
        rel material:binding = </World/mtl/Materials/M_red>
    }
    def Shader "tex" {
        uniform token info:id = "UsdUVTexture"
        asset inputs:file = @./no_such_texture.exr@
    }
}
""")
    scene = read_scene(path)
    assert len(scene.triangles) == 12
    mat = [w for w in scene.warnings if "mat.mtlx" in w]
    assert len(mat) == 1 and "1 other use" in mat[0] and ".mtlx" in mat[0]
    assert sum("missing.mtlx" in w for w in scene.warnings) == 1
    assert sum("missing_sub.usda" in w for w in scene.warnings) == 1
    assert len(scene.warnings) == 3
    warnings: list = []
    assert open_stage(path, warnings) is not None
    assert warnings == scene.warnings
    # a stage object (not a path) still reports its composition errors
    assert read_scene(Usd.Stage.Open(path)).warnings == scene.warnings


def test_missing_stage(tmp_path):
    missing = tmp_path / "nope.usda"
    with pytest.raises(MdiCompError, match="stage not found") as info:
        read_scene(str(missing))
    assert str(missing) in str(info.value)


@pytest.mark.parametrize("name, content", [
    ("bad.usda", "this is not usd\n"),
    ("bad.usd", "garbage"),
    ("bad.usdc", "\x00\x01\x02"),
    ("notes.txt", "hello"),
])
def test_unreadable_stage(tmp_path, name, content):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(MdiCompError) as info:
        open_stage(path)
    message = str(info.value)
    assert message.startswith(f"cannot read stage {path}: ")
    assert "\n" not in message


def test_directory_is_not_a_stage(tmp_path):
    with pytest.raises(MdiCompError, match="is a directory"):
        open_stage(tmp_path)


def test_non_finite_points_skipped_with_one_warning(tmp_path):
    def build(stage):
        pts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (np.nan, 0, 0), (0, np.inf, 0)]
        ub.add_mesh(stage, "/World/nan", pts, [3, 3, 3, 4], [0, 1, 2, 0, 2, 3, 0, 1, 4, 0, 5, 2, 3])

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 3  # (0,1,4) and (0,5,2) dropped; the rest of the quad kept
    assert np.isfinite(scene.triangles).all()
    assert scene.warnings == ["/World/nan: 2 triangles with non-finite points skipped"]


def test_bad_topology_and_unsupported_prims_warn(tmp_path):
    def build(stage):
        ub.add_mesh(stage, "/World/short", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [3, 3], [0, 1, 2])
        ub.add_mesh(stage, "/World/oob", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [3, 3],
                    [0, 1, 2, 0, 1, 7])
        curves = UsdGeom.BasisCurves.Define(stage, "/World/hair")
        curves.CreatePointsAttr([(0, 0, 0), (0, 1, 0)])
        curves.CreateCurveVertexCountsAttr([2])

    scene = _scene(tmp_path, build)
    assert scene.prim_paths == ["/World/oob"] and len(scene.triangles) == 1
    text = "\n".join(scene.warnings)
    assert "/World/short: faceVertexCounts" in text
    assert "/World/oob: 1 triangles with out-of-range" in text
    assert "BasisCurves" in text


def test_stage_path_and_empty_scene(tmp_path):
    path = ub.save(ub.new_stage(), tmp_path / "empty.usda")
    scene = read_scene(path)
    assert scene.stage_path == str(tmp_path / "empty.usda")
    assert scene.triangles.shape == (0, 3, 3) and scene.colors.shape == (0, 3)
    assert scene.prim_ids.shape == (0,) and scene.prim_paths == []
    assert scene.lights == [] and scene.camera is None and scene.warnings == []


def test_builders_plane_box_scenes(tmp_path):
    scene = read_scene(ub.plane_box_distant(tmp_path / "d.usda", angle=1.5))
    assert len(scene.triangles) == 2 + 12
    assert scene.camera.path == "/World/camera" and scene.resolution == (64, 48)
    assert [(x.kind, x.name) for x in scene.lights] == [("distant", "sun")]
    assert scene.lights[0].angle == pytest.approx(1.5)
    rect = read_scene(ub.plane_box_rect(tmp_path / "r.usda", width=2.0, height=0.5)).lights[0]
    assert (rect.kind, rect.width, rect.height) == ("rect", 2.0, 0.5)
    np.testing.assert_allclose(-rect.light_to_world[2, :3], [0, -1, 0], atol=1e-9)


def test_point_instancer_inside_native_instances(tmp_path):
    asset = _build(lambda s: (
        _add_instancer(s, "/World/pi", [(0, 0, 0), (2, 0, 0)], ["/World/pi/protos/cube"], [0, 0]),
        UsdGeom.Cube.Define(s, "/World/pi/protos/cube")))
    ub.save(asset, tmp_path / "scatter.usda")

    def build(stage):
        for i in range(2):
            inst = UsdGeom.Xform.Define(stage, f"/World/s{i}")
            inst.AddTranslateOp().Set(Gf.Vec3d(0, 0, 10 * i))
            inst.GetPrim().GetReferences().AddReference("./scatter.usda")
            inst.GetPrim().SetInstanceable(True)

    scene = _scene(tmp_path, build)
    assert len(scene.triangles) == 4 * 12
    assert scene.prim_paths == ["/World/s0/pi/protos/cube", "/World/s1/pi/protos/cube"]
    np.testing.assert_allclose(scene.bounds[1], [3, 1, 11])


def test_point_instancer_bad_proto_index_warns(tmp_path):
    def build(stage):
        _add_instancer(stage, "/World/pi", [(0, 0, 0), (2, 0, 0)], ["/World/pi/cube"], [0, 3])
        UsdGeom.Cube.Define(stage, "/World/pi/cube")
        ub.add_box(stage, "/World/box")

    scene = _scene(tmp_path, build)
    assert scene.prim_paths == ["/World/box"]
    assert len(scene.warnings) == 1
    assert scene.warnings[0].startswith("/World/pi: instancer skipped: ")
