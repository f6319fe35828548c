"""Environment maps: index maths, lookups, conversion, prefiltering, SH9, the CLI.

Expected values are hand-computed directions and texels, analytic results (a constant map, a
map of degree <= 2, a linear map under a Phong lobe) and the NumPy reference lookups of
:mod:`texrender.textures.envmaps`, which the numba lookups must match.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from texrender.errors import ImageError, SceneError
from texrender.shading import envmap as em
from texrender.textures import envmaps as E
from texrender_cli.envmap import envmap_group

ASSETS = Path(__file__).resolve().parents[1] / "scenes" / "assets" / "env"
F32 = np.float32


# ---------------------------------------------------------------- helpers

def texel_directions(h, w):
    """Unit directions (h, w, 3) of a lat-long grid's texel centres."""
    u = (np.arange(w) + 0.5) / w
    v = 1.0 - (np.arange(h) + 0.5) / h
    uu, vv = np.meshgrid(u, v)
    return E.latlong_direction(uu, vv)


def smooth_field(d):
    """A smooth RGB function of direction with detail in every axis."""
    base = 1.0 + 0.5 * d[..., 0] + 0.3 * d[..., 1] ** 2 + 0.2 * np.sin(3.0 * d[..., 2])
    return base[..., None] * np.array([1.0, 0.5, 0.25])


def smooth_latlong(h=64):
    return E.LatLongMap(smooth_field(texel_directions(h, 2 * h)))


def lookup(env, dirs, cones, world=True):
    dirs = np.ascontiguousarray(dirs, dtype=F32).reshape(-1, 3)
    cones = np.broadcast_to(np.asarray(cones, dtype=F32), (len(dirs),)).copy()
    out = np.zeros((len(dirs), 3), dtype=F32)
    kernel = em.env_lookup_many if world else em.env_lookup_sphere_many
    kernel(env.data, env.info, dirs, cones, out)
    return out


def lookup_rough(env, dirs, roughness, cones=0.0):
    dirs = np.ascontiguousarray(dirs, dtype=F32).reshape(-1, 3)
    n = len(dirs)
    rough = np.broadcast_to(np.asarray(roughness, dtype=F32), (n,)).copy()
    cones = np.broadcast_to(np.asarray(cones, dtype=F32), (n,)).copy()
    out = np.zeros((n, 3), dtype=F32)
    em.env_lookup_roughness_many(env.data, env.info, dirs, rough, cones, out)
    return out


def ring(lat_deg, lon_rad):
    lat = math.radians(lat_deg)
    lon = np.asarray(lon_rad, dtype=np.float64)
    return np.stack([np.sin(lon) * math.cos(lat), np.full_like(lon, math.sin(lat)),
                     np.cos(lon) * math.cos(lat)], axis=-1)


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def courtyard():
    return em.build_envmap(ASSETS / "courtyard.exr", roughness_levels=(0.2, 0.5, 1.0))


@pytest.fixture(scope="module")
def matcap():
    return em.build_envmap(ASSETS / "metal_carpaint.exr", "sphere", roughness_levels=(0.5,))


# ---------------------------------------------------------------- arctangent approximation

def test_atan2_approx_error_below_1e6_rad_on_dense_grid():
    axis = np.linspace(-1.0, 1.0, 1201)
    special = np.array([0.0, -0.0, 1e-30, -1e-30, 1e-8, -1e-8, 1.0, -1.0])
    y, x = np.meshgrid(np.concatenate([axis, special, 1e6 * axis]),
                       np.concatenate([axis, special, 1e-6 * axis]), indexing="ij")
    y, x = y.ravel().astype(F32), x.ravel().astype(F32)
    out = np.empty_like(y)
    em.atan2_many(y, x, out)
    exact = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    diff = np.abs(out - exact)
    # On the branch cut (y = -0, x < 0) +pi and -pi are the same angle.
    diff = np.minimum(diff, 2.0 * np.pi - diff)
    defined = (x != 0) | (y != 0)  # atan2 of a zero vector (with signed zeros) is a convention
    assert diff[defined].max() < 1e-6
    assert em.atan2_approx(F32(0.0), F32(0.0)) == 0.0
    assert em.atan2_approx(F32(-0.0), F32(-0.0)) == 0.0


def test_atan2_approx_py_func_matches_jitted():
    rng = np.random.default_rng(5)
    for y, x in rng.normal(size=(50, 2)).astype(F32):
        assert em.atan2_approx.py_func(y, x) == pytest.approx(em.atan2_approx(y, x), abs=1e-6)


# ---------------------------------------------------------------- reflection vector

def test_reflect_matches_formula():
    rng = np.random.default_rng(1)
    n = unit(rng.normal(size=(200, 3))).astype(F32)
    v = unit(rng.normal(size=(200, 3))).astype(F32)
    expected = 2.0 * np.sum(n * v, axis=1, keepdims=True) * n - v
    for fn in (em.reflect, em.reflect.py_func):
        got = np.array([fn(*a, *b) for a, b in zip(n, v)])
        np.testing.assert_allclose(got, expected, atol=2e-6)
    # The mirror law: |r| = 1 and the angle to n equals that of v.
    got = np.array([em.reflect(*a, *b) for a, b in zip(n, v)])
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=2e-6)
    np.testing.assert_allclose(np.sum(got * n, axis=1), np.sum(v * n, axis=1), atol=2e-6)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 0.0), (np.nan, 0.0, 1.0), (np.inf, 0.0, 0.0)])
def test_reflect_degenerate_normal_gives_view_vector(normal):
    v = unit([0.3, -0.4, 0.8]).astype(F32)
    r = em.reflect(*np.asarray(normal, dtype=F32), *v)
    np.testing.assert_allclose(r, v, atol=1e-6)


def test_reflect_derivative_matches_finite_difference():
    rng = np.random.default_rng(2)
    for _ in range(20):
        n, v, dn, dv = rng.normal(size=(4, 3))
        n, v = unit(n), unit(v)
        eps = 1e-5
        r0 = np.array(em.reflect.py_func(*(n - eps * dn), *(v - eps * dv)))
        r1 = np.array(em.reflect.py_func(*(n + eps * dn), *(v + eps * dv)))
        got = np.array(em.reflect_derivative.py_func(*n, *v, *dn, *dv))
        np.testing.assert_allclose(got, (r1 - r0) / (2.0 * eps), atol=1e-6)


# ---------------------------------------------------------------- index maths

AXES_LATLONG = [  # direction, (u, v) in OpenEXR's layout
    ((0.0, 0.0, 1.0), (0.5, 0.5)),
    ((1.0, 0.0, 0.0), (0.25, 0.5)),
    ((-1.0, 0.0, 0.0), (0.75, 0.5)),
    ((0.0, 0.0, -1.0), (0.0, 0.5)),
    ((0.0, 1.0, 0.0), (0.5, 1.0)),
    ((0.0, -1.0, 0.0), (0.5, 0.0)),
    ((1.0, 1.0, 0.0), (0.25, 0.75)),
]


@pytest.mark.parametrize("d, uv", AXES_LATLONG)
def test_latlong_uv_axes_and_poles(d, uv):
    for u, v in (E.latlong_uv([d]), em.latlong_uv(*np.asarray(d, dtype=F32)),
                 em.latlong_uv.py_func(*np.asarray(d, dtype=F32))):
        u = float(np.squeeze(u))
        if uv[0] == 0.0:
            u = u % 1.0  # lon = +-pi: the left and right edges are one meridian
        assert u == pytest.approx(uv[0], abs=1e-6)
        assert float(np.squeeze(v)) == pytest.approx(uv[1], abs=1e-6)


def test_latlong_direction_is_openexr_formula():
    rng = np.random.default_rng(3)
    u, v = rng.random((2, 100))
    lon, lat = np.pi * (1.0 - 2.0 * u), np.pi * (v - 0.5)
    expected = np.stack([np.sin(lon) * np.cos(lat), np.sin(lat), np.cos(lon) * np.cos(lat)], 1)
    np.testing.assert_allclose(E.latlong_direction(u, v), expected, atol=1e-12)
    uu, vv = E.latlong_uv(expected)
    np.testing.assert_allclose(uu, u, atol=1e-12)
    np.testing.assert_allclose(vv, v, atol=1e-12)


# OpenGL 4.6 table 8.19: major axis -> face, sc, tc, ma.
GL_TABLE = [
    (0, lambda x, y, z: (-z, -y, x)),
    (1, lambda x, y, z: (z, -y, x)),
    (2, lambda x, y, z: (x, z, y)),
    (3, lambda x, y, z: (x, -z, y)),
    (4, lambda x, y, z: (x, -y, z)),
    (5, lambda x, y, z: (-x, -y, z)),
]
MAJOR = [(1, 0.3, -0.2), (-1, 0.3, -0.2), (0.3, 1, -0.2), (0.3, -1, -0.2), (0.3, -0.2, 1),
         (0.3, -0.2, -1)]


@pytest.mark.parametrize("face, table", GL_TABLE)
def test_cube_face_st_matches_opengl_table(face, table):
    d = np.array(MAJOR[face]) * 2.0
    sc, tc, ma = table(*d)
    f, s, t = E.cube_face_st([d])
    assert int(f[0]) == face
    assert s[0] == pytest.approx(0.5 * (sc / abs(ma) + 1.0))
    assert t[0] == pytest.approx(0.5 * (tc / abs(ma) + 1.0))
    np.testing.assert_allclose(E.cube_direction(f, s, t)[0], unit(d), atol=1e-12)


@pytest.mark.parametrize("face, axis", list(enumerate([(1, 0, 0), (-1, 0, 0), (0, 1, 0),
                                                      (0, -1, 0), (0, 0, 1), (0, 0, -1)])))
def test_cube_axes_hit_face_centres(face, axis):
    f, s, t = E.cube_face_st([axis])
    assert (int(f[0]), s[0], t[0]) == (face, 0.5, 0.5)
    # A map whose faces are constant per face reads that face's value at its axis.
    faces = np.arange(6, dtype=F32)[:, None, None, None] * np.ones((6, 4, 4, 3), F32)
    assert E.CubeMap(faces).lookup([axis])[0, 0] == face


def test_cube_face_texel_orientation():
    # Face +X, texel (i=0, j=0) (top-left as stored): s, t = 1/2N; sc = -rz, tc = -ry => the
    # direction points to +y (up) and +z.
    n = 4
    d = E.cube_direction([0], [0.5 / n], [0.5 / n])[0]
    assert d[0] > 0 and d[1] > 0 and d[2] > 0
    faces = np.zeros((6, n, n, 3), F32)
    faces[0, 0, 0] = 7.0
    assert E.CubeMap(faces).lookup([d])[0, 0] == pytest.approx(7.0)


@pytest.mark.parametrize("d, st", [((0.0, 0.0, 1.0), (0.5, 0.5)),
                                   ((1.0, 0.0, 0.0), (0.5 + 0.5 / math.sqrt(2.0), 0.5)),
                                   ((0.0, 1.0, 0.0), (0.5, 0.5 + 0.5 / math.sqrt(2.0))),
                                   ((0.0, -1.0, 0.0), (0.5, 0.5 - 0.5 / math.sqrt(2.0))),
                                   ((0.0, 0.0, -1.0), (1.0, 0.5))])
def test_sphere_map_st_hand_computed(d, st):
    for s, t in (em.sphere_map_st(*np.asarray(d, dtype=F32)), E.sphere_st([d])):
        assert float(np.squeeze(s)) == pytest.approx(st[0], abs=1e-6)
        assert float(np.squeeze(t)) == pytest.approx(st[1], abs=1e-6)


def test_sphere_map_st_formula_and_inverse():
    rng = np.random.default_rng(4)
    r = unit(rng.normal(size=(300, 3)))
    p = np.sqrt(r[:, 0] ** 2 + r[:, 1] ** 2 + (r[:, 2] + 1.0) ** 2)
    s, t = E.sphere_st(r)
    np.testing.assert_allclose(s, r[:, 0] / (2 * p) + 0.5)
    np.testing.assert_allclose(t, r[:, 1] / (2 * p) + 0.5)
    got = np.array([em.sphere_map_st(*x) for x in r.astype(F32)])
    np.testing.assert_allclose(got, np.stack([s, t], 1), atol=1e-6)
    np.testing.assert_allclose(E.sphere_direction(s, t), r, atol=1e-9)


# ---------------------------------------------------------------- lookups hit the right texels

def test_latlong_lookup_texel_centres_axes_and_poles():
    h, w = 4, 8
    pixels = (np.arange(h * w, dtype=F32).reshape(h, w, 1) * np.ones(3, F32))
    env = em.build_envmap(E.LatLongMap(pixels), roughness_levels=())
    centres = texel_directions(h, w).reshape(-1, 3)
    got = lookup(env, centres, 0.0)[:, 0]
    np.testing.assert_allclose(got, np.arange(h * w), atol=2e-3)
    # +z: u = 1/2, v = 1/2 sits between columns 3, 4 and rows 1, 2.
    # +x: u = 1/4 is column 1's right edge: between columns 1 and 2.
    # The poles read the mean of the polar row: 3.5 north, 27.5 south.
    got = lookup(env, [(0, 0, 1), (1, 0, 0), (0, 1, 0), (0, -1, 0)], 0.0)[:, 0]
    np.testing.assert_allclose(got, [(11 + 12 + 19 + 20) / 4, (9 + 10 + 17 + 18) / 4, 3.5, 27.5],
                               atol=2e-3)


def test_numba_lookup_matches_numpy_reference():
    rng = np.random.default_rng(6)
    ll = smooth_latlong(64)
    env = em.build_envmap(ll, roughness_levels=())
    dirs = rng.normal(size=(5000, 3))
    cones = np.concatenate([np.zeros(1000), rng.random(4000) ** 2 * 2.0])
    # The renderer reads half the cone (its bilinear tent then spans the cone): em._FOOTPRINT.
    np.testing.assert_allclose(lookup(env, dirs, cones), ll.lookup(dirs, cones * 0.5),
                               rtol=2e-6)


def test_numba_rotated_lookup_matches_numpy_reference():
    rng = np.random.default_rng(7)
    ll = smooth_latlong(32)
    env = em.build_envmap(ll, rotate=90.0, roughness_levels=())
    dirs = unit(rng.normal(size=(500, 3)))
    # What the map shows at d appears at Ry(90) d; Ry(90) turns +z into +x.
    map_dirs = dirs @ E.rotation_y(90.0)
    np.testing.assert_allclose(lookup(env, dirs, 0.0), ll.lookup(map_dirs, 0.0), rtol=2e-6)
    np.testing.assert_allclose(lookup(env, [(1, 0, 0)], 0.0), ll.lookup([(0, 0, 1)]), rtol=2e-6)


def test_sphere_lookup_matches_numpy_reference_in_eye_space():
    rng = np.random.default_rng(8)
    sphere = E.convert(smooth_latlong(32), "sphere", 64)
    env = em.build_envmap(sphere, "sphere", roughness_levels=())
    dirs = rng.normal(size=(3000, 3))
    cones = rng.random(3000) ** 2
    np.testing.assert_allclose(lookup(env, dirs, cones, world=False),
                               sphere.lookup(dirs, cones * 0.5), rtol=1e-5, atol=1e-6)


def test_sphere_lookup_follows_camera():
    sphere = E.convert(smooth_latlong(32), "sphere", 64)
    env = em.build_envmap(sphere, "sphere", roughness_levels=())
    camera_from_world = np.eye(4)
    camera_from_world[:3, :3] = E.rotation_y(30.0)
    moved = env.with_view(camera_from_world)
    rng = np.random.default_rng(9)
    world = unit(rng.normal(size=(200, 3)))
    eye = world @ camera_from_world[:3, :3].T
    np.testing.assert_allclose(lookup(moved, world, 0.01), lookup(env, eye, 0.01, world=False),
                               atol=1e-5)


# ---------------------------------------------------------------- constants and degenerate input

@pytest.mark.parametrize("mapping", ["latlong", "cube", "sphere"])
def test_constant_environment_is_exact_for_any_direction_footprint_roughness(mapping):
    c = np.array([0.7, 1.25, 3.0], dtype=F32)
    source = {"latlong": E.LatLongMap(np.broadcast_to(c, (32, 64, 3))),
              "cube": E.CubeMap(np.broadcast_to(c, (6, 16, 16, 3))),
              "sphere": E.SphereMap(np.broadcast_to(c, (64, 64, 3)))}[mapping]
    env = em.build_envmap(source, mapping, roughness_levels=(0.2, 0.6, 1.0))
    rng = np.random.default_rng(10)
    dirs = np.concatenate([rng.normal(size=(2000, 3)), [(0, 0, -1), (0, 1, 0), (0, -1, 0)]])
    cones = np.concatenate([rng.random(2000) * 4.0, [0.0, 1e9, np.nan]])
    assert np.array_equal(lookup(env, dirs, cones), np.broadcast_to(c, (len(dirs), 3)))
    for roughness in (0.0, 0.1, 0.2, 0.33, 0.6, 0.99, 1.0, 5.0, np.nan):
        got = lookup_rough(env, dirs, roughness, cones)
        assert np.array_equal(got, np.broadcast_to(c, got.shape)), roughness


def test_degenerate_directions_give_the_mean(courtyard):
    got = lookup(courtyard, [(0, 0, 0), (np.nan, 0, 1), (np.inf, 1, 0)], [0.0, 0.1, np.nan])
    mean = courtyard.data[em.ED_MEAN:em.ED_MEAN + 3]
    np.testing.assert_array_equal(got, np.broadcast_to(mean, got.shape))
    got = lookup_rough(courtyard, [(0, 0, 0)], 0.5)
    np.testing.assert_array_equal(got[0], mean)


def row_solid_angles(h):
    """Solid angle of one texel in each row of an h-row lat-long map (times its width)."""
    edges = np.sin(np.pi * (0.5 - np.arange(h + 1) / h))
    return edges[:-1] - edges[1:]


def solid_angle_mean(pixels):
    weights = row_solid_angles(pixels.shape[0])[:, None, None]
    return (pixels * weights).sum((0, 1)) / (weights.sum() * pixels.shape[1])


def test_mean_is_the_solid_angle_average():
    ll = smooth_latlong(64)
    env = em.build_envmap(ll, roughness_levels=())
    np.testing.assert_allclose(env.data[em.ED_MEAN:em.ED_MEAN + 3], solid_angle_mean(ll.pixels),
                               rtol=1e-6)


# ---------------------------------------------------------------- seams, poles, singularity

def _steps(values):
    return np.abs(np.diff(values, axis=0)).max(axis=1)


@pytest.mark.parametrize("cone", [0.0, 0.004, 0.05])
def test_latlong_wrap_column_reads_like_any_column(cone):
    # The courtyard rolled by half its width and turned back by 180 degrees is the same
    # environment, with the wrap moved to the other side: lookups straddling lon = +-pi in
    # one straddle the image centre in the other, and must agree.
    pixels = E.read_env_image(ASSETS / "courtyard.exr")
    plain = em.build_envmap(E.LatLongMap(pixels), roughness_levels=())
    rolled = em.build_envmap(E.LatLongMap(np.roll(pixels, pixels.shape[1] // 2, axis=1)),
                             rotate=180.0, roughness_levels=())
    step = 1e-3  # radians: a quarter texel at the equator
    for lat in (-60.0, -20.0, 0.0, 35.0, 70.0):
        dirs = ring(lat, np.pi + step * (np.arange(-100, 101) + 0.5))
        a = lookup(plain, dirs, cone)
        b = lookup(rolled, dirs, cone)
        steps = _steps(a)
        assert np.abs(a - b).max() <= 1e-3 * steps.max() + 1e-6


@pytest.mark.parametrize("cone", [0.0, 0.02])
def test_latlong_no_seam_on_smooth_map(cone):
    env = em.build_envmap(smooth_latlong(64), roughness_levels=())
    step = 2e-3
    for lat in (-50.0, 0.0, 40.0):
        values = lookup(env, ring(lat, np.pi + step * (np.arange(-100, 101) + 0.5)), cone)
        steps = _steps(values)
        seam = steps[100]  # between pi - step/2 and pi + step/2 (= -pi + step/2)
        neighbours = np.concatenate([steps[90:100], steps[101:111]])
        assert seam <= 1.5 * neighbours.max()


def test_latlong_poles_continuous_and_finite(courtyard):
    lon = np.linspace(-np.pi, np.pi, 64, endpoint=False)
    for pole_dir, lat in (((0, 1, 0), 90.0), ((0, -1, 0), -90.0)):
        pole = lookup(courtyard, [pole_dir], 0.0)[0]
        sign = 1.0 if lat > 0 else -1.0
        # Within half a texel (0.18 degrees) of the pole a lookup blends linearly to the pole
        # value, the same for every longitude: the distance to it shrinks with the angle.
        spreads = []
        for eps_deg in (0.1, 0.01, 0.001):
            values = lookup(courtyard, ring(lat - sign * eps_deg, lon), 0.0)
            assert np.isfinite(values).all()
            spreads.append(np.abs(values - pole).max())
        assert spreads[1] <= 0.15 * spreads[0] and spreads[2] <= 0.15 * spreads[1]
        # A huge footprint near the pole reads the coarsest level: finite, no blow-up.
        assert np.isfinite(lookup(courtyard, ring(lat - sign * 0.01, lon), 3.0)).all()


def test_cube_lookup_seamless_across_edges():
    n = 32
    cube = E.convert(smooth_latlong(64), "cube", n)
    runtime = em.build_envmap(cube, "cube", roughness_levels=())
    step = 0.25 * (math.pi / 2) / n
    for a, b in [((0, 0, 1), (1, 0, 0)), ((0, 0, 1), (0, 1, 0)), ((1, 0, 0), (0, -1, 0)),
                 ((0, 0, -1), (-1, 0, 0)), ((1, 0, 0), (0, 0, -1))]:
        a, b = np.array(a, float), np.array(b, float)
        edge = unit(a + b)  # on the edge between the two faces
        side = unit(np.cross(a, b))  # along the edge
        offsets = step * (np.arange(-40, 41) + 0.5)
        for t in (-0.3, 0.0, 0.5):  # positions along the edge
            base = unit(edge + t * side)
            tangent = unit(np.cross(side, base))
            dirs = np.cos(offsets)[:, None] * base + np.sin(offsets)[:, None] * tangent
            faces = E.cube_face_st(dirs)[0]
            assert len(set(faces.tolist())) == 2  # the ray of directions crosses the edge
            cross = np.nonzero(np.diff(faces))[0][0]
            # The cube itself, and the lat-long a cube source becomes at load.
            for values in (cube.lookup(dirs, 0.0), lookup(runtime, dirs, 0.0)):
                steps = _steps(values)
                assert steps[cross] <= 1.5 * np.delete(steps, cross).max()


def test_sphere_singularity_finite_and_continuous(matcap):
    rim = matcap.data[em.ED_RIM:em.ED_RIM + 3]
    exact = lookup(matcap, [(0, 0, -1)], 0.0, world=False)
    np.testing.assert_array_equal(exact[0], rim)
    np.testing.assert_array_equal(lookup(matcap, [(0, 0, -1)], 0.5, world=False)[0], rim)
    azimuth = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    previous = np.inf
    for eps in (0.2, 0.05, 0.01, 1e-3, 1e-5):
        dirs = np.stack([eps * np.cos(azimuth), eps * np.sin(azimuth),
                         -np.sqrt(1 - eps * eps) * np.ones_like(azimuth)], 1)
        for cone in (0.0, 0.05):
            values = lookup(matcap, dirs, cone, world=False)
            assert np.isfinite(values).all()
        spread = np.abs(lookup(matcap, dirs, 0.0, world=False) - rim).max()
        assert spread <= previous
        previous = spread
    assert previous < 1e-6


# ---------------------------------------------------------------- MIP filtering

def test_cone_footprint_picks_levels_and_blurs(courtyard):
    rng = np.random.default_rng(11)
    dirs = unit(rng.normal(size=(2000, 3)))
    sharp = lookup(courtyard, dirs, 0.0)
    wide = lookup(courtyard, dirs, 0.5)
    widest = lookup(courtyard, dirs, 100.0)
    assert np.std(wide) < np.std(sharp)
    # The coarsest level is the two hemispheres' means; all that is left is its variation.
    assert np.std(widest) < 0.5 * np.std(wide)
    # Trilinear: continuous in the cone width across a level boundary (f = 2 texels).
    h0 = courtyard.info[1, em.EL_HEIGHT]
    at = 2.0 * math.pi / h0
    below = lookup(courtyard, dirs[:200], at * (1 - 1e-5))
    above = lookup(courtyard, dirs[:200], at * (1 + 1e-5))
    np.testing.assert_allclose(below, above, rtol=1e-3, atol=1e-5)


def test_latlong_levels_keep_the_solid_angle_mean():
    ll = smooth_latlong(32)
    means = [solid_angle_mean(level.astype(np.float64)) for level in ll.levels]
    np.testing.assert_allclose(means, np.broadcast_to(means[0], (len(means), 3)), rtol=1e-6)
    assert [lv.shape[:2] for lv in ll.levels] == [(32, 64), (16, 32), (8, 16), (4, 8), (2, 4),
                                                  (1, 2)]


# ---------------------------------------------------------------- roughness

@pytest.mark.parametrize("roughness", [0.1, 0.3, 0.55, 0.85, 1.0])
def test_prefilter_of_linear_map_is_analytic(roughness):
    # A normalised Phong lobe of exponent n has mean cosine (n + 1) / (n + 2), so it maps
    # f(w) = 2 + a.w to 2 + (n + 1) / (n + 2) a.w0.
    a = unit([0.3, 0.8, -0.5])
    ll = E.LatLongMap((2.0 + texel_directions(256, 512) @ a)[..., None] * np.ones(3))
    n = E.phong_exponent(roughness)
    out = E.prefilter_latlong(ll, roughness)
    d = texel_directions(*out.shape[:2])
    expected = 2.0 + (n + 1.0) / (n + 2.0) * (d @ a)
    tolerance = 1e-2 if n < 1.0 else 1e-3  # n < 1: a kink/step at the horizon, on a grid
    np.testing.assert_allclose(out[..., 0], expected, atol=tolerance)


def test_phong_exponent_and_lobe_width():
    assert E.phong_exponent(1.0) == 0.0
    assert E.phong_exponent(0.0) == math.inf
    assert E.phong_exponent(0.5) == pytest.approx((2.0 / 0.0625 - 2.0) / 4.0)
    assert E.lobe_width(100.0) == pytest.approx(0.1)


def test_roughness_lookup_interpolates_between_levels(courtyard):
    rng = np.random.default_rng(12)
    dirs = unit(rng.normal(size=(300, 3)))
    mirror = lookup(courtyard, dirs, 0.01)
    # Roughness 0 is the mirror lookup (up to rounding, which the map's sharp edges amplify).
    np.testing.assert_allclose(lookup_rough(courtyard, dirs, 0.0, 0.01), mirror, rtol=1e-4)
    smooth = em.build_envmap(smooth_latlong(32), roughness_levels=(0.5,))
    np.testing.assert_allclose(lookup_rough(smooth, dirs, 0.0, 0.01), lookup(smooth, dirs, 0.01),
                               rtol=1e-6)
    levels = [lookup_rough(courtyard, dirs, r) for r in (0.2, 0.5, 1.0)]
    np.testing.assert_allclose(lookup_rough(courtyard, dirs, 0.35), 0.5 * (levels[0] + levels[1]),
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(lookup_rough(courtyard, dirs, 0.1, 0.01),
                               0.5 * (mirror + levels[0]), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(lookup_rough(courtyard, dirs, 7.0), levels[2])
    # Level 0.5 is the lat-long prefiltered map, read bilinearly.
    ll = E.load_environment(ASSETS / "courtyard.exr", "latlong")
    ref = E.LatLongMap(E.prefilter_latlong(ll, 0.5)).sample_level(0, *E.latlong_uv(dirs))
    np.testing.assert_allclose(levels[1], ref, rtol=1e-4, atol=1e-5)


def test_roughness_lookup_of_sphere_map(matcap):
    rng = np.random.default_rng(13)
    dirs = unit(rng.normal(size=(200, 3)))
    assert np.isfinite(lookup_rough(matcap, dirs, 0.3)).all()
    np.testing.assert_allclose(lookup_rough(matcap, dirs, 0.0, 0.02), lookup(matcap, dirs, 0.02),
                               rtol=1e-4)


# ---------------------------------------------------------------- spherical harmonics

def test_sh_irradiance_of_constant_map_is_pi_times_constant():
    c = np.array([0.5, 1.0, 2.0], dtype=F32)
    env = em.build_envmap(E.LatLongMap(np.broadcast_to(c, (16, 32, 3))), intensity=2.0,
                          roughness_levels=())
    for n in unit(np.random.default_rng(14).normal(size=(20, 3))).astype(F32):
        np.testing.assert_allclose(em.sh_irradiance(env.sh, *n), 2.0 * math.pi * c, rtol=1e-6)
        np.testing.assert_allclose(em.sh_irradiance.py_func(env.sh, *n), 2.0 * math.pi * c,
                                   rtol=1e-6)
    # Lambert (albedo / pi) under it returns albedo * constant.
    albedo = 0.6
    np.testing.assert_allclose(albedo / math.pi * np.array(em.sh_irradiance(env.sh, 0, 1, 0)),
                               albedo * 2.0 * c, rtol=1e-6)


def test_sh_irradiance_exact_for_quadratic_map():
    # f = 1 + 0.5 y + 0.25 xz holds bands 0..2 only, so E(n) = pi 1 + (2 pi / 3) 0.5 n_y
    # + (pi / 4) 0.25 n_x n_z exactly (Ramamoorthi & Hanrahan: A0, A1, A2 = pi, 2pi/3, pi/4).
    d = texel_directions(128, 256)
    f = 1.0 + 0.5 * d[..., 1] + 0.25 * d[..., 0] * d[..., 2]
    env = em.build_envmap(E.LatLongMap(f[..., None] * np.ones(3)), roughness_levels=())
    normals = unit(np.random.default_rng(15).normal(size=(50, 3)))
    expected = (math.pi + 2.0 * math.pi / 3.0 * 0.5 * normals[:, 1]
                + math.pi / 4.0 * 0.25 * normals[:, 0] * normals[:, 2])
    got = np.array([em.sh_irradiance(env.sh, *n) for n in normals.astype(F32)])
    np.testing.assert_allclose(got[:, 0], expected, atol=1e-3)
    np.testing.assert_allclose(E.sh9_irradiance(env.sh, normals)[:, 0], expected, atol=1e-3)


def test_sh_follows_rotation():
    ll = smooth_latlong(64)
    env = em.build_envmap(ll, rotate=90.0, roughness_levels=())
    turned = E.convert(ll, "latlong", 64, rotate=90.0)
    np.testing.assert_allclose(env.sh, E.sh9_project(turned), atol=2e-3)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 0.0), (np.nan, 1.0, 0.0)])
def test_sh_irradiance_degenerate_normal_is_finite(normal):
    sh = E.sh9_project(smooth_latlong(16)).astype(F32)
    got = em.sh_irradiance(sh, *np.asarray(normal, dtype=F32))
    assert np.isfinite(got).all()
    assert got[0] == pytest.approx(math.pi * E.SH_Y00 * sh[0, 0], rel=1e-6)


# ---------------------------------------------------------------- conversion

def test_latlong_cube_latlong_round_trip_within_tolerance():
    ll = smooth_latlong(64)
    cube = E.convert(ll, "cube")
    assert cube.size == 32
    back = E.convert(cube, "latlong", 64)
    # Stated in docs/environment-maps.md: max error 0.2 % of the map's range at 128x64 (32^2
    # faces), falling as 1/N^2.
    assert np.abs(back.pixels - ll.pixels).max() <= 2e-3 * np.ptp(ll.pixels)


def test_conversions_agree_with_the_field():
    field = smooth_field
    ll = smooth_latlong(64)
    cube = E.convert(ll, "cube", 32)
    d = E.cube_direction(np.repeat(np.arange(6), 32 * 32),
                         np.tile((np.arange(32) + 0.5) / 32, 6 * 32),
                         np.tile(np.repeat((np.arange(32) + 0.5) / 32, 32), 6))
    np.testing.assert_allclose(cube.faces.reshape(-1, 3), field(d), atol=1e-2)
    sphere = E.convert(ll, "sphere", 128)
    j, i = np.mgrid[0:128, 0:128]
    s, t = (i + 0.5) / 128, 1.0 - (j + 0.5) / 128
    inner = np.hypot(2 * s - 1, 2 * t - 1) < 0.9  # away from the rim's squeeze
    np.testing.assert_allclose(sphere.pixels[inner], field(E.sphere_direction(s, t))[inner],
                               atol=1e-2)
    assert np.all(sphere.pixels[np.hypot(2 * s - 1, 2 * t - 1) > 1.01] == 0.0)


@pytest.mark.parametrize("layout, blocks", [
    ("hcross", {4: (1, 1), 0: (2, 1), 1: (0, 1), 2: (1, 0), 3: (1, 2), 5: (3, 1)}),
    ("vcross", {4: (1, 1), 0: (2, 1), 1: (0, 1), 2: (1, 0), 3: (1, 2), 5: (1, 3)}),
    ("vstrip", {f: (0, f) for f in range(6)}),
    ("hstrip", {f: (f, 0) for f in range(6)}),
])
def test_cube_layouts_detected_and_round_trip(layout, blocks):
    n = 4
    faces = np.random.default_rng(16).random((6, n, n, 3)).astype(F32)
    image = E.cube_to_image(E.CubeMap(faces), layout)
    assert E.detect_cube_layout(image.shape[1], image.shape[0]) == layout
    for face, (c, r) in blocks.items():
        block = image[r * n:(r + 1) * n, c * n:(c + 1) * n]
        # vcross stores -Z turned 180 degrees, so that it meets -Y along its edge.
        expected = np.rot90(faces[face], 2) if (layout, face) == ("vcross", 5) else faces[face]
        np.testing.assert_array_equal(block, expected)
    np.testing.assert_array_equal(E.cube_from_image(image).faces, faces)


def test_cube_cross_edges_meet():
    # A cross unfolds the cube: texels side by side across a block edge are directions one
    # texel apart across the shared cube edge, as close as neighbours inside a face.
    n = 8
    cube = E.convert(smooth_latlong(32), "cube", n)
    hcross = E.cube_to_image(cube, "hcross")
    vcross = E.cube_to_image(cube, "vcross")
    interior = max(np.abs(np.diff(cube.faces, axis=1)).max(),
                   np.abs(np.diff(cube.faces, axis=2)).max())
    pairs = [
        (hcross[n:2 * n, n - 1], hcross[n:2 * n, n]),              # -X | +Z
        (hcross[n:2 * n, 2 * n - 1], hcross[n:2 * n, 2 * n]),      # +Z | +X
        (hcross[n:2 * n, 3 * n - 1], hcross[n:2 * n, 3 * n]),      # +X | -Z
        (hcross[n:2 * n, 4 * n - 1], hcross[n:2 * n, 0]),          # -Z | -X (wrapping around)
        (hcross[n - 1, n:2 * n], hcross[n, n:2 * n]),              # +Y over +Z
        (hcross[2 * n - 1, n:2 * n], hcross[2 * n, n:2 * n]),      # +Z over -Y
        (vcross[3 * n - 1, n:2 * n], vcross[3 * n, n:2 * n]),      # -Y over -Z (turned)
    ]
    for a, b in pairs:
        assert np.abs(a - b).max() <= 1.5 * interior


def test_detect_cube_layout_rejects_other_shapes():
    with pytest.raises(ValueError, match="4Nx3N"):
        E.detect_cube_layout(100, 70)


# ---------------------------------------------------------------- box projection

def test_box_project_hand_computed():
    lo = np.array([-1, -1, -1], F32)
    hi = np.array([1, 1, 1], F32)
    c = np.zeros(3, F32)
    # From the centre nothing changes.
    r = unit([0.3, 0.4, -0.5]).astype(F32)
    got = em.box_project(F32(0), F32(0), F32(0), *r, lo, hi, c)
    np.testing.assert_allclose(got[:3], r, atol=1e-6)
    assert got[3] == pytest.approx(1.0, rel=1e-6)
    # From (0.5, 0, 0) looking +x the wall is at x = 1: 0.5 away, 1 from the centre.
    got = em.box_project(F32(0.5), F32(0), F32(0), F32(1), F32(0), F32(0), lo, hi, c)
    np.testing.assert_allclose(got, (1, 0, 0, 0.5), atol=1e-6)
    # Looking +z it hits (0.5, 0, 1): seen from the centre along (0.5, 0, 1).
    got = em.box_project(F32(0.5), F32(0), F32(0), F32(0), F32(0), F32(1), lo, hi, c)
    np.testing.assert_allclose(got[:3], unit([0.5, 0, 1]), atol=1e-6)
    assert got[3] == pytest.approx(1.0 / math.sqrt(1.25), rel=1e-6)
    # Outside the box and looking away: the ray misses, r is kept.
    got = em.box_project(F32(3), F32(0), F32(0), F32(1), F32(0), F32(0), lo, hi, c)
    np.testing.assert_allclose(got, (1, 0, 0, 1), atol=1e-6)
    assert em.box_project.py_func(0.5, 0.0, 0.0, 0.0, 0.0, 1.0, lo, hi, c)[3] == \
        pytest.approx(1.0 / math.sqrt(1.25), rel=1e-6)


# ---------------------------------------------------------------- loading and the builder

def test_read_env_image_matcap_layers():
    path = ASSETS / "metal_carpaint.exr"
    combined = E.read_env_image(path)
    diffuse = E.read_env_image(path, "diffuse")
    specular = E.read_env_image(path, "specular")
    np.testing.assert_allclose(combined, diffuse + specular, atol=1e-6)
    with pytest.raises(ImageError, match="diffuse, specular"):
        E.read_env_image(path, "emission")


def test_build_envmap_rejects_bad_input(tmp_path):
    where = {"file": "scene.toml", "key": "environment"}
    with pytest.raises(SceneError, match="environment.mapping: .*latlong, cube, sphere"):
        em.build_envmap(ASSETS / "courtyard.exr", "mercator", **where)
    with pytest.raises(SceneError, match="roughness_levels: roughness levels must increase"):
        em.build_envmap(ASSETS / "courtyard.exr", roughness_levels=(0.5, 0.2), **where)
    with pytest.raises(SceneError, match="rotate: rotate does not apply to a sphere map"):
        em.build_envmap(ASSETS / "metal_carpaint.exr", "sphere", rotate=10.0, **where)
    with pytest.raises(ImageError, match="scene.toml: environment.file: cannot read"):
        em.build_envmap(tmp_path / "missing.exr", **where)
    with pytest.raises(ImageError, match="cube layout of a 1024x512 image"):
        em.build_envmap(ASSETS / "courtyard.exr", "cube")


def test_build_envmap_caches_prefiltering_and_applies_intensity():
    em._CACHE.clear()
    a = em.build_envmap(ASSETS / "studio.exr", roughness_levels=(0.5,))
    assert len(em._CACHE) == 1
    b = em.build_envmap(ASSETS / "studio.exr", intensity=3.0, roughness_levels=(0.5,))
    assert len(em._CACHE) == 1
    body = slice(em.HEADER_SIZE, None)
    np.testing.assert_allclose(b.data[body], 3.0 * a.data[body], rtol=1e-6)
    np.testing.assert_allclose(b.sh, 3.0 * a.sh, rtol=1e-5)


def test_load_six_face_files(tmp_path):
    cube = E.convert(smooth_latlong(16), "cube", 8)
    written = E.save_environment(cube, tmp_path / "sky_{face}.exr")
    assert [p.name for p in written] == [f"sky_{f}.exr" for f in E.FACE_NAMES]
    again = E.load_environment(str(tmp_path / "sky_{face}.exr"), "cube")
    np.testing.assert_allclose(again.faces, cube.faces, rtol=1e-6)
    assert E.guess_mapping(str(tmp_path / "sky_{face}.exr")) == "cube"


# ---------------------------------------------------------------- the CLI

def test_envmap_cli_convert_round_trip(tmp_path):
    src = tmp_path / "smooth.exr"
    ll = smooth_latlong(64)
    E.save_environment(ll, src)
    runner = CliRunner()
    result = runner.invoke(envmap_group, ["convert", str(src), "-o", str(tmp_path / "c.exr"),
                                          "--to", "cube"])
    assert result.exit_code == 0, result.output
    cube_image = E.read_env_image(tmp_path / "c.exr")
    assert cube_image.shape == (3 * 32, 4 * 32, 3)
    result = runner.invoke(envmap_group, ["convert", str(tmp_path / "c.exr"), "-o",
                                          str(tmp_path / "back.exr"), "--to", "latlong",
                                          "--size", "64"])
    assert result.exit_code == 0, result.output
    back = E.read_env_image(tmp_path / "back.exr")
    assert np.abs(back - ll.pixels).max() <= 2e-3 * np.ptp(ll.pixels)
    result = runner.invoke(envmap_group, ["convert", str(src), "-o", str(tmp_path / "s.png"),
                                          "--to", "sphere", "--size", "32"])
    assert result.exit_code == 0, result.output
    assert E.read_env_image(tmp_path / "s.png").shape == (32, 32, 3)


def test_envmap_cli_errors(tmp_path):
    runner = CliRunner()
    result = runner.invoke(envmap_group, ["convert", str(tmp_path / "none.exr"), "-o",
                                          str(tmp_path / "x.exr"), "--to", "cube"])
    assert result.exit_code == 2
    assert "cannot read image" in result.output
    result = runner.invoke(envmap_group, ["convert", str(ASSETS / "studio.exr"), "-o",
                                          str(tmp_path / "x.exr"), "--to", "cylinder"])
    assert result.exit_code == 2


def test_envmap_cli_does_not_import_numba():
    code = ("import sys, texrender_cli.envmap; "
            "from texrender.textures import envmaps as E; import numpy as np; "
            "E.convert(E.LatLongMap(np.ones((8, 16, 3))), 'cube', 4); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------- deferred (batched) lookups

@pytest.mark.parametrize("env_name", ["courtyard", "matcap"])
def test_batched_lookups_equal_env_lookup(env_name, request):
    """env_lookup_batch (the shading kernel's deferred lookups) gives env_lookup's colours
    (see assert_batch_equal), in lat-long levels and a sphere map's: random directions and cones from
    sub-texel to whole-map, both poles, the longitude seam, the sphere map's singular
    direction, and zero / non-finite directions (the mean)."""
    courtyard = request.getfixturevalue(env_name)
    rng = np.random.default_rng(11)
    n = 5000
    dirs = rng.normal(size=(n, 3))
    dirs[:4] = [[0, 1, 0], [0, -1, 0], [0, 0, -1], [1e-3, 0.2, -1.0]]  # poles, seam
    dirs[7:9] = [[1e-4, 0, -1], [0, 1e-3, -1]]  # beside the sphere map's singular -z
    dirs[4] = 0.0
    dirs[5] = [np.inf, 0.0, 1.0]
    dirs[6] = [np.nan, 0.0, 1.0]
    cones = (10.0 ** rng.uniform(-4.0, 0.5, n)).astype(F32)
    ref = lookup(courtyard, dirs, cones)
    rec = np.zeros((em.BATCH_REC, n), F32)
    rec[em.BR_X:em.BR_Z + 1] = dirs.T
    rec[em.BR_CONE] = cones
    chunk = 777  # several chunks, the last one partial
    chunks = -(-n // chunk)
    out = np.full((n, 3), np.nan, dtype=F32)
    em.env_lookup_batch_many(courtyard.data, courtyard.info, NO_BOX, rec, False,
                             np.zeros((6, 3)), np.zeros((chunks, em.BATCH_WORK, chunk), F32),
                             out, chunk)
    assert_batch_equal(out, ref, env_name)
    assert np.isfinite(out).all()
    mean = courtyard.data[em.ED_MEAN:em.ED_MEAN + 3]
    assert np.array_equal(out[4], mean) and np.array_equal(out[6], mean)


NO_BOX = np.zeros(0, F32)  # env_lookup_batch's box argument for a map at infinity


def assert_batch_equal(out, ref, env_name):
    """Lat-long batches equal env_lookup bit for bit. A sphere map's vectorised coordinate
    loop computes 1/sqrt with vrsqrtps and a Newton step (LLVM under our fastmath flags) where
    scalar env_lookup divides a square root, so s and t differ by an ulp at most: 3.8e-6 at
    most in the colour of the metal_carpaint map (measured), bounded here with margin."""
    if env_name == "courtyard":
        assert np.array_equal(out, ref)
    else:
        np.testing.assert_allclose(out, ref, rtol=2e-5, atol=2e-6)
        assert np.mean(out == ref) > 0.5


# A perspective camera's ray table (texrender.camera: rows 3, 4, 5 are the direction at
# pixel (0, 0) and its change per pixel right and down): 640x360, 50 degrees wide, looking
# along -z and a little down.
RAYS = np.zeros((6, 3))
RAYS[3] = [-0.466, 0.262 - 0.1, -1.0]
RAYS[4] = [0.932 / 640, 0.0, 0.0]
RAYS[5] = [0.0, -0.524 / 360, 0.0]


def _mirror_records(rng, n):
    """Mirror records: unit normals facing the camera, changes of a pixel's size, image
    positions inside the 640x360 frame of RAYS."""
    sx = rng.uniform(0, 640, n)
    sy = rng.uniform(0, 360, n)
    d = RAYS[3] + sx[:, None] * RAYS[4] + sy[:, None] * RAYS[5]
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm *= -np.sign(np.sum(nrm * d, axis=1))[:, None]
    rec = np.zeros((em.BATCH_REC, n), F32)
    rec[em.BR_X:em.BR_Z + 1] = nrm.T
    rec[em.BR_SX] = sx
    rec[em.BR_SY] = sy
    for field in (em.BR_DN_X, em.BR_DN_Y):
        rec[field:field + 3] = (rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-5, -1, (n, 1))).T
    return rec


def test_mirror_cone_is_the_reflection_and_its_differential():
    """mirror_view and mirror_cone against the formulas in float64: v = -d / |d| for the
    ray direction d at the record's image position, r = 2(n.v)n - v, and the cone the larger
    |dr| of dr = 2((dn.v + n.dv) n + (n.v) dn) - dv (Igehy 1999) one pixel right and down,
    dv = -(d' - (v.d') v) / |d|; a zero normal reflects nothing (r = v)."""
    rng = np.random.default_rng(5)
    rec = _mirror_records(rng, 2000)
    rec[em.BR_X:em.BR_Z + 1, 0] = 0.0
    got = np.zeros((rec.shape[1], 4), F32)
    em.mirror_cone_many(rec, RAYS, got)
    r64 = rec.astype(np.float64)
    n = r64[em.BR_X:em.BR_Z + 1].T
    d = RAYS[3] + r64[em.BR_SX][:, None] * RAYS[4] + r64[em.BR_SY][:, None] * RAYS[5]
    length = np.linalg.norm(d, axis=1, keepdims=True)
    v = -d / length
    ndv = np.sum(n * v, axis=1, keepdims=True)
    r = 2.0 * ndv * n - v
    r[0] = v[0]

    def dr(dn_field, d_change):
        dn = r64[dn_field:dn_field + 3].T
        dv = -(d_change - np.sum(v * d_change, axis=1, keepdims=True) * v) / length
        k = np.sum(dn * v, axis=1, keepdims=True) + np.sum(n * dv, axis=1, keepdims=True)
        return np.linalg.norm(2.0 * (k * n + ndv * dn) - dv, axis=1)

    cone = np.maximum(dr(em.BR_DN_X, RAYS[4]), dr(em.BR_DN_Y, RAYS[5]))
    np.testing.assert_allclose(got[:, :3], r, atol=2e-6)
    np.testing.assert_allclose(got[1:, 3], cone[1:], rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("env_name", ["courtyard", "matcap"])
def test_batched_mirror_records_equal_env_lookup_of_mirror_cone(env_name, request):
    """A batch of mirror records (what the shading kernel defers) gives env_lookup at
    mirror_cone's reflection and cone, bit for bit, and a glossy record (roughness > 0)
    env_lookup_roughness there: roughness below, between and at the prefiltered levels,
    above 1 and NaN (a mirror), in lat-long levels and in a sphere map."""
    env = request.getfixturevalue(env_name)
    rng = np.random.default_rng(12)
    n = 3000
    rec = _mirror_records(rng, n)
    rough = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 1.1, n)).astype(F32)
    rough[:6] = [0.1, 0.2, 0.5, 1.0, 1.5, np.nan]
    rec[em.BR_ROUGH] = rough
    rc = np.zeros((n, 4), F32)
    em.mirror_cone_many(rec, RAYS, rc)
    ref = lookup(env, rc[:, :3], rc[:, 3].copy())
    glossy = rough > 0.0
    assert 1000 < glossy.sum() < 2000
    ref[glossy] = lookup_rough(env, rc[glossy, :3], rough[glossy], rc[glossy, 3].copy())
    chunk = 640
    chunks = -(-n // chunk)
    out = np.full((n, 3), np.nan, dtype=F32)
    em.env_lookup_batch_many(env.data, env.info, NO_BOX, rec, True, RAYS,
                             np.zeros((chunks, em.BATCH_WORK, chunk), F32), out, chunk)
    assert_batch_equal(out[~glossy], ref[~glossy], env_name)
    # Glossy: the same code (_rough_fetch), inlined into another loop, which LLVM orders
    # differently under our fastmath flags (reassociation, reciprocals): up to 1.2e-5
    # relative (measured; the cause not pinned down further).
    np.testing.assert_allclose(out[glossy], ref[glossy], rtol=5e-5, atol=1e-6)
    assert np.mean(out[glossy] == ref[glossy]) > 0.5
    assert np.isfinite(out).all()
    # A batch of glossy records only (the batch then skips its level-0 loop).
    rec[em.BR_ROUGH] = 0.3
    em.env_lookup_batch_many(env.data, env.info, NO_BOX, rec, True, RAYS,
                             np.zeros((chunks, em.BATCH_WORK, chunk), F32), out, chunk)
    ref = lookup_rough(env, rc[:, :3], 0.3, rc[:, 3].copy())
    np.testing.assert_allclose(out, ref, rtol=5e-5, atol=1e-6)


@pytest.mark.parametrize("env_name", ["courtyard", "matcap"])
def test_batched_box_projected_mirrors_equal_env_lookup_of_box_project(env_name, request):
    """With a box, a batch of mirror records looks up box_project's direction of the record's
    point and mirror_cone's reflection, with the cone times its factor (env_lookup_roughness
    for glossy records); a point outside the box keeps the reflection."""
    env = request.getfixturevalue(env_name)
    rng = np.random.default_rng(13)
    n = 2000
    rec = _mirror_records(rng, n)
    rough = np.where(rng.random(n) < 0.7, 0.0, rng.uniform(0.05, 1.0, n)).astype(F32)
    rec[em.BR_ROUGH] = rough
    box = np.array([-3, -1, -3, 3, 4, 3, 0, 1, 0], F32)
    points = rng.uniform(box[:3] + 0.01, box[3:6] - 0.01, (n, 3)).astype(F32)
    points[0] = [5.0, 0.0, 0.0]  # outside
    rec[em.BR_P:em.BR_P + 3] = points.T
    rc = np.zeros((n, 4), F32)
    em.mirror_cone_many(rec, RAYS, rc)
    proj = np.zeros((n, 4), F32)
    em.box_project_many(points, np.ascontiguousarray(rc[:, :3]), box, proj)
    assert np.array_equal(proj[0, :3], rc[0, :3]) and proj[0, 3] == 1.0
    assert np.all(proj[1:, 3] != 1.0)  # every inside point's direction was re-aimed
    cones = (rc[:, 3] * proj[:, 3]).astype(F32)
    ref = lookup(env, proj[:, :3], cones)
    glossy = rough > 0.0
    ref[glossy] = lookup_rough(env, proj[glossy, :3], rough[glossy], cones[glossy])
    chunk = 500
    out = np.full((n, 3), np.nan, dtype=F32)
    em.env_lookup_batch_many(env.data, env.info, box, rec, True, RAYS,
                             np.zeros((n // chunk, em.BATCH_WORK, chunk), F32), out, chunk)
    # The box's loop is another context again (see assert_batch_equal).
    np.testing.assert_allclose(out, ref, rtol=5e-5, atol=2e-6)
    assert np.mean(out == ref) > 0.5
    assert np.isfinite(out).all()
