"""Library errors name an option (``RelattrError.option``); the command line shows it as its flag.
Every option a library error can name is a flag of some command, spelled by relattr_viz.flags."""

from __future__ import annotations

import ast
from pathlib import Path

import typer.main

from relattr_viz.cli import app
from relattr_viz.errors import ConfigError
from relattr_viz.flags import flag

PACKAGE = Path(__file__).resolve().parents[1] / "relattr_viz"
#: options a library error can name that no command takes as such: ``created_utc`` is set by
#: SOURCE_DATE_EPOCH; ``rankings`` is what ``--save-rankings`` sets (to 20, always valid);
#: ``pr_curves`` is the recording's data, given only by library callers
NOT_FLAGS = {"created_utc", "rankings", "pr_curves"}


def _named_options() -> dict[str, str]:
    """Each option name given as ``option="..."`` in the package, and a file that gives it."""
    found: dict[str, str] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if "_pb" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            value = node.value if isinstance(node, ast.keyword) and node.arg == "option" else None
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                found.setdefault(value.value, str(path.relative_to(PACKAGE)))
    return found


def _flags() -> set[str]:
    group = typer.main.get_command(app)
    names: set[str] = set()
    for command in group.commands.values():  # type: ignore[attr-defined]
        for param in command.params:
            names.update(o.split("/")[0] for o in (*param.opts, *param.secondary_opts))
    return names


def test_every_option_a_library_error_names_is_a_flag() -> None:
    named = _named_options()
    assert {"grid_cells", "session", "force", "undistort_map"} <= set(named)  # the scan sees them
    flags = _flags()
    missing = {o: where for o, where in named.items() if o not in NOT_FLAGS and flag(o) not in flags}
    assert not missing, f"options named by library errors that no command has as {{flag}}: {missing}"


def test_flag_spelling_and_the_message_it_gives() -> None:
    assert flag("grid_cells") == "--grid-cells" and flag("max_gap_s") == "--max-gap"
    assert flag("undistort_map") == "--undistort" and flag("grayscale") == "--gray"
    err = ConfigError("must be >= 1, got 0", option="describers")
    assert str(err) == "describers must be >= 1, got 0"
    assert err.exact(flag) == "--describers must be >= 1, got 0"
