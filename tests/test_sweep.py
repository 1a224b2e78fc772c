"""Sweeps on Dask: plans, resumption after the driver is SIGKILLed, retries of failed and lost work,
diverged and refused runs recorded, one combined dataset."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from guf.experiments import sweep as S
from guf.experiments.config import validate

TESTS = Path(__file__).resolve().parent

SHORT = """
[config]
duration_ms = {duration}
sensors.kind = "ideal"
analysis.settle_ms = {settle}
reference.step_at_ms = 0.0
"""


def _spec(text: str, **kw) -> S.SweepSpec:
    import tomllib

    return S.spec_from_dict(tomllib.loads(textwrap.dedent(text).format(**kw)))


@pytest.fixture(scope="module")
def warm():
    """The stroke-averaged fit in this session's cache before workers start (they share the cache)."""
    from guf.experiments.run import design_of

    design_of("guf")


def _files(out: Path) -> list[str]:
    return sorted(p.stem for p in (out / "runs").glob("*.nc") if not p.name.startswith("."))


# ---------------------------------------------------------------------- plans (no cluster)
def test_plan_crosses_grid_with_seeded_draws():
    spec = _spec(SHORT + """
        [grid]
        "reference.speed_m_s" = [0.1, 0.2]
        [random]
        draws = 3
        seed = 11
        [random.fields]
        "plant.start_height_mm" = {{uniform = [40.0, 80.0]}}
        "seed" = {{integers = [0, 1000]}}
        """, duration=50.0, settle=25.0)
    p = S.plan(spec)
    assert p.dims == ["reference.speed_m_s", "draw"] and p.shape == (2, 3)
    assert len(p.runs) == 6 and len({r.key for r in p.runs}) == 6
    h = p.draw_fields["plant.start_height_mm"]
    assert all(40.0 <= x <= 80.0 for x in h)
    # the same spec draws the same values; the draws are shared by every grid point
    assert S.plan(spec).draw_fields == p.draw_fields
    assert [r.config.plant.start_height_mm for r in p.runs[:3]] == h == [r.config.plant.start_height_mm for r in p.runs[3:]]
    assert {r.config.reference.speed_m_s for r in p.runs} == {0.1, 0.2}


@pytest.mark.parametrize("text, match", [
    ('[grid]\n"reference.speed_m_s" = [0.1, 0.9]', r"reference\.speed_m_s=0\.9.*less than or equal to 0\.5"),
    ('[grid]\n"reference.sped_m_s" = [0.1]', r"reference\.sped_m_s: unknown key"),
    ('[grid]\n"seed" = [1, 1]', "repeats a value"),
    ('[random]\ndraws = 2\nseed = 1\n[random.fields]\n"seed" = {uniform = [3.0, 1.0]}', "low < high"),
    ('[random]\ndraws = 2\nseed = 1\n[random.fields]\n"seed" = {gauss = [3.0, 1.0]}', r"random\.fields\.seed\.gauss: unknown key"),
    ('[grid]\n"seed" = [1, 2]\n[random]\ndraws = 2\nseed = 1\n[random.fields]\n"seed" = {integers = [0, 5]}', "both on the grid"),
    ('workers = 3', "workers: unknown key"),
])
def test_bad_sweeps_name_the_problem(text, match):
    with pytest.raises(S.SweepError, match=match):
        S.plan(_spec(SHORT + text.replace("{", "{{").replace("}", "}}"), duration=50.0, settle=25.0))


def test_a_missing_eye_map_is_refused_when_the_sweep_is_planned():
    """Check means run: a config naming an eye map that does not exist is refused before any run."""
    spec = _spec(SHORT + '[config.eye]\nmap = "/nonexistent/eye.csv"\n', duration=40.0, settle=20.0)
    with pytest.raises(S.SweepError, match="no eye map file"):
        S.plan(spec)


def test_refused_runs_are_recorded_as_failed_and_combined(tmp_path):
    """A run the model refuses only once it runs (here: a set point beyond the visual estimate's monotonic
    range, known from the calibration) is a 'failed' result naming why, combined beside the runs that worked
    (NaN figures, no series)."""
    spec = _spec(SHORT + 'reference.speed_m_s = 0.4\n[grid]\n"sensors.kind" = ["ideal", "vision"]\n',
                 duration=40.0, settle=20.0)
    p = S.plan(spec)
    (tmp_path / "runs").mkdir()
    for r in p.runs:
        ds = S.run_dataset(r.config.to_json())
        ds.to_netcdf(S.run_path(tmp_path, r.key))
    ds = S.combine(p, tmp_path)
    assert list(ds["status"].values) == ["ok", "failed"]
    assert "beyond the visual estimate's monotonic range" in str(ds["message"].values[1])
    assert np.isfinite(ds["tracking_rms_m_s"].values[0]) and np.isnan(ds["tracking_rms_m_s"].values[1])
    assert np.isfinite(ds["x_dot"].values[0]).all() and np.isnan(ds["x_dot"].values[1]).all()


# ---------------------------------------------------------------------- the test: SIGKILL halfway
KILL_SWEEP = SHORT + """
[random]
draws = 200
seed = 3
[random.fields]
"reference.speed_m_s" = {{uniform = [0.0, 0.3]}}
"""


def test_sweep_killed_halfway_completes_on_rerun(tmp_path, warm):
    """200 short runs on 2 local workers; the driver is SIGKILLed once half the result files exist; the
    rerun computes exactly the missing runs: no run lost, none duplicated, every file whole."""
    import psutil

    sweep_file = tmp_path / "kill.toml"
    sweep_file.write_text(textwrap.dedent(KILL_SWEEP).format(duration=60.0, settle=30.0))
    out = tmp_path / "out"
    drv = subprocess.Popen([sys.executable, "-c", "from guf.cli import main; main()", "sweep", str(sweep_file),
                            "--out", str(out), "--workers", "2", "--no-progress"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    children = []
    deadline = time.monotonic() + 300
    while len(_files(out) if (out / "runs").exists() else []) < 100:
        assert drv.poll() is None, drv.stdout.read().decode()
        assert time.monotonic() < deadline, "the sweep made no progress"
        try:
            children = psutil.Process(drv.pid).children(recursive=True) or children
        except psutil.NoSuchProcess:
            pass
        time.sleep(0.02)
    drv.send_signal(signal.SIGKILL)
    drv.wait()
    assert children, "the local cluster's worker processes were not seen"
    # the orphaned workers notice their parent is gone and exit, so nothing else writes to OUT
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, f"worker processes outlived the killed driver: {alive}"
    done_before = _files(out)
    assert 100 <= len(done_before) < 200, len(done_before)
    assert not (out / "sweep.nc").exists()

    spec, folder = S.load_spec(sweep_file)
    keys = [r.key for r in S.plan(spec, folder).runs]
    assert len(set(keys)) == 200
    res = S.run_sweep(spec, out, folder=folder, workers=2, progress=False, log=lambda m: None)
    assert not res.lost
    assert res.reused == len(done_before) and res.computed == 200 - len(done_before)
    files = _files(out)
    assert files == sorted(keys)  # every run, once; nothing else
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]  # no temporary left behind
    ds = xr.open_dataset(out / "sweep.nc")
    assert list(ds["run_key"].values) == keys
    assert set(ds["status"].values) == {"ok"}
    assert np.all(np.isfinite(ds["tracking_rms_m_s"].values))
    assert np.allclose(ds["reference.speed_m_s"].values, [r.config.reference.speed_m_s for r in S.plan(spec).runs])
    # each file is its run: the config inside hashes to its name
    for k in (keys[0], keys[-1]):
        with xr.open_dataset(out / "runs" / f"{k}.nc") as d:
            assert validate(json.loads(d.attrs["config_json"])).key() == k
    # a run from before the kill and one from the rerun equal a fresh in-process run bit for bit
    for k in (done_before[0], sorted(set(keys) - set(done_before))[0]):
        cfg = next(r.config for r in S.plan(spec).runs if r.key == k)
        fresh = S.run_dataset(cfg.to_json())
        with xr.open_dataset(out / "runs" / f"{k}.nc") as d:
            for v in fresh.data_vars:
                assert d[v].values.tobytes() == fresh[v].values.tobytes(), v


# ---------------------------------------------------------------------- retries, losses, divergence
@pytest.fixture
def worker_path(monkeypatch, tmp_path):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setenv("GUF_TEST_MARKERS", str(tmp_path / "markers"))
    (tmp_path / "markers").mkdir()
    return tmp_path


MIXED = SHORT + """
plant.six_dof = true
[grid]
"plant.initial_roll_rate_rad_ms" = [0.0, 0.3]
"reference.speed_m_s" = [0.1, 0.2]
"""


def test_dead_workers_runs_are_retried_and_divergence_is_recorded(worker_path, warm):
    """Every run's first attempt kills its worker process; the scheduler reruns it on the restarted worker.
    The 0.3 rad/ms roll rate turns the fly over: recorded as diverged, with its data up to then."""
    out = worker_path / "out"
    spec = _spec(MIXED, duration=40.0, settle=20.0)
    res = S.run_sweep(spec, out, workers=2, progress=False, runner="sweep_runners:crash_once", log=lambda m: None)
    assert not res.lost and res.computed == 4
    assert len(list((worker_path / "markers").iterdir())) == 4  # every run did crash once
    ds = res.dataset
    st = ds["status"].sel({"plant.initial_roll_rate_rad_ms": 0.3}).values
    assert set(st) == {"diverged"}
    assert set(ds["status"].sel({"plant.initial_roll_rate_rad_ms": 0.0}).values) == {"ok"}
    assert np.all(ds["t_end_ms"].sel({"plant.initial_roll_rate_rad_ms": 0.3}).values < 40.0)
    assert np.all(ds["diverged"].sel({"plant.initial_roll_rate_rad_ms": 0.3}).values == 1)
    assert "turned over" in str(ds["message"].values)
    # the diverged run's series end in NaN padding, the others are whole
    x = ds["x_dot"].sel({"plant.initial_roll_rate_rad_ms": 0.3}).values
    assert np.isnan(x[..., -1]).all() and np.isfinite(x[..., 0]).all()


def test_failing_tasks_are_retried_then_lost_runs_are_reported_and_finished_by_a_rerun(worker_path, warm):
    out = worker_path / "out"
    spec = _spec(SHORT + '[grid]\n"reference.speed_m_s" = [0.1, 0.2]\n', duration=30.0, settle=10.0)
    res = S.run_sweep(spec, out, workers=1, progress=False, runner="sweep_runners:raise_once", log=lambda m: None)
    assert not res.lost and res.computed == 2  # the exception was retried (retries = 2)
    out2 = worker_path / "out2"
    res = S.run_sweep(spec, out2, workers=1, progress=False, runner="sweep_runners:always_crash", log=lambda m: None)
    assert len(res.lost) == 2 and res.computed == 0 and res.dataset is None
    assert "KilledWorker" in res.lost[0]["error"]
    assert not (out2 / "sweep.nc").exists()
    res = S.run_sweep(spec, out2, workers=1, progress=False, log=lambda m: None)
    assert not res.lost and res.computed == 2 and set(res.dataset["status"].values.ravel()) == {"ok"}


def test_a_second_driver_on_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    with S._driver_lock(out):
        with pytest.raises(S.SweepError, match="another guf sweep"):
            with S._driver_lock(out):
                pass


def test_an_existing_cluster_by_its_scheduler_address(tmp_path, warm):
    """--scheduler ADDRESS: the sweep runs on a cluster it did not start, and leaves it running."""
    import logging

    from distributed import Client, LocalCluster

    spec = _spec(SHORT + '[grid]\n"reference.speed_m_s" = [0.1, 0.2]\n', duration=30.0, settle=10.0)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        res = S.run_sweep(spec, tmp_path / "out", scheduler=cluster.scheduler_address, progress=False,
                          log=lambda m: None)
        assert not res.lost and res.computed == 2 and "cluster_start_s" in res.wall_time_s
        with Client(cluster.scheduler_address) as c:  # still up
            assert len(c.scheduler_info()["workers"]) == 1
    with pytest.raises(S.SweepError, match="cannot reach the Dask scheduler"):
        S.run_sweep(spec, tmp_path / "out2", scheduler="tcp://127.0.0.1:9", progress=False, log=lambda m: None)
