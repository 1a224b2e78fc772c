"""guf animate: the wing phase rebuilt as the plant integrates it, the wings drawn where guf's kinematics puts
them, decodable mp4 and gif videos, one-line errors."""

import json
import math

import numpy as np
import pytest

from guf.cli import main
from guf.conventions import rot_x, rot_y, rot_z
from guf.experiments import animate as A
from guf.plant.kinematics import Kinematics, WingCommand, wing_poses_at
from guf.plant.morphology import DEFAULT_MORPHOLOGY

TS = 1.0  # ms, the control period of the synthetic results


def run(args, capsys):
    with pytest.raises(SystemExit) as e:
        main(args)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def synthetic_result(path, n=30, six_dof=False, latched=False):
    """A results.nc with the variables and attributes of a guf run (guf.loop.result), smooth made-up values."""
    import xarray as xr

    t = np.arange(n) * TS
    f = 216.0 + 6.0 * np.sin(t / 7.0)  # Hz
    phi = np.radians(-2.0 + np.cos(t / 5.0))
    pos = np.column_stack([0.02 * t, 0.01 * t if six_dof else 0 * t, 60.0 + 0.01 * t])
    theta = 0.03 + 0.02 * np.sin(t / 9.0)
    v = {"x_dot": t * 0 + 0.02, "x_dot_set_point": t * 0.001, "x_dot_estimate": t * 0.0009, "z_dot": t * 0 + 0.01,
         "theta": theta, "theta_estimate": theta + 0.001, "phi": phi, "f": f}
    ds = {k: (("time",), a, {"units": "1", "long_name": k}) for k, a in v.items()}
    ds["position"] = (("time", "axis"), pos, {"units": "mm", "long_name": "body CG position, world"})
    if six_dof:
        extra = {"roll": 0.1 * np.sin(t / 4.0), "pitch": theta, "yaw": 0.2 * np.sin(t / 6.0),
                 "amplitude_asym": 0.05 * np.sin(t / 3.0), "roll_mode": np.radians(3.0) * np.cos(t / 3.0)}
        for k, a in extra.items():
            ds[k] = (("time",), a, {"units": "rad", "long_name": k})
        # the command the wings follow: the pending command (not latched) or a latched one (made up, lagging)
        lag = np.roll(np.arange(n), 2 if latched else 0)
        lag[:2] = 0
        for k, src in (("wing_f", "f"), ("wing_phi", "phi"), ("wing_amplitude_asym", "amplitude_asym"),
                       ("wing_roll_mode", "roll_mode")):
            a = (v | extra)[src]
            ds[k] = (("time",), a[lag] if latched else a, {"units": "1", "long_name": k})
    cfg = {"name": "synthetic", "plant": {"six_dof": six_dof},
           "controller": {"control_dt_ms": TS, "commands": "wingbeat" if latched else "period"},
           "scene": {"name": "corridor", "params": {"width_mm": 100.0}}}
    attrs = {"title": "guf closed-loop run 'synthetic'", "guf_version": "test", "sensors": "vision",
             "config_json": json.dumps(cfg)}
    xr.Dataset(ds, coords={"time": (("time",), t), "axis": (("axis",), np.array(["x", "y", "z"]))},
               attrs=attrs).to_netcdf(path, engine="netcdf4")
    return path


# ------------------------------------------------------------------------------------ the wing motion
def test_wing_phase_and_joint_angles_match_the_plant():
    """Per-period commands flown by the plant as the loop does (guf.loop.plants.plant_piece: ceil(Ts spb f)
    equal steps per period): its recorded phase and joint angles at every step are the rebuilt ones."""
    from guf.plant.flyplant import REC_ANG, REC_PHASE, REC_T, FlyPlant, initial_state

    plant = FlyPlant(longitudinal=True)
    st = initial_state(position_mm=(0, 0, 60), pitch=0.03)
    n = 12
    f = 0.216 + 0.01 * np.sin(np.arange(n))
    phi = np.radians(-2.0 + 3.0 * np.cos(np.arange(n)))
    rows = []
    for k in range(n):
        m = int(math.ceil(TS * plant.steps_per_beat * f[k] - 1e-9))
        rec, status = plant.step(st, WingCommand(frequency=f[k], mean_stroke=phi[k]), m, record=True, dt=TS / m)
        assert status == 0
        rows.append(rec)
    rec = np.concatenate(rows)
    pending = np.zeros((n, 7))
    pending[:, 0], pending[:, 1] = f, phi
    seg = A.wing_segments(np.arange(n) * TS, TS, pending)
    fl = A.Flight("x", "", "run", np.arange(n) * TS, np.zeros((n, 3)), np.zeros((n, 3)), *seg,
                  kinematics=Kinematics(), morphology=DEFAULT_MORPHOLOGY)
    assert fl.phase_command(n * TS)[0] == pytest.approx(st.phase, abs=1e-12)
    for row in rec[::7]:
        t = row[REC_T]
        assert fl.phase_command(t)[0] == pytest.approx(row[REC_PHASE], abs=1e-12)
        ang = A.wing_state(fl, t)[1]
        np.testing.assert_allclose(ang.ravel(), row[REC_ANG:REC_ANG + 20], atol=1e-9)


def test_latched_commands_switch_at_each_wingbeats_start():
    n = 20
    t = np.arange(n) * TS
    pending = np.zeros((n, 7))
    pending[:, 0] = 0.2 + 0.01 * np.cos(t)
    pending[:, 1] = 0.01 * t
    active = np.roll(pending, 1, axis=0)
    seg_t, seg_p, seg_c = A.wing_segments(t, TS, pending, active)
    assert np.all(np.diff(seg_t) > 0)
    inner = ~np.isin(seg_t, t)  # the splits inside a period: at a whole wing phase, with that period's pending
    assert inner.sum() >= 3
    np.testing.assert_allclose(seg_p[inner], np.round(seg_p[inner]), atol=1e-12)
    k = np.floor(seg_t[inner] / TS).astype(int)
    np.testing.assert_array_equal(seg_c[inner], pending[k])
    # the phase is continuous: each segment ends where the next begins
    np.testing.assert_allclose(seg_p[:-1] + seg_c[:-1, 0] * np.diff(seg_t), seg_p[1:], atol=1e-12)


def _tips_by_the_library(path, t, six_dof):
    """The wing tips (2, 3) at time t (ms), world, mm: the phase integrated here from the file's frequency,
    the wing poses from guf.plant.kinematics, the body pose interpolated from the file."""
    import xarray as xr

    ds = xr.load_dataset(path)
    f = ds["f"].values * 1e-3
    k = int(np.floor(t / TS))
    phase = float(np.sum(f[:k]) * TS + f[k] * (t - k * TS))
    kw = dict(frequency=float(f[k]), mean_stroke=float(ds["phi"].values[k]))
    if six_dof:
        kw.update(amplitude_asym=float(ds["amplitude_asym"].values[k]), roll=float(ds["roll_mode"].values[k]))
    poses = wing_poses_at(Kinematics(), phase, WingCommand(**kw), t=t)
    tt = ds["time"].values
    p = np.array([np.interp(t, tt, ds["position"].values[:, i]) for i in range(3)])
    if six_dof:
        r, th, y = (np.interp(t, tt, ds[n].values) for n in ("roll", "pitch", "yaw"))
        R_WB = rot_z(y) @ rot_y(th) @ rot_x(r)
    else:
        R_WB = rot_y(np.interp(t, tt, ds["theta"].values))
    body = DEFAULT_MORPHOLOGY.body
    R = DEFAULT_MORPHOLOGY.wing.length
    tips = [body.hinge_left_B + poses.R_BW[0] @ [0, R, 0], body.hinge_right_B + poses.R_BW[1] @ [0, -R, 0]]
    return p + np.array(tips) @ R_WB.T


@pytest.mark.parametrize("six_dof", [False, True])
def test_the_drawn_wing_tips_are_where_the_kinematics_puts_them(tmp_path, six_dof):
    path = synthetic_result(tmp_path / "results.nc", six_dof=six_dof)
    fl = A.load(path)
    assert fl.six_dof == six_dof and not fl.latched and fl.scene is not None
    st = A.plan(fl, 3.0, 9.0, slowmo=500.0, fps=10.0)
    an = A.Animator(fl, st, camera="follow" if six_dof else "side", panels=("speed", "commands", "attitude"),
                    width=320)
    for t in (3.0, 5.37, 8.91):
        g = an.draw(t)
        drawn = np.array(g["artists"]["tips"].get_data_3d()).T
        np.testing.assert_allclose(drawn, _tips_by_the_library(path, t, six_dof), atol=1e-9)
        # the wing outlines reach the tips
        for k, line in enumerate(g["artists"]["outlines"]):
            pts = np.array(line.get_data_3d()).T
            assert np.min(np.linalg.norm(pts - drawn[k], axis=1)) < 1e-9
    assert an.frame(5.0).shape == (180, 320, 3)


# ------------------------------------------------------------------------------------ videos
@pytest.mark.parametrize("ext", ["gif", "mp4"])
def test_a_short_video_decodes_to_its_frames(tmp_path, capsys, ext):
    import imageio.v3 as iio

    path = synthetic_result(tmp_path / "results.nc", six_dof=(ext == "mp4"), latched=(ext == "mp4"))
    out = tmp_path / "sub" / f"fly.{ext}"
    code, stdout, err = run(["animate", str(path), "--out", str(out), "--t-start-ms", "2", "--t-end-ms", "3",
                             "--slowmo", "500", "--fps", "10", "--width", "320", "--panels", "all",
                             "--no-progress"], capsys)
    assert code == 0, err
    assert out.is_file() and "6 frames" in stdout
    frames = [fr for fr in iio.imiter(out)]
    assert len(frames) == 6
    assert all(fr.shape[:2] == (180, 320) for fr in frames)
    assert not list(out.parent.glob(".*"))  # no temporary file left
    # the frames differ (the wings move)
    assert np.abs(frames[0].astype(int)[..., :3] - frames[3].astype(int)[..., :3]).sum() > 0


def test_default_stretch_is_a_few_wingbeats_at_one_beat_per_second(tmp_path):
    fl = A.load(synthetic_result(tmp_path / "results.nc", n=40))
    st = A.plan(fl)
    assert st.t0 == 0.0
    assert st.t1 == pytest.approx(A.DEFAULT_BEATS / fl.seg_cmd[0, 0])
    beats = fl.phase_command(st.t1)[0] - fl.phase_command(st.t0)[0]
    # one wingbeat per second of video
    assert st.times.size / st.fps == pytest.approx(beats, rel=0.05)


# ------------------------------------------------------------------------------------ bad input
def _bad_inputs(tmp_path):
    good = synthetic_result(tmp_path / "results.nc")
    text = tmp_path / "notes.nc"
    text.write_text("not a netCDF file\n")
    import xarray as xr

    other = tmp_path / "other.nc"
    xr.Dataset({"a": (("x",), np.arange(3.0))}).to_netcdf(other, engine="netcdf4")
    afile = tmp_path / "afile"
    afile.write_text("x")
    return [
        ([str(tmp_path / "missing.nc"), "--out", str(tmp_path / "f.mp4")], "no such file"),
        ([str(text), "--out", str(tmp_path / "f.mp4")], "not a guf result file"),
        ([str(other), "--out", str(tmp_path / "f.mp4")], "not a guf result file"),
        ([str(good), "--out", str(afile / "f.mp4")], "cannot be written"),
        ([str(good), "--out", str(tmp_path / "f.avi")], "writes .mp4 or .gif"),
        ([str(good), "--out", str(tmp_path / "f.mp4"), "--t-end-ms", "500"], "beyond the last recorded state"),
        ([str(good), "--out", str(tmp_path / "f.mp4"), "--slowmo", "-3"], "--slowmo"),
        ([str(good), "--out", str(tmp_path / "f.mp4"), "--panels", "bogus"], "--panels"),
    ]


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys):
    for args, needle in _bad_inputs(tmp_path):
        code, out, err = run(["animate", *args, "--no-progress"], capsys)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2, (args, err)
        assert len(lines) == 1 and needle in lines[0], (args, err)
        assert not (tmp_path / "f.mp4").exists()


def test_a_recorded_wing_phase_is_used(tmp_path):
    """A result that records the plant's phase at each period's start (``wing_phase``) is drawn at it."""
    import xarray as xr

    path = synthetic_result(tmp_path / "results.nc")
    rebuilt = A.load(path)
    ds = xr.load_dataset(path)
    ph = np.array([rebuilt.phase_command(float(t))[0] for t in ds["time"].values])
    ds["wing_phase"] = (("time",), ph + 0.25)
    ds.to_netcdf(tmp_path / "r2.nc", engine="netcdf4")
    fl = A.load(tmp_path / "r2.nc")
    for t in (0.0, 4.5, 17.2):
        assert fl.phase_command(t)[0] == pytest.approx(rebuilt.phase_command(t)[0] + 0.25, abs=1e-12)


def test_the_eye_panel_shows_the_receptors_at_the_flys_pose(tmp_path, capsys):
    import imageio.v3 as iio

    from guf.vision.eye import Eye, eye_rotation
    from guf.vision.render.renderer import Renderer

    path = synthetic_result(tmp_path / "results.nc", six_dof=True)
    fl = A.load(path)
    an = A.Animator(fl, A.plan(fl, 2.0, 4.0, slowmo=500.0, fps=10.0), panels=("eye",), width=320)
    g = an.draw(3.3)
    ref = Renderer.of(Eye.icosphere(acceptance_deg=7.53), fl.scene, method="world").render(g["p_W"], eye_rotation(g["R_WB"], "level"))
    np.testing.assert_allclose(an.eye_view.values, ref, atol=1e-12)
    out = tmp_path / "eye.mp4"
    code, stdout, err = run(["eye", "movie", str(path), "--out", str(out), "--t-start-ms", "1", "--t-end-ms", "3",
                             "--slowmo", "500", "--fps", "10", "--width", "320", "--no-progress"], capsys)
    assert code == 0, err
    assert "11 frames" in stdout and len(list(iio.imiter(out))) == 11
