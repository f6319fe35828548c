"""PCF's block bounds (shadow_tiles): the NumPy reference, soundness of the early-out against
explicit taps, and renders bit-identical with and without it."""

import math

import numpy as np
import pytest

import texrender
from texrender.shading import shadow_tiles as T
from texrender.shading.shadows import EMPTY_DEPTH

RES = 128
SCALE = 2.0            # orthographic half-width: texel size S2 = 1/32 world units
S2 = 2.0 * SCALE / RES
PLANE = (3.0, 0.05, -0.02)  # floor depth ca + cb x + cc y (x, y the view-plane position)


def _xy(ix, iy):
    """World view-plane position of texel centres, as shadow_lookup._tap_fast computes it."""
    return (ix + 0.5) * S2 - SCALE, SCALE - (iy + 0.5) * S2


def _synthetic_map():
    """A sloped floor, a box occluder 0.5 nearer the light, a curved dome, an empty strip."""
    iy, ix = np.mgrid[0:RES, 0:RES].astype(np.float64)
    x, y = _xy(ix, iy)
    ca, cb, cc = PLANE
    d = ca + cb * x + cc * y
    box = (ix >= 40) & (ix < 70) & (iy >= 40) & (iy < 70)
    d[box] -= 0.5
    dome = (ix - 100.0) ** 2 + (iy - 30.0) ** 2 < 15.0 ** 2
    d[dome] -= 0.002 * (15.0 ** 2 - (ix[dome] - 100.0) ** 2 - (iy[dome] - 30.0) ** 2) / 15.0
    d = d.astype(np.float32)
    d[:, 112:] = EMPTY_DEPTH
    return d


def _numpy_bounds(depth, apron):
    res = depth.shape[0]
    nt = T.tile_count(res)
    out = np.zeros((nt, nt, T.TILE_FLOATS), dtype=np.float64)
    unbounded = np.zeros((nt, nt), dtype=bool)
    centre = [min(max(b * T.TILE + T.TILE // 2, 1), res - 2) for b in range(nt)]
    for by in range(nt):
        for bx in range(nt):
            cx, cy = centre[bx], centre[by]
            stencil = depth[[cy, cy, cy, cy - 1, cy + 1], [cx, cx - 1, cx + 1, cx, cx]]
            if (stencil >= EMPTY_DEPTH).any():
                unbounded[by, bx] = True
                continue
            a = np.float32(depth[cy, cx])
            gx = np.float32(0.5 * (np.float64(depth[cy, cx + 1]) - depth[cy, cx - 1]))
            gy = np.float32(0.5 * (np.float64(depth[cy + 1, cx]) - depth[cy - 1, cx]))
            y0, y1 = max(by * T.TILE - apron, 0), min(by * T.TILE + T.TILE + apron, res)
            x0, x1 = max(bx * T.TILE - apron, 0), min(bx * T.TILE + T.TILE + apron, res)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            region = depth[y0:y1, x0:x1].astype(np.float64)
            r = region - (np.float64(a) + np.float64(gx) * (xx - cx) + np.float64(gy) * (yy - cy))
            full = region < EMPTY_DEPTH
            hi = r[full].max() if full.all() else np.inf
            out[by, bx] = (a, gx, gy, r[full].min(), hi)
    return out, unbounded


def _bounds(depth, apron=3):
    nt = T.tile_count(depth.shape[0])
    out = np.zeros(nt * nt * T.TILE_FLOATS, dtype=np.float32)
    T.tile_bounds(depth, apron, EMPTY_DEPTH, out)
    return out


def test_tile_bounds_equal_the_numpy_reference():
    assert 1 << T.TILE_SHIFT == T.TILE
    assert [T.tile_count(n) for n in (16, 17, 128, 2048)] == [1, 2, 8, 128]
    depth = _synthetic_map()
    got = _bounds(depth).reshape(T.tile_count(RES), T.tile_count(RES), T.TILE_FLOATS)
    want, unbounded = _numpy_bounds(depth, 3)
    assert unbounded.any() and not unbounded.all()
    u = got[unbounded]
    assert (u[:, 3] == -T.UNBOUNDED).all() and (u[:, 4] == T.UNBOUNDED).all()
    b = ~unbounded
    np.testing.assert_array_equal(got[b][:, :3], want[b][:, :3].astype(np.float32))
    # The stored range contains the exact one, widened by no more than _WIDEN.
    lo, hi = want[b][:, 3], want[b][:, 4]
    g_lo, g_hi = got[b][:, 3].astype(np.float64), got[b][:, 4].astype(np.float64)
    assert (g_lo <= lo).all() and (g_lo >= lo - 2e-6 * np.abs(lo) - 1e-29).all()
    empty_seen = np.isinf(hi)
    assert empty_seen.any()
    assert (g_hi[empty_seen] == T.UNBOUNDED).all()
    f = ~empty_seen
    assert (g_hi[f] >= hi[f]).all() and (g_hi[f] <= hi[f] + 2e-6 * np.abs(hi[f]) + 1e-29).all()
    # A flat block's residuals are float32 rounding only; the box's edge is a 0.5 step.
    flat = got[0, 0]
    assert abs(flat[3]) < 1e-5 and abs(flat[4]) < 1e-5
    edge = got[40 // T.TILE, 40 // T.TILE]
    assert edge[4] - edge[3] > 0.4


def _window(tx, ty, width=5.0):
    half = 0.5 * width
    return (math.floor(tx - half), math.floor(tx + half), math.floor(ty - half),
            math.floor(ty + half))


def _taps(depth, ix0, ix1, iy0, iy1, ca, cb, cc, bias):
    """Each tap's compare, as shadow_lookup._pcf_inside makes it (float64)."""
    iy, ix = np.mgrid[iy0:iy1 + 1, ix0:ix1 + 1].astype(np.float64)
    x, y = _xy(ix, iy)
    pred = ca + cb * x + cc * y
    stored = depth[iy0:iy1 + 1, ix0:ix1 + 1].astype(np.float64)
    return stored >= pred - bias - 4e-7 * np.abs(pred)


def test_proof_never_contradicts_the_taps_and_decides_most_windows():
    from texrender.shading.shadow_lookup import _proven

    depth = _synthetic_map()
    flat = _bounds(depth)
    maps = np.concatenate([np.zeros(7, np.float32), flat])  # the bounds at a non-zero offset
    rng = np.random.default_rng(5)
    decided = {1.0: 0, 0.0: 0, -1.0: 0}
    ca0, cb0, cc0 = PLANE
    for _ in range(4000):  # (the empty strip and the box edges leave ~30 % undecided)
        tx, ty = rng.uniform(3.0, RES - 3.0, size=2)
        ix0, ix1, iy0, iy1 = _window(tx, ty)
        # Receivers on the floor, a little above or below it, or between floor and box top.
        ca = ca0 + rng.choice([0.0, 0.0, 1e-4, -1e-4, -0.2, -0.6, 0.3])
        cb = cb0 + rng.choice([0.0, 1e-3, -0.05])
        cc = cc0 + rng.choice([0.0, -1e-3, 0.04])
        bias = rng.choice([1e-3, 1e-5, 0.0])
        v = _proven(maps, 7, RES, tx, ty, 2.5, SCALE, S2, ca, cb, cc, bias)
        taps = _taps(depth, ix0, ix1, iy0, iy1, ca, cb, cc, bias)
        decided[v] += 1
        if v == 1.0:
            assert taps.all(), (tx, ty, ca, cb, cc, bias)
        elif v == 0.0:
            assert not taps.any(), (tx, ty, ca, cb, cc, bias)
        else:
            assert v == -1.0
    assert decided[1.0] > 1500 and decided[0.0] > 1000
    assert decided[-1.0] < 1500


def test_a_flat_receiver_is_proven_lit_and_one_under_the_box_shadowed():
    from texrender.shading.shadow_lookup import _proven

    depth = _synthetic_map()
    maps = _bounds(depth)
    ca, cb, cc = PLANE

    def proven(tx, ty):
        return _proven(maps, 0, RES, tx, ty, 2.5, SCALE, S2, ca, cb, cc, 1e-4)

    lit, under, edge = proven(20.3, 100.7), proven(55.5, 55.5), proven(40.2, 55.5)
    beside_empty = proven(110.0, 100.0)
    assert (lit, under, edge) == (1.0, 0.0, -1.0)
    assert beside_empty == 1.0  # empty texels are lit: they never spoil a lit proof


def _occluder_scene(technique="pcf", kernel=5, aovs=("shadow",)):
    from test_shadows import SQUARE, top_down_scene

    return top_down_scene([{"type": "directional", "direction": [1.0, -1.0, 0.3],
                            "shadow": {"technique": technique, "resolution": 512,
                                       "kernel": kernel}}],
                          [SQUARE, {"mesh": "sphere", "radius": 0.4, "segments": [32, 16],
                                    "translate": [2.0, 0.6, 0.4], "material": "m"}],
                          aovs=aovs)


# With a shadow AOV the lookups go through map_visibility (which also returns the test code);
# without, the shading loop's own fast path (ortho_pcf_proven) asks the bounds first.
@pytest.mark.parametrize("kernel,aovs", [(5, ("shadow",)), (8, ("shadow",)), (5, ())])
def test_renders_are_bit_identical_with_and_without_the_bounds(monkeypatch, kernel, aovs):
    from texrender.shading import shadows

    scene = _occluder_scene(kernel=kernel, aovs=aovs)
    with_bounds = texrender.render(scene)
    assert "light0" in with_bounds.stats["shadow_tile_bounds"]
    monkeypatch.setattr(shadows, "_tile_floats", lambda light: 0)
    without = texrender.render(scene)
    assert without.stats["shadow_tile_bounds"] == {}
    np.testing.assert_array_equal(with_bounds.image, without.image)
    if aovs:
        vis = with_bounds.aovs["shadow"]["light0"]
        assert (vis == 1.0).mean() > 0.5 and (vis == 0.0).mean() > 0.05
        assert ((vis > 0.0) & (vis < 1.0)).sum() > 100  # real penumbrae, from the taps
        np.testing.assert_array_equal(vis, without.aovs["shadow"]["light0"])


@pytest.mark.parametrize("aovs", [("shadow",), ()])
def test_the_render_takes_the_proof(monkeypatch, aovs):
    """Bounds that claim every block is flat far below its stored depth prove every bounded
    window lit: the shadow disappears, so the render really asks the bounds."""
    from texrender.shading import shadow_tiles

    real = shadow_tiles.tile_bounds

    def claims_lit(depth, apron, empty, out):
        real(depth, apron, empty, out)
        out[3::T.TILE_FLOATS] = 1e30  # rmin: stored depth far behind every receiver

    def dark(result):  # shadowed floor: the beauty, or the visibility AOV
        if aovs:
            return (result.aovs["shadow"]["light0"] == 0.0).sum()
        return ((result.image.max(axis=2) < 0.05) & (result.alpha > 0.0)).sum()  # no ambient

    honest = dark(texrender.render(_occluder_scene(aovs=aovs)))
    monkeypatch.setattr(shadow_tiles, "tile_bounds", claims_lit)
    lied_to = dark(texrender.render(_occluder_scene(aovs=aovs)))
    assert honest > 1000
    # What stays dark faces away from the light (the sphere's far side): no lookup at all.
    assert lied_to < 0.2 * honest  # (measured: 7 % with the AOV, 12 % in the beauty)


def test_only_orthographic_pcf_maps_get_bounds():
    assert texrender.render(_occluder_scene("hard")).stats["shadow_tile_bounds"] == {}
