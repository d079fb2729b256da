"""The package stays readable: no module over 400 lines, no function over 60 (decorators and
option declarations included). Generated protobuf code is left out."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "relattr_viz"
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def _sources() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "_pb" not in p.parts)


def function_lengths(source: str) -> list[tuple[str, int]]:
    """``(name, lines)`` of every function, from its first decorator to its last line."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            start = min([d.lineno for d in node.decorator_list] + [node.lineno])
            out.append((node.name, (node.end_lineno or node.lineno) - start + 1))
    return out


def test_no_module_is_over_400_lines() -> None:
    long = {
        str(p.relative_to(PACKAGE)): n
        for p in _sources()
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}


def test_no_function_is_over_60_lines() -> None:
    long = [
        f"{p.relative_to(PACKAGE)}:{name} ({n})"
        for p in _sources()
        for name, n in function_lengths(p.read_text())
        if n > MAX_FUNCTION_LINES
    ]
    assert long == []


def test_the_measure_counts_decorators_and_bodies() -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(60))
    src = f"@decorator(\n    1,\n)\ndef f():\n{body}\n"
    assert function_lengths(src) == [("f", 64)]
