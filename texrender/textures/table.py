"""The packed texture table the kernels read.

All textures of a render live in one flat float32 array, RGBA always (grey -> g, g, g, 1;
grey + alpha -> g, g, g, a; RGB -> r, g, b, 1), rows top to bottom, and an int64 ``info`` table
with one row per texture. Texel ``(i, j)`` (column, row from the top) of texture ``t`` starts at
``data[info[t, TEX_OFFSET] + 4 * (j * width + i)]``.

``info`` columns
----------------
=====================  =====================================================================
``TEX_OFFSET``         first float of the texture's level 0 in ``data``
``TEX_WIDTH``          width in texels
``TEX_HEIGHT``         height in texels
``TEX_WRAP``           :class:`Wrap` value
``TEX_FILTER``         :class:`Filter` value
``TEX_LEVELS``         number of MIP levels (1: the base image only)
``TEX_FIRST_LEVEL``    info row describing level 0 (the texture's own row when it has 1 level)
``TEX_FILTER_PARAMS``  ``lod_bias`` in units of 1/:data:`LOD_BIAS_UNIT` level, shifted left by
                       16 bits, plus ``max_anisotropy`` in the low 16 bits
                       (:func:`pack_filter_params`)
=====================  =====================================================================

Extra data, built only for the textures whose filter reads it
-------------------------------------------------------------
- ``trilinear`` and ``anisotropic``: a MIP pyramid (:mod:`texrender.textures.mip`). Its levels
  follow the texture's texels in ``data``, and rows ``info[t, TEX_FIRST_LEVEL] + k`` for
  ``k < TEX_LEVELS`` (after all texture rows) describe level ``k``. A level row is itself a
  complete single-level bilinear texture row (offset, size, the texture's wrap mode, filter
  bilinear, 1 level, first level = itself, default params), so any lookup can read a level as
  a texture.
- ``sat``: a summed-area table (:mod:`texrender.textures.sat`) right after the texels, at
  ``TEX_OFFSET + 4 * width * height``; no extra row.

Rows ``0 .. len(table) - 1`` are the textures, in ``names`` order; level rows come after.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

import numpy as np

from texrender.errors import ImageError, SceneError
from texrender.filestamp import RecentBuilds, file_stamp
from texrender.textures.color import srgb8_to_linear_table, srgb_to_linear
from texrender.textures.image_io import load_image
from texrender.textures.mip import downsample, level_sizes
from texrender.textures.procedural import make_checker
from texrender.textures.sat import build_sat, sat_floats

log = logging.getLogger(__name__)

TEX_OFFSET = 0
TEX_WIDTH = 1
TEX_HEIGHT = 2
TEX_WRAP = 3
TEX_FILTER = 4
TEX_LEVELS = 5
TEX_FIRST_LEVEL = 6
TEX_FILTER_PARAMS = 7
INFO_SIZE = 8

CHANNELS = 4

LOD_BIAS_UNIT = 65536  # lod_bias is stored in 1/65536 of a level
LOD_BIAS_LIMIT = 16.0  # |lod_bias| allowed: 16 levels span a 65536-texel texture
MAX_ANISOTROPY_LIMIT = 64  # probe count cap; also keeps the field far below its 16 bits
DEFAULT_LOD_BIAS = 0.0
DEFAULT_MAX_ANISOTROPY = 16


class _ParsedEnum(enum.IntEnum):
    @classmethod
    def parse(cls, name: str, key_path: str | None = None, file=None):
        """The member called ``name`` (case-insensitive); SceneError listing the allowed ones."""
        try:
            return cls[str(name).upper()]
        except KeyError:
            allowed = ", ".join(m.name.lower() for m in cls)
            raise SceneError(f"invalid {cls._label} {name!r}; must be one of: {allowed}",
                             file=file, key=key_path) from None


class Wrap(_ParsedEnum):
    """What texel indices outside the image map to."""

    _label = enum.nonmember("wrap mode")
    REPEAT = 0
    CLAMP = 1
    MIRROR = 2


class Filter(_ParsedEnum):
    """How a lookup combines texels."""

    _label = enum.nonmember("filter")
    NEAREST = 0
    BILINEAR = 1
    TRILINEAR = 2
    ANISOTROPIC = 3
    SAT = 4

    @property
    def needs_pyramid(self) -> bool:
        return self in (Filter.TRILINEAR, Filter.ANISOTROPIC)


@dataclass(frozen=True, eq=False)
class TextureTable:
    data: np.ndarray  # float32, flat: RGBA texels, MIP levels and SATs of every texture
    info: np.ndarray  # int64 (N + level rows, INFO_SIZE): N texture rows, then level rows
    names: tuple[str, ...]

    def index(self, name: str) -> int:
        """Row of texture ``name`` in ``info`` (what kernels receive as ``t``)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"texture {name!r} is not in the table "
                           f"(has: {', '.join(self.names) or 'none'})") from None

    def memory_bytes(self) -> int:
        return int(self.data.nbytes + self.info.nbytes)

    def __len__(self) -> int:
        return len(self.names)


def _as_pixels(name: str, pixels) -> np.ndarray:
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.ndim != 3 or not 1 <= pixels.shape[2] <= 4 or min(pixels.shape[:2]) < 1:
        raise ValueError(f"texture {name!r}: pixels must be (H, W, 1..4), got {pixels.shape}")
    return pixels


def _write_rgba(name: str, pixels: np.ndarray, rgba: np.ndarray) -> None:
    """Expand (H, W, 1..4) ``pixels`` into the (H, W, 4) view ``rgba``."""
    c = pixels.shape[2]
    if c <= 2:
        rgba[:, :, :3] = pixels[:, :, :1]
        rgba[:, :, 3] = pixels[:, :, 1] if c == 2 else 1.0
    else:
        rgba[:, :, :c] = pixels
        if c == 3:
            rgba[:, :, 3] = 1.0
    bad = ~np.isfinite(rgba)
    if bad.any():
        # A NaN/Inf texel would spread into every pixel that filters it; 0 is inert.
        log.warning("texture %r: %d non-finite texel values replaced by 0", name,
                    int(bad.sum()))
        rgba[bad] = 0.0


def pack_filter_params(lod_bias: float, max_anisotropy: int) -> int:
    """The ``TEX_FILTER_PARAMS`` value of ``lod_bias`` (rounded to 1/65536 level) and
    ``max_anisotropy``."""
    return (int(round(lod_bias * LOD_BIAS_UNIT)) << 16) | int(max_anisotropy)


def unpack_filter_params(value: int) -> tuple[float, int]:
    """(lod_bias, max_anisotropy) of a ``TEX_FILTER_PARAMS`` value."""
    value = int(value)
    return (value >> 16) / LOD_BIAS_UNIT, value & 0xFFFF


def _filter_params(name, lod_bias, max_anisotropy, file) -> int:
    key = f"textures.{name}"
    try:
        bias = float(lod_bias)
    except (TypeError, ValueError):
        bias = float("nan")
    if not abs(bias) <= LOD_BIAS_LIMIT:
        raise SceneError(f"lod_bias {lod_bias!r} must be a number in "
                         f"[-{LOD_BIAS_LIMIT:g}, {LOD_BIAS_LIMIT:g}]",
                         file=file, key=f"{key}.lod_bias")
    if (isinstance(max_anisotropy, bool) or not isinstance(max_anisotropy, (int, np.integer))
            or not 1 <= max_anisotropy <= MAX_ANISOTROPY_LIMIT):
        raise SceneError(f"max_anisotropy {max_anisotropy!r} must be an integer in "
                         f"[1, {MAX_ANISOTROPY_LIMIT}]", file=file, key=f"{key}.max_anisotropy")
    return pack_filter_params(bias, int(max_anisotropy))


def build_texture_table(entries, file=None) -> TextureTable:
    """Pack ``[(name, pixels (H, W, C) float32 linear, wrap, filter[, lod_bias,
    max_anisotropy]), ...]`` in that order.

    MIP pyramids are built only for ``trilinear``/``anisotropic`` textures and SATs only for
    ``sat`` ones. ``file`` (the scene file) is named in errors.
    """
    names = [e[0] for e in entries]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate texture names in {names}")
    n = len(entries)
    info = np.zeros((n, INFO_SIZE), dtype=np.int64)
    level_rows = []
    # Layout first, so the big buffer is allocated once and every part is written in place.
    parsed = []
    offset = 0
    for t, (name, pixels, wrap, filt, *params) in enumerate(entries):
        if len(params) not in (0, 2):
            raise ValueError(f"texture {name!r}: an entry has 4 or 6 fields, got "
                             f"{4 + len(params)}")
        lod_bias, max_anisotropy = params or (DEFAULT_LOD_BIAS, DEFAULT_MAX_ANISOTROPY)
        pixels = _as_pixels(name, pixels)
        h, w = pixels.shape[:2]
        wrap_mode = Wrap.parse(wrap, f"textures.{name}.wrap", file)
        filter_mode = Filter.parse(filt, f"textures.{name}.filter", file)
        info[t] = (offset, w, h, wrap_mode, filter_mode, 1, t,
                   _filter_params(name, lod_bias, max_anisotropy, file))
        parsed.append((name, pixels, filter_mode))
        if filter_mode.needs_pyramid:
            sizes = level_sizes(w, h)
            info[t, TEX_LEVELS] = len(sizes)
            info[t, TEX_FIRST_LEVEL] = n + len(level_rows)
            for lw, lh in sizes:
                row = n + len(level_rows)
                level_rows.append((offset, lw, lh, wrap_mode, Filter.BILINEAR, 1, row,
                                   pack_filter_params(DEFAULT_LOD_BIAS, DEFAULT_MAX_ANISOTROPY)))
                offset += CHANNELS * lw * lh
        else:
            offset += CHANNELS * w * h
            if filter_mode == Filter.SAT:
                offset += sat_floats(w, h, CHANNELS)
    if level_rows:
        info = np.concatenate([info, np.array(level_rows, dtype=np.int64)])

    data = np.empty(offset, dtype=np.float32)
    for t, (name, pixels, filter_mode) in enumerate(parsed):
        start, w, h = (int(x) for x in info[t, :3])
        end = start + CHANNELS * w * h
        rgba = data[start:end].reshape(h, w, CHANNELS)
        _write_rgba(name, pixels, rgba)
        if filter_mode.needs_pyramid:
            first = int(info[t, TEX_FIRST_LEVEL])
            above = rgba
            for row in range(first + 1, first + int(info[t, TEX_LEVELS])):
                lo, lw, lh = (int(x) for x in info[row, :3])
                level = data[lo:lo + CHANNELS * lw * lh].reshape(lh, lw, CHANNELS)
                level[...] = downsample(above)
                above = level
        elif filter_mode == Filter.SAT:
            build_sat(rgba, out=data[end:end + sat_floats(w, h, CHANNELS)])
    return TextureTable(data=data, info=info, names=tuple(names))


def _read_file(texture, scene_file):
    try:
        return load_image(texture.file)
    except ImageError as err:
        where = f"{scene_file}: " if scene_file else ""
        raise ImageError(f"{where}textures.{texture.name}.file: {err}") from None


def _decode(image, colorspace: str) -> np.ndarray:
    """Linear texels of ``image``: sRGB-decoded for "srgb", or "auto" on an integer file."""
    if colorspace == "linear" or (colorspace == "auto" and image.is_float):
        return image.pixels
    pixels = image.pixels.copy()
    colour = 1 if image.channels <= 2 else 3  # alpha is never sRGB-encoded
    codes = getattr(image, "codes", None)
    if codes is not None:
        pixels[:, :, :colour] = srgb8_to_linear_table()[codes[:, :, :colour]]
    else:
        pixels[:, :, :colour] = srgb_to_linear(pixels[:, :, :colour])
    return pixels


def _synthesize(scene, name, texture) -> np.ndarray:
    """The synthesized texels (cached on disk by the sample's hash and the parameters),
    decoded like the sample file would be."""
    from texrender.errors import UsageError
    from texrender.textures.synthesis import synthesize_cached  # numba: only when used

    sy = texture.synth
    try:
        pixels = synthesize_cached(sy.sample, tuple(sy.size), sy.window, sy.seed, sy.tileable,
                                   wrap_sample=sy.wrap_sample)
    except UsageError as err:
        raise SceneError(str(err), file=scene.path, key=f"textures.{name}.synth") from None
    sample = load_image(sy.sample)
    image = type(sample)(pixels=np.ascontiguousarray(pixels, dtype=np.float32),
                         channels=pixels.shape[2], is_float=sample.is_float,
                         channel_names=sample.channel_names[:pixels.shape[2]])
    srgb = texture.colorspace == "srgb" or (texture.colorspace == "auto" and not image.is_float
                                            and name not in _data_only_textures(scene))
    return _decode(image, "srgb" if srgb else "linear")


def _data_only_textures(scene) -> set[str]:
    """Textures used only as data (bump, normal and displacement maps): ``auto`` reads them
    linear, since a height or normal is not a colour."""
    data, colour = set(), set()
    for m in getattr(scene, "materials", {}).values():
        for slot in ("bump", "normal_map", "displacement"):
            value = getattr(m, slot, None)
            if value is not None:
                data.add(value.texture)
        for slot in ("albedo", "specular", "emission", "mask"):
            value = getattr(m, slot, None)
            if isinstance(value, str):
                colour.add(value)
            elif value is not None and not isinstance(value, tuple):
                colour.add(value.texture)
        for layer in getattr(m, "layers", ()):
            colour.add(layer.texture)
            if layer.mask is not None:
                colour.add(layer.mask)
    return data - colour


# The last few texture tables a process built, by what they were built from: re-rendering a
# scene (a sweep, a benchmark, the render server) reuses its decoded textures and MIP levels,
# as an OpenGL program keeps its textures on the GPU between frames. The tables are read-only
# to every consumer. S1 of ../shared/peers: 45 ms of a 130 ms warm render was its checker.
_TABLES = RecentBuilds(keep=4)


def _table_key(scene, names, data_only) -> tuple | None:
    parts = []
    for name in names:
        texture = scene.textures.get(name)
        if texture is None:
            return None  # an error to report: build (and raise) as usual
        synth = getattr(texture, "synth", None)
        source = texture.file if texture.file is not None else (
            synth.sample if synth is not None else None)
        parts.append((name, texture, name in data_only, file_stamp(source)))
    return tuple(parts)  # unhashable for a duck-typed record (tests): built, not kept


def load_scene_textures(scene, names) -> TextureTable:
    """Decode the scene's textures ``names`` (in that order, duplicates dropped) into a table.

    Each file is read once and each (file, decoding) pair decoded once, however many textures
    share them; each checker is generated once. A table built in this process from the same
    texture definitions and unchanged files is reused (see _TABLES).
    """
    names = list(dict.fromkeys(names))
    data_only = _data_only_textures(scene)
    return _TABLES.get(_table_key(scene, names, data_only),
                       lambda: _build_scene_textures(scene, names, data_only))


def _build_scene_textures(scene, names, data_only) -> TextureTable:
    images: dict[str, object] = {}
    decoded: dict[tuple, np.ndarray] = {}
    entries = []
    for name in names:
        texture = scene.textures.get(name)
        if texture is None:
            raise SceneError(f"unknown texture {name!r}; defined: "
                             f"{', '.join(scene.textures) or 'none'}",
                             file=scene.path, key="textures")
        if texture.file is not None:
            path = str(texture.file)
            if path not in images:
                images[path] = _read_file(texture, scene.path)
            image = images[path]
            srgb = texture.colorspace == "srgb" or (texture.colorspace == "auto"
                                                    and not image.is_float
                                                    and name not in data_only)
            key = ("file", path, srgb)
            if key not in decoded:
                decoded[key] = _decode(image, "srgb" if srgb else "linear")
        elif getattr(texture, "synth", None) is not None:
            sy = texture.synth
            key = ("synth", str(sy.sample), tuple(sy.size), sy.window, sy.seed, sy.tileable,
                   sy.wrap_sample, texture.colorspace)
            if key not in decoded:
                decoded[key] = _synthesize(scene, name, texture)
        elif texture.procedural == "checker":
            key = ("checker", tuple(texture.size), tuple(texture.checks), tuple(texture.colors))
            if key not in decoded:
                decoded[key] = make_checker(texture.size, texture.checks, texture.colors)
        else:
            raise SceneError("a texture needs either 'file' or 'procedural'",
                             file=scene.path, key=f"textures.{name}")
        # getattr: the scene model may predate these keys.
        entries.append((name, decoded[key], texture.wrap, texture.filter,
                        getattr(texture, "lod_bias", DEFAULT_LOD_BIAS),
                        getattr(texture, "max_anisotropy", DEFAULT_MAX_ANISOTROPY)))
    return build_texture_table(entries, file=scene.path)
