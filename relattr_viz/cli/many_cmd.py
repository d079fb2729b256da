"""``relattr-viz convert-many``: many sessions at once on Ray.

Like the rest of the CLI it parses, calls one stage
(:func:`~relattr_viz.stages.convert_many.run_convert_many`) and reports. Ray is imported only
when it runs. Exit status: 0 when everything succeeded, 1 when the run finished but some sessions
failed (each is listed with its error), 2 for an error that stopped the run, 130 on Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli.app import command
from relattr_viz.cli.defaults import default
from relattr_viz.cli.report import EXIT_FAILED, reported, say
from relattr_viz.errors import shown
from relattr_viz.stages.convert_many import ConvertManyRequest

if TYPE_CHECKING:
    from relattr_viz.cluster.runner import ManyResult
    from relattr_viz.progress import SessionProgress

__all__ = ["convert_many", "many_reported"]

#: what an interrupted many-session run keeps
_KEPT = "finished sessions are kept, a rerun resumes"


def many_reported() -> Any:
    """Package errors, Ctrl-C, SIGTERM and SIGHUP as one line and an exit code."""
    return reported(interrupted=_KEPT)


# -- convert-many ---------------------------------------------------------------------------------


class _ManyDisplay:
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

    def __enter__(self) -> _ManyDisplay:
        return self

    def _start(self) -> None:
        """The live display, from the first update on (after the lines printed before the run)."""
        if self.live and self._display is None:
            from rich.live import Live
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()
            )
            self._task = self._bar.add_task("frames", total=None)
            # transient: the closing report lists every session once (a failure with its error)
            self._display = Live(self._bar, console=self.console, refresh_per_second=4, transient=True)
            self._display.__enter__()

    def __exit__(self, *exc: object) -> None:
        if self._display is not None:
            self._display.__exit__(None, None, None)

    def __call__(self, rows: Sequence[SessionProgress]) -> None:
        if not self.live:
            for r in rows:
                # a failure is listed once, with its error, by the closing report
                if r.status in ("converted", "skipped") and r.name not in self._printed:
                    self._printed.add(r.name)
                    say(_row_line(r), err=True)
            return
        from rich.console import Group
        from rich.table import Table

        self._start()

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
                shown(r.name),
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


def _print_many(result: ManyResult) -> None:
    for one in result.outcomes:
        name = one.job.name
        if one.status == "failed":
            say(f"{name}: FAILED: {one.error}")
        elif one.status == "skipped":
            say(f"{name}: skipped, {one.reason} ({one.job.out})")
        elif one.summary is not None:
            s = one.summary
            skipped = ", ".join(f"{reason}: {n}" for reason, n in sorted(s.skipped.items()))
            say(
                f"{name}: wrote {s.output}: {s.frames_written} of {s.frames_seen} frames in {s.seconds:.1f} s"
                + (f" (skipped, {skipped})" if skipped else "")
            )
    states = [one.status for one in result.outcomes]
    say(
        f"{states.count('converted')} converted, {states.count('skipped')} skipped, "
        f"{states.count('failed')} failed in {result.seconds:.1f} s "
        + (
            f"on the {result.cluster.describe()}"
            if result.cluster is not None
            else "(checked, Ray not started)"
        )
        + (f"; {result.describers}" if result.describers else "")
    )


Roots = Annotated[
    list[Path],
    typer.Argument(
        help="An NCLT dataset root (with --session or --all), or VPR image folders or dataset "
        "roots (a queries folder shares the grid of its database in the run)."
    ),
]
Out = Annotated[
    Path, typer.Option("--out", "-o", help="Folder for the MCAPs (<session>.mcap; profile ros2: <session>/).")
]
AllSessions = Annotated[bool, typer.Option("--all", help="Every NCLT session with images under the root.")]
_REQUEST_WORKERS = default(ConvertManyRequest, "options").workers


@command("convert-many")
def convert_many(
    roots: Roots,
    out: Out,
    session: o.Sessions = None,
    all_: AllSessions = False,
    format_: o.SourceFormat = o.format_default,
    frames: o.FrameFlags = o.FrameFlags(),
    grid: o.GridFlags = o.GridFlags(),
    profile: o.Profile = o.profile_default,
    workers: o.TaskWorkers = _REQUEST_WORKERS,
    descriptor: o.DescriptorFlags = o.DescriptorFlags(),
    force: o.Reconvert = False,
    ray: o.RayFlags = o.RayFlags(),
    engine: o.EngineFlags = o.EngineFlags(),
) -> None:
    """Convert many sessions at once on Ray: one task per session, the model in a pool of actors.

    Each MCAP is the file `convert` writes with the same options (byte for byte, with the same
    SOURCE_DATE_EPOCH). A failed session does not stop the others; a rerun skips the sessions whose
    output exists and verifies.
    """
    from relattr_viz.stages.convert_many import run_convert_many

    request = ConvertManyRequest(
        roots,
        out,
        sessions=session or (),
        all_sessions=all_,
        fmt=format_,
        options=o.convert_options(frames, grid, profile, workers),
        grid=grid.spec(),
        engine=engine.options(),
        model=descriptor.model,
        descriptors=descriptor.descriptors,
        force=force,
    )

    def planned(jobs: Sequence[object]) -> None:
        say(f"{len(jobs)} session(s) to {out}", err=True)

    with many_reported(), _ManyDisplay() as display:
        result = run_convert_many(request, ray.options(), display, on_plan=planned)
    _print_many(result)
    if result.failed:
        raise typer.Exit(EXIT_FAILED)
