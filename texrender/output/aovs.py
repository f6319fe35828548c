"""The AOV registry: for each extra output, its EXR channels and how a PNG shows it.

One row per AOV. A new AOV (shadow, light_depth, reflection, normal_perturbed, mip_level, ...)
is a new row in :data:`AOVS`; the writers need no change.

=========  =====================  =======  ================================================
name       EXR channels           float32  PNG
=========  =====================  =======  ================================================
depth      depth.Z                yes      near dark .. far light over the covered pixels'
                                           min..max; background white
normal     normal.X/Y/Z           no       n * 0.5 + 0.5
uv         uv.U/V                 yes      (frac(u), frac(v), 0)
uv1        uv1.U/V                yes      (frac(u), frac(v), 0)
albedo     albedo.R/G/B           no       sRGB-encoded
mip_level  mip_level.L            no       a colour per level: 0 red, 1 orange, 2 yellow,
                                           3 green, 4 cyan, 5 blue, 6+ magenta, blended
shadow     shadow.<light>         no       one grey PNG per light (out.shadow.<light>.png),
                                           white = lit
shadow_test shadow_test.R/G/B     no       as is: green lit, red shadowed, yellow lit only
                                           thanks to the bias, blue facing away
light_depth (own files)           yes      out.light_depth.<light>.exr / .png, near dark
shading_rate shading_rate.N      no       fragments shaded per pixel: log2 of it over the
                                           image's largest, black 1 .. white most
normal_perturbed, normal_geometric, tangent: X/Y/Z, PNG v * 0.5 + 0.5; height.H (float32),
PNG low dark .. high light
=========  =====================  =======  ================================================
"float32" AOVs keep full precision in a half EXR (half has 11 significant bits: depth would
band). Pixels not covered by geometry (alpha 0) are black in the PNG unless the row says
otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from texrender.errors import UsageError
from texrender.textures.color import linear_to_srgb

# (values (H, W, C) float32 finite, covered (H, W) bool) -> display RGB (H, W, 3) in [0, 1]
PngRemap = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class AOVSpec:
    name: str
    layer: str
    channels: tuple[str, ...]  # channel suffixes inside the layer; () = named per render
    full_precision: bool  # always float32 in EXR, even when the beauty is half
    to_png: PngRemap
    doc: str

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(f"{self.layer}.{c}" for c in self.channels)

    def as_channels(self, array) -> np.ndarray:
        """``array`` as float32 (H, W, C) with C = len(channels); (H, W) allowed for C = 1."""
        a = np.asarray(array, dtype=np.float32)
        if a.ndim == 2:
            a = a[:, :, None]
        expected = len(self.channels) or 1  # a per-render channel is written one at a time
        if a.ndim != 3 or a.shape[2] != expected:
            raise ValueError(f"AOV {self.name!r} needs (H, W, {len(self.channels)}) values, "
                             f"got shape {np.shape(array)}")
        return a


def _grey(x: np.ndarray) -> np.ndarray:
    return np.repeat(x[:, :, None], 3, axis=2).astype(np.float32)


def _covered_only(rgb: np.ndarray, covered: np.ndarray) -> np.ndarray:
    return np.where(covered[:, :, None], rgb, np.float32(0.0)).astype(np.float32)


def _depth_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    d = values[:, :, 0].astype(np.float64)
    out = np.ones(d.shape, dtype=np.float64)
    if covered.any():
        lo = d[covered].min()
        hi = d[covered].max()
        span = hi - lo
        out[covered] = (d[covered] - lo) / span if span > 0.0 else 0.0
    return _grey(out)


def _normal_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    return _covered_only(np.clip(values * np.float32(0.5) + np.float32(0.5), 0.0, 1.0), covered)


def _uv_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    frac = values - np.floor(values)
    rgb = np.concatenate([frac, np.zeros(values.shape[:2] + (1,), np.float32)], axis=2)
    return _covered_only(rgb, covered)


_LEVEL_COLOURS = np.array([[1.0, 0.1, 0.1], [1.0, 0.55, 0.0], [1.0, 1.0, 0.1], [0.1, 0.85, 0.2],
                           [0.1, 0.9, 0.9], [0.15, 0.3, 1.0], [0.9, 0.2, 0.9]], dtype=np.float32)


def _mip_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    level = np.clip(values[:, :, 0], 0.0, len(_LEVEL_COLOURS) - 1.0)
    lo = np.floor(level).astype(np.int64)
    hi = np.minimum(lo + 1, len(_LEVEL_COLOURS) - 1)
    f = (level - lo)[:, :, None]
    rgb = _LEVEL_COLOURS[lo] * (1.0 - f) + _LEVEL_COLOURS[hi] * f
    return _covered_only(rgb.astype(np.float32), covered)


def _rate_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    rate = np.maximum(values[:, :, 0], 1.0)
    top = float(np.log2(rate.max())) if rate.size else 0.0
    level = np.log2(rate) / top if top > 0.0 else np.zeros_like(rate)
    return _covered_only(_grey(level.astype(np.float32)), covered)


def _grey_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    return _covered_only(_grey(np.clip(values[:, :, 0], 0.0, 1.0)), covered)


def _as_is_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    return _covered_only(np.clip(values, 0.0, 1.0).astype(np.float32), covered)


def _albedo_png(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    return _covered_only(linear_to_srgb(np.clip(values, 0.0, 1.0)), covered)


AOVS: dict[str, AOVSpec] = {
    spec.name: spec for spec in (
        AOVSpec("depth", "depth", ("Z",), True, _depth_png,
                "depth from the camera, world units"),
        AOVSpec("normal", "normal", ("X", "Y", "Z"), False, _normal_png,
                "world-space shading normal"),
        # uv in float32: half keeps 11 bits, a texel of a 1024 map at u = 4 already.
        AOVSpec("uv", "uv", ("U", "V"), True, _uv_png, "texture coordinates, uv set 0"),
        AOVSpec("uv1", "uv1", ("U", "V"), True, _uv_png, "texture coordinates, uv set 1"),
        AOVSpec("albedo", "albedo", ("R", "G", "B"), False, _albedo_png,
                "linear diffuse reflectance after texturing and layers"),
        AOVSpec("mip_level", "mip_level", ("L",), False, _mip_png,
                "MIP level of the albedo lookup (0 = full resolution), coverage-weighted"),
        AOVSpec("shadow", "shadow", (), False, _grey_png,
                "per-light shadow visibility in [0, 1], one channel per light name"),
        AOVSpec("shadow_test", "shadow_test", ("R", "G", "B"), False, _as_is_png,
                "the classic depth-compare picture for the first shadow-mapped light"),
        AOVSpec("normal_perturbed", "normal_perturbed", ("X", "Y", "Z"), False, _normal_png,
                "world-space shading normal after bump and normal maps"),
        AOVSpec("normal_geometric", "normal_geometric", ("X", "Y", "Z"), False, _normal_png,
                "world-space geometric (facet) normal, facing the camera"),
        AOVSpec("height", "height", ("H",), True, _depth_png,
                "sampled bump height (or displacement height), world units"),
        AOVSpec("tangent", "tangent", ("X", "Y", "Z"), False, _normal_png,
                "world-space unit tangent (along +u)"),
        AOVSpec("reflection", "reflection", ("X", "Y", "Z"), False, _normal_png,
                "world-space reflection vector r = 2(n.v)n - v, PNG r * 0.5 + 0.5"),
        AOVSpec("shading_rate", "shading_rate", ("N",), False, _rate_png,
                "fragments shaded per pixel: 1 per triangle (pixel), up to the samples "
                "(sample, and where adaptive re-shaded)"),
        AOVSpec("light_depth", "light_depth", ("Z",), True, _depth_png,
                "each shadow map's depth, world units, written as files of their own"),
    )
}


def aov_spec(name: str) -> AOVSpec:
    """The registry row of ``name``; UsageError listing the known AOVs otherwise."""
    try:
        return AOVS[name]
    except KeyError:
        raise UsageError(f"unknown AOV {name!r}; known: {', '.join(AOVS)}") from None
