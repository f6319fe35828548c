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


def test_spread_stride_visits_every_block_once_and_spreads_every_run():
    """The shading kernel's block order: a permutation for every block count, and each
    thread's contiguous run of iterations (prange splits them in contiguous shares) takes
    blocks from the whole image, so a sky-above-floor frame no longer leaves one thread the
    sky."""
    from math import gcd

    from texrender.jit import spread_stride
    for n in range(1, 400):
        s = spread_stride(n)
        assert gcd(s, n) == 1
        assert sorted((i * s) % n for i in range(n)) == list(range(n))
    assert [spread_stride(n) for n in (1, 2, 3, 10, 90, 135)] == [1, 1, 1, 7, 59, 83]
    n = 90  # 720 rows in blocks of 8
    s = spread_stride(n)
    for threads in (2, 3, 4):
        share = -(-n // threads)
        for t in range(threads):
            blocks = [(i * s) % n for i in range(t * share, min(n, (t + 1) * share))]
            top = sum(b < n // 2 for b in blocks)
            assert abs(top - len(blocks) / 2) <= 2, (threads, t, top, len(blocks))
