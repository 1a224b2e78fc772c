"""The figures of a closed-loop run, drawn once from its dataset (so they can be redrawn from results.nc):
fig8.png (speeds and pitch: the paper's Fig. 8), fig9.png (the commands and their feedforward: Fig. 9) and,
with the comparison models, comparison.png (linear, stroke-averaged and full models)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw_run(ds, folder) -> list[str]:
    """Draw the run's figures into ``folder``; returns their file names."""
    from guf.plots import figure, save

    folder = Path(folder)
    t = ds["time"].values
    vision = ds.attrs.get("sensors") == "vision"
    lab = "visual estimate" if vision else "estimate (ideal)"
    wind = ds["wind"].values if "wind" in ds else None
    windy = wind is not None and np.any(wind != 0.0)
    n = 4 if windy else 3
    fig, ax = figure(n, 1, width=5.5, height=6.0 + (1.4 if windy else 0.0), sharex=True)
    ax[0, 0].plot(t, ds["x_dot_set_point"], "r", label="set point")
    ax[0, 0].plot(t, ds["x_dot"], "b", lw=0.6, label="actual")
    ax[0, 0].plot(t, ds["x_dot_estimate"], "g", lw=0.6, alpha=0.7, label=lab)
    ax[0, 0].set_ylabel("x vel (m/s)")
    ax[0, 0].set_ylim(-0.2, 0.45)
    ax[0, 0].legend(loc="lower right")
    ax[1, 0].plot(t, ds["z_dot"], "b", lw=0.6, label="actual")
    ax[1, 0].plot(t, ds["z_dot_estimate"], "g", lw=0.6, alpha=0.7, label=lab)
    ax[1, 0].set_ylabel("z vel (m/s)")
    ax[1, 0].set_ylim(-0.1, 0.1)
    ax[2, 0].plot(t, np.degrees(ds["theta"]), "b", lw=0.6, label="actual")
    ax[2, 0].plot(t, np.degrees(ds["theta_estimate"]), "g", lw=0.6, alpha=0.7, label="integrated haltere rate")
    ax[2, 0].set_ylabel("θ (deg)")
    ax[2, 0].set_ylim(-20, 25)
    ax[2, 0].legend(loc="lower right")
    if windy:
        for i, c in enumerate("xyz"):
            ax[3, 0].plot(t, wind[:, i], lw=0.8, label=f"wind {c}")
        ax[3, 0].set_ylabel("air (m/s)")
        ax[3, 0].legend(loc="upper right", fontsize=7)
    ax[n - 1, 0].set_xlabel("time (ms)")
    save(fig, folder / "fig8.png")
    fig, ax = figure(2, 1, width=5.5, height=4.4, sharex=True)
    ax[0, 0].plot(t, ds["f"], "b", lw=0.8, label="total command")
    ax[0, 0].plot(t, ds["f_feedforward"], "g", lw=1.2, label="feedforward component")
    ax[0, 0].set_ylabel("f (Hz)")
    ax[0, 0].set_ylim(150, 260)
    ax[0, 0].legend(loc="lower right")
    ax[1, 0].plot(t, np.degrees(ds["phi"]), "b", lw=0.8)
    ax[1, 0].plot(t, np.degrees(ds["phi_feedforward"]), "g", lw=1.2)
    ax[1, 0].set_ylabel("φ (deg)")
    ax[1, 0].set_ylim(-10, 10)
    ax[1, 0].set_xlabel("time (ms)")
    save(fig, folder / "fig9.png")
    names = ["fig8.png", "fig9.png"]
    if "x_dot_linear_model" in ds:
        fig, ax = figure(2, 1, width=5.5, height=4.4, sharex=True)
        ax[0, 0].plot(t, ds["x_dot_set_point"], "r", lw=0.8, label="set point")
        ax[0, 0].plot(t, ds["x_dot_linear_model"], "k--", label="linear model")
        ax[0, 0].plot(t, ds["x_dot_averaged_model"], "C1", label="stroke-averaged model")
        ax[0, 0].plot(t, ds["x_dot"], "C0", lw=0.5, alpha=0.8, label="full flapping model")
        ax[0, 0].set_ylabel("x vel (m/s)")
        ax[0, 0].legend(loc="lower right")
        ax[1, 0].plot(t, np.degrees(ds["theta_linear_model"]), "k--")
        ax[1, 0].plot(t, np.degrees(ds["theta_averaged_model"]), "C1")
        ax[1, 0].plot(t, np.degrees(ds["theta"]), "C0", lw=0.5, alpha=0.8)
        ax[1, 0].set_ylabel("θ (deg)")
        ax[1, 0].set_xlabel("time (ms)")
        save(fig, folder / "comparison.png")
        names.append("comparison.png")
    return names
