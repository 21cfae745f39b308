"""The MdiShadowAPI schema (usd_schemas/mdiShadow, mdi_comp.schema), ``mdi-comp schema-path``,
``mdi:*`` settings read by the stage reader, and the ``image`` filter (mdi_comp.filter_image)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import OpenImageIO as oiio
import pytest
import usd_builders as ub
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdLux

from mdi_comp import schema
from mdi_comp.cli.schema_cmd import schema_path as schema_path_cmd
from mdi_comp.errors import MdiCompError
from mdi_comp.filter_image import area_matrix, box_resample, image_weights
from mdi_comp.pipeline import (
    DEFAULT_BUCKETS,
    DEFAULT_MDI_RESOLUTION,
    DEFAULT_SAMPLES,
    _setting,
    image_weights_for,
)
from mdi_comp.stage import read_scene

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCE_DIR = os.path.join(REPO, "usd_schemas", "mdiShadow")
SETTINGS = {"enable": False, "resolution": 512, "buckets": 64, "samples": 49, "biasMin": 0.01,
            "biasMax": 0.05, "filter": "corners"}


def _python(code: str, **env) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (cwd: the repo, so a source checkout is importable)."""
    full_env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    full_env.update(env)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=full_env, cwd=REPO,
                          capture_output=True, text=True, timeout=60)


_LAYERS: dict = {}  # keep the layers alive while their specs are used


def _prim_spec(path: str, prim: str = "/MdiShadowAPI") -> Sdf.PrimSpec:
    layer = _LAYERS.setdefault(path, Sdf.Layer.OpenAsAnonymous(path))
    assert layer is not None, path
    return layer.GetPrimAtPath(prim)


# ------------------------------------------------------------------------------------------
# The plugin files


def test_schema_path_holds_the_plugin():
    path = schema.schema_path()
    assert os.path.isabs(path) and os.path.basename(path) == "mdiShadow"
    for name in ("schema.usda", "generatedSchema.usda", "plugInfo.json"):
        assert os.path.isfile(os.path.join(SOURCE_DIR, name)), name
    for name in ("generatedSchema.usda", "plugInfo.json"):
        assert os.path.isfile(os.path.join(path, name))
    installed = os.path.join(os.path.dirname(schema.__file__), "usd_schemas", "mdiShadow")
    assert path == (installed if os.path.isdir(installed) else SOURCE_DIR)


def test_plug_info_declares_a_codeless_single_apply_schema():
    with open(os.path.join(schema.schema_path(), "plugInfo.json")) as fh:
        info = json.load(fh)
    (plugin,) = info["Plugins"]
    assert plugin["Type"] == "resource" and plugin["Name"] == schema.PLUGIN_NAME
    ((type_name, entry),) = plugin["Info"]["Types"].items()
    assert entry["alias"] == {"UsdSchemaBase": schema.SCHEMA_NAME}
    assert type_name != schema.SCHEMA_NAME  # a TfType named as its alias is refused
    assert entry["schemaKind"] == "singleApplyAPI" and entry["bases"] == ["UsdAPISchemaBase"]


def test_schema_source_says_codeless_and_matches_generated_schema():
    glob = _prim_spec(os.path.join(SOURCE_DIR, "schema.usda"), "/GLOBAL")
    assert glob.customData["skipCodeGeneration"] is True
    source = _prim_spec(os.path.join(SOURCE_DIR, "schema.usda"))
    generated = _prim_spec(os.path.join(schema.schema_path(), "generatedSchema.usda"))
    assert source.customData["apiSchemaType"] == "singleApply"
    assert sorted(source.attributes.keys()) == sorted(generated.attributes.keys())
    for attr in generated.attributes:
        twin = source.attributes[attr.name]
        assert (attr.typeName, attr.default) == (twin.typeName, twin.default), attr.name
        assert list(attr.allowedTokens or []) == list(twin.allowedTokens or []), attr.name


def test_generated_schema_matches_the_python_table():
    generated = _prim_spec(os.path.join(schema.schema_path(), "generatedSchema.usda"))
    assert sorted(generated.attributes.keys()) == sorted(f"mdi:{k}" for k in schema.ATTRIBUTES)
    for name, (type_name, fallback) in schema.ATTRIBUTES.items():
        attr = generated.attributes[f"mdi:{name}"]
        assert str(attr.typeName) == type_name
        assert attr.default == fallback, name
    tokens = generated.attributes["mdi:filter"].allowedTokens
    assert tuple(tokens) == schema.FILTERS
    # the fallbacks are the renderer's defaults, so applying the schema changes nothing
    assert schema.ATTRIBUTES["resolution"][1] == DEFAULT_MDI_RESOLUTION
    assert schema.ATTRIBUTES["buckets"][1] == DEFAULT_BUCKETS
    assert schema.ATTRIBUTES["samples"][1] == DEFAULT_SAMPLES


def test_registered_in_this_process():
    assert schema.register() is True and schema.register() is True  # idempotent
    assert schema.is_known()
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(schema.SCHEMA_NAME)
    assert sorted(definition.GetPropertyNames()) == sorted(f"mdi:{k}" for k in schema.ATTRIBUTES)


def test_cli_schema_path_prints_the_folder():
    result = CliRunner().invoke(schema_path_cmd, [])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == schema.schema_path()
    assert schema_path_cmd.name == "schema-path"


# ------------------------------------------------------------------------------------------
# Applying the schema, reading the settings


def test_apply_and_read_settings(tmp_path):
    stage = ub.new_stage()
    light = ub.add_sphere_light(stage, "/World/lamp")
    assert light.GetPrim().ApplyAPI("MdiShadowAPI") is True
    assert light.GetPrim().HasAPI("MdiShadowAPI")
    bare = ub.add_rect_light(stage, "/World/bare")
    ub.apply_mdi_shadow(bare)  # applied, nothing authored: the renderer's defaults decide
    ub.apply_mdi_shadow(light, **SETTINGS)
    scene = read_scene(ub.save(stage, tmp_path / "s.usda"))
    lights = {x.name: x for x in scene.lights}
    assert lights["bare"].settings == {}
    got = lights["lamp"].settings
    assert got.keys() == SETTINGS.keys()
    assert got["biasMin"] == pytest.approx(0.01) and got["biasMax"] == pytest.approx(0.05)
    assert {k: got[k] for k in ("enable", "resolution", "buckets", "samples", "filter")} == {
        k: SETTINGS[k] for k in ("enable", "resolution", "buckets", "samples", "filter")}
    assert type(got["samples"]) is int and type(got["enable"]) is bool
    assert scene.warnings == []


def test_settings_feed_the_renderer_precedence(tmp_path):
    stage = ub.new_stage()
    ub.apply_mdi_shadow(ub.add_disk_light(stage, "/World/disk"), samples=64, enable=False)
    light = read_scene(ub.save(stage, tmp_path / "s.usda")).lights[0]
    assert _setting(None, light, "samples", DEFAULT_SAMPLES) == 64
    assert _setting(16, light, "samples", DEFAULT_SAMPLES) == 16
    assert _setting(None, light, "buckets", DEFAULT_BUCKETS) == 32


def test_filter_image_is_an_absolute_path_from_its_layer(tmp_path):
    (tmp_path / "lights").mkdir()
    _write_image(tmp_path / "lights" / "shape.png", np.ones((4, 4, 1), np.float32))
    sub = ub.new_stage()
    lamp = UsdLux.RectLight.Define(sub, "/World/lamp")
    ub.apply_mdi_shadow(lamp, filter="image", filterImage="./shape.png")
    UsdLux.RectLight.Define(sub, "/World/missing").GetPrim().CreateAttribute(
        "mdi:filterImage", Sdf.ValueTypeNames.Asset, custom=True).Set(Sdf.AssetPath("gone.exr"))
    ub.save(sub, tmp_path / "lights" / "lights.usda")
    root = ub.new_stage()
    root.GetRootLayer().subLayerPaths.append("./lights/lights.usda")
    scene = read_scene(ub.save(root, tmp_path / "shot.usda"))
    lights = {x.name: x for x in scene.lights}
    assert lights["lamp"].settings["filterImage"] == str(tmp_path / "lights" / "shape.png")
    # unresolvable: still absolute, anchored to the layer that authored it
    assert lights["missing"].settings["filterImage"] == str(tmp_path / "lights" / "gone.exr")
    weights = image_weights_for(lights["lamp"], 36)
    assert weights.shape == (6, 6) and weights.dtype == np.float32


def test_animated_settings_follow_the_time(tmp_path):
    stage = ub.new_stage()
    light = ub.add_distant_light(stage, "/World/sun")
    ub.apply_mdi_shadow(light)
    attr = light.GetPrim().GetAttribute("mdi:samples")
    attr.Set(16, 1.0)
    attr.Set(64, 10.0)
    path = ub.save(stage, tmp_path / "s.usda")
    assert read_scene(path, time=1).lights[0].settings["samples"] == 16
    assert read_scene(path, time=10).lights[0].settings["samples"] == 64
    assert read_scene(path, time=5).lights[0].settings["samples"] == 16  # ints are held


_APPLY_WITHOUT_MDI_COMP = """
    import sys
    from pxr import Sdf, Usd, UsdLux
    stage = Usd.Stage.CreateNew(sys.argv[1] if len(sys.argv) > 1 else {path!r})
    light = UsdLux.SphereLight.Define(stage, "/World/lamp")
    prim = light.GetPrim()
    try:
        applied = prim.ApplyAPI("MdiShadowAPI")
    except Exception:  # USD raises when it does not know the schema
        applied = False
    print("applied", applied)
    if applied:
        prim.GetAttribute("mdi:samples").Set(64)
        prim.GetAttribute("mdi:buckets").Set(64)
        prim.GetAttribute("mdi:filter").Set("box")
        prim.GetAttribute("mdi:biasMax").Set(0.25)
        names = sorted(a.GetName() for a in prim.GetAttributes() if a.GetName().startswith("mdi:"))
        print("attributes", ",".join(names))
    stage.Save()
    assert "mdi_comp" not in sys.modules
"""


def test_other_usd_process_knows_the_schema_through_plugin_path(tmp_path):
    path = str(tmp_path / "other.usda")
    plugin_dir = CliRunner().invoke(schema_path_cmd, []).output.strip()
    done = _python(_APPLY_WITHOUT_MDI_COMP.format(path=path), PXR_PLUGINPATH_NAME=plugin_dir)
    assert done.returncode == 0, done.stderr
    assert "applied True" in done.stdout
    assert "attributes " + ",".join(sorted(f"mdi:{k}" for k in schema.ATTRIBUTES)) in done.stdout
    with open(path) as fh:
        assert 'apiSchemas = ["MdiShadowAPI"]' in fh.read()
    settings = read_scene(path).lights[0].settings
    assert settings == {"samples": 64, "buckets": 64, "filter": "box", "biasMax": 0.25}


def test_without_the_plugin_apply_fails_but_custom_attributes_still_read(tmp_path):
    done = _python(_APPLY_WITHOUT_MDI_COMP.format(path=str(tmp_path / "x.usda")))
    assert "applied False" in done.stdout  # the plugin is what makes ApplyAPI work
    stage = ub.new_stage()
    ub.add_sphere_light(stage, "/World/lamp", settings={"samples": 64, "filter": "box"})
    settings = read_scene(ub.save(stage, tmp_path / "custom.usda")).lights[0].settings
    assert settings == {"samples": 64, "filter": "box"}


def test_stage_module_registers_before_any_stage(tmp_path):
    done = _python("""
        import sys
        import mdi_comp
        assert "pxr" not in sys.modules, "import mdi_comp must do no work"
        import mdi_comp.stage
        from pxr import Usd, UsdLux
        stage = Usd.Stage.CreateInMemory()
        print(UsdLux.RectLight.Define(stage, "/l").GetPrim().ApplyAPI("MdiShadowAPI"))
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


def test_apply_helper_refuses_when_unknown(monkeypatch):
    stage = ub.new_stage()
    light = ub.add_rect_light(stage, "/World/r")
    assert schema.apply(light.GetPrim()) is True
    monkeypatch.setattr(schema, "is_known", lambda: False)
    with pytest.raises(MdiCompError, match="does not know MdiShadowAPI"):
        schema.apply(light.GetPrim())


# ------------------------------------------------------------------------------------------
# The image filter


def _write_image(path, pixels: np.ndarray) -> str:
    pixels = np.asarray(pixels, np.float32)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    out.open(str(path), oiio.ImageSpec(w, h, c, "float"))
    out.write_image(pixels)
    out.close()
    return str(path)


def test_area_matrix_rows_sum_to_one():
    for size, n in ((7, 3), (3, 7), (8, 4), (1, 5)):
        m = area_matrix(size, n)
        assert m.shape == (n, size) and (m >= 0).all()
        np.testing.assert_allclose(m.sum(axis=1), 1.0)
        np.testing.assert_allclose(m.sum(axis=0), n / size)  # every source cell counted fully


def test_box_resample_is_an_area_average():
    image = np.arange(12.0).reshape(3, 4)
    # cell (0, 0) covers rows [0, 1.5) and columns [0, 2)
    expected00 = (0 + 1 + 0.5 * (4 + 5)) / 3.0
    out = box_resample(image, 2)
    assert out[0, 0] == pytest.approx(expected00)
    fine = np.repeat(np.repeat(image, 2, axis=0), 2, axis=1)  # 6x8, same picture
    np.testing.assert_allclose(box_resample(fine, 2), out)
    np.testing.assert_allclose(box_resample(image, 12).mean(), image.mean())


def test_image_weights_first_channel_top_row_first(tmp_path):
    pixels = np.zeros((4, 6), np.float32)
    pixels[0] = 1.0  # bright top row
    pixels[:, 5] = 3.0
    path = _write_image(tmp_path / "w.exr", pixels)
    weights = image_weights(path, 2)
    assert weights.shape == (2, 2) and weights.dtype == np.float32
    np.testing.assert_allclose(weights, box_resample(pixels.astype(float), 2), rtol=1e-6)
    assert weights[0, 0] > weights[1, 0]  # row 0 is the top of the image


def test_image_weights_luminance_and_negatives(tmp_path):
    rgb = np.zeros((2, 2, 4), np.float32)
    rgb[..., 0], rgb[..., 3] = 1.0, 1.0  # red, alpha 1
    rgb[1, 1] = (-5.0, -5.0, -5.0, 1.0)
    weights = image_weights(_write_image(tmp_path / "rgb.exr", rgb), 2)
    np.testing.assert_allclose(weights, [[0.2126, 0.2126], [0.2126, 0.0]], rtol=1e-5)
    png = np.zeros((8, 8, 1), np.float32)
    png[2:6, 2:6] = 1.0
    weights = image_weights(_write_image(tmp_path / "disk.png", png), 4)
    np.testing.assert_allclose(weights, [[0, 0, 0, 0], [0, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]],
                               atol=1e-6)


def test_image_weights_errors_name_the_file(tmp_path):
    with pytest.raises(MdiCompError, match="nope.exr: no such file"):
        image_weights(tmp_path / "nope.exr", 4)
    bad = tmp_path / "bad.png"
    bad.write_text("not a png")
    with pytest.raises(MdiCompError, match="bad.png: cannot read it"):
        image_weights(bad, 4)
    dark = _write_image(tmp_path / "dark.exr", -np.ones((3, 3)))
    with pytest.raises(MdiCompError, match="dark.exr: all weights are zero"):
        image_weights(dark, 4)
