"""The paper's experiment (§V, Figs. 8-9): vision-guided forward flight on the flapping fly.

The full flapping fly in the corridor, its forward and vertical speed estimated by
its own eye (head level), 1920 EMDs and the matched filters, pitch from the
integrated haltere rate, and the nested controller commanding wingbeat frequency
and mean stroke angle. The step from 0 to 0.25 m/s at 1000 ms, 5000 ms in all.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from guf.experiments.step import StepExperiment, run, write
from guf.io import atomic_write_text

PAPER_EXPERIMENT = StepExperiment(sensors="vision")


def report(summary: dict) -> str:
    a = summary.get("after_3000_ms", {})
    f = summary["full_model"]
    w = summary.get("wall_time_s", {})
    e = summary["experiment"]
    tot = (w.get("plant_and_controller_s", 0.0) + w.get("sensors_s", 0.0)) if w else float("nan")
    rows = [
        ("visual estimate after 3000 ms", "converges to the set point", f"mean {a.get('estimate_error_mean_m_s', float('nan')):+.4f} m/s; "
         f"max abs error {a.get('estimate_error_max_averaged_m_s', float('nan')):.4f} (5-beat mean) / {a.get('estimate_error_max_raw_m_s', float('nan')):.4f} m/s (raw)", "≤ 0.02 m/s"),
        ("true speed after 3000 ms", "slightly offset from the set point", f"mean {a.get('true_error_mean_m_s', float('nan')):+.4f} m/s; "
         f"max abs error {a.get('true_error_max_averaged_m_s', float('nan')):.4f} (5-beat mean) / {a.get('true_error_max_raw_m_s', float('nan')):.4f} m/s (raw)", "≤ 0.05 m/s"),
        ("vertical speed, whole run", "kept very small", f"max |ż| {f['max_abs_z_dot_m_s']:.4f} m/s", "≤ 0.05 m/s"),
        ("pitch", "feedforward θ* 2.2° → 12.4° (eq. 16); Fig. 8 axis ±20°", f"{f['theta_range_deg'][0]:.1f} to {f['theta_range_deg'][1]:.1f}°", ""),
        ("wingbeat frequency", "feedforward f* 220.9 → 216.2 Hz (eq. 15); Fig. 9 axis 150-250 Hz", f"{f['f_range_hz'][0]:.0f} to {f['f_range_hz'][1]:.0f} Hz", "150-260 Hz"),
        ("mean stroke angle", "feedforward φ* −7.2° → −4.4° (eq. 15); Fig. 9 axis ±10°", f"{f['phi_range_deg'][0]:.1f} to {f['phi_range_deg'][1]:.1f}°", "±20°"),
        ("rise time (10-90 %, 5-beat mean)", "937 ms for the linear design (REFERENCE.md)", f"{f['rise_time_ms']:.0f} ms" if f["rise_time_ms"] else "—", ""),
    ]
    L = ["# The paper's experiment: vision-guided forward flight (Epstein et al. 2007, §V, Figs. 8-9)", "",
         f"Step 0 → {e['speed_m_s']} m/s at {e['step_at_ms']:.0f} ms (shaped by a {e['smoothing_ms']:.0f} ms lag, "
         f"docs/controller.md), {e['duration_ms']:.0f} ms, sensors: {summary['sensors']}, "
         f"{'6 DOF' if e['six_dof'] else 'held in the x-z plane'}, controller '{e['preset']}' at {e['control_dt_ms']:g} ms, "
         f"vision at {1000 / e['vision_dt_ms']:.0f} Hz, forward estimate through a {e.get('forward_lowpass_ms', 0):.0f} ms first-order lag.", "",
         "| quantity | paper | guf | required (issue 8) |", "|---|---|---|---|"]
    L += [f"| {a_} | {b} | {c} | {d} |" for a_, b, c, d in rows]
    L += ["", f"Full model: {summary['full_model_status']}. Vision estimates saturated (flagged, clipped) in "
              f"{summary.get('vision_saturated_fraction', 0.0) * 100:.1f} % of the updates.", "",
          "![Fig. 8](fig8.png)", "", "![Fig. 9](fig9.png)", "", "![linear, stroke-averaged and full models](comparison.png)",
          "", f"Wall time of the full-model loop: {tot:.2f} s ({parts})."  # noqa
          if (parts := ", ".join("%s %.2f s" % (k.replace("_s", ""), v) for k, v in w.items())) else "", ""]
    return "\n".join(L)


def run_paper(out: Path, exp: StepExperiment = PAPER_EXPERIMENT, progress: bool = True) -> dict:
    res = run(exp, progress=progress)
    write(res, exp, out)
    atomic_write_text(Path(out) / "report.md", report(res["summary"]))
    return res


def experiment(**kw) -> StepExperiment:
    return replace(PAPER_EXPERIMENT, **kw)
