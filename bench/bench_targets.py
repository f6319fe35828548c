"""Every speed target the issues set, measured in full renders, against its target.

    .venv/bin/python bench/bench_targets.py            # all targets (about two minutes warm)
    .venv/bin/python bench/bench_targets.py --cold     # also: process start and cold compile
    .venv/bin/python bench/bench_targets.py --cold --doc docs/speed-targets.md --repeats 15

Each figure is a pass time from ``RenderResult.stats`` (median, and best, of ``--repeats``
renders in one process after a warm-up render, renders of the compared variants interleaved so
that a noisy neighbour hits both alike). Per-pixel costs are the difference between two variants
of the same scene divided by the pixels the feature touches: the median of the differences of
each round's back-to-back renders (robust to load that changes during the run), and as best
the difference of the two minimums. Shared 2-core VMs are noisy (+-15 %): compare figures
from one run.
"""

from __future__ import annotations

import argparse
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

import texrender  # noqa: E402
import texrender.api  # noqa: E402

EXAMPLE = ROOT / "scenes" / "example.toml"
SUN = {"type": "directional", "direction": [-1.0, -2.0, -1.0], "intensity": 3.0}


def example(samples=1, shadow=None, **extra):
    """The example scene (~10k triangles) with one directional light, 1280x720."""
    light = dict(SUN, shadow=shadow or {"technique": "none"})
    over = {"render.samples": samples, "render.aovs": [], "objects[1].segments": [100, 50],
            "lights": [light], "textures.checker.filter": "bilinear"}
    over.update(extra)
    return texrender.load_scene(EXAMPLE, over)


# Each section runs twice over the same renders: its figures with the median of the repeats,
# then (replaying the recorded renders) with the minimum, the figure least disturbed by other
# tenants of a shared VM. _EST is the estimator in force; _TAPE the recorded results.
_EST = [statistics.median]
_TAPE: list = []
_REPLAY: list = [None]  # None: record; else the index of the next recorded result


def _recorded(compute):
    if _REPLAY[0] is None:
        _TAPE.append(compute())
        return _TAPE[-1]
    _REPLAY[0] += 1
    return _TAPE[_REPLAY[0] - 1]


def interleaved(scenes: dict, repeats: int) -> dict:
    """name -> list of stats, renders interleaved round-robin after one warm-up each."""
    def run():
        for s in scenes.values():
            texrender.render(s)
        out = {k: [] for k in scenes}
        for _ in range(repeats):
            for k, s in scenes.items():
                out[k].append(texrender.render(s).stats)
        return out
    return _recorded(run)


def est(values) -> float:
    return _EST[0](list(values))


def added(with_, without, key):
    """What the first variant adds to pass ``key`` (ms): the median over rounds of the
    difference of that round's two renders, or, on the replay, the difference of the minimums."""
    if _EST[0] is statistics.median:
        return statistics.median(a["passes"].get(key, 0.0) - b["passes"].get(key, 0.0)
                                 for a, b in zip(with_, without)) * 1e3
    return med(with_, key) - med(without, key)


def med(stats_list, key):
    """The pass time ``key`` over the repeats (median, or minimum on the replay), ms."""
    return est(st["passes"].get(key, 0.0) for st in stats_list) * 1e3


def covered(scene) -> int:
    def run():
        r = texrender.render(texrender.api.with_aovs(scene, ["depth"]))
        d = r.aovs["depth"]
        return int(np.count_nonzero(d.reshape(d.shape[0], d.shape[1], -1)[..., 0] > 0))
    return _recorded(run)


def differing_pixels(a, b) -> int:
    """Pixels whose beauty differs between two variants: those the feature touches."""
    def run():
        ra, rb = texrender.render(a).image, texrender.render(b).image
        return int(np.count_nonzero(np.any(ra != rb, axis=2)))
    return _recorded(run)


ROWS: list[list] = []  # [section, name, median value, unit, target or None, met, best value]
_SECTION = [""]


def section(title):
    _SECTION[0] = title
    if _REPLAY[0] is None:
        print(title)


def _add(name, value, unit, target):
    if _REPLAY[0] is None:
        ROWS.append([_SECTION[0], name, value, unit, target,
                     None if target is None else value <= target, value])
        return
    match = next(r for r in ROWS if r[0] == _SECTION[0] and r[1] == name)
    match[6] = value
    tail = "" if target is None else f"target <= {target:g} {unit:<6} " + (
        "met" if match[5] else "MISSED")
    print(f"  {name:<58} {match[2]:9.2f} (best {value:9.2f}) {unit:<6} {tail}")


def info(name, value, unit):
    """A figure without a target of its own, shown next to the targets it explains."""
    _add(name, value, unit, None)


def row(name, value, unit, target):
    _add(name, value, unit, target)


def run_section(fn, repeats):
    """fn's figures by median, then by minimum over the same renders."""
    _REPLAY[0] = None
    _EST[0] = statistics.median
    start = len(_TAPE)
    fn(repeats)
    _REPLAY[0] = start
    _EST[0] = min
    fn(repeats)
    _REPLAY[0] = None
    _EST[0] = statistics.median


CORE = "issue 2, core (example scene, 1280x720, one directional light, no shadows)"


def core(repeats):
    section(CORE)
    s1, s4 = example(1), example(4)
    st = interleaved({"s1": s1, "s4": s4}, repeats)
    tris = st["s1"][0]["triangles"]
    row(f"raster, {tris} triangles, 1 sample", med(st["s1"], "raster"), "ms", 5)
    row("shade, Lambert + one bilinear texture, 1 sample", med(st["s1"], "shade"), "ms", 10)
    f1 = med(st["s1"], "raster") + med(st["s1"], "shade")
    f4 = med(st["s4"], "raster") + med(st["s4"], "shade")
    row("raster + shade, 4 samples / 1 sample", f4 / f1, "x", 2)


def core_big(repeats):
    """The million-triangle raster, measured after every other section: the memory its
    scene leaves behind slowed the next section's passes (the shadows' depth pass: 4.6 ms
    median alone, 5.1-6.2 ms after it). Its row joins the core section in the table."""
    section(CORE)
    from bench_passes import million_triangle_scene
    big = million_triangle_scene()
    st = interleaved({"big": big}, max(3, repeats // 2))
    row(f"raster, {st['big'][0]['triangles']} triangles, 1 sample", med(st["big"], "raster"),
        "ms", 25)


def filtering(repeats):
    section("issue 4, filtering (example floor with the 512^2 brick photo, uv x8: minified)")
    brick = str(ROOT / "scenes" / "assets" / "brick.png")
    scenes = {}
    for f in ("bilinear", "trilinear", "anisotropic"):
        scenes[f] = example(1, **{"textures.checker": {"file": brick, "filter": f},
                                  "materials.ground.albedo": {"texture": "checker",
                                                              "scale": [8.0, 8.0]}})
    st = interleaved(scenes, repeats)
    bil = med(st["bilinear"], "shade")
    print(f"  shade bilinear {bil:.2f} ms, trilinear {med(st['trilinear'], 'shade'):.2f} ms, "
          f"anisotropic {med(st['anisotropic'], 'shade'):.2f} ms")
    row("shade trilinear / bilinear", med(st["trilinear"], "shade") / bil, "x", 1.5)
    row("shade anisotropic / bilinear", med(st["anisotropic"], "shade") / bil, "x", 3)


def shadows(repeats):
    section("issue 5, shadows (example scene, directional light, 2048^2 map)")
    none = example(1)
    pcf = example(1, shadow={"technique": "pcf", "kernel": 5, "resolution": 2048})
    st = interleaved({"none": none, "pcf": pcf}, repeats)
    name = pcf.lights[0].name
    row(f"depth pass 2048^2, {st['pcf'][0]['triangles']} triangles (the depth raster)",
        est(s["shadow_depth_pass"][name] for s in st["pcf"]) * 1e3, "ms", 5)
    info(f"whole shadow pass (camera fit + depth raster), stats passes['shadow:{name}']",
         med(st["pcf"], f"shadow:{name}"), "ms")
    info("receivers pass (bounds of what the camera sees, for the fit)",
         med(st["pcf"], "receivers"), "ms")
    info("PCF block bounds (shadow_tiles), stats shadow_tile_bounds, within the shadow pass",
         est(s["shadow_tile_bounds"][name] for s in st["pcf"]) * 1e3, "ms")
    px = covered(pcf)
    extra = added(st["pcf"], st["none"], "shade") * 1e6 / px
    row(f"5x5 PCF, added shading time per covered pixel ({px} px)", extra, "ns", 15)


def envmap(repeats):
    section("issue 6, environment (a mirror sphere in the courtyard lat-long map, 1280x720, "
            "1 sample, no lights)")
    from bench_scenes import mirror_sphere

    from texrender.scene import parse_scene

    def mirror(reflect):
        return parse_scene(mirror_sphere(ROOT, reflect))

    with_env, without = mirror(True), mirror(False)
    st = interleaved({"env": with_env, "plain": without}, repeats)
    px = differing_pixels(with_env, without)
    extra = added(st["env"], st["plain"], "shade") * 1e6 / max(px, 1)
    row(f"mirror reflection, added shading time per reflective pixel ({px} px)", extra, "ns",
        15)


PEER_S1 = ROOT.parent / "shared" / "peers" / "s1.toml"


def _cold(cmd) -> float:
    """Seconds from process start to exit of ``cmd`` with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=dict(os.environ, NUMBA_CACHE_DIR=cache))
        return time.perf_counter() - t0


def process_figures():
    section("issues 2 and 19, process figures (1280x720)")
    exe = Path(sys.executable).with_name("texrender")
    showcase = ROOT / "scenes" / "showcase.toml"
    with tempfile.TemporaryDirectory() as out:
        cmd = [str(exe), str(showcase), "-o", f"{out}/s.exr", "-q"]
        subprocess.run(cmd, check=True)

        def warm():
            times = []
            for _ in range(5):
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True)
                times.append(time.perf_counter() - t0)
            return times

        cold_runs = [("showcase first render, empty cache, process start to image", cmd, 45)]
        if PEER_S1.is_file():
            cold_runs.insert(0, ("S1 (../shared/peers/s1.toml) first render, empty cache, "
                                 "process start to image",
                                 [str(exe), str(PEER_S1), "-o", f"{out}/s1.exr", "-q"], 20))
        cold_runs.append(("`texrender compile --all`, empty cache",
                          [str(exe), "compile", "--all"], 60))
        start = len(_TAPE)
        for replay in (None, start):
            _REPLAY[0] = replay
            _EST[0] = statistics.median if replay is None else min
            row("showcase process start to written image, warm cache", est(_recorded(warm)),
                "s", 0.6)
            for label, command, target in cold_runs:
                row(label, _recorded(lambda c=command: _cold(c)), "s", target)
        _REPLAY[0] = None
        _EST[0] = statistics.median


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--cold", action="store_true", help="also process start and cold compile")
    ap.add_argument("--only", choices=("core", "filtering", "shadows", "envmap"))
    ap.add_argument("--doc", type=Path, help="also write the table as Markdown (e.g. "
                    "docs/speed-targets.md)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "bench"))
    import numba
    print(f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads, "
          f"{os.cpu_count()} cpus; median (and best) of {args.repeats}")
    for name, fn in (("core", core), ("filtering", filtering), ("shadows", shadows),
                     ("envmap", envmap), ("core", core_big)):
        if args.only in (None, name):
            run_section(fn, args.repeats)
    if args.cold:
        process_figures()
    if args.doc:
        write_doc(args.doc, args)


def write_doc(path: Path, args) -> None:
    import numba

    from texrender.output import write_text
    from texrender.sweep import machine_info

    m = machine_info(numba.config.NUMBA_NUM_THREADS)
    lines = ["# Speed targets: measured", "",
             "Generated by `.venv/bin/python bench/bench_targets.py --cold --doc "
             f"docs/speed-targets.md --repeats {args.repeats}`; do not edit by hand.", "",
             f"Machine: {m['cpu']}, {m['logical_cores']} CPUs, numba {m['numba']}, "
             f"{m['threads']} threads; {args.repeats} renders of each variant, interleaved, "
             "in one process with a warm cache. *median* is the typical figure, *best* the "
             "minimum over the same renders: the figure least disturbed by the other tenants "
             "of a shared VM, whose timings swing by +-15 % and, on busy days, by +-50 %. "
             "A per-pixel cost is a difference of two variants: its median is the median of "
             "each round's difference of back-to-back renders, its best the difference of "
             "the minimums. The status goes by the median.",
             "", "| issue / setting | figure | median | best | target | |",
             "|---|---|---|---|---|---|"]
    order = list(dict.fromkeys(r[0] for r in ROWS))  # sections in order of first appearance
    for sec, name, value, unit, target, ok, best in sorted(ROWS, key=lambda r: order.index(r[0])):
        if target is None:
            lines.append(f"| {sec} | {name} | {value:.2f} {unit} | {best:.2f} {unit} | | "
                         "(for reference) |")
            continue
        status = "met" if ok else ("**missed** (met at best)" if best <= target
                                   else "**missed**")
        lines.append(f"| {sec} | {name} | {value:.2f} {unit} | {best:.2f} {unit} | "
                     f"<= {target:g} {unit} | {status} |")
    write_text(path, "\n".join(lines) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
