"""The tutorial notebooks in examples/ run from top to bottom (their short settings, GUF_NOTEBOOK_SHORT=1), each
in a fresh kernel and a private working folder, so that they never rot; and they are stored without outputs.

Short-mode wall times on 2 cores, each notebook alone with a cold cache (the session's private GUF_CACHE_DIR,
tests/conftest.py): 01 25 s, 02 17 s (a vision calibration with the eye's fast renderer included), 03 9-26 s,
04 14-25 s (a local Dask cluster of 2 workers), 05 10-15 s (5 ARS iterations; its Stable-Baselines3 cells are
skipped without SB3, and take ~10 s more with it); up to 2-3x that on a loaded machine. All five run by default;
a notebook whose short run takes over a minute belongs under ``pytest.mark.slow`` (GUF_SLOW=1 runs it)."""

import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: seconds any one cell may take (the slowest: a vision calibration on a cold cache, ~20 s)
CELL_TIMEOUT_S = 300

NOTEBOOKS = [
    "01_trim_linearise_design.ipynb",
    "02_fly_the_full_model.ipynb",
    "03_custom_controller.ipynb",
    "04_sweep.ipynb",
    "05_deep_rl.ipynb",
]


def test_every_notebook_in_examples_is_run_here():
    """A new notebook in examples/ is added to NOTEBOOKS (and so executed by :func:`test_notebook_runs`)."""
    names = {p if isinstance(p, str) else p.values[0] for p in NOTEBOOKS}
    assert names == {p.name for p in EXAMPLES.glob("*.ipynb")}


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.ipynb")))
def test_notebook_is_stored_without_outputs(name):
    """Notebooks are committed clean (small diffs, no stale results)."""
    nb = nbformat.read(EXAMPLES / name, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{name}: clear its outputs before committing"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs(name, tmp_path, monkeypatch):
    """Every cell runs without an error in the notebook's short settings (the kernel inherits this process's
    environment: GUF_NOTEBOOK_SHORT=1 and the session's GUF_CACHE_DIR)."""
    monkeypatch.setenv("GUF_NOTEBOOK_SHORT", "1")
    monkeypatch.setenv("GUF_QUIET", "1")  # no progress bars in the cells' output
    nb = nbformat.read(EXAMPLES / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", allow_errors=False,
                                     resources={"metadata": {"path": str(tmp_path)}})
    t0 = time.perf_counter()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as e:  # the failing cell's source and traceback
        pytest.fail(f"{name}: {e}", pytrace=False)
    wall = time.perf_counter() - t0
    print(f"{name}: {wall:.1f} s")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    assert any(o.output_type == "display_data" and "image/png" in o.get("data", {})
               for c in nb.cells if c.cell_type == "code" for o in c.outputs), f"{name} drew no figure"
