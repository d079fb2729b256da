"""``relattr-viz localize-many``: every ordered pair of converted sessions on Ray, into one matrix.

Exit status: 0 when every pair succeeded, 1 when the run finished but some pairs failed (each is
listed with its error), 2 for an error that stopped the run, 130 on Ctrl-C.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli import protocol_options as po
from relattr_viz.cli.app import command
from relattr_viz.cli.defaults import default
from relattr_viz.cli.many_cmd import many_reported
from relattr_viz.cli.report import EXIT_FAILED, say
from relattr_viz.cluster.runner import EngineOptions

if TYPE_CHECKING:
    from relattr_viz.runs.matrix import MatrixRun

__all__ = ["localize_many"]


def _show_matrix(run: MatrixRun) -> None:
    """The matrix table when a pair succeeded, and every failed pair."""
    if len(run.cells) - len(run.failed):
        _print_matrix(run)
        return
    from relattr_viz.runs.matrix import short_reason

    names = [s.session for s in run.sessions]
    for c in run.failed:
        say(f"{names[c.database]} -> {names[c.queries]}: FAILED: {short_reason(c.error or '')}")


def _print_matrix(run: MatrixRun) -> None:
    from rich.console import Console
    from rich.table import Table

    from relattr_viz.runs.matrix import short_reason
    from relattr_viz.viz.matrix_view import method_trends, slope_notes

    n_ok = len(run.cells) - len(run.failed)
    table = Table(
        title=(
            f"{n_ok} of {len(run.cells)} pairs of {len(run.sessions)} sessions: {run.config.trials} trials, "
            f"{run.config.classes} classes, N = {run.config.prototypes}, seed {run.config.seed}"
        )
    )
    for col in ("method", "mean mAP", "min", "max", "chance", "per 100 days"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    trends = method_trends(run)
    for t in trends:
        slope = "-" if t.slope_per_100_days is None else f"{t.slope_per_100_days:+.3f}"
        table.add_row(t.method, f"{t.mean:.3f}", f"{t.low:.3f}", f"{t.high:.3f}", f"{t.chance:.3f}", slope)
    Console().print(table)
    for note in slope_notes(trends):
        say(f"per 100 days: {note}")
    names = [s.session for s in run.sessions]
    for c in run.failed:
        say(f"{names[c.database]} -> {names[c.queries]}: FAILED: {short_reason(c.error or '')}")


Inputs = Annotated[list[Path], typer.Argument(help="Converted sessions: MCAP files, or folders of them.")]
Out = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="The matrix JSON to write (one pair: localize's JSON); required."),
]
Pair = Annotated[
    list[str] | None,
    typer.Option("--pair", help="DATABASE:QUERIES, by session name or file (repeatable; default: all)."),
]
Rrd = Annotated[Path | None, typer.Option("--rrd", help="Write a Rerun recording of the matrix here (.rrd).")]
MaxRetries = Annotated[int, typer.Option(help="Reruns of a pair whose worker process died.")]


@command("localize-many")
def localize_many(
    inputs: Inputs,
    out: Out = None,
    pair: Pair = None,
    protocol: po.ProtocolFlags = po.ProtocolFlags(),
    model: o.DescriptorModel = None,
    rrd: Rrd = None,
    ray: o.RayFlags = o.RayFlags(),
    max_retries: MaxRetries = default(EngineOptions, "max_retries"),
    fit_session: po.FitSession = None,
    force: o.ReplaceOutputs = False,
) -> None:
    """Localize every ordered pair (database session, query session) on Ray, into one matrix.

    Each cell is what `localize DB QUERIES` gives with the same options and seed. The JSON holds,
    per method, mAP ± std and chance for every pair with the time gap between its sessions.
    """
    from relattr_viz.stages.localize_many import LocalizeManyRequest, run_localize_many

    if out is None:
        raise typer.BadParameter("missing: give the matrix JSON to write", param_hint="'--out' / '-o'")
    with many_reported():
        request = LocalizeManyRequest(
            inputs,
            out,
            pair or (),
            protocol.config(),
            model=model,
            rrd=rrd,
            max_retries=max_retries,
            force=force,
            command=("relattr-viz", *sys.argv[1:]),
            fit_session=fit_session,
        )
        with _pairs_progress() as progress:
            outcome = run_localize_many(
                request, ray.options(), progress.update, on_run=progress.then(_show_matrix)
            )
        say(f"wrote {outcome.results}")
        if outcome.recording is not None:
            say(f"wrote {outcome.recording} (open it with: rerun {outcome.recording})")
    run = outcome.run
    if run.failed:
        raise typer.Exit(EXIT_FAILED)


#: the bar's phase while Ray starts and the sessions are read
STARTING = "starting Ray, reading the sessions"


class _PairsBar:
    """The pairs' progress bar; it is closed before anything else is printed."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar
        # a named phase until the first pair is counted (not ``0/?``): Ray starts first
        self.task = bar.add_task(STARTING, total=None, count="")

    def update(self, done: int, total: int | None) -> None:
        count = f"{done}/{total}" if total is not None else str(done)
        self.bar.update(self.task, completed=done, total=total, description="pairs", count=count)

    def then(self, show: Callable[[MatrixRun], None]) -> Callable[[MatrixRun], None]:
        def stop_and_show(run: MatrixRun) -> None:
            self.bar.stop()
            show(run)

        return stop_and_show


@contextmanager
def _pairs_progress() -> Iterator[_PairsBar]:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[count]}"),
        TimeElapsedColumn(),
        disable=not sys.stderr.isatty(),
    ) as bar:
        yield _PairsBar(bar)
