"""The camera's visible surface as world points, and their bounds in a light's view.

Shadow cameras are fitted to what the camera sees (texrender/shading/shadows.py). These two
kernels replace NumPy code that built several full-frame float64 temporaries (a 1280x720
frame: ~130 ms for the points and ~40 ms per bounds, mostly fresh-page faults) with one pass
each. Each point and each min/max is computed independently of the thread split, so the result
is the same for any thread count.
"""

from __future__ import annotations

import numpy as np

from texrender.jit import kernel, parallel_kernel, prange


@parallel_kernel
def _count_rows(depth, counts):
    """counts[y] = pixels of row y whose nearest sample hit something."""
    height, width, n_samples = depth.shape
    for y in prange(height):
        c = 0
        for x in range(width):
            z = np.float32(0.0)
            for s in range(n_samples):
                z = max(z, depth[y, x, s])
            if z > np.float32(0.0):
                c += 1
        counts[y] = c


@parallel_kernel
def _unproject_rows(depth, world_from_clip, starts, out):
    """World position of the nearest sample of every covered pixel, row-major (as nonzero)."""
    height, width, n_samples = depth.shape
    m = world_from_clip
    for y in prange(height):
        k = starts[y]
        ny = 1.0 - (y + 0.5) / height * 2.0
        for x in range(width):
            z = np.float32(0.0)
            for s in range(n_samples):
                z = max(z, depth[y, x, s])
            if z > np.float32(0.0):
                nx = (x + 0.5) / width * 2.0 - 1.0
                zz = np.float64(z)
                wx = m[0, 0] * nx + m[0, 1] * ny + m[0, 2] * zz + m[0, 3]
                wy = m[1, 0] * nx + m[1, 1] * ny + m[1, 2] * zz + m[1, 3]
                wz = m[2, 0] * nx + m[2, 1] * ny + m[2, 2] * zz + m[2, 3]
                ww = m[3, 0] * nx + m[3, 1] * ny + m[3, 2] * zz + m[3, 3]
                out[k, 0] = wx / ww
                out[k, 1] = wy / ww
                out[k, 2] = wz / ww
                k += 1


def visible_points(depth: np.ndarray, clip_from_world: np.ndarray) -> np.ndarray:
    """World positions (N, 3) float64 of the nearest surface in every covered pixel of a
    visibility buffer's reversed-NDC ``depth`` (H, W, S); row-major pixel order."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    height = depth.shape[0]
    counts = np.empty(height, dtype=np.int64)
    _count_rows(depth, counts)
    starts = np.zeros(height + 1, dtype=np.int64)
    np.cumsum(counts, out=starts[1:])
    out = np.empty((int(starts[-1]), 3), dtype=np.float64)
    if out.shape[0]:
        inv = np.ascontiguousarray(np.linalg.inv(clip_from_world), dtype=np.float64)
        _unproject_rows(depth, inv, starts, out)
    return out


_CHUNK = 1 << 15  # points per bounds chunk


@kernel
def _chunk_bounds(points, m, lo, hi, out_lo, out_hi, c):
    for a in range(3):
        out_lo[c, a] = np.inf
        out_hi[c, a] = -np.inf
    for k in range(lo, hi):
        px = points[k, 0]
        py = points[k, 1]
        pz = points[k, 2]
        for a in range(3):
            q = m[a, 0] * px + m[a, 1] * py + m[a, 2] * pz + m[a, 3]
            out_lo[c, a] = min(out_lo[c, a], q)
            out_hi[c, a] = max(out_hi[c, a], q)


@parallel_kernel
def _bounds_chunks(points, m, out_lo, out_hi):
    n = points.shape[0]
    for c in prange(out_lo.shape[0]):
        _chunk_bounds(points, m, c * _CHUNK, min((c + 1) * _CHUNK, n), out_lo, out_hi, c)


def bounds_in(view: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) over ``points`` (N >= 1, 3) of their coordinates in ``view`` (4x4 affine)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    chunks = -(-points.shape[0] // _CHUNK)
    lo = np.empty((chunks, 3), dtype=np.float64)
    hi = np.empty((chunks, 3), dtype=np.float64)
    _bounds_chunks(points, np.ascontiguousarray(view, dtype=np.float64), lo, hi)
    return lo.min(axis=0), hi.max(axis=0)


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


@parallel_kernel
def _casters_max_z(positions, indices, m, x0, x1, y0, y1, out):
    n_tris = indices.shape[0]
    chunks = out.shape[0]
    for c in prange(chunks):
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
    _casters_max_z(np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3), indices,
                   np.ascontiguousarray(view, dtype=np.float64), float(x0), float(x1),
                   float(y0), float(y1), out)
    return float(out.max())
