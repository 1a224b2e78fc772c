"""The command line: same numbers as the API, one-line errors, non-zero exit codes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from guf.cli import main
from guf.plant.forces import force_report
from guf.plant.kinematics import WingCommand
from guf.plant.model import FlyModel


def run(args, capsys):
    with pytest.raises(SystemExit) as e:
        main(args)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_version_and_help(capsys):
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.startswith("guf ")
    code, out, _ = run(["--help"], capsys)
    assert code == 0 and "forces" in out


def test_forces_json_matches_api(capsys):
    code, out, _ = run(["forces", "--frequency-hz", "220", "--mean-stroke-deg", "0", "--speed-m-s", "0",
                        "--pitch-deg", "0", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    api = force_report(FlyModel(), WingCommand.from_edge(220.0, 0.0))
    np.testing.assert_allclose(d["parts"]["net_with_gravity"]["force_world_frame"],
                               api["parts"]["net_with_gravity"]["force_world_frame"], rtol=1e-14, atol=1e-18)
    assert set(d["parts"]) >= {"left", "right", "body_aero", "gravity", "total_aero", "net_with_gravity"}
    assert d["weight"] > 0 and "force" in d["units"]
    for part in d["parts"].values():
        assert {"force_body_frame", "force_world_frame", "moment_body_frame", "moment_world_frame"} <= set(part)


def test_hover_json(capsys):
    code, out, _ = run(["forces", "--hover", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    h = d["hover_trim"]
    assert h["found"] and h["force_residual_norm_over_weight"] <= 0.01
    assert 150 <= h["frequency_hz"] <= 260 and abs(h["mean_stroke_deg"]) <= 20


@pytest.mark.parametrize("args, needle", [
    (["forces", "--frequency-hz", "500"], "frequency_hz=500 is outside its limits [150, 260]"),
    (["forces", "--mean-stroke-deg", "45"], "mean_stroke_deg=45"),
    (["forces", "--speed-m-s", "abc"], "--speed-m-s"),
    (["forces", "--speed-m-s", "9"], "speed_m_s=9 is outside the model's envelope"),
    (["forces", "--coefficients", "nope"], "--coefficients"),
    (["forces", "--bogus"], "--bogus"),
])
def test_bad_arguments_exit_nonzero_with_one_line(args, needle, capsys):
    code, out, err = run(args, capsys)
    assert code != 0
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0]


def test_console_script_entry_point():
    p = subprocess.run([sys.executable, "-m", "guf.cli", "forces", "--frequency-hz", "1000"], capture_output=True,
                       text=True)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "frequency_hz" in p.stderr


HEAVY = ("numpy", "numba", "scipy", "xarray", "matplotlib", "control", "dask", "pandas")


@pytest.mark.parametrize("args", [["--help"], ["fly", "--help"], ["forces", "--help"], ["run", "--help"],
                                  ["eye", "--help"], ["eye", "render", "--help"], ["vision", "--help"]])
def test_help_imports_no_numerics(args):
    """Help pages are only click: no numpy, numba, xarray, matplotlib ... (what is imported, not how fast)."""
    code = ("import sys\nfrom guf.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n    assert e.code in (0, None), e.code\n"
            f"heavy = sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))\n"
            "print('HEAVY=' + ','.join(heavy))")
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "Usage:" in p.stdout
    assert p.stdout.strip().splitlines()[-1] == "HEAVY=", p.stdout.strip().splitlines()[-1]


def test_fly_hover_from_the_trim_cache(tmp_path, capsys, monkeypatch):
    """guf fly --hover solves the trim once: the second run reads it from the cache, and writes the same file."""
    import glob

    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path / "cache"))
    outs = []
    for k in range(2):
        code, out, _ = run(["fly", "--hover", "--duration-ms", "5", "--no-progress", "--out", str(tmp_path / f"r{k}")],
                           capsys)
        assert code == 0 and out.startswith("completed"), out
        assert len(glob.glob(str(tmp_path / "cache" / "hover_trim_*.json"))) == 1
        outs.append((tmp_path / f"r{k}" / "trajectory.nc").read_bytes())
    assert outs[0] == outs[1]


def test_fly_no_plot_writes_only_the_netcdf_and_imports_no_matplotlib(tmp_path):
    code = ("import sys\nfrom guf.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
            "print('MPL=' + str('matplotlib' in sys.modules) + ' XR=' + str('xarray' in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code, "fly", "--duration-ms", "3", "--no-progress", "--no-plot",
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "MPL=False XR=False"
    assert (tmp_path / "trajectory.nc").is_file() and not (tmp_path / "trajectory.png").exists()
