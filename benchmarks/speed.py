"""The speed targets, each a ratio measured in one run on this machine.

    python benchmarks/speed.py [--quick] [--json PATH] [--docs DIR]

At 960x540, 36 rays per receiver, 32 buckets, MDI 1024^2, all cores unless a row says otherwise:

- node seconds (``--stats`` ``seconds.shadow``) against Embree distributed ray tracing in C on
  all cores at the same 36 rays per pixel (BVH build and primary rays counted), on a 60k-triangle
  foliage tree under a 3 degree sun and on the 1.4M-triangle production shot under its square
  light (and, beyond the issue's two, on the acceptance's fence and PointInstancer forest under
  wide rect lights, the forest under a narrow one too), with how the node decided the receivers
  and the MAE of both against ground truth (the same C peer at 16 x 16 = 256
  stratified rays over the light's true shape; embreex at 256 rays when Embree's headers are
  missing);
- the node at 1, 2 threads;
- node seconds against triangle count (the same geometry subdivided, 10k .. 10M, under the sun)
  and the MDI rasteriser's triangles per second (its two passes, and with the window fit);
- the share of USD reading (pxr's import counted) and of EXR writing in a whole ``mdi-comp
  STAGE`` run (the default shot folder: flat AOV, camera deep, deep AOV and every light's MDI;
  the fastest of 5 runs), of the frame's time (``--stats`` ``seconds.total``: the stricter
  figure, without the interpreter's start and the other imports the process's time holds).

Writes a JSON file and docs/speed.md; prints the tables.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import run as bench  # noqa: E402
import stages  # noqa: E402

from mdi_comp.camera import make_view  # noqa: E402
from mdi_comp.examples.build import poles_and_bush  # noqa: E402
from mdi_comp.metrics import compare  # noqa: E402
from mdi_comp.native import default_threads  # noqa: E402
from mdi_comp.node import shadow_aov  # noqa: E402
from mdi_comp.pipeline import RenderOptions, render_scene  # noqa: E402
from mdi_comp.stage import read_scene  # noqa: E402

SAMPLES = 36


def node_seconds(scene, resolution, threads, repeats):
    """(min node seconds over ``repeats`` runs, the first configuration's last result);
    ``threads`` a count, None, or a tuple of configurations, each a count or (count,
    coverage_samples) (False: every fragment all 36 rays, ``--full-fragment-samples``): their
    runs then alternate (a drift of this VM's speed between blocks would otherwise show as
    thread scaling), and the first is a dict by configuration."""
    configs = threads if isinstance(threads, tuple) else (threads,)
    best, res = {c: float("inf") for c in configs}, None
    for _ in range(repeats):
        for c in configs:
            t, coverage = c if isinstance(c, tuple) else (c, True)
            out = render_scene(scene, RenderOptions(resolution=resolution, samples=SAMPLES,
                                                    buckets=32, mdi_resolution=1024, threads=t,
                                                    coverage_samples=coverage))
            best[c] = min(best[c], out.seconds["shadow"])
            res = out if c == configs[0] else res
    return (best if isinstance(threads, tuple) else best[threads]), res


# The node alone (what seconds.shadow times) is cheap to run again, so its thread scaling is the
# minimum of more runs than the whole frame's: a slow spell of this VM that stalls one of two
# threads for a whole run would otherwise show as thread scaling.
NODE_ALONE_REPEATS = 15


def node_alone_repeats(repeats: int) -> int:
    """The node-alone runs for a benchmark of ``repeats`` runs (1 in --quick mode)."""
    return NODE_ALONE_REPEATS if repeats > 1 else 1


def node_alone_seconds(res, configs, repeats):
    """Min seconds of the node alone (``shadow_aov`` on frame ``res``'s fragments and MDI, with
    the settings it ran with) at each thread count of ``configs``, the counts alternating."""
    lr = res.lights[0]
    best = {t: float("inf") for t in configs}
    for _ in range(repeats):
        for t in configs:
            t0 = time.perf_counter()
            shadow_aov(lr.mdi, lr.model, res.fragments, res.view, lr.settings, t)
            best[t] = min(best[t], time.perf_counter() - t0)
    return best


def interior(alpha: np.ndarray, nfrag: np.ndarray | None = None) -> np.ndarray:
    """Fully covered pixels whose 8 neighbours are too (one primary ray a pixel in the peer
    against 4 x 4 sub-samples here: silhouettes are left out), away from the border; with
    ``nfrag``, only pixels the camera sees one surface through (where a leaf's edge lies over
    the ground the node blends both fragments by coverage, the peer's one ray sees one)."""
    full = np.asarray(alpha) > 0.999
    m = full.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(full, dy, 0), dx, 1)
    m[:2] = m[-2:] = False
    m[:, :2] = m[:, -2:] = False
    if nfrag is not None:
        m &= np.asarray(nfrag) == 1
    return m


def truth_of(peer, scene, view, light, folder):
    """Ground truth: the C peer at 256 stratified rays, else embreex at 256."""
    if peer:
        return bench.embree_c(peer, scene, view, light, 16, folder)[1]
    from mdi_comp.groundtruth import trace_shadow

    return trace_shadow(scene, view, light, spp=256, subpixel=1, workers=2)["shadow"]


def versus_embree(name, path, light_name, resolution, peer, folder, repeats):
    t0 = time.perf_counter()
    scene = read_scene(path)
    load = time.perf_counter() - t0
    scene.lights = [lt for lt in scene.lights if lt.name == light_name]
    light = scene.lights[0]
    all_cores = default_threads()
    best, res = node_seconds(scene, resolution, (all_cores, 1, (all_cores, False)), repeats)
    alone = node_alone_seconds(res, (all_cores, 1), node_alone_repeats(repeats))
    node, node_1 = min(best[all_cores], alone[all_cores]), min(best[1], alone[1])
    full = best[(all_cores, False)]
    view = make_view(scene.camera, *resolution)
    truth = truth_of(peer, scene, view, light, folder)
    mask = interior(res.alpha, res.fragments.nfrag)
    covered = interior(res.alpha)
    row = {"stage": name, "triangles": int(scene.triangles.shape[0]), "light": light.kind,
           "resolution": list(resolution), "load_s": load, "node_s": node,
           "node_1_thread_s": node_1, "node_full_fragment_samples_s": full,
           "threads": all_cores,
           "thread_speedup": node_1 / max(node, 1e-9),
           "mae": compare(res.lights[0].flat, truth, mask)["mae"],
           "mae_all_covered": compare(res.lights[0].flat, truth, covered)["mae"],
           "single_surface_share": float(mask.sum() / max(covered.sum(), 1)),
           "receivers": res.lights[0].stats["receivers"],
           "truth": "embree_c_256" if peer else "embreex_256"}
    if peer:
        secs, shadow = bench.embree_c_best(peer, scene, view, light, 6, folder, repeats)
        row.update(embree_c_36_s=secs, embree_c_36_mae=compare(shadow, truth, mask)["mae"],
                   embree_c_36_mae_all_covered=compare(shadow, truth, covered)["mae"],
                   speedup_vs_embree_c_36=secs / max(node, 1e-9),
                   speedup_full_fragment_samples=secs / max(full, 1e-9))
    return row


def raster_seconds(scene, light, repeats):
    """(fit_view seconds, build_mdi seconds): the MDI's window, then its scan and placing."""
    from mdi_comp.lights import light_model
    from mdi_comp.mdi import build_mdi, fit_view

    model = light_model(light, 0.5 * (scene.bounds[0] + scene.bounds[1]))
    fit = build = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        view = fit_view(model, scene.triangles, 1024, default_threads())
        t1 = time.perf_counter()
        build_mdi(scene.triangles, view, 32, default_threads())
        fit, build = min(fit, t1 - t0), min(build, time.perf_counter() - t1)
    return fit, build


def sweep(quick, resolution, repeats):
    """Node seconds and MDI rasterisation against triangle count (the sun light)."""
    folder = tempfile.mkdtemp(prefix="mdi_speed_sweep_")
    path = os.path.join(folder, "sweep.usda")
    poles_and_bush(path, leaves=5000)  # ~10k triangles
    base = read_scene(path)
    base.lights = [lt for lt in base.lights if lt.name == "sun"]
    rows = []
    node_seconds(base, resolution, None, 1)  # warm-up: the first renders after a peer run lag
    levels = [bench.sweep_scene(base, level)  # ~10k .. ~10M triangles
              for level in ((0, 1) if quick else (0, 1, 2, 3, 4, 5))]
    # The node's runs go round the levels, so that a slow spell of this VM falls on all of them
    # (the ratio to 10k is the figure) rather than on one level's block.
    node = [float("inf")] * len(levels)
    for _ in range(repeats):
        for i, sc in enumerate(levels):
            node[i] = min(node[i], node_seconds(sc, resolution, None, 1)[0])
    for sc, secs in zip(levels, node, strict=True):
        fit, build = raster_seconds(sc, sc.lights[0], repeats)
        n = sc.triangles.shape[0]
        rows.append({"triangles": int(n), "node_s": secs, "fit_s": fit, "raster_s": build,
                     "raster_tris_per_s": n / max(build, 1e-9),
                     "mdi_tris_per_s": n / max(fit + build, 1e-9)})
    for r in rows:
        r["node_ratio_to_10k"] = r["node_s"] / max(rows[0]["node_s"], 1e-9)
    return rows


def whole_run(name, path, resolution, folder, repeats):
    """``mdi-comp STAGE`` with the default shot folder: USD and EXR shares of the fastest of
    ``repeats`` runs (each a fresh process)."""
    best = None
    for k in range(repeats):
        out = os.path.join(folder, f"{name}_{k}_mdi")
        stats = os.path.join(folder, f"{name}_{k}.json")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mdi_comp", path, "--resolution",
                        f"{resolution[0]}x{resolution[1]}", "--output-dir", out, "--stats", stats,
                        "-q"], check=True)
        wall = time.perf_counter() - t0
        with open(stats) as f:
            sec = {**json.load(f)["frames"][0]["seconds"], "process": wall}
        if best is None or sec["total"] < best["total"]:
            best = sec
    total = best["total"]
    return {"stage": name, "total_s": total, "process_s": best["process"],
            "load_s": best["load"], "write_s": best["write"], "node_s": best["shadow"],
            "load_share": best["load"] / total, "write_share": best["write"] / total}


def _head(*columns: str) -> list[str]:
    """A markdown table's header and rule lines."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def tables(doc) -> str:
    lines = _head("stage", "tris", "light", "node s (all cores)", "Embree C-36 s",
                  "node speed-up", "node MAE", "Embree C-36 MAE",
                  "node / Embree MAE, all covered pixels", "node 1 thread s",
                  "threads speed-up", "node s, 36 rays every fragment (speed-up)", "truth")
    for r in doc["versus_embree"]:
        e = (f"{r['embree_c_36_s']:.3f} | {r['speedup_vs_embree_c_36']:.2f}x"
             if "embree_c_36_s" in r else "n/a | n/a")
        em = f"{r['embree_c_36_mae']:.4f}" if "embree_c_36_mae" in r else "n/a"
        ea = (f"{r['embree_c_36_mae_all_covered']:.4f}"
              if "embree_c_36_mae_all_covered" in r else "n/a")
        fs = (f" ({r['speedup_full_fragment_samples']:.2f}x)"
              if "speedup_full_fragment_samples" in r else "")
        lines.append(f"| {r['stage']} | {r['triangles']:,} | {r['light']} | {r['node_s']:.3f} | "
                     f"{e} | {r['mae']:.4f} | {em} | {r['mae_all_covered']:.4f} / {ea} "
                     f"({100 * r['single_surface_share']:.0f} % one surface) | "
                     f"{r['node_1_thread_s']:.3f} | "
                     f"{r['thread_speedup']:.2f}x ({r['threads']}) | "
                     f"{r['node_full_fragment_samples_s']:.3f}{fs} | {r['truth']} |")
    lines += [""] + _head("stage", "receivers (fragments)", "facing away", "certainly lit",
                          "certain umbra", "sampled", "rays a sampled receiver",
                          "1-thread node time ÷ sampled receivers (µs)")
    for r in doc["versus_embree"]:
        c = r["receivers"]
        n, s = max(c["receivers"], 1), max(c["sampled"], 1)
        lines.append(f"| {r['stage']} | {c['receivers']:,} | "
                     + " | ".join(f"{100 * c[k] / n:.0f} %"
                                  for k in ("facing_away", "lit", "umbra", "sampled"))
                     + f" | {c['rays'] / s:.1f} | {1e6 * r['node_1_thread_s'] / s:.2f} |")
    lines += [""] + _head("triangles", "node s", "node / node@10k", "MDI window s",
                          "MDI raster s", "raster Mtris/s", "window + raster Mtris/s")
    for r in doc["sweep"]:
        lines.append(f"| {r['triangles']:,} | {r['node_s']:.3f} | {r['node_ratio_to_10k']:.2f} |"
                     f" {r['fit_s']:.3f} | {r['raster_s']:.3f} | "
                     f"{r['raster_tris_per_s'] / 1e6:.1f} | {r['mdi_tris_per_s'] / 1e6:.1f} |")
    lines += [""] + _head("stage (whole run, shot folder)", "process s", "frame s",
                          "USD read s (share)", "EXR write s (share)", "node s")
    for r in doc["whole_run"]:
        lines.append(f"| {r['stage']} | {r['process_s']:.2f} | "
                     f"{r['total_s']:.2f} | {r['load_s']:.2f} "
                     f"({100 * r['load_share']:.0f} %) | {r['write_s']:.2f} "
                     f"({100 * r['write_share']:.0f} %) | {r['node_s']:.3f} |")
    return "\n".join(lines)


def write_docs(path, doc) -> None:
    text = f"""# Speed

Regenerated by `python benchmarks/speed.py` on {doc['machine']} ({doc['date']}); every figure
was measured in that one run. 960x540, 36 rays per fully covered camera fragment, 32 buckets,
MDI 1024²; timings are the minimum of {doc['repeats']} runs (the node's at 1 and all cores
also of {doc['node_alone_repeats']} more runs of the node alone on the same frame, the two
thread counts alternating: the threads column is theirs). The node runs as shipped: a
fragment of coverage c gets m x m rays, m = ceil(6 sqrt(c)), at least 2 x 2 (samples by
coverage, so a pixel's fragments share about one surface's 36 rays); the next-to-last column
gives its time with all 36 rays for every fragment (`--full-fragment-samples`) and that
speed-up. "Embree C-36" is distributed ray tracing in C with Embree 3 on all cores at 36 rays a
pixel (`benchmarks/peers/embree_drt.c`, its BVH build and primary rays counted, each pixel's
shadow rays one `rtcOccluded1M` stream: 1.2-1.8x faster than a call a ray); the speed-up is
its time over the node's (`--stats` `seconds.shadow`). Errors are MAE against the ground truth
named in the last column, on fully covered interior pixels that the camera sees one surface
through: the peers shoot one primary ray a pixel, while the node shades every fragment of the
camera's deep pixel and blends them by coverage, so where a leaf's edge lies over the ground the
two measure different things (the "all covered pixels" column keeps
those pixels in, and gives the share of pixels with one surface).

The second table says how the node decided each stage's receivers (`--stats` `receivers`, one per
camera fragment): the certain ones (facing away, certainly lit, certain umbra) cost a few
pyramid queries; a sampled one costs its samples (36 for a whole fragment), of which "rays" walk
the MDI (the others
leave below the receiver's horizon or fail the z-test). The node's time follows the sampled
share; Embree's follows the ray count, whatever the geometry decides. `forest_square_2` is the
forest under a 2 x 2 light instead of 8 x 8.

In the last table the shares are of the frame's time (`--stats` `seconds.total`), USD reading
with pxr's import in it; the process's time adds the interpreter's start and the other imports.

`docs/envelope.md` (`python benchmarks/envelope.py`) widens the lights and thins the geometry of
these stages, to show where the node stays 5x Embree and within MAE 0.03.

{tables(doc)}
"""
    with open(path, "w") as f:
        f.write(text)


def main(argv=None) -> int:
    args = bench.parse_args(argv, __doc__.splitlines()[0], "speed.json", "speed.md")
    resolution = (96, 54) if args.quick else (960, 540)
    repeats = 1 if args.quick else 7  # the minimum of 7: this VM has slow spells of seconds
    folder = tempfile.mkdtemp(prefix="mdi_speed_")
    tree = os.path.join(folder, "tree60k.usda")
    stages.tree(tree, leaves=2000 if args.quick else 60_000, angle=3.0)
    shot = stages.production(os.path.join(folder, "production"),
                             triangles=20_000 if args.quick else 1_400_000)
    peer = bench.build_embree_peer(folder)
    doc = {**bench.machine_and_date(),
           "quick": args.quick, "repeats": repeats,
           "node_alone_repeats": node_alone_repeats(repeats),
           "resolution": list(resolution)}
    doc["versus_embree"] = [
        versus_embree("tree_60k_sun3", tree, "sun", resolution, peer, folder, repeats),
        versus_embree("production_square", shot, "square", resolution, peer, folder, repeats)]
    # Beyond the two stages: the acceptance's other hidden-like stages, wide lights on
    # little or instanced geometry (where the node's per-receiver cost meets a cheap BVH).
    forest = (lambda p: stages.forest(p, trees=6, leaves=300)) if args.quick else stages.forest
    narrow = ((lambda p: stages.forest(p, trees=6, leaves=300, light_size=2.0)) if args.quick
              else (lambda p: stages.forest(p, light_size=2.0)))
    wide = [("fence_area", stages.fence, "area"), ("forest_square", forest, "square"),
            ("forest_square_2", narrow, "square")]
    for name, build, light in wide:
        path = build(os.path.join(folder, f"{name}.usda"))
        doc["versus_embree"].append(versus_embree(name, path, light, resolution, peer, folder,
                                                  repeats))
    doc["sweep"] = sweep(args.quick, resolution, repeats)
    example = os.path.join(folder, "poles_and_bush.usda")
    poles_and_bush(example)
    doc["whole_run"] = [whole_run("poles_and_bush", example, resolution, folder, repeats),
                        whole_run("production", shot, resolution, folder, repeats)]
    print(tables(doc))
    bench.save(args, doc, write_docs, "speed.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
