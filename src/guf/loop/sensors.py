"""Sensor blocks: the haltere (pitch rate), the ideal velocity sensor and the fly's eye.

Each block is a frozen parameter object, an explicit state and a step
``update(params, state, inputs) -> (state, outputs)``.

* **Haltere** (compiled): over each control period it integrates the body's pitch rate (trapezoid over the
  plant's steps, :func:`pitch_rate_integral`) and delays that increment by ``delay_steps`` whole control
  periods (a delay line, for delay-margin experiments; 0 = none). State: the increment measured over the
  last period (``pending``) and the delay line.
* **Ideal velocity sensor** (compiled, stateless): the true world-frame forward and vertical velocity.
* **Vision** (:class:`VisionSensor`, Python: it calls the compiled renderer, EMDs and filters): the eye
  renders the scene (head level), 1920 EMDs, the matched filters and the eq. 18 inverses, updated every
  ``dt_ms`` and held in between. Outputs (x_meas, z_meas, saturated, new_sample); the estimator low-passes
  the forward measurement when a new sample arrives.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from guf.loop.signals import Y_QUAT, Y_VX, Y_VZ
from guf.plant.flyplant import REC_Y

_REC_Q = REC_Y + 11


# ---------------------------------------------------------------------------------------------- haltere
class HaltereParams(NamedTuple):
    """delay_steps: whole control periods by which the pitch-rate increment reaches the estimator."""

    delay_steps: int


class HaltereState(NamedTuple):
    """pending: the pitch-rate integral over the last period (rad); line (max(delay, 1),): the delay line;
    head: the line's next slot."""

    pending: float
    line: np.ndarray
    head: int


def haltere_initial(params: HaltereParams) -> HaltereState:
    """The haltere's state at the start of a run: nothing pending and an empty delay line of
    max(``params.delay_steps``, 1) slots (rad each)."""
    return HaltereState(0.0, np.zeros(max(int(params.delay_steps), 1)), 0)


@njit(cache=True)
def rate_integral(rec, done, col, w_end, h):
    """The integral (rad) of a body rate over ``done`` plant steps of h (ms): trapezoid over the rates recorded
    at each step's start (rec[:, col]) and ``w_end``, the rate after the last step."""
    s = 0.0
    for i in range(done):
        w0 = rec[i, col]
        w1 = rec[i + 1, col] if i + 1 < done else w_end
        s += 0.5 * (w0 + w1)
    return s * h


@njit(cache=True)
def pitch_rate_integral(rec, done, q_end, h):
    """The integral (rad) of the pitch rate over ``done`` plant steps of h (ms) (:func:`rate_integral` of
    rec[:, REC_Y + 11], ``q_end`` the rate after the last step)."""
    return rate_integral(rec, done, _REC_Q, q_end, h)


@njit(cache=True)
def haltere_measure(state, increment):
    """Store the increment measured over the period that just ended."""
    return HaltereState(increment, state.line, state.head)


@njit(cache=True)
def haltere_update(params, state):
    """(state, dtheta): the increment delivered to the estimator this period (delayed by delay_steps)."""
    if params.delay_steps <= 0:
        return state, state.pending
    line = state.line.copy()
    out = line[state.head]
    line[state.head] = state.pending
    return HaltereState(state.pending, line, (state.head + 1) % params.delay_steps), out


# ---------------------------------------------------------------------------------------------- ideal velocity
@njit(cache=True)
def ideal_velocity(y):
    """(x_meas, z_meas): the true world-frame forward and vertical velocity (mm/ms) of body state y."""
    return y[Y_VX], y[Y_VZ]


class IdealSensors:
    """The ideal velocity sensor: true world-frame velocities, every control period (compiled)."""

    name = "ideal"
    compiled = True


# ---------------------------------------------------------------------------------------------- vision
class VisionState(NamedTuple):
    """t_next: when the next frame is due (ms); last: the held (x, z, saturated); emd: the detectors' state."""

    t_next: float
    last: tuple
    emd: object


@dataclass(eq=False)
class VisionSensor:
    """The fly's eye in a scene: render (head level) -> EMDs -> matched filters -> eq. 18 inverses.

    Parameters (fixed after construction): the eye, scene, filters (m_x, m_z, fit_x, fit_z), EMD parameters,
    the vision step ``dt_ms`` (200 Hz by default), the head's attitude rule and the render method. The
    renderer, the EMD array and the frame buffer are work objects; the state is a :class:`VisionState`.
    ``forward_lowpass_ms`` is the estimator's (guf.loop.estimator) time constant for the forward estimate.
    """

    eye: object
    scene: object
    filters: tuple
    emd_params: object = None
    dt_ms: float = 5.0
    head: str = "level"
    forward_lowpass_ms: float = 200.0
    render_method: str = "auto"

    name = "vision"
    compiled = False

    def __post_init__(self):
        from guf.vision.emd import EMDArray, EMDParams
        from guf.vision.render import Renderer

        self.mx, self.mz, self.fit_x, self.fit_z = self.filters
        self._est_x = self.fit_x.estimator()
        self._est_z = self.fit_z.estimator()
        self._mx = np.ascontiguousarray(self.mx.m)
        self._mz = np.ascontiguousarray(self.mz.m)
        self.emd_params = self.emd_params or EMDParams()
        self.renderer = Renderer.of(self.eye, self.scene, method=self.render_method)
        self.emd = EMDArray(self.eye.pairs, self.dt_ms, self.emd_params)
        self._rest = self.emd.snapshot()  # the EMDs at rest, before any frame: every run's start
        self.dt = float(self.dt_ms)
        self.frame = np.empty(self.eye.n_receptors)
        self.clock = {"eye_s": 0.0, "emd_s": 0.0, "filters_s": 0.0}

    @property
    def params(self) -> "VisionSensor":
        """The block's parameters: its own (frozen after construction) fields."""
        return self

    def initial_state(self) -> VisionState:
        """The sensor's state at the start of a run: a frame due at once, the held measurement (0, 0, not
        saturated) (mm/ms) and the EMD array's resting state (taken when the sensor was made, so a run started
        after another starts at rest too; restoring a snapshot copies it, so it stays unchanged)."""
        return VisionState(-math.inf, (0.0, 0.0, False), self._rest)

    @staticmethod
    def level_rotation(y) -> np.ndarray:
        """guf.vision.eye.eye_rotation(R_WB, "level") straight from the quaternion: the yaw of the body x axis."""
        w, x, yy, z = y[3], y[4], y[5], y[6]
        fx, fy = 1.0 - 2.0 * (yy * yy + z * z), 2.0 * (x * yy + w * z)
        if math.hypot(fx, fy) <= 1e-9:
            from guf.conventions import quat_to_matrix
            from guf.vision.eye import eye_rotation

            return eye_rotation(quat_to_matrix(y[Y_QUAT:Y_QUAT + 4]), "level")
        yaw = math.atan2(fy, fx)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def update(self, params, state: VisionState, inputs):
        """(state, (x_meas, z_meas, saturated, new_sample)); inputs = (t (ms), body state y (13,))."""
        t, y = inputs
        if not t + 1e-9 >= state.t_next:
            return state, (*state.last, False)
        from guf.conventions import quat_to_matrix
        from guf.vision.eye import eye_rotation

        pc = time.perf_counter
        c0 = pc()
        R_WE = self.level_rotation(y) if params.head == "level" else eye_rotation(quat_to_matrix(y[3:7]), params.head)
        self.renderer.render(y[0:3], R_WE, out=self.frame, time_ms=t)
        c1 = pc()
        self.emd.restore(state.emd)
        eps = self.emd.step(self.frame)
        self.last_eps = eps  # the last frame's EMD outputs (guf.learn's emd observation)
        c2 = pc()
        xh, sx = self._est_x(float(self._mx @ eps))
        zh, sz = self._est_z(float(self._mz @ eps))
        c3 = pc()
        self.clock["eye_s"] += c1 - c0
        self.clock["emd_s"] += c2 - c1
        self.clock["filters_s"] += c3 - c2
        t_next = (state.t_next if math.isfinite(state.t_next) else t) + params.dt
        last = (xh, zh, bool(sx or sz))
        return VisionState(t_next, last, self.emd.snapshot()), (*last, True)
