"""The shape of the source tree: no import circles, even through type-only or lazy imports, and short modules.

import-linter (tests/test_layering.py) checks the layers, but it leaves out imports under
``TYPE_CHECKING``: a type that lives in the wrong layer hides there, and two modules that
import each other that way are still tied together for a reader and a refactor. This test
reads every ``import`` statement of bila_sim and bila_model (module level, inside
functions, under ``TYPE_CHECKING``) and finds the circles among them.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bila_sim", "bila_model")
MAX_LINES = 600
"""The most lines a module may have; a language's lexicon (tables of words) is exempt."""


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def imported(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules that module ``name`` (file ``path``) imports anywhere in its text: for
    ``from a.b import c`` the module ``a.b.c`` when it is one, else ``a.b``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    out.add(f"{base}.{alias.name}")
                elif base in known:
                    out.add(base)
    out.discard(name)
    return out


def import_graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imported(name, path, known) for name, path in known.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_type_only_and_lazy_imports(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                           "    from pkg.b import B\n")
    (tmp_path / "pkg" / "b.py").write_text("def f():\n    from . import a\n")
    known = {"pkg": tmp_path / "pkg" / "__init__.py", "pkg.a": tmp_path / "pkg" / "a.py",
             "pkg.b": tmp_path / "pkg" / "b.py"}
    graph = {name: imported(name, path, known) for name, path in known.items()}
    assert graph == {"pkg": set(), "pkg.a": {"pkg.b"}, "pkg.b": {"pkg.a"}}
    assert circles(graph) == [["pkg.a", "pkg.b"]]


def test_no_module_imports_one_that_imports_it_back():
    found = circles(import_graph())
    assert not found, "modules that import each other (directly or round a circle, counting TYPE_CHECKING " \
                      f"and function-level imports): {found}; move the shared names below both"


def is_lexicon(path: Path) -> bool:
    """A language's tables of words: ``bila_sim/language/<code>/lexicon*.py``."""
    rel = path.relative_to(ROOT).parts
    return rel[:2] == ("bila_sim", "language") and len(rel) == 4 and rel[3].startswith("lexicon")


def test_no_module_is_over_600_lines_but_a_lexicon():
    long = {name: n for name, path in modules().items()
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES and not is_lexicon(path)}
    assert not long, f"modules over {MAX_LINES} lines: {long}; split them by what they hold"
