"""Cost of the blade-element model: one evaluation per strip, and one wingbeat-averaged force.

Compiled (numba) kernels against the plain numpy references, in one process,
on one core (NUMBA_NUM_THREADS=1). Prints a JSON record.

    python benchmarks/bench_aero.py
"""

import json
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np  # noqa: E402

from guf.plant.aero import Strips, wing_strip_forces_reference, wing_wrench  # noqa: E402
from guf.plant.kinematics import WingCommand, wing_poses_at  # noqa: E402
from guf.plant.model import FlyModel, averaged_wrench, averaged_wrench_reference  # noqa: E402
from numba import njit  # noqa: E402


@njit
def _loop(n, R, w, dw, hinge, v, om, r, c, dr, rho, coef_id, c_rot, added_mass, axis_frac, F, M):
    s = 0.0
    for i in range(n):
        v[0] = 0.2 + 1e-12 * i
        wing_wrench(R, w, dw, hinge, v, om, r, c, dr, rho, coef_id, c_rot, added_mass, axis_frac, F, M)
        s += F[0, 2]
    return s


def best_of(fn, repeat=5, number=1):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def main():
    m = FlyModel()
    a = m.arrays
    cmd = WingCommand.from_edge(220.0, 0.0)
    P = wing_poses_at(m.kinematics, 0.3, cmd)
    v = np.array([0.2, 0.0, 0.05])
    om = np.zeros(3)
    F = np.zeros((2, 3))
    M = np.zeros((2, 3))
    args = (P.R_BW, P.omega_B, P.domega_B, a.hinge, v, om, a.r, a.c, a.dr, a.rho, a.coef_id, a.c_rot, a.added_mass,
            a.axis_frac, F, M)
    wing_wrench(*args)
    n_strip = 2 * a.r.size
    t_call = best_of(lambda: wing_wrench(*args), number=20000)  # from Python, with dispatch
    _loop(10, *args)
    t_kernel = best_of(lambda: _loop(100000, *args)) / 100000  # inside compiled code
    strips = Strips.of(m.morphology.wing, m.aero.n_strips)
    t_ref = best_of(lambda: wing_strip_forces_reference(P.R_BW, P.omega_B, P.domega_B, a.hinge, v, om, strips, a.rho,
                                                        m.aero), number=200)
    averaged_wrench(m, cmd)
    t_avg = best_of(lambda: averaged_wrench(m, cmd, v_W=(0.25, 0, 0), theta=0.2), number=200)
    t_avg_ref = best_of(lambda: averaged_wrench_reference(m, cmd, v_W=(0.25, 0, 0), theta=0.2), repeat=3)
    rec = {
        "benchmark": "aero",
        "n_strips_per_wing": int(a.r.size),
        "n_phase": 200,
        "blade_element_us_per_strip_compiled": t_kernel / n_strip * 1e6,
        "wing_wrench_us_per_call_from_python": t_call * 1e6,
        "blade_element_us_per_strip_reference": t_ref / n_strip * 1e6,
        "blade_element_speedup": t_ref / t_kernel,
        "averaged_wrench_ms_compiled": t_avg * 1e3,
        "averaged_wrench_ms_reference": t_avg_ref * 1e3,
        "averaged_wrench_speedup": t_avg_ref / t_avg,
        "python": sys.version.split()[0],
    }
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
