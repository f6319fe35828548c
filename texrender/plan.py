"""The render plan: which passes, maps and buffers a scene needs, derived before any work.

The plan is pure data computed from the Scene (no numba), printable with
``texrender plan scene.toml``. The pipeline runs exactly the passes listed here, loads exactly
the textures listed here and allocates only the AOV buffers listed here: an effect the scene
does not use costs nothing. Later techniques add their passes by extending ``make_plan``.

Displaced objects are the one place the plan looks at geometry: it builds their base meshes
and predicts what tessellating them makes (``predict_tessellation``: exact for uniform
subdivision, a simulated lower bound for adaptive), so a tessellation past the object's
``max_triangles`` is refused here, with what it would need, before any work, and one past
``warn_triangles`` is a warning.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from texrender.errors import ResourceLimitError
from texrender.features import Features, scene_features
from texrender.scene.loader import material_texture_refs
from texrender.scene.model import Scene
from texrender.shading.shadows import map_bytes

_BYTES_PER_SAMPLE = 8  # visibility buffer: int32 triangle id + float32 depth
_AOV_CHANNELS = {"depth": 1, "normal": 3, "uv": 2, "uv1": 2, "albedo": 3, "mip_level": 1,
                 "shadow_test": 3, "normal_perturbed": 3, "normal_geometric": 3, "height": 1,
                 "tangent": 3, "reflection": 3, "shading_rate": 1}


@dataclass(frozen=True)
class PassPlan:
    name: str
    detail: str


@dataclass(frozen=True)
class BufferPlan:
    name: str
    shape: tuple[int, ...]
    dtype: str
    bytes: int


@dataclass(frozen=True)
class TessellationPlan:
    """What displacing one object will make (predicted; ``exact`` for uniform subdivision)."""
    object: str
    material: str
    how: str
    triangles: int
    vertices: int
    bytes: int
    exact: bool


@dataclass(frozen=True)
class Plan:
    width: int
    height: int
    samples: int
    passes: tuple[PassPlan, ...]
    objects: tuple[str, ...]
    materials: tuple[str, ...]
    textures: tuple[str, ...]
    lights: tuple[str, ...]
    aovs: tuple[str, ...]
    buffers: tuple[BufferPlan, ...]
    warnings: tuple[str, ...] = field(default=())
    tessellation: tuple[TessellationPlan, ...] = field(default=())
    # Every effect the render uses; the pipeline picks its kernel variants from this alone.
    features: Features = field(default_factory=Features)

    @property
    def pass_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.passes)

    def buffer_bytes(self) -> int:
        return sum(b.bytes for b in self.buffers)

    def tessellation_bytes(self) -> int:
        return sum(t.bytes for t in self.tessellation)

    def kernels(self) -> tuple[tuple[str, str], ...]:
        """(cache marker, description) of each kernel group the render uses: the pipeline's
        shared kernels and the shading variant of the feature set."""
        from texrender.features import kernel_variant

        variant = kernel_variant(self.features)
        return (("pipeline", "raster, shadow and texture kernels"),
                (variant.key(), variant.label()))

    def kernels_to_compile(self) -> tuple[str, ...]:
        """Descriptions of the kernel groups this machine has not compiled yet."""
        from texrender.kernel_cache import is_compiled

        return tuple(label for name, label in self.kernels() if not is_compiled(name))

    def to_dict(self) -> dict:
        from texrender.kernel_cache import is_compiled

        out = asdict(self)
        out["features"] = self.features.to_dict()
        out["kernels"] = [{"name": label, "compiled": is_compiled(name)}
                          for name, label in self.kernels()]
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def describe(self) -> str:
        lines = [f"image     {self.width} x {self.height}, {self.samples} sample(s) per pixel"]
        lines.append("passes")
        for i, p in enumerate(self.passes, 1):
            lines.append(f"  {i}. {p.name:<14} {p.detail}")
        lines.append(f"objects   {', '.join(self.objects) or '(none)'}")
        lines.append(f"materials {', '.join(self.materials) or '(none)'}")
        lines.append(f"textures  {', '.join(self.textures) or '(none)'}")
        lines.append(f"lights    {', '.join(self.lights) or '(none)'}")
        lines.append(f"aovs      {', '.join(self.aovs) or '(none)'}")
        lines.append("features")
        lines.extend(f"  {line}" for line in self.features.describe() or ["(none)"])
        lines.append("kernels")
        missing = self.kernels_to_compile()
        for _, label in self.kernels():
            status = ("not compiled on this machine yet: the first render compiles it"
                      if label in missing else "compiled on this machine")
            lines.append(f"  {label}  ({status})")
        lines.append("buffers")
        for b in self.buffers:
            shape = " x ".join(str(s) for s in b.shape)
            lines.append(f"  {b.name:<14} {shape:<18} {b.dtype:<8} {_mib(b.bytes)}")
        lines.append(f"  {'total':<14} {'':<18} {'':<8} {_mib(self.buffer_bytes())}")
        if self.tessellation:
            lines.append("tessellation")
            for t in self.tessellation:
                about = "" if t.exact else "~"
                lines.append(f"  {t.object:<14} {t.how:<22} {about}{t.triangles} triangles, "
                             f"{about}{t.vertices} vertices, {about}{_mib(t.bytes)}")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def _plan_tessellation(scene: Scene, warnings: list[str]) -> list[TessellationPlan]:
    """Predict every displaced object's tessellation; refuse one past its max_triangles."""
    from texrender.camera import camera_view
    from texrender.geometry.displace import predict_tessellation
    from texrender.geometry.scene import object_world_mesh

    out: list[TessellationPlan] = []
    view = None
    cache: dict = {}
    r = scene.render
    for i, obj in enumerate(scene.objects):
        material = scene.materials.get(obj.material)
        d = material.displacement if material is not None else None
        if d is None:
            continue
        if view is None:
            view = camera_view(scene.camera, r.width, r.height)
        mesh = object_world_mesh(scene, i, cache)
        name = obj.name or f"objects[{i}]"
        key = f"materials.{material.name}.displacement"
        if d.max_edge_pixels is not None:
            how = f"max_edge_pixels = {d.max_edge_pixels:g}"
            est = predict_tessellation(mesh, max_edge_pixels=d.max_edge_pixels,
                                       clip_from_object=view.clip_from_world, width=r.width,
                                       height=r.height, stop_above=d.max_triangles)
        else:
            how = f"subdivisions = {d.subdivisions or 0}"
            est = predict_tessellation(mesh, subdivisions=d.subdivisions)
        if est.lower_bound > d.max_triangles:
            at_least = "" if est.exact else "at least "
            raise ResourceLimitError(
                f"object {name!r}: {how} would make {at_least}{est.lower_bound} triangles "
                f"({'' if est.exact else '~'}{est.vertices} vertices, {_mib(est.bytes)}), more "
                f"than max_triangles = {d.max_triangles}; use fewer subdivisions or a larger "
                f"max_edge_pixels", file=scene.path, key=key)
        if est.triangles > d.max_triangles:
            warnings.append(f"object {name!r}: {how} may make up to ~{est.triangles} triangles "
                            f"({_mib(est.bytes)}), more than max_triangles = "
                            f"{d.max_triangles}; tessellation stops with an error if it does")
        elif est.triangles > d.warn_triangles:
            about = "" if est.exact else "~"
            warnings.append(f"object {name!r}: {how} makes {about}{est.triangles} triangles "
                            f"({about}{_mib(est.bytes)}), more than warn_triangles = "
                            f"{d.warn_triangles} (the hard limit is max_triangles = "
                            f"{d.max_triangles})")
        out.append(TessellationPlan(name, material.name, how, est.triangles, est.vertices,
                                    est.bytes, est.exact))
    return out


def make_plan(scene: Scene) -> Plan:
    r = scene.render
    w, h, s = r.width, r.height, r.samples
    warnings: list[str] = []

    objects = tuple(o.name for o in scene.objects)
    used_materials: list[str] = []
    for o in scene.objects:
        if o.material not in used_materials:
            used_materials.append(o.material)
    textures: list[str] = []
    for name in used_materials:
        mat = scene.materials.get(name)
        for _, tex in (material_texture_refs(mat) if mat is not None else ()):
            if tex not in textures:
                textures.append(tex)
    unused = [t for t in scene.textures if t not in textures]
    if unused:
        warnings.append(f"textures not used by any object are not loaded: {', '.join(unused)}")

    lights = tuple(l.name for l in scene.lights)
    if not scene.lights and not any(r.ambient):
        warnings.append("no lights and no ambient light: every surface renders black")
    for l in scene.lights:
        if l.intensity == 0.0:
            warnings.append(f"light {l.name!r} has intensity 0 and contributes nothing")
    if not scene.objects:
        warnings.append("the scene has no objects: the image is the background")

    passes = []
    if textures:
        passes.append(PassPlan("textures", f"load {len(textures)} texture(s)"))
    passes.append(PassPlan("geometry", f"{len(objects)} object(s) to world space"))
    tessellation = _plan_tessellation(scene, warnings)
    predicted = iter(tessellation)
    for o in scene.objects:
        d = scene.materials[o.material].displacement if o.material in scene.materials else None
        if d is not None:
            how = (f"{d.subdivisions} uniform subdivision level(s)" if d.subdivisions is not None
                   else f"adaptive to {d.max_edge_pixels:g} px edges" if d.max_edge_pixels
                   else "vertices as they are")
            t = next(predicted)
            about = "" if t.exact else "~"
            passes.append(PassPlan(f"displace:{o.name}", f"tessellate ({how}, {about}"
                                   f"{t.triangles} triangles, {about}{_mib(t.bytes)}), "
                                   f"displace by {d.texture!r} x {d.scale:g}; every pass "
                                   "sees it"))
    passes.append(PassPlan("raster", f"camera pass, {s} sample(s)/px, visibility buffer"))
    shadow_bytes = 0
    for l in scene.lights:
        sh = l.shadow
        if sh.technique == "none":
            continue
        if sh.technique == "raytraced":
            passes.append(PassPlan(f"shadow:{l.name}", "raytraced: rays to the light (BVH)"))
            continue
        kind = {"directional": "orthographic, fitted to the visible receivers",
                "spot": "perspective (the cone)", "point": "cube map, 6 faces"}[l.type]
        passes.append(PassPlan(f"shadow:{l.name}", f"{sh.technique}: depth pass "
                               f"{sh.resolution}x{sh.resolution}, {kind}"))
        shadow_bytes += map_bytes(l)
    env = scene.environment
    reflective = [m for m in used_materials
                  if m in scene.materials and scene.materials[m].reflect is not None]
    env_used = env is not None and bool(env.visible or env.ambient > 0 or reflective)
    if env_used:
        uses = [u for u, on in (("background", env.visible), ("ambient", env.ambient > 0),
                                (f"reflections ({', '.join(reflective)})", bool(reflective)))
                if on]
        rough = glossy_materials(scene, used_materials)
        levels = (f"MIP levels and roughness levels (glossy: {', '.join(rough)})" if rough
                  else "MIP levels (no glossy material: no roughness prefiltering)")
        passes.append(PassPlan("environment", f"{env.mapping} map, {levels}; for "
                               f"{', '.join(uses)}"))
    elif reflective:
        warnings.append(f"materials {', '.join(reflective)} reflect, but the scene has no "
                        "[environment]: nothing to reflect")
    lighting = f"{len(lights)} light(s)" + (", ambient" if any(r.ambient) else "")
    where = {"pixel": "once per pixel and triangle", "sample": "at every covered sample",
             "adaptive": "once per pixel and triangle"}[r.shading]
    passes.append(PassPlan("shade", f"deferred, {lighting}, {where}"))
    if r.shading == "adaptive" and s > 1:
        passes.append(PassPlan("refine", "again at every covered sample where a neighbour "
                               f"differs by > {r.adaptive_threshold:g}"))

    buffers = [
        BufferPlan("visibility", (h, w, s), "int32+f32", h * w * s * _BYTES_PER_SAMPLE),
        BufferPlan("beauty", (h, w, 3), "float32", h * w * 3 * 4),
        BufferPlan("alpha", (h, w), "float32", h * w * 4),
    ]
    if shadow_bytes:
        buffers.append(BufferPlan("shadow maps", (shadow_bytes // 4,), "float32", shadow_bytes))
    for a in r.aovs:
        if a == "light_depth":
            continue
        c = len(scene.lights) if a == "shadow" else _AOV_CHANNELS[a]
        shape = (h, w) if c == 1 else (h, w, c)
        buffers.append(BufferPlan(f"aov.{a}", shape, "float32", h * w * c * 4))

    return Plan(width=w, height=h, samples=s, passes=tuple(passes), objects=objects,
                materials=tuple(used_materials), textures=tuple(textures), lights=lights,
                aovs=tuple(r.aovs), buffers=tuple(buffers), warnings=tuple(warnings),
                tessellation=tuple(tessellation),
                features=scene_features(scene, used_materials, textures, env_used))


def glossy_materials(scene, used_materials) -> list[str]:
    """The used materials whose reflections are glossy (roughness > 0): only they need the
    environment's prefiltered roughness levels."""
    return [m for m in used_materials if m in scene.materials
            and scene.materials[m].reflect is not None
            and scene.materials[m].reflect.strength > 0
            and scene.materials[m].reflect.roughness > 0]
