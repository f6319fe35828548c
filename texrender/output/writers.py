"""EXR and PNG writers: what a render leaves on disk.

- EXR: one file, channels ``R, G, B[, A]`` then each AOV's ``layer.channel`` names (the
  registry in :mod:`texrender.output.aovs`), half by default, full-precision AOVs (depth) as
  float32 through per-channel formats.
- PNG: 8-bit sRGB beauty plus ``<stem>.<aov>.png`` per AOV, remapped as the registry says.

Every file is written to a temporary file in the target directory and renamed over the target
(``os.replace``) only when complete; a set of PNGs is renamed together after all of them were
written, so a failure leaves neither partial files nor a partial set, and an existing output is
untouched. No file ever contains NaN/Inf: non-finite values are written as 0 and counted.
"""

from __future__ import annotations

import logging
import os
import secrets
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from texrender.errors import ImageError, UsageError
from texrender.output.aovs import aov_spec
from texrender.textures.color import linear_to_srgb

log = logging.getLogger(__name__)

EXTENSIONS = (".exr", ".png")
_HALF_MAX = 65504.0  # largest finite half; beyond it a half channel would store Inf


def check_writable(path) -> Path:
    """Raise UsageError unless ``path`` has a known extension and its directory is writable."""
    path = Path(path)
    if path.suffix.lower() not in EXTENSIONS:
        raise UsageError(f"cannot write {path}: unknown extension {path.suffix or '(none)'!r}; "
                         f"use one of {', '.join(EXTENSIONS)}")
    directory = path.parent
    if not directory.is_dir():
        raise UsageError(f"cannot write {path}: directory {directory} does not exist")
    if path.is_dir():
        raise UsageError(f"cannot write {path}: it is a directory")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write {path}: directory {directory} is not writable")
    return path


def _temp_path(path: Path) -> Path:
    # The real extension stays last so OIIO picks the format from the name.
    return path.with_name(f".{path.name}.tmp-{secrets.token_hex(4)}{path.suffix}")


@contextmanager
def atomic_paths(paths: list[Path]):
    """Yield temporary paths for ``paths``; rename them all over ``paths`` on success, remove
    them on any failure (or interrupt). Every file texrender writes goes through here."""
    temps = [_temp_path(p) for p in paths]
    try:
        yield temps
        for temp, final in zip(temps, paths):
            os.replace(temp, final)
    except BaseException:
        for temp in temps:
            temp.unlink(missing_ok=True)
        raise


def write_text(path, text: str) -> Path:
    """Write a text file atomically (creating its directory): reports, tables, docs."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_paths([path]) as (temp,):
        temp.write_text(text, encoding="utf-8")
    return path


def _shaped(path: Path, spec, pixels) -> np.ndarray:
    """``pixels`` as a contiguous (H, W, C) array that matches ``spec``, or ValueError.

    OIIO's ``write_image`` takes a flat buffer and trusts the spec: a 2-D (H, W) array is
    scrambled on write (OIIO 3.2 reads it as W rows of H), and a wrong shape would be read
    with the wrong stride. So a 2-D array becomes one channel when the spec has one, and any
    other mismatch is refused before the file is opened.
    """
    pixels = np.asarray(pixels)
    if pixels.ndim == 2 and spec.nchannels == 1:
        pixels = pixels[:, :, None]
    expected = (spec.height, spec.width, spec.nchannels)
    if pixels.shape != expected:
        raise ValueError(f"cannot write {path}: pixels are {pixels.shape}, the image is "
                         f"{expected} (height, width, channels)")
    return np.ascontiguousarray(pixels)


def _write_image(path: Path, spec, pixels: np.ndarray) -> None:
    """Write ``pixels`` (H, W, C), or (H, W) for one channel, to ``path`` with OIIO;
    ValueError if the shape does not match ``spec``, ImageError with OIIO's message."""
    pixels = _shaped(path, spec, pixels)
    if path.suffix.lower() == ".png":
        # Our colour is straight (unassociated) alpha: without this OIIO takes a PNG's colour
        # as premultiplied and divides it by alpha on write (code 1 at alpha 3 became 85).
        spec.attribute("oiio:UnassociatedAlpha", 1)
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise ImageError(f"cannot write {path}: {oiio.geterror() or 'no writer for this format'}")
    try:
        if not out.open(str(path), spec) or not out.write_image(pixels):
            raise ImageError(f"cannot write {path}: {out.geterror() or oiio.geterror()}")
    finally:
        out.close()


# The stored numeric type of each ``write_image`` format name.
IMAGE_FORMATS = {"uint8": oiio.UINT8, "uint16": oiio.UINT16, "half": oiio.HALF,
                 "float": oiio.FLOAT}
_DTYPE_FORMATS = {np.dtype(np.uint8): "uint8", np.dtype(np.uint16): "uint16",
                  np.dtype(np.float16): "half", np.dtype(np.float32): "float"}


def write_image(path, pixels, *, format: str | None = None, channelnames=None,
                attributes=None) -> Path:
    """Write ``pixels`` ((H, W) for one channel, or (H, W, C)) to ``path`` as they are, atomically.

    ``format`` is the stored type (``uint8``, ``uint16``, ``half``, ``float``); by default the
    array's own (uint8, uint16, float16, float32). Integer formats store the values OIIO's
    conversion gives: integer arrays as they are, float arrays in [0, 1] scaled to the full
    range. No colour conversion. ``attributes`` are written to the header (``compression``,
    ...). This is the writer for assets and test inputs: every shape is checked against the
    spec (see :func:`_shaped`).
    """
    path = Path(path)
    pixels = np.asarray(pixels)
    if pixels.ndim not in (2, 3):
        raise ValueError(f"cannot write {path}: pixels must be (H, W) or (H, W, C), "
                         f"got {pixels.shape}")
    if format is None:
        format = _DTYPE_FORMATS.get(pixels.dtype)
        if format is None:
            raise ValueError(f"cannot write {path}: give a format for {pixels.dtype} pixels")
    if format not in IMAGE_FORMATS:
        raise ValueError(f"cannot write {path}: unknown format {format!r}; use one of "
                         f"{', '.join(IMAGE_FORMATS)}")
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], channels, IMAGE_FORMATS[format])
    if channelnames is not None:
        spec.channelnames = tuple(channelnames)
    for key, value in (attributes or {}).items():
        spec.attribute(str(key), value)
    with atomic_paths([path]) as (temp,):
        _write_image(temp, spec, pixels)
    return path


def _finite(a: np.ndarray) -> tuple[np.ndarray, int]:
    """``a`` as float32 with NaN/Inf replaced by 0, and how many were replaced."""
    a = np.asarray(a, dtype=np.float32)
    bad = ~np.isfinite(a)
    count = int(bad.sum())
    if count:
        a = np.where(bad, np.float32(0.0), a)
    return a, count


def _check_beauty(beauty, alpha) -> tuple[int, int]:
    shape = np.shape(beauty)
    if len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"beauty must be (H, W, 3), got {shape}")
    if alpha is not None and np.shape(alpha) != shape[:2]:
        raise ValueError(f"alpha must be {shape[:2]}, got {np.shape(alpha)}")
    return shape[0], shape[1]


def _to_8bit(display: np.ndarray) -> np.ndarray:
    """Display values in [0, 1] (clipped) to uint8, rounding half up."""
    return np.floor(np.clip(display, 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(
        np.uint8)


def _exr_image(beauty, alpha, aovs, half: bool, metadata):
    height, width = _check_beauty(beauty, alpha)
    names = ["R", "G", "B"]
    full = [False, False, False]
    planes = [np.asarray(beauty, dtype=np.float32)]
    if alpha is not None:
        names.append("A")
        full.append(False)
        planes.append(np.asarray(alpha, dtype=np.float32)[:, :, None])
    for name, array in (aovs or {}).items():
        spec = aov_spec(name)
        if isinstance(array, dict):  # a layer whose channels are named per render
            channel_names = [f"{spec.layer}.{k}" for k in array]
            values = np.stack([np.asarray(v, dtype=np.float32) for v in array.values()], axis=2) \
                if array else np.zeros((height, width, 0), np.float32)
        else:
            channel_names = list(spec.channel_names)
            values = spec.as_channels(array)
        if values.shape[:2] != (height, width):
            raise ValueError(f"AOV {name!r} is {values.shape[:2]}, the image {(height, width)}")
        names.extend(channel_names)
        full.extend([spec.full_precision] * len(channel_names))
        planes.append(values)
    pixels, bad = _finite(np.concatenate(planes, axis=2))
    spec = oiio.ImageSpec(width, height, len(names), oiio.HALF if half else oiio.FLOAT)
    spec.channelnames = tuple(names)
    if half:
        formats = [oiio.TypeFloat if f else oiio.TypeHalf for f in full]
        spec.channelformats = tuple(formats)
        is_half = ~np.asarray(full)
        pixels[:, :, is_half] = np.clip(pixels[:, :, is_half], -_HALF_MAX, _HALF_MAX)
    spec.attribute("compression", "zip")
    for key, value in (metadata or {}).items():
        spec.attribute(str(key), value if isinstance(value, (int, float, str)) else str(value))
    return spec, pixels, bad


def _png_beauty(beauty, exposure: float):
    _check_beauty(beauty, None)
    linear, bad = _finite(beauty)
    display = linear_to_srgb(np.clip(linear * np.float32(2.0 ** exposure), 0.0, 1.0))
    return _to_8bit(display), bad


def _png_aov(name: str, array, alpha):
    spec = aov_spec(name)
    values = spec.as_channels(array)
    finite = np.isfinite(values).all(axis=2)
    bad = int((~np.isfinite(values)).sum())
    if alpha is not None and np.shape(alpha) != values.shape[:2]:
        raise ValueError(f"alpha must be {values.shape[:2]}, got {np.shape(alpha)}")
    covered = finite if alpha is None else finite & (np.asarray(alpha) > 0)
    values = np.where(np.isfinite(values), values, np.float32(0.0))
    return _to_8bit(spec.to_png(values, covered)), bad


def _png_spec(pixels: np.ndarray):
    height, width, channels = pixels.shape
    return oiio.ImageSpec(width, height, channels, oiio.UINT8)


def _report(path: Path, bad: int) -> int:
    if bad:
        log.warning("%s: %d non-finite values written as 0", path, bad)
    return bad


def write_exr(path, beauty, alpha=None, aovs=None, half: bool = True, metadata=None) -> int:
    """Write one multi-channel EXR atomically; returns the number of NaN/Inf written as 0."""
    path = Path(path)
    spec, pixels, bad = _exr_image(beauty, alpha, aovs, half, metadata)
    with atomic_paths([path]) as (temp,):
        _write_image(temp, spec, pixels)
    return _report(path, bad)


def write_png(path, beauty, exposure: float = 0.0) -> int:
    """Write an 8-bit sRGB PNG of linear ``beauty`` times ``2**exposure``, atomically."""
    path = Path(path)
    pixels, bad = _png_beauty(beauty, exposure)
    with atomic_paths([path]) as (temp,):
        _write_image(temp, _png_spec(pixels), pixels)
    return _report(path, bad)


def write_aov_png(path, name: str, array, alpha=None) -> int:
    """Write AOV ``name`` as an 8-bit PNG with the registry's remap, atomically."""
    path = Path(path)
    pixels, bad = _png_aov(name, array, alpha)
    with atomic_paths([path]) as (temp,):
        _write_image(temp, _png_spec(pixels), pixels)
    return _report(path, bad)


def write_light_depth(path, light: str, depth) -> Path:
    """A shadow map's depth as ``<stem>.light_depth.<light>.exr`` (float32 ``Z``) or ``.png``
    (remapped: near dark, far light) beside ``path``; returns the file written."""
    path = Path(path)
    target = aov_png_path(path, f"light_depth.{light}")
    d = np.asarray(depth, dtype=np.float32)
    if path.suffix.lower() == ".exr":
        spec = oiio.ImageSpec(d.shape[1], d.shape[0], 1, oiio.FLOAT)
        spec.channelnames = ("Z",)
        spec.attribute("compression", "zip")
        pixels, bad = _finite(d[:, :, None])
    else:
        pixels, bad = _png_aov("light_depth", d, None)
        spec = _png_spec(pixels)
    with atomic_paths([target]) as (temp,):
        _write_image(temp, spec, pixels)
    _report(target, bad)
    return target


def aov_png_path(path, name: str) -> Path:
    """``out.png`` -> ``out.<name>.png``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.{name}{path.suffix}")


def write_outputs(path, beauty, alpha=None, aovs=None, half: bool = True,
                  exposure: float = 0.0, metadata=None) -> list[Path]:
    """Write the render by ``path``'s extension; returns the files written.

    ``.exr``: one file with beauty, alpha and every AOV. ``.png``: the beauty plus
    ``<stem>.<aov>.png`` per AOV, all renamed into place together. ``metadata`` (EXR
    attributes) is ignored for PNG.
    """
    path = check_writable(path)
    aovs = aovs or {}
    if path.suffix.lower() == ".exr":
        write_exr(path, beauty, alpha, aovs, half=half, metadata=metadata)
        return [path]
    images = [(path, *_png_beauty(beauty, exposure))]
    for name, array in aovs.items():
        if isinstance(array, dict):
            for channel, plane in array.items():
                images.append((aov_png_path(path, f"{name}.{channel}"),
                               *_png_aov(name, plane, alpha)))
        else:
            images.append((aov_png_path(path, name), *_png_aov(name, array, alpha)))
    finals = [p for p, _, _ in images]
    with atomic_paths(finals) as temps:
        for temp, (_, pixels, _) in zip(temps, images):
            _write_image(temp, _png_spec(pixels), pixels)
    for final, _, bad in images:
        _report(final, bad)
    return finals
