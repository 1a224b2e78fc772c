"""Frames per second of the ray-casting renderer (guf.vision.world.render) at random poses and attitudes, one core.

For each preset world (guf.vision.world.presets) and the 642-facet eye: the world's random poses
(World.random_poses: heading uniform, roll and pitch within +-60 deg, positions in its free space), one
WorldRenderer.render call per frame from Python after a warm-up pass, cycled for a few seconds; the receptors per
tier. In the same run, the baseline: today's fast path (the corridor's soft-rule tables, level head, heading +x)
and the ring rule at the same random poses in the corridor; the Buchner (1971) eye map (1398 receptors) where its
file is present (../shared/data, development only); and the 10 000-triangle terrain mesh with its image texture.
Prints a table, then one JSON record.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_world_eye.py [--seconds S] [--poses N]
"""

import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np  # noqa: E402

from guf.vision.eye import Eye  # noqa: E402
from guf.vision.render import Renderer  # noqa: E402
from guf.vision.scene import corridor  # noqa: E402
from guf.vision.world.presets import preset_world  # noqa: E402
from guf.vision.world.render import TIER_NAMES, WorldRenderer  # noqa: E402

BUCHNER = Path(__file__).resolve().parents[2] / "shared" / "data" / "receptor_directions_buchner71.csv"
WORLDS = ("corridor", "arena", "wind-tunnel", "landing-post", "meadow", "terrain-mesh")
#: the issue's targets (frames/s, one core)
TARGETS = {"primitive": 5000, "mesh": 1000, "buchner": 2000}


def fps(render, P, R, seconds):
    """Frames/s of render(p, R) cycled over the poses after one warm-up pass."""
    for k in range(len(P)):
        render(P[k], R[k])
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(len(P)):
            render(P[k], R[k])
        n += len(P)
    return n / (time.perf_counter() - t0)


def main(seconds=3.0, n_poses=16):
    eye = Eye.icosphere()
    rows = []
    for name in WORLDS:
        w = preset_world(name)
        t0 = time.perf_counter()
        ren = WorldRenderer(eye, w)
        P, R = w.random_poses(n_poses, 0, 60.0)
        out = np.empty(eye.n_receptors)
        ren.render(P[0], R[0], out=out)
        compile_s = time.perf_counter() - t0
        tiers = np.zeros(len(TIER_NAMES))
        for k in range(n_poses):
            ren.render(P[k], R[k], out=out)
            tiers += np.bincount(ren.tiers, minlength=len(TIER_NAMES))
        f = fps(lambda p, r: ren.render(p, r, out=out), P, R, seconds)
        rows.append({"world": name, "eye": eye.name, "receptors": eye.n_receptors, "frames_per_s": f,
                     "first_frame_s": compile_s,
                     "receptors_per_tier": dict(zip(TIER_NAMES, (tiers / n_poses).round(1).tolist())),
                     "kind": "mesh" if name == "terrain-mesh" else "primitive"})
    if BUCHNER.is_file():
        be = Eye.from_csv(BUCHNER)
        w = preset_world("corridor")
        ren = WorldRenderer(be, w)
        P, R = w.random_poses(n_poses, 0, 60.0)
        out = np.empty(be.n_receptors)
        rows.append({"world": "corridor", "eye": "buchner71", "receptors": be.n_receptors, "kind": "buchner",
                     "frames_per_s": fps(lambda p, r: ren.render(p, r, out=out), P, R, seconds)})
    # the baseline in the same run: today's renderers in the corridor
    sc = corridor(width_mm=100.0, floor_wavelength_mm=100.0, wall_wavelength_mm=40.0)
    w = preset_world("corridor")
    P, R = w.random_poses(n_poses, 0, 60.0)
    rings = Renderer.of(eye, sc, method="rings")
    base = {"rings_random_attitudes": fps(lambda p, r: rings.render(p, r, check=False), P, R, seconds)}
    table = Renderer.of(eye, sc, method="table", table_cache=False)
    Pl = np.c_[np.linspace(-500, 500, n_poses), np.zeros(n_poses), np.full(n_poses, 50.0)]
    table.table.fill((49.0, 51.0), (-1.0, 1.0))
    I3 = np.repeat(np.eye(3)[None], n_poses, 0)
    base["table_level_heading_x"] = fps(lambda p, r: table.render(p, r, check=False), Pl, I3, seconds)
    print(f"{'world':<14} {'eye':<12} {'frames/s':>9}  tiers (receptors per frame)")
    for r in rows:
        print(f"{r['world']:<14} {r['eye']:<12} {r['frames_per_s']:9.0f}  {r.get('receptors_per_tier', '')}")
    print(f"baseline: ring rule at the same corridor poses {base['rings_random_attitudes']:.0f} frames/s; "
          f"the corridor's tables (level, heading +x) {base['table_level_heading_x']:.0f} frames/s")
    rec = {"benchmark": "world_eye", "rows": rows, "baseline": base, "targets_frames_per_s": TARGETS,
           "machine": {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()},
           "threads": os.environ.get("NUMBA_NUM_THREADS"), "command": "NUMBA_NUM_THREADS=1 python "
           "benchmarks/bench_world_eye.py"}
    print(json.dumps(rec))


if __name__ == "__main__":
    args = sys.argv[1:]
    kw = {}
    if "--seconds" in args:
        kw["seconds"] = float(args[args.index("--seconds") + 1])
    if "--poses" in args:
        kw["n_poses"] = int(args[args.index("--poses") + 1])
    main(**kw)
