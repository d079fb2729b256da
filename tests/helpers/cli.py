"""The command line run in the test's process or in its own, and what a failed command must print."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any

import typer
from typer.testing import CliRunner, Result

from relattr_viz.cli import app

runner = CliRunner()


#: the commands whose options the CLI tests walk
COMMANDS = ("convert", "localize", "demo", "train-attributes", "convert-many", "localize-many")


def click_command(name: str) -> Any:
    """The click command behind a typer command (typer vendors its own click)."""
    return typer.main.get_command(app).commands[name]  # type: ignore[attr-defined]


def command_options(name: str) -> dict[str, Any]:
    """Every spelling of every option of a command, hidden ones included."""
    return {decl: p for p in click_command(name).params for decl in p.opts + p.secondary_opts}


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


def one_line_error(result: Result, *needles: str, code: int = 2) -> str:
    """The one ``error:`` line of a failed command (exit status ``code``, no traceback)."""
    assert result.exit_code == code, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    for n in needles:
        assert n in errors[0], (n, errors[0])
    return errors[0]


def run_cli(
    args: list[str], *, env: dict[str, str] | None = None, timeout: float = 60
) -> subprocess.CompletedProcess[str]:
    """``relattr-viz ARGS`` in its own process (a command that may block or needs its own signals)."""
    return subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *args],
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def bounded_cli(
    args: list[str], *, memory_gib: float = 4.0, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """``relattr-viz ARGS`` in its own process with its address space capped (RLIMIT_AS) and a
    time limit: a case that would allocate without bound ends in a MemoryError or a kill there,
    never in the suite's own process."""
    import resource

    cap = int(memory_gib * (1 << 30))

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    return subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *args],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=limit,
    )


def sole_error(proc: subprocess.CompletedProcess[str], *needles: str) -> str:
    """A process's stderr is one ``error: ...`` line holding every needle; exit status 2."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, (proc.returncode, proc.stderr[-2000:])
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]
