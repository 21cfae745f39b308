"""Light models: the MDI projection of each UsdLux light, its shape and its filter.

- DistantLight: a parallel MDI along the light's -Z; a cone of half-angle ``angle / 2``; a disk
  filter.
- RectLight: a perspective MDI from its centre looking down its -Z (its emitting side); a
  ``width`` x ``height`` rectangle in its local XY; box filter.
- DiskLight: as RectLight, a disk of ``radius``; disk filter.
- SphereLight: a perspective MDI from its centre looking at the scene; a sphere of ``radius``
  that shows every receiver the same disk; disk filter. ``treatAsPoint`` makes it a point.
  Shaped by ShapingAPI (``shaping:cone:angle`` under 90 degrees: a spot), its MDI looks down the
  light's -Z, the cone's axis, instead: what the cone lights is in front of it wherever the
  scene's bounds lie.

A finite light's MDI sees the half-space in front of it up to ``MAX_HALF_FOV_DEG`` off its axis;
what lies outside that cone gets no shadow from this light (the paper's single-MDI limit). A
shaped light lights nothing beyond its cone: ``LightModel.tan_half_fov`` is the cone's reach (its
angle, widened by its softness), all that light's MDI window needs to hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import MdiCompError
from .scene import Light

MAX_HALF_FOV_DEG = 80.0
DEFAULT_FILTERS = {"distant": "disk", "rect": "box", "disk": "disk", "sphere": "disk"}


@dataclass(frozen=True)
class LightModel:
    """A light reduced to what the MDI and the node need.

    Attributes
    ----------
    light : Light
    perspective : bool
        True for finite lights (perspective MDI, Euclidean depths).
    spherical : bool
        A SphereLight: its apparent disk faces every receiver.
    planar : bool
        A RectLight or DiskLight: it emits only toward its local -Z.
    frame : numpy.ndarray
        (3, 3) rows = unit light-space x, y, z axes in world space (the MDI looks down -z).
    origin : numpy.ndarray
        (3,) the light centre in world space (the MDI's eye for finite lights).
    half_x, half_y : float
        Half size of the light in world units along x and y (finite lights).
    tan_half_angle : float
        Tangent of the cone half-angle (distant lights).
    tan_half_fov : float
        Tangent of the largest angle off the MDI's axis that a finite light needs its MDI to
        see: ``MAX_HALF_FOV_DEG``'s, less for a light shaped by a cone.
    """

    light: Light
    perspective: bool
    spherical: bool
    planar: bool
    frame: np.ndarray
    origin: np.ndarray
    half_x: float = 0.0
    half_y: float = 0.0
    tan_half_angle: float = 0.0
    tan_half_fov: float = math.tan(math.radians(MAX_HALF_FOV_DEG))

    @property
    def default_filter(self) -> str:
        return DEFAULT_FILTERS[self.light.kind]

    def world_to_light(self) -> np.ndarray:
        """(4, 4) row-vector matrix: ``p_light = p_world @ M``."""
        m = np.eye(4)
        m[:3, :3] = self.frame.T
        m[3, :3] = -self.origin @ self.frame.T
        return m


def _orthonormal(rows: np.ndarray, where: str = "light") -> tuple[np.ndarray, np.ndarray]:
    """Unit axes from a transform's first three rows (Gram-Schmidt, z kept), and their scales.

    ``where`` (the light's prim path) names the light when an axis is scaled to zero; lights
    read by :mod:`mdi_comp.stage` were checked there already, with their file.
    """
    scale = np.linalg.norm(rows, axis=1)
    if np.any(scale < 1e-12):
        raise MdiCompError(f"{where}: light transform is singular (an axis is scaled to 0)")
    z = rows[2] / scale[2]
    x = rows[0] - (rows[0] @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z]), scale


def _look_frame(forward: np.ndarray) -> np.ndarray:
    """Axes whose -z is ``forward`` (unit), with y as close to world +Y as possible."""
    z = -forward
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def shaped(light: Light) -> bool:
    """Whether ShapingAPI's cone narrows ``light`` (an angle under 90 degrees: a spot)."""
    return light.kind != "distant" and light.cone_angle < 90.0


def _tan_half_fov(light: Light) -> float:
    """The MDI's reach off its axis: the cone's angle, widened by its softness (UsdLux fades a
    soft cone inside its angle; some renderers spread the fade outside it), at most
    ``MAX_HALF_FOV_DEG``."""
    if not shaped(light):
        return math.tan(math.radians(MAX_HALF_FOV_DEG))
    soft = min(max(float(light.cone_softness), 0.0), 1.0)
    return math.tan(math.radians(min(light.cone_angle * (1.0 + soft), MAX_HALF_FOV_DEG)))


def light_model(light: Light, scene_center: np.ndarray) -> LightModel:
    """The model of ``light``; ``scene_center`` aims the MDIs of SphereLights without a cone."""
    m = np.asarray(light.light_to_world, np.float64)
    frame, scale = _orthonormal(m[:3, :3], light.path)
    origin = m[3, :3].copy()
    fov = _tan_half_fov(light)
    if light.kind == "distant":
        half = np.radians(max(light.angle, 0.0)) / 2.0
        return LightModel(light, False, False, False, frame, origin,
                          tan_half_angle=float(np.tan(min(half, np.radians(89.0)))))
    if light.kind == "rect":
        return LightModel(light, True, False, True, frame, origin,
                          half_x=0.5 * light.width * scale[0], half_y=0.5 * light.height * scale[1],
                          tan_half_fov=fov)
    if light.kind == "disk":
        return LightModel(light, True, False, True, frame, origin,
                          half_x=light.radius * scale[0], half_y=light.radius * scale[1],
                          tan_half_fov=fov)
    if light.kind == "sphere":
        r = 0.0 if light.treat_as_point else light.radius * float(np.mean(scale))
        if shaped(light):  # a spot lights only its cone, around its -Z, wherever the scene is
            return LightModel(light, True, True, False, frame, origin, half_x=r, half_y=r,
                              tan_half_fov=fov)
        forward = np.asarray(scene_center, np.float64) - origin
        n = np.linalg.norm(forward)
        frame = _look_frame(forward / n if n > 1e-12 else np.array([0.0, -1.0, 0.0]))
        return LightModel(light, True, True, False, frame, origin, half_x=r, half_y=r)
    raise MdiCompError(f"{light.path}: unsupported light kind {light.kind!r}")
