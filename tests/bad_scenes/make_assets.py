"""Regenerate the broken assets the bad-scene corpus refers to (deterministic bytes).

    .venv/bin/python tests/bad_scenes/make_assets.py

Each file is broken in one way: cut short (PNG, JPEG, EXR, OBJ, PLY), not an image at all, an
image header that declares absurd dimensions, a valid image wider than a texture may be, and OBJ files with NaN or huge coordinates.
The "unreadable" asset (a directory where a file should be) is made by the test itself.
"""

from __future__ import annotations

import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

ASSETS = Path(__file__).resolve().parent / "assets"


def _image_bytes(ext: str, fmt) -> bytes:
    rng = np.random.default_rng(9)
    pixels = rng.random((32, 32, 3)).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / f"full.{ext}")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(32, 32, 3, fmt))
        out.write_image(pixels if fmt in (oiio.HALF, oiio.FLOAT) else
                        (pixels * 255).astype(np.uint8))
        out.close()
        return Path(path).read_bytes()


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(
        ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def huge_png_header() -> bytes:
    """A PNG whose (valid) header declares 40000 x 40000 RGB pixels (under OIIO's own limit), with one tiny IDAT."""
    ihdr = struct.pack(">IIBBBBB", 40_000, 40_000, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr)
            + _png_chunk(b"IDAT", zlib.compress(b"\x00" * 16)) + _png_chunk(b"IEND", b""))


def wide_png() -> bytes:
    """A valid, tiny (compressed) 16400 x 2 black PNG: wider than a texture may be."""
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "wide.png")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(16400, 2, 3, oiio.UINT8))
        out.write_image(np.zeros((2, 16400, 3), np.uint8))
        out.close()
        return Path(path).read_bytes()


QUAD_OBJ = """# a unit quad
v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
f 1/1 2/2 3/3
f 1/1 3/3 4/4
"""


def ply_binary(vertices: int = 4, faces: int = 2) -> bytes:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {vertices}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {faces}\nproperty list uchar int vertex_indices\nend_header\n")
    body = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], "<f4").tobytes()
    for tri in ((0, 1, 2), (0, 2, 3)):
        body += struct.pack("<B3i", 3, *tri)
    return header.encode() + body


def main() -> None:
    ASSETS.mkdir(exist_ok=True)
    files = {
        "truncated.png": _image_bytes("png", oiio.UINT8)[:300],
        "truncated.jpg": _image_bytes("jpg", oiio.UINT8)[:400],
        "truncated.exr": _image_bytes("exr", oiio.HALF)[:600],
        "not_an_image.png": b"this is a text file, not a PNG\n",
        "huge_header.png": huge_png_header(),
        # Cut inside the second face line: "f 1/1 3/3" has two corners.
        "truncated.obj": QUAD_OBJ[: QUAD_OBJ.rindex("4/4")].encode(),
        "truncated.ply": ply_binary()[:-7],
        "nan.obj": QUAD_OBJ.replace("v 1 0 1", "v 1 nan 1").encode(),
        "huge.obj": QUAD_OBJ.replace("v 1 0 1", "v 1 1e30 1").encode(),
        "quad.obj": QUAD_OBJ.encode(),
        "good.png": _image_bytes("png", oiio.UINT8),
        "wide.png": wide_png(),
    }
    for name, data in files.items():
        (ASSETS / name).write_bytes(data)


if __name__ == "__main__":
    main()
