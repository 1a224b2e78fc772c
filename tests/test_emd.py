"""Hassenstein-Reichardt EMDs (issue 7): closed form, direction selectivity, step-size independence."""

import math

import numpy as np
import pytest

from guf.errors import GufError
from guf.vision.emd import (EMDArray, EMDParams, emd_step, grating_response_closed_form, lowpass_coefficients,
                            photoreceptor_kernel)


def emd_step_reference(x_new, x_old, dA, pairs, a, b0, b1):
    """NumPy reference of guf.vision.emd.emd_step: returns (new delayed state, responses)."""
    d = a * dA + b0 * x_old + b1 * x_new
    return d, x_new[pairs[:, 0]] * d[pairs[:, 1]] - d[pairs[:, 0]] * x_new[pairs[:, 1]]


def drifting_pair_mean(wavelength, spacing, speed, h=0.5, tau=35.0, c=0.4, m=0.5, periods=6, params=None):
    """Mean response of one pair (A = receptor 0 at angle spacing, B = receptor 1 at 0) to a grating
    I(x, t) = m + c sin(2 pi (x - speed t) / wavelength) moving from B towards A (speed > 0)."""
    params = params or EMDParams(tau=tau)
    k = 2 * np.pi / wavelength
    w = k * abs(speed)
    T = 2 * np.pi / w
    t_settle = 12 * tau + (params.photoreceptor_support if params.photoreceptor else 0.0)
    n_total = int(math.ceil((t_settle + periods * T) / h))
    emd = EMDArray(np.array([[0, 1]]), h, params)
    xs = np.array([spacing, 0.0])
    out = []
    for i in range(n_total + 1):
        t = i * h
        out.append(emd.step(m + c * np.sin(k * (xs - speed * t)))[0])
    out = np.array(out)
    t = np.arange(n_total + 1) * h
    sel = t >= t_settle
    # average over a whole number of periods (trapezoid on the sampled signal)
    n_per = int(round(periods * T / h))
    seg = out[sel][: n_per + 1]
    return float(np.trapezoid(seg, dx=h) / (n_per * h))


@pytest.mark.parametrize("wavelength_deg", [12.0, 20.0, 40.0, 90.0])
@pytest.mark.parametrize("temporal_hz", [1.0, 4.55, 15.0])
@pytest.mark.parametrize("spacing_deg", [4.7, 8.6])
def test_mean_response_matches_closed_form(wavelength_deg, temporal_hz, spacing_deg):
    lam = math.radians(wavelength_deg)
    dphi = math.radians(spacing_deg)
    speed = temporal_hz * 1e-3 * lam  # rad/ms for a temporal frequency in Hz
    got = drifting_pair_mean(lam, dphi, speed, c=0.4)
    want = grating_response_closed_form(0.4, lam, dphi, speed)
    assert got == pytest.approx(want, rel=0.01, abs=1e-4 * 0.16)


def test_sign_reverses_below_twice_the_spacing():
    """Spatial aliasing: for lambda < 2 Delta_phi (but > Delta_phi) the response has the opposite sign."""
    dphi = math.radians(8.6)
    lam = math.radians(12.0)  # between dphi and 2 dphi
    speed = 4.0e-3 * lam
    got = drifting_pair_mean(lam, dphi, speed)
    want = grating_response_closed_form(0.4, lam, dphi, speed)
    assert want < 0 and got < 0
    assert got == pytest.approx(want, rel=0.01)


def test_direction_selectivity():
    lam, dphi = math.radians(40.0), math.radians(8.6)
    speed = 3e-3 * lam
    fwd = drifting_pair_mean(lam, dphi, speed)
    bwd = drifting_pair_mean(lam, dphi, -speed)
    assert fwd > 0 > bwd  # preferred direction: from B to A
    assert bwd == pytest.approx(-fwd, rel=1e-3)


def test_response_is_independent_of_the_step():
    """The exact (first-order-hold) discretisation: the same detector at 0.25, 1 and 5 ms."""
    lam, dphi = math.radians(30.0), math.radians(8.6)
    speed = 4e-3 * lam
    means = [drifting_pair_mean(lam, dphi, speed, h=h) for h in (0.25, 1.0, 5.0)]
    want = grating_response_closed_form(0.4, lam, dphi, speed)
    for m in means:
        assert m == pytest.approx(want, rel=5e-3)
    # the time course too: a step of light on B, sampled at common times
    trace = {}
    for h in (0.5, 1.0, 5.0):
        emd = EMDArray(np.array([[0, 1]]), h)
        t = np.arange(0, 200 + h / 2, h)
        vals = []
        for ti in t:
            vals.append(emd.step(np.array([0.2, 0.2 + 0.3 * min(1.0, ti / 10.0)]))[0])
        trace[h] = dict(zip(np.round(t, 6), vals))
    common = [10.0, 50.0, 100.0, 200.0]
    for tc in common:
        a = trace[0.5][tc]
        assert trace[1.0][tc] == pytest.approx(a, rel=2e-3, abs=1e-6)
        assert trace[5.0][tc] == pytest.approx(a, rel=2e-2, abs=1e-5)


def test_compiled_step_matches_reference():
    rng = np.random.default_rng(3)
    n, m = 50, 140
    pairs = rng.integers(0, n, size=(m, 2))
    a, b0, b1 = lowpass_coefficients(35.0, 5.0)
    x0, x1, d = rng.random(n), rng.random(n), rng.random(n)
    out = np.zeros(m)
    d_nb = d.copy()
    emd_step(x1, x0, d_nb, pairs, a, b0, b1, out)
    d_ref, out_ref = emd_step_reference(x1, x0, d, pairs, a, b0, b1)
    np.testing.assert_allclose(d_nb, d_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(out, out_ref, rtol=1e-12, atol=1e-15)


def test_lowpass_is_exact_for_linear_inputs():
    """For an input linear in time the FOH discretisation is exact: compare with the closed form."""
    tau, h = 35.0, 3.0
    a, b0, b1 = lowpass_coefficients(tau, h)
    y = 0.0
    for k in range(100):
        y = a * y + b0 * (k * h) + b1 * ((k + 1) * h)  # x(t) = t
    t = 100 * h
    exact = t - tau * (1 - math.exp(-t / tau))
    assert y == pytest.approx(exact, rel=1e-12)


def test_photoreceptor_filter():
    p = EMDParams(photoreceptor=True)
    for h in (0.5, 1.0, 5.0):
        k = photoreceptor_kernel(p, h)
        assert k.sum() == pytest.approx(1.0, abs=1e-12)
        t_peak = (np.argmax(k) + 0.5) * h
        assert abs(t_peak - p.t_peak) <= h  # exp(-(ln(t/t_p))^2 / (2 sigma^2)) peaks at t_p
    # the grating response with the photoreceptor stage does not depend on the step either
    lam, dphi = math.radians(30.0), math.radians(8.6)
    speed = 3e-3 * lam
    r = [drifting_pair_mean(lam, dphi, speed, h=h, params=p) for h in (0.5, 2.5)]
    assert r[0] == pytest.approx(r[1], rel=5e-3)


def test_bad_input():
    with pytest.raises(GufError, match="pairs"):
        EMDArray(np.array([0, 1, 2]), 1.0)
    with pytest.raises(GufError, match="step"):
        EMDArray(np.array([[0, 1]]), 0.0)
    with pytest.raises(GufError, match="tau"):
        EMDParams(tau=-1.0)
    e = EMDArray(np.array([[0, 1]]), 1.0)
    with pytest.raises(GufError, match="NaN"):
        e.step(np.array([np.nan, 0.0]))
