"""Tests of guf.plant.dynamics: the free body carrying two prescribed wings.

* the compiled kernel against the plain-NumPy reference (1e-12 relative);
* both against an independent engine, MuJoCo, for random states (1e-8 relative),
  in 6 DOF and held in the longitudinal (x-z) plane;
* conservation of linear momentum and of angular momentum about the system CG
  while flapping with the real kinematics, no aerodynamics, no gravity, RK4
  (1e-9 relative to the peak momentum of the wings' motion relative to the body);
* free fall with still wings (1e-9 relative to the drop) and of the system CG
  while flapping.

The RK4 integrator without aerodynamics (tests/integrators.py), the momentum and CG diagnostics and the
NumPy reference (tests/dynamics_reference.py) live with the tests: the library does not use them.

All random draws use fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from guf.plant import dynamics as dyn
from guf.conventions import G_MM_MS2, MIRROR, quat_from_pitch, quat_to_matrix
from guf.plant.dynamics import MassArrays
from guf.plant.kinematics import Kinematics, WingCommand, wing_poses
from guf.plant.morphology import Morphology, Wing

import dynamics_reference as dref
import integrators as integ

mujoco = pytest.importorskip("mujoco")


# ---------------------------------------------------------------------------
# random draws
# ---------------------------------------------------------------------------
def random_quat(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def random_inertia(rng, scale: float) -> np.ndarray:
    """A physical inertia tensor: principal moments (b+c, a+c, a+b) with a, b, c > 0, randomly rotated."""
    a, b, c = scale * rng.uniform(0.2, 1.0, size=3)
    R = quat_to_matrix(random_quat(rng))
    return R @ np.diag([b + c, a + c, a + b]) @ R.T


def fly_mass_arrays() -> MassArrays:
    """The default fly, with the wing inertia made physically consistent for MuJoCo.

    fmech's wing inertia has Ixx = 2.162e-3 while the other two principal
    moments sum to 2.1615e-3, violating the triangle inequality by 0.02 % (MuJoCo
    refuses it). Here Ixx is set to that sum: the flat-plate value.
    """
    w = Wing()
    I = np.array(w.inertia_W)
    I[0, 0] = I[1, 1] + I[2, 2]
    morph = Morphology(wing=Wing(inertia_W=tuple(map(tuple, I))))
    return MassArrays.of(morph)


def random_mass_arrays(rng) -> MassArrays:
    """Random fly-like bodies; the two wings need not be mirror images."""
    return MassArrays(
        m_b=rng.uniform(0.5, 1.5),
        I_b=random_inertia(rng, 0.2),
        m_w=rng.uniform(0.005, 0.05),
        I_w=np.stack([random_inertia(rng, 2e-3), random_inertia(rng, 2e-3)]),
        cg_w=rng.uniform(-1.0, 1.0, size=(2, 3)) + np.array([[0.0, 1.3, 0.0], [0.0, -1.3, 0.0]]),
        hinge=rng.uniform(-0.5, 0.5, size=(2, 3)),
    )


def random_wings(rng):
    """Random wing poses relative to the body: R_BW (2,3,3), w, dw (2,3) in B."""
    qw = np.stack([random_quat(rng), random_quat(rng)])
    R = np.stack([quat_to_matrix(q) for q in qw])
    w = rng.normal(scale=1.5, size=(2, 3))  # rad/ms, about a real wingbeat's peak
    dw = rng.normal(scale=15.0, size=(2, 3))  # rad/ms^2
    return qw, R, w, dw


def ours(ma: MassArrays, R_WB, R, w, dw, omega_B, F_W, T_W, longitudinal=False, g=G_MM_MS2):
    """Our body accelerations with gravity plus an external wrench F_W, T_W (world frame, at the body CG)."""
    c = np.empty((2, 3))
    dyn.wing_cgs(R, ma.cg_w, ma.hinge, c)
    Fg = np.empty(3)
    Mg = np.empty(3)
    dyn.gravity_wrench(R_WB, ma.m_b, ma.m_w, c, g, Fg, Mg)
    F_B = Fg + R_WB.T @ F_W
    M_B = Mg + R_WB.T @ T_W
    a = np.empty(3)
    dom = np.empty(3)
    integ.body_accelerations(ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, R, w, dw, omega_B, F_B, M_B,
                           longitudinal, a, dom)
    return a, dom, F_B, M_B


def rel_err(x, ref, scale=None) -> float:
    s = np.linalg.norm(ref) if scale is None else scale
    return float(np.linalg.norm(np.asarray(x) - np.asarray(ref)) / s)


# ---------------------------------------------------------------------------
# compiled kernel vs NumPy reference
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("longitudinal", [False, True])
def test_kernel_matches_reference(longitudinal):
    """Tolerance: 1e-12 relative (each of a and domega against its own norm)."""
    rng = np.random.default_rng(1234)
    worst = 0.0
    for k in range(50):
        ma = fly_mass_arrays() if k % 2 == 0 else random_mass_arrays(rng)
        _, R, w, dw = random_wings(rng)
        omega = rng.normal(scale=0.5, size=3)
        F = rng.normal(scale=0.01, size=3)
        M = rng.normal(scale=0.01, size=3)
        if longitudinal:
            omega[[0, 2]] = 0.0
        args = (ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, R, w, dw, omega, F, M)
        a = np.empty(3)
        dom = np.empty(3)
        integ.body_accelerations(*args, longitudinal, a, dom)
        a_ref, dom_ref = dref.body_accelerations_reference(*args, longitudinal=longitudinal)
        worst = max(worst, rel_err(a, a_ref), rel_err(dom, dom_ref))
        # the assembled mass matrix is symmetric positive definite
        A = np.empty((6, 6))
        b = np.empty(6)
        dref.mass_matrix_rhs(*args, A, b)
        assert np.allclose(A, A.T, rtol=0, atol=1e-15 * np.abs(A).max())
        assert np.linalg.eigvalsh(A).min() > 0
        if longitudinal:
            assert a[1] == 0.0 and dom[0] == 0.0 and dom[2] == 0.0
    print(f"kernel vs reference: worst relative difference {worst:.2e}")
    assert worst < 1e-12


def test_longitudinal_equals_full_for_mirror_symmetric_motion():
    """Mirror-symmetric wings and an in-plane state: the 6-DOF solution stays in plane
    and equals the longitudinal one. Tolerance 1e-12 relative."""
    rng = np.random.default_rng(7)
    ma = MassArrays.of(Morphology())
    for _ in range(20):
        _, R, w, dw = random_wings(rng)
        # right wing = mirror of the left: R -> M R M, axial vectors -> -M w
        R[1] = MIRROR @ R[0] @ MIRROR
        w[1] = -MIRROR @ w[0]
        dw[1] = -MIRROR @ dw[0]
        theta = rng.uniform(-1.0, 1.0)
        R_WB = quat_to_matrix(quat_from_pitch(theta))
        omega = np.array([0.0, rng.normal(scale=0.3), 0.0])
        F_W = rng.normal(scale=0.01, size=3) * np.array([1.0, 0.0, 1.0])
        T_W = rng.normal(scale=0.01, size=3) * np.array([0.0, 1.0, 0.0])
        a6, d6, _, _ = ours(ma, R_WB, R, w, dw, omega, F_W, T_W, longitudinal=False)
        a3, d3, _, _ = ours(ma, R_WB, R, w, dw, omega, F_W, T_W, longitudinal=True)
        scale = np.linalg.norm(a6)
        assert abs(a6[1]) < 1e-12 * scale
        assert abs(d6[0]) < 1e-12 * np.linalg.norm(d6) and abs(d6[2]) < 1e-12 * np.linalg.norm(d6)
        assert rel_err(a3, a6) < 1e-12 and rel_err(d3, d6) < 1e-12


def test_quat_derivative():
    """qdot = 0.5 q (x) (0, omega_B) makes dR_WB/dt = R_WB [omega_B]x. Tolerance 1e-8 (central difference)."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = random_quat(rng)
        om = rng.normal(size=3)
        qd = np.empty(4)
        dyn.quat_derivative(q, om, qd)
        h = 1e-5
        dR = (quat_to_matrix(q + h * qd) - quat_to_matrix(q - h * qd)) / (2 * h)
        skew = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
        assert np.abs(dR - quat_to_matrix(q) @ skew).max() < 1e-8 * np.linalg.norm(om)
        assert abs(q @ qd) < 1e-15  # the norm is conserved


# ---------------------------------------------------------------------------
# MuJoCo as an independent engine
# ---------------------------------------------------------------------------
def _fullinertia(I: np.ndarray) -> str:
    # MuJoCo's fullinertia order: Ixx Iyy Izz Ixy Ixz Iyz
    return " ".join(f"{I[i, j]:.17g}" for i, j in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)])


def _vec(v) -> str:
    return " ".join(f"{x:.17g}" for x in v)


def mjcf(ma: MassArrays, longitudinal: bool, g: float = G_MM_MS2) -> str:
    """The 3-body fly in MJCF (mg, mm, ms: MuJoCo is unit agnostic).

    The body's frame is at its CG (inertial pos 0) with fullinertia = I_b in B.
    Each wing is a child body whose frame sits at the hinge (body pos = hinge)
    with identity rest orientation, so its ball-joint quaternion is R_BW; its
    inertial pos is the CG in the wing's own frame and fullinertia the wing's
    inertia in that frame (already mirrored for the right wing in MassArrays).
    No geoms (hence no contacts), no damping, armature, springs or friction.
    Longitudinal: slide x, slide z, hinge y (in that order, anchored at the body
    origin) replace the free joint, so qpos = (x, z, theta) with R_WB = Ry(theta).
    """
    if longitudinal:
        joints = ('<joint name="x" type="slide" axis="1 0 0"/>'
                  '<joint name="z" type="slide" axis="0 0 1"/>'
                  '<joint name="pitch" type="hinge" axis="0 1 0"/>')
    else:
        joints = '<freejoint name="free"/>'
    wings = ""
    for i, name in enumerate(("left", "right")):
        wings += (
            f'<body name="{name}" pos="{_vec(ma.hinge[i])}">'
            f'<joint name="{name}" type="ball" damping="0" armature="0"/>'
            f'<inertial pos="{_vec(ma.cg_w[i])}" mass="{ma.m_w:.17g}" fullinertia="{_fullinertia(ma.I_w[i])}"/>'
            "</body>"
        )
    return (
        '<mujoco model="guf-fly">'
        f'<option gravity="0 0 {-g:.17g}"><flag contact="disable"/></option>'
        "<worldbody>"
        f'<body name="body" pos="0 0 0">{joints}'
        f'<inertial pos="0 0 0" mass="{ma.m_b:.17g}" fullinertia="{_fullinertia(ma.I_b)}"/>'
        f"{wings}</body>"
        "</worldbody></mujoco>"
    )


def mujoco_accelerations(ma, longitudinal, p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W):
    """Body accelerations from MuJoCo with the wing-joint accelerations prescribed.

    Returns (qacc of the body's joints, data, model). Conversions to MuJoCo:

    * free joint: qpos = (p_W, q_WB); qvel = (v_W: CG velocity in the world
      frame (body origin = CG), omega_B: angular velocity in the body's local
      frame). qacc = (d v_W/dt in W, d omega_B/dt in B).
    * ball joint: qpos = quaternion of R_BW (child relative to parent, scalar
      first, same convention as guf); qvel = the relative angular velocity in
      the child (wing) frame, R_BW^T w_B; qacc = d/dt (R^T w_B)
      = Rdot^T w_B + R^T dw_B = -R^T (w_B x w_B) + R^T dw_B = R^T dw_B.
    * xfrc_applied[body] = (force, torque), both in the world frame, applied at
      the body's CoM (d.xipos) -- here the body CG.
    """
    m = mujoco.MjModel.from_xml_string(mjcf(ma, longitudinal))
    d = mujoco.MjData(m)
    nb = 3 if longitudinal else 6  # dofs of the body's joints, then 3 per wing
    if longitudinal:
        R_WB = quat_to_matrix(q_WB)
        theta = math.atan2(R_WB[0, 2], R_WB[0, 0])
        d.qpos[:3] = [p_W[0], p_W[2], theta]
        d.qvel[:3] = [v_W[0], v_W[2], omega_B[1]]
        iq = 3
    else:
        d.qpos[:3] = p_W
        d.qpos[3:7] = q_WB
        d.qvel[:3] = v_W
        d.qvel[3:6] = omega_B
        iq = 7
    qacc_w = np.empty(6)
    for i in range(2):
        d.qpos[iq + 4 * i: iq + 4 * i + 4] = qw[i]
        d.qvel[nb + 3 * i: nb + 3 * i + 3] = R[i].T @ w[i]
        qacc_w[3 * i: 3 * i + 3] = R[i].T @ dw[i]
    bid = m.body("body").id
    d.xfrc_applied[bid, :3] = F_W
    d.xfrc_applied[bid, 3:] = T_W
    mujoco.mj_forward(m, d)

    # --- the conversions, checked on MuJoCo's own kinematics ---
    R_WB = quat_to_matrix(q_WB)
    assert np.allclose(d.xpos[bid], p_W, atol=1e-13) and np.allclose(d.xipos[bid], p_W, atol=1e-13)
    assert np.allclose(d.xmat[bid].reshape(3, 3), R_WB, atol=1e-13)
    vel = np.empty(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, bid, vel, 0)  # (angular, linear) in W, at the CoM
    assert np.allclose(vel[:3], R_WB @ omega_B, atol=1e-12) and np.allclose(vel[3:], v_W, atol=1e-12)
    c = np.empty((2, 3))
    dyn.wing_cgs(R, ma.cg_w, ma.hinge, c)
    for i, name in enumerate(("left", "right")):
        wid = m.body(name).id
        assert np.allclose(d.xmat[wid].reshape(3, 3), R_WB @ R[i], atol=1e-12)
        assert np.allclose(d.xipos[wid], p_W + R_WB @ c[i], atol=1e-12)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, wid, vel, 0)
        assert np.allclose(vel[:3], R_WB @ (omega_B + w[i]), atol=1e-12)

    # generalized force of the applied wrench: J^T (F, T) at the body CoM.
    # MuJoCo accumulates xfrc_applied into qfrc_smooth = applied - bias (no
    # passive or actuator forces here); check that it equals mj_applyFT at xipos.
    qfrc_x = np.zeros(m.nv)
    mujoco.mj_applyFT(m, d, np.asarray(F_W, float), np.asarray(T_W, float), d.xipos[bid].copy(), bid, qfrc_x)
    rhs = qfrc_x - d.qfrc_bias
    assert np.allclose(rhs, d.qfrc_smooth, rtol=0, atol=1e-14 * max(1.0, np.abs(rhs).max()))

    Mfull = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, Mfull)
    # M qacc + bias = qfrc: body rows with the wing accelerations prescribed
    qacc_b = np.linalg.solve(Mfull[:nb, :nb], rhs[:nb] - Mfull[:nb, nb:] @ qacc_w)
    return qacc_b


def _random_case(rng, ma, longitudinal):
    p_W = rng.normal(scale=10.0, size=3)
    v_W = rng.normal(scale=1.0, size=3)
    omega_B = rng.normal(scale=0.5, size=3)
    if longitudinal:
        q_WB = quat_from_pitch(rng.uniform(-math.pi, math.pi))
        p_W[1] = 0.0
        v_W[1] = 0.0
        omega_B[[0, 2]] = 0.0
    else:
        q_WB = random_quat(rng)
    qw, R, w, dw = random_wings(rng)
    F_W = rng.normal(scale=0.02, size=3)  # mN, about twice the fly's weight
    T_W = rng.normal(scale=0.02, size=3)  # uN*m
    return p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W


@pytest.mark.parametrize("wrench", [False, True], ids=["gravity", "gravity+wrench"])
@pytest.mark.parametrize("which", ["fly", "random"])
def test_against_mujoco_free(which, wrench):
    """6 DOF: body acceleration (a in B, domega in B) vs MuJoCo, 1e-8 relative."""
    rng = np.random.default_rng(2024 + 17 * wrench + (which == "random"))
    worst = 0.0
    for _ in range(20):
        ma = fly_mass_arrays() if which == "fly" else random_mass_arrays(rng)
        p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W = _random_case(rng, ma, False)
        if not wrench:
            F_W[:] = 0.0
            T_W[:] = 0.0
        qacc = mujoco_accelerations(ma, False, p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W)
        R_WB = quat_to_matrix(q_WB)
        a_B, dom_B, F_B, M_B = ours(ma, R_WB, R, w, dw, omega_B, F_W, T_W)
        a_mj = R_WB.T @ qacc[:3]  # free-joint linear qacc is the CG acceleration in W
        dom_mj = qacc[3:6]  # free-joint angular qacc is d omega_B / dt in B
        e = max(rel_err(a_B, a_mj), rel_err(dom_B, dom_mj))
        worst = max(worst, e)
        assert e < 1e-8
        # the reference agrees too
        a_r, d_r = dref.body_accelerations_reference(ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, R, w, dw,
                                                    omega_B, F_B, M_B)
        assert rel_err(a_r, a_mj) < 1e-8 and rel_err(d_r, dom_mj) < 1e-8
    print(f"MuJoCo free ({which}, wrench={wrench}): worst relative difference {worst:.2e}")


@pytest.mark.parametrize("which", ["fly", "random"])
def test_against_mujoco_longitudinal(which):
    """Held in the x-z plane (MuJoCo: slide x, slide z, hinge y): (x'', z'', theta'') vs
    ours, 1e-8 relative; a random 3-D wrench and random (asymmetric) wing motion,
    whose out-of-plane parts the guide absorbs."""
    rng = np.random.default_rng(99 + (which == "random"))
    worst = 0.0
    for _ in range(20):
        ma = fly_mass_arrays() if which == "fly" else random_mass_arrays(rng)
        p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W = _random_case(rng, ma, True)
        qacc = mujoco_accelerations(ma, True, p_W, q_WB, v_W, omega_B, qw, R, w, dw, F_W, T_W)
        R_WB = quat_to_matrix(q_WB)
        a_B, dom_B, _, _ = ours(ma, R_WB, R, w, dw, omega_B, F_W, T_W, longitudinal=True)
        a_W = R_WB @ a_B
        assert abs(a_W[1]) < 1e-15 * np.linalg.norm(a_W) and dom_B[0] == 0.0 and dom_B[2] == 0.0
        e = max(rel_err(a_W[[0, 2]], qacc[:2]), abs(dom_B[1] - qacc[2]) / abs(qacc[2]))
        worst = max(worst, e)
        assert e < 1e-8
    print(f"MuJoCo longitudinal ({which}): worst relative difference {worst:.2e}")


# ---------------------------------------------------------------------------
# integration: conservation and free fall
# ---------------------------------------------------------------------------
#: start time of the flapping runs (ms). The start-up ramp s = 1 - exp(-(t/tau)^2)
#: is only C^1 at t = 0: guf.plant.kinematics.ramp returns s'' = 0 at t = 0 exactly but
#: 2/tau^2 just after, so an RK4 step whose first stage sits at t = 0 sees the
#: wrong (left-hand) wing acceleration and makes an O(dt) error once (about 1e-3
#: of the wing momentum at 50 steps per beat, 8e-5 at 800). Starting at
#: t0 = 1e-9 ms takes the right-hand limit; the wings are then at rest to 1e-19.
T0 = 1e-9


def _flap_run(steps_per_beat, n_beats, y0, longitudinal=False, command=WingCommand(), g=0.0, stride=1):
    ma = MassArrays.of(Morphology())
    kin = Kinematics()
    cmd = command.as_array()
    f = command.frequency
    dt = 1.0 / f / steps_per_beat
    n = steps_per_beat * n_beats
    Y = np.empty((n + 1, dyn.STATE_SIZE))
    z3 = np.zeros(3)
    integ.rk4_integrate(y0, T0, f * T0, dt, n, ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, kin.coefficients,
                      cmd, kin.stroke_plane_tilt, kin.ramp_tau, z3, z3, g, longitudinal, Y)
    R = np.empty((2, 3, 3))
    w = np.empty((2, 3))
    dw = np.empty((2, 3))
    ang = np.empty((2, 10))
    c = np.empty((2, 3))
    idx = np.arange(0, n + 1, stride)
    P = np.empty((idx.size, 3))
    H = np.empty((idx.size, 3))
    CG = np.empty((idx.size, 3))
    P_scale = H_scale = 0.0
    for j, k in enumerate(idx):
        t = T0 + k * dt
        wing_poses(kin.coefficients, f * t, t, kin.ramp_tau, cmd, kin.stroke_plane_tilt, R, w, dw, ang)
        dref.system_momentum(Y[k], R, w, ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, P[j], H[j])
        dref.system_cg(Y[k], R, ma.m_b, ma.m_w, ma.cg_w, ma.hinge, CG[j])
        # scales: momentum of the wings' motion relative to the body (from the kinematics alone)
        dyn.wing_cgs(R, ma.cg_w, ma.hinge, c)
        ps = hs = 0.0
        for i in range(2):
            cdot = np.cross(w[i], R[i] @ ma.cg_w[i])
            ps += ma.m_w * np.linalg.norm(cdot)
            hs += np.linalg.norm(R[i] @ ma.I_w[i] @ R[i].T @ w[i] + ma.m_w * np.cross(c[i], cdot))
        P_scale = max(P_scale, ps)
        H_scale = max(H_scale, hs)
    return dict(Y=Y, t=T0 + idx * dt, P=P, H=H, CG=CG, P_scale=P_scale, H_scale=H_scale, ma=ma)


def _conservation_errors(r):
    eP = np.abs(r["P"] - r["P"][0]).max() / r["P_scale"]
    eH = np.abs(r["H"] - r["H"][0]).max() / r["H_scale"]
    return eP, eH


#: RK4 steps per wingbeat of the conservation runs. Measured with this file's
#: setup (seed 5, 50 beats at 200 Hz, stroke-plane tilt -5 deg; max |P - P0| /
#: peak wing momentum, same for H about the system CG):
#:   50: 2.6e-5, 1.6e-5    100: 1.7e-6, 1.0e-6    200: 1.1e-7, 6.2e-8
#:   400: 6.7e-9, 3.9e-9   800: 4.2e-10, 2.4e-10  1600: 2.6e-11, 1.5e-11
#: Starting at t0 = 0 instead (see T0) they are 1.2e-3, 2.8e-4 at 50 and still
#: 7.7e-5, 1.7e-5 at 800 steps per beat, falling only as dt.
STEPS_PER_BEAT = 800


def _y0(rng, longitudinal=False):
    if longitudinal:
        q0 = quat_from_pitch(rng.uniform(-1.0, 1.0))
        v0 = rng.normal(scale=0.1, size=3) * np.array([1.0, 0.0, 1.0])
        om0 = np.array([0.0, rng.normal(scale=0.02), 0.0])
    else:
        q0 = random_quat(rng)
        v0 = rng.normal(scale=0.1, size=3)  # mm/ms
        om0 = rng.normal(scale=0.02, size=3)  # rad/ms
    p0 = rng.normal(size=3)
    if longitudinal:
        p0[1] = 0.0
    return np.concatenate([p0, q0, v0, om0])


def test_momentum_conserved_while_flapping():
    """No gravity, no aerodynamics, real kinematics at 200 Hz with the start-up
    ramp, 50 wingbeats of RK4: linear momentum (W) and angular momentum about
    the system CG (W) constant to 1e-9 relative to the peak momentum of the
    wings' motion relative to the body (about 0.023 mg*mm/ms and 0.045 mg*mm^2/ms)."""
    rng = np.random.default_rng(5)
    r = _flap_run(STEPS_PER_BEAT, 50, _y0(rng), stride=8)  # momentum checked 100 times per beat
    eP, eH = _conservation_errors(r)
    print(f"conservation, {STEPS_PER_BEAT} steps/beat: linear {eP:.2e}, angular {eH:.2e}")
    assert eP < 1e-9 and eH < 1e-9
    # the body really was shaken: its angular velocity changed by far more than the tolerance
    assert np.ptp(r["Y"][:, 10:13], axis=0).max() > 1e-2
    # and the system CG moves uniformly (linear momentum / total mass)
    M = r["ma"].total_mass
    drift = r["CG"] - r["CG"][0] - np.outer(r["t"] - r["t"][0], r["P"][0] / M)
    assert np.abs(drift).max() < 1e-9 * r["P_scale"] / M * (r["t"][-1] - r["t"][0])


def test_momentum_conserved_longitudinal_asymmetric():
    """Held in the x-z plane with an asymmetric (roll + yaw) command: the guide's
    wrench (force along y, moments about x_B and z_B) leaves P_x, P_z and H_y
    about the system CG unchanged; 1e-9 relative as above, 50 wingbeats."""
    rng = np.random.default_rng(6)
    cmd = WingCommand(amplitude_asym=0.1, roll=math.radians(10.0))
    r = _flap_run(STEPS_PER_BEAT, 50, _y0(rng, longitudinal=True), longitudinal=True, command=cmd,
                  stride=8)
    Y = r["Y"]
    assert np.all(Y[:, [1, 8, 10, 12]] == 0.0) and np.all(Y[:, [4, 6]] == 0.0)
    eP = np.abs(r["P"][:, [0, 2]] - r["P"][0, [0, 2]]).max() / r["P_scale"]
    eH = np.abs(r["H"][:, 1] - r["H"][0, 1]).max() / r["H_scale"]
    print(f"longitudinal conservation, {STEPS_PER_BEAT} steps/beat: linear {eP:.2e}, angular {eH:.2e}")
    assert eP < 1e-9 and eH < 1e-9
    # the out-of-plane components are not conserved: the guide did work on them
    assert np.ptp(r["H"][:, 0]) > 1e-6 * r["H_scale"] or np.ptp(r["P"][:, 1]) > 1e-6 * r["P_scale"]


@pytest.mark.parametrize("steps_per_beat", [50, 100, 200, 400])
def test_rk4_converges_fourth_order(steps_per_beat):
    """The conservation error falls as dt^4: doubling the steps divides it by
    8 to 24 (10 wingbeats)."""
    rng = np.random.default_rng(5)
    y0 = _y0(rng)
    # momentum sampled at the same 50 instants per beat in both runs
    e1 = _conservation_errors(_flap_run(steps_per_beat, 10, y0, stride=steps_per_beat // 50))
    e2 = _conservation_errors(_flap_run(2 * steps_per_beat, 10, y0, stride=steps_per_beat // 25))
    ratios = [a / b for a, b in zip(e1, e2)]
    print(f"{steps_per_beat} -> {2 * steps_per_beat} steps/beat: errors {e1[0]:.2e}, {e1[1]:.2e} -> "
          f"{e2[0]:.2e}, {e2[1]:.2e}, ratios {ratios[0]:.1f}, {ratios[1]:.1f}")
    for q in ratios:
        assert 8.0 < q < 24.0, (steps_per_beat, e1, e2)


def test_free_fall_still_wings():
    """Gravity on, wings still (zero Fourier coefficients: all joint angles 0),
    no aerodynamics, at rest with a random attitude: z = z0 - g t^2/2, x, y and
    attitude constant; 1e-9 relative to the total drop (RK4 is exact here)."""
    rng = np.random.default_rng(11)
    ma = MassArrays.of(Morphology())
    kin = Kinematics()
    cmd = WingCommand().as_array()
    y0 = np.concatenate([rng.normal(size=3), random_quat(rng), np.zeros(6)])
    dt, n = 0.1, 1000  # 100 ms, a drop of 49 mm
    Y = np.empty((n + 1, dyn.STATE_SIZE))
    z3 = np.zeros(3)
    integ.rk4_integrate(y0, 0.0, 0.0, dt, n, ma.m_b, ma.I_b, ma.m_w, ma.I_w, ma.cg_w, ma.hinge, np.zeros((3, 15)),
                      cmd, kin.stroke_plane_tilt, kin.ramp_tau, z3, z3, G_MM_MS2, False, Y)
    t = dt * np.arange(n + 1)
    drop = 0.5 * G_MM_MS2 * t[-1] ** 2
    err = np.abs(Y[:, 2] - (y0[2] - 0.5 * G_MM_MS2 * t**2)).max() / drop
    print(f"free fall: relative error {err:.2e}")
    assert err < 1e-9
    assert np.abs(Y[:, :2] - y0[:2]).max() < 1e-9 * drop
    assert np.abs(Y[:, 3:7] - y0[3:7]).max() < 1e-12
    assert np.abs(Y[:, 10:13]).max() < 1e-12


def test_free_fall_of_the_system_cg_while_flapping():
    """Gravity on, flapping, no aerodynamics: the system CG follows
    z_cg0 + vz_cg0 t - g t^2/2 (and x, y uniformly), 1e-9 relative to the drop
    over 20 wingbeats (100 ms, 49 mm)."""
    rng = np.random.default_rng(12)
    r = _flap_run(STEPS_PER_BEAT, 20, _y0(rng), g=G_MM_MS2, stride=10)
    t = r["t"] - r["t"][0]
    v_cg0 = r["P"][0] / r["ma"].total_mass
    expect = r["CG"][0] + np.outer(t, v_cg0) - np.outer(0.5 * G_MM_MS2 * t**2, [0.0, 0.0, 1.0])
    drop = 0.5 * G_MM_MS2 * t[-1] ** 2
    err = np.abs(r["CG"] - expect).max() / drop
    print(f"flapping free fall of the system CG: relative error {err:.2e}")
    assert err < 1e-9
