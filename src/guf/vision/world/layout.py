"""The compiled form of a world: flat numpy arrays the ray-casting renderer (guf.vision.world.render) reads.

A world (guf.vision.world.spec) compiles to one :class:`WorldArrays`. World frame, lengths in mm, time in ms,
angles in rad, luminance relative (0..1 typically). Every surface is two-sided: a ray meets a surface from
either side, so a room is made of the same primitives as an object in it.

Objects (N of them) -- ``obj_kind`` (N,) int64, ``obj_geom`` (N, 16) float64, ``obj_int`` (N, 4) int64,
``obj_mat`` (N,) int64 (material row), ``obj_motion`` (N, 8) float64. Every kind has a frame in obj_geom:
origin o = geom[0:3], unit normal/axis n = geom[3:6], unit surface axes e_u = geom[6:9], e_v = geom[9:12]
(e_u, e_v, n orthonormal, of either handedness), and sizes in geom[12:16]:

=============  ==============================================================================================
kind           surface, texture coordinates (u, v) in mm
=============  ==============================================================================================
K_PLANE 0      the infinite plane through o with normal n; u = (p - o).e_u, v = (p - o).e_v
K_RECT 1       the part of that plane with |u| <= geom[12], |v| <= geom[13] (half extents; o the centre)
K_DISC 2       the part with u^2 + v^2 <= geom[12]^2 (radius)
K_CYLINDER 3   the tube |(p - o) - ((p - o).n) n| = geom[12] (radius), 0 <= (p - o).n <= geom[13] (height;
               inf for an unbounded one); u = radius * azimuth (azimuth from e_u towards e_v, in [-pi, pi)),
               v = (p - o).n.  Caps are separate K_DISC objects.
K_SPHERE 4     |p - o| = geom[12]; u = radius * azimuth about n (from e_u towards e_v),
               v = radius * elevation (from the e_u-e_v plane towards n)
K_MESH 5       triangles tri_start = obj_int[i, 0], tri_count = obj_int[i, 1] of ``tri_v`` / ``tri_uv``, their
               BVH's nodes node_start = obj_int[i, 2], node_count = obj_int[i, 3] of ``bvh_box`` / ``bvh_meta``
               (guf.vision.world.bvh); (u, v) interpolated from the triangle's vertex uv (mm); the frame
               in obj_geom is the identity at the origin (mesh vertices are stored in the world frame)
=============  ==============================================================================================

Motion (``obj_motion[i]``): [0:3] the object's velocity (mm/ms; the surface at time t is the one at t = 0
displaced by velocity * t), [3:5] the texture's velocity on the surface (du/dt, dv/dt, mm/ms: a drum turning at
omega rad/ms has du/dt = radius * omega), [5:8] unused (0).

Materials (M) -- ``mat_kind`` (M,) int64, ``mat_mean`` (M,) float64 (the mean luminance: what the texture
fades to far away), ``mat_par`` (M, 8) float64, ``mat_comp_start`` (M + 1,) int64 rows of ``comp``
(C, 4) = (k_u rad/mm, k_v rad/mm, amplitude, phase rad) per material:

=============  ==============================================================================================
M_UNIFORM 0    L = mean
M_SINES 1      L = mean + sum_c amp_c cos(k_c.(u, v) + phase_c)  (gratings, sinusoidal stripes, noise of today)
M_CHECKER 2    L = mean (1 + contrast sq(u / size_u + phase_u) sq(v / size_v + phase_v)), sq the +-1 square
               wave of period 1 (sq(x) = +1 for frac(x) < 1/2); par = [size_u, size_v, contrast, phase_u, phase_v]
               (size = the period, two squares, in mm; phases in periods)
M_SQUARE 3     L = mean (1 + contrast sq(x)), x = (u cos a + v sin a) / period + phase; par = [period mm, a rad,
               contrast, phase (periods)]
M_IMAGE 4      L = offset + gain * I(u / size_u + phase_u, v / size_v + phase_v) (I the image, periodic, (0, 0) at
               the image's first pixel's corner, image x along u, image y along v; one period = one image);
               par = [image id, size_u mm, size_v mm, gain, offset, phase_u, phase_v]; mean = offset + gain * mean(I)
=============  ==============================================================================================

Images (an image texture, a 1/f noise texture or a panorama; guf.vision.world.textures) -- ``img_first``
(I + 1,) int64: image j's levels are rows img_first[j] .. img_first[j + 1] - 1 of ``img_level`` (L, 4) int64 =
(offset into img_data, height, width, 0); ``img_data`` float32 flat (row-major levels, level 0 the image itself,
level k blurred and decimated by 2^k).

Triangles (T) -- ``tri_v`` (T, 9) float64 (three vertices, world mm), ``tri_uv`` (T, 6) float64 (their
texture coordinates, mm). BVH -- ``bvh_box`` (B, 6) float64 (lo xyz, hi xyz), ``bvh_meta`` (B, 4) int64
(see guf.vision.world.bvh).

Background (what a ray that meets nothing sees) -- ``bg_kind`` int: BG_UNIFORM 0 (L = bg_par[0]), BG_SKY 1
(a sky gradient by elevation el of the direction: el >= 0: L = bg_par[0] + (bg_par[1] - bg_par[0]) *
sin(el) ** bg_par[3]; el < 0: L = bg_par[2]), BG_PANORAMA 2 (an equirectangular image: image id bg_par[0],
azimuth offset bg_par[1] rad; image x = azimuth from +x towards +y over [-pi, pi), image y = elevation from
+pi/2 (row 0) down to -pi/2; L = bg_par[3] + bg_par[2] * I).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

K_PLANE, K_RECT, K_DISC, K_CYLINDER, K_SPHERE, K_MESH = 0, 1, 2, 3, 4, 5
KIND_NAMES = ("plane", "rect", "disc", "cylinder", "sphere", "mesh")
M_UNIFORM, M_SINES, M_CHECKER, M_SQUARE, M_IMAGE = 0, 1, 2, 3, 4
BG_UNIFORM, BG_SKY, BG_PANORAMA = 0, 1, 2
GEOM_WIDTH, INT_WIDTH, MOTION_WIDTH, MAT_WIDTH, BG_WIDTH = 16, 4, 8, 8, 8


@dataclass(frozen=True, eq=False)
class WorldArrays:
    """A compiled world (see the module docstring for every field's layout)."""

    obj_kind: np.ndarray
    obj_geom: np.ndarray
    obj_int: np.ndarray
    obj_mat: np.ndarray
    obj_motion: np.ndarray
    mat_kind: np.ndarray
    mat_mean: np.ndarray
    mat_par: np.ndarray
    mat_comp_start: np.ndarray
    comp: np.ndarray
    img_first: np.ndarray
    img_level: np.ndarray
    img_data: np.ndarray
    tri_v: np.ndarray
    tri_uv: np.ndarray
    bvh_box: np.ndarray
    bvh_meta: np.ndarray
    bg_kind: int
    bg_par: np.ndarray
    #: the luminance range (lo, hi) the world's surfaces and background can show: errors are stated as a
    #: fraction of hi - lo
    luminance_range: tuple = (0.0, 1.0)

    def __post_init__(self):
        dtypes = dict(obj_kind=np.int64, obj_int=np.int64, obj_mat=np.int64, mat_kind=np.int64,
                      mat_comp_start=np.int64, img_first=np.int64, img_level=np.int64, bvh_meta=np.int64,
                      img_data=np.float32)
        for f in fields(self):
            if f.name in ("bg_kind", "luminance_range"):
                continue
            a = np.ascontiguousarray(getattr(self, f.name), dtype=dtypes.get(f.name, np.float64))
            object.__setattr__(self, f.name, a)
        object.__setattr__(self, "bg_kind", int(self.bg_kind))
        n = self.obj_kind.shape[0]
        assert self.obj_geom.shape == (n, GEOM_WIDTH) and self.obj_int.shape == (n, INT_WIDTH)
        assert self.obj_mat.shape == (n,) and self.obj_motion.shape == (n, MOTION_WIDTH)
        m = self.mat_kind.shape[0]
        assert self.mat_par.shape == (m, MAT_WIDTH) and self.mat_comp_start.shape == (m + 1,)
        assert self.comp.ndim == 2 and self.comp.shape[1] == 4 and self.bg_par.shape == (BG_WIDTH,)
        assert self.tri_v.ndim == 2 and self.tri_v.shape[1] == 9 and self.tri_uv.shape == (self.tri_v.shape[0], 6)
        assert self.bvh_box.ndim == 2 and self.bvh_box.shape[1] == 6
        assert self.bvh_meta.shape == (self.bvh_box.shape[0], 4)
        assert self.img_level.ndim == 2 and self.img_level.shape[1] == 4

    def kernel_args(self) -> tuple:
        """The arrays in the order the compiled kernels take them."""
        return (self.obj_kind, self.obj_geom, self.obj_int, self.obj_mat, self.obj_motion, self.mat_kind,
                self.mat_mean, self.mat_par, self.mat_comp_start, self.comp, self.img_first, self.img_level,
                self.img_data, self.tri_v, self.tri_uv, self.bvh_box, self.bvh_meta, self.bg_kind, self.bg_par)


def empty_images() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(img_first, img_level, img_data) of a world without images."""
    return np.zeros(1, np.int64), np.zeros((0, 4), np.int64), np.zeros(0, np.float32)


def empty_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tri_v, tri_uv, bvh_box, bvh_meta) of a world without triangles."""
    return np.zeros((0, 9)), np.zeros((0, 6)), np.zeros((0, 6)), np.zeros((0, 4), np.int64)
