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
