"""The fidelity and speed table: every figure measured in one run, on this machine.

    python benchmarks/run.py [--quick] [--json PATH] [--docs DIR]

Stages: the paper's poles-and-bush under the sun, 10x the sun's solid angle, 4x4 and 8x8 square
lights and the four-lights (corners) filter (§3.3, §4.3); a dense tree of >= 1.2M triangles (the
paper's bad case); a closed room under a light wider than it (the leak the paper's §5 names);
a geometry sweep. For each: the node's seconds and the whole run's, rays per
second, the MDI's bytes against PQ(R+8)+4S, layers, and MAE / RMSE / p99 / leaks / acne against
ground truth (Embree distributed ray tracing, 256 stratified rays over the light's true shape),
with the peers measured in the same run: Embree at the node's ray count, single-layer PCF and
PCSS, and the paper's rays without buckets. Writes a JSON file, PNG panels (ours, truth,
difference) and docs/results.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from mdi_comp.camera import make_view  # noqa: E402
from mdi_comp.examples.build import poles_and_bush  # noqa: E402
from mdi_comp.groundtruth import trace_shadow  # noqa: E402
from mdi_comp.mdi import mdi_bytes  # noqa: E402
from mdi_comp.metrics import compare, interior_pixels  # noqa: E402
from mdi_comp.pipeline import RenderOptions, render_scene  # noqa: E402
from mdi_comp.scene import Scene  # noqa: E402
from mdi_comp.stage import read_scene  # noqa: E402

PEERS = ("nobuckets", "pcf", "pcss")
KINDS = {"distant": 0, "rect": 1, "sphere": 2, "disk": 3}


def build_embree_peer(folder: str) -> str | None:
    """Compile peers/embree_drt.c against Embree 3 (Debian's libembree-dev); None if absent."""
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    exe = os.path.join(folder, "embree_drt")
    src = os.path.join(HERE, "peers", "embree_drt.c")
    if not cc:
        return None
    r = subprocess.run([cc, "-O3", "-fopenmp", src, "-lembree3", "-lm", "-o", exe],
                       capture_output=True, text=True)
    return exe if r.returncode == 0 else None


def embree_c(exe: str, scene, view, light, n: int, folder: str):
    """Run the C peer: (seconds from BVH build to the last ray, shadow (H, W))."""
    import struct
    import subprocess

    m = np.asarray(light.light_to_world, float)
    scale = np.linalg.norm(m[:3, :3], axis=1)
    radius = 0.0 if light.treat_as_point else light.radius * float(scale.mean())
    if light.kind == "disk":
        radius = light.radius * float(scale[0])
    head = struct.pack("<5i4x", view.width, view.height, n, KINDS[light.kind],
                       int(view.orthographic))
    body = struct.pack("<16d4d16d4d", *np.asarray(view.camera_to_world, float).ravel(),
                       *view.window, *m.ravel(), light.angle, light.width * scale[0],
                       light.height * scale[1], radius)
    tris = np.ascontiguousarray(scene.triangles, np.float32)
    inp, out = os.path.join(folder, "peer_in.bin"), os.path.join(folder, "peer_out.bin")
    with open(inp, "wb") as f:
        f.write(head + body + struct.pack("<q", tris.shape[0]) + tris.tobytes())
    r = subprocess.run([exe, inp, out], capture_output=True, text=True, check=True)
    shadow = np.fromfile(out, np.float32).reshape(view.height, view.width)
    return float(r.stdout.strip()), shadow


def embree_c_best(exe: str, scene, view, light, n: int, folder: str, repeats: int):
    """The C peer run ``repeats`` times: (its fastest seconds, its shadow, seeded: the same
    every run)."""
    runs = [embree_c(exe, scene, view, light, n, folder) for _ in range(repeats)]
    return min(s for s, _ in runs), runs[-1][1]


def paper_stages(folder: str, quick: bool) -> list[dict]:
    """The colour-plate scene and its variants: (name, stage path, light name, filter)."""
    leaves = 600 if quick else 3000
    sun10 = 0.53 * np.sqrt(10.0)  # 10x the solid angle: sqrt(10) x the angular diameter
    specs = [
        ("sun", dict(), "sun"),
        ("sun_x10", dict(sun_angle=sun10), "sun"),
        ("square_4x4", dict(square_size=4.0), "square"),
        ("square_8x8", dict(square_size=8.0), "square"),
        ("four_lights", dict(square_size=8.0, filter="corners"), "square"),
    ]
    out = []
    for name, kw, light in specs:
        path = os.path.join(folder, f"{name}.usda")
        poles_and_bush(path, leaves=leaves, **kw)
        out.append({"name": name, "stage": path, "light": light,
                    "corners": kw.get("filter") == "corners"})
    return out


def louvers_stage(folder: str) -> dict:
    import stages

    path = os.path.join(folder, "louvers.usda")
    stages.louvers(path)
    return {"name": "louvers_fig1", "stage": path, "light": "square"}


def room_stage(folder: str) -> dict:
    import stages

    path = os.path.join(folder, "closed_room.usda")
    stages.closed_room(path)
    return {"name": "closed_room", "stage": path, "light": "square"}


def tree_stage(folder: str, quick: bool) -> dict:
    import stages

    path = os.path.join(folder, "dense_tree.usda")
    stages.tree(path, leaves=20_000 if quick else 1_250_000, angle=0.53)
    return {"name": "dense_tree", "stage": path, "light": "sun"}


def subdivide(tris: np.ndarray) -> np.ndarray:
    """Each triangle into four at its edge midpoints: the same surface, 4x the triangles."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    return np.concatenate([np.stack(t, axis=1) for t in
                           ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])


def sweep_scene(base: Scene, levels: int) -> Scene:
    """``base`` with every triangle subdivided ``levels`` times: identical geometry and image,
    4^levels the triangles; the node's cost should not change (the paper's claim)."""
    tris = base.triangles
    for _ in range(levels):
        tris = subdivide(tris)
    n = tris.shape[0]
    return Scene(np.ascontiguousarray(tris, np.float32), np.full((n, 3), 0.5, np.float32),
                 np.zeros(n, np.int32), base.prim_paths, base.camera, base.lights,
                 stage_path=base.stage_path)


def corner_lights(light):
    """The four lights that the ``corners`` filter models: squares of 3/8 the side in the
    light's corners (weights.c), as separate rect lights for the ground truth."""
    import dataclasses

    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            m = np.array(light.light_to_world, float)
            m[3, :3] = m[3, :3] + 0.3125 * (sx * light.width * m[0, :3] + sy * light.height *
                                            m[1, :3])
            out.append(dataclasses.replace(light, light_to_world=m, width=0.375 * light.width,
                                           height=0.375 * light.height))
    return out


def trace_truth(scene, view, light, corners: bool, **kw):
    """Ground truth of ``light``, or of its four corner lights averaged (the corners filter)."""
    if not corners:
        return trace_shadow(scene, view, light, **kw)
    parts = [trace_shadow(scene, view, lt, **kw) for lt in corner_lights(light)]
    out = dict(parts[0])
    out["shadow"] = np.mean([p["shadow"] for p in parts], axis=0).astype(np.float32)
    return out


REPEATS = 3


def run_ours(scene, light_name, resolution, samples, method="mdi", repeats=REPEATS, **kw):
    """Render one light; timings are the minimum over ``repeats`` runs (the pixels are
    identical every time)."""
    lights = [lt for lt in scene.lights if lt.name == light_name]
    sc = Scene(scene.triangles, scene.colors, scene.prim_ids, scene.prim_paths, scene.camera,
               lights, stage_path=scene.stage_path)
    best, whole = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = render_scene(sc, RenderOptions(resolution=resolution, samples=samples,
                                             method=method, **kw))
        whole = min(whole, time.perf_counter() - t0)
        if best is None:
            best = res
        else:
            best.seconds = {k: min(v, res.seconds[k]) for k, v in best.seconds.items()}
    return best, best.lights[0], whole


def figures(lr, res, truth) -> dict:
    return compare(lr.flat, truth["shadow"], interior_pixels(res.alpha, truth["interior"]))


def measure_stage(st: dict, resolution, quick: bool, panels: str, peer: str | None = None,
                  folder: str = "") -> dict:
    t0 = time.perf_counter()
    scene = read_scene(st["stage"])
    load = time.perf_counter() - t0
    light = next(lt for lt in scene.lights if lt.name == st["light"])
    view = make_view(scene.camera, *resolution)
    gt_spp = 64 if quick else 256
    t0 = time.perf_counter()
    corners = st.get("corners", False)
    truth = trace_truth(scene, view, light, corners, spp=gt_spp, subpixel=2,
                        workers=1 if quick else 2)
    truth_s = time.perf_counter() - t0
    res, lr, whole = run_ours(scene, st["light"], resolution, 36)
    st_l = lr.stats
    receivers = int(res.fragments.valid.sum())
    row = {
        "stage": st["name"], "triangles": int(scene.triangles.shape[0]),
        "resolution": list(resolution), "receivers": receivers,
        "node_s": res.seconds["shadow"], "mdi_s": res.seconds["mdi"],
        "camera_s": res.seconds["camera"], "whole_s": whole + load, "load_s": load,
        "rays_per_s": receivers * 36 / max(res.seconds["shadow"], 1e-9),
        "mdi_bytes": st_l["bytes"],
        "mdi_formula": mdi_bytes(st_l["resolution"], st_l["resolution"], st_l["buckets"],
                                 st_l["depth_pixels"]),
        "max_layers": st_l["max_layers"], "mean_layers": st_l["mean_layers"],
        "truth_s": truth_s, "truth_spp": gt_spp, **figures(lr, res, truth),
    }
    # Peers on the same MDI inputs, and Embree at the node's ray count.
    row["peers"] = {}
    for method in PEERS:
        pres, plr, pwhole = run_ours(scene, st["light"], resolution, 36, method=method)
        row["peers"][method] = {"node_s": pres.seconds["shadow"], **figures(plr, pres, truth)}
    # The paper's own ray test (two bits per boundary crossing, no slab sides).
    pres, plr, _ = run_ours(scene, st["light"], resolution, 36, slab_sides=False)
    row["peers"]["paper_3_2"] = {"node_s": pres.seconds["shadow"], **figures(plr, pres, truth)}
    t0 = time.perf_counter()  # one run: the Embree peer takes seconds, not milliseconds
    emb = trace_truth(scene, view, light, corners, spp=36 // (4 if corners else 1), subpixel=2,
                      seed=1, workers=1 if quick else 2)
    row["peers"]["embree_36"] = {"node_s": time.perf_counter() - t0,
                                 **compare(emb["shadow"], truth["shadow"],
                                           interior_pixels(res.alpha, truth["interior"]))}
    dres, dlr, _ = run_ours(scene, st["light"], resolution, 36, repeats=1, denoise=True)
    row["denoised_mae"] = figures(dlr, dres, truth)["mae"]
    row["speedup_vs_embree_36"] = row["peers"]["embree_36"]["node_s"] / max(row["node_s"], 1e-9)
    if peer and not corners:
        secs, shadow = embree_c_best(peer, scene, view, light, 6, folder, REPEATS)
        row["peers"]["embree_c_36"] = {"node_s": secs, **compare(
            shadow, truth["shadow"], interior_pixels(res.alpha, truth["interior"]))}
        row["speedup_vs_embree_c_36"] = secs / max(row["node_s"], 1e-9)
    # Error against time: 4 .. 256 rays, ours and Embree's.
    curve_samples = (4, 16, 36) if quick else (4, 16, 36, 64, 144, 256)
    row["curve"] = []
    for n in curve_samples:
        cres, clr, _ = run_ours(scene, st["light"], resolution, n)
        t0 = time.perf_counter()
        e = trace_truth(scene, view, light, corners, spp=max(n // (4 if corners else 1), 1),
                        subpixel=2, seed=2, workers=1 if quick else 2)
        e_s = time.perf_counter() - t0
        mask = interior_pixels(cres.alpha, truth["interior"])
        row["curve"].append({"samples": n, "ours_s": cres.seconds["shadow"],
                             "ours_mae": compare(clr.flat, truth["shadow"], mask)["mae"],
                             "embree_s": e_s,
                             "embree_mae": compare(e["shadow"], truth["shadow"], mask)["mae"]})
    write_panel(os.path.join(panels, f"{st['name']}.png"), lr.flat, truth["shadow"])
    return row


def write_panel(path: str, ours: np.ndarray, truth: np.ndarray) -> None:
    """ours | truth | difference (grey = equal, dark = ours lighter, bright = ours darker)."""
    import OpenImageIO as oiio

    diff = np.clip(0.5 + 2.0 * (ours - truth), 0, 1)
    img = np.concatenate([1 - ours, 1 - truth, diff], axis=1)
    rgb = np.ascontiguousarray((np.clip(img, 0, 1) * 255).astype(np.uint8)[:, :, None].repeat(3, 2))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    out = oiio.ImageOutput.create("png")
    spec = oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, "uint8")
    out.open(path, spec)
    out.write_image(rgb)
    out.close()


def sweep(quick: bool, resolution) -> list[dict]:
    """Node seconds against triangle count (paper: independent of geometric complexity)."""
    folder = tempfile.mkdtemp(prefix="mdi_sweep_")
    path = os.path.join(folder, "sweep.usda")
    poles_and_bush(path, leaves=5000)  # ~10k triangles
    base = read_scene(path)
    rows = []
    for level in (0, 1, 2) if quick else (0, 1, 2, 3, 4, 5):  # ~10k .. ~10M triangles
        sc = sweep_scene(base, level)
        res, lr, whole = run_ours(sc, "sun", resolution, 36)
        rows.append({"triangles": int(sc.triangles.shape[0]), "node_s": res.seconds["shadow"],
                     "mdi_s": res.seconds["mdi"],
                     "mdi_tris_per_s": sc.triangles.shape[0] / max(res.seconds["mdi"], 1e-9),
                     "whole_s": whole, "depth_pixels": lr.stats["depth_pixels"]})
    base_s = rows[0]["node_s"]
    for r in rows:
        r["node_ratio_to_10k"] = r["node_s"] / max(base_s, 1e-9)
    return rows


def table(rows: list[dict]) -> str:
    head = ("| stage | tris | node s | whole s | Mrays/s | MDI MB (=formula) | layers max/mean "
            "| MAE | RMSE | p99 | leaks % | acne % | Embree-36 s (x) | Embree-36 MAE | "
            "nobuckets MAE / leaks % / umbra light | §3.2 rays MAE / leaks % / s | "
            "PCF MAE | PCSS MAE | denoised MAE | "
            "Embree C-36 s (x) | Embree C-36 MAE |")
    lines = [head, "|" + "---|" * 21]
    for r in rows:
        p = r["peers"]
        lines.append(
            f"| {r['stage']} | {r['triangles']:,} | {r['node_s']:.3f} | {r['whole_s']:.2f} | "
            f"{r['rays_per_s'] / 1e6:.1f} | {r['mdi_bytes'] / 1e6:.1f} "
            f"({'=' if r['mdi_bytes'] == r['mdi_formula'] else '!='}) | "
            f"{r['max_layers']}/{r['mean_layers']:.1f} | {r['mae']:.4f} | {r['rmse']:.4f} | "
            f"{r['p99']:.3f} | {100 * r['leak_rate']:.3f} | {100 * r['acne_rate']:.3f} | "
            f"{p['embree_36']['node_s']:.2f} ({r['speedup_vs_embree_36']:.1f}x) | "
            f"{p['embree_36']['mae']:.4f} | {p['nobuckets']['mae']:.4f} / "
            f"{100 * p['nobuckets']['leak_rate']:.3f} / {p['nobuckets']['umbra_light']:.4f} "
            f"(ours {r['umbra_light']:.4f}) | {p['paper_3_2']['mae']:.4f} / "
            f"{100 * p['paper_3_2']['leak_rate']:.3f} / {p['paper_3_2']['node_s']:.3f} | "
            f"{p['pcf']['mae']:.4f} | "
            f"{p['pcss']['mae']:.4f} | {r['denoised_mae']:.4f} | " + (
                f"{p['embree_c_36']['node_s']:.3f} ({r['speedup_vs_embree_c_36']:.2f}x) | "
                f"{p['embree_c_36']['mae']:.4f} |" if "embree_c_36" in p else "n/a | n/a |"))
    return "\n".join(lines)


def sweep_table(rows: list[dict]) -> str:
    lines = ["| triangles | node s | node / node@10k | MDI s | MDI Mtris/s | depth pixels |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['triangles']:,} | {r['node_s']:.3f} | {r['node_ratio_to_10k']:.2f} |"
                     f" {r['mdi_s']:.3f} | {r['mdi_tris_per_s'] / 1e6:.2f} | "
                     f"{r['depth_pixels']:,} |")
    return "\n".join(lines)


def curve_table(rows: list[dict]) -> str:
    lines = ["| stage | rays | ours s | ours MAE | Embree s | Embree MAE |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        for c in r["curve"]:
            lines.append(f"| {r['stage']} | {c['samples']} | {c['ours_s']:.3f} | "
                         f"{c['ours_mae']:.4f} | {c['embree_s']:.2f} | {c['embree_mae']:.4f} |")
    return "\n".join(lines)


def write_docs(path: str, doc: dict) -> None:
    panels = "\n".join(f"![{r['stage']}](results/{r['stage']}.png)\n\n*{r['stage']}: ours | "
                       "ground truth | difference (grey: equal)*\n" for r in doc["stages"])
    text = f"""# Results

Regenerated by `python benchmarks/run.py` on {doc['machine']} ({doc['date']}); every figure below
was measured in that one run. Resolution {doc['resolution'][0]}x{doc['resolution'][1]}, MDI
1024², 32 buckets, 36 rays per receiver. Ground truth: Embree distributed ray tracing with
{doc['stages'][0]['truth_spp'] if doc['stages'] else 256} stratified rays over the light's true
shape, 2x2 primary rays a pixel. Errors on interior pixels (fully covered, away from silhouettes).
Leaks: truth >= 0.98 and ours <= 0.5; acne: truth <= 0.02 and ours >= 0.5.
"Embree-36" is distributed ray tracing at the node's ray count (Embree through embreex, two
processes), timed in the same run (its BVH
build and primary rays counted); the ratio is its time over the node's. "§3.2 rays" is the node
with the paper's own ray test (two bits at each bucket-boundary crossing) instead of testing every
voxel a ray passes through (the default, §5's "complete solution"): the closed room shows the leak
it leaves under a light wider than the walls are apart.

## Stages

{table(doc['stages'])}

## Error against time

{curve_table(doc['stages'])}

## Geometry sweep (the paper's claim: cost independent of geometric complexity)

{sweep_table(doc['sweep'])}

## Pictures

{panels}
"""
    with open(path, "w") as f:
        f.write(text)


def parse_args(argv, description: str, json_name: str, docs_help: str) -> argparse.Namespace:
    """The options every benchmark script takes: --quick, --json PATH, --docs DIR."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks the script runs")
    ap.add_argument("--json", default=os.path.join(HERE, "results", json_name))
    ap.add_argument("--docs", default=os.path.join(os.path.dirname(HERE), "docs"),
                    help=f"folder of {docs_help} ('' to skip)")
    return ap.parse_args(argv)


def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo), else what ``platform`` knows: the speed-ups
    are ratios of two programs on one machine, yet their balance moves with the CPU (division,
    square root and 256-bit throughput differ between generations)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_and_date() -> dict:
    """The machine and the day a benchmark document was measured on."""
    return {"machine": f"{platform.node()} {platform.machine()} ({cpu_model()}) "
                       f"{os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d")}


def save(args: argparse.Namespace, doc: dict, write_docs, page: str) -> None:
    """The JSON document at --json, and (full runs only) the docs page under --docs."""
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, "w") as f:
        json.dump(doc, f, indent=2)
    if args.docs and not args.quick:
        write_docs(os.path.join(args.docs, page), doc)


def main(argv=None) -> int:
    args = parse_args(argv, __doc__.splitlines()[0], "results.json",
                      "results.md and results/*.png")
    resolution = (64, 40) if args.quick else (256, 256)
    folder = tempfile.mkdtemp(prefix="mdi_bench_")
    panels = os.path.join(args.docs or folder, "results")
    stages_list = (paper_stages(folder, args.quick) + [louvers_stage(folder), room_stage(folder)]
                   + [tree_stage(folder, args.quick)])
    peer = build_embree_peer(folder)
    rows = []
    for st in stages_list:
        rows.append(measure_stage(st, resolution, args.quick, panels, peer, folder))
        print(f"{st['name']}: MAE {rows[-1]['mae']:.4f}, node {rows[-1]['node_s']:.3f} s",
              flush=True)
    doc = {**machine_and_date(),
           "resolution": list(resolution), "quick": args.quick, "stages": rows,
           "sweep": sweep(args.quick, resolution)}
    print(table(rows))
    print()
    print(curve_table(rows))
    print()
    print(sweep_table(doc["sweep"]))
    save(args, doc, write_docs, "results.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
