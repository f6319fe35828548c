"""texrender against the moderngl peer of ../shared/peers: warm render times, interleaved.

    PEER_VENV=~/.cache/texrender-peer-venv .venv/bin/python bench/bench_peers.py
    .venv/bin/python bench/bench_peers.py --scenes s1 --rounds 5 --repeats 5

The peer (a small OpenGL 3.3 program on Mesa's llvmpipe, the same cores; set it up once with
``../shared/peers/setup.sh``) prints the median of its warm render calls (shadow pass, main
pass, MSAA resolve, read-back). texrender's figure is the median wall time of
``texrender.render()`` on the same scene file (``../shared/peers/s1.toml``, ``s2.toml``)
after a warm-up render, in this process. Each round runs the peer, then texrender, so that
load from other tenants of a shared VM hits both alike; the ratio is texrender / peer per
round, and the summary gives the median ratio over the rounds. Without ``$PEER_VENV`` (or the
peer's files) only texrender's times are printed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import texrender  # noqa: E402

PEERS = ROOT.parent / "shared" / "peers"
PEER_ARGS = {"s1": ["--pcf", "1"], "s2": []}  # S1's peer with its PCF, as SCENES.md compares


def peer_median(venv: Path, scene: str, repeats: int) -> float:
    out = subprocess.run([str(venv / "bin" / "python"), "moderngl_peer.py", scene,
                          "--repeats", str(repeats), *PEER_ARGS[scene]], cwd=PEERS,
                         check=True, capture_output=True, text=True)
    line = [l for l in out.stdout.splitlines() if l.startswith("{")][-1]
    return float(json.loads(line)["render_median_s"])


def texrender_median(scene, repeats: int, threads: int | None) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        texrender.render(scene, threads=threads)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", choices=sorted(PEER_ARGS), default=["s1", "s2"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, help="texrender threads (default: all)")
    args = ap.parse_args()
    venv = Path(os.environ.get("PEER_VENV", Path.home() / ".cache" / "texrender-peer-venv"))
    have_peer = (venv / "bin" / "python").is_file() and (PEERS / "moderngl_peer.py").is_file()
    if not have_peer:
        print(f"no peer at {venv} (run ../shared/peers/setup.sh): texrender only")
    for name in args.scenes:
        scene = texrender.load_scene(PEERS / f"{name}.toml")
        texrender.render(scene, threads=args.threads)  # warm-up: kernels from the cache
        ratios = []
        for r in range(args.rounds):
            peer = peer_median(venv, name, args.repeats) if have_peer else None
            ours = texrender_median(scene, args.repeats, args.threads)
            line = f"{name} round {r + 1}: texrender {ours * 1e3:7.1f} ms"
            if peer is not None:
                ratios.append(ours / peer)
                line += f", peer {peer * 1e3:7.1f} ms, ratio {ours / peer:.2f}x"
            print(line, flush=True)
        if ratios:
            print(f"{name}: texrender / peer, median of {args.rounds} rounds: "
                  f"{statistics.median(ratios):.2f}x (range {min(ratios):.2f}-"
                  f"{max(ratios):.2f}x)")


if __name__ == "__main__":
    main()
