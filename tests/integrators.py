"""A classical RK4 integrator of the fly's rigid-body dynamics with prescribed flapping wings and no
aerodynamics (gravity and a constant extra wrench only): the tests' check of the equations of motion
(conservation of momentum, free fall). Moved out of guf.plant.dynamics, where only the tests used it;
the plant's own integrator is guf.plant.flyplant.advance.

State y = [p_W (3), q_WB (4), v_W (3), omega_B (3)] (mm, scalar-first quaternion, mm/ms, rad/ms); units
mg, mm, ms, rad as in guf.plant.dynamics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dynamics_reference import matvec3
from guf.plant.dynamics import (factor_mass_matrix, gravity_wrench, mass_matrix, quat_derivative, quat_to_matrix_nb,
                                rhs, solve_factored, wing_cgs)
from guf.plant.kinematics import wing_poses


@njit(cache=True)
def body_accelerations(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, longitudinal,
                       a_out, domega_out):
    """Body accelerations of the fly with prescribed wing motion.

    Arguments as :func:`dynamics_reference.mass_matrix_rhs`; longitudinal: if True the fly is
    held in the world x-z plane (attitude must be a pure pitch, v_B[1] = 0,
    omega_B[0] = omega_B[2] = 0) and only a_x, a_z, domega_y are solved for.
    a_out: (3,) inertial acceleration of the body CG, in B (mm/ms^2);
    domega_out: (3,) body angular acceleration in B (rad/ms^2).
    """
    A = np.empty((6, 6))
    b = np.empty(6)
    L3 = np.empty((3, 3))
    c = np.empty((2, 3))
    J = np.empty((2, 3, 3))
    mass_matrix(m_b, I_b, m_w, I_w, cg_w, hinge, R, A, c, J)
    rhs(I_b, m_w, hinge, c, J, w, dw, omega_B, F_ext_B, M_ext_B, b)
    factor_mass_matrix(A, longitudinal, L3)
    solve_factored(A, L3, b, longitudinal, a_out, domega_out)


# ---------------------------------------------------------------------------
# integrator (no aerodynamics: gravity and a constant extra wrench only)
# ---------------------------------------------------------------------------
@njit(cache=True)
def state_derivative(y, t, phase, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0, tau, F_ext_B, M_ext_B, g,
                     longitudinal, dy):
    """dy/dt of the state y = [p_W, q_WB, v_W, omega_B] (13,) with flapping wings.

    t: time since the start of flapping (ms, for the start-up ramp); phase:
    wing phase (cycles); coef, cmd, tilt0, tau: as :func:`guf.plant.kinematics.wing_poses`
    (tau <= 0 disables the ramp; zero coefficients and command offsets give
    still wings); mass arguments as :func:`dynamics_reference.mass_matrix_rhs`; F_ext_B, M_ext_B:
    (3,) extra force and moment about the body CG in B besides gravity; g:
    gravitational acceleration (mm/ms^2, 0 switches gravity off);
    longitudinal: hold the fly in the x-z plane (see :func:`body_accelerations`).
    dy: (13,) output, [v_W, qdot, a_W, domega_B].
    """
    R_WB = np.empty((3, 3))
    quat_to_matrix_nb(y[3:7], R_WB)
    R = np.empty((2, 3, 3))
    w = np.empty((2, 3))
    dw = np.empty((2, 3))
    ang = np.empty((2, 10))
    wing_poses(coef, phase, t, tau, cmd, tilt0, R, w, dw, ang)
    c = np.empty((2, 3))
    wing_cgs(R, cg_w, hinge, c)
    F = np.empty(3)
    M = np.empty(3)
    gravity_wrench(R_WB, m_b, m_w, c, g, F, M)
    for k in range(3):
        F[k] += F_ext_B[k]
        M[k] += M_ext_B[k]
    a = np.empty(3)
    dom = np.empty(3)
    body_accelerations(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, y[10:13], F, M, longitudinal, a, dom)
    qd = np.empty(4)
    quat_derivative(y[3:7], y[10:13], qd)
    aW = np.empty(3)
    matvec3(R_WB, a, aW)
    for k in range(3):
        dy[k] = y[7 + k]
        dy[7 + k] = aW[k]
        dy[10 + k] = dom[k]
    for k in range(4):
        dy[3 + k] = qd[k]


@njit(cache=True)
def rk4_step(y, t, phase, dt, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0, tau, F_ext_B, M_ext_B, g,
             longitudinal, y_out):
    """One classical RK4 step of :func:`state_derivative` from (t, phase) over dt (ms).

    The phase advances at the commanded frequency cmd[0] (1/ms) within the
    step; the caller advances it by cmd[0] * dt afterwards. The command and
    the extra wrench are held constant over the step. The quaternion is
    renormalised at the end. y_out: (13,) output (may not alias y).
    """
    n = y.size
    f = cmd[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    yt = np.empty(n)
    state_derivative(y, t, phase, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0, tau, F_ext_B, M_ext_B, g,
                     longitudinal, k1)
    for k in range(n):
        yt[k] = y[k] + 0.5 * dt * k1[k]
    state_derivative(yt, t + 0.5 * dt, phase + 0.5 * dt * f, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0,
                     tau, F_ext_B, M_ext_B, g, longitudinal, k2)
    for k in range(n):
        yt[k] = y[k] + 0.5 * dt * k2[k]
    state_derivative(yt, t + 0.5 * dt, phase + 0.5 * dt * f, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0,
                     tau, F_ext_B, M_ext_B, g, longitudinal, k3)
    for k in range(n):
        yt[k] = y[k] + dt * k3[k]
    state_derivative(yt, t + dt, phase + dt * f, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0, tau, F_ext_B,
                     M_ext_B, g, longitudinal, k4)
    for k in range(n):
        y_out[k] = y[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
    qn = math.sqrt(y_out[3] ** 2 + y_out[4] ** 2 + y_out[5] ** 2 + y_out[6] ** 2)
    for k in range(3, 7):
        y_out[k] /= qn


@njit(cache=True)
def rk4_integrate(y0, t0, phase0, dt, n_steps, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0, tau, F_ext_B,
                  M_ext_B, g, longitudinal, Y):
    """n_steps RK4 steps from y0 at (t0, phase0): Y (n_steps+1, 13) receives the states.

    Step k starts at t = t0 + k dt and phase = phase0 + cmd[0] k dt (computed,
    not accumulated). Other arguments as :func:`rk4_step`.
    """
    f = cmd[0]
    for k in range(y0.size):
        Y[0, k] = y0[k]
    for s in range(n_steps):
        rk4_step(Y[s], t0 + s * dt, phase0 + f * (s * dt), dt, m_b, I_b, m_w, I_w, cg_w, hinge, coef, cmd, tilt0,
                 tau, F_ext_B, M_ext_B, g, longitudinal, Y[s + 1])
