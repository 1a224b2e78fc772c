"""Experiment configs: a typed, validated description of one closed-loop run (TOML at the edge).

Every run is described by an :class:`ExperimentConfig` (plant, scene, eye, sensors,
controller, reference, disturbances, duration, seed). The defaults are the paper's
experiment (Epstein et al. 2007 §V, as ``guf run paper``). Validation is pydantic's
(strict types, no unknown keys, ranges per field); every error names the field by
its dotted path, e.g. ``reference.speed_m_s: Input should be less than or equal to 0.5``.

Units are in the field names (``_ms``, ``_mm``, ``_m_s``, ``_deg``, ``_hz``).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from guf.errors import GufError
from guf.fields import Finite, Vec3, as_float, is_float, validate_as
from guf.io import safe_name


class ConfigError(GufError):
    """A config that does not validate: the message names every bad field."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True)

    @field_validator("*", mode="before")
    @classmethod
    def _ints_as_floats(cls, v, info):
        # TOML writes 5000 for 5000.0: accept integers where a float is declared (strict mode refuses them)
        # and TOML arrays where a tuple is declared (floats in it likewise)
        ann = cls.model_fields[info.field_name].annotation
        if is_float(ann):
            return as_float(v)
        if isinstance(v, (list, tuple)) and get_origin(ann) is tuple:
            items = get_args(ann)
            return tuple(as_float(x) if is_float(items[0]) else x for x in v)
        return v


#: the base of every config section (strict, frozen, no unknown keys; TOML integers accepted as floats), shared
#: by guf.learn.config's sections
Section = _Section


class PlantConfig(_Section):
    """The full flapping model (guf.plant.flyplant)."""

    six_dof: bool = Field(False, description="leave out-of-plane motion free (default: held in the x-z plane)")
    steps_per_beat: int = Field(40, ge=8, le=4000, description="RK4 steps per wingbeat (docs/integrator.md)")
    method: Literal["rk4", "rk2", "euler"] = "rk4"
    coefficients: Literal["fmech", "dickinson1999"] = "fmech"
    strips: int = Field(20, ge=1, le=200, description="blade elements per wing")
    start_height_mm: Finite = Field(60.0, gt=0.0, le=10000.0, description="start height above the floor (mm)")
    initial_velocity_m_s: Vec3 = Field((0.02, 0.0, 0.01), description="small initial error (x, y, z), m/s")
    initial_roll_rate_rad_ms: Finite = Field(0.0, ge=-1.0, le=1.0, description="lateral perturbation, 6 DOF only")
    max_tilt_deg: Finite = Field(90.0, gt=0.0, le=180.0, description="the plant stops as 'turned over' when the "
                                 "body's z axis tilts beyond this from the vertical (180: never; the monitor's "
                                 "analysis.max_attitude_deg still judges the run)")

    @field_validator("initial_velocity_m_s")
    @classmethod
    def _speed(cls, v):
        if math.hypot(*v) > 1.0:
            raise ValueError(f"initial speed {math.hypot(*v):.3g} m/s is beyond the model's envelope (1 m/s)")
        return v


#: the closed loop's corridor (guf.vision.filters.corridor_for_vision): the defaults of scene "corridor"
VISION_CORRIDOR = {"width_mm": 100.0, "floor_wavelength_mm": 100.0, "wall_wavelength_mm": 40.0}


class SceneConfig(_Section):
    """A scene from guf.vision.scene's registry (``params`` are its builder's keyword arguments), or a world
    (``world``: a preset of guf.vision.world.presets or a world file, docs/vision.md).

    For the corridor, parameters not given are the closed loop's corridor's (VISION_CORRIDOR), so
    changing one leaves the others as calibrated; other scenes take their builders' defaults."""

    name: str = "corridor"
    params: dict[str, float | int | str | bool] = Field(default_factory=dict)
    world: str | None = Field(None, description="a world instead of the named scene: a preset (corridor, arena, "
                              "wind-tunnel, landing-post, meadow, terrain-mesh) or a world file (TOML; a relative "
                              "path is relative to the working directory), rendered by the ray-casting renderer")

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data):
        if isinstance(data, dict) and data.get("name", "corridor") == "corridor" and data.get("world") is None:
            params = data.get("params")
            if params is None or isinstance(params, dict):  # anything else: pydantic names the field
                data = {**data, "params": {**VISION_CORRIDOR, **(params or {})}}
        return data

    @model_validator(mode="after")
    def _build(self):
        if self.world is not None:
            if {"name", "params"} & self.model_fields_set:
                raise ValueError("give scene.name (and scene.params) or scene.world, not both")
            from guf.vision.world.presets import world_of

            world_of(self.world)  # loaded (and kept) now; WorldError (a ValueError) names the file and the field
            return self
        from guf.vision.scene import make_scene

        make_scene(self.name, **self.params)  # raises UnknownSceneError / SceneError naming the problem
        return self

    def build(self):
        """The scene (guf.vision.scene.Scene; world frame, lengths in mm) made by ``make_scene(name, **params)``,
        or the world (guf.vision.world.spec.World) when ``world`` is given."""
        if self.world is not None:
            from guf.vision.world.presets import world_of

            return world_of(self.world)  # the same World as at validation (world_of keeps it)
        from guf.vision.scene import make_scene

        return make_scene(self.name, **self.params)


class EyeConfig(_Section):
    """The compound eye (guf.vision.eye.Eye): the receptor map (the 642-facet icosphere or a CSV of unit
    directions in the eye frame), the receptors' Gaussian acceptance angle (FWHM, deg), the head (held level
    or fixed to the body) and the receptor rendering method."""

    map: str = Field("icosphere", description="'icosphere' (642 facets) or the path of a CSV of unit vectors")
    acceptance_deg: Finite = Field(7.53, gt=1.0, lt=30.0, description="Gaussian acceptance FWHM")
    head: Literal["level", "body"] = "level"
    render: Literal["auto", "table", "world", "soft", "rings", "stripe"] = Field(
        "auto", description="receptor rendering (docs/vision.md): auto = the soft-rule tables of a floor or "
        "corridor while the head is level and heads along x (else world; a 6-DOF plant uses world throughout), "
        "world = the ray-casting renderer of any pose in any world, soft = the adaptive soft rule everywhere "
        "(slow), rings/stripe = fast approximate rules")

    @model_validator(mode="after")
    def _map(self):
        if self.map != "icosphere":
            self.build()  # a map file is read and checked now: `guf config check` refuses what a run would
        return self

    def build(self):
        """The eye (guf.vision.eye.Eye): the icosphere, or the map file read and checked (a ValueError says
        what is wrong with it), with the acceptance angle ``acceptance_deg`` (deg)."""
        from guf.vision.eye import Eye, EyeMapError

        if self.map == "icosphere":
            return Eye.icosphere(acceptance_deg=self.acceptance_deg)
        if not Path(self.map).is_file():
            raise ValueError(f"no eye map file {self.map!r}")
        try:
            return Eye.from_csv(self.map, acceptance_deg=self.acceptance_deg)
        except (EyeMapError, OSError, UnicodeDecodeError) as e:
            raise ValueError(str(e)) from None


class SensorsConfig(_Section):
    """The velocity sensing: vision (the eye's frames at ``vision_rate_hz`` Hz, EMDs of time constant
    ``emd_tau_ms`` ms, the matched filters and the eq. 18 inverses, the forward estimate low-passed by
    ``forward_lowpass_ms`` ms) or ideal (the plant's true velocities, mm/ms)."""

    kind: Literal["vision", "ideal"] = Field("vision", description="vision: eye -> EMDs -> matched filters; "
                                             "ideal: true velocities (the haltere is always the true pitch rate)")
    vision_rate_hz: Finite = Field(200.0, ge=50.0, le=2000.0)
    forward_lowpass_ms: Finite = Field(200.0, ge=0.0, le=5000.0, description="lag on the visual forward estimate")
    emd_tau_ms: Finite = Field(35.0, gt=1.0, le=500.0)


def _deep_tuple(v):
    """TOML arrays (nested) as tuples, integers as floats (matrix and polynomial fields)."""
    if isinstance(v, (list, tuple)):
        return tuple(_deep_tuple(x) for x in v)
    return as_float(v)


Matrix = tuple[tuple[Finite, ...], ...]


class GainsConfig(_Section):
    """Custom gains of the nested controller (guf.design.controller.ControllerDesign), each replacing the
    preset's: C_theta = K (s + zero) / (s + pole), C_x = ki / s, delta_f = -kz z_dot (mm, ms, rad, kHz)."""

    K: Finite | None = Field(None, gt=0.0, le=1e3, description="pitch-loop lead gain")
    zero: Finite | None = Field(None, gt=0.0, le=10.0, description="lead zero (rad/ms)")
    pole: Finite | None = Field(None, gt=0.0, le=100.0, description="lead roll-off pole (rad/ms)")
    ki: Finite | None = Field(None, ge=0.0, le=10.0, description="speed-loop integral gain")
    kz: Finite | None = Field(None, ge=0.0, le=100.0, description="altitude-rate gain (kHz per m/s)")


def check_state_space(ss, n_in: int, n_out: int, prefix: str, what: str) -> None:
    """A ValueError naming the first of the matrices ss = (A, B, C, D) (nested tuples) whose shape is not
    (n, n), (n, n_in), (n_out, n), (n_out, n_in) for n = len(A); ``prefix`` the fields' prefix, ``what`` the
    signals, both for the message."""
    n = len(ss[0])
    want = {"A": (n, n), "B": (n, n_in), "C": (n_out, n), "D": (n_out, n_in)}
    for name, m in zip("ABCD", ss):
        cols = {len(r) for r in m}
        got = (len(m), cols.pop() if len(cols) == 1 else (-1 if cols else want[name][1]))
        if got != want[name]:
            raise ValueError(f"{prefix}{name} must be {want[name][0]} x {want[name][1]} (n = {n} states; {what})")


class ControllerConfig(_Section):
    """The controller: the paper's nested loops (``kind = "nested"``: a preset's design, optionally with
    custom ``gains``), or a user's continuous-time linear controller from the error signals
    w = (x_des - x_hat, theta*(x_des) - theta_hat, z_dot_hat) to the feedback (phi_fb, f_fb) in paper units
    (mm, ms, rad, kHz): ``kind = "state_space"`` with matrices A (n x n), B (n x 3), C (2 x n), D (2 x 3), or
    ``kind = "transfer_function"`` with ``num`` and ``den``, 2 x 3 polynomials (highest power first, s in
    1/ms). Either way the preset's feedforward (paper eqs. 15-16) is added, and the controller is discretised
    at ``control_dt_ms`` by ``discretisation`` (guf.design.controller.discretise)."""

    preset: Literal["guf", "paper"] = Field("guf", description="designed on guf's model, or the paper's gains")
    kind: Literal["nested", "state_space", "transfer_function"] = "nested"
    gains: GainsConfig | None = None
    A: Matrix | None = None
    B: Matrix | None = None
    C: Matrix | None = None
    D: Matrix | None = None
    num: tuple[Matrix, ...] | None = None
    den: tuple[Matrix, ...] | None = None
    control_dt_ms: Finite = Field(1.0, ge=0.05, le=20.0)
    discretisation: Literal["tustin", "zoh", "foh", "backward_diff", "euler"] = "tustin"
    commands: Literal["period", "wingbeat"] = Field("period", description="period: the wings take a new command "
                                                    "every control period (the paper); wingbeat: the command is "
                                                    "latched once per wingbeat, as a fly sets its stroke")
    haltere_delay_steps: int = Field(0, ge=0, le=1000, description="delay of the haltere's pitch-rate signal, "
                                     "in control periods (delay-margin experiments)")

    @field_validator("A", "B", "C", "D", "num", "den", mode="before")
    @classmethod
    def _matrices(cls, v):
        return _deep_tuple(v)

    @model_validator(mode="after")
    def _linear(self):
        ss = (self.A, self.B, self.C, self.D)
        tf = (self.num, self.den)
        if self.kind != "nested" and self.gains is not None:
            raise ValueError("gains are for kind = 'nested'")
        if self.kind != "state_space" and any(m is not None for m in ss):
            raise ValueError("A, B, C, D are for kind = 'state_space'")
        if self.kind != "transfer_function" and any(m is not None for m in tf):
            raise ValueError("num and den are for kind = 'transfer_function'")
        if self.kind == "state_space":
            if any(m is None for m in ss):
                raise ValueError("kind = 'state_space' needs A, B, C and D")
            check_state_space(ss, 3, 2, "", "inputs e_x, e_theta0, z_dot; outputs phi_fb, f_fb")
        if self.kind == "transfer_function":
            if any(m is None for m in tf):
                raise ValueError("kind = 'transfer_function' needs num and den")
            for name, m in zip(("num", "den"), tf):
                if len(m) != 2 or any(len(r) != 3 for r in m) or any(len(p) == 0 for r in m for p in r):
                    raise ValueError(f"{name} must be 2 x 3 polynomials (outputs phi_fb, f_fb; inputs e_x, "
                                     "e_theta0, z_dot)")
            for i in range(2):
                for j in range(3):
                    d = list(self.den[i][j])
                    while d and d[0] == 0.0:
                        d.pop(0)
                    if not d:
                        raise ValueError(f"den[{i}][{j}] is zero")
                    nm = list(self.num[i][j])
                    while len(nm) > 1 and nm[0] == 0.0:
                        nm.pop(0)
                    if len(nm) > len(d):
                        raise ValueError(f"num[{i}][{j}] / den[{i}][{j}] is improper (more zeros than poles)")
        return self


class ReferenceConfig(_Section):
    """The forward-speed set point.

    ``kind = "step"`` (the paper's): ``before_m_s`` until ``step_at_ms``, then ``speed_m_s``, shaped by a
    first-order lag of ``smoothing_ms``. ``kind = "piecewise"``: linear through the points
    (``times_ms``, ``speeds_m_s``), held before the first and after the last."""

    kind: Literal["step", "piecewise"] = "step"
    speed_m_s: Finite = Field(0.25, ge=0.0, le=0.5, description="set point after the step (the design envelope)")
    before_m_s: Finite = Field(0.0, ge=0.0, le=0.5)
    step_at_ms: Finite = Field(1000.0, ge=0.0)
    smoothing_ms: Finite = Field(300.0, ge=0.0, le=10000.0, description="first-order shaping of the step")
    times_ms: tuple[Finite, ...] = Field((), description="piecewise: the points' times, increasing")
    speeds_m_s: tuple[Finite, ...] = Field((), description="piecewise: the set point at each time, 0-0.5 m/s")

    @model_validator(mode="after")
    def _points(self):
        if self.kind == "step":
            if self.times_ms or self.speeds_m_s:
                raise ValueError("times_ms and speeds_m_s are for kind = 'piecewise'")
            return self
        t, v = self.times_ms, self.speeds_m_s
        if not t or len(t) != len(v):
            raise ValueError(f"a piecewise reference needs as many speeds_m_s as times_ms (at least one), "
                             f"got {len(v)} and {len(t)}")
        if any(b <= a for a, b in zip(t, t[1:])) or t[0] < 0.0:
            raise ValueError(f"times_ms must be non-negative and increasing, got {list(t)}")
        bad = [x for x in v if not 0.0 <= x <= 0.5]
        if bad:
            raise ValueError(f"speeds_m_s must lie in the design envelope [0, 0.5] m/s, got {bad}")
        return self

    def build(self):
        """The set point as a function of time (ms -> m/s), as the closed loop takes it."""
        from guf.loop.reference import PiecewiseReference, StepReference

        if self.kind == "piecewise":
            return PiecewiseReference(self.times_ms, self.speeds_m_s)
        return StepReference(self.speed_m_s, self.step_at_ms, self.before_m_s, self.smoothing_ms)

    def max_speed(self) -> float:
        """The largest forward speed the set point asks for (m/s)."""
        return max(self.speeds_m_s) if self.kind == "piecewise" else max(self.speed_m_s, self.before_m_s)


class GustConfig(_Section):
    """A discrete 1-cosine gust: peak ``peak_m_s`` along ``direction`` (world frame), from start for duration."""

    start_ms: Finite = Field(..., ge=0.0)
    duration_ms: Finite = Field(..., gt=0.0, le=100000.0)
    peak_m_s: Finite = Field(..., ge=-2.0, le=2.0)
    direction: Vec3 = (-1.0, 0.0, 0.0)
    shape: Literal["1-cosine", "square"] = "1-cosine"

    @field_validator("direction")
    @classmethod
    def _unit(cls, v):
        n = math.sqrt(sum(x * x for x in v))
        if n < 1e-12:
            raise ValueError("direction must not be the zero vector")
        return tuple(x / n for x in v)


class TurbulenceConfig(_Section):
    """Turbulence (guf.plant.disturbances.Turbulence): rms intensity per world axis (m/s), the exponential
    autocorrelation's correlation time (ms), the random-frequency sum's seed (default the experiment's) and
    its number of modes per axis."""

    intensity_m_s: Vec3 = Field(..., description="rms per world axis (m/s)")
    correlation_time_ms: Finite = Field(..., gt=0.0, le=1e6)
    seed: int | None = Field(None, ge=0, description="default: the experiment's seed")
    n_modes: int = Field(64, ge=1, le=4096)

    @field_validator("intensity_m_s")
    @classmethod
    def _nonneg(cls, v):
        if min(v) < 0.0 or max(v) > 2.0:
            raise ValueError("intensities must lie in [0, 2] m/s")
        return v


class TorquePulseConfig(_Section):
    """A square torque pulse about a body axis (guf.plant.disturbances.TorquePulse): roll = x_B, pitch = y_B
    (positive nose down), yaw = z_B (positive nose left); amplitude in uN*m."""

    axis: Literal["roll", "pitch", "yaw"]
    start_ms: Finite = Field(..., ge=0.0)
    duration_ms: Finite = Field(..., gt=0.0, le=1000.0)
    amplitude_uNm: Finite = Field(..., ge=-1.0, le=1.0)

    def build(self):
        """The pulse as the plant takes it: guf.plant.disturbances.TorquePulse (ms, uN*m, about the body axis)."""
        from guf.plant.disturbances import TorquePulse

        return TorquePulse(self.axis, self.start_ms, self.duration_ms, self.amplitude_uNm)


class DisturbancesConfig(_Section):
    """Air motion, felt by the aerodynamics only (the eye and halteres see the world, not the air), and a
    torque pulse on the body."""

    wind_m_s: Vec3 = Field((0.0, 0.0, 0.0), description="steady wind, world frame (m/s)")
    gusts: tuple[GustConfig, ...] = ()
    turbulence: TurbulenceConfig | None = None
    torque_pulse: TorquePulseConfig | None = None

    @field_validator("wind_m_s")
    @classmethod
    def _wind(cls, v):
        if math.hypot(*v) > 2.0:
            raise ValueError("steady wind beyond 2 m/s is outside the model's envelope")
        return v


class FreeFlightConfig(_Section):
    """Free flight on all three axes (guf.loop.attitude): three-axis rate sensing, the attitude estimate on
    SO(3), the lateral controller designed in code (guf.design.attitude). Needs plant.six_dof = true; the
    wingbeat latch is controller.commands."""

    enabled: bool = False
    rate_sensor: Literal["ideal", "halteres"] = Field("halteres", description="ideal: the true body rates and "
                                                      "attitude; halteres: the haltere model, rates integrated")
    yaw_set_point_deg: Finite = Field(0.0, ge=-180.0, le=180.0, description="heading to hold")
    haltere_latency_ms: Finite | None = Field(None, ge=0.0, le=50.0, description="neural latency after the "
                                              "haltere demodulation (default: the haltere model's)")
    side_slip_bandwidth_rad_ms: Finite = Field(0.003, gt=0.0, le=0.05, description="the side-slip loop's "
                                               "bandwidth (rad/ms; body lateral velocity to roll, "
                                               "guf.design.attitude)")
    lateral_velocity: Literal["body", "world", "scheduled"] = Field(
        "scheduled", description="the lateral velocity the side-slip loop holds at 0: body (the body's side slip), "
        "world (the ideal velocity sensor's lateral component, in the world frame of its forward and vertical "
        "ones: a heading error then makes the fly crab, not drift sideways) or scheduled (body at hover, world "
        "in forward flight, blended by the set point's speed up to lateral_world_speed_m_s)")
    lateral_world_speed_m_s: Finite = Field(0.1, gt=0.0, le=1.0, description="lateral_velocity = scheduled: the "
                                            "set-point forward speed from which the world lateral velocity is "
                                            "held in full")
    side_slip: Literal["observer", "pi"] = Field("observer", description="the side-slip loop: observer (a "
                                                 "disturbance observer's estimate of the unexplained lateral "
                                                 "push sets the roll, guf.design.attitude) or pi (PI on the "
                                                 "side slip)")
    side_slip_observer_rad_ms: Finite = Field(0.02, gt=0.0, le=0.2, description="bandwidth of the side-slip "
                                              "loop's disturbance observer (rad/ms; side_slip = observer)")
    side_slip_integral_rad_ms: Finite | None = Field(None, gt=0.0, le=0.05, description="the PI loop's integral "
                                                     "pole (rad/ms; side_slip = pi; default: a double pole at "
                                                     "side_slip_bandwidth_rad_ms)")
    longitudinal: Literal["designed", "paper"] = Field("designed", description="designed: the longitudinal "
                                                       "loops designed for free flight (guf.design.pitch: a "
                                                       "stiffer pitch loop, a PI speed loop and an airspeed "
                                                       "compensation, for the flight's speeds and its rate "
                                                       "sensor's delay); paper: the controller section's "
                                                       "design as in the plane")
    trim_on_plant: bool = Field(True, description="trim the designed lateral controller's yaw gain on the "
                                "flapping plant (guf.experiments.run.plant_trim)")
    lateral: Literal["designed", "state_space"] = Field("designed", description="designed: guf.design.attitude's "
                                                        "design; state_space: your own lateral_A..lateral_D")
    lateral_A: Matrix | None = None
    lateral_B: Matrix | None = None
    lateral_C: Matrix | None = None
    lateral_D: Matrix | None = None

    @field_validator("lateral_A", "lateral_B", "lateral_C", "lateral_D", mode="before")
    @classmethod
    def _lateral_matrices(cls, v):
        return _deep_tuple(v)

    @model_validator(mode="after")
    def _lateral_controller(self):
        if self.side_slip == "observer" and self.side_slip_integral_rad_ms is not None:
            raise ValueError("side_slip_integral_rad_ms is for side_slip = 'pi' (the observer has no such pole)")
        ss = (self.lateral_A, self.lateral_B, self.lateral_C, self.lateral_D)
        if self.lateral != "state_space":
            if any(m is not None for m in ss):
                raise ValueError("lateral_A .. lateral_D are for lateral = 'state_space'")
            return self
        if any(m is None for m in ss):
            raise ValueError("lateral = 'state_space' needs lateral_A, lateral_B, lateral_C and lateral_D")
        check_state_space(ss, 5, 2, "lateral_", "inputs roll_hat, yaw_des - yaw_hat, p_hat, r_hat, v_hat; "
                          "outputs amplitude_asym, roll_mode; continuous time in ms")
        return self


class AnalysisConfig(_Section):
    """What a run's analysis measures and when the monitor calls a run lost: tracking errors after
    ``settle_ms`` (ms), the comparison with the stroke-averaged and linear models, and the lost-control limits
    on attitude (deg) and on how long the commands may stay clipped (ms)."""

    settle_ms: Finite = Field(3000.0, ge=0.0, description="tracking errors are measured after this time")
    compare_models: bool = Field(True, description="fly the same controller on the stroke-averaged and the "
                                 "linearised design models too (the paper's Fig. 8 comparison)")
    max_attitude_deg: Finite = Field(90.0, gt=0.0, le=180.0, description="lost control: |roll| or |pitch| "
                                     "beyond this (guf.loop.monitor)")
    max_saturated_ms: Finite = Field(200.0, gt=0.0, le=600000.0, description="lost control: commands clipped "
                                     "for longer than this without a break")


#: the shortest stretch of a run after analysis.settle_ms its tracking metrics are measured on (ms): about
#: 4 wingbeats at 200 Hz; and never fewer than MIN_METRIC_STEPS control periods
MIN_METRIC_WINDOW_MS = 20.0
MIN_METRIC_STEPS = 5


class ExperimentConfig(_Section):
    """One closed-loop run, frozen and validated. The defaults are the paper's experiment (the preset
    'paper'). Sections: plant, scene, eye, sensors, controller, reference, disturbances, free_flight, analysis; top
    level: name, duration_ms (simulated time, ms), seed (every random draw). Units are in the field names
    (_ms, _mm, _m_s, _deg, _hz, _rad_ms)."""

    name: str = "paper"
    duration_ms: Finite = Field(5000.0, gt=0.0, le=600000.0)
    seed: int = Field(0, ge=0, le=2**63 - 1)
    plant: PlantConfig = PlantConfig()
    scene: SceneConfig = SceneConfig()
    eye: EyeConfig = EyeConfig()
    sensors: SensorsConfig = SensorsConfig()
    controller: ControllerConfig = ControllerConfig()
    reference: ReferenceConfig = ReferenceConfig()
    disturbances: DisturbancesConfig = DisturbancesConfig()
    free_flight: FreeFlightConfig = FreeFlightConfig()
    analysis: AnalysisConfig = AnalysisConfig()

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v):
        # the name becomes the default results folder (results/<name>): one plain path component
        return safe_name(v)

    @model_validator(mode="after")
    def _consistent(self):
        dt = self.controller.control_dt_ms
        if self.duration_ms < dt:
            raise ValueError(f"duration_ms={self.duration_ms:g} is shorter than one control step "
                             f"(controller.control_dt_ms={dt:g}): the run would have no samples")
        if self.reference.kind == "step" and self.reference.step_at_ms > self.duration_ms:
            raise ValueError(f"reference.step_at_ms={self.reference.step_at_ms:g} is after the end of the run "
                             f"(duration_ms={self.duration_ms:g})")
        if self.sensors.kind == "vision":
            sc = self.scene.build()
            sc.check_pose((0.0, 0.0, self.plant.start_height_mm))
            if self.scene.world is not None:
                if self.eye.render not in ("auto", "world"):
                    raise ValueError(f"eye.render = {self.eye.render!r} renders named scenes only; a world "
                                     "(scene.world) is rendered by 'world' (or 'auto')")
                from guf.vision.calibrate import calibration_path_mm

                P = calibration_path_mm()  # the vision calibration flies these poses in the world
                i, where = sc.first_outside(P)
                if i >= 0:
                    q = P[i]
                    raise ValueError(f"scene.world {sc.name!r}: the vision calibration's path (along x through "
                                     f"(0, 0, {q[2]:g}) mm) leaves the free space: eye at ({q[0]:g}, {q[1]:g}, "
                                     f"{q[2]:g}) mm is {where}")
        if not self.plant.six_dof:
            d = self.disturbances
            lateral = ([("disturbances.wind_m_s.1", d.wind_m_s[1])]
                       + [(f"disturbances.gusts.{i}.direction.1", g.direction[1]) for i, g in enumerate(d.gusts)]
                       + ([("disturbances.turbulence.intensity_m_s.1", d.turbulence.intensity_m_s[1])]
                          if d.turbulence is not None else []))
            bad = [name for name, v in lateral if v != 0.0]
            if bad:
                raise ValueError(f"{', '.join(bad)}: a lateral (y) air motion needs plant.six_dof = true (the x-z "
                                 "plane would drop its side force)")
        if self.analysis.settle_ms >= self.duration_ms:
            raise ValueError(f"analysis.settle_ms={self.analysis.settle_ms:g} leaves nothing of the run "
                             f"(duration_ms={self.duration_ms:g}) to measure the tracking on")
        window = self.duration_ms - self.analysis.settle_ms
        need = max(MIN_METRIC_WINDOW_MS, MIN_METRIC_STEPS * dt)
        if window < need:
            raise ValueError(f"analysis.settle_ms={self.analysis.settle_ms:g} leaves {window:g} ms of the run "
                             f"(duration_ms={self.duration_ms:g}) to measure the tracking on; the metrics need at "
                             f"least {need:g} ms (about 4 wingbeats, and {MIN_METRIC_STEPS} control steps)")
        if self.plant.initial_roll_rate_rad_ms != 0.0 and not self.plant.six_dof:
            raise ValueError("plant.initial_roll_rate_rad_ms needs plant.six_dof = true")
        if self.free_flight.enabled and not self.plant.six_dof:
            raise ValueError("free_flight.enabled needs plant.six_dof = true (free flight is on all axes)")
        tp = self.disturbances.torque_pulse
        if tp is not None:
            if tp.axis != "pitch" and not self.plant.six_dof:
                raise ValueError(f"disturbances.torque_pulse.axis = {tp.axis!r} needs plant.six_dof = true")
            if tp.start_ms >= self.duration_ms:
                raise ValueError(f"disturbances.torque_pulse.start_ms={tp.start_ms:g} is after the end of the run "
                                 f"(duration_ms={self.duration_ms:g})")
        return self

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict:
        """The config as JSON-ready data, every field filled in (nested dicts and lists, units in the names)."""
        return self.model_dump(mode="json")

    def to_json(self) -> str:
        """The config as compact JSON text with sorted keys (:meth:`to_dict`; the same config, the same text)."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def to_toml(self, comments: bool = False, preamble: str = "") -> str:
        """The config as TOML (written by tomli-w; ``loads`` of it is this config). ``comments``: each
        section's and field's description, unit, limits and default as comments above it, and the optional
        fields left unset (:func:`dumps_commented_toml`; ``preamble``: comment text for the top)."""
        if comments:
            return dumps_commented_toml(self, preamble)
        return dumps_toml(self.to_dict())

    @classmethod
    def json_schema(cls) -> dict:
        """The JSON Schema (draft 2020-12) of a config file's data, as pydantic writes it (every field with
        its type, limits, default and description; units are in the field names)."""
        schema = cls.model_json_schema()
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}

    def key(self) -> str:
        """A stable identity of the run: sha256 of its canonical JSON (16 hex digits)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def turbulence_seed(self) -> int | None:
        """The seed the turbulence is drawn with: its own, else the experiment's ``seed``; None without
        turbulence."""
        t = self.disturbances.turbulence
        return None if t is None else (t.seed if t.seed is not None else self.seed)


# ---------------------------------------------------------------------- loading
def validate(data: dict, source: str = "config") -> ExperimentConfig:
    """An ExperimentConfig from plain data, or a ConfigError naming every bad field."""
    from guf.vision.scene import SceneError

    try:
        return validate_as(ExperimentConfig, data, source, "config", ConfigError)
    except SceneError as e:
        raise ConfigError(f"{source}: scene: {e}") from None


def loads(text: str, source: str = "config") -> ExperimentConfig:
    """An ExperimentConfig from TOML text (ConfigError naming ``source`` and the field when it is not one)."""
    from guf.io import parse_toml

    return validate(parse_toml(text, source, ConfigError, "config"), source)


def load(path) -> ExperimentConfig:
    """Read and validate an experiment config file (TOML; values carry their units in their names:
    duration_ms, speed_m_s, ...): the ExperimentConfig with every default filled in. ConfigError for a
    missing file, bad TOML or an invalid field (naming the file and the field)."""
    from guf.io import read_toml_text

    return loads(read_toml_text(Path(path), ConfigError, "config"), source=str(path))


# ---------------------------------------------------------------------- dotted paths
def get_path(data: dict, path: str):
    """The value at the dotted ``path`` in config data (``"reference.speed_m_s"``; list items by index,
    ``"disturbances.gusts.0.peak_m_s"``); a ConfigError if there is no such field."""
    cur: Any = data
    for part in path.split("."):
        if isinstance(cur, (list, tuple)):
            cur = cur[int(part)]
        elif isinstance(cur, dict) and part in cur:
            cur = cur[part]
        else:
            raise ConfigError(f"no config field {path!r}")
    return cur


def set_path(data: dict, path: str, value) -> dict:
    """A copy of ``data`` with the field at the dotted ``path`` set (list items by index: gusts.0.peak_m_s)."""
    out = json.loads(json.dumps(data))
    parts = path.split(".")
    cur: Any = out
    for i, part in enumerate(parts[:-1]):
        nxt_is_index = parts[i + 1].isdigit()
        if isinstance(cur, list):
            idx = int(part)
            while len(cur) <= idx:
                cur.append({})
            cur = cur[idx]
        else:
            if part not in cur or cur[part] is None:
                cur[part] = [] if nxt_is_index else {}
            cur = cur[part]
    last = parts[-1]
    if isinstance(cur, list):
        idx = int(last)
        while len(cur) <= idx:
            cur.append(None)
        cur[idx] = value
    else:
        cur[last] = value
    return out


# ---------------------------------------------------------------------- TOML writing (configs only)
def dumps_toml(data: dict) -> str:
    """TOML text of a config dict, written by tomli-w (guf.experiments.configtoml.dumps: tables for sections,
    arrays of tables for gusts, None values left out, arrays of numbers on one line)."""
    from guf.experiments.configtoml import NotFiniteError, dumps

    try:
        return dumps(data)
    except NotFiniteError as e:
        raise ConfigError(str(e)) from None


def dumps_commented_toml(cfg: "ExperimentConfig", preamble: str = "") -> str:
    """:func:`dumps_toml` of ``cfg`` with each section's and field's description, unit, limits and default
    as comments (guf.experiments.configtoml.dumps_commented); ``loads`` of it is ``cfg``."""
    from guf.experiments.configtoml import NotFiniteError, dumps_commented

    try:
        return dumps_commented(cfg, preamble)
    except NotFiniteError as e:
        raise ConfigError(str(e)) from None
