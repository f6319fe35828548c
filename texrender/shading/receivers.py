"""What the camera sees, as bounds in the views that shadow cameras are fitted in.

Shadow cameras are fitted to what the camera sees (texrender/shading/shadows.py), and all the
fit needs of it is bounds: the visible surface's box in each directional light's basis and in
world space (spot cones). visible_bounds computes them straight from the camera pass's depth,
one pass, without the full-frame point array the fit used before (a 1280x720 frame: 14 MB
written, then read again per view). Each row's bounds are computed independently of the
thread split and combined in row order, so the result is the same for any thread count.
"""

from __future__ import annotations

import numpy as np

from texrender.jit import kernel, run_shares


@kernel
def _bounds_rows(first, step, thread, depth, maps, lo, hi, counts):
    """Row y's covered pixels (nearest sample): their count, and per view k the bounds of
    their positions under maps[k] = view_k @ world_from_clip (projective; its w row is the
    same for every affine view). Accumulators stay in registers: one sweep of the row per
    view, the pixel re-read from cache. Rows first, first + step, ... (jit.run_shares)."""
    height, width, n_samples = depth.shape
    for y in range(first, height, step):
        ny = 1.0 - (y + 0.5) / height * 2.0
        zrow = depth[y]
        c = 0
        for k in range(maps.shape[0]):
            m = maps[k]
            # Row-constant parts of the four rows: a * nx + b * z + (c * ny + d).
            r0 = m[0, 1] * ny + m[0, 3]
            r1 = m[1, 1] * ny + m[1, 3]
            r2 = m[2, 1] * ny + m[2, 3]
            r3 = m[3, 1] * ny + m[3, 3]
            lx = ly = lz = np.inf
            hx = hy = hz = -np.inf
            c = 0
            for x in range(width):
                z = np.float32(0.0)
                for s in range(n_samples):
                    z = max(z, zrow[x, s])
                if z > np.float32(0.0):
                    c += 1
                    nx = (x + 0.5) / width * 2.0 - 1.0
                    zz = np.float64(z)
                    iw = 1.0 / (m[3, 0] * nx + m[3, 2] * zz + r3)
                    qx = (m[0, 0] * nx + m[0, 2] * zz + r0) * iw
                    qy = (m[1, 0] * nx + m[1, 2] * zz + r1) * iw
                    qz = (m[2, 0] * nx + m[2, 2] * zz + r2) * iw
                    lx = qx if qx < lx else lx
                    ly = qy if qy < ly else ly
                    lz = qz if qz < lz else lz
                    hx = qx if qx > hx else hx
                    hy = qy if qy > hy else hy
                    hz = qz if qz > hz else hz
            lo[y, k, 0] = lx
            lo[y, k, 1] = ly
            lo[y, k, 2] = lz
            hi[y, k, 0] = hx
            hi[y, k, 1] = hy
            hi[y, k, 2] = hz
        counts[y] = c


def visible_bounds(depth: np.ndarray, clip_from_world: np.ndarray, views: np.ndarray):
    """(count, lo, hi) of the camera pass's visible surface: ``count`` pixels whose nearest
    sample of the reversed-NDC ``depth`` (H, W, S) hit something, and ``lo``/``hi`` (K, 3)
    float64, the bounds of those pixels' world positions (the pixel centre unprojected at
    that depth) in each affine ``views[k]`` (K, 4, 4). With no covered pixel, lo = +inf and
    hi = -inf."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    views = np.ascontiguousarray(views, dtype=np.float64).reshape(-1, 4, 4)
    k = views.shape[0]
    height = depth.shape[0]
    if height == 0 or depth.size == 0:
        return 0, np.full((k, 3), np.inf), np.full((k, 3), -np.inf)
    maps = np.ascontiguousarray(views @ np.linalg.inv(clip_from_world), dtype=np.float64)
    lo = np.empty((height, k, 3), dtype=np.float64)
    hi = np.empty_like(lo)
    counts = np.empty(height, dtype=np.int64)
    run_shares(_bounds_rows, height, depth, maps, lo, hi, counts)
    return int(counts.sum()), lo.min(axis=0), hi.max(axis=0)


_CHUNK = 1 << 12  # triangles per work item of _casters_max_z (10k triangles: both threads)


@kernel
def _window_max_z(pts, n, buf, x0, x1, y0, y1):
    """Largest z of the polygon pts[:n] (rows x, y, z) clipped to x0 <= x <= x1, y0 <= y <= y1
    (Sutherland-Hodgman, ping-ponging between pts and buf); -inf when nothing is left."""
    src = pts
    dst = buf
    for plane in range(4):
        m = 0
        for i in range(n):
            j = (i + 1) % n
            if plane == 0:
                da = src[i, 0] - x0
                db = src[j, 0] - x0
            elif plane == 1:
                da = x1 - src[i, 0]
                db = x1 - src[j, 0]
            elif plane == 2:
                da = src[i, 1] - y0
                db = src[j, 1] - y0
            else:
                da = y1 - src[i, 1]
                db = y1 - src[j, 1]
            if da >= 0.0:
                for a in range(3):
                    dst[m, a] = src[i, a]
                m += 1
            if (da >= 0.0) != (db >= 0.0):
                t = da / (da - db)
                for a in range(3):
                    dst[m, a] = src[i, a] + t * (src[j, a] - src[i, a])
                m += 1
        n = m
        src, dst = dst, src
        if n == 0:
            return -np.inf
    z = -np.inf
    for i in range(n):
        z = max(z, src[i, 2])
    return z


@kernel
def _casters_max_z(first, step, thread, positions, indices, m, x0, x1, y0, y1, out):
    """out[c]: the largest z of chunk c's triangles over the window (chunks first, first +
    step, ...: jit.run_shares)."""
    n_tris = indices.shape[0]
    chunks = out.shape[0]
    for c in range(first, chunks, step):
        pts = np.empty((8, 3), dtype=np.float64)  # a triangle clipped by 4 planes: <= 7
        buf = np.empty((8, 3), dtype=np.float64)
        best = -np.inf
        for t in range(c * _CHUNK, min((c + 1) * _CHUNK, n_tris)):
            for k in range(3):
                v = indices[t, k]
                px = np.float64(positions[v, 0])
                py = np.float64(positions[v, 1])
                pz = np.float64(positions[v, 2])
                for a in range(3):
                    pts[k, a] = m[a, 0] * px + m[a, 1] * py + m[a, 2] * pz + m[a, 3]
            best = max(best, _window_max_z(pts, 3, buf, x0, x1, y0, y1))
        out[c] = best


def casters_max_z(positions, indices, view, x0, x1, y0, y1) -> float:
    """The largest view-space z of the triangles over the window [x0, x1] x [y0, y1] of
    ``view`` (a light's camera looks down -z: the caster nearest the light); -inf if none."""
    indices = np.ascontiguousarray(indices, dtype=np.int64).reshape(-1, 3)
    if indices.shape[0] == 0:
        return -np.inf
    out = np.empty(-(-indices.shape[0] // _CHUNK), dtype=np.float64)
    run_shares(_casters_max_z, out.shape[0],
               np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3), indices,
               np.ascontiguousarray(view, dtype=np.float64), float(x0), float(x1), float(y0),
               float(y1), out)
    return float(out.max())
