"""Deep EXR throughput of ``mdi_comp.deep``: a 1920x1080 camera deep EXR (~2 samples a pixel) and
a 1024^2 light MDI, written and read back; next to ``oiiotool in.exr -o copy.exr`` on the same
files, and the alternative ``mdi_comp.deep`` measured against: the same channels through the
OpenEXR bindings' per-pixel object arrays, built and consumed in bulk (one (m, n) block per
sample count n whose rows are the pixels' arrays; one ``np.concatenate`` per channel back).

    python benchmarks/bench_deep_io.py [--json benchmarks/results/deep_io.json]

MB/s counts the bytes of the file on disk; samples/s the deep samples (depth pixels for the MDI).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # scenes.py

from mdi_comp import deep  # noqa: E402
from mdi_comp.camera import View  # noqa: E402
from mdi_comp.exr import atomic_path  # noqa: E402
from mdi_comp.fragments import Fragments  # noqa: E402


def synthetic_fragments(width: int, height: int, k: int = 4, seed: int = 0):
    """1 to 3 fragments a pixel (mean 2) on the rays of a 60 degree camera, random normals."""
    rng = np.random.default_rng(seed)
    c2w = np.eye(4)
    c2w[3, :3] = (0.0, 2.0, 10.0)
    half = np.tan(np.radians(30.0))
    aspect = width / height
    view = View(c2w, np.linalg.inv(c2w), False, (-half * aspect, half * aspect, -half, half),
                width, height, 0.1, 1000.0)
    nfrag = rng.integers(1, 4, (height, width)).astype(np.int32)
    depth = np.sort(rng.uniform(1.0, 50.0, (height, width, k)), axis=2).astype(np.float32)
    valid = np.arange(k)[None, None, :] < nfrag[:, :, None]
    share = rng.random((height, width, k)) * valid + 1e-3 * valid
    coverage = (share / share.sum(axis=2, keepdims=True)).astype(np.float32) * valid
    py, px = np.mgrid[0:height, 0:width]
    pos = deep.pixel_points(view, np.repeat(px.ravel(), k), np.repeat(py.ravel(), k),
                            depth.ravel()).reshape(height, width, k, 3)
    normal = rng.normal(size=(height, width, k, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    frags = Fragments(pos.astype(np.float32) * valid[..., None],
                      normal.astype(np.float32) * valid[..., None], depth * valid, coverage,
                      rng.random((height, width, k, 3)).astype(np.float32) * valid[..., None],
                      np.where(valid, 0, -1).astype(np.int32), nfrag)
    return frags, view


def light_mdi(resolution: int):
    """A real MDI: the foliage scene's sun at ``resolution``^2."""
    import scenes

    from mdi_comp.pipeline import RenderOptions, render_scene

    result = render_scene(scenes.foliage(), RenderOptions(resolution=(320, 180),
                                                          mdi_resolution=resolution, samples=1))
    lr = result.lights[0]
    return lr.mdi, lr.model


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def oiiotool_copy(path: str, repeat: int) -> float | None:
    exe = shutil.which("oiiotool") or os.path.join(os.path.dirname(sys.executable), "oiiotool")
    if not os.path.exists(exe):
        return None
    copy = path.replace(".exr", ".copy.exr")
    t, _ = best(lambda: subprocess.run([exe, path, "-o", copy], check=True,
                                       capture_output=True), repeat)
    os.unlink(copy)
    return t


def _pixel_objects(values: np.ndarray, counts: np.ndarray, groups) -> np.ndarray:
    out = np.full(counts.size, None, object)
    for pix, idx in groups:
        out[pix] = np.fromiter(iter(values[idx]), object, count=pix.size)
    return out


def openexr_objects(path: str, channels: dict, counts: np.ndarray, shape) -> tuple[float, float]:
    """(write, read) seconds of ``channels`` ((S,) float32 each) through the OpenEXR bindings'
    object arrays, conversions in bulk."""
    import OpenEXR

    t0 = time.perf_counter()
    starts = np.zeros(counts.size, np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    groups = [(np.flatnonzero(counts == n), None) for n in np.unique(counts) if n > 0]
    groups = [(pix, starts[pix][:, None] + np.arange(counts[pix[0]])) for pix, _ in groups]
    objs = {name: _pixel_objects(v, counts, groups).reshape(shape) for name, v in
            channels.items()}
    header = {"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION}
    OpenEXR.File(header, objs).write(path)
    t_write = time.perf_counter() - t0
    del objs
    t0 = time.perf_counter()
    back = OpenEXR.File(path, separate_channels=True).channels()
    z = back["Z"].pixels.ravel()
    present = np.fromiter((a is not None for a in z), bool, count=z.size)
    flat = {name: np.concatenate(c.pixels.ravel()[present]) for name, c in back.items()}
    t_read = time.perf_counter() - t0
    assert flat["Z"].size == channels["Z"].size
    return t_write, t_read


def rates(nbytes: int, samples: int, seconds: float) -> dict:
    return {"seconds": seconds, "MB_per_s": nbytes / 1e6 / seconds,
            "Msamples_per_s": samples / 1e6 / seconds}


def measure_file(name: str, size: str, channels: int, samples: int, path: str, write, read,
                 repeat: int):
    """Write then read ``path`` (best of ``repeat``), next to ``oiiotool`` copying the same file:
    the row of the table and the object read back."""
    t_write, _ = best(write, repeat)
    nbytes = os.path.getsize(path)
    t_read, back = best(read, repeat)
    out = {"file": name, "size": size, "samples": samples, "channels": channels,
           "bytes": nbytes, "write": rates(nbytes, samples, t_write),
           "read": rates(nbytes, samples, t_read)}
    t_copy = oiiotool_copy(path, repeat)
    if t_copy is not None:
        out["oiiotool_copy"] = rates(nbytes, samples, t_copy)
    return out, back


def bench_camera(folder: str, width: int, height: int, repeat: int) -> dict:
    frags, view = synthetic_fragments(width, height)
    samples = int(frags.nfrag.sum())
    path = os.path.join(folder, "camera_deep.exr")
    out, (back, _) = measure_file(
        "camera deep", f"{width}x{height}", 12, samples, path,
        lambda: deep.write_camera_deep(path, frags, view), lambda: deep.read_camera_deep(path),
        repeat)
    assert np.array_equal(back.nfrag, frags.nfrag)
    nbytes = out["bytes"]
    # The same 12 channels of float samples through the OpenEXR bindings.
    valid = frags.valid
    names = ["R", "G", "B", "A", "Z", "ZBack", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z"]
    sample = np.ascontiguousarray(frags.depth[valid], np.float32)
    channels = {n: sample for n in names}
    t_w, t_r = openexr_objects(os.path.join(folder, "objects.exr"), channels,
                               frags.nfrag.reshape(-1).astype(np.int64), frags.nfrag.shape)
    out["openexr_objects"] = {"write": rates(nbytes, samples, t_w),
                              "read": rates(nbytes, samples, t_r)}
    return out


def bench_mdi(folder: str, resolution: int, repeat: int) -> dict:
    mdi, model = light_mdi(resolution)
    path = os.path.join(folder, "mdi.exr")
    out, (back, _) = measure_file(
        "MDI", f"{resolution}x{resolution}", 3, int(mdi.depth.size), path,
        lambda: deep.write_mdi_exr(path, mdi, model), lambda: deep.read_mdi_exr(path), repeat)
    assert np.array_equal(back.depth, mdi.depth) and np.array_equal(back.mask, mdi.mask)
    return out


def table(results: list[dict]) -> str:
    lines = [f"{'file':<12}{'size':>10}{'samples':>11}{'MB':>8}  {'op':<24}{'s':>8}{'MB/s':>9}"
             f"{'Msamp/s':>9}"]
    for r in results:
        ops = [("write (mdi_comp.deep)", r["write"]), ("read (mdi_comp.deep)", r["read"])]
        if "oiiotool_copy" in r:
            ops.append(("oiiotool in -o copy", r["oiiotool_copy"]))
        if "openexr_objects" in r:
            ops.append(("OpenEXR objects write*", r["openexr_objects"]["write"]))
            ops.append(("OpenEXR objects read*", r["openexr_objects"]["read"]))
        for i, (op, x) in enumerate(ops):
            head = (f"{r['file']:<12}{r['size']:>10}{r['samples']:>11}{r['bytes'] / 1e6:>8.1f}"
                    if i == 0 else " " * 41)
            lines.append(f"{head}  {op:<24}{x['seconds']:>8.2f}{x['MB_per_s']:>9.1f}"
                         f"{x['Msamples_per_s']:>9.2f}")
    if any("openexr_objects" in r for r in results):
        lines.append("* the alternative: OpenEXR bindings, per-pixel object arrays built and "
                     "concatenated in bulk (MB/s against our file's size)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--mdi-resolution", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=2, help="best of N runs")
    ap.add_argument("--json", default=os.path.join(HERE, "results", "deep_io.json"))
    args = ap.parse_args(argv)
    folder = tempfile.mkdtemp(prefix="bench_deep_io.")
    try:
        results = [bench_camera(folder, args.width, args.height, args.repeat),
                   bench_mdi(folder, args.mdi_resolution, args.repeat)]
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(table(results))
    doc = {"cpus": len(os.sched_getaffinity(0)), "results": results}
    with atomic_path(args.json) as tmp, open(tmp, "w") as f:
        json.dump(doc, f, indent=2)
    print(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
