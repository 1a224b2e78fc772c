"""True optic flow against finite differences of ray-cast geometry."""

import numpy as np
import pytest

from guf.conventions import rot_z
from guf.vision.eye import Eye
from guf.vision.flow import optic_flow, ray_distances_mm
from guf.vision.scene import corridor, floor


def _rodrigues(w, dt):
    th = np.linalg.norm(w) * dt
    if th == 0:
        return np.eye(3)
    k = w / np.linalg.norm(w)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


@pytest.mark.parametrize("scene", [corridor(ceiling_height_mm=150.0), corridor()])
def test_flow_matches_finite_differences(scene):
    eye = Eye.icosphere(2)
    p = np.array([1.0, 10.0, 40.0])
    R = rot_z(0.2)
    v = np.array([0.3, -0.05, 0.1])  # mm/ms
    w = np.array([0.002, -0.003, 0.004])  # rad/ms
    flow = optic_flow(eye, scene, p, R, v, w, frame="eye")
    d = eye.directions_E @ R.T
    D = ray_distances_mm(scene, p, d)
    hit = np.isfinite(D)
    X = p + D[hit, None] * d[hit]  # the surface points seen now
    est = np.zeros_like(flow)
    for s in (1, -1):
        dt = s * 1e-4
        p2 = p + v * dt
        R2 = _rodrigues(w, dt) @ R
        u = np.where(hit[:, None], 0.0, d @ np.eye(3))
        u[hit] = (X - p2) / np.linalg.norm(X - p2, axis=1, keepdims=True)
        est += s * (u @ R2 - eye.directions_E) / (2e-4)  # eye-frame direction change of fixed points
    assert np.max(np.abs(flow - est)) < 1e-7 * max(1.0, np.abs(flow).max() * 1e3)
    assert np.max(np.abs(np.einsum("ij,ij->i", flow, eye.directions_E))) < 1e-12


def test_rotation_only_and_sky():
    eye = Eye.icosphere(1)
    sc = floor()
    w = np.array([0.0, 0.0, 0.01])
    f = optic_flow(eye, sc, (0, 0, 10.0), np.eye(3), np.zeros(3), w)
    assert np.allclose(f, -np.cross(w, eye.directions_E), atol=1e-15)
    f = optic_flow(eye, sc, (0, 0, 10.0), np.eye(3), np.array([1.0, 0, 0]), np.zeros(3))
    up = eye.directions_E[:, 2] > 0
    assert np.all(f[up] == 0.0)
