"""Named experiments as configs: every experiment guf runs is an ExperimentConfig, and these are its presets.

* ``paper``: the paper's experiment (§V, Figs. 8-9): the vision-guided step 0 -> 0.25 m/s at 1000 ms on the
  flapping fly in the corridor, 5000 ms, compared with the stroke-averaged and linear models. It is the
  default config (``guf config default`` prints it; examples/paper.toml is it).
* ``step``: the same step with ideal sensors (true velocities; pitch from the integrated haltere rate).

``guf run NAME`` is exactly ``guf run`` of the preset's TOML (the same results.nc bit for bit).
"""

from __future__ import annotations

from guf.errors import GufError
from guf.experiments.config import ExperimentConfig, set_path, validate

PRESETS = {
    "paper": {},
    "step": {"name": "step", "sensors.kind": "ideal"},
}


def preset(name: str, **overrides) -> ExperimentConfig:
    """The preset ``name`` with dotted-path overrides (``preset("paper", **{"reference.speed_m_s": 0.2})``)."""
    if name not in PRESETS:
        raise GufError(f"unknown experiment preset {name!r}; choose one of {', '.join(sorted(PRESETS))}")
    data = ExperimentConfig().to_dict()
    for k, v in {**PRESETS[name], **overrides}.items():
        data = set_path(data, k, v)
    return validate(data, source=f"preset {name!r}")
