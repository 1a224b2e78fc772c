"""One closed-loop run from an :class:`~guf.experiments.config.ExperimentConfig`: the full flapping model flown by the
nested controller on its own sensors, in a scene, under the config's disturbances.

``run(cfg)`` returns a :class:`RunOutput` whose ``dataset`` is self-describing
(units on every variable; the config as TOML and JSON, the guf version and the
status in the attributes) and whose ``summary`` holds the tracking figures.
The same config and seed give bit-identical data (no clock or host enters it).
A run that diverges is a result (status ``diverged``, data up to the divergence),
not an exception; bad input raises a :class:`~guf.errors.GufError` naming it.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from guf._version import __version__
from guf.experiments.config import ExperimentConfig
from guf.errors import EnvelopeError, GufError

#: the tracking figures of a run (the variables a sweep collects), with units
SUMMARY_UNITS = {
    "tracking_rms_m_s": "m/s", "tracking_max_m_s": "m/s", "tracking_mean_m_s": "m/s",
    "estimate_rms_m_s": "m/s", "max_abs_z_dot_m_s": "m/s", "theta_min_deg": "deg", "theta_max_deg": "deg",
    "f_min_hz": "Hz", "f_max_hz": "Hz", "phi_min_deg": "deg", "phi_max_deg": "deg",
    "command_saturated_fraction": "1", "vision_saturated_fraction": "1", "t_end_ms": "ms", "diverged": "1",
}


@dataclass
class RunOutput:
    config: ExperimentConfig
    dataset: xr.Dataset
    summary: dict
    status: str  # "ok" | "diverged"
    message: str
    wall_time_s: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=4)
def _design(preset: str):
    """The controller of a preset, designed once and kept in $GUF_CACHE_DIR (a sweep's every worker
    would otherwise spend 2.4 s redesigning it). Keyed by the stroke-averaged fit's key and the source of
    the modules the design is computed by, so any change to either designs afresh."""
    import hashlib
    import inspect
    import os
    import pickle

    from guf.design import averaged, controller as design, linear
    from guf.design.averaged import LongitudinalModel
    from guf.io import cache_dir
    from guf.experiments.step import get_design

    lm = LongitudinalModel()
    h = hashlib.sha256(f"{preset}|{lm.fit.key}|{__version__}".encode())
    for mod in (averaged, design, linear):
        h.update(inspect.getsource(mod).encode())
    path = cache_dir() / f"design_{preset}_{h.hexdigest()[:16]}.pkl"
    if path.exists():
        try:
            with open(path, "rb") as fh:
                return pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError):
            pass  # unreadable: design again and replace it
    d = get_design(preset)[0]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(d, fh)
    os.replace(tmp, path)
    return d


def wind_of(cfg: ExperimentConfig):
    """The config's disturbances as a guf.plant.disturbances.Wind (None when the air is still)."""
    d = cfg.disturbances
    if not any(d.wind_m_s) and not d.gusts and d.turbulence is None:
        return None
    from guf.plant.disturbances import Gust, Turbulence, Wind

    gusts = tuple(Gust(g.start_ms, g.duration_ms, tuple(g.peak_m_s * c for c in g.direction), g.shape)
                  for g in d.gusts)
    turb = None
    if d.turbulence is not None:
        t = d.turbulence
        turb = Turbulence(tuple(t.intensity_m_s), t.correlation_time_ms, int(cfg.turbulence_seed()), t.n_modes)
    return Wind(tuple(d.wind_m_s), gusts, turb)


def make_vision_sensors(eye, scene, emd, set_point_m_s: float, dt_ms: float, head: str = "level",
                        forward_lowpass_ms: float = 200.0, field: str = "reference.speed_m_s",
                        render_method: str = "auto"):
    """VisionSensors for eye, scene and EMDs, with the calibration cached per (eye, scene, EMDs) and eq. 18
    refitted about the set point (the paper fits about its operating point). EnvelopeError when the set point
    is beyond the visual estimate's monotonic range there (the EMDs would saturate)."""
    from guf.closedloop import VisionSensors
    from guf.vision import calibrate as cal
    from guf.vision.filters import fit_response

    mx, mz, fit_x, fit_z, sweep = cal.cached(eye, scene, emd, render_method)
    if set_point_m_s > fit_x.v_max:
        raise EnvelopeError(f"{field}={set_point_m_s:g} is beyond the visual estimate's monotonic range in scene "
                            f"{scene.name!r} ({fit_x.v_max:.3f} m/s): the EMDs would saturate and the estimate "
                            "could not tell faster from slower")
    fit_x = fit_response(np.array(sweep["speed_m_s"]), np.array(sweep["filter_output"]),
                         operating_point=max(set_point_m_s, 0.05))
    return VisionSensors(eye, scene, (mx, mz, fit_x, fit_z), emd_params=emd, dt_ms=dt_ms, head=head,
                         forward_lowpass_ms=forward_lowpass_ms, render_method=render_method)


def vision_sensors(cfg: ExperimentConfig):
    """Eye, scene, EMDs and calibrated filters of the config."""
    from guf.vision.emd import EMDParams

    # "auto" renders from the tables while the head's attitude is the identity (the longitudinal plant);
    # a 6-DOF run keeps one rule for the whole flight instead of switching when the heading moves
    method = cfg.eye.render
    if method == "auto" and cfg.plant.six_dof:
        method = "rings"
    return make_vision_sensors(cfg.eye.build(), cfg.scene.build(), EMDParams(tau=cfg.sensors.emd_tau_ms),
                               cfg.reference.max_speed(), 1000.0 / cfg.sensors.vision_rate_hz, cfg.eye.head,
                               cfg.sensors.forward_lowpass_ms, field="reference (highest set point)",
                               render_method=method)


def build(cfg: ExperimentConfig):
    """(design, plant, initial state, reference, sensors) of a config."""
    from guf.plant.aero import Aero
    from guf.plant.model import FlyModel
    from guf.plant.flyplant import FlyPlant, initial_state

    design = _design(cfg.controller.preset)
    ref = cfg.reference.build()
    p = cfg.plant
    model = FlyModel(aero=Aero(n_strips=p.strips, coefficients=p.coefficients))
    plant = FlyPlant(model=model, longitudinal=not p.six_dof, steps_per_beat=p.steps_per_beat, method=p.method,
                     wind=wind_of(cfg))
    v0 = p.initial_velocity_m_s
    if not p.six_dof:
        v0 = (v0[0], 0.0, v0[2])
    v0 = (v0[0] + ref(0.0), v0[1], v0[2])
    th0 = design.feedforward(ref(0.0))[2]
    st = initial_state(position_mm=(0.0, 0.0, p.start_height_mm), velocity_m_s=v0, pitch=th0,
                       omega_B=(p.initial_roll_rate_rad_ms, 0.0, 0.0))
    sensors = vision_sensors(cfg) if cfg.sensors.kind == "vision" else None
    return design, plant, st, ref, sensors


def run(cfg: ExperimentConfig, progress: bool = False) -> RunOutput:
    from tqdm.auto import tqdm

    from guf.closedloop import run_full_compiled

    if not isinstance(cfg, ExperimentConfig):
        raise GufError(f"run() takes an ExperimentConfig, got {type(cfg).__name__}")
    c0 = time.perf_counter()
    design, plant, st, ref, sensors = build(cfg)
    timing = {}
    c1 = time.perf_counter()
    with tqdm(total=cfg.duration_ms, unit="ms", desc=cfg.name, delay=1.0, disable=not progress,
              bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} ms simulated [{elapsed}<{remaining}]") as bar:
        res = run_full_compiled(design, plant, ref, cfg.duration_ms, Ts=cfg.controller.control_dt_ms, state=st,
                                method=cfg.controller.discretisation, progress=bar.update, sensors=sensors,
                                timing=timing)
    timing = {"setup_s": c1 - c0, **timing, "total_s": time.perf_counter() - c0}
    status = "ok" if res.status == "ok" else "diverged"
    summary = summarise(cfg, res)
    ds = to_dataset(cfg, res, summary, status, plant)
    return RunOutput(cfg, ds, summary, status, res.message, timing)


def summarise(cfg: ExperimentConfig, res) -> dict:
    t = res.t
    sel = t >= cfg.analysis.settle_ms
    err = res.state[:, 0] - res.x_des
    eerr = res.estimate[:, 0] - res.x_des
    nan = float("nan")

    def stat(f, x):
        return float(f(x)) if x.size else nan

    return {
        "tracking_rms_m_s": stat(lambda e: np.sqrt(np.mean(e * e)), err[sel]),
        "tracking_max_m_s": stat(lambda e: np.max(np.abs(e)), err[sel]),
        "tracking_mean_m_s": stat(np.mean, err[sel]),
        "estimate_rms_m_s": stat(lambda e: np.sqrt(np.mean(e * e)), eerr[sel]),
        "max_abs_z_dot_m_s": stat(lambda z: np.max(np.abs(z)), res.state[:, 1]),
        "theta_min_deg": stat(np.min, np.degrees(res.state[:, 2])),
        "theta_max_deg": stat(np.max, np.degrees(res.state[:, 2])),
        "f_min_hz": stat(np.min, res.command[:, 1] * 1e3), "f_max_hz": stat(np.max, res.command[:, 1] * 1e3),
        "phi_min_deg": stat(np.min, np.degrees(res.command[:, 0])),
        "phi_max_deg": stat(np.max, np.degrees(res.command[:, 0])),
        "command_saturated_fraction": stat(np.mean, res.saturated.astype(float)),
        "vision_saturated_fraction": stat(np.mean, np.asarray(res.extra.get("vision_saturated", []), float)),
        "t_end_ms": float(t.size * cfg.controller.control_dt_ms),
        "diverged": int(res.status != "ok"),
    }


def to_dataset(cfg: ExperimentConfig, res, summary: dict, status: str, plant) -> xr.Dataset:
    # the control periods' nominal start times k Ts (the plant's clock sums its steps and agrees to ~1e-11 ms)
    t = np.arange(res.t.size) * cfg.controller.control_dt_ms
    wind = np.zeros((t.size, 3))
    if getattr(plant, "air", None) is not None:
        wind = np.asarray(plant.air.velocity(t), float).reshape(t.size, 3)
    v = {
        "x_dot_set_point": ("time", res.x_des, {"units": "m/s", "long_name": "forward speed set point (shaped)"}),
        "x_dot": ("time", res.state[:, 0], {"units": "m/s", "long_name": "forward ground speed"}),
        "z_dot": ("time", res.state[:, 1], {"units": "m/s", "long_name": "vertical ground speed (up)"}),
        "theta": ("time", res.state[:, 2], {"units": "rad", "long_name": "body pitch (positive nose down)"}),
        "theta_dot": ("time", res.state[:, 3], {"units": "rad/ms", "long_name": "body pitch rate"}),
        "x_dot_estimate": ("time", res.estimate[:, 0], {"units": "m/s", "long_name": "forward speed estimate"}),
        "z_dot_estimate": ("time", res.estimate[:, 1], {"units": "m/s", "long_name": "vertical speed estimate"}),
        "theta_estimate": ("time", res.estimate[:, 2], {"units": "rad", "long_name": "integrated haltere pitch rate"}),
        "phi": ("time", res.command[:, 0], {"units": "rad", "long_name": "mean stroke angle command"}),
        "f": ("time", res.command[:, 1] * 1e3, {"units": "Hz", "long_name": "wingbeat frequency command"}),
        "phi_feedforward": ("time", res.command[:, 2], {"units": "rad", "long_name": "mean stroke feedforward"}),
        "f_feedforward": ("time", res.command[:, 3] * 1e3, {"units": "Hz", "long_name": "frequency feedforward"}),
        "saturated": ("time", res.saturated.astype(np.int8), {"units": "1", "long_name": "command clipped"}),
        "position": (("time", "axis"), res.position, {"units": "mm", "long_name": "body CG position, world"}),
        "wind": (("time", "axis"), wind, {"units": "m/s", "long_name": "air velocity at the fly, world"}),
    }
    for k, val in summary.items():
        v[k] = ((), np.float64(val) if k != "diverged" else np.int8(val), {"units": SUMMARY_UNITS[k]})
    ds = xr.Dataset(v, coords={"time": ("time", t, {"units": "ms", "long_name": "time at the start of a control "
                                                                                   "period"}),
                               "axis": ("axis", ["x", "y", "z"])},
                    attrs={"title": f"guf closed-loop run {cfg.name!r}", "guf_version": __version__,
                           "config_toml": cfg.to_toml(), "config_json": cfg.to_json(), "run_key": cfg.key(),
                           "status": status, "message": res.message, "sensors": cfg.sensors.kind,
                           "units": "mm, ms, rad, m/s (= mm/ms), Hz; per variable in 'units'",
                           "conventions": "world x forward, z up; pitch positive nose down (docs/model.md)"})
    return ds


def write(out: RunOutput, folder) -> Path:
    """results.nc, summary.json, config.toml and run.png into folder (each written atomically)."""
    from guf.io import atomic_write_json, atomic_write_netcdf, atomic_write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_netcdf(folder / "results.nc", out.dataset)
    atomic_write_text(folder / "config.toml", out.config.to_toml())
    atomic_write_json(folder / "summary.json", {"guf_version": __version__, "status": out.status,
                                                "message": out.message, "run_key": out.config.key(),
                                                **out.summary, "wall_time_s": out.wall_time_s})
    figure(out.dataset, folder / "run.png")
    return folder


def figure(ds: xr.Dataset, path) -> None:
    from guf.plots import figure as fig_, save

    t = ds["time"].values
    fig, ax = fig_(4, 1, width=5.5, height=7.0, sharex=True)
    a = ax[0, 0]
    a.plot(t, ds["x_dot_set_point"], "r", label="set point")
    a.plot(t, ds["x_dot"], "b", lw=0.6, label="ground speed")
    a.plot(t, ds["x_dot_estimate"], "g", lw=0.6, alpha=0.7, label=f"estimate ({ds.attrs['sensors']})")
    a.set_ylabel("x vel (m/s)")
    a.legend(loc="lower right", fontsize=7)
    ax[1, 0].plot(t, ds["z_dot"], "b", lw=0.6)
    ax[1, 0].set_ylabel("z vel (m/s)")
    ax[2, 0].plot(t, np.degrees(ds["theta"]), "b", lw=0.6)
    ax[2, 0].set_ylabel("θ (deg)")
    w = ds["wind"].values
    for i, c in enumerate("xyz"):
        ax[3, 0].plot(t, w[:, i], lw=0.8, label=f"wind {c}")
    ax[3, 0].set_ylabel("air (m/s)")
    ax[3, 0].set_xlabel("time (ms)")
    ax[3, 0].legend(loc="upper right", fontsize=7)
    ax[0, 0].set_title(f"{ds.attrs['status']}: {ds.attrs['message']}", fontsize=8)
    save(fig, path)
