"""True optic flow per receptor (for tests and filter design).

For a receptor looking along the unit vector d (world frame) from an eye moving
with velocity v (mm/ms, world) and angular velocity omega (rad/ms, world), the
image of the surface point at distance D (mm) along d moves on the sphere at

    p = -omega x d - (v - (d.v) d) / D        (rad/ms, world frame, perpendicular to d)

(REFERENCE.md, "Eye and motion detection"). Rays that hit nothing (D = inf)
have no translational part.
"""

from __future__ import annotations

import numpy as np

from guf.vision.eye import Eye
from guf.vision.render import cast_rays_reference
from guf.vision.scene import Scene


def ray_distances_mm(scene: Scene, p_W_mm, d_W: np.ndarray) -> np.ndarray:
    """Distance D (mm) to the first surface along each unit ray d_W (m, 3) from p_W_mm (3,); inf for none."""
    _, t = cast_rays_reference(scene.arrays(), np.asarray(p_W_mm, float), np.atleast_2d(d_W))
    return t


def optic_flow(eye: Eye, scene: Scene, p_W_mm, R_WE, v_W_mm_ms, omega_W_rad_ms, frame: str = "world") -> np.ndarray:
    """Retinal flow (n, 3) in rad/ms at each receptor axis, expressed in the world ("world") or eye ("eye") frame."""
    R = np.asarray(R_WE, float)
    d = eye.directions_E @ R.T
    D = ray_distances_mm(scene, p_W_mm, d)
    v = np.asarray(v_W_mm_ms, float)
    w = np.asarray(omega_W_rad_ms, float)
    trans = v[None, :] - (d @ v)[:, None] * d
    inv = np.where(np.isfinite(D), 1.0 / np.where(np.isfinite(D), D, 1.0), 0.0)
    p = -np.cross(w[None, :], d) - trans * inv[:, None]
    if frame == "world":
        return p
    if frame == "eye":
        return p @ R
    raise ValueError(f"frame must be 'world' or 'eye', got {frame!r}")
