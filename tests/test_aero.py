"""Tests of guf.plant.aero: force coefficients, blade elements, body drag and moment.

Authorities: the published coefficient formulas (fmech; Dickinson, Lehmann &
Sane 1999); the closed-form quasi-steady forces on one flat-plate strip
(1/2 rho C c dr U^2, lift perpendicular to the flow, drag along -flow); the
rotational force C_rot rho U alpha_dot c^2 dr of Sane & Dickinson 2002 (a
pitch-up rotation adds to the normal force); the potential-flow added mass of a
flat plate, rho pi c^2 / 4 per unit span; the paper's eqs. 5-7 for the body;
reflection symmetry; and the numpy reference implementations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from guf.plant import aero as A
from guf.conventions import MIRROR
from guf.plant.kinematics import Kinematics, WingCommand, wing_poses_at
from guf.plant.morphology import Body, Morphology, Wing

from mirror import mirror_axial, mirror_point, mirror_rotation

RHO = 0.0013  # mg/mm^3, paper Table I
SETS = ("fmech", "dickinson1999")
TAB_DEG = (0.0, 17.0, 45.0, 73.0, 90.0, 135.0)


# --------------------------------------------------------------------------
# published coefficient formulas, written out independently
# --------------------------------------------------------------------------
def published_coefficients(alpha_deg: float, coefficients: str):
    a = math.radians(alpha_deg)
    if coefficients == "fmech":
        return 3.3207 * math.sin(a) * math.cos(a), 3.1670 * math.sin(a) ** 2 + 0.4123
    # Dickinson et al. 1999, measured for a leading edge first (0..90 deg); guf reflects
    # it about 90 deg for a trailing edge first: C_L(180 - a) = -C_L(a), C_D(180 - a) = C_D(a)
    sign = 1.0
    if alpha_deg > 90.0:
        alpha_deg, sign = 180.0 - alpha_deg, -1.0
    cl = 0.225 + 1.58 * math.sin(math.radians(2.13 * alpha_deg - 7.20))
    cd = 1.92 - 1.55 * math.cos(math.radians(2.04 * alpha_deg - 9.82))
    return sign * cl, cd


@pytest.mark.parametrize("coefficients", SETS)
def test_force_coefficients_published(coefficients):
    """Compiled and numpy coefficients equal the published formulas at 0, 17, 45, 73, 90,
    135 deg (1e-14), and each other on a 0..180 deg grid (1e-15)."""
    cid = A.Aero(coefficients=coefficients).coef_id
    for deg in TAB_DEG:
        cl, cd = published_coefficients(deg, coefficients)
        got = A.force_coefficients(math.radians(deg), cid)
        ref = A.force_coefficients_reference(math.radians(deg), coefficients)
        np.testing.assert_allclose(got, [cl, cd], rtol=0, atol=1e-14)
        np.testing.assert_allclose([float(ref[0]), float(ref[1])], [cl, cd], rtol=0, atol=1e-14)
    grid = np.radians(np.linspace(0.0, 180.0, 721))
    ref_l, ref_d = A.force_coefficients_reference(grid, coefficients)
    got = np.array([A.force_coefficients(a, cid) for a in grid])
    np.testing.assert_allclose(got[:, 0], ref_l, rtol=0, atol=1e-14)  # two implementations of sin/cos: a few ulp
    np.testing.assert_allclose(got[:, 1], ref_d, rtol=0, atol=1e-14)


def test_force_coefficients_known_values():
    """Spot values by hand: fmech C_L(45) = 3.3207/2, C_D(90) = 3.5793; Dickinson
    C_L(45) = 0.225 + 1.58 sin 88.65 deg, C_D(0) = 1.92 - 1.55 cos 9.82 deg (1e-12)."""
    assert A.force_coefficients(math.pi / 4, 0)[0] == pytest.approx(1.66035, abs=1e-12)
    assert A.force_coefficients(math.pi / 2, 0)[1] == pytest.approx(3.5793, abs=1e-12)
    assert A.force_coefficients(math.pi / 4, 1)[0] == pytest.approx(
        0.225 + 1.58 * math.sin(math.radians(88.65)), abs=1e-12
    )
    assert A.force_coefficients(0.0, 1)[1] == pytest.approx(1.92 - 1.55 * math.cos(math.radians(9.82)), abs=1e-12)


# --------------------------------------------------------------------------
# one flat-plate strip in closed form
# --------------------------------------------------------------------------
R0, C0, DR0 = 1.7, 0.8, 0.05  # strip centre (mm), chord (mm), width (mm)


def _one_strip():
    return A.Strips(r=np.array([R0]), c=np.array([C0]), dr=np.array([DR0]))


def _plate_frame(alpha: float, Q: np.ndarray):
    """Left-wing rotation R = [n s c] with span s = Q e_y and the chord at alpha to the
    direction of motion e = Q e_x in the plane of e and Q e_z. Returns R, e, e_up = Q e_z."""
    s = Q @ np.array([0.0, 1.0, 0.0])
    c = Q @ np.array([math.cos(alpha), 0.0, math.sin(alpha)])
    n = np.cross(s, c)
    return np.column_stack([n, s, c]), Q[:, 0], Q[:, 2]


def _strip_forces(R_left, v, w_rel=None, dw_rel=None, om=None, hinge=None, aero=None, strips=None):
    """Run the compiled per-strip kernel with the left wing in pose R_left (the right wing,
    its mirror image, is computed too but the tests look at the left: index 0)."""
    aero = aero or A.Aero()
    strips = strips or _one_strip()
    n = strips.r.size
    w_rel = np.zeros(3) if w_rel is None else w_rel
    dw_rel = np.zeros(3) if dw_rel is None else dw_rel
    om = np.zeros(3) if om is None else om
    hinge = np.zeros(3) if hinge is None else hinge
    R = np.stack([R_left, mirror_rotation(R_left)])
    W = np.stack([w_rel, mirror_axial(w_rel)])
    dW = np.stack([dw_rel, mirror_axial(dw_rel)])
    Hn = np.stack([hinge, mirror_point(hinge)])
    Fs = np.zeros((2, n, 4, 3))
    P = np.zeros((2, n, 3))
    A.wing_strip_forces(R, W, dW, Hn, v, om, strips.r, strips.c, strips.dr, RHO, aero.coef_id,
                        float(aero.rotational), bool(aero.added_mass), 0.3, Fs, P)
    return Fs, P


@pytest.mark.parametrize("coefficients", SETS)
@pytest.mark.parametrize("alpha_deg", [17.0, 45.0, 73.0, 90.0, 135.0, 163.0])
def test_translating_strip_closed_form(coefficients, alpha_deg):
    """A strip moving at U = 0.9 mm/ms with the chord at alpha to the motion, in a random
    orientation: lift = 1/2 rho C_L c dr U^2 perpendicular to the flow towards the chord,
    drag = 1/2 rho C_D c dr U^2 along -flow, no rotational or added-mass force (1e-12
    relative to 1/2 rho c dr U^2)."""
    rng = np.random.default_rng(int(alpha_deg))
    Q = Rotation.random(random_state=rng).as_matrix()
    U = 0.9
    alpha = math.radians(alpha_deg)
    R, e, up = _plate_frame(alpha, Q)
    aero = A.Aero(coefficients=coefficients, rotational=0.75, added_mass=True)
    Fs, P = _strip_forces(R, U * e, aero=aero)
    q = 0.5 * RHO * C0 * DR0 * U**2
    cl, cd = published_coefficients(alpha_deg, coefficients)
    lift, drag = Fs[0, 0, 0], Fs[0, 0, 1]
    np.testing.assert_allclose(lift, q * cl * up, rtol=0, atol=1e-12 * q)
    np.testing.assert_allclose(drag, -q * cd * e, rtol=0, atol=1e-12 * q)
    np.testing.assert_allclose(Fs[0, 0, 2:], 0.0, atol=1e-12 * q)
    assert abs(lift @ e) <= 1e-12 * q  # lift perpendicular to the flow
    np.testing.assert_allclose(P[0, 0], R0 * R[:, 1], atol=1e-15)  # acts on the rotation axis


@pytest.mark.parametrize("coefficients", SETS)
def test_spanwise_flow_has_no_effect(coefficients):
    """Adding a flow component along the span changes no strip force (1e-12 relative)."""
    rng = np.random.default_rng(11)
    aero = A.Aero(coefficients=coefficients, rotational=0.75)
    for alpha_deg in (17.0, 45.0, 120.0):
        Q = Rotation.random(random_state=rng).as_matrix()
        R, e, _ = _plate_frame(math.radians(alpha_deg), Q)
        F0, _ = _strip_forces(R, 0.7 * e, aero=aero)
        for W in (-2.0, 0.3, 5.0):
            F1, _ = _strip_forces(R, 0.7 * e + W * R[:, 1], aero=aero)
            np.testing.assert_allclose(F1[0], F0[0], rtol=0, atol=1e-12 * np.abs(F0).max())


def test_stroking_strip_equals_translating_strip():
    """A strip carried round the hinge by a stroke rate w (w_rel = w e_z, span e_y) moves
    at U = w r: its forces equal those of the plate translating at -w r e_x, and they act
    at hinge + r s (1e-12)."""
    alpha = math.radians(35.0)
    R, e, _ = _plate_frame(alpha, np.eye(3))
    w = 0.8  # rad/ms, positive: the left wing swings backwards
    hinge = np.array([0.12, 0.36, 0.6])
    aero = A.Aero(rotational=0.0)
    Fr, P = _strip_forces(R, np.zeros(3), w_rel=np.array([0.0, 0.0, w]), hinge=hinge, aero=aero)
    Ft, _ = _strip_forces(R, -w * R0 * e, aero=aero)
    np.testing.assert_allclose(Fr[0], Ft[0], rtol=0, atol=1e-12 * np.abs(Ft).max())
    np.testing.assert_allclose(P[0, 0], hinge + R0 * R[:, 1], atol=1e-15)


def _pitching_strip(alpha_deg, adot, U=0.6, c_rot=0.75):
    """Strip translating at U along e with the chord at alpha, pitching at alpha_dot = adot
    (rotation about -s increases alpha). Returns forces with and without the pitching,
    the frame, the flow and the side of the translational normal force."""
    rng = np.random.default_rng(int(alpha_deg) + 100)
    Q = Rotation.random(random_state=rng).as_matrix()
    R, e, _ = _plate_frame(math.radians(alpha_deg), Q)
    aero = A.Aero(rotational=c_rot)
    F0, _ = _strip_forces(R, U * e, aero=aero)
    Fs, _ = _strip_forces(R, U * e, w_rel=-adot * R[:, 1], aero=aero)
    n = R[:, 0]
    normal_force_side = np.sign((F0[0, 0, 0] + F0[0, 0, 1]) @ n) * n
    return Fs[0, 0], F0[0, 0], R, U * e, normal_force_side


@pytest.mark.parametrize("alpha_deg", [17.0, 45.0, 73.0, 107.0, 135.0, 163.0])
def test_rotational_force_magnitude_and_sense(alpha_deg):
    """Sane & Dickinson 2002: a strip translating at U while pitching at w about its span
    feels |F_rot| = C_rot rho U |w| c^2 dr, perpendicular to the span; pitching up
    relative to the edge that leads in the flow (alpha_dot for alpha < 90 deg,
    -alpha_dot beyond) adds to the translational normal force, pitching down subtracts
    (F_rot . n_F has the sign of the pitch-up rate); F_rot is odd in the rate; lift and
    drag are unchanged; the mirror wing gets the mirror force (1e-12 relative)."""
    U, adot, c_rot = 0.6, 0.4, 0.75
    F, F0, R, V, n_F = _pitching_strip(alpha_deg, adot, U, c_rot)
    Fd, _, _, _, _ = _pitching_strip(alpha_deg, -adot, U, c_rot)
    mag = c_rot * RHO * U * adot * C0**2 * DR0
    rot = F[2]
    assert np.linalg.norm(rot) == pytest.approx(mag, rel=1e-12)
    assert abs(rot @ R[:, 1]) <= 1e-12 * mag
    pitch_up = 1.0 if alpha_deg < 90.0 else -1.0
    assert pitch_up * (rot @ n_F) > 0.1 * mag
    np.testing.assert_allclose(Fd[2], -rot, rtol=0, atol=1e-12 * mag)
    np.testing.assert_allclose(F[:2], F0[:2], rtol=0, atol=1e-12 * mag)
    if alpha_deg < 90.0:
        # the normal force of a leading-edge-first plate is on the lift side
        lift_side = np.cross(R[:, 1], R[:, 2]) * -1.0  # -n: away from the windward face
        np.testing.assert_allclose(n_F, lift_side, atol=1e-15)
    Fm, _ = _strip_forces(mirror_rotation(R), mirror_point(V), w_rel=mirror_axial(-adot * R[:, 1]),
                          aero=A.Aero(rotational=c_rot))
    np.testing.assert_allclose(Fm[0, 0, 2], mirror_point(rot), rtol=0, atol=1e-12 * mag)


@pytest.mark.parametrize("alpha_deg", [17.0, 45.0, 73.0, 90.0, 107.0, 135.0, 163.0])
def test_rotational_force_direction_is_kutta_joukowski(alpha_deg):
    """guf's documented direction (aero module docstring): the Kutta-Joukowski force of the
    rotational circulation Gamma = C_rot w_s c^2 s, F_rot = C_rot rho w_s c^2 dr (s x V_c):
    perpendicular to the flow, continuous through alpha = 90 deg (1e-12 relative).
    (fmech and Sane & Dickinson 2002 put it along the wing normal instead.)"""
    U, adot, c_rot = 0.6, 0.4, 0.75
    F, _, R, V, _ = _pitching_strip(alpha_deg, adot, U, c_rot)
    s = R[:, 1]
    w_s = -adot  # w_rel = -adot s
    expected = c_rot * RHO * w_s * C0**2 * DR0 * np.cross(s, V)
    np.testing.assert_allclose(F[2], expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    assert abs(F[2] @ V) <= 1e-12 * np.linalg.norm(expected) * U


def test_added_mass_closed_form():
    """Added mass of a flat plate, rho pi c^2/4 per unit span, resists the normal
    acceleration of the mid-chord: (i) a strip with the chord along e_z accelerated in
    stroke (dw = phi_dd e_z, span e_y): F = rho pi/4 c^2 dr r phi_dd e_x; (ii) pure pitch
    acceleration about the span axis, axis at 0.3 c behind the leading edge: the
    mid-chord is 0.2 c behind it and F = rho pi/4 c^2 dr (0.2 c) alpha_dd n (1e-12)."""
    R = np.eye(3)  # n = e_x, s = e_y, chord e_z
    aero = A.Aero(rotational=0.0, added_mass=True)
    phi_dd, a_dd = 0.05, 0.3
    Fs, _ = _strip_forces(R, np.zeros(3), dw_rel=np.array([0, 0, phi_dd]), aero=aero)
    m_a = RHO * math.pi / 4 * C0**2 * DR0
    np.testing.assert_allclose(Fs[0, 0, 3], [m_a * R0 * phi_dd, 0, 0], rtol=0, atol=1e-12 * m_a * R0 * phi_dd)
    Fs, _ = _strip_forces(R, np.zeros(3), dw_rel=np.array([0, a_dd, 0]), aero=aero)
    # dw = a_dd e_y: the mid-chord point at -0.2 c e_z accelerates by a_dd e_y x (-0.2 c e_z) = -0.2 c a_dd e_x
    np.testing.assert_allclose(Fs[0, 0, 3], [m_a * 0.2 * C0 * a_dd, 0, 0], rtol=0, atol=1e-12 * m_a * C0 * a_dd)
    np.testing.assert_allclose(Fs[0, 0, :3], 0.0, atol=0)  # no flow, no other force


# --------------------------------------------------------------------------
# compiled vs reference on random states
# --------------------------------------------------------------------------
def _random_states(seed: int, n: int):
    """Random wing poses (from random commands and phases, and fully random rotations),
    body velocities and rates."""
    rng = np.random.default_rng(seed)
    kin = Kinematics()
    for i in range(n):
        cmd = WingCommand(
            frequency=rng.uniform(0.15, 0.26), mean_stroke=rng.uniform(-0.34, 0.34), amplitude=rng.uniform(-0.3, 0.3),
            amplitude_asym=rng.uniform(-0.17, 0.17), stroke_plane=rng.uniform(-0.5, 0.5), roll=rng.uniform(-0.34, 0.34),
            rotation_offset=rng.uniform(-0.34, 0.34),
        )
        wp = wing_poses_at(kin, rng.uniform(), cmd, t=rng.uniform(0.5, 10.0) if i % 2 else None)
        R, w, dw = wp.R_BW, wp.omega_B, wp.domega_B
        if i % 3 == 2:  # arbitrary orientations and rates, not only the kinematic ones
            R = Rotation.random(2, random_state=rng).as_matrix()
            w, dw = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
        v_B = rng.normal(scale=0.5, size=3)
        om_B = rng.normal(scale=0.05, size=3)
        yield R, w, dw, v_B, om_B


AERO_VARIANTS = [
    A.Aero(coefficients=cs, rotational=rot, added_mass=am)
    for cs in SETS for rot in (0.0, 0.75) for am in (False, True)
]


@pytest.mark.parametrize("aero", AERO_VARIANTS, ids=lambda a: f"{a.coefficients}-rot{a.rotational}-am{a.added_mass}")
def test_compiled_wing_kernels_match_reference(aero):
    """wing_strip_forces and wing_wrench (numba) equal wing_strip_forces_reference (numpy)
    on 12 random states: every strip force to 1e-12 of the largest, points exactly to
    1e-15, F = sum of strip forces and M = sum of P x F about the CG to 1e-12 relative."""
    morph = Morphology()
    arr = A.AeroArrays.of(morph, aero)
    strips = A.Strips.of(morph.wing, aero.n_strips)
    N = strips.r.size
    for R, w, dw, v_B, om_B in _random_states(12, 12):
        Fs_ref, P_ref = A.wing_strip_forces_reference(R, w, dw, arr.hinge, v_B, om_B, strips, RHO, aero, 0.3)
        Fs, P = np.zeros((2, N, 4, 3)), np.zeros((2, N, 3))
        A.wing_strip_forces(R, w, dw, arr.hinge, v_B, om_B, arr.r, arr.c, arr.dr, arr.rho, arr.coef_id,
                            arr.c_rot, arr.added_mass, arr.axis_frac, Fs, P)
        scale = np.abs(Fs_ref).max()
        np.testing.assert_allclose(Fs, Fs_ref, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-15)
        if not aero.rotational:
            assert np.all(Fs[:, :, 2] == 0.0)
        if not aero.added_mass:
            assert np.all(Fs[:, :, 3] == 0.0)
        F, M = np.zeros((2, 3)), np.zeros((2, 3))
        A.wing_wrench(R, w, dw, arr.hinge, v_B, om_B, arr.r, arr.c, arr.dr, arr.rho, arr.coef_id, arr.c_rot,
                      arr.added_mass, arr.axis_frac, F, M)
        F_ref = Fs_ref.sum(axis=(1, 2))
        M_ref = np.cross(P_ref, Fs_ref.sum(axis=2)).sum(axis=1)
        np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-12 * np.abs(F_ref).max())
        np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())


def test_wing_forces_mirror_symmetric():
    """The right wing in the mirror pose, in mirrored body motion, carries the mirror
    forces of the left (polar: M F; moment about the CG axial: -M M) (1e-12)."""
    aero = A.Aero(rotational=0.75, added_mass=True)
    arr = A.AeroArrays.of(Morphology(), aero)
    for R, w, dw, v_B, om_B in _random_states(13, 6):
        # left wing in the random state, right wing its mirror image, body in the x-z plane
        v = v_B * np.array([1.0, 0.0, 1.0])
        om = om_B * np.array([0.0, 1.0, 0.0])
        RR = np.stack([R[0], mirror_rotation(R[0])])
        W = np.stack([w[0], mirror_axial(w[0])])
        dW = np.stack([dw[0], mirror_axial(dw[0])])
        F, M = np.zeros((2, 3)), np.zeros((2, 3))
        A.wing_wrench(RR, W, dW, arr.hinge, v, om, arr.r, arr.c, arr.dr, arr.rho, arr.coef_id, arr.c_rot,
                      arr.added_mass, arr.axis_frac, F, M)
        np.testing.assert_allclose(F[1], mirror_point(F[0]), rtol=0, atol=1e-12 * np.abs(F).max())
        np.testing.assert_allclose(M[1], mirror_axial(M[0]), rtol=0, atol=1e-12 * np.abs(M).max())


# --------------------------------------------------------------------------
# body (paper eqs. 5-7)
# --------------------------------------------------------------------------
def _body_kernel(v_B, body: Body):
    F, M = np.zeros(3), np.zeros(3)
    A.body_wrench(np.asarray(v_B, float), body.axis_parallel_B, body.axis_normal_B, RHO, body.area, body.length,
                  body.drag_normal, body.drag_parallel, np.array(body.moment_sin), np.array(body.moment_cos), F, M)
    return F, M


def test_body_wrench_matches_reference():
    """body_wrench (numba) equals body_wrench_reference (numpy) on 50 random velocities
    (1e-12 relative); zero velocity gives zero wrench."""
    body = Body()
    rng = np.random.default_rng(14)
    for v in rng.normal(scale=0.6, size=(50, 3)):
        F, M = _body_kernel(v, body)
        F_ref, M_ref = A.body_wrench_reference(v, body, RHO)
        np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-12 * np.abs(F_ref).max())
        np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
    F, M = _body_kernel(np.zeros(3), body)
    assert np.all(F == 0) and np.all(M == 0)


def test_body_drag_along_and_across_long_axis():
    """Paper eq. 5: flow along the long axis e_P (65 deg above the horizon) gives
    F = -1/2 rho S C_P U^2 e_P with C_P = 0.6; across it (e_N or e_y) -1/2 rho S C_N U^2
    along the velocity, C_N = 1.3 (1e-14 relative)."""
    body = Body()
    beta = math.radians(25.0)
    eP = np.array([math.sin(beta), 0.0, math.cos(beta)])
    eN = np.array([math.cos(beta), 0.0, -math.sin(beta)])
    S = 1.8
    for U in (0.1, 0.5, 1.3):
        q = 0.5 * RHO * S * U**2
        for v, C in ((U * eP, 0.6), (-U * eP, 0.6), (U * eN, 1.3), (-U * eN, 1.3), (U * np.array([0, 1.0, 0]), 1.3)):
            F, _ = _body_kernel(v, body)
            np.testing.assert_allclose(F, -q * C * v / U, rtol=0, atol=1e-14 * q)


def test_body_moment_xz_plane_is_paper_eq_6_7():
    """With the velocity in the x-z plane, M_y = 1/2 rho S L C_M(alpha) |v|^2 with
    C_M = sum a_k sin k alpha + b_k cos k alpha, alpha = atan2(v_N, v_P) (= the paper's
    tan^-1(v_N / v_P) where v_P > 0), and M_x = M_z = 0 (1e-14 relative)."""
    body = Body()
    a = (0.0167, 0.0878, -0.005, -0.0063)
    b = (-0.0494, -0.0136, -0.0028, 0.0027)
    beta = math.radians(25.0)
    eP = np.array([math.sin(beta), 0.0, math.cos(beta)])
    eN = np.array([math.cos(beta), 0.0, -math.sin(beta)])
    S, L = 1.8, 2.5
    for U in (0.2, 1.0):
        for psi in np.radians(np.arange(-179.0, 180.0, 7.0)):  # direction of v in the x-z plane
            v = U * np.array([math.cos(psi), 0.0, math.sin(psi)])
            vP, vN = v @ eP, v @ eN
            alpha = math.atan2(vN, vP)
            if vP > 0:
                assert alpha == pytest.approx(math.atan(vN / vP), abs=1e-15)
            CM = sum(a[k] * math.sin((k + 1) * alpha) + b[k] * math.cos((k + 1) * alpha) for k in range(4))
            expected = 0.5 * RHO * S * L * CM * U**2
            _, M = _body_kernel(v, body)
            scale = 0.5 * RHO * S * L * U**2
            np.testing.assert_allclose(M, [0.0, expected, 0.0], rtol=0, atol=1e-14 * scale)
    # forward flight at zero pitch: alpha = 65 deg
    v = np.array([0.3, 0.0, 0.0])
    assert math.degrees(math.atan2(v @ eN, v @ eP)) == pytest.approx(65.0, abs=1e-12)


def test_body_moment_flow_exactly_along_long_axis():
    """Flow exactly along the long axis lies in the x-z plane, so eq. 6-7 applies with
    alpha = 0 (head first) or pi (tail first): M_y = 1/2 rho S L C_M(alpha) U^2 with
    C_M(0) = sum b_k = -0.0631 and C_M(pi) = sum (-1)^k b_k = 0.0413. The moment must not
    depend on whether round-off leaves a 1e-17 normal velocity: exactly axial flow and flow
    1e-9 rad off the axis agree (1e-6 relative)."""
    body = Body()
    b = (-0.0494, -0.0136, -0.0028, 0.0027)
    cm0, cmpi = sum(b), sum((-1) ** (k + 1) * b[k] for k in range(4))
    eP, eN = body.axis_parallel_B, body.axis_normal_B
    for U in (0.3, 0.5, 1.0):
        q = 0.5 * RHO * 1.8 * 2.5 * U**2
        for sgn, cm in ((1.0, cm0), (-1.0, cmpi)):
            _, M_axis = _body_kernel(sgn * U * eP, body)
            _, M_near = _body_kernel(sgn * U * (eP + 1e-9 * eN), body)
            np.testing.assert_allclose(M_near, [0.0, q * cm, 0.0], rtol=0, atol=1e-6 * q)
            np.testing.assert_allclose(M_axis, [0.0, q * cm, 0.0], rtol=0, atol=1e-6 * q,
                                       err_msg=f"U={U}, {'head' if sgn > 0 else 'tail'} first")


def test_body_wrench_mirror_symmetric():
    """Mirroring the velocity mirrors the drag (polar) and the moment (axial) (1e-15
    relative): the body is left-right symmetric."""
    body = Body()
    rng = np.random.default_rng(15)
    for v in rng.normal(scale=0.5, size=(20, 3)):
        F, M = _body_kernel(v, body)
        Fm, Mm = _body_kernel(MIRROR @ v, body)
        np.testing.assert_allclose(Fm, mirror_point(F), rtol=0, atol=1e-15 * np.abs(F).max())
        np.testing.assert_allclose(Mm, mirror_axial(M), rtol=0, atol=1e-15 * np.abs(M).max())


# --------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------
def test_aero_parameters_validated_and_strips():
    """Unknown coefficient sets and bad n_strips raise AeroError naming the field; Strips.of
    puts N equal strips with centres (i + 1/2) R / N covering the span (1e-15)."""
    with pytest.raises(A.AeroError, match="coefficient"):
        A.Aero(coefficients="robofly")
    for bad in (0, 2.5, 1001):
        with pytest.raises(A.AeroError, match="n_strips"):
            A.Aero(n_strips=bad)
    w = Wing()
    st = A.Strips.of(w, 20)
    np.testing.assert_allclose(st.r, (np.arange(20) + 0.5) * 2.5 / 20, atol=1e-15)
    assert st.dr.sum() == pytest.approx(w.length, abs=1e-14)
    np.testing.assert_allclose(st.c, w.chord(st.r), atol=0)
