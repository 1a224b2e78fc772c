"""Receptor rendering: the Gaussian-weighted integral of scene luminance over each receptor's acceptance.

Method
------
A receptor with acceptance standard deviation sigma (rad, per tangent axis;
FWHM drho = sqrt(8 ln2) sigma) reads

    I = integral G_sigma(u; d) L(u) du  (over directions u, G normalised).

The Gaussian is split in two, G_sigma = G_sigma1 * G_sigma2 with
sigma1^2 + sigma2^2 = sigma^2 (exact for Gaussians in the tangent plane):

* G_sigma1 is integrated by a fixed quadrature rule (rings at Gauss-Laguerre
  radii in r^2/(2 sigma1^2), equal weights round each ring), the same
  template for every receptor, rotated onto its axis once (precomputed).
* G_sigma2 is applied analytically to the texture seen along each sample ray
  (a pre-filter): the ray is intersected with the scene's planes/cylinder
  (distance t along the ray, surface normal n), the angular wave vector of a
  surface sinusoid k (rad/mm, in the tangent plane) is
  kappa = t (k - (k.d)/(n.d) n) (rad^-1, perpendicular to d), and the
  Gaussian blur of the sinusoid is the factor exp(-sigma2^2 |kappa|^2 / 2) at
  first order. The second-order (quadratic-phase) term of the ray-to-surface
  map, phase(delta) = phase0 + kappa.delta - (n.delta)(kappa.delta)/(n.d),
  is included exactly: for a Gaussian of variance s^2 in the tangent plane and
  phase Hessian H the blur is det(I - i s^2 H)^(-1/2) exp(-s^2 kappa^T (I - i
  s^2 H)^-1 kappa / 2).

The footprint grows with distance and obliquity, so distant texture fades to
the surface's mean luminance (grey) without aliasing, as in the paper's Fig. 4.

Components whose luminance depends on one angle only are better integrated along their
stripes (guf.vision.render.stripe): the renderer (guf.vision.render.renderer.SplitRule) gives
a cylinder's vertical stripes to that rule by default, and every plane component as well with
``method="stripe"`` (more accurate on one surface and at edges, slower; docs/vision.md);
everything else (means, the other components) to the ring rule here. The two parts are summed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.polynomial.laguerre import laggauss

from guf.errors import GufError
from guf.vision.eye import Eye
from guf.vision.render.special import blur_terms_reference, quadratic_blur_terms, tangent_basis
from guf.vision.scene import KIND_PLANE, SceneArrays

#: default quadrature: rings of (n per ring) points at Gauss-Laguerre radii, and the pre-filter share
DEFAULT_RINGS = (6,)
DEFAULT_PREFILTER_FRACTION = 0.8


# --------------------------------------------------------------------------
# quadrature template
# --------------------------------------------------------------------------
def ring_rule(rings=DEFAULT_RINGS) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature of the unit 2-D Gaussian N(0, I): points (K, 2) and weights (K,) summing to 1.

    rings: points per ring; ring j sits at radius sqrt(2 s_j), s_j the Gauss-Laguerre nodes.
    """
    rings = tuple(int(n) for n in rings)
    if not rings or min(rings) < 1:
        raise GufError(f"quadrature rings must be positive point counts, got {rings!r}")
    s, w = laggauss(len(rings))
    P, W = [], []
    for j, (sj, wj, n) in enumerate(zip(s, w, rings)):
        r = math.sqrt(2.0 * sj)
        a = 2.0 * math.pi * (np.arange(n) + 0.5 * (j % 2)) / n
        P.append(np.c_[r * np.cos(a), r * np.sin(a)])
        W.append(np.full(n, wj / n))
    return np.vstack(P), np.concatenate(W)


def offset_directions(d: np.ndarray, offsets_rad: np.ndarray) -> np.ndarray:
    """Directions (n, K, 3) at angular offsets (K, 2) (azimuthal-equidistant tangent coordinates) from d (n, 3)."""
    e1, e2 = tangent_basis(d)
    r = np.hypot(offsets_rad[:, 0], offsets_rad[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(r > 0, offsets_rad[:, 0] / np.where(r > 0, r, 1), 0.0)
        s = np.where(r > 0, offsets_rad[:, 1] / np.where(r > 0, r, 1), 0.0)
    cr, sr = np.cos(r), np.sin(r)
    out = (cr[None, :, None] * d[:, None, :]
           + sr[None, :, None] * (c[None, :, None] * e1[:, None, :] + s[None, :, None] * e2[:, None, :]))
    return out / np.linalg.norm(out, axis=2, keepdims=True)


@dataclass(frozen=True, eq=False)
class RingRule:
    """The ring rule of an eye: its precomputed quadrature (parameters, no state; the scene is an argument
    of :meth:`render`).

    dirs_E (n, K, 3): sample directions in the eye frame; weights (K,); sigma_rad: the acceptance,
    sigma2_rad: the pre-filter width (rad).
    """

    dirs_E: np.ndarray
    weights: np.ndarray
    sigma_rad: float
    sigma2_rad: float

    @classmethod
    def of(cls, eye: Eye, rings=DEFAULT_RINGS, prefilter_fraction: float = DEFAULT_PREFILTER_FRACTION) -> "RingRule":
        """prefilter_fraction f = sigma2 / sigma in [0, 1): the share of the blur done analytically."""
        if not (0.0 <= prefilter_fraction < 1.0):
            raise GufError(f"prefilter_fraction must lie in [0, 1), got {prefilter_fraction}")
        sigma = eye.sigma_rad
        s2 = prefilter_fraction * sigma
        s1 = math.sqrt(sigma**2 - s2**2)
        P, W = ring_rule(rings)
        D = offset_directions(eye.directions_E, P * s1)
        return cls(np.ascontiguousarray(D), np.ascontiguousarray(W), sigma, s2)

    @staticmethod
    def covers(scene: SceneArrays, pose=None) -> bool:
        """True: the rule renders every scene (planes and vertical cylinders) from every pose (p_W (3,) mm,
        R_WE (3, 3)), the fast approximate fallback (0.1-3 % of the contrast on one surface, more at edges
        and horizons; docs/vision.md)."""
        return True

    def kernel_args(self, scene: SceneArrays) -> tuple:
        """((dirs_E, weights, sigma2^2), (scene arrays)): the arguments of :func:`render_kernel` before R_WE
        and after p_W."""
        a = scene
        return (self.dirs_E, self.weights, self.sigma2_rad**2), (a.kind, a.geom, a.mean, a.comp_start, a.comp,
                                                                  a.background)

    def render(self, scene: SceneArrays, p_W_mm, R_WE, out: np.ndarray) -> np.ndarray:
        """Receptor values (n,) into out by the compiled kernel: the eye at p_W_mm (3,) mm (world, contiguous
        float) with eye-to-world rotation R_WE (3, 3)."""
        (D, W, s2), sc = self.kernel_args(scene)
        return render_kernel(D, W, s2, R_WE, p_W_mm, *sc, out)

    def render_reference(self, scene: SceneArrays, p_W_mm, R_WE) -> np.ndarray:
        """Receptor values (n,): the numpy twin of :meth:`render`."""
        return render_reference(self, scene, p_W_mm, R_WE)


# --------------------------------------------------------------------------
# numpy reference: ray casting and pre-filtered luminance
# --------------------------------------------------------------------------
def cast_rays_reference(sc: SceneArrays, p_W: np.ndarray, d_W: np.ndarray):
    """First surface along each ray: (surface index (m,) int, -1 for none; distance t (m,) mm, inf for none).

    p_W (3,) mm, d_W (m, 3) unit directions, world frame.
    """
    m = d_W.shape[0]
    best_t = np.full(m, np.inf)
    best_i = np.full(m, -1, np.int64)
    for i in range(sc.kind.size):
        g = sc.geom[i]
        if sc.kind[i] == KIND_PLANE:
            n = g[0:3]
            gap = n @ p_W - g[3]
            nd = d_W @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(nd < 0, -gap / np.where(nd < 0, nd, -1.0), np.inf)
        else:
            ox, oy = p_W[0] - g[0], p_W[1] - g[1]
            a = d_W[:, 0] ** 2 + d_W[:, 1] ** 2
            b = ox * d_W[:, 0] + oy * d_W[:, 1]
            c = ox * ox + oy * oy - g[2] ** 2
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(a > 0, (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.where(a > 0, a, 1.0), np.inf)
        upd = t < best_t
        best_t = np.where(upd, t, best_t)
        best_i = np.where(upd, i, best_i)
    return best_i, best_t


def _surface_frame(sc: SceneArrays, i: int, q: np.ndarray):
    """Normal (m, 3) into the free space, u/v axes (m, 3) and coordinates u, v (m,) at points q (m, 3) of surface i."""
    g = sc.geom[i]
    m = q.shape[0]
    if sc.kind[i] == KIND_PLANE:
        n = np.broadcast_to(g[0:3], (m, 3))
        eu = np.broadcast_to(g[4:7], (m, 3))
        ev = np.broadcast_to(g[7:10], (m, 3))
        u = q[:, 0] * g[4] + q[:, 1] * g[5] + q[:, 2] * g[6]
        v = q[:, 0] * g[7] + q[:, 1] * g[8] + q[:, 2] * g[9]
        return n, eu, ev, u, v
    rx, ry = q[:, 0] - g[0], q[:, 1] - g[1]
    rr = np.hypot(rx, ry)
    cx, sy = rx / rr, ry / rr
    n = np.c_[-cx, -sy, np.zeros(m)]
    eu = np.c_[-sy, cx, np.zeros(m)]
    ev = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (m, 3))
    return n, eu, ev, g[2] * np.arctan2(ry, rx), q[:, 2]


def luminance_reference(sc: SceneArrays, p_W: np.ndarray, d_W: np.ndarray, sigma2_rad: float = 0.0) -> np.ndarray:
    """Luminance seen along rays d_W (m, 3) from p_W (3,), pre-filtered by an isotropic Gaussian sigma2_rad.

    sigma2_rad = 0 is plain point sampling.
    """
    idx, t = cast_rays_reference(sc, p_W, d_W)
    out = np.full(d_W.shape[0], sc.background)
    s2 = sigma2_rad * sigma2_rad
    for i in range(sc.kind.size):
        sel = np.nonzero(idx == i)[0]
        if sel.size == 0:
            continue
        d = d_W[sel]
        ti = t[sel]
        q = p_W + ti[:, None] * d
        n, eu, ev, u, v = _surface_frame(sc, i, q)
        nd = np.einsum("ij,ij->i", n, d)
        L = np.full(sel.size, sc.mean[i])
        for j in range(sc.comp_start[i], sc.comp_start[i + 1]):
            ku, kv, a, ph = sc.comp[j]
            phase = ku * u + kv * v + ph
            if s2 == 0.0:
                L += a * np.cos(phase)
                continue
            k3 = ku * eu + kv * ev
            kd = np.einsum("ij,ij->i", k3, d)
            kap = ti[:, None] * (k3 - (kd / nd)[:, None] * n)  # angular wave vector, perpendicular to d
            npp = n - nd[:, None] * d  # normal projected on the tangent plane of d
            L += a * _blur_factor_reference(kap, npp, nd, s2, phase)
        out[sel] = L
    return out


def _blur_factor_reference(kap, npp, nd, s2, phase):
    """Re[ det(M)^-1/2 exp(-s2 kap^T M^-1 kap / 2) exp(i phase) ], M = I - i s2 H, H = -(b kap^T + kap b^T),
    b = npp / nd (npp the surface normal projected perpendicular to the ray, nd = n.d).

    With aa = kap.kap, ab = kap.b, bb = b.b (M = I outside span{kap, b}):
    det M = A + iB, A = 1 + s2^2 (aa bb - ab^2) >= 1, B = 2 s2 ab, and kap^T M^-1 kap = aa / det M.
    """
    b = npp / nd[:, None]
    A, B, m2, g = blur_terms_reference(np.einsum("ij,ij->i", kap, kap), np.einsum("ij,ij->i", kap, b),
                                       np.einsum("ij,ij->i", b, b), s2)
    return np.exp(-g * A) / np.sqrt(np.sqrt(m2)) * np.cos(phase + g * B - 0.5 * np.arctan(B / A))


def render_reference(rule: RingRule, sc: SceneArrays, p_W_mm, R_WE) -> np.ndarray:
    """Receptor values (n,): plain numpy version of :func:`render_kernel` (the reference for the compiled kernel)."""
    p = np.asarray(p_W_mm, float)
    D = rule.dirs_E @ np.asarray(R_WE, float).T  # (n, K, 3) world
    n, K, _ = D.shape
    L = luminance_reference(sc, p, D.reshape(-1, 3), rule.sigma2_rad).reshape(n, K)
    return L @ rule.weights


def render_fine(eye: Eye, sc: SceneArrays, p_W_mm, R_WE, receptors=None, n_grid: int = 401,
                extent_sigma: float = 5.0, prefilter_cells: float = 1.5) -> np.ndarray:
    """Very finely sampled reference: samples on an n_grid x n_grid azimuthal-equidistant grid over
    +-extent_sigma of each receptor's acceptance, weighted by the Gaussian and the area element
    sin(r)/r, normalised.

    prefilter_cells > 0 (default 1.5): each grid sample is pre-filtered analytically by a Gaussian of
    s = prefilter_cells x the grid spacing h, and the grid Gaussian is narrowed to sqrt(sigma^2 - s^2)
    (Gaussians compose), so the total weight is the receptor's Gaussian. Texture finer than the grid
    (towards a horizon, where point samples alias) is then attenuated instead of aliased; s is ~30x
    smaller than the renderer's own pre-filter, so the pre-filter's own approximations (per-ray
    surface, quadratic phase) act only on a scale of ~s. prefilter_cells = 0 is plain point sampling.
    Validated by convergence in n_grid and prefilter_cells (docs/vision.md)."""
    p = np.asarray(p_W_mm, float)
    R = np.asarray(R_WE, float)
    idx = np.arange(eye.n_receptors) if receptors is None else np.atleast_1d(receptors)
    sig = eye.sigma_rad
    h = 2.0 * extent_sigma * sig / (n_grid - 1)
    s = prefilter_cells * h
    if not (0.0 <= s < 0.5 * sig):
        raise GufError(f"render_fine: pre-filter {s:g} rad must lie in [0, sigma/2) (n_grid too small?)")
    sg = math.sqrt(sig * sig - s * s)
    x = np.linspace(-extent_sigma * sg, extent_sigma * sg, n_grid)
    X, Y = np.meshgrid(x, x)
    off = np.c_[X.ravel(), Y.ravel()]
    r = np.hypot(off[:, 0], off[:, 1])
    w = np.exp(-0.5 * (r / sg) ** 2) * np.where(r > 0, np.sin(r) / np.where(r > 0, r, 1), 1.0)
    w /= w.sum()
    out = np.empty(idx.size)
    for k, i in enumerate(idx):
        D = offset_directions(eye.directions_E[i:i + 1], off)[0] @ R.T
        out[k] = luminance_reference(sc, p, D, s) @ w
    return out


# --------------------------------------------------------------------------
# compiled kernel
# --------------------------------------------------------------------------
#: components attenuated by more than exp(-30) ~ 1e-13 are skipped by the kernel (distant texture is grey)
_SKIP_EXPONENT = 30.0


@njit(cache=True, inline="always")
def _luminance_ray(kind, geom, mean, cstart, comp, background, px, py, pz, dx, dy, dz, s2):
    """Pre-filtered luminance along one ray (the scalar twin of luminance_reference)."""
    best_t = np.inf
    best = -1
    for i in range(kind.shape[0]):
        if kind[i] == 0:
            nd = dx * geom[i, 0] + dy * geom[i, 1] + dz * geom[i, 2]
            if nd < 0.0:
                gap = px * geom[i, 0] + py * geom[i, 1] + pz * geom[i, 2] - geom[i, 3]
                t = -gap / nd
                if t < best_t:
                    best_t = t
                    best = i
        else:
            ox = px - geom[i, 0]
            oy = py - geom[i, 1]
            a = dx * dx + dy * dy
            if a > 0.0:
                b = ox * dx + oy * dy
                c = ox * ox + oy * oy - geom[i, 2] * geom[i, 2]
                t = (-b + np.sqrt(max(b * b - a * c, 0.0))) / a
                if t < best_t:
                    best_t = t
                    best = i
    if best < 0:
        return background
    t = best_t
    qx = px + t * dx
    qy = py + t * dy
    qz = pz + t * dz
    if kind[best] == 0:
        nx, ny, nz = geom[best, 0], geom[best, 1], geom[best, 2]
        ux, uy, uz = geom[best, 4], geom[best, 5], geom[best, 6]
        vx, vy, vz = geom[best, 7], geom[best, 8], geom[best, 9]
        u = qx * ux + qy * uy + qz * uz
        v = qx * vx + qy * vy + qz * vz
    else:
        rx = qx - geom[best, 0]
        ry = qy - geom[best, 1]
        rr = np.hypot(rx, ry)
        cx = rx / rr
        sy = ry / rr
        nx, ny, nz = -cx, -sy, 0.0
        ux, uy, uz = -sy, cx, 0.0
        vx, vy, vz = 0.0, 0.0, 1.0
        u = geom[best, 2] * np.arctan2(ry, rx)
        v = qz
    L = mean[best]
    nd = nx * dx + ny * dy + nz * dz
    # normal projected perpendicular to the ray, over n.d
    bx = (nx - nd * dx) / nd
    by = (ny - nd * dy) / nd
    bz = (nz - nd * dz) / nd
    bb = bx * bx + by * by + bz * bz
    for j in range(cstart[best], cstart[best + 1]):
        ku = comp[j, 0]
        kv = comp[j, 1]
        amp = comp[j, 2]
        phase = ku * u + kv * v + comp[j, 3]
        if s2 == 0.0:
            L += amp * np.cos(phase)
            continue
        _, _, _, _, _, A, B, m2, gg = quadratic_blur_terms(ku * ux + kv * vx, ku * uy + kv * vy, ku * uz + kv * vz,
                                                          dx, dy, dz, nx, ny, nz, nd, bx, by, bz, bb, t, s2)
        if gg * A > _SKIP_EXPONENT:
            continue  # attenuated below 1e-13 of the amplitude: grey
        L += amp * np.exp(-gg * A) / np.sqrt(np.sqrt(m2)) * np.cos(phase + gg * B - 0.5 * np.arctan(B / A))
    return L


@njit(cache=True)
def render_kernel(dirs_E, weights, s2, R_WE, p_W, kind, geom, mean, cstart, comp, background, out):
    """Receptor values into out (n,). dirs_E (n, K, 3) eye-frame sample directions, weights (K,),
    s2 = sigma2^2 (rad^2), R_WE (3, 3), p_W (3,) mm; scene arrays as SceneArrays."""
    n = dirs_E.shape[0]
    K = dirs_E.shape[1]
    px, py, pz = p_W[0], p_W[1], p_W[2]
    for r in range(n):
        acc = 0.0
        for j in range(K):
            ex = dirs_E[r, j, 0]
            ey = dirs_E[r, j, 1]
            ez = dirs_E[r, j, 2]
            dx = R_WE[0, 0] * ex + R_WE[0, 1] * ey + R_WE[0, 2] * ez
            dy = R_WE[1, 0] * ex + R_WE[1, 1] * ey + R_WE[1, 2] * ez
            dz = R_WE[2, 0] * ex + R_WE[2, 1] * ey + R_WE[2, 2] * ez
            acc += weights[j] * _luminance_ray(kind, geom, mean, cstart, comp, background, px, py, pz, dx, dy, dz, s2)
        out[r] = acc
    return out


@njit(cache=True)
def render_frames_kernel(dirs_E, weights, s2, R_WE, p_W, kind, geom, mean, cstart, comp, background, out):
    """Many frames: p_W (f, 3), R_WE (f, 3, 3), out (f, n). For benchmarks and batch rendering."""
    for i in range(p_W.shape[0]):
        render_kernel(dirs_E, weights, s2, R_WE[i], p_W[i], kind, geom, mean, cstart, comp, background, out[i])
    return out
