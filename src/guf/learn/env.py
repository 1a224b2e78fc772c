"""Gymnasium environments of the flapping fly: :class:`~guf.learn.env.FlyEnv` (one fly) and
:class:`~guf.learn.env.FlyVectorEnv` (many flies stepped in one compiled call, gymnasium's vector API), for
every task of :mod:`guf.learn.config`.

``import guf`` registers the tasks under the ``guf/`` namespace (``gymnasium.make("guf/HoverPlanar-v0")``,
``gymnasium.make_vec("guf/HoverPlanar-v0", num_envs=64)``; guf.learn.registry). A task's keyword arguments:
``task`` (a registered id, a TOML file, a dict or a TaskConfig), ``overrides`` (dotted paths, e.g.
``{"task.duration_ms": 500}``), and for the single environment ``render_mode="rgb_array"`` (the animation's
frame of the fly, guf.experiments.animate).

Actions are the actuation modes in edge units with their limits as the action space (planar: wingbeat
frequency (Hz) and mean stroke angle (deg); 6 DOF adds the stroke-amplitude asymmetry (1) and the roll mode
(deg)), held for one control step (one wingbeat by default); actions beyond the limits are clipped
(``info["clipped"]``). Observations and rewards: :mod:`guf.learn.batch` and :mod:`guf.learn.config`.
"""

from __future__ import annotations

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from guf.errors import GufError
from guf.learn.batch import FlyBatch
from guf.learn.config import config_of, with_overrides


def _spaces(batch: FlyBatch):
    act = spaces.Box(batch.action_low.copy(), batch.action_high.copy(), dtype=np.float64)
    obs = spaces.Box(-np.inf, np.inf, shape=(batch.obs_size,), dtype=np.float64)
    return act, obs


class FlyEnv(gym.Env):
    """One flapping fly on one task (see the module's docstring). ``info`` of every step: ``t_ms`` (the
    episode's clock), ``clipped`` (the action was beyond its limits), ``reason`` (why it ended: "lost control:
    ..." or "time limit"; "" while it goes on) and, at the end, ``solved`` (the evaluation's criterion,
    guf.learn.config.EvaluationConfig) and ``worst`` (the judged worst position (mm), attitude (deg) and speed
    (m/s) errors)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, task="guf/HoverPlanar-v0", overrides: dict | None = None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise GufError(f"render_mode {render_mode!r}: guf's environments render 'rgb_array' (or None)")
        self.cfg = with_overrides(config_of(task), overrides)
        self.batch = FlyBatch(self.cfg, 1, threads=1)
        self.action_space, self.observation_space = _spaces(self.batch)
        self.render_mode = render_mode
        self._track: list = []

    # gymnasium's API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (seeded: the same seed, the same episode bit for bit); (observation, info)."""
        super().reset(seed=seed)
        obs = self.batch.reset(0, self.np_random)
        self._track = [self._sample(None)] if self.render_mode is not None else []
        return obs, {"t_ms": 0.0}

    def step(self, action):
        """Fly one control step under ``action``; (observation, reward, terminated, truncated, info)."""
        b = self.batch
        if b.done[0]:
            raise GufError("the episode has ended (terminated or truncated): call reset() before step()")
        obs, r, term, trunc, why = b.step(np.asarray(action, dtype=float).reshape(1, -1))
        if self.render_mode is not None:
            self._track.append(self._sample(b.last_cmd[0]))
        info = {"t_ms": float(b.T[0]), "clipped": bool(b.last_clipped[0]), "reason": why[0]}
        if term[0] or trunc[0]:
            info["solved"] = b.solved(0, bool(term[0]))
            info["worst"] = b.worst[0].copy()
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), info

    def render(self):
        """The fly now as an RGB image (H, W, 3) with ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode != "rgb_array":
            return None
        return render_track(self._track, self.batch.six_dof)

    def close(self):
        """Stop the batch's threads."""
        self.batch.close()

    # rendering's record of the episode ------------------------------------------------------------------
    def _sample(self, cmd):
        b = self.batch
        return (float(b.T[0]), float(b.PH[0]), b.Y[0].copy(), None if cmd is None else cmd.copy())


def render_track(track, six_dof: bool, width: int = 640) -> np.ndarray:
    """The animation's frame (H, W, 3) uint8 of the fly at the last sample of ``track`` ((t, phase, y, the
    command flown up to it) per step), drawn by guf.experiments.animate's Animator with the body's path."""
    from guf.experiments.animate import Animator, Flight, Stretch
    from guf.plant.flyplant import euler_zyx
    from guf.plant.kinematics import Kinematics
    from guf.plant.morphology import DEFAULT_MORPHOLOGY

    t = np.array([s[0] for s in track])
    Y = np.array([s[2] for s in track])
    cmds = [s[3] for s in track[1:]] or [np.zeros(7)]
    seg_cmd = np.array(cmds)
    seg_t = t[:len(cmds)]
    seg_phase = np.array([s[1] for s in track[:len(cmds)]])
    if len(track) == 1:
        seg_cmd[0, 0] = 0.2
        t = np.array([t[0], t[0] + 1e-6])
        Y = np.vstack([Y, Y])
    att = np.unwrap(euler_zyx(Y[:, 3:7]), axis=0)
    fl = Flight("episode", "gymnasium", "trajectory", t, Y[:, 0:3], att, seg_t, seg_phase, seg_cmd, ramp=False,
                six_dof=six_dof, kinematics=Kinematics(), morphology=DEFAULT_MORPHOLOGY,
                series={"x_dot": (Y[:, 7], "forward ground speed", "m/s")})
    st = Stretch(np.array([t[-1]]), 1.0, 30.0, float(t[0]), float(t[-1]), 200.0)
    an = Animator(fl, st, camera="follow", world=False, width=width)
    return an.frame(float(t[-1]))


class FlyVectorEnv(VectorEnv):
    """``num_envs`` flies of one task stepped in one compiled call on ``threads`` threads (default: the task's
    ``learner.threads``, else every core), gymnasium's vector API with next-step autoreset: after a fly's
    episode ends, the next ``step`` starts its next episode (from its own random stream) and ignores its
    action. Sub-environment i seeded with ``seed + i`` flies exactly as ``FlyEnv`` seeded with ``seed + i``."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, task="guf/HoverPlanar-v0", overrides: dict | None = None,
                 threads: int | None = None, **kwargs):
        if kwargs:
            raise GufError(f"FlyVectorEnv takes task, overrides and threads; got {sorted(kwargs)}")
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise GufError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        self.cfg = with_overrides(config_of(task), overrides)
        self.num_envs = int(num_envs)
        self.batch = FlyBatch(self.cfg, self.num_envs, threads=threads)
        self.single_action_space, self.single_observation_space = _spaces(self.batch)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.render_mode = None
        self._rngs = [None] * self.num_envs
        self._restart = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options: dict | None = None):
        """Start every fly's episode (seed: None, one seed (fly i gets seed + i) or one per fly)."""
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise GufError(f"reset(seed=...) takes one seed or {n} seeds, got {len(seeds)}")
        obs = np.zeros((n, self.batch.obs_size))
        for i, s in enumerate(seeds):
            self._rngs[i], _ = seeding.np_random(s)
            obs[i] = self.batch.reset(i, self._rngs[i])
        self._restart[:] = False
        return obs, {"t_ms": self.batch.T.copy()}

    def step(self, actions):
        """Fly every fly one control step under ``actions`` (num_envs, k) (next-step autoreset)."""
        b = self.batch
        restart = self._restart.copy()
        obs, rew, term, trunc, why = b.step(np.asarray(actions, dtype=float), active=~restart)
        for i in np.flatnonzero(restart):
            obs[i] = b.reset(i, self._rngs[i])
        ended = term | trunc
        solved = np.array([b.solved(i, bool(term[i])) if ended[i] else False for i in range(self.num_envs)])
        info = {"t_ms": b.T.copy(), "reason": np.array(why, dtype=object), "solved": solved, "_solved": ended}
        self._restart = ended
        return obs, rew, term, trunc, info

    def close_extras(self, **kwargs):
        """Stop the batch's threads."""
        self.batch.close()


def make_env(**kwargs) -> FlyEnv:
    """gymnasium's entry point of a registered task (its ``task`` keyword given by
    :func:`guf.learn.registry.register_tasks`)."""
    return FlyEnv(**kwargs)


def make_vector_env(num_envs: int = 1, **kwargs) -> FlyVectorEnv:
    """gymnasium's vector entry point of a registered task."""
    kwargs.pop("render_mode", None)
    return FlyVectorEnv(num_envs, **kwargs)
