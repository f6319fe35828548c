"""The depth-pass and receiver kernels against the NumPy expressions they replaced."""

import numpy as np
import pytest

from texrender.shading.receivers import visible_bounds
from texrender.shading.shadows import EMPTY_DEPTH


def _numpy_linear_depth(z, ortho, near, far, scale):
    """The depth pass's conversion in NumPy (texrender 0.x shadows._depth_from_ndc + radial,
    with the depth range rounded to float32 as _linear_tile documents)."""
    z64 = z.astype(np.float64)
    span = np.float64(np.float32(far - near))
    if ortho:
        d = far - z64 * span
    else:
        d = near * far / np.maximum(z64 * span + near, 1e-300)
    d = np.where(z > 0.0, d, EMPTY_DEPTH).astype(np.float32)
    if ortho:
        return d
    res = z.shape[0]
    c = ((np.arange(res) + 0.5) / res * 2.0 - 1.0) * scale
    radial = np.sqrt(1.0 + c[None, :] ** 2 + c[:, None] ** 2)
    return np.where(d < EMPTY_DEPTH, d * radial, d).astype(np.float32)


def _bumpy_grid(n=24):
    """A wavy height field of 2 n^2 triangles over [-1, 1]^2 at z in [-3.5, -2.5]: many
    triangle sizes and slopes, plus uncovered texels at the map's rim."""
    g = np.linspace(-0.8, 0.8, n + 1)
    x, y = np.meshgrid(g, g)
    z = -3.0 + 0.3 * np.sin(5.0 * x) * np.cos(4.0 * y)
    pos = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(np.float32)
    k = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)[:-1, :-1].ravel()
    tris = np.concatenate([np.stack([k, k + 1, k + n + 2], 1), np.stack([k, k + n + 2, k + n + 1],
                                                                        1)])
    return pos, tris.astype(np.int32)


@pytest.mark.parametrize("ortho", [True, False])
def test_depth_pass_is_rasterize_plus_the_numpy_conversion(ortho):
    """The depth pass's fused conversion (raster_kernel + _linear_tile, no ids) equals the
    camera-pass raster of the same view converted by the NumPy expressions, bit for bit, on
    a map of several tiles."""
    from texrender.geometry.transform import orthographic, perspective
    from texrender.raster.rasterizer import rasterize, rasterize_depth

    pos, tris = _bumpy_grid()
    res, near, far = 150, 0.37, 23.5
    if ortho:
        proj, scale = orthographic(2.0, 1.0, near, far), 1.0
    else:
        scale = 0.4
        proj = perspective(2.0 * np.degrees(np.arctan(scale)), 1.0, near, far)
    vis = rasterize(pos, tris, proj, res, res, 1)
    z = vis.depth[:, :, 0]
    assert 0.2 < (z == 0.0).mean() < 0.8  # both covered and empty texels
    out = np.full((res, res), np.nan, dtype=np.float32)
    rasterize_depth(pos, tris, proj, res, ortho, near, far, scale, EMPTY_DEPTH, out)
    ref = _numpy_linear_depth(z, ortho, near, far, scale)
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))
    assert (out[z == 0.0] == EMPTY_DEPTH).all()


def test_depth_pass_of_no_triangles_is_empty():
    from texrender.raster.rasterizer import rasterize_depth

    out = np.zeros((8, 8), dtype=np.float32)
    rasterize_depth(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.eye(4), 8,
                    True, 0.1, 10.0, 1.0, EMPTY_DEPTH, out)
    assert (out == EMPTY_DEPTH).all()


def _numpy_visible_points(depth, clip):
    """World positions of every covered pixel's nearest sample (the NumPy code the kernel
    replaced: unproject the pixel centre at that depth)."""
    h, w, _ = depth.shape
    z = depth.max(axis=2).astype(np.float64)
    ys, xs = np.nonzero(z > 0.0)
    ndc = np.stack([(xs + 0.5) / w * 2.0 - 1.0, 1.0 - (ys + 0.5) / h * 2.0, z[ys, xs],
                    np.ones(len(ys))], axis=1)
    world = ndc @ np.linalg.inv(clip).T
    return world[:, :3] / world[:, 3:4]


def test_visible_bounds_equal_numpy_in_every_view():
    rng = np.random.default_rng(5)
    h, w, s = 37, 45, 4
    depth = rng.random((h, w, s), dtype=np.float32)
    depth[1, 2] = 0.0          # a pixel no sample covers
    depth[3, 4, :3] = 0.0      # one sample of four covers it: still a receiver
    depth[10:20, 30:] = 0.0
    clip = np.array([[1.2, 0.1, 0.0, 0.3], [0.0, 0.9, 0.2, -0.1],
                     [0.1, 0.0, -0.5, 2.0], [0.0, 0.0, -1.0, 4.0]])
    a = np.deg2rad(33.0)
    rot = np.array([[np.cos(a), 0.0, np.sin(a), 1.5], [0.0, 1.0, 0.0, -2.0],
                    [-np.sin(a), 0.0, np.cos(a), 7.0], [0.0, 0.0, 0.0, 1.0]])
    views = np.stack([np.eye(4), rot])
    count, lo, hi = visible_bounds(depth, clip, views)
    pts = _numpy_visible_points(depth, clip)
    assert count == len(pts) == h * w - 1 - 10 * 15
    for k, v in enumerate(views):
        q = pts @ v[:3, :3].T + v[:3, 3]
        np.testing.assert_allclose(lo[k], q.min(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(hi[k], q.max(axis=0), rtol=1e-12, atol=1e-12)


def test_visible_bounds_of_an_empty_frame():
    count, lo, hi = visible_bounds(np.zeros((4, 5, 1), np.float32), np.eye(4), np.eye(4)[None])
    assert count == 0 and (lo == np.inf).all() and (hi == -np.inf).all()


def _numpy_vsm_moments(depth, lo, hi, rng, width):
    """The NumPy code the VSM kernels replaced: moments, then a separable box filter of odd
    width with clamped edges (float64 sums)."""
    dn = (np.minimum(depth, hi).astype(np.float64) - lo) / rng
    out = np.stack([dn, dn * dn], axis=-1)
    r = width // 2
    for axis in (0, 1):
        pad = [(0, 0)] * out.ndim
        pad[axis] = (r + 1, r)
        c = np.cumsum(np.pad(out, pad, mode="edge"), axis=axis)
        out = (np.take(c, np.arange(width, c.shape[axis]), axis=axis)
               - np.take(c, np.arange(0, c.shape[axis] - width), axis=axis)) / width
    return out.astype(np.float32)


@pytest.mark.parametrize("width", [1, 5, 9])
def test_vsm_moments_equal_the_numpy_box_filter(width):
    from texrender.shading import vsm

    rng_ = np.random.default_rng(width)
    res = 150  # three column strips, the last partial
    depth = (2.0 + 3.0 * rng_.random((res, res))).astype(np.float32)
    depth[rng_.random((res, res)) < 0.1] = EMPTY_DEPTH  # no caster: clamped to hi
    lo_rows = np.empty(res)
    hi_rows = np.empty(res)
    vsm.depth_range(depth, EMPTY_DEPTH, lo_rows, hi_rows)
    finite = depth[depth < EMPTY_DEPTH].astype(np.float64)
    assert lo_rows.min() == finite.min() and hi_rows.max() == finite.max()
    lo, hi = 1.5, 6.0
    out = np.empty((res, res, 2), dtype=np.float32)
    vsm.moments(depth, lo, hi, hi - lo, width, out, np.empty((res, res, 2)))
    ref = _numpy_vsm_moments(depth, lo, hi, hi - lo, width)
    np.testing.assert_allclose(out, ref, rtol=2e-6, atol=1e-7)
    if width == 1:
        dn = (np.minimum(depth, hi).astype(np.float64) - lo) / (hi - lo)
        assert np.array_equal(out[..., 0], dn.astype(np.float32))  # no blur: exact
