"""Worlds in experiment configs (scene.world, issue 17): validation before any work, the renderer the closed loop
gets, and (slow) a flight with vision in a world."""

from __future__ import annotations

import os

import numpy as np
import pytest

from guf.experiments import config as C

SLOW = os.environ.get("GUF_SLOW") == "1"


@pytest.mark.parametrize("text, match", [
    ('[scene]\nworld = "arena"\n', r"scene\.world 'arena': the vision calibration's path .* leaves the free space: "
                                   r"eye at \(-300, 0, 60\) mm is outside cylinder 'arena wall'"),
    ('[scene]\nworld = "nowhere.toml"\n', r"scene: no world file 'nowhere\.toml'"),
    ('[scene]\nworld = "nowhere"\n', r"scene: world 'nowhere' is neither a preset .* nor a world file"),
    ('[scene]\nname = "arena"\nworld = "arena"\n', r"give scene\.name \(and scene\.params\) or scene\.world"),
    ('[plant]\nstart_height_mm = 400.0\n[scene]\nworld = "wind-tunnel"\n',
     r"eye at \(0, 0, 400\) mm is outside box 'tunnel' of world 'wind-tunnel'"),
    ('[eye]\nrender = "table"\n[scene]\nworld = "corridor"\n', r"eye\.render = 'table' renders named scenes only"),
])
def test_bad_worlds_in_a_config_are_one_line_errors(text, match):
    with pytest.raises(C.ConfigError, match=match) as e:
        C.loads('name = "w"\n' + text, source="w.toml")
    assert "\n" not in str(e.value)


def test_a_pose_inside_a_solid_is_refused_at_config_check(tmp_path):
    """A world file whose box stands where the fly starts: guf config check says so, exit 2."""
    from click.testing import CliRunner

    from guf.cli import app

    world = tmp_path / "room.toml"
    world.write_text('[world]\nname = "room"\n[world.free_space]\nmin_mm = [-800, -200, 0]\nmax_mm = [800, 200, 300]\n'
                     'clearance_mm = 5\n[[objects]]\nkind = "ground"\nname = "floor"\n'
                     'texture = { kind = "checker", size_mm = 60, contrast = 0.5 }\n'
                     '[[objects]]\nkind = "box"\nname = "crate"\ncentre_mm = [0, 0, 60]\nsize_mm = [40, 40, 40]\n')
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'name = "c"\n[scene]\nworld = "{world}"\n')
    r = CliRunner().invoke(app, ["config", "check", str(cfg)])
    assert r.exit_code != 0
    assert "inside box 'crate' of world 'room'" in (r.output + str(r.exception))


def test_a_world_config_renders_with_the_world_renderer_and_keeps_time():
    """The closed loop's renderer for a world: the ray-casting renderer at every pose, the pose checked against the
    world's solids, the frame's time given to moving objects."""
    from guf.vision.eye import Eye, attitude_from_angles
    from guf.vision.render import Renderer
    from guf.vision.render.renderer import WorldSceneRenderer
    from guf.vision.scene import PoseError
    from guf.vision.world.presets import world_of

    cfg = C.validate({"name": "w", "scene": {"world": "corridor"}})
    w = cfg.scene.build()
    assert w is world_of("corridor")
    eye = Eye.icosphere()
    ren = Renderer.of(eye, w)
    assert isinstance(ren, WorldSceneRenderer) and ren.method == "world"
    R = attitude_from_angles(0.3, 0.1, -0.2)
    v = ren.render(np.array([0.0, 5.0, 60.0]), R)
    np.testing.assert_array_equal(v, ren.world.render(np.array([0.0, 5.0, 60.0]), R))
    with pytest.raises(PoseError, match="corridor"):
        ren.render(np.array([0.0, 80.0, 60.0]), R)
    with pytest.raises(Exception, match="renders named scenes"):
        Renderer.of(eye, w, method="rings")


def test_the_calibration_path_is_the_calibrations_recordings():
    """calibration_path_mm covers the forward sweep's and the climbs' extremes (x from -300 mm at 0.5 m/s, z from
    60 +- 45 mm)."""
    from guf.vision.calibrate import HEIGHT_MM, calibration_path_mm

    P = calibration_path_mm()
    assert P[:, 0].min() == pytest.approx(-300.0) and P[:, 0].max() == pytest.approx(150.0 - 0.5 * 5.0, abs=3.0)
    assert np.all(P[:, 1] == 0.0)
    assert P[:, 2].min() < HEIGHT_MM - 40 and P[:, 2].max() > HEIGHT_MM + 20


@pytest.mark.skipif(not SLOW, reason="slow: set GUF_SLOW=1 to run (calibrates the vision in a world, minutes)")
def test_a_six_dof_flight_with_vision_in_a_world(tmp_path):
    """The paper's step in 6 DOF with vision, flown in the corridor preset given as a world: it completes."""
    from guf.experiments.run import run

    cfg = C.validate({"name": "w", "duration_ms": 1500.0, "plant": {"six_dof": True},
                      "scene": {"world": "corridor"}, "reference": {"step_at_ms": 300.0},
                      "analysis": {"settle_ms": 1000.0}})
    r = run(cfg, progress=False)
    assert r.status == "ok"
