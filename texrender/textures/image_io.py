"""Reading texture images with OpenImageIO.

Every format OIIO reads (PNG, JPEG, EXR, HDR, TIFF, ...) comes back as float32 ``(H, W, C)``,
row 0 at the top, integer formats scaled to [0, 1]. Colour decoding (sRGB or not) is the
caller's choice: :class:`LoadedImage` says whether the file stored floats, which is what
``colorspace = "auto"`` decides on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from texrender.errors import ImageError

_FLOAT_BASETYPES = (oiio.BASETYPE.HALF, oiio.BASETYPE.FLOAT, oiio.BASETYPE.DOUBLE)
_EIGHT_BIT = (oiio.BASETYPE.UINT8, oiio.BASETYPE.UCHAR)  # the same type under two names
_UNIT8 = np.arange(256, dtype=np.float32) * np.float32(1.0 / 255.0)  # code k as OIIO reads it


@dataclass(frozen=True)
class LoadedImage:
    """Pixels of an image's first subimage, with what the file said about them."""

    pixels: np.ndarray  # float32 (H, W, C), row 0 = top
    channels: int
    is_float: bool  # the file stores half/float/double (so its values are linear already)
    channel_names: tuple[str, ...]
    # The file's 8-bit codes (H, W, C) when every kept channel is 8-bit: sRGB decoding is then
    # one table lookup per texel instead of a pow() (``pixels`` is exactly codes / 255).
    codes: np.ndarray | None = None


def _select_channels(names: tuple[str, ...]) -> list[int]:
    """Indices of the colour channels to keep: R,G,B(,A) or Y(,A) by name, else by position."""
    index = {n: i for i, n in enumerate(names)}
    if all(c in index for c in "RGB"):
        return [index[c] for c in "RGBA" if c in index]
    if "Y" in index:
        return [index[c] for c in "YA" if c in index]
    # A layered EXR (diffuse.R, ...): the first layer that has R, G and B.
    for name in names:
        layer = name.rpartition(".")[0]
        if layer and all(f"{layer}.{c}" in index for c in "RGB"):
            return [index[f"{layer}.{c}"] for c in "RGBA" if f"{layer}.{c}" in index]
    if len(names) <= 2:
        return list(range(len(names)))
    return [0, 1, 2]


def _one_line(message: str) -> str:
    return "; ".join(line.strip() for line in message.splitlines() if line.strip())


def load_image(path) -> LoadedImage:
    """Read the first subimage of ``path`` as float32 (H, W, C) with C in 1..4.

    1 channel is grey, 2 grey + alpha, 3 RGB, 4 RGBA. Raises :class:`ImageError` naming the
    path and OIIO's message when the file is missing, not an image, or truncated.
    """
    path = Path(path)
    config = oiio.ImageSpec()
    # Keep the file's straight (unassociated) colour: OIIO would otherwise premultiply PNG/TIFF
    # colour by alpha on read, and a texel's colour must not depend on its alpha.
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise ImageError(f"cannot read image {path}: "
                         f"{_one_line(oiio.geterror()) or 'unknown error'}")
    try:
        spec = inp.spec()
        names = tuple(spec.channelnames)
        formats = list(spec.channelformats) or [spec.format] * spec.nchannels
        eight_bit = all(f.basetype in _EIGHT_BIT for f in formats)
        pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.UINT8 if eight_bit else oiio.FLOAT)
        if pixels is None or inp.has_error:
            message = inp.geterror() or oiio.geterror() or "read failed"
            raise ImageError(f"cannot read image {path}: {_one_line(message)}")
    finally:
        inp.close()
    keep = _select_channels(names)
    is_float = any(formats[i].basetype in _FLOAT_BASETYPES for i in keep)
    shape = (spec.height, spec.width, spec.nchannels)
    codes = None
    if eight_bit:
        codes = np.ascontiguousarray(np.asarray(pixels, dtype=np.uint8).reshape(shape)[:, :, keep])
        pixels = _UNIT8[codes]
    else:
        pixels = np.ascontiguousarray(np.asarray(pixels, dtype=np.float32).reshape(shape)[:, :, keep])
    return LoadedImage(pixels=pixels, channels=len(keep), is_float=is_float,
                       channel_names=tuple(names[i] for i in keep), codes=codes)
