"""Runners for the sweep tests, imported by Dask workers (tests/ is put on their PYTHONPATH).

Each misbehaves once per run key (a marker file in $GUF_TEST_MARKERS records the first attempt), then
runs the real model: they stand in for a worker that dies or a task that fails transiently."""

import json
import os
from pathlib import Path

from guf.experiments.sweep import run_dataset


def _first_attempt(config_json: str) -> bool:
    from guf.experiments.config import validate

    key = validate(json.loads(config_json)).key()
    marker = Path(os.environ["GUF_TEST_MARKERS"]) / key
    if marker.exists():
        return False
    marker.touch()
    return True


def crash_once(config_json: str):
    """The worker process dies (as if killed by the OOM killer) on the first attempt of each run."""
    if _first_attempt(config_json):
        os._exit(17)
    return run_dataset(config_json)


def raise_once(config_json: str):
    if _first_attempt(config_json):
        raise RuntimeError("transient failure (test)")
    return run_dataset(config_json)


def always_crash(config_json: str):
    os._exit(17)
