"""Metrics of closed-loop runs: wingbeat averages, step-response figures and the measured delay margin."""

from __future__ import annotations

import numpy as np

from guf.design.controller import step_metrics


def beat_average(t: np.ndarray, x: np.ndarray, period: float, beats: int = 5) -> np.ndarray:
    """Moving average over ``beats`` wingbeat periods (removes the wingbeat oscillation for the metrics)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    n = max(1, int(round(beats * period / dt)))
    k = np.ones(n) / n
    out = np.full(x.shape, np.nan)
    if x.size >= n:
        out[n // 2: n // 2 + x.size - n + 1] = np.convolve(x, k, mode="valid")
    return out  # NaN where the window does not fit: the ends carry no average


def step_summary(res, reference, period: float, window_ms: float = 1000.0) -> dict:
    """Rise time, settling time, steady-state error, max |z_dot| and ranges, as the issue asks."""
    t = res.t
    xd = beat_average(t, res.state[:, 0], period)
    step = reference.after - reference.before
    m = step_metrics(t, xd - reference.before, reference.t_step, step)
    tail = t >= t[-1] - window_ms
    ss = float(np.nanmean(xd[tail]) - reference.after)
    ss_hat = float(np.nanmean(beat_average(t, res.estimate[:, 0], period)[tail]) - reference.after)
    return {
        "set_point_m_s": reference.after,
        "rise_time_ms": m["rise_time_ms"],
        "settling_time_ms": m["settling_time_ms"],
        "overshoot_percent": m["overshoot_percent"],
        "steady_state_error_m_s": ss,
        "steady_state_error_relative": ss / reference.after if reference.after else None,
        "steady_state_estimate_error_m_s": ss_hat,
        "max_abs_z_dot_m_s": float(np.max(np.abs(res.state[:, 1]))),
        "theta_range_deg": [float(np.degrees(res.state[:, 2].min())), float(np.degrees(res.state[:, 2].max()))],
        "f_range_hz": [float(res.command[:, 1].min() * 1e3), float(res.command[:, 1].max() * 1e3)],
        "phi_range_deg": [float(np.degrees(res.command[:, 0].min())), float(np.degrees(res.command[:, 0].max()))],
        "saturated_fraction": float(np.mean(res.saturated)),
        "metrics_note": "rise/settling/steady state on the wingbeat-averaged speed; steady state over the last "
                        f"{window_ms:g} ms; max |z_dot| and ranges on the raw signals",
        "status": res.status,
    }


def measure_delay_margin(run_with_delay, Ts: float, max_steps: int = 400, growth_limit: float = 3.0) -> dict:
    """Smallest pitch-rate delay (whole controller steps) at which the loop loses stability.

    run_with_delay(n) returns a LoopResult for a delay of n steps; the loop counts as
    unstable when its pitch deviation from the final second's mean grows: the peak
    over the last third exceeds ``growth_limit`` times the peak over the middle third,
    or the run diverged.
    """

    def unstable(n):
        r = run_with_delay(n)
        if r.status != "ok":
            return True
        th = r.state[:, 2] - np.mean(r.state[-int(1000 / Ts):, 2])
        m = th.size // 3
        a = np.max(np.abs(th[m:2 * m])) + 1e-12
        b = np.max(np.abs(th[2 * m:]))
        return b > growth_limit * a

    lo, hi = 0, None
    n = 1
    while n <= max_steps:
        if unstable(n):
            hi = n
            break
        lo = n
        n *= 2
    if hi is None:
        return {"delay_margin_ms": None, "note": f"stable up to {lo * Ts:g} ms"}
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if unstable(mid):
            hi = mid
        else:
            lo = mid
    return {"stable_delay_ms": lo * Ts, "unstable_delay_ms": hi * Ts, "delay_margin_ms": 0.5 * (lo + hi) * Ts}
