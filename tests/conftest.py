"""Suite-wide settings: a private fit cache, and the slow-test policy."""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """The caches (stroke-averaged fit, vision calibrations, eye tables) of this test session only (never
    the user's), shared by the session's xdist workers: every cache entry is written atomically, so
    workers filling the same eye-table node or calibration at once are safe and the second finds it."""
    old = os.environ.get("GUF_CACHE_DIR")
    base = tmp_path_factory.getbasetemp()
    shared = base.parent / "guf_cache_shared" if os.environ.get("PYTEST_XDIST_WORKER") else base / "guf_cache"
    shared.mkdir(parents=True, exist_ok=True)
    os.environ["GUF_CACHE_DIR"] = str(shared)
    yield
    if old is None:
        os.environ.pop("GUF_CACHE_DIR", None)
    else:
        os.environ["GUF_CACHE_DIR"] = old


def pytest_collection_modifyitems(config, items):
    """Slow cases run when GUF_SLOW=1; otherwise only those marked as the representative subset."""
    if os.environ.get("GUF_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow: set GUF_SLOW=1 to run")
    for item in items:
        if "slow" in item.keywords and "representative" not in item.keywords:
            item.add_marker(skip)
