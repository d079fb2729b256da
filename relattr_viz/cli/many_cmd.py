"""``relattr-viz convert-many``: many sessions at once on Ray.

Like the rest of the CLI it parses, calls one stage (:func:`~relattr_viz.cluster.runner.convert_many`)
and reports. Ray is imported only when it runs. Exit status: 0 when everything succeeded, 1 when
the run finished but some sessions failed (each is listed with its error), 2 for an error that
stopped the run, 130 on Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from relattr_viz.cli.app import app
from relattr_viz.cli.convert_cmd import PROFILE_HELP
from relattr_viz.cli.defaults import default
from relattr_viz.cli.report import EXIT_FAILED, reported, say
from relattr_viz.cluster.engine import DEFAULT_CONNECT_TIMEOUT_S, RayOptions
from relattr_viz.cluster.runner import EngineOptions  # no Ray: it is imported when a command runs
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import shown
from relattr_viz.stages.convert import GridOptions
from relattr_viz.stages.convert_many import ConvertManyRequest

if TYPE_CHECKING:
    from relattr_viz.cluster.runner import ManyResult
    from relattr_viz.progress import SessionProgress

__all__ = ["NumCpus", "RayAddress", "RayTimeout", "convert_many_command", "many_reported"]

RayAddress = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        envvar="RAY_ADDRESS",
        help="Join the Ray cluster at this address (default: start a local Ray instance on all cores).",
    ),
]
NumCpus = Annotated[int | None, typer.Option(help="CPUs of the local Ray instance (default: all cores).")]
RayTimeout = Annotated[
    float,
    typer.Option(
        "--ray-timeout",
        help="Seconds to wait for --ray-address to answer before giving up.",
    ),
]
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
    for o in result.outcomes:
        name = o.job.name
        if o.status == "failed":
            say(f"{name}: FAILED: {o.error}")
        elif o.status == "skipped":
            say(f"{name}: skipped, {o.reason} ({o.job.out})")
        elif o.summary is not None:
            s = o.summary
            skipped = ", ".join(f"{reason}: {n}" for reason, n in sorted(s.skipped.items()))
            say(
                f"{name}: wrote {s.output}: {s.frames_written} of {s.frames_seen} frames in {s.seconds:.1f} s"
                + (f" (skipped, {skipped})" if skipped else "")
            )
    states = [o.status for o in result.outcomes]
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


def convert_many_command(
    roots: Annotated[
        list[Path],
        typer.Argument(
            help="An NCLT dataset root (with --session or --all), or VPR image folders or dataset "
            "roots (a queries folder shares the grid of its database in the run)."
        ),
    ],
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="Folder for the MCAPs (<session>.mcap; profile ros2: <session>/)."),
    ],
    session: Annotated[
        list[str] | None, typer.Option("--session", "-s", help="An NCLT session date (repeatable).")
    ] = None,
    all_sessions: Annotated[
        bool, typer.Option("--all", help="Every NCLT session with images under the root.")
    ] = False,
    fmt: Annotated[str, typer.Option("--format", help="auto (from the folder), nclt or vpr.")] = default(
        ConvertManyRequest, "fmt"
    ),
    camera: Annotated[int, typer.Option(help="Ladybug3 camera 0..5; Cam5 faces forward.")] = default(
        ConvertOptions, "camera"
    ),
    scale: Annotated[
        float | None, typer.Option(help="Resize factor of the upright frame (default: NCLT 0.5, VPR 1).")
    ] = default(ConvertOptions, "scale"),
    gray: Annotated[bool, typer.Option("--gray", help="Keep grayscale frames.")] = default(
        ConvertOptions, "grayscale"
    ),
    jpeg_quality: Annotated[int, typer.Option(help="JPEG quality 1..100.")] = default(
        ConvertOptions, "jpeg_quality"
    ),
    undistort: Annotated[Path | None, typer.Option(help="NCLT U2D map to undistort with.")] = default(
        ConvertOptions, "undistort_map"
    ),
    min_distance: Annotated[
        float, typer.Option(help="Keep a frame only after moving this many metres (0: off).")
    ] = default(ConvertOptions, "min_distance"),
    every: Annotated[int, typer.Option(help="Keep every k-th frame.")] = default(ConvertOptions, "every"),
    max_gap: Annotated[
        float, typer.Option(help="Longest ground-truth gap (s) to interpolate a pose across.")
    ] = default(ConvertOptions, "max_gap_s"),
    grid_cells: Annotated[str | None, typer.Option(help="Place-class grid COLSxROWS.")] = default(
        GridOptions, "cells"
    ),
    grid_bounds: Annotated[str | None, typer.Option(help="Grid bounds E0,E1,N0,N1 in local metres.")] = (
        default(GridOptions, "bounds")
    ),
    grid_cell_size: Annotated[
        float | None, typer.Option(help="Square grid cells of this many metres.")
    ] = default(GridOptions, "cell_size"),
    grid_from: Annotated[
        Path | None, typer.Option(help="Share the grid and local frame of this converted session.")
    ] = default(ConvertOptions, "grid_from"),
    profile: Annotated[str, typer.Option(help=PROFILE_HELP)] = default(ConvertOptions, "profile"),
    workers: Annotated[int, typer.Option(help="Decoding processes per session task.")] = default(
        ConvertManyRequest, "options"
    ).workers,
    model: Annotated[
        Path | None, typer.Option(help="Attribute model file (default: shipped); on every node.")
    ] = None,
    descriptors: Annotated[
        bool, typer.Option("--descriptors/--no-descriptors", help="Write the descriptor channel.")
    ] = default(ConvertManyRequest, "descriptors"),
    force: Annotated[
        bool, typer.Option("--force", help="Convert again and replace outputs that exist.")
    ] = False,
    ray_address: RayAddress = None,
    ray_timeout: RayTimeout = DEFAULT_CONNECT_TIMEOUT_S,
    num_cpus: NumCpus = None,
    describers: Annotated[
        int | None,
        typer.Option(help="Describer actors (default: one per GPU, or one per node without GPUs)."),
    ] = default(EngineOptions, "describers"),
    describer_threads: Annotated[
        int | None,
        typer.Option(
            help="Torch threads of a CPU describer (default: torch's own choice, as in convert; "
            "another value gives slightly different floats)."
        ),
    ] = None,
    session_cpus: Annotated[float, typer.Option(help="Logical CPUs a session task reserves.")] = default(
        EngineOptions, "session_cpus"
    ),
    max_retries: Annotated[
        int, typer.Option(help="Reruns of a session whose worker process died.")
    ] = default(EngineOptions, "max_retries"),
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
        all_sessions=all_sessions,
        fmt=fmt,
        options=ConvertOptions(
            camera=camera,
            scale=scale,
            grayscale=gray,
            jpeg_quality=jpeg_quality,
            undistort_map=undistort,
            min_distance=min_distance,
            every=every,
            max_gap_s=max_gap,
            grid_from=grid_from,
            workers=workers,
            profile=profile,
        ),
        grid=GridOptions(grid_cells, grid_bounds, grid_cell_size),
        engine=EngineOptions(
            describers=describers,
            describer_threads=describer_threads,
            session_cpus=session_cpus,
            max_retries=max_retries,
        ),
        model=model,
        descriptors=descriptors,
        force=force,
    )

    def planned(jobs: Sequence[object]) -> None:
        say(f"{len(jobs)} session(s) to {out}", err=True)

    with many_reported(), _ManyDisplay() as display:
        result = run_convert_many(
            request, RayOptions(ray_address, num_cpus, ray_timeout), display, on_plan=planned
        )
    _print_many(result)
    if result.failed:
        raise typer.Exit(EXIT_FAILED)


app.command("convert-many")(convert_many_command)
