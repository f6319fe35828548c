"""Bad input: the broken-scene corpus (tests/bad_scenes/), resource limits, unwritable outputs.

Every broken scene gets one clear message naming the scene file and the key path, exit code
2, and no output file. The expected messages are in tests/bad_scenes/expected.toml.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

import texrender
from texrender.errors import ResourceLimitError, SceneError, UsageError
from texrender.scene import load_scene, parse_scene
from texrender_cli.main import cli

BAD = Path(__file__).resolve().parent / "bad_scenes"
EXPECTED = tomllib.loads((BAD / "expected.toml").read_text())
SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture
def corpus(tmp_path):
    """A copy of the corpus (so a test can add the asset it needs) and an empty output dir."""
    root = tmp_path / "bad_scenes"
    shutil.copytree(BAD, root)
    (root / "assets" / "unreadable.png").mkdir()  # a directory where an image should be
    out = tmp_path / "out"
    out.mkdir()
    return root, out


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_every_corpus_scene_has_an_expected_message():
    scenes = {p.stem for p in BAD.glob("*.toml")} - {"expected"}
    assert scenes == set(EXPECTED)
    assert len(scenes) >= 40


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_scene_exits_2_naming_file_and_key_and_writes_nothing(corpus, name):
    root, out = corpus
    case = EXPECTED[name]
    scene = root / f"{name}.toml"
    r = run(scene, "-o", out / "{stem}.exr", "-o", out / "{stem}.png", "--aov", "depth")
    assert r.exit_code == 2, r.output
    errors = [line for line in r.stderr.splitlines() if line.startswith("texrender: error: ")]
    assert len(errors) == 1, r.stderr
    message = errors[0].removeprefix("texrender: error: ")
    where = f"{scene}:{case['at']}" if "at" in case else str(scene)
    assert message.startswith(f"{where}: {case['key']}: " if case["key"] else f"{where}: ")
    for fragment in case["says"]:
        assert fragment in message
    assert list(out.iterdir()) == []


def test_corpus_as_one_batch_reports_every_failure_and_writes_nothing(corpus):
    root, out = corpus
    exe = Path(sys.executable).with_name("texrender")
    scenes = sorted(root.glob("*.toml"))
    scenes.remove(root / "expected.toml")
    proc = subprocess.run([str(exe), *map(str, scenes), "-o", str(out / "{stem}.exr"), "-q"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert f"{len(scenes)} of {len(scenes)} scene(s) failed:" in proc.stderr
    summary = proc.stderr.split("scene(s) failed:\n", 1)[1].splitlines()
    assert len(summary) == len(scenes)
    for line, scene in zip(summary, scenes):  # in the order given, each naming its file
        assert line.startswith(f"  {scene}:")
    assert list(out.iterdir()) == []


# --- resource limits: refused before allocating, with the memory it would need -------------

MINIMAL = {"render": {"width": 48, "height": 32}, "camera": {},
           "objects": [{"mesh": "sphere"}]}


def scene_with(**tables):
    data = {k: (dict(v) if isinstance(v, dict) else list(v)) for k, v in MINIMAL.items()}
    data.update(tables)
    return data


def test_absurd_resolution_is_refused_at_load_with_the_memory():
    with pytest.raises(ResourceLimitError) as err:
        parse_scene(scene_with(render={"width": 20000, "height": 20000, "samples": 4}))
    assert err.value.key == "render"
    assert "would need 38400000000 bytes (35.8 GiB)" in err.value.message


@pytest.mark.parametrize("light, need", [
    ({"type": "point", "shadow": {"resolution": 16384}}, "6442450944 bytes (6.0 GiB)"),
    ({"type": "directional", "shadow": {"technique": "vsm", "resolution": 16384}},
     "2147483648 bytes (2.0 GiB)"),
])
def test_absurd_shadow_maps_are_refused_at_load_naming_the_light(light, need):
    lights = [{"type": "spot", "shadow": {"resolution": 8192}}, light, light]
    with pytest.raises(ResourceLimitError) as err:
        parse_scene(scene_with(lights=lights))
    assert err.value.key == "lights[1].shadow.resolution"
    assert f"light 'light1' alone needs {need}" in err.value.message


def test_shadow_maps_within_the_budget_load():
    scene = parse_scene(scene_with(lights=[{"type": "point", "shadow": {"resolution": 8192}},
                                           {"type": "directional",
                                            "shadow": {"technique": "raytraced",
                                                       "resolution": 16384}}]))
    assert [l.shadow.resolution for l in scene.lights] == [8192, 16384]


def test_absurd_segments_are_refused_before_the_mesh_is_built(monkeypatch):
    import texrender.geometry.primitives as primitives

    def never(*args, **kwargs):
        raise AssertionError("the sphere was built")

    monkeypatch.setattr(primitives, "sphere_mesh", never)
    scene = parse_scene(scene_with(objects=[{"mesh": "sphere", "segments": [5000, 4000]}]))
    with pytest.raises(ResourceLimitError) as err:
        texrender.render(scene)
    assert err.value.key == "objects[0].segments"
    assert "would make 40000000 triangles, about 1.3 GiB" in err.value.message


def test_absurd_tessellation_is_refused_before_the_pipeline_runs(tmp_path, monkeypatch):
    import texrender.pipeline

    def never(*args, **kwargs):
        raise AssertionError("the pipeline ran")

    monkeypatch.setattr(texrender.pipeline, "run", never)
    path = tmp_path / "s.toml"
    path.write_text((BAD / "limit_tessellation.toml").read_text())
    scene = load_scene(path)
    with pytest.raises(ResourceLimitError) as err:
        texrender.render(scene)
    assert err.value.file == str(path)
    assert err.value.key == "materials.m.displacement"
    assert "would make 4160749568 triangles" in err.value.message
    assert "MiB" in err.value.message


def test_texture_file_header_is_checked_before_texels_are_read(tmp_path, monkeypatch):
    import texrender.textures.table as table

    def never(*args, **kwargs):
        raise AssertionError("the texels were read")

    monkeypatch.setattr(table, "load_image", never)
    shutil.copy(BAD / "assets" / "wide.png", tmp_path / "wide.png")
    with pytest.raises(ResourceLimitError) as err:
        parse_scene(scene_with(textures={"t": {"file": str(tmp_path / "wide.png")}}))
    assert err.value.key == "textures.t.file"
    assert "16400 x 2 pixels, above the limit of 16384 per side" in err.value.message


def test_sphere_map_rotation_is_refused_at_load():
    sphere = str(BAD / "assets" / "good.png")
    with pytest.raises(SceneError) as err:
        parse_scene({"camera": {}, "environment": {"file": sphere, "mapping": "sphere",
                                                   "rotate": 30.0}})
    assert err.value.key == "environment.rotate"
    assert "rotate does not apply to a sphere map" in err.value.message


def test_render_time_scene_errors_name_the_scene_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[camera]\n[[objects]]\nfile = "m.obj"\n')
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(SceneError) as err:
        texrender.render(load_scene(path))
    assert err.value.file == str(path)
    assert err.value.key == "objects[0].file"
    assert err.value.message.startswith(f"{tmp_path / 'm.obj'}:4: ")


# --- outputs: an unwritable path fails before any rendering ---------------------------------

@pytest.fixture
def no_render(monkeypatch):
    """Fail the test if the pipeline starts."""
    import texrender.pipeline

    calls = []
    monkeypatch.setattr(texrender.pipeline, "run", lambda *a, **k: calls.append(a) or
                        pytest.fail("the pipeline ran"))
    return calls


@pytest.mark.parametrize("target, words", [
    ("file/out.exr", "cannot create the directory of"),       # the parent is a regular file
    ("dir", "it is a directory"),                              # the output is a directory
    ("out.tiff", "unknown extension '.tiff'"),
])
def test_unwritable_output_fails_before_rendering(tmp_path, no_render, target, words):
    (tmp_path / "file").write_text("not a directory")
    (tmp_path / "dir.exr").mkdir()
    target = target if target != "dir" else "dir.exr"
    r = run(SCENES / "example.toml", "-o", tmp_path / target)
    assert r.exit_code == 2
    assert words in r.stderr
    assert no_render == []


def test_unwritable_output_of_a_later_scene_fails_the_batch_before_any_render(tmp_path,
                                                                              no_render):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for stem in ("a", "b"):
        shutil.copy(SCENES / "example.toml", scenes / f"{stem}.toml")
    (tmp_path / "b").write_text("a file where the directory of b's output would go")
    r = run(scenes / "a.toml", scenes / "b.toml", "-o", tmp_path / "{stem}" / "x.exr")
    assert r.exit_code == 2
    assert f"cannot create the directory of {tmp_path / 'b' / 'x.exr'}" in r.stderr
    assert no_render == []
    assert list((tmp_path / "a").iterdir()) == []


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root may write into a read-only directory")
def test_read_only_directory_fails_before_rendering(tmp_path, no_render):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = run(SCENES / "example.toml", "-o", ro / "out.exr")
    finally:
        ro.chmod(0o755)
    assert r.exit_code == 2 and "is not writable" in r.stderr
    assert no_render == []


def test_usage_errors_name_the_option():
    with pytest.raises(UsageError, match="--aov 'normals': unknown AOV; did you mean 'normal'"):
        texrender.api.check_aov_names(["depth", "normals"])
