"""Small parameter tables the shading kernel reads: materials, lights, render constants.

Packing parameters into a few float32/int32 rows keeps the kernel signature short and its
inner loop free of Python objects. Column indices are named here and used by the kernel.
"""

from __future__ import annotations

import math

import numpy as np

from texrender.shading.records import Materials

# Material rows (float32): constants, used where a slot has no texture.
MAT_ALBEDO = 0      # 3: linear RGB
MAT_SPECULAR = 3    # 3: Blinn-Phong specular reflectance
MAT_SHININESS = 6
MAT_EMISSION = 7    # 3: emitted radiance
MAT_BUMP_SCALE = 10      # world units per unit texel value
MAT_NORMAL_STRENGTH = 11
MAT_NORMAL_DIRECTX = 12  # 1: green channel points down (DirectX convention)
MAT_DISP_SCALE = 13
MAT_DISP_MIDLEVEL = 14
MAT_REFLECT = 15         # reflection strength (0: none)
MAT_FRESNEL = 16         # 1: Schlick
MAT_F0 = 17              # Schlick reflectance at normal incidence, ((ior - 1) / (ior + 1))^2
MAT_ROUGHNESS = 18
MAT_SIZE = 20
# Material texture slots (int32): binding row or -1, and the layer stack's binding rows.
MATI_ALBEDO = 0
MATI_SPECULAR = 1
MATI_EMISSION = 2
MATI_MASK = 3
MATI_LAYER_FIRST = 4
MATI_LAYER_COUNT = 5
MATI_BUMP = 6
MATI_NORMAL_MAP = 7
MATI_DISPLACEMENT = 8
MATI_SIZE = 12

# Binding rows: a texture bound to a slot or a layer, with its uv set and uv transform.
B_TEXTURE = 0       # int: texture row in the texture table
B_UV = 1            # int: uv set
B_BLEND = 2         # int: layer blend mode (BLEND_*), -1 for a plain slot
B_MASK = 3          # int: binding row of the layer's mask, or -1
BI_SIZE = 4
B_SCALE = 0         # float 2
B_OFFSET = 2        # float 2
B_COS = 4           # cos(rotate)
B_SIN = 5           # sin(rotate)
B_FACTOR = 6
B_OVERLAP = 7
B_NIGHT_GAIN = 8
BF_SIZE = 12

BLEND_MIX, BLEND_MULTIPLY, BLEND_ADD, BLEND_SCREEN, BLEND_DAY_NIGHT = 0, 1, 2, 3, 4
_BLENDS = {"mix": BLEND_MIX, "multiply": BLEND_MULTIPLY, "add": BLEND_ADD,
           "screen": BLEND_SCREEN, "day_night": BLEND_DAY_NIGHT}

# Light rows (float32).
LIGHT_DIRECTIONAL, LIGHT_POINT, LIGHT_SPOT = 0, 1, 2
L_TYPE = 0
L_RADIANCE = 1      # 3: colour * intensity
L_DIRECTION = 4     # 3: unit vector, the direction the light travels
L_POSITION = 7      # 3
L_COS_OUTER = 10    # spot: cos of the cone half-angle
L_COS_INNER = 11    # spot: cos of the angle where the fade to the edge starts
L_SIZE = 16

# Render constants (float32).
P_BACKGROUND = 0    # 3
P_AMBIENT = 3       # 3
P_SHADING = 6       # which fragments shade_rows shades (SHADE_PIXEL, SHADE_SAMPLE, SHADE_REFINE)
P_FOOTPRINT = 7     # texture footprint per fragment, in pixel widths: 1, or 1/sqrt(S) per sample
P_SIZE = 8

# AOV request bits.
AOV_DEPTH, AOV_NORMAL, AOV_UV, AOV_ALBEDO, AOV_UV1, AOV_MIP = 1, 2, 4, 8, 16, 32
AOV_SHADOW, AOV_SHADOW_TEST = 64, 128
AOV_NORMAL_PERTURBED, AOV_NORMAL_GEOMETRIC, AOV_HEIGHT, AOV_TANGENT = 256, 512, 1024, 2048
AOV_REFLECTION = 4096
AOV_SHADING_RATE = 8192
# P_SHADING values: each triangle of a pixel once (at the centroid of its samples); every
# covered sample at its own position; per sample, only the pixels scratch.refine marks.
SHADE_PIXEL, SHADE_SAMPLE, SHADE_REFINE = 0, 1, 2

# Environment parameters (float32).
E_ACTIVE = 0        # 1: an environment is bound
E_VISIBLE = 1       # 1: it is the background
E_AMBIENT = 2       # SH irradiance strength
E_BOX = 3           # 1: box-projected local map
E_BOX_MIN = 4       # 3
E_BOX_MAX = 7       # 3
E_CENTRE = 10       # 3
E_SIZE = 16
AOV_BITS = {"depth": AOV_DEPTH, "normal": AOV_NORMAL, "uv": AOV_UV, "albedo": AOV_ALBEDO,
            "uv1": AOV_UV1, "mip_level": AOV_MIP, "shadow": AOV_SHADOW,
            "shadow_test": AOV_SHADOW_TEST, "light_depth": 0,
            "normal_perturbed": AOV_NORMAL_PERTURBED, "normal_geometric": AOV_NORMAL_GEOMETRIC,
            "height": AOV_HEIGHT, "tangent": AOV_TANGENT, "reflection": AOV_REFLECTION,
            "shading_rate": AOV_SHADING_RATE}

_LIGHT_TYPES = {"directional": LIGHT_DIRECTIONAL, "point": LIGHT_POINT, "spot": LIGHT_SPOT}


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


class _Bindings:
    def __init__(self, texture_index):
        self.texture_index = texture_index
        self.ints: list[list[int]] = []
        self.floats: list[list[float]] = []

    def add(self, texture, uv=0, scale=(1.0, 1.0), offset=(0.0, 0.0), rotate=0.0,
            blend=-1, mask=-1, factor=1.0, overlap=0.0, night_gain=0.0) -> int:
        r = math.radians(rotate)
        self.ints.append([self.texture_index(texture), uv, blend, mask])
        row = [0.0] * BF_SIZE
        row[B_SCALE:B_SCALE + 2] = scale
        row[B_OFFSET:B_OFFSET + 2] = offset
        row[B_COS] = math.cos(r)
        row[B_SIN] = math.sin(r)
        row[B_FACTOR] = factor
        row[B_OVERLAP] = overlap
        row[B_NIGHT_GAIN] = night_gain
        self.floats.append(row)
        return len(self.ints) - 1

    def slot(self, value) -> int:
        """Binding row of a slot value (texture name or TextureBinding), -1 for a constant."""
        if isinstance(value, str):
            return self.add(value)
        if value is None or isinstance(value, tuple):
            return -1
        return self.add(value.texture, value.uv, value.scale, value.offset, value.rotate)

    def arrays(self):
        n = max(len(self.ints), 1)
        ints = np.full((n, BI_SIZE), -1, dtype=np.int32)
        floats = np.zeros((n, BF_SIZE), dtype=np.float32)
        if self.ints:
            ints[:len(self.ints)] = self.ints
            floats[:len(self.floats)] = self.floats
        return ints, floats


def material_tables(materials, texture_index):
    """records.Materials (mat_f, mat_i, bind_i, bind_f) for each Material in order.

    ``texture_index(name)`` maps a texture name to its row in the texture table.
    """
    n = max(len(materials), 1)
    mat_f = np.zeros((n, MAT_SIZE), dtype=np.float32)
    mat_i = np.full((n, MATI_SIZE), -1, dtype=np.int32)
    bindings = _Bindings(texture_index)
    for m, mat in enumerate(materials):
        for col, value in ((MAT_ALBEDO, mat.albedo), (MAT_SPECULAR, mat.specular),
                           (MAT_EMISSION, mat.emission)):
            mat_f[m, col:col + 3] = value if isinstance(value, tuple) else 1.0
        mat_f[m, MAT_SHININESS] = mat.shininess
        mat_i[m, MATI_ALBEDO] = bindings.slot(mat.albedo)
        mat_i[m, MATI_SPECULAR] = bindings.slot(mat.specular)
        mat_i[m, MATI_EMISSION] = bindings.slot(mat.emission)
        mat_i[m, MATI_MASK] = bindings.slot(mat.mask)
        # Layer rows are contiguous; their masks go after them.
        first = len(bindings.ints)
        for layer in mat.layers:
            bindings.add(layer.texture, layer.uv, layer.scale, layer.offset, layer.rotate,
                         blend=_BLENDS[layer.blend], factor=layer.factor,
                         overlap=layer.overlap, night_gain=layer.night_gain)
        for k, layer in enumerate(mat.layers):
            if layer.mask is not None:
                bindings.ints[first + k][B_MASK] = bindings.add(
                    layer.mask, layer.uv, layer.scale, layer.offset, layer.rotate)
            elif layer.blend == "mix":
                bindings.ints[first + k][B_MASK] = mat_i[m, MATI_MASK]
        mat_i[m, MATI_LAYER_FIRST] = first
        mat_i[m, MATI_LAYER_COUNT] = len(mat.layers)
        if mat.bump is not None:
            mat_i[m, MATI_BUMP] = bindings.add(mat.bump.texture, mat.bump.uv, mat.bump.uv_scale)
            mat_f[m, MAT_BUMP_SCALE] = mat.bump.scale
        if mat.normal_map is not None:
            nm = mat.normal_map
            mat_i[m, MATI_NORMAL_MAP] = bindings.add(nm.texture, nm.uv, nm.uv_scale)
            mat_f[m, MAT_NORMAL_STRENGTH] = nm.strength
            mat_f[m, MAT_NORMAL_DIRECTX] = 1.0 if nm.convention == "directx" else 0.0
        if mat.reflect is not None:
            mat_f[m, MAT_REFLECT] = mat.reflect.strength
            mat_f[m, MAT_FRESNEL] = 1.0 if mat.reflect.fresnel == "schlick" else 0.0
            mat_f[m, MAT_F0] = ((mat.reflect.ior - 1.0) / (mat.reflect.ior + 1.0)) ** 2
            mat_f[m, MAT_ROUGHNESS] = mat.reflect.roughness
        if mat.displacement is not None:
            mat_i[m, MATI_DISPLACEMENT] = bindings.add(mat.displacement.texture)
            mat_f[m, MAT_DISP_SCALE] = mat.displacement.scale
            mat_f[m, MAT_DISP_MIDLEVEL] = mat.displacement.midlevel
    bind_i, bind_f = bindings.arrays()
    return Materials(mat_f, mat_i, bind_i, bind_f)


def material_uv_sets(material) -> list[tuple[str, int]]:
    """(key path suffix, uv set) of every binding of a material, for validation."""
    out = []
    for slot in ("albedo", "specular", "emission", "mask"):
        value = getattr(material, slot)
        if value is not None and not isinstance(value, (str, tuple)):
            out.append((f"{slot}.uv", value.uv))
    for i, layer in enumerate(material.layers):
        out.append((f"layers[{i}].uv", layer.uv))
    for slot in ("bump", "normal_map"):
        value = getattr(material, slot)
        if value is not None:
            out.append((f"{slot}.uv", value.uv))
    return out


def light_table(lights) -> np.ndarray:
    table = np.zeros((len(lights), L_SIZE), dtype=np.float32)
    for i, light in enumerate(lights):
        table[i, L_TYPE] = _LIGHT_TYPES[light.type]
        table[i, L_RADIANCE:L_RADIANCE + 3] = np.asarray(light.color) * light.intensity
        table[i, L_DIRECTION:L_DIRECTION + 3] = _unit(light.direction)
        table[i, L_POSITION:L_POSITION + 3] = light.position
        outer = math.radians(light.cone_angle)
        inner = outer * (1.0 - light.cone_softness)
        table[i, L_COS_OUTER] = math.cos(outer)
        table[i, L_COS_INNER] = math.cos(inner)
    return table


def environment_params(env) -> np.ndarray:
    p = np.zeros(E_SIZE, dtype=np.float32)
    if env is None:
        return p
    p[E_ACTIVE] = 1.0
    p[E_VISIBLE] = 1.0 if env.visible else 0.0
    p[E_AMBIENT] = env.ambient
    if env.box_min is not None:
        p[E_BOX] = 1.0
        p[E_BOX_MIN:E_BOX_MIN + 3] = env.box_min
        p[E_BOX_MAX:E_BOX_MAX + 3] = env.box_max
        centre = env.centre if env.centre is not None else tuple(
            0.5 * (a + b) for a, b in zip(env.box_min, env.box_max))
        p[E_CENTRE:E_CENTRE + 3] = centre
    return p


def render_params(settings) -> np.ndarray:
    p = np.zeros(P_SIZE, dtype=np.float32)
    p[P_BACKGROUND:P_BACKGROUND + 3] = settings.background
    p[P_AMBIENT:P_AMBIENT + 3] = settings.ambient
    # "adaptive" starts per pixel; the pipeline's second pass sets SHADE_REFINE.
    per_sample = settings.shading == "sample"
    p[P_SHADING] = SHADE_SAMPLE if per_sample else SHADE_PIXEL
    p[P_FOOTPRINT] = footprint_scale(settings.samples) if per_sample else 1.0
    return p


def footprint_scale(samples: int) -> float:
    """The width of one sample's share of the pixel, in pixels: 1 / sqrt(samples). A texture
    lookup made per sample filters over this (so MIP levels drop by log2(samples) / 2)."""
    return float(np.float32(1.0 / np.sqrt(samples)))
