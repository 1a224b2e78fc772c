"""Learning tasks as configs: a typed, validated description of one task and its learner (TOML at the edge).

A task (:class:`TaskConfig`) is the flapping fly (planar or 6 DOF), what it must do (``task.kind``: hover hold,
forward-speed tracking, recovery from torque pulses, corridor flight with vision), how it is started (random
perturbations about the hover trim), what it observes (``observation.sources``), how it is rewarded
(``reward``) and when an episode ends (``termination``: loss of control, or the episode's duration). The
``learner`` section configures ``guf learn`` (augmented random search, :mod:`guf.learn.ars`), ``evaluation``
the fixed episodes a policy is judged on. The tasks registered with Gymnasium are TOML files of this schema
(``guf/learn/tasks/*.toml``, :data:`guf.learn.registry.TASKS`); ``guf config check`` checks one like an
experiment config.

Units are in the field names (``_ms``, ``_mm``, ``_m_s``, ``_deg``, ``_hz``, ``_uNm``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from guf.experiments.config import ConfigError, EyeConfig, Finite, SceneConfig, Section
from guf.fields import validate_as
from guf.loop.monitor import Envelope
from guf.learn.registry import TASKS

#: the observation sources that need the eye
VISION_SOURCES = frozenset({"vision", "receptors", "emd"})


class StartConfig(Section):
    """Random perturbations of each episode's start about the hover trim (uniform in +-each value)."""

    position_mm: Finite = Field(0.5, ge=0.0, le=10.0, description="each axis of the body CG's offset (mm)")
    velocity_m_s: Finite = Field(0.02, ge=0.0, le=0.3, description="each axis of the velocity (m/s)")
    attitude_deg: Finite = Field(2.0, ge=0.0, le=45.0, description="pitch about the trim pitch (and roll, yaw "
                                 "in 6 DOF), deg")
    rate_deg_s: Finite = Field(0.0, ge=0.0, le=2000.0, description="each body rate (deg/s)")


class SpeedConfig(Section):
    """The forward-speed set points of speed tracking and corridor flight: hover (0) for the first ``hold_ms``,
    then a new set point uniform in [min_m_s, max_m_s] every ``hold_ms``."""

    min_m_s: Finite = Field(0.0, ge=0.0, le=0.5)
    max_m_s: Finite = Field(0.3, ge=0.0, le=0.5)
    hold_ms: Finite = Field(250.0, gt=0.0, le=60000.0)

    @model_validator(mode="after")
    def _order(self):
        if self.max_m_s < self.min_m_s:
            raise ValueError(f"max_m_s ({self.max_m_s:g}) is below min_m_s ({self.min_m_s:g})")
        return self


class PulseConfig(Section):
    """The torque pulses of perturbation recovery: one square pulse per episode about a body axis drawn from
    ``axes``, starting uniform in ``start_ms``, of signed amplitude uniform in +-``amplitude_uNm`` (uN*m),
    lasting ``duration_ms``."""

    axes: tuple[Literal["roll", "pitch", "yaw"], ...] = ("pitch",)
    start_ms: tuple[Finite, Finite] = (100.0, 300.0)
    duration_ms: Finite = Field(5.0, gt=0.0, le=100.0)
    amplitude_uNm: tuple[Finite, Finite] = Field((0.001, 0.003), description="the range of |amplitude| (uN*m)")

    @model_validator(mode="after")
    def _ranges(self):
        if not self.axes:
            raise ValueError("axes: give at least one of roll, pitch, yaw")
        lo, hi = self.start_ms
        if not (0.0 <= lo <= hi):
            raise ValueError(f"start_ms: need 0 <= first <= second, got {list(self.start_ms)}")
        a, b = self.amplitude_uNm
        if not (0.0 <= a <= b <= 0.5):
            raise ValueError(f"amplitude_uNm: need 0 <= first <= second <= 0.5, got {list(self.amplitude_uNm)}")
        return self


class TaskSection(Section):
    """What the fly must do, in which plant, at which control rate."""

    kind: Literal["hover", "speed", "perturbation", "corridor"] = Field(
        "hover", description="hover: hold position and attitude; speed: track forward-speed set points; "
        "perturbation: hover through a torque pulse; corridor: speed tracking in the corridor, seen by the eye")
    six_dof: bool = Field(False, description="free flight in 6 DOF (default: held in the x-z plane, as the paper)")
    duration_ms: Finite = Field(1000.0, gt=0.0, le=60000.0, description="an episode's length (truncation)")
    control: Literal["wingbeat", "fixed"] = Field("wingbeat", description="one action per wingbeat (at the "
                                                  "commanded frequency), or at control_rate_hz")
    control_rate_hz: Finite = Field(200.0, ge=20.0, le=5000.0)
    start_height_mm: Finite = Field(60.0, gt=0.0, le=1000.0)
    start: StartConfig = Field(default_factory=StartConfig)
    speed: SpeedConfig = Field(default_factory=SpeedConfig)
    pulse: PulseConfig = Field(default_factory=PulseConfig)


class RewardConfig(Section):
    """The reward of one step, per 5 ms of flight (a step of dt ms earns dt / 5 times it):
    ``alive - sum_k weight_k (1 - exp(-(error_k / scale_k)^2)) - action_weight |du|^2`` over the position error
    (mm), the attitude error (deg, from the trim), the forward-speed error (m/s; speed and corridor tasks), the
    vertical speed (m/s) and the body rates (deg/s); du is the action's distance from the hover trim, each mode
    as a fraction of its half range. Each error's cost is quadratic near zero and never more than its weight, so
    while the weights sum to less than ``alive`` every step flown earns more than losing control does."""

    alive: Finite = Field(1.0, ge=0.0)
    position_weight: Finite = Field(0.25, ge=0.0)
    position_scale_mm: Finite = Field(2.0, gt=0.0)
    attitude_weight: Finite = Field(0.25, ge=0.0)
    attitude_scale_deg: Finite = Field(5.0, gt=0.0)
    speed_weight: Finite = Field(0.0, ge=0.0)
    speed_scale_m_s: Finite = Field(0.05, gt=0.0)
    climb_weight: Finite = Field(0.0, ge=0.0)
    climb_scale_m_s: Finite = Field(0.05, gt=0.0)
    rate_weight: Finite = Field(0.0, ge=0.0)
    rate_scale_deg_s: Finite = Field(500.0, gt=0.0)
    action_weight: Finite = Field(0.01, ge=0.0)


class TerminationConfig(Section):
    """When the fly has lost control (the episode ends, terminated): the plant's own stops (turned over,
    diverged), the attitude beyond ``max_attitude_deg`` from the trim, the position beyond
    ``max_position_error_mm`` from its target (hover and perturbation tasks), the body below the floor."""

    max_attitude_deg: Finite = Field(Envelope.max_attitude_deg, gt=0.0, le=180.0,
                                     description="guf.loop.monitor's envelope, by default")
    max_position_error_mm: Finite = Field(20.0, gt=0.0, le=10000.0)
    max_speed_error_m_s: Finite = Field(0.5, gt=0.0, le=5.0, description="speed and corridor tasks")


class ObservationConfig(Section):
    """What the policy sees, concatenated in this order (guf.learn.batch documents each entry and its unit):
    state (ideal: the errors of position, attitude, velocity, body rates), halteres (the body rates averaged over
    the step and their integral since the start, as the paper's haltere), vision (the eye's forward and vertical
    velocity estimates), receptors (the 642 receptor values), emd (the EMD outputs). The speed tasks add the set
    point and the forward-speed error from the sources' own estimate."""

    sources: tuple[Literal["state", "halteres", "vision", "receptors", "emd"], ...] = ("state",)

    @field_validator("sources")
    @classmethod
    def _unique(cls, v):
        if not v:
            raise ValueError("give at least one observation source")
        if len(set(v)) != len(v):
            raise ValueError(f"an observation source is listed twice: {list(v)}")
        return v


class PlantSection(Section):
    """The flapping model's numerics (guf.plant.flyplant)."""

    steps_per_beat: int = Field(40, ge=8, le=4000)
    method: Literal["rk4", "rk2", "euler"] = "rk4"
    strips: int = Field(20, ge=1, le=200)
    coefficients: Literal["fmech", "dickinson1999"] = "fmech"


class SensorsSection(Section):
    """The eye's frame rate and EMDs, for the vision sources."""

    vision_rate_hz: Finite = Field(200.0, ge=50.0, le=2000.0)
    emd_tau_ms: Finite = Field(35.0, gt=1.0, le=500.0)


class LearnerConfig(Section):
    """Augmented random search (Mania et al. 2018, ARS V2-t: observation normalisation, the top directions) of a
    linear policy: ``directions`` perturbations per iteration, each flown + and - on the same episode, the best
    ``top`` kept, step ``step_size``, exploration noise ``noise`` (in action half ranges per normalised
    observation)."""

    method: Literal["ars"] = "ars"
    iterations: int = Field(300, ge=1, le=100000)
    directions: int = Field(8, ge=1, le=1024)
    top: int = Field(4, ge=1, le=1024)
    step_size: Finite = Field(0.02, gt=0.0, le=10.0)
    noise: Finite = Field(0.03, gt=0.0, le=10.0)
    episodes_per_direction: int = Field(1, ge=1, le=64)
    eval_every: int = Field(5, ge=1, le=100000)
    checkpoint_every: int = Field(5, ge=1, le=100000)
    stop_when_solved: bool = Field(True, description="stop once an evaluation solves the task")
    max_wall_s: Finite = Field(1800.0, gt=0.0, description="stop after this much wall time (s)")
    threads: int = Field(0, ge=0, le=256, description="threads of the compiled batch (0: numba's default)")

    @model_validator(mode="after")
    def _top(self):
        if self.top > self.directions:
            raise ValueError(f"top ({self.top}) is more than directions ({self.directions})")
        return self


class EvaluationConfig(Section):
    """The fixed episodes a policy is judged on (seeds ``seed``, ``seed + 1``, ...): solved when every one runs to
    its end within ``position_mm`` of its target and ``attitude_deg`` of the trim attitude throughout (hover and
    perturbation tasks; after the pulse's ``settle_ms`` in perturbation), or within ``speed_error_m_s`` of the
    set point after ``settle_ms`` of each set point (speed and corridor tasks)."""

    episodes: int = Field(20, ge=1, le=10000)
    seed: int = Field(1_000_000, ge=0)
    position_mm: Finite = Field(2.0, gt=0.0)
    attitude_deg: Finite = Field(5.0, gt=0.0)
    speed_error_m_s: Finite = Field(0.05, gt=0.0)
    settle_ms: Finite = Field(150.0, ge=0.0)


class TaskConfig(Section):
    """A learning task and its learner (see the module's docstring)."""

    name: str = Field("task", min_length=1, max_length=100)
    seed: int = Field(0, ge=0, description="the learner's seed (episodes' seeds come from it)")
    task: TaskSection = Field(default_factory=TaskSection)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    termination: TerminationConfig = Field(default_factory=TerminationConfig)
    observation: ObservationConfig = Field(default_factory=ObservationConfig)
    plant: PlantSection = Field(default_factory=PlantSection)
    scene: SceneConfig = Field(default_factory=SceneConfig)
    eye: EyeConfig = Field(default_factory=EyeConfig)
    sensors: SensorsSection = Field(default_factory=SensorsSection)
    learner: LearnerConfig = Field(default_factory=LearnerConfig)
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)

    @model_validator(mode="after")
    def _consistent(self):
        t = self.task
        vision = VISION_SOURCES & set(self.observation.sources)
        if t.kind == "corridor" and "vision" not in self.observation.sources:
            raise ValueError("task.kind = 'corridor' is flight by vision: observation.sources must include 'vision'")
        if vision and t.six_dof:
            raise ValueError(f"observation.sources {sorted(vision)} need the eye, which these tasks fly in the "
                             "planar plant only (task.six_dof = false): in 6 DOF the ray-casting eye renders "
                             "at ~25-290 frames/s, too slow to learn on")
        if t.kind == "perturbation" and not t.six_dof and set(t.pulse.axes) != {"pitch"}:
            raise ValueError(f"task.pulse.axes {list(t.pulse.axes)}: a planar fly takes pitch pulses only")
        if t.kind == "perturbation" and t.pulse.start_ms[1] + t.pulse.duration_ms > t.duration_ms:
            raise ValueError(f"task.pulse.start_ms ends at {t.pulse.start_ms[1]:g} ms and the pulse lasts "
                             f"{t.pulse.duration_ms:g} ms: beyond the episode (task.duration_ms = {t.duration_ms:g})")
        return self

    @property
    def uses_vision(self) -> bool:
        """Whether an observation source needs the eye."""
        return bool(VISION_SOURCES & set(self.observation.sources))


def validate(data: dict, source: str = "task") -> TaskConfig:
    """A TaskConfig from plain data, or a ConfigError naming every bad field (one line)."""
    return validate_as(TaskConfig, data, source, "task config", ConfigError)


def loads(text: str, source: str = "task") -> TaskConfig:
    """A TaskConfig from TOML text."""
    from guf.io import parse_toml

    return validate(parse_toml(text, source, ConfigError, "task config"), source)


def load(path) -> TaskConfig:
    """Read and validate a task config file (TOML); ConfigError naming the file and the field."""
    from guf.io import read_toml_text

    return loads(read_toml_text(Path(path), ConfigError, "task config"), source=str(path))


def task_text(task_id: str) -> str:
    """The TOML text of a registered task (``HoverPlanar-v0`` or ``guf/HoverPlanar-v0``)."""
    name = task_id.removeprefix("guf/")
    if name not in TASKS:
        raise ConfigError(f"unknown task {task_id!r}; the registered tasks are "
                          + ", ".join(f"guf/{k}" for k in TASKS))
    return resources.files("guf.learn").joinpath("tasks", TASKS[name]).read_text("utf-8")


def task_config(task_id: str) -> TaskConfig:
    """The config of a registered task."""
    name = task_id.removeprefix("guf/")
    return loads(task_text(task_id), source=f"guf/{name}")


def config_of(spec) -> TaskConfig:
    """A TaskConfig from a TaskConfig, a registered task id, a TOML file path, or plain data (a dict)."""
    if isinstance(spec, TaskConfig):
        return spec
    if isinstance(spec, dict):
        return validate(spec)
    if isinstance(spec, (str, Path)):
        s = str(spec)
        if s.removeprefix("guf/") in TASKS or (s.startswith("guf/") and not Path(s).exists()):
            return task_config(s)
        return load(s)
    raise ConfigError(f"a task is a TaskConfig, a registered task id, a TOML file or a dict, got {spec!r}")


def with_overrides(cfg: TaskConfig, overrides: dict | None) -> TaskConfig:
    """``cfg`` with dotted-path overrides (``{"task.duration_ms": 500}``), validated again."""
    if not overrides:
        return cfg
    from guf.experiments.config import set_path

    data = cfg.model_dump(mode="json", exclude_unset=True)
    for k, v in overrides.items():
        data = set_path(data, k, v)
    return validate(data, source=f"{cfg.name} with overrides")
