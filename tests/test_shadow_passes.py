"""The depth-pass and receiver kernels against the NumPy expressions they replaced."""

import numpy as np
import pytest

from texrender.raster.kernels import linear_depth_kernel
from texrender.shading.receivers import bounds_in, visible_points
from texrender.shading.shadows import EMPTY_DEPTH


def _numpy_linear_depth(z, ortho, near, far, scale):
    """The NumPy code the kernel replaced (texrender 0.x shadows._depth_from_ndc + radial)."""
    z64 = z.astype(np.float64)
    if ortho:
        d = far - z64 * (far - near)
    else:
        d = near * far / np.maximum(z64 * (far - near) + near, 1e-300)
    d = np.where(z > 0.0, d, EMPTY_DEPTH).astype(np.float32)
    if ortho:
        return d
    res = z.shape[0]
    c = ((np.arange(res) + 0.5) / res * 2.0 - 1.0) * scale
    radial = np.sqrt(1.0 + c[None, :] ** 2 + c[:, None] ** 2)
    return np.where(d < EMPTY_DEPTH, d * radial, d).astype(np.float32)


@pytest.mark.parametrize("ortho", [True, False])
def test_linear_depth_is_bit_identical_to_numpy(ortho):
    rng = np.random.default_rng(3)
    res, near, far, scale = 64, 0.37, 23.5, 0.81
    z = rng.random((res, res), dtype=np.float32)
    z[rng.random((res, res)) < 0.2] = 0.0  # texels nothing covers
    c = ((np.arange(res) + 0.5) / res * 2.0 - 1.0) * scale
    out = np.empty((res, res), dtype=np.float32)
    linear_depth_kernel(z, ortho, near, far, 1.0 + c ** 2, c ** 2, EMPTY_DEPTH, out)
    ref = _numpy_linear_depth(z, ortho, near, far, scale)
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))
    assert (out[z == 0.0] == EMPTY_DEPTH).all()


def test_visible_points_unproject_every_covered_pixel():
    rng = np.random.default_rng(5)
    h, w, s = 6, 8, 4
    depth = rng.random((h, w, s), dtype=np.float32)
    depth[1, 2] = 0.0          # a pixel no sample covers
    depth[3, 4, :3] = 0.0      # one sample of four covers it: still a receiver
    clip = np.array([[1.2, 0.1, 0.0, 0.3], [0.0, 0.9, 0.2, -0.1],
                     [0.1, 0.0, -0.5, 2.0], [0.0, 0.0, -1.0, 4.0]])
    pts = visible_points(depth, clip)
    z = depth.max(axis=2).astype(np.float64)
    ys, xs = np.nonzero(z > 0.0)
    ndc = np.stack([(xs + 0.5) / w * 2.0 - 1.0, 1.0 - (ys + 0.5) / h * 2.0, z[ys, xs],
                    np.ones(len(ys))], axis=1)
    world = ndc @ np.linalg.inv(clip).T
    ref = world[:, :3] / world[:, 3:4]
    assert pts.shape == (h * w - 1, 3)
    np.testing.assert_allclose(pts, ref, rtol=1e-12, atol=1e-12)
    # Back through the projection: every point lands on its pixel centre and depth.
    back = np.c_[pts, np.ones(len(pts))] @ clip.T
    np.testing.assert_allclose(back[:, 2] / back[:, 3], z[ys, xs], rtol=1e-9)


def test_visible_points_of_an_empty_frame():
    assert visible_points(np.zeros((4, 5, 1), np.float32), np.eye(4)).shape == (0, 3)


@pytest.mark.parametrize("n", [1, 70000])  # one chunk, and three chunks of 2^15
def test_bounds_in_a_view_equal_numpy(n):
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)) * 50.0
    a = np.deg2rad(33.0)
    view = np.array([[np.cos(a), 0.0, np.sin(a), 1.5], [0.0, 1.0, 0.0, -2.0],
                     [-np.sin(a), 0.0, np.cos(a), 7.0], [0.0, 0.0, 0.0, 1.0]])
    lo, hi = bounds_in(view, pts)
    q = pts @ view[:3, :3].T + view[:3, 3]
    np.testing.assert_allclose(lo, q.min(axis=0), rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(hi, q.max(axis=0), rtol=1e-14, atol=1e-12)
