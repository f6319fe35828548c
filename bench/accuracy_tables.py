"""Accuracy against time for every `texrender sweep` preset; writes docs/accuracy-vs-time.md.

    .venv/bin/python bench/accuracy_tables.py            # all presets, a few minutes
    .venv/bin/python bench/accuracy_tables.py --resume   # reuse out/accuracy/*/results.json
    .venv/bin/python bench/accuracy_tables.py --only shadows,antialiasing --repeat 5
                                          # (keeps the doc's other presets' sections)

Each preset runs through ``texrender.sweep.run_sweep`` (what `texrender sweep --preset` runs)
on one example scene at 640x360; the reports go to out/accuracy/<preset>/ and the plots are
copied to docs/accuracy-vs-time/<preset>.png. For each preset the doc says where the renderer's
default (and the scene's own setting) sits on the Pareto front of time and the preset's error
metric, and whether it is on the front or within 5 % of it (docs/sweep.md defines the gap).
Shared 2-core VMs are noisy: the spread of the runs is in the tables; compare within a table.
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import texrender  # noqa: E402
from texrender import sweep  # noqa: E402
from texrender.output.writers import atomic_paths  # noqa: E402

DOC = ROOT / "docs" / "accuracy-vs-time.md"
PLOTS = ROOT / "docs" / "accuracy-vs-time"
OUT = ROOT / "out" / "accuracy"
SIZE = (640, 360)
# The scene each preset runs on, and why that scene.
RUNS = {
    "shadows": ("bump_cylinder", "one directional light with the default shadow settings, "
                "cylinders casting onto a floor"),
    "textures": ("synth", "a gravel floor receding to the horizon: strong, anisotropic "
                 "minification"),
    "envmap": ("envmap_latlong", "mirror, glossy and Fresnel spheres in a lat-long HDR "
               "courtyard, which is also the background"),
    "displacement": ("displacement", "a brick wall displaced by its own photo"),
    "antialiasing": ("showcase", "the showcase: many silhouettes, three shadowed lights"),
}
WITHIN = 1.05
# Why a default can lose to another setting: the mechanism, said when the default is off its
# front (the numbers beside it say by how much).
WHY = {
    "shadows": "Why: the reference is the exact visibility of a light without `light_size`, whose "
               "shadow edges are hard. PCF averages the depth compares over `kernel` x `kernel` "
               "texels, which widens every edge by about half the kernel: against a hard "
               "reference that blur is error, and a wider kernel costs more taps (which is why "
               "the default kernel is 1). What a wide PCF buys, edges that do not crawl from "
               "frame to frame, is not something a still image's RMSE can see.",
    "displacement": "Why: `vertices` (subdivisions = 0) moves only the mesh's own vertices, so "
                    "the surface is as coarse as the mesh and its normals are those of its "
                    "facets; a bump map perturbs the normal at every pixel from the height "
                    "field's derivatives, and adaptive tessellation (the default, 4-pixel edges) "
                    "puts vertices where the camera can see them.",
}
TIME_STAT = "min"  # the fastest run: the steadiest estimate of the cost on a shared VM
REPEAT = 5


def _t(row: dict) -> float:
    return row["total"][TIME_STAT]


def _spread(row: dict) -> str:
    t = row["total"]
    return f"{t[TIME_STAT] * 1e3:.1f} ms (median {t['median'] * 1e3:.1f}, max {t['max'] * 1e3:.1f})"


def _error(row: dict, metric: str) -> float:
    image, _, measure = metric.partition(".")
    value = row["errors"][image][measure]
    return math.inf if value is None else value


def _dominator(row: dict, rows: list, metric: str):
    """The point at least as good as ``row`` in both that beats it by the most, or None."""
    t, e = _t(row), _error(row, metric)
    best, excess = None, 1.0
    for q in rows:
        qt, qe = _t(q), _error(q, metric)
        if q is row or qt > t or qe > e:
            continue
        x = max(t / qt, e / qe if qe > 0 else math.inf)
        if x > excess:
            best, excess = q, x
    return best


def _overlap(a: dict, b: dict) -> bool:
    return a["total"]["min"] <= b["total"]["max"] and b["total"]["min"] <= a["total"]["max"]


def placement(row: dict, rows: list, metric: str, what: str) -> tuple[str, tuple]:
    """A sentence on where ``row`` sits, and (on or within 5 % of the front, whether that
    verdict rests on run times whose ranges overlap)."""
    front = sorted((r for r in rows if r["pareto"]), key=_t)
    order = [r["label"] for r in front]
    gap = row["front_gap"]
    ok = gap is not None and gap <= WITHIN
    if row["pareto"]:
        n = order.index(row["label"]) + 1
        return (f"{what} `{row['label']}` is **on the front**, point {n} of {len(front)} in "
                f"time order ({_spread(row)}, {metric} {_error(row, metric):.4g}).", (True, False))
    q = _dominator(row, rows, metric)
    gap_text = "infinitely" if gap is None or math.isinf(gap) else f"{(gap - 1) * 100:.0f} %"
    verdict = "within 5 % of the front" if ok else "**off the front**"
    text = (f"{what} `{row['label']}` is {verdict} (gap {gap_text}): `{q['label']}` takes "
            f"{_spread(q)} against {_spread(row)} with {metric} {_error(q, metric):.4g} "
            f"against {_error(row, metric):.4g}")
    if _overlap(row, q):
        apart = (_t(row) / _t(q) - 1) * 100
        text += (f"; but their runs' time ranges overlap ({apart:.0f} % apart): the verdict "
                 f"against `{q['label']}` rests on which of the two is faster, which is within "
                 "the noise")
        if _error(q, metric) >= _error(row, metric) / WITHIN:
            text += " (if they tie, the errors are within 5 %)"
        return text + ".", (ok, True)
    return text + ".", (ok, False)


def _sample_order_note(rows: list, metric: str) -> list[str]:
    """More samples should mean less error against the converged render; per shading mode
    (labels "<mode> <samples>"), say so where they do not."""
    modes: dict[str, list] = {}
    for r in rows:
        mode, _, samples = r["label"].rpartition(" ")
        modes.setdefault(mode, []).append((int(samples), r))
    notes = []
    for mode, items in modes.items():
        by = [r for _, r in sorted(items, key=lambda item: item[0])]
        worse = [(a, b) for a, b in zip(by, by[1:]) if _error(b, metric) > _error(a, metric)]
        if not worse:
            notes.append(f"`{mode}`: the error falls with every doubling of the sample count.")
            continue
        pairs = "; ".join(f"{b['label']}: {_error(b, metric):.3g} against {a['label']}: "
                          f"{_error(a, metric):.3g}" for a, b in worse)
        why = ("each triangle in a pixel is shaded once (at the pixel centre when it covers "
               "every sample, else at its samples' centroid), so more samples refine edges and "
               "coverage only, and the texture and shading aliasing that dominates stays"
               if mode == "pixel" else
               "the gain of one doubling is within the run-to-run noise of the comparison")
        notes.append(f"`{mode}`: the error does **not** fall steadily with the sample count "
                     f"({pairs}): {why}.")
    return notes


def run_preset(name: str, repeat: int, resume: bool) -> dict:
    stem, _ = RUNS[name]
    scene_path = ROOT / "scenes" / f"{stem}.toml"
    base = [("render.width", SIZE[0]), ("render.height", SIZE[1])]
    out = OUT / name
    spec = sweep.preset(name, texrender.load_scene(scene_path, dict(base)), work_dir=out)

    def progress(event):
        if event.phase == "point":
            print(f"  [{event.index}/{event.total}] {event.label}: "
                  f"{_t(event.row) * 1e3:.1f} ms", file=sys.stderr)

    t0 = time.perf_counter()
    result = sweep.run_sweep(scene_path, spec, out, base_overrides=base, repeat=repeat,
                             fresh=not resume, progress=progress, time_stat=TIME_STAT)
    print(f"{name}: {len(result.rendered)} rendered in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return {"name": name, "scene": stem, "doc": result.document, "plot": out / "pareto.png",
            "plot_skipped": result.plot_skipped}


def section(run: dict) -> tuple[list[str], list[tuple[str, bool]]]:
    name, doc = run["name"], run["doc"]
    rows, metric = doc["points"], doc["metric"]
    stem, why = RUNS[name]
    lines = [f"## {name}: `scenes/{stem}.toml`", "",
             f"`texrender sweep scenes/{stem}.toml --preset {name} --size {SIZE[0]}x{SIZE[1]} "
             f"--repeat {doc['repeat']} --time-stat {TIME_STAT}` ({why}).", "",
             doc["description"], "",
             sweep.reference_line(doc) + f" Front metric: `{metric}`.", ""]
    if run["plot_skipped"] is None:
        PLOTS.mkdir(parents=True, exist_ok=True)
        target = PLOTS / f"{name}.png"
        with atomic_paths([target]) as (tmp,):
            shutil.copyfile(run["plot"], tmp)
        lines += [f"![{name}: {metric} against time](accuracy-vs-time/{name}.png)", ""]
    else:
        lines += [f"(No plot: {run['plot_skipped']}.)", ""]
    lines += [sweep.markdown_table(doc), ""]
    verdicts = []
    default = [r for r in rows if r["default"]]
    scene_rows = [r for r in rows if r["scene"] and not r["default"]]
    notes = []
    for r in default:
        text, ok = placement(r, rows, metric, "The renderer's default")
        notes.append(text)
        if not ok[0] and name in WHY:
            notes.append(WHY[name])
        verdicts.append((f"{name}: default `{r['label']}`", ok))
    if not default:
        notes.append("No swept point is the renderer's default: " + doc["default_note"])
    for r in scene_rows:
        text, ok = placement(r, rows, metric, "The scene's own setting")
        notes.append(text)
        verdicts.append((f"{name}: scene setting `{r['label']}`", ok))
    if name == "antialiasing":
        notes += _sample_order_note(rows, metric)
    front = sorted((r for r in rows if r["pareto"]), key=_t)
    notes.append("Front, fastest first: " + ", ".join(f"`{r['label']}`" for r in front) + ".")
    if default:
        notes.append(doc["default_note"])
    lines += ["Where the defaults sit:", ""] + [f"- {n}" for n in notes] + [""]
    return lines, verdicts


def _kept(path: Path, names: list[str]) -> tuple[dict, dict]:
    """From the doc already at ``path``: the sections and summary rows of the presets not in
    ``names`` (what ``--only`` did not re-measure stays as it was)."""
    if not path.exists():
        return {}, {}
    text = path.read_text(encoding="utf-8")
    sections, rows = {}, {}
    for sec in re.split(r"^(?=## )", text, flags=re.M):
        m = re.match(r"## (\w+): ", sec)
        if m and m[1] in RUNS and m[1] not in names:
            sections[m[1]] = sec.rstrip("\n").split("\n") + [""]
    for line in text.splitlines():
        m = re.match(r"\| (\w+): ", line)
        if m and m[1] in RUNS and m[1] not in names:
            rows.setdefault(m[1], []).append(line)
    return sections, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated presets (default: all)")
    ap.add_argument("--repeat", type=int, default=REPEAT,
                    help=f"runs per point (default {REPEAT})")
    ap.add_argument("--resume", action="store_true",
                    help="reuse points already in out/accuracy/<preset>/results.json")
    ap.add_argument("-o", "--output", type=Path, default=DOC)
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(RUNS)
    for n in names:
        if n not in RUNS:
            ap.error(f"unknown preset {n!r}; choose from {', '.join(RUNS)}")
    t0 = time.perf_counter()
    runs = [run_preset(n, args.repeat, args.resume) for n in names]
    elapsed = time.perf_counter() - t0
    m = runs[0]["doc"]["machine"]
    lines = [
        "# Accuracy against time", "",
        "*Generated by `.venv/bin/python bench/accuracy_tables.py` (every `texrender sweep` "
        "preset on an example scene); edit the script, not this file.*", "",
        f"Machine: {m['cpu']}, {m['available_cores']} of {m['logical_cores']} logical cores, "
        f"{m['threads']} threads, numba {m['numba']}, numpy {m['numpy']}, Python "
        f"{m['python']}, {m['system']} {m['machine']}. A shared VM: other jobs ran at the "
        "same time, so times carry noise (each point's min-max is shown; runs were taken in "
        "rounds over all points so that a slow spell spreads over them). "
        + ("Resumed from earlier results (--resume)." if args.resume else
           f"The whole generation took {elapsed / 60:.1f} min."), "",
        f"Every render is {SIZE[0]}x{SIZE[1]}, {args.repeat} runs per point. Time is the "
        "wall time of `texrender.render` for the whole frame. The tables show the median with "
        "the min-max range; the fronts, the table order and the plots use the **fastest** run "
        "(`texrender sweep --time-stat min`), because on a shared VM the slow runs measure the "
        "other jobs (a parallel pass waits for its slowest thread), not the setting. `1st run` "
        "also builds what later runs reuse; the envmap preset rebuilds the environment levels "
        "in every run (`--cold`), as a one-shot `texrender` command does. Errors are against "
        "each preset's reference (RMSE over all pixels and channels, PSNR for peak 1, "
        "FLIP = mean LDR-FLIP of the clipped image, `> 0.01 %` = pixels whose largest "
        "channel is off by more than 0.01). The "
        "Pareto front uses each preset's own error (its AOV's RMSE, else the beauty's); "
        "`+x %` in the `front` column: another point is at least as good in both and x % "
        "better in one (\"within 5 %\" means x <= 5). See docs/sweep.md.", ""]
    kept_sections, kept_rows = _kept(args.output, names) if args.only else ({}, {})
    if kept_sections:
        lines[-2] += (" The sections of " + ", ".join(f"`{n}`" for n in kept_sections)
                      + " are from an earlier generation (`--only` left them as they were; "
                      "git log shows when and on which machine).")
    done = {run["name"]: section(run) for run in runs}
    body, summary, verdicts = [], [], []
    for name in RUNS:  # the presets in their usual order, re-measured or kept
        if name in done:
            sec, v = done[name]
            body += sec
            verdicts += v
            for what, (ok, shaky) in v:
                note = " (timing-sensitive: the run times overlap)" if shaky and not ok else ""
                summary.append(f"| {what} | {'yes' if ok else '**no**'}{note} |")
        elif name in kept_sections:
            body += kept_sections[name]
            summary += kept_rows.get(name, [])
    lines += ["## Summary", "", "| default | on or within 5 % of its front |", "|---|---|"]
    lines += summary + [""] + body
    text = "\n".join(lines).rstrip() + "\n"
    with atomic_paths([args.output]) as (tmp,):
        tmp.write_text(text, encoding="utf-8")
    print(f"wrote {args.output} ({elapsed:.0f} s)", file=sys.stderr)
    for what, (ok, shaky) in verdicts:
        print(f"  {what}: {'on/within 5 %' if ok else 'OFF the front'}"
              f"{' (timing-sensitive)' if shaky and not ok else ''}", file=sys.stderr)


if __name__ == "__main__":
    main()
