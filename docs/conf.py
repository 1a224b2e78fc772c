"""Sphinx configuration of guf's documentation site: ``make docs`` (docs/_build/html).

The Markdown pages docs/*.md are included as they are (myst-parser); the API reference is generated from the
docstrings (autodoc, autosummary: docs/api.rst, one page per module under docs/_api/, generated at build
time). Warnings are errors (``-W``) and every cross-reference must resolve (``-n``), except those to other
projects' types (numpy, xarray, python-control, ...), which would need their inventories from the network.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # the work tree's guf, installed or not

import guf  # noqa: E402

project = "guf"
author = "The guf developers"
copyright = "the guf developers, BSD-3-Clause"  # noqa: A001 (Sphinx's name)
release = guf.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = ["_build", "_templates", "Thumbs.db", ".DS_Store"]

# the Markdown pages: GitHub-style heading anchors, so links like page.md#a-heading resolve
myst_heading_anchors = 4
myst_enable_extensions = ["dollarmath"]

# the API reference
autosummary_generate = True
autosummary_imported_members = False
autodoc_member_order = "bysource"
# members are what a module defines (its __all__ may list names it re-exports, documented where defined)
autodoc_default_options = {"show-inheritance": True, "ignore-module-all": True,
                           "exclude-members": "model_config"}  # pydantic's settings of a config section
autodoc_typehints = "signature"
autodoc_preserve_defaults = False
add_module_names = False

nitpicky = True
# other projects' types (no intersphinx inventories offline) and the standard library's
nitpick_ignore_regex = [
    (r"py:(class|obj|data|exc|func|meth|attr|mod)",
     r"(np|numpy|npt|xr|xarray|ct|control|scipy|numba|matplotlib|mpl|plt|click|pydantic|dask|distributed|"
     r"pathlib|os|typing|collections|concurrent|multiprocessing|threading|dataclasses|enum|tomllib|io|"
     r"contextlib|subprocess|signal|types|abc|tqdm|gymnasium|pydantic_core)(\..*)?"),
    # a private name in a signature (a return annotation such as ``_Matrices``): not documented by design
    (r"py:(class|obj|func)", r"guf(\.\w+)*\._\w+"),
]

html_theme = "alabaster"
html_title = f"guf {release}"
html_static_path: list[str] = []


def _entry_points() -> str:
    """reST for the entry points re-exported by ``guf`` (guf.__all__), each linked to where it is documented."""
    lines = []
    for name in guf.__all__:
        if not name.startswith("_"):
            module = getattr(guf, name).__module__  # the defining module (imports it)
            lines.append(f"* :py:obj:`guf.{name} <{module}.{name}>` (:py:mod:`{module}`)")
    return "\n".join(lines) + "\n"


def _source_read(app, docname, source):
    """Fill the placeholder of docs/api.rst with the entry points' list (kept in step with guf.__all__)."""
    if docname == "api":
        source[0] = source[0].replace(".. guf-entry-points::\n", _entry_points())


_LITERAL = re.compile(r"(``.*?``)")


def _escape_bars(app, what, name, obj, options, lines):
    """guf's docstrings write a norm or an absolute value as |v| (plain text, as the terminal shows it), which
    reST would read as a substitution: escape every bar outside a double-backquoted literal and not starting a line."""
    for i, line in enumerate(lines):
        if "|" not in line or line.lstrip().startswith(("| ", "+-", "+=")):  # a line block or a grid table
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


_REST_SPECIAL = re.compile(r"([\\*_`|])")


def _config_fields(app, what, name, obj, options, lines):
    """A config section (a pydantic model of guf's) lists its fields below its docstring: each field's
    description, unit, limits and default, as ``guf config default --comments`` writes them
    (guf.experiments.configtoml.field_comment)."""
    try:
        from pydantic import BaseModel

        from guf.experiments.configtoml import field_comment
    except ImportError:  # pragma: no cover
        return
    if not (what == "class" and isinstance(obj, type) and issubclass(obj, BaseModel)
            and obj.__module__.startswith("guf.") and obj.model_fields):
        return
    lines += ["", ".. rubric:: Fields", ""]
    for field in obj.model_fields:
        text = " ".join(line[2:] for line in field_comment(obj, field))
        desc = " ".join((obj.model_fields[field].description or "").split())
        if desc and text.startswith(desc) and text != desc:  # the description, then (unit; limits; default)
            text = f"{desc} ({text[len(desc):].strip()})"
        lines.append(f"* ``{field}``" + (": " + _REST_SPECIAL.sub(r"\\\1", text) if text else ""))
    lines.append("")


def _no_model_signature(app, what, name, obj, options, signature, return_annotation):
    """A config section (a pydantic model) is built from keywords, one per field, each documented below it:
    show no constructor signature (pydantic's would spell out every field's validators)."""
    try:
        from pydantic import BaseModel
    except ImportError:  # pragma: no cover
        return None
    if what == "class" and isinstance(obj, type) and issubclass(obj, BaseModel):
        return "", None
    return None


def _public_bases(app, name, obj, options, bases):
    """Show a class's public bases: a private base (``_Section``, ``_Matrices``) is not documented, so it is
    replaced by its own bases."""
    out = []
    for b in bases:
        while isinstance(b, type) and b.__name__.startswith("_") and b.__module__.startswith("guf"):
            if not b.__bases__:
                break
            b = b.__bases__[0]
        if b not in out:
            out.append(b)
    bases[:] = out


def setup(app):
    """Sphinx's hook: connect the handlers above."""
    app.connect("source-read", _source_read)
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-process-docstring", _config_fields)
    app.connect("autodoc-process-signature", _no_model_signature)
    app.connect("autodoc-process-bases", _public_bases)
