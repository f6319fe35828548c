"""Make scenes/assets/swirl.png: the swirly height field of the classic bump-mapping demo.

A 16-bit grey lat-long height map: spiral bands that wind around the sphere and swirl with
latitude, h = 0.5 + 0.5 sin(2 pi (6 u + 3 v) + 2.5 sin(2 pi 2 v) + 1.5 sin(2 pi 3 u)).
The phase is periodic in u (whole multiples of 2 pi per turn), so the map has no seam.

    .venv/bin/python scenes/assets/make_swirl.py [-o DIR]

It writes through texrender's own image writer, which shapes single-channel data for
OpenImageIO (a 2-D array handed to OIIO directly is scrambled; see issue #25).
"""

import argparse
from pathlib import Path

import numpy as np

from texrender.output import write_image

HERE = Path(__file__).resolve().parent
OUTPUTS = ("swirl.png",)
W, H = 1024, 512


def swirl(width: int = W, height: int = H) -> np.ndarray:
    """The height field as (height, width) uint16 codes, row 0 at the top (v = 1)."""
    u = (np.arange(width) + 0.5) / width
    v = 1.0 - (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    phase = 2 * np.pi * (6 * uu + 3 * vv) + 2.5 * np.sin(2 * np.pi * 2 * vv) \
        + 1.5 * np.sin(2 * np.pi * 3 * uu)
    h = 0.5 + 0.5 * np.sin(phase)
    return np.round(h * 65535).astype(np.uint16)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output-dir", type=Path, default=HERE)
    args = ap.parse_args(argv)
    path = write_image(args.output_dir / OUTPUTS[0], swirl(), format="uint16")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
