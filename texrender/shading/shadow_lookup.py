"""Shadow-map lookups for the shading kernel: hard, PCF, PCSS, VSM; cube maps without seams.

Every compare uses *receiver-plane depth*: the depth a tap is compared against is not the
shaded point's own depth but that of the receiver's tangent plane (geometric normal) along the
tap's ray, so a flat receiver never shadows itself however wide the filter, and the biases only
cover rounding and curvature:

    lit(tap)  <=>  stored depth  >=  predicted depth - (bias + slope_bias * steepest depth
                                                         change per texel)

Taps are the texels under an N x N texel box around the lookup point, each weighted by its
overlap with the box (exact area-weighted PCF; N = 1 is bilinear PCF). Perspective maps (spot,
cube) store radial distance from the light, orthographic maps depth along the light; a cube
tap that leaves its face is redirected, by direction, into the neighbouring face, so filtering
crosses face edges. An orthographic PCF window that per-block depth bounds (shadow_tiles)
prove wholly lit or wholly shadowed takes no tap at all (_proven): the same value, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from texrender.jit import device_kernel, inline_kernel, kernel
from texrender.shading import shadow_tiles as T
from texrender.shading import shadows as S

_GRAZING = 1e-3    # smallest |cos| between receiver normal and tap ray used for predictions:
                   # 0.06 degrees from edge-on, where a flat floor's plane is still exact
_REL_EPS = 4e-7    # float32 depth storage: relative rounding of stored depths (2 ulp)
_MAX_SEARCH = 32   # pcss: blocker search radius cap, texels
_MAX_PENUMBRA = 64.0  # pcss: penumbra width cap, texels
_VSM_BLEED = 0.2   # vsm: light-bleeding reduction (fraction of the upper bound discarded)
_VSM_MIN_VARIANCE = S._VSM_MIN_VARIANCE


@kernel
def _view(table, i, face, x, y, z):
    """Point (x, y, z) in the view space of face ``face`` of light ``i``."""
    b = S.SH_VIEW + 12 * face
    return (table[i, b] * x + table[i, b + 1] * y + table[i, b + 2] * z + table[i, b + 3],
            table[i, b + 4] * x + table[i, b + 5] * y + table[i, b + 6] * z + table[i, b + 7],
            table[i, b + 8] * x + table[i, b + 9] * y + table[i, b + 10] * z + table[i, b + 11])


@kernel
def _rotate(table, i, face, x, y, z):
    b = S.SH_VIEW + 12 * face
    return (table[i, b] * x + table[i, b + 1] * y + table[i, b + 2] * z,
            table[i, b + 4] * x + table[i, b + 5] * y + table[i, b + 6] * z,
            table[i, b + 8] * x + table[i, b + 9] * y + table[i, b + 10] * z)


@kernel
def _unrotate(table, i, face, x, y, z):
    """World direction of a view-space direction (the transpose of the rotation)."""
    b = S.SH_VIEW + 12 * face
    return (table[i, b] * x + table[i, b + 4] * y + table[i, b + 8] * z,
            table[i, b + 1] * x + table[i, b + 5] * y + table[i, b + 9] * z,
            table[i, b + 2] * x + table[i, b + 6] * y + table[i, b + 10] * z)


@kernel
def cube_face(x, y, z):
    """OpenGL cube face (0..5 = +X, -X, +Y, -Y, +Z, -Z) of the direction's major axis."""
    ax = abs(x)
    ay = abs(y)
    az = abs(z)
    if ax >= ay and ax >= az:
        return 0 if x > 0.0 else 1
    if ay >= az:
        return 2 if y > 0.0 else 3
    return 4 if z > 0.0 else 5


@kernel
def _fetch(maps, table, i, face, ix, iy):
    res = int(table[i, S.SH_RES])
    return maps[int(table[i, S.SH_OFFSET]) + (face * res + iy) * res + ix]


@inline_kernel
def _tap(maps, table, i, face, ix, iy, px, py, pz, nx, ny, nz, lx, ly, lz, ortho, scale, res,
         cube):
    """(stored depth, predicted receiver depth) at texel (ix, iy) of ``face``.

    ``p`` is the (normal-offset) receiver point, ``n`` its geometric normal towards the light,
    ``l`` the light's position (perspective) -- all world space. A stored depth of EMPTY_DEPTH
    means no caster; texels off a non-cube map count as lit.
    """
    x = ((ix + 0.5) / res * 2.0 - 1.0) * scale
    y = (1.0 - (iy + 0.5) / res * 2.0) * scale
    if ortho:
        if ix < 0 or iy < 0 or ix >= res or iy >= res:
            return np.float64(S.EMPTY_DEPTH), 0.0
        vx, vy, vz = _view(table, i, face, px, py, pz)
        mx, my, mz = _rotate(table, i, face, nx, ny, nz)
        den = mz if abs(mz) > _GRAZING else (_GRAZING if mz >= 0.0 else -_GRAZING)
        predicted = -vz + (mx * (x - vx) + my * (y - vy)) / den
        return np.float64(_fetch(maps, table, i, face, ix, iy)), predicted
    # Perspective: the ray from the light through the texel centre, in world space.
    dx, dy, dz = _unrotate(table, i, face, x, y, -1.0)
    inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
    dx *= inv
    dy *= inv
    dz *= inv
    f = face
    jx = ix
    jy = iy
    if ix < 0 or iy < 0 or ix >= res or iy >= res:
        if not cube:
            return np.float64(S.EMPTY_DEPTH), 0.0
        # Off this face: the same direction lands in a neighbouring face.
        f = cube_face(dx, dy, dz)
        qx, qy, qz = _rotate(table, i, f, dx, dy, dz)
        jx = min(max(int(math.floor(((qx / -qz) + 1.0) * 0.5 * res)), 0), res - 1)
        jy = min(max(int(math.floor((1.0 - (qy / -qz)) * 0.5 * res)), 0), res - 1)
    # Receiver plane n . (X - p) = 0 along X = light + t d.
    cos_n = nx * dx + ny * dy + nz * dz
    if abs(cos_n) < _GRAZING:
        cos_n = -_GRAZING if cos_n <= 0.0 else _GRAZING
    predicted = (nx * (px - lx) + ny * (py - ly) + nz * (pz - lz)) / cos_n
    return np.float64(_fetch(maps, table, i, f, jx, jy)), predicted


@inline_kernel
def _receiver(table, i, face, px, py, pz, nx, ny, nz, lx, ly, lz):
    """Perspective maps: coefficients of the receiver plane's depth as a function of the
    tap's view-plane position (x, y), k sqrt(x^2 + y^2 + 1) / (m . (x, y, -1)) with m the
    normal in the face's view space and k = n . (p - light). (Orthographic: _ortho_frame.)"""
    mx, my, mz = _rotate(table, i, face, nx, ny, nz)
    k = nx * (px - lx) + ny * (py - ly) + nz * (pz - lz)
    return k, mx, my, mz


@inline_kernel
def _tap_fast(maps, base, res, ix, iy, ortho, scale, ca, cb, cc, cd):
    """(stored, predicted) for an in-face texel (the caller checks the bounds)."""
    x = ((ix + 0.5) / res * 2.0 - 1.0) * scale
    y = (1.0 - (iy + 0.5) / res * 2.0) * scale
    stored = np.float64(maps[base + iy * res + ix])
    if ortho:
        return stored, ca + cb * x + cc * y
    r = math.sqrt(x * x + y * y + 1.0)
    cos_n = (cb * x + cc * y - cd) / r
    if abs(cos_n) < _GRAZING:
        cos_n = -_GRAZING if cos_n <= 0.0 else _GRAZING
    return stored, ca / cos_n


@inline_kernel
def _ortho_frame(table, i, px, py, pz, gx, gy, gz):
    """Orthographic maps: continuous texel coords, texel size, the normal-offset point q and
    the receiver plane's depth ca + cb x + cc y over the view plane. With m = R g the normal
    in view space, m_z = g . l, so the tangent of the angle to the light that _bias takes,
    sqrt(1 - m_z^2) / m_z, is |(cb, cc)| = |(m_x, m_y)| / m_z: no second reciprocal."""
    tw = table[i, S.SH_TEXEL]  # texel world size
    scale = table[i, S.SH_SCALE]
    per_unit = table[i, S.SH_PER_UNIT]  # res / (2 scale)
    off = table[i, S.SH_NORMAL_BIAS] * tw
    qx = px + gx * off
    qy = py + gy * off
    qz = pz + gz * off
    vx, vy, vz = _view(table, i, 0, qx, qy, qz)
    mx, my, mz = _rotate(table, i, 0, gx, gy, gz)
    inv = 1.0 / (mz if abs(mz) > _GRAZING else (_GRAZING if mz >= 0.0 else -_GRAZING))
    cb = mx * inv
    cc = my * inv
    return ((vx + scale) * per_unit, (scale - vy) * per_unit, tw, qx, qy, qz,
            -vz - (cb * vx + cc * vy), cb, cc)


@inline_kernel
def _ortho_bias(table, i, tw, cb, cc):
    """_bias for an orthographic map: tan(angle to the light) = |(cb, cc)| (_ortho_frame)."""
    return table[i, S.SH_BIAS] + table[i, S.SH_SLOPE_BIAS] * tw * math.sqrt(cb * cb + cc * cc)


@inline_kernel
def _proven_window(maps, table, i, tx, ty, ca, cb, cc, bias):
    """_proven for light i's PCF window at (tx, ty) when its map has block bounds that reach
    the whole window inside the map; -1.0 (undecided) otherwise."""
    half = 0.5 * table[i, S.SH_KERNEL]
    res = table[i, S.SH_RES]
    tiles = int(table[i, S.SH_TILES])
    if (tiles == 0 or half > table[i, S.SH_APRON] or tx - half < 0.0 or ty - half < 0.0
            or tx + half >= res or ty + half >= res):
        return -1.0
    return _proven(maps, tiles, int(res), tx, ty, half, table[i, S.SH_SCALE],
                   table[i, S.SH_TEXEL], ca, cb, cc, bias)


@inline_kernel
def ortho_pcf_proven(maps, table, i, px, py, pz, gx, gy, gz):
    """Light i's visibility at p when it has an orthographic PCF map whose block bounds
    decide the window (1.0 or 0.0), else -1.0. The common case of map_visibility, small
    enough to inline into the shading loop: inlining all of map_visibility took 4 ns per
    pixel off the render but added 54 s to the cold compile (120 -> 174 s)."""
    if (table[i, S.SH_TECH] != S.TECH_PCF or table[i, S.SH_ORTHO] == 0.0
            or table[i, S.SH_TILES] == 0.0):
        return -1.0
    tx, ty, tw, qx, qy, qz, ca, cb, cc = _ortho_frame(table, i, px, py, pz, gx, gy, gz)
    return _proven_window(maps, table, i, tx, ty, ca, cb, cc, _ortho_bias(table, i, tw, cb, cc))


@inline_kernel
def _perspective_frame(table, i, px, py, pz, gx, gy, gz, lpx, lpy, lpz):
    """Perspective maps: face, continuous texel coords, texel world size at the point's
    depth, and the normal-offset point."""
    scale = table[i, S.SH_SCALE]
    per_unit = table[i, S.SH_PER_UNIT]  # res / (2 scale)
    cube = table[i, S.SH_FACES] == 6.0
    face = cube_face(px - lpx, py - lpy, pz - lpz) if cube else 0
    # The texel's size at the depth before the offset moves the point.
    vx, vy, vz = _view(table, i, face, px, py, pz)
    tw = table[i, S.SH_TEXEL] * max(-vz, 1e-30)
    off = table[i, S.SH_NORMAL_BIAS] * tw
    px += gx * off
    py += gy * off
    pz += gz * off
    if cube:
        face = cube_face(px - lpx, py - lpy, pz - lpz)
    vx, vy, vz = _view(table, i, face, px, py, pz)
    inv_d = 1.0 / max(-vz, 1e-30)
    return (face, (vx * inv_d + scale) * per_unit, (scale - vy * inv_d) * per_unit, tw, px, py,
            pz)


@inline_kernel
def _pcf_box(maps, table, i, face, tx, ty, width, px, py, pz, gx, gy, gz, lpx, lpy, lpz,
             ortho, scale, res, cube, ca, cb, cc, cd, bias):
    """Visibility under a width x width texel box centred at (tx, ty), area-weighted;
    ``ca .. cd`` are the receiver plane's coefficients (_ortho_frame, _receiver)."""
    half = 0.5 * width
    x0 = tx - half
    y0 = ty - half
    x1 = tx + half
    y1 = ty + half
    # floor(x0) >= 0 and floor(x1) < res, compared before any integer conversion.
    inside = x0 >= 0.0 and y0 >= 0.0 and x1 < res and y1 < res
    ix0 = int(math.floor(x0))
    iy0 = int(math.floor(y0))
    ix1 = int(math.floor(x1))
    iy1 = int(math.floor(y1))
    base = int(table[i, S.SH_OFFSET]) + face * res * res
    if inside:
        # The whole box inside the face (almost every pixel): no per-tap bounds or face
        # checks, branch-free compares, row sums weighted once per row.
        return _pcf_inside(maps, base, res, ix0, ix1, iy0, iy1, x0, y0, x1, y1, ortho, scale,
                           ca, cb, cc, cd, bias) / (width * width)
    lit = 0.0
    for iy in range(iy0, iy1 + 1):
        wy = min(iy + 1.0, ty + half) - max(float(iy), y0)
        if wy <= 0.0:
            continue
        for ix in range(ix0, ix1 + 1):
            wx = min(ix + 1.0, tx + half) - max(float(ix), x0)
            if wx <= 0.0:
                continue
            if 0 <= ix < res and 0 <= iy < res:
                stored, predicted = _tap_fast(maps, base, res, ix, iy, ortho, scale, ca, cb, cc,
                                              cd)
            elif cube:
                stored, predicted = _tap(maps, table, i, face, ix, iy, px, py, pz, gx, gy, gz,
                                         lpx, lpy, lpz, ortho, scale, res, cube)
            else:
                lit += wx * wy  # off a non-cube map: no caster information, lit
                continue
            if stored >= predicted - bias - _REL_EPS * abs(predicted):
                lit += wx * wy
    return lit / (width * width)


@inline_kernel
def _proven(maps, tiles, res, tx, ty, half, scale, s2, ca, cb, cc, bias):
    """1.0 if every tap of the half-width ``half`` window at (tx, ty) is lit, 0.0 if every one
    is shadowed, by the block bounds of shadow_tiles (orthographic maps); -1.0 when they
    cannot tell. Stored depth is within [P + rmin, P + rmax] of the block's plane P over the
    window, and the prediction ca + cb x + cc y is linear in the texel indices as P is, so
    (stored - predicted) is bounded by its linear part at the window's centre plus the
    slopes' reach to the corners. The taps' indices floor(tx - half) .. floor(tx + half) lie in
    [tx - half - 1, tx + half]: the bound is taken over that interval, which needs no floor."""
    bx = int(tx) >> T.TILE_SHIFT  # tx >= 0: truncation is the floor
    by = int(ty) >> T.TILE_SHIFT
    k = tiles + (by * T.tile_count(res) + bx) * T.TILE_FLOATS
    a = np.float64(maps[k])
    gx = np.float64(maps[k + 1])
    gy = np.float64(maps[k + 2])
    # s2 = 2 scale / res, the texel size: x = (ix + 0.5) s2 - scale, y = scale - (iy + 0.5) s2
    h = half + 0.5
    pc = ca + cb * (tx * s2 - scale) + cc * (scale - ty * s2)  # at index (tx - 0.5, ty - 0.5)
    lc = a + gx * (tx - 0.5 - T.tile_centre(bx, res)) + gy * (ty - 0.5 - T.tile_centre(by, res))
    lc -= pc
    spread = (abs(gx - cb * s2) + abs(gy + cc * s2)) * h
    margin = 1e-10 * (1.0 + abs(a) + abs(ca) + (abs(cb) + abs(cc)) * scale)
    if lc - spread + np.float64(maps[k + 3]) >= margin - bias:
        return 1.0  # stored >= predicted - bias at every tap: each compare passes
    reach = abs(pc) + (abs(cb) + abs(cc)) * (h * s2)
    if lc + spread + np.float64(maps[k + 4]) < -bias - _REL_EPS * reach - margin:
        return 0.0  # below even the rounding allowance at every tap: each compare fails
    return -1.0


@inline_kernel
def _pcf_inside(maps, base, res, ix0, ix1, iy0, iy1, x0, y0, x1, y1, ortho, scale, ca, cb, cc,
                cd, bias):
    """Area-weighted lit sum over texels [ix0, ix1] x [iy0, iy1], all inside the face; the
    box is [x0, x1] x [y0, y1] in texel units. Each tap is _tap_fast's compare; the rows are
    summed first and weighted once, and no tap needs a bounds or face check."""
    lit = 0.0
    for iy in range(iy0, iy1 + 1):
        wy = min(iy + 1.0, y1) - max(float(iy), y0)
        acc = 0.0
        for ix in range(ix0, ix1 + 1):
            wx = min(ix + 1.0, x1) - max(float(ix), x0)
            stored, predicted = _tap_fast(maps, base, res, ix, iy, ortho, scale, ca, cb, cc, cd)
            acc += wx if stored >= predicted - bias - _REL_EPS * abs(predicted) else 0.0
        lit += wy * acc
    return lit


@inline_kernel
def _bias(table, i, tw, gx, gy, gz, lx, ly, lz):
    """bias + slope_bias * (depth change across one texel along the steepest slope)."""
    c = max(abs(gx * lx + gy * ly + gz * lz), _GRAZING)
    slope = math.sqrt(max(1.0 - c * c, 0.0)) / c
    return table[i, S.SH_BIAS] + table[i, S.SH_SLOPE_BIAS] * tw * slope


@device_kernel
def map_visibility(maps, table, i, px, py, pz, gx, gy, gz, lx, ly, lz, lpx, lpy, lpz,
                   want_code, f_lmaps, f_pcss, f_vsm):
    """(visibility in [0, 1], shadow-test code) of light ``i`` at world point p.

    ``g`` is the geometric normal, already turned towards the light; ``l`` the unit vector
    towards the light; ``lp`` the light's position (perspective maps). Test codes: 0 lit,
    1 shadowed, 2 lit only thanks to the bias (the classic "almost the same" band); without
    ``want_code``, PCF and VSM skip that single compare and return code 0.

    Orthographic PCF first asks the map's block bounds (_proven), which decide almost every
    window without a tap; the shading loop asks them itself first (ortho_pcf_proven), so
    this real call (jit.device_kernel: a shorter cold compile than inlining) is only made
    for the rest.

    ``f_lmaps`` (perspective and cube maps), ``f_pcss`` and ``f_vsm`` are the shading
    variant's switches (texrender.features.ShadeVariant): None removes that code before numba
    types it, so a scene with only orthographic PCF compiles neither PCSS nor VSM.
    """
    tech = int(table[i, S.SH_TECH])
    ortho = True
    if f_lmaps is not None:
        ortho = table[i, S.SH_ORTHO] != 0.0
    cube = table[i, S.SH_FACES] == 6.0
    res = int(table[i, S.SH_RES])
    scale = table[i, S.SH_SCALE]
    if f_lmaps is None or ortho:
        face = 0
        tx, ty, tw, qx, qy, qz, ca, cb, cc = _ortho_frame(table, i, px, py, pz, gx, gy, gz)
        cd = 0.0
        bias = _ortho_bias(table, i, tw, cb, cc)
    else:
        face, tx, ty, tw, qx, qy, qz = _perspective_frame(table, i, px, py, pz, gx, gy, gz,
                                                          lpx, lpy, lpz)
        bias = _bias(table, i, tw, gx, gy, gz, lx, ly, lz)
        ca, cb, cc, cd = _receiver(table, i, face, qx, qy, qz, gx, gy, gz, lpx, lpy, lpz)
    code = 0
    predicted = 0.0
    pcss = False
    if f_pcss is not None:
        pcss = tech == S.TECH_PCSS
    if want_code or tech == S.TECH_HARD or pcss:
        # The classic single compare: the shadow-test colour, hard shadows, and PCSS's
        # receiver depth. (Each filter below is inlined once: every extra call site of an
        # inline kernel costs compile time, ~8 s for _pcf_box.)
        ix = int(math.floor(tx))
        iy = int(math.floor(ty))
        if 0 <= ix < res and 0 <= iy < res:
            stored, predicted = _tap_fast(maps, int(table[i, S.SH_OFFSET]) + face * res * res,
                                          res, ix, iy, ortho, scale, ca, cb, cc, cd)
        else:
            stored, predicted = _tap(maps, table, i, face, ix, iy, qx, qy, qz, gx, gy, gz,
                                     lpx, lpy, lpz, ortho, scale, res, cube)
        slack = bias + _REL_EPS * abs(predicted)
        if stored < predicted - slack:
            code = 1
        elif stored < predicted:
            code = 2
    if tech == S.TECH_HARD:
        return (np.float32(1.0) if code != 1 else np.float32(0.0)), code
    if tech == S.TECH_PCF:
        width = table[i, S.SH_KERNEL]
        if ortho:
            # The map's block bounds decide most windows without a tap.
            proven = _proven_window(maps, table, i, tx, ty, ca, cb, cc, bias)
            if proven >= 0.0:
                return np.float32(proven), code
        return np.float32(_pcf_box(maps, table, i, face, tx, ty, width, qx, qy, qz, gx, gy,
                                   gz, lpx, lpy, lpz, ortho, scale, res, cube, ca, cb, cc, cd,
                                   bias)), code
    if f_vsm is not None:
        if tech == S.TECH_VSM:
            return (_vsm(maps, table, i, face, tx, ty, qx, qy, qz, lpx, lpy, lpz, ortho, bias),
                    code)
    if f_pcss is None:
        return np.float32(1.0), code  # (unreachable: the variant has no other technique)
    # PCSS: blocker search, then a penumbra that grows with the receiver-blocker distance.
    size = table[i, S.SH_LIGHT_SIZE]
    near = table[i, S.SH_NEAR]
    d_r = predicted
    if ortho:
        search = (d_r - near) * size / tw
    else:
        search = size * (d_r - near) / (max(d_r, 1e-30) * max(near, 1e-30)) / (
            2.0 * scale / res)
    search = min(max(search, 1.0), float(_MAX_SEARCH))
    k = int(table[i, S.SH_KERNEL])
    total = 0.0
    count = 0
    for a in range(k):
        for b in range(k):
            sx = int(math.floor(tx + ((a + 0.5) / k * 2.0 - 1.0) * search))
            sy = int(math.floor(ty + ((b + 0.5) / k * 2.0 - 1.0) * search))
            s_d, s_p = _tap(maps, table, i, face, sx, sy, qx, qy, qz, gx, gy, gz,
                            lpx, lpy, lpz, ortho, scale, res, cube)
            if s_d < s_p - bias - _REL_EPS * abs(s_p):
                total += s_d
                count += 1
    if count == 0:
        return np.float32(1.0), code
    d_b = total / count
    if ortho:
        penumbra = 2.0 * (d_r - d_b) * size / tw
    else:
        penumbra = 2.0 * size * (d_r - d_b) / max(d_b, 1e-30) / tw
    width = min(max(penumbra, 1.0), _MAX_PENUMBRA)
    return np.float32(_pcf_box(maps, table, i, face, tx, ty, width, qx, qy, qz, gx, gy, gz,
                               lpx, lpy, lpz, ortho, scale, res, cube, ca, cb, cc, cd,
                               bias)), code


@inline_kernel
def _vsm(maps, table, i, face, tx, ty, qx, qy, qz, lpx, lpy, lpz, ortho, bias):
    """Chebyshev's upper bound on the lit fraction, from bilinear moments (clamped to the face)."""
    res = int(table[i, S.SH_RES])
    base = int(table[i, S.SH_OFFSET]) + face * res * res * 2
    x = min(max(tx - 0.5, 0.0), res - 1.0)
    y = min(max(ty - 0.5, 0.0), res - 1.0)
    ix = min(int(x), res - 2) if res > 1 else 0
    iy = min(int(y), res - 2) if res > 1 else 0
    fx = x - ix
    fy = y - iy
    m1 = 0.0
    m2 = 0.0
    for oy in range(2):
        for ox in range(2):
            w = (fx if ox else 1.0 - fx) * (fy if oy else 1.0 - fy)
            k = base + ((iy + oy) * res + ix + ox) * 2
            m1 += w * maps[k]
            m2 += w * maps[k + 1]
    if ortho:
        vx, vy, vz = _view(table, i, face, qx, qy, qz)
        d = -vz
    else:
        ddx = qx - lpx
        ddy = qy - lpy
        ddz = qz - lpz
        d = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
    dn = (d - bias - table[i, S.SH_VSM_MIN]) / table[i, S.SH_VSM_RANGE]
    if dn <= m1:
        return np.float32(1.0)
    var = max(m2 - m1 * m1, _VSM_MIN_VARIANCE)
    diff = dn - m1
    p = var / (var + diff * diff)
    return np.float32(min(max((p - _VSM_BLEED) / (1.0 - _VSM_BLEED), 0.0), 1.0))
