"""Every generated asset in scenes/assets matches the script that makes it (issue #25).

`swirl.png` was once written as a 2-D array straight through OpenImageIO, which scrambled it:
the bump demo showed a seam and its golden kept the defect. So each generator is run again
here, into a temporary directory, and its output compared with the committed file; and the
writer every generator uses is tested on the shapes that broke.
"""

import importlib.util
import re
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from texrender.output import write_image

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "scenes" / "assets"
GENERATORS = sorted(p.stem for p in ASSETS.glob("make_*.py"))


def generator(name: str):
    spec = importlib.util.spec_from_file_location(name, ASSETS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def codes(path: Path) -> np.ndarray:
    """The file's stored values, (H, W, C), as OIIO reads them back: integer codes for 8- and
    16-bit files, floats for EXR; straight alpha (OIIO would premultiply a PNG's colour)."""
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, spec.format.basetype)
    finally:
        inp.close()
    return np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels).astype(np.int64)


def test_sources_name_a_generator_for_every_generated_file():
    # Every row of SOURCES.md that says "made by `make_x.py`" names files that script writes.
    claimed = {}
    for line in (ASSETS / "SOURCES.md").read_text().splitlines():
        made_by = re.search(r"made by `(make_\w+)\.py`", line)
        if made_by and line.startswith("|"):
            files = re.findall(r"[\w]+\.(?:png|jpg|exr)", line.split("|")[1])
            for f in files:
                claimed[f] = made_by.group(1)
    outputs = {out: name for name in GENERATORS for out in generator(name).OUTPUTS}
    assert claimed == outputs


@pytest.mark.parametrize("name", GENERATORS)
def test_generated_asset_equals_the_committed_file(name, tmp_path):
    module = generator(name)
    module.main(["-o", str(tmp_path)])
    for output in module.OUTPUTS:
        made, committed = codes(tmp_path / output), codes(ASSETS / output)
        assert made.shape == committed.shape, output
        diff = np.abs(made - committed)
        # Exact on the machine that made the file. Elsewhere numpy's SIMD float32 pow may round
        # the last bit differently, which moves a texel by one code only where its value lies
        # within that bit of a rounding boundary: allow that on 1 texel in 100,000, no more.
        assert diff.max() <= 1, (output, int(diff.max()))
        assert np.count_nonzero(diff) <= diff.size * 1e-5, (output, np.count_nonzero(diff))


def test_swirl_is_smooth_and_seamless():
    # The formula's phase changes by at most 2 pi (6 + 1.5 * 3) per unit u, i.e. 0.0644 rad per
    # texel of 1024, so neighbouring heights differ by at most 0.5 * 0.0644 = 0.0322 (and less
    # along v: 2 pi (3 + 2.5 * 2 * 2) * 0.5 / 512 = 0.0706 rad * 0.5 per texel of 512).
    h = codes(ASSETS / "swirl.png")[:, :, 0] / 65535.0
    across_u = np.abs(np.diff(h, axis=1, append=h[:, :1]))  # includes the u = 0/1 seam
    along_v = np.abs(np.diff(h, axis=0))
    assert across_u.max() < 0.0322 + 1e-4
    assert along_v.max() < 0.5 * 2 * np.pi * (3 + 2.5 * 2 * 2) / 512 + 1e-4
    # And the file is the formula at texel centres: one texel, by hand.
    u, v = (7 + 0.5) / 1024, 1.0 - (300 + 0.5) / 512
    phase = 2 * np.pi * (6 * u + 3 * v) + 2.5 * np.sin(4 * np.pi * v) + 1.5 * np.sin(6 * np.pi * u)
    assert codes(ASSETS / "swirl.png")[300, 7, 0] == round((0.5 + 0.5 * np.sin(phase)) * 65535)


def test_write_image_2d_is_one_channel_row_major(tmp_path):
    # The shape OIIO scrambles when handed directly: (H, W) with H != W.
    data = (np.arange(3 * 5, dtype=np.uint16).reshape(3, 5) * 1000)
    path = write_image(tmp_path / "grey.png", data)
    back = codes(path)
    assert back.shape == (3, 5, 1)
    assert np.array_equal(back[:, :, 0], data)
    assert back[0, 4, 0] == 4000 and back[2, 0, 0] == 10000  # row 0 first, then along x


@pytest.mark.parametrize("fmt,dtype", [("uint8", np.uint8), ("half", np.float16),
                                       ("float", np.float32)])
def test_write_image_round_trips_each_format(tmp_path, fmt, dtype):
    data = (np.arange(2 * 3 * 4).reshape(2, 3, 4) % 7).astype(dtype)
    path = write_image(tmp_path / f"x.{'png' if fmt == 'uint8' else 'exr'}", data, format=fmt)
    assert np.array_equal(codes(path), data.astype(np.int64))  # stored as given, not rescaled


def test_image_writer_refuses_a_shape_that_does_not_match_the_spec(tmp_path):
    import texrender.output.writers as writers

    spec = oiio.ImageSpec(5, 3, 1, oiio.UINT8)  # 5 wide, 3 high, 1 channel
    for wrong in (np.zeros((5, 3), np.uint8), np.zeros((3, 5, 2), np.uint8),
                  np.zeros(15, np.uint8)):
        with pytest.raises(ValueError, match=r"the image is \(3, 5, 1\)"):
            writers._write_image(tmp_path / "x.png", spec, wrong)
    assert not list(tmp_path.iterdir())  # refused before anything was opened


def test_write_image_leaves_nothing_on_a_bad_array(tmp_path):
    with pytest.raises(ValueError, match="must be"):
        write_image(tmp_path / "x.png", np.zeros((2, 2, 2, 2), np.uint8))
    with pytest.raises(ValueError, match="give a format"):
        write_image(tmp_path / "x.png", np.zeros((2, 2), np.int32))
    assert not list(tmp_path.iterdir())


def test_gallery_shows_every_scene_with_a_line_on_what_to_see():
    # docs/gallery.md is what to look at before a golden is regenerated (bench/gallery.py).
    text = (ROOT / "docs" / "gallery.md").read_text()
    for scene in sorted((ROOT / "scenes").glob("*.toml")):
        section = text.split(f"## {scene.stem}\n", 1)
        assert len(section) == 2, f"docs/gallery.md has no section for {scene.stem}"
        body = section[1].split("\n## ", 1)[0]
        assert "no description yet" not in body, scene.stem
        assert f"(images/gallery/{scene.stem}.png)" in body
        assert (ROOT / "docs" / "images" / "gallery" / f"{scene.stem}.png").is_file()
