"""What the stage reader makes of USD, checked against pxr where pxr computes it: light linking of
PointInstancers that share a prototype, Capsule_1's tangent caps, concave polygons, lights the
node cannot shadow, ShapingAPI spots, subdivision cages, the time of a read without frames and
lights that emit nothing. Tiny stages, 64x36 renders at --mdi-resolution 128 and --samples 4."""

from __future__ import annotations

import math

import numpy as np
import pytest
import usd_builders as ub
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from mdi_comp.cli.main import main
from mdi_comp.errors import MdiCompError
from mdi_comp.exr import read_flat
from mdi_comp.lights import MAX_HALF_FOV_DEG, light_model
from mdi_comp.scene import EARLIEST_TIME
from mdi_comp.stage import fan_triangulate, read_scene, tessellate_capsule, triangulate

FAST = ["--resolution", "64x36", "--mdi-resolution", "128", "--samples", "4"]


def _render(tmp_path, stage: str, *args) -> dict:
    out = tmp_path / "out.exr"
    assert main([stage, "-o", str(out), *FAST, *args]) == 0
    return read_flat(str(out))[0]


# ------------------------------------------------------------------------------------------
# Light linking of PointInstancers (UsdCollectionAPI decides by the instancer's path)

# An orthographic camera looking down on x in [-12.5, 27.5], a sun travelling +x/-y: a box of
# size 2 at (X, 3, 0) shadows the ground over x in about [X + 1, X + 5].
_TOP_CAMERA = """
    def Camera "cam" {
        token projection = "orthographic"
        float horizontalAperture = 400
        float verticalAperture = 225
        float2 clippingRange = (1, 100)
        double3 xformOp:translate = (7.5, 20, 0)
        float xformOp:rotateX = -90
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:rotateX"]
    }
"""
_SUN = """
    def DistantLight "sun" {
        float inputs:angle = 0.5
        %s
        matrix4d xformOp:transform = ((0, 0, 1, 0), (0.70710678, 0.70710678, 0, 0),
                                      (-0.70710678, 0.70710678, 0, 0), (0, 0, 0, 1))
        uniform token[] xformOpOrder = ["xformOp:transform"]
    }
"""


def _shared_prototype_stage(path, link: str = "") -> str:
    """piA and piB instance /Protos/box (outside both); piC its own /World/piC/P/box; the
    nested /World/outer instances /World/outer/row (inside it), which instances /Protos/box."""
    return ub.write_usda(path, """
def Xform "Protos" {
    def Cube "box" {
        double size = 2
    }
}
def Xform "World" {
    def PointInstancer "piA" {
        rel prototypes = </Protos/box>
        int[] protoIndices = [0]
        point3f[] positions = [(-5, 3, 0)]
    }
    def PointInstancer "piB" {
        rel prototypes = </Protos/box>
        int[] protoIndices = [0]
        point3f[] positions = [(8, 3, 0)]
    }
    def PointInstancer "piC" {
        rel prototypes = </World/piC/P/box>
        int[] protoIndices = [0]
        point3f[] positions = [(14, 3, 0)]
        def Scope "P" {
            def Cube "box" {
                double size = 2
            }
        }
    }
    def PointInstancer "outer" {
        rel prototypes = </World/outer/row>
        int[] protoIndices = [0]
        point3f[] positions = [(20, 0, 0)]
        def PointInstancer "row" {
            rel prototypes = </Protos/box>
            int[] protoIndices = [0]
            point3f[] positions = [(0, 3, 0)]
        }
    }
    def Cube "ground" {
        double size = 1
        float3 xformOp:scale = (80, 0.1, 20)
        uniform token[] xformOpOrder = ["xformOp:scale"]
    }
""" + _TOP_CAMERA + _SUN % link + "}\n")


_INSTANCERS = {"/World/piA": -5.0, "/World/piB": 8.0, "/World/piC": 14.0,
               "/World/outer": 20.0}


def _casting_x(scene, light) -> set[float]:
    """The x of the instanced boxes (size 2) that still cast for ``light``."""
    keep = ~np.isin(scene.prim_ids, np.asarray(light.shadow_excluded, np.int64))
    boxes = keep & (scene.prim_ids != scene.prim_paths.index("/World/ground"))
    centres = scene.triangles[boxes].astype(np.float64).mean(axis=1)[:, 0]
    return {x for x in _INSTANCERS.values() if np.any(np.abs(centres - x) <= 1.0 + 1e-6)}


@pytest.mark.parametrize("link", [
    "rel collection:shadowLink:excludes = [</World/piA>, </World/outer>]",
    "uniform bool collection:shadowLink:includeRoot = 0\n"
    "        rel collection:shadowLink:includes = [</World/piB>, </World/piC>]",
    "rel collection:shadowLink:excludes = </Protos/box>",  # not an instancer: links nothing
    "",
])
def test_instancers_sharing_a_prototype_are_linked_by_their_own_paths(tmp_path, link):
    path = _shared_prototype_stage(tmp_path / "pi.usda", link)
    scene = read_scene(path)
    light = scene.lights[0]
    # What pxr decides for each instancer prim (its instances cast as it is in or out).
    stage = Usd.Stage.Open(path)
    query = UsdLux.LightAPI(stage.GetPrimAtPath("/World/sun")) \
        .GetShadowLinkCollectionAPI().ComputeMembershipQuery()
    expected = {x for p, x in _INSTANCERS.items() if query.IsPathIncluded(Sdf.Path(p))}
    assert _casting_x(scene, light) == expected
    # The shared prototype has one entry per instancer that draws it, linked by that instancer.
    entries = list(zip(scene.prim_paths, scene.prim_link_paths, strict=True))
    assert sorted(e for e in entries if e[0] == "/Protos/box") == [
        ("/Protos/box", "/World/outer/row"), ("/Protos/box", "/World/piA"),
        ("/Protos/box", "/World/piB")]
    assert ("/World/piC/P/box", "/World/piC/P/box") in entries


def test_excluded_instancer_casts_no_shadow_in_the_render(tmp_path):
    def shadow_under(channels, x):  # ground columns x + 2 .. x + 4, the middle rows
        col = [int((v + 12.5) / 40 * 64) for v in (x + 2, x + 4)]
        return float(channels["shadow.sun"][15:21, col[0]:col[1] + 1].mean())

    for link in ("rel collection:shadowLink:excludes = </World/piA>",
                 "uniform bool collection:shadowLink:includeRoot = 0\n"
                 "        rel collection:shadowLink:includes = </World/piB>"):
        channels = _render(tmp_path, _shared_prototype_stage(tmp_path / "pi.usda", link))
        assert shadow_under(channels, -5.0) < 0.02, link  # was shadowed: linked by /Protos/box
        assert shadow_under(channels, 8.0) > 0.3, link
    channels = _render(tmp_path, _shared_prototype_stage(tmp_path / "all.usda"))
    assert shadow_under(channels, -5.0) > 0.3 and shadow_under(channels, 8.0) > 0.3


# ------------------------------------------------------------------------------------------
# Capsule_1: end spheres tangent to the cone (pxr's GeomUtilCapsuleMeshGenerator)


def _tangent_capsule_support(height, rb, rt, dirs):
    """Support function of the convex hull of the two end spheres (the capsule), along +Z."""
    s = (rb - rt) / height
    c0, c1 = -s * rb - height / 2, -s * rt + height / 2
    r0, r1 = rb * math.hypot(1, s), rt * math.hypot(1, s)
    return np.maximum(dirs[:, 2] * c0 + r0, dirs[:, 2] * c1 + r1)


@pytest.mark.parametrize("rb, rt, axis", [(1.0, 0.25, "Z"), (0.25, 1.0, "Y"), (0.6, 0.5, "X")])
def test_capsule_1_caps_are_tangent_to_the_cone_as_pxr_builds_them(tmp_path, rb, rt, axis):
    stage = ub.new_stage()
    cap = UsdGeom.Capsule_1.Define(stage, "/World/cap")
    cap.CreateHeightAttr(2.0)
    cap.CreateRadiusBottomAttr(rb)
    cap.CreateRadiusTopAttr(rt)
    cap.CreateAxisAttr(axis)
    path = ub.save(stage, tmp_path / "cap.usda")
    scene = read_scene(path)
    pts = scene.triangles.reshape(-1, 3).astype(np.float64)
    usd = Usd.Stage.Open(path)
    extent = UsdGeom.Boundable.ComputeExtentFromPlugins(
        UsdGeom.Boundable(usd.GetPrimAtPath("/World/cap")), Usd.TimeCode.Default())
    k = "XYZ".index(axis)
    # Along the axis the poles are exact; across it the 64 sides and 12 rings a cap fall short of
    # the largest circle by at most 1 - cos(pi / 24).
    np.testing.assert_allclose([pts[:, k].min(), pts[:, k].max()],
                               [extent[0][k], extent[1][k]], atol=1e-5)
    across = max(abs(extent[0][j]) for j in range(3) if j != k)
    assert across * (1 - 0.009) <= np.abs(np.delete(pts, k, axis=1)).max() <= across + 1e-5
    # Every direction: within 1 % of the radius of the hull of the two spheres.
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    local = np.roll(pts, 2 - k, axis=1)  # the capsule's axis as +Z (a cyclic permutation)
    support = (local @ dirs.T).max(axis=0)
    truth = _tangent_capsule_support(2.0, rb, rt, dirs)
    assert np.abs(support - truth).max() <= 0.01 * max(rb, rt)


def test_capsule_with_equal_radii_is_unchanged():
    a, b = tessellate_capsule(1.5, 0.4), tessellate_capsule(1.5, 0.4, 0.4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[0][:, 2].max() == pytest.approx(0.75 + 0.4) and a[0][:, 2].min() == -(0.75 + 0.4)


# ------------------------------------------------------------------------------------------
# Concave polygons


def _area(tris: np.ndarray) -> float:
    t = np.asarray(tris, np.float64)
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]),
                                      axis=1).sum())


def _covers(tris: np.ndarray, q) -> bool:
    """Whether a point of the z = const plane is in one of the triangles (XY)."""
    for a, b, c in np.asarray(tris, np.float64)[:, :, :2]:
        d = [(p2[0] - p1[0]) * (q[1] - p1[1]) - (p2[1] - p1[1]) * (q[0] - p1[0])
             for p1, p2 in ((a, b), (b, c), (c, a))]
        if min(d) >= 0 or max(d) <= 0:
            return True
    return False


# An L hexagon of area 3 whose fan corner (1) is convex, a dart quad (reflex corner 1, area 1),
# an arrow heptagon, a convex pentagon and a hole.
_L = [(2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0), (0, 0, 0)]
_DART = [(0, 0, 5), (1, 1, 5), (2, 0, 5), (1, 3, 5)]
_ARROW = [(0, 0, 9), (3, 0, 9), (3, -1, 9), (5, 1, 9), (3, 3, 9), (3, 2, 9), (0, 2, 9)]


def test_concave_polygons_are_ear_clipped_convex_ones_keep_their_fan(tmp_path):
    def build(stage):
        ub.add_mesh(stage, "/World/L", _L, [6], [1, 2, 3, 4, 5, 0])
        ub.add_mesh(stage, "/World/dart", _DART, [4], [0, 1, 2, 3])
        ub.add_mesh(stage, "/World/arrow", _ARROW, [7], list(range(7)))
        pentagon = [(0, 0, 12), (2, 0, 12), (3, 1, 12), (1, 3, 12), (-1, 1, 12)]
        ub.add_mesh(stage, "/World/convex", pentagon, [5], range(5))
        mesh = ub.add_mesh(stage, "/World/holed", _L + [(3, 0, 0), (3, 1, 0)], [6, 4],
                           [1, 2, 3, 4, 5, 0, 0, 6, 7, 1])
        mesh.CreateHoleIndicesAttr([1])

    scene = read_scene(ub.save(_built(build), tmp_path / "m.usda"))
    tris = {p: scene.triangles[scene.prim_ids == i] for i, p in enumerate(scene.prim_paths)}
    assert _area(tris["/World/L"]) == pytest.approx(3.0)  # the fan covered 4
    assert not _covers(tris["/World/L"], (1.5, 1.5)) and _covers(tris["/World/L"], (0.5, 0.5))
    assert _area(tris["/World/dart"]) == pytest.approx(2.0)
    assert not _covers(tris["/World/dart"], (1.0, 0.5))  # the notch
    assert _area(tris["/World/arrow"]) == pytest.approx(10.0)
    assert not _covers(tris["/World/arrow"], (2.0, -0.5))  # under the shaft, in the fan
    assert _area(tris["/World/holed"]) == pytest.approx(3.0) and len(tris["/World/holed"]) == 4
    # Winding kept: every triangle faces the polygon's way (+Z here).
    for t in tris.values():
        t = t.astype(np.float64)
        assert (np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])[:, 2] > 0).all()
    pts = np.asarray([(0, 0, 12), (2, 0, 12), (3, 1, 12), (1, 3, 12), (-1, 1, 12)], np.float32)
    fan = fan_triangulate([5])[0]
    np.testing.assert_array_equal(tris["/World/convex"], pts[fan])  # unchanged
    assert scene.warnings == []


def _built(build):
    stage = ub.new_stage()
    build(stage)
    return stage


def test_triangulate_keeps_fans_that_lie_in_their_face():
    # A dart whose fan corner is the reflex one: its fan is already right, and kept.
    pts = np.array([(1, 1, 0), (2, 0, 0), (1, 3, 0), (0, 0, 0)], float)
    corners, faces = triangulate(pts, [4], [0, 1, 2, 3])
    np.testing.assert_array_equal(corners, fan_triangulate([4])[0])
    # A bent (non-planar) convex quad and a quad with a point on its diagonal: fans kept.
    bent = np.array([(0, 0, 0), (1, 0, 0.8), (1, 1, 0), (0, 1, 0.8)], float)
    flat = np.array([(0, 0, 0), (1, 0, 0), (2, 0, 0), (1, 1, 0)], float)
    for p in (bent, flat):
        np.testing.assert_array_equal(triangulate(p, [4], [0, 1, 2, 3])[0], [[0, 1, 2], [0, 2, 3]])
    # Out-of-range indices and NaN points keep their fans (they are skipped later).
    np.testing.assert_array_equal(triangulate(pts, [4], [0, 1, 9, 3])[0], [[0, 1, 2], [0, 2, 3]])
    nan = pts.copy()
    nan[2] = np.nan
    np.testing.assert_array_equal(triangulate(nan, [4], [3, 0, 1, 2])[0], [[0, 1, 2], [0, 2, 3]])


# ------------------------------------------------------------------------------------------
# Lights the node does not shadow


_DROPPED_LIGHTS = """
def Xform "World" {
    def Cube "ground" {
        double size = 1
        float3 xformOp:scale = (60, 0.1, 20)
        uniform token[] xformOpOrder = ["xformOp:scale"]
    }
    def CylinderLight "tube" {
        float inputs:length = 4
        double3 xformOp:translate = (0, 8, 0)
        uniform token[] xformOpOrder = ["xformOp:translate"]
    }
    def DomeLight "dome" {
    }
    def Xform "off" {
        token visibility = "invisible"
        def PortalLight "portal" {
        }
    }
    def Mesh "panel" (prepend apiSchemas = ["MeshLightAPI"]) {
        point3f[] points = [(-1, 10, -1), (1, 10, -1), (1, 10, 1), (-1, 10, 1)]
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        uniform token subdivisionScheme = "none"
    }
    def PointInstancer "lamps" {
        rel prototypes = </World/lamps/P/lamp>
        int[] protoIndices = [0, 0]
        point3f[] positions = [(5, 6, 0), (10, 6, 0)]
        def Scope "P" {
            def Xform "lamp" {
                def SphereLight "bulb" {
                    float inputs:radius = 0.3
                }
            }
        }
    }
""" + _TOP_CAMERA + _SUN % "" + "}\n"


def test_lights_without_a_channel_are_named_once_each(tmp_path):
    path = ub.write_usda(tmp_path / "lights.usda", _DROPPED_LIGHTS)
    scene = read_scene(path)
    assert [x.path for x in scene.lights] == ["/World/sun"]
    lines = [w for w in scene.warnings if "gets no shadow channel" in w]
    why = "not a light kind the node casts shadows for"
    assert lines == [
        f"/World/tube: CylinderLight gets no shadow channel: {why} (DistantLight, RectLight, "
        "SphereLight, DiskLight)",
        f"/World/dome: DomeLight gets no shadow channel: {why} (DistantLight, RectLight, "
        "SphereLight, DiskLight)",
        f"/World/panel: Mesh with MeshLightAPI gets no shadow channel: {why} (DistantLight, "
        "RectLight, SphereLight, DiskLight); it still casts shadows as geometry",
        "/World/lamps/P/lamp/bulb: SphereLight gets no shadow channel: it is inside the "
        "prototypes of PointInstancer /World/lamps",
    ]  # the invisible portal emits nothing: not named
    assert "/World/panel" in scene.prim_paths
    # Lights chosen by name: the others are left out on purpose, and not named.
    named = read_scene(path, lights=["sun"])
    assert not [w for w in named.warnings if "gets no shadow channel" in w]
    with pytest.raises(MdiCompError, match=r"^--light tube: /World/tube is a CylinderLight, "
                                           "not a light kind the node casts shadows for"):
        read_scene(path, lights=["tube"])
    channels = _render(tmp_path, path)
    assert set(channels) == {"A", "shadow.sun"}


# ------------------------------------------------------------------------------------------
# ShapingAPI spots


def _spot_stage(path, street_x: float, street_length: float, cone=50.0, softness=None):
    """A spot 10 up at x = 6, straight down, next to a box at the origin: its cone lights the
    box's shadow on the street (x in about [-4, -1]). A long street puts the scene's centre
    ~84 degrees off the spot's axis."""
    stage = ub.new_stage()
    street = UsdGeom.Cube.Define(stage, "/World/street")
    street.CreateSizeAttr(1.0)
    street.AddTranslateOp().Set(Gf.Vec3d(street_x, 0, 0))
    street.AddScaleOp().Set(Gf.Vec3f(street_length, 0.1, 10))
    ub.add_box(stage, "/World/box", center=(0, 2, 0), size=2.0)
    ub.add_spot_light(stage, "/World/spot", center=(6, 10, 0), radius=0.2, cone_angle=cone,
                      softness=softness)
    ub.add_camera(stage, "/World/cam", (0, 20, 0), (0, 0, 0), hap=200, vap=112.5,
                  clipping=(1, 100), up=(0, 0, -1), projection="orthographic")
    return ub.save(stage, path)


def _box_shadow(channels) -> float:
    """Mean shadow.spot over street x in [-3.5, -1.5], z in [-0.8, 0.8] (the box's umbra)."""
    c0, c1 = int((-3.5 + 10) / 20 * 64), int((-1.5 + 10) / 20 * 64)
    r0, r1 = int((-0.8 + 5.625) / 11.25 * 36), int((0.8 + 5.625) / 11.25 * 36)
    return float(channels["shadow.spot"][r0:r1, c0:c1].mean())


def test_spot_mdi_looks_down_its_cone_wherever_the_scene_lies(tmp_path):
    short = _render(tmp_path, _spot_stage(tmp_path / "short.usda", 0.0, 20.0))
    long_ = _render(tmp_path, _spot_stage(tmp_path / "long.usda", 95.0, 210.0))
    assert _box_shadow(short) > 0.9
    assert _box_shadow(long_) > 0.95  # was 0: the MDI looked at the street's far centre


def test_spot_model_axis_and_field_of_view(tmp_path):
    scene = read_scene(_spot_stage(tmp_path / "s.usda", 95.0, 210.0, cone=30.0, softness=0.5))
    spot = scene.lights[0]
    assert (spot.cone_angle, spot.cone_softness) == (30.0, 0.5)
    far_centre = np.array([95.0, 0.0, 0.0])
    model = light_model(spot, far_centre)
    np.testing.assert_allclose(model.frame[2], [0, 1, 0], atol=1e-9)  # looks down -Z: -Y
    assert model.tan_half_fov == pytest.approx(math.tan(math.radians(45.0)))  # 30 (1 + 0.5)
    # Unshaped (the fallback 90 degrees): aimed at the scene's centre as before.
    spot.cone_angle = 90.0
    model = light_model(spot, far_centre)
    to_centre = (far_centre - model.origin) / np.linalg.norm(far_centre - model.origin)
    np.testing.assert_allclose(-model.frame[2], to_centre, atol=1e-12)
    assert model.tan_half_fov == pytest.approx(math.tan(math.radians(MAX_HALF_FOV_DEG)))


def test_bad_cone_angle_is_refused_with_its_attribute(tmp_path):
    stage = ub.new_stage()
    spot = ub.add_spot_light(stage, "/World/spot")
    spot.GetPrim().GetAttribute("inputs:shaping:cone:angle").Set(float("nan"))
    path = ub.save(stage, tmp_path / "bad.usda")
    with pytest.raises(MdiCompError, match=r"/World/spot: inputs:shaping:cone:angle nan: "
                                           "must be finite"):
        read_scene(path)


# ------------------------------------------------------------------------------------------
# Subdivision cages, the time of a read without frames, dark lights


def test_meshes_read_as_their_cage_warn_once_per_stage(tmp_path):
    def build(stage):
        for i, scheme in enumerate(("catmullClark", "loop", "none")):
            points, counts, indices = ub.box_mesh_data(center=(3 * i, 0, 0))
            ub.add_mesh(stage, f"/World/m{i}", points, counts, indices, subdivision=scheme)
        # No scheme authored: USD's fallback, catmullClark (most exported meshes).
        mesh = UsdGeom.Mesh.Define(stage, "/World/fallback")
        mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
        mesh.CreateFaceVertexCountsAttr([3])
        mesh.CreateFaceVertexIndicesAttr([0, 1, 2])

    path = ub.save(_built(build), tmp_path / "cages.usda")
    lines = [w for w in read_scene(path).warnings if "control cage" in w]
    assert lines == ["3 meshes with a subdivisionScheme (e.g. /World/fallback) read as their "
                     "control cage: --refine N subdivides them N levels"]
    assert not [w for w in read_scene(path, refine=1).warnings if "control cage" in w]


def test_the_time_of_a_read_without_frames_is_the_earliest(tmp_path):
    stage = ub.new_stage()
    stage.SetStartTimeCode(1001)
    op = UsdGeom.Xform.Define(stage, "/World/x").AddTranslateOp()
    op.Set(Gf.Vec3d(0, 0, 0))
    op.Set(Gf.Vec3d(5, 0, 0), 1001.0)
    ub.add_box(stage, "/World/x/box")
    path = ub.save(stage, tmp_path / "t.usda")
    scene = read_scene(path)
    assert scene.time == EARLIEST_TIME == Usd.TimeCode.EarliestTime().GetValue()
    assert scene.bounds[0][0] == pytest.approx(4.5)  # the first sample, as usdrecord reads it
    assert read_scene(path, time=1001).time == 1001.0


def test_lights_that_emit_nothing_warn_and_keep_their_channel(tmp_path):
    def build(stage):
        ub.add_box(stage, "/World/box")
        UsdLux.LightAPI(ub.add_distant_light(stage, "/World/off")).CreateIntensityAttr(0.0)
        dim = UsdLux.LightAPI(ub.add_sphere_light(stage, "/World/dim"))
        dim.CreateExposureAttr(-300.0)  # 2 ** -300 is 0 in a renderer's float
        UsdLux.LightAPI(ub.add_rect_light(stage, "/World/lit")).CreateExposureAttr(-3.0)
        hidden = ub.add_distant_light(stage, "/World/unshadowed", shadow_enable=False)
        UsdLux.LightAPI(hidden).CreateIntensityAttr(0.0)

    scene = read_scene(ub.save(_built(build), tmp_path / "dark.usda"))
    assert [x.name for x in scene.lights] == ["off", "dim", "lit", "unshadowed"]
    lines = [w for w in scene.warnings if "emits nothing" in w]
    assert lines == [
        "/World/off: inputs:intensity 0 (exposure 0): the light emits nothing; its shadow "
        "channel is written anyway",
        "/World/dim: inputs:intensity 1 (exposure -300): the light emits nothing; its shadow "
        "channel is written anyway",
    ]
