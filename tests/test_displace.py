"""Tessellation (uniform and adaptive) and displacement mapping: texrender.geometry.displace."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import texrender
from texrender.camera import make_view
from texrender.errors import ResourceLimitError, SceneError
from texrender.geometry import Mesh, cube_mesh, plane_mesh, sphere_mesh, torus_mesh
from texrender.geometry.displace import (
    DEFAULT_MAX_TRIANGLES, displace, displace_mesh, mesh_bytes, predict_tessellation,
    sample_height, subdivide, subdivide_adaptive, tessellation_bytes, weld_positions)
from texrender.scene import parse_scene
from texrender.textures.table import build_texture_table


# ------------------------------------------------------------------------------ references

def reference_weld(positions) -> np.ndarray:
    """Position ids by rounding to 1e-6 (the meshes here are O(1) in size); + 0.0 folds -0."""
    key = np.round(np.asarray(positions, dtype=np.float64), 6) + 0.0
    return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)


def welded_triangles_and_edge_counts(mesh: Mesh):
    """Triangles over welded position ids and how many triangles use each welded edge."""
    tri = reference_weld(mesh.positions)[mesh.indices]
    edges = np.sort(np.stack([tri, np.roll(tri, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    return tri, np.unique(edges, axis=0, return_counts=True)[1]


def assert_closed_manifold(mesh: Mesh):
    """Every welded edge shared by exactly two triangles (no cracks, no T-junctions), no
    degenerate welded triangle, Euler characteristic 2 (a sphere-like surface)."""
    tri, counts = welded_triangles_and_edge_counts(mesh)
    assert np.all(counts == 2), np.bincount(counts)
    assert np.all((tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0]))
    assert len(np.unique(tri)) - len(counts) + len(tri) == 2


def triangle_areas(positions, indices) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    return 0.5 * np.linalg.norm(np.cross(p[indices[:, 1]] - p[indices[:, 0]],
                                         p[indices[:, 2]] - p[indices[:, 0]]), axis=1)


def angle_deg(a, b) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def bilinear_repeat(pixels: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a (H, W) image with repeat wrap, texel centres at ((i + .5) / W,
    1 - (j + .5) / H): the convention of docs/architecture.md."""
    h, w = pixels.shape
    x = uv[:, 0].astype(np.float64) * w - 0.5
    y = (1.0 - uv[:, 1].astype(np.float64)) * h - 0.5
    i0, j0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - i0, y - j0
    i1, j1 = (i0 + 1) % w, (j0 + 1) % h
    i0, j0 = i0 % w, j0 % h
    return ((1 - fx) * (1 - fy) * pixels[j0, i0] + fx * (1 - fy) * pixels[j0, i1]
            + (1 - fx) * fy * pixels[j1, i0] + fx * fy * pixels[j1, i1])


def clip_coordinates(mesh: Mesh, clip_from_object) -> np.ndarray:
    p = mesh.positions.astype(np.float64)
    return np.concatenate([p, np.ones((len(p), 1))], axis=1) @ np.asarray(clip_from_object).T


def visible_triangles(clip: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Not wholly outside one clip plane (z in [0, w] with z = w at the near plane)."""
    x, y, z, w = clip.T
    outside = np.stack([x < -w, x > w, y < -w, y > w, z < 0, z > w], axis=1)
    return ~np.any(outside[indices[:, 0]] & outside[indices[:, 1]] & outside[indices[:, 2]],
                   axis=1)


def pixel_positions(clip: np.ndarray, width: int, height: int) -> np.ndarray:
    ndc = clip[:, :2] / clip[:, 3:]
    return np.stack([(ndc[:, 0] + 1) * 0.5 * width, (1 - ndc[:, 1]) * 0.5 * height], axis=1)


def one_texture_table(pixels, wrap="repeat", filt="bilinear"):
    return build_texture_table([("h", np.asarray(pixels, dtype=np.float32), wrap, filt)])


# ------------------------------------------------------------------------------ weld

def test_weld_positions_merges_seam_rounding_and_signed_zero_only():
    positions = np.array([[0.0, 1.0, 0.0], [-0.0, 1.0, 0.0], [2.4e-16, 1.0, 0.0],
                          [1e-3, 1.0, 0.0], [1.0, 0.0, 1.0], [1.0, 0.0, 1.0]], np.float32)
    ids, count = weld_positions(positions)
    np.testing.assert_array_equal(ids, [0, 0, 0, 1, 2, 2])
    assert count == 3


def test_weld_positions_finds_the_sphere_seam_and_poles():
    ids, count = weld_positions(sphere_mesh(1.0, (16, 8)).positions)
    # 16 x 7 ring positions (the u = 1 column is the u = 0 one) plus the two poles.
    assert count == 16 * 7 + 2
    np.testing.assert_array_equal(ids[:16], np.full(16, ids[0]))


# ------------------------------------------------------------------------------ subdivide

@pytest.mark.parametrize("levels", [0, 1, 2, 3, 4])
def test_subdivide_plane_counts_and_grid(levels):
    out = subdivide(plane_mesh((2.0, 2.0), (1, 1)), levels)
    n = 2 ** levels
    assert out.triangle_count == 2 * 4 ** levels
    assert out.vertex_count == (n + 1) ** 2
    grid = -1.0 + 2.0 * np.arange(n + 1) / n
    xs, zs = np.meshgrid(grid, grid)
    expected = np.stack([xs.reshape(-1), np.zeros(xs.size), zs.reshape(-1)], axis=1)
    order = np.lexsort((out.positions[:, 2], out.positions[:, 0]))
    ref_order = np.lexsort((expected[:, 2], expected[:, 0]))
    np.testing.assert_allclose(out.positions[order], expected[ref_order], atol=1e-7)
    # Edges by vertex index: boundary edges used once, interior edges exactly twice.
    tri = out.indices
    edges = np.sort(np.stack([tri, np.roll(tri, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    counts = np.unique(edges, axis=0, return_counts=True)[1]
    assert np.sum(counts == 1) == 4 * n
    assert np.all((counts == 1) | (counts == 2))
    np.testing.assert_allclose(triangle_areas(out.positions, tri), 2.0 / 4 ** levels)


def test_subdivide_interpolates_attributes_at_midpoints():
    mesh = Mesh(positions=np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], np.float32),
                normals=np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], np.float32),
                uvs=(np.array([[0, 0], [1, 0], [0, 1]], np.float32),
                     np.array([[0, 0], [4, 0], [0, 8]], np.float32)),
                tangents=np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, -1]], np.float32),
                indices=np.array([[0, 1, 2]], np.int32))
    out = subdivide(mesh, 1)
    # New vertices in edge-key order: (0, 1), (0, 2), (1, 2).
    np.testing.assert_array_equal(out.positions[3:], [[1, 0, 0], [0, 1, 0], [1, 1, 0]])
    np.testing.assert_array_equal(out.uvs[0][3:], [[0.5, 0], [0, 0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(out.uvs[1][3:], [[2, 0], [0, 4], [2, 4]])
    r = 1.0 / np.sqrt(2.0)
    np.testing.assert_allclose(out.normals[3:], [[r, 0, r], [0, r, r], [r, r, 0]], atol=1e-7)
    # Tangent: mean of the two, minus its part along the new normal, renormalised.
    s = 1.0 / np.sqrt(1.5)
    np.testing.assert_allclose(out.tangents[3:, :3],
                               [[0.5 * s, s, -0.5 * s], [s, -0.5 * s, 0.5 * s],
                                [-0.5 * s, 0.5 * s, s]], atol=1e-7)
    np.testing.assert_array_equal(out.tangents[3:, 3], [1, 1, 1])  # disagreeing w -> +1
    np.testing.assert_array_equal(out.indices, [[0, 3, 4], [3, 1, 5], [4, 5, 2], [3, 5, 4]])
    np.testing.assert_array_equal(out.positions[:3], mesh.positions)


def test_subdivide_keeps_every_child_inside_its_source_triangle():
    src = torus_mesh(2.0, 0.5, (8, 6))
    levels = 2
    out = subdivide(src, levels)
    parent = np.arange(out.triangle_count) // 4 ** levels
    p = src.positions.astype(np.float64)
    a, b, c = (p[src.indices[parent, k]] for k in range(3))
    for corner in range(3):
        q = out.positions[out.indices[:, corner]].astype(np.float64)
        # Barycentric coordinates of q in its parent triangle, and the distance off its plane.
        n = np.cross(b - a, c - a)
        area2 = np.einsum("ij,ij->i", n, n)
        beta = np.einsum("ij,ij->i", np.cross(q - a, c - a), n) / area2
        gamma = np.einsum("ij,ij->i", np.cross(b - a, q - a), n) / area2
        off_plane = np.abs(np.einsum("ij,ij->i", q - a, n)) / np.sqrt(area2)
        assert off_plane.max() < 1e-6
        assert beta.min() > -1e-6 and gamma.min() > -1e-6 and (beta + gamma).max() < 1 + 1e-6
    child = triangle_areas(out.positions, out.indices).reshape(-1, 4 ** levels).sum(axis=1)
    np.testing.assert_allclose(child, triangle_areas(src.positions, src.indices), rtol=1e-5)


@pytest.mark.parametrize("mesh", [cube_mesh((1.0, 2.0, 3.0)), sphere_mesh(1.0, (16, 8))],
                         ids=["cube", "sphere"])
def test_subdivide_keeps_closed_meshes_closed(mesh):
    assert_closed_manifold(mesh)
    out = subdivide(mesh, 3)
    assert out.triangle_count == mesh.triangle_count * 64
    assert_closed_manifold(out)


def test_subdivide_budget_names_the_exact_triangles_and_bytes():
    mesh = sphere_mesh(1.0, (16, 8))
    full = subdivide(mesh, 2)
    assert subdivide(mesh, 2, max_triangles=full.triangle_count).triangle_count == 3584
    with pytest.raises(ResourceLimitError) as err:
        subdivide(mesh, 2, max_triangles=full.triangle_count - 1, key="objects[0].displacement")
    assert str(err.value) == (
        f"objects[0].displacement: subdivisions = 2 would make 3584 triangles and "
        f"{full.vertex_count} vertices ({mesh_bytes(full) / 2**20:.1f} MiB), more than "
        f"max_triangles = 3583; use fewer subdivisions or a larger max_edge_pixels")
    assert mesh_bytes(full) == full.vertex_count * 4 * (3 + 3 + 4 + 2) + 3584 * 12


def test_displace_mesh_refuses_a_huge_subdivision_before_allocating():
    table = one_texture_table(np.full((2, 2), 0.5))
    mesh = sphere_mesh(1.0, (64, 32))
    # 3968 * 4**12 triangles would need terabytes: only the prediction can have run.
    with pytest.raises(ResourceLimitError, match=r"subdivisions = 12 would make "
                       r"66571993088 triangles .* MiB\), more than max_triangles = 4000000"):
        displace_mesh(mesh, table, 0, 0.1, 0.5, subdivisions=12)
    assert DEFAULT_MAX_TRIANGLES == 4_000_000  # the scene default, Displacement.max_triangles


def test_subdivide_rejects_bad_levels():
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="subdivision levels"):
            subdivide(plane_mesh(), bad)


# ------------------------------------------------------------------------------ adaptive

def grazing_setup():
    """A 40 x 40 plane seen from just above its +z edge, looking along it."""
    mesh = plane_mesh((40.0, 40.0), (8, 8))
    view = make_view("perspective", (0.0, 0.5, 21.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                     160, 90, 0.1, 100.0, fov=40.0)
    return mesh, view


def test_subdivide_adaptive_grazing_plane_refines_near_the_camera():
    mesh, view = grazing_setup()
    out = subdivide_adaptive(mesh, view.clip_from_world, 160, 90, 8.0, max_levels=12)
    centroid_z = out.positions[out.indices].mean(axis=1)[:, 2]
    area = triangle_areas(out.positions, out.indices)
    # Triangles per unit area in 8-unit bands from the far edge (z = -20) to the camera's.
    band = np.clip(((centroid_z + 20.0) // 8.0).astype(int), 0, 4)
    density = np.bincount(band, minlength=5) / np.bincount(band, weights=area, minlength=5)
    assert np.all(np.diff(density) > 0.0), density
    assert density[4] > 5.0 * density[0]
    np.testing.assert_allclose(area.sum(), 1600.0, rtol=1e-5)  # flat: the plane's area


def test_subdivide_adaptive_visible_edges_within_max_edge_pixels():
    mesh, view = grazing_setup()
    width, height, limit = 160, 90, 8.0

    def visible_edge_lengths(m):
        clip = clip_coordinates(m, view.clip_from_world)
        tri = m.indices[visible_triangles(clip, m.indices)]
        px = pixel_positions(clip, width, height)
        a, b = tri.reshape(-1), np.roll(tri, -1, axis=1).reshape(-1)
        assert np.all(clip[:, 2] <= clip[:, 3])  # all in front of the near plane
        return np.linalg.norm(px[a] - px[b], axis=1)

    assert visible_edge_lengths(mesh).max() > 100.0
    out = subdivide_adaptive(mesh, view.clip_from_world, width, height, limit, max_levels=12)
    assert visible_edge_lengths(out).max() <= limit
    assert_edges_shared_at_most_twice(out)


def assert_edges_shared_at_most_twice(mesh):
    tri, counts = welded_triangles_and_edge_counts(mesh)
    assert np.all((counts == 1) | (counts == 2))


def test_subdivide_adaptive_sphere_stays_closed_with_mixed_levels():
    mesh = sphere_mesh(1.0, (24, 12))
    # Looking past the sphere's side: part of it on screen, part off screen.
    view = make_view("perspective", (0.0, 0.0, 3.0), (1.2, 0.0, 0.0), (0.0, 1.0, 0.0),
                     64, 64, 0.1, 100.0, fov=40.0)
    out = subdivide_adaptive(mesh, view.clip_from_world, 64, 64, 3.0, max_levels=6)
    assert_closed_manifold(out)
    # Not a uniform subdivision of any level: triangles were split by 1, 2 and 3 edges.
    assert out.triangle_count not in [mesh.triangle_count * 4 ** k for k in range(7)]
    edge = np.linalg.norm(out.positions[out.indices] - out.positions[np.roll(out.indices, -1,
                                                                             axis=1)], axis=2)
    assert edge.max() / edge.min() > 8.0
    assert out.triangle_count > 4 * mesh.triangle_count


def test_subdivide_adaptive_seam_duplicates_split_together():
    # Two triangles meeting at x = 2 with duplicated vertices there (a uv seam). Only the left
    # one is on screen; the shared edge is long, so the left one's visibility splits it, and
    # the right one's copy must split too or the weld leaves a T-junction.
    positions = np.array([[0, 0, -5], [2, -1, -5], [2, 1, -5], [2, -1, -5], [4, 0, -5],
                          [2, 1, -5]], np.float32)
    mesh = Mesh(positions=positions, normals=np.tile(np.float32([0, 0, 1]), (6, 1)),
                uvs=(np.array([[0.5, 0.5], [1, 0], [1, 1], [0, 0], [0.5, 0.5], [0, 1]],
                              np.float32),),
                tangents=np.tile(np.float32([1, 0, 0, 1]), (6, 1)),
                indices=np.array([[0, 1, 2], [3, 4, 5]], np.int32))
    view = make_view("perspective", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0),
                     64, 64, 0.1, 100.0, fov=40.0)
    clip = clip_coordinates(mesh, view.clip_from_world)
    np.testing.assert_array_equal(visible_triangles(clip, mesh.indices), [True, False])
    out = subdivide_adaptive(mesh, view.clip_from_world, 64, 64, 4.0, max_levels=4)
    tri = reference_weld(out.positions)[out.indices]
    edges = np.sort(np.stack([tri, np.roll(tri, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    keys, counts = np.unique(edges, axis=0, return_counts=True)
    welded_x = np.zeros(tri.max() + 1)
    welded_x[reference_weld(out.positions)] = out.positions[:, 0]
    on_seam = (welded_x[keys[:, 0]] == 2.0) & (welded_x[keys[:, 1]] == 2.0)
    assert on_seam.sum() == 16  # the seam edge was cut 4 times
    np.testing.assert_array_equal(counts[on_seam], 2)


def test_subdivide_adaptive_marks_every_edge_like_subdivide():
    mesh = sphere_mesh(1.0, (8, 4))
    view = make_view("perspective", (0.0, 0.0, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                     256, 256, 0.1, 100.0, fov=40.0)
    # Every edge is far longer than 0.01 px, so each pass splits all of them.
    out = subdivide_adaptive(mesh, view.clip_from_world, 256, 256, 0.01, max_levels=2)
    ref = subdivide(mesh, 2)
    np.testing.assert_array_equal(out.indices, ref.indices)
    np.testing.assert_array_equal(out.positions, ref.positions)
    np.testing.assert_array_equal(out.uvs[0], ref.uvs[0])


def test_subdivide_adaptive_leaves_offscreen_meshes_alone():
    mesh = sphere_mesh(1.0, (8, 4))
    view = make_view("perspective", (0.0, 0.0, 4.0), (0.0, 0.0, 10.0), (0.0, 1.0, 0.0),
                     64, 64, 0.1, 100.0, fov=40.0)  # the sphere is behind the camera
    out = subdivide_adaptive(mesh, view.clip_from_world, 64, 64, 0.5)
    np.testing.assert_array_equal(out.indices, mesh.indices)
    np.testing.assert_array_equal(out.positions, mesh.positions)


def test_subdivide_adaptive_splits_near_plane_crossings_to_max_levels():
    # A wall triangle just right of the camera's axis; its edge at y = 0 runs from behind the
    # camera through the near plane (z = -0.1) into view.
    mesh = Mesh(positions=np.array([[0.02, 0, 4], [0.02, 0, -4], [0.02, -4, 0]], np.float32),
                normals=np.tile(np.float32([1, 0, 0]), (3, 1)),
                uvs=(np.array([[0, 0], [1, 0], [0, 1]], np.float32),),
                tangents=np.tile(np.float32([0, 0, -1, 1]), (3, 1)),
                indices=np.array([[0, 1, 2]], np.int32))
    view = make_view("perspective", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0),
                     64, 64, 0.1, 100.0, fov=40.0)
    for levels in (1, 3, 5, 7):
        # No edge is too long in pixels: only the crossing forces splits.
        out = subdivide_adaptive(mesh, view.clip_from_world, 64, 64, 1e6, max_levels=levels)
        on_edge = np.sort(out.positions[out.positions[:, 1] == 0.0, 2])
        i = np.searchsorted(on_edge, -0.1)
        assert on_edge[i] - on_edge[i - 1] == 8.0 / 2 ** levels
        assert_edges_shared_at_most_twice(out)


def test_subdivide_adaptive_budget():
    mesh, view = grazing_setup()
    with pytest.raises(ResourceLimitError, match=r"max_edge_pixels = 2.0 would make \d+ "
                       r"triangles .* more than max_triangles = 500"):
        subdivide_adaptive(mesh, view.clip_from_world, 160, 90, 2.0, max_triangles=500)


# ------------------------------------------------------------------------------ heights

def test_sample_height_reads_the_first_channel_bilinearly():
    pixels = np.zeros((2, 4, 3), np.float32)
    pixels[:, :, 0] = [[0.0, 0.25, 0.5, 0.75], [1.0, 2.0, 3.0, 4.0]]
    pixels[:, :, 1:] = 9.0
    table = one_texture_table(pixels)
    uv = np.array([[0.125, 0.75], [0.375, 0.25], [0.25, 0.75], [0.25, 0.5], [0.0, 0.25]],
                  np.float32)
    np.testing.assert_allclose(sample_height(table, 0, uv),
                               [0.0, 2.0, 0.125, (0.0 + 0.25 + 1.0 + 2.0) / 4, 2.5], atol=1e-7)
    with pytest.raises(ValueError, match="texture row 1"):
        sample_height(table, 1, uv)


# ------------------------------------------------------------------------------ displacement

def test_displace_constant_height_moves_a_plane_exactly():
    table = one_texture_table(np.full((4, 4), 0.8))
    flat = subdivide(plane_mesh((2.0, 2.0), (2, 2)), 2)
    out = displace_mesh(plane_mesh((2.0, 2.0), (2, 2)), table, 0, 0.1, 0.5, subdivisions=2)
    expected_y = np.float32(0.1 * (np.float64(np.float32(0.8)) - 0.5))
    np.testing.assert_array_equal(out.positions[:, 1], np.full(out.vertex_count, expected_y))
    np.testing.assert_array_equal(out.positions[:, [0, 2]], flat.positions[:, [0, 2]])
    np.testing.assert_allclose(out.normals, np.tile([0, 1, 0], (out.vertex_count, 1)),
                               atol=1e-7)
    np.testing.assert_allclose(out.tangents, np.tile([1, 0, 0, 1], (out.vertex_count, 1)),
                               atol=1e-7)
    np.testing.assert_array_equal(out.indices, flat.indices)
    np.testing.assert_array_equal(out.uvs[1], flat.uvs[1])


def test_displace_sine_height_field_matches_the_analytic_surface():
    # texel = 0.5 + 0.5 sin(4 pi u); the plane has x = 2u - 1, so with scale 1 / pi and
    # midlevel 0.5 the surface is y = A sin(k x), A = 1 / (2 pi), k = 2 pi (slope up to 1).
    width = 2048
    u = (np.arange(width) + 0.5) / width
    table = one_texture_table((0.5 + 0.5 * np.sin(4 * np.pi * u))[None, :])
    out = displace_mesh(plane_mesh((2.0, 2.0), (1, 1)), table, 0, 1.0 / np.pi, 0.5,
                        subdivisions=7)
    amp, k = 1.0 / (2 * np.pi), 2 * np.pi
    x = out.positions[:, 0].astype(np.float64)
    np.testing.assert_allclose(out.positions[:, 1], amp * np.sin(k * x), atol=1e-5)
    slope = amp * k * np.cos(k * x)
    inside = (np.abs(x) < 0.95) & (np.abs(out.positions[:, 2]) < 0.95)
    n_ref = np.stack([-slope, np.ones_like(x), np.zeros_like(x)], axis=1)
    t_ref = np.stack([np.ones_like(x), slope, np.zeros_like(x)], axis=1)
    assert angle_deg(out.normals[inside], n_ref[inside]).max() < 0.5
    # The tangent frame (what a bump map on top uses) follows the displaced surface too.
    assert angle_deg(out.tangents[inside, :3], t_ref[inside]).max() < 0.5
    np.testing.assert_array_equal(out.tangents[:, 3], 1.0)
    # Flat normals would be up to 45 degrees off: the test can tell.
    assert angle_deg(np.tile([0.0, 1.0, 0.0], (len(x), 1)), n_ref).max() > 44.0


def test_displace_sphere_seam_and_pole_duplicates_end_identical():
    rng = np.random.default_rng(7)
    pixels = rng.random((16, 32))
    table = one_texture_table(pixels)
    mesh = subdivide(sphere_mesh(1.0, (16, 8)), 1)
    out = displace_mesh(sphere_mesh(1.0, (16, 8)), table, 0, 0.2, 0.5, subdivisions=1)
    groups = reference_weld(mesh.positions)
    order = np.argsort(groups, kind="stable")
    starts = np.flatnonzero(np.diff(groups[order], prepend=-1))
    assert len(starts) < mesh.vertex_count  # there are duplicates (seam and poles)
    for field in (out.positions, out.normals):
        first = field[order[starts]]
        np.testing.assert_array_equal(field[order], np.repeat(first, np.diff(
            np.append(starts, len(order))), axis=0))
    # Each pole moves by the mean of its 16 vertices' samples (one per column, u = centre).
    heights = bilinear_repeat(pixels, mesh.uvs[0][:16])
    np.testing.assert_allclose(out.positions[0], [0, -1 - 0.2 * (heights.mean() - 0.5), 0],
                               atol=1e-6)
    assert np.ptp(heights) > 0.1  # the pole's samples differ: the mean matters
    assert_closed_manifold(out)
    radius = np.linalg.norm(out.positions, axis=1)
    assert np.ptp(radius) > 0.05  # it really was displaced


def test_displace_cube_corners_move_along_the_mean_normal_and_stay_closed():
    table = one_texture_table(np.full((2, 2), 1.0))
    out = displace_mesh(cube_mesh((2.0, 2.0, 2.0)), table, 0, 0.1, 0.5, subdivisions=2)
    assert_closed_manifold(out)
    d = 0.05
    p = out.positions.astype(np.float64)
    corner = np.all(np.abs(np.abs(subdivide(cube_mesh((2.0, 2.0, 2.0)), 2).positions) - 1.0)
                    < 1e-6, axis=1)
    np.testing.assert_allclose(np.abs(p[corner]), 1.0 + d / np.sqrt(3.0), atol=1e-6)
    assert corner.sum() == 24
    on_x_edge = np.isclose(np.abs(p[:, 1]), 1.0 + d / np.sqrt(2)) & np.isclose(
        np.abs(p[:, 2]), 1.0 + d / np.sqrt(2))
    np.testing.assert_allclose(np.sort(np.unique(np.round(p[on_x_edge, 0], 6))),
                               [-0.5, 0.0, 0.5], atol=1e-6)


def test_displace_averages_heights_of_duplicates_and_moves_them_together():
    # Two triangles meeting at an edge whose vertices are duplicated (a uv seam).
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 0, -1], [1, 0, 0], [0, 0, -1], [1, 0, -1]],
                         np.float32)
    mesh = Mesh(positions=positions, normals=np.tile(np.float32([0, 1, 0]), (6, 1)),
                uvs=(np.zeros((6, 2), np.float32),),
                tangents=np.tile(np.float32([1, 0, 0, 1]), (6, 1)),
                indices=np.array([[0, 1, 2], [3, 5, 4]], np.int32))
    out = displace(mesh, np.array([0.5, 0.2, 0.4, 0.6, 1.0, 0.5], np.float32), 2.0, 0.5)
    np.testing.assert_allclose(out.positions[:, 1], [0.0, -0.2, 0.4, -0.2, 0.4, 0.0],
                               atol=1e-6)
    np.testing.assert_array_equal(out.positions[1], out.positions[3])
    np.testing.assert_array_equal(out.normals[2], out.normals[4])


def test_displace_mesh_argument_errors():
    table = one_texture_table(np.full((2, 2), 0.5))
    with pytest.raises(ValueError, match="not both"):
        displace_mesh(plane_mesh(), table, 0, 0.1, 0.5, subdivisions=1, max_edge_pixels=4.0)
    with pytest.raises(ValueError, match="needs clip_from_object"):
        displace_mesh(plane_mesh(), table, 0, 0.1, 0.5, max_edge_pixels=4.0)
    bare = plane_mesh()
    bare = Mesh(bare.positions, bare.normals, (), bare.tangents, bare.indices)
    with pytest.raises(SceneError, match="objects\\[2\\].displacement: displacement reads uv "
                       "set 0, but the mesh has 0 uv set"):
        displace_mesh(bare, table, 0, 0.1, 0.5, subdivisions=1, key="objects[2].displacement")
    with pytest.raises(ValueError, match="height has 3 values for 4 vertices"):
        displace(plane_mesh(), np.zeros(3), 0.1, 0.5)


def test_tessellation_bytes():
    assert tessellation_bytes(10, 4, 2) == 10 * 4 * 14 + 4 * 12
    m = plane_mesh()
    assert mesh_bytes(m) == sum(a.nbytes for a in (m.positions, m.normals, m.tangents,
                                                   m.indices, *m.uvs))


# ------------------------------------------------------------------------------ budget: plan

@pytest.mark.parametrize("mesh", [cube_mesh((1.0, 2.0, 3.0)), sphere_mesh(1.0, (16, 8)),
                                  plane_mesh((2.0, 2.0), (3, 2))], ids=["cube", "sphere", "plane"])
@pytest.mark.parametrize("levels", [0, 1, 3])
def test_predict_tessellation_uniform_is_exact(mesh, levels):
    est = predict_tessellation(mesh, subdivisions=levels)
    out = subdivide(mesh, levels)
    assert est.exact
    assert (est.triangles, est.lower_bound, est.vertices, est.bytes) == (
        out.triangle_count, out.triangle_count, out.vertex_count, mesh_bytes(out))


def test_predict_tessellation_adaptive_matches_when_everything_is_on_screen():
    # Every triangle is on screen, so the simulation decides every edge as the real pass.
    view = make_view("perspective", (0.3, 0.5, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                     128, 128, 0.1, 100.0, fov=40.0)
    for mesh in (sphere_mesh(1.0, (24, 12)), cube_mesh((1.5, 1.5, 1.5)),
                 torus_mesh(1.0, 0.3, (16, 8))):
        est = predict_tessellation(mesh, max_edge_pixels=3.0,
                                   clip_from_object=view.clip_from_world, width=128, height=128)
        out = subdivide_adaptive(mesh, view.clip_from_world, 128, 128, 3.0)
        assert not est.exact
        assert est.triangles == est.lower_bound == out.triangle_count > 8 * mesh.triangle_count
        # Vertices from Euler's formula with seams as boundaries: within 2 %.
        assert est.vertices == pytest.approx(out.vertex_count, rel=0.02)


def test_predict_tessellation_adaptive_is_a_lower_bound_and_estimates_when_stopped():
    mesh, view = grazing_setup()  # part of the plane is off screen
    out = subdivide_adaptive(mesh, view.clip_from_world, 160, 90, 2.0, max_levels=12)
    args = dict(max_edge_pixels=2.0, clip_from_object=view.clip_from_world, width=160,
                height=90, max_levels=12)
    full = predict_tessellation(mesh, **args)
    assert full.triangles == full.lower_bound
    # Off-screen triangles beside split edges are the only difference: 1.2 % here.
    assert 0.98 * out.triangle_count < full.lower_bound <= out.triangle_count
    stopped = predict_tessellation(mesh, **args, max_simulated=2000)
    assert stopped.lower_bound < 2000 * 4 + mesh.triangle_count
    assert stopped.lower_bound <= out.triangle_count <= stopped.triangles
    early = predict_tessellation(mesh, **args, stop_above=500)
    assert 500 < early.lower_bound <= out.triangle_count


def budget_scene(displacement, segments=(64, 32)):
    return parse_scene({
        "render": {"width": 64, "height": 64},
        "camera": {"eye": [0.0, 0.0, 4.0], "look_at": [0.0, 0.0, 0.0]},
        "textures": {"h": {"procedural": "checker", "size": [8, 8]}},
        "materials": {"m": {"displacement": {"texture": "h", **displacement}}},
        "lights": [{"type": "directional"}],
        "objects": [{"name": "ball", "mesh": "sphere", "segments": list(segments),
                     "material": "m"}],
    })


def test_plan_predicts_the_tessellation_and_render_stats_report_it():
    scene = budget_scene({"scale": 0.1, "subdivisions": 2})
    plan = texrender.plan(scene)
    (t,) = plan.tessellation
    expected = subdivide(sphere_mesh(1.0, (64, 32)), 2)
    assert (t.object, t.material, t.how, t.exact) == ("ball", "m", "subdivisions = 2", True)
    assert (t.triangles, t.vertices, t.bytes) == (3968 * 16, expected.vertex_count,
                                                  mesh_bytes(expected))
    assert plan.tessellation_bytes() == t.bytes
    assert plan.warnings == ()
    assert "63488 triangles" in plan.describe()
    stats = texrender.render(scene).stats
    assert stats["tessellated"] == {"ball": {"triangles": 63488,
                                             "vertices": expected.vertex_count,
                                             "bytes": mesh_bytes(expected)}}
    assert stats["memory"]["tessellation_bytes"] == mesh_bytes(expected)
    assert stats["memory"]["geometry_bytes"] >= mesh_bytes(expected)
    assert texrender.render(budget_scene({"scale": 0.1, "subdivisions": 0})).stats["memory"][
        "tessellation_bytes"] == mesh_bytes(sphere_mesh(1.0, (64, 32)))


def test_displacement_without_a_tessellation_key_tessellates_to_4_pixel_edges():
    scene = budget_scene({"scale": 0.1})
    d = scene.materials["m"].displacement
    assert (d.subdivisions, d.max_edge_pixels) == (None, 4.0)
    (t,) = texrender.plan(scene).tessellation
    assert t.how == "max_edge_pixels = 4" and t.triangles > 3968


def test_plan_warns_above_the_soft_budget():
    scene = budget_scene({"scale": 0.1, "subdivisions": 2, "warn_triangles": 63487})
    mib = mesh_bytes(subdivide(sphere_mesh(1.0, (64, 32)), 2)) / 2**20
    warning = (f"object 'ball': subdivisions = 2 makes 63488 triangles ({mib:.1f} MiB), more "
               f"than warn_triangles = 63487 (the hard limit is max_triangles = 4000000)")
    assert texrender.plan(scene).warnings == (warning,)
    assert f"warning: {warning}" in texrender.plan(scene).describe()
    result = texrender.render(scene)  # a warning, not an error
    assert warning in result.warnings
    assert result.stats["tessellated"]["ball"]["triangles"] == 63488
    at_limit = budget_scene({"scale": 0.1, "subdivisions": 2, "warn_triangles": 63488})
    assert texrender.plan(at_limit).warnings == ()


def test_plan_refuses_past_the_hard_limit_before_any_work():
    # 3968 * 4**10 triangles, 140 GiB. The plan's prediction refuses it before tessellating.
    scene = budget_scene({"scale": 0.1, "subdivisions": 10})
    with pytest.raises(ResourceLimitError) as err:
        texrender.plan(scene)
    t = 3968 * 4 ** 10
    assert str(err.value).startswith(
        f"materials.m.displacement: object 'ball': subdivisions = 10 would make {t} triangles (")
    need = predict_tessellation(sphere_mesh(1.0, (64, 32)), subdivisions=10)
    assert f"{need.vertices} vertices, {need.bytes / 2**20:.1f} MiB), more than " \
           "max_triangles = 4000000" in str(err.value)
    assert need.bytes > 100 * 2 ** 30  # over 100 GiB: only a prediction can have run
    passes = []
    with pytest.raises(ResourceLimitError, match="subdivisions = 10 would make"):
        texrender.render(scene, progress=passes.append)
    assert passes == []  # not even the textures were loaded
    # One triangle over the limit is refused; at the limit it renders.
    with pytest.raises(ResourceLimitError, match="63488 triangles"):
        texrender.plan(budget_scene({"scale": 0.1, "subdivisions": 2,
                                     "max_triangles": 63487}))
    ok = budget_scene({"scale": 0.1, "subdivisions": 2, "max_triangles": 63488})
    assert texrender.plan(ok).tessellation[0].triangles == 63488


def test_plan_refuses_an_adaptive_tessellation_it_proves_too_large():
    scene = budget_scene({"scale": 0.1, "max_edge_pixels": 0.5, "max_triangles": 20000},
                         segments=(16, 8))
    with pytest.raises(ResourceLimitError, match=r"object 'ball': max_edge_pixels = 0.5 would "
                       r"make at least \d+ triangles \(~\d+ vertices, [\d.]+ MiB\), more than "
                       r"max_triangles = 20000"):
        texrender.plan(scene)
    fine = budget_scene({"scale": 0.1, "max_edge_pixels": 4.0}, segments=(16, 8))
    (t,) = texrender.plan(fine).tessellation
    assert not t.exact
    assert texrender.render(fine).stats["tessellated"]["ball"]["triangles"] == t.triangles


def test_cli_plan_shows_the_budget_warning_and_exits_2_past_the_limit(tmp_path):
    from click.testing import CliRunner

    from texrender_cli.main import cli

    scene = tmp_path / "s.toml"
    scene.write_text('''
[camera]
eye = [0.0, 0.0, 4.0]
[textures.h]
procedural = "checker"
size = [8, 8]
[materials.m]
displacement = { texture = "h", scale = 0.1, subdivisions = 3, warn_triangles = 100000 }
[[lights]]
[[objects]]
name = "ball"
mesh = "sphere"
material = "m"
''')
    r = CliRunner().invoke(cli, ["plan", str(scene)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert "warning: object 'ball': subdivisions = 3 makes 253952 triangles" in r.stdout
    assert "ball           subdivisions = 3       253952 triangles" in r.stdout
    r = CliRunner().invoke(cli, ["plan", str(scene), "--set",
                                 "materials.m.displacement.subdivisions=9"],
                           catch_exceptions=False)
    assert r.exit_code == 2
    assert f"{scene}: materials.m.displacement: object 'ball': subdivisions = 9 would make " \
           f"{3968 * 4 ** 9} triangles" in r.stderr


def test_plan_warns_when_a_stopped_simulation_may_exceed_the_hard_limit(monkeypatch):
    import texrender.geometry.displace as displace_module

    real = displace_module.predict_tessellation
    # A small simulation cap makes the plan extrapolate, as a huge adaptive object would.
    monkeypatch.setattr(displace_module, "predict_tessellation",
                        lambda *a, **k: real(*a, **k, max_simulated=200))
    scene = budget_scene({"scale": 0.1, "max_edge_pixels": 1.0}, segments=(16, 8))
    (t,) = texrender.plan(scene).tessellation
    out = texrender.render(scene).stats["tessellated"]["ball"]["triangles"]
    assert t.triangles > out  # extrapolated: 4**k children per remaining triangle
    limit = (t.triangles + out) // 2
    capped = budget_scene({"scale": 0.1, "max_edge_pixels": 1.0, "max_triangles": limit},
                          segments=(16, 8))
    (w,) = texrender.plan(capped).warnings
    assert w == (f"object 'ball': max_edge_pixels = 1 may make up to ~{t.triangles} triangles "
                 f"({t.bytes / 2**20:.1f} MiB), more than max_triangles = {limit}; "
                 "tessellation stops with an error if it does")


def test_max_triangles_has_a_ceiling():
    """A typo'd budget cannot ask for terabytes: the key's range stops at 2^26 triangles."""
    import texrender
    from texrender.errors import SceneError

    scene = Path(__file__).resolve().parents[1] / "scenes" / "displacement.toml"
    with pytest.raises(SceneError, match=r"materials\.wall\.displacement\.max_triangles: must "
                       r"be >= 1 and <= 6\.71089e\+07"):
        texrender.load_scene(scene, {"materials.wall.displacement.max_triangles": 10**12})
