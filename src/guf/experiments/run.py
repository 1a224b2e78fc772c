"""One closed-loop run from an :class:`~guf.experiments.config.ExperimentConfig`: one builder, one runner,
one results schema, one writer.

The full flapping model is flown by the config's controller on its own sensors, in its scene, under its
disturbances; with ``analysis.compare_models`` the same controller also flies the stroke-averaged and the
linearised design models (the paper's comparison). Every experiment is a config: ``guf run paper`` and
``guf run step`` are :mod:`guf.experiments.presets` of it, run by the same :func:`run` and written by the same
:func:`write`.

``run(cfg)`` returns a :class:`RunOutput` whose ``dataset`` is self-describing (CF conventions: ``units`` and
``long_name`` on every variable, SI-at-the-edge units: m/s, rad, Hz, mm, ms; the config as TOML and JSON,
the guf version and the status in the attributes) and whose ``summary`` holds the tracking figures. The same
config and seed give bit-identical data (no clock or host enters it). A run that diverges is a result (status
``diverged``, data up to the divergence), not an exception; bad input raises a GufError naming it.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from guf._version import __version__
from guf.errors import EnvelopeError, GufError
from guf.experiments.config import ExperimentConfig

#: the flat tracking figures of a run (the variables a sweep collects): units and meaning
SUMMARY_META = {
    "tracking_rms_m_s": ("m/s", "rms of true minus set-point forward speed after analysis.settle_ms"),
    "tracking_max_m_s": ("m/s", "largest |true - set point| forward speed after analysis.settle_ms"),
    "tracking_mean_m_s": ("m/s", "mean true minus set-point forward speed after analysis.settle_ms"),
    "estimate_rms_m_s": ("m/s", "rms of estimated minus set-point forward speed after analysis.settle_ms"),
    "max_abs_z_dot_m_s": ("m/s", "largest |vertical speed| over the run"),
    "theta_min_deg": ("deg", "lowest body pitch over the run"),
    "theta_max_deg": ("deg", "highest body pitch over the run"),
    "f_min_hz": ("Hz", "lowest wingbeat frequency command"),
    "f_max_hz": ("Hz", "highest wingbeat frequency command"),
    "phi_min_deg": ("deg", "lowest mean stroke angle command"),
    "phi_max_deg": ("deg", "highest mean stroke angle command"),
    "command_saturated_fraction": ("1", "fraction of control periods with the command clipped"),
    "vision_saturated_fraction": ("1", "fraction of control periods with a saturated visual estimate"),
    "t_end_ms": ("ms", "simulated time"),
    "diverged": ("1", "1 if the run stopped early (lost control or diverged), else 0"),
    "lost_control": ("1", "1 if the fly lost control (attitude, saturated commands or the world left), else 0"),
}
SUMMARY_UNITS = {k: u for k, (u, _) in SUMMARY_META.items()}


@dataclass
class RunOutput:
    """A run's results: the full model's LoopResult, the comparison models' (by name), the data of its
    dataset (``variables``: ``{name: (dims, array, attrs)}``, data variables then coordinates; ``attrs``),
    the summary, the status ("ok" | "lost_control" | "diverged") and message, and the wall times (s). ``dataset`` is the same
    as an xarray Dataset (built on first use)."""

    config: ExperimentConfig
    result: object
    models: dict
    variables: dict
    attrs: dict
    summary: dict
    status: str
    message: str
    wall_time_s: dict = field(default_factory=dict)
    _dataset: object = field(default=None, repr=False)

    @property
    def dataset(self):
        """The run as an xarray Dataset (CF conventions; units and long_name on every variable)."""
        if self._dataset is None:
            import xarray as xr

            coords = {k: v for k, v in self.variables.items() if k in ("time", "axis")}
            data = {k: v for k, v in self.variables.items() if k not in coords}
            self._dataset = xr.Dataset(data, coords=coords, attrs=dict(self.attrs))
        return self._dataset


# ---------------------------------------------------------------------------------------------- builder
@functools.lru_cache(maxsize=4)
def design_of(preset: str):
    """The controller design of a preset ('guf': designed on guf's model; 'paper': the paper's printed
    gains), designed once and kept in $GUF_CACHE_DIR (a sweep's every worker would otherwise spend seconds
    redesigning it). Keyed by the stroke-averaged fit's key and the source of the modules the design is
    computed by, so any change to either designs afresh."""
    import hashlib
    import inspect

    from guf.design import averaged, controller, linear
    from guf.design.averaged import LongitudinalModel
    from guf.design.controller import design_from_model, paper_preset
    from guf.io import cached_pickle

    if preset not in ("guf", "paper"):
        raise GufError(f"unknown controller preset {preset!r}; choose guf or paper")
    lm = LongitudinalModel()
    h = hashlib.sha256(f"{preset}|{lm.fit.key}|{__version__}".encode())
    for mod in (averaged, controller, linear):
        h.update(inspect.getsource(mod).encode())
    return cached_pickle("designs", f"design_{preset}_{h.hexdigest()[:16]}",
                         lambda: paper_preset() if preset == "paper" else design_from_model(lm))


def design_for(cfg: ExperimentConfig):
    """The config's design: its preset's, with the custom gains if any; in free flight with
    ``free_flight.longitudinal = "designed"`` (the nested controller without custom gains), the free-flight
    design derived from it (:func:`pitch_design_for`)."""
    from dataclasses import replace

    d = design_of(cfg.controller.preset)
    g = cfg.controller.gains
    if g is None:
        return pitch_design_for(cfg, d)["controller"] if flies_designed_longitudinal(cfg) else d
    kw = {k: v for k, v in (("K", g.K), ("z", g.zero), ("p", g.pole), ("ki", g.ki), ("kz", g.kz)) if v is not None}
    return replace(d, name=f"{d.name} with custom gains", **kw)


def controller_for(cfg: ExperimentConfig, design):
    """The config's controller block (guf.loop.controller.LinearController), discretised at its step."""
    from guf.loop.controller import LinearController

    c = cfg.controller
    if c.kind == "nested":
        return LinearController.from_design(design, c.control_dt_ms, c.discretisation)
    import control as ct

    if c.kind == "state_space":
        A = np.array(c.A, float).reshape(len(c.A), len(c.A))
        n = A.shape[0]
        sys = ct.ss(A, np.array(c.B, float).reshape(n, 3), np.array(c.C, float).reshape(2, n),
                    np.array(c.D, float).reshape(2, 3))
    else:
        from guf.design.controller import tf_matrix_to_ss

        sys = tf_matrix_to_ss(c.num, c.den)
    return LinearController.from_system(sys, design, c.control_dt_ms, c.discretisation, name=c.kind)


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


def make_vision_sensor(eye, scene, emd, set_point_m_s: float, dt_ms: float, head: str = "level",
                       forward_lowpass_ms: float = 200.0, field: str = "reference.speed_m_s",
                       render_method: str = "auto"):
    """A guf.loop.sensors.VisionSensor for eye, scene and EMDs, with the calibration cached per (eye, scene,
    EMDs) and eq. 18 refitted about the set point (the paper fits about its operating point). EnvelopeError
    when the set point is beyond the visual estimate's monotonic range there (the EMDs would saturate)."""
    from guf.loop.sensors import VisionSensor
    from guf.vision import calibrate as cal
    from guf.vision.filters import fit_response

    import hashlib
    import inspect

    from guf.io import cached_pickle
    from guf.vision import filters

    mx, mz, fit_x, fit_z, sweep = cal.cached(eye, scene, emd, render_method)
    if set_point_m_s > fit_x.v_max:
        raise EnvelopeError(f"{field}={set_point_m_s:g} is beyond the visual estimate's monotonic range in scene "
                            f"{scene.name!r} ({fit_x.v_max:.3f} m/s): the EMDs would saturate and the estimate "
                            "could not tell faster from slower")
    v, out = np.array(sweep["speed_m_s"], float), np.array(sweep["filter_output"], float)
    op = max(set_point_m_s, 0.05)
    key = hashlib.sha256(v.tobytes() + out.tobytes() + np.float64(op).tobytes()
                         + inspect.getsource(filters).encode()).hexdigest()[:20]
    fit_x = cached_pickle("vision_fits", f"eq18_{key}", lambda: fit_response(v, out, operating_point=op))
    return VisionSensor(eye, scene, (mx, mz, fit_x, fit_z), emd_params=emd, dt_ms=dt_ms, head=head,
                        forward_lowpass_ms=forward_lowpass_ms, render_method=render_method)


def vision_sensor_for(cfg: ExperimentConfig):
    """Eye, scene, EMDs and calibrated filters of the config."""
    from guf.vision.emd import EMDParams

    # "auto" renders from the tables while the head's attitude is the identity (the longitudinal plant);
    # a 6-DOF run keeps one rule for the whole flight, the ray-casting renderer of any pose, instead of switching
    # when the heading moves
    method = cfg.eye.render
    if method == "auto" and cfg.plant.six_dof:
        method = "world"
    return make_vision_sensor(cfg.eye.build(), cfg.scene.build(), EMDParams(tau=cfg.sensors.emd_tau_ms),
                              cfg.reference.max_speed(), 1000.0 / cfg.sensors.vision_rate_hz, cfg.eye.head,
                              cfg.sensors.forward_lowpass_ms, field="reference (highest set point)",
                              render_method=method)


def flies_designed_longitudinal(cfg: ExperimentConfig) -> bool:
    """Does the config fly the longitudinal design made for free flight (:func:`pitch_design_for`): free flight
    with ``free_flight.longitudinal = "designed"`` and the nested controller without custom gains."""
    return (cfg.free_flight.enabled and cfg.free_flight.longitudinal == "designed"
            and cfg.controller.kind == "nested" and cfg.controller.gains is None)


def flight_speeds(cfg: ExperimentConfig) -> tuple:
    """The trim speeds (m/s) of a free flight: hover and the reference's speeds at its start and end, each once,
    in order."""
    ref = cfg.reference.build()
    return tuple(sorted({0.0, float(ref(0.0)), float(ref(cfg.duration_ms))}))


def rate_latency_ms(cfg: ExperimentConfig) -> float:
    """The config's rate sensing latency (ms): 0 for ideal rates, the haltere model's effective latency."""
    if cfg.free_flight.rate_sensor != "halteres":
        return 0.0
    return float(haltere_latency_ms(haltere_params_for(cfg)))


def pitch_design_for(cfg: ExperimentConfig, base) -> dict:
    """The free-flight longitudinal design (guf.design.pitch.free_flight_design) from ``base`` (the config's
    paper-structure design) at hover (guf.design.pitch.DESIGN_SPEEDS), for the config's rate sensor latency
    and command hold, with its linear figures also at the flight's other speeds (:func:`flight_speeds`): one
    design for each of the push bounds guf.design.pitch.PUSH_REJECTION_CHOICES, the one flown chosen on the
    flapping plant (:func:`pitch_trim`; with ``free_flight.trim_on_plant = false``, the one of the default
    bound guf.design.pitch.PUSH_REJECTION_MS). Returns {"controller": the ControllerDesign, "design": its
    summary, with the trim's figures}; kept in $GUF_CACHE_DIR."""
    import hashlib
    import inspect

    from guf.design import attitude, pitch, sixdof
    from guf.io import cached_pickle

    speeds = flight_speeds(cfg)
    hold = cfg.controller.commands
    tau = attitude.loop_delay_ms(rate_latency_ms(cfg), hold, 0.216)
    ff = cfg.free_flight
    trim = bool(ff.trim_on_plant)
    blob = np.array([base.K, base.z, base.p, base.ki, base.kz, *np.asarray(base.d, float), *base.phi_fit,
                     *base.f_fit, *base.theta_fit, tau, *speeds])
    lateral = trim_lateral_fields(cfg) if trim else {}  # the lateral controller the trim flies beside
    h = hashlib.sha256(blob.tobytes() + f"|{base.name}|{trim}|{ff.rate_sensor}|{ff.haltere_latency_ms!r}|"
                       f"{hover_lateral_velocity(cfg)}|"
                       f"{PITCH_TRIM_PULSES!r}|{lateral!r}|{__version__}".encode())
    mods = (pitch, sixdof, sys.modules[base.__class__.__module__])
    if trim:
        from guf.loop import attitude as loop_attitude, halteres, period

        mods += (attitude, loop_attitude, halteres, period, sys.modules[__name__])
    for mod in mods:
        h.update(inspect.getsource(mod).encode())

    def compute():
        bounds = pitch.PUSH_REJECTION_CHOICES if trim else (pitch.PUSH_REJECTION_MS,)
        designs = [pitch.free_flight_design(base, tau, pitch.DESIGN_SPEEDS, report_speeds=speeds,
                                            push_rejection_ms=b) for b in bounds]
        t = pitch_trim(cfg, designs, lateral) if trim else None
        pd = designs[t["chosen"]] if t is not None else designs[0]
        out = {"controller": pd.design, "design": json.loads(json.dumps(pd.to_dict(), default=float))}
        if t is not None:
            out["design"]["plant_trim"] = t
        return out

    return cached_pickle("designs", f"pitch_{h.hexdigest()[:16]}", compute)


def ss_fields(prefix: str, sys) -> dict:
    """A state space's matrices as config fields: ``prefix`` + A..D (``"controller." + "A"``, or
    ``"free_flight.lateral_" + "A"``; a bare "controller" gets its dot), nested lists. ``sys``: anything with A..D
    as attributes (a python-control StateSpace) or as keys (:func:`attitude_design_for`'s dict)."""
    prefix = prefix + "." if not prefix.endswith((".", "_")) else prefix
    get = sys.__getitem__ if isinstance(sys, dict) else (lambda k: getattr(sys, k))
    return {f"{prefix}{k}": np.asarray(get(k), float).tolist() for k in "ABCD"}


def trim_lateral_fields(cfg: ExperimentConfig) -> dict:
    """The config fields of the lateral controller the longitudinal design's plant trim (:func:`pitch_trim`)
    flies beside: the designed one trimmed beside the default push bound's longitudinal design
    (:func:`attitude_design_for`'s "default" stage), or the config's own state space."""
    ff = cfg.free_flight
    lat = (attitude_design_for(cfg, "default") if ff.lateral == "designed"
           else {k: getattr(ff, f"lateral_{k}") for k in "ABCD"})
    return {"free_flight.lateral": "state_space", **ss_fields("free_flight.lateral_", lat)}


def hover_lateral_velocity(cfg: ExperimentConfig) -> str:
    """The side-slip loop's frame at hover, where the trims fly their tuning pulses: the config's
    free_flight.lateral_velocity, but "body" for "scheduled" (whose weight of the world frame is exactly 0 at a
    set point of 0: guf.loop.attitude.scheduled_weight), so that its trims are the body frame's."""
    lv = cfg.free_flight.lateral_velocity
    return "body" if lv == "scheduled" else lv


def worst_correction_ms(cfg: ExperimentConfig, pulses, overrides: dict) -> float:
    """The worst correction time (ms) of the tuning ``pulses`` ((axis, peak deg) pairs: 5 ms torque pulses at
    hover, guf.experiments.presets.perturb_config, the amplitude its first guess), each flown with the config's
    sensing (its rate sensor, haltere latency and side-slip frame) and command hold and the config
    ``overrides``: onset until the angle stays within 10 % of its peak, :data:`TRIM_MISS_MS` for a pulse it
    never does, 1e4 if control is lost."""
    from guf.experiments.presets import first_guess, perturb_config
    from guf.loop.metrics import response
    from guf.loop.run import simulate

    ff = cfg.free_flight
    sensing = {"free_flight.lateral_velocity": hover_lateral_velocity(cfg)}
    if ff.haltere_latency_ms is not None:
        sensing["free_flight.haltere_latency_ms"] = ff.haltere_latency_ms
    w = 0.0
    for axis, angle in pulses:
        pc = perturb_config(axis, angle, ff.rate_sensor, cfg.controller.commands,
                            amplitude_uNm=first_guess(axis, angle), **{**sensing, **overrides})
        b = build(pc)
        res = simulate(b.loop, pc.duration_ms, b.state)
        if res.status != "ok":
            return 1e4
        ct = response(res, axis)["correction_time_ms"]
        w = max(w, round(float(ct), 6) if math.isfinite(ct) else TRIM_MISS_MS)
    return w


#: the plant trim of the free-flight longitudinal design (:func:`pitch_trim`): its tuning pulses (axis, a peak
#: to aim at, deg; distinct from the reported set)
PITCH_TRIM_PULSES = (("pitch", 15.0), ("pitch", 35.0), ("roll", 90.0))


def pitch_trim(cfg: ExperimentConfig, designs, lateral: dict | None = None) -> dict:
    """The free-flight longitudinal design to fly, of ``designs`` (guf.design.pitch.PitchDesign, one per push
    bound), chosen on the flapping plant: each is flown (as the config's controller, a state space) through
    :data:`PITCH_TRIM_PULSES` (5 ms torque pulses at hover, the amplitude their first guess, with the config's
    rate sensor, command hold and lateral controller: the designed one trimmed, :func:`plant_trim`, beside
    the longitudinal design of the default push bound), and the design whose worst correction time
    (:func:`worst_correction_ms`) is least wins (ties: the tighter push bound, the stronger speed loop).
    ``lateral``: that lateral controller's config fields if the caller has them (:func:`trim_lateral_fields`).
    Returns {"chosen": its index, "push_rejection_ms": [...], "worst_correction_ms": [...], "pulses"}."""
    over = {"controller.kind": "state_space", **(lateral if lateral is not None else trim_lateral_fields(cfg))}
    worst = [worst_correction_ms(cfg, PITCH_TRIM_PULSES,
                                 {**over, **ss_fields("controller", pd.design.controller_ss())}) for pd in designs]
    chosen = min(range(len(designs)), key=lambda i: (worst[i], i))
    return {"chosen": int(chosen), "push_rejection_ms": [float(pd.push_rejection_ms) for pd in designs],
            "worst_correction_ms": worst, "pulses": [list(p) for p in PITCH_TRIM_PULSES]}


def attitude_design_for(cfg: ExperimentConfig, longitudinal: str = "flown"):
    """The lateral controller's design for the config's free flight (guf.design.attitude), at the reference's
    final speed, for its rate sensor's latency and its command hold, as a dict: the continuous-time
    controller's matrices A, B, C, D (inputs guf.loop.attitude.LATERAL_INPUTS, outputs LATERAL_OUTPUTS, ms)
    and ``design``, the design's summary (gains, margins, settling times); kept in $GUF_CACHE_DIR.
    Trimmed on the flapping plant (:func:`plant_trim`) with the longitudinal controller ``longitudinal``:
    "flown", the config's (for a designed free-flight one, :func:`pitch_design_for`'s choice, which is itself
    trimmed with this design's "default" stage), or "default", the free-flight design of the default push
    bound untrimmed."""
    import hashlib
    import inspect

    from guf.design import attitude, sixdof
    from guf.io import cached_pickle

    ff = cfg.free_flight
    speed = float(cfg.reference.build()(cfg.duration_ms))
    latency = rate_latency_ms(cfg)
    hold = cfg.controller.commands
    ssb = float(ff.side_slip_bandwidth_rad_ms)
    ssi = ff.side_slip_integral_rad_ms
    obs = float(ff.side_slip_observer_rad_ms) if ff.side_slip == "observer" else None
    trim = bool(ff.trim_on_plant)
    if longitudinal not in ("flown", "default"):
        raise ValueError(f"longitudinal must be flown or default, got {longitudinal!r}")
    # the longitudinal controller the trim flies, if not the pulse configs' own
    lon = design_for(cfg) if trim and longitudinal == "flown" and flies_designed_longitudinal(cfg) else None
    lon_key = "" if lon is None else repr(ss_fields("controller", lon.controller_ss()))
    h = hashlib.sha256(f"{speed!r}|{latency!r}|{hold}|{ssb!r}|{ssi!r}|{obs!r}|{trim}|{ff.rate_sensor}|"
                       f"{ff.haltere_latency_ms!r}|{hover_lateral_velocity(cfg)}|{TRIM_YAW_GAINS!r}|"
                       f"{TRIM_YAW_ANGLE_FACTORS!r}|{TRIM_PULSES!r}|{lon_key}|"
                       f"{__version__}".encode())
    mods = (attitude, sixdof)
    if trim:
        from guf.design import controller as design_controller, pitch
        from guf.loop import attitude as loop_attitude, halteres, period

        mods += (loop_attitude, halteres, period, pitch, design_controller, sys.modules[__name__])
    for mod in mods:
        h.update(inspect.getsource(mod).encode())

    def matrices(d):
        c = d.controller
        return {"A": np.asarray(c.A), "B": np.asarray(c.B), "C": np.asarray(c.C), "D": np.asarray(c.D)}

    def compute():
        d = attitude.attitude_design(speed_m_s=speed, latency_ms=latency, hold=hold, side_slip_bandwidth=ssb,
                                      side_slip_integral=ssi, observer_bandwidth=obs)
        t = None
        if trim:
            t = plant_trim(cfg, d, lon)
            d = attitude.scale_yaw_channel(d, t["yaw_gain"], t["yaw_angle_factor"])  # flown, analysed again
        out = {**matrices(d), "design": json.loads(json.dumps(d.to_dict(), default=float))}
        if t is not None:
            out["design"]["plant_trim"] = t
        return out

    return cached_pickle("designs", f"attitude_{h.hexdigest()[:16]}", compute)


#: the plant trim of the lateral design (:func:`plant_trim`): the yaw channel's gain factors tried, the tuning
#: pulses (axis, a peak to aim the pulse at, deg: distinct from the reported set, roll 10-100 and yaw 10-60), and
#: what a pulse not corrected by the end of its run costs (ms)
TRIM_YAW_GAINS = (0.4, 0.5, 0.6, 0.7, 0.8, 1.0)
#: the heading loop's angle-gain factors tried at the chosen yaw gain (the trim's second stage)
TRIM_YAW_ANGLE_FACTORS = (1.0, 1.25, 1.5, 1.75)
#: the lateral trim's tuning pulses: (axis, the peak deflection to aim the pulse at, deg)
TRIM_PULSES = (("roll", 20.0), ("roll", 80.0), ("yaw", 20.0), ("yaw", 50.0))
#: what a tuning pulse not corrected by the end of its run costs (ms)
TRIM_MISS_MS = 400.0


def plant_trim(cfg: ExperimentConfig, design, longitudinal=None) -> dict:
    """The yaw channel's gain factor and the heading loop's angle factor for the designed lateral controller
    (``design``, guf.design.attitude's AttitudeDesign; guf.design.attitude.scale_yaw_channel), trimmed on the
    flapping plant: the linear design (guf.design.attitude) does not hold all of the full model's phase lag (on
    haltere sensing the heading loop it designs for a 5.6 ms latency rings on the flapping plant). First each
    factor of :data:`TRIM_YAW_GAINS` (scaling every path into roll_mode) is flown through the
    :data:`TRIM_PULSES` (5 ms torque pulses at hover, guf.experiments.perturb, the amplitude its first guess for
    the peak) with the config's rate sensor and command hold, and the factor whose worst correction time
    (onset until the angle stays within 10 % of its peak; :data:`TRIM_MISS_MS` if it never does, 1e4 if control
    is lost) is least wins (ties: the factor nearest 1). Then, at that gain, each angle factor of
    :data:`TRIM_YAW_ANGLE_FACTORS` (the heading loop's k_yaw and ki_yaw scaled, its rate damping kept: the
    gain that slows the heading loop to keep a large roll in hand also slows the heading's return) likewise
    (ties: the factor nearest 1). ``longitudinal``: the longitudinal ControllerDesign to fly (default: the
    pulse configs' own, the free-flight design of the default push bound, untrimmed). Returns {"yaw_gain",
    "yaw_angle_factor", "worst_correction_ms": {gain: ms}, "angle_worst_correction_ms": {factor: ms},
    "pulses"}."""
    from guf.design.attitude import controller_matrices, yaw_angle_scaled_gains, yaw_scaled_gains

    # the longitudinal design flown: the one given, or the default push bound's, untrimmed
    over = {"free_flight.lateral": "state_space", "free_flight.trim_on_plant": False}
    if longitudinal is not None:
        over["controller.kind"] = "state_space"
        over.update(ss_fields("controller", longitudinal.controller_ss()))

    def worst_of(gains):
        return worst_correction_ms(cfg, TRIM_PULSES, {**over, **ss_fields("free_flight.lateral_",
                                                                          controller_matrices(gains))})

    worst = {gain: worst_of(yaw_scaled_gains(design.gains, gain)) for gain in TRIM_YAW_GAINS}
    best = min(TRIM_YAW_GAINS, key=lambda k: (worst[k], abs(k - 1.0)))
    angle = {1.0: worst[best]}
    angle.update({a: worst_of(yaw_scaled_gains(yaw_angle_scaled_gains(design.gains, a), best))
                  for a in TRIM_YAW_ANGLE_FACTORS if a != 1.0})
    best_a = min(angle, key=lambda k: (angle[k], abs(k - 1.0)))
    return {"yaw_gain": float(best), "yaw_angle_factor": float(best_a),
            "worst_correction_ms": {f"{k:g}": v for k, v in worst.items()},
            "angle_worst_correction_ms": {f"{k:g}": v for k, v in angle.items()},
            "pulses": [list(p) for p in TRIM_PULSES]}


def haltere_params_for(cfg: ExperimentConfig):
    """The haltere model's parameters of the config (its neural latency overridden if given; the steady-flight
    offset is the reafference model's, guf.loop.attitude)."""
    from guf.loop.halteres import haltere_model_params

    lat = cfg.free_flight.haltere_latency_ms
    return haltere_model_params() if lat is None else haltere_model_params(latency=lat)


def haltere_latency_ms(hp, frequency: float = 0.216) -> float:
    """The haltere model's effective latency (ms) with parameters hp at wingbeat frequency ``frequency``
    (1/ms): its neural latency plus the demodulation's (half a window and, on average, half a hold)."""
    from guf.loop.halteres import effective_latency_ms

    return float(effective_latency_ms(hp, frequency))


#: forward speeds (m/s) the haltere's reafference model is calibrated at (interpolated between, by u_B)
CALIBRATION_SPEEDS = (0.0, 0.125, 0.25, 0.375, 0.5)


def haltere_calibration_for(cfg: ExperimentConfig, plant, design, speed: float = 0.0):
    """The haltere's calibration for the config's fly at ``speed`` (m/s) (guf.loop.attitude.
    reafference_calibration at the design's trim there: the steady offset, the reafference model of the wing
    command and the body's velocity, the reading's gain matrix), kept in $GUF_CACHE_DIR, keyed by the plant's
    and the haltere model's parameters and the source of the modules that compute it."""
    import hashlib
    import inspect

    from guf.io import cached_pickle
    from guf.loop import attitude, halteres
    from guf.plant.flyplant import FlyPlant, initial_state
    from guf.plant.kinematics import WingCommand

    hp = haltere_params_for(cfg)
    phi0, f0, th0 = design.feedforward(speed)
    h = hashlib.sha256(f"{plant.model.fingerprint()}|{plant.steps_per_beat}|{plant.method}|{speed!r}|{phi0!r}|{f0!r}|"
                       f"{th0!r}|{hp.latency!r}|{__version__}".encode())
    for mod in (attitude, halteres):
        h.update(inspect.getsource(mod).encode())

    def compute():
        calm = FlyPlant(model=plant.model, longitudinal=False, steps_per_beat=plant.steps_per_beat,
                        method=plant.method, ramp=False)
        return attitude.reafference_calibration(hp, calm, WingCommand(frequency=f0, mean_stroke=phi0),
                                                initial_state(pitch=th0, velocity_m_s=(speed, 0.0, 0.0)))

    return cached_pickle("haltere_calibration", f"reafference_{h.hexdigest()[:16]}", compute)


def attitude_for(cfg: ExperimentConfig, plant, design):
    """The loop's free-flight blocks (guf.loop.attitude.AttitudeParams) for the plant and the longitudinal
    design: disabled unless free_flight.enabled; with halteres, the calibrated haltere model."""
    from guf.design.controller import discretise
    from guf.loop.attitude import attitude_params, disabled_attitude

    ff = cfg.free_flight
    latch = cfg.controller.commands == "wingbeat"
    if not ff.enabled:
        return disabled_attitude(latch)
    import control as ct

    if ff.lateral == "state_space":
        n = len(ff.lateral_A)
        m = [np.array(getattr(ff, f"lateral_{k}"), float).reshape(s) for k, s in
             (("A", (n, n)), ("B", (n, 5)), ("C", (2, n)), ("D", (2, 5)))]
        sys_c = ct.ss(*m)
    else:
        d = attitude_design_for(cfg)
        sys_c = ct.ss(d["A"], d["B"], d["C"], d["D"])
    lat = discretise(sys_c, cfg.controller.control_dt_ms, cfg.controller.discretisation)
    hp, eff = None, None
    if ff.rate_sensor == "halteres":
        top = cfg.reference.max_speed()
        speeds = [s for s in CALIBRATION_SPEEDS if s <= top + 1e-9]
        speeds += [s for s in CALIBRATION_SPEEDS if s > top][:1]  # one beyond the highest set point
        hp = haltere_params_for(cfg)
        eff = [haltere_calibration_for(cfg, plant, design, s) for s in speeds]
    return attitude_params(ff.rate_sensor, lat, latch=latch,
                           yaw_des=math.radians(ff.yaw_set_point_deg), haltere=hp, efference=eff,
                           lateral_velocity=ff.lateral_velocity, lateral_speed=ff.lateral_world_speed_m_s)



@dataclass
class Built:
    """What a config builds: the design, the full-model loop and its start, the comparison loops."""

    design: object
    loop: object
    state: object
    models: dict


def build(cfg: ExperimentConfig) -> Built:
    """The blocks of a config: design, controller, reference, plant, sensors, and their start."""
    from dataclasses import replace

    from guf.loop.monitor import Envelope
    from guf.loop.sensors import IdealSensors
    from guf.loop.system import ComparisonModel, Loop
    from guf.plant.aero import Aero
    from guf.plant.flyplant import FlyPlant, initial_state
    from guf.plant.model import FlyModel

    design = design_for(cfg)
    controller = controller_for(cfg, design)
    ref = cfg.reference.build()
    p = cfg.plant
    model = FlyModel(aero=Aero(n_strips=p.strips, coefficients=p.coefficients))
    tp = cfg.disturbances.torque_pulse
    plant = FlyPlant(model=model, longitudinal=not p.six_dof, steps_per_beat=p.steps_per_beat, method=p.method,
                     wind=wind_of(cfg), torque_pulse=tp.build() if tp is not None else None,
                     max_tilt_deg=p.max_tilt_deg)
    v0 = p.initial_velocity_m_s
    if not p.six_dof:
        v0 = (v0[0], 0.0, v0[2])
    v0 = (v0[0] + ref(0.0), v0[1], v0[2])
    th0 = design.feedforward(ref(0.0))[2]
    st = initial_state(position_mm=(0.0, 0.0, p.start_height_mm), velocity_m_s=v0, pitch=th0,
                       omega_B=(p.initial_roll_rate_rad_ms, 0.0, 0.0))
    sensors = vision_sensor_for(cfg) if cfg.sensors.kind == "vision" else IdealSensors()
    Ts, delay = cfg.controller.control_dt_ms, cfg.controller.haltere_delay_steps
    an = cfg.analysis
    env = Envelope(an.max_attitude_deg, an.max_saturated_ms)  # the comparison models have no world
    loop = Loop(ref, controller, plant, sensors, Ts, delay, envelope=replace(env, scene=cfg.scene.build()),
                attitude=attitude_for(cfg, plant, design))
    models = {}
    if an.compare_models:
        from guf.design.averaged import LongitudinalModel

        models = {"linear": Loop(ref, controller, ComparisonModel.linear(design.lin), IdealSensors(), Ts, delay,
                                 envelope=env),
                  "averaged": Loop(ref, controller, ComparisonModel.averaged(LongitudinalModel()), IdealSensors(),
                                   Ts, delay, envelope=env)}
    return Built(design, loop, loop.initial_state(st), models)


# ---------------------------------------------------------------------------------------------- runner
def run(cfg: ExperimentConfig, progress: bool = False) -> RunOutput:
    """Run a config: the full model (and the comparison models); see the module's docstring."""
    from guf.loop.run import simulate
    from guf.progress import bar as progress_bar

    if not isinstance(cfg, ExperimentConfig):
        raise GufError(f"run() takes an ExperimentConfig, got {type(cfg).__name__}")
    c0 = time.perf_counter()
    b = build(cfg)
    c1 = time.perf_counter()
    timing: dict = {}
    with progress_bar(cfg.duration_ms, unit="ms", desc=cfg.name, delay=1.0, enabled=progress,
                      bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} ms simulated [{elapsed}<{remaining}]") as bar:
        res = simulate(b.loop, cfg.duration_ms, b.state, progress=bar.update if progress else None, timing=timing)
    c2 = time.perf_counter()
    models = {name: simulate(loop, cfg.duration_ms) for name, loop in b.models.items()}
    c3 = time.perf_counter()
    timing = {"setup_s": c1 - c0, **timing, "comparison_models_s": c3 - c2}
    status = res.status if res.status in ("ok", "lost_control") else "diverged"
    summary = summarise(cfg, res, models, b.design)
    check_metrics(cfg, status, summary)
    variables, attrs = dataset_variables(cfg, res, models, summary, status, b.loop.plant, b.design)
    timing["total_s"] = time.perf_counter() - c0
    return RunOutput(cfg, res, models, variables, attrs, summary, status, res.message, timing)


def _after(res, x_ref: float, t0: float, period: float) -> dict:
    """Errors after t0 against the final set point: raw and wingbeat-averaged (5 beats), estimate and truth."""
    from guf.loop.metrics import beat_average

    sel = res.t >= t0
    if not sel.any():
        return {"note": f"the run ends before {t0:g} ms"}
    xa = beat_average(res.t, res.state[:, 0], period)
    ea = beat_average(res.t, res.estimate[:, 0], period)
    ok = sel & np.isfinite(xa)
    big = lambda e: float(np.max(np.abs(e))) if e.size else float("nan")  # noqa: E731
    return {
        "estimate_error_max_raw_m_s": big(res.estimate[sel, 0] - x_ref),
        "estimate_error_max_averaged_m_s": big(ea[ok] - x_ref),
        "estimate_error_mean_m_s": float(np.mean(res.estimate[sel, 0]) - x_ref),
        "true_error_max_raw_m_s": big(res.state[sel, 0] - x_ref),
        "true_error_max_averaged_m_s": big(xa[ok] - x_ref),
        "true_error_mean_m_s": float(np.mean(res.state[sel, 0]) - x_ref),
        "averaging_note": "averaged = moving mean over 5 wingbeats (removes the wingbeat oscillation)",
    }


def summarise(cfg: ExperimentConfig, res, models: dict, design) -> dict:
    """The run's figures: the flat tracking metrics (SUMMARY_META), the step figures of every model (for a
    step reference) and the errors after analysis.settle_ms against the final set point."""
    from guf.loop.metrics import step_summary

    t = res.t
    sel = t >= cfg.analysis.settle_ms
    err = res.state[:, 0] - res.x_des
    eerr = res.estimate[:, 0] - res.x_des
    nan = float("nan")

    def stat(f, x):
        return float(f(x)) if x.size else nan

    out = {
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
        "lost_control": int(res.status == "lost_control"),
    }
    if res.status == "lost_control":
        out["lost_control_at_ms"] = res.extra["lost_control_at_ms"]
        out["lost_control_reason"] = res.extra["lost_control_reason"]
    ref = cfg.reference.build()
    period = 1.0 / design.feedforward(ref(0.0))[1]
    x_final = float(ref(cfg.duration_ms))
    out["after_settle"] = {"settle_ms": cfg.analysis.settle_ms, "set_point_m_s": x_final,
                           **_after(res, x_final, cfg.analysis.settle_ms, period)}
    if cfg.reference.kind == "step":
        def steps(r):
            return step_summary(r, ref, period) if r.t.size > 1 else {"note": f"the run stopped: {r.message}"}

        out["step"] = {"full_model": steps(res), **{f"{name}_model": steps(r) for name, r in models.items()}}
    out["models"] = {"full_model": res.message, **{f"{k}_model": r.message for k, r in models.items()}}
    if cfg.free_flight.enabled:
        out["free_flight"] = free_flight_summary(cfg, res)
    if cfg.disturbances.torque_pulse is not None and cfg.free_flight.enabled:
        out.update(perturbation_summary(cfg, res))
    return out


#: the span (ms) at the end of a perturbation run over which its final speed is averaged
FINAL_SPEED_MS = 20.0


def perturbation_summary(cfg, res) -> dict:
    """The perturbation's figures for summary.json (top level: peak_deg, latency_ms, correction_time_ms;
    guf.loop.metrics.response's in ``perturbation``, with ``displacement_mm``, the horizontal distance the
    body moved from the pulse's onset to the end of the run, and ``final_speed_m_s``, its speed over the last
    :data:`FINAL_SPEED_MS`: a corrected angle does not mean the fly has come to rest)."""
    tp = cfg.disturbances.torque_pulse
    from guf.loop.metrics import response

    r = response(res, tp.axis, tp.start_ms)
    moved = {"displacement_mm": math.nan, "final_speed_m_s": math.nan}
    if res.position is not None and res.t.size and res.free is not None:
        i0 = int(np.searchsorted(res.t, tp.start_ms))
        if i0 < res.t.size:
            d = res.position[-1, :2] - res.position[i0, :2]
            last = res.t >= res.t[-1] - FINAL_SPEED_MS
            moved = {"displacement_mm": float(np.hypot(*d)),
                     "final_speed_m_s": float(np.linalg.norm(res.free["velocity"][last].mean(axis=0)))}
    return {**{k: r[k] for k in ("peak_deg", "latency_ms", "correction_time_ms")},
            "perturbation": {"axis": tp.axis, "onset_ms": tp.start_ms, "pulse_ms": tp.duration_ms,
                             "amplitude_uNm": tp.amplitude_uNm, "rate_sensor": cfg.free_flight.rate_sensor,
                             "commands": cfg.controller.commands, **r, **moved}}


def free_flight_summary(cfg: ExperimentConfig, res) -> dict:
    """Free flight's figures: the largest roll, pitch and heading error, the side drift, and the attitude
    estimate's error (its drift: the haltere rates integrated) at the end and at its largest (deg, mm)."""
    F = res.free
    if F is None or res.t.size == 0:
        return {"note": "no free-flight data"}
    deg = np.degrees
    att, hat = F["attitude"], F["attitude_hat"]
    yaw_err = (att[:, 2] - F["yaw_des"] + np.pi) % (2 * np.pi) - np.pi
    est = att - hat
    est[:, 2] = (est[:, 2] + np.pi) % (2 * np.pi) - np.pi
    t_s = res.t / 1000.0
    drift = float(np.polyfit(t_s, deg(est[:, 2]), 1)[0]) if t_s.size > 2 and t_s[-1] > t_s[0] else float("nan")
    pos = res.position
    return {"rate_sensor": F["rate_sensor"], "commands": "wingbeat" if F["latch"] else "period",
            "max_abs_roll_deg": float(np.max(np.abs(deg(att[:, 0])))),
            "max_abs_pitch_deg": float(np.max(np.abs(deg(att[:, 1])))),
            "max_abs_yaw_error_deg": float(np.max(np.abs(deg(yaw_err)))),
            "final_yaw_error_deg": float(deg(yaw_err[-1])),
            "max_abs_side_speed_m_s": float(np.max(np.abs(F["velocity"][:, 1]))),
            "side_drift_mm": float(pos[-1, 1] - pos[0, 1]) if pos is not None else float("nan"),
            "attitude_estimate_error_max_deg": [float(v) for v in np.max(np.abs(deg(est)), axis=0)],
            "attitude_estimate_error_final_deg": [float(v) for v in deg(est[-1])],
            "yaw_estimate_drift_deg_per_s": drift,
            "axes": "roll, pitch, yaw (ZYX Euler angles, world frame; pitch positive nose down)"}


class MetricsError(GufError):
    """A run that completed (status ok) with a flat summary metric that is not a number."""


def check_metrics(cfg: ExperimentConfig, status: str, summary: dict) -> None:
    """No run ends ``ok`` with a NaN among its flat metrics (SUMMARY_META): a MetricsError naming them.

    Config validation refuses runs too short for their metric windows, so this is the last guard (a run that
    lost control or diverged may leave windows empty: its status already says so)."""
    if status != "ok":
        return
    bad = [k for k in SUMMARY_META if isinstance(summary.get(k), float) and not np.isfinite(summary[k])]
    if bad:
        raise MetricsError(f"run {cfg.name!r} completed but its metrics {', '.join(bad)} are not numbers "
                           f"(duration_ms={cfg.duration_ms:g}, analysis.settle_ms={cfg.analysis.settle_ms:g}): "
                           "too short a run for them")


# ---------------------------------------------------------------------------------------------- dataset
def dataset_variables(cfg: ExperimentConfig, res, models: dict, summary: dict, status: str, plant, design):
    """The run's dataset as plain data, ``(variables, attrs)`` (see :class:`RunOutput`): the full model's time
    series, the air at the fly, the comparison models' (``*_linear_model``, ``*_averaged_model``, NaN after
    a model stopped), the summary's figures as scalars, and the attributes (CF conventions, the config)."""
    data, coords = res.variables()
    t = coords["time"][1]
    wind = np.zeros((t.size, 3))
    if getattr(plant, "air", None) is not None:
        wind = np.asarray(plant.air.velocity(t), float).reshape(t.size, 3)
    data["wind"] = (("time", "axis"), wind, {"units": "m/s", "long_name": "air velocity at the fly, world frame"})
    keep = ("x_dot", "z_dot", "theta", "theta_dot", "phi", "f")
    for name, r in models.items():
        md, _ = r.variables(suffix=f"_{name}_model")
        for k in keep:
            dims, v, attrs = md[f"{k}_{name}_model"]
            a = np.full(t.size, np.nan)
            a[:min(v.size, t.size)] = v[:t.size]
            data[f"{k}_{name}_model"] = (dims, a, attrs)
    tp = cfg.disturbances.torque_pulse
    if tp is not None:
        from guf.plant.disturbances import PULSE_AXES

        m = np.zeros((t.size, 3))
        m[(t >= tp.start_ms) & (t < tp.start_ms + tp.duration_ms), PULSE_AXES[tp.axis]] = tp.amplitude_uNm
        data["torque_pulse"] = (("time", "axis"), m, {"units": "uN m", "long_name": "external torque pulse on the "
                                                      "body, body frame (x roll, y pitch, z yaw)"})
        if "peak_deg" in summary:
            for k, u, long_name in (("peak_deg", "deg", "peak deflection after the pulse"),
                                    ("latency_ms", "ms", "pulse onset to the first corrective wing motion"),
                                    ("correction_time_ms", "ms", "pulse onset until the angle stays within 10 % "
                                                                  "of the peak")):
                data[k] = ((), np.asarray(np.float64(summary[k])), {"units": u, "long_name": long_name})
    for k, (u, long_name) in SUMMARY_META.items():
        val = summary[k]
        data[k] = ((), np.asarray(np.float64(val) if k not in ("diverged", "lost_control") else np.int8(val)),
                   {"units": u, "long_name": long_name})
    attrs = {"Conventions": "CF-1.10", "title": f"guf closed-loop run {cfg.name!r}",
             "source": f"guf {__version__} (Grand Unified Fly re-implementation; Epstein et al., ACC 2007)",
             "guf_version": __version__, "config_toml": cfg.to_toml(), "config_json": cfg.to_json(),
             "run_key": cfg.key(), "status": status, "message": res.message, "sensors": cfg.sensors.kind,
             "summary": json.dumps(summary, default=float), "design": json.dumps(design.to_dict(), default=float),
             "comment": "units per variable in 'units' (m/s = mm/ms); world x forward, z up; pitch positive "
                        "nose down (docs/model.md); time = start of each control period"}
    return {**data, **coords}, attrs


# ---------------------------------------------------------------------------------------------- writer
def write(out: RunOutput, folder, figures=None, formats=None) -> Path:
    """results.nc, summary.json, config.toml, report.md and the figures (fig8.png, fig9.png and, with the
    comparison models, comparison.png) into folder, as one set (guf.io.result_folder: written into a hidden
    folder beside it and swapped in whole, so folder holds the previous set or this one, never a mix; a folder
    holding other files is refused). ``figures``: a started guf.plots.DrawingProcess to draw them (default:
    drawn here); ``formats``: the figures' file formats (None: png; guf.io.figure_format_list), every figure
    titled with what the run was and how it ended (guf.experiments.figures.run_title)."""
    from guf.experiments.figures import draw_run, draw_run_parallel, run_title
    from guf.experiments.report import run_report
    from guf.plots import DrawingProcess
    from guf.io import atomic_write_json, atomic_write_netcdf_arrays, atomic_write_text, result_folder

    folder = Path(folder)
    worker = figures if figures is not None else DrawingProcess()
    with result_folder(folder) as tmp:
        try:
            draw = draw_run_parallel if worker.pid is not None else draw_run
            worker.submit(draw, {k: v[1] for k, v in out.variables.items()}, out.attrs["sensors"], str(tmp),
                          formats=formats, title=run_title(out.config, out.status, out.message))
            atomic_write_netcdf_arrays(tmp / "results.nc", out.variables, out.attrs)
            atomic_write_text(tmp / "config.toml", out.config.to_toml())
            atomic_write_json(tmp / "summary.json", {"guf_version": __version__, "status": out.status,
                                                     "message": out.message, "run_key": out.config.key(),
                                                     **out.summary, "wall_time_s": out.wall_time_s})
            figs = worker.result()
            atomic_write_text(tmp / "report.md", run_report(out.config, out.summary, out.wall_time_s, figs))
        except BaseException:
            worker.kill()  # before the unfinished set is removed: no figure arrives after that
            raise
    return folder


def run_and_write(cfg: ExperimentConfig, folder, progress: bool = False, formats=None) -> RunOutput:
    """:func:`run` and :func:`write` into ``folder``, with the figures drawn by a second process that
    imports matplotlib while this one simulates (guf.plots.DrawingProcess). ``folder`` is checked before the
    simulation (guf.io.check_result_folder: a file, an unwritable place or a folder of other files is refused);
    ``formats``: the figures' file formats (:func:`write`), checked before the simulation too."""
    from guf.io import check_result_folder
    from guf.plots import DrawingProcess

    check_result_folder(folder)
    if formats is not None:
        from guf.io import FIGURE_FORMATS, figure_format_list

        figure_format_list(formats, FIGURE_FORMATS)  # a bad format is refused before any work
    worker = DrawingProcess().start()
    try:
        out = run(cfg, progress=progress)
        write(out, folder, figures=worker, formats=formats)
    finally:
        worker.close()
    return out
