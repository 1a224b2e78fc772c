"""Triangle meshes of a world: a bounding-volume hierarchy (BVH) and the nearest hit of a ray on it.

Lengths in mm (world frame), ray parameters t in mm along unit directions.

Build (:func:`build_bvh`)
-------------------------
A binary BVH over the triangles ``tri_v`` (T, 9) (three vertices v0, v1, v2 per row), built top down by the
binned surface-area heuristic: each node's triangles are binned by their bounding-box centroids into
``N_BINS`` bins along each axis, and the split (axis, bin boundary) of least A_left N_left + A_right N_right
(A a child box's surface area, N its triangle count) is taken. A node of at most ``leaf_size`` triangles is a
leaf; a node whose centroids all coincide is split at the middle of its (arbitrary) triangle order; a node
deeper than ``SAH_DEPTH`` is split at its median along its centroids' longest axis, so the depth stays below
``STACK_SIZE`` (the traversal's fixed stack) for any input. Nodes are stored in depth-first order (the left
child of an inner node i is node i + 1), the root first.

Layout (node indices and triangle indices LOCAL to the mesh, relative to node_start / tri_start, so several
meshes concatenate into one world's arrays; guf.vision.world.layout, K_MESH):

* ``bvh_box`` (B, 6) float64: the node's axis-aligned box (lo x, lo y, lo z, hi x, hi y, hi z), mm, the exact
  bounds of its triangles' vertices (a parent's box is the union of its children's).
* ``bvh_meta`` (B, 4) int64:

  ==========  =================================================================================
  inner node  (left child, right child, 0, split axis 0/1/2)   (children local node indices)
  leaf        (first triangle, triangle count, 1, 0)            (local triangle rows, contiguous)
  ==========  =================================================================================

* ``order`` (T,) int64: the permutation to apply to the mesh's rows (``tri_v[order]``, ``tri_uv[order]``) so
  that each leaf's triangles are rows first .. first + count - 1.

A mesh without triangles has one leaf of count 0 with an empty (inverted: lo = +inf, hi = -inf) box.

Traversal (:func:`mesh_hit`)
----------------------------
A loop with a fixed stack (no recursion, no heap allocation per call): at an inner node both children's boxes
are tested (slab test, robust to zero direction components and scaled per Ize 2013 so that rounding never
culls a box the ray meets), the nearer one is visited first and the other pushed with its entry distance
(skipped when popped if a nearer hit was found meanwhile). Triangles are two-sided and tested by the
watertight algorithm of Woop, Benthin and Wald (JCGT 2013) in float64: a ray through an edge or a vertex
shared by triangles meets at least one of them (edges count as inside, for both triangles), so a closed mesh
has no leaks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from guf.kernels import KERNEL, stack_f64, stack_i64

#: bins per axis of the surface-area heuristic
N_BINS = 16
#: the traversal stack's size (entries); the builder keeps every tree shallower
STACK_SIZE = 128
#: below this depth the builder splits by the SAH; deeper, at the median (depth <= SAH_DEPTH + log2(T))
SAH_DEPTH = 64
#: a box's far distance is scaled by this before the test (1 + 2 gamma_3, Ize 2013): rounding cannot cull
ROBUST_SCALE = 1.0 + 2.0 * (3.0 * 2.0**-53) / (1.0 - 3.0 * 2.0**-53)


# --------------------------------------------------------------------------
# build
# --------------------------------------------------------------------------
def build_bvh(tri_v: np.ndarray, leaf_size: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The BVH of the triangles tri_v (T, 9) (v0, v1, v2 per row, mm) by the binned SAH.

    leaf_size: the most triangles in a leaf (>= 1). Returns (bvh_box (B, 6) float64 mm, bvh_meta (B, 4)
    int64, order (T,) int64): the layout of the module docstring, indices local to this mesh and referring to
    the rows of ``tri_v[order]``.
    """
    tri_v = np.ascontiguousarray(tri_v, dtype=np.float64)
    if tri_v.ndim != 2 or tri_v.shape[1] != 9:
        raise ValueError(f"tri_v must have shape (T, 9), got {tri_v.shape}")
    leaf_size = int(leaf_size)
    if leaf_size < 1:
        raise ValueError(f"leaf_size must be >= 1, got {leaf_size}")
    if not np.all(np.isfinite(tri_v)):
        raise ValueError("tri_v holds a non-finite coordinate")
    T = tri_v.shape[0]
    if T == 0:
        box = np.array([[np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf]])
        return box, np.array([[0, 0, 1, 0]], dtype=np.int64), np.zeros(0, dtype=np.int64)
    v = tri_v.reshape(T, 3, 3)
    lo = np.ascontiguousarray(v.min(axis=1))
    hi = np.ascontiguousarray(v.max(axis=1))
    box, meta, order, n_nodes, depth = _build_kernel(lo, hi, leaf_size)
    assert depth < STACK_SIZE
    return box[:n_nodes].copy(), meta[:n_nodes].copy(), order


@njit(cache=True)
def _build_kernel(lo, hi, leaf_size):
    """(box (2T, 6), meta (2T, 4), order (T,), number of nodes, max depth) of the triangles' boxes lo, hi
    (T, 3): the SAH build of build_bvh, nodes numbered depth first."""
    T = lo.shape[0]
    cen = 0.5 * (lo + hi)
    order = np.arange(T)
    cap = 2 * T
    box = np.empty((cap, 6))
    meta = np.zeros((cap, 4), dtype=np.int64)
    # the work stack: (start, end, parent, side (0 left, 1 right), depth)
    st = np.empty((STACK_SIZE * 2 + 8, 5), dtype=np.int64)
    sp = 0
    st[0, 0], st[0, 1], st[0, 2], st[0, 3], st[0, 4] = 0, T, -1, 0, 0
    sp = 1
    n_nodes = 0
    max_depth = 0
    bcnt = np.zeros(N_BINS, dtype=np.int64)
    blo = np.empty((N_BINS, 3))
    bhi = np.empty((N_BINS, 3))
    right_area = np.empty(N_BINS)
    right_cnt = np.empty(N_BINS, dtype=np.int64)
    keys = np.empty(T)
    while sp > 0:
        sp -= 1
        s, e, parent, side, depth = st[sp, 0], st[sp, 1], st[sp, 2], st[sp, 3], st[sp, 4]
        node = n_nodes
        n_nodes += 1
        if parent >= 0:
            meta[parent, side] = node
        if depth > max_depth:
            max_depth = depth
        # the node's box and its centroids' box
        b0, b1, b2, b3, b4, b5 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        c0, c1, c2, c3, c4, c5 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        for k in range(s, e):
            i = order[k]
            b0 = min(b0, lo[i, 0])
            b1 = min(b1, lo[i, 1])
            b2 = min(b2, lo[i, 2])
            b3 = max(b3, hi[i, 0])
            b4 = max(b4, hi[i, 1])
            b5 = max(b5, hi[i, 2])
            c0 = min(c0, cen[i, 0])
            c1 = min(c1, cen[i, 1])
            c2 = min(c2, cen[i, 2])
            c3 = max(c3, cen[i, 0])
            c4 = max(c4, cen[i, 1])
            c5 = max(c5, cen[i, 2])
        box[node, 0], box[node, 1], box[node, 2] = b0, b1, b2
        box[node, 3], box[node, 4], box[node, 5] = b3, b4, b5
        n = e - s
        if n <= leaf_size:
            meta[node, 0], meta[node, 1], meta[node, 2], meta[node, 3] = s, n, 1, 0
            continue
        cmin = (c0, c1, c2)
        ext = (c3 - c0, c4 - c1, c5 - c2)
        mid = -1
        axis = 0
        best_axis = -1
        best_bin = -1
        if ext[0] <= 0.0 and ext[1] <= 0.0 and ext[2] <= 0.0:
            mid = s + n // 2  # coincident centroids: any halving
        elif depth >= SAH_DEPTH:
            axis = 0
            if ext[1] > ext[axis]:
                axis = 1
            if ext[2] > ext[axis]:
                axis = 2
            for k in range(s, e):
                keys[k] = cen[order[k], axis]
            perm = np.argsort(keys[s:e], kind="mergesort")
            seg = order[s:e].copy()
            for k in range(n):
                order[s + k] = seg[perm[k]]
            mid = s + n // 2
        else:
            best_cost = np.inf
            for a in range(3):
                scale = N_BINS / ext[a] if ext[a] > 0.0 else np.inf
                if not scale < np.inf:
                    continue
                for j in range(N_BINS):
                    bcnt[j] = 0
                    for q in range(3):
                        blo[j, q] = np.inf
                        bhi[j, q] = -np.inf
                for k in range(s, e):
                    i = order[k]
                    j = int((cen[i, a] - cmin[a]) * scale)
                    if j >= N_BINS:
                        j = N_BINS - 1
                    bcnt[j] += 1
                    for q in range(3):
                        if lo[i, q] < blo[j, q]:
                            blo[j, q] = lo[i, q]
                        if hi[i, q] > bhi[j, q]:
                            bhi[j, q] = hi[i, q]
                # sweep from the right: area and count of bins j.. N_BINS - 1
                r0, r1, r2, r3, r4, r5 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
                rc = 0
                for j in range(N_BINS - 1, 0, -1):
                    if bcnt[j] > 0:
                        r0 = min(r0, blo[j, 0])
                        r1 = min(r1, blo[j, 1])
                        r2 = min(r2, blo[j, 2])
                        r3 = max(r3, bhi[j, 0])
                        r4 = max(r4, bhi[j, 1])
                        r5 = max(r5, bhi[j, 2])
                        rc += bcnt[j]
                    right_cnt[j] = rc
                    if rc > 0:
                        dx, dy, dz = r3 - r0, r4 - r1, r5 - r2
                        right_area[j] = dx * dy + dy * dz + dz * dx
                    else:
                        right_area[j] = 0.0
                l0, l1, l2, l3, l4, l5 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
                lc = 0
                for j in range(N_BINS - 1):  # split between bins j and j + 1
                    if bcnt[j] > 0:
                        l0 = min(l0, blo[j, 0])
                        l1 = min(l1, blo[j, 1])
                        l2 = min(l2, blo[j, 2])
                        l3 = max(l3, bhi[j, 0])
                        l4 = max(l4, bhi[j, 1])
                        l5 = max(l5, bhi[j, 2])
                        lc += bcnt[j]
                    if lc == 0 or right_cnt[j + 1] == 0:
                        continue
                    dx, dy, dz = l3 - l0, l4 - l1, l5 - l2
                    cost = (dx * dy + dy * dz + dz * dx) * lc + right_area[j + 1] * right_cnt[j + 1]
                    if cost < best_cost:
                        best_cost = cost
                        best_axis = a
                        best_bin = j
        if mid < 0 and best_axis < 0:
            mid = s + n // 2  # no usable axis (centroid extents too small to bin)
        elif mid < 0:
            axis = best_axis
            scale = N_BINS / ext[axis]
            # partition: bins <= best_bin to the left
            i0 = s
            i1 = e - 1
            while i0 <= i1:
                j = int((cen[order[i0], axis] - cmin[axis]) * scale)
                if j >= N_BINS:
                    j = N_BINS - 1
                if j <= best_bin:
                    i0 += 1
                else:
                    tmp = order[i0]
                    order[i0] = order[i1]
                    order[i1] = tmp
                    i1 -= 1
            mid = i0
        meta[node, 2], meta[node, 3] = 0, axis
        # push the right half first so that the left child is the next node (depth-first numbering)
        st[sp, 0], st[sp, 1], st[sp, 2], st[sp, 3], st[sp, 4] = mid, e, node, 1, depth + 1
        sp += 1
        st[sp, 0], st[sp, 1], st[sp, 2], st[sp, 3], st[sp, 4] = s, mid, node, 0, depth + 1
        sp += 1
    return box, meta, order, n_nodes, max_depth


# --------------------------------------------------------------------------
# traversal
# --------------------------------------------------------------------------
@njit(inline="always", **KERNEL)
def _box_entry(bvh_box, n, ox, oy, oz, ix, iy, iz, nx, ny, nz, tfar):
    """Entry distance (mm) of the ray into box n, inf if it misses it or enters beyond tfar. ix, iy, iz: the
    inverse direction (+-inf for a zero component); nx, ny, nz: the column (0 lo, 3 hi) of the near face per
    axis. NaN (0 * inf: the origin on a face plane, the ray along it) never shrinks the interval."""
    tn = 0.0
    tf = tfar
    t0 = (bvh_box[n, nx] - ox) * ix
    t1 = (bvh_box[n, 3 - nx] - ox) * ix
    if t0 > tn:
        tn = t0
    if t1 < tf:
        tf = t1
    t0 = (bvh_box[n, ny + 1] - oy) * iy
    t1 = (bvh_box[n, 4 - ny] - oy) * iy
    if t0 > tn:
        tn = t0
    if t1 < tf:
        tf = t1
    t0 = (bvh_box[n, nz + 2] - oz) * iz
    t1 = (bvh_box[n, 5 - nz] - oz) * iz
    if t0 > tn:
        tn = t0
    if t1 < tf:
        tf = t1
    if tn <= tf * ROBUST_SCALE:
        return tn
    return np.inf


@njit(**KERNEL)
def mesh_hit(ox, oy, oz, dx, dy, dz, tmax, node_start, tri_start, bvh_box, bvh_meta, tri_v):
    """The nearest hit with 0 < t < tmax of the ray o + t d on one mesh.

    o = (ox, oy, oz) mm, d = (dx, dy, dz) a unit vector, tmax mm (inf for none); the mesh's nodes start at row
    node_start of bvh_box (B, 6) / bvh_meta (B, 4) and its triangles at row tri_start of tri_v (T, 9) (the
    layout of the module docstring). Returns (t mm, tri, b1, b2): tri the GLOBAL row of tri_v (-1 and
    t = inf if none), b1, b2 the barycentric weights of vertices 1 and 2 (the point is
    (1 - b1 - b2) v0 + b1 v1 + b2 v2). Two-sided, watertight.
    """
    # slab-test constants
    ix = 1.0 / dx if dx != 0.0 else math.copysign(np.inf, dx)
    iy = 1.0 / dy if dy != 0.0 else math.copysign(np.inf, dy)
    iz = 1.0 / dz if dz != 0.0 else math.copysign(np.inf, dz)
    nx = 0 if ix >= 0.0 else 3
    ny = 0 if iy >= 0.0 else 3
    nz = 0 if iz >= 0.0 else 3
    # watertight test constants: kz the largest |d| axis, shear (Sx, Sy, Sz)
    ax, ay, az = abs(dx), abs(dy), abs(dz)
    kz = 0
    if ay > ax:
        kz = 1
    if az > max(ax, ay):
        kz = 2
    kx = kz + 1 if kz < 2 else 0
    ky = kx + 1 if kx < 2 else 0
    dk = (dx, dy, dz)
    dkz = dk[kz]
    if dkz < 0.0:
        kx, ky = ky, kx
    sx = dk[kx] / dkz
    sy = dk[ky] / dkz
    sz = 1.0 / dkz
    ok = (ox, oy, oz)
    okx, oky, okz = ok[kx], ok[ky], ok[kz]

    best = tmax
    hit = -1
    hb1 = 0.0
    hb2 = 0.0
    stack_n = stack_i64(STACK_SIZE)
    stack_t = stack_f64(STACK_SIZE)
    sp = 0
    n = node_start
    if _box_entry(bvh_box, n, ox, oy, oz, ix, iy, iz, nx, ny, nz, best) == np.inf:
        return np.inf, -1, 0.0, 0.0
    while True:
        if bvh_meta[n, 2] == 1:
            first = tri_start + bvh_meta[n, 0]
            for i in range(first, first + bvh_meta[n, 1]):
                Ax = tri_v[i, kx] - okx
                Ay = tri_v[i, ky] - oky
                Az = tri_v[i, kz] - okz
                Bx = tri_v[i, 3 + kx] - okx
                By = tri_v[i, 3 + ky] - oky
                Bz = tri_v[i, 3 + kz] - okz
                Cx = tri_v[i, 6 + kx] - okx
                Cy = tri_v[i, 6 + ky] - oky
                Cz = tri_v[i, 6 + kz] - okz
                Ax = Ax - sx * Az
                Ay = Ay - sy * Az
                Bx = Bx - sx * Bz
                By = By - sy * Bz
                Cx = Cx - sx * Cz
                Cy = Cy - sy * Cz
                U = Cx * By - Cy * Bx
                V = Ax * Cy - Ay * Cx
                W = Bx * Ay - By * Ax
                if (U < 0.0 or V < 0.0 or W < 0.0) and (U > 0.0 or V > 0.0 or W > 0.0):
                    continue
                det = U + V + W
                if det == 0.0:
                    continue
                t = (U * Az + V * Bz + W * Cz) * sz / det
                if t > 0.0 and t < best:
                    best = t
                    hit = i
                    hb1 = V / det
                    hb2 = W / det
        else:
            left = node_start + bvh_meta[n, 0]
            right = node_start + bvh_meta[n, 1]
            tl = _box_entry(bvh_box, left, ox, oy, oz, ix, iy, iz, nx, ny, nz, best)
            tr = _box_entry(bvh_box, right, ox, oy, oz, ix, iy, iz, nx, ny, nz, best)
            if tl < np.inf:
                if tr < np.inf:
                    if tr < tl:
                        stack_n[sp] = left
                        stack_t[sp] = tl
                        n = right
                    else:
                        stack_n[sp] = right
                        stack_t[sp] = tr
                        n = left
                    sp += 1
                else:
                    n = left
                continue
            elif tr < np.inf:
                n = right
                continue
        # pop the next node the ray may still meet before its nearest hit so far
        n = -1
        while sp > 0:
            sp -= 1
            if stack_t[sp] <= best * ROBUST_SCALE:
                n = stack_n[sp]
                break
        if n < 0:
            break
    return best if hit >= 0 else np.inf, hit, hb1, hb2


@njit(cache=True, parallel=False)
def cast_mesh_rays(origins, dirs, node_start, tri_start, bvh_box, bvh_meta, tri_v):
    """mesh_hit for many rays (tmax = inf): origins (R, 3) mm, dirs (R, 3) unit. Returns (t (R,) mm, inf for
    none; tri (R,) int64, the global row of tri_v, -1 for none)."""
    R = origins.shape[0]
    t = np.empty(R)
    tri = np.empty(R, dtype=np.int64)
    for r in range(R):
        tt, ii, _, _ = mesh_hit(origins[r, 0], origins[r, 1], origins[r, 2], dirs[r, 0], dirs[r, 1], dirs[r, 2],
                                np.inf, node_start, tri_start, bvh_box, bvh_meta, tri_v)
        t[r] = tt
        tri[r] = ii
    return t, tri


# --------------------------------------------------------------------------
# reference
# --------------------------------------------------------------------------
def mesh_hit_reference(o, d, tri_v, tmax: float = np.inf) -> tuple[float, int, float, float]:
    """The nearest hit with 0 < t < tmax of the ray o (3,) mm + t d (3,) (unit) on every triangle of tri_v
    (T, 9) by brute force (numpy, the same watertight two-sided test as :func:`mesh_hit`). Returns
    (t mm, tri, b1, b2): tri the row of tri_v (-1 and t = inf if none), b1, b2 the barycentric weights of
    vertices 1 and 2."""
    o = np.asarray(o, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    tri_v = np.asarray(tri_v, dtype=np.float64).reshape(-1, 3, 3)
    ax, ay, az = abs(d[0]), abs(d[1]), abs(d[2])
    kz = 0  # the same choice (and ties) as mesh_hit
    if ay > ax:
        kz = 1
    if az > max(ax, ay):
        kz = 2
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    if d[kz] < 0.0:
        kx, ky = ky, kx
    sx, sy, sz = d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]
    P = tri_v - o  # (T, 3, 3)
    Pz = P[:, :, kz]
    Px = P[:, :, kx] - sx * Pz
    Py = P[:, :, ky] - sy * Pz
    Ax, Bx, Cx = Px[:, 0], Px[:, 1], Px[:, 2]
    Ay, By, Cy = Py[:, 0], Py[:, 1], Py[:, 2]
    U = Cx * By - Cy * Bx
    V = Ax * Cy - Ay * Cx
    W = Bx * Ay - By * Ax
    inside = ~(((U < 0) | (V < 0) | (W < 0)) & ((U > 0) | (V > 0) | (W > 0)))
    det = U + V + W
    inside &= det != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (U * Pz[:, 0] + V * Pz[:, 1] + W * Pz[:, 2]) * sz / det
    t = np.where(inside & (t > 0.0) & (t < tmax), t, np.inf)
    if t.size == 0 or not np.isfinite(t.min()):
        return np.inf, -1, 0.0, 0.0
    i = int(np.argmin(t))
    return float(t[i]), i, float(V[i] / det[i]), float(W[i] / det[i])
