"""The ``relattr-viz`` command line: parse, call one stage, report.

Each command calls one stage function and turns the package's own errors into a one-line message
on stderr and a non-zero exit code (:mod:`.report`). Options that several commands take are
declared once (:mod:`.options`, :mod:`.protocol_options`), single ones as ``Annotated`` aliases and
groups as blocks, dataclasses that :mod:`.blocks` spreads into flags; every flag is the name of the
field it fills with dashes, and an old spelling of a renamed flag is refused in one line
(:mod:`.renamed`). Defaults are read from the options dataclasses (:mod:`.defaults`). One module
per command:

- :mod:`.convert_cmd` ``convert``, :mod:`.localize_cmd` ``localize``, :mod:`.demo_cmd` ``demo``,
  :mod:`.train_cmd` ``train-attributes``, :mod:`.codes_cmd` ``fit-codes``;
- :mod:`.many_cmd` ``convert-many`` and :mod:`.localize_many_cmd` ``localize-many`` (Ray is imported
  only when they run);
- :mod:`.frontier_cmd` ``frontier``;
- :mod:`.table` the results table (:mod:`.wholedb_table` the whole-database one, :mod:`.columns`
  their shared columns), :mod:`.progress` the progress bars and lines.

Heavy imports (torch, Ray, rerun) happen inside the commands, so ``--help`` stays fast.
"""

from __future__ import annotations

from relattr_viz.cli import (  # noqa: F401  (each registers its command on the app)
    codes_cmd,
    convert_cmd,
    demo_cmd,
    export_cmd,
    frontier_cmd,
    localize_cmd,
    localize_many_cmd,
    many_cmd,
    train_cmd,
)
from relattr_viz.cli.app import app
from relattr_viz.cli.progress import PROGRESS_SECONDS_ENV
from relattr_viz.cli.report import EXIT_ERROR, EXIT_INTERRUPTED, exit_on_signals

__all__ = ["EXIT_ERROR", "EXIT_INTERRUPTED", "PROGRESS_SECONDS_ENV", "app", "main"]


def main() -> None:
    exit_on_signals()  # a signal before a command's work begins: one line, 130/143/129
    app()
