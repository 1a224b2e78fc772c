"""guf learn (guf.learn.ars): augmented random search reaches the planar hover task's criterion, the policy holds
when flown again by the environment on other episodes, a resumed run continues bit for bit, and the command
line's outputs and errors."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import guf  # noqa: F401
import gymnasium as gym

from guf.learn.ars import RunningStats, learn, load_policy
from guf.learn.config import task_config, with_overrides
from guf.plant.flyplant import euler_zyx


def test_running_stats_equal_numpy_over_merged_batches():
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (1, 7, 30, 2)]
    s = RunningStats(4)
    for p in parts:
        s.add(p)
    x = np.concatenate(parts)
    np.testing.assert_allclose(s.mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(s.std(), x.std(axis=0, ddof=1), rtol=1e-12)


def test_ars_solves_planar_hover_and_the_policy_holds_on_new_episodes(tmp_path):
    """The issue's criterion: within 2 mm and 5 deg for 1 s from random perturbations. The learner's own
    evaluation says solved; the policy is then flown by gymnasium.make on 10 other seeds and judged here from the
    plant's state alone."""
    s = learn("guf/HoverPlanar-v0", tmp_path / "run", progress=False, iterations=80)
    assert s["status"] == "solved", s
    assert s["final_evaluation"]["solved_fraction"] == 1.0
    pol = load_policy(tmp_path / "run")
    env = gym.make("guf/HoverPlanar-v0")
    b = env.unwrapped.batch
    for seed in range(5000, 5010):
        obs, _ = env.reset(seed=seed)
        worst_p = worst_a = 0.0
        while True:
            obs, r, te, tr, info = env.step(pol(obs))
            y = b.Y[0]
            worst_p = max(worst_p, float(np.linalg.norm(y[0:3] - b.target[0])))
            worst_a = max(worst_a, abs(math.degrees(euler_zyx(y[3:7])[1] - b.trim_pitch)))
            if te or tr:
                break
        assert tr and not te and info["t_ms"] >= 1000.0 - 1e-9
        assert worst_p <= 2.0 and worst_a <= 5.0, (seed, worst_p, worst_a)


def _tiny(tmp_path):
    cfg = with_overrides(task_config("guf/HoverPlanar-v0"), {
        "task.duration_ms": 80.0, "learner.iterations": 4, "learner.directions": 2, "learner.top": 1,
        "learner.eval_every": 2, "learner.checkpoint_every": 2, "learner.stop_when_solved": False,
        "evaluation.episodes": 3})
    p = tmp_path / "tiny.toml"
    from guf.learn.ars import config_text

    p.write_text(config_text(cfg))
    return cfg, p


def test_a_resumed_run_continues_bit_for_bit(tmp_path):
    cfg, _ = _tiny(tmp_path)
    learn(cfg, tmp_path / "whole", progress=False, threads=2)
    learn(cfg, tmp_path / "parts", progress=False, threads=1, iterations=3)  # stopped between evaluations
    with pytest.raises(guf.errors.GufError, match="--resume"):
        learn(cfg, tmp_path / "parts", progress=False, iterations=4)
    learn(cfg, tmp_path / "parts", progress=False, threads=2, iterations=4, resume=True)
    a, b = (json.loads((tmp_path / d / "policy.json").read_text()) for d in ("whole", "parts"))
    for k in ("W", "b", "mean", "std"):
        assert a[k] == b[k], k
    ca, cb = (xr.open_dataset(tmp_path / d / "curve.nc") for d in ("whole", "parts"))
    for v in ("train_return_mean", "sim_s", "eval_mean_return", "eval_solved_fraction"):
        assert np.array_equal(ca[v].values, cb[v].values), v
    with pytest.raises(guf.errors.GufError, match="another config"):
        learn(with_overrides(cfg, {"learner.noise": 0.05}), tmp_path / "parts", progress=False, resume=True)


def _guf(*args):
    return subprocess.run([sys.executable, "-m", "guf", *map(str, args)], capture_output=True, text=True)


def test_cli_learn_writes_its_files_and_reports_only_the_success_it_had(tmp_path):
    cfg, toml = _tiny(tmp_path)
    p = _guf("learn", toml, "--out", tmp_path / "o", "--iterations", "2", "--no-progress")
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["status"].startswith("not solved")  # 2 iterations of 2 directions cannot stabilise the fly
    assert p.returncode == 1 and "not solved" in p.stdout
    for f in ("policy.json", "curve.nc", "curve.png", "config.toml", "checkpoint.npz"):
        assert (tmp_path / "o" / f).is_file(), f
    ds = xr.open_dataset(tmp_path / "o" / "curve.nc")
    assert ds["wall_s"].attrs["units"] == "s" and "[learner]" in ds.attrs["config_toml"]
    p = _guf("learn", toml, "--out", tmp_path / "o")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--resume" in p.stderr
    (tmp_path / "file").write_text("x")
    p = _guf("learn", toml, "--out", tmp_path / "file")
    assert p.returncode == 2 and "is a file" in p.stderr
    p = _guf("learn", "guf/Nope-v0", "--out", tmp_path / "n")
    assert p.returncode == 2 and "unknown task" in p.stderr and not (tmp_path / "n").exists()
    p = _guf("tasks", "--json")
    assert p.returncode == 0 and len(json.loads(p.stdout)) == 6
