"""One-call closed loops of a controller design on each plant (built on guf.loop.system.Loop).

* :func:`run_full`: the full flapping model (guf.plant.flyplant.FlyPlant) on ideal or vision sensors;
* :func:`run_averaged`: the stroke-averaged design model (guf.design.averaged.LongitudinalModel);
* :func:`run_linear`: the linearisation the design was made on.

``compiled`` chooses the loop (default: the compiled one; the readable one with ``compiled=False`` or for a
Python controller); ``rate_delay`` delays the haltere's pitch-rate signal by whole controller steps.
"""

from __future__ import annotations

import numpy as np

from guf.loop.controller import LinearController
from guf.loop.result import LoopResult
from guf.loop.run import simulate
from guf.loop.sensors import IdealSensors
from guf.loop.system import ComparisonModel, Loop


def controller_of(design, Ts: float, method: str = "tustin", controller=None):
    """``controller`` if given, else the design's nested controller discretised at Ts (ms)."""
    return controller if controller is not None else LinearController.from_design(design, Ts, method)


def run_full(design, plant, reference, duration_ms: float, Ts: float = 1.0, state=None, method: str = "tustin",
             rate_delay: int = 0, progress=None, theta_hat0: float | None = None, sensors=None,
             timing: dict | None = None, compiled: bool | None = None, controller=None) -> LoopResult:
    """Fly the full flapping model ``plant`` with the design's nested controller (or ``controller``) at Ts (ms).

    ``state``: the plant's start (guf.plant.flyplant.PlantState; default the feedforward trim pitch of the
    first set point); ``sensors``: IdealSensors (default) or guf.loop.sensors.VisionSensor; pitch is always
    the integrated haltere rate, its estimate starting at ``theta_hat0`` (default the true pitch).
    """
    loop = Loop(reference, controller_of(design, Ts, method, controller), plant, sensors or IdealSensors(), Ts,
                rate_delay)
    return simulate(loop, duration_ms, loop.initial_state(state, theta_hat0), compiled=compiled, progress=progress,
                    timing=timing)


def run_full_compiled(design, plant, reference, duration_ms: float, **kw) -> LoopResult:
    """:func:`run_full` in the compiled loop."""
    return run_full(design, plant, reference, duration_ms, compiled=True, **kw)


def run_model(design, model: ComparisonModel, reference, duration_ms: float, Ts: float = 1.0, x0=None,
              method: str = "tustin", rate_delay: int = 0, compiled: bool | None = None,
              controller=None) -> LoopResult:
    """The same loop on a longitudinal comparison model, from x0 = (x_dot, z_dot, theta, theta_dot)
    (default: (x_des(0), 0, theta*(x_des(0)), 0))."""
    from guf.plant.flyplant import PlantState

    loop = Loop(reference, controller_of(design, Ts, method, controller), model, IdealSensors(), Ts, rate_delay)
    start = None if x0 is None else PlantState(np.asarray(x0, float).copy())
    return simulate(loop, duration_ms, loop.initial_state(start), compiled=compiled)


def run_averaged(design, lm, reference, duration_ms: float, substeps: int = 1, **kw) -> LoopResult:
    """The loop on the stroke-averaged design model ``lm`` (guf.design.averaged.LongitudinalModel)."""
    return run_model(design, ComparisonModel.averaged(lm, substeps), reference, duration_ms, **kw)


def run_linear(design, reference, duration_ms: float, substeps: int = 1, **kw) -> LoopResult:
    """The loop on the linearisation the design was made on: dx/dt = A (x - X*) + B (u - U*)."""
    return run_model(design, ComparisonModel.linear(design.lin, substeps), reference, duration_ms, **kw)
