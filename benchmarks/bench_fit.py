"""Stroke-averaged fit: time to build from scratch and to load from the cache (fresh processes).

    python benchmarks/bench_fit.py
"""

import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import time, json
t0 = time.perf_counter()
from guf.design.averaged import load_or_build_fit
from guf.plant.model import FlyModel
t1 = time.perf_counter()
fit = load_or_build_fit(FlyModel())
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "fit_s": t2 - t1, "from_cache": fit.report["from_cache"],
                  "n_grid": fit.report["n_grid"], "build_s_inside": fit.report["build_s"]}))
"""


def child(env):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, check=True).stdout
    rec = json.loads(out.strip().splitlines()[-1])
    rec["process_s"] = time.perf_counter() - t0
    return rec


def main():
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, GUF_CACHE_DIR=d, NUMBA_NUM_THREADS="1")
        cold = child(env)
        warm = child(env)
    assert not cold["from_cache"] and warm["from_cache"]
    print(json.dumps({"benchmark": "fit", "grid_points": cold["n_grid"],
                      "build_from_scratch_s": cold["fit_s"], "build_from_scratch_process_s": cold["process_s"],
                      "averages_and_lstsq_s": cold["build_s_inside"],
                      "load_from_cache_s": warm["fit_s"], "load_from_cache_process_s": warm["process_s"]}, indent=2))


if __name__ == "__main__":
    main()
