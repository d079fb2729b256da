"""The ``relattr-viz`` command line: parse, call one stage, report.

Each command calls one stage function and turns the package's own errors into a one-line message
on stderr and a non-zero exit code. Heavy imports happen inside the commands so ``--help`` is fast.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from relattr_viz.errors import RelattrError

if TYPE_CHECKING:
    from relattr_viz.localize import LocalizeRun
    from relattr_viz.protocol import ProtocolConfig

app = typer.Typer(
    name="relattr-viz",
    help="NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version and exit.")] = False,
) -> None:
    """NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings."""
    if version:
        from relattr_viz import __version__

        typer.echo(f"relattr-viz {__version__}")
        raise typer.Exit(0)


def _err(message: str) -> None:
    typer.echo(f"error: {message}", err=True)


@contextmanager
def _reported(out: Path | None = None) -> Iterator[None]:
    """Turn package errors and Ctrl-C into one line and an exit code."""
    try:
        yield
    except RelattrError as exc:
        _err(str(exc))
        raise typer.Exit(EXIT_ERROR) from None
    except KeyboardInterrupt:
        where = f"; nothing was written at {out}" if out is not None else ""
        _err(f"interrupted{where}")
        raise typer.Exit(EXIT_INTERRUPTED) from None


@contextmanager
def _progress(description: str) -> Iterator[Callable[[int, int | None], None]]:
    """A single progress bar (``progress(done, total)``)."""
    with _staged_progress() as staged:
        yield lambda done, total: staged(description, done, total)


@app.command()
def convert(
    root: Annotated[
        Path | None,
        typer.Argument(
            help="NCLT dataset root (holding images/ and ground_truth/), or a VPR image folder "
            "(<dataset>/images/test/database, images named @UTM_east@UTM_north@...@.jpg)."
        ),
    ] = None,
    session: Annotated[
        str,
        typer.Option(
            "--session",
            "-s",
            help="NCLT: the session date, e.g. 2012-08-04. VPR: a name (default: from the path).",
        ),
    ] = "",
    fmt: Annotated[str, typer.Option("--format", help="auto (from the folder), nclt or vpr.")] = "auto",
    out: Annotated[Path, typer.Option("--out", "-o", help="Output MCAP file.")] = Path("session.mcap"),
    images: Annotated[
        Path | None, typer.Option(help="Unpacked images folder (…/<date>/lb3), instead of ROOT.")
    ] = None,
    tarball: Annotated[
        Path | None, typer.Option(help="The session's <date>_lb3.tar.gz, read as a stream.")
    ] = None,
    groundtruth: Annotated[Path | None, typer.Option(help="groundtruth_<date>.csv, instead of ROOT.")] = None,
    camera: Annotated[int, typer.Option(help="Ladybug3 camera 0..5; Cam5 faces forward.")] = 5,
    scale: Annotated[
        float | None, typer.Option(help="Resize factor of the upright frame (default: NCLT 0.5, VPR 1).")
    ] = None,
    gray: Annotated[bool, typer.Option("--gray", help="Keep grayscale frames.")] = False,
    jpeg_quality: Annotated[int, typer.Option(help="JPEG quality 1..100.")] = 90,
    undistort: Annotated[
        Path | None, typer.Option(help="NCLT U2D map (U2D_Cam<k>_1616X1232.txt) to undistort with.")
    ] = None,
    min_distance: Annotated[
        float, typer.Option(help="Keep a frame only after moving this many metres (0: off).")
    ] = 0.0,
    every: Annotated[int, typer.Option(help="Keep every k-th frame.")] = 1,
    max_gap: Annotated[
        float, typer.Option(help="Longest ground-truth gap (s) to interpolate a pose across.")
    ] = 1.0,
    grid_cells: Annotated[
        str | None, typer.Option(help="Place-class grid COLSxROWS (default 10x10).")
    ] = None,
    grid_bounds: Annotated[
        str | None,
        typer.Option(
            help="Grid bounds E0,E1,N0,N1 in local metres (default: NCLT the paper's workspace, "
            "VPR the folder's extent)."
        ),
    ] = None,
    grid_cell_size: Annotated[
        float | None, typer.Option(help="Square grid cells of this many metres, instead of --grid-cells.")
    ] = None,
    grid_from: Annotated[
        Path | None,
        typer.Option(help="Share the grid and local frame of this converted session (the database's MCAP)."),
    ] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes (default: all cores).")] = None,
    model: Annotated[
        Path | None, typer.Option(help="Attribute model file for the descriptor channel (default: shipped).")
    ] = None,
    descriptors: Annotated[
        bool, typer.Option("--descriptors/--no-descriptors", help="Write the descriptor channel.")
    ] = True,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output.")] = False,
) -> None:
    """Convert one session (NCLT, or a VPR image folder) into one MCAP file (images, poses, place
    classes, descriptors)."""
    from relattr_viz.convert import ConvertOptions, convert_session
    from relattr_viz.grid import GridSpec
    from relattr_viz.source import open_source

    with _reported(out):
        source = open_source(
            root, fmt, session=session, images=images, tarball=tarball, groundtruth=groundtruth
        )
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
        options.validate()  # before loading the model
        describer = None
        if descriptors:
            from relattr_viz.convert import load_describer

            describer = load_describer(model)
        with _progress(f"convert {source.session}") as progress:
            summary = convert_session(source, out, options, model=describer, force=force, progress=progress)
    typer.echo(f"wrote {summary.output}: {summary.frames_written} frames in {summary.seconds:.1f} s")
    typer.echo(f"  {'camera frames' if summary.groundtruth_rows else 'images'} seen: {summary.frames_seen}")
    for reason, n in sorted(summary.skipped.items()):
        typer.echo(f"  skipped, {reason}: {n}")
    if summary.outside_grid:
        typer.echo(f"  written without a place class (outside the grid): {summary.outside_grid}")
    for what, n in summary.groundtruth_fixes.items():
        if n:
            typer.echo(f"  ground truth, {what}: {n}")
    for example in summary.unreadable_examples:
        typer.echo(f"  unreadable: {example}")
    for note in summary.notes:
        typer.echo(f"  {note}")


@app.command("train-attributes")
def train_attributes(
    osr: Annotated[
        Path, typer.Option("--osr", help="OSR images: per-category folders or coast_*.jpg names.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model file to write (.safetensors).")],
    features: Annotated[
        str, typer.Option(help="Feature extractor: efficientnet-lite0-layout, efficientnet-lite0 or gist.")
    ] = ("efficientnet-lite0-layout"),
    ranker: Annotated[str, typer.Option(help="Ranker kind: linear, context, or both.")] = "both",
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 0,
    train_per_category: Annotated[int, typer.Option(help="Training images per OSR category.")] = 100,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing model file.")] = False,
) -> None:
    """Train relative-attribute rankers on OSR; writes the model and its model card (JSON)."""
    from relattr_viz.attributes.train import train_attributes as train

    with _reported(out), _progress("train") as progress:
        path = train(
            osr,
            features,
            ranker,
            out,
            seed=seed,
            train_per_category=train_per_category,
            progress=lambda _stage, done, total: progress(done, total),
            force=force,
        )
    card = path.with_suffix(".card.json")
    typer.echo(f"wrote {path}" + (f" and {card}" if card.exists() else ""))
    if card.exists():
        import json

        data = json.loads(card.read_text())
        for kind, acc in _accuracies(data).items():
            typer.echo(f"  held-out mean pairwise accuracy, {kind}: {acc:.4f}")


def _accuracies(card: dict[str, Any]) -> dict[str, float]:
    """Held-out mean pairwise accuracy of each ranker in a model card."""
    out: dict[str, float] = {}
    for kind, entry in dict(card.get("accuracy", {})).items():
        if isinstance(entry, dict) and isinstance(entry.get("mean_accuracy"), float):
            out[kind] = float(entry["mean_accuracy"])
    return out


@app.command()
def localize(
    database: Annotated[Path, typer.Argument(help="MCAP of the database session (from convert).")],
    queries: Annotated[Path, typer.Argument(help="MCAP of the query session (from convert).")],
    trials: Annotated[int, typer.Option(help="Trials of sampled place classes.")] = 100,
    classes: Annotated[int, typer.Option(help="Place classes sampled per trial.")] = 8,
    prototypes: Annotated[int, typer.Option(help="Prototype images N per trial.")] = 8,
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 0,
    methods: Annotated[
        str, typer.Option(help="Comma-separated methods (default: all); see the README.")
    ] = "",
    results: Annotated[
        Path | None, typer.Option("--results", help="Write the machine-readable results (JSON) here.")
    ] = None,
    model: Annotated[
        Path | None, typer.Option(help="Attribute model that made the descriptors (default: shipped).")
    ] = None,
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Write a Rerun recording of one trial here (.rrd).")
    ] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Stream the recording to a new viewer.")] = False,
    connect: Annotated[
        str | None, typer.Option(help="Stream the recording to a running viewer at this URL.")
    ] = None,
    show_trial: Annotated[int, typer.Option(help="Trial shown in the recording.")] = 0,
    show_method: Annotated[str, typer.Option(help="Method shown in the recording.")] = "rrs",
    top_k: Annotated[int, typer.Option(help="Matches shown per query in the recording.")] = 5,
    workers: Annotated[
        int | None, typer.Option(help="Threads that score the trials (default: all cores).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
) -> None:
    """Place recognition between two converted sessions with the paper's protocol."""
    from relattr_viz.localize import localize as run_localize
    from relattr_viz.localize import write_results
    from relattr_viz.protocol import ALL_METHODS, ProtocolConfig

    with _reported(results):
        chosen = tuple(m.strip() for m in methods.split(",") if m.strip()) or ALL_METHODS
        config = ProtocolConfig(
            trials=trials, classes=classes, prototypes=prototypes, seed=seed, methods=chosen, top_k=top_k
        )
        if results is not None:
            from relattr_viz.atomic import check_output_path

            check_output_path(results, force=force)
        visual = _prepare_recording(rrd, spawn, connect, show_trial, show_method, config, force)
        with _progress("localize") as progress:
            run = run_localize(database, queries, config, model=model, progress=progress, workers=workers)
        _print_table(run)
        if results is not None:
            write_results(run, results, force=force)
            typer.echo(f"wrote {results}")
        if visual is not None:
            written = visual(run)
            if written is not None:
                typer.echo(f"wrote {written} (open it with: rerun {written})")


def _prepare_recording(
    rrd: Path | None,
    spawn: bool,
    connect: str | None,
    trial: int,
    method: str,
    config: ProtocolConfig,
    force: bool,
) -> Callable[[LocalizeRun], Path | None] | None:
    """Check the recording options before any work; return the function that records later."""
    if rrd is None and not spawn and connect is None:
        return None
    from relattr_viz.record import record_run
    from relattr_viz.visualize import check_request

    check_request(rrd, trial=trial, method=method, config=config, spawn=spawn, connect=connect, force=force)

    def record(run: LocalizeRun) -> Path | None:
        return record_run(run, rrd, trial=trial, method=method, spawn=spawn, connect=connect, force=force)

    return record


def _print_table(run: LocalizeRun) -> None:
    from rich.console import Console
    from rich.table import Table

    res = run.results
    cfg = res.config
    table = Table(
        title=(
            f"{run.database.session} (database) vs {run.queries.session} (queries): "
            f"{cfg.trials} trials, {cfg.classes} classes, N = {cfg.prototypes}, seed {cfg.seed}"
        )
    )
    for col in ("method", "bytes", "mAP", "chance", "R@1", "R@5"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    for name, s in res.summary.items():
        table.add_row(
            name,
            f"{int(s['bytes_per_descriptor'])}",
            f"{s['map_mean']:.3f} ± {s['map_std']:.3f}",
            f"{s['chance_mean']:.3f}",
            f"{s['recall_at_1']:.3f}",
            f"{s['recall_at_5']:.3f}",
        )
    Console().print(table)
    notes = [f"model: {run.model.name} (context-aware ranker: {'yes' if res.context_aware else 'no'})"]
    if res.dropped_database or res.dropped_queries:
        notes.append(
            f"dropped outside the grid: {res.dropped_database} database, {res.dropped_queries} query images"
        )
    for n in notes:
        typer.echo(n)


@app.command()
def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for the sample, MCAPs and results.")] = Path(
        "demo-out"
    ),
    recording: Annotated[Path, typer.Option(help="Rerun recording to write.")] = Path("recordings/demo.rrd"),
    seed: Annotated[int, typer.Option(help="Seed of the sample world and of the trials.")] = 0,
    frames: Annotated[int, typer.Option(help="Frames per sample session.")] = 400,
    trials: Annotated[int, typer.Option(help="Trials of the protocol.")] = 100,
    workers: Annotated[int | None, typer.Option(help="Worker processes (default: all cores).")] = None,
) -> None:
    """The whole job on the built-in sample campus: generate, convert, localize, record."""
    from relattr_viz.demo import run_demo
    from relattr_viz.protocol import ProtocolConfig

    typer.echo(f"built-in sample (not NCLT; its numbers are not the paper's): {frames} frames per session")
    with _reported(), _staged_progress() as progress:
        result = run_demo(
            out,
            recording=recording,
            seed=seed,
            frames_per_session=frames,
            config=ProtocolConfig(trials=trials, seed=seed),
            workers=workers,
            progress=progress,
        )
    for s in result.converted:
        typer.echo(f"converted {s.output}: {s.frames_written} frames")
    _print_table(result.run)
    typer.echo(f"wrote {result.results_path}")
    if result.recording is not None:
        typer.echo(f"wrote {result.recording}; open it with: rerun {result.recording}")
    typer.echo(f"done in {result.seconds:.0f} s")


@contextmanager
def _staged_progress() -> Iterator[Callable[[str, int, int | None], None]]:
    """One progress bar per stage (``progress(stage, done, total)``)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, disable=not sys.stderr.isatty()) as bar:
        tasks: dict[str, TaskID] = {}

        def update(stage: str, done: int, total: int | None) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield update


def _register_cluster_commands() -> None:
    """``convert-many`` and ``localize-many`` (Ray, imported only when they run)."""
    from relattr_viz.cluster.commands import register

    register(app)


_register_cluster_commands()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
