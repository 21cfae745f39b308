"""Plain scene types: what everything past ``stage.py`` sees.

A :class:`Scene` is the stage flattened at one time code: world-space triangles, one camera and the
lights. Matrices follow Gf/Imath's row-vector convention (``p_world = p_local @ M``, translation in
the last row), so they pass between USD, EXR headers and the C core without a transpose.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

LIGHT_KINDS = ("distant", "rect", "sphere", "disk")
#: ``Scene.time`` of a stage read without a time: the value of ``Usd.TimeCode.EarliestTime()``
#: (the lowest double), at which USD gives each attribute its first time sample, else its
#: default; ``Usd.TimeCode(EARLIEST_TIME)`` reads the same scene again.
EARLIEST_TIME = -sys.float_info.max


def transform_points(points: np.ndarray, matrix: np.ndarray, w: float = 1.0) -> np.ndarray:
    """``[p, w] @ matrix`` (xyz) for ``(N, 3)`` points and a ``(4, 4)`` row-vector matrix.

    Column by column, without BLAS: a BLAS ``(N, 3) @ (3, 3)`` leaves its worker threads spinning
    for a while after it returns, and they take the cores from the node's threads. ``w = 0``
    transforms directions.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    m = np.asarray(matrix, np.float64)
    out = np.empty((p.shape[0], 3))
    for j in range(3):
        out[:, j] = p[:, 0] * m[0, j] + p[:, 1] * m[1, j] + p[:, 2] * m[2, j] + w * m[3, j]
    return out


@dataclass
class Camera:
    """A USD camera at one time code.

    Attributes
    ----------
    path : str
        Prim path of the camera.
    camera_to_world : numpy.ndarray
        (4, 4) float64, row-vector convention. The camera looks down its local -Z with +Y up.
    projection : str
        ``"perspective"`` or ``"orthographic"``.
    focal_length, horizontal_aperture, vertical_aperture : float
        As authored (tenths of a scene unit for perspective; only ratios matter there). For an
        orthographic camera the apertures are the view size in tenths of a scene unit.
    horizontal_aperture_offset, vertical_aperture_offset : float
        Film-back offsets, same units as the apertures.
    clipping_range : tuple of float
        (near, far) in scene units.
    """

    path: str
    camera_to_world: np.ndarray
    projection: str = "perspective"
    focal_length: float = 50.0
    horizontal_aperture: float = 20.955
    vertical_aperture: float = 15.2908
    horizontal_aperture_offset: float = 0.0
    vertical_aperture_offset: float = 0.0
    clipping_range: tuple[float, float] = (1.0, 1.0e6)


@dataclass
class Light:
    """A UsdLux light at one time code.

    Attributes
    ----------
    path : str
        Prim path of the light.
    name : str
        Prim name; the AOV channel is ``shadow.<name>``.
    kind : str
        One of ``"distant"``, ``"rect"``, ``"sphere"``, ``"disk"``.
    light_to_world : numpy.ndarray
        (4, 4) float64 world transform of the light prim as authored (scale included).
    angle : float
        DistantLight ``inputs:angle``: angular diameter in degrees.
    width, height : float
        RectLight size in the light's local units (local X and Y).
    radius : float
        SphereLight / DiskLight radius in local units.
    treat_as_point : bool
        SphereLight ``treatAsPoint``.
    cone_angle, cone_softness : float
        ShapingAPI ``inputs:shaping:cone:angle`` (degrees off the light's -Z; 90 or more is no
        cone) and ``inputs:shaping:cone:softness`` of a finite light.
    shadow_enable : bool
        UsdLux ShadowAPI ``inputs:shadow:enable``.
    shadow_color : tuple of float
        ``inputs:shadow:color``.
    settings : dict
        ``mdi:*`` attributes of the MdiShadowAPI schema that are authored (name without ``mdi:``).
    shadow_excluded : tuple of int
        Indices into ``Scene.prim_paths`` of prims that cast no shadow for this light (light
        linking through ``collection:shadowLink``).
    """

    path: str
    name: str
    kind: str
    light_to_world: np.ndarray
    angle: float = 0.53
    width: float = 1.0
    height: float = 1.0
    radius: float = 0.5
    treat_as_point: bool = False
    cone_angle: float = 90.0
    cone_softness: float = 0.0
    shadow_enable: bool = True
    shadow_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    settings: dict = field(default_factory=dict)
    shadow_excluded: tuple[int, ...] = ()


@dataclass
class Scene:
    """The stage flattened at one time code.

    Attributes
    ----------
    triangles : numpy.ndarray
        (T, 3, 3) float32 world-space vertex positions of every shadow-casting triangle.
    colors : numpy.ndarray
        (T, 3) float32 linear displayColor per triangle (0.18 grey where none is authored).
    prim_ids : numpy.ndarray
        (T,) int32 index into ``prim_paths`` of the prim each triangle came from.
    prim_paths : list of str
        Prim paths of the gprims that produced triangles: one entry per gprim, and per
        PointInstancer for a prototype outside the instancers that draw it (two instancers of
        ``/Protos/box`` give it two entries, which light linking tells apart).
    camera : Camera or None
    lights : list of Light
    time : float
        The USD time code the scene was evaluated at; :data:`EARLIEST_TIME` for a stage read
        without a time (``Usd.TimeCode.EarliestTime()``).
    stage_path : str
    resolution : tuple of int or None
        (width, height) from UsdRender.Settings, if the stage has it.
    warnings : list of str
        Problems that did not stop the read (unresolvable assets, skipped triangles), once each.
    render_settings : dict
        From UsdRender.Settings/Product where authored: ``resolution``, ``pixelAspectRatio``,
        ``aspectRatioConformPolicy``.
    prim_link_paths : list of str
        Per ``prim_paths`` entry, the path whose ``collection:shadowLink`` membership decides
        whether it casts for a light: the gprim's own, or, for a prototype outside its
        PointInstancer, the instancer's. Empty for scenes not read from a stage.
    """

    triangles: np.ndarray
    colors: np.ndarray
    prim_ids: np.ndarray
    prim_paths: list[str]
    camera: Camera | None
    lights: list[Light]
    time: float = 0.0
    stage_path: str = ""
    resolution: tuple[int, int] | None = None
    warnings: list[str] = field(default_factory=list)
    render_settings: dict = field(default_factory=dict)
    prim_link_paths: list[str] = field(default_factory=list)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space (min, max) corners of all triangles."""
        pts = self.triangles.reshape(-1, 3)
        # Column by column: numpy reduces an (N, 3) array along axis 0 six times slower.
        lo = np.array([pts[:, c].min() for c in range(3)], np.float64)
        hi = np.array([pts[:, c].max() for c in range(3)], np.float64)
        return lo, hi
