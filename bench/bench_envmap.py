"""Environment-map benchmark: what one lookup adds per reflective pixel, and the build cost.

The pattern is the classic one: a mirror sphere filling a 1280x720 frame (every pixel hits it),
its reflection directions and cone widths computed analytically per pixel (the cone from the
change of r to the next pixel right and down). The lookup cost is the time of a kernel that
looks every pixel up minus that of the same kernel writing ``r * cone`` instead, best of
``--repeat`` runs, for 1 thread and for all threads: wall-clock per pixel (what a frame gains)
and CPU time per lookup (what a core spends; robust to other processes taking turns, not to a
busy sibling hyperthread, so note the load average printed with it). Also measured: building
an EnvMap (MIP levels, roughness prefiltering, SH9) and the atan2 approximation's error.

``--doc`` runs the accuracy-against-time study instead and writes
docs/environment-maps-accuracy.md: a mirror sphere in the lat-long map, every mapping (lat-long,
cube, sphere), map resolution and filter against the exact reflection of the analytic sphere
(a NumPy reference: per pixel, the analytic hit, its normal, r = 2(n.v)n - v at K x K
sub-pixel positions, each looked up bilinearly in the source map, averaged), and the time an
environment reflection adds to the renderer's shading pass per reflective pixel.

    .venv/bin/python bench/bench_envmap.py [--map FILE] [--repeat N] [--json]
    .venv/bin/python bench/bench_envmap.py --doc [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from texrender.jit import parallel_kernel, prange, set_threads
from texrender.output import write_text
from texrender.shading import envmap as em
from texrender.textures import envmaps

ROOT = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 1280, 720


def mirror_sphere(width=WIDTH, height=HEIGHT, distance=1.5, fov=40.0):
    """World-space reflection directions (H, W, 3) and cone widths (H, W) of a unit mirror
    sphere at the origin seen from (0, 0, distance) looking down -z."""
    half = math.tan(math.radians(fov) / 2.0)

    def reflection(px, py):
        x = (2.0 * px / height - width / height) * half
        y = (1.0 - 2.0 * py / height) * half
        d = np.stack([x, y, -np.ones_like(x)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = np.array([0.0, 0.0, distance])
        b = d @ o
        t = -b - np.sqrt(np.maximum(b * b - (o @ o - 1.0), 0.0))
        n = o + t[..., None] * d
        v = -d
        return 2.0 * np.sum(n * v, axis=-1, keepdims=True) * n - v

    py, px = np.mgrid[0:height, 0:width] + 0.5
    r = reflection(px, py)
    cone = np.maximum(np.linalg.norm(reflection(px + 1.0, py) - r, axis=-1),
                      np.linalg.norm(reflection(px, py + 1.0) - r, axis=-1))
    return r.astype(np.float32), cone.astype(np.float32)


@parallel_kernel
def _baseline_kernel(dirs, cones, out):
    for y in prange(dirs.shape[0]):
        for x in range(dirs.shape[1]):
            c = cones[y, x]
            out[y, x, 0] = dirs[y, x, 0] * c
            out[y, x, 1] = dirs[y, x, 1] * c
            out[y, x, 2] = dirs[y, x, 2] * c


@parallel_kernel
def _lookup_kernel(env_data, env_info, dirs, cones, out):
    for y in prange(dirs.shape[0]):
        for x in range(dirs.shape[1]):
            r, g, b = em.env_lookup(env_data, env_info, dirs[y, x, 0], dirs[y, x, 1],
                                    dirs[y, x, 2], cones[y, x])
            out[y, x, 0] = r
            out[y, x, 1] = g
            out[y, x, 2] = b


@parallel_kernel
def _batch_kernel(env_data, env_info, rec, rays, work, out):
    """Row by row through env_lookup_batch, as the shading kernel defers mirror lookups."""
    no_box = env_data[0:0]  # a map at infinity
    for y in prange(rec.shape[0]):
        em.env_lookup_batch(env_data, env_info, no_box, rec[y], 0, rec.shape[2], False, rays,
                            work[y], out[y])


@parallel_kernel
def _rough_kernel(env_data, env_info, dirs, cones, roughness, out):
    for y in prange(dirs.shape[0]):
        for x in range(dirs.shape[1]):
            r, g, b = em.env_lookup_roughness(env_data, env_info, dirs[y, x, 0], dirs[y, x, 1],
                                              dirs[y, x, 2], roughness, cones[y, x])
            out[y, x, 0] = r
            out[y, x, 1] = g
            out[y, x, 2] = b


def _best(fn, repeat):
    """(best wall-clock seconds, best CPU seconds of this process) over ``repeat`` runs."""
    fn()  # compile / warm caches
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def run(map_path: Path, matcap: Path, repeat: int) -> dict:
    dirs, cones = mirror_sphere()
    out = np.empty_like(dirs)
    pixels = dirs.shape[0] * dirs.shape[1]
    results = {"pixels": pixels, "map": str(map_path), "cone_median_rad": float(np.median(cones)),
               "load_average_1min": os.getloadavg()[0]}

    em._CACHE.clear()
    t = time.perf_counter()
    env = em.build_envmap(map_path)
    results["build_latlong_s"] = time.perf_counter() - t
    ll = envmaps.load_environment(map_path, "latlong")
    t = time.perf_counter()
    for r in env.roughness_levels:
        envmaps.prefilter_latlong(ll, r)
    results["prefilter_s"] = time.perf_counter() - t
    t = time.perf_counter()
    envmaps.sh9_project(ll)
    results["sh9_s"] = time.perf_counter() - t
    sphere = em.build_envmap(matcap, "sphere")

    threads_all = numba.config.NUMBA_NUM_THREADS
    rec = np.zeros((dirs.shape[0], em.BATCH_REC, dirs.shape[1]), dtype=np.float32)
    rec[:, em.BR_X:em.BR_Z + 1] = dirs.transpose(0, 2, 1)
    rec[:, em.BR_CONE] = cones
    work = np.empty((dirs.shape[0], em.BATCH_WORK, dirs.shape[1]), dtype=np.float32)
    no_rays = np.zeros((6, 3))  # direction records do not use the camera
    cases = {
        "latlong": lambda: _lookup_kernel(env.data, env.info, dirs, cones, out),
        "latlong_batched": lambda: _batch_kernel(env.data, env.info, rec, no_rays, work, out),
        "latlong_rough0.3": lambda: _rough_kernel(env.data, env.info, dirs, cones,
                                                  np.float32(0.3), out),
        "sphere": lambda: _lookup_kernel(sphere.data, sphere.info, dirs, cones, out),
    }
    for threads in sorted({1, threads_all}):
        set_threads(threads)
        base_wall, base_cpu = _best(lambda: _baseline_kernel(dirs, cones, out), repeat)
        for name, fn in cases.items():
            wall, cpu = _best(fn, repeat)
            # Wall-clock: what the frame gains per pixel; CPU: what one lookup costs a core.
            results[f"{name}_wall_ns_per_px_{threads}t"] = (wall - base_wall) / pixels * 1e9
            results[f"{name}_cpu_ns_per_lookup_{threads}t"] = (cpu - base_cpu) / pixels * 1e9
    set_threads(threads_all)

    y = np.linspace(-1.0, 1.0, 2001, dtype=np.float32)
    gy, gx = np.meshgrid(y, y, indexing="ij")
    approx = np.empty(gy.size, dtype=np.float32)
    em.atan2_many(gy.ravel(), gx.ravel(), approx)
    exact = np.arctan2(gy.ravel().astype(np.float64), gx.ravel().astype(np.float64))
    diff = np.abs(approx - exact)
    results["atan2_max_error_rad"] = float(np.minimum(diff, 2.0 * np.pi - diff).max())
    return results


# ---------------------------------------------------------------- accuracy study (--doc)

STUDY_SIZE = 320        # accuracy images are STUDY_SIZE^2; the sphere nearly fills the height
STUDY_DISTANCE = 3.0
STUDY_FOV = 40.0
FILTERS = {0.0: "bilinear, level 0", 0.5: "cone x 0.5", 1.0: "cone (default)", 2.0: "cone x 2"}
REFERENCE_TIERS = ((16, 8.0), (64, 32.0))  # (sub-samples per axis, largest cone in texels)


def _sphere_reflection(view, px, py):
    """Reflection directions (..., 3) float64 and hit mask of the unit sphere at the origin
    for continuous pixel positions ``px``, ``py`` through the view's ray table."""
    o = view.rays[0] + px[..., None] * view.rays[1] + py[..., None] * view.rays[2]
    d = view.rays[3] + px[..., None] * view.rays[4] + py[..., None] * view.rays[5]
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    b = np.sum(o * d, axis=-1)
    disc = b * b - (np.sum(o * o, axis=-1) - 1.0)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    n = o + t[..., None] * d  # on the unit sphere the hit point is the normal
    v = -d
    return 2.0 * np.sum(n * v, axis=-1, keepdims=True) * n - v, disc > 0.0


def sphere_pixels(view):
    """Per pixel: the reflection at the pixel centre, the cone width (the larger change of r
    across the pixel, from its left to its right edge and top to bottom: the analytic
    footprint the renderer's derivatives approximate), and whether the whole pixel is on
    the sphere (its four corners hit: the projected sphere is convex)."""
    py, px = np.mgrid[0:view.height, 0:view.width].astype(np.float64)
    r, _ = _sphere_reflection(view, px + 0.5, py + 0.5)
    interior = np.ones(px.shape, dtype=bool)
    for a in (0.0, 1.0):
        for b in (0.0, 1.0):
            interior &= _sphere_reflection(view, px + a, py + b)[1]
    def at(x, y):
        return _sphere_reflection(view, x, y)[0]

    dx = at(px + 1.0, py + 0.5) - at(px, py + 0.5)
    dy = at(px + 0.5, py + 1.0) - at(px + 0.5, py)
    cone = np.maximum(np.linalg.norm(dx, axis=-1), np.linalg.norm(dy, axis=-1))
    return r, np.where(interior, cone, 0.0), interior


def _reference_pixels(ll, view, ys, xs, k, chunk=1 << 19):
    """Box average over each pixel (ys, xs) of the source's bilinear value in the reflected
    direction at k x k stratified sub-pixel positions: (n, 3) float64."""
    sub = (np.arange(k) + 0.5) / k
    sx = np.tile(sub, k)
    sy = np.repeat(sub, k)
    out = np.empty((len(ys), 3))
    step = max(1, chunk // (k * k))
    for lo in range(0, len(ys), step):
        y, x = ys[lo:lo + step, None], xs[lo:lo + step, None]
        r, _ = _sphere_reflection(view, x + sx, y + sy)
        u, v = envmaps.latlong_uv(r.reshape(-1, 3))
        out[lo:lo + step] = ll.sample_level(0, u, v).reshape(-1, k * k, 3).mean(axis=1)
    return out


def reference_image(ll, view, cone, interior):
    """The exact reflection of the analytic sphere, box-filtered over each pixel; pixels whose
    cone spans more than the last tier's texels are left out (``resolved`` False)."""
    ref = np.zeros(cone.shape + (3,))
    resolved = np.zeros(cone.shape, dtype=bool)
    texels = cone * ll.height / np.pi  # footprint in source texels
    lookups, low = 0, -1.0
    tiers = []
    for k, high in REFERENCE_TIERS:
        sel = interior & (texels > low) & (texels <= high)
        ys, xs = np.nonzero(sel)
        ref[ys, xs] = _reference_pixels(ll, view, ys, xs, k)
        resolved |= sel
        lookups += len(ys) * k * k
        tiers.append((k, low, high, len(ys)))
        low = high
    # The reference's own error: the first tier again with 3x the sub-samples per axis.
    rng = np.random.default_rng(0)
    k0 = REFERENCE_TIERS[0][0]
    first = np.flatnonzero((interior & (texels <= REFERENCE_TIERS[0][1])).ravel())
    pick = rng.choice(first, size=min(2000, len(first)), replace=False)
    ys, xs = np.unravel_index(pick, cone.shape)
    finer = _reference_pixels(ll, view, ys, xs, 3 * k0)
    self_error = float(np.sqrt(np.mean((finer - ref[ys, xs]) ** 2)))
    return ref, resolved, {"lookups": lookups, "tiers": tiers, "self_rmse": self_error,
                           "unresolved": int((interior & ~resolved).sum())}


def _errors(image, ref, mask) -> dict:
    diff = image[mask].astype(np.float64) - ref[mask]
    rmse = float(np.sqrt(np.mean(diff ** 2)))
    return {"rmse": rmse, "rel_rmse": rmse / float(ref[mask].mean()),
            "max": float(np.abs(diff).max()), "p99": float(np.percentile(np.abs(diff), 99))}


def _maps(ll, quick):
    """(mapping, size label, map) of every variant studied, converted from the source."""
    h = ll.height
    out = [("latlong", f"{2 * h} x {h} (source)", ll)]
    for size in ((h // 2, h // 4) if quick else (h // 2, h // 4, h // 8)):
        out.append(("latlong", f"{2 * size} x {size}", envmaps.convert(ll, "latlong", size)))
    for n in ((h // 2, h // 8) if quick else (h // 2, h // 4, h // 8)):
        out.append(("cube", f"6 x {n}^2", envmaps.convert(ll, "cube", n)))
    for n in ((h, h // 4) if quick else (2 * h, h, h // 2)):
        out.append(("sphere", f"{n}^2", envmaps.convert(ll, "sphere", n)))
    return out


def _rendered_labels(h):
    """The variant of each mapping the renderer is run with (files of the same resolution
    at the horizon: lat-long H, cube faces H/2, sphere diameter H)."""
    return {"latlong": f"{2 * h} x {h} (source)", "cube": f"6 x {h // 2}^2", "sphere": f"{h}^2"}


def _envmap_for(mapping, env, view):
    return em.build_envmap(env, mapping, roughness_levels=(),
                           camera_from_world=view.camera_from_world if mapping == "sphere"
                           else None)


# A room around the study's sphere for the box-projected (local) map: 10 units wide, the
# map captured at its centre.
STUDY_BOX = {"box_min": [-5.0, -5.0, -5.0], "box_max": [5.0, 5.0, 5.0], "centre": [0.0, 0.0, 0.0]}


def _mirror_scene(env_file, mapping, size, distance, segments, reflect=True, roughness=0.0,
                  box=False):
    from texrender.scene import parse_scene

    material = ({"albedo": [0.0, 0.0, 0.0],
                 "reflect": {"strength": 1.0, "fresnel": "none", "roughness": roughness}}
                if reflect else {"albedo": [0.5, 0.5, 0.5]})
    w, h = size
    return parse_scene({
        "render": {"width": w, "height": h, "samples": 1, "ambient": [0.0, 0.0, 0.0]},
        "camera": {"eye": [0.0, 0.0, distance], "look_at": [0.0, 0.0, 0.0],
                   "fov": STUDY_FOV},
        "materials": {"m": material},
        "environment": {"file": str(env_file), "mapping": mapping, "visible": False,
                        **(STUDY_BOX if box else {})},
        "objects": [{"mesh": "sphere", "radius": 1.0, "segments": list(segments),
                     "material": "m"}],
    })


def study(map_path: Path, doc: Path, quick: bool = False) -> dict:
    import texrender
    from texrender.camera import make_view

    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    size = 160 if quick else STUDY_SIZE
    repeat = 2 if quick else 7
    view = make_view("perspective", (0.0, 0.0, STUDY_DISTANCE), (0.0, 0.0, 0.0),
                     (0.0, 1.0, 0.0), size, size, 0.1, 100.0, fov=STUDY_FOV)
    ll = envmaps.load_environment(map_path, "latlong")
    r, cone, interior = sphere_pixels(view)
    t = time.perf_counter()
    ref, resolved, ref_info = reference_image(ll, view, cone, interior)
    ref_info["seconds"] = time.perf_counter() - t
    ref_info["interior"] = int(interior.sum())
    texels = cone[interior] * ll.height / np.pi
    ref_info["cone_texels"] = (float(texels.min()), float(np.median(texels)), float(texels.max()))

    # Every variant through the renderer's lookup (env_lookup) on the exact reflection
    # directions and cones: the map's error alone, no tessellation.
    dirs = np.ascontiguousarray(r, dtype=np.float32)
    cones = np.ascontiguousarray(cone, dtype=np.float32)
    t_dirs, t_cones = mirror_sphere()
    t_out = np.empty_like(t_dirs)
    out = np.empty_like(dirs)
    threads_all = numba.config.NUMBA_NUM_THREADS
    set_threads(1)
    base_wall, base_cpu = _best(lambda: _baseline_kernel(t_dirs, t_cones, t_out), repeat)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for mapping, label, env in _maps(ll, quick):
            packed = _envmap_for(mapping, env, view)
            rendered = _rendered_labels(ll.height)[mapping] == label
            filters = FILTERS if rendered and mapping != "cube" else {1.0: FILTERS[1.0]}
            for scale, name in filters.items():
                c = np.ascontiguousarray(cones * np.float32(scale))
                _lookup_kernel(packed.data, packed.info, dirs, c, out)
                row = {"mapping": mapping, "size": label, "filter": name,
                       **_errors(out, ref, resolved)}
                tc = np.ascontiguousarray(t_cones * np.float32(scale))
                _, cpu = _best(lambda: _lookup_kernel(packed.data, packed.info, t_dirs, tc,
                                                      t_out), repeat)
                row["lookup_ns"] = (cpu - base_cpu) / t_dirs.shape[0] / t_dirs.shape[1] * 1e9
                rows.append(row)
            if rendered:
                files[mapping] = (label, Path(tmp) / f"{mapping}.exr", env)
        for mapping, (label, path, env) in files.items():
            envmaps.save_environment(env, path)
        set_threads(threads_all)

        # The whole renderer: a tessellated mirror sphere, 1 sample per pixel, against the
        # same reference (adds the polygonal sphere's normals and silhouette).
        renders = []
        seg_list = ((64, 32), (1024, 512)) if quick else ((64, 32), (256, 128), (1024, 512))
        for mapping, (label, path, _) in files.items():
            for segments in (seg_list if mapping == "latlong" else seg_list[-1:]):
                res = texrender.render(_mirror_scene(path, mapping, (size, size),
                                                     STUDY_DISTANCE, segments))
                renders.append({"mapping": mapping, "size": label, "segments": segments,
                                **_errors(res.image, ref, resolved)})

        # Time: the shading pass with a reflective sphere minus the same frame with a
        # diffuse one (no environment pass), 1280x720, every pixel on the sphere.
        timing = {"pixels": WIDTH * HEIGHT, "repeat": repeat}
        cases = {"diffuse (no reflection)": _mirror_scene(files["latlong"][1], "latlong",
                                                          (WIDTH, HEIGHT), 1.5, (256, 128),
                                                          reflect=False)}
        for mapping, (label, path, _) in files.items():
            cases[f"{mapping} {label}"] = _mirror_scene(path, mapping, (WIDTH, HEIGHT), 1.5,
                                                        (256, 128))
        for mapping in ("latlong", "sphere"):
            label, path, _ = files[mapping]
            cases[f"{mapping} {label}, roughness 0.3"] = _mirror_scene(
                path, mapping, (WIDTH, HEIGHT), 1.5, (256, 128), roughness=0.3)
        label, path, _ = files["latlong"]
        cases[f"latlong {label}, box-projected"] = _mirror_scene(
            path, "latlong", (WIDTH, HEIGHT), 1.5, (256, 128), box=True)
        for threads in sorted({1, threads_all}):
            best = {name: math.inf for name in cases}
            env_pass = {}
            for name, scene in cases.items():  # warm: compile, build and cache the maps
                res = texrender.render(scene, threads=threads)
                env_pass[name] = res.stats["passes"].get("environment", 0.0)
                covered = int((res.alpha > 0).sum())
            for _ in range(repeat):
                for name, scene in cases.items():
                    res = texrender.render(scene, threads=threads)
                    best[name] = min(best[name], res.stats["passes"]["shade"])
            base = best["diffuse (no reflection)"]
            timing[threads] = {name: {"shade_ms": best[name] * 1e3,
                                      "delta_ns": (best[name] - base) / covered * 1e9,
                                      "env_pass_ms": env_pass[name] * 1e3}
                               for name in cases}
            timing["covered"] = covered
    set_threads(threads_all)
    results = {"reference": ref_info, "rows": rows, "renders": renders, "timing": timing,
               "size": size, "map": map_path, "source_height": ll.height,
               "load": (load_start, os.getloadavg()[0]), "threads": threads_all,
               "seconds": time.perf_counter() - t_start}
    write_text(doc, format_study(results))
    return results


def _shown(path) -> str:
    path = Path(path)
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def format_study(res: dict) -> str:
    ref = res["reference"]
    size = res["size"]
    h = res["source_height"]
    lo, med, hi = ref["cone_texels"]
    tiers = ", ".join(f"{k} x {k} sub-samples for cones up to {high:g} texels ({n} pixels)"
                      for k, _, high, n in ref["tiers"])
    tm = res["timing"]
    threads = sorted(k for k in tm if isinstance(k, int))
    lines = [
        "# Environment maps: accuracy against time",
        "",
        "*Generated by `.venv/bin/python bench/bench_envmap.py --doc`; edit the script, not "
        "this file.*",
        "",
        "The classic test of an environment map: a mirror sphere in a distant environment, "
        "whose exact reflection is known. Every mapping (lat-long, cube, sphere), map "
        "resolution and lookup filter is compared with it, and the time a reflection adds to "
        "the renderer's shading pass is measured per reflective pixel. "
        "docs/environment-maps.md describes the mappings and the lookups.",
        "",
        "## Set-up",
        "",
        f"- Source: `{_shown(res['map'])}`, "
        f"{2 * h} x {h} HDR lat-long (linear RGB; its mean is the scale of the errors below).",
        f"- View: a unit mirror sphere at the origin seen from (0, 0, {STUDY_DISTANCE:g}), "
        f"vertical field of view {STUDY_FOV:g} degrees, {size} x {size} pixels; errors are "
        f"over the {ref['interior'] - ref['unresolved']} pixels wholly on the sphere whose "
        "reference is resolved (the silhouette's partial pixels are an anti-aliasing matter, "
        "not the map's).",
        "- **Reference**: per pixel, the analytic hit, its normal n and r = 2(n.v)n - v at "
        "k x k stratified sub-pixel positions, each looked up in the *source* map bilinearly "
        "(texrender.textures.envmaps, NumPy, float64), averaged: the box-filtered exact "
        f"reflection. {tiers}; {ref['unresolved']} rim pixels with wider cones are left out. "
        f"Cone widths over the pixels: {lo:.2f} .. {hi:.0f} source texels, median {med:.2f}. "
        f"{ref['lookups'] / 1e6:.0f} M lookups, {ref['seconds']:.0f} s. The reference's own "
        f"error (2000 pixels again with 3x the sub-samples per axis): RMSE "
        f"{ref['self_rmse']:.2g}.",
        "- **Variants**: the lat-long, cube and sphere maps are made from the source by "
        "`envmaps.convert` (the code behind `texrender envmap convert`: 2 x 2 filtered "
        "lookups per texel). A cube map is resampled to a 4N x 2N lat-long map when it "
        "loads (docs/environment-maps.md), so its runtime lookup is the lat-long one; a "
        "sphere map is looked up natively, in eye space (the camera looks down -z, so eye "
        "space is world space here).",
        "- **Filters**: `env_lookup` is trilinear over MIP levels chosen by the cone width "
        "(the angle the pixel's reflected directions span); `bilinear, level 0` passes a zero "
        "cone, `cone x s` scales it.",
        "",
        "## Error of each map (the lookup alone)",
        "",
        "`env_lookup` (the renderer's numba lookup) at the exact reflection direction and cone "
        "of each pixel centre, so the error is the map's and the filter's, with no "
        "tessellation. RMSE and max are over RGB; relative RMSE is RMSE / the reference's "
        "mean. *Lookup ns* is the CPU time of one lookup (1 thread), measured on a 1280 x 720 "
        "frame of reflection directions minus a kernel that only reads them.",
        "",
        "| mapping | size | filter | RMSE | relative RMSE | p99 error | max error | lookup ns |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in res["rows"]:
        lines.append(f"| {row['mapping']} | {row['size']} | {row['filter']} | {row['rmse']:.4f} "
                     f"| {100 * row['rel_rmse']:.2f} % | {row['p99']:.3f} | {row['max']:.2f} "
                     f"| {row['lookup_ns']:.1f} |")
    lines += [
        "",
        "## Error of the whole renderer",
        "",
        f"`texrender.render` of a tessellated mirror sphere (`reflect = {{ strength = 1 }}`, "
        f"black albedo, no lights), {size} x {size}, 1 sample per pixel, against the same "
        "reference: adds the error of the polygonal sphere's interpolated normals and of "
        "the renderer's cone from its derivatives.",
        "",
        "| mapping | size | sphere segments | RMSE | relative RMSE | p99 error | max error |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for row in res["renders"]:
        seg = " x ".join(str(s) for s in row["segments"])
        lines.append(f"| {row['mapping']} | {row['size']} | {seg} | {row['rmse']:.4f} | "
                     f"{100 * row['rel_rmse']:.2f} % | {row['p99']:.3f} | {row['max']:.2f} |")
    lines += [
        "",
        "## Time per reflective pixel",
        "",
        f"The shading pass (`stats.passes.shade`) of a 1280 x 720 frame in which every pixel "
        f"({tm['covered']}) is on the sphere (seen from 1.5 units), with the mirror material, "
        "minus the same frame with a diffuse sphere and no environment (so no reflection "
        "vector, cone, or lookup): what an environment reflection adds per reflective pixel. "
        f"Best of {tm['repeat']} renders each, taken in turns; the environment pass (building "
        "the MIP levels, timed on its first render, then cached) is not part of it.",
        "",
        "| scene | " + " | ".join(f"shade ms ({t} thread{'s' if t > 1 else ''})"
                                   for t in threads)
        + " | " + " | ".join(f"ns / reflective pixel ({t} thread{'s' if t > 1 else ''})"
                             for t in threads) + " | environment pass ms |",
        "|---|" + "---:|" * (2 * len(threads) + 1),
    ]
    for name in tm[threads[0]]:
        cells = [f"{tm[t][name]['shade_ms']:.1f}" for t in threads]
        cells += ["-" if name.startswith("diffuse") else f"{tm[t][name]['delta_ns']:.1f}"
                  for t in threads]
        cells.append("-" if name.startswith("diffuse")
                     else f"{tm[threads[0]][name]['env_pass_ms']:.0f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    reflective = [n for n in tm[threads[0]] if not n.startswith("diffuse")]
    wide = threads[-1]  # the frame's wall-clock time on every thread: what the target means
    added = {n: tm[wide][n]["delta_ns"] for n in reflective}
    one = [tm[1][n]["delta_ns"] for n in reflective] if 1 in tm else []
    over = [n for n in reflective if added[n] > 15.0]
    negative = [t for t in threads if any(tm[t][n]["delta_ns"] < 0 for n in reflective)]

    def filters_of(mapping, label):
        rows = [r for r in res["rows"] if r["mapping"] == mapping and r["size"] == label]
        best = min(rows, key=lambda r: r["rmse"])
        listed = ", ".join(f"{r['filter']} {r['rmse']:.4f}" for r in rows)
        return f"{mapping} {label}: {listed}; best: {best['filter']}"

    labels = _rendered_labels(h)
    default = {(r["mapping"], r["size"]): r for r in res["rows"] if r["filter"] == FILTERS[1.0]}
    by_res = "; ".join(f"{m} " + ", ".join(f"{lab} {r['rmse']:.4f}" for (mm, lab), r in
                                           default.items() if mm == m)
                       for m in ("latlong", "cube", "sphere"))
    same = ", ".join(f"{m} {labels[m]} {default[(m, labels[m])]['rmse']:.4f}"
                     for m in ("latlong", "cube", "sphere"))
    coarse = next(r for r in res["renders"] if r["mapping"] == "latlong")
    fine = [r for r in res["renders"] if r["mapping"] == "latlong"][-1]
    lines += [
        "",
        "## Reading the numbers",
        "",
        f"- **Target (<= 15 ns per reflective pixel)**: with {wide} threads (the frame's "
        "shading time, as docs/speed-targets.md measures it) a reflection added "
        f"{min(added.values()):.1f} to {max(added.values()):.1f} ns per reflective pixel "
        "(every mapping; mirror, glossy and box-projected); "
        + ("the target is met by every row." if not over else
           "the target is **not met** by " + ", ".join(f"{n} ({added[n]:.1f} ns)" for n in over)
           + ".")
        + (f" On one thread (what the reflection costs a core) {min(one):.1f} to "
           f"{max(one):.1f} ns." if one else "")
        + f" Measured on a shared 2-core VM (load average {res['load'][0]:.1f} at the start, "
        f"{res['load'][1]:.1f} at the end); other processes inflate such figures, so they are "
        "upper bounds"
        + (f"; with {', '.join(str(t) for t in negative)} threads a delta came out negative: "
           "the frames' run-to-run spread under that load was larger than the delta, so "
           "those columns measure the load, not the lookup." if negative else "."),
        f"- **Filters** (RMSE): {filters_of('latlong', labels['latlong'])}. "
        f"{filters_of('sphere', labels['sphere'])}. The default trilinear lookup reads the "
        "level whose texels match half the cone and filters it bilinearly: the bilinear tent "
        "is two texels wide, so it then spans about the one-pixel box the reference "
        "integrates (a sphere map takes the geometric mean of its two footprint axes). A "
        "still image's RMSE does not see the shimmer an under-filtered lookup shows in "
        "motion, so a footprint below the default can score better here and still shimmer.",
        f"- **Resolution** (default filter, RMSE): {by_res}.",
        f"- **Mappings at the same resolution at the horizon**: {same}.",
        f"- **Tessellation**: the renderer on a {' x '.join(map(str, coarse['segments']))} "
        f"sphere has RMSE {coarse['rmse']:.4f}, on {' x '.join(map(str, fine['segments']))} "
        f"{fine['rmse']:.4f}, against {default[('latlong', labels['latlong'])]['rmse']:.4f} "
        "for the lookup at the exact directions.",
        f"- Machine: {platform.machine()}, {res['threads']} numba threads, numba "
        f"{numba.__version__}, numpy {np.__version__}; the whole study took "
        f"{res['seconds']:.0f} s.",
        "",
    ]
    return "\n".join(lines)

def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", type=Path, default=ROOT / "scenes/assets/env/courtyard.exr")
    parser.add_argument("--matcap", type=Path,
                        default=ROOT / "scenes/assets/env/metal_carpaint.exr")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--doc", action="store_true",
                        help="run the accuracy study and write docs/environment-maps-accuracy.md")
    parser.add_argument("--quick", action="store_true",
                        help="with --doc: smaller images and fewer repeats (a trial run; writes "
                             "the doc to the temporary directory instead)")
    args = parser.parse_args()
    if args.doc:
        path = (Path(tempfile.gettempdir()) / "environment-maps-accuracy.md" if args.quick
                else ROOT / "docs/environment-maps-accuracy.md")
        study(args.map.resolve(), path, quick=args.quick)
        print(f"wrote {path}")
        return
    results = run(args.map.resolve(), args.matcap.resolve(), args.repeat)
    if args.json:
        print(json.dumps(results))
        return
    for key, value in results.items():
        print(f"{key:32s} {value:.4g}" if isinstance(value, float) else f"{key:32s} {value}")


if __name__ == "__main__":
    main()
