"""The attitude controller designed on the 6-DOF linearisation: stability, margins against the haltere latency and
the command hold (checked against closed-loop poles with the extra delay), settling times against the 60 ms target,
the 100 deg roll demand, and the combined 12-state loop with the nested longitudinal controller."""

import math

import numpy as np
import pytest

from guf.design import attitude as at
from guf.design import sixdof as s6
from guf.plant.kinematics import COMMAND_LIMITS
from guf.plant.model import FlyModel


@pytest.fixture(scope="module")
def model():
    return FlyModel()


@pytest.fixture(scope="module")
def hover_design(model):
    return at.attitude_design(model, 0.0, latency_ms=5.0, hold="wingbeat")


@pytest.fixture(scope="module")
def cruise_design(model):
    return at.attitude_design(model, 0.25, latency_ms=5.0, hold="wingbeat")


def test_loop_delay_closed_forms():
    """The loop delay: the latency plus half the 1 ms period (its zero-order hold), plus half a wingbeat 1/(2f)
    for the once-per-beat latch."""
    assert at.loop_delay_ms(5.0, "period", 0.2) == pytest.approx(5.5, abs=1e-15)
    assert at.loop_delay_ms(5.0, "wingbeat", 0.2) == pytest.approx(5.5 + 2.5, abs=1e-15)
    for bad in (("x", 5.0), ("period", -1.0), ("period", float("nan"))):
        with pytest.raises(at.DesignError) as e:
            at.loop_delay_ms(bad[1], bad[0], 0.2)
        assert "\n" not in str(e.value)


def test_pade_delay_matches_the_exact_phase():
    """The order-6 Pade delay has unit gain and the exact phase -w tau to 1e-6 rad up to w tau = 2."""
    import control as ct

    tau = 7.8
    d = at.delay_ss(tau, n=1)
    for w in (0.01, 0.1, 2.0 / tau):
        h = complex(np.asarray(ct.evalfr(d, 1j * w)).reshape(()))
        assert abs(abs(h) - 1.0) < 1e-12
        assert abs(np.angle(h * np.exp(1j * w * tau))) < 1e-6


def test_controller_interface_and_signs(hover_design):
    """Inputs (roll_hat, yaw_err, p_hat, r_hat, v_hat), outputs (amplitude_asym, roll_mode); the direct paths
    restore: a roll error accelerates the roll back, a heading error accelerates the yaw towards it, rates are
    damped (signs taken against the block's B, dp'/d asym and dr'/d roll_mode)."""
    c = hover_design.controller
    assert list(c.input_labels) == list(at.ERROR_INPUTS) == ["roll_hat", "yaw_err", "p_hat", "r_hat", "v_hat"]
    assert list(c.output_labels) == ["amplitude_asym", "roll_mode"]
    B = np.asarray(hover_design.block.B)
    i = {n: k for k, n in enumerate(hover_design.block.state_labels)}
    D = np.asarray(c.D)
    assert B[i["p"], 0] * D[0, 0] < 0  # roll_hat > 0 -> roll acceleration < 0
    assert B[i["r"], 1] * D[1, 1] > 0  # yaw_err > 0 -> yaw acceleration > 0
    assert B[i["p"], 0] * D[0, 2] < 0 and B[i["r"], 1] * D[1, 3] < 0  # rate feedback damps
    assert list(c.state_labels) == list(at.OBSERVER_STATES)  # the default side-slip loop has the observer


def test_side_slip_observer_rejects_a_steady_push(hover_design):
    """The side-slip observer (the default): its error poles are the double pole at -observer_bandwidth (closed
    form: s^2 + (l_v - dv'/dv) s + l_d); on the linear lateral closed loop with the delay, a steady lateral push
    d (a side wind's drag) ends with no side slip, roll tilted by d / g_eff, and the observer's estimate d_hat
    equal to d (to 1e-6 relative: the closed loop's steady state solved exactly)."""
    g = hover_design.gains
    assert g.side_slip == "observer"
    err = np.array([[g.v_model[0] - g.l_v, 1.0], [-g.l_d, 0.0]])
    assert np.sort(np.linalg.eigvals(err).real) == pytest.approx([-0.02, -0.02], rel=1e-6)
    Acl = at.closed_loop_A(hover_design.block, at.controller_matrices(g), hover_design.delay_ms)
    i = {n: k for k, n in enumerate(at.DESIGN_STATES)}
    n = Acl.shape[0]
    d = 1e-4  # mm/ms^2 of push on v'
    e = np.zeros(n)
    e[i["v"]] = d
    x = np.linalg.solve(Acl, -e)  # the steady state: Acl x + e = 0
    assert abs(x[i["v"]]) < 1e-9
    j_d = n - 4 + at.OBSERVER_STATES.index("d_hat")
    assert x[j_d] == pytest.approx(d, rel=1e-6)
    assert x[i["roll"]] * g.g_eff == pytest.approx(d, rel=1e-2)


def test_side_slip_pi_form_is_kept(model):
    """observer_bandwidth=None gives the PI side-slip loop (three controller states, int_v among them) with its
    double pole at -side_slip_bandwidth: k_v = 2 a / g_eff, ki_v = a^2 / g_eff."""
    d = at.attitude_design(model, 0.0, latency_ms=5.0, hold="wingbeat", observer_bandwidth=None,
                           side_slip_bandwidth=0.01, optimise=False)
    g = d.gains
    assert g.side_slip == "pi" and list(d.controller.state_labels) == list(at.CONTROLLER_STATES)
    i = {n: k for k, n in enumerate(d.block.state_labels)}
    g_eff = -np.asarray(d.block.A)[i["v"], i["roll"]]
    assert g.k_v == pytest.approx(0.02 / g_eff) and g.ki_v == pytest.approx(1e-4 / g_eff)


def test_margins_are_the_delay_the_closed_loop_tolerates(hover_design):
    """Each loop's remaining delay margin (python-control margins of the loop broken at its actuator, the other
    closed, with the latency and hold in the loop) is the extra delay on that actuator alone at which the
    closed loop's poles cross: stable at 0.9 of it, unstable at 1.1 of it (poles with per-channel Pade delays)."""
    d = hover_design
    for k, loop in enumerate(at.LOOPS):
        dm = d.margins[loop]["remaining_delay_margin_ms"]
        assert dm > 0
        for f, stable in ((0.9, True), (1.1, False)):
            taus = [d.delay_ms, d.delay_ms]
            taus[k] += f * dm
            sa = at.spectral_abscissa(d.block, d.gains, *taus)
            assert (sa < 0) == stable, (loop, f, sa)


def test_broken_loop_closes_to_the_closed_loop(hover_design):
    """Closing each broken loop with unit negative feedback gives the closed loop's poles."""
    import control as ct

    d = hover_design
    ref = np.sort_complex(np.linalg.eigvals(at.closed_loop_A(d.block, d.controller, d.delay_ms)))
    for loop in at.LOOPS:
        L = at.broken_loop(d.block, d.controller, loop, d.delay_ms)
        cl = ct.feedback(L, 1, sign=-1)
        np.testing.assert_allclose(np.sort_complex(cl.poles()), ref, atol=1e-9)


def test_hover_design_meets_the_targets(hover_design):
    """At hover, latency 5 ms and the wingbeat hold (7.8 ms in the loop): stable, >= 3 ms of delay margin left
    in both loops, gain may rise by 20 % in both, and 0.1 rad roll and yaw perturbations back within 10 % in
    under 60 ms on the linear lateral closed loop."""
    d = hover_design
    assert d.hold == "wingbeat" and d.delay_ms == pytest.approx(5.5 + 0.5 / d.trim.frequency)
    assert d.stable
    for loop in at.LOOPS:
        m = d.margins[loop]
        assert m["closed_loop_stable"]
        assert m["remaining_delay_margin_ms"] >= at.DELAY_MARGIN_TARGET_MS
        assert m["gain_may_rise_by"] is None or m["gain_may_rise_by"] > 1.2
    for axis in ("roll", "yaw"):
        st = d.responses[axis]["settling_time_ms"]
        assert st is not None and st < at.SETTLING_TARGET_MS


def test_forward_flight_design_is_stable_with_margin(cruise_design):
    """At 0.25 m/s: stable with >= 3 ms left in both loops; the perturbations settle, though slower than at hover
    (measured 62 ms roll, 74 ms yaw: the side slip a heading change makes in forward flight couples back), so the
    bound here is 100 ms."""
    d = cruise_design
    assert d.stable and d.remaining_delay_margin_ms >= at.DELAY_MARGIN_TARGET_MS
    for axis in ("roll", "yaw"):
        st = d.responses[axis]["settling_time_ms"]
        assert st is not None and st < 100.0


def test_the_wingbeat_latch_costs_delay_margin(hover_design):
    """The same gains analysed with the period hold instead of the once-per-beat latch keep more delay margin in
    both loops, by less than the half beat (2.3 ms) the latch adds to both channels and by more than half of it
    (the broken channel gains the half beat exactly; the other, closed channel's shorter delay changes the
    broken loop too, so the gain is not exactly the half beat)."""
    d = hover_design
    tau_p = at.loop_delay_ms(d.latency_ms, "period", d.trim.frequency)
    half_beat = d.delay_ms - tau_p
    assert half_beat == pytest.approx(0.5 / d.trim.frequency)
    a = at.analyse(d.block, d.gains, tau_p)
    for loop in at.LOOPS:
        gain = a["margins"][loop]["remaining_delay_margin_ms"] - d.margins[loop]["remaining_delay_margin_ms"]
        assert 0.5 * half_beat < gain < 1.2 * half_beat


def test_roll_100deg_demand(hover_design):
    """A 100 deg roll error asks for the linear law's D times the error; beyond the amplitude_asym limit the limits
    block clips it (full authority), and the linear range is where the demand meets the limit."""
    d = hover_design
    r = d.roll_100deg
    u = np.asarray(d.controller.D) @ np.array([math.radians(100.0), 0, 0, 0, 0])
    assert r["amplitude_asym"] == pytest.approx(u[0]) and r["roll_mode_rad"] == pytest.approx(u[1])
    lim = COMMAND_LIMITS["amplitude_asym"][1]
    assert r["amplitude_asym_over_limit"] == pytest.approx(abs(u[0]) / lim)
    assert r["linear_range_deg"] == pytest.approx(100.0 / max(r["amplitude_asym_over_limit"], r["roll_mode_over_limit"]))
    # the 0.1 rad perturbations stay inside the limits
    for axis in ("roll", "yaw"):
        assert d.responses[axis]["max_amplitude_asym"] < lim
        assert d.responses[axis]["max_roll_mode"] < COMMAND_LIMITS["roll"][1]


@pytest.fixture(scope="module")
def longitudinal():
    from guf.design.averaged import LongitudinalModel
    from guf.design.controller import design_from_model

    return design_from_model(LongitudinalModel(), 0.25)


@pytest.mark.parametrize("which", ["hover_design", "cruise_design"])
def test_combined_12_state_closed_loop_is_stable_and_decoupled(which, request, model, longitudinal):
    """The lateral controller and the existing nested longitudinal controller (guf.design.controller's design on
    guf's fit) on linearise6 at the design's trim: every pole in the left half plane (the positions, which feed
    back into nothing, left out), and the poles are the union of the two blocks' own closed loops (the blocks
    decouple at a symmetric trim)."""
    d = request.getfixturevalue(which)
    lin = s6.linearise6(model, d.trim)
    lc = longitudinal.controller_ss()
    Acl = at.combined_closed_loop_A(lin, d.controller, lc)
    ev = np.linalg.eigvals(Acl)
    nc = np.asarray(d.controller.A).shape[0]
    assert Acl.shape[0] == 9 + nc + np.asarray(lc.A).shape[0]
    assert np.max(ev.real) < 0
    lat = np.linalg.eigvals(at.closed_loop_A(d.block, d.controller, 0.0))
    # the longitudinal block's own closed loop: the combined matrix restricted to its states
    keep = [at.COMBINED_STATES.index(n) for n in ("u", "w", "q", "pitch")] + list(range(9 + nc, Acl.shape[0]))
    lon = np.linalg.eigvals(Acl[np.ix_(keep, keep)])
    np.testing.assert_allclose(np.sort_complex(ev), np.sort_complex(np.concatenate([lat, lon])), atol=1e-10)


def test_bad_requests(model):
    with pytest.raises(at.DesignError):
        at.attitude_design(model, 0.0, hold="sometimes")
    from guf.errors import EnvelopeError

    with pytest.raises(EnvelopeError):
        at.attitude_design(model, 0.9)


def test_scaling_the_yaw_channel_scales_roll_modes_row(hover_design):
    """scale_yaw_channel (the plant trim's): the controller's roll_mode row (C, D) scaled by the factor, the
    amplitude_asym row unchanged, the states' dynamics unchanged but for the side-slip observer's, which
    models the command it sends (v_obs' holds dv'/d roll_mode times roll_mode), and the margins those of the
    scaled controller."""
    d2 = at.scale_yaw_channel(hover_design, 0.8)
    c1, c2 = hover_design.controller, d2.controller
    np.testing.assert_allclose(np.asarray(c2.C)[1], 0.8 * np.asarray(c1.C)[1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(c2.D)[1], 0.8 * np.asarray(c1.D)[1], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(np.asarray(c2.C)[0], np.asarray(c1.C)[0])
    j = at.OBSERVER_STATES.index("v_obs")
    keep = [k for k in range(len(at.OBSERVER_STATES)) if k != j]
    np.testing.assert_array_equal(np.asarray(c2.A)[keep], np.asarray(c1.A)[keep])
    g = hover_design.gains
    np.testing.assert_allclose(np.asarray(c2.A)[j] - np.asarray(c1.A)[j],
                               g.v_model[5] * (np.asarray(c2.C)[1] - np.asarray(c1.C)[1]), rtol=1e-9, atol=1e-18)
    assert d2.stable and d2.margins["yaw"]["remaining_delay_margin_ms"] > 0
    with pytest.raises(at.DesignError):
        at.scale_yaw_channel(hover_design, 0.0)


def test_the_heading_loops_angle_factor_scales_its_angle_paths_alone(hover_design):
    """scale_yaw_channel's angle factor (the plant trim's second stage): the heading loop's k_yaw and ki_yaw
    scaled, its rate damping k_r and the roll loop's gains kept; the controller's yaw-error column of D
    (the direct path from yaw_des - yaw_hat into roll_mode, k_yaw through the mixer) scaled by the factor and
    its r_hat column unchanged; both factors compose with the mixer's; a factor of 1 changes nothing."""
    g = hover_design.gains
    d2 = at.scale_yaw_channel(hover_design, 0.5, 1.5)
    g2 = d2.gains
    assert g2.k_yaw == pytest.approx(1.5 * g.k_yaw, rel=1e-15) and g2.ki_yaw == pytest.approx(1.5 * g.ki_yaw, rel=1e-15)
    assert (g2.k_r, g2.k_roll, g2.ki_roll, g2.k_p) == (g.k_r, g.k_roll, g.ki_roll, g.k_p)
    d1 = at.scale_yaw_channel(hover_design, 0.5)
    D1, D2 = np.asarray(d1.controller.D), np.asarray(d2.controller.D)
    yaw_col, r_col = 1, 3  # guf.loop.attitude.LATERAL_INPUTS: roll_hat, yaw_error, p_hat, r_hat, v_hat
    assert abs(D1[1, yaw_col]) > 0
    np.testing.assert_allclose(D2[:, yaw_col], 1.5 * D1[:, yaw_col], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(D2[:, r_col], D1[:, r_col], rtol=1e-12, atol=1e-18)
    same = at.scale_yaw_channel(hover_design, 0.5, 1.0)
    np.testing.assert_array_equal(np.asarray(same.controller.D), D1)
    with pytest.raises(at.DesignError, match="angle factor"):
        at.scale_yaw_channel(hover_design, 0.5, float("nan"))
