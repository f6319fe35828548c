"""The feature set of a scene: which effects its render uses, computed once by the plan.

:class:`Features` is pure data (no numba), hashable and comparable, so it can key compiled
kernel variants: the pipeline asks for the shading variant of ``plan.features`` and runs
only the passes the plan lists. An effect outside the feature set is neither compiled nor
loaded nor branched over (issue #19).

What the shading kernel is specialised on is the :class:`ShadeVariant` of a feature set
(:meth:`Features.shade_variant`): the switches that remove whole blocks of its code, those
with lookups or loops behind them (shadow filters, texture slots, the environment batch).
Features whose code is a few operations (light kinds, blend modes, Fresnel, the AOV writes)
stay run-time branches in every variant: specialising on them multiplied the variants (58
distinct ones in the test suite instead of 34) for no measurable gain. They are listed so that
``texrender plan`` shows them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from texrender.scene.model import Scene, TextureBinding

_MAP_TECHNIQUES = frozenset({"hard", "pcf", "pcss", "vsm"})
_PROJECTION = {"directional": "orthographic", "spot": "perspective", "point": "cube"}


@dataclass(frozen=True)
class ShadeVariant:
    """The compile-time switches of one shading kernel variant (one per distinct value).

    Each switch removes a block of the kernel when False; the names are what ``texrender
    plan`` prints. Two scenes with the same variant share one compiled kernel.
    """
    shadow_maps: bool = False      # hard / pcf / pcss / vsm lookups
    local_maps: bool = False       # perspective or cube shadow maps (spot and point lights)
    pcss: bool = False             # PCSS blocker search and penumbra
    vsm: bool = False              # variance shadow maps
    raytraced: bool = False        # BVH shadow rays
    albedo_texture: bool = False   # albedo slot bound to a texture
    slot_textures: bool = False    # specular or emission bound to a texture
    layers: bool = False           # albedo layer stack (mix, multiply, add, screen, day_night)
    normal_map: bool = False
    bump: bool = False
    displacement: bool = False     # displaced objects' height, for the height AOV
    environment: bool = False      # an [environment] the shading pass reads (and its ambient)
    env_background: bool = False   # the map seen where nothing is hit
    reflection: bool = False       # reflective materials (the deferred batch)

    def switches(self) -> tuple[str, ...]:
        """The names of the switches that are on, in field order."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name))

    def label(self) -> str:
        """A short, stable name for messages: ``shade[shadow_maps,albedo_texture]``."""
        return f"shade[{','.join(self.switches()) or 'plain'}]"

    def key(self) -> str:
        """A stable identifier (for cache markers): the switches as bits."""
        bits = "".join("1" if getattr(self, f.name) else "0" for f in fields(self))
        return f"shade-{int(bits[::-1], 2):06x}"


FULL_VARIANT = ShadeVariant(**{f.name: True for f in fields(ShadeVariant)})
"""Every switch on: the kernel that renders any scene (for tests and comparisons)."""

VARIANT_ENV = "TEXRENDER_SHADE_VARIANT"
"""``TEXRENDER_SHADE_VARIANT=full`` renders every scene with :data:`FULL_VARIANT` instead of
the scene's own variant. The images are the same (tests/test_goldens.py checks every example
scene bit for bit); the test suite sets it so that its hundreds of small scenes share one
compiled kernel instead of compiling thirty-odd variants on a cold cache."""


def kernel_variant(features: "Features") -> ShadeVariant:
    """The shading variant a render of ``features`` runs: its own, or the full one under
    ``TEXRENDER_SHADE_VARIANT=full``."""
    import os

    value = os.environ.get(VARIANT_ENV, "")
    if value == "full":
        return FULL_VARIANT
    if value not in ("", "exact"):
        from texrender.errors import UsageError

        raise UsageError(f"{VARIANT_ENV}={value!r}: use 'exact' (the default) or 'full'")
    return features.shade_variant()


@dataclass(frozen=True)
class Features:
    """Every effect a render of the scene uses. Sets are frozensets of names."""
    light_kinds: frozenset[str] = frozenset()        # directional, point, spot
    shadow_techniques: frozenset[str] = frozenset()  # hard, pcf, pcss, vsm, raytraced
    map_projections: frozenset[str] = frozenset()    # orthographic, perspective, cube
    texture_filters: frozenset[str] = frozenset()    # of the textures the render loads
    blends: frozenset[str] = frozenset()             # layer blend modes used
    albedo_texture: bool = False
    slot_textures: bool = False
    normal_map: bool = False
    bump: bool = False
    displacement: bool = False
    environment: str | None = None                   # latlong | cube | sphere, when used
    env_ambient: bool = False
    env_background: bool = False
    reflection: bool = False
    fresnel: bool = False
    glossy: bool = False
    box: bool = False
    uv_sets: int = 1
    aovs: frozenset[str] = frozenset()

    def shade_variant(self) -> ShadeVariant:
        return ShadeVariant(
            shadow_maps=bool(self.shadow_techniques & _MAP_TECHNIQUES),
            local_maps=bool(self.map_projections & {"perspective", "cube"}),
            pcss="pcss" in self.shadow_techniques,
            vsm="vsm" in self.shadow_techniques,
            raytraced="raytraced" in self.shadow_techniques,
            albedo_texture=self.albedo_texture,
            slot_textures=self.slot_textures,
            layers=bool(self.blends),
            normal_map=self.normal_map,
            bump=self.bump,
            displacement=self.displacement and "height" in self.aovs,
            environment=self.environment is not None,
            env_background=self.env_background,
            reflection=self.reflection,
        )

    def to_dict(self) -> dict:
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, frozenset):
                out[k] = sorted(v)
        return out

    def describe(self) -> list[str]:
        """One line per feature that is on, for ``texrender plan``."""
        lines = []
        for k, v in self.to_dict().items():
            if v in (False, None, [], 0) or (k == "uv_sets" and v == 1):
                continue
            lines.append(f"{k:<18} {', '.join(v) if isinstance(v, list) else v}")
        return lines


def _binding_texture(value) -> str | None:
    if isinstance(value, str):
        return value
    if isinstance(value, TextureBinding):
        return value.texture
    return None


def scene_features(scene: Scene, used_materials, textures, env_used: bool) -> Features:
    """The features of rendering ``scene`` with the materials objects use, the textures the
    plan loads and (``env_used``) its environment pass."""
    mats = [scene.materials[m] for m in used_materials if m in scene.materials]
    kinds = frozenset(l.type for l in scene.lights)
    techniques = frozenset(l.shadow.technique for l in scene.lights
                           if l.shadow.technique != "none")
    projections = frozenset(_PROJECTION[l.type] for l in scene.lights
                            if l.shadow.technique in _MAP_TECHNIQUES)
    filters = frozenset(scene.textures[t].filter for t in textures if t in scene.textures)
    blends = frozenset(layer.blend for m in mats for layer in m.layers)
    reflective = [m for m in mats if m.reflect is not None and m.reflect.strength > 0]
    env = scene.environment if env_used else None
    uv_sets = 1 + max([b.uv for m in mats for b in _bindings(m)] + [0])
    return Features(
        light_kinds=kinds,
        shadow_techniques=techniques,
        map_projections=projections,
        texture_filters=filters,
        blends=blends,
        albedo_texture=any(_binding_texture(m.albedo) is not None for m in mats),
        slot_textures=any(_binding_texture(m.specular) is not None
                          or _binding_texture(m.emission) is not None for m in mats),
        normal_map=any(m.normal_map is not None for m in mats),
        bump=any(m.bump is not None for m in mats),
        displacement=any(m.displacement is not None for m in mats),
        environment=env.mapping if env is not None else None,
        env_ambient=env is not None and env.ambient > 0,
        env_background=env is not None and env.visible,
        reflection=env is not None and bool(reflective),
        fresnel=env is not None and any(m.reflect.fresnel != "none" for m in reflective),
        glossy=env is not None and any(m.reflect.roughness > 0 for m in reflective),
        box=env is not None and env.box_min is not None,
        uv_sets=uv_sets,
        aovs=frozenset(scene.render.aovs),
    )


def _bindings(material):
    """Every binding-like part of a material that names a uv set."""
    for value in (material.albedo, material.specular, material.emission, material.mask):
        if isinstance(value, TextureBinding):
            yield value
    yield from material.layers
    for part in (material.bump, material.normal_map, material.displacement):
        if part is not None and hasattr(part, "uv"):
            yield part
