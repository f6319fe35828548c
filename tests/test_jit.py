"""The numba cache key: which source files can make a cached kernel stale; cache saves
from several processes at once."""

import subprocess
import sys
from pathlib import Path

from texrender import jit, kernel_cache


def _names():
    return {str(p.relative_to(kernel_cache._PACKAGE_DIR)) for p in kernel_cache.kernel_sources()}


def test_kernel_files_and_their_constant_modules_are_hashed():
    names = _names()
    # Kernel files themselves.
    for f in ("raster/kernels.py", "shading/kernel.py", "shading/shadow_lookup.py",
              "shading/envmap.py", "textures/sampling.py", "geometry/bvh.py", "jit.py"):
        assert f in names
    # Modules whose globals kernels freeze in as constants (bit tables, texture table layout).
    for f in ("shading/tables.py", "shading/shadows.py", "textures/table.py"):
        assert f in names


def test_orchestration_code_does_not_invalidate_the_cache():
    names = _names()
    for f in ("api.py", "pipeline.py", "plan.py", "scene/loader.py", "scene/model.py",
              "output/writers.py", "output/aovs.py"):
        assert f not in names


def test_cache_dir_is_named_after_the_hash():
    assert jit.CACHE_DIR.name == f"src-{kernel_cache._source_hash()}"



def test_run_shares_gives_every_item_to_exactly_one_worker():
    import numba
    import numpy as np

    @numba.njit(nogil=True)
    def mark(first, step, worker, out, hits):
        for i in range(first, out.shape[0], step):
            out[i] = worker
            hits[i] += 1

    for threads in (1, 2):
        old = numba.get_num_threads()
        jit.set_threads(threads)
        try:
            for n in (1, 2, 7, 90):
                out = np.full(n, -1, np.int64)
                hits = np.zeros(n, np.int64)
                jit.run_shares(mark, n, out, hits)
                assert (hits == 1).all()
                workers = min(threads, n, numba.config.NUMBA_NUM_THREADS)
                assert out.tolist() == [i % workers for i in range(n)]
        finally:
            jit.set_threads(old)


ROOT = Path(__file__).resolve().parents[1]


SAVER = """
import sys
from numba.core import caching
import texrender.jit  # installs the lock
tag = sys.argv[1]
cache = caching.IndexDataCacheFile(sys.argv[2], "f-1", "stamp")
for i in range(40):
    cache.save((tag, i), f"{tag}-{i}".encode() * 50)
"""


def test_cache_saves_from_two_processes_keep_every_entry_and_its_own_data(tmp_path):
    # Two processes saving different keys of one function's cache index at once: with the
    # lock (texrender.jit) every key survives and points at its own data. (Without it, both
    # pick the same free data-file name: entries vanish and keys share data.)
    procs = [subprocess.Popen([sys.executable, "-c", SAVER, tag, str(tmp_path)], cwd=ROOT)
             for tag in ("a", "b")]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    from numba.core import caching

    cache = caching.IndexDataCacheFile(str(tmp_path), "f-1", "stamp")
    index = cache._load_index()
    assert set(index) == {(tag, i) for tag in "ab" for i in range(40)}
    assert len(set(index.values())) == 80
    for key in index:
        assert cache.load(key) == f"{key[0]}-{key[1]}".encode() * 50
