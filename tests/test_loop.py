"""The closed loop's shape (guf.loop): named signals, snapshots that run on bit for bit, pluggable controllers
(a user's PID, a user's state space and transfer function), and the readable and compiled loops on vision."""

import numpy as np
import pytest

from guf.experiments import config as C
from guf.experiments import run as R
from guf.loop.api import run_full, run_linear
from guf.loop.controller import LinearController
from guf.loop.reference import StepReference
from guf.loop.run import simulate
from guf.loop.signals import LOG, LOG_SIZE, L_F, L_PLANT, L_THETAHAT, L_XDES, Y, Y_Q, Y_VX
from guf.loop.system import Loop, copy_state
from guf.plant.flyplant import FlyPlant, initial_state


@pytest.fixture(scope="module")
def design():
    return R.design_of("guf")


def start(design, v=(0.02, 0.0, 0.01)):
    return initial_state(position_mm=(0, 0, 60.0), pitch=design.feedforward(0.0)[2], velocity_m_s=v)


def test_signal_names_are_the_positions():
    """The named slices and the compiled code's constants describe one layout."""
    assert LOG.size == LOG_SIZE == sum(s.size for s in LOG.signals)
    starts = [s.start for s in LOG.signals]
    assert starts == sorted(starts) and starts[0] == 0
    assert (LOG.plant.start, LOG.theta_hat.start, LOG.f.start, LOG.x_des.start) == (L_PLANT, L_THETAHAT, L_F, L_XDES)
    assert Y.velocity == slice(7, 10) and Y.omega == slice(10, 13) and (Y_VX, Y_Q) == (7, 11)
    log = np.arange(3 * LOG_SIZE, dtype=float).reshape(3, LOG_SIZE)
    assert np.array_equal(LOG.column(log, "plant"), log[:, L_PLANT:L_PLANT + 13])


@pytest.mark.parametrize("compiled", [True, False])
def test_snapshot_restores_and_runs_on_bit_for_bit(design, compiled):
    """A run of 300 ms equals 120 ms, a snapshot, and 180 ms more from a copy of the snapshot, bit for bit;
    running on from the snapshot twice gives the same result (it is not changed by being run from)."""
    plant = FlyPlant(longitudinal=True)
    loop = Loop(StepReference(0.25, 50.0, 0.0, 300.0), LinearController.from_design(design, 1.0), plant, Ts=1.0,
                haltere_delay_steps=2)
    s0 = loop.initial_state(start(design))
    whole = simulate(loop, 300.0, s0, compiled=compiled)
    first = simulate(loop, 120.0, s0, compiled=compiled)
    snap = copy_state(first.final_state)
    rest = simulate(loop, 180.0, snap, compiled=compiled)
    again = simulate(loop, 180.0, snap, compiled=compiled)
    joined = np.vstack([first.log, rest.log])
    assert np.array_equal(joined, whole.log) and np.array_equal(rest.log, again.log)
    assert np.array_equal(rest.final_state.plant.y, whole.final_state.plant.y)


def test_snapshot_of_a_vision_loop(design):
    """With the eye in the loop the snapshot carries the EMDs' and the vision step's state too."""
    cfg = C.validate({"duration_ms": 60.0, "analysis": {"settle_ms": 30.0, "compare_models": False},
                      "reference": {"step_at_ms": 0.0}})
    b = R.build(cfg)
    whole = simulate(b.loop, 60.0, b.state)
    first = simulate(b.loop, 23.0, b.state)  # stops between two vision frames
    rest = simulate(b.loop, 37.0, copy_state(first.final_state), compiled=False)
    assert np.array_equal(np.vstack([first.log, rest.log]), whole.log)


def test_compiled_and_readable_loops_agree_on_vision(design):
    cfg = C.validate({"duration_ms": 40.0, "analysis": {"settle_ms": 20.0, "compare_models": False},
                      "reference": {"step_at_ms": 0.0}, "sensors": {"forward_lowpass_ms": 50.0}})
    b = R.build(cfg)
    a = simulate(b.loop, 40.0, b.state, compiled=True)
    c = simulate(R.build(cfg).loop, 40.0, b.state, compiled=False)
    np.testing.assert_allclose(c.log, a.log, rtol=0, atol=1e-11)
    assert a.extra["sensors"] == "vision" and np.ptp(a.estimate[:, 0]) > 0


class PID:
    """A user's controller in a few lines: a PI speed loop sets the pitch reference, a PD pitch loop acts
    along the design's input direction d, and the altitude rate feeds the frequency (the paper's structure,
    with the lead compensator replaced by its low-frequency approximation K z/p + (K/p) s)."""

    def __init__(self, design, kp, kd, Ts):
        self.params = (design, kp, kd, Ts)

    def initial_state(self):
        return (0.0, None)

    def update(self, params, state, inputs):
        d, kp, kd, Ts = params
        x_des, x_hat, z_hat, theta_hat = inputs
        phi_ff, f_ff, th_ff = d.feedforward(x_des)
        integral, previous = state
        integral += (x_des - x_hat) * Ts
        e = th_ff + d.ki * integral - theta_hat
        v = kp * e + (0.0 if previous is None else kd * (e - previous) / Ts)
        return (integral, e), (phi_ff + d.d[0] * v, f_ff + d.d[1] * v - d.kz * z_hat, phi_ff, f_ff, th_ff)


def test_a_user_written_pid_flies_the_flapping_fly(design):
    """The readable loop flies any controller of the protocol: the PID holds the full flapping model through
    the paper's step (0 -> 0.25 m/s); over the last 500 ms of 3000 the speed is within 0.01 m/s of the set
    point (measured 0.0003) and the pitch stays inside the paper's Fig. 8 axis (±20 deg)."""
    pid = PID(design, design.K * design.z / design.p, design.K / design.p, 1.0)
    r = run_full(design, FlyPlant(longitudinal=True), StepReference(0.25, 500.0, 0.0, 300.0), 3000.0,
                 state=start(design), controller=pid)
    assert r.status == "ok" and r.t.size == 3000
    assert abs(r.state[-500:, 0].mean() - 0.25) < 0.01
    assert np.all(np.abs(np.degrees(r.state[:, 2])) < 20.0)
    with pytest.raises(Exception, match="compiled loop flies a LinearController"):
        run_full(design, FlyPlant(longitudinal=True), StepReference(), 10.0, controller=pid, compiled=True)


def _ss_config(design, **extra):
    ss = design.controller_ss()
    mats = {k: np.asarray(getattr(ss, k)).tolist() for k in "ABCD"}
    return {"duration_ms": 400.0, "sensors": {"kind": "ideal"}, "reference": {"step_at_ms": 100.0},
            "analysis": {"settle_ms": 200.0}, "controller": {"kind": "state_space", **mats, **extra}}


def test_a_users_state_space_and_transfer_function_are_the_nested_controller(design):
    """The nested design's own controller, given as a user's continuous-time state space, flies exactly as
    the preset (1e-12; measured: identical); given as a 2 x 3 transfer-function matrix (another realisation of
    the same system, discretised by the same Tustin map), within 1e-9 m/s over 400 ms (measured 2.5e-16 m/s,
    3e-14 Hz)."""
    import control as ct

    base = {"duration_ms": 400.0, "sensors": {"kind": "ideal"}, "reference": {"step_at_ms": 100.0},
            "analysis": {"settle_ms": 200.0}}
    nested = R.run(C.validate(base)).dataset
    ss = R.run(C.validate(_ss_config(design))).dataset
    for v in ("x_dot", "theta", "phi", "f", "x_dot_linear_model", "theta_averaged_model"):
        np.testing.assert_allclose(ss[v].values, nested[v].values, rtol=0, atol=1e-12 * max(1, abs(nested[v]).max()))
    sys = design.controller_ss()
    num, den = [], []
    for i in range(2):
        num.append([])
        den.append([])
        for j in range(3):
            h = ct.ss2tf(sys[i, j])
            num[i].append(np.asarray(h.num[0][0], float).tolist())
            den[i].append(np.asarray(h.den[0][0], float).tolist())
    tf = R.run(C.validate({**base, "controller": {"kind": "transfer_function", "num": num, "den": den}})).dataset
    np.testing.assert_allclose(tf["x_dot"].values, nested["x_dot"].values, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tf["f"].values, nested["f"].values, rtol=0, atol=1e-6)  # Hz


def test_custom_gains_reach_the_loop(design):
    """kind = 'nested' with gains: the gains replace the preset's (here the paper's printed K and ki on guf's
    plant), the run differs from the preset's, and the same gains as the preset's give the same run."""
    base = {"duration_ms": 300.0, "sensors": {"kind": "ideal"}, "reference": {"step_at_ms": 50.0},
            "analysis": {"settle_ms": 100.0, "compare_models": False}}
    same = R.run(C.validate({**base, "controller": {"gains": {"K": design.K, "ki": design.ki}}})).dataset
    plain = R.run(C.validate(base)).dataset
    other = R.run(C.validate({**base, "controller": {"gains": {"K": 1.2, "ki": 0.01}}})).dataset
    assert np.array_equal(same["x_dot"].values, plain["x_dot"].values)
    assert np.abs(other["theta"].values - plain["theta"].values).max() > 1e-4


def _rows(n, quat=(1.0, 0.0, 0.0, 0.0), pos=(0.0, 0.0, 60.0), saturated=False):
    rows = np.zeros((n, LOG_SIZE))
    P = LOG.plant.start
    rows[:, P:P + 3] = pos
    rows[:, P + 3:P + 7] = quat
    rows[:, LOG.saturated.start] = 1.0 if saturated else 0.0
    return rows


def test_the_monitor_finds_the_first_loss_of_control():
    """Each limit of guf.loop.monitor alone, at the first period beyond it."""
    import math

    from guf.loop.monitor import Envelope, first_loss
    from guf.vision.scene import make_scene

    env = Envelope(90.0, 200.0, make_scene("corridor"))
    ok = _rows(10)
    assert first_loss(env, ok, 1.0, False)[0] == -1
    rows = _rows(10)
    a = math.radians(95.0)  # rolled 95 deg from the 6th period on
    rows[5:, LOG.plant.start + 3:LOG.plant.start + 7] = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
    i, why, _ = first_loss(env, rows, 1.0, False)
    assert i == 5 and "roll" in why
    rows = _rows(10)
    rows[7:, LOG.plant.start + 2] = -1.0  # below the floor
    i, why, _ = first_loss(env, rows, 1.0, False)
    assert i == 7 and "below the floor" in why
    rows = _rows(300, saturated=True)  # clipped from the start: beyond 200 ms at the 201st period
    i, why, clipped = first_loss(env, rows[:150], 1.0, False)
    assert i == -1 and clipped == 150.0
    i, why, _ = first_loss(env, rows[150:], 1.0, False, saturated_ms=clipped)
    assert i == 50 and "clipped" in why
    rows[100, LOG.saturated.start] = 0.0  # one break resets the count: 199 clipped periods follow it
    assert first_loss(env, rows, 1.0, False)[0] == -1


def test_a_roll_kick_in_6_dof_is_lost_control(tmp_path):
    """The 6-DOF roll-kick config (issue 15) tumbles the fly (it has no lateral control yet): the run stops,
    keeps what it computed, and ends lost_control with the time and the reason, exit 1."""
    import json
    import subprocess
    import sys

    cfg = tmp_path / "kick.toml"
    cfg.write_text('name = "kick"\nduration_ms = 1500.0\n[plant]\nsix_dof = true\ninitial_roll_rate_rad_ms = 0.001\n'
                   '[sensors]\nkind = "ideal"\n[analysis]\nsettle_ms = 1000.0\n')
    r = subprocess.run([sys.executable, "-m", "guf", "run", str(cfg), "--out", str(tmp_path / "o"), "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1 and "lost control at t = " in r.stderr and "Traceback" not in r.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["status"] == "lost_control" and s["lost_control"] == 1 and 100.0 < s["lost_control_at_ms"] < 1500.0
    import xarray as xr

    with xr.open_dataset(tmp_path / "o" / "results.nc") as ds:
        assert ds.attrs["status"] == "lost_control" and ds["time"].size < 1500 and int(ds["lost_control"]) == 1
