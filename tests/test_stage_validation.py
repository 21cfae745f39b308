"""Bad values in a stage: one MdiCompError line naming the file, the prim and the attribute,
raised while the stage is read (mdi_comp.stage); broken meshes are skipped with one warning."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import usd_builders as ub

from mdi_comp.errors import MdiCompError
from mdi_comp.stage import read_scene

CAMERA = """    def Camera "camera"
    {
        float2 clippingRange = (1, 1000)
        float focalLength = 35
        float horizontalAperture = 36
        float verticalAperture = 20.25
        double3 xformOp:translate = (0, 5, 40)
        uniform token[] xformOpOrder = ["xformOp:translate"]
    }
"""
RECT = """    def RectLight "square"
    {
        float inputs:height = 4
        float inputs:width = 4
        float xformOp:rotateX = -90
        double3 xformOp:translate = (0, 30, 0)
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:rotateX"]
    }
"""
SUN = """    def DistantLight "sun"
    {
        float inputs:angle = 0.53
        float xformOp:rotateX = -60
        uniform token[] xformOpOrder = ["xformOp:rotateX"]
    }
"""
SPHERE = """    def SphereLight "bulb"
    {
        float inputs:radius = 0.5
        double3 xformOp:translate = (0, 20, 0)
        uniform token[] xformOpOrder = ["xformOp:translate"]
    }
"""
DISK = """    def DiskLight "disk"
    {
        float inputs:radius = 0.5
        float xformOp:rotateX = -90
        double3 xformOp:translate = (0, 20, 0)
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:rotateX"]
    }
"""
POLE = """    def Mesh "pole"
    {
        int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]
        int[] faceVertexIndices = [0, 1, 3, 2, 4, 6, 7, 5, 0, 4, 5, 1,
                                   2, 3, 7, 6, 0, 2, 6, 4, 1, 5, 7, 3]
        POINTS
        uniform token subdivisionScheme = "none"
    }
"""
POINTS = """point3f[] points = [(-1, 0, -1), (-1, 0, 1), (-1, 10, -1), (-1, 10, 1),
                            (1, 0, -1), (1, 0, 1), (1, 10, -1), (1, 10, 1)]"""
POLE = POLE.replace("POINTS", POINTS)
GROUND = """    def Mesh "ground"
    {
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 3, 2, 1]
        point3f[] points = [(-20, 0, -20), (20, 0, -20), (20, 0, 20), (-20, 0, 20)]
        uniform token subdivisionScheme = "none"
    }
"""
SETTINGS = """    def RenderSettings "rs"
    {
        uniform int2 resolution = (64, 36)
    }
"""
HEADER = """#usda 1.0
(
    defaultPrim = "World"
    upAxis = "Y"
    renderSettingsPrimPath = "/World/rs"
    startTimeCode = 1
    endTimeCode = 3
)

"""
PARTS = {"camera": CAMERA, "square": RECT, "sun": SUN, "bulb": SPHERE, "disk": DISK,
         "pole": POLE, "ground": GROUND, "rs": SETTINGS}


def _stage_text(edits=()) -> str:
    """The base stage with ``(prim, old, new)`` text edits made in that prim's block."""
    parts = dict(PARTS)
    for prim, old, new in edits:
        assert old in parts[prim], (prim, old)
        parts[prim] = parts[prim].replace(old, new, 1)
    return HEADER + 'def Xform "World"\n{\n' + "".join(parts.values()) + "}\n"


def _write(tmp_path, edits=()) -> str:
    return ub.write_usda(tmp_path / "shot.usda", _stage_text(edits))


def _add(prim: str, line: str):
    """An edit that adds ``line`` at the top of ``prim``'s block."""
    return (prim, "    {\n", "    {\n        " + line + "\n")


def _set(prim: str, attr_line: str, new_line: str):
    return (prim, attr_line, new_line)


def _assert_one_line(exc: MdiCompError, path: str, *names: str) -> None:
    message = str(exc)
    assert type(exc) is MdiCompError
    assert "\n" not in message
    assert message.startswith(f"{path}: "), message
    for name in names:
        assert name in message, (name, message)


def test_the_base_stage_reads(tmp_path):
    scene = read_scene(_write(tmp_path))
    assert scene.camera is not None and scene.camera.focal_length == 35.0
    assert [x.name for x in scene.lights] == ["square", "sun", "bulb", "disk"]
    assert scene.resolution == (64, 36)
    assert scene.warnings == []


# (id, edits, prim, attribute, part of the reason)
CAMERA_CASES = [
    ("focal_zero", [_set("camera", "focalLength = 35", "focalLength = 0")], "focalLength", "> 0"),
    ("focal_negative", [_set("camera", "focalLength = 35", "focalLength = -35")], "focalLength",
     "> 0"),
    ("focal_nan", [_set("camera", "focalLength = 35", "focalLength = nan")], "focalLength",
     "finite"),
    ("focal_inf", [_set("camera", "focalLength = 35", "focalLength = inf")], "focalLength",
     "finite"),
    ("focal_string", [_set("camera", "float focalLength = 35", 'string focalLength = "abc"')],
     "focalLength", "authored as string"),
    ("vertical_aperture_zero", [_set("camera", "verticalAperture = 20.25",
                                     "verticalAperture = 0")], "verticalAperture", "> 0"),
    ("horizontal_aperture_nan", [_set("camera", "horizontalAperture = 36",
                                      "horizontalAperture = nan")], "horizontalAperture",
     "finite"),
    ("aperture_offset_nan", [_add("camera", "float horizontalApertureOffset = nan")],
     "horizontalApertureOffset", "finite"),
    ("clipping_zero", [_set("camera", "(1, 1000)", "(0, 0)")], "clippingRange", "0 < near < far"),
    ("clipping_reversed", [_set("camera", "(1, 1000)", "(1000, 1)")], "clippingRange",
     "0 < near < far"),
    ("clipping_nan", [_set("camera", "(1, 1000)", "(nan, 1000)")], "clippingRange", "finite"),
    ("clipping_float", [_set("camera", "float2 clippingRange = (1, 1000)",
                             "float clippingRange = 5")], "clippingRange", "float"),
    ("projection_fisheye", [_add("camera", 'token projection = "fisheye"')], "projection",
     "perspective or orthographic"),
    ("transform_nan", [_set("camera", "(0, 5, 40)", "(nan, 5, 40)")], "transform", "NaN"),
    ("transform_inf", [_set("camera", "(0, 5, 40)", "(inf, 5, 40)")], "transform", "infinite"),
    ("transform_zero_matrix", [_add("camera", "matrix4d xformOp:transform = ((0, 0, 0, 0), "
                                    "(0, 0, 0, 0), (0, 0, 0, 0), (0, 5, 40, 1))"),
                               _set("camera", '["xformOp:translate"]', '["xformOp:transform"]')],
     "transform", "singular"),
    ("transform_zero_row", [_add("camera", "matrix4d xformOp:transform = ((1, 0, 0, 0), "
                                 "(0, 1, 0, 0), (0, 0, 0, 0), (0, 5, 40, 1))"),
                            _set("camera", '["xformOp:translate"]', '["xformOp:transform"]')],
     "transform", "singular"),
]


@pytest.mark.parametrize("edits, attribute, reason",
                         [c[1:] for c in CAMERA_CASES], ids=[c[0] for c in CAMERA_CASES])
def test_bad_camera_is_one_line_naming_prim_and_attribute(tmp_path, edits, attribute, reason):
    path = _write(tmp_path, edits)
    with pytest.raises(MdiCompError) as info:
        read_scene(path)
    _assert_one_line(info.value, path, "/World/camera", attribute, reason)


LIGHT_CASES = [
    ("angle_string", [_set("sun", "float inputs:angle = 0.53", 'string inputs:angle = "wide"')],
     "/World/sun", "inputs:angle", "authored as string"),
    ("angle_nan", [_set("sun", "angle = 0.53", "angle = nan")], "/World/sun", "inputs:angle",
     "finite"),
    ("angle_negative", [_set("sun", "angle = 0.53", "angle = -1")], "/World/sun",
     "inputs:angle", ">= 0"),
    ("width_string", [_set("square", "float inputs:width = 4", 'string inputs:width = "x"')],
     "/World/square", "inputs:width", "authored as string"),
    ("height_string", [_set("square", "float inputs:height = 4", 'string inputs:height = "x"')],
     "/World/square", "inputs:height", "authored as string"),
    ("width_nan", [_set("square", "width = 4", "width = nan")], "/World/square", "inputs:width",
     "finite"),
    ("height_inf", [_set("square", "height = 4", "height = inf")], "/World/square",
     "inputs:height", "finite"),
    ("width_negative", [_set("square", "width = 4", "width = -4")], "/World/square",
     "inputs:width", ">= 0"),
    ("sphere_radius_int_array", [_set("bulb", "float inputs:radius = 0.5",
                                      "int[] inputs:radius = [1, 2]")],
     "/World/bulb", "inputs:radius", "authored as int[]"),
    ("sphere_radius_nan", [_set("bulb", "radius = 0.5", "radius = nan")], "/World/bulb",
     "inputs:radius", "finite"),
    ("disk_radius_inf", [_set("disk", "radius = 0.5", "radius = inf")], "/World/disk",
     "inputs:radius", "finite"),
    ("disk_radius_negative", [_set("disk", "radius = 0.5", "radius = -2")], "/World/disk",
     "inputs:radius", ">= 0"),
    ("translate_nan", [_set("square", "(0, 30, 0)", "(nan, 30, 0)")], "/World/square",
     "transform", "NaN"),
    ("translate_inf", [_set("bulb", "(0, 20, 0)", "(inf, 20, 0)")], "/World/bulb", "transform",
     "infinite"),
    ("scale_zero", [_add("square", "double3 xformOp:scale = (0, 0, 0)"),
                    _set("square", '"xformOp:rotateX"]', '"xformOp:rotateX", "xformOp:scale"]')],
     "/World/square", "transform", "singular"),
    ("shadow_enable_string", [_add("sun", 'string inputs:shadow:enable = "no"')], "/World/sun",
     "inputs:shadow:enable", "expected a bool"),
    ("treat_as_point_string", [_add("bulb", 'string treatAsPoint = "yes"')], "/World/bulb",
     "treatAsPoint", "expected a bool"),
]


@pytest.mark.parametrize("edits, prim, attribute, reason",
                         [c[1:] for c in LIGHT_CASES], ids=[c[0] for c in LIGHT_CASES])
def test_bad_light_is_one_line_naming_prim_and_attribute(tmp_path, edits, prim, attribute,
                                                         reason):
    path = _write(tmp_path, edits)
    with pytest.raises(MdiCompError) as info:
        read_scene(path)
    _assert_one_line(info.value, path, prim, attribute, reason)


SCHEMA_CASES = [
    ("samples_string", 'string mdi:samples = "many"', "mdi:samples", "integer"),
    ("samples_array", "int[] mdi:samples = [4, 9]", "mdi:samples", "integer"),
    ("samples_double_nan", "double mdi:samples = nan", "mdi:samples", "integer"),
    ("samples_fractional", "float mdi:samples = 4.5", "mdi:samples", "integer"),
    ("samples_not_square", "int mdi:samples = 5", "mdi:samples", "square"),
    ("samples_too_many", "int mdi:samples = 16384", "mdi:samples", "4096"),
    ("resolution_small", "int mdi:resolution = 4", "mdi:resolution", "[8, 65536]"),
    ("resolution_string", 'string mdi:resolution = "64"', "mdi:resolution", "integer"),
    ("buckets_16", "int mdi:buckets = 16", "mdi:buckets", "32 or 64"),
    ("bias_min_string", 'string mdi:biasMin = "x"', "mdi:biasMin", "authored as string"),
    ("bias_min_array", "float[] mdi:biasMin = [1, 2]", "mdi:biasMin", "authored as float[]"),
    ("bias_min_negative", "float mdi:biasMin = -1", "mdi:biasMin", ">= 0"),
    ("bias_max_inf", "float mdi:biasMax = inf", "mdi:biasMax", "finite"),
    ("bias_reversed", "float mdi:biasMin = 2\n        float mdi:biasMax = 1", "mdi:biasMin",
     "mdi:biasMax"),
    ("enable_string", 'string mdi:enable = "no"', "mdi:enable", "expected a bool"),
    ("enable_int", "int mdi:enable = 0", "mdi:enable", "expected a bool"),
    ("filter_unknown", 'token mdi:filter = "gaussian"', "mdi:filter", "disk, box"),
    ("filter_image_string", 'string mdi:filterImage = "w.exr"', "mdi:filterImage", "asset"),
]


@pytest.mark.parametrize("line, attribute, reason",
                         [c[1:] for c in SCHEMA_CASES], ids=[c[0] for c in SCHEMA_CASES])
def test_bad_schema_value_is_one_line_naming_prim_and_attribute(tmp_path, line, attribute,
                                                                reason):
    path = _write(tmp_path, [_add("square", line)])
    with pytest.raises(MdiCompError) as info:
        read_scene(path)
    _assert_one_line(info.value, path, "/World/square", attribute, reason)
    assert "--samples" not in str(info.value) and "--mdi-resolution" not in str(info.value)


def test_schema_values_of_a_light_left_out_are_not_checked(tmp_path):
    path = _write(tmp_path, [_add("square", 'string mdi:samples = "many"')])
    assert [x.name for x in read_scene(path, lights=["sun"]).lights] == ["sun"]


@pytest.mark.parametrize("line, key, value", [
    ("float mdi:buckets = 32", "buckets", 32),  # an integral float: a spare parameter from a DCC
    ("double mdi:samples = 16", "samples", 16),
    ("int mdi:resolution = 64", "resolution", 64),
    ('token mdi:filter = ""', "filter", None),  # an empty token is unset
])
def test_integral_and_empty_schema_values_are_read(tmp_path, line, key, value):
    light = read_scene(_write(tmp_path, [_add("square", line)])).lights[0]
    assert light.settings.get(key) == value
    assert type(light.settings.get(key)) is type(value)


def test_unknown_mdi_attribute_is_one_warning(tmp_path):
    scene = read_scene(_write(tmp_path, [_add("square", "int mdi:sample = 16")]))
    assert [w for w in scene.warnings if "mdi:sample " in w] == [
        w for w in scene.warnings if "/World/square" in w]
    assert len(scene.warnings) == 1 and "not an MdiShadowAPI attribute" in scene.warnings[0]


@pytest.mark.parametrize("edits, check", [
    ([_set("sun", "angle = 0.53", "angle = 0")], lambda s: s.lights[1].angle == 0.0),
    ([_set("square", "width = 4", "width = 0"), _set("square", "height = 4", "height = 0")],
     lambda s: (s.lights[0].width, s.lights[0].height) == (0.0, 0.0)),
    ([_set("bulb", "radius = 0.5", "radius = 0")], lambda s: s.lights[2].radius == 0.0),
    ([_set("disk", "radius = 0.5", "radius = 0")], lambda s: s.lights[3].radius == 0.0),
], ids=["sun_angle", "rect_size", "sphere_radius", "disk_radius"])
def test_zero_size_lights_are_hard_shadow_lights(tmp_path, edits, check):
    scene = read_scene(_write(tmp_path, edits))
    assert check(scene) and scene.warnings == []


RENDER_SETTINGS_CASES = [
    ("string", 'string resolution = "64x36"', "authored as string"),
    ("fractional", "uniform float2 resolution = (64.5, 36.2)", "two integers"),
    ("zero", "uniform int2 resolution = (0, 0)", "at least 1x1"),
    ("negative", "uniform int2 resolution = (-64, 36)", "at least 1x1"),
]


@pytest.mark.parametrize("line, reason", [c[1:] for c in RENDER_SETTINGS_CASES],
                         ids=[c[0] for c in RENDER_SETTINGS_CASES])
def test_bad_render_settings_resolution_names_the_settings_prim(tmp_path, line, reason):
    path = _write(tmp_path, [_set("rs", "uniform int2 resolution = (64, 36)", line)])
    with pytest.raises(MdiCompError) as info:
        read_scene(path)
    _assert_one_line(info.value, path, "/World/rs", "resolution", reason)
    assert "--resolution" not in str(info.value)


MESH_CASES = [
    ("points_string", [_set("pole", POINTS, 'string points = "abc"')],
     "points is string"),
    ("points_float2", [_set("pole", POINTS, "float2[] points = [(0, 0), (1, 1), (2, 2), (3, 3)]")],
     "points is float2[]"),
    ("counts_string", [_set("pole", "int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]",
                            'string faceVertexCounts = "x"')], "faceVertexCounts is string"),
    ("counts_float", [_set("pole", "int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]",
                           "float[] faceVertexCounts = [4.5, 4, 4, 4, 4, 4]")],
     "faceVertexCounts is float[]"),
    ("counts_negative", [_set("pole", "[4, 4, 4, 4, 4, 4]", "[-4, 8, 4, 4, 4, 4, 4]")],
     "faceVertexCounts has 1 negative count"),
]


@pytest.mark.parametrize("edits, warning", [c[1:] for c in MESH_CASES],
                         ids=[c[0] for c in MESH_CASES])
def test_broken_mesh_is_skipped_with_one_warning(tmp_path, edits, warning):
    scene = read_scene(_write(tmp_path, edits))
    assert scene.prim_paths == ["/World/ground"]
    assert len(scene.warnings) == 1
    assert scene.warnings[0].startswith("/World/pole: " + warning), scene.warnings
    assert scene.warnings[0].endswith("mesh skipped")


@pytest.mark.parametrize("edits, skipped, warning", [
    ([_add("pole", 'string holeIndices = "x"')], True,
     "/World/pole: holeIndices is string, expected int[]; mesh skipped"),
    ([_add("pole", 'string primvars:displayColor = "red"')], False,
     "/World/pole: displayColor is string, expected color3f[]; using grey"),
], ids=["holes_string", "display_color_string"])
def test_wrong_typed_mesh_extras_are_one_warning(tmp_path, edits, skipped, warning):
    scene = read_scene(_write(tmp_path, edits))
    assert ("/World/pole" not in scene.prim_paths) == skipped
    assert scene.warnings == [warning]


@pytest.mark.parametrize("body, warning", [
    ('def Sphere "ball"\n    {\n        string radius = "big"\n    }\n',
     "/World/ball: radius 'big' is string, expected a number; prim skipped"),
    ('def Cylinder "can"\n    {\n        token axis = "W"\n    }\n',
     "/World/can: axis 'W' is token, expected X, Y or Z; prim skipped"),
], ids=["sphere_radius_string", "cylinder_axis_w"])
def test_wrong_typed_implicit_gprim_is_skipped_with_one_warning(tmp_path, body, warning):
    text = _stage_text().replace('def Xform "World"\n{\n', 'def Xform "World"\n{\n    ' + body)
    scene = read_scene(ub.write_usda(tmp_path / "implicit.usda", text))
    assert scene.prim_paths == ["/World/pole", "/World/ground"]
    assert scene.warnings == [warning]


def test_broken_mesh_through_a_native_instance_is_skipped(tmp_path):
    text = _stage_text([_set("pole", POINTS, 'string points = "abc"')])
    text = text.replace('def Mesh "pole"', 'def Xform "src"\n    {\n    def Mesh "pole"', 1)
    text = text.replace('uniform token subdivisionScheme = "none"\n    }\n',
                        'uniform token subdivisionScheme = "none"\n    }\n    }\n'
                        '    def Xform "inst" (instanceable = true\n'
                        '        references = </World/src>) {}\n', 1)
    scene = read_scene(ub.write_usda(tmp_path / "inst.usda", text))
    assert scene.prim_paths == ["/World/ground"]
    assert all(w.endswith("points is string, expected point3f[]; mesh skipped")
               for w in scene.warnings) and len(scene.warnings) == 2, scene.warnings


@pytest.mark.parametrize("edits, warning", [
    ([_set("pole", "(1, 10, 1)]", "(1e38, 10, 1)]")], "beyond 1e+15 scene units"),
    ([_add("pole", "double3 xformOp:translate = (nan, 0, 0)"),
      _add("pole", 'uniform token[] xformOpOrder = ["xformOp:translate"]')], "non-finite"),
    ([_add("pole", "double3 xformOp:scale = (inf, 1, 1)"),
      _add("pole", 'uniform token[] xformOpOrder = ["xformOp:scale"]')], "non-finite"),
], ids=["huge_point", "nan_translate", "inf_scale"])
def test_non_finite_placement_is_one_warning_and_no_numpy_noise(tmp_path, edits, warning):
    path = _write(tmp_path, edits)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        scene = read_scene(path)
    assert len(scene.warnings) == 1 and scene.warnings[0].startswith("/World/pole: ")
    assert warning in scene.warnings[0]
    assert np.isfinite(scene.triangles).all() and np.abs(scene.triangles).max() < 1e15


def test_camera_bad_at_one_time_sample_fails_that_time_only(tmp_path):
    path = _write(tmp_path, [_set("camera", "float focalLength = 35",
                                  "float focalLength.timeSamples = {1: 35, 2: 0, 3: 35}")])
    assert read_scene(path, time=1).camera.focal_length == 35.0
    assert read_scene(path, time=3).camera.focal_length == 35.0
    with pytest.raises(MdiCompError) as info:
        read_scene(path, time=2)
    _assert_one_line(info.value, path, "/World/camera", "focalLength", "at time 2", "> 0")


def test_error_names_the_layer_that_authors_the_value(tmp_path):
    weak = ub.write_usda(tmp_path / "camera_fix.usda",
                         'over "World"\n{\n    over "camera"\n    {\n'
                         "        float focalLength = -1\n    }\n}\n")
    text = _stage_text([_set("camera", "float focalLength = 35\n", "")])
    text = text.replace('upAxis = "Y"', 'upAxis = "Y"\n    subLayers = [@camera_fix.usda@]')
    path = ub.write_usda(tmp_path / "shot.usda", text)
    with pytest.raises(MdiCompError) as info:
        read_scene(path)
    _assert_one_line(info.value, weak, "/World/camera", "focalLength -1")


def test_cli_bad_camera_is_one_line_and_no_output(tmp_path):
    from test_cli import run_cli

    path = _write(tmp_path, [_set("camera", "(1, 1000)", "(0, 0)")])
    out = tmp_path / "out"
    proc = run_cli(path, "--resolution", "16x9", "--mdi-resolution", "16", "--samples", "4",
                   "--threads", "1", "--output-dir", out, cwd=tmp_path)
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert proc.returncode != 0
    assert lines == [f"mdi-comp: error: {path}: /World/camera: clippingRange (0, 0): must "
                     "satisfy 0 < near < far"], proc.stderr
    assert not out.exists() or not any(out.rglob("*.exr"))


@pytest.mark.parametrize("line, needle", [
    ("int mdi:resolution = 65536", "/World/square: mdi:resolution 65536: needs about"),
    ("float mdi:biasMin = 100", "/World/square: bias range [100.0,"),
])
def test_a_light_setting_refused_at_render_names_the_light(tmp_path, line, needle):
    """Refused once the MDI is sized (the memory left; the default biasMax, a bucket size):
    still the light and its attribute, never a flag that was not given."""
    from mdi_comp.pipeline import RenderOptions, render_scene

    scene = read_scene(_write(tmp_path, [_add("square", line)]), lights=["square"])
    with pytest.raises(MdiCompError) as info:
        render_scene(scene, RenderOptions(resolution=(32, 18), mdi_resolution=None,
                                          samples=4, threads=2))
    assert needle in str(info.value) and "--" not in str(info.value)


def test_lights_of_one_name_get_channels_that_tell_them_apart(tmp_path):
    """Each light is a shadow.<name> channel and an MDI file: two of one name get the trailing
    path components that differ, one picked alone keeps its own."""
    text = _stage_text().replace('def Xform "World"\n{\n', 'def Xform "World"\n{\n'
                                 '    def Xform "fill"\n    {\n' + SUN + "    }\n", 1)
    path = ub.write_usda(tmp_path / "twins.usda", text)
    scene = read_scene(path)
    named = {x.path: x.name for x in scene.lights}
    assert named["/World/fill/sun"] == "fill_sun" and named["/World/sun"] == "World_sun"
    assert [x.name for x in read_scene(path, lights=["/World/sun"]).lights] == ["sun"]


def test_channel_names_stay_distinct_whatever_the_paths():
    """lamp0/bulb, lamp1/bulb and lamp0_bulb: three lights, three channels."""
    from mdi_comp.stage import _channel_names

    class Prim:
        def __init__(self, path):
            self.path = path

        def GetPath(self):  # noqa: N802 - Usd.Prim's name
            return self.path

    for paths in (["/World/lamp0/bulb", "/World/lamp1/bulb", "/World/lamp0_bulb"],
                  ["/a/b_c", "/a_b/c"], ["/x/sun", "/y/sun", "/x_sun"]):
        names = _channel_names([Prim(p) for p in paths])
        assert len(set(names)) == len(paths), (paths, names)
    assert _channel_names([Prim("/World/a/key"), Prim("/World/fill")]) == ["key", "fill"]
