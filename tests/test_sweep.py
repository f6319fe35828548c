"""``texrender sweep``: the --vary parser, the cartesian product, the Pareto front, the image
errors, resumption and the report files of a tiny sweep, the presets and the command line."""

from __future__ import annotations

import csv
import json
import math
import re
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import texrender
from texrender import sweep
from texrender.errors import SceneError, UsageError
from texrender_cli.main import cli

TINY = """
[render]
width = 32
height = 24

[camera]
eye = [0.0, 2.0, 4.0]
look_at = [0.0, 0.3, 0.0]

[materials.m]
albedo = [0.8, 0.8, 0.8]

[[lights]]
type = "directional"
direction = [-1.0, -2.0, -1.0]
intensity = 3.0
shadow = { technique = "hard", resolution = 64 }

[[objects]]
mesh = "plane"
size = [4.0, 4.0]
material = "m"

[[objects]]
mesh = "sphere"
radius = 0.5
segments = [16, 8]
translate = [0.0, 0.5, 0.0]
material = "m"
"""

RAYTRACED = (("lights[0].shadow.technique", "raytraced"),)


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


class Spy:
    """texrender.render, counting calls; raises KeyboardInterrupt on call ``fail_at``."""

    def __init__(self, fail_at=None):
        self.calls = []
        self.fail_at = fail_at

    def __call__(self, scene, threads=None, progress=None):
        self.calls.append(scene)
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise KeyboardInterrupt
        return texrender.render(scene, threads=threads, progress=progress)


# ---------------------------------------------------------------- parsing

def test_split_values_only_at_top_level_commas():
    assert sweep.split_values("256, 512,1024") == ["256", "512", "1024"]
    assert sweep.split_values('[1, 2],"a,b",\'c,d\',{ x = 1, y = [2, 3] }, true') == [
        "[1, 2]", '"a,b"', "'c,d'", "{ x = 1, y = [2, 3] }", "true"]
    assert sweep.split_values(r'"say \"hi, there\"",x') == [r'"say \"hi, there\""', "x"]
    assert sweep.split_values("[[1, 2], [3, 4]],5") == ["[[1, 2], [3, 4]]", "5"]


@pytest.mark.parametrize("text, message", [
    ("1,,2", "value 2 is empty"),
    ("1,2,", "value 3 is empty"),
    ("[1, 2", "missing ']'"),
    ("1]", "unbalanced ']'"),
    ("[1}", "unbalanced '}'"),
    ('"abc', 'unterminated " string'),
])
def test_split_values_rejects_bad_lists(text, message):
    with pytest.raises(SceneError, match=re.escape(message)):
        sweep.split_values(text)


def test_parse_vary_reads_toml_values_like_set():
    axis = sweep.parse_vary("lights[0].shadow.resolution=256,512,1024")
    assert axis.name == "lights[0].shadow.resolution" and axis.short == "resolution"
    assert [s.overrides for s in axis.settings] == [
        (("lights[0].shadow.resolution", 256),), (("lights[0].shadow.resolution", 512),),
        (("lights[0].shadow.resolution", 1024),)]
    assert [s.label for s in axis.settings] == ["256", "512", "1024"]

    values = [s.overrides[0][1] for s in sweep.parse_vary(
        'x.y = 2.5, "pcf", vsm, true, false, [1, 2], [0.5, "a,b"], { texture = "t" }').settings]
    assert values == [2.5, "pcf", "vsm", True, False, [1, 2], [0.5, "a,b"], {"texture": "t"}]
    assert [type(v) for v in values[:5]] == [float, str, str, bool, bool]
    labels = [s.label for s in sweep.parse_vary('x.y="pcf",[1, 2],true').settings]
    assert labels == ["pcf", "[1, 2]", "true"]


def test_parse_vary_nested_and_quoted_paths_are_canonical():
    axis = sweep.parse_vary('textures."my tex".filter=nearest,sat')
    assert axis.name == 'textures."my tex".filter'
    assert sweep.parse_vary('lights[0]."shadow".kernel=3').name == "lights[0].shadow.kernel"
    assert sweep.parse_vary("camera.eye[1]=1,2").settings[1].overrides == (("camera.eye[1]", 2),)


@pytest.mark.parametrize("text, message", [
    ("lights[0].shadow.resolution", "is not KEY=VALUE"),
    ("=1,2", "empty key path"),
    ("lights[0.x=1", "invalid key path"),
    ("a..b=1", "invalid key path"),
    ("a.b=1,,2", "value 2 is empty"),
    ("a.b=[1,", "missing ']'"),
    ("a.b=[1, 2]x", "cannot parse the value of override 'a.b=[1, 2]x'"),
    ("a.b=1,2,1", "value 1 is given twice"),
])
def test_parse_vary_errors(text, message):
    with pytest.raises(SceneError, match=re.escape(message)):
        sweep.parse_vary(text)


def test_cartesian_product_order_overrides_and_defaults():
    a = sweep.Axis("a", (sweep.Setting("1", (("a", 1),)), sweep.Setting("2", (("a", 2),), True)))
    b = sweep.Axis("b", tuple(sweep.Setting(v, (("b", v),), v == "y") for v in "xyz"))
    points = sweep.cartesian([a, b])
    assert [p.labels for p in points] == [("1", "x"), ("1", "y"), ("1", "z"),
                                          ("2", "x"), ("2", "y"), ("2", "z")]
    assert points[4].overrides == (("a", 2), ("b", "y"))
    assert [p.default for p in points] == [False, False, False, False, True, False]
    assert points[0].label == "1 x" and sweep.Point(("anisotropic", ""), ()).label == "anisotropic"
    assert sweep.cartesian([]) == []
    with pytest.raises(UsageError, match="varied twice"):
        sweep.cartesian([a, a])


def test_aov_for_key():
    assert sweep.aov_for_key("lights[2].shadow.resolution") == "shadow"
    assert sweep.aov_for_key("lights[0].shadow") == "shadow"
    assert sweep.aov_for_key("lights[0].intensity") is None
    assert sweep.aov_for_key('textures."a b".max_anisotropy') == "albedo"
    assert sweep.aov_for_key("materials.wall.displacement.subdivisions") == "normal"
    assert sweep.aov_for_key("materials.wall.bump") == "normal"
    assert sweep.aov_for_key("materials.wall.shininess") is None
    assert sweep.aov_for_key("environment.file") is None
    assert sweep.aov_for_key("render.samples") is None


def test_parse_metric():
    assert sweep.parse_metric(None, ()) == "beauty.rmse"
    assert sweep.parse_metric(None, ("shadow", "normal")) == "shadow.rmse"
    assert sweep.parse_metric("shadow.over", ("shadow",)) == "shadow.over"
    for bad in ("normal.rmse", "beauty.psnr", "beauty", "shadow.flip"):
        with pytest.raises(UsageError):
            sweep.parse_metric(bad, ("shadow",))


# ---------------------------------------------------------------- Pareto front

def test_pareto_front_on_literal_points():
    pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.0, 3.0), (5.0, 1.0), (0.5, 9.0)]
    # (3, 4) is dominated by (2, 3); (5, 1) by (4, 1); the two (2, 3) tie and both stay.
    assert sweep.pareto_front(pts) == [0, 1, 3, 4, 6]
    assert sweep.pareto_front([]) == []
    assert sweep.pareto_front([(1.0, 1.0)]) == [0]
    assert sweep.pareto_front([(1.0, 2.0), (1.0, 1.0)]) == [1]  # same time, less error
    assert sweep.pareto_front([(1.0, math.inf), (2.0, 1.0), (math.nan, 0.0)]) == [1]


def test_front_gap_on_literal_points():
    pts = [(1.0, 4.0), (2.0, 1.0), (2.1, 1.02), (4.0, 2.0), (1.0, 4.2)]
    gaps = sweep.front_gap(pts)
    assert gaps[0] == 1.0 and gaps[1] == 1.0
    assert gaps[2] == pytest.approx(1.05)        # 5 % slower, 2 % worse than (2, 1)
    assert gaps[3] == pytest.approx(2.0)         # twice as slow and twice the error of (2, 1)
    assert gaps[4] == pytest.approx(1.05)        # same time as (1, 4), 5 % more error
    assert sweep.front_gap([(1.0, 0.0), (2.0, 0.1)]) == [1.0, math.inf]
    assert sweep.front_gap([(1.0, 0.0), (2.0, 0.0)]) == [1.0, 2.0]


# ---------------------------------------------------------------- image errors

def test_image_errors_and_downsample():
    ref = np.zeros((2, 2, 3))
    test = np.zeros((2, 2, 3))
    test[0, 0] = [0.3, 0.0, 0.0]
    test[1, 1] = [0.0, 0.005, 0.0]
    e = sweep.image_errors(ref, test, 0.01)
    assert e["rmse"] == pytest.approx(math.sqrt((0.09 + 0.000025) / 12))
    assert e["psnr"] == pytest.approx(20 * math.log10(1 / e["rmse"]))
    assert e["over"] == 0.25 and e["flip"] is None
    same = sweep.image_errors(ref, ref, 0.0)
    assert same["rmse"] == 0.0 and same["psnr"] is None and same["over"] == 0.0
    plane = np.arange(16, dtype=np.float64).reshape(4, 4)
    np.testing.assert_array_equal(sweep.downsample(plane, 2), [[2.5, 4.5], [10.5, 12.5]])
    with pytest.raises(texrender.errors.RenderError, match="NaN"):
        sweep.image_errors(ref, np.full((2, 2, 3), np.nan), 0.01)


# ---------------------------------------------------------------- a tiny sweep

def _expected(scene_file, overrides):
    r = texrender.render(texrender.api.with_aovs(
        texrender.load_scene(scene_file, overrides), ["shadow"]))
    return r.image.astype(np.float64), r.aovs["shadow"]["light0"].astype(np.float64)


def test_two_point_sweep_files_resume_and_extension(scene_file, tmp_path):
    out = tmp_path / "report"
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.resolution=32,64"),),
                           reference=RAYTRACED)
    spy = Spy()
    res = sweep.run_sweep(scene_file, spec, out, repeat=2, progress=None, render=spy)
    # warm-up + 2 reference runs, warm-up + 2 points x 2 runs
    assert len(spy.calls) == 8
    assert [(c.render.width, c.render.height) for c in spy.calls] == [(32, 18)] + [(32, 24)] * 2 \
        + [(32, 18)] + [(32, 24)] * 4
    assert res.rendered == ["32", "64"] and res.reused == []

    ref_img, ref_shadow = _expected(scene_file, dict(RAYTRACED))
    doc = json.loads((out / "results.json").read_text())
    assert doc["format"] == "texrender-sweep" and doc["aovs"] == ["shadow"]
    assert doc["shadow_lights"] == ["light0"] and doc["metric"] == "shadow.rmse"
    assert doc["scene_sha256"] == sweep.file_sha256(scene_file) and doc["pending"] == []
    assert doc["reference"]["runs"] == 2 and doc["reference"]["label"] == "reference"
    with open(out / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["label"] for r in table] == ["32", "64"]
    assert [r["lights[0].shadow.resolution"] for r in table] == ["32", "64"]
    for row, csv_row, resolution in zip(doc["points"], table, (32, 64)):
        img, shadow = _expected(scene_file, {"lights[0].shadow.resolution": resolution})
        rmse = math.sqrt(np.mean((img - ref_img) ** 2))
        shadow_rmse = math.sqrt(np.mean((shadow - ref_shadow) ** 2))
        over = np.mean(np.abs(img - ref_img).max(axis=2) > 0.01)
        assert rmse > 0 and shadow_rmse > 0
        assert row["errors"]["beauty"]["rmse"] == pytest.approx(rmse, rel=1e-9)
        assert row["errors"]["beauty"]["over"] == pytest.approx(over)
        assert row["errors"]["shadow"]["rmse"] == pytest.approx(shadow_rmse, rel=1e-9)
        assert float(csv_row["beauty_rmse"]) == pytest.approx(rmse, rel=1e-5)
        assert float(csv_row["shadow_rmse"]) == pytest.approx(shadow_rmse, rel=1e-5)
        assert row["overrides"] == [["lights[0].shadow.resolution", resolution]]
        assert row["runs"] == 2 and int(csv_row["runs"]) == 2
        t = row["total"]
        assert t["min"] <= t["median"] <= t["max"] and t["first"] in (t["min"], t["max"])
        assert float(csv_row["total_ms"]) == pytest.approx(t["median"] * 1e3, rel=1e-5)
        assert set(row["passes"]) >= {"raster", "shade", "shadow:light0"}
        assert row["memory_bytes"] == sum(row["memory"].values()) > 0
        assert row["memory"]["shadow_maps_bytes"] == resolution * resolution * 4
        assert row["width"] == 32 and row["height"] == 24
    # The scene itself sets resolution 64; the renderer's default (2048) is not swept.
    assert [r["scene"] for r in doc["points"]] == [False, True]
    assert [r["default"] for r in doc["points"]] == [False, False]
    front = sweep.pareto_front([(r["total"]["median"], r["errors"]["shadow"]["rmse"])
                                for r in doc["points"]])
    assert [i for i, r in enumerate(doc["points"]) if r["pareto"]] == front
    md = (out / "results.md").read_text()
    assert "| resolution |" in md and "| 32 |" in md and "| 64 |" in md
    assert "**front**" in md and "Reference: `lights[0].shadow.technique = \"raytraced\"`" in md

    # Second run: everything is in results.json, nothing renders.
    spy2 = Spy()
    again = sweep.run_sweep(scene_file, spec, out, repeat=2, render=spy2)
    assert spy2.calls == [] and again.rendered == [] and again.reused == ["32", "64"]
    doc2 = json.loads((out / "results.json").read_text())
    assert doc2["points"] == doc["points"]

    # One more value: only it renders (warm-up + 2 runs); the reference comes from disk.
    spy3 = Spy()
    spec3 = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.resolution=32,64,16"),),
                            reference=RAYTRACED)
    more = sweep.run_sweep(scene_file, spec3, out, repeat=2, render=spy3)
    assert len(spy3.calls) == 3 and more.rendered == ["16"] and more.reused == ["32", "64"]
    assert [r["label"] for r in more.rows] == ["32", "64", "16"]

    # --fresh renders everything again.
    spy4 = Spy()
    sweep.run_sweep(scene_file, spec, out, repeat=1, fresh=True, render=spy4)
    assert len(spy4.calls) == 1 + 1 + 1 + 2


def test_interrupted_sweep_keeps_finished_runs(scene_file, tmp_path):
    out = tmp_path / "report"
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.resolution=32,64"),),
                           reference=RAYTRACED)
    # Calls: warm-up, reference x 2, warm-up, round 1 (32, 64), round 2: 32 is interrupted.
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(scene_file, spec, out, repeat=2, render=Spy(fail_at=7))
    doc = json.loads((out / "results.json").read_text())
    assert doc["points"] == [] and [len(p["totals"]) for p in doc["pending"]] == [1, 1]
    spy = Spy()
    res = sweep.run_sweep(scene_file, spec, out, repeat=2, render=spy)
    assert len(spy.calls) == 1 + 2  # warm-up, then one more run of each point
    assert [r["runs"] for r in res.rows] == [2, 2] and res.document["pending"] == []


def test_reference_at_a_multiple_size_is_box_filtered(scene_file, tmp_path):
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.technique=hard"),),
                           reference=(("render.width", 64), ("render.height", 48)), aovs=())
    res = sweep.run_sweep(scene_file, spec, tmp_path / "r", repeat=1, plot=False)
    big = texrender.render(texrender.load_scene(scene_file, {"render.width": 64,
                                                             "render.height": 48}))
    small = texrender.render(texrender.load_scene(scene_file)).image.astype(np.float64)
    expected = math.sqrt(np.mean((sweep.downsample(big.image, 2) - small) ** 2))
    assert res.document["reference_factor"] == 2
    assert res.rows[0]["errors"]["beauty"]["rmse"] == pytest.approx(expected, rel=1e-9)

    bad = sweep.SweepSpec(axes=spec.axes, reference=(("render.width", 40),))
    spy = Spy()
    with pytest.raises(UsageError, match="integer multiple"):
        sweep.run_sweep(scene_file, bad, tmp_path / "r2", render=spy)
    assert spy.calls == []


def test_bad_keys_and_values_fail_before_rendering(scene_file, tmp_path):
    spy = Spy()
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[3].shadow.resolution=32,64"),))
    with pytest.raises(SceneError) as err:
        sweep.run_sweep(scene_file, spec, tmp_path / "a", render=spy)
    assert err.value.key == "lights[3]" and str(scene_file) in str(err.value)
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.resolution=32,abc"),))
    with pytest.raises(SceneError, match="expected an integer") as err:
        sweep.run_sweep(scene_file, spec, tmp_path / "b", render=spy)
    assert err.value.key == "lights[0].shadow.resolution"
    assert spy.calls == [] and not (tmp_path / "a").exists()


def test_plot_is_skipped_without_matplotlib(scene_file, tmp_path, monkeypatch):
    doc = {"points": [], "metric": "beauty.rmse"}
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    reason = sweep.write_plot(doc, tmp_path / "pareto.png")
    assert "matplotlib is not installed" in reason and not (tmp_path / "pareto.png").exists()


# ---------------------------------------------------------------- presets

def test_presets_pick_their_target_and_know_reference_and_aov(scene_file, tmp_path):
    scene = texrender.load_scene(scene_file)
    spec = sweep.preset("shadows", scene)
    points = spec.all_points()
    assert len(points) == 3 * 5 and spec.aovs == ("shadow",) and spec.reference == RAYTRACED
    assert [p.label for p in points if p.default] == ["pcf 2048"]
    assert points[0].overrides == (("lights[0].shadow.technique", "hard"),
                                   ("lights[0].shadow.resolution", 256))
    with pytest.raises(UsageError, match="no such light"):
        sweep.preset("shadows", scene, target="7")
    for name, message in (("textures", "textured albedo"), ("envmap", "no \\[environment\\]"),
                          ("displacement", "displacement table")):
        with pytest.raises(UsageError, match=message):
            sweep.preset(name, scene, work_dir=tmp_path)
    aa = sweep.preset("antialiasing", scene)
    points = aa.all_points()
    assert [p.label for p in points[:6]] == ["pixel 1", "pixel 2", "pixel 4", "pixel 8",
                                             "pixel 16", "pixel 32"]
    assert len(points) == 16 and points[6].label == "sample 2"  # 1 sample: once
    assert [p.label for p in points if p.default] == ["pixel 1"]
    assert aa.reference == (("render.shading", "sample"), ("render.samples", 256))
    assert aa.aovs == ()

    textured = texrender.load_scene(scene_file, {
        "textures.c.procedural": "checker", "materials.m.albedo": "c"})
    tex = sweep.preset("textures", textured)
    assert [p.label for p in tex.all_points()] == [
        "nearest", "bilinear", "trilinear", "sat", "anisotropic 2", "anisotropic 4",
        "anisotropic 8", "anisotropic 16"]
    assert [p.label for p in tex.all_points() if p.default] == ["bilinear"]
    assert tex.reference == (("render.width", 128), ("render.height", 96),
                             ("render.samples", 1), ("textures.c.filter", "sat"))
    assert tex.aovs == ("albedo",)

    displaced = texrender.load_scene(scene_file, {
        "textures.h.procedural": "checker", "materials.m.displacement": {"texture": "h"}})
    disp = sweep.preset("displacement", displaced)
    labels = [p.label for p in disp.all_points()]
    assert labels == ["bump", "vertices", "subdiv1", "subdiv2", "subdiv3", "subdiv4",
                      "edge8px", "edge4px", "edge2px", "edge1px"]
    assert disp.all_points()[0].overrides[0] == ("materials.m.displacement", None)
    assert disp.reference[0][1]["max_edge_pixels"] == 0.5 and disp.aovs == ("normal",)
    # The renderer's default (no tessellation key) is 4-pixel edges; "vertices" is level 0.
    assert [p.label for p in disp.all_points() if p.default] == ["edge4px"]
    assert disp.all_points()[1].overrides[0][1]["subdivisions"] == 0
    with pytest.raises(UsageError, match="unknown preset"):
        sweep.preset("speed", scene)


# ---------------------------------------------------------------- command line

def test_cli_end_to_end(scene_file, tmp_path):
    out = tmp_path / "rep"
    args = ["sweep", str(scene_file), "--set", 'lights[0].shadow.technique="pcf"',
            "--vary", "lights[0].shadow.kernel=1,5", "--reference",
            'lights[0].shadow.technique="raytraced"', "-o", str(out), "--repeat", "1",
            "--size", "16x12"]
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "2 point(s) rendered, 0 reused" in res.output
    assert "[1/2] 1:" in res.output and "[2/2] 5:" in res.output
    doc = json.loads((out / "results.json").read_text())
    assert [r["label"] for r in doc["points"]] == ["1", "5"]
    assert [r["default"] for r in doc["points"]] == [True, False]  # kernel 1 is pcf's default
    assert doc["base_overrides"] == [["lights[0].shadow.technique", "pcf"],
                                     ["render.width", 16], ["render.height", 12]]
    assert [(r["width"], r["height"]) for r in doc["points"]] == [(16, 12), (16, 12)]
    for name in ("results.csv", "results.md"):
        assert (out / name).stat().st_size > 0
    if _has_matplotlib():
        assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    leftovers = [p.name for p in out.iterdir() if ".tmp-" in p.name]
    assert leftovers == []

    again = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert again.exit_code == 0 and "0 point(s) rendered, 2 reused" in again.output

    bad = CliRunner().invoke(cli, ["sweep", str(scene_file), "--vary",
                                   "lights[0].shadow.kernel=3,,5", "-o", str(out)])
    assert bad.exit_code == 2 and "value 2 is empty" in bad.output
    bad = CliRunner().invoke(cli, ["sweep", str(scene_file), "--vary",
                                   "lights[0].shadw.kernel=3", "-o", str(out)])
    assert bad.exit_code == 2 and "lights[0].shadw: unknown key 'shadw'" in bad.output
    none = CliRunner().invoke(cli, ["sweep", str(scene_file), "-o", str(out)])
    assert none.exit_code == 2 and "nothing to sweep" in none.output


def test_cli_default_reference_is_the_converged_render(scene_file, tmp_path):
    out = tmp_path / "rep"
    res = CliRunner().invoke(cli, ["sweep", str(scene_file), "--vary",
                                   "lights[0].shadow.resolution=64,128", "-o", str(out),
                                   "--repeat", "1", "--size", "16x12"],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "results.json").read_text())
    scene = texrender.load_scene(scene_file, {"render.width": 16, "render.height": 12})
    assert doc["reference"]["label"].startswith("converged")
    assert [tuple(o) for o in doc["reference"]["overrides"]] == list(
        sweep.converged_reference(scene))


def test_converged_reference_shades_every_sample_traces_shadows_and_box_filters():
    from texrender.scene import parse_scene

    camera = {"eye": [0, 3, 5]}
    scene = parse_scene({
        "render": {"width": 1280, "height": 720}, "camera": camera,
        "textures": {"a.b": {"procedural": "checker"}, "c": {"procedural": "checker"}},
        "materials": {"m": {"albedo": "c"}},
        "lights": [{"type": "directional", "direction": [0, -1, 0]},
                   {"type": "point", "position": [0, 2, 0], "shadow": {"technique": "none"}}],
        "objects": [{"mesh": "plane", "material": "m"}]})
    assert sweep.converged_reference(scene) == (
        ("render.shading", "sample"), ("render.samples", 256),
        ("lights[0].shadow.technique", "raytraced"),
        ('textures."a.b".filter', "sat"), ("textures.c.filter", "sat"))
    big = parse_scene({"render": {"width": 4096, "height": 4096}, "camera": camera,
                       "objects": [{"mesh": "plane"}]})
    assert sweep.converged_reference(big)[1] == ("render.samples", 16)  # 2**28 / 4096**2


def _has_matplotlib():
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def test_cold_runs_clear_the_environment_cache():
    from texrender.shading import envmap

    envmap._CACHE[("test-entry",)] = None
    sweep.clear_caches()
    assert envmap._CACHE == {}
