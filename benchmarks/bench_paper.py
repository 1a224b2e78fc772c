"""The paper's 5 s vision-guided experiment: wall time of the full-model loop and its split.

Runs the closed loop (full flapping model in the plane, eye at 200 Hz, controller at
1 ms) once to compile and calibrate, then again to time; one core. Prints one JSON record.

    python benchmarks/bench_paper.py
"""

import json
import os
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("GUF_CACHE_DIR", tempfile.mkdtemp(prefix="guf_bench_"))

from guf.experiments.presets import preset  # noqa: E402
from guf.experiments.run import run  # noqa: E402

PAPER = preset("paper")


def main():
    run(PAPER)  # compile, calibrate the filters, build the fit
    t0 = time.perf_counter()
    res = run(PAPER)
    total = time.perf_counter() - t0
    w = dict(res.wall_time_s)
    # the plant alone for the same steps (5000 periods of ceil(Ts spb f) steps at the mean f), to split
    # the compiled call into plant and controller
    import math

    import numpy as np

    from guf.plant.kinematics import WingCommand
    from guf.plant.flyplant import FlyPlant, initial_state

    full = res.result
    f_mean = float(np.mean(full.command[:, 1]))
    plant = FlyPlant(longitudinal=True)
    m = math.ceil(1.0 * plant.steps_per_beat * f_mean - 1e-9)
    cmd = WingCommand(frequency=f_mean, mean_stroke=float(np.mean(full.command[:, 0])))
    st = initial_state(pitch=0.17, velocity_m_s=(0.25, 0, 0))
    plant.step(st, cmd, 10, dt=1.0 / m)
    st = initial_state(pitch=0.17, velocity_m_s=(0.25, 0, 0))
    t0 = time.perf_counter()
    for _ in range(full.t.size):
        plant.step(st, cmd, m, record=True, dt=1.0 / m)
    w_plant = time.perf_counter() - t0
    w["plant_alone_same_steps_from_python_s"] = w_plant
    loop = w["plant_and_controller_s"] + w["sensors_s"]  # eye/emd/filters are parts of sensors
    print(json.dumps({"benchmark": "paper", "simulated_ms": PAPER.duration_ms,
                      "note": "plant_alone_same_steps_from_python_s calls the plant from Python once per 1 ms "
                              "(5000 calls), so it bounds the plant's share from above; the controller is the "
                              "rest of plant_and_controller_s",
                      "loop_wall_s": loop, "realtime_factor": PAPER.duration_ms / 1000.0 / loop,
                      "share": {"plant_and_controller (compiled, one call per 5 ms vision step)": w["plant_and_controller_s"] / loop,
                                "eye (render 642 receptors)": w["eye_s"] / loop, "emds (1920 detectors)": w["emd_s"] / loop,
                                "matched filters and eq. 18": w["filters_s"] / loop,
                                "other sensor bookkeeping": (w["sensors_s"] - w["eye_s"] - w["emd_s"] - w["filters_s"]) / loop},
                      "parts_s": w,
                      "experiment_wall_s_including_linear_and_averaged_runs": total}, indent=2))


if __name__ == "__main__":
    main()
