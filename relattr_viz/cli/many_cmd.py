"""The ``convert-many`` and ``localize-many`` commands (registered on the CLI by :func:`register`).

Like the rest of the CLI they parse, call one stage (:func:`~relattr_viz.cluster.runner.convert_many`,
:func:`~relattr_viz.cluster.matrix.localize_many`), and report. Ray is imported only when one of
them runs. Exit status: 0 when everything succeeded, 1 when the run finished but some sessions or
pairs failed (each is listed with its error), 2 for an error that stopped the run, 130 on Ctrl-C.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from relattr_viz.errors import RelattrError

if TYPE_CHECKING:
    from relattr_viz.cluster.matrix import MatrixRun
    from relattr_viz.cluster.runner import ManyResult, SessionProgress

__all__ = ["register"]

EXIT_FAILED = 1
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130

RayAddress = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        envvar="RAY_ADDRESS",
        help="Join the Ray cluster at this address (default: start a local Ray instance on all cores).",
    ),
]
NumCpus = Annotated[int | None, typer.Option(help="CPUs of the local Ray instance (default: all cores).")]


@contextmanager
def _reported() -> Iterator[None]:
    """Package errors and Ctrl-C as one line and an exit code."""
    try:
        yield
    except RelattrError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_ERROR) from None
    except KeyboardInterrupt:
        typer.echo("error: interrupted; finished sessions are kept, a rerun resumes", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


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


def _print_many(result: ManyResult) -> None:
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


def convert_many_command(
    roots: Annotated[
        list[Path],
        typer.Argument(help="An NCLT dataset root (with --session or --all), or VPR image folders."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the MCAPs (<session>.mcap).")],
    session: Annotated[
        list[str] | None, typer.Option("--session", "-s", help="An NCLT session date (repeatable).")
    ] = None,
    all_sessions: Annotated[
        bool, typer.Option("--all", help="Every NCLT session with images under the root.")
    ] = False,
    fmt: Annotated[str, typer.Option("--format", help="auto (from the folder), nclt or vpr.")] = "auto",
    camera: Annotated[int, typer.Option(help="Ladybug3 camera 0..5; Cam5 faces forward.")] = 5,
    scale: Annotated[
        float | None, typer.Option(help="Resize factor of the upright frame (default: NCLT 0.5, VPR 1).")
    ] = None,
    gray: Annotated[bool, typer.Option("--gray", help="Keep grayscale frames.")] = False,
    jpeg_quality: Annotated[int, typer.Option(help="JPEG quality 1..100.")] = 90,
    undistort: Annotated[Path | None, typer.Option(help="NCLT U2D map to undistort with.")] = None,
    min_distance: Annotated[
        float, typer.Option(help="Keep a frame only after moving this many metres (0: off).")
    ] = 0.0,
    every: Annotated[int, typer.Option(help="Keep every k-th frame.")] = 1,
    max_gap: Annotated[
        float, typer.Option(help="Longest ground-truth gap (s) to interpolate a pose across.")
    ] = 1.0,
    grid_cells: Annotated[str | None, typer.Option(help="Place-class grid COLSxROWS.")] = None,
    grid_bounds: Annotated[str | None, typer.Option(help="Grid bounds E0,E1,N0,N1 in local metres.")] = None,
    grid_cell_size: Annotated[
        float | None, typer.Option(help="Square grid cells of this many metres.")
    ] = None,
    grid_from: Annotated[
        Path | None, typer.Option(help="Share the grid and local frame of this converted session.")
    ] = None,
    workers: Annotated[int, typer.Option(help="Decoding processes per session task.")] = 1,
    model: Annotated[
        Path | None, typer.Option(help="Attribute model file (default: shipped); on every node.")
    ] = None,
    descriptors: Annotated[
        bool, typer.Option("--descriptors/--no-descriptors", help="Write the descriptor channel.")
    ] = True,
    force: Annotated[
        bool, typer.Option("--force", help="Convert again and replace outputs that exist.")
    ] = False,
    ray_address: RayAddress = None,
    num_cpus: NumCpus = None,
    describers: Annotated[
        int | None,
        typer.Option(help="Describer actors (default: one per GPU, or one per node without GPUs)."),
    ] = None,
    describer_threads: Annotated[
        int | None,
        typer.Option(
            help="Torch threads of a CPU describer (default: torch's own choice, as in convert; "
            "another value gives slightly different floats)."
        ),
    ] = None,
    session_cpus: Annotated[float, typer.Option(help="Logical CPUs a session task reserves.")] = 1.0,
    max_retries: Annotated[int, typer.Option(help="Reruns of a session whose worker process died.")] = 3,
) -> None:
    """Convert many sessions at once on Ray: one task per session, the model in a pool of actors.

    Each MCAP is the file `convert` writes with the same options (byte for byte, with the same
    SOURCE_DATE_EPOCH). A failed session does not stop the others; a rerun skips the sessions whose
    output exists and verifies.
    """
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.runner import EngineOptions, convert_many, plan_jobs
    from relattr_viz.convert import ConvertOptions
    from relattr_viz.grid import GridSpec

    with _reported():
        jobs = plan_jobs(roots, session or [], all_sessions, out, fmt)
        grid = None
        if grid_cells is not None or grid_bounds is not None or grid_cell_size is not None:
            grid = GridSpec.parse(grid_cells, grid_bounds, grid_cell_size)
        options = ConvertOptions(
            camera=camera,
            scale=scale,
            grayscale=gray,
            jpeg_quality=jpeg_quality,
            undistort_map=undistort,
            min_distance=min_distance,
            every=every,
            max_gap_s=max_gap,
            grid=grid,
            grid_from=grid_from,
            workers=workers,
        )
        options.validate()
        engine = EngineOptions(
            describers=describers,
            describer_threads=describer_threads,
            session_cpus=session_cpus,
            max_retries=max_retries,
        )
        engine.validate()
        typer.echo(f"{len(jobs)} session(s) to {out}", err=True)
        with ray_cluster(ray_address, num_cpus=num_cpus) as cluster, _ManyDisplay() as display:
            result = convert_many(
                jobs,
                cluster,
                options,
                descriptors=descriptors,
                model=model,
                force=force,
                engine=engine,
                progress=display,
            )
    _print_many(result)
    if result.failed:
        raise typer.Exit(EXIT_FAILED)


# -- localize-many --------------------------------------------------------------------------------


def _print_matrix(run: MatrixRun) -> None:
    from rich.console import Console
    from rich.table import Table

    from relattr_viz.cluster.matrix_view import method_trends

    n_ok = len(run.cells) - len(run.failed)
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
    names = [s.session for s in run.sessions]
    for c in run.failed:
        typer.echo(f"{names[c.database]} -> {names[c.queries]}: FAILED: {c.error}")


def localize_many_command(
    inputs: Annotated[list[Path], typer.Argument(help="Converted sessions: MCAP files, or folders of them.")],
    results: Annotated[
        Path, typer.Option("--results", help="The matrix JSON to write (one pair: localize's JSON).")
    ],
    pair: Annotated[
        list[str] | None,
        typer.Option("--pair", help="DATABASE:QUERIES, by session name or file (repeatable; default: all)."),
    ] = None,
    trials: Annotated[int, typer.Option(help="Trials of sampled place classes.")] = 100,
    classes: Annotated[int, typer.Option(help="Place classes sampled per trial.")] = 8,
    prototypes: Annotated[int, typer.Option(help="Prototype images N per trial.")] = 8,
    seed: Annotated[int, typer.Option(help="Seed of every random choice (as in localize).")] = 0,
    methods: Annotated[str, typer.Option(help="Comma-separated methods (default: all).")] = "",
    model: Annotated[
        Path | None, typer.Option(help="Attribute model that made the descriptors (default: shipped).")
    ] = None,
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Write a Rerun recording of the matrix here (.rrd).")
    ] = None,
    ray_address: RayAddress = None,
    num_cpus: NumCpus = None,
    max_retries: Annotated[int, typer.Option(help="Reruns of a pair whose worker process died.")] = 3,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
) -> None:
    """Localize every ordered pair (database session, query session) on Ray, into one matrix.

    Each cell is what `localize DB QUERIES` gives with the same options and seed. The JSON holds,
    per method, mAP ± std and chance for every pair with the time gap between its sessions.
    """
    from relattr_viz.atomic import check_output_path
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.matrix import (
        collect_mcaps,
        localize_many,
        read_entries,
        resolve_pairs,
        write_matrix,
    )
    from relattr_viz.errors import ConfigError, OutputError
    from relattr_viz.protocol import ALL_METHODS, ProtocolConfig

    with _reported():
        chosen = tuple(m.strip() for m in methods.split(",") if m.strip()) or ALL_METHODS
        config = ProtocolConfig(
            trials=trials, classes=classes, prototypes=prototypes, seed=seed, methods=chosen
        )
        if max_retries < 0:
            raise ConfigError(f"--max-retries must be >= 0, got {max_retries}")
        check_output_path(results, force=force)
        if rrd is not None:
            check_output_path(rrd, force=force)
            if rrd.suffix != ".rrd":
                raise OutputError("a Rerun recording must end in .rrd", rrd)
        entries = read_entries(collect_mcaps(inputs))
        pairs = resolve_pairs(entries, pair or [])
        with ray_cluster(ray_address, num_cpus=num_cpus), _pairs_progress() as progress:
            run = localize_many(
                entries, pairs, config, model=model, progress=progress, max_retries=max_retries
            )
        if len(run.cells) - len(run.failed):
            _print_matrix(run)
        else:
            for c in run.failed:
                typer.echo(
                    f"{entries[c.database].session} -> {entries[c.queries].session}: FAILED: {c.error}"
                )
        write_matrix(run, results, force=force)
        typer.echo(f"wrote {results}")
        if rrd is not None:
            from relattr_viz.cluster.matrix_view import record_matrix

            written = record_matrix(run, rrd, force=force)
            typer.echo(f"wrote {written} (open it with: rerun {written})")
    if run.failed:
        raise typer.Exit(EXIT_FAILED)


@contextmanager
def _pairs_progress() -> Iterator[Any]:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("pairs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not sys.stderr.isatty(),
    ) as bar:
        task = bar.add_task("pairs", total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def register(app: typer.Typer) -> None:
    """Add ``convert-many`` and ``localize-many`` to the ``relattr-viz`` command line."""
    app.command("convert-many")(convert_many_command)
    app.command("localize-many")(localize_many_command)
