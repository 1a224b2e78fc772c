"""Throughput of guf's Gymnasium environments (issue 19): environment steps per second and simulated seconds per
wall second of one fly (FlyEnv) and of the vectorised batch (FlyVectorEnv, 64 flies, on 1 and 2 threads), beside
the bare compiled plant step measured in the same run (the baseline: what the environment adds is the ratio),
and beside flybody's flight environment (MuJoCo) when a Python with flybody is given.

Each case flies guf/HoverPlanar-v0 and guf/Hover6DOF-v0 with the hover trim's action plus a small seeded
random part, one action per wingbeat, restarting episodes as they end, for --seconds of wall time after a warm-up.

    python benchmarks/bench_gym.py [--seconds 5]
    GUF_FLYBODY_PYTHON=/path/to/venv/bin/python python benchmarks/bench_gym.py   # flybody in the same run

flybody's side is benchmarks/flybody_rate.py, run in its own environment (its docstring says how to set one
up); without it the record carries the figure measured on this machine class (FLYBODY_RECORDED).
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: flybody's flight_imitation environment, one core, measured by benchmarks/flybody_rate.py on 2026-12-22
#: (mujoco 4.2.0, dm_control 1.0.54, flybody d015e9b): 0.026 simulated s per wall s with its episode resets,
#: 0.038 stepping alone
FLYBODY_RECORDED = {"sim_s_per_wall_s": 0.02632, "step_only_sim_s_per_wall_s": 0.0383, "env_steps_per_s": 131.6,
                    "measured": "2026-12-22, benchmarks/flybody_rate.py --seconds 20, taskset -c 1"}


def actions(batch, rng, n):
    return batch.trim_action + 0.02 * batch.action_half * rng.uniform(-1.0, 1.0, size=(n, batch.trim_action.size))


def single(task, seconds):
    from guf.learn.env import FlyEnv

    env = FlyEnv(task)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(20):  # warm-up (compiled code loaded)
        _, _, te, tr, _ = env.step(actions(env.batch, rng, 1)[0])
        if te or tr:
            env.reset()
    env.reset(seed=1)
    steps, sim, t0 = 0, 0.0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, te, tr, info = env.step(actions(env.batch, rng, 1)[0])
        steps += 1
        if te or tr:
            sim += info["t_ms"]
            env.reset()
    wall = time.perf_counter() - t0
    sim += env.batch.T[0]
    return {"env_steps_per_s": steps / wall, "sim_s_per_wall_s": sim * 1e-3 / wall, "wall_s": wall}


def vector(task, n, threads, seconds):
    from guf.learn.env import FlyVectorEnv

    env = FlyVectorEnv(n, task, threads=threads)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(5):
        env.step(actions(env.batch, rng, n))
    env.reset(seed=1)
    steps, t0 = 0, time.perf_counter()
    sim0 = 0.0
    while time.perf_counter() - t0 < seconds:
        before = env.batch.T.copy()
        _, _, te, tr, _ = env.step(actions(env.batch, rng, n))
        after = env.batch.T
        sim0 += float(np.sum(np.where(after >= before, after - before, 0.0)))
        steps += n
    wall = time.perf_counter() - t0
    env.close()
    return {"flies": n, "threads": env.batch.threads, "env_steps_per_s": steps / wall,
            "sim_s_per_wall_s": sim0 * 1e-3 / wall, "wall_s": wall}


def bare(task, seconds):
    """The compiled plant step alone (one fly, one wingbeat per call, no observation or reward)."""
    from guf.learn.batch import FlyBatch, step_flies
    from guf.learn.config import config_of

    b = FlyBatch(config_of(task), 1, threads=1)
    b.reset(0, np.random.default_rng(0))
    y0 = b.Y.copy()
    _, cmd, _ = b.commands(b.trim_action[None])
    dur = 1.0 / cmd[:, 0]
    act = np.ones(1, dtype=bool)
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        b.Y[:] = y0
        b.T[:] = 0.0
        step_flies(b.fp, b.prms[0], b.Y, b.T, b.PH, cmd, dur, b.PULSE, act, b.RATES, b.STATUS, b.rows, 0, 1)
        calls += 1
    wall = time.perf_counter() - t0
    return {"steps_per_s": calls / wall, "sim_s_per_wall_s": calls * float(dur[0]) * 1e-3 / wall}


def flybody(seconds):
    py = os.environ.get("GUF_FLYBODY_PYTHON")
    if not py:
        return {"measured_in_this_run": False, **FLYBODY_RECORDED}
    p = subprocess.run([py, str(Path(__file__).with_name("flybody_rate.py")), "--seconds", str(seconds)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return {"measured_in_this_run": False, "error": p.stderr.strip().splitlines()[-1:], **FLYBODY_RECORDED}
    return {"measured_in_this_run": True, **json.loads(p.stdout.strip().splitlines()[-1])}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    s = ap.parse_args().seconds
    import guf  # noqa: F401

    out = {"benchmark": "gym", "cores": os.cpu_count()}
    for task in ("guf/HoverPlanar-v0", "guf/Hover6DOF-v0"):
        rec = {"bare_compiled_step": bare(task, s), "single_env": single(task, s),
               "vector_64_flies_1_thread": vector(task, 64, 1, s), "vector_64_flies_2_threads": vector(task, 64, 2, s)}
        base = rec["bare_compiled_step"]["sim_s_per_wall_s"]
        for k in ("single_env", "vector_64_flies_1_thread", "vector_64_flies_2_threads"):
            rec[k]["ratio_to_bare_step"] = rec[k]["sim_s_per_wall_s"] / base
        out[task] = rec
    fb = flybody(max(s, 10.0))
    out["flybody_flight_env"] = fb
    ref = fb["sim_s_per_wall_s"]
    out["times_flybody"] = {task: {k: out[task][k]["sim_s_per_wall_s"] / ref
                                   for k in ("single_env", "vector_64_flies_2_threads")}
                            for task in ("guf/HoverPlanar-v0", "guf/Hover6DOF-v0")}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    sys.exit(main())
