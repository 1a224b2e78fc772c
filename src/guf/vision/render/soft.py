"""Soft-edge grid rendering: an accurate direct method for scenes of planes.

Each receptor's acceptance, a Gaussian of standard deviation sigma per tangent axis, is
split into a grid of small Gaussian blobs: G_sigma = G_sigma_g * G_s with
sigma_g^2 + s^2 = sigma^2. The grid (``n_grid`` nodes across +-``extent`` sigma_g, the nodes
inside the disc of that radius, azimuthal-equidistant, weights exp(-r^2 / 2 sigma_g^2) sin(r)/r
normalised) samples G_sigma_g; each node's blob of width s = ``cells`` x the node spacing is
integrated analytically:

* texture: every surface sinusoid seen along the node's direction d is blurred by the blob
  with the quadratic phase of the ray-to-plane map (the pre-filter of guf.vision.render.special:
  det(I - i s^2 H)^-1/2 exp(-s^2 kappa^T (I - i s^2 H)^-1 kappa / 2)), so texture finer than
  the grid fades to grey instead of aliasing (towards a horizon);
* edges and horizons: the surface seen along d is the plane with the largest inverse
  distance w_i(d) = -n_i.d / g_i (g_i the eye's gap to plane i). The boundary between it and
  the runner-up j (w_i = w_j; or the plane's own horizon w_i = 0 when nothing else is in
  front of the background) is a great circle; the blob's mass on the far side,
  Phi(-angle / s), is given to the runner-up (its mean and its texture along d) or to the
  background. A mean-luminance step is then integrated to second order in the node spacing
  instead of the first order of point samples (guf.vision.render.rings.render_fine).

With the defaults (25 nodes across +-4 sigma_g, 489 nodes, s = 1.5 cells = 0.5 sigma) it
meets 0.5 % of the contrast everywhere in the corridor, edges, horizons and vanishing points
included (docs/vision.md), at ~60 frames/s. It is the integrand of the fast corridor tables
(guf.vision.render.table), which store its per-component integrals.

The integrals are returned per component, without the component's global phase
k.p + phase: for receptor r, ``M[r]`` (the mean luminance with the edges, background
included) and ``T[r, c]`` (complex) such that the receptor reads

    M[r] + sum_c amp_c Re[exp(i (k_c.p + phase_c)) T[r, c]].

Planes only (a cylinder's curvature is not in the blob's pre-filter); :func:`supported`. The rule
objects: :class:`SoftRule` (one grid) and :class:`AdaptiveSoft` (a ladder of grids, the renderer's
``method="soft"`` and the tables' integrand).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from guf.errors import GufError
from guf.vision.render.special import (FADDEEVA_A, FADDEEVA_L, SQRT2, blur_terms_reference, quadratic_blur_terms,
                                       tangent_basis, wofz, wofz_np)
from guf.vision.scene import KIND_PLANE, SceneArrays

#: the rule's version, part of the eye tables' cache keys (guf.vision.render.table)
SOFT_TAG = "soft-v3"
DEFAULT_GRID = 25
DEFAULT_EXTENT = 4.0
DEFAULT_CELLS = 1.5
#: components attenuated by more than exp(-30) are skipped (grey)
SKIP_EXPONENT = 30.0
#: at most this many texture components in a scene (the per-node work grows with them)
MAX_COMPONENTS = 16
#: the blob's quadratic phase is limited so that its spurious stationary point lies >= CLAMP widths away
#: (the true, projective phase has none; without the limit texture near a horizon never fades)
CLAMP = 5.0
#: modes 1 and 2 (a sinusoid cut by an edge) need a finite frequency at the edge: s |b| below this
CUT_CHIRP = 0.1
#: a blob whose boundary is more than EDGE_CUT sqrt(2) s away is on one surface (its far share < 1e-10)
EDGE_CUT = 4.5


def supported(sc: SceneArrays) -> bool:
    """True for a scene of planes with at most MAX_COMPONENTS texture components."""
    return bool(np.all(sc.kind == KIND_PLANE)) and sc.comp.shape[0] <= MAX_COMPONENTS


@dataclass(frozen=True, eq=False)
class SoftRule:
    """The grid: node offsets (K, 3) as (cos r, sin r cos a, sin r sin a) on a receptor's axis and
    tangent basis, weights (K,) summing to 1, blob width s (rad); per receptor the axis and basis
    (n, 3, 3): rows axis, e1, e2 (eye frame)."""

    nodes: np.ndarray
    weights: np.ndarray
    s: float
    frames_E: np.ndarray
    n_grid: int
    extent: float
    cells: float

    @classmethod
    def of(cls, eye, n_grid: int = DEFAULT_GRID, extent: float = DEFAULT_EXTENT, cells: float = DEFAULT_CELLS):
        """The grid of ``eye`` (guf.vision.eye.Eye): n_grid nodes across +-extent sigma_g, blobs of cells
        node spacings."""
        if not (isinstance(n_grid, (int, np.integer)) and n_grid >= 5):
            raise GufError(f"soft rule: n_grid must be an integer >= 5, got {n_grid!r}")
        if not (2.0 <= extent <= 8.0) or not (0.5 <= cells <= 4.0):
            raise GufError(f"soft rule: extent must lie in [2, 8] sigma and cells in [0.5, 4], got {extent}, {cells}")
        sig = eye.sigma_rad
        h = 2.0 * extent * sig / (n_grid - 1)
        s = cells * h
        if s >= 0.8 * sig:
            raise GufError(f"soft rule: blob width {s:g} rad must be < 0.8 sigma (more nodes or fewer cells)")
        sg = math.sqrt(sig * sig - s * s)
        x = np.linspace(-extent * sg, extent * sg, n_grid)
        X, Y = np.meshgrid(x, x)
        r = np.hypot(X, Y).ravel()
        keep = r <= extent * sg * (1.0 + 1e-12)
        X, Y, r = X.ravel()[keep], Y.ravel()[keep], r[keep]
        w = np.exp(-0.5 * (r / sg) ** 2) * np.where(r > 0, np.sin(r) / np.where(r > 0, r, 1.0), 1.0)
        w /= w.sum()
        ca = np.where(r > 0, X / np.where(r > 0, r, 1.0), 1.0)
        sa = np.where(r > 0, Y / np.where(r > 0, r, 1.0), 0.0)
        nodes = np.c_[np.cos(r), np.sin(r) * ca, np.sin(r) * sa]
        d = eye.directions_E
        e1, e2 = tangent_basis(d)
        frames = np.ascontiguousarray(np.stack([d, e1, e2], axis=1))
        return cls(np.ascontiguousarray(nodes), np.ascontiguousarray(w), float(s), frames, int(n_grid),
                   float(extent), float(cells))

    def directions_E(self) -> np.ndarray:
        """Node directions (n, K, 3) in the eye frame."""
        return np.einsum("kj,njc->nkc", self.nodes, self.frames_E)

    @staticmethod
    def covers(scene: SceneArrays, pose=None) -> bool:
        """True for a scene the rule renders (:func:`supported`: planes, at most MAX_COMPONENTS texture
        components), from any pose (p_W (3,) mm, R_WE (3, 3))."""
        return supported(scene)

    def render(self, scene: SceneArrays, p_W_mm, R_WE, out: np.ndarray | None = None) -> np.ndarray:
        """Receptor values (n,) into out (default: a new array), eye at p_W_mm (3,) mm with eye-to-world
        rotation R_WE (3, 3): :func:`render_soft`."""
        return render_soft(self, scene, p_W_mm, R_WE, out)


# --------------------------------------------------------------------------
# compiled kernel
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _texture_acc(i, t, dx, dy, dz, geom, cstart, comp, s2, wgt, Tr, mode, hx, hy, hz, e, fl, fa):
    """Add wgt x (blurred texture of plane i along d at distance t, without the global phase) to Tr.

    mode 0: the whole blob; 1: the blob's part before a boundary with another plane at tangent distance
    e >= 0 along the unit tangent h (towards the boundary); 2: its part beyond it; 3 (4): the blob's
    part before (beyond) a boundary where the plane's texture frequency diverges (its own horizon, or
    modes 1 and 2 within CUT_CHIRP blob widths of it): no cut sinusoid, the blurred texture times the
    blob's share. The part beyond is
    exp(-s^2 kappa^2 / 2) Phi(-(e - i s^2 kappa_h) / s) = 1/2 exp(-e^2 / 2 s^2) exp(i e kappa_h)
    w((s kappa_h + i e / s) / sqrt 2) times the blob's blur (w the Faddeeva function)."""
    nx, ny, nz = geom[i, 0], geom[i, 1], geom[i, 2]
    ux, uy, uz = geom[i, 4], geom[i, 5], geom[i, 6]
    vx, vy, vz = geom[i, 7], geom[i, 8], geom[i, 9]
    nd = nx * dx + ny * dy + nz * dz
    bx = (nx - nd * dx) / nd
    by = (ny - nd * dy) / nd
    bz = (nz - nd * dz) / nd
    bb = bx * bx + by * by + bz * bz
    if (mode == 1 or mode == 2) and s2 * bb > CUT_CHIRP * CUT_CHIRP:
        # near the plane's horizon (or a stripe vanishing point on it) the texture's frequency diverges
        # towards the boundary: no cut sinusoid; the blurred texture times the blob's share
        mode = 4 if mode == 2 else 3
    lim = 1.0 / (4.0 * CLAMP * CLAMP * s2)
    if bb > lim:  # keep the quadratic model's spurious stationary point >= CLAMP blob widths away
        c = math.sqrt(lim / bb)
        bx *= c
        by *= c
        bz *= c
        bb = lim
    for j in range(cstart[i], cstart[i + 1]):
        ku = comp[j, 0]
        kv = comp[j, 1]
        kdd, ax, ay, az, aa, A, B, m2, gg = quadratic_blur_terms(
            ku * ux + kv * vx, ku * uy + kv * vy, ku * uz + kv * vz, dx, dy, dz, nx, ny, nz, nd, bx, by, bz, bb, t, s2)
        expo = -gg * A
        if mode == 0 or mode >= 3:
            if expo < -SKIP_EXPONENT:
                continue
            share = 1.0
            if mode >= 3:
                q = 0.5 * math.erfc(e / math.sqrt(2.0 * s2))
                share = 1.0 - q if mode == 3 else q
            mag = wgt * share * math.exp(expo) / math.sqrt(math.sqrt(m2))
            ph = t * kdd + gg * B - 0.5 * math.atan(B / A)
            f = complex(mag * math.cos(ph), mag * math.sin(ph))
        else:
            # a blob cut by a boundary, linear phase: the part beyond keeps the blur along the boundary
            # only, exp(-s^2 kappa_perp^2 / 2); a sinusoid cut by an edge is not grey however fine
            kh = ax * hx + ay * hy + az * hz
            elin = -0.5 * s2 * aa
            efar = -0.5 * s2 * max(aa - kh * kh, 0.0) - 0.5 * e * e / s2
            if elin < -SKIP_EXPONENT and efar < -SKIP_EXPONENT:
                continue
            sq = math.sqrt(s2)
            ph = t * kdd
            far = (0.5 * wgt * math.exp(efar) * complex(math.cos(ph + e * kh), math.sin(ph + e * kh))
                   * wofz(complex(sq * kh, e / sq) / SQRT2, fl, fa))
            if mode == 1:
                full = wgt * math.exp(elin) * complex(math.cos(ph), math.sin(ph)) if elin >= -SKIP_EXPONENT else 0j
                f = full - far
            else:
                f = far
        Tr[j] += f


@njit(cache=True, nogil=True)
def soft_integrals(nodes, weights, s, frames_E, rows, R_WE, p_W, kind, geom, mean, cstart, comp, background,
                   fl, fa, M, T):
    """Per-receptor integrals into M (n,) and T (n, C) complex (module docstring), for the receptors
    ``rows`` only (the others are left as they are); planes only."""
    n = frames_E.shape[0]
    K = nodes.shape[0]
    S = kind.shape[0]
    s2 = s * s
    inv_s_sqrt2 = 1.0 / (s * math.sqrt(2.0))
    gap = np.empty(S)
    Nw = np.empty((S, 3))  # n_i / g_i
    for i in range(S):
        gap[i] = p_W[0] * geom[i, 0] + p_W[1] * geom[i, 1] + p_W[2] * geom[i, 2] - geom[i, 3]
        for c in range(3):
            Nw[i, c] = geom[i, c] / gap[i]
    # receptor frames in the world
    F = np.empty((3, 3))
    for ir in range(rows.shape[0]):
        r = rows[ir]
        for a in range(3):
            for c in range(3):
                F[a, c] = R_WE[c, 0] * frames_E[r, a, 0] + R_WE[c, 1] * frames_E[r, a, 1] + R_WE[c, 2] * frames_E[r, a, 2]
        Mr = 0.0
        Tr = T[r]
        for j in range(Tr.shape[0]):
            Tr[j] = 0.0
        for k in range(K):
            c0, c1, c2 = nodes[k, 0], nodes[k, 1], nodes[k, 2]
            dx = c0 * F[0, 0] + c1 * F[1, 0] + c2 * F[2, 0]
            dy = c0 * F[0, 1] + c1 * F[1, 1] + c2 * F[2, 1]
            dz = c0 * F[0, 2] + c1 * F[1, 2] + c2 * F[2, 2]
            best = -1
            wb = 0.0
            sec = -1
            ws = 0.0
            for i in range(S):
                w = -(Nw[i, 0] * dx + Nw[i, 1] * dy + Nw[i, 2] * dz)
                if w > wb:
                    sec = best
                    ws = wb
                    best = i
                    wb = w
                elif w > ws:
                    sec = i
                    ws = w
            wk = weights[k]
            if best < 0:
                Mr += wk * background
                continue
            # boundary great circle with normal m (m.d = wb - ws >= 0 on this side)
            if sec >= 0:
                mx = Nw[sec, 0] - Nw[best, 0]
                my = Nw[sec, 1] - Nw[best, 1]
                mz = Nw[sec, 2] - Nw[best, 2]
            else:
                mx = -Nw[best, 0]
                my = -Nw[best, 1]
                mz = -Nw[best, 2]
            f0 = wb - ws
            md = mx * dx + my * dy + mz * dz  # = f0
            mp = math.sqrt(max(mx * mx + my * my + mz * mz - md * md, 1e-300))
            e = f0 / mp  # tangent distance to the boundary
            if e * inv_s_sqrt2 > EDGE_CUT:  # the blob is on one surface
                Mr += wk * mean[best]
                _texture_acc(best, 1.0 / wb, dx, dy, dz, geom, cstart, comp, s2, wk, Tr, 0, 0.0, 0.0, 0.0, 0.0,
                             fl, fa)
                continue
            # unit tangent towards the boundary: -(m - (m.d) d) / |m_perp|
            hx = -(mx - md * dx) / mp
            hy = -(my - md * dy) / mp
            hz = -(mz - md * dz) / mp
            q = 0.5 * math.erfc(e * inv_s_sqrt2)  # the blob's share beyond the boundary
            Mr += wk * (1.0 - q) * mean[best]
            _texture_acc(best, 1.0 / wb, dx, dy, dz, geom, cstart, comp, s2, wk, Tr,
                         1 if sec >= 0 else 3, hx, hy, hz, e, fl, fa)
            if sec >= 0:
                Mr += wk * q * mean[sec]
                _texture_acc(sec, 1.0 / ws, dx, dy, dz, geom, cstart, comp, s2, wk, Tr, 2, hx, hy, hz, e, fl, fa)
            else:
                Mr += wk * q * background
        M[r] = Mr
    return M


@njit(cache=True)
def combine(M, T, p_W, geom, cstart, comp, out):
    """Receptor values out (n,) = M + sum_c amp_c Re[exp(i (k_c.p + phase_c)) T[:, c]]."""
    n = M.shape[0]
    C = comp.shape[0]
    cr = np.empty(C)
    ci = np.empty(C)
    for i in range(cstart.shape[0] - 1):
        for j in range(cstart[i], cstart[i + 1]):
            kp = (comp[j, 0] * (p_W[0] * geom[i, 4] + p_W[1] * geom[i, 5] + p_W[2] * geom[i, 6])
                  + comp[j, 1] * (p_W[0] * geom[i, 7] + p_W[1] * geom[i, 8] + p_W[2] * geom[i, 9]) + comp[j, 3])
            cr[j] = comp[j, 2] * math.cos(kp)
            ci[j] = comp[j, 2] * math.sin(kp)
    for r in range(n):
        v = M[r]
        for j in range(C):
            v += cr[j] * T[r, j].real - ci[j] * T[r, j].imag
        out[r] = v
    return out


# --------------------------------------------------------------------------
# numpy twin
# --------------------------------------------------------------------------
def soft_integrals_reference(rule: SoftRule, sc: SceneArrays, p_W_mm, R_WE):
    """(M (n,), T (n, C) complex): the plain numpy version of :func:`soft_integrals`."""
    from scipy.special import erfc

    p = np.asarray(p_W_mm, float)
    R = np.asarray(R_WE, float)
    F = rule.frames_E @ R.T  # (n, 3, 3): world axis, e1, e2
    D = np.einsum("kj,njc->nkc", rule.nodes, F).reshape(-1, 3)
    m = D.shape[0]
    S = sc.kind.size
    gap = sc.geom[:, 0:3] @ p - sc.geom[:, 3]
    Nw = sc.geom[:, 0:3] / gap[:, None]
    W = -(D @ Nw.T)  # (m, S) inverse distances
    W[W <= 0.0] = -np.inf  # a plane behind the ray is never seen (the background wins ties at 0)
    Wz = np.c_[W, np.zeros(m)]  # column S: the background
    order = np.argsort(-Wz, axis=1, kind="stable")
    best, sec = order[:, 0], order[:, 1]
    wb = Wz[np.arange(m), best]
    ws = np.maximum(Wz[np.arange(m), sec], 0.0)
    Nz = np.r_[Nw, np.zeros((1, 3))]
    mv = Nz[sec] - Nz[best]
    md = np.einsum("ij,ij->i", mv, D)
    mp = np.sqrt(np.maximum(np.einsum("ij,ij->i", mv, mv) - md * md, 1e-300))
    e = (wb - ws) / mp
    edge = e / (rule.s * SQRT2) <= EDGE_CUT
    h = -(mv - md[:, None] * D) / mp[:, None]
    q = np.where(edge, 0.5 * erfc(e / (rule.s * SQRT2)), 0.0)
    wk = np.tile(rule.weights, rule.frames_E.shape[0])
    means = np.r_[sc.mean, sc.background]
    bg = best == S  # nothing in front: background only
    Mv = np.where(bg, wk * sc.background, wk * ((1.0 - q) * means[best] + q * means[np.where(edge, sec, best)]))
    C = sc.comp.shape[0]
    Tv = np.zeros((m, C), complex)
    s2 = rule.s**2
    sq = rule.s
    horizon = sec == S  # the boundary is the best plane's own horizon (the background beyond)
    for side, wside, mode in ((best, wb, 1), (sec, ws, 2)):
        for i in range(S):
            sel = np.nonzero((side == i) & ~bg & (edge if mode == 2 else True))[0]
            if sel.size == 0:
                continue
            d = D[sel]
            t = 1.0 / wside[sel]
            n = sc.geom[i, 0:3]
            eu, ev = sc.geom[i, 4:7], sc.geom[i, 7:10]
            nd = d @ n
            b = (n[None, :] - nd[:, None] * d) / nd[:, None]
            bb = np.einsum("ij,ij->i", b, b)
            chirp = s2 * bb > CUT_CHIRP * CUT_CHIRP
            lim = 1.0 / (4.0 * CLAMP * CLAMP * s2)
            c = np.sqrt(np.minimum(lim / np.maximum(bb, 1e-300), 1.0))
            b = b * c[:, None]
            bb = np.minimum(bb, lim)
            for j in range(sc.comp_start[i], sc.comp_start[i + 1]):
                ku, kv = sc.comp[j, 0], sc.comp[j, 1]
                k3 = ku * eu + kv * ev
                kdd = d @ k3
                a = t[:, None] * (k3[None, :] - (kdd / nd)[:, None] * n[None, :])
                aa = np.einsum("ij,ij->i", a, a)
                A, B, m2, gg = blur_terms_reference(aa, np.einsum("ij,ij->i", a, b), bb, s2)
                expo = -gg * A
                live = expo >= -SKIP_EXPONENT
                q4 = wk[sel] / np.sqrt(np.sqrt(m2))
                ph = t * kdd + gg * B - 0.5 * np.arctan(B / A)
                full = np.where(live, q4 * np.exp(np.where(live, expo, 0.0)), 0.0) * np.exp(1j * ph)
                es = e[sel]
                kh = np.einsum("ij,ij->i", a, h[sel])
                elin = -0.5 * s2 * aa
                efar = -0.5 * s2 * np.maximum(aa - kh * kh, 0.0) - 0.5 * es * es / s2
                keep = (elin >= -SKIP_EXPONENT) | (efar >= -SKIP_EXPONENT)
                ph0 = t * kdd
                far = np.where(keep, 0.5 * wk[sel] * np.exp(efar) * np.exp(1j * (ph0 + es * kh))
                               * wofz_np((sq * kh + 1j * es / sq) / SQRT2), 0.0)
                flin = np.where(elin >= -SKIP_EXPONENT, wk[sel] * np.exp(np.maximum(elin, -700.0)), 0.0) * np.exp(1j * ph0)
                if mode == 1:
                    cut = np.where(keep, flin - far, 0.0)
                    shared = horizon[sel] | chirp
                    f = np.where(edge[sel] & ~shared, cut, np.where(edge[sel] & shared, full * (1.0 - q[sel]), full))
                else:
                    f = np.where(chirp, full * q[sel], far)
                Tv[sel, j] += f
    n_r = rule.frames_E.shape[0]
    return Mv.reshape(n_r, -1).sum(axis=1), Tv.reshape(n_r, -1, C).sum(axis=1)


def combine_reference(M, T, p_W_mm, sc: SceneArrays) -> np.ndarray:
    """Receptor values (n,) from the integrals M (n,), T (n, C) at p_W_mm (3,) mm: the numpy twin of :func:`combine`."""
    p = np.asarray(p_W_mm, float)
    out = np.array(M, float)
    for i in range(sc.kind.size):
        for j in range(sc.comp_start[i], sc.comp_start[i + 1]):
            kp = sc.comp[j, 0] * (p @ sc.geom[i, 4:7]) + sc.comp[j, 1] * (p @ sc.geom[i, 7:10]) + sc.comp[j, 3]
            out += sc.comp[j, 2] * np.real(np.exp(1j * kp) * T[:, j])
    return out


#: the adaptive rule's grids (nodes across +-extent sigma_g) and its tolerance (units of the contrast x mean)
ADAPTIVE_LEVELS = (21, 41, 81, 161, 241)
ADAPTIVE_TOL = 1e-3
#: receptors within this many sigma of a stripe vanishing point go to the third grid at least
POLE_RADIUS_SIGMA = 5.0


@dataclass(frozen=True, eq=False)
class AdaptiveSoft:
    """The soft rule on a ladder of grids, per receptor: every receptor on the first two, and a receptor
    moves to the next finer grid while its last two grids differ by more than ``tol`` (in units of the
    texture amplitude, |dM| + sum_c amp_c |dT_c|, a bound over the components' phases); receptors within
    POLE_RADIUS_SIGMA of a stripe vanishing point go to the third grid regardless. The finest grid's
    value is kept."""

    rules: tuple
    tol: float
    sigma: float

    @classmethod
    def of(cls, eye, levels=ADAPTIVE_LEVELS, tol: float = ADAPTIVE_TOL, cells: float = DEFAULT_CELLS):
        """The ladder of ``eye`` (guf.vision.eye.Eye): one grid per entry of levels (nodes across), tolerance tol."""
        if len(levels) < 2:
            raise GufError(f"adaptive soft rule: at least two grids, got {levels!r}")
        return cls(tuple(SoftRule.of(eye, int(n), cells=cells) for n in levels), float(tol), float(eye.sigma_rad))

    @staticmethod
    def covers(scene: SceneArrays, pose=None) -> bool:
        """True for a scene the rule renders (:func:`supported`: planes, at most MAX_COMPONENTS texture
        components), from any pose (p_W (3,) mm, R_WE (3, 3)): 0.5 % of the contrast everywhere
        (docs/vision.md)."""
        return supported(scene)

    def render(self, scene: SceneArrays, p_W_mm, R_WE, out: np.ndarray | None = None) -> np.ndarray:
        """Receptor values (n,) into out (default: a new array), eye at p_W_mm (3,) mm with eye-to-world
        rotation R_WE (3, 3): :func:`render_soft`."""
        return render_soft(self, scene, p_W_mm, R_WE, out)

    def near_vanishing_points(self, sc: SceneArrays, R_WE, radius_sigma: float = POLE_RADIUS_SIGMA) -> np.ndarray:
        """Receptors (bool (n,)) whose axis lies within radius_sigma of a texture component's stripe
        vanishing point, n x k_hat (both signs, on the plane's horizon)."""
        d = self.rules[0].frames_E[:, 0, :] @ np.asarray(R_WE, float).T
        near = np.zeros(d.shape[0], bool)
        c = math.cos(radius_sigma * self.sigma)
        for i in range(sc.kind.size):
            n = sc.geom[i, 0:3]
            for j in range(sc.comp_start[i], sc.comp_start[i + 1]):
                k3 = sc.comp[j, 0] * sc.geom[i, 4:7] + sc.comp[j, 1] * sc.geom[i, 7:10]
                a = np.cross(n, k3)
                na = np.linalg.norm(a)
                if sc.comp[j, 2] != 0.0 and na > 0:
                    near |= np.abs(d @ (a / na)) >= c
        return near

    def integrals(self, sc: SceneArrays, p_W_mm, R_WE, stats: list | None = None):
        """(M (n,), T (n, C) complex) at pose p_W_mm, R_WE (see :func:`soft_integrals`)."""
        p = np.ascontiguousarray(p_W_mm, dtype=float)
        R = np.ascontiguousarray(R_WE, dtype=float)
        n = self.rules[0].frames_E.shape[0]
        C = sc.comp.shape[0]

        def run(rule, rows, M, T):
            soft_integrals(rule.nodes, rule.weights, rule.s, rule.frames_E, rows, R, p, sc.kind, sc.geom, sc.mean,
                           sc.comp_start, sc.comp, sc.background, FADDEEVA_L, FADDEEVA_A, M, T)

        rows = np.arange(n)
        M0, T0 = np.zeros(n), np.zeros((n, C), complex)
        M1, T1 = np.zeros(n), np.zeros((n, C), complex)
        run(self.rules[0], rows, M0, T0)
        run(self.rules[1], rows, M1, T1)
        amp = np.abs(sc.comp[:, 2])
        d = np.abs(M1 - M0) + (np.abs(T1 - T0) * amp).sum(axis=1)
        unit = max(float(np.max(amp, initial=0.0)), 1e-300)
        # the two coarse grids can agree by both missing the fan of stripes at a vanishing point:
        # receptors near one go to the third grid regardless
        rows = np.nonzero((d > self.tol * unit) | self.near_vanishing_points(sc, R))[0]
        counts = [int(rows.size)]
        for rule in self.rules[2:]:
            if rows.size == 0:
                break
            M2, T2 = M1.copy(), T1.copy()
            run(rule, rows, M2, T2)
            d = np.abs(M2[rows] - M1[rows]) + (np.abs(T2[rows] - T1[rows]) * amp).sum(axis=1)
            M1, T1 = M2, T2
            rows = rows[d > self.tol * unit]
            counts.append(int(rows.size))
        if stats is not None:
            stats.append(counts)
        return M1, T1


def render_soft(rule, sc: SceneArrays, p_W_mm, R_WE, out=None) -> np.ndarray:
    """Receptor values (n,) by the compiled kernel; rule a SoftRule or an AdaptiveSoft."""
    p = np.ascontiguousarray(p_W_mm, dtype=float)
    R = np.ascontiguousarray(R_WE, dtype=float)
    if isinstance(rule, AdaptiveSoft):
        M, T = rule.integrals(sc, p, R)
    else:
        n = rule.frames_E.shape[0]
        M = np.empty(n)
        T = np.empty((n, sc.comp.shape[0]), complex)
        soft_integrals(rule.nodes, rule.weights, rule.s, rule.frames_E, np.arange(n), R, p, sc.kind, sc.geom,
                       sc.mean, sc.comp_start, sc.comp, sc.background, FADDEEVA_L, FADDEEVA_A, M, T)
    return combine(M, T, p, sc.geom, sc.comp_start, sc.comp, np.empty(M.shape[0]) if out is None else out)


def render_soft_reference(rule: SoftRule, sc: SceneArrays, p_W_mm, R_WE) -> np.ndarray:
    """Receptor values (n,): the numpy twin of :func:`render_soft` for one grid."""
    M, T = soft_integrals_reference(rule, sc, p_W_mm, R_WE)
    return combine_reference(M, T, p_W_mm, sc)
