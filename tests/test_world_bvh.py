"""The meshes' BVH (guf.vision.world.bvh): a valid hierarchy, and its traversal finds the brute-force nearest hit.

Random rays on random triangle soups, closed meshes (an icosphere, a subdivided box) with rays through their
vertices and edges (no leaks: a ray from inside always hits), meshes with coincident and degenerate
triangles, two meshes concatenated into one set of arrays, tmax, and the build's speed.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from guf.vision.world.bvh import STACK_SIZE, build_bvh, cast_mesh_rays, mesh_hit, mesh_hit_reference


# --------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------
def icosphere(level: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of an icosahedron subdivided level times onto the sphere (mm): the eye's
    construction (guf.vision.eye.icosphere) scaled to ``radius``."""
    from guf.vision.eye import icosphere as unit_icosphere

    V, F = unit_icosphere(level)
    return radius * V, np.asarray(F, dtype=np.int64)


def box_mesh(n: int, half: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of the closed cube [-half, half]^3 with each face an n x n grid of squares (mm),
    vertices shared between faces (exact grid coordinates)."""
    g = np.linspace(-half, half, n + 1)
    index: dict = {}
    V: list = []
    F: list = []

    def vid(p):
        key = tuple(p)
        if key not in index:
            index[key] = len(V)
            V.append(p)
        return index[key]

    for axis in range(3):
        for side in (-half, half):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            for i in range(n):
                for j in range(n):
                    q = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0.0, 0.0, 0.0]
                        p[axis], p[u], p[v] = side, g[i + di], g[j + dj]
                        q.append(vid(tuple(p)))
                    F += [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    return np.array(V, float), np.array(F, dtype=np.int64)


def soup(rng, n: int, spread: float = 10.0, size: float = 1.0) -> np.ndarray:
    """n random triangles (n, 9) mm: centres uniform in a cube of half side spread, vertices within size."""
    c = rng.uniform(-spread, spread, (n, 1, 3))
    return (c + rng.normal(0.0, size, (n, 3, 3))).reshape(n, 9)


def as_tri_v(V, F) -> np.ndarray:
    """Triangles (F, 9) of an indexed mesh."""
    return V[F].reshape(-1, 9)


def unit(rng, n: int) -> np.ndarray:
    """n random unit vectors (n, 3)."""
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def compiled(tri_v, leaf_size=4):
    """(bvh_box, bvh_meta, tri_v in leaf order, order)."""
    box, meta, order = build_bvh(tri_v, leaf_size)
    return box, meta, np.ascontiguousarray(tri_v[order]), order


def assert_agrees(o, d, box, meta, tv, node_start=0, tri_start=0, tv_ref=None, tmax=np.inf):
    """mesh_hit's hit equals the brute force's (the same triangle, or another at the same t)."""
    tv_ref = tv if tv_ref is None else tv_ref
    for r in range(o.shape[0]):
        t, i, b1, b2 = mesh_hit(*o[r], *d[r], tmax, node_start, tri_start, box, meta, tv)
        tr, ir, rb1, rb2 = mesh_hit_reference(o[r], d[r], tv_ref, tmax)
        if ir < 0:
            assert i == -1 and t == np.inf, (r, i, t)
            continue
        assert i >= 0, (r, ir, tr)
        assert t == tr, (r, t, tr, i - tri_start, ir)
        if i - tri_start == ir:
            assert (b1, b2) == (rb1, rb2)


# --------------------------------------------------------------------------
# the hierarchy
# --------------------------------------------------------------------------
def check_hierarchy(box, meta, tri_v_sorted, leaf_size):
    """Every triangle in exactly one leaf, leaves of at most leaf_size, boxes nested and tight, depth-first
    numbering, every node reached once from the root, depth below the traversal's stack."""
    B, T = box.shape[0], tri_v_sorted.shape[0]
    seen = np.zeros(T, np.int64)
    reached = np.zeros(B, np.int64)
    stack = [(0, 0)]
    max_depth = 0
    while stack:
        n, depth = stack.pop()
        reached[n] += 1
        max_depth = max(max_depth, depth)
        if meta[n, 2] == 1:
            first, count = meta[n, 0], meta[n, 1]
            assert 1 <= count <= leaf_size and meta[n, 3] == 0
            seen[first:first + count] += 1
            v = tri_v_sorted[first:first + count].reshape(-1, 3)
            np.testing.assert_array_equal(box[n, :3], v.min(axis=0))
            np.testing.assert_array_equal(box[n, 3:], v.max(axis=0))
        else:
            assert meta[n, 2] == 0 and meta[n, 3] in (0, 1, 2)
            left, right = meta[n, 0], meta[n, 1]
            assert left == n + 1 and n < right < B
            for c in (left, right):
                assert np.all(box[c, :3] >= box[n, :3]) and np.all(box[c, 3:] <= box[n, 3:])
                stack.append((c, depth + 1))
            np.testing.assert_array_equal(box[n, :3], np.minimum(box[left, :3], box[right, :3]))
            np.testing.assert_array_equal(box[n, 3:], np.maximum(box[left, 3:], box[right, 3:]))
    assert np.all(seen == 1), "every triangle in exactly one leaf"
    assert np.all(reached == 1), "every node reached exactly once"
    assert max_depth < STACK_SIZE


@pytest.mark.parametrize("leaf_size", [1, 4, 7])
def test_build_is_a_valid_hierarchy(leaf_size):
    rng = np.random.default_rng(leaf_size)
    tv = soup(rng, 1000)
    box, meta, tvs, order = compiled(tv, leaf_size)
    assert order.dtype == np.int64 and np.array_equal(np.sort(order), np.arange(1000))
    assert box.dtype == np.float64 and meta.dtype == np.int64 and box.shape[0] == meta.shape[0]
    check_hierarchy(box, meta, tvs, leaf_size)


def test_build_of_degenerate_inputs():
    """Coincident triangles, zero-area triangles, one triangle, and no triangle at all."""
    tri = np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], float)
    same = np.tile(tri, (50, 1))  # 50 coincident triangles: all centroids equal
    box, meta, tvs, _ = compiled(same)
    check_hierarchy(box, meta, tvs, 4)
    point = np.tile([1.0, 2.0, 3.0], (20, 3))  # triangles shrunk to one point
    check_hierarchy(*compiled(point)[:3], 4)
    box, meta, tvs, order = compiled(tri[None])
    assert meta.tolist() == [[0, 1, 1, 0]] and order.tolist() == [0]
    box, meta, order = build_bvh(np.zeros((0, 9)))
    assert meta.tolist() == [[0, 0, 1, 0]] and order.shape == (0,)
    assert mesh_hit(0.0, 0.0, -1.0, 0.0, 0.0, 1.0, np.inf, 0, 0, box, meta, np.zeros((0, 9)))[:2] == (np.inf, -1)
    with pytest.raises(ValueError):
        build_bvh(np.zeros((3, 6)))
    with pytest.raises(ValueError):
        build_bvh(tri[None], leaf_size=0)
    with pytest.raises(ValueError):
        build_bvh(np.full((1, 9), np.nan))


def test_build_speed():
    """10 000 triangles in well under a second (after the first, compiling, call)."""
    rng = np.random.default_rng(5)
    build_bvh(soup(rng, 100))
    tv = soup(rng, 10_000, spread=100.0)
    t0 = time.perf_counter()
    build_bvh(tv)
    assert time.perf_counter() - t0 < 0.5


# --------------------------------------------------------------------------
# traversal against brute force
# --------------------------------------------------------------------------
def test_random_soup_agrees_with_brute_force():
    rng = np.random.default_rng(1)
    tv = soup(rng, 400)
    box, meta, tvs, _ = compiled(tv)
    o = rng.uniform(-12, 12, (400, 3))
    d = unit(rng, 400)
    assert_agrees(o, d, box, meta, tvs)
    # rays aimed at triangles' vertices and edge midpoints (a lone triangle's edge: hit or not by rounding,
    # but the same for the BVH as for brute force)
    targets = np.r_[tvs[:100, 0:3], 0.5 * (tvs[100:200, 0:3] + tvs[100:200, 3:6])]
    o2 = rng.uniform(-12, 12, (200, 3))
    d2 = targets - o2
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    assert_agrees(o2, d2, box, meta, tvs)
    t, tri = cast_mesh_rays(o2, d2, 0, 0, box, meta, tvs)
    assert 0.2 < np.mean(tri >= 0) < 1.0


def test_hit_point_and_barycentrics():
    rng = np.random.default_rng(2)
    tv = soup(rng, 300)
    box, meta, tvs, _ = compiled(tv)
    o = rng.uniform(-12, 12, (300, 3))
    d = unit(rng, 300)
    n_hit = 0
    for r in range(300):
        t, i, b1, b2 = mesh_hit(*o[r], *d[r], np.inf, 0, 0, box, meta, tvs)
        if i < 0:
            continue
        n_hit += 1
        v = tvs[i].reshape(3, 3)
        assert b1 >= 0 and b2 >= 0 and b1 + b2 <= 1 + 1e-12
        p = (1 - b1 - b2) * v[0] + b1 * v[1] + b2 * v[2]
        np.testing.assert_allclose(p, o[r] + t * d[r], atol=1e-9)
    assert n_hit > 50


def moller_trumbore(o, d, tri_v):
    """Nearest two-sided hit (t, tri) by Möller-Trumbore (an independent check of the watertight test)."""
    v = tri_v.reshape(-1, 3, 3)
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - v[:, 0]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        w = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
    ok = (det != 0) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
    t = np.where(ok, t, np.inf)
    i = int(np.argmin(t))
    return (t[i], i) if np.isfinite(t[i]) else (np.inf, -1)


def test_watertight_test_agrees_with_moller_trumbore():
    rng = np.random.default_rng(3)
    tv = soup(rng, 300)
    box, meta, tvs, _ = compiled(tv)
    o = rng.uniform(-12, 12, (300, 3))
    d = unit(rng, 300)
    t, tri = cast_mesh_rays(o, d, 0, 0, box, meta, tvs)
    for r in range(300):
        tm, im = moller_trumbore(o[r], d[r], tvs)
        assert im == tri[r]
        if im >= 0:
            assert abs(tm - t[r]) < 1e-9 * max(1.0, tm)


# --------------------------------------------------------------------------
# closed meshes: no leaks
# --------------------------------------------------------------------------
def test_icosphere_has_no_leaks():
    rng = np.random.default_rng(4)
    V, F = icosphere(3, radius=5.0)
    tv = as_tri_v(V, F)
    box, meta, tvs, _ = compiled(tv)
    # from the centre towards every vertex and every edge midpoint, and at random
    E = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    d = np.r_[V, 0.5 * (V[E[:, 0]] + V[E[:, 1]]), unit(rng, 2000)]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.zeros_like(d)
    t, tri = cast_mesh_rays(o, d, 0, 0, box, meta, tvs)
    assert np.all(tri >= 0), f"{np.sum(tri < 0)} rays leaked"
    assert np.all((t > 4.0) & (t <= 5.0 * (1 + 1e-12)))
    # from random points inside (up to 0.99 of the radius: the faces' planes are beyond 0.996), aimed at
    # vertices too
    o = unit(rng, 3000) * (5.0 * rng.uniform(0, 0.99**3, (3000, 1)) ** (1 / 3))
    target = V[rng.integers(0, V.shape[0], 3000)]
    d = np.r_[unit(rng, 1500), target[:1500] - o[:1500]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, tri = cast_mesh_rays(o, d, 0, 0, box, meta, tvs)
    assert np.all(tri >= 0), f"{np.sum(tri < 0)} rays leaked"
    assert_agrees(o[::20], d[::20], box, meta, tvs)


def test_box_mesh_has_no_leaks_on_axis_aligned_rays():
    """Axis-aligned and diagonal rays from the centre and from grid planes meet the cube's edges and corners
    exactly, with zero direction components and origins on node faces (the slab test's NaN cases)."""
    V, F = box_mesh(4, half=2.0)
    tv = as_tri_v(V, F)
    box, meta, tvs, _ = compiled(tv, leaf_size=2)
    dirs = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)],
                    float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    grid = np.linspace(-2.0, 2.0, 9)[1:-1]  # on and between the faces' grid lines
    origins = np.array([(x, y, z) for x in grid[::2] for y in grid[1::2] for z in grid[::3]])
    O = np.repeat(origins, dirs.shape[0], axis=0)
    D = np.tile(dirs, (origins.shape[0], 1))
    # signed zeros: -0.0 components take the other branch of the slab test
    D = np.r_[D, np.where(D == 0.0, -0.0, D)]
    O = np.r_[O, O]
    t, tri = cast_mesh_rays(O, D, 0, 0, box, meta, tvs)
    assert np.all(tri >= 0), f"{np.sum(tri < 0)} rays leaked"
    # the exact distance to the cube's surface
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(D != 0, (np.sign(D) * 2.0 - O) / D, np.inf)
    np.testing.assert_allclose(t, s.min(axis=1), rtol=1e-12)
    assert_agrees(O[::7], D[::7], box, meta, tvs)


def test_degenerate_and_coincident_triangles():
    """A closed icosphere plus copies of its triangles and zero-area ones: still no leaks, and the same
    hits as brute force."""
    rng = np.random.default_rng(6)
    V, F = icosphere(2, radius=3.0)
    tv = as_tri_v(V, F)
    k = rng.integers(0, tv.shape[0], 100)
    sliver = tv[k].copy()
    sliver[:, 6:9] = 0.5 * (sliver[:, 0:3] + sliver[:, 3:6])  # collinear: zero area, lying on an edge
    point = np.repeat(tv[k[:30], 0:3], 3, axis=1)  # the three vertices coincide
    full = np.r_[tv, tv[k], sliver, point]
    full = full[rng.permutation(full.shape[0])]
    box, meta, tvs, _ = compiled(full)
    check_hierarchy(box, meta, tvs, 4)
    d = np.r_[unit(rng, 1000), V / 3.0]
    o = rng.uniform(-1.5, 1.5, (d.shape[0], 3))
    t, tri = cast_mesh_rays(o, d, 0, 0, box, meta, tvs)
    assert np.all(tri >= 0)
    assert_agrees(o[::5], d[::5], box, meta, tvs)


# --------------------------------------------------------------------------
# several meshes in one set of arrays, tmax
# --------------------------------------------------------------------------
def test_concatenated_meshes():
    rng = np.random.default_rng(7)
    V, F = icosphere(2, radius=2.0)
    mesh_a = as_tri_v(V, F) + [5.0, 0.0, 0.0, 5.0, 0.0, 0.0, 5.0, 0.0, 0.0]
    mesh_b = soup(rng, 200, spread=4.0, size=0.5)
    parts = [compiled(m) for m in (mesh_a, mesh_b)]
    tri_v = np.concatenate([p[2] for p in parts])
    bvh_box = np.concatenate([p[0] for p in parts])
    bvh_meta = np.concatenate([p[1] for p in parts])
    tri_start = [0, parts[0][2].shape[0]]
    node_start = [0, parts[0][0].shape[0]]
    o = rng.uniform(-6, 8, (300, 3))
    # half the rays at random, half aimed at the meshes' triangles
    aim = np.concatenate([p[2] for p in parts])[rng.integers(0, tri_v.shape[0], 150)].reshape(-1, 3, 3).mean(axis=1)
    d = np.r_[unit(rng, 150), aim - o[150:]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for j in range(2):
        assert_agrees(o, d, bvh_box, bvh_meta, tri_v, node_start[j], tri_start[j], tv_ref=parts[j][2])
        t, tri = cast_mesh_rays(o, d, node_start[j], tri_start[j], bvh_box, bvh_meta, tri_v)
        hit = tri >= 0
        assert hit.sum() > 30
        n = parts[j][2].shape[0]
        assert np.all((tri[hit] >= tri_start[j]) & (tri[hit] < tri_start[j] + n))  # global rows of its own mesh


def test_tmax():
    rng = np.random.default_rng(8)
    V, F = icosphere(2, radius=2.0)
    box, meta, tvs, _ = compiled(as_tri_v(V, F))
    o = np.array([0.0, 0.0, -10.0])
    d = np.array([0.0, 0.0, 1.0])
    t, i, _, _ = mesh_hit(*o, *d, np.inf, 0, 0, box, meta, tvs)
    assert i >= 0 and abs(t - 8.0) < 1e-9
    assert mesh_hit(*o, *d, t, 0, 0, box, meta, tvs)[:2] == (np.inf, -1)  # t < tmax strictly
    assert mesh_hit(*o, *d, 7.9, 0, 0, box, meta, tvs)[:2] == (np.inf, -1)
    assert mesh_hit(*o, *d, 8.1, 0, 0, box, meta, tvs)[1] == i
    # between the near and the far side: only the near one; behind the origin: nothing
    assert mesh_hit(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, np.inf, 0, 0, box, meta, tvs)[0] < 2.0 + 1e-9
    assert mesh_hit(0.0, 0.0, 10.0, 0.0, 0.0, 1.0, np.inf, 0, 0, box, meta, tvs)[:2] == (np.inf, -1)
    o = rng.uniform(-3, 3, (200, 3))
    d = unit(rng, 200)
    assert_agrees(o, d, box, meta, tvs, tmax=1.0)
