"""Where the node is 5x the Embree peer: its speed-up and MAE over light size and geometry.

    python benchmarks/envelope.py [--quick] [--json PATH] [--docs DIR]

The issue's targets name two stages (a foliage tree under a 3 degree sun, a production asset
under a square light); this sweeps the light's size on four families of stage, the light's kind
on one and the geometry's density on another, at the speed table's settings (960x540, 36 rays
per fully covered fragment, 32 buckets, MDI 1024², all cores):

- ``tree``: the 60k-triangle foliage tree under a sun of 1 .. 20 degrees;
- ``production``: the 1.4M-triangle production shot under its square light, 3 .. 24 wide (30
  above the ground); then under a sphere and a disk light in its place, 6 and 12 across (the
  sphere's apparent disk turns with each receiver);
- ``forest``: the PointInstancer forest (60 trees, 2500 leaves each: 155k triangles) under a
  square light 1 .. 16 wide (40 above); then with 500 and with 10000 leaves a tree (35k, 605k
  triangles) under the 2 and 8 wide lights;
- ``fence``: 158 triangles of slats under a rect light of 0.5 x 0.25 .. 8 x 4 (19 away).

Each row: the node's seconds (``--stats`` ``seconds.shadow``), the C Embree peer's at 36 rays a
pixel on all cores (BVH build and primary rays counted), both the fastest of ``REPEATS`` runs
measured in this run (the two programs' runs alternating), the node's speed-up, both MAEs
against the same peer at 256 rays (one-surface interior pixels, as in docs/speed.md), and how
the node decided its receivers. The light's angle
is the one it subtends at the ground below it (the fence's light: at the point it is aimed at;
the sun: its own angle): penumbra width, and with it the node's sampled share, follows it.
Needs Embree's headers (``libembree-dev``) for the peer; without them the script says so and
exits 1.

Writes a JSON file and docs/envelope.md; prints the table.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import run as bench  # noqa: E402
import speed  # noqa: E402
import stages  # noqa: E402

from mdi_comp.camera import make_view  # noqa: E402
from mdi_comp.metrics import compare  # noqa: E402
from mdi_comp.native import default_threads  # noqa: E402
from mdi_comp.stage import read_scene  # noqa: E402

REPEATS = 5
TARGET = 5.0  # the speed-up over the Embree peer
MAE_BOUND = 0.03  # and its error bound

# From the fence's light (3, 14, 7) to its aim point on the ground (0, 0, -5).
FENCE_DISTANCE = math.sqrt(3.0**2 + 14.0**2 + 12.0**2)


def meets(row: dict) -> bool:
    """Is the row at the issue's targets: TARGET x the peer within MAE_BOUND?"""
    return row["speedup"] >= TARGET and row["mae"] <= MAE_BOUND


def rect_angle(size: float, distance: float) -> float:
    """Degrees a light ``size`` wide subtends at ``distance``."""
    return math.degrees(2.0 * math.atan(0.5 * size / distance))


def measure(family, label, angle, path, light_name, resolution, peer, folder, repeats):
    """One row: node and peer seconds (fastest of ``repeats``), speed-up, MAEs, receivers."""
    scene = read_scene(path)
    scene.lights = [lt for lt in scene.lights if lt.name == light_name]
    light = scene.lights[0]
    view = make_view(scene.camera, *resolution)
    node, res, secs, shadow = paired_best(scene, view, light, resolution, peer, folder, repeats)
    truth = speed.truth_of(peer, scene, view, light, folder)
    mask = speed.interior(res.alpha, res.fragments.nfrag)
    c = res.lights[0].stats["receivers"]
    row = {"family": family, "light": label, "angle_deg": angle,
           "triangles": int(scene.triangles.shape[0]), "node_s": node, "embree_c_36_s": secs,
           "speedup": secs / max(node, 1e-9),
           "mae": compare(res.lights[0].flat, truth, mask)["mae"],
           "embree_c_36_mae": compare(shadow, truth, mask)["mae"],
           "sampled_share": c["sampled"] / max(c["receivers"], 1),
           "rays_per_sampled": c["rays"] / max(c["sampled"], 1)}
    print(f"{family} {label}: {row['speedup']:.2f}x, MAE {row['mae']:.4f}", flush=True)
    return row


def paired_best(scene, view, light, resolution, peer, folder, repeats):
    """(node seconds, its last result, the C peer's seconds at 36 rays, its shadow): each the
    fastest of ``repeats`` runs, the two programs' runs alternating, so that a drift of this
    VM's speed within the row moves both (one block of each had let rows near 5x flip between
    runs by 10 %)."""
    node, peer_s, res, shadow = float("inf"), float("inf"), None, None
    for _ in range(repeats):
        t, res = speed.node_seconds(scene, resolution, default_threads(), 1)
        node = min(node, t)
        s, shadow = bench.embree_c(peer, scene, view, light, 6, folder)
        peer_s = min(peer_s, s)
    return node, res, peer_s, shadow


def cases(folder: str, quick: bool):
    """(family, label, angle, stage path, light name) for every row, the stages written."""
    out = []
    for angle in (1.0, 20.0) if quick else (1.0, 3.0, 10.0, 20.0):
        p = os.path.join(folder, f"tree_{angle:g}.usda")
        stages.tree(p, leaves=2000 if quick else 60_000, angle=angle)
        out.append(("tree", f"sun {angle:g}°", angle, p, "sun"))
    shot = stages.production(os.path.join(folder, "production"),
                             triangles=20_000 if quick else 1_400_000)
    for size in (3.0, 24.0) if quick else (3.0, 6.0, 12.0, 24.0):
        p = os.path.join(os.path.dirname(shot), f"shot_{size:g}.usda")
        write_rect_size(shot, p, "/World/square", size)
        out.append(("production", f"{size:g} x {size:g}", rect_angle(size, 30.0), p, "square"))
    for kind in ("sphere", "disk"):
        for size in (6.0,) if quick else (6.0, 12.0):
            p = os.path.join(os.path.dirname(shot), f"shot_{kind}_{size:g}.usda")
            write_round_light(shot, p, "/World/square", kind, size)
            out.append((f"production, {kind} light", f"{size:g} across", rect_angle(size, 30.0),
                        p, "square"))
    trees, leaves = (6, 300) if quick else (60, 2500)
    forest = [("forest", 2.0, leaves), ("forest", 16.0, leaves)] if quick else (
        [("forest", s, leaves) for s in (1.0, 2.0, 4.0, 8.0, 16.0)]
        + [(f"forest, {n} leaves a tree", s, n) for n in (500, 10_000) for s in (2.0, 8.0)])
    for family, size, n in forest:
        p = os.path.join(folder, f"forest_{size:g}_{n}.usda")
        stages.forest(p, trees=trees, leaves=n, light_size=size)
        out.append((family, f"{size:g} x {size:g}", rect_angle(size, 40.0), p, "square"))
    for w in (0.5, 8.0) if quick else (0.5, 1.0, 2.0, 4.0, 8.0):
        p = os.path.join(folder, f"fence_{w:g}.usda")
        stages.fence(p, light_size=(w, 0.5 * w))
        out.append(("fence", f"{w:g} x {0.5 * w:g}", rect_angle(w, FENCE_DISTANCE), p, "area"))
    return out


def write_rect_size(src: str, dst: str, prim: str, size: float) -> None:
    """``src`` saved as ``dst`` (same folder: its references resolve) with rect light ``prim``
    ``size`` x ``size``."""
    from pxr import Usd, UsdLux

    st = Usd.Stage.Open(src)
    lt = UsdLux.RectLight(st.GetPrimAtPath(prim))
    lt.GetWidthAttr().Set(size)
    lt.GetHeightAttr().Set(size)
    st.GetRootLayer().Export(dst)


def write_round_light(src: str, dst: str, prim: str, kind: str, diameter: float) -> None:
    """``src`` saved as ``dst`` with light ``prim`` replaced by a ``kind`` ("sphere" or "disk")
    light ``diameter`` across, where it was (its transform kept)."""
    from pxr import Usd, UsdGeom, UsdLux

    st = Usd.Stage.Open(src)
    xf = UsdGeom.Xformable(st.GetPrimAtPath(prim)).ComputeLocalToWorldTransform(0)
    st.RemovePrim(prim)
    cls = UsdLux.SphereLight if kind == "sphere" else UsdLux.DiskLight
    lt = cls.Define(st, prim)
    lt.CreateRadiusAttr(0.5 * diameter)
    UsdGeom.Xformable(lt).AddTransformOp().Set(xf)
    st.GetRootLayer().Export(dst)


def envelope(rows) -> list[dict]:
    """Per family: the widest light measured at which the node is still >= TARGET x the peer
    within the MAE bound (None when none is), and the narrowest at which it is not."""
    out = []
    for fam in dict.fromkeys(r["family"] for r in rows):
        own = [r for r in rows if r["family"] == fam]
        ok = [r for r in own if meets(r)]
        bad = [r for r in own if r not in ok]
        out.append({"family": fam,
                    "widest_met": max(ok, key=lambda r: r["angle_deg"])["light"] if ok else None,
                    "narrowest_missed": (min(bad, key=lambda r: r["angle_deg"])["light"]
                                         if bad else None)})
    return out


def row_table(rows, label: str = "light") -> list[str]:
    """The rows' table (markdown lines); ``label`` heads the column of each row's ``light``."""
    lines = speed._head("family", label, "angle °", "tris", "node s", "Embree C-36 s",
                        "node speed-up", "node MAE", "Embree C-36 MAE", "sampled receivers",
                        "rays a sampled receiver")
    for r in rows:
        met = "" if meets(r) else " (under)"
        lines.append(f"| {r['family']} | {r['light']} | {r['angle_deg']:.1f} | "
                     f"{r['triangles']:,} | {r['node_s']:.3f} | {r['embree_c_36_s']:.3f} | "
                     f"{r['speedup']:.2f}x{met} | {r['mae']:.4f} | {r['embree_c_36_mae']:.4f} | "
                     f"{100 * r['sampled_share']:.0f} % | {r['rays_per_sampled']:.1f} |")
    return lines


def measure_cases(script: str, build_cases, quick: bool, prefix: str):
    """Every case ``build_cases(folder, quick)`` writes, measured: (resolution, repeats, rows),
    or None (said on stderr, as ``script``) when the C Embree peer does not build."""
    resolution = (96, 54) if quick else (960, 540)
    repeats = 1 if quick else REPEATS
    folder = tempfile.mkdtemp(prefix=prefix)
    peer = bench.build_embree_peer(folder)
    if not peer:
        print(f"{script}: the C Embree peer did not build (libembree-dev missing?)",
              file=sys.stderr)
        return None
    todo = build_cases(folder, quick)
    # A warm-up render: the first ones after the stages' writing lag (the sweep's note in
    # speed.py), and would fall on the first row alone.
    speed.node_seconds(read_scene(todo[0][3]), resolution, default_threads(), 1)
    rows = [measure(*case, resolution, peer, folder, repeats) for case in todo]
    return resolution, repeats, rows


def tables(doc) -> str:
    lines = row_table(doc["rows"])
    lines += [""] + speed._head("family", f"widest light at >= {TARGET:g}x, MAE <= {MAE_BOUND}",
                                "narrowest light under")
    for e in doc["envelope"]:
        lines.append(f"| {e['family']} | {e['widest_met'] or 'none'} | "
                     f"{e['narrowest_missed'] or 'none'} |")
    return "\n".join(lines)


def write_docs(path, doc) -> None:
    text = f"""# Speed envelope

Regenerated by `python benchmarks/envelope.py` on {doc['machine']} ({doc['date']}); every figure
was measured in that one run, at docs/speed.md's settings (960x540, 36 rays per fully covered
fragment, 32 buckets, MDI 1024², all cores), each time the fastest of {doc['repeats']} runs, the
node's and the peer's alternating.
The speed-up is the C Embree peer's seconds at 36 rays a pixel over the node's; MAE is against
the same peer at 256 rays, on interior pixels the camera sees one surface through. "(under)"
marks a row short of {TARGET:g}x or over MAE {MAE_BOUND}. The angle is the light's, seen from
the ground below it (the fence's light: from the point it is aimed at; the sun: its own angle).

The node's cost follows its sampled share (receivers whose filters hold a blocker but not
everywhere: penumbra, and the whole ground under a porous canopy) and the rays those take, not
the triangle count; Embree's follows the triangle count (its BVH's depth), not the light. So
within a family the speed-up falls as the light widens, and across families it rises with the
geometry: the 158-triangle fence is a BVH Embree leaves in a few steps, and the forest's canopy
keeps four in ten of its receivers sampled under the smallest light. The issue's two stages are
the tree's 3° row and the production's 6 x 6 row; docs/speed.md measures those at the minimum
of 7 runs.

{tables(doc)}
"""
    with open(path, "w") as f:
        f.write(text)


def main(argv=None) -> int:
    args = bench.parse_args(argv, __doc__.splitlines()[0], "envelope.json", "envelope.md")
    measured = measure_cases("envelope.py", cases, args.quick, "mdi_envelope_")
    if measured is None:
        return 1
    resolution, repeats, rows = measured
    doc = {**bench.machine_and_date(),
           "quick": args.quick, "repeats": repeats, "resolution": list(resolution),
           "target": TARGET, "mae_bound": MAE_BOUND, "rows": rows, "envelope": envelope(rows)}
    print(tables(doc))
    bench.save(args, doc, write_docs, "envelope.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
