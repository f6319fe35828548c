"""The scene as validated, frozen records.

TOML keys = dataclass fields = ``--set`` paths = error paths. Each field carries its own
documentation in ``metadata`` (``doc``, and where they apply ``choices``, ``min``/``max``,
``unit``), so the loader validates from it and ``docs/scene-format.md`` is checked against it.
Vectors are tuples of Python floats; file paths are absolute ``Path`` objects (the loader
resolves them relative to the scene file).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

RGB = tuple[float, float, float]
Vec3 = tuple[float, float, float]


def fld(default, doc: str, *, choices=None, min=None, max=None, min_exclusive=False,
        unit: str | None = None, factory=None):
    """A dataclass field with the metadata the loader validates against."""
    meta = {"doc": doc, "choices": choices, "min": min, "max": max,
            "min_exclusive": min_exclusive, "unit": unit}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


MESH_TYPES = ("plane", "cube", "sphere", "cylinder", "cone", "torus")
AOV_NAMES = ("depth", "normal", "uv", "uv1", "albedo", "mip_level", "shadow", "shadow_test",
             "light_depth", "normal_perturbed", "normal_geometric", "height", "tangent",
             "reflection", "shading_rate")
SHADING_MODES = ("pixel", "sample", "adaptive")
MAX_SAMPLES = 256
BLEND_MODES = ("mix", "multiply", "add", "screen", "day_night")
MAX_UV_SETS = 4


@dataclass(frozen=True)
class RenderSettings:
    width: int = fld(640, "image width", min=1, unit="pixels")
    height: int = fld(360, "image height", min=1, unit="pixels")
    samples: int = fld(1, "anti-aliasing samples per pixel (box filter)", min=1,
                       max=MAX_SAMPLES)
    shading: str = fld("pixel", "where shading runs: once per pixel and triangle (pixel), at "
                       "every covered sample (sample), or per pixel, then per sample where "
                       "neighbouring pixels differ (adaptive)", choices=SHADING_MODES)
    adaptive_threshold: float = fld(0.02, "adaptive: re-shade a pixel per sample where a "
                                    "neighbour differs by more than this, in c / (1 + c) per "
                                    "channel", min=0.0)
    background: RGB = fld((0.0, 0.0, 0.0), "linear RGB where nothing is hit")
    ambient: RGB = fld((0.0, 0.0, 0.0), "constant ambient light, times albedo")
    aovs: tuple[str, ...] = fld((), "extra outputs", choices=AOV_NAMES)
    exposure: float = fld(0.0, "PNG exposure, in stops (PNG only; EXR stays linear)",
                          unit="stops")


@dataclass(frozen=True)
class Camera:
    type: str = fld("perspective", "projection", choices=("perspective", "orthographic"))
    eye: Vec3 = fld((0.0, 0.0, 5.0), "camera position", unit="world units")
    look_at: Vec3 = fld((0.0, 0.0, 0.0), "point the camera looks at", unit="world units")
    up: Vec3 = fld((0.0, 1.0, 0.0), "up direction (any vector; a parallel one is replaced)")
    fov: float = fld(40.0, "vertical field of view (perspective)", min=0.0, max=179.0,
                     min_exclusive=True, unit="degrees")
    view_height: float = fld(2.0, "height of the view (orthographic)", min=0.0,
                             min_exclusive=True, unit="world units")
    near: float = fld(0.1, "near clipping distance", min=0.0, min_exclusive=True,
                      unit="world units")
    far: float = fld(100.0, "far clipping distance (> near)", min=0.0, min_exclusive=True,
                     unit="world units")


@dataclass(frozen=True)
class Synth:
    """A texture grown from a small sample by Efros-Leung synthesis (docs/texture-synthesis.md),
    cached on disk so a re-render does not redo it."""
    sample: Path = fld(None, "sample image, relative to the scene (keep it small, e.g. 64x64)")
    size: tuple[int, int] = fld((512, 512), "output [width, height]", min=1, max=8192,
                                unit="texels")
    window: int = fld(11, "neighbourhood window (odd): larger follows bigger structures, "
                      "costs more", min=3, max=101)
    seed: int = fld(0, "random seed: the same seed gives the same texture", min=0)
    tileable: bool = fld(False, "grow on a torus so the result wraps seamlessly")
    wrap_sample: bool = fld(False, "also use windows that wrap around the sample")


@dataclass(frozen=True)
class Texture:
    name: str = fld("", "the texture's name (its key under [textures])")
    file: Path | None = fld(None, "image file (PNG, JPEG, EXR, HDR, TIFF), relative to the scene")
    procedural: str | None = fld(None, "procedural pattern instead of a file", choices=("checker",))
    synth: Synth | None = fld(None, "grow the texture from a sample: { sample, size, window, "
                              "seed, tileable }")
    size: tuple[int, int] = fld((1024, 1024), "procedural texture size [width, height]",
                                min=1, unit="texels")
    checks: tuple[int, int] = fld((8, 8), "checker squares [across, down]", min=1)
    colors: tuple[RGB, RGB] = fld(((0.8, 0.8, 0.8), (0.2, 0.2, 0.2)),
                                  "checker colours (linear RGB), first at uv (0, 0)")
    filter: str = fld("bilinear", "filtering: nearest | bilinear | trilinear (MIP) | "
                      "anisotropic (MIP probes along the footprint) | sat (summed-area box)",
                      choices=("nearest", "bilinear", "trilinear", "anisotropic", "sat"))
    lod_bias: float = fld(-1.0, "added to the MIP level the footprint selects; scales the "
                          "footprint by 2^lod_bias (trilinear, anisotropic spread, sat box). "
                          "The default -1 picks the level where a texel covers the pixel (the "
                          "OpenGL rule); 0 is pbrt's, one level blurrier", min=-16.0, max=16.0,
                          unit="levels")
    max_anisotropy: int = fld(16, "most probes along the footprint's major axis (anisotropic)",
                              min=1, max=64)
    wrap: str = fld("repeat", "wrap mode outside [0, 1]", choices=("repeat", "clamp", "mirror"))
    colorspace: str = fld("auto", "how texel values are decoded: auto = sRGB for 8/16-bit "
                          "integer files, linear for float files and procedurals",
                          choices=("auto", "srgb", "linear"))


@dataclass(frozen=True)
class TextureBinding:
    """A texture bound to a material slot, with its uv set and uv transform.

    The lookup coordinate is ``R(rotate) @ (scale * uv) + offset`` (rotation about uv (0, 0)).
    """
    texture: str = fld("", "texture name")
    uv: int = fld(0, "uv set (0 = uv0, 1 = uv1, ...)", min=0, max=MAX_UV_SETS - 1)
    scale: tuple[float, float] = fld((1.0, 1.0), "uv scale")
    offset: tuple[float, float] = fld((0.0, 0.0), "uv offset, added after scale and rotate")
    rotate: float = fld(0.0, "uv rotation, counter-clockwise", unit="degrees")


@dataclass(frozen=True)
class Layer:
    """One layer of a material's albedo stack, applied in order on top of the albedo slot."""
    texture: str = fld("", "texture name")
    blend: str = fld("mix", "how the layer combines with the colour below: mix (lerp by "
                     "factor x mask), multiply, add, screen, day_night (the classic day/night "
                     "globe: this layer is the night side)", choices=BLEND_MODES)
    factor: float = fld(1.0, "strength of the layer", min=0.0, max=1.0)
    mask: str | None = fld(None, "mix: texture whose first channel scales factor per texel "
                           "(default: the material's mask)")
    uv: int = fld(0, "uv set", min=0, max=MAX_UV_SETS - 1)
    scale: tuple[float, float] = fld((1.0, 1.0), "uv scale")
    offset: tuple[float, float] = fld((0.0, 0.0), "uv offset")
    rotate: float = fld(0.0, "uv rotation, counter-clockwise", unit="degrees")
    overlap: float = fld(0.1, "day_night: width of the twilight band in N.L", min=0.0)
    night_gain: float = fld(2.5, "day_night: brightness of the night side", min=0.0)


@dataclass(frozen=True)
class Bump:
    """Bump mapping: the texture's first channel is a height field; only its derivatives
    perturb the shading normal (the silhouette does not change)."""
    texture: str = fld("", "height texture (data: never sRGB-decoded unless asked)")
    scale: float = fld(0.02, "height in world units per unit texel value", unit="world units")
    uv: int = fld(0, "uv set", min=0, max=MAX_UV_SETS - 1)
    uv_scale: tuple[float, float] = fld((1.0, 1.0), "uv scale of the lookup")


@dataclass(frozen=True)
class NormalMap:
    """A tangent-space normal map (RGB = XYZ * 0.5 + 0.5)."""
    texture: str = fld("", "normal texture (data)")
    strength: float = fld(1.0, "scales the tangent-plane part of the normal", min=0.0)
    convention: str = fld("opengl", "green up (opengl) or down (directx)",
                          choices=("opengl", "directx"))
    uv: int = fld(0, "uv set", min=0, max=MAX_UV_SETS - 1)
    uv_scale: tuple[float, float] = fld((1.0, 1.0), "uv scale of the lookup")


@dataclass(frozen=True)
class Displacement:
    """True displacement: the mesh is tessellated and its vertices move along their normals by
    scale * (texel - midlevel); every pass (camera, shadows) sees the moved surface."""
    texture: str = fld("", "height texture (data)")
    scale: float = fld(0.1, "world units per unit texel value", unit="world units")
    midlevel: float = fld(0.5, "texel value that does not move")
    subdivisions: int | None = fld(None, "uniform 1-to-4 subdivision levels", min=0, max=10)
    max_edge_pixels: float | None = fld(None, "adaptive: split edges longer than this on screen "
                                        "(4 when neither this nor subdivisions is given)",
                                        min=0.0, min_exclusive=True, unit="pixels")
    # The ceiling 1 << 26 (67M triangles, ~4 GiB of mesh) keeps a typo from asking for terabytes.
    max_triangles: int = fld(4_000_000, "hard triangle budget of this object after "
                             "tessellation: beyond it the plan refuses the render", min=1,
                             max=1 << 26)
    warn_triangles: int = fld(1_000_000, "soft triangle budget: beyond it the plan warns",
                              min=1)


@dataclass(frozen=True)
class Reflect:
    """Mirror and glossy reflection of the [environment] (docs/environment-maps.md)."""
    strength: float = fld(1.0, "how much of the environment the surface reflects", min=0.0,
                          max=1.0)
    fresnel: str = fld("none", "none (constant strength) or schlick (grows to 1 at grazing "
                       "angles, from ior)", choices=("none", "schlick"))
    ior: float = fld(1.5, "index of refraction for schlick", min=1.0)
    roughness: float = fld(0.0, "0 = mirror; larger looks up a prefiltered, blurrier map",
                           min=0.0, max=1.0)


@dataclass(frozen=True)
class Material:
    name: str = fld("", "the material's name (its key under [materials])")
    albedo: RGB | str | TextureBinding = fld(
        (0.8, 0.8, 0.8), "diffuse reflectance: linear RGB, a texture name, or a binding "
        "{ texture, uv, scale, offset, rotate }")
    specular: RGB | str | TextureBinding = fld(
        (0.0, 0.0, 0.0), "Blinn-Phong specular reflectance (normalised lobe): RGB, texture or "
        "binding")
    shininess: float = fld(32.0, "Blinn-Phong exponent", min=0.0)
    emission: RGB | str | TextureBinding = fld(
        (0.0, 0.0, 0.0), "emitted radiance added to the reflected light: RGB, texture or binding")
    mask: str | TextureBinding | None = fld(
        None, "default mask of mix layers (first channel, 0..1): texture or binding")
    layers: tuple[Layer, ...] = fld((), "albedo layer stack, applied in order")
    bump: Bump | None = fld(None, "bump map { texture, scale }")
    normal_map: NormalMap | None = fld(None, "tangent-space normal map { texture, strength, "
                                       "convention }")
    displacement: Displacement | None = fld(None, "displacement { texture, scale, midlevel, "
                                            "subdivisions | max_edge_pixels }")
    reflect: Reflect | None = fld(None, "environment reflection { strength, fresnel, ior, "
                                  "roughness }")


SHADOW_TECHNIQUES = ("none", "hard", "pcf", "pcss", "vsm", "raytraced")


@dataclass(frozen=True)
class Shadow:
    """How a light casts shadows (docs/shadows.md). Biases are in world units or shadow texels,
    never in normalised depth, so they keep their meaning whatever the depth range."""
    technique: str = fld("pcf", "none | hard (one compare) | pcf (filtered compares) | pcss "
                         "(soft: penumbra from light_size) | vsm (variance shadow map) | "
                         "raytraced (exact, BVH)", choices=SHADOW_TECHNIQUES)
    resolution: int = fld(2048, "shadow map size per side (per cube face for point lights)",
                          min=16, max=16384, unit="texels")
    bias: float = fld(0.0, "constant depth bias", min=0.0, unit="world units")
    slope_bias: float = fld(1.0, "depth bias per unit of tan(angle to the light), in shadow "
                            "texels", min=0.0, unit="texels")
    normal_bias: float = fld(1.0, "offset of the looked-up point along the surface normal",
                             min=0.0, unit="texels")
    kernel: int | None = fld(None, "pcf: filter width (default 1: bilinear PCF over 2 x 2 "
                             "texels); pcss: taps per side; vsm: blur width; raytraced: rays "
                             "per side (defaults 5)", min=1, max=31, unit="texels")
    light_size: float = fld(0.0, "pcss (and raytraced soft shadows): point/spot: radius of "
                            "the emitter in world units; directional: angular diameter in "
                            "degrees (the Sun: 0.53)", min=0.0)
    extent: float | None = fld(None, "directional: half-width of the orthographic shadow "
                               "camera (default: fitted to what the camera sees)", min=0.0,
                               min_exclusive=True, unit="world units")


@dataclass(frozen=True)
class Light:
    type: str = fld("directional", "light type", choices=("directional", "point", "spot"))
    name: str = fld("", "name used in outputs; default light<index>")
    direction: Vec3 = fld((0.0, -1.0, 0.0), "direction the light travels (directional, spot)")
    position: Vec3 = fld((0.0, 5.0, 0.0), "position (point, spot)", unit="world units")
    color: RGB = fld((1.0, 1.0, 1.0), "linear RGB colour, multiplies intensity")
    intensity: float = fld(1.0, "directional: irradiance on a surface facing the light "
                           "(W/m^2); point/spot: radiant intensity (W/sr), falling off as 1/d^2",
                           min=0.0)
    cone_angle: float = fld(30.0, "spot: half-angle from the axis to the cone's edge",
                            min=0.0, max=90.0, min_exclusive=True, unit="degrees")
    cone_softness: float = fld(0.2, "spot: fraction of cone_angle over which the edge fades",
                               min=0.0, max=1.0)
    shadow: Shadow = fld(Shadow(), "shadow settings: a table { technique, resolution, ... }")


@dataclass(frozen=True)
class Object:
    name: str = fld("", "name used in messages; default objects[<index>]")
    mesh: str | None = fld(None, "built-in mesh", choices=MESH_TYPES)
    file: Path | None = fld(None, "mesh file (OBJ or PLY), relative to the scene")
    size: tuple[float, ...] | None = fld(None, "plane: [x, z] extent (default [2, 2]); "
                                         "cube: edge length or [x, y, z] (default 1)",
                                         min=0.0, min_exclusive=True, unit="world units")
    radius: float | None = fld(None, "sphere, cylinder, cone, torus (major radius); default 1",
                               min=0.0, min_exclusive=True, unit="world units")
    minor_radius: float | None = fld(None, "torus tube radius; default 0.25", min=0.0,
                                     min_exclusive=True, unit="world units")
    height: float | None = fld(None, "cylinder, cone; default 2", min=0.0, min_exclusive=True,
                               unit="world units")
    segments: tuple[int, int] | None = fld(None, "tessellation [around, along]: sphere/torus "
                                           "default [64, 32], cylinder/cone [64, 1], "
                                           "plane [1, 1]", min=1)
    translate: Vec3 = fld((0.0, 0.0, 0.0), "translation", unit="world units")
    rotate: Vec3 = fld((0.0, 0.0, 0.0), "rotation about x, then y, then z", unit="degrees")
    scale: Vec3 = fld((1.0, 1.0, 1.0), "scale (a single number scales uniformly)")
    matrix: tuple[tuple[float, ...], ...] | None = fld(
        None, "4x4 world_from_object matrix, rows (replaces translate/rotate/scale)")
    material: str = fld("", "material name")
    cull_backfaces: bool = fld(False, "skip triangles facing away from the camera")


@dataclass(frozen=True)
class Environment:
    """A distant (or box-projected local) environment around the scene."""
    file: Path = fld(None, "image: lat-long, a cube (strip/cross, or a path with {face}) or a "
                     "sphere map, relative to the scene")
    mapping: str = fld("latlong", "how the image maps directions",
                       choices=("latlong", "sphere", "cube"))
    rotate: float = fld(0.0, "rotation about the up (+y) axis", unit="degrees")
    intensity: float = fld(1.0, "scales every value", min=0.0)
    visible: bool = fld(True, "seen as the background where nothing is hit")
    ambient: float = fld(0.0, "diffuse light from the environment (spherical harmonics "
                         "irradiance) times albedo; 0 = off", min=0.0)
    box_min: Vec3 | None = fld(None, "local map: the box it was captured in (parallax "
                               "correction), min corner", unit="world units")
    box_max: Vec3 | None = fld(None, "local map: max corner", unit="world units")
    centre: Vec3 | None = fld(None, "local map: where it was captured (default: box centre)",
                              unit="world units")


@dataclass(frozen=True)
class Scene:
    path: Path | None
    render: RenderSettings
    camera: Camera
    textures: Mapping[str, Texture] = field(default_factory=lambda: MappingProxyType({}))
    materials: Mapping[str, Material] = field(default_factory=lambda: MappingProxyType({}))
    lights: tuple[Light, ...] = ()
    objects: tuple[Object, ...] = ()
    environment: Environment | None = None

    @property
    def directory(self) -> Path:
        return self.path.parent if self.path is not None else Path.cwd()
