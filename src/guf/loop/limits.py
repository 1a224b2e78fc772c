"""The actuation limits block: the command clipped to what the wings can do (guf.plant.kinematics.COMMAND_LIMITS).

Stateless: parameters :class:`LimitParams` (mean stroke angle in rad, wingbeat frequency in 1/ms), one
compiled step :func:`limits_update` -> (phi, f, saturated).
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit

from guf.plant.kinematics import COMMAND_LIMITS


class LimitParams(NamedTuple):
    """Lower and upper limits of the mean stroke angle (rad) and the wingbeat frequency (1/ms)."""

    phi_lo: float
    phi_hi: float
    f_lo: float
    f_hi: float


def default_limits() -> LimitParams:
    """The wings' actuation limits (COMMAND_LIMITS: mean stroke +-20 deg, frequency 150-260 Hz)."""
    f, p = COMMAND_LIMITS["frequency"], COMMAND_LIMITS["mean_stroke"]
    return LimitParams(float(p[0]), float(p[1]), float(f[0]), float(f[1]))


@njit(cache=True)
def limits_update(params, phi, f):
    """(phi, f, saturated): the command clipped to the limits; saturated when either was clipped."""
    pc = min(max(phi, params.phi_lo), params.phi_hi)
    fc = min(max(f, params.f_lo), params.f_hi)
    return pc, fc, (fc != f) or (pc != phi)
