"""Issue 20's figures: error and time of render.shading = pixel | sample | adaptive.

    .venv/bin/python bench/bench_shading.py [--only floor,s1,s2] [--scale 0.25] [--repeats 3]

floor: a nearest-filtered checker floor receding to the horizon (the classic aliasing case),
RMSE against an 8x8 supersampled render (8x the size, one sample per pixel, box-filtered
down) and against texrender's converged render (sample, 256 samples): ``sample`` at 16
samples against ``pixel`` at 16, and ``sample`` at 64 against 16.
s1, s2: the peer scenes (../shared/peers), their error against texrender's converged render
(``shading = "sample"``, 256 samples, ray-traced shadows) in RMSE and mean LDR-FLIP, and the
median warm ``render()`` time; with the OpenGL peer's image where the peer writes it
($PEER_OUT, else <tmp>/texrender-peers, by bench/bench_peers.py) its error against the same
converged render too. ``--scale``
shrinks the images (1: the scenes' 1280x720) for a quick look.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import texrender  # noqa: E402
from texrender.scene import parse_scene  # noqa: E402
from texrender.sweep import downsample, image_errors  # noqa: E402

PEERS = ROOT.parent / "shared" / "peers"
# Where the peer writes its images ($PEER_OUT, else the temporary directory: peers/scenes.py).
PEER_OUT = Path(os.environ.get("PEER_OUT", Path(tempfile.gettempdir()) / "texrender-peers"))
PEER_IMAGES = {"s1": "moderngl-msaa4-sm2048-pcf1_s1.exr", "s2": "moderngl-msaa4_s2.exr"}


def floor_scene(width, height, samples=1, shading="pixel"):
    return parse_scene({
        "render": {"width": width, "height": height, "samples": samples, "shading": shading,
                   "ambient": [0.1, 0.1, 0.1]},
        "camera": {"eye": [0.0, 1.0, 0.0], "look_at": [0.0, 0.55, -10.0], "fov": 50.0,
                   "far": 1000.0},
        "textures": {"checker": {"procedural": "checker", "size": [1024, 1024],
                                 "checks": [8, 8], "filter": "nearest",
                                 "colors": [[0.9, 0.9, 0.9], [0.1, 0.1, 0.1]],
                                 "colorspace": "linear"}},
        "materials": {"ground": {"albedo": {"texture": "checker", "scale": [25.0, 25.0]}}},
        "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.2], "intensity": 2.5}],
        "objects": [{"mesh": "plane", "size": [400.0, 400.0], "material": "ground"}],
    })


def timed(scene, repeats):
    result = texrender.render(scene)  # warm-up: kernels from the cache
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = texrender.render(scene)
        times.append(time.perf_counter() - t0)
    return result, statistics.median(times)


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)))


def floor(args) -> None:
    w, h = max(16, int(320 * args.scale * 4)) // 4, max(9, int(180 * args.scale * 4)) // 4
    ss = downsample(texrender.render(floor_scene(8 * w, 8 * h)).image, 8)
    exact = texrender.render(floor_scene(w, h, 256, "sample")).image
    print(f"floor {w}x{h}; references: 8x8 supersampled ({8 * w}x{8 * h} at 1 sample, "
          "box-filtered), and texrender's converged render (sample, 256 samples)")
    print(f"  the 8x8 reference itself is off the converged one by RMSE {rmse(ss, exact):.5f} "
          "(the checks shrink without bound towards the horizon)")
    err = {}
    for mode in ("pixel", "sample", "adaptive"):
        for s in (1, 4, 16, 64):
            r, t = timed(floor_scene(w, h, s, mode), args.repeats)
            err[mode, s] = (rmse(r.image, ss), rmse(r.image, exact))
            extra = r.stats["shading"].get("refined_pixels")
            print(f"  {mode:8s} {s:3d} samples: RMSE {err[mode, s][0]:.5f} (8x8), "
                  f"{err[mode, s][1]:.5f} (converged)  {t * 1e3:8.1f} ms"
                  + (f"  ({extra} pixels re-shaded)" if extra is not None else ""))
    for k, ref in enumerate(("8x8", "converged")):
        print(f"  against the {ref} reference: sample/pixel RMSE at 16 samples "
              f"{err['sample', 16][k] / err['pixel', 16][k]:.3f}x (target <= 0.35x), sample "
              f"64/16 samples {err['sample', 64][k] / err['sample', 16][k]:.3f}x "
              "(target <= 0.6x)")


def load(name, scale, **over):
    base = texrender.load_scene(PEERS / f"{name}.toml")
    size = {"render.width": max(16, int(base.render.width * scale)),
            "render.height": max(9, int(base.render.height * scale))}
    return texrender.load_scene(PEERS / f"{name}.toml", {**size, "render.aovs": [], **over})


def peer_scene(name, args) -> None:
    exact = {"render.shading": "sample", "render.samples": 256}
    if name == "s1":
        exact["lights[0].shadow"] = {"technique": "raytraced"}
    t0 = time.perf_counter()
    ref = texrender.render(load(name, args.scale, **exact)).image
    print(f"{name}: converged render ({exact}) in {time.perf_counter() - t0:.1f} s")

    def report(label, image, seconds=None):
        e = image_errors(ref, image, 0.05, (np.clip(ref, 0, 1), np.clip(image, 0, 1)))
        flip = f"{e['flip']:.4f}" if e["flip"] is not None else "-"
        t = f"{seconds * 1e3:8.1f} ms" if seconds is not None else " " * 11
        print(f"  {label:28s} RMSE {e['rmse']:.5f}  FLIP {flip}  {t}")
        return e

    default, t = timed(load(name, args.scale), args.repeats)
    report("default settings", default.image, t)
    errors = {}
    for mode in ("pixel", "sample", "adaptive"):
        r, t = timed(load(name, args.scale, **{"render.shading": mode, "render.samples": 16}),
                     args.repeats)
        errors[mode] = (report(f"{mode}, 16 samples", r.image, t), t)
    peer = PEER_OUT / PEER_IMAGES[name]
    if peer.exists() and args.scale == 1.0:
        from texrender.golden import read_image

        img = read_image(peer)
        report("OpenGL peer (its last image)", np.stack([img[c] for c in "RGB"], axis=2))
    (ep, _), (es, ts), (ea, ta) = errors["pixel"], errors["sample"], errors["adaptive"]
    print(f"  pixel/sample RMSE at 16 samples: {ep['rmse'] / es['rmse']:.2f}x; adaptive/sample: "
          f"time {ta / ts:.2f}x, RMSE {ea['rmse'] / es['rmse']:.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="floor,s1,s2")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for part in args.only.split(","):
        floor(args) if part == "floor" else peer_scene(part, args)


if __name__ == "__main__":
    main()
