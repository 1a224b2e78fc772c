"""Disturbances in the environment (issue 9): steady wind, gusts, seeded turbulence.

Outside authorities: the 1-cosine gust's closed form (and scipy's quadrature
of it), the exponential autocorrelation the turbulence must have (with
tolerances from the estimators' sampling error), Galilean invariance of the
flapping plant in a steady wind, and the readable closed loop for the compiled
one.
"""

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad

from guf.loop.api import run_full, run_full_compiled
from guf.loop.metrics import beat_average
from guf.loop.reference import StepReference
from guf.plant.disturbances import GUST_SHAPES, Gust, Turbulence, Wind, wind_at
from guf.errors import GufError
from guf.plant.kinematics import WingCommand
from guf.plant.flyplant import METHODS, REC_F, REC_SIZE, REC_T, REC_Y, FlyPlant, advance, initial_state, record_row
from guf.plant.simulate import fly

CMD = WingCommand.from_edge(216.1, -1.93)
FULL = Wind(steady_m_s=(0.05, -0.02, 0.01),
            gusts=(Gust(10.0, 20.0, (0.2, 0.0, -0.1)), Gust(25.0, 5.0, (0.0, 0.1, 0.03), "square"),
                   Gust(-5.0, 40.0, (-0.05, 0.02, 0.0))),
            turbulence=Turbulence((0.05, 0.02, 0.03), 50.0, seed=7))


@pytest.fixture(scope="module")
def design():
    from guf.experiments.run import design_of

    return design_of("guf")


# ----------------------------------------------------------------------------------------------- the wind itself

def test_kernel_equals_the_numpy_reference():
    """wind_at (compiled, read from Wind.packed) = Wind.velocity to 1e-14 m/s, at and around every edge."""
    t = np.concatenate([np.linspace(-20.0, 100.0, 4001), [10.0, 30.0, 25.0, 30.0, 35.0, -5.0, 1e6, 3.7e7]])
    ref = FULL.velocity(t)
    p = FULL.packed()
    out = np.empty(3)
    got = np.empty_like(ref)
    for i, ti in enumerate(t):
        wind_at(p, ti, out)
        got[i] = out
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    assert np.ptp(ref, axis=0).min() > 0.05  # the series really varies on every axis
    # vectorised over any shape of t
    assert FULL.velocity(np.zeros((2, 5))).shape == (2, 5, 3)
    assert FULL.velocity(3.0).shape == (3,)


def test_one_minus_cosine_gust_closed_form():
    """w = A/2 (1 - cos 2 pi (t - t0)/T) on [t0, t0 + T]: A at mid-time, 0 outside, integral A T / 2
    (scipy's adaptive quadrature to 1e-12); the square gust: A on [t0, t0 + T), integral A T."""
    A = np.array([0.3, -0.2, 0.1])
    g = Gust(100.0, 40.0, tuple(A))
    np.testing.assert_array_equal(g.velocity(120.0), A)  # exactly: 1 - cos(pi) = 2
    np.testing.assert_array_equal(g.velocity([99.999, 100.0, 140.0, 140.001, -1e9, 1e9]), np.zeros((6, 3)))
    t = np.linspace(100.0, 140.0, 1001)
    np.testing.assert_allclose(g.velocity(t)[:, 0], 0.15 * (1 - np.cos(2 * np.pi * (t - 100.0) / 40.0)),
                               rtol=0, atol=1e-15)
    for k in range(3):
        val, err = quad(lambda s: float(g.velocity(s)[k]), 50.0, 200.0, points=[100.0, 140.0], epsabs=1e-13)
        assert val == pytest.approx(A[k] * 40.0 / 2, abs=1e-12)
    sq = Gust(100.0, 40.0, tuple(A), "square")
    np.testing.assert_array_equal(sq.velocity([99.999, 100.0, 139.999, 140.0]), [0 * A, A, A, 0 * A])
    val, _ = quad(lambda s: float(sq.velocity(s)[0]), 50.0, 200.0, points=[100.0, 140.0], epsabs=1e-13)
    assert val == pytest.approx(A[0] * 40.0, abs=1e-10)
    # gusts add, on top of the steady wind
    w = Wind((0.01, 0.0, 0.0), (g, sq))
    np.testing.assert_allclose(w.velocity(120.0), [0.01, 0, 0] + 2 * A, rtol=0, atol=1e-15)


def _time_average_se(R, L: int, n: int) -> float:
    """Standard error of (1/n) sum_i x_i x_{i+L} (L = -1: of the mean) for a stationary Gaussian series
    with autocorrelation R[|k|] (Isserlis: Var = (1/n) sum_k (R_k^2 + R_{k+L} R_{k-L}), to O(1/n^2))."""
    k = np.arange(-(R.size - 1 - 2 * max(L, 0)), R.size - 2 * max(L, 0))
    r = lambda j: R[np.abs(j)]  # noqa: E731
    if L < 0:
        return math.sqrt(np.sum(r(k)) / n)
    return math.sqrt(np.sum(r(k) ** 2 + r(k + L) * r(k - L)) / n)


def test_turbulence_statistics():
    """Zero mean, rms = intensity per axis, autocorrelation exp(-|s|/tau) at s = tau and 2 tau.

    Estimator: 200 seeds x 3 axes (independent streams) = 600 series, each a time average over
    1000 samples at tau/2 (T = 500 tau), normalised by sigma^2, starting at t = 1e6 ms (no horizon).
    Its standard error, pooled over the 600 series: the time-averaging part from Isserlis' theorem
    for a Gaussian series with the target autocorrelation (``_time_average_se``), plus for the
    autocorrelations the mode sampling: one realisation's long-time autocorrelation is
    (1/N) sum_j cos(omega_j s), of variance (1 - e^(-2 s/tau)) / (2N) (N = 64 modes); a realisation's
    own variance is exactly sigma^2, so that term is absent there. Standard errors: mean 0.0026,
    variance 0.0027, rho(tau) 0.0040, rho(2 tau) 0.0041; tolerance 4 standard errors. Measured
    (estimate - target) with these seeds: mean -0.0009, variance +0.0038, rho(tau) -0.0022,
    rho(2 tau) -0.0017 (the per-series scatter, 0.065 / 0.067 / 0.101 / 0.101, matches the predicted
    0.064 / 0.066 / 0.099 / 0.100); axes' cross-correlation 0.0023 (standard error 0.010).
    """
    tau, N, M, per, n = 30.0, 64, 200, 2, 1000
    sig = np.array([0.05, 0.02, 0.03])
    t = 1e6 + (tau / per) * np.arange(n)
    stats = np.zeros((M, 4, 3))
    for s in range(M):
        u = Turbulence(tuple(sig), tau, seed=s).velocity(t) / sig
        stats[s] = (u.mean(0), (u * u).mean(0), (u[:-per] * u[per:]).mean(0),
                    (u[:-2 * per] * u[2 * per:]).mean(0))
    est = stats.mean(axis=(0, 2))
    R = np.exp(-np.arange(400) / per)  # the target autocorrelation at the sample lags
    k = math.sqrt(3 * M)
    se = [_time_average_se(R, -1, n) / k, _time_average_se(R, 0, n) / k,
          math.sqrt((1 - math.exp(-2)) / (2 * N) + _time_average_se(R, per, n) ** 2) / k,
          math.sqrt((1 - math.exp(-4)) / (2 * N) + _time_average_se(R, 2 * per, n) ** 2) / k]
    target = [0.0, 1.0, math.exp(-1), math.exp(-2)]
    for name, e, g, s in zip(("mean", "variance", "rho(tau)", "rho(2 tau)"), est, target, se):
        assert abs(e - g) < 4 * s, f"{name}: {e:.5f} vs {g:.5f} (standard error {s:.5f})"
    # one realisation's long-time variance is sigma^2 whatever its frequencies (the mode powers sum to it)
    omega, phase, amp = Turbulence(tuple(sig), tau, seed=3).modes
    np.testing.assert_allclose(0.5 * np.sum(amp ** 2, axis=1), sig ** 2, rtol=1e-14)
    # the axes are independent: their cross-correlation at lag 0 (a realisation's long-time value is 0,
    # the axes sharing no frequency) within 4 standard errors (Isserlis: Var = (1/n) sum_k R_k^2 per series)
    u = np.concatenate([Turbulence((1.0, 1.0, 1.0), tau, seed=s).velocity(t) for s in range(20)])
    se_xy = _time_average_se(R, 0, n) / math.sqrt(2 * 20)
    assert abs(np.mean(u[:, 0] * u[:, 1])) < 4 * se_xy


def test_turbulence_is_reproducible_from_its_seed():
    t = np.linspace(0.0, 500.0, 777)
    a = Turbulence((0.05, 0.02, 0.03), 40.0, seed=11).velocity(t)
    b = Turbulence((0.05, 0.02, 0.03), 40.0, seed=11).velocity(t)
    c = Turbulence((0.05, 0.02, 0.03), 40.0, seed=12).velocity(t)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.02
    # separate streams per axis: unit intensities give three different series
    u = Turbulence((1.0, 1.0, 1.0), 40.0, seed=11).velocity(t)
    assert np.abs(u[:, 0] - u[:, 1]).max() > 0.5 and np.abs(u[:, 1] - u[:, 2]).max() > 0.5
    # a zero intensity is an axis without turbulence
    assert np.all(Turbulence((0.0, 0.02, 0.0), 40.0, seed=11).velocity(t)[:, [0, 2]] == 0.0)


def test_dict_round_trip_through_json():
    w = Wind.from_dict(json.loads(json.dumps(FULL.to_dict())))
    assert w == FULL
    np.testing.assert_array_equal(w.packed(), FULL.packed())
    assert Wind.from_dict({}) == Wind()
    assert Wind().is_steady and not FULL.is_steady


@pytest.mark.parametrize("make, field", [
    (lambda: Gust(0.0, -1.0, (1, 0, 0)), "Gust.duration_ms"),
    (lambda: Gust(0.0, 0.0, (1, 0, 0)), "Gust.duration_ms"),
    (lambda: Gust(float("nan"), 1.0, (1, 0, 0)), "Gust.start_ms"),
    (lambda: Gust(0.0, 1.0, (1, float("inf"), 0)), "Gust.amplitude_m_s[1]"),
    (lambda: Gust(0.0, 1.0, (1, 0)), "Gust.amplitude_m_s"),
    (lambda: Gust(0.0, 1.0, (1, 0, 0), "triangle"), "Gust.shape"),
    (lambda: Gust("soon", 1.0, (1, 0, 0)), "Gust.start_ms"),
    (lambda: Turbulence((0.1, -0.1, 0.0), 10.0, 1), "Turbulence.intensity_m_s"),
    (lambda: Turbulence((0.1, 0.1, 0.0), 0.0, 1), "Turbulence.correlation_time_ms"),
    (lambda: Turbulence((0.1, 0.1, 0.0), -5.0, 1), "Turbulence.correlation_time_ms"),
    (lambda: Turbulence((0.1, 0.1, 0.0), float("nan"), 1), "Turbulence.correlation_time_ms"),
    (lambda: Turbulence((0.1, 0.1, 0.0), 10.0, -1), "Turbulence.seed"),
    (lambda: Turbulence((0.1, 0.1, 0.0), 10.0, 1.5), "Turbulence.seed"),
    (lambda: Turbulence((0.1, 0.1, 0.0), 10.0, 1, n_modes=0), "Turbulence.n_modes"),
    (lambda: Wind((0.0, float("nan"), 0.0)), "Wind.steady_m_s[1]"),
    (lambda: Wind(gusts=(Gust(0, 1, (1, 0, 0)), "gust")), "Wind.gusts[1]"),
    (lambda: Wind(gusts=Gust(0, 1, (1, 0, 0))), "Wind.gusts"),
    (lambda: Wind(turbulence={"seed": 1}), "Wind.turbulence"),
    (lambda: Wind.from_dict({"steady": [0, 0, 0]}), "steady"),
    (lambda: Wind.from_dict({"gusts": [{"start_ms": 0.0, "duration_ms": 1.0}]}), "amplitude_m_s"),
    (lambda: FlyPlant(wind_W=(0.1, 0.0, 0.0), wind=Wind((0.1, 0.0, 0.0))), "wind_W"),
    (lambda: FlyPlant(wind_W=(0.1, 0.0)), "wind_W"),
    (lambda: FlyPlant(wind=(0.1, 0.0, 0.0)), "FlyPlant.wind"),
    (lambda: FlyPlant(longitudinal=True, wind=Wind(turbulence=Turbulence((0.1, 0.1, 0.1), 10.0, 1))),
     "turbulence.intensity_m_s[1]"),
    (lambda: FlyPlant(longitudinal=True, wind_W=(0.0, 0.1, 0.0)), "steady_m_s[1]"),
])
def test_bad_inputs_name_the_field(make, field):
    with pytest.raises(GufError, match=field.replace("[", r"\[").replace("]", r"\]")):
        make()


# ----------------------------------------------------------------------------------------------- the plant

def test_plant_wind_w_is_the_steady_part():
    """wind_W and Wind(steady_m_s=...) are the same plant; wind_W combines with a Wind's gusts."""
    a = FlyPlant(longitudinal=True, wind_W=(0.1, 0.0, -0.02))
    b = FlyPlant(longitudinal=True, wind=Wind(steady_m_s=(0.1, 0.0, -0.02)))
    np.testing.assert_array_equal(a.wind_packed, b.wind_packed)
    g = Gust(1.0, 2.0, (0.1, 0, 0))
    c = FlyPlant(wind_W=(0.1, 0.0, -0.02), wind=Wind(gusts=(g,)))
    assert c.air == Wind((0.1, 0.0, -0.02), (g,))
    assert FlyPlant().wind_packed.tolist() == [0.0] * 5


def test_galilean_invariance_of_the_flapping_plant():
    """Closed form: in a steady wind w, ground velocity v flies exactly as v - w in still air: the same
    aerodynamic forces, attitude, rates and air-relative velocity at every step, positions apart by w t.
    Measured over 10 wingbeats (400 RK4 steps): forces to 2e-17 mN (of 0.027), velocities 2e-16 m/s,
    positions 5e-14 mm; the tolerances are round-off bounds."""
    for lon, w, v, om in [(True, (0.15, 0.0, -0.05), (0.2, 0.0, 0.01), (0.0, 0.002, 0.0)),
                          (False, (0.15, 0.07, -0.05), (0.2, 0.03, 0.01), (0.001, 0.002, -0.001))]:
        w, v = np.array(w), np.array(v)
        sa = initial_state(velocity_m_s=v, pitch=0.1, omega_B=om)
        sb = initial_state(velocity_m_s=v - w, pitch=0.1, omega_B=om)
        ra, st_a = FlyPlant(longitudinal=lon, wind_W=tuple(w)).step(sa, CMD, 400, record=True)
        rb, st_b = FlyPlant(longitudinal=lon).step(sb, CMD, 400, record=True)
        assert st_a == st_b == 0 and ra.shape == rb.shape == (400, REC_SIZE)
        F = slice(REC_F, REC_F + 18)
        np.testing.assert_allclose(ra[:, F], rb[:, F], rtol=0, atol=1e-15)
        assert np.abs(ra[:, F]).max() > 0.02
        np.testing.assert_allclose(ra[:, REC_Y + 7:REC_Y + 10] - w, rb[:, REC_Y + 7:REC_Y + 10], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ra[:, REC_Y + 3:REC_Y + 7], rb[:, REC_Y + 3:REC_Y + 7], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ra[:, REC_Y + 10:REC_Y + 13], rb[:, REC_Y + 10:REC_Y + 13], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ra[:, REC_Y:REC_Y + 3] - rb[:, REC_Y:REC_Y + 3], ra[:, [REC_T]] * w,
                                   rtol=0, atol=1e-12)
        # the record of a single instant (evaluate_row) agrees as well
        np.testing.assert_allclose(record_row(FlyPlant(longitudinal=lon, wind_W=tuple(w)), sa, CMD)[F],
                                   record_row(FlyPlant(longitudinal=lon), sb, CMD)[F], rtol=0, atol=1e-15)


def test_time_varying_wind_is_read_at_every_stage():
    """A 10 ms 1-cosine gust (0.36 m/s) over 10 wingbeats: RK4 at 40 and 80 steps per beat stays within
    1e-4 of 640 steps per beat (measured 3.3e-5 and 1.4e-5, as in still air: 5.3e-5, 1.0e-5). The
    wrong scheme, the wind of each step's start held over the step (emulated here by stepping with a
    steady wind), errs by 2.6e-3 and 1.3e-3: first order, so the test would see it."""
    gust = Wind(gusts=(Gust(5.0, 10.0, (-0.3, 0.0, 0.2)),))
    c = CMD.as_array()

    def run(spb, held=False):
        p = FlyPlant(longitudinal=True, ramp=False, steps_per_beat=spb, wind=gust)
        st = initial_state(pitch=0.03)
        if not held:
            p.step(st, CMD, 10 * spb)
            return st.y.copy()
        t, ph, dt = 0.0, 0.0, p.dt(CMD.frequency)
        for _ in range(10 * spb):
            held_wind = Wind(steady_m_s=tuple(gust.velocity(t))).packed()
            t, ph, _, _ = advance(st.y, t, ph, c, 1, dt, METHODS["rk4"], p.params, held_wind, True,
                                  np.empty((0, REC_SIZE)))
        return st.y.copy()

    sel = [0, 2, 7, 9, 11]
    ref = run(640)
    for spb in (40, 80):
        assert np.abs(run(spb) - ref)[sel].max() < 1e-4
    assert np.abs(run(40, held=True) - ref)[sel].max() > 1e-3


def test_fly_records_the_wind(tmp_path):
    plant = FlyPlant(wind=Wind(gusts=FULL.gusts, turbulence=FULL.turbulence))
    ds = fly(plant, CMD, 2.0, progress=False)
    assert Wind.from_dict(json.loads(ds.attrs["wind"])) == plant.air
    assert json.loads(ds.attrs["config"])["plant"]["wind"] == plant.air.to_dict()


# ----------------------------------------------------------------------------------------------- the closed loop

def _flight(design, wind, duration, V=0.25):
    """The guf design holding V (m/s) from a trimmed start at 60 mm, with ideal sensors."""
    th = design.feedforward(V)[2]
    st = initial_state(position_mm=(0, 0, 60.0), pitch=th, velocity_m_s=(V, 0, 0))
    return run_full_compiled(design, FlyPlant(longitudinal=True, wind=wind), StepReference(V, 0.0, V, 0.0),
                             duration, state=st)


def test_gust_perturbs_the_closed_loop_and_the_controller_recovers(design):
    """A 1-cosine headwind gust, A = -0.1 m/s over 50 ms at t = 500 ms, on the guf design holding
    0.25 m/s (longitudinal, ideal sensors). Against the same flight without the gust, the wingbeat-
    averaged ground speed falls by 0.046 m/s at t = 567 ms (17 ms after the gust), is back within
    4.1e-3 m/s from 1000 ms, 6.6e-4 from 1500 ms and 3.9e-4 over 2000-3000 ms; the pitch swings by
    0.15 rad."""
    V, f0 = 0.25, design.feedforward(0.25)[1]
    calm = _flight(design, None, 3000.0)
    gust = _flight(design, Wind(gusts=(Gust(500.0, 50.0, (-0.1, 0.0, 0.0)),)), 3000.0)
    assert calm.status == gust.status == "ok"
    t = gust.t
    d = beat_average(t, gust.state[:, 0], 1 / f0) - beat_average(t, calm.state[:, 0], 1 / f0)
    k = np.nanargmax(np.abs(d))
    assert 550.0 < t[k] < 650.0 and -0.055 < d[k] < -0.035
    np.testing.assert_array_equal(gust.state[t < 500.0], calm.state[t < 500.0])  # nothing before the gust
    assert np.nanmax(np.abs(d[t >= 1000.0])) < 8e-3
    assert np.nanmax(np.abs(d[t >= 2000.0])) < 1e-3
    assert np.max(np.abs(gust.state[:, 2] - calm.state[:, 2])) > 0.1


def test_ideal_sensors_measure_ground_speed_in_a_steady_wind(design):
    """The sensors see the world, not the air: in a 0.05 m/s headwind the ideal velocity sensor reads the
    ground speed, the loop holds the ground speed at its 0.25 m/s set point (wingbeat-averaged, over
    2000-3000 ms: within 1e-3, measured 2.2e-4), so the airspeed is 0.30 m/s; by Galilean invariance the
    fly then trims as it does in still air at 0.30 m/s: mean pitch and wing command over 2000-3000 ms
    within 1e-3 (measured 1.2e-4 rad pitch, 7e-5 rad mean stroke, 5e-5 kHz frequency).
    A Python velocity sensor receives only (t, body state y), checked with a recording sensor."""
    V, wx, f0 = 0.25, -0.05, design.feedforward(0.25)[1]
    r = _flight(design, Wind(steady_m_s=(wx, 0.0, 0.0)), 3000.0)
    np.testing.assert_array_equal(r.estimate[:, 0], r.state[:, 0])
    late = r.t >= 2000.0
    xa = beat_average(r.t, r.state[:, 0], 1 / f0)
    assert abs(np.nanmean(xa[late]) - V) < 1e-3  # ground speed at the set point: airspeed V - wx
    still = _flight(design, None, 3000.0, V=V - wx)
    calm_late = still.t >= 2000.0
    assert abs(np.mean(r.state[late, 2]) - np.mean(still.state[calm_late, 2])) < 1e-3
    np.testing.assert_allclose(r.command[late, :2].mean(0), still.command[calm_late, :2].mean(0), rtol=0, atol=1e-3)

    class Recording:
        """A velocity sensor block written in Python: true velocities, and a record of its inputs."""

        params = None
        name = "recording"

        def __init__(self):
            self.seen = []

        def initial_state(self):
            return None

        def update(self, params, state, inputs):
            t, y = inputs
            self.seen.append((t, y.copy()))
            return state, (y[7], y[9], False, True)

    rec = Recording()
    th = design.feedforward(V)[2]
    res = run_full(design, FlyPlant(longitudinal=True, wind=Wind((wx, 0, 0))),
                   StepReference(V, 0.0, V, 0.0), 20.0,
                   state=initial_state(position_mm=(0, 0, 60.0), pitch=th, velocity_m_s=(V, 0, 0)), sensors=rec)
    assert len(rec.seen) == 20 and all(y.shape == (13,) for _, y in rec.seen)
    np.testing.assert_array_equal([y[7] for _, y in rec.seen], res.state[:, 0])  # world-frame velocity


def test_compiled_loop_equals_the_readable_loop_under_gusts_and_turbulence(design):
    """The compiled loop = the readable loop step for step with steady wind, two gusts
    (1-cosine and square) and turbulence, longitudinal and 6 DOF (measured 1e-13; the disturbance
    moves the state by 0.1 m/s and 0.14 rad)."""
    th0 = design.feedforward(0.0)[2]
    ref = StepReference(0.25, 50.0, 0.0, 300.0)
    for lon in (True, False):
        v0 = (0.02, 0.0, 0.01) if lon else (0.02, 0.01, 0.01)
        mk = lambda: initial_state(position_mm=(0, 0, 60.0), pitch=th0, velocity_m_s=v0)  # noqa: E731
        lateral = 0.0 if lon else 0.01
        w = Wind((0.02, 0.0, 0.0), (Gust(20.0, 60.0, (-0.1, lateral, 0.05)),
                                    Gust(90.0, 10.0, (0.05, 0.0, 0.0), "square")),
                 Turbulence((0.03, lateral, 0.02), 20.0, seed=3))
        plant = FlyPlant(longitudinal=lon, wind=w)
        a = run_full(design, plant, ref, 150.0, state=mk(), compiled=False)
        b = run_full_compiled(design, plant, ref, 150.0, state=mk())
        calm = run_full_compiled(design, FlyPlant(longitudinal=lon), ref, 150.0, state=mk())
        for name in ("state", "estimate", "command", "x_des", "position"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-11)
        assert np.abs(b.state - calm.state).max() > 0.05


def test_gust_shapes_are_the_kernels():
    """The shape codes the kernel reads are the ones the dataclass writes."""
    assert GUST_SHAPES == {"1-cosine": 0, "square": 1}
    p = Wind(gusts=(Gust(0.0, 1.0, (1, 0, 0), "square"),)).packed()
    assert p[3] == 1 and p[4] == 0 and p[5 + 5] == 1.0
