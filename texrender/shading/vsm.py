"""Variance shadow maps: the two blurred depth moments, built from a face's linear depth.

The NumPy version built each face through about ten full-map temporaries (float64 moments,
padded copies, cumulative sums, fancy-index copies): 444 ms for one 2048^2 map, 3.4 s for a
cube. These kernels take two passes over the map: a horizontal box sum per row, then a
vertical one per strip of columns, each a sliding window with clamped (edge-repeated)
borders, accumulated in float64. Rows and strips own their output, so the result does not
depend on the thread count.
"""

from __future__ import annotations

import numpy as np

from texrender.jit import parallel_kernel, prange

_STRIP = 64  # columns per work item of the vertical pass


@parallel_kernel
def depth_range(depth, empty, lo, hi):
    """lo[y], hi[y]: the smallest and largest depth below ``empty`` in row y (+inf / -inf
    for a row with none)."""
    for y in prange(depth.shape[0]):
        row = depth[y]
        a = np.inf
        b = -np.inf
        for x in range(row.shape[0]):
            d = np.float64(row[x])
            if d < empty:
                a = d if d < a else a
                b = d if d > b else b
        lo[y] = a
        hi[y] = b


@parallel_kernel
def _rows(depth, lo, hi, rng, r, tmp):
    """tmp[y, x] = the mean of the moments (dn, dn^2), dn = (min(d, hi) - lo) / rng, over
    the texels x - r .. x + r of row y (clamped to the row)."""
    res = depth.shape[1]
    last = res - 1
    inv = 1.0 / (2 * r + 1)
    for y in prange(depth.shape[0]):
        row = depth[y]
        s1 = 0.0
        s2 = 0.0
        for k in range(-r, r + 1):
            j = min(max(k, 0), last)
            dn = (min(np.float64(row[j]), hi) - lo) / rng
            s1 += dn
            s2 += dn * dn
        for x in range(res):
            tmp[y, x, 0] = s1 * inv
            tmp[y, x, 1] = s2 * inv
            a = (min(np.float64(row[min(x + r + 1, last)]), hi) - lo) / rng
            b = (min(np.float64(row[max(x - r, 0)]), hi) - lo) / rng
            s1 += a - b
            s2 += a * a - b * b


@parallel_kernel
def _columns(tmp, r, out):
    """out[y, x] = the mean of tmp over the rows y - r .. y + r (clamped), float32."""
    res_y = tmp.shape[0]
    res_x = tmp.shape[1]
    last = res_y - 1
    inv = 1.0 / (2 * r + 1)
    strips = (res_x + _STRIP - 1) // _STRIP
    for strip in prange(strips):
        x0 = strip * _STRIP
        x1 = min(x0 + _STRIP, res_x)
        acc = np.zeros((x1 - x0, 2), dtype=np.float64)
        for k in range(-r, r + 1):
            j = min(max(k, 0), last)
            for x in range(x0, x1):
                acc[x - x0, 0] += tmp[j, x, 0]
                acc[x - x0, 1] += tmp[j, x, 1]
        for y in range(res_y):
            add = min(y + r + 1, last)
            sub = max(y - r, 0)
            for x in range(x0, x1):
                out[y, x, 0] = np.float32(acc[x - x0, 0] * inv)
                out[y, x, 1] = np.float32(acc[x - x0, 1] * inv)
                acc[x - x0, 0] += tmp[add, x, 0] - tmp[sub, x, 0]
                acc[x - x0, 1] += tmp[add, x, 1] - tmp[sub, x, 1]


def moments(depth: np.ndarray, lo: float, hi: float, rng: float, width: int,
            out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """Write the box-filtered moments of ``depth`` (res, res) float32 into ``out`` (res, res,
    2) float32: (dn, dn^2) with dn = (min(d, hi) - lo) / rng, averaged over a ``width`` x
    ``width`` box (odd width; edges clamped). ``tmp`` (res, res, 2) float64 is scratch."""
    r = max(int(width), 1) // 2
    _rows(depth, float(lo), float(hi), float(rng), r, tmp)
    _columns(tmp, r, out)
    return out
