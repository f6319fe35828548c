"""AOV registry and the EXR/PNG writers: values read back with OIIO, atomic writes."""

from __future__ import annotations

import re

import numpy as np
import OpenImageIO as oiio
import pytest

from texrender.errors import ImageError, UsageError
from texrender.output import (AOVS, aov_png_path, check_writable, write_aov_png, write_exr,
                              write_outputs, write_png)
from texrender.output import writers

H, W = 3, 4


def read_back(path):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
    formats = [str(f) for f in spec.channelformats] or [str(spec.format)] * spec.nchannels
    inp.close()
    return spec, dict(zip(spec.channelnames, np.moveaxis(pixels, 2, 0))), formats


def read_png(path):
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    assert str(spec.format) == "uint8"
    pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.UINT8)
    inp.close()
    return pixels


@pytest.fixture
def render():
    rng = np.random.default_rng(3)
    beauty = rng.uniform(0.0, 4.0, (H, W, 3)).astype(np.float32)
    alpha = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    aovs = {
        "depth": rng.uniform(1000.0, 1001.0, (H, W)).astype(np.float32),
        "normal": rng.uniform(-1.0, 1.0, (H, W, 3)).astype(np.float32),
        "uv": rng.uniform(-2.0, 2.0, (H, W, 2)).astype(np.float32),
        "albedo": rng.uniform(0.0, 1.0, (H, W, 3)).astype(np.float32),
    }
    return beauty, alpha, aovs


def as_half(x):
    return np.asarray(x, np.float32).astype(np.float16).astype(np.float32)


def only_files(directory):
    return sorted(p.name for p in directory.iterdir())


# ---------------------------------------------------------------- registry

def test_aov_registry_channel_names():
    assert {name: spec.channel_names for name, spec in AOVS.items()} == {
        "depth": ("depth.Z",),
        "normal": ("normal.X", "normal.Y", "normal.Z"),
        "uv": ("uv.U", "uv.V"),
        "uv1": ("uv1.U", "uv1.V"),
        "albedo": ("albedo.R", "albedo.G", "albedo.B"),
        "mip_level": ("mip_level.L",),
        "shadow": (),  # one channel per light, named at render time
        "shadow_test": ("shadow_test.R", "shadow_test.G", "shadow_test.B"),
        "normal_perturbed": ("normal_perturbed.X", "normal_perturbed.Y", "normal_perturbed.Z"),
        "normal_geometric": ("normal_geometric.X", "normal_geometric.Y", "normal_geometric.Z"),
        "height": ("height.H",),
        "tangent": ("tangent.X", "tangent.Y", "tangent.Z"),
        "reflection": ("reflection.X", "reflection.Y", "reflection.Z"),
        "shading_rate": ("shading_rate.N",),
        "light_depth": ("light_depth.Z",),
    }
    # Depth-like values and uv keep float32 in a half EXR (half bands them). Fragment counts
    # (shading_rate, whole numbers <= 256) are exact in half.
    assert [n for n, s in AOVS.items() if s.full_precision] == ["depth", "uv", "uv1", "height",
                                                                 "light_depth"]


# ---------------------------------------------------------------- EXR

def test_write_exr_channels_formats_and_values(tmp_path, render):
    beauty, alpha, aovs = render
    path = tmp_path / "out.exr"
    assert write_exr(path, beauty, alpha, aovs, metadata={"texrender:scene": "a.toml"}) == 0
    spec, channels, formats = read_back(path)
    # OIIO lists R, G, B, A first, then the layers in alphabetical order.
    assert tuple(spec.channelnames) == (
        "R", "G", "B", "A", "albedo.R", "albedo.G", "albedo.B", "depth.Z",
        "normal.X", "normal.Y", "normal.Z", "uv.U", "uv.V")
    assert dict(zip(spec.channelnames, formats)) == {
        name: ("float" if name in ("depth.Z", "uv.U", "uv.V") else "half")
        for name in spec.channelnames}
    assert spec.getattribute("texrender:scene") == "a.toml"
    for k, c in enumerate("RGB"):
        np.testing.assert_array_equal(channels[c], as_half(beauty[:, :, k]))
    np.testing.assert_array_equal(channels["A"], as_half(alpha))
    # depth keeps every float32 bit: half would round 1000.xyz to steps of 0.5.
    np.testing.assert_array_equal(channels["depth.Z"], aovs["depth"])
    for name in ("normal", "albedo"):
        for k, c in enumerate(AOVS[name].channels):
            np.testing.assert_array_equal(channels[f"{name}.{c}"], as_half(aovs[name][:, :, k]))
    for k, c in enumerate("UV"):
        np.testing.assert_array_equal(channels[f"uv.{c}"], aovs["uv"][:, :, k])


def test_write_exr_full_float(tmp_path, render):
    beauty, alpha, aovs = render
    path = tmp_path / "f.exr"
    write_exr(path, beauty, None, {"normal": aovs["normal"]}, half=False)
    spec, channels, formats = read_back(path)
    assert tuple(spec.channelnames) == ("R", "G", "B", "normal.X", "normal.Y", "normal.Z")
    assert formats == ["float"] * 6
    np.testing.assert_array_equal(channels["G"], beauty[:, :, 1])
    np.testing.assert_array_equal(channels["normal.Z"], aovs["normal"][:, :, 2])


def test_write_exr_replaces_nonfinite_and_clips_to_half_range(tmp_path):
    beauty = np.array([[[np.nan, np.inf, 1e6], [-np.inf, 0.5, -1e6]]], dtype=np.float32)
    depth = np.array([[np.inf, 2.5]], dtype=np.float32)
    path = tmp_path / "bad.exr"
    assert write_exr(path, beauty, None, {"depth": depth}) == 4
    _, channels, _ = read_back(path)
    np.testing.assert_array_equal(channels["R"], [[0.0, 0.0]])
    np.testing.assert_array_equal(channels["G"], [[0.0, 0.5]])
    np.testing.assert_array_equal(channels["B"], [[65504.0, -65504.0]])
    np.testing.assert_array_equal(channels["depth.Z"], [[0.0, 2.5]])


def test_write_exr_unknown_aov_raises_usage_error(tmp_path, render):
    beauty, _, _ = render
    with pytest.raises(UsageError, match="unknown AOV 'shade'; known: depth, normal"):
        write_exr(tmp_path / "x.exr", beauty, None, {"shade": beauty})
    assert only_files(tmp_path) == []


def test_write_exr_into_missing_directory_raises_image_error(tmp_path, render):
    beauty, _, _ = render
    with pytest.raises(ImageError, match="missing"):
        write_exr(tmp_path / "missing" / "x.exr", beauty)


# ---------------------------------------------------------------- PNG

def test_write_png_srgb_encoding_of_known_values(tmp_path):
    beauty = np.array([[[0.0, 0.5, 1.0], [0.0031308, 0.01, 2.0]],
                       [[-1.0, np.nan, np.inf], [0.25, 0.22, 0.05]]], dtype=np.float32)
    assert write_png(tmp_path / "a.png", beauty) == 2
    # 0.5 -> 0.7354 * 255 = 187.5 -> 188; 0.0031308 -> 0.04045 -> 10.3 -> 10;
    # 0.01 -> 0.0999 -> 25.46 -> 25; 0.25 -> 0.5371 -> 137; 0.22 -> 0.5064 -> 129.1 -> 129;
    # 0.05 -> 0.2478 -> 63.2 -> 63; negative and NaN -> 0; 2 and Inf clip to 255.
    expected = np.array([[[0, 188, 255], [10, 25, 255]],
                         [[0, 0, 0], [137, 129, 63]]], dtype=np.uint8)
    np.testing.assert_array_equal(read_png(tmp_path / "a.png"), expected)


def test_write_png_exposure_in_stops(tmp_path):
    beauty = np.full((1, 2, 3), 0.25, dtype=np.float32)
    write_png(tmp_path / "e.png", beauty, exposure=1.0)
    np.testing.assert_array_equal(read_png(tmp_path / "e.png"), np.full((1, 2, 3), 188))
    write_png(tmp_path / "e.png", beauty, exposure=-2.0)
    # 0.0625 -> sRGB 0.2773 -> 70.7 -> 71
    np.testing.assert_array_equal(read_png(tmp_path / "e.png"), np.full((1, 2, 3), 71))


def test_write_aov_png_depth_near_dark_far_light_background_white(tmp_path):
    depth = np.array([[1.0, 2.0], [3.0, np.inf]], dtype=np.float32)
    alpha = np.array([[1.0, 0.5], [1.0, 1.0]], dtype=np.float32)
    write_aov_png(tmp_path / "d.png", "depth", depth, alpha)
    # covered min..max = 1..3: 0, 0.5 -> 127.5 -> 128, 1 -> 255; the Inf pixel is background.
    expected = np.array([[0, 128], [255, 255]], dtype=np.uint8)
    np.testing.assert_array_equal(read_png(tmp_path / "d.png"),
                                  np.repeat(expected[:, :, None], 3, axis=2))
    alpha[1, 0] = 0.0
    write_aov_png(tmp_path / "d.png", "depth", depth, alpha)
    expected = np.array([[0, 255], [255, 255]], dtype=np.uint8)
    np.testing.assert_array_equal(read_png(tmp_path / "d.png")[:, :, 0], expected)


def test_write_aov_png_normal_uv_albedo_remaps(tmp_path):
    alpha = np.array([[1.0, 1.0, 0.0]], dtype=np.float32)
    normal = np.array([[[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]], np.float32)
    write_aov_png(tmp_path / "n.png", "normal", normal, alpha)
    np.testing.assert_array_equal(read_png(tmp_path / "n.png"),
                                  [[[128, 128, 255], [0, 128, 128], [0, 0, 0]]])
    uv = np.array([[[1.25, -0.25], [0.5, 3.0], [0.5, 0.5]]], np.float32)
    write_aov_png(tmp_path / "uv.png", "uv", uv, alpha)
    # frac: (0.25, 0.75) -> 63.75 -> 64, 191.25 -> 191; (0.5, 0.0) -> 128, 0
    np.testing.assert_array_equal(read_png(tmp_path / "uv.png"),
                                  [[[64, 191, 0], [128, 0, 0], [0, 0, 0]]])
    albedo = np.array([[[0.5, 0.0, 1.0], [0.22, 2.0, -1.0], [1.0, 1.0, 1.0]]], np.float32)
    write_aov_png(tmp_path / "al.png", "albedo", albedo, None)
    np.testing.assert_array_equal(read_png(tmp_path / "al.png"),
                                  [[[188, 0, 255], [129, 255, 0], [255, 255, 255]]])


# ---------------------------------------------------------------- write_outputs

def test_write_outputs_exr_one_file(tmp_path, render):
    beauty, alpha, aovs = render
    paths = write_outputs(tmp_path / "out.exr", beauty, alpha, aovs)
    assert paths == [tmp_path / "out.exr"]
    assert only_files(tmp_path) == ["out.exr"]
    spec, _, _ = read_back(paths[0])
    assert spec.nchannels == 13


def test_write_outputs_png_beauty_and_one_file_per_aov(tmp_path, render):
    beauty, alpha, aovs = render
    paths = write_outputs(tmp_path / "out.png", beauty, alpha,
                          {"depth": aovs["depth"], "uv": aovs["uv"]}, exposure=0.0)
    assert paths == [tmp_path / "out.png", tmp_path / "out.depth.png", tmp_path / "out.uv.png"]
    assert only_files(tmp_path) == ["out.depth.png", "out.png", "out.uv.png"]
    np.testing.assert_array_equal(read_png(tmp_path / "out.png"),
                                  writers._png_beauty(beauty, 0.0)[0])
    assert aov_png_path(tmp_path / "a.b.png", "normal") == tmp_path / "a.b.normal.png"


def test_write_outputs_unknown_extension_raises_usage_error(tmp_path, render):
    beauty, alpha, _ = render
    with pytest.raises(UsageError, match=r"'\.tif'.*\.exr, \.png"):
        write_outputs(tmp_path / "out.tif", beauty, alpha, {})
    assert only_files(tmp_path) == []


def test_check_writable_rejects_bad_targets(tmp_path):
    assert check_writable(tmp_path / "ok.exr") == tmp_path / "ok.exr"
    with pytest.raises(UsageError, match="does not exist"):
        check_writable(tmp_path / "nope" / "out.exr")
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match="does not exist"):
        check_writable(tmp_path / "file" / "out.png")
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(UsageError, match="is a directory"):
        check_writable(tmp_path / "dir.png")
    with pytest.raises(UsageError, match=r"\(none\)"):
        check_writable(tmp_path / "out")


# ---------------------------------------------------------------- atomic writes

def test_write_uses_hidden_temp_with_real_extension_last(tmp_path, render, monkeypatch):
    beauty, _, _ = render
    seen = []
    real = writers._write_image

    def spy(path, spec, pixels):
        seen.append(path)
        real(path, spec, pixels)

    monkeypatch.setattr(writers, "_write_image", spy)
    write_exr(tmp_path / "out.exr", beauty)
    assert len(seen) == 1 and seen[0].parent == tmp_path
    assert re.fullmatch(r"\.out\.exr\.tmp-[0-9a-f]{8}\.exr", seen[0].name)
    assert only_files(tmp_path) == ["out.exr"]


@pytest.mark.parametrize("target", ["out.exr", "out.png"])
def test_write_failure_mid_write_leaves_existing_output_untouched(tmp_path, render,
                                                                  monkeypatch, target):
    beauty, alpha, aovs = render
    (tmp_path / target).write_bytes(b"previous render")

    def fail_half_way(path, spec, pixels):
        path.write_bytes(b"partial")
        raise ImageError(f"cannot write {path}: disk full")

    monkeypatch.setattr(writers, "_write_image", fail_half_way)
    with pytest.raises(ImageError, match="disk full"):
        write_outputs(tmp_path / target, beauty, alpha, aovs)
    assert only_files(tmp_path) == [target]
    assert (tmp_path / target).read_bytes() == b"previous render"


def test_write_outputs_png_set_failure_leaves_no_partial_set(tmp_path, render, monkeypatch):
    beauty, alpha, aovs = render
    (tmp_path / "out.depth.png").write_bytes(b"old depth")
    calls = []
    real = writers._write_image

    def fail_on_third(path, spec, pixels):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        real(path, spec, pixels)

    monkeypatch.setattr(writers, "_write_image", fail_on_third)
    with pytest.raises(KeyboardInterrupt):
        write_outputs(tmp_path / "out.png", beauty, alpha, aovs)
    # The beauty and depth temporaries were complete, but nothing was renamed into place.
    assert only_files(tmp_path) == ["out.depth.png"]
    assert (tmp_path / "out.depth.png").read_bytes() == b"old depth"


def test_write_text_is_atomic_and_leaves_no_temporary(tmp_path, monkeypatch):
    from texrender.output import write_text

    target = tmp_path / "sub" / "report.md"
    assert write_text(target, "first\n").read_text() == "first\n"
    # A failure while writing keeps the old file whole and removes the temporary.
    import pathlib

    def boom(self, *a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(pathlib.Path, "write_text", boom)
    with pytest.raises(OSError, match="disk full"):
        write_text(target, "second\n")
    monkeypatch.undo()
    assert target.read_text() == "first\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.md"]
