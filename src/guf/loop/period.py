"""One control period in two compiled halves around the controller, shared by both loops.

::

    sense:    reference x_des(t); velocity sensor (ideal: the plant's state; else the held measurement);
              haltere increment (delayed); estimator; in free flight (guf.loop.attitude) the attitude and
              rate estimates, whose pitch is the controller's theta_hat  ->  x_des, (x_hat, z_hat, theta_hat)
    (the controller's update: any object in the readable loop, the linear controller in the compiled one)
    actuate:  actuation limits (and, in free flight, the lateral controller and its limits); the log row; the
              plant over the period (in free flight with the wing command latched at each wingbeat's start
              when asked, the period split there); the haltere's new increment (and the haltere model)

The readable loop (guf.loop.readable) and the compiled loop (guf.loop.compiled) are the same three calls per
period; every block step they call is compiled once, here and in the block modules.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from guf.loop.attitude import (CMD_ASYM, CMD_F, CMD_PHI, CMD_ROLL, CMD_SIZE, N_BEAT, RATES_HALTERES, AttitudeState,
                               attitude_sense, beat_mean, beat_samples, integrate_rates, lateral_update,
                               push_beat, reafference_inputs, remember)
from guf.loop.estimator import estimator_update
from guf.loop.halteres import haltere_model_process
from guf.loop.limits import limits_update
from guf.loop.logrow import write_free_row, write_log_row
from guf.loop.plants import PLANT_FULL, plant_period, plant_piece
from guf.loop.reference import reference_update
from guf.loop.sensors import haltere_measure, haltere_update, ideal_velocity, pitch_rate_integral
from guf.loop.signals import X_XDOT, X_ZDOT, Y_Q, Y_QUAT, Y_VEL
from guf.plant.disturbances import wind_at


@njit(cache=True)
def sense(kind, ref_p, hal_p, est_p, att_p, y, t, ideal, meas, hal_s, est_s, att_s):
    """(x_des, (x_hat, z_hat, theta_hat), hal_s, est_s, att_s) at the start of a period; ``meas`` =
    (x_meas, z_meas, saturated, new_sample) of a non-ideal velocity sensor (ignored when ``ideal``)."""
    x_des = reference_update(ref_p, t)
    xm, zm, _, new = meas
    if ideal:
        if kind == PLANT_FULL:
            xm, zm = ideal_velocity(y)
        else:
            xm, zm = y[X_XDOT], y[X_ZDOT]
        new = True
    # latched commands are fed wingbeat means of the ideal sensors' signals
    m = beat_mean(att_s, att_s.active[CMD_F]) if att_p.latch and kind == PLANT_FULL else np.empty(0)
    if ideal and m.size > 0:
        xm, zm = m[0], m[1]
    hal_s, dtheta = haltere_update(hal_p, hal_s)
    est_s, est = estimator_update(est_p, est_s, dtheta, xm, zm, new)
    if att_p.enabled:
        att_s, e = attitude_sense(att_p, att_s, y, t, m, x_des)
        est = (est[0], est[1], e[1])
    return x_des, est, hal_s, est_s, att_s


@njit(cache=True)
def _free_piece(fp, att_p, att_s, hal, q_hat, y, t, phase, cmd, dur, rec, work, acc):
    """One stretch of the free-flying plant at a fixed wing command: (t, phase, pitch-rate integral, haltere
    model state, q_hat, att_s (its efference memory updated), status); acc (6,) gathers the stretch's
    integrals of the ideal sensors' signals when the commands are latched."""
    if att_p.rates == RATES_HALTERES:
        air = np.empty(3)
        wind_at(fp.wind, t, air)
        att_s = remember(att_s, t, reafference_inputs(cmd, y[Y_QUAT:Y_QUAT + 4], y[Y_VEL] - air[0],
                                                      y[Y_VEL + 1] - air[1], y[Y_VEL + 2] - air[2]))
    t, phase, done, h, status = plant_piece(fp, y, t, phase, cmd, dur, rec, work)
    inc = pitch_rate_integral(rec, done, y[Y_Q], h)
    if att_p.latch:
        beat_samples(rec, done, y, t, acc, att_p.lateral_world)
    if att_p.rates == RATES_HALTERES:
        hal = haltere_model_process(att_p.hal, hal, rec, done, y, t, phase)
        q_hat = integrate_rates(att_p, q_hat, hal, att_s.hist_t, att_s.hist_x, att_s.hist_n, rec, done, t, cmd)
    return t, phase, inc, hal, q_hat, att_s, status


@njit(cache=True)
def time_to_next_beat(phase, f):
    """The time (ms) from wing phase ``phase`` (cycles) to the next wingbeat's start at frequency f (1/ms): a
    whole beat when a beat begins now (within 1e-9 of a cycle). Where a latched command's period splits
    (``_actuate_free``); guf.experiments.animate rebuilds old results' phase by the same rule."""
    frac = phase - math.floor(phase)
    return ((1.0 - frac) if frac > 1e-9 else 1.0) / f


@njit(cache=True)
def _actuate_free(fp, att_p, Ts, phi, f, sat, ctrl_out, x_des, est, sensor_saturated, y, t, phase, att_s, row,
                  rec, work):
    """Free flight's half of ``actuate`` after the longitudinal limits: the lateral controller, the log, the
    plant over the period (split at a wingbeat's start when the command is latched)."""
    att_s, lat = lateral_update(att_p, att_s, att_s.est)
    asym, rollm, clipped = lat
    sat = sat or clipped
    pending = np.zeros(CMD_SIZE)
    pending[CMD_F] = f
    pending[CMD_PHI] = phi
    pending[CMD_ASYM] = asym
    pending[CMD_ROLL] = rollm
    active = att_s.active
    latched = att_s.latched
    frac = phase - math.floor(phase)
    if not att_p.latch or not latched or frac < 1e-9 or 1.0 - frac < 1e-9:  # no latch, or a wingbeat begins now
        active = pending
        latched = True
    write_log_row(row, t, y, est, phi, f, ctrl_out, sat, x_des, sensor_saturated, phase)
    write_free_row(row, att_s.est, asym, rollm, active, att_p.yaw_des)
    hal, q_hat = att_s.hal, att_s.q_hat
    increment = 0.0
    status = 0
    remaining = Ts
    acc = np.zeros(N_BEAT)
    t_start = t
    if att_p.latch:
        # the next wingbeat's start under the active command
        to_next = time_to_next_beat(phase, active[CMD_F])
        if to_next < Ts - 1e-9:
            t, phase, inc, hal, q_hat, att_s, status = _free_piece(fp, att_p, att_s, hal, q_hat, y, t, phase,
                                                                   active, to_next, rec, work, acc)
            increment += inc
            remaining = Ts - to_next
            active = pending
    if status == 0:
        t, phase, inc, hal, q_hat, att_s, status = _free_piece(fp, att_p, att_s, hal, q_hat, y, t, phase, active,
                                                               remaining, rec, work, acc)
        increment += inc
    att_s = AttitudeState(q_hat, hal, att_s.xc, active, latched, att_s.est, att_s.hist_t, att_s.hist_x,
                          att_s.hist_n, att_s.beat_int, att_s.beat_dur, att_s.beat_n)
    if att_p.latch:
        att_s = push_beat(att_s, acc, t - t_start)
    return t, phase, increment, att_s, status


@njit(cache=True)
def actuate(kind, fp, mp, lim_p, att_p, Ts, ctrl_out, x_des, est, sensor_saturated, y, t, phase, hal_s, att_s,
            row, rec, work):
    """Limit the controller's command, log the period, run the plant over it (y in place) and measure the
    haltere's increment; rec and work: the full plant's work arrays (guf.plant.flyplant.plant_work). Returns
    (t, phase, hal_s, att_s, status)."""
    phi, f, sat = limits_update(lim_p, ctrl_out[0], ctrl_out[1])
    if att_p.enabled or att_p.latch:
        t, phase, increment, att_s, status = _actuate_free(fp, att_p, Ts, phi, f, sat, ctrl_out, x_des, est,
                                                           sensor_saturated, y, t, phase, att_s, row, rec, work)
        return t, phase, haltere_measure(hal_s, increment), att_s, status
    write_log_row(row, t, y, est, phi, f, ctrl_out, sat, x_des, sensor_saturated, phase)
    t, phase, increment, status = plant_period(kind, fp, mp, y, t, phase, phi, f, Ts, rec, work)
    return t, phase, haltere_measure(hal_s, increment), att_s, status
