"""The plan's feature set and the shading kernel variant it picks (issue #19)."""

import dataclasses
import inspect
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import texrender
from texrender.features import Features, ShadeVariant
from texrender.plan import make_plan

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _exact(exact_variants):
    """These tests are about each scene's own variant (conftest renders the full one)."""

# S1 of ../shared/peers (a directional PCF light over a nearest checker), written out here so
# that the test needs nothing outside the project.
S1 = """
[render]
width = 64
height = 36
samples = 4
aovs = ["depth", "normal"]
[camera]
eye = [0.0, 3.0, 8.0]
look_at = [0.0, 0.5, 0.0]
fov = 40.0
[textures.checker]
procedural = "checker"
size = [64, 64]
filter = "nearest"
colorspace = "linear"
[materials.ground]
albedo = "checker"
[materials.red]
albedo = [0.8, 0.3, 0.3]
[[lights]]
type = "directional"
direction = [-1.0, -2.0, -1.0]
intensity = 3.0
shadow = { technique = "pcf", resolution = 256 }
[[objects]]
mesh = "plane"
size = [10.0, 10.0]
material = "ground"
[[objects]]
mesh = "sphere"
segments = [16, 8]
translate = [0.0, 1.0, 0.0]
material = "red"
"""


def s1_scene(tmp_path, extra=""):
    path = tmp_path / "s1.toml"
    path.write_text(S1 + textwrap.dedent(extra))
    return texrender.load_scene(path)


def test_s1_features_and_variant(tmp_path):
    f = make_plan(s1_scene(tmp_path)).features
    assert f.light_kinds == {"directional"}
    assert f.shadow_techniques == {"pcf"}
    assert f.map_projections == {"orthographic"}
    assert f.texture_filters == {"nearest"}
    assert f.albedo_texture and not f.bump and not f.normal_map and not f.blends
    assert f.environment is None and not f.reflection
    assert f.aovs == {"depth", "normal"}
    variant = f.shade_variant()
    assert variant.switches() == ("shadow_maps", "albedo_texture")
    assert variant.label() == "shade[shadow_maps,albedo_texture]"


def test_showcase_variant_has_exactly_what_the_showcase_uses():
    plan = texrender.plan(texrender.load_scene(ROOT / "scenes" / "showcase.toml"))
    f = plan.features
    assert f.light_kinds == {"directional", "point", "spot"}
    assert f.shadow_techniques == {"pcf", "pcss"}
    assert f.map_projections == {"orthographic", "perspective", "cube"}
    assert f.blends == {"day_night"} and f.fresnel and not f.glossy and not f.box
    assert f.environment == "latlong" and f.env_ambient and f.env_background
    assert f.shade_variant().switches() == (
        "shadow_maps", "local_maps", "pcss", "albedo_texture", "layers", "bump", "environment",
        "env_background", "reflection")


def test_an_unused_environment_changes_nothing(tmp_path):
    # Issue #19's target: S1 with an [environment] nobody sees or reflects compiles nothing new.
    (tmp_path / "env.exr").write_bytes(b"")  # never read: the plan does not load it
    plain = make_plan(s1_scene(tmp_path))
    unused = make_plan(s1_scene(tmp_path, """
        [environment]
        file = "env.exr"
        visible = false
        """))
    assert "environment" not in unused.pass_names
    assert unused.features == plain.features
    assert unused.kernels() == plain.kernels()


def test_variant_switches_match_the_kernel_arguments():
    from texrender.shading import kernel

    names = [f.name for f in dataclasses.fields(ShadeVariant)]
    assert [name for name, _ in kernel.SWITCH_ARGS] == names
    args = [arg for _, arg in kernel.SWITCH_ARGS]
    for fn in (kernel.shade_rows,):
        params = list(inspect.signature(fn.py_func).parameters)
        assert params[-len(args):] == args, fn
    v = ShadeVariant(shadow_maps=True, reflection=True)
    values = kernel.variant_args(v)
    assert values[names.index("shadow_maps")] is True
    assert values[names.index("reflection")] is True
    assert sum(x is None for x in values) == len(names) - 2


def test_variant_keys_are_stable_and_distinct():
    # The key names the variant's cache marker: it must not change between releases.
    assert ShadeVariant().key() == "shade-000000"
    assert ShadeVariant(shadow_maps=True, albedo_texture=True).key() == "shade-000021"
    keys = {ShadeVariant(**{f.name: True}).key() for f in dataclasses.fields(ShadeVariant)}
    assert len(keys) == len(dataclasses.fields(ShadeVariant))


def test_plan_describes_features_and_kernels(tmp_path):
    plan = make_plan(s1_scene(tmp_path))
    text = plan.describe()
    assert "features\n  light_kinds        directional\n  shadow_techniques  pcf\n" in text
    assert "  shade[shadow_maps,albedo_texture]  (" in text
    data = json.loads(plan.to_json())
    assert data["features"]["shadow_techniques"] == ["pcf"]
    assert [k["name"] for k in data["kernels"]] == ["raster, shadow and texture kernels",
                                                   "shade[shadow_maps,albedo_texture]"]
    assert all(isinstance(k["compiled"], bool) for k in data["kernels"])


def test_a_render_marks_its_kernels_compiled(tmp_path):
    plan = make_plan(s1_scene(tmp_path))
    result = texrender.render(plan_scene := s1_scene(tmp_path), plan=plan)
    assert plan.kernels_to_compile() == ()
    # (and "worker", when a compile worker ran: shading.precompile)
    assert {"seconds", "functions"} <= set(result.stats["compile"]) <= {"seconds", "functions",
                                                                         "worker"}
    assert plan_scene is result.scene


def test_the_pipeline_runs_what_the_plan_says_not_what_the_scene_says(tmp_path):
    # The plan's feature set alone decides the passes: a plan that claims ray-traced shadows
    # builds a BVH even though no light of the scene asks for one (never done for real: it
    # shows that the pipeline does not re-decide from the scene).
    scene = s1_scene(tmp_path)
    plan = make_plan(scene)
    assert texrender.render(scene, plan=plan).stats["memory"]["bvh_bytes"] == 0
    claimed = dataclasses.replace(plan, features=dataclasses.replace(
        plan.features, shadow_techniques=plan.features.shadow_techniques | {"raytraced"}))
    assert texrender.render(scene, plan=claimed).stats["memory"]["bvh_bytes"] > 0


PRUNE_PROBE = """
import numpy as np
from texrender.shading import kernel, shadow_lookup, tables
from texrender.geometry import bvh

lights = tables.light_table(())
maps = np.zeros(1, np.float32)
table = np.zeros((1, 128), np.float64)
shadow = (maps, table, np.zeros((1, 8), np.float32), np.zeros((1, 4), np.int32),
          np.zeros((1, 9), np.float32), np.zeros(bvh.STACK_SIZE, np.int32), 1e-6)
acc = np.zeros(4, np.float32)
f32, f64 = np.float32(0.5), 0.5
maps_on = {maps_on}
kernel._lights(lights, f64, f64, f64, f32, f32, f32, f32, f32, f32, f32, f32, f32, f32, f32,
               f32, f32, False, f32, f32, f32, f32, f32, shadow, f64, f64, f64, f64, f64, f64,
               False, acc, acc, f32, False, maps_on, None, None, None, None)
print(len(shadow_lookup.map_visibility.signatures), len(kernel._ray_visibility.signatures),
      len(shadow_lookup._vsm.signatures))
"""


@pytest.mark.parametrize("maps_on", [None, True])
def test_a_switched_off_effect_is_not_even_compiled(tmp_path, maps_on):
    # With an empty numba cache, typing _lights for a variant without shadow maps must not
    # compile map_visibility (the block is pruned before typing); with them it must (so the
    # probe can fail). Ray-traced shadows and VSM are off in both and never compiled.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", PRUNE_PROBE.format(maps_on=maps_on)], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT)
    visibility, traced, vsm = map(int, out.stdout.split())
    assert (visibility, traced, vsm) == ((1 if maps_on else 0), 0, 0)


def test_features_describe_lists_only_what_is_on():
    f = Features(light_kinds=frozenset({"spot"}), bump=True, uv_sets=2)
    assert f.describe() == ["light_kinds        spot", "bump               True",
                            "uv_sets            2"]


@pytest.fixture
def fresh_markers(tmp_path, monkeypatch):
    """This machine as if it had compiled nothing yet (numba's own cache stays warm, so the
    renders stay fast): the compile markers live in a new directory."""
    from texrender import kernel_cache

    monkeypatch.setattr(kernel_cache, "_MARKERS", tmp_path / "markers")
    return tmp_path / "markers"


def test_cli_says_it_compiles_before_the_first_render_only(tmp_path, fresh_markers):
    from click.testing import CliRunner

    from texrender_cli.main import cli

    scene = tmp_path / "s1.toml"
    scene.write_text(S1)
    runner = CliRunner()
    first = runner.invoke(cli, [str(scene), "-o", str(tmp_path / "a.png")])
    assert first.exit_code == 0, first.output
    assert ("s1.toml: compiling kernels for this CPU, once (later renders load them from the cache): "
            "raster, shadow and texture kernels; shade[shadow_maps,albedo_texture]"
            in first.stderr)
    assert sorted(p.name for p in fresh_markers.iterdir()) == ["pipeline", "shade-000021"]
    again = runner.invoke(cli, [str(scene), "-o", str(tmp_path / "b.png")])
    assert again.exit_code == 0 and "compiling kernels" not in again.stderr


def test_cli_compile_compiles_once_then_reports_compiled(tmp_path, fresh_markers):
    from click.testing import CliRunner

    from texrender_cli.main import cli

    scene = tmp_path / "s1.toml"
    scene.write_text(S1)
    runner = CliRunner()
    first = runner.invoke(cli, ["compile", str(scene)])
    assert first.exit_code == 0, first.output
    assert (f"{scene}: compiled raster, shadow and texture kernels; "
            "shade[shadow_maps,albedo_texture] (") in first.stderr
    assert not list(tmp_path.glob("*.exr")) and not list(tmp_path.glob("*.png"))
    again = runner.invoke(cli, ["compile", str(scene)])
    assert f"{scene}: already compiled on this machine" in again.stderr
    assert "0 kernel group(s) compiled" in again.stderr
    missing = runner.invoke(cli, ["compile"])
    assert missing.exit_code == 2 and "--all" in missing.stderr


def test_the_kernel_refuses_a_variant_that_would_drop_a_used_effect():
    # The tables are a second derivation of what the kernel needs: a material with a bump
    # map under a variant without the bump switch is an internal error, not a flat surface.
    import numpy as np

    from texrender.errors import RenderError
    from texrender.scene.model import Bump, Material
    from texrender.shading import kernel, shadows, tables

    mats = tables.material_tables([Material(name="m", bump=Bump(texture="h"))],
                                  {"h": 0}.__getitem__)
    table = np.zeros((1, shadows.SH_SIZE))
    env = tables.environment_params(None)
    assert kernel.required_switches(mats, table, env, 0) == {"bump"}
    kernel.check_variant(ShadeVariant(bump=True), mats, table, env, 0)
    with pytest.raises(RenderError, match=r"shade\[plain\] lacks bump"):
        kernel.check_variant(ShadeVariant(), mats, table, env, 0)
    table[0, shadows.SH_TECH] = shadows.TECH_VSM
    # A light whose pass was skipped keeps its technique but is inactive: no lookups.
    assert kernel.required_switches(mats, table, env, 0) == {"bump"}
    table[0, shadows.SH_ACTIVE] = 1
    assert kernel.required_switches(mats, table, env, 0) == {"bump", "shadow_maps", "vsm",
                                                             "local_maps"}


def test_full_variant_setting(monkeypatch):
    from texrender.errors import UsageError
    from texrender.features import FULL_VARIANT, VARIANT_ENV, kernel_variant

    f = Features(shadow_techniques=frozenset({"pcf"}))
    assert kernel_variant(f) == ShadeVariant(shadow_maps=True)
    monkeypatch.setenv(VARIANT_ENV, "full")
    assert kernel_variant(f) == FULL_VARIANT and all(
        getattr(FULL_VARIANT, x.name) for x in dataclasses.fields(ShadeVariant))
    monkeypatch.setenv(VARIANT_ENV, "fastest")
    with pytest.raises(UsageError, match="TEXRENDER_SHADE_VARIANT='fastest'"):
        kernel_variant(f)


def test_a_shadowed_light_whose_pass_is_skipped_needs_no_map_lookups():
    # Found by tests/test_properties.py: the camera sees nothing, so the directional light's
    # hard-shadow pass is skipped; its table row keeps the technique but no map (and no
    # orthographic flag). The check of the plan's own variant against the tables (made under
    # any TEXRENDER_SHADE_VARIANT) must not count such a light as a perspective map.
    from texrender.scene.loader import parse_scene

    scene = parse_scene({
        "render": {"width": 4, "height": 4, "samples": 1, "aovs": ["depth", "shadow"]},
        "camera": {"type": "perspective", "eye": [0.0, 2.0, 6.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, -1.0, 0.0], "near": 1.0, "far": 5.0, "fov": 10.0},
        "materials": {"m0": {"albedo": [0.5, 0.5, 0.5]}},
        "lights": [{"type": "directional", "direction": [0.0, -1.0, 0.0],
                    "shadow": {"technique": "hard", "resolution": 16}}],
        "objects": [{"mesh": "plane", "material": "m0"}]}, "inline.toml")
    result = texrender.render(scene)
    assert result.stats["shadows"] == {scene.lights[0].name: "skipped: nothing visible to shade"}
    assert float(result.alpha.max()) == 0.0
    assert (result.aovs["shadow"][scene.lights[0].name] == 0.0).all()
