"""Accuracy against time: render one scene over a grid of settings, measure each against a
reference, and find the settings worth having (the Pareto front of time and error).

    from texrender import sweep
    ref = sweep.parse_assignment('lights[0].shadow.technique="raytraced"')
    spec = sweep.SweepSpec(axes=(sweep.parse_vary("lights[0].shadow.resolution=256,1024"),),
                           reference=(ref,))
    result = sweep.run_sweep("scene.toml", spec, "report/")
    result.rows[0]["errors"]["beauty"]["rmse"]

    spec = sweep.preset("shadows", texrender.load_scene("scene.toml"), work_dir="report/")

What ``run_sweep`` measures per point (docs/sweep.md):

- times: the wall time of ``texrender.render`` and of each pass (``stats["passes"]``), the
  median of ``repeat`` runs with their min and max, and the first run alone (which also builds
  what later runs find cached, such as environment-map levels);
- memory: the bytes the renderer allocates for geometry, textures, buffers, shadow maps and
  BVH (``stats["memory"]``), and how much the process's peak RSS grew;
- errors against the reference, for the beauty image and each compared AOV: RMSE, PSNR (peak
  1.0), the share of pixels whose largest channel difference exceeds ``threshold``, and for the
  beauty the mean FLIP error when ``flip_evaluator`` is importable. A reference rendered at an
  integer multiple k of the points' size is box-filtered down by k first (supersampling).

Everything goes to ``out_dir``: ``results.json`` (complete), ``results.csv``, ``results.md``
and ``pareto.png`` (with matplotlib), each written atomically, the first three after every
point, so an interrupted sweep resumes: a point whose key (scene file hash, overrides,
reference, AOVs, threshold) is already in ``results.json`` is not rendered again.

This module is plain Python: numba loads only when the first render runs.
"""

from __future__ import annotations

import copy
import contextlib
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import platform
import random
import resource
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from texrender import api
from texrender.errors import RenderError, SceneError, TexrenderError, UsageError
from texrender.scene.loader import DEFAULT_EDGE_PIXELS
from texrender.scene.model import (AOV_NAMES, MAX_SAMPLES, SHADING_MODES, Light,
                                   RenderSettings, Scene, Shadow, Texture, TextureBinding)
from texrender.scene.overrides import parse_override, split_key_path
from texrender.scene.schema import child_key, index_key

FORMAT = "texrender-sweep"
VERSION = 1
DEFAULT_REPEAT = 3
DEFAULT_THRESHOLD = 0.01
PRESETS = ("shadows", "textures", "envmap", "displacement", "antialiasing")
# texrender's converged render: every covered sample shaded, the most samples a scene allows.
CONVERGED_SAMPLES = MAX_SAMPLES
MEASURES = ("rmse", "flip", "over")
TIME_STATS = ("median", "min")
FILES = ("results.json", "results.csv", "results.md", "pareto.png")
PLOT_INSTALL_HINT = "pip install 'texrender[plot]'"

Override = tuple[str, Any]  # (canonical key path, value); None removes the key (Python only)


# ============================================================== settings, axes and points

@dataclass(frozen=True)
class Setting:
    """One value of an axis: a label and the overrides it applies, in order."""
    label: str
    overrides: tuple[Override, ...]
    default: bool = False  # the renderer's default for this knob (presets know it)


@dataclass(frozen=True)
class Axis:
    """A knob: its name (a key path for ``--vary``) and the settings to try."""
    name: str
    settings: tuple[Setting, ...]

    @property
    def short(self) -> str:
        """The last key of the name (``lights[0].shadow.resolution`` -> ``resolution``)."""
        try:
            steps = [s for s in split_key_path(self.name) if isinstance(s, str)]
        except SceneError:
            return self.name
        return steps[-1] if steps else self.name


@dataclass(frozen=True)
class Point:
    """One render of the sweep: one setting label per axis and all their overrides."""
    labels: tuple[str, ...]
    overrides: tuple[Override, ...]
    default: bool = False

    @property
    def label(self) -> str:
        """The non-empty labels joined by spaces (an empty label: the axis does not apply)."""
        return " ".join(l for l in self.labels if l)


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: axes (their cartesian product, unless ``points`` lists the points),
    the reference's overrides (applied to the base scene), the AOVs compared besides the
    beauty (None: chosen from the axes' key paths, see :func:`aov_for_key`) and the error the
    Pareto front is computed on (``"beauty.rmse"``, ``"shadow.over"``...; None: the first
    AOV's RMSE, else the beauty's)."""
    axes: tuple[Axis, ...]
    reference: tuple[Override, ...] = ()
    aovs: tuple[str, ...] | None = None
    points: tuple[Point, ...] | None = None
    metric: str | None = None
    name: str = "sweep"
    description: str = ""
    reference_label: str = "reference"
    default_note: str = ""
    cold: bool = False  # clear in-process caches before every run (see clear_caches)

    def all_points(self) -> list[Point]:
        return list(self.points) if self.points is not None else cartesian(self.axes)


def canonical_key(path: str, file=None) -> str:
    """A key path written one way: ``lights[0]."shadow".size`` -> ``lights[0].shadow.size``."""
    key = ""
    for step in split_key_path(path, file):
        key = index_key(key, step) if isinstance(step, int) else child_key(key, step)
    return key


def parse_assignment(text: str) -> Override:
    """``KEY=VALUE`` exactly as ``--set`` reads it (TOML value, or a bare word as a string),
    with the key path in canonical form."""
    path, value = parse_override(text)
    return canonical_key(path), value


_OPEN = {"[": "]", "{": "}"}


def split_values(text: str) -> list[str]:
    """Split a ``--vary`` value list at its top-level commas: commas inside ``[...]``,
    ``{...}`` or TOML strings (``"..."`` with backslash escapes, ``'...'`` literal) belong to
    one value. Items are stripped; an empty item or unbalanced brackets/quotes is a
    SceneError."""
    items, stack, start, i = [], [], 0, 0
    quote = None
    while i < len(text):
        c = text[i]
        if quote is not None:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c in _OPEN:
            stack.append(_OPEN[c])
        elif c in "]}":
            if not stack or stack.pop() != c:
                raise SceneError(f"value list '{text}': unbalanced {c!r} at position {i}")
        elif c == "," and not stack:
            items.append(text[start:i])
            start = i + 1
        i += 1
    if quote is not None:
        raise SceneError(f"value list '{text}': unterminated {quote} string")
    if stack:
        raise SceneError(f"value list '{text}': missing {stack[-1]!r}")
    items.append(text[start:])
    items = [item.strip() for item in items]
    for n, item in enumerate(items):
        if not item:
            raise SceneError(f"value list '{text}': value {n + 1} is empty")
    return items


def _label(item: str, value) -> str:
    return value if isinstance(value, str) else item


def parse_vary(text: str) -> Axis:
    """``KEY=V1,V2,...`` -> an Axis of one setting per value. ``KEY`` is a ``--set`` key path,
    each value a ``--set`` value (TOML: ``256``, ``2.5``, ``true``, ``"pcf"``, ``[1, 2]``; a
    bare word is a string). Errors are the ``--set`` errors (SceneError, exit 2)."""
    path, sep, raw = text.partition("=")
    path = path.strip()
    if not sep:
        raise SceneError(f"--vary '{text}' is not KEY=VALUE,VALUE,...")
    if not path:
        raise SceneError(f"--vary '{text}' has an empty key path")
    key = canonical_key(path)
    settings = []
    seen = set()
    for item in split_values(raw):
        _, value = parse_override(f"{path}={item}")
        label = _label(item, value)
        ident = json.dumps(_jsonable(value), sort_keys=True)
        if ident in seen:
            raise SceneError(f"--vary '{text}': value {item} is given twice", key=key)
        seen.add(ident)
        settings.append(Setting(label, ((key, value),)))
    return Axis(key, tuple(settings))


def cartesian(axes: Sequence[Axis]) -> list[Point]:
    """Every combination of one setting per axis, the first axis varying slowest; a point's
    overrides are its settings' in axis order, and it is the default when all settings are."""
    if not axes:
        return []
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise UsageError(f"--vary {dup}: the key is varied twice; give all its values in one "
                         "--vary")
    points = []
    for combo in itertools.product(*(a.settings for a in axes)):
        overrides = tuple(o for s in combo for o in s.overrides)
        points.append(Point(tuple(s.label for s in combo), overrides,
                            all(s.default for s in combo)))
    return points


# ============================================================== which AOV a knob affects

_TEXTURE_FILTER_KEYS = frozenset({"filter", "lod_bias", "max_anisotropy", "size", "file",
                                  "synth", "checks", "colors", "wrap", "colorspace"})
_SURFACE_KEYS = frozenset({"bump", "normal_map", "displacement"})


def aov_for_key(path: str) -> str | None:
    """The AOV that isolates what the key path ``path`` changes, or None (beauty only).

    ``lights[i].shadow...`` -> ``shadow`` (that light's visibility); a texture's filtering or
    source (``textures.<t>.filter``, ``lod_bias``, ``max_anisotropy`` ...) -> ``albedo`` (the
    filtered colour; ``mip_level`` reports which level was read, so it cannot be compared
    with a supersampled reference); ``materials.<m>.bump``, ``normal_map``, ``displacement``
    -> ``normal`` (the shading normal). Environment keys give None: the ``reflection`` AOV is
    the reflection *vector*, which no map setting changes, so the beauty is what shows them;
    so do ``render.samples`` and everything else.
    """
    steps = split_key_path(path)
    if len(steps) >= 3 and steps[0] == "lights" and isinstance(steps[1], int) \
            and steps[2] == "shadow":
        return "shadow"
    if len(steps) >= 3 and steps[0] == "textures" and steps[2] in _TEXTURE_FILTER_KEYS:
        return "albedo"
    if len(steps) >= 3 and steps[0] == "materials" and steps[2] in _SURFACE_KEYS:
        return "normal"
    return None


def _aovs_for(spec: SweepSpec) -> tuple[str, ...]:
    if spec.aovs is not None:
        for name in spec.aovs:
            if name not in AOV_NAMES or name == "light_depth":
                allowed = ", ".join(a for a in AOV_NAMES if a != "light_depth")
                raise UsageError(f"--aov {name!r}: not an AOV the sweep can compare; "
                                 f"allowed: {allowed}")
        return tuple(dict.fromkeys(spec.aovs))
    found = []
    for path in _varied_paths(spec):
        aov = aov_for_key(path)
        if aov is not None and aov not in found:
            found.append(aov)
    return tuple(found)


def _varied_paths(spec: SweepSpec) -> list[str]:
    """Every key path a point of the sweep overrides, in order, once."""
    if spec.points is not None:
        groups = [p.overrides for p in spec.points]
    else:
        groups = [s.overrides for a in spec.axes for s in a.settings]
    return list(dict.fromkeys(path for g in groups for path, _ in g))


def _shadow_lights(spec: SweepSpec, scene: Scene) -> tuple[str, ...]:
    """The lights whose shadow keys the sweep varies (their ``shadow.<light>`` channels are
    compared); all lights when it varies none."""
    index = set()
    for path in _varied_paths(spec):
        steps = split_key_path(path)
        if len(steps) >= 2 and steps[0] == "lights" and isinstance(steps[1], int):
            index.add(steps[1])
    names = [scene.lights[i].name for i in sorted(index) if i < len(scene.lights)]
    return tuple(names) or tuple(l.name for l in scene.lights)


def parse_metric(metric: str | None, aovs: Sequence[str]) -> str:
    """``IMAGE.MEASURE`` the Pareto front is computed on: IMAGE is ``beauty`` or a compared
    AOV, MEASURE one of rmse, flip (beauty only), over. None: the first AOV's rmse, else the
    beauty's."""
    if metric is None:
        return f"{aovs[0]}.rmse" if aovs else "beauty.rmse"
    image, _, measure = metric.partition(".")
    images = ("beauty",) + tuple(aovs)
    if image not in images or measure not in MEASURES:
        raise UsageError(f"--metric {metric!r}: expected IMAGE.MEASURE with IMAGE one of "
                         f"{', '.join(images)} and MEASURE one of {', '.join(MEASURES)}")
    if measure == "flip" and image != "beauty":
        raise UsageError(f"--metric {metric!r}: FLIP is computed for the beauty image only")
    if measure == "flip" and not flip_available():
        raise UsageError(f"--metric {metric!r}: flip-evaluator is not installed "
                         "(pip install 'texrender[flip]')")
    return metric


# ============================================================== the Pareto front

def _dominates(q: tuple[float, float], p: tuple[float, float]) -> bool:
    return q[0] <= p[0] and q[1] <= p[1] and (q[0] < p[0] or q[1] < p[1])


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices (ascending) of the points not dominated in (time, error), lower is better.

    Point q dominates p when ``q.time <= p.time`` and ``q.error <= p.error`` and q is strictly
    better in one of them; the front is every point no other point dominates, so identical
    points are both on it. Points with a non-finite coordinate are never on the front and
    dominate nothing. O(n^2), which is plenty for a sweep.
    """
    pts = [(float(t), float(e)) for t, e in points]
    ok = [math.isfinite(t) and math.isfinite(e) for t, e in pts]
    return [i for i, p in enumerate(pts) if ok[i]
            and not any(ok[j] and _dominates(q, p) for j, q in enumerate(pts) if j != i)]


def front_gap(points: Sequence[tuple[float, float]]) -> list[float]:
    """How far each point is from the Pareto front of ``points``, as a factor >= 1.

    For a point p and each point q that is at least as good in both coordinates, the excess
    is ``max(p.time / q.time, p.error / q.error)``: how much slower or more wrong p is than q
    in the coordinate where q wins by more. The gap is the largest excess over such q, 1.0
    when there is none (p is on the front, or tied with a front point). "Within 5 % of the
    front" means gap <= 1.05: no setting is at least as fast and more than 5 % more accurate,
    or at least as accurate and more than 5 % faster. A q with zero error makes a p with any
    error infinitely far; a non-finite p has gap inf.
    """
    pts = [(float(t), float(e)) for t, e in points]
    gaps = []
    for i, (pt, pe) in enumerate(pts):
        if not (math.isfinite(pt) and math.isfinite(pe)):
            gaps.append(math.inf)
            continue
        gap = 1.0
        for j, (qt, qe) in enumerate(pts):
            if j == i or not (math.isfinite(qt) and math.isfinite(qe)):
                continue
            if qt <= pt and qe <= pe:
                gap = max(gap, _ratio(pt, qt), _ratio(pe, qe))
        gaps.append(gap)
    return gaps


def _ratio(a: float, b: float) -> float:
    if b > 0:
        return a / b
    return 1.0 if a <= 0 else math.inf


# ============================================================== image errors

def flip_available() -> bool:
    try:
        import flip_evaluator  # noqa: F401
    except ImportError:
        return False
    return True


def downsample(a: np.ndarray, k: int) -> np.ndarray:
    """Box-filter ``a`` (H, W[, C]) down by the integer factor ``k`` (float64)."""
    a = np.asarray(a, dtype=np.float64)
    if k == 1:
        return a
    h, w = a.shape[0] // k, a.shape[1] // k
    return a.reshape(h, k, w, k, *a.shape[2:]).mean(axis=(1, 3))


def _channels(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a[:, :, None] if a.ndim == 2 else a


def image_errors(reference: np.ndarray, test: np.ndarray, threshold: float,
                 flip_image: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """RMSE over all pixels and channels, PSNR for a peak of 1.0 (None when identical), the
    share of pixels whose largest absolute channel difference exceeds ``threshold``, and the
    mean LDR-FLIP of ``flip_image`` = (reference, test) display images in [0, 1] when given
    and flip-evaluator is importable (else None)."""
    ref, tst = _channels(reference), _channels(test)
    if ref.shape != tst.shape:
        raise ValueError(f"reference {ref.shape} and test {tst.shape} differ in shape")
    if not (np.isfinite(ref).all() and np.isfinite(tst).all()):
        raise RenderError("a render contains NaN or Inf; the sweep cannot measure it")
    diff = tst - ref
    rmse = float(np.sqrt(np.mean(diff * diff))) if diff.size else 0.0
    psnr = None if rmse == 0.0 else 20.0 * math.log10(1.0 / rmse)
    over = float(np.mean(np.abs(diff).max(axis=2) > threshold)) if diff.size else 0.0
    flip = None
    if flip_image is not None and flip_available():
        import flip_evaluator

        r, t = (np.ascontiguousarray(np.clip(x, 0.0, 1.0), dtype=np.float32)
                for x in flip_image)
        _, mean, _ = flip_evaluator.evaluate(r, t, "LDR", inputsRGB=False, applyMagma=False)
        flip = float(mean)
    return {"rmse": rmse, "psnr": psnr, "flip": flip, "over": over}


def _display(image: np.ndarray, exposure: float) -> np.ndarray:
    """What the PNG shows, still linear: the beauty times 2^exposure, clipped to [0, 1]."""
    return np.clip(np.asarray(image, np.float64) * 2.0 ** exposure, 0.0, 1.0)


@dataclass
class _Images:
    """The arrays compared: beauty and each AOV as (H, W, C) float64 at the points' size."""
    beauty: np.ndarray
    aovs: dict[str, np.ndarray]

    @classmethod
    def of(cls, result, aovs: Sequence[str], shadow_lights: Sequence[str], k: int = 1):
        out = {}
        for name in aovs:
            value = result.aovs[name]
            if isinstance(value, dict):  # shadow: one plane per light
                value = np.stack([value[l] for l in shadow_lights], axis=2)
            out[name] = downsample(_channels(value), k)
        return cls(downsample(result.image, k), out)

    def save(self, path: Path, key: str) -> None:
        arrays = {"beauty": self.beauty, **{f"aov_{n}": a for n, a in self.aovs.items()}}
        _write_atomic(path, lambda tmp: np.savez_compressed(tmp, key=np.array(key), **arrays))

    @classmethod
    def load(cls, path: Path, key: str, aovs: Sequence[str]):
        try:
            with np.load(path) as data:
                if str(data["key"]) != key or not all(f"aov_{n}" in data for n in aovs):
                    return None
                return cls(data["beauty"], {n: data[f"aov_{n}"] for n in aovs})
        except (OSError, KeyError, ValueError):
            return None


# ============================================================== files

def _write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    """``write(temp)`` a temporary file beside ``path``, then rename it over ``path``."""
    from texrender.output.writers import atomic_paths

    with atomic_paths([Path(path)]) as (temp,):
        write(temp)


def _write_text(path: Path, text: str) -> None:
    from texrender.output import write_text

    write_text(path, text)


def _jsonable(value):
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _overrides_json(overrides: Iterable[Override]) -> list:
    return [[path, _jsonable(value)] for path, value in overrides]


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _point_key(scene_hash: str, overrides, reference, aovs, shadow_lights,
               threshold: float, cold: bool) -> str:
    """What a point's row depends on: the scene file, every override, the reference, what is
    compared and how it is timed."""
    doc = {"scene": scene_hash, "overrides": _overrides_json(overrides),
           "reference": _overrides_json(reference), "aovs": list(aovs),
           "shadow_lights": list(shadow_lights), "threshold": threshold}
    if cold:
        doc["cold"] = True
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def _cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux); elsewhere what platform reports."""
    with contextlib.suppress(OSError):  # no /proc (macOS, Windows): platform's answer
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine_info(threads: int | None = None) -> dict:
    """CPU model, core counts, numba/numpy/Python versions: the figures' context."""
    from importlib import metadata

    cpu = _cpu_model()
    try:
        available = len(os.sched_getaffinity(0))
    except AttributeError:
        available = os.cpu_count()

    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {"cpu": cpu, "machine": platform.machine(), "logical_cores": os.cpu_count(),
            "available_cores": available, "threads": threads, "system": platform.system(),
            "python": platform.python_version(), "numba": version("numba"),
            "numpy": version("numpy"), "texrender": version("texrender")}


def _merge(*groups: Iterable[Override]) -> dict:
    """Overrides in application order as one mapping: a key given again moves to the end, so
    ``apply_overrides`` (which applies a mapping in order) sees the last value last."""
    out: dict = {}
    for group in groups:
        for path, value in group:
            out.pop(path, None)
            out[path] = copy.deepcopy(value)
    return out


# ============================================================== running a sweep

@dataclass(frozen=True)
class Progress:
    """What ``run_sweep`` reports: ``phase`` is "reference", "render" (a pass of run ``run``
    of ``runs`` of point ``index`` of ``total``), "point" (one finished: ``row``), "skip"
    (found in results.json) or "warmup"."""
    phase: str
    index: int
    total: int
    label: str
    run: int = 0
    runs: int = 0
    pass_name: str = ""
    row: dict | None = None


@dataclass
class SweepResult:
    rows: list[dict]               # one per point, in sweep order (results.json "points")
    reference: dict                # the reference's row (times, memory; no errors)
    document: dict                 # everything written to results.json
    rendered: list[str] = field(default_factory=list)   # labels rendered by this call
    reused: list[str] = field(default_factory=list)     # labels taken from results.json
    files: list[Path] = field(default_factory=list)
    plot_skipped: str | None = None  # why pareto.png was not written, if it was not


def _new_runs(key: str) -> dict:
    """The runs of one point so far: what results.json keeps under "pending" for a point
    whose ``repeat`` runs are not all done."""
    return {"key": key, "totals": [], "passes": [], "rss_growth_bytes": 0, "memory": {},
            "triangles": 0, "threads": None, "errors": None}


def clear_caches() -> None:
    """Forget what the renderer keeps between renders in one process, so the next render
    costs what a one-shot ``texrender`` command pays: today the environment levels (MIP and
    roughness prefiltering, kept per source file by ``texrender.shading.envmap``). Numba's
    compiled kernels stay loaded."""
    module = sys.modules.get("texrender.shading.envmap")
    cache = getattr(module, "_CACHE", None)
    if isinstance(cache, dict):
        cache.clear()


def _render_once(scene, threads, render, on_pass, cold: bool = False):
    """One timed render: (result, wall seconds, growth of the process's peak RSS in bytes).
    ``cold``: :func:`clear_caches` first (not timed)."""
    if cold:
        clear_caches()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    result = render(scene, threads=threads, progress=on_pass)
    seconds = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rss_unit = 1 if sys.platform == "darwin" else 1024  # ru_maxrss: bytes on macOS, KiB else
    return result, seconds, max(0, rss1 - rss0) * rss_unit


def _add_run(state: dict, seconds: float, result, rss_growth: int) -> None:
    stats = result.stats
    state["totals"].append(seconds)
    state["passes"].append({k: float(v) for k, v in stats.get("passes", {}).items()})
    state["rss_growth_bytes"] = int(max(state["rss_growth_bytes"], rss_growth))
    state["memory"] = {k: int(v) for k, v in stats.get("memory", {}).items()}
    state["triangles"] = int(stats.get("triangles", 0))
    state["threads"] = stats.get("threads")


def _summary(state: dict, repeat: int) -> dict:
    """Median, min and max of the first ``repeat`` runs, per pass and in total."""
    totals, passes = state["totals"][:repeat], state["passes"][:repeat]
    names = list(dict.fromkeys(n for p in passes for n in p))
    return {
        "runs": len(totals),
        "total": _spread(totals) | {"first": totals[0]},
        "passes": {n: _spread([p.get(n, 0.0) for p in passes]) for n in names},
        "first_passes": {n: passes[0].get(n, 0.0) for n in names},
        "memory_bytes": int(sum(state["memory"].values())),
        "memory": dict(state["memory"]),
        "rss_growth_bytes": state["rss_growth_bytes"],
        "triangles": state["triangles"],
        "threads": state["threads"],
    }


def _spread(values: Sequence[float]) -> dict:
    return {"median": float(statistics.median(values)), "min": float(min(values)),
            "max": float(max(values))}


def _load_point_scene(scene_path, overrides: dict, aovs) -> Scene:
    scene = api.load_scene(scene_path, overrides)
    return api.with_aovs(scene, aovs) if aovs else scene


def _read_previous(path: Path) -> dict | None:
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise UsageError(f"{path}: cannot read the previous sweep ({err}); pass --fresh to "
                         "start over") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise UsageError(f"{path}: not a texrender sweep result; pass --fresh to overwrite it "
                         "or choose another output directory")
    if doc.get("version") != VERSION:
        return None  # written by another version: start over
    return doc


def run_sweep(scene_path, spec: SweepSpec, out_dir, *, base_overrides: Iterable[Override] = (),
              repeat: int = DEFAULT_REPEAT, threshold: float = DEFAULT_THRESHOLD,
              fresh: bool = False, threads: int | None = None,
              progress: Callable[[Progress], None] | None = None, render=None,
              plot: bool = True, time_stat: str = "median") -> SweepResult:
    """Render every point of ``spec`` and the reference; write the reports to ``out_dir``.

    ``base_overrides`` ((key path, value) pairs, e.g. the image size) apply to every point and
    to the reference, before their own overrides. ``repeat`` runs per point give the median
    and spread of each time. ``fresh`` ignores what ``out_dir/results.json`` holds; otherwise
    points found there (same key) are reused. ``time_stat`` ("median" or "min" of the runs)
    is the time the Pareto front, the table order and the plot use; "min" is the steadier
    estimate of the cost on a machine shared with other jobs. ``render`` replaces
    ``texrender.render`` (tests count calls with it). Every point and the reference are
    loaded and checked before the first render, so a bad key path or value fails at once
    (SceneError, exit 2).
    """
    render = render or api.render
    if repeat < 1:
        raise UsageError(f"--repeat must be >= 1, got {repeat}")
    if time_stat not in TIME_STATS:
        raise UsageError(f"--time-stat must be one of {', '.join(TIME_STATS)}, got "
                         f"{time_stat!r}")
    if not (threshold >= 0 and math.isfinite(threshold)):
        raise UsageError(f"--threshold must be a finite number >= 0, got {threshold}")
    scene_path = Path(scene_path)
    base = tuple((canonical_key(p), v) for p, v in base_overrides)
    points = spec.all_points()
    if not points:
        raise UsageError("nothing to sweep: give --vary KEY=V1,V2,... or --preset NAME")
    labels = [p.label for p in points]
    if len(set(labels)) != len(labels):
        raise UsageError(f"two points of the sweep are both labelled "
                         f"{next(l for l in labels if labels.count(l) > 1)!r}")
    aovs = _aovs_for(spec)
    metric = parse_metric(spec.metric, aovs)

    # Load (validate) everything before rendering anything.
    base_scene = _load_point_scene(scene_path, _merge(base), aovs)
    scene_hash = file_sha256(scene_path)
    shadow_lights = _shadow_lights(spec, base_scene) if "shadow" in aovs else ()
    reference_scene = _load_point_scene(scene_path, _merge(base, spec.reference), aovs)
    default_scene = _default_scene(scene_path, spec, base, aovs)
    point_scenes = [_load_point_scene(scene_path, _merge(base, p.overrides), aovs)
                    for p in points]
    factor = _reference_factor(reference_scene, point_scenes, points)

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot create the output directory {out_dir}: {err.strerror}")
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write to the output directory {out_dir}")
    json_path = out_dir / "results.json"
    previous = None if fresh else _read_previous(json_path)
    old_rows = {r.get("key"): r for r in (previous or {}).get("points", [])}

    keys = [_point_key(scene_hash, tuple(base) + p.overrides, spec.reference, aovs,
                       shadow_lights, threshold, spec.cold) for p in points]
    ref_key = _point_key(scene_hash, tuple(base) + spec.reference, (), aovs, shadow_lights,
                         threshold, spec.cold)
    old_ref = (previous or {}).get("reference")
    reference_row = old_ref if old_ref and old_ref.get("key") == ref_key else None
    rows: list[dict | None] = [old_rows.get(k) for k in keys]
    todo = [i for i, r in enumerate(rows) if r is None]
    notify = progress or (lambda event: None)
    result = SweepResult(rows=[], reference={}, document={})
    for i, r in enumerate(rows):
        if r is not None:
            result.reused.append(points[i].label)
            notify(Progress("skip", i + 1, len(points), points[i].label, row=r))

    doc = {"format": FORMAT, "version": VERSION, "name": spec.name,
           "description": spec.description, "scene": str(scene_path),
           "scene_sha256": scene_hash, "base_overrides": _overrides_json(base),
           "axes": [a.name for a in spec.axes], "aovs": list(aovs),
           "shadow_lights": list(shadow_lights), "metric": metric, "threshold": threshold,
           "repeat": repeat, "time_stat": time_stat, "cold": spec.cold,
           "reference_factor": factor, "default_note": spec.default_note,
           "machine": machine_info(threads) if todo else (previous or {}).get("machine")
           or machine_info(threads),
           "reference": reference_row, "points": [], "pending": []}

    # Points with some of their runs done in an interrupted sweep continue from there.
    pending = {st.get("key"): st for st in (previous or {}).get("pending", [])
               if isinstance(st, dict) and st.get("totals")}
    states = {i: pending.get(keys[i]) or _new_runs(keys[i]) for i in todo}

    def complete(i: int) -> None:
        point = points[i]
        rows[i] = {"key": keys[i], "label": point.label,
                   "settings": {a.name: l for a, l in zip(spec.axes, point.labels)},
                   "overrides": _overrides_json(point.overrides),
                   "default": point.default, "scene": point_scenes[i] == base_scene,
                   "width": point_scenes[i].render.width,
                   "height": point_scenes[i].render.height,
                   **_summary(states[i], repeat), "errors": states[i]["errors"]}
        doc["machine"]["threads"] = rows[i]["threads"]

    def save() -> None:
        doc["pending"] = [states[j] for j in todo if rows[j] is None and states[j]["totals"]]
        _mark_defaults(rows, point_scenes, default_scene)
        _finish(doc, rows, metric)
        _write_tables(out_dir, doc, spec)

    for i in todo:  # partial runs that already reach a smaller --repeat
        if len(states[i]["totals"]) >= repeat and states[i]["errors"] is not None:
            complete(i)
            result.reused.append(points[i].label)
    todo = [i for i in todo if rows[i] is None]

    if todo:
        ref_npz = out_dir / "reference.npz"
        ref_images = _Images.load(ref_npz, ref_key, aovs) if reference_row else None
        if ref_images is None:
            _warm_up(render, reference_scene, threads, notify, len(points))
            state = _new_runs(ref_key)
            for run in range(repeat):
                def on_ref(name, run=run):
                    notify(Progress("reference", 0, len(points), spec.reference_label,
                                    run + 1, repeat, name))

                res, seconds, rss = _render_once(reference_scene, threads, render, on_ref,
                                                 spec.cold)
                _add_run(state, seconds, res, rss)
                if ref_images is None:
                    ref_images = _Images.of(res, aovs, shadow_lights, factor)
                del res
            ref_images.save(ref_npz, ref_key)
            reference_row = {"key": ref_key, "label": spec.reference_label,
                             "overrides": _overrides_json(spec.reference),
                             "width": reference_scene.render.width,
                             "height": reference_scene.render.height,
                             **_summary(state, repeat)}
            doc["reference"] = reference_row
        _warm_up(render, base_scene, threads, notify, len(points))
        exposure = base_scene.render.exposure
        ref_display = _display(ref_images.beauty, exposure)

        # Rounds: every unfinished point once per round, so a slow spell of a shared machine
        # spreads over all points instead of landing on a few. After the first round the
        # order is shuffled (seeded by the round: the same every time): a render right after
        # a big one runs slower for a while (the memory it freed is faulted back in), and a
        # fixed order would give the same points that neighbour in every round.
        for round_ in itertools.count():
            active = [i for i in todo if rows[i] is None]
            if not active:
                break
            if round_:
                random.Random(round_).shuffle(active)
            for i in active:
                state = states[i]

                def on_pass(name, i=i, run=len(state["totals"]) + 1):
                    notify(Progress("render", i + 1, len(points), points[i].label, run,
                                    repeat, name))

                res, seconds, rss = _render_once(point_scenes[i], threads, render, on_pass,
                                                 spec.cold)
                _add_run(state, seconds, res, rss)
                if state["errors"] is None:
                    images = _Images.of(res, aovs, shadow_lights)
                    state["errors"] = {"beauty": image_errors(
                        ref_images.beauty, images.beauty, threshold,
                        (ref_display, _display(images.beauty, exposure)))}
                    for name in aovs:
                        state["errors"][name] = image_errors(ref_images.aovs[name],
                                                             images.aovs[name], threshold)
                del res
                if len(state["totals"]) >= repeat:
                    complete(i)
                    result.rendered.append(points[i].label)
                save()
                if rows[i] is not None:
                    notify(Progress("point", i + 1, len(points), points[i].label, row=rows[i]))

    doc["pending"] = []
    order = {p.label: n for n, p in enumerate(points)}
    result.rendered.sort(key=order.__getitem__)
    _mark_defaults(rows, point_scenes, default_scene)
    _finish(doc, rows, metric)
    files = _write_tables(out_dir, doc, spec)
    plot_path = out_dir / "pareto.png"
    if plot:
        reason = write_plot(doc, plot_path)
        if reason is None:
            files.append(plot_path)
        result.plot_skipped = reason
    else:
        result.plot_skipped = "plot=False"
    result.rows, result.reference, result.document = list(doc["points"]), doc["reference"], doc
    result.files = files
    return result


def _warm_up(render, scene: Scene, threads, notify, total: int) -> None:
    """One untimed render of ``scene`` at 32 x 18 pixels: loads the compiled kernels it uses
    (the reference's before it is timed, then the base scene's before the points), so the
    first timed runs measure the work rather than loading the JIT cache. Kernels only some
    points use still load in their first run, which the median discounts."""
    notify(Progress("warmup", 0, total, "warm-up"))
    small = dataclasses.replace(scene, render=dataclasses.replace(
        scene.render, width=min(32, scene.render.width), height=min(18, scene.render.height)))
    render(small, threads=threads)


def _default_scene(scene_path, spec: SweepSpec, base, aovs) -> Scene | None:
    """The scene with every varied key removed (the renderer's defaults), for ``--vary``
    sweeps; None for presets (their settings say which is the default) or when removing a
    key leaves no valid scene."""
    if spec.points is not None or any(s.default for a in spec.axes for s in a.settings):
        return None
    removed = [(axis.name, None) for axis in spec.axes]
    try:
        return _load_point_scene(scene_path, _merge(base, removed), aovs)
    except TexrenderError:
        return None


def _mark_defaults(rows, point_scenes, default_scene) -> None:
    if default_scene is None:
        return
    for row, scene in zip(rows, point_scenes):
        if row is not None:
            row["default"] = scene == default_scene


def _reference_factor(reference: Scene, scenes: Sequence[Scene], points) -> int:
    rw, rh = reference.render.width, reference.render.height
    factor = None
    for scene, point in zip(scenes, points):
        w, h = scene.render.width, scene.render.height
        k = rw // w if w else 0
        if k < 1 or rw != k * w or rh != k * h:
            raise UsageError(f"point {point.label!r} renders {w}x{h} and the reference {rw}x{rh}:"
                             " the reference must have the points' size or an integer multiple "
                             "of it (supersampling)")
        if factor is not None and k != factor:
            raise UsageError("the points of a sweep must all have one size (the reference is "
                             f"{rw}x{rh}; {point.label!r} is {w}x{h})")
        factor = k
    return factor or 1


def _metric_value(row: dict, metric: str):
    image, _, measure = metric.partition(".")
    value = row.get("errors", {}).get(image, {}).get(measure)
    return math.inf if value is None else float(value)


def _finish(doc: dict, rows: list, metric: str) -> None:
    """Pareto flags and gaps over the finished rows, in sweep order."""
    done = [r for r in rows if r is not None]
    stat = doc.get("time_stat", "median")
    coords = [(r["total"][stat], _metric_value(r, metric)) for r in done]
    front = set(pareto_front(coords))
    gaps = front_gap(coords)
    for n, r in enumerate(done):
        r["pareto"] = n in front
        r["front_gap"] = gaps[n] if math.isfinite(gaps[n]) else None
    doc["points"] = done


# ============================================================== tables

def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def _ms(seconds) -> str:
    return "" if seconds is None else f"{seconds * 1000:.1f}"


def _pass_names(rows) -> list[str]:
    return list(dict.fromkeys(n for r in rows for n in r["passes"]))


def _images(doc) -> list[str]:
    return ["beauty"] + list(doc["aovs"])


def csv_text(doc: dict) -> str:
    """``results.csv``: one row per point, times in ms, memory in bytes, errors as fractions."""
    rows = doc["points"]
    passes = _pass_names(rows)
    header = ["label"] + list(doc["axes"]) + [
        "total_ms", "total_min_ms", "total_max_ms", "first_run_ms"]
    header += [f"{p}_ms" for p in passes] + [f"{p}_min_ms" for p in passes] \
        + [f"{p}_max_ms" for p in passes]
    header += ["memory_bytes", "rss_growth_bytes", "triangles"]
    for image in _images(doc):
        header += [f"{image}_rmse", f"{image}_psnr", f"{image}_over"] + \
            ([f"{image}_flip"] if image == "beauty" else [])
    header += ["pareto", "front_gap", "default", "scene", "runs", "key"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        line = [r["label"]] + [r["settings"].get(a, "") for a in doc["axes"]]
        t = r["total"]
        line += [t["median"] * 1e3, t["min"] * 1e3, t["max"] * 1e3, t["first"] * 1e3]
        for key in ("median", "min", "max"):
            line += [r["passes"][p][key] * 1e3 if p in r["passes"] else "" for p in passes]
        line += [r["memory_bytes"], r["rss_growth_bytes"], r["triangles"]]
        for image in _images(doc):
            e = r["errors"][image]
            line += [e["rmse"], "inf" if e["psnr"] is None else e["psnr"], e["over"]]
            if image == "beauty":
                line.append("" if e["flip"] is None else e["flip"])
        line += [int(r["pareto"]), "" if r["front_gap"] is None else r["front_gap"],
                 int(bool(r["default"])), int(bool(r["scene"])), r["runs"], r["key"]]
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in line])
    return buf.getvalue()


def _shown_passes(rows) -> list[str]:
    """Passes worth a column: the largest median is at least 5 % of the largest total."""
    if not rows:
        return []
    top = max(r["total"]["median"] for r in rows)
    return [p for p in _pass_names(rows)
            if max(r["passes"].get(p, {"median": 0.0})["median"] for r in rows) >= 0.05 * top]


def _front_cell(r) -> str:
    if r["pareto"]:
        return "**front**"
    gap = r["front_gap"]
    return "+inf %" if gap is None else f"+{(gap - 1) * 100:.0f} %"


def markdown_table(doc: dict, heading_level: int = 0) -> str:
    """The points as a Markdown table (times in ms, memory in MB, errors), sorted by the
    time the front uses (``time_stat``)."""
    rows = sorted(doc["points"], key=lambda r: r["total"][doc.get("time_stat", "median")])
    passes = _shown_passes(rows)
    shorts = [Axis(a, ()).short for a in doc["axes"]]
    if len(set(shorts)) != len(shorts):
        shorts = list(doc["axes"])
    head = shorts + ["median ms (min-max)", "1st run ms"] + [f"{p} ms" for p in passes] + ["MB"]
    head += ["beauty RMSE", "PSNR dB"]
    if any(r["errors"]["beauty"]["flip"] is not None for r in rows):
        head.append("FLIP")
    head.append(f"> {doc['threshold']:g} %")
    for a in doc["aovs"]:
        head += [f"{a} RMSE", f"{a} > {doc['threshold']:g} %"]
    head += ["front", ""]
    show_flip = "FLIP" in head
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        t = r["total"]
        e = r["errors"]["beauty"]
        cells = [r["settings"].get(a, "") for a in doc["axes"]]
        cells += [f"{_ms(t['median'])} ({_ms(t['min'])}-{_ms(t['max'])})", _ms(t["first"])]
        cells += [_ms(r["passes"].get(p, {}).get("median")) for p in passes]
        cells += [f"{r['memory_bytes'] / 2**20:.1f}", _fmt(e["rmse"]),
                  "inf" if e["psnr"] is None else f"{e['psnr']:.1f}"]
        if show_flip:
            cells.append(_fmt(e["flip"]))
        cells.append(f"{e['over'] * 100:.2f}")
        for a in doc["aovs"]:
            cells += [_fmt(r["errors"][a]["rmse"]), f"{r['errors'][a]['over'] * 100:.2f}"]
        marks = [m for m, on in (("default", r["default"]), ("scene", r["scene"])) if on]
        cells += [_front_cell(r), ", ".join(marks)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reference_line(doc: dict) -> str:
    """One sentence: the reference's overrides, size, time and memory."""
    ref = doc["reference"] or {}
    overrides = ", ".join(f"`{p} = {json.dumps(v)}`" for p, v in ref.get("overrides", [])) \
        or "the scene as given"
    size = f"{ref.get('width')}x{ref.get('height')}"
    sup = f", box-filtered down by {doc['reference_factor']}" if doc["reference_factor"] > 1 \
        else ""
    t = ref.get("total", {})
    return (f"Reference: {overrides} ({size}{sup}; {_ms(t.get('median'))} ms, "
            f"{ref.get('memory_bytes', 0) / 2**20:.1f} MB).")


def markdown_report(doc: dict) -> str:
    """``results.md``: what was swept, on what, and the table."""
    m = doc["machine"]
    base = ", ".join(f"`{p} = {json.dumps(v)}`" for p, v in doc["base_overrides"]) or "none"
    lines = [f"# Sweep: {doc['name']} on `{doc['scene']}`", ""]
    if doc["description"]:
        lines += [doc["description"], ""]
    lines += [
        f"Base overrides: {base}. {reference_line(doc)}",
        f"Compared: beauty{''.join(', ' + a for a in doc['aovs'])}"
        + (f" (shadow of {', '.join(doc['shadow_lights'])})" if doc["shadow_lights"] else "")
        + f". Pareto front on `{doc['metric']}` against the {doc.get('time_stat', 'median')}"
        " total time; "
        f"`front`: on it, or how far off (+x %: some point is at least as good in both and "
        f"x % better in one). Threshold {doc['threshold']:g}: share of pixels whose largest "
        "channel difference exceeds it.",
        f"Times: median of {doc['repeat']} runs (min-max); "
        + ("every run starts with cold caches (environment levels rebuilt, as in a one-shot "
           "`texrender` command). " if doc.get("cold") else
           "`1st run` also builds what later runs reuse (environment levels). ")
        + "MB: the renderer's own buffers (stats memory).",
        f"Machine: {m['cpu']}, {m['available_cores']} of {m['logical_cores']} cores, "
        f"{m['threads']} threads, numba {m['numba']}, numpy {m['numpy']}, Python {m['python']}.",
        "", markdown_table(doc)]
    if doc.get("default_note"):
        lines += [doc["default_note"], ""]
    return "\n".join(lines)


def _write_tables(out_dir: Path, doc: dict, spec: SweepSpec) -> list[Path]:
    paths = [out_dir / "results.json", out_dir / "results.csv", out_dir / "results.md"]
    _write_text(paths[0], json.dumps(_jsonable(doc), indent=1, allow_nan=False) + "\n")
    _write_text(paths[1], csv_text(doc))
    _write_text(paths[2], markdown_report(doc))
    return paths


# ============================================================== the plot

def write_plot(doc: dict, path: Path) -> str | None:
    """``pareto.png``: metric against total time, log axes, the front as a step line, each
    point labelled, the reference's time as a dashed line. Returns None when written, else why
    not (matplotlib missing, nothing finite to plot)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    except ImportError:
        return f"matplotlib is not installed ({PLOT_INSTALL_HINT})"
    rows = doc["points"]
    metric = doc["metric"]
    stat = doc.get("time_stat", "median")
    pts = [(r["total"][stat] * 1e3, _metric_value(r, metric), r) for r in rows]
    pts = [p for p in pts if math.isfinite(p[1])]
    if not pts:
        return f"no point has a finite {metric}"
    positive = [e for _, e, _ in pts if e > 0]
    floor = min(positive) / 3 if positive else 1e-6
    fig = Figure(figsize=(8.0, 5.5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_xscale("log")
    ax.set_yscale("log")
    xs = [t for t, _, _ in pts]
    ys = [max(e, floor) for _, e, _ in pts]
    colours = ["#d62728" if r["pareto"] else "#7f7f7f" for _, _, r in pts]
    ax.scatter(xs, ys, c=colours, s=28, zorder=3)
    front = sorted((t, max(e, floor)) for t, e, r in pts if r["pareto"])
    if front:
        fx, fy = zip(*front)
        ax.step(fx, fy, where="post", color="#d62728", lw=1.2, alpha=0.7, zorder=2,
                label="Pareto front")
    for t, e, r in pts:
        if r["default"] or r["scene"]:
            ax.scatter([t], [max(e, floor)], s=110, facecolors="none", edgecolors="#1f77b4",
                       zorder=4)
    ref = doc.get("reference") or {}
    if ref.get("total"):
        label = ref.get("label", "reference")
        ax.axvline(ref["total"][stat] * 1e3, color="#1f77b4", ls="--", lw=1,
                   label="reference time" + (f" ({label})" if label != "reference" else ""))
    if not positive or any(e <= 0 for _, e, _ in pts):
        ax.axhline(floor, color="#999999", ls=":", lw=1, label="error 0 (drawn here)")
    for axis, fmt in ((ax.xaxis, "{:g}"), (ax.yaxis, "{:.3g}")):
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda v, _, f=fmt: f.format(v)))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(f"total time per render, ms ({stat} of {doc['repeat']} runs)")
    ax.set_ylabel(f"{metric} against the reference")
    ax.set_title(f"{doc['name']}: {Path(doc['scene']).name}", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper right")  # slow and wrong: rarely a point there
    ax.set_xlim(ax.get_xlim())
    ax.set_ylim(ax.get_ylim())
    fig.tight_layout()
    _label_points(ax, [(t, max(e, floor), r) for t, e, r in pts], fig.dpi)
    _write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    return None


def _label_points(ax, pts, dpi: float) -> None:
    """Label each point beside it, trying a few positions and taking the first whose box
    overlaps no earlier label and no point (else the least overlapping one)."""
    size = 7.0
    scale = dpi / 72.0  # points to pixels
    anchors = ax.transData.transform([(x, y) for x, y, _ in pts])
    dots = [(ax_ - 4, ay - 4, ax_ + 4, ay + 4) for ax_, ay in anchors]
    placed: list[tuple[float, float, float, float]] = []
    frame = tuple(ax.bbox.extents)  # the axes in pixels: labels should stay inside

    def overlap(a, b):
        w = min(a[2], b[2]) - max(a[0], b[0])
        h = min(a[3], b[3]) - max(a[1], b[1])
        return w * h if w > 0 and h > 0 else 0.0

    for n, ((x, y, r), (px, py)) in enumerate(zip(pts, anchors)):
        marks = [m for m, on in (("default", r["default"]), ("scene", r["scene"])) if on]
        text = r["label"] + (f" ({', '.join(marks)})" if marks else "")
        w, h = 0.62 * size * len(text), 1.3 * size  # points
        best = None
        for dx, dy in ((4, 3), (4, -11), (-4 - w, 3), (-4 - w, -11), (4, 13), (-w / 2, -21),
                       (4, -21), (-w / 2, 13)):
            box = (px + dx * scale, py + dy * scale, px + (dx + w) * scale,
                   py + (dy + h) * scale)
            inside = overlap(box, frame) / ((box[2] - box[0]) * (box[3] - box[1]))
            cost = sum(overlap(box, b) for b in placed) + sum(
                overlap(box, d) for m, d in enumerate(dots) if m != n) + (1 - inside) * 1e6
            if best is None or cost < best[0]:
                best = (cost, dx, dy, box)
            if cost == 0:
                break
        _, dx, dy, box = best
        placed.append(box)
        ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points", fontsize=size,
                    fontweight="bold" if marks else "normal")


# ============================================================== presets

def converged_reference(scene: Scene) -> tuple[Override, ...]:
    """texrender's own exact image of ``scene`` as overrides: every covered sample shaded, as
    many samples as its size allows (CONVERGED_SAMPLES, or fewer where width x height x
    samples would pass the 2**28 limit), ray-traced shadows for every light that casts
    shadows, and every texture box-filtered exactly (``sat``: the integral of its texels over
    each sample's footprint). ``texrender sweep`` compares against it when neither a preset
    nor ``--reference`` says otherwise."""
    from texrender.scene.loader import MAX_IMAGE_SAMPLES

    pixels = scene.render.width * scene.render.height
    samples = max(1, min(CONVERGED_SAMPLES, MAX_IMAGE_SAMPLES // pixels))
    over: list[Override] = [("render.shading", "sample"), ("render.samples", samples)]
    for i, light in enumerate(scene.lights):
        if light.shadow.technique != "none":
            over.append((f"lights[{i}].shadow.technique", "raytraced"))
    for name in scene.textures:
        over.append((child_key(child_key("textures", name), "filter"), "sat"))
    return tuple(over)


def preset(name: str, scene: Scene, *, target: str | None = None, work_dir=None) -> SweepSpec:
    """The sweep for one of the common questions, on ``scene`` (loaded with the sweep's base
    overrides): ``shadows``, ``textures``, ``envmap``, ``displacement``, ``antialiasing``
    (docs/sweep.md). ``target`` picks the light (index or name), texture or material; by
    default the first one that fits. ``work_dir`` is where ``envmap`` writes its resized
    maps. A scene without what the preset needs is a UsageError."""
    builders = {"shadows": _preset_shadows, "textures": _preset_textures,
                "envmap": _preset_envmap, "displacement": _preset_displacement,
                "antialiasing": _preset_antialiasing}
    if name not in builders:
        raise UsageError(f"--preset {name!r}: unknown preset; choose one of "
                         f"{', '.join(PRESETS)}")
    if target is not None and name in ("envmap", "antialiasing"):
        raise UsageError(f"--target does not apply to --preset {name}")
    return builders[name](scene, target=target, work_dir=work_dir)


def _where(scene: Scene) -> str:
    return str(scene.path) if scene.path is not None else "the scene"


def _preset_shadows(scene: Scene, target=None, work_dir=None) -> SweepSpec:
    if not scene.lights:
        raise UsageError(f"--preset shadows: {_where(scene)} has no [[lights]]")
    if target is not None:
        names = [l.name for l in scene.lights]
        if target in names:
            index = names.index(target)
        elif target.isdigit() and int(target) < len(scene.lights):
            index = int(target)
        else:
            raise UsageError(f"--target {target!r}: no such light (lights: "
                             f"{', '.join(f'{i} {n}' for i, n in enumerate(names))})")
    else:
        index = next((i for i, l in enumerate(scene.lights) if l.shadow.technique != "none"),
                     0)
    light: Light = scene.lights[index]
    key = f"lights[{index}].shadow"
    techniques = ["hard", "pcf", "vsm"] + (["pcss"] if light.shadow.light_size > 0 else [])
    # A point light's map is six cube faces: 4096 would be 6 x 16 M texels per map.
    resolutions = [256, 512, 1024, 2048] + ([4096] if light.type != "point" else [])
    d = Shadow()
    axes = (Axis(f"{key}.technique", tuple(Setting(t, ((f"{key}.technique", t),),
                                                   t == d.technique) for t in techniques)),
            Axis(f"{key}.resolution", tuple(Setting(str(r), ((f"{key}.resolution", r),),
                                                    r == d.resolution) for r in resolutions)))
    reference: tuple[Override, ...] = ((f"{key}.technique", "raytraced"),)
    soft = ""
    if light.shadow.light_size > 0:
        reference += ((f"{key}.kernel", 8),)
        soft = (f" The light has light_size {light.shadow.light_size:g}, so the reference is "
                "ray-traced soft shadows (8 x 8 rays) and pcss is swept too.")
    return SweepSpec(
        axes=axes, reference=reference, aovs=("shadow",), name="shadows",
        description=(f"Shadow technique x map resolution of light {index} "
                     f"({light.name}, {light.type}) against ray-traced visibility.{soft}"),
        reference_label="raytraced",
        default_note=(f"Renderer default: technique {d.technique!r}, resolution "
                      f"{d.resolution}; the scene sets {light.shadow.technique!r}, "
                      f"{light.shadow.resolution}."))


def _albedo_texture(scene: Scene) -> str | None:
    for obj in scene.objects:
        material = scene.materials.get(obj.material)
        if material is None:
            continue
        albedo = material.albedo
        if isinstance(albedo, str):
            return albedo
        if isinstance(albedo, TextureBinding):
            return albedo.texture
    return None


def _preset_textures(scene: Scene, target=None, work_dir=None) -> SweepSpec:
    if target is not None:
        if target not in scene.textures:
            known = ", ".join(scene.textures) or "none"
            raise UsageError(f"--target {target!r}: no such texture (textures: {known})")
        name = target
    else:
        name = _albedo_texture(scene)
        if name is None:
            raise UsageError(f"--preset textures: no object of {_where(scene)} has a textured "
                             "albedo (albedo = \"<texture>\")")
    key = child_key("textures", name)
    d = Texture()
    fkey, akey = f"{key}.filter", f"{key}.max_anisotropy"
    points = [Point((f, ""), ((fkey, f),), f == d.filter)
              for f in ("nearest", "bilinear", "trilinear", "sat")]
    points += [Point(("anisotropic", str(n)), ((fkey, "anisotropic"), (akey, n)),
                     d.filter == "anisotropic" and n == d.max_anisotropy)
               for n in (2, 4, 8, 16)]
    axes = (Axis(fkey, ()), Axis(akey, ()))
    k = 4
    w, h = scene.render.width, scene.render.height
    # k x k sub-pixels already sample each pixel's edges k^2 times: fewer samples suffice.
    samples = max(1, -(-scene.render.samples // (k * k)))
    reference = (("render.width", w * k), ("render.height", h * k),
                 ("render.samples", samples), (fkey, "sat"))
    current = scene.textures[name]
    return SweepSpec(
        axes=axes, points=tuple(points), reference=reference, aovs=("albedo",),
        name="textures",
        description=(f"Filter x anisotropy of texture {name!r} against a {k} x {k} "
                     "supersampled render (summed-area box filter per sub-pixel, box-filtered "
                     "down: the pixel's box integral). max_anisotropy only applies to "
                     "anisotropic, so the other filters appear once."),
        reference_label=f"{k}x{k} supersampled sat",
        default_note=(f"Renderer default: filter {d.filter!r} (max_anisotropy "
                      f"{d.max_anisotropy}, lod_bias {d.lod_bias:g}); the scene sets "
                      f"{current.filter!r}, max_anisotropy {current.max_anisotropy}."))


def _preset_envmap(scene: Scene, target=None, work_dir=None) -> SweepSpec:
    from texrender.textures import envmaps as em

    env = scene.environment
    if env is None:
        raise UsageError(f"--preset envmap: {_where(scene)} has no [environment]")
    if env.mapping == "sphere":
        raise UsageError("--preset envmap: the environment is a sphere map, which is tied to "
                         "the camera; the preset resamples lat-long and cube maps")
    if "{face}" in str(env.file):
        raise UsageError("--preset envmap: the environment is six face files; convert it to "
                         "one image first (texrender envmap convert)")
    if work_dir is None:
        raise UsageError("--preset envmap needs a directory for its resized maps")
    source = em.load_environment(env.file, env.mapping)
    full = em.default_size(source, "latlong")
    heights = sorted({max(16, full // f) for f in (16, 8, 4, 2, 1)})
    folder = Path(work_dir) / "envmaps"
    folder.mkdir(parents=True, exist_ok=True)
    tag = file_sha256(env.file)[:8]
    points = []
    for mapping in ("latlong", "cube"):
        for h in heights:
            size = h if mapping == "latlong" else max(1, h // 2)
            path = folder / f"{Path(env.file).stem}-{tag}.{mapping}{size}.exr"
            if not path.exists():
                em.save_environment(em.convert(source, mapping, size), path)
            label = f"{h}" if mapping == "latlong" else f"{size}"
            points.append(Point((mapping, label),
                                (("environment.file", str(path)),
                                 ("environment.mapping", mapping)),
                                mapping == "latlong" and h == full))
    axes = (Axis("environment.mapping", ()), Axis("size", ()))
    return SweepSpec(
        axes=axes, points=tuple(points), reference=(), aovs=(), name="envmap",
        description=(f"Environment map {Path(env.file).name} ({full} rows lat-long) resized "
                     "with `texrender envmap convert` (filtered) to lat-long maps of "
                     f"{', '.join(map(str, heights))} rows and cube maps of half that face "
                     "size (the same angular resolution at the horizon), against the scene's "
                     "own map. The renderer has no environment filter key: every lookup is "
                     "trilinear over the reflection cone (docs/environment-maps.md), so the "
                     "second axis is how the map is stored. Only the beauty shows the map "
                     "(the `reflection` AOV is the reflection vector)."),
        reference_label="the scene's map", cold=True,
        default_note=("Default: the map as given (the reference). The `default` row is the "
                      "same resolution after a resampling round trip."))


def _preset_displacement(scene: Scene, target=None, work_dir=None) -> SweepSpec:
    used = {obj.material for obj in scene.objects}
    if target is not None:
        if target not in scene.materials:
            raise UsageError(f"--target {target!r}: no such material (materials: "
                             f"{', '.join(scene.materials) or 'none'})")
        if scene.materials[target].displacement is None:
            raise UsageError(f"--target {target!r}: material has no displacement table")
        name = target
    else:
        name = next((n for n, m in scene.materials.items()
                     if m.displacement is not None and n in used), None)
        if name is None:
            raise UsageError(f"--preset displacement: no material of {_where(scene)} used by "
                             "an object has a displacement table")
    material = scene.materials[name]
    d = material.displacement
    key = child_key("materials", name)
    # The material's displacement table as written, without its tessellation keys.
    table = {f.name: getattr(d, f.name) for f in dataclasses.fields(d)
             if f.name not in ("subdivisions", "max_edge_pixels")
             and getattr(d, f.name) is not None}
    dkey, bkey = f"{key}.displacement", f"{key}.bump"
    settings = [Setting("bump", ((dkey, None), (bkey, {"texture": d.texture,
                                                       "scale": d.scale}))),
                Setting("vertices", ((dkey, {**table, "subdivisions": 0}),))]
    settings += [Setting(f"subdiv{n}", ((dkey, {**table, "subdivisions": n}),))
                 for n in (1, 2, 3, 4)]
    # Without either tessellation key the loader tessellates to DEFAULT_EDGE_PIXELS.
    settings += [Setting(f"edge{e:g}px", ((dkey, {**table, "max_edge_pixels": float(e)}),),
                         default=float(e) == DEFAULT_EDGE_PIXELS)
                 for e in (8, 4, 2, 1)]
    reference = ((dkey, {**table, "max_edge_pixels": 0.5}),)
    current = ("subdivisions " + str(d.subdivisions) if d.subdivisions is not None else
               f"max_edge_pixels {d.max_edge_pixels:g}" if d.max_edge_pixels is not None else
               "no tessellation")
    return SweepSpec(
        axes=(Axis(dkey, tuple(settings)),), reference=reference, aovs=("normal",),
        name="displacement",
        description=(f"Material {name!r}: bump mapping with the displacement's height field "
                     "(the silhouette does not move), displacement of the mesh's own vertices, "
                     "uniform subdivision levels and adaptive tessellation to a screen edge "
                     "length, against adaptive tessellation to 0.5 pixel."
                     + (" `bump` replaces the material's own bump map." if material.bump
                        else "")),
        reference_label="edge 0.5 px",
        default_note=(f"Renderer default: with neither subdivisions nor max_edge_pixels the "
                      f"surface tessellates to {DEFAULT_EDGE_PIXELS:g}-pixel edges "
                      f"(`edge{DEFAULT_EDGE_PIXELS:g}px`); `vertices` (subdivisions = 0) moves "
                      f"the mesh's own vertices only; the scene sets {current}."))


def _preset_antialiasing(scene: Scene, target=None, work_dir=None) -> SweepSpec:
    d = RenderSettings()
    samples = (1, 2, 4, 8, 16, 32)
    axes = (Axis("render.shading", tuple(Setting(m, (("render.shading", m),), m == d.shading)
                                         for m in SHADING_MODES)),
            Axis("render.samples", tuple(Setting(str(s), (("render.samples", s),),
                                                 s == d.samples) for s in samples)))
    # One sample is one render in every mode (a pixel's one sample is the pixel): once.
    points = [p for p in cartesian(axes) if p.labels[1] != "1" or p.labels[0] == "pixel"]
    return SweepSpec(
        axes=axes, points=tuple(points),
        reference=(("render.shading", "sample"), ("render.samples", CONVERGED_SAMPLES)),
        aovs=(), name="antialiasing",
        description=("Samples per pixel (box filter) in each shading mode, against texrender's "
                     f"converged render (every sample shaded, {CONVERGED_SAMPLES} samples): "
                     "`pixel` shades each triangle once per pixel, so its samples smooth "
                     "geometric edges only; `sample` shades every covered sample and converges "
                     "on texture, shadow and reflection edges too; `adaptive` shades per sample "
                     "only where neighbouring pixels differ. At one sample the three are the "
                     "same render, swept once."),
        reference_label=f"sample, {CONVERGED_SAMPLES} samples",
        default_note=(f"Renderer default: shading = {d.shading}, samples = {d.samples}; the "
                      f"scene sets {scene.render.shading}, {scene.render.samples}."))
