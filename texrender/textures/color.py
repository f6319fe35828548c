"""sRGB transfer functions (IEC 61966-2-1), used to decode 8-bit textures and encode PNGs.

Both curves are the exact piecewise definitions, evaluated in float64 and returned as float32, so
``srgb_to_linear(linear_to_srgb(x))`` returns ``x`` to within float32 rounding.
"""

from __future__ import annotations

import functools

import numpy as np

# The standard's breakpoints; 0.04045 / 12.92 = 0.00313080... differs from 0.0031308 by 5e-11,
# the standard's own (harmless) discontinuity.
_ENCODED_KNEE = 0.04045
_LINEAR_KNEE = 0.0031308


def _srgb_to_linear_exact(e: np.ndarray) -> np.ndarray:
    e = np.asarray(e, dtype=np.float64)
    lin = np.where(e <= _ENCODED_KNEE, e / 12.92,
                   ((np.maximum(e, _ENCODED_KNEE) + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


_LUT_MIN_SIZE = 1 << 16  # below this the direct formula is as fast as building a table


def srgb_to_linear(x) -> np.ndarray:
    """Decode sRGB-encoded values to linear (float32 in, float32 out; any shape).

    Large images read from 8- or 16-bit files hold only the values k * (1 / 255) (or 65535):
    those go through a lookup table of the same formula, which gives identical results about
    20x faster than pow() on every texel.
    """
    x = np.asarray(x, dtype=np.float32)
    if x.size >= _LUT_MIN_SIZE:
        for levels, dtype in ((255, np.uint8), (65535, np.uint16)):
            q = np.rint(x * np.float32(levels))
            if (q >= 0).all() and (q <= levels).all():
                codes = q.astype(dtype)
                # OIIO reads code k as k * (1 / levels) in float32.
                table = np.arange(levels + 1, dtype=np.float32) * np.float32(1.0 / levels)
                if np.array_equal(table[codes], x):
                    return _srgb_to_linear_exact(table)[codes]
    e = np.asarray(x, dtype=np.float64)
    lin = np.where(e <= _ENCODED_KNEE, e / 12.92,
                   ((np.maximum(e, _ENCODED_KNEE) + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


@functools.lru_cache(maxsize=1)
def srgb8_to_linear_table() -> np.ndarray:
    """Linear float32 value of each 8-bit sRGB code k: the exact curve at the value OIIO reads
    for it, float32(k) * float32(1 / 255) (which differs from k / 255 in the last bit for
    about half the codes)."""
    return _srgb_to_linear_exact(np.arange(256, dtype=np.float32) * np.float32(1.0 / 255.0))


def linear_to_srgb(x) -> np.ndarray:
    """Encode linear values as sRGB (float32 in, float32 out; any shape; no clipping)."""
    lin = np.asarray(x, dtype=np.float64)
    e = np.where(lin <= _LINEAR_KNEE, lin * 12.92,
                 1.055 * np.maximum(lin, _LINEAR_KNEE) ** (1.0 / 2.4) - 0.055)
    return e.astype(np.float32)
