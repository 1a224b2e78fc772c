"""A learner that needs nothing heavy: augmented random search (ARS V2-t, Mania, Guy & Recht 2018, "Simple
random search provides a competitive approach to reinforcement learning") of a linear policy, in numpy.

The policy (:class:`LinearPolicy`) maps the normalised observation z = (o - mean) / std to the action
a = trim + half * (W z + b) (edge units; the environment clips it to the limits), where ``trim`` is the hover
trim's actuation and ``half`` each mode's half range: W = 0, b = 0 is the trim. Each iteration draws
``directions`` perturbations d of theta = [W | b], flies theta + noise * d and theta - noise * d on the same
episodes (``episodes_per_direction`` of them, common seeds), keeps the ``top`` directions by their better
return and steps theta += step_size / (top * sigma_R) * sum (R+ - R-) d (sigma_R: the kept returns' standard
deviation). The observation statistics are updated from every state the iteration's flies visit and frozen
during an iteration. All flies of an iteration fly together in one batch (guf.learn.batch.FlyBatch, the
learner's threads).

:func:`learn` runs it for a task config with a progress bar, evaluates the policy every ``eval_every``
iterations on fixed episodes, checkpoints every ``checkpoint_every`` (a resumed run continues bit for bit as
if never stopped) and writes ``policy.json``, ``curve.nc`` (netCDF, units and the config inside),
``curve.png``, ``summary.json`` and ``config.toml``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from guf.errors import GufError

CHECKPOINT = "checkpoint.npz"
POLICY = "policy.json"


class LearnError(GufError):
    """A learning run that cannot start or resume (the message says why)."""


# ---------------------------------------------------------------------------------------------- the policy
@dataclass
class LinearPolicy:
    """a = trim + half * (W (o - mean) / std + b): W (k, d), b (k,), the observation statistics mean, std (d,),
    the trim action and the modes' half ranges (k,), edge units; ``obs_names``/``action_names`` say what each
    entry is."""

    W: np.ndarray
    b: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    trim: np.ndarray
    half: np.ndarray
    obs_names: tuple = ()
    action_names: tuple = ()

    @classmethod
    def zero(cls, batch) -> "LinearPolicy":
        """The trim policy of a batch's task: W = 0, b = 0, statistics (0, 1)."""
        d, k = batch.obs_size, len(batch.action_names)
        return cls(np.zeros((k, d)), np.zeros(k), np.zeros(d), np.ones(d), batch.trim_action.copy(),
                   batch.action_half.copy(), batch.obs_names, batch.action_names)

    @property
    def theta(self) -> np.ndarray:
        """[W | b] (k, d + 1)."""
        return np.hstack([self.W, self.b[:, None]])

    def with_theta(self, theta) -> "LinearPolicy":
        """A copy with [W | b] = theta."""
        return LinearPolicy(theta[:, :-1].copy(), theta[:, -1].copy(), self.mean, self.std, self.trim, self.half,
                            self.obs_names, self.action_names)

    def __call__(self, obs) -> np.ndarray:
        """Actions (n, k) for observations (n, d) (or (d,) -> (k,))."""
        o = np.asarray(obs, float)
        z = (o - self.mean) / self.std
        return self.trim + self.half * (z @ self.W.T + self.b)

    def to_dict(self) -> dict:
        """JSON-ready: the arrays as lists, the names, the formula."""
        return {"formula": "action = trim + half * (W @ ((obs - mean) / std) + b)", "W": self.W.tolist(),
                "b": self.b.tolist(), "mean": self.mean.tolist(), "std": self.std.tolist(),
                "trim": self.trim.tolist(), "half": self.half.tolist(), "obs_names": list(self.obs_names),
                "action_names": list(self.action_names)}

    @classmethod
    def from_dict(cls, d: dict) -> "LinearPolicy":
        """The policy of :meth:`to_dict`'s data."""
        a = {k: np.asarray(d[k], float) for k in ("W", "b", "mean", "std", "trim", "half")}
        return cls(a["W"].reshape(len(a["b"]), -1), a["b"], a["mean"], a["std"], a["trim"], a["half"],
                   tuple(d.get("obs_names", ())), tuple(d.get("action_names", ())))


def load_policy(path) -> LinearPolicy:
    """A policy written by :func:`learn` (``policy.json``)."""
    p = Path(path)
    if p.is_dir():
        p = p / POLICY
    if not p.is_file():
        raise LearnError(f"no policy file {str(p)!r}")
    try:
        return LinearPolicy.from_dict(json.loads(p.read_text("utf-8")))
    except (ValueError, KeyError, TypeError) as e:
        raise LearnError(f"{p}: not a guf policy ({e})") from None


class RunningStats:
    """Welford's running mean and variance of observations (d,), merged batch by batch."""

    def __init__(self, d: int, count=0.0, mean=None, m2=None):
        self.count = float(count)
        self.mean = np.zeros(d) if mean is None else np.asarray(mean, float).copy()
        self.m2 = np.zeros(d) if m2 is None else np.asarray(m2, float).copy()

    def add(self, x: np.ndarray) -> None:
        """Merge the rows of x (m, d)."""
        if x.shape[0] == 0:
            return
        n_b = float(x.shape[0])
        mean_b = x.mean(axis=0)
        m2_b = ((x - mean_b) ** 2).sum(axis=0)
        n = self.count + n_b
        delta = mean_b - self.mean
        self.mean = self.mean + delta * (n_b / n)
        self.m2 = self.m2 + m2_b + delta ** 2 * (self.count * n_b / n)
        self.count = n

    def std(self) -> np.ndarray:
        """The standard deviation (1 where there is no spread yet)."""
        if self.count < 2:
            return np.ones_like(self.mean)
        s = np.sqrt(self.m2 / (self.count - 1.0))
        return np.where(s > 1e-8, s, 1.0)


# ---------------------------------------------------------------------------------------------- rollouts
def episodes(batch, controller, seeds, record=None) -> dict:
    """Fly one episode per fly of ``batch`` from seed seeds[i] (gymnasium's seeding, as guf.learn.env) with
    ``controller(batch, obs) -> actions`` (n, k) until every episode has ended; ``record(batch, obs, live)`` is
    called at the start and after every step (``live``: the flies that flew it). Returns returns (n,), steps (n,),
    terminated (n,), solved (n,), worst (n, 3), simulated ms (n,)."""
    from gymnasium.utils import seeding

    n = batch.n
    obs = np.zeros((n, batch.obs_size))
    for i in range(n):
        obs[i] = batch.reset(i, seeding.np_random(int(seeds[i]))[0])
    ret = np.zeros(n)
    term = np.zeros(n, dtype=bool)
    if record is not None:
        record(batch, obs, np.ones(n, dtype=bool))
    while not batch.done.all():
        live = ~batch.done
        o, r, te, tr, _ = batch.step(controller(batch, obs))
        obs = np.where(live[:, None], o, obs)
        ret += r
        term |= te
        if record is not None:
            record(batch, o, live)
    solved = np.array([batch.solved(i, bool(term[i])) for i in range(n)])
    return {"returns": ret, "steps": batch.steps.copy(), "terminated": term, "solved": solved,
            "worst": batch.worst.copy(), "sim_ms": batch.T.copy()}


def rollout(batch, thetas: np.ndarray, policy: LinearPolicy, seeds, stats: RunningStats | None = None) -> dict:
    """:func:`episodes` with fly i flown by the linear policy [W | b] = thetas[i] (k, d + 1) (``policy``'s
    statistics, trim and ranges); ``stats`` receives every observation seen."""
    W, b = thetas[:, :, :-1], thetas[:, :, -1]

    def act(batch, obs):
        z = (obs - policy.mean) / policy.std
        return policy.trim + policy.half * (np.einsum("nkd,nd->nk", W, z) + b)

    seen = []
    r = episodes(batch, act, seeds, lambda batch, obs, live: seen.append(obs[live]))
    if stats is not None:
        stats.add(np.concatenate(seen))
    return r


def evaluate(policy: LinearPolicy, cfg, episodes: int | None = None, seed: int | None = None,
             threads: int | None = None, batch=None) -> dict:
    """Fly ``policy`` on the evaluation's fixed episodes (seeds seed, seed + 1, ...; default the config's
    evaluation section). Returns the rollout's arrays and mean_return, solved_fraction, the worst errors."""
    from guf.learn.batch import FlyBatch

    ev = cfg.evaluation
    m = int(episodes if episodes is not None else ev.episodes)
    s0 = int(seed if seed is not None else ev.seed)
    b = batch if batch is not None and batch.n == m else FlyBatch(cfg, m, threads=threads)
    th = np.broadcast_to(policy.theta, (m, *policy.theta.shape)).copy()
    r = rollout(b, th, policy, [s0 + i for i in range(m)])
    r.update(mean_return=float(r["returns"].mean()), solved_fraction=float(r["solved"].mean()),
             worst_position_mm=float(r["worst"][:, 0].max()), worst_attitude_deg=float(r["worst"][:, 1].max()),
             worst_speed_error_m_s=float(r["worst"][:, 2].max()), lost_control=int(r["terminated"].sum()))
    return r


# ---------------------------------------------------------------------------------------------- the learner
class ARS:
    """The learner's state: the policy's theta, the observation statistics, the random stream, the curve."""

    def __init__(self, cfg, threads: int | None = None):
        from guf.learn.batch import FlyBatch

        self.cfg = cfg
        L = cfg.learner
        self.n_flies = 2 * L.directions * L.episodes_per_direction
        self.batch = FlyBatch(cfg, self.n_flies, threads=threads)
        self.eval_batch = None
        self.policy = LinearPolicy.zero(self.batch)
        self.theta = self.policy.theta
        self.stats = RunningStats(self.batch.obs_size)
        self.rng = np.random.default_rng(cfg.seed)
        self.iteration = 0
        self.curve: dict = {k: [] for k in CURVE}
        self.evals: dict = {k: [] for k in EVAL}
        self.wall_s = 0.0
        self.sim_s = 0.0
        self.episodes = 0
        self.solved_at = None

    def current(self) -> LinearPolicy:
        """The policy now, with the statistics it flies with."""
        p = self.policy.with_theta(self.theta)
        p.mean, p.std = self.stats.mean.copy(), self.stats.std()
        return p

    def iterate(self) -> dict:
        """One ARS iteration; its row of the curve."""
        L = self.cfg.learner
        N, E = L.directions, L.episodes_per_direction
        pol = self.current()
        delta = self.rng.standard_normal((N, *self.theta.shape))
        seeds = self.rng.integers(0, 2 ** 62, size=(N, E))
        th = np.empty((N, 2, E, *self.theta.shape))
        th[:, 0] = (self.theta + L.noise * delta)[:, None]
        th[:, 1] = (self.theta - L.noise * delta)[:, None]
        fly_seeds = np.broadcast_to(seeds[:, None, :], (N, 2, E)).reshape(-1)
        r = rollout(self.batch, th.reshape(-1, *self.theta.shape), pol, fly_seeds, self.stats)
        R = r["returns"].reshape(N, 2, E).mean(axis=2)
        order = np.argsort(-np.max(R, axis=1), kind="stable")[:L.top]
        kept = R[order]
        sigma = float(np.std(kept))
        sigma = sigma if sigma > 1e-12 else 1.0
        self.theta = self.theta + L.step_size / (L.top * sigma) * np.einsum("j,jkd->kd", kept[:, 0] - kept[:, 1],
                                                                             delta[order])
        self.iteration += 1
        self.episodes += self.n_flies
        self.sim_s += float(r["sim_ms"].sum()) * 1e-3
        row = {"iteration": self.iteration, "episodes": self.episodes, "sim_s": self.sim_s,
               "train_return_mean": float(R.mean()), "train_return_max": float(R.max()),
               "train_lost_control": float(r["terminated"].mean())}
        return row

    def evaluate(self) -> dict:
        """The current policy on the evaluation's fixed episodes (:func:`evaluate`, in a batch kept for it)."""
        from guf.learn.batch import FlyBatch

        ev = self.cfg.evaluation
        if self.eval_batch is None:
            self.eval_batch = FlyBatch(self.cfg, ev.episodes, threads=self.batch.threads)
        return evaluate(self.current(), self.cfg, batch=self.eval_batch)

    # ---- checkpoints
    def save(self, path: Path) -> None:
        """Write the checkpoint (theta, statistics, random stream, curve, counters; atomically) to ``path``."""
        from guf.io import atomic

        arrays = {"theta": self.theta, "stats_count": np.array(self.stats.count), "stats_mean": self.stats.mean,
                  "stats_m2": self.stats.m2, "iteration": np.array(self.iteration),
                  "wall_s": np.array(self.wall_s), "sim_s": np.array(self.sim_s),
                  "episodes": np.array(self.episodes),
                  "solved_at": np.array(-1 if self.solved_at is None else self.solved_at),
                  "rng": np.array(json.dumps(self.rng.bit_generator.state)),
                  "config": np.array(resume_key(self.cfg))}
        for k, v in self.curve.items():
            arrays[f"curve_{k}"] = np.asarray(v, float)
        for k, v in self.evals.items():
            arrays[f"eval_{k}"] = np.asarray(v, float)

        def w(tmp):
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

        atomic(path, w)

    def load(self, path: Path) -> None:
        """Continue from the checkpoint at ``path`` (LearnError if it is of another config or unreadable)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["config"]) != resume_key(self.cfg):
                    raise LearnError(f"{path} is a checkpoint of another config: resume it with the config it "
                                     "was made with (config.toml beside it), or start afresh in another --out")
                self.theta = z["theta"].copy()
                self.stats = RunningStats(self.theta.shape[1] - 1, float(z["stats_count"]), z["stats_mean"],
                                          z["stats_m2"])
                self.iteration, self.episodes = int(z["iteration"]), int(z["episodes"])
                self.wall_s, self.sim_s = float(z["wall_s"]), float(z["sim_s"])
                s = int(z["solved_at"])
                self.solved_at = None if s < 0 else s
                self.rng.bit_generator.state = json.loads(str(z["rng"]))
                self.curve = {k: z[f"curve_{k}"].tolist() for k in CURVE}
                self.evals = {k: z[f"eval_{k}"].tolist() for k in EVAL}
        except LearnError:
            raise
        except (OSError, ValueError, KeyError) as e:
            raise LearnError(f"{path}: not a readable guf checkpoint ({e}); start afresh in another --out") from None


#: the learning curve's per-iteration columns: name -> (long name, units)
CURVE = {
    "iteration": ("ARS iteration", "1"),
    "episodes": ("episodes flown so far", "1"),
    "sim_s": ("simulated flight so far", "s"),
    "wall_s": ("wall time so far", "s"),
    "train_return_mean": ("mean return of the iteration's perturbed policies", "1"),
    "train_return_max": ("best return of the iteration's perturbed policies", "1"),
    "train_lost_control": ("fraction of the iteration's episodes that lost control", "1"),
}
#: the evaluations' columns
EVAL = {
    "iteration": ("iteration of the evaluation", "1"),
    "wall_s": ("wall time at the evaluation", "s"),
    "mean_return": ("mean return on the evaluation episodes", "1"),
    "solved_fraction": ("fraction of evaluation episodes solved", "1"),
    "worst_position_mm": ("worst judged position error", "mm"),
    "worst_attitude_deg": ("worst judged attitude error", "deg"),
    "worst_speed_error_m_s": ("worst judged forward-speed error", "m/s"),
    "lost_control": ("evaluation episodes that lost control", "1"),
}


def config_text(cfg) -> str:
    """The config as TOML (what config.toml holds and a checkpoint is keyed by)."""
    from guf.experiments.config import dumps_toml

    return dumps_toml(cfg.model_dump(mode="json"))


def resume_key(cfg) -> str:
    """What a checkpoint must share with the config that resumes it: the config without the run's length and
    resources (learner.iterations, max_wall_s, threads), which a resumed run may change."""
    from guf.learn.config import with_overrides

    return config_text(with_overrides(cfg, {"learner.iterations": 1, "learner.max_wall_s": 1.0,
                                            "learner.threads": 0}))


def learn(cfg, out, resume: bool = False, progress: bool = True, threads: int | None = None,
          iterations: int | None = None) -> dict:
    """Run ``guf learn``: ARS on the task ``cfg`` (a TaskConfig, a task id or a TOML path) into the folder ``out``.

    ``resume``: continue the checkpoint in ``out`` (made with the same config); without it, a folder holding a
    checkpoint is refused. ``iterations`` overrides ``learner.iterations``. Returns the summary (also written
    to summary.json): status ("solved", or "not solved" with why it stopped), iterations, wall time, time to
    solve, the last evaluation."""
    from guf.io import atomic_write_json, atomic_write_text, check_output_folder
    from guf.learn.config import config_of
    from guf.progress import bar

    cfg = config_of(cfg)
    if iterations is not None:
        from guf.learn.config import with_overrides

        cfg = with_overrides(cfg, {"learner.iterations": int(iterations)})
    out = check_output_folder(out)
    ck = Path(out) / CHECKPOINT
    if ck.exists() and not resume:
        raise LearnError(f"{out} already holds a learning run ({CHECKPOINT}): pass --resume to continue it, or "
                         "choose another --out")
    if resume and not ck.exists():
        raise LearnError(f"--resume: {out} holds no checkpoint ({CHECKPOINT}) to continue")
    ars = ARS(cfg, threads=threads)
    if resume:
        ars.load(ck)
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(out) / "config.toml", config_text(cfg))
    L = cfg.learner
    status = None
    if ars.solved_at is not None and L.stop_when_solved:
        status = "solved"
    t_start = time.perf_counter() - ars.wall_s
    last_eval = None
    with bar(L.iterations, desc=f"learn {cfg.name}", unit="it", enabled=progress, initial=ars.iteration) as pb:
        while status is None and ars.iteration < L.iterations:
            row = ars.iterate()
            ars.wall_s = time.perf_counter() - t_start
            row["wall_s"] = ars.wall_s
            for k in CURVE:
                ars.curve[k].append(float(row[k]))
            if ars.iteration % L.eval_every == 0:  # on schedule only, so that a resumed run evaluates as one run
                e = ars.evaluate()
                ars.wall_s = time.perf_counter() - t_start
                last_eval = (ars.iteration, e)
                vals = {"iteration": ars.iteration, "wall_s": ars.wall_s, **{k: e[k] for k in EVAL if k in e}}
                for k in EVAL:
                    ars.evals[k].append(float(vals[k]))
                if e["solved_fraction"] >= 1.0 and ars.solved_at is None:
                    ars.solved_at = ars.iteration
                    if L.stop_when_solved:
                        status = "solved"
                pb.set_postfix(ret=f"{e['mean_return']:.1f}", solved=f"{e['solved_fraction']:.2f}")
            if ars.wall_s > L.max_wall_s and status is None:
                status = f"not solved: stopped at the wall-time limit ({L.max_wall_s:g} s)"
            if ars.iteration % L.checkpoint_every == 0 or status is not None or ars.iteration >= L.iterations:
                ars.save(ck)
            pb.update(1)
    if status is None:
        status = "solved" if ars.solved_at is not None else f"not solved in {L.iterations} iterations"
    if last_eval is None or last_eval[0] != ars.iteration:
        # the policy the run ends with, evaluated for the summary only (off the schedule: not in the curve, and
        # not judged, so that a run stopped here and resumed goes on as one that never stopped)
        last_eval = (ars.iteration, ars.evaluate())
    last_eval = last_eval[1]
    if status.startswith("not solved") and last_eval["solved_fraction"] >= 1.0:
        status += " (the final policy, evaluated off the evaluation schedule, solves it)"
    pol = ars.current()
    atomic_write_json(Path(out) / POLICY, pol.to_dict())
    write_curve(ars, Path(out))
    i_solved = ars.solved_at
    t_solved = None
    if i_solved is not None:
        j = ars.evals["iteration"].index(float(i_solved))
        t_solved = ars.evals["wall_s"][j]
    summary = {"task": cfg.name, "status": status, "iterations": ars.iteration, "episodes": ars.episodes,
               "simulated_s": ars.sim_s, "wall_s": ars.wall_s, "solved_at_iteration": i_solved,
               "wall_s_to_solve": t_solved, "threads": ars.batch.threads, "flies_per_iteration": ars.n_flies,
               "final_evaluation": {k: last_eval[k] for k in ("mean_return", "solved_fraction", "worst_position_mm",
                                                               "worst_attitude_deg", "worst_speed_error_m_s",
                                                               "lost_control")},
               "evaluation_episodes": cfg.evaluation.episodes}
    atomic_write_json(Path(out) / "summary.json", summary)
    ars.batch.close()
    if ars.eval_batch is not None:
        ars.eval_batch.close()
    return summary


def write_curve(ars: ARS, out: Path) -> None:
    """curve.nc (the per-iteration and per-evaluation columns, with units and the config) and curve.png."""
    import xarray as xr

    from guf._version import __version__
    from guf.io import atomic_write_netcdf

    it = np.asarray(ars.curve["iteration"], float)
    ev = np.asarray(ars.evals["iteration"], float)
    data = {}
    for k, (long, units) in CURVE.items():
        if k != "iteration":
            data[k] = (("iteration",), np.asarray(ars.curve[k], float), {"long_name": long, "units": units})
    for k, (long, units) in EVAL.items():
        if k != "iteration":
            data[f"eval_{k}"] = (("eval_iteration",), np.asarray(ars.evals[k], float),
                                 {"long_name": long, "units": units})
    ds = xr.Dataset(data, coords={"iteration": ("iteration", it, {"long_name": "ARS iteration", "units": "1"}),
                                  "eval_iteration": ("eval_iteration", ev, {"long_name": "iteration of the "
                                                                            "evaluation", "units": "1"})},
                    attrs={"title": f"guf learn: {ars.cfg.name}", "guf_version": __version__,
                           "method": "augmented random search (ARS V2-t), linear policy",
                           "config_toml": config_text(ars.cfg), "Conventions": "CF-1.8"})
    atomic_write_netcdf(out / "curve.nc", ds)
    draw_curve(ars, out / "curve.png")


def draw_curve(ars: ARS, path: Path) -> None:
    """The learning curve: evaluation return and solved fraction against wall time, training return."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from guf.io import atomic_savefig
    from guf.plots import style

    with style():
        fig = Figure(figsize=(7.0, 3.0))
        FigureCanvasAgg(fig)
        a1, a2 = fig.subplots(1, 2)
        w = np.asarray(ars.curve["wall_s"]) / 60.0
        a1.plot(w, ars.curve["train_return_mean"], color="0.6", lw=0.8, label="training (perturbed policies)")
        we = np.asarray(ars.evals["wall_s"]) / 60.0
        a1.plot(we, ars.evals["mean_return"], "o-", ms=2.5, lw=1.0, label="evaluation")
        a1.set_xlabel("wall time (min)")
        a1.set_ylabel("mean return per episode")
        a1.legend(fontsize=7, frameon=False)
        a2.plot(we, ars.evals["solved_fraction"], "o-", ms=2.5, lw=1.0)
        a2.set_ylim(-0.05, 1.05)
        a2.set_xlabel("wall time (min)")
        a2.set_ylabel("evaluation episodes solved")
        if ars.solved_at is not None:
            j = ars.evals["iteration"].index(float(ars.solved_at))
            for a in (a1, a2):
                a.axvline(we[j], color="k", lw=0.6, ls=":")
        fig.suptitle(f"{ars.cfg.name}: ARS, {ars.n_flies} episodes per iteration, {ars.batch.threads} threads",
                     fontsize=9)
        fig.tight_layout()
        atomic_savefig(path, fig, dpi=150)
