"""Per-tile depth bounds of an orthographic shadow map: an exact early-out for PCF.

Almost every PCF window is wholly lit or wholly shadowed (97.9 % and 1.8 % of the example
scene's receivers at 2048^2), yet each one pays for N x N compares. Over each TILE x TILE block
of a map, grown on every side by the filter's reach (``apron`` texels), this pass records a
plane P through the stored depth at the block's centre (central differences) and the range
[rmin, rmax] of (stored - P) over the grown block. An orthographic map's receiver-plane
prediction is linear in the texel indices too, so over a whole PCF window the least and
greatest (stored - predicted) are bounded by a handful of operations
(shadow_lookup._proven). Where the bound decides every tap the same way, the lookup returns
1 or 0 without a tap: the value the taps would give, bit for bit. Windows over a depth edge
(a wide residual range) take the taps as before.

Each block's floats (TILE_FLOATS: A, Gx, Gy, rmin, rmax, float32) follow the light's map in
the flat map buffer; the plane is P(x, y) = A + Gx (x - cx) + Gy (y - cy) with (cx, cy) =
tile_centre(), in texel indices. "No caster" texels (``empty``) pass every lit test: they are
left out of rmin, and make rmax huge (never proven shadowed).
"""

from __future__ import annotations

import numpy as np

from texrender.jit import kernel, run_shares

TILE = 16          # texels per block side (2^TILE_SHIFT). On the example's 2048^2 map, 2
                   # threads: 8 -> 5.1 ms for the bounds, 16 -> 3.2 ms, 32 -> 2.5 ms; lookups
                   # with 8 or 16 cost the same, with 32 ~10 % more (more windows undecided)
TILE_SHIFT = 4     # log2(TILE)
TILE_FLOATS = 5    # A, Gx, Gy, rmin, rmax
UNBOUNDED = np.float32(3.0e38)  # a residual range that proves nothing (finite, like EMPTY_DEPTH)
_EMPTY_SEEN = 1e37  # a residual this large is an empty texel's: real depths are world units
_WIDEN = 1e-6      # rmin / rmax are widened by this relative amount before float32 storage
                   # (float32 rounds by at most 6e-8 relative), so the stored range still holds


@kernel
def tile_count(res):
    """Blocks per map side (the layout of the bounds: tile_bounds, the lookups, the budget)."""
    return (res + TILE - 1) >> TILE_SHIFT


@kernel
def tile_centre(b, res):
    """The texel index of block ``b``'s plane centre on one axis (central differences need a
    neighbour on each side, hence the clamp to [1, res - 2])."""
    return min(max(b * TILE + TILE // 2, 1), res - 2)


def tile_bounds(depth, apron, empty, out) -> None:
    """Fill ``out`` (float32, tile_count(res)^2 * TILE_FLOATS) from the (res, res) ``depth``.

    Each row of blocks is one work item writing only its own floats: the result does not
    depend on the thread count (jit.run_shares splits the rows over the threads)."""
    run_shares(_tile_bounds_rows, tile_count(depth.shape[0]), depth, apron, empty, out)


@kernel
def _tile_bounds_rows(first, step, thread, depth, apron, empty, out):
    """tile_bounds for block rows first, first + step, ..."""
    res = depth.shape[0]
    nt = tile_count(res)
    for by in range(first, nt, step):
        cy = tile_centre(by, res)
        y0 = max(by * TILE - apron, 0)
        y1 = min(by * TILE + TILE + apron, res)
        for bx in range(nt):
            k = (by * nt + bx) * TILE_FLOATS
            cx = tile_centre(bx, res)
            z = depth[cy, cx]
            zl = depth[cy, cx - 1]
            zr = depth[cy, cx + 1]
            zu = depth[cy - 1, cx]
            zd = depth[cy + 1, cx]
            if max(max(z, zl), max(max(zr, zu), zd)) >= empty:
                out[k] = 0.0
                out[k + 1] = 0.0
                out[k + 2] = 0.0
                out[k + 3] = -UNBOUNDED
                out[k + 4] = UNBOUNDED
                continue
            # The plane as stored (float32), so the residuals below are of the stored plane.
            a32 = np.float32(z)
            gx32 = np.float32(0.5 * (np.float64(zr) - np.float64(zl)))
            gy32 = np.float32(0.5 * (np.float64(zd) - np.float64(zu)))
            a = np.float64(a32)
            gx = np.float64(gx32)
            gy = np.float64(gy32)
            x0 = max(bx * TILE - apron, 0)
            x1 = min(bx * TILE + TILE + apron, res)
            # An empty texel's residual is ~3e38: it never lowers lo (the centre's residual
            # is ~0) and pushes hi past _EMPTY_SEEN, which marks the block unbounded above.
            lo = np.inf
            hi = -np.inf
            for y in range(y0, y1):
                row = depth[y]
                p0 = a + gy * (y - cy) - gx * cx
                for x in range(x0, x1):
                    r = np.float64(row[x]) - (p0 + gx * x)
                    lo = r if r < lo else lo
                    hi = r if r > hi else hi
            out[k] = a32
            out[k + 1] = gx32
            out[k + 2] = gy32
            out[k + 3] = np.float32(lo - abs(lo) * _WIDEN - 1e-30)
            out[k + 4] = UNBOUNDED if hi > _EMPTY_SEEN else np.float32(
                hi + abs(hi) * _WIDEN + 1e-30)
