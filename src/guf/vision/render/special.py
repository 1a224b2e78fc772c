"""Special functions and helpers shared by the renderer's rules: compiled kernels and their numpy twins.

* The Faddeeva function w(z) = exp(-z^2) erfc(-iz), Im z >= 0, by Weideman's (1994) rational
  approximation (16 terms, |error| < 2e-7): :func:`wofz` (numba; the coefficients are passed in,
  :data:`FADDEEVA_L`, :data:`FADDEEVA_A`) and :func:`wofz_np`. It gives the Gaussian integral of a
  sinusoid cut by a straight edge (the stripe-exact and soft-edge rules).
* The standard normal CDF Phi: :func:`norm_cdf`, :func:`norm_cdf_np`; a vectorised math.erfc, :func:`erfc_np`.
* exp and (sin, cos) as polynomials, |relative error| < 1e-15: :func:`fexp`, :func:`fsincos` (numba,
  inlined) and their numpy twins :func:`fexp_np`, :func:`fsincos_np` (the same formulas, so that a
  kernel and its twin agree to rounding).
* The quadratic-phase Gaussian pre-filter of a surface sinusoid seen along a ray
  (:func:`quadratic_blur_terms`, numba, inlined; :func:`blur_terms_reference`, numpy), shared by the
  ring rule (guf.vision.render.rings) and the soft-edge rule (guf.vision.render.soft): for a Gaussian
  of variance s2 (rad^2) in the tangent plane, angular wave vector kappa and phase Hessian
  H = -(b kappa^T + kappa b^T) (b the surface normal projected perpendicular to the ray, over n.d) the
  blur is det(M)^-1/2 exp(-s2 kappa^T M^-1 kappa / 2), M = I - i s2 H; with aa = kappa.kappa,
  ab = kappa.b, bb = b.b: det M = A + iB, A = 1 + s2^2 (aa bb - ab^2), B = 2 s2 ab, and
  kappa^T M^-1 kappa = aa / det M, so the blurred sinusoid is
  exp(-g A) |det M|^-1/2 cos(phase + g B - atan(B / A) / 2), g = s2 aa / (2 |det M|^2).
* :func:`tangent_basis`: two unit vectors perpendicular to each receptor axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
INV_SQRTPI = 1.0 / math.sqrt(math.pi)
INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
#: terms of the Faddeeva approximation
FADDEEVA_TERMS = 16


# --------------------------------------------------------------------------
# Faddeeva function and the normal CDF
# --------------------------------------------------------------------------
def faddeeva_coefficients(N: int = FADDEEVA_TERMS):
    """Weideman (1994) rational approximation of w(z) = exp(-z^2) erfc(-iz), Im z >= 0: (L, a (N,))."""
    M = 2 * N
    k = np.arange(-M + 1, M)
    L = math.sqrt(N / math.sqrt(2.0))
    t = L * np.tan(k * np.pi / M / 2)
    f = np.r_[0.0, np.exp(-t**2) * (L**2 + t**2)]
    a = np.real(np.fft.fft(np.fft.fftshift(f))) / (2 * M)
    return L, np.ascontiguousarray(np.flipud(a[1:N + 1]))


#: the approximation's scale L and coefficients a (FADDEEVA_TERMS,), the fl, fa arguments of the kernels
FADDEEVA_L, FADDEEVA_A = faddeeva_coefficients()


@njit(cache=True)
def wofz(z, fl, fa):
    """Faddeeva w(z) of a complex z, Im z >= 0 (fl, fa: FADDEEVA_L, FADDEEVA_A)."""
    Z = (fl + 1j * z) / (fl - 1j * z)
    p = 0j
    for c in fa:
        p = p * Z + c
    return 2.0 * p / (fl - 1j * z) ** 2 + INV_SQRTPI / (fl - 1j * z)


def wofz_np(z):
    """Faddeeva w(z) of a complex array, Im z >= 0: the numpy twin of :func:`wofz`."""
    Z = (FADDEEVA_L + 1j * z) / (FADDEEVA_L - 1j * z)
    p = np.zeros_like(Z)
    for c in FADDEEVA_A:
        p = p * Z + c
    return 2.0 * p / (FADDEEVA_L - 1j * z) ** 2 + INV_SQRTPI / (FADDEEVA_L - 1j * z)


@njit(cache=True)
def norm_cdf(x):
    """Phi(x), the standard normal CDF of a real x."""
    return 0.5 * math.erfc(-x / SQRT2)


#: math.erfc over a real array (element by element, the same values as the compiled kernels' math.erfc)
erfc_np = np.vectorize(math.erfc, otypes=[float])


def norm_cdf_np(x):
    """Phi(x) (standard normal CDF) of a real array: the numpy twin of :func:`norm_cdf`."""
    return 0.5 * erfc_np(-np.asarray(x, float) / SQRT2)


# --------------------------------------------------------------------------
# fast exp and sin/cos (polynomials; the kernels and their twins use the same formulas)
# --------------------------------------------------------------------------
_LOG2E = 1.4426950408889634
_LN2 = 0.6931471805599453
_PIO2_1 = 1.57079632673412561417e+00  # pi/2 in three parts (fdlibm): k * part exact for |k| < 2^20
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 0.6366197723675814
_E2 = 1.0 / 2.0
_E3 = 1.0 / 6.0
_E4 = 1.0 / 24.0
_E5 = 1.0 / 120.0
_E6 = 1.0 / 720.0
_E7 = 1.0 / 5040.0
_E8 = 1.0 / 40320.0
_E9 = 1.0 / 362880.0
_E10 = 1.0 / 3628800.0
_E11 = 1.0 / 39916800.0
_S3 = -1.0 / 6.0
_S5 = 1.0 / 120.0
_S7 = -1.0 / 5040.0
_S9 = 1.0 / 362880.0
_S11 = -1.0 / 39916800.0
_S13 = 1.0 / 6227020800.0
_S15 = -1.0 / 1307674368000.0
_C2 = -1.0 / 2.0
_C4 = 1.0 / 24.0
_C6 = -1.0 / 720.0
_C8 = 1.0 / 40320.0
_C10 = -1.0 / 3628800.0
_C12 = 1.0 / 479001600.0
_C14 = -1.0 / 87178291200.0
_C16 = 1.0 / 20922789888000.0


def fexp_np(x):
    """exp(x) of a real array, |relative error| < 1e-15 (2^n x Taylor of 2^f, |f| <= 1/2)."""
    t = x * _LOG2E
    n = np.floor(t + 0.5)
    f = (t - n) * _LN2
    p = 1.0 + f * (1.0 + f * (_E2 + f * (_E3 + f * (_E4 + f * (_E5 + f * (_E6 + f * (_E7 + f * (_E8 + f * (_E9 + f * (_E10 + f * _E11))))))))))
    return np.ldexp(p, n.astype(np.int64))


def fsincos_np(x):
    """(sin x, cos x) of a real array, Cody-Waite reduction by pi/2 and Taylor polynomials on [-pi/4, pi/4]."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    sn = r * (1.0 + z * (_S3 + z * (_S5 + z * (_S7 + z * (_S9 + z * (_S11 + z * (_S13 + z * _S15)))))))
    cs = 1.0 + z * (_C2 + z * (_C4 + z * (_C6 + z * (_C8 + z * (_C10 + z * (_C12 + z * (_C14 + z * _C16)))))))
    q = k.astype(np.int64) & 3
    sin = np.where(q == 0, sn, np.where(q == 1, cs, np.where(q == 2, -sn, -cs)))
    cos = np.where(q == 0, cs, np.where(q == 1, -sn, np.where(q == 2, -cs, sn)))
    return sin, cos


@njit(cache=True, inline="always")
def fexp(x):
    """exp(x) of a real x: the scalar twin of :func:`fexp_np`."""
    t = x * _LOG2E
    n = np.floor(t + 0.5)
    f = (t - n) * _LN2
    p = 1.0 + f * (1.0 + f * (_E2 + f * (_E3 + f * (_E4 + f * (_E5 + f * (_E6 + f * (_E7 + f * (_E8 + f * (_E9 + f * (_E10 + f * _E11))))))))))
    return math.ldexp(p, int(n))


@njit(cache=True, inline="always")
def fsincos(x):
    """(sin x, cos x) of a real x: the scalar twin of :func:`fsincos_np`."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    sn = r * (1.0 + z * (_S3 + z * (_S5 + z * (_S7 + z * (_S9 + z * (_S11 + z * (_S13 + z * _S15)))))))
    cs = 1.0 + z * (_C2 + z * (_C4 + z * (_C6 + z * (_C8 + z * (_C10 + z * (_C12 + z * (_C14 + z * _C16)))))))
    q = int(k) & 3
    if q == 0:
        return sn, cs
    if q == 1:
        return cs, -sn
    if q == 2:
        return -sn, -cs
    return -cs, sn


# --------------------------------------------------------------------------
# the quadratic-phase pre-filter of a surface sinusoid (module docstring)
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def quadratic_blur_terms(kx, ky, kz, dx, dy, dz, nx, ny, nz, nd, bx, by, bz, bb, t, s2):
    """The pre-filter of a surface sinusoid k (world, rad/mm) seen along d at distance t on a plane of normal
    n (nd = n.d; b = n_perp / nd, bb = b.b), for a Gaussian of variance s2 (rad^2) with the quadratic
    phase of the ray-to-plane map: (k.d, kappa (3), kappa.kappa, A, B, |det M|^2, g) with det M = A + iB and
    the blurred sinusoid exp(-g A) |det M|^-1/2 cos(phase + g B - atan(B / A) / 2) (module docstring)."""
    kdd = kx * dx + ky * dy + kz * dz
    kd = kdd / nd
    ax = t * (kx - kd * nx)
    ay = t * (ky - kd * ny)
    az = t * (kz - kd * nz)
    aa = ax * ax + ay * ay + az * az
    ab = ax * bx + ay * by + az * bz
    A = 1.0 + s2 * s2 * (aa * bb - ab * ab)
    B = 2.0 * s2 * ab
    m2 = A * A + B * B
    return kdd, ax, ay, az, aa, A, B, m2, 0.5 * s2 * aa / m2


def blur_terms_reference(aa, ab, bb, s2):
    """(A, B, |det M|^2, g) of the quadratic-phase pre-filter from kap.kap, kap.b and b.b (arrays): the
    numpy twin of quadratic_blur_terms (module docstring)."""
    A = 1.0 + s2 * s2 * (aa * bb - ab * ab)
    B = 2.0 * s2 * ab
    m2 = A * A + B * B
    return A, B, m2, 0.5 * s2 * aa / m2


def tangent_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) perpendicular to each unit vector of d (n, 3) and to each other."""
    d = np.atleast_2d(d)
    ref = np.where(np.abs(d[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    e1 = np.cross(ref, d)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    return e1, e2
