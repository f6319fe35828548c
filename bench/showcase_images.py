"""Render the README's showcase images into docs/images/ (about ten seconds warm).

    .venv/bin/python bench/showcase_images.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import OpenImageIO as oiio

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images"
SCENE = ROOT / "scenes" / "showcase.toml"
AOVS = ["depth", "normal", "uv", "albedo", "shadow", "reflection", "mip_level", "light_depth"]
SHOWN = ["depth", "normal", "uv", "albedo", "shadow.sun", "shadow.bulb", "shadow.spot",
         "reflection", "mip_level"]


def main() -> None:
    exe = Path(sys.executable).with_name("texrender")
    OUT.mkdir(parents=True, exist_ok=True)
    subprocess.run([str(exe), str(SCENE), "-o", str(OUT / "showcase.png"), "-q",
                    "--set", "render.aovs=[]"], check=True)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(exe), str(SCENE), "--size", "480x270", "-o", f"{tmp}/aov.png", "-q"]
        for a in AOVS:
            cmd += ["--aov", a]
        subprocess.run(cmd, check=True)
        for name in SHOWN:
            shutil.copy(f"{tmp}/aov.{name}.png", OUT / f"showcase.{name}.png")
        # Light depth maps come at the shadow map's resolution: shrink them for the page.
        for light, width in (("sun", 270), ("spot", 270), ("bulb", 480)):
            src = oiio.ImageBuf(f"{tmp}/aov.light_depth.{light}.png")
            spec = src.spec()
            height = round(spec.height * width / spec.width)
            roi = oiio.ROI(0, width, 0, height, 0, 1, 0, spec.nchannels)
            if not oiio.ImageBufAlgo.resize(src, roi=roi).write(
                    str(OUT / f"showcase.light_depth.{light}.png")):
                raise SystemExit(f"cannot write the {light} light depth image")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
