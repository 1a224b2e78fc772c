"""Experiment configs: validation that names the field, the paper's experiment as the default, TOML
round trips, self-describing and atomically written result files, bit-identical reruns."""

import json
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from guf.experiments import config as C
from guf.experiments import run as R

SHORT = {"duration_ms": 60.0, "sensors": {"kind": "ideal"}, "analysis": {"settle_ms": 30.0},
         "reference": {"step_at_ms": 0.0}}


def test_defaults_are_the_papers_experiment():
    """The default config is the preset 'paper': the paper's experiment (§V) with the numbers REFERENCE.md
    gives: the step 0 -> 0.25 m/s at 1000 ms, 5000 ms in all, vision at 200 Hz in the corridor, controller
    at 1 ms, held in the x-z plane; examples/paper.toml is it, field for field."""
    from pathlib import Path

    from guf.experiments.presets import preset

    c = C.ExperimentConfig()
    assert preset("paper") == c
    assert (c.reference.speed_m_s, c.reference.step_at_ms, c.duration_ms) == (0.25, 1000.0, 5000.0)
    assert (c.controller.control_dt_ms, c.controller.preset, c.plant.six_dof) == (1.0, "guf", False)
    assert (c.sensors.kind, c.sensors.vision_rate_hz, c.scene.name, c.eye.map) == ("vision", 200.0, "corridor",
                                                                                   "icosphere")
    assert C.load(Path(__file__).parents[1] / "examples" / "paper.toml") == c
    step = preset("step")
    assert step.sensors.kind == "ideal" and step.model_copy(update={"sensors": c.sensors, "name": c.name}) == c


def test_run_paper_is_run_of_its_config(tmp_path):
    """`guf run paper` is exactly `guf run` of the preset's TOML: the same results.nc (values, units and
    attributes), vision and all (shortened to 1200 ms)."""
    from guf.cli import main

    opts = ["--duration-ms", "1200", "--settle-ms", "1100", "--no-progress"]
    with pytest.raises(SystemExit) as e:
        main(["run", "paper", *opts[:-1], "--out", str(tmp_path / "a"), "--no-progress"])
    assert e.value.code == 0
    with pytest.raises(SystemExit) as e:
        main(["run", str(tmp_path / "a" / "config.toml"), "--out", str(tmp_path / "b"), "--no-progress"])
    assert e.value.code == 0
    with xr.open_dataset(tmp_path / "a" / "results.nc") as a, xr.open_dataset(tmp_path / "b" / "results.nc") as b:
        assert a.identical(b) and a.attrs == b.attrs
        assert a.attrs["sensors"] == "vision" and a.attrs["Conventions"] == "CF-1.10"
        assert a["f"].attrs["units"] == "Hz" and 200.0 < float(a["f"][0]) < 240.0  # Hz at the edge


@pytest.mark.parametrize("toml, match", [
    ("durationms = 5", r"durationms: unknown key"),
    ("[plant]\nsix_dof = 1", r"plant\.six_dof: Input should be a valid boolean"),
    ('duration_ms = "5000"', r"duration_ms: Input should be a valid number"),
    ("[reference]\nspeed_m_s = 0.9", r"reference\.speed_m_s: Input should be less than or equal to 0\.5"),
    ("[plant]\nsteps_per_beat = 2", r"plant\.steps_per_beat: Input should be greater than or equal to 8"),
    ("[sensors]\nkind = 'sonar'", r"sensors\.kind: Input should be 'vision' or 'ideal'"),
    ("[scene]\nname = 'moon'", r"unknown scene 'moon'"),
    ("[scene]\nparams = {width = 3.0}", r"scene.*unexpected keyword argument 'width'"),
    ("[plant]\nstart_height_mm = -5.0", r"plant\.start_height_mm: Input should be greater than 0"),
    ("[scene]\nparams = {ceiling_height_mm = 50.0}\n[plant]\nstart_height_mm = 60.0", r"ceiling"),
    ("[disturbances]\nwind_m_s = [0.0, 0.0]", r"disturbances\.wind_m_s"),
    ("[disturbances]\nwind_m_s = [1e400, 0.0, 0.0]", r"disturbances\.wind_m_s\.0: Input should be a finite number"),
    ("[[disturbances.gusts]]\nstart_ms = 100.0\nduration_ms = 50.0", r"disturbances\.gusts\.0\.peak_m_s: Field required"),
    ("[disturbances.turbulence]\nintensity_m_s = [0.1, 0.0, -0.1]\ncorrelation_time_ms = 50.0",
     r"disturbances\.turbulence\.intensity_m_s"),
    ("duration_ms = 500.0", r"step_at_ms=1000 is after the end"),
    ("seed = -1", r"seed: Input should be greater than or equal to 0"),
    ("[plant\n", r"not valid TOML"),
])
def test_bad_configs_name_the_field(toml, match):
    with pytest.raises(C.ConfigError, match=match):
        C.loads(toml)


def test_toml_round_trip_and_stable_key():
    cfg = C.validate({**SHORT, "disturbances": {"wind_m_s": [0.1, 0.0, 0.0],
                                                "gusts": [{"start_ms": 10.0, "duration_ms": 20.0, "peak_m_s": 0.2}],
                                                "turbulence": {"intensity_m_s": [0.02, 0.0, 0.01],
                                                               "correlation_time_ms": 40.0}}})
    again = C.loads(cfg.to_toml())
    assert again == cfg and again.key() == cfg.key()
    assert C.validate(json.loads(cfg.to_json())) == cfg
    assert cfg.turbulence_seed() == cfg.seed  # the turbulence takes the experiment's seed unless given its own
    assert C.validate({**SHORT, "seed": 1}).key() != C.validate(SHORT).key()


def test_result_file_is_self_describing(tmp_path):
    cfg = C.validate(SHORT)
    out = R.run(cfg)
    R.write(out, tmp_path)
    ds = xr.open_dataset(tmp_path / "results.nc")
    assert ds.attrs["guf_version"] and ds.attrs["run_key"] == cfg.key()
    assert C.loads(ds.attrs["config_toml"]) == cfg == C.validate(json.loads(ds.attrs["config_json"]))
    assert C.load(tmp_path / "config.toml") == cfg
    for v in list(ds.data_vars) + ["time"]:
        assert ds[v].attrs.get("units") and ds[v].attrs.get("long_name"), v
    assert ds.attrs["Conventions"] == "CF-1.10"
    assert ds["f"].attrs["units"] == "Hz" and ds["f_feedforward"].attrs["units"] == "Hz"
    assert {"x_dot_linear_model", "x_dot_averaged_model", "theta_averaged_model"} <= set(ds.data_vars)
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "ok"


GUSTY = {**SHORT, "duration_ms": 120.0, "seed": 7,
         "disturbances": {"wind_m_s": [-0.05, 0.0, 0.0],
                          "gusts": [{"start_ms": 20.0, "duration_ms": 40.0, "peak_m_s": 0.1}],
                          "turbulence": {"intensity_m_s": [0.03, 0.0, 0.02], "correlation_time_ms": 30.0}}}


def test_same_config_and_seed_give_bit_identical_data():
    """Steady wind, a gust and seeded turbulence: two runs of one config are equal bit for bit; another
    seed draws another turbulence."""
    cfg = C.validate(GUSTY)
    a, b = R.run(cfg).dataset, R.run(cfg).dataset
    assert list(a.data_vars) == list(b.data_vars)
    for v in a.data_vars:
        assert a[v].values.tobytes() == b[v].values.tobytes(), v
    assert a.attrs == b.attrs
    w = a["wind"].values
    assert np.ptp(w[:, 0]) > 0.05 and np.all(w[:, 1] == 0.0)  # the air moves (gust + turbulence), in the plane
    c = R.run(C.validate({**GUSTY, "seed": 8})).dataset
    assert not np.array_equal(c["wind"].values, w) and not np.array_equal(c["x_dot"].values, a["x_dot"].values)


def test_disturbances_reach_the_plant_and_lateral_air_needs_six_dof():
    cfg = C.validate(GUSTY)
    wind = R.wind_of(cfg)
    assert wind.turbulence.seed == 7 and wind.gusts[0].amplitude_m_s == (-0.1, 0.0, 0.0)
    plant = R.build(C.validate({**GUSTY, "sensors": {"kind": "ideal"}})).loop.plant
    t = np.linspace(0.0, 100.0, 11)
    assert np.array_equal(plant.air.velocity(t), wind.velocity(t))
    with pytest.raises(C.ConfigError, match=r"disturbances\.gusts\.0\.direction\.1.*six_dof"):
        C.validate({**GUSTY, "disturbances": {"gusts": [{"start_ms": 0.0, "duration_ms": 5.0, "peak_m_s": 0.1,
                                                         "direction": [0.0, 1.0, 0.0]}]}})
    six = C.validate({**GUSTY, "plant": {"six_dof": True},
                      "disturbances": {"turbulence": {"intensity_m_s": [0.0, 0.02, 0.0], "correlation_time_ms": 30.0}}})
    assert R.build(six).loop.plant.air.turbulence is not None


def test_interrupted_write_keeps_the_old_file_and_leaves_no_partial(tmp_path, monkeypatch):
    from guf.io import atomic_write_netcdf

    cfg = C.validate(SHORT)
    out = R.run(cfg)
    R.write(out, tmp_path)
    before = (tmp_path / "results.nc").read_bytes()

    def broken(self, path, *a, **k):
        with open(path, "wb") as fh:
            fh.write(b"CDF half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_netcdf(tmp_path / "results.nc", out.dataset)
    assert (tmp_path / "results.nc").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".guf-set.json", "comparison.png", "config.toml", "fig8.png",
                                                          "fig9.png", "report.md", "results.nc", "summary.json"]


def test_cli_runs_a_config_and_refuses_a_bad_one(tmp_path):
    good = tmp_path / "run.toml"
    good.write_text('name = "cli"\nduration_ms = 60.0\n[sensors]\nkind = "ideal"\n[analysis]\nsettle_ms = 30.0\n'
                    '[reference]\nstep_at_ms = 0.0\n')
    cmd = [sys.executable, "-c", "from guf.cli import main; main()", "run"]
    r = subprocess.run(cmd + [str(good), "--out", str(tmp_path / "o"), "--no-progress"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "results.nc").exists() and "tracking rms" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[reference]\nspeed_m_s = 2.0\n")
    r = subprocess.run(cmd + [str(bad), "--out", str(tmp_path / "b")], capture_output=True, text=True)
    assert r.returncode == 2 and "reference.speed_m_s" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "b").exists()
    r = subprocess.run([sys.executable, "-c", "from guf.cli import main; main()", "config", "default"],
                       capture_output=True, text=True)
    assert C.loads(r.stdout) == C.ExperimentConfig()


def test_piecewise_reference_is_linear_through_its_points():
    cfg = C.validate({**SHORT, "duration_ms": 300.0, "analysis": {"settle_ms": 100.0},
                      "reference": {"kind": "piecewise", "times_ms": [0, 100, 200], "speeds_m_s": [0.0, 0.2, 0.1]}})
    sp = R.run(cfg).dataset["x_dot_set_point"].values
    assert np.allclose(sp[[0, 50, 100, 150, 200, 299]], [0.0, 0.1, 0.2, 0.15, 0.1, 0.1], atol=1e-15)
    assert C.loads(cfg.to_toml()) == cfg
    for bad, match in (({"kind": "piecewise", "times_ms": [0, 100], "speeds_m_s": [0.1]}, "as many speeds_m_s"),
                       ({"kind": "piecewise", "times_ms": [0, 0], "speeds_m_s": [0.1, 0.2]}, "increasing"),
                       ({"kind": "piecewise", "times_ms": [0], "speeds_m_s": [0.7]}, r"envelope \[0, 0\.5\]"),
                       ({"times_ms": [0], "speeds_m_s": [0.1]}, "for kind = 'piecewise'")):
        with pytest.raises(C.ConfigError, match=r"reference: .*" + match):
            C.validate({"reference": bad})
