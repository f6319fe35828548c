"""Shading and shadow-pass times of two checkouts, measured side by side (A/B).

    git worktree add /tmp/base HEAD~3          # the checkout to compare against
    .venv/bin/python bench/ab_checkouts.py /tmp/base . --rounds 3 --repeats 7

Each round runs one worker process per checkout, alternating, so a slow spell of a shared VM
hits both alike. A worker imports texrender from its checkout (each checkout's numba cache is
keyed by its own source, so they do not disturb each other; the first round of a checkout
with a cold cache compiles), renders five variants interleaved ``--repeats`` times after a
warm-up, and prints the minimum pass times: the example scene without shadows, with hard and
with 5x5 PCF shadows (2048^2), and a mirror sphere in the courtyard map with and without its
reflection. Per-pixel figures are differences of minima divided by the pixels the feature
touches (533245 shadowed-scene pixels, 332316 reflective pixels at 1280x720).

``--cpu`` renders on one thread and reports the shading pass's thread CPU time instead of
its wall time: the time other tenants of a shared VM steal from a process is not its CPU
time, so on a busy day this figure drifts by a few percent where wall times drift by tens.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

VARIANTS = ("none", "hard", "pcf5", "env", "plain")
SHADOW_PIXELS = 533245  # covered pixels of the example scene (bench_targets.covered)
MIRROR_PIXELS = 332316  # reflective pixels of the mirror sphere (bench_targets)


def worker(root: Path, repeats: int, cpu: bool = False) -> None:
    sys.path[:0] = [str(root), str(root / "bench")]
    import time

    import bench_targets as B
    import texrender
    import texrender.pipeline
    from texrender.scene import parse_scene

    threads = None
    if cpu:  # the shading pass's CPU time, on the one (calling) thread
        threads = 1
        shade_image = texrender.pipeline.shade_image
        spent = []

        def timed(*args):
            start = time.thread_time()
            shade_image(*args)
            spent.append(time.thread_time() - start)

        texrender.pipeline.shade_image = timed

    from bench_scenes import mirror_sphere  # this bench's copy if the checkout has none

    def mirror(reflect: bool):
        return parse_scene(mirror_sphere(root, reflect))

    scenes = {"none": B.example(1),
              "hard": B.example(1, shadow={"technique": "hard", "resolution": 2048}),
              "pcf5": B.example(1, shadow={"technique": "pcf", "kernel": 5,
                                           "resolution": 2048}),
              "env": mirror(True), "plain": mirror(False)}
    for s in scenes.values():
        texrender.render(s, threads=threads)
    best: dict[str, dict[str, float]] = {k: {} for k in scenes}
    for _ in range(repeats):
        for k, s in scenes.items():
            passes = dict(texrender.render(s, threads=threads).stats["passes"])
            if cpu:
                passes["shade"] = spent[-1]
            for p, v in passes.items():
                best[k][p] = min(best[k].get(p, float("inf")), v * 1e3)
    print(json.dumps(best))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="first checkout (the base)")
    ap.add_argument("b", type=Path, help="second checkout")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--cpu", action="store_true",
                    help="one thread; the shading pass's CPU time, not its wall time")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.a.resolve(), args.repeats, args.cpu)
        return
    unit = "shade cpu" if args.cpu else "shade ms"
    print(f"{'checkout':<28} {unit + ': none':>14} {'hard':>7} {'pcf5':>7} {'env':>7} "
          f"{'plain':>7} {'shadow ms':>9} {'pcf5 ns/px':>10} {'env ns/px':>9}")
    for _ in range(args.rounds):
        for root in (args.a, args.b):
            out = subprocess.run([sys.executable, __file__, str(root), str(root), "--worker",
                                  "--repeats", str(args.repeats)] + ["--cpu"] * args.cpu,
                                 check=True,
                                 capture_output=True, text=True).stdout
            best = json.loads(out.strip().splitlines()[-1])
            shade = {k: best[k]["shade"] for k in VARIANTS}
            pcf = (shade["pcf5"] - shade["none"]) * 1e6 / SHADOW_PIXELS
            env = (shade["env"] - shade["plain"]) * 1e6 / MIRROR_PIXELS
            print(f"{str(root)[-28:]:<28} {shade['none']:14.1f} {shade['hard']:7.1f} "
                  f"{shade['pcf5']:7.1f} {shade['env']:7.1f} {shade['plain']:7.1f} "
                  f"{best['pcf5'].get('shadow:light0', 0.0):9.2f} {pcf:10.1f} {env:9.1f}")


if __name__ == "__main__":
    main()
