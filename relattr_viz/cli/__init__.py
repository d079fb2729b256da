"""The ``relattr-viz`` command line: parse, call one stage, report.

Each command calls one stage function and turns the package's own errors into a one-line message
on stderr and a non-zero exit code (:mod:`.report`); the option defaults are read from the options
dataclasses (:mod:`.defaults`). One module per command:

- :mod:`.convert_cmd` ``convert``, :mod:`.localize_cmd` ``localize``, :mod:`.demo_cmd` ``demo``,
  :mod:`.train_cmd` ``train-attributes``, :mod:`.codes_cmd` ``fit-codes``;
- :mod:`.many_cmd` ``convert-many`` and :mod:`.localize_many_cmd` ``localize-many`` (Ray is imported
  only when they run);
- :mod:`.table` the results table, :mod:`.progress` the progress bars and lines.

Heavy imports (torch, Ray, rerun) happen inside the commands, so ``--help`` stays fast.
"""

from __future__ import annotations

from relattr_viz.cli import (  # noqa: F401  (each registers its command on the app)
    codes_cmd,
    convert_cmd,
    demo_cmd,
    frontier_cmd,
    localize_cmd,
    localize_many_cmd,
    many_cmd,
    train_cmd,
)
from relattr_viz.cli.app import app
from relattr_viz.cli.progress import PROGRESS_SECONDS_ENV
from relattr_viz.cli.report import EXIT_ERROR, EXIT_INTERRUPTED

__all__ = ["EXIT_ERROR", "EXIT_INTERRUPTED", "PROGRESS_SECONDS_ENV", "app", "main"]


def main() -> None:
    app()
