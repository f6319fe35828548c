"""The scene's objects as one set of world-space vertex and triangle arrays.

Every object is built (built-in mesh) or loaded (file, once per path), transformed to world
space and appended; triangles index the concatenated vertices and carry their object and
material. ``material_names`` is the scene's materials in definition order, so
``scene.materials[material_names[tri_material[t]]]`` is triangle t's material (the loader has
given every object one).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..errors import ResourceLimitError, SceneError
from ..scene.model import Scene
from .mesh import Mesh
from .meshfile import load_mesh_file
from .primitives import build_primitive
from .transform import transform_mesh, world_from_object


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """All objects concatenated, in world space."""

    positions: np.ndarray  # float32 (V, 3)
    normals: np.ndarray  # float32 (V, 3)
    uvs: np.ndarray  # float32 (K, V, 2), K = max uv-set count (>= 1); missing sets are 0
    uv_set_count: np.ndarray  # int32 (n_objects,)
    tangents: np.ndarray  # float32 (V, 4)
    indices: np.ndarray  # int32 (T, 3)
    tri_object: np.ndarray  # int32 (T,)
    tri_material: np.ndarray  # int32 (T,) index into material_names
    material_names: tuple[str, ...]
    object_names: tuple[str, ...]
    object_cull: np.ndarray  # uint8 (n_objects,) 1 = cull back faces
    bounds: np.ndarray  # float64 (2, 3) world AABB [min, max] (zeros if empty)
    triangle_count: int
    vertex_count: int

    def memory_bytes(self) -> int:
        """Bytes held by the arrays."""
        return sum(getattr(self, f.name).nbytes for f in fields(self)
                   if isinstance(getattr(self, f.name), np.ndarray))


def _checked_world_from_object(obj, key: str) -> np.ndarray:
    m = world_from_object(obj)
    where = f"{key}.matrix" if obj.matrix is not None else f"{key}.scale"
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise SceneError("the transform must be a finite 4x4 matrix", key=where)
    if obj.matrix is not None and not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise SceneError(f"the matrix must be affine (last row [0, 0, 0, 1]), got "
                         f"{m[3].tolist()}", key=where)
    lin = m[:3, :3]
    # A determinant below 1e-12 of the column lengths' product is singular to float64 rounding.
    if not abs(np.linalg.det(lin)) > 1e-12 * np.prod(np.linalg.norm(lin, axis=0)):
        raise SceneError("the transform is singular (flattens the object); normals would be "
                         "undefined", key=where)
    return m


def object_world_mesh(scene: Scene, i: int, cache: dict | None = None) -> Mesh:
    """Object ``i`` of the scene as a world-space mesh, before any displacement; ``cache``
    (path -> Mesh) shares mesh files between objects."""
    obj = scene.objects[i]
    key = f"objects[{i}]"
    if (obj.mesh is None) == (obj.file is None):
        raise SceneError("give exactly one of 'mesh' and 'file'", key=key)
    if obj.material not in scene.materials:
        known = ", ".join(repr(m) for m in scene.materials) or "none defined"
        raise SceneError(f"unknown material {obj.material!r} (known: {known})",
                         key=f"{key}.material")
    if obj.mesh is not None:
        mesh = build_primitive(obj, key)
    else:
        cache = {} if cache is None else cache
        if obj.file not in cache:
            try:
                cache[obj.file] = load_mesh_file(obj.file)
            except SceneError as e:
                raise type(e)(e.message, file=e.file, key=f"{key}.file", line=e.line,
                              column=e.column) from None
        mesh = cache[obj.file]
    return transform_mesh(mesh, _checked_world_from_object(obj, key))


def build_scene_geometry(scene: Scene, modify=None) -> SceneGeometry:
    """World-space geometry of all objects; mesh files are loaded once per path.

    ``modify(index, obj, world_mesh) -> Mesh``, when given, may replace an object's
    world-space mesh (the pipeline tessellates and displaces objects that need it).
    """
    material_names = list(scene.materials)
    material_index = {name: i for i, name in enumerate(material_names)}
    cache: dict[Path, Mesh] = {}
    meshes: list[Mesh] = []
    tri_material = []
    for i, obj in enumerate(scene.objects):
        world = object_world_mesh(scene, i, cache)
        if modify is not None:
            world = modify(i, obj, world)
        meshes.append(world)
        tri_material.append(material_index[obj.material])

    counts_v = np.array([m.vertex_count for m in meshes], dtype=np.int64)
    counts_t = np.array([m.triangle_count for m in meshes], dtype=np.int64)
    n_vertices = int(counts_v.sum())
    if n_vertices > np.iinfo(np.int32).max:
        raise ResourceLimitError(f"the scene has {n_vertices} vertices; int32 indices hold "
                                 f"at most {np.iinfo(np.int32).max}")
    offsets = np.cumsum(counts_v) - counts_v
    uv_set_count = np.array([len(m.uvs) for m in meshes], dtype=np.int32)
    k = max(1, int(uv_set_count.max(initial=0)))
    uvs = np.zeros((k, n_vertices, 2), dtype=np.float32)
    for m, start in zip(meshes, offsets):
        for s, uv in enumerate(m.uvs):
            uvs[s, start:start + m.vertex_count] = uv

    def cat(parts, width, dtype):
        return (np.concatenate(parts).astype(dtype, copy=False) if parts
                else np.zeros((0, width), dtype=dtype))

    positions = cat([m.positions for m in meshes], 3, np.float32)
    indices = cat([m.indices + np.int32(o) for m, o in zip(meshes, offsets)], 3, np.int32)
    n_objects = len(meshes)
    bounds = (np.stack([positions.min(axis=0), positions.max(axis=0)]).astype(np.float64)
              if n_vertices else np.zeros((2, 3)))
    return SceneGeometry(
        positions=positions,
        normals=cat([m.normals for m in meshes], 3, np.float32),
        uvs=uvs,
        uv_set_count=uv_set_count,
        tangents=cat([m.tangents for m in meshes], 4, np.float32),
        indices=indices,
        tri_object=np.repeat(np.arange(n_objects, dtype=np.int32), counts_t),
        tri_material=np.repeat(np.array(tri_material, dtype=np.int32), counts_t),
        material_names=tuple(material_names),
        object_names=tuple(obj.name or f"objects[{i}]" for i, obj in enumerate(scene.objects)),
        object_cull=np.array([obj.cull_backfaces for obj in scene.objects], dtype=np.uint8),
        bounds=bounds,
        triangle_count=int(counts_t.sum()),
        vertex_count=n_vertices,
    )
