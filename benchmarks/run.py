"""Run every benchmark in its own process and print their records.

    python benchmarks/run.py [name ...]      # e.g. aero plant

Each benchmarks/bench_<name>.py prints one JSON record (after a table, for some: bench_door.py's table of
whole-process start-up times is echoed); this script adds the whole-process wall time of each and writes
benchmarks/results.json.

    python benchmarks/run.py door             # start-up and short runs (guf --help, guf fly, guf run ...)
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent


def main(names):
    scripts = sorted(HERE.glob("bench_*.py"))
    if names:
        scripts = [s for s in scripts if s.stem[len("bench_"):] in names]
    out = []
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    for s in scripts:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, str(s)], capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            print(p.stderr, file=sys.stderr)
            raise SystemExit(f"{s.name} failed")
        start = p.stdout.index("{")
        if p.stdout[:start].strip():
            print(p.stdout[:start].rstrip())  # the benchmark's own table
        rec = json.loads(p.stdout[start:])
        rec["process_wall_s"] = wall
        out.append(rec)
        print(json.dumps(rec, indent=2))
    (HERE / "results.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main(sys.argv[1:])
