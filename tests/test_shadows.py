"""Shadow maps against analytic shadows: masks, grazing light, cube seams, PCSS, light depth."""

import math

import numpy as np
import pytest

import texrender
from texrender.scene import parse_scene


def top_down_scene(lights, objects, size=256, x_range=(-1.0, 3.0), aovs=("shadow",),
                   floor=8.0):
    """Orthographic camera looking straight down at the floor y = 0 over x_range (and the same
    width in z, centred on 0)."""
    cx = 0.5 * (x_range[0] + x_range[1])
    height = x_range[1] - x_range[0]
    return parse_scene({
        "render": {"width": size, "height": size, "aovs": list(aovs)},
        "camera": {"type": "orthographic", "eye": [cx, 10.0, 0.0], "look_at": [cx, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": height, "near": 0.1, "far": 30.0},
        "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
        "lights": lights,
        "objects": [{"mesh": "plane", "size": [floor, floor], "material": "m"}] + objects,
    })


def pixel_centres(size, x_range):
    c = (np.arange(size) + 0.5) / size
    x = x_range[0] + c * (x_range[1] - x_range[0])
    half = 0.5 * (x_range[1] - x_range[0])
    z = -half + c * 2 * half  # image rows run along +z (the camera's up is -z)
    return np.meshgrid(x, z)


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


SQUARE = {"mesh": "plane", "size": [1.0, 1.0], "translate": [0.0, 1.5, 0.0], "material": "m"}


@pytest.mark.parametrize("technique", ["hard", "pcf", "vsm"])
def test_directional_square_occluder_matches_analytic_projection(technique):
    d = np.array([1.0, -1.0, 0.0])
    scene = top_down_scene([{"type": "directional", "direction": list(d),
                             "shadow": {"technique": technique, "resolution": 2048}}],
                           [SQUARE])
    vis = texrender.render(scene).aovs["shadow"]["light0"]
    x, z = pixel_centres(256, (-1.0, 3.0))
    # Floor point P is shadowed when P - t d hits the square at y = 1.5: x' = x + 1.5 dx/dy.
    xs = x + 1.5 * d[0] / d[1]
    expected = (np.abs(xs) <= 0.5) & (np.abs(z) <= 0.5)
    floor_only = x > 0.6  # where the camera sees the floor, not the occluder's top
    got = vis < 0.5
    assert iou(got & floor_only, expected & floor_only) >= 0.99
    assert expected[floor_only].sum() > 3000  # the test sees a real shadow


def test_directional_light_straight_down_parallel_to_default_up():
    scene = top_down_scene([{"type": "directional", "direction": [0.0, -1.0, 0.0]}],
                           [{**SQUARE, "translate": [0.0, 0.5, 0.0]}], x_range=(-2.0, 2.0))
    result = texrender.render(scene)
    assert np.isfinite(result.image).all()
    assert result.stats["shadows"]["light0"].startswith("pcf, orthographic")
    # The depth raster is timed on its own, as a part of the light's shadow pass.
    depth = result.stats["shadow_depth_pass"]["light0"]
    assert 0.0 < depth <= result.stats["passes"]["shadow:light0"]


def test_grazing_floor_85_degrees_has_no_acne():
    a = math.radians(85.0)
    scene = parse_scene({
        "render": {"width": 320, "height": 180, "aovs": ["shadow"]},
        "camera": {"eye": [0.0, 2.0, 6.0], "look_at": [0.0, 0.0, 0.0], "fov": 60.0},
        "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
        "lights": [{"type": "directional", "direction": [math.sin(a), -math.cos(a), 0.0]}],
        "objects": [{"mesh": "plane", "size": [40.0, 40.0], "segments": [8, 8],
                     "material": "m"}],
    })
    result = texrender.render(scene)
    vis = result.aovs["shadow"]["light0"]
    floor = result.alpha > 0
    wrong = (vis < 0.999) & floor
    assert wrong.sum() / floor.sum() < 0.001


def test_point_light_shadow_scales_with_distance_and_has_no_cube_seams():
    # Light 2 above the floor, square of half-size 0.25 at height 1: shadow half-size 0.5.
    scene = top_down_scene([{"type": "point", "position": [0.0, 2.0, 0.0], "intensity": 10.0,
                             "shadow": {"technique": "pcf", "resolution": 1024,
                                        "kernel": 1}}],
                           [{"mesh": "plane", "size": [0.5, 0.5], "translate": [0, 1.0, 0],
                             "material": "m"}], size=256, x_range=(-4.0, 4.0))
    vis = texrender.render(scene).aovs["shadow"]["light0"]
    x, z = pixel_centres(256, (-4.0, 4.0))
    inside = (np.abs(x) < 0.5 - 0.05) & (np.abs(z) < 0.5 - 0.05) & \
        ((np.abs(x) > 0.25 + 0.05) | (np.abs(z) > 0.25 + 0.05))
    outside = (np.abs(x) > 0.5 + 0.05) | (np.abs(z) > 0.5 + 0.05)
    assert (vis[inside] < 0.01).all()
    # Everything else is lit, including the lines x, z = +-2 where the cube faces meet.
    assert (vis[outside] > 0.999).all()


def test_spot_light_shadow_and_cone():
    scene = top_down_scene([{"type": "spot", "position": [0.0, 2.0, 0.0],
                             "direction": [0.0, -1.0, 0.0], "cone_angle": 45.0,
                             "intensity": 10.0, "shadow": {"technique": "hard",
                                                           "resolution": 1024}}],
                           [{"mesh": "plane", "size": [0.5, 0.5], "translate": [0, 1.0, 0],
                             "material": "m"}], size=128, x_range=(-1.5, 1.5))
    vis = texrender.render(scene).aovs["shadow"]["light0"]
    x, z = pixel_centres(128, (-1.5, 1.5))
    ring = (np.maximum(np.abs(x), np.abs(z)) > 0.3) & (np.maximum(np.abs(x), np.abs(z)) < 0.45)
    lit = (np.maximum(np.abs(x), np.abs(z)) > 0.55) & (np.hypot(x, z) < 1.8)
    assert (vis[ring] == 0.0).all()
    assert (vis[lit] == 1.0).all()


def test_light_depth_of_a_spot_over_a_floor_is_the_analytic_radial_distance():
    scene = top_down_scene([{"type": "spot", "position": [0.0, 2.0, 0.0],
                             "direction": [0.0, -1.0, 0.0], "cone_angle": 30.0,
                             "shadow": {"technique": "hard", "resolution": 64}}],
                           [], size=32, x_range=(-1.0, 1.0), aovs=("light_depth",))
    result = texrender.render(scene)
    depth = result.light_depth["light0"]
    res = depth.shape[0]
    camera = result.stats["shadow_cameras"]["light0"]
    assert camera["projection"] == "perspective" and camera["resolution"] == res == 64
    # The cone (30 degrees) plus a filter margin of a few texels at the edge.
    assert math.tan(math.radians(30.0)) < camera["scale"] < math.tan(math.radians(30.0)) * (
        1.0 + 2.0 * 13 / res)
    c = ((np.arange(res) + 0.5) / res * 2.0 - 1.0) * camera["scale"]
    expected = 2.0 * np.sqrt(1.0 + c[None, :] ** 2 + c[:, None] ** 2)
    np.testing.assert_allclose(depth, expected, rtol=2e-4)


def test_pcss_penumbra_widens_with_occluder_distance():
    def penumbra(height):
        scene = top_down_scene([{"type": "directional", "direction": [0.0, -1.0, 0.0],
                                 "shadow": {"technique": "pcss", "light_size": 4.0,
                                            "resolution": 2048, "kernel": 7}}],
                               [{"mesh": "plane", "size": [4.0, 4.0],
                                 "translate": [-2.0, height, 0.0], "material": "m"}],
                               size=256, x_range=(-1.0, 1.0))
        vis = texrender.render(scene).aovs["shadow"]["light0"]
        row = vis[128]
        return int(((row > 0.02) & (row < 0.98)).sum())
    near, far = penumbra(0.3), penumbra(1.2)
    assert near >= 1
    assert far > 2.5 * near


def test_shadow_technique_none_costs_no_pass():
    scene = top_down_scene([{"type": "directional", "direction": [1.0, -1.0, 0.0],
                             "shadow": {"technique": "none"}}], [SQUARE], size=32)
    plan = texrender.plan(scene)
    assert not any(p.name.startswith("shadow:") for p in plan.passes)
    result = texrender.render(scene)
    assert not any(k.startswith("shadow:") for k in result.stats["passes"])
    assert result.stats["shadows"] == {"light0": "none"}
    vis = result.aovs["shadow"]["light0"]
    assert (vis == 1).all()  # no shadows from this light: fully visible everywhere


def test_shadow_test_aov_colours():
    d = [1.0, -1.0, 0.0]
    scene = top_down_scene([{"type": "directional", "direction": d,
                             "shadow": {"technique": "hard"}}], [SQUARE],
                           aovs=("shadow_test",))
    test = texrender.render(scene).aovs["shadow_test"]
    x, z = pixel_centres(256, (-1.0, 3.0))
    shadowed = (np.abs(x - 1.5) < 0.4) & (np.abs(z) < 0.4)
    lit = (x > 2.2) & (np.abs(z) > 0.8)
    np.testing.assert_array_equal(test[shadowed][:, 0], 1.0)
    assert (test[lit][:, 1] == 1.0).all() and (test[lit][:, 2] == 0.0).all()


def test_raytraced_square_occluder_is_exact():
    d = np.array([1.0, -1.0, 0.0])
    scene = top_down_scene([{"type": "directional", "direction": list(d),
                             "shadow": {"technique": "raytraced"}}], [SQUARE])
    result = texrender.render(scene)
    vis = result.aovs["shadow"]["light0"]
    assert "bvh" in result.stats["passes"]
    x, z = pixel_centres(256, (-1.0, 3.0))
    xs = x + 1.5 * d[0] / d[1]
    expected = (np.abs(xs) <= 0.5) & (np.abs(z) <= 0.5)
    floor_only = x > 0.6
    np.testing.assert_array_equal((vis < 0.5)[floor_only], expected[floor_only])


@pytest.mark.parametrize("light", [
    {"type": "directional", "direction": [0.4, -1.0, 0.3]},
    {"type": "point", "position": [0.5, 3.0, 0.5], "intensity": 10.0},
])
def test_shadow_map_agrees_with_raytraced_except_within_a_texel_of_edges(light):
    objects = [{"mesh": "sphere", "radius": 0.6, "segments": [48, 24],
                "translate": [0.2, 1.0, 0.0], "material": "m"},
               {"mesh": "cube", "size": 0.5, "translate": [-1.0, 0.25, 0.6], "rotate": [0, 30, 0],
                "material": "m"}]
    maps = texrender.render(top_down_scene(
        [{**light, "shadow": {"technique": "hard", "resolution": 1024}}], objects,
        x_range=(-2.0, 2.0), aovs=("shadow", "depth")))
    rays = texrender.render(top_down_scene(
        [{**light, "shadow": {"technique": "raytraced"}}], objects, x_range=(-2.0, 2.0)))
    a = maps.aovs["shadow"]["light0"] > 0.5
    b = rays.aovs["shadow"]["light0"] > 0.5
    texel = maps.stats["shadow_cameras"]["light0"]["texel"]
    if light["type"] == "point":
        texel *= 3.0  # radial texel size at the receivers, about 3 units from the light
    pixel = 4.0 / 256
    reach = int(math.ceil(texel / pixel)) + 1
    # Pixels within `reach` of an edge: of the raytraced shadow, or of geometry (a depth step
    # in the camera view: where a caster stands on the floor, its contact line is a caster
    # edge in the light's view too).
    depth = maps.aovs["depth"]
    near_edge = np.zeros_like(b)
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            near_edge |= np.roll(np.roll(b, dy, 0), dx, 1) != b
            near_edge |= np.abs(np.roll(np.roll(depth, dy, 0), dx, 1) - depth) > 0.05
    wrong = (a != b) & ~near_edge
    assert wrong.sum() == 0
    assert (~b).sum() > 500  # there are real shadows to compare
