"""The CLI's edge (issue 15): every bad input is one line ``guf: error: ...`` with exit 2 (bad input) or 1 (a
run or the program failed), never a traceback; output paths are checked before any work; config and sweep
names are safe file names; runs too short for their metrics are refused; no ok run has a NaN metric."""

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import guf.experiments.config as C
from guf.cli import main
from guf.errors import GufError
from guf.io import OutputPathError, check_figure_path, check_output_folder, figure_formats, name_problem

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"duration_ms": 60.0, "sensors": {"kind": "ideal"}, "analysis": {"settle_ms": 30.0, "compare_models": False},
         "reference": {"step_at_ms": 10.0}}


def cli(args, capsys):
    """(exit code, stdout, stderr) of ``guf ARGS`` run in this process."""
    with pytest.raises(SystemExit) as e:
        main(args)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def one_line_error(err: str) -> str:
    """The single stderr line of a failed command (asserting there is exactly one, and no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("guf: error: "), err
    return lines[0]


# ------------------------------------------------------------------------------------ output paths, before work
@pytest.fixture
def no_work(monkeypatch):
    """Replace every command's work by a recorder: a test sees whether any simulation (or report) started."""
    import guf.design.linear
    import guf.experiments.forces_report
    import guf.experiments.run
    import guf.experiments.sweep
    import guf.plant.simulate
    import guf.vision.calibrate
    import guf.vision.figures

    calls = []

    def rec(name):
        def f(*a, **k):
            calls.append(name)
            raise RuntimeError(f"{name} ran")
        return f

    for mod, name in [(guf.experiments.run, "run_and_write"), (guf.experiments.run, "run"),
                      (guf.plant.simulate, "fly_records"), (guf.experiments.sweep, "run_sweep"),
                      (guf.design.linear, "linearisation_at"), (guf.design.linear, "envelope"),
                      (guf.experiments.forces_report, "forces_report"), (guf.vision.calibrate, "calibrate"),
                      (guf.vision.figures, "fig4")]:
        monkeypatch.setattr(mod, name, rec(name))
    return calls


def _folder_commands(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "s"\n[config]\nduration_ms = 60.0\nsensors.kind = "ideal"\nanalysis.settle_ms = 30.0\n'
                     'reference.step_at_ms = 10.0\n[grid]\n"reference.speed_m_s" = [0.1, 0.2]\n')
    cfg = tmp_path / "c.toml"
    cfg.write_text(C.validate(SHORT).to_toml())
    return {
        "run config": ["run", str(cfg), "--no-progress"],
        "run step": ["run", "step", "--no-progress"],
        "run paper": ["run", "paper", "--no-progress"],
        "fly": ["fly", "--no-plot", "--no-progress"],
        "sweep": ["sweep", str(sweep), "--no-progress"],
        "report forces": ["report", "forces"],
        "vision calibrate": ["vision", "calibrate"],
    }


@pytest.mark.parametrize("command", ["run config", "run step", "run paper", "fly", "sweep", "report forces",
                                     "vision calibrate"])
@pytest.mark.parametrize("kind, needle", [("a file", "is a file, not a folder"),
                                          ("through a file", "passes through"),
                                          ("unwritable", "cannot write in")])
def test_bad_out_folder_is_refused_before_any_work(command, kind, needle, tmp_path, capsys, no_work):
    args = _folder_commands(tmp_path)[command]
    f = tmp_path / "afile"
    f.write_text("not a folder\n")
    out = {"a file": f, "through a file": f / "sub" / "dir", "unwritable": Path("/proc/guf_edge_test/out")}[kind]
    t0 = time.perf_counter()
    code, stdout, err = cli(args + ["--out", str(out)], capsys)
    elapsed = time.perf_counter() - t0
    line = one_line_error(err)
    assert code == 2 and needle in line and "--out" in line, line
    assert no_work == [] and elapsed < 2.0
    assert f.read_text() == "not a folder\n" and sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["afile", "sweep.toml", "c.toml"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through any permission bits")
def test_out_folder_without_permission_is_refused(tmp_path, capsys, no_work):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, _, err = cli(["run", "step", "--no-progress", "--out", str(locked / "x")], capsys)
    finally:
        locked.chmod(0o700)
    assert code == 2 and "cannot write in" in one_line_error(err) and no_work == []


@pytest.mark.parametrize("args", [["trim", "--speed-m-s", "0.1"], ["envelope"]])
@pytest.mark.parametrize("kind, needle", [("folder", "is a folder"), ("extension", "matplotlib cannot write .xyz"),
                                          ("through a file", "passes through")])
def test_bad_plot_path_is_refused_before_any_work(args, kind, needle, tmp_path, capsys, no_work):
    f = tmp_path / "afile"
    f.write_text("")
    plot = {"folder": tmp_path, "extension": tmp_path / "fig.xyz", "through a file": f / "fig.png"}[kind]
    code, _, err = cli(args + ["--plot", str(plot)], capsys)
    line = one_line_error(err)
    assert code == 2 and needle in line and "--plot" in line
    assert no_work == [] and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_eye_render_figure_checked_before_work(tmp_path, capsys, no_work):
    code, _, err = cli(["eye", "render", "--out", str(tmp_path / "view.docx")], capsys)
    assert code == 2 and "matplotlib cannot write .docx" in one_line_error(err) and no_work == []
    code, _, err = cli(["eye", "render", "--out", str(tmp_path)], capsys)
    assert code == 2 and no_work == []
    one_line_error(err)


def test_figure_formats_are_matplotlibs():
    from matplotlib.backend_bases import FigureCanvasBase

    assert figure_formats() == set(FigureCanvasBase.get_supported_filetypes())
    assert {"png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp", "raw", "rgba"} <= figure_formats()


def test_figure_path_checks(tmp_path):
    for ok in ("a.png", "b.PDF", "c.svg", "d.jpeg", "e.tiff", "noext", "new/sub/f.png"):
        assert check_figure_path(tmp_path / ok) == tmp_path / ok
    for bad in ("a.xyz", "a.docx", "a.png.gz"):
        with pytest.raises(OutputPathError, match="matplotlib cannot write"):
            check_figure_path(tmp_path / bad)
    with pytest.raises(OutputPathError, match="is a folder"):
        check_figure_path(tmp_path)
    assert sorted(tmp_path.iterdir()) == []  # the checks create nothing


def test_a_written_figure_of_each_checked_format(tmp_path):
    """What check_figure_path accepts, atomic_savefig writes (a few formats, with the matplotlib here)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from guf.io import atomic_savefig

    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1])
    for ext in ("png", "pdf", "svg", "eps", "jpg", "tif", "webp", "rgba"):
        p = check_figure_path(tmp_path / f"f.{ext}")
        atomic_savefig(p, fig)
        assert p.stat().st_size > 0


def test_output_folder_checks(tmp_path):
    assert check_output_folder(tmp_path) == tmp_path
    assert check_output_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # nothing created
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="is a file"):
        check_output_folder(tmp_path / "f")
    with pytest.raises(OutputPathError, match="passes through"):
        check_output_folder(tmp_path / "f" / "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # the write probe is gone


def test_output_checks_are_fast_in_a_fresh_process(tmp_path):
    f = tmp_path / "afile"
    f.write_text("")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "guf.cli", "run", "paper", "--out", str(f)], capture_output=True,
                       text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert p.returncode == 2 and one_line_error(p.stderr).endswith("is a file, not a folder")
    assert time.perf_counter() - t0 < 2.0


# ------------------------------------------------------------------------------------ safe names
BAD_NAMES = ["", "..", ".", "../..", "a/b", "/etc/x", "..\\x", ".hidden", "a\nb", "tab\tname", "x" * 101,
             " padded", "nul\x00"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_unsafe_config_names_are_refused(name):
    assert name_problem(name) is not None
    with pytest.raises(C.ConfigError, match=r"name: not a safe file name"):
        C.validate({**SHORT, "name": name})


@pytest.mark.parametrize("name", ["paper", "gust-0.2_m_s", "x" * 100, "run 2", "élan"])
def test_safe_names_are_kept(name):
    assert name_problem(name) is None
    assert C.validate({**SHORT, "name": name}).name == name


@pytest.mark.parametrize("name", ["../..", "/tmp/x", "", ".s"])
def test_unsafe_sweep_names_are_refused(name):
    from guf.experiments.sweep import SweepError, spec_from_dict

    with pytest.raises(SweepError, match=r"name: not a safe file name") as e:
        spec_from_dict({"name": name, "config": {}})
    assert "\n" not in str(e.value) and "Value error" not in str(e.value)


def test_unsafe_name_through_the_cli(tmp_path, capsys, no_work):
    cfg = tmp_path / "c.toml"
    cfg.write_text('name = "../../escape"\n')
    for args in (["config", "check", str(cfg)], ["run", str(cfg)]):
        code, _, err = cli(args, capsys)
        assert code == 2 and "name: not a safe file name" in one_line_error(err)
    assert no_work == []
    sweep = tmp_path / "s.toml"
    sweep.write_text('name = "/tmp/escape"\n[grid]\n"reference.speed_m_s" = [0.1]\n')
    code, _, err = cli(["sweep", str(sweep)], capsys)
    assert code == 2 and "name: not a safe file name" in one_line_error(err) and no_work == []


# ------------------------------------------------------------------------------------ runs too short
@pytest.mark.parametrize("over, needle", [
    ({"duration_ms": 0.5}, "shorter than one control step"),
    ({"duration_ms": 4.0, "controller": {"control_dt_ms": 5.0}}, "shorter than one control step"),
    ({"duration_ms": 60.0, "analysis": {"settle_ms": 50.0}}, "leaves 10 ms"),
    ({"duration_ms": 1030.0, "analysis": {"settle_ms": 1000.0}, "controller": {"control_dt_ms": 10.0}},
     "at least 50 ms"),
])
def test_runs_too_short_for_their_metrics_are_refused(over, needle):
    with pytest.raises(C.ConfigError, match=needle):
        C.validate({**SHORT, **over, "reference": {"step_at_ms": 0.0}})


def test_the_shortest_metric_window_is_accepted():
    cfg = C.validate({**SHORT, "duration_ms": 50.0, "analysis": {"settle_ms": 30.0}})
    assert cfg.duration_ms - cfg.analysis.settle_ms == C.MIN_METRIC_WINDOW_MS


def test_paper_too_short_for_its_settle_time(capsys, no_work):
    code, _, err = cli(["run", "paper", "--duration-ms", "1200", "--no-progress"], capsys)
    line = one_line_error(err)
    assert code == 2 and "settle_ms=3000" in line and "duration_ms=1200" in line and no_work == []


def test_a_short_ideal_run_has_finite_metrics():
    from guf.experiments.run import SUMMARY_META, run

    out = run(C.validate(SHORT))
    assert out.status == "ok"
    assert all(math.isfinite(out.summary[k]) for k in SUMMARY_META)
    assert out.summary["vision_saturated_fraction"] == 0.0  # ideal sensors never saturate


def test_no_ok_run_with_a_nan_metric():
    from guf.experiments.run import MetricsError, check_metrics

    cfg = C.validate(SHORT)
    good = {"tracking_rms_m_s": 0.01, "vision_saturated_fraction": 0.0}
    check_metrics(cfg, "ok", good)
    with pytest.raises(MetricsError, match="tracking_rms_m_s") as e:
        check_metrics(cfg, "ok", {**good, "tracking_rms_m_s": float("nan")})
    assert isinstance(e.value, GufError)
    check_metrics(cfg, "lost_control", {**good, "tracking_rms_m_s": float("nan")})  # its status says it


# ------------------------------------------------------------------------------------ the edge catches everything
@pytest.mark.parametrize("exc, code, needle", [
    (PermissionError(13, "Permission denied", "/x/y"), 2, "Permission denied: '/x/y'"),
    (IsADirectoryError(21, "Is a directory", "/x"), 2, "Is a directory: '/x'"),
    (FileExistsError(17, "File exists", "/x"), 2, "File exists: '/x'"),
    (FileNotFoundError(2, "No such file or directory", "/x"), 2, "No such file or directory"),
    (OSError(28, "No space left on device"), 1, "No space left on device"),
    (UnicodeDecodeError("utf-8", b"\xff\xfe", 0, 1, "invalid start byte"), 2, "not UTF-8"),
    (EOFError("Ran out of input"), 1, "ended unexpectedly"),
    (RuntimeError("boom\nsecond line"), 1, "unexpected RuntimeError: boom second line"),
    (KeyError("k"), 1, "unexpected KeyError"),
    (C.ConfigError("c.toml: bad"), 2, "c.toml: bad"),
])
def test_every_exception_is_one_line(exc, code, needle, tmp_path, capsys, monkeypatch):
    def boom(path):
        raise exc

    monkeypatch.setattr(C, "load", boom)
    got, _, err = cli(["config", "check", str(tmp_path / "c.toml")], capsys)
    line = one_line_error(err)
    assert got == code and needle in line, line
    assert "interrupted" not in err


def test_debug_shows_the_traceback(tmp_path, capsys, monkeypatch):
    def boom(path):
        raise RuntimeError("boom")

    monkeypatch.setattr(C, "load", boom)
    code, _, err = cli(["--debug", "config", "check", str(tmp_path / "c.toml")], capsys)
    assert code == 1 and "Traceback" in err and "RuntimeError: boom" in err
    code, _, err = cli(["config", "check", str(tmp_path / "c.toml")], capsys)  # --debug does not stick
    assert code == 1 and "Traceback" not in err


def test_a_real_interrupt_is_still_an_interruption(tmp_path, capsys, monkeypatch):
    def stop(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(C, "load", stop)
    code, _, err = cli(["config", "check", str(tmp_path / "c.toml")], capsys)
    assert code == 130 and "interrupted" in err and "error" not in err


def test_a_config_that_is_not_utf8(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b'name = "\xff\xfe"\n')
    code, _, err = cli(["config", "check", str(cfg)], capsys)
    assert code == 2
    one_line_error(err)


# ------------------------------------------------------------------------------------ eye render, sweep scheduler
@pytest.mark.parametrize("opt, value", [("--yaw-deg", "inf"), ("--pitch-deg", "nan"), ("--x-mm", "-inf"),
                                        ("--acceptance-deg", "inf"), ("--width-mm", "nan")])
def test_eye_render_refuses_non_finite_numbers(opt, value, tmp_path, capsys, no_work):
    code, _, err = cli(["eye", "render", opt, value, "--out", str(tmp_path / "v.png")], capsys)
    assert code == 2 and "not a finite number" in one_line_error(err) and no_work == []


@pytest.mark.parametrize("text", ["1,0,0\n0,1,0\nnan,0,0\n0,0,1\n", "1,0,0\n-1,0,0\n", "1,0,0\n0,1,0\n-1,0,0\n0,-1,0\n",
                                  "a,b,c\n", "1,2\n3,4\n", b"\xff\xfe\x00garbage"])
def test_eye_render_refuses_bad_eye_maps(text, tmp_path, capsys):
    m = tmp_path / "map.csv"
    m.write_bytes(text if isinstance(text, bytes) else text.encode())
    code, _, err = cli(["eye", "render", "--eye-map", str(m), "--out", str(tmp_path / "v.png")], capsys)
    assert code == 2 and str(m) in one_line_error(err)
    assert not (tmp_path / "v.png").exists()


@pytest.mark.parametrize("address", ["garbage", "http://127.0.0.1:8786", "tcp://127.0.0.1:99999", "tcp://host",
                                     "tcp://:8786", "tcp://h:1/path", ""])
def test_sweep_refuses_a_bad_scheduler_address(address, tmp_path, capsys, no_work):
    code, _, err = cli(["sweep", str(ROOT / "examples" / "sweep_gust_speed.toml"), "--scheduler", address,
                        "--out", str(tmp_path / "s")], capsys)
    assert code == 2 and "--scheduler" in one_line_error(err) and no_work == []
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://sched.example:443",
                                     "tcp://[::1]:8786"])
def test_good_scheduler_addresses_pass(address):
    from guf.experiments.sweep import check_scheduler_address

    assert check_scheduler_address(address) == address


@pytest.mark.parametrize("args, needle", [(["design", "--control-dt-ms", "nan"], "--control-dt-ms"),
                                          (["design", "--control-dt-ms", "0"], "--control-dt-ms"),
                                          (["envelope", "--max-speed-m-s", "inf"], "--max-speed-m-s")])
def test_non_finite_numbers_are_not_a_silent_answer(args, needle, capsys, no_work):
    code, out, err = cli(args, capsys)
    assert code == 2 and needle in one_line_error(err) and out == "" and no_work == []
