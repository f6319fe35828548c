"""The short driver: plan -> geometry -> textures -> raster -> shade. Reads like the plan.

Each stage is timed; the timings, triangle and pixel counts become ``RenderResult.stats``.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numba
import numpy as np

from texrender.camera import camera_view
from texrender.errors import SceneError
from texrender.geometry import build_scene_geometry
from texrender.jit import CompileTimer, set_threads
from texrender.kernel_cache import mark_compiled
from texrender.plan import Plan
from texrender.raster.rasterizer import rasterize, sample_offsets
from texrender.scene.model import Material, Scene
from texrender.shading import precompile, shadows, tables
from texrender.shading.records import (TRIANGLE_SETUP, Environment, Geometry, Outputs,
                                       Scratch, Shadows, Textures)
from texrender.geometry.bvh import STACK_SIZE
from texrender.shading.envmap import BATCH_REC, BATCH_WORK
from texrender.features import kernel_variant
from texrender.filestamp import RecentBuilds, file_stamp
from texrender.shading.kernel import check_variant, shade_image
from texrender.shading.adaptive import refine_mask
from texrender.textures import load_scene_textures


class _Timer:
    def __init__(self, progress=None):
        self.passes: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def __call__(self, name: str):
        if self.progress is not None:
            self.progress(name)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.passes[name] = self.passes.get(name, 0.0) + time.perf_counter() - t0


def _shade_scratch(height: int, width: int, samples: int, n_lights: int,
                   refine: bool = False) -> Scratch:
    """shade_rows' scratch (see its docstring): per row, accumulators and a BVH stack; per
    thread, the row's deferred environment lookups (at most one mirror per pixel sample and
    one background per pixel)."""
    threads = numba.config.NUMBA_NUM_THREADS  # indexed by numba.get_thread_id()
    n = width * (samples + 1)
    return Scratch(np.zeros((height, max(n_lights, 1) + 15), dtype=np.float32),
                   np.empty((height, STACK_SIZE), dtype=np.int32),
                   np.empty((threads, BATCH_REC, n), dtype=np.float32),
                   np.empty((threads, n), dtype=np.int32),
                   np.empty((threads, BATCH_WORK, n), dtype=np.float32),
                   np.empty((threads, n, 3), dtype=np.float32),
                   np.zeros((threads, TRIANGLE_SETUP), dtype=np.float64),
                   np.zeros((height, width) if refine else (0, 0), dtype=np.uint8))


def no_bvh() -> tuple:
    """The BVH arrays of a scene without ray-traced shadows (the kernel's types, no nodes)."""
    return (np.zeros((1, 8), np.float32), np.zeros((1, 4), np.int32),
            np.zeros((1, 9), np.float32))


def no_environment() -> Environment:
    """The environment arguments of a scene without one (the kernel's types)."""
    return Environment(np.zeros(1, np.float32), np.zeros((1, 8), np.int64),
                       np.zeros((9, 3), np.float32), tables.environment_params(None))


def _aov_buffers(plan: Plan):
    h, w = plan.height, plan.width

    def buf(name, *shape):
        if name in plan.aovs:
            return np.zeros((h, w) + shape, dtype=np.float32)
        return np.zeros((0, 0) + shape, dtype=np.float32)

    n_lights = max(len(plan.lights), 1)
    return {"depth": buf("depth"), "normal": buf("normal", 3), "uv": buf("uv", 2),
            "albedo": buf("albedo", 3), "uv1": buf("uv1", 2), "mip_level": buf("mip_level"),
            "shadow": buf("shadow", n_lights), "shadow_test": buf("shadow_test", 3),
            "normal_geometric": buf("normal_geometric", 3), "tangent": buf("tangent", 3),
            "height": buf("height"), "normal_perturbed": buf("normal_perturbed", 3),
            "reflection": buf("reflection", 3), "shading_rate": buf("shading_rate")}


def _check_uv_sets(scene: Scene, geom) -> None:
    """Every binding's uv set must exist on every object whose material uses it."""
    for o, obj in enumerate(scene.objects):
        material = scene.materials[obj.material]
        have = int(geom.uv_set_count[o])
        for suffix, uv in tables.material_uv_sets(material):
            if uv >= have:
                raise SceneError(f"uv set {uv} is not on object {obj.name!r}, which has "
                                 f"{have} uv set(s) (uv0{'' if have < 2 else f'..uv{have - 1}'})",
                                 file=scene.path, key=f"materials.{material.name}.{suffix}")


# The last few scene geometries a process built, by the objects, the material order and the
# mesh files' content: re-rendering a scene reuses them (3 ms of S2's 30 ms warm render), as
# an OpenGL program keeps its vertex buffers. Read-only to every pass. Scenes with displaced
# objects are not cached: their tessellation depends on the camera and the height texture.
_GEOMETRY = RecentBuilds(keep=4)


def _scene_geometry(scene: Scene, displace):
    if any(scene.materials[o.material].displacement is not None for o in scene.objects
           if o.material in scene.materials):
        return build_scene_geometry(scene, displace)
    key = (str(scene.directory), tuple(scene.objects), tuple(scene.materials),
           tuple(file_stamp(o.file) for o in scene.objects))
    return _GEOMETRY.get(key, lambda: build_scene_geometry(scene, displace))


def run(scene: Scene, plan: Plan, threads: int | None = None, progress=None, on_compile=None):
    """Render ``scene`` following ``plan``; returns a RenderResult.

    ``stats["compile"]`` says how long numba compiled kernels during this render (0 when they
    all came from the disk cache); a render that succeeds marks the plan's kernel groups as
    compiled on this machine (kernel_cache), which ``texrender plan`` and the CLI report.
    ``on_compile(functions, seconds, name)`` is called as numba starts compiling each
    function (a live status for the first render on a machine).

    On a machine that has compiled none of the plan's kernels, the shading variant compiles
    in a second process meanwhile (shading.precompile); ``stats["compile"]["worker"]`` then
    says how long that took and whether it worked.
    """
    worker = None
    if precompile.worth_starting(plan, threads):
        worker = precompile.start([kernel_variant(plan.features)])
    try:
        with CompileTimer(on_compile) as compiled:
            result = _run(scene, plan, threads, progress, worker)
    except BaseException:
        if worker is not None:  # an error (or ^C) is reported now, not after its compile
            worker.stop()
        raise
    finally:
        if worker is not None:
            worker.wait()
    result.stats["compile"] = {"seconds": round(compiled.seconds, 3),
                               "functions": compiled.functions}
    if worker is not None:
        # Its wall time, overlapped with this process's own compiles and passes.
        result.stats["compile"]["worker"] = {"variant": worker.label, "ok": worker.ok,
                                             "seconds": round(worker.seconds, 3)}
    for name, _ in plan.kernels():
        mark_compiled(name)
    return result


def _run(scene: Scene, plan: Plan, threads: int | None, progress, worker=None):
    from texrender.api import RenderResult

    threads_used = set_threads(threads)
    timer = _Timer(progress)
    width, height, samples = plan.width, plan.height, plan.samples

    with timer("textures"):
        texture_table = load_scene_textures(scene, plan.textures)
    view = camera_view(scene.camera, width, height)
    tessellated: dict[str, dict[str, int]] = {}

    def displace(i, obj, mesh):
        material = scene.materials[obj.material]
        d = material.displacement
        if d is None:
            return mesh
        from texrender.geometry.displace import displace_mesh, mesh_bytes

        with timer("displacement"):
            out = displace_mesh(mesh, texture_table, texture_table.index(d.texture), d.scale,
                                d.midlevel, subdivisions=d.subdivisions,
                                max_edge_pixels=d.max_edge_pixels,
                                clip_from_object=view.clip_from_world, width=width,
                                height=height, max_triangles=d.max_triangles,
                                key=f"materials.{material.name}.displacement")
        tessellated[obj.name] = {"triangles": out.triangle_count,
                                 "vertices": out.vertex_count, "bytes": mesh_bytes(out)}
        return out

    with timer("geometry"):
        geom = _scene_geometry(scene, displace)
        _check_uv_sets(scene, geom)
    with timer("raster"):
        tri_cull = geom.object_cull[geom.tri_object] if geom.triangle_count else \
            np.zeros(0, dtype=np.uint8)
        vis = rasterize(geom.positions, geom.indices, view.clip_from_world, width, height,
                        samples, tri_cull)

    features = plan.features
    receivers = None
    if features.shadow_techniques:
        with timer("receivers"):
            receivers = shadows.find_receivers(scene.lights, vis.depth, view.clip_from_world)
    setup = shadows.setup_shadows(scene, geom, receivers, "light_depth" in plan.aovs, timer)
    bvh = None
    if "raytraced" in features.shadow_techniques and geom.triangle_count:
        from texrender.geometry.bvh import build_bvh

        with timer("bvh"):
            bvh = build_bvh(geom.positions, geom.indices)
    if bvh is None:
        bvh_arrays = no_bvh()
    else:
        bvh_arrays = (bvh.nodes, bvh.links, bvh.tri_verts)
    # Shadow-ray offset: 1e-6 of the scene's extent clears float32 position rounding (~6e-8
    # relative) with a margin, at any scene scale.
    extent = float(np.abs(geom.bounds).max()) if geom.triangle_count else 1.0
    ray_eps = 1e-6 * max(extent, 1e-30)

    env = no_environment()
    if "environment" in plan.pass_names:
        from texrender.shading.envmap import build_envmap

        from texrender.textures.envmaps import DEFAULT_ROUGHNESS_LEVELS

        e = scene.environment
        with timer("environment"):
            # Roughness levels are prefiltered only for a scene with a glossy material.
            envmap = build_envmap(str(e.file), e.mapping, rotate=e.rotate,
                                  intensity=e.intensity,
                                  roughness_levels=(DEFAULT_ROUGHNESS_LEVELS if features.glossy
                                                    else ()),
                                  camera_from_world=(view.camera_from_world
                                                     if e.mapping == "sphere" else None),
                                  file=scene.path, key="environment")
        env = Environment(envmap.data, envmap.info, envmap.sh.astype(np.float32),
                          tables.environment_params(e))

    if worker is not None:
        # The shading variant is being compiled in a second process (shading.precompile);
        # once it is in the disk cache the shading pass loads it. If it failed, the pass
        # compiles the variant itself.
        with timer("compile wait"):
            worker.wait()
    with timer("shade"):
        # Materials no object uses get a plain stand-in: their textures were not loaded (the
        # plan loads only what is used) and no triangle reads them.
        materials = [scene.materials[name] if name in plan.materials else Material(name=name)
                     for name in geom.material_names]
        mats = tables.material_tables(materials, texture_table.index)
        lights = tables.light_table(scene.lights)
        params = tables.render_params(scene.render)
        flags = 0
        for a in plan.aovs:
            flags |= tables.AOV_BITS[a]
        beauty = np.empty((height, width, 3), dtype=np.float32)
        alpha = np.empty((height, width), dtype=np.float32)
        aov = _aov_buffers(plan)
        tri_material = geom.tri_material if geom.triangle_count else np.zeros(1, np.int32)
        check_variant(features.shade_variant(), mats, setup.table, env.params, flags)
        # At one sample a pixel's samples are its one sample: nothing to refine.
        adaptive = scene.render.shading == "adaptive" and samples > 1
        scratch = _shade_scratch(height, width, samples, len(scene.lights), refine=adaptive)
        shade_args = [vis.ids, sample_offsets(samples), view.rays,
                      Geometry(geom.positions, geom.normals, geom.uvs, geom.indices,
                               tri_material, geom.tangents),
                      mats, lights, Textures(texture_table.data, texture_table.info), params,
                      Shadows(setup.maps, setup.table, *bvh_arrays, ray_eps), env, flags,
                      Outputs(beauty, alpha, *(aov[name] for name in Outputs._fields[2:])),
                      scratch, kernel_variant(features)]
        shade_image(*shade_args)
    shading = {"mode": scene.render.shading}
    refined = 0
    if adaptive:
        with timer("refine"):
            # The pixels whose neighbours differ, shaded again at every covered sample.
            refined = refine_mask(beauty, alpha, scene.render.adaptive_threshold,
                                  scratch.refine)
            if refined:
                again = params.copy()
                again[tables.P_SHADING] = tables.SHADE_REFINE
                again[tables.P_FOOTPRINT] = tables.footprint_scale(samples)
                shade_args[7] = again
                shade_image(*shade_args)
    if scene.render.shading == "adaptive":
        shading.update(refined_pixels=refined, threshold=scene.render.adaptive_threshold)

    aovs = {name: aov[name] for name in plan.aovs if name != "light_depth"}
    if "shadow" in aovs:
        aovs["shadow"] = {l.name: aovs["shadow"][:, :, i] for i, l in enumerate(scene.lights)}
    stats = {
        "passes": {k: round(v, 6) for k, v in timer.passes.items()},
        "triangles": int(geom.triangle_count),
        "triangles_drawn": vis.triangles_drawn,
        "triangles_clipped": vis.clipped,
        "pixels": width * height,
        "samples": samples,
        "shading": shading,
        "threads": threads_used,
        "shadows": setup.passes,
        # light -> seconds of the depth raster(s) alone, within passes["shadow:<light>"]
        "shadow_depth_pass": {k: round(v, 6) for k, v in setup.depth_seconds.items()},
        # light -> seconds of its PCF block bounds (shadow_tiles), also within that pass
        "shadow_tile_bounds": {k: round(v, 6) for k, v in setup.tile_seconds.items()},
        "tessellated": tessellated,
        "shadow_cameras": setup.cameras,
        "memory": {
            "geometry_bytes": int(geom.memory_bytes()),
            "textures_bytes": int(texture_table.memory_bytes()),
            "buffers_bytes": int(plan.buffer_bytes()),
            "shadow_maps_bytes": int(setup.maps.nbytes) if setup.maps.size > 1 else 0,
            "bvh_bytes": int(bvh.memory_bytes()) if bvh is not None else 0,
            # The environment's levels as the shading kernel reads them (0 without one).
            "environment_bytes": int(env[0].nbytes + env[1].nbytes) if env[0].size > 1 else 0,
            # The displaced objects' meshes (also counted in geometry_bytes, concatenated).
            "tessellation_bytes": sum(t["bytes"] for t in tessellated.values()),
        },
    }
    return RenderResult(image=beauty, alpha=alpha, aovs=aovs, stats=stats, scene=scene,
                        plan=plan, light_depth=setup.light_depth,
                        warnings=list(plan.warnings) + setup.warnings)
