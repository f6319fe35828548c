"""Environment maps in the renderer: mirrors, background, SH ambient, the reflection AOV."""

import numpy as np
import OpenImageIO as oiio

import texrender
from texrender.scene import parse_scene

C = np.array([0.3, 0.6, 0.9], dtype=np.float32)


def constant_latlong(path, colour=C):
    pixels = np.broadcast_to(colour, (32, 64, 3)).astype(np.float32)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(64, 32, 3, oiio.FLOAT))
    out.write_image(np.ascontiguousarray(pixels))
    out.close()
    return str(path)


def scene(env, material, camera=None, objects=None, aovs=(), samples=1):
    return parse_scene({
        "render": {"width": 64, "height": 64, "aovs": list(aovs), "samples": samples},
        "camera": camera or {"eye": [0.0, 0.0, 4.0], "look_at": [0.0, 0.0, 0.0], "fov": 40.0},
        "environment": env,
        "materials": {"m": material},
        "objects": objects or [{"mesh": "sphere", "segments": [48, 24], "material": "m"}],
    })


def test_mirror_sphere_in_a_constant_environment_is_that_constant(tmp_path):
    env = {"file": constant_latlong(tmp_path / "c.exr")}
    result = texrender.render(scene(env, {"albedo": [0.0, 0.0, 0.0],
                                          "reflect": {"strength": 1.0}}))
    covered = result.alpha == 1.0
    assert covered.sum() > 500
    np.testing.assert_allclose(result.image[covered], np.broadcast_to(C, (covered.sum(), 3)),
                               rtol=1e-5)
    # The background shows the environment too.
    np.testing.assert_allclose(result.image[result.alpha == 0], np.broadcast_to(
        C, ((result.alpha == 0).sum(), 3)), rtol=1e-5)


def test_background_is_the_filtered_environment_through_each_pixel_centre():
    """The visible background (looked up in the rows' deferred batch) is env_lookup of the
    camera ray through each pixel centre, with the cone of one pixel's angle |d'| / |d|;
    pixels a mirror sphere covers in part blend both by coverage."""
    from texrender.camera import camera_view
    from texrender.shading import envmap as em

    env = {"file": "scenes/assets/env/courtyard.exr"}
    sc = scene(env, {"albedo": [0.0, 0.0, 0.0], "reflect": {"strength": 1.0}}, samples=4)
    result = texrender.render(sc)
    rays = camera_view(sc.camera, 64, 64).rays
    py, px = np.mgrid[0:64, 0:64] + 0.5
    d = rays[3] + px[..., None] * rays[4] + py[..., None] * rays[5]
    cone = np.linalg.norm(rays[4]) / np.linalg.norm(d, axis=-1)
    built = em.build_envmap(env["file"])
    expect = np.zeros((64 * 64, 3), np.float32)
    em.env_lookup_many(built.data, built.info, d.reshape(-1, 3).astype(np.float32),
                       cone.reshape(-1).astype(np.float32), expect)
    expect = expect.reshape(64, 64, 3)
    empty = result.alpha == 0.0
    assert empty.sum() > 2000
    np.testing.assert_array_equal(result.image[empty], expect[empty])
    edge = (result.alpha > 0.0) & (result.alpha < 1.0)
    assert edge.sum() > 20
    # At least the uncovered part of an edge pixel is the background: no pixel is darker.
    rest = (1.0 - result.alpha[edge])[:, None]
    assert (result.image[edge] >= rest * expect[edge] * (1.0 - 1e-5)).all()


def test_rough_and_fresnel_reflections_of_a_constant_stay_constant(tmp_path):
    env = {"file": constant_latlong(tmp_path / "c.exr"), "visible": False}
    result = texrender.render(scene(env, {"albedo": [0.0, 0.0, 0.0], "reflect": {
        "strength": 1.0, "roughness": 0.6}}))
    covered = result.alpha == 1.0
    np.testing.assert_allclose(result.image[covered], np.broadcast_to(C, (covered.sum(), 3)),
                               rtol=1e-4)
    assert (result.image[result.alpha == 0] == 0).all()  # not visible: background colour
    fres = texrender.render(scene(env, {"albedo": [0.0, 0.0, 0.0], "reflect": {
        "strength": 1.0, "fresnel": "schlick", "ior": 1.5}}))
    centre = fres.image[32, 32]  # head-on: F0 = 0.04
    np.testing.assert_allclose(centre, 0.04 * C, rtol=2e-2)


def test_sh_ambient_of_a_constant_environment_is_albedo_times_it(tmp_path):
    env = {"file": constant_latlong(tmp_path / "c.exr"), "ambient": 1.0, "visible": False}
    result = texrender.render(scene(env, {"albedo": [0.5, 0.5, 0.5]}))
    covered = result.alpha == 1.0
    np.testing.assert_allclose(result.image[covered], np.broadcast_to(0.5 * C, (covered.sum(), 3)),
                               rtol=2e-3)


def test_reflection_aov_is_the_reflected_view_vector(tmp_path):
    env = {"file": constant_latlong(tmp_path / "c.exr")}
    cam = {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
           "up": [0.0, 0.0, -1.0], "view_height": 1.0}
    tilted = [{"mesh": "plane", "size": [4.0, 4.0], "rotate": [0.0, 0.0, 30.0],
               "material": "m"}]
    result = texrender.render(scene(env, {"reflect": {}}, camera=cam, objects=tilted,
                                    aovs=["reflection"]))
    n = np.array([-np.sin(np.radians(30)), np.cos(np.radians(30)), 0.0])
    v = np.array([0.0, 1.0, 0.0])
    r = 2 * n.dot(v) * n - v
    np.testing.assert_allclose(result.aovs["reflection"], np.broadcast_to(r, (64, 64, 3)),
                               atol=1e-5)


def test_reflection_aov_needs_no_environment():
    """Reflection vectors are a geometric AOV: a scene without [environment] shows them too."""
    cam = {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
           "up": [0.0, 0.0, -1.0], "view_height": 1.0}
    result = texrender.render(parse_scene({
        "render": {"width": 16, "height": 16, "aovs": ["reflection"]},
        "camera": cam,
        "objects": [{"mesh": "plane", "size": [4.0, 4.0], "rotate": [0.0, 0.0, 30.0]}]}))
    n = np.array([-np.sin(np.radians(30)), np.cos(np.radians(30)), 0.0])
    v = np.array([0.0, 1.0, 0.0])
    r = 2 * n.dot(v) * n - v
    np.testing.assert_allclose(result.aovs["reflection"], np.broadcast_to(r, (16, 16, 3)),
                               atol=1e-5)


def test_stats_count_the_environment_memory(tmp_path):
    env = {"file": constant_latlong(tmp_path / "c.exr")}
    with_env = texrender.render(scene(env, {"reflect": {}})).stats["memory"]
    without = texrender.render(parse_scene({"render": {"width": 8, "height": 8}, "camera": {},
                                            "objects": [{"mesh": "sphere"}]})).stats["memory"]
    assert with_env["environment_bytes"] > 0 and without["environment_bytes"] == 0
