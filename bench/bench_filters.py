"""Texture filter accuracy and speed; writes docs/texture-filtering.md.

    .venv/bin/python bench/bench_filters.py            # both cases, about a minute
    .venv/bin/python bench/bench_filters.py --quick    # fewer timing repeats, no doc

Two analytic 1280x720 views of a textured plane (no renderer involved: uv and its screen
derivatives come from the camera and plane in closed form, as the shading kernel computes them):

(a) a 1024^2 8x8 checker floor receding to the horizon (magnification ~1 at the bottom, a
    footprint of thousands of texels at the horizon);
(b) the 512^2 brick photo (scenes/assets/brick.png) on a floor seen from above at a slant,
    minified 1.5x to 16x with anisotropy up to ~4.

Error: RMSE of each filter against a supersampled reference: per pixel, an n x n grid of
sub-pixel positions (n >= 16, more where the footprint is wide so that the sub-sample spacing
stays under 1/16 of a check for (a) and half a texel for (b), at most 64), each sub-sample's uv
from the same analytic mapping, nearest lookups at level 0, averaged in float64: the box filter
over the pixel. Pixels that would need more than 64 x 64 sub-samples (the horizon band of (a))
are left out of the RMSE, not out of the timings. Time: the ``sample_many_footprint`` batch
kernel over every floor pixel in scanline order, warm, median of repeats, in ns per pixel.

EWA (pbrt-v4 ``MIPMap::EWA``, Gaussian weights over the ellipse, levels chosen by the minor
axis) is implemented here only, to decide between it and probe-based anisotropic filtering.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numba  # noqa: E402
import numpy as np  # noqa: E402

from texrender.jit import kernel, parallel_kernel, prange  # noqa: E402
from texrender.textures import (TEX_FIRST_LEVEL, TEX_HEIGHT, TEX_LEVELS, TEX_OFFSET,  # noqa: E402
                                TEX_WIDTH, TEX_WRAP, build_texture_table, load_image,
                                make_checker, srgb_to_linear)
from texrender.jit import set_threads  # noqa: E402
from texrender.textures.sampling import (_fetch, mip_level_many, sample_bilinear,  # noqa: E402
                                         sample_many, sample_many_footprint, sample_nearest,
                                         wrap_coord)

WIDTH, HEIGHT = 1280, 720
FILTERS = ("nearest", "bilinear", "trilinear", "anisotropic", "sat")
DOC = ROOT / "docs" / "texture-filtering.md"
BRICK = ROOT / "scenes" / "assets" / "brick.png"


# ---------------------------------------------------------------- analytic plane views

def camera_plane(eye, pitch_deg, fov_deg, uv_per_unit, uv_offset=(0.0, 0.0)):
    """float64 parameter rows of a camera over the floor y = 0, looking along -z, pitched.

    Rows: eye, d0, dx, dy (ray direction = d0 + sx dx + sy dy for continuous pixel coords),
    plane origin, plane normal, u axis * scale, v axis * scale, uv offset.
    """
    p = math.radians(pitch_deg)
    forward = np.array([0.0, math.sin(p), -math.cos(p)])
    up = np.array([0.0, math.cos(p), math.sin(p)])
    right = np.array([1.0, 0.0, 0.0])
    tan_half = math.tan(math.radians(fov_deg) / 2)
    aspect = WIDTH / HEIGHT
    dx = right * (2.0 * tan_half * aspect / WIDTH)
    dy = -up * (2.0 * tan_half / HEIGHT)
    d0 = forward - right * tan_half * aspect + up * tan_half
    s = float(uv_per_unit)
    return np.array([eye, d0, dx, dy, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                     (s, 0.0, 0.0), (0.0, 0.0, -s), (*uv_offset, 0.0)], dtype=np.float64)


def plane_field(cam):
    """uv (N, 2), footprint (N, 4) = dudx, dudy, dvdx, dvdy (float32) and pixel indices of
    the pixels whose whole area sees the plane, in scanline order."""
    eye, d0, dx, dy, origin, normal, au, av, offset = cam
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    # A pixel sees only the plane when all four corner rays go down to it.
    corners_down = np.ones((HEIGHT, WIDTH), dtype=bool)
    for cx in (0.0, 1.0):
        for cy in (0.0, 1.0):
            d = d0 + (xs + cx)[..., None] * dx + (ys + cy)[..., None] * dy
            corners_down &= d @ normal < 0.0
    sx, sy = xs + 0.5, ys + 0.5
    d = d0 + sx[..., None] * dx + sy[..., None] * dy
    dn = d @ normal
    t = ((origin - eye) @ normal) / dn
    p = eye + t[..., None] * d - origin
    u = p @ au + offset[0]
    v = p @ av + offset[1]
    # dP/dsx = t (dx - d (dx.n) / (d.n)): the exact derivative of the ray/plane hit.
    dpdx = t[..., None] * (dx - d * ((dx @ normal) / dn)[..., None])
    dpdy = t[..., None] * (dy - d * ((dy @ normal) / dn)[..., None])
    flat = np.flatnonzero(corners_down.ravel())
    uv = np.stack([u.ravel()[flat], v.ravel()[flat]], axis=1).astype(np.float32)
    duv = np.stack([(dpdx @ au).ravel()[flat], (dpdy @ au).ravel()[flat],
                    (dpdx @ av).ravel()[flat], (dpdy @ av).ravel()[flat]],
                   axis=1).astype(np.float32)
    return uv, duv, flat


# ---------------------------------------------------------------- supersampled reference

@parallel_kernel
def reference_kernel(data, info, t, cam, pixels, counts, out):
    """Per pixel, the float64 mean of counts[k]^2 nearest lookups on a sub-pixel grid."""
    ex, ey, ez = cam[0, 0], cam[0, 1], cam[0, 2]
    nx, ny, nz = cam[5, 0], cam[5, 1], cam[5, 2]
    plane = (cam[4, 0] - ex) * nx + (cam[4, 1] - ey) * ny + (cam[4, 2] - ez) * nz
    for k in prange(pixels.shape[0]):
        px = np.float64(pixels[k] % WIDTH)
        py = np.float64(pixels[k] // WIDTH)
        n = counts[k]
        inv_n = 1.0 / n
        r = 0.0
        g = 0.0
        b = 0.0
        for j in range(n):
            sy = py + (j + 0.5) * inv_n
            for i in range(n):
                sx = px + (i + 0.5) * inv_n
                dx = cam[1, 0] + sx * cam[2, 0] + sy * cam[3, 0]
                dy = cam[1, 1] + sx * cam[2, 1] + sy * cam[3, 1]
                dz = cam[1, 2] + sx * cam[2, 2] + sy * cam[3, 2]
                hit = plane / (dx * nx + dy * ny + dz * nz)
                qx = ex + hit * dx - cam[4, 0]
                qy = ey + hit * dy - cam[4, 1]
                qz = ez + hit * dz - cam[4, 2]
                u = qx * cam[6, 0] + qy * cam[6, 1] + qz * cam[6, 2] + cam[8, 0]
                v = qx * cam[7, 0] + qy * cam[7, 1] + qz * cam[7, 2] + cam[8, 1]
                cr, cg, cb, _ = sample_nearest(data, info, t, u, v)
                r += cr
                g += cg
                b += cb
        scale = inv_n * inv_n
        out[k, 0] = r * scale
        out[k, 1] = g * scale
        out[k, 2] = b * scale


def reference(image, cam, duv, flat, spacing, max_n=64):
    """Reference RGB (float64) and the mask of pixels it resolves (<= max_n^2 sub-samples)."""
    table = build_texture_table([("ref", image, "repeat", "nearest")])
    h, w = image.shape[:2]
    extent_x = np.maximum(np.abs(duv[:, 0]) * w, np.abs(duv[:, 2]) * h)
    extent_y = np.maximum(np.abs(duv[:, 1]) * w, np.abs(duv[:, 3]) * h)
    need = np.ceil(np.maximum(extent_x, extent_y) / spacing)
    ok = need <= max_n
    counts = np.clip(need, 16, max_n).astype(np.int64)[ok]
    out = np.zeros((int(ok.sum()), 3), dtype=np.float64)
    reference_kernel(table.data, table.info, 0, cam, flat[ok].astype(np.int64), counts, out)
    return out, ok, int(np.sum(counts.astype(np.int64) ** 2))


# ---------------------------------------------------------------- EWA, for comparison only

_EWA_LUT_SIZE = 128
EWA_LUT = np.array([math.exp(-2.0 * i / (_EWA_LUT_SIZE - 1)) - math.exp(-2.0)
                    for i in range(_EWA_LUT_SIZE)], dtype=np.float32)


@kernel
def _ewa_level(data, info, row, lut, u, v, a0, a1, b0, b1):
    """pbrt-v4 MIPMap::EWA at one level row; (a0, a1), (b0, b1) are the axes in uv."""
    w = info[row, TEX_WIDTH]
    h = info[row, TEX_HEIGHT]
    mode = info[row, TEX_WRAP]
    offset = info[row, TEX_OFFSET]
    s = u * w - 0.5
    tt = (1.0 - v) * h - 0.5
    a0 *= w
    b0 *= w
    a1 *= -h
    b1 *= -h
    ca = a1 * a1 + b1 * b1 + 1.0
    cb = -2.0 * (a0 * a1 + b0 * b1)
    cc = a0 * a0 + b0 * b0 + 1.0
    inv_f = 1.0 / (ca * cc - cb * cb * 0.25)
    ca *= inv_f
    cb *= inv_f
    cc *= inv_f
    det = -cb * cb + 4.0 * ca * cc
    inv_det = 1.0 / det
    u_sqrt = math.sqrt(max(det * cc, 0.0))
    v_sqrt = math.sqrt(max(ca * det, 0.0))
    s0 = int(math.ceil(s - 2.0 * inv_det * u_sqrt))
    s1 = int(math.floor(s + 2.0 * inv_det * u_sqrt))
    t0 = int(math.ceil(tt - 2.0 * inv_det * v_sqrt))
    t1 = int(math.floor(tt + 2.0 * inv_det * v_sqrt))
    r = 0.0
    g = 0.0
    b = 0.0
    wsum = 0.0
    for it in range(t0, t1 + 1):
        dt = it - tt
        jj = wrap_coord(it, h, mode)
        for is_ in range(s0, s1 + 1):
            ds = is_ - s
            r2 = ca * ds * ds + cb * ds * dt + cc * dt * dt
            if r2 < 1.0:
                weight = lut[min(int(r2 * _EWA_LUT_SIZE), _EWA_LUT_SIZE - 1)]
                cr, cg, cb_, _ = _fetch(data, offset, w, wrap_coord(is_, w, mode), jj)
                r += weight * cr
                g += weight * cg
                b += weight * cb_
                wsum += weight
    if not wsum > 0.0:  # no texel centre inside the ellipse: the nearest texel
        ii = wrap_coord(int(math.floor(s + 0.5)), w, mode)
        cr, cg, cb_, _ = _fetch(data, offset, w, ii, wrap_coord(int(math.floor(tt + 0.5)), h, mode))
        return cr, cg, cb_, np.float32(1.0)
    return np.float32(r / wsum), np.float32(g / wsum), np.float32(b / wsum), np.float32(1.0)


@parallel_kernel
def ewa_many(data, info, t, lut, max_aniso, uv, duv, out):
    """pbrt-v4 MIPMap::Filter with FilterFunction::EWA over a batch of lookups."""
    first = info[t, TEX_FIRST_LEVEL]
    n_levels = info[t, TEX_LEVELS]
    scale_to_texels = np.float64(max(info[t, TEX_WIDTH], info[t, TEX_HEIGHT]))
    for k in prange(uv.shape[0]):
        u = np.float64(uv[k, 0])
        v = np.float64(uv[k, 1])
        a0 = np.float64(duv[k, 0])
        a1 = np.float64(duv[k, 2])
        b0 = np.float64(duv[k, 1])
        b1 = np.float64(duv[k, 3])
        if a0 * a0 + a1 * a1 < b0 * b0 + b1 * b1:
            a0, a1, b0, b1 = b0, b1, a0, a1
        longer = math.sqrt(a0 * a0 + a1 * a1)
        shorter = math.sqrt(b0 * b0 + b1 * b1)
        if shorter * max_aniso < longer and shorter > 0.0:
            scale = longer / (shorter * max_aniso)
            b0 *= scale
            b1 *= scale
            shorter *= scale
        if shorter == 0.0:
            r, g, b, _ = sample_bilinear(data, info, first, u, v)
        else:
            lod = max(0.0, math.log2(shorter * scale_to_texels))
            ilod = int(lod)
            if ilod >= n_levels - 1:
                r, g, b, _ = sample_bilinear(data, info, first + n_levels - 1, u, v)
            else:
                f = lod - ilod
                r0, g0, b0_, _ = _ewa_level(data, info, first + ilod, lut, u, v, a0, a1, b0, b1)
                r1, g1, b1_, _ = _ewa_level(data, info, first + ilod + 1, lut, u, v,
                                            a0, a1, b0, b1)
                r = r0 + np.float32(f) * (r1 - r0)
                g = g0 + np.float32(f) * (g1 - g0)
                b = b0_ + np.float32(f) * (b1_ - b0_)
        out[k, 0] = r
        out[k, 1] = g
        out[k, 2] = b
        out[k, 3] = 1.0


# ---------------------------------------------------------------- measuring

def timed_round_robin(tasks, repeats):
    """Median seconds per task; the tasks take turns so that a change in machine load during
    the run affects them all alike."""
    for fn in tasks.values():
        fn()  # warm: kernel loaded, caches touched
    times = {name: [] for name in tasks}
    for _ in range(repeats):
        for name, fn in tasks.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def rmse(out, ref, ok):
    diff = out[ok, :3].astype(np.float64) - ref
    return float(np.sqrt(np.mean(diff ** 2)))


def run_case(name, image, cam, spacing, repeats, extra):
    uv, duv, flat = plane_field(cam)
    t0 = time.perf_counter()
    ref, ok, n_sub = reference(image, cam, duv, flat, spacing)
    ref_seconds = time.perf_counter() - t0
    n = uv.shape[0]
    half = np.ascontiguousarray(duv * np.float32(0.5))  # the footprint of lod_bias -1
    tables = {filt: build_texture_table([("tex", image, "repeat", filt)]) for filt in FILTERS}
    for filt, bias in extra:
        tables[f"{filt}, lod_bias {bias:+g}"] = build_texture_table(
            [("tex", image, "repeat", filt, bias, 16)])
    outs = {}
    tasks = {}

    def add(label, kernel_fn, *args):
        out = outs[label] = np.zeros((n, 4), dtype=np.float32)
        tasks[label] = lambda: kernel_fn(*args, out)

    for label, table in tables.items():
        add(label, sample_many_footprint, table.data, table.info, 0, uv, duv)
    add("bilinear through `sample()`", sample_many, tables["bilinear"].data,
        tables["bilinear"].info, 0, uv)
    aniso = tables["anisotropic"]
    add("EWA (pbrt-v4, bench only)", ewa_many, aniso.data, aniso.info, 0, EWA_LUT, 16.0, uv, duv)
    add("EWA, footprint x 0.5", ewa_many, aniso.data, aniso.info, 0, EWA_LUT, 16.0, uv, half)
    seconds = timed_round_robin(tasks, repeats)
    order = list(FILTERS) + ["bilinear through `sample()`", "EWA (pbrt-v4, bench only)",
                             "EWA, footprint x 0.5"] + [f"{f}, lod_bias {b:+g}" for f, b in extra]
    rows = [(label, rmse(outs[label], ref, ok), seconds[label] * 1e9 / n) for label in order]
    levels = np.zeros(n, dtype=np.float32)
    mip_level_many(tables["trilinear"].info, 0, duv, levels)
    summary = {
        "name": name, "pixels": n, "reference_pixels": int(ok.sum()),
        "reference_samples": n_sub, "reference_seconds": ref_seconds,
        "level_range": (float(levels.min()), float(levels.max())),
        "footprint_texels": footprint_range(image, duv),
    }
    return rows, summary


def footprint_range(image, duv):
    h, w = image.shape[:2]
    ext = np.maximum(np.hypot(duv[:, 0] * w, duv[:, 2] * h), np.hypot(duv[:, 1] * w, duv[:, 3] * h))
    return float(ext.min()), float(np.percentile(ext, 50)), float(ext.max())


def brick_linear():
    image = load_image(BRICK)
    return srgb_to_linear(image.pixels)  # an 8-bit photo: sRGB-encoded, like colorspace auto


# ---------------------------------------------------------------- report

def table_md(rows):
    base = dict((r[0], r[2]) for r in rows)["bilinear"]
    lines = ["| filter | RMSE | ns / pixel | time / bilinear |", "|---|---:|---:|---:|"]
    for name, err, ns in rows:
        lines.append(f"| {name} | {err:.4f} | {ns:.1f} | {ns / base:.2f}x |")
    return "\n".join(lines)


def case_md(rows, s):
    lo, med, hi = s["footprint_texels"]
    return (f"{s['pixels']} floor pixels; major footprint axis {lo:.2g} .. {hi:.3g} texels "
            f"(median {med:.2g}); trilinear levels {s['level_range'][0]:.2f} .. "
            f"{s['level_range'][1]:.2f}. Reference: {s['reference_pixels']} pixels "
            f"({100 * s['reference_pixels'] / s['pixels']:.1f} %), "
            f"{s['reference_samples'] / 1e6:.0f} M nearest lookups, "
            f"{s['reference_seconds']:.1f} s.\n\n" + table_md(rows))


DESIGN = """\
# Texture filtering

*Generated by `bench/bench_filters.py`; edit the script, not this file.*

Each texture chooses its filter in the scene (`filter = ...`); `sample(data, info, t, u, v,
dudx, dudy, dvdx, dvdy)` in `texrender/textures/sampling.py` dispatches on it, and
`mip_level(info, t, dudx, dudy, dvdx, dvdy)` reports the level the lookup used. The footprint
is the pixel's screen-space uv derivatives, which the shading kernel computes analytically.

| filter | reads | footprint use | extra memory |
|---|---|---|---|
| `nearest` | 1 texel | none | none |
| `bilinear` | 4 texels | none | none |
| `trilinear` | 2 x 4 texels | level `log2(2 max(abs(d)) texels) + lod_bias` (pbrt-v4), blended between the two levels around it | MIP pyramid, <= 1/3 of the texture |
| `anisotropic` | n x 2 x 4 texels | minor axis chooses the level, `n = min(ceil(major / minor), max_anisotropy)` trilinear probes along the major axis | MIP pyramid |
| `sat` | 4 corners x up to 4 terms x 4 entries | exact box average over the footprint's bounding rectangle (`2**lod_bias` times the pixel's extent, at least one texel) | summed-area table, 2x the texture |

Scene keys per texture: `filter`, `lod_bias` (float in [-16, 16], default 0; see below),
`max_anisotropy` (integer 1..64, default 16).

## Design choices

- **Storage.** Everything lives in the one float32 `data` buffer and the int64 `info` table, so
  the kernel signature did not change. A texture with a pyramid points (`TEX_FIRST_LEVEL`) at
  `TEX_LEVELS` extra `info` rows after the texture rows, one per level, each a complete bilinear
  texture row (offset, size, the texture's wrap mode), so a level is looked up exactly like a
  texture. `lod_bias` (1/65536 level) and `max_anisotropy` share the last `info` column. The SAT
  follows the texture's texels. Pyramids and SATs are built only for the textures whose filter
  reads them.
- **Pyramid.** Each level halves each axis (`max(1, n // 2)`); every texel is the exact
  area-weighted box average of the texels it covers in the level above: 2 taps for even sizes,
  3 taps with weights `(m - i, m, i + 1) / n` for odd `n = 2m + 1`. pbrt instead resamples a
  non-power-of-two image up to a power of two first; we do not, so level 0 is the original
  image (no ringing, no blur, no 4x memory) and every level keeps the image's mean. A box
  aligned to the texel grid never reaches past an edge, so the wrap mode does not enter the
  construction; it enters every level's lookups (each level row carries it), which is what
  keeps a repeat texture seamless at u = 0/1 at every level.
- **Level selection** follows pbrt-v4 `MIPMap::Filter`: width `2 max(|dudx|, |dudy|, |dvdx|,
  |dvdy|)` in level-0 texels, level `log2(width)`, plus `lod_bias`, clamped to the pyramid. One
  deliberate difference: pbrt returns level 0 unblended for levels in (0, 1); we blend there
  too, so the result is continuous in the footprint.
- **Anisotropic: probes, not EWA.** EWA (pbrt-v4 `MIPMap::EWA`: Gaussian weights over the
  footprint ellipse, implemented in the benchmark only) is a data-dependent double loop over
  every texel in the ellipse with a weight-table lookup and a branch per texel; the probes are
  at most `max_anisotropy` trilinear lookups of straight-line code, and one probe is exactly
  trilinear. Measured below at pbrt's footprint, EWA is the more accurate of the two but
  takes about twice the time; with the footprint halved (`lod_bias = -1` for the probes,
  derivatives x 0.5 for EWA) the probes were the most accurate filter on the checker and close
  to EWA on the photo, at about half EWA's time. That is the better accuracy per time, so the renderer has
  probes; EWA would only earn a place as a slow reference-quality option.
- **`lod_bias` scales the whole footprint by `2**lod_bias`**: the level for trilinear, the
  level and the probes' spread for anisotropic, the box for `sat`. pbrt's width `2 max|d|`
  makes a filter two pixels wide; `lod_bias = -1` gives a one-pixel filter.
- **Kernel shape.** numba calls between non-trivial functions are not inlined (~10 ns each
  here), and a function taking `data`/`info` that calls anything not inlined pays atomic
  reference-count updates on every call, which halved bilinear throughput when measured. So
  `sample_mip` (nearest, bilinear, trilinear, anisotropic: one loop over (level, probe) pairs
  with the bilinear fetch written once) and `sample_sat` are call-free, and a test checks that
  neither contains reference-count updates; `sample` dispatches between them per call (the row
  "bilinear through `sample()`" below shows the cost), and batch loops hoist the dispatch.
- **SAT precision.** Sums are float64, centred on the texture's mean, and stored as float32
  hi/lo pairs in `data` (about 48 bits; the lookup adds them in float64): box averages on a
  4096 x 4096 texture are within ~1e-7 of the value range (tested to 1e-5 against brute-force
  means, including boxes that wrap). Plain float32 sums were 7e-5 off on a random image and 0.19
  off on one with two flat halves. Repeat and mirror extend the table periodically, which is the
  rectangle wrapped and split at the seams, for any box width; clamp extends the edge texels.
  A box narrower than a texel is widened to one texel, which makes magnified `sat` lookups
  exactly bilinear.
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 timing repeats, do not write the doc")
    ap.add_argument("--threads", type=int, default=1,
                    help="worker threads (default 1: per-pixel cost, least disturbed by other "
                         "processes on a shared machine)")
    args = ap.parse_args()
    set_threads(args.threads)
    repeats = 3 if args.quick else 9
    extra = [("trilinear", -0.5), ("trilinear", -1.0), ("anisotropic", -0.5),
             ("anisotropic", -1.0)]

    checker = make_checker((1024, 1024), (8, 8))
    cam_a = camera_plane(eye=(0.0, 1.0, 0.0), pitch_deg=-12.0, fov_deg=50.0, uv_per_unit=0.25,
                         uv_offset=(0.5, 0.0))
    rows_a, sum_a = run_case("checker", checker, cam_a, spacing=1024 / 8 / 16, repeats=repeats,
                             extra=extra)
    cam_b = camera_plane(eye=(0.0, 1.0, 0.0), pitch_deg=-35.0, fov_deg=40.0, uv_per_unit=2.0)
    brick = brick_linear()
    rows_b, sum_b = run_case("brick", brick, cam_b, spacing=0.5, repeats=repeats, extra=extra)

    for title, rows, s in (("(a) checker floor", rows_a, sum_a),
                           ("(b) brick photo", rows_b, sum_b)):
        print(f"\n{title}\n" + case_md(rows, s))

    if args.quick:
        return
    machine = (f"{platform.processor() or platform.machine()}, "
               f"threads: {numba.get_num_threads()}, numba {numba.__version__}, "
               f"numpy {np.__version__}")
    doc = DESIGN + f"""
## Measurements

{WIDTH}x{HEIGHT} views of a textured floor, uv and footprint computed analytically per pixel
(no renderer). RMSE is over linear RGB in [0, 1] against a box-filtered supersampled reference
(at least 16 x 16 nearest lookups per pixel on a sub-pixel grid, up to 64 x 64 where the
footprint is wide; pixels needing more are left out of the RMSE). Time is the
`sample_many_footprint` kernel over all floor pixels, warm, median of {repeats} runs taken
in turns with the other filters ({machine}). Shared machines vary run to run (on the 2-core VM this was written on, by up to
2x while other processes ran), so compare within one table.

### (a) 1024x1024 8x8 checker floor receding to the horizon

{case_md(rows_a, sum_a)}

### (b) 512x512 brick photo (scenes/assets/brick.png, CC0), minified on a slanted floor

{case_md(rows_b, sum_b)}

### Reading the numbers

{reading(rows_a, rows_b)}
"""
    DOC.write_text(doc)
    print(f"\nwrote {DOC.relative_to(ROOT)}")


def reading(rows_a, rows_b):
    a = {r[0]: r for r in rows_a}
    b = {r[0]: r for r in rows_b}

    def ratio(rows, name):
        return rows[name][2] / rows["bilinear"][2]

    def pair(name, col):
        fmt = "{:.4f}" if col == 1 else "{:.1f}"
        return f"{fmt.format(a[name][col])} / {fmt.format(b[name][col])}"

    ewa, ewa_half = "EWA (pbrt-v4, bench only)", "EWA, footprint x 0.5"
    lines = [
        "Figures are (a) / (b).",
        f"- Lookup time vs. bilinear (the lookups alone): trilinear "
        f"{ratio(a, 'trilinear'):.2f}x / {ratio(b, 'trilinear'):.2f}x, anisotropic "
        f"{ratio(a, 'anisotropic'):.2f}x / {ratio(b, 'anisotropic'):.2f}x. "
        "Trilinear reads two levels and anisotropic up to 2 x 16 bilinear footprints, so where "
        "the base level is cache-resident, as in (b), these ratios approach the fetch counts. "
        "The issue's targets (trilinear <= 1.5x, anisotropic <= 3x) are on *shading* time, "
        "where the rest of a pixel's shading is paid too: see docs/speed-targets.md "
        "(`bench/bench_targets.py`; 1.21x and 1.64x when last measured).",
        f"- Probes vs. EWA at pbrt's footprint: RMSE {pair('anisotropic', 1)} vs "
        f"{pair(ewa, 1)}, time {pair('anisotropic', 2)} vs {pair(ewa, 2)} ns. At half the "
        f"footprint: RMSE {pair('anisotropic, lod_bias -1', 1)} vs {pair(ewa_half, 1)}, time "
        f"{pair('anisotropic, lod_bias -1', 2)} vs {pair(ewa_half, 2)} ns.",
        f"- pbrt's 2-pixel footprint is blurrier than the 1-pixel box the reference integrates: "
        f"trilinear RMSE {pair('trilinear', 1)} at lod_bias 0, "
        f"{pair('trilinear, lod_bias -1', 1)} at -1; anisotropic {pair('anisotropic', 1)} and "
        f"{pair('anisotropic, lod_bias -1', 1)}. (A still-image RMSE against a box does not "
        "see temporal shimmer, which a blurrier filter also suppresses.)",
        f"- Calling through `sample()`, which dispatches per lookup, instead of a loop that "
        f"hoists the dispatch: bilinear {pair('bilinear through `sample()`', 2)} vs "
        f"{pair('bilinear', 2)} ns.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
