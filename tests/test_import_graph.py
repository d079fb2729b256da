"""Data flows one way: every module imports only its own layer and the layers below it (function-
local and ``TYPE_CHECKING`` imports included), no import forms a circle, and every import names the
module that defines the name (re-exports live only in a package's ``__init__``).

The layers, bottom to top, are ``docs/architecture.md``'s; a new package is placed here too.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "relattr_viz"
ROOT = PACKAGE.parent

#: bottom to top; a module may import its own layer and those listed before it
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "relattr_viz",
            "relattr_viz.errors",
            "relattr_viz.limits",
            "relattr_viz.infiles",
            "relattr_viz.atomic",
            "relattr_viz.progress",
            "relattr_viz.signals",
            "relattr_viz.geo",
            "relattr_viz.grid",
            "relattr_viz.positive_kinds",
            "relattr_viz.imagesize",
            "relattr_viz.batching",
            "relattr_viz._jit",
        ),
    ),
    ("formats", ("relattr_viz.mcapio",)),
    ("readers", ("relattr_viz.sources", "relattr_viz.sample")),
    ("features", ("relattr_viz.features",)),
    ("descriptors", ("relattr_viz.packed_scan", "relattr_viz.descriptors", "relattr_viz.codes")),
    ("models", ("relattr_viz.attributes",)),
    ("retrieval", ("relattr_viz.localization",)),
    ("conversion", ("relattr_viz.conversion",)),
    ("runs", ("relattr_viz.runs",)),
    ("views", ("relattr_viz.viz",)),
    ("cluster", ("relattr_viz.cluster",)),
    ("stages", ("relattr_viz.stages",)),
    ("api", ("relattr_viz.api",)),
    ("cli", ("relattr_viz.cli", "relattr_viz.__main__")),
)


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module(p): p for p in PACKAGE.rglob("*.py") if "_pb" not in p.parts}


MODULES = _modules()


def _layer(module: str) -> int:
    """The index of ``module``'s layer (the longest prefix that names one)."""
    best, index = "", -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            inside = module == p or (module.startswith(p + ".") and p != "relattr_viz")
            if inside and len(p) > len(best):
                best, index = p, i
    return index


def _target(name: str) -> str:
    """The package module that ``import name`` loads last (a submodule, else its package)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _imports(module: str) -> Iterator[tuple[str, str, int]]:
    """``(imported module, imported name or "", line)`` of every relattr_viz import in ``module``."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package
                for _ in range(node.level - 1):
                    parent = parent.rpartition(".")[0]
                base = f"{parent}.{base}" if base else parent
            if base.split(".")[0] != "relattr_viz":
                continue
            for alias in node.names:
                yield base, alias.name, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "relattr_viz":
                    yield alias.name, "", node.lineno


def _edges(module: str) -> set[str]:
    out = set()
    for base, name, _ in _imports(module):
        full = f"{base}.{name}" if name else base
        target = _target(full) if name and full in MODULES else _target(base)
        if target and target != module:
            out.add(target)
    return out


def test_every_module_has_a_layer() -> None:
    assert [m for m in MODULES if _layer(m) < 0] == []


def test_no_module_imports_a_layer_above_its_own() -> None:
    bad = []
    for module in MODULES:
        own = _layer(module)
        for target in _edges(module):
            if _layer(target) > own:
                bad.append(f"{module} ({LAYERS[own][0]}) imports {target} ({LAYERS[_layer(target)][0]})")
    assert bad == []


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every import circle of ``graph`` (module -> the modules it imports): its strongly connected
    components of more than one module (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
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

    for module in graph:
        if module not in index:
            visit(module)
    return found


def test_no_import_forms_a_circle() -> None:
    assert circles({m: _edges(m) for m in MODULES}) == []


def _defined(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.If):  # a name defined in both branches of a platform check
            for sub in ast.walk(node):
                if isinstance(sub, (ast.FunctionDef, ast.ClassDef)):
                    names.add(sub.name)
    return names


def _import_sites() -> Iterator[tuple[Path, ast.ImportFrom]]:
    for folder in ("relattr_viz", "tests", "benchmarks", "scripts"):
        for path in (ROOT / folder).rglob("*.py"):
            if "_pb" in path.parts:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
                    continue
                if node.module.split(".")[0] == "relattr_viz":
                    yield path, node


def test_every_import_names_the_module_that_defines_the_name() -> None:
    """Outside a package's ``__init__`` nothing is re-exported: ``from relattr_viz.a.b import X``
    finds ``X`` defined in ``a/b.py`` (or ``X`` is a submodule)."""
    defined = {m: _defined(p) for m, p in MODULES.items() if p.name != "__init__.py"}
    bad = []
    for path, node in _import_sites():
        if node.module not in defined:
            continue  # a package (its __init__ is the public face) or generated code
        for alias in node.names:
            if alias.name not in defined[node.module] and f"{node.module}.{alias.name}" not in MODULES:
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {alias.name} from {node.module}")
    assert bad == []


def test_all_lists_only_names_the_module_defines() -> None:
    bad = []
    for module, path in MODULES.items():
        if path.name == "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        listed = [
            elt.value
            for node in tree.body
            if isinstance(node, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)
            for elt in getattr(node.value, "elts", [])
            if isinstance(elt, ast.Constant)
        ]
        own = _defined(path)
        imported_from_package = {
            alias.asname or alias.name
            for node in tree.body
            if isinstance(node, ast.ImportFrom)
            and (node.module or "").startswith("relattr_viz.")
            and "._pb." not in f"{node.module}."
            for alias in node.names
        }
        bad += [f"{module}: {n}" for n in listed if n not in own and n in imported_from_package]
    assert bad == []


def test_the_localization_package_names_every_export_lazily() -> None:
    import relattr_viz.localization as loc

    assert set(loc._EXPORTS) == set(loc.__all__)
    for name in loc.__all__:
        assert getattr(loc, name) is getattr(
            importlib.import_module(f"{loc.__name__}.{loc._EXPORTS[name]}"), name
        )


def test_the_layer_test_sees_a_violation_and_a_circle() -> None:
    """The checks above can fail: a reader importing a stage is above its layer, and a circle
    through three modules is found while a chain is not."""
    assert _layer("relattr_viz.sources.nclt.session") < _layer("relattr_viz.stages.convert")
    assert _layer("relattr_viz.viz.recording") > _layer("relattr_viz.runs.localize")
    assert _layer("relattr_viz.unknown_thing") == -1
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_the_cli_starts_without_the_heavy_libraries() -> None:
    """``--help`` stays fast and a command's memory stays its own: numba, torch, Ray and rerun are
    imported by the stages that use them, when they run."""
    heavy = ("numba", "torch", "ray", "rerun")
    code = f"import sys, relattr_viz.cli; print(*sorted(m for m in {heavy!r} if m in sys.modules))"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert done.stdout.strip() == "", done.stdout
