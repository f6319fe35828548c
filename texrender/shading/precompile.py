"""Compile a shading variant in a second process while the first render does everything else.

On a machine whose numba cache has neither the pipeline's kernels nor the scene's shading
variant, a first render compiles both, one after the other, on one core (numba compiles under
a global lock). :func:`start` runs ``python -m texrender.shading.precompile SWITCHES...`` beside
it instead: that process calls the shading kernel for the variant on a 1x1 image with no
fragments, which types and compiles every function of the variant and writes them to the disk
cache; meanwhile the render loads textures and geometry and compiles and runs the raster and
shadow passes. Before its shading pass the render waits for the worker (:meth:`Worker.wait`)
and then loads the variant from the cache. On two cores the first render of the peer scene S1
takes the longer of the two compiles instead of their sum (bench/bench_compile.py).

The worker's arguments have the types of a real render's (:func:`shade_args`; a test checks
them against renders of the example scenes), so what it compiles is what the render calls. If
the worker fails, the render compiles the variant itself, as without one.
``TEXRENDER_COMPILE_WORKER=0`` turns the worker off.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

WORKER_ENV = "TEXRENDER_COMPILE_WORKER"


def shade_args(variant) -> tuple:
    """shade_image's arguments (the variant last) for a 1x1 image without fragments: every
    array of the dtype and rank a render passes (texrender.pipeline), none of its size."""
    from texrender.pipeline import _shade_scratch, no_bvh, no_environment
    from texrender.raster.rasterizer import sample_offsets
    from texrender.scene.model import Material, RenderSettings
    from texrender.shading import shadows, tables
    from texrender.shading.records import Geometry, Outputs, Shadows, Textures
    from texrender.textures.table import INFO_SIZE

    f32, i32 = np.float32, np.int32
    ids = np.full((1, 1, 1), -1, dtype=i32)
    geom = Geometry(np.zeros((3, 3), f32), np.zeros((3, 3), f32), np.zeros((1, 3, 2), f32),
                    np.zeros((1, 3), i32), np.zeros(1, i32), np.zeros((3, 4), f32))
    mats = tables.material_tables([Material(name="m")], {}.__getitem__)
    tex = Textures(np.zeros(4, f32), np.zeros((1, INFO_SIZE), np.int64))
    shadow = Shadows(np.zeros(1, f32), np.zeros((1, shadows.SH_SIZE), np.float64), *no_bvh(),
                     1e-6)
    # The AOV buffers' ranks: beauty (H, W, 3), alpha (H, W), depth (H, W), normal ...
    rank = (3, 2, 2, 3, 3, 3, 3, 2, 3, 3, 3, 3, 2, 3, 3, 2)
    out = Outputs(*(np.zeros((1,) * r, f32) for r in rank))
    return (ids, sample_offsets(1), np.zeros((6, 3), np.float64), geom, mats,
            tables.light_table(()), tex, tables.render_params(RenderSettings()), shadow,
            no_environment(), 0, out, _shade_scratch(1, 1, 1, 0), variant)


def compile_variant(variant) -> None:
    """Compile (or load) the shading kernel of ``variant``: one call on an empty image."""
    from texrender.shading.kernel import shade_image

    shade_image(*shade_args(variant))


class Worker:
    """A compile worker process; :meth:`wait` returns when it is done (or has failed)."""

    def __init__(self, proc: subprocess.Popen, label: str, err):
        self.proc = proc
        self.label = label
        self.started = time.perf_counter()
        self.seconds = None  # its wall time, once waited for
        self.ok = None
        self.error = ""
        self._err = err  # its stderr, a temporary file (a pipe could fill and stall it)

    def stop(self) -> None:
        """Kill it (the render failed: nobody needs the variant now). Its cache writes are
        atomic renames under a lock the kill releases, so the cache stays whole."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.wait()

    def wait(self) -> bool:
        if self.ok is None:
            self.proc.wait()
            self.seconds = time.perf_counter() - self.started
            self.ok = self.proc.returncode == 0
            if not self.ok:
                self._err.seek(0)
                self.error = self._err.read().decode(errors="replace")[-2000:]
            self._err.close()
        return self.ok


def workers_allowed(threads: int | None = None) -> bool:
    """Whether a compile worker may run beside this process: workers are not turned off
    (WORKER_ENV), processes can share the cache safely (texrender.jit.SAVES_LOCKED), the
    machine has two cores or more, and the caller may use them (``threads`` is not 1)."""
    from texrender.jit import SAVES_LOCKED

    return (os.environ.get(WORKER_ENV, "1") != "0" and SAVES_LOCKED
            and (os.cpu_count() or 1) >= 2 and (threads is None or threads >= 2))


def worth_starting(plan, threads: int | None) -> bool:
    """A worker pays when it is allowed (:func:`workers_allowed`) and this machine has
    compiled neither the pipeline's kernels nor the plan's shading variant (then the two
    compiles overlap). Otherwise the render compiles alone."""
    if not workers_allowed(threads):
        return False
    from texrender.kernel_cache import is_compiled

    names = [name for name, _ in plan.kernels()]
    return not any(is_compiled(name) for name in names)


def _arg(variant) -> str:
    return ",".join(variant.switches()) or "plain"


def _variant(arg: str):
    from texrender.features import ShadeVariant

    return ShadeVariant(**{name: True for name in arg.split(",") if name != "plain"})


def start(variants, claim: bool = False) -> Worker:
    """Start compiling ``variants`` (ShadeVariants), in order, in a second Python process
    (the same interpreter and environment: the same numba cache directory). With ``claim``,
    it skips each variant another process has claimed (:func:`claim`)."""
    env = dict(os.environ, **{WORKER_ENV: "0"})
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen([sys.executable, "-m", "texrender.shading.precompile",
                             *(["--claim"] if claim else []), *map(_arg, variants)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                            env=env)
    return Worker(proc, "; ".join(v.label() for v in variants), err)


def _claims():
    from texrender.kernel_cache import CACHE_DIR

    return CACHE_DIR / "claims"


def clear_claims() -> None:
    """Forget every claim (before processes start sharing out a new list of variants)."""
    import shutil

    shutil.rmtree(_claims(), ignore_errors=True)
    _claims().mkdir(parents=True, exist_ok=True)


def claim(variant) -> bool:
    """Take ``variant`` for this process: True for the first process to ask since
    :func:`clear_claims` (an exclusive file create), False for every later one."""
    try:
        os.close(os.open(_claims() / variant.key(), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def compile_claimed(variants) -> list:
    """Compile each of ``variants`` that no other process has claimed, marking it compiled
    (kernel_cache); returns those it compiled. Two processes given the same list from
    opposite ends share it out without compiling a variant twice."""
    from texrender.kernel_cache import is_compiled, mark_compiled

    done = []
    for v in variants:
        if is_compiled(v.key()) or not claim(v):
            continue
        compile_variant(v)
        mark_compiled(v.key())
        done.append(v)
    return done


def main(argv: list[str]) -> int:
    """``python -m texrender.shading.precompile [--claim] VARIANT...``: each VARIANT its
    switches joined by commas, or ``plain``."""
    claimed = argv[:1] == ["--claim"]
    variants = [_variant(a) for a in argv[1 if claimed else 0:]]
    if claimed:
        compile_claimed(variants)
    else:
        for v in variants:
            compile_variant(v)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
