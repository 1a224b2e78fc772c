"""The closed loop, wired in one readable place (paper Fig. 3 with sensors of section IV).

Per control period Ts (the controller's step, where it is discretised):

    sensors (ideal: true velocities, haltere = true pitch rate)  ->  estimates
    x_hat, z_hat from the velocity sensor; theta_hat = integral of the haltere's pitch rate
    controller (guf.design.controller): feedforward(x_des) + discrete feedback  ->  (phi, f)
    plant held at that wing command for Ts: the full flapping model (guf.plant.flyplant),
    the stroke-averaged design model (guf.design.averaged) or the linear model (guf.design.linear)

Commands are clipped to the actuation limits (the saturation is recorded).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from guf.design.controller import ControllerDesign, discretise
from guf.conventions import pitch_from_quat
from guf.errors import GufError
from guf.plant.kinematics import COMMAND_LIMITS, WingCommand
from guf.plant.flyplant import REC_T, REC_Y, STATUS, FlyPlant, PlantState, initial_state

F_LIM = COMMAND_LIMITS["frequency"][:2]
PHI_LIM = COMMAND_LIMITS["mean_stroke"][:2]


@dataclass
class StepReference:
    """Forward-speed set point: ``before`` until ``t_step`` ms, then ``after`` (mm/ms = m/s).

    ``smoothing_ms`` > 0 passes the step through a first-order lag of that time
    constant (exact exponential), so the feedforward terms move smoothly instead
    of jumping; 0 is the paper's bare step.
    """

    after: float = 0.25
    t_step: float = 1000.0
    before: float = 0.0
    smoothing_ms: float = 0.0

    def __call__(self, t: float) -> float:
        if t < self.t_step:
            return self.before
        if self.smoothing_ms <= 0.0:
            return self.after
        return self.after + (self.before - self.after) * math.exp(-(t - self.t_step) / self.smoothing_ms)


@dataclass
class PiecewiseReference:
    """Forward-speed set point linear through the points (times_ms, speeds_m_s), held outside them."""

    times_ms: tuple
    speeds_m_s: tuple

    def __post_init__(self):
        self._t = np.asarray(self.times_ms, float)
        self._v = np.asarray(self.speeds_m_s, float)
        if self._t.ndim != 1 or self._t.size == 0 or self._t.shape != self._v.shape or np.any(np.diff(self._t) <= 0):
            raise GufError("a piecewise reference needs increasing times_ms and as many speeds_m_s")

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self._t, self._v))


class NestedController:
    """The discrete-time nested controller at step Ts (ms), with its pitch estimator.

    ``update`` takes the forward and vertical velocity estimates (mm/ms) and the
    pitch-rate increment integrated over the last period (rad), returns the wing
    command and the parts of it. ``rate_delay`` delays the pitch-rate signal by a
    whole number of controller steps (for delay-margin experiments).
    """

    def __init__(self, design: ControllerDesign, Ts: float, method: str = "tustin", theta_hat0: float = 0.0,
                 rate_delay: int = 0):
        self.design = design
        self.Ts = float(Ts)
        sysd = discretise(design, Ts, method)
        self.Ad, self.Bd, self.Cd, self.Dd = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
        self.xc = np.zeros(self.Ad.shape[0])
        self.theta_hat = float(theta_hat0)
        self.rate_buffer = [0.0] * int(rate_delay)
        self.saturated = False

    def update(self, x_des: float, x_hat: float, z_hat: float, dtheta: float) -> dict:
        """dtheta: the integral of the haltere's pitch rate over the last period (rad)."""
        if self.rate_buffer:
            self.rate_buffer.append(dtheta)
            dtheta = self.rate_buffer.pop(0)
        self.theta_hat += dtheta
        phi_ff, f_ff, th_ff = self.design.feedforward(x_des)
        w = np.array([x_des - x_hat, th_ff - self.theta_hat, z_hat])
        u_fb = self.Cd @ self.xc + self.Dd @ w
        self.xc = self.Ad @ self.xc + self.Bd @ w
        phi = phi_ff + u_fb[0]
        f = f_ff + u_fb[1]
        phi_c = min(max(phi, PHI_LIM[0]), PHI_LIM[1])
        f_c = min(max(f, F_LIM[0]), F_LIM[1])
        self.saturated = (phi_c != phi) or (f_c != f)
        return {"phi": phi_c, "f": f_c, "phi_ff": phi_ff, "f_ff": f_ff, "theta_ff": th_ff,
                "theta_hat": self.theta_hat, "saturated": self.saturated}


@dataclass
class LoopResult:
    """Time series at the controller rate (ms, mm/ms, rad, rad/ms, 1/ms)."""

    t: np.ndarray
    state: np.ndarray  # (n, 4): x_dot, z_dot, theta, theta_dot (true)
    estimate: np.ndarray  # (n, 3): x_hat, z_hat, theta_hat
    command: np.ndarray  # (n, 4): phi, f, phi_ff, f_ff
    x_des: np.ndarray
    saturated: np.ndarray
    position: np.ndarray | None = None  # (n, 3) mm, full model only
    status: str = "ok"
    message: str = "completed"
    extra: dict = field(default_factory=dict)


def _pitch(y) -> float:
    """Pitch (positive nose down) of the body state y (13,)."""
    return pitch_from_quat(y[3:7])


def _finish(res: "LoopResult", vsat, sensors, status: int, state: PlantState) -> "LoopResult":
    """Attach the sensor record and, for a run that stopped early, when and why."""
    res.extra["vision_saturated"] = vsat
    res.extra["sensors"] = sensors.name
    if status != 0:
        res.status = STATUS[status]
        res.message = f"diverged at t = {state.t:.3f} ms: {STATUS[status]}"
    return res


def _start(design: ControllerDesign, plant: FlyPlant, reference, state: PlantState | None) -> PlantState:
    """The initial plant state (the feedforward trim pitch of the first set point unless given), checked."""
    if state is None:
        phi0, f0, th0 = design.feedforward(reference(0.0))
        state = initial_state(pitch=th0)
    plant.check_state(state)
    return state


class IdealSensors:
    """True world-frame forward and vertical velocity (the haltere path is separate and always ideal)."""

    name = "ideal"

    def measure(self, t: float, y: np.ndarray) -> tuple[float, float, bool]:
        return float(y[7]), float(y[9]), False


class VisionSensors:
    """The fly's eye in a scene: render (head level) -> EMDs -> matched filters -> eq. 18 inverses.

    Updated every ``dt_ms`` (the vision step, 200 Hz by default) and held in
    between; ``measure`` returns (x_hat, z_hat, saturated). Saturated estimates
    are clipped to the fit's branch and flagged.
    """

    name = "vision"

    def __init__(self, eye, scene, filters, emd_params=None, dt_ms: float = 5.0, head: str = "level",
                 forward_lowpass_ms: float = 200.0, render_method: str = "auto"):
        from guf.conventions import quat_to_matrix
        from guf.vision.emd import EMDArray, EMDParams
        from guf.vision.eye import eye_rotation
        from guf.vision.render import Renderer

        self.mx, self.mz, self.fit_x, self.fit_z = filters
        self._est_x = self.fit_x.estimator()
        self._est_z = self.fit_z.estimator()
        self._mx = np.ascontiguousarray(self.mx.m)
        self._mz = np.ascontiguousarray(self.mz.m)
        self.renderer = Renderer.of(eye, scene, method=render_method)
        self.emd = EMDArray(eye.pairs, dt_ms, emd_params or EMDParams())
        self.dt = float(dt_ms)
        self.head = head
        self._q2R = quat_to_matrix
        self._eye_rot = eye_rotation
        self.t_next = -math.inf
        self.last = (0.0, 0.0, False)
        self.frame = np.empty(eye.n_receptors)
        self.clock = {"eye_s": 0.0, "emd_s": 0.0, "filters_s": 0.0}
        # first-order low-pass of the forward estimate (exact at the vision step; 0 = none): the texture
        # sweeping past modulates the EMDs at v / lambda (2.5 Hz at 0.25 m/s on the 100 mm floor grating)
        self.lp_gain = 1.0 - math.exp(-self.dt / forward_lowpass_ms) if forward_lowpass_ms > 0 else 1.0
        self.x_filt = None

    @staticmethod
    def _level(y) -> np.ndarray:
        """guf.vision.eye.eye_rotation(R_WB, "level") straight from the quaternion: the yaw of the body x axis."""
        w, x, yy, z = y[3], y[4], y[5], y[6]
        fx, fy = 1.0 - 2.0 * (yy * yy + z * z), 2.0 * (x * yy + w * z)
        if math.hypot(fx, fy) <= 1e-9:
            from guf.conventions import quat_to_matrix
            from guf.vision.eye import eye_rotation

            return eye_rotation(quat_to_matrix(y[3:7]), "level")
        yaw = math.atan2(fy, fx)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def measure(self, t: float, y: np.ndarray) -> tuple[float, float, bool]:
        if t + 1e-9 >= self.t_next:
            pc = time.perf_counter
            c0 = pc()
            R_WE = self._level(y) if self.head == "level" else self._eye_rot(self._q2R(y[3:7]), self.head)
            self.renderer.render(y[0:3], R_WE, out=self.frame)
            c1 = pc()
            eps = self.emd.step(self.frame)
            c2 = pc()
            xh, sx = self._est_x(float(self._mx @ eps))
            zh, sz = self._est_z(float(self._mz @ eps))
            self.x_filt = xh if self.x_filt is None else self.x_filt + self.lp_gain * (xh - self.x_filt)
            self.last = (self.x_filt, zh, sx or sz)
            c3 = pc()
            self.clock["eye_s"] += c1 - c0
            self.clock["emd_s"] += c2 - c1
            self.clock["filters_s"] += c3 - c2
            self.t_next = (self.t_next if math.isfinite(self.t_next) else t) + self.dt
        return self.last


def run_full(design: ControllerDesign, plant: FlyPlant, reference, duration_ms: float, Ts: float = 1.0,
             state: PlantState | None = None, method: str = "tustin", rate_delay: int = 0, progress=None,
             theta_hat0: float | None = None, sensors=None, timing: dict | None = None) -> LoopResult:
    """Fly the full flapping model with the nested controller.

    ``sensors``: IdealSensors (default) or VisionSensors for the velocity
    estimates; pitch is always the integrated haltere rate. Every control period
    the plant runs n = ceil(Ts spb f) steps of Ts / n, so it keeps at least
    ``plant.steps_per_beat`` steps per wingbeat and meets the controller's clock
    exactly. ``timing`` (a dict) receives the wall time spent in the plant, the
    sensors and the controller.
    """
    import time as _time

    sensors = sensors or IdealSensors()
    state = _start(design, plant, reference, state)
    th_true0 = _pitch(state.y)
    ctrl = NestedController(design, Ts, method, theta_hat0=th_true0 if theta_hat0 is None else theta_hat0,
                            rate_delay=rate_delay)
    n = int(round(duration_ms / Ts))
    t = np.zeros(n)
    X = np.zeros((n, 4))
    E = np.zeros((n, 3))
    U = np.zeros((n, 4))
    XD = np.zeros(n)
    SAT = np.zeros(n, dtype=bool)
    VSAT = np.zeros(n, dtype=bool)
    P = np.zeros((n, 3))
    dtheta = 0.0
    status = 0
    k_done = n
    clock = {"plant_s": 0.0, "sensors_s": 0.0, "controller_s": 0.0}
    pc = _time.perf_counter
    for k in range(n):
        y = state.y
        tk = state.t
        x_des = reference(tk)
        c0 = pc()
        x_hat, z_hat, vsat = sensors.measure(tk, y)
        c1 = pc()
        out = ctrl.update(x_des, x_hat, z_hat, dtheta)
        cmd = WingCommand(frequency=out["f"], mean_stroke=out["phi"])
        c2 = pc()
        t[k] = tk
        X[k] = (y[7], y[9], _pitch(y), y[11])
        E[k] = (x_hat, z_hat, out["theta_hat"])
        U[k] = (out["phi"], out["f"], out["phi_ff"], out["f_ff"])
        XD[k] = x_des
        SAT[k] = out["saturated"]
        VSAT[k] = vsat
        P[k] = y[0:3]
        m = max(1, math.ceil(Ts * plant.steps_per_beat * cmd.frequency - 1e-9))
        rec, status = plant.step(state, cmd, m, record=True, dt=Ts / m)
        # haltere: the pitch rate integrated over the period (trapezoid over the plant steps)
        q = np.append(rec[:, REC_Y + 11], state.y[11])
        dtheta = float(np.sum(0.5 * (q[1:] + q[:-1])) * (Ts / m))
        c3 = pc()
        clock["sensors_s"] += c1 - c0
        clock["controller_s"] += c2 - c1
        clock["plant_s"] += c3 - c2
        if progress is not None:
            progress(Ts)
        if status != 0:
            k_done = k + 1
            break
    if timing is not None:
        timing.update(clock)
    res = LoopResult(t[:k_done], X[:k_done], E[:k_done], U[:k_done], XD[:k_done], SAT[:k_done], P[:k_done])
    return _finish(res, VSAT[:k_done], sensors, status, state)


def run_full_compiled(design: ControllerDesign, plant: FlyPlant, reference, duration_ms: float, Ts: float = 1.0,
                      state: PlantState | None = None, method: str = "tustin", progress=None,
                      theta_hat0: float | None = None, sensors=None, timing: dict | None = None) -> LoopResult:
    """:func:`run_full` with each stretch between sensor updates in one compiled call (guf.loopkernel).

    The same loop, step for step (tests hold the two equal to round-off): ideal
    sensors read the true state every control period; vision sensors are
    updated by Python every vision step and held in between.
    """
    import time as _time

    from guf.loopkernel import LOG_SIZE, control_periods, record_buffer
    from guf.plant.flyplant import METHODS

    sensors = sensors or IdealSensors()
    state = _start(design, plant, reference, state)
    sysd = discretise(design, Ts, method)
    Ad, Bd, Cd, Dd = (np.ascontiguousarray(np.asarray(m, dtype=float)) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
    xc = np.zeros(Ad.shape[0])
    theta_hat = _pitch(state.y) if theta_hat0 is None else float(theta_hat0)
    lim = np.array([F_LIM[0], F_LIM[1], PHI_LIM[0], PHI_LIM[1]])
    fits = [np.ascontiguousarray(np.asarray(c, dtype=float)) for c in (design.phi_fit, design.f_fit, design.theta_fit)]
    n = int(round(duration_ms / Ts))
    ideal = isinstance(sensors, IdealSensors)
    chunk = n if ideal else max(1, int(round(getattr(sensors, "dt", Ts) / Ts)))
    if ideal and progress is not None:
        chunk = max(1, int(round(50.0 / Ts)))
    log = np.zeros((n, LOG_SIZE))
    VSAT = np.zeros(n, dtype=bool)
    rec = record_buffer(Ts, plant.steps_per_beat, F_LIM[1])
    dtheta = 0.0
    k = 0
    status = 0
    clock = {"plant_and_controller_s": 0.0, "sensors_s": 0.0}
    pc = _time.perf_counter
    while k < n and status == 0:
        m = min(chunk, n - k)
        c0 = pc()
        xh, zh, vs = (0.0, 0.0, False) if ideal else sensors.measure(state.t, state.y)
        c1 = pc()
        # the set point at the start of each period of this stretch
        tk = state.t + Ts * np.arange(m)
        xd = np.array([reference(float(ti)) for ti in tk])
        t_new, ph, theta_hat, dtheta, done, status = control_periods(
            state.y, state.t, state.phase, m, float(Ts), int(plant.steps_per_beat), METHODS[plant.method],
            plant._prm, plant._wind, plant.longitudinal, Ad, Bd, Cd, Dd, xc, theta_hat, fits[0], fits[1], fits[2],
            lim, xd, ideal, float(xh), float(zh), dtheta, log[k:k + m], rec)
        state.t, state.phase = t_new, ph
        VSAT[k:k + done] = vs
        c2 = pc()
        clock["sensors_s"] += c1 - c0
        clock["plant_and_controller_s"] += c2 - c1
        k += done
        if progress is not None:
            progress(done * Ts)
    if timing is not None:
        timing.update(clock)
        if hasattr(sensors, "clock"):
            timing.update(sensors.clock)
    L = log[:k]
    y = L[:, 1:14]
    pitch = np.array([_pitch(r) for r in y])
    res = LoopResult(L[:, 0], np.column_stack([y[:, 7], y[:, 9], pitch, y[:, 11]]), L[:, 14:17], L[:, 17:21],
                     L[:, 22], L[:, 21] > 0.5, y[:, 0:3])
    return _finish(res, VSAT[:k], sensors, status, state)


def run_model(design: ControllerDesign, f, reference, duration_ms: float, Ts: float = 1.0, x0=None,
              method: str = "tustin", rate_delay: int = 0, substeps: int = 1) -> LoopResult:
    """The same loop on a longitudinal model dx/dt = f(x, u) (x = (x_dot, z_dot, theta, theta_dot),
    u = (phi, f)): the stroke-averaged design model or its linearisation. RK4 with ``substeps``
    steps per control period."""
    if x0 is None:
        phi0, f0, th0 = design.feedforward(reference(0.0))
        x0 = np.array([reference(0.0), 0.0, th0, 0.0])
    x = np.asarray(x0, float).copy()
    ctrl = NestedController(design, Ts, method, theta_hat0=x[2], rate_delay=rate_delay)
    n = int(round(duration_ms / Ts))
    t = np.arange(n) * Ts
    X = np.zeros((n, 4))
    E = np.zeros((n, 3))
    U = np.zeros((n, 4))
    XD = np.zeros(n)
    SAT = np.zeros(n, dtype=bool)
    dtheta = 0.0
    h = Ts / substeps
    status, msg = "ok", "completed"
    k_done = n
    for k in range(n):
        x_des = reference(t[k])
        out = ctrl.update(x_des, x[0], x[1], dtheta)
        X[k] = x
        E[k] = (x[0], x[1], out["theta_hat"])
        U[k] = (out["phi"], out["f"], out["phi_ff"], out["f_ff"])
        XD[k] = x_des
        SAT[k] = out["saturated"]
        u = np.array([out["phi"], out["f"]])
        th_before = x[2]
        for _ in range(substeps):
            k1 = f(x, u)
            k2 = f(x + 0.5 * h * k1, u)
            k3 = f(x + 0.5 * h * k2, u)
            k4 = f(x + h * k3, u)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        dtheta = x[2] - th_before  # the exact integral of theta_dot over the period
        if not np.all(np.isfinite(x)) or abs(x[0]) > 2.0 or abs(x[2]) > math.pi / 2:
            status, msg = "diverged", f"diverged at t = {t[k] + Ts:.1f} ms"
            k_done = k + 1
            break
    return LoopResult(t[:k_done], X[:k_done], E[:k_done], U[:k_done], XD[:k_done], SAT[:k_done], status=status,
                      message=msg)


def run_averaged(design: ControllerDesign, lm, reference, duration_ms: float, **kw) -> LoopResult:
    """The loop on the stroke-averaged design model (guf.design.averaged.LongitudinalModel)."""
    return run_model(design, lm, reference, duration_ms, **kw)


def run_linear(design: ControllerDesign, reference, duration_ms: float, **kw) -> LoopResult:
    """The loop on the linearisation the design was made on: dx/dt = A (x - X*) + B (u - U*)."""
    A, B = design.lin.A, design.lin.B
    x0, u0 = design.lin.trim.x, design.lin.trim.u
    return run_model(design, lambda x, u: A @ (x - x0) + B @ (u - u0), reference, duration_ms, **kw)


def beat_average(t: np.ndarray, x: np.ndarray, period: float, beats: int = 5) -> np.ndarray:
    """Moving average over ``beats`` wingbeat periods (removes the wingbeat oscillation for the metrics)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    n = max(1, int(round(beats * period / dt)))
    k = np.ones(n) / n
    out = np.full(x.shape, np.nan)
    if x.size >= n:
        out[n // 2: n // 2 + x.size - n + 1] = np.convolve(x, k, mode="valid")
    return out  # NaN where the window does not fit: the ends carry no average


def step_summary(res: LoopResult, reference: StepReference, period: float, window_ms: float = 1000.0) -> dict:
    """Rise time, settling time, steady-state error, max |z_dot| and ranges, as the issue asks."""
    from guf.design.controller import step_metrics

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
