"""Read a USD stage into a :class:`~mdi_comp.scene.Scene` (with :mod:`mdi_comp.schema`, the only
modules that import ``pxr``).

:func:`open_stage` opens a stage with its payloads loaded and turns failures into one-line
:class:`~mdi_comp.errors.MdiCompError` messages; assets the stage refers to but this USD build
cannot open (MaterialX files, missing sublayers or references) become warnings instead.
:func:`read_scene` flattens the stage at one time code: world-space triangles of every visible,
shadow-casting gprim (meshes, implicit shapes, native instances, PointInstancers), the camera and
the UsdLux lights. Polygons are fan-triangulated where the fan lies in the face, ear-clipped
where it would fold (concave faces). Subdivision meshes are read as their control cage (one
warning a stage) unless ``refine`` asks for levels of Catmull-Clark (or Loop, or bilinear)
refinement. UsdLux lights the node cannot shadow are named in the warnings.

Importing this module registers the ``MdiShadowAPI`` schema (:mod:`mdi_comp.schema`) before any
stage is opened; ``mdi:*`` light settings are read through the attributes, so stages authored with
or without the schema read the same.

Matrices follow Gf's row-vector convention (``p_world = [p, 1] @ M``), as in :mod:`mdi_comp.scene`.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from collections import Counter
from collections.abc import Iterator

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender

from . import schema as _schema
from .camera import CONFORM_POLICIES, NOT_FOUR_NUMBERS, data_window_problem
from .errors import MdiCompError
from .scene import Camera, Light, Scene
from .settings import BUCKET_COUNTS, RESOLUTION_RANGE, samples_problem

_schema.register()  # before the first stage of the process: USD reads its schemas once

DEFAULT_COLOR = (0.18, 0.18, 0.18)
SPHERE_SEGMENTS = (48, 24)  # around the axis, pole to pole
ROUND_SIDES = 64  # sides of cylinders, cones and capsules
RENDERED_PURPOSES = ("default", "render")
# Triangles with a world coordinate beyond this are skipped (and reported), as non-finite ones
# are: squared distances to them overflow float32 (the MDIs' depths, the EXR headers' matrices).
MAX_COORDINATE = 1.0e15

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
    _schema.register()  # a no-op after the first call (and at import of this module)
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
# Validation of authored values. A bad value becomes one MdiCompError line naming the file that
# authors it, the prim and the attribute, raised while the stage is read (before any output).


def _file_of(prim: Usd.Prim, attr: Usd.Attribute | None = None, tc=None) -> str:
    """The file to name for a bad value of ``attr`` on ``prim``.

    Parameters
    ----------
    prim : Usd.Prim
    attr : Usd.Attribute, optional
        The attribute whose value is bad; None for composed values (transforms).
    tc : Usd.TimeCode, optional

    Returns
    -------
    str
        The strongest layer that authors ``attr`` (a sublayer or a reference, where the TD must
        look), else the stage's root layer; its real path, or its identifier when in memory.
    """
    layers = []
    if attr is not None:
        stack = attr.GetPropertyStack(tc if tc is not None else Usd.TimeCode.Default())
        layers = [spec.layer for spec in stack]
    layer = layers[0] if layers else prim.GetStage().GetRootLayer()
    return layer.realPath or layer.identifier


def _show(value) -> str:
    """A short, readable rendering of an authored value for an error line."""
    value = _to_python(value)
    if isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, (tuple, list)) and all(isinstance(v, float) for v in value):
        inner = ", ".join(f"{v:g}" for v in value)
        text = f"({inner})" if isinstance(value, tuple) else f"[{inner}]"  # a vector, an array
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _bad_value(prim: Usd.Prim, attr: Usd.Attribute, value, why: str, tc=None) -> MdiCompError:
    """``FILE: PRIM: ATTR VALUE: WHY`` (with the time code when the attribute is animated)."""
    when = ""
    if tc is not None and not tc.IsDefault() and attr.ValueMightBeTimeVarying():
        when = f" (at time {tc.GetValue():g})"
    return MdiCompError(f"{_file_of(prim, attr, tc)}: {prim.GetPath()}: {attr.GetName()} "
                        f"{_show(value)}{when}: {why}")


def _authored_type(attr: Usd.Attribute) -> str:
    """The type the strongest opinion authors (``string focalLength``), which can differ from
    the schema's type that ``attr.GetTypeName()`` reports."""
    for spec in attr.GetPropertyStack(Usd.TimeCode.Default()):
        name = str(getattr(spec, "typeName", "") or "")
        if name:
            return name
    return str(attr.GetTypeName()) or "no type"


def _real(value) -> float | None:
    """``value`` as a float when it is one real number (bools and arrays are not), else None."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        return None
    return float(value)


def _reals(value, n: int) -> list[float] | None:
    """``value`` as ``n`` real numbers when it is a vector of ``n`` (a Gf.Vec2f), else None."""
    if value is None or isinstance(value, (str, bytes)):
        return None
    try:
        items = [_real(v) for v in value]
    except TypeError:  # a scalar
        return None
    return items if len(items) == n and None not in items else None


def _integral(value) -> int | None:
    """``value`` as an int when it is an integer, or a real number with an integral value (an
    ``mdi:samples`` authored as float or double by a DCC without the schema), else None."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        return int(value)
    x = _real(value)
    return int(x) if x is not None and math.isfinite(x) and x.is_integer() else None


def _check_real(prim: Usd.Prim, attr: Usd.Attribute, value, tc=None, minimum: float | None = None,
                strict: bool = False, maximum: float | None = None) -> float:
    """A finite real number within bounds, or the error naming the prim and attribute.

    Parameters
    ----------
    prim, attr : the prim and the attribute the value was read from.
    value : the value as USD returns it.
    tc : Usd.TimeCode, optional
    minimum : float, optional
        Lower bound; excluded when ``strict``.
    maximum : float, optional
        Inclusive upper bound.

    Returns
    -------
    float

    Raises
    ------
    MdiCompError
        Not one number (a string, an array: "expected a number, authored as string"), NaN or
        infinite, or out of bounds.
    """
    x = _real(value)
    if x is None:
        raise _bad_value(prim, attr, value, f"expected a number, authored as "
                         f"{_authored_type(attr)}", tc)
    if not math.isfinite(x):
        raise _bad_value(prim, attr, value, "must be finite", tc)
    if minimum is not None and (x <= minimum if strict else x < minimum):
        raise _bad_value(prim, attr, value, f"must be {'>' if strict else '>='} {minimum:g}", tc)
    if maximum is not None and x > maximum:
        raise _bad_value(prim, attr, value, f"must be <= {maximum:g}", tc)
    return x


def _check_bool(prim: Usd.Prim, attr: Usd.Attribute, value, tc=None) -> bool:
    """A bool, or the error: ``bool("no")`` is True, so a string must not pass as one."""
    if not isinstance(value, (bool, np.bool_)):
        raise _bad_value(prim, attr, value, f"expected a bool, authored as "
                         f"{_authored_type(attr)}", tc)
    return bool(value)


def _world_transform(prim: Usd.Prim, xforms: UsdGeom.XformCache, what: str) -> np.ndarray:
    """``prim``'s local-to-world matrix, refused when it cannot place a camera or a light.

    Parameters
    ----------
    prim : Usd.Prim
    xforms : UsdGeom.XformCache
    what : str
        ``"camera"`` or ``"light"``, for the message.

    Returns
    -------
    numpy.ndarray
        (4, 4) float64, row-vector convention.

    Raises
    ------
    MdiCompError
        NaN or infinite entries (a NaN rotate or translate: every pixel would come out empty or
        shadowed), a projective part (the last column is not (0, 0, 0, 1)), or an axis scaled to
        zero (the light's or camera's frame cannot be built).
    """
    m = _matrix(xforms.GetLocalToWorldTransform(prim))
    where = f"{_file_of(prim)}: {prim.GetPath()}: {what} transform (its xformOps and its parents')"
    if not np.isfinite(m).all():
        raise MdiCompError(f"{where} has NaN or infinite entries")
    if np.abs(m[:, 3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9:
        raise MdiCompError(f"{where} is projective: its last column is {_show(tuple(m[:, 3]))}, "
                           "not (0, 0, 0, 1)")
    scale = np.linalg.norm(m[:3, :3], axis=1)
    # The same test as lights._orthonormal, plus a degenerate (flat) frame for the camera,
    # whose view matrix is the inverse.
    if scale.min() < 1e-12 or abs(np.linalg.det(m[:3, :3])) < 1e-9 * float(np.prod(scale)):
        raise MdiCompError(f"{where} is singular: an axis is scaled to 0 or two axes coincide")
    return m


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
    """A capsule: a cylinder (or cone) of ``height`` between two spherical caps.

    With equal radii the caps are hemispheres centred at +-height/2. With ``radius_top`` !=
    ``radius_bottom`` (Capsule_1) each end sphere touches the cone's slant tangentially, as
    pxr's GeomUtilCapsuleMeshGenerator builds it: slope s = (rb - rt) / height, the bottom sphere
    of radius rb sqrt(1 + s^2) centred at -s rb - height/2 below latitude atan(s), the top one of
    radius rt sqrt(1 + s^2) centred at -s rt + height/2 above it.
    """
    rb = float(radius_bottom)
    rt = rb if radius_top is None else float(radius_top)
    h = float(height)
    slope = (rb - rt) / h if h != 0.0 else 0.0  # no height: no cone to be tangent to
    seam = math.atan(slope)  # the caps' shared latitude, 0 for hemispheres
    r0, r1 = math.sqrt(rb * rb + (slope * rb) ** 2), math.sqrt(rt * rt + (slope * rt) ** 2)
    c0, c1 = -(slope * rb) - 0.5 * h, -(slope * rt) + 0.5 * h
    down = np.linspace(-seam, 0.5 * np.pi, rings + 1)[::-1]  # bottom: pole to seam, below
    up = np.linspace(seam, 0.5 * np.pi, rings + 1)  # top: seam to pole
    radii = np.concatenate([r0 * np.cos(down), r1 * np.cos(up)])
    radii[[0, -1]] = 0.0  # exact poles
    heights = np.concatenate([c0 - r0 * np.sin(down), c1 + r1 * np.sin(up)])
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


class _BadShape(Exception):
    """An implicit gprim's size or axis is not what its schema says: the prim is skipped."""


def _implicit_geometry(prim: Usd.Prim, tc: Usd.TimeCode):
    """Tessellate a Cube/Sphere/Cylinder(_1)/Cone/Capsule(_1)/Plane; None for other types.

    Raises
    ------
    _BadShape
        A size that is not a number (``string radius``) or an axis that is not X, Y or Z.
    """
    def get(name):
        attr = prim.GetAttribute(name)
        value = attr.Get(tc)
        if name == "axis":
            ok = isinstance(value, str) and value in ("X", "Y", "Z")
        else:
            ok = _real(value) is not None
        if not ok:  # NaN sizes pass: their triangles are skipped as non-finite
            raise _BadShape(f"{prim.GetPath()}: {name} {_show(value)} is "
                            f"{_authored_type(attr)}, expected "
                            f"{'X, Y or Z' if name == 'axis' else 'a number'}; prim skipped")
        return value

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
# Subdivision of a control cage, one level at a time in numpy. A cage is (points (V, 3),
# counts (F,), indices (C,)); each level also returns the cage face each new face comes from,
# so holes and face colours follow their faces. Creases and corner sharpness are not read.

SUBDIVISION_SCHEMES = ("catmullClark", "loop", "bilinear")


class _Topology:
    """Edges and incidences of a polygon cage whose faces all have 3 or more corners."""

    def __init__(self, n_points: int, counts: np.ndarray, indices: np.ndarray) -> None:
        starts = np.cumsum(counts) - counts
        self.indices = indices
        self.face_of = np.repeat(np.arange(len(counts)), counts)  # face of each corner
        first, size = starts[self.face_of], counts[self.face_of]
        pos = np.arange(len(indices)) - first
        self.next = first + (pos + 1) % size  # the following corner of the same face
        self.prev = first + (pos - 1) % size
        a, b = indices, indices[self.next]
        unique, inverse = np.unique(np.minimum(a, b) * n_points + np.maximum(a, b),
                                    return_inverse=True)
        self.corner_edge = inverse.reshape(-1)  # edge from each corner to the next
        self.edges = np.stack([unique // n_points, unique % n_points], axis=1)
        self.edge_uses = np.bincount(self.corner_edge, minlength=len(unique))
        self.valence = np.bincount(self.edges.reshape(-1), minlength=n_points)
        self.face_uses = np.bincount(indices, minlength=n_points)
        self.n_boundary = self._per_point(self.edge_uses == 1, n_points)
        self.n_nonmanifold = self._per_point(self.edge_uses > 2, n_points)

    def _per_point(self, edge_mask: np.ndarray, n_points: int) -> np.ndarray:
        return np.bincount(self.edges[edge_mask].reshape(-1), minlength=n_points)

    def edge_sum(self, values: np.ndarray, n_points: int, edge_mask=None) -> np.ndarray:
        """Per point: the sum of ``values`` (one per edge) over its edges in ``edge_mask``."""
        keep = slice(None) if edge_mask is None else edge_mask
        out = np.zeros((n_points, 3))
        np.add.at(out, self.edges[keep, 0], values[keep])
        np.add.at(out, self.edges[keep, 1], values[keep])
        return out

    def neighbour_sum(self, points: np.ndarray, edge_mask=None) -> np.ndarray:
        """Per point: the sum of the other ends of its edges (those in ``edge_mask``)."""
        keep = slice(None) if edge_mask is None else edge_mask
        edges = self.edges[keep]
        out = np.zeros_like(points)
        np.add.at(out, edges[:, 0], points[edges[:, 1]])
        np.add.at(out, edges[:, 1], points[edges[:, 0]])
        return out

    def interior(self) -> np.ndarray:
        """Points in a closed fan of faces: each of their edges is shared by two faces."""
        return ((self.n_boundary == 0) & (self.n_nonmanifold == 0) & (self.valence >= 3)
                & (self.face_uses == self.valence))

    def boundary_rule(self, points: np.ndarray, new: np.ndarray, corners_sharp: bool) -> None:
        """Boundary points of ``new`` in place: the cubic B-spline rule along the boundary.

        With ``corners_sharp`` (``interpolateBoundary = edgeAndCorner``, USD's default) points
        of a single face stay fixed.
        """
        smooth = (self.n_boundary == 2) & (self.n_nonmanifold == 0)
        if corners_sharp:
            smooth &= self.face_uses > 1
        nsum = self.neighbour_sum(points, self.edge_uses == 1)
        new[smooth] = 0.75 * points[smooth] + 0.125 * nsum[smooth]


def catmull_clark(points, counts, indices, bilinear: bool = False, corners_sharp: bool = True):
    """One level of Catmull-Clark (or bilinear) subdivision of a polygon cage.

    Parameters
    ----------
    points : numpy.ndarray
        (V, 3) float64 cage points.
    counts, indices : numpy.ndarray
        ``faceVertexCounts`` (all >= 3) and ``faceVertexIndices`` (int64).
    bilinear : bool
        Split the faces without smoothing (the ``bilinear`` scheme).
    corners_sharp : bool
        Keep boundary points of a single face fixed (``edgeAndCorner``); smooth them otherwise.

    Returns
    -------
    points : numpy.ndarray
        (V + E + F, 3): the moved cage points, then one point per edge, then one per face.
    counts, indices : numpy.ndarray
        One quad per cage corner, wound as its face.
    parents : numpy.ndarray
        (C,) the cage face of each quad.
    """
    n_points = len(points)
    topo = _Topology(n_points, counts, indices)
    face_pts = np.zeros((len(counts), 3))
    np.add.at(face_pts, topo.face_of, points[indices])
    face_pts /= counts[:, None]
    mid = 0.5 * (points[topo.edges[:, 0]] + points[topo.edges[:, 1]])
    if bilinear:
        edge_pts, vert_pts = mid, points.copy()
    else:
        face_sum = np.zeros_like(mid)
        np.add.at(face_sum, topo.corner_edge, face_pts[topo.face_of])
        edge_pts = np.where((topo.edge_uses == 2)[:, None], 0.5 * mid + 0.25 * face_sum, mid)
        vert_pts = _catmull_clark_points(points, topo, face_pts, mid, corners_sharp)
    n_edges = len(topo.edges)
    quads = np.stack([indices, n_points + topo.corner_edge, n_points + n_edges + topo.face_of,
                      n_points + topo.corner_edge[topo.prev]], axis=1)
    return (np.concatenate([vert_pts, edge_pts, face_pts]), np.full(len(quads), 4, np.int64),
            quads.reshape(-1), topo.face_of)


def _catmull_clark_points(points, topo: _Topology, face_pts, mid, corners_sharp) -> np.ndarray:
    """Moved cage points: (Q + 2R + (n - 3)P) / n inside, the B-spline rule on boundaries.

    Q is the mean of the adjacent face points, R the mean of the adjacent edge midpoints.
    Non-manifold and isolated points stay where they are.
    """
    new = points.copy()
    inside = topo.interior()
    n = topo.valence[inside, None].astype(np.float64)
    q_sum = np.zeros_like(points)
    np.add.at(q_sum, topo.indices, face_pts[topo.face_of])
    r_sum = topo.edge_sum(mid, len(points))
    new[inside] = (q_sum[inside] / n + 2.0 * r_sum[inside] / n + (n - 3.0) * points[inside]) / n
    topo.boundary_rule(points, new, corners_sharp)
    return new


def loop_subdivide(points, indices, corners_sharp: bool = True):
    """One level of Loop subdivision of a triangle cage.

    Parameters
    ----------
    points : numpy.ndarray
        (V, 3) float64 cage points.
    indices : numpy.ndarray
        (3T,) corners of the triangles.
    corners_sharp : bool
        As :func:`catmull_clark`.

    Returns
    -------
    points : numpy.ndarray
        (V + E, 3): the moved cage points, then one point per edge.
    counts, indices : numpy.ndarray
        Four triangles per cage triangle, wound as it.
    parents : numpy.ndarray
        (4T,) the cage triangle of each new triangle.
    """
    n_points, n_tris = len(points), len(indices) // 3
    topo = _Topology(n_points, np.full(n_tris, 3, np.int64), indices)
    a, b = points[topo.edges[:, 0]], points[topo.edges[:, 1]]
    opposite = np.zeros_like(a)
    np.add.at(opposite, topo.corner_edge, points[indices[topo.prev]])
    inner = (topo.edge_uses == 2)[:, None]
    edge_pts = np.where(inner, 0.375 * (a + b) + 0.125 * opposite, 0.5 * (a + b))
    new = points.copy()
    inside = topo.interior()
    n = topo.valence[inside, None].astype(np.float64)
    beta = (0.625 - (0.375 + 0.25 * np.cos(2.0 * np.pi / n)) ** 2) / n
    new[inside] = (1.0 - n * beta) * points[inside] + beta * topo.neighbour_sum(points)[inside]
    topo.boundary_rule(points, new, corners_sharp)
    v = indices.reshape(-1, 3)
    e = n_points + topo.corner_edge.reshape(-1, 3)  # edges (v0 v1), (v1 v2), (v2 v0)
    tris = np.stack([np.stack([v[:, 0], e[:, 0], e[:, 2]], 1),
                     np.stack([e[:, 0], v[:, 1], e[:, 1]], 1),
                     np.stack([e[:, 2], e[:, 1], v[:, 2]], 1),
                     np.stack([e[:, 0], e[:, 1], e[:, 2]], 1)], axis=1)
    return (np.concatenate([new, edge_pts]), np.full(4 * n_tris, 3, np.int64),
            tris.reshape(-1), np.repeat(np.arange(n_tris), 4))


def subdivide(points, counts, indices, levels: int, scheme: str = "catmullClark",
              corners_sharp: bool = True):
    """``levels`` levels of subdivision of a cage.

    Parameters
    ----------
    points, counts, indices : array_like
        The cage; faces with fewer than 3 corners are dropped first.
    levels : int
    scheme : str
        ``catmullClark``, ``loop`` (triangle cages only) or ``bilinear``.
    corners_sharp : bool
        As :func:`catmull_clark`.

    Returns
    -------
    points, counts, indices : numpy.ndarray
        The refined cage.
    parents : numpy.ndarray
        (F',) the index in the *given* ``counts`` of each refined face's cage face.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    counts = np.asarray(counts, np.int64).reshape(-1)
    indices = np.asarray(indices, np.int64).reshape(-1)
    keep = counts >= 3
    parents = np.flatnonzero(keep)
    indices = indices[np.repeat(keep, counts)]
    counts = counts[keep]
    if scheme == "loop" and (counts != 3).any():
        raise ValueError("loop subdivision needs a triangle cage")
    for _ in range(int(levels)):
        if scheme == "loop":
            points, counts, indices, parent = loop_subdivide(points, indices, corners_sharp)
        else:
            points, counts, indices, parent = catmull_clark(
                points, counts, indices, bilinear=scheme == "bilinear",
                corners_sharp=corners_sharp)
        parents = parents[parent]
    return points, counts, indices, parents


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


def _cross3(a, b) -> list:
    """The cross products of vectors held as [x, y, z] arrays (numpy is slow along an axis
    of 3, so coordinates are kept apart)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _folded(n1, n2) -> np.ndarray:
    """Whether triangle normal ``n1`` turns against the face normal ``n2`` ([x, y, z] arrays).

    A triangle of no area (collinear corners) folds nothing, nor rounding in a flat face; a
    bent face folds nothing while each triangle stays within 90 degrees of the face's normal.
    """
    d = _dot3(n1, n2)
    return (d < 0.0) & (d * d > 1e-18 * _dot3(n1, n1) * _dot3(n2, n2))


def _folded_quads(points, counts, indices, quads) -> np.ndarray:
    """The quads among ``quads`` whose fan (a, b, c), (a, c, d) folds over itself (b or d is
    reflex: the diagonal ac is outside the quad)."""
    if len(quads) == len(counts):  # a quad mesh without holes: no gather
        idx = indices.reshape(-1, 4).T
    else:
        idx = indices[(np.cumsum(counts) - counts)[quads] + np.arange(4)[:, None]]
    # idx: (4, F), the corners a, b, c, d
    if len(quads) and not (idx.min() >= 0 and idx.max() < len(points)):
        ok = ((idx >= 0) & (idx < len(points))).all(axis=0)  # others are skipped later
        quads, idx = quads[ok], idx[:, ok]
    # In float32, USD's point3f: half the memory traffic of float64 over millions of quads.
    xyz = points.T.astype(np.float32)
    a, b, c, d = ([xyz[k][i] for k in range(3)] for i in idx)
    ac = [c[k] - a[k] for k in range(3)]
    n1 = _cross3([b[k] - a[k] for k in range(3)], ac)
    n2 = _cross3(ac, [d[k] - a[k] for k in range(3)])
    # A triangle turns against the quad's normal n1 + n2 when n . (n1 + n2) < 0; a triangle of
    # no area (b or d on the diagonal) does not, nor float32 rounding in a flat quad.
    nn1, nn2, n12 = _dot3(n1, n1), _dot3(n2, n2), _dot3(n1, n2)
    tol = np.float32(1e-5) * (nn1 + nn2)
    return quads[(nn1 + n12 < -tol) | (nn2 + n12 < -tol)]


def _folded_polygons(points, indices, corners, faces, polygons) -> np.ndarray:
    """The faces among ``polygons`` whose fan has a triangle that turns against the face (the
    sum of its fan's triangle normals, which is the Newell normal)."""
    rows = np.flatnonzero(np.isin(faces, polygons))
    tri = indices[corners[rows]]
    tri[(tri < 0) | (tri >= len(points))] = 0  # skipped later
    x = [[points[tri[:, k], c] for c in range(3)] for k in range(3)]
    n = _cross3([x[1][c] - x[0][c] for c in range(3)], [x[2][c] - x[0][c] for c in range(3)])
    f = faces[rows]
    new = np.r_[True, f[1:] != f[:-1]]  # each face's triangles follow one another
    group = np.cumsum(new) - 1
    face = [np.add.reduceat(v, np.flatnonzero(new))[group] for v in n]
    return np.unique(f[_folded(n, face)])


def _folded_fans(points, counts, indices, corners, faces) -> np.ndarray:
    """The faces whose fan folds over itself: not every triangle of it turns the face's way
    around its first corner. A fan that does not fold is its face (a convex face, or a
    concave one seen whole from that corner: a dart from its reflex corner)."""
    if not len(counts) or counts.max() <= 3:  # triangles only: nothing to fold
        return np.zeros(0, np.int64)
    drawn = np.zeros(len(counts), bool)
    drawn[faces] = True  # not a hole
    with np.errstate(invalid="ignore", over="ignore"):  # NaN points: never folded
        quads = _folded_quads(points, counts, indices, np.flatnonzero(drawn & (counts == 4)))
        polygons = np.flatnonzero(drawn & (counts > 4))
        if not len(polygons):
            return quads
        return np.concatenate([quads, _folded_polygons(points, indices, corners, faces,
                                                       polygons)])


def _plane_coords(p: np.ndarray) -> np.ndarray:
    """(N, 2) coordinates of a polygon's corners in its plane, wound counter-clockwise."""
    q = p - p.mean(axis=0)
    normal = np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)
    normal /= np.linalg.norm(normal)
    u = np.cross(normal, np.eye(3)[int(np.argmin(np.abs(normal)))])
    u /= np.linalg.norm(u)
    return np.stack([q @ u, q @ np.cross(normal, u)], axis=1) / max(np.abs(q).max(), 1e-300)


def _ear_clip(q: np.ndarray) -> list[tuple[int, int, int]] | None:
    """Triangles (corner numbers) of a counter-clockwise simple polygon ``q`` ((N, 2)) by ear
    clipping, None when it has no ear (it crosses itself)."""
    left = list(range(len(q)))
    out = []
    while len(left) > 3:
        m = len(left)
        r = q[left]
        a, b = r - np.roll(r, 1, axis=0), np.roll(r, -1, axis=0) - r
        turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        reflex = np.flatnonzero(turn <= 1e-12)
        ear = None
        for k in np.flatnonzero(turn > 1e-12):
            tri = r[[(k - 1) % m, k, (k + 1) % m]]
            others = reflex[(reflex != (k - 1) % m) & (reflex != (k + 1) % m)]
            if not len(others) or not _inside(r[others], tri).any():
                ear = int(k)
                break
        if ear is None:
            return None
        out.append((left[(ear - 1) % m], left[ear], left[(ear + 1) % m]))
        del left[ear]
    out.append(tuple(left))
    return out


def _inside(pts: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Whether each 2-D point is in the counter-clockwise triangle ``tri`` or on its edges,
    not counting points on its corners."""
    inside = np.ones(len(pts), bool)
    for i in range(3):
        o, e = tri[i], tri[(i + 1) % 3] - tri[i]
        inside &= e[0] * (pts[:, 1] - o[1]) - e[1] * (pts[:, 0] - o[0]) >= -1e-12
    on_corner = (np.abs(pts[:, None] - tri[None]).max(axis=2) <= 1e-12).any(axis=1)
    return inside & ~on_corner


def triangulate(points, counts, indices, holes=None) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate polygon faces: convex ones as :func:`fan_triangulate` does, the others (an
    L-shaped hexagon, a dart) by ear clipping in their plane.

    Parameters
    ----------
    points : array_like
        (V, 3) point positions.
    counts, indices : array_like of int
        ``faceVertexCounts`` and ``faceVertexIndices``.
    holes : array_like of int, optional
        ``holeIndices``: faces to drop.

    Returns
    -------
    corners, faces : numpy.ndarray
        As :func:`fan_triangulate`, each face's triangles where its fan put them. A face with an
        index out of range, no area or no ear (one that crosses itself) keeps its fan.
    """
    corners, faces = fan_triangulate(counts, holes)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    counts = np.asarray(counts, np.int64).reshape(-1)
    indices = np.asarray(indices, np.int64).reshape(-1)
    concave = _folded_fans(points, counts, indices, corners, faces)
    if not len(concave):  # the usual case: every fan already lies in its face
        return corners, faces
    ntri = np.bincount(faces, minlength=len(counts))
    corners = corners.copy()
    first_tri = np.cumsum(ntri) - ntri
    starts = np.cumsum(counts) - counts
    for f in concave:
        n = int(counts[f])
        p = points[indices[starts[f]:starts[f] + n]]
        tris = _ear_clip(_plane_coords(p)) if np.isfinite(p).all() else None
        if tris is not None:
            corners[first_tri[f]:first_tri[f] + n - 2] = starts[f] + np.asarray(tris)
    return corners, faces


def _display_color(prim: Usd.Prim, tc: Usd.TimeCode, warn=None):
    """(values (N, 3) float32, interpolation) of displayColor, inherited if constant; or None
    (grey), warned when it is not numbers in threes (``string primvars:displayColor``)."""
    primvar = UsdGeom.PrimvarsAPI(prim).FindPrimvarWithInheritance("displayColor")
    if not primvar or not primvar.HasValue():
        return None
    flat = primvar.ComputeFlattened(tc)
    if flat is None:  # bad indices: USD posts its own warning
        return None
    raw = np.asarray(flat)
    if raw.dtype.kind not in "iuf" or raw.size % 3:
        if warn is not None:
            warn(f"{prim.GetPath()}: displayColor is {_authored_type(primvar.GetAttr())}, "
                 "expected color3f[]; using grey")
        return None
    values = _array(raw, np.float32, 3)
    return (values, str(primvar.GetInterpolation())) if len(values) else None


def _color_count_ok(prim, values, interp, sizes: dict, warn) -> bool:
    """Whether ``values`` are enough for ``interp``; warns (grey is used) when not."""
    needed = sizes.get(interp)
    if needed is None or len(values) < needed:
        warn(f"{prim.GetPath()}: displayColor has {len(values)} values, {interp} needs "
             f"{needed}; using grey")
        return False
    return True


def _mesh_colors(prim, tc, n_points, n_faces, n_corners, corners, tri, faces, warn):
    """Per-triangle displayColor of a mesh (mean of the corners for vertex/faceVarying)."""
    grey = np.broadcast_to(np.float32(DEFAULT_COLOR), (len(tri), 3))
    found = _display_color(prim, tc, warn)
    if found is None:
        return grey
    values, interp = found
    sizes = {"constant": 1, "uniform": n_faces, "vertex": n_points, "varying": n_points,
             "faceVarying": n_corners}
    if not _color_count_ok(prim, values, interp, sizes, warn):
        return grey
    if interp == "constant":
        return np.broadcast_to(values[0], (len(tri), 3))
    if interp == "uniform":
        return values[faces]
    if interp == "faceVarying":
        return values[corners].mean(axis=1)
    return values[tri].mean(axis=1)


def _face_colors(prim, tc, n_points: int, counts: np.ndarray, indices: np.ndarray, warn):
    """(F, 3) displayColor per cage face (the mean of its corners for vertex/faceVarying)."""
    n_faces = len(counts)
    grey = np.broadcast_to(np.float32(DEFAULT_COLOR), (n_faces, 3))
    found = _display_color(prim, tc, warn)
    if found is None:
        return grey
    values, interp = found
    sizes = {"constant": 1, "uniform": n_faces, "vertex": n_points, "varying": n_points,
             "faceVarying": len(indices)}
    if not _color_count_ok(prim, values, interp, sizes, warn):
        return grey
    if interp == "constant":
        return np.broadcast_to(values[0], (n_faces, 3))
    if interp == "uniform":
        return values[:n_faces]
    per_corner = values[:len(indices)] if interp == "faceVarying" else values[indices]
    sums = np.zeros((n_faces, 3))
    np.add.at(sums, np.repeat(np.arange(n_faces), counts), per_corner)
    return (sums / np.maximum(counts, 1)[:, None]).astype(np.float32)


def _mesh_array(prim: Usd.Prim, attr: Usd.Attribute, tc, width: int | None, warn):
    """A mesh attribute as a numpy array, or None (warned) when it has the wrong type.

    ``width`` 3 asks for (N, 3) real points, None for a 1-D integer array (counts, indices):
    a ``string points``, ``float2[] points`` or ``float[] faceVertexCounts`` cannot be read as
    the mesh it was meant to be, so the mesh is skipped as one with broken topology is.
    """
    value = attr.Get(tc)
    if value is None:
        return np.zeros((0, width) if width else 0, np.float64 if width else np.int64)
    arr = np.asarray(value)
    if width:
        expected = "point3f[]"
        ok = arr.dtype.kind in "iuf" and arr.ndim == 2 and arr.shape[1] == width
    else:
        expected = "int[]"
        ok = arr.dtype.kind in "iu" and arr.ndim == 1
    if not ok:
        warn(f"{prim.GetPath()}: {attr.GetName()} is {_authored_type(attr)}, expected "
             f"{expected}; mesh skipped")
        return None
    return _array(arr, np.float64 if width else np.int64, width)


def _mesh_cage(prim: Usd.Prim, mesh: UsdGeom.Mesh, tc: Usd.TimeCode, warn):
    """(points, counts, indices) of a mesh with consistent counts, or None (warned)."""
    points = _mesh_array(prim, mesh.GetPointsAttr(), tc, 3, warn)
    counts = _mesh_array(prim, mesh.GetFaceVertexCountsAttr(), tc, None, warn)
    indices = _mesh_array(prim, mesh.GetFaceVertexIndicesAttr(), tc, None, warn)
    holes = _mesh_array(prim, mesh.GetHoleIndicesAttr(), tc, None, warn)  # read again later
    if points is None or counts is None or indices is None or holes is None:
        return None
    if not len(points) or not len(counts):
        return None
    negative = int((counts < 0).sum())
    if negative:
        warn(f"{prim.GetPath()}: faceVertexCounts has {negative} negative "
             f"count{'s' if negative > 1 else ''}; mesh skipped")
        return None
    if counts.sum() != len(indices):
        warn(f"{prim.GetPath()}: faceVertexCounts sum to {counts.sum()} but there are "
             f"{len(indices)} faceVertexIndices; mesh skipped")
        return None
    return points, counts, indices


def _refine_scheme(prim: Usd.Prim, mesh: UsdGeom.Mesh, cage, refine: int, warn) -> str | None:
    """The scheme to refine the mesh with, or None to read its cage as the surface."""
    scheme = str(mesh.GetSubdivisionSchemeAttr().Get())
    if refine <= 0 or scheme == "none":
        return None
    points, counts, indices = cage
    if ((indices < 0) | (indices >= len(points))).any():
        return None  # the cage path skips (and reports) the broken faces
    if scheme not in SUBDIVISION_SCHEMES:
        warn(f"{prim.GetPath()}: unknown subdivisionScheme {scheme!r}; refined as catmullClark")
        scheme = "catmullClark"
    if scheme == "loop" and (counts[counts >= 3] != 3).any():
        warn(f"{prim.GetPath()}: loop subdivision needs triangles; refined as catmullClark")
        scheme = "catmullClark"
    return scheme


def _cage_triangles(prim, mesh, tc, cage, warn):
    """(points, triangles, colours) of the cage itself (:func:`triangulate`)."""
    points, counts, indices = cage
    corners, faces = triangulate(points, counts, indices, mesh.GetHoleIndicesAttr().Get(tc))
    tri = indices[corners]
    bad = ((tri < 0) | (tri >= len(points))).any(axis=1)
    if bad.any():
        warn(f"{prim.GetPath()}: {int(bad.sum())} triangles with out-of-range point indices "
             "skipped")
        corners, faces, tri = corners[~bad], faces[~bad], tri[~bad]
    colors = _mesh_colors(prim, tc, len(points), len(counts), len(indices), corners, tri, faces,
                          warn)
    return points, tri, colors


def _refined_triangles(prim, mesh, tc, cage, scheme: str, refine: int, warn):
    """(points, triangles, colours) after ``refine`` levels of ``scheme``; holes stay holes."""
    points, counts, indices = cage
    colors = _face_colors(prim, tc, len(points), counts, indices, warn)
    boundary = str(mesh.GetInterpolateBoundaryAttr().Get(tc))
    points, counts, indices, parents = subdivide(points, counts, indices, refine, scheme,
                                                 corners_sharp=boundary != "edgeOnly")
    holes = _array(mesh.GetHoleIndicesAttr().Get(tc), np.int64)
    is_hole = np.zeros(len(cage[1]), bool)
    is_hole[holes[(holes >= 0) & (holes < len(is_hole))]] = True
    corners, faces = triangulate(points, counts, indices, np.flatnonzero(is_hole[parents]))
    return points, indices[corners], colors[parents[faces]]


def _mesh_geometry(prim: Usd.Prim, tc: Usd.TimeCode, warn, refine: int = 0):
    """(points, triangles, colours) of a UsdGeom.Mesh, or None if it has no usable faces.

    Meshes whose ``subdivisionScheme`` is not ``none`` are refined ``refine`` levels; with
    ``refine = 0`` the control cage is the surface.
    """
    mesh = UsdGeom.Mesh(prim)
    cage = _mesh_cage(prim, mesh, tc, warn)
    if cage is None:
        return None
    scheme = _refine_scheme(prim, mesh, cage, refine, warn)
    if scheme is None:
        return _cage_triangles(prim, mesh, tc, cage, warn)
    return _refined_triangles(prim, mesh, tc, cage, scheme, refine, warn)


def _gprim_geometry(prim: Usd.Prim, tc: Usd.TimeCode, warn, refine: int = 0):
    """(points (V, 3), triangles (T, 3), colours (T, 3), left_handed) in local space, or None."""
    if prim.IsA(UsdGeom.Mesh):
        geo = _mesh_geometry(prim, tc, warn, refine)
    else:
        try:
            shape = _implicit_geometry(prim, tc)
        except _BadShape as exc:
            warn(str(exc))
            return None
        if shape is None:
            return None
        found = _display_color(prim, tc, warn)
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
    """Accumulates world-space triangles of gprims and PointInstancer prototypes.

    Each gprim's triangles are kept under (its path, its link path): the path whose
    ``collection:shadowLink`` membership decides whether they cast for a light. That is the
    gprim's own path, but for a prototype that lives outside its PointInstancer it is the
    instancer's (two instancers sharing ``/Protos/box`` are linked apart, as UsdLux links the
    instancer prims).
    """

    def __init__(self, stage: Usd.Stage, tc: Usd.TimeCode, warn, refine: int = 0,
                 nthreads: int = 1) -> None:
        from . import _core  # here, not at import: the schema registers without the extension

        self.stage, self.tc, self.warn, self.refine = stage, tc, warn, int(refine)
        self.nthreads, self._place = nthreads, _core.place_triangles
        self.xforms = UsdGeom.XformCache(tc)
        self.triangles: list[np.ndarray] = []
        self.colors: list[np.ndarray] = []
        self.ids: list[np.ndarray] = []
        self.paths: dict[tuple[str, str], int] = {}
        self.non_finite: Counter = Counter()
        self.out_of_range: Counter = Counter()
        self.unsupported: Counter = Counter()
        self.cages: set[str] = set()  # meshes with a subdivisionScheme read as their cage
        self.warn_lights = True  # lights in prototypes: warned unless --light chose the lights
        self._warned_lights: set[str] = set()

    def _relative(self, prim: Usd.Prim, root: Usd.Prim | None) -> np.ndarray:
        """Local-to-world of ``prim``, or local-to-``root`` (root's own transform excluded)."""
        if root is None:
            return _matrix(self.xforms.GetLocalToWorldTransform(prim))
        return _matrix(self.xforms.ComputeRelativeTransform(prim, root)[0])

    def add(self, prim: Usd.Prim, root: Usd.Prim | None = None, base=_IDENTITY,
            stack: tuple = (), link: str | None = None) -> None:
        """Add a gprim or PointInstancer; its transform is ``relative(prim, root) @ base[k]``;
        ``link`` is the path that links it to lights (None: its own)."""
        if prim.IsA(UsdGeom.PointInstancer):
            self._add_instancer(prim, root, base, stack, link)
        elif _is_tessellated(prim):
            geo = _gprim_geometry(prim, self.tc, self.warn, self.refine)
            if geo is not None:
                self._note_cage(prim)
                with np.errstate(invalid="ignore", over="ignore"):  # inf scales: NaN corners,
                    mats = self._relative(prim, root) @ base  # which _emit skips and reports
                self._emit(str(prim.GetPath()), geo, mats, link)
        elif prim.IsA(UsdGeom.Gprim):
            self.unsupported[prim.GetTypeName()] += 1

    def _note_cage(self, prim: Usd.Prim) -> None:
        """Count a mesh that is read as its control cage though it has a subdivisionScheme."""
        if self.refine == 0 and prim.IsA(UsdGeom.Mesh):
            scheme = UsdGeom.Mesh(prim).GetSubdivisionSchemeAttr().Get()
            if scheme != UsdGeom.Tokens.none:
                self.cages.add(str(prim.GetPath()))

    def _emit(self, path: str, geo, mats: np.ndarray, link: str | None = None) -> None:
        points, tri, colors, left = geo
        if not len(tri):
            return
        k = len(mats)
        # Placed natively: corners moved in double, stored as float32, mirrored instances'
        # corners reversed, each triangle marked finite (numpy's (V, 3) broadcasts cost 10x).
        with np.errstate(invalid="ignore", over="ignore"):  # NaN transforms: marked below
            flip = ((np.linalg.det(mats[:, :3, :3]) < 0) != left).astype(np.uint8)
        tris = np.empty((k * len(tri), 3, 3), np.float32)
        finite = np.empty(k * len(tri), np.uint8)
        self._place(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(tri, np.int64),
                    np.ascontiguousarray(mats, np.float64), flip, tris, finite, self.nthreads)
        cols = np.broadcast_to(colors, (k, *colors.shape)).reshape(-1, 3)
        keep = finite.view(bool)
        if not finite.all():
            self.non_finite[path] += int((~keep).sum())
        # Two reductions, no copy, for the usual all-in-range case (NaN corners fail it too).
        if len(tris) and not -MAX_COORDINATE <= tris.min() <= tris.max() <= MAX_COORDINATE:
            near = (np.abs(tris) <= MAX_COORDINATE).all(axis=(1, 2))
            far = int((keep & ~near).sum())
            if far:
                self.out_of_range[path] += far
            keep = keep & near
        if not keep.all():
            tris, cols = tris[keep], cols[keep]
        if not len(tris):
            return
        pid = self.paths.setdefault((path, link or path), len(self.paths))
        self.triangles.append(tris)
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

    def _add_instancer(self, prim, root, base, stack, link=None) -> None:
        path = prim.GetPath()
        if path in stack:
            self.warn(f"{path}: PointInstancer instances itself; recursion stopped")
            return
        instancer = UsdGeom.PointInstancer(prim)
        found = self._instances(instancer)
        if found is None:
            return
        xforms, indices = found
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite: skipped in _emit
            inst_base = self._relative(prim, root) @ base  # (K, 4, 4)
        for j, target in enumerate(instancer.GetPrototypesRel().GetForwardedTargets()):
            sel = xforms[indices == j]
            proto = self.stage.GetPrimAtPath(target)
            if not len(sel):
                continue
            if not proto:
                self.warn(f"{path}: prototype {target} does not exist")
                continue
            with np.errstate(invalid="ignore", over="ignore"):
                mats = (sel[None, :] @ inst_base[:, None]).reshape(-1, 4, 4)
            # A prototype under the instancer links by its own paths (the instancer's among
            # their prefixes); one outside it by the instancer's, or the outer link's.
            inner = link if link is not None or target.HasPrefix(path) else str(path)
            # The instancer is visible and rendered: start the prototype's state from there.
            for p, visible, purp in _walk(proto, self.tc, _PROTOTYPE_PREDICATE):
                if visible and _is_light(p):
                    self._warn_instanced_light(p, path)
                if visible and purp in RENDERED_PURPOSES:
                    self.add(p, proto, mats, stack + (path,), inner)

    def _warn_instanced_light(self, prim: Usd.Prim, instancer: Sdf.Path) -> None:
        """One warning per light inside a PointInstancer's prototypes (lights are not
        instanced: the node would need one MDI per instance)."""
        key = str(prim.GetPath())
        if self.warn_lights and key not in self._warned_lights:
            self._warned_lights.add(key)
            self.warn(f"{key}: {_light_what(prim)} gets no shadow channel: it is inside the "
                      f"prototypes of PointInstancer {instancer}")

    def warn_skipped(self) -> None:
        for path, n in self.non_finite.items():
            self.warn(f"{path}: {n} triangles with non-finite points skipped")
        for path, n in self.out_of_range.items():
            self.warn(f"{path}: {n} triangles with points beyond {MAX_COORDINATE:g} scene units "
                      "skipped")
        for type_name, n in self.unsupported.items():
            self.warn(f"{n} {type_name} prim(s) skipped: only meshes and implicit surfaces cast "
                      "shadows")
        if self.cages:
            n = len(self.cages)
            # Once a stage: USD's fallback scheme is catmullClark, so most exported meshes.
            them = "them" if n > 1 else "it"
            self.warn(f"{n} mesh{'es' if n > 1 else ''} with a subdivisionScheme (e.g. "
                      f"{min(self.cages)}) read as {'their' if n > 1 else 'its'} control cage: "
                      f"--refine N subdivides {them} N levels")

    def arrays(self):
        """(triangles, colours, prim ids, prim paths, link paths), as :class:`Scene` holds
        them."""
        if not self.triangles:
            return (np.zeros((0, 3, 3), np.float32), np.zeros((0, 3), np.float32),
                    np.zeros(0, np.int32), [], [])
        return (np.concatenate(self.triangles), np.concatenate(self.colors),
                np.concatenate(self.ids), [p for p, _ in self.paths],
                [link for _, link in self.paths])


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


def _first_product(stage: Usd.Stage, settings):
    """The first RenderProduct of ``settings``, or None."""
    path = _first_target(settings.GetProductsRel())
    prim = stage.GetPrimAtPath(path) if path is not None else None
    return UsdRender.Product(prim) if prim and prim.IsA(UsdRender.Product) else None


def _settings_layers(stage: Usd.Stage, settings) -> list:
    """The first product, then the settings: a product's authored value overrides the settings'
    (UsdRenderProduct carries UsdRenderSettingsBase as overrides)."""
    product = _first_product(stage, settings)
    return [product, settings] if product is not None else [settings]


def _authored_attr(schemas, getter: str, tc):
    """(schema, attribute, value) of the first authored value of ``getter`` over ``schemas``,
    or None."""
    for schema in schemas:
        attr = getattr(schema, getter)()
        if attr and attr.HasAuthoredValue():
            value = attr.Get(tc)
            if value is not None:
                return schema, attr, value
    return None


def _authored(schemas, getter: str, tc):
    """The first authored value of attribute ``getter`` over ``schemas``, or None."""
    found = _authored_attr(schemas, getter, tc)
    return None if found is None else found[2]


def _settings_camera(stage: Usd.Stage, settings) -> Sdf.Path | None:
    """The ``camera`` of the first product, else that of the render settings."""
    for schema in _settings_layers(stage, settings):
        path = _first_target(schema.GetCameraRel())
        if path is not None:
            return path
    return None


def _settings_reals(stage: Usd.Stage, settings, getter: str, tc, n: int):
    """(prim, attribute, value, ``n`` reals or None) of the first product's authored
    ``getter``, else the settings', or None when neither authors it."""
    found = _authored_attr(_settings_layers(stage, settings), getter, tc)
    if found is None:
        return None
    schema, attr, value = found
    return schema.GetPrim(), attr, value, _reals(value, n)


def _resolution(stage: Usd.Stage, settings, tc) -> tuple[int, int] | None:
    """Authored ``resolution`` of the first product, else of the settings.

    Raises
    ------
    MdiCompError
        Not two integers (a ``string "64x36"`` would be read as 6 x 4), or an image of less than
        1 x 1 or more pixels than the renderer takes, named with its file, prim and attribute.
    """
    from .pipeline import MAX_PIXELS  # the renderer's limit, as for --resolution

    found = _settings_reals(stage, settings, "GetResolutionAttr", tc, 2)
    if found is None:
        return None
    prim, attr, value, size = found
    if size is None or not all(math.isfinite(v) and v.is_integer() for v in size):
        raise _bad_value(prim, attr, value, f"expected two integers (an int2), authored as "
                         f"{_authored_type(attr)}", tc)
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1 or width * height > MAX_PIXELS:
        raise _bad_value(prim, attr, value, f"must be at least 1x1 and at most {MAX_PIXELS} "
                         "pixels", tc)
    return width, height


def _data_window_ndc(stage: Usd.Stage, settings, tc) -> tuple[tuple, str] | None:
    """Authored ``dataWindowNDC`` (xmin, ymin, xmax, ymax) of the first product, else of the
    settings, and what to name for it (``FILE: PRIM: dataWindowNDC``), or None when unauthored.

    Raises
    ------
    MdiCompError
        Not four finite numbers with xmin < xmax and ymin < ymax.
    """
    found = _settings_reals(stage, settings, "GetDataWindowNDCAttr", tc, 4)
    if found is None:
        return None
    prim, attr, value, box = found
    why = NOT_FOUR_NUMBERS if box is None else data_window_problem(box)
    if why == NOT_FOUR_NUMBERS:
        why += f" (a float4: xmin, ymin, xmax, ymax), authored as {_authored_type(attr)}"
    if why:
        raise _bad_value(prim, attr, value, why, tc)
    return tuple(float(v) for v in box), f"{_file_of(prim, attr, tc)}: {prim.GetPath()}: " \
        f"{attr.GetName()}"


def _settings_dict(stage: Usd.Stage, settings, tc, warn) -> dict:
    """Authored ``resolution``, ``pixelAspectRatio``, ``aspectRatioConformPolicy``, ``camera``."""
    if settings is None:
        return {}
    where = settings.GetPath()
    layers = _settings_layers(stage, settings)
    out: dict = {}
    resolution = _resolution(stage, settings, tc)
    if resolution is not None:
        out["resolution"] = resolution
    aspect = _authored(layers, "GetPixelAspectRatioAttr", tc)
    if aspect is not None:
        if _real(aspect) is not None and aspect > 0 and np.isfinite(aspect):
            out["pixelAspectRatio"] = float(aspect)
        else:
            warn(f"{where}: pixelAspectRatio {aspect} ignored: must be positive")
    policy = _authored(layers, "GetAspectRatioConformPolicyAttr", tc)
    if policy is not None:
        if str(policy) in CONFORM_POLICIES:
            out["aspectRatioConformPolicy"] = str(policy)
        else:
            warn(f"{where}: unknown aspectRatioConformPolicy {policy!r}; using expandAperture")
    window = _data_window_ndc(stage, settings, tc)
    if window is not None:
        out["dataWindowNDC"], out["dataWindowNDC:where"] = window
    camera = _settings_camera(stage, settings)
    if camera is not None:
        out["camera"] = str(camera)
    return out


def read_render_settings(stage: Usd.Stage, time: float | None = None) -> dict:
    """What a stage's UsdRender settings ask of the image.

    Parameters
    ----------
    stage : Usd.Stage
    time : float, optional
        Time code; None for the earliest time, as :func:`read_scene`.

    Returns
    -------
    dict
        Only what is authored, on the first RenderProduct of the settings (which overrides) or on
        the settings: ``resolution`` (width, height), ``pixelAspectRatio`` (pixel width / pixel
        height, > 0), ``aspectRatioConformPolicy`` (one of
        :data:`mdi_comp.camera.CONFORM_POLICIES`), ``dataWindowNDC`` (xmin, ymin, xmax, ymax:
        a crop or an overscan, see :func:`mdi_comp.camera.data_window`, with
        ``dataWindowNDC:where`` naming its file, prim and attribute) and ``camera`` (the prim
        path the relationship targets). Empty when the stage has no UsdRender.Settings: the
        stage's ``renderSettingsPrimPath`` metadata, else the first one in traversal order.

    Raises
    ------
    MdiCompError
        The authored ``resolution`` is not two integers of at least 1x1 (and at most the
        renderer's pixel limit), or ``dataWindowNDC`` not four finite numbers with
        xmin < xmax and ymin < ymax, named with its file, prim and attribute.
    """
    prims = [p for p in stage.Traverse() if p.IsA(UsdRender.Settings)]
    settings = _find_render_settings(stage, prims)
    return _settings_dict(stage, settings, _time_code(time), lambda line: None)


PROJECTIONS = ("perspective", "orthographic")


def _camera_projection(prim: Usd.Prim, cam: UsdGeom.Camera, tc) -> str:
    """``projection``: perspective or orthographic (anything else would be read as perspective)."""
    attr = cam.GetProjectionAttr()
    value = attr.Get(tc)
    if not isinstance(value, str) or value not in PROJECTIONS:
        raise _bad_value(prim, attr, value, f"expected {' or '.join(PROJECTIONS)}", tc)
    return value


def _clipping_range(prim: Usd.Prim, cam: UsdGeom.Camera, tc) -> tuple[float, float]:
    """``clippingRange`` as finite (near, far) with 0 < near < far.

    A reversed or NaN range clips everything away (an empty image); a zero or negative near, or
    an infinite far, has no perspective projection (and no ``worldToNDC`` for the EXR header).
    """
    attr = cam.GetClippingRangeAttr()
    value = attr.Get(tc)
    pair = _reals(value, 2)
    if pair is None:
        raise _bad_value(prim, attr, value, "expected (near, far), authored as "
                         f"{_authored_type(attr)}", tc)
    near, far = pair
    if not (math.isfinite(near) and math.isfinite(far)):
        raise _bad_value(prim, attr, value, "near and far must be finite", tc)
    if not 0.0 < near < far:
        raise _bad_value(prim, attr, value, "must satisfy 0 < near < far", tc)
    return near, far


def _read_camera(prim: Usd.Prim, tc: Usd.TimeCode, xforms: UsdGeom.XformCache) -> Camera:
    """The camera at ``tc``, every value it is projected with checked.

    Raises
    ------
    MdiCompError
        A wrong-typed, NaN or infinite value, a focal length (perspective) or aperture that is
        not positive, a bad clipping range or a transform that cannot be inverted, named with
        its file, prim and attribute.
    """
    cam = UsdGeom.Camera(prim)
    projection = _camera_projection(prim, cam, tc)

    def value(attr, **bounds) -> float:
        return _check_real(prim, attr, attr.Get(tc), tc, **bounds)

    positive = {"minimum": 0.0, "strict": True}
    focal = cam.GetFocalLengthAttr()
    return Camera(
        path=str(prim.GetPath()),
        camera_to_world=_world_transform(prim, xforms, "camera"),
        projection=projection,
        # Orthographic cameras do not use the focal length: it only has to be a number.
        focal_length=value(focal, **positive) if projection == "perspective" else value(focal),
        horizontal_aperture=value(cam.GetHorizontalApertureAttr(), **positive),
        vertical_aperture=value(cam.GetVerticalApertureAttr(), **positive),
        horizontal_aperture_offset=value(cam.GetHorizontalApertureOffsetAttr()),
        vertical_aperture_offset=value(cam.GetVerticalApertureOffsetAttr()),
        clipping_range=_clipping_range(prim, cam, tc),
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


def _is_light(prim: Usd.Prim) -> bool:
    """Any UsdLux light: a light type, or a prim with LightAPI applied (MeshLightAPI)."""
    return prim.HasAPI(UsdLux.LightAPI)


def _light_what(prim: Usd.Prim) -> str:
    """``CylinderLight``, or ``Mesh with MeshLightAPI`` for a light applied to another type."""
    type_name = str(prim.GetTypeName())
    # Authored API schemas only: a light type's own LightAPI is built in.
    apis = [a for a in prim.GetPrimTypeInfo().GetAppliedAPISchemas() if a.endswith("LightAPI")]
    if not apis:
        return type_name
    named = [a for a in apis if a != "LightAPI"]  # MeshLightAPI, VolumeLightAPI
    return f"{type_name or 'prim'} with {(named or apis)[0]}"


def _unsupported_light_line(prim: Usd.Prim) -> str:
    """Why a UsdLux light that is not one of :data:`_LIGHT_SCHEMAS` gets no channel."""
    line = (f"{prim.GetPath()}: {_light_what(prim)} gets no shadow channel: not a light kind "
            "the node casts shadows for (DistantLight, RectLight, SphereLight, DiskLight)")
    return line + ("; it still casts shadows as geometry" if prim.IsA(UsdGeom.Gprim) else "")


def _light_source(prim: Usd.Prim, name: str, tc: Usd.TimeCode):
    """(attribute, value) of ``inputs:NAME`` if authored, else of the pre-21.05 ``NAME``, else
    of the schema fallback; (None, None) when neither exists."""
    new, old = prim.GetAttribute(f"inputs:{name}"), prim.GetAttribute(name)
    for attr in (new, old):
        if attr and attr.HasAuthoredValue():
            value = attr.Get(tc)
            if value is not None:
                return attr, value
    return (new, new.Get(tc)) if new else (None, None)


def _light_input(prim: Usd.Prim, name: str, tc: Usd.TimeCode, default):
    """``inputs:NAME`` if authored, else the pre-21.05 ``NAME``, else the schema fallback."""
    value = _light_source(prim, name, tc)[1]
    return default if value is None else value


def _light_size(prim: Usd.Prim, name: str, tc, default: float, maximum: float | None = None):
    """A light's ``inputs:angle``, ``width``, ``height`` or ``radius``: finite and >= 0.

    Zero is a light of no extent, which the node shades as a hard shadow (a point light, a
    parallel sun); negative, NaN or infinite sizes are errors (a NaN size shadows everything).
    """
    attr, value = _light_source(prim, name, tc)
    if attr is None:
        return default
    return _check_real(prim, attr, value, tc, minimum=0.0, maximum=maximum)


def _light_flag(prim: Usd.Prim, name: str, tc, default: bool) -> bool:
    """A bool light input (``shadow:enable``, ``treatAsPoint``), refused when not a bool."""
    attr, value = _light_source(prim, name, tc)
    return default if attr is None else _check_bool(prim, attr, value, tc)


def _shadow_color(prim: Usd.Prim, tc, default) -> tuple[float, float, float]:
    """``inputs:shadow:color`` as three finite floats."""
    attr, value = _light_source(prim, "shadow:color", tc)
    if attr is None:
        return tuple(default)
    rgb = _reals(value, 3)
    if rgb is None or not all(map(math.isfinite, rgb)):
        raise _bad_value(prim, attr, value, "expected three finite numbers (a color3f)", tc)
    return tuple(rgb)


def _asset_path(attr: Usd.Attribute, value: Sdf.AssetPath, tc) -> str | None:
    """An asset value as an absolute path: USD's resolved path, else the authored path anchored
    to the layer that authors it (so a missing file is still named where it was expected)."""
    if value.resolvedPath:
        return os.path.abspath(value.resolvedPath)
    if not value.path:
        return None
    for spec in attr.GetPropertyStack(tc):
        path = spec.layer.ComputeAbsolutePath(value.path)  # leaves search paths ("a.exr") alone
        if not os.path.isabs(path) and spec.layer.realPath:
            path = os.path.join(os.path.dirname(spec.layer.realPath), value.path)
        return os.path.abspath(path)
    return os.path.abspath(value.path)


def _setting_int(prim, attr, value, tc) -> int:
    """An integer setting (an integral float is accepted: DCCs author untyped spares as float)."""
    n = _integral(value)
    if n is None:
        raise _bad_value(prim, attr, value, f"must be an integer (authored as "
                         f"{_authored_type(attr)})", tc)
    return n


def _check_mdi_resolution(prim, attr, value, tc) -> int:
    n = _setting_int(prim, attr, value, tc)
    lo, hi = RESOLUTION_RANGE
    if not lo <= n <= hi:
        raise _bad_value(prim, attr, value, f"must be in [{lo}, {hi}]", tc)
    return n


def _check_mdi_buckets(prim, attr, value, tc) -> int:
    n = _setting_int(prim, attr, value, tc)
    if n not in BUCKET_COUNTS:
        raise _bad_value(prim, attr, value, "must be 32 or 64", tc)
    return n


def _check_mdi_samples(prim, attr, value, tc) -> int:
    """Rays per receiver: the node's n x n grid (:func:`settings.samples_problem`)."""
    n = _setting_int(prim, attr, value, tc)
    why = samples_problem(n)
    if why:
        raise _bad_value(prim, attr, value, why, tc)
    return n


def _check_mdi_bias(prim, attr, value, tc) -> float:
    """A depth bias in scene units: finite and >= 0 (inf would leave everything lit)."""
    return _check_real(prim, attr, value, tc, minimum=0.0)


def _check_mdi_filter(prim, attr, value, tc) -> str | None:
    """One of :data:`mdi_comp.schema.FILTERS`; an empty token is unset (the light's shape)."""
    if not isinstance(value, str) or value not in (*_schema.FILTERS, ""):
        raise _bad_value(prim, attr, value, f"expected one of {', '.join(_schema.FILTERS)}", tc)
    return value or None


def _check_mdi_filter_image(prim, attr, value, tc) -> str | None:
    """An asset path, made absolute (a plain string would not be resolved by USD)."""
    if not isinstance(value, Sdf.AssetPath):
        raise _bad_value(prim, attr, value, f"expected an asset (@path@), authored as "
                         f"{_authored_type(attr)}", tc)
    return _asset_path(attr, value, tc)


_MDI_CHECKS = {
    "enable": _check_bool,
    "resolution": _check_mdi_resolution,
    "buckets": _check_mdi_buckets,
    "samples": _check_mdi_samples,
    "biasMin": _check_mdi_bias,
    "biasMax": _check_mdi_bias,
    "filter": _check_mdi_filter,
    "filterImage": _check_mdi_filter_image,
}


def _mdi_settings(prim: Usd.Prim, tc: Usd.TimeCode, warn=None) -> dict:
    """Authored ``mdi:*`` attributes, keyed without the ``mdi:`` prefix, each checked.

    Read through the attributes, so the result is the same whether or not ``MdiShadowAPI`` is
    applied or even registered. Schema fallbacks are left out (the renderer's defaults decide);
    asset values (``mdi:filterImage``) become absolute paths. An ``mdi:`` attribute the schema
    does not define (a typo: ``mdi:sample``) gets one warning through ``warn``.

    Raises
    ------
    MdiCompError
        A value of the wrong type or out of range (see ``docs/schema.md``), or
        ``mdi:biasMin`` > ``mdi:biasMax``, named with its file, prim and attribute.
    """
    out = {}
    for attr in prim.GetAuthoredAttributes():
        name = attr.GetName()
        if not name.startswith("mdi:") or not attr.HasAuthoredValue():
            continue
        key, value = name[len("mdi:"):], attr.Get(tc)
        if value is None:
            continue
        check = _MDI_CHECKS.get(key)
        if check is None:
            if warn is not None:
                warn(f"{prim.GetPath()}: {name} is not an {_schema.SCHEMA_NAME} attribute "
                     f"(those are mdi:{', mdi:'.join(_schema.ATTRIBUTES)}); ignored")
            out[key] = _to_python(value)
            continue
        value = check(prim, attr, value, tc)
        if value is not None:
            out[key] = value
    if out.get("biasMin", 0.0) > out.get("biasMax", math.inf):
        attr = prim.GetAttribute("mdi:biasMin")
        raise _bad_value(prim, attr, out["biasMin"], f"must be <= mdi:biasMax "
                         f"{out['biasMax']:g}", tc)
    return out


def _warn_shadow_limits(prim: Usd.Prim, tc, warn) -> None:
    """One warning when ShadowAPI's distance or falloff is set (>= 0; -1 is UsdLux's "none")."""
    distance = _real(_light_input(prim, "shadow:distance", tc, -1.0))
    falloff = _real(_light_input(prim, "shadow:falloff", tc, -1.0))
    # Not honoured either way: a value that is not a number is reported as set, not refused.
    distance = math.nan if distance is None else distance
    falloff = math.nan if falloff is None else falloff
    if not (distance < 0.0 and falloff < 0.0):
        warn(f"{prim.GetPath()}: inputs:shadow:distance/falloff are not honoured by the MDI node "
             f"(distance {distance:g}, falloff {falloff:g}); shadows are cast at "
             "any distance")


def _shadow_excluded(prim: Usd.Prim, paths: list[str]) -> tuple[int, ...]:
    """Indices into ``paths`` (the scene's link paths) of the gprims outside the light's
    ``collection:shadowLink``.

    A light with nothing authored on the collection includes everything (``includeRoot``
    defaults to true), and the query is skipped. Instances of a prototype outside its
    PointInstancer are tested on the instancer's path, as the query would test the instancer.
    """
    if not paths or not any(p.GetName().startswith("collection:shadowLink")
                            for p in prim.GetAuthoredProperties()):
        return ()
    query = UsdLux.LightAPI(prim).GetShadowLinkCollectionAPI().ComputeMembershipQuery()
    included: dict[str, bool] = {}  # the instancer's path, once for all its prototypes
    for path in paths:
        if path not in included:
            included[path] = query.IsPathIncluded(Sdf.Path(path))
    return tuple(i for i, path in enumerate(paths) if not included[path])


def _cone(prim: Usd.Prim, tc) -> tuple[float, float]:
    """ShapingAPI's ``inputs:shaping:cone:angle`` (degrees off the light's -Z; 90, the fallback,
    is no cone) and ``softness``, each checked where authored."""
    angle, softness = 90.0, 0.0
    attr, value = _light_source(prim, "shaping:cone:angle", tc)
    if attr is not None and value is not None:
        angle = _check_real(prim, attr, value, tc, minimum=0.0)
    attr, value = _light_source(prim, "shaping:cone:softness", tc)
    if attr is not None and value is not None:
        softness = _check_real(prim, attr, value, tc)
    return angle, softness


def _warn_dark(prim: Usd.Prim, tc, warn) -> None:
    """One warning when ``inputs:intensity`` (times 2 ** ``inputs:exposure``) is 0: the light
    emits nothing, but its channel is still written (a shot may animate it on)."""
    intensity = _real(_light_input(prim, "intensity", tc, 1.0))
    exposure = _real(_light_input(prim, "exposure", tc, 0.0))
    if intensity is None or exposure is None:
        return  # not read by the node: a bad value is the renderer's to report
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        emitted = np.float32(intensity) * np.exp2(np.float32(exposure))  # a renderer's float
    if emitted == 0.0:
        warn(f"{prim.GetPath()}: inputs:intensity {intensity:g} (exposure {exposure:g}): the "
             "light emits nothing; its shadow channel is written anyway")


def _read_light(prim: Usd.Prim, kind: str, tc, xforms: UsdGeom.XformCache, warn=None) -> Light:
    """The light at ``tc``, its transform, sizes, ShadowAPI and ShapingAPI inputs and ``mdi:*``
    settings checked (see :func:`_light_size`, :func:`_world_transform`, :func:`_mdi_settings`)."""
    light = Light(path=str(prim.GetPath()), name=prim.GetName(), kind=kind,
                  light_to_world=_world_transform(prim, xforms, "light"))
    if kind == "distant":
        # An angular diameter: 180 degrees is already the whole sky.
        light.angle = _light_size(prim, "angle", tc, light.angle, maximum=180.0)
    elif kind == "rect":
        light.width = _light_size(prim, "width", tc, light.width)
        light.height = _light_size(prim, "height", tc, light.height)
    else:
        light.radius = _light_size(prim, "radius", tc, light.radius)
    if kind == "sphere":
        attr = prim.GetAttribute("treatAsPoint")
        light.treat_as_point = _check_bool(prim, attr, attr.Get(tc), tc) if attr else False
    if kind != "distant":  # a spot: its MDI looks down its cone (mdi_comp.lights)
        light.cone_angle, light.cone_softness = _cone(prim, tc)
    light.shadow_enable = _light_flag(prim, "shadow:enable", tc, light.shadow_enable)
    light.shadow_color = _shadow_color(prim, tc, light.shadow_color)
    light.settings = _mdi_settings(prim, tc, warn)
    return light


def _select_lights(prims: list, hidden: list, wanted, others: list = ()) -> list:
    """Light prims whose path or name is in ``wanted`` (stage order); all when ``wanted`` is None.

    Done on the prims, before their values are read: a light left out is not checked.
    ``others`` are the visible lights of kinds the node does not shadow, named in the error.
    """
    def named(prim, entry) -> bool:
        return entry in (str(prim.GetPath()), prim.GetName())

    if wanted is not None:
        for entry in wanted:
            if any(named(p, entry) for p in prims):
                continue
            if any(named(p, entry) for p in hidden):
                raise MdiCompError(f"--light {entry}: that light is invisible at this time")
            other = next((p for p in others if named(p, entry)), None)
            if other is not None:
                raise MdiCompError(f"--light {entry}: {other.GetPath()} is a "
                                   f"{_light_what(other)}, not a light kind the node casts "
                                   "shadows for (DistantLight, RectLight, SphereLight, DiskLight)")
            raise MdiCompError(f"--light {entry}: no UsdLux light with that path or name")
        prims = [p for p in prims if any(named(p, entry) for entry in wanted)]
    return prims


def _channel_names(prims: list) -> list[str]:
    """Each light's name in its ``shadow.<name>`` channel and MDI file: the prim's name, or,
    where lights share one (a lamp asset instanced down a street), the fewest trailing path
    components that tell them apart, joined by ``_`` (``lamp0_bulb``, ``lamp1_bulb``); lights
    whose whole paths still read alike (``/a/b_c``, ``/a_b/c``) are numbered in stage order."""
    parts = [str(p.GetPath()).strip("/").split("/") for p in prims]
    depth = [1] * len(parts)

    def names():
        return ["_".join(p[-d:]) for p, d in zip(parts, depth, strict=True)]

    while True:
        current = names()
        count = Counter(current)
        twins = [i for i, x in enumerate(current) if count[x] > 1]
        if not twins:
            return current
        grown = [i for i in twins if depth[i] < len(parts[i])]
        if not grown:
            break
        for i in grown:
            depth[i] += 1
    taken, out = set(current), list(current)
    for name in sorted({current[i] for i in twins}):
        for k, i in enumerate(j for j in range(len(out)) if current[j] == name):
            n = k + 1
            while f"{name}_{n}" in taken:
                n += 1
            out[i] = f"{name}_{n}"
            taken.add(out[i])
    return out


# --------------------------------------------------------------------------------------------
# The scene


def read_scene(stage_or_path, time: float | None = None, camera: str | None = None,
               lights: list[str] | None = None, refine: int = 0,
               nthreads: int | None = None) -> Scene:
    """Flatten a stage at one time code.

    Parameters
    ----------
    stage_or_path : Usd.Stage or str or os.PathLike
        An open stage, or a path for :func:`open_stage`.
    time : float, optional
        Time code (frame). None reads the stage at its earliest time: default values where
        nothing is animated, the first sample where something is.
    camera : str, optional
        Camera prim path. Without it: the camera of the stage's render settings (its first
        product's, else its own), else the first UsdGeom.Camera in traversal order, else None.
    lights : list of str, optional
        Prim paths or names of the lights to keep (all visible lights when None).
    refine : int
        Levels of subdivision for meshes whose ``subdivisionScheme`` is not ``none``
        (Catmull-Clark, Loop or bilinear as authored). 0 reads the control cage.
    nthreads : int, optional
        Threads for placing the triangles in the world (default: all cores).

    Returns
    -------
    Scene
        ``time`` is the time code read: ``time``, or, when it is None,
        :data:`mdi_comp.scene.EARLIEST_TIME` (``Usd.TimeCode.EarliestTime().GetValue()``, as
        usdrecord renders without frames). ``render_settings`` holds
        :func:`read_render_settings`. Each light's ``shadow_excluded`` lists the prims outside
        its ``collection:shadowLink``. ``warnings`` also names each visible light that gets no
        channel (a CylinderLight, a DomeLight, a mesh light, a light inside a PointInstancer's
        prototypes) when ``lights`` is None, the meshes read as their control cage at
        ``refine`` 0, and lights that emit nothing.

    Raises
    ------
    MdiCompError
        The stage cannot be opened, ``camera`` is not a camera, a ``lights`` entry matches no
        visible light, or a value the camera, a kept light or the render settings are read with
        is bad (wrong type, NaN or infinite, out of range: one line naming the file that
        authors it, the prim and the attribute). Broken meshes are skipped with one warning.
    """
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
        raise MdiCompError(f"--refine {refine}: must be a non-negative integer")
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
        scene = _read(stage, tc, camera, lights, warnings.add, int(refine),
                      _threads(nthreads))
    warnings.extend(_first_line(d) for d in diagnostics)
    # The time code read: without ``time``, Usd.TimeCode.EarliestTime()'s value (-DBL_MAX).
    scene.time = float(tc.GetValue())
    scene.warnings = warnings.lines()
    return scene


def _threads(nthreads: int | None) -> int:
    from .native import default_threads  # the extension, needed only once geometry is read

    return default_threads() if nthreads is None else max(1, int(nthreads))


def _collect(stage: Usd.Stage, tc: Usd.TimeCode, warn) -> dict:
    """The prims :func:`read_scene` uses, by role, in traversal order."""
    found: dict = {key: [] for key in ("drawn", "instancers", "cameras", "settings", "lights",
                                       "hidden_lights", "other_lights")}
    unknown: Counter = Counter()
    for prim, visible, purpose in _walk(stage.GetPseudoRoot(), tc, _STAGE_PREDICATE):
        rendered = visible and purpose in RENDERED_PURPOSES
        if prim.GetTypeName() and prim.GetPrimTypeInfo().GetSchemaType().isUnknown:
            unknown[str(prim.GetTypeName())] += 1
        elif prim.IsA(UsdGeom.Camera):
            found["cameras"].append(prim)
        elif prim.IsA(UsdRender.Settings):
            found["settings"].append(prim)
        elif _light_kind(prim):
            found["lights" if visible else "hidden_lights"].append(prim)
        else:
            if visible and _is_light(prim):  # a CylinderLight, a DomeLight, a mesh light
                found["other_lights"].append(prim)
            if rendered and prim.IsA(UsdGeom.Gprim):
                found["drawn"].append(prim)
            elif rendered and prim.IsA(UsdGeom.PointInstancer):
                found["instancers"].append(prim)
    for type_name, n in unknown.items():
        warn(f"{n} prim(s) of unknown type {type_name!r} (no such schema in this USD build): "
             "their own transforms and shapes are ignored")
    # Prototypes that live outside their instancer are drawn only through it.
    protos = {t for p in found["instancers"]
              for t in UsdGeom.PointInstancer(p).GetPrototypesRel().GetForwardedTargets()}
    if protos:
        # (Lights there are warned about as the instancer draws them.)
        for key in ("drawn", "instancers", "lights", "other_lights"):
            found[key] = [p for p in found[key] if not _under_any(p.GetPath(), protos)]
    return found


def _finish_lights(stage: Usd.Stage, lights: list[Light], paths: list[str], tc, named: bool,
                   warn) -> None:
    """Light linking (``paths``: the scene's link paths) and the warnings of the lights that
    get a channel (ShadowAPI limits, no emission)."""
    for light in lights:
        prim = stage.GetPrimAtPath(light.path)
        light.shadow_excluded = _shadow_excluded(prim, paths)
        if light.shadow_enable or named:
            _warn_shadow_limits(prim, tc, warn)
            _warn_dark(prim, tc, warn)


def _lights(found: dict, tc, xforms, wanted, warn) -> list[Light]:
    """The lights kept (all, or ``wanted``), read and named as their channels are."""
    kept = _select_lights(found["lights"], found["hidden_lights"], wanted, found["other_lights"])
    lights = [_read_light(p, _light_kind(p), tc, xforms, warn) for p in kept]
    for light, name in zip(lights, _channel_names(kept), strict=True):
        light.name = name
    return lights


def read_lights(path: str, time: float | None = None,
                lights: list[str] | None = None) -> list[Light]:
    """The lights :func:`read_scene` would read at ``time`` (all, or those ``lights`` names),
    named as it names them, without the camera or the geometry: a stage's lights are a few
    prims, its meshes the cost (``--skip-existing`` asks which MDI files a frame writes).

    Raises
    ------
    MdiCompError
        As :func:`read_scene` for the stage and its lights.
    """
    stage = open_stage(path, [])
    tc = _time_code(time)
    found = _collect(stage, tc, lambda line: None)
    return _lights(found, tc, UsdGeom.XformCache(tc), lights, lambda line: None)


def _read(stage: Usd.Stage, tc: Usd.TimeCode, camera, wanted_lights, warn,
          refine: int = 0, nthreads: int = 1) -> Scene:
    found = _collect(stage, tc, warn)
    geometry = _Geometry(stage, tc, warn, refine, nthreads)
    xforms = geometry.xforms
    # The camera, the render settings and the lights first: a bad value there fails the frame
    # before the (possibly long) read of the geometry.
    settings = _find_render_settings(stage, found["settings"])
    cam_prim = _select_camera(stage, camera, found["cameras"], settings, warn)
    cam = _read_camera(cam_prim, tc, xforms) if cam_prim is not None else None
    render_settings = _settings_dict(stage, settings, tc, warn)
    lights = _lights(found, tc, xforms, wanted_lights, warn)
    # Without --light every light would get a channel: say which cannot, and why.
    geometry.warn_lights = wanted_lights is None
    for prim in found["other_lights"] if wanted_lights is None else ():
        warn(_unsupported_light_line(prim))

    for prim in found["drawn"] + found["instancers"]:
        geometry.add(prim)
    geometry.warn_skipped()
    triangles, colors, ids, paths, link_paths = geometry.arrays()
    _finish_lights(stage, lights, link_paths, tc, wanted_lights is not None, warn)
    return Scene(
        triangles=triangles, colors=colors, prim_ids=ids, prim_paths=paths, camera=cam,
        lights=lights, stage_path=stage.GetRootLayer().realPath,
        resolution=render_settings.get("resolution"), render_settings=render_settings,
        prim_link_paths=link_paths,
    )


__all__ = ["open_stage", "read_scene", "read_render_settings", "composition_warnings",
           "fan_triangulate", "triangulate", "subdivide", "catmull_clark", "loop_subdivide",
           "tessellate_cube", "tessellate_sphere", "tessellate_cylinder", "tessellate_cone",
           "tessellate_capsule", "tessellate_plane", "DEFAULT_COLOR"]
