"""Make scenes/assets/{brick,grass,gravel}_64.png: the texture-synthesis samples.

Each is the photo beside it (512x512 grey, CC0) box-filtered down 4x, its centre 64x64 texels
cropped and rounded to 8-bit levels, so a brick is ~8x15 texels and fits an 11x11 window.

    .venv/bin/python scenes/assets/make_samples.py [-o DIR]

Written through texrender's own texture writer (8-bit, values as they are).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from texrender.textures.image_io import load_image

HERE = Path(__file__).resolve().parent
PHOTOS = ("brick", "grass", "gravel")
FACTOR = 4
SIDE = 64
OUTPUTS = tuple(f"{photo}_{SIDE}.png" for photo in PHOTOS)


def make_sample(photo: Path, factor: int = FACTOR, side: int = SIDE) -> np.ndarray:
    """``photo`` box-filtered down ``factor`` times, centre ``side`` x ``side`` crop, rounded
    to 8-bit levels (what the PNG holds), float32 (side, side, C)."""
    pixels = load_image(photo).pixels
    h, w, c = pixels.shape
    h, w = h // factor * factor, w // factor * factor
    small = pixels[:h, :w].reshape(h // factor, factor, w // factor, factor, c).mean(axis=(1, 3))
    y0, x0 = (small.shape[0] - side) // 2, (small.shape[1] - side) // 2
    crop = small[y0:y0 + side, x0:x0 + side]
    return (np.floor(crop * 255.0 + 0.5) / 255.0).astype(np.float32)


def main(argv=None):
    from texrender.textures.synthesis import write_texture

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output-dir", type=Path, default=HERE)
    args = ap.parse_args(argv)
    for name, output in zip(PHOTOS, OUTPUTS):
        path = write_texture(args.output_dir / output, make_sample(HERE / f"{name}.png"))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
