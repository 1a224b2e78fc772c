"""Watch the fly: a video of the body and both wings in 3D from a run's result file (``guf animate``).

The result files do not hold the wing phase or the joint angles of a closed-loop run (``results.nc`` of
``guf run``: the body state and the wing commands once per control period). The wing motion is a function of
the command and the wing phase (guf.plant.kinematics), and the plant integrates the phase from the commanded
frequency, dp/dt = f, starting at phase 0 at t = 0 (guf.plant.flyplant, guf.loop.plants). :func:`load` rebuilds
the phase exactly that way: per control period the command held over it (``commands = "period"``), or, when the
wings follow a command latched once per wingbeat (``commands = "wingbeat"``: ``wing_f``, ``wing_phi``, ...), the
latched command up to the next wingbeat's start inside the period and the period's new command after it
(guf.loop.period). A ``guf fly`` trajectory (``trajectory.nc``) records the phase and the command at every
integration step; they are read as they are.

The body's pose between the recorded samples (one per control period, 1 ms by default) is interpolated
linearly (position and Euler angles): the within-wingbeat wobble of the body is not recorded.

The drawing: the body (a schematic of thorax, head and abdomen along the long axis, 25 deg from the body's z
axis; guf has no body mesh), both wings from the chord table of guf.plant.morphology (leading edge
``axis_chord_fraction`` of the chord ahead of the rotation axis), the wing tips and their paths over the last
wingbeat, each wing's stroke plane as a light half disc, a trail of the body's path, and the scene's surfaces
(the run's config names them) as light planes: in the close-up where they enter its box, and in an overview
inset. Optional side panels show speeds, estimates (EMD-based in a vision run) and commands around the stretch
with a moving time cursor.

Frames are drawn on an Agg canvas in guf's style (guf.plots.style: matplotlib's backend and rcParams are left
alone) and encoded with imageio-ffmpeg (mp4, H.264, bundled ffmpeg) or Pillow (gif). Units: ms, mm, rad inside;
Hz and degrees in labels.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from guf.errors import GufError

#: what guf animate writes, by file suffix
FORMATS = ("mp4", "gif")
#: the camera presets
CAMERAS = ("side", "top", "follow")
#: the panels --panels takes
#: (eye: the receptor values on a flattened sphere, rendered at the fly's pose in the run's scene, each frame)
PANELS = ("speed", "commands", "attitude", "eye")
#: default stretch, in wingbeats, when no end is given
DEFAULT_BEATS = 5
#: half-width (mm) of the follow camera's box, and the margin of the side / top camera's box round the path
FOLLOW_HALF_MM = 4.0
MARGIN_MM = 3.5
#: figure size (inches) at every resolution: the width in pixels sets the dpi, so the layout never changes
FIG_IN = (10.24, 5.76)


class AnimateError(GufError):
    """A result file guf animate cannot read, or a video it cannot write (one line, before any work)."""


# ------------------------------------------------------------------------------------------------ the record
@dataclass
class Flight:
    """What a result file says about the fly's motion, in internal units (ms, mm, rad, 1/ms).

    t (n,): sample times (ms); position (n, 3): body CG in the world (mm); attitude (n, 3): roll, pitch
    (positive nose down), yaw (rad, ZYX Euler angles, R_WB = Rz(yaw) Ry(pitch) Rx(roll), unwrapped); the wing
    motion as segments of constant command: from seg_t[i] (ms) at phase seg_phase[i] (cycles) under
    seg_cmd[i] (7,) (a guf.plant.kinematics.WingCommand as an array) until seg_t[i + 1]; ``ramp``: fmech's
    start-up ramp from t = 0 was on; ``series``: panels' time series {name: (values, long name, units)} on t.
    """

    name: str
    source: str
    kind: str
    t: np.ndarray
    position: np.ndarray
    attitude: np.ndarray
    seg_t: np.ndarray
    seg_phase: np.ndarray
    seg_cmd: np.ndarray
    ramp: bool = True
    six_dof: bool = False
    latched: bool = False
    scene: object = None
    sensors: str = ""
    series: dict = field(default_factory=dict)
    kinematics: object = None
    morphology: object = None
    eye: dict = field(default_factory=dict)

    @property
    def t_last(self) -> float:
        """The last time with a recorded body state (ms)."""
        return float(self.t[-1])

    def phase_command(self, t: float):
        """(wing phase (cycles), command (7,)) at time t (ms): the segment's phase advanced at its frequency."""
        i = int(np.searchsorted(self.seg_t, t, side="right")) - 1
        i = min(max(i, 0), self.seg_t.size - 1)
        cmd = self.seg_cmd[i]
        return float(self.seg_phase[i] + cmd[0] * (t - self.seg_t[i])), cmd

    def body_pose(self, t: float):
        """(p_W (3,) mm, R_WB (3, 3)) at time t (ms), linear between the samples."""
        from guf.conventions import rot_x, rot_y, rot_z

        p = np.array([np.interp(t, self.t, self.position[:, k]) for k in range(3)])
        r, th, y = (float(np.interp(t, self.t, self.attitude[:, k])) for k in range(3))
        return p, rot_z(y) @ rot_y(th) @ rot_x(r)

    def mean_frequency_hz(self, t0: float, t1: float) -> float:
        """The mean wingbeat frequency (Hz) of the wing motion over [t0, t1] ms."""
        (p0, _), (p1, _) = self.phase_command(t0), self.phase_command(t1)
        if t1 > t0 and p1 > p0:
            return (p1 - p0) / (t1 - t0) * 1e3
        return float(self.phase_command(t0)[1][0] * 1e3)


def _attr_json(attrs, key):
    try:
        return json.loads(attrs.get(key) or "null")
    except (TypeError, ValueError):
        return None


def wing_segments(t: np.ndarray, Ts: float, pending: np.ndarray, active: np.ndarray | None = None):
    """The wing motion's segments of constant command over a closed-loop run, as the plant flies them.

    t (n,): each control period's start (ms), Ts its length (ms); pending (n, 7): the command issued at each
    period's start (after limits); active (n, 7) or None: the command the wings follow at each period's start
    when they latch it once per wingbeat (None: they follow ``pending`` at once). The phase starts at 0 at
    t[0] and advances at the segment's frequency; a latched period splits at the next wingbeat's start inside
    it, where the wings take the period's pending command (guf.loop.period._actuate_free's rule, tolerances
    included). Returns (seg_t, seg_phase, seg_cmd).
    """
    from guf.loop.period import time_to_next_beat

    st, sp, sc = [], [], []
    phase = 0.0
    for k in range(t.size):
        tk = float(t[k])
        if active is None:
            st.append(tk), sp.append(phase), sc.append(pending[k])
            phase += float(pending[k, 0]) * Ts
            continue
        cmd = active[k]
        st.append(tk), sp.append(phase), sc.append(cmd)
        to_next = time_to_next_beat(phase, float(cmd[0]))
        if to_next < Ts - 1e-9:
            phase += float(cmd[0]) * to_next
            st.append(tk + to_next), sp.append(phase), sc.append(pending[k])
            phase += float(pending[k, 0]) * (Ts - to_next)
        else:
            phase += float(cmd[0]) * Ts
    return np.array(st), np.array(sp), np.array(sc, dtype=float).reshape(-1, 7)


def _open(path: Path):
    import xarray as xr

    if not path.exists():
        raise AnimateError(f"{str(path)!r}: no such file (give a results.nc of guf run or a trajectory.nc of guf fly)")
    if path.is_dir():
        hint = path / "results.nc"
        raise AnimateError(f"{str(path)!r} is a folder; give the result file in it"
                           + (f", e.g. {str(hint)!r}" if hint.exists() else ""))
    try:
        return xr.load_dataset(path, engine="netcdf4")
    except Exception as e:  # noqa: BLE001 - any reader failure is "not a result file", one line
        raise AnimateError(f"{str(path)!r} is not a guf result file (not readable as netCDF: "
                           f"{type(e).__name__})") from None


def _need(ds, path, names, what):
    missing = [n for n in names if n not in ds.variables]
    if missing:
        raise AnimateError(f"{str(path)!r} is not a guf {what} (no variable {', '.join(missing)}); give a results.nc "
                           f"of guf run or a trajectory.nc of guf fly")


def load(path) -> Flight:
    """The fly's motion recorded in ``path``: a ``results.nc`` of ``guf run`` or a ``trajectory.nc`` of ``guf
    fly``. AnimateError (one line) for a missing file or one that is not a guf result."""
    from guf.conventions import deg_to_rad
    from guf.plant.kinematics import Kinematics
    from guf.plant.morphology import DEFAULT_MORPHOLOGY

    path = Path(path)
    ds = _open(path)
    attrs = dict(ds.attrs)
    closed_loop = str(attrs.get("title", "")).startswith("guf closed-loop run")
    if not closed_loop and "command" in ds.variables and "wing_phase" in ds.variables:
        return _load_trajectory(ds, path, attrs)  # guf fly's open-loop trajectory.nc
    if not str(attrs.get("title", "")).startswith("guf closed-loop run") and "guf_version" not in attrs:
        raise AnimateError(f"{str(path)!r} is not a guf result file (no guf attributes); give a results.nc of guf run "
                           f"or a trajectory.nc of guf fly")
    _need(ds, path, ("time", "position", "f", "phi", "theta"), "run result")
    cfg = _attr_json(attrs, "config_json") or {}
    t = np.asarray(ds["time"].values, float)
    if t.size < 2:
        raise AnimateError(f"{str(path)!r} holds {t.size} sample(s): too short to animate")
    Ts = float(cfg.get("controller", {}).get("control_dt_ms") or (t[1] - t[0]))
    n = t.size

    def col(name, scale=1.0):
        return np.asarray(ds[name].values, float) * scale if name in ds.variables else np.zeros(n)

    pending = np.zeros((n, 7))
    pending[:, 0], pending[:, 1] = col("f", 1e-3), col("phi")
    pending[:, 3], pending[:, 5] = col("amplitude_asym"), col("roll_mode")
    latched = cfg.get("controller", {}).get("commands") == "wingbeat" and "wing_f" in ds.variables
    active = None
    if latched:
        active = np.zeros((n, 7))
        active[:, 0], active[:, 1] = col("wing_f", 1e-3), col("wing_phi")
        active[:, 3], active[:, 5] = col("wing_amplitude_asym"), col("wing_roll_mode")
    seg = wing_segments(t, Ts, pending, active)
    if "wing_phase" in ds.variables and ds["wing_phase"].dims == ("time",):
        # a result that records the plant's phase at each period's start: the rebuilt phase moved onto it
        rec = np.asarray(ds["wing_phase"].values, float)
        first = np.searchsorted(seg[0], t)  # each period's first segment
        k = np.clip(np.searchsorted(t, seg[0], side="right") - 1, 0, n - 1)
        seg = (seg[0], seg[1] + (rec - seg[1][first])[k], seg[2])
    six = "roll" in ds.variables and "yaw" in ds.variables
    att = np.column_stack([col("roll"), col("pitch"), col("yaw")]) if six else np.column_stack(
        [np.zeros(n), col("theta"), np.zeros(n)])
    if "quaternion" in ds.variables and ds["quaternion"].dims[0] == "time":
        from guf.plant.flyplant import euler_zyx

        att = euler_zyx(np.asarray(ds["quaternion"].values, float))
    att = np.unwrap(att, axis=0)
    scene = None
    sc = cfg.get("scene")
    if isinstance(sc, dict) and sc.get("world"):
        try:
            from guf.vision.world.presets import world_of

            scene = world_of(sc["world"])  # a world (guf.vision.world): the eye panel renders it; no surfaces drawn
        except GufError:
            scene = None
    elif isinstance(sc, dict) and sc.get("name"):
        try:
            from guf.vision.scene import make_scene

            scene = make_scene(sc["name"], **(sc.get("params") or {}))
        except GufError:
            scene = None
    series = {}
    for name in ("x_dot", "x_dot_set_point", "x_dot_estimate", "z_dot", "z_dot_estimate", "theta", "theta_estimate",
                 "phi", "f", "roll", "yaw", "roll_estimate", "yaw_estimate", "amplitude_asym", "roll_mode", "y_dot"):
        if name in ds.variables and ds[name].dims == ("time",):
            series[name] = (np.asarray(ds[name].values, float), ds[name].attrs.get("long_name", name),
                            ds[name].attrs.get("units", ""))
    return Flight(name=str(cfg.get("name") or attrs.get("run_key") or path.parent.name), source=str(path), kind="run",
                  t=t, position=np.asarray(ds["position"].values, float), attitude=att, seg_t=seg[0],
                  seg_phase=seg[1], seg_cmd=seg[2], ramp=True, six_dof=bool(cfg.get("plant", {}).get("six_dof", six)),
                  latched=latched, scene=scene, sensors=str(attrs.get("sensors", "")), series=series,
                  kinematics=Kinematics(), morphology=DEFAULT_MORPHOLOGY, eye=dict(cfg.get("eye") or {}))


def _load_trajectory(ds, path, attrs) -> Flight:
    """A ``guf fly`` trajectory: phase and command recorded at every integration step."""
    from guf.plant.flyplant import euler_zyx
    from guf.plant.kinematics import Kinematics
    from guf.plant.morphology import DEFAULT_MORPHOLOGY

    _need(ds, path, ("time", "position", "quaternion", "wing_phase", "command"), "trajectory")
    cfg = _attr_json(attrs, "config") or {}
    t = np.asarray(ds["time"].values, float)
    if t.size < 2:
        raise AnimateError(f"{str(path)!r} holds {t.size} sample(s): too short to animate")
    kin = Kinematics()
    k = cfg.get("model", {}).get("kinematics")
    if isinstance(k, dict):
        try:
            kin = Kinematics(**k)
        except (TypeError, ValueError):
            pass
    q = np.asarray(ds["quaternion"].values, float)
    att = np.unwrap(euler_zyx(q), axis=0)
    cmd = np.asarray(ds["command"].values, float)
    plant = cfg.get("plant", {})
    series = {}
    for name, idx, long, units in (("f", 0, "wingbeat frequency command", "Hz"),
                                   ("phi", 1, "mean stroke angle command", "rad")):
        series[name] = (cmd[:, idx] * (1e3 if idx == 0 else 1.0), long, units)
    if "velocity" in ds.variables:
        series["x_dot"] = (np.asarray(ds["velocity"].values, float)[:, 0], "forward ground speed", "m/s")
    series["theta"] = (att[:, 1], "body pitch (positive nose down)", "rad")
    if not plant.get("longitudinal", True):
        series["roll"] = (att[:, 0], "body roll", "rad")
        series["yaw"] = (att[:, 2], "body yaw", "rad")
    return Flight(name=path.parent.name or "trajectory", source=str(path), kind="trajectory", t=t,
                  position=np.asarray(ds["position"].values, float), attitude=att, seg_t=t,
                  seg_phase=np.asarray(ds["wing_phase"].values, float), seg_cmd=cmd, ramp=bool(plant.get("ramp", True)),
                  six_dof=not plant.get("longitudinal", True), series=series, kinematics=kin,
                  morphology=DEFAULT_MORPHOLOGY)


# ------------------------------------------------------------------------------------------------ geometry
def _ellipsoid_quads(centre: float, a: float, b: float, n_u: int = 14, n_v: int = 8):
    """Quads (m, 4, 3) of an ellipsoid along e_P (semi-axis a) of radius b, centred at ``centre`` (mm along e_P),
    in a frame (e_P, e_y, e_N-ish) given later; returned in axis coordinates (along, across1, across2)."""
    u = np.linspace(0.0, 2 * np.pi, n_u + 1)
    v = np.linspace(0.0, np.pi, n_v + 1)
    U, V = np.meshgrid(u, v)
    P = np.stack([centre + a * np.cos(V), b * np.sin(V) * np.cos(U), b * np.sin(V) * np.sin(U)], axis=-1)
    quads = np.stack([P[:-1, :-1], P[:-1, 1:], P[1:, 1:], P[1:, :-1]], axis=2)
    return quads.reshape(-1, 4, 3)


@dataclass
class FlyShape:
    """The fly's drawable geometry in the body frame B (mm): body quads, wing outline in the wing frame."""

    body_quads: np.ndarray  # (m, 4, 3) in B
    body_part: np.ndarray  # (m,) 0 abdomen, 1 thorax, 2 head
    wing_outline: np.ndarray  # (k, 3) left wing, wing frame (x normal, y span, z chord to the leading edge)
    wing_quads: np.ndarray  # (s, 4, 3) wing strips, wing frame
    hinges: np.ndarray  # (2, 3) left, right, in B
    length: float  # wing length R (mm)

    @classmethod
    def of(cls, morphology) -> "FlyShape":
        """The shape of ``morphology`` (guf.plant.morphology.Morphology; mm): a schematic body of three
        ellipsoids (abdomen, thorax, head) along the long axis e_P in B, the left wing's outline and 20 span
        strips in its wing frame from the chord table (leading edge at the axis_chord_fraction of the chord
        ahead of the rotation axis), the two hinges in B and the wing length."""
        body, wing = morphology.body, morphology.wing
        eP, eN = np.asarray(body.axis_parallel_B), np.asarray(body.axis_normal_B)
        ey = np.array([0.0, 1.0, 0.0])
        frame = np.stack([eP, ey, eN], axis=1)  # columns: along, across (left), across (ventral)
        parts, ids = [], []
        # a schematic fly of body.length ~ 2.5 mm: abdomen behind the CG, thorax over the hinges, head ahead
        for pid, (c, a, b) in enumerate(((-0.75, 0.95, 0.42), (0.45, 0.5, 0.45), (1.12, 0.26, 0.3))):
            q = _ellipsoid_quads(c, a, b)
            parts.append(q @ frame.T)
            ids.append(np.full(q.shape[0], pid))
        R = wing.length
        r = np.linspace(0.0, R, 21)
        c = wing.chord(r)
        a = wing.axis_chord_fraction
        le = np.stack([np.zeros_like(r), r, a * c], axis=1)
        te = np.stack([np.zeros_like(r), r, -(1 - a) * c], axis=1)
        outline = np.concatenate([le, te[::-1], le[:1]])
        quads = np.stack([le[:-1], le[1:], te[1:], te[:-1]], axis=1)
        hinges = np.stack([np.asarray(body.hinge_left_B), np.asarray(body.hinge_right_B)])
        return cls(np.concatenate(parts), np.concatenate(ids), outline, quads, hinges, float(R))


#: right-wing points in its own frame are the mirror of the left's (guf.conventions: p -> M p)
_M = np.diag([1.0, -1.0, 1.0])


def wing_state(flight: Flight, t: float):
    """Both wings at time t (ms): (R_BW (2, 3, 3), joint angles (2, 10), phase, command (7,)), computed by the
    plant's own kernel (guf.plant.kinematics.wing_poses) from the wing phase and command at t."""
    from guf.plant.kinematics import wing_poses

    phase, cmd = flight.phase_command(t)
    kin = flight.kinematics
    R, w, dw, ang = np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 10))
    tau = kin.ramp_tau if flight.ramp else 0.0
    wing_poses(kin.coefficients, phase, float(t), tau, np.ascontiguousarray(cmd, dtype=float),
               float(kin.stroke_plane_tilt), R, w, dw, ang)
    return R, ang, phase, cmd


def fly_geometry(flight: Flight, shape: FlyShape, t: float) -> dict:
    """The fly at time t (ms) in world coordinates (mm): body quads, wing outlines and strips, wing tips,
    hinges, stroke-plane half discs, and the wing phase and command."""
    p_W, R_WB = flight.body_pose(t)
    R_BW, ang, phase, cmd = wing_state(flight, t)

    def world(x_B):
        return p_W + x_B @ R_WB.T

    out = {"p_W": p_W, "R_WB": R_WB, "phase": phase, "command": cmd, "angles": ang,
           "body": world(shape.body_quads.reshape(-1, 3)).reshape(shape.body_quads.shape)}
    outlines, strips, tips, planes = [], [], [], []
    arc = np.linspace(-np.pi / 2, np.pi / 2, 25)
    for k in range(2):
        local = shape.wing_outline if k == 0 else shape.wing_outline @ _M
        lq = shape.wing_quads if k == 0 else shape.wing_quads @ _M
        h = shape.hinges[k]
        outlines.append(world(h + local @ R_BW[k].T))
        strips.append(world(h + lq.reshape(-1, 3) @ R_BW[k].T).reshape(lq.shape))
        tip_local = np.array([0.0, shape.length if k == 0 else -shape.length, 0.0])
        tips.append(world(h + R_BW[k] @ tip_local))
        # stroke plane: the half disc swept by the span about z_S, S = Ry(chi) B (left; mirrored for the right)
        chi = ang[k, 9]
        c, s = math.cos(chi), math.sin(chi)
        Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        disc = np.stack([-np.sin(arc), np.cos(arc), np.zeros_like(arc)], axis=1) * shape.length
        disc = np.concatenate([[np.zeros(3)], disc]) @ Ry.T
        if k == 1:
            disc = disc @ _M
        planes.append(world(h + disc))
    out.update(outlines=outlines, strips=strips, tips=np.array(tips), planes=planes,
               hinges=world(shape.hinges))
    return out


# ------------------------------------------------------------------------------------------------ drawing
_BODY_RGB = np.array([[0.45, 0.30, 0.18], [0.55, 0.38, 0.22], [0.62, 0.18, 0.12]])  # abdomen, thorax, head (eyes)
_WING_RGB = np.array([0.55, 0.70, 0.85])
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _shade(quads, base_rgb, alpha):
    n = np.cross(quads[:, 1] - quads[:, 0], quads[:, 2] - quads[:, 0])
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, nn, out=np.zeros_like(n), where=nn > 0)
    lam = np.abs(n @ _LIGHT)
    k = 0.45 + 0.55 * lam
    rgb = np.clip(base_rgb * k[:, None], 0, 1)
    return np.column_stack([rgb, np.full(len(quads), alpha)])


@dataclass
class Stretch:
    """The frames of a video: times (ms) and the slow-motion factor (video seconds per simulated second)."""

    times: np.ndarray
    slowmo: float
    fps: float
    t0: float
    t1: float
    beat_hz: float


def plan(flight: Flight, t_start: float | None = None, t_end: float | None = None, slowmo: float | None = None,
         fps: float = 30.0, max_frames: int = 20000, default_ms: float | None = None) -> Stretch:
    """The frame times of a video of [t_start, t_end] (ms; default: from 0, DEFAULT_BEATS wingbeats, or
    ``default_ms`` if given) at ``fps`` frames per second, ``slowmo`` times slower than real time (default: one
    wingbeat per second of video, i.e. the stretch's mean wingbeat frequency in Hz)."""
    t_first, t_last = float(flight.t[0]), flight.t_last
    t0 = t_first if t_start is None else float(t_start)
    if not (t_first - 1e-9 <= t0 < t_last):
        raise AnimateError(f"--t-start-ms {t0:g} is outside the recorded flight [{t_first:g}, {t_last:g}) ms")
    if t_end is None:
        f = flight.phase_command(t0)[1][0]
        t1 = min(t_last, t0 + (DEFAULT_BEATS / f if default_ms is None else default_ms))
    else:
        t1 = float(t_end)
        if t1 > t_last + 1e-9:
            raise AnimateError(f"--t-end-ms {t1:g} is beyond the last recorded state at {t_last:g} ms")
        if t1 <= t0:
            raise AnimateError(f"--t-end-ms {t1:g} must come after --t-start-ms {t0:g}")
    beat = flight.mean_frequency_hz(t0, t1)
    s = beat if slowmo is None else float(slowmo)
    if not (math.isfinite(s) and s > 0):
        raise AnimateError(f"--slowmo must be a positive number, got {slowmo!r}")
    if not (math.isfinite(fps) and 1 <= fps <= 240):
        raise AnimateError(f"--fps must be in [1, 240], got {fps!r}")
    dt = 1e3 / (fps * s)  # simulated ms per frame
    n = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    if n > max_frames:
        raise AnimateError(f"{n} frames ({n / fps:.0f} s of video at {fps:g} fps, {s:g}x slower than real time): more "
                           f"than {max_frames}; shorten the stretch (--t-start-ms/--t-end-ms) or lower --slowmo")
    return Stretch(t0 + dt * np.arange(n), s, float(fps), t0, t1, beat)


class EyeView:
    """The eye's view: the receptor values (guf.vision: the run's eye in the run's scene, the head's rule of the
    run's config) at the fly's pose, drawn as nearest-receptor facets on an equirectangular map of the eye's
    sphere (azimuth + left, elevation + up), gray 0..1. Rendered by the ray-casting renderer of any pose
    (guf.vision.world.render, method "world")."""

    def __init__(self, eye, scene, head: str):
        from scipy.spatial import cKDTree

        from guf.vision.figures import equirect_directions_E
        from guf.vision.render.renderer import Renderer

        self.eye, self.scene, self.head = eye, scene, head
        # the ray-casting renderer: any pose, no table to fill first (the loop's longitudinal runs use tables)
        self.renderer = Renderer.of(eye, scene, method="world")
        d, _, _ = equirect_directions_E(180, 90)
        self.nearest = cKDTree(eye.directions_E).query(d.reshape(-1, 3))[1].reshape(d.shape[:2])
        self.image = None
        self.values = None

    @classmethod
    def of(cls, flight: Flight) -> "EyeView":
        """The eye view of a run: its eye (config [eye]) in its scene; AnimateError without a scene."""
        if flight.scene is None:
            raise AnimateError(f"--panels eye: {flight.source!r} records no scene to look at")
        from guf.experiments.config import EyeConfig

        try:
            cfg = EyeConfig(**{k: v for k, v in flight.eye.items() if k in ("map", "acceptance_deg", "head",
                                                                                "render")})
            eye = cfg.build()
        except (ValueError, GufError) as e:  # a moved eye-map file: the icosphere
            raise AnimateError(f"--panels eye: the run's eye cannot be built ({' '.join(str(e).split())[:120]})") from None
        return cls(eye, flight.scene, cfg.head)

    def axes(self, ax):
        """Draw into ``ax`` (a 2-D axes)."""
        self.ax = ax
        self.image = ax.imshow(np.zeros(self.nearest.shape), cmap="gray", vmin=0.0, vmax=1.0,
                               extent=(180, -180, -90, 90), aspect="equal", interpolation="nearest")
        ax.set_xticks([-180, -90, 0, 90, 180])
        ax.set_yticks([-90, 0, 90])
        ax.tick_params(labelsize=6, pad=1)
        ax.grid(False)
        ax.set_title(f"eye: {self.eye.n_receptors} receptors (azimuth, elevation in deg)", fontsize=6.5, pad=2)

    def render(self, p_W, R_WB) -> np.ndarray:
        """The receptor values (n_receptors,) at the eye's pose for the body at p_W (mm) with attitude R_WB."""
        from guf.vision.eye import eye_rotation

        return self.renderer.render(np.asarray(p_W, float), eye_rotation(R_WB, self.head))

    def update(self, p_W, R_WB):
        """Render and show the view for the body at p_W (mm) with attitude R_WB."""
        self.values = self.render(p_W, R_WB)
        self.image.set_data(self.values[self.nearest])


class Animator:
    """Draws the frames of one video on Agg figures in guf's style (no pyplot, no global state).

    The fly (a 3D axes, with the world's overview inset) is drawn every frame on its own figure; the side
    panels, which change only by their time cursor, are drawn once on a second figure, and each frame is the
    two pasted side by side with the cursors drawn in as pixel columns.
    """

    def __init__(self, flight: Flight, stretch: Stretch, camera: str = "side", panels: tuple = (),
                 world: bool = True, width: int = 1280):
        from guf.plots import style

        if camera not in CAMERAS:
            raise AnimateError(f"--camera {camera!r}: choose one of {', '.join(CAMERAS)}")
        self.flight, self.stretch, self.camera, self.panels = flight, stretch, camera, tuple(panels)
        self.shape = FlyShape.of(flight.morphology)
        self.dpi = width / FIG_IN[0]
        self.width, self.height = int(width), int(round(FIG_IN[1] * self.dpi))
        self._style = style
        self.cursor_px, self.background = [], None
        with style():
            w_fly = self.width
            if self.panels:
                w_fly = int(round(0.6 * self.width / 2)) * 2
                self._panels_static(self.width - w_fly)
                if self.background is None:  # no panel had data
                    w_fly = self.width
            self.fig = self._figure(w_fly)
            self._layout(world)
        self.w_fly = w_fly
        self.size = (self.width, self.height)

    def _figure(self, w_px):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(w_px / self.dpi, self.height / self.dpi), dpi=self.dpi)
        FigureCanvasAgg(fig)
        return fig

    # ---- layout
    def _layout(self, world):
        fig, fl, st = self.fig, self.flight, self.stretch
        self.ax = fig.add_axes((0.0, 0.0, 1.0, 0.87), projection="3d",
                               proj_type="persp" if self.camera == "follow" else "ortho")
        ax = self.ax
        ax.set_axis_off()
        if self.camera == "side":
            ax.view_init(elev=0.0, azim=-90.0)
        elif self.camera == "top":
            ax.view_init(elev=90.0, azim=-90.0)
        else:
            ax.view_init(elev=18.0, azim=-60.0)
        if self.camera != "follow":
            i = (fl.t >= st.t0 - 1e-9) & (fl.t <= st.t1 + 1e-9)
            P = fl.position[i] if i.any() else fl.position[:1]
            lo, hi = P.min(axis=0) - MARGIN_MM, P.max(axis=0) + MARGIN_MM
            self._box = self._cube(0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)))
        ax.set_box_aspect((1, 1, 1), zoom=1.35 if self.camera != "follow" else 1.1)
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.surfaces = []
        self.trail, = ax.plot([], [], [], color="0.35", lw=1.0)
        self.scale, = ax.plot([], [], [], color="k", lw=2.0)
        self.scale_text = ax.text(0, 0, 0, "1 mm", fontsize=7, ha="left", va="bottom")
        self.planes = Poly3DCollection([], facecolors=(0.95, 0.75, 0.3, 0.18), edgecolors=(0.8, 0.55, 0.1, 0.5),
                                       linewidths=0.5)
        ax.add_collection3d(self.planes)
        self.solid = Poly3DCollection([], linewidths=0.0)
        ax.add_collection3d(self.solid)
        self.outline_l, = ax.plot([], [], [], color=(0.15, 0.3, 0.6), lw=0.8)
        self.outline_r, = ax.plot([], [], [], color=(0.6, 0.15, 0.15), lw=0.8)
        self.tip_path_l, = ax.plot([], [], [], color=(0.15, 0.3, 0.6), lw=0.6, alpha=0.6)
        self.tip_path_r, = ax.plot([], [], [], color=(0.6, 0.15, 0.15), lw=0.6, alpha=0.6)
        self.tips, = ax.plot([], [], [], ls="", marker="o", ms=3.0, color="k")
        self.title = fig.text(0.01, 0.985, "", ha="left", va="top", fontsize=9)
        self.subtitle = fig.text(0.01, 0.945, "", ha="left", va="top", fontsize=7.5, color="0.3", linespacing=1.4)
        self.legend = fig.text(0.99, 0.02, "left wing blue, right wing red; orange: stroke planes; grey: body path",
                               ha="right", va="bottom", fontsize=6.5, color="0.35")
        self.world_ax = None
        if world:
            self.world_ax = fig.add_axes((0.0, 0.6, 0.3, 0.26), projection="3d", proj_type="ortho")
            self._world_static()
        self.eye_view = EyeView.of(fl) if "eye" in self.panels else None
        if self.eye_view is not None:
            w_px = fig.get_figwidth() * self.dpi
            self.eye_view.axes(fig.add_axes((0.04, 0.07, 0.3, 0.5 * 0.3 * w_px / self.height)))

    @staticmethod
    def _cube(centre, half):
        c = np.asarray(centre, float)
        return c - half, c + half

    def _world_static(self):
        wa, fl = self.world_ax, self.flight
        wa.view_init(elev=22.0, azim=-60.0)
        wa.set_axis_off()
        name = fl.scene.name if fl.scene is not None else "no scene recorded"
        wa.text2D(0.02, 0.02, f"world: {name}", transform=wa.transAxes, fontsize=6.5, color="0.3")
        P = fl.position
        self._world_x = (float(P[:, 0].min()), float(P[:, 0].max()))
        self.world_path, = wa.plot([], [], [], color="0.35", lw=0.8)
        self.world_dot, = wa.plot([], [], [], ls="", marker="o", ms=3.5, color=(0.8, 0.1, 0.1))
        self.world_planes = None

    def _panels_static(self, w_px):
        fl, st = self.flight, self.stretch
        S = fl.series
        groups = []
        if "speed" in self.panels and "x_dot" in S:
            est = "EMD-based estimate" if fl.sensors == "vision" else "estimate"
            groups.append(("forward speed (m/s)", [("x_dot", "true", 1.0, "C0"),
                                                   ("x_dot_set_point", "set point", 1.0, "0.4"),
                                                   ("x_dot_estimate", est, 1.0, "C1")]))
        if "commands" in self.panels:
            groups.append(("mean stroke φ (deg)", [("phi", "command", 180 / np.pi, "C2")]))
            groups.append(("frequency f (Hz)", [("f", "command", 1.0, "C3")]))
            if fl.six_dof and "amplitude_asym" in S:
                groups.append(("lateral", [("amplitude_asym", "amplitude asym. (1)", 1.0, "C4"),
                                                    ("roll_mode", "roll mode (rad)", 1.0, "C5")]))
        if "attitude" in self.panels:
            lines = [("theta", "pitch", 180 / np.pi, "C0"), ("theta_estimate", "pitch estimate", 180 / np.pi, "C1")]
            if fl.six_dof:
                lines += [("roll", "roll", 180 / np.pi, "C2"), ("yaw", "yaw", 180 / np.pi, "C3")]
            groups.append(("attitude (deg)", lines))
        groups = [(lab, [ln for ln in lines if ln[0] in S]) for lab, lines in groups]
        groups = [g for g in groups if g[1]]
        if not groups:
            return
        span = max(200.0, 3.0 * (st.t1 - st.t0))
        mid = 0.5 * (st.t0 + st.t1)
        lo, hi = max(float(fl.t[0]), mid - span / 2), min(fl.t_last, mid + span / 2)
        sel = (fl.t >= lo) & (fl.t <= hi)
        from guf.labels import TIME

        pfig = self._figure(w_px)
        n = len(groups)
        top, bottom, gap = 0.96, 0.08, 0.03
        h = (top - bottom - gap * (n - 1)) / n
        axes = []
        for i, (lab, lines) in enumerate(groups):
            ax = pfig.add_axes((0.16, top - (i + 1) * h - i * gap, 0.81, h))
            for name, leg, k, color in lines:
                ax.plot(fl.t[sel], S[name][0][sel] * k, color=color, lw=0.9, label=leg)
            ax.axvspan(st.t0, st.t1, color="0.85", alpha=0.5, lw=0)
            ax.set_xlim(lo, hi)
            ax.set_ylabel(lab, fontsize=7)
            ax.tick_params(labelsize=6.5)
            # small values (the lateral commands, ~1e-4) as a x10^k offset, so the tick labels stay narrow
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 4), useOffset=False)
            ax.yaxis.get_offset_text().set_fontsize(6)
            if len(lines) > 1:
                y0, y1 = ax.get_ylim()  # headroom above the curves for the legend
                ax.set_ylim(y0, y1 + 0.45 * (y1 - y0))
                ax.legend(fontsize=6, loc="upper left", frameon=False, ncol=len(lines))
            if i < n - 1:
                ax.tick_params(labelbottom=False)
            else:
                ax.set_xlabel(TIME, fontsize=7)
            axes.append(ax)
        pfig.canvas.draw()
        self.background = np.asarray(pfig.canvas.buffer_rgba())[..., :3].copy()
        H = self.background.shape[0]
        # each panel's data -> pixel map for the cursor: (x0_px, x1_px, t0, t1, row_top, row_bottom)
        for ax in axes:
            bb = ax.get_window_extent()
            x_lo, x_hi = ax.get_xlim()
            self.cursor_px.append((bb.x0, bb.x1, x_lo, x_hi, int(round(H - bb.y1)), int(round(H - bb.y0))))
        self.panel_axes = axes

    # ---- per frame
    def _surfaces_in_box(self, lo, hi):
        """The scene's axis-aligned planes that cross the box [lo, hi], as rectangles clipped to it."""
        sc = self.flight.scene
        out = []
        if sc is None or not hasattr(sc, "surfaces"):
            return out
        for s in sc.surfaces:
            if not hasattr(s, "normal"):
                continue
            n = np.asarray(s.normal, float)
            i = int(np.argmax(np.abs(n)))
            if abs(abs(n[i]) - 1.0) > 1e-9:
                continue
            c = s.offset_mm / n[i]
            if not (lo[i] <= c <= hi[i]):
                continue
            j, k = [a for a in range(3) if a != i]
            rect = np.zeros((4, 3))
            rect[:, i] = c
            rect[:, j] = [lo[j], hi[j], hi[j], lo[j]]
            rect[:, k] = [lo[k], lo[k], hi[k], hi[k]]
            out.append((rect, s.name))
        return out

    def draw(self, t: float) -> dict:
        """Draw the fly's figure at time t (ms); the fly's geometry drawn (fly_geometry's dict, with the artists
        under "artists")."""
        with self._style():
            return self._draw(t)

    def _draw(self, t):
        fl, st, ax = self.flight, self.stretch, self.ax
        g = fly_geometry(fl, self.shape, t)
        p = g["p_W"]
        if self.camera == "follow":
            lo, hi = self._cube(p, FOLLOW_HALF_MM)
            yaw = math.degrees(float(np.interp(t, fl.t, fl.attitude[:, 2])))
            ax.view_init(elev=18.0, azim=-60.0 + yaw)
        else:
            lo, hi = self._box
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        # a 1 mm scale bar along x near the box's lower front corner
        sb = np.array([lo[0] + 0.08 * (hi[0] - lo[0]), lo[1] + 0.05 * (hi[1] - lo[1]), lo[2] + 0.06 * (hi[2] - lo[2])])
        self.scale.set_data_3d([sb[0], sb[0] + 1.0], [sb[1], sb[1]], [sb[2], sb[2]])
        self.scale_text.set_position_3d((sb[0], sb[1], sb[2] + 0.02 * (hi[2] - lo[2])))
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        for a in self.surfaces:
            a.remove()
        self.surfaces = []
        for rect, name in self._surfaces_in_box(lo, hi):
            col = Poly3DCollection([rect], facecolors=(0.75, 0.78, 0.72, 0.35), edgecolors=(0.5, 0.5, 0.5, 0.5),
                                   linewidths=0.5)
            ax.add_collection3d(col)
            self.surfaces.append(col)
        # trail of the body's path up to t (from 20 ms before the stretch)
        i = (fl.t >= st.t0 - 20.0) & (fl.t <= t)
        tr = np.concatenate([fl.position[i], p[None]])
        self.trail.set_data_3d(tr[:, 0], tr[:, 1], tr[:, 2])
        # body and wings in one collection, so that the painter's sort orders every face
        body = g["body"]
        wings = np.concatenate(g["strips"])
        self.solid.set_verts(list(body) + list(wings))
        self.solid.set_facecolor(np.concatenate([_shade(body, _BODY_RGB[self.shape.body_part], 1.0),
                                                 _shade(wings, _WING_RGB, 0.55)]))
        self.planes.set_verts(g["planes"])
        for line, o in ((self.outline_l, g["outlines"][0]), (self.outline_r, g["outlines"][1])):
            line.set_data_3d(o[:, 0], o[:, 1], o[:, 2])
        self.tips.set_data_3d(g["tips"][:, 0], g["tips"][:, 1], g["tips"][:, 2])
        # the wing tips' paths over the last wingbeat (or since the stretch began)
        f = g["command"][0]
        if t > st.t0:
            ts = np.linspace(max(st.t0, t - 1.0 / f), t, 40)
            paths = np.array([fly_geometry_tips(fl, self.shape, s) for s in ts])
        else:
            paths = np.empty((0, 2, 3))
        for k, line in enumerate((self.tip_path_l, self.tip_path_r)):
            line.set_data_3d(paths[:, k, 0], paths[:, k, 1], paths[:, k, 2])
        cmd = g["command"]
        deg = 180.0 / math.pi
        roll, pitch, yaw = (float(np.interp(t, fl.t, fl.attitude[:, k])) * deg for k in range(3))
        att = (f"pitch {pitch:+.1f}°" if not fl.six_dof
               else f"roll {roll:+.1f}°  pitch {pitch:+.1f}°  yaw {yaw:+.1f}°")
        self.title.set_text(f"{fl.name}   t = {t:8.2f} ms   wingbeat {g['phase']:7.2f}   "
                            f"({st.slowmo:.0f}× slower than real time)")
        lat = f"  amp. asym. {cmd[3]:+.3f}  roll mode {cmd[5] * deg:+.2f}°" if fl.six_dof else ""
        self.subtitle.set_text(f"wings: f {cmd[0] * 1e3:.1f} Hz  φ {cmd[1] * deg:+.2f}°{lat}\n"
                               f"body: {att}  ẋ {self._value('x_dot', t):+.3f} m/s   (camera: {self.camera})")
        if self.world_ax is not None:
            self._draw_world(t, p)
        if self.eye_view is not None:
            self.eye_view.update(p, g["R_WB"])
        g["artists"] = {"tips": self.tips, "outlines": (self.outline_l, self.outline_r), "solid": self.solid,
                        "trail": self.trail, "planes": self.planes}
        return g

    def _value(self, name, t):
        s = self.flight.series.get(name)
        return float(np.interp(t, self.flight.t, s[0])) if s is not None else float("nan")

    def _draw_world(self, t, p):
        wa, fl = self.world_ax, self.flight
        half_x = 100.0
        xlo, xhi = p[0] - half_x, p[0] + half_x
        ys = fl.position[:, 1]
        ylo, yhi = min(-10.0, ys.min() - 5), max(10.0, ys.max() + 5)
        zlo, zhi = 0.0, max(20.0, float(fl.position[:, 2].max()) + 10.0)
        sc = fl.scene
        if sc is None:  # no floor to stand on: a reference plane 10 mm below the lowest point of the path
            zlo = min(0.0, float(fl.position[:, 2].min()) - 10.0)
        walls = []
        if sc is not None and hasattr(sc, "surfaces"):
            for s in sc.surfaces:
                if hasattr(s, "normal") and abs(s.normal[1]) == 1.0:
                    walls.append(s.offset_mm / s.normal[1])
                elif hasattr(s, "radius_mm"):
                    walls += [-s.radius_mm, s.radius_mm]
        if walls:
            ylo, yhi = min(ylo, min(walls)), max(yhi, max(walls))
        lo, hi = np.array([xlo, ylo, zlo]), np.array([xhi, yhi, zhi])
        if self.world_planes is not None:
            self.world_planes.remove()
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        rects = [r for r, _ in self._surfaces_in_box(lo - 1e-6, hi + 1e-6)]
        if not rects:  # a reference floor at the bottom of the box
            rects = [np.array([[xlo, ylo, zlo], [xhi, ylo, zlo], [xhi, yhi, zlo], [xlo, yhi, zlo]])]
        self.world_planes = Poly3DCollection(rects, facecolors=(0.78, 0.8, 0.74, 0.35),
                                             edgecolors=(0.45, 0.45, 0.45, 0.6), linewidths=0.4)
        wa.add_collection3d(self.world_planes)
        i = (fl.t <= t) & (fl.position[:, 0] >= xlo) & (fl.position[:, 0] <= xhi)
        P = fl.position[i]
        self.world_path.set_data_3d(P[:, 0], P[:, 1], P[:, 2])
        self.world_dot.set_data_3d([p[0]], [p[1]], [p[2]])
        wa.set_xlim(xlo, xhi)
        wa.set_ylim(ylo, yhi)
        wa.set_zlim(zlo, zhi)
        wa.set_box_aspect(tuple((hi - lo) / np.max(hi - lo) + 0.05), zoom=1.2)

    def frame(self, t: float) -> np.ndarray:
        """The frame at time t (ms) as an RGB array (height, width, 3) of uint8."""
        self.draw(t)
        with self._style():
            self.fig.canvas.draw()
        fly = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        if self.background is None:
            return fly.copy()
        out = np.empty((self.height, self.width, 3), np.uint8)
        out[:, :self.w_fly] = fly
        out[:, self.w_fly:] = self.background
        for x0, x1, a, b, r0, r1 in self.cursor_px:
            x = int(round(self.w_fly + x0 + (t - a) / (b - a) * (x1 - x0)))
            if self.w_fly + x0 <= x <= self.w_fly + x1:
                out[r0:r1, max(x - 1, 0):x + 1] = 0
        return out


def fly_geometry_tips(flight: Flight, shape: FlyShape, t: float) -> np.ndarray:
    """The two wing tips (2, 3) in the world (mm) at time t (ms)."""
    p_W, R_WB = flight.body_pose(t)
    R_BW = wing_state(flight, t)[0]
    tips = [shape.hinges[k] + R_BW[k] @ np.array([0.0, shape.length * (1 if k == 0 else -1), 0.0]) for k in range(2)]
    return p_W + np.array(tips) @ R_WB.T


# ------------------------------------------------------------------------------------------------ output
def check_output(out) -> tuple[Path, str]:
    """The video path and its format ("mp4" or "gif"), checked before any work: a known extension, not a
    folder, a folder that can be written in (guf.io.check_output_folder on its folder). AnimateError (one line)
    otherwise."""
    from guf.io import OutputPathError, check_output_folder

    path = Path(out)
    ext = path.suffix.lstrip(".").lower()
    if path.is_dir():
        raise AnimateError(f"--out {str(path)!r} is a folder; give a file name such as {str(path / 'fly.mp4')!r}")
    if ext not in FORMATS:
        raise AnimateError(f"--out {str(path)!r}: guf animate writes .mp4 or .gif files, not "
                           f"{('.' + ext) if ext else 'a file without an extension'}")
    try:
        check_output_folder(path.parent, what="the folder of --out")
    except OutputPathError as e:
        raise AnimateError(f"--out {str(path)!r} cannot be written: {e}") from None
    return path, ext


def _encode(frames, path: Path, fmt: str, fps: float, size, n: int, progress_bar) -> None:
    """Write the frames (an iterator of (H, W, 3) uint8 arrays) to ``path`` whole or not at all
    (guf.io.atomic)."""
    from guf.io import atomic

    def write(tmp):
        if fmt == "mp4":
            import imageio_ffmpeg

            w = imageio_ffmpeg.write_frames(tmp, size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                            pix_fmt_out="yuv420p", quality=8, macro_block_size=2,
                                            ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
            w.send(None)
            try:
                for fr in frames:
                    w.send(np.ascontiguousarray(fr))
                    progress_bar.update(1)
            finally:
                w.close()
        else:
            from PIL import Image

            images = []
            for fr in frames:
                images.append(Image.fromarray(fr).quantize(colors=255, method=Image.Quantize.MEDIANCUT))
                progress_bar.update(1)
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                           duration=max(20, int(round(1000.0 / fps))), disposal=1)

    atomic(path, write, suffix=f".{fmt}")


def animate(result, out, camera: str = "side", slowmo: float | None = None, fps: float = 30.0,
            t_start: float | None = None, t_end: float | None = None, panels=(), world: bool = True,
            width: int | None = None, progress: bool = True) -> dict:
    """Write a video of the fly in ``result`` (results.nc of guf run, or trajectory.nc of guf fly) to ``out``
    (.mp4 or .gif): frames of [t_start, t_end] ms (default: DEFAULT_BEATS wingbeats from the start) at ``fps``,
    ``slowmo`` times slower than real time (default: one wingbeat per second of video), seen by ``camera``
    (side, top, follow), with ``panels`` (any of PANELS) beside it and the world's overview if ``world``.
    ``width`` in pixels (a multiple of 16; default 1280 for mp4, 800 for gif), 16:9. Returns a summary: path,
    frames, fps, duration_s, size, slowmo, t0/t1 (ms)."""
    from guf.progress import bar

    path, fmt = check_output(out)
    unknown = [p for p in panels if p not in PANELS]
    if unknown:
        raise AnimateError(f"--panels {','.join(unknown)}: choose from {', '.join(PANELS)}")
    width = width if width is not None else (1280 if fmt == "mp4" else 800)
    if not (isinstance(width, int) and 320 <= width <= 3840 and width % 16 == 0):
        raise AnimateError(f"--width {width!r} must be a multiple of 16 in [320, 3840] (pixels)")
    flight = load(result)
    st = plan(flight, t_start, t_end, slowmo, fps)
    an = Animator(flight, st, camera=camera, panels=panels, world=world, width=width)
    n = st.times.size
    with bar(n, desc=f"animate {path.name}", unit="frame", enabled=progress, leave=False) as pb:
        _encode((an.frame(float(t)) for t in st.times), path, fmt, st.fps, an.size, n, pb)
    return {"path": str(path), "frames": int(n), "fps": st.fps, "duration_s": n / st.fps,
            "size": list(an.size), "slowmo": st.slowmo, "beat_hz": st.beat_hz, "t0_ms": st.t0, "t1_ms": st.t1,
            "camera": camera, "name": flight.name}


# ------------------------------------------------------------------------------------------------ guf eye movie
def eye_movie(result, out, slowmo: float = 10.0, fps: float = 30.0, t_start: float | None = None,
              t_end: float | None = None, width: int | None = None, progress: bool = True) -> dict:
    """Write a video of the eye's view alone (:class:`EyeView`: the receptor values on the flattened sphere at
    the fly's recorded pose in the run's scene) to ``out`` (.mp4 or .gif): [t_start, t_end] ms (default: the
    first 500 ms) at ``fps``, ``slowmo`` times slower than real time (default 10). Returns a summary like
    :func:`animate`'s."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from guf.plots import style
    from guf.progress import bar

    path, fmt = check_output(out)
    width = width if width is not None else (1280 if fmt == "mp4" else 800)
    if not (isinstance(width, int) and 320 <= width <= 3840 and width % 16 == 0):
        raise AnimateError(f"--width {width!r} must be a multiple of 16 in [320, 3840] (pixels)")
    flight = load(result)
    view = EyeView.of(flight)
    st = plan(flight, t_start, t_end, slowmo, fps, default_ms=500.0)
    dpi = width / FIG_IN[0]
    with style():
        fig = Figure(figsize=FIG_IN, dpi=dpi)
        FigureCanvasAgg(fig)
        view.axes(fig.add_axes((0.06, 0.1, 0.9, 0.78)))
        view.ax.tick_params(labelsize=8)
        view.ax.set_title("")
        view.ax.set_xlabel("azimuth (deg, + left)", fontsize=8)
        view.ax.set_ylabel("elevation (deg)", fontsize=8)
        title = fig.text(0.01, 0.985, "", ha="left", va="top", fontsize=9)
        fig.text(0.01, 0.94, f"{view.eye.n_receptors} receptors, acceptance {view.eye.acceptance_deg:.2f} deg FWHM, "
                 f"head {view.head}, scene {flight.scene.name}; nearest-receptor facets, luminance 0..1",
                 ha="left", va="top", fontsize=7.5, color="0.3")
    size = fig.canvas.get_width_height()

    def frames():
        for t in st.times:
            p, R = flight.body_pose(float(t))
            view.update(p, R)
            with style():
                title.set_text(f"{flight.name}: the eye's view   t = {t:8.2f} ms   ({st.slowmo:g}× slower than real "
                               f"time)   position ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm")
                fig.canvas.draw()
            yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    n = st.times.size
    with bar(n, desc=f"eye movie {path.name}", unit="frame", enabled=progress, leave=False) as pb:
        _encode(frames(), path, fmt, st.fps, size, n, pb)
    return {"path": str(path), "frames": int(n), "fps": st.fps, "duration_s": n / st.fps, "size": list(size),
            "slowmo": st.slowmo, "beat_hz": st.beat_hz, "t0_ms": st.t0, "t1_ms": st.t1, "name": flight.name}
