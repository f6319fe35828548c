"""Tests for the scene loader: texrender/scene/ (loader, schema, overrides) and its docs."""

from __future__ import annotations

import dataclasses
import re
import textwrap
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

from texrender.errors import ResourceLimitError, SceneError
from texrender.scene import (Camera, Light, Material, Object, RenderSettings, Scene, Texture,
                             load_scene, parse_override, parse_scene)
from texrender.scene import loader, model
from texrender.scene.schema import Context, convert_dataclass

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "scenes" / "example.toml"
DOC = ROOT / "docs" / "scene-format.md"

# The smallest valid scene: a camera and one object using the implicit default material.
MINIMAL = """
[camera]
[[objects]]
mesh = "sphere"
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def load_error(tmp_path: Path, text: str, overrides=None, cls=SceneError) -> SceneError:
    path = write(tmp_path, text)
    with pytest.raises(cls) as info:
        load_scene(path, overrides)
    assert info.value.file == str(path)
    return info.value


def example_error(overrides) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(EXAMPLE, overrides)
    assert info.value.file == str(EXAMPLE)
    return info.value


# --- the example ---

def test_load_scene_example_values():
    scene = load_scene(EXAMPLE)
    assert scene.path == EXAMPLE
    assert scene.render == RenderSettings(width=1280, height=720, samples=4,
                                          background=(0.0, 0.0, 0.0), ambient=(0.0, 0.0, 0.0),
                                          aovs=("depth", "normal"), exposure=0.0)
    assert scene.camera == Camera(type="perspective", eye=(0.0, 3.0, 8.0),
                                  look_at=(0.0, 0.5, 0.0), up=(0.0, 1.0, 0.0), fov=40.0,
                                  view_height=2.0, near=0.1, far=100.0)
    assert dict(scene.textures) == {"checker": Texture(
        name="checker", file=None, procedural="checker", size=(1024, 1024), checks=(8, 8),
        colors=((0.8, 0.8, 0.8), (0.2, 0.2, 0.2)), filter="nearest", wrap="repeat",
        colorspace="linear")}
    assert list(scene.materials) == ["ground", "red", "blue"]
    assert scene.materials["ground"] == Material(name="ground", albedo="checker",
                                                 specular=(0.0, 0.0, 0.0), shininess=32.0)
    assert scene.materials["red"] == Material(name="red", albedo=(0.8, 0.3, 0.3),
                                              specular=(0.04, 0.04, 0.04), shininess=64.0)
    assert scene.materials["blue"] == Material(name="blue", albedo=(0.3, 0.3, 0.8))
    pcf = model.Shadow(kernel=1)  # the loader resolves pcf's default kernel
    assert scene.lights == (
        Light(type="directional", name="light0", direction=(-1.0, -2.0, -1.0),
              color=(1.0, 1.0, 1.0), intensity=3.0, shadow=pcf),
        Light(type="point", name="light1", position=(3.0, 4.0, 2.0), intensity=10.0, shadow=pcf))
    plane, sphere, cube = scene.objects
    assert plane == Object(name="objects[0]", mesh="plane", size=(10.0, 10.0), segments=(1, 1),
                           material="ground")
    assert sphere == Object(name="objects[1]", mesh="sphere", radius=1.0, segments=(64, 32),
                            translate=(0.0, 1.0, 0.0), material="red")
    assert cube == Object(name="objects[2]", mesh="cube", size=(1.0, 1.0, 1.0),
                          translate=(2.0, 0.5, -1.0), rotate=(0.0, 30.0, 0.0), material="blue")


def test_load_scene_example_is_frozen():
    scene = load_scene(EXAMPLE)
    assert isinstance(scene.textures, MappingProxyType)
    assert isinstance(scene.materials, MappingProxyType)
    assert isinstance(scene.lights, tuple) and isinstance(scene.objects, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.camera.fov = 10.0
    with pytest.raises(TypeError):
        scene.materials["x"] = Material()


def test_load_scene_converts_ints_to_floats(tmp_path):
    scene = load_scene(write(tmp_path, MINIMAL + "[render]\nexposure = 1\n"
                             "[[lights]]\nintensity = 2\n"))
    assert type(scene.render.exposure) is float and scene.render.exposure == 1.0
    assert type(scene.lights[0].intensity) is float


def test_load_scene_fills_default_material_and_render(tmp_path):
    scene = load_scene(write(tmp_path, MINIMAL))
    assert scene.render == RenderSettings()
    assert dict(scene.materials) == {"default": Material(name="default")}
    assert scene.objects[0].material == "default"
    assert scene.objects[0].radius == 1.0 and scene.objects[0].segments == (64, 32)


@pytest.mark.parametrize("mesh, expected", [
    ("plane", dict(size=(2.0, 2.0), segments=(1, 1))),
    ("cube", dict(size=(1.0, 1.0, 1.0))),
    ("sphere", dict(radius=1.0, segments=(64, 32))),
    ("cylinder", dict(radius=1.0, height=2.0, segments=(64, 1))),
    ("cone", dict(radius=1.0, height=2.0, segments=(64, 1))),
    ("torus", dict(radius=1.0, minor_radius=0.25, segments=(64, 32))),
])
def test_load_scene_mesh_defaults(tmp_path, mesh, expected):
    obj = load_scene(write(tmp_path, f'[camera]\n[[objects]]\nmesh = "{mesh}"\n')).objects[0]
    params = {"size": None, "radius": None, "minor_radius": None, "height": None,
              "segments": None}
    params.update(expected)
    assert {k: getattr(obj, k) for k in params} == params


def test_load_scene_scale_and_size_accept_one_number(tmp_path):
    scene = load_scene(write(tmp_path, '[camera]\n[[objects]]\nmesh = "cube"\nsize = 2\n'
                             'scale = 3\n[[objects]]\nmesh = "cube"\nsize = [1, 2, 3]\n'))
    assert scene.objects[0].size == (2.0, 2.0, 2.0)
    assert scene.objects[0].scale == (3.0, 3.0, 3.0)
    assert scene.objects[1].size == (1.0, 2.0, 3.0)


def test_load_scene_aovs_deduplicated_in_order(tmp_path):
    scene = load_scene(write(tmp_path, MINIMAL + '[render]\naovs = ["uv", "depth", "uv"]\n'))
    assert scene.render.aovs == ("uv", "depth")


def test_load_scene_names_lights_and_objects(tmp_path):
    scene = load_scene(write(tmp_path, '[camera]\n[[lights]]\nname = "key"\n[[lights]]\n'
                             '[[objects]]\nmesh = "plane"\nname = "floor"\n'))
    assert [light.name for light in scene.lights] == ["key", "light1"]
    assert scene.objects[0].name == "floor"


# --- paths ---

def test_load_scene_resolves_paths_relative_to_scene_file(tmp_path, monkeypatch):
    (tmp_path / "sub" / "assets").mkdir(parents=True)
    (tmp_path / "sub" / "assets" / "b.png").write_bytes(b"png")
    (tmp_path / "sub" / "m.obj").write_text("v 0 0 0\n")
    path = write(tmp_path, '[camera]\n[textures.b]\nfile = "assets/b.png"\n'
                 '[[objects]]\nfile = "./assets/../m.obj"\n', name="sub/scene.toml")
    monkeypatch.chdir(tmp_path)
    scene = load_scene(Path("sub/scene.toml"))
    assert scene.path == path
    assert scene.textures["b"].file == tmp_path / "sub" / "assets" / "b.png"
    assert scene.objects[0].file == tmp_path / "sub" / "m.obj"
    assert scene.objects[0].radius is None and scene.objects[0].segments is None


def test_parse_scene_resolves_paths_relative_to_cwd(tmp_path, monkeypatch):
    (tmp_path / "m.ply").write_text("ply\n")
    monkeypatch.chdir(tmp_path)
    scene = parse_scene({"camera": {"eye": (0, 0, 3)}, "objects": [{"file": "m.ply"}]})
    assert scene.path is None
    assert scene.camera.eye == (0.0, 0.0, 3.0)
    assert scene.objects[0].file == tmp_path / "m.ply"


def test_parse_scene_treats_none_as_absent():
    scene = parse_scene({"camera": {"fov": None}, "render": None, "lights": None})
    assert scene.camera.fov == 40.0 and scene.render == RenderSettings() and scene.lights == ()


def test_load_scene_texture_file_missing_names_absolute_path(tmp_path):
    err = load_error(tmp_path, '[camera]\n[textures.b]\nfile = "assets/b.png"\n')
    assert err.key == "textures.b.file"
    assert err.message == f"file not found: {tmp_path / 'assets' / 'b.png'}"


def test_load_scene_mesh_file_missing_and_bad_format(tmp_path):
    err = load_error(tmp_path, '[camera]\n[[objects]]\nfile = "m.obj"\n')
    assert (err.key, err.message) == ("objects[0].file", f"file not found: {tmp_path / 'm.obj'}")
    (tmp_path / "m.stl").write_text("solid\n")
    err = load_error(tmp_path, '[camera]\n[[objects]]\nfile = "m.stl"\n')
    assert (err.key, err.message) == ("objects[0].file",
                                      'unsupported mesh format ".stl"; expected .obj or .ply')


# --- TOML syntax ---

def test_load_scene_toml_error_line_and_column(tmp_path):
    err = load_error(tmp_path, "[camera]\nfov = \n")
    assert (err.line, err.column) == (2, 7)
    assert err.message == "invalid TOML: Invalid value"
    assert str(err) == f"{tmp_path / 'scene.toml'}:2:7: invalid TOML: Invalid value"


def test_load_scene_missing_file(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        load_scene(tmp_path / "nope.toml")


# --- unknown keys ---

def test_load_scene_unknown_key_suggests_closest(tmp_path):
    err = load_error(tmp_path, '[camera]\n[[lights]]\n[[lights]]\nintensty = 2.0\n')
    assert err.key == "lights[1].intensty"
    assert err.message == "unknown key 'intensty'; did you mean 'intensity'?"
    assert str(err) == (f"{tmp_path / 'scene.toml'}: lights[1].intensty: "
                        "unknown key 'intensty'; did you mean 'intensity'?")


def test_load_scene_unknown_top_level_table(tmp_path):
    err = load_error(tmp_path, "[camera]\n[[lihgts]]\n")
    assert (err.key, err.message) == ("lihgts", "unknown key 'lihgts'; did you mean 'lights'?")


def test_load_scene_unknown_key_lists_valid_keys(tmp_path):
    err = load_error(tmp_path, "[camera]\n[materials.m]\nzzz = 1\n")
    assert (err.key, err.message) == (
        "materials.m.zzz",
        "unknown key 'zzz'; valid keys: albedo, specular, shininess, emission, mask, layers, "
        "bump, normal_map, displacement, reflect")


def test_load_scene_name_inside_named_table_is_unknown(tmp_path):
    err = load_error(tmp_path, '[camera]\n[materials.red]\nname = "red"\n')
    assert (err.key, err.message) == (
        "materials.red.name",
        "unknown key 'name'; the name of [materials.red] is its table key \"red\"")


def test_load_scene_missing_camera(tmp_path):
    err = load_error(tmp_path, "[render]\nwidth = 10\n")
    assert (err.key, err.message) == ("camera", "missing required table 'camera'")


# --- types, ranges, choices ---

@pytest.mark.parametrize("line, key, message", [
    ('[render]\nwidth = "wide"', "render.width", 'expected an integer, got "wide"'),
    ("[render]\nwidth = 2.5", "render.width", "expected an integer, got 2.5"),
    ("[render]\nheight = true", "render.height", "expected an integer, got true"),
    ("[render]\nexposure = true", "render.exposure", "expected a number, got true"),
    ("[render]\naovs = \"uv\"", "render.aovs", 'expected an array of strings, got "uv"'),
    ("[render]\nbackground = [0.0, 1.0]", "render.background",
     "expected an array of 3 numbers, got [0.0, 1.0]"),
    ('[render]\nambient = [0.0, "x", 1.0]', "render.ambient[1]", 'expected a number, got "x"'),
    ("[render]\nambient = {r = 1}", "render.ambient",
     "expected an array of 3 numbers, got a table"),
    ("[materials.m]\nalbedo = 5", "materials.m.albedo",
     "expected an array of 3 numbers or a string or a table, got 5"),
    ('[[objects]]\nmesh = "cube"\ncull_backfaces = 1', "objects[0].cull_backfaces",
     "expected true or false, got 1"),
    ('[[objects]]\nmesh = "cube"\nscale = "big"', "objects[0].scale",
     'expected a number or an array of 3 numbers, got "big"'),
    ("[textures.t]\nfile = 3", "textures.t.file", "expected a file path (string), got 3"),
    ('[textures.t]\nprocedural = "checker"\ncolors = [[1, 1, 1]]', "textures.t.colors",
     "expected an array of 2 arrays of 3 numbers, got [[1, 1, 1]]"),
    ("[lights]\ntype = \"point\"", "lights",
     "expected an array of tables, got a table; write each entry as [[lights]]"),
    ("[materials]\nm = 3", "materials.m", "expected a table, got 3"),
    ("textures = 3\n[camera]", "textures",
     "expected a table of named tables ([textures.<name>]), got 3"),
])
def test_load_scene_wrong_type(tmp_path, line, key, message):
    text = line if "[camera]" in line else "[camera]\n" + line
    err = load_error(tmp_path, text + "\n")
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("line, key, message", [
    ("[render]\nsamples = 300", "render.samples", "must be >= 1 and <= 256, got 300"),
    ("[render]\nwidth = 0", "render.width", "must be >= 1, got 0"),
    ("[camera]\nfov = 0", "camera.fov", "must be > 0 and <= 179, got 0.0"),
    ("[camera]\nfov = 180.0", "camera.fov", "must be > 0 and <= 179, got 180.0"),
    ('[textures.t]\nprocedural = "checker"\nsize = [0, 4]', "textures.t.size[0]",
     "must be >= 1, got 0"),
    ('[[objects]]\nmesh = "sphere"\nsegments = [64, 0]', "objects[0].segments[1]",
     "must be >= 1, got 0"),
    ('[[objects]]\nmesh = "cube"\nsize = [1, -1, 1]', "objects[0].size[1]",
     "must be > 0, got -1.0"),
])
def test_load_scene_out_of_range(tmp_path, line, key, message):
    text = (line if "[camera]" in line else "[camera]\n" + line) + "\n"
    err = load_error(tmp_path, text)
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("line, key, message", [
    ('[camera]\ntype = "fisheye"', "camera.type",
     'expected one of "perspective", "orthographic", got "fisheye"'),
    ('[render]\naovs = ["depth", "uvs"]', "render.aovs[1]",
     'expected one of "depth", "normal", "uv", "uv1", "albedo", "mip_level", "shadow", '
     '"shadow_test", "light_depth", "normal_perturbed", "normal_geometric", "height", '
     '"tangent", "reflection", "shading_rate", got "uvs"; did you mean "uv"?'),
    ('[textures.t]\nprocedural = "checker"\nwrap = "repat"', "textures.t.wrap",
     'expected one of "repeat", "clamp", "mirror", got "repat"; did you mean "repeat"?'),
    ('[[objects]]\nmesh = "shpere"', "objects[0].mesh",
     'expected one of "plane", "cube", "sphere", "cylinder", "cone", "torus", got "shpere"; '
     'did you mean "sphere"?'),
])
def test_load_scene_bad_choice(tmp_path, line, key, message):
    text = (line if "[camera]" in line else "[camera]\n" + line) + "\n"
    err = load_error(tmp_path, text)
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("line, key, got", [
    ("[camera]\nfov = nan", "camera.fov", "nan"),
    ("[camera]\neye = [0.0, inf, 1.0]", "camera.eye[1]", "inf"),
    ("[camera]\n[render]\nexposure = -inf", "render.exposure", "-inf"),
    ('[camera]\n[textures.t]\nprocedural = "checker"\ncolors = [[1, 1, 1], [0, 0, nan]]',
     "textures.t.colors[1][2]", "nan"),
    ('[camera]\n[[objects]]\nmesh = "cube"\nmatrix = [[1, 0, 0, 0], [0, 1, 0, 0], '
     "[0, 0, 1, 0], [0, 0, +inf, 1]]", "objects[0].matrix[3][2]", "inf"),
])
def test_load_scene_rejects_nan_and_inf(tmp_path, line, key, got):
    err = load_error(tmp_path, line + "\n")
    assert (err.key, err.message) == (key, f"must be finite, got {got}")


def test_parse_scene_rejects_huge_int_as_float():
    with pytest.raises(SceneError) as info:
        parse_scene({"camera": {"fov": 10**400}})
    assert info.value.key == "camera.fov" and info.value.message.startswith("must be finite")


# --- cross-checks ---

@pytest.mark.parametrize("text, key, message", [
    ("[camera]\nnear = 1.0\nfar = 1.0", "camera.far",
     "must be greater than camera.near (1.0), got 1.0"),
    ("[camera]\neye = [1, 2, 3]\nlook_at = [1, 2, 3]", "camera.look_at",
     "must differ from camera.eye (both are [1.0, 2.0, 3.0]): the camera needs a direction "
     "to look in"),
    ("[camera]\nup = [0, 0, 0]", "camera.up", "must be a non-zero vector, got [0.0, 0.0, 0.0]"),
    ('[camera]\n[[lights]]\ntype = "spot"\ndirection = [0, 0, 0]', "lights[0].direction",
     "must be a non-zero vector, got [0.0, 0.0, 0.0]"),
    ('[camera]\n[[lights]]\nname = "key"\n[[lights]]\nname = "key"', "lights[1].name",
     'duplicate light name "key" (also used by lights[0])'),
])
def test_load_scene_camera_and_light_checks(tmp_path, text, key, message):
    err = load_error(tmp_path, text + "\n")
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("light, key, message", [
    ('position = [1, 2, 3]', "lights[0].position",
     'directional lights have no position; did you mean type = "point"?'),
    ('type = "point"\ncone_angle = 20.0', "lights[0].cone_angle",
     'point lights have no cone_angle; did you mean type = "spot"?'),
    ('type = "point"\nposition = [0, 1, 0]\ndirection = [0, -1, 0]', "lights[0].direction",
     'point lights have no direction; did you mean type = "spot"?'),
    ('type = "directional"\ncone_softness = 0.5', "lights[0].cone_softness",
     'directional lights have no cone_softness; did you mean type = "spot"?'),
])
def test_load_scene_light_irrelevant_keys(tmp_path, light, key, message):
    err = load_error(tmp_path, "[camera]\n[[lights]]\n" + light + "\n")
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("texture, key, message", [
    ('procedural = "checker"\nfile = "a.png"', "textures.t",
     "has both 'file' and 'procedural'; choose one"),
    ('wrap = "clamp"', "textures.t",
     "needs exactly one of 'file' (an image) or 'procedural' (\"checker\")"),
    ('file = "a.png"\nchecks = [2, 2]', "textures.t.checks",
     "only applies to procedural textures (this one reads a file)"),
])
def test_load_scene_texture_checks(tmp_path, texture, key, message):
    (tmp_path / "a.png").write_bytes(b"png")
    err = load_error(tmp_path, "[camera]\n[textures.t]\n" + texture + "\n")
    assert (err.key, err.message) == (key, message)


def test_load_scene_dangling_texture_name(tmp_path):
    err = load_error(tmp_path, '[camera]\n[textures.checker]\nprocedural = "checker"\n'
                     '[textures.wood]\nprocedural = "checker"\n'
                     '[materials.red]\nalbedo = "chekcer"\n')
    assert (err.key, err.message) == (
        "materials.red.albedo",
        'unknown texture "chekcer"; did you mean "checker"? (known textures: "checker", "wood")')
    err = load_error(tmp_path, '[camera]\n[materials.red]\nalbedo = "wood"\n')
    assert err.message == 'unknown texture "wood"; the scene defines no textures'


@pytest.mark.parametrize("obj, key, message", [
    ('material = "m"', "objects[0]", "needs exactly one of 'mesh' (a built-in: plane, cube, "
     "sphere, cylinder, cone, torus) or 'file' (an OBJ or PLY file)"),
    ('name = "ball"\nmesh = "sphere"\nfile = "a.obj"\nmaterial = "m"', "objects[0]",
     "object \"ball\" has both 'mesh' and 'file'; choose one"),
    ('mesh = "plane"\nradius = 1.0\nmaterial = "m"', "objects[0].radius",
     'does not apply to mesh "plane" (plane takes: size, segments)'),
    ('mesh = "cube"\nsegments = [2, 2]\nmaterial = "m"', "objects[0].segments",
     'does not apply to mesh "cube" (cube takes: size)'),
    ('mesh = "sphere"\nminor_radius = 0.1\nmaterial = "m"', "objects[0].minor_radius",
     'does not apply to mesh "sphere" (sphere takes: radius, segments)'),
    ('file = "a.obj"\nheight = 1.0\nmaterial = "m"', "objects[0].height",
     "does not apply to a mesh file (only built-in meshes take it)"),
    ('mesh = "plane"\nsize = 3.0\nmaterial = "m"', "objects[0].size",
     "a plane's size is [x, z] (2 numbers), got [3.0]"),
    ('mesh = "cube"\nsize = [1, 2]\nmaterial = "m"', "objects[0].size",
     "a cube's size is one number or [x, y, z] (3 numbers), got [1.0, 2.0]"),
    ('mesh = "cube"\nmaterial = "rde"', "objects[0].material",
     'unknown material "rde"; did you mean "red"? (known materials: "m", "red")'),
    ('mesh = "cube"', "objects[0]",
     "has no 'material'; add material = \"<name>\" with one of \"m\", \"red\""),
    ('name = "box"\nmesh = "cube"', "objects[0]",
     "object \"box\" has no 'material'; add material = \"<name>\" with one of \"m\", \"red\""),
])
def test_load_scene_object_checks(tmp_path, obj, key, message):
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    err = load_error(tmp_path, "[camera]\n[materials.m]\n[materials.red]\n[[objects]]\n"
                     + obj + "\n")
    assert (err.key, err.message) == (key, message)


def test_load_scene_material_without_materials_table(tmp_path):
    err = load_error(tmp_path, '[camera]\n[[objects]]\nmesh = "cube"\nmaterial = "red"\n')
    assert (err.key, err.message) == ("objects[0].material",
                                      'unknown material "red"; the scene defines no materials')


IDENTITY_ROWS = "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"


@pytest.mark.parametrize("obj, key, message", [
    (f"matrix = {IDENTITY_ROWS}\ntranslate = [1, 0, 0]\nscale = 2", "objects[0].matrix",
     "cannot be combined with translate, scale (the matrix replaces translate, rotate and "
     "scale)"),
    ("matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]", "objects[0].matrix",
     "expected 4 rows of 4 numbers, got 3 rows"),
    ("matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1], [0, 0, 0, 1]]", "objects[0].matrix[2]",
     "expected 4 numbers, got [0.0, 0.0, 1.0]"),
    ("matrix = [[1, 2, 3, 0], [2, 4, 6, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "objects[0].matrix",
     "is singular (determinant 0); it must be invertible"),
    ("matrix = [[1e-9, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]]",
     "objects[0].matrix", "is singular (determinant 0); it must be invertible"),
])
def test_load_scene_matrix_checks(tmp_path, obj, key, message):
    err = load_error(tmp_path, '[camera]\n[[objects]]\nmesh = "cube"\n' + obj + "\n")
    assert (err.key, err.message) == (key, message)


def test_load_scene_matrix_accepts_small_invertible(tmp_path):
    rows = "[[1e-3, 0, 0, 0], [0, 1e-3, 0, 0], [0, 0, 1e-3, 5], [0, 0, 0, 1]]"
    scene = load_scene(write(tmp_path, f'[camera]\n[[objects]]\nmesh = "cube"\nmatrix = {rows}\n'))
    assert scene.objects[0].matrix == ((1e-3, 0.0, 0.0, 0.0), (0.0, 1e-3, 0.0, 0.0),
                                       (0.0, 0.0, 1e-3, 5.0), (0.0, 0.0, 0.0, 1.0))


# --- resource limits ---

def test_load_scene_resource_limit_total_samples(tmp_path):
    err = load_error(tmp_path, MINIMAL + "[render]\nwidth = 8192\nheight = 8192\nsamples = 8\n",
                     cls=ResourceLimitError)
    assert err.key == "render"
    assert err.message == ("8192 x 8192 pixels x 8 samples = 536870912 samples is above the "
                           "limit of 268435456 (2**28); it would need 12884901888 bytes "
                           "(12.0 GiB) at ~24 bytes per sample")


def test_load_scene_resource_limit_image_side(tmp_path):
    err = load_error(tmp_path, MINIMAL + "[render]\nwidth = 40000\nheight = 1\n",
                     cls=ResourceLimitError)
    assert err.key == "render.width"
    assert err.message == ("40000 pixels is above the limit of 32768; a 40000 x 1 image with "
                           "1 samples per pixel would need 960000 bytes (937.5 KiB) at ~24 bytes "
                           "per sample")


def test_load_scene_resource_limit_texture_size(tmp_path):
    err = load_error(tmp_path, '[camera]\n[textures.t]\nprocedural = "checker"\n'
                     "size = [20000, 100]\n", cls=ResourceLimitError)
    assert err.key == "textures.t.size"
    assert err.message == ("20000 x 100 texels is above the limit of 16384 per side; it would "
                           "need 24000000 bytes (22.9 MiB) at 12 bytes per texel")


# --- overrides ---

def test_load_scene_overrides_dict():
    scene = load_scene(EXAMPLE, {"lights[0].intensity": 5, "render.aovs": ["uv"],
                                 "camera.fov": 30.0, "objects[2].translate": [1, 2, 3]})
    assert scene.lights[0].intensity == 5.0
    assert scene.render.aovs == ("uv",)
    assert scene.camera.fov == 30.0
    assert scene.objects[2].translate == (1.0, 2.0, 3.0)


def test_load_scene_overrides_strings():
    scene = load_scene(EXAMPLE, ["lights[1].intensity=2.5", "camera.type=orthographic",
                                 "camera.view_height = 4", "camera.eye[1]=6",
                                 'materials.red.albedo="checker"'])
    assert scene.lights[1].intensity == 2.5
    assert scene.camera.type == "orthographic" and scene.camera.view_height == 4.0
    assert scene.camera.eye == (0.0, 6.0, 8.0)
    assert scene.materials["red"].albedo == "checker"


def test_load_scene_overrides_create_tables():
    scene = load_scene(EXAMPLE, ["textures.stripes.procedural=checker",
                                 "textures.stripes.checks=[16, 1]",
                                 "materials.blue.albedo=stripes"])
    assert scene.textures["stripes"].checks == (16, 1)
    assert scene.materials["blue"].albedo == "stripes"


def test_load_scene_overrides_do_not_touch_file():
    load_scene(EXAMPLE, {"camera.fov": 10.0})
    assert load_scene(EXAMPLE).camera.fov == 40.0


def test_load_scene_override_errors_name_the_path():
    err = example_error(["lights[0].intensty=5"])
    assert (err.key, err.message) == ("lights[0].intensty",
                                      "unknown key 'intensty'; did you mean 'intensity'?")
    err = example_error({"camera.fov": "wide"})
    assert (err.key, err.message) == ("camera.fov", 'expected a number, got "wide"')


@pytest.mark.parametrize("override, key, message", [
    ("lights[3].intensity=5", "lights[3]", "index 3 is out of range: 'lights' has 2 entries"),
    ("camera.fov.x=1", "camera.fov.x", "'camera.fov' is not a table"),
    ("camera[0]=1", "camera[0]", "'camera' is not an array"),
    ("shadows[0].bias=1", "shadows[0]", "index 0 is out of range: 'shadows' has 0 entries"),
])
def test_load_scene_override_bad_path(override, key, message):
    err = example_error([override])
    assert (err.key, err.message) == (key, message)


@pytest.mark.parametrize("text, expected", [
    ("lights[0].intensity=5", ("lights[0].intensity", 5)),
    ("camera.fov = 30.5", ("camera.fov", 30.5)),
    ("render.aovs=[\"uv\", \"depth\"]", ("render.aovs", ["uv", "depth"])),
    ("camera.type=orthographic", ("camera.type", "orthographic")),
    ('camera.type="a=b"', ("camera.type", "a=b")),
    ("textures.t.file=assets/b.png", ("textures.t.file", "assets/b.png")),
    ("objects[0].cull_backfaces=true", ("objects[0].cull_backfaces", True)),
    ("camera.fov=nan", ("camera.fov", pytest.approx(float("nan"), nan_ok=True))),
    ('textures."my tex".wrap=clamp', ('textures."my tex".wrap', "clamp")),
])
def test_parse_override_values(text, expected):
    assert parse_override(text) == expected


@pytest.mark.parametrize("text, message", [
    ("=5", "override '=5' has an empty key path"),
    ("camera.fov", "override 'camera.fov' is not KEY=VALUE"),
    ("camera..fov=1", "invalid key path 'camera..fov' (expected keys joined by '.', with "
                      "optional [index]: lights[0].intensity)"),
    ("lights[x].a=1", "invalid key path 'lights[x].a' (unexpected '[' at position 6)"),
])
def test_parse_override_rejects_malformed(text, message):
    with pytest.raises(SceneError) as info:
        parse_override(text)
    assert info.value.message == message


def test_parse_override_rejects_unparseable_value():
    with pytest.raises(SceneError) as info:
        parse_override("camera.eye=[1, 2")
    assert info.value.key == "camera.eye"
    assert info.value.message.startswith("cannot parse the value of override 'camera.eye=[1, 2'")


def test_load_scene_bad_override_string_names_file():
    err = example_error(["camera.fov"])
    assert err.message == "override 'camera.fov' is not KEY=VALUE"


def test_loader_tables_match_model():
    object_fields = {f.name for f in dataclasses.fields(Object)}
    assert tuple(loader.MESH_PARAMS) == model.MESH_TYPES
    assert set(loader.MESH_PARAM_NAMES) <= object_fields
    assert set(loader.LIGHT_KEYS) <= {f.name for f in dataclasses.fields(Light)}
    assert all(set(types) <= set(loader.LIGHT_TYPES) for types in loader.LIGHT_KEYS.values())
    assert set(loader.PROCEDURAL_KEYS) <= {f.name for f in dataclasses.fields(Texture)}
    assert set(loader.TRANSFORM_KEYS) <= object_fields


def test_parse_scene_accepts_numpy_values():
    scene = parse_scene({"camera": {"eye": np.array([0.0, 1.0, 2.0]).tolist(),
                                    "fov": np.float32(30.0)},
                         "render": {"width": np.int64(64)}})
    assert scene.camera.fov == 30.0 and type(scene.render.width) is int
    with pytest.raises(SceneError) as info:
        parse_scene({"camera": {"fov": np.float64(np.nan)}})
    assert info.value.message == "must be finite, got nan"


# --- nested dataclasses (how later keys such as a light's `shadow` table plug in) ---

@dataclasses.dataclass(frozen=True)
class _Shadow:
    technique: str = model.fld("pcf", "filter", choices=("hard", "pcf"))
    bias: float = model.fld(0.01, "depth bias", min=0.0)


@dataclasses.dataclass(frozen=True)
class _ShadowLight:
    type: str = model.fld("point", "light type", choices=("point",))
    shadow: _Shadow | None = model.fld(None, "shadow settings")
    shadow2: _Shadow = model.fld(None, "shadow settings", factory=_Shadow)


def test_convert_dataclass_nested_tables():
    ctx = Context(file="s.toml", base_dir=Path("/"))
    light = convert_dataclass(_ShadowLight, {"shadow": {"bias": 1}}, "lights[1]", ctx)
    assert light == _ShadowLight(shadow=_Shadow(bias=1.0), shadow2=_Shadow())
    with pytest.raises(SceneError) as info:
        convert_dataclass(_ShadowLight, {"shadow": {"bais": 1}}, "lights[1]", ctx)
    assert (info.value.key, info.value.message) == ("lights[1].shadow.bais",
                                                    "unknown key 'bais'; did you mean 'bias'?")
    with pytest.raises(SceneError) as info:
        convert_dataclass(_ShadowLight, {"shadow2": {"bias": -1}}, "lights[1]", ctx)
    assert (info.value.key, info.value.message) == ("lights[1].shadow2.bias",
                                                    "must be >= 0, got -1.0")
    with pytest.raises(SceneError) as info:
        convert_dataclass(_ShadowLight, {"shadow": 3}, "lights[1]", ctx)
    assert (info.value.key, info.value.message) == ("lights[1].shadow",
                                                    "expected a table, got 3")


# --- the documentation cannot drift ---

DOC_SECTIONS = {RenderSettings: "[render]", Camera: "[camera]", Texture: "[textures.<name>]",
                Material: "[materials.<name>]", Light: "[[lights]]", Object: "[[objects]]",
                model.TextureBinding: "binding tables", model.Layer: "layer tables",
                model.Shadow: "shadow", model.Bump: "bump tables",
                model.NormalMap: "normal-map tables", model.Displacement: "displacement tables",
                model.Reflect: "reflect tables", model.Environment: "[environment]",
                model.Synth: "synth tables"}


def _doc_section(doc: str, marker: str) -> str:
    for section in re.split(r"^## ", doc, flags=re.M):
        if section.startswith(f"`{marker}`"):
            return section
    raise AssertionError(f"docs/scene-format.md has no section '## `{marker}`'")


@pytest.mark.parametrize("cls", list(DOC_SECTIONS), ids=lambda c: c.__name__)
def test_scene_format_doc_lists_every_field(cls):
    section = _doc_section(DOC.read_text(), DOC_SECTIONS[cls])
    rows: dict[str, str] = {}
    for m in re.finditer(r"^\| `(\w+)` \|.*$", section, flags=re.M):
        rows.setdefault(m[1], m[0])
    for f in dataclasses.fields(cls):
        assert f.name in rows, f"{cls.__name__}.{f.name} is not a row of its doc section"
        for choice in f.metadata["choices"] or ():
            assert f'"{choice}"' in rows[f.name], f"{cls.__name__}.{f.name}: {choice} missing"


def test_scene_format_doc_sections_cover_every_model_dataclass():
    defined = {obj for obj in vars(model).values()
               if dataclasses.is_dataclass(obj) and obj.__module__ == model.__name__}
    assert defined - {Scene} == set(DOC_SECTIONS)


def test_scene_format_doc_mentions_scene_fields_and_example():
    doc = DOC.read_text()
    for f in dataclasses.fields(Scene):
        assert f"`{f.name}`" in doc
    assert EXAMPLE.read_text() in doc
