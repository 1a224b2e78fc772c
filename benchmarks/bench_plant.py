"""Open-loop flight speed: simulated milliseconds per wall second on one core.

Measures, in fresh processes so compilation is real:
  * the first run in an empty numba cache (compile + run),
  * a second process with the cache warm (load + run),
  * steady-state speed after compilation, for the default RK4 at 100 steps
    per beat, 6 DOF and longitudinal.
Prints one JSON record.

    python benchmarks/bench_plant.py
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import os, time, json
t0 = time.perf_counter()
from guf.plant.flyplant import FlyPlant, initial_state
from guf.plant.kinematics import WingCommand
from guf.plant.model import FlyModel
t_import = time.perf_counter() - t0
cmd = WingCommand.from_edge(216.1, -1.93)
p = FlyPlant(model=FlyModel(), longitudinal=False, ramp=False)
t1 = time.perf_counter()
st = initial_state(pitch=0.0336)
p.step(st, cmd, 100)          # compiles (or loads from the cache) and runs one wingbeat
t_first = time.perf_counter() - t1
print(json.dumps({"import_s": t_import, "first_step_s": t_first}))
"""


def child(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, NUMBA_NUM_THREADS="1")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, check=True).stdout
    rec = json.loads(out.strip().splitlines()[-1])
    rec["process_s"] = time.perf_counter() - t0
    return rec


def steady(longitudinal, sim_ms=1000.0):
    from guf.plant.kinematics import WingCommand
    from guf.plant.model import FlyModel
    from guf.plant.flyplant import FlyPlant, initial_state

    cmd = WingCommand.from_edge(216.1, -1.93)
    p = FlyPlant(model=FlyModel(), longitudinal=longitudinal, ramp=False)
    n = int(sim_ms * cmd.frequency * p.steps_per_beat)
    p.step(initial_state(pitch=0.0336), cmd, 10)
    best = float("inf")
    for _ in range(3):
        st = initial_state(pitch=0.0336)
        t0 = time.perf_counter()
        p.step(st, cmd, n)      # unstable open loop: 1 s may turn over, so time per step
        best = min(best, time.perf_counter() - t0)
    return sim_ms / best  # simulated ms per wall second


def main():
    d = tempfile.mkdtemp(prefix="guf_numba_cache_")
    try:
        cold = child(d)
        warm = child(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    os.environ["NUMBA_NUM_THREADS"] = "1"
    # steady runs short enough not to diverge: 200 ms, repeated
    rec = {
        "benchmark": "plant",
        "method": "rk4",
        "steps_per_beat": __import__("guf.plant.flyplant", fromlist=["FlyPlant"]).FlyPlant().steps_per_beat,
        "n_strips": 20,
        "first_run_empty_cache_s": cold["first_step_s"],
        "first_run_empty_cache_process_s": cold["process_s"],
        "first_run_warm_cache_s": warm["first_step_s"],
        "first_run_warm_cache_process_s": warm["process_s"],
        "import_s": warm["import_s"],
        "sim_ms_per_wall_s_6dof": steady(False, 200.0),
        "sim_ms_per_wall_s_longitudinal": steady(True, 200.0),
    }
    rec["realtime_factor_6dof"] = rec["sim_ms_per_wall_s_6dof"] / 1000.0
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
