"""Tests of guf.conventions: units, frames, rotations, quaternions, and the mirror maps (tests/mirror.py).

Authorities: SI unit arithmetic; the right-hand rule written out by hand;
SciPy's ``Rotation`` (scalar-last quaternions, active rotations) and, when
installed, MuJoCo's ``mju_quat2Mat`` (scalar-first); the algebra of a
reflection M with det M = -1 ((Ma) x (Mb) = det(M) M (a x b)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from guf import conventions as cv

from mirror import mirror_axial, mirror_point, mirror_rotation

EX, EY, EZ = np.eye(3)


def _random_unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# --------------------------------------------------------------------------
# units
# --------------------------------------------------------------------------
def test_units_constants_follow_from_si():
    """g = 9.81 m/s^2 in mm/ms^2, 1 mm/ms = 1 m/s, 1 mg mm/ms^2 = 1 mN,
    1 mg mm^2/ms^2 = 1 uN m, frequency 1/ms = 1 kHz (exact SI arithmetic, 1e-15)."""
    mm, ms, mg = 1e-3, 1e-3, 1e-6  # in m, s, kg
    assert cv.G_MM_MS2 == 0.00981
    assert math.isclose(9.81 / (mm / ms**2), cv.G_MM_MS2, rel_tol=1e-15)
    assert math.isclose((mm / ms) / 1.0, cv.M_S_PER_MM_MS, rel_tol=1e-15)  # 1 mm/ms in m/s
    assert cv.M_S_PER_MM_MS == 1.0
    assert math.isclose(mg * mm / ms**2 / 1e-3, cv.MN_PER_FORCE_UNIT, rel_tol=1e-15)  # in mN
    assert math.isclose(mg * mm**2 / ms**2 / 1e-6, cv.UNM_PER_MOMENT_UNIT, rel_tol=1e-15)  # in uN m
    assert cv.hz_to_khz(200.0) == pytest.approx(0.2, rel=1e-15)
    assert cv.khz_to_hz(cv.hz_to_khz(217.3)) == pytest.approx(217.3, rel=1e-15)
    assert cv.deg_to_rad(180.0) == pytest.approx(math.pi, rel=1e-15)
    arr = np.array([-90.0, 0.0, 45.0])
    np.testing.assert_allclose(cv.rad_to_deg(cv.deg_to_rad(arr)), arr, rtol=1e-15, atol=0)
    assert cv.UNITS["velocity"].startswith("mm/ms") and "m/s" in cv.UNITS["velocity"]


# --------------------------------------------------------------------------
# frames and elementary rotations
# --------------------------------------------------------------------------
def test_world_frame_right_handed_and_elementary_rotations():
    """+x forward, +y left, +z up is right-handed (x cross y = z); rot_x/y/z are proper
    rotations obeying the right-hand rule and equal SciPy's active rotations (1e-15)."""
    forward, left, up = EX, EY, EZ
    np.testing.assert_array_equal(np.cross(forward, left), up)
    assert np.linalg.det(np.column_stack([forward, left, up])) == 1.0
    # right-hand rule by hand: a quarter turn about one axis takes the next axis to the third
    np.testing.assert_allclose(cv.rot_x(math.pi / 2) @ EY, EZ, atol=1e-15)
    np.testing.assert_allclose(cv.rot_y(math.pi / 2) @ EZ, EX, atol=1e-15)
    np.testing.assert_allclose(cv.rot_z(math.pi / 2) @ EX, EY, atol=1e-15)
    rng = np.random.default_rng(1)
    for a in rng.uniform(-math.pi, math.pi, 7):
        for rot, axis in ((cv.rot_x, EX), (cv.rot_y, EY), (cv.rot_z, EZ)):
            R = rot(a)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)
            np.testing.assert_allclose(R, Rotation.from_rotvec(a * axis).as_matrix(), atol=1e-15)


def test_rot_y_positive_is_nose_down():
    """rot_y(+a) turns +x towards -z: rot_y(a) e_x = (cos a, 0, -sin a) (1e-15)."""
    for a in (1e-3, 0.1, 0.5, 1.0, 2.0):
        nose = cv.rot_y(a) @ EX
        np.testing.assert_allclose(nose, [math.cos(a), 0.0, -math.sin(a)], atol=1e-15)
        assert nose[2] < 0.0
    assert (cv.rot_y(-0.3) @ EX)[2] > 0.0  # negative pitch: nose up


def test_weight_uses_g():
    """The weight used everywhere is total mass * 0.00981 mm/ms^2 (1e-15); its direction,
    -z_W, is tested with the averaged wrench in test_model."""
    from guf.plant.morphology import Morphology

    m = Morphology()
    assert m.weight == pytest.approx(m.total_mass * 0.00981, rel=1e-15)


# --------------------------------------------------------------------------
# quaternions
# --------------------------------------------------------------------------
def test_pitch_quaternion_round_trip():
    """quat_from_pitch -> quat_to_matrix equals rot_y; pitch_from_quat inverts it
    on (-pi, pi) (1e-14); positive pitch puts the nose below the horizon."""
    for th in np.linspace(-math.pi + 1e-6, math.pi - 1e-6, 37):
        q = cv.quat_from_pitch(th)
        assert q.shape == (4,)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(cv.quat_to_matrix(q), cv.rot_y(th), atol=1e-15)
        assert cv.pitch_from_quat(q) == pytest.approx(th, abs=1e-14)
        assert cv.pitch_from_quat(-q) == pytest.approx(th, abs=1e-14)  # q and -q: same attitude
    assert (cv.quat_to_matrix(cv.quat_from_pitch(0.2)) @ EX)[2] < 0.0


def test_quaternion_scalar_first_vs_scipy():
    """guf quaternions are (w, x, y, z): quat_to_matrix(q) equals SciPy's matrix of
    quat_to_scipy(q) and of from_quat(q, scalar_first=True); quat_from_scipy inverts
    quat_to_scipy; quat_from_axis_angle equals SciPy's rotvec (all 1e-14)."""
    rng = np.random.default_rng(2)
    for q in _random_unit_quats(rng, 20):
        R = cv.quat_to_matrix(q)
        np.testing.assert_allclose(R, Rotation.from_quat(cv.quat_to_scipy(q)).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(R, Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-14)
        np.testing.assert_array_equal(cv.quat_from_scipy(cv.quat_to_scipy(q)), q)
        np.testing.assert_array_equal(cv.quat_to_scipy(q), [q[1], q[2], q[3], q[0]])
        rot = Rotation.from_quat(cv.quat_to_scipy(q))
        q_back = cv.quat_from_scipy(rot.as_quat())
        assert min(np.abs(q_back - q).max(), np.abs(q_back + q).max()) < 1e-14
    for _ in range(10):
        axis = rng.normal(size=3)
        ang = rng.uniform(-math.pi, math.pi)
        q = cv.quat_from_axis_angle(axis, ang)
        sq = Rotation.from_rotvec(ang * axis / np.linalg.norm(axis)).as_quat(scalar_first=True)
        assert min(np.abs(q - sq).max(), np.abs(q + sq).max()) < 1e-14
    # the scalar is first: the identity is (1, 0, 0, 0)
    np.testing.assert_array_equal(cv.quat_to_matrix(np.array([1.0, 0, 0, 0])), np.eye(3))


def test_quaternion_scalar_first_vs_mujoco():
    """MuJoCo is scalar first too: mju_quat2Mat agrees with quat_to_matrix (1e-14)."""
    mujoco = pytest.importorskip("mujoco")
    rng = np.random.default_rng(3)
    for q in _random_unit_quats(rng, 10):
        res = np.zeros(9)
        mujoco.mju_quat2Mat(res, q)
        np.testing.assert_allclose(cv.quat_to_matrix(q), res.reshape(3, 3), atol=1e-14)


# --------------------------------------------------------------------------
# mirror maps
# --------------------------------------------------------------------------
def test_mirror_maps_consistent():
    """With M = diag(1,-1,1): mirror_point = M p; mirror_axial = det(M) M w = -M w, so that
    M(a) x M(b) = mirror_axial(a x b); mirror_rotation(R) = M R M is a proper rotation,
    maps mirrored points like R maps points, and its rotation vector is the mirrored
    (axial) rotation vector of R (all 1e-14)."""
    M = cv.MIRROR
    np.testing.assert_array_equal(M, np.diag([1.0, -1.0, 1.0]))
    assert np.linalg.det(M) == -1.0
    rng = np.random.default_rng(4)
    for _ in range(20):
        a, b, p = rng.normal(size=(3, 3))
        np.testing.assert_array_equal(mirror_point(a), M @ a)
        np.testing.assert_array_equal(mirror_axial(a), -(M @ a))
        np.testing.assert_allclose(
            np.cross(mirror_point(a), mirror_point(b)), mirror_axial(np.cross(a, b)), atol=1e-14
        )
        np.testing.assert_array_equal(mirror_point(mirror_point(a)), a)
        np.testing.assert_array_equal(mirror_axial(mirror_axial(a)), a)
        rotvec = rng.normal(size=3)
        R = Rotation.from_rotvec(rotvec).as_matrix()
        Rm = mirror_rotation(R)
        np.testing.assert_allclose(Rm @ Rm.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(Rm) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(Rm @ mirror_point(p), mirror_point(R @ p), atol=1e-14)
        np.testing.assert_allclose(
            Rm, Rotation.from_rotvec(mirror_axial(rotvec)).as_matrix(), atol=1e-14
        )
