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

from guf.experiments.paper import PAPER_EXPERIMENT  # noqa: E402
from guf.experiments.step import run  # noqa: E402


def main():
    run(PAPER_EXPERIMENT, progress=False)  # compile, calibrate the filters, build the fit
    t0 = time.perf_counter()
    res = run(PAPER_EXPERIMENT, progress=False)
    total = time.perf_counter() - t0
    w = res["summary"]["wall_time_s"]
    loop = sum(w.values())
    print(json.dumps({"benchmark": "paper", "simulated_ms": PAPER_EXPERIMENT.duration_ms,
                      "loop_wall_s": loop, "realtime_factor": PAPER_EXPERIMENT.duration_ms / 1000.0 / loop,
                      "share": {k: v / loop for k, v in w.items()}, "parts_s": w,
                      "experiment_wall_s_including_linear_and_averaged_runs": total}, indent=2))


if __name__ == "__main__":
    main()
