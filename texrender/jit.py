"""The one place numba options live.

Every kernel in texrender is decorated with :data:`kernel` (serial) or :data:`parallel_kernel`
(``prange`` loops over work items that own their output: screen tiles, rows, texels). The big
passes (shading, raster, shadow bounds) are serial nogil kernels that :func:`run_shares`
calls once per worker thread: as prange kernels over nested tuples of arrays, numba's parfor
passes cost seconds of every cold compile.

Caching
-------
``cache=True`` everywhere, so a second process starts warm, in the directory
:mod:`texrender.kernel_cache` names after a hash of every kernel source file (numba alone
would keep callers of an edited helper in another module stale). Saves to the cache hold a
lock, so that several processes may compile into it at once (:func:`_lock_cache_saves`).

fastmath
--------
A fixed flag set per build (determinism needs the same choice in every run): FMA contraction,
reassociation and approximate functions, but *not* ``nnan``/``ninf``, so that the NaN/Inf guards
that keep images finite are not compiled away.
"""

from __future__ import annotations

import os
import time

import numba

from texrender.kernel_cache import CACHE_DIR, ensure_cache_dir

# numba must see the cache dir before any kernel is decorated.

numba.config.CACHE_DIR = str(CACHE_DIR)
ensure_cache_dir()


def _lock_cache_saves() -> bool:
    """Serialise numba's cache writes across processes; True where that works (POSIX).

    numba saves a compiled function by reading the function's index, choosing the first free
    data-file name and writing both. Two processes saving *different* signatures of one
    function at once (the render and its compile worker, texrender.shading.precompile, or
    two variants in ``texrender compile --all``) could both choose the same name: one entry
    lost, and worse, one signature's index entry pointing at the other's machine code. An
    exclusive lock per cache directory around the whole save (numba re-reads the index inside
    it) makes each save see the ones before it."""
    try:
        import fcntl
    except ImportError:  # no flock: callers do not start compile workers
        return False
    from numba.core import caching

    save = caching.IndexDataCacheFile.save
    if getattr(save, "texrender_locked", False):
        return True

    def locked_save(self, key, data):
        with open(os.path.join(self._cache_path, ".texrender-save.lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            return save(self, key, data)

    locked_save.texrender_locked = True
    caching.IndexDataCacheFile.save = locked_save
    return True


SAVES_LOCKED = _lock_cache_saves()
"""Whether cache saves are safe across processes (see _lock_cache_saves)."""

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

exact_kernel = numba.njit(cache=True, nogil=True, error_model="numpy")
"""Serial kernel without fastmath: IEEE operations in source order (no FMA contraction, no
reassociation), so its results equal the same expressions evaluated by NumPy bit for bit. For
data conversions that must match a NumPy reference exactly. Called from a fastmath kernel it
is inlined by LLVM and its multiply-adds may be fused after all (measured: raster_kernel and
_linear_tile); such code must give the same result fused or not (exact products)."""

prange = numba.prange


class CompileTimer:
    """Seconds numba spends compiling while the context is open (outermost compiles only,
    so nested helper compiles are not counted twice), and how many functions it compiled.
    Loading a kernel from the disk cache is not a compile and is not counted."""

    def __init__(self, on_compile=None):
        self.seconds = 0.0
        self.functions = 0
        self._depth = 0
        self._start = 0.0
        self._first = None  # when the first compile started
        # on_compile(functions so far, seconds since the first compile, function name)
        self.on_compile = on_compile

    def __enter__(self):
        from numba.core import event

        timer = self

        class _Listener(event.Listener):
            def on_start(self, e):
                now = time.perf_counter()
                if timer._depth == 0:
                    timer._start = now
                if timer._first is None:
                    timer._first = now
                timer._depth += 1
                timer.functions += 1
                if timer.on_compile is not None:
                    timer.on_compile(timer.functions, now - timer._first,
                                     e.data["dispatcher"].py_func.__name__)

            def on_end(self, e):
                timer._depth -= 1
                if timer._depth == 0:
                    timer.seconds += time.perf_counter() - timer._start

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc):
        from numba.core import event

        event.unregister("numba:compile", self._listener)
        return False


def set_threads(n: int | None) -> int:
    """Set the number of worker threads for parallel kernels; returns the count in force."""
    if n is not None:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()


_POOL = None  # worker threads for run_shares, made on first use


def run_shares(fn, n_items: int, *args) -> None:
    """Run ``fn(first, step, worker, *args)`` on up to ``numba.get_num_threads()`` workers:
    worker w handles items w, w + step, ... of ``n_items`` (a static round-robin split), the
    caller's thread being worker 0. ``fn`` is a serial nogil kernel whose items own their
    output, so the result does not depend on the split; ``worker`` indexes per-thread scratch
    (sized by NUMBA_NUM_THREADS).

    Used instead of a ``prange`` for kernels that take nested tuples of arrays or big bodies:
    numba's parfor passes and gufunc wrapper over them cost seconds of every cold compile
    (the shading pass: 6-8 s per variant).
    """
    global _POOL
    threads = max(1, min(numba.get_num_threads(), int(n_items)))
    if threads == 1:
        fn(0, 1, 0, *args)
        return
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=max(1, numba.config.NUMBA_NUM_THREADS - 1),
                                   thread_name_prefix="texrender")
    others = [_POOL.submit(fn, w, threads, w, *args) for w in range(1, threads)]
    try:
        fn(0, threads, 0, *args)
    finally:
        for job in others:
            job.result()


ROW_BLOCK = 8
"""Rows per block of an image loop that hands out blocks to worker threads round-robin."""
