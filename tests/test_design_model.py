"""The stroke-averaged design model, trim and linearisation (issue 4, paper section III.A-B)."""

import dataclasses
import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from guf.plant.aero import Aero
from guf.design.averaged import LongitudinalModel, build_fit, fit_key, load_or_build_fit, FitGrid
from guf.errors import EnvelopeError, NoTrimError
from guf.design.linear import Linearisation, Trim, envelope, linearisation_at, null_direction, trim
from guf.plant.model import FlyModel
from guf.plant.morphology import Body, Morphology
from guf.experiments.studies.linearisation import PAPER, validate_against_full

G = 0.00981


@pytest.fixture(scope="module")
def lm():
    return LongitudinalModel(model=FlyModel())


@pytest.fixture(scope="module")
def lin(lm):
    return linearisation_at(lm, 0.25)


def test_fit_matches_full_model_within_two_percent_of_g(lm):
    """Issue 4: wingbeat-averaged accelerations of the full model vs the fitted model at random states."""
    val = validate_against_full(lm, n=25, seed=11)
    assert val["max_percent_g"]["x_ddot"] < 2.0
    assert val["max_percent_g"]["z_ddot"] < 2.0
    assert val["max_percent_g"]["theta_ddot_R"] < 2.0  # pitch in units of g / R, R = wing length
    rep = lm.fit.report
    assert rep["holdout_residual"]["Fz_over_W"]["max"] < 0.01


def test_A02_and_structure_at_quarter_metre_per_second(lin):
    A = lin.A
    assert A[0, 2] == pytest.approx(G, rel=0.10)  # issue 4: within 10 % of g
    ev = lin.eigenvalues
    cplx = ev[np.abs(ev.imag) > 1e-6]
    real = ev[np.abs(ev.imag) <= 1e-6]
    assert cplx.size == 2 and np.all(cplx.real > 0)  # unstable pitch-surge pair
    assert real.size == 2 and np.all(real.real < 0)  # two stable real poles
    zpk = lin.H_v_theta_zpk()
    assert zpk["poles"].size == 4 and zpk["zeros"].size == 2 and np.all(zpk["zeros"].real < 0)


SIGN_ENTRIES = [("A", i, j) for i in range(4) for j in range(4) if abs(PAPER["A"][i, j]) >= 0.002 and i != 2] + \
               [("B", i, j) for i in range(4) for j in range(2) if abs(PAPER["B"][i, j]) >= 0.002]


_B00_DIFFERS = pytest.mark.xfail(strict=True, reason="known difference: guf's dx_ddot/dphi is -0.0002 "
                                 "(paper +0.0034); see docs/linearisation.md")


@pytest.mark.parametrize("mat, i, j", [pytest.param(*e, id=f"{e[0]}{e[1]}{e[2]}",
                                                    marks=_B00_DIFFERS if e == ("B", 0, 0) else ())
                                       for e in SIGN_ENTRIES])
def test_signs_of_paper_entries(lin, mat, i, j):
    """Every entry with |paper| >= 0.002 has the paper's sign. B[0,0] does not (docs/linearisation.md §3):
    its case runs the same assertion as a strict xfail, so it fails loudly if the sign ever comes right."""
    assert np.sign(getattr(lin, mat)[i, j]) == np.sign(PAPER[mat][i, j])


def test_trim_exists_to_half_a_metre_per_second_and_pitch_grows(lm):
    env = envelope(lm)
    th = np.array([t.theta for t in env.trims])
    assert len(env.trims) == 11
    assert np.all(np.diff(th) > 0)  # the fly tilts forward to fly faster
    for t in env.trims:
        assert np.max(np.abs(t.residual)) < 1e-9
        assert 0.150 <= t.frequency <= 0.260 and abs(t.phi) <= math.radians(20)
    # feedforward fits reproduce the trims they were fitted to
    for t in env.trims:
        phi, f, theta = env.feedforward(t.speed)
        assert theta == pytest.approx(t.theta, abs=0.01) and f == pytest.approx(t.frequency, abs=0.001)


def test_trim_errors(lm):
    with pytest.raises(EnvelopeError, match="speed_m_s=0.9 is outside"):
        trim(lm, 0.9)
    with pytest.raises(EnvelopeError, match="not a finite"):
        trim(lm, float("nan"))
    heavy = LongitudinalModel(model=FlyModel(morphology=Morphology(body=Body(mass=3 * 0.93148))))
    with pytest.raises(NoTrimError, match="no trim at 0.25 m/s within the actuation limits"):
        trim(heavy, 0.25)


def test_linearisation_matches_python_control(lm, lin):
    sys = lm.iosys()
    L = ct.linearize(sys, lin.trim.x, lin.trim.u)
    # python-control uses a one-sided difference with step 1e-6: agreement to its truncation error
    np.testing.assert_allclose(L.A, lin.A, rtol=0, atol=5e-6)
    np.testing.assert_allclose(L.B, lin.B, rtol=0, atol=5e-6)
    # the trim is an equilibrium of python-control's own evaluation of the system
    dx = sys._rhs(0.0, lin.trim.x, lin.trim.u)
    assert np.max(np.abs(dx)) < 1e-12


def test_linear_model_predicts_small_perturbations(lm, lin):
    """Nonlinear simulation of a small perturbation vs the linearisation, over 30 ms."""
    dx0 = np.array([0.002, -0.001, 0.002, 0.0005])
    T = 30.0
    sol = solve_ivp(lambda t, x: lm(x, lin.trim.u), (0, T), lin.trim.x + dx0, rtol=1e-10, atol=1e-13,
                    t_eval=np.linspace(0, T, 31))
    lin_ss = lin.statespace()
    resp = ct.initial_response(lin_ss, sol.t, dx0)
    dev = sol.y - lin.trim.x[:, None]
    err = np.abs(dev - resp.states).max(axis=1)
    scale = np.abs(resp.states).max(axis=1)
    assert np.all(err / scale < 0.02), err / scale


def test_paper_matrices_reproduce_the_papers_transfer_function():
    """Outside authority: REFERENCE.md's H_v_theta from the paper's A, B and d."""
    op = Trim(0.25, 0.217, -0.0775, 0.2162, np.zeros(4))
    # the printed d is the null direction of the printed B row up to B's 4-decimal rounding
    np.testing.assert_allclose(null_direction(PAPER["B"]), PAPER["d"], atol=4e-3)
    L = Linearisation(op, PAPER["A"], PAPER["B"], PAPER["d"])
    zpk = L.H_v_theta_zpk()
    np.testing.assert_allclose(np.sort(zpk["zeros"].real), np.sort(PAPER["H_zeros"]), atol=1e-4)
    np.testing.assert_allclose(np.sort_complex(zpk["poles"]), np.sort_complex(PAPER["H_poles"]), atol=2e-4)
    assert zpk["gain"] == pytest.approx(PAPER["H_gain"], rel=2e-3)


def test_fit_cache_hit_and_invalidation(tmp_path, monkeypatch):
    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path))
    grid = dataclasses.replace(FitGrid(), v_xb=(-0.1, 0.7, 4), v_zb=(-0.4, 0.4, 4), frequency=(0.15, 0.26, 4),
                               mean_stroke=(-0.349, 0.349, 4), n_phase=40, n_holdout=10)
    m = FlyModel()
    a = load_or_build_fit(m, grid)
    assert a.report["from_cache"] is False
    assert len(list(tmp_path.glob("stroke_averaged_*.npz"))) == 1
    b = load_or_build_fit(m, grid)
    assert b.report["from_cache"] is True
    np.testing.assert_array_equal(a.coef, b.coef)
    # any parameter change gives another key and a rebuild
    m2 = FlyModel(aero=Aero(rotational=0.5))
    assert fit_key(m2, grid, False) != fit_key(m, grid, False)
    c = load_or_build_fit(m2, grid)
    assert c.report["from_cache"] is False and not np.allclose(c.coef, a.coef)
    assert len(list(tmp_path.glob("stroke_averaged_*.npz"))) == 2
    # a corrupt cache entry is rebuilt, not trusted
    for p in tmp_path.glob("stroke_averaged_*.npz"):
        p.write_bytes(b"not a zip file")
    d = load_or_build_fit(m, grid)
    assert d.report["from_cache"] is False
    np.testing.assert_allclose(d.coef, a.coef, rtol=1e-12)


def test_design_model_checks_its_envelope(lm, lin):
    lm.check(lin.trim.x, lin.trim.u)
    with pytest.raises(EnvelopeError, match="body-frame forward speed"):
        lm.check(np.array([1.5, 0.0, 0.0, 0.0]), lin.trim.u)


def test_cli_trim_and_envelope_json(capsys):
    import json

    from guf.cli import main

    with pytest.raises(SystemExit) as e:
        main(["trim", "--speed-m-s", "0.25", "--json"])
    assert e.value.code == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) >= {"A", "B", "eigenvalues", "null_direction", "H_v_theta", "units", "operating_point"}
    assert "kHz" in d["units"]["inputs"] and "ms" in d["units"]["time"]
    with pytest.raises(SystemExit) as e:
        main(["envelope", "--json", "--points", "6"])
    assert e.value.code == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["trims"]) == 6 and len(d["feedforward"]["f_khz"]) == 3


def test_pitch_damping_option_adds_the_wings_pitch_damping(lm, lin):
    """Beyond the paper: fitting the pitch-rate dependence gives A[3,3] < 0 and damps the pitch-surge pair."""
    grid = dataclasses.replace(FitGrid(), v_xb=(-0.1, 0.7, 6), v_zb=(-0.4, 0.4, 6), frequency=(0.15, 0.26, 5),
                               mean_stroke=(-0.349, 0.349, 5), n_phase=60, n_holdout=20)
    fit = build_fit(FlyModel(), grid, pitch_damping=True)
    lmq = LongitudinalModel(model=FlyModel(), fit=fit, pitch_damping=True)
    L = linearisation_at(lmq, 0.25)
    assert L.A[3, 3] < -0.005  # the full model's wingbeat-averaged pitch damping (~ -0.02 /ms)
    assert lin.A[3, 3] == 0.0  # the paper's structure has none
    up = max(L.eigenvalues.real)
    assert 0 < up < max(lin.eigenvalues.real)
