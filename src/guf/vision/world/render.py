"""The ray-casting receptor renderer: any eye, any pose and attitude, any world (issue 17).

Each receptor's value is the integral of the world's luminance over its Gaussian acceptance (standard deviation
sigma per tangent axis). The Gaussian is split, ``sigma^2 = sigma1^2 + s^2``: a fixed quadrature of the
sigma1 part (rays), each ray's luminance pre-filtered analytically by a Gaussian footprint of angular standard
deviation ``s`` projected onto the surface it hits (so distant and oblique texture fades to its mean instead
of aliasing). A receptor whose acceptance lies on one plane of uniform or sinusoidal texture (its axis, the one-
surface rule's 9 rays and the 8 probes meet it, no small object near, its horizon beyond PLANE_HORIZON sigma)
takes the **plane** tier (``_plane_sines``: the integral reduced to one dimension, exact across the plane's
horizon direction, 24 nodes along it, no rays); the others take one of three ray tiers, chosen per receptor and
per frame by what its rays see (docs/vision.md):

* **surface**: a 3 x 3 Gauss-Hermite product rule (sigma1 = 0.6 sigma, s = 0.8 sigma), when its rays and 8 probes
  at PROBE_RADIUS sigma meet one surface, no small object's silhouette comes within NEAR_SIGMAS sigma, and the
  texture is faint at the acceptance's scale or changes little across it (the rays' distances within TRATIO_MAX);
* **chirp**: one surface whose texture's frequency changes across the acceptance (a floor or a wall seen
  obliquely): a Gaussian sunflower of N_CHIRP rays, footprint CHIRP_FOOTPRINT sigma;
* **dense**: two or more surfaces (an edge; the sky's horizon counts as one), or a small object near: a
  sunflower of N_DENSE rays, footprint DENSE_FOOTPRINT sigma, or of 256 or 128 rays where the edge is faint
  (DENSE_RULES: the jump its edge can make). Every ray is cast, but shaded by cells (``_dense_cells``): the
  rays grouped by RAYS_PER_CELL, a cell on one surface shaded once at its rays' centroid with the footprint of their
  spread; in the full rule a cell whose centre and every neighbour's centre meet one surface is taken as lying on
  it without casting its rays (not near a small object).

Each receptor's rays are cast only at the objects whose bounding sphere comes within the rules' cone of its axis
(``_cull``; exact: the cone holds every ray).

Surfaces and materials are those of guf.vision.world.layout; textures are pre-filtered by :func:`shade_hit`
by material: sinusoids analytically (``exp(-k^T S k / 2)``), checkers and square waves by their filtered closed
forms, images by their Gaussian pyramid (guf.vision.world.textures), the sky gradient at the ray and a panorama by
its pyramid. The kernels are compiled without numba's reference counts (guf.kernels: they were ~100 ns a ray) and
call the cast, the surface frame and the materials directly (one kernel for every world: a world's unused
branches cost nothing measurable once nothing is counted, and passing the functions as first-class arguments
cost ~25 ns a ray).

:meth:`WorldRenderer.reference` is the converged reference (``n`` rays per receptor from a Gaussian sunflower,
footprints of ``2 / sqrt(n)`` sigma), used by ``guf eye check`` (guf.vision.world.check) and the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from guf.kernels import KERNEL, stack_f64, stack_i64

from guf.vision.world.layout import (BG_PANORAMA, BG_SKY, K_CYLINDER, K_DISC, K_MESH, K_PLANE, K_RECT, K_SPHERE,
                                     M_CHECKER, M_IMAGE, M_SINES, M_SQUARE, M_UNIFORM)
from guf.vision.world.bvh import mesh_hit
from guf.vision.world.textures import checker_filtered_cov, image_sample, panorama_sample, square_wave_filtered

#: the one-surface rule: Gauss-Hermite nodes per axis, the quadrature part sigma1 / sigma, the footprint s / sigma
GH_NODES, GH_SIGMA1, FOOTPRINT = 3, 0.6, 0.8
#: the chirp rule (one surface whose texture's frequency changes across the acceptance: a floor or wall seen
#: obliquely): a Gaussian sunflower of N_CHIRP rays, footprint CHIRP_FOOTPRINT sigma
N_CHIRP, CHIRP_FOOTPRINT = 96, 0.35
#: the dense rule of a receptor that sees more than one surface or a small object: rays, footprint / sigma
N_DENSE, DENSE_FOOTPRINT = 512, 0.15
#: the dense rules by the jump an edge can make (the luminance spread of the grid and probes, widened by their
#: textures' amplitude at DENSE_FOOTPRINT, as a fraction of the world's luminance range): (rays, footprint / sigma,
#: largest jump). A sampled edge errs by ~ jump * rays^(-3/4), so the smaller rules take the jumps at which their
#: error is the full rule's at a jump of the whole range: (n / N_DENSE)^(3/4)
DENSE_RULES = ((N_DENSE, DENSE_FOOTPRINT, math.inf),
               (256, DENSE_FOOTPRINT * math.sqrt(2.0), 0.5 ** 0.75),
               (128, DENSE_FOOTPRINT * 2.0, 0.25 ** 0.75))
#: the dense rules by cells (``_dense_cells``): a rule's rays grouped by the nearest point of a sunflower of
#: rays / RAYS_PER_CELL points, each cell on one surface shaded once at its rays' centroid with a footprint of
#: their spread; MAX_CELL bounds a cell's rays
RAYS_PER_CELL, MAX_CELL = 8, 64
#: the most cells of one rule (the full rule's)
MAX_CELLS = N_DENSE // RAYS_PER_CELL
#: the one-surface rule takes a texture whose amplitude, blurred by the whole acceptance, exceeds AMP_TOL of the
#: world's luminance range only where its rays' distances differ by less than TRATIO_MAX (else the chirp rule)
AMP_TOL, TRATIO_MAX = 0.002, 1.25
#: a small object's bounding cone within this many sigma of a receptor's axis makes the receptor complex
NEAR_SIGMAS = 3.0
#: image textures and panoramas are their pixels' band-limited interpolant blurred by a Gaussian of this many pixels
#: (std): every lookup's footprint is at least that (the lookups' accurate range, guf.vision.world.textures)
IMAGE_PIXEL_BLUR = 0.7
#: hits nearer than this (mm) are ignored (self-intersection)
T_MIN = 1e-9
INF = math.inf


# ---------------------------------------------------------------------------------------------- quadratures
def sunflower(n: int, s1: float) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian sunflower: n tangent-plane offsets (n, 2) (units of sigma) of a Gaussian of standard deviation
    s1 (radii at the Gaussian's quantiles, the golden angle between points) and equal weights (n,)."""
    i = np.arange(n) + 0.5
    r = np.sqrt(-2.0 * np.log(1.0 - i / n)) * s1
    th = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.c_[r * np.cos(th), r * np.sin(th)], np.full(n, 1.0 / n)


def gauss_hermite_product(n: int, s1: float) -> tuple[np.ndarray, np.ndarray]:
    """The n x n Gauss-Hermite product rule of a Gaussian of standard deviation s1: offsets (n^2, 2), weights."""
    x, w = np.polynomial.hermite_e.hermegauss(n)
    w = w / w.sum()
    X, Y = np.meshgrid(x * s1, x * s1, indexing="ij")
    return np.c_[X.ravel(), Y.ravel()], np.outer(w, w).ravel()


def offset_table(offsets_sigma: np.ndarray, sigma: float) -> np.ndarray:
    """(n, 3): (cos r, sin r cos th, sin r sin th) of tangent-plane offsets (units of sigma) by the exponential map,
    so that a ray is ``c a + s1 e1 + s2 e2`` for a receptor axis a and tangent basis (e1, e2)."""
    x = offsets_sigma[:, 0] * sigma
    y = offsets_sigma[:, 1] * sigma
    r = np.hypot(x, y)
    sr = np.where(r > 0, np.sin(r) / np.where(r > 0, r, 1.0), 1.0)
    return np.ascontiguousarray(np.c_[np.cos(r), x * sr, y * sr])


@njit(**KERNEL)
def cast_meshes(ox, oy, oz, dx, dy, dz, time, m0, m1, best_t, active, obj_int, obj_motion, tri_v, bvh_box,
                bvh_meta):
    """The nearest hit nearer than best_t on the meshes m0 .. m1 - 1: (t, object, triangle, b1, b2); object -1
    when none is nearer."""
    best_o = -1
    best_tri = -1
    bb1 = 0.0
    bb2 = 0.0
    for i in range(m0, m1):
        if active[i] == 0:
            continue
        t, tri, b1, b2 = mesh_hit(ox - obj_motion[i, 0] * time, oy - obj_motion[i, 1] * time,
                                  oz - obj_motion[i, 2] * time, dx, dy, dz, best_t, obj_int[i, 2], obj_int[i, 0],
                                  bvh_box, bvh_meta, tri_v)
        if tri >= 0 and t < best_t:
            best_t = t
            best_o = i
            best_tri = tri
            bb1 = b1
            bb2 = b2
    return best_t, best_o, best_tri, bb1, bb2


@njit(inline="always", **KERNEL)
def cast_analytic(ox, oy, oz, dx, dy, dz, time, kstart, active, geom, obj_int, obj_motion, tri_v, bvh_box,
                  bvh_meta):
    """The first analytic surface (planes, rectangles, discs, cylinders, spheres) along the ray o + t d (d unit,
    world mm): (t, object, -1, 0, 0); object -1 (and t = inf) when the ray meets none. The first part of
    :func:`cast_all`.

    Objects are sorted by kind, kind k's rows kstart[k] .. kstart[k + 1] - 1; geom is their geometry at the
    frame's time (WorldRenderer moves them)."""
    best_t = INF
    best_o = -1
    for i in range(kstart[K_PLANE], kstart[K_PLANE + 1]):
        if active[i] == 0:
            continue
        nd = geom[i, 3] * dx + geom[i, 4] * dy + geom[i, 5] * dz
        if nd != 0.0:
            t = (geom[i, 3] * (geom[i, 0] - ox) + geom[i, 4] * (geom[i, 1] - oy) + geom[i, 5] * (geom[i, 2] - oz)) / nd
            if t > T_MIN and t < best_t:
                best_t = t
                best_o = i
    for i in range(kstart[K_RECT], kstart[K_DISC + 1]):
        if active[i] == 0:
            continue
        nd = geom[i, 3] * dx + geom[i, 4] * dy + geom[i, 5] * dz
        if nd == 0.0:
            continue
        t = (geom[i, 3] * (geom[i, 0] - ox) + geom[i, 4] * (geom[i, 1] - oy) + geom[i, 5] * (geom[i, 2] - oz)) / nd
        if t <= T_MIN or t >= best_t:
            continue
        qx = ox + t * dx - geom[i, 0]
        qy = oy + t * dy - geom[i, 1]
        qz = oz + t * dz - geom[i, 2]
        u = qx * geom[i, 6] + qy * geom[i, 7] + qz * geom[i, 8]
        v = qx * geom[i, 9] + qy * geom[i, 10] + qz * geom[i, 11]
        if i < kstart[K_DISC]:
            if abs(u) > geom[i, 12] or abs(v) > geom[i, 13]:
                continue
        elif u * u + v * v > geom[i, 12] * geom[i, 12]:
            continue
        best_t = t
        best_o = i
    for i in range(kstart[K_CYLINDER], kstart[K_CYLINDER + 1]):
        if active[i] == 0:
            continue
        wx = ox - geom[i, 0]
        wy = oy - geom[i, 1]
        wz = oz - geom[i, 2]
        dn = dx * geom[i, 3] + dy * geom[i, 4] + dz * geom[i, 5]
        wn = wx * geom[i, 3] + wy * geom[i, 4] + wz * geom[i, 5]
        ax = dx - dn * geom[i, 3]
        ay = dy - dn * geom[i, 4]
        az = dz - dn * geom[i, 5]
        bx = wx - wn * geom[i, 3]
        by = wy - wn * geom[i, 4]
        bz = wz - wn * geom[i, 5]
        a = ax * ax + ay * ay + az * az
        if a < 1e-300:
            continue
        b = ax * bx + ay * by + az * bz
        c = bx * bx + by * by + bz * bz - geom[i, 12] * geom[i, 12]
        disc = b * b - a * c
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        t = (-b - sq) / a
        if t > T_MIN and t < best_t:
            h = wn + t * dn
            if h >= 0.0 and h <= geom[i, 13]:
                best_t = t
                best_o = i
                continue
        t = (-b + sq) / a
        if t > T_MIN and t < best_t:
            h = wn + t * dn
            if h >= 0.0 and h <= geom[i, 13]:
                best_t = t
                best_o = i
    for i in range(kstart[K_SPHERE], kstart[K_SPHERE + 1]):
        if active[i] == 0:
            continue
        wx = ox - geom[i, 0]
        wy = oy - geom[i, 1]
        wz = oz - geom[i, 2]
        b = wx * dx + wy * dy + wz * dz
        c = wx * wx + wy * wy + wz * wz - geom[i, 12] * geom[i, 12]
        disc = b * b - c
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        t = -b - sq
        if t <= T_MIN:
            t = -b + sq
        if t > T_MIN and t < best_t:
            best_t = t
            best_o = i
    return best_t, best_o, -1, 0.0, 0.0


@njit(inline="always", **KERNEL)
def cast_all(ox, oy, oz, dx, dy, dz, time, kstart, active, geom, obj_int, obj_motion, tri_v, bvh_box, bvh_meta):
    """The first surface along the ray o + t d (d unit, world mm): (t, object, triangle, b1, b2); object -1 (and
    t = inf) when the ray meets nothing; triangle and the barycentric b1, b2 for meshes (-1, 0, 0 otherwise).

    Objects are sorted by kind, kind k's rows kstart[k] .. kstart[k + 1] - 1; geom is their geometry at the
    frame's time (WorldRenderer moves the analytic objects; meshes move by obj_motion * time here). The analytic
    primitives by :func:`cast_analytic`, then the meshes nearer than their hit."""
    best_t, best_o, best_tri, bb1, bb2 = cast_analytic(ox, oy, oz, dx, dy, dz, time, kstart, active, geom, obj_int,
                                                       obj_motion, tri_v, bvh_box, bvh_meta)
    if kstart[K_MESH + 1] > kstart[K_MESH]:
        t, o, tri, b1, b2 = cast_meshes(ox, oy, oz, dx, dy, dz, time, kstart[K_MESH], kstart[K_MESH + 1], best_t,
                                        active, obj_int, obj_motion, tri_v, bvh_box, bvh_meta)
        if o >= 0:
            best_t = t
            best_o = o
            best_tri = tri
            bb1 = b1
            bb2 = b2
    return best_t, best_o, best_tri, bb1, bb2


@njit(inline="always", **KERNEL)
def frame_planar(o, tri, b1, b2, hx, hy, hz, time, obj_kind, obj_geom, obj_motion, tri_v, tri_uv):
    """:func:`surface_frame` of planes, rectangles and discs. At the hit point h (world mm) of object o: the surface
    coordinates (u, v) (mm, before the texture's own motion), the unit normal n and the gradients of u and v along
    the surface (gu, gv: world vectors in the tangent plane, so that du = gu . dp for a displacement dp on the
    surface). obj_geom: the geometry at the frame's time (meshes: at time 0, moved by obj_motion * time)."""
    k = obj_kind[o]
    qx = hx - obj_geom[o, 0]
    qy = hy - obj_geom[o, 1]
    qz = hz - obj_geom[o, 2]
    if k <= K_DISC:
        u = qx * obj_geom[o, 6] + qy * obj_geom[o, 7] + qz * obj_geom[o, 8]
        v = qx * obj_geom[o, 9] + qy * obj_geom[o, 10] + qz * obj_geom[o, 11]
        return (u, v, obj_geom[o, 3], obj_geom[o, 4], obj_geom[o, 5], obj_geom[o, 6], obj_geom[o, 7], obj_geom[o, 8],
                obj_geom[o, 9], obj_geom[o, 10], obj_geom[o, 11])


@njit(inline="always", **KERNEL)
def surface_frame(o, tri, b1, b2, hx, hy, hz, time, obj_kind, obj_geom, obj_motion, tri_v, tri_uv):
    """At the hit point h (world mm) of object o: the surface coordinates (u, v) (mm, before the texture's own
    motion), the unit normal n and the gradients of u and v along the surface (gu, gv: world vectors in the
    tangent plane, so that du = gu . dp for a displacement dp on the surface). obj_geom: the geometry at the
    frame's time (meshes: at time 0, moved by obj_motion * time)."""
    k = obj_kind[o]
    if k <= K_DISC:
        return frame_planar(o, tri, b1, b2, hx, hy, hz, time, obj_kind, obj_geom, obj_motion, tri_v, tri_uv)
    qx = hx - obj_geom[o, 0]
    qy = hy - obj_geom[o, 1]
    qz = hz - obj_geom[o, 2]
    if k == K_CYLINDER:
        h = qx * obj_geom[o, 3] + qy * obj_geom[o, 4] + qz * obj_geom[o, 5]
        rx = qx - h * obj_geom[o, 3]
        ry = qy - h * obj_geom[o, 4]
        rz = qz - h * obj_geom[o, 5]
        x = rx * obj_geom[o, 6] + ry * obj_geom[o, 7] + rz * obj_geom[o, 8]
        y = rx * obj_geom[o, 9] + ry * obj_geom[o, 10] + rz * obj_geom[o, 11]
        az = math.atan2(y, x)
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        r = r if r > 0 else 1.0
        nx, ny, nz = rx / r, ry / r, rz / r
        # the azimuth's direction: (-sin az) e_u + (cos az) e_v, a unit vector; du = R daz
        ca, sa = math.cos(az), math.sin(az)
        tx = -sa * obj_geom[o, 6] + ca * obj_geom[o, 9]
        ty = -sa * obj_geom[o, 7] + ca * obj_geom[o, 10]
        tz = -sa * obj_geom[o, 8] + ca * obj_geom[o, 11]
        return obj_geom[o, 12] * az, h, nx, ny, nz, tx, ty, tz, obj_geom[o, 3], obj_geom[o, 4], obj_geom[o, 5]
    if k == K_SPHERE:
        R = obj_geom[o, 12]
        r = math.sqrt(qx * qx + qy * qy + qz * qz)
        r = r if r > 0 else 1.0
        nx, ny, nz = qx / r, qy / r, qz / r
        z = nx * obj_geom[o, 3] + ny * obj_geom[o, 4] + nz * obj_geom[o, 5]
        x = nx * obj_geom[o, 6] + ny * obj_geom[o, 7] + nz * obj_geom[o, 8]
        y = nx * obj_geom[o, 9] + ny * obj_geom[o, 10] + nz * obj_geom[o, 11]
        az = math.atan2(y, x)
        el = math.asin(min(1.0, max(-1.0, z)))
        ca, sa = math.cos(az), math.sin(az)
        ce = max(math.cos(el), 1e-6)
        tx = (-sa * obj_geom[o, 6] + ca * obj_geom[o, 9]) / ce
        ty = (-sa * obj_geom[o, 7] + ca * obj_geom[o, 10]) / ce
        tz = (-sa * obj_geom[o, 8] + ca * obj_geom[o, 11]) / ce
        # the meridian towards the pole: n_pole - z n, over cos el
        mx = (obj_geom[o, 3] - z * nx) / ce
        my = (obj_geom[o, 4] - z * ny) / ce
        mz = (obj_geom[o, 5] - z * nz) / ce
        return R * az, R * el, nx, ny, nz, tx, ty, tz, mx, my, mz
    # a mesh triangle: barycentric uv, the gradients of the triangle's linear uv map
    b0 = 1.0 - b1 - b2
    u = b0 * tri_uv[tri, 0] + b1 * tri_uv[tri, 2] + b2 * tri_uv[tri, 4]
    v = b0 * tri_uv[tri, 1] + b1 * tri_uv[tri, 3] + b2 * tri_uv[tri, 5]
    e1x, e1y, e1z = tri_v[tri, 3] - tri_v[tri, 0], tri_v[tri, 4] - tri_v[tri, 1], tri_v[tri, 5] - tri_v[tri, 2]
    e2x, e2y, e2z = tri_v[tri, 6] - tri_v[tri, 0], tri_v[tri, 7] - tri_v[tri, 1], tri_v[tri, 8] - tri_v[tri, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn == 0.0:
        return u, v, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    # the dual basis of (e1, e2) in the triangle's plane: grad f = sum over i of (f_i - f_0) * dual_i
    a11 = e1x * e1x + e1y * e1y + e1z * e1z
    a12 = e1x * e2x + e1y * e2y + e1z * e2z
    a22 = e2x * e2x + e2y * e2y + e2z * e2z
    det = a11 * a22 - a12 * a12
    i11, i12, i22 = a22 / det, -a12 / det, a11 / det
    d1x, d1y, d1z = i11 * e1x + i12 * e2x, i11 * e1y + i12 * e2y, i11 * e1z + i12 * e2z
    d2x, d2y, d2z = i12 * e1x + i22 * e2x, i12 * e1y + i22 * e2y, i12 * e1z + i22 * e2z
    du1, du2 = tri_uv[tri, 2] - tri_uv[tri, 0], tri_uv[tri, 4] - tri_uv[tri, 0]
    dv1, dv2 = tri_uv[tri, 3] - tri_uv[tri, 1], tri_uv[tri, 5] - tri_uv[tri, 1]
    return (u, v, nx, ny, nz, du1 * d1x + du2 * d2x, du1 * d1y + du2 * d2y, du1 * d1z + du2 * d2z,
            dv1 * d1x + dv2 * d2x, dv1 * d1y + dv2 * d2y, dv1 * d1z + dv2 * d2z)



@njit(inline="always", **KERNEL)
def panorama_real(img, dx, dy, dz, yaw, s, img_first, img_level, img_data):
    """The panorama lookup (guf.vision.world.textures.panorama_sample), the footprint at least IMAGE_PIXEL_BLUR
    of the panorama's pixels (its definition, as for image textures)."""
    px = 2.0 * math.pi / img_level[img_first[img], 2]
    return panorama_sample(img, dx, dy, dz, yaw, math.sqrt(s * s + (IMAGE_PIXEL_BLUR * px) ** 2), img_first,
                           img_level, img_data)


@njit(inline="always", **KERNEL)
def background(dx, dy, dz, s, bg_kind, bg_par, img_first, img_level, img_data):
    """The luminance of a ray that meets nothing, along d (unit, world), footprint s (rad)."""
    if bg_kind == BG_SKY:
        if dz >= 0.0:
            return bg_par[0] + (bg_par[1] - bg_par[0]) * min(1.0, dz) ** bg_par[3]
        return bg_par[2]
    if bg_kind == BG_PANORAMA:
        return bg_par[3] + bg_par[2] * panorama_real(int(bg_par[0]), dx, dy, dz, bg_par[1], s, img_first,
                                                       img_level, img_data)
    return bg_par[0]


@njit(inline="always", **KERNEL)
def material_sines(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first, img_level,
        img_data):
    """(L, A) of material m if uniform or sinusoids, seen with the footprint covariance (suu, suv, svv) (mm^2) in
    texture coordinates at (u, v); see :func:`material_all`."""
    if mk == M_SINES:
        L = mean
        A = 0.0
        for c in range(mat_comp_start[m], mat_comp_start[m + 1]):
            ku = comp[c, 0]
            kv = comp[c, 1]
            e = 0.5 * (ku * ku * suu + 2.0 * ku * kv * suv + kv * kv * svv)
            if e < 40.0:
                L += comp[c, 2] * math.exp(-e) * math.cos(ku * u + kv * v + comp[c, 3])
            if widen > 0.0 and e * widen < 40.0:
                A += abs(comp[c, 2]) * math.exp(-e * widen)
        return L, A
    return mean, 0.0


@njit(inline="always", **KERNEL)
def material_procedural(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first, img_level,
        img_data):
    """(L, A) of material m, every kind but images; see :func:`material_all`."""
    if mk != M_CHECKER and mk != M_SQUARE:
        return material_sines(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first,
                              img_level, img_data)
    if mk == M_CHECKER:
        a = suu / (mat_par[m, 0] * mat_par[m, 0])
        b = suv / (mat_par[m, 0] * mat_par[m, 1])
        c = svv / (mat_par[m, 1] * mat_par[m, 1])
        q = checker_filtered_cov(u / mat_par[m, 0] + mat_par[m, 3], v / mat_par[m, 1] + mat_par[m, 4], a, b, c)
        # the fundamentals' amplitude under the wider footprint (a checker's (1, +-1) terms: 8 / pi^2 each)
        A = mean * mat_par[m, 2] * (16.0 / math.pi ** 2) * math.exp(
            -2.0 * math.pi ** 2 * (a + c - 2.0 * abs(b)) * widen) if widen > 0.0 else 0.0
        return mean * (1.0 + mat_par[m, 2] * q), A
    if mk == M_SQUARE:
        ca, sa = math.cos(mat_par[m, 1]), math.sin(mat_par[m, 1])
        x = (u * ca + v * sa) / mat_par[m, 0] + mat_par[m, 3]
        sx = math.sqrt(max(0.0, ca * ca * suu + 2.0 * ca * sa * suv + sa * sa * svv)) / mat_par[m, 0]
        A = (mean * mat_par[m, 2] * (4.0 / math.pi) * math.exp(-2.0 * math.pi ** 2 * sx * sx * widen)
             if widen > 0.0 else 0.0)
        return mean * (1.0 + mat_par[m, 2] * square_wave_filtered(x, sx)), A
    return mean, 0.0


@njit(inline="always", **KERNEL)
def material_all(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first, img_level,
        img_data):
    """(L, A): the luminance of material m at texture coordinates (u, v) (mm) pre-filtered by the footprint
    covariance (suu, suv, svv) (mm^2), and a bound on the texture amplitude a footprint ``widen`` times the
    variance leaves (guf.vision.world.layout: M_UNIFORM .. M_IMAGE)."""
    if mk != M_IMAGE:
        return material_procedural(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first,
                                   img_level, img_data)
    img = int(mat_par[m, 0])
    H = img_level[img_first[img], 1]
    W = img_level[img_first[img], 2]
    cu = W / mat_par[m, 1]
    cv = H / mat_par[m, 2]
    # an image texture is its pixels' band-limited interpolant blurred by IMAGE_PIXEL_BLUR texels (the
    # lookups' accurate range: guf.vision.world.textures), so a footprint never falls below that
    b2 = IMAGE_PIXEL_BLUR * IMAGE_PIXEL_BLUR
    val = image_sample(img, (u / mat_par[m, 1] + mat_par[m, 5]) * W, (v / mat_par[m, 2] + mat_par[m, 6]) * H,
                       suu * cu * cu + b2, suv * cu * cv, svv * cv * cv + b2, img_first, img_level, img_data)
    # an image's detail: up to its whole range, unless the wider footprint spans the image (then its mean)
    big = math.sqrt(min(suu * cu * cu, svv * cv * cv) * widen)
    A = abs(mat_par[m, 3]) if big < 0.5 * min(W, H) else 0.0
    return mat_par[m, 4] + mat_par[m, 3] * val, A


@njit(inline="always", **KERNEL)
def shade_hit(o, tri, b1, b2, t, dx, dy, dz, ox, oy, oz, s, widen, time, obj_kind, obj_geom, obj_mat,
              obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp, img_first, img_level, img_data, tri_v,
              tri_uv):
    """(L, A): the luminance of object o hit at ray parameter t along d from the eye at (ox, oy, oz), pre-filtered
    by the ray's Gaussian footprint of angular standard deviation s (rad) projected onto the surface; and A, a
    bound on the texture's amplitude (luminance) that survives a footprint ``sqrt(widen)`` times wider (the
    whole acceptance: how much texture the receptor can see here), not computed (0, for procedural textures) when
    widen is 0 (the rules that need only L)."""
    m = obj_mat[o]
    mk = mat_kind[m]
    mean = mat_mean[m]
    if mk == 0:  # a uniform surface: no frame, no footprint
        return mean, 0.0
    hx, hy, hz = ox + t * dx, oy + t * dy, oz + t * dz
    u, v, nx, ny, nz, gux, guy, guz, gvx, gvy, gvz = surface_frame(o, tri, b1, b2, hx, hy, hz, time, obj_kind,
                                                             obj_geom, obj_motion, tri_v, tri_uv)
    u -= obj_motion[o, 3] * time
    v -= obj_motion[o, 4] * time
    # the footprint: an isotropic Gaussian of std s t across the ray, projected along d onto the tangent plane.
    # Basis across the ray: a = d x n (in the surface, unstretched), b = d x a (stretched by 1 / |n.d|)
    nd = nx * dx + ny * dy + nz * dz
    ax = dy * nz - dz * ny
    ay = dz * nx - dx * nz
    az = dx * ny - dy * nx
    an = math.sqrt(ax * ax + ay * ay + az * az)
    if an < 1e-12:  # looking straight at the surface: any a across the ray
        if abs(dx) < 0.9:
            ax, ay, az = 0.0, -dz, dy
        else:
            ax, ay, az = dz, 0.0, -dx
        an = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / an, ay / an, az / an
    bx = dy * az - dz * ay
    by = dz * ax - dx * az
    bz = dx * ay - dy * ax
    # b projected along d onto the plane: b - d (n.b) / (n.d)
    ndc = nd if abs(nd) > 1e-9 else (1e-9 if nd >= 0 else -1e-9)
    f = (nx * bx + ny * by + nz * bz) / ndc
    mbx, mby, mbz = bx - f * dx, by - f * dy, bz - f * dz
    st = s * t
    ua = (gux * ax + guy * ay + guz * az) * st
    va = (gvx * ax + gvy * ay + gvz * az) * st
    ub = (gux * mbx + guy * mby + guz * mbz) * st
    vb = (gvx * mbx + gvy * mby + gvz * mbz) * st
    suu = ua * ua + ub * ub
    suv = ua * va + ub * vb
    svv = va * va + vb * vb
    return material_all(m, mk, mean, u, v, suu, suv, svv, widen, mat_par, mat_comp_start, comp, img_first, img_level,
                 img_data)


# ---------------------------------------------------------------------------------------------- the frame
#: the probe rays of edge detection: 8 at this radius (sigma), ids only; an edge nearer than
#: PROBE_RADIUS cos(22.5 deg) ~ 2.0 sigma to the axis separates at least one probe from the axis
PROBE_RADIUS = 2.2
N_PROBES = 8
#: tiers, as :func:`render_frame` reports them per receptor (TIER_DENSE + the dense rule's index; TIER_PLANE last)
TIER_SURFACE, TIER_CHIRP, TIER_DENSE = 0, 1, 2
TIER_NAMES = (("surface", "chirp") + tuple("dense" if n == N_DENSE else f"dense-{n}" for n, _, _ in DENSE_RULES)
              + ("plane",))
TIER_PLANE = len(TIER_NAMES) - 1
#: the plane rule (``_plane_sines``): Gauss-Hermite nodes across the plane's horizon direction, the footprint
#: along it / sigma, and the nearest the plane's horizon may come to the axis (sigma; nearer, the ray tiers)
PLANE_NODES, PLANE_FOOTPRINT, PLANE_HORIZON = 24, 0.3, 5.0


def bounding_spheres(obj_kind, obj_geom, obj_int, tri_v) -> np.ndarray:
    """(N, 4): centre (mm) and radius of each object's bounding sphere at time 0; radius inf for unbounded
    objects (planes, unbounded cylinders)."""
    out = np.zeros((obj_kind.shape[0], 4))
    for i, k in enumerate(obj_kind):
        g = obj_geom[i]
        o, n = g[0:3], g[3:6]
        if k == K_PLANE or (k == K_CYLINDER and not math.isfinite(g[13])):
            out[i] = (*o, INF)
        elif k == K_RECT:
            out[i] = (*o, math.hypot(g[12], g[13]))
        elif k == K_DISC or k == K_SPHERE:
            out[i] = (*o, g[12])
        elif k == K_CYLINDER:
            out[i] = (*(o + n * g[13] / 2), math.hypot(g[12], g[13] / 2))
        else:
            v = tri_v[obj_int[i, 0]:obj_int[i, 0] + obj_int[i, 1]].reshape(-1, 3)
            lo, hi = v.min(0), v.max(0)
            out[i] = (*((lo + hi) / 2), float(np.linalg.norm(hi - lo) / 2))
    return out


@njit(**KERNEL)
def _near_small(px, py, pz, ax, ay, az, sigma, small, spheres, obj_kind, obj_geom):
    """The first small object near the receptor axis a (its silhouette within NEAR_SIGMAS sigma), or -1.
    small: the finite objects whose bounding sphere (spheres, at the frame's time) does not hold the eye."""
    lim = NEAR_SIGMAS * sigma
    for j in range(small.shape[0]):
        i = small[j]
        cx = spheres[i, 0] - px
        cy = spheres[i, 1] - py
        cz = spheres[i, 2] - pz
        dist = math.sqrt(cx * cx + cy * cy + cz * cz)
        if dist <= spheres[i, 3]:
            return i  # the eye came inside it (a moving object): treat as near
        alpha = math.asin(spheres[i, 3] / dist)
        cosang = (cx * ax + cy * ay + cz * az) / dist
        ang = math.acos(min(1.0, max(-1.0, cosang)))
        if ang > alpha + lim:
            continue
        if obj_kind[i] == K_CYLINDER:
            # the angle from a to the cylinder's axis segment, less the cylinder's angular radius there
            bx = obj_geom[i, 0] - px
            by = obj_geom[i, 1] - py
            bz = obj_geom[i, 2] - pz
            best = 10.0
            for q in range(9):
                h = obj_geom[i, 13] * q / 8.0
                qx, qy, qz = bx + h * obj_geom[i, 3], by + h * obj_geom[i, 4], bz + h * obj_geom[i, 5]
                dq = math.sqrt(qx * qx + qy * qy + qz * qz)
                if dq <= obj_geom[i, 12]:
                    best = 0.0
                    break
                ca = (qx * ax + qy * ay + qz * az) / dq
                angq = math.acos(min(1.0, max(-1.0, ca))) - math.asin(obj_geom[i, 12] / dq)
                if angq < best:
                    best = angq
            # the segment sampled at 9 points: allow for the gap between samples
            seg = obj_geom[i, 13] / 8.0 / max(dist - spheres[i, 3], 1e-9)
            if best > lim + seg:
                continue
        return i
    return -1


@njit(inline="always", **KERNEL)
def _direction(tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2):
    """Ray k of a rule's exponential-map table tab about a receptor: its axis a and tangent basis (f, g), world."""
    return (tab[k, 0] * a0 + tab[k, 1] * f0 + tab[k, 2] * g0, tab[k, 0] * a1 + tab[k, 1] * f1 + tab[k, 2] * g1,
            tab[k, 0] * a2 + tab[k, 1] * f2 + tab[k, 2] * g2)


@njit(inline="always", **KERNEL)
def _grid_or_probe(grid_tab, probe_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2):
    """Ray k of the one-surface rule's grid followed by the probes (:func:`_direction`)."""
    if k < grid_tab.shape[0]:
        return _direction(grid_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
    return _direction(probe_tab, k - grid_tab.shape[0], a0, a1, a2, f0, f1, f2, g0, g1, g2)


@njit(inline="always", **KERNEL)
def _meets_only(sid, k0, k1, grid_tab, probe_tab, a0, a1, a2, f0, f1, f2, g0, g1, g2, p, time, sigma, small, spheres,
                kstart, active, obj_kind, obj_geom, obj_int, obj_motion, tri_v, bvh_box, bvh_meta, bg_kind):
    """Whether rays k0 .. k1 - 1 of the grid and probes (:func:`_grid_or_probe`) all meet surface sid
    (:func:`_surface_id`) and no other small object's silhouette comes near the axis (:func:`_near_small`)."""
    for k in range(k0, k1):
        dx, dy, dz = _grid_or_probe(grid_tab, probe_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
        t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                     obj_motion, tri_v, bvh_box, bvh_meta)
        if _surface_id(o, dz, bg_kind) != sid:
            return False
    if small.shape[0] > 0:
        near = _near_small(p[0], p[1], p[2], a0, a1, a2, sigma, small, spheres, obj_kind, obj_geom)
        if near >= 0 and near != sid:
            return False
    return True


@njit(inline="always", **KERNEL)
def _surface_id(o, dz, bg_kind):
    """The surface a cast met, for telling surfaces apart: the object, or -1 for the background, -2 below the
    sky's horizon (another surface)."""
    if o < 0 and bg_kind == BG_SKY and dz < 0.0:
        return -2
    return o


@njit(**KERNEL)
def _dense_cells(p, time, a0, a1, a2, f0, f1, f2, g0, g1, g2, tab, cell_tab, cell_rows, cell_nb_start, cell_nb, c0,
                 nc, trust, cell_ok, s, cell_s, kstart, active, obj_kind, obj_geom, obj_int, obj_mat, obj_motion, mat_kind,
                 mat_mean, mat_par, mat_comp_start, comp, img_first, img_level, img_data, tri_v, tri_uv, bvh_box,
                 bvh_meta, bg_kind, bg_par):
    """A dense rule's sum (the luminance of its rays in tab, footprint s, summed) by its cells c0 .. c0 + nc - 1
    (:func:`dense_rule_tables`): a cell whose rays and centre all meet one surface shaded once, at its centre with
    the footprint cell_s[c] of its rays' spread, for all its rays; a cell an edge crosses shaded ray by ray. Every
    centre is cast; a cell's rays are cast unless trust holds, the cell is clear of every small object (cell_ok[c -
    c0] != 0) and the centres of the cell and of all its neighbours (cell_nb[cell_nb_start[c]:cell_nb_start[c + 1]])
    meet one surface (the cell is then taken as on it)."""
    bt = stack_f64(MAX_CELL)
    bb1 = stack_f64(MAX_CELL)
    bb2 = stack_f64(MAX_CELL)
    bo = stack_i64(MAX_CELL)
    btri = stack_i64(MAX_CELL)
    # the cells' centres first: a cell whose centre and every neighbour's centre meet one surface is taken as lying
    # on it (when trust, and no small object's bounding cone meets the cell's), its centre shaded once; the others
    # are checked ray by ray
    ct = stack_f64(MAX_CELLS)
    cb1 = stack_f64(MAX_CELLS)
    cb2 = stack_f64(MAX_CELLS)
    co = stack_i64(MAX_CELLS)
    ctri = stack_i64(MAX_CELLS)
    csid = stack_i64(MAX_CELLS)
    for q in range(nc):
        c = c0 + q
        dx, dy, dz = _direction(cell_tab, c, a0, a1, a2, f0, f1, f2, g0, g1, g2)
        t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                     obj_motion, tri_v, bvh_box, bvh_meta)
        ct[q] = t
        co[q] = o
        ctri[q] = tri
        cb1[q] = b1
        cb2[q] = b2
        csid[q] = _surface_id(o, dz, bg_kind)
    acc = 0.0
    for c in range(c0, c0 + nc):
        dx, dy, dz = _direction(cell_tab, c, a0, a1, a2, f0, f1, f2, g0, g1, g2)
        tc, oc, tric, b1c, b2c = ct[c - c0], co[c - c0], ctri[c - c0], cb1[c - c0], cb2[c - c0]
        sid = csid[c - c0]
        vouched = trust and cell_ok[c - c0] != 0
        if vouched:
            for m in range(cell_nb_start[c], cell_nb_start[c + 1]):
                if csid[cell_nb[m] - c0] != sid:
                    vouched = False
                    break
        k0 = cell_rows[c, 0]
        n = cell_rows[c, 1] - k0
        pure = vouched
        if not vouched:
            pure = True
            for q in range(n):
                k = k0 + q
                ex, ey, ez = _direction(tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
                t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], ex, ey, ez, time, kstart, active, obj_geom, obj_int,
                                             obj_motion, tri_v, bvh_box, bvh_meta)
                bt[q] = t
                bo[q] = o
                btri[q] = tri
                bb1[q] = b1
                bb2[q] = b2
                if _surface_id(o, ez, bg_kind) != sid:
                    pure = False
        if pure:
            if oc < 0:
                L = background(dx, dy, dz, cell_s[c], bg_kind, bg_par, img_first, img_level, img_data)
            else:
                L = shade_hit(oc, tric, b1c, b2c, tc, dx, dy, dz, p[0], p[1], p[2], cell_s[c], 0.0, time, obj_kind,
                              obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp,
                              img_first, img_level, img_data, tri_v, tri_uv)[0]
            acc += n * L
            continue
        for q in range(n):
            k = k0 + q
            ex, ey, ez = _direction(tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
            if bo[q] < 0:
                acc += background(ex, ey, ez, s, bg_kind, bg_par, img_first, img_level, img_data)
            else:
                acc += shade_hit(bo[q], btri[q], bb1[q], bb2[q], bt[q], ex, ey, ez, p[0], p[1], p[2], s, 0.0, time,
                                 obj_kind, obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start,
                                 comp, img_first, img_level, img_data, tri_v, tri_uv)[0]
    return acc


@njit(inline="always", **KERNEL)
def _cull(p, a0, a1, a2, cos_cone, spheres, active):
    """active[o] = 1 for the objects a receptor's rays can meet, 0 for the rest: its rays lie within the cone of
    cosine cos_cone about its axis a; an unbounded object always, a bounded one when its bounding sphere (spheres:
    centre, radius) holds the eye or comes within that cone."""
    sin_cone = math.sqrt(max(0.0, 1.0 - cos_cone * cos_cone))
    for q in range(spheres.shape[0]):
        r = spheres[q, 3]
        vx = spheres[q, 0] - p[0]
        vy = spheres[q, 1] - p[1]
        vz = spheres[q, 2] - p[2]
        d2 = vx * vx + vy * vy + vz * vz
        if not r < INF or d2 <= r * r:
            active[q] = 1
            continue
        d = math.sqrt(d2)
        sa = r / d
        # within the cone widened by the sphere's angular radius asin(sa): cos(angle) >= cos(cone + asin(sa))
        active[q] = 1 if (vx * a0 + vy * a1 + vz * a2) / d >= cos_cone * math.sqrt(1.0 - sa * sa) - sin_cone * sa else 0


@njit(inline="always", **KERNEL)
def _plane_sines(p, time, a0, a1, a2, f0, f1, f2, g0, g1, g2, o, sigma, plane_x, plane_w, obj_geom, obj_mat,
                 obj_motion, mat_kind, mat_mean, mat_comp_start, comp):
    """A receptor's value on one plane (a plane, rectangle or disc o, taken to fill its acceptance) of uniform or
    sinusoidal texture, by the acceptance's integral reduced to one dimension; NaN when the plane's horizon comes
    within PLANE_HORIZON sigma of the axis (the ray tiers then).

    In gnomonic coordinates y about the axis a, with the tangent basis turned so that the plane's normal n has no
    component along the second axis, a ray d = a + y1 f + y2 g meets the plane at t = D / (n.a + beta y1), and a
    sinusoid's phase is C + t kappa.d: linear in y2 for each y1. The Gaussian integral over y2 is then exact (the
    acceptance's density in gnomonic coordinates to second order in sigma, ``1 + rho^4 / (3 sigma^2) - 4 rho^2 /
    3``, rho = |y|, a polynomial times the Gaussian), and the one over y1 a Gauss-Hermite rule of PLANE_NODES nodes
    (plane_x, plane_w: std sqrt(1 - PLANE_FOOTPRINT^2) sigma) each pre-filtered along y1 by a footprint of
    PLANE_FOOTPRINT sigma (the phase linearised there)."""
    m = obj_mat[o]
    mean = mat_mean[m]
    nx, ny, nz = obj_geom[o, 3], obj_geom[o, 4], obj_geom[o, 5]
    D = nx * (obj_geom[o, 0] - p[0]) + ny * (obj_geom[o, 1] - p[1]) + nz * (obj_geom[o, 2] - p[2])
    nf = nx * f0 + ny * f1 + nz * f2
    ng = nx * g0 + ny * g1 + nz * g2
    na = nx * a0 + ny * a1 + nz * a2
    be = math.sqrt(nf * nf + ng * ng)
    if be * PLANE_HORIZON * sigma >= abs(na):
        return math.nan  # the horizon (na + be y1 = 0) within PLANE_HORIZON sigma
    if mat_kind[m] == M_UNIFORM:
        return mean
    if be > 0.0:
        ca, sa = nf / be, ng / be
    else:
        ca, sa = 1.0, 0.0
    # the turned basis: f' along n's tangential part, g' across it (n.g' = 0)
    h0, h1, h2 = ca * f0 + sa * g0, ca * f1 + sa * g1, ca * f2 + sa * g2
    k0, k1, k2 = -sa * f0 + ca * g0, -sa * f1 + ca * g1, -sa * f2 + ca * g2
    s1 = sigma * math.sqrt(1.0 - PLANE_FOOTPRINT * PLANE_FOOTPRINT)
    sf2 = (PLANE_FOOTPRINT * sigma) ** 2
    sg2 = sigma * sigma
    rx, ry, rz = p[0] - obj_geom[o, 0], p[1] - obj_geom[o, 1], p[2] - obj_geom[o, 2]
    out = mean
    for c in range(mat_comp_start[m], mat_comp_start[m + 1]):
        ku = comp[c, 0]
        kv = comp[c, 1]
        # the wave vector in the world: ku e_u + kv e_v; the phase at the eye (the texture's own motion too)
        wx = ku * obj_geom[o, 6] + kv * obj_geom[o, 9]
        wy = ku * obj_geom[o, 7] + kv * obj_geom[o, 10]
        wz = ku * obj_geom[o, 8] + kv * obj_geom[o, 11]
        C = wx * rx + wy * ry + wz * rz + comp[c, 3] - (ku * obj_motion[o, 3] + kv * obj_motion[o, 4]) * time
        ka = wx * a0 + wy * a1 + wz * a2
        kf = wx * h0 + wy * h1 + wz * h2
        kg = wx * k0 + wy * k1 + wz * k2
        acc = 0.0
        for j in range(plane_x.shape[0]):
            y1 = plane_x[j] * s1
            den = na + be * y1
            q = D / den
            phase = C + q * (ka + y1 * kf)
            dA = D * (kf * na - ka * be) / (den * den)  # d phase / d y1
            b = q * kg  # d phase / d y2
            bs2 = b * b * sg2
            e = 0.5 * (bs2 + dA * dA * sf2)
            if e > 40.0:
                continue
            y2 = y1 * y1
            poly = ((1.0 + y2 * y2 / (3.0 * sg2) - 4.0 * y2 / 3.0) + (2.0 * y2 / (3.0 * sg2) - 4.0 / 3.0) * sg2
                    * (1.0 - bs2) + sg2 / 3.0 * (3.0 - 6.0 * bs2 + bs2 * bs2))
            acc += plane_w[j] * poly * math.exp(-e) * math.cos(phase)
        out += comp[c, 2] * acc
    return out


@njit(inline="always", **KERNEL)
def _small_cones(p, small, active, spheres, obj_kind, obj_geom, cones):
    """The cones, seen from the eye at p, that hold each active small object, into cones' first rows (returned:
    how many): a finite cylinder by the arc of its axis segment widened by its angular radius at its nearest
    point (kind 1: the ends' directions e1, e2, the arc's unit normal, the widening's cos and sin), any other
    by its bounding sphere (kind 0: the direction to its centre, the cone's cos and sin)."""
    ns = 0
    for q in range(small.shape[0]):
        o = small[q]
        if active[o] == 0:
            continue
        if obj_kind[o] == K_CYLINDER:
            bx = obj_geom[o, 0] - p[0]
            by = obj_geom[o, 1] - p[1]
            bz = obj_geom[o, 2] - p[2]
            h = obj_geom[o, 13]
            ex, ey, ez = bx + h * obj_geom[o, 3], by + h * obj_geom[o, 4], bz + h * obj_geom[o, 5]
            # the eye's nearest point on the axis segment
            tq = min(h, max(0.0, -(bx * obj_geom[o, 3] + by * obj_geom[o, 4] + bz * obj_geom[o, 5])))
            qx, qy, qz = bx + tq * obj_geom[o, 3], by + tq * obj_geom[o, 4], bz + tq * obj_geom[o, 5]
            dmin = math.sqrt(qx * qx + qy * qy + qz * qz)
            n1 = math.sqrt(bx * bx + by * by + bz * bz)
            n2 = math.sqrt(ex * ex + ey * ey + ez * ez)
            nx = by * ez - bz * ey
            ny = bz * ex - bx * ez
            nz = bx * ey - by * ex
            nn = math.sqrt(nx * nx + ny * ny + nz * nz)
            if dmin > obj_geom[o, 12] and nn > 1e-12 * n1 * n2:
                # the arc's ends e1, e2 (1-3, 4-6) and its normal (7-9)
                for q3 in range(3):
                    cones[ns, 4 + q3] = (ex, ey, ez)[q3] / n2
                    cones[ns, 7 + q3] = (nx, ny, nz)[q3] / nn
                _cone_row(cones, ns, 1.0, bx / n1, by / n1, bz / n1, obj_geom[o, 12] / dmin)
                ns += 1
                continue
        vx = spheres[o, 0] - p[0]
        vy = spheres[o, 1] - p[1]
        vz = spheres[o, 2] - p[2]
        dd = math.sqrt(vx * vx + vy * vy + vz * vz)
        _cone_row(cones, ns, 0.0, vx / dd, vy / dd, vz / dd, min(1.0, spheres[o, 3] / dd))
        ns += 1
    return ns


@njit(inline="always", **KERNEL)
def _cone_row(cones, row, kind, ux, uy, uz, s):
    """Row row of :func:`_small_cones`' table: the kind, a direction u (1-3) and the widening's cos and sin (10, 11)
    from its sine s."""
    cones[row, 0] = kind
    cones[row, 1] = ux
    cones[row, 2] = uy
    cones[row, 3] = uz
    cones[row, 10] = math.sqrt(1.0 - s * s)
    cones[row, 11] = s


@njit(inline="always", **KERNEL)
def _cone_clear(cx, cy, cz, ca, sa, cones, ns):
    """Whether the cone of axis c (unit) and half-angle of cos ca, sin sa misses every cone of cones[:ns]
    (:func:`_small_cones`): the angle from c to the other's axis (a direction, or an arc of a great circle) exceeds
    the sum of the half-angles."""
    for m in range(ns):
        cb = cones[m, 10]
        sb = cones[m, 11]
        cs = ca * cb - sa * sb  # cos and sin of the sum of the half-angles
        ss = sa * cb + ca * sb
        if ss < 0.0 or cs <= 0.0:
            return False  # the sum reaches past pi / 2: never clear (a conservative bound)
        if cones[m, 0] == 0.0:
            if cx * cones[m, 1] + cy * cones[m, 2] + cz * cones[m, 3] >= cs:
                return False
            continue
        # the arc from e1 to e2 on the great circle of normal n: c's nearest point on it is c's projection when
        # that lies between the ends (angle asin |c.n|), else the nearer end
        cn = cx * cones[m, 7] + cy * cones[m, 8] + cz * cones[m, 9]
        px, py, pz = cx - cn * cones[m, 7], cy - cn * cones[m, 8], cz - cn * cones[m, 9]
        # (e1 x p).n >= 0 and (p x e2).n >= 0: p between e1 and e2
        w1 = ((cones[m, 2] * pz - cones[m, 3] * py) * cones[m, 7] + (cones[m, 3] * px - cones[m, 1] * pz) * cones[m, 8]
              + (cones[m, 1] * py - cones[m, 2] * px) * cones[m, 9])
        w2 = ((py * cones[m, 6] - pz * cones[m, 5]) * cones[m, 7] + (pz * cones[m, 4] - px * cones[m, 6]) * cones[m, 8]
              + (px * cones[m, 5] - py * cones[m, 4]) * cones[m, 9])
        if w1 >= 0.0 and w2 >= 0.0 and px * px + py * py + pz * pz > 0.0:
            if abs(cn) <= ss:
                return False
            continue
        if cx * cones[m, 1] + cy * cones[m, 2] + cz * cones[m, 3] >= cs:
            return False
        if cx * cones[m, 4] + cy * cones[m, 5] + cz * cones[m, 6] >= cs:
            return False
    return True


@njit(**KERNEL)
def render_frame(p, R, time, axes, tan1, tan2, sigma, grid_tab, grid_w, probe_tab, chirp_tab, dense_tab, dense_rules,
                 cell_tab, cell_rows, cell_nb_start, cell_nb, cell_s, cell_cos, cell_sin, small, spheres, cos_cone,
                 amp_tol, tratio_max,
                 kstart, active, obj_kind, obj_geom, obj_int, obj_mat, obj_motion, mat_kind, mat_mean, mat_par,
                 mat_comp_start, comp, img_first, img_level, img_data, tri_v, tri_uv, bvh_box, bvh_meta, bg_kind,
                 bg_par, cell_ok, cones, plane_x, plane_w, out, tiers):
    """Receptor values (n,) into out for the eye at p (3,) mm with eye-to-world rotation R (3, 3) at time (ms);
    tiers (n,) int64 gets each receptor's tier (TIER_SURFACE, TIER_CHIRP, or TIER_DENSE + the dense rule's index).

    axes, tan1, tan2 (n, 3): receptor axes and tangent bases in the eye
    frame; sigma (rad); grid_tab (G, 3), grid_w (G,): the one-surface rule (exponential-map table, weights);
    probe_tab (P, 3): the probes; chirp_tab (C, 3): the chirp rule (equal weights); dense_tab, dense_rules,
    cell_tab, cell_rows, cell_nb_start, cell_nb, cell_s: the dense rules and their cells (:func:`dense_rule_tables`),
    cell_cos, cell_sin: the cosine and sine of each cell's half-angle (:func:`cell_half_angles`); cell_ok (cells of a
    rule,) and cones (objects, 12): the kernel's scratch for the cells clear of every small object;
    small, spheres: the small objects (indices) and every object's bounding sphere (bounding_spheres); cos_cone: the
    cosine of the rules' widest ray from a receptor's axis; active (objects,) int64: the kernel's scratch for the
    objects each receptor's rays may meet (``_cull``); amp_tol:
    the texture amplitude (luminance) below which a surface's texture, blurred by the whole acceptance, is too
    faint to need more than the one-surface rule; tratio_max: the largest ratio of the rays' distances on one
    surface the one-surface rule takes with a texture above amp_tol (else the chirp rule)."""
    n = axes.shape[0]
    G = grid_tab.shape[0]
    P = probe_tab.shape[0]
    s = FOOTPRINT * sigma
    # the texture seen by the whole acceptance, from a ray's footprint exponent: (sigma / s)^2; and by the finest
    # dense rule's footprint
    widen = 1.0 / (FOOTPRINT * FOOTPRINT)
    widen_fine = (DENSE_FOOTPRINT / FOOTPRINT) ** 2
    for i in range(n):
        a0 = R[0, 0] * axes[i, 0] + R[0, 1] * axes[i, 1] + R[0, 2] * axes[i, 2]
        a1 = R[1, 0] * axes[i, 0] + R[1, 1] * axes[i, 1] + R[1, 2] * axes[i, 2]
        a2 = R[2, 0] * axes[i, 0] + R[2, 1] * axes[i, 1] + R[2, 2] * axes[i, 2]
        f0 = R[0, 0] * tan1[i, 0] + R[0, 1] * tan1[i, 1] + R[0, 2] * tan1[i, 2]
        f1 = R[1, 0] * tan1[i, 0] + R[1, 1] * tan1[i, 1] + R[1, 2] * tan1[i, 2]
        f2 = R[2, 0] * tan1[i, 0] + R[2, 1] * tan1[i, 1] + R[2, 2] * tan1[i, 2]
        g0 = R[0, 0] * tan2[i, 0] + R[0, 1] * tan2[i, 1] + R[0, 2] * tan2[i, 2]
        g1 = R[1, 0] * tan2[i, 0] + R[1, 1] * tan2[i, 1] + R[1, 2] * tan2[i, 2]
        g2 = R[2, 0] * tan2[i, 0] + R[2, 1] * tan2[i, 1] + R[2, 2] * tan2[i, 2]
        _cull(p, a0, a1, a2, cos_cone, spheres, active)
        # the plane rule: the axis meets a plane of uniform or sinusoidal texture, and so do the grid and the
        # probes (their ids only), with no small object near
        ta, oa, tria, b1a, b2a = cast_all(p[0], p[1], p[2], a0, a1, a2, time, kstart, active, obj_geom, obj_int,
                                          obj_motion, tri_v, bvh_box, bvh_meta)
        o = oa
        if o >= 0 and obj_kind[o] <= K_DISC and (mat_kind[obj_mat[o]] == M_SINES or
                                                  mat_kind[obj_mat[o]] == M_UNIFORM):
            if _meets_only(o, 1, G + P, grid_tab, probe_tab, a0, a1, a2, f0, f1, f2, g0, g1, g2, p, time, sigma,
                           small, spheres, kstart, active, obj_kind, obj_geom, obj_int, obj_motion, tri_v, bvh_box,
                           bvh_meta, bg_kind):
                v = _plane_sines(p, time, a0, a1, a2, f0, f1, f2, g0, g1, g2, o, sigma, plane_x, plane_w, obj_geom,
                                 obj_mat, obj_motion, mat_kind, mat_mean, mat_comp_start, comp)
                if v == v:
                    out[i] = v
                    tiers[i] = TIER_PLANE
                    continue
        simple = True
        first = -2
        tmin = INF
        tmax = 0.0
        amp = 0.0
        acc = 0.0
        for k in range(G):
            dx, dy, dz = _direction(grid_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
            if k == 0:  # the axis (the grid's first ray, offset 0: dx, dy, dz is a exactly), cast above
                t, o, tri, b1, b2 = ta, oa, tria, b1a, b2a
            else:
                t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                             obj_motion, tri_v, bvh_box, bvh_meta)
            sid = _surface_id(o, dz, bg_kind)  # the sky's horizon is an edge: below it, another surface
            if k == 0:
                first = sid
            elif sid != first:
                simple = False
                break
            if o < 0:
                acc += grid_w[k] * background(dx, dy, dz, s, bg_kind, bg_par, img_first, img_level, img_data)
                continue
            L, A = shade_hit(o, tri, b1, b2, t, dx, dy, dz, p[0], p[1], p[2], s, widen, time, obj_kind,
                             obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp,
                             img_first, img_level, img_data, tri_v, tri_uv)
            acc += grid_w[k] * L
            if A > amp:
                amp = A
            if t < tmin:
                tmin = t
            if t > tmax:
                tmax = t
        chirp = simple and amp > amp_tol and tmax > tratio_max * tmin
        if simple:
            simple = _meets_only(first, G, G + P, grid_tab, probe_tab, a0, a1, a2, f0, f1, f2, g0, g1, g2, p, time,
                                 sigma, small, spheres, kstart, active, obj_kind, obj_geom, obj_int, obj_motion, tri_v,
                                 bvh_box, bvh_meta, bg_kind)
        if simple and not chirp:
            out[i] = acc
            tiers[i] = TIER_SURFACE
            continue
        if simple:
            # the chirp rule
            sr = CHIRP_FOOTPRINT * sigma
            acc = 0.0
            for k in range(chirp_tab.shape[0]):
                dx, dy, dz = _direction(chirp_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
                t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                             obj_motion, tri_v, bvh_box, bvh_meta)
                if o < 0:
                    acc += background(dx, dy, dz, sr, bg_kind, bg_par, img_first, img_level, img_data)
                else:
                    acc += shade_hit(o, tri, b1, b2, t, dx, dy, dz, p[0], p[1], p[2], sr, 0.0, time, obj_kind,
                                     obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp,
                                     img_first, img_level, img_data, tri_v, tri_uv)[0]
            out[i] = acc / chirp_tab.shape[0]
            tiers[i] = TIER_CHIRP
            continue
        # a dense rule: the jump an edge here can make is the spread of the grid's and probes' luminance, each
        # widened by its texture's amplitude at the finest dense footprint; the dense rule's edge error grows with
        # the jump and falls with its rays, so a faint edge takes a smaller rule (DENSE_RULES)
        lo = INF
        hi = -INF
        for k in range(G + P):
            dx, dy, dz = _grid_or_probe(grid_tab, probe_tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
            t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                         obj_motion, tri_v, bvh_box, bvh_meta)
            if o < 0:
                L = background(dx, dy, dz, s, bg_kind, bg_par, img_first, img_level, img_data)
                A = 0.0
            else:
                L, A = shade_hit(o, tri, b1, b2, t, dx, dy, dz, p[0], p[1], p[2], s, widen_fine, time, obj_kind,
                                 obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp,
                                 img_first, img_level, img_data, tri_v, tri_uv)
            lo = min(lo, L - A)
            hi = max(hi, L + A)
        j = 0
        while j + 1 < dense_rules.shape[0] and hi - lo <= dense_rules[j + 1, 3]:
            j += 1
        # neighbours vouch for a cell in the full rule only (its 64 cells; the coarser rules' cells are too wide
        # for it), and only for the cells whose cone (cell_cos, cell_sin: the cosine and sine of the angle from its
        # centre to its farthest ray) no small object's bounding cone meets (a stem may pass between the centres)
        trust = j == 0
        c0 = int(dense_rules[j, 4])
        nc = int(dense_rules[j, 5])
        if trust:
            ns = _small_cones(p, small, active, spheres, obj_kind, obj_geom, cones)
            for q in range(nc):
                cx, cy, cz = _direction(cell_tab, c0 + q, a0, a1, a2, f0, f1, f2, g0, g1, g2)
                cell_ok[q] = 1 if _cone_clear(cx, cy, cz, cell_cos[c0 + q], cell_sin[c0 + q], cones, ns) else 0
        out[i] = _dense_cells(p, time, a0, a1, a2, f0, f1, f2, g0, g1, g2, dense_tab, cell_tab, cell_rows,
                              cell_nb_start, cell_nb, c0, nc, trust, cell_ok,
                              dense_rules[j, 2], cell_s, kstart, active, obj_kind, obj_geom, obj_int, obj_mat,
                              obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp, img_first, img_level,
                              img_data, tri_v, tri_uv, bvh_box, bvh_meta, bg_kind, bg_par) / dense_rules[j, 1]
        tiers[i] = TIER_DENSE + j
    return out


@njit(**KERNEL)
def render_dense(p, R, time, axes, tan1, tan2, tab, w, s, kstart, active, obj_kind, obj_geom,
                 obj_int, obj_mat, obj_motion,
                 mat_kind, mat_mean, mat_par, mat_comp_start, comp, img_first, img_level, img_data, tri_v, tri_uv,
                 bvh_box, bvh_meta, bg_kind, bg_par, out):
    """Receptor values by one fixed rule for every receptor: rays tab (D, 3) (exponential-map table), weights w,
    footprint s (rad). The reference renderer's kernel."""
    for i in range(axes.shape[0]):
        a0 = R[0, 0] * axes[i, 0] + R[0, 1] * axes[i, 1] + R[0, 2] * axes[i, 2]
        a1 = R[1, 0] * axes[i, 0] + R[1, 1] * axes[i, 1] + R[1, 2] * axes[i, 2]
        a2 = R[2, 0] * axes[i, 0] + R[2, 1] * axes[i, 1] + R[2, 2] * axes[i, 2]
        f0 = R[0, 0] * tan1[i, 0] + R[0, 1] * tan1[i, 1] + R[0, 2] * tan1[i, 2]
        f1 = R[1, 0] * tan1[i, 0] + R[1, 1] * tan1[i, 1] + R[1, 2] * tan1[i, 2]
        f2 = R[2, 0] * tan1[i, 0] + R[2, 1] * tan1[i, 1] + R[2, 2] * tan1[i, 2]
        g0 = R[0, 0] * tan2[i, 0] + R[0, 1] * tan2[i, 1] + R[0, 2] * tan2[i, 2]
        g1 = R[1, 0] * tan2[i, 0] + R[1, 1] * tan2[i, 1] + R[1, 2] * tan2[i, 2]
        g2 = R[2, 0] * tan2[i, 0] + R[2, 1] * tan2[i, 1] + R[2, 2] * tan2[i, 2]
        acc = 0.0
        for k in range(tab.shape[0]):
            dx, dy, dz = _direction(tab, k, a0, a1, a2, f0, f1, f2, g0, g1, g2)
            t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                         obj_motion, tri_v, bvh_box, bvh_meta)
            if o < 0:
                acc += w[k] * background(dx, dy, dz, s, bg_kind, bg_par, img_first, img_level, img_data)
            else:
                acc += w[k] * shade_hit(o, tri, b1, b2, t, dx, dy, dz, p[0], p[1], p[2], s, 0.0, time,
                                        obj_kind,
                                       obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp,
                                       img_first, img_level, img_data, tri_v, tri_uv)[0]
        out[i] = acc
    return out


@njit(**KERNEL)
def trace_rays(p, dirs, s, time, kstart, active, obj_kind, obj_geom, obj_int, obj_mat,
               obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start, comp, img_first, img_level, img_data, tri_v,
               tri_uv, bvh_box, bvh_meta, bg_kind, bg_par, out):
    """The luminance along each ray dirs (m, 3) (unit, world) from p (3,) mm, footprint s (rad): out (m,)."""
    for k in range(dirs.shape[0]):
        dx, dy, dz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        t, o, tri, b1, b2 = cast_all(p[0], p[1], p[2], dx, dy, dz, time, kstart, active, obj_geom, obj_int,
                                     obj_motion, tri_v, bvh_box, bvh_meta)
        if o < 0:
            out[k] = background(dx, dy, dz, s, bg_kind, bg_par, img_first, img_level, img_data)
        else:
            out[k] = shade_hit(o, tri, b1, b2, t, dx, dy, dz, p[0], p[1], p[2], s, 0.0, time,
                               obj_kind, obj_geom, obj_mat, obj_motion, mat_kind, mat_mean, mat_par, mat_comp_start,
                               comp, img_first, img_level, img_data, tri_v, tri_uv)[0]
    return out


# ---------------------------------------------------------------------------------------------- the renderer
def probe_offsets() -> np.ndarray:
    """(N_PROBES, 2): the probes at PROBE_RADIUS sigma, every 45 deg from the grid's first axis."""
    th = np.arange(N_PROBES) * 2 * math.pi / N_PROBES
    return np.c_[np.cos(th), np.sin(th)] * PROBE_RADIUS


def dense_rule_tables(sigma: float, span: float):
    """The dense rules of DENSE_RULES for an acceptance of std sigma (rad) in a world of luminance range span, as
    :func:`render_frame` takes them: ``(tab, rules, cell_tab, cell_rows, cell_nb_start, cell_nb, cell_s)``. tab
    (D, 3): every rule's rays
    (exponential-map table), one rule after another, each sorted by cell; rules (J, 6): per rule its first row,
    rays, footprint (rad), the largest jump (luminance) it takes, its first cell and its cells; the cells (a rule's
    rays grouped by the nearest point of a sunflower of rays / RAYS_PER_CELL points): cell_tab (C, 3) their centres
    (their rays' centroids), cell_rows (C, 2) their rows of tab, cell_nb[cell_nb_start[c]:cell_nb_start[c + 1]]
    the neighbours of cell c (Delaunay, among its rule's centres), cell_s (C,) their footprints (rad: their rays'
    spread, isotropic, with the rays' own footprint)."""
    from scipy.spatial import Delaunay

    tabs, rules, ctab, crows, cs, nbs = [], [], [], [], [], []
    row = 0
    for n_rays, foot, jump in DENSE_RULES:
        xy = sunflower(n_rays, math.sqrt(1.0 - foot ** 2))[0]
        n_cells = n_rays // RAYS_PER_CELL
        cell = np.argmin(((xy[:, None, :] - sunflower(n_cells, 1.0)[0][None, :, :]) ** 2).sum(-1), axis=1)
        counts = np.bincount(cell, minlength=n_cells)
        if counts.min() == 0 or counts.max() > MAX_CELL:
            raise ValueError(f"dense cells of {counts.min()}-{counts.max()} rays: outside 1..MAX_CELL = {MAX_CELL}")
        xy = xy[np.argsort(cell, kind="stable")]
        rules.append((row, n_rays, foot * sigma, jump * span, len(ctab), n_cells))
        edges = np.r_[0, np.cumsum(counts)]
        first = len(ctab)
        cen = []
        for a, b in zip(edges[:-1], edges[1:]):
            c = xy[a:b].mean(0)
            cen.append(c)
            ctab.append(c)
            crows.append((row + a, row + b))
            cs.append(math.sqrt(((xy[a:b] - c) ** 2).sum(1).mean() / 2 + foot ** 2) * sigma)
        # each cell's neighbours: the cells its centre shares a Delaunay edge with
        ptr, idx = Delaunay(np.array(cen)).vertex_neighbor_vertices
        nbs += [first + idx[ptr[q]:ptr[q + 1]] for q in range(n_cells)]
        tabs.append(offset_table(xy, sigma))
        row += n_rays
    nb_start = np.r_[0, np.cumsum([len(x) for x in nbs])].astype(np.int64)
    return (np.ascontiguousarray(np.concatenate(tabs)), np.array(rules, dtype=float),
            offset_table(np.array(ctab), sigma), np.array(crows, dtype=np.int64), nb_start,
            np.concatenate(nbs).astype(np.int64), np.array(cs))


def cell_half_angles(tab, cell_tab, cell_rows) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) (C,) of each dense cell's half-angle: the angle from its centre to its farthest ray (exact, from
    the exponential-map tables: the dot product of two rows is the cosine of their angle), widened by 1e-9 rad."""
    ang = np.empty(len(cell_tab))
    for c, (a, b) in enumerate(cell_rows):
        dots = np.clip(tab[a:b] @ cell_tab[c], -1.0, 1.0)
        ang[c] = float(np.arccos(dots).max()) + 1e-9
    return np.cos(ang), np.sin(ang)


class WorldRenderer:
    """The receptor renderer of one eye in one compiled world (guf.vision.world.layout.WorldArrays, or a world
    with ``compile()``).

    ``render(p_W_mm, R_WE, time_ms=0.0)`` returns the receptor values (n,) for the eye at p_W_mm (3,) mm with
    eye-to-world rotation R_WE (3, 3), at time_ms (moving objects); ``tiers`` after a frame holds each receptor's
    tier (TIER_SURFACE, TIER_CHIRP, TIER_DENSE). ``reference(p, R, n_rays)`` is the converged reference (every
    receptor by a
    dense sunflower of n_rays rays).
    """

    def __init__(self, eye, world):
        from guf.vision.render.special import tangent_basis

        self.eye = eye
        self.world = world
        A = world.compile() if hasattr(world, "compile") else world
        self.arrays = A
        d = np.ascontiguousarray(eye.directions_E, dtype=float)
        t1, t2 = tangent_basis(d)
        self.axes, self.tan1, self.tan2 = d, np.ascontiguousarray(t1), np.ascontiguousarray(t2)
        self.sigma = float(eye.sigma_rad)
        gxy, gw = gauss_hermite_product(GH_NODES, GH_SIGMA1)
        # the axis ray first: the receptor's surface is the one its axis meets
        first = np.argsort(np.hypot(gxy[:, 0], gxy[:, 1]), kind="stable")
        self.grid_tab, self.grid_w = offset_table(gxy[first], self.sigma), np.ascontiguousarray(gw[first])
        # (the kernel reuses its axis cast for the grid's first ray)
        assert np.array_equal(self.grid_tab[0], (1.0, 0.0, 0.0)), "the one-surface rule's first ray is the axis"
        self.probe_tab = offset_table(probe_offsets(), self.sigma)
        lo, hi = A.luminance_range
        self.amp_tol = AMP_TOL * (hi - lo)
        # the chirp and dense rules: Gaussian sunflowers of equal weights
        (self.dense_tab, self.dense_rules, self.cell_tab, self.cell_rows, self.cell_nb_start, self.cell_nb,
         self.cell_s) = dense_rule_tables(self.sigma, hi - lo)
        self.chirp_tab = offset_table(sunflower(N_CHIRP, math.sqrt(1.0 - CHIRP_FOOTPRINT ** 2))[0], self.sigma)
        self.cell_cos, self.cell_sin = cell_half_angles(self.dense_tab, self.cell_tab, self.cell_rows)
        self.cell_ok = np.zeros(MAX_CELLS, np.int64)
        px, pw = np.polynomial.hermite_e.hermegauss(PLANE_NODES)
        self.plane_x, self.plane_w = np.ascontiguousarray(px), np.ascontiguousarray(pw / pw.sum())
        # the objects sorted by kind (the kernels loop over each kind's rows)
        order = np.argsort(A.obj_kind, kind="stable")
        self.order = order
        self.kstart = np.searchsorted(A.obj_kind[order], np.arange(K_MESH + 2)).astype(np.int64)
        self.obj_kind = np.ascontiguousarray(A.obj_kind[order])
        self.geom0 = np.ascontiguousarray(A.obj_geom[order])
        self.obj_int = np.ascontiguousarray(A.obj_int[order])
        self.obj_mat = np.ascontiguousarray(A.obj_mat[order])
        self.obj_motion = np.ascontiguousarray(A.obj_motion[order])
        self.moving = bool(np.any(self.obj_motion[:, 0:3] != 0.0))
        self.spheres0 = bounding_spheres(self.obj_kind, self.geom0, self.obj_int, A.tri_v)
        self.finite = np.isfinite(self.spheres0[:, 3])
        self.tiers = np.zeros(eye.n_receptors, np.int64)
        # the objects a receptor's rays can meet (render's kernel culls the rest per receptor; the reference and the
        # rays of luminance() take every object)
        self.active = np.ones(len(self.obj_kind), np.int64)
        self.cones = np.zeros((len(self.obj_kind), 12))
        self.all_active = np.ones(len(self.obj_kind), np.int64)
        tabs = (self.grid_tab, self.probe_tab, self.chirp_tab, self.dense_tab, self.cell_tab)
        self.cos_cone = math.cos(min(math.pi, max(float(np.arccos(np.clip(t[:, 0], -1.0, 1.0)).max()) for t in tabs)
                                     + 1e-6))
        self._rest = (A.mat_kind, A.mat_mean, A.mat_par, A.mat_comp_start, A.comp, A.img_first, A.img_level,
                      A.img_data, A.tri_v, A.tri_uv, A.bvh_box, A.bvh_meta, A.bg_kind, A.bg_par)

    def _at(self, time_ms: float):
        """(geometry, bounding spheres) at time_ms: analytic objects moved by their velocity (meshes stay, the
        kernels move the ray instead)."""
        if not self.moving or time_ms == 0.0:
            return self.geom0, self.spheres0
        shift = self.obj_motion[:, 0:3] * time_ms
        g = self.geom0.copy()
        mesh = self.obj_kind == K_MESH
        g[~mesh, 0:3] += shift[~mesh]
        sp = self.spheres0.copy()
        sp[:, 0:3] += shift
        return g, sp

    def kernel_args(self, time_ms: float = 0.0) -> tuple:
        """The world's arrays in the kernels' order, at time_ms."""
        g, _ = self._at(time_ms)
        return ((self.kstart, self.all_active, self.obj_kind, g, self.obj_int, self.obj_mat, self.obj_motion)
                + self._rest)

    def render(self, p_W_mm, R_WE, time_ms: float = 0.0, out: np.ndarray | None = None) -> np.ndarray:
        """Receptor values (n,) into out (default a new array)."""
        p = np.ascontiguousarray(p_W_mm, dtype=float)
        R = np.ascontiguousarray(R_WE, dtype=float)
        out = np.empty(self.eye.n_receptors) if out is None else out
        g, sp = self._at(float(time_ms))
        small = np.flatnonzero(self.finite & (np.linalg.norm(sp[:, :3] - p, axis=1) > sp[:, 3])).astype(np.int64)
        return render_frame(p, R, float(time_ms), self.axes, self.tan1, self.tan2, self.sigma, self.grid_tab,
                            self.grid_w, self.probe_tab, self.chirp_tab, self.dense_tab, self.dense_rules,
                            self.cell_tab, self.cell_rows, self.cell_nb_start, self.cell_nb, self.cell_s,
                            self.cell_cos, self.cell_sin, small, sp, self.cos_cone, self.amp_tol, TRATIO_MAX,
                            self.kstart, self.active, self.obj_kind, g, self.obj_int, self.obj_mat, self.obj_motion,
                            *self._rest, self.cell_ok, self.cones, self.plane_x, self.plane_w, out, self.tiers)

    def luminance(self, p_W_mm, dirs_W, s_rad: float = 0.0, time_ms: float = 0.0) -> np.ndarray:
        """The world's luminance along rays dirs_W (m, 3) (unit, world) from p_W_mm, each pre-filtered by an angular
        footprint of s_rad (a camera image's pixel: guf eye render)."""
        d = np.ascontiguousarray(np.asarray(dirs_W, float).reshape(-1, 3))
        out = np.empty(d.shape[0])
        return trace_rays(np.ascontiguousarray(p_W_mm, dtype=float), d, float(s_rad), float(time_ms),
                          *self.kernel_args(float(time_ms)), out)

    def reference(self, p_W_mm, R_WE, n_rays: int = 4096, time_ms: float = 0.0) -> np.ndarray:
        """The reference: every receptor by a Gaussian sunflower of n_rays rays, each pre-filtered by a footprint
        of 2 / sqrt(n_rays) sigma (the rays' spacing), the sunflower narrowed to keep the total sigma."""
        f = 2.0 / math.sqrt(n_rays)
        xy, w = sunflower(n_rays, math.sqrt(1.0 - f * f))
        tab = offset_table(xy, self.sigma)
        out = np.empty(self.eye.n_receptors)
        return render_dense(np.ascontiguousarray(p_W_mm, dtype=float),
                            np.ascontiguousarray(R_WE, dtype=float),
                            float(time_ms), self.axes, self.tan1, self.tan2, tab, np.ascontiguousarray(w),
                            f * self.sigma, *self.kernel_args(float(time_ms)), out)
