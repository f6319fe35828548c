"""The compile worker (texrender.shading.precompile) compiles what a render calls."""

import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import texrender
import texrender.pipeline as pipeline
from texrender.features import FULL_VARIANT
from texrender.shading import precompile

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["example", "showcase", "envmap_cube", "globe",
                                  "displacement"])
def test_the_worker_passes_the_types_a_render_passes(name, monkeypatch):
    # The worker compiles for shade_args' types; a render must call with the same ones, or
    # the worker's compile is not the one the render loads. Each scene at 32 pixels wide.
    seen = {}

    def spy(*args):
        seen["args"] = args

    monkeypatch.setattr(pipeline, "shade_image", spy)
    scene = texrender.load_scene(ROOT / "scenes" / f"{name}.toml",
                                 {"render.width": 32, "render.height": 18})
    texrender.render(scene)
    real = [numba.typeof(a) for a in seen["args"][:-1]]
    dummy = [numba.typeof(a) for a in precompile.shade_args(FULL_VARIANT)[:-1]]
    assert real == dummy
    assert seen["args"][-1] == texrender.features.kernel_variant(
        texrender.plan(scene).features)


def test_the_worker_compiles_the_variant_into_the_cache(tmp_path):
    # An empty cache: the worker process compiles the plain variant; a second process then
    # loads shade_rows from the cache instead of compiling it (no compile event for it).
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    subprocess.run([sys.executable, "-m", "texrender.shading.precompile", "plain"], env=env,
                   check=True, cwd=ROOT, timeout=600)
    probe = (
        "from numba.core import event\n"
        "names = []\n"
        "class L(event.Listener):\n"
        "    def on_start(self, e): names.append(e.data['dispatcher'].py_func.__name__)\n"
        "    def on_end(self, e): pass\n"
        "event.register('numba:compile', L())\n"
        "from texrender.features import ShadeVariant\n"
        "from texrender.shading import precompile\n"
        "precompile.compile_variant(ShadeVariant())\n"
        "print(' '.join(names))\n")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                         text=True, check=True, cwd=ROOT, timeout=600)
    assert "shade_rows" not in out.stdout.split()


def test_a_worker_is_started_only_on_a_cold_machine_with_cores_to_spare(monkeypatch):
    plan = texrender.plan(texrender.load_scene(ROOT / "scenes" / "example.toml"))
    compiled = set()
    monkeypatch.setattr("texrender.kernel_cache.is_compiled", lambda name: name in compiled)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.delenv(precompile.WORKER_ENV, raising=False)
    assert precompile.worth_starting(plan, None)
    assert precompile.worth_starting(plan, 2)
    assert not precompile.worth_starting(plan, 1)        # the user asked for one thread
    monkeypatch.setenv(precompile.WORKER_ENV, "0")
    assert not precompile.worth_starting(plan, None)     # turned off
    monkeypatch.delenv(precompile.WORKER_ENV)
    compiled.add("pipeline")                             # only the variant is left: the
    assert not precompile.worth_starting(plan, None)     # render has nothing to overlap
    compiled.clear()
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert not precompile.worth_starting(plan, None)


def test_a_failed_worker_leaves_the_render_to_compile(monkeypatch, tmp_path):
    # A worker that dies: the render waits for it, reports it, and shades all the same.
    def broken(variants):
        return precompile.Worker(subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"],
                                                  stderr=open(tmp_path / "err", "w+b")),
                                 variants[0].label(), open(tmp_path / "err", "rb"))

    monkeypatch.setattr(precompile, "worth_starting", lambda plan, threads: True)
    monkeypatch.setattr(precompile, "start", broken)
    scene = texrender.load_scene(ROOT / "scenes" / "example.toml",
                                 {"render.width": 32, "render.height": 18})
    result = texrender.render(scene)
    assert result.stats["compile"]["worker"]["ok"] is False
    assert "compile wait" in result.stats["passes"]
    assert float(result.alpha.max()) == 1.0


def test_compile_kernels_accounts_for_every_group_of_every_scene(tmp_path, monkeypatch,
                                                               exact_variants):
    # Two example scenes with different shading variants on a machine that has compiled
    # nothing (its markers in a new directory; numba's cache stays warm: the golden tests
    # compiled both variants): every kernel group of both is compiled by this process or by
    # the second one, and each is reported once.
    from texrender import api, kernel_cache

    monkeypatch.setattr(kernel_cache, "_MARKERS", tmp_path / "markers")
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    paths = [ROOT / "scenes" / "example.toml", ROOT / "scenes" / "filters.toml"]
    plans = [texrender.plan(texrender.load_scene(p)) for p in paths]
    groups = {label for p in plans for _, label in p.kernels()}
    assert len(groups) == 3  # the pipeline and two variants
    reports = api.compile_kernels(paths)
    reported = [g for r in reports for g in r.compiled + r.by_worker]
    assert sorted(reported) == sorted(groups)
    assert all(p.kernels_to_compile() == () for p in plans)


def test_a_failed_render_stops_its_worker_instead_of_waiting_for_it(monkeypatch, tmp_path):
    # The render fails before shading: its error must not wait for the worker's compile, so
    # the worker is killed (here one that would otherwise sleep for ten minutes).
    from texrender.errors import SceneError

    started = []

    def sleeper(variants):
        err = open(tmp_path / "err", "w+b")
        w = precompile.Worker(subprocess.Popen([sys.executable, "-c",
                                                "import time; time.sleep(600)"], stderr=err),
                              variants[0].label(), err)
        started.append(w)
        return w

    def fail(*args, **kwargs):
        raise SceneError("a texture is missing", file="x.toml", key="textures.t")

    monkeypatch.setattr(precompile, "worth_starting", lambda plan, threads: True)
    monkeypatch.setattr(precompile, "start", sleeper)
    monkeypatch.setattr(pipeline, "_run", fail)
    scene = texrender.load_scene(ROOT / "scenes" / "example.toml")
    with pytest.raises(SceneError, match="a texture is missing"):
        texrender.render(scene)
    assert started and started[0].proc.returncode is not None  # killed, not waited out
    assert started[0].ok is False
