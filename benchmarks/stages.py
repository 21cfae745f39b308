"""Stages for the slow tests and the benchmarks, written with pxr (sizes are parameters).

- ``fence``: slats under a rect light.
- ``boxes_grazing``: boxes under a sun 8 degrees above the horizon.
- ``tree``: a dense foliage tree (a trunk, branches and small leaves) under a 3 degree sun.
- ``forest``: a PointInstancer of trees under an 8 x 8 square light.
- ``closed_room``: a closed room under a rect light wider than it (the paper's §5 leak).
- ``production``: a shot stage that pulls a 1.4M-triangle asset through payloads and references,
  with instanceable props and a MaterialX reference this USD cannot open.
"""

from __future__ import annotations

import os

import numpy as np

from mdi_comp.examples.build import aim, mesh


def _stage(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    return stage


def _camera(stage, eye, target, focal=30.0):
    from pxr import Gf, UsdGeom

    cam = UsdGeom.Camera.Define(stage, "/World/camera")
    cam.CreateFocalLengthAttr(focal)
    cam.CreateHorizontalApertureAttr(36.0)
    cam.CreateVerticalApertureAttr(20.25)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.5, 5000.0))
    aim(cam, eye, target)


def _sun(stage, to_light, angle, name="sun"):
    from pxr import UsdLux

    sun = UsdLux.DistantLight.Define(stage, f"/World/{name}")
    sun.CreateAngleAttr(float(angle))
    d = np.asarray(to_light, float)
    aim(sun, d / np.linalg.norm(d) * 100.0, (0, 0, 0))


def _rect(stage, center, size, name="square"):
    from pxr import Gf, UsdLux

    lt = UsdLux.RectLight.Define(stage, f"/World/{name}")
    lt.CreateWidthAttr(float(size[0]))
    lt.CreateHeightAttr(float(size[1]))
    lt.AddTranslateOp().Set(Gf.Vec3d(*center))
    lt.AddRotateXOp().Set(-90.0)


def _ground(stage, half, path="/World/ground"):
    mesh(stage, path, [[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]],
          [[0, 3, 2, 1]], color=(0.4, 0.35, 0.3))


def box_arrays(center, size):
    c, s = np.asarray(center, float), 0.5 * np.asarray(size, float)
    pts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s + c
    faces = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4],
                      [1, 5, 7, 3]])
    return pts, faces


def leaf_arrays(n, center, radius, size, rng, squash=(1.0, 0.8, 1.0)):
    """``n`` triangle leaves at random orientations in an ellipsoid."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = np.asarray(center) + u * (radius * rng.random(n) ** (1 / 3))[:, None] * squash
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(a, rng.normal(size=(n, 3)))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    h = 0.5 * size
    pts = np.stack([pos - h * a, pos + h * a - h * b, pos + h * a + h * b], axis=1)
    return pts.reshape(-1, 3), np.arange(3 * n).reshape(n, 3)


def fence(path, light_size=(4.0, 2.0)):
    """Twelve slats and a rail (158 triangles) under a rect light of ``light_size``."""
    stage = _stage(path)
    _ground(stage, 40)
    for i in range(12):
        pts, faces = box_arrays((-11 + 2 * i, 3.0, 0.0), (0.5, 6.0, 0.25))
        mesh(stage, f"/World/fence/slat{i}", pts, faces)
    pts, faces = box_arrays((0, 4.5, 0.2), (24, 0.4, 0.2))
    mesh(stage, "/World/fence/rail", pts, faces)
    from pxr import UsdLux

    lt = UsdLux.RectLight.Define(stage, "/World/area")
    lt.CreateWidthAttr(float(light_size[0]))
    lt.CreateHeightAttr(float(light_size[1]))
    aim(lt, (3.0, 14.0, 7.0), (0.0, 0.0, -5.0))
    _camera(stage, (6.0, 22.0, -24.0), (0.0, 0.0, -6.0))
    stage.GetRootLayer().Save()
    return str(path)


def boxes_grazing(path, elevation=8.0):
    stage = _stage(path)
    _ground(stage, 80)
    rng = np.random.default_rng(3)
    for i in range(14):
        c = rng.uniform(-25, 25, 3)
        s = rng.uniform(1.5, 5.0, 3)
        c[1] = s[1] / 2
        pts, faces = box_arrays(c, s)
        mesh(stage, f"/World/boxes/box{i}", pts, faces)
    el = np.radians(elevation)
    _sun(stage, (np.cos(el) * 0.8, np.sin(el), np.cos(el) * 0.6), 0.53)
    _camera(stage, (-40.0, 35.0, -45.0), (0.0, 0.0, 0.0))
    stage.GetRootLayer().Save()
    return str(path)


def tree_arrays(leaves, rng, height=8.0, crown=4.5):
    """A trunk, a few branches and ``leaves`` leaves: points and triangle faces."""
    parts = []
    trunk = box_arrays((0, height * 0.35, 0), (0.5, height * 0.7, 0.5))
    parts.append(trunk)
    for k in range(6):
        a = 2 * np.pi * k / 6
        c = np.array([np.cos(a) * 1.2, height * 0.6, np.sin(a) * 1.2])
        parts.append(box_arrays(c, (0.2 + 2.0 * abs(np.cos(a)), 0.2, 0.2 + 2.0 * abs(np.sin(a)))))
    pts_all, faces_all, counts, base = [], [], [], 0
    for pts, faces in parts:
        pts_all.append(pts)
        faces_all.append(faces.reshape(-1) + base)
        counts.append(np.full(faces.shape[0], 4))
        base += len(pts)
    lp, lf = leaf_arrays(leaves, (0, height * 0.75, 0), crown, 0.35, rng)
    pts_all.append(lp)
    faces_all.append(lf.reshape(-1) + base)
    counts.append(np.full(lf.shape[0], 3))
    return np.concatenate(pts_all), np.concatenate(counts), np.concatenate(faces_all)


TREE_EYE, TREE_TARGET = (-16.0, 20.0, -22.0), (-2.0, 2.0, -3.0)


def tree(path, leaves=20000, angle=3.0, seed=11, elevation=55.0, eye=TREE_EYE,
         target=TREE_TARGET):
    """The foliage tree on a ground plane under a sun ``elevation`` degrees high."""
    stage = _stage(path)
    _ground(stage, 40)
    pts, counts, idx = tree_arrays(leaves, np.random.default_rng(seed))
    mesh(stage, "/World/tree", pts, counts, idx, color=(0.2, 0.45, 0.15))
    el = np.radians(elevation)
    _sun(stage, (np.cos(el) * 0.6, np.sin(el), np.cos(el) * 0.8), angle)
    _camera(stage, eye, target)
    stage.GetRootLayer().Save()
    return str(path)


def forest(path, trees=60, leaves=2500, light_size=8.0, seed=5):
    """A PointInstancer of three tree prototypes under a square light."""
    from pxr import Gf, Sdf, UsdGeom, Vt

    stage = _stage(path)
    _ground(stage, 60)
    rng = np.random.default_rng(seed)
    inst = UsdGeom.PointInstancer.Define(stage, "/World/forest")
    protos = []
    for k in range(3):
        pts, counts, idx = tree_arrays(leaves, rng, height=6.0 + k, crown=2.5 + 0.5 * k)
        p = f"/World/forest/prototypes/tree{k}"
        mesh(stage, p, pts, counts, idx, color=(0.2, 0.4 + 0.1 * k, 0.15))
        protos.append(Sdf.Path(p))
    inst.CreatePrototypesRel().SetTargets(protos)
    pos = np.column_stack([rng.uniform(-30, 30, trees), np.zeros(trees),
                           rng.uniform(-30, 30, trees)])
    inst.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(pos.astype(np.float32)))
    inst.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(rng.integers(0, 3, trees).astype(np.int32)))
    angles = rng.uniform(0, 360, trees)
    orients = [Gf.Quath(float(np.cos(np.radians(a) / 2)), 0.0,
                        float(np.sin(np.radians(a) / 2)), 0.0) for a in angles]
    inst.CreateOrientationsAttr(orients)
    _rect(stage, (0.0, 40.0, 0.0), (light_size, light_size))
    _camera(stage, (30.0, 45.0, 55.0), (0.0, 0.0, 0.0))
    stage.GetRootLayer().Save()
    return str(path)


PRODUCTION_LIGHT = (0.0, 30.0, 2.0)  # the square light, facing down
PRODUCTION_EYE, PRODUCTION_TARGET = (24.0, 26.0, 40.0), (0.0, 3.0, 0.0)


def production(folder, triangles=1_400_000, seed=9, light_size=6.0):
    """``folder/shot.usda``: a layout referencing an asset through a payload, instanceable props,
    a MaterialX look that this USD cannot open, a camera and a square light."""
    from pxr import Gf, Sdf, Usd, UsdGeom

    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    # The hero asset: a dense "plant" split over a few meshes, in its own .usdc layer.
    asset = os.path.join(folder, "hero_geo.usdc")
    st = Usd.Stage.CreateNew(asset)
    root = UsdGeom.Xform.Define(st, "/hero")
    st.SetDefaultPrim(root.GetPrim())
    per = triangles // 4
    for k in range(4):
        pts, counts, idx = tree_arrays(per, rng, height=7.0 + k, crown=3.0 + 0.4 * k)
        m = mesh(st, f"/hero/part{k}", pts, counts, idx, color=(0.25, 0.5, 0.2))
        m.AddTranslateOp().Set(Gf.Vec3d(float(k * 5 - 7.5), 0.0, float((k % 2) * 4 - 2)))
    st.GetRootLayer().Save()
    # A prop, referenced many times as an instance.
    prop = os.path.join(folder, "crate.usda")
    st = Usd.Stage.CreateNew(prop)
    root = UsdGeom.Xform.Define(st, "/crate")
    st.SetDefaultPrim(root.GetPrim())
    pts, faces = box_arrays((0, 0.75, 0), (1.5, 1.5, 1.5))
    mesh(st, "/crate/geo", pts, faces, color=(0.6, 0.45, 0.3))
    st.GetRootLayer().Save()
    # The look: a MaterialX file that this usd-core has no plugin for.
    with open(os.path.join(folder, "hero_look.mtlx"), "w") as f:
        f.write('<?xml version="1.0"?>\n<materialx version="1.38"></materialx>\n')
    shot = os.path.join(folder, "shot.usda")
    stage = _stage(shot)
    _ground(stage, 50)
    hero = stage.DefinePrim("/World/hero", "Xform")
    hero.GetPayloads().AddPayload(Sdf.Payload("./hero_geo.usdc"))
    look = stage.DefinePrim("/World/hero_look", "Scope")
    look.GetReferences().AddReference("./hero_look.mtlx")
    for i in range(20):
        p = stage.DefinePrim(f"/World/props/crate{i}", "Xform")
        p.GetReferences().AddReference("./crate.usda")
        p.SetInstanceable(True)
        UsdGeom.Xformable(p).AddTranslateOp().Set(
            Gf.Vec3d(float(rng.uniform(-20, 20)), 0.0, float(rng.uniform(8, 20))))
    _rect(stage, PRODUCTION_LIGHT, (light_size, light_size))
    _camera(stage, PRODUCTION_EYE, PRODUCTION_TARGET)
    stage.GetRootLayer().Save()
    return shot


def louvers(path, tilt=25.0, spacing=0.3):
    """The paper's Fig. 1 as a stage: closed blinds of thin slats, steep in the MDI, under a
    6 x 6 light; an orthographic camera below the slats sees the umbra on the ground."""
    from pxr import Gf, UsdGeom

    stage = _stage(path)
    _ground(stage, 30)
    t = np.radians(tilt)
    u = np.array([np.sin(t), np.cos(t), 0.0])
    for i in range(-12, 13):
        b = np.array([i * spacing, 3.0, 0.0])
        top = b + 3.0 * u
        pts = [b + [0, 0, -4], b + [0, 0, 4], top + [0, 0, 4], top + [0, 0, -4]]
        mesh(stage, f"/World/blinds/slat{i + 12}", pts, [[0, 1, 2, 3]])
    _rect(stage, (0.0, 10.0, 0.0), (6.0, 6.0))
    cam = UsdGeom.Camera.Define(stage, "/World/camera")
    cam.CreateProjectionAttr("orthographic")
    cam.CreateHorizontalApertureAttr(30.0)
    cam.CreateVerticalApertureAttr(30.0)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.01, 100.0))
    cam.AddTranslateOp().Set(Gf.Vec3d(0.0, 2.0, 0.0))
    cam.AddRotateXOp().Set(-90.0)
    stage.GetRootLayer().Save()
    return str(path)


def closed_room(path, half=0.5, height=4.0, light_height=30.0, light_size=24.0):
    """The paper's §5 leak as a stage: a closed room (floor, four walls, roof) under a rect light
    wider than it; an orthographic camera inside looks down at the floor, which is all umbra.
    Seen from the light the walls are steep and the rays toward the light's far side shallow,
    so rays tested only at bucket boundaries, or against the depth pixels, step over them."""
    from pxr import Gf, UsdGeom

    stage = _stage(path)
    a, h = half, height
    quads = [[[-a, 0, -a], [-a, 0, a], [a, 0, a], [a, 0, -a]],
             [[-a, h, -a], [a, h, -a], [a, h, a], [-a, h, a]]]
    for s in (-a, a):
        quads.append([[s, 0, -a], [s, 0, a], [s, h, a], [s, h, -a]])
        quads.append([[-a, 0, s], [a, 0, s], [a, h, s], [-a, h, s]])
    for i, q in enumerate(quads):
        mesh(stage, f"/World/room/face{i}", q, [[0, 1, 2, 3]])
    _rect(stage, (0.0, light_height, 0.0), (light_size, light_size))
    cam = UsdGeom.Camera.Define(stage, "/World/camera")
    cam.CreateProjectionAttr("orthographic")
    cam.CreateHorizontalApertureAttr(20.0 * a * 0.96)
    cam.CreateVerticalApertureAttr(20.0 * a * 0.96)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.01, 100.0))
    cam.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.5, 0.0))
    cam.AddRotateXOp().Set(-90.0)
    stage.GetRootLayer().Save()
    return str(path)
