"""Bump, normal and displacement mapping against analytic surfaces."""

import math

import numpy as np
import pytest

import texrender
from texrender.scene import parse_scene
from texrender.testing import write_float_exr


def sine_height(path, width=4096, k=2):
    u = (np.arange(width) + 0.5) / width
    row = 0.5 + 0.5 * np.sin(2 * math.pi * k * u)
    return write_float_exr(path, np.tile(row, (8, 1)))


def top_down(material, textures, size=64, aovs=("normal_perturbed",), objects=None,
             view=4.0, lights=None):
    return parse_scene({
        "render": {"width": size, "height": size, "aovs": list(aovs), "ambient": [1, 1, 1]},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": view},
        "textures": textures,
        "materials": {"m": material},
        "lights": lights or [],
        "objects": objects or [{"mesh": "plane", "size": [4.0, 4.0], "material": "m"}],
    })


def test_bump_sine_height_field_matches_analytic_normal(tmp_path):
    scale, k, size = 0.1, 2, 4.0
    tex = {"h": {"file": sine_height(tmp_path / "h.exr", k=k), "filter": "bilinear"}}
    scene = top_down({"albedo": [0.5, 0.5, 0.5], "bump": {"texture": "h", "scale": scale}},
                     tex)
    n = texrender.render(scene).aovs["normal_perturbed"]
    x = (np.arange(64) + 0.5) / 64 * 4.0 - 2.0
    u = (x + 2.0) / size
    dhdx = scale * 0.5 * 2 * math.pi * k * np.cos(2 * math.pi * k * u) / size
    expected = np.stack([-dhdx, np.ones_like(x), np.zeros_like(x)], axis=1)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    cos = np.einsum("yxc,xc->yx", n, expected) / np.linalg.norm(n, axis=2)
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert angle.max() < 0.5
    assert np.degrees(np.arctan(np.abs(dhdx).max())) > 5  # the bump really tilts normals


def test_bump_keeps_coverage_displacement_changes_it(tmp_path):
    flat = write_float_exr(tmp_path / "one.exr", np.ones((4, 8)))
    tex = {"h": {"file": flat}}
    sphere = [{"mesh": "sphere", "radius": 1.0, "segments": [64, 32], "material": "m"}]
    plain = top_down({"albedo": [0.5] * 3}, tex, size=128, objects=sphere, aovs=())
    bumped = top_down({"albedo": [0.5] * 3, "bump": {"texture": "h", "scale": 0.3}}, tex,
                      size=128, objects=sphere, aovs=())
    displaced = top_down({"albedo": [0.5] * 3, "displacement": {
        "texture": "h", "scale": 0.2, "midlevel": 0.0, "subdivisions": 1}}, tex, size=128,
        objects=sphere, aovs=())
    a0 = texrender.render(plain).alpha
    np.testing.assert_array_equal(texrender.render(bumped).alpha, a0)
    a2 = texrender.render(displaced).alpha
    # Radius 1 -> 1.2: the silhouette's area grows by 1.44 (polygon vs circle: within 2 %).
    assert a2.sum() / a0.sum() == pytest.approx(1.44, rel=0.02)


def test_normal_map_flat_tilted_and_directx(tmp_path):
    flat = write_float_exr(tmp_path / "flat.exr", np.full((4, 4, 3), [0.5, 0.5, 1.0]))
    tilt = write_float_exr(tmp_path / "tilt.exr", np.full((4, 4, 3), [0.5, 1.0, 0.5]))
    tex = {"flat": {"file": flat}, "tilt": {"file": tilt}}
    n = texrender.render(top_down({"normal_map": {"texture": "flat"}}, tex, size=8)).aovs[
        "normal_perturbed"]
    np.testing.assert_allclose(n, np.broadcast_to([0, 1, 0], n.shape), atol=1e-6)
    # Green 1 = +v (OpenGL): the plane's +v is world -z.
    n = texrender.render(top_down({"normal_map": {"texture": "tilt"}}, tex, size=8)).aovs[
        "normal_perturbed"]
    np.testing.assert_allclose(n, np.broadcast_to([0, 0, -1], n.shape), atol=1e-6)
    n = texrender.render(top_down({"normal_map": {"texture": "tilt", "convention": "directx"}},
                                  tex, size=8)).aovs["normal_perturbed"]
    np.testing.assert_allclose(n, np.broadcast_to([0, 0, 1], n.shape), atol=1e-6)


def test_bump_at_sphere_poles_and_zero_area_uvs_is_finite(tmp_path):
    rng = np.random.default_rng(1)
    noise = write_float_exr(tmp_path / "n.exr", rng.random((64, 128)))
    obj = tmp_path / "flat_uv.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 0 -1\nvt 0.5 0.5\nf 1/1 2/1 3/1\n")
    scene = parse_scene({
        "render": {"width": 96, "height": 96, "aovs": ["normal_perturbed", "tangent"]},
        "camera": {"eye": [0.0, 3.0, 0.5], "look_at": [0.0, 0.0, 0.0]},
        "textures": {"n": {"file": noise}},
        "materials": {"m": {"bump": {"texture": "n", "scale": 0.5},
                            "normal_map": {"texture": "n"}}},
        "lights": [{"type": "directional", "direction": [0, -1, 0]}],
        "objects": [{"mesh": "sphere", "segments": [16, 8], "material": "m"},
                    {"file": str(obj), "translate": [0.5, 1.1, 0.2], "material": "m"}],
    })
    result = texrender.render(scene)
    assert np.isfinite(result.image).all()
    for a in result.aovs.values():
        assert np.isfinite(a).all()


def displaced_sphere_scene(texture_file, scale, direction=(0.0, -1.0, 0.0), centre_x=0.0,
                           view=4.0, aovs=("shadow",)):
    return parse_scene({
        "render": {"width": 128, "height": 128, "aovs": list(aovs)},
        "camera": {"type": "orthographic", "eye": [centre_x, 6.0, 0.0],
                   "look_at": [centre_x, 0, 0], "up": [0, 0, -1], "view_height": view},
        "textures": {"h": {"file": texture_file}},
        "materials": {"m": {"albedo": [0.5] * 3},
                      "d": {"displacement": {"texture": "h", "scale": scale, "midlevel": 0.0,
                                             "subdivisions": 2}}},
        "lights": [{"type": "directional", "direction": list(direction),
                    "shadow": {"technique": "hard"}}],
        "objects": [{"mesh": "plane", "size": [12.0, 12.0], "material": "m"},
                    {"mesh": "sphere", "radius": 1.0, "segments": [32, 16],
                     "translate": [0.0, 2.0, 0.0], "material": "d"}],
    })


def test_displaced_sphere_has_no_cracks(tmp_path):
    from texrender.geometry import build_primitive

    noise = write_float_exr(tmp_path / "n.exr", np.random.default_rng(2).random((32, 64)))
    scene = displaced_sphere_scene(noise, 0.3, aovs=("depth",))
    result = texrender.render(scene)
    base = build_primitive(scene.objects[1]).triangle_count
    assert result.stats["tessellated"]["objects[1]"]["triangles"] == base * 16  # 2 levels
    c = (np.arange(128) + 0.5) / 128 * 4 - 2
    x, z = np.meshgrid(c, c)
    # The displaced sphere (radius 1 to 1.3, top at y <= 3.3) covers everything within radius
    # 0.95 of its centre: a crack would show the floor (depth 6) through it.
    inner = np.hypot(x, z) < 0.95
    assert (result.aovs["depth"][inner] < 5.0).all()


def test_shadow_follows_the_displaced_shape(tmp_path):
    one = write_float_exr(tmp_path / "one.exr", np.ones((4, 8)))
    # Light at 45 degrees along +x: a sphere of radius r at height 2 throws an ellipse centred
    # at x = 2 reaching x = 2 + r * sqrt(2) along z = 0 (beyond the sphere's own footprint).
    light = (1.0, -1.0, 0.0)
    c = (np.arange(128) + 0.5) / 128 * 6.0  # x from 0 to 6
    row = 64  # z = 0
    plain = texrender.render(displaced_sphere_scene(one, 0.0, light, 3.0, 6.0)).aovs["shadow"]
    grown = texrender.render(displaced_sphere_scene(one, 0.5, light, 3.0, 6.0)).aovs["shadow"]
    ring = (c > 2 + 1.1 * math.sqrt(2)) & (c < 2 + 1.4 * math.sqrt(2))
    beyond = c > 2 + 1.6 * math.sqrt(2)
    assert (plain["light0"][row, ring] == 1).all()   # radius 1: lit there
    assert (grown["light0"][row, ring] == 0).all()   # radius 1.5: in the shadow
    assert (grown["light0"][row, beyond] == 1).all()


def test_bump_normal_agrees_with_fine_displacement_normal(tmp_path):
    # h = scale * texel with texel = 0.5 + 0.25 (sin 2 pi k u + sin 2 pi k v) on a 4 x 4 plane:
    # per axis a sine of amplitude A = scale / 4 and wavenumber w = 2 pi k / 4 in world units,
    # slopes up to A w = 0.079 per axis (6.3 degrees together). Bump and displacement read
    # the same texture and scale, so their normals differ only by how each differentiates it.
    scale, k, n_tex, size = 0.1, 2, 1024, 128
    t = (np.arange(n_tex) + 0.5) / n_tex
    s = np.sin(2 * math.pi * k * t)
    # Texel rows run top to bottom: v = 1 - (j + 0.5) / H, so row j holds sin at 1 - t_j.
    tex = 0.5 + 0.25 * (s[None, :] + s[::-1, None])
    textures = {"h": {"file": write_float_exr(tmp_path / "h.exr", tex), "filter": "bilinear"}}
    plane = [{"mesh": "plane", "size": [4.0, 4.0], "material": "m"}]
    aovs = ("normal_perturbed", "normal_geometric")

    def normals(material):
        scene = top_down({"albedo": [0.5] * 3, **material}, textures, size=size,
                         objects=plane, aovs=aovs)
        result = texrender.render(scene)
        n = result.aovs["normal_perturbed"].astype(np.float64)
        return n / np.linalg.norm(n, axis=2, keepdims=True), result

    def displaced(levels):
        return normals({"displacement": {"texture": "h", "scale": scale, "midlevel": 0.0,
                                         "subdivisions": levels}})

    def mean_angle(a, b):
        cos = np.clip(np.einsum("yxc,yxc->yx", a, b), -1.0, 1.0)
        return np.degrees(np.arccos(cos))[interior].mean()

    c = (np.arange(size) + 0.5) / size * 4.0 - 2.0
    interior = (np.abs(c)[:, None] < 1.8) & (np.abs(c)[None, :] < 1.8)  # one-sided normals
    bump, _ = normals({"bump": {"texture": "h", "scale": scale}})
    fine, fine_result = displaced(7)  # 2 * 4**7 triangles: vertex spacing 1/32
    amp, w = scale / 4, 2 * math.pi * k / 4
    step, spacing = 4.0 / size / 2, 4.0 / 2 ** 7  # bump step: half the pixel footprint
    # Bound (per axis, summed over the two axes as a vector, x 1.5 margin): bump's forward
    # difference is off by (step / 2) A w^2 |sin| (mean: 2/pi of it); the vertex normals by
    # A w (w spacing)^2 (1/6 central difference + 1/8 linear interpolation). Predicts 0.118.
    per_axis = (step / 2 * amp * w ** 2 * 2 / math.pi
                + amp * w * (w * spacing) ** 2 * (1 / 6 + 1 / 8))
    bound = math.degrees(1.5 * math.sqrt(2) * per_axis)
    assert 0.17 < bound < 0.18
    agree = mean_angle(bump, fine)
    assert agree < bound, (agree, bound)  # measured: 0.111 degrees
    # The bound can tell: a coarse displacement (spacing 1/2) and the flat normal are far off.
    coarse, _ = displaced(3)
    assert mean_angle(bump, coarse) > 10 * bound  # 2.1 degrees
    flat = np.broadcast_to([0.0, 1.0, 0.0], bump.shape)
    assert mean_angle(bump, flat) > 15 * bound  # 4.1 degrees
    # The displaced plane's facets really tilt (the geometry moved, not only its normals).
    g = fine_result.aovs["normal_geometric"]
    assert np.abs(g[interior][:, 0]).max() > 0.05
