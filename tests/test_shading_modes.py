"""render.shading: per pixel, per sample and adaptive shading (issue 20).

A nearest-filtered two-colour texture seen from above has its edge inside a pixel column,
so the expected pixel values are literal: per pixel, the colour at the pixel centre; per
sample, the fraction of the sample pattern on each side of the edge.
"""

import numpy as np
import pytest

import texrender
from texrender.errors import SceneError
from texrender.plan import make_plan
from texrender.raster.rasterizer import sample_offsets
from texrender.scene import parse_scene
from texrender.shading.tables import footprint_scale

# 8 x 4 pixels over 4 x 2 world units (0.5 per pixel), looking down on a 40 x 8 plane
# centred at x = 10 (its diagonal passes below the view, so every pixel sees one triangle).
# The plane's u runs along +x, u = (x + 10) / 40; the binding's offset puts the black | white
# edge (u' = 0.5) at world x = EDGE_X, in pixel column 3 at 0.7 of its width (x = -2 at
# the image's left edge), and no other edge in view.
EDGE_X = -2.0 + 3.7 * 0.5
COLUMN, FRACTION = 3, 0.7
EDGE_BINDING = {"texture": "halves", "offset": [0.5 - (EDGE_X + 10.0) / 40.0, 0.0]}


def edge_scene(shading="pixel", samples=4, aovs=(), threshold=0.02, width=8, height=4,
               textures=None, material=None):
    return parse_scene({
        "render": {"width": width, "height": height, "samples": samples, "shading": shading,
                   "adaptive_threshold": threshold, "aovs": list(aovs),
                   "ambient": [1.0, 1.0, 1.0]},
        "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0.0, 0.0, -1.0], "view_height": 2.0 * height / width * 2.0},
        "textures": textures or {"halves": {
            "procedural": "checker", "size": [2, 2], "checks": [2, 1],
            "colors": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], "filter": "nearest",
            "colorspace": "linear"}},
        "materials": {"m": material or {"albedo": EDGE_BINDING}},
        "lights": [],
        "objects": [{"mesh": "plane", "size": [40.0, 8.0], "translate": [10.0, 0.0, 0.0],
                     "material": "m"}],
    })


def left_fraction(samples):
    """The share of the sample pattern left of the edge inside pixel column COLUMN."""
    return float(np.mean(sample_offsets(samples)[:, 0] < FRACTION))


@pytest.mark.parametrize("samples", [4, 16])
def test_pixel_mode_shades_the_edge_pixel_at_its_centre(samples):
    image = texrender.render(edge_scene("pixel", samples)).image
    expected = np.zeros((4, 8), np.float32)
    expected[:, COLUMN + 1:] = 1.0  # the centre (0.5) of column 3 is left of 0.7: black
    np.testing.assert_array_equal(image[:, :, 0], expected)


@pytest.mark.parametrize("samples", [4, 16, 64, 256])
def test_sample_mode_gives_the_sample_patterns_coverage_of_the_edge(samples):
    image = texrender.render(edge_scene("sample", samples)).image
    white = 1.0 - left_fraction(samples)
    assert 0.0 < white < 1.0
    expected = np.zeros((4, 8), np.float32)
    expected[:, COLUMN] = white
    expected[:, COLUMN + 1:] = 1.0
    np.testing.assert_allclose(image[:, :, 0], expected, atol=1e-6)
    np.testing.assert_array_equal(image[:, :, 0], image[:, :, 2])


def test_sample_mode_edge_error_falls_with_the_sample_count():
    # The exact edge pixel is 0.3 white; the pattern's estimate converges to it.
    errors = [abs((1.0 - left_fraction(s)) - (1.0 - FRACTION)) for s in (1, 4, 16, 64, 256)]
    assert errors[0] == pytest.approx(0.3)
    assert errors[-1] <= 1.0 / 256
    assert errors[2] < errors[0] and errors[4] <= errors[3] <= errors[1]


def test_adaptive_reshades_only_beside_the_edge_and_matches_sample_mode():
    adaptive = texrender.render(edge_scene("adaptive", 16, aovs=("shading_rate",)))
    rate = adaptive.aovs["shading_rate"]
    # Per pixel, columns 3 and 4 differ (black | white); each has that neighbour, nothing
    # else does: they alone are shaded again at every sample.
    expected_rate = np.ones((4, 8), np.float32)
    expected_rate[:, COLUMN:COLUMN + 2] = 16.0
    np.testing.assert_array_equal(rate, expected_rate)
    assert adaptive.stats["shading"] == {"mode": "adaptive", "refined_pixels": 8,
                                         "threshold": 0.02}
    sample = texrender.render(edge_scene("sample", 16)).image
    np.testing.assert_array_equal(adaptive.image, sample)


def test_adaptive_threshold_above_every_difference_refines_nothing():
    adaptive = texrender.render(edge_scene("adaptive", 16, threshold=1.0))
    pixel = texrender.render(edge_scene("pixel", 16))
    assert adaptive.stats["shading"]["refined_pixels"] == 0
    np.testing.assert_array_equal(adaptive.image, pixel.image)


def test_shading_rate_counts_fragments_per_pixel():
    rate = texrender.render(edge_scene("sample", 4, aovs=("shading_rate",))).aovs["shading_rate"]
    np.testing.assert_array_equal(rate, np.full((4, 8), 4.0, np.float32))
    rate = texrender.render(edge_scene("pixel", 4, aovs=("shading_rate",))).aovs["shading_rate"]
    np.testing.assert_array_equal(rate, np.ones((4, 8), np.float32))


def test_per_sample_footprint_drops_the_mip_level_by_half_log2_samples():
    # A 256^2 trilinear checker, u scaled 5x over the 40-unit plane seen 0.5 unit per pixel:
    # 16 texels per pixel, level log2(16) = 4 per pixel (the default lod_bias -1: a texel
    # per pixel) and 2 for one sample's quarter-width share.
    tex = {"fine": {"procedural": "checker", "size": [256, 256], "checks": [8, 8],
                    "colors": [[0.2, 0.2, 0.2], [0.8, 0.8, 0.8]], "filter": "trilinear",
                    "colorspace": "linear"}}
    material = {"albedo": {"texture": "fine", "scale": [5.0, 1.0]}}
    pixel = texrender.render(edge_scene("pixel", 16, aovs=("mip_level",), textures=tex,
                                        material=material)).aovs["mip_level"]
    sample = texrender.render(edge_scene("sample", 16, aovs=("mip_level",), textures=tex,
                                         material=material)).aovs["mip_level"]
    assert pixel.min() > 2.5 and pixel.max() < 8.0  # unclamped: the 256^2 map has 9 levels
    np.testing.assert_allclose(sample, pixel - 2.0, atol=1e-4)
    assert footprint_scale(16) == 0.25


@pytest.mark.parametrize("scene", ["scenes/example.toml", "scenes/envmap_sphere.toml"])
def test_one_sample_is_the_same_image_in_every_mode(scene):
    images = {}
    for mode in ("pixel", "sample", "adaptive"):
        s = texrender.load_scene(scene, {"render.width": 96, "render.height": 54,
                                         "render.samples": 1, "render.shading": mode,
                                         "render.aovs": ["depth", "normal", "reflection"]})
        r = texrender.render(s)
        images[mode] = (r.image, r.aovs["depth"], r.aovs["normal"], r.aovs["reflection"])
    for mode in ("sample", "adaptive"):  # (adaptive has nothing to refine at one sample)
        for a, b in zip(images["pixel"], images[mode]):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mode", ["sample", "adaptive"])
def test_per_sample_shading_is_bit_identical_across_thread_counts(mode):
    s = texrender.load_scene("scenes/envmap_sphere.toml", {
        "render.width": 80, "render.height": 45, "render.samples": 8, "render.shading": mode,
        "render.aovs": ["shading_rate", "normal"]})
    one = texrender.render(s, threads=1)
    two = texrender.render(s, threads=2)
    np.testing.assert_array_equal(one.image, two.image)
    np.testing.assert_array_equal(one.aovs["shading_rate"], two.aovs["shading_rate"])
    np.testing.assert_array_equal(one.aovs["normal"], two.aovs["normal"])


def test_256_samples_on_slivers_poles_and_grazing_angles_stay_finite():
    # A sphere seen edge-on to its poles (thin triangles around them) and a floor at a
    # grazing angle, every sample shaded: finite, and the same twice.
    s = parse_scene({
        "render": {"width": 24, "height": 16, "samples": 256, "shading": "sample",
                   "aovs": ["normal", "uv"]},
        "camera": {"eye": [0.0, 0.02, 6.0], "look_at": [0.0, 0.0, 0.0], "fov": 30.0},
        "textures": {"c": {"procedural": "checker", "size": [64, 64], "checks": [16, 16],
                           "filter": "anisotropic"}},
        "materials": {"m": {"albedo": "c", "specular": [0.5, 0.5, 0.5], "shininess": 200.0}},
        "lights": [{"type": "directional", "direction": [0.0, -1.0, -0.05], "intensity": 2.0,
                    "shadow": {"technique": "pcf"}}],
        "objects": [{"mesh": "sphere", "radius": 1.0, "segments": [48, 24], "material": "m",
                     "rotate": [90.0, 0.0, 0.0]},
                    {"mesh": "plane", "size": [100.0, 100.0], "translate": [0.0, -1.0, 0.0],
                     "material": "m"}],
    })
    a = texrender.render(s)
    b = texrender.render(s)
    for image in (a.image, a.alpha, a.aovs["normal"], a.aovs["uv"]):
        assert np.isfinite(image).all()
    np.testing.assert_array_equal(a.image, b.image)
    assert (a.alpha[-1] == 1.0).all()  # the floor, up to the horizon
    np.testing.assert_array_equal(a.alpha * 256.0, np.round(a.alpha * 256.0))  # n / 256 hits
    assert 0.0 < a.alpha.mean() < 1.0  # sky above the horizon


def test_samples_exactly_on_the_shared_edge_of_two_triangles_count_once():
    # A 4 x 4 plane turned 90 degrees about y: its diagonal z = x runs through pixel
    # (i, i - 2)'s two samples (2 samples: at 4/16 and 12/16 of the pixel on both axes), so
    # the raster's tie rule, not chance, decides which triangle has them: every sample is
    # covered exactly once and shaded once.
    def plane(shading):
        return parse_scene({
            "render": {"width": 8, "height": 4, "samples": 2, "shading": shading,
                       "aovs": ["shading_rate"], "ambient": [1.0, 1.0, 1.0]},
            "camera": {"type": "orthographic", "eye": [0.0, 5.0, 0.0],
                       "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, -1.0], "view_height": 2.0},
            "materials": {"m": {"albedo": [1.0, 1.0, 1.0]}},
            "objects": [{"mesh": "plane", "size": [4.0, 4.0], "rotate": [0.0, 90.0, 0.0],
                         "material": "m"}]})
    # Per pixel, both samples on the edge go to the same triangle (one rule, one line): one
    # fragment everywhere; per sample, two.
    for mode, rate in (("sample", 2.0), ("pixel", 1.0)):
        r = texrender.render(plane(mode))
        np.testing.assert_array_equal(r.alpha, np.ones((4, 8), np.float32))
        np.testing.assert_array_equal(r.image, np.ones((4, 8, 3), np.float32))
        np.testing.assert_array_equal(r.aovs["shading_rate"], np.full((4, 8), rate, np.float32))


def test_a_sample_exactly_on_a_texel_boundary_takes_one_texel_deterministically():
    # The edge moved to x = 0.375 of column 3, where a sample of the 4-sample pattern sits:
    # its nearest lookup lands on the boundary u' = 0.5 and takes one of the two texels. The
    # pixel is then 2/4 or 3/4 white, the same on every run and thread count.
    assert 0.375 in sample_offsets(4)[:, 0]
    edge_x = -2.0 + (COLUMN + 0.375) * 0.5
    binding = {"texture": "halves", "offset": [0.5 - (edge_x + 10.0) / 40.0, 0.0]}
    scene = edge_scene("sample", 4, material={"albedo": binding})
    one = texrender.render(scene, threads=1).image
    two = texrender.render(scene, threads=2).image
    np.testing.assert_array_equal(one, two)
    assert set(np.unique(one[:, COLUMN, 0])) <= {0.5, 0.75}
    assert len(set(np.unique(one[:, COLUMN, 0]))) == 1  # the same in every row
    np.testing.assert_array_equal(one[:, COLUMN + 1:, 0], 1.0)
    np.testing.assert_array_equal(one[:, :COLUMN, 0], 0.0)


def test_plan_lists_the_refine_pass_only_for_adaptive():
    names = [p.name for p in make_plan(edge_scene("adaptive", 4)).passes]
    assert names[-2:] == ["shade", "refine"]
    assert "refine" not in [p.name for p in make_plan(edge_scene("sample", 4)).passes]


def test_bad_shading_mode_names_the_key_and_the_closest_mode():
    with pytest.raises(SceneError) as err:
        edge_scene("sampel")
    text = str(err.value)
    assert "render.shading" in text and "sample" in text


def test_samples_above_256_are_refused():
    edge_scene("sample", 256)
    with pytest.raises(SceneError) as err:
        edge_scene("sample", 257)
    assert "render.samples" in str(err.value)


def reference_mask(beauty, alpha, threshold):
    """refine_mask in NumPy: c / (1 + c) and alpha against each of the 8 neighbours."""
    mapped = np.concatenate([np.maximum(beauty, 0) / (1 + np.maximum(beauty, 0)),
                             alpha[:, :, None]], axis=2).astype(np.float32)
    h, w, _ = mapped.shape
    padded = np.full((h + 2, w + 2, 4), np.nan, np.float32)
    padded[1:-1, 1:-1] = mapped
    hit = np.zeros((h, w), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                other = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                with np.errstate(invalid="ignore"):
                    hit |= (np.abs(mapped - other) > threshold).any(axis=2)  # NaN: no pixel
    return (hit & (alpha > 0)).astype(np.uint8)


@pytest.mark.parametrize("seed", [0, 1])
def test_refine_mask_matches_a_numpy_reference(seed):
    from texrender.shading.adaptive import refine_mask

    rng = np.random.default_rng(seed)
    beauty = (rng.random((37, 53, 3)) * rng.choice([0.01, 0.1, 3.0], (37, 53, 1))).astype(
        np.float32)
    alpha = np.where(rng.random((37, 53)) > 0.15, 1.0, rng.choice([0.0, 0.5], (37, 53)))
    alpha = alpha.astype(np.float32)
    mask = np.full((37, 53), 7, np.uint8)
    count = refine_mask(beauty, alpha, 0.02, mask)
    expected = reference_mask(beauty, alpha, np.float32(0.02))
    np.testing.assert_array_equal(mask, expected)
    assert count == int(expected.sum()) and 0 < count < expected.size
