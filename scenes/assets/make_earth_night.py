"""Make scenes/assets/earth_night.png: city lights for the day/night globe.

No night-lights image ships with the data we may use, so this builds one: the land mask comes
from the ETOPO1 relief map (land is above the Otsu threshold of the elevation histogram, i.e.
sea level), and cities are procedural clusters of warm light, denser on low coastal land where
people live, none in deserts too dry to be green in the day map, none on ice.

    .venv/bin/python scenes/assets/make_earth_night.py [-o DIR]

Its inputs ship beside it: earth_day.jpg and earth_relief.jpg (scenes/assets/SOURCES.md).
Deterministic (fixed seed); the output is an 8-bit sRGB PNG, mostly black, written through
texrender's own image writer (which checks the array's shape against the image spec).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from texrender.output import write_image

HERE = Path(__file__).resolve().parent
OUTPUTS = ("earth_night.png",)


def read(path: Path) -> np.ndarray:
    buf = oiio.ImageBuf(str(path))
    return np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32)


def otsu(values: np.ndarray, bins: int = 256) -> float:
    hist, edges = np.histogram(values, bins=bins, range=(0.0, 1.0))
    p = hist / hist.sum()
    w0 = np.cumsum(p)
    mu = np.cumsum(p * (edges[:-1] + edges[1:]) / 2)
    between = (mu[-1] * w0 - mu) ** 2 / np.maximum(w0 * (1 - w0), 1e-12)
    return float(edges[np.argmax(between) + 1])


def blur(img: np.ndarray, radius: int) -> np.ndarray:
    """Separable box blur applied three times (close to a Gaussian), wrapping in longitude."""
    out = img
    k = 2 * radius + 1
    for _ in range(3):
        c = np.cumsum(np.pad(out, ((0, 0), (radius + 1, radius), (0, 0)), mode="wrap"), axis=1)
        out = (c[:, k:] - c[:, :-k]) / k
        c = np.cumsum(np.pad(out, ((radius + 1, radius), (0, 0), (0, 0)), mode="edge"), axis=0)
        out = (c[k:] - c[:-k]) / k
    return out


def make_night(day: np.ndarray, relief: np.ndarray, seed: int = 7) -> np.ndarray:
    h, w = relief.shape[:2]
    elevation = relief[:, :, 0]
    land = elevation > otsu(elevation)
    lat = np.linspace(90, -90, h)[:, None] * np.ones((1, w))
    bright = day.mean(axis=2)
    ice = (bright > 0.6) | (np.abs(lat) > 66)
    # Sand: red over green over blue and fairly bright (linear), e.g. the Sahara, Outback.
    desert = (day[:, :, 0] > 1.12 * day[:, :, 1]) & (day[:, :, 1] > 1.12 * day[:, :, 2]) \
        & (bright > 0.1) & ~ice
    low = np.clip(1.0 - (elevation - otsu(elevation)) * 4.0, 0.0, 1.0)
    coast = blur((~land).astype(np.float32)[:, :, None], 6)[:, :, 0]
    habitable = land & ~ice & ~desert
    density = habitable * (0.25 + 0.75 * low) * (0.3 + 2.0 * coast) * np.cos(np.radians(lat))

    rng = np.random.default_rng(seed)
    p = density.ravel() / density.sum()
    cities = rng.choice(h * w, size=2600, p=p)
    lights = np.zeros((h, w, 1), dtype=np.float32)
    sizes = rng.pareto(1.6, cities.size) + 1.0  # few big cities, many towns
    np.add.at(lights[:, :, 0], (cities // w, cities % w), np.minimum(sizes, 40.0))
    towns = rng.random((h, w)) < density * 0.02
    lights[:, :, 0] += towns * 0.6
    glow = 0.55 * blur(lights, 1) + 0.45 * blur(lights, 3)
    glow = np.clip(glow / np.percentile(glow[glow > 0], 99.5), 0.0, 1.0)
    warm = np.array([1.0, 0.72, 0.38], dtype=np.float32)
    return (glow * warm).astype(np.float32)


def srgb_codes(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] to 8-bit sRGB codes, rounding half up (float64, as the file was made)."""
    srgb = np.where(linear <= 0.0031308, linear * 12.92,
                    1.055 * np.maximum(linear, 0.0031308) ** (1 / 2.4) - 0.055)
    return np.floor(np.clip(srgb, 0, 1) * 255 + 0.5).astype(np.uint8)


def night_codes(day_path: Path, relief_path: Path) -> np.ndarray:
    """The night map as (H, W, 3) uint8 sRGB codes."""
    day = read(day_path)
    day = np.where(day <= 0.04045, day / 12.92, ((day + 0.055) / 1.055) ** 2.4)  # sRGB decode
    return srgb_codes(make_night(day, read(relief_path)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--day", type=Path, default=HERE / "earth_day.jpg")
    ap.add_argument("--relief", type=Path, default=HERE / "earth_relief.jpg")
    ap.add_argument("-o", "--output-dir", type=Path, default=HERE)
    args = ap.parse_args(argv)
    path = write_image(args.output_dir / OUTPUTS[0], night_codes(args.day, args.relief))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
