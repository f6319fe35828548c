"""The one place numba options live.

Every kernel in texrender is decorated with :data:`kernel` (serial) or :data:`parallel_kernel`
(``prange`` loops over work items that own their output: screen tiles, rows, texels).

Caching
-------
``cache=True`` everywhere, so a second process starts warm. Numba keys a cached kernel on the
source of *its own* file only: editing a jitted helper in another module leaves callers stale.
We therefore point numba's cache at a directory named after a hash of every file a kernel can
depend on (:func:`kernel_sources`), so any edit to kernel source gives a fresh cache (old ones
are pruned) while edits to orchestration code keep it. A user who
sets ``NUMBA_CACHE_DIR`` gets the same scheme below that directory.

fastmath
--------
A fixed flag set per build (determinism needs the same choice in every run): FMA contraction,
reassociation and approximate functions, but *not* ``nnan``/``ninf``, so that the NaN/Inf guards
that keep images finite are not compiled away.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_KEEP_CACHES = 3  # how many source-hash cache dirs survive pruning


_KERNEL_MARK = re.compile(rb"^@\w*kernel\b", re.M)
_IMPORT = re.compile(rb"^from (texrender(?:\.\w+)*) import ([\w ,()]+)", re.M)


def _module_file(name: str) -> Path | None:
    rel = Path(*name.split(".")[1:])
    for cand in (_PACKAGE_DIR / rel.with_suffix(".py"), _PACKAGE_DIR / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _imported_files(src: bytes) -> set[Path]:
    """Package files named by the top-level ``from texrender.x import y`` lines of ``src``."""
    out = set()
    for mod, names in _IMPORT.findall(src):
        mod = mod.decode()
        for cand in [mod] + [f"{mod}.{n.strip()}" for n in names.decode().strip("()").split(",")]:
            f = _module_file(cand.split(" as ")[0].strip())
            if f is not None:
                out.add(f)
    return out


def kernel_sources() -> list[Path]:
    """The files whose content a compiled kernel can depend on.

    Kernel files (a ``@kernel``-style decorator at column 0), plus two levels of the modules
    they import: a kernel sees its module's globals, which are frozen into the machine code,
    and those globals may be computed from the next module's. Orchestration code (api,
    pipeline, scene loading, outputs, CLI) is outside this set, so editing it keeps the cache.
    """
    files = {p: p.read_bytes() for p in _PACKAGE_DIR.rglob("*.py")}
    chosen = {p for p, src in files.items() if _KERNEL_MARK.search(src)}
    chosen.add(Path(__file__).resolve())
    frontier = set(chosen)
    for _ in range(2):
        frontier = set().union(*(_imported_files(files[p]) for p in frontier if p in files))
        chosen |= frontier
    return sorted(chosen)


def _source_hash() -> str:
    h = hashlib.sha1()
    for path in kernel_sources():
        h.update(str(path.relative_to(_PACKAGE_DIR)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_root() -> Path:
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "texrender" / "numba"


def _prune(root: Path, keep: str) -> None:
    try:
        dirs = [d for d in root.iterdir() if d.is_dir() and d.name.startswith("src-")]
    except OSError:
        return
    dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    for d in dirs[_KEEP_CACHES:]:
        if d.name != keep:
            shutil.rmtree(d, ignore_errors=True)


CACHE_DIR = _cache_root() / f"src-{_source_hash()}"

import numba  # noqa: E402  (numba must see the cache dir before any kernel is decorated)

numba.config.CACHE_DIR = str(CACHE_DIR)
if not CACHE_DIR.exists():
    try:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        _prune(CACHE_DIR.parent, CACHE_DIR.name)
    except OSError:
        pass  # numba falls back to not caching; rendering still works

FASTMATH = frozenset({"contract", "afn", "reassoc", "nsz", "arcp"})

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", fastmath=set(FASTMATH))

kernel = numba.njit(**_OPTIONS)
"""Serial kernel or device function (inlined into callers by LLVM where small)."""

device_kernel = numba.njit(_nrt=False, **_OPTIONS)
"""Per-pixel device function that stays a real call (too big to inline), compiled without
numba's reference counting. Numba increfs every array a function unpacks or branches over and
decrefs it on exit; those are atomic read-modify-writes on the array's one counter, which the
threads shading the same scene share, so the cache line bounces between cores on every call
(``_lights``: 25 increfs and 71 decrefs in its machine code). The arrays are borrowed for the
call; such a function must not allocate or return an array."""

inline_kernel = numba.njit(inline="never", forceinline=True, **_OPTIONS)
"""Device function that LLVM always inlines into its callers (``alwaysinline``). For per-pixel
helpers that take tuples of arrays: a real call would pass every array struct by value per
pixel. Inlined by LLVM, not at numba-IR level (``inline="always"``): numba compiles the helper
once and LLVM copies the optimised body, where IR-level inlining re-typed and re-optimised it at
every call site and ran the parfor passes over the whole inlined body (S1's first render on an
empty cache: 190 s with IR-level inlining, 95 s with this, the same images and shade time;
../shared/NUMBA.md)."""

parallel_kernel = numba.njit(parallel=True, **_OPTIONS)
"""Kernel whose outer loop is a ``numba.prange`` over independent work items."""

parallel_device_kernel = numba.njit(parallel=True, _nrt=False, **_OPTIONS)
"""A parallel kernel without reference counting, for per-pixel loops that pass many arrays
to inlined device functions (see device_kernel): it must not allocate; scratch comes in."""

exact_kernel = numba.njit(cache=True, nogil=True, error_model="numpy")
"""Serial kernel without fastmath: IEEE operations in source order (no FMA contraction, no
reassociation), so its results equal the same expressions evaluated by NumPy bit for bit. For
data conversions that must match a NumPy reference exactly. Called from a fastmath kernel it
is inlined by LLVM and its multiply-adds may be fused after all (measured: raster_kernel and
_linear_tile); such code must give the same result fused or not (exact products)."""

prange = numba.prange


def set_threads(n: int | None) -> int:
    """Set the number of worker threads for parallel kernels; returns the count in force."""
    if n is not None:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()


ROW_BLOCK = 8
"""Rows per block of a parallel image loop that hands out blocks in spread_stride order."""


@kernel
def spread_stride(n):
    """A stride s coprime with n near n / phi (the golden ratio), for a parallel loop over n
    blocks that visits block ``(i * s) % n`` at iteration i: every block once, and any run
    of consecutive iterations lands on blocks spread over all of 0..n-1 (a Weyl sequence).
    numba's prange gives each thread a contiguous run, so in block order one thread got the
    sky and the other the floor; in this order each gets a share of both."""
    if n <= 2:
        return 1
    s = max(int(n * 0.6180339887498949), 1)
    while True:
        a = s
        b = n
        while b != 0:
            a, b = b, a % b
        if a == 1:
            return s
        s += 1
