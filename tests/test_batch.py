"""Batch rendering (texrender.batch and the CLI over it): failures, --skip-existing, --jobs,
Dask, progress, and interrupted renders that leave nothing partial."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from click.testing import CliRunner

from texrender import batch
from texrender.batch import BatchOptions, make_jobs, run_batch
from texrender.errors import UsageError
from texrender_cli.main import cli

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "tests" / "bad_scenes" / "assets"
EXE = Path(sys.executable).with_name("texrender")

TEXTURED = """
[render]
width = 48
height = 32
ambient = [0.2, 0.2, 0.2]
aovs = ["depth"]
[camera]
eye = [0.0, 2.0, 3.0]
look_at = [0.0, 0.0, 0.0]
[textures.t]
file = "good.png"
filter = "trilinear"
[materials.m]
albedo = "t"
[[lights]]
type = "directional"
direction = [-1.0, -2.0, -1.0]
[[objects]]
mesh = "plane"
size = [3.0, 3.0]
material = "m"
[[objects]]
mesh = "sphere"
radius = 0.5
translate = [0.0, 0.5, 0.0]
material = "m"
"""

MESHED = """
[render]
width = 48
height = 32
[camera]
eye = [0.0, 3.0, 1.0]
look_at = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.5, 2.0, 0.5]
intensity = 4.0
[[objects]]
file = "quad.obj"
"""

PLAIN = """
[render]
width = 48
height = 32
samples = 4
[camera]
[[lights]]
type = "spot"
position = [0.0, 3.0, 2.0]
direction = [0.0, -1.0, -0.6]
[[objects]]
mesh = "torus"
rotate = [60.0, 0.0, 0.0]
"""


@pytest.fixture
def scenes(tmp_path):
    """Three small scenes: a.toml reads a texture, b.toml a mesh file, c.toml nothing."""
    d = tmp_path / "scenes"
    d.mkdir()
    shutil.copy(ASSETS / "good.png", d / "good.png")
    shutil.copy(ASSETS / "quad.obj", d / "quad.obj")
    (d / "a.toml").write_text(TEXTURED)
    (d / "b.toml").write_text(MESHED)
    (d / "c.toml").write_text(PLAIN)
    return d


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def pixels(path) -> np.ndarray:
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return buf.get_pixels(oiio.FLOAT)


def no_temp_files(directory: Path) -> bool:
    return not [p for p in directory.rglob("*") if ".tmp-" in p.name]


# --- failures and reporting -------------------------------------------------------------------

def test_failing_scene_in_the_middle_does_not_stop_the_batch(scenes, tmp_path):
    (scenes / "b.toml").write_text(MESHED.replace('file = "quad.obj"', 'file = "gone.obj"'))
    out = tmp_path / "out"
    jobs = make_jobs([scenes / n for n in ("a.toml", "b.toml", "c.toml")], [f"{out}/{{stem}}.exr"])
    report = run_batch(jobs)
    assert [r.status for r in report.results] == ["rendered", "failed", "rendered"]
    failed = report.failures[0]
    assert failed.scene == scenes / "b.toml" and failed.exit_code == 2
    assert failed.error.startswith(f"{scenes / 'b.toml'}: objects[0].file: file not found: ")
    assert report.exit_code == 2
    assert sorted(p.name for p in out.iterdir()) == ["a.exr", "c.exr"]
    assert report.results[0].outputs == (out / "a.exr",)
    assert set(report.results[0].stats["passes"]) >= {"raster", "shade", "write"}


def test_cli_batch_reports_every_failure_at_the_end_with_progress(scenes, tmp_path):
    (scenes / "a.toml").write_text(TEXTURED.replace("width = 48", "width = -1"))
    (scenes / "c.toml").write_text(PLAIN + "[[objects]]\nmesh = \"cube\"\nmaterial = \"x\"\n")
    out = tmp_path / "out"
    r = run(scenes / "a.toml", scenes / "b.toml", scenes / "c.toml", "-o", out / "{stem}.png")
    assert r.exit_code == 2
    err = r.stderr
    assert "texrender: [2/3] b.toml: rendered in" in err
    assert f"wrote {out / 'b.png'}" in err
    assert "texrender: 1 rendered, 0 skipped (up to date), 2 failed, of 3 scene(s)" in err
    tail = err.split("texrender: 2 of 3 scene(s) failed:\n", 1)[1].splitlines()
    assert tail == [f"  {scenes / 'a.toml'}: render.width: must be >= 1, got -1",
                    f'  {scenes / "c.toml"}: objects[1].material: unknown material "x"; '
                    "the scene defines no materials"]
    assert [p.name for p in out.iterdir()] == ["b.png"]


def test_a_render_failure_that_is_a_bug_exits_1_and_the_batch_goes_on(scenes, tmp_path,
                                                                       monkeypatch):
    import texrender.pipeline

    real = texrender.pipeline.run

    def flaky(scene, plan, **kw):
        if scene.path.name == "a.toml":
            raise ZeroDivisionError("boom")
        return real(scene, plan, **kw)

    monkeypatch.setattr(texrender.pipeline, "run", flaky)
    r = run(scenes / "a.toml", scenes / "c.toml", "-o", tmp_path / "{stem}.exr", "-q")
    assert r.exit_code == 1
    assert f"{scenes / 'a.toml'}: render failed: ZeroDivisionError: boom" in r.stderr
    assert (tmp_path / "c.exr").is_file() and not (tmp_path / "a.exr").exists()


def test_make_jobs_refuses_two_scenes_writing_one_file(scenes, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(scenes / "c.toml", other / "c.toml")
    with pytest.raises(UsageError, match="would both write"):
        make_jobs([scenes / "c.toml", other / "c.toml"], [str(tmp_path / "{stem}.exr")])
    with pytest.raises(UsageError, match="the only field is"):
        make_jobs([scenes / "c.toml"], [str(tmp_path / "{name}.exr")])


# --- --skip-existing ---------------------------------------------------------------------------

def _age(paths, seconds):
    """Move the modification times of ``paths`` ``seconds`` into the past (keeping their
    order)."""
    for p in paths:
        t = p.stat().st_mtime - seconds
        os.utime(p, (t, t))


def test_skip_existing_renders_nothing_the_second_time_and_rerenders_what_changed(
        scenes, tmp_path, monkeypatch):
    import texrender.pipeline

    out = tmp_path / "out"
    files = [scenes / n for n in ("a.toml", "b.toml", "c.toml")]
    _age(list(scenes.iterdir()), 100)  # the sources are older than any output
    jobs = make_jobs(files, [f"{out}/{{stem}}.exr", f"{out}/{{stem}}.png"])
    options = BatchOptions(skip_existing=True)
    first = run_batch(jobs, options)
    assert [r.status for r in first.results] == ["rendered"] * 3
    outputs = sorted(out.iterdir())
    stamps = {p: p.stat().st_mtime_ns for p in outputs}

    rendered = []
    real = texrender.pipeline.run
    monkeypatch.setattr(texrender.pipeline, "run",
                        lambda scene, plan, **kw: rendered.append(scene.path.name)
                        or real(scene, plan, **kw))
    second = run_batch(jobs, options)
    assert [r.status for r in second.results] == ["skipped"] * 3
    assert rendered == []
    assert {p: p.stat().st_mtime_ns for p in outputs} == stamps

    def everything():
        return [*scenes.iterdir(), *out.iterdir()]

    # A texture newer than the outputs re-renders the scene that reads it, and only that one.
    _age(everything(), 50)
    os.utime(scenes / "good.png")
    third = run_batch(jobs, options)
    assert [r.status for r in third.results] == ["rendered", "skipped", "skipped"]
    assert rendered == ["a.toml"]
    # So does a newer mesh file, an edited scene file, and a deleted output.
    _age(everything(), 50)
    os.utime(scenes / "quad.obj")
    os.utime(scenes / "c.toml")
    assert [r.status for r in run_batch(jobs, options).results] == [
        "skipped", "rendered", "rendered"]
    (out / "a.png").unlink()
    assert [r.status for r in run_batch(jobs, options).results] == [
        "rendered", "skipped", "skipped"]
    assert rendered == ["a.toml", "b.toml", "c.toml", "a.toml"]
    # Without the flag everything renders.
    assert [r.status for r in run_batch(jobs).results] == ["rendered"] * 3


def test_cli_skip_existing_says_what_it_skipped(scenes, tmp_path):
    out = tmp_path / "out"
    _age(list(scenes.iterdir()), 100)
    args = [scenes / "b.toml", scenes / "c.toml", "-o", out / "{stem}.exr", "--skip-existing"]
    assert run(*args).exit_code == 0
    r = run(*args)
    assert r.exit_code == 0
    assert "texrender: [1/2] b.toml: skipped, outputs are up to date" in r.stderr
    assert "texrender: 0 rendered, 2 skipped (up to date), 0 failed, of 2 scene(s)" in r.stderr


def test_referenced_files_cover_textures_meshes_samples_and_cube_faces(tmp_path):
    from texrender.scene import parse_scene

    for name in ("t.png", "s.png", "m.obj", "env_px.exr"):
        shutil.copy(ASSETS / ("quad.obj" if name.endswith(".obj") else "good.png"),
                    tmp_path / name)
    scene = parse_scene({
        "camera": {},
        "textures": {"t": {"file": str(tmp_path / "t.png")},
                     "s": {"synth": {"sample": str(tmp_path / "s.png"), "size": [8, 8]}}},
        "objects": [{"file": str(tmp_path / "m.obj")}, {"file": str(tmp_path / "m.obj")}],
        "environment": {"file": str(tmp_path / "env_{face}.exr"), "mapping": "cube"},
    })
    assert batch.referenced_files(scene) == [
        tmp_path / "t.png", tmp_path / "s.png", tmp_path / "m.obj",
        *[tmp_path / f"env_{f}.exr" for f in ("px", "nx", "py", "ny", "pz", "nz")]]


# --- --jobs: parallel processes ---------------------------------------------------------------

def test_jobs_2_gives_bit_identical_images_to_serial(scenes, tmp_path):
    files = [scenes / n for n in ("a.toml", "b.toml", "c.toml")]
    serial = make_jobs(files, [f"{tmp_path}/serial/{{stem}}.exr"])
    parallel = make_jobs(files, [f"{tmp_path}/parallel/{{stem}}.exr"])
    options = BatchOptions(half=False, aovs=("normal", "uv"))
    a = run_batch(serial, options)
    events = []
    b = run_batch(parallel, options, workers=2,
                  on_event=lambda kind, i, job, payload: events.append((kind, i)))
    assert [r.status for r in a.results] == [r.status for r in b.results] == ["rendered"] * 3
    assert [r.scene for r in b.results] == files  # in the order given
    assert sorted(e for e in events if e[0] == "done") == [("done", 0), ("done", 1), ("done", 2)]
    for stem in ("a", "b", "c"):
        pa = pixels(tmp_path / "serial" / f"{stem}.exr")
        pb = pixels(tmp_path / "parallel" / f"{stem}.exr")
        assert pa.shape[:2] == (32, 48)
        assert pa.tobytes() == pb.tobytes()
        assert np.isfinite(pa).all() and pa[..., :3].max() > 0.0
    assert b.results[0].stats["threads"] == batch.threads_per_worker(2)


def test_cli_jobs_2_continues_past_a_failure(scenes, tmp_path):
    (scenes / "b.toml").write_text("[camera]\nfov = 'wide'\n")
    r = run(scenes / "a.toml", scenes / "b.toml", scenes / "c.toml", "-o",
            tmp_path / "{stem}.exr", "--jobs", "2", "--threads", "1")
    assert r.exit_code == 2
    assert sorted(p.name for p in tmp_path.glob("*.exr")) == ["a.exr", "c.exr"]
    assert "1 of 3 scene(s) failed" in r.stderr and "camera.fov" in r.stderr


def test_threads_per_worker_shares_the_cores():
    cores = os.cpu_count() or 1
    assert batch.threads_per_worker(1) == cores
    assert batch.threads_per_worker(cores * 4) == 1
    assert batch.threads_per_worker(3, threads=5) == 5


# --- Dask ----------------------------------------------------------------------------------

def test_scheduler_without_dask_is_a_clear_usage_error(scenes, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    r = run(scenes / "c.toml", "-o", tmp_path / "c.exr", "--scheduler", "tcp://127.0.0.1:8786")
    assert r.exit_code == 2
    assert "--scheduler needs Dask: pip install 'texrender[dask]'" in r.stderr
    assert not (tmp_path / "c.exr").exists()


def test_dask_local_cluster_renders_the_batch_like_serial(scenes, tmp_path):
    distributed = pytest.importorskip("distributed")
    files = [scenes / n for n in ("a.toml", "b.toml", "c.toml")]
    (scenes / "bad.toml").write_text("[render]\nwidth = 0\n[camera]\n")
    serial = run_batch(make_jobs(files, [f"{tmp_path}/serial/{{stem}}.exr"]))
    assert [r.status for r in serial.results] == ["rendered"] * 3
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        r = run(*files, scenes / "bad.toml", "-o", tmp_path / "dask" / "{stem}.exr",
                "--scheduler", cluster.scheduler_address)
    assert r.exit_code == 2
    assert "3 rendered, 0 skipped (up to date), 1 failed, of 4 scene(s)" in r.stderr
    assert f"{scenes / 'bad.toml'}: render.width: must be >= 1, got 0" in r.stderr
    for stem in ("a", "b", "c"):
        assert pixels(tmp_path / "dask" / f"{stem}.exr").tobytes() == \
            pixels(tmp_path / "serial" / f"{stem}.exr").tobytes()
    assert not (tmp_path / "dask" / "bad.exr").exists()


# --- interrupts: temporary files removed, earlier outputs intact ------------------------------

def test_sigterm_during_a_write_removes_the_temp_file_and_exits_143(scenes, tmp_path,
                                                                     monkeypatch):
    import texrender.output.writers as writers

    out = tmp_path / "c.exr"
    out.write_bytes(b"an earlier render")
    seen = []

    def write_then_terminated(path, spec, pixels):
        Path(path).write_bytes(b"half an image")  # what a write leaves when cut short
        seen.append(Path(path))
        os.kill(os.getpid(), signal.SIGTERM)      # the handler raises here
        time.sleep(5)
        pytest.fail("SIGTERM did not interrupt the write")

    monkeypatch.setattr(writers, "_write_image", write_then_terminated)
    previous = signal.getsignal(signal.SIGTERM)
    r = run(scenes / "c.toml", "-o", out)
    assert r.exit_code == 143
    assert "texrender: terminated" in r.stderr
    assert len(seen) == 1 and seen[0].parent == tmp_path and ".tmp-" in seen[0].name
    assert not seen[0].exists()
    assert out.read_bytes() == b"an earlier render"
    assert signal.getsignal(signal.SIGTERM) is previous  # the CLI put the old handler back


def big_scene(path: Path) -> Path:
    """The example scene at 2560 x 1440 with 8 samples: a few seconds of raster and shading."""
    text = (ROOT / "scenes" / "example.toml").read_text()
    for old, new in (("width = 1280", "width = 2560"), ("height = 720", "height = 1440"),
                     ("samples = 4 ", "samples = 8 ")):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    return path


def _default_sigint():
    # A shell starts background jobs with SIGINT ignored, and Python keeps an ignored SIGINT
    # ignored: run from such a job (a CI runner, `.ci/run &`) the child would never see it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _signal_mid_render(args, sig, marker, cwd):
    """Start ``texrender args`` (SIGINT at its default, as from a terminal), send ``sig``
    once ``marker`` appears on stderr."""
    proc = subprocess.Popen([str(EXE), *map(str, args), "--progress"], cwd=cwd,
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            preexec_fn=_default_sigint)
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if marker in line:
                proc.send_signal(sig)
                break
        rest = proc.stderr.read()
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return code, "".join(seen) + rest


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"),
                                              (signal.SIGINT, 130, "interrupted")])
def test_signal_mid_batch_keeps_earlier_outputs_and_leaves_nothing_partial(
        scenes, tmp_path, sig, code, word):
    out = tmp_path / "out"
    out.mkdir()
    big_scene(scenes / "big.toml")
    (out / "big.exr").write_bytes(b"an earlier render of big")
    got, err = _signal_mid_render([scenes / "c.toml", scenes / "big.toml", "-o",
                                   out / "{stem}.exr", "-o", out / "{stem}.png"],
                                  sig, "[2/2] big.toml: raster", tmp_path)
    assert got == code, err
    assert f"texrender: {word}" in err
    assert "texrender: [1/2] c.toml: rendered in" in err
    assert pixels(out / "c.exr").shape == (32, 48, 4)  # the first scene: complete
    assert (out / "big.exr").read_bytes() == b"an earlier render of big"
    assert sorted(p.name for p in out.iterdir()) == ["big.exr", "c.exr", "c.png"]
    assert no_temp_files(tmp_path)


def test_sigterm_stops_parallel_workers_and_leaves_nothing_partial(scenes, tmp_path):
    out = tmp_path / "out"
    bigs = [big_scene(scenes / f"big{i}.toml") for i in (1, 2, 3)]
    got, err = _signal_mid_render([*bigs, "-o", out / "{stem}.exr", "--jobs", "2",
                                   "--threads", "1"], signal.SIGTERM, ": raster", tmp_path)
    assert got == 143, err
    assert "texrender: terminated" in err
    assert no_temp_files(tmp_path)
    assert [p for p in out.iterdir()] == []  # nothing finished, nothing partial
