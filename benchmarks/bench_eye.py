"""Receptor frames per second: the 642-facet eye in the default corridor, one core.

The default renderer (Renderer.of(eye, corridor()): the tables of the adaptive soft rule,
guf.vision.render.table) from Python, one Renderer.render call per frame (pose check off), along a
flight through the corridor (x over 1 m, y within +-1 mm of the midline, z from 45 to 55 mm, the
closed loop's region); its table is first filled for that region in a private cache on one thread
(the fill time per node is reported). In the same run: the ring rule and the stripe-exact method
(the fast approximate rules, compiled loops over many frames) and the soft rule without a table
(method="soft"). Prints one JSON record.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_eye.py
    python benchmarks/bench_eye.py --accuracy           # the ring and stripe rules' tables of docs/vision.md
    python benchmarks/bench_eye.py --default-accuracy   # the default renderer's table (several minutes)
"""

import json
import math
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np  # noqa: E402

from guf.vision.eye import Eye  # noqa: E402
from guf.vision.render import (Renderer, cast_rays_reference, offset_directions, render_fine,  # noqa: E402
                               render_frames_kernel, render_stripe_frames_kernel)
from guf.vision.scene import arena, corridor  # noqa: E402

#: corridor poses (mm) of the accuracy table: centre line at several heights, near a wall
ACCURACY_POSES = ((0, 0, 5), (0, 0, 20), (0, 0, 50), (0, 0, 200), (0, 40, 10), (0, -45, 100))


def footprint_class(eye, scene_arrays, p, R, radius_sigma=3.0, n_rim=8):
    """True for receptors whose acceptance out to radius_sigma lies on the surface its axis sees
    (no edge, no horizon); False for those crossing an edge or a horizon."""
    a = 2 * math.pi * np.arange(n_rim) / n_rim
    off = radius_sigma * eye.sigma_rad * np.c_[np.cos(a), np.sin(a)]
    d = eye.directions_E @ R.T
    rim = offset_directions(eye.directions_E, off) @ R.T
    i0, _ = cast_rays_reference(scene_arrays, np.asarray(p, float), d)
    ir, _ = cast_rays_reference(scene_arrays, np.asarray(p, float), rim.reshape(-1, 3))
    return np.all(ir.reshape(-1, n_rim) == i0[:, None], axis=1) & (i0 >= 0)


def accuracy(n_grid=301):
    """Max error (% of the texture amplitude) against render_fine for the corridor poses (default and
    stripe methods), and against the blurred-grating closed form in the arena."""
    eye = Eye.icosphere()
    I3 = np.eye(3)
    sc = corridor()
    A = sc.arrays()
    rows = []
    for p in ACCURACY_POSES:
        fine = render_fine(eye, A, p, I3, n_grid=n_grid)
        inner = footprint_class(eye, A, p, I3)
        for method in ("rings", "stripe"):
            e = np.abs(Renderer.of(eye, sc, method=method).render(p, I3) - fine) / 0.5 * 100
            rows.append({"pose_mm": p, "method": method, "all_pct": e.max(), "one_surface_pct": e[inner].max(),
                         "edge_or_horizon_pct": e[~inner].max(), "n_edge_or_horizon": int((~inner).sum())})
            print(json.dumps(rows[-1]))
    eq = np.nonzero(np.abs(eye.directions_E[:, 2]) < 1e-9)[0]
    az = np.arctan2(eye.directions_E[eq, 1], eye.directions_E[eq, 0])
    drho = math.radians(eye.acceptance_deg)
    for n in (6, 12, 18, 24, 36):
        v = Renderer.of(eye, arena(radius_mm=200.0, n_cycles=n)).render((0, 0, 100.0), I3)[eq]
        lam = 2 * math.pi / n
        expect = 0.5 + 0.5 * math.exp(-math.pi**2 * drho**2 / (4 * math.log(2) * lam**2)) * np.cos(n * az)
        print(json.dumps({"closed_form_lambda_deg": round(math.degrees(lam), 2),
                          "max_err_pct": float(np.max(np.abs(v - expect)) / 0.5 * 100)}))
    return rows


#: poses (mm) of docs/vision.md's accuracy table of the default renderer
DEFAULT_POSES = ((0, 0, 5), (0, 0, 20), (0, 0, 50), (0, 0, 200), (0, 40, 10), (0, -45, 100), (0, -47, 30),
                 (0, -48, 30), (3, 20, 3), (3, 20, 2))


def default_accuracy(every=3, n_worst=4):
    """The default renderer (the tables) against render_fine in the default corridor and the closed loop's:
    every 3rd receptor against the 201 grid, then the n_worst worst of those against the 601 grid
    (% of the texture amplitude). Fills the tables in a private cache (several minutes)."""
    import tempfile

    from guf.vision.filters import corridor_for_vision

    os.environ["GUF_CACHE_DIR"] = tempfile.mkdtemp(prefix="guf_bench_eye_acc_")
    eye = Eye.icosphere()
    I3 = np.eye(3)
    sel = np.arange(0, eye.n_receptors, every)
    rows = []
    for name, sc in (("corridor", corridor()), ("closed_loop_corridor", corridor_for_vision())):
        r = Renderer.of(eye, sc)
        for p in DEFAULT_POSES:
            v = r.render(p, I3)
            e = np.abs(v[sel] - render_fine(eye, sc.arrays(), p, I3, sel, n_grid=201)) / 0.5 * 100
            worst = sel[np.argsort(-e)[:n_worst]]
            e6 = np.abs(v[worst] - render_fine(eye, sc.arrays(), p, I3, worst, n_grid=601)) / 0.5 * 100
            rows.append({"scene": name, "pose_mm": p, "vs_201_pct": float(e.max()), "worst_vs_601_pct": float(e6.max()),
                         "worst_receptors": [int(k) for k in worst]})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main(n_frames=4000):
    import tempfile

    os.environ["GUF_CACHE_DIR"] = tempfile.mkdtemp(prefix="guf_bench_eye_")
    eye = Eye.icosphere()
    sc = corridor()
    rng = np.random.default_rng(0)
    # the default renderer: fill the table for the flight's region (one thread), then time the frames
    r = Renderer.of(eye, sc, workers=1)
    t0 = time.perf_counter()
    n_nodes = r.table.fill((45.0, 55.0), (-1.0, 1.0))
    fill_s = time.perf_counter() - t0
    P = np.c_[np.linspace(0.0, 1000.0, n_frames), rng.uniform(-1, 1, n_frames), rng.uniform(45, 55, n_frames)]
    I3 = np.eye(3)
    o = np.empty(eye.n_receptors)
    r.render(P[0], I3, check=False, out=o)

    def table():
        for i in range(n_frames):
            r.render(P[i], I3, check=False, out=o)

    best_t = min(_t(table) for _ in range(3)) / n_frames
    assert r.table.built == n_nodes  # every frame was served by the table (no node added while timing)
    # the fast approximate rules, compiled loops over many frames
    rr = Renderer.of(eye, sc, method="rings")
    R = np.tile(I3, (n_frames, 1, 1))
    out = np.empty((n_frames, eye.n_receptors))
    (D, W, s2), scr = rr.rings.ring_args()
    render_frames_kernel(D, W, s2, R[:2], P[:2], *scr, out[:2])
    best_k = min(_t(lambda: render_frames_kernel(D, W, s2, R, P, *scr, out)) for _ in range(3)) / n_frames
    rs = Renderer.of(eye, sc, method="stripe")
    sargs = rs.rings.stripe_args()
    render_stripe_frames_kernel(eye.directions_E, R[:2], P[:2], *sargs, out[:2])
    n_s = n_frames // 8
    best_s = min(_t(lambda: render_stripe_frames_kernel(eye.directions_E, R[:n_s], P[:n_s], *sargs, out[:n_s]))
                 for _ in range(3)) / n_s
    soft = Renderer.of(eye, sc, method="soft")
    soft.render(P[0], I3, check=False)
    best_soft = min(_t(lambda: soft.render(P[1], I3, check=False)) for _ in range(3))
    rec = {"benchmark": "eye_render", "scene": "corridor", "receptors": eye.n_receptors,
           "threads": int(os.environ["NUMBA_NUM_THREADS"]),
           "frames_per_s_default_table": 1.0 / best_t,
           "table_nodes_filled": n_nodes, "table_fill_s_per_node_one_thread": fill_s / max(n_nodes, 1),
           "frames_per_s_soft_no_table": 1.0 / best_soft,
           "frames_per_s_rings_compiled": 1.0 / best_k, "samples_per_receptor_rings": int(W.size),
           "frames_per_s_stripe_compiled": 1.0 / best_s,
           "target_frames_per_s": 5000}
    print(json.dumps(rec))
    return rec


def _t(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    if "--accuracy" in sys.argv[1:]:
        accuracy()
    elif "--default-accuracy" in sys.argv[1:]:
        default_accuracy()
    else:
        main()
