"""Numerical hard cases (issue 9): every render is finite AND sensible -- the coverage, the lit
and unlit pixels, the pixel and AOV values are checked against what the scene must give.

Geometry: degenerate triangles, duplicate vertices, NaN/huge mesh coordinates, the near plane,
a camera inside an object, scenes at 1e-4 and 1e4 scale. Lights and shadows: a light parallel
to the up vector, point lights inside an object and on a surface, grazing light, casters out of
view, shadow cameras fitted to huge and empty scenes. Textures and maps: 1x1 and
non-power-of-two textures, extreme minification and magnification, uv far outside [0, 1],
the sphere-map singularity, lat-long poles and seam, cube edges and corners, zero-length and
NaN normals, degenerate tangent frames, bumps that flip normals.

Renders are tiny (48 x 32). The kernel bugs these tests found are fixed; each test that found
one says what it was.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import texrender
from texrender.camera import camera_view
from texrender.errors import SceneError
from texrender.scene import load_scene, parse_scene
from texrender.testing import write_float_exr
from texrender.textures import envmaps

W, H = 48, 32
GREY = [0.5, 0.5, 0.5]
TOP_DOWN = {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
            "up": [0.0, 0.0, -1.0], "view_height": 2.0, "near": 0.1, "far": 30.0}


def render(data, **kw):
    data = {"render": {"width": W, "height": H}, **data}
    data["render"] = {"width": W, "height": H, **data["render"]}
    result = texrender.render(parse_scene(data), **kw)
    assert result.image.dtype == np.float32 and np.isfinite(result.image).all()
    for name, aov in result.aovs.items():
        for plane in (aov.values() if isinstance(aov, dict) else [aov]):
            assert np.isfinite(plane).all(), name
    return result


def pixel_rays(camera: dict):
    """Unit world-space ray directions (H, W, 3) through the pixel centres, and the origins."""
    view = camera_view(parse_scene({"camera": camera}).camera, W, H)
    y, x = np.mgrid[0:H, 0:W] + 0.5
    r = view.rays
    o = r[0] + x[..., None] * r[1] + y[..., None] * r[2]
    d = r[3] + x[..., None] * r[4] + y[..., None] * r[5]
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True), view


def top_down_xz():
    """World x and z of each pixel centre of TOP_DOWN (view 3 x 2 units; rows run along +z)."""
    x = -1.5 + (np.arange(W) + 0.5) / W * 3.0
    z = -1.0 + (np.arange(H) + 0.5) / H * 2.0
    return np.meshgrid(x, z)


def interior(mask):
    """The pixels of ``mask`` whose 4 neighbours are all in it (edge pixels removed)."""
    m = np.pad(mask, 1, mode="edge")
    return mask & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]


def dilate(mask):
    m = np.pad(mask, 1)
    return mask | m[:-2, 1:-1] | m[2:, 1:-1] | m[1:-1, :-2] | m[1:-1, 2:]


def assert_mask_within_a_pixel(got, expected):
    """``got`` holds every interior pixel of ``expected`` and nothing beyond its border."""
    assert expected.sum() >= 20  # the test sees a real region
    assert (got >= interior(expected)).all()
    assert (got <= dilate(expected)).all()


# ============================================================================== geometry ====

QUAD = "v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\n"


def mesh_file(tmp_path, name, text) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def floor_from_file(path, **render_opts):
    return render({"render": {"ambient": [1.0, 1.0, 1.0], "aovs": ["depth", "normal"],
                              **render_opts},
                   "camera": TOP_DOWN, "materials": {"m": {"albedo": GREY}},
                   "lights": [{"type": "directional", "direction": [0.2, -1.0, 0.1]}],
                   "objects": [{"file": path, "material": "m"}]})


def test_degenerate_and_zero_area_triangles_change_nothing(tmp_path):
    clean = floor_from_file(mesh_file(tmp_path, "q.obj", QUAD + "f 1 3 2\nf 1 4 3\n"))
    # Repeated corners, collinear corners, coincident vertices, a needle pointing at the
    # camera, and a vertex touched only by degenerate triangles.
    degenerate = floor_from_file(mesh_file(
        tmp_path, "d.obj", QUAD + "v 0 0 0\nv 0.5 0 0\nv 1e-30 0 0\nv 0 4 0\nv 0 4 0\n"
        "f 1 3 2\nf 1 4 3\nf 1 1 2\nf 5 6 7\nf 5 5 5\nf 8 9 5\nf 5 8 9\nf 2 2 2\n"))
    # The quad covers x in [-1, 1] of the 3-unit-wide view: columns 8..39, every row.
    expected = np.zeros((H, W), np.float32)
    expected[:, 8:40] = 1.0
    np.testing.assert_array_equal(clean.alpha, expected)
    np.testing.assert_array_equal(degenerate.alpha, expected)
    assert degenerate.image.tobytes() == clean.image.tobytes()
    np.testing.assert_array_equal(degenerate.aovs["normal"], clean.aovs["normal"])
    np.testing.assert_allclose(clean.aovs["normal"][expected > 0], [[0.0, 1.0, 0.0]] * 1024,
                               atol=1e-7)
    # ambient 1 plus the light: 0.5 * (1 + cos / pi), the same on every covered pixel.
    lit = 0.5 * (1.0 + 1.0 / math.sqrt(1.05) / math.pi)
    np.testing.assert_allclose(clean.image[expected > 0], lit, rtol=1e-5)


def test_duplicate_vertices_render_like_shared_ones_without_cracks(tmp_path):
    shared = floor_from_file(mesh_file(tmp_path, "s.obj", QUAD + "f 1 3 2\nf 1 4 3\n"),
                             samples=16)
    split = floor_from_file(mesh_file(tmp_path, "d.obj", QUAD + QUAD + "f 1 3 2\nf 5 8 7\n"),
                            samples=16)
    assert split.stats["triangles"] == 2
    # 16 samples per pixel: a crack or an overlap along the shared diagonal would show in
    # the coverage of the pixels it crosses.
    assert (split.alpha[:, 8:40] == 1.0).all() and (split.alpha[:, :8] == 0.0).all()
    assert split.image.tobytes() == shared.image.tobytes()


@pytest.mark.parametrize("text, words", [
    (QUAD.replace("v 1 0 1", "v 1 nan 1") + "f 1 3 2\n", "3: vertex [1.0, nan, 1.0] is not finite"),
    (QUAD.replace("v 1 0 1", "v inf 0 1") + "f 1 3 2\n", "3: vertex [inf, 0.0, 1.0] is not finite"),
    (QUAD.replace("v 1 0 1", "v 1 0 1e16") + "f 1 3 2\n",
     "3: vertex [1.0, 0.0, 1e+16] is not finite or exceeds 1e+15"),
    (QUAD + "vn 0 nan 1\nf 1//1 3//1 2//1\n", "5: normal [0.0, nan, 1.0] is not finite"),
    (QUAD + "vn 0 0 0\nf 1//1 3//1 2//1\n", "5: vn: zero-length normal"),
    (QUAD + "vt nan 0\nf 1/1 3/1 2/1\n", "5: texture coordinate [nan, 0.0] is not finite"),
])
def test_nan_or_huge_mesh_coordinates_are_a_clear_error_naming_the_files(tmp_path, text, words):
    mesh = mesh_file(tmp_path, "bad.obj", text)
    scene_path = tmp_path / "s.toml"
    scene_path.write_text('[camera]\n[[objects]]\nfile = "bad.obj"\n')
    with pytest.raises(SceneError) as err:
        texrender.render(load_scene(scene_path))
    assert err.value.file == str(scene_path) and err.value.key == "objects[0].file"
    assert err.value.message.startswith(f"{mesh}:")
    assert words in err.value.message


@pytest.mark.parametrize("camera", [TOP_DOWN, {**TOP_DOWN, "type": "perspective",
                                                "fov": 2 * math.degrees(math.atan(0.2))}])
def test_huge_but_valid_coordinates_cover_exactly_their_half_of_the_view(tmp_path, camera):
    # A triangle reaching x = 1e14 (within the 1e15 limit) covers x >= 0 of the view.
    path = mesh_file(tmp_path, "big.obj", "v 0 0 -1\nv 0 0 1\nv 1e14 0 0\nf 1 2 3\n")
    r = render({"render": {"ambient": [1.0, 1.0, 1.0], "aovs": ["depth"]},
                "camera": {**camera, "far": 100.0}, "materials": {"m": {"albedo": GREY}},
                "objects": [{"file": path, "material": "m"}]})
    expected = np.zeros((H, W), bool)
    expected[:, W // 2:] = True
    np.testing.assert_array_equal(r.alpha > 0, expected)
    np.testing.assert_allclose(r.image[expected], 0.5, rtol=1e-6)
    np.testing.assert_allclose(r.aovs["depth"][expected], 5.0, rtol=1e-6)


def test_triangles_crossing_the_near_plane_and_behind_the_camera():
    # A 400 x 400 floor under a camera 1 unit up looking at the horizon: its two triangles
    # reach far behind the camera and cross the near plane; a wall behind the camera is
    # entirely behind it.
    camera = {"eye": [0.0, 1.0, 0.0], "look_at": [0.0, 1.0, -1.0], "fov": 60.0, "near": 0.1,
              "far": 1000.0}
    r = render({"render": {"ambient": [1.0, 1.0, 1.0], "aovs": ["depth"]}, "camera": camera,
                "materials": {"m": {"albedo": GREY}, "w": {"albedo": [1.0, 0.0, 0.0]}},
                "objects": [{"mesh": "plane", "size": [400.0, 400.0], "material": "m"},
                            {"mesh": "plane", "size": [50.0, 50.0], "rotate": [90.0, 0.0, 0.0],
                             "translate": [0.0, 1.0, 5.0], "material": "w"}]})
    o, d, _ = pixel_rays(camera)
    below = d[..., 1] < 0.0
    t = np.where(below, -o[..., 1] / np.where(below, d[..., 1], -1.0), np.inf)
    depth = t * -d[..., 2]  # the camera looks down -z: view depth is the ray's -z extent
    hits = below & (np.abs(o[..., 0] + t * d[..., 0]) < 200) & (depth < 1000.0)
    assert hits.sum() == W * H // 2  # the lower half of the image
    np.testing.assert_array_equal(r.alpha > 0, hits)
    np.testing.assert_allclose(r.image[hits], 0.5, rtol=1e-6)  # never the red wall behind
    np.testing.assert_allclose(r.aovs["depth"][hits], depth[hits], rtol=1e-5)
    assert (r.aovs["depth"][~hits] == 0.0).all()


def test_camera_inside_a_closed_box_sees_its_wall_lit_by_a_light_inside():
    # The camera sits at the centre of a 4-unit cube, with a point light, looking at a wall:
    # every pixel sees the wall 2 units away, lit as I cos^3 / 4 (no crease in view).
    camera = {"eye": [0.0, 0.0, 0.0], "look_at": [0.0, 0.0, -1.0], "fov": 60.0, "near": 0.01}
    r = render({"render": {"aovs": ["depth", "shadow"]}, "camera": camera,
                "materials": {"m": {"albedo": GREY}},
                "lights": [{"type": "point", "position": [0.0, 0.0, 0.0], "intensity": 4.0,
                            "shadow": {"technique": "pcf", "resolution": 512}}],
                "objects": [{"mesh": "cube", "size": 4.0, "material": "m"}]})
    _, d, _ = pixel_rays(camera)
    cos = -d[..., 2]
    np.testing.assert_array_equal(r.alpha, 1.0)
    np.testing.assert_allclose(r.aovs["depth"], 2.0, rtol=1e-6)
    np.testing.assert_array_equal(r.aovs["shadow"]["light0"], 1.0)
    np.testing.assert_allclose(r.image[..., 0], 0.5 / math.pi * 4.0 * cos ** 3 / 4.0, rtol=1e-4)


@pytest.mark.parametrize("technique", [
    # The shadow-terminator point once moved along the unflipped normal: seen from the
    # concave side it landed behind the facet (PCF acne, raytraced all black).
    "pcf", "raytraced",
    "none",
])
def test_camera_inside_a_sphere_with_a_light_at_its_centre_sees_it_evenly_lit(technique):
    camera = {"eye": [0.0, 0.0, 0.0], "look_at": [0.3, 0.2, -1.0], "fov": 60.0, "near": 0.01}
    r = render({"render": {"aovs": ["depth"]}, "camera": camera,
                "materials": {"m": {"albedo": GREY}},
                "lights": [{"type": "point", "position": [0.0, 0.0, 0.0], "intensity": 4.0,
                            "shadow": {"technique": technique}}],
                "objects": [{"mesh": "sphere", "radius": 2.0, "segments": [128, 64],
                             "material": "m"}]})
    _, d, view = pixel_rays(camera)
    forward = -view.camera_from_world[2, :3]
    np.testing.assert_array_equal(r.alpha, 1.0)
    # The facets lie within 1.2e-3 of the sphere: depth = 2 cos(angle off the view axis).
    np.testing.assert_allclose(r.aovs["depth"], 2.0 * (d @ forward), rtol=1e-3)
    # Irradiance I / r^2 at normal incidence (facets tilt by < 1.5 degrees).
    np.testing.assert_allclose(r.image[..., 0], 0.5 / math.pi * 4.0 / 4.0, rtol=2e-3)


def test_a_plane_seen_exactly_edge_on_covers_nothing():
    # The eye lies in the plane y = 0 of a 2 x 2 floor; the tilted up vector makes the
    # projected line diagonal, through the centre pixel of a 49 x 33 image.
    r = texrender.render(parse_scene({
        "render": {"width": 49, "height": 33, "aovs": ["depth"], "background": [0.1, 0.1, 0.1],
                   "ambient": [1.0, 1.0, 1.0]},
        "camera": {"eye": [0.0, 0.0, 3.0], "look_at": [0.0, 0.0, 0.0], "up": [0.5, 0.875, 0.0]},
        "objects": [{"mesh": "plane"}]}))
    assert np.isfinite(r.image).all()
    np.testing.assert_array_equal(r.alpha, 0.0)
    np.testing.assert_array_equal(r.image, np.float32(0.1))


def test_a_material_no_object_uses_may_name_a_texture():
    # The plan loads only the textures of used materials; an unused one that names a texture
    # once crashed the material tables (KeyError, exit 1). Found by test_properties.py.
    r = render({"render": {"ambient": [1.0, 1.0, 1.0]}, "camera": {},
                "textures": {"t": {"procedural": "checker", "size": [4, 4]}},
                "materials": {"used": {"albedo": GREY},
                              "unused": {"albedo": "t", "bump": {"texture": "t"},
                                         "layers": [{"texture": "t", "blend": "add"}]}},
                "objects": [{"mesh": "sphere", "material": "used"}]})
    covered = r.alpha == 1.0
    assert covered.sum() > 50
    np.testing.assert_allclose(r.image[covered], 0.5, rtol=1e-6)
    assert "textures not used by any object are not loaded: t" in r.warnings


def scaled_scene(s: float, technique: str) -> dict:
    """A floor, a cube, a sphere and a thin decal 1e-3 above the floor, at scale ``s``."""
    return {
        "render": {"aovs": ["shadow", "depth", "albedo"], "ambient": [0.05, 0.05, 0.05]},
        "camera": {"eye": [0.0, 3 * s, 6 * s], "look_at": [0.0, 0.5 * s, 0.0], "fov": 45.0,
                   "near": 0.1 * s, "far": 100 * s},
        "materials": {"m": {"albedo": [0.6, 0.6, 0.6]}, "r": {"albedo": [0.8, 0.3, 0.3]},
                      "decal": {"albedo": [0.1, 0.2, 0.9]}},
        "lights": [{"type": "directional", "direction": [-1.0, -2.0, -0.5], "intensity": 2.0,
                    "shadow": {"technique": technique, "resolution": 1024}}],
        "objects": [
            {"mesh": "plane", "size": [10 * s, 10 * s], "material": "m"},
            {"mesh": "cube", "size": s, "translate": [0.0, 0.5 * s, 0.0],
             "rotate": [0.0, 30.0, 0.0], "material": "r"},
            {"mesh": "sphere", "radius": 0.6 * s, "translate": [1.5 * s, 0.6 * s, 0.5 * s],
             "material": "r"},
            {"mesh": "plane", "size": [s, s], "translate": [-1.8 * s, 1e-3 * s, s],
             "material": "decal"}],
    }


@pytest.fixture(scope="module")
def unit_scale_renders():
    return {t: render(scaled_scene(1.0, t)) for t in ("pcf", "raytraced")}


@pytest.mark.parametrize("technique", ["pcf", "raytraced"])
@pytest.mark.parametrize("scale", [1e-4, 1e4])
def test_scene_at_1e4_and_1e_minus_4_scale_renders_like_scale_1(unit_scale_renders, scale,
                                                               technique):
    ref = unit_scale_renders[technique]
    r = render(scaled_scene(scale, technique))
    # Visibility: the same pixels covered, the same surface in front in each (no
    # z-fighting between the decal and the floor), depth scaled exactly.
    np.testing.assert_array_equal(r.alpha, ref.alpha)
    np.testing.assert_array_equal(r.aovs["albedo"], ref.aovs["albedo"])
    decal = np.all(np.abs(ref.aovs["albedo"] - [0.1, 0.2, 0.9]) < 1e-6, axis=-1)
    assert decal.sum() > 20
    np.testing.assert_allclose(r.aovs["depth"] / scale, ref.aovs["depth"], rtol=2e-6)
    # Shadows: no acne anywhere; a pixel may differ only on a shadow edge of scale 1 (the
    # fitted window's texel grid does not scale exactly).
    vis, ref_vis = r.aovs["shadow"]["light0"], ref.aovs["shadow"]["light0"]
    lit, ref_lit = vis > 0.5, ref_vis > 0.5
    edge = dilate(ref_lit) & dilate(~ref_lit)
    assert ((np.abs(vis - ref_vis) > 0.02) <= edge).all()
    assert (lit != ref_lit).sum() <= 6
    assert 30 < (~ref_lit & (ref.alpha > 0)).sum() < 800  # a real shadow, not all dark
    np.testing.assert_allclose(r.image[~edge], ref.image[~edge], rtol=5e-3, atol=1e-5)


# ====================================================================== lights and shadows ====

def occluder_scene(lights, camera, floor=8.0, occluder_at=(0.0, 1.0, 0.0), aovs=("shadow",)):
    return {"render": {"aovs": list(aovs)}, "camera": camera,
            "materials": {"m": {"albedo": GREY}},
            "lights": lights,
            "objects": [{"mesh": "plane", "size": [floor, floor], "material": "m"},
                        {"mesh": "plane", "size": [1.0, 1.0], "translate": list(occluder_at),
                         "material": "m"}]}


OBLIQUE = {"eye": [0.0, 4.0, 4.0], "look_at": [0.0, 0.0, 0.0], "fov": 50.0}


def floor_shadow_straight_down(camera):
    """Pixels that see the floor where the unit square at y = 1 above it is straight up."""
    o, d, _ = pixel_rays(camera)
    t_floor = -o[..., 1] / d[..., 1]
    t_square = (1.0 - o[..., 1]) / d[..., 1]
    p, q = o + t_floor[..., None] * d, o + t_square[..., None] * d
    sees_square = (np.abs(q[..., 0]) <= 0.5) & (np.abs(q[..., 2]) <= 0.5)
    under = (np.abs(p[..., 0]) <= 0.5) & (np.abs(p[..., 2]) <= 0.5)
    return under & ~sees_square, sees_square


@pytest.mark.parametrize("technique", ["pcf", "hard", "vsm", "raytraced"])
@pytest.mark.parametrize("direction", [[0.0, -1.0, 0.0], [1e-9, -1.0, 0.0]])
def test_light_direction_parallel_to_the_up_vector(technique, direction):
    # The light travels along -y, parallel to the shadow camera's default up vector; the
    # camera looks straight down with up = +y (parallel too) in the second render.
    r = render(occluder_scene([{"type": "directional", "direction": direction,
                                "shadow": {"technique": technique, "resolution": 512}}],
                              OBLIQUE))
    shadow, sees_square = floor_shadow_straight_down(OBLIQUE)
    got = (r.aovs["shadow"]["light0"] < 0.5) & (r.alpha > 0)  # not the background
    assert_mask_within_a_pixel(got & ~sees_square, shadow)
    top = render(occluder_scene([{"type": "directional", "direction": direction,
                                  "shadow": {"technique": technique, "resolution": 512}}],
                                {**TOP_DOWN, "up": [0.0, 1.0, 0.0]}))
    np.testing.assert_allclose(top.image, 0.5 / math.pi, rtol=1e-5)  # floor and square lit
    np.testing.assert_array_equal(top.aovs["shadow"]["light0"], 1.0)


@pytest.mark.parametrize("technique", ["pcf", "hard", "vsm", "raytraced"])
def test_point_light_inside_a_closed_object_lights_nothing_outside_it(technique):
    r = render({"render": {"ambient": [0.1, 0.1, 0.1], "aovs": ["shadow"]},
                "camera": {"eye": [0.0, 4.0, 8.0], "look_at": [0.0, 0.5, 0.0], "fov": 50.0},
                "materials": {"m": {"albedo": GREY}},
                "lights": [{"type": "point", "position": [0.0, 1.0, 0.0], "intensity": 50.0,
                            "shadow": {"technique": technique, "resolution": 512}}],
                "objects": [{"mesh": "sphere", "radius": 0.5, "translate": [0.0, 1.0, 0.0],
                             "material": "m"},
                            {"mesh": "plane", "size": [10.0, 10.0], "material": "m"}]})
    covered = r.alpha > 0
    assert covered.sum() > 0.5 * W * H
    # Only the ambient term: 0.1 x 0.5 on every surface, not a single texel of leaked light.
    np.testing.assert_allclose(r.image[covered], 0.05, rtol=1e-6)
    np.testing.assert_array_equal(r.image[~covered], 0.0)
    np.testing.assert_array_equal(r.aovs["shadow"]["light0"], 0.0)


@pytest.mark.parametrize("height", [0.0, 1e-3])
def test_point_light_on_a_surface(height):
    # Light on (or just above) the floor: E = I h / d^3 on the floor, 0 when h = 0; the pixel
    # nearest the light stays finite.
    r = render({"render": {"aovs": ["shadow"]}, "camera": TOP_DOWN,
                "materials": {"m": {"albedo": GREY}},
                "lights": [{"type": "point", "position": [0.0, height, 0.0], "intensity": 1.0,
                            "shadow": {"technique": t, "resolution": 512}}
                           for t in ("pcf", "raytraced")],
                "objects": [{"mesh": "plane", "size": [4.0, 4.0], "material": "m"},
                            {"mesh": "sphere", "radius": 0.3, "translate": [1.0, 0.3, 0.0],
                             "material": "m"}]})
    x, z = top_down_xz()
    sphere = (x - 1.0) ** 2 + z ** 2 < 0.3 ** 2
    floor = ~dilate(sphere)
    d2 = x * x + z * z + height * height
    expected = 2 * 0.5 / math.pi * height / d2 ** 1.5  # two lights
    np.testing.assert_allclose(r.image[floor][:, 0], expected[floor], rtol=2e-4, atol=1e-9)
    # The sphere seen from above: its point under each pixel, lit as I cos / d^2 where it
    # faces the light, black where it faces away.
    y = 0.3 + np.sqrt(np.maximum(0.09 - (x - 1.0) ** 2 - z ** 2, 0.0))
    to_light = np.stack([-x, height - y, -z], axis=-1)
    dist = np.linalg.norm(to_light, axis=-1)
    normal = np.stack([x - 1.0, y - 0.3, z], axis=-1) / 0.3
    cos = (normal * to_light).sum(-1) / dist
    sphere_in = interior(sphere)
    lit, unlit = sphere_in & (cos > 0.1), sphere_in & (cos < -0.1)
    assert lit.sum() >= 3 and unlit.sum() >= 10
    np.testing.assert_allclose(r.image[lit][:, 0], (2 * 0.5 / math.pi * cos / dist ** 2)[lit],
                               rtol=0.05)
    np.testing.assert_array_equal(r.image[unlit], 0.0)


def grazing(technique, angle):
    a = math.radians(angle)
    return render({"render": {"aovs": ["shadow"]}, "camera": TOP_DOWN,
                   "materials": {"m": {"albedo": GREY}},
                   "lights": [{"type": "directional", "direction": [math.sin(a), -math.cos(a),
                                                                     0.0],
                               "shadow": {"technique": technique}}],
                   "objects": [{"mesh": "plane", "size": [8.0, 8.0], "material": "m"}]})


@pytest.mark.parametrize("technique, angle", [
    *[(t, a) for t in ("hard", "pcf", "vsm", "pcss", "raytraced") for a in (85.0, 88.0)],
    ("hard", 89.9), ("pcss", 89.9), ("raytraced", 89.9), ("vsm", 89.0),
    ("pcf", 89.0), ("pcf", 89.9),
])
def test_light_at_grazing_angle_never_shadows_a_bare_floor(technique, angle):
    r = grazing(technique, angle)
    np.testing.assert_array_equal(r.aovs["shadow"]["light0"], 1.0)
    np.testing.assert_allclose(r.image, 0.5 / math.pi * math.cos(math.radians(angle)),
                               rtol=1e-4)


@pytest.mark.parametrize("technique", ["pcf", "hard", "vsm", "pcss", "raytraced"])
def test_casters_outside_the_view_still_cast_their_shadow(technique):
    # The square floats at x = -2.8, outside the view (x in [-1.5, 1.5]); the light travels
    # along (1, -1, 0), so its shadow lands 1 unit further: x in [-2.3, -1.3], z in [-0.5, 0.5].
    r = render(occluder_scene([{"type": "directional", "direction": [1.0, -1.0, 0.0],
                                "shadow": {"technique": technique, "resolution": 1024}}],
                              TOP_DOWN, occluder_at=(-2.8, 1.0, 0.0)))
    x, z = top_down_xz()
    expected = (np.abs(x + 1.8) <= 0.5) & (np.abs(z) <= 0.5)
    assert_mask_within_a_pixel(r.aovs["shadow"]["light0"] < 0.5, expected)


@pytest.mark.parametrize("floor", [8.0, 1e5, 1e6, 1e7])
def test_shadow_camera_fitted_to_a_huge_scene_keeps_a_sharp_shadow(floor):
    camera = {**TOP_DOWN, "eye": [1.0, 5.0, 0.0], "look_at": [1.0, 0.0, 0.0]}
    r = render(occluder_scene([{"type": "directional", "direction": [1.0, -1.0, 0.0]}],
                              camera, floor=floor))
    x, z = top_down_xz()
    x = x + 1.0
    floor_seen = x > 0.55  # where the camera sees the floor, not the square's top
    expected = (np.abs(x - 1.0) <= 0.5) & (np.abs(z) <= 0.5) & floor_seen
    got = (r.aovs["shadow"]["light0"] < 0.5) & floor_seen
    assert_mask_within_a_pixel(got, expected)
    # The window is fitted to what the camera sees, not to the floor.
    assert r.stats["shadow_cameras"]["light0"]["scale"] < 2.0


def test_shadow_camera_fitted_to_an_empty_scene_or_nothing_visible():
    lights = [{"type": "directional"}, {"type": "point"},
              {"type": "spot", "shadow": {"technique": "raytraced"}}]
    for objects in ([], [{"mesh": "sphere", "translate": [100.0, 0.0, 0.0]}]):
        r = render({"render": {"background": [0.1, 0.2, 0.3], "aovs": ["shadow", "depth"]},
                    "camera": {}, "lights": lights, "objects": objects})
        np.testing.assert_array_equal(r.image, np.broadcast_to(np.float32([0.1, 0.2, 0.3]),
                                                               (H, W, 3)))
        np.testing.assert_array_equal(r.alpha, 0.0)
        assert set(r.stats["shadows"].values()) == {"skipped: nothing visible to shade"}


# ===================================================================== textures and maps ====

def textured_floor(texture, binding="t", camera=None, aovs=("uv", "mip_level")):
    return render({"render": {"ambient": [1.0, 1.0, 1.0], "aovs": list(aovs)},
                   "camera": camera or TOP_DOWN, "textures": {"t": texture},
                   "materials": {"m": {"albedo": binding}},
                   "objects": [{"mesh": "plane", "size": [4.0, 4.0], "material": "m"}]})


FILTERS = ["nearest", "bilinear", "trilinear", "anisotropic", "sat"]


def bilinear_reference(texels, u, v):
    """Bilinear lookup with repeat wrap; texel (i, j) is centred at ((i + .5) / W,
    1 - (j + .5) / H)."""
    h, w = texels.shape[:2]
    x = np.asarray(u, np.float64) * w - 0.5
    y = (1.0 - np.asarray(v, np.float64)) * h - 0.5
    i0, j0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - i0)[..., None], (y - j0)[..., None]
    i0, i1, j0, j1 = i0 % w, (i0 + 1) % w, j0 % h, (j0 + 1) % h
    top = texels[j0, i0] * (1 - fx) + texels[j0, i1] * fx
    bottom = texels[j1, i0] * (1 - fx) + texels[j1, i1] * fx
    return top * (1 - fy) + bottom * fy


@pytest.mark.parametrize("filt", FILTERS)
def test_1x1_texture_is_its_colour_under_every_filter(tmp_path, filt):
    path = write_float_exr(tmp_path / "one.exr", [[[0.25, 0.5, 0.75]]])
    r = textured_floor({"file": path, "filter": filt})
    covered = r.alpha > 0
    np.testing.assert_allclose(r.image[covered], [[0.25, 0.5, 0.75]] * covered.sum(), atol=1e-6)
    assert (r.aovs["mip_level"] == 0.0).all()  # a 1x1 texture has one level


@pytest.fixture(scope="module")
def npot(tmp_path_factory):
    texels = np.random.default_rng(1).random((23, 37, 3)).astype(np.float32)
    return write_float_exr(tmp_path_factory.mktemp("npot") / "npot.exr", texels), texels


@pytest.mark.parametrize("filt", FILTERS)
def test_non_power_of_two_texture(npot, filt):
    path, texels = npot
    r = textured_floor({"file": path, "filter": filt})
    u, v = r.aovs["uv"][..., 0], r.aovs["uv"][..., 1]
    if filt == "nearest":
        i = np.floor(u * 37).astype(int) % 37
        j = np.floor((1.0 - v) * 23).astype(int) % 23
        np.testing.assert_array_equal(r.image, texels[j, i])
    elif filt in ("bilinear", "trilinear", "sat"):
        # 16 pixels and 9.25 texels per world unit: magnified, so trilinear and the summed-
        # area box read level 0 bilinearly too.
        assert (r.aovs["mip_level"] == 0.0).all()
        np.testing.assert_allclose(r.image, bilinear_reference(texels, u, v), atol=2e-5)
    else:  # anisotropic probes spread along the footprint: a blend of nearby texels
        assert texels.min() <= r.image.min() and r.image.max() <= texels.max()
        np.testing.assert_allclose(r.image, bilinear_reference(texels, u, v), atol=0.15)


@pytest.mark.parametrize("filt", ["trilinear", "anisotropic", "sat"])
def test_extreme_minification_averages_the_texture(filt):
    # 256 x 256 checks, each seen 1000 times per pixel: every pixel is the mean, 0.5.
    r = textured_floor({"procedural": "checker", "size": [512, 512], "checks": [256, 256],
                        "colors": [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]], "filter": filt},
                       binding={"texture": "t", "scale": [1000.0, 1000.0]})
    covered = r.alpha > 0
    np.testing.assert_allclose(r.image[covered], 0.5, atol=2e-3)
    assert r.aovs["mip_level"][covered].min() >= 9.0  # the 1 x 1 level of 512


@pytest.mark.parametrize("filt", FILTERS)
def test_extreme_magnification_is_exact_texels_or_their_bilinear_blend(tmp_path, filt):
    texels = np.array([[[1, 0, 0], [0, 1, 0]], [[0, 0, 1], [1, 1, 1]]], np.float32)
    path = write_float_exr(tmp_path / "two.exr", texels)
    # 0.01 world units in view: a texel of the 2 x 2 map covers ~9600 pixels.
    camera = {**TOP_DOWN, "eye": [0.5, 5.0, -0.5], "look_at": [0.5, 0.0, -0.5],
              "view_height": 0.01}
    r = textured_floor({"file": path, "filter": filt}, camera=camera)
    u, v = r.aovs["uv"][..., 0], r.aovs["uv"][..., 1]
    if filt == "nearest":
        np.testing.assert_array_equal(r.image, np.broadcast_to([0.0, 1.0, 0.0], (H, W, 3)))
    else:
        # uv (0.625, 0.625): 3/4 of the way from red/blue to green/white, blend ~(.375, .75, .25)
        np.testing.assert_allclose(r.image, bilinear_reference(texels, u, v), atol=1e-5)
        np.testing.assert_allclose(r.image.mean(axis=(0, 1)), [0.375, 0.75, 0.25], atol=2e-3)
    assert (r.aovs["mip_level"] == 0.0).all()


@pytest.mark.parametrize("filt", ["nearest", "trilinear", "anisotropic", "sat"])
@pytest.mark.parametrize("wrap", ["repeat", "mirror", "clamp"])
def test_uv_far_outside_the_unit_square(npot, filt, wrap):
    path, texels = npot
    base = textured_floor({"file": path, "filter": filt, "wrap": wrap})
    for offset in (1e3, 1e6, 1e9, 1e30):
        r = textured_floor({"file": path, "filter": filt, "wrap": wrap},
                           binding={"texture": "t", "offset": [offset, -offset]})
        assert texels.min() - 1e-6 <= r.image.min() and r.image.max() <= texels.max() + 1e-6
        if wrap == "clamp":  # far right / below the map: its bottom-right texel's colour
            np.testing.assert_allclose(r.image, np.broadcast_to(texels[-1, -1], (H, W, 3)),
                                       atol=1e-6)
    if wrap != "clamp":
        # An even integer shift of 1e3 is the same texture (float32 keeps 6e-5 of u there).
        r = textured_floor({"file": path, "filter": filt, "wrap": wrap},
                           binding={"texture": "t", "offset": [1000.0, -1000.0]})
        same = np.all(np.abs(r.image - base.image) < 1e-3, axis=-1)
        assert same.mean() >= 0.97


def environment(path, mapping, camera, **extra):
    return {"render": {"aovs": ["reflection"]}, "camera": camera,
            "environment": {"file": path, "mapping": mapping}, **extra}


@pytest.fixture(scope="module")
def direction_maps(tmp_path_factory):
    """Lat-long, cube (hcross) and sphere maps whose texels are 0.5 + 0.5 * their direction."""
    d = tmp_path_factory.mktemp("env")
    h, w = 64, 128
    j, i = np.mgrid[0:h, 0:w]
    ll = envmaps.latlong_direction(((i + 0.5) / w).ravel(), (1 - (j + 0.5) / h).ravel())
    n = 32
    t, s = np.mgrid[0:n, 0:n]
    cells = {2: (1, 0), 1: (0, 1), 4: (1, 1), 0: (2, 1), 5: (3, 1), 3: (1, 2)}
    cross = np.zeros((3 * n, 4 * n, 3))
    for face, (cx, cy) in cells.items():
        dirs = envmaps.cube_direction(np.full(n * n, face), ((s + 0.5) / n).ravel(),
                                      ((t + 0.5) / n).ravel())
        cross[cy * n:(cy + 1) * n, cx * n:(cx + 1) * n] = 0.5 + 0.5 * dirs.reshape(n, n, 3)
    return {"latlong": write_float_exr(d / "ll.exr", 0.5 + 0.5 * ll.reshape(h, w, 3)),
            "cube": write_float_exr(d / "cube.exr", cross)}


@pytest.mark.parametrize("mapping, look, tol", [
    ("latlong", (0.0, 1.0, 0.0), 1e-3),      # the north pole in the middle of the view
    ("latlong", (0.0, -1.0, 0.0), 1e-3),     # the south pole
    ("latlong", (0.001, 1.0, 0.0), 1e-3),    # just off the pole
    ("latlong", (0.0, 0.0, -1.0), 1e-3),     # the seam (lon = +-180 degrees) down the middle
    ("latlong", (0.0, 0.3, -1.0), 1e-3),     # the seam and towards the pole
    ("cube", (1.0, 1.0, 1.0), 2e-3),         # a corner where three faces meet
    ("cube", (-1.0, -1.0, -1.0), 2e-3),      # the opposite corner
    ("cube", (1.0, 0.0, 1.0), 2e-3),         # an edge between two faces
    ("cube", (0.0, 1.0, -1.0), 2e-3),        # the +Y / -Z edge
])
def test_environment_poles_seams_edges_and_corners(direction_maps, mapping, look, tol):
    up = (0.0, 0.0, -1.0) if abs(look[1]) > 0.9 else (0.0, 1.0, 0.0)
    camera = {"eye": [0.0, 0.0, 0.0], "look_at": list(look), "up": list(up), "fov": 60.0}
    r = render(environment(direction_maps[mapping], mapping, camera))
    _, d, _ = pixel_rays(camera)
    np.testing.assert_allclose(r.image, 0.5 + 0.5 * d, atol=tol)


@pytest.fixture(scope="module")
def sphere_map(tmp_path_factory):
    """A sphere map: red inside rho < 1/2 (directions within 60 degrees of the eye), blue
    outside it, to the rim, which is the singular direction straight away from the eye."""
    n = 64
    t, s = np.mgrid[0:n, 0:n]
    rho = np.hypot(2 * (s + 0.5) / n - 1, 2 * (t + 0.5) / n - 1)
    img = np.where((rho < 0.5)[..., None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    return write_float_exr(tmp_path_factory.mktemp("sphere") / "sphere.exr", img)


def test_sphere_map_singularity_in_the_background(sphere_map):
    # 49 x 33 pixels looking down -z: the centre pixel's ray is the singular direction
    # (0, 0, -1) itself, and every background direction is within 45 degrees of it.
    r = texrender.render(parse_scene({
        "render": {"width": 49, "height": 33},
        "camera": {"eye": [0.0, 0.0, 6.0], "look_at": [0.0, 0.0, 0.0], "fov": 60.0},
        "environment": {"file": sphere_map, "mapping": "sphere"}}))
    assert np.isfinite(r.image).all()
    np.testing.assert_allclose(r.image[16, 24], [0.0, 0.0, 1.0], atol=1e-6)
    # Around it, the filter (whose cone grows without bound in map space there) may blend in
    # a trace of the red disc from a coarse level: 0.15 % at most.
    np.testing.assert_allclose(r.image, np.broadcast_to([0.0, 0.0, 1.0], (33, 49, 3)),
                               atol=2e-3)


def test_sphere_map_singularity_on_a_mirror_silhouette(sphere_map):
    # A mirror ball: its centre reflects back to the eye (red); towards its silhouette the
    # reflections approach the singular direction (blue), finite and without a seam.
    camera = {"eye": [0.0, 0.0, 6.0], "look_at": [0.0, 0.0, 0.0], "fov": 60.0}
    r = render(environment(sphere_map, "sphere", camera, materials={"m": {
        "albedo": [0.0, 0.0, 0.0], "reflect": {}}}, objects=[{"mesh": "sphere",
                                                              "radius": 1.5,
                                                              "segments": [96, 48],
                                                              "material": "m"}]))
    ball = r.alpha == 1.0
    assert 150 < ball.sum() < 300  # ~ pi 7.7^2 pixels
    np.testing.assert_allclose(r.image[~ball], [[0.0, 0.0, 1.0]] * (~ball).sum(), atol=1e-6)
    np.testing.assert_allclose(r.image[H // 2, W // 2], [1.0, 0.0, 0.0], atol=1e-6)
    # The two outer rings of pixels (normals beyond ~50 degrees off the view) reflect to more
    # than 100 degrees from the eye: blue, up to what the cone filter blends in from the red
    # disc (the footprint there spans tens of degrees of reflected directions).
    silhouette = ball & ~interior(interior(ball))
    assert silhouette.sum() > 40
    assert (r.image[silhouette][:, 2] > 0.75).all() and (r.image[silhouette][:, 0] < 0.25).all()
    assert 0.0 <= r.image.min() and r.image.max() <= 1.0 + 1e-6


def bumped_sphere(material, textures, aovs=("normal_perturbed", "normal_geometric", "normal",
                                              "tangent")):
    return render({"render": {"aovs": list(aovs)},
                   "camera": {"eye": [0.0, 3.0, 3.0], "look_at": [0.0, 0.0, 0.0], "fov": 50.0},
                   "textures": textures, "materials": {"m": {"albedo": GREY, **material}},
                   "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.2],
                               "shadow": {"technique": "none"}}],
                   "objects": [{"mesh": "sphere", "material": "m"}]})


@pytest.fixture(scope="module")
def plain_sphere():
    return bumped_sphere({}, {})


def normal_map(tmp_path, value):
    return {"n": {"file": write_float_exr(tmp_path / "n.exr", np.broadcast_to(value, (4, 4, 3))),
                  "colorspace": "linear"}}


def test_flat_normal_map_is_no_normal_map(tmp_path, plain_sphere):
    r = bumped_sphere({"normal_map": {"texture": "n"}}, normal_map(tmp_path, [0.5, 0.5, 1.0]))
    np.testing.assert_allclose(r.image, plain_sphere.image, atol=1e-6)


def test_zero_length_normal_map_texels_fall_back_to_the_unperturbed_normal(tmp_path,
                                                                          plain_sphere):
    r = bumped_sphere({"normal_map": {"texture": "n"}}, normal_map(tmp_path, [0.5, 0.5, 0.5]))
    np.testing.assert_allclose(r.image, plain_sphere.image, atol=1e-6)


def test_nan_normal_map_texels_give_unit_normals_and_finite_light(tmp_path, plain_sphere):
    texels = np.full((4, 4, 3), np.nan, np.float32)
    texels[0, 0] = [0.5, 0.5, 1.0]
    r = bumped_sphere({"normal_map": {"texture": "n"}},
                      {"n": {"file": write_float_exr(tmp_path / "n.exr", texels),
                             "colorspace": "linear"}})
    covered = r.alpha > 0
    n = r.aovs["normal_perturbed"][covered]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    assert 0.0 <= r.image.min() and r.image.max() <= 0.5 / math.pi + 1e-6
    np.testing.assert_array_equal(covered, plain_sphere.alpha > 0)


DEGENERATE_UV = {
    "all uvs equal": "vt 0.5 0.5\nf 1/1 3/1 2/1\nf 1/1 4/1 3/1\n",
    "collinear uvs": "vt 0 0\nvt 1 1\nvt 2 2\nvt 3 3\nf 1/1 3/3 2/2\nf 1/1 4/4 3/3\n",
}


@pytest.mark.parametrize("uvs", list(DEGENERATE_UV))
def test_degenerate_tangent_frames(tmp_path, uvs):
    path = mesh_file(tmp_path, "deg.obj", QUAD + DEGENERATE_UV[uvs])
    textures = {"h": {"procedural": "checker", "size": [8, 8]}, **normal_map(tmp_path,
                                                                               [0.5, 0.5, 1.0])}

    def quad(material):
        return render({"render": {"aovs": ["tangent", "normal_perturbed"]}, "camera": OBLIQUE,
                       "textures": textures, "materials": {"m": {"albedo": GREY, **material}},
                       "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.2]}],
                       "objects": [{"file": path, "material": "m"}]})

    flat = quad({})
    covered = flat.alpha > 0
    assert covered.sum() > 100
    for material in ({"normal_map": {"texture": "n"}}, {"bump": {"texture": "h", "scale": 0.5}}):
        r = quad(material)
        np.testing.assert_array_equal(r.alpha, flat.alpha)
        t = r.aovs["tangent"][covered]
        n = r.aovs["normal_perturbed"][covered]
        np.testing.assert_allclose(np.linalg.norm(t, axis=-1), 1.0, atol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
        np.testing.assert_allclose(np.abs(t[:, 1]), 0.0, atol=1e-6)  # in the floor's plane
        assert 0.0 <= r.image.min() and r.image.max() <= 0.5 / math.pi * 1.0 + 1e-6
        if "normal_map" in material or uvs == "all uvs equal":
            # A flat map, or a height that cannot vary: the image of the plain quad.
            np.testing.assert_allclose(r.image, flat.image, atol=1e-6)


@pytest.mark.parametrize("scale", [1.0, 100.0, 1e6])
def test_bump_scales_large_enough_to_flip_normals(scale):
    # Straight down at a bumped floor: a perturbed normal facing away from the viewer (+y)
    # is reflected back, so n.y >= 0; every normal is unit and no pixel exceeds what a
    # surface facing the light reflects.
    r = render({"render": {"aovs": ["normal_perturbed"]}, "camera": TOP_DOWN,
                "textures": {"h": {"procedural": "checker", "size": [64, 64], "checks": [8, 8],
                                   "colors": [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]}},
                "materials": {"m": {"albedo": GREY, "bump": {"texture": "h",
                                                             "scale": scale}}},
                "lights": [{"type": "directional", "direction": [-0.5, -1.0, -0.2],
                            "shadow": {"technique": "none"}}],
                "objects": [{"mesh": "plane", "size": [4.0, 4.0], "material": "m"}]})
    n = r.aovs["normal_perturbed"][r.alpha > 0]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    assert (n[:, 1] >= -1e-6).all()
    assert 0.0 <= r.image.min() and r.image.max() <= 0.5 / math.pi + 1e-6
    flat = np.abs(n[:, 1] - 1.0) < 1e-6  # inside a check the height is constant
    assert 0.3 < flat.mean() < 1.0
    if scale >= 100.0:
        assert (n[:, 1] < 0.5).sum() > 10  # the check edges really tilt
