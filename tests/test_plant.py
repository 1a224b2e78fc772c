"""The flying plant (issue 3): conservation, free fall, hover, divergence, result files."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from guf.conventions import G_MM_MS2
from guf.plant.dynamics import MassArrays
from guf.errors import GufError
from guf.plant.forces import hover_trim
from guf.plant.kinematics import WingCommand, wing_poses
from guf.plant.model import FlyModel
from guf.plant.flyplant import REC_PHASE, REC_T, REC_Y, FlyPlant, PlantState, initial_state
from guf.plant.simulate import fly
from guf.experiments.studies.hover import run as hover_study

from dynamics_reference import system_cg, system_momentum

MODEL = FlyModel()


@pytest.fixture(scope="module")
def trim():
    return hover_trim(MODEL)


def _momenta(plant, rec, cmd):
    ms = MassArrays.of(MODEL.morphology)
    kin = MODEL.kinematics
    R = np.zeros((2, 3, 3)); w = np.zeros((2, 3)); dw = np.zeros((2, 3)); ang = np.zeros((2, 10))
    P = np.zeros((rec.shape[0], 3)); H = np.zeros((rec.shape[0], 3)); CG = np.zeros((rec.shape[0], 3))
    for i, row in enumerate(rec):
        wing_poses(MODEL.coefficients, row[REC_PHASE], row[REC_T], kin.ramp_tau if plant.ramp else 0.0,
                   cmd.as_array(), kin.stroke_plane_tilt, R, w, dw, ang)
        y = row[REC_Y:REC_Y + 13]
        system_momentum(y, R, w, ms.m_b, ms.I_b, ms.m_w, ms.I_w, ms.cg_w, ms.hinge, P[i], H[i])
        system_cg(y, R, ms.m_b, ms.m_w, ms.cg_w, ms.hinge, CG[i])
    return P, H, CG


def test_conservation_without_aerodynamics_and_gravity():
    """Flapping wings alone leave P and H (about the system CG) constant to 1e-9 over 50 beats.

    Relative to the peak momentum of one wing's motion (m_w * tip speed, and its moment).
    RK4 at 800 steps per beat (the error falls 16x per halving; 100 steps per beat give ~1e-6).
    """
    cmd = WingCommand.from_edge(220.0, 5.0, amplitude=0.1, amplitude_asym=0.05, roll_deg=3.0)
    plant = FlyPlant(model=MODEL, steps_per_beat=800, gravity=False, aerodynamics=False, ramp=True)
    st = initial_state(velocity_m_s=(0.1, -0.02, 0.03), pitch=0.2, omega_B=(0.003, -0.002, 0.004))
    rec, status = plant.step(st, cmd, 50 * 800, record=True)
    assert status == 0
    rec = rec[::50]
    P, H, _ = _momenta(plant, rec, cmd)
    tip_speed = 2.5 * 2 * math.pi * cmd.frequency * math.radians(128)  # ~ stroke amplitude
    P_scale = MODEL.morphology.wing.mass * tip_speed
    H_scale = P_scale * 2.5
    assert np.max(np.abs(P - P[0])) / P_scale < 1e-9
    assert np.max(np.abs(H - H[0])) / H_scale < 1e-9
    # the body really moved and rotated: the test is not trivial
    assert np.ptp(rec[:, REC_Y + 10]) > 1e-3


def test_system_cg_falls_freely_without_aerodynamics():
    """Gravity on, aerodynamics off, wings flapping: the system CG follows z0 - g t^2 / 2 to 1e-9."""
    cmd = WingCommand.from_edge(200.0, 0.0)
    plant = FlyPlant(model=MODEL, steps_per_beat=200, aerodynamics=False, ramp=False)
    st = initial_state(position_mm=(0.0, 0.0, 100.0), pitch=0.1)
    rec, status = plant.step(st, cmd, 20 * 200, record=True)
    assert status == 0
    _, _, CG = _momenta(plant, rec[::20], cmd)
    t = rec[::20, REC_T]
    # the flapping wings give the system CG an initial velocity: fit z0 and v0 with the curvature fixed by g
    A = np.vstack([np.ones_like(t), t]).T
    coef, *_ = np.linalg.lstsq(A, CG[:, 2] + 0.5 * G_MM_MS2 * t**2, rcond=None)
    model = coef[0] + coef[1] * t - 0.5 * G_MM_MS2 * t**2
    drop = 0.5 * G_MM_MS2 * t[-1] ** 2
    assert np.max(np.abs(CG[:, 2] - model)) / drop < 1e-9


def test_longitudinal_equals_six_dof_for_symmetric_flapping(trim):
    st6 = initial_state(velocity_m_s=(0.1, 0.0, 0.02), pitch=trim.pitch)
    st2 = st6.copy()
    FlyPlant(model=MODEL, longitudinal=False).step(st6, trim.command, 2000)
    FlyPlant(model=MODEL, longitudinal=True).step(st2, trim.command, 2000)
    np.testing.assert_allclose(st6.y, st2.y, rtol=0, atol=1e-10)
    assert abs(st6.y[1]) < 1e-12 and abs(st6.y[8]) < 1e-12


def test_whole_number_of_steps_per_beat():
    for fhz in (160.0, 220.0, 255.0):
        plant = FlyPlant(model=MODEL, steps_per_beat=100)
        st = initial_state()
        plant.step(st, WingCommand.from_edge(fhz, 0.0), 300)
        assert st.phase == pytest.approx(3.0, abs=1e-12)
        assert st.t == pytest.approx(3.0 / (fhz * 1e-3), rel=1e-12)


def test_hover_holds_for_ten_beats_then_departs_as_linearised(trim):
    res = hover_study(duration_ms=250.0)
    assert res["max_displacement_first_10_beats_mm"] < 1.0
    # an unstable oscillation, doubling in tens of ms, as the paper's model
    assert 0.005 < res["measured_growth_rate_per_ms"] < 0.05
    assert 10.0 < res["measured_doubling_time_ms"] < 100.0
    # the measured growth and period agree with the linearised wingbeat average
    assert res["measured_growth_rate_per_ms"] == pytest.approx(res["predicted_growth_rate_per_ms"], rel=0.25)
    assert res["measured_period_ms"] == pytest.approx(res["predicted_period_ms"], rel=0.15)


def test_divergence_stops_with_message_and_keeps_data(trim):
    plant = FlyPlant(model=MODEL, longitudinal=True, ramp=False)
    ds = fly(plant, trim.command, 400.0, initial_state(pitch=trim.pitch), progress=False)
    assert ds.attrs["status"] == "body turned over"
    assert ds.attrs["status_message"].startswith("diverged at t = ")
    t_stop = float(ds.attrs["status_message"].split("t = ")[1].split(" ms")[0])
    assert 100.0 < t_stop < 400.0
    assert ds["time"].values[-1] == pytest.approx(t_stop, abs=1e-3)
    assert np.all(np.isfinite(ds["position"].values))


def test_bad_states_and_settings_are_rejected():
    with pytest.raises(GufError, match="non-finite"):
        initial_state(velocity_m_s=(np.nan, 0, 0))
    with pytest.raises(GufError, match="x-z plane"):
        FlyPlant(longitudinal=True).check_state(initial_state(velocity_m_s=(0, 0.1, 0)))
    with pytest.raises(GufError, match="integration method"):
        FlyPlant(method="verlet")
    with pytest.raises(GufError, match="steps_per_beat"):
        FlyPlant(steps_per_beat=2)
    st = PlantState(np.full(13, np.nan))
    with pytest.raises(GufError, match="NaN"):
        FlyPlant().check_state(st)


def test_cli_fly_writes_netcdf_with_units_and_config(tmp_path):
    from guf.cli import main

    with pytest.raises(SystemExit) as e:
        main(["fly", "--duration-ms", "20", "--frequency-hz", "220", "--mean-stroke-deg", "0", "--longitudinal",
              "--out", str(tmp_path), "--no-progress"])
    assert e.value.code == 0
    ds = xr.open_dataset(tmp_path / "trajectory.nc")
    assert (tmp_path / "trajectory.png").stat().st_size > 10000
    assert ds["position"].attrs["units"] == "mm" and ds["time"].attrs["units"] == "ms"
    cfg = json.loads(ds.attrs["config"])
    assert cfg["plant"]["longitudinal"] is True and cfg["command"]["frequency"] == pytest.approx(0.22)
    assert ds.sizes["time"] == pytest.approx(20 * 0.22 * cfg["plant"]["steps_per_beat"] + 1, abs=1)
    for v in ("force_wing", "moment_wing", "force_body", "stroke", "command", "quaternion"):
        assert v in ds and "units" in ds[v].attrs
    ds.close()


def test_the_array_writer_writes_fly_s_dataset_byte_for_byte(tmp_path, trim):
    """guf fly writes its file without xarray: the same bytes as fly()'s Dataset.to_netcdf, read back identical."""
    from guf.io import atomic_write_netcdf, atomic_write_netcdf_arrays
    from guf.plant.simulate import fly_records, trajectory_variables

    for longitudinal, ms in ((False, 12.0), (True, 7.0)):
        plant = FlyPlant(model=MODEL, longitudinal=longitudinal, ramp=True)
        ds = fly(plant, trim.command, ms, initial_state(pitch=trim.pitch), progress=False)
        rec = fly_records(plant, trim.command, ms, initial_state(pitch=trim.pitch), progress=False)
        atomic_write_netcdf(tmp_path / "xarray.nc", ds)
        atomic_write_netcdf_arrays(tmp_path / "arrays.nc", *trajectory_variables(*rec))
        assert (tmp_path / "arrays.nc").read_bytes() == (tmp_path / "xarray.nc").read_bytes()
        with xr.open_dataset(tmp_path / "arrays.nc") as back:
            assert back.load().identical(ds)


def test_the_array_writer_refuses_what_it_would_not_write_as_xarray_does(tmp_path):
    from guf.io import atomic_write_netcdf_arrays

    with pytest.raises(TypeError, match="float64, int8 and str"):
        atomic_write_netcdf_arrays(tmp_path / "a.nc", {"n": (("i",), np.arange(3), {})}, {})
    with pytest.raises(ValueError, match="dimension 'i' has length 4"):
        atomic_write_netcdf_arrays(tmp_path / "a.nc", {"a": (("i",), np.zeros(3), {}), "b": (("i",), np.zeros(4), {})},
                                   {})
    assert not (tmp_path / "a.nc").exists()
    # int8 and 0-d variables (a run's flags and summary figures) as xarray writes them: the same bytes
    import xarray as xr

    v = {"flag": (("i",), np.array([0, 1, 1], np.int8), {"units": "1"}), "x": ((), np.array(2.5), {"units": "m/s"}),
         "i": (("i",), np.arange(3.0), {"units": "ms"})}
    atomic_write_netcdf_arrays(tmp_path / "b.nc", v, {"title": "t"})
    xr.Dataset({k: v[k] for k in ("flag", "x")}, coords={"i": v["i"]}, attrs={"title": "t"}).to_netcdf(
        tmp_path / "c.nc", engine="netcdf4")
    assert (tmp_path / "b.nc").read_bytes() == (tmp_path / "c.nc").read_bytes()
