"""Eye geometry against REFERENCE.md (fsee's icosphere) and the Buchner (1971) eye map."""

from pathlib import Path

import numpy as np
import pytest

from guf.conventions import rot_y, rot_z
from guf.errors import GufError
from guf.vision.eye import Eye, EyeMapError, eye_rotation, icosphere

BUCHNER = Path("/work/shared/data/receptor_directions_buchner71.csv")


def test_icosphere_counts_and_angles():
    P, T = icosphere(3)
    eye = Eye.icosphere()
    assert P.shape == (642, 3) and T.shape == (1280, 3) and eye.pairs.shape == (1920, 2)
    assert np.allclose(np.linalg.norm(P, axis=1), 1.0, atol=1e-12)
    valence = np.bincount(eye.pairs.ravel())
    assert (valence == 5).sum() == 12 and (valence == 6).sum() == 630
    a = eye.neighbour_angles_deg()
    # REFERENCE.md: min 6.85, mean 8.61, max 9.44 deg (quoted to 0.01 deg)
    assert a.min() == pytest.approx(6.85, abs=0.005)
    assert a.mean() == pytest.approx(8.61, abs=0.005)
    assert a.max() == pytest.approx(9.44, abs=0.005)


def test_acceptance_half_maximum():
    eye = Eye.icosphere()
    assert eye.acceptance_weight(np.radians(7.53 / 2)) == pytest.approx(0.5, rel=1e-12)
    assert eye.sigma_rad == pytest.approx(np.radians(7.53) / np.sqrt(8 * np.log(2)), rel=1e-12)


@pytest.mark.skipif(not BUCHNER.is_file(), reason="Buchner eye map not present")
def test_buchner_map_loads():
    eye = Eye.from_csv(BUCHNER)
    assert eye.n_receptors == 1398
    a = eye.neighbour_angles_deg()
    # the hull's bridges across the blind regions are dropped; the lattice is kept
    assert a.max() < 8.0
    valence = np.bincount(eye.pairs.ravel(), minlength=eye.n_receptors)
    assert np.median(valence) == 6 and valence.min() >= 1
    # left eye rows look left (+y) on average, right eye rows the mirror image
    assert eye.directions_E[:699, 1].mean() > 0.3 and eye.directions_E[699:, 1].mean() < -0.3


def test_partial_map_drops_long_hull_edges(tmp_path):
    P, _ = icosphere(3)
    front = P[P[:, 0] > 0.2]
    f = tmp_path / "front.csv"
    np.savetxt(f, front, delimiter=",")
    eye = Eye.from_csv(f)
    a = eye.neighbour_angles_deg()
    assert a.max() < 10.0  # the hull face spanning the missing back half is gone
    full = Eye.icosphere()
    inside = np.all(P[full.pairs][:, :, 0] > 0.2, axis=1).sum()
    assert len(eye.pairs) == inside  # the same lattice edges as the full icosphere has there


def test_eye_map_errors(tmp_path):
    with pytest.raises(EyeMapError, match="not found"):
        Eye.from_csv(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("1,0\n0,1\n")
    with pytest.raises(EyeMapError, match="3 columns"):
        Eye.from_csv(bad)
    nonunit = tmp_path / "nonunit.csv"
    np.savetxt(nonunit, 2 * icosphere(1)[0], delimiter=",")
    with pytest.raises(EyeMapError, match="not a unit vector"):
        Eye.from_csv(nonunit)
    assert issubclass(EyeMapError, GufError)


def test_head_level_and_follow():
    R_WB = rot_z(0.3) @ rot_y(0.4)
    assert np.allclose(eye_rotation(R_WB, "level"), rot_z(0.3), atol=1e-12)
    assert np.allclose(eye_rotation(R_WB, "follow"), R_WB)
    with pytest.raises(GufError, match="head mode"):
        eye_rotation(R_WB, "tilt")


def test_closed_loop_level_head_equals_eye_rotation():
    """The vision loop's quaternion shortcut for the level head is eye_rotation(R_WB, 'level') bit for bit."""
    from guf.loop.sensors import VisionSensor
    from guf.conventions import quat_to_matrix

    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        y = np.zeros(13)
        y[3:7] = q
        assert np.array_equal(VisionSensor.level_rotation(y), eye_rotation(quat_to_matrix(q), "level"))
