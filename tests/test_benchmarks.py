"""The benchmark command runs (in --quick mode) so that it cannot rot."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def run_script(script: str, tmp_path):
    """Run benchmarks/<script> --quick: (the finished process, the path of its JSON)."""
    import mdi_comp

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(mdi_comp.__file__))}
    r = subprocess.run([sys.executable, os.path.join(root, "benchmarks", script), "--quick",
                        "--json", str(out), "--docs", ""],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    return r, out


def run_quick(script: str, tmp_path):
    """Run benchmarks/<script> --quick; returns (its JSON document, its stdout)."""
    r, out = run_script(script, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(out.read_text()), r.stdout


def test_benchmark_quick_mode_writes_its_table(tmp_path):
    pytest.importorskip("embreex")
    doc, stdout = run_quick("run.py", tmp_path)
    names = [s["stage"] for s in doc["stages"]]
    assert names == ["sun", "sun_x10", "square_4x4", "square_8x8", "four_lights", "louvers_fig1",
                     "closed_room", "dense_tree"]
    for s in doc["stages"]:
        assert s["mdi_bytes"] == s["mdi_formula"]
        # The C Embree peer is there when Embree's headers are installed.
        required = {"nobuckets", "pcf", "pcss", "paper_3_2", "embree_36"}
        assert required <= set(s["peers"]) <= required | {"embree_c_36"}
        assert 0.0 <= s["mae"] < 0.1
    assert len(doc["sweep"]) >= 2 and "| stage |" in stdout


def test_speed_benchmark_quick_mode_writes_its_table(tmp_path):
    """benchmarks/speed.py --quick: every row of the speed table is measured (tiny sizes)."""
    doc, stdout = run_quick("speed.py", tmp_path)
    assert [r["stage"] for r in doc["versus_embree"]] == ["tree_60k_sun3", "production_square",
                                                          "fence_area", "forest_square",
                                                          "forest_square_2"]
    for row in doc["versus_embree"]:
        assert row["node_s"] > 0 and 0.0 <= row["mae"] < 0.2
        c = row["receivers"]
        assert c["receivers"] == c["facing_away"] + c["lit"] + c["umbra"] + c["sampled"] > 0
    assert len(doc["sweep"]) == 2 and doc["sweep"][0]["node_ratio_to_10k"] == 1.0
    for row in doc["whole_run"]:
        assert 0.0 < row["load_share"] < 1.0 and 0.0 < row["write_share"] < 1.0
    assert "| stage |" in stdout


def test_envelope_benchmark_quick_mode_writes_its_table(tmp_path):
    """benchmarks/envelope.py --quick: every family's rows and its envelope line (it needs the C
    Embree peer, whose speed-up is the figure)."""
    r, out = run_script("envelope.py", tmp_path)
    if r.returncode == 1 and "peer did not build" in r.stderr:
        pytest.skip("no Embree headers: the envelope's peer cannot be built")
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(out.read_text())
    families = [row["family"] for row in doc["rows"]]
    rounds = ["production, sphere light", "production, disk light"]
    assert families == (["tree"] * 2 + ["production"] * 2 + rounds + ["forest"] * 2
                        + ["fence"] * 2)
    for row in doc["rows"]:
        assert row["node_s"] > 0 and row["embree_c_36_s"] > 0 and 0.0 <= row["mae"] < 0.2
        assert row["speedup"] == pytest.approx(row["embree_c_36_s"] / row["node_s"])
    # Wider lights subtend wider angles within each family.
    for fam in ("tree", "production", "forest", "fence"):
        angles = [row["angle_deg"] for row in doc["rows"] if row["family"] == fam]
        assert angles == sorted(angles) and angles[0] < angles[-1]
    assert [e["family"] for e in doc["envelope"]] == ["tree", "production", *rounds, "forest",
                                                      "fence"]
    assert "| family |" in r.stdout


def test_variations_benchmark_quick_mode_writes_its_table(tmp_path):
    """benchmarks/variations.py --quick: the first rows of both families and the summary line
    (it needs the C Embree peer, whose speed-up is the figure)."""
    r, out = run_script("variations.py", tmp_path)
    if r.returncode == 1 and "peer did not build" in r.stderr:
        pytest.skip("no Embree headers: the variations' peer cannot be built")
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert [row["family"] for row in doc["rows"]] == ["tree"] * 2 + ["production"] * 2
    assert doc["rows"][0]["light"] == doc["rows"][2]["light"] == "as in docs/speed.md"
    for row in doc["rows"]:
        assert row["node_s"] > 0 and row["embree_c_36_s"] > 0 and 0.0 <= row["mae"] < 0.2
        assert row["speedup"] == pytest.approx(row["embree_c_36_s"] / row["node_s"])
    assert "| family | variation |" in r.stdout and "rows at >= 5x" in r.stdout
