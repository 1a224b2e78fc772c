"""Receptor frames per second: the 642-facet eye in the default corridor, one core.

Measured inside compiled code (many frames in one kernel call) and from Python (Renderer.render per
frame, pose check off). Prints one JSON record.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_eye.py
"""

import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np  # noqa: E402

from guf.vision.eye import Eye  # noqa: E402
from guf.vision.render import Renderer, render_frames_kernel  # noqa: E402
from guf.vision.scene import corridor  # noqa: E402


def main(n_frames=2000):
    eye = Eye.icosphere()
    r = Renderer.of(eye, corridor())
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-50, 50, n_frames), rng.uniform(-30, 30, n_frames), rng.uniform(10, 90, n_frames)]
    R = np.tile(np.eye(3), (n_frames, 1, 1))
    out = np.empty((n_frames, eye.n_receptors))
    (D, W, s2), sc = r._args()
    render_frames_kernel(D, W, s2, R[:2], P[:2], *sc, out[:2])
    best_k = min(_t(lambda: render_frames_kernel(D, W, s2, R, P, *sc, out)) for _ in range(3)) / n_frames
    r.render(P[0], R[0], check=False)
    o = np.empty(eye.n_receptors)

    def py():
        for i in range(n_frames):
            r.render(P[i], R[i], check=False, out=o)

    best_p = min(_t(py) for _ in range(3)) / n_frames
    rec = {"benchmark": "eye_render", "scene": "corridor", "receptors": eye.n_receptors,
           "samples_per_receptor": int(W.size), "threads": int(os.environ["NUMBA_NUM_THREADS"]),
           "frames_per_s_compiled": 1.0 / best_k, "frames_per_s_python": 1.0 / best_p,
           "target_frames_per_s": 5000}
    print(json.dumps(rec))
    return rec


def _t(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
