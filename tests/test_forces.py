"""Force report and hover trim of the full model (issue 2)."""

import math

import numpy as np
import pytest

from guf.plant.aero import Aero
from guf.errors import EnvelopeError
from guf.plant.forces import cached_hover_trim, force_report, hover_trim, hover_trim_key
from guf.plant.kinematics import WingCommand
from guf.plant.model import FlyModel, averaged_wrench
from guf.plant.morphology import Body, Morphology


@pytest.mark.parametrize("coefficients", ["fmech", "dickinson1999"])
def test_hover_trim_exists_and_balances(coefficients):
    model = FlyModel(aero=Aero(coefficients=coefficients))
    trim = hover_trim(model)
    assert trim.found, trim.message
    # issue 2: force residual <= 1 % of the weight (we reach round-off)
    assert np.linalg.norm(trim.force_residual_W) <= 0.01
    assert np.linalg.norm(trim.force_residual_W) <= 1e-8
    assert abs(trim.moment_residual[1]) <= 1e-8 * model.weight * 2.5
    # within the actuation limits, near the paper's hover feedforward (eq. 15: 220.9 Hz)
    assert 150.0 <= trim.frequency * 1e3 <= 260.0
    assert abs(trim.frequency * 1e3 - 220.9) < 15.0
    assert abs(math.degrees(trim.mean_stroke)) <= 20.0
    # independent check of the solution with twice the phase samples: the net force still vanishes.
    # fmech's coefficients are smooth, so the periodic average converges spectrally; the DLS fit jumps
    # at 90 deg (C_L = +-0.10), which leaves a first-order quadrature error of a few 1e-6 W at 200 phases.
    w = averaged_wrench(model, trim.command, theta=trim.pitch, n_phase=400)
    assert np.linalg.norm(w.force_net_W) / model.weight < (1e-9 if coefficients == "fmech" else 1e-5)
    # symmetric flapping: no side force, roll or yaw
    assert abs(w.force_net_W[1]) < 1e-12 * model.weight
    assert abs(w.moment_net_B[0]) + abs(w.moment_net_B[2]) < 1e-12 * model.weight * 2.5


def test_no_hover_trim_for_a_heavy_fly():
    heavy = FlyModel(morphology=Morphology(body=Body(mass=3 * 0.93148)))
    trim = hover_trim(heavy)
    assert not trim.found
    assert "no hover trim exists within the actuation limits" in trim.message
    assert "frequency at its limit" in trim.message
    # it is at the upper frequency limit and still short of the weight
    assert trim.frequency == pytest.approx(0.260)


@pytest.mark.parametrize("coefficients", ["fmech", "dickinson1999"])
def test_hover_like_lift_within_factor_of_weight(coefficients):
    rep = force_report(FlyModel(aero=Aero(coefficients=coefficients)), WingCommand.from_edge(220.0, 0.0))
    assert 1 / 1.5 <= rep["vertical_force_over_weight"] <= 1.5


def test_force_report_parts_add_up_and_frames_agree():
    model = FlyModel()
    rep = force_report(model, WingCommand.from_edge(230.0, 5.0), speed_m_s=0.3, vertical_speed_m_s=-0.05,
                       pitch_deg=12.0)
    p = rep["parts"]
    tot = np.add.reduce([np.array(p[k]["force_world_frame"]) for k in ("left", "right", "body_aero")])
    np.testing.assert_allclose(tot, p["total_aero"]["force_world_frame"], rtol=0, atol=1e-15)
    # world = R_y(pitch) body
    th = math.radians(12.0)
    R = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    for k in p:
        np.testing.assert_allclose(R @ np.array(p[k]["force_body_frame"]), p[k]["force_world_frame"], atol=1e-15)
    assert rep["weight"] == pytest.approx(0.94219 * 0.00981, rel=1e-4)
    assert "mN" in rep["units"]["force"]


@pytest.mark.parametrize("kw", [{"speed_m_s": 3.0}, {"pitch_deg": 120.0}, {"vertical_speed_m_s": float("nan")}])
def test_force_report_rejects_states_outside_envelope(kw):
    with pytest.raises(EnvelopeError, match=list(kw)[0]):
        force_report(FlyModel(), WingCommand(), **kw)


def _same_trim(a, b):
    assert (a.found, a.frequency, a.mean_stroke, a.pitch, a.message) == (b.found, b.frequency, b.mean_stroke, b.pitch,
                                                                        b.message)
    assert a.force_residual_W.tobytes() == b.force_residual_W.tobytes()
    assert a.moment_residual.tobytes() == b.moment_residual.tobytes()


def test_cached_hover_trim_is_the_trim_bit_for_bit_and_survives_a_damaged_entry(tmp_path, monkeypatch):
    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path))
    model = FlyModel()
    fresh = hover_trim(model)
    first = cached_hover_trim(model)  # solves and writes the entry
    path = tmp_path / f"hover_trim_{hover_trim_key(model)}.json"
    assert path.is_file()
    _same_trim(first, fresh)
    _same_trim(cached_hover_trim(model), fresh)  # read back from the entry
    for damage in ("{not json", '{"found": true}', '{"found": 1, "frequency": 0.2, "mean_stroke": 0, "pitch": 0, '
                   '"force_residual_W": [0, 0], "moment_residual": [0, 0, 0], "message": "x"}', ""):
        path.write_text(damage)
        _same_trim(cached_hover_trim(model), fresh)  # solved again ...
        _same_trim(cached_hover_trim(model), fresh)  # ... and the entry replaced by a good one
    assert path.read_text().startswith("guf-cache-entry") and '"found": true' in path.read_text()  # a whole entry


def test_hover_trim_key_follows_the_model_and_the_solver_inputs():
    m = FlyModel()
    k = hover_trim_key(m)
    assert k == hover_trim_key(FlyModel())
    assert len({k, hover_trim_key(m, n_phase=100), hover_trim_key(m, x0=(0.22, 0.0, 0.0)),
                hover_trim_key(FlyModel(aero=Aero(coefficients="dickinson1999"))),
                hover_trim_key(FlyModel(aero=Aero(n_strips=10)))}) == 5


def test_cached_no_trim_keeps_its_message(tmp_path, monkeypatch):
    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path))
    heavy = FlyModel(morphology=Morphology(body=Body(mass=3 * 0.93148)))
    a = cached_hover_trim(heavy)
    b = cached_hover_trim(heavy)
    assert not b.found and "frequency at its limit" in b.message
    _same_trim(a, b)
