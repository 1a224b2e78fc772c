"""The learned beside the designed (docs/learning.md): ARS's linear policies and the paper's nested controller
(guf's design, guf.design.controller) flown on the same disturbances and judged by the same measures.

* **In the flapping model**, through the same batch of flies (guf.learn.batch) and the same episodes (the same
  seeds: the same start perturbations, torque pulses and set points): the learned policy acts once per
  wingbeat, as it was trained; the designed controller runs at its own 1 ms step (``task.control = "fixed"``,
  1000 Hz), on ideal sensors (true velocities, true pitch), as the paper's loop. Measured: the task's return
  (its cost), the worst position and attitude errors, the pitch correction time after a torque pulse (onset
  until the pitch, read at each wingbeat's start, stays within 10 % of its peak deviation, as
  guf.loop.metrics.response), the speed error after each set point.
* **On the linearisation** of the stroke-averaged model (guf.design.linear) with the body's position added (two
  integrators): each controller's loop broken at each plant input (mean stroke angle, frequency) with the other
  closed, margins by guf.design.controller.margins; the delay margins less half the controller's sample period
  (sampling and holding), as guf.design.controller.analysis does.

``python -m guf.learn.compare [--out docs]`` learns the policies (guf.learn.ars.learn, seeds of the task configs),
runs both measures and writes ``learning.json`` and ``learning_compare.png`` (and the hover run's curve as
``learning_curve.png``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: the stroke-averaged model's state order here: positions, velocities, pitch, pitch rate (mm, mm/ms, rad, rad/ms)
AUG_STATES = ("x", "z", "x_dot", "z_dot", "theta", "theta_dot")


# ---------------------------------------------------------------------------------------------- policies
class Designed:
    """The designed nested controller (guf's design, discretised at 1 ms) as a batch policy on ideal sensors:
    ``__call__(batch, obs)`` -> actions (n, 2) in edge units (frequency Hz, mean stroke deg)."""

    def __init__(self, n: int, Ts_ms: float = 1.0):
        from guf.experiments.run import design_of
        from guf.loop.controller import LinearController

        self.design = design_of("guf")
        self.ctrl = LinearController.from_design(self.design, Ts_ms)
        self.states = [self.ctrl.initial_state() for _ in range(n)]
        self.Ts = Ts_ms

    def __call__(self, batch, obs):
        from guf.conventions import pitch_from_quat

        out = np.zeros((batch.n, 2))
        for i in range(batch.n):
            if batch.done[i]:
                out[i] = batch.trim_action
                continue
            y = batch.Y[i]
            x_des = batch.set_point(i, batch.T[i]) if batch.kind in ("speed", "corridor") else 0.0
            self.states[i], u = self.ctrl.update(self.ctrl.params, self.states[i],
                                                 (x_des, y[7], y[9], pitch_from_quat(y[3:7])))
            out[i] = (u[1] * 1e3, math.degrees(u[0]))
        return out


def learned(policy):
    """A guf.learn.ars.LinearPolicy as a batch policy."""
    return lambda batch, obs: policy(obs)


# ---------------------------------------------------------------------------------------------- flying
def fly(cfg, controller, seeds, threads: int | None = None) -> dict:
    """Fly one episode per seed with ``controller(batch, obs)``; the records at every step (NaN after an
    episode ends): t (ms), phase, pitch (rad), x_dot, z_dot (m/s), position (mm), the actions; and per episode
    the return, terminated, solved, worst errors, the pulse (start ms, amplitude), the set points."""
    from guf.conventions import pitch_from_quats
    from guf.learn.ars import episodes
    from guf.learn.batch import FlyBatch

    b = FlyBatch(cfg, len(seeds), threads=threads)
    rows = []
    acts = []

    def act(batch, obs):
        acts.append(controller(batch, obs))
        return acts[-1]

    def record(batch, obs, live):
        Y = batch.Y.copy()
        Y[~live] = np.nan
        a = acts[-1] if acts else np.tile(batch.trim_action, (batch.n, 1))
        rows.append((np.where(live, batch.T, np.nan), np.where(live, batch.PH, np.nan), Y,
                     np.where(live[:, None], a, np.nan)))

    ep = episodes(b, act, seeds, record)
    t = np.stack([r[0] for r in rows], axis=1)
    ph = np.stack([r[1] for r in rows], axis=1)
    Y = np.stack([r[2] for r in rows], axis=1)
    act = np.stack([r[3] for r in rows], axis=1)
    pitch = np.full(t.shape, np.nan)
    ok = np.isfinite(t)
    pitch[ok] = pitch_from_quats(Y[ok][:, 3:7])
    res = {"t": t, "phase": ph, "pitch": pitch, "x_dot": Y[..., 7], "z_dot": Y[..., 9], "position": Y[..., 0:3],
           "action": act, "returns": ep["returns"], "terminated": ep["terminated"], "solved": ep["solved"],
           "worst": ep["worst"],
           "pulse": np.stack([b.PULSE[:, 0], b.PULSE[:, 3]], axis=1),
           "setpoints": [b.setpoints[i].copy() for i in range(b.n)], "hold_ms": cfg.task.speed.hold_ms,
           "trim_action": b.trim_action.copy(), "action_half": b.action_half.copy()}
    b.close()
    return res


def at_beats(t, phase, v):
    """v (and t) at each wingbeat's start (phase crossing a whole number), linear between the samples."""
    ok = np.isfinite(t) & np.isfinite(phase) & np.isfinite(v)
    t, phase, v = t[ok], phase[ok], v[ok]
    if t.size < 2:
        return t, v
    k = np.arange(math.ceil(phase[0] - 1e-9), math.floor(phase[-1] + 1e-9) + 1)
    return np.interp(k, phase, t), np.interp(k, phase, v)


def correction_times(res) -> np.ndarray:
    """The pitch correction time (ms) of each episode's torque pulse: onset until the pitch at wingbeat starts
    stays within 10 % of its peak deviation from the mean of the 20 ms before the onset (NaN if it never does
    or the episode lost control)."""
    out = np.full(res["t"].shape[0], np.nan)
    for i in range(out.size):
        t0 = res["pulse"][i, 0]
        if res["terminated"][i]:
            continue
        tb, th = at_beats(res["t"][i], res["phase"][i], res["pitch"][i])
        before = (tb >= t0 - 20.0) & (tb < t0)
        base = th[before].mean() if before.any() else th[tb < t0][-1]
        dev = np.degrees(th - base)
        after = tb >= t0
        peak = np.max(np.abs(dev[after]))
        beyond = np.where(after & (np.abs(dev) > 0.1 * peak))[0]
        if beyond.size and beyond[-1] + 1 < tb.size:
            out[i] = tb[beyond[-1] + 1] - t0
    return out


def speed_figures(res, settle_ms: float = 150.0) -> dict:
    """The forward-speed error after each set point (from ``settle_ms`` on): rms and worst (m/s), and the 90 %
    rise time (ms) of each step between set points more than 0.05 m/s apart."""
    errs, rises = [], []
    hold = res["hold_ms"]
    for i in range(res["t"].shape[0]):
        t, v = res["t"][i], res["x_dot"][i]
        ok = np.isfinite(t)
        t, v = t[ok], v[ok]
        sp = res["setpoints"][i]
        k = np.minimum((t // hold).astype(int), sp.size - 1)
        s = sp[k]
        judged = np.mod(t, hold) >= settle_ms
        errs.append(v[judged] - s[judged])
        for j in range(1, sp.size):
            if abs(sp[j] - sp[j - 1]) < 0.05 or j * hold >= t[-1]:
                continue
            seg = (t >= j * hold) & (t < (j + 1) * hold)
            frac = (v[seg] - sp[j - 1]) / (sp[j] - sp[j - 1])
            hit = np.where(frac >= 0.9)[0]
            rises.append(t[seg][hit[0]] - j * hold if hit.size else np.nan)
    e = np.concatenate(errs) if errs else np.zeros(0)
    r = np.asarray(rises, float)
    return {"rms_speed_error_m_s": float(np.sqrt(np.mean(e ** 2))) if e.size else None,
            "worst_speed_error_m_s": float(np.max(np.abs(e))) if e.size else None,
            "rise_time_90_ms_median": float(np.nanmedian(r)) if np.isfinite(r).any() else None,
            "steps_never_reaching_90_percent": int(np.sum(~np.isfinite(r))), "steps": int(r.size)}


def summary(res) -> dict:
    """The measures of one controller on one task's episodes."""
    du = (res["action"] - res["trim_action"]) / res["action_half"]
    return {"episodes": int(res["returns"].size), "mean_return": float(res["returns"].mean()),
            "lost_control": int(res["terminated"].sum()), "solved_fraction": float(res["solved"].mean()),
            "worst_position_mm": float(res["worst"][:, 0].max()), "worst_attitude_deg": float(res["worst"][:, 1].max()),
            "mean_action_effort": float(np.nanmean(np.sum(du * du, axis=-1)))}


# ---------------------------------------------------------------------------------------------- margins
def augmented_plant(lin):
    """(A, B) of the linearisation with the positions x, z added (states AUG_STATES; inputs phi (rad), f (1/ms))."""
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0, 2] = A[1, 3] = 1.0
    A[2:, 2:] = lin.A
    B[2:] = lin.B
    return A, B


def learned_gain(policy) -> np.ndarray:
    """K (2, 6): the learned policy's du (phi rad, f 1/ms) per deviation of the states AUG_STATES, from its
    observation entries (guf.learn.batch's state source and, in speed tasks, the speed error)."""
    unit = {"x_error": ("x", 1.0), "z_error": ("z", 1.0), "pitch_error": ("theta", 180.0 / math.pi),
            "vx": ("x_dot", 1.0), "vz": ("z_dot", 1.0), "q_rate": ("theta_dot", 180.0 / math.pi * 1e3),
            "speed_error": ("x_dot", 1.0)}
    S = np.zeros((len(policy.obs_names), 6))
    for j, name in enumerate(policy.obs_names):
        if name in unit:
            st, k = unit[name]
            S[j, AUG_STATES.index(st)] = k
    G = policy.half[:, None] * policy.W / policy.std[None, :]  # edge units per observation unit
    to_internal = np.array([[0.0, math.pi / 180.0], [1e-3, 0.0]])  # rows (phi rad, f 1/ms) from (f Hz, phi deg)
    return to_internal @ G @ S


def designed_gain_system(design):
    """The designed controller as (Ac, Bc, Cc, Dc) from the states AUG_STATES to du (phi, f)."""
    ctrl = design.controller_ss()
    M = np.zeros((3, 6))
    M[0, 2] = -1.0  # e_x = x_des - x_dot
    M[1, 4] = -1.0  # e_theta0 = theta* - theta
    M[2, 3] = 1.0  # z_dot
    Ac, Bc, Cc, Dc = (np.asarray(m, float) for m in (ctrl.A, ctrl.B, ctrl.C, ctrl.D))
    return Ac, Bc @ M, Cc, Dc @ M


def input_loop(A, B, ctrl, j: int):
    """The loop broken at plant input j (0: phi, 1: f) with the other closed, as a SISO python-control system
    with the sign of negative feedback (1 + L the return difference)."""
    import control as ct

    Ac, Bc, Cc, Dc = ctrl
    nc = Ac.shape[0]
    Eo = np.eye(2)
    Eo[j, j] = 0.0
    ej = np.zeros((2, 1))
    ej[j] = 1.0
    top = np.hstack([A + B @ Eo @ Dc, B @ Eo @ Cc]) if nc else A + B @ Eo @ Dc
    Aol = np.vstack([top, np.hstack([Bc, Ac])]) if nc else top
    Bol = np.vstack([B @ ej, np.zeros((nc, 1))]) if nc else B @ ej
    Col = np.hstack([Dc[j:j + 1], Cc[j:j + 1]]) if nc else Dc[j:j + 1]
    return ct.ss(Aol, Bol, -Col, [[0.0]])


def loop_margins(lin, ctrl, sample_ms: float) -> dict:
    """Margins of both input loops (guf.design.controller.margins), delay margins less sample_ms / 2."""
    import warnings

    from guf.design.controller import margins

    A, B = augmented_plant(lin)
    Ac, Bc, Cc, Dc = ctrl
    if not np.any(Dc[:, :2]) and not np.any(Bc[:, :2]):
        # a controller blind to the position: its two integrators are neither fed back nor part of any loop
        A, B = A[2:, 2:], B[2:]
        ctrl = (Ac, Bc[:, 2:], Cc, Dc[:, 2:])
    out = {}
    for j, name in enumerate(("mean_stroke", "frequency")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = margins(input_loop(A, B, ctrl, j))
        dm = m.get("delay_margin_ms")
        out[name] = {"closed_loop_stable": bool(m["closed_loop_stable"]),
                     "phase_margins_deg": [float(p) for p in m["phase_margins_deg"]],
                     "gain_may_fall_by": m.get("gain_may_fall_by"), "gain_may_rise_by": m.get("gain_may_rise_by"),
                     "disk_margin_alpha": m.get("disk_margin_alpha"),
                     "delay_margin_ms": dm,
                     "delay_margin_after_sampling_ms": None if dm is None else dm - sample_ms / 2}
    Ac, Bc, Cc, Dc = ctrl
    nc = Ac.shape[0]
    Acl = np.vstack([np.hstack([A + B @ Dc, B @ Cc]), np.hstack([Bc, Ac])]) if nc else A + B @ Dc
    ev = np.linalg.eigvals(Acl)
    out["closed_loop_stable"] = bool(np.all(ev.real < 0))
    out["slowest_pole_1_per_ms"] = float(np.max(ev.real))
    out["states"] = list(AUG_STATES[6 - A.shape[0]:]) + [f"controller_{k}" for k in range(nc)]
    return out


# ---------------------------------------------------------------------------------------------- the study
def run(out: Path, work: Path | None = None, progress: bool = False, episodes: int = 20) -> dict:
    """Learn the hover and speed-tracking policies, fly them and the designed controller on the same
    episodes, compute the margins; write ``out``/learning.json and the figures. Returns the data."""
    import tempfile

    from guf.design.averaged import LongitudinalModel
    from guf.design.linear import linearisation_at
    from guf.io import atomic_write_json
    from guf.learn.ars import learn, load_policy
    from guf.learn.config import task_config, with_overrides

    out = Path(out)
    work = Path(work) if work is not None else Path(tempfile.mkdtemp(prefix="guf_learn_"))
    runs, data = {}, {"learning": {}, "tasks": {}, "margins": {}}
    for name, task in (("hover", "guf/HoverPlanar-v0"), ("speed", "guf/SpeedTrackingPlanar-v0")):
        d = work / name
        s = learn(task, d, progress=progress, resume=(d / "checkpoint.npz").exists())
        data["learning"][name] = s
        runs[name] = load_policy(d)
    seeds = [2_000_000 + i for i in range(episodes)]
    flown = {}
    cases = (("hover", "guf/HoverPlanar-v0"), ("perturbation", "guf/PerturbationPlanar-v0"),
             ("speed", "guf/SpeedTrackingPlanar-v0"))
    for case, task in cases:
        cfg = task_config(task)
        pol = runs["speed" if case == "speed" else "hover"]
        lr = fly(cfg, learned(pol), seeds)
        dcfg = with_overrides(cfg, {"task.control": "fixed", "task.control_rate_hz": 1000.0})
        dr = fly(dcfg, Designed(len(seeds)), seeds)
        flown[case] = {"learned": lr, "designed": dr}
        entry = {"learned": summary(lr), "designed": summary(dr)}
        if case == "perturbation":
            for k, r in (("learned", lr), ("designed", dr)):
                ct_ = correction_times(r)
                entry[k].update(correction_time_ms_median=float(np.nanmedian(ct_)) if np.isfinite(ct_).any()
                                else None, correction_time_ms_worst=float(np.nanmax(ct_)) if np.isfinite(ct_).any()
                                else None, pulses_never_corrected=int(np.sum(~np.isfinite(ct_))))
        if case == "speed":
            for k, r in (("learned", lr), ("designed", dr)):
                entry[k].update(speed_figures(r))
        data["tasks"][case] = entry
    lm = LongitudinalModel()
    from guf.experiments.run import design_of

    des = design_of("guf")
    f_trim = runs["hover"].trim[0] * 1e-3
    for speed in (0.0, 0.1, 0.3):
        lin = linearisation_at(lm, speed)
        pol = runs["hover"] if speed == 0.0 else runs["speed"]
        K = learned_gain(pol)
        empty = np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((2, 0)), K
        data["margins"][f"{speed:g}_m_s"] = {
            "learned": {"policy": "hover" if speed == 0.0 else "speed", "sample_ms": 1.0 / f_trim,
                        **loop_margins(lin, empty, 1.0 / f_trim)},
            "designed": {"sample_ms": 1.0, **loop_margins(lin, designed_gain_system(des), 1.0)}}
    data["episodes_seeds"] = [seeds[0], seeds[-1]]
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "learning.json", _jsonable(data))
    draw(flown, out / "learning_compare.png")
    import shutil

    shutil.copyfile(work / "hover" / "curve.png", out / "learning_curve.png")
    return data


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def draw(flown, path: Path) -> None:
    """Pitch after a torque pulse, and forward speed over set points: learned and designed, one episode each."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from guf.io import atomic_savefig
    from guf.plots import style

    with style():
        fig = Figure(figsize=(7.0, 4.6))
        FigureCanvasAgg(fig)
        axs = fig.subplots(2, 2)
        colors = {"learned": "C3", "designed": "C0"}
        for k in ("learned", "designed"):
            r = flown["hover"][k]
            for i in range(r["t"].shape[0]):
                axs[0, 0].plot(r["t"][i], np.linalg.norm(r["position"][i] - r["position"][i, :1], axis=1),
                               color=colors[k], lw=0.5, alpha=0.5, label=k if i == 0 else None)
            r = flown["perturbation"][k]
            i = 0
            tb, th = at_beats(r["t"][i], r["phase"][i], r["pitch"][i])
            axs[0, 1].plot(tb - r["pulse"][i, 0], np.degrees(th), color=colors[k], lw=1.0, label=k)
            r = flown["speed"][k]
            axs[1, 0].plot(r["t"][0], r["x_dot"][0], color=colors[k], lw=0.8, label=k)
            axs[1, 1].plot(r["t"][0], r["position"][0, :, 2] - r["position"][0, 0, 2], color=colors[k], lw=0.8,
                           label=k)
        r = flown["speed"]["learned"]
        sp, hold = r["setpoints"][0], r["hold_ms"]
        tt = np.arange(sp.size + 1) * hold
        axs[1, 0].step(tt, np.append(sp, sp[-1]), where="post", color="k", lw=0.6, ls="--", label="set point")
        axs[1, 0].set_xlim(0, np.nanmax(r["t"][0]))
        axs[0, 0].set(xlabel="time (ms)", ylabel="distance from start (mm)", title="hover, 20 random starts")
        axs[0, 1].set(xlabel="time from pulse onset (ms)", ylabel="pitch (deg)", title="pitch torque pulse",
                      xlim=(-50, 250))
        axs[1, 0].set(xlabel="time (ms)", ylabel="forward speed (m/s)", title="speed set points")
        axs[1, 1].set(xlabel="time (ms)", ylabel="height change (mm)", title="height while tracking speed")
        for a in axs.flat:
            a.legend(fontsize=6.5, frameon=False)
        fig.tight_layout()
        atomic_savefig(path, fig, dpi=150)


def main(argv=None):
    """``python -m guf.learn.compare [--out docs] [--work DIR]``: :func:`run`, its data printed as JSON."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    ap.add_argument("--work", default=None, help="folder for the learning runs (default: a new temporary one)")
    a = ap.parse_args(argv)
    import json

    print(json.dumps(_jsonable(run(Path(a.out), a.work)), indent=1)[:4000])


if __name__ == "__main__":
    main()
