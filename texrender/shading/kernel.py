"""Deferred shading of a visibility buffer: once per pixel and triangle, box-filtered.

For every pixel the kernel finds the distinct triangles among its samples, rebuilds each
surface point exactly (the camera ray through the triangle's first covered sample, intersected
with the triangle in float64), gets uv derivatives from the rays one pixel over (pbrt-style ray
differentials, analytic per pixel), shades it (Lambert + normalised Blinn-Phong, directional /
point / spot lights, ambient) and weights it by the fraction of samples it covers.

Radiometry: Lambert is albedo/pi times irradiance times max(0, n.l); a directional light's
intensity is the irradiance on a surface facing it, a point/spot light's is radiant intensity
(irradiance I/d^2). Blinn-Phong lobe: specular * (s + 8) / (8 pi) * (n.h)^s, same irradiance.
"""

from __future__ import annotations

import math

import numpy as np

from texrender.jit import ROW_BLOCK, device_kernel, inline_kernel, kernel, run_shares
from texrender.shading import shadows as SH
from texrender.shading import tables as T
from texrender.geometry.bvh import STACK_SIZE, occluded
from texrender.shading.envmap import (BOX_SIZE, BR_CONE, BR_DN_X, BR_DN_Y, BR_P, BR_ROUGH,
                                      BR_SX, BR_SY, BR_WEIGHT, BR_X, BR_Y, BR_Z,
                                      env_lookup_batch, reflect, sh_irradiance)
from texrender.shading.shadow_lookup import map_visibility, ortho_pcf_proven
from texrender.textures.sampling import mip_level, sample
from texrender.textures.table import TEX_HEIGHT, TEX_WIDTH

# The variant switches as shade_rows takes them, in ShadeVariant's field order.
SWITCH_ARGS = (("shadow_maps", "f_maps"), ("local_maps", "f_lmaps"), ("pcss", "f_pcss"),
               ("vsm", "f_vsm"), ("raytraced", "f_rt"), ("albedo_texture", "f_alb"),
               ("slot_textures", "f_slot"), ("layers", "f_layers"), ("normal_map", "f_nmap"),
               ("bump", "f_bump"), ("displacement", "f_disp"), ("environment", "f_env"),
               ("env_background", "f_bg"), ("reflection", "f_refl"))


def variant_args(variant) -> tuple:
    """shade_rows' trailing switch arguments for a ShadeVariant: True where a switch is on,
    None where it is off (numba prunes ``if f is not None`` blocks on a None argument)."""
    return tuple(True if getattr(variant, name) else None for name, _ in SWITCH_ARGS)


_INV_PI = np.float32(1.0 / math.pi)
_MIN_DIST2 = 1e-12  # squared distance floor for point lights: a light on the surface stays finite


@kernel
def _ray(rays, sx, sy):
    ox = rays[0, 0] + sx * rays[1, 0] + sy * rays[2, 0]
    oy = rays[0, 1] + sx * rays[1, 1] + sy * rays[2, 1]
    oz = rays[0, 2] + sx * rays[1, 2] + sy * rays[2, 2]
    dx = rays[3, 0] + sx * rays[4, 0] + sy * rays[5, 0]
    dy = rays[3, 1] + sx * rays[4, 1] + sy * rays[5, 1]
    dz = rays[3, 2] + sx * rays[4, 2] + sy * rays[5, 2]
    return ox, oy, oz, dx, dy, dz


@kernel
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@kernel
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@kernel
def _perpendicular(x, y, z):
    """A unit vector perpendicular to the unit vector (x, y, z)."""
    if abs(x) < 0.9:
        return _normalize(0.0, z, -y, 0.0, 0.0, 1.0)  # (1, 0, 0) x n
    return _normalize(-z, 0.0, x, 0.0, 0.0, 1.0)      # (0, 1, 0) x n


@kernel
def _uv_lengths(uvk, i0, i1, i2, e1x, e1y, e1z, e2x, e2y, e2z):
    """|dP/du|, |dP/dv| of a triangle in uv set ``uvk``; (1, 1) for zero-area uvs."""
    du1 = np.float64(uvk[i1, 0] - uvk[i0, 0])
    dv1 = np.float64(uvk[i1, 1] - uvk[i0, 1])
    du2 = np.float64(uvk[i2, 0] - uvk[i0, 0])
    dv2 = np.float64(uvk[i2, 1] - uvk[i0, 1])
    det = du1 * dv2 - du2 * dv1
    if not abs(det) > 1e-20:  # a zero-area uv triangle has no derivative; any unit will do
        return 1.0, 1.0
    inv = 1.0 / det
    ux = (dv2 * e1x - dv1 * e2x) * inv
    uy = (dv2 * e1y - dv1 * e2y) * inv
    uz = (dv2 * e1z - dv1 * e2z) * inv
    vx = (du1 * e2x - du2 * e1x) * inv
    vy = (du1 * e2y - du2 * e1y) * inv
    vz = (du1 * e2z - du2 * e1z) * inv
    lu = math.sqrt(ux * ux + uy * uy + uz * uz)
    lv = math.sqrt(vx * vx + vy * vy + vz * vz)
    return (lu if lu > 0.0 else 1.0), (lv if lv > 0.0 else 1.0)


@kernel
def _normalize(x, y, z, fx, fy, fz):
    """Unit vector of (x, y, z), or the fallback (fx, fy, fz) if it is zero or not finite."""
    n2 = x * x + y * y + z * z
    # 1e-30: far below any real normal's length^2. Range compares, not np.isfinite: under our
    # fastmath flags isfinite(inf) was seen to compile to True; NaN fails both compares.
    if not (1e-30 < n2 < 1e300):
        return fx, fy, fz
    inv = 1.0 / math.sqrt(n2)
    return x * inv, y * inv, z * inv


@device_kernel
def _lights(lights, px, py, pz, nx, ny, nz, vx, vy, vz, ar, ag, ab, sr, sg, sb, shininess,
            day_night, night_r, night_g, night_b, overlap, night_gain, shadow, qx, qy, qz, gx, gy,
            gz, want_shadow, shadow_acc, test_acc, w, bumped, f_maps, f_lmaps, f_pcss, f_vsm,
            f_rt):
    """Reflected radiance from all lights at a point with shading normal n and view vector v.

    With ``day_night`` the first light's diffuse term is the classic day/night blend of the
    albedo (day) and the night colour (docs/scene-format.md, layer tables). Shadow lookups
    start from ``q`` (float64, the shadow-terminator-safe point) with receiver normal ``g``
    (the shading normal, facing the viewer). Each light's irradiance is scaled by
    its shadow visibility; with ``want_shadow`` the visibilities (weighted by ``w``) go into
    ``shadow_acc[light]`` and the first mapped light's shadow-test colour into ``test_acc``.

    ``f_*`` are the kernel variant's switches (:class:`texrender.features.ShadeVariant`): None
    removes a block before numba types it, so its callees are not even compiled; True keeps
    it. ``f_maps``: shadow-map lookups (``f_lmaps``, ``f_pcss``, ``f_vsm``: perspective and
    cube maps, PCSS, VSM), ``f_rt``: ray-traced shadows.
    """
    maps, table, bvh_nodes, bvh_links, bvh_tris, stack, ray_eps = shadow
    first_map = True
    pxf = np.float32(px)
    pyf = np.float32(py)
    pzf = np.float32(pz)
    r = np.float32(0.0)
    g = np.float32(0.0)
    b = np.float32(0.0)
    spec_norm = (shininess + np.float32(8.0)) * np.float32(0.125) * _INV_PI
    has_spec = (sr + sg + sb) > np.float32(0.0)
    for i in range(lights.shape[0]):
        kind = int(lights[i, T.L_TYPE])
        if kind == T.LIGHT_DIRECTIONAL:
            lx = -lights[i, T.L_DIRECTION]
            ly = -lights[i, T.L_DIRECTION + 1]
            lz = -lights[i, T.L_DIRECTION + 2]
            irr = np.float32(1.0)
        else:
            lx = lights[i, T.L_POSITION] - pxf
            ly = lights[i, T.L_POSITION + 1] - pyf
            lz = lights[i, T.L_POSITION + 2] - pzf
            d2 = max(lx * lx + ly * ly + lz * lz, np.float32(_MIN_DIST2))
            inv_d = np.float32(1.0) / math.sqrt(d2)
            lx *= inv_d
            ly *= inv_d
            lz *= inv_d
            irr = np.float32(1.0) / d2
            if kind == T.LIGHT_SPOT:
                cos_a = -(lx * lights[i, T.L_DIRECTION] + ly * lights[i, T.L_DIRECTION + 1]
                          + lz * lights[i, T.L_DIRECTION + 2])
                c0 = lights[i, T.L_COS_OUTER]
                c1 = lights[i, T.L_COS_INNER]
                if cos_a <= c0:
                    irr = np.float32(0.0)
                elif cos_a < c1:
                    f = (cos_a - c0) / (c1 - c0)
                    irr *= f * f * (np.float32(3.0) - np.float32(2.0) * f)  # smoothstep
        ndl = nx * lx + ny * ly + nz * lz
        dn_light = day_night and i == 0  # this light drives the day/night blend
        active = False  # this light casts shadows (a variant without shadows has none)
        if f_maps is not None or f_rt is not None:
            active = table[i, SH.SH_ACTIVE] != 0.0
        if active and (ndl > np.float32(0.0) or want_shadow or dn_light):
            vis = np.float32(0.0)
            code = 3  # facing away from the light
            cos_g = gx * lx + gy * ly + gz * lz
            if cos_g > 0.0:
                lpx = np.float64(lights[i, T.L_POSITION])
                lpy = np.float64(lights[i, T.L_POSITION + 1])
                lpz = np.float64(lights[i, T.L_POSITION + 2])
                traced = False
                if f_rt is not None:
                    traced = table[i, SH.SH_TECH] == SH.TECH_RAYTRACED
                if traced:
                    if f_rt is not None:  # (repeated so that numba prunes the call)
                        vis = _ray_visibility(bvh_nodes, bvh_links, bvh_tris, stack, table, i,
                                              kind == T.LIGHT_DIRECTIONAL, qx, qy, qz, gx, gy,
                                              gz, np.float64(lx), np.float64(ly),
                                              np.float64(lz), lpx, lpy, lpz, ray_eps)
                    code = 0 if vis > np.float32(0.0) else 1
                elif f_maps is not None:
                    vis = np.float32(-1.0)
                    if not want_shadow:  # (the shadow-test AOV wants map_visibility's code)
                        vis = np.float32(ortho_pcf_proven(maps, table, i, qx, qy, qz, gx, gy,
                                                          gz))
                    if vis < np.float32(0.0):
                        vis, code = map_visibility(maps, table, i, qx, qy, qz, gx, gy, gz,
                                                   np.float64(lx), np.float64(ly),
                                                   np.float64(lz), lpx, lpy, lpz, want_shadow,
                                                   f_lmaps, f_pcss, f_vsm)
            irr *= vis
            if want_shadow:
                shadow_acc[i] += w * vis
                if first_map:
                    first_map = False
                    test_acc[0] += w * (np.float32(1.0) if code == 1 or code == 2
                                        else np.float32(0.0))
                    test_acc[1] += w * (np.float32(1.0) if code == 0 or code == 2
                                        else np.float32(0.0))
                    test_acc[2] += w * (np.float32(1.0) if code == 3 else np.float32(0.0))
        elif want_shadow:
            shadow_acc[i] += w  # no shadows from this light: fully visible
        if bumped and ndl > np.float32(0.0):
            # Bump/normal-map terminator (Chiang, Li & Burley 2019): fade the light as the
            # perturbed normal leans past where the unperturbed surface still sees it.
            cos_s = np.float32(gx * lx + gy * ly + gz * lz)
            cos_sn = np.float32(gx * nx + gy * ny + gz * nz)
            if cos_s <= np.float32(0.0) or cos_sn <= np.float32(0.0):
                irr = np.float32(0.0)
            else:
                G = min(np.float32(1.0), cos_s / (ndl * cos_sn))
                irr *= -G * G * G + G * G + G
        er = irr * lights[i, T.L_RADIANCE]
        eg = irr * lights[i, T.L_RADIANCE + 1]
        eb = irr * lights[i, T.L_RADIANCE + 2]
        if dn_light:
            r += _day_night(ar, er, ndl, night_r, overlap, night_gain)
            g += _day_night(ag, eg, ndl, night_g, overlap, night_gain)
            b += _day_night(ab, eb, ndl, night_b, overlap, night_gain)
            if ndl <= np.float32(0.0) or not has_spec:
                continue
            fr = np.float32(0.0)
            fg = np.float32(0.0)
            fb = np.float32(0.0)
        else:
            if ndl <= np.float32(0.0) or irr == np.float32(0.0):
                continue
            fr = ar * _INV_PI
            fg = ag * _INV_PI
            fb = ab * _INV_PI
        if has_spec:
            hx, hy, hz = _normalize(lx + vx, ly + vy, lz + vz, nx, ny, nz)
            ndh = max(nx * hx + ny * hy + nz * hz, np.float32(0.0))
            lobe = spec_norm * ndh ** shininess
            fr += sr * lobe
            fg += sg * lobe
            fb += sb * lobe
        r += fr * ndl * er
        g += fg * ndl * eg
        b += fb * ndl * eb
    return r, g, b


@kernel
def _ray_visibility(nodes, links, tris, stack, table, i, directional, qx, qy, qz, gx, gy, gz,
                    lx, ly, lz, lpx, lpy, lpz, eps):
    """Fraction of shadow rays from q that reach the light (BVH any-hit). A light of size 0
    takes one ray; otherwise kernel x kernel stratified rays over its disc (point/spot:
    radius light_size; directional: the cone of angular radius atan(light_size))."""
    ox = qx + gx * eps  # eps: 1e-6 of the scene's extent, above float32 position rounding
    oy = qy + gy * eps
    oz = qz + gz * eps
    size = table[i, SH.SH_LIGHT_SIZE]
    k = int(table[i, SH.SH_KERNEL]) if size > 0.0 else 1
    # A frame around the direction to the light for the disc samples.
    ax, ay, az = _perpendicular(lx, ly, lz)
    bx, by, bz = _cross(lx, ly, lz, ax, ay, az)
    dist = 1e30
    if not directional:
        ddx = lpx - ox
        ddy = lpy - oy
        ddz = lpz - oz
        dist = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
    lit = 0
    for a in range(k):
        for b in range(k):
            # Concentric map of the stratum centre onto the unit disc (Shirley-Chiu).
            sx_ = 2.0 * (a + 0.5) / k - 1.0
            sy_ = 2.0 * (b + 0.5) / k - 1.0
            if k == 1:
                r = 0.0
                phi = 0.0
            elif abs(sx_) > abs(sy_):
                r = sx_
                phi = 0.25 * math.pi * sy_ / sx_
            else:
                r = sy_
                phi = 0.5 * math.pi - 0.25 * math.pi * sx_ / sy_
            cx = r * math.cos(phi) * size
            cy = r * math.sin(phi) * size
            if directional:
                dx = lx + cx * ax + cy * bx
                dy = ly + cx * ay + cy * by
                dz = lz + cx * az + cy * bz
                tmax = 1e30
            else:
                dx = lpx + cx * ax + cy * bx - ox
                dy = lpy + cx * ay + cy * by - oy
                dz = lpz + cx * az + cy * bz - oz
                tmax = 1.0 - 1e-6  # the direction spans the whole way to the light
            if not occluded(nodes, links, tris, ox, oy, oz, dx, dy, dz, 0.0, tmax, stack):
                lit += 1
    return np.float32(lit / (k * k))


@kernel
def _day_night(day, e, ndl, night, overlap, night_gain):
    """One channel of the classic day/night blend; overlap = 0 is a hard terminator."""
    day_w = e * _INV_PI * max(ndl + overlap, np.float32(0.0)) / (np.float32(1.0) + overlap)
    if overlap > np.float32(0.0):
        night_w = max(overlap - day_w, np.float32(0.0)) / overlap
    else:
        night_w = np.float32(1.0) if day_w <= np.float32(0.0) else np.float32(0.0)
    return day * day_w + night_gain * night * night_w


@inline_kernel
def _binding_uv(bind_i, bind_f, k, uvs, i0, i1, i2, b1, b2, db1dx, db2dx, db1dy, db2dy):
    """uv of binding k (its uv set, scaled, rotated, offset) and its screen derivatives."""
    uvk = uvs[bind_i[k, T.B_UV]]
    u0 = uvk[i0, 0]
    v0 = uvk[i0, 1]
    du1 = uvk[i1, 0] - u0
    dv1 = uvk[i1, 1] - v0
    du2 = uvk[i2, 0] - u0
    dv2 = uvk[i2, 1] - v0
    u = u0 + b1 * du1 + b2 * du2
    v = v0 + b1 * dv1 + b2 * dv2
    dudx = db1dx * du1 + db2dx * du2
    dvdx = db1dx * dv1 + db2dx * dv2
    dudy = db1dy * du1 + db2dy * du2
    dvdy = db1dy * dv1 + db2dy * dv2
    su = bind_f[k, T.B_SCALE]
    sv = bind_f[k, T.B_SCALE + 1]
    c = bind_f[k, T.B_COS]
    s = bind_f[k, T.B_SIN]
    # uv' = R (S uv) + offset; derivatives take the linear part only.
    tu = c * su * u - s * sv * v + bind_f[k, T.B_OFFSET]
    tv = s * su * u + c * sv * v + bind_f[k, T.B_OFFSET + 1]
    return (np.float32(tu), np.float32(tv),
            np.float32(c * su * dudx - s * sv * dvdx), np.float32(c * su * dudy - s * sv * dvdy),
            np.float32(s * su * dudx + c * sv * dvdx), np.float32(s * su * dudy + c * sv * dvdy))


@inline_kernel
def _lookup(tex_data, tex_info, bind_i, bind_f, k, uvs, i0, i1, i2, b1, b2,
            db1dx, db2dx, db1dy, db2dy):
    u, v, dudx, dudy, dvdx, dvdy = _binding_uv(bind_i, bind_f, k, uvs, i0, i1, i2, b1, b2,
                                               db1dx, db2dx, db1dy, db2dy)
    return sample(tex_data, tex_info, bind_i[k, T.B_TEXTURE], u, v, dudx, dudy, dvdx, dvdy)


@inline_kernel
def _slot_colour(mat_f, mat_i, m, col, slot, tex_data, tex_info, bind_i, bind_f, uvs, i0, i1,
                 i2, b1, b2, db1dx, db2dx, db1dy, db2dy, f_slot):
    """A material slot's RGB: its constant, times its texture where one is bound (``f_slot``
    None: no material of the scene binds one, and the lookup is not compiled)."""
    r = mat_f[m, col]
    g = mat_f[m, col + 1]
    b = mat_f[m, col + 2]
    k = -1
    if f_slot is not None:
        k = mat_i[m, slot]
    if k >= 0 and f_slot is not None:
        cr, cg, cb, _ = _lookup(tex_data, tex_info, bind_i, bind_f, k, uvs, i0, i1, i2, b1, b2,
                                db1dx, db2dx, db1dy, db2dy)
        r *= cr
        g *= cg
        b *= cb
    return r, g, b


@kernel
def _normal_change(normals, i0, i1, i2, db1, db2, side):
    """Change of the interpolated vertex normal for barycentric changes (db1, db2)."""
    return (side * (db1 * (normals[i1, 0] - normals[i0, 0]) + db2 * (normals[i2, 0] - normals[i0, 0])),
            side * (db1 * (normals[i1, 1] - normals[i0, 1]) + db2 * (normals[i2, 1] - normals[i0, 1])),
            side * (db1 * (normals[i1, 2] - normals[i0, 2]) + db2 * (normals[i2, 2] - normals[i0, 2])))


@kernel
def _terminator_point(positions, normals, i0, i1, i2, b0, b1, b2, px, py, pz, nx, ny, nz,
                      front):
    """Hanika's shadow-terminator point for the hit p (see _fragment); p itself where the
    smooth surface lies behind the facet. ``front``: the camera sees the front face."""
    qx = 0.0
    qy = 0.0
    qz = 0.0
    for k, bk in ((i0, b0), (i1, b1), (i2, b2)):
        wx = np.float64(positions[k, 0])
        wy = np.float64(positions[k, 1])
        wz = np.float64(positions[k, 2])
        mx = np.float64(normals[k, 0])
        my = np.float64(normals[k, 1])
        mz = np.float64(normals[k, 2])
        dd = (px - wx) * mx + (py - wy) * my + (pz - wz) * mz
        qx += bk * (px - dd * mx)
        qy += bk * (py - dd * my)
        qz += bk * (pz - dd * mz)
    # "Outwards" is towards the side the camera sees: seen from a concave side (inside a
    # sphere) the smooth surface lies behind the facet, and lookups from there self-shadow.
    seen = 1.0 if front else -1.0
    if ((qx - px) * nx + (qy - py) * ny + (qz - pz) * nz) * seen <= 0.0:
        return px, py, pz
    return qx, qy, qz


@kernel
def _linear(c0, cx, cy, sx, sy):
    """c0 + sx cx + sy cy: a linear form of the image position."""
    return c0 + sx * cx + sy * cy


@kernel
def _triangle_setup(rays, positions, indices, tri, c):
    """Write the per-triangle constants of _fragment's hit into ``c`` (float64, TRIANGLE_SETUP).

    Vertex p0, edges e1 and e2, the plane normal N = e1 x e2, |N|^2, |N| (0 when degenerate)
    and the unit geometric normal g (counter-clockwise front faces); then the hit as linear
    forms of the image position (sx, sy), each three coefficients (constant, d/dsx, d/dsy):
    the ray o + s d is linear in (sx, sy) (``rays``), so with the dual basis A1 = e2 x N / |N|^2
    and A2 = N x e1 / |N|^2 the distance is t = E / D and the barycentrics b_k = P_k + t Q_k
    for the linear forms E = (p0 - o).N, D = d.N, P_k = (o - p0).A_k and Q_k = d.A_k.
    shade_rows computes them once per run of fragments of one triangle (a row crosses a
    triangle in runs of many pixels), so a fragment evaluates six linear forms and one
    division instead of intersecting from scratch. (An array, not a returned tuple: a
    32-tuple carried through the row loop cost 2-3 s of each variant's cold compile.)"""
    i0 = indices[tri, 0]
    i1 = indices[tri, 1]
    i2 = indices[tri, 2]
    p0x = np.float64(positions[i0, 0])
    p0y = np.float64(positions[i0, 1])
    p0z = np.float64(positions[i0, 2])
    e1x = positions[i1, 0] - p0x
    e1y = positions[i1, 1] - p0y
    e1z = positions[i1, 2] - p0z
    e2x = positions[i2, 0] - p0x
    e2y = positions[i2, 1] - p0y
    e2z = positions[i2, 2] - p0z
    nx_, ny_, nz_ = _cross(e1x, e1y, e1z, e2x, e2y, e2z)
    nn = _dot(nx_, ny_, nz_, nx_, ny_, nz_)
    c[0] = p0x
    c[1] = p0y
    c[2] = p0z
    c[3] = e1x
    c[4] = e1y
    c[5] = e1z
    c[6] = e2x
    c[7] = e2y
    c[8] = e2z
    c[9] = nn
    if not 0.0 < nn < 1e300:  # degenerate: _fragment reports a miss
        c[10:] = 0.0
        c[12] = 1.0
        return
    inv_nn = 1.0 / nn
    a1x, a1y, a1z = _cross(e2x, e2y, e2z, nx_, ny_, nz_)
    a2x, a2y, a2z = _cross(nx_, ny_, nz_, e1x, e1y, e1z)
    a1x *= inv_nn
    a1y *= inv_nn
    a1z *= inv_nn
    a2x *= inv_nn
    a2y *= inv_nn
    a2z *= inv_nn
    gx, gy, gz = _normalize(nx_, ny_, nz_, 0.0, 1.0, 0.0)
    # rays: o = rays[0] + sx rays[1] + sy rays[2], d = rays[3] + sx rays[4] + sy rays[5].
    qx = rays[0, 0] - p0x
    qy = rays[0, 1] - p0y
    qz = rays[0, 2] - p0z
    ox1, oy1, oz1 = rays[1, 0], rays[1, 1], rays[1, 2]
    ox2, oy2, oz2 = rays[2, 0], rays[2, 1], rays[2, 2]
    dx0, dy0, dz0 = rays[3, 0], rays[3, 1], rays[3, 2]
    dx1, dy1, dz1 = rays[4, 0], rays[4, 1], rays[4, 2]
    dx2, dy2, dz2 = rays[5, 0], rays[5, 1], rays[5, 2]
    c[10] = math.sqrt(nn)
    c[11] = gx
    c[12] = gy
    c[13] = gz
    c[14] = -_dot(qx, qy, qz, nx_, ny_, nz_)
    c[15] = -_dot(ox1, oy1, oz1, nx_, ny_, nz_)
    c[16] = -_dot(ox2, oy2, oz2, nx_, ny_, nz_)
    c[17] = _dot(dx0, dy0, dz0, nx_, ny_, nz_)
    c[18] = _dot(dx1, dy1, dz1, nx_, ny_, nz_)
    c[19] = _dot(dx2, dy2, dz2, nx_, ny_, nz_)
    c[20] = _dot(qx, qy, qz, a1x, a1y, a1z)
    c[21] = _dot(ox1, oy1, oz1, a1x, a1y, a1z)
    c[22] = _dot(ox2, oy2, oz2, a1x, a1y, a1z)
    c[23] = _dot(dx0, dy0, dz0, a1x, a1y, a1z)
    c[24] = _dot(dx1, dy1, dz1, a1x, a1y, a1z)
    c[25] = _dot(dx2, dy2, dz2, a1x, a1y, a1z)
    c[26] = _dot(qx, qy, qz, a2x, a2y, a2z)
    c[27] = _dot(ox1, oy1, oz1, a2x, a2y, a2z)
    c[28] = _dot(ox2, oy2, oz2, a2x, a2y, a2z)
    c[29] = _dot(dx0, dy0, dz0, a2x, a2y, a2z)
    c[30] = _dot(dx1, dy1, dz1, a2x, a2y, a2z)
    c[31] = _dot(dx2, dy2, dz2, a2x, a2y, a2z)


@inline_kernel
def _fragment(rays, sx, sy, tri, setup, geom, mats, lights, tex, params, shadow, want_shadow,
              aov_flags, shadow_acc, test_acc, w, extra, extra_acc, env, rec, col, f_maps, f_lmaps,
              f_pcss, f_vsm, f_rt, f_alb, f_slot, f_layers, f_nmap, f_bump, f_disp, f_env,
              f_refl):
    """Shade one triangle at sample position (sx, sy): radiance, depth, normal, uv, albedo.

    ``setup``: the triangle's constants (_triangle_setup). ``aov_flags``: the render's AOV
    bits (tables.AOV_*); values only AOVs read are computed only when asked for.
    ``f_*`` are the variant's switches (:class:`texrender.features.ShadeVariant`, None = off;
    see _lights): a block whose switch is None is removed before numba types it."""
    positions, normals, uvs, indices, tri_material, tangents = geom
    mat_f, mat_i, bind_i, bind_f = mats
    tex_data, tex_info = tex
    i0 = indices[tri, 0]
    i1 = indices[tri, 1]
    i2 = indices[tri, 2]
    p0x, p0y, p0z = setup[0], setup[1], setup[2]
    e1x, e1y, e1z = setup[3], setup[4], setup[5]
    e2x, e2y, e2z = setup[6], setup[7], setup[8]
    nn, scale_n = setup[9], setup[10]
    gx, gy, gz = setup[11], setup[12], setup[13]
    E0, Ex, Ey, D0, Dx, Dy = setup[14], setup[15], setup[16], setup[17], setup[18], setup[19]
    P10, P1x, P1y, Q10, Q1x, Q1y = setup[20], setup[21], setup[22], setup[23], setup[24], setup[25]
    P20, P2x, P2y, Q20, Q2x, Q2y = setup[26], setup[27], setup[28], setup[29], setup[30], setup[31]

    # Exact hit of the sample's camera ray with the triangle's plane, in float64, from the
    # setup's linear forms: t = E / D, b_k = P_k + t Q_k. The uv derivatives are the analytic
    # derivatives of this hit with respect to the pixel position (the limit of pbrt's
    # one-pixel ray differentials): dt/dsx = (E_x - t D_x) / D, db_k/dsx = P_kx + t Q_kx +
    # (dt/dsx) Q_k.
    ox, oy, oz, dx, dy, dz = _ray(rays, sx, sy)
    dn = _linear(D0, Dx, Dy, sx, sy)
    dist = _linear(E0, Ex, Ey, sx, sy)
    # A miss (depth -1: the caller drops the sample's coverage): a degenerate triangle, or
    # one seen exactly edge-on -- the ray parallel to its plane, or (perspective) the eye in
    # its plane -- to 1e-7, the relative precision of float32 vertex positions (compared
    # squared: |d.N| > 1e-7 |d| |N| and |(p0 - o).N| > 1e-7 |p0 - o| |N|). Snapping turns such
    # a triangle into a 1/256-pixel sliver that the rasterizer may still cover.
    ex = p0x - ox
    ey = p0y - oy
    ez = p0z - oz
    if (not (0.0 < nn < 1e300) or not (-1e300 < dn < 1e300)
            or not dn * dn > 1e-14 * nn * _dot(dx, dy, dz, dx, dy, dz)
            or not dist * dist > 1e-14 * nn * _dot(ex, ey, ez, ex, ey, ez)):
        z = np.float32(0.0)
        return z, z, z, np.float32(-1.0), z, z, z, z, z, z, z, z, z, z, z, z
    inv_dn = 1.0 / dn
    t = dist * inv_dn
    q1 = _linear(Q10, Q1x, Q1y, sx, sy)
    q2 = _linear(Q20, Q2x, Q2y, sx, sy)
    b1 = _linear(P10, P1x, P1y, sx, sy) + t * q1
    b2 = _linear(P20, P2x, P2y, sx, sy) + t * q2
    dtdx = (Ex - t * Dx) * inv_dn
    dtdy = (Ey - t * Dy) * inv_dn
    db1dx = P1x + t * Q1x + dtdx * q1
    db2dx = P2x + t * Q2x + dtdx * q2
    db1dy = P1y + t * Q1y + dtdy * q1
    db2dy = P2y + t * Q2y + dtdy * q2
    # The reflection cone starts from the pixel's footprint (env_lookup_batch scales it); the
    # texture lookups filter over the fragment's: the pixel, or one sample's share of it
    # (P_FOOTPRINT = 1 / sqrt(S) when each sample is shaded; times 1.0 is exact).
    pdb1dx = db1dx
    pdb2dx = db2dx
    pdb1dy = db1dy
    pdb2dy = db2dy
    footprint = params[T.P_FOOTPRINT]
    db1dx *= footprint
    db2dx *= footprint
    db1dy *= footprint
    db2dy *= footprint
    # The sample is inside the triangle; clamping only removes rounding excursions.
    b1 = min(max(b1, 0.0), 1.0)
    b2 = min(max(b2, 0.0), 1.0 - b1)
    b0 = 1.0 - b1 - b2

    px = p0x + b1 * e1x + b2 * e2x
    py = p0y + b1 * e1y + b2 * e2y
    pz = p0z + b1 * e1z + b2 * e2z

    # Interpolated shading normal (the geometric normal g is the setup's).
    nx = b0 * normals[i0, 0] + b1 * normals[i1, 0] + b2 * normals[i2, 0]
    ny = b0 * normals[i0, 1] + b1 * normals[i1, 1] + b2 * normals[i2, 1]
    nz = b0 * normals[i0, 2] + b1 * normals[i1, 2] + b2 * normals[i2, 2]
    nx, ny, nz = _normalize(nx, ny, nz, gx, gy, gz)
    # The receiver normal of shadow lookups: the smooth, unperturbed shading normal.
    sx0, sy0, sz0 = nx, ny, nz
    vx, vy, vz = _normalize(-dx, -dy, -dz, 0.0, 0.0, 1.0)
    # Shadow lookups start from the point on the smooth surface the vertex normals imply
    # (Hanika 2021, "Hacking the shadow terminator"): the average of p projected onto each
    # vertex's tangent plane, used only when it moves outwards. On a coarse sphere this keeps
    # the facets from shadowing the smoothly shaded surface near the terminator.
    qx = px
    qy = py
    qz = pz
    if f_maps is not None or f_rt is not None:  # (only shadow lookups read q)
        qx, qy, qz = _terminator_point(positions, normals, i0, i1, i2, b0, b1, b2, px, py, pz,
                                       nx, ny, nz, gx * vx + gy * vy + gz * vz >= 0.0)
    # Tangent frame of the front side: t along +u, b along +v (vertex tangents carry the
    # handedness, so mirrored uvs work). Degenerate tangents fall back to any perpendicular.
    # Only normal maps, bump maps and the tangent AOV read it.
    tax = 0.0
    tay = 0.0
    taz = 0.0
    bbx = 0.0
    bby = 0.0
    bbz = 0.0
    if f_nmap is not None or f_bump is not None or extra:
        tax = b0 * tangents[i0, 0] + b1 * tangents[i1, 0] + b2 * tangents[i2, 0]
        tay = b0 * tangents[i0, 1] + b1 * tangents[i1, 1] + b2 * tangents[i2, 1]
        taz = b0 * tangents[i0, 2] + b1 * tangents[i1, 2] + b2 * tangents[i2, 2]
        hand = 1.0 if tangents[i0, 3] >= 0.0 else -1.0
        dn_ = tax * nx + tay * ny + taz * nz
        fx, fy, fz = _perpendicular(nx, ny, nz)
        tax, tay, taz = _normalize(tax - dn_ * nx, tay - dn_ * ny, taz - dn_ * nz, fx, fy, fz)
        bbx, bby, bbz = _cross(nx, ny, nz, tax, tay, taz)
        bbx *= hand
        bby *= hand
        bbz *= hand
    m = tri_material[tri]
    bumped = False
    height = 0.0
    k = -1
    if f_nmap is not None:
        k = mat_i[m, T.MATI_NORMAL_MAP]
    if k >= 0 and f_nmap is not None:
        cr, cg, cb, _ = _lookup(tex_data, tex_info, bind_i, bind_f, k, uvs, i0, i1, i2, b1, b2,
                                db1dx, db2dx, db1dy, db2dy)
        strength = mat_f[m, T.MAT_NORMAL_STRENGTH]
        mx = (2.0 * cr - 1.0) * strength
        my = (2.0 * cg - 1.0) * strength
        if mat_f[m, T.MAT_NORMAL_DIRECTX] != 0.0:
            my = -my
        mz = 2.0 * cb - 1.0
        # A texel at (0.5, 0.5, 0.5) encodes no direction (filtering leaves ~1e-7 of it):
        # below length 1e-3 (1/8 of an 8-bit code step) keep the unperturbed normal.
        if mx * mx + my * my + mz * mz > 1e-6:
            nx, ny, nz = _normalize(mx * tax + my * bbx + mz * nx,
                                    mx * tay + my * bby + mz * ny,
                                    mx * taz + my * bbz + mz * nz, nx, ny, nz)
            bumped = True
    k = -1
    if f_bump is not None:
        k = mat_i[m, T.MATI_BUMP]
    kd = -1
    if f_disp is not None:
        kd = mat_i[m, T.MATI_DISPLACEMENT]
    if k >= 0 and f_bump is not None:
        tu, tv, dudx, dudy, dvdx, dvdy = _binding_uv(bind_i, bind_f, k, uvs, i0, i1, i2, b1,
                                                     b2, db1dx, db2dx, db1dy, db2dy)
        t_b = bind_i[k, T.B_TEXTURE]
        # Finite-difference step tied to the pixel footprint (pbrt's BumpMap); one texel
        # where the footprint vanishes (e.g. a magnified texture seen head-on at a point).
        du = 0.5 * (abs(dudx) + abs(dudy))
        dv = 0.5 * (abs(dvdx) + abs(dvdy))
        if not du > 1e-8:
            du = 1.0 / tex_info[t_b, TEX_WIDTH]
        if not dv > 1e-8:
            dv = 1.0 / tex_info[t_b, TEX_HEIGHT]
        h0 = sample(tex_data, tex_info, t_b, tu, tv, dudx, dudy, dvdx, dvdy)[0]
        hu = sample(tex_data, tex_info, t_b, np.float32(tu + du), tv, dudx, dudy, dvdx,
                    dvdy)[0]
        hv = sample(tex_data, tex_info, t_b, tu, np.float32(tv + dv), dudx, dudy, dvdx,
                    dvdy)[0]
        scale = mat_f[m, T.MAT_BUMP_SCALE]
        len_u, len_v = _uv_lengths(uvs[bind_i[k, T.B_UV]], i0, i1, i2, e1x, e1y, e1z, e2x,
                                   e2y, e2z)
        grad_u = scale * (hu - h0) / du / (len_u / bind_f[k, T.B_SCALE])
        grad_v = scale * (hv - h0) / dv / (len_v / bind_f[k, T.B_SCALE + 1])
        nx, ny, nz = _normalize(nx - grad_u * tax - grad_v * bbx, ny - grad_u * tay - grad_v * bby,
                                nz - grad_u * taz - grad_v * bbz, nx, ny, nz)
        height = scale * h0
        bumped = True
    elif kd >= 0 and f_disp is not None:
        hd = _lookup(tex_data, tex_info, bind_i, bind_f, kd, uvs, i0, i1, i2, b1, b2,
                     db1dx, db2dx, db1dy, db2dy)[0]
        height = mat_f[m, T.MAT_DISP_SCALE] * (hd - mat_f[m, T.MAT_DISP_MIDLEVEL])
    rx, ry, rz = qx, qy, qz
    if gx * vx + gy * vy + gz * vz < 0.0:
        # Back side seen: light it as a two-sided surface.
        gx, gy, gz = -gx, -gy, -gz
        nx, ny, nz = -nx, -ny, -nz
        sx0, sy0, sz0 = -sx0, -sy0, -sz0
    if bumped and nx * vx + ny * vy + nz * vz < 0.0:
        # A perturbed normal facing away from the viewer is reflected back (as Mitsuba does).
        c2 = 2.0 * (nx * vx + ny * vy + nz * vz)
        nx, ny, nz = _normalize(nx - c2 * vx, ny - c2 * vy, nz - c2 * vz, sx0, sy0, sz0)
    if extra:
        extra_acc[0] += w * np.float32(gx)
        extra_acc[1] += w * np.float32(gy)
        extra_acc[2] += w * np.float32(gz)
        extra_acc[3] += w * np.float32(tax)
        extra_acc[4] += w * np.float32(tay)
        extra_acc[5] += w * np.float32(taz)
        extra_acc[6] += w * np.float32(height)

    # The uv AOVs' values, only where asked for: LLVM did not sink them into the caller's
    # conditional stores (6-7 % of a plain variant's shading time).
    u = 0.0
    v = 0.0
    if aov_flags & T.AOV_UV:
        uvs0 = uvs[0]
        u = uvs0[i0, 0] * b0 + uvs0[i1, 0] * b1 + uvs0[i2, 0] * b2
        v = uvs0[i0, 1] * b0 + uvs0[i1, 1] * b1 + uvs0[i2, 1] * b2
    u1 = 0.0
    v1 = 0.0
    if aov_flags & T.AOV_UV1 and uvs.shape[0] > 1:
        uvs1 = uvs[1]
        u1 = uvs1[i0, 0] * b0 + uvs1[i1, 0] * b1 + uvs1[i2, 0] * b2
        v1 = uvs1[i0, 1] * b0 + uvs1[i1, 1] * b1 + uvs1[i2, 1] * b2

    ar = mat_f[m, T.MAT_ALBEDO]
    ag = mat_f[m, T.MAT_ALBEDO + 1]
    ab = mat_f[m, T.MAT_ALBEDO + 2]
    level = np.float32(0.0)
    k = -1
    if f_alb is not None:
        k = mat_i[m, T.MATI_ALBEDO]
    if k >= 0 and f_alb is not None:
        tu, tv, dudx, dudy, dvdx, dvdy = _binding_uv(bind_i, bind_f, k, uvs, i0, i1, i2, b1,
                                                     b2, db1dx, db2dx, db1dy, db2dy)
        t_alb = bind_i[k, T.B_TEXTURE]
        cr, cg, cb, _ = sample(tex_data, tex_info, t_alb, tu, tv, dudx, dudy, dvdx, dvdy)
        ar *= cr
        ag *= cg
        ab *= cb
        if aov_flags & T.AOV_MIP:
            level = mip_level(tex_info, t_alb, dudx, dudy, dvdx, dvdy)
    # The albedo layer stack, in order.
    day_night = False
    night_r = np.float32(0.0)
    night_g = np.float32(0.0)
    night_b = np.float32(0.0)
    overlap = np.float32(0.0)
    night_gain = np.float32(0.0)
    if f_layers is not None:
        first = mat_i[m, T.MATI_LAYER_FIRST]
        for k in range(first, first + mat_i[m, T.MATI_LAYER_COUNT]):
            lr_, lg_, lb_, _ = _lookup(tex_data, tex_info, bind_i, bind_f, k, uvs, i0, i1, i2, b1,
                                       b2, db1dx, db2dx, db1dy, db2dy)
            f = bind_f[k, T.B_FACTOR]
            mode = bind_i[k, T.B_BLEND]
            if mode == T.BLEND_MIX:
                mk = bind_i[k, T.B_MASK]
                if mk >= 0:
                    f *= _lookup(tex_data, tex_info, bind_i, bind_f, mk, uvs, i0, i1, i2, b1, b2,
                                 db1dx, db2dx, db1dy, db2dy)[0]
                ar += (lr_ - ar) * f
                ag += (lg_ - ag) * f
                ab += (lb_ - ab) * f
            elif mode == T.BLEND_MULTIPLY:
                ar += (ar * lr_ - ar) * f
                ag += (ag * lg_ - ag) * f
                ab += (ab * lb_ - ab) * f
            elif mode == T.BLEND_ADD:
                ar += lr_ * f
                ag += lg_ * f
                ab += lb_ * f
            elif mode == T.BLEND_SCREEN:
                one = np.float32(1.0)
                ar += (one - (one - ar) * (one - lr_) - ar) * f
                ag += (one - (one - ag) * (one - lg_) - ag) * f
                ab += (one - (one - ab) * (one - lb_) - ab) * f
            else:  # day_night: this layer is the night side, lit by the first light
                day_night = True
                night_r = lr_ * f
                night_g = lg_ * f
                night_b = lb_ * f
                overlap = bind_f[k, T.B_OVERLAP]
                night_gain = bind_f[k, T.B_NIGHT_GAIN]
    sr, sg, sb = _slot_colour(mat_f, mat_i, m, T.MAT_SPECULAR, T.MATI_SPECULAR, tex_data,
                              tex_info, bind_i, bind_f, uvs, i0, i1, i2, b1, b2, db1dx, db2dx,
                              db1dy, db2dy, f_slot)
    er, eg, eb = _slot_colour(mat_f, mat_i, m, T.MAT_EMISSION, T.MATI_EMISSION, tex_data,
                              tex_info, bind_i, bind_f, uvs, i0, i1, i2, b1, b2, db1dx, db2dx,
                              db1dy, db2dy, f_slot)

    nxf = np.float32(nx)
    nyf = np.float32(ny)
    nzf = np.float32(nz)
    # np.bool_: day_night and bumped start as the literal False; numba typed _lights once for
    # Literal[bool](False) and again for bool where a branch sets them (+3 s of a compile).
    lr, lg, lb = _lights(lights, px, py, pz, nxf, nyf, nzf, np.float32(vx), np.float32(vy),
                         np.float32(vz), ar, ag, ab, sr, sg, sb, mat_f[m, T.MAT_SHININESS],
                         np.bool_(day_night), night_r, night_g, night_b, overlap, night_gain,
                         shadow, rx, ry, rz, sx0, sy0, sz0, want_shadow, shadow_acc, test_acc, w,
                         np.bool_(bumped), f_maps, f_lmaps, f_pcss, f_vsm, f_rt)
    lr += params[T.P_AMBIENT] * ar + er
    lg += params[T.P_AMBIENT + 1] * ag + eg
    lb += params[T.P_AMBIENT + 2] * ab + eb
    env_sh = env.sh  # the map itself is read by the row's batch (env_lookup_batch)
    env_p = env.params
    rx_ = 0.0
    ry_ = 0.0
    rz_ = 0.0
    d_f = np.float32(0.0)  # the weight of a deferred mirror lookup (0: none)
    strength = mat_f[m, T.MAT_REFLECT]
    if extra:
        # r = 2(n.v)n - v: the reflection AOV shows it with or without an environment.
        rx_, ry_, rz_ = reflect(nx, ny, nz, vx, vy, vz)
    env_on = False
    if f_env is not None:
        env_on = env_p[T.E_ACTIVE] != 0.0
    if env_on:
        if env_p[T.E_AMBIENT] > 0.0:
            ir, ig, ib = sh_irradiance(env_sh, nxf, nyf, nzf)
            k_amb = env_p[T.E_AMBIENT] * _INV_PI
            lr += k_amb * ar * ir
            lg += k_amb * ag * ig
            lb += k_amb * ab * ib
        if f_refl is not None and strength > 0.0:
            # The reflection cone of the pixel: Igehy's differential of r from the change of
            # the (interpolated) normal and of the view vector one pixel over (mirror_cone).
            # float32: the cone only picks MIP levels, where a relative error of 1e-6 moves a
            # trilinear weight by 1e-6.
            side = np.float32(1.0 if gx * nx + gy * ny + gz * nz >= 0.0 else -1.0)
            dnx_x, dny_x, dnz_x = _normal_change(normals, i0, i1, i2, np.float32(pdb1dx),
                                                 np.float32(pdb2dx), side)
            dnx_y, dny_y, dnz_y = _normal_change(normals, i0, i1, i2, np.float32(pdb1dy),
                                                 np.float32(pdb2dy), side)
            # Every reflection is deferred to the end of the row: the record carries n, its
            # changes, the image position, the roughness (and for a box-projected map the
            # point), env_lookup_batch computes v (mirror_view), the reflection, its cone and
            # the lookup, and the caller adds f times its colour. Off the per-pixel
            # dependency chain and in vectorised form (docs/environment-maps.md).
            f = strength
            if mat_f[m, T.MAT_FRESNEL] != 0.0:
                c = min(max(nx * vx + ny * vy + nz * vz, 0.0), 1.0)
                f0 = mat_f[m, T.MAT_F0]
                f = strength * (f0 + (1.0 - f0) * (1.0 - c) ** 5)
            keep = np.float32(1.0 - f)
            lr = lr * keep
            lg = lg * keep
            lb = lb * keep
            d_f = np.float32(f)
            rec[BR_X, col] = nxf
            rec[BR_Y, col] = nyf
            rec[BR_Z, col] = nzf
            rec[BR_SX, col] = np.float32(sx)
            rec[BR_SY, col] = np.float32(sy)
            rec[BR_DN_X, col] = dnx_x
            rec[BR_DN_X + 1, col] = dny_x
            rec[BR_DN_X + 2, col] = dnz_x
            rec[BR_DN_Y, col] = dnx_y
            rec[BR_DN_Y + 1, col] = dny_y
            rec[BR_DN_Y + 2, col] = dnz_y
            rec[BR_ROUGH, col] = mat_f[m, T.MAT_ROUGHNESS]
            if env_p[T.E_BOX] != 0.0:
                rec[BR_P, col] = np.float32(px)
                rec[BR_P + 1, col] = np.float32(py)
                rec[BR_P + 2, col] = np.float32(pz)
    if extra:
        extra_acc[8] += w * np.float32(rx_)
        extra_acc[9] += w * np.float32(ry_)
        extra_acc[10] += w * np.float32(rz_)
    return (lr, lg, lb, np.float32(t), nxf, nyf, nzf, np.float32(u), np.float32(v), ar, ag, ab,
            np.float32(u1), np.float32(v1), level, d_f)


@device_kernel
def shade_rows(first, step, thread, ids, offsets, rays, geom, mats, lights, tex, params, shadow,
               env, flags, out, scratch, f_maps, f_lmaps, f_pcss, f_vsm, f_rt, f_alb, f_slot,
               f_layers, f_nmap, f_bump, f_disp, f_env, f_bg, f_refl):
    """Shade the visibility buffer ``ids`` (H, W, S) into the buffers of ``out``.

    The trailing ``f_*`` arguments are the kernel variant (:func:`variant_args` of a
    :class:`texrender.features.ShadeVariant`, in its field order): each is True or None, and a
    None switch removes its block before numba types it. So each variant is its own compiled
    specialisation (cached on disk per variant), and a scene compiles, loads and branches over
    only the effects it uses. A scene must not use an effect its variant leaves out.

    The argument groups are named records (texrender.shading.records): ``geom`` Geometry,
    ``mats`` Materials, ``tex`` Textures, ``shadow`` Shadows, ``env`` Environment, ``out``
    Outputs (the beauty image, alpha and the AOVs), ``scratch`` Scratch. AOV buffers not
    requested in ``flags`` may be empty and are not touched. AOVs are box-filtered like the beauty image (coverage
    weighted), except depth, which is the nearest surface's. ``params[P_SHADING]`` says which
    fragments are shaded: SHADE_PIXEL, each triangle in a pixel once (MSAA-style), at the
    pixel centre if it covers every sample, else at the centroid of the samples it covers;
    SHADE_SAMPLE, every covered sample at its own position, with the texture footprint and
    reflection cone of its share of the pixel (``params[P_FOOTPRINT]``); SHADE_REFINE, the
    same for the pixels ``scratch.refine`` marks, leaving the others as they are (the
    adaptive second pass). The shading_rate AOV counts the fragments shaded in each pixel.

    ``scratch``: ``accumulators`` float32 (H, max(lights, 1) + 15) and ``stacks`` int32
    (H, STACK_SIZE), each row's accumulators and BVH stack (a row owns its slice: race-free,
    deterministic); then, per thread (leading axis; a row is shaded by one thread), for the
    row's deferred environment lookups: ``records`` float32 (T, BATCH_REC, N) (envmap.BR_*,
    one column per lookup: the mirror records of each sample in columns 0 .., the
    background's direction records, one per pixel, from column W * S), ``record_x`` int32
    (T, N) their pixel columns, ``batch_work`` float32 (T, BATCH_WORK, N) and ``batch_rgb``
    (T, N, 3) env_lookup_batch's work and results, N >= W * (S + 1); ``triangle`` float64
    (T, TRIANGLE_SETUP), the setup of the triangle being shaded (_triangle_setup).
    This call shades the row blocks ``first, first + step, ...`` on worker ``thread`` (its
    environment scratch): :func:`shade_image` runs one call per thread. Compiled without
    reference counting (jit.device_kernel): numba would otherwise incref and decref,
    atomically, each of the ~25 arrays every shaded fragment passes to _fragment.
    """
    (beauty, alpha, aov_depth, aov_normal, aov_uv, aov_albedo, aov_uv1, aov_mip, aov_shadow,
     aov_test, aov_ngeom, aov_tangent, aov_height, aov_npert, aov_refl, aov_rate) = out
    extra = (flags & (T.AOV_NORMAL_GEOMETRIC | T.AOV_TANGENT | T.AOV_HEIGHT
                      | T.AOV_NORMAL_PERTURBED | T.AOV_REFLECTION)) != 0
    env_data, env_info, env_sh, env_p = env
    env_bg = False
    if f_bg is not None:
        env_bg = env_p[T.E_ACTIVE] != 0.0 and env_p[T.E_VISIBLE] != 0.0
    # A box-projected map's box and centre for the batch (empty: the map is at infinity).
    n_box = BOX_SIZE if env_p[T.E_BOX] != 0.0 else 0
    env_box = env_p[T.E_BOX_MIN:T.E_BOX_MIN + n_box]
    want_shadow = (flags & (T.AOV_SHADOW | T.AOV_SHADOW_TEST)) != 0
    want_test = (flags & T.AOV_SHADOW_TEST) != 0
    n_lights = lights.shape[0]
    height, width, n_samples = ids.shape
    inv_s = np.float32(1.0 / n_samples)
    want_depth = (flags & T.AOV_DEPTH) != 0
    want_normal = (flags & T.AOV_NORMAL) != 0
    want_uv = (flags & T.AOV_UV) != 0
    want_albedo = (flags & T.AOV_ALBEDO) != 0
    want_uv1 = (flags & T.AOV_UV1) != 0
    want_mip = (flags & T.AOV_MIP) != 0
    want_rate = (flags & T.AOV_SHADING_RATE) != 0
    mode = int(params[T.P_SHADING])
    per_sample = mode != T.SHADE_PIXEL
    refine_only = mode == T.SHADE_REFINE
    cone_scale = params[T.P_FOOTPRINT]
    bg_r = params[T.P_BACKGROUND]
    bg_g = params[T.P_BACKGROUND + 1]
    bg_b = params[T.P_BACKGROUND + 2]
    # Rows go to threads in blocks of ROW_BLOCK, block b to worker b % step: the frame is
    # often sky above floor, and contiguous halves left one thread idle while the other shaded
    # the floor (example scene: 1.2x on two threads). Rows are independent, so the image does
    # not depend on the split.
    n_blocks = (height + ROW_BLOCK - 1) // ROW_BLOCK
    # One function for the whole share: a separate per-row function was inlined back into
    # its caller by LLVM and optimised twice (4.5 s more of each variant's compile).
    for block in range(first, n_blocks, step):
        for y in range(block * ROW_BLOCK, min(height, (block + 1) * ROW_BLOCK)):
            # Per-row scratch for the shadow and extra AOVs.
            acc = scratch.accumulators[y]
            n_acc = max(n_lights, 1)
            shadow_acc = acc[0:n_acc]
            test_acc = acc[n_acc:n_acc + 3]
            extra_acc = acc[n_acc + 3:n_acc + 15]
            stack = scratch.stacks[y]
            rec = scratch.records[thread]
            rec_x = scratch.record_x[thread]
            # Mirror records: columns 0 .. n_rec - 1. np.int64, not 0: a literal 0 made numba
            # compile _fragment twice, for Literal[int](0) and int64 (2.6 s of a cold compile).
            n_rec = np.int64(0)
            bg0 = width * n_samples
            n_bg = np.int64(0)  # background (direction) records: columns bg0 .. bg0 + n_bg - 1
            row_shadow = (shadow.maps, shadow.table, shadow.bvh_nodes, shadow.bvh_links,
                          shadow.bvh_tris, stack, shadow.ray_eps)
            # The last triangle's setup: fragments come in runs of one triangle along a row.
            setup = scratch.triangle[thread]
            setup_tri = -1
            for x in range(width):
                if refine_only and scratch.refine[y, x] == 0:
                    continue  # shaded per pixel already (the adaptive first pass)
                if want_shadow:
                    shadow_acc[:] = 0.0
                    test_acc[:] = 0.0
                if extra:
                    extra_acc[:] = 0.0
                r = np.float32(0.0)
                g = np.float32(0.0)
                b = np.float32(0.0)
                cov = np.float32(0.0)
                depth = np.float32(np.inf)
                anx = np.float32(0.0)
                any_ = np.float32(0.0)
                anz = np.float32(0.0)
                au = np.float32(0.0)
                av = np.float32(0.0)
                aar = np.float32(0.0)
                aag = np.float32(0.0)
                aab = np.float32(0.0)
                au1 = np.float32(0.0)
                av1 = np.float32(0.0)
                amip = np.float32(0.0)
                n_frag = 0
                for s in range(n_samples):
                    tri = ids[y, x, s]
                    if tri < 0:
                        continue
                    count = 1
                    cx = offsets[s, 0]
                    cy = offsets[s, 1]
                    if not per_sample:
                        first = True
                        for q in range(s):
                            if ids[y, x, q] == tri:
                                first = False
                                break
                        if not first:
                            continue
                        for q in range(s + 1, n_samples):
                            if ids[y, x, q] == tri:
                                count += 1
                                cx += offsets[q, 0]
                                cy += offsets[q, 1]
                        # Shade where the triangle's samples are: the pixel centre when it
                        # covers them all, else their centroid (inside the triangle: a convex
                        # combination of points in it). So the sample pattern does not shift
                        # texture lookups in the interior.
                        if count == n_samples:
                            cx = 0.5
                            cy = 0.5
                        else:
                            cx /= count
                            cy /= count
                    w = np.float32(count) * inv_s
                    if tri != setup_tri:
                        setup_tri = tri
                        _triangle_setup(rays, geom.positions, geom.indices, tri, setup)
                    f = _fragment(rays, x + cx, y + cy, tri, setup, geom, mats, lights, tex, params,
                                  row_shadow, want_shadow, flags, shadow_acc, test_acc, w,
                                  extra, extra_acc, env, rec, n_rec, f_maps, f_lmaps, f_pcss, f_vsm,
                                  f_rt, f_alb, f_slot, f_layers, f_nmap, f_bump, f_disp, f_env,
                                  f_refl)
                    if f[3] < np.float32(0.0):
                        continue  # edge-on or degenerate: the samples see past it
                    n_frag += 1
                    if f[15] > np.float32(0.0):
                        # _fragment wrote the mirror record's fields at column n_rec.
                        rec[BR_WEIGHT, n_rec] = w * f[15]
                        rec_x[n_rec] = x
                        n_rec += 1
                    r += w * f[0]
                    g += w * f[1]
                    b += w * f[2]
                    cov += w
                    depth = min(depth, f[3])
                    anx += w * f[4]
                    any_ += w * f[5]
                    anz += w * f[6]
                    au += w * f[7]
                    av += w * f[8]
                    aar += w * f[9]
                    aag += w * f[10]
                    aab += w * f[11]
                    au1 += w * f[12]
                    av1 += w * f[13]
                    amip += w * f[14]
                rest = np.float32(1.0) - cov
                if f_bg is not None and env_bg and rest > np.float32(0.0):
                    # The environment seen through the pixel centre, filtered over the pixel.
                    ox_, oy_, oz_, ddx_, ddy_, ddz_ = _ray(rays, x + 0.5, y + 0.5)
                    dl = math.sqrt(ddx_ * ddx_ + ddy_ * ddy_ + ddz_ * ddz_)
                    cone = math.sqrt(rays[4, 0] ** 2 + rays[4, 1] ** 2 + rays[4, 2] ** 2) / dl
                    # Deferred like the reflections: the batch adds rest times it.
                    col = bg0 + n_bg
                    rec[BR_X, col] = ddx_
                    rec[BR_Y, col] = ddy_
                    rec[BR_Z, col] = ddz_
                    rec[BR_CONE, col] = cone
                    rec[BR_WEIGHT, col] = rest
                    rec_x[col] = x
                    n_bg += 1
                    beauty[y, x, 0] = r
                    beauty[y, x, 1] = g
                    beauty[y, x, 2] = b
                else:
                    beauty[y, x, 0] = r + rest * bg_r
                    beauty[y, x, 1] = g + rest * bg_g
                    beauty[y, x, 2] = b + rest * bg_b
                alpha[y, x] = cov
                if want_depth:
                    aov_depth[y, x] = depth if cov > np.float32(0.0) else np.float32(0.0)
                if want_normal:
                    aov_normal[y, x, 0] = anx
                    aov_normal[y, x, 1] = any_
                    aov_normal[y, x, 2] = anz
                if want_uv:
                    aov_uv[y, x, 0] = au
                    aov_uv[y, x, 1] = av
                if want_albedo:
                    aov_albedo[y, x, 0] = aar
                    aov_albedo[y, x, 1] = aag
                    aov_albedo[y, x, 2] = aab
                if want_uv1:
                    aov_uv1[y, x, 0] = au1
                    aov_uv1[y, x, 1] = av1
                if want_mip:
                    aov_mip[y, x] = amip
                if want_rate:
                    aov_rate[y, x] = np.float32(n_frag)
                if want_shadow and aov_shadow.shape[0] > 0:
                    for i in range(n_lights):
                        aov_shadow[y, x, i] = shadow_acc[i]
                if want_test:
                    for c in range(3):
                        aov_test[y, x, c] = test_acc[c]
                if extra:
                    if aov_ngeom.shape[0] > 0:
                        for c in range(3):
                            aov_ngeom[y, x, c] = extra_acc[c]
                    if aov_tangent.shape[0] > 0:
                        for c in range(3):
                            aov_tangent[y, x, c] = extra_acc[3 + c]
                    if aov_height.shape[0] > 0:
                        aov_height[y, x] = extra_acc[6]
                    if aov_refl.shape[0] > 0:
                        for c in range(3):
                            aov_refl[y, x, c] = extra_acc[8 + c]
                    if aov_npert.shape[0] > 0:
                        aov_npert[y, x, 0] = anx
                        aov_npert[y, x, 1] = any_
                        aov_npert[y, x, 2] = anz
            # The row's mirror reflections, then its background, each looked up together.
            if f_refl is not None or f_bg is not None:
                _row_batches(env_data, env_info, env_box, rec, rec_x, n_rec, bg0, n_bg, rays,
                             scratch.batch_work[thread], scratch.batch_rgb[thread], beauty, y,
                             cone_scale)


def required_switches(mats, shadow_table, env_params, flags) -> set[str]:
    """The ShadeVariant switches the kernel's own input tables need, read from the tables
    (not from the scene or the plan): a second derivation that :func:`shade_image` checks
    the variant against, so a feature the plan missed fails loudly instead of being pruned."""
    mat_f, mat_i = mats.mat_f, mats.mat_i
    # Only active lights' techniques: a light whose pass was skipped (nothing visible, a cone
    # that misses) keeps its technique code but no map, and its lookups never run.
    tech = np.where(shadow_table[:, SH.SH_ACTIVE] != 0.0, shadow_table[:, SH.SH_TECH], -1.0)
    maps = (tech >= SH.TECH_HARD) & (tech <= SH.TECH_VSM)
    env_on = env_params[T.E_ACTIVE] != 0.0
    need = {
        "shadow_maps": bool(maps.any()),
        "local_maps": bool((maps & (shadow_table[:, SH.SH_ORTHO] == 0.0)).any()),
        "pcss": bool((tech == SH.TECH_PCSS).any()),
        "vsm": bool((tech == SH.TECH_VSM).any()),
        "raytraced": bool((tech == SH.TECH_RAYTRACED).any()),
        "albedo_texture": bool((mat_i[:, T.MATI_ALBEDO] >= 0).any()),
        "slot_textures": bool((mat_i[:, T.MATI_SPECULAR] >= 0).any()
                              or (mat_i[:, T.MATI_EMISSION] >= 0).any()),
        "layers": bool((mat_i[:, T.MATI_LAYER_COUNT] > 0).any()),
        "normal_map": bool((mat_i[:, T.MATI_NORMAL_MAP] >= 0).any()),
        "bump": bool((mat_i[:, T.MATI_BUMP] >= 0).any()),
        "displacement": bool((mat_i[:, T.MATI_DISPLACEMENT] >= 0).any())
        and (flags & T.AOV_HEIGHT) != 0,
        "environment": env_on,
        "env_background": env_on and env_params[T.E_VISIBLE] != 0.0,
        "reflection": env_on and bool((mat_f[:, T.MAT_REFLECT] > 0.0).any()),
    }
    return {name for name, on in need.items() if on}


def check_variant(variant, mats, shadow_table, env_params, flags) -> None:
    """RenderError if ``variant`` lacks a switch the input tables need (required_switches):
    the plan's feature set and the tables are derived separately, and a variant that pruned
    a used effect would silently drop it from the image."""
    missing = required_switches(mats, shadow_table, env_params, flags) - set(variant.switches())
    if missing:
        from texrender.errors import RenderError

        raise RenderError(f"internal error: the shading variant {variant.label()} lacks "
                          f"{', '.join(sorted(missing))}, which the scene's tables use")


def shade_image(ids, offsets, rays, geom, mats, lights, tex, params, shadow, env, flags, out,
                scratch, variant) -> None:
    """Shade the whole image with numba.get_num_threads() workers, as set by the pipeline's
    set_threads (see :func:`shade_rows`).

    Python threads, not a numba ``prange``: shade_rows releases the GIL (nogil), so the
    workers run in parallel, and the kernel is a plain serial function. A prange kernel
    taking these nested tuples of arrays spent 6-8 s of a cold compile in numba's parfor
    passes and gufunc wrapper (bench/bench_compile.py); the split is the same static
    round-robin of row blocks either way.
    """
    n_blocks = (ids.shape[0] + ROW_BLOCK - 1) // ROW_BLOCK
    run_shares(shade_rows, n_blocks, ids, offsets, rays, geom, mats, lights, tex, params,
               shadow, env, flags, out, scratch, *variant_args(variant))


@device_kernel
def _row_batches(env_data, env_info, env_box, rec, rec_x, n_rec, bg0, n_bg, rays, work, rgb,
                 beauty, y, cone_scale):
    """Look up a row's deferred environment records, mirrors then background, and add each
    weighted colour to its pixel (see shade_rows). A function of its own so that a variant
    without reflections and background compiles none of it; no reference counting (jit.
    device_kernel): it borrows the kernel's arrays."""
    for mirror in (True, False):
        lo = 0 if mirror else bg0
        n_batch = n_rec if mirror else n_bg
        if n_batch > 0:
            env_lookup_batch(env_data, env_info, env_box, rec, lo, n_batch, mirror,
                             rays, work, rgb, cone_scale)
            for k in range(n_batch):
                xk = rec_x[lo + k]
                wk = rec[BR_WEIGHT, lo + k]
                beauty[y, xk, 0] += wk * rgb[k, 0]
                beauty[y, xk, 1] += wk * rgb[k, 1]
                beauty[y, xk, 2] += wk * rgb[k, 2]
