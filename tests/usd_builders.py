"""Write small USD stages for tests with the pxr API.

Conventions: Y up, metres, row-vector matrices (``p_world = [p, 1] @ M``, as Gf). Helpers named
``add_*`` author one prim on an open stage and return its schema object; scene builders
``name(path, **params)`` write a complete ``.usda`` file and return its path as a string.

Stages are built in memory and exported, so writing the same path twice in one process never
collides with a layer still held in USD's layer registry.
"""

from __future__ import annotations

import os

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdRender

WORLD = "/World"


def new_stage(up_axis: str = "Y") -> Usd.Stage:
    """An in-memory stage with a ``/World`` Xform as default prim, Y up, metres."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, WORLD).GetPrim())
    return stage


def save(stage: Usd.Stage, path) -> str:
    """Export ``stage``'s root layer to ``path`` (the format follows the extension)."""
    path = os.fspath(path)
    stage.GetRootLayer().Export(path)
    return path


def aim_matrix(position, forward, up=(0.0, 1.0, 0.0)) -> Gf.Matrix4d:
    """A rigid transform at ``position`` whose local -Z points along ``forward``.

    Local +Y is as close to ``up`` as possible (any perpendicular when ``forward`` is parallel
    to ``up``). Cameras look down -Z; UsdLux distant, rect and disk lights emit along -Z.
    """
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    u = np.asarray(up, dtype=np.float64)
    if np.linalg.norm(np.cross(f, u)) < 1e-9:
        u = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(f, u)
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = x, y, -f, position
    return Gf.Matrix4d(m.tolist())


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> Gf.Matrix4d:
    """Transform at ``eye`` whose -Z points at ``target``."""
    return aim_matrix(eye, np.subtract(target, eye), up)


def set_transform(prim_or_schema, matrix) -> None:
    """Author a single ``xformOp:transform`` (a Gf.Matrix4d or a (4, 4) row-vector array)."""
    xformable = UsdGeom.Xformable(prim_or_schema)
    if not isinstance(matrix, Gf.Matrix4d):
        matrix = Gf.Matrix4d(np.asarray(matrix, dtype=np.float64).tolist())
    xformable.ClearXformOpOrder()
    xformable.AddTransformOp().Set(matrix)


def set_color(gprim, color, interpolation: str = "constant") -> None:
    """Author ``primvars:displayColor``: one RGB for constant, else a list of RGBs."""
    values = [color] if interpolation == "constant" else list(color)
    primvar = UsdGeom.Gprim(gprim).CreateDisplayColorPrimvar(interpolation)
    primvar.Set([Gf.Vec3f(*map(float, c)) for c in values])


def add_xform(stage: Usd.Stage, path: str, xform=None) -> UsdGeom.Xform:
    """An Xform prim, optionally with a transform (see :func:`set_transform`)."""
    prim = UsdGeom.Xform.Define(stage, path)
    if xform is not None:
        set_transform(prim, xform)
    return prim


def add_mesh(stage: Usd.Stage, path: str, points, counts, indices, xform=None, color=None,
             subdivision: str = "none") -> UsdGeom.Mesh:
    """A polygon mesh.

    Parameters
    ----------
    points : array_like
        (N, 3) local positions.
    counts, indices : array_like of int
        ``faceVertexCounts`` and ``faceVertexIndices``.
    xform : Gf.Matrix4d or array_like, optional
        Local transform.
    color : tuple of float, optional
        Constant displayColor.
    subdivision : str
        ``subdivisionScheme``; ``"none"`` so the cage is the surface.
    """
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr([Gf.Vec3f(*map(float, p)) for p in np.asarray(points).reshape(-1, 3)])
    mesh.CreateFaceVertexCountsAttr([int(c) for c in counts])
    mesh.CreateFaceVertexIndicesAttr([int(i) for i in indices])
    mesh.CreateSubdivisionSchemeAttr(subdivision)
    if xform is not None:
        set_transform(mesh, xform)
    if color is not None:
        set_color(mesh, color)
    return mesh


def box_mesh_data(center=(0.0, 0.0, 0.0), size=1.0):
    """(points, counts, indices) of an axis-aligned box with quad faces wound outwards."""
    h = 0.5 * np.broadcast_to(np.asarray(size, dtype=np.float64), (3,))
    signs = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], float)
    points = np.asarray(center, dtype=np.float64) + signs * h
    quads = [0, 2, 3, 1, 4, 5, 7, 6, 0, 1, 5, 4, 2, 6, 7, 3, 0, 4, 6, 2, 1, 3, 7, 5]
    return points, [4] * 6, quads


def add_box(stage: Usd.Stage, path: str, center=(0.0, 0.0, 0.0), size=1.0, color=None,
            xform=None) -> UsdGeom.Mesh:
    """A box mesh (6 quads, 12 triangles) of edge ``size`` (scalar or per axis)."""
    points, counts, indices = box_mesh_data(center, size)
    return add_mesh(stage, path, points, counts, indices, xform=xform, color=color)


def add_ground(stage: Usd.Stage, path: str, size=10.0, height=0.0, color=None) -> UsdGeom.Mesh:
    """A square quad in the XZ plane at ``y = height``, normal +Y."""
    s = 0.5 * size
    points = [(-s, height, -s), (-s, height, s), (s, height, s), (s, height, -s)]
    return add_mesh(stage, path, points, [4], [0, 1, 2, 3], color=color)


def add_camera(stage: Usd.Stage, path: str, eye, target, focal: float = 35.0,
               hap: float = 36.0, vap: float = 24.0, clipping=(0.1, 1000.0),
               up=(0.0, 1.0, 0.0), projection: str = "perspective") -> UsdGeom.Camera:
    """A camera at ``eye`` looking at ``target``.

    ``focal`` and the apertures ``hap``/``vap`` share units (only ratios matter).
    """
    cam = UsdGeom.Camera.Define(stage, path)
    cam.CreateProjectionAttr(projection)
    cam.CreateFocalLengthAttr(float(focal))
    cam.CreateHorizontalApertureAttr(float(hap))
    cam.CreateVerticalApertureAttr(float(vap))
    cam.CreateClippingRangeAttr(Gf.Vec2f(*map(float, clipping)))
    set_transform(cam, look_at(eye, target, up))
    return cam


def add_distant_light(stage: Usd.Stage, path: str, direction_to_light=(0.0, 1.0, 0.0),
                      angle: float = 0.53, **inputs) -> UsdLux.DistantLight:
    """A distant light shining from ``direction_to_light`` (its -Z points along the travel).

    Extra keyword arguments are authored as attributes, see :func:`set_light_attributes`.
    """
    light = UsdLux.DistantLight.Define(stage, path)
    light.CreateAngleAttr(float(angle))
    set_transform(light, aim_matrix((0.0, 0.0, 0.0), -np.asarray(direction_to_light, float)))
    set_light_attributes(light, **inputs)
    return light


def add_rect_light(stage: Usd.Stage, path: str, center=(0.0, 4.0, 0.0), width: float = 1.0,
                   height: float = 1.0, target=None, **inputs) -> UsdLux.RectLight:
    """A rect light centred at ``center`` emitting towards ``target`` (default: straight down -Y).

    ``width``/``height`` lie along the light's local X/Y.
    """
    light = UsdLux.RectLight.Define(stage, path)
    light.CreateWidthAttr(float(width))
    light.CreateHeightAttr(float(height))
    _aim_light(light, center, target)
    set_light_attributes(light, **inputs)
    return light


def add_disk_light(stage: Usd.Stage, path: str, center=(0.0, 4.0, 0.0), radius: float = 0.5,
                   target=None, **inputs) -> UsdLux.DiskLight:
    """A disk light at ``center`` emitting towards ``target`` (default: straight down -Y)."""
    light = UsdLux.DiskLight.Define(stage, path)
    light.CreateRadiusAttr(float(radius))
    _aim_light(light, center, target)
    set_light_attributes(light, **inputs)
    return light


def add_sphere_light(stage: Usd.Stage, path: str, center=(0.0, 4.0, 0.0), radius: float = 0.5,
                     treat_as_point: bool = False, **inputs) -> UsdLux.SphereLight:
    """A sphere light at ``center``."""
    light = UsdLux.SphereLight.Define(stage, path)
    light.CreateRadiusAttr(float(radius))
    light.CreateTreatAsPointAttr(bool(treat_as_point))
    set_transform(light, Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(*map(float, center))))
    set_light_attributes(light, **inputs)
    return light


def add_spot_light(stage: Usd.Stage, path: str, center=(0.0, 4.0, 0.0), radius: float = 0.2,
                   target=None, cone_angle: float = 45.0, softness=None,
                   **inputs) -> UsdLux.SphereLight:
    """A SphereLight shaped into a spot by ShapingAPI: its -Z (the cone's axis) towards
    ``target`` (default: straight down -Y), ``inputs:shaping:cone:angle`` degrees off it."""
    light = UsdLux.SphereLight.Define(stage, path)
    light.CreateRadiusAttr(float(radius))
    _aim_light(light, center, target)
    shaping = UsdLux.ShapingAPI.Apply(light.GetPrim())
    shaping.CreateShapingConeAngleAttr(float(cone_angle))
    if softness is not None:
        shaping.CreateShapingConeSoftnessAttr(float(softness))
    set_light_attributes(light, **inputs)
    return light


def _aim_light(light, center, target) -> None:
    center = np.asarray(center, dtype=np.float64)
    target = center - (0.0, 1.0, 0.0) if target is None else np.asarray(target, np.float64)
    set_transform(light, aim_matrix(center, target - center, up=(0.0, 0.0, -1.0)))


def set_light_attributes(light, shadow_enable=None, shadow_color=None, settings=None) -> None:
    """Author UsdLux ShadowAPI inputs and ``mdi:*`` settings on a light.

    Parameters
    ----------
    shadow_enable : bool, optional
        ``inputs:shadow:enable`` (applies ShadowAPI).
    shadow_color : tuple of float, optional
        ``inputs:shadow:color`` (applies ShadowAPI).
    settings : dict, optional
        ``{"samples": 64}`` becomes ``custom int mdi:samples = 64``; python bool, int, float,
        str and 3-tuples of float are supported.
    """
    prim = light.GetPrim()
    if shadow_enable is not None or shadow_color is not None:
        shadow = UsdLux.ShadowAPI.Apply(prim)
        if shadow_enable is not None:
            shadow.CreateShadowEnableAttr(bool(shadow_enable))
        if shadow_color is not None:
            shadow.CreateShadowColorAttr(Gf.Vec3f(*map(float, shadow_color)))
    for name, value in (settings or {}).items():
        type_name, value = _sdf_value(value)
        prim.CreateAttribute(f"mdi:{name}", type_name, custom=True).Set(value)


def _sdf_value(value):
    if isinstance(value, bool):
        return Sdf.ValueTypeNames.Bool, value
    if isinstance(value, int):
        return Sdf.ValueTypeNames.Int, value
    if isinstance(value, float):
        return Sdf.ValueTypeNames.Float, value
    if isinstance(value, str):
        return Sdf.ValueTypeNames.Token, value
    return Sdf.ValueTypeNames.Float3, Gf.Vec3f(*map(float, value))


def add_render_settings(stage: Usd.Stage, camera_path: str, resolution=(64, 48),
                        path: str = "/Render/Settings", set_stage_metadata: bool = True,
                        on_product: bool = False, pixel_aspect_ratio: float | None = None,
                        conform_policy: str | None = None,
                        product: dict | None = None,
                        data_window_ndc=None) -> UsdRender.Settings:
    """UsdRender.Settings binding ``camera_path`` at ``resolution``.

    ``on_product`` puts the camera relationship on a RenderProduct instead of the settings.
    ``set_stage_metadata`` authors the stage's ``renderSettingsPrimPath``.
    ``pixel_aspect_ratio``, ``conform_policy`` and ``data_window_ndc`` are authored on the
    settings; ``product`` authors a RenderProduct (``<path>_product``) with overrides, keys
    ``resolution``, ``pixel_aspect_ratio``, ``conform_policy``, ``data_window_ndc`` and
    ``camera``.
    """
    settings = UsdRender.Settings.Define(stage, path)
    _settings_base(settings, resolution, pixel_aspect_ratio, conform_policy, data_window_ndc)
    if on_product or product is not None:
        prod = UsdRender.Product.Define(stage, f"{path}_product")
        settings.CreateProductsRel().SetTargets([prod.GetPath()])
        over = dict(product or {})
        _settings_base(prod, over.get("resolution"), over.get("pixel_aspect_ratio"),
                       over.get("conform_policy"), over.get("data_window_ndc"))
        product_camera = over.get("camera", camera_path if on_product else None)
        if product_camera is not None:
            prod.CreateCameraRel().SetTargets([Sdf.Path(product_camera)])
    if not on_product:
        settings.CreateCameraRel().SetTargets([Sdf.Path(camera_path)])
    if set_stage_metadata:
        stage.SetMetadata("renderSettingsPrimPath", path)
    return settings


def _settings_base(schema, resolution, pixel_aspect_ratio, conform_policy,
                   data_window_ndc=None) -> None:
    """Author UsdRenderSettingsBase attributes that are not None."""
    if data_window_ndc is not None:
        schema.CreateDataWindowNDCAttr(Gf.Vec4f(*map(float, data_window_ndc)))
    if resolution is not None:
        schema.CreateResolutionAttr(Gf.Vec2i(*map(int, resolution)))
    if pixel_aspect_ratio is not None:
        schema.CreatePixelAspectRatioAttr(float(pixel_aspect_ratio))
    if conform_policy is not None:
        schema.CreateAspectRatioConformPolicyAttr(conform_policy)


def apply_mdi_shadow(light, **values) -> None:
    """Apply MdiShadowAPI to ``light`` and set ``mdi:<name>`` for each keyword.

    The schema must be known to the process (``import mdi_comp.schema`` before any stage is
    created; ``mdi_comp.stage`` does it). Values take the schema's attribute types; a
    ``filterImage`` string is authored as an asset path.
    """
    prim = light.GetPrim() if hasattr(light, "GetPrim") else light
    if not prim.ApplyAPI("MdiShadowAPI"):
        raise RuntimeError(f"{prim.GetPath()}: MdiShadowAPI is not registered")
    for name, value in values.items():
        attr = prim.GetAttribute(f"mdi:{name}")
        attr.Set(Sdf.AssetPath(value) if name == "filterImage" else value)


def add_point_instancer(stage: Usd.Stage, path: str, positions, proto_paths, proto_indices,
                        invisible=None) -> UsdGeom.PointInstancer:
    """A PointInstancer of ``proto_paths`` at ``positions`` (``invisibleIds`` optional)."""
    pi = UsdGeom.PointInstancer.Define(stage, path)
    pi.CreatePositionsAttr([Gf.Vec3f(*map(float, p)) for p in positions])
    pi.CreateProtoIndicesAttr([int(i) for i in proto_indices])
    pi.CreatePrototypesRel().SetTargets([Sdf.Path(p) for p in proto_paths])
    if invisible is not None:
        pi.CreateInvisibleIdsAttr([int(i) for i in invisible])
    return pi


def _plane_box(stage: Usd.Stage, plane_size, box_size, box_height, eye, target, resolution):
    add_ground(stage, f"{WORLD}/ground", size=plane_size, color=(0.5, 0.5, 0.5))
    add_box(stage, f"{WORLD}/box", center=(0.0, box_height, 0.0), size=box_size,
            color=(0.8, 0.2, 0.2))
    add_camera(stage, f"{WORLD}/camera", eye, target)
    if resolution is not None:
        add_render_settings(stage, f"{WORLD}/camera", resolution)


def plane_box_distant(path, angle: float = 0.53, direction_to_light=(0.3, 1.0, 0.2),
                      plane_size: float = 10.0, box_size: float = 1.0, box_height: float = 1.0,
                      eye=(0.0, 6.0, 8.0), target=(0.0, 0.0, 0.0), resolution=(64, 48),
                      light_name: str = "sun", **light_inputs) -> str:
    """A ground quad, a box floating above it, a camera and one distant light.

    Prims: ``/World/ground``, ``/World/box`` (centre at ``box_height``), ``/World/camera``,
    ``/World/<light_name>``, and ``/Render/Settings`` when ``resolution`` is not None.
    ``light_inputs`` go to :func:`set_light_attributes`.
    """
    stage = new_stage()
    _plane_box(stage, plane_size, box_size, box_height, eye, target, resolution)
    add_distant_light(stage, f"{WORLD}/{light_name}", direction_to_light, angle, **light_inputs)
    return save(stage, path)


def plane_box_rect(path, width: float = 1.0, height: float = 1.0, light_center=(0.0, 4.0, 0.0),
                   light_target=None, plane_size: float = 10.0, box_size: float = 1.0,
                   box_height: float = 1.0, eye=(0.0, 6.0, 8.0), target=(0.0, 0.0, 0.0),
                   resolution=(64, 48), light_name: str = "rect", **light_inputs) -> str:
    """As :func:`plane_box_distant` with a rect light at ``light_center`` aimed at
    ``light_target`` (default: straight down)."""
    stage = new_stage()
    _plane_box(stage, plane_size, box_size, box_height, eye, target, resolution)
    add_rect_light(stage, f"{WORLD}/{light_name}", light_center, width, height, light_target,
                   **light_inputs)
    return save(stage, path)


def write_usda(path, text: str) -> str:
    """Write literal ``.usda`` text (a ``#usda 1.0`` header is added when missing)."""
    path = os.fspath(path)
    if not text.lstrip().startswith("#usda"):
        text = "#usda 1.0\n" + text
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path
