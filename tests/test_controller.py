"""The nested controller (issue 5): design, margins, discretisation, closed loops."""

import json
import math
import warnings

import control as ct
import numpy as np
import pytest

from guf.design.averaged import LongitudinalModel
from guf.loop.api import run_averaged, run_full, run_linear
from guf.loop.metrics import step_summary
from guf.loop.reference import StepReference
from guf.design.controller import (analysis, design_from_model, discretise, max_phase_margin_gain, paper_preset,
                        upper_phase_margin)
from guf.plant.flyplant import FlyPlant, initial_state

warnings.filterwarnings("ignore", message="Badly conditioned filter coefficients")


@pytest.fixture(scope="module")
def lm():
    return LongitudinalModel()


@pytest.fixture(scope="module")
def guf(lm):
    return design_from_model(lm)


def test_paper_preset_reproduces_the_papers_loops():
    """Outside authority: REFERENCE.md's independent check of the paper's design."""
    P = paper_preset()
    a = analysis(P)
    pitch = np.array([complex(*p) for p in a["pitch_closed_loop_poles"]])
    ref = np.array([-0.094 + 0.135j, -0.094 - 0.135j, -0.0133, -0.0085 + 0.0203j, -0.0085 - 0.0203j])
    np.testing.assert_allclose(np.sort_complex(pitch), np.sort_complex(ref), atol=1e-3)
    assert a["pitch_loop"]["delay_margin_ms"] == pytest.approx(7.0, abs=0.1)
    assert a["pitch_loop"]["gain_may_fall_by"] == pytest.approx(2.6, abs=0.05)
    # with C_x = 0.01/s outside (altitude loop open, as REFERENCE.md computed it)
    from dataclasses import replace

    P0 = replace(P, kz=0.0)
    ev = np.sort_complex(np.linalg.eigvals(P0.closed_loop_A()))
    ref6 = np.array([-0.0948 + 0.1352j, -0.0948 - 0.1352j, -0.0133, -0.0070 + 0.0225j, -0.0070 - 0.0225j, -0.00215])
    np.testing.assert_allclose(ev, np.sort_complex(ref6), atol=2e-4)
    a0 = analysis(P0)
    assert a0["step"]["rise_time_ms"] == pytest.approx(937, abs=5)
    assert a0["step"]["settling_time_ms"] == pytest.approx(1738, abs=10)
    assert a0["step"]["overshoot_percent"] < 0.5
    assert a0["speed_loop"]["delay_margin_ms"] == pytest.approx(656, rel=0.01)


def test_closed_loop_poles_against_python_control_interconnect(guf):
    """Our hand-assembled closed loop against python-control's own interconnection of the same blocks."""
    plant = ct.ss(guf.lin.A, guf.lin.B, np.eye(4), np.zeros((4, 2)), inputs=["phi", "f"],
                  outputs=["xd", "zd", "th", "thd"], name="plant")
    ctrl = guf.controller_ss()
    neg_x = ct.ss([], [], [], [[1.0, -1.0]], inputs=["r", "xd"], outputs="e_x", name="nx")
    neg_t = ct.ss([], [], [], [[-1.0]], inputs="th", outputs="e_theta0", name="nt")
    pass_z = ct.ss([], [], [], [[1.0]], inputs="zd", outputs="z_dot", name="pz")
    fb = ct.ss([], [], [], np.eye(2), inputs=["phi_fb", "f_fb"], outputs=["phi", "f"], name="fb")
    cl = ct.interconnect([plant, ctrl, neg_x, neg_t, pass_z, fb], inputs=["r"], outputs=["xd"])
    ours = np.sort_complex(np.linalg.eigvals(guf.closed_loop_A()))
    theirs = np.sort_complex(cl.poles())
    np.testing.assert_allclose(ours, theirs, atol=1e-10)
    assert np.all(ours.real < 0)


def test_lead_gain_maximises_the_phase_margin(guf):
    H = guf.lin.H_v_theta()
    base = ct.tf([1.0, 0.01], [1.0, 0.2]) * H
    pm = upper_phase_margin(base * guf.K)
    for k in (0.9, 1.1):
        assert upper_phase_margin(base * (guf.K * k)) < pm
    assert 30.0 < pm < 90.0


def test_margins_of_every_loop(guf):
    a = analysis(guf, dt=1.0)
    for k in ("pitch_loop", "pitch_loop_all_closed", "speed_loop", "altitude_loop"):
        m = a[k]
        assert m["closed_loop_stable"]
        assert m["delay_margin_ms"] is not None and m["delay_margin_ms"] > 0
        assert m["delay_margin_after_sampling_ms"] == pytest.approx(m["delay_margin_ms"] - 0.5)
    # the pitch loop is conditionally stable: two gain crossovers, the lower with negative phase margin
    pl = a["pitch_loop"]
    assert len(pl["gain_crossovers_rad_ms"]) == 2 and pl["phase_margins_deg"][0] < 0 < pl["phase_margins_deg"][1]
    assert pl["gain_may_fall_by"] > 1.2
    assert 5.0 < pl["delay_margin_ms"] < 20.0
    assert a["speed_loop"]["delay_margin_ms"] > 100.0


def test_discretisation_converges_to_continuous(guf):
    """The discrete controller's step response approaches the continuous one as the step shrinks."""
    c = guf.controller_ss()
    T = 50.0
    errs = []
    for dt in (1.0, 0.25):
        d = discretise(guf, dt)
        t = np.arange(0.0, T, dt)
        yd = np.asarray(ct.step_response(d, t).outputs)[0, 1]  # phi_fb response to e_theta0
        yc = np.asarray(ct.step_response(c, t).outputs)[0, 1]
        errs.append(np.max(np.abs(yd - yc)))
    # a sampled step is not band-limited, so the error falls about linearly with the step (3.7x for 4x here)
    assert errs[1] < errs[0] / 3
    with pytest.raises(ValueError, match="positive"):
        discretise(guf, 0.0)


@pytest.mark.parametrize("speed", [0.1, 0.25, 0.4])
def test_full_flapping_model_holds_set_points(guf, speed):
    """Issue 5: steady state within 5 % of the set point, |z_dot| <= 0.05 m/s, in the plane."""
    phi0, f0, th0 = guf.feedforward(0.0)
    ref = StepReference(speed, 500.0, 0.0, 300.0)
    r = run_full(guf, FlyPlant(longitudinal=True), ref, 3500.0,
                 state=initial_state(velocity_m_s=(0.02, 0.0, 0.01), pitch=th0))
    s = step_summary(r, ref, 1.0 / f0, window_ms=500.0)
    assert r.status == "ok"
    assert abs(s["steady_state_error_m_s"]) <= 0.05 * speed
    assert s["max_abs_z_dot_m_s"] <= 0.05
    assert s["saturated_fraction"] == 0.0


def test_six_dof_closed_loop(guf):
    phi0, f0, th0 = guf.feedforward(0.0)
    ref = StepReference(0.25, 200.0, 0.0, 300.0)
    r = run_full(guf, FlyPlant(longitudinal=False), ref, 1500.0, state=initial_state(pitch=th0))
    assert r.status == "ok"
    assert np.max(np.abs(r.position[:, 1])) < 1e-9  # symmetric flapping: no lateral motion


def test_three_models_agree_on_the_step(guf, lm):
    ref = StepReference(0.25, 200.0, 0.0, 300.0)
    lin = run_linear(guf, ref, 2500.0)
    avg = run_averaged(guf, lm, ref, 2500.0)
    # the stroke-averaged model follows its own linearisation to within 10 % of the step
    assert np.max(np.abs(lin.state[:, 0] - avg.state[:, 0])) < 0.025
    assert abs(avg.state[-1, 0] - 0.25) < 0.005


def test_delay_margin_in_simulation_brackets_the_prediction(guf, lm):
    """Stable with 90 % of the predicted delay on the pitch rate, unstable with 115 % (stroke-averaged model)."""
    from guf.experiments.studies.controller import TS_DELAY

    pred = analysis(guf)["pitch_loop_all_closed"]["delay_margin_ms"] - TS_DELAY / 2
    ref = StepReference(0.25, 0.0, 0.25, 0.0)
    phi, f, th = guf.feedforward(0.25)
    x0 = np.array([0.25, 0.0, th + 0.02, 0.0])

    def peak_growth(delay_ms):
        r = run_averaged(guf, lm, ref, 2000.0, Ts=TS_DELAY, x0=x0, rate_delay=int(round(delay_ms / TS_DELAY)))
        if r.status != "ok":
            return math.inf
        e = r.state[:, 2] - r.state[-1, 2]
        m = e.size // 2
        return np.max(np.abs(e[m:])) / np.max(np.abs(e[:m]))

    assert peak_growth(0.9 * pred) < 1.0
    assert peak_growth(1.15 * pred) > 1.0


@pytest.mark.slow
def test_measured_delay_margin_matches_prediction(guf, lm):
    from guf.experiments.studies.controller import TS_DELAY, delay_runs

    pred = analysis(guf)["pitch_loop_all_closed"]["delay_margin_ms"] - TS_DELAY / 2
    res = delay_runs(guf, lm)
    assert res["stroke_averaged_model"]["delay_margin_ms"] == pytest.approx(pred, rel=0.05)
    assert res["full_model"]["delay_margin_ms"] >= 0.9 * pred


def test_cli_design_and_run_step(tmp_path, capsys):
    import xarray as xr

    from guf.cli import main

    with pytest.raises(SystemExit) as e:
        main(["design", "--json"])
    assert e.value.code == 0
    d = json.loads(capsys.readouterr().out)
    assert {"pitch_loop", "speed_loop", "altitude_loop", "closed_loop_poles", "design"} <= set(d)
    with pytest.raises(SystemExit) as e:
        main(["run", "step", "--sensors", "ideal", "--duration-ms", "1500", "--step-at-ms", "300", "--settle-ms", "1000",
              "--out", str(tmp_path), "--no-progress"])
    assert e.value.code == 0
    for f in ("results.nc", "fig8.png", "fig9.png", "comparison.png", "summary.json"):
        assert (tmp_path / f).stat().st_size > 1000
    s = json.loads((tmp_path / "summary.json").read_text())
    for model in ("full_model", "linear_model", "averaged_model"):
        for k in ("rise_time_ms", "settling_time_ms", "steady_state_error_m_s", "max_abs_z_dot_m_s",
                  "theta_range_deg", "f_range_hz", "phi_range_deg"):
            assert k in s["step"][model]
    ds = xr.open_dataset(tmp_path / "results.nc")
    assert ds["x_dot"].attrs["units"] == "m/s" and "design" in ds.attrs
    ds.close()
    with pytest.raises(SystemExit) as e:
        main(["run", "step", "--speed-m-s", "0.9", "--out", str(tmp_path)])
    assert e.value.code == 2


@pytest.mark.slow
@pytest.mark.representative
def test_cli_run_paper_with_vision(tmp_path):
    """The paper's experiment with the eye in the loop (shortened): files, report and a sane flight."""
    from guf.cli import main

    with pytest.raises(SystemExit) as e:
        main(["run", "paper", "--duration-ms", "2000", "--settle-ms", "1500", "--out", str(tmp_path),
              "--no-progress"])
    assert e.value.code == 0
    for f in ("results.nc", "fig8.png", "fig9.png", "summary.json", "report.md"):
        assert (tmp_path / f).stat().st_size > 500
    s = json.loads((tmp_path / "summary.json").read_text())
    import xarray as xr

    with xr.open_dataset(tmp_path / "results.nc") as ds:
        assert ds.attrs["sensors"] == "vision"
    assert s["max_abs_z_dot_m_s"] < 0.05 and s["status"] == "ok"
    assert "| visual estimate after 1500 ms |" in (tmp_path / "report.md").read_text()


def test_compiled_loop_equals_the_readable_loop(guf):
    """The compiled loop and the readable loop are the same loop, on every option: both discretisations and
    presets, the haltere delay, a piecewise reference, 6 DOF, rk2, another control step, and the two comparison
    models (1e-11; they call the same compiled block steps, so they agree bit for bit)."""
    from guf.loop.reference import PiecewiseReference

    phi0, f0, th0 = guf.feedforward(0.0)
    mk = lambda v=(0.02, 0, 0.01): initial_state(position_mm=(0, 0, 60.0), pitch=th0, velocity_m_s=v)  # noqa: E731
    cases = [
        dict(plant=FlyPlant(longitudinal=True)),
        dict(plant=FlyPlant(longitudinal=True), rate_delay=4, method="zoh"),
        dict(plant=FlyPlant(longitudinal=False), v=(0.02, 0.01, 0.01)),
        dict(plant=FlyPlant(longitudinal=True, method="rk2"), Ts=2.0, ref=PiecewiseReference((0, 60, 120), (0, .2, .1))),
        dict(plant=FlyPlant(longitudinal=True), design=paper_preset(), method="foh"),
    ]
    for c in cases:
        ref = c.get("ref", StepReference(0.25, 50.0, 0.0, 300.0))
        d = c.get("design", guf)
        kw = dict(Ts=c.get("Ts", 1.0), method=c.get("method", "tustin"), rate_delay=c.get("rate_delay", 0))
        a = run_full(d, c["plant"], ref, 150.0, state=mk(c.get("v", (0.02, 0, 0.01))), compiled=False, **kw)
        b = run_full(d, c["plant"], ref, 150.0, state=mk(c.get("v", (0.02, 0, 0.01))), compiled=True, **kw)
        assert a.t.size == b.t.size == round(150.0 / kw["Ts"]) and a.status == b.status == "ok"
        for name in ("t", "state", "estimate", "command", "x_des", "position", "saturated"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-11)
    lm = LongitudinalModel()
    for run in (lambda **k: run_linear(guf, StepReference(0.25, 50.0, 0.0, 300.0), 400.0, **k),
                lambda **k: run_averaged(guf, lm, StepReference(0.25, 50.0, 0.0, 300.0), 400.0, **k)):
        a, b = run(compiled=False, rate_delay=3), run(compiled=True, rate_delay=3)
        for name in ("t", "state", "estimate", "command", "x_des"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-11)
