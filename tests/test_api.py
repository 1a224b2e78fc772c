"""The public API in guf/__init__.py: every name resolves, is documented, and ``import guf`` stays cheap."""

from __future__ import annotations

import subprocess
import sys

import pytest

import guf

# Names whose docstring lives in a file being rewritten elsewhere (guf/experiments/config.py is the lead's):
# tolerated as undocumented until then. The test fails once one gets its docstring: drop it from here then.
PENDING_DOCSTRINGS: set = set()


def _documented(obj) -> bool:
    """A docstring of its own: not None, not blank, not the signature a dataclass writes when there is none."""
    doc = obj.__doc__
    if not doc or not doc.strip():
        return False
    return not (isinstance(obj, type) and doc.startswith(f"{obj.__name__}("))


@pytest.mark.parametrize("name", [n for n in guf.__all__ if n != "__version__"])
def test_every_public_name_resolves_to_its_module_and_is_documented(name):
    obj = getattr(guf, name)
    module = guf._API[name]
    assert obj is getattr(__import__(module, fromlist=[name]), name)
    assert obj.__module__ == module, f"guf.{name} is defined in {obj.__module__}, the table says {module}"
    if name in PENDING_DOCSTRINGS:
        assert not _documented(obj), f"{module}.{name} has a docstring now: remove it from PENDING_DOCSTRINGS"
    else:
        assert _documented(obj), f"{module}.{name} has no docstring"


def test_names_dir_and_errors():
    assert guf.__all__[0] == "__version__" and len(set(guf.__all__)) == len(guf.__all__)
    assert set(guf.__all__) <= set(dir(guf))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        guf.no_such_name  # noqa: B018
    ns: dict = {}
    exec("from guf import *", ns)
    assert set(guf.__all__) <= set(ns)


def test_import_guf_is_cheap():
    """``import guf`` loads no scientific stack and no guf module but _version (names load on first use)."""
    code = ("import sys, guf; heavy = ('numpy', 'numba', 'scipy', 'control', 'xarray', 'matplotlib', 'click', "
            "'pydantic', 'dask'); print(sorted(m for m in sys.modules if m.split('.')[0] in heavy "
            "or (m.startswith('guf.') and m != 'guf._version')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
