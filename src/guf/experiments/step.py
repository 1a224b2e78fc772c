"""The paper's experiment with ideal sensors: a step in forward speed (paper section V, Figs. 8-9).

The nested controller designed on guf's model (or the paper's preset) flies, for the
same step: the linearised model, the stroke-averaged model and the full flapping
model (held in the x-z plane, or free in 6 DOF). Writes results.nc, fig8.png,
fig9.png, comparison.png and summary.json.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from tqdm.auto import tqdm

from guf._version import __version__
from guf.closedloop import LoopResult, StepReference, run_averaged, run_full_compiled, run_linear, step_summary
from guf.io import atomic_write_json, atomic_write_netcdf
from guf.plant.flyplant import FlyPlant, initial_state
from guf.plots import figure, save


@dataclass(frozen=True)
class StepExperiment:
    """Settings of the step experiment (edge units in the names)."""

    speed_m_s: float = 0.25
    step_at_ms: float = 1000.0
    duration_ms: float = 5000.0
    smoothing_ms: float = 300.0
    control_dt_ms: float = 1.0
    six_dof: bool = False
    initial_error_m_s: tuple = (0.02, 0.0, 0.01)  # "a small initial error" (x, y, z velocity)
    lateral_perturbation_rad_ms: float = 0.0  # initial roll rate, 6 DOF only
    preset: str = "guf"  # guf | paper
    sensors: str = "ideal"  # ideal | vision
    vision_dt_ms: float = 5.0  # vision step (200 Hz)
    forward_lowpass_ms: float = 200.0  # first-order lag on the visual forward estimate (0 = none)
    height_mm: float = 60.0  # start height in the corridor (the vision calibration's)

    def reference(self) -> StepReference:
        return StepReference(self.speed_m_s, self.step_at_ms, 0.0, self.smoothing_ms)


def vision_sensors(exp: "StepExperiment"):
    """The eye, the corridor and the calibrated filters (calibrated once, cached in $GUF_CACHE_DIR)."""
    from guf.experiments.configured import make_vision_sensors
    from guf.vision.emd import EMDParams
    from guf.vision.eye import Eye
    from guf.vision.filters import corridor_for_vision

    # as for configs (guf.experiments.configured.vision_sensors): 6 DOF keeps the ring rule for the whole
    # flight, the eye's tables need the heading along +x
    return make_vision_sensors(Eye.icosphere(), corridor_for_vision(), EMDParams(), exp.speed_m_s,
                               exp.vision_dt_ms, forward_lowpass_ms=exp.forward_lowpass_ms, field="speed_m_s",
                               render_method="rings" if exp.six_dof else "auto")


def after(res, ref, t0: float, period: float) -> dict:
    """The issue's checks after t0: raw and wingbeat-averaged (5 beats) errors of estimate and truth."""
    from guf.closedloop import beat_average

    sel = res.t >= t0
    if not sel.any():
        return {"note": f"the run ends before {t0:g} ms"}
    xa = beat_average(res.t, res.state[:, 0], period)
    ea = beat_average(res.t, res.estimate[:, 0], period)
    ok = sel & np.isfinite(xa)
    return {
        "estimate_error_max_raw_m_s": float(np.max(np.abs(res.estimate[sel, 0] - ref.after))),
        "estimate_error_max_averaged_m_s": float(np.max(np.abs(ea[ok] - ref.after))),
        "estimate_error_mean_m_s": float(np.mean(res.estimate[sel, 0]) - ref.after),
        "true_error_max_raw_m_s": float(np.max(np.abs(res.state[sel, 0] - ref.after))),
        "true_error_max_averaged_m_s": float(np.max(np.abs(xa[ok] - ref.after))),
        "true_error_mean_m_s": float(np.mean(res.state[sel, 0]) - ref.after),
        "max_abs_z_dot_whole_run_m_s": float(np.max(np.abs(res.state[:, 1]))),
        "f_range_hz": [float(res.command[:, 1].min() * 1e3), float(res.command[:, 1].max() * 1e3)],
        "phi_range_deg": [float(np.degrees(res.command[:, 0].min())), float(np.degrees(res.command[:, 0].max()))],
        "averaging_note": "averaged = moving mean over 5 wingbeats (removes the wingbeat oscillation)",
    }


def get_design(preset: str):
    from guf.design.averaged import LongitudinalModel
    from guf.design.controller import design_from_model, paper_preset

    lm = LongitudinalModel()
    if preset == "paper":
        return paper_preset(), lm
    if preset == "guf":
        return design_from_model(lm), lm
    raise ValueError(f"unknown controller preset {preset!r}; choose guf or paper")


def run(exp: StepExperiment, progress: bool = True) -> dict:
    """Run the three models; returns {'design', 'lm', 'linear', 'averaged', 'full', 'summary'}."""
    if not (0.0 <= exp.speed_m_s <= 0.5):
        from guf.errors import EnvelopeError

        raise EnvelopeError(f"speed_m_s={exp.speed_m_s:g} is outside the design envelope [0, 0.5]")
    design, lm = get_design(exp.preset)
    ref = exp.reference()
    Ts = exp.control_dt_ms
    lin = run_linear(design, ref, exp.duration_ms, Ts=Ts)
    avg = run_averaged(design, lm, ref, exp.duration_ms, Ts=Ts)
    phi0, f0, th0 = design.feedforward(0.0)
    st = initial_state(position_mm=(0.0, 0.0, exp.height_mm),
                       velocity_m_s=exp.initial_error_m_s if exp.six_dof else
                       (exp.initial_error_m_s[0], 0.0, exp.initial_error_m_s[2]), pitch=th0,
                       omega_B=(exp.lateral_perturbation_rad_ms if exp.six_dof else 0.0, 0.0, 0.0))
    plant = FlyPlant(longitudinal=not exp.six_dof)
    sensors = vision_sensors(exp) if exp.sensors == "vision" else None
    timing = {}
    with tqdm(total=exp.duration_ms, unit="ms", desc="closed loop", delay=1.0, disable=not progress,
              bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} ms simulated [{elapsed}<{remaining}]") as bar:
        full = run_full_compiled(design, plant, ref, exp.duration_ms, Ts=Ts, state=st, progress=bar.update,
                                 sensors=sensors, timing=timing)
    period = 1.0 / f0
    summary = {
        "guf_version": __version__,
        "experiment": asdict(exp),
        "full_model": step_summary(full, ref, period),
        "stroke_averaged_model": step_summary(avg, ref, period),
        "linear_model": step_summary(lin, ref, period),
        "full_model_status": full.message,
        "sensors": exp.sensors,
        "wall_time_s": timing,
    }
    if exp.sensors == "vision":
        summary["vision_saturated_fraction"] = float(np.mean(full.extra["vision_saturated"]))
        summary["after_3000_ms"] = after(full, ref, 3000.0, period)
    return {"design": design, "lm": lm, "linear": lin, "averaged": avg, "full": full, "summary": summary,
            "reference": ref}


def to_dataset(out: dict, exp: StepExperiment) -> xr.Dataset:
    full, avg, lin = out["full"], out["averaged"], out["linear"]
    n = full.t.size

    def cut(r: LoopResult, k):
        v = r.state[:, k]
        return np.pad(v, (0, max(0, n - v.size)), constant_values=np.nan)[:n]

    ds = xr.Dataset(
        {
            "x_dot_set_point": ("time", full.x_des, {"units": "m/s", "long_name": "forward speed set point (after shaping)"}),
            "x_dot": ("time", full.state[:, 0], {"units": "m/s", "long_name": "forward speed, full model"}),
            "z_dot": ("time", full.state[:, 1], {"units": "m/s", "long_name": "vertical speed, full model"}),
            "theta": ("time", full.state[:, 2], {"units": "rad", "long_name": "pitch (nose down), full model"}),
            "theta_dot": ("time", full.state[:, 3], {"units": "rad/ms", "long_name": "pitch rate, full model"}),
            "x_dot_estimate": ("time", full.estimate[:, 0], {"units": "m/s", "long_name": "forward speed estimate"}),
            "z_dot_estimate": ("time", full.estimate[:, 1], {"units": "m/s", "long_name": "vertical speed estimate"}),
            "theta_estimate": ("time", full.estimate[:, 2], {"units": "rad", "long_name": "integrated haltere pitch rate"}),
            "phi": ("time", full.command[:, 0], {"units": "rad", "long_name": "mean stroke angle command (total)"}),
            "f": ("time", full.command[:, 1], {"units": "kHz", "long_name": "wingbeat frequency command (total)"}),
            "phi_feedforward": ("time", full.command[:, 2], {"units": "rad", "long_name": "mean stroke feedforward"}),
            "f_feedforward": ("time", full.command[:, 3], {"units": "kHz", "long_name": "frequency feedforward"}),
            "saturated": ("time", full.saturated.astype(np.int8), {"units": "1", "long_name": "command clipped"}),
            "position": (("time", "axis"), full.position, {"units": "mm", "long_name": "body CG position"}),
            "x_dot_averaged_model": ("time", cut(avg, 0), {"units": "m/s", "long_name": "forward speed, stroke-averaged model"}),
            "z_dot_averaged_model": ("time", cut(avg, 1), {"units": "m/s"}),
            "theta_averaged_model": ("time", cut(avg, 2), {"units": "rad"}),
            "x_dot_linear_model": ("time", cut(lin, 0), {"units": "m/s", "long_name": "forward speed, linearised model"}),
            "theta_linear_model": ("time", cut(lin, 2), {"units": "rad"}),
        },
        coords={"time": ("time", full.t, {"units": "ms"}), "axis": ["x", "y", "z"]},
        attrs={"guf_version": __version__, "experiment": json.dumps(asdict(exp)),
               "design": json.dumps(out["design"].to_dict(), default=float),
               "summary": json.dumps(out["summary"], default=float), "status": full.message,
               "sensors": (f"{exp.sensors}: " + ("true velocities" if exp.sensors == "ideal" else
                                                  "eye (642 receptors, head level) in the corridor -> 1920 EMDs -> "
                                                  "matched filters -> eq. 18") +
                           "; haltere = true pitch rate, integrated for pitch")},
    )
    return ds


def figures(out: dict, folder: Path) -> None:
    full, avg, lin = out["full"], out["averaged"], out["linear"]
    t = full.t
    # Fig. 8 style
    fig, ax = figure(3, 1, width=5.5, height=6.0, sharex=True)
    ax[0, 0].plot(t, full.x_des, "r", label="set point")
    ax[0, 0].plot(t, full.state[:, 0], "b", lw=0.6, label="actual")
    lab = "visual estimate" if full.extra.get("sensors") == "vision" else "estimate (ideal)"
    ax[0, 0].plot(t, full.estimate[:, 0], "g", lw=0.6, alpha=0.7, label=lab)
    ax[0, 0].set_ylabel("x vel (m/s)")
    ax[0, 0].set_ylim(-0.2, 0.45)
    ax[0, 0].legend(loc="lower right")
    ax[1, 0].plot(t, full.state[:, 1], "b", lw=0.6, label="actual")
    ax[1, 0].plot(t, full.estimate[:, 1], "g", lw=0.6, alpha=0.7, label=lab)
    ax[1, 0].set_ylabel("z vel (m/s)")
    ax[1, 0].set_ylim(-0.1, 0.1)
    ax[2, 0].plot(t, np.degrees(full.state[:, 2]), "b", lw=0.6, label="actual")
    ax[2, 0].plot(t, np.degrees(full.estimate[:, 2]), "g", lw=0.6, alpha=0.7, label="integrated haltere rate")
    ax[2, 0].set_ylabel("θ (deg)")
    ax[2, 0].set_ylim(-20, 25)
    ax[2, 0].set_xlabel("time (ms)")
    ax[2, 0].legend(loc="lower right")
    save(fig, folder / "fig8.png")
    # Fig. 9 style
    fig, ax = figure(2, 1, width=5.5, height=4.4, sharex=True)
    ax[0, 0].plot(t, full.command[:, 1] * 1e3, "b", lw=0.8, label="total command")
    ax[0, 0].plot(t, full.command[:, 3] * 1e3, "g", lw=1.2, label="feedforward component")
    ax[0, 0].set_ylabel("f (Hz)")
    ax[0, 0].set_ylim(150, 260)
    ax[0, 0].legend(loc="lower right")
    ax[1, 0].plot(t, np.degrees(full.command[:, 0]), "b", lw=0.8)
    ax[1, 0].plot(t, np.degrees(full.command[:, 2]), "g", lw=1.2)
    ax[1, 0].set_ylabel("φ (deg)")
    ax[1, 0].set_ylim(-10, 10)
    ax[1, 0].set_xlabel("t (ms)")
    save(fig, folder / "fig9.png")
    # linear vs stroke-averaged vs full
    fig, ax = figure(2, 1, width=5.5, height=4.4, sharex=True)
    ax[0, 0].plot(t, full.x_des, "r", lw=0.8, label="set point")
    ax[0, 0].plot(lin.t, lin.state[:, 0], "k--", label="linear model")
    ax[0, 0].plot(avg.t, avg.state[:, 0], "C1", label="stroke-averaged model")
    ax[0, 0].plot(t, full.state[:, 0], "C0", lw=0.5, alpha=0.8, label="full flapping model")
    ax[0, 0].set_ylabel("x vel (m/s)")
    ax[0, 0].legend(loc="lower right")
    ax[1, 0].plot(lin.t, np.degrees(lin.state[:, 2]), "k--")
    ax[1, 0].plot(avg.t, np.degrees(avg.state[:, 2]), "C1")
    ax[1, 0].plot(t, np.degrees(full.state[:, 2]), "C0", lw=0.5, alpha=0.8)
    ax[1, 0].set_ylabel("θ (deg)")
    ax[1, 0].set_xlabel("time (ms)")
    save(fig, folder / "comparison.png")


def write(out: dict, exp: StepExperiment, folder: Path) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_netcdf(folder / "results.nc", to_dataset(out, exp))
    figures(out, folder)
    atomic_write_json(folder / "summary.json", out["summary"])
