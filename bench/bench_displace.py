"""Tessellation and displacement times for the default 64 x 32 sphere (3968 triangles).

    .venv/bin/python bench/bench_displace.py              # levels 1..5 and adaptive
    .venv/bin/python bench/bench_displace.py --repeats 7
    .venv/bin/python bench/bench_displace.py --doc        # docs/bump-vs-displacement.md

``--doc`` runs the bump-against-displacement study instead (the same surface bump-mapped,
displaced at increasing tessellation, and displaced coarsely with the fine detail bumped,
each against a finely tessellated displacement: silhouette and shading error and time) and
writes docs/bump-vs-displacement.md; ``--doc --quick`` is a smaller trial run written to the
temporary directory.

Rows: uniform ``subdivide`` at levels 1..5, then ``subdivide_adaptive`` for a 1280 x 720
camera close to the sphere at a few ``max_edge_pixels``. Columns: the tessellation, the height
lookup (``sample_height``, numba, warm) and ``displace`` (weld, displacement normals, new
normals and tangents), medians over warm repeats in one process (wall time, all threads), and
the output's size. The height texture is a 1024 x 512 noise image, bilinear.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from texrender.camera import make_view  # noqa: E402
from texrender.output import write_text  # noqa: E402
from texrender.geometry import sphere_mesh  # noqa: E402
from texrender.geometry.displace import (displace, mesh_bytes, sample_height,  # noqa: E402
                                         subdivide, subdivide_adaptive)
from texrender.textures.table import build_texture_table  # noqa: E402


def median_time(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


# ---------------------------------------------------------------- bump vs displacement (--doc)

STUDY_RES = 512        # the study's images: STUDY_RES^2, the sphere about 460 px across
BASE_SEGMENTS = (64, 32)
REFERENCE_LEVEL = 5    # 3968 * 4**5 = 4.06 M triangles: edges about 1 px at the equator
# (name, coarse amplitude, fine amplitude) in world units on a unit sphere.
SURFACES = (("large", 0.08, 0.002), ("small", 0.002, 0.001))
TEXTURE_SIZE = (2048, 1024)  # height textures, width x height
RIPPLE = (64, 32)            # the fine ripple's waves around the sphere and pole to pole
# "Good enough": the outline within a quarter pixel of the reference's on average, and the
# shading RMSE within 0.01 (linear RGB; 2.5 8-bit steps of a linear encoding).
GOOD_OFFSET_PX = 0.25
GOOD_RMSE = 0.01


def height_fields(width=TEXTURE_SIZE[0], height=TEXTURE_SIZE[1]):
    """(coarse, fine) height fields over the sphere's uv, float32 (height, width), rows top to
    bottom (v = 1 - (j + 0.5) / height). Both vanish at the poles and wrap in u, so the
    surface is smooth everywhere; coarse: a few broad bumps in [-1, 1], fine: a ripple of
    RIPPLE waves around and from pole to pole (the same wavelength), in [-1, 1]."""
    u = (np.arange(width) + 0.5) / width
    v = 1.0 - (np.arange(height) + 0.5) / height
    phi = 2.0 * np.pi * u[None, :]
    vv = v[:, None]
    pole = np.sin(np.pi * vv)
    coarse = pole ** 2 * (0.6 * np.cos(3.0 * phi + 1.0) * np.cos(3.0 * np.pi * vv)
                          + 0.4 * np.sin(5.0 * phi) * np.sin(4.0 * np.pi * vv))
    fine = pole * np.sin(RIPPLE[0] * phi) * np.sin(RIPPLE[1] * np.pi * vv)
    return coarse.astype(np.float32), fine.astype(np.float32)


def _write_height(path, h):
    from texrender.output import write_exr

    write_exr(path, np.repeat(h[:, :, None], 3, axis=2), half=False)
    return str(path)


def _sphere_scene(files, displace=None, bump=None, level=None, res=STUDY_RES):
    """The study's scene: a lit sphere; ``displace``/``bump`` name a height file in ``files``
    (heights in world units: scale 1, midlevel 0)."""
    from texrender.scene import parse_scene

    material = {"albedo": [0.7, 0.7, 0.7]}
    if displace is not None:
        material["displacement"] = {"texture": displace, "scale": 1.0, "midlevel": 0.0,
                                    "subdivisions": level, "max_triangles": 1 << 23,
                                    "warn_triangles": 1 << 23}
    if bump is not None:
        material["bump"] = {"texture": bump, "scale": 1.0}
    return parse_scene({
        "render": {"width": res, "height": res, "samples": 1, "ambient": [0.05, 0.05, 0.05]},
        "camera": {"eye": [0.0, 0.0, 3.2], "look_at": [0.0, 0.0, 0.0], "fov": 40.0},
        "textures": {name: {"file": path, "filter": "bilinear"} for name, path in files.items()},
        "materials": {"m": material},
        "lights": [{"type": "directional", "direction": [0.6, -0.5, -0.6], "intensity": 2.5,
                    "shadow": {"technique": "none"}}],
        "objects": [{"name": "sphere", "mesh": "sphere", "radius": 1.0,
                     "segments": list(BASE_SEGMENTS), "material": "m"}],
    })


def _variants(max_level):
    """(label, kind, displace texture, bump texture, level) of every way studied."""
    out = [("bump only", "bump", None, "full", None)]
    out += [(f"displacement, {BASE_SEGMENTS[0]}x{BASE_SEGMENTS[1]} x 4^{lv}", "displacement",
             "full", None, lv) for lv in range(0, max_level + 1)]
    out += [(f"coarse displaced x 4^{lv} + fine bumped", "both", "coarse", "fine", lv)
            for lv in (0, 1, 2) if lv <= max_level]
    return out


def _timed_render(scene, repeat):
    import texrender

    best, result = None, None
    for _ in range(repeat):
        result = texrender.render(scene)
        p = result.stats["passes"]
        t = {"displacement": p.get("displacement", 0.0), "raster": p["raster"],
             "shade": p["shade"]}
        t["total"] = sum(v for k, v in p.items() if k != "write")
        best = t if best is None else {k: min(best[k], t[k]) for k in t}
    return result, best


def _compare(result, ref):
    mask, ref_mask = result.alpha > 0.5, ref.alpha > 0.5
    xor = mask ^ ref_mask
    both = mask & ref_mask
    diff = result.image[both].astype(np.float64) - ref.image[both]
    # XOR area over the outline's length: how far apart the two outlines are on average.
    perimeter = 2.0 * np.pi * np.sqrt(ref_mask.sum() / np.pi)
    return {"xor_px": int(xor.sum()), "xor_share": float(xor.sum() / ref_mask.sum()),
            "offset_px": float(xor.sum() / perimeter),
            "missing_px": int((ref_mask & ~mask).sum()), "extra_px": int((mask & ~ref_mask).sum()),
            "rmse": float(np.sqrt(np.mean(diff ** 2))),
            "p99": float(np.percentile(np.abs(diff).max(axis=1), 99))}


def study(doc: Path, quick: bool = False) -> dict:
    import tempfile

    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    res = 256 if quick else STUDY_RES
    repeat = 1 if quick else 3
    ref_level = REFERENCE_LEVEL - 1 if quick else REFERENCE_LEVEL
    coarse, fine = height_fields()
    base_mesh = sphere_mesh(1.0, BASE_SEGMENTS)
    surfaces = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, a_coarse, a_fine in SURFACES:
            files = {"full": _write_height(Path(tmp) / f"{name}_full.exr",
                                           a_coarse * coarse + a_fine * fine),
                     "coarse": _write_height(Path(tmp) / f"{name}_coarse.exr", a_coarse * coarse),
                     "fine": _write_height(Path(tmp) / f"{name}_fine.exr", a_fine * fine)}
            ref, ref_time = _timed_render(_sphere_scene(files, "full", None, ref_level, res), 1)
            radius_px = float(np.sqrt((ref.alpha > 0.5).sum() / np.pi))
            rows = []
            for label, kind, disp, bump, level in _variants(ref_level - 1):
                result, times = _timed_render(_sphere_scene(files, disp, bump, level, res),
                                              repeat)
                tess = result.stats["tessellated"].get("sphere")
                rows.append({"label": label, "kind": kind, "level": level,
                             "triangles": result.stats["triangles"],
                             "bytes": tess["bytes"] if tess else mesh_bytes(base_mesh),
                             **_compare(result, ref), **times})
            surfaces.append({"name": name, "coarse": a_coarse, "fine": a_fine, "rows": rows,
                             "ref_triangles": ref.stats["triangles"],
                             "ref_bytes": ref.stats["tessellated"]["sphere"]["bytes"],
                             "ref_time": ref_time, "radius_px": radius_px,
                             "amplitude_px": (a_coarse + a_fine) * radius_px})
    results = {"surfaces": surfaces, "res": res, "ref_level": ref_level, "repeat": repeat,
               "load": (load_start, os.getloadavg()[0]),
               "seconds": time.perf_counter() - t_start}
    write_text(doc, format_study(results))
    return results


def _good(r) -> bool:
    return r["offset_px"] <= GOOD_OFFSET_PX and r["rmse"] <= GOOD_RMSE


def _cheapest_good(surface):
    good = [r for r in surface["rows"] if _good(r)]
    return min(good, key=lambda r: r["total"]) if good else None


def format_study(res: dict) -> str:
    import platform

    import numba

    ref_tris = res["surfaces"][0]["ref_triangles"]
    lines = [
        "# Bump against displacement: accuracy and cost",
        "",
        "*Generated by `.venv/bin/python bench/bench_displace.py --doc`; edit the script, not "
        "this file.*",
        "",
        "One surface rendered three ways: **bump mapping only** (the base sphere, its shading "
        "normal tilted by the height field's derivatives), **displacement** at increasing "
        "uniform tessellation (the geometry moved, normals recomputed from it), and "
        "**coarse displacement plus fine bump** (the broad bumps displaced, the ripple "
        "bumped), each against a finely tessellated displacement of the whole height field.",
        "",
        "## Set-up",
        "",
        f"- A unit sphere ({BASE_SEGMENTS[0]} x {BASE_SEGMENTS[1]} segments, "
        f"{2 * BASE_SEGMENTS[0] * (BASE_SEGMENTS[1] - 1)} triangles) seen from 3.2 units, "
        f"{res['res']} x {res['res']} pixels, 1 sample per pixel, one directional light, no "
        "shadows (so the comparison is of shape and normals; a bump map casts no "
        "self-shadows, a displacement would), diffuse albedo 0.7, ambient 0.05.",
        f"- Height h = A_coarse * coarse + A_fine * fine over the sphere's uv "
        f"({TEXTURE_SIZE[0]} x {TEXTURE_SIZE[1]} float textures, bilinear): coarse = a few "
        f"broad bumps, fine = a ripple of {RIPPLE[0]} waves around the sphere and "
        f"{RIPPLE[1]} from pole to pole, both in [-1, 1] and zero at the poles; "
        "displacement moves each vertex by h along its normal; bump uses the same h (scale "
        "1, world units). The third way displaces A_coarse * coarse and bumps "
        "A_fine * fine.",
        f"- **Reference**: displacement of h at {BASE_SEGMENTS[0]} x {BASE_SEGMENTS[1]} x "
        f"4^{res['ref_level']} = {ref_tris} triangles (edges about a pixel long at the "
        "equator).",
        "- **Silhouette error**: the coverage mask (alpha > 0.5) XOR the reference's, in "
        "pixels, as a share of the reference's covered pixels, and as the mean distance "
        "between the two outlines (XOR pixels / the outline's length in pixels). **Shading "
        "error**: RMSE of linear RGB over the pixels both cover, so silhouette pixels do not "
        "count twice.",
        f"- **Good enough** (bold rows): outlines within {GOOD_OFFSET_PX:g} px on average "
        f"and shading RMSE <= {GOOD_RMSE:g}.",
        f"- **Time**: the render's passes (best of {res['repeat']}): `displacement` "
        "(tessellate, sample heights, displace, rebuild normals), `raster` and `shade`; "
        "total is every pass but writing. Memory: the tessellated mesh's arrays "
        "(`stats.tessellated`; the base mesh for bump only).",
        "",
    ]
    for s in res["surfaces"]:
        lines += [
            f"## {s['name'].capitalize()} relief: A_coarse = {s['coarse']:g}, "
            f"A_fine = {s['fine']:g}",
            "",
            f"At most {s['amplitude_px']:.1f} pixels of relief at the outline (the sphere's "
            f"radius is {s['radius_px']:.0f} pixels); the ripple's wavelength is "
            f"{2 * np.pi * s['radius_px'] / RIPPLE[0]:.0f} pixels at the centre. Reference: "
            f"{s['ref_triangles']} triangles, {s['ref_bytes'] / 2**20:.0f} MiB, rendered in "
            f"{s['ref_time']['total'] * 1e3:.0f} ms.",
            "",
            "| way | triangles | MiB | silhouette XOR px | XOR share | outline offset px | "
            "shading RMSE | p99 shading error | displacement ms | raster ms | shade ms | "
            "total ms |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in s["rows"]:
            label = f"**{r['label']}**" if _good(r) else r["label"]
            lines.append(
                f"| {label} | {r['triangles']} | {r['bytes'] / 2**20:.1f} | {r['xor_px']} "
                f"| {100 * r['xor_share']:.2f} % | {r['offset_px']:.2f} | {r['rmse']:.4f} | "
                f"{r['p99']:.3f} | {r['displacement'] * 1e3:.0f} | {r['raster'] * 1e3:.0f} | "
                f"{r['shade'] * 1e3:.0f} | {r['total'] * 1e3:.0f} |")
        best = _cheapest_good(s)
        lines += ["", ("Cheapest good-enough way: **" + best["label"] + f"** "
                       f"({best['triangles']} triangles, {best['total'] * 1e3:.0f} ms)."
                       if best else "No way short of the reference is good enough here."), ""]
    lines += ["## When bump is enough", ""]
    for s in res["surfaces"]:
        rows = s["rows"]
        bump = next(r for r in rows if r["kind"] == "bump")
        disp = [r for r in rows if r["kind"] == "displacement"]
        both = [r for r in rows if r["kind"] == "both"]
        best = _cheapest_good(s)
        first_disp = next((r for r in disp if _good(r)), None)
        lines.append(
            f"- **{s['name'].capitalize()} relief** (up to {s['amplitude_px']:.1f} px at the "
            f"outline): bump alone is {'good enough' if _good(bump) else 'not enough'} "
            f"(outlines {bump['offset_px']:.2f} px apart, shading RMSE {bump['rmse']:.4f}, "
            f"{bump['total'] * 1e3:.0f} ms). Displacement alone "
            + (f"first is at {first_disp['label']} ({first_disp['triangles']} triangles, "
               f"{first_disp['bytes'] / 2**20:.1f} MiB, {first_disp['total'] * 1e3:.0f} ms)"
               if first_disp else "is not, at any level below the reference")
            + "; coarse displacement with the ripple bumped reaches outlines "
            + ", ".join(f"{r['offset_px']:.2f}" for r in both) + " px and RMSE "
            + ", ".join(f"{r['rmse']:.4f}" for r in both)
            + f" at levels {', '.join(str(r['level']) for r in both)}. Cheapest good way: "
            + (f"**{best['label']}**." if best else "none."))
    bumps = {s["name"]: next(r for r in s["rows"] if r["kind"] == "bump")
             for s in res["surfaces"]}
    relief = {s["name"]: s["amplitude_px"] for s in res["surfaces"]}

    def verdict(value, bound):
        return "within" if value <= bound else "over"

    lines += [
        "- Bump mapping changes no pixel's coverage, so its outline error is the relief "
        "itself: outlines " + ", ".join(
            f"{bumps[n]['offset_px']:.2f} px apart for the {n} relief (up to "
            f"{relief[n]:.1f} px high; {verdict(bumps[n]['offset_px'], GOOD_OFFSET_PX)} the "
            f"{GOOD_OFFSET_PX:g} px bound)" for n in bumps) + ". Inside the outline its "
        "shading error is parallax (it shades the base surface's point, not the displaced "
        "one, so features slide towards the rim) plus its finite differences (a forward "
        "difference over about half a pixel's footprint): RMSE " + ", ".join(
            f"{bumps[n]['rmse']:.4f} ({n}; {verdict(bumps[n]['rmse'], GOOD_RMSE)} "
            f"{GOOD_RMSE:g})" for n in bumps) + ". So bump is enough where the relief stays "
        "well under a pixel at the outline and the shading tolerance admits that RMSE; "
        "where the outline must move, the broad shape has to be displaced, and displacing "
        "only it while bumping the fine detail costs the coarse shape's triangles, not the "
        "ripple's.",
        "- True displacement costs memory and tessellation time 4x per level; the ripple's "
        "shading needs several vertices per wave before it converges.",
        f"- Machine: {platform.machine()}, numba {numba.__version__}, numpy {np.__version__}; "
        f"load average {res['load'][0]:.1f} at the start and {res['load'][1]:.1f} at the end "
        f"(a shared 2-core VM: times are upper bounds); the study took "
        f"{res['seconds']:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--doc", action="store_true",
                        help="run the bump-vs-displacement study, write "
                             "docs/bump-vs-displacement.md")
    parser.add_argument("--quick", action="store_true",
                        help="with --doc: a smaller trial, written to the temporary directory")
    args = parser.parse_args(argv)
    if args.doc:
        import tempfile

        doc = (Path(tempfile.gettempdir()) / "bump-vs-displacement.md" if args.quick
               else ROOT / "docs/bump-vs-displacement.md")
        study(doc, quick=args.quick)
        print(f"wrote {doc}")
        return

    rng = np.random.default_rng(1)
    table = build_texture_table([("h", rng.random((512, 1024), dtype=np.float32), "repeat",
                                  "bilinear")])
    sphere = sphere_mesh(1.0, (64, 32))
    sample_height(table, 0, sphere.uvs[0])  # compile / load the cached kernel
    view = make_view("perspective", (0.0, 0.4, 2.2), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                     1280, 720, 0.1, 100.0, fov=40.0)

    cases = [(f"uniform L={level}", lambda level=level: subdivide(sphere, level))
             for level in range(1, 6)]
    cases += [(f"adaptive {px:g} px", lambda px=px: subdivide_adaptive(
        sphere, view.clip_from_world, 1280, 720, px)) for px in (8.0, 4.0, 2.0)]

    print(f"sphere 64x32: {sphere.triangle_count} triangles, {args.repeats} repeats, "
          f"median wall ms")
    header = (f"{'case':<16}{'triangles':>11}{'vertices':>11}{'MiB':>8}"
              f"{'tessellate':>12}{'sample':>9}{'displace':>10}{'total':>9}")
    print(header)
    print("-" * len(header))
    for name, tessellate in cases:
        repeats = 1 if "L=5" in name else args.repeats
        t_tess, mesh = median_time(tessellate, repeats)
        t_sample, heights = median_time(lambda: sample_height(table, 0, mesh.uvs[0]), repeats)
        t_disp, _ = median_time(lambda: displace(mesh, heights, 0.05, 0.5), repeats)
        total = t_tess + t_sample + t_disp
        print(f"{name:<16}{mesh.triangle_count:>11}{mesh.vertex_count:>11}"
              f"{mesh_bytes(mesh) / 2**20:>8.1f}{t_tess * 1e3:>12.1f}{t_sample * 1e3:>9.1f}"
              f"{t_disp * 1e3:>10.1f}{total * 1e3:>9.1f}")


if __name__ == "__main__":
    main()
