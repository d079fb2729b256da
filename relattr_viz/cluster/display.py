"""What the cluster commands show while they run and print when they end: the per-session table
and bar of ``convert-many``, the pairs bar and the method table of ``localize-many``."""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import typer

from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.cluster.matrix import MatrixRun
    from relattr_viz.cluster.runner import ManyResult, SessionProgress

__all__ = ["ManyDisplay", "pairs_progress", "print_many", "print_matrix"]


class ManyDisplay:
    """One overall bar (frames seen in all sessions) and one line of counts per session; on a
    terminal that is not interactive, one line per session as it ends."""

    def __init__(self) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.live = self.console.is_terminal
        self._printed: set[str] = set()
        self._display: Any = None
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> ManyDisplay:
        if self.live:
            from rich.live import Live
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()
            )
            self._task = self._bar.add_task("frames", total=None)
            self._display = Live(self._bar, console=self.console, refresh_per_second=4)
            self._display.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._display is not None:
            self._display.__exit__(None, None, None)

    def __call__(self, rows: Sequence[SessionProgress]) -> None:
        if not self.live:
            for r in rows:
                if r.status in ("converted", "skipped", "failed") and r.name not in self._printed:
                    self._printed.add(r.name)
                    typer.echo(_row_line(r), err=True)
            return
        from rich.console import Group
        from rich.table import Table

        seen = sum(r.seen for r in rows)
        totals = [r.total for r in rows]
        total = sum(t for t in totals if t is not None) if all(t is not None for t in totals) else None
        states = [r.status for r in rows]
        desc = ", ".join(
            f"{states.count(s)} {s}" for s in ("running", "converted", "skipped", "failed") if s in states
        )
        self._bar.update(
            self._task, completed=seen, total=total, description=f"frames ({desc or 'starting'})"
        )
        table = Table(box=None, pad_edge=False)
        for col in ("session", "state", "seen", "described", "written", "skipped", "unreadable", ""):
            table.add_column(
                col, justify="left" if col in ("session", "state", "") else "right", no_wrap=True
            )
        for r in rows:
            seen_text = f"{r.seen}/{r.total}" if r.total is not None else str(r.seen)
            table.add_row(
                r.name,
                r.status,
                seen_text,
                str(r.described),
                str(r.written) if r.status == "converted" else "",
                str(r.skipped) if r.status == "converted" else "",
                str(r.unreadable) if r.status == "converted" else "",
                (r.error or "")[:100],
            )
        self._display.update(Group(self._bar, table))


def _row_line(r: SessionProgress) -> str:
    if r.status == "failed":
        return f"{r.name}: FAILED: {r.error}"
    if r.status == "skipped":
        return f"{r.name}: skipped (output exists and verifies)"
    return f"{r.name}: {r.written} frames written, {r.skipped} skipped, {r.unreadable} unreadable"


def print_many(result: ManyResult) -> None:
    for o in result.outcomes:
        name = o.job.name
        if o.status == "failed":
            typer.echo(f"{name}: FAILED: {o.error}")
        elif o.status == "skipped":
            typer.echo(f"{name}: skipped, {o.reason} ({o.job.out})")
        elif o.summary is not None:
            s = o.summary
            skipped = ", ".join(f"{reason}: {n}" for reason, n in sorted(s.skipped.items()))
            typer.echo(
                f"{name}: wrote {s.output}: {s.frames_written} of {s.frames_seen} frames in {s.seconds:.1f} s"
                + (f" (skipped, {skipped})" if skipped else "")
            )
    states = [o.status for o in result.outcomes]
    typer.echo(
        f"{states.count('converted')} converted, {states.count('skipped')} skipped, "
        f"{states.count('failed')} failed in {result.seconds:.1f} s on the {result.cluster.describe()}"
        + (f"; {result.describers}" if result.describers else "")
    )


def print_matrix(run: MatrixRun) -> None:
    """The method table of the pairs that ran (if any), then each failed pair with its error."""
    names = [s.session for s in run.sessions]
    n_ok = len(run.cells) - len(run.failed)
    if n_ok:
        _print_methods(run, n_ok)
    for c in run.failed:
        typer.echo(f"{names[c.database]} -> {names[c.queries]}: FAILED: {c.error}")


def _print_methods(run: MatrixRun, n_ok: int) -> None:
    """The table of each method's mAP over the pairs that ran."""
    from rich.console import Console
    from rich.table import Table

    from relattr_viz.cluster.matrix_view import method_trends

    table = Table(
        title=(
            f"{n_ok} of {len(run.cells)} pairs of {len(run.sessions)} sessions: {run.config.trials} trials, "
            f"{run.config.classes} classes, N = {run.config.prototypes}, seed {run.config.seed}"
        )
    )
    for col in ("method", "mean mAP", "min", "max", "chance", "per 100 days"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    for t in method_trends(run):
        slope = "" if t.slope_per_100_days is None else f"{t.slope_per_100_days:+.3f}"
        table.add_row(t.method, f"{t.mean:.3f}", f"{t.low:.3f}", f"{t.high:.3f}", f"{t.chance:.3f}", slope)
    Console().print(table)


@contextmanager
def pairs_progress() -> Iterator[Progress]:
    """A bar of the pairs done (shown on a terminal only), and the callback that moves it."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as Bar

    with Bar(
        TextColumn("pairs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not sys.stderr.isatty(),
    ) as bar:
        task = bar.add_task("pairs", total=None)

        def update(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total)

        yield update
