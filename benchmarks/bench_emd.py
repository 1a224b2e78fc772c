"""EMD array speed: updates per second of 1920 Hassenstein-Reichardt detectors on 642 receptors.

One update = every detector stepped once (the delay filters of all receptors
and the 1920 correlations). Measured inside compiled code and through the
Python EMDArray.step, one core. Prints one JSON record.

    python benchmarks/bench_emd.py
"""

import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from guf.vision.emd import EMDArray, emd_step, lowpass_coefficients  # noqa: E402


@njit
def _loop(n, frames, pairs, a, b0, b1, dA, out):
    s = 0.0
    x_old = frames[0]
    for i in range(n):
        x = frames[i % frames.shape[0]]
        emd_step(x, x_old, dA, pairs, a, b0, b1, out)
        x_old = x
        s += out[0]
    return s


def main():
    rng = np.random.default_rng(0)
    n_rec, n_pairs = 642, 1920
    pairs = np.stack([rng.integers(0, n_rec, n_pairs), rng.integers(0, n_rec, n_pairs)], axis=1).astype(np.int64)
    frames = rng.random((64, n_rec))
    a, b0, b1 = lowpass_coefficients(35.0, 5.0)
    dA = frames[0].copy()
    out = np.zeros(n_pairs)
    _loop(10, frames, pairs, a, b0, b1, dA, out)
    n = 200000
    t0 = time.perf_counter()
    _loop(n, frames, pairs, a, b0, b1, dA, out)
    t_compiled = (time.perf_counter() - t0) / n
    emd = EMDArray(pairs, 5.0)
    for f in frames[:3]:
        emd.step(f)
    m = 20000
    t0 = time.perf_counter()
    for i in range(m):
        emd.step(frames[i % 64])
    t_py = (time.perf_counter() - t0) / m
    print(json.dumps({"benchmark": "emd", "receptors": n_rec, "detectors": n_pairs,
                      "updates_per_s_compiled": 1.0 / t_compiled, "updates_per_s_python": 1.0 / t_py,
                      "detector_updates_per_s_compiled": n_pairs / t_compiled}, indent=2))


if __name__ == "__main__":
    main()
