"""Rigid-body dynamics of the fly: a free body carrying two prescribed wings.

The system has three rigid bodies. The body B is free in 6 DOF; each wing's
motion *relative to the body* is prescribed by the kinematics (as if driven by
joint motors of unbounded force), so only the body's six accelerations are
unknown. The wings' mass and inertia are fully coupled: their inertial
reaction forces and moments act on the body.

Notation (all vectors in the body frame B, units mg, mm, ms, rad; see
:mod:`guf.conventions`), wing index i = 0 left, 1 right:

* ``R_i``   wing-to-body rotation R_BW_i; ``I_i`` the wing's inertia about its
  CG in its own wing frame; ``cg_i`` its CG from the hinge in its own frame.
  The right wing's frame is the mirror R_right = M R_left M (M = diag(1,-1,1)),
  so in its own frame the right wing's CG is M cg_W and its inertia M I_W M
  (:meth:`MassArrays.of` does this).
* ``h_i``   hinge relative to the body CG; ``rho_i = R_i cg_i``;
  ``c_i = h_i + rho_i`` the wing CG relative to the body CG.
* ``w_i``, ``dw_i``: wing angular velocity relative to the body and its time
  derivative (both in B, derivative taken in B).
* ``omega``: body angular velocity; ``a``: inertial acceleration of the body
  CG; ``domega``: body angular acceleration (all in B; for an angular
  velocity the derivative in B equals the inertial one).

Kinematics of wing i (derivatives of c_i relative to B, then transport):

    cdot_i  = w_i x rho_i
    cddot_i = dw_i x rho_i + w_i x (w_i x rho_i)
    a_ci    = a + domega x c_i + omega x (omega x c_i) + 2 omega x cdot_i + cddot_i
    Om_i    = omega + w_i
    Omdot_i = domega + dw_i + omega x w_i          (inertial rate, in B)
    J_i     = R_i I_i R_i^T

Newton-Euler for each body, summed, with moments taken about the body CG
(joint forces and motor torques are internal and cancel):

    m_b a + sum_i m_w a_ci = F_ext
    I_b domega + omega x I_b omega
        + sum_i [ c_i x m_w a_ci + J_i Omdot_i + Om_i x J_i Om_i ] = M_ext

Both are linear in x = (a, domega): A x = b with the symmetric positive
definite mass matrix

    A = [[ m I,              -m_w sum [c_i]x                         ],
         [ m_w sum [c_i]x,   I_b + sum (J_i - m_w [c_i]x [c_i]x)     ]]

(m = m_b + 2 m_w, [c]x the cross-product matrix) and the right-hand side

    b_lin = F_ext - m_w sum beta_i,
    b_ang = M_ext - omega x I_b omega
            - sum [ m_w c_i x beta_i + J_i (dw_i + omega x w_i) + Om_i x J_i Om_i ],
    beta_i = omega x (omega x c_i) + 2 omega x cdot_i + cddot_i.

The rows are d'Alembert's principle projected on the body's virtual
velocities (dv, dw) (with the wings' relative motion frozen, the prescribed
joints do no virtual work), which justifies the longitudinal reduction: a
guide that holds the fly in the world x-z plane exerts a workless wrench, so
its components are zero along every admissible virtual velocity, i.e. in rows
0, 2, 4 (v_x, v_z, omega_y, since with a pure-pitch attitude B's x and z axes
lie in the x-z plane and y_B = y_W). The free accelerations therefore solve
A[r, r] x_r = b[r] with r = (0, 2, 4); the others are exactly zero (a_y = 0
because y_B is fixed along y_W; domega_x = domega_z = 0).

External force and moment are about the body CG, in B, and must include
gravity on all three bodies (:func:`gravity_wrench`).

State vector of the integrator: y = [p_W (3), q_WB (4), v_W (3), omega_B (3)]
(body CG position and velocity in W, mm and mm/ms; scalar-first attitude
quaternion representing R_WB; body angular velocity in B, rad/ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from guf.conventions import MIRROR
from guf.plant.kinematics import wing_poses
from guf.plant.morphology import Morphology

#: length of the state vector y = [p_W, q_WB, v_W, omega_B]
STATE_SIZE = 13


# ---------------------------------------------------------------------------
# parameters as arrays
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class MassArrays:
    """Mass properties of the three bodies as the kernels take them.

    m_b: body mass (mg); I_b: (3,3) body inertia about its CG in B (mg*mm^2);
    m_w: mass of one wing (mg); I_w: (2,3,3) each wing's inertia about its CG
    in its own wing frame (mg*mm^2; right = M I_W M); cg_w: (2,3) each wing's
    CG from its hinge in its own wing frame (mm; right = M cg_W); hinge: (2,3)
    hinges relative to the body CG in B (mm). Index 0 left, 1 right.
    """

    m_b: float
    I_b: np.ndarray
    m_w: float
    I_w: np.ndarray
    cg_w: np.ndarray
    hinge: np.ndarray

    @classmethod
    def of(cls, morph: Morphology) -> "MassArrays":
        b, w = morph.body, morph.wing
        I_left = np.array(w.inertia_W, dtype=float)
        cg_left = np.array(w.cg_W, dtype=float)
        return cls(
            m_b=float(b.mass),
            I_b=np.array(b.inertia_B, dtype=float),
            m_w=float(w.mass),
            I_w=np.stack([I_left, MIRROR @ I_left @ MIRROR]),
            cg_w=np.stack([cg_left, MIRROR @ cg_left]),
            hinge=np.vstack([b.hinge_left_B, b.hinge_right_B]).astype(float),
        )

    @property
    def total_mass(self) -> float:
        return self.m_b + 2.0 * self.m_w


# ---------------------------------------------------------------------------
# small compiled helpers
# ---------------------------------------------------------------------------
@njit(cache=True)
def _cross(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True)
def _matvec(A, v, out):
    x = A[0, 0] * v[0] + A[0, 1] * v[1] + A[0, 2] * v[2]
    y = A[1, 0] * v[0] + A[1, 1] * v[1] + A[1, 2] * v[2]
    z = A[2, 0] * v[0] + A[2, 1] * v[1] + A[2, 2] * v[2]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True)
def _rotate_inertia(R, I, J):
    """J = R I R^T for 3x3 arrays."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                for l in range(3):
                    s += R[i, k] * I[k, l] * R[j, l]
            J[i, j] = s


@njit(cache=True)
def quat_to_matrix_nb(q, R):
    """R_WB (3,3) from a scalar-first quaternion q (4,); q is normalised first."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def quat_derivative(q, omega_B, qdot):
    """qdot = 0.5 q (x) (0, omega_B): rate (1/ms) of the scalar-first R_WB quaternion q (4,).

    omega_B: (3,) body angular velocity in B (rad/ms). qdot: (4,) output.
    """
    w, x, y, z = q[0], q[1], q[2], q[3]
    ox, oy, oz = omega_B[0], omega_B[1], omega_B[2]
    qdot[0] = 0.5 * (-x * ox - y * oy - z * oz)
    qdot[1] = 0.5 * (w * ox + y * oz - z * oy)
    qdot[2] = 0.5 * (w * oy + z * ox - x * oz)
    qdot[3] = 0.5 * (w * oz + x * oy - y * ox)


@njit(cache=True)
def wing_cgs(R, cg_w, hinge, c_out):
    """Wing CGs relative to the body CG, in B: c_i = hinge_i + R_i cg_i.

    R: (2,3,3) R_BW; cg_w: (2,3) CG from the hinge in each wing's own frame
    (mm); hinge: (2,3) in B (mm); c_out: (2,3) output (mm).
    """
    for i in range(2):
        for k in range(3):
            s = hinge[i, k]
            for j in range(3):
                s += R[i, k, j] * cg_w[i, j]
            c_out[i, k] = s


@njit(cache=True)
def gravity_wrench(R_WB, m_b, m_w, c, g, F_out, M_out):
    """Gravity on all three bodies as a wrench about the body CG, in B.

    R_WB: (3,3) attitude; m_b, m_w: body and one-wing mass (mg); c: (2,3) wing
    CGs relative to the body CG in B (mm, :func:`wing_cgs`); g: gravitational
    acceleration (mm/ms^2, e.g. ``G_MM_MS2``; gravity is -g z_W).
    F_out: (3,) force (mg*mm/ms^2); M_out: (3,) moment about the body CG
    (mg*mm^2/ms^2).
    """
    # g_B = R_WB^T (0, 0, -g): minus g times the third row of R_WB
    gx = -g * R_WB[2, 0]
    gy = -g * R_WB[2, 1]
    gz = -g * R_WB[2, 2]
    m = m_b + 2.0 * m_w
    F_out[0] = m * gx
    F_out[1] = m * gy
    F_out[2] = m * gz
    M_out[0] = 0.0
    M_out[1] = 0.0
    M_out[2] = 0.0
    for i in range(2):
        M_out[0] += m_w * (c[i, 1] * gz - c[i, 2] * gy)
        M_out[1] += m_w * (c[i, 2] * gx - c[i, 0] * gz)
        M_out[2] += m_w * (c[i, 0] * gy - c[i, 1] * gx)


@njit(cache=True)
def cholesky_factor(A, n):
    """Cholesky factor L (lower triangle, in place) of the leading n x n SPD block of A."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            raise ValueError("mass matrix is not positive definite")
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d


@njit(cache=True)
def cholesky_solve(L, b, n, x):
    """Solve L L^T x = b with L from :func:`cholesky_factor`."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def _cholesky_solve(A, b, n, x):
    """Solve A x = b for the leading n x n SPD block of A (overwritten with its factor)."""
    cholesky_factor(A, n)
    cholesky_solve(A, b, n, x)


# ---------------------------------------------------------------------------
# equations of motion
# ---------------------------------------------------------------------------
@njit(cache=True)
def mass_matrix_rhs(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, A_out, b_out):
    """The 6x6 system A x = b for x = (a, domega) (see the module docstring).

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
    mass_matrix_rhs_ws(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, A_out, b_out, c, J)


@njit(cache=True)
def mass_matrix_rhs_ws(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, A_out, b_out, c, J):
    """:func:`mass_matrix_rhs` with caller-provided work arrays c (2,3) and J (2,3,3): no allocation."""
    mass_matrix(m_b, I_b, m_w, I_w, cg_w, hinge, R, A_out, c, J)
    rhs(I_b, m_w, hinge, c, J, w, dw, omega_B, F_ext_B, M_ext_B, b_out)


@njit(cache=True)
def mass_matrix(m_b, I_b, m_w, I_w, cg_w, hinge, R, A_out, c_out, J_out):
    """The 6x6 mass matrix A of x = (a, domega): it depends on the wing poses only.

    Also returns the wing CGs c_out (2,3) relative to the body CG in B and the
    wing inertias J_out (2,3,3) about their CGs in B, which :func:`rhs` needs.
    Blocks: A[0:3,0:3] = m 1; A[0:3,3:6] = -sum m_w [c_i]x; A[3:6,0:3] = sum m_w [c_i]x;
    A[3:6,3:6] = I_b + sum (J_i + m_w (|c_i|^2 1 - c_i c_i^T)).
    """
    wing_cgs(R, cg_w, hinge, c_out)
    m = m_b + 2.0 * m_w
    for i in range(6):
        for j in range(6):
            A_out[i, j] = 0.0
    for i in range(3):
        A_out[i, i] = m
        for j in range(3):
            A_out[3 + i, 3 + j] = I_b[i, j]
    for i in range(2):
        cx, cy, cz = c_out[i, 0], c_out[i, 1], c_out[i, 2]
        A_out[0, 4] += m_w * cz
        A_out[0, 5] -= m_w * cy
        A_out[1, 3] -= m_w * cz
        A_out[1, 5] += m_w * cx
        A_out[2, 3] += m_w * cy
        A_out[2, 4] -= m_w * cx
        A_out[3, 1] -= m_w * cz
        A_out[3, 2] += m_w * cy
        A_out[4, 0] += m_w * cz
        A_out[4, 2] -= m_w * cx
        A_out[5, 0] -= m_w * cy
        A_out[5, 1] += m_w * cx
        for r in range(3):
            for q in range(3):
                sm = 0.0
                for k in range(3):
                    for l in range(3):
                        sm += R[i, r, k] * I_w[i, k, l] * R[i, q, l]
                J_out[i, r, q] = sm
        cc = cx * cx + cy * cy + cz * cz
        for r in range(3):
            for q in range(3):
                A_out[3 + r, 3 + q] += J_out[i, r, q] - m_w * c_out[i, r] * c_out[i, q]
            A_out[3 + r, 3 + r] += m_w * cc


@njit(cache=True)
def rhs(I_b, m_w, hinge, c, J, w, dw, omega_B, F_ext_B, M_ext_B, b_out):
    """Right-hand side b (6,) of A x = b, from :func:`mass_matrix`'s c and J (scalar arithmetic).

    b_lin = F_ext - sum m_w beta_i; b_ang = M_ext - omega x I_b omega
    - sum [m_w c_i x beta_i + J_i (dw_i + omega x w_i) + Om_i x J_i Om_i], with
    beta_i = omega x (omega x c_i) + 2 omega x cdot_i + cddot_i.
    """
    ox, oy, oz = omega_B[0], omega_B[1], omega_B[2]
    lx = I_b[0, 0] * ox + I_b[0, 1] * oy + I_b[0, 2] * oz
    ly = I_b[1, 0] * ox + I_b[1, 1] * oy + I_b[1, 2] * oz
    lz = I_b[2, 0] * ox + I_b[2, 1] * oy + I_b[2, 2] * oz
    b0, b1, b2 = F_ext_B[0], F_ext_B[1], F_ext_B[2]
    b3 = M_ext_B[0] - (oy * lz - oz * ly)
    b4 = M_ext_B[1] - (oz * lx - ox * lz)
    b5 = M_ext_B[2] - (ox * ly - oy * lx)
    for i in range(2):
        cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
        rx, ry, rz = cx - hinge[i, 0], cy - hinge[i, 1], cz - hinge[i, 2]
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        ax, ay, az = dw[i, 0], dw[i, 1], dw[i, 2]
        # cdot = w x rho; cddot = dw x rho + w x cdot
        dx, dy, dz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
        ex = ay * rz - az * ry + (wy * dz - wz * dy)
        ey = az * rx - ax * rz + (wz * dx - wx * dz)
        ez = ax * ry - ay * rx + (wx * dy - wy * dx)
        # beta = omega x (omega x c) + 2 omega x cdot + cddot
        tx, ty, tz = oy * cz - oz * cy, oz * cx - ox * cz, ox * cy - oy * cx
        btx = oy * tz - oz * ty + 2.0 * (oy * dz - oz * dy) + ex
        bty = oz * tx - ox * tz + 2.0 * (oz * dx - ox * dz) + ey
        btz = ox * ty - oy * tx + 2.0 * (ox * dy - oy * dx) + ez
        b0 -= m_w * btx
        b1 -= m_w * bty
        b2 -= m_w * btz
        b3 -= m_w * (cy * btz - cz * bty)
        b4 -= m_w * (cz * btx - cx * btz)
        b5 -= m_w * (cx * bty - cy * btx)
        # J (dw + omega x w)
        ux = ax + (oy * wz - oz * wy)
        uy = ay + (oz * wx - ox * wz)
        uz = az + (ox * wy - oy * wx)
        b3 -= J[i, 0, 0] * ux + J[i, 0, 1] * uy + J[i, 0, 2] * uz
        b4 -= J[i, 1, 0] * ux + J[i, 1, 1] * uy + J[i, 1, 2] * uz
        b5 -= J[i, 2, 0] * ux + J[i, 2, 1] * uy + J[i, 2, 2] * uz
        # Om x J Om
        Ox, Oy, Oz = ox + wx, oy + wy, oz + wz
        hx = J[i, 0, 0] * Ox + J[i, 0, 1] * Oy + J[i, 0, 2] * Oz
        hy = J[i, 1, 0] * Ox + J[i, 1, 1] * Oy + J[i, 1, 2] * Oz
        hz = J[i, 2, 0] * Ox + J[i, 2, 1] * Oy + J[i, 2, 2] * Oz
        b3 -= Oy * hz - Oz * hy
        b4 -= Oz * hx - Ox * hz
        b5 -= Ox * hy - Oy * hx
    b_out[0], b_out[1], b_out[2], b_out[3], b_out[4], b_out[5] = b0, b1, b2, b3, b4, b5


@njit(cache=True)
def factor_mass_matrix(A, longitudinal, L3):
    """Cholesky-factor A in place (6 DOF) or its x, z, pitch block into L3 (3,3) (longitudinal)."""
    if longitudinal:
        for i in range(3):
            for j in range(3):
                L3[i, j] = A[2 * i, 2 * j]
        cholesky_factor(L3, 3)
    else:
        cholesky_factor(A, 6)


@njit(cache=True)
def solve_factored(L6, L3, b, longitudinal, a_out, domega_out):
    """Accelerations from a factored mass matrix (:func:`factor_mass_matrix`) and a rhs b (6,)."""
    x0 = x1 = x2 = x3 = x4 = x5 = 0.0
    if longitudinal:
        # forward, back substitution on the 3x3 block (rows/cols 0, 2, 4)
        y0 = b[0] / L3[0, 0]
        y1 = (b[2] - L3[1, 0] * y0) / L3[1, 1]
        y2 = (b[4] - L3[2, 0] * y0 - L3[2, 1] * y1) / L3[2, 2]
        x4 = y2 / L3[2, 2]
        x2 = (y1 - L3[2, 1] * x4) / L3[1, 1]
        x0 = (y0 - L3[1, 0] * x2 - L3[2, 0] * x4) / L3[0, 0]
        a_out[0], a_out[1], a_out[2] = x0, 0.0, x2
        domega_out[0], domega_out[1], domega_out[2] = 0.0, x4, 0.0
    else:
        xs = np.empty(6)
        cholesky_solve(L6, b, 6, xs)
        for k in range(3):
            a_out[k] = xs[k]
            domega_out[k] = xs[3 + k]


@njit(cache=True)
def body_accelerations(m_b, I_b, m_w, I_w, cg_w, hinge, R, w, dw, omega_B, F_ext_B, M_ext_B, longitudinal,
                       a_out, domega_out):
    """Body accelerations of the fly with prescribed wing motion.

    Arguments as :func:`mass_matrix_rhs`; longitudinal: if True the fly is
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
    _matvec(R_WB, s, out)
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
        _cross(omega, c[i], t1)
        _cross(w[i], rho, t2)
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
    _matvec(I_b, omega, t1)
    for k in range(3):
        H[k] = t1[k]
    J = np.empty((3, 3))
    Om = np.empty(3)
    for i in range(2):
        _rotate_inertia(R[i], I_w[i], J)
        for k in range(3):
            Om[k] = omega[k] + w[i, k]
        _matvec(J, Om, t1)
        for k in range(3):
            H[k] += t1[k]
    for j in range(3):
        for k in range(3):
            P[k] += mass[j] * vel[j, k]
            t1[k] = pos[j, k] - r_s[k]
            t2[k] = vel[j, k] - v_s[k]
        _cross(t1, t2, rho)
        for k in range(3):
            H[k] += mass[j] * rho[k]
    _matvec(R_WB, P, P_out)
    _matvec(R_WB, H, H_out)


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
    still wings); mass arguments as :func:`mass_matrix_rhs`; F_ext_B, M_ext_B:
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
    _matvec(R_WB, a, aW)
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


# ---------------------------------------------------------------------------
# plain numpy reference (readable, slow)
# ---------------------------------------------------------------------------
def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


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
    """NumPy reference of :func:`body_accelerations`: returns (a (3,), domega (3,)) in B.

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
