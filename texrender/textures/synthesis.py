"""Texture synthesis by non-parametric sampling (Efros and Leung, ICCV 1999).

Grows a texture of any size from a small sample, pixel by pixel: every unfilled pixel that
touches the filled region is given the centre of a sample window that matches its known
neighbourhood. This is what ``texrender synth`` and the ``synth`` texture key run; the algorithm,
its parameters and measured timings are in ``docs/texture-synthesis.md``.

Algorithm (the paper's, with its constants):

1. A random 3x3 patch of the sample is copied to the centre of the output.
2. Layer by layer (onion peel), the unfilled pixels with a filled 8-neighbour are visited in
   order of decreasing number of filled pixels in their window, ties broken by a fixed random
   key per pixel. A pixel visited later in a layer sees the pixels filled before it.
3. For each, the Gaussian-weighted SSD (sigma = window / 6.4) between its filled neighbours and
   every candidate sample window is computed; one of the windows within ``1 + EPSILON`` of the
   best is picked at random and its centre copied, if that window's error (SSD per unit weight
   and channel) is below the current maximum error. A layer that fills nothing raises the
   maximum by ``MAX_ERROR_GROWTH``.

Parameters of :func:`synthesize`:

============  =====================  ===========================================================
name          default                meaning
============  =====================  ===========================================================
sample        --                     float32 (h, w) or (h, w, C), C in 1..4, values as stored
size          (256, 256)             output (width, height)
window        11                     odd neighbourhood size, 3..min(h, w) (any with wrap_sample)
seed          0                      0 .. 2**63 - 1; same seed, same output on any thread count
tileable      False                  neighbourhoods wrap around the output edges (a torus), so
                                     the result repeats seamlessly (``wrap = "repeat"``)
wrap_sample   False                  candidate windows also wrap around the sample edges: h*w
                                     candidates instead of (h-window+1)*(w-window+1); for small,
                                     themselves tileable samples
progress      None                   called as ``progress(filled, total)`` after every layer
============  =====================  ===========================================================

The values are copied, never mixed, so the output holds exactly the sample's values in the
sample's encoding (sRGB-encoded for an 8-bit PNG): decode them as the sample file would be.

Determinism and parallelism: random draws come from a counter-based hash of ``(seed, stream,
counter)`` (splitmix64), never from a stateful generator. A layer is split by column into one
lane per thread; a lane runs its pixels in order, in parallel with the others, except those
whose window holds an earlier pixel of another lane (or one that waits), which run serially
afterwards. Every pixel therefore sees exactly what the one-pixel-at-a-time algorithm shows it,
and the output is bit-identical for any thread count (tested against a sequential NumPy
transcription of the paper).

:func:`synthesize_cached` keys a ``.npy`` file by the sample file's SHA-256, the parameters and
:data:`ALGORITHM_VERSION`, so a re-render does not synthesize again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from texrender.errors import ImageError, UsageError
from texrender.jit import kernel, parallel_kernel, prange, set_threads

log = logging.getLogger(__name__)

ALGORITHM_VERSION = 1
"""Part of every cache key: bump it whenever a change alters any synthesized value."""

EPSILON = 0.1
"""Candidates within (1 + EPSILON) of the best SSD are equally likely (the paper's value)."""

MAX_ERROR = 0.3
"""Initial acceptance threshold on a match's SSD per unit weight and channel (the paper's)."""

MAX_ERROR_GROWTH = 1.1
"""Factor the threshold grows by after a layer in which no pixel was accepted (the paper's)."""

SIGMA_PER_WINDOW = 6.4
"""Gaussian sigma = window / SIGMA_PER_WINDOW (the paper's choice)."""

SEED_SIZE = 3  # the paper's 3x3 seed patch
MAX_SIDE = 8192  # a grey 8192x8192 at window 11 already takes tens of minutes
MAX_WINDOW = 101  # already ~100x the cost of window 11; far past any useful neighbourhood
MAX_SEED = 2 ** 63 - 1  # fits a TOML integer

_STREAM_TIES = 0
_STREAM_CHOICE = 1
_STREAM_SEED_PATCH = 2


# ------------------------------------------------------------------------- random numbers

@kernel
def _mix64(z):
    """splitmix64's finaliser: a bijective avalanche on uint64."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@kernel
def random_u64(seed, stream, counter):
    """The ``counter``-th uint64 of random ``stream`` for ``seed``: a pure function (no state).

    0x9E3779B97F4A7C15 is splitmix64's increment (2**64 / golden ratio); it keeps seed 0 and
    counter 0 away from the fixed point 0 of :func:`_mix64`.
    """
    key = _mix64(np.uint64(seed) + np.uint64(0x9E3779B97F4A7C15))
    index = np.uint64(counter) * np.uint64(4) + np.uint64(stream)
    return _mix64(key ^ _mix64(index + np.uint64(0x9E3779B97F4A7C15)))


@kernel
def _tie_keys_kernel(seed, keys):
    for i in range(keys.shape[0]):
        keys[i] = random_u64(seed, _STREAM_TIES, i)


# ------------------------------------------------------------------------- growth kernels

@kernel
def _wrap_or_skip(i, n, tileable):
    """``i`` on an axis of ``n`` pixels: wrapped on a torus, else -1 when outside."""
    if tileable:
        return i % n
    if i < 0 or i >= n:
        return -1
    return i


@kernel
def _frontier_kernel(known, radius, tileable, counts):
    """counts[y, x] = filled pixels in the window of each unfilled pixel with a filled
    8-neighbour, 0 for every other pixel. Outside the output is unfilled unless ``tileable``."""
    height, width = known.shape
    for y in range(height):
        for x in range(width):
            counts[y, x] = 0
            if known[y, x]:
                continue
            touching = False
            for dy in range(-1, 2):
                yy = _wrap_or_skip(y + dy, height, tileable)
                for dx in range(-1, 2):
                    xx = _wrap_or_skip(x + dx, width, tileable)
                    if yy >= 0 and xx >= 0 and known[yy, xx]:
                        touching = True
            if not touching:
                continue
            n = 0
            for dy in range(-radius, radius + 1):
                yy = _wrap_or_skip(y + dy, height, tileable)
                if yy < 0:
                    continue
                for dx in range(-radius, radius + 1):
                    xx = _wrap_or_skip(x + dx, width, tileable)
                    if xx >= 0 and known[yy, xx]:
                        n += 1
            counts[y, x] = n


@kernel
def _defer_kernel(order, lanes, radius, tileable, stamp, deferred):
    """Mark the pixels of a layer that must wait for the serial pass after the parallel one.

    Visited in ``order``, a pixel's template sees exactly the earlier pixels of the layer inside
    its window. Lane ``lanes[i]`` runs its pixels in order, in parallel with the other lanes,
    so pixel i may run there only if every earlier pixel in its window belongs to its own lane
    and does not wait itself; the others (``deferred[i] = 1``) run afterwards, serially in
    order. Both passes then give exactly the sequential result. ``stamp`` (H, W) is zero on
    entry and on return.
    """
    height, width = stamp.shape
    waits = -1
    for i in range(order.shape[0]):
        y = order[i] // width
        x = order[i] - y * width
        own = lanes[i] + 1
        late = False
        for dy in range(-radius, radius + 1):
            yy = _wrap_or_skip(y + dy, height, tileable)
            if yy < 0:
                continue
            for dx in range(-radius, radius + 1):
                xx = _wrap_or_skip(x + dx, width, tileable)
                if xx >= 0 and stamp[yy, xx] != 0 and stamp[yy, xx] != own:
                    late = True
        deferred[i] = 1 if late else 0
        stamp[y, x] = waits if late else own
    for i in range(order.shape[0]):
        y = order[i] // width
        stamp[y, order[i] - y * width] = 0


@kernel
def _fill_pixel(p, step, planes, pitch, cand_h, cand_w, gauss, out, known, tileable, seed,
                max_error, offsets, weights, template, err, matches):
    """Efros-Leung for output pixel ``p`` (flat index); returns 1 if it was filled, else 0.

    ``planes`` (C, Hs*pitch) holds the (padded) sample channel by channel, row pitch ``pitch``;
    candidate window (cy, cx), cy < cand_h, cx < cand_w, has its top-left texel at flat index
    ``cy * pitch + cx`` and its SSD in ``err[cy * pitch + cx]``, so each offset of the window is
    one contiguous run over all candidates (entries with cx >= cand_w are computed, then
    set to +inf). ``offsets``, ``weights``, ``template``, ``err`` and ``matches`` are this lane's
    scratch.
    """
    height, width, channels = out.shape
    window = gauss.shape[0]
    radius = window // 2
    y = p // width
    x = p - y * width
    n_known = 0
    total_weight = np.float32(0.0)
    for wy in range(window):
        yy = _wrap_or_skip(y + wy - radius, height, tileable)
        if yy < 0:
            continue
        for wx in range(window):
            xx = _wrap_or_skip(x + wx - radius, width, tileable)
            if xx >= 0 and known[yy, xx]:
                offsets[n_known] = wy * pitch + wx
                weights[n_known] = gauss[wy, wx]
                for c in range(channels):
                    template[n_known, c] = out[yy, xx, c]
                total_weight += gauss[wy, wx]
                n_known += 1

    n_err = err.shape[0]
    for j in range(n_err):
        err[j] = np.float32(0.0)
    for k in range(n_known):
        wk = weights[k]
        for c in range(channels):
            t = template[k, c]
            plane = planes[c]  # a 1-D row, so the slice below stays contiguous and vectorises
            s = plane[offsets[k]:offsets[k] + n_err]
            for j in range(n_err):
                d = s[j] - t
                err[j] += wk * d * d

    # Entries between rows (cx >= cand_w) are no candidates: +inf keeps them out of the min and
    # the matches, so both run over one contiguous, unrolled loop.
    for cy in range(cand_h - 1):
        gap = err[cy * pitch + cand_w:(cy + 1) * pitch]
        for j in range(gap.shape[0]):
            gap[j] = np.float32(np.inf)
    # Four independent minima break the compare-select dependency chain.
    b0 = np.float32(np.inf)
    b1 = b0
    b2 = b0
    b3 = b0
    n4 = n_err // 4 * 4
    for j in range(0, n4, 4):
        b0 = min(b0, err[j])
        b1 = min(b1, err[j + 1])
        b2 = min(b2, err[j + 2])
        b3 = min(b3, err[j + 3])
    for j in range(n4, n_err):
        b0 = min(b0, err[j])
    limit = min(min(b0, b1), min(b2, b3)) * np.float32(1.0 + EPSILON)
    n_match = 0
    for j in range(n_err):
        if err[j] <= limit:
            matches[n_match] = j
            n_match += 1
    chosen = matches[random_u64(seed, _STREAM_CHOICE, step) % np.uint64(n_match)]
    # The paper's test, on the SSD per unit weight and channel, kept free of a division.
    if not err[chosen] < max_error * total_weight * np.float32(channels):
        return 0
    centre = chosen + radius * pitch + radius
    for c in range(channels):
        out[y, x, c] = planes[c, centre]
    known[y, x] = 1
    return 1


@parallel_kernel
def _grow_layer_kernel(items, steps, starts, planes, pitch, cand_h, cand_w, gauss, out, known,
                       tileable, seed, max_error, offsets, weights, template, err, matches,
                       filled):
    """Fill one layer: lane l runs ``items[starts[l]:starts[l + 1]]`` in parallel with the
    other lanes, then ``items[starts[-2]:starts[-1]]`` (the deferred pixels) run serially.
    ``steps`` are the items' positions in the layer's sequential order (the random counter);
    the first axis of ``offsets`` ... ``matches`` is the lane; ``filled[i]`` is 1 where item i was.
    """
    n_lanes = starts.shape[0] - 2
    for lane in prange(n_lanes):
        for i in range(starts[lane], starts[lane + 1]):
            filled[i] = _fill_pixel(items[i], steps[i], planes, pitch, cand_h, cand_w, gauss,
                                    out, known, tileable, seed, max_error, offsets[lane],
                                    weights[lane], template[lane], err[lane], matches[lane])
    for i in range(starts[n_lanes], starts[n_lanes + 1]):
        filled[i] = _fill_pixel(items[i], steps[i], planes, pitch, cand_h, cand_w, gauss, out,
                                known, tileable, seed, max_error, offsets[0], weights[0],
                                template[0], err[0], matches[0])


# ------------------------------------------------------------------------- orchestrator

def gaussian_window(window: int) -> np.ndarray:
    """The paper's (window, window) float32 Gaussian, sigma = window / 6.4, peak 1."""
    sigma = window / SIGMA_PER_WINDOW
    d = np.arange(window, dtype=np.float64) - window // 2
    g = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2.0 * sigma * sigma))
    return g.astype(np.float32)


def _lane_count() -> int:
    """Parallel lanes per layer: one per worker thread (the result does not depend on it)."""
    return set_threads(None)


def _lanes_by_column(columns: np.ndarray, lanes: int) -> np.ndarray:
    """Lane of each pixel of a layer: ``lanes`` equal groups by column, so that lanes meet
    where few pixels do (a layer is a ring round the seed; columns cut it twice)."""
    rank = np.empty(columns.shape[0], dtype=np.int64)
    rank[np.argsort(columns, kind="stable")] = np.arange(columns.shape[0])
    return (rank * lanes // max(columns.shape[0], 1)).astype(np.int32)


def _int_param(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise UsageError(f"synthesis {name} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise UsageError(f"synthesis {name} must be in {lo}..{hi}, got {value}")
    return int(value)


def _check_sample(sample) -> np.ndarray:
    a = np.asarray(sample)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or not 1 <= a.shape[2] <= 4:
        raise UsageError(f"synthesis sample must be (h, w) or (h, w, C) with C in 1..4, "
                         f"got shape {np.shape(sample)}")
    if a.shape[0] < SEED_SIZE or a.shape[1] < SEED_SIZE:
        raise UsageError(f"synthesis sample must be at least {SEED_SIZE}x{SEED_SIZE}, "
                         f"got {a.shape[1]}x{a.shape[0]}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        raise UsageError("synthesis sample holds NaN or Inf values")
    return a


def _check_args(sample, size, window, seed, tileable, wrap_sample):
    sample = _check_sample(sample)
    h, w = sample.shape[:2]
    try:
        width, height = size
    except (TypeError, ValueError):
        raise UsageError(f"synthesis size must be (width, height), got {size!r}") from None
    width = _int_param("width", width, 1, MAX_SIDE)
    height = _int_param("height", height, 1, MAX_SIDE)
    window = _int_param("window", window, 3, MAX_WINDOW)
    if window % 2 == 0:
        raise UsageError(f"synthesis window must be odd, got {window}")
    if not wrap_sample and window > min(h, w):
        raise UsageError(f"synthesis window {window} is larger than the {w}x{h} sample; use a "
                         f"window of at most {min(h, w) - (1 - min(h, w) % 2)} or wrap_sample")
    if tileable and window > min(width, height):
        raise UsageError(f"a tileable {width}x{height} output needs a window of at most "
                         f"{min(width, height)}, got {window}")
    seed = _int_param("seed", seed, 0, MAX_SEED)
    return sample, (width, height), window, seed


def synthesize(sample, size=(256, 256), window: int = 11, seed: int = 0,
               tileable: bool = False, progress=None, *, wrap_sample: bool = False) -> np.ndarray:
    """Grow a (height, width, C) float32 texture from ``sample``; see the module docstring.

    Raises :class:`~texrender.errors.UsageError` for a bad sample or parameter.
    """
    sample, (width, height), window, seed = _check_args(sample, size, window, seed, tileable,
                                                          wrap_sample)
    h, w, channels = sample.shape
    radius = window // 2
    if wrap_sample:
        padded = np.pad(sample, ((radius, radius), (radius, radius), (0, 0)), mode="wrap")
        cand_h, cand_w = h, w
    else:
        padded = sample
        cand_h, cand_w = h - 2 * radius, w - 2 * radius
    pitch = padded.shape[1]
    planes = np.ascontiguousarray(padded.transpose(2, 0, 1).reshape(channels, -1))
    gauss = gaussian_window(window)

    out = np.zeros((height, width, channels), dtype=np.float32)
    known = np.zeros((height, width), dtype=np.uint8)
    sy = int(random_u64(seed, _STREAM_SEED_PATCH, 0) % np.uint64(h - SEED_SIZE + 1))
    sx = int(random_u64(seed, _STREAM_SEED_PATCH, 1) % np.uint64(w - SEED_SIZE + 1))
    ph, pw = min(SEED_SIZE, height), min(SEED_SIZE, width)
    oy, ox = (height - ph) // 2, (width - pw) // 2
    out[oy:oy + ph, ox:ox + pw] = sample[sy:sy + ph, sx:sx + pw]
    known[oy:oy + ph, ox:ox + pw] = 1

    counts = np.zeros((height, width), dtype=np.int32)
    stamp = np.zeros((height, width), dtype=np.int32)
    tie_keys = np.empty(height * width, dtype=np.uint64)
    _tie_keys_kernel(np.uint64(seed), tie_keys)
    lanes = _lane_count()
    offsets = np.empty((lanes, window * window), dtype=np.int64)
    weights = np.empty((lanes, window * window), dtype=np.float32)
    template = np.empty((lanes, window * window, channels), dtype=np.float32)
    err = np.empty((lanes, (cand_h - 1) * pitch + cand_w), dtype=np.float32)
    matches = np.empty(err.shape, dtype=np.int64)

    total = height * width
    n_filled = ph * pw
    max_error = MAX_ERROR
    step = 0
    if progress is not None:
        progress(n_filled, total)
    while n_filled < total:
        _frontier_kernel(known, radius, tileable, counts)
        front = np.flatnonzero(counts)
        order = front[np.lexsort((tie_keys[front], -counts.ravel()[front]))]
        lane = _lanes_by_column(order % width, lanes)
        deferred = np.empty(order.shape[0], dtype=np.uint8)
        _defer_kernel(order, lane, radius, tileable, stamp, deferred)
        # Run order: each lane's pixels in sequence order, lane by lane, then the deferred ones.
        group = np.where(deferred == 1, lanes, lane)
        run = np.argsort(group, kind="stable")
        starts = np.searchsorted(group[run], np.arange(lanes + 2)).astype(np.int64)
        filled = np.zeros(order.shape[0], dtype=np.uint8)
        _grow_layer_kernel(order[run], (step + run).astype(np.int64), starts, planes, pitch,
                           cand_h, cand_w, gauss, out, known, tileable, np.uint64(seed),
                           np.float32(max_error), offsets, weights, template, err, matches,
                           filled)
        step += order.shape[0]
        n_new = int(filled.sum())
        n_filled += n_new
        if n_new == 0:
            max_error *= MAX_ERROR_GROWTH
        if progress is not None:
            progress(n_filled, total)
    return out


# ------------------------------------------------------------------------- cache

def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/texrender/synth``, else ``~/.cache/texrender/synth``."""
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "texrender" / "synth"


def cache_key(sample_bytes: bytes, size, window: int, seed: int, tileable: bool,
              wrap_sample: bool = False) -> str:
    """Hex digest naming the cache file of one synthesis."""
    params = {"sample_sha256": hashlib.sha256(sample_bytes).hexdigest(),
              "size": [int(size[0]), int(size[1])], "window": int(window), "seed": int(seed),
              "tileable": bool(tileable), "wrap_sample": bool(wrap_sample),
              "version": ALGORITHM_VERSION}
    return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()


def _read_cached(path: Path, shape_hw) -> np.ndarray | None:
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if a.dtype != np.float32 or a.ndim != 3 or a.shape[:2] != tuple(shape_hw):
        return None
    return a


def _write_cached(path: Path, array: np.ndarray) -> None:
    temp = path.with_name(f".{path.stem}.tmp-{secrets.token_hex(4)}.npy")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(temp, array, allow_pickle=False)
        os.replace(temp, path)
    except OSError as error:
        temp.unlink(missing_ok=True)
        log.warning("cannot write synthesis cache %s: %s", path, error)


def synthesize_cached(sample_path, size, window: int = 11, seed: int = 0,
                      tileable: bool = False, cache_dir=None, *, wrap_sample: bool = False,
                      progress=None) -> np.ndarray:
    """:func:`synthesize` from an image file, through a cache of ``.npy`` files.

    The sample is read with :func:`~texrender.textures.image_io.load_image` (values as stored).
    The cache file (in ``cache_dir``, default :func:`default_cache_dir`) is named by
    :func:`cache_key`; a missing, unreadable or mismatched file is recomputed and replaced
    atomically. An unwritable cache only logs a warning.
    """
    from texrender.textures.image_io import load_image

    sample_path = Path(sample_path)
    try:
        sample_bytes = sample_path.read_bytes()
    except OSError as error:
        raise ImageError(f"cannot read image {sample_path}: {error.strerror or error}") from None
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    path = cache_dir / f"{cache_key(sample_bytes, size, window, seed, tileable, wrap_sample)}.npy"
    cached = _read_cached(path, (size[1], size[0]))
    if cached is not None:
        return cached
    pixels = load_image(sample_path).pixels
    result = synthesize(pixels, size=size, window=window, seed=seed, tileable=tileable,
                        progress=progress, wrap_sample=wrap_sample)
    _write_cached(path, result)
    return result


# ------------------------------------------------------------------------- writing

_CHANNEL_NAMES = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}


def write_texture(path, pixels: np.ndarray) -> Path:
    """Write a synthesized (H, W, C) texture as PNG (8-bit, values as they are) or EXR (float),
    atomically; no colour conversion, so a PNG sample gives back a PNG of the same encoding."""
    from texrender.output.writers import _to_8bit, _write_image, atomic_paths, check_writable

    path = check_writable(path)
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    height, width, channels = pixels.shape
    if path.suffix.lower() == ".png":
        data, spec = _to_8bit(pixels), oiio.ImageSpec(width, height, channels, oiio.UINT8)
    else:
        data, spec = pixels, oiio.ImageSpec(width, height, channels, oiio.FLOAT)
        spec.attribute("compression", "zip")
    spec.channelnames = _CHANNEL_NAMES[channels]
    with atomic_paths([path]) as (temp,):
        _write_image(temp, spec, data)
    return path
