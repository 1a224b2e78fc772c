"""The control period in compiled code: controller, command limits, plant and haltere together.

``control_periods`` runs n control periods of Ts (ms) in one call: at each it
forms the feedforward (paper eqs. 15-16) and the discrete feedback of
guf.design.controller (state-space matrices from :func:`guf.design.controller.discretise`), clips the
command to the actuation limits, advances the full flapping plant by
m = ceil(Ts spb f) steps of Ts/m, and integrates the haltere's pitch rate over
the period (trapezoid over the plant steps) into the pitch estimate. It is the
same loop as the readable Python one in guf.closedloop.run_full (a test holds
the two equal); the velocity estimates are either the true state (ideal
sensors) or held inputs (vision, updated by the caller between calls).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from guf.plant.flyplant import REC_SIZE, REC_Y, advance

#: per-control-step log row: t, y (13), x_hat, z_hat, theta_hat, phi, f, phi_ff, f_ff, saturated, x_des
LOG_SIZE = 23


@njit(cache=True)
def _horner(c, x):
    s = 0.0
    for k in range(c.shape[0]):
        s = s * x + c[k]
    return s


@njit(cache=True)
def control_periods(y, t, phase, n, Ts, spb, method, prm, wind, longitudinal, Ad, Bd, Cd, Dd, xc, theta_hat,
                    phi_fit, f_fit, theta_fit, lim, x_des, ideal, x_hat_in, z_hat_in, dtheta, log, rec):
    """Run n control periods; returns (t, phase, theta_hat, dtheta, periods_done, status).

    x_des (n,): set point of each period; ideal: velocity estimates = true state, else
    x_hat_in, z_hat_in held; dtheta: the haltere integral of the previous period;
    lim (4,): f_lo, f_hi, phi_lo, phi_hi; log (n, LOG_SIZE) out; rec (m_max, REC_SIZE) work.
    """
    cmd = np.zeros(7)
    w = np.empty(3)
    u = np.empty(2)
    xn = np.empty(2)
    for k in range(n):
        xd = x_des[k]
        xh = y[7] if ideal else x_hat_in
        zh = y[9] if ideal else z_hat_in
        theta_hat += dtheta
        phi_ff = _horner(phi_fit, xd)
        f_ff = _horner(f_fit, xd)
        th_ff = _horner(theta_fit, xd)
        w[0] = xd - xh
        w[1] = th_ff - theta_hat
        w[2] = zh
        for i in range(2):
            s = 0.0
            for j in range(2):
                s += Cd[i, j] * xc[j]
            for j in range(3):
                s += Dd[i, j] * w[j]
            u[i] = s
            s = 0.0
            for j in range(2):
                s += Ad[i, j] * xc[j]
            for j in range(3):
                s += Bd[i, j] * w[j]
            xn[i] = s
        xc[0] = xn[0]
        xc[1] = xn[1]
        phi = phi_ff + u[0]
        f = f_ff + u[1]
        fc = min(max(f, lim[0]), lim[1])
        pc = min(max(phi, lim[2]), lim[3])
        row = log[k]
        row[0] = t
        for i in range(13):
            row[1 + i] = y[i]
        row[14] = xh
        row[15] = zh
        row[16] = theta_hat
        row[17] = pc
        row[18] = fc
        row[19] = phi_ff
        row[20] = f_ff
        row[21] = 1.0 if (fc != f or pc != phi) else 0.0
        row[22] = xd
        cmd[0] = fc
        cmd[1] = pc
        m = int(math.ceil(Ts * spb * fc - 1e-9))
        if m < 1:
            m = 1
        h = Ts / m
        t, phase, done, status = advance(y, t, phase, cmd, m, h, method, prm, wind, longitudinal, rec[:m])
        s = 0.0
        for i in range(done):
            q0 = rec[i, REC_Y + 11]
            q1 = rec[i + 1, REC_Y + 11] if i + 1 < done else y[11]
            s += 0.5 * (q0 + q1)
        dtheta = s * h
        if status != 0:
            return t, phase, theta_hat, dtheta, k + 1, status
    return t, phase, theta_hat, dtheta, n, 0


def record_buffer(Ts: float, spb: int, f_max: float) -> np.ndarray:
    return np.empty((int(math.ceil(Ts * spb * f_max)) + 2, REC_SIZE))
