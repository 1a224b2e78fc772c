"""Matched filters and velocity estimates from the EMD array (paper §IV.B.3-4, Figs. 6-7).

* A matched filter is the time-averaged EMD response vector during a
  stereotyped motion (paper): m_x from forward translation over an infinite
  striped floor, m_z from vertical translation between parallel striped walls.
  Each is saved with the scene, eye, speed and detector settings that made it.
* The filter output is f = m . eps (eq. 17); its dependence on speed is fitted
  on the rising branch by g(v) = a [cos(b v + pi) + 1] = a (1 - cos(b v)) (eq. 18)
  and inverted, v = arccos(1 - f / a) / b, with saturation flagged where f
  leaves the fitted branch (f > g(v_max) or beyond the fit's speed range) instead
  of returning a wrong number.
* Beside it, a linear estimator in the spirit of Franz & Krapp: weights w on
  the EMD vector fitted by regularised least squares to the true speed over the
  calibration runs (the noise, here the detectors' pattern noise, weighting the
  solution through its covariance).

Units: speeds in mm/ms (= m/s), time in ms, positions in mm.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from guf.errors import GufError
from guf.vision.emd import EMDArray, EMDParams
from guf.vision.eye import Eye
from guf.vision.render import Renderer
from guf.vision.scene import Scene


class SaturationError(GufError):
    """A velocity estimate requested outside the monotonic branch of its fit."""


@dataclass(frozen=True)
class Motion:
    """A straight stereotyped motion at constant velocity (mm/ms) that passes ``at_mm`` (mm) in the
    middle of its averaging window."""

    at_mm: tuple
    velocity_mm_ms: tuple
    settle_ms: float = 300.0  # EMD transient discarded (~8 tau)
    average_ms: float = 1000.0
    dt_ms: float = 5.0  # vision step (200 Hz)

    def frames(self) -> tuple[int, int, np.ndarray]:
        """(n_settle, n_avg, positions (n_settle + n_avg, 3) mm): the frames of the motion, the first n_settle
        discarded, the eye at ``at_mm`` in the middle of the averaging window."""
        v = np.asarray(self.velocity_mm_ms, float)
        n_settle = int(round(self.settle_ms / self.dt_ms))
        n_avg = int(round(self.average_ms / self.dt_ms))
        p0 = np.asarray(self.at_mm, float) - v * ((n_settle + 0.5 * n_avg) * self.dt_ms)
        return n_settle, n_avg, p0 + v * (np.arange(n_settle + n_avg) * self.dt_ms)[:, None]


def record(eye: Eye, scene: Scene, motion: Motion, R_WE=None, emd: EMDParams = EMDParams(),
           renderer: Renderer | None = None, keep_series: bool = False):
    """EMD responses during a motion: (time-average (n_pairs,), series (n, n_pairs) or None)."""
    R = np.eye(3) if R_WE is None else np.asarray(R_WE, float)
    ren = renderer or Renderer.of(eye, scene)
    arr = EMDArray(eye.pairs, motion.dt_ms, emd)
    n_settle, n_avg, positions = motion.frames()
    acc = np.zeros(eye.pairs.shape[0])
    series = [] if keep_series else None
    for k in range(n_settle + n_avg):
        out = arr.step(ren.render(positions[k], R))
        if k >= n_settle:
            acc += out
            if keep_series:
                series.append(out.copy())
    return acc / n_avg, (np.array(series) if keep_series else None)


@dataclass(frozen=True)
class MatchedFilter:
    """A unit-norm matched filter m (n_pairs,) and how it was made."""

    m: np.ndarray
    axis: str  # "x" or "z"
    meta: dict = field(default_factory=dict)

    def output(self, eps: np.ndarray) -> np.ndarray:
        """f = m . eps (eq. 17) for one EMD vector (n_pairs,) or many (n, n_pairs)."""
        return np.asarray(eps) @ self.m

    def save(self, path) -> None:
        """Write the filter to ``path`` (.npz: m, axis, meta as JSON) atomically."""
        from guf.io import atomic

        def w(tmp):
            with open(tmp, "wb") as fh:
                np.savez(fh, m=self.m, axis=self.axis, meta=json.dumps(self.meta, default=float))

        atomic(Path(path), w)

    @classmethod
    def load(cls, path) -> "MatchedFilter":
        """A filter read from :meth:`save`'s file ``path``."""
        z = np.load(path, allow_pickle=False)
        return cls(z["m"], str(z["axis"]), json.loads(str(z["meta"])))


def matched_filter(eye: Eye, scene: Scene, motion: Motion, axis: str, emd: EMDParams = EMDParams(),
                   R_WE=None) -> MatchedFilter:
    """The time-averaged EMD response of a stereotyped motion, normalised to unit length."""
    mean, _ = record(eye, scene, motion, R_WE, emd)
    nrm = np.linalg.norm(mean)
    if not nrm > 0:
        raise GufError(f"the {axis} motion gives no EMD response in scene {scene.name!r}: no texture in view")
    meta = {"scene": scene.name, "eye": eye.name, "n_receptors": eye.n_receptors, "acceptance_deg": eye.acceptance_deg,
            "motion": asdict(motion), "emd": asdict(emd), "norm": float(nrm)}
    return MatchedFilter(mean / nrm, axis, meta)


def paper_filters(eye: Eye, height_mm: float = 50.0, speed_x: float = 0.25, speed_z: float = 0.05,
                  floor_wavelength_mm: float = 100.0, wall_wavelength_mm: float = 40.0, wall_gap_mm: float = 100.0,
                  emd: EMDParams = EMDParams()):
    """m_x over an infinite floor grating and m_z between two walls with horizontal stripes (paper §IV.B.3)."""
    from guf.vision.scene import floor, walls

    fl = floor(wavelength_mm=floor_wavelength_mm)
    wl = walls(width_mm=wall_gap_mm, wavelength_mm=wall_wavelength_mm, stripes="horizontal")
    mx = matched_filter(eye, fl, Motion((0.0, 0.0, height_mm), (speed_x, 0.0, 0.0)), "x", emd)
    mz = matched_filter(eye, wl, Motion((0.0, 0.0, height_mm), (0.0, 0.0, speed_z)), "z", emd)
    return mx, mz


def g(v, a, b):
    """The paper's response curve g(v) = a [cos(b v + pi) + 1] (eq. 18)."""
    return a * (np.cos(b * np.asarray(v) + np.pi) + 1.0)


@dataclass(frozen=True)
class VelocityFit:
    """g(v) = a [cos(b v + pi) + 1] fitted on the monotonic branch 0 <= |v| <= v_max (signed if odd)."""

    a: float
    b: float
    v_max: float
    odd: bool  # the response is odd in v (vertical): estimate sign(f) g^-1(|f|)
    f_top: float | None = None  # the largest output on the calibrated branch (>= g(v_max) by the fit residual)

    @property
    def f_max(self) -> float:
        """The largest filter output on the calibrated branch: g(v_max), or the measured top ``f_top`` if larger;
        a larger output is clipped to it (the estimate saturates at v_max, m/s) and flagged saturated."""
        gm = float(g(self.v_max, self.a, self.b))
        return gm if self.f_top is None else max(gm, self.f_top)

    def estimator(self):
        """A fast scalar version of :meth:`estimate` (for the closed loop): f -> (v_hat, saturated)."""
        a, b, fm, odd = self.a, self.b, self.f_max, self.odd
        tol = -1e-3 * fm

        def est(f: float):
            s = (1.0 if f >= 0 else -1.0) if odd else 1.0
            fa = abs(f) if odd else f
            sat = fa > fm or ((not odd) and f < tol)
            fc = min(max(fa, 0.0), fm)
            x = min(max(1.0 - fc / a, -1.0), 1.0)
            return s * math.acos(x) / b, sat

        return est

    def estimate(self, f, strict: bool = False):
        """(v_hat, saturated): the inverse of g, with saturation flagged (v_hat clipped to +-v_max there)."""
        f = np.asarray(f, dtype=float)
        s = np.sign(f) if self.odd else np.ones_like(f)
        fa = np.abs(f) if self.odd else f
        sat = (fa > self.f_max) | ((not self.odd) & (f < -1e-3 * self.f_max))
        if strict and np.any(sat):
            raise SaturationError(f"filter output {float(np.max(fa)):.4g} is beyond the monotonic branch "
                                  f"(max {self.f_max:.4g}, speed {self.v_max:g} m/s)")
        x = np.clip(1.0 - np.clip(fa, 0.0, self.f_max) / self.a, -1.0, 1.0)
        return s * np.arccos(x) / self.b, sat

    def to_dict(self) -> dict:
        """The fit as JSON-ready data: a, b (b per m/s), v_max_m_s, odd, f_max and the form of g."""
        return {"a": self.a, "b": self.b, "v_max_m_s": self.v_max, "odd": self.odd, "f_max": self.f_max,
                "form": "g(v) = a [cos(b v + pi) + 1], v in m/s"}


def fit_response(speeds: np.ndarray, outputs: np.ndarray, odd: bool = False, min_slope: float = 0.25,
                 operating_point: float | None = None, width: float = 0.1) -> VelocityFit:
    """Fit eq. 18 on the monotonic branch of a speed sweep.

    The branch runs from 0 up to the last speed before the measured slope falls
    below ``min_slope`` times its initial value: beyond it the curve is too flat
    to invert usefully, and estimates there are flagged as saturated. a and b
    are adjusted "to maximise fit to true velocities" (paper): least squares on
    the *estimated speeds*, weighted by a Gaussian of ``width`` (m/s) about the
    ``operating_point`` when one is given (g's shape, quadratic at small v, cannot
    follow the EMD's linear-then-saturating curve everywhere; the paper's Fig. 7
    is accurate near its operating point and diverges elsewhere).
    """
    from scipy.optimize import least_squares

    v = np.asarray(speeds, float)
    f = np.asarray(outputs, float)
    if odd:
        f = np.where(v == 0, 0.0, np.sign(v) * f)
        v = np.abs(v)
    v = np.round(v, 12)  # +v and -v of a symmetric sweep merge even when they differ in the last bit
    uv = np.unique(v)
    f = np.array([f[v == x].mean() for x in uv])
    v = uv
    slope = np.diff(f) / np.diff(v)
    k = len(v) - 1
    for i in range(1, slope.size):
        if slope[i] < min_slope * slope[0]:
            k = i
            break
    vr, fr = v[: k + 1], f[: k + 1]
    if vr.size < 3 or not np.all(np.diff(fr) > 0):
        raise GufError("too few points on a rising branch to fit g(v)")
    wts = np.ones_like(vr) if operating_point is None else np.exp(-(((vr - operating_point) / width) ** 2))

    def resid(p):
        a, b = p
        return wts * (np.arccos(np.clip(1.0 - fr / a, -1.0, 1.0)) / b - vr)

    b0 = 0.9 * math.pi / vr[-1]
    a0 = fr[-1] / (1 - math.cos(b0 * vr[-1]))
    sol = least_squares(resid, [a0, b0], bounds=([0.5 * fr[-1] + 1e-12, 1e-3], [np.inf, np.inf]))
    a, b = sol.x
    # the branch ends where the data do, or where g itself peaks (b v = pi)
    v_top = min(float(vr[-1]), math.pi / b)
    return VelocityFit(float(a), float(b), v_top, odd, float(fr[vr <= v_top + 1e-12].max()))


def noise_weighted_estimator(series: list, speeds: np.ndarray, v_max: float, ridge: float = 1e-2) -> np.ndarray:
    """Franz & Krapp's optimal linear estimator on the EMD vector.

    From calibration runs at ``speeds`` (each a time series (n_t, n_pairs) of EMD
    vectors), the template is the slope t of the mean response with speed over
    0 <= v <= v_max, and the noise covariance C is that of the responses about
    their run means (the pattern noise of the textures sweeping past), pooled
    over the runs. The weights w = C^-1 t / (t^T C^-1 t) give the unbiased
    minimum-variance linear estimate v_hat = w . eps on the linear branch.
    C is regularised by ``ridge`` times its mean diagonal.
    """
    v = np.asarray(speeds, float)
    sel = v <= v_max + 1e-12
    means = np.array([np.mean(s, axis=0) for s in series])
    X = np.vstack([np.ones(sel.sum()), v[sel]]).T
    coef, *_ = np.linalg.lstsq(X, means[sel], rcond=None)
    t = coef[1]
    resid = np.vstack([s - np.mean(s, axis=0) for s, k in zip(series, sel) if k])
    C = resid.T @ resid / max(1, resid.shape[0] - 1)
    C += ridge * np.trace(C) / C.shape[0] * np.eye(C.shape[0])
    Ci_t = np.linalg.solve(C, t)
    return Ci_t / (t @ Ci_t)


def linear_estimator(eps: np.ndarray, v: np.ndarray, ridge: float = 1e-3) -> np.ndarray:
    """Weights w with v_hat = w . eps, by ridge regression of the true speed on the EMD vectors."""
    X = np.asarray(eps, float)
    y = np.asarray(v, float)
    lam = ridge * np.trace(X.T @ X) / X.shape[1]
    return np.linalg.solve(X.T @ X + lam * np.eye(X.shape[1]), X.T @ y)


def corridor_for_vision(width_mm: float = 100.0, floor_wavelength_mm: float = 100.0,
                        wall_wavelength_mm: float = 40.0) -> Scene:
    """The corridor the closed loop flies in, with wavelengths that keep the EMDs monotonic over the
    paper's speeds: the floor's temporal frequency v / lambda reaches the EMD optimum 1/(2 pi tau)
    = 4.55 Hz only at 0.455 m/s, the walls' at 0.18 m/s of climb."""
    from guf.vision.scene import corridor

    return corridor(width_mm=width_mm, floor_wavelength_mm=floor_wavelength_mm, wall_wavelength_mm=wall_wavelength_mm)
