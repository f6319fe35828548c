"""Environment mapping for the shading kernel: the packed EnvMap and its numba lookups.

The classic method: at a reflective pixel, reflect the view vector about the normal
(:func:`reflect`, ``r = 2 (n.v) n - v``), turn r into texture coordinates of the environment and
filter there with the footprint of the pixel's reflection cone. Every environment reaches the
kernel in one of two runtime forms, both in one flat float32 array ``data`` plus an int64
``info`` table (see :class:`EnvMap`):

- lat-long MIP levels, for ``latlong`` maps and for ``cube`` maps (resampled to lat-long at
  load, filtered, see :func:`texrender.textures.envmaps.convert`);
- sphere-map MIP levels, for ``sphere`` maps, sampled natively in eye space, as GL_SPHERE_MAP
  does: a sphere map is defined relative to the camera.

Both carry the same lat-long roughness levels (the map convolved with Phong lobes,
:func:`texrender.textures.envmaps.prefilter_latlong`) and world-space SH9 irradiance.

Device functions (float32 in and out):

==========================================================  ==================================
``env_lookup(data, info, dx, dy, dz, cone[, world])``       world direction (or, world=False,
                                                            map space: eye space for a sphere
                                                            map), cone angle in radians
``env_lookup_roughness(data, info, dx, dy, dz, rough,``     glossy, from prefiltered levels;
``cone)``                                                   ``cone`` matters below level 0
``sh_irradiance(sh, nx, ny, nz)``                           irradiance at a world normal
``reflect(nx, ny, nz, vx, vy, vz)``                         mirror direction
``reflect_derivative(n, v, dn, dv)`` (12 floats)            dr, for the cone width
``box_project(px, py, pz, rx, ry, rz, lo, hi, centre)``     parallax-corrected direction
``mirror_view``, ``mirror_cone``                            v and its changes at an image
                                                            position; r and the cone width
``atan2_approx``, ``latlong_uv``, ``sphere_map_st``         the index maths
==========================================================  ==================================

MIP levels are picked from the cone's angle, not from differences of texture coordinates,
so nothing blows up where longitude wraps or at the poles. No libm atan2/acos/log is called:
``atan2_approx`` is a degree-15 odd minimax polynomial (max error 3.7e-8 rad, below 1e-6 rad
once evaluated in float32), and trilinear weights are linear in the footprint.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from texrender.errors import ImageError, SceneError
from texrender.jit import device_kernel, inline_kernel, kernel, parallel_kernel, prange
from texrender.textures import envmaps as em

# info row 0: the header.
EI_KIND = 0          # KIND_LATLONG or KIND_SPHERE: the form of the MIP levels
EI_MIP_LEVELS = 1    # MIP levels, rows 1 .. EI_MIP_LEVELS
EI_ROUGH_LEVELS = 2  # lat-long roughness levels, the rows after the MIP levels
# info rows 1..: one per level.
EL_OFFSET = 0        # first float of the level in data: RGB texels, rows top to bottom; a
                     # lat-long level has a pole row above and below (h + 2 rows stored)
EL_WIDTH = 1
EL_HEIGHT = 2        # image rows (pole rows not counted)
INFO_SIZE = 3
KIND_LATLONG = 0
KIND_SPHERE = 1

# data floats before the levels.
ED_ROTATION = 0      # 9: map_from_world, row-major (lat-long: Ry(-rotate); sphere: eye_from_world)
ED_ROUGHNESS = 9     # MAX_ROUGH_LEVELS: the roughness of each roughness level, increasing
ED_MEAN = 17         # 3: the environment's mean, returned for zero or non-finite directions
ED_RIM = 20          # 3: sphere map: the rim's mean, the value at the singular direction
ED_BLEND_P = 23      # sphere map: p below which lookups blend towards the rim mean
HEADER_SIZE = 24
MAX_ROUGH_LEVELS = 8

_PI = np.float32(math.pi)
_HALF_PI = np.float32(0.5 * math.pi)
_INV_PI = np.float32(1.0 / math.pi)
# Footprint scale: the bilinear tent at the level whose texels match the cone is two texels
# wide, so half the cone width matches the one-pixel box (the textures' lod_bias -1 rule).
# The NumPy lookups of texrender.textures.envmaps take the footprint as given: the renderer's
# env_lookup(cone) equals their lookup(cone * _FOOTPRINT).
_FOOTPRINT = np.float32(0.5)
_INV_2PI = np.float32(0.5 / math.pi)
_HALF = np.float32(0.5)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)
_ZERO = np.float32(0.0)
_TINY = np.float32(1e-30)  # squared length below which a vector counts as zero
# Squared length from which a vector counts as non-finite (float32's largest value). Tested as
# ``x < _HUGE`` because LLVM folded ``np.isfinite(a*a + b*b + c*c)`` to True for a = inf
# under our fastmath flags (measured); the comparison survives.
_HUGE = np.float32(3.4028235e38)
# Odd minimax polynomial for atan(a) = a * P(a^2) on [0, 1] (fitted by iteratively reweighted
# least squares; max error 3.7e-8 rad in float64).
_AT0 = np.float32(0.9999993355811579)
_AT1 = np.float32(-0.33329860793798005)
_AT2 = np.float32(0.19946565752520865)
_AT3 = np.float32(-0.13908630042203837)
_AT4 = np.float32(0.09642198569177797)
_AT5 = np.float32(-0.05591234356446762)
_AT6 = np.float32(0.02186296943686679)
_AT7 = np.float32(-0.004054570389893733)
# Ramamoorthi & Hanrahan (2001) eq. 13, from the exact basis constants.
_SH_C1 = np.float32(0.25 * math.pi * em.SH_Y22)
_SH_C2 = np.float32(2.0 * math.pi / 3.0 * em.SH_Y1 * 0.5)
_SH_C3 = np.float32(0.25 * math.pi * em.SH_Y20 * 3.0)
_SH_C4 = np.float32(math.pi * em.SH_Y00)
_SH_C5 = np.float32(0.25 * math.pi * em.SH_Y20)


# ---------------------------------------------------------------- vector maths and index maths

@kernel
def _atan_octant(a, swap, flip, negative):
    """atan2 from its reduced argument a = min/max of |y|, |x| in [0, 1] and the octant:
    ``swap`` if |y| > |x|, ``flip`` if x < 0, ``negative`` if y < 0. Branch-free; the
    polynomial in Estrin's form, whose dependency chain is half of Horner's (the lookup is
    latency-bound)."""
    s = a * a
    s2 = s * s
    s4 = s2 * s2
    p = ((_AT0 + _AT1 * s) + (_AT2 + _AT3 * s) * s2
         + ((_AT4 + _AT5 * s) + (_AT6 + _AT7 * s) * s2) * s4)
    r = a * p
    r = _HALF_PI - r if swap else r
    r = _PI - r if flip else r
    return -r if negative else r


@kernel
def atan2_approx(y, x):
    """atan2(y, x) in float32 without libm: octant reduction and a degree-15 polynomial.

    atan2(0, 0) = 0; y = -0 counts as positive (so (-0, -1) gives +pi).
    """
    ax = abs(x)
    ay = abs(y)
    a = min(ax, ay) / max(max(ax, ay), _TINY)
    return _atan_octant(a, ay > ax, x < _ZERO, y < _ZERO)


@kernel
def reflect(nx, ny, nz, vx, vy, vz):
    """Mirror direction ``r = 2 (n.v) n - v`` of the unit vector v (towards the eye) about the
    unit normal n. A zero or non-finite n is replaced by v (r = v), so no NaN reaches a lookup."""
    n2 = nx * nx + ny * ny + nz * nz
    if not (_TINY < n2 < _HUGE):
        nx, ny, nz = vx, vy, vz
    d = _TWO * (nx * vx + ny * vy + nz * vz)
    return d * nx - vx, d * ny - vy, d * nz - vz


@kernel
def reflect_derivative(nx, ny, nz, vx, vy, vz, dnx, dny, dnz, dvx, dvy, dvz):
    """dr of r = 2 (n.v) n - v for changes dn, dv (one pixel over): Igehy's ray differential
    ``dr = 2 ((dn.v + n.dv) n + (n.v) dn) - dv``. The cone width of a pixel is
    ``max(|dr/dx|, |dr/dy|)``."""
    ndv = nx * vx + ny * vy + nz * vz
    k = _TWO * (dnx * vx + dny * vy + dnz * vz + nx * dvx + ny * dvy + nz * dvz)
    m = _TWO * ndv
    return k * nx + m * dnx - dvx, k * ny + m * dny - dvy, k * nz + m * dnz - dvz


@kernel
def latlong_uv(x, y, z):
    """(u, v) of a direction (any length > 0) in OpenEXR's lat-long layout:
    u = 1/2 - atan2(x, z) / 2pi, v = 1/2 + atan2(y, sqrt(x^2 + z^2)) / pi."""
    lon = atan2_approx(x, z)
    lat = atan2_approx(y, math.sqrt(x * x + z * z))
    return _HALF - lon * _INV_2PI, _HALF + lat * _INV_PI


@kernel
def sphere_map_st(rx, ry, rz):
    """GL_SPHERE_MAP (s, t) of a unit eye-space direction: p = sqrt(rx^2 + ry^2 + (rz + 1)^2),
    s = rx / 2p + 1/2, t = ry / 2p + 1/2. At r = (0, 0, -1), p = 0 and every rim point is the
    limit; this returns (1, 1/2)."""
    p = math.sqrt(rx * rx + ry * ry + (rz + _ONE) * (rz + _ONE))
    if not (p > _ZERO):
        return _ONE, _HALF
    k = _HALF / p
    return rx * k + _HALF, ry * k + _HALF


@kernel
def box_project(px, py, pz, rx, ry, rz, box_min, box_max, centre):
    """Parallax-corrected lookup direction for a local environment map captured at ``centre``
    inside the box ``[box_min, box_max]`` (float32 arrays of 3): the ray p + t r meets the box's
    far side at h, and the map is looked up towards h - centre.

    Returns (dx, dy, dz, cone_scale): multiply the pixel's cone width by ``cone_scale``
    (= t / |h - centre|: the patch the cone covers at the wall, seen from the centre). A ray
    that misses the box (p outside it) keeps r and scale 1.
    """
    return _box_project(px, py, pz, rx, ry, rz, box_min[0], box_min[1], box_min[2],
                        box_max[0], box_max[1], box_max[2], centre[0], centre[1], centre[2])


@kernel
def _slab(t_in, t_out, miss, p, r, lo, hi):
    """One axis of the slab test: the ray's (t_in, t_out) clipped to [lo, hi], and whether a
    ray along the slab (|r| <= 1e-30) starts outside it. Selects, no branches."""
    parallel = not (abs(r) > _TINY)
    t0 = _ZERO if parallel else (lo - p) / r
    t1 = _ZERO if parallel else (hi - p) / r
    t_in = t_in if parallel else max(t_in, min(t0, t1))
    t_out = t_out if parallel else min(t_out, max(t0, t1))
    return t_in, t_out, miss | (parallel & ((p < lo) | (p > hi)))


@inline_kernel
def _box_project(px, py, pz, rx, ry, rz, lx, ly, lz, hx, hy, hz, cx, cy, cz):
    """box_project with the box (l, h) and centre c as scalars: branch-free, free of array
    reads and inlined at numba-IR level (LLVM found it too big to inline, and a call left
    env_lookup_batch's loop over it scalar: 52 instead of 17 ns per lookup), so the loop
    vectorises."""
    t_in, t_out, miss = _slab(-np.float32(np.inf), np.float32(np.inf), False, px, rx, lx, hx)
    t_in, t_out, miss = _slab(t_in, t_out, miss, py, ry, ly, hy)
    t_in, t_out, miss = _slab(t_in, t_out, miss, pz, rz, lz, hz)
    hit = (not miss) & (_ZERO < t_out) & (t_out < _HUGE) & (not (t_out < t_in))
    t = t_out if hit else _ZERO
    dx = px + t * rx - cx
    dy = py + t * ry - cy
    dz = pz + t * rz - cz
    d2 = dx * dx + dy * dy + dz * dz
    hit = hit & (d2 > _TINY)
    inv = _ONE / math.sqrt(d2 if hit else _ONE)
    scale = t * math.sqrt(rx * rx + ry * ry + rz * rz) * inv
    if hit:
        return dx * inv, dy * inv, dz * inv, scale
    return rx, ry, rz, _ONE


@kernel
def _sh_channel(sh, c, x, y, z):
    return (_SH_C1 * sh[8, c] * (x * x - y * y) + _SH_C3 * sh[6, c] * z * z
            + _SH_C4 * sh[0, c] - _SH_C5 * sh[6, c]
            + _TWO * _SH_C1 * (sh[4, c] * x * y + sh[7, c] * x * z + sh[5, c] * y * z)
            + _TWO * _SH_C2 * (sh[3, c] * x + sh[1, c] * y + sh[2, c] * z))


@kernel
def sh_irradiance(sh, nx, ny, nz):
    """Irradiance (r, g, b) at unit normal n from SH9 radiance coefficients ``sh`` (9, 3)
    (R&H order, world space): Ramamoorthi & Hanrahan 2001, eq. 13. A zero or non-finite n
    gets the irradiance averaged over all normals (c4 L00)."""
    n2 = nx * nx + ny * ny + nz * nz
    if not (_TINY < n2 < _HUGE):
        return _SH_C4 * sh[0, 0], _SH_C4 * sh[0, 1], _SH_C4 * sh[0, 2]
    return (_sh_channel(sh, 0, nx, ny, nz), _sh_channel(sh, 1, nx, ny, nz),
            _sh_channel(sh, 2, nx, ny, nz))


# ---------------------------------------------------------------- level sampling
#
# Two facts about numba shape this code (measured; see docs/environment-maps.md). It inlines
# only small device functions, and each remaining call passes the array structs on the stack.
# And a function that reads an array inside a branch or in a loop with an early exit, or calls
# a non-inlined function between two uses of an array, keeps an atomic incref/decref of that
# array per call (LLVM's refcount pruning gives up): ~11 ns per call level, contended between
# threads. So each public lookup is one function that reads its arrays on the straight path or
# in a loop without exits; branches only choose scalar indices and weights, and the helpers it
# calls are small and scalar, which LLVM inlines.

@kernel
def _rgb(data, k):
    return data[k], data[k + 1], data[k + 2]


@kernel
def _lerp3(a0, a1, a2, b0, b1, b2, t):
    return a0 + t * (b0 - a0), a1 + t * (b1 - a1), a2 + t * (b2 - a2)


@kernel
def _latlong_texels(u, v, w, h):
    """(i0, i1, j0, j1, fx, fy) of a bilinear lookup at (u, v) in a lat-long level of w x h
    texels stored with pole rows: stored row 0 holds the north pole value, rows 1..h the
    image, row h + 1 the south pole's. Columns wrap. Above the first image row's centre the
    lookup blends to the pole row over the half texel up to the pole (lerp weights), below
    the last row's likewise."""
    x = u * np.float32(w) - _HALF
    xf = np.floor(x)
    fx = x - xf
    i0 = int(xf)
    if i0 < 0:
        i0 += w
    i0 = min(max(i0, 0), w - 1)  # u in [0, 1] gives i0 in [-1, w - 1]; this guards rounding
    i1 = i0 + 1 if i0 + 1 < w else 0
    y = (_ONE - v) * np.float32(h) - _HALF
    yf = np.floor(y)
    fy = y - yf
    j = int(yf)
    if j < 0:
        j = -1
        fy = min(max(_TWO * fy - _ONE, _ZERO), _ONE)
    elif j >= h - 1:
        j = h - 1
        fy = min(_TWO * (y - np.float32(h - 1)), _ONE)
    return i0, i1, j + 1, j + 2, fx, fy


@kernel
def _square_texels(s, t, w, h):
    """(i0, i1, j0, j1, fx, fy) of a bilinear lookup clamped at the edges, t = 1 at the top."""
    x = min(max(s * np.float32(w) - _HALF, _ZERO), np.float32(w - 1))
    y = min(max((_ONE - t) * np.float32(h) - _HALF, _ZERO), np.float32(h - 1))
    i0 = max(min(int(x), w - 2), 0)
    j0 = max(min(int(y), h - 2), 0)
    return (i0, min(i0 + 1, w - 1), j0, min(j0 + 1, h - 1), x - np.float32(i0),
            y - np.float32(j0))


@kernel
def _pick_level(f, n_levels):
    """(level, weight of level + 1) for a footprint of f level-0 texels: level floor(log2 f)
    found by halving, the weight linear in the footprint (f / 2**level - 1)."""
    if not (f > _ONE):
        return 0, _ZERO
    level = 0
    while f >= _TWO and level < n_levels - 1:
        f *= _HALF
        level += 1
    if level >= n_levels - 1:
        return n_levels - 1, _ZERO
    return level, f - _ONE


@kernel
def _map_direction(data, dx, dy, dz, world):
    """(ok, x, y, z, n2): d in map space (rotated by map_from_world if ``world``) and its
    squared length; ok False, and the direction +y, for a zero or non-finite d. Not normalised:
    the lat-long coordinates are ratios and do not need it (which saves ~5 ns per lookup)."""
    mx = data[0] * dx + data[1] * dy + data[2] * dz
    my = data[3] * dx + data[4] * dy + data[5] * dz
    mz = data[6] * dx + data[7] * dy + data[8] * dz
    if not world:
        mx, my, mz = dx, dy, dz
    n2 = mx * mx + my * my + mz * mz
    if _TINY < n2 < _HUGE:
        return True, mx, my, mz, n2
    return False, _ZERO, _ONE, _ZERO, _ONE


@kernel
def _latlong_coords(x, y, z):
    """latlong_uv of a direction (any length > 0)."""
    rho = math.sqrt(x * x + z * z)
    ax = abs(x)
    az = abs(z)
    ay = abs(y)
    lon = _atan_octant(min(ax, az) / max(max(ax, az), _TINY), az < ax, z < _ZERO, x < _ZERO)
    lat = _atan_octant(min(ay, rho) / max(max(ay, rho), _TINY), rho < ay, False, y < _ZERO)
    return _HALF - lon * _INV_2PI, _HALF + lat * _INV_PI


@kernel
def _sphere_coords(x, y, z, n2, cone, width):
    """(s, t, p, f) of the eye-space direction (x, y, z) of squared length n2: GL_SPHERE_MAP
    coordinates of it normalised, p, and the footprint in level-0 texels. One radian spans
    1/p of the disc radius tangentially (p/4 radially, the smaller) and the radius is N/2
    texels; near p = 0 the caller blends towards the rim mean."""
    inv = _ONE / math.sqrt(n2)
    x *= inv
    y *= inv
    z *= inv
    p = math.sqrt(x * x + y * y + (z + _ONE) * (z + _ONE))
    s, t = sphere_map_st(x, y, z)
    # The geometric mean of the two axes, sqrt(1/p * p/4) = 1/2 radius per radian, is the
    # isotropic footprint of the same area; the larger (tangential) axis over-blurred most of
    # the disc (docs/environment-maps-accuracy.md).
    f = cone * np.float32(width) * np.float32(0.25) * _FOOTPRINT
    return s, t, p, f


@kernel
def _rim_blend(data, square, p, r, g, b):
    """A sphere map's value blended towards its rim mean as p -> 0 (smoothstep of p over
    [0, blend_p]): continuous and finite at the singular direction. Lat-long: unchanged."""
    q = min(p / data[ED_BLEND_P], _ONE)
    rr, rg, rb = _rgb(data, ED_RIM)
    if not square:
        return r, g, b
    return _lerp3(rr, rg, rb, r, g, b, q * q * (np.float32(3.0) - _TWO * q))


@inline_kernel
def _mip_fetch(env_data, env_info, a, b, level, t, square):
    """Bilinear RGB at (a, b) of MIP level ``level``, blended by ``t`` with level + 1 (read
    only when t > 0): (u, v) of lat-long levels, or (s, t) of sphere-map levels (``square``).
    Inlined into its callers at numba-IR level, so its array reads are theirs."""
    r = g = bl = _ZERO
    one = np.uint64(1)
    two = np.uint64(2)
    for k in range(2 if t > _ZERO else 1):
        row = 1 + level + k
        base = env_info[row, EL_OFFSET]
        w = env_info[row, EL_WIDTH]
        h = env_info[row, EL_HEIGHT]
        if square:
            i0, i1, j0, j1, fx, fy = _square_texels(a, b, w, h)
        else:
            i0, i1, j0, j1, fx, fy = _latlong_texels(a, b, w, h)
        # Unsigned offsets spare every load numba's negative-index check.
        k0 = np.uint64(base + 3 * (w * j0 + i0))
        k1 = np.uint64(base + 3 * (w * j0 + i1))
        k2 = np.uint64(base + 3 * (w * j1 + i0))
        k3 = np.uint64(base + 3 * (w * j1 + i1))
        r0, g0, b0 = _lerp3(env_data[k0], env_data[k0 + one], env_data[k0 + two],
                            env_data[k1], env_data[k1 + one], env_data[k1 + two], fx)
        r1, g1, b1 = _lerp3(env_data[k2], env_data[k2 + one], env_data[k2 + two],
                            env_data[k3], env_data[k3 + one], env_data[k3 + two], fx)
        cr, cg, cb = _lerp3(r0, g0, b0, r1, g1, b1, fy)
        if k == 0:
            r, g, bl = cr, cg, cb
        else:
            r, g, bl = _lerp3(r, g, bl, cr, cg, cb, t)
    return r, g, bl


@kernel
def env_lookup(env_data, env_info, dx, dy, dz, cone_width, world=True):
    """Filtered RGB for direction d and a footprint of ``cone_width`` radians (the full
    angle of the pixel's reflection cone): trilinear in the MIP levels. d is in world space,
    or with ``world=False`` in the map's own space (eye space for a sphere map)."""
    ok, x, y, z, n2 = _map_direction(env_data, dx, dy, dz, world)
    square = env_info[0, EI_KIND] == KIND_SPHERE
    n_levels = env_info[0, EI_MIP_LEVELS]
    w0 = env_info[1, EL_WIDTH]
    h0 = env_info[1, EL_HEIGHT]
    p = _ONE
    if square:
        a, b, p, f = _sphere_coords(x, y, z, n2, cone_width, w0)
    else:
        a, b = _latlong_coords(x, y, z)
        f = cone_width * np.float32(h0) * _INV_PI * _FOOTPRINT  # level-0 texels: pi/H rad
    level, t = _pick_level(f, n_levels)
    r, g, bl = _mip_fetch(env_data, env_info, a, b, level, t, square)
    r, g, bl = _rim_blend(env_data, square, p, r, g, bl)
    mr, mg, mb = _rgb(env_data, ED_MEAN)
    if not ok:
        return mr, mg, mb
    return r, g, bl


@inline_kernel
def _bilinear(env_data, base, w, i0, i1, j0, j1, fx, fy):
    """RGB of the bilinear lookup at texels (i0 | i1, j0 | j1), weights (fx, fy), of the level
    of width w from float ``base`` of env_data: _mip_fetch's body, for _rough_fetch and the
    batch's level-0 loops. (_mip_fetch keeps its own copy: calling this, it compiled
    differently from the batch's level-0 loop, and the batch lost its bit-identity with
    env_lookup.)"""
    one = np.uint64(1)
    two = np.uint64(2)
    k0 = np.uint64(base + 3 * (w * j0 + i0))
    k1 = np.uint64(base + 3 * (w * j0 + i1))
    k2 = np.uint64(base + 3 * (w * j1 + i0))
    k3 = np.uint64(base + 3 * (w * j1 + i1))
    r0, g0, b0 = _lerp3(env_data[k0], env_data[k0 + one], env_data[k0 + two],
                        env_data[k1], env_data[k1 + one], env_data[k1 + two], fx)
    r1, g1, b1 = _lerp3(env_data[k2], env_data[k2 + one], env_data[k2 + two],
                        env_data[k3], env_data[k3 + one], env_data[k3 + two], fx)
    return _lerp3(r0, g0, b0, r1, g1, b1, fy)


@inline_kernel
def _rough_fetch(env_data, env_info, u, v, s, t, p, f, roughness, square):
    """env_lookup_roughness after the direction's maths: RGB for lat-long coordinates (u, v)
    (the roughness levels'), for a sphere map also (s, t, p) (its MIP levels'), a footprint
    of f level-0 texels and ``roughness``. Inlined at numba-IR level (see _mip_fetch), so the
    batch's fix-up loop and env_lookup_roughness compile the same maths."""
    n_mip = env_info[0, EI_MIP_LEVELS]
    n_rough = env_info[0, EI_ROUGH_LEVELS]
    rough = min(roughness, _ONE) if roughness > _ZERO else _ZERO  # NaN -> 0
    level, w_mip = _pick_level(f, n_mip)
    # The roughness bracket: unused slots hold 2 (> any roughness), so it is a count.
    k = 0
    for i in range(1, MAX_ROUGH_LEVELS):
        k += env_data[ED_ROUGHNESS + i] <= rough
    first = env_data[ED_ROUGHNESS]
    lo = env_data[ED_ROUGHNESS + k]
    hi = env_data[ED_ROUGHNESS + min(k + 1, MAX_ROUGH_LEVELS - 1)]
    mirror = n_rough == 0 or rough < first
    rough_row = 1 + n_mip
    # Three fetches: A0 and A1 blended by w_a, then that with B by w_b.
    if mirror:
        row_a0 = 1 + level
        row_a1 = 1 + min(level + 1, n_mip - 1)
        w_a = w_mip
        row_b = rough_row if n_rough > 0 else row_a0
        w_b = rough / first if n_rough > 0 else _ZERO
    else:
        row_a0 = rough_row + k
        row_a1 = row_a0
        w_a = _ZERO
        row_b = rough_row + min(k + 1, n_rough - 1)
        w_b = (rough - lo) / (hi - lo) if k < n_rough - 1 else _ZERO
    ar = ag = ab = br = bg = bb = _ZERO
    for i in range(3 if w_b > _ZERO else (2 if w_a > _ZERO else 1)):
        row = row_a0 if i == 0 else (row_a1 if i == 1 else row_b)
        base = env_info[row, EL_OFFSET]
        w = env_info[row, EL_WIDTH]
        h = env_info[row, EL_HEIGHT]
        if square and mirror and (i < 2 or n_rough == 0):
            i0, i1, j0, j1, fx, fy = _square_texels(s, t, w, h)
        else:
            i0, i1, j0, j1, fx, fy = _latlong_texels(u, v, w, h)
        cr, cg, cb = _bilinear(env_data, base, w, i0, i1, j0, j1, fx, fy)
        if i == 0:
            ar, ag, ab = cr, cg, cb
        elif i == 1:
            ar, ag, ab = _lerp3(ar, ag, ab, cr, cg, cb, w_a)
        else:
            br, bg, bb = cr, cg, cb
    if mirror:
        ar, ag, ab = _rim_blend(env_data, square, p, ar, ag, ab)
    return _lerp3(ar, ag, ab, br, bg, bb, w_b)


@kernel
def env_lookup_roughness(env_data, env_info, dx, dy, dz, roughness, cone_width):
    """Glossy RGB: the environment convolved with the Phong lobe of ``roughness`` (0..1)
    around the world direction d, linear in roughness between the prefiltered levels; below
    the first level's roughness it blends from the mirror lookup (``cone_width`` as in
    :func:`env_lookup`, which roughness 0 equals up to rounding)."""
    ok, x, y, z, n2 = _map_direction(env_data, dx, dy, dz, True)
    square = env_info[0, EI_KIND] == KIND_SPHERE
    w0 = env_info[1, EL_WIDTH]
    h0 = env_info[1, EL_HEIGHT]
    u, v = _latlong_coords(x, y, z)
    s, t, p = u, v, _ONE
    if square:
        s, t, p, f = _sphere_coords(x, y, z, n2, cone_width, w0)
    else:
        f = cone_width * np.float32(h0) * _INV_PI * _FOOTPRINT
    r, g, b = _rough_fetch(env_data, env_info, u, v, s, t, p, f, roughness, square)
    mr, mg, mb = _rgb(env_data, ED_MEAN)
    if not ok:
        return mr, mg, mb
    return r, g, b


# ---------------------------------------------------------------- deferred lookups

# Fields of the batch's float32 records and work rows (one column per lookup: structure of
# arrays, so the first loop of env_lookup_batch reads each field with unit stride and LLVM
# vectorises it; with (n, 5) records it stayed scalar, 11.6 vs 1.7 ns per lookup). A batch
# holds direction records (look up direction BR_X..BR_Z with cone BR_CONE) or mirror records
# (BR_X..BR_Z hold the unit normal n; the batch computes the reflection of v about n and its
# cone from the differentials, see mirror_cone), never both: a select between the two would
# compute on unset fields, and garbage that happens to be subnormal costs a microcode assist
# per lane (measured: background lookups went from 10 to 30 ns on one thread).
BR_X, BR_Y, BR_Z, BR_CONE, BR_WEIGHT = range(5)
BR_SX = 5     # the sample's image position x (mirror records, as all below): with the
BR_SY = 6     # camera's ray table it gives v and its changes (mirror_view)
BR_DN_X = 7   # 3: the change of n one pixel right
BR_DN_Y = 10  # 3: ... one pixel down
BR_ROUGH = 13  # the material's roughness (0: a mirror)
BR_P = 14     # 3: the surface point, for a box-projected environment only
BATCH_REC = 17
BOX_SIZE = 9  # env_lookup_batch's box: min (3), max (3), the map's centre (3)
# Work rows: lat-long (u, v), footprint in level-0 texels, 1 or 0 for a usable direction,
# and a sphere map's (s, t, p).
BW_U, BW_V, BW_F, BW_OK, BW_S, BW_T, BW_P = range(7)
BATCH_WORK = 7


@kernel
def ray_directions(rays):
    """The camera ray table's direction rows (3: at pixel (0, 0); 4, 5: its change one pixel
    right and down, see texrender.camera) as 9 float32, mirror_view's first arguments."""
    return (np.float32(rays[3, 0]), np.float32(rays[3, 1]), np.float32(rays[3, 2]),
            np.float32(rays[4, 0]), np.float32(rays[4, 1]), np.float32(rays[4, 2]),
            np.float32(rays[5, 0]), np.float32(rays[5, 1]), np.float32(rays[5, 2]))


@kernel
def mirror_view(d0x, d0y, d0z, ax, ay, az, bx, by, bz, sx, sy):
    """(v, dv/dx, dv/dy) (9 floats) at image position (sx, sy) of a camera whose ray
    direction is d = d0 + sx a + sy b (the ray table's rows 3, 4, 5): v = -d / |d| and
    dv = -(d' - (v.d') v) / |d| for d' = a or b."""
    dx = d0x + sx * ax + sy * bx
    dy = d0y + sx * ay + sy * by
    dz = d0z + sx * az + sy * bz
    inv = _ONE / math.sqrt(max(dx * dx + dy * dy + dz * dz, _TINY))
    vx = -dx * inv
    vy = -dy * inv
    vz = -dz * inv
    ca = vx * ax + vy * ay + vz * az
    cb = vx * bx + vy * by + vz * bz
    return (vx, vy, vz, (ca * vx - ax) * inv, (ca * vy - ay) * inv, (ca * vz - az) * inv,
            (cb * vx - bx) * inv, (cb * vy - by) * inv, (cb * vz - bz) * inv)


@kernel
def mirror_cone(nx, ny, nz, vx, vy, vz, dnx_x, dny_x, dnz_x, dnx_y, dny_y, dnz_y, dvx_x, dvy_x,
                dvz_x, dvx_y, dvy_y, dvz_y):
    """(rx, ry, rz, cone) of a mirror: r = reflect(n, v) and the cone width, the larger of
    |dr| one pixel right and one pixel down (reflect_derivative of the changes dn, dv)."""
    rx, ry, rz = reflect(nx, ny, nz, vx, vy, vz)
    ax, ay, az = reflect_derivative(nx, ny, nz, vx, vy, vz, dnx_x, dny_x, dnz_x, dvx_x, dvy_x,
                                    dvz_x)
    bx, by, bz = reflect_derivative(nx, ny, nz, vx, vy, vz, dnx_y, dny_y, dnz_y, dvx_y, dvy_y,
                                    dvz_y)
    return rx, ry, rz, math.sqrt(max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz))


@inline_kernel
def _mirror_ray(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, sx, sy, nx, ny, nz, ax, ay, az,
                bx, by, bz):
    """(rx, ry, rz, cone) of a mirror record: mirror_cone of its normal n and changes a, b
    with mirror_view's v and dv at its image position (sx, sy)."""
    vx, vy, vz, cx, cy, cz, ex, ey, ez = mirror_view(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y,
                                                     d2z, sx, sy)
    return mirror_cone(nx, ny, nz, vx, vy, vz, ax, ay, az, bx, by, bz, cx, cy, cz, ex, ey, ez)


@inline_kernel
def _put_sphere(env_data, dx, dy, dz, cone, w0, ws, wt, wp, wf, wok, k):
    """Work column k of a sphere-map lookup of world direction d with ``cone``: (s, t, p),
    the footprint and ok."""
    ok, x, y, z, n2 = _map_direction(env_data, dx, dy, dz, True)
    s, t, p, f = _sphere_coords(x, y, z, n2, cone, w0)
    ws[k] = s
    wt[k] = t
    wp[k] = p
    wf[k] = f
    wok[k] = _ONE if ok else _ZERO


@inline_kernel
def _put_latlong(env_data, dx, dy, dz, f, wu, wv, wf, wok, k):
    """Work column k of a lat-long lookup of world direction d with a footprint of f level-0
    texels: (u, v), f and ok."""
    ok, x, y, z, n2 = _map_direction(env_data, dx, dy, dz, True)
    u, v = _latlong_coords(x, y, z)
    wu[k] = u
    wv[k] = v
    wf[k] = f
    wok[k] = _ONE if ok else _ZERO


@device_kernel
def env_lookup_batch(env_data, env_info, box, rec, lo, n, mirror, rays, work, out,
                     cone_scale):
    """``out[k]`` = the environment in the direction of record lo + k, for the ``n`` records
    from column ``lo`` of ``rec`` (BATCH_REC, >= lo + n), in any environment (lat-long MIP
    levels or a sphere map's). Direction records (``mirror`` False) give
    ``env_lookup(rec[BR_X:BR_Z + 1, k], rec[BR_CONE, k])``; mirror records the lookup of
    mirror_cone's reflection and cone from their n and dn and mirror_view's v and dv at
    their image position, for the camera ray table ``rays`` (float64 (6, 3), see
    texrender.camera; unused for direction records): env_lookup of it, or with a roughness
    ``rec[BR_ROUGH, k] > 0`` env_lookup_roughness. ``box`` (float32, BOX_SIZE or empty: no
    box) makes mirror lookups box-projected: the lookup of box_project's direction from the
    record's point BR_P along the reflection, with the cone times its factor. A mirror
    record's cone is the pixel's times ``cone_scale`` (float32: 1, or 1 / sqrt(S) for a
    lookup per sample, see tables.footprint_scale).

    The shading kernel collects a row's reflections (and background) and looks them up
    here, after the row: the reflection, its cone and the direction-to-texture maths
    (rotation, arctangent polynomials or the sphere map's square roots, divisions: most of a
    lookup) then run in one loop of independent iterations over unit-stride columns, which
    LLVM vectorises (8 lookups per AVX2 instruction), instead of one long dependency chain per
    pixel between the rest of the shading; the texel fetches follow in scalar loops.
    ``work`` is (BATCH_WORK, >= n) float32. The same helpers as env_lookup and
    env_lookup_roughness: in lat-long levels a direction record's result is bit-identical to
    env_lookup, and a mirror record's to env_lookup of mirror_cone's result. A sphere map's
    differs by up to 4e-6 relative (the vectorised loop's 1/sqrt is vrsqrtps and a Newton
    step), a glossy or box-projected record's by up to 1.2e-5 (the same code ordered
    differently under fastmath); tests/test_envmap.py bounds each.
    """
    wu = work[BW_U, 0:n]
    wv = work[BW_V, 0:n]
    wf = work[BW_F, 0:n]
    wok = work[BW_OK, 0:n]
    ws = work[BW_S, 0:n]
    wt = work[BW_T, 0:n]
    wp = work[BW_P, 0:n]
    # Row slices of the whole C-contiguous rec are unit-stride (rec[:, lo:] would not be).
    rx = rec[BR_X, lo:lo + n]
    ry = rec[BR_Y, lo:lo + n]
    rz = rec[BR_Z, lo:lo + n]
    rc = rec[BR_CONE, lo:lo + n]
    rough_k = rec[BR_ROUGH, lo:lo + n]
    sx = rec[BR_SX, lo:lo + n]
    sy = rec[BR_SY, lo:lo + n]
    ax = rec[BR_DN_X, lo:lo + n]
    ay = rec[BR_DN_X + 1, lo:lo + n]
    az = rec[BR_DN_X + 2, lo:lo + n]
    bx = rec[BR_DN_Y, lo:lo + n]
    by = rec[BR_DN_Y + 1, lo:lo + n]
    bz = rec[BR_DN_Y + 2, lo:lo + n]
    # The ray table's direction rows as float32 scalars, read once, before the loop.
    d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z = ray_directions(rays)
    square = env_info[0, EI_KIND] == KIND_SPHERE
    h0 = env_info[1, EL_HEIGHT]
    w0 = env_info[1, EL_WIDTH]
    scale = np.float32(h0) * _INV_PI * _FOOTPRINT  # lat-long level-0 texels per radian
    boxed = mirror and box.shape[0] >= BOX_SIZE
    # Box-projected reflections (boxed) look up box_project's direction from the record's
    # point, not the reflection itself.
    px = rec[BR_P, lo:lo + n]
    py = rec[BR_P + 1, lo:lo + n]
    pz = rec[BR_P + 2, lo:lo + n]
    # The box as scalars (see _box_project); zeros when there is none.
    b0 = box[0] if boxed else _ZERO
    b1 = box[1] if boxed else _ZERO
    b2 = box[2] if boxed else _ZERO
    b3 = box[3] if boxed else _ZERO
    b4 = box[4] if boxed else _ZERO
    b5 = box[5] if boxed else _ZERO
    b6 = box[6] if boxed else _ZERO
    b7 = box[7] if boxed else _ZERO
    b8 = box[8] if boxed else _ZERO
    # One vectorised loop per kind of record and map (the box's loops repeat the others with
    # one call more: with a branch inside one loop LLVM left it scalar, 37 instead of 15 ns
    # per lookup). Each loop stores at most five work rows: with more (a sphere map's mirror
    # loop storing (u, v) as well), LLVM needed more runtime checks that the rows do not
    # overlap than it allows and left the loop scalar (measured: 43 instead of 17 ns).
    if mirror and square and boxed:
        for k in range(n):
            dx, dy, dz, cone = _mirror_ray(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, sx[k],
                                           sy[k], rx[k], ry[k], rz[k], ax[k], ay[k], az[k],
                                           bx[k], by[k], bz[k])
            cone *= cone_scale
            dx, dy, dz, cs = _box_project(px[k], py[k], pz[k], dx, dy, dz, b0, b1, b2, b3, b4,
                                          b5, b6, b7, b8)
            _put_sphere(env_data, dx, dy, dz, cone * cs, w0, ws, wt, wp, wf, wok, k)
    elif mirror and square:
        for k in range(n):
            dx, dy, dz, cone = _mirror_ray(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, sx[k],
                                           sy[k], rx[k], ry[k], rz[k], ax[k], ay[k], az[k],
                                           bx[k], by[k], bz[k])
            _put_sphere(env_data, dx, dy, dz, cone * cone_scale, w0, ws, wt, wp, wf, wok, k)
    elif boxed:
        for k in range(n):
            dx, dy, dz, cone = _mirror_ray(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, sx[k],
                                           sy[k], rx[k], ry[k], rz[k], ax[k], ay[k], az[k],
                                           bx[k], by[k], bz[k])
            cone *= cone_scale
            dx, dy, dz, cs = _box_project(px[k], py[k], pz[k], dx, dy, dz, b0, b1, b2, b3, b4,
                                          b5, b6, b7, b8)
            _put_latlong(env_data, dx, dy, dz, cone * cs * scale, wu, wv, wf, wok, k)
    elif mirror:
        for k in range(n):
            dx, dy, dz, cone = _mirror_ray(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, sx[k],
                                           sy[k], rx[k], ry[k], rz[k], ax[k], ay[k], az[k],
                                           bx[k], by[k], bz[k])
            _put_latlong(env_data, dx, dy, dz, cone * cone_scale * scale, wu, wv, wf, wok, k)
    elif square:
        for k in range(n):
            _put_sphere(env_data, rx[k], ry[k], rz[k], rc[k], w0, ws, wt, wp, wf, wok, k)
    else:
        for k in range(n):
            _put_latlong(env_data, rx[k], ry[k], rz[k], rc[k] * scale, wu, wv, wf, wok, k)
    n_glossy = 0
    if mirror:
        for k in range(n):
            n_glossy += rough_k[k] > _ZERO
    if square and n_glossy > 0:
        # A sphere map's roughness levels are lat-long: (u, v) of the eye-space direction,
        # which (s, t, p) give back: r = ((2s - 1) p, (2t - 1) p, p^2 / 2 - 1) for unit r
        # (p^2 = 2 + 2 rz), (0, 0, -1) at p = 0. In a loop of its own: see above.
        for k in range(n):
            p = wp[k]
            a, b = _latlong_coords((_TWO * ws[k] - _ONE) * p, (_TWO * wt[k] - _ONE) * p,
                                   _HALF * p * p - _ONE)
            wu[k] = a
            wv[k] = b
    # Level 0 for every lookup, in a loop without branches or calls (a footprint up to one
    # texel, no second level: most mirror and background lookups; -2 ns per lookup against
    # _pick_level and _mip_fetch for all), then the others again through them.
    # (_bilinear: see there why _mip_fetch has its own copy.) When every lookup is glossy,
    # level 0 is skipped: the fix-up loop does them all.
    base = env_info[1, EL_OFFSET]
    if n_glossy < n and square:
        # Every sphere-map lookup blends towards the rim mean (a no-op from p = blend_p on,
        # but env_lookup computes it always; the batch does the same maths).
        rr, rg, rb = _rgb(env_data, ED_RIM)
        for k in range(n):
            i0, i1, j0, j1, fx, fy = _square_texels(ws[k], wt[k], w0, h0)
            cr, cg, cb = _bilinear(env_data, base, w0, i0, i1, j0, j1, fx, fy)
            q = min(wp[k] / env_data[ED_BLEND_P], _ONE)
            out[k, 0], out[k, 1], out[k, 2] = _lerp3(rr, rg, rb, cr, cg, cb,
                                                     q * q * (np.float32(3.0) - _TWO * q))
    elif n_glossy < n:
        for k in range(n):
            i0, i1, j0, j1, fx, fy = _latlong_texels(wu[k], wv[k], w0, h0)
            out[k, 0], out[k, 1], out[k, 2] = _bilinear(env_data, base, w0, i0, i1, j0, j1,
                                                        fx, fy)
    n_levels = env_info[0, EI_MIP_LEVELS]
    mr, mg, mb = _rgb(env_data, ED_MEAN)
    for k in range(n):
        rough = rough_k[k] if mirror else _ZERO
        # _pick_level's level 0 is f <= 1 (or NaN); glossy lookups read roughness levels.
        if wf[k] > _ONE or wok[k] == _ZERO or rough > _ZERO:
            a = ws[k] if square else wu[k]
            b = wt[k] if square else wv[k]
            p = wp[k] if square else _ONE
            if rough > _ZERO:
                r, g, bl = _rough_fetch(env_data, env_info, wu[k], wv[k], a, b, p, wf[k],
                                        rough, square)
            else:
                level, t = _pick_level(wf[k], n_levels)
                r, g, bl = _mip_fetch(env_data, env_info, a, b, level, t, square)
                r, g, bl = _rim_blend(env_data, square, p, r, g, bl)
            ok = wok[k] != _ZERO
            out[k, 0] = r if ok else mr
            out[k, 1] = g if ok else mg
            out[k, 2] = bl if ok else mb


# ---------------------------------------------------------------- batch kernels

@parallel_kernel
def env_lookup_batch_many(env_data, env_info, box, rec, mirror, rays, work, out, chunk):
    """env_lookup_batch over ``rec`` (BATCH_REC, n), direction or ``mirror`` records, in chunks
    of ``chunk`` records (work: (chunks, BATCH_WORK, chunk)), for tests and benchmarks."""
    n = rec.shape[1]
    for c in prange(work.shape[0]):
        lo = c * chunk
        hi = min(lo + chunk, n)
        env_lookup_batch(env_data, env_info, box, rec, lo, hi - lo, mirror, rays, work[c],
                         out[lo:hi], np.float32(1.0))


@parallel_kernel
def mirror_cone_many(rec, rays, out):
    """``out[k]`` = (rx, ry, rz, cone) of mirror record k: mirror_cone of its n and dn with
    mirror_view's v and dv at its image position, for tests."""
    d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z = ray_directions(rays)
    for k in prange(rec.shape[1]):
        v = mirror_view(d0x, d0y, d0z, d1x, d1y, d1z, d2x, d2y, d2z, rec[BR_SX, k],
                        rec[BR_SY, k])
        r = mirror_cone(rec[BR_X, k], rec[BR_Y, k], rec[BR_Z, k], v[0], v[1], v[2],
                        rec[BR_DN_X, k], rec[BR_DN_X + 1, k], rec[BR_DN_X + 2, k],
                        rec[BR_DN_Y, k], rec[BR_DN_Y + 1, k], rec[BR_DN_Y + 2, k], v[3], v[4],
                        v[5], v[6], v[7], v[8])
        for c in range(4):
            out[k, c] = r[c]


@parallel_kernel
def box_project_many(points, dirs, box, out):
    """``out[k]`` = box_project(points[k], dirs[k]) in ``box`` (BOX_SIZE), for tests."""
    for k in prange(points.shape[0]):
        r = box_project(points[k, 0], points[k, 1], points[k, 2], dirs[k, 0], dirs[k, 1],
                        dirs[k, 2], box[0:3], box[3:6], box[6:9])
        for c in range(4):
            out[k, c] = r[c]


@parallel_kernel
def env_lookup_many(env_data, env_info, dirs, cones, out):
    """``out[k] = env_lookup(dirs[k], cones[k])``, for tests, benchmarks and previews."""
    for k in prange(dirs.shape[0]):
        r, g, b = env_lookup(env_data, env_info, dirs[k, 0], dirs[k, 1], dirs[k, 2], cones[k])
        out[k, 0] = r
        out[k, 1] = g
        out[k, 2] = b


@parallel_kernel
def env_lookup_sphere_many(env_data, env_info, dirs, cones, out):
    """``out[k] = env_lookup(dirs[k], cones[k], world=False)``: map-space directions."""
    for k in prange(dirs.shape[0]):
        r, g, b = env_lookup(env_data, env_info, dirs[k, 0], dirs[k, 1], dirs[k, 2], cones[k],
                             False)
        out[k, 0] = r
        out[k, 1] = g
        out[k, 2] = b


@parallel_kernel
def env_lookup_roughness_many(env_data, env_info, dirs, roughness, cones, out):
    """``out[k] = env_lookup_roughness(dirs[k], roughness[k], cones[k])``."""
    for k in prange(dirs.shape[0]):
        r, g, b = env_lookup_roughness(env_data, env_info, dirs[k, 0], dirs[k, 1], dirs[k, 2],
                                       roughness[k], cones[k])
        out[k, 0] = r
        out[k, 1] = g
        out[k, 2] = b


@parallel_kernel
def atan2_many(y, x, out):
    """``out[k] = atan2_approx(y[k], x[k])``, for measuring the approximation's error."""
    for k in prange(y.shape[0]):
        out[k] = atan2_approx(y[k], x[k])


# ---------------------------------------------------------------- the packed record and builder

@dataclass(frozen=True, eq=False)
class EnvMap:
    """An environment as the shading kernel reads it: pass ``data`` and ``info`` to the
    lookups and ``sh`` to :func:`sh_irradiance`."""

    data: np.ndarray            # float32, flat: header, then levels (RGB) and pole values
    info: np.ndarray            # int64 (1 + MIP levels + roughness levels, INFO_SIZE)
    sh: np.ndarray              # float32 (9, 3): SH9 radiance in world space, R&H order
    mapping: str                # the source mapping: "latlong", "cube" or "sphere"
    roughness_levels: tuple[float, ...]
    sh_map: np.ndarray          # float64 (9, 3): the same in the map's own space

    def with_view(self, camera_from_world) -> EnvMap:
        """A sphere map seen from another camera (``camera_from_world``, 4x4 or 3x3)."""
        if self.mapping != "sphere":
            raise ValueError("only a sphere map depends on the camera")
        rotation = _rotation_part(camera_from_world)
        data = self.data.copy()
        data[ED_ROTATION:ED_ROTATION + 9] = rotation.reshape(-1)
        sh = em.sh9_rotate(self.sh_map, rotation).astype(np.float32)
        return replace(self, data=data, sh=sh)

    def memory_bytes(self) -> int:
        return int(self.data.nbytes + self.info.nbytes + self.sh.nbytes)


@dataclass(frozen=True, eq=False)
class _Parts:
    """What does not depend on rotation, intensity or camera: built once per source."""

    kind: int
    mip: tuple[np.ndarray, ...]
    mip_poles: np.ndarray | None       # (levels, 2, 3) for lat-long MIP levels
    rough: tuple[np.ndarray, ...]
    rough_poles: np.ndarray            # (levels, 2, 3)
    mean: np.ndarray                   # (3,)
    rim: np.ndarray                    # (3,)
    blend_p: float
    sh_map: np.ndarray                 # float64 (9, 3)


_CACHE: dict[tuple, _Parts] = {}
_CACHE_LIMIT = 8  # sources kept in memory; a render uses one or two
# The packed kernel arrays of the last few (source, orientation, intensity): re-rendering a
# scene skips the 5.5 ms pack of S2's 1024x512 map (the OpenGL peer uploads it once). The
# arrays are read-only to the kernels.
_PACKED: dict[tuple, tuple] = {}
_PACKED_LIMIT = 4


def _rotation_part(m) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.shape not in ((3, 3), (4, 4)):
        raise ValueError(f"camera_from_world must be 3x3 or 4x4, got {m.shape}")
    return m[:3, :3]


def _check_levels(levels, file, key) -> tuple[float, ...]:
    levels = tuple(float(r) for r in levels)
    if len(levels) > MAX_ROUGH_LEVELS:
        raise SceneError(f"at most {MAX_ROUGH_LEVELS} roughness levels, got {len(levels)}",
                         file=file, key=key)
    if any(not 0.0 < r <= 1.0 for r in levels) or any(
            b <= a for a, b in zip(levels, levels[1:])):
        raise SceneError(f"roughness levels must increase within (0, 1], got {list(levels)}",
                         file=file, key=key)
    return levels


def _source_key(source, mapping, layer, levels):
    if isinstance(source, (em.LatLongMap, em.CubeMap, em.SphereMap)):
        return None
    faces = em._face_paths(source)
    paths = faces if faces is not None else [Path(source)]
    h = hashlib.sha1()
    for p in paths:
        try:
            h.update(Path(p).read_bytes())
        except OSError:
            return None  # load_environment reports the unreadable file
    return (h.hexdigest(), mapping, layer, levels)


def _build_parts(env, levels) -> _Parts:
    latlong = em.to_latlong(env)
    rough = tuple(em.prefilter_latlong(latlong, r) for r in levels)
    rough_poles = np.array([[lv[0].mean(axis=0, dtype=np.float64),
                             lv[-1].mean(axis=0, dtype=np.float64)] for lv in rough],
                           dtype=np.float32).reshape(len(rough), 2, 3)
    sh_map = em.sh9_project(latlong)
    mean = (sh_map[0] * em.SH_Y00).astype(np.float32)  # L00 Y00: the mean over directions
    if isinstance(env, em.SphereMap):
        return _Parts(KIND_SPHERE, env.levels, None, rough, rough_poles, mean, env.rim_mean,
                      env.blend_p, sh_map)
    return _Parts(KIND_LATLONG, latlong.levels, latlong.poles, rough, rough_poles, mean,
                  np.zeros(3, np.float32), 1.0, sh_map)


def _pack(parts: _Parts, map_from_world, intensity: float, levels) -> tuple[np.ndarray, ...]:
    n_mip, n_rough = len(parts.mip), len(parts.rough)
    info = np.zeros((1 + n_mip + n_rough, INFO_SIZE), dtype=np.int64)
    info[0, EI_KIND] = parts.kind
    info[0, EI_MIP_LEVELS] = n_mip
    info[0, EI_ROUGH_LEVELS] = n_rough
    header = np.zeros(HEADER_SIZE, dtype=np.float32)
    header[ED_ROTATION:ED_ROTATION + 9] = np.asarray(map_from_world).reshape(-1)
    header[ED_ROUGHNESS:ED_ROUGHNESS + MAX_ROUGH_LEVELS] = 2.0  # unused slots: above any
    header[ED_ROUGHNESS:ED_ROUGHNESS + n_rough] = levels
    header[ED_MEAN:ED_MEAN + 3] = parts.mean
    header[ED_RIM:ED_RIM + 3] = parts.rim
    header[ED_BLEND_P] = parts.blend_p
    chunks = []
    offset = HEADER_SIZE
    mip_poles = parts.mip_poles if parts.mip_poles is not None else [None] * n_mip
    for row, (img, poles) in enumerate(zip(parts.mip + parts.rough,
                                           list(mip_poles) + list(parts.rough_poles)), 1):
        h, w = img.shape[:2]
        if poles is not None:
            img = np.concatenate([np.broadcast_to(poles[0], (1, w, 3)), img,
                                  np.broadcast_to(poles[1], (1, w, 3))])
        info[row, EL_OFFSET] = offset
        info[row, EL_WIDTH] = w
        info[row, EL_HEIGHT] = h
        chunks.append(np.asarray(img, dtype=np.float32).reshape(-1))
        offset += img.size
    body = np.concatenate(chunks).astype(np.float32)
    scale = np.float32(intensity)
    if scale != 1.0:
        body *= scale
        header[ED_MEAN:ED_MEAN + 6] *= scale
    return np.concatenate([header, body]), info


def build_envmap(source, mapping: str = "latlong", *, rotate: float = 0.0,
                 intensity: float = 1.0, roughness_levels=em.DEFAULT_ROUGHNESS_LEVELS,
                 camera_from_world=None, layer: str | None = None, layout: str | None = None,
                 file=None, key: str | None = None) -> EnvMap:
    """Load and pack an environment for the shading kernel.

    ``source``: an image path, six cube face paths (or a path with ``{face}``), or a map from
    :mod:`texrender.textures.envmaps`. ``rotate`` turns a lat-long or cube environment about +y
    (degrees; what the map shows at d appears at Ry(rotate) d). ``intensity`` scales every
    value. ``roughness_levels`` (increasing, in (0, 1], at most 8) are prefiltered once per
    source file (keyed by its content hash and the levels, kept in memory). A sphere map is
    looked up in the eye space of ``camera_from_world`` (default: the identity, a camera
    looking down -z with y up); :meth:`EnvMap.with_view` moves it to another camera.
    ``file`` and ``key`` (the scene file and the key path of the environment's table) locate
    errors: SceneError for bad parameters, ImageError for unreadable images.
    """
    def where(name):
        return f"{key}.{name}" if key else None

    mapping = em.parse_mapping(mapping, file=file, key=where("mapping"))
    levels = _check_levels(roughness_levels, file, where("roughness_levels"))
    if mapping == "sphere" and rotate != 0.0:
        raise SceneError("rotate does not apply to a sphere map: it is fixed to the camera",
                         file=file, key=where("rotate"))
    if mapping != "sphere" and camera_from_world is not None:
        raise ValueError("camera_from_world applies only to a sphere map")
    cache_key = _source_key(source, mapping, layer, levels)
    parts = _CACHE.get(cache_key) if cache_key is not None else None
    if parts is None:
        if isinstance(source, (em.LatLongMap, em.CubeMap, em.SphereMap)):
            env = source
        else:
            try:
                env = em.load_environment(source, mapping, layer=layer, layout=layout)
            except ImageError as err:
                prefix = ": ".join(str(x) for x in (file, where("file")) if x)
                raise ImageError(f"{prefix}: {err}" if prefix else str(err)) from None
        parts = _build_parts(env, levels)
        if cache_key is not None:
            if len(_CACHE) >= _CACHE_LIMIT:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[cache_key] = parts
    if mapping == "sphere":
        map_from_world = (np.eye(3) if camera_from_world is None
                          else _rotation_part(camera_from_world))
    else:
        map_from_world = em.rotation_y(rotate).T
    packed_key = None if cache_key is None else (
        cache_key, np.asarray(map_from_world, np.float64).tobytes(), float(intensity))
    packed = _PACKED.get(packed_key) if packed_key is not None else None
    if packed is None:
        packed = _pack(parts, map_from_world, intensity, levels)
        if packed_key is not None:
            if len(_PACKED) >= _PACKED_LIMIT:
                _PACKED.pop(next(iter(_PACKED)))
            _PACKED[packed_key] = packed
    data, info = packed
    sh_map = parts.sh_map * float(intensity)
    sh = em.sh9_rotate(sh_map, map_from_world).astype(np.float32)
    return EnvMap(data=data, info=info, sh=sh, mapping=mapping, roughness_levels=levels,
                  sh_map=sh_map)
