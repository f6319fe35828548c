"""Shadow passes: fit each light's shadow camera, render its depth map, pack the lookup table.

Directional lights get an orthographic shadow camera looking along the light, fitted to the
receivers the camera actually sees (their light-space bounds, from the camera pass's depth) and
to every caster between them and the light; the window is texel-snapped and its size quantised
to steps of 2^(1/4), so shadow edges do not swim when the camera moves. Spot lights get a
perspective camera matching the cone; point lights a cube of six 90-degree cameras (OpenGL face
order +X, -X, +Y, -Y, +Z, -Z). Depth passes use the same raster routine as the camera pass
(one sample, depth only) and store *linear* depth along each shadow camera's view axis (world
units), so biases are world units and texels, whatever the near/far range.

The table the kernel reads (float64, one row per light) is documented by the ``SH_*`` names.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from texrender.errors import ResourceLimitError
from texrender.geometry.transform import look_at, orthographic, perspective

# Technique codes.
TECH_NONE, TECH_HARD, TECH_PCF, TECH_PCSS, TECH_VSM, TECH_RAYTRACED = 0, 1, 2, 3, 4, 5
TECHNIQUES = {"none": TECH_NONE, "hard": TECH_HARD, "pcf": TECH_PCF, "pcss": TECH_PCSS,
              "vsm": TECH_VSM, "raytraced": TECH_RAYTRACED}

# Columns of the per-light shadow table (float64).
SH_TECH = 0          # technique code
SH_OFFSET = 1        # first float of the light's map(s) in the flat map buffer
SH_RES = 2           # map size per side
SH_FACES = 3         # 1, or 6 for a cube
SH_ORTHO = 4         # 1: orthographic (directional), 0: perspective
SH_SCALE = 5         # ortho: half-width of the window (world); perspective: tan(fov / 2)
SH_NEAR = 6
SH_FAR = 7
SH_BIAS = 8          # world units
SH_SLOPE_BIAS = 9    # texels (of depth change along the steepest receiver slope)
SH_NORMAL_BIAS = 10  # texels
SH_KERNEL = 11       # pcf width, pcss taps per side
SH_LIGHT_SIZE = 12   # point/spot: emitter radius (world); directional: tan(angular radius)
SH_VSM_MIN = 13      # vsm: moments are of (d - min) / range
SH_VSM_RANGE = 14
SH_ACTIVE = 15       # 0 when the pass was skipped (nothing it could shade is visible)
SH_TILES = 16        # pcf, orthographic: first float of the map's block bounds (shadow_tiles),
                     # 0 for none
SH_APRON = 17        # texels the bounded blocks reach past their edges (>= half the pcf width)
SH_TEXEL = 18        # 2 scale / res: a texel's size (ortho: world; perspective: at depth 1)
SH_PER_UNIT = 19     # res / (2 scale), its inverse: lookups multiply instead of dividing
SH_VIEW = 32         # 12 per face: rows 0..2 of camera_from_world (3 x 4)
SH_SIZE = SH_VIEW + 12 * 6

# Face order and look-at frames of an OpenGL cube map.
CUBE_FACES = (((1, 0, 0), (0, -1, 0)), ((-1, 0, 0), (0, -1, 0)), ((0, 1, 0), (0, 0, 1)),
              ((0, -1, 0), (0, 0, -1)), ((0, 0, 1), (0, -1, 0)), ((0, 0, -1), (0, -1, 0)))

EMPTY_DEPTH = np.float32(3.0e38)  # "no caster": farther than anything, still finite
S_EMPTY = EMPTY_DEPTH
MAX_SHADOW_BYTES = 4 * 2**30      # all shadow maps of a render together
_VSM_MIN_VARIANCE = 1e-7          # see shadow_lookup._vsm


@dataclass
class ShadowSetup:
    table: np.ndarray                    # float64 (n_lights, SH_SIZE)
    maps: np.ndarray                     # float32 flat
    light_depth: dict[str, np.ndarray] = field(default_factory=dict)  # AOV images per light
    passes: dict[str, str] = field(default_factory=dict)              # light -> what ran
    cameras: dict[str, dict] = field(default_factory=dict)            # light -> shadow camera
    # light -> seconds of its depth pass proper (the rasters, all faces), a part of its
    # "shadow:<light>" pass, which also fits the camera and (vsm) builds the moments
    depth_seconds: dict[str, float] = field(default_factory=dict)
    # light -> seconds of its PCF block bounds (shadow_tiles), also part of "shadow:<light>"
    tile_seconds: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


_POOL = threading.local()


def _reused(name: str, size: int, dtype=np.float32) -> np.ndarray:
    """A flat buffer of ``size`` ``dtype`` kept per thread between frames (uninitialised).

    Fresh pages cost far more than the depth pass itself on a VM (first-touch page faults:
    measured 0.2-6 GB/s here), so a thread rendering frame after frame (batch, sweep, bench)
    reuses the previous frame's buffers. Per thread, so concurrent renders never share one;
    only the last frame's buffers are held.
    """
    buf = _POOL.__dict__.get(name)
    if buf is None or buf.size != size or buf.dtype != dtype:
        buf = np.empty(size, dtype=dtype)
        _POOL.__dict__[name] = buf
    return buf


def map_bytes(light) -> int:
    s = light.shadow
    if s.technique in ("none", "raytraced"):
        return 0
    faces = 6 if light.type == "point" else 1
    channels = 2 if s.technique == "vsm" else 1
    return (s.resolution * s.resolution * faces * channels + _tile_floats(light)) * 4


def _tile_floats(light) -> int:
    """Floats of the block bounds that let PCF prove whole windows lit or shadowed
    (shadow_tiles): orthographic (directional) PCF maps only, whose depth is planar where a
    receiver's is."""
    if light.type != "directional" or light.shadow.technique != "pcf":
        return 0
    from texrender.shading.shadow_tiles import TILE_FLOATS, tile_count  # numba: pcf only

    return tile_count(light.shadow.resolution) ** 2 * TILE_FLOATS


def _bytes(n: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n} bytes ({n / size:.1f} {unit})"
    return f"{n} bytes"


def check_budget(lights, file=None) -> None:
    """Refuse shadow maps that would need more than MAX_SHADOW_BYTES, naming the light with
    the largest maps and its resolution key, before anything is allocated. The loader runs
    this on every scene it loads; setup_shadows again for scenes built without it."""
    sizes = [map_bytes(light) for light in lights]
    total = sum(sizes)
    if total <= MAX_SHADOW_BYTES:
        return
    i = max(range(len(sizes)), key=sizes.__getitem__)
    light = lights[i]
    res = light.shadow.resolution
    faces = 6 if light.type == "point" else 1
    channels = 2 if light.shadow.technique == "vsm" else 1
    raise ResourceLimitError(
        f"the shadow maps would need {_bytes(total)}, above the limit of "
        f"{_bytes(MAX_SHADOW_BYTES)}; light {light.name!r} alone needs {_bytes(sizes[i])} "
        f"({res} x {res} texels x {faces} face(s) x {channels} channel(s) x 4 bytes): lower "
        "its resolution", file=file, key=f"lights[{i}].shadow.resolution")


def _quantise(x: float) -> float:
    """Round up to a step of 2^(1/4): the window size changes in coarse steps only."""
    return 2.0 ** (math.ceil(math.log2(max(x, 1e-30)) * 4.0) / 4.0)


def _light_basis(direction):
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    # look_at handles any up vector, including one parallel to d.
    view = look_at(np.zeros(3), d, (0.0, 1.0, 0.0))
    return d, view


def _bounds_in(view: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of the (few) points' coordinates in ``view``."""
    q = points @ view[:3, :3].T + view[:3, 3]
    return q.min(axis=0), q.max(axis=0)


@dataclass
class Receivers:
    """What the camera sees, for fitting shadow cameras: ``count`` covered pixels, and the
    bounds (lo, hi) of their world positions in each directional light's basis (``basis[i]``
    for light i) and in world space (``world``; computed when a spot light casts shadows,
    else empty: +inf, -inf)."""
    count: int
    world: tuple[np.ndarray, np.ndarray]
    basis: dict[int, tuple[np.ndarray, np.ndarray]]


def find_receivers(lights, depth: np.ndarray, clip_from_world: np.ndarray) -> Receivers:
    """The visible surface's bounds from the camera pass's reversed-NDC ``depth`` (H, W, S),
    in one pass over it (texrender/shading/receivers.py)."""
    from texrender.shading.receivers import visible_bounds  # numba: only with shadows

    ids = [i for i, l in enumerate(lights)
           if l.type == "directional" and l.shadow.technique not in ("none", "raytraced")]
    # World bounds only for spot cones (or to count pixels when nothing else is asked):
    # every view is one more sweep over the frame.
    world = not ids or any(l.type == "spot" and l.shadow.technique != "none" for l in lights)
    views = [_light_basis(lights[i].direction)[1] for i in ids] + ([np.eye(4)] if world else [])
    count, lo, hi = visible_bounds(depth, clip_from_world, np.stack(views))
    inf = np.full(3, np.inf)
    return Receivers(count, (lo[-1], hi[-1]) if world else (inf, -inf),
                     {i: (lo[k], hi[k]) for k, i in enumerate(ids)})


def _box_corners(bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])], dtype=np.float64)


def _fit_directional(light, receivers: tuple[np.ndarray, np.ndarray], scene_bounds: np.ndarray,
                     res: int, margin_texels: float, warnings: list[str], geom=None):
    """(camera_from_world, half_width, near, far) of a directional light's shadow camera.

    The window is fitted to the visible receivers (``receivers``: their bounds in the light's
    basis, Receivers.basis); its depth range runs from the farthest
    receiver to the nearest caster *over the window* (``geom``'s triangles clipped to it), so
    geometry far outside the window (a huge floor) cannot stretch the range and cost depth
    precision. Without ``geom`` the scene's bounding box bounds the casters."""
    d, view = _light_basis(light.direction)
    rlo, rhi = receivers
    clo, chi = _bounds_in(view, _box_corners(scene_bounds))
    centre = 0.5 * (rlo[:2] + rhi[:2])
    half = 0.5 * max(rhi[0] - rlo[0], rhi[1] - rlo[1])
    if light.shadow.extent is not None:
        if light.shadow.extent < half:
            warnings.append(f"light {light.name!r}: shadow.extent {light.shadow.extent:g} is "
                            f"smaller than the {half:.4g} the visible receivers need: shadows "
                            "outside it are missing")
        half = light.shadow.extent
    else:
        half = _quantise(half * (1.0 + 2.0 * (margin_texels + 2.0) / res) + 1e-9 * (1.0 + abs(
            centre).max()))
    texel = 2.0 * half / res
    centre = np.round(centre / texel) * texel  # texel-snapped: edges do not swim
    # View space looks down -z: depth = -z. Casters can sit anywhere towards the light.
    near_z = chi[2]                  # the nearest caster (largest z)
    if geom is not None and geom.triangle_count:
        from texrender.shading.receivers import casters_max_z  # numba: only when fitting

        over = casters_max_z(geom.positions, geom.indices, view, centre[0] - half,
                             centre[0] + half, centre[1] - half, centre[1] + half)
        near_z = min(near_z, max(over, rhi[2]))
    far_z = rlo[2]                   # the farthest receiver (smallest z)
    span = max(near_z - far_z, 1e-6 * (1.0 + abs(near_z)))
    pad = 0.01 * span + 1e-6 * (1.0 + abs(near_z))  # keep casters off the clip planes
    # Move the camera so that near = 1 * pad in front of the nearest caster.
    shift = np.array([centre[0], centre[1], near_z + pad])
    cam = view.copy()
    cam[:3, 3] -= shift
    return cam, half, pad, pad + span + pad


def _perspective_range(position, scene_bounds: np.ndarray):
    p = np.asarray(position, dtype=np.float64)
    lo, hi = scene_bounds
    nearest = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0))
    farthest = max(np.linalg.norm(c - p) for c in _box_corners(scene_bounds))
    far = max(farthest * 1.01, 1e-6)
    near = max(nearest * 0.99, far * 1e-4)  # 1e-4: reversed float depth keeps ~6 digits there
    return near, far


def _spot_reaches(light, receivers: Receivers) -> bool:
    """Whether a spot's cone can touch the visible receivers' bounding sphere."""
    lo, hi = receivers.world
    c = 0.5 * (lo + hi)
    r = 0.5 * np.linalg.norm(hi - lo)
    p = np.asarray(light.position, dtype=np.float64)
    axis = np.asarray(light.direction, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    v = c - p
    dist = np.linalg.norm(v)
    if dist <= r:
        return True
    angle = math.acos(max(-1.0, min(1.0, float(v @ axis) / dist)))
    return angle - math.asin(min(1.0, r / dist)) < math.radians(light.cone_angle)


def _render_depth(geom, view: np.ndarray, proj: np.ndarray, res: int, ortho: bool,
                  near: float, far: float, scale: float, out: np.ndarray,
                  clock: dict | None = None, name: str = "") -> np.ndarray:
    """Render one face's linear depth map into ``out`` (res, res): orthographic maps hold depth
    along the light, perspective maps the radial distance from the light. Depth only: no
    triangle ids, and each tile is converted to linear depth while in cache. The seconds are
    added to ``clock[name]``."""
    from texrender.raster.rasterizer import rasterize_depth  # numba: only when a pass runs

    t0 = time.perf_counter()
    rasterize_depth(geom.positions, geom.indices, proj @ view, res, bool(ortho), float(near),
                    float(far), float(scale), EMPTY_DEPTH, out)
    if clock is not None:
        clock[name] = clock.get(name, 0.0) + time.perf_counter() - t0
    return out


def _cross_layout(faces: list[np.ndarray]) -> np.ndarray:
    """Six cube faces in a horizontal cross (4 x 3 faces), as the AOV shows them."""
    r = faces[0].shape[0]
    out = np.zeros((3 * r, 4 * r), dtype=np.float32)
    px, nx, py, ny, pz, nz = faces
    cells = {(1, 0): py, (0, 1): nx, (1, 1): pz, (2, 1): px, (3, 1): nz, (1, 2): ny}
    for (cx, cy), img in cells.items():
        out[cy * r:(cy + 1) * r, cx * r:(cx + 1) * r] = img
    return out


def setup_shadows(scene, geom, receivers: Receivers | None, want_light_depth: bool,
                  timer) -> ShadowSetup:
    """Run every shadow pass the lights need; ``receivers`` is what the camera sees
    (find_receivers; None or empty: nothing visible, so no pass can matter)."""
    lights = scene.lights
    check_budget(lights)
    table = np.zeros((max(len(lights), 1), SH_SIZE), dtype=np.float64)
    jobs: list[tuple] = []  # the depth passes to run, once every light's camera is fitted
    offset = 0
    setup = ShadowSetup(table, np.zeros(1, dtype=np.float32))
    visible = receivers is not None and receivers.count > 0 and geom.triangle_count > 0
    for i, light in enumerate(lights):
        s = light.shadow
        row = table[i]
        row[SH_TECH] = TECHNIQUES[s.technique]
        row[SH_BIAS] = s.bias
        row[SH_SLOPE_BIAS] = s.slope_bias
        row[SH_NORMAL_BIAS] = s.normal_bias
        row[SH_KERNEL] = s.kernel
        if light.type == "directional":
            row[SH_LIGHT_SIZE] = math.tan(math.radians(s.light_size) * 0.5)
        else:
            row[SH_LIGHT_SIZE] = s.light_size
        if s.technique == "none":
            setup.passes[light.name] = "none"
            continue
        if not visible:
            setup.passes[light.name] = "skipped: nothing visible to shade"
            continue
        if s.technique == "raytraced":
            row[SH_ACTIVE] = 1
            setup.passes[light.name] = "raytraced (bvh)"
            continue
        if light.type == "spot" and not _spot_reaches(light, receivers):
            setup.passes[light.name] = "skipped: cone misses everything visible"
            continue
        res = s.resolution
        margin = s.kernel if s.technique in ("pcf", "vsm") else 2 * s.kernel
        with timer(f"shadow:{light.name}"):
            if light.type == "directional":
                view, half, near, far = _fit_directional(light, receivers.basis[i], geom.bounds,
                                                         res, margin, setup.warnings, geom)
                proj = orthographic(2.0 * half, 1.0, near, far)
                views, ortho, scale = [view], True, half
            else:
                near, far = _perspective_range(light.position, geom.bounds)
                pos = np.asarray(light.position, dtype=np.float64)
                if light.type == "spot":
                    axis = np.asarray(light.direction, dtype=np.float64)
                    # The cone plus the filter's reach, in texels at the map's edge.
                    half_angle = math.radians(light.cone_angle)
                    scale = math.tan(half_angle) * (1.0 + 2.0 * (margin + 2) / res)
                    scale = min(scale, math.tan(math.radians(85.0)))
                    views = [look_at(pos, pos + axis, (0.0, 1.0, 0.0))]
                else:
                    scale = 1.0
                    views = [look_at(pos, pos + np.array(f), up) for f, up in CUBE_FACES]
                proj = perspective(2.0 * math.degrees(math.atan(scale)), 1.0, near, far)
                ortho = False
            row[SH_ACTIVE] = 1
            row[SH_OFFSET] = offset
            row[SH_RES] = res
            row[SH_FACES] = len(views)
            row[SH_ORTHO] = 1.0 if ortho else 0.0
            row[SH_SCALE] = scale
            row[SH_TEXEL] = 2.0 * scale / res
            row[SH_PER_UNIT] = res / (2.0 * scale)
            row[SH_NEAR] = near
            row[SH_FAR] = far
            for f, v in enumerate(views):
                row[SH_VIEW + 12 * f:SH_VIEW + 12 * (f + 1)] = v[:3, :].ravel()
            size = len(views) * res * res * (2 if s.technique == "vsm" else 1)
            tiles = _tile_floats(light)
            if tiles:
                row[SH_TILES] = offset + size
                row[SH_APRON] = math.ceil(0.5 * s.kernel)
                size += tiles
            jobs.append((i, light, views, proj, ortho, near, far, scale, res, offset, size))
            offset += size
        kind = {"directional": "orthographic", "spot": "perspective",
                "point": "cube (6 faces)"}[light.type]
        setup.cameras[light.name] = {
            "projection": "orthographic" if ortho else "perspective", "resolution": res,
            "faces": len(views), "near": near, "far": far,
            # orthographic: half-width of the window; perspective: tan(fov / 2)
            "scale": scale, "texel": 2.0 * scale / res}
        setup.passes[light.name] = f"{s.technique}, {kind} {res}x{res}"
    if not jobs:
        return setup
    # One buffer for every map; each face's depth is written straight into its slice, and
    # kept for the thread's next frame (see _reused).
    maps = _reused("maps", offset)
    for i, light, views, proj, ortho, near, far, scale, res, start, size in jobs:
        s = light.shadow
        with timer(f"shadow:{light.name}"):
            if s.technique == "vsm":
                from texrender.shading import vsm  # numba: only for variance shadow maps

                # Depth faces and the moments' float64 scratch, kept for the next frame.
                depth = _reused("vsm_depth", len(views) * res * res).reshape(-1, res, res)
                scratch = _reused("vsm_tmp", res * res * 2, np.float64).reshape(res, res, 2)
                faces = [_render_depth(geom, v, proj, res, ortho, near, far, scale, depth[f],
                                       setup.depth_seconds, light.name)
                         for f, v in enumerate(views)]
                row_lo = np.empty(len(views) * res)
                row_hi = np.empty(len(views) * res)
                vsm.depth_range(depth.reshape(-1, res), EMPTY_DEPTH, row_lo, row_hi)
                lo = float(min(row_lo.min(), near))
                hi = float(max(row_hi.max(), far))
                rng = max(hi - lo, 1e-12)
                row = table[i]
                row[SH_VSM_MIN] = lo
                row[SH_VSM_RANGE] = rng
                n = 2 * res * res
                for f, m in enumerate(faces):
                    vsm.moments(m, lo, hi, rng, s.kernel,
                                maps[start + f * n:start + (f + 1) * n].reshape(res, res, 2),
                                scratch)
            else:
                faces = [_render_depth(geom, v, proj, res, ortho, near, far, scale,
                                       maps[start + f * res * res:start + (f + 1) * res * res]
                                       .reshape(res, res), setup.depth_seconds, light.name)
                         for f, v in enumerate(views)]
                row = table[i]
                if row[SH_TILES]:
                    from texrender.shading.shadow_tiles import tile_bounds  # numba: pcf only

                    t0 = time.perf_counter()
                    first = int(row[SH_TILES])
                    tile_bounds(faces[0], int(row[SH_APRON]), EMPTY_DEPTH,
                                maps[first:start + size])
                    setup.tile_seconds[light.name] = time.perf_counter() - t0
        if want_light_depth:
            shown = [np.where(m < EMPTY_DEPTH, m, np.float32(far)) for m in faces]
            setup.light_depth[light.name] = shown[0] if len(shown) == 1 else _cross_layout(shown)
    setup.maps = maps
    return setup
