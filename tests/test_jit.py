"""The numba cache key: which source files can make a cached kernel stale."""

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
