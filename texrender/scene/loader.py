"""Read a TOML scene into the frozen ``Scene`` of model.py.

``schema.py`` applies the per-field rules (types, ranges, choices, unknown keys) from the
dataclass fields. This module reads the file, applies overrides, and runs the checks *between*
keys that no single field can express; those are driven by the tables below. The user-facing
description of every key and message is docs/scene-format.md.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from texrender.errors import ResourceLimitError, SceneError
from texrender.scene.model import (Camera, Light, Material, Object, RenderSettings, Scene,
                                   Texture, TextureBinding)
from texrender.scene.overrides import apply_overrides
from texrender.scene.schema import (Context, child_key, convert_dataclass, index_key, quote_list,
                                    show, suggestion)

# Fields whose vector also accepts a single number: uniform scale, cube edge length.
SCALAR_FIELDS = frozenset({(Object, "scale"), (Object, "size")})

# The parameters each built-in mesh takes, with their defaults; any other one is an error.
MESH_PARAMS: dict[str, dict[str, Any]] = {
    "plane": {"size": (2.0, 2.0), "segments": (1, 1)},
    "cube": {"size": (1.0, 1.0, 1.0)},
    "sphere": {"radius": 1.0, "segments": (64, 32)},
    "cylinder": {"radius": 1.0, "height": 2.0, "segments": (64, 1)},
    "cone": {"radius": 1.0, "height": 2.0, "segments": (64, 1)},
    "torus": {"radius": 1.0, "minor_radius": 0.25, "segments": (64, 32)},
}
MESH_PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Object)
                         if any(f.name in params for params in MESH_PARAMS.values()))
# How many numbers `size` takes per mesh (a single number for a cube means a cube).
SIZE_FORMS = {"plane": ((2,), "[x, z] (2 numbers)"),
              "cube": ((1, 3), "one number or [x, y, z] (3 numbers)")}
MESH_FILE_SUFFIXES = (".obj", ".ply")
TRANSFORM_KEYS = ("translate", "rotate", "scale")

# Light keys that only some light types use; keys not listed apply to every type.
LIGHT_KEYS = {"direction": ("directional", "spot"), "position": ("point", "spot"),
              "cone_angle": ("spot",), "cone_softness": ("spot",)}
LIGHT_TYPES = next(f for f in dataclasses.fields(Light) if f.name == "type").metadata["choices"]

# Texture keys that only procedural textures use.
PROCEDURAL_KEYS = ("size", "checks", "colors")

# Resource limits, checked before anything is allocated.
MAX_IMAGE_SIDE = 32768
MAX_IMAGE_SAMPLES = 2**28
BYTES_PER_SAMPLE = 24  # visibility (id + depth) plus accumulated colour, per sample
MAX_TEXTURE_SIDE = 16384
BYTES_PER_TEXEL = 12  # float32 RGB
MAX_ENVIRONMENT_SIDE = 32768  # a 32k x 16k lat-long HDR is the largest in common use
FACE_NAMES = ("px", "nx", "py", "ny", "pz", "nz")  # an environment path's {face}

DEFAULT_MATERIAL = Material(name="default")

_TOML_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")


def load_scene(path: str | os.PathLike, overrides=None) -> Scene:
    """Read, override and validate the scene file at ``path``.

    ``overrides`` is a mapping ``{"lights[0].intensity": 5}`` or an iterable of
    ``"KEY=VALUE"`` strings (see ``parse_override``), applied before validation.
    """
    path = Path(os.path.abspath(path))
    data = read_toml(path)
    if overrides:
        data = apply_overrides(data, overrides, file=str(path))
    return parse_scene(data, path)


def read_toml(path: Path) -> dict:
    """The parsed document; syntax errors carry the file, line and column."""
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise SceneError("scene file not found", file=path) from None
    except OSError as exc:
        raise SceneError(f"cannot read the scene file: {exc.strerror}", file=path) from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"not UTF-8 text (byte {exc.start})", file=path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        at = _TOML_AT.search(message)
        line, column = (int(at[1]), int(at[2])) if at else (None, None)
        raise SceneError(f"invalid TOML: {_TOML_AT.sub('', message)}", file=path, line=line,
                         column=column) from None


def parse_scene(data: Mapping, path: str | os.PathLike | None = None) -> Scene:
    """Validate an already-parsed scene dict; file paths resolve relative to ``path.parent``
    (the current directory when ``path`` is None)."""
    path = None if path is None else Path(os.path.abspath(path))
    ctx = Context(file=None if path is None else str(path),
                  base_dir=Path.cwd() if path is None else path.parent,
                  scalar_fields=SCALAR_FIELDS)
    if not isinstance(data, Mapping):
        raise ctx.error("", f"expected a table of scene tables, got {show(data)}")
    raw = dict(data)
    if raw.get("render") is None:
        raw["render"] = {}
    scene = convert_dataclass(Scene, raw, "", ctx, preset={"path": path})

    render = _check_render(scene.render, ctx)
    camera = _check_camera(scene.camera, ctx)
    raw_textures = {str(k): v for k, v in (raw.get("textures") or {}).items()}
    for name, texture in scene.textures.items():
        _check_texture(texture, raw_textures[name], ctx)
    for material in scene.materials.values():
        _check_material(material, scene.textures, ctx)
    lights = _check_lights(scene.lights, raw.get("lights") or (), ctx)
    materials = {name: _default_tessellation(m) for name, m in scene.materials.items()}
    raw_objects = raw.get("objects") or ()
    objects = tuple(_check_object(obj, raw_obj, i, materials, bool(scene.materials), ctx)
                    for i, (obj, raw_obj) in enumerate(zip(scene.objects, raw_objects)))
    env = scene.environment
    if env is not None:
        if env.file is None:
            raise ctx.error("environment.file", "missing required key 'file'")
        if "{face}" not in str(env.file):
            _require_file(env.file, "environment.file", ctx)
            _check_image_size(env.file, "environment.file", MAX_ENVIRONMENT_SIDE, ctx)
        else:
            for face in FACE_NAMES:
                face_file = Path(str(env.file).replace("{face}", face))
                if face_file.is_file():
                    _check_image_size(face_file, "environment.file", MAX_ENVIRONMENT_SIDE,
                                      ctx)
        if env.mapping == "sphere" and env.rotate != 0.0:
            raise ctx.error("environment.rotate", "rotate does not apply to a sphere map: it "
                                                  "is fixed to the camera")
        if (env.box_min is None) != (env.box_max is None):
            raise ctx.error("environment.box_max" if env.box_max is None else
                            "environment.box_min", "give both box_min and box_max")
        if env.box_min is not None and not all(a < b for a, b in zip(env.box_min,
                                                                      env.box_max)):
            raise ctx.error("environment.box_max", "must be larger than box_min on every axis")
    return dataclasses.replace(scene, render=render, camera=camera, lights=lights,
                               objects=objects, materials=MappingProxyType(materials))


def _bytes(n: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n} bytes ({n / size:.1f} {unit})"
    return f"{n} bytes"


def _check_render(render: RenderSettings, ctx: Context) -> RenderSettings:
    w, h, s = render.width, render.height, render.samples
    need = _bytes(w * h * s * BYTES_PER_SAMPLE)
    for side in ("width", "height"):
        value = getattr(render, side)
        if value > MAX_IMAGE_SIDE:
            raise ResourceLimitError(
                f"{value} pixels is above the limit of {MAX_IMAGE_SIDE}; a {w} x {h} image with "
                f"{s} samples per pixel would need {need} at ~{BYTES_PER_SAMPLE} bytes per sample",
                file=ctx.file, key=f"render.{side}")
    if w * h * s > MAX_IMAGE_SAMPLES:
        raise ResourceLimitError(
            f"{w} x {h} pixels x {s} samples = {w * h * s} samples is above the limit of "
            f"{MAX_IMAGE_SAMPLES} (2**28); it would need {need} at ~{BYTES_PER_SAMPLE} bytes "
            "per sample", file=ctx.file, key="render")
    return dataclasses.replace(render, aovs=tuple(dict.fromkeys(render.aovs)))


def _require_nonzero(vector, key: str, ctx: Context) -> None:
    if not any(vector):
        raise ctx.error(key, f"must be a non-zero vector, got {show(list(vector))}")


def _check_camera(camera: Camera, ctx: Context) -> Camera:
    if camera.far <= camera.near:
        raise ctx.error("camera.far", f"must be greater than camera.near ({camera.near!r}), "
                                      f"got {camera.far!r}")
    if camera.eye == camera.look_at:
        raise ctx.error("camera.look_at", f"must differ from camera.eye (both are "
                                          f"{show(list(camera.eye))}): the camera needs a "
                                          "direction to look in")
    _require_nonzero(camera.up, "camera.up", ctx)
    return camera


def _require_file(path: Path, key: str, ctx: Context) -> None:
    if not path.is_file():
        what = "is not a file" if path.exists() else "file not found"
        raise ctx.error(key, f"{what}: {path}")


def _check_texture(texture: Texture, raw: Mapping, ctx: Context) -> None:
    key = child_key("textures", texture.name)
    if texture.synth is not None:
        other = "file" if texture.file is not None else (
            "procedural" if texture.procedural is not None else None)
        if other:
            raise ctx.error(key, f"has both 'synth' and '{other}'; choose one")
        for name in PROCEDURAL_KEYS:
            if raw.get(name) is not None:
                raise ctx.error(child_key(key, name), "only applies to procedural textures "
                                                      "(a synth texture has synth.size)")
        if texture.synth.sample is None:
            raise ctx.error(child_key(key, "synth.sample"), "missing required key 'sample'")
        if texture.synth.window % 2 == 0:
            raise ctx.error(child_key(key, "synth.window"), "must be odd, got "
                            f"{texture.synth.window}")
        _require_file(texture.synth.sample, child_key(key, "synth.sample"), ctx)
        _check_image_size(texture.synth.sample, child_key(key, "synth.sample"),
                          MAX_TEXTURE_SIDE, ctx)
        return
    if texture.file is not None and texture.procedural is not None:
        raise ctx.error(key, "has both 'file' and 'procedural'; choose one")
    if texture.file is None and texture.procedural is None:
        raise ctx.error(key, "needs exactly one of 'file' (an image) or 'procedural' "
                             "(\"checker\")")
    if texture.file is not None:
        for name in PROCEDURAL_KEYS:
            if raw.get(name) is not None:
                raise ctx.error(child_key(key, name), "only applies to procedural textures "
                                                      "(this one reads a file)")
        _require_file(texture.file, child_key(key, "file"), ctx)
        _check_image_size(texture.file, child_key(key, "file"), MAX_TEXTURE_SIDE, ctx)
        return
    w, h = texture.size
    if max(w, h) > MAX_TEXTURE_SIDE:
        raise ResourceLimitError(
            f"{w} x {h} texels is above the limit of {MAX_TEXTURE_SIDE} per side; it would need "
            f"{_bytes(w * h * BYTES_PER_TEXEL)} at {BYTES_PER_TEXEL} bytes per texel",
            file=ctx.file, key=child_key(key, "size"))


def _check_image_size(path: Path, key: str, limit: int, ctx: Context) -> None:
    """Refuse an image whose header declares more than ``limit`` pixels per side, before its
    texels are read (a corrupt or hostile header would otherwise allocate them). Only the
    header is read; an image that cannot be opened is left to the texture reader, whose
    message says why."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()  # clear it: the reader reports the problem in context
        return
    try:
        spec = inp.spec()
        w, h, c = spec.width, spec.height, spec.nchannels
    finally:
        inp.close()
    if max(w, h) > limit:
        raise ResourceLimitError(
            f"{path} is {w} x {h} pixels, above the limit of {limit} per side; reading it "
            f"would need {_bytes(w * h * c * 4)} as float32 texels ({c} channel(s)), before "
            "MIP levels", file=ctx.file, key=key)


def _dangling(kind: str, name: str, known, key: str, ctx: Context) -> SceneError:
    if not known:
        return ctx.error(key, f'unknown {kind} "{name}"; the scene defines no {kind}s')
    hint = suggestion(name, known)
    return ctx.error(key, f'unknown {kind} "{name}"; ' + (f"{hint} " if hint else "")
                     + f"(known {kind}s: {quote_list(known)})")


def material_texture_refs(material: Material):
    """(key path suffix, texture name) of every texture a material refers to."""
    for slot in ("albedo", "specular", "emission", "mask"):
        value = getattr(material, slot)
        if isinstance(value, str):
            yield slot, value
        elif isinstance(value, TextureBinding):
            yield f"{slot}.texture", value.texture
    for i, layer in enumerate(material.layers):
        yield f"layers[{i}].texture", layer.texture
        if layer.mask is not None:
            yield f"layers[{i}].mask", layer.mask
    for slot in ("bump", "normal_map", "displacement"):
        value = getattr(material, slot)
        if value is not None:
            yield f"{slot}.texture", value.texture


DEFAULT_EDGE_PIXELS = 4.0  # displacement without subdivisions / max_edge_pixels
# shadow.kernel by technique: PCF against exact (hard) visibility is most accurate for its time
# at 1 (bilinear PCF: docs/accuracy-vs-time.md); PCSS needs taps to search and soften, VSM a
# blur, soft ray-traced shadows rays.
DEFAULT_KERNEL = {"pcf": 1, "pcss": 5, "vsm": 5, "raytraced": 5}


def _default_tessellation(material: Material) -> Material:
    """A displacement that names neither ``subdivisions`` nor ``max_edge_pixels`` tessellates
    adaptively to 4-pixel edges: displacing only the mesh's own vertices is slower than a bump
    map and less accurate (docs/accuracy-vs-time.md, displacement preset)."""
    d = material.displacement
    if d is None or d.subdivisions is not None or d.max_edge_pixels is not None:
        return material
    return dataclasses.replace(material, displacement=dataclasses.replace(
        d, max_edge_pixels=DEFAULT_EDGE_PIXELS))


def _check_material(material: Material, textures: Mapping[str, Texture], ctx: Context) -> None:
    base = child_key("materials", material.name)
    for suffix, name in material_texture_refs(material):
        if name not in textures:
            raise _dangling("texture", name, list(textures), f"{base}.{suffix}", ctx)
    d = material.displacement
    if d is not None and d.subdivisions is not None and d.max_edge_pixels is not None:
        raise ctx.error(f"{base}.displacement.max_edge_pixels",
                        "give either subdivisions (uniform) or max_edge_pixels (adaptive), "
                        "not both")


def _suggest_light_type(raw: Mapping, key_name: str) -> str:
    """The first light type that takes every key written, else the first that takes this one."""
    written = [k for k, v in raw.items() if v is not None and k in LIGHT_KEYS]
    for light_type in LIGHT_TYPES:
        if all(light_type in LIGHT_KEYS[k] for k in written):
            return light_type
    return LIGHT_KEYS[key_name][0]


def _check_lights(lights: tuple[Light, ...], raw_lights, ctx: Context) -> tuple[Light, ...]:
    out = []
    seen: dict[str, str] = {}
    for i, (light, raw) in enumerate(zip(lights, raw_lights)):
        key = index_key("lights", i)
        for name, types in LIGHT_KEYS.items():
            if raw.get(name) is not None and light.type not in types:
                better = _suggest_light_type(raw, name)
                raise ctx.error(child_key(key, name), f"{light.type} lights have no {name}; "
                                                      f'did you mean type = "{better}"?')
        if light.type in LIGHT_KEYS["direction"]:
            _require_nonzero(light.direction, child_key(key, "direction"), ctx)
        if not light.name:
            light = dataclasses.replace(light, name=f"light{i}")
        if light.name in seen:
            raise ctx.error(child_key(key, "name"), f'duplicate light name "{light.name}" '
                                                    f"(also used by {seen[light.name]})")
        seen[light.name] = key
        if light.shadow.kernel is None:
            light = dataclasses.replace(light, shadow=dataclasses.replace(
                light.shadow, kernel=DEFAULT_KERNEL.get(light.shadow.technique, 1)))
        out.append(light)
    _check_shadow_budget(out, ctx)
    return tuple(out)


def _check_shadow_budget(lights: list[Light], ctx: Context) -> None:
    from texrender.shading.shadows import check_budget

    check_budget(lights, file=ctx.file)


def _check_mesh_params(obj: Object, key: str, ctx: Context) -> dict[str, Any]:
    """The mesh's own parameters with defaults filled; a parameter it does not take is an error."""
    params = MESH_PARAMS[obj.mesh] if obj.mesh is not None else {}
    for name in MESH_PARAM_NAMES:
        if getattr(obj, name) is not None and name not in params:
            where = (f'mesh "{obj.mesh}" ({obj.mesh} takes: {", ".join(params)})'
                     if obj.mesh is not None else "a mesh file (only built-in meshes take it)")
            raise ctx.error(child_key(key, name), f"does not apply to {where}")
    filled = {name: getattr(obj, name) if getattr(obj, name) is not None else default
              for name, default in params.items()}
    if obj.mesh in SIZE_FORMS and obj.size is not None:
        lengths, form = SIZE_FORMS[obj.mesh]
        if len(obj.size) not in lengths:
            raise ctx.error(child_key(key, "size"), f"a {obj.mesh}'s size is {form}, "
                                                    f"got {show(list(obj.size))}")
        if len(obj.size) == 1:
            filled["size"] = obj.size * 3
    return filled


def _check_matrix(obj: Object, raw: Mapping, key: str, ctx: Context) -> None:
    key = child_key(key, "matrix")
    combined = [name for name in TRANSFORM_KEYS if raw.get(name) is not None]
    if combined:
        raise ctx.error(key, f"cannot be combined with {', '.join(combined)} "
                             "(the matrix replaces translate, rotate and scale)")
    if len(obj.matrix) != 4:
        raise ctx.error(key, f"expected 4 rows of 4 numbers, got {len(obj.matrix)} rows")
    for i, row in enumerate(obj.matrix):
        if len(row) != 4:
            raise ctx.error(index_key(key, i), f"expected 4 numbers, got {show(list(row))}")
    m = np.array(obj.matrix, dtype=np.float64)
    # Hadamard's bound |det| <= prod of row norms makes the singularity test scale-free;
    # 1e-12 is far below any intended transform yet above float64 round-off in det().
    bound = math.prod(float(np.linalg.norm(row)) for row in m)
    det = float(np.linalg.det(m))
    if bound == 0.0 or abs(det) <= 1e-12 * bound:
        raise ctx.error(key, f"is singular (determinant {det:g}); it must be invertible")


def _check_object(obj: Object, raw: Mapping, index: int, materials: dict[str, Material],
                  has_materials: bool, ctx: Context) -> Object:
    key = index_key("objects", index)
    label = f'object "{obj.name}" ' if obj.name else ""
    if obj.mesh is not None and obj.file is not None:
        raise ctx.error(key, f"{label}has both 'mesh' and 'file'; choose one")
    if obj.mesh is None and obj.file is None:
        raise ctx.error(key, f"{label}needs exactly one of 'mesh' (a built-in: "
                             f"{', '.join(MESH_PARAMS)}) or 'file' (an OBJ or PLY file)")
    params = _check_mesh_params(obj, key, ctx)
    if obj.file is not None:
        suffix = obj.file.suffix.lower()
        if suffix not in MESH_FILE_SUFFIXES:
            raise ctx.error(child_key(key, "file"), f'unsupported mesh format "{suffix}"; '
                                                    "expected .obj or .ply")
        _require_file(obj.file, child_key(key, "file"), ctx)
    if obj.matrix is not None:
        _check_matrix(obj, raw, key, ctx)
    material = obj.material
    if not material:
        if has_materials:
            raise ctx.error(key, f"{label}has no 'material'; add material = \"<name>\" with "
                                 f"one of {quote_list(materials)}")
        material = DEFAULT_MATERIAL.name
        materials[material] = DEFAULT_MATERIAL
    elif material not in materials or not has_materials:
        raise _dangling("material", material, list(materials) if has_materials else [],
                        child_key(key, "material"), ctx)
    return dataclasses.replace(obj, name=obj.name or key, material=material, **params)
