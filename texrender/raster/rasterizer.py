"""The raster routine every view uses: camera pass and light depth pass alike.

``rasterize`` takes world-space triangles and a ``clip_from_world`` matrix and returns a
visibility buffer: per sample the triangle id (-1 where nothing is hit) and the reversed NDC
depth (1 at near, 0 at far or nothing). The orchestration here validates and allocates; the
loops are in ``kernels.py``: vertex_kernel, bin_count_kernel (status and tile of each
triangle, per-chunk tile counts), clip_kernel for the few triangles that need it,
bin_fill_kernel (tile lists in triangle order), raster_kernel (clears and draws each tile).
Results are bit-identical for any thread count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from texrender.jit import run_shares
from texrender.raster import kernels as K

# D3D11 standard multisample patterns, in 1/16 pixel from the pixel centre (x right, y down).
_STANDARD_PATTERNS = {
    1: [(0, 0)],
    2: [(4, 4), (-4, -4)],
    4: [(-2, -6), (6, -2), (-6, 2), (2, 6)],
    8: [(1, -3), (-1, 3), (5, 1), (-3, -5), (-5, 5), (-7, -1), (3, 7), (7, -7)],
    16: [(1, 1), (-1, -3), (-3, 2), (4, -1), (-5, -2), (2, 5), (5, 3), (3, -5), (-2, 6),
         (0, -7), (-4, -6), (-6, 4), (-8, 0), (7, -4), (6, 7), (-7, -8)],
}


def sample_pattern(samples: int) -> np.ndarray:
    """Sample offsets inside a pixel, in fixed-point units from its top-left corner: (S, 2).

    1, 2, 4, 8, 16 use the D3D standard patterns; other counts a Hammersley set (stratified in
    x, radical-inverse in y). All lie on the 1/256-pixel grid and strictly inside the pixel.
    """
    if samples < 1:
        raise ValueError("samples must be >= 1")
    if samples in _STANDARD_PATTERNS:
        pts = [(K.SUBPIXEL // 2 + 16 * dx, K.SUBPIXEL // 2 + 16 * dy)
               for dx, dy in _STANDARD_PATTERNS[samples]]
    else:
        pts = []
        for i in range(samples):
            rx = (i + 0.5) / samples
            ry, f, j = 0.0, 0.5, i
            while j:
                ry += f * (j & 1)
                j >>= 1
                f *= 0.5
            ry = (ry + 0.5 / samples) % 1.0
            pts.append((int(rx * K.SUBPIXEL), int(ry * K.SUBPIXEL)))
    pattern = np.array(pts, dtype=np.int64).reshape(samples, 2)
    return np.clip(pattern, 1, K.SUBPIXEL - 1)


def sample_offsets(samples: int) -> np.ndarray:
    """The same pattern in pixel units from the pixel's top-left corner, float64 (S, 2)."""
    return sample_pattern(samples).astype(np.float64) / K.SUBPIXEL


# Fast paths, runtime arguments so tests can switch them off and compare with the general
# path. _TINY: triangles whose sample bounding box is at most 2 x 2 pixels are tested exactly
# while binning (and skipped when they cover no sample) and drawn without branches, and at one
# sample the raster pass sets up boxes of up to 4 x 2 pixels in vector loops. _SHORT_ROW: raster
# rows of at most this many pixels step the edge functions per pixel; longer ones solve them
# for the pixel span with integer divisions first (3 measured best on the bench scenes).
_TINY = 1
_SHORT_ROW = 3


@dataclass
class VisibilityBuffer:
    ids: np.ndarray        # int32 (H, W, S): triangle index, -1 = nothing
    depth: np.ndarray      # float32 (H, W, S): reversed NDC depth, 0 = nothing
    triangles_in: int      # triangles submitted
    triangles_drawn: int   # raster triangles after culling and clipping
    clipped: int           # triangles that needed clipping

    @property
    def samples(self) -> int:
        return self.ids.shape[2]


def guard_band(width: int, height: int) -> float:
    """Guard band in NDC units: keeps fixed-point coordinates below 2**28 (products < 2**58)."""
    return float(2 ** 20) / max(width, height)


def rasterize(positions: np.ndarray, indices: np.ndarray, clip_from_world: np.ndarray,
              width: int, height: int, samples: int = 1,
              tri_cull: np.ndarray | None = None,
              out: VisibilityBuffer | None = None) -> VisibilityBuffer:
    """Rasterize world-space triangles into a visibility buffer of width x height x samples.

    ``tri_cull[t] = 1`` culls triangle t when it faces away from the view. Triangles with a
    vertex index out of range are dropped, like those with a non-finite vertex. ``out``, a
    buffer of an earlier call, is reused (and overwritten) when its shape matches: passes that
    render many views (cube shadow maps) then touch fresh pages once.
    """
    # Uninitialised: raster_kernel clears each tile itself (the pages' first touch, in
    # parallel, leaving the tile in cache for its triangles).
    if out is not None and out.depth.shape == (height, width, samples):
        depth, ids = out.depth, out.ids
    else:
        depth = np.empty((height, width, samples), dtype=np.float32)
        ids = np.empty((height, width, samples), dtype=np.int32)
    linear = np.zeros(K.LIN_SIZE, dtype=np.float64)  # LIN_MODE 0: the camera pass
    no_rows = np.zeros(1, dtype=np.float64)
    counts = _draw(positions, indices, clip_from_world, width, height, samples, tri_cull,
                   depth.reshape(height, width * samples), ids.reshape(height, width * samples),
                   linear, no_rows, no_rows)
    if counts is None:
        ids.fill(-1)
        return VisibilityBuffer(ids, depth, 0, 0, 0)
    return VisibilityBuffer(ids, depth, *counts)


def rasterize_depth(positions: np.ndarray, indices: np.ndarray, clip_from_world: np.ndarray,
                    res: int, ortho: bool, near: float, far: float, scale: float,
                    empty: float, out: np.ndarray) -> np.ndarray:
    """A light's depth pass: the same raster routine at one sample, writing the *linear*
    depth of the nearest surface straight into ``out`` (res, res) float32 and no triangle ids.

    Orthographic maps (``ortho``) hold depth along the light, perspective maps the radial
    distance from the light (``scale`` = tan of the half field of view); texels nothing covers
    get ``empty``. ``near``/``far`` are the projection's planes. Each tile is converted while it
    is in cache (raster_kernel, _linear_tile), bit-identical to converting rasterize()'s
    reversed NDC depth with NumPy.
    """
    linear = np.zeros(K.LIN_SIZE, dtype=np.float64)
    linear[K.LIN_MODE] = 1.0
    linear[K.LIN_ORTHO] = 1.0 if ortho else 0.0
    linear[K.LIN_NEAR] = near
    linear[K.LIN_FAR] = far
    linear[K.LIN_EMPTY] = empty
    c2 = (((np.arange(res) + 0.5) / res * 2.0 - 1.0) * scale) ** 2
    if _draw(positions, indices, clip_from_world, res, res, 1, None, out,
             np.empty((res, 0), dtype=np.int32), linear, 1.0 + c2, c2) is None:
        out.fill(np.float32(empty))
    return out


def _draw(positions, indices, clip_from_world, width, height, samples, tri_cull, depth, ids,
          linear, base, c2):
    """Set up, bin and draw the triangles into ``depth``/``ids`` (H, W * S); returns
    (triangles in, drawn, clipped), or None (buffers untouched) when there are none."""
    positions = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    # Unsigned: kernels index vertices without negative-index wraparound code (a negative
    # int32 becomes a huge uint32, which bin_count_kernel drops as out of range).
    indices = np.ascontiguousarray(indices, dtype=np.int32).reshape(-1, 3).view(np.uint32)
    m = np.ascontiguousarray(clip_from_world, dtype=np.float64)
    n_tris = indices.shape[0]
    tri_cull = (np.zeros(n_tris, dtype=np.uint8) if tri_cull is None
                else np.ascontiguousarray(tri_cull, dtype=np.uint8))
    guard = guard_band(width, height)
    pattern = sample_pattern(samples)
    span = np.array([pattern[:, 0].min(), pattern[:, 0].max(),
                     pattern[:, 1].min(), pattern[:, 1].max()], dtype=np.int64)
    threads = numba.config.NUMBA_NUM_THREADS  # per-thread scratch, indexed by thread id
    if n_tris == 0:
        depth.fill(0.0)
        return None

    vtx = np.empty((positions.shape[0], 4), dtype=np.int32)
    vz = np.empty(positions.shape[0], dtype=np.float32)
    run_shares(K.vertex_kernel, -(-positions.shape[0] // K.VERTEX_BLOCK), positions, m, width,
               height, guard, vtx, vz)

    tiles_x = -(-width // K.TILE)
    tiles_y = -(-height // K.TILE)
    n_tiles = tiles_x * tiles_y
    # Chunks of triangles are binned in parallel; lists come out in triangle order for any
    # chunk count, so the chunking only affects speed.
    chunk = max(4096, -(-n_tris // 64))
    n_chunks = -(-n_tris // chunk)
    counts = np.empty((n_chunks, n_tiles + K.COUNT_EXTRA), dtype=np.int64)
    tri_tile = np.empty(n_tris, dtype=np.int32)
    run_shares(K.bin_count_kernel, n_chunks, indices, vtx, tri_cull, width, height, pattern,
               span, tiles_x, _TINY, chunk, np.empty((threads, 7, K.BIN_BLOCK), dtype=np.int32),
               counts, tri_tile)
    drawn = int(counts[:, n_tiles + 1].sum())
    n_clip = int(counts[:, n_tiles + 2].sum())
    counts = counts[:, :n_tiles]

    # Near plane + four guard planes: at most 8 polygon vertices, 6 fan triangles.
    piece_xy = np.empty((6 * n_clip, 6), dtype=np.int32)
    piece_z = np.empty((6 * n_clip, 3), dtype=np.float32)
    piece_tri = np.empty(6 * n_clip, dtype=np.int32)
    piece_counts = np.zeros(n_tiles, dtype=np.int64)
    n_pieces = 0
    if n_clip:
        todo = np.flatnonzero(tri_tile == K._CLIP).astype(np.int64)
        n_pieces = K.clip_kernel(positions, m, indices, tri_cull, todo, width, height, guard,
                                 span, np.empty((2, 16, 4), dtype=np.float64), piece_xy,
                                 piece_z, piece_tri)
        K.bin_pieces_kernel(piece_xy, n_pieces, width, height, span, tiles_x, piece_counts,
                            piece_counts, np.zeros(0, dtype=np.uint32), 0)

    tile_start = np.zeros(n_tiles + 1, dtype=np.int64)
    np.cumsum(counts.sum(axis=0) + piece_counts, out=tile_start[1:])
    cursor = tile_start[:-1] + np.cumsum(counts, axis=0) - counts
    tile_list = np.empty(int(tile_start[-1]), dtype=np.uint32)
    run_shares(K.bin_fill_kernel, n_chunks, indices, vtx, tri_tile, width, height, span,
               tiles_x, chunk, cursor, tile_list)
    if n_pieces:
        K.bin_pieces_kernel(piece_xy, n_pieces, width, height, span, tiles_x, piece_counts,
                            tile_start[1:] - piece_counts, tile_list, n_tris)

    block = K.RASTER_BLOCK
    raster_scratch = (np.empty((threads, block * K._GI), dtype=np.int32),
                      np.empty((threads, block * K._GZ), dtype=np.float32),
                      np.empty((threads, block * K._TI), dtype=np.int32),
                      np.empty((threads, block * K._TP), dtype=np.float64),
                      np.empty((threads, block * K._TZ), dtype=np.float32))
    # Bit 1: the one-sample small path, whose int32 flat buffer indices need W * H < 2**31.
    tiny = _TINY | (2 if _TINY and width * height < 2**31 else 0)
    run_shares(K.raster_kernel, n_tiles, indices, vtx, vz, piece_xy, piece_z, piece_tri,
               tile_start, tile_list, tiles_x, width, height, pattern, span, tiny, _SHORT_ROW,
               raster_scratch, depth, ids, linear, base, c2)
    return n_tris, drawn + n_pieces, n_clip
