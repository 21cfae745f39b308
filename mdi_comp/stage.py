"""Read a USD stage into a :class:`~mdi_comp.scene.Scene`: the only module that imports ``pxr``.

:func:`open_stage` opens a stage with its payloads loaded and turns failures into one-line
:class:`~mdi_comp.errors.MdiCompError` messages; assets the stage refers to but this USD build
cannot open (MaterialX files, missing sublayers or references) become warnings instead.
:func:`read_scene` flattens the stage at one time code: world-space triangles of every visible,
shadow-casting gprim (meshes, implicit shapes, native instances, PointInstancers), the camera and
the UsdLux lights.

Matrices follow Gf's row-vector convention (``p_world = [p, 1] @ M``), as in :mod:`mdi_comp.scene`.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections import Counter
from collections.abc import Iterator

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender

from .errors import MdiCompError
from .scene import Camera, Light, Scene

DEFAULT_COLOR = (0.18, 0.18, 0.18)
SPHERE_SEGMENTS = (48, 24)  # around the axis, pole to pole
ROUND_SIDES = 64  # sides of cylinders, cones and capsules
RENDERED_PURPOSES = ("default", "render")

_LIGHT_SCHEMAS = (
    ("distant", UsdLux.DistantLight),
    ("rect", UsdLux.RectLight),
    ("sphere", UsdLux.SphereLight),
    ("disk", UsdLux.DiskLight),
)
# The default predicate: active, loaded, defined, non-abstract prims, through native instances.
_STAGE_PREDICATE = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
# PointInstancer prototypes are often hidden under an ``over`` or a ``class``: walk them anyway.
_PROTOTYPE_PREDICATE = Usd.TraverseInstanceProxies(Usd.PrimIsActive & Usd.PrimIsLoaded)
_IDENTITY = np.eye(4)[None]
_TESSELLATED = tuple(getattr(UsdGeom, name) for name in (
    "Mesh", "Cube", "Sphere", "Cylinder", "Cylinder_1", "Cone", "Capsule", "Capsule_1", "Plane")
    if hasattr(UsdGeom, name))
_ASSET_RE = re.compile(r"@([^@]+)@")


# --------------------------------------------------------------------------------------------
# Opening a stage, diagnostics


class _Warnings:
    """An ordered set of warning lines."""

    def __init__(self) -> None:
        self._lines: dict[str, None] = {}

    def add(self, line: str) -> None:
        self._lines.setdefault(line, None)

    def extend(self, lines) -> None:
        for line in lines:
            self.add(line)

    def lines(self) -> list[str]:
        return list(self._lines)


@contextlib.contextmanager
def _captured_diagnostics(sink: list):
    """Collect Tf warnings and errors posted inside the block into ``sink`` instead of stderr.

    Uses ``Tf.DiagnosticTrap`` (USD 25.05+); with older builds diagnostics go to stderr as usual.
    Errors that USD turns into a ``Tf.ErrorException`` still propagate.
    """
    trap_type = getattr(Tf, "DiagnosticTrap", None)
    if trap_type is None:
        yield
        return
    with trap_type() as trap:
        try:
            yield
        finally:
            sink.extend(d.commentary for d in list(trap.GetErrors()) + list(trap.GetWarnings()))
            trap.Clear()


def _first_line(text: str) -> str:
    return str(text).strip().splitlines()[0] if str(text).strip() else ""


def _error_reason(exc: Exception) -> str:
    """The most specific first line of a ``Tf.ErrorException`` (USD's error, not the wrapper)."""
    lines = [_first_line(getattr(e, "commentary", e)) for e in exc.args]
    lines = [line for line in lines if line]
    specific = [line for line in lines if not line.startswith("Failed to open layer")]
    return (specific or lines or [_first_line(str(exc)) or type(exc).__name__])[0]


def composition_warnings(stage: Usd.Stage) -> list[str]:
    """One line per asset the stage's composition could not open.

    Parameters
    ----------
    stage : Usd.Stage

    Returns
    -------
    list of str
        USD's message for the first prim or layer that uses each asset, with a count of the other
        uses and a hint when the file format is unknown to this build (e.g. ``.mtlx``).
    """
    get_errors = getattr(stage, "GetCompositionErrors", None)
    if get_errors is None:  # pre-24.x builds only report through Tf warnings
        return []
    groups: dict[str, list[str]] = {}
    for text in sorted(_first_line(str(e)) for e in get_errors()):  # Pcp's order varies
        match = _ASSET_RE.search(text)
        by_asset = match and text.startswith(("Could not open asset", "Could not load sublayer"))
        groups.setdefault(match.group(1) if by_asset else text, []).append(text)
    lines = []
    for asset, texts in groups.items():
        line = texts[0]
        if len(texts) > 1:
            others = len(texts) - 1
            line += f" (and {others} other use{'s' if others > 1 else ''} of that asset)"
        if "Cannot determine file format" in line:
            line += f" [this USD build has no file format plugin for {os.path.splitext(asset)[1]}]"
        lines.append(line)
    return lines


def _is_composition_echo(diagnostic: str, stage: Usd.Stage) -> bool:
    """True for the Tf warning UsdStage posts for each composition error (kept once elsewhere)."""
    get_errors = getattr(stage, "GetCompositionErrors", None)
    return get_errors is not None and any(_first_line(str(e)) in diagnostic for e in get_errors())


def open_stage(path: str | os.PathLike, warnings: list | None = None) -> Usd.Stage:
    """Open a USD stage with all payloads loaded.

    Parameters
    ----------
    path : str or os.PathLike
        The root layer.
    warnings : list, optional
        If given, receives one line per problem that did not stop the open (assets that cannot be
        opened, once per asset, and any other Tf diagnostic).

    Returns
    -------
    Usd.Stage

    Raises
    ------
    MdiCompError
        ``stage not found: PATH`` or ``cannot read stage PATH: REASON``.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise MdiCompError(f"stage not found: {path}")
    if os.path.isdir(path):
        raise MdiCompError(f"cannot read stage {path}: is a directory")
    diagnostics: list[str] = []
    try:
        with _captured_diagnostics(diagnostics):
            stage = Usd.Stage.Open(path, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise MdiCompError(f"cannot read stage {path}: {_error_reason(exc)}") from exc
    if stage is None:
        reason = _first_line(diagnostics[0]) if diagnostics else "not a USD layer"
        raise MdiCompError(f"cannot read stage {path}: {reason}")
    if warnings is not None:
        warnings.extend(composition_warnings(stage))
        warnings.extend(_first_line(d) for d in diagnostics
                        if not _is_composition_echo(d, stage))
    return stage


# --------------------------------------------------------------------------------------------
# Small conversions


def _matrix(m) -> np.ndarray:
    """A Gf.Matrix4d as a (4, 4) float64 array."""
    return np.array(m, dtype=np.float64).reshape(4, 4)


def _array(value, dtype, width: int | None = None) -> np.ndarray:
    """A Vt array (or None) as a numpy array, (N, width) when ``width`` is given."""
    arr = np.asarray(value if value is not None else [], dtype=dtype)
    return arr.reshape(-1, width) if width else arr.reshape(-1)


def _to_python(value):
    """Vt/Gf/Sdf values as plain python: tuples for vectors/matrices, lists for arrays."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Sdf.AssetPath):
        return value.resolvedPath or value.path
    if isinstance(value, (np.generic,)):
        return value.item()
    if hasattr(value, "GetReal") and hasattr(value, "GetImaginary"):  # Gf.Quat*
        return (float(value.GetReal()), *(float(v) for v in value.GetImaginary()))
    if type(value).__module__.startswith("pxr.Vt"):
        return [_to_python(v) for v in value]
    try:
        return tuple(_to_python(v) for v in value)
    except TypeError:
        return str(value)


def _time_code(time) -> Usd.TimeCode:
    if isinstance(time, Usd.TimeCode):
        return time
    # No time: the stage as it stands at its first sample (defaults where nothing is animated),
    # so a stage whose points exist only as time samples still renders.
    return Usd.TimeCode.EarliestTime() if time is None else Usd.TimeCode(float(time))


# --------------------------------------------------------------------------------------------
# Traversal


def _own_state(prim: Usd.Prim, tc: Usd.TimeCode, visible: bool, purpose: str):
    """Visibility and purpose of ``prim`` given its parent's (USD's inheritance rules)."""
    if not prim.IsA(UsdGeom.Imageable):
        return visible, purpose
    img = UsdGeom.Imageable(prim)
    if visible and img.GetVisibilityAttr().Get(tc) == UsdGeom.Tokens.invisible:
        visible = False
    attr = img.GetPurposeAttr()
    if attr.HasAuthoredValue():
        purpose = str(attr.Get())
    return visible, purpose


def _walk(root: Usd.Prim, tc: Usd.TimeCode, predicate, visible: bool = True,
          purpose: str = "default") -> Iterator[tuple[Usd.Prim, bool, str]]:
    """Depth-first ``(prim, visible, purpose)`` over ``root`` and its descendants.

    Visibility and purpose are inherited from ``root``'s parent as ``visible`` / ``purpose``,
    which is what ``ComputeVisibility`` / ``ComputePurpose`` give from the pseudo-root, and the
    prototype-relative state below a PointInstancer. Children of PointInstancers are not visited:
    the instancer draws its prototypes.
    """
    state = {}
    it = iter(Usd.PrimRange(root, predicate))
    for prim in it:
        parent = state.get(prim.GetPath().GetParentPath(), (visible, purpose))
        state[prim.GetPath()] = own = _own_state(prim, tc, *parent)
        yield prim, own[0], own[1]
        if prim.IsA(UsdGeom.PointInstancer):
            it.PruneChildren()


def _under_any(path: Sdf.Path, roots: set) -> bool:
    return any(p in roots for p in path.GetPrefixes())


# --------------------------------------------------------------------------------------------
# Tessellation of implicit gprims. Each returns (points (V, 3) float64, triangles (T, 3) int64)
# in the prim's local space, wound counter-clockwise seen from outside.


def _lathe(radii, heights, sides: int = ROUND_SIDES):
    """Surface of revolution around +Z of a profile from the bottom up.

    Profile points with radius 0 become single pole vertices; consecutive duplicates are dropped.
    """
    prof = [(float(r), float(z)) for r, z in zip(radii, heights, strict=True)]
    prof = [p for i, p in enumerate(prof) if i == 0 or p != prof[i - 1]]
    theta = np.arange(sides) * (2.0 * np.pi / sides)
    cos, sin = np.cos(theta), np.sin(theta)
    rings, points, count = [], [], 0
    for r, z in prof:
        if r == 0.0:
            points.append([[0.0, 0.0, z]])
            rings.append(np.full(sides, count))
            count += 1
        else:
            points.append(np.stack([r * cos, r * sin, np.full(sides, z)], axis=1))
            rings.append(np.arange(count, count + sides))
            count += sides
    k = np.arange(sides)
    tris = []
    for i in range(len(prof) - 1):
        lo, hi = rings[i], rings[i + 1]
        a, b, c, d = lo[k], lo[(k + 1) % sides], hi[(k + 1) % sides], hi[k]
        if prof[i][0] != 0.0:  # not from a pole
            tris.append(np.stack([a, b, c], axis=1))
        if prof[i + 1][0] != 0.0:  # not to a pole
            tris.append(np.stack([a, c, d], axis=1))
    tris = np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)
    return np.concatenate(points).astype(np.float64), tris.astype(np.int64)


def _along_axis(points: np.ndarray, tris: np.ndarray, axis: str):
    """Rotate a +Z-axis shape so its axis is ``axis`` (a cyclic permutation: winding kept)."""
    order = {"X": [2, 0, 1], "Y": [1, 2, 0], "Z": [0, 1, 2]}[str(axis)]
    return points[:, order], tris


def tessellate_cube(size: float = 2.0):
    """An axis-aligned cube of edge ``size`` centred on the origin: 8 points, 12 triangles."""
    h = 0.5 * float(size)
    corners = np.array([[x, y, z] for z in (-h, h) for y in (-h, h) for x in (-h, h)])
    quads = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4],
                      [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return corners, tris


def tessellate_sphere(radius: float = 1.0, segments=SPHERE_SEGMENTS):
    """A UV sphere: ``segments`` = (around, pole to pole)."""
    around, rings = segments
    phi = np.linspace(-0.5 * np.pi, 0.5 * np.pi, rings + 1)
    radii = np.where(np.arange(rings + 1) % rings == 0, 0.0, radius * np.cos(phi))
    return _lathe(radii, radius * np.sin(phi), around)


def tessellate_cylinder(height: float = 2.0, radius_bottom: float = 1.0,
                        radius_top: float | None = None, axis: str = "Z",
                        sides: int = ROUND_SIDES):
    """A capped cylinder (or truncated cone when the radii differ) centred on the origin."""
    rt = radius_bottom if radius_top is None else radius_top
    h = 0.5 * height
    pts, tris = _lathe([0.0, radius_bottom, rt, 0.0], [-h, -h, h, h], sides)
    return _along_axis(pts, tris, axis)


def tessellate_cone(height: float = 2.0, radius: float = 1.0, axis: str = "Z",
                    sides: int = ROUND_SIDES):
    """A capped cone centred on the origin, apex towards +axis."""
    return tessellate_cylinder(height, radius, 0.0, axis, sides)


def tessellate_capsule(height: float = 1.0, radius_bottom: float = 0.5,
                       radius_top: float | None = None, axis: str = "Z",
                       sides: int = ROUND_SIDES, rings: int = SPHERE_SEGMENTS[1] // 2):
    """A cylinder of ``height`` between two hemispheres centred at +-height/2."""
    rt = radius_bottom if radius_top is None else radius_top
    up = np.linspace(0.0, 0.5 * np.pi, rings + 1)  # equator to pole
    down = up[::-1]
    radii = np.concatenate([radius_bottom * np.cos(down), rt * np.cos(up)])
    radii[[0, -1]] = 0.0  # exact poles
    heights = np.concatenate([-0.5 * height - radius_bottom * np.sin(down),
                              0.5 * height + rt * np.sin(up)])
    pts, tris = _lathe(radii, heights, sides)
    return _along_axis(pts, tris, axis)


def tessellate_plane(width: float = 2.0, length: float = 2.0, axis: str = "Z"):
    """Two triangles; ``axis`` is the normal. Width/length follow UsdGeomPlane's axis rules."""
    w, ln = 0.5 * width, 0.5 * length
    corners = np.array([[-w, -ln, 0.0], [w, -ln, 0.0], [w, ln, 0.0], [-w, ln, 0.0]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    # (width, length, normal) -> world axes; X and Y are a swap of two axes, so flip the winding.
    if str(axis) == "X":
        return corners[:, [2, 1, 0]], tris[:, ::-1]
    if str(axis) == "Y":
        return corners[:, [0, 2, 1]], tris[:, ::-1]
    return corners, tris


def _implicit_geometry(prim: Usd.Prim, tc: Usd.TimeCode):
    """Tessellate a Cube/Sphere/Cylinder(_1)/Cone/Capsule(_1)/Plane; None for other types."""
    def get(name):
        return prim.GetAttribute(name).Get(tc)

    if prim.IsA(UsdGeom.Cube):
        return tessellate_cube(get("size"))
    if prim.IsA(UsdGeom.Sphere):
        return tessellate_sphere(get("radius"))
    if prim.IsA(UsdGeom.Cylinder):
        return tessellate_cylinder(get("height"), get("radius"), axis=get("axis"))
    if hasattr(UsdGeom, "Cylinder_1") and prim.IsA(UsdGeom.Cylinder_1):
        return tessellate_cylinder(get("height"), get("radiusBottom"), get("radiusTop"),
                                   axis=get("axis"))
    if prim.IsA(UsdGeom.Cone):
        return tessellate_cone(get("height"), get("radius"), axis=get("axis"))
    if prim.IsA(UsdGeom.Capsule):
        return tessellate_capsule(get("height"), get("radius"), axis=get("axis"))
    if hasattr(UsdGeom, "Capsule_1") and prim.IsA(UsdGeom.Capsule_1):
        return tessellate_capsule(get("height"), get("radiusBottom"), get("radiusTop"),
                                  axis=get("axis"))
    if prim.IsA(UsdGeom.Plane):
        return tessellate_plane(get("width"), get("length"), axis=get("axis"))
    return None


# --------------------------------------------------------------------------------------------
# Meshes


def fan_triangulate(counts, holes=None) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygon faces.

    Parameters
    ----------
    counts : array_like of int
        ``faceVertexCounts``. Faces with fewer than 3 vertices produce no triangle.
    holes : array_like of int, optional
        ``holeIndices``: faces to drop.

    Returns
    -------
    corners : numpy.ndarray
        (T, 3) int64 positions in ``faceVertexIndices`` of each triangle's corners:
        (first, first + j, first + j + 1) for j = 1 .. count - 2.
    faces : numpy.ndarray
        (T,) int64 face index of each triangle.
    """
    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    ntri = np.maximum(counts - 2, 0)
    if holes is not None and len(holes):
        holes = np.asarray(holes, dtype=np.int64)
        ntri[holes[(holes >= 0) & (holes < len(counts))]] = 0
    starts = np.cumsum(counts) - counts
    faces = np.repeat(np.arange(len(counts)), ntri)
    first_tri = np.cumsum(ntri) - ntri
    j = np.arange(int(ntri.sum())) - first_tri[faces] + 1
    base = starts[faces]
    return np.stack([base, base + j, base + j + 1], axis=1), faces


def _display_color(prim: Usd.Prim, tc: Usd.TimeCode):
    """(values (N, 3) float32, interpolation) of displayColor, inherited if constant; or None."""
    primvar = UsdGeom.PrimvarsAPI(prim).FindPrimvarWithInheritance("displayColor")
    if not primvar or not primvar.HasValue():
        return None
    values = _array(primvar.ComputeFlattened(tc), np.float32, 3)
    return (values, str(primvar.GetInterpolation())) if len(values) else None


def _mesh_colors(prim, tc, n_points, n_faces, n_corners, corners, tri, faces, warn):
    """Per-triangle displayColor of a mesh (mean of the corners for vertex/faceVarying)."""
    grey = np.broadcast_to(np.float32(DEFAULT_COLOR), (len(tri), 3))
    found = _display_color(prim, tc)
    if found is None:
        return grey
    values, interp = found
    needed = {"constant": 1, "uniform": n_faces, "vertex": n_points, "varying": n_points,
              "faceVarying": n_corners}.get(interp)
    if needed is None or len(values) < needed:
        warn(f"{prim.GetPath()}: displayColor has {len(values)} values, {interp} needs "
             f"{needed}; using grey")
        return grey
    if interp == "constant":
        return np.broadcast_to(values[0], (len(tri), 3))
    if interp == "uniform":
        return values[faces]
    if interp == "faceVarying":
        return values[corners].mean(axis=1)
    return values[tri].mean(axis=1)


def _mesh_geometry(prim: Usd.Prim, tc: Usd.TimeCode, warn):
    """(points, triangles, colours) of a UsdGeom.Mesh, or None if it has no usable faces."""
    mesh = UsdGeom.Mesh(prim)
    points = _array(mesh.GetPointsAttr().Get(tc), np.float64, 3)
    counts = _array(mesh.GetFaceVertexCountsAttr().Get(tc), np.int64)
    indices = _array(mesh.GetFaceVertexIndicesAttr().Get(tc), np.int64)
    if not len(points) or not len(counts):
        return None
    if (counts < 0).any() or counts.sum() != len(indices):
        warn(f"{prim.GetPath()}: faceVertexCounts sum to {counts.sum()} but there are "
             f"{len(indices)} faceVertexIndices; mesh skipped")
        return None
    corners, faces = fan_triangulate(counts, mesh.GetHoleIndicesAttr().Get(tc))
    tri = indices[corners]
    bad = ((tri < 0) | (tri >= len(points))).any(axis=1)
    if bad.any():
        warn(f"{prim.GetPath()}: {int(bad.sum())} triangles with out-of-range point indices "
             "skipped")
        corners, faces, tri = corners[~bad], faces[~bad], tri[~bad]
    colors = _mesh_colors(prim, tc, len(points), len(counts), len(indices), corners, tri, faces,
                          warn)
    return points, tri, colors


def _gprim_geometry(prim: Usd.Prim, tc: Usd.TimeCode, warn):
    """(points (V, 3), triangles (T, 3), colours (T, 3), left_handed) in local space, or None."""
    if prim.IsA(UsdGeom.Mesh):
        geo = _mesh_geometry(prim, tc, warn)
    else:
        shape = _implicit_geometry(prim, tc)
        if shape is None:
            return None
        found = _display_color(prim, tc)
        color = found[0][0] if found else np.float32(DEFAULT_COLOR)
        geo = (*shape, np.broadcast_to(color, (len(shape[1]), 3)))
    if geo is None:
        return None
    left = UsdGeom.Gprim(prim).GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    return (*geo, left)


def _is_tessellated(prim: Usd.Prim) -> bool:
    return any(prim.IsA(schema) for schema in _TESSELLATED)


# --------------------------------------------------------------------------------------------
# Geometry accumulation


class _Geometry:
    """Accumulates world-space triangles of gprims and PointInstancer prototypes."""

    def __init__(self, stage: Usd.Stage, tc: Usd.TimeCode, warn) -> None:
        self.stage, self.tc, self.warn = stage, tc, warn
        self.xforms = UsdGeom.XformCache(tc)
        self.triangles: list[np.ndarray] = []
        self.colors: list[np.ndarray] = []
        self.ids: list[np.ndarray] = []
        self.paths: dict[str, int] = {}
        self.non_finite: Counter = Counter()
        self.unsupported: Counter = Counter()

    def _relative(self, prim: Usd.Prim, root: Usd.Prim | None) -> np.ndarray:
        """Local-to-world of ``prim``, or local-to-``root`` (root's own transform excluded)."""
        if root is None:
            return _matrix(self.xforms.GetLocalToWorldTransform(prim))
        return _matrix(self.xforms.ComputeRelativeTransform(prim, root)[0])

    def add(self, prim: Usd.Prim, root: Usd.Prim | None = None, base=_IDENTITY,
            stack: tuple = ()) -> None:
        """Add a gprim or PointInstancer; its transform is ``relative(prim, root) @ base[k]``."""
        if prim.IsA(UsdGeom.PointInstancer):
            self._add_instancer(prim, root, base, stack)
        elif _is_tessellated(prim):
            geo = _gprim_geometry(prim, self.tc, self.warn)
            if geo is not None:
                self._emit(str(prim.GetPath()), geo, self._relative(prim, root) @ base)
        elif prim.IsA(UsdGeom.Gprim):
            self.unsupported[prim.GetTypeName()] += 1

    def _emit(self, path: str, geo, mats: np.ndarray) -> None:
        points, tri, colors, left = geo
        if not len(tri):
            return
        hom = np.concatenate([points, np.ones((len(points), 1))], axis=1)
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite points: dropped below
            world = (hom @ mats)[..., :3]  # (K, V, 3)
        tris = world[:, tri]  # (K, T, 3, 3)
        flip = (np.linalg.det(mats[:, :3, :3]) < 0) != left
        if flip.any():
            tris[flip] = tris[flip][:, :, ::-1]
        tris = tris.reshape(-1, 3, 3)
        cols = np.broadcast_to(colors, (len(mats), *colors.shape)).reshape(-1, 3)
        finite = np.isfinite(tris).all(axis=(1, 2))
        if not finite.all():
            self.non_finite[path] += int((~finite).sum())
            tris, cols = tris[finite], cols[finite]
        if not len(tris):
            return
        pid = self.paths.setdefault(path, len(self.paths))
        self.triangles.append(tris.astype(np.float32))
        self.colors.append(np.asarray(cols, dtype=np.float32))
        self.ids.append(np.full(len(tris), pid, dtype=np.int32))

    def _instances(self, instancer: UsdGeom.PointInstancer):
        """(transforms (N, 4, 4), proto indices (N,)) of the visible instances, or None."""
        tc = self.tc
        reasons: list[str] = []
        with _captured_diagnostics(reasons):
            xforms = instancer.ComputeInstanceTransformsAtTime(
                tc, tc, UsdGeom.PointInstancer.IncludeProtoXform,
                UsdGeom.PointInstancer.IgnoreMask)
        indices = _array(instancer.GetProtoIndicesAttr().Get(tc), np.int64)
        xforms = np.array(xforms, dtype=np.float64).reshape(-1, 4, 4) if xforms else None
        if xforms is None or len(xforms) != len(indices):
            if len(indices):
                why = _first_line(reasons[0]) if reasons else "inconsistent instance arrays"
                self.warn(f"{instancer.GetPath()}: instancer skipped: {why}")
            return None
        for reason in reasons:
            self.warn(_first_line(reason))
        mask = instancer.ComputeMaskAtTime(tc)
        if mask is not None and len(mask):
            keep = np.asarray(mask, dtype=bool)
            xforms, indices = xforms[keep], indices[keep]
        return xforms, indices

    def _add_instancer(self, prim, root, base, stack) -> None:
        path = prim.GetPath()
        if path in stack:
            self.warn(f"{path}: PointInstancer instances itself; recursion stopped")
            return
        instancer = UsdGeom.PointInstancer(prim)
        found = self._instances(instancer)
        if found is None:
            return
        xforms, indices = found
        inst_base = self._relative(prim, root) @ base  # (K, 4, 4)
        for j, target in enumerate(instancer.GetPrototypesRel().GetForwardedTargets()):
            sel = xforms[indices == j]
            proto = self.stage.GetPrimAtPath(target)
            if not len(sel):
                continue
            if not proto:
                self.warn(f"{path}: prototype {target} does not exist")
                continue
            mats = (sel[None, :] @ inst_base[:, None]).reshape(-1, 4, 4)
            # The instancer is visible and rendered: start the prototype's state from there.
            for p, visible, purp in _walk(proto, self.tc, _PROTOTYPE_PREDICATE):
                if visible and purp in RENDERED_PURPOSES:
                    self.add(p, proto, mats, stack + (path,))

    def warn_skipped(self) -> None:
        for path, n in self.non_finite.items():
            self.warn(f"{path}: {n} triangles with non-finite points skipped")
        for type_name, n in self.unsupported.items():
            self.warn(f"{n} {type_name} prim(s) skipped: only meshes and implicit surfaces cast "
                      "shadows")

    def arrays(self):
        if not self.triangles:
            return (np.zeros((0, 3, 3), np.float32), np.zeros((0, 3), np.float32),
                    np.zeros(0, np.int32), [])
        return (np.concatenate(self.triangles), np.concatenate(self.colors),
                np.concatenate(self.ids), list(self.paths))


# --------------------------------------------------------------------------------------------
# Camera and render settings


def _first_target(rel) -> Sdf.Path | None:
    targets = rel.GetForwardedTargets() if rel else []
    return targets[0] if targets else None


def _find_render_settings(stage: Usd.Stage, settings_prims: list):
    """The stage's render settings (``renderSettingsPrimPath``) or the first found, or None."""
    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    if settings:
        return settings
    return UsdRender.Settings(settings_prims[0]) if settings_prims else None


def _settings_camera(stage: Usd.Stage, settings) -> Sdf.Path | None:
    """The ``camera`` of the render settings, else that of its first product."""
    path = _first_target(settings.GetCameraRel())
    if path is None:
        product = _first_target(settings.GetProductsRel())
        if product is not None and stage.GetPrimAtPath(product):
            path = _first_target(UsdRender.Product(stage.GetPrimAtPath(product)).GetCameraRel())
    return path


def _resolution(stage: Usd.Stage, settings, tc) -> tuple[int, int] | None:
    """Authored ``resolution`` of the settings, else of its first product."""
    candidates = [settings]
    product = _first_target(settings.GetProductsRel())
    if product is not None and stage.GetPrimAtPath(product):
        candidates.append(UsdRender.Product(stage.GetPrimAtPath(product)))
    for schema in candidates:
        attr = schema.GetResolutionAttr()
        if attr and attr.HasAuthoredValue():
            value = attr.Get(tc)
            return (int(value[0]), int(value[1]))
    return None


def _read_camera(prim: Usd.Prim, tc: Usd.TimeCode, xforms: UsdGeom.XformCache) -> Camera:
    cam = UsdGeom.Camera(prim)
    near, far = cam.GetClippingRangeAttr().Get(tc)
    return Camera(
        path=str(prim.GetPath()),
        camera_to_world=_matrix(xforms.GetLocalToWorldTransform(prim)),
        projection=str(cam.GetProjectionAttr().Get(tc)),
        focal_length=float(cam.GetFocalLengthAttr().Get(tc)),
        horizontal_aperture=float(cam.GetHorizontalApertureAttr().Get(tc)),
        vertical_aperture=float(cam.GetVerticalApertureAttr().Get(tc)),
        horizontal_aperture_offset=float(cam.GetHorizontalApertureOffsetAttr().Get(tc)),
        vertical_aperture_offset=float(cam.GetVerticalApertureOffsetAttr().Get(tc)),
        clipping_range=(float(near), float(far)),
    )


def _select_camera(stage, requested, cameras, settings, warn) -> Usd.Prim | None:
    """``--camera``, else the render settings' camera, else the first camera; None if none."""
    if requested is not None:
        prim = stage.GetPrimAtPath(requested) if Sdf.Path.IsValidPathString(requested) else None
        if not prim or not prim.IsA(UsdGeom.Camera):
            raise MdiCompError(f"--camera {requested}: no camera at that path")
        return prim
    if settings is not None:
        path = _settings_camera(stage, settings)
        if path is not None:
            prim = stage.GetPrimAtPath(path)
            if prim and prim.IsA(UsdGeom.Camera):
                return prim
            warn(f"{settings.GetPath()}: camera {path} is not a UsdGeom.Camera; using the first "
                 "camera of the stage")
    return cameras[0] if cameras else None


# --------------------------------------------------------------------------------------------
# Lights


def _light_kind(prim: Usd.Prim) -> str | None:
    for kind, schema in _LIGHT_SCHEMAS:
        if prim.IsA(schema):
            return kind
    return None


def _light_input(prim: Usd.Prim, name: str, tc: Usd.TimeCode, default):
    """``inputs:NAME`` if authored, else the pre-21.05 ``NAME``, else the schema fallback."""
    new, old = prim.GetAttribute(f"inputs:{name}"), prim.GetAttribute(name)
    for attr in (new, old):
        if attr and attr.HasAuthoredValue():
            value = attr.Get(tc)
            if value is not None:
                return value
    value = new.Get(tc) if new else None
    return default if value is None else value


def _mdi_settings(prim: Usd.Prim, tc: Usd.TimeCode) -> dict:
    """Authored ``mdi:*`` attributes, keyed without the ``mdi:`` prefix."""
    out = {}
    for attr in prim.GetAuthoredAttributes():
        name = attr.GetName()
        if name.startswith("mdi:") and attr.HasAuthoredValue():
            out[name[len("mdi:"):]] = _to_python(attr.Get(tc))
    return out


def _read_light(prim: Usd.Prim, kind: str, tc, xforms: UsdGeom.XformCache) -> Light:
    light = Light(path=str(prim.GetPath()), name=prim.GetName(), kind=kind,
                  light_to_world=_matrix(xforms.GetLocalToWorldTransform(prim)))
    if kind == "distant":
        light.angle = float(_light_input(prim, "angle", tc, light.angle))
    elif kind == "rect":
        light.width = float(_light_input(prim, "width", tc, light.width))
        light.height = float(_light_input(prim, "height", tc, light.height))
    else:
        light.radius = float(_light_input(prim, "radius", tc, light.radius))
    if kind == "sphere":
        attr = prim.GetAttribute("treatAsPoint")
        light.treat_as_point = bool(attr.Get(tc)) if attr else False
    light.shadow_enable = bool(_light_input(prim, "shadow:enable", tc, light.shadow_enable))
    color = _light_input(prim, "shadow:color", tc, light.shadow_color)
    light.shadow_color = tuple(float(c) for c in color)
    light.settings = _mdi_settings(prim, tc)
    return light


def _select_lights(lights: list[Light], hidden: list[Light], wanted, warn) -> list[Light]:
    """Lights whose path or name is in ``wanted`` (stage order); all when ``wanted`` is None."""
    if wanted is not None:
        for entry in wanted:
            if any(entry in (x.path, x.name) for x in lights):
                continue
            if any(entry in (x.path, x.name) for x in hidden):
                raise MdiCompError(f"--light {entry}: that light is invisible at this time")
            raise MdiCompError(f"--light {entry}: no UsdLux light with that path or name")
        lights = [x for x in lights if x.path in wanted or x.name in wanted]
    names = Counter(x.name for x in lights)
    for name, n in names.items():
        if n > 1:
            warn(f"{n} lights are named {name!r}: their shadow.{name} AOVs collide")
    return lights


# --------------------------------------------------------------------------------------------
# The scene


def read_scene(stage_or_path, time: float | None = None, camera: str | None = None,
               lights: list[str] | None = None) -> Scene:
    """Flatten a stage at one time code.

    Parameters
    ----------
    stage_or_path : Usd.Stage or str or os.PathLike
        An open stage, or a path for :func:`open_stage`.
    time : float, optional
        Time code (frame); None reads default values (``Usd.TimeCode.Default()``).
    camera : str, optional
        Camera prim path. Without it: the camera of the stage's render settings, else the first
        UsdGeom.Camera in traversal order, else None.
    lights : list of str, optional
        Prim paths or names of the lights to keep (all visible lights when None).

    Returns
    -------
    Scene
        ``time`` is the time code read (0.0 for the default time code).

    Raises
    ------
    MdiCompError
        The stage cannot be opened, ``camera`` is not a camera, or a ``lights`` entry matches no
        visible light.
    """
    warnings = _Warnings()
    if isinstance(stage_or_path, (str, os.PathLike)):
        open_lines: list[str] = []
        stage = open_stage(stage_or_path, open_lines)
        warnings.extend(open_lines)
    else:
        stage = stage_or_path
        warnings.extend(composition_warnings(stage))
    tc = _time_code(time)
    diagnostics: list[str] = []
    with _captured_diagnostics(diagnostics):
        scene = _read(stage, tc, camera, lights, warnings.add)
    warnings.extend(_first_line(d) for d in diagnostics)
    scene.time = 0.0 if tc.IsDefault() else float(tc.GetValue())
    scene.warnings = warnings.lines()
    return scene


def _read(stage: Usd.Stage, tc: Usd.TimeCode, camera, wanted_lights, warn) -> Scene:
    geometry = _Geometry(stage, tc, warn)
    drawn, instancers, cameras, settings_prims = [], [], [], []
    lights, hidden_lights = [], []
    for prim, visible, purpose in _walk(stage.GetPseudoRoot(), tc, _STAGE_PREDICATE):
        if prim.IsA(UsdGeom.Camera):
            cameras.append(prim)
        elif prim.IsA(UsdRender.Settings):
            settings_prims.append(prim)
        elif _light_kind(prim):
            (lights if visible else hidden_lights).append(prim)
        elif visible and purpose in RENDERED_PURPOSES and prim.IsA(UsdGeom.Gprim):
            drawn.append(prim)
        elif visible and purpose in RENDERED_PURPOSES and prim.IsA(UsdGeom.PointInstancer):
            instancers.append(prim)
    # Prototypes that live outside their instancer are drawn only through it.
    protos = {t for p in instancers
              for t in UsdGeom.PointInstancer(p).GetPrototypesRel().GetForwardedTargets()}
    if protos:
        drawn = [p for p in drawn if not _under_any(p.GetPath(), protos)]
        instancers = [p for p in instancers if not _under_any(p.GetPath(), protos)]
        lights = [p for p in lights if not _under_any(p.GetPath(), protos)]
    for prim in drawn + instancers:
        geometry.add(prim)
    geometry.warn_skipped()
    triangles, colors, ids, paths = geometry.arrays()

    settings = _find_render_settings(stage, settings_prims)
    cam_prim = _select_camera(stage, camera, cameras, settings, warn)
    xforms = geometry.xforms

    def read_lights(prims):
        return [_read_light(p, _light_kind(p), tc, xforms) for p in prims]

    return Scene(
        triangles=triangles, colors=colors, prim_ids=ids, prim_paths=paths,
        camera=_read_camera(cam_prim, tc, xforms) if cam_prim is not None else None,
        lights=_select_lights(read_lights(lights), read_lights(hidden_lights), wanted_lights,
                              warn),
        stage_path=stage.GetRootLayer().realPath,
        resolution=_resolution(stage, settings, tc) if settings is not None else None,
    )


__all__ = ["open_stage", "read_scene", "composition_warnings", "fan_triangulate",
           "tessellate_cube", "tessellate_sphere", "tessellate_cylinder", "tessellate_cone",
           "tessellate_capsule", "tessellate_plane", "DEFAULT_COLOR"]
