"""`guf config check` refuses what `guf run` would fail on, each with one line naming the problem (issue 15):
eye maps with too few, non-finite, zero or coplanar rows; textures beyond the documented size; booleans where
numbers belong; TOML that is not UTF-8, nested too deeply, integers beyond conversion, a list for a table."""

import subprocess
import sys

import numpy as np
import pytest

from guf.vision.eye import icosphere
from guf.vision.scene import MAX_NOISE_COMPONENTS


def _ring(n, z=0.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([np.cos(a), np.sin(a), np.full(n, z)])


CSV = {
    "few": (np.eye(3)[:2], "has 2 directions"),
    "nan": (np.vstack([icosphere(1)[0][:11], [np.nan, 0, 1]]), "row 12 is not finite"),
    "zero": (np.vstack([icosphere(1)[0][:11], [0.0, 0.0, 0.0]]), "row 12 is not a unit vector"),
    "coplanar": (_ring(16), "span no sphere"),
}

TOML = {
    "nonutf8": (b'name = "x"\n\xff\xfe\n', "not a TOML file"),
    "deep": (("a = " + "[" * 3000 + "]" * 3000 + "\n").encode(), "nested too deeply"),
    "bigint": (("seed = " + "9" * 5000 + "\n").encode(), "not valid TOML"),
    "hugeint": (("duration_ms = " + "9" * 400 + "\n").encode(), "duration_ms: Input should be a valid number"),
    "listtable": (b"plant = [1, 2]\n", "plant: Input should be a valid dictionary"),
    "texture": (f'[scene]\nname = "noise-corridor"\nparams = {{n_components = {MAX_NOISE_COMPONENTS + 1}}}\n'.encode(),
                "n_components must be an integer in"),
    "boolnumber": (b'[scene]\nname = "arena"\nparams = {n_cycles = true}\n', "n_cycles takes a number"),
}


def _check(path):
    return subprocess.run([sys.executable, "-m", "guf", "config", "check", str(path)], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("kind", sorted(CSV))
def test_bad_eye_maps_are_refused_by_check(tmp_path, kind):
    rows, match = CSV[kind]
    csv = tmp_path / f"{kind}.csv"
    np.savetxt(csv, rows, delimiter=",")
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[eye]\nmap = "{csv}"\n')
    r = _check(cfg)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_good_eye_map_passes_check(tmp_path):
    csv = tmp_path / "ico.csv"
    np.savetxt(csv, icosphere(2)[0], delimiter=",")
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[eye]\nmap = "{csv}"\n')
    r = _check(cfg)
    assert r.returncode == 0, r.stderr
    assert ": valid; run key" in r.stdout and str(csv) in r.stdout  # checked, and the map kept in the config


@pytest.mark.parametrize("kind", sorted(TOML))
def test_bad_toml_is_one_line(tmp_path, kind):
    text, match = TOML[kind]
    cfg = tmp_path / f"{kind}.toml"
    cfg.write_bytes(text)
    r = _check(cfg)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and len(r.stderr) < 400
