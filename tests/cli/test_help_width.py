"""Help at 80 columns (issue 22): every flag name whole, no line wider than the terminal, and the
commands' descriptions rewrapped to the width rather than hard-wrapped where the docstring was."""

from __future__ import annotations

import itertools
import re

import pytest
from typer.testing import CliRunner

from tests.helpers.cli import COMMANDS, click_command

runner = CliRunner()


def _help(command: str, width: int = 80) -> str:
    r = runner.invoke(_app(), [command, "-h"], env={"COLUMNS": str(width)}, terminal_width=width)
    assert r.exit_code == 0, r.output
    return r.stdout


def _app():  # type: ignore[no-untyped-def]
    from relattr_viz.cli import app

    return app


@pytest.mark.parametrize("command", COMMANDS)
def test_help_at_80_columns_cuts_no_flag_name(command: str) -> None:
    text = _help(command)
    lines = text.splitlines()
    assert all(len(line) <= 80 for line in lines), [ln for ln in lines if len(ln) > 80]
    assert "…" not in text  # nothing is truncated
    for p in click_command(command).params:
        if getattr(p, "hidden", False):
            continue
        for name in (*p.opts, *p.secondary_opts):
            if name.startswith("-"):
                # whole, on one line: not followed by more of a name, not broken at a hyphen
                assert re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text), (command, name)
    # no flag-like fragment that ends a line mid-name (``--describer-``)
    assert not [ln for ln in lines if re.search(r"--[\w-]*-$", ln)], command


@pytest.mark.parametrize("command", COMMANDS)
def test_descriptions_are_rewrapped_not_hard_wrapped(command: str) -> None:
    lines = _help(command).splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.rstrip().endswith(":") and not ln.startswith(" "))
    body = lines[1:end]  # between the usage line and the first section
    for here, after in itertools.pairwise(body):
        if here.strip() and after.strip():  # a line inside a paragraph fills the width
            assert len(here) >= 56, (command, here)
    # the same text at 120 columns takes fewer lines: it follows the terminal, not the source
    wide = _help(command, 120).splitlines()
    wide_end = next(i for i, ln in enumerate(wide) if ln.rstrip().endswith(":") and not ln.startswith(" "))
    assert wide_end <= end
