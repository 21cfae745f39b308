"""How much of USD the stage reader honours: geometry (tessellation, holes, handedness,
subdivision, purpose, visibility, activation, instancing), lights (ShadowAPI, light linking),
cameras and render settings (conform policies), time samples and unreadable content."""

from __future__ import annotations

import numpy as np
import pytest
import usd_builders as ub
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from mdi_comp.camera import CONFORM_POLICIES, conform_window, make_view
from mdi_comp.errors import MdiCompError
from mdi_comp.scene import EARLIEST_TIME
from mdi_comp.stage import catmull_clark, read_render_settings, read_scene, subdivide

SILHOUETTE_TOLERANCE = 0.005  # of the radius


def _scene(tmp_path, build, name="s.usda", **kwargs):
    stage = ub.new_stage()
    build(stage)
    return read_scene(ub.save(stage, tmp_path / name), **kwargs)


def _saved(tmp_path, build, name="s.usda") -> str:
    stage = ub.new_stage()
    build(stage)
    return ub.save(stage, tmp_path / name)


def _by_path(scene) -> dict:
    return {p: scene.triangles[scene.prim_ids == i].astype(np.float64)
            for i, p in enumerate(scene.prim_paths)}


def _signed_volume(tris: np.ndarray) -> float:
    t = np.asarray(tris, np.float64)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def _directions(n: int = 4000) -> np.ndarray:
    """Fibonacci points on the unit sphere."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5 ** 0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


# ------------------------------------------------------------------------------------------
# Implicit gprims: the tessellation's outline is within 0.5 % of the radius from every side


def _support(tris: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Support function of the triangles' points: the extent of their shadow along each dir."""
    return (tris.reshape(-1, 3) @ dirs.T).max(axis=0)


def _cylinder(stage):
    cyl = UsdGeom.Cylinder.Define(stage, "/World/g")
    cyl.CreateRadiusAttr(1.5)
    cyl.CreateHeightAttr(3.0)


@pytest.mark.parametrize("make, exact, radius", [
    (lambda s: UsdGeom.Sphere.Define(s, "/World/g").CreateRadiusAttr(2.0),
     lambda u: 2.0 * np.ones(len(u)), 2.0),
    (_cylinder, lambda u: 1.5 * np.hypot(u[:, 0], u[:, 1]) + 1.5 * np.abs(u[:, 2]), 1.5),
    (lambda s: UsdGeom.Cone.Define(s, "/World/g"),  # radius 1, height 2, apex +Z
     lambda u: np.maximum(u[:, 2], -u[:, 2] + np.hypot(u[:, 0], u[:, 1])), 1.0),
    (lambda s: UsdGeom.Capsule.Define(s, "/World/g"),  # radius 0.5, height 1
     lambda u: 0.5 * np.abs(u[:, 2]) + 0.5, 0.5),
], ids=["sphere", "cylinder", "cone", "capsule"])
def test_round_gprim_silhouettes_deviate_under_half_a_percent(tmp_path, make, exact, radius):
    scene = _scene(tmp_path, make)
    dirs = _directions()
    deviation = exact(dirs) - _support(scene.triangles.astype(np.float64), dirs)
    assert deviation.max() < SILHOUETTE_TOLERANCE * radius
    assert deviation.min() > -1e-5  # inscribed: never larger than the true shape


# ------------------------------------------------------------------------------------------
# Meshes: holes, handedness


def _reversed_box(stage, path, left=True, xform=None):
    points, counts, indices = ub.box_mesh_data(size=2.0)
    quads = np.asarray(indices).reshape(-1, 4)[:, ::-1].ravel()  # wound inwards ...
    mesh = ub.add_mesh(stage, path, points, counts, quads, xform=xform)
    if left:
        mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)  # ... which leftHanded undoes
    return mesh


def test_left_handed_meshes_are_wound_outwards(tmp_path):
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    mirror[3, :3] = (5.0, 0.0, 0.0)

    def build(stage):
        _reversed_box(stage, "/World/left")
        _reversed_box(stage, "/World/right_inside_out", left=False)
        ub.add_box(stage, "/World/mirrored", size=2.0, xform=mirror)  # det < 0: flipped back
        _reversed_box(stage, "/World/left_mirrored", xform=mirror)

    tris = _by_path(_scene(tmp_path, build))
    assert _signed_volume(tris["/World/left"]) == pytest.approx(8.0)
    assert _signed_volume(tris["/World/right_inside_out"]) == pytest.approx(-8.0)
    assert _signed_volume(tris["/World/mirrored"]) == pytest.approx(8.0)
    assert _signed_volume(tris["/World/left_mirrored"]) == pytest.approx(8.0)


def test_hole_indices_out_of_range_are_ignored(tmp_path):
    def build(stage):
        ub.add_box(stage, "/World/box").CreateHoleIndicesAttr([1, 4, 99, -3])

    assert len(_scene(tmp_path, build).triangles) == 8


# ------------------------------------------------------------------------------------------
# Subdivision


def _cc_box(stage, path="/World/box", scheme="catmullClark", holes=None):
    points, counts, indices = ub.box_mesh_data(size=2.0)
    mesh = ub.add_mesh(stage, path, points, counts, indices, subdivision=scheme)
    if holes is not None:
        mesh.CreateHoleIndicesAttr(holes)
    return mesh


def test_cage_by_default_refined_on_request(tmp_path):
    path = _saved(tmp_path, _cc_box)
    cage = read_scene(path)
    assert len(cage.triangles) == 12
    once = read_scene(path, refine=1)
    assert len(once.triangles) == 6 * 4 * 2
    pts = np.unique(once.triangles.reshape(-1, 3).round(6), axis=0)
    # cube corners (+-1) move to +-5/9, edge points to +-3/4, face points stay at the faces
    assert len(pts) == 8 + 12 + 6
    assert (np.abs(pts).max(axis=1) > 0.5).all() and np.abs(pts).max() == pytest.approx(1.0)
    assert any(np.allclose(p, [5 / 9] * 3, atol=1e-6) for p in pts)
    assert any(np.allclose(p, [0.0, 0.75, 0.75], atol=1e-6) for p in pts)
    twice = read_scene(path, refine=2)
    assert len(twice.triangles) == 6 * 16 * 2
    volumes = [_signed_volume(s.triangles) for s in (cage, once, twice)]
    assert volumes[0] == pytest.approx(8.0) and volumes[0] > volumes[1] > volumes[2] > 2.5
    assert twice.prim_paths == ["/World/box"] and twice.warnings == []


def test_scheme_none_is_never_refined(tmp_path):
    path = _saved(tmp_path, lambda s: _cc_box(s, scheme="none"))
    assert len(read_scene(path, refine=3).triangles) == 12


def test_refined_holes_and_face_colours_follow_their_faces(tmp_path):
    def build(stage):
        mesh = _cc_box(stage, holes=[0])
        colors = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (0, 1, 1), (1, 0, 1)]
        ub.set_color(mesh, colors, "uniform")

    scene = _scene(tmp_path, build, refine=2)
    assert len(scene.triangles) == 5 * 16 * 2
    colors, counts = np.unique(scene.colors, axis=0, return_counts=True)
    assert len(colors) == 5 and (counts == 32).all()
    assert not any(np.allclose(c, (1, 0, 0)) for c in colors)  # face 0 is the hole


def test_loop_and_bilinear_schemes(tmp_path):
    octa = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    tris = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]

    def build(stage):
        ub.add_mesh(stage, "/World/octa", octa, [3] * 8, np.ravel(tris), subdivision="loop")
        _cc_box(stage, "/World/flat", scheme="bilinear")
        _cc_box(stage, "/World/quads_as_loop", scheme="loop")

    scene = _scene(tmp_path, build, refine=1)
    by = _by_path(scene)
    assert len(by["/World/octa"]) == 32
    pts = by["/World/octa"].reshape(-1, 3)
    beta = (0.625 - 0.375 ** 2) / 4  # Loop's weight for valence 4
    assert np.isclose(pts[:, 0].max(), 1.0 - 4.0 * beta)
    assert np.isclose(np.abs(pts).sum(axis=1).max(), 0.75)  # edge point 3/8 (a + b)
    assert _signed_volume(by["/World/octa"]) > 0
    flat = by["/World/flat"].reshape(-1, 3)
    np.testing.assert_allclose(np.abs(flat).max(axis=1), 1.0)  # stays on the cube
    assert _signed_volume(by["/World/flat"]) == pytest.approx(8.0)
    assert len(by["/World/quads_as_loop"]) == 48
    assert any("loop subdivision needs triangles" in w for w in scene.warnings)


def test_catmull_clark_reproduces_bicubic_b_splines_inside():
    n = 7
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    points = np.stack([x.ravel(), y.ravel(), (x ** 2 + y ** 2).ravel()], axis=1)
    quads = [(j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i)
             for j in range(n - 1) for i in range(n - 1)]
    new, counts, indices, parents = catmull_clark(points, np.full(len(quads), 4),
                                                  np.ravel(quads))
    assert len(counts) == 4 * len(quads) and len(parents) == len(counts)
    inside = (new[:, 0] > 0) & (new[:, 0] < n - 1) & (new[:, 1] > 0) & (new[:, 1] < n - 1)
    # uniform cubic B-splines of samples of x^2 give x^2 + 1/4 at the refined knots
    np.testing.assert_allclose(new[inside, 2], new[inside, 0] ** 2 + new[inside, 1] ** 2 + 0.5)
    # the boundary follows the B-spline rule too, the corners stay put (edgeAndCorner)
    assert np.allclose(new[0], points[0])


def test_boundary_interpolation_edge_only_moves_corners(tmp_path):
    quad = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]

    def build(stage):
        ub.add_mesh(stage, "/World/corner", quad, [4], [0, 1, 2, 3], subdivision="catmullClark")
        smooth = ub.add_mesh(stage, "/World/smooth", quad, [4], [0, 1, 2, 3],
                             subdivision="catmullClark")
        smooth.CreateInterpolateBoundaryAttr(UsdGeom.Tokens.edgeOnly)

    by = _by_path(_scene(tmp_path, build, refine=1))

    def nearest_origin(tris):
        pts = tris.reshape(-1, 3)
        return pts[np.argmin(np.linalg.norm(pts, axis=1))]

    np.testing.assert_allclose(nearest_origin(by["/World/corner"]), [0, 0, 0])
    np.testing.assert_allclose(nearest_origin(by["/World/smooth"]), [0.125, 0.125, 0])


def test_subdivide_drops_degenerate_faces_and_keeps_parents(tmp_path):
    pts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    _, counts, _, parents = subdivide(pts, [2, 4], [0, 1, 0, 1, 2, 3], 2)
    assert len(counts) == 16 and set(parents) == {1}
    with pytest.raises(MdiCompError, match="--refine -1"):
        read_scene(ub.save(ub.new_stage(), tmp_path / "s.usda"), refine=-1)


# ------------------------------------------------------------------------------------------
# Purpose, visibility, activation: the same answer as USD's Compute* functions


def test_computed_purpose_and_visibility_match_usd(tmp_path):
    layout = [("/World/guide", "guide"), ("/World/guide/render", "render"),
              ("/World/guide/plain", None), ("/World/render", "render"),
              ("/World/render/proxy", "proxy"), ("/World/render/plain", None),
              ("/World/plain", None), ("/World/plain/default", "default")]

    def build(stage):
        for path, purpose in layout:
            xf = UsdGeom.Xform.Define(stage, path)
            if purpose:
                xf.CreatePurposeAttr(purpose)
            ub.add_box(stage, f"{path}/box")
        vis = UsdGeom.Imageable(stage.GetPrimAtPath("/World/plain")).CreateVisibilityAttr()
        vis.Set(UsdGeom.Tokens.inherited, 1.0)
        vis.Set(UsdGeom.Tokens.invisible, 2.0)
        inner = UsdGeom.Imageable(stage.GetPrimAtPath("/World/render/plain/box"))
        inner.CreateVisibilityAttr().Set(UsdGeom.Tokens.invisible, 3.0)

    path = _saved(tmp_path, build)
    stage = Usd.Stage.Open(path)
    for t in (1.0, 2.0, 3.0):
        expected = sorted(
            str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
            and UsdGeom.Imageable(p).ComputePurpose() in ("default", "render")
            and UsdGeom.Imageable(p).ComputeVisibility(t) != UsdGeom.Tokens.invisible)
        assert sorted(read_scene(path, time=t).prim_paths) == expected, t
    assert "/World/guide/render/box" in read_scene(path, time=1).prim_paths


def test_inactive_prims_are_skipped(tmp_path):
    def build(stage):
        ub.add_box(stage, "/World/on")
        ub.add_box(stage, "/World/off").GetPrim().SetActive(False)
        ub.add_box(stage, "/World/group/child")
        stage.GetPrimAtPath("/World/group").SetActive(False)
        ub.add_sphere_light(stage, "/World/lamp").GetPrim().SetActive(False)

    scene = _scene(tmp_path, build)
    assert scene.prim_paths == ["/World/on"] and scene.lights == []


# ------------------------------------------------------------------------------------------
# Instancing


def test_nested_point_instancers_with_invisible_ids(tmp_path):
    def build(stage):
        ub.add_point_instancer(stage, "/World/outer", [(0, 0, 0), (0, 0, 10), (0, 0, 20)],
                               ["/World/outer/row"], [0, 0, 0], invisible=[1])
        inner = ub.add_point_instancer(stage, "/World/outer/row",
                                       [(0, 0, 0), (2, 0, 0), (4, 0, 0)],
                                       ["/World/outer/row/box"], [0, 0, 0])
        ids = inner.CreateInvisibleIdsAttr()
        ids.Set([2], 1.0)
        ids.Set([0, 2], 2.0)
        ub.add_box(stage, "/World/outer/row/box", size=1.0)

    path = _saved(tmp_path, build)
    for t, xs in ((1, (0, 2)), (2, (2,))):
        scene = read_scene(path, time=t)
        centers = np.unique(scene.triangles.reshape(-1, 36, 3).mean(axis=1).round(4), axis=0)
        expected = sorted((x, 0.0, z) for z in (0.0, 20.0) for x in xs)
        np.testing.assert_allclose(sorted(map(tuple, centers)), expected, atol=1e-4)


def test_native_instances_of_a_hidden_and_a_guide_child(tmp_path):
    def asset(stage):
        ub.add_box(stage, "/World/body")
        UsdGeom.Imageable(ub.add_box(stage, "/World/hidden")).MakeInvisible()
        ub.add_box(stage, "/World/guide").CreatePurposeAttr("guide")

    asset_path = _saved(tmp_path, asset, "asset.usda")

    def build(stage):
        for i in range(3):
            prim = UsdGeom.Xform.Define(stage, f"/World/i{i}").GetPrim()
            prim.GetReferences().AddReference(asset_path)
            prim.SetInstanceable(True)

    scene = _scene(tmp_path, build)
    assert scene.prim_paths == [f"/World/i{i}/body" for i in range(3)]
    assert len(Usd.Stage.Open(scene.stage_path).GetPrototypes()) == 1


# ------------------------------------------------------------------------------------------
# Lights


def _linking_stage(stage):
    ub.add_box(stage, "/World/a")
    ub.add_box(stage, "/World/grp/b")
    ub.add_box(stage, "/World/grp/c")
    ub.add_distant_light(stage, "/World/all")
    no_grp = UsdLux.LightAPI(ub.add_distant_light(stage, "/World/no_grp"))
    coll = no_grp.GetShadowLinkCollectionAPI()
    coll.CreateExcludesRel().AddTarget("/World/grp")
    only = UsdLux.LightAPI(ub.add_distant_light(stage, "/World/only_a"))
    coll = only.GetShadowLinkCollectionAPI()
    coll.CreateIncludeRootAttr(False)
    coll.CreateIncludesRel().AddTarget("/World/a")
    explicit = UsdLux.LightAPI(ub.add_distant_light(stage, "/World/only_b"))
    coll = explicit.GetShadowLinkCollectionAPI()
    coll.CreateIncludeRootAttr(False)
    coll.CreateExpansionRuleAttr(Usd.Tokens.explicitOnly)
    coll.CreateIncludesRel().AddTarget("/World/grp/b")
    lit = UsdLux.LightAPI(ub.add_distant_light(stage, "/World/light_link_only"))
    lit.GetLightLinkCollectionAPI().CreateExcludesRel().AddTarget("/World/a")  # not shadows


def test_shadow_link_collections_exclude_casters(tmp_path):
    scene = _scene(tmp_path, _linking_stage)
    index = {p: i for i, p in enumerate(scene.prim_paths)}
    excluded = {x.name: sorted(scene.prim_paths[i] for i in x.shadow_excluded)
                for x in scene.lights}
    assert excluded == {"all": [], "no_grp": ["/World/grp/b", "/World/grp/c"],
                        "only_a": ["/World/grp/b", "/World/grp/c"],
                        "only_b": ["/World/a", "/World/grp/c"], "light_link_only": []}
    assert all(isinstance(i, int) for x in scene.lights for i in x.shadow_excluded)
    assert set(index) == {"/World/a", "/World/grp/b", "/World/grp/c"}


def test_shadow_distance_and_falloff_warn_once_per_light(tmp_path):
    path = ub.write_usda(tmp_path / "limits.usda", """
def Xform "World" {
    def SphereLight "plain" (prepend apiSchemas = ["ShadowAPI"]) {
        float inputs:shadow:distance = -1
        float inputs:shadow:falloff = -1
    }
    def SphereLight "far" (prepend apiSchemas = ["ShadowAPI"]) {
        float inputs:shadow:distance = 5
        float inputs:shadow:falloff = 1
    }
    def RectLight "soft" (prepend apiSchemas = ["ShadowAPI"]) {
        float inputs:shadow:falloff = 0.5
    }
    def DistantLight "old" {
        float shadow:distance = 2
    }
    def DistantLight "off" {
        bool inputs:shadow:enable = 0
        float inputs:shadow:distance = 2
    }
}
""")
    scene = read_scene(path)
    limited = [w for w in scene.warnings if "not honoured by the MDI node" in w]
    assert len(limited) == 3
    for name in ("far", "soft", "old"):
        assert sum(w.startswith(f"/World/{name}: inputs:shadow:distance/falloff") for w in limited)
    assert {x.name: x.shadow_enable for x in scene.lights}["off"] is False
    named = read_scene(path, lights=["off"])  # asked for by name: its limits matter again
    assert any(w.startswith("/World/off:") for w in named.warnings)


def test_sphere_light_treat_as_point(tmp_path):
    def build(stage):
        ub.add_sphere_light(stage, "/World/point", radius=0.3, treat_as_point=True)
        ub.add_sphere_light(stage, "/World/ball", radius=0.3)

    lights = {x.name: x for x in _scene(tmp_path, build).lights}
    assert lights["point"].treat_as_point is True and lights["ball"].treat_as_point is False
    assert lights["point"].radius == pytest.approx(0.3)


# ------------------------------------------------------------------------------------------
# Cameras and render settings


def _gf_camera(scene_path: str, cam_path: str) -> Gf.Camera:
    stage = Usd.Stage.Open(scene_path)
    return UsdGeom.Camera(stage.GetPrimAtPath(cam_path)).GetCamera(Usd.TimeCode.EarliestTime())


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_view_matches_gf_camera_with_offsets_and_clipping(tmp_path, projection):
    def build(stage):
        cam = ub.add_camera(stage, "/World/cam", (1, 2, 8), (0, 0, 0), focal=40.0, hap=30.0,
                            vap=20.0, clipping=(0.25, 80.0), projection=projection)
        cam.CreateHorizontalApertureOffsetAttr(3.0)
        cam.CreateVerticalApertureOffsetAttr(-1.5)

    scene = _scene(tmp_path, build)
    cam = scene.camera
    assert cam.projection == projection and cam.clipping_range == (0.25, 80.0)
    assert (cam.horizontal_aperture_offset, cam.vertical_aperture_offset) == (3.0, -1.5)
    view = make_view(cam, 150, 100)  # the aperture's own aspect: nothing to conform
    frustum = _gf_camera(scene.stage_path, "/World/cam").frustum
    window = frustum.GetWindow()
    np.testing.assert_allclose(view.window, (window.GetMin()[0], window.GetMax()[0],
                                             window.GetMin()[1], window.GetMax()[1]), atol=1e-9)
    np.testing.assert_allclose(view.gl_projection(), np.array(
        frustum.ComputeProjectionMatrix()), atol=1e-9)
    np.testing.assert_allclose(view.world_to_camera, np.array(frustum.ComputeViewMatrix()),
                               atol=1e-9)
    assert (view.near, view.far, view.orthographic) == (0.25, 80.0, projection != "perspective")
    origins, dirs = view.pixel_rays(np.array([0.0, 150.0]), np.array([0.0, 100.0]))
    if projection == "orthographic":
        np.testing.assert_allclose(dirs[0], dirs[1])
        assert not np.allclose(origins[0], origins[1])


def _hand_window(policy: str, pixel_aspect: float):
    """Half-width, half-height of a 36 x 24 aperture (focal 50) on a 100 x 100 image."""
    w, h = 36.0, 24.0
    image = pixel_aspect  # 100 * pixel_aspect / 100
    if policy == "expandAperture":
        policy = "adjustApertureWidth" if image > w / h else "adjustApertureHeight"
    if policy == "cropAperture":
        policy = "adjustApertureWidth" if image < w / h else "adjustApertureHeight"
    if policy == "adjustApertureWidth":
        w = h * image
    if policy == "adjustApertureHeight":
        h = w / image
    return 0.5 * w / 50.0, 0.5 * h / 50.0


@pytest.mark.parametrize("pixel_aspect", [1.0, 2.0])
@pytest.mark.parametrize("policy", CONFORM_POLICIES)
def test_conform_policies_from_render_settings(tmp_path, policy, pixel_aspect):
    def build(stage):
        cam = ub.add_camera(stage, "/World/cam", (0, 0, 5), (0, 0, 0), focal=50.0, hap=36.0,
                            vap=24.0)
        cam.CreateHorizontalApertureOffsetAttr(2.0)
        cam.CreateVerticalApertureOffsetAttr(-1.0)
        ub.add_render_settings(stage, "/World/cam", (100, 100), conform_policy=policy,
                               pixel_aspect_ratio=pixel_aspect)

    scene = _scene(tmp_path, build)
    rs = scene.render_settings
    assert rs == {"resolution": (100, 100), "pixelAspectRatio": pixel_aspect,
                  "aspectRatioConformPolicy": policy, "camera": "/World/cam"}
    view = make_view(scene.camera, *scene.resolution, rs["aspectRatioConformPolicy"],
                     rs["pixelAspectRatio"])
    hw, hh = _hand_window(policy, pixel_aspect)
    cx, cy = 2.0 / 50.0, -1.0 / 50.0  # offsets keep the centre
    np.testing.assert_allclose(view.window, (cx - hw, cx + hw, cy - hh, cy + hh), atol=1e-12)


def test_hand_table_of_conform_policies():
    # 36 x 24 aperture on a square image: expand shows more height, crop cuts the width
    table = {"expandAperture": (0.36, 0.36), "cropAperture": (0.24, 0.24),
             "adjustApertureWidth": (0.24, 0.24), "adjustApertureHeight": (0.36, 0.36),
             "adjustPixelAspectRatio": (0.36, 0.24)}
    for policy, (hw, hh) in table.items():
        got = conform_window((-0.36, 0.36, -0.24, 0.24), 1.0, policy)
        np.testing.assert_allclose(got, (-hw, hw, -hh, hh), err_msg=policy)
    with pytest.raises(MdiCompError, match="aspectRatioConformPolicy 'stretch'"):
        conform_window((-1, 1, -1, 1), 1.0, "stretch")


def test_product_overrides_settings_and_bad_values_warn(tmp_path):
    def build(stage):
        ub.add_camera(stage, "/World/a", (0, 0, 5), (0, 0, 0))
        ub.add_camera(stage, "/World/b", (0, 0, 6), (0, 0, 0))
        settings = ub.add_render_settings(
            stage, "/World/a", (640, 480), pixel_aspect_ratio=1.0, conform_policy="cropAperture",
            product={"resolution": (320, 200), "pixel_aspect_ratio": 2.0, "camera": "/World/b"})
        settings.CreateDataWindowNDCAttr(Gf.Vec4f(0.0, 0.0, 0.5, 1.0))

    scene = _scene(tmp_path, build)
    assert scene.camera.path == "/World/b" and scene.resolution == (320, 200)
    where = f"{scene.stage_path}: /Render/Settings: dataWindowNDC"
    assert scene.render_settings == {"resolution": (320, 200), "pixelAspectRatio": 2.0,
                                     "aspectRatioConformPolicy": "cropAperture",
                                     "dataWindowNDC": (0.0, 0.0, 0.5, 1.0),
                                     "dataWindowNDC:where": where, "camera": "/World/b"}
    assert read_render_settings(Usd.Stage.Open(scene.stage_path)) == scene.render_settings

    def bad(stage):
        ub.add_camera(stage, "/World/a", (0, 0, 5), (0, 0, 0))
        ub.add_render_settings(stage, "/World/a", None, pixel_aspect_ratio=-1.0,
                               conform_policy="stretchy")

    scene = _scene(tmp_path, bad, "bad.usda")
    assert scene.render_settings == {"camera": "/World/a"} and scene.resolution is None
    assert any("pixelAspectRatio -1" in w for w in scene.warnings)
    assert any("unknown aspectRatioConformPolicy 'stretchy'" in w for w in scene.warnings)


def test_no_render_settings_is_an_empty_dict(tmp_path):
    scene = _scene(tmp_path, lambda s: ub.add_camera(s, "/World/c", (0, 0, 5), (0, 0, 0)))
    assert scene.render_settings == {} and scene.resolution is None


# ------------------------------------------------------------------------------------------
# Time


def test_animated_points_lights_and_camera(tmp_path):
    def build(stage):
        mesh = ub.add_mesh(stage, "/World/tri", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [3], [0, 1, 2])
        pts = mesh.GetPointsAttr()
        pts.Set([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)], 1.0)
        pts.Set([Gf.Vec3f(0, 0, 2), Gf.Vec3f(3, 0, 2), Gf.Vec3f(0, 1, 2)], 3.0)
        sun = ub.add_distant_light(stage, "/World/sun")
        sun.GetAngleAttr().Set(1.0, 1.0)
        sun.GetAngleAttr().Set(5.0, 3.0)
        sun.CreateIntensityAttr().Set(10.0, 1.0)
        rect = ub.add_rect_light(stage, "/World/rect")
        rect.GetWidthAttr().Set(1.0, 1.0)
        rect.GetWidthAttr().Set(3.0, 3.0)
        lamp = ub.add_sphere_light(stage, "/World/lamp")
        op = UsdGeom.Xformable(lamp).GetOrderedXformOps()[0]
        op.Set(Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(0, 4, 0)), 1.0)
        op.Set(Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(0, 8, 0)), 3.0)
        cam = ub.add_camera(stage, "/World/cam", (0, 0, 5), (0, 0, 0))
        cam.GetFocalLengthAttr().Set(20.0, 1.0)
        cam.GetFocalLengthAttr().Set(60.0, 3.0)

    path = _saved(tmp_path, build)
    at = {t: read_scene(path, time=t) for t in (1, 2, 3)}
    np.testing.assert_allclose(at[2].triangles[0], [[0, 0, 1], [2, 0, 1], [0, 1, 1]], atol=1e-6)
    lights = {t: {x.name: x for x in s.lights} for t, s in at.items()}
    assert [lights[t]["sun"].angle for t in (1, 2, 3)] == pytest.approx([1.0, 3.0, 5.0])
    assert [lights[t]["rect"].width for t in (1, 2, 3)] == pytest.approx([1.0, 2.0, 3.0])
    assert [lights[t]["lamp"].light_to_world[3, 1] for t in (1, 2, 3)] == pytest.approx(
        [4.0, 6.0, 8.0])
    assert [at[t].camera.focal_length for t in (1, 2, 3)] == pytest.approx([20.0, 40.0, 60.0])
    earliest = read_scene(path)
    assert earliest.time == Usd.TimeCode.EarliestTime().GetValue()
    assert earliest.lights[1].width == 1.0


# ------------------------------------------------------------------------------------------
# What USD cannot read


def test_unknown_prim_types_warn_once_per_type(tmp_path):
    path = ub.write_usda(tmp_path / "unknown.usda", """
def Xform "World" {
    def HoudiniThing "a" {
        def Cube "cube" {
        }
    }
    def HoudiniThing "b" {
    }
    def OtherThing "c" {
    }
    def "untyped" {
    }
}
""")
    scene = read_scene(path)
    assert scene.prim_paths == ["/World/a/cube"]
    assert len(scene.warnings) == 2
    assert scene.warnings[0].startswith("2 prim(s) of unknown type 'HoudiniThing'")
    assert "'OtherThing'" in scene.warnings[1]


def test_composition_errors_do_not_stop_the_read(tmp_path):
    path = ub.write_usda(tmp_path / "broken.usda", """
def Xform "World" (references = @./nowhere.usda@) {
    def Cube "cube" (payload = @./no_payload.usdc@) {
    }
    def Xform "inst" (instanceable = true; references = @./missing_asset.usda@</A>) {
    }
}
""")
    scene = read_scene(path)
    assert len(scene.triangles) == 12
    for asset in ("nowhere.usda", "no_payload.usdc", "missing_asset.usda"):
        assert sum(asset in w for w in scene.warnings) == 1, asset


def test_time_of_the_default_read_is_the_earliest_time(tmp_path):
    def build(stage):
        xf = UsdGeom.Xform.Define(stage, "/World/x")
        op = xf.AddTranslateOp()
        op.Set(Gf.Vec3d(9, 0, 0))  # the default value: not what usdrecord renders
        op.Set(Gf.Vec3d(1, 0, 0), 5.0)
        ub.add_box(stage, "/World/x/box")

    path = _saved(tmp_path, build)
    scene = read_scene(path)
    # The time used is reported, not 0.0 (the time code that gave these triangles).
    assert scene.time == Usd.TimeCode.EarliestTime().GetValue() == EARLIEST_TIME
    np.testing.assert_allclose(scene.bounds[0], [0.5, -0.5, -0.5])
    stage = Usd.Stage.Open(path)
    cache = UsdGeom.BBoxCache(Usd.TimeCode(scene.time), ["default"], useExtentsHint=False)
    box = cache.ComputeWorldBound(stage.GetPrimAtPath("/World/x/box")).ComputeAlignedRange()
    np.testing.assert_allclose(box.GetMin(), scene.bounds[0], atol=1e-6)
    assert read_scene(path, time=scene.time).triangles.tolist() == scene.triangles.tolist()


def test_subdivision_helper_refuses_loop_on_quads():
    with pytest.raises(ValueError, match="triangle"):
        subdivide(*ub.box_mesh_data(), 1, scheme="loop")


def test_sdf_paths_with_instance_proxies_link(tmp_path):
    asset_path = _saved(tmp_path, lambda s: ub.add_box(s, "/World/body"), "asset.usda")

    def build(stage):
        for i in range(2):
            prim = UsdGeom.Xform.Define(stage, f"/World/i{i}").GetPrim()
            prim.GetReferences().AddReference(asset_path)
            prim.SetInstanceable(True)
        light = UsdLux.LightAPI(ub.add_distant_light(stage, "/World/sun"))
        light.GetShadowLinkCollectionAPI().CreateExcludesRel().AddTarget(Sdf.Path("/World/i1"))

    scene = _scene(tmp_path, build)
    assert [scene.prim_paths[i] for i in scene.lights[0].shadow_excluded] == ["/World/i1/body"]
