"""Stripe-exact receptor rendering: each surface sinusoid integrated along its own stripes.

Why it is exact on one surface
------------------------------
For a plane with normal n (into the free space), gap g = n.p - offset and a sinusoid
a cos(k.q + phase) of wave vector k = |k| k_hat in the plane, the point seen along the unit
direction d is q = p + g d / (-n.d), so the phase is

    phi(d) = phi0 + G tan(psi),  phi0 = k.p + phase,  G = g |k|,  psi = atan2(k_hat.d, -n.d):

it is constant along the great circles through the pole a = n x k_hat (the stripes'
vanishing point, on the plane's horizon). Likewise the vertical stripes (k_v = 0) of a
vertical cylinder depend only on the azimuth of d (pole a = z). With x the signed angular
distance of a direction from the pole's great circle through the receptor axis d0
(sin x = cos(beta0) sin(psi - psi0), beta0 the angle of d0 from the plane perpendicular to a),
the receptor's Gaussian acceptance (geodesic distance zeta, cos zeta = cos x cos s, s along
the great circle of constant psi) has the marginal exp(-x^2 / 2 sigma^2) in x up to a
relative O(x^2 s^2 / 6) ~ 5e-4: the 2-D integral of one sinusoid over the acceptance is the
1-D integral over x with a Gaussian weight, and psi(x) = psi0 + asin(sin x / cos beta0) is
exact (no perspective linearisation).

The 1-D integral
----------------
The Gaussian in x is split, sigma^2 = sigma1^2 + s^2 (s = f sigma): Gauss-Hermite nodes of
sigma1 (default 8, f = 0.7) carry a per-node analytic pre-filter of width s with the local
quadratic phase, Re[(1 - iB)^-1/2 exp(-kappa^2 s^2 / (2 (1 - iB))) exp(i phi)], kappa = dphi/dx,
B = s^2 d2phi/dx2, so texture finer than the nodes (towards the horizon, where dphi/dx grows as
sec^2 psi) fades to grey instead of aliasing. The true phase is monotone in x, so the quadratic
model's stationary point is spurious: |B| is limited to kappa s / CLAMP (the point >= 5 s away),
else texture near a horizon never fades. Where the phase is strongly non-linear
(s (|phi''/phi'| + sigma / cos^2 beta0) > HARD_RATIO at the axis, and the lowest angular
frequency in the acceptance below HARD_KAPPA / sigma) a dense rule is used instead (49 uniform
nodes over +-4.5 sigma, pre-filter 1.5 cells); a component whose lowest frequency exceeds
GREY_KAPPA / sigma is grey and skipped. No trigonometric call per node: tan(psi0 + Delta) from
sin Delta = sin(x_k) / cos(beta0); sin/cos and exp are polynomials (|error| < 1e-15) shared
by the kernel and its numpy twin (guf.vision.render.special).

Edges and horizons
------------------
Surface i is seen along d iff w_i(d) > w_j(d) for every other surface j and w_i(d) > 0, with
w = 1 / (distance to the surface along d) (for a plane w = -n.d / g, linear in d, so a
floor-wall edge and a horizon are great circles exactly). Each such boundary F = w_j - w_i
(or -w_i, the plane's horizon) is linearised at d0 in the tangent plane: signed angular
distance e (positive on the invisible side) and unit normal m. A boundary with |e| < 5 sigma
is kept:

* mean luminance: surface i contributes (mean_i - background) prod_b Phi(-e_b / sigma)
  (exact for one straight boundary; a product at corners, exact when the means are equal);
* texture: in the node's coordinates (x along m_x = m.e_x, s along m_s = m.e_s) the visible
  part of the line of constant x is s < -(e + m_x x) / m_s, and the pre-filter of the node
  integrates exp(i kappa delta) Phi(A + B delta) over delta ~ N(0, s^2) in closed form:
  Phi of a complex argument through the Faddeeva function (Weideman's rational
  approximation, 16 terms, |error| < 2e-7). The lines of constant x turn towards the pole
  (m_s -> m_s - m_x x tan beta0) and converge on it, so the density along them is
  (1 - s tan beta0): Phi(u) + m_s tan(beta0) sigma^2 phi(u) / D. A boundary along the
  stripes (m_s = 0: the plane's own horizon, the floor-wall edge for horizontal wall
  stripes) becomes a hard cut of the node's pre-filter, one across them (m_x = 0) a smooth
  factor. With several boundaries the nearest one is applied in this form and the others
  as real factors.

Known limit: within a few sigma of a stripe vanishing point (the pole a) the lines of
constant psi fan out from one point and the marginal in x is no longer Gaussian (there are
no lines beyond |x| = asin(cos beta0)); the fan is not grey (for an axis on the vanishing
point the average is cos(phi0) exp(-G) / 2), so errors reach several % there (docs/vision.md).

Surfaces and textures the method does not cover (a cylinder's components with k_v != 0:
horizontal stripes, noise on a cylinder wall) are left to the ray-sampled ring rule
(guf.vision.render.rings; :func:`supported`, :meth:`StripeRule.covers`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.polynomial.hermite import hermgauss

from dataclasses import dataclass

from guf.vision.render.special import (FADDEEVA_A, FADDEEVA_L, INV_SQRT2PI, SQRT2, erfc_np, fexp, fexp_np, fsincos,
                                       fsincos_np, norm_cdf, norm_cdf_np, wofz, wofz_np)
from guf.vision.scene import KIND_PLANE, SceneArrays

#: coarse rule (most receptors): Gauss-Hermite nodes of the sigma1 part and the pre-filter share f = s / sigma
DEFAULT_NODES = 8
DEFAULT_PREFILTER_FRACTION = 0.7
#: dense rule (strongly non-linear phase: near a horizon or a stripe pole): uniform nodes, pre-filter in cells
DENSE_NODES = 49
DENSE_PREFILTER_CELLS = 1.5
DENSE_EXTENT_SIGMA = 4.5
#: a component uses the dense rule where s_coarse (|phi''/phi'| + sigma / cos^2 beta0) at the axis exceeds this
HARD_RATIO = 0.12
#: ... and where the lowest angular frequency in the acceptance, times sigma, is below this
HARD_KAPPA = 3.0
#: a component whose lowest angular frequency times sigma exceeds this is grey (exp(-GREY^2/2) < 4e-6)
GREY_KAPPA = 5.0
#: boundaries farther than this many sigma from the receptor axis are ignored (Phi(-5) = 3e-7)
EXTENT_SIGMA = 5.0
#: per-node pre-filter factors below exp(-SKIP_EXPONENT) are skipped (grey)
SKIP_EXPONENT = 11.0
#: the complex Phi(z) is 1 (0) to 1e-8 for Re z > 6 (< -6)
PHI_CUT = 6.0
#: a node whose pre-filtered boundary argument exceeds this (real part) ignores the boundary (below -: invisible)
BOUND_CUT = 8.0
#: the quadratic phase term is limited so that its spurious stationary point lies >= CLAMP pre-filter widths away
CLAMP = 5.0
#: weight of the first-order turn of the lines of constant x towards the pole, seen by a boundary (1: derived)
TILT = 1.0
#: components of receptors with a boundary within EXTENT_SIGMA use the dense rule
EDGE_DENSE = False


def node_rule(sigma: float, n_nodes: int = DEFAULT_NODES, prefilter_fraction: float = DEFAULT_PREFILTER_FRACTION):
    """(sin x_k, cos x_k, x_k, w_k, s): Gauss-Hermite nodes of N(0, sigma1^2), sigma1^2 = sigma^2 - s^2."""
    s = prefilter_fraction * sigma
    s1 = math.sqrt(sigma * sigma - s * s)
    t, w = hermgauss(int(n_nodes))
    x = math.sqrt(2.0) * s1 * t
    return np.sin(x), np.cos(x), x, w / math.sqrt(math.pi), s


def dense_rule(sigma: float, n_nodes: int = DENSE_NODES, extent_sigma: float = DENSE_EXTENT_SIGMA,
               prefilter_cells: float = DENSE_PREFILTER_CELLS):
    """(sin x_k, cos x_k, x_k, w_k, s): a uniform grid over +-extent of N(0, sigma'^2), each node pre-filtered
    by s = prefilter_cells x the spacing, sigma'^2 = sigma^2 - s^2 (trapezoid rule of a smooth integrand)."""
    h = 2.0 * extent_sigma * sigma / (n_nodes - 1)
    s = prefilter_cells * h
    s1 = math.sqrt(sigma * sigma - s * s)
    x = np.linspace(-extent_sigma * s1, extent_sigma * s1, n_nodes)
    w = np.exp(-0.5 * (x / s1) ** 2)
    return np.sin(x), np.cos(x), x, w / w.sum(), s


def supported(sc: SceneArrays) -> bool:
    """True if every component is on a plane or is a cylinder's vertical stripe (k_v = 0)."""
    for i in range(sc.kind.size):
        if sc.kind[i] != KIND_PLANE:
            if np.any(sc.comp[sc.comp_start[i]:sc.comp_start[i + 1], 1] != 0.0):
                return False
    return True


def boundary_pairs(sc: SceneArrays) -> np.ndarray:
    """(S, S+1) int: 1 where surface j (column S: the horizon) bounds surface i's visible region.

    An antiparallel plane's edge is the horizon itself (skipped); cylinders have no horizon."""
    S = sc.kind.size
    out = np.zeros((S, S + 1), np.int64)
    for i in range(S):
        for j in range(S):
            if j != i and not (sc.kind[i] == KIND_PLANE and sc.kind[j] == KIND_PLANE
                               and sc.geom[i, 0:3] @ sc.geom[j, 0:3] < -1 + 1e-12):
                out[i, j] = 1
        out[i, S] = 1 if sc.kind[i] == KIND_PLANE else 0
    return out


@dataclass(frozen=True, eq=False)
class StripeRule:
    """The stripe-exact rule of an eye: its two node rules (coarse, dense: arrays (sin x_k, cos x_k, x_k, w_k)
    and the pre-filter width s, rad), its acceptance sigma (rad) and its receptor axes axes_E (n, 3), eye
    frame. Parameters only: the scene is an argument of :meth:`render`."""

    coarse: tuple
    dense: tuple
    sigma: float
    axes_E: np.ndarray

    @classmethod
    def of(cls, eye, n_nodes: int = DEFAULT_NODES, prefilter_fraction: float = DEFAULT_PREFILTER_FRACTION,
           dense_nodes: int = DENSE_NODES) -> "StripeRule":
        """The rule of ``eye`` (guf.vision.eye.Eye): n_nodes coarse Gauss-Hermite nodes with the pre-filter
        share prefilter_fraction, dense_nodes uniform nodes where the phase is strongly non-linear."""
        sigma = eye.sigma_rad
        c = node_rule(sigma, n_nodes, prefilter_fraction)
        d = dense_rule(sigma, dense_nodes)
        return cls(tuple(np.ascontiguousarray(a) for a in c[:4]) + (c[4],),
                   tuple(np.ascontiguousarray(a) for a in d[:4]) + (d[4],), sigma, eye.directions_E)

    @staticmethod
    def covers(scene: SceneArrays, pose=None) -> bool:
        """True if the rule integrates every component of ``scene`` (:func:`supported`), from any pose
        (p_W (3,) mm, R_WE (3, 3)); accurate on one surface except near a stripe vanishing point, and to
        0.2-1 % at edges and horizons (docs/vision.md)."""
        return supported(scene)

    def kernel_args(self, scene: SceneArrays, pairs: np.ndarray | None = None) -> tuple:
        """The arguments of :func:`render_stripe_kernel` between p_W and out: the scene's arrays, its
        boundary pairs (default :func:`boundary_pairs`), the node rules and the method's constants."""
        a = scene
        return ((a.kind, a.geom, a.mean, a.comp_start, a.comp, a.background,
                 boundary_pairs(a) if pairs is None else pairs)
                + tuple(self.coarse) + tuple(self.dense) + (self.sigma, HARD_RATIO, EDGE_DENSE, FADDEEVA_L, FADDEEVA_A))

    def render(self, scene: SceneArrays, p_W_mm, R_WE, out: np.ndarray, pairs: np.ndarray | None = None) -> np.ndarray:
        """Receptor values (n,) into out by the compiled kernel: the eye at p_W_mm (3,) mm (world, contiguous
        float) with eye-to-world rotation R_WE (3, 3); pairs: the scene's boundary_pairs if known."""
        return render_stripe_kernel(self.axes_E, R_WE, p_W_mm, *self.kernel_args(scene, pairs), out)

    def render_reference(self, scene: SceneArrays, p_W_mm, R_WE) -> np.ndarray:
        """Receptor values (n,): the numpy twin of :meth:`render`."""
        return render_stripe_reference(self, self.axes_E, scene, p_W_mm, R_WE)


# --------------------------------------------------------------------------
# numpy reference (vectorised over receptors)
# --------------------------------------------------------------------------
def _damped_phi_np(Ec, pref, z, c):
    """pref exp(-Ec) (Phi(z) + c phi(z)) for complex arrays, stable where Im z is large."""
    out = np.where(np.real(z) > PHI_CUT, pref * np.exp(-Ec), 0j)
    mid = np.abs(np.real(z)) <= PHI_CUT
    if np.any(mid):
        zm, Em, pm, cm = z[mid], Ec[mid], pref[mid], c[mid]
        ex = np.exp(-Em - 0.5 * zm * zm)
        pos = np.real(zm) >= 0
        wz = wofz_np(np.where(pos, 1j, -1j) * zm / SQRT2)
        out[mid] = pm * (np.where(pos, np.exp(-Em) - 0.5 * ex * wz, 0.5 * ex * wz) + cm * INV_SQRT2PI * ex)
    return out


def _inverse_distance_np(sc, i, p, d):
    """w_i(d) = 1 / distance along d (m,) (negative: not hit) and its gradient (m, 3), directions d (m, 3)."""
    g = sc.geom[i]
    m = d.shape[0]
    if sc.kind[i] == KIND_PLANE:
        n = g[0:3]
        gap = n @ p - g[3]
        return -(d @ n) / gap, np.broadcast_to(-n / gap, (m, 3))
    ox, oy = p[0] - g[0], p[1] - g[1]
    c0 = ox * ox + oy * oy - g[2] * g[2]
    rho = np.hypot(d[:, 0], d[:, 1])
    ok = rho > 1e-300
    rs = np.where(ok, rho, 1.0)
    ux = np.where(ok, d[:, 0] / rs, 1.0)
    uy = np.where(ok, d[:, 1] / rs, 0.0)
    b = ox * ux + oy * uy
    sq = np.sqrt(np.maximum(b * b - c0, 0.0))
    t = -b + sq
    den = t * sq
    return rho / t, np.c_[(ox + t * ux) / den, (oy + t * uy) / den, np.zeros(m)]


def _node_sum_np(rule, plane, geo, bnd, sigma):
    """sum_k w_k Re[pre-filter x boundary factor x exp(i phi_k)] (n,) for one component and one rule.

    geo: plane (cb, X0, Y0, G, phi0) or cylinder (cb, ux0, uy0, ox, oy, c0, KR, ph); bnd: (E (nb, n) with
    -inf for inactive, MX, MS (nb, n), near (n) int, has (n) bool)."""
    sx, cx, xk, wk, s = rule
    s2 = s * s
    cb = geo[0]
    inv_cb = 1.0 / cb
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sD = sx[None, :] * inv_cb[:, None]
        ok = sD * sD < 1.0
        cD = np.sqrt(np.where(ok, 1.0 - sD * sD, 1.0))
        J = cx[None, :] * inv_cb[:, None] / cD
        Jp = sx[None, :] * (1.0 - cb * cb)[:, None] * (inv_cb[:, None] / cD) ** 3
        if plane:
            _, X0, Y0, G, phi0 = geo
            den = Y0[:, None] * cD - X0[:, None] * sD
            ok &= den > 0
            T = (X0[:, None] * cD + Y0[:, None] * sD) / np.where(ok, den, 1.0)
            sec = 1.0 + T * T
            phi = phi0 + G * T
            kap = G * sec * J
            phi2 = G * sec * (2.0 * T * J * J + Jp)
        else:
            _, ux0, uy0, ox, oy, c0, KR, ph = geo
            ux = ux0[:, None] * cD - uy0[:, None] * sD
            uy = uy0[:, None] * cD + ux0[:, None] * sD
            b = ox * ux + oy * uy
            bp = oy * ux - ox * uy
            sq = np.sqrt(np.maximum(b * b - c0, 0.0))
            t = -b + sq
            phi = KR * np.arctan2(oy + t * uy, ox + t * ux) + ph
            th1 = t / sq
            th2 = -bp * t * (sq + b) / (sq * sq * sq)
            kap = KR * th1 * J
            phi2 = KR * (th2 * J * J + th1 * Jp)
        lim = np.abs(kap) * s / CLAMP
        B = np.minimum(np.maximum(s2 * phi2, -lim), lim)
        inv = 1.0 / (1.0 + B * B)
        E = 0.5 * kap * kap * s2
        ReE = E * inv
        ok &= ReE <= SKIP_EXPONENT
        B, inv, E, ReE, phi, kap = (np.where(ok, a, 0.0) for a in (B, inv, E, ReE, phi, kap))
        inv = np.where(ok, inv, 1.0)
        rr = np.sqrt(1.0 + B * B)
        qq = np.sqrt(2.0 * (rr + 1.0))
        sn, cs = fsincos_np(phi - E * B * inv)
        val = fexp_np(-ReE) * (0.5 * qq * cs - B / qq * sn) / rr
    Eb, MX, MS, near, has, tb = bnd
    live = np.zeros(B.shape, bool)
    for ib in range(Eb.shape[0]):
        act = np.isfinite(Eb[ib])
        if not np.any(act):
            continue
        mx = MX[ib][:, None]
        ms = MS[ib][:, None] - mx * xk[None, :] * tb[:, None] * TILT
        with np.errstate(divide="ignore", invalid="ignore"):
            Ar = -(np.where(act, Eb[ib], 0.0)[:, None] + mx * xk[None, :]) / np.sqrt(ms * ms * sigma * sigma + mx * mx * s2)
        ok &= ~(act[:, None] & (Ar < -BOUND_CUT))
        live |= act[:, None] & (Ar <= BOUND_CUT)
    has = np.any(live, axis=1) & has
    if np.any(live):
        pref = 1.0 / np.sqrt(1.0 - 1j * B)
        Ec = ReE + 1j * E * B * inv
        mu = kap * s2 * inv * (-B + 1j)
        v = s2 * inv * (1.0 + 1j * B)
        cf = pref * np.exp(-Ec)
        rf = np.ones(B.shape)
        for ib in range(Eb.shape[0]):
            act = np.isfinite(Eb[ib])
            if not np.any(act):
                continue
            e = np.where(act, Eb[ib], 0.0)[:, None]
            mx = MX[ib][:, None]
            ms = MS[ib][:, None] - mx * xk[None, :] * tb[:, None] * TILT  # the line of constant x turns towards the pole
            a0 = -(e + mx * xk[None, :])
            with np.errstate(divide="ignore", invalid="ignore"):
                act2 = act[:, None] & (a0 / np.sqrt(ms * ms * sigma * sigma + mx * mx * s2) <= BOUND_CUT)
            isn = ((near == ib)[:, None] & act2)
            sk = tb[:, None] * ms * sigma * sigma  # the lines of constant x converge: density (1 - s tan beta0) along them
            if np.any(isn):
                den = np.sqrt(ms * ms * sigma * sigma + mx * mx * v)
                z = (a0 - mx * mu) / den
                cf = np.where(isn, _damped_phi_np(Ec, pref, np.where(isn, z, 2 * PHI_CUT), sk / den), cf)
            oth = act2 & ~isn
            if np.any(oth):
                Dr = np.sqrt(ms * ms * sigma * sigma + mx * mx * s2)
                Ar = a0 / Dr
                rf = np.where(oth, rf * (norm_cdf_np(Ar) + sk / Dr * np.exp(-0.5 * Ar * Ar) * INV_SQRT2PI), rf)
        sn, cs = fsincos_np(phi)
        val = np.where(live, rf * (np.real(cf) * cs - np.imag(cf) * sn), val)
    return np.where(ok, val, 0.0) @ wk


def _kappa_np(sxk, cxk, plane, geo):
    """|dphi/dx| (n,) at the node x (sin sxk, cos cxk); inf where the node is invalid (beyond the horizon or pole)."""
    cb = geo[0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sD = sxk / cb
        ok = sD * sD < 1.0
        cD = np.sqrt(np.where(ok, 1.0 - sD * sD, 1.0))
        J = cxk / (cb * cD)
        if plane:
            _, X0, Y0, G, _ = geo
            den = Y0 * cD - X0 * sD
            ok &= den > 0
            T = (X0 * cD + Y0 * sD) / np.where(ok, den, 1.0)
            kap = np.abs(G * (1.0 + T * T) * J)
        else:
            _, ux0, uy0, ox, oy, c0, KR, _ = geo
            ux = ux0 * cD - uy0 * sD
            uy = uy0 * cD + ux0 * sD
            b = ox * ux + oy * uy
            sq = np.sqrt(np.maximum(b * b - c0, 0.0))
            kap = np.abs(KR * (-b + sq) / sq * J)
    return np.where(ok, kap, np.inf)


def render_stripe_reference(rules: StripeRule, dirs_E, sc: SceneArrays, p_W_mm, R_WE,
                            hard_ratio: float = HARD_RATIO, edge_dense: bool = EDGE_DENSE) -> np.ndarray:
    """Receptor values (n,): the numpy twin of :func:`render_stripe_kernel`."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _render_stripe_reference(rules, dirs_E, sc, p_W_mm, R_WE, hard_ratio, edge_dense)


def _render_stripe_reference(rules, dirs_E, sc, p_W_mm, R_WE, hard_ratio, edge_dense):
    sigma = rules.sigma
    p = np.asarray(p_W_mm, float)
    D = np.asarray(dirs_E, float) @ np.asarray(R_WE, float).T
    n = D.shape[0]
    S = sc.kind.size
    pairs = boundary_pairs(sc)
    W = np.empty((S, n))
    GW = np.empty((S, n, 3))
    for i in range(S):
        W[i], GW[i] = _inverse_distance_np(sc, i, p, D)
    out = np.full(n, sc.background)
    lim = EXTENT_SIGMA * sigma
    s_c = rules.coarse[4]
    for i in range(S):
        Es, Ms = [], []
        for j in range(S + 1):
            if not pairs[i, j]:
                continue
            F, gF = (W[j] - W[i], GW[j] - GW[i]) if j < S else (-W[i], -GW[i])
            gp = gF - np.einsum("ij,ij->i", gF, D)[:, None] * D
            gn = np.linalg.norm(gp, axis=1)
            pos = gn > 1e-300
            gs = np.where(pos, gn, 1.0)
            Es.append(np.where(pos, F / gs, np.where(F > 0, np.inf, -np.inf)))
            Ms.append(np.where(pos[:, None], gp / gs[:, None], 0.0))
        Eb = np.array(Es).reshape(-1, n)
        Mb = np.array(Ms).reshape(-1, n, 3)
        visible = np.all(Eb <= lim, axis=0)
        Eb = np.where(visible[None, :] & (Eb >= -lim), Eb, -np.inf)
        act = np.isfinite(Eb)
        P = np.where(visible, np.prod(np.where(act, 0.5 * erfc_np(np.where(act, Eb, 0.0) / (sigma * SQRT2)), 1.0), axis=0), 0.0)
        out += (sc.mean[i] - sc.background) * P
        near = np.argmin(np.where(act, np.abs(Eb), np.inf), axis=0) if Eb.shape[0] else np.zeros(n, np.int64)
        has = np.any(act, axis=0)
        g = sc.geom[i]
        for jc in range(sc.comp_start[i], sc.comp_start[i + 1]):
            ku, kv, amp, ph = sc.comp[jc]
            if sc.kind[i] == KIND_PLANE:
                nrm = g[0:3]
                k3 = ku * g[4:7] + kv * g[7:10]
                kn = math.sqrt(k3 @ k3)
                if kn == 0.0:
                    out += amp * math.cos(ph) * P
                    continue
                kh = k3 / kn
                a = np.cross(nrm, kh)
                X0, Y0, Z0 = D @ kh, -(D @ nrm), D @ a
                cb = np.maximum(np.sqrt(X0 * X0 + Y0 * Y0), 1e-12)
                ex = (Y0[:, None] * kh + X0[:, None] * nrm) / cb[:, None]
                es = (a[None, :] - Z0[:, None] * D) / cb[:, None]
                geo = (cb, X0, Y0, (nrm @ p - g[3]) * kn, k3 @ p + ph)
                tb = Z0 / cb
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = np.where(Y0 > 0, 2.0 * np.abs(X0 / np.where(Y0 > 0, Y0, 1.0)) / cb, np.inf)
            else:
                ox, oy = p[0] - g[0], p[1] - g[1]
                c0 = ox * ox + oy * oy - g[2] * g[2]
                cb = np.maximum(np.hypot(D[:, 0], D[:, 1]), 1e-12)
                ux0, uy0 = D[:, 0] / cb, D[:, 1] / cb
                ex = np.c_[-uy0, ux0, np.zeros(n)]
                es = (np.array([0.0, 0.0, 1.0])[None, :] - D[:, 2:3] * D) / cb[:, None]
                geo = (cb, ux0, uy0, ox, oy, c0, ku * g[2], ph)
                tb = D[:, 2] / cb
                b = ox * ux0 + oy * uy0
                bp = oy * ux0 - ox * uy0
                sq = np.sqrt(np.maximum(b * b - c0, 0.0))
                ratio = np.abs(bp * (sq + b) / (sq * sq)) / cb
            ratio = s_c * (ratio + sigma / (cb * cb))
            MX = np.einsum("bij,ij->bi", Mb, ex)
            MS = np.einsum("bij,ij->bi", Mb, es)
            bnd = (Eb, MX, MS, near, has, tb)
            pl = sc.kind[i] == KIND_PLANE
            sxc, cxc = rules.coarse[0], rules.coarse[1]
            kmin = np.minimum(np.minimum(_kappa_np(sxc[0], cxc[0], pl, geo), _kappa_np(sxc[-1], cxc[-1], pl, geo)),
                              _kappa_np(0.0, 1.0, pl, geo))
            live = visible & (kmin * sigma <= GREY_KAPPA)
            hard = live & (((ratio > hard_ratio) & (kmin * sigma < HARD_KAPPA)) | (edge_dense & has))
            easy = live & ~hard
            val = np.zeros(n)
            if np.any(easy):
                val = np.where(easy, _node_sum_np(rules.coarse, sc.kind[i] == KIND_PLANE, geo, bnd, sigma), val)
            if np.any(hard):
                val = np.where(hard, _node_sum_np(rules.dense, sc.kind[i] == KIND_PLANE, geo, bnd, sigma), val)
            out += amp * val
    return out


# --------------------------------------------------------------------------
# compiled kernel (the scalar twin of the reference above)
# --------------------------------------------------------------------------
@njit(cache=True)
def _damped_phi(Ec, pref, z, c, fl, fa):
    """pref exp(-Ec) (Phi(z) + c phi(z)), stable where Im z is large."""
    if z.real > PHI_CUT:
        return pref * np.exp(-Ec)
    if z.real < -PHI_CUT:
        return 0j
    ex = np.exp(-Ec - 0.5 * z * z)
    if z.real >= 0:
        return pref * (np.exp(-Ec) - 0.5 * ex * wofz(1j * z / SQRT2, fl, fa) + c * INV_SQRT2PI * ex)
    return pref * (0.5 * ex * wofz(-1j * z / SQRT2, fl, fa) + c * INV_SQRT2PI * ex)


@njit(cache=True)
def _node_sum(sx, cx, xk, wk, s, sigma, plane, cb, X0, Y0, G, phi0, ux0, uy0, ox, oy, c0, KR, ph,
              nb, be, bmx, bms, near, tb, fl, fa):
    """sum_k w_k Re[pre-filter x boundary factor x exp(i phi_k)] for one receptor, component and rule."""
    s2 = s * s
    inv_cb = 1.0 / cb
    acc = 0.0
    for k in range(sx.shape[0]):
        sD = sx[k] * inv_cb
        if sD * sD >= 1.0:
            continue
        cD = math.sqrt(1.0 - sD * sD)
        J = cx[k] * inv_cb / cD
        q3 = inv_cb / cD
        Jp = sx[k] * (1.0 - cb * cb) * q3 * q3 * q3
        if plane:
            den = Y0 * cD - X0 * sD
            if not den > 0.0:
                continue
            T = (X0 * cD + Y0 * sD) / den
            sec = 1.0 + T * T
            phi = phi0 + G * T
            kap = G * sec * J
            phi2 = G * sec * (2.0 * T * J * J + Jp)
        else:
            ux = ux0 * cD - uy0 * sD
            uy = uy0 * cD + ux0 * sD
            b = ox * ux + oy * uy
            bp = oy * ux - ox * uy
            sq = math.sqrt(max(b * b - c0, 0.0))
            t = -b + sq
            phi = KR * math.atan2(oy + t * uy, ox + t * ux) + ph
            th1 = t / sq
            th2 = -bp * t * (sq + b) / (sq * sq * sq)
            kap = KR * th1 * J
            phi2 = KR * (th2 * J * J + th1 * Jp)
        lim = abs(kap) * s / CLAMP
        B = min(max(s2 * phi2, -lim), lim)
        inv = 1.0 / (1.0 + B * B)
        E = 0.5 * kap * kap * s2
        ReE = E * inv
        if not ReE <= SKIP_EXPONENT:
            continue
        # boundaries this node does not reach act as 1; one it lies beyond makes it 0
        live = 0
        dead = False
        for ib in range(nb):
            mx = bmx[ib]
            ms = bms[ib] - mx * xk[k] * tb * TILT
            Ar = -(be[ib] + mx * xk[k]) / math.sqrt(ms * ms * sigma * sigma + mx * mx * s2)
            if Ar < -BOUND_CUT:
                dead = True
            elif Ar <= BOUND_CUT:
                live += 1
        if dead:
            continue
        if live == 0:
            # Re[(1 - iB)^-1/2 exp(-E (1 + iB) / (1 + B^2)) exp(i phi)], (1 - iB)^-1/2 = (1 + iB)^1/2 / r
            rr = math.sqrt(1.0 + B * B)
            qq = math.sqrt(2.0 * (rr + 1.0))
            sn, cs = fsincos(phi - E * B * inv)
            acc += wk[k] * fexp(-ReE) * (0.5 * qq * cs - B / qq * sn) / rr
            continue
        pref = 1.0 / np.sqrt(1.0 - 1j * B)
        Ec = ReE + 1j * (E * B * inv)
        cf = pref * np.exp(-Ec)
        rf = 1.0
        for ib in range(nb):
            mx = bmx[ib]
            ms = bms[ib] - mx * xk[k] * tb * TILT
            a0 = -(be[ib] + mx * xk[k])
            if a0 / math.sqrt(ms * ms * sigma * sigma + mx * mx * s2) > BOUND_CUT:
                continue
            sk = tb * ms * sigma * sigma
            if ib == near:
                mu = kap * s2 * inv * (-B + 1j)
                v = s2 * inv * (1.0 + 1j * B)
                den = np.sqrt(ms * ms * sigma * sigma + mx * mx * v)
                z = (a0 - mx * mu) / den
                cf = _damped_phi(Ec, pref, z, sk / den, fl, fa)
            else:
                Dr = math.sqrt(ms * ms * sigma * sigma + mx * mx * s2)
                Ar = a0 / Dr
                rf *= norm_cdf(Ar) + sk / Dr * math.exp(-0.5 * Ar * Ar) * INV_SQRT2PI
        sn, cs = fsincos(phi)
        acc += wk[k] * rf * (cf.real * cs - cf.imag * sn)
    return acc


@njit(cache=True)
def _kappa(sxk, cxk, plane, cb, X0, Y0, G, ux0, uy0, ox, oy, c0, KR):
    """|dphi/dx| at the node x (sin sxk, cos cxk); inf where the node is invalid."""
    sD = sxk / cb
    if sD * sD >= 1.0:
        return np.inf
    cD = math.sqrt(1.0 - sD * sD)
    J = cxk / (cb * cD)
    if plane:
        den = Y0 * cD - X0 * sD
        if not den > 0.0:
            return np.inf
        T = (X0 * cD + Y0 * sD) / den
        return abs(G * (1.0 + T * T) * J)
    ux = ux0 * cD - uy0 * sD
    uy = uy0 * cD + ux0 * sD
    b = ox * ux + oy * uy
    sq = math.sqrt(max(b * b - c0, 0.0))
    return abs(KR * (-b + sq) / sq * J)


@njit(cache=True)
def render_stripe_kernel(dirs_E, R_WE, p_W, kind, geom, mean, cstart, comp, background, pairs,
                         c_sx, c_cx, c_xk, c_wk, c_s, d_sx, d_cx, d_xk, d_wk, d_s, sigma,
                         hard_ratio, edge_dense, fl, fa, out):
    """Receptor values into out (n,); dirs_E (n, 3) eye-frame axes, R_WE (3, 3), p_W (3,) mm, scene arrays
    as SceneArrays, pairs from boundary_pairs, the coarse (c_*) and dense (d_*) node rules, sigma (rad)."""
    n = dirs_E.shape[0]
    S = kind.shape[0]
    C = comp.shape[0]
    px, py, pz = p_W[0], p_W[1], p_W[2]
    # per frame: plane gaps, component frames
    gap = np.zeros(S)
    kh = np.zeros((C, 3))
    ka = np.zeros((C, 3))
    kG = np.zeros(C)
    kphi0 = np.zeros(C)
    for i in range(S):
        if kind[i] == 0:
            gap[i] = px * geom[i, 0] + py * geom[i, 1] + pz * geom[i, 2] - geom[i, 3]
            for jc in range(cstart[i], cstart[i + 1]):
                k3x = comp[jc, 0] * geom[i, 4] + comp[jc, 1] * geom[i, 7]
                k3y = comp[jc, 0] * geom[i, 5] + comp[jc, 1] * geom[i, 8]
                k3z = comp[jc, 0] * geom[i, 6] + comp[jc, 1] * geom[i, 9]
                kn = math.sqrt(k3x * k3x + k3y * k3y + k3z * k3z)
                kG[jc] = gap[i] * kn
                kphi0[jc] = k3x * px + k3y * py + k3z * pz + comp[jc, 3]
                if kn > 0.0:
                    hx, hy, hz = k3x / kn, k3y / kn, k3z / kn
                    kh[jc, 0], kh[jc, 1], kh[jc, 2] = hx, hy, hz
                    nx, ny, nz = geom[i, 0], geom[i, 1], geom[i, 2]
                    ka[jc, 0] = ny * hz - nz * hy
                    ka[jc, 1] = nz * hx - nx * hz
                    ka[jc, 2] = nx * hy - ny * hx
    W = np.zeros(S)
    GW = np.zeros((S, 3))
    be = np.zeros(S + 1)
    bm = np.zeros((S + 1, 3))
    bmx = np.zeros(S + 1)
    bms = np.zeros(S + 1)
    lim = EXTENT_SIGMA * sigma
    s_c = c_s
    for r in range(n):
        ex_, ey_, ez_ = dirs_E[r, 0], dirs_E[r, 1], dirs_E[r, 2]
        dx = R_WE[0, 0] * ex_ + R_WE[0, 1] * ey_ + R_WE[0, 2] * ez_
        dy = R_WE[1, 0] * ex_ + R_WE[1, 1] * ey_ + R_WE[1, 2] * ez_
        dz = R_WE[2, 0] * ex_ + R_WE[2, 1] * ey_ + R_WE[2, 2] * ez_
        for i in range(S):
            if kind[i] == 0:
                W[i] = -(dx * geom[i, 0] + dy * geom[i, 1] + dz * geom[i, 2]) / gap[i]
                GW[i, 0] = -geom[i, 0] / gap[i]
                GW[i, 1] = -geom[i, 1] / gap[i]
                GW[i, 2] = -geom[i, 2] / gap[i]
            else:
                ox = px - geom[i, 0]
                oy = py - geom[i, 1]
                c0 = ox * ox + oy * oy - geom[i, 2] * geom[i, 2]
                rho = math.hypot(dx, dy)
                if rho > 1e-300:
                    ux, uy = dx / rho, dy / rho
                else:
                    ux, uy = 1.0, 0.0
                b = ox * ux + oy * uy
                sq = math.sqrt(max(b * b - c0, 0.0))
                t = -b + sq
                W[i] = rho / t
                den = t * sq
                GW[i, 0] = (ox + t * ux) / den
                GW[i, 1] = (oy + t * uy) / den
                GW[i, 2] = 0.0
        acc = background
        for i in range(S):
            nb = 0
            visible = True
            for j in range(S + 1):
                if pairs[i, j] == 0:
                    continue
                if j < S:
                    F = W[j] - W[i]
                    gx, gy, gz = GW[j, 0] - GW[i, 0], GW[j, 1] - GW[i, 1], GW[j, 2] - GW[i, 2]
                else:
                    F = -W[i]
                    gx, gy, gz = -GW[i, 0], -GW[i, 1], -GW[i, 2]
                gd = gx * dx + gy * dy + gz * dz
                gx -= gd * dx
                gy -= gd * dy
                gz -= gd * dz
                gn = math.sqrt(gx * gx + gy * gy + gz * gz)
                if gn > 1e-300:
                    e = F / gn
                else:
                    e = np.inf if F > 0 else -np.inf
                if e > lim:
                    visible = False
                    break
                if e >= -lim:
                    be[nb] = e
                    bm[nb, 0], bm[nb, 1], bm[nb, 2] = gx / gn, gy / gn, gz / gn
                    nb += 1
            if not visible:
                continue
            P = 1.0
            near = -1
            best = np.inf
            for b_ in range(nb):
                P *= 0.5 * math.erfc(be[b_] / (sigma * SQRT2))
                if abs(be[b_]) < best:
                    best = abs(be[b_])
                    near = b_
            acc += (mean[i] - background) * P
            plane = kind[i] == 0
            for jc in range(cstart[i], cstart[i + 1]):
                amp = comp[jc, 2]
                ph = comp[jc, 3]
                X0 = Y0 = G = phi0 = ux0 = uy0 = ox = oy = c0 = KR = 0.0
                if plane:
                    if kG[jc] == 0.0 and kh[jc, 0] == 0.0 and kh[jc, 1] == 0.0 and kh[jc, 2] == 0.0:
                        acc += amp * math.cos(ph) * P
                        continue
                    hx, hy, hz = kh[jc, 0], kh[jc, 1], kh[jc, 2]
                    ax, ay, az = ka[jc, 0], ka[jc, 1], ka[jc, 2]
                    nx, ny, nz = geom[i, 0], geom[i, 1], geom[i, 2]
                    X0 = hx * dx + hy * dy + hz * dz
                    Y0 = -(nx * dx + ny * dy + nz * dz)
                    Z0 = ax * dx + ay * dy + az * dz
                    cb = max(math.sqrt(X0 * X0 + Y0 * Y0), 1e-12)
                    exx, exy, exz = (Y0 * hx + X0 * nx) / cb, (Y0 * hy + X0 * ny) / cb, (Y0 * hz + X0 * nz) / cb
                    esx, esy, esz = (ax - Z0 * dx) / cb, (ay - Z0 * dy) / cb, (az - Z0 * dz) / cb
                    G = kG[jc]
                    phi0 = kphi0[jc]
                    tb = Z0 / cb
                    ratio = 2.0 * abs(X0 / Y0) / cb if Y0 > 0 else np.inf
                else:
                    ox = px - geom[i, 0]
                    oy = py - geom[i, 1]
                    c0 = ox * ox + oy * oy - geom[i, 2] * geom[i, 2]
                    cb = max(math.hypot(dx, dy), 1e-12)
                    ux0, uy0 = dx / cb, dy / cb
                    exx, exy, exz = -uy0, ux0, 0.0
                    esx, esy, esz = (0.0 - dz * dx) / cb, (0.0 - dz * dy) / cb, (1.0 - dz * dz) / cb
                    KR = comp[jc, 0] * geom[i, 2]
                    tb = dz / cb
                    b = ox * ux0 + oy * uy0
                    bp = oy * ux0 - ox * uy0
                    sq = math.sqrt(max(b * b - c0, 0.0))
                    ratio = abs(bp * (sq + b) / (sq * sq)) / cb
                ratio = s_c * (ratio + sigma / (cb * cb))
                for b_ in range(nb):
                    bmx[b_] = bm[b_, 0] * exx + bm[b_, 1] * exy + bm[b_, 2] * exz
                    bms[b_] = bm[b_, 0] * esx + bm[b_, 1] * esy + bm[b_, 2] * esz
                nc = c_sx.shape[0]
                kmin = min(min(_kappa(c_sx[0], c_cx[0], plane, cb, X0, Y0, G, ux0, uy0, ox, oy, c0, KR),
                               _kappa(c_sx[nc - 1], c_cx[nc - 1], plane, cb, X0, Y0, G, ux0, uy0, ox, oy, c0, KR)),
                           _kappa(0.0, 1.0, plane, cb, X0, Y0, G, ux0, uy0, ox, oy, c0, KR))
                if not kmin * sigma <= GREY_KAPPA:
                    continue  # grey over the whole acceptance
                if (ratio > hard_ratio and kmin * sigma < HARD_KAPPA) or (edge_dense and nb > 0):
                    val = _node_sum(d_sx, d_cx, d_xk, d_wk, d_s, sigma, plane, cb, X0, Y0, G, phi0, ux0, uy0,
                                    ox, oy, c0, KR, ph, nb, be, bmx, bms, near, tb, fl, fa)
                else:
                    val = _node_sum(c_sx, c_cx, c_xk, c_wk, c_s, sigma, plane, cb, X0, Y0, G, phi0, ux0, uy0,
                                    ox, oy, c0, KR, ph, nb, be, bmx, bms, near, tb, fl, fa)
                acc += amp * val
        out[r] = acc
    return out


@njit(cache=True)
def render_stripe_frames_kernel(dirs_E, R_WE, p_W, kind, geom, mean, cstart, comp, background, pairs,
                                c_sx, c_cx, c_xk, c_wk, c_s, d_sx, d_cx, d_xk, d_wk, d_s, sigma,
                                hard_ratio, edge_dense, fl, fa, out):
    """Many frames: p_W (f, 3), R_WE (f, 3, 3), out (f, n). For benchmarks."""
    for i in range(p_W.shape[0]):
        render_stripe_kernel(dirs_E, R_WE[i], p_W[i], kind, geom, mean, cstart, comp, background, pairs,
                             c_sx, c_cx, c_xk, c_wk, c_s, d_sx, d_cx, d_xk, d_wk, d_s, sigma,
                             hard_ratio, edge_dense, fl, fa, out[i])
    return out
