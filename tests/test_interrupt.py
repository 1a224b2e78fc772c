"""A result set is written whole: interrupting `guf run` (SIGINT, SIGKILL) before, during or after its write
leaves the folder's previous set or the new one, never a mix, and the next write removes what a killed run left
(guf.io.result_folder, docs/experiments.md "What is written when")."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import pytest

from guf.errors import ResultFolderError
from guf.io import SET_LIST, check_result_folder, remove_stale_temporaries, result_folder

CONFIG = ('name = "{name}"\nduration_ms = 300.0\n[sensors]\nkind = "ideal"\n[analysis]\nsettle_ms = 100.0\n'
          '[reference]\nstep_at_ms = 0.0\nspeed_m_s = {speed}\n')
CLI = [sys.executable, "-c", "from guf.cli import main; main()", "run"]
DEAD_PID = 99999999  # above Linux's largest pid (2**22): never a live process


def _temporaries(parent: Path, target: Path) -> list[str]:
    """The hidden leftovers of writers: result-set folders beside ``target``, .tmp files in it."""
    left = [p.name for p in parent.iterdir() if ".guf-new." in p.name or ".guf-old." in p.name]
    if target.is_dir():
        left += [p.name for p in target.iterdir() if p.name.endswith(".tmp")]
    return sorted(left)


def _snapshot(folder: Path) -> dict:
    """What identifies a set: its file names, the run_key each of results.nc, summary.json and config.toml
    carries, and the figures' bytes."""
    names = sorted(p.name for p in folder.iterdir())
    with netCDF4.Dataset(folder / "results.nc") as nc:
        nc_key = nc.getncattr("run_key")
    summary_key = json.loads((folder / "summary.json").read_text())["run_key"]
    from guf.experiments.config import load

    config_key = load(folder / "config.toml").key()
    return {"names": names, "keys": {nc_key, summary_key, config_key},
            "figures": {n: (folder / n).read_bytes() for n in names if n.endswith(".png")}}


def _run(cfg: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(CLI + [str(cfg), "--out", str(out), "--no-progress"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    """An old and a new set (configs that differ in their set-point speed), each from an uninterrupted run."""
    base = tmp_path_factory.mktemp("sets")
    out = {}
    for name, speed in (("old", 0.2), ("new", 0.25)):
        cfg = base / f"{name}.toml"
        cfg.write_text(CONFIG.format(name="intr", speed=speed))
        p = _run(cfg, base / name)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        out[name] = (cfg, base / name, _snapshot(base / name))
    assert out["old"][2]["keys"] != out["new"][2]["keys"] and all(len(s[2]["keys"]) == 1 for s in out.values())
    return out


def _which(folder: Path, sets) -> str:
    """'old' or 'new': which whole set ``folder`` holds (fails on a mix or a partial set)."""
    snap = _snapshot(folder)
    assert len(snap["keys"]) == 1, f"results.nc, summary.json and config.toml of different runs: {snap['keys']}"
    for name in ("old", "new"):
        ref = sets[name][2]
        if snap["keys"] == ref["keys"]:
            assert snap["names"] == ref["names"], f"the {name} set's files, but {snap['names']}"
            for fig, data in ref["figures"].items():
                assert snap["figures"][fig] == data, f"{fig} is not the {name} run's"
            return name
    raise AssertionError(f"a run_key of neither set: {snap['keys']}")


def _wait_for(cond, proc, timeout=60.0) -> bool:
    """Poll ``cond()`` every ms until it holds (True) or ``proc`` ends (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.001)
    raise AssertionError("timed out")


def _new_folder(parent: Path, target: Path, pid: int):
    """The hidden folder run ``pid`` writes its set into, or None."""
    for p in parent.glob(f".{target.name}.guf-new.{pid}.*"):
        return p
    return None


# (signal, when): before the write (while it simulates), as the hidden folder appears, once results.nc is in
# it, once the first figure is in it, after the swap (the new set in place, before the process has ended)
POINTS = [("before", None), ("appears", None), ("results.nc", "results.nc"), ("figure", "fig8.png"), ("after", None)]
FAST = [(signal.SIGINT, "before"), (signal.SIGINT, "figure"), (signal.SIGKILL, "before"), (signal.SIGKILL, "appears"),
        (signal.SIGKILL, "after")]
SLOW = [(sig, point) for sig in (signal.SIGINT, signal.SIGKILL) for point, _ in POINTS if (sig, point) not in FAST]
CASES = [pytest.param(sig, point, id=f"{sig.name}-{point}") for sig, point in FAST] + [
    pytest.param(sig, point, id=f"{sig.name}-{point}", marks=pytest.mark.slow) for sig, point in SLOW]

def _interrupt(sets, work: Path, sig, point: str) -> str:
    """Restore the old set into ``work/res``, start the new run there and send ``sig`` at ``point``; which set
    the folder then holds."""
    target = work / "res"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(sets["old"][1], target)
    proc = _run(sets["new"][0], target)
    try:
        if point == "before":
            time.sleep(0.5)  # python, guf and numba start (a whole run takes 1.5 s or more): nothing written yet
            assert _new_folder(work, target, proc.pid) is None and proc.poll() is None
        elif point == "after":
            new_key = next(iter(sets["new"][2]["keys"]))
            _wait_for(lambda: new_key in (target / "summary.json").read_text(), proc)
        else:
            name = dict(POINTS)[point]
            _wait_for(lambda: (f := _new_folder(work, target, proc.pid)) is not None
                      and (name is None or (f / name).exists()), proc)
        if proc.poll() is None:
            proc.send_signal(sig)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if sig == signal.SIGINT:  # an interrupted process cleans up after itself
        assert _temporaries(work, target) == []
    got = _which(target, sets)
    if point == "before":
        assert got == "old"
    if point == "after":
        assert got == "new"
    return got


@pytest.mark.parametrize("sig,point", CASES)
def test_an_interrupted_run_leaves_the_old_set_or_the_new(sets, tmp_path, sig, point):
    _interrupt(sets, tmp_path, sig, point)


def test_after_killed_runs_the_next_run_leaves_no_temporaries(sets, tmp_path):
    """SIGKILL mid-write leaves the hidden folder behind; it, another killed run's and an old .tmp file are there
    when the next run writes, which removes them and leaves the new set alone."""
    target = tmp_path / "res"
    _interrupt(sets, tmp_path, signal.SIGKILL, "figure")
    shutil.rmtree(target)
    shutil.copytree(sets["old"][1], target)
    (tmp_path / f".res.guf-new.{DEAD_PID}.ab12").mkdir()  # another killed run's
    stale = target / ".results.nc.k2j3h4.tmp"
    stale.write_bytes(b"CDF half a file")
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    assert len(_temporaries(tmp_path, target)) >= 3
    proc = _run(sets["new"][0], target)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert _temporaries(tmp_path, target) == [] and _which(target, sets) == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# ----------------------------------------------------------------------- the helper, without processes
def _write_set(path: Path, files: dict) -> Path:
    with result_folder(path) as tmp:
        for name, text in files.items():
            (tmp / name).write_text(text)
    return path


def test_result_folder_swaps_a_set_whole_and_lists_it(tmp_path):
    target = _write_set(tmp_path / "r", {"results.nc": "1", "fig8.png": "1"})
    assert json.loads((target / SET_LIST).read_text())["files"] == ["fig8.png", "results.nc"]
    _write_set(target, {"results.nc": "2"})  # a smaller set replaces the whole folder: no old figure stays
    assert sorted(p.name for p in target.iterdir()) == [SET_LIST, "results.nc"]
    assert (target / "results.nc").read_text() == "2" and sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    with pytest.raises(KeyboardInterrupt):
        with result_folder(target) as tmp:
            (tmp / "results.nc").write_text("3")
            raise KeyboardInterrupt
    assert (target / "results.nc").read_text() == "2" and sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_result_folder_without_an_atomic_exchange_renames_twice(tmp_path, monkeypatch):
    import guf.io as io

    monkeypatch.setattr(io, "_exchange", lambda a, b: False)
    target = _write_set(tmp_path / "r", {"results.nc": "1"})
    _write_set(target, {"results.nc": "2", "summary.json": "{}"})
    assert (target / "results.nc").read_text() == "2" and sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    real_rename = os.rename

    def another_set_arrives(src, dst):  # between the two renames another writer's set takes the place
        if ".guf-new." in str(src):
            real_rename(tmp_path / "other", dst)
        real_rename(src, dst)

    _write_set(tmp_path / "other", {"results.nc": "other"})
    monkeypatch.setattr(io.os, "rename", another_set_arrives)
    with pytest.raises(ResultFolderError, match=r"could not put the new set at .*/r: "):
        _write_set(target, {"results.nc": "3"})
    monkeypatch.setattr(io.os, "rename", real_rename)
    assert (target / "results.nc").read_text() == "other"  # a whole set, the other writer's
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_a_folder_of_other_files_is_not_replaced(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    (mine / "config.toml").write_text("mine")
    with pytest.raises(ResultFolderError, match=r"mine holds files that are not a guf result set's "
                                                r"\(config\.toml, notes\.txt\); not replacing it"):
        _write_set(mine, {"results.nc": "1"})
    assert sorted(p.name for p in mine.iterdir()) == ["config.toml", "notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    target = _write_set(tmp_path / "r", {"results.nc": "1"})
    (target / "notes.txt").write_text("added by hand")  # a file added to a result set is kept: refused
    with pytest.raises(ResultFolderError, match=r"\(notes\.txt\)"):
        check_result_folder(target)
    legacy = tmp_path / "legacy"  # written before sets carried their list
    legacy.mkdir()
    for n in ("results.nc", "summary.json", "fig8.png"):
        (legacy / n).write_text("old")
    _write_set(legacy, {"results.nc": "new"})
    (tmp_path / "file").write_text("x")
    with pytest.raises(ResultFolderError, match="exists and is not a folder"):
        check_result_folder(tmp_path / "file")
    with pytest.raises(ResultFolderError, match="is not a folder"):
        check_result_folder(tmp_path / "file" / "sub")
    (tmp_path / "empty").mkdir()
    check_result_folder(tmp_path / "empty")
    (tmp_path / "link").symlink_to(tmp_path / "empty")
    with pytest.raises(ResultFolderError, match="is a symbolic link"):
        check_result_folder(tmp_path / "link")


def test_the_current_folder_and_unwritable_places_are_refused(tmp_path, monkeypatch):
    target = _write_set(tmp_path / "r", {"results.nc": "1"})
    monkeypatch.chdir(target)
    for p in (".", target, tmp_path):
        with pytest.raises(ResultFolderError, match="current folder|not a guf result set's"):
            check_result_folder(p)
    monkeypatch.chdir(tmp_path)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root writes anywhere
            pytest.skip("running as root: every folder is writable")
        with pytest.raises(ResultFolderError, match="is not writable"):
            check_result_folder(locked / "new" / "r")
    finally:
        locked.chmod(0o700)


def test_stale_temporaries_are_removed_and_live_ones_kept(tmp_path):
    target = _write_set(tmp_path / "r", {"results.nc": "1"})
    dead_new = tmp_path / f".r.guf-new.{DEAD_PID}.ab12"
    dead_new.mkdir()
    (dead_new / "results.nc").write_text("partial")
    live_new = tmp_path / f".other.guf-new.{os.getppid()}.cd34"  # a writer that is running (pytest's parent)
    live_new.mkdir()
    old_tmp = tmp_path / ".x.nc.q8w7e6.tmp"
    old_tmp.write_text("")
    os.utime(old_tmp, (time.time() - 3600, time.time() - 3600))
    fresh_tmp = tmp_path / ".y.nc.r5t4y3.tmp"  # young, writer unknown: may be being written
    fresh_tmp.write_text("")
    moved_aside = tmp_path / f".gone.guf-old.{DEAD_PID}.ef56"  # killed between the two renames of a swap
    moved_aside.mkdir()
    (moved_aside / "results.nc").write_text("the old set")
    done = remove_stale_temporaries(tmp_path)  # a folder of the user's: guf's hidden folders only
    assert sorted(p.name for p in done) == sorted([dead_new.name, "gone"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live_new.name, old_tmp.name, fresh_tmp.name,
                                                                 "gone", "r"])
    assert (tmp_path / "gone" / "results.nc").read_text() == "the old set" and target.is_dir()
    done = remove_stale_temporaries(tmp_path, tmp_files=True)  # a folder only guf writes into: old .tmp files too
    assert [p.name for p in done] == [old_tmp.name]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live_new.name, fresh_tmp.name, "gone", "r"])

def test_the_commands_write_whole_sets_and_refuse_other_folders_before_work(tmp_path, capsys, monkeypatch):
    """guf fly's trajectory.nc and trajectory.png are one set (a --no-plot rerun leaves no old figure); guf run
    and guf fly refuse a folder of other files with one line, before simulating."""
    from guf.cli import main
    from guf.experiments import run as runner

    def cli(args):
        with pytest.raises(SystemExit) as e:
            main(args)
        out = capsys.readouterr()
        return e.value.code, out.out, out.err

    fly = ["fly", "--duration-ms", "3", "--no-progress", "--out", str(tmp_path / "f")]
    assert cli(fly)[0] == 0
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [SET_LIST, "trajectory.nc", "trajectory.png"]
    assert cli(fly + ["--no-plot"])[0] == 0
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [SET_LIST, "trajectory.nc"]
    (tmp_path / "f" / "notes.txt").write_text("mine")
    code, _, err = cli(fly)
    assert code == 2 and err.startswith("guf: error: ") and "(notes.txt); not replacing it" in err
    assert len(err.strip().splitlines()) == 1
    monkeypatch.setattr(runner, "run", lambda *a, **k: pytest.fail("simulated before checking the folder"))
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.format(name="c", speed=0.2))
    code, _, err = cli(["run", str(cfg), "--out", str(tmp_path / "f"), "--no-progress"])
    assert code == 2 and "(notes.txt); not replacing it" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "f"]
