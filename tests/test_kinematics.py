"""Tests of guf.plant.kinematics: joint angles, wing poses, commands, mirror symmetry.

Authorities: central finite differences in time; the composition
R_BW = Ry(chi) Rz(stroke) Rx(deviation) Ry(rotation) written with
guf.conventions' elementary rotations; the reflection law for a mirror-image
wing (R -> M R M, axial vectors -> -M w); fmech's baseline Fourier table and
its stroke range in REFERENCE.md.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from guf.plant import kinematics as K
from guf.conventions import MIRROR, rot_x, rot_y, rot_z
from guf.plant.kinematics import CommandError, Kinematics, WingCommand

from mirror import mirror_axial, mirror_rotation

TILT0 = 0.05  # a nonzero baseline stroke-plane tilt (rad), to exercise chi
H = 1e-5  # finite-difference step, ms: truncation ~1e-9, round-off ~1e-11

#: a command with every mode active (internal units)
CMD_ALL = WingCommand(frequency=0.23, mean_stroke=0.2, amplitude=0.15, amplitude_asym=0.1,
                      stroke_plane=0.3, roll=0.2, rotation_offset=-0.1)
#: a command with only the symmetric modes active
CMD_SYM = WingCommand(frequency=0.19, mean_stroke=-0.25, amplitude=-0.2, stroke_plane=-0.2, rotation_offset=0.15)


def _poses(kin, cmd, phase, t, ramp):
    R = np.zeros((2, 3, 3))
    w = np.zeros((2, 3))
    dw = np.zeros((2, 3))
    ang = np.zeros((2, 10))
    K.wing_poses(kin.coefficients, phase, t, kin.ramp_tau if ramp else 0.0, cmd.as_array(), TILT0, R, w, dw, ang)
    return R, w, dw, ang


def _angles(kin, cmd, phase, t, ramp, side):
    """Joint angles (10,) of one wing (side +1 left, -1 right), from the compiled kernel."""
    return _poses(kin, cmd, phase, t, ramp)[3][0 if side > 0 else 1]


def _held_left_pose(stroke=0.0, deviation=0.0, rotation=0.0, tilt=0.0):
    """R_BW (3,3) of the left wing held at fixed joint angles (rad), from the compiled kernel: a Fourier
    table with constant terms only, the default command, no ramp."""
    coef = np.zeros((3, 15))
    coef[:, 0] = stroke, deviation, rotation
    R, w, dw, ang = np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 10))
    K.wing_poses(coef, 0.0, 0.0, 0.0, WingCommand().as_array(), tilt, R, w, dw, ang)
    np.testing.assert_array_equal(ang[0, [0, 3, 6, 9]], [stroke, deviation, rotation, tilt])
    return R[0]


def _axial(S):
    """Axial vector of the skew part of a 3x3 matrix."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def _times(seed, n=12):
    return np.random.default_rng(seed).uniform(0.5, 15.0, n)  # ms; ramp tau = 3.3 ms


# --------------------------------------------------------------------------
# joint angles: analytic derivatives vs finite differences
# --------------------------------------------------------------------------
@pytest.mark.parametrize("ramp", [True, False], ids=["ramp", "steady"])
@pytest.mark.parametrize("cmd", [CMD_ALL, CMD_SYM, WingCommand()], ids=["all_modes", "symmetric", "default"])
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_joint_angle_rates_match_finite_differences(ramp, cmd, side):
    """Rates and accelerations of stroke, deviation and rotation equal central differences
    of the angles (and of the rates) in time, phase advancing as p0 + f t, with and
    without the start-up ramp: |error| <= 1e-7 * (largest value of that derivative)."""
    kin = Kinematics()
    f, p0 = cmd.frequency, 0.137
    ang = lambda t: _angles(kin, cmd, p0 + f * t, t, ramp, side)  # noqa: E731
    rows = []
    for t in _times(5):
        a0, ap, am = ang(t), ang(t + H), ang(t - H)
        for i in (0, 3, 6):
            rows.append([a0[i + 1], (ap[i] - am[i]) / (2 * H), a0[i + 2], (ap[i + 1] - am[i + 1]) / (2 * H)])
        assert ap[9] == a0[9] == am[9]  # the stroke-plane tilt is constant
    rows = np.array(rows)
    rate_scale = np.abs(rows[:, 0]).max()
    acc_scale = np.abs(rows[:, 2]).max()
    assert rate_scale > 0.1 and acc_scale > 0.1  # not vacuous
    np.testing.assert_allclose(rows[:, 1], rows[:, 0], rtol=0, atol=1e-7 * rate_scale)
    np.testing.assert_allclose(rows[:, 3], rows[:, 2], rtol=0, atol=1e-7 * acc_scale)


def test_ramp_closed_form():
    """s(t) = 1 - exp(-(t/tau)^2), tau = 5 ms / sqrt(ln 10): s(5 ms) = 0.9 (1e-15), s' and
    s'' equal central differences (1e-8), s = 0 before the start, s = 1 when disabled."""
    tau = Kinematics().ramp_tau
    assert tau == pytest.approx(5.0 / math.sqrt(math.log(10.0)), rel=1e-15)
    assert K.ramp(5.0, tau)[0] == pytest.approx(0.9, abs=1e-15)
    for t in (0.5, 2.0, 3.3, 7.0):
        s, ds, dds = K.ramp(t, tau)
        assert s == pytest.approx(1.0 - math.exp(-((t / tau) ** 2)), abs=1e-15)
        assert ds == pytest.approx((K.ramp(t + H, tau)[0] - K.ramp(t - H, tau)[0]) / (2 * H), abs=1e-8)
        assert dds == pytest.approx((K.ramp(t + H, tau)[1] - K.ramp(t - H, tau)[1]) / (2 * H), abs=1e-8)
    assert K.ramp(-1.0, tau) == (0.0, 0.0, 0.0)
    assert K.ramp(3.0, 0.0) == (1.0, 0.0, 0.0)


# --------------------------------------------------------------------------
# wing pose: rotation matrix, angular velocity and acceleration
# --------------------------------------------------------------------------
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left_angles", "right_angles"])
def test_pose_matrix_is_the_documented_composition(side):
    """wing_poses builds R_BW = Ry(chi) Rz(stroke) Rx(deviation) Ry(rotation) from each wing's own joint
    angles (the right wing's pose is then mirrored, R -> M R M) (1e-15)."""
    kin = Kinematics()
    k = 0 if side > 0 else 1
    for phase in np.random.default_rng(6).uniform(0, 1, 10):
        R, _, _, angles = _poses(kin, CMD_ALL, phase, 0.0, False)
        ang = angles[k]
        as_left = R[0] if k == 0 else MIRROR @ R[1] @ MIRROR
        expected = rot_y(ang[9]) @ rot_z(ang[0]) @ rot_x(ang[3]) @ rot_y(ang[6])
        np.testing.assert_allclose(as_left, expected, atol=1e-15)


def test_zero_angles_pose_and_sign_of_stroke():
    """At zero angles the left wing points along +y_B with the chord up (R = I); a positive
    stroke angle swings the span backwards (-x), a positive deviation lifts the tip (+z)."""
    np.testing.assert_array_equal(_held_left_pose(), np.eye(3))
    assert _held_left_pose(stroke=0.3)[0, 1] < 0
    assert _held_left_pose(deviation=0.3)[2, 1] > 0


@pytest.mark.parametrize("ramp", [True, False], ids=["ramp", "steady"])
@pytest.mark.parametrize("cmd", [CMD_ALL, CMD_SYM], ids=["all_modes", "symmetric"])
def test_wing_angular_velocity_matches_finite_differences(ramp, cmd):
    """For both wings, omega_B equals the axial vector of (R(t+h) - R(t-h))/(2h) R(t)^T and
    domega_B the central difference of omega_B (|error| <= 1e-7 * max |omega| resp.
    max |domega|); the symmetric part of dR R^T vanishes (1e-8)."""
    kin = Kinematics()
    f, p0 = cmd.frequency, 0.61
    pose = lambda t: _poses(kin, cmd, p0 + f * t, t, ramp)  # noqa: E731
    rows = []
    for t in _times(7):
        R0, w0, dw0, _ = pose(t)
        Rp, wp, _, _ = pose(t + H)
        Rm, wm, _, _ = pose(t - H)
        for s in range(2):
            Om = (Rp[s] - Rm[s]) / (2 * H) @ R0[s].T
            np.testing.assert_allclose(Om + Om.T, 0.0, atol=1e-8)
            rows.append(np.concatenate([w0[s], _axial(Om), dw0[s], (wp[s] - wm[s]) / (2 * H)]))
    rows = np.array(rows)
    ws, dws = np.abs(rows[:, 0:3]).max(), np.abs(rows[:, 6:9]).max()
    assert ws > 0.1 and dws > 0.1
    np.testing.assert_allclose(rows[:, 3:6], rows[:, 0:3], rtol=0, atol=1e-7 * ws)
    np.testing.assert_allclose(rows[:, 9:12], rows[:, 6:9], rtol=0, atol=1e-7 * dws)


# --------------------------------------------------------------------------
# left/right symmetry and the asymmetric modes
# --------------------------------------------------------------------------
@pytest.mark.parametrize("ramp", [True, False], ids=["ramp", "steady"])
def test_right_wing_is_mirror_of_left_under_symmetric_commands(ramp):
    """With amplitude_asym = roll = 0: R_right = M R_left M, omega_right =
    mirror_axial(omega_left), domega likewise, joint angles equal (1e-15); the right
    span (-R_right[:, 1]) points to -y."""
    kin = Kinematics()
    rng = np.random.default_rng(8)
    for cmd in (CMD_SYM, WingCommand()):
        for phase, t in zip(rng.uniform(0, 1, 8), rng.uniform(0.3, 12.0, 8)):
            R, w, dw, ang = _poses(kin, cmd, phase, t, ramp)
            np.testing.assert_allclose(ang[1], ang[0], atol=1e-15)
            np.testing.assert_allclose(R[1], mirror_rotation(R[0]), atol=1e-15)
            np.testing.assert_allclose(R[1], MIRROR @ R[0] @ MIRROR, atol=1e-15)
            np.testing.assert_allclose(w[1], mirror_axial(w[0]), atol=1e-15)
            np.testing.assert_allclose(dw[1], mirror_axial(dw[0]), atol=1e-15)
            np.testing.assert_allclose(np.linalg.det(R[1]), 1.0, atol=1e-14)
    R, _, _, _ = _poses(kin, WingCommand(), 0.0, 0.0, False)
    assert (-R[1][:, 1])[1] < -0.5 and R[0][1, 1] > 0.5


def test_asymmetric_commands_act_as_documented():
    """amplitude_asym y scales the left stroke about its mean by (1 + a + y) and the right
    by (1 + a - y); roll r tilts the left stroke plane by +r and the right by -r and adds
    +r / -r to the rotation; deviation is untouched. Checked against the numpy baseline
    (1e-13) and R_right = M Ry(chi_R) Rz Rx Ry M of the right's own angles (1e-15);
    the wings then differ (> 1e-2)."""
    kin = Kinematics()
    c = CMD_ALL
    a0 = kin.coefficients[0, 0]
    for phase in np.random.default_rng(9).uniform(0, 1, 10):
        stroke, dev, rot = K.baseline_angles(kin, phase)[:, 0]
        R, _, _, ang = _poses(kin, c, phase, 0.0, False)
        for s, side in ((0, 1.0), (1, -1.0)):
            k = 1.0 + c.amplitude + side * c.amplitude_asym
            assert ang[s, 0] == pytest.approx(a0 + k * (stroke - a0) + c.mean_stroke, abs=1e-13)
            assert ang[s, 3] == pytest.approx(dev, abs=1e-13)
            assert ang[s, 6] == pytest.approx(rot + c.rotation_offset + side * c.roll, abs=1e-13)
            assert ang[s, 9] == pytest.approx(TILT0 + c.stroke_plane + side * c.roll, abs=1e-15)
            Rl = rot_y(ang[s, 9]) @ rot_z(ang[s, 0]) @ rot_x(ang[s, 3]) @ rot_y(ang[s, 6])
            np.testing.assert_allclose(R[s], Rl if s == 0 else MIRROR @ Rl @ MIRROR, atol=1e-15)
        assert np.abs(R[1] - mirror_rotation(R[0])).max() > 1e-2
    # with roll > 0 the left stroke plane tilts front-down, the right front-up (in B)
    R, _, _, ang = _poses(kin, WingCommand(roll=0.3), 0.3, 0.0, False)
    n_left = R[0] @ rot_y(-ang[0, 6]) @ rot_x(-ang[0, 3]) @ np.array([0, 0, 1.0])
    n_right = MIRROR @ (MIRROR @ R[1] @ MIRROR @ rot_y(-ang[1, 6]) @ rot_x(-ang[1, 3]) @ np.array([0, 0, 1.0]))
    np.testing.assert_allclose(n_left, [math.sin(TILT0 + 0.3), 0, math.cos(TILT0 + 0.3)], atol=1e-15)
    np.testing.assert_allclose(n_right, [math.sin(TILT0 - 0.3), 0, math.cos(TILT0 - 0.3)], atol=1e-15)


# --------------------------------------------------------------------------
# baseline wingbeat
# --------------------------------------------------------------------------
def test_baseline_stroke_range():
    """fmech's stroke series spans -47.9 .. 80.9 deg (REFERENCE) within 0.2 deg; the
    compiled kernel with a neutral command equals the numpy series (1e-14)."""
    kin = Kinematics()
    p = np.linspace(0.0, 1.0, 100_001)
    stroke_deg = np.degrees(K.baseline_angles(kin, p)[0])
    assert stroke_deg.min() == pytest.approx(-47.9, abs=0.2)
    assert stroke_deg.max() == pytest.approx(80.9, abs=0.2)
    base = K.baseline_angles(kin, p[::5000])
    for j, ph in enumerate(p[::5000]):
        ang = _angles(kin, WingCommand(), ph, 0.0, False, 1.0)
        np.testing.assert_allclose(ang[[0, 3, 6]], base[:, j], atol=1e-14)
    # the table itself, in degrees (a0, a1..a7, b1..b7)
    np.testing.assert_allclose(np.degrees(kin.coefficients[0, [0, 1, 8]]), [15.283, -63.599, 9.882], atol=1e-12)


def test_rotation_reading_in_plane():
    """chord_in_plane reads the rotation as -(fmech) - 90 deg (1e-15); unknown readings raise."""
    a = Kinematics().coefficients
    b = Kinematics(rotation_reading="chord_in_plane").coefficients
    np.testing.assert_allclose(b[:2], a[:2], atol=0)
    np.testing.assert_allclose(b[2, 1:], -a[2, 1:], atol=0)
    assert b[2, 0] == pytest.approx(-a[2, 0] - math.pi / 2, abs=1e-15)
    with pytest.raises(ValueError, match="rotation_reading"):
        Kinematics(rotation_reading="chord_up")


# --------------------------------------------------------------------------
# phase integration
# --------------------------------------------------------------------------
def test_angles_are_functions_of_phase_not_frequency():
    """At a given phase the joint angles do not depend on the frequency (exactly), rates
    scale with f (1e-14): a frequency change at any phase leaves the wing where it is.
    With a phase integrated through a step from 150 to 260 Hz, the angles change across
    the step by no more than max|rate| dt (continuity), and the rates jump by f2/f1."""
    kin = Kinematics()
    f1, f2 = 0.150, 0.260
    c1, c2 = CMD_ALL.replace(frequency=f1), CMD_ALL.replace(frequency=f2)
    for phase in np.random.default_rng(10).uniform(0, 1, 20):
        for side in (1.0, -1.0):
            a1 = _angles(kin, c1, phase, 0.0, False, side)
            a2 = _angles(kin, c2, phase, 0.0, False, side)
            np.testing.assert_array_equal(a1[[0, 3, 6, 9]], a2[[0, 3, 6, 9]])
            np.testing.assert_allclose(a2[[1, 4, 7]], (f2 / f1) * a1[[1, 4, 7]], rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose(a2[[2, 5, 8]], (f2 / f1) ** 2 * a1[[2, 5, 8]], rtol=1e-14, atol=1e-15)
    # phase integrated through a frequency step at t_s (dp/dt = f), ramp on
    t_s, dt = 7.3, 1e-7
    p_s = 0.2 + f1 * t_s
    before = _angles(kin, c1, p_s - f1 * dt, t_s - dt, True, 1.0)
    after = _angles(kin, c2, p_s + f2 * dt, t_s + dt, True, 1.0)
    max_rate = np.abs(np.concatenate([before[[1, 4, 7]], after[[1, 4, 7]]])).max()
    assert np.abs(after[[0, 3, 6]] - before[[0, 3, 6]]).max() <= 2 * dt * max_rate * 1.01


# --------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------
#: edge name -> (lowest, highest) allowed edge value, REFERENCE / COMMAND_LIMITS
EDGE_LIMITS = {
    "frequency_hz": (150.0, 260.0),
    "mean_stroke_deg": (-20.0, 20.0),  # REFERENCE: pitch mode +-20 deg
    "amplitude": (-0.3, 0.3),
    "amplitude_asym": (-0.1745, 0.1745),  # REFERENCE: |y| <= 0.1745
    "stroke_plane_deg": (-30.0, 30.0),
    "roll_deg": (-20.0, 20.0),  # REFERENCE: +-20 deg
    "rotation_offset_deg": (-20.0, 20.0),
}


@pytest.mark.parametrize("edge", list(EDGE_LIMITS))
def test_command_limits(edge):
    """from_edge accepts the limits themselves and rejects values just outside with a
    CommandError whose message names the edge field and the violated limit."""
    lo, hi = EDGE_LIMITS[edge]
    WingCommand.from_edge(**{edge: lo})
    WingCommand.from_edge(**{edge: hi})
    span = hi - lo
    for bad, limit in ((hi + 1e-3 * span, hi), (lo - 1e-3 * span, lo)):
        with pytest.raises(CommandError) as err:
            WingCommand.from_edge(**{edge: bad})
        msg = str(err.value)
        assert edge in msg, msg
        assert f"{limit:.6g}" in msg, msg


@pytest.mark.parametrize("name", K.COMMAND_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_command_rejects_non_finite(name, bad):
    """NaN and +-inf are rejected with a CommandError naming the field."""
    with pytest.raises(CommandError, match=name):
        WingCommand(**{name: bad})


def test_command_units_and_freezing():
    """from_edge converts Hz and degrees to 1/ms and rad (1e-15), to_edge inverts it,
    as_array follows the field order; WingCommand and Kinematics are frozen."""
    c = WingCommand.from_edge(frequency_hz=220.0, mean_stroke_deg=10.0, roll_deg=-5.0, amplitude_asym=0.05)
    assert c.frequency == pytest.approx(0.220, rel=1e-15)
    assert c.mean_stroke == pytest.approx(math.radians(10.0), rel=1e-15)
    assert c.roll == pytest.approx(math.radians(-5.0), rel=1e-15)
    assert c.frequency_hz == pytest.approx(220.0, rel=1e-15)
    e = c.to_edge()
    assert e["frequency_hz"] == pytest.approx(220.0, rel=1e-15)
    assert e["mean_stroke_deg"] == pytest.approx(10.0, rel=1e-15)
    np.testing.assert_allclose(WingCommand.from_edge(**e).as_array(), c.as_array(), rtol=1e-15, atol=0)
    np.testing.assert_array_equal(c.as_array(), [getattr(c, n) for n in K.COMMAND_FIELDS])
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.frequency = 0.2  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        Kinematics().stroke_plane_tilt = 0.1  # type: ignore[misc]


# --------------------------------------------------------------------------
# compiled kernels vs the numpy references
# --------------------------------------------------------------------------
def test_compiled_poses_match_numpy_reference():
    """wing_poses_at (numba) equals wing_poses_reference (numpy, built from rot_x/y/z and the
    product rule) for random commands, phases and ramp times: angles, R_BW, omega_B and
    domega_B to 1e-12 of their largest entries."""
    rng = np.random.default_rng(16)
    kin = dataclasses.replace(Kinematics(), stroke_plane_tilt=TILT0)
    for i in range(20):
        cmd = WingCommand(
            frequency=rng.uniform(0.15, 0.26), mean_stroke=rng.uniform(-0.34, 0.34), amplitude=rng.uniform(-0.3, 0.3),
            amplitude_asym=rng.uniform(-0.17, 0.17), stroke_plane=rng.uniform(-0.5, 0.5), roll=rng.uniform(-0.34, 0.34),
            rotation_offset=rng.uniform(-0.34, 0.34),
        )
        phase, t = rng.uniform(), (rng.uniform(0.2, 12.0) if i % 2 else None)
        got = K.wing_poses_at(kin, phase, cmd, t=t)
        ref = K.wing_poses_reference(kin, phase, cmd, t=t)
        for name in ("angles", "R_BW", "omega_B", "domega_B"):
            a, b = getattr(got, name), getattr(ref, name)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()), err_msg=name)
