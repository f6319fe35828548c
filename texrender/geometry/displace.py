"""Displacement mapping: tessellate a mesh, move its vertices along the normal by a height
texture, and rebuild normals and tangents from the displaced surface.

Steps (:func:`displace_mesh` runs them all)
-------------------------------------------
1. Tessellate, flat (new vertices lie on the original triangles):
   :func:`subdivide` (uniform, ``levels`` times 1-to-4) or :func:`subdivide_adaptive` (until
   every visible edge is at most ``max_edge_pixels`` long in the camera view).
2. :func:`sample_height`: the height texture's first channel at every vertex's uv.
3. :func:`displace`: ``p += scale * (h - midlevel) * n_disp``, then smooth normals and tangents
   of the displaced surface.

Crack-free by construction
--------------------------
Vertices that share a position (uv seams, sphere poles, a cube's hard edges) must move to the
same place, or the surface tears. So every decision that moves a point is made once per
position, never per vertex:

- Vertices are welded by position (:func:`weld_positions`: equal to 2**-20 of the extent).
- A new vertex is the midpoint ``(p_a + p_b) / 2`` of an edge, symmetric in the endpoints, so
  duplicates of an edge get the same point however they are stored.
- Adaptive refinement decides *per edge* whether to split it, keyed by the pair of welded
  position ids, so seam duplicates of an edge share the decision and both triangles beside an
  edge see the same midpoint: no T-junctions.
- :func:`displace` computes one displaced point per welded position, from one displacement
  normal (the area-and-angle weighted mean of the duplicates' normals) and one height (the mean
  of the duplicates' samples, so a pole whose vertices carry different u reads one value), and
  copies it to every duplicate: they end bitwise equal.

Adaptive scheme
---------------
Edge-marked bisection (red-green refinement without the green clean-up): each pass marks the
edges that are too long in the view, and each triangle is split by the pattern of its marked
edges: none -> kept, one -> 2 (the marked edge's midpoint joined to the opposite corner),
two -> 3 (the midpoints joined, the remaining quad cut from the longer marked edge's midpoint to
the opposite corner), three -> the regular 1-to-4 split. The marking depends on the edge alone,
so the two triangles beside an edge always agree and no stitching pattern is needed; with every
edge marked a pass is exactly one level of :func:`subdivide`. A single marked edge is the
triangle's longest one in the view (the others are below the threshold), so the split is a
longest-edge bisection, whose new edge (a median) is no longer than the triangle's longer
unmarked edge, and triangle shapes stay bounded. Passes stop when no edge is marked or after
``max_levels`` passes (an original edge is then cut into at most ``2**max_levels`` pieces).

An edge is *visible* if some triangle beside it is not wholly outside one clip plane (a
conservative frustum test: a big triangle whose edges all lie off screen still refines).
Visible edges with both ends in front of the near plane are measured in pixels; visible edges
crossing it cannot be measured and are split every pass (up to ``max_levels``); invisible edges
are never split.

Output order: triangle children are contiguous and in the order of their source triangles; for
:func:`subdivide` output triangle ``k`` comes from input triangle ``k // 4**levels``. The input
vertices keep their indices; new vertices follow them.

Displacement is in the units of the mesh's space: apply it to the world-space mesh (after
``transform_mesh``, with ``clip_from_object = clip_from_world``) for heights in world units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ResourceLimitError, SceneError
from .mesh import (Mesh, _dot, _scatter_add, _triangle_frames, basis_tangents, compute_normals,
                   compute_tangents, normalize)

# 4M triangles are ~150 MB of vertex and index data with one uv set (bench/bench_displace.py):
# a detailed displaced hero object; more is almost surely a subdivision level typo.
DEFAULT_MAX_TRIANGLES = 4_000_000  # the scene default (Displacement.max_triangles)
DEFAULT_MAX_LEVELS = 8
_INT32_MAX = np.iinfo(np.int32).max

# Split patterns: output triangles as corner slots of (v0, v1, v2, m0, m1, m2), where m_k is
# the midpoint of edge k = (v_k, v_{k+1 mod 3}). All keep the source triangle's winding.
_REGULAR = ((0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5))


def _split_templates() -> dict[tuple[int, int], np.ndarray]:
    """(edge mask, variant) -> slot template (n, 3); variant 1 only for two marked edges,
    where it cuts the quad from m_{k+1} instead of m_k."""
    out = {(0, 0): ((0, 1, 2),), (7, 0): _REGULAR}
    for k in range(3):
        a, b, c = k, (k + 1) % 3, (k + 2) % 3
        ma, mb = 3 + a, 3 + b
        out[(1 << a, 0)] = ((a, ma, c), (ma, b, c))
        two = (1 << a) | (1 << b)  # edges k and k+1 marked, k+2 not
        out[(two, 0)] = ((ma, b, mb), (a, ma, c), (ma, mb, c))
        out[(two, 1)] = ((ma, b, mb), (a, ma, mb), (a, mb, c))
    return {key: np.array(t, dtype=np.intp) for key, t in out.items()}


_TEMPLATES = _split_templates()
# For a two-edge mask: which corner k starts the marked pair (edges k and k+1).
_PAIR_START = {3: 0, 6: 1, 5: 2}


# ------------------------------------------------------------------------------ bookkeeping

def tessellation_bytes(vertex_count: int, triangle_count: int, uv_sets: int) -> int:
    """Bytes of a :class:`Mesh` with these counts: positions, normals, tangents, uv sets
    (float32) and indices (int32)."""
    return int(vertex_count) * 4 * (3 + 3 + 4 + 2 * int(uv_sets)) + int(triangle_count) * 12


def mesh_bytes(mesh: Mesh) -> int:
    """Bytes held by the arrays of ``mesh`` (for render stats)."""
    return tessellation_bytes(mesh.vertex_count, mesh.triangle_count, len(mesh.uvs))


def _check_budget(triangles: int, vertices: int, uv_sets: int, max_triangles: int | None,
                  what: str, key: str | None) -> None:
    need = tessellation_bytes(vertices, triangles, uv_sets)
    if max_triangles is not None and triangles > max_triangles:
        raise ResourceLimitError(
            f"{what} would make {triangles} triangles and {vertices} vertices "
            f"({need / 2**20:.1f} MiB), more than max_triangles = {max_triangles}; use fewer "
            f"subdivisions or a larger max_edge_pixels", key=key)
    if vertices > _INT32_MAX:
        raise ResourceLimitError(f"{what} would make {vertices} vertices ({need / 2**20:.1f} "
                                 f"MiB); int32 indices hold at most {_INT32_MAX}", key=key)


def weld_positions(positions: np.ndarray) -> tuple[np.ndarray, int]:
    """Position id per vertex (int64 (N,)) and the id count.

    Positions are compared on a grid of 2**-20 of the mesh's extent (about 16 float32 steps):
    seam duplicates that a generator computed along different paths (the built-in sphere's
    u = 0 and u = 1 columns differ by 1e-16) must weld, and no real mesh has distinct vertices
    that close. Ids follow the grid cells' lexicographic order.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), 0
    low = p.min(axis=0)
    extent = float((p.max(axis=0) - low).max())
    step = 2.0 ** -20 * extent if extent > 0.0 else 1.0
    q = np.rint((p - low) / step).astype(np.int64)  # 0 .. 2**20 per axis: 21 bits each
    ids, inverse = np.unique((q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2], return_inverse=True)
    return inverse.reshape(-1), len(ids)


def _edge_map(indices: np.ndarray, n: int):
    """Edges of the triangles keyed by the sorted vertex pair: (lo, hi) per edge (int64 (E,))
    and the edge of each corner (int64 (M, 3)); corner k's edge is (v_k, v_{k+1 mod 3})."""
    a = indices.astype(np.int64)
    b = np.roll(a, -1, axis=1)
    keys, corner_edge = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_inverse=True)
    return keys // n, keys % n, corner_edge.reshape(-1, 3)


def _midpoint_attributes(mesh: Mesh, lo: np.ndarray, hi: np.ndarray):
    """Positions, normals, uv sets and tangents of the midpoints of edges (lo, hi).

    Every formula is symmetric in the two endpoints, so duplicates of an edge (uv seams) get
    the same results however they are stored.
    """
    p = mesh.positions.astype(np.float64)
    pos = (p[lo] + p[hi]) * 0.5
    n_sum = mesh.normals[lo].astype(np.float64) + mesh.normals[hi]
    nrm, length = normalize(n_sum)
    flipped = length == 0.0  # opposite normals: no average direction, keep one of them
    nrm[flipped] = mesh.normals[lo[flipped]]
    uvs = tuple(((uv[lo].astype(np.float64) + uv[hi]) * 0.5).astype(np.float32)
                for uv in mesh.uvs)
    t_sum = mesh.tangents[lo, :3].astype(np.float64) + mesh.tangents[hi, :3]
    # Keep the Mesh invariant: the tangent lies in the tangent plane of the new normal.
    t_sum -= nrm * np.einsum("ij,ij->i", nrm, t_sum)[:, None]
    tan3, t_len = normalize(t_sum)
    tangents = basis_tangents(nrm)
    ok = t_len > 0.0
    tangents[ok, :3] = tan3[ok]
    tangents[:, 3] = np.where(mesh.tangents[lo, 3] + mesh.tangents[hi, 3] < 0.0, -1.0, 1.0)
    return pos.astype(np.float32), nrm.astype(np.float32), uvs, tangents


def _split(mesh: Mesh, lo, hi, corner_edge, marked) -> tuple[Mesh, np.ndarray]:
    """One refinement pass: a midpoint vertex on every marked edge and each triangle split by
    the pattern of its marked edges (module docstring). Returns the mesh of all vertices and
    the children, and the number of children per input triangle."""
    n_old = mesh.vertex_count
    mid = np.full(len(lo), -1, dtype=np.int64)
    mid[marked] = n_old + np.arange(int(marked.sum()))
    slots = np.concatenate([mesh.indices.astype(np.int64), mid[corner_edge]], axis=1)
    corner_marked = marked[corner_edge]
    mask = corner_marked @ np.array([1, 2, 4])
    variant = np.zeros(len(mask), dtype=np.int64)
    p = mesh.positions.astype(np.float64)
    for two, k in _PAIR_START.items():
        sel = np.flatnonzero(mask == two)
        if sel.size:
            tri = mesh.indices[sel]
            a, b, c = tri[:, k], tri[:, (k + 1) % 3], tri[:, (k + 2) % 3]
            len_k = np.einsum("ij,ij->i", p[b] - p[a], p[b] - p[a])
            len_next = np.einsum("ij,ij->i", p[c] - p[b], p[c] - p[b])
            variant[sel] = len_next > len_k

    counts = 1 + corner_marked.sum(axis=1)
    if np.all(mask == 7):
        indices = slots[:, _TEMPLATES[(7, 0)]].reshape(-1, 3)
    else:
        indices = np.empty((int(counts.sum()), 3), dtype=np.int64)
        start = np.cumsum(counts) - counts
        pattern = mask * 2 + variant
        for (m, v), template in _TEMPLATES.items():
            sel = np.flatnonzero(pattern == m * 2 + v)
            if sel.size:
                rows = start[sel, None] + np.arange(len(template))
                indices[rows] = slots[sel][:, template]

    pos, nrm, uvs, tan = _midpoint_attributes(mesh, lo[marked], hi[marked])
    return Mesh(positions=np.concatenate([mesh.positions, pos]),
                normals=np.concatenate([mesh.normals, nrm]),
                uvs=tuple(np.concatenate([old, new]) for old, new in zip(mesh.uvs, uvs)),
                tangents=np.concatenate([mesh.tangents, tan]),
                indices=indices.astype(np.int32)), counts


# ----------------------------------------------------------------------------- tessellation

def subdivide(mesh: Mesh, levels: int, max_triangles: int | None = None,
              key: str | None = None) -> Mesh:
    """``levels`` passes of flat midpoint subdivision: every triangle split into 4.

    New vertices are edge midpoints on the original triangles; normals are the renormalised
    mean of the endpoints', uv sets the mean, tangents the mean orthogonalised against the new
    normal. Triangles beside an edge share its midpoint vertex. Output triangle ``k`` comes
    from input triangle ``k // 4**levels``. Raises :class:`ResourceLimitError` (``key`` names
    the scene key) before allocating when the result would exceed ``max_triangles``.
    """
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 0:
        raise ValueError(f"subdivision levels must be an integer >= 0, got {levels!r}")
    if levels == 0 or mesh.triangle_count == 0:
        return mesh
    lo, hi, corner_edge = _edge_map(mesh.indices, mesh.vertex_count)
    # Each pass adds one vertex per edge, splits each edge in 2 and adds 3 edges per triangle.
    v, e, t = mesh.vertex_count, len(lo), mesh.triangle_count
    for _ in range(int(levels)):
        v, e, t = v + e, 2 * e + 3 * t, 4 * t
    _check_budget(t, v, len(mesh.uvs), max_triangles, f"subdivisions = {levels}", key)
    for level in range(int(levels)):
        if level:
            lo, hi, corner_edge = _edge_map(mesh.indices, mesh.vertex_count)
        mesh, _ = _split(mesh, lo, hi, corner_edge, np.ones(len(lo), dtype=bool))
    return mesh


def _outcodes(clip: np.ndarray) -> np.ndarray:
    """Bit per clip plane a homogeneous point (rows x, y, z, w) lies outside of: x and y beyond
    +-w, z < 0 (beyond far), z > w (nearer than near, which includes behind the camera)."""
    x, y, z, w = clip.T
    return ((x < -w) * 1 | (x > w) * 2 | (y < -w) * 4 | (y > w) * 8 | (z < 0.0) * 16
            | (z > w) * 32)


def _view_terms(positions: np.ndarray, clip_from_object: np.ndarray, width: int, height: int):
    """Per vertex: clip outcodes, whether it is in front of the near plane, and its pixel
    position (x, y; meaningful only in front)."""
    # Written out rather than ``p @ m[:, :3].T``: numpy's matmul with that transposed view
    # took 6x longer, and elementwise sums round the same on every machine.
    p = positions.astype(np.float64)
    m = clip_from_object
    clip = (p[:, 0:1] * m[:, 0] + p[:, 1:2] * m[:, 1]) + (p[:, 2:3] * m[:, 2] + m[:, 3])
    in_front = (clip[:, 2] <= clip[:, 3]) & (clip[:, 3] > 0.0)
    w = np.where(in_front, clip[:, 3], 1.0)
    sx = (clip[:, 0] / w * 0.5 + 0.5) * width
    sy = (0.5 - clip[:, 1] / w * 0.5) * height
    return _outcodes(clip), in_front, sx, sy


def subdivide_adaptive(mesh: Mesh, clip_from_object: np.ndarray, width: int, height: int,
                       max_edge_pixels: float, max_levels: int = DEFAULT_MAX_LEVELS,
                       max_triangles: int | None = None, key: str | None = None) -> Mesh:
    """Refine until every visible edge is at most ``max_edge_pixels`` long on a ``width`` x
    ``height`` image through ``clip_from_object``, or ``max_levels`` passes ran.

    Edge-marked bisection, crack-free across triangles of different refinement (module
    docstring). Raises :class:`ResourceLimitError` before a pass would exceed
    ``max_triangles``.
    """
    m = np.asarray(clip_from_object, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ValueError(f"clip_from_object must be a finite 4x4 matrix, got shape {m.shape}")
    if not (width >= 1 and height >= 1):
        raise ValueError(f"the image size must be positive, got {width} x {height}")
    if not (max_edge_pixels > 0.0 and np.isfinite(max_edge_pixels)):
        raise ValueError(f"max_edge_pixels must be a positive number, got {max_edge_pixels!r}")
    if isinstance(max_levels, bool) or not isinstance(max_levels, (int, np.integer)) \
            or max_levels < 0:
        raise ValueError(f"max_levels must be an integer >= 0, got {max_levels!r}")
    pos_id, n_pos = weld_positions(mesh.positions)
    limit_sq = float(max_edge_pixels) ** 2
    view = _view_terms(mesh.positions, m, width, height)
    # A triangle with no marked edge is final: an unmarked edge never becomes marked (its
    # length test is fixed and its neighbours' visibility can only drop as they split), so
    # each pass works on the children of the last pass only.
    done, done_root = [], []
    active = mesh
    root = np.arange(mesh.triangle_count)
    for _ in range(int(max_levels)):
        if active.triangle_count == 0:
            break
        lo, hi, corner_edge = _edge_map(active.indices, active.vertex_count)
        # Position edges: the decision unit shared by all duplicates of an edge.
        plo, phi = pos_id[lo], pos_id[hi]
        pkeys, edge_pe = np.unique(np.minimum(plo, phi) * n_pos + np.maximum(plo, phi),
                                   return_inverse=True)
        edge_pe = edge_pe.reshape(-1)
        n_pe = len(pkeys)

        code, in_front, sx, sy = view
        tri = active.indices
        tri_visible = (code[tri[:, 0]] & code[tri[:, 1]] & code[tri[:, 2]]) == 0
        visible = np.bincount(edge_pe[corner_edge].reshape(-1),
                              weights=np.repeat(tri_visible, 3), minlength=n_pe) > 0
        measurable = in_front[lo] & in_front[hi]
        length_sq = (sx[lo] - sx[hi]) ** 2 + (sy[lo] - sy[hi]) ** 2
        long_edge = ~measurable | (length_sq > limit_sq)
        # Duplicates' endpoints agree to a few float32 steps: any one of them decides.
        long_pe = np.zeros(n_pe, dtype=bool)
        long_pe[edge_pe] = long_edge
        split_pe = long_pe & visible
        if not split_pe.any():
            break
        marked = split_pe[edge_pe]
        corner_marked = marked[corner_edge]
        split_tri = corner_marked.any(axis=1)

        n_done = sum(len(d) for d in done) + int((~split_tri).sum())
        n_new_tris = n_done + int(split_tri.sum()) + int(corner_marked.sum())
        n_new_verts = active.vertex_count + int(marked.sum())
        _check_budget(n_new_tris, n_new_verts, len(mesh.uvs), max_triangles,
                      f"max_edge_pixels = {max_edge_pixels}", key)
        done.append(active.indices[~split_tri])
        done_root.append(root[~split_tri])
        parents = Mesh(active.positions, active.normals, active.uvs, active.tangents,
                       np.ascontiguousarray(active.indices[split_tri]))
        n_old = active.vertex_count
        active, counts = _split(parents, lo, hi, corner_edge[split_tri], marked)
        root = np.repeat(root[split_tri], counts)
        view = tuple(np.concatenate([a, b]) for a, b in
                     zip(view, _view_terms(active.positions[n_old:], m, width, height)))
        rank = np.cumsum(split_pe) - 1
        pos_id = np.concatenate([pos_id, n_pos + rank[edge_pe[marked]]])
        n_pos += int(split_pe.sum())
    if not done:
        return active
    # Children contiguous, in the order of their source triangles.
    order = np.argsort(np.concatenate(done_root + [root]), kind="stable")
    indices = np.concatenate(done + [active.indices])[order]
    return Mesh(active.positions, active.normals, active.uvs, active.tangents, indices)


# ------------------------------------------------------------------- prediction (the plan)

@dataclass(frozen=True)
class TessellationEstimate:
    """What tessellating one mesh will make, known before it runs (for the plan's budget).

    ``exact``: uniform subdivision, whose counts follow from the mesh's vertex, edge and
    triangle counts. Adaptive tessellation is simulated (:func:`predict_tessellation`):
    ``lower_bound`` is then a count the real tessellation cannot stay below, and
    ``triangles`` the estimate (equal to ``lower_bound`` unless the simulation stopped early).
    """

    triangles: int
    vertices: int
    bytes: int
    lower_bound: int
    exact: bool


def _uniform_counts(mesh: Mesh, levels: int) -> tuple[int, int]:
    """(triangles, vertices) after ``levels`` 1-to-4 passes: each pass adds a vertex per edge,
    splits each edge in 2 and adds 3 edges per triangle."""
    e = len(_edge_map(mesh.indices, mesh.vertex_count)[0]) if mesh.triangle_count else 0
    v, t = mesh.vertex_count, mesh.triangle_count
    for _ in range(int(levels)):
        v, e, t = v + e, 2 * e + 3 * t, 4 * t
    return t, v


def predict_tessellation(mesh: Mesh, subdivisions: int | None = None,
                         max_edge_pixels: float | None = None,
                         clip_from_object: np.ndarray | None = None, width: int | None = None,
                         height: int | None = None, max_levels: int = DEFAULT_MAX_LEVELS,
                         stop_above: int | None = None,
                         max_simulated: int = 1 << 18) -> TessellationEstimate:
    """Triangles, vertices and bytes :func:`displace_mesh` will make, without tessellating.

    Uniform ``subdivisions``: exact. Adaptive ``max_edge_pixels``: the refinement is simulated
    triangle by triangle on corner positions only (no uvs, normals, welds or edge maps), with
    the same midpoints, pixel lengths and split patterns as :func:`subdivide_adaptive`. The
    one difference: the real pass also splits an invisible triangle's edge when a visible
    neighbour shares it, which the simulation (each triangle on its own) does not, so its
    count is a lower bound, exact unless such edges exist along the frustum's sides. The
    simulation stops once its running count exceeds ``stop_above`` (the answer is then "too
    many") or it holds more than ``max_simulated`` triangles; it then estimates each remaining
    triangle as ``4**k`` children, k the passes its longest edge needs, and ``lower_bound``
    keeps the count reached. An adaptive estimate's vertex count comes from Euler's formula
    (:func:`_vertices_after_refinement`).
    """
    uv_sets = len(mesh.uvs)
    if subdivisions is not None and max_edge_pixels is not None:
        raise ValueError("give one of subdivisions and max_edge_pixels, not both")
    if max_edge_pixels is None:
        t, v = _uniform_counts(mesh, subdivisions or 0)
        return TessellationEstimate(t, v, tessellation_bytes(v, t, uv_sets), t, True)
    if clip_from_object is None or width is None or height is None:
        raise ValueError("max_edge_pixels needs clip_from_object, width and height")
    m = np.asarray(clip_from_object, dtype=np.float64)
    limit_sq = float(max_edge_pixels) ** 2
    tri = mesh.positions[mesh.indices]  # float32 (T, 3 corners, 3), as the real pass stores
    done = 0
    capped = False
    for level in range(int(max_levels)):
        if len(tri) == 0:
            break
        code, in_front, sx, sy = (a.reshape(-1, 3) for a in
                                  _view_terms(tri.reshape(-1, 3), m, width, height))
        visible = (code[:, 0] & code[:, 1] & code[:, 2]) == 0
        nxt = [1, 2, 0]
        measurable = in_front & in_front[:, nxt]
        length_sq = (sx - sx[:, nxt]) ** 2 + (sy - sy[:, nxt]) ** 2  # edge k: corner k -> k+1
        marked = (~measurable | (length_sq > limit_sq)) & visible[:, None]
        split = marked.any(axis=1)
        done += int((~split).sum())
        tri, marked = tri[split], marked[split]
        if len(tri) == 0:
            break
        tri = _split_corners(tri, marked)
        if stop_above is not None and done + len(tri) > stop_above:
            capped = True
            break
        if len(tri) > max_simulated and level + 1 < max_levels:
            capped = True
            break
    lower = done + len(tri)
    estimate = lower
    if capped and len(tri):
        remaining = int(max_levels) - level - 1
        code, in_front, sx, sy = (a.reshape(-1, 3) for a in
                                  _view_terms(tri.reshape(-1, 3), m, width, height))
        visible = (code[:, 0] & code[:, 1] & code[:, 2]) == 0
        nxt = [1, 2, 0]
        longest = np.sqrt(((sx - sx[:, nxt]) ** 2 + (sy - sy[:, nxt]) ** 2).max(axis=1))
        with np.errstate(divide="ignore"):
            k = np.ceil(np.log2(np.maximum(longest, 1e-300) / float(max_edge_pixels)))
        k = np.where(in_front.all(axis=1), np.clip(k, 0, remaining), remaining)
        k = np.where(visible, k, 0).astype(np.int64)
        estimate = done + int(np.sum(4.0 ** k))
    vertices = _vertices_after_refinement(mesh, estimate)
    return TessellationEstimate(estimate, vertices, tessellation_bytes(vertices, estimate,
                                                                       uv_sets), lower, False)


def _vertices_after_refinement(mesh: Mesh, triangles: int) -> int:
    """Vertex count of a refinement of ``mesh`` to ``triangles`` triangles, from Euler's
    formula (edges by vertex index, so uv seams count as boundaries): midpoint refinement
    keeps V - E + T = chi and 3T + B = 2E, so V = chi + T/2 + B/2, with the boundary edges B
    assumed to grow as sqrt(T) (exact for uniform refinement)."""
    t0 = mesh.triangle_count
    if t0 == 0:
        return mesh.vertex_count
    a = mesh.indices.astype(np.int64)
    b = np.roll(a, -1, axis=1)
    n = mesh.vertex_count
    _, uses = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_counts=True)
    used = len(np.unique(a))
    chi = used - len(uses) + t0
    boundary = int(np.sum(uses == 1)) * np.sqrt(triangles / t0)
    return int(round(mesh.vertex_count - used + chi + triangles / 2 + boundary / 2))


def _split_corners(tri: np.ndarray, marked: np.ndarray) -> np.ndarray:
    """Children corner positions (float32 (n, 3, 3)) of triangles ``tri`` split by their
    marked edges, with the templates and the two-edge variant rule of :func:`_split`."""
    p = tri.astype(np.float64)
    mids = ((p + p[:, [1, 2, 0]]) * 0.5).astype(np.float32)  # m_k on edge (v_k, v_k+1)
    slots = np.concatenate([tri, mids], axis=1)  # (T, 6, 3)
    mask = marked @ np.array([1, 2, 4])
    variant = np.zeros(len(mask), dtype=np.int64)
    for two, k in _PAIR_START.items():
        sel = np.flatnonzero(mask == two)
        if sel.size:
            a, b, c = p[sel, k], p[sel, (k + 1) % 3], p[sel, (k + 2) % 3]
            len_k = np.einsum("ij,ij->i", b - a, b - a)
            len_next = np.einsum("ij,ij->i", c - b, c - b)
            variant[sel] = len_next > len_k
    pattern = mask * 2 + variant
    parts = []
    for (mk, v), template in _TEMPLATES.items():
        sel = np.flatnonzero(pattern == mk * 2 + v)
        if sel.size:
            parts.append(slots[sel][:, template].reshape(-1, 3, 3))
    return np.concatenate(parts) if parts else np.zeros((0, 3, 3), np.float32)


# ----------------------------------------------------------------------------- displacement

def _position_normals(mesh: Mesh, pos_id: np.ndarray, n_pos: int) -> np.ndarray:
    """One unit normal per position (float64 (n_pos, 3)): the mean of the normals of the
    vertices there, each corner weighted by its triangle's area times its angle (the weights
    of ``compute_normals``). A position used by no triangle of non-zero area takes the plain
    mean; a zero mean gives +y."""
    idx, _, _, face, angles = _triangle_frames(mesh.positions, mesh.indices)
    weight = angles * np.sqrt(_dot(face, face))  # (3 corners, M)
    nrm = np.ascontiguousarray(mesh.normals.astype(np.float64).T)
    corner_normals = nrm[:, idx] * weight[None]  # (3 components, 3 corners, M)
    acc = _scatter_add(pos_id[idx], corner_normals, n_pos)
    total = np.bincount(pos_id[idx].reshape(-1), weights=weight.reshape(-1), minlength=n_pos)
    unused = total == 0.0
    if unused.any():
        plain = _scatter_add(pos_id[None], nrm[:, None, :], n_pos)
        acc[unused] = plain[unused]
    unit, length = normalize(acc)
    unit[length == 0.0] = (0.0, 1.0, 0.0)
    return unit


def displace(mesh: Mesh, height: np.ndarray, scale: float, midlevel: float) -> Mesh:
    """Move each vertex by ``scale * (h - midlevel)`` along its position's displacement normal
    and rebuild smooth normals and tangents (from uv0) of the displaced surface.

    ``height`` (N,) is per vertex; vertices at one welded position use the mean of their
    heights and one normal (module docstring) and end at bitwise-equal positions. The new
    normals are computed on the mesh welded by original position, so seams stay smooth. uv
    sets and indices are kept.
    """
    h = np.asarray(height, dtype=np.float64).reshape(-1)
    if h.shape[0] != mesh.vertex_count:
        raise ValueError(f"height has {h.shape[0]} values for {mesh.vertex_count} vertices")
    if not (np.isfinite(scale) and np.isfinite(midlevel)):
        raise ValueError(f"scale and midlevel must be finite, got {scale!r}, {midlevel!r}")
    pos_id, n_pos = weld_positions(mesh.positions)
    count = np.bincount(pos_id, minlength=n_pos)
    h_pos = np.bincount(pos_id, weights=h, minlength=n_pos) / count
    n_disp = _position_normals(mesh, pos_id, n_pos)
    p_pos = np.zeros((n_pos, 3))
    p_pos[pos_id] = mesh.positions  # duplicates agree to the weld grid: any one lands
    p_pos = (p_pos + (float(scale) * (h_pos - float(midlevel)))[:, None] * n_disp)
    p_pos = p_pos.astype(np.float32)
    welded = pos_id[mesh.indices].astype(np.int32)
    positions = p_pos[pos_id]
    normals = compute_normals(p_pos, welded)[pos_id]
    tangents = compute_tangents(positions, normals, mesh.uvs[0] if mesh.uvs else None,
                                mesh.indices)
    return Mesh(positions=positions, normals=normals, uvs=mesh.uvs, tangents=tangents,
                indices=mesh.indices)


def sample_height(texture_table, t: int, uv: np.ndarray) -> np.ndarray:
    """First channel of texture ``t`` at ``uv`` (N, 2) as float32 (N,).

    The texture's own filter with a zero footprint: bilinear on level 0 for every filter but
    ``nearest``. Texels are used as stored: the table must hold the height texture without
    sRGB decoding (heights are data).
    """
    if not 0 <= int(t) < len(texture_table):
        raise ValueError(f"texture row {t} is not in the table ({len(texture_table)} textures)")
    uv = np.ascontiguousarray(uv, dtype=np.float32)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv must be (N, 2), got {uv.shape}")
    from ..textures.sampling import sample_many  # numba: imported only when sampling

    out = np.empty((uv.shape[0], 4), dtype=np.float32)
    sample_many(texture_table.data, texture_table.info, int(t), uv, out)
    return out[:, 0].copy()


def displace_mesh(mesh: Mesh, table, t: int, scale: float, midlevel: float,
                  subdivisions: int | None = None, max_edge_pixels: float | None = None,
                  clip_from_object: np.ndarray | None = None, width: int | None = None,
                  height: int | None = None, max_triangles: int = DEFAULT_MAX_TRIANGLES,
                  max_levels: int = DEFAULT_MAX_LEVELS, uv_set: int = 0,
                  key: str | None = None) -> Mesh:
    """Tessellate ``mesh`` (``subdivisions`` uniform levels, or adaptively to
    ``max_edge_pixels`` in the view ``clip_from_object`` of a ``width`` x ``height`` image;
    neither: the vertices as they are), sample texture row ``t`` of ``table`` at uv set
    ``uv_set`` and displace by ``scale * (texel - midlevel)``.

    Raises :class:`ResourceLimitError` (naming ``key``, the scene key of the displacement)
    before allocating a tessellation over ``max_triangles``, and :class:`SceneError` for a mesh
    without that uv set.
    """
    if subdivisions is not None and max_edge_pixels is not None:
        raise ValueError("give one of subdivisions and max_edge_pixels, not both")
    if not 0 <= uv_set < len(mesh.uvs):
        raise SceneError(f"displacement reads uv set {uv_set}, but the mesh has "
                         f"{len(mesh.uvs)} uv set(s)", key=key)
    if max_edge_pixels is not None:
        if clip_from_object is None or width is None or height is None:
            raise ValueError("max_edge_pixels needs clip_from_object, width and height")
        mesh = subdivide_adaptive(mesh, clip_from_object, width, height, max_edge_pixels,
                                  max_levels, max_triangles, key)
    elif subdivisions:
        mesh = subdivide(mesh, subdivisions, max_triangles, key)
    else:
        _check_budget(mesh.triangle_count, mesh.vertex_count, len(mesh.uvs), max_triangles,
                      "displacement", key)
    heights = sample_height(table, t, mesh.uvs[uv_set])
    return displace(mesh, heights, scale, midlevel)
