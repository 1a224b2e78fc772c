"""The result of a closed-loop run: named time series at the controller rate, and their dataset.

Internal units (mm, ms, rad, 1/ms); :meth:`LoopResult.to_xarray` converts at the edge (m/s = mm/ms, Hz) and
labels every variable with ``units`` and ``long_name``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guf.loop.signals import LOG, X_SIZE, Y_POS, Y_Q, Y_QUAT, Y_VX, Y_VZ
from guf.plant.flyplant import STATUS

#: the model names a result carries in its ``model`` field
FULL_MODEL = "full"


@dataclass
class LoopResult:
    """Time series at the controller rate (ms, mm/ms, rad, rad/ms, 1/ms), one row per control period.

    t (n,): the plant's clock at each period's start; state (n, 4): true x_dot, z_dot, theta, theta_dot;
    estimate (n, 3): x_hat, z_hat, theta_hat; command (n, 4): phi, f, phi_ff, f_ff (after limits);
    x_des (n,): set point; saturated (n,) bool: command clipped; position (n, 3) mm (full model only);
    status "ok" or the reason the run stopped; ``log`` the raw rows (guf.loop.signals.LOG);
    ``final_state`` the loop's state after the last period.
    """

    t: np.ndarray
    state: np.ndarray
    estimate: np.ndarray
    command: np.ndarray
    x_des: np.ndarray
    saturated: np.ndarray
    position: np.ndarray | None = None
    status: str = "ok"
    message: str = "completed"
    extra: dict = field(default_factory=dict)
    log: np.ndarray | None = None
    final_state: Any = None
    model: str = FULL_MODEL
    Ts: float = 1.0

    @classmethod
    def from_log(cls, loop, log: np.ndarray, status: int, final_state) -> "LoopResult":
        """The result of a run of ``loop`` from its log rows and final status (guf.loop.run)."""
        from guf.conventions import pitch_from_quat

        P = LOG.column(log, "plant")
        if loop.is_model:
            state = P[:, :X_SIZE].copy()
            position = None
            model = loop.plant.name
        else:
            pitch = np.array([pitch_from_quat(r[Y_QUAT:Y_QUAT + 4]) for r in P])
            state = np.column_stack([P[:, Y_VX], P[:, Y_VZ], pitch, P[:, Y_Q]]) if P.size else np.zeros((0, 4))
            position = P[:, Y_POS:Y_POS + 3].copy()
            model = FULL_MODEL
        col = lambda name: LOG.column(log, name)  # noqa: E731
        res = cls(col("t").copy(), state, np.column_stack([col("x_hat"), col("z_hat"), col("theta_hat")]),
                  np.column_stack([col("phi"), col("f"), col("phi_ff"), col("f_ff")]), col("x_des").copy(),
                  col("saturated") > 0.5, position, log=log, final_state=final_state, model=model, Ts=float(loop.Ts))
        res.extra["vision_saturated"] = col("sensor_saturated") > 0.5
        res.extra["sensors"] = getattr(loop.sensors, "name", type(loop.sensors).__name__)
        if status != 0:
            t_end = float(final_state.plant.t)
            if loop.is_model:
                res.status = "diverged"
                res.message = f"diverged at t = {t_end:.1f} ms"
            else:
                res.status = STATUS[status]
                res.message = f"diverged at t = {t_end:.3f} ms: {STATUS[status]}"
        return res

    @property
    def nominal_time(self) -> np.ndarray:
        """k Ts: the control periods' nominal start times (the plant's clock ``t`` agrees to ~1e-11 ms)."""
        return np.arange(self.t.size) * self.Ts

    def to_xarray(self, suffix: str = ""):
        """The time series as an xarray Dataset in edge units (m/s, rad, rad/ms, Hz, mm), on the nominal time
        axis; ``suffix`` is appended to every variable name (e.g. ``_linear_model``)."""
        import xarray as xr

        s = suffix
        what = "" if self.model == FULL_MODEL else f", {self.model.replace('_', '-')} model"
        v = {
            f"x_dot_set_point{s}": ("time", self.x_des, {"units": "m/s", "long_name": "forward speed set point"}),
            f"x_dot{s}": ("time", self.state[:, 0], {"units": "m/s", "long_name": f"forward ground speed{what}"}),
            f"z_dot{s}": ("time", self.state[:, 1], {"units": "m/s", "long_name": f"vertical ground speed (up){what}"}),
            f"theta{s}": ("time", self.state[:, 2], {"units": "rad",
                                                    "long_name": f"body pitch (positive nose down){what}"}),
            f"theta_dot{s}": ("time", self.state[:, 3], {"units": "rad/ms", "long_name": f"body pitch rate{what}"}),
            f"x_dot_estimate{s}": ("time", self.estimate[:, 0], {"units": "m/s",
                                                                "long_name": f"forward speed estimate{what}"}),
            f"z_dot_estimate{s}": ("time", self.estimate[:, 1], {"units": "m/s",
                                                                "long_name": f"vertical speed estimate{what}"}),
            f"theta_estimate{s}": ("time", self.estimate[:, 2], {"units": "rad", "long_name":
                                                                f"pitch estimate (integrated haltere rate){what}"}),
            f"phi{s}": ("time", self.command[:, 0], {"units": "rad", "long_name": f"mean stroke angle command{what}"}),
            f"f{s}": ("time", self.command[:, 1] * 1e3, {"units": "Hz",
                                                        "long_name": f"wingbeat frequency command{what}"}),
            f"phi_feedforward{s}": ("time", self.command[:, 2], {"units": "rad",
                                                                "long_name": f"mean stroke feedforward{what}"}),
            f"f_feedforward{s}": ("time", self.command[:, 3] * 1e3, {"units": "Hz",
                                                                    "long_name": f"frequency feedforward{what}"}),
            f"saturated{s}": ("time", self.saturated.astype(np.int8), {"units": "1",
                                                                      "long_name": f"command clipped{what}"}),
        }
        coords = {"time": ("time", self.nominal_time, {"units": "ms",
                                                       "long_name": "time at the start of a control period"})}
        if self.position is not None:
            v[f"position{s}"] = (("time", "axis"), self.position, {"units": "mm", "long_name": "body CG position, world"})
            coords["axis"] = ("axis", ["x", "y", "z"], {"long_name": "world axis (x forward, y left, z up)"})
        return xr.Dataset(v, coords=coords)
