"""Texture reading, colour decoding, the checker, the packed table and the numba lookups.

The lookups are compared with the slow, obvious NumPy reference below (``ref_*``): bit for bit
for nearest, within 1e-6 for bilinear; both the jitted functions and their ``.py_func``.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType

import numpy as np
import OpenImageIO as oiio
import pytest

from texrender.errors import ImageError, SceneError
from texrender.scene.model import Camera, RenderSettings, Scene, Texture
from texrender.textures import (INFO_SIZE, TEX_FILTER, TEX_FIRST_LEVEL, TEX_HEIGHT, TEX_LEVELS,
                                TEX_OFFSET, TEX_WIDTH, TEX_WRAP, Filter, Wrap,
                                build_texture_table, linear_to_srgb, load_image,
                                load_scene_textures, make_checker, srgb_to_linear)
from texrender.textures import table as table_module
from texrender.textures.sampling import (sample, sample_bilinear, sample_many, sample_nearest,
                                         wrap_coord)

C0 = (1.0, 0.5, 0.25)
C1 = (0.0, 0.125, 0.75)


# ---------------------------------------------------------------- NumPy reference lookups

def ref_wrap(i, n, mode):
    i = np.asarray(i, dtype=np.int64)
    if mode == Wrap.REPEAT:
        return np.mod(i, n)
    if mode == Wrap.CLAMP:
        return np.clip(i, 0, n - 1)
    k = np.mod(i, 2 * n)
    return np.where(k >= n, 2 * n - 1 - k, k)


def ref_floor(x):
    """floor and fraction of float64 texel coordinates; NaN -> texel 0, |x| capped at 2**52."""
    x = np.where(np.isnan(x), 0.0, np.clip(x, -2.0 ** 52, 2.0 ** 52))
    f = np.floor(x)
    return f.astype(np.int64), x - f


def ref_nearest(img, mode, uv):
    h, w = img.shape[:2]
    i, _ = ref_floor(uv[:, 0].astype(np.float64) * w)
    j, _ = ref_floor((1.0 - uv[:, 1].astype(np.float64)) * h)
    return img[ref_wrap(j, h, mode), ref_wrap(i, w, mode)]


def ref_bilinear(img, mode, uv):
    h, w = img.shape[:2]
    i0, fx = ref_floor(uv[:, 0].astype(np.float64) * w - 0.5)
    j0, fy = ref_floor((1.0 - uv[:, 1].astype(np.float64)) * h - 0.5)
    ia, ib = ref_wrap(i0, w, mode), ref_wrap(i0 + 1, w, mode)
    ja, jb = ref_wrap(j0, h, mode), ref_wrap(j0 + 1, h, mode)
    img = img.astype(np.float64)
    fx, fy = fx[:, None], fy[:, None]
    return ((1 - fx) * (1 - fy) * img[ja, ia] + fx * (1 - fy) * img[ja, ib]
            + (1 - fx) * fy * img[jb, ia] + fx * fy * img[jb, ib])


def lookup(fn, table, t, uv):
    return np.array([fn(table.data, table.info, t, np.float32(u), np.float32(v))
                     for u, v in uv], dtype=np.float32).reshape(-1, 4)


def sample_uvs(n=400, seed=1):
    """Random uvs in [-3, 3], texel edges and centres, negative and huge coordinates."""
    rng = np.random.default_rng(seed)
    parts = [
        rng.uniform(-3.0, 3.0, (n, 2)),
        np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, -1.0], [0.5, 0.5], [-0.25, 1.75],
                  [-1e-8, 1e-8], [1.0 - 1e-7, -1e-7]]),
        # float32 has an ulp of 1 at 1e7 and of 1/64 at 3e5: big but exactly known positions.
        np.array([[1e7, -1e7], [-1e7 - 3.0, 1e7 + 1.0], [3e5 + 0.015625, -3e5 - 0.171875],
                  [-2.5e5 - 0.5, 2.5e5 + 0.75]]),
    ]
    return np.concatenate(parts).astype(np.float32)




@pytest.fixture(scope="module")
def rgba_5x3():
    rng = np.random.default_rng(7)
    return rng.uniform(0.0, 1.0, (3, 5, 4)).astype(np.float32)


def table_for(img, wrap, filt):
    return build_texture_table([("other", np.zeros((2, 2, 3), np.float32), "clamp", "nearest"),
                                ("tex", img, wrap, filt)])


# ---------------------------------------------------------------- colour

def test_srgb_round_trip_within_1e6():
    x = np.linspace(0.0, 1.0, 100001, dtype=np.float32)
    assert linear_to_srgb(x).dtype == np.float32
    assert srgb_to_linear(x).dtype == np.float32
    assert np.abs(srgb_to_linear(linear_to_srgb(x)) - x).max() <= 1e-6
    assert np.abs(linear_to_srgb(srgb_to_linear(x)) - x).max() <= 1e-6


def test_srgb_known_values():
    lin = np.array([0.0, 0.002, 0.5, 1.0], dtype=np.float32)
    expected = [0.0, 0.002 * 12.92, 1.055 * 0.5 ** (1 / 2.4) - 0.055, 1.0]
    np.testing.assert_allclose(linear_to_srgb(lin), expected, rtol=0, atol=1e-7)
    enc = np.array([0.0, 0.03, 0.5, 1.0], dtype=np.float32)
    expected = [0.0, 0.03 / 12.92, ((0.5 + 0.055) / 1.055) ** 2.4, 1.0]
    np.testing.assert_allclose(srgb_to_linear(enc), expected, rtol=0, atol=1e-7)


# ---------------------------------------------------------------- image reading

def write_with_oiio(path, pixels, fmt, names=None):
    pixels = np.asarray(pixels)
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    spec.attribute("oiio:UnassociatedAlpha", 1)  # store these exact codes, not un-premultiplied
    if names is not None:
        spec.channelnames = tuple(names)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(pixels)
    out.close()


def test_load_image_png_8bit_scaled_and_top_row_first(tmp_path):
    values = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]],
                       [[10, 20, 30], [128, 64, 32], [1, 2, 3]]], dtype=np.uint8)
    write_with_oiio(tmp_path / "a.png", values, oiio.UINT8)
    image = load_image(tmp_path / "a.png")
    assert image.pixels.dtype == np.float32
    assert image.pixels.shape == (2, 3, 3)
    assert image.channels == 3
    assert image.is_float is False
    assert image.channel_names == ("R", "G", "B")
    np.testing.assert_allclose(image.pixels, values / 255.0, rtol=0, atol=1e-7)


def test_load_image_png_16bit_grey(tmp_path):
    values = np.array([[[0], [65535]], [[32768], [1000]]], dtype=np.uint16)
    write_with_oiio(tmp_path / "g.png", values, oiio.UINT16)
    image = load_image(tmp_path / "g.png")
    assert image.channels == 1 and image.channel_names == ("Y",)
    assert image.is_float is False
    np.testing.assert_allclose(image.pixels, values / 65535.0, rtol=0, atol=1e-7)


def test_load_image_jpeg(tmp_path):
    values = np.full((8, 8, 3), (200, 100, 50), dtype=np.uint8)
    write_with_oiio(tmp_path / "a.jpg", values, oiio.UINT8)
    image = load_image(tmp_path / "a.jpg")
    assert image.is_float is False and image.channels == 3
    # JPEG is lossy; a flat 8x8 block survives within a couple of codes.
    np.testing.assert_allclose(image.pixels, values / 255.0, rtol=0, atol=3 / 255)


def test_load_image_float_exr_exact(tmp_path):
    values = np.array([[[0.5, -1.0, 1e4, 0.25], [3.0, 2.0, 1.0, 0.0]]], dtype=np.float32)
    write_with_oiio(tmp_path / "a.exr", values, oiio.FLOAT)
    image = load_image(tmp_path / "a.exr")
    assert image.is_float is True
    assert image.channel_names == ("R", "G", "B", "A")
    np.testing.assert_array_equal(image.pixels, values)


def test_load_image_half_exr_is_float(tmp_path):
    values = np.array([[[0.5, 0.25, 2.0]]], dtype=np.float32)
    write_with_oiio(tmp_path / "h.exr", values, oiio.HALF)
    image = load_image(tmp_path / "h.exr")
    assert image.is_float is True
    np.testing.assert_array_equal(image.pixels, values)


def test_load_image_picks_rgba_layer_by_name(tmp_path):
    names = ("diffuse.R", "diffuse.G", "diffuse.B", "diffuse.A", "depth.Z")
    values = np.arange(2 * 2 * 5, dtype=np.float32).reshape(2, 2, 5)
    write_with_oiio(tmp_path / "l.exr", values, oiio.FLOAT, names)
    image = load_image(tmp_path / "l.exr")
    assert image.channel_names == names[:4]
    np.testing.assert_array_equal(image.pixels, values[:, :, :4])


def test_load_image_keeps_straight_alpha_colour(tmp_path):
    codes = np.array([[[0, 128, 255, 64], [200, 100, 50, 0]]], dtype=np.uint8)
    write_with_oiio(tmp_path / "rgba.png", codes, oiio.UINT8)
    image = load_image(tmp_path / "rgba.png")
    assert image.channel_names == ("R", "G", "B", "A")
    np.testing.assert_allclose(image.pixels, codes / 255.0, rtol=0, atol=1e-7)


def test_load_image_missing_file_raises_image_error(tmp_path):
    path = tmp_path / "nope.png"
    with pytest.raises(ImageError, match="nope.png"):
        load_image(path)


def test_load_image_truncated_file_raises_image_error(tmp_path):
    rng = np.random.default_rng(0)
    write_with_oiio(tmp_path / "full.png", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                    oiio.UINT8)
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError, match=r"cut\.png: .*end of file"):
        load_image(tmp_path / "cut.png")


def test_load_image_not_an_image_raises_image_error(tmp_path):
    (tmp_path / "text.png").write_text("not a png")
    with pytest.raises(ImageError, match=r"text\.png: .*PNG"):
        load_image(tmp_path / "text.png")


# ---------------------------------------------------------------- checker

def test_make_checker_layout_rows_top_down():
    img = make_checker(size=(4, 4), checks=(2, 2), colors=(C0, C1))
    assert img.dtype == np.float32 and img.shape == (4, 4, 3)
    # 0 = colors[0]; the bottom-left square (uv (0, 0)) is colour 0; row 0 is the top.
    expected = np.array([[1, 1, 0, 0],
                         [1, 1, 0, 0],
                         [0, 0, 1, 1],
                         [0, 0, 1, 1]])
    np.testing.assert_array_equal(img, np.where(expected[:, :, None] == 1, C1, C0))


def test_make_checker_non_square_partial_squares():
    img = make_checker(size=(5, 3), checks=(2, 3), colors=(C0, C1))
    # Square columns: floor((i + 0.5) * 2 / 5) = 0 0 1 1 1; rows from the bottom 0 1 2.
    expected = np.array([[0, 0, 1, 1, 1],
                         [1, 1, 0, 0, 0],
                         [0, 0, 1, 1, 1]])
    np.testing.assert_array_equal(img, np.where(expected[:, :, None] == 1, C1, C0))


def test_make_checker_colours_at_uvs():
    img = make_checker(size=(64, 32), checks=(8, 4), colors=(C0, C1))
    table = build_texture_table([("c", img, "repeat", "nearest")])
    uv = np.array([[0.01, 0.01], [0.99, 0.99], [0.126, 0.01], [0.01, 0.26], [0.13, 0.26],
                   [0.5 + 0.01, 0.5 + 0.01], [-0.01, 0.01]], dtype=np.float32)
    # (0, 0) -> c0; (7, 3) -> c0 (even); one square right or up -> c1; diagonal -> c0;
    # (4, 2) -> c0; u just below 0 wraps to square 7 -> c1.
    expected = [C0, C0, C1, C1, C0, C0, C1]
    got = lookup(sample_nearest, table, 0, uv)
    np.testing.assert_array_equal(got[:, :3], np.array(expected, dtype=np.float32))


# ---------------------------------------------------------------- table

def test_build_texture_table_packs_rgba_and_info():
    grey = np.array([[[0.25], [0.5]]], dtype=np.float32)            # 1 x 2
    grey_alpha = np.array([[[0.75, 0.5]]], dtype=np.float32)         # 1 x 1
    rgb = np.array([[[0.1, 0.2, 0.3]], [[0.4, 0.5, 0.6]]], np.float32)  # 2 x 1
    table = build_texture_table([("g", grey, "repeat", "nearest"),
                                 ("ga", grey_alpha, "mirror", "bilinear"),
                                 ("rgb", rgb, "clamp", "bilinear")])
    expected_data = np.array([0.25, 0.25, 0.25, 1.0, 0.5, 0.5, 0.5, 1.0,
                              0.75, 0.75, 0.75, 0.5,
                              0.1, 0.2, 0.3, 1.0, 0.4, 0.5, 0.6, 1.0], dtype=np.float32)
    np.testing.assert_array_equal(table.data, expected_data)
    assert table.data.dtype == np.float32 and table.info.dtype == np.int64
    assert table.info.shape == (3, INFO_SIZE) == (3, 8)
    cols = [TEX_OFFSET, TEX_WIDTH, TEX_HEIGHT, TEX_WRAP, TEX_FILTER, TEX_LEVELS, TEX_FIRST_LEVEL]
    np.testing.assert_array_equal(table.info[:, cols], [[0, 2, 1, 0, 0, 1, 0],
                                                        [8, 1, 1, 2, 1, 1, 1],
                                                        [12, 1, 2, 1, 1, 1, 2]])
    assert table.names == ("g", "ga", "rgb")
    assert table.index("rgb") == 2
    assert table.memory_bytes() == 20 * 4 + 3 * 8 * 8


def test_build_texture_table_replaces_nonfinite_texels():
    img = np.array([[[np.nan, np.inf, -np.inf, 0.5]]], dtype=np.float32)
    table = build_texture_table([("t", img, "repeat", "nearest")])
    np.testing.assert_array_equal(table.data, [0.0, 0.0, 0.0, 0.5])


def test_texture_table_index_unknown_name_lists_names():
    table = build_texture_table([("a", np.zeros((1, 1, 3), np.float32), "repeat", "nearest")])
    with pytest.raises(KeyError, match="has: a"):
        table.index("b")


def test_wrap_and_filter_parse_list_allowed_values():
    assert Wrap.parse("Mirror", "textures.t.wrap") is Wrap.MIRROR
    assert Filter.parse("bilinear", "textures.t.filter") is Filter.BILINEAR
    with pytest.raises(SceneError, match=r"textures\.t\.wrap: .*repeat, clamp, mirror"):
        Wrap.parse("tile", "textures.t.wrap")
    with pytest.raises(SceneError, match=r"nearest, bilinear"):
        build_texture_table([("t", np.zeros((1, 1, 3), np.float32), "repeat", "cubic")])


# ---------------------------------------------------------------- scene textures

def make_scene(tmp_path, textures):
    return Scene(path=tmp_path / "scene.toml", render=RenderSettings(), camera=Camera(),
                 textures=MappingProxyType({t.name: t for t in textures}))


def test_load_scene_textures_decodes_by_colorspace(tmp_path, monkeypatch):
    codes = np.array([[[0, 128, 255, 64]]], dtype=np.uint8)
    write_with_oiio(tmp_path / "c.png", codes, oiio.UINT8)
    floats = np.array([[[0.5, 2.0, 0.25]]], dtype=np.float32)
    write_with_oiio(tmp_path / "f.exr", floats, oiio.FLOAT)
    scene = make_scene(tmp_path, [
        Texture(name="auto_png", file=tmp_path / "c.png"),
        Texture(name="linear_png", file=tmp_path / "c.png", colorspace="linear",
                wrap="clamp", filter="nearest"),
        Texture(name="srgb_png", file=tmp_path / "c.png", colorspace="srgb", wrap="mirror"),
        Texture(name="exr", file=tmp_path / "f.exr"),
        Texture(name="board", procedural="checker", size=(4, 2), checks=(2, 1),
                colors=(C0, C1)),
    ])
    reads = []
    real_load = table_module.load_image
    monkeypatch.setattr(table_module, "load_image", lambda p: reads.append(p) or real_load(p))
    order = ["exr", "srgb_png", "auto_png", "linear_png", "board", "exr"]
    table = load_scene_textures(scene, order)

    assert table.names == ("exr", "srgb_png", "auto_png", "linear_png", "board")
    # Each file is read once, however many textures use it.
    assert [Path(p).name for p in reads] == ["f.exr", "c.png"]

    def texels(name):
        t = table.index(name)
        off, w, h = table.info[t, [TEX_OFFSET, TEX_WIDTH, TEX_HEIGHT]]
        return table.data[off:off + 4 * w * h].reshape(h, w, 4)

    decoded = srgb_to_linear(codes[:, :, :3] / np.float32(255.0))
    alpha = np.float32(64 / 255)
    np.testing.assert_allclose(texels("auto_png")[0, 0], [*decoded[0, 0], alpha], atol=1e-7)
    np.testing.assert_allclose(texels("srgb_png")[0, 0], [*decoded[0, 0], alpha], atol=1e-7)
    np.testing.assert_allclose(texels("linear_png")[0, 0], codes[0, 0] / 255.0, atol=1e-7)
    np.testing.assert_array_equal(texels("exr")[0, 0], [0.5, 2.0, 0.25, 1.0])
    np.testing.assert_array_equal(texels("board")[:, :, :3],
                                  make_checker((4, 2), (2, 1), (C0, C1)))
    assert table.info[table.index("linear_png"), TEX_WRAP] == Wrap.CLAMP
    assert table.info[table.index("linear_png"), TEX_FILTER] == Filter.NEAREST
    assert table.info[table.index("srgb_png"), TEX_WRAP] == Wrap.MIRROR
    assert table.info[table.index("exr"), TEX_FILTER] == Filter.BILINEAR


def test_load_scene_textures_unknown_name_raises_scene_error(tmp_path):
    scene = make_scene(tmp_path, [Texture(name="a", procedural="checker", size=(2, 2))])
    with pytest.raises(SceneError, match=r"unknown texture 'b'; defined: a"):
        load_scene_textures(scene, ["b"])


def test_load_scene_textures_bad_file_names_key(tmp_path):
    scene = make_scene(tmp_path, [Texture(name="wood", file=tmp_path / "missing.png")])
    with pytest.raises(ImageError, match=r"textures\.wood\.file: .*missing\.png"):
        load_scene_textures(scene, ["wood"])


# ---------------------------------------------------------------- sampling

@pytest.mark.parametrize("impl", ["jit", "py_func"])
def test_wrap_coord_modes(impl):
    fn = wrap_coord if impl == "jit" else wrap_coord.py_func
    i = range(-7, 8)
    got = {mode: [fn(k, 3, int(mode)) for k in i] for mode in Wrap}
    assert got[Wrap.REPEAT] == [2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1]
    assert got[Wrap.CLAMP] == [0, 0, 0, 0, 0, 0, 0, 0, 1, 2, 2, 2, 2, 2, 2]
    assert got[Wrap.MIRROR] == [0, 0, 1, 2, 2, 1, 0, 0, 1, 2, 2, 1, 0, 0, 1]
    assert [fn(k, 1, int(Wrap.MIRROR)) for k in (-2, -1, 0, 1, 2)] == [0, 0, 0, 0, 0]
    huge = 10 ** 15 + 4
    assert fn(huge, 3, int(Wrap.REPEAT)) == huge % 3
    assert fn(-huge, 3, int(Wrap.MIRROR)) == ref_wrap(-huge, 3, Wrap.MIRROR)


@pytest.mark.parametrize("wrap", ["repeat", "clamp", "mirror"])
def test_sample_nearest_matches_reference_bit_for_bit(rgba_5x3, wrap):
    table = table_for(rgba_5x3, wrap, "nearest")
    uv = sample_uvs()
    expected = ref_nearest(rgba_5x3, Wrap.parse(wrap), uv)
    out = np.zeros((len(uv), 4), np.float32)
    sample_many(table.data, table.info, 1, uv, out)
    np.testing.assert_array_equal(out.view(np.uint32), expected.view(np.uint32))
    for fn in (sample_nearest, sample_nearest.py_func):
        np.testing.assert_array_equal(lookup(fn, table, 1, uv[:60]).view(np.uint32),
                                      expected[:60].view(np.uint32))


@pytest.mark.parametrize("wrap", ["repeat", "clamp", "mirror"])
def test_sample_bilinear_matches_reference(rgba_5x3, wrap):
    table = table_for(rgba_5x3, wrap, "bilinear")
    uv = sample_uvs()
    expected = ref_bilinear(rgba_5x3, Wrap.parse(wrap), uv)
    out = np.zeros((len(uv), 4), np.float32)
    sample_many(table.data, table.info, 1, uv, out)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-6)
    out_py = np.zeros_like(out)
    sample_many.py_func(table.data, table.info, 1, uv, out_py)
    np.testing.assert_allclose(out_py, expected, rtol=0, atol=1e-6)
    for fn in (sample_bilinear, sample_bilinear.py_func):
        np.testing.assert_allclose(lookup(fn, table, 1, uv[:60]), expected[:60],
                                   rtol=0, atol=1e-6)


def test_sample_nearest_at_texel_centres_returns_each_texel(rgba_5x3):
    table = table_for(rgba_5x3, "clamp", "nearest")
    h, w = rgba_5x3.shape[:2]
    jj, ii = np.mgrid[0:h, 0:w]
    uv = np.stack([(ii + 0.5) / w, 1.0 - (jj + 0.5) / h], axis=-1).reshape(-1, 2)
    got = lookup(sample_nearest, table, 1, uv.astype(np.float32))
    np.testing.assert_array_equal(got, rgba_5x3.reshape(-1, 4))


def test_sample_bilinear_literal_values():
    img = np.array([[[0.0, 0, 0, 1], [1.0, 0, 0, 1]],
                    [[0.0, 1, 0, 1], [1.0, 1, 1, 0]]], dtype=np.float32)
    table = build_texture_table([("t", img, "clamp", "bilinear")])
    uv = np.array([[0.5, 0.5], [0.25, 0.75], [0.375, 0.5], [-5.0, 9.0], [0.75, 0.25]],
                  dtype=np.float32)
    expected = np.array([[0.5, 0.5, 0.25, 0.75],      # the mean of the four
                         [0.0, 0.0, 0.0, 1.0],        # texel (0, 0)'s centre
                         [0.25, 0.5, 0.125, 0.875],   # a quarter of the way from column 0
                         [0.0, 0.0, 0.0, 1.0],        # clamped to the top-left texel
                         [1.0, 1.0, 1.0, 0.0]], dtype=np.float32)
    np.testing.assert_allclose(lookup(sample_bilinear, table, 0, uv), expected, atol=1e-7)


@pytest.mark.parametrize("impl", ["jit", "py_func"])
def test_sample_nan_and_inf_stay_in_bounds(rgba_5x3, impl):
    h, w = rgba_5x3.shape[:2]
    for filt, fn in (("nearest", sample_nearest), ("bilinear", sample_bilinear)):
        fn = fn if impl == "jit" else fn.py_func
        table = table_for(rgba_5x3, "clamp", filt)
        nan, inf = np.float32(np.nan), np.float32(np.inf)
        # NaN maps to texel index 0 on its axis: column 0, row 0 (the top).
        np.testing.assert_array_equal(fn(table.data, table.info, 1, nan, nan), rgba_5x3[0, 0])
        # +u clamps to the last column, -v (below the bottom) clamps to the last row.
        np.testing.assert_array_equal(fn(table.data, table.info, 1, inf, -inf),
                                      rgba_5x3[h - 1, w - 1])
        table = table_for(rgba_5x3, "repeat", filt)
        got = np.array(fn(table.data, table.info, 1, -inf, nan))
        assert np.isfinite(got).all()
        ref = ref_nearest if filt == "nearest" else ref_bilinear
        expected = ref(rgba_5x3, Wrap.REPEAT, np.array([[-np.inf, np.nan]]))[0]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


@pytest.mark.parametrize("impl", ["jit", "py_func"])
def test_sample_dispatches_on_filter(rgba_5x3, impl):
    fn = sample if impl == "jit" else sample.py_func
    uv = sample_uvs(50)
    zero = np.float32(0.0)
    for filt, ref in (("nearest", ref_nearest), ("bilinear", ref_bilinear)):
        table = table_for(rgba_5x3, "mirror", filt)
        got = np.array([fn(table.data, table.info, 1, u, v, zero, zero, zero, zero)
                        for u, v in uv], dtype=np.float32)
        np.testing.assert_allclose(got, ref(rgba_5x3, Wrap.MIRROR, uv), rtol=0, atol=1e-6)


def test_sample_single_texel_texture_is_constant():
    img = np.array([[[0.25, 0.5, 0.75, 1.0]]], dtype=np.float32)
    uv = sample_uvs(30)
    for wrap in ("repeat", "clamp", "mirror"):
        for filt in ("nearest", "bilinear"):
            table = build_texture_table([("t", img, wrap, filt)])
            out = np.zeros((len(uv), 4), np.float32)
            sample_many(table.data, table.info, 0, uv, out)
            np.testing.assert_allclose(out, np.broadcast_to(img[0, 0], out.shape), atol=1e-7)


def test_eight_bit_images_keep_their_codes_and_decode_through_the_table(tmp_path):
    """8-bit files are read as codes; pixels equal OIIO's float read (k * (1/255)) and the sRGB
    table equals the exact curve at those values."""
    import OpenImageIO as oiio

    from texrender.textures.color import _srgb_to_linear_exact, srgb8_to_linear_table
    from texrender.textures.image_io import load_image

    codes = np.arange(256 * 3, dtype=np.uint8).reshape(16, 16, 3)
    path = tmp_path / "ramp.png"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(16, 16, 3, oiio.UINT8))
    out.write_image(codes)
    out.close()
    image = load_image(path)
    assert image.codes is not None and np.array_equal(image.codes, codes)
    inp = oiio.ImageInput.open(str(path))
    ref = np.asarray(inp.read_image(0, 0, 0, 3, oiio.FLOAT)).reshape(16, 16, 3)
    inp.close()
    assert np.array_equal(image.pixels, ref)
    table = srgb8_to_linear_table()
    assert np.array_equal(table[codes], _srgb_to_linear_exact(ref))
    assert table[0] == 0.0 and table[255] == 1.0


def test_a_process_reuses_a_texture_table_until_a_file_changes(tmp_path):
    # Re-rendering a scene reuses its decoded textures (and MIP levels); a rewritten file,
    # even one of the same size within the same clock tick, is decoded again.
    write_with_oiio(tmp_path / "c.png", np.array([[[10, 20, 30]]], np.uint8), oiio.UINT8)
    scene = make_scene(tmp_path, [Texture(name="c", file=tmp_path / "c.png",
                                          colorspace="linear")])
    first = load_scene_textures(scene, ["c"])
    assert load_scene_textures(scene, ["c"]) is first
    write_with_oiio(tmp_path / "c.png", np.array([[[10, 20, 31]]], np.uint8), oiio.UINT8)
    again = load_scene_textures(scene, ["c"])
    assert again is not first
    assert again.data[2] == np.float32(31) * np.float32(1.0 / 255.0)  # texel (0, 0), blue
    changed = make_scene(tmp_path, [Texture(name="c", file=tmp_path / "c.png",
                                            colorspace="linear", filter="nearest")])
    assert load_scene_textures(changed, ["c"]) is not again  # any key of the texture counts


def test_recent_builds_keeps_the_last_used_and_builds_unhashable_keys_every_time():
    from texrender.filestamp import RecentBuilds

    built = []
    cache = RecentBuilds(keep=2)

    def get(key):
        return cache.get(key, lambda: built.append(key) or f"v{len(built)}")

    assert [get("a"), get("b"), get("a")] == ["v1", "v2", "v1"]
    get("c")                  # evicts b, the least recently used
    assert get("a") == "v1" and get("b") == "v4"
    get(["x"]), get(["x"])    # unhashable: built each time, never kept
    get(None)
    assert built == ["a", "b", "c", "b", ["x"], ["x"], None]
