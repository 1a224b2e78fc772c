"""The learned-beside-designed comparison (guf.learn.compare, docs/learning.md) against independent authorities:
the designed controller flown through the environment equals guf's own closed loop (guf.loop.api.run_full);
its loops' closed-loop poles equal the design's; the learned policy's linear gain is its own finite difference."""

import math

import numpy as np
import pytest

from gymnasium.utils import seeding

from guf.learn.ars import LinearPolicy
from guf.learn.batch import FlyBatch
from guf.learn.compare import AUG_STATES, Designed, augmented_plant, designed_gain_system, fly, learned_gain
from guf.learn.config import task_config, with_overrides


def test_designed_controller_in_the_env_flies_as_gufs_own_closed_loop():
    """Same plant, start, set points and controller at 1 ms: the environment's episode and run_full's agree to
    the haltere's integration error (the loop's pitch estimate is the integrated rate, the env's the true
    pitch): within 0.01 deg and 1e-4 m/s over a set-point step."""
    from guf.experiments.run import design_of
    from guf.loop.api import run_full
    from guf.loop.reference import PiecewiseReference
    from guf.plant.flyplant import FlyPlant, PlantState

    cfg = with_overrides(task_config("guf/SpeedTrackingPlanar-v0"),
                         {"task.control": "fixed", "task.control_rate_hz": 1000.0, "task.duration_ms": 300.0})
    seed = 2_000_001
    r = fly(cfg, Designed(1), [seed])
    b = FlyBatch(cfg, 1, threads=1)
    b.reset(0, seeding.np_random(seed)[0])
    sp, hold = b.setpoints[0], cfg.task.speed.hold_ms
    times, speeds = [0.0], [sp[0]]
    for k in range(1, sp.size):
        times += [k * hold - 1e-6, k * hold]
        speeds += [sp[k - 1], sp[k]]
    res = run_full(design_of("guf"), FlyPlant(longitudinal=True, ramp=False, max_tilt_deg=180.0),
                   PiecewiseReference(tuple(times), tuple(speeds)), 300.0, Ts=1.0, state=PlantState(b.Y[0].copy()))
    st = np.asarray(res.state)
    t_env = r["t"][0]
    n = min(st.shape[0], np.isfinite(t_env).sum() - 1)
    np.testing.assert_allclose(t_env[:n], np.asarray(res.t)[:n], atol=1e-9)
    assert np.max(np.abs(np.degrees(r["pitch"][0][:n] - st[:n, 2]))) < 0.01
    assert np.max(np.abs(r["x_dot"][0][:n] - st[:n, 0])) < 1e-4
    assert np.ptp(np.degrees(st[:n, 2])) > 10.0  # a real manoeuvre, not a fly at rest


def test_designed_loop_poles_are_the_designs():
    from guf.experiments.run import design_of

    d = design_of("guf")
    A, B = augmented_plant(d.lin)
    Ac, Bc, Cc, Dc = designed_gain_system(d)
    assert not np.any(Dc[:, :2]) and not np.any(Bc[:, :2])  # blind to position
    A, B, Bc, Dc = A[2:, 2:], B[2:], Bc[:, 2:], Dc[:, 2:]
    Acl = np.vstack([np.hstack([A + B @ Dc, B @ Cc]), np.hstack([Bc, Ac])])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Acl)),
                               np.sort_complex(np.linalg.eigvals(d.closed_loop_A())), rtol=1e-9)


def test_learned_gain_is_the_policys_own_derivative():
    b = FlyBatch(task_config("guf/HoverPlanar-v0"), 1, threads=1)
    rng = np.random.default_rng(2)
    p = LinearPolicy.zero(b)
    p.W = rng.normal(size=p.W.shape)
    p.std = rng.uniform(0.5, 2.0, size=p.std.shape)
    K = learned_gain(p)
    b.reset(0, rng)
    base_obs = b.observe(np.array([0]))[0]
    a0 = p(base_obs)
    y0 = b.Y[0].copy()
    # perturb each state of AUG_STATES in the plant state, read the observation again, compare
    from guf.learn.batch import _quat_from_euler
    from guf.plant.flyplant import euler_zyx

    for j, name in enumerate(AUG_STATES):
        h = 1e-6
        y = y0.copy()
        if name in ("x", "z"):
            y[{"x": 0, "z": 2}[name]] += h
        elif name in ("x_dot", "z_dot"):
            y[{"x_dot": 7, "z_dot": 9}[name]] += h
        elif name == "theta":
            e = euler_zyx(y[3:7])
            y[3:7] = _quat_from_euler(np.array([e[0]]), np.array([e[1] + h]), np.array([e[2]]))[0]
        else:
            y[11] += h
        b.Y[0] = y
        a1 = p(b.observe(np.array([0]))[0])
        du = np.array([math.radians(a1[1] - a0[1]), (a1[0] - a0[0]) * 1e-3]) / h
        np.testing.assert_allclose(du, K[:, j], rtol=1e-5, atol=1e-9 * (1 + np.abs(K[:, j]).max()))
