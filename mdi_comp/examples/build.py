"""Writes the bundled example stages (run ``python -m mdi_comp.examples.build``).

``poles_and_bush``: the paper's colour-plate scene (§4.3): a ground plane, poles 30 units high
around a bush of small leaves, a sun-like DistantLight and a 4 x 4 square RectLight 25 units
above the poles. The benchmarks build their variants (10x the sun's solid angle, an 8 x 8 light)
with the same function.
"""

from __future__ import annotations

import os

import numpy as np

POLE_HEIGHT = 30.0
LIGHT_ABOVE_POLES = 25.0


def _box(center, size):
    c, s = np.asarray(center, float), 0.5 * np.asarray(size, float)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s + c
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return corners, faces


def _leaves(count, center, radius, size, rng):
    """Small quads at random orientations filling a ball: the bush."""
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = radius * rng.random(count) ** (1 / 3)
    pos = np.asarray(center) + u * r[:, None]
    a = rng.normal(size=(count, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(a, rng.normal(size=(count, 3)))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    h = 0.5 * size
    pts = np.stack([pos - h * a - h * b, pos + h * a - h * b, pos + h * a + h * b,
                    pos - h * a + h * b], axis=1)
    return pts.reshape(-1, 3), np.arange(count * 4).reshape(count, 4)


def mesh(stage, path, points, faces_or_counts, indices=None, color=(0.5, 0.5, 0.5)):
    """A UsdGeom.Mesh (subdivisionScheme none) from points and either a list of faces or, with
    ``indices``, the face vertex counts."""
    from pxr import Gf, UsdGeom, Vt

    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(points, np.float32)))
    if indices is None:
        counts = [len(f) for f in faces_or_counts]
        indices = [int(i) for f in faces_or_counts for i in f]
    else:
        counts = faces_or_counts
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(counts, np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(indices, np.int32)))
    m.CreateSubdivisionSchemeAttr("none")
    m.CreateDisplayColorAttr([Gf.Vec3f(*color)])
    return m


def aim(xf, eye, target):
    """Orient an Xformable so that its -Z looks from ``eye`` at ``target`` (+Y up-ish)."""
    from pxr import Gf

    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = eye - target
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([0.0, 0.0, -1.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = Gf.Matrix4d(*x, 0, *y, 0, *z, 0, *eye, 1)
    xf.AddTransformOp().Set(m)


def poles_and_bush(path, sun_angle=0.53, square_size=4.0, leaves=3000, seed=1999,
                   sun_elevation=55.0, sun_azimuth=30.0, filter=None):
    """Write the poles-and-bush stage to ``path`` and return it."""
    from pxr import Gf, Usd, UsdGeom, UsdLux

    rng = np.random.default_rng(seed)
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    mesh(stage, "/World/ground", [[-60, 0, -60], [60, 0, -60], [60, 0, 60], [-60, 0, 60]],
          [[0, 3, 2, 1]], color=(0.35, 0.3, 0.22))
    poles = UsdGeom.Xform.Define(stage, "/World/poles")
    for i, (x, z) in enumerate([(-14, -6), (-8, 10), (12, -10), (16, 8), (2, -18)]):
        pts, faces = _box((x, POLE_HEIGHT / 2, z), (1.0, POLE_HEIGHT, 1.0))
        mesh(stage, f"{poles.GetPath()}/pole{i}", pts, faces, color=(0.6, 0.55, 0.5))
    pts, faces = _leaves(leaves, (0.0, 7.0, 0.0), 6.5, 0.9, rng)
    mesh(stage, "/World/bush", pts, faces, color=(0.15, 0.4, 0.1))

    el, az = np.radians(sun_elevation), np.radians(sun_azimuth)
    to_sun = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    sun = UsdLux.DistantLight.Define(stage, "/World/sun")
    sun.CreateAngleAttr(float(sun_angle))
    sun.CreateIntensityAttr(3.0)
    aim(sun, to_sun * 100.0, (0, 0, 0))
    square = UsdLux.RectLight.Define(stage, "/World/square")
    square.CreateWidthAttr(float(square_size))
    square.CreateHeightAttr(float(square_size))
    square.CreateIntensityAttr(40.0)
    square.AddTranslateOp().Set(Gf.Vec3d(0.0, POLE_HEIGHT + LIGHT_ABOVE_POLES, 0.0))
    square.AddRotateXOp().Set(-90.0)  # its -Z (emitting side) looks down -Y
    if filter:
        for light in (sun, square):
            light.GetPrim().CreateAttribute("mdi:filter", _token_type()).Set(filter)

    cam = UsdGeom.Camera.Define(stage, "/World/camera")
    cam.CreateFocalLengthAttr(35.0)
    cam.CreateHorizontalApertureAttr(36.0)
    cam.CreateVerticalApertureAttr(20.25)
    cam.CreateClippingRangeAttr(Gf.Vec2f(1.0, 1000.0))
    aim(cam, (38.0, 42.0, 62.0), (0.0, 4.0, 0.0))
    stage.GetRootLayer().Save()
    return path


def _token_type():
    from pxr import Sdf

    return Sdf.ValueTypeNames.Token


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    poles_and_bush(os.path.join(here, "poles_and_bush.usda"))


if __name__ == "__main__":
    main()
