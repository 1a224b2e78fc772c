"""guf's Gymnasium environments (guf.learn): gymnasium's own checker on every task, seeded episodes bit for bit,
the vector environment equal to the single one on any number of threads, actions, rewards and terminations
against their definitions, the haltere signal against the planar kinematics (d theta / dt = q)."""

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

import guf  # noqa: F401  (registers the tasks)
import gymnasium as gym
from gymnasium.utils.env_checker import check_env

from guf.errors import GufError
from guf.learn.batch import REWARD_STEP_MS, ActionError, FlyBatch
from guf.learn.config import TASKS, ConfigError, config_of, task_config, validate
from guf.learn.env import FlyEnv, FlyVectorEnv
from guf.plant.kinematics import COMMAND_LIMITS

SHORT = {"task.duration_ms": 60.0}


def short(task):
    """Overrides that make ``task``'s episodes 60 ms long (a perturbation's pulse moved inside them)."""
    return {**SHORT, **({"task.pulse.start_ms": [10.0, 20.0]} if "Perturbation" in task else {})}


def _episode(env, seed, n, rng_seed=7):
    """(observations, rewards, flags) of n steps of random actions (the action stream seeded apart)."""
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    out_o, out_r, flags = [obs], [], []
    lo, hi = env.action_space.low, env.action_space.high
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    for _ in range(n):
        a = env.unwrapped.batch.trim_action + 0.05 * half * rng.uniform(-1, 1, size=lo.size)
        obs, r, te, tr, info = env.step(a)
        out_o.append(obs)
        out_r.append(r)
        flags.append((te, tr, info["reason"]))
        if te or tr:
            obs, _ = env.reset()
            out_o.append(obs)
    return np.array(out_o), np.array(out_r), flags


@pytest.mark.parametrize("task", list(TASKS))
def test_gymnasium_checker_passes_every_task(task):
    env = gym.make(f"guf/{task}", overrides=short(task))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its advice (normalised action boxes, finite observation bounds)
        check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.shape == ((4,) if env.unwrapped.cfg.task.six_dof else (2,))
    env.close()


def test_action_space_is_the_actuation_modes_with_their_limits():
    env = FlyEnv("guf/Hover6DOF-v0")
    f, phi, asym, roll = (COMMAND_LIMITS[k] for k in ("frequency", "mean_stroke", "amplitude_asym", "roll"))
    assert env.batch.action_names == ("frequency_hz", "mean_stroke_deg", "amplitude_asym", "roll_deg")
    np.testing.assert_allclose(env.action_space.low, [f[0] * 1e3, math.degrees(phi[0]), asym[0], math.degrees(roll[0])])
    np.testing.assert_allclose(env.action_space.high,
                               [f[1] * 1e3, math.degrees(phi[1]), asym[1], math.degrees(roll[1])])
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([400.0, 0.0, 0.0, 0.0]))
    assert info["clipped"]
    # the step flew one wingbeat at the clipped frequency (260 Hz)
    assert info["t_ms"] == pytest.approx(1e3 / 260.0, rel=1e-12)
    with pytest.raises(ActionError, match="not finite"):
        env.step(np.array([np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ActionError, match="4 numbers"):
        env.step(np.array([200.0, 0.0]))


def test_seeded_episodes_are_reproducible_bit_for_bit():
    a = _episode(FlyEnv("guf/PerturbationPlanar-v0"), 11, 80)
    b = _episode(FlyEnv("guf/PerturbationPlanar-v0"), 11, 80)
    c = _episode(FlyEnv("guf/PerturbationPlanar-v0"), 12, 80)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
    assert not np.array_equal(a[0][0], c[0][0])


@pytest.mark.parametrize("threads", [1, 2])
def test_vector_env_equals_single_envs_bit_for_bit_through_autoreset(threads):
    n, steps = 5, 40
    vec = FlyVectorEnv(n, "guf/Hover6DOF-v0", overrides=SHORT, threads=threads)
    assert vec.batch.threads == min(threads, n)
    rng = np.random.default_rng(3)
    acts = vec.batch.trim_action + 0.03 * vec.batch.action_half * rng.uniform(-1, 1, size=(steps, n, 4))
    obs, _ = vec.reset(seed=100)
    rec_o, rec_r, rec_d = [obs], [], []
    for k in range(steps):
        obs, r, te, tr, info = vec.step(acts[k])
        rec_o.append(obs)
        rec_r.append(r)
        rec_d.append(te | tr)
    rec_o, rec_r, rec_d = np.array(rec_o), np.array(rec_r), np.array(rec_d)
    assert rec_d.any(), "the episodes are short enough to end and restart within the run"
    for i in range(n):
        env = FlyEnv("guf/Hover6DOF-v0", overrides=SHORT)
        o, _ = env.reset(seed=100 + i)
        assert np.array_equal(o, rec_o[0, i])
        restart = False
        for k in range(steps):
            if restart:  # next-step autoreset: the vector env starts the next episode and ignores the action
                o, _ = env.reset()
                r, done = 0.0, False
            else:
                o, r, te, tr, _ = env.step(acts[k, i])
                done = te or tr
            assert np.array_equal(o, rec_o[k + 1, i]), (i, k)
            assert r == rec_r[k, i]
            restart = done


def test_registration_needs_no_gymnasium_import_and_works_in_either_order():
    code = ("import sys, guf; assert 'gymnasium' not in sys.modules and 'numpy' not in sys.modules; "
            "import gymnasium as gym; e = gym.make('guf/HoverPlanar-v0'); print(e.unwrapped.__class__.__name__)")
    code2 = "import gymnasium as gym, guf; v = gym.make_vec('guf/HoverPlanar-v0', num_envs=3); print(v.num_envs)"
    for c, want in ((code, "FlyEnv"), (code2, "3")):
        p = subprocess.run([sys.executable, "-c", c], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        assert p.stdout.strip().splitlines()[-1] == want


def test_open_loop_trim_loses_control_and_the_episode_terminates():
    """The hover trim alone is unstable (docs/hover_departure.json: doubling in ~49 ms): the fly must tilt past
    the termination's 60 deg well within 1 s, and the episode says why."""
    env = FlyEnv("guf/HoverPlanar-v0")
    env.reset(seed=0)
    te = tr = False
    while not (te or tr):
        _, r, te, tr, info = env.step(env.batch.trim_action)
    assert te and not tr
    assert info["reason"].startswith("lost control") and not info["solved"]
    assert 50.0 < info["t_ms"] < 800.0
    with pytest.raises(GufError, match="call reset"):
        env.step(env.batch.trim_action)


def test_reward_is_its_documented_formula():
    cfg = task_config("guf/SpeedTrackingPlanar-v0")
    b = FlyBatch(cfg, 1, threads=1)
    b.reset(0, np.random.default_rng(5))
    a = np.array([[210.0, 3.0]])
    _, r, _, _, _ = b.step(a)
    y = b.Y[0]
    c = cfg.reward
    dt = b.T[0]
    sp = b.set_point(0, b.T[0])
    pos = math.hypot(y[1] - b.target[0, 1], y[2] - b.target[0, 2])  # speed tasks: lateral and vertical only
    from guf.plant.flyplant import euler_zyx

    att = abs(math.degrees(euler_zyx(y[3:7])[1] - b.trim_pitch))
    du = (a[0] - b.trim_action) / b.action_half

    def cost(w, e, s):
        return w * (1.0 - math.exp(-(e / s) ** 2))

    want = (c.alive - cost(c.position_weight, pos, c.position_scale_mm)
            - cost(c.attitude_weight, att, c.attitude_scale_deg) - cost(c.speed_weight, y[7] - sp, c.speed_scale_m_s)
            - cost(c.climb_weight, y[9], c.climb_scale_m_s)
            - cost(c.rate_weight, math.degrees(np.linalg.norm(y[10:13])) * 1e3, c.rate_scale_deg_s)
            - c.action_weight * float(du @ du)) * dt / REWARD_STEP_MS
    assert r[0] == pytest.approx(want, rel=1e-12)


def test_haltere_signal_integrates_to_the_pitch_change():
    """Planar flight: d theta / dt = q exactly, so the halteres' integral of q over the episode (trapezoid over
    the plant's steps) equals the change in pitch to the trapezoid's O(h^2) error."""
    from guf.plant.flyplant import euler_zyx

    env = FlyEnv("guf/HoverPlanar-v0", overrides={"observation.sources": ["state", "halteres"]})
    obs, _ = env.reset(seed=4)
    names = env.batch.obs_names
    i_int = names.index("haltere_pitch_integral")
    th0 = euler_zyx(env.batch.Y[0, 3:7])[1]
    for _ in range(25):
        obs, _, te, tr, _ = env.step(env.batch.trim_action + np.array([0.5, 0.2]))
        assert not (te or tr)
    th = euler_zyx(env.batch.Y[0, 3:7])[1]
    start_error = math.radians(obs[i_int]) - (th - th0)  # the integral starts at the start's pitch error
    assert start_error == pytest.approx(th0 - env.batch.trim_pitch, abs=2e-5)
    assert abs(math.radians(obs[names.index("pitch_error")]) - math.radians(obs[i_int])) < 2e-5


def test_vision_sources_sizes_and_values():
    env = FlyEnv("guf/CorridorVisionPlanar-v0", overrides={"observation.sources": ["vision", "receptors", "emd"],
                                                           **SHORT})
    obs, _ = env.reset(seed=0)
    b = env.batch
    n_r, n_e = b.vision.eye.n_receptors, len(b.vision.eye.pairs)
    assert (n_r, n_e) == (642, 1920)
    assert obs.shape == (2 + n_r + n_e + 2,)
    for _ in range(5):
        obs, *_ = env.step(b.trim_action)
    rec = obs[2:2 + n_r]
    assert np.all(rec >= -1e-9) and np.all(rec <= 1 + 1e-9) and rec.std() > 0.01  # a textured corridor
    assert abs(obs[0]) < 0.1  # hovering: the forward estimate is near zero


def test_render_rgb_array_is_an_image_of_the_fly():
    env = FlyEnv("guf/HoverPlanar-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.batch.trim_action)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.shape[1] == 640
    assert img.std() > 1.0  # something is drawn


def test_bad_task_configs_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown task"):
        config_of("guf/Nope-v0")
    with pytest.raises(ConfigError, match="observation.sources"):
        validate({"task": {"kind": "corridor"}, "observation": {"sources": ["state"]}})
    with pytest.raises(ConfigError, match="planar fly takes pitch pulses"):
        validate({"task": {"kind": "perturbation", "pulse": {"axes": ["roll"]}}})
    with pytest.raises(ConfigError, match="6 DOF|planar plant only"):
        validate({"task": {"six_dof": True}, "observation": {"sources": ["vision"]}})
    with pytest.raises(ConfigError, match="top"):
        validate({"learner": {"directions": 2, "top": 3}})
    with pytest.raises(ConfigError, match="unknown key"):
        validate({"task": {"speed_m_s": 1.0}})
    with pytest.raises(GufError, match="render_mode"):
        FlyEnv(render_mode="human")
