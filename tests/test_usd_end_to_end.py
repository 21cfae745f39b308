"""Stages as studios write them, through the CLI, against ground truth.

A stage mixing gprims, an invisible mesh, a guide mesh, instanced references and a light with
shadows disabled; every UsdLux light kind; and the schema applied by another USD process that
found it only through PXR_PLUGINPATH_NAME. Tolerances as in the core tests: interior MAE <= 0.03,
leaks and acne <= 0.2 %.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
import usd_builders as ub
from pxr import Gf, UsdGeom

from mdi_comp.camera import make_view
from mdi_comp.cli.main import main
from mdi_comp.exr import read_flat
from mdi_comp.metrics import compare, interior_pixels
from mdi_comp.stage import read_scene

RES = (128, 80)


def mixed_stage(path):
    st = ub.new_stage()
    ub.add_ground(st, "/World/ground", size=30.0)
    sphere = UsdGeom.Sphere.Define(st, "/World/ball")
    sphere.CreateRadiusAttr(1.5)
    sphere.AddTranslateOp().Set(Gf.Vec3d(-3.0, 3.0, 0.0))
    cube = UsdGeom.Cube.Define(st, "/World/crate")
    cube.CreateSizeAttr(2.0)
    cube.AddTranslateOp().Set(Gf.Vec3d(2.5, 2.0, 1.0))
    cyl = UsdGeom.Cylinder.Define(st, "/World/post")
    cyl.CreateRadiusAttr(0.4)
    cyl.CreateHeightAttr(5.0)
    cyl.CreateAxisAttr("Y")
    cyl.AddTranslateOp().Set(Gf.Vec3d(0.0, 2.5, -3.0))
    # Casts nothing: invisible, and guide purpose.
    hidden = ub.add_box(st, "/World/hidden", center=(0.0, 6.0, 2.0), size=3.0)
    UsdGeom.Imageable(hidden).MakeInvisible()
    guide = ub.add_box(st, "/World/guide", center=(-1.0, 5.0, 3.0), size=3.0)
    UsdGeom.Imageable(guide).CreatePurposeAttr("guide")
    # Instanced references of a prop layer.
    prop = ub.new_stage()
    ub.add_box(prop, "/prop/geo", center=(0.0, 0.5, 0.0), size=1.0)
    prop.SetDefaultPrim(prop.GetPrimAtPath("/prop"))
    ub.save(prop, os.path.join(os.path.dirname(path), "prop.usda"))
    for i, x in enumerate((-6.0, -4.5, 5.0)):
        p = st.DefinePrim(f"/World/props/p{i}")
        p.GetReferences().AddReference("./prop.usda")
        p.SetInstanceable(True)
        UsdGeom.Xformable(p).AddTranslateOp().Set(Gf.Vec3d(x, 0.0, 4.0))
    ub.add_distant_light(st, "/World/sun", (0.5, 1.0, 0.3), angle=2.0)
    ub.add_rect_light(st, "/World/fill", center=(0.0, 9.0, 0.0), width=2.0, height=2.0,
                      shadow_enable=False)
    ub.add_camera(st, "/World/cam", (0.0, 16.0, 16.0), (0.0, 0.0, 0.0), focal=30.0)
    return ub.save(st, path)


def truth_figures(stage_path, aov, light_name, samples_ok=True):
    gt = pytest.importorskip("mdi_comp.groundtruth")
    scene = read_scene(str(stage_path))
    view = make_view(scene.camera, *RES)
    light = next(lt for lt in scene.lights if lt.name == light_name)
    truth = gt.trace_shadow(scene, view, light, spp=256, subpixel=2)
    channels, _ = read_flat(str(aov))
    mask = interior_pixels(channels["A"], truth["interior"])
    return compare(channels[f"shadow.{light_name}"], truth["shadow"], mask), truth


def test_mixed_stage_matches_truth_and_skips_the_shadowless_light(tmp_path):
    pytest.importorskip("embreex")
    stage = mixed_stage(str(tmp_path / "mixed.usda"))
    out = tmp_path / "mixed.exr"
    assert main([stage, "-o", str(out), "--resolution", f"{RES[0]}x{RES[1]}"]) == 0
    channels, _ = read_flat(str(out))
    assert set(channels) == {"A", "shadow.sun"}  # no channel for the shadowless fill light
    figures, truth = truth_figures(stage, out, "sun")
    assert (truth["shadow"] > 0.5).mean() > 0.01  # real shadow in view
    assert figures["mae"] <= 0.03 and figures["leak_rate"] <= 0.002
    assert figures["acne_rate"] <= 0.002, figures
    # Named explicitly, the shadowless light gets its channel.
    out2 = tmp_path / "named.exr"
    assert main([stage, "-o", str(out2), "--resolution", "32x20", "--light", "fill",
                 "--light", "sun", "--samples", "4"]) == 0
    assert set(read_flat(str(out2))[0]) == {"A", "shadow.sun", "shadow.fill"}


@pytest.mark.parametrize("kind", ["rect", "disk", "sphere", "distant"])
def test_each_light_kind_matches_truth(tmp_path, kind):
    pytest.importorskip("embreex")
    st = ub.new_stage()
    ub.add_ground(st, "/World/ground", size=30.0)
    ub.add_box(st, "/World/box", center=(0.0, 2.0, 0.0), size=2.0)
    ub.add_box(st, "/World/box2", center=(3.0, 1.0, -2.0), size=1.0)
    if kind == "rect":
        ub.add_rect_light(st, "/World/key", center=(1.0, 8.0, 1.0), width=2.0, height=1.0)
    elif kind == "disk":
        ub.add_disk_light(st, "/World/key", center=(1.0, 8.0, 1.0), radius=1.0)
    elif kind == "sphere":
        ub.add_sphere_light(st, "/World/key", center=(2.0, 8.0, 2.0), radius=0.8)
    else:
        ub.add_distant_light(st, "/World/key", (0.4, 1.0, 0.6), angle=4.0)
    ub.add_camera(st, "/World/cam", (-4.0, 14.0, 12.0), (0.0, 0.0, 0.0), focal=30.0)
    stage = ub.save(st, tmp_path / f"{kind}.usda")
    out = tmp_path / f"{kind}.exr"
    assert main([stage, "-o", str(out), "--resolution", f"{RES[0]}x{RES[1]}"]) == 0
    figures, truth = truth_figures(stage, out, "key")
    assert (truth["shadow"] > 0.5).mean() > 0.01
    assert figures["mae"] <= 0.03, figures
    assert figures["leak_rate"] <= 0.002 and figures["acne_rate"] <= 0.002, figures


def test_schema_from_another_process_drives_stats(tmp_path):
    """Another USD process finds the schema only through PXR_PLUGINPATH_NAME, applies it and
    sets mdi:samples, mdi:buckets, mdi:resolution; --stats reports what was used."""
    stage = ub.plane_box_distant(tmp_path / "s.usda", resolution=(32, 24))
    r = subprocess.run([sys.executable, "-m", "mdi_comp", "schema-path"], capture_output=True,
                       text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": _package_root()})
    plugin = r.stdout.strip()
    assert r.returncode == 0 and os.path.isfile(os.path.join(plugin, "plugInfo.json"))
    code = textwrap.dedent(f"""
        import sys
        from pxr import Usd
        assert 'mdi_comp' not in sys.modules
        stage = Usd.Stage.Open({stage!r})
        sun = stage.GetPrimAtPath('/World/sun')
        assert sun.ApplyAPI('MdiShadowAPI'), 'schema not found'
        assert sun.HasAPI('MdiShadowAPI')
        sun.GetAttribute('mdi:samples').Set(16)
        sun.GetAttribute('mdi:buckets').Set(64)
        sun.GetAttribute('mdi:resolution').Set(256)
        stage.GetRootLayer().Save()
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["PXR_PLUGINPATH_NAME"] = plugin
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path)
    stats = tmp_path / "stats.json"
    assert main([stage, "-o", str(tmp_path / "o.exr"), "--stats", str(stats)]) == 0
    light = json.loads(stats.read_text())["frames"][0]["lights"][0]
    assert (light["samples"], light["buckets"], light["resolution"]) == (16, 64, 256)
    # A flag beats the attribute.
    assert main([stage, "-o", str(tmp_path / "o.exr"), "--stats", str(stats),
                 "--samples", "9"]) == 0
    assert json.loads(stats.read_text())["frames"][0]["lights"][0]["samples"] == 9


def _package_root():
    import mdi_comp

    return os.path.dirname(os.path.dirname(mdi_comp.__file__))
