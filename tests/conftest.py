"""Suite-wide settings: a private fit cache, and the slow-test policy."""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """The stroke-averaged fit cache of this test session only (never the user's)."""
    old = os.environ.get("GUF_CACHE_DIR")
    os.environ["GUF_CACHE_DIR"] = str(tmp_path_factory.mktemp("guf_cache"))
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
