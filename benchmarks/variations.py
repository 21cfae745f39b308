"""The issue's two stages varied beyond the light's size: is the node still 5x the Embree peer?

    python benchmarks/variations.py [--quick] [--json PATH] [--docs DIR]

The acceptance asks for 5x the Embree peer at MAE <= 0.03 "on hidden stages". docs/envelope.md
widens the lights; this moves everything else a stage of the same kind might move, one thing at
a time, at the speed table's settings (960x540, 36 rays per fully covered fragment, 32 buckets,
MDI 1024², all cores):

- ``tree`` (60k triangles, a 3 degree sun 55 degrees high, as in docs/speed.md): the sun 20, 30
  and 75 degrees high, another seed for the tree, a 5 degree sun, a camera low under the crown;
- ``production`` (1.4M triangles under a 6 x 6 light 30 above the ground): the light off axis
  and aimed at the asset, a 4 x 4 light at 18 (a wider angle), an 8 x 8 one, the camera close
  to the asset, the camera from the other side.

Each row is envelope.py's (the node's seconds and the C Embree peer's at 36 rays a pixel, both
the fastest of ``envelope.REPEATS`` runs in this run; both MAEs against the peer at 256 rays).
Needs Embree's headers (``libembree-dev``) for the peer; without them the script says so and
exits 1.

Writes a JSON file and docs/variations.md; prints the table.
"""

from __future__ import annotations

import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import envelope  # noqa: E402
import run as bench  # noqa: E402
import stages  # noqa: E402

# (label, stages.tree keywords) for the tree's rows; the first is docs/speed.md's stage.
TREE = [("as in docs/speed.md", {}),
        ("sun 20° high", {"elevation": 20.0}),
        ("sun 30° high", {"elevation": 30.0}),
        ("sun 75° high", {"elevation": 75.0}),
        ("another seed", {"seed": 23}),
        ("5° sun", {"angle": 5.0}),
        ("camera under the crown", {"eye": (10.0, 6.0, -14.0), "target": (0.0, 3.0, 0.0)})]

# (label, light centre, the point it is aimed at, light size, camera eye, camera target) for the
# production rows; straight down from (x, y, z) is the shot's own light.
P = stages
DOWN = (P.PRODUCTION_LIGHT[0], 0.0, P.PRODUCTION_LIGHT[2])
PRODUCTION = [
    ("as in docs/speed.md", P.PRODUCTION_LIGHT, DOWN, 6.0, P.PRODUCTION_EYE, P.PRODUCTION_TARGET),
    ("light off axis, aimed at the asset", (18.0, 24.0, 10.0), (0.0, 3.0, 0.0), 6.0,
     P.PRODUCTION_EYE, P.PRODUCTION_TARGET),
    ("4 x 4 light 18 high", (0.0, 18.0, 2.0), (0.0, 0.0, 2.0), 4.0, P.PRODUCTION_EYE,
     P.PRODUCTION_TARGET),
    ("8 x 8 light", P.PRODUCTION_LIGHT, DOWN, 8.0, P.PRODUCTION_EYE, P.PRODUCTION_TARGET),
    ("camera close to the asset", P.PRODUCTION_LIGHT, DOWN, 6.0, (10.0, 8.0, 16.0),
     (0.0, 4.0, 0.0)),
    ("camera from the other side", P.PRODUCTION_LIGHT, DOWN, 6.0, (-26.0, 22.0, -36.0),
     (0.0, 3.0, 0.0))]


def write_variant(src: str, dst: str, light_center, light_target, size: float, eye,
                  target) -> None:
    """The production shot ``src`` saved as ``dst`` (same folder: its references resolve) with its
    square light at ``light_center`` aimed at ``light_target``, ``size`` x ``size``, and its
    camera at ``eye`` looking at ``target``."""
    from pxr import Usd, UsdGeom, UsdLux

    from mdi_comp.examples.build import aim

    st = Usd.Stage.Open(src)
    lt = UsdLux.RectLight(st.GetPrimAtPath("/World/square"))
    lt.GetWidthAttr().Set(size)
    lt.GetHeightAttr().Set(size)
    for prim, (e, t) in (("/World/square", (light_center, light_target)),
                         ("/World/camera", (eye, target))):
        xf = UsdGeom.Xformable(st.GetPrimAtPath(prim))
        xf.ClearXformOpOrder()
        aim(xf, e, t)
    st.GetRootLayer().Export(dst)


def cases(folder: str, quick: bool):
    """(family, label, angle, stage path, light name) for every row, the stages written."""
    out = []
    for i, (label, kw) in enumerate(TREE[:2] if quick else TREE):
        p = os.path.join(folder, f"tree_{i}.usda")
        stages.tree(p, leaves=2000 if quick else 60_000, **{"angle": 3.0, **kw})
        out.append(("tree", label, kw.get("angle", 3.0), p, "sun"))
    shot = stages.production(os.path.join(folder, "production"),
                             triangles=20_000 if quick else 1_400_000)
    for i, (label, center, aim_at, size, eye, target) in enumerate(PRODUCTION[:2] if quick
                                                                   else PRODUCTION):
        p = os.path.join(os.path.dirname(shot), f"variant_{i}.usda")
        write_variant(shot, p, center, aim_at, size, eye, target)
        distance = math.dist(center, aim_at)
        out.append(("production", label, envelope.rect_angle(size, distance), p, "square"))
    return out


def tables(doc) -> str:
    lines = envelope.row_table(doc["rows"], "variation")
    met = sum(envelope.meets(r) for r in doc["rows"])
    lowest = min(doc["rows"], key=lambda r: r["speedup"])
    lines += ["", f"{met} of {len(doc['rows'])} rows at >= {envelope.TARGET:g}x within MAE "
                  f"{envelope.MAE_BOUND}; the lowest speed-up {lowest['speedup']:.2f}x "
                  f"({lowest['family']}, {lowest['light']})."]
    return "\n".join(lines)


def write_docs(path, doc) -> None:
    text = f"""# Speed on variations of the issue's stages

Regenerated by `python benchmarks/variations.py` on {doc['machine']} ({doc['date']}); every
figure was measured in that one run, at docs/speed.md's settings (960x540, 36 rays per fully
covered fragment, 32 buckets, MDI 1024², all cores), each time the fastest of {doc['repeats']}
runs, the node's and the peer's alternating. Columns as in docs/envelope.md (the angle: the
light's, seen from the point it is aimed at; the sun's own). The issue names two stages; its
acceptance asks for {envelope.TARGET:g}x the Embree peer at MAE <= {envelope.MAE_BOUND} on
hidden ones. docs/envelope.md widens the lights;
here the sun's height, the tree's seed, the light's place and the camera move instead, one at
a time. Rows flip near {envelope.TARGET:g}x with this VM's noise: only a run's own ratios
compare.

{tables(doc)}
"""
    with open(path, "w") as f:
        f.write(text)


def main(argv=None) -> int:
    args = bench.parse_args(argv, __doc__.splitlines()[0], "variations.json", "variations.md")
    measured = envelope.measure_cases("variations.py", cases, args.quick, "mdi_variations_")
    if measured is None:
        return 1
    resolution, repeats, rows = measured
    doc = {**bench.machine_and_date(),
           "quick": args.quick, "repeats": repeats, "resolution": list(resolution),
           "target": envelope.TARGET, "mae_bound": envelope.MAE_BOUND, "rows": rows}
    print(tables(doc))
    bench.save(args, doc, write_docs, "variations.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
