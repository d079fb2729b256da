"""The command line run in the test's process, and what a failed command must print."""

from __future__ import annotations

from typer.testing import CliRunner, Result

from relattr_viz.cli import app

runner = CliRunner()


def cli(*args: object) -> Result:
    """``relattr-viz ARGS`` through typer's runner (stdout and stderr kept apart)."""
    return runner.invoke(app, [str(a) for a in args])


def sole_error_line(result: Result, *needles: str) -> str:
    """The failed command's stderr is one ``error: ...`` line holding every needle, and nothing
    else; exit status 2, no traceback. Returns the line."""
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in result.output
    return lines[0]
