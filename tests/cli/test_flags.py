"""Flags are the names of the fields they fill (issue 20): every option of every command is spelled
``option_flag(field)``, with no table between them, and every option a library error names
(``RelattrError.option``) is a flag of some command, so the error's one line names a real flag."""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import Any

import typer.main

from relattr_viz.cli import app
from relattr_viz.errors import ConfigError, option_flag

PACKAGE = Path(__file__).resolve().parents[2] / "relattr_viz"
#: options a library error can name that no command takes as such: ``created_utc`` is set by
#: SOURCE_DATE_EPOCH; ``rankings`` is what ``--save-rankings`` sets (to 20, always valid);
#: ``pr_curves`` is the recording's data, given only by library callers
NOT_FLAGS = {"created_utc", "rankings", "pr_curves"}
#: the one flag that is not its field's name: ``--all`` (every NCLT session, convert-many's
#: ``all_sessions``), kept short because it is not stored in any output
SHORT = {("convert-many", "all_"): "--all"}


def _commands() -> dict[str, Any]:
    return typer.main.get_command(app).commands  # type: ignore[attr-defined,no-any-return]


def _field(param: Any) -> str:
    """The field a parameter fills: its name, less the ``_`` that keeps it off a builtin (``format_``)."""
    return str(param.name).removesuffix("_")


def test_every_flag_is_the_name_of_the_field_it_fills() -> None:
    wrong = []
    seen = 0
    for name, command in _commands().items():
        for p in command.params:
            if p.param_type_name != "option" or p.name == "help":
                continue
            long = [o for o in p.opts if o.startswith("--")]
            want = SHORT.get((name, p.name), option_flag(_field(p)))
            negative = [o for o in p.secondary_opts if o.startswith("--")]
            if long != [want] or negative not in ([], ["--no-" + want[2:]]):
                wrong.append((name, p.name, p.opts, p.secondary_opts))
            seen += 1
    assert seen > 100  # every command's options were walked
    assert wrong == []


def test_the_renamed_fields_have_their_flags() -> None:
    convert = {o for p in _commands()["convert"].params for o in p.opts}
    assert {"--grayscale", "--max-gap-s", "--undistort-map"} <= convert
    assert not {"--gray", "--max-gap", "--undistort"} & convert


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


def test_every_option_a_library_error_names_is_a_flag() -> None:
    named = _named_options()
    assert {"grid_cells", "session", "force", "undistort_map"} <= set(named)  # the scan sees them
    flags = {o for c in _commands().values() for p in c.params for o in p.opts}
    missing = {o: where for o, where in named.items() if o not in NOT_FLAGS and option_flag(o) not in flags}
    assert not missing, f"options named by library errors that no command has as a flag: {missing}"


def test_an_error_names_its_option_as_the_flag() -> None:
    assert option_flag("grid_cells") == "--grid-cells" and option_flag("max_gap_s") == "--max-gap-s"
    assert option_flag("figure", negated=True) == "--no-figure"
    err = ConfigError("must be >= 1, got 0", option="describers")
    assert str(err) == "describers must be >= 1, got 0"
    assert err.exact(option_flag) == "--describers must be >= 1, got 0"


def test_every_negated_flag_named_in_a_library_message_is_a_switch_of_a_command() -> None:
    """A message that tells the user to turn something off names a ``--no-`` switch that exists."""
    pattern = re.compile(r"option_flag\(\s*['\"](\w+)['\"],\s*negated=True\)")
    named = {
        field
        for path in PACKAGE.rglob("*.py")
        if "cli" not in path.parts
        for field in pattern.findall(path.read_text())
    }
    switches = {o for command in _commands().values() for p in command.params for o in p.secondary_opts}
    assert named >= {"descriptors", "figure"}
    assert {option_flag(n, negated=True) for n in named} <= switches
