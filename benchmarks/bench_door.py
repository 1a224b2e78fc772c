"""Start-up and short runs: whole ``guf`` processes with warm caches, beside the simulation's own time.

    python benchmarks/bench_door.py [--runs N] [--runs-long M] [--only help,fly,...] [--src DIR] [--json PATH]

Each command runs once to warm every cache (numba's, the hover trim, the controller designs, the vision
calibration, the eye's tables), then N times (M for the closed-loop runs); the figure is the median whole-process
wall time, from starting the interpreter to its exit. Beside each, from the same runs:

  * ``guf fly --hover --duration-ms 200 --out TMP``: the ``fly(...)`` call itself, timed in a separate process
    on the same model, trim and plant, warm (median of N calls after a first one);
  * ``guf run paper --out TMP`` and ``guf run step --sensors ideal --out TMP``: the closed loop's wall time that
    the run wrote in TMP/summary.json ``wall_time_s`` (plant and controller + sensors), read from the file;
  * ``floor``: a process that only imports the plant and loads its compiled kernel (one step), the part of
    ``guf fly`` no laziness removes; and ``guf fly ... --no-plot`` (the same run without its figure).

The ratio whole process / loop is the figure of merit of ``guf run paper`` (target: at most max(2.0 s, 4 x loop)).
Prints a table, then one JSON record (stdout); ``--json`` also writes the record to a file.
``--src DIR`` puts DIR first on the children's PYTHONPATH (to time another checkout).
The caches are the user's (``$GUF_CACHE_DIR``, default ``~/.cache/guf``) unless ``--cache-dir`` names another.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GUF = [sys.executable, "-m", "guf"]

#: the in-process time of guf fly's simulation: the same model, trim, plant and call as `guf fly --hover`
FLY_CHILD = r"""
import json, statistics, sys, time
from guf.plant.aero import Aero
from guf.plant.model import FlyModel
from guf.plant.flyplant import FlyPlant, initial_state
from guf.plant.simulate import fly
try:
    from guf.plant.forces import cached_hover_trim as trim_of
except ImportError:  # a checkout without the trim cache
    from guf.plant.forces import hover_trim as trim_of
n = int(sys.argv[1])
model = FlyModel(aero=Aero(n_strips=20, coefficients="fmech", rotational=0.75, added_mass=False))
trim = trim_of(model)
plant = FlyPlant(model=model, longitudinal=False, steps_per_beat=40, method="rk4", ramp=False)

def once():
    t0 = time.perf_counter()
    fly(plant, trim.command, 200.0, initial_state(velocity_m_s=(0.0, 0.0, 0.0), pitch=trim.pitch), progress=False)
    return time.perf_counter() - t0

first = once()
runs = [once() for _ in range(n)]
print(json.dumps({"first_call_s": first, "runs_s": runs, "median_s": statistics.median(runs)}))
"""

#: the floor of guf fly: import the plant, load its compiled kernel, take one step
FLOOR_CHILD = r"""
from guf.plant.aero import Aero
from guf.plant.model import FlyModel
from guf.plant.flyplant import FlyPlant, initial_state
from guf.plant.kinematics import WingCommand
plant = FlyPlant(model=FlyModel(aero=Aero(n_strips=20)), ramp=False)
plant.step(initial_state(pitch=0.0336), WingCommand(frequency=0.2161, mean_stroke=-0.0337), 1, record=True)
"""


class Failed(Exception):
    """A timed command exited non-zero (its last stderr lines are the message)."""


def timed(cmd, env) -> tuple[float, float]:
    """Wall time and CPU time (user + system), s, of one whole process; Failed with its stderr when it fails.

    The CPU time is the steadier figure on a machine shared with other work (the wall time there includes
    waiting for a core)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise Failed(f"exit {p.returncode}: " + " | ".join(p.stderr.strip().splitlines()[-2:]))
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def loop_time(summary_path: Path) -> tuple[float, dict]:
    """The closed loop's own wall time (s) from a run's summary.json, and the whole ``wall_time_s`` dict:
    ``loop_s`` if the run writes one, else plant_and_controller_s + sensors_s (the loop; not the run's setup,
    comparison models or writing, which a ``total_s`` may include)."""
    w = json.loads(summary_path.read_text()).get("wall_time_s", {})
    if isinstance(w.get("loop_s"), (int, float)):
        return float(w["loop_s"]), w
    return float(w.get("plant_and_controller_s", 0.0)) + float(w.get("sensors_s", 0.0)), w


def stats(xs) -> dict:
    return {"median_s": statistics.median(xs), "min_s": min(xs), "max_s": max(xs), "runs_s": xs}


def bench(name, cmd, runs, env, tmp, out_dir=None, loop_from_summary=False) -> dict:
    """Warm once, then ``runs`` timed whole processes of ``cmd`` (and each run's loop time from its summary).
    A command that fails gives a record with its ``error`` instead of times."""
    shown = " ".join(["guf"] + [str(c).replace(str(tmp), "TMP") for c in cmd[len(GUF):]]) if cmd[:len(GUF)] == GUF \
        else name
    walls, cpus, loops, parts = [], [], [], None
    try:
        timed(cmd, env)
        for _ in range(runs):
            wall, cpu = timed(cmd, env)
            walls.append(wall)
            cpus.append(cpu)
            if loop_from_summary:
                lt, parts = loop_time(out_dir / "summary.json")
                loops.append(lt)
    except Failed as e:
        return {"command": shown, "error": str(e)}
    rec = {"command": shown, "process": stats(walls), "process_cpu": stats(cpus)}
    if loop_from_summary:
        rec["loop"] = stats(loops)
        rec["loop_wall_time_s_last_run"] = parts
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs of the short commands (after one warm run)")
    ap.add_argument("--runs-long", type=int, default=3, help="timed runs of guf run paper / run step")
    ap.add_argument("--only", default="help,floor,fly,fly-no-plot,paper,step", help="comma-separated subset")
    ap.add_argument("--src", default=None, help="put this folder first on the children's PYTHONPATH")
    ap.add_argument("--cache-dir", default=None, help="GUF_CACHE_DIR of the children (default: inherited)")
    ap.add_argument("--json", dest="json_path", default=None, help="also write the record here")
    a = ap.parse_args(argv)
    only = set(a.only.split(","))
    # warm means as on a user's machine: Python's bytecode caches written too (some sandboxes set
    # PYTHONDONTWRITEBYTECODE, which makes every process recompile guf's modules)
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"),
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    if a.src:
        env["PYTHONPATH"] = os.pathsep.join([str(Path(a.src).resolve())] + [p for p in [env.get("PYTHONPATH")] if p])
    if a.cache_dir:
        env["GUF_CACHE_DIR"] = str(Path(a.cache_dir).resolve())
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    which = subprocess.run([sys.executable, "-c", "import guf; print(guf.__file__)"], env=env, capture_output=True,
                           text=True, check=True).stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="guf_bench_door_"))
    rows = {}
    try:
        if "help" in only:
            rows["help"] = bench("help", GUF + ["--help"], a.runs, env, tmp)
            rows["help"]["target_s"] = 0.5
        if "floor" in only:
            rows["floor"] = bench("floor: import the plant, load its kernel, one step",
                                  [sys.executable, "-c", FLOOR_CHILD], a.runs, env, tmp)
        if "fly" in only:
            out = tmp / "fly"
            rows["fly"] = bench("fly", GUF + ["fly", "--hover", "--duration-ms", "200", "--out", str(out)], a.runs,
                                env, tmp)
            p = subprocess.run([sys.executable, "-c", FLY_CHILD, str(a.runs)], env=env, capture_output=True,
                               text=True)
            if p.returncode == 0 and "error" not in rows["fly"]:
                rows["fly"]["loop"] = json.loads(p.stdout.strip().splitlines()[-1])
                rows["fly"]["loop"]["what"] = "fly(...) in-process, warm (guf.plant.simulate.fly, 200 ms at the hover trim)"
            elif p.returncode != 0:
                rows["fly"]["loop_error"] = " | ".join(p.stderr.strip().splitlines()[-2:])
            rows["fly"]["target_s"] = 1.5
        if "fly-no-plot" in only:
            rows["fly-no-plot"] = bench("fly-no-plot", GUF + ["fly", "--hover", "--duration-ms", "200", "--no-plot",
                                                          "--out", str(tmp / "fly-no-plot")], a.runs, env, tmp)
        for name, args in (("paper", ["run", "paper"]), ("step", ["run", "step", "--sensors", "ideal"])):
            if name in only:
                out = tmp / name
                rows[name] = bench(name, GUF + args + ["--out", str(out)], a.runs_long, env, tmp, out_dir=out,
                                   loop_from_summary=True)
                if "loop" in rows[name]:
                    rows[name]["loop"]["what"] = "summary.json wall_time_s: plant_and_controller_s + sensors_s"
        if "loop" in rows.get("paper", {}):
            rows["paper"]["target_s"] = max(2.0, 4.0 * rows["paper"]["loop"]["median_s"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    for r in rows.values():
        if "error" in r:
            continue
        loop = r.get("loop", {}).get("median_s")
        r["process_over_loop"] = r["process"]["median_s"] / loop if loop else None
        if "target_s" in r:
            r["meets_target"] = r["process"]["median_s"] <= r["target_s"]
    lines = [f"{'command':<60} {'process: wall (min-max)':>24} {'cpu':>7} {'loop/sim':>9} {'ratio':>7}  target"]
    for r in rows.values():
        if "error" in r:
            lines.append(f"{r['command'][:60]:<60} failed: {r['error'][:200]}")
            continue
        p, c = r["process"], r["process_cpu"]
        loop = r.get("loop", {}).get("median_s")
        ratio = r["process_over_loop"]
        lines.append(f"{r['command'][:60]:<60} {p['median_s']:>7.3f} s ({p['min_s']:5.2f}-{p['max_s']:5.2f})"
                     f" {c['median_s']:>5.2f} s"
                     + (f" {loop:>7.3f} s" if loop is not None else " " * 10)
                     + (f" {ratio:>6.1f}x" if ratio is not None else " " * 8)
                     + (f"  {'<=' if r['meets_target'] else '> '} {r['target_s']:.2f} s" if "target_s" in r else ""))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    lines.append(f"(guf from {which}; runs {a.runs} / {a.runs_long} after one warm run each; load average "
                 f"{load:.2f} on {os.cpu_count()} cores)")
    print("\n".join(lines))
    rec = {"benchmark": "door", "guf": which, "runs": a.runs, "runs_long": a.runs_long,
           "load_average_1min": load, "cpu_count": os.cpu_count(), "results": rows}
    print(json.dumps(rec, indent=2))
    if a.json_path:
        Path(a.json_path).write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
