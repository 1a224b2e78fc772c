"""Scenes as data: registry, validation and pose checks."""

import numpy as np
import pytest

from guf.errors import GufError
from guf.vision.scene import (SCENES, Grating, Noise, PoseError, SceneError, Texture, UnknownSceneError, corridor,
                              make_scene)


def test_registry_builds_every_scene():
    for name in SCENES:
        sc = make_scene(name)
        a = sc.arrays()
        assert a.comp_start[-1] == a.comp.shape[0]
        sc.check_pose((0.0, 0.0, 20.0))


def test_unknown_scene_is_a_clear_error():
    with pytest.raises(UnknownSceneError, match="unknown scene 'hall'.*corridor"):
        make_scene("hall")
    with pytest.raises(SceneError, match="bad parameters for scene 'floor'"):
        make_scene("floor", width_mm=3)
    assert issubclass(UnknownSceneError, GufError)


def test_pose_errors_name_the_surface():
    sc = corridor(width_mm=100.0)
    with pytest.raises(PoseError, match="below the floor"):
        sc.check_pose((0, 0, -1))
    with pytest.raises(PoseError, match="left wall"):
        sc.check_pose((0, 60, 10))
    with pytest.raises(PoseError, match="right wall"):
        sc.check_pose((0, -50, 10))
    with pytest.raises(PoseError, match="above the ceiling"):
        corridor(ceiling_height_mm=80).check_pose((0, 0, 90))
    with pytest.raises(PoseError, match="outside the arena wall"):
        make_scene("arena", radius_mm=100).check_pose((80, 70, 10))


def test_validation():
    with pytest.raises(SceneError, match="wavelength_mm must be > 0"):
        Grating(0.0)
    with pytest.raises(SceneError, match="contrast"):
        Grating(10.0, contrast=1.5)
    with pytest.raises(SceneError, match="seed"):
        Noise(seed=-1)
    with pytest.raises(SceneError, match="width_mm must be > 0"):
        corridor(width_mm=-5)


def test_noise_is_seeded_and_has_the_rms_contrast():
    n = Noise(seed=3, contrast_rms=0.3, n_components=200)
    a, b = n.components(0.5), Noise(seed=3, contrast_rms=0.3, n_components=200).components(0.5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, Noise(seed=4, n_components=200).components(0.5))
    # RMS of a sum of independent-phase sinusoids: sqrt(sum a^2 / 2)
    assert np.sqrt((a[:, 2] ** 2).sum() / 2) / 0.5 == pytest.approx(0.3, rel=1e-12)
    t = Texture(0.5, (), n)
    assert t.components().shape == (200, 4)
