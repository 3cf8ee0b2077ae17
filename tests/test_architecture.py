"""The package's shape: layered imports (import-linter contracts in .importlinter), no
import cycle between any two modules of ``src/``, and an import inside a function only with a
comment saying why."""

from __future__ import annotations

import ast
import io
import subprocess
import sys
import tokenize
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "flatfloor"


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append(
                        (child, iter(sorted(graph.find_modules_directly_imported_by(child)))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on_stack.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_no_import_cycle_anywhere() -> None:
    graph = grimp.build_graph("flatfloor")
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" ↔ ".join(c) for c in cycles)


def test_cycle_finder_finds_a_cycle() -> None:
    graph = grimp.ImportGraph()
    for m in ("p.a", "p.b", "p.c"):
        graph.add_module(m)
    graph.add_import(importer="p.a", imported="p.b")
    graph.add_import(importer="p.b", imported="p.a")
    graph.add_import(importer="p.b", imported="p.c")
    assert _cycles(graph) == [["p.a", "p.b"]]


def test_import_linter_contracts_are_kept() -> None:
    done = subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command;"
         " sys.exit(lint_imports_command())"],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "broken" in done.stdout and "0 broken" in done.stdout


# The command line loads the scientific stack only when a command runs (see the docstring of
# flatfloor.commands): its imports inside functions are the rule there, not the exception.
UNCOMMENTED_IMPORTS_ALLOWED = ("cli.py", "commands/")


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _function_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """The imports inside function bodies, except those under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(node, ast.If) and _is_type_checking(node.test) and child in node.body:
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)) and in_function:
                found.append(child)
            visit(child, in_function or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return found


def _comment_lines(source: str) -> set[int]:
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return {tok.start[0] for tok in tokens if tok.type == tokenize.COMMENT}


def _uncommented_function_imports(path: Path) -> list[int]:
    """Lines of the imports inside functions of ``path`` with no comment on the import's
    lines or the line just above it."""
    source = path.read_text(encoding="utf-8")
    comments = _comment_lines(source)
    return [
        node.lineno for node in _function_imports(ast.parse(source, str(path)))
        if not comments & set(range(node.lineno - 1, (node.end_lineno or node.lineno) + 1))
    ]


def test_imports_inside_functions_say_why() -> None:
    """Imports go at the module's top; one inside a function (a heavy or optional dependency
    that a light path must not load) says why in a comment on its line or the line above."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(UNCOMMENTED_IMPORTS_ALLOWED):
            continue
        bad += [f"src/flatfloor/{rel}:{line}" for line in _uncommented_function_imports(path)]
    assert not bad, "imports inside functions without a comment saying why: " + ", ".join(bad)


def test_uncommented_import_finder(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text(
        "from typing import TYPE_CHECKING\n"
        "import json\n"
        "def f():\n"
        "    import csv\n"
        "    # why: only here\n"
        "    import heapq\n"
        "    import bisect  # why\n"
        "    s = '# not a comment'\n"
        "    import zlib\n"
        "    if TYPE_CHECKING:\n"
        "        import decimal\n"
        "    def g():\n"
        "        from os import path\n"
        "    return lambda: __import__('os')\n"
    )
    assert _uncommented_function_imports(module) == [4, 9, 13]
