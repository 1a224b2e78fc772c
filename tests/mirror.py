"""The left <-> right mirror maps of guf.conventions (reflection in the body's x-z plane, M = diag(1, -1, 1)),
for the tests' symmetry checks: points and forces p -> M p, axial vectors w -> -M w, rotations R -> M R M.
(Moved out of guf.conventions, where nothing used them; the library mirrors with guf.conventions.MIRROR.)"""

import numpy as np

from guf.conventions import MIRROR


def mirror_point(p: np.ndarray) -> np.ndarray:
    """Reflect a point, velocity or force (polar vector, (..., 3)) left <-> right."""
    return p * np.array([1.0, -1.0, 1.0])


def mirror_axial(w: np.ndarray) -> np.ndarray:
    """Reflect an angular velocity, moment or other axial vector ((..., 3)) left <-> right."""
    return w * np.array([-1.0, 1.0, -1.0])


def mirror_rotation(R: np.ndarray) -> np.ndarray:
    """Reflect a rotation matrix (3,3) left <-> right: M R M."""
    return MIRROR @ R @ MIRROR
