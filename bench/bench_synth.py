"""Texture synthesis timings: the 30 s target case, window size vs time, grey vs RGB, threads.

    .venv/bin/python bench/bench_synth.py                  # everything (about two minutes)
    .venv/bin/python bench/bench_synth.py --quick          # the target case only
    .venv/bin/python bench/bench_synth.py --images out/    # also write the textures made

The samples are scenes/assets/*_64.png (made by ``scenes/assets/make_samples.py``): 64x64
texels of each photo, so a brick is ~8x15 texels and fits an 11x11 window. The RGB sample
stacks the brick, grass and gravel samples as R, G, B.

Each figure is the median of ``--repeats`` runs in one process after a warm-up that loads the
cached kernels; "cpu" is the process CPU time, which other processes on a shared VM disturb
less than the wall time. "cold" runs one synthesis in a fresh process with an empty numba cache
(compile included). Shared 2-core VMs are noisy: compare figures from one run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from texrender.jit import set_threads  # noqa: E402
from texrender.textures.image_io import load_image  # noqa: E402
from texrender.textures.synthesis import synthesize, write_texture  # noqa: E402

ASSETS = ROOT / "scenes" / "assets"
sys.path.insert(0, str(ASSETS))
from make_samples import PHOTOS, SIDE, make_sample  # noqa: E402


def load_samples() -> dict[str, np.ndarray]:
    samples = {}
    for name in PHOTOS:
        small = ASSETS / f"{name}_{SIDE}.png"
        samples[name] = (load_image(small).pixels if small.exists()
                         else make_sample(ASSETS / f"{name}.png"))
    samples["rgb"] = np.concatenate([samples[n] for n in PHOTOS], axis=2)
    return samples


def timed(sample, size, window, threads, repeats, seed=1):
    set_threads(threads)
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = synthesize(sample, size=size, window=window, seed=seed)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"wall_s": statistics.median(walls), "wall_min_s": min(walls),
            "wall_max_s": max(walls), "cpu_s": statistics.median(cpus)}, result


def cold_run() -> float:
    """Seconds for one 256x256 synthesis in a fresh process with an empty numba cache."""
    code = ("import time, numpy as np; t = time.perf_counter(); "
            "from texrender.textures.synthesis import synthesize; "
            "synthesize(np.random.default_rng(0).random((64, 64), dtype=np.float32), "
            "(256, 256), 11, seed=1); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                             capture_output=True, text=True, cwd=ROOT)
    return float(out.stdout.strip().splitlines()[-1])


def row(label, t):
    return f"| {label} | {t['wall_s']:.2f} ({t['wall_min_s']:.2f}-{t['wall_max_s']:.2f}) | " \
           f"{t['cpu_s']:.2f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the 30 s target case")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--images", type=Path, help="write the synthesized textures here")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()

    samples = load_samples()
    threads = set_threads(None)
    synthesize(samples["rgb"][:16, :16], size=(16, 16), window=5)  # load the cached kernels
    figures = {"threads": threads}
    lines = ["| case | wall s, median (min-max) | cpu s |", "|---|---|---|"]

    def run(key, label, sample, size=(256, 256), window=11, n_threads=threads):
        t, image = timed(sample, size, window, n_threads, args.repeats)
        figures[key] = t
        lines.append(row(label, t))
        if args.images is not None:
            args.images.mkdir(parents=True, exist_ok=True)
            write_texture(args.images / f"{key}.png", image)

    run("brick_256_w11", f"brick 64x64 -> 256x256, window 11, {threads} threads",
        samples["brick"])
    if not args.quick:
        run("brick_256_w11_1thread", "brick 64x64 -> 256x256, window 11, 1 thread",
            samples["brick"], n_threads=1)
        run("rgb_256_w11", "RGB 64x64 -> 256x256, window 11", samples["rgb"])
        for name in ("grass", "gravel"):
            run(f"{name}_256_w11", f"{name} 64x64 -> 256x256, window 11", samples[name])
        run("brick_512_w11", "brick 64x64 -> 512x512, window 11", samples["brick"],
            size=(512, 512))
        for window in (5, 7, 9, 11, 15, 21, 27):
            run(f"brick_256_w{window}", f"window {window} (brick 64x64 -> 256x256)",
                samples["brick"], window=window)
        figures["cold_s"] = cold_run()
        lines.append(f"| cold: fresh process, empty numba cache, 256x256 | "
                     f"{figures['cold_s']:.2f} | |")
    print(json.dumps(figures, indent=2) if args.json else "\n".join(lines))


if __name__ == "__main__":
    main()
