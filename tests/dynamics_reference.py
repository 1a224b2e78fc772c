"""Test-side helpers for guf.plant.dynamics (moved out of the library, which never called them):

* :func:`mass_matrix_rhs`: the assembled 6x6 system A x = b of the body accelerations;
* :func:`system_cg`, :func:`system_momentum`: centre of mass and momenta of the three bodies, the
  conservation diagnostics of the tests;
* :func:`newton_euler_residual_reference`, :func:`body_accelerations_reference`: plain NumPy, body by body,
  independent of the assembled mass matrix.

Frames, units and argument layouts as in guf.plant.dynamics (mg, mm, ms, rad; vectors in B unless named _W).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from guf.plant.dynamics import mass_matrix, quat_to_matrix_nb, rhs, wing_cgs


# ---------------------------------------------------------------------------
# small compiled helpers
# ---------------------------------------------------------------------------
@njit(cache=True)
def cross3(a, b, out):
    """out (3,) = a x b."""
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True)
def matvec3(A, v, out):
    """out (3,) = A v for A (3,3)."""
    x = A[0, 0] * v[0] + A[0, 1] * v[1] + A[0, 2] * v[2]
    y = A[1, 0] * v[0] + A[1, 1] * v[1] + A[1, 2] * v[2]
    z = A[2, 0] * v[0] + A[2, 1] * v[1] + A[2, 2] * v[2]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True)
def rotate_inertia(R, I, J):
    """J = R I R^T for 3x3 arrays."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                for l in range(3):
                    s += R[i, k] * I[k, l] * R[j, l]
            J[i, j] = s


# ---------------------------------------------------------------------------
# the assembled system A x = b
# ---------------------------------------------------------------------------
@njit(cache=True)
def mass_matrix_rhs(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, A_out, b_out):
    """The 6x6 system A x = b for x = (a, domega) (see guf.plant.dynamics' docstring).

    m_b: body mass (mg); I_b: (3,3) body inertia about its CG in B (mg*mm^2);
    m_w: one wing's mass (mg); I_w: (2,3,3) each wing's inertia about its CG in
    its own frame (mg*mm^2); cg_w: (2,3) each wing's CG from the hinge in its
    own frame (mm); hinge: (2,3) hinges rel. body CG in B (mm); R: (2,3,3)
    R_BW; w, dw: (2,3) wing angular velocity relative to the body in B
    (rad/ms) and its rate in B (rad/ms^2); omega_B: (3,) body angular velocity
    in B (rad/ms); F_ext_B, M_ext_B: (3,) external force (mg*mm/ms^2) and
    moment about the body CG (mg*mm^2/ms^2) in B, gravity included.
    A_out: (6,6) mass matrix (mg, mg*mm, mg*mm^2 blocks); b_out: (6,) rhs.
    """
    c = np.empty((2, 3))
    J = np.empty((2, 3, 3))
    mass_matrix(m_b, I_b, m_w, I_w, cg_w, hinge, R, A_out, c, J)
    rhs(I_b, m_w, hinge, c, J, w, dw, omega_B, F_ext_B, M_ext_B, b_out)


# ---------------------------------------------------------------------------
# momentum and centre of mass (diagnostics)
# ---------------------------------------------------------------------------
@njit(cache=True)
def system_cg(y, R, m_b, m_w, cg_w, hinge, out):
    """Centre of mass of the 3-body system in W (mm).

    y: (13,) state; R: (2,3,3) R_BW; m_b, m_w (mg); cg_w: (2,3) wing CGs in
    their own frames (mm); hinge: (2,3) in B (mm); out: (3,).
    """
    R_WB = np.empty((3, 3))
    quat_to_matrix_nb(y[3:7], R_WB)
    c = np.empty((2, 3))
    wing_cgs(R, cg_w, hinge, c)
    m = m_b + 2.0 * m_w
    s = np.empty(3)
    for k in range(3):
        s[k] = m_w * (c[0, k] + c[1, k]) / m
    matvec3(R_WB, s, out)
    for k in range(3):
        out[k] += y[k]


@njit(cache=True)
def system_momentum(y, R, w, m_b, I_b, m_w, I_w, cg_w, hinge, P_out, H_out):
    """Total linear momentum and angular momentum about the system CG, in W.

    y: (13,) state; R: (2,3,3) R_BW; w: (2,3) wing angular velocity relative
    to the body in B (rad/ms); mass arguments as :func:`mass_matrix_rhs`.
    P_out: (3,) linear momentum (mg*mm/ms); H_out: (3,) angular momentum about
    the system CG (mg*mm^2/ms), both in W.
    """
    R_WB = np.empty((3, 3))
    quat_to_matrix_nb(y[3:7], R_WB)
    omega = y[10:13]
    v_B = np.empty(3)
    for k in range(3):  # v_B = R_WB^T v_W
        v_B[k] = R_WB[0, k] * y[7] + R_WB[1, k] * y[8] + R_WB[2, k] * y[9]
    c = np.empty((2, 3))
    wing_cgs(R, cg_w, hinge, c)
    m = m_b + 2.0 * m_w
    # positions (rel. body CG) and velocities of the three CGs, in B
    pos = np.zeros((3, 3))
    vel = np.zeros((3, 3))
    mass = np.array([m_b, m_w, m_w])
    rho = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    for k in range(3):
        vel[0, k] = v_B[k]
    for i in range(2):
        for k in range(3):
            pos[1 + i, k] = c[i, k]
            rho[k] = c[i, k] - hinge[i, k]
        cross3(omega, c[i], t1)
        cross3(w[i], rho, t2)
        for k in range(3):
            vel[1 + i, k] = v_B[k] + t1[k] + t2[k]
    r_s = np.zeros(3)
    v_s = np.zeros(3)
    for j in range(3):
        for k in range(3):
            r_s[k] += mass[j] * pos[j, k] / m
            v_s[k] += mass[j] * vel[j, k] / m
    P = np.zeros(3)
    H = np.zeros(3)
    matvec3(I_b, omega, t1)
    for k in range(3):
        H[k] = t1[k]
    J = np.empty((3, 3))
    Om = np.empty(3)
    for i in range(2):
        rotate_inertia(R[i], I_w[i], J)
        for k in range(3):
            Om[k] = omega[k] + w[i, k]
        matvec3(J, Om, t1)
        for k in range(3):
            H[k] += t1[k]
    for j in range(3):
        for k in range(3):
            P[k] += mass[j] * vel[j, k]
            t1[k] = pos[j, k] - r_s[k]
            t2[k] = vel[j, k] - v_s[k]
        cross3(t1, t2, rho)
        for k in range(3):
            H[k] += mass[j] * rho[k]
    matvec3(R_WB, P, P_out)
    matvec3(R_WB, H, H_out)


# ---------------------------------------------------------------------------
# plain numpy reference (readable, slow)
# ---------------------------------------------------------------------------
def newton_euler_residual_reference(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, a,
                                    domega) -> np.ndarray:
    """Residual (6,) of the summed Newton-Euler equations at trial accelerations (a, domega).

    Written body by body from the kinematics, independent of the assembled
    mass matrix. Arguments as :func:`mass_matrix_rhs`.
    """
    om = np.asarray(omega_B, float)
    a = np.asarray(a, float)
    dom = np.asarray(domega, float)
    force = m_b * a
    moment = I_b @ dom + np.cross(om, I_b @ om)
    for i in range(2):
        rho = R[i] @ cg_w[i]
        c = hinge[i] + rho
        cdot = np.cross(w[i], rho)
        cddot = np.cross(dw[i], rho) + np.cross(w[i], cdot)
        a_c = a + np.cross(dom, c) + np.cross(om, np.cross(om, c)) + 2.0 * np.cross(om, cdot) + cddot
        Om = om + w[i]
        Omdot = dom + dw[i] + np.cross(om, w[i])
        J = R[i] @ I_w[i] @ R[i].T
        force = force + m_w * a_c
        moment = moment + np.cross(c, m_w * a_c) + J @ Omdot + np.cross(Om, J @ Om)
    return np.concatenate([force - F_ext_B, moment - M_ext_B])


def body_accelerations_reference(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B,
                                 longitudinal: bool = False):
    """NumPy reference of :func:`integrators.body_accelerations`: returns (a (3,), domega (3,)) in B.

    The residual is affine in x = (a, domega), so its columns at unit
    accelerations minus its value at zero give the mass matrix, and minus the
    value at zero is the right-hand side; then ``np.linalg.solve``.
    """
    args = (m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B)
    r0 = newton_euler_residual_reference(*args, np.zeros(3), np.zeros(3))
    A = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1.0
        A[:, k] = newton_euler_residual_reference(*args, e[:3], e[3:]) - r0
    x = np.zeros(6)
    if longitudinal:
        idx = np.array([0, 2, 4])
        x[idx] = np.linalg.solve(A[np.ix_(idx, idx)], -r0[idx])
    else:
        x = np.linalg.solve(A, -r0)
    return x[:3], x[3:]
