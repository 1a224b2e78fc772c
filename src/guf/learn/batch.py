"""The flies every guf environment steps: N flapping flies, each advanced one control step in one compiled call.

:class:`FlyBatch` holds N flies of one task (:mod:`guf.learn.config`): their plant states, episode clocks,
start perturbations, set points and torque pulses, and what each observes. :meth:`FlyBatch.step` applies one
action per fly (the actuation modes, :data:`ACTION_MODES`, clipped to their limits), runs the full flapping
plant of every active fly for one control step (one wingbeat at the commanded frequency, or 1/rate) in
:func:`step_flies` (numba, threads over the flies), then computes the observations, rewards and terminations.
The single environment is a batch of one and the vector environment a batch of many: a fly's trajectory is the
same bit for bit in either, on any number of threads (each fly's arithmetic is its own).

Observations (``observation.sources``, in this order):

* ``state`` (ideal): the position error (mm; x, z planar, or x, y, z), the attitude error from the trim (deg;
  pitch, or roll, pitch, yaw), the velocity (m/s; world frame), the body rates (deg/s);
* ``halteres``: the body rates averaged over the step (deg/s; the integral of the rate over the step divided
  by its length, the paper's haltere signal) and their integral since the episode began plus the start's
  attitude error (deg; the paper's pitch estimate, a small-angle estimate in 6 DOF);
* ``vision``: the eye's forward and vertical velocity estimates (m/s; EMDs, matched filters and eq. 18,
  sampled at the vision rate and held, as guf.loop.sensors.VisionSensor);
* ``receptors``: the receptor values of the last frame; ``emd``: the EMD outputs of the last frame;
* speed and corridor tasks then add the set point (m/s) and the forward-speed error (m/s) from the sources'
  own estimate (vision's if given, else the state's).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from guf.errors import GufError
from guf.loop.plants import FullPlantParams, plant_piece
from guf.loop.sensors import rate_integral
from guf.plant.flyplant import METHODS, REC_SIZE, REC_Y, STATUS, euler_zyx, plant_work

#: the actuation modes an action sets, per plant: (name in edge units, index in the 7-vector command, factor
#: from edge to internal units)
ACTION_MODES = {
    False: (("frequency_hz", 0, 1e-3), ("mean_stroke_deg", 1, math.pi / 180.0)),
    True: (("frequency_hz", 0, 1e-3), ("mean_stroke_deg", 1, math.pi / 180.0), ("amplitude_asym", 3, 1.0),
           ("roll_deg", 5, math.pi / 180.0)),
}
_LIMIT_KEY = {"frequency_hz": "frequency", "mean_stroke_deg": "mean_stroke", "amplitude_asym": "amplitude_asym",
              "roll_deg": "roll"}
#: the nominal step of the reward's rate (ms): a step of dt earns dt / REWARD_STEP_MS times the rate
REWARD_STEP_MS = 5.0
_R_OMEGA = REC_Y + 10


class ActionError(GufError):
    """An action the environment cannot apply (wrong shape, not finite)."""


@njit(cache=True, nogil=True)
def step_flies(fp, prm, Y, T, PH, CMD, DUR, PULSE, ACTIVE, RATES, STATUS_OUT, rows, first, stride):
    """Advance flies i = first, first + stride, ... that are active (ACTIVE[i]) by DUR[i] ms of the full plant
    at the command CMD[i] (7,), each state (Y[i], T[i], PH[i]) in place, with its torque pulse PULSE[i] (5,)
    (guf.plant.flyplant.pulse_at) written into ``prm.pulse`` before it flies (``prm``: a copy of the plant's
    parameters that this call alone uses). ``rows``: the most plant steps a control step takes. RATES[i] (3,)
    receives the body rates' integrals over the step (rad), STATUS_OUT[i] the plant's status (0: ok).

    Releases the GIL: threads of a batch call it on disjoint sets of flies (:meth:`FlyBatch.step`)."""
    n = Y.shape[0]
    f = FullPlantParams(prm, fp.wind, fp.steps_per_beat, fp.method, fp.longitudinal)
    work = plant_work(prm.r.shape[0])
    rec = np.empty((rows, REC_SIZE))
    for i in range(first, n, stride):
        if not ACTIVE[i]:
            continue
        for k in range(5):
            prm.pulse[k] = PULSE[i, k]
        y = Y[i]
        t, ph, done, h, st = plant_piece(f, y, T[i], PH[i], CMD[i], DUR[i], rec, work)
        T[i] = t
        PH[i] = ph
        for k in range(3):
            RATES[i, k] = rate_integral(rec, done, _R_OMEGA + k, y[10 + k], h)
        STATUS_OUT[i] = st


def _quat_from_euler(roll, pitch, yaw) -> np.ndarray:
    """Scalar-first quaternions (n, 4) of R_WB = Rz(yaw) Ry(pitch) Rx(roll) (rad arrays (n,))."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr, cy * sp * cr + sy * cp * sr,
                     sy * cp * cr - cy * sp * sr], axis=-1)


class FlyBatch:
    """N flies of one task (a :class:`guf.learn.config.TaskConfig`), stepped together.

    ``threads``: the threads that call the compiled step (default: the config's ``learner.threads``, else one per
    core), never more than the flies.
    Attributes a caller reads: ``n``, ``action_low``/``action_high`` (edge units), ``action_names``,
    ``trim_action`` (the hover trim's modes), ``obs_names``/``obs_units``, ``obs_size``.
    """

    def __init__(self, cfg, n: int, threads: int | None = None):
        from guf.plant.aero import Aero
        from guf.plant.flyplant import FlyPlant
        from guf.plant.forces import cached_hover_trim
        from guf.plant.kinematics import COMMAND_LIMITS
        from guf.plant.model import FlyModel

        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise GufError(f"a batch has at least one fly, got n={n!r}")
        self.cfg, self.n = cfg, int(n)
        t = cfg.task
        self.six_dof, self.kind = bool(t.six_dof), t.kind
        p = cfg.plant
        model = FlyModel(aero=Aero(n_strips=p.strips, coefficients=p.coefficients))
        self.plant = FlyPlant(model=model, longitudinal=not self.six_dof, steps_per_beat=p.steps_per_beat,
                              method=p.method, ramp=False, max_tilt_deg=180.0)
        trim = cached_hover_trim(model)
        self.trim_pitch = float(trim.pitch)
        self._q_trim = _quat_from_euler(np.zeros(1), np.array([self.trim_pitch]), np.zeros(1))[0]
        self.fp = FullPlantParams(self.plant.params, self.plant.wind_packed, int(p.steps_per_beat),
                                  METHODS[p.method], not self.six_dof)
        nthreads = threads if threads is not None else (cfg.learner.threads or os.cpu_count() or 1)
        self.threads = max(1, min(int(nthreads), self.n))
        self._pool = None
        self.prms = tuple(self.plant.params._replace(pulse=np.zeros(5)) for _ in range(self.threads))
        modes = ACTION_MODES[self.six_dof]
        self.action_names = tuple(m[0] for m in modes)
        self._cmd_index = np.array([m[1] for m in modes])
        self._cmd_factor = np.array([m[2] for m in modes])
        lim = [COMMAND_LIMITS[_LIMIT_KEY[m[0]]] for m in modes]
        self.action_low = np.array([lo / m[2] for (lo, *_), m in zip(lim, modes)])
        self.action_high = np.array([hi / m[2] for (_, hi, *_), m in zip(lim, modes)])
        self.trim_action = np.zeros(len(modes))
        self.trim_action[0] = trim.frequency * 1e3
        self.trim_action[1] = math.degrees(trim.mean_stroke)
        self.action_half = 0.5 * (self.action_high - self.action_low)
        f_max = COMMAND_LIMITS["frequency"][1]
        self.step_fixed_ms = None if t.control == "wingbeat" else 1000.0 / t.control_rate_hz
        longest = (1.0 / COMMAND_LIMITS["frequency"][0]) if self.step_fixed_ms is None else self.step_fixed_ms
        self.rows = int(math.ceil(longest * p.steps_per_beat * f_max)) + 2
        self.vision = self._vision() if cfg.uses_vision else None
        self._layout()
        z = lambda *s: np.zeros((self.n, *s))  # noqa: E731
        self.Y, self.T, self.PH = z(13), z(), z()
        self.PULSE = z(5)
        self.RATES, self.STATUS = z(3), np.zeros(self.n, dtype=np.int64)
        self.rate_sum = z(3)  # integral of the body rates since the start, plus the start's attitude error (rad)
        self.last_rates = z(3)  # rad/ms
        self.target = z(3)
        self.setpoints = [np.zeros(1) for _ in range(self.n)]
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.done = np.ones(self.n, dtype=bool)
        self.worst = z(3)  # the episode's worst position (mm), attitude (deg), speed (m/s) errors, judged
        self.meas = z(2)  # vision's held (x_hat, z_hat), m/s
        self.vstate = [None] * self.n
        self.frames = z(self._n_receptors) if "receptors" in self.sources else None
        self.emds = z(self._n_emd) if "emd" in self.sources else None

    # ------------------------------------------------------------------------------------------ set-up
    def _vision(self):
        from guf.experiments.run import make_vision_sensor
        from guf.vision.emd import EMDParams

        c = self.cfg
        return make_vision_sensor(c.eye.build(), c.scene.build(), EMDParams(tau=c.sensors.emd_tau_ms),
                                  max(c.task.speed.max_m_s, 0.05), 1000.0 / c.sensors.vision_rate_hz, "level",
                                  0.0, field="task.speed.max_m_s", render_method=c.eye.render)

    def _layout(self):
        self.sources = tuple(self.cfg.observation.sources)
        self._n_receptors = self.vision.eye.n_receptors if self.vision is not None else 0
        self._n_emd = len(self.vision.eye.pairs) if self.vision is not None else 0
        planar = not self.six_dof
        pos = ("x", "z") if planar else ("x", "y", "z")
        att = ("pitch",) if planar else ("roll", "pitch", "yaw")
        rates = ("q",) if planar else ("p", "q", "r")
        names, units = [], []

        def add(ns, u):
            names.extend(ns)
            units.extend([u] * len(ns))

        for s in self.sources:
            if s == "state":
                add([f"{a}_error" for a in pos], "mm")
                add([f"{a}_error" for a in att], "deg")
                add([f"v{a}" for a in pos], "m/s")
                add([f"{a}_rate" for a in rates], "deg/s")
            elif s == "halteres":
                add([f"haltere_{a}" for a in rates], "deg/s")
                add([f"haltere_{a}_integral" for a in att], "deg")
            elif s == "vision":
                add(["x_hat", "z_hat"], "m/s")
            elif s == "receptors":
                add([f"receptor_{i}" for i in range(self._n_receptors)], "1")
            elif s == "emd":
                add([f"emd_{i}" for i in range(self._n_emd)], "1")
        if self.kind in ("speed", "corridor"):
            add(["set_point", "speed_error"], "m/s")
        self.obs_names, self.obs_units = tuple(names), tuple(units)
        self.obs_size = len(names)

    # ------------------------------------------------------------------------------------------ episodes
    def reset(self, i: int, rng: np.random.Generator) -> np.ndarray:
        """Start fly i's episode from a perturbation drawn from ``rng`` (a numpy Generator); its observation."""
        t = self.cfg.task
        s = t.start
        u = rng.uniform(-1.0, 1.0, size=12)
        dp, dv = u[0:3] * s.position_mm, u[3:6] * s.velocity_m_s
        da, dw = np.radians(u[6:9] * s.attitude_deg), np.radians(u[9:12] * s.rate_deg_s) * 1e-3
        if not self.six_dof:
            dp[1] = dv[1] = da[0] = da[2] = dw[0] = dw[2] = 0.0
        target = np.array([0.0, 0.0, t.start_height_mm])
        q = _quat_from_euler(np.array([da[0]]), np.array([self.trim_pitch + da[1]]), np.array([da[2]]))[0]
        self.Y[i] = np.concatenate([target + dp, q, dv, dw])
        self.T[i] = 0.0
        self.PH[i] = 0.0
        self.target[i] = target
        self.rate_sum[i] = da
        self.last_rates[i] = dw
        self.steps[i] = 0
        self.done[i] = False
        self.worst[i] = 0.0
        self.PULSE[i] = 0.0
        if self.kind in ("speed", "corridor"):
            sp = t.speed
            n_seg = int(math.ceil(t.duration_ms / sp.hold_ms)) + 1
            v = rng.uniform(sp.min_m_s, sp.max_m_s, size=n_seg)
            v[0] = 0.0
            self.setpoints[i] = v
        else:
            self.setpoints[i] = np.zeros(1)
        if self.kind == "perturbation":
            pc = t.pulse
            axis = pc.axes[int(rng.integers(len(pc.axes)))]
            start = rng.uniform(*pc.start_ms)
            amp = rng.uniform(*pc.amplitude_uNm) * (1.0 if rng.uniform() < 0.5 else -1.0)
            self.PULSE[i, 0], self.PULSE[i, 1] = start, start + pc.duration_ms
            self.PULSE[i, 2 + {"roll": 0, "pitch": 1, "yaw": 2}[axis]] = amp
        if self.vision is not None:
            self.vstate[i] = self.vision.initial_state()
            self.meas[i] = 0.0
            self._see(i)
        return self.observe(np.array([i]))[0]

    def set_point(self, i: int, t_ms: float) -> float:
        """Fly i's forward-speed set point (m/s) at time t_ms."""
        v = self.setpoints[i]
        k = min(int(t_ms // self.cfg.task.speed.hold_ms), v.size - 1)
        return float(v[k])

    def target_x(self, i: int, t_ms: float) -> float:
        """Where fly i's set points have carried its target along x by t_ms (mm): the integral of the set point."""
        v, hold = self.setpoints[i], self.cfg.task.speed.hold_ms
        k = min(int(t_ms // hold), v.size - 1)
        return float(self.target[i, 0] + hold * np.sum(v[:k]) + v[k] * (t_ms - k * hold))

    def _see(self, i):
        vs = self.vision
        self.vstate[i], m = vs.update(vs.params, self.vstate[i], (self.T[i], self.Y[i]))
        if m[3]:
            self.meas[i] = (m[0], m[1])
            if self.frames is not None:
                self.frames[i] = vs.frame
            if self.emds is not None:
                self.emds[i] = vs.last_eps

    # ------------------------------------------------------------------------------------------ one step
    def commands(self, actions: np.ndarray):
        """(clipped actions (n, k) in edge units, commands (n, 7) in internal units, clipped? (n,))."""
        a = np.asarray(actions, dtype=float)
        k = len(self.action_names)
        if a.shape != (self.n, k):
            raise ActionError(f"an action is {k} numbers ({', '.join(self.action_names)}) per fly: expected "
                              f"shape {(self.n, k)}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ActionError(f"an action is not finite: {a[~np.all(np.isfinite(a), axis=1)][0].tolist()}")
        c = np.clip(a, self.action_low, self.action_high)
        cmd = np.zeros((self.n, 7))
        cmd[:, self._cmd_index] = c * self._cmd_factor
        return c, cmd, np.any(c != a, axis=1)

    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        """Apply ``actions`` (n, k) to the active flies (default: those not done) for one control step.

        Returns (obs (n, obs_size), reward (n,), terminated (n,), truncated (n,), reasons (list of str per fly,
        "" if it goes on)); inactive flies' entries are zero / False / ""."""
        active = ~self.done if active is None else np.asarray(active, bool) & ~self.done
        a, cmd, clipped = self.commands(actions)
        self.last_cmd, self.last_clipped = cmd, clipped
        dur = (1.0 / cmd[:, 0]) if self.step_fixed_ms is None else np.full(self.n, self.step_fixed_ms)
        t0 = self.T.copy()
        self._fly(cmd, dur, active)
        idx = np.flatnonzero(active)
        dt = self.T - t0
        self.rate_sum[idx] += self.RATES[idx]
        self.last_rates[idx] = self.RATES[idx] / np.where(dt[idx] > 0, dt[idx], 1.0)[:, None]
        self.steps[idx] += 1
        if self.vision is not None:
            for i in idx:
                self._see(i)
        obs = np.zeros((self.n, self.obs_size))
        rew = np.zeros(self.n)
        term = np.zeros(self.n, dtype=bool)
        trunc = np.zeros(self.n, dtype=bool)
        reasons = [""] * self.n
        if idx.size:
            err = self.errors(idx)
            obs[idx] = self.observe(idx, err)
            rew[idx], term[idx], why = self._judge(idx, a[idx], dt[idx], err)
            for j, i in enumerate(idx):
                reasons[i] = why[j]
            trunc[idx] = ~term[idx] & (self.T[idx] >= self.cfg.task.duration_ms - 1e-9)
            self.done[idx] = term[idx] | trunc[idx]
            for i in idx[trunc[idx]]:
                reasons[i] = "time limit"
        return obs, rew, term, trunc, reasons

    def _fly(self, cmd, dur, active):
        """The compiled step of the active flies, on the batch's threads (disjoint flies per thread)."""
        args = (self.fp, None, self.Y, self.T, self.PH, cmd, dur, self.PULSE, active, self.RATES, self.STATUS,
                self.rows)
        nt = self.threads
        if nt == 1:
            step_flies(*args[:1], self.prms[0], *args[2:], 0, 1)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(nt, thread_name_prefix="guf-flies")
        jobs = [self._pool.submit(step_flies, self.fp, self.prms[c], *args[2:], c, nt) for c in range(nt)]
        for j in jobs:
            j.result()

    def close(self):
        """Stop the batch's threads."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # ------------------------------------------------------------------------------------------ what it sees
    def errors(self, idx):
        """(position error (m, 3) mm, attitude error (m, 3) rad, tilt (m,) rad from the trim attitude, set points
        (m,) m/s) of flies ``idx``."""
        Y = self.Y[idx]
        pe = Y[:, 0:3] - self.target[idx]
        sp = np.zeros(len(idx))
        if self.kind in ("speed", "corridor"):
            for j, i in enumerate(idx):
                sp[j] = self.set_point(i, self.T[i])
                pe[j, 0] = Y[j, 0] - self.target_x(i, self.T[i])
        eul = euler_zyx(Y[:, 3:7])
        ae = eul.copy()
        ae[:, 1] -= self.trim_pitch
        tilt = 2.0 * np.arccos(np.clip(np.abs(Y[:, 3:7] @ self._q_trim), 0.0, 1.0))
        return pe, ae, tilt, sp

    def observe(self, idx, errors=None) -> np.ndarray:
        """The observations (m, obs_size) of flies ``idx`` now (``errors``: theirs from :meth:`errors`, if known)."""
        idx = np.asarray(idx)
        pe, ae, _, sp = self.errors(idx) if errors is None else errors
        Y = self.Y[idx]
        planar = not self.six_dof
        pi, ai = ([0, 2], [1]) if planar else ([0, 1, 2], [0, 1, 2])
        parts = []
        for s in self.sources:
            if s == "state":
                parts += [pe[:, pi], np.degrees(ae[:, ai]), Y[:, 7:10][:, pi], np.degrees(Y[:, 10:13][:, ai]) * 1e3]
            elif s == "halteres":
                parts += [np.degrees(self.last_rates[idx][:, ai]) * 1e3, np.degrees(self.rate_sum[idx][:, ai])]
            elif s == "vision":
                parts.append(self.meas[idx])
            elif s == "receptors":
                parts.append(self.frames[idx])
            elif s == "emd":
                parts.append(self.emds[idx])
        if self.kind in ("speed", "corridor"):
            v = self.meas[idx, 0] if "vision" in self.sources else Y[:, 7]
            parts += [sp[:, None], (v - sp)[:, None]]
        return np.concatenate(parts, axis=1)

    def _judge(self, idx, a, dt, errors):
        """(rewards, terminated, reasons) of flies ``idx`` after their step (actions a in edge units, steps dt ms;
        ``errors`` theirs from :meth:`errors`), and their worst errors updated where the evaluation judges them."""
        c, t, ev = self.cfg.reward, self.cfg.termination, self.cfg.evaluation
        pe, ae, tilt, sp = errors
        Y = self.Y[idx]
        hover = self.kind in ("hover", "perturbation")
        pos = pe if hover else pe * np.array([0.0, 1.0, 1.0])
        pos_n = np.linalg.norm(pos, axis=1)
        att = np.degrees(np.linalg.norm(ae, axis=1)) if self.six_dof else np.degrees(np.abs(ae[:, 1]))
        speed_err = Y[:, 7] - sp
        rates = np.degrees(np.linalg.norm(Y[:, 10:13], axis=1)) * 1e3
        du = (a - self.trim_action) / self.action_half
        def bounded(w, e, scale):  # w (1 - exp(-(e/scale)^2)): quadratic near 0, never more than w
            return w * -np.expm1(-(e / scale) ** 2)

        rate = (c.alive - bounded(c.position_weight, pos_n, c.position_scale_mm)
                - bounded(c.attitude_weight, att, c.attitude_scale_deg)
                - bounded(c.speed_weight, speed_err, c.speed_scale_m_s)
                - bounded(c.climb_weight, Y[:, 9], c.climb_scale_m_s)
                - bounded(c.rate_weight, rates, c.rate_scale_deg_s)
                - c.action_weight * np.sum(du * du, axis=1))
        reward = rate * dt / REWARD_STEP_MS
        term = np.zeros(len(idx), dtype=bool)
        why = [""] * len(idx)
        for j, i in enumerate(idx):
            st = int(self.STATUS[i])
            if st != 0:
                term[j], why[j] = True, f"lost control: {STATUS.get(st, st)}"
            elif np.degrees(tilt[j]) > t.max_attitude_deg:
                term[j], why[j] = True, f"lost control: attitude {np.degrees(tilt[j]):.1f} deg from the trim"
            elif pos_n[j] > t.max_position_error_mm:
                term[j], why[j] = True, f"lost control: {pos_n[j]:.1f} mm from the target"
            elif not hover and abs(speed_err[j]) > t.max_speed_error_m_s:
                term[j], why[j] = True, f"lost control: forward speed {speed_err[j]:+.3f} m/s off the set point"
            elif Y[j, 2] < 0.0:
                term[j], why[j] = True, "lost control: hit the floor"
        # the evaluation's judgement: the worst errors where they are judged
        T = self.T[idx]
        judged = np.ones(len(idx), dtype=bool)
        if self.kind == "perturbation":
            judged = ~((T >= self.PULSE[idx, 0]) & (T < self.PULSE[idx, 1] + ev.settle_ms))
        w = self.worst[idx]
        w[:, 0] = np.where(judged, np.maximum(w[:, 0], pos_n), w[:, 0])
        w[:, 1] = np.where(judged, np.maximum(w[:, 1], att), w[:, 1])
        if not hover:
            since = np.mod(T, self.cfg.task.speed.hold_ms)
            js = since >= ev.settle_ms
            w[:, 2] = np.where(js, np.maximum(w[:, 2], np.abs(speed_err)), w[:, 2])
        self.worst[idx] = w
        return reward, term, why

    def solved(self, i: int, terminated: bool) -> bool:
        """Whether fly i's finished episode meets the evaluation's criterion (see guf.learn.config)."""
        ev = self.cfg.evaluation
        if terminated:
            return False
        w = self.worst[i]
        if self.kind in ("hover", "perturbation"):
            return bool(w[0] <= ev.position_mm and w[1] <= ev.attitude_deg)
        return bool(w[2] <= ev.speed_error_m_s)
