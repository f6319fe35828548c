"""Property-based tests over random valid scenes (hypothesis): every image finite, every AOV in
its documented range (texrender/output/aovs.py), the same bits with 1 and 2 threads.

Scenes are tiny (at most 24 x 16 pixels, shadow maps of at most 256 texels) so that each
example renders in milliseconds. The examples are derandomized: CI sees the same scenes on
every run, and a failure prints the scene dict to reproduce it.
"""

from __future__ import annotations

import math

import numpy as np
import OpenImageIO as oiio
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import texrender
from texrender.scene import parse_scene
from texrender.scene.model import MESH_TYPES, SHADING_MODES, SHADOW_TECHNIQUES

AOVS = ["depth", "normal", "uv", "uv1", "albedo", "mip_level", "shadow", "shadow_test",
        "normal_perturbed", "normal_geometric", "height", "tangent", "reflection",
        "shading_rate"]
UNIT_VECTOR_AOVS = ("normal", "normal_perturbed", "normal_geometric", "tangent", "reflection")
SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Off-axis: a camera exactly in the plane of a triangle hits the edge-on raster bug reported
# in test_hard_cases.py::test_a_plane_seen_exactly_edge_on_covers_nothing; drawn eyes are
# shifted by this so simple drawn values (0, 2, ...) do not put the eye in an axis plane.
EYE_SHIFT = (0.0123, 0.0171, 0.0137)

unit = st.floats(0.0, 1.0)
rgb = st.lists(unit, min_size=3, max_size=3)
coord = st.floats(-3.0, 3.0)
vec3 = st.lists(coord, min_size=3, max_size=3)


@st.composite
def nonzero_vec3(draw):
    v = draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
    if sum(c * c for c in v) < 1e-6:
        v = [0.0, -1.0, 0.0]
    return v


@st.composite
def texture(draw):
    return {"procedural": "checker",
            "size": draw(st.lists(st.integers(1, 64), min_size=2, max_size=2)),
            "checks": draw(st.lists(st.integers(1, 16), min_size=2, max_size=2)),
            "colors": [draw(rgb), draw(rgb)],
            "filter": draw(st.sampled_from(["nearest", "bilinear", "trilinear", "anisotropic",
                                            "sat"])),
            "wrap": draw(st.sampled_from(["repeat", "clamp", "mirror"])),
            "lod_bias": draw(st.floats(-2.0, 2.0))}


@st.composite
def binding(draw, name):
    return {"texture": name,
            "scale": draw(st.lists(st.floats(0.01, 100.0), min_size=2, max_size=2)),
            "offset": draw(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2)),
            "rotate": draw(st.floats(-360.0, 360.0))}


@st.composite
def material(draw):
    m = {}
    kind = draw(st.sampled_from(["rgb", "name", "binding"]))
    m["albedo"] = draw(rgb) if kind == "rgb" else ("t0" if kind == "name" else
                                                  draw(binding("t0")))
    if draw(st.booleans()):
        m["specular"] = draw(rgb)
        m["shininess"] = draw(st.floats(0.0, 500.0))
    extra = draw(st.sampled_from(["none", "bump", "normal_map", "layer", "reflect"]))
    if extra == "bump":
        m["bump"] = {"texture": "t1", "scale": draw(st.floats(-10.0, 10.0))}
    elif extra == "normal_map":
        m["normal_map"] = {"texture": "t1", "strength": draw(st.floats(0.0, 5.0)),
                           "convention": draw(st.sampled_from(["opengl", "directx"]))}
    elif extra == "layer":
        m["layers"] = [{"texture": "t1", "blend": draw(st.sampled_from(
            ["mix", "multiply", "add", "screen"])), "factor": draw(unit)}]
    elif extra == "reflect":
        m["reflect"] = {"strength": draw(unit), "roughness": draw(unit)}
    return m


@st.composite
def light(draw):
    kind = draw(st.sampled_from(["directional", "point", "spot"]))
    out = {"type": kind, "intensity": draw(st.floats(0.0, 20.0)), "color": draw(rgb),
           "shadow": {"technique": draw(st.sampled_from(SHADOW_TECHNIQUES)),
                      "resolution": draw(st.sampled_from([16, 64, 256])),
                      "kernel": draw(st.sampled_from([1, 3, 5])),
                      "light_size": draw(st.floats(0.0, 0.5))}}
    if kind != "point":
        out["direction"] = draw(nonzero_vec3())
    if kind != "directional":
        out["position"] = draw(st.lists(st.floats(-6.0, 6.0), min_size=3, max_size=3))
    if kind == "spot":
        out["cone_angle"] = draw(st.floats(1.0, 90.0))
        out["cone_softness"] = draw(unit)
    return out


@st.composite
def obj(draw, n_materials):
    mesh = draw(st.sampled_from(MESH_TYPES))
    out = {"mesh": mesh, "material": f"m{draw(st.integers(0, n_materials - 1))}",
           "translate": draw(vec3), "rotate": draw(st.lists(st.floats(-180.0, 180.0),
                                                            min_size=3, max_size=3)),
           "scale": draw(st.lists(st.floats(0.05, 3.0), min_size=3, max_size=3)),
           "cull_backfaces": draw(st.booleans())}
    if mesh in ("sphere", "torus", "cylinder", "cone"):
        out["segments"] = [draw(st.integers(3, 24)), draw(st.integers(3, 12))]
    if mesh == "torus":
        out["radius"] = 1.0
        out["minor_radius"] = draw(st.floats(0.05, 0.9))
    return out


@st.composite
def scene(draw):
    n_materials = draw(st.integers(1, 3))
    ortho = draw(st.booleans())
    eye = draw(st.lists(st.floats(-8.0, 8.0), min_size=3, max_size=3))
    if sum(c * c for c in eye) < 4.0:
        eye = [0.0, 2.0, 6.0]
    eye = [c + d for c, d in zip(eye, EYE_SHIFT)]
    camera = {"type": "orthographic" if ortho else "perspective", "eye": eye,
              "look_at": draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)),
              "up": draw(nonzero_vec3()), "near": draw(st.floats(0.01, 1.0)),
              "far": draw(st.floats(5.0, 1000.0))}
    if ortho:
        camera["view_height"] = draw(st.floats(0.5, 10.0))
    else:
        camera["fov"] = draw(st.floats(10.0, 120.0))
    env = draw(st.sampled_from([None, "latlong", "cube", "sphere"]))
    return {
        **({} if env is None else {"environment": {
            "file": env, "mapping": env,
            "rotate": 0.0 if env == "sphere" else draw(st.floats(-180.0, 180.0)),
            "intensity": draw(st.floats(0.0, 4.0)), "visible": draw(st.booleans()),
            "ambient": draw(st.floats(0.0, 1.0))}}),
        "render": {"width": draw(st.integers(4, 24)), "height": draw(st.integers(4, 16)),
                   "samples": draw(st.sampled_from([1, 2, 4])), "background": draw(rgb),
                   "shading": draw(st.sampled_from(SHADING_MODES)),
                   "adaptive_threshold": draw(st.sampled_from([0.0, 0.02, 0.5])),
                   "ambient": draw(st.lists(st.floats(0.0, 0.5), min_size=3, max_size=3)),
                   "aovs": AOVS},
        "camera": camera,
        "textures": {"t0": draw(texture()), "t1": draw(texture())},
        "materials": {f"m{i}": draw(material()) for i in range(n_materials)},
        "lights": draw(st.lists(light(), min_size=0, max_size=2)),
        "objects": draw(st.lists(obj(n_materials), min_size=1, max_size=3)),
    }


def check_ranges(data: dict, result) -> None:
    """Every output finite and in the range texrender/output/aovs.py documents."""
    image, alpha = result.image, result.alpha
    # Summed-area lookups may round to -1e-14 (see the issue 9 report): no more than that.
    assert image.dtype == np.float32 and np.isfinite(image).all() and image.min() >= -1e-9
    assert ((0.0 <= alpha) & (alpha <= 1.0)).all()
    covered = alpha > 0
    near, far = data["camera"]["near"], data["camera"]["far"]
    a = result.aovs
    for name, value in a.items():
        for plane in (value.values() if isinstance(value, dict) else [value]):
            assert plane.dtype == np.float32 and np.isfinite(plane).all(), name
    depth = a["depth"]
    assert (depth[~covered] == 0.0).all()
    assert (depth >= 0.0).all() and (depth <= far * (1 + 1e-5)).all()
    full = alpha == 1.0
    if data["render"]["samples"] == 1:  # one surface per pixel: its depth lies in the frustum
        assert (depth[full] >= near * (1 - 1e-5)).all()
    for name in UNIT_VECTOR_AOVS:
        if name == "reflection" and "environment" not in result.plan.pass_names:
            continue  # computed only when an environment pass runs (see the issue 9 report)
        length = np.linalg.norm(a[name], axis=-1)
        assert (length <= 1.0 + 1e-4).all(), name        # averages of unit vectors
        assert (length[~covered] == 0.0).all(), name
        if data["render"]["samples"] == 1:
            np.testing.assert_allclose(length[full], 1.0, atol=1e-4, err_msg=name)
    albedo = a["albedo"]
    assert (albedo >= -1e-9).all()
    adds = any(layer["blend"] == "add" for m in data["materials"].values()
               for layer in m.get("layers", ()))
    assert adds or (albedo <= 1.0 + 1e-6).all()  # only an "add" layer may exceed 1
    assert (a["mip_level"] >= 0.0).all() and (a["mip_level"][~covered] == 0.0).all()
    for vis in a["shadow"].values():
        assert ((0.0 <= vis) & (vis <= 1.0 + 1e-6)).all()
    test = a["shadow_test"]
    assert ((0.0 <= test) & (test <= 1.0 + 1e-6)).all()
    assert (a["uv"][~covered] == 0.0).all()
    rate = a["shading_rate"]  # fragments shaded per pixel: whole, at most the samples
    assert (rate == np.round(rate)).all() and (rate[~covered] == 0.0).all()
    assert (rate <= data["render"]["samples"]).all() and (rate[covered] >= 1.0).all()


def same_bits(a, b) -> None:
    assert a.image.tobytes() == b.image.tobytes()
    assert a.alpha.tobytes() == b.alpha.tobytes()
    for name, value in a.aovs.items():
        other = b.aovs[name]
        if isinstance(value, dict):
            assert value.keys() == other.keys()
            for k in value:
                assert value[k].tobytes() == other[k].tobytes(), (name, k)
        else:
            assert value.tobytes() == other.tobytes(), name


@pytest.fixture(scope="module")
def env_files(tmp_path_factory):
    """Small environment images, one per mapping, with smooth colour over directions."""
    d = tmp_path_factory.mktemp("env")
    rng = np.random.default_rng(4)
    shapes = {"latlong": (16, 32), "cube": (24, 32), "sphere": (16, 16)}  # cube: hcross of 8
    files = {}
    for mapping, (h, w) in shapes.items():
        pixels = np.ascontiguousarray(rng.random((h, w, 3)) * 2.0, dtype=np.float32)
        path = str(d / f"{mapping}.exr")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(w, h, 3, oiio.FLOAT))
        out.write_image(pixels)
        out.close()
        files[mapping] = path
    return files


def with_env_file(data: dict, files: dict) -> dict:
    if "environment" not in data:
        return data
    return {**data, "environment": {**data["environment"],
                                    "file": files[data["environment"]["mapping"]]}}


UNUSED_TEXTURED_MATERIAL = {
    # Found by this test: a material no object uses, whose texture the plan therefore did not
    # load, crashed the material tables (KeyError). Fixed in pipeline.py.
    "render": {"width": 4, "height": 4, "samples": 1, "aovs": AOVS},
    "camera": {"near": 1.0, "far": 5.0},
    "textures": {"t0": {"procedural": "checker", "size": [1, 1]}},
    "materials": {"m0": {"albedo": [0.0, 0.0, 0.0]}, "m1": {"albedo": "t0"}},
    "lights": [], "objects": [{"mesh": "plane", "material": "m0", "translate": [0, 0, 0],
                               "rotate": [0, 0, 0], "scale": [1, 1, 1]}]}


@SETTINGS
@given(scene())
@example(UNUSED_TEXTURED_MATERIAL)
def test_random_scenes_are_finite_in_range_and_the_same_on_1_and_2_threads(env_files, data):
    data = with_env_file(data, env_files)
    data["camera"].setdefault("near", 0.1)
    data["camera"].setdefault("far", 100.0)
    s = parse_scene(data)
    one = texrender.render(s, threads=1)
    check_ranges(data, one)
    two = texrender.render(s, threads=2)
    same_bits(one, two)


@SETTINGS
@given(scene(), st.floats(-4.0, 4.0).map(lambda e: 10.0 ** e))
def test_scaling_a_random_scene_keeps_it_finite_and_its_coverage(env_files, data, scale):
    # The same scene with every length scaled: finite and in range everywhere, and (both
    # camera types being scale-free) nearly the same pixels covered.
    data = with_env_file(data, env_files)
    scaled = {**data, "camera": {**data["camera"]}, "lights": [dict(l) for l in data["lights"]],
              "objects": [dict(o) for o in data["objects"]]}
    cam = scaled["camera"]
    for key in ("eye", "look_at"):
        cam[key] = [c * scale for c in cam[key]]
    for key in ("near", "far", "view_height"):
        if key in cam:
            cam[key] *= scale
    for o in scaled["objects"]:
        o["translate"] = [c * scale for c in o["translate"]]
        o["scale"] = [c * scale for c in o["scale"]]
    for l in scaled["lights"]:
        if "position" in l:
            l["position"] = [c * scale for c in l["position"]]
    ref = texrender.render(parse_scene(data))
    got = texrender.render(parse_scene(scaled))
    check_ranges(scaled, got)
    differ = (ref.alpha != got.alpha).mean()
    assert differ <= 0.05 + 2.0 / math.sqrt(ref.alpha.size)
