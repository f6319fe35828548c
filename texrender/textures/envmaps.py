"""Environment maps in NumPy: reading, the three classic mappings, conversion, prefiltering, SH.

What ``texrender envmap convert`` and the shading kernel's EnvMap builder
(:mod:`texrender.shading.envmap`) stand on; this module never imports numba. World space is
right-handed with y up; docs/environment-maps.md has the pictures. In short:

``latlong``  OpenEXR's convention: longitude ``lon = atan2(x, z)``, latitude ``lat = asin(y)``;
             the image's left edge is lon = +pi, its centre lon = 0 (+z), a quarter in from the
             left +x, the top row +y. Texture space as everywhere in texrender:
             ``u = 1/2 - lon / 2pi``, ``v = 1/2 + lat / pi``, texel (i, j) centred at
             ``u = (i + 0.5) / W``, ``v = 1 - (j + 0.5) / H``.
``cube``     OpenGL's face table (major axis -> face, sc, tc, ma), faces in the order +X, -X,
             +Y, -Y, +Z, -Z; ``s = (sc / |ma| + 1) / 2``, t likewise; face texel (i, j) (column,
             row from the top of the stored image) is centred at ``s = (i + 0.5) / N``,
             ``t = (j + 0.5) / N``: t grows downwards, as in the spec's images.
``sphere``   OpenGL's GL_SPHERE_MAP in eye space (camera at the origin looking down -z, y up):
             ``p = sqrt(rx^2 + ry^2 + (rz + 1)^2)``, ``s = rx / 2p + 1/2``, ``t = ry / 2p + 1/2``,
             t = 1 at the top row. Converting to or from world space assumes eye = world.

Every map answers ``lookup(directions, cone)``: a filtered value for each direction, where
``cone`` is the footprint as the full angle (radians) of the cone of directions it stands for.
Lookups pick MIP levels from that angle (never from differences of wrapped texture
coordinates) and are continuous everywhere: across the longitude wrap, at both poles (which read
a pole value, the mean of the polar row, as the limit), across cube edges (faces carry a border
from their neighbours), and at the sphere map's singular direction (0, 0, -1) (blended to the
rim's mean). These are the slow, obvious references for the numba lookups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from texrender.errors import ImageError, SceneError
from texrender.textures.color import srgb_to_linear

MAPPINGS = ("latlong", "cube", "sphere")
CUBE_LAYOUTS = ("hcross", "vcross", "vstrip", "hstrip")
FACE_NAMES = ("px", "nx", "py", "ny", "pz", "nz")  # what "{face}" in a path becomes
DEFAULT_ROUGHNESS_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.55, 0.7, 0.85, 1.0)

# Face blocks (column, row, quarter turns counter-clockwise) of the single-image layouts, in
# units of the face size; +X, -X, +Y, -Y, +Z, -Z.
_LAYOUT_BLOCKS = {
    "hcross": (4, 3, ((2, 1, 0), (0, 1, 0), (1, 0, 0), (1, 2, 0), (1, 1, 0), (3, 1, 0))),
    "vcross": (3, 4, ((2, 1, 0), (0, 1, 0), (1, 0, 0), (1, 2, 0), (1, 1, 0), (1, 3, 2))),
    "vstrip": (1, 6, tuple((0, f, 0) for f in range(6))),
    "hstrip": (6, 1, tuple((f, 0, 0) for f in range(6))),
}

_CHUNK = 1 << 18  # directions per resampling batch: bounds the temporaries to ~100 MB
_TINY = 1e-30     # squared length below which a direction counts as zero


def parse_mapping(name, file=None, key=None) -> str:
    """``name`` as one of :data:`MAPPINGS` (case-insensitive); SceneError listing them."""
    text = str(name).lower()
    if text not in MAPPINGS:
        raise SceneError(f"invalid environment mapping {name!r}; must be one of: "
                         f"{', '.join(MAPPINGS)}", file=file, key=key)
    return text


# ---------------------------------------------------------------- directions <-> texture space

def _unit(dirs):
    """float64 (N, 3) unit vectors and a mask of the rows that were zero or not finite."""
    d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    n2 = np.einsum("ij,ij->i", d, d)
    bad = ~(np.isfinite(n2) & (n2 > _TINY))
    d = np.where(bad[:, None], (0.0, 1.0, 0.0), d)
    return d / np.sqrt(np.where(bad, 1.0, n2))[:, None], bad


def latlong_uv(dirs) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of directions (N, 3) in the lat-long map; need not be unit length."""
    d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    lon = np.arctan2(d[:, 0], d[:, 2])
    lat = np.arctan2(d[:, 1], np.hypot(d[:, 0], d[:, 2]))
    return 0.5 - lon / (2.0 * np.pi), 0.5 + lat / np.pi


def latlong_direction(u, v) -> np.ndarray:
    """Unit directions (N, 3) of lat-long texture coordinates."""
    lon = np.pi * (1.0 - 2.0 * np.asarray(u, dtype=np.float64))
    lat = np.pi * (np.asarray(v, dtype=np.float64) - 0.5)
    c = np.cos(lat)
    return np.stack([np.sin(lon) * c, np.sin(lat), np.cos(lon) * c], axis=-1)


def cube_face_st(dirs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face, s, t) by OpenGL's table; ties go to x, then y (as OpenEXR breaks them)."""
    d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    on_x = (ax >= ay) & (ax >= az)
    on_y = ~on_x & (ay >= az)
    on_z = ~on_x & ~on_y
    face = np.where(on_x, np.where(x > 0, 0, 1),
                    np.where(on_y, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    # (sc, tc, ma) per face: +X (-z, -y, x)  -X (z, -y, x)  +Y (x, z, y)  -Y (x, -z, y)
    #                        +Z (x, -y, z)   -Z (-x, -y, z)
    sc = np.choose(face, [-z, z, x, x, x, -x])
    tc = np.choose(face, [-y, -y, z, -z, -y, -y])
    ma = np.choose(face, [ax, ax, ay, ay, az, az])
    ma = np.where(ma > 0.0, ma, 1.0)  # the zero vector: face +X, centre
    return face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)


def cube_direction(face, s, t) -> np.ndarray:
    """Unit directions of cube coordinates; s, t outside [0, 1] extend the face's plane."""
    face = np.asarray(face)
    sc = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    tc = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    one = np.ones_like(sc)
    x = np.choose(face, [one, -one, sc, sc, sc, -sc])
    y = np.choose(face, [-tc, -tc, one, -one, -tc, -tc])
    z = np.choose(face, [-sc, sc, tc, -tc, one, -one])
    d = np.stack([x, y, z], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def sphere_st(dirs) -> tuple[np.ndarray, np.ndarray]:
    """GL_SPHERE_MAP (s, t) of eye-space directions; the singular (0, 0, -1) gives (1, 1/2)."""
    d, _ = _unit(dirs)
    p = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (d[:, 2] + 1.0) ** 2)
    singular = p <= 0.0
    p = np.where(singular, 1.0, p)
    s = np.where(singular, 1.0, d[:, 0] / (2.0 * p) + 0.5)
    t = np.where(singular, 0.5, d[:, 1] / (2.0 * p) + 0.5)
    return s, t


def sphere_direction(s, t) -> np.ndarray:
    """Eye-space reflection directions of sphere-map coordinates (outside the disc: its rim).

    The map shows a mirror ball seen from +z: its normal at (s, t) is
    ``n = (2s - 1, 2t - 1, sqrt(1 - rho^2))`` and the view vector ``v = (0, 0, 1)`` reflects to
    ``r = 2 (n.v) n - v``.
    """
    nx = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    ny = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    rho = np.hypot(nx, ny)
    outside = rho > 1.0
    scale = np.where(outside, 1.0 / np.where(outside, rho, 1.0), 1.0)
    nx, ny = nx * scale, ny * scale
    nz = np.sqrt(np.maximum(0.0, 1.0 - nx * nx - ny * ny))
    return np.stack([2.0 * nz * nx, 2.0 * nz * ny, 2.0 * nz * nz - 1.0], axis=-1)


def rotation_y(degrees: float) -> np.ndarray:
    """3x3 rotation by ``degrees`` about +y (right-handed: +z turns towards +x)."""
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# ---------------------------------------------------------------- area resampling and MIP levels

def _box_resample(a, edges_in, edges_out, axis: int) -> np.ndarray:
    """Average ``a`` (float64) over each output cell along ``axis``: cells given by increasing
    edges, input read as piecewise constant. The running integral of the input is piecewise
    linear, so interpolating it at the output edges and differencing is exact."""
    a = np.moveaxis(a, axis, 0)
    widths = np.diff(edges_in).reshape((-1,) + (1,) * (a.ndim - 1))
    running = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a * widths, axis=0)])
    e = np.clip(edges_out, edges_in[0], edges_in[-1])
    k = np.clip(np.searchsorted(edges_in, e, side="right") - 1, 0, len(edges_in) - 2)
    frac = ((e - edges_in[k]) / (edges_in[k + 1] - edges_in[k])).reshape(
        (-1,) + (1,) * (a.ndim - 1))
    at = running[k] + frac * (running[k + 1] - running[k])
    out = (at[1:] - at[:-1]) / np.diff(edges_out).reshape((-1,) + (1,) * (a.ndim - 1))
    return np.moveaxis(out, 0, axis)


def _latitude_edges(h: int) -> np.ndarray:
    """-sin(latitude) at the row edges, top to bottom: increasing, and uniform in solid angle."""
    return -np.sin(np.pi * (0.5 - np.arange(h + 1) / h))


def resample_latlong(pixels, height: int, width: int) -> np.ndarray:
    """A lat-long image averaged over each new texel's solid angle (float32)."""
    h, w = pixels.shape[:2]
    out = _box_resample(np.asarray(pixels, dtype=np.float64), _latitude_edges(h),
                        _latitude_edges(height), 0)
    out = _box_resample(out, np.linspace(0.0, 1.0, w + 1), np.linspace(0.0, 1.0, width + 1), 1)
    return out.astype(np.float32)


def _resample_square(pixels, n: int) -> np.ndarray:
    """A square image (..., N, N, C) box-averaged to n x n (float32)."""
    a = np.asarray(pixels, dtype=np.float64)
    e_in = np.linspace(0.0, 1.0, a.shape[-2] + 1)
    e_out = np.linspace(0.0, 1.0, n + 1)
    out = _box_resample(_box_resample(a, e_in, e_out, a.ndim - 3), e_in, e_out, a.ndim - 2)
    return out.astype(np.float32)


def _half(n: int) -> int:
    return max(1, (n + 1) // 2)


def _levels_and_weights(cone, texels_per_radian, n_levels):
    """MIP levels (l0, l0 + 1 capped) and the weight of the second for footprints ``cone``.

    The footprint in level-0 texels is ``f = cone * texels_per_radian``; level
    ``l0 = floor(log2 f)`` and the weight ``f / 2**l0 - 1`` (linear in the footprint, so no
    logarithm is needed at run time); ``f <= 1`` (or NaN) reads level 0 alone.
    """
    f = np.asarray(cone, dtype=np.float64) * texels_per_radian
    f = np.minimum(np.where(f > 1.0, f, 1.0), 2.0 ** n_levels)  # NaN -> 1, Inf -> coarsest
    _, e = np.frexp(f)
    l0 = np.minimum(e - 1, n_levels - 1)
    weight = np.where(l0 >= n_levels - 1, 0.0, f / np.exp2(l0) - 1.0)
    return l0, np.minimum(l0 + 1, n_levels - 1), weight


def _trilinear(sample_level, l0, l1, weight) -> np.ndarray:
    out0 = np.empty((l0.shape[0], 3))
    out1 = np.empty((l0.shape[0], 3))
    for level in np.unique(np.concatenate([l0, l1])):
        for levels, out in ((l0, out0), (l1, out1)):
            idx = np.nonzero(levels == level)[0]
            if idx.size:
                out[idx] = sample_level(int(level), idx)
    return out0 + weight[:, None] * (out1 - out0)


def _lerp(a, b, t):
    return a + t * (b - a)


def _rgb(name: str, pixels) -> np.ndarray:
    p = np.asarray(pixels, dtype=np.float32)
    if p.ndim == 2:
        p = p[:, :, None]
    if p.ndim != 3 or p.shape[2] not in (1, 3) or min(p.shape[:2]) < 1:
        raise ValueError(f"{name}: pixels must be (H, W, 1 or 3), got {p.shape}")
    if p.shape[2] == 1:
        p = np.repeat(p, 3, axis=2)
    # A NaN/Inf texel would spread through every MIP level and prefiltered level; 0 is inert.
    return np.ascontiguousarray(np.where(np.isfinite(p), p, 0.0), dtype=np.float32)


# ---------------------------------------------------------------- the three maps

@dataclass(frozen=True, eq=False)
class LatLongMap:
    """A lat-long environment: ``pixels`` (H, W, 3) float32, row 0 at latitude +pi/2."""

    pixels: np.ndarray
    mapping = "latlong"

    def __post_init__(self):
        object.__setattr__(self, "pixels", _rgb("lat-long map", self.pixels))

    @property
    def height(self) -> int:
        return self.pixels.shape[0]

    @cached_property
    def levels(self) -> tuple[np.ndarray, ...]:
        """MIP levels, each texel the solid-angle-weighted mean of the texels it covers."""
        levels = [self.pixels]
        while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 2:
            h, w = levels[-1].shape[:2]
            levels.append(resample_latlong(levels[-1], _half(h), _half(w)))
        return tuple(levels)

    @cached_property
    def poles(self) -> np.ndarray:
        """(levels, 2, 3): the north and south pole value of each level (polar rows' means)."""
        return np.array([[lv[0].mean(axis=0, dtype=np.float64),
                          lv[-1].mean(axis=0, dtype=np.float64)] for lv in self.levels],
                        dtype=np.float32)

    def sample_level(self, level: int, u, v) -> np.ndarray:
        """Bilinear lookup in one level: wraps in u, blends to the pole value above the
        centre of the first row and below the centre of the last."""
        img = self.levels[level].astype(np.float64)
        north, south = self.poles[level].astype(np.float64)
        h, w = img.shape[:2]
        x = np.asarray(u, dtype=np.float64) * w - 0.5
        i0 = np.floor(x)
        fx = (x - i0)[:, None]
        i0 = i0.astype(np.int64) % w
        i1 = (i0 + 1) % w
        y = (1.0 - np.asarray(v, dtype=np.float64)) * h - 0.5
        j0 = np.floor(y)
        fy = (y - j0)[:, None]
        j0 = j0.astype(np.int64)
        top_j = np.clip(j0, 0, h - 1)
        bottom_j = np.clip(j0 + 1, 0, h - 1)
        top = _lerp(img[top_j, i0], img[top_j, i1], fx)
        bottom = _lerp(img[bottom_j, i0], img[bottom_j, i1], fx)
        out = _lerp(top, bottom, fy)
        yc = y[:, None]
        out = np.where(yc < 0.0, _lerp(north, top, 2.0 * yc + 1.0), out)
        return np.where(yc > h - 1, _lerp(top, south, 2.0 * (yc - (h - 1))), out)

    def lookup(self, dirs, cone=0.0) -> np.ndarray:
        d, bad = _unit(dirs)
        u, v = latlong_uv(d)
        cone = np.broadcast_to(np.asarray(cone, dtype=np.float64), u.shape)
        l0, l1, weight = _levels_and_weights(cone, self.height / np.pi, len(self.levels))
        out = _trilinear(lambda lv, idx: self.sample_level(lv, u[idx], v[idx]), l0, l1, weight)
        return np.where(bad[:, None], self.levels[-1].mean(axis=(0, 1)), out).astype(np.float32)


@dataclass(frozen=True, eq=False)
class CubeMap:
    """A cube map: ``faces`` (6, N, N, 3) float32 in the order +X, -X, +Y, -Y, +Z, -Z."""

    faces: np.ndarray
    mapping = "cube"

    def __post_init__(self):
        f = np.asarray(self.faces)
        if f.ndim != 4 or f.shape[0] != 6 or f.shape[1] != f.shape[2]:
            raise ValueError(f"cube faces must be (6, N, N, C), got {f.shape}")
        object.__setattr__(self, "faces", np.stack([_rgb("cube face", x) for x in f]))

    @property
    def size(self) -> int:
        return self.faces.shape[1]

    @cached_property
    def levels(self) -> tuple[np.ndarray, ...]:
        """MIP levels (6, n + 2, n + 2, 3): each face with a one-texel border sampled from its
        neighbours, so bilinear filtering is continuous across cube edges."""
        faces = [self.faces]
        while faces[-1].shape[1] > 1:
            faces.append(_resample_square(faces[-1], _half(faces[-1].shape[1])))
        return tuple(_bordered(f) for f in faces)

    def sample_level(self, level: int, face, s, t) -> np.ndarray:
        img = self.levels[level].astype(np.float64)
        n = img.shape[1] - 2
        x = np.clip(np.asarray(s) * n + 0.5, 0.0, n + 1.0)  # + 1 - 0.5: the border column
        y = np.clip(np.asarray(t) * n + 0.5, 0.0, n + 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), n)
        j0 = np.minimum(np.floor(y).astype(np.int64), n)
        fx = (x - i0)[:, None]
        fy = (y - j0)[:, None]
        top = _lerp(img[face, j0, i0], img[face, j0, i0 + 1], fx)
        bottom = _lerp(img[face, j0 + 1, i0], img[face, j0 + 1, i0 + 1], fx)
        return _lerp(top, bottom, fy)

    def lookup(self, dirs, cone=0.0) -> np.ndarray:
        d, bad = _unit(dirs)
        face, s, t = cube_face_st(d)
        cone = np.broadcast_to(np.asarray(cone, dtype=np.float64), s.shape)
        # A face texel spans 2/N in sc; at (sc, tc) one radian is (1 + sc^2 + tc^2) units
        # of sc along the radial direction (the larger axis of the footprint).
        stretch = 1.0 + (2.0 * s - 1.0) ** 2 + (2.0 * t - 1.0) ** 2
        l0, l1, weight = _levels_and_weights(cone * stretch, 0.5 * self.size, len(self.levels))
        out = _trilinear(lambda lv, idx: self.sample_level(lv, face[idx], s[idx], t[idx]),
                         l0, l1, weight)
        mean = self.levels[-1][:, 1, 1].mean(axis=0)
        return np.where(bad[:, None], mean, out).astype(np.float32)


def _bordered(faces) -> np.ndarray:
    """Faces (6, n, n, 3) with a border row/column on each side taken from the adjacent face."""
    n = faces.shape[1]
    out = np.zeros((6, n + 2, n + 2, 3), dtype=np.float32)
    out[:, 1:-1, 1:-1] = faces
    k = np.arange(-1, n + 1)
    inner = k[1:-1]
    ring = np.concatenate([np.stack([k, np.full_like(k, -1)], 1),
                           np.stack([k, np.full_like(k, n)], 1),
                           np.stack([np.full_like(inner, -1), inner], 1),
                           np.stack([np.full_like(inner, n), inner], 1)])
    src = faces.astype(np.float64)
    for f in range(6):
        d = cube_direction(np.full(len(ring), f), (ring[:, 0] + 0.5) / n, (ring[:, 1] + 0.5) / n)
        g, s, t = cube_face_st(d)
        # Clamped bilinear inside the neighbour face the extended texel centre lands on.
        x = np.clip(s * n - 0.5, 0.0, n - 1.0)
        y = np.clip(t * n - 0.5, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        j0 = np.minimum(np.floor(y).astype(np.int64), max(n - 2, 0))
        i1 = np.minimum(i0 + 1, n - 1)
        j1 = np.minimum(j0 + 1, n - 1)
        fx = (x - i0)[:, None]
        fy = (y - j0)[:, None]
        top = _lerp(src[g, j0, i0], src[g, j0, i1], fx)
        bottom = _lerp(src[g, j1, i0], src[g, j1, i1], fx)
        out[f, ring[:, 1] + 1, ring[:, 0] + 1] = _lerp(top, bottom, fy)
    return out


@dataclass(frozen=True, eq=False)
class SphereMap:
    """A GL_SPHERE_MAP image: ``pixels`` (N, N, 3) float32, the disc touching the image edges."""

    pixels: np.ndarray
    mapping = "sphere"

    def __post_init__(self):
        p = _rgb("sphere map", self.pixels)
        if p.shape[0] != p.shape[1]:
            raise ValueError(f"a sphere map must be square, got {p.shape[1]}x{p.shape[0]}")
        object.__setattr__(self, "pixels", p)

    @property
    def size(self) -> int:
        return self.pixels.shape[0]

    @property
    def valid_radius(self) -> float:
        """Texels whose centre lies further out (in units of the disc's radius) are rebuilt."""
        return 1.0 - 1.0 / self.size  # half a texel inside the rim: the texel is mostly inside

    @property
    def fill_radius(self) -> float:
        """Radius whose bilinear neighbours (within 2*sqrt(2)/N) are all valid texels."""
        return self.valid_radius - 2.0 * math.sqrt(2.0) / self.size

    @property
    def blend_p(self) -> float:
        """p below which lookups blend towards the rim mean (p of the fill radius)."""
        return 2.0 * math.sqrt(max(0.0, 1.0 - self.fill_radius ** 2))

    @cached_property
    def filled(self) -> np.ndarray:
        """The image with every texel outside the valid disc replaced by the value at the fill
        radius on its ray from the centre, so filtering near the rim never reads the black
        corners."""
        n = self.size
        j, i = np.mgrid[0:n, 0:n]
        x = (i + 0.5) / n * 2.0 - 1.0
        y = 1.0 - (j + 0.5) / n * 2.0
        rho = np.hypot(x, y)
        out = self.pixels.copy()
        outside = rho > self.valid_radius
        if outside.any():
            k = self.fill_radius / np.maximum(rho[outside], 1e-12)  # 1e-12: no division by 0
            s = (x[outside] * k + 1.0) * 0.5
            t = (y[outside] * k + 1.0) * 0.5
            out[outside] = _sample_square_clamped(self.pixels.astype(np.float64), s, t)
        return out

    @cached_property
    def levels(self) -> tuple[np.ndarray, ...]:
        levels = [self.filled]
        while levels[-1].shape[0] > 1:
            levels.append(_resample_square(levels[-1], _half(levels[-1].shape[0])))
        return tuple(levels)

    @cached_property
    def rim_mean(self) -> np.ndarray:
        """Mean of the texels between the fill and valid radii: the singular direction's value."""
        n = self.size
        j, i = np.mgrid[0:n, 0:n]
        rho = np.hypot((i + 0.5) / n * 2.0 - 1.0, (j + 0.5) / n * 2.0 - 1.0)
        ring = (rho >= self.fill_radius - 2.0 / n) & (rho <= self.valid_radius)
        return self.pixels[ring].mean(axis=0, dtype=np.float64).astype(np.float32)

    def lookup(self, dirs, cone=0.0) -> np.ndarray:
        """Values for eye-space directions (r = (0, 0, -1) is the singular direction)."""
        d, bad = _unit(dirs)
        p = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (d[:, 2] + 1.0) ** 2)
        s, t = sphere_st(d)
        cone = np.broadcast_to(np.asarray(cone, dtype=np.float64), s.shape)
        # One radian is 1/p units of the disc's radius tangentially (p/4 radially); the
        # footprint is their geometric mean, 1/2 (the isotropic one of the same area); N/2
        # texels per unit.
        l0, l1, weight = _levels_and_weights(cone * 0.5, 0.5 * self.size, len(self.levels))
        out = _trilinear(lambda lv, idx: _sample_square_clamped(
            self.levels[lv].astype(np.float64), s[idx], t[idx]), l0, l1, weight)
        x = np.clip(p / self.blend_p, 0.0, 1.0)[:, None]
        rim = self.rim_mean.astype(np.float64)
        out = _lerp(rim, out, x * x * (3.0 - 2.0 * x))
        mean = self.levels[-1][0, 0]
        return np.where(bad[:, None], mean, out).astype(np.float32)


def _sample_square_clamped(img, s, t) -> np.ndarray:
    """Bilinear, clamped at the edges, t = 1 at the top row (float64 image)."""
    h, w = img.shape[:2]
    x = np.clip(np.asarray(s) * w - 0.5, 0.0, w - 1.0)
    y = np.clip((1.0 - np.asarray(t)) * h - 0.5, 0.0, h - 1.0)
    i0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    j0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    i1 = np.minimum(i0 + 1, w - 1)
    j1 = np.minimum(j0 + 1, h - 1)
    fx = (x - i0)[:, None]
    fy = (y - j0)[:, None]
    return _lerp(_lerp(img[j0, i0], img[j0, i1], fx), _lerp(img[j1, i0], img[j1, i1], fx), fy)


Environment = LatLongMap | CubeMap | SphereMap


# ---------------------------------------------------------------- cube layouts

def detect_cube_layout(width: int, height: int) -> str:
    """The single-image cube layout an image of this size holds; ValueError if none fits."""
    for name, (cols, rows, _) in _LAYOUT_BLOCKS.items():
        if width * rows == height * cols and width % cols == 0:
            return name
    raise ValueError(f"cannot detect the cube layout of a {width}x{height} image: expected "
                     "4Nx3N (hcross), 3Nx4N (vcross), Nx6N (vstrip) or 6NxN (hstrip)")


def cube_from_image(pixels, layout: str | None = None) -> CubeMap:
    """Cut the six faces out of one image in a cross or strip layout (detected if None)."""
    pixels = np.asarray(pixels)
    h, w = pixels.shape[:2]
    layout = layout or detect_cube_layout(w, h)
    cols, rows, blocks = _LAYOUT_BLOCKS[layout]
    n = w // cols
    if w != n * cols or h != n * rows:
        raise ValueError(f"a {layout} cube image must be {cols}Nx{rows}N, got {w}x{h}")
    faces = [np.rot90(pixels[r * n:(r + 1) * n, c * n:(c + 1) * n], -turns)
             for c, r, turns in blocks]
    return CubeMap(np.stack(faces))


def cube_to_image(cube: CubeMap, layout: str = "hcross") -> np.ndarray:
    """The faces laid out in one image (unused blocks of a cross are 0)."""
    cols, rows, blocks = _LAYOUT_BLOCKS[layout]
    n = cube.size
    out = np.zeros((rows * n, cols * n, 3), dtype=np.float32)
    for face, (c, r, turns) in zip(cube.faces, blocks):
        out[r * n:(r + 1) * n, c * n:(c + 1) * n] = np.rot90(face, turns)
    return out


# ---------------------------------------------------------------- reading and writing

def read_env_image(path, layer: str | None = None) -> np.ndarray:
    """RGB float32 (H, W, 3) linear pixels of an image file, row 0 at the top.

    Channels R, G, B (or Y) by name; in a layered file the named ``layer`` (``diffuse.R`` ...),
    and without one the sum of the ``diffuse`` and ``specular`` layers where both exist (a
    Blender matcap as Blender shows it on a white material), else the first layer with R, G, B.
    8- and 16-bit files are sRGB-decoded, float files are linear.
    """
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageError(f"cannot read image {path}: "
                         f"{(oiio.geterror() or 'unknown error').strip()}")
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        raw = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
        if raw is None or inp.has_error:
            raise ImageError(f"cannot read image {path}: "
                             f"{(inp.geterror() or oiio.geterror() or 'read failed').strip()}")
        formats = list(spec.channelformats) or [spec.format] * spec.nchannels
    finally:
        inp.close()
    raw = np.asarray(raw, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    index = {n: i for i, n in enumerate(names)}

    def rgb(prefix):
        keys = [f"{prefix}{c}" for c in "RGB"]
        return [index[k] for k in keys] if all(k in index for k in keys) else None

    if layer is not None:
        picks = [rgb(f"{layer}.")]
        if picks[0] is None:
            layers = sorted({n.rpartition(".")[0] for n in names if "." in n})
            raise ImageError(f"{path}: no layer {layer!r} with R, G, B channels; layers: "
                             f"{', '.join(layers) or 'none'}")
    elif rgb("") is not None:
        picks = [rgb("")]
    elif rgb("diffuse.") is not None and rgb("specular.") is not None:
        picks = [rgb("diffuse."), rgb("specular.")]
    elif "Y" in index:
        picks = [[index["Y"]] * 3]
    else:
        firsts = [rgb(n.rpartition(".")[0] + ".") for n in names if "." in n]
        firsts = [f for f in firsts if f is not None]
        picks = [firsts[0] if firsts else [0, min(1, spec.nchannels - 1),
                                           min(2, spec.nchannels - 1)]]
    pixels = sum(raw[:, :, p] for p in picks)
    floats = (oiio.BASETYPE.HALF, oiio.BASETYPE.FLOAT, oiio.BASETYPE.DOUBLE)
    if not any(formats[i].basetype in floats for i in picks[0]):
        pixels = srgb_to_linear(pixels)
    return _rgb(str(path), pixels)


def _face_paths(source) -> list[Path] | None:
    if isinstance(source, (list, tuple)):
        if len(source) != 6:
            raise ValueError(f"a cube map needs six face files (+X, -X, +Y, -Y, +Z, -Z), "
                             f"got {len(source)}")
        return [Path(p) for p in source]
    if "{face}" in str(source):
        return [Path(str(source).replace("{face}", f)) for f in FACE_NAMES]
    return None


def guess_mapping(source) -> str:
    """The mapping an image's shape suggests: 2:1 lat-long, 1:1 sphere, else a cube layout."""
    if _face_paths(source) is not None:
        return "cube"
    inp = oiio.ImageInput.open(str(source))
    if inp is None:
        raise ImageError(f"cannot read image {source}: "
                         f"{(oiio.geterror() or 'unknown error').strip()}")
    w, h = inp.spec().width, inp.spec().height
    inp.close()
    if w == 2 * h:
        return "latlong"
    if w == h:
        return "sphere"
    try:
        detect_cube_layout(w, h)
    except ValueError:
        raise ImageError(f"{source}: cannot tell the mapping of a {w}x{h} image (2:1 is "
                         "lat-long, 1:1 a sphere map, 4:3, 3:4, 1:6, 6:1 a cube); "
                         "name it") from None
    return "cube"


def load_environment(source, mapping: str, *, layer: str | None = None,
                     layout: str | None = None) -> Environment:
    """Read an environment in ``mapping``; a cube is one image (``layout`` or detected), six
    files in a sequence, or a path with ``{face}`` (replaced by px, nx, py, ny, pz, nz)."""
    mapping = parse_mapping(mapping)
    faces = _face_paths(source)
    if mapping == "cube":
        if faces is not None:
            images = [read_env_image(p, layer) for p in faces]
            shapes = {im.shape for im in images}
            if len(shapes) != 1 or images[0].shape[0] != images[0].shape[1]:
                raise ImageError(f"cube faces {faces[0]} ...: need six square images of one "
                                 f"size, got {sorted(s[:2] for s in shapes)}")
            return CubeMap(np.stack(images))
        pixels = read_env_image(source, layer)
        try:
            return cube_from_image(pixels, layout)
        except ValueError as err:
            raise ImageError(f"{source}: {err}") from None
    if faces is not None:
        raise ImageError(f"{source}: six face files make a cube map, not {mapping}")
    pixels = read_env_image(source, layer)
    if mapping == "sphere":
        if pixels.shape[0] != pixels.shape[1]:
            raise ImageError(f"{source}: a sphere map must be square, got "
                             f"{pixels.shape[1]}x{pixels.shape[0]}")
        return SphereMap(pixels)
    return LatLongMap(pixels)


def environment_image(env: Environment, layout: str = "hcross") -> np.ndarray:
    """The pixels an environment is stored as (a cube in ``layout``)."""
    if isinstance(env, CubeMap):
        return cube_to_image(env, layout)
    return env.pixels


def save_environment(env: Environment, path, *, layout: str = "hcross",
                     half: bool = False) -> list[Path]:
    """Write an environment (EXR or PNG by extension); a cube to six files if ``path`` holds
    ``{face}``, else as one image in ``layout``. Returns the files written."""
    from texrender.output import check_writable, write_exr, write_png

    def write(p, pixels):
        p = check_writable(p)
        if p.suffix.lower() == ".exr":
            write_exr(p, pixels, half=half, metadata={"texrender:envmap": env.mapping})
        else:
            write_png(p, pixels)
        return p

    faces = _face_paths(path) if isinstance(env, CubeMap) else None
    if faces is not None:
        return [write(p, face) for p, face in zip(faces, env.faces)]
    return [write(Path(path), environment_image(env, layout))]


# ---------------------------------------------------------------- conversion

def default_size(env: Environment, to: str) -> int:
    """Size keeping the source's angular resolution near the horizon: lat-long height, cube
    face size, sphere-map diameter."""
    if isinstance(env, LatLongMap):
        base = env.height               # texel pi/H
    elif isinstance(env, CubeMap):
        base = 2 * env.size             # centre texel (pi/2)/N
    else:
        base = max(1, env.size // 2)    # centre texel 4/N
    return {"latlong": base, "cube": max(1, base // 2), "sphere": base}[to]


def _grid(rows: int, cols: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-texel sample positions (x right, y down, both in [0, 1]) of a rows x cols image:
    (rows, cols, k*k) each, k x k stratified per texel."""
    sub = (np.arange(k) + 0.5) / k
    x = (np.arange(cols)[:, None] + sub[None, :]) / cols        # (cols, k)
    y = (np.arange(rows)[:, None] + sub[None, :]) / rows        # (rows, k)
    gx = np.broadcast_to(x[None, :, None, :], (rows, cols, k, k))
    gy = np.broadcast_to(y[:, None, :, None], (rows, cols, k, k))
    return gx.reshape(rows, cols, k * k), gy.reshape(rows, cols, k * k)


def _resample(src: Environment, dirs, cones, rotation, weights=None) -> np.ndarray:
    """Filtered source values at sub-samples (..., k*k, 3), averaged over the samples (each
    times its weight when given: 0 for samples outside the image's domain)."""
    shape = dirs.shape[:-1]
    d = dirs.reshape(-1, 3) @ rotation  # row vectors: (R^T d)^T = d^T R
    c = np.broadcast_to(cones, shape).reshape(-1)
    out = np.empty((d.shape[0], 3), dtype=np.float32)
    for lo in range(0, d.shape[0], _CHUNK):
        out[lo:lo + _CHUNK] = src.lookup(d[lo:lo + _CHUNK], c[lo:lo + _CHUNK])
    out = out.reshape(*shape, 3).astype(np.float64)
    if weights is not None:
        out *= weights[..., None]
    return out.mean(axis=-2).astype(np.float32)


def convert(env: Environment, to: str, size: int | None = None, *, rotate: float = 0.0,
            supersample: int = 2) -> Environment:
    """Resample ``env`` into mapping ``to`` (size as :func:`default_size`), filtered.

    Each destination texel averages ``supersample``^2 stratified lookups of the source, each
    with a footprint of the sub-sample spacing, so minification reads the source's MIP levels
    and nothing aliases. ``rotate`` (degrees about +y) turns the environment: what the source
    shows in direction d appears at Ry(rotate) d. The sphere map is in eye space = world.
    """
    to = parse_mapping(to)
    size = int(size or default_size(env, to))
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    k = int(supersample)
    rotation = rotation_y(rotate)  # world_from_map; the lookup wants map_from_world = R^T
    if to == "latlong":
        h, w = size, 2 * size
        gx, gy = _grid(h, w, k)
        dirs = latlong_direction(gx, 1.0 - gy)
        return LatLongMap(_resample(env, dirs, np.pi / h / k, rotation))
    if to == "cube":
        gx, gy = _grid(size, size, k)
        faces = []
        for f in range(6):
            dirs = cube_direction(np.full(gx.shape, f), gx, gy)
            stretch = 1.0 + (2.0 * gx - 1.0) ** 2 + (2.0 * gy - 1.0) ** 2
            # A texel spans 2/N in sc, 2/N / sqrt(stretch) radians tangentially (the larger).
            faces.append(_resample(env, dirs, 2.0 / size / np.sqrt(stretch) / k, rotation))
        return CubeMap(np.stack(faces))
    gx, gy = _grid(size, size, k)
    s, t = gx, 1.0 - gy
    dirs = sphere_direction(s, t)
    p = np.sqrt(np.maximum(2.0 + 2.0 * dirs[..., 2], 0.0))
    # A texel spans 2/N of the radius, 4/p radians of it radially (the larger axis).
    with np.errstate(divide="ignore"):
        cones = np.minimum(np.pi, 8.0 / (size * k * p))
    inside = (np.hypot(2.0 * s - 1.0, 2.0 * t - 1.0) <= 1.0).astype(np.float64)
    return SphereMap(_resample(env, dirs, cones, rotation, inside))


def to_latlong(env: Environment) -> LatLongMap:
    """``env`` as a lat-long map (itself if it is one)."""
    return env if isinstance(env, LatLongMap) else convert(env, "latlong")


# ---------------------------------------------------------------- prefiltering for roughness

def phong_exponent(roughness: float) -> float:
    """Exponent n of the normalised Phong lobe ``(n + 1) / 2pi * max(0, cos)^n`` about the
    mirror direction that stands for ``roughness`` (perceptual, alpha = roughness^2).

    Blinn-Phong's half-vector exponent 2 / alpha^2 - 2 (Walter et al. 2007's match to
    Beckmann), divided by 4 because the reflected direction turns twice as far as the half
    vector. roughness 1 gives 0: the uniform hemisphere.
    """
    alpha = float(roughness) ** 2
    if alpha >= 1.0:
        return 0.0
    if alpha <= 0.0:
        return math.inf
    return (2.0 / alpha ** 2 - 2.0) / 4.0


def lobe_width(exponent: float) -> float:
    """Angular standard deviation of a Phong lobe: cos^n(x) ~ exp(-n x^2 / 2) (1 for n < 1)."""
    return 1.0 / math.sqrt(max(exponent, 1.0))


def prefilter_latlong(env: LatLongMap, roughness: float, *, min_height: int = 64) -> np.ndarray:
    """The lat-long map convolved with the Phong lobe of ``roughness`` (float32 (h, 2h, 3)).

    The height gives 1.5 texels per lobe standard deviation (at most the source's, at least
    ``min_height``). The convolution is exact on the grid: for an output row and a source row
    the lobe depends only on the longitude difference, so each row pair is a circular
    convolution done with FFTs. The lobe is cut off 5 standard deviations from its axis (where
    it is below exp(-12.5) of its peak), which also bounds the source rows an output row reads.
    Each output texel is divided by the lobe's discrete integral, so a constant map stays that
    constant.
    """
    n = phong_exponent(roughness)
    if not math.isfinite(n):
        return env.pixels.copy()
    sigma = lobe_width(n)
    h = int(min(env.height, max(min_height, math.ceil(1.5 * math.pi / sigma))))
    w = 2 * h
    src = resample_latlong(env.pixels, h, w).astype(np.float64)
    lat = np.pi * (0.5 - (np.arange(h) + 0.5) / h)
    edges = np.sin(np.pi * (0.5 - np.arange(h + 1) / h))
    area = (edges[:-1] - edges[1:]) * (2.0 * np.pi / w)  # solid angle of one texel per row
    reach = h if n < 1.0 else int(math.ceil(5.0 * sigma / (np.pi / h)))
    reach = min(reach, h - 1)
    cut = max(0.0, math.cos(5.0 * sigma)) if n >= 1.0 else 0.0
    spectra = np.fft.rfft(src, axis=1)                                  # (h, w/2+1, 3)
    cos_dlon = np.cos(2.0 * np.pi * np.arange(w) / w)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    acc = np.zeros_like(spectra)
    norm = np.zeros(h)
    # One pass per latitude offset d >= 0 between output row o and source row o + d, all rows
    # at once; the grid is symmetric about the equator, so the lobe of the pair
    # (o, o - d) is that of (h - 1 - o, h - 1 - o + d) and each lobe is built once.
    for d in range(reach + 1):
        o = np.arange(h - d)
        cos_g = ((sin_lat[o] * sin_lat[o + d])[:, None]
                 + (cos_lat[o] * cos_lat[o + d])[:, None] * cos_dlon[None, :])
        if n == 0.0:
            lobe = (cos_g > 0.0).astype(np.float64)
        else:
            lobe = np.zeros_like(cos_g)
            near = cos_g > cut
            lobe[near] = cos_g[near] ** n
        lobe_hat = np.fft.rfft(lobe, axis=1)[:, :, None]
        mass = lobe.sum(axis=1)
        norm[o] += mass * area[o + d]
        acc[o] += lobe_hat * (area[o + d][:, None, None] * spectra[o + d])
        if d > 0:
            mirror = h - 1 - o                      # output rows d .. h-1, reading row - d
            norm[mirror] += mass * area[mirror - d]
            acc[mirror] += lobe_hat * (area[mirror - d][:, None, None] * spectra[mirror - d])
    out = np.fft.irfft(acc, n=w, axis=1) / norm[:, None, None]
    return out.astype(np.float32)


# ---------------------------------------------------------------- spherical harmonics (l <= 2)

# Real SH basis constants in Ramamoorthi & Hanrahan (2001) order: L00, L1-1 (y), L10 (z),
# L11 (x), L2-2 (xy), L2-1 (yz), L20 (3z^2 - 1), L21 (xz), L22 (x^2 - y^2).
SH_Y00 = 0.5 / math.sqrt(math.pi)
SH_Y1 = math.sqrt(3.0 / (4.0 * math.pi))
SH_Y2 = math.sqrt(15.0 / (4.0 * math.pi))
SH_Y20 = 0.25 * math.sqrt(5.0 / math.pi)
SH_Y22 = 0.5 * SH_Y2
# Lambertian convolution per band: A0 = pi, A1 = 2 pi / 3, A2 = pi / 4.
SH_BAND = np.array([math.pi] + [2.0 * math.pi / 3.0] * 3 + [math.pi / 4.0] * 5)


def sh9_basis(dirs) -> np.ndarray:
    """(N, 9) basis values at unit directions."""
    d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return np.stack([np.full_like(x, SH_Y00), SH_Y1 * y, SH_Y1 * z, SH_Y1 * x,
                     SH_Y2 * x * y, SH_Y2 * y * z, SH_Y20 * (3.0 * z * z - 1.0),
                     SH_Y2 * x * z, SH_Y22 * (x * x - y * y)], axis=1)


def sh9_project(env: LatLongMap) -> np.ndarray:
    """SH coefficients (9, 3) of the map in its own space, float64.

    Each basis function is integrated exactly over each texel (products of closed-form
    integrals in y = sin(latitude) and longitude), so the projection is exact for the map read
    as piecewise constant: a constant map c gives L00 = sqrt(4 pi) c and zeros.
    """
    h, w = env.pixels.shape[:2]
    y_top = np.sin(np.pi * (0.5 - np.arange(h) / h))
    y_bot = np.sin(np.pi * (0.5 - np.arange(1, h + 1) / h))
    lon_l = np.pi * (1.0 - 2.0 * np.arange(w) / w)      # columns run towards -lon
    lon_r = np.pi * (1.0 - 2.0 * np.arange(1, w + 1) / w)

    def rows(f):
        return f(y_top) - f(y_bot)

    def cols(f):
        return f(lon_l) - f(lon_r)

    def rho3(y):
        return -(np.maximum(1.0 - y * y, 0.0) ** 1.5) / 3.0

    r1 = rows(lambda y: y)
    ry = rows(lambda y: 0.5 * y * y)
    rrho = rows(lambda y: 0.5 * (y * np.sqrt(np.maximum(1.0 - y * y, 0.0))
                                 + np.arcsin(np.clip(y, -1.0, 1.0))))
    ryrho = rows(rho3)
    rrho2 = rows(lambda y: y - y ** 3 / 3.0)
    ry2 = rows(lambda y: y ** 3 / 3.0)
    c1 = cols(lambda a: a)
    cs = cols(lambda a: -np.cos(a))
    cc = cols(np.sin)
    css = cols(lambda a: 0.5 * a - 0.25 * np.sin(2.0 * a))
    ccc = cols(lambda a: 0.5 * a + 0.25 * np.sin(2.0 * a))
    csc = cols(lambda a: 0.5 * np.sin(a) ** 2)
    pix = env.pixels.astype(np.float64)

    def integral(r, c):
        return np.einsum("j,jic,i->c", r, pix, c)

    one = integral(r1, c1)
    zz = integral(rrho2, ccc)
    xx = integral(rrho2, css)
    yy = integral(ry2, c1)
    return np.stack([SH_Y00 * one,
                     SH_Y1 * integral(ry, c1),
                     SH_Y1 * integral(rrho, cc),
                     SH_Y1 * integral(rrho, cs),
                     SH_Y2 * integral(ryrho, cs),
                     SH_Y2 * integral(ryrho, cc),
                     SH_Y20 * (3.0 * zz - one),
                     SH_Y2 * integral(rrho2, csc),
                     SH_Y22 * (xx - yy)])


def _fibonacci_directions(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    y = 1.0 - 2.0 * k / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(1.0 - y * y)
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)


def sh9_rotate(sh, map_from_world) -> np.ndarray:
    """Coefficients of ``f(M d)`` given those of ``f`` (M = ``map_from_world``, a rotation).

    Bands 0..2 are closed under rotation, so a least-squares fit at 32 directions is exact.
    """
    d = _fibonacci_directions(32)
    m = np.asarray(map_from_world, dtype=np.float64)
    rotated = sh9_basis(d @ m.T) @ np.asarray(sh, dtype=np.float64)
    return np.linalg.lstsq(sh9_basis(d), rotated, rcond=None)[0]


def sh9_irradiance(sh, normals) -> np.ndarray:
    """Irradiance (N, 3) at unit normals: sum over l, m of A_l L_lm Y_lm(n) (R&H 2001)."""
    return sh9_basis(normals) @ (SH_BAND[:, None] * np.asarray(sh, dtype=np.float64))
