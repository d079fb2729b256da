"""Data flows one way: no library module imports the CLI or the demo, and the localization
package imports nothing that lies above it (sessions, recording, stages)."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "relattr_viz"
TOP = {"relattr_viz.cli", "relattr_viz.demo"}
#: ``python -m relattr_viz``: the entry point, above everything
ENTRY = "relattr_viz.__main__"
ABOVE_LOCALIZATION = {
    "relattr_viz.localize",
    "relattr_viz.record",
    "relattr_viz.visualize",
    "relattr_viz.viz",
    "relattr_viz.stages",
    "relattr_viz.convert",
    "relattr_viz.mcapio",
}


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def _module(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _under(name: str, prefixes: set[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_no_library_module_imports_the_cli_or_the_demo() -> None:
    for path in PACKAGE.rglob("*.py"):
        module = _module(path)
        if _under(module, TOP) or module == ENTRY or "_pb" in path.parts:
            continue
        bad = {n for n in _imports(path) if _under(n, TOP)}
        assert not bad, f"{module} imports {bad}"


def test_localization_imports_only_what_lies_below_it() -> None:
    for path in (PACKAGE / "localization").rglob("*.py"):
        bad = {n for n in _imports(path) if _under(n, ABOVE_LOCALIZATION | TOP)}
        assert not bad, f"{_module(path)} imports {bad}"


def test_the_protocol_module_is_a_re_export() -> None:
    import relattr_viz.localization as loc
    import relattr_viz.protocol as protocol

    assert all(getattr(protocol, name) is getattr(loc, name) for name in protocol.__all__)


def test_the_localization_package_names_every_export_lazily() -> None:
    import relattr_viz.localization as loc

    assert set(loc._EXPORTS) == set(loc.__all__)
    for name in loc.__all__:
        assert getattr(loc, name) is getattr(
            importlib.import_module(f"{loc.__name__}.{loc._EXPORTS[name]}"), name
        )


def test_the_cli_starts_without_the_heavy_libraries() -> None:
    """``--help`` stays fast and a command's memory stays its own: numba, torch, Ray and rerun are
    imported by the stages that use them, when they run."""
    heavy = ("numba", "torch", "ray", "rerun")
    code = f"import sys, relattr_viz.cli; print(*sorted(m for m in {heavy!r} if m in sys.modules))"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert done.stdout.strip() == "", done.stdout
