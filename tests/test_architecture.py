"""The package's architecture, read from the source with ``ast`` (nothing is imported):

* no import cycles between guf's modules (module-level and function-level imports alike);
* no ``from guf.x import _name`` of another module's private (single-underscore) name;
* imports point only to the same or a lower layer:
  base < plant < design < vision < loop < experiments < cli < top (``guf/__init__.py``, ``guf/__main__.py``).

Every violation is printed in the failure message, not only the first.
"""

from __future__ import annotations

import ast
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# The layers, lowest first. A module's layer is that of the longest entry that is the module or a package
# containing it ("guf.plant" covers guf.plant and guf.plant.*).
LAYERS = ("base", "plant", "design", "vision", "loop", "experiments", "learn", "cli", "top")
LAYER_OF = {
    "guf.conventions": "base",
    "guf.errors": "base",
    "guf.io": "base",
    "guf.kernels": "base",
    "guf.plots": "base",
    "guf.progress": "base",
    "guf.labels": "base",
    "guf.fields": "base",
    "guf._version": "base",
    "guf.plant": "plant",
    "guf.design": "design",
    "guf.vision": "vision",
    "guf.loop": "loop",
    "guf.experiments": "experiments",
    "guf.learn": "learn",
    "guf.cli": "cli",
    "guf.__main__": "top",
}
TOP_PACKAGE_LAYER = "top"  # guf/__init__.py itself


@dataclass(frozen=True)
class Edge:
    """One import statement's dependency of ``src`` on ``dst`` (module names), at ``path:line``."""

    src: str
    dst: str
    path: str
    line: int


@dataclass(frozen=True)
class PrivateImport:
    """``from dst import name`` (``name`` private to ``dst``) in module ``src`` at ``path:line``."""

    src: str
    dst: str
    name: str
    path: str
    line: int


def module_names(root: Path, package: str = "guf") -> dict[str, Path]:
    """Every module of ``package`` under ``root`` (the folder holding the package): name -> file.
    A package's ``__init__.py`` is the module named after the package."""
    out = {}
    for f in sorted((root / package).rglob("*.py")):
        parts = list(f.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _resolve(module: str | None, level: int, importer: str, is_package: bool) -> str:
    """The absolute module name of a (possibly relative) ``from`` import inside ``importer``."""
    if level == 0:
        return module or ""
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _known(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of the dotted ``name`` that is one of ``modules`` (None if outside them)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def scan(root: Path, package: str = "guf") -> tuple[dict[str, Path], list[Edge], list[PrivateImport]]:
    """Every import statement between the modules of ``package`` (anywhere in a file: module level,
    in functions, under ``if``/``try``): the modules, the edges and the private-name imports.

    ``import a.b.c`` is an edge to a.b.c; ``from a.b import c`` is an edge to the submodule a.b.c when
    there is one, else to a.b; relative imports are resolved against the importing module."""
    modules = module_names(root, package)
    edges: list[Edge] = []
    private: list[PrivateImport] = []
    for mod, path in modules.items():
        rel = str(path.relative_to(root))
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    dst = _known(alias.name, modules)
                    if dst is not None:
                        edges.append(Edge(mod, dst, rel, node.lineno))
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node.module, node.level, mod, is_package)
                if _known(base, modules) is None:
                    continue
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    if sub in modules:  # a submodule: an edge to it, and never a private *name*
                        edges.append(Edge(mod, sub, rel, node.lineno))
                        continue
                    dst = _known(base, modules)
                    edges.append(Edge(mod, dst, rel, node.lineno))
                    name = alias.name
                    if name.startswith("_") and not (name.startswith("__") and name.endswith("__")) and dst != mod:
                        private.append(PrivateImport(mod, dst, name, rel, node.lineno))
    return modules, edges, private


def layer(mod: str) -> str | None:
    """The layer of module ``mod`` (None if it has none)."""
    if mod == "guf":
        return TOP_PACKAGE_LAYER
    parts = mod.split(".")
    for k in range(len(parts), 0, -1):
        got = LAYER_OF.get(".".join(parts[:k]))
        if got is not None:
            return got
    return None


def find_cycles(edges: list[Edge]) -> list[tuple[list[str], list[str]]]:
    """One cycle (``[a, b, ..., a]``) through every strongly connected component of the import graph
    that has more than one module or a module importing itself (Tarjan's algorithm, then a shortest
    cycle through the component's first module by breadth-first search inside the component), with
    the component's modules: a list of (cycle, members)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.src, set()).add(e.dst)
        graph.setdefault(e.dst, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    sccs: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:  # recursion depth <= number of modules (~60)
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            sccs.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    cycles = []
    for comp in sccs:
        if len(comp) == 1 and comp[0] not in graph[comp[0]]:
            continue
        members, start = set(comp), comp[0]
        parent: dict[str, str] = {}
        frontier, seen = [start], {start}
        end = None
        while frontier and end is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w == start:
                        end = v
                        break
                    if w not in seen:
                        seen.add(w)
                        parent[w] = v
                        nxt.append(w)
                if end is not None:
                    break
            frontier = nxt
        path = [end]
        while path[-1] != start:
            path.append(parent[path[-1]])
        cycles.append(([start] + path[::-1][1:] + [start] if len(path) > 1 else [start, start], comp))
    return cycles


def check(root: Path, package: str = "guf", ignore: frozenset[str] = frozenset()) -> dict[str, list[str]]:
    """Every violation in the package under ``root``, as readable lines by kind ("cycles", "private",
    "layers"). The imports made by the modules in ``ignore`` are left out of all three checks."""
    modules, edges, private = scan(root, package)
    edges = [e for e in edges if e.src not in ignore]
    private = [p for p in private if p.src not in ignore]
    where = {}
    for e in edges:
        where.setdefault((e.src, e.dst), f"{e.path}:{e.line}")
    cycles = [" -> ".join(c) + "   (" + ", ".join(where[(a, b)] for a, b in zip(c, c[1:])) + ")"
              + (f"; tangle of {len(comp)} modules: {', '.join(comp)}" if len(comp) > len(set(c)) else "")
              for c, comp in find_cycles(edges)]
    priv = [f"{p.path}:{p.line}: {p.src} imports private {p.dst}.{p.name}" for p in private]
    layers = []
    for m in sorted(modules):
        if m not in ignore and layer(m) is None:
            layers.append(f"{modules[m].relative_to(root)}: {m} belongs to no layer")
    for e in edges:
        a, b = layer(e.src), layer(e.dst)
        if a is not None and b is not None and LAYERS.index(b) > LAYERS.index(a):
            layers.append(f"{e.path}:{e.line}: {e.src} ({a}) imports {e.dst} ({b}), a higher layer")
    return {"cycles": cycles, "private": priv, "layers": layers}


def _report(kind: str, lines: list[str]) -> str:
    return f"{len(lines)} {kind} violation(s):\n  " + "\n  ".join(lines)


@pytest.fixture(scope="module")
def violations():
    return check(SRC)


def test_no_import_cycles(violations):
    if violations["cycles"]:
        pytest.fail(_report("import-cycle", violations["cycles"]), pytrace=False)


def test_no_private_name_imports(violations):
    if violations["private"]:
        pytest.fail(_report("private-import", violations["private"]), pytrace=False)


def test_layers(violations):
    if violations["layers"]:
        pytest.fail(_report("layering", violations["layers"]), pytrace=False)


# ---------------------------------------------------------------------------------------------------------
# The checker can fail: a synthetic package with one violation of each kind, and one clean import of each
# form it must follow (relative, function-level, submodule through ``from pkg import mod``).

def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(textwrap.dedent(text))


def test_checker_reports_each_kind(tmp_path):
    _write(tmp_path, {
        "guf/__init__.py": "from guf._version import __version__\n",
        "guf/_version.py": "__version__ = '0'\n",
        "guf/io.py": "def _helper():\n    pass\n",
        "guf/plant/__init__.py": "",
        # cycle plant.a -> plant.b -> plant.a, b's half inside a function and relative
        "guf/plant/a.py": "from guf.plant import b\n",
        "guf/plant/b.py": "def f():\n    from . import a\n",
        # private import, inside a function
        "guf/plant/c.py": "def g():\n    from guf.io import _helper\n",
        # upward import: plant -> design
        "guf/plant/d.py": "import guf.design.e\n",
        "guf/design/__init__.py": "",
        "guf/design/e.py": "from ..plant.c import g\nfrom guf.plant import c\n",
        # a module with no layer
        "guf/stray.py": "",
    })
    v = check(tmp_path)
    assert v["cycles"] == ["guf.plant.a -> guf.plant.b -> guf.plant.a   (guf/plant/a.py:1, guf/plant/b.py:2)"]
    assert v["private"] == ["guf/plant/c.py:2: guf.plant.c imports private guf.io._helper"]
    assert "guf/plant/d.py:1: guf.plant.d (plant) imports guf.design.e (design), a higher layer" in v["layers"]
    assert "guf/stray.py: guf.stray belongs to no layer" in v["layers"]
    assert len(v["layers"]) == 2  # design -> plant (relative and submodule forms) is allowed
    _, edges, _ = scan(tmp_path)
    assert {(e.src, e.dst) for e in edges if e.src == "guf.design.e"} == {("guf.design.e", "guf.plant.c")}
    # the same tree with the offending modules ignored is clean
    assert not any(check(tmp_path, ignore=frozenset({"guf.plant.b", "guf.plant.c", "guf.plant.d",
                                                      "guf.stray"})).values())


def test_checker_longer_cycle_and_self_import(tmp_path):
    _write(tmp_path, {
        "guf/__init__.py": "",
        "guf/plant/__init__.py": "",
        "guf/plant/x.py": "import guf.plant.y\n",
        "guf/plant/y.py": "from guf.plant.z import thing\n",
        "guf/plant/z.py": "thing = 1\nfrom guf.plant import x\n",
        "guf/plant/w.py": "import guf.plant.w\n",
        # a tangle: a <-> b <-> c (one report, naming all three)
        "guf/plant/a.py": "from guf.plant import b\n",
        "guf/plant/b.py": "import guf.plant.a\nimport guf.plant.c\n",
        "guf/plant/c.py": "from . import b\n",
    })
    cycles = sorted(check(tmp_path)["cycles"])
    assert [c.split("   ")[0] for c in cycles] == ["guf.plant.a -> guf.plant.b -> guf.plant.a",
                                                   "guf.plant.w -> guf.plant.w",
                                                   "guf.plant.x -> guf.plant.y -> guf.plant.z -> guf.plant.x"]
    assert cycles[0].endswith("; tangle of 3 modules: guf.plant.a, guf.plant.b, guf.plant.c")
