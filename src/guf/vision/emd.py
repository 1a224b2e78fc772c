"""Hassenstein-Reichardt elementary motion detectors on the eye's neighbour pairs (paper §IV.B.2).

For a pair (A, B) of receptors, with D a first-order low-pass of time constant
tau (35 ms by default):

    R = A * D(B) - D(A) * B

positive for motion from B to A (B sees a feature first; its delayed copy meets
A's). The low-pass is defined in continuous time, tau dy/dt = x - y, and
discretised exactly from the step it runs at, assuming the input varies
linearly between samples (first-order hold):

    y[k+1] = a y[k] + (g - a) x[k] + (1 - g) x[k+1],   a = exp(-h/tau),  g = tau (1 - a) / h

so the detector's response does not depend on the step (tests/test_emd.py).

Optional stages, as in fsee: a photoreceptor filter with a log-normal impulse
response (peak time t_p = 20 ms, width sigma = 0.355), discretised by
integrating its continuous kernel over each step and normalised to unit DC gain;
and a first-order high-pass of time constant tau_hp before the detectors.

The mean response to a sinusoidal grating of amplitude c, wavelength lambda,
drifting at angular speed v across receptors Delta_phi apart is the closed form

    R = c^2 sin(2 pi Delta_phi / lambda) * omega tau / (1 + omega^2 tau^2),   omega = 2 pi v / lambda,

(REFERENCE.md), peaking at v / lambda = 1 / (2 pi tau) = 4.55 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from guf.errors import GufError


@dataclass(frozen=True)
class EMDParams:
    """Parameters of the motion-detector array (ms)."""

    tau: float = 35.0  # delay low-pass time constant (paper: 35 ms)
    photoreceptor: bool = False  # fsee's log-normal photoreceptor filter
    t_peak: float = 20.0  # its peak time (ms)
    sigma: float = 0.355  # its log-width
    photoreceptor_support: float = 100.0  # ms of kernel kept
    highpass_tau: float = 0.0  # 0: no high-pass stage

    def __post_init__(self):
        for name in ("tau", "t_peak", "sigma", "photoreceptor_support"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise GufError(f"EMD parameter {name} must be a positive number of ms, got {v!r}")
        if not (np.isfinite(self.highpass_tau) and self.highpass_tau >= 0):
            raise GufError(f"EMD parameter highpass_tau must be >= 0 ms, got {self.highpass_tau!r}")


def lowpass_coefficients(tau: float, h: float) -> tuple[float, float, float]:
    """(a, b0, b1) of the exact first-order-hold discretisation of tau dy/dt = x - y at step h."""
    if not (h > 0 and np.isfinite(h)):
        raise GufError(f"EMD step must be a positive number of ms, got {h!r}")
    a = math.exp(-h / tau)
    g = tau * (1.0 - a) / h
    return a, g - a, 1.0 - g


def photoreceptor_kernel(p: EMDParams, h: float) -> np.ndarray:
    """FIR taps of the log-normal photoreceptor filter at step h: the kernel integrated over each step,
    normalised to unit DC gain (so the same continuous filter at any h)."""
    n = max(2, int(math.ceil(p.photoreceptor_support / h)))
    # integrate exp(-(ln(t/tp))^2 / (2 sigma^2)) over [k h, (k+1) h] with 16-point Gauss-Legendre
    xg, wg = np.polynomial.legendre.leggauss(16)
    taps = np.zeros(n)
    for k in range(n):
        t = (k + 0.5 + 0.5 * xg) * h
        taps[k] = 0.5 * h * np.sum(wg * np.exp(-(np.log(t / p.t_peak)) ** 2 / (2 * p.sigma**2)))
    return taps / taps.sum()


@njit(cache=True)
def emd_step(x_new, x_old, dA, pairs, a, b0, b1, out):
    """One step of every detector.

    x_new, x_old: (n_receptors,) the (filtered) receptor signals now and one step ago;
    dA: (n_receptors,) the delayed (low-passed) signals, updated in place;
    pairs: (n_pairs, 2) receptor indices (A, B); out: (n_pairs,) responses A D(B) - D(A) B.
    """
    for i in range(x_new.shape[0]):
        dA[i] = a * dA[i] + b0 * x_old[i] + b1 * x_new[i]
    for k in range(pairs.shape[0]):
        ia = pairs[k, 0]
        ib = pairs[k, 1]
        out[k] = x_new[ia] * dA[ib] - dA[ia] * x_new[ib]


class EMDArray:
    """The detector array with its state: feed receptor frames at a fixed step h (ms).

    ``pairs`` (n_pairs, 2) int; the first frame initialises every filter at rest on
    that frame (no start-up transient from zero).
    """

    def __init__(self, pairs: np.ndarray, h: float, params: EMDParams = EMDParams()):
        self.pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        if self.pairs.ndim != 2 or self.pairs.shape[1] != 2:
            raise GufError(f"pairs must be an (n, 2) array of receptor indices, got shape {self.pairs.shape}")
        self.h = float(h)
        self.params = params
        self.a, self.b0, self.b1 = lowpass_coefficients(params.tau, h)
        self.taps = photoreceptor_kernel(params, h) if params.photoreceptor else None
        if params.highpass_tau > 0:
            self.hp = lowpass_coefficients(params.highpass_tau, h)
        self.out = np.zeros(self.pairs.shape[0])
        self._started = False

    def _front(self, frame: np.ndarray) -> np.ndarray:
        x = frame
        if self.taps is not None:
            self.hist = np.roll(self.hist, 1, axis=0)
            self.hist[0] = x
            x = self.taps @ self.hist
        if self.params.highpass_tau > 0:
            a, b0, b1 = self.hp
            self.hp_state = a * self.hp_state + b0 * self.hp_prev + b1 * x
            self.hp_prev = x
            x = x - self.hp_state
        return x

    _STATE = ("_started", "x_old", "dA", "hist", "hp_state", "hp_prev")

    def snapshot(self) -> dict:
        """The array's state (copies): restoring it with :meth:`restore` and stepping on gives the same
        responses bit for bit."""
        return {k: (getattr(self, k).copy() if isinstance(getattr(self, k), np.ndarray) else getattr(self, k))
                for k in self._STATE if hasattr(self, k)}

    def restore(self, state: dict) -> None:
        """Set the array's state to a :meth:`snapshot` (copied, so the snapshot stays unchanged)."""
        for k in self._STATE:
            if k in state:
                v = state[k]
                setattr(self, k, v.copy() if isinstance(v, np.ndarray) else v)
            elif hasattr(self, k) and k != "_started":
                delattr(self, k)

    def step(self, frame: np.ndarray) -> np.ndarray:
        """Advance by one step with receptor values ``frame`` (n_receptors,); returns the responses."""
        frame = np.asarray(frame, dtype=float)
        if not np.all(np.isfinite(frame)):
            raise GufError("receptor frame has a NaN or infinite value")
        if not self._started:
            if self.taps is not None:
                self.hist = np.repeat(frame[None, :], self.taps.size, axis=0)
            if self.params.highpass_tau > 0:
                self.hp_state = frame.copy()
                self.hp_prev = frame.copy()
            x = self._front(frame)
            self.dA = x.copy()
            self.x_old = x.copy()
            self._started = True
        else:
            x = self._front(frame)
        emd_step(x, self.x_old, self.dA, self.pairs, self.a, self.b0, self.b1, self.out)
        self.x_old = x.copy() if x is frame else x  # the caller may reuse its frame buffer
        return self.out


def grating_response_closed_form(contrast_amplitude, wavelength, spacing, speed, tau=35.0, blur=0.0):
    """Mean HR-EMD response to a drifting sine grating (REFERENCE.md), angles in rad, speed in rad/ms.

    ``blur`` is the acceptance angle (FWHM, rad): it multiplies the response by
    exp(-pi^2 blur^2 / (2 ln 2 lambda^2)).
    """
    w = 2 * np.pi * speed / wavelength
    r = contrast_amplitude**2 * np.sin(2 * np.pi * spacing / wavelength) * w * tau / (1 + (w * tau) ** 2)
    return r * np.exp(-np.pi**2 * blur**2 / (2 * np.log(2) * wavelength**2))
