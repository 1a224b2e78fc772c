"""Tests of guf.plant.model: wingbeat-averaged wrench and per-strip breakdown.

Authorities: left-right mirror symmetry of the fly; dimensional analysis (at
zero body speed every wing force is quadratic in the wingbeat frequency); the
fly's weight (hover needs about one weight of lift); the spectral convergence
of the trapezoid rule for smooth periodic integrands; the definition of the
average as the sum of strip forces over equally spaced phases.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from guf.plant.aero import Aero
from guf.conventions import G_MM_MS2, rot_y
from guf.plant.kinematics import WingCommand
from guf.plant.model import FlyModel, averaged_wrench, body_frame_velocity, instantaneous_strip_forces

from mirror import mirror_axial

SETS = ("fmech", "dickinson1999")
LENGTH = 1.0  # mm: moments are compared with weight * 1 mm


def _model(coefficients="fmech", rotational=0.75, added_mass=False, n_strips=20):
    return dataclasses.replace(
        FlyModel(), aero=Aero(coefficients=coefficients, rotational=rotational, added_mass=added_mass, n_strips=n_strips)
    )


def _wings(aw):
    """Wing force and moment (left + right), in B."""
    return aw.force_left_B + aw.force_right_B, aw.moment_left_B + aw.moment_right_B


# --------------------------------------------------------------------------
# symmetry
# --------------------------------------------------------------------------
@pytest.mark.parametrize("coefficients", SETS)
@pytest.mark.parametrize("added_mass", [False, True], ids=["qs", "added_mass"])
def test_symmetric_flapping_has_no_lateral_wrench(coefficients, added_mass):
    """Symmetric commands at zero body speed, and in longitudinal flight (speed in the x-z
    plane, pitch, pitch rate): side force, roll and yaw moment vanish to round-off
    (<= 1e-12 W, <= 1e-12 W mm), for the aerodynamic and the net (gravity) wrench; each
    wing's wrench is the mirror of the other's."""
    model = _model(coefficients, added_mass=added_mass)
    W = model.weight
    cmd = WingCommand.from_edge(210.0, mean_stroke_deg=8.0, amplitude=0.1, stroke_plane_deg=5.0, rotation_offset_deg=3.0)
    states = [dict(), dict(v_W=(0.35, 0.0, -0.1), theta=0.3, omega_B=(0.0, 0.02, 0.0))]
    for st in states:
        aw = averaged_wrench(model, cmd, n_phase=64, **st)
        for F, M in ((aw.force_aero_B, aw.moment_aero_B), (aw.force_net_B, aw.moment_net_B),
                     (aw.force_net_W, aw.moment_net_W)):
            assert abs(F[1]) <= 1e-12 * W, F
            assert abs(M[0]) <= 1e-12 * W * LENGTH, M
            assert abs(M[2]) <= 1e-12 * W * LENGTH, M
        np.testing.assert_allclose(aw.force_right_B, aw.force_left_B * [1, -1, 1], rtol=0, atol=1e-12 * W)
        np.testing.assert_allclose(aw.moment_right_B, mirror_axial(aw.moment_left_B), rtol=0, atol=1e-12 * W * LENGTH)
    # not vacuous: a yaw command breaks the symmetry
    aw = averaged_wrench(model, cmd.replace(amplitude_asym=0.1), n_phase=64)
    assert abs(aw.moment_aero_B[2]) > 1e-4 * W * LENGTH


# --------------------------------------------------------------------------
# frequency scaling
# --------------------------------------------------------------------------
@pytest.mark.parametrize("coefficients", SETS)
@pytest.mark.parametrize("added_mass", [False, True], ids=["qs", "added_mass"])
def test_averaged_wing_wrench_scales_as_f_squared_at_zero_speed(coefficients, added_mass):
    """At zero body speed (and rate) every strip velocity and the pitch rate scale with f,
    the wing accelerations with f^2, the angles not at all: lift, drag, rotational
    (U * omega) and added-mass forces are all exactly quadratic in f. The wing force and
    moment at 250 Hz are (250/150)^2 times those at 150 Hz to 1e-9 relative. The net
    force (gravity) and the wing force at nonzero body speed do not scale so."""
    model = _model(coefficients, rotational=0.75, added_mass=added_mass)
    lo, hi = WingCommand.from_edge(150.0, mean_stroke_deg=5.0), WingCommand.from_edge(250.0, mean_stroke_deg=5.0)
    ratio = (250.0 / 150.0) ** 2
    F1, M1 = _wings(averaged_wrench(model, lo, gravity=False, n_phase=100))
    F2, M2 = _wings(averaged_wrench(model, hi, gravity=False, n_phase=100))
    np.testing.assert_allclose(F2, ratio * F1, rtol=0, atol=1e-9 * np.abs(F2).max())
    np.testing.assert_allclose(M2, ratio * M1, rtol=0, atol=1e-9 * np.abs(M2).max())
    # the quantities that are not quadratic in f
    n1 = averaged_wrench(model, lo, n_phase=100).force_net_B
    n2 = averaged_wrench(model, hi, n_phase=100).force_net_B
    assert np.abs(n2 - ratio * n1).max() > 1e-2 * model.weight
    v = dict(v_W=(0.4, 0.0, 0.0), gravity=False, n_phase=100)
    G1, _ = _wings(averaged_wrench(model, lo, **v))
    G2, _ = _wings(averaged_wrench(model, hi, **v))
    assert np.abs(G2 - ratio * G1).max() > 1e-3 * np.abs(G2).max()


# --------------------------------------------------------------------------
# hover
# --------------------------------------------------------------------------
@pytest.mark.parametrize("coefficients", SETS)
def test_hover_like_vertical_force_near_weight(coefficients):
    """220 Hz, mean stroke 0, zero speed and pitch: the averaged vertical aerodynamic force
    (world z) is within a factor 1.5 of the weight; gravity is -W z in the world frame."""
    model = _model(coefficients)
    aw = averaged_wrench(model, WingCommand.from_edge(220.0, mean_stroke_deg=0.0))
    Fz = aw.world(aw.force_aero_B)[2]
    W = model.weight
    assert W / 1.5 <= Fz <= 1.5 * W, Fz / W
    assert W == pytest.approx(model.morphology.total_mass * G_MM_MS2, rel=1e-15)
    np.testing.assert_allclose(aw.world(aw.force_gravity_B), [0, 0, -W], rtol=0, atol=1e-15 * W)


def test_gravity_in_world_frame_at_any_attitude():
    """Whatever the pitch, the gravity part is (0, 0, -m_total g) in the world frame and the
    wings' weight acts at their mean centre of gravity (moment = m_wing (cg_L + cg_R) x g_B)."""
    model = _model()
    W = model.weight
    for theta in (-0.7, 0.0, 0.4, 1.2):
        aw = averaged_wrench(model, WingCommand(), theta=theta, n_phase=32)
        np.testing.assert_allclose(aw.world(aw.force_gravity_B), [0, 0, -W], rtol=0, atol=1e-15 * W)
        np.testing.assert_allclose(aw.R_WB, rot_y(theta), atol=0)
        # gravity's moment about the body CG lies along y_B (symmetric wings) and is small
        assert abs(aw.moment_gravity_B[0]) <= 1e-15 * W and abs(aw.moment_gravity_B[2]) <= 1e-15 * W
        assert abs(aw.moment_gravity_B[1]) < 0.02 * W * LENGTH


# --------------------------------------------------------------------------
# convergence in the number of phases
# --------------------------------------------------------------------------
@pytest.mark.parametrize("added_mass", [False, True], ids=["qs", "added_mass"])
def test_average_converges_with_n_phase_fmech(added_mass):
    """fmech coefficients at zero body speed: the integrand is a smooth periodic function of
    the phase, so the n-point average converges spectrally: 200 and 400 phases agree to
    1e-10 relative (force and moment, rotational force on)."""
    model = _model("fmech", rotational=0.75, added_mass=added_mass)
    cmd = WingCommand.from_edge(220.0, mean_stroke_deg=5.0)
    F2, M2 = _wings(averaged_wrench(model, cmd, n_phase=200))
    F4, M4 = _wings(averaged_wrench(model, cmd, n_phase=400))
    np.testing.assert_allclose(F2, F4, rtol=0, atol=1e-10 * np.abs(F4).max())
    np.testing.assert_allclose(M2, M4, rtol=0, atol=1e-10 * np.abs(M4).max())


def test_average_converges_with_n_phase_dickinson():
    """Dickinson et al. 1999 coefficients: C_L(0) = 0.027 != 0 and dC_D/dalpha(0) != 0, so
    the integrand has a kink where the flow crosses the chord near stroke reversal and the
    average converges only algebraically (~n^-2): 200 and 400 phases agree to 1e-5
    relative for the force, and the moment to 1e-5 of |F| times the wing length (the mean
    pitching moment is itself a near-cancellation). A smooth integrand would give 1e-10;
    measured ~3e-6."""
    model = _model("dickinson1999", rotational=0.75)
    cmd = WingCommand.from_edge(220.0, mean_stroke_deg=5.0)
    F2, M2 = _wings(averaged_wrench(model, cmd, n_phase=200))
    F4, M4 = _wings(averaged_wrench(model, cmd, n_phase=400))
    np.testing.assert_allclose(F2, F4, rtol=0, atol=1e-5 * np.abs(F4).max())
    np.testing.assert_allclose(M2, M4, rtol=0, atol=1e-5 * np.abs(F4).max() * model.morphology.wing.length)


def test_average_convergence_in_forward_flight():
    """With body speed |V_c| passes through zero on some strips near stroke reversal, a kink
    in the integrand, so the average converges algebraically rather than spectrally; the
    forces must still be continuous in the phase (no jump, e.g. of the rotational force at
    alpha = 90 deg, which would give ~1e-4). Bound: 200 and 400 phases agree to 1e-6
    relative at 0.3-1 m/s, rotational force on or off (measured <= 1.2e-7)."""
    cmd = WingCommand.from_edge(220.0, mean_stroke_deg=5.0)
    for rot, tol in ((0.75, 1e-6), (0.0, 1e-6)):
        model = _model("fmech", rotational=rot)
        for v in ((0.3, 0.0, 0.0), (0.3, 0.0, -0.2), (1.0, 0.0, 0.0)):
            F2, _ = _wings(averaged_wrench(model, cmd, v_W=v, theta=0.2, n_phase=200))
            F4, _ = _wings(averaged_wrench(model, cmd, v_W=v, theta=0.2, n_phase=400))
            np.testing.assert_allclose(F2, F4, rtol=0, atol=tol * np.abs(F4).max(), err_msg=f"rot={rot} v={v}")


def test_attitude_quaternion_equals_pitch():
    """Passing q_WB = quat_from_pitch(theta) gives the same wrench as theta (1e-15 W)."""
    from guf.conventions import quat_from_pitch

    model = _model()
    cmd = WingCommand.from_edge(200.0, mean_stroke_deg=4.0)
    a = averaged_wrench(model, cmd, v_W=(0.3, 0.0, 0.1), theta=0.35, n_phase=32)
    b = averaged_wrench(model, cmd, v_W=(0.3, 0.0, 0.1), q_WB=quat_from_pitch(0.35), n_phase=32)
    np.testing.assert_allclose(b.force_net_W, a.force_net_W, rtol=0, atol=1e-15 * model.weight)
    np.testing.assert_allclose(b.moment_net_B, a.moment_net_B, rtol=0, atol=1e-15 * model.weight)


# --------------------------------------------------------------------------
# per-strip breakdown
# --------------------------------------------------------------------------
@pytest.mark.parametrize("coefficients", SETS)
@pytest.mark.parametrize("added_mass", [False, True], ids=["qs", "added_mass"])
def test_strip_breakdown_sums_to_average(coefficients, added_mass):
    """instantaneous_strip_forces summed over strips and components, averaged over the same
    n equally spaced phases, equals averaged_wrench's force of each wing, and sum P x F
    its moment about the CG, to 1e-12 relative (pitched, moving, rotating body)."""
    model = _model(coefficients, rotational=0.75, added_mass=added_mass)
    cmd = WingCommand.from_edge(190.0, mean_stroke_deg=-6.0, amplitude_asym=0.05, roll_deg=4.0)
    theta, v_W, om_B = 0.25, np.array([0.3, 0.0, 0.1]), np.array([0.01, -0.02, 0.015])
    n = 48
    aw = averaged_wrench(model, cmd, v_W=v_W, theta=theta, omega_B=om_B, n_phase=n)
    v_B = body_frame_velocity(rot_y(theta), v_W)
    F = np.zeros((2, 3))
    M = np.zeros((2, 3))
    for i in range(n):
        Fs, P = instantaneous_strip_forces(model, i / n, cmd, v_B=v_B, omega_B=om_B)
        assert Fs.shape == (2, model.aero.n_strips, 4, 3) and P.shape == (2, model.aero.n_strips, 3)
        Ft = Fs.sum(axis=2)
        F += Ft.sum(axis=1)
        M += np.cross(P, Ft).sum(axis=1)
    F /= n
    M /= n
    for s, (fa, ma) in enumerate(((aw.force_left_B, aw.moment_left_B), (aw.force_right_B, aw.moment_right_B))):
        np.testing.assert_allclose(F[s], fa, rtol=0, atol=1e-12 * np.abs(fa).max())
        np.testing.assert_allclose(M[s], ma, rtol=0, atol=1e-12 * np.abs(ma).max())


# --------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------
def test_model_is_frozen_and_fingerprinted():
    """FlyModel is frozen; its fingerprint is deterministic and changes with any parameter."""
    m = FlyModel()
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.aero = Aero()  # type: ignore[misc]
    assert m.fingerprint() == FlyModel().fingerprint()
    assert m.fingerprint() != _model(n_strips=10).fingerprint()
    assert m.fingerprint() != _model(coefficients="dickinson1999").fingerprint()
    assert math.isfinite(m.weight)


def test_averaged_wrench_matches_numpy_reference():
    """averaged_wrench (numba) equals averaged_wrench_reference (numpy) in every part (left,
    right, body, gravity; forces and moments) to 1e-12 of the weight (resp. weight * mm),
    in longitudinal flight with all modes active, rotational force and added mass on."""
    from guf.plant.model import averaged_wrench_reference

    for cs in SETS:
        model = _model(cs, rotational=0.75, added_mass=True)
        cmd = WingCommand.from_edge(230.0, mean_stroke_deg=7.0, amplitude=0.1, amplitude_asym=0.05, roll_deg=3.0)
        st = dict(v_W=(0.25, 0.0, 0.05), theta=0.2, omega_B=(0.0, 0.01, 0.0), n_phase=40)
        got, ref = averaged_wrench(model, cmd, **st), averaged_wrench_reference(model, cmd, **st)
        W = model.weight
        for part in ("left", "right", "body", "gravity"):
            np.testing.assert_allclose(getattr(got, f"force_{part}_B"), getattr(ref, f"force_{part}_B"),
                                       rtol=0, atol=1e-12 * W, err_msg=part)
            np.testing.assert_allclose(getattr(got, f"moment_{part}_B"), getattr(ref, f"moment_{part}_B"),
                                       rtol=0, atol=1e-12 * W * LENGTH, err_msg=part)
