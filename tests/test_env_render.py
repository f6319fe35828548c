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


def scene(env, material, camera=None, objects=None, aovs=()):
    return parse_scene({
        "render": {"width": 64, "height": 64, "aovs": list(aovs)},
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
