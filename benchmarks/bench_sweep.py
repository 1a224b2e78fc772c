"""Parallel efficiency of a sweep on 2 local Dask workers against 1.

The same sweep (N closed-loop runs of the full flapping model with ideal sensors, 15 s simulated each,
about 1.5 s of compute a run) runs as a whole `guf sweep` process with --workers 1 and then --workers 2,
each into a fresh folder, for N = 24 and 48. Efficiency = T1 / (2 T2), for the whole process (imports,
cluster start, each worker's warm-up, runs, writing, combining) and for the runs alone (cluster up to
the last result). The whole process has a fixed serial part (about 4.5 s), so its efficiency grows with
the sweep's size. As a baseline of the machine itself, the same runs in two independent processes
side by side against one (no Dask).

    python benchmarks/bench_sweep.py
"""

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWEEP = """
name = "bench"
[config]
duration_ms = 15000.0
sensors.kind = "ideal"
analysis.settle_ms = 5000.0
[random]
draws = {n}
seed = 2
[random.fields]
"reference.speed_m_s" = {{uniform = [0.05, 0.35]}}
"""


def once(folder: Path, workers: int, n: int) -> dict:
    spec = folder / f"bench{n}.toml"
    spec.write_text(SWEEP.format(n=n))
    out = folder / f"out{workers}_{n}"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "from guf.cli import main; main()", "sweep", str(spec), "--out", str(out),
                    "--workers", str(workers), "--no-progress"], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    s = json.loads((out / "summary.json").read_text())
    assert s["computed"] == n and s["status"] == {"ok": n}, s
    return {"process_s": wall, **s["wall_time_s"]}


BASELINE = r"""
import sys, time
from guf.experiments import config as C
from guf.experiments import sweep as S
from guf.experiments.run import design_of as _design
_design("guf")
cfg = C.validate({"duration_ms": 15000.0, "sensors": {"kind": "ideal"}, "analysis": {"settle_ms": 5000.0}})
S.run_dataset(C.validate({"duration_ms": 50.0, "sensors": {"kind": "ideal"}, "analysis": {"settle_ms": 5.0},
                          "reference": {"step_at_ms": 0.0}}).to_json())
t = time.perf_counter()
for i in range(4):
    S.run_dataset(cfg.to_json())
print(time.perf_counter() - t)
"""


def machine_scaling() -> dict:
    """4 runs in one process, against 4 runs in each of two processes at once (their mean time)."""
    one = float(subprocess.run([sys.executable, "-c", BASELINE], check=True, capture_output=True,
                               text=True).stdout)
    ps = [subprocess.Popen([sys.executable, "-c", BASELINE], stdout=subprocess.PIPE, text=True) for _ in range(2)]
    two = [float(p.communicate()[0]) for p in ps]
    return {"one_process_s": one, "two_processes_s": two, "efficiency": one / (sum(two) / 2)}


def main():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        # warm numba's cache and the stroke-averaged fit so neither run pays for compilation
        subprocess.run([sys.executable, "-c", "from guf.experiments.run import design_of; design_of('guf')"],
                       check=True)
        rec = {"benchmark": "sweep", "simulated_ms_per_run": 15000.0, "machine_two_processes": machine_scaling()}
        for n in (24, 48):
            one = once(d, 1, n)
            two = once(d, 2, n)
            rec[f"runs_{n}"] = {"one_worker": one, "two_workers": two,
                                "efficiency_whole_process": one["process_s"] / (2 * two["process_s"]),
                                "efficiency_runs": one["runs_s"] / (2 * two["runs_s"])}
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
