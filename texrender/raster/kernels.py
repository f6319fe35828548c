"""Raster kernels: vertex transform, triangle set-up and clipping, tile binning, rasterization.

One raster routine serves every view: the camera pass (many samples per pixel, triangle ids
kept for shading) and a light's depth pass (one sample, depth only). The visibility buffer holds
per sample the triangle id and the NDC depth; shading recomputes everything else from the id.

Fixed point: screen positions are snapped to 1/256 pixel and edge functions are exact int64, so
the top-left fill rule partitions shared edges exactly (no overlaps, no cracks). Depth is
reversed (1 at near, 0 at far) and stored as float32, which keeps precision roughly uniform in
log(depth); the buffer is cleared to 0 and a sample is kept when it is strictly nearer, so ties
go to the first triangle in submission order and results do not depend on thread count. A
sample's depth is the triangle's float64 depth plane evaluated from vertex 0 at the sample's
exact offset, so it does not depend on which raster path, tile or thread drew it.

Dense meshes are mostly triangles of about a pixel, so per-triangle set-up is what costs:
bin_count_kernel gathers each block of triangles and sets it up in one branch-free vector loop
(status, tile, and for a box of at most 2 x 2 pixels an exact test of its samples: such
triangles that cover no sample are never binned); raster_kernel gathers each block of a tile's
list and, at one sample, sets up boxes of at most 4 x 2 pixels in vector loops and draws them
one covered pixel at a time. Larger triangles take the general path: rows of a few pixels step
the edge functions, longer rows solve them for the pixel span, and at 4 samples a row is walked
pixel by pixel over all four samples (contiguous, so the loop vectorises). Loops index slices
from 0 and vertices by unsigned indices, which keeps negative-index wraparound code out of them
(NUMBA.md, item 5); numba's builtin min/max are replaced by selects (they compile to calls).

Everything called from a kernel lives in this file (numba caches per file, see texrender/jit.py).
"""

from __future__ import annotations

import math

import numpy as np

from texrender.jit import exact_kernel, inline_kernel, kernel

SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS  # fixed-point steps per pixel
TILE_BITS = 6
TILE = 1 << TILE_BITS  # tile edge in pixels: 64x64 px x 4 samples x 8 B = 128 KiB
VERTEX_BLOCK = 8192  # vertices per parallel work item of vertex_kernel

# Outcode bits of a clip-space vertex against the view volume (homogeneous half-spaces).
_NEAR, _FAR, _RIGHT, _LEFT, _TOP, _BOTTOM = 1, 2, 4, 8, 16, 32


_GUARD = 64  # vertex outside the guard band: its triangle must be clipped
_BAD = 128   # non-finite vertex: its triangles are dropped
_VIEW_BITS = _NEAR | _FAR | _RIGHT | _LEFT | _TOP | _BOTTOM

# A screen vertex is an int32 row (x, y, outcode, 0) of vtx, x and y in fixed point, and its
# depth in the float32 array vz.
_X, _Y, _CODE = 0, 1, 2


@inline_kernel
def _min(a, b):
    """min of two numbers as a select: the builtin compiles to a call that blocks vectorising."""
    return a if a < b else b


@inline_kernel
def _max(a, b):
    return a if a > b else b


@inline_kernel
def _finite(v):
    """Not NaN or infinite. np.isfinite is not: with reassoc and nsz LLVM may fold it to True
    for a computed value (seen for a * b + c); an ordered compare cannot be folded."""
    return abs(v) < np.inf


@inline_kernel
def _outcode(x, y, z, w, guard):
    """Outcode bits of a clip-space vertex, computed without branches."""
    c = ((_NEAR if w - z < 0.0 else 0)  # nearer than the near plane, or behind the eye
         | (_FAR if z < 0.0 else 0)
         | (_RIGHT if x > w else 0) | (_LEFT if x < -w else 0)
         | (_TOP if y > w else 0) | (_BOTTOM if y < -w else 0))
    g = guard * w
    c |= _GUARD if (x > g) | (x < -g) | (y > g) | (y < -g) else 0
    finite = _finite(x) & _finite(y) & _finite(z) & _finite(w)
    return c if finite else _BAD


@inline_kernel
def _to_clip(positions, m, i):
    x = np.float64(positions[i, 0])
    y = np.float64(positions[i, 1])
    z = np.float64(positions[i, 2])
    return (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3],
            m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3],
            m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3],
            m[3, 0] * x + m[3, 1] * y + m[3, 2] * z + m[3, 3])


@inline_kernel
def _project(x, y, z, w, width, height):
    """Clip space -> fixed-point screen position and reversed NDC depth."""
    s = np.float64(SUBPIXEL)
    ix = np.int64(np.floor((x / w + 1.0) * (np.float64(width) * 0.5) * s + 0.5))
    iy = np.int64(np.floor((1.0 - y / w) * (np.float64(height) * 0.5) * s + 0.5))
    return ix, iy, np.float32(z / w)


@kernel
def vertex_kernel(first, step, thread, positions, m, width, height, guard, vtx, vz):
    """Per vertex: outcode, and for vertices inside the guard band the screen position and
    depth (else 0). Flat views and no branches: the loop vectorises. This call does blocks
    ``first, first + step, ...`` of VERTEX_BLOCK vertices (jit.run_shares)."""
    n = vz.shape[0]
    pos = positions.reshape(-1)
    out = vtx.reshape(-1)
    m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
    m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
    m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
    m30, m31, m32, m33 = m[3, 0], m[3, 1], m[3, 2], m[3, 3]
    for b in range(first, (n + VERTEX_BLOCK - 1) // VERTEX_BLOCK, step):
        lo = b * VERTEX_BLOCK
        hi = _min(lo + VERTEX_BLOCK, n)
        p = pos[3 * lo:3 * hi]
        o = out[4 * lo:4 * hi]
        oz = vz[lo:hi]
        for i in range(hi - lo):
            px = np.float64(p[3 * i])
            py = np.float64(p[3 * i + 1])
            pz = np.float64(p[3 * i + 2])
            # _to_clip's expressions, with the matrix in registers.
            x = m00 * px + m01 * py + m02 * pz + m03
            y = m10 * px + m11 * py + m12 * pz + m13
            z = m20 * px + m21 * py + m22 * pz + m23
            w = m30 * px + m31 * py + m32 * pz + m33
            c = _outcode(x, y, z, w, guard)
            ok = (c & (_BAD | _NEAR | _GUARD)) == 0
            ix, iy, zz = _project(x if ok else 0.0, y if ok else 0.0, z if ok else 0.0,
                                  w if ok else 1.0, width, height)
            o[4 * i + _X] = ix if ok else 0
            o[4 * i + _Y] = iy if ok else 0
            o[4 * i + _CODE] = c
            o[4 * i + 3] = 0
            oz[i] = zz if ok else np.float32(0.0)


@inline_kernel
def _sample_span(lo, hi, off_min, off_max, limit):
    """Pixels p whose samples p * SUBPIXEL + [off_min, off_max] can fall in [lo, hi]."""
    p0 = (lo - off_max + SUBPIXEL - 1) >> SUBPIXEL_BITS  # arithmetic shift: floor division
    p1 = (hi - off_min) >> SUBPIXEL_BITS
    return _max(p0, 0), _min(p1, limit - 1)


@inline_kernel
def _box(x0, y0, x1, y1, x2, y2, width, height, sx_min, sx_max, sy_min, sy_max):
    """The pixels whose samples can lie in the triangle's bounding box, clipped to the screen
    (empty: px0 > px1 or py0 > py1); s*_min/max bound the sample offsets."""
    px0, px1 = _sample_span(_min(_min(x0, x1), x2), _max(_max(x0, x1), x2), sx_min, sx_max,
                            width)
    py0, py1 = _sample_span(_min(_min(y0, y1), y2), _max(_max(y0, y1), y2), sy_min, sy_max,
                            height)
    return px0, px1, py0, py1


@inline_kernel
def _bounds(x0, y0, x1, y1, x2, y2, width, height, span):
    """_box with the sample offsets' bounds from span = (x min, x max, y min, y max)."""
    return _box(x0, y0, x1, y1, x2, y2, width, height, span[0], span[1], span[2], span[3])


@inline_kernel
def _edge_biases(x0, y0, x1, y1, x2, y2):
    """Top-left rule (y down): an edge owns its samples if dy < 0 (left) or dy == 0 and dx > 0
    (top); other edges need E > 0, i.e. E - 1 >= 0 in exact integers."""
    dx0 = x2 - x1
    dy0 = y2 - y1
    dx1 = x0 - x2
    dy1 = y0 - y2
    dx2 = x1 - x0
    dy2 = y1 - y0
    b0 = 0 if (dy0 < 0 or (dy0 == 0 and dx0 > 0)) else -1
    b1 = 0 if (dy1 < 0 or (dy1 == 0 and dx1 > 0)) else -1
    b2 = 0 if (dy2 < 0 or (dy2 == 0 and dx2 > 0)) else -1
    return b0, b1, b2


# Binning status of a triangle (tri_tile[t]); values >= 0 are the one tile it overlaps.
_DROP = -1   # culled, degenerate, outside the view, or no sample inside its bounding box
_EMPTY = -2  # drawn, but the exact test at its few candidate samples found none covered
_MULTI = -3  # overlaps several tiles: the fill pass recomputes its tile range
_CLIP = -4   # crosses the near plane or the guard band: clip_kernel makes its pieces

BIN_BLOCK = 1024  # triangles gathered, then set up by one vector loop (scratch (7, BLOCK))
COUNT_EXTRA = 3  # columns of bin_count_kernel's counts after the tiles


@inline_kernel
def _gather_block(idx, vtx, sc):
    """Copy the screen vertices of triangles idx[:] into the rows of sc (x0 y0 x1 y1 x2 y2,
    then the OR of the outcodes | their AND << 8): the set-up loop then reads contiguous
    rows and vectorises. Out-of-range indices read vertex 0 and mark the triangle _BAD."""
    n_vtx = vtx.shape[0]
    zero = np.uint32(0)
    for q in range(idx.shape[0]):
        i0 = idx[q, 0]
        i1 = idx[q, 1]
        i2 = idx[q, 2]
        ok = (i0 < n_vtx) & (i1 < n_vtx) & (i2 < n_vtx)
        j0 = i0 if ok else zero
        j1 = i1 if ok else zero
        j2 = i2 if ok else zero
        c0 = vtx[j0, _CODE]
        c1 = vtx[j1, _CODE]
        c2 = vtx[j2, _CODE]
        sc[0, q] = vtx[j0, _X]
        sc[1, q] = vtx[j0, _Y]
        sc[2, q] = vtx[j1, _X]
        sc[3, q] = vtx[j1, _Y]
        sc[4, q] = vtx[j2, _X]
        sc[5, q] = vtx[j2, _Y]
        sc[6, q] = (c0 | c1 | c2 | (0 if ok else _BAD)) | ((c0 & c1 & c2) << 8)
    return idx.shape[0]


@inline_kernel
def _status_block(sc, cull, status, n, width, height, span, pattern, n_samples, tiny, tiles_x):
    """Binning status of n gathered triangles, without branches (in a dense mesh every test
    is unpredictable, and a branch-free loop vectorises).

    With `tiny`, a triangle whose sample bounding box is at most 2 x 2 pixels is tested
    exactly at those pixels' samples, so the many sub-pixel triangles of a dense mesh that
    cover no sample cost neither a tile-list entry nor a raster set-up. The corner test is
    computed for every triangle and decides only for small ones. Called with n_samples = 1
    (a constant) the sample loop disappears and the loop vectorises.
    """
    sx0 = sc[0]
    sy0 = sc[1]
    sx1 = sc[2]
    sy1 = sc[3]
    sx2 = sc[4]
    sy2 = sc[5]
    scode = sc[6]
    sx_min = span[0]
    sx_max = span[1]
    sy_min = span[2]
    sy_max = span[3]
    for q in range(n):
        x0 = np.int64(sx0[q])
        y0 = np.int64(sy0[q])
        x1 = np.int64(sx1[q])
        y1 = np.int64(sy1[q])
        x2 = np.int64(sx2[q])
        y2 = np.int64(sy2[q])
        codes = scode[q]
        bad = ((codes & _BAD) != 0) | (((codes >> 8) & _VIEW_BITS) != 0)
        clip = (codes & (_NEAR | _GUARD)) != 0
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        px0, px1, py0, py1 = _box(x0, y0, x1, y1, x2, y2, width, height, sx_min, sx_max, sy_min,
                                  sy_max)
        # Counter-clockwise in NDC (y up) is negative area in screen space (y down): front.
        drop = (area == 0) | ((cull[q] != 0) & (area > 0)) | (px0 > px1) | (py0 > py1)
        swap = area < 0
        xa = x2 if swap else x1
        ya = y2 if swap else y1
        xb = x1 if swap else x2
        yb = y1 if swap else y2
        # Edge functions at the samples of pixel (px0, py0), plus the steps to px1 and py1
        # (zero or one pixel, applied as masks). A sample is inside when e0 | e1 | e2 has no
        # sign bit; some corner sample is when the AND of the corners' ORs has none.
        b0, b1, b2 = _edge_biases(x0, y0, xa, ya, xb, yb)
        mx = -((px1 - px0) & 1)
        my = -((py1 - py0) & 1)
        hx0 = (-(yb - ya) << SUBPIXEL_BITS) & mx
        hx1 = (-(y0 - yb) << SUBPIXEL_BITS) & mx
        hx2 = (-(ya - y0) << SUBPIXEL_BITS) & mx
        hy0 = ((xb - xa) << SUBPIXEL_BITS) & my
        hy1 = ((x0 - xb) << SUBPIXEL_BITS) & my
        hy2 = ((xa - x0) << SUBPIXEL_BITS) & my
        acc = np.int64(-1)
        for s in range(n_samples):
            X = (px0 << SUBPIXEL_BITS) + pattern[s, 0]
            Y = (py0 << SUBPIXEL_BITS) + pattern[s, 1]
            e0 = (xb - xa) * (Y - ya) - (yb - ya) * (X - xa) + b0
            e1 = (x0 - xb) * (Y - yb) - (y0 - yb) * (X - xb) + b1
            e2 = (xa - x0) * (Y - y0) - (ya - y0) * (X - x0) + b2
            acc &= ((e0 | e1 | e2) & ((e0 + hx0) | (e1 + hx1) | (e2 + hx2))
                    & ((e0 + hy0) | (e1 + hy1) | (e2 + hy2))
                    & ((e0 + hx0 + hy0) | (e1 + hx1 + hy1) | (e2 + hx2 + hy2)))
        empty = (tiny != 0) & (px1 - px0 <= 1) & (py1 - py0 <= 1) & (acc < 0)
        tx0 = px0 >> TILE_BITS
        ty0 = py0 >> TILE_BITS
        single = (tx0 == (px1 >> TILE_BITS)) & (ty0 == (py1 >> TILE_BITS))
        k = ty0 * tiles_x + tx0 if single else _MULTI
        k = _EMPTY if empty else k
        k = _DROP if drop else k
        k = _CLIP if clip else k
        status[q] = _DROP if bad else k


@kernel
def bin_count_kernel(first, step, thread, indices, vtx, tri_cull, width, height, pattern, span,
                     tiles_x, tiny, chunk, scratch, counts, tri_tile):
    """Per chunk of `chunk` triangles: triangles per tile (counts[c, tile]) and each
    triangle's binning status or single tile (tri_tile[t]). scratch is (threads, 7, BIN_BLOCK).
    This call does chunks ``first, first + step, ...`` on worker ``thread`` (jit.run_shares).

    counts has COUNT_EXTRA more columns than tiles: a spare one that absorbs the increments of
    unbinned triangles (so the common single-tile case has no branch on the status), then the
    chunk's count of drawn triangles (binned, or _EMPTY) and of triangles to clip.
    """
    n = indices.shape[0]
    spare = counts.shape[1] - COUNT_EXTRA
    n_samples = pattern.shape[0]
    for c in range(first, counts.shape[0], step):
        sc = scratch[thread]
        row = counts[c]
        row[:] = 0
        drawn = 0
        clipped = 0
        for lo in range(c * chunk, _min((c + 1) * chunk, n), BIN_BLOCK):
            hi = _min(_min(lo + BIN_BLOCK, (c + 1) * chunk), n)
            nb = _gather_block(indices[lo:hi], vtx, sc)
            status = tri_tile[lo:hi]
            if n_samples == 1:
                _status_block(sc, tri_cull[lo:hi], status, nb, width, height, span, pattern, 1,
                              tiny, tiles_x)
            else:
                _status_block(sc, tri_cull[lo:hi], status, nb, width, height, span, pattern,
                              n_samples, tiny, tiles_x)
            for q in range(nb):
                k = status[q]
                row[k if k >= 0 else spare] += 1
                drawn += (k >= 0) | (k == _MULTI) | (k == _EMPTY)
                clipped += k == _CLIP
                if k != _MULTI:
                    continue
                px0, px1, py0, py1 = _bounds(
                    np.int64(sc[0, q]), np.int64(sc[1, q]), np.int64(sc[2, q]),
                    np.int64(sc[3, q]), np.int64(sc[4, q]), np.int64(sc[5, q]),
                    width, height, span)
                for ty in range(py0 >> TILE_BITS, (py1 >> TILE_BITS) + 1):
                    for tx in range(px0 >> TILE_BITS, (px1 >> TILE_BITS) + 1):
                        row[ty * tiles_x + tx] += 1
        row[spare + 1] = drawn
        row[spare + 2] = clipped


@kernel
def bin_fill_kernel(first, step, thread, indices, vtx, tri_tile, width, height, span, tiles_x,
                    chunk, cursor, tile_list):
    """Fill tile lists; chunk c writes from cursor[c, tile], so each list is in triangle order
    whatever the chunk count (and so whatever the thread count). This call does chunks
    ``first, first + step, ...`` (jit.run_shares)."""
    n = indices.shape[0]
    for c in range(first, cursor.shape[0], step):
        lo = c * chunk
        hi = _min(lo + chunk, n)
        idx = indices[lo:hi]
        status = tri_tile[lo:hi]
        cur = cursor[c]
        for t in range(hi - lo):
            k = status[t]
            if k >= 0:
                tile_list[cur[k]] = lo + t
                cur[k] += 1
                continue
            if k != _MULTI:
                continue
            i0 = idx[t, 0]
            i1 = idx[t, 1]
            i2 = idx[t, 2]
            px0, px1, py0, py1 = _bounds(
                np.int64(vtx[i0, _X]), np.int64(vtx[i0, _Y]), np.int64(vtx[i1, _X]),
                np.int64(vtx[i1, _Y]), np.int64(vtx[i2, _X]), np.int64(vtx[i2, _Y]),
                width, height, span)
            for ty in range(py0 >> TILE_BITS, (py1 >> TILE_BITS) + 1):
                for tx in range(px0 >> TILE_BITS, (px1 >> TILE_BITS) + 1):
                    tile = ty * tiles_x + tx
                    tile_list[cur[tile]] = lo + t
                    cur[tile] += 1


@kernel
def _clip_polygon(src, n, dst, a, b, c, d):
    """Sutherland-Hodgman: keep the part of polygon src[:n] where a*x + b*y + c*z + d*w >= 0."""
    m = 0
    for i in range(n):
        j = (i + 1) % n
        di = a * src[i, 0] + b * src[i, 1] + c * src[i, 2] + d * src[i, 3]
        dj = a * src[j, 0] + b * src[j, 1] + c * src[j, 2] + d * src[j, 3]
        if di >= 0.0:
            for q in range(4):
                dst[m, q] = src[i, q]
            m += 1
        if (di >= 0.0) != (dj >= 0.0):
            s = di / (di - dj)
            for q in range(4):
                dst[m, q] = src[i, q] + s * (src[j, q] - src[i, q])
            m += 1
    return m


@kernel
def clip_kernel(positions, m, indices, tri_cull, todo, width, height, guard, span, scratch,
                out_xy, out_z, out_tri):
    """Clip the triangles in `todo` against the near plane and the guard band.

    Fan-triangulated pieces that cover samples are stored as (x0, y0, x1, y1, x2, y2) with
    positive area; returns their count. The clipped polygon keeps the original orientation, so
    back-face culling stays correct.
    """
    k = 0
    a = scratch[0]
    b = scratch[1]
    for q in range(todo.shape[0]):
        t = todo[q]
        for v in range(3):
            x, y, z, w = _to_clip(positions, m, indices[t, v])
            a[v, 0] = x
            a[v, 1] = y
            a[v, 2] = z
            a[v, 3] = w
        n = 3
        n = _clip_polygon(a, n, b, 0.0, 0.0, -1.0, 1.0)  # near: w - z >= 0
        n = _clip_polygon(b, n, a, -1.0, 0.0, 0.0, guard)  # guard * w - x >= 0
        n = _clip_polygon(a, n, b, 1.0, 0.0, 0.0, guard)
        n = _clip_polygon(b, n, a, 0.0, -1.0, 0.0, guard)
        n = _clip_polygon(a, n, b, 0.0, 1.0, 0.0, guard)
        for f in range(1, n - 1):
            if b[0, 3] <= 0.0 or b[f, 3] <= 0.0 or b[f + 1, 3] <= 0.0:
                continue  # only reachable through rounding at a w = 0 crossing
            x0, y0, z0 = _project(b[0, 0], b[0, 1], b[0, 2], b[0, 3], width, height)
            x1, y1, z1 = _project(b[f, 0], b[f, 1], b[f, 2], b[f, 3], width, height)
            x2, y2, z2 = _project(b[f + 1, 0], b[f + 1, 1], b[f + 1, 2], b[f + 1, 3],
                                  width, height)
            area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
            if area == 0 or (tri_cull[t] != 0 and area > 0):
                continue
            if area < 0:
                x1, x2 = x2, x1
                y1, y2 = y2, y1
                z1, z2 = z2, z1
            px0, px1, py0, py1 = _bounds(x0, y0, x1, y1, x2, y2, width, height, span)
            if px0 > px1 or py0 > py1:
                continue
            out_xy[k, 0] = x0
            out_xy[k, 1] = y0
            out_xy[k, 2] = x1
            out_xy[k, 3] = y1
            out_xy[k, 4] = x2
            out_xy[k, 5] = y2
            out_z[k, 0] = z0
            out_z[k, 1] = z1
            out_z[k, 2] = z2
            out_tri[k] = t
            k += 1
    return k


@kernel
def bin_pieces_kernel(piece_xy, n_pieces, width, height, span, tiles_x, counts, cursor,
                      tile_list, base):
    """Bin clipped pieces (slots base + k) after every unclipped triangle of each tile.

    With an empty tile_list it only adds the pieces' counts to `counts` (per tile).
    """
    counting = tile_list.shape[0] == 0
    for k in range(n_pieces):
        px0, px1, py0, py1 = _bounds(
            np.int64(piece_xy[k, 0]), np.int64(piece_xy[k, 1]), np.int64(piece_xy[k, 2]),
            np.int64(piece_xy[k, 3]), np.int64(piece_xy[k, 4]), np.int64(piece_xy[k, 5]),
            width, height, span)
        for ty in range(py0 // TILE, py1 // TILE + 1):
            for tx in range(px0 // TILE, px1 // TILE + 1):
                tile = ty * tiles_x + tx
                if counting:
                    counts[tile] += 1
                else:
                    tile_list[cursor[tile]] = base + k
                    cursor[tile] += 1


@kernel
def _edge_span(e, a, p0, lo, hi):
    """Narrow [lo, hi] to the pixels p where e + a * (p - p0) >= 0 (exact integers)."""
    if a > 0:
        lo = _max(lo, p0 - (e // a))  # p - p0 >= ceil(-e / a)
    elif a < 0:
        hi = _min(hi, p0 + (e // -a))  # p - p0 <= floor(e / -a)
    elif e < 0:
        hi = lo - 1
    return lo, hi


@inline_kernel
def _depth_test(row_d, row_i, j, inside, zf, tri, with_ids):
    """Keep sample j of a row when inside and strictly nearer; stores without a branch. A
    depth-only pass (``with_ids`` False) never touches ``row_i``."""
    old = row_d[j]
    win = inside & (zf > old)
    row_d[j] = zf if win else old
    if with_ids:
        row_i[j] = tri if win else row_i[j]


RASTER_BLOCK = 256  # tile-list entries gathered, then set up by one vector loop
_BOX_W, _BOX_H = 4, 2  # box of the one-sample small path, in pixels

# The raster scratch, per thread (leading axis), _GI ... fields per entry of a block:
# gathered, int32 _GI (the counter-clockwise triangle and its id) and float32 _GZ (its
# depths); set up by the one-sample small path, int32 _TI (flags: bit _BOX_W * j + i set when
# pixel (px0 + i, py0 + j) is covered, plus _SMALL; the buffer index of pixel (px0, py0); the
# box size - 1; the offsets from vertex 0 of the box's first sample column and row), float64
# _TP (the depth plane at the box's two sample rows, and its x gradient) and float32 _TZ (the
# box pixels' depths). Field k of entry q is at k * RASTER_BLOCK + q: each field contiguous,
# at constant distances. Each set-up loop writes one array and makes few accesses, which is
# what it takes to vectorise (numba's wraparound checks turn each access into a run-time
# assumption, the vectoriser accepts a handful, and it gives up on strided records).
_GI, _GZ, _TI, _TP, _TZ = 7, 3, 6, 3, _BOX_W * _BOX_H
_G_X0, _G_Y0, _G_X1, _G_Y1, _G_X2, _G_Y2, _G_TRI = range(_GI)
_T_FLAGS, _T_BASE, _T_BW, _T_BH, _T_OX, _T_OY = range(_TI)
_SMALL = 1 << (_BOX_W * _BOX_H)


@inline_kernel
def _gather_entries(entries, indices, vtx, vz, piece_xy, piece_z, piece_tri, gi, gz):
    """Copy the triangles of tile-list entries into scratch records, counter-clockwise on
    screen (positive area), with their ids."""
    n_tris = indices.shape[0]
    for q in range(entries.shape[0]):
        r = entries[q]
        if r < n_tris:
            i0 = indices[r, 0]
            i1 = indices[r, 1]
            i2 = indices[r, 2]
            x0 = vtx[i0, _X]
            y0 = vtx[i0, _Y]
            x1 = vtx[i1, _X]
            y1 = vtx[i1, _Y]
            x2 = vtx[i2, _X]
            y2 = vtx[i2, _Y]
            z0 = vz[i0]
            z1 = vz[i1]
            z2 = vz[i2]
            tri = np.int32(r)
        else:
            p = r - n_tris
            x0 = piece_xy[p, 0]
            y0 = piece_xy[p, 1]
            x1 = piece_xy[p, 2]
            y1 = piece_xy[p, 3]
            x2 = piece_xy[p, 4]
            y2 = piece_xy[p, 5]
            z0 = piece_z[p, 0]
            z1 = piece_z[p, 1]
            z2 = piece_z[p, 2]
            tri = piece_tri[p]
        swap = ((np.int64(x1) - x0) * (np.int64(y2) - y0)
                - (np.int64(y1) - y0) * (np.int64(x2) - x0)) < 0
        gi[_G_X0 * RASTER_BLOCK + q] = x0
        gi[_G_Y0 * RASTER_BLOCK + q] = y0
        gi[_G_X1 * RASTER_BLOCK + q] = x2 if swap else x1
        gi[_G_Y1 * RASTER_BLOCK + q] = y2 if swap else y1
        gi[_G_X2 * RASTER_BLOCK + q] = x1 if swap else x2
        gi[_G_Y2 * RASTER_BLOCK + q] = y1 if swap else y2
        gi[_G_TRI * RASTER_BLOCK + q] = tri
        gz[q] = z0
        gz[RASTER_BLOCK + q] = z2 if swap else z1
        gz[2 * RASTER_BLOCK + q] = z1 if swap else z2


@inline_kernel
def _small_setup(gi, gz, ti, tp, tz, n, tx0, tx1, ty0, ty1, width, height, span, pattern,
                 row_len):
    """One-sample small path, set-up of n gathered triangles without branches: for a
    triangle whose box in the tile is at most _BOX_W x _BOX_H pixels, which of the box's
    pixels it covers and their depths, evaluated exactly as the general path does (pixels
    past the box are evaluated too, and masked out). Three loops, each one straight-line body
    writing one scratch array (coverage, depth plane, depths): all three vectorise."""
    sx = pattern[0, 0]
    sy = pattern[0, 1]
    sx_min = span[0]
    sx_max = span[1]
    sy_min = span[2]
    sy_max = span[3]
    for q in range(n):
        X0 = np.int64(gi[_G_X0 * RASTER_BLOCK + q])
        Y0 = np.int64(gi[_G_Y0 * RASTER_BLOCK + q])
        X1 = np.int64(gi[_G_X1 * RASTER_BLOCK + q])
        Y1 = np.int64(gi[_G_Y1 * RASTER_BLOCK + q])
        X2 = np.int64(gi[_G_X2 * RASTER_BLOCK + q])
        Y2 = np.int64(gi[_G_Y2 * RASTER_BLOCK + q])
        px0, px1, py0, py1 = _box(X0, Y0, X1, Y1, X2, Y2, width, height, sx_min, sx_max, sy_min,
                                  sy_max)
        px0 = _max(px0, tx0)
        px1 = _min(px1, tx1)
        py0 = _max(py0, ty0)
        py1 = _min(py1, ty1)
        bw = px1 - px0
        bh = py1 - py0
        small = (bw >= 0) & (bh >= 0) & (bw < _BOX_W) & (bh < _BOX_H)
        dy0 = Y2 - Y1
        dy1 = Y0 - Y2
        dy2 = Y1 - Y0
        b0, b1, b2 = _edge_biases(X0, Y0, X1, Y1, X2, Y2)
        x0 = ((px0 + 0) << SUBPIXEL_BITS) + sx
        c00 = dy0 * (x0 - X1)
        c10 = dy1 * (x0 - X2)
        c20 = dy2 * (x0 - X0)
        x1 = ((px0 + 1) << SUBPIXEL_BITS) + sx
        c01 = dy0 * (x1 - X1)
        c11 = dy1 * (x1 - X2)
        c21 = dy2 * (x1 - X0)
        x2 = ((px0 + 2) << SUBPIXEL_BITS) + sx
        c02 = dy0 * (x2 - X1)
        c12 = dy1 * (x2 - X2)
        c22 = dy2 * (x2 - X0)
        x3 = ((px0 + 3) << SUBPIXEL_BITS) + sx
        c03 = dy0 * (x3 - X1)
        c13 = dy1 * (x3 - X2)
        c23 = dy2 * (x3 - X0)
        y0 = ((py0 + 0) << SUBPIXEL_BITS) + sy
        r00 = (X2 - X1) * (y0 - Y1) + b0
        r10 = (X0 - X2) * (y0 - Y2) + b1
        r20 = (X1 - X0) * (y0 - Y0) + b2
        y1 = ((py0 + 1) << SUBPIXEL_BITS) + sy
        r01 = (X2 - X1) * (y1 - Y1) + b0
        r11 = (X0 - X2) * (y1 - Y2) + b1
        r21 = (X1 - X0) * (y1 - Y0) + b2
        # (e >> 63) + 1 is 1 where e has no sign bit (inside), else 0.
        cover = (((((r00 - c00) | (r10 - c10) | (r20 - c20)) >> 63) + 1) << 0
                 | ((((r00 - c01) | (r10 - c11) | (r20 - c21)) >> 63) + 1) << 1
                 | ((((r00 - c02) | (r10 - c12) | (r20 - c22)) >> 63) + 1) << 2
                 | ((((r00 - c03) | (r10 - c13) | (r20 - c23)) >> 63) + 1) << 3
                 | ((((r01 - c00) | (r11 - c10) | (r21 - c20)) >> 63) + 1) << 4
                 | ((((r01 - c01) | (r11 - c11) | (r21 - c21)) >> 63) + 1) << 5
                 | ((((r01 - c02) | (r11 - c12) | (r21 - c22)) >> 63) + 1) << 6
                 | ((((r01 - c03) | (r11 - c13) | (r21 - c23)) >> 63) + 1) << 7)
        # Only the box's own pixels.
        columns = (2 << bw) - 1
        valid = columns | ((columns << _BOX_W) if bh > 0 else 0)
        ti[_T_FLAGS * RASTER_BLOCK + q] = ((cover & valid) | _SMALL) if small else 0
        ti[_T_BASE * RASTER_BLOCK + q] = py0 * row_len + px0
        ti[_T_BW * RASTER_BLOCK + q] = bw
        ti[_T_BH * RASTER_BLOCK + q] = bh
        ti[_T_OX * RASTER_BLOCK + q] = x0 - X0
        ti[_T_OY * RASTER_BLOCK + q] = y0 - Y0
    for q in range(n):
        X0 = np.int64(gi[_G_X0 * RASTER_BLOCK + q])
        Y0 = np.int64(gi[_G_Y0 * RASTER_BLOCK + q])
        X1 = np.int64(gi[_G_X1 * RASTER_BLOCK + q])
        Y1 = np.int64(gi[_G_Y1 * RASTER_BLOCK + q])
        X2 = np.int64(gi[_G_X2 * RASTER_BLOCK + q])
        Y2 = np.int64(gi[_G_Y2 * RASTER_BLOCK + q])
        z0 = np.float64(gz[q])
        z1 = np.float64(gz[RASTER_BLOCK + q])
        z2 = np.float64(gz[2 * RASTER_BLOCK + q])
        oy = np.int64(ti[_T_OY * RASTER_BLOCK + q])
        # _draw_triangle's expressions, term by term.
        inv_area = 1.0 / np.float64((X1 - X0) * (Y2 - Y0) - (Y1 - Y0) * (X2 - X0))
        zx = -((z1 - z0) * np.float64(Y0 - Y2) + (z2 - z0) * np.float64(Y1 - Y0)) * inv_area
        zy = ((z1 - z0) * np.float64(X0 - X2) + (z2 - z0) * np.float64(X1 - X0)) * inv_area
        tp[q] = z0 + zy * np.float64(oy)
        tp[RASTER_BLOCK + q] = z0 + zy * np.float64(oy + SUBPIXEL)
        tp[2 * RASTER_BLOCK + q] = zx
    for q in range(n):
        ox = np.int64(ti[_T_OX * RASTER_BLOCK + q])
        zr0 = tp[q]
        zr1 = tp[RASTER_BLOCK + q]
        zx = tp[2 * RASTER_BLOCK + q]
        dx0 = np.float64(ox + (0 << SUBPIXEL_BITS))
        dx1 = np.float64(ox + (1 << SUBPIXEL_BITS))
        dx2 = np.float64(ox + (2 << SUBPIXEL_BITS))
        dx3 = np.float64(ox + (3 << SUBPIXEL_BITS))
        tz[0 * RASTER_BLOCK + q] = np.float32(zr0 + zx * dx0)
        tz[1 * RASTER_BLOCK + q] = np.float32(zr0 + zx * dx1)
        tz[2 * RASTER_BLOCK + q] = np.float32(zr0 + zx * dx2)
        tz[3 * RASTER_BLOCK + q] = np.float32(zr0 + zx * dx3)
        tz[4 * RASTER_BLOCK + q] = np.float32(zr1 + zx * dx0)
        tz[5 * RASTER_BLOCK + q] = np.float32(zr1 + zx * dx1)
        tz[6 * RASTER_BLOCK + q] = np.float32(zr1 + zx * dx2)
        tz[7 * RASTER_BLOCK + q] = np.float32(zr1 + zx * dx3)


# Index of the lowest set bit of an 8-bit mask (entry 0 unused).
_LOWEST_BIT = np.array([(m & -m).bit_length() - 1 if m else 0 for m in range(256)],
                       dtype=np.uint8)


@inline_kernel
def _small_draw(gi, ti, tz, q, row_len, d, ii, with_ids):
    """Depth tests of the small path for entry q into the flat buffers d/ii: one per covered
    pixel of the box (a small triangle covers about one sample)."""
    tri = gi[_G_TRI * RASTER_BLOCK + q]
    m = ti[_T_FLAGS * RASTER_BLOCK + q] & (_SMALL - 1)
    base = np.uint64(ti[_T_BASE * RASTER_BLOCK + q])
    while m != 0:
        k = _LOWEST_BIT[m]
        m &= m - 1
        j = base + np.uint64((k // _BOX_W) * row_len + k % _BOX_W)
        _depth_test(d, ii, j, True, tz[k * RASTER_BLOCK + q], tri, with_ids)


@inline_kernel
def _sample_row(X, Y, X0, Y0, X1, Y1, X2, Y2, b0, b1, b2, z0, zy):
    """Edge functions at one sample (X, Y) of a counter-clockwise triangle, the depth plane
    along its row and X - X0."""
    e0 = (X2 - X1) * (Y - Y1) - (Y2 - Y1) * (X - X1) + b0
    e1 = (X0 - X2) * (Y - Y2) - (Y0 - Y2) * (X - X2) + b1
    e2 = (X1 - X0) * (Y - Y0) - (Y1 - Y0) * (X - X0) + b2
    return e0, e1, e2, z0 + zy * np.float64(Y - Y0), X - X0


@inline_kernel
def _row_4_samples(row_d, row_i, py, px0, px1, X0, Y0, X1, Y1, X2, Y2, b0, b1, b2, z0, zx, zy,
                   pattern, short, tri, with_ids):
    """One row of a triangle at 4 samples, pixel by pixel: the four samples of a pixel are
    contiguous, and with the sample count fixed the loop vectorises (instead of four strided
    passes). Edge functions are evaluated at every pixel (e + a * q); a row longer than
    `short` is first narrowed to the pixels some sample can cover (three divisions)."""
    step = np.int64(SUBPIXEL)
    a0 = -(Y2 - Y1) * step
    a1 = -(Y0 - Y2) * step
    a2 = -(Y1 - Y0) * step
    xs = px0 << SUBPIXEL_BITS
    ys = py << SUBPIXEL_BITS
    e00, e10, e20, zr0, xo0 = _sample_row(xs + pattern[0, 0], ys + pattern[0, 1], X0, Y0, X1,
                                          Y1, X2, Y2, b0, b1, b2, z0, zy)
    e01, e11, e21, zr1, xo1 = _sample_row(xs + pattern[1, 0], ys + pattern[1, 1], X0, Y0, X1,
                                          Y1, X2, Y2, b0, b1, b2, z0, zy)
    e02, e12, e22, zr2, xo2 = _sample_row(xs + pattern[2, 0], ys + pattern[2, 1], X0, Y0, X1,
                                          Y1, X2, Y2, b0, b1, b2, z0, zy)
    e03, e13, e23, zr3, xo3 = _sample_row(xs + pattern[3, 0], ys + pattern[3, 1], X0, Y0, X1,
                                          Y1, X2, Y2, b0, b1, b2, z0, zy)
    lo = px0
    hi = px1
    if px1 - px0 >= short:
        # The pixels where some sample can be inside: each edge's largest sample value (the
        # same sample at every pixel of the row) must be >= 0.
        lo, hi = _edge_span(_max(_max(e00, e01), _max(e02, e03)), a0, px0, lo, hi)
        lo, hi = _edge_span(_max(_max(e10, e11), _max(e12, e13)), a1, px0, lo, hi)
        lo, hi = _edge_span(_max(_max(e20, e21), _max(e22, e23)), a2, px0, lo, hi)
    d = row_d[4 * lo:4 * hi + 4]
    ii = row_i[4 * lo:4 * hi + 4]
    for k in range(hi - lo + 1):
        q = lo - px0 + k
        dx = q * step
        s0 = a0 * q
        s1 = a1 * q
        s2 = a2 * q
        _depth_test(d, ii, 4 * k, ((e00 + s0) | (e10 + s1) | (e20 + s2)) >= 0,
                    np.float32(zr0 + zx * np.float64(xo0 + dx)), tri, with_ids)
        _depth_test(d, ii, 4 * k + 1, ((e01 + s0) | (e11 + s1) | (e21 + s2)) >= 0,
                    np.float32(zr1 + zx * np.float64(xo1 + dx)), tri, with_ids)
        _depth_test(d, ii, 4 * k + 2, ((e02 + s0) | (e12 + s1) | (e22 + s2)) >= 0,
                    np.float32(zr2 + zx * np.float64(xo2 + dx)), tri, with_ids)
        _depth_test(d, ii, 4 * k + 3, ((e03 + s0) | (e13 + s1) | (e23 + s2)) >= 0,
                    np.float32(zr3 + zx * np.float64(xo3 + dx)), tri, with_ids)


@inline_kernel
def _draw_triangle(X0, Y0, X1, Y1, X2, Y2, z0, z1, z2, tri, tx0, tx1, ty0, ty1, width,
                   height, span, pattern, tiny, short, depth, ids, with_ids):
    """The general path for one counter-clockwise triangle in a tile (see raster_kernel)."""
    n_samples = pattern.shape[0]
    step = np.int64(SUBPIXEL)
    px0, px1, py0, py1 = _bounds(X0, Y0, X1, Y1, X2, Y2, width, height, span)
    px0 = _max(px0, tx0)
    px1 = _min(px1, tx1)
    py0 = _max(py0, ty0)
    py1 = _min(py1, ty1)
    if px0 > px1 or py0 > py1:
        return
    # Edge a->b: E(p) = (bx - ax)(py - ay) - (by - ay)(px - ax) + bias, >= 0 inside.
    dx0 = X2 - X1
    dy0 = Y2 - Y1
    dx1 = X0 - X2
    dy1 = Y0 - Y2
    dx2 = X1 - X0
    dy2 = Y1 - Y0
    b0, b1, b2 = _edge_biases(X0, Y0, X1, Y1, X2, Y2)
    # Depth is affine in screen space; about vertex 0: z = z0 + zx * dX + zy * dY.
    inv_area = 1.0 / np.float64(dx2 * (Y2 - Y0) - dy2 * (X2 - X0))
    zx = -((z1 - z0) * np.float64(dy1) + (z2 - z0) * np.float64(dy2)) * inv_area
    zy = ((z1 - z0) * np.float64(dx1) + (z2 - z0) * np.float64(dx2)) * inv_area
    if tiny != 0 and px1 - px0 <= 1 and py1 - py0 <= 1:
        # The pixels {px0, px1} x {py0, py1}; a pixel listed twice is tested twice, which
        # cannot change it (the second test finds its own, equal depth).
        row_da = depth[py0]
        row_ia = ids[py0]
        row_db = depth[py1]
        row_ib = ids[py1]
        for s in range(n_samples):
            ya = (py0 << SUBPIXEL_BITS) + pattern[s, 1]
            yb = (py1 << SUBPIXEL_BITS) + pattern[s, 1]
            xa = (px0 << SUBPIXEL_BITS) + pattern[s, 0]
            xb = (px1 << SUBPIXEL_BITS) + pattern[s, 0]
            r0a = dx0 * (ya - Y1) + b0
            r0b = dx0 * (yb - Y1) + b0
            c0a = dy0 * (xa - X1)
            c0b = dy0 * (xb - X1)
            r1a = dx1 * (ya - Y2) + b1
            r1b = dx1 * (yb - Y2) + b1
            c1a = dy1 * (xa - X2)
            c1b = dy1 * (xb - X2)
            r2a = dx2 * (ya - Y0) + b2
            r2b = dx2 * (yb - Y0) + b2
            c2a = dy2 * (xa - X0)
            c2b = dy2 * (xb - X0)
            zra = z0 + zy * np.float64(ya - Y0)
            zrb = z0 + zy * np.float64(yb - Y0)
            dxa = np.float64(xa - X0)
            dxb = np.float64(xb - X0)
            ja = px0 * n_samples + s
            jb = px1 * n_samples + s
            _depth_test(row_da, row_ia, ja, ((r0a - c0a) | (r1a - c1a) | (r2a - c2a)) >= 0,
                        np.float32(zra + zx * dxa), tri, with_ids)
            _depth_test(row_da, row_ia, jb, ((r0a - c0b) | (r1a - c1b) | (r2a - c2b)) >= 0,
                        np.float32(zra + zx * dxb), tri, with_ids)
            _depth_test(row_db, row_ib, ja, ((r0b - c0a) | (r1b - c1a) | (r2b - c2a)) >= 0,
                        np.float32(zrb + zx * dxa), tri, with_ids)
            _depth_test(row_db, row_ib, jb, ((r0b - c0b) | (r1b - c1b) | (r2b - c2b)) >= 0,
                        np.float32(zrb + zx * dxb), tri, with_ids)
        return
    a0 = -dy0 * step
    a1 = -dy1 * step
    a2 = -dy2 * step
    by_pixel = px1 - px0 < short
    for py in range(py0, py1 + 1):
        row_d = depth[py]
        row_i = ids[py]
        if n_samples == 4:
            _row_4_samples(row_d, row_i, py, px0, px1, X0, Y0, X1, Y1, X2, Y2, b0, b1, b2, z0,
                           zx, zy, pattern, short, tri, with_ids)
            continue
        for s in range(n_samples):
            X = (px0 << SUBPIXEL_BITS) + pattern[s, 0]
            Y = (py << SUBPIXEL_BITS) + pattern[s, 1]
            # Each edge is e(px) = e + a * (px - px0) along the row.
            e0 = dx0 * (Y - Y1) - dy0 * (X - X1) + b0
            e1 = dx1 * (Y - Y2) - dy1 * (X - X2) + b1
            e2 = dx2 * (Y - Y0) - dy2 * (X - X0) + b2
            zrow = z0 + zy * np.float64(Y - Y0)
            if by_pixel:
                for q in range(px1 - px0 + 1):
                    _depth_test(row_d, row_i, (px0 + q) * n_samples + s, (e0 | e1 | e2) >= 0,
                                np.float32(zrow + zx * np.float64(X - X0 + q * step)), tri,
                                with_ids)
                    e0 += a0
                    e1 += a1
                    e2 += a2
                continue
            lo, hi = _edge_span(e0, a0, px0, px0, px1)
            lo, hi = _edge_span(e1, a1, px0, lo, hi)
            lo, hi = _edge_span(e2, a2, px0, lo, hi)
            if lo > hi:
                continue
            x_lo = X - X0 + (lo - px0) * step
            if n_samples == 1:
                d1 = row_d[lo:hi + 1]
                i1 = row_i[lo:hi + 1]
                for q in range(hi - lo + 1):
                    _depth_test(d1, i1, q, True,
                                np.float32(zrow + zx * np.float64(x_lo + q * step)), tri,
                                with_ids)
                continue
            for q in range(hi - lo + 1):
                _depth_test(row_d, row_i, (lo + q) * n_samples + s, True,
                            np.float32(zrow + zx * np.float64(x_lo + q * step)), tri,
                            with_ids)


@kernel
def raster_kernel(first, step, thread, indices, vtx, vz, piece_xy, piece_z, piece_tri,
                  tile_start, tile_list, tiles_x, width, height, pattern, span, tiny, short,
                  scratch, depth, ids, linear, base, c2):
    """Clear each tile of depth/ids to 0 / -1, then rasterize its binned triangles.

    This call does tiles ``first, first + step, ...`` on worker ``thread`` (its scratch row);
    jit.run_shares runs one call per thread (a prange here cost seconds of every cold compile
    in the parfor passes). Tiles own their pixels: any split gives the same buffers.

    depth/ids are (H, W * S) views of the (H, W, S) buffers; scratch is the five per-thread
    arrays described above, (threads, RASTER_BLOCK * fields). A tile-list entry r < n_tris is
    triangle r; r >= n_tris is clipped piece r - n_tris. Entries are gathered and set up in
    blocks, then drawn in list order. The paths give identical results: with `tiny` (bit 0), a
    triangle whose box in the tile is at most 2 x 2 pixels tests the samples of those pixels
    without branches, and at one sample (bit 1 too: the buffers' flat indices fit int32) a box
    of up to _BOX_W x _BOX_H pixels is set up by vector loops over the block; rows of at most
    `short` pixels step the edge functions pixel by pixel; longer rows solve each edge for its
    pixel span. Clearing here is the buffers' first touch: spread over the threads, and the
    tile is in cache when its triangles are drawn.

    ``linear[LIN_MODE]`` != 0 makes it a light's depth pass (one sample): ``ids`` is not
    written (it may have no columns), and each finished tile, still in cache, is converted in
    place to linear depth by _linear_tile (``linear``, ``base``, ``c2`` as it describes).
    Skipping the ids buffer and the separate conversion pass halves the pass's memory traffic.
    """
    n_tiles = tile_start.shape[0] - 1
    n_samples = pattern.shape[0]
    row_len = depth.shape[1]
    flat_d = depth.reshape(-1)
    flat_i = ids.reshape(-1)
    small_path = (tiny & 2) != 0 and n_samples == 1
    depth_only = linear[LIN_MODE] != 0.0
    with_ids = not depth_only
    for tile in range(first, n_tiles, step):
        tx0 = (tile % tiles_x) * TILE
        ty0 = (tile // tiles_x) * TILE
        tx1 = _min(tx0 + TILE, width) - 1
        ty1 = _min(ty0 + TILE, height) - 1
        for py in range(ty0, ty1 + 1):
            clear_d = depth[py, tx0 * n_samples:(tx1 + 1) * n_samples]
            for q in range(clear_d.shape[0]):
                clear_d[q] = np.float32(0.0)
            if with_ids:
                clear_i = ids[py, tx0 * n_samples:(tx1 + 1) * n_samples]
                for q in range(clear_i.shape[0]):
                    clear_i[q] = -1
        gi = scratch[0][thread]
        gz = scratch[1][thread]
        ti = scratch[2][thread]
        tp = scratch[3][thread]
        tz = scratch[4][thread]
        start = tile_start[tile]
        end = tile_start[tile + 1]
        for lo in range(start, end, RASTER_BLOCK):
            n = _min(lo + RASTER_BLOCK, end) - lo
            _gather_entries(tile_list[lo:lo + n], indices, vtx, vz, piece_xy, piece_z,
                            piece_tri, gi, gz)
            if small_path:
                _small_setup(gi, gz, ti, tp, tz, n, tx0, tx1, ty0, ty1, width, height, span,
                             pattern, row_len)
            for q in range(n):
                if small_path and ti[_T_FLAGS * RASTER_BLOCK + q] != 0:
                    _small_draw(gi, ti, tz, q, row_len, flat_d, flat_i, with_ids)
                    continue
                _draw_triangle(np.int64(gi[_G_X0 * RASTER_BLOCK + q]),
                               np.int64(gi[_G_Y0 * RASTER_BLOCK + q]),
                               np.int64(gi[_G_X1 * RASTER_BLOCK + q]),
                               np.int64(gi[_G_Y1 * RASTER_BLOCK + q]),
                               np.int64(gi[_G_X2 * RASTER_BLOCK + q]),
                               np.int64(gi[_G_Y2 * RASTER_BLOCK + q]),
                               np.float64(gz[q]), np.float64(gz[RASTER_BLOCK + q]),
                               np.float64(gz[2 * RASTER_BLOCK + q]),
                               gi[_G_TRI * RASTER_BLOCK + q], tx0, tx1, ty0,
                               ty1, width, height, span, pattern, tiny & 1, short, depth, ids,
                               with_ids)
        if depth_only:
            _linear_tile(depth, tx0, tx1, ty0, ty1, linear, base, c2)


# The depth pass's conversion parameters, float64 array `linear` of raster_kernel.
LIN_MODE, LIN_ORTHO, LIN_NEAR, LIN_FAR, LIN_EMPTY = range(5)
LIN_SIZE = 5


@exact_kernel
def _linear_tile(depth, tx0, tx1, ty0, ty1, linear, base, c2):
    """Convert the tile's reversed NDC depths in place to linear depth (world units); texels
    nothing covers get ``linear[LIN_EMPTY]``.

    Orthographic: depth along the light. Perspective: radial distance from the light, the
    planar depth times sqrt(1 + x^2 + y^2) at the texel centre's view-plane position (x, y)
    with ``base[x] = 1 + x^2`` and ``c2[y] = y^2`` (the same metric on every cube face).
    float64 arithmetic, rounded to float32 where the map stores it. LLVM inlines this into
    raster_kernel, whose fastmath contracts a * b + c into an FMA; ``span`` is therefore
    rounded to float32, which makes ``z * span`` (two 24-bit significands) exact in float64,
    so a fused and an unfused multiply-add round alike and the result is bit-identical to the
    same expressions evaluated by NumPy (tests/test_shadow_passes.py). The rounding moves a
    depth by at most 6e-8 of the range, what the float32 z already carries.
    """
    ortho = linear[LIN_ORTHO] != 0.0
    near = linear[LIN_NEAR]
    far = linear[LIN_FAR]
    empty = np.float32(linear[LIN_EMPTY])
    span = np.float64(np.float32(far - near))
    nf = near * far
    b = base[tx0:tx1 + 1]
    # Straight-line loop bodies over slices from 0 (selects, no branches): they vectorise.
    for y in range(ty0, ty1 + 1):
        row = depth[y, tx0:tx1 + 1]
        if ortho:
            for x in range(row.shape[0]):
                zz = np.float64(row[x])
                v = np.float32(far - zz * span)
                row[x] = v if zz > 0.0 else empty
        else:
            cy2 = c2[y]
            for x in range(row.shape[0]):
                zz = np.float64(row[x])
                den = zz * span + near
                den = den if den > 1e-300 else 1e-300
                d = np.float32(nf / den)
                v = np.float32(np.float64(d) * math.sqrt(b[x] + cy2))
                row[x] = v if zz > 0.0 else empty
