"""guf: a Python Grand Unified Fly for closed-loop fruit-fly flight.

The entry points a user needs are importable from here (``guf.FlyModel``, ``from guf import fly``); each is
imported from its module on first use (PEP 562), so ``import guf`` itself stays cheap (no numpy, numba or
python-control). Units inside guf are mg, mm, ms and rad (see :mod:`guf.conventions`).

* the flapping fly: FlyModel, WingCommand, averaged_wrench, hover_trim; FlyPlant, PlantState,
  initial_state and fly (open-loop flight);
* the design model: LongitudinalModel, trim, linearisation_at, envelope; the controller:
  ControllerDesign, design_from_model, paper_preset, analysis, margins;
* motion vision: Eye, make_scene;
* the closed loop: Loop (its blocks), LoopState, simulate, LoopResult; the blocks StepReference,
  PiecewiseReference, IdealSensors, VisionSensor, LinearController (and the Controller protocol),
  ComparisonModel; one-call loops run_full, run_averaged, run_linear;
* experiments: ExperimentConfig, load (a config file), validate, preset, run and write (one run),
  load_spec and run_sweep (sweeps);
* learning: FlyEnv, FlyVectorEnv (Gymnasium environments), TaskConfig (guf.learn.ars.learn is ``guf learn``).
  Importing guf registers its tasks with Gymnasium as ``guf/<name>`` (guf.learn.registry) once gymnasium is
  imported too, before or after guf, without importing it here.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

from guf._version import __version__

#: public name -> the module that defines it (imported on first access)
_API = {
    # the flapping fly (guf.plant)
    "FlyModel": "guf.plant.model",
    "averaged_wrench": "guf.plant.model",
    "WingCommand": "guf.plant.kinematics",
    "hover_trim": "guf.plant.forces",
    "FlyPlant": "guf.plant.flyplant",
    "PlantState": "guf.plant.flyplant",
    "initial_state": "guf.plant.flyplant",
    "fly": "guf.plant.simulate",
    # the design model and the controller (guf.design)
    "LongitudinalModel": "guf.design.averaged",
    "trim": "guf.design.linear",
    "linearisation_at": "guf.design.linear",
    "envelope": "guf.design.linear",
    "ControllerDesign": "guf.design.controller",
    "design_from_model": "guf.design.controller",
    "paper_preset": "guf.design.controller",
    "analysis": "guf.design.controller",
    "margins": "guf.design.controller",
    # motion vision (guf.vision)
    "Eye": "guf.vision.eye",
    "make_scene": "guf.vision.scene",
    "discretise": "guf.design.controller",
    # the closed loop (guf.loop): blocks, loops, results
    "Loop": "guf.loop.system",
    "LoopState": "guf.loop.system",
    "ComparisonModel": "guf.loop.system",
    "copy_state": "guf.loop.system",
    "simulate": "guf.loop.run",
    "LoopResult": "guf.loop.result",
    "Controller": "guf.loop.controller",
    "LinearController": "guf.loop.controller",
    "StepReference": "guf.loop.reference",
    "PiecewiseReference": "guf.loop.reference",
    "IdealSensors": "guf.loop.sensors",
    "VisionSensor": "guf.loop.sensors",
    "run_full": "guf.loop.api",
    "run_averaged": "guf.loop.api",
    "run_linear": "guf.loop.api",
    # experiments (guf.experiments)
    "ExperimentConfig": "guf.experiments.config",
    "load": "guf.experiments.config",
    "validate": "guf.experiments.config",
    "preset": "guf.experiments.presets",
    "run": "guf.experiments.run",
    "write": "guf.experiments.run",
    "RunOutput": "guf.experiments.run",
    "load_spec": "guf.experiments.sweep",
    "run_sweep": "guf.experiments.sweep",
    # learning (guf.learn)
    "FlyEnv": "guf.learn.env",
    "FlyVectorEnv": "guf.learn.env",
    "TaskConfig": "guf.learn.config",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """The public name ``name`` from its module (imported now, then cached in this module)."""
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module 'guf' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """This module's attributes and the public names not yet imported."""
    return sorted(set(globals()) | set(__all__))


# ---------------------------------------------------------------------------------- Gymnasium registration
def _register_gym() -> None:
    from guf.learn.registry import register_tasks

    register_tasks()


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    """Registers guf's tasks right after gymnasium is first imported (gymnasium is not imported by guf)."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _register_gym()

        spec.loader.exec_module = exec_module
        return spec


if "gymnasium" in sys.modules:
    _register_gym()
elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _AfterGymnasium())
