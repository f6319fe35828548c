"""The shading kernel's argument groups, as named records.

Each is a NamedTuple of arrays (numba types it as a tuple: fields by name in kernel code, no
cost at run time). The pipeline builds them (texrender.pipeline), the compile worker builds
empty ones of the same types (shading.precompile), and kernel.shade_rows and its helpers read
``geom.indices`` rather than ``geom[3]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Geometry(NamedTuple):
    """The scene's triangles (texrender.geometry.SceneGeometry, concatenated)."""
    positions: np.ndarray     # float32 (V, 3)
    normals: np.ndarray       # float32 (V, 3) unit vertex normals
    uvs: np.ndarray           # float32 (K, V, 2): K uv sets
    indices: np.ndarray       # int32 (T, 3)
    tri_material: np.ndarray  # int32 (T,): row of the material tables
    tangents: np.ndarray      # float32 (V, 4): tangent along +u, handedness in w


class Materials(NamedTuple):
    """shading.tables.material_tables: materials and their texture bindings."""
    mat_f: np.ndarray   # float32 (M, MAT_SIZE)
    mat_i: np.ndarray   # int32 (M, MATI_SIZE)
    bind_i: np.ndarray  # int32 (B, BI_SIZE)
    bind_f: np.ndarray  # float32 (B, BF_SIZE)


class Textures(NamedTuple):
    """textures.table.TextureTable's arrays."""
    data: np.ndarray  # float32, flat texels, MIP levels and SATs
    info: np.ndarray  # int64 (rows, INFO_SIZE)


class Shadows(NamedTuple):
    """The shadow passes' results (shading.shadows.ShadowSetup) and the BVH for ray-traced
    shadows (three one-row arrays when there is none)."""
    maps: np.ndarray   # float32, flat: every light's depth maps
    table: np.ndarray  # float64 (lights, SH_SIZE)
    bvh_nodes: np.ndarray
    bvh_links: np.ndarray
    bvh_tris: np.ndarray
    ray_eps: float     # shadow-ray offset, world units


class Environment(NamedTuple):
    """The environment map as the kernel reads it (shading.envmap), or an empty stand-in."""
    data: np.ndarray    # float32 flat levels
    info: np.ndarray    # int64 (levels, 8)
    sh: np.ndarray      # float32 (9, 3) irradiance coefficients
    params: np.ndarray  # float32 (E_SIZE,): shading.tables.environment_params


class Outputs(NamedTuple):
    """The buffers shade_rows writes: the beauty image, alpha and the AOVs (an AOV that is
    not asked for is an empty array of the same rank)."""
    beauty: np.ndarray            # (H, W, 3)
    alpha: np.ndarray             # (H, W)
    depth: np.ndarray             # (H, W)
    normal: np.ndarray            # (H, W, 3)
    uv: np.ndarray                # (H, W, 2)
    albedo: np.ndarray            # (H, W, 3)
    uv1: np.ndarray               # (H, W, 2)
    mip_level: np.ndarray         # (H, W)
    shadow: np.ndarray            # (H, W, lights)
    shadow_test: np.ndarray       # (H, W, 3)
    normal_geometric: np.ndarray  # (H, W, 3)
    tangent: np.ndarray           # (H, W, 3)
    height: np.ndarray            # (H, W)
    normal_perturbed: np.ndarray  # (H, W, 3)
    reflection: np.ndarray        # (H, W, 3)
    shading_rate: np.ndarray      # (H, W): fragments shaded in the pixel


TRIANGLE_SETUP = 32
"""float64 constants per triangle that shading.kernel._triangle_setup writes."""


class Scratch(NamedTuple):
    """shade_rows' work space (see its docstring)."""
    accumulators: np.ndarray  # float32 (H, max(lights, 1) + 15): per row
    stacks: np.ndarray        # int32 (H, STACK_SIZE): per row, the BVH traversal stack
    records: np.ndarray       # float32 (threads, BATCH_REC, N): deferred environment lookups
    record_x: np.ndarray      # int32 (threads, N): their pixel columns
    batch_work: np.ndarray    # float32 (threads, BATCH_WORK, N): env_lookup_batch's work
    batch_rgb: np.ndarray     # float32 (threads, N, 3): its results
    triangle: np.ndarray      # float64 (threads, TRIANGLE_SETUP): the current triangle's setup
    refine: np.ndarray        # uint8 (H, W): SHADE_REFINE shades the pixels marked 1
