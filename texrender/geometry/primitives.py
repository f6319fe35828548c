"""Built-in meshes, in object space (y up, centred at the origin).

Every mesh has outward unit normals, counter-clockwise front faces, uv0 in [0, 1] and analytic
tangents: ``t`` = unit dP/du, handedness ``w = +1`` (each parametrisation is laid out so that
``cross(n, t)`` points along +v, i.e. a triangle that is counter-clockwise in uv is front-facing).

Conventions (``phi = 2 pi u``):

=========  ==============================================================================
plane      xz plane at y = 0, normal +y; u grows with +x, v with -z (uv (0, 0) at
           (-x/2, +z/2)), so a camera at +z looking down -z sees the texture upright.
           uv1 = uv0 * size: the same layout in world units, for tiling.
cube       24 vertices (hard edges); each face's uv0 covers [0, 1]^2 upright (sides: v up;
           top: as the plane; bottom: u = +x, v = +z). uv1 is a cross atlas on a 4 x 3 grid:
           middle row -x, +z, +x, -z; +y above and -y below +z.
sphere     longitude: p = rho * (-sin phi, ., -cos phi), so u = 0.5 + atan2(x, z) / (2 pi):
           the seam (u = 0 and 1, duplicated) is at -z, u = 0.5 faces +z and u grows eastward
           seen from outside; v = 0 at the south pole (-y), 1 at the north pole. Each pole
           has one vertex per column, at u = the column centre.
cylinder   axis y from -h/2 to +h/2, sides as the sphere's longitude with v = up; separate
           cap vertices with planar uv (top as the plane seen from +y, bottom as the cube's
           -y face).
cone       base (radius r) at -h/2, apex at +h/2; sides as the cylinder with one apex vertex
           per column (normals and uv well defined there); capped base.
torus      in the xz plane, tube centre at distance ``radius``; u around the y axis as the
           sphere; v around the tube: 0 at the inner equator (the seam, least visible),
           0.25 underneath, 0.5 at the outer equator, 0.75 on top.
=========  ==============================================================================

No built-in produces degenerate triangles: poles and the apex use one vertex per column, and
the caps are fans around a centre vertex.
"""

from __future__ import annotations

import numpy as np

from ..errors import ResourceLimitError, SceneError
from ..scene.model import MESH_TYPES, Object
from .mesh import Mesh

DEFAULT_SEGMENTS = {"plane": (1, 1), "sphere": (64, 32), "torus": (64, 32),
                    "cylinder": (64, 1), "cone": (64, 1)}
MIN_SEGMENTS = {"plane": (1, 1), "sphere": (3, 2), "torus": (3, 3),
                "cylinder": (3, 1), "cone": (3, 1)}
# 2^24 triangles are ~0.7 GB of vertex and index data: beyond that a typo, not a scene.
MAX_PRIMITIVE_TRIANGLES = 1 << 24


def _mesh(positions, normals, uvs, tangents, indices) -> Mesh:
    return Mesh(positions=np.ascontiguousarray(positions, dtype=np.float32),
                normals=np.ascontiguousarray(normals, dtype=np.float32),
                uvs=tuple(np.ascontiguousarray(uv, dtype=np.float32) for uv in uvs),
                tangents=np.ascontiguousarray(tangents, dtype=np.float32),
                indices=np.ascontiguousarray(indices, dtype=np.int32))


def _tangents(t: np.ndarray) -> np.ndarray:
    return np.concatenate([t, np.ones((t.shape[0], 1))], axis=1)


def _grid_indices(cols: int, rows: int, offset: int = 0) -> np.ndarray:
    """Two ccw (in uv) triangles per cell of a (cols + 1) x (rows + 1) row-major vertex grid."""
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    a = (offset + j * (cols + 1) + i).reshape(-1)
    b, c, d = a + 1, a + cols + 2, a + cols + 1
    return np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], 1).reshape(-1, 3)


def _longitude(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward radial direction and eastward (d/du) direction at longitude u, (n, 3) each."""
    phi = 2.0 * np.pi * u
    zero = np.zeros_like(phi)
    radial = np.stack([-np.sin(phi), zero, -np.cos(phi)], 1)
    east = np.stack([-np.cos(phi), zero, np.sin(phi)], 1)
    return radial, east


def plane_mesh(size=(2.0, 2.0), segments=(1, 1)) -> Mesh:
    sx, sz = size
    nx, nz = segments
    u, v = np.meshgrid(np.arange(nx + 1) / nx, np.arange(nz + 1) / nz)
    u, v = u.reshape(-1), v.reshape(-1)
    n = u.size
    pos = np.stack([(u - 0.5) * sx, np.zeros(n), (0.5 - v) * sz], 1)
    uv0 = np.stack([u, v], 1)
    return _mesh(pos, np.tile([0.0, 1.0, 0.0], (n, 1)), (uv0, uv0 * (sx, sz)),
                 np.tile([1.0, 0.0, 0.0, 1.0], (n, 1)), _grid_indices(nx, nz))


# (normal, tangent = +u, bitangent = +v) per face, cross(t, b) = n; atlas cell (column, row).
_CUBE_FACES = (
    ((1, 0, 0), (0, 0, -1), (0, 1, 0), (2, 1)),
    ((-1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1)),
    ((0, 1, 0), (1, 0, 0), (0, 0, -1), (1, 2)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1), (1, 0)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 1)),
    ((0, 0, -1), (-1, 0, 0), (0, 1, 0), (3, 1)),
)


def cube_mesh(size=(1.0, 1.0, 1.0)) -> Mesh:
    half = np.asarray(size, dtype=np.float64) / 2.0
    corner_uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pos, nrm, uv0, uv1, tan, idx = [], [], [], [], [], []
    for f, (n, t, b, cell) in enumerate(_CUBE_FACES):
        n, t, b = (np.asarray(x, dtype=np.float64) for x in (n, t, b))
        s = 2.0 * corner_uv - 1.0
        pos.append((n + s[:, :1] * t + s[:, 1:] * b) * half)
        nrm.append(np.tile(n, (4, 1)))
        tan.append(np.tile(np.append(t, 1.0), (4, 1)))
        uv0.append(corner_uv)
        uv1.append((corner_uv + cell) / (4.0, 3.0))
        idx.append(np.array([[0, 1, 2], [0, 2, 3]]) + 4 * f)
    return _mesh(np.concatenate(pos), np.concatenate(nrm),
                 (np.concatenate(uv0), np.concatenate(uv1)), np.concatenate(tan),
                 np.concatenate(idx))


def _column_centres(around: int) -> np.ndarray:
    return (np.arange(around) + 0.5) / around


def sphere_mesh(radius=1.0, segments=(64, 32)) -> Mesh:
    na, nl = segments
    # South pole row, nl - 1 interior rings of na + 1 vertices (seam duplicated), north pole row.
    ring_u, ring_v = np.meshgrid(np.arange(na + 1) / na, np.arange(1, nl) / nl)
    pole_u = _column_centres(na)
    u = np.concatenate([pole_u, ring_u.reshape(-1), pole_u])
    v = np.concatenate([np.zeros(na), ring_v.reshape(-1), np.ones(na)])
    radial, east = _longitude(u)
    theta = np.pi * v
    nrm = radial * np.sin(theta)[:, None]
    nrm[:, 1] = -np.cos(theta)
    nrm[:na] = (0.0, -1.0, 0.0)  # exact poles, not sin(pi) ~ 1e-16
    nrm[-na:] = (0.0, 1.0, 0.0)

    cols = np.arange(na)
    first = na
    last = na + (nl - 2) * (na + 1)
    north = na + (nl - 1) * (na + 1)
    south_tris = np.stack([cols, first + cols + 1, first + cols], 1)
    north_tris = np.stack([last + cols, last + cols + 1, north + cols], 1)
    idx = np.concatenate([south_tris, _grid_indices(na, nl - 2, first), north_tris])
    return _mesh(radius * nrm, nrm, (np.stack([u, v], 1),), _tangents(east), idx)


def _disk(radius: float, y: float, around: int, top: bool, offset: int):
    """A cap: centre vertex + ring, planar uv seen from outside, fan ccw from outside."""
    u_ring = np.arange(around) / around
    radial, _ = _longitude(u_ring)
    pos = np.concatenate([[[0.0, y, 0.0]], radius * radial + (0.0, y, 0.0)])
    # Top: u = +x, v = -z (as the plane); bottom: u = +x, v = +z (as the cube's -y face).
    vsign = -1.0 if top else 1.0
    uv = np.stack([0.5 + pos[:, 0] / (2 * radius), 0.5 + vsign * pos[:, 2] / (2 * radius)], 1)
    n = around + 1
    nrm = np.tile([0.0, 1.0 if top else -1.0, 0.0], (n, 1))
    tan = np.tile([1.0, 0.0, 0.0, 1.0], (n, 1))
    ring = 1 + np.arange(around)
    nxt = 1 + (np.arange(around) + 1) % around
    centre = np.zeros(around, dtype=np.int64)
    idx = np.stack([centre, ring, nxt] if top else [centre, nxt, ring], 1) + offset
    return pos, nrm, uv, tan, idx


def _concat(parts) -> Mesh:
    pos, nrm, uv, tan, idx = (np.concatenate(x) for x in zip(*parts))
    return _mesh(pos, nrm, (uv,), tan, idx)


def cylinder_mesh(radius=1.0, height=2.0, segments=(64, 1)) -> Mesh:
    na, nl = segments
    u, v = np.meshgrid(np.arange(na + 1) / na, np.arange(nl + 1) / nl)
    u, v = u.reshape(-1), v.reshape(-1)
    radial, east = _longitude(u)
    pos = radius * radial
    pos[:, 1] = (v - 0.5) * height
    side = (pos, radial, np.stack([u, v], 1), _tangents(east), _grid_indices(na, nl))
    n_side = u.size
    bottom = _disk(radius, -height / 2, na, False, n_side)
    top = _disk(radius, height / 2, na, True, n_side + na + 1)
    return _concat([side, bottom, top])


def cone_mesh(radius=1.0, height=2.0, segments=(64, 1)) -> Mesh:
    na, nl = segments
    ring_u, ring_v = np.meshgrid(np.arange(na + 1) / na, np.arange(nl) / nl)
    u = np.concatenate([ring_u.reshape(-1), _column_centres(na)])
    v = np.concatenate([ring_v.reshape(-1), np.ones(na)])
    radial, east = _longitude(u)
    pos = radius * (1.0 - v)[:, None] * radial
    pos[:, 1] = (v - 0.5) * height
    # The side is the zero set of |p_xz| - r (h/2 - y) / h; its gradient is radial + (r/h) y.
    nrm = height * radial
    nrm[:, 1] = radius
    nrm /= np.hypot(height, radius)
    last = (nl - 1) * (na + 1)
    apex = nl * (na + 1)
    cols = np.arange(na)
    idx = np.concatenate([_grid_indices(na, nl - 1),
                          np.stack([last + cols, last + cols + 1, apex + cols], 1)])
    side = (pos, nrm, np.stack([u, v], 1), _tangents(east), idx)
    return _concat([side, _disk(radius, -height / 2, na, False, u.size)])


def torus_mesh(radius=1.0, minor_radius=0.25, segments=(64, 32)) -> Mesh:
    na, nl = segments
    u, v = np.meshgrid(np.arange(na + 1) / na, np.arange(nl + 1) / nl)
    u, v = u.reshape(-1), v.reshape(-1)
    radial, east = _longitude(u)
    psi = np.pi + 2.0 * np.pi * v  # angle from the outer equator, upwards; v = 0 inside
    nrm = radial * np.cos(psi)[:, None]
    nrm[:, 1] = np.sin(psi)
    pos = radius * radial + minor_radius * nrm
    return _mesh(pos, nrm, (np.stack([u, v], 1),), _tangents(east), _grid_indices(na, nl))


def _size(obj: Object, key: str, lengths: tuple[int, ...], default) -> tuple[float, ...]:
    if obj.size is None:
        return default
    if len(obj.size) == 1:
        return tuple(obj.size) * len(default)
    if len(obj.size) not in lengths:
        raise SceneError(f"{obj.mesh} size must be one number or {len(default)} numbers, "
                         f"got {len(obj.size)}", key=f"{key}.size")
    return tuple(obj.size)


def _segments(obj: Object, key: str) -> tuple[int, int]:
    seg = DEFAULT_SEGMENTS[obj.mesh] if obj.segments is None else tuple(obj.segments)
    low = MIN_SEGMENTS[obj.mesh]
    if len(seg) != 2 or seg[0] < low[0] or seg[1] < low[1]:
        raise SceneError(f"{obj.mesh} segments must be [around, along] with at least "
                         f"{list(low)}, got {list(seg)}", key=f"{key}.segments")
    if 2 * seg[0] * seg[1] > MAX_PRIMITIVE_TRIANGLES:
        triangles = 2 * seg[0] * seg[1]
        # A grid of (a + 1) x (b + 1) vertices: float32 position, normal, uv, tangent (48 bytes)
        # and 12 bytes of int32 indices per triangle.
        need = (seg[0] + 1) * (seg[1] + 1) * 48 + triangles * 12
        raise ResourceLimitError(f"{obj.mesh} segments {list(seg)} would make {triangles} "
                                 f"triangles, about {need / 2**30:.1f} GiB of vertex and index "
                                 f"data (limit {MAX_PRIMITIVE_TRIANGLES} triangles)",
                                 key=f"{key}.segments")
    return seg


def build_primitive(obj: Object, key: str | None = None) -> Mesh:
    """The built-in mesh ``obj.mesh`` with the object's size parameters (object space).

    ``key`` is the object's key path for error messages (default ``obj.name``).
    """
    key = key or obj.name or "object"
    if obj.mesh not in MESH_TYPES:
        raise SceneError(f"unknown mesh {obj.mesh!r}; choose one of {', '.join(MESH_TYPES)}",
                         key=f"{key}.mesh")
    radius = 1.0 if obj.radius is None else float(obj.radius)
    height = 2.0 if obj.height is None else float(obj.height)
    if obj.mesh == "plane":
        return plane_mesh(_size(obj, key, (2,), (2.0, 2.0)), _segments(obj, key))
    if obj.mesh == "cube":
        return cube_mesh(_size(obj, key, (3,), (1.0, 1.0, 1.0)))
    if obj.mesh == "sphere":
        return sphere_mesh(radius, _segments(obj, key))
    if obj.mesh == "cylinder":
        return cylinder_mesh(radius, height, _segments(obj, key))
    if obj.mesh == "cone":
        return cone_mesh(radius, height, _segments(obj, key))
    minor = 0.25 if obj.minor_radius is None else float(obj.minor_radius)
    if minor >= radius:
        raise SceneError(f"torus minor_radius ({minor}) must be smaller than radius "
                         f"({radius}), or the tube passes through the axis",
                         key=f"{key}.minor_radius")
    return torus_mesh(radius, minor, _segments(obj, key))
