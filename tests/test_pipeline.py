"""End-to-end renders of analytic scenes with known pixel values, AOVs and determinism."""

import math
from pathlib import Path

import numpy as np
import pytest

import texrender
from texrender.camera import camera_view
from texrender.scene import parse_scene

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def top_down(lights, albedo=(0.8, 0.8, 0.8), size=16, extra=None, **render):
    """An orthographic camera 5 units above a 4x4 floor at y = 0, looking straight down."""
    data = {
        "render": {"width": size, "height": size, "samples": 1, **render},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 2.0, "near": 0.1, "far": 20.0},
        "materials": {"floor": {"albedo": list(albedo)}},
        "lights": lights,
        "objects": [{"mesh": "plane", "size": [4.0, 4.0], "material": "floor"}],
    }
    for key, value in (extra or {}).items():
        data[key] = value
    return parse_scene(data)


def test_render_directional_lambert_matches_analytic_radiance():
    # The example light: a floor of albedo 0.8 facing up has radiance
    # 0.8 / pi * 3 * 2 / sqrt(6) = 0.6238.
    scene = top_down([{"type": "directional", "direction": [-1.0, -2.0, -1.0],
                       "intensity": 3.0}])
    result = texrender.render(scene)
    expected = 0.8 / math.pi * 3.0 * 2.0 / math.sqrt(6.0)
    assert abs(expected - 0.6238) < 1e-4
    np.testing.assert_allclose(result.image, expected, atol=1e-3)
    np.testing.assert_array_equal(result.alpha, 1.0)


def test_render_point_light_inverse_square_falloff():
    # Point light 2 units above the floor centre: E = I cos(theta) / d^2 at each pixel centre.
    size = 16
    scene = top_down([{"type": "point", "position": [0.0, 2.0, 0.0], "intensity": 10.0}],
                     size=size)
    result = texrender.render(scene)
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0  # pixel centres in world x (and z)
    x, z = np.meshgrid(c, c)
    d2 = x * x + z * z + 4.0
    expected = 0.8 / math.pi * 10.0 * (2.0 / np.sqrt(d2)) / d2
    np.testing.assert_allclose(result.image[:, :, 0], expected, rtol=2e-4)


def test_render_spot_light_cone_edges():
    # Spot straight down from 2 units: full inside the inner cone, zero outside the cone.
    scene = top_down([{"type": "spot", "position": [0.0, 2.0, 0.0],
                       "direction": [0.0, -1.0, 0.0], "cone_angle": 20.0,
                       "cone_softness": 0.25, "intensity": 10.0}], size=32)
    img = texrender.render(scene).image[:, :, 0]
    c = (np.arange(32) + 0.5) / 32 * 2.0 - 1.0
    x, z = np.meshgrid(c, c)
    angle = np.degrees(np.arctan2(np.hypot(x, z), 2.0))
    d2 = x * x + z * z + 4.0
    point = 0.8 / math.pi * 10.0 * (2.0 / np.sqrt(d2)) / d2
    inner = angle < 20.0 * 0.75
    np.testing.assert_allclose(img[inner], point[inner], rtol=2e-4)
    assert (img[angle > 20.0] == 0.0).all()
    ring = (angle > 16.0) & (angle < 19.0)
    assert ((img[ring] > 0) & (img[ring] < point[ring])).all()


def test_render_blinn_phong_normalised_lobe():
    # Light and view both straight down: n.h = 1, so the lobe is ks (s + 8) / (8 pi).
    scene = parse_scene({
        "render": {"width": 4, "height": 4},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 0.01},
        "materials": {"m": {"albedo": [0.0, 0.0, 0.0], "specular": [0.5, 0.25, 0.0],
                            "shininess": 16.0}},
        "lights": [{"type": "directional", "direction": [0.0, -1.0, 0.0], "intensity": 2.0}],
        "objects": [{"mesh": "plane", "material": "m"}],
    })
    img = texrender.render(scene).image
    lobe = (16.0 + 8.0) / (8.0 * math.pi) * 2.0
    np.testing.assert_allclose(img[1, 1], [0.5 * lobe, 0.25 * lobe, 0.0], rtol=1e-5)


def test_render_ambient_background_and_alpha():
    scene = parse_scene({
        "render": {"width": 8, "height": 8, "samples": 4, "background": [0.1, 0.2, 0.3],
                   "ambient": [0.5, 0.5, 0.5]},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 2.0},
        "materials": {"m": {"albedo": [0.4, 0.6, 0.8]}},
        "objects": [{"mesh": "plane", "size": [1.0, 1.0], "material": "m"}],
    })
    result = texrender.render(scene)
    # The plane covers the middle 4x4 pixels exactly: ambient * albedo there, background around.
    inside = np.zeros((8, 8), dtype=bool)
    inside[2:6, 2:6] = True
    np.testing.assert_allclose(result.image[inside], [[0.2, 0.3, 0.4]] * 16, rtol=1e-6)
    np.testing.assert_allclose(result.image[~inside], [[0.1, 0.2, 0.3]] * 48, rtol=1e-6)
    np.testing.assert_array_equal(result.alpha, inside.astype(np.float32))


def test_render_antialiased_edge_is_box_filtered_coverage():
    # A plane edge through the middle of a pixel column: 4 samples, half of them covered.
    scene = parse_scene({
        "render": {"width": 4, "height": 4, "samples": 4, "ambient": [1.0, 1.0, 1.0]},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 4.0},
        "materials": {"m": {"albedo": [1.0, 1.0, 1.0]}},
        "objects": [{"mesh": "plane", "size": [1.0, 8.0], "translate": [-1.0, 0.0, 0.0],
                     "material": "m"}],
    })
    result = texrender.render(scene)
    # The plane spans x in [-1.5, -0.5]: pixel 0 is x in [-2, -1] (right half covered), pixel 1
    # is [-1, 0] (left half covered). The D3D 4x pattern has 2 samples in each half.
    np.testing.assert_array_equal(result.alpha[:, 0], 0.5)
    np.testing.assert_array_equal(result.alpha[:, 1], 0.5)
    np.testing.assert_array_equal(result.alpha[:, 2:], 0.0)
    np.testing.assert_allclose(result.image[:, 0, 0], 0.5, rtol=1e-6)


def test_render_checker_texture_nearest_known_texels():
    scene = parse_scene({
        "render": {"width": 8, "height": 8, "ambient": [1.0, 1.0, 1.0]},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 4.0},
        "textures": {"c": {"procedural": "checker", "size": [8, 8], "checks": [2, 2],
                           "filter": "nearest",
                           "colors": [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]}},
        "materials": {"floor": {"albedo": "c"}},
        "objects": [{"mesh": "plane", "size": [4.0, 4.0], "material": "floor"}],
    })
    img = texrender.render(scene).image
    # The camera sees the whole plane; uv (0, 0) is its corner at x = -2, z = +2, which is
    # the image's bottom-left: colour 0 (red) there, in checks of 4x4 pixels.
    red, blue = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    for (row, col), colour in {(7, 0): red, (4, 3): red, (7, 7): blue, (0, 0): blue,
                               (0, 7): red, (3, 4): red}.items():
        np.testing.assert_allclose(img[row, col], colour, atol=1e-6)


def test_render_aovs_depth_normal_uv_albedo():
    scene = top_down([{"type": "directional", "direction": [0.0, -1.0, 0.0]}], size=8,
                     aovs=["depth", "normal", "uv", "albedo"])
    result = texrender.render(scene)
    np.testing.assert_allclose(result.aovs["depth"], 5.0, rtol=1e-6)
    np.testing.assert_allclose(result.aovs["normal"], np.broadcast_to([0, 1, 0], (8, 8, 3)),
                               atol=1e-6)
    np.testing.assert_allclose(result.aovs["albedo"], 0.8, rtol=1e-6)
    # The camera sees x, z in [-1, 1] of a 4x4 plane: u = (x + 2) / 4, v = (2 - z) / 4.
    c = ((np.arange(8) + 0.5) / 8 * 2.0 - 1.0)
    np.testing.assert_allclose(result.aovs["uv"][0, :, 0], (c + 2.0) / 4.0, atol=1e-6)
    # Image rows run along +z (the camera's up is -z), so row r sits at z = c[r].
    np.testing.assert_allclose(result.aovs["uv"][:, 0, 1], (2.0 - c) / 4.0, atol=1e-6)


def test_render_unrequested_aovs_are_not_computed():
    scene = top_down([], size=4)
    result = texrender.render(scene)
    assert result.aovs == {}
    assert [b.name for b in result.plan.buffers] == ["visibility", "beauty", "alpha"]


def test_render_bit_identical_across_threads_and_runs():
    scene = texrender.load_scene(SCENES / "example.toml", {
        "render.width": 160, "render.height": 90, "render.aovs": ["depth", "normal", "uv"]})
    a = texrender.render(scene, threads=1)
    b = texrender.render(scene, threads=2)
    c = texrender.render(scene, threads=2)
    for other in (b, c):
        assert a.image.tobytes() == other.image.tobytes()
        for name in a.aovs:
            assert a.aovs[name].tobytes() == other.aovs[name].tobytes()
    assert np.isfinite(a.image).all()


def test_showcase_with_vsm_bit_identical_across_threads():
    """Every technique at once, 4 samples, with the bulb's cube map as VSM: the per-thread
    scratch of the deferred mirror lookups, the depth-only passes and the VSM moments give
    the same bits on 1 and 2 threads."""
    scene = texrender.load_scene(SCENES / "showcase.toml", {
        "render.width": 192, "render.height": 108, "lights[1].shadow.technique": "vsm",
        "render.aovs": ["shadow", "reflection"]})
    a = texrender.render(scene, threads=1)
    b = texrender.render(scene, threads=2)
    assert a.stats["shadows"]["bulb"].startswith("vsm, cube")
    assert a.image.tobytes() == b.image.tobytes()
    for name in ("reflection",):
        assert a.aovs[name].tobytes() == b.aovs[name].tobytes()
    for light in a.aovs["shadow"]:
        assert a.aovs["shadow"][light].tobytes() == b.aovs["shadow"][light].tobytes()
    assert np.isfinite(a.image).all()


@pytest.mark.parametrize("name", ["envmap_latlong", "envmap_cube", "envmap_sphere"])
def test_batched_reflections_bit_identical_across_threads(name):
    """The row batches of reflections (glossy in envmap_latlong, box-projected in
    envmap_cube, a sphere map and its background in envmap_sphere) give the same bits on 1
    and 2 threads: a row's batch does not depend on which thread shades it."""
    scene = texrender.load_scene(SCENES / f"{name}.toml", {
        "render.width": 160, "render.height": 90, "render.samples": 2})
    a = texrender.render(scene, threads=1)
    b = texrender.render(scene, threads=2)
    assert a.image.tobytes() == b.image.tobytes()
    assert np.isfinite(a.image).all()


def test_camera_rays_pass_through_projected_points():
    scene = texrender.load_scene(SCENES / "example.toml")
    view = camera_view(scene.camera, 64, 36)
    rng = np.random.default_rng(3)
    for p in rng.uniform(-2, 2, (20, 3)):
        clip = view.clip_from_world @ np.append(p, 1.0)
        ndc = clip[:3] / clip[3]
        x = (ndc[0] + 1) * 0.5 * 64
        y = (1 - ndc[1]) * 0.5 * 36
        o = view.rays[0] + x * view.rays[1] + y * view.rays[2]
        d = view.rays[3] + x * view.rays[4] + y * view.rays[5]
        t = np.dot(p - o, d) / np.dot(d, d)
        np.testing.assert_allclose(o + t * d, p, atol=1e-9)
        # t is the view-space depth because d has unit length along the view direction.
        np.testing.assert_allclose(t, -(view.camera_from_world @ np.append(p, 1.0))[2],
                                   rtol=1e-12)


@pytest.mark.parametrize("up", [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
def test_render_camera_looking_straight_down_with_parallel_up(up):
    scene = parse_scene({
        "render": {"width": 8, "height": 8, "ambient": [1.0, 1.0, 1.0]},
        "camera": {"eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0], "up": up},
        "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
        "objects": [{"mesh": "plane", "size": [10.0, 10.0], "material": "m"}],
    })
    result = texrender.render(scene)
    np.testing.assert_allclose(result.image, 0.5, rtol=1e-6)


def test_a_process_reuses_scene_geometry_until_an_object_or_mesh_file_changes(tmp_path):
    from texrender import pipeline

    mesh = tmp_path / "tri.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    text = ('[render]\nwidth = 8\nheight = 8\n[camera]\neye = [0.0, 0.0, 3.0]\n'
            '[materials.m]\n[[objects]]\nfile = "tri.obj"\nmaterial = "m"\n')
    (tmp_path / "s.toml").write_text(text)
    scene = texrender.load_scene(tmp_path / "s.toml")
    first = pipeline._scene_geometry(scene, None)
    assert pipeline._scene_geometry(texrender.load_scene(tmp_path / "s.toml"), None) is first
    mesh.write_text("v 0 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\n")  # same size, maybe same mtime
    edited = pipeline._scene_geometry(texrender.load_scene(tmp_path / "s.toml"), None)
    assert edited is not first and edited.positions[1, 0] == 2.0
    moved = texrender.load_scene(tmp_path / "s.toml", {"objects[0].translate": [1, 0, 0]})
    assert pipeline._scene_geometry(moved, None).positions[1, 0] == 3.0
