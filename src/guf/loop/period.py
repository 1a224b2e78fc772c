"""One control period in two compiled halves around the controller, shared by both loops.

    sense:    reference x_des(t); velocity sensor (ideal: the plant's state; else the held measurement);
              haltere increment (delayed); estimator  ->  x_des, (x_hat, z_hat, theta_hat)
    (the controller's update: any object in the readable loop, the linear controller in the compiled one)
    actuate:  actuation limits; the log row; the plant over the period; the haltere's new increment

The readable loop (guf.loop.readable) and the compiled loop (guf.loop.compiled) are the same three calls per
period; every block step they call is compiled once, here and in the block modules.
"""

from __future__ import annotations

from numba import njit

from guf.loop.estimator import estimator_update
from guf.loop.limits import limits_update
from guf.loop.logrow import write_log_row
from guf.loop.plants import PLANT_FULL, plant_period
from guf.loop.reference import reference_update
from guf.loop.sensors import haltere_measure, haltere_update, ideal_velocity
from guf.loop.signals import X_XDOT, X_ZDOT


@njit(cache=True)
def sense(kind, ref_p, hal_p, est_p, y, t, ideal, meas, hal_s, est_s):
    """(x_des, (x_hat, z_hat, theta_hat), hal_s, est_s) at the start of a period; ``meas`` =
    (x_meas, z_meas, saturated, new_sample) of a non-ideal velocity sensor (ignored when ``ideal``)."""
    x_des = reference_update(ref_p, t)
    xm, zm, _, new = meas
    if ideal:
        if kind == PLANT_FULL:
            xm, zm = ideal_velocity(y)
        else:
            xm, zm = y[X_XDOT], y[X_ZDOT]
        new = True
    hal_s, dtheta = haltere_update(hal_p, hal_s)
    est_s, est = estimator_update(est_p, est_s, dtheta, xm, zm, new)
    return x_des, est, hal_s, est_s


@njit(cache=True)
def actuate(kind, fp, mp, lim_p, Ts, ctrl_out, x_des, est, sensor_saturated, y, t, phase, hal_s, row, rec):
    """Limit the controller's command, log the period, run the plant over it (y in place) and measure the
    haltere's increment. Returns (t, phase, hal_s, status)."""
    phi, f, sat = limits_update(lim_p, ctrl_out[0], ctrl_out[1])
    write_log_row(row, t, y, est, phi, f, ctrl_out, sat, x_des, sensor_saturated)
    t, phase, increment, status = plant_period(kind, fp, mp, y, t, phase, phi, f, Ts, rec)
    return t, phase, haltere_measure(hal_s, increment), status
