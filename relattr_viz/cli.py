"""The ``relattr-viz`` command line: parse, call one stage, report.

Each command calls one stage function and turns the package's own errors into a one-line message
on stderr and a non-zero exit code. Heavy imports happen inside the commands so ``--help`` is fast.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from relattr_viz.attributes.settings import TrainSettings
from relattr_viz.errors import RelattrError

if TYPE_CHECKING:
    from relattr_viz.localize import LocalizeRun

app = typer.Typer(
    name="relattr-viz",
    help="NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
#: SIGTERM (kill, systemd, schedulers) and SIGHUP (a closed terminal) are handled as Ctrl-C is; the
#: exit status is the shell's 128 + signal number: 143 for SIGTERM, 129 for SIGHUP.
_TERMINATING = (signal.SIGTERM, signal.SIGHUP)
#: Seconds between the plain progress lines printed when stderr is not a terminal.
PROGRESS_SECONDS_ENV = "RELATTR_VIZ_PROGRESS_SECONDS"
_PROGRESS_SECONDS = 10.0


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version and exit.")] = False,
) -> None:
    """NCLT to MCAP, relative-attribute place recognition (BRS/RRS), and Rerun recordings."""
    if version:
        from relattr_viz import __version__

        typer.echo(f"relattr-viz {__version__}")
        raise typer.Exit(0)


def _say(text: str, err: bool = False) -> None:
    """Print one line; a file name that is not UTF-8 is written back as the bytes it was."""
    try:
        data = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:
        data = text.encode("utf-8", "backslashreplace")
    typer.echo(data, err=err)


def _err(message: str) -> None:
    _say(f"error: {message}", err=True)


class _Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread so that everything unwinds as on Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum: int, _frame: object) -> None:
    raise _Terminated(signum)


@contextmanager
def _terminate_like_interrupt() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _raise_terminated) for sig in _TERMINATING}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def _reported(out: Path | None = None) -> Iterator[None]:
    """Turn package errors, Ctrl-C, SIGTERM and SIGHUP into one line and an exit code."""
    where = f"; nothing was written at {out}" if out is not None else ""
    try:
        with _terminate_like_interrupt():
            yield
    except RelattrError as exc:
        _err(exc.exact(_flag))  # a file name that is not UTF-8 goes out as its bytes
        raise typer.Exit(EXIT_ERROR) from None
    except _Terminated as exc:
        _err(f"terminated by {signal.Signals(exc.signum).name}{where}")
        raise typer.Exit(128 + exc.signum) from None
    except KeyboardInterrupt:
        _err(f"interrupted{where}")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except OSError as exc:  # a last resort: the stages turn the expected ones into RelattrError
        name = exc.filename if exc.filename is not None else (out or "")
        _err(f"{os.fsdecode(name)}: {exc.strerror or exc}")
        raise typer.Exit(EXIT_ERROR) from None


#: option names (fields of the options dataclasses) that the CLI spells otherwise
_FLAGS = {"max_gap_s": "max-gap", "grayscale": "gray", "undistort_map": "undistort"}


def _flag(option: str) -> str:
    """The command-line flag of an option named in a library error (``max_gap_s`` -> ``--max-gap``)."""
    return "--" + _FLAGS.get(option, option.replace("_", "-"))


@contextmanager
def _progress(description: str) -> Iterator[Callable[[int, int | None], None]]:
    """A single progress bar (``progress(done, total)``)."""
    with _staged_progress() as staged:
        yield lambda done, total: staged(description, done, total)


_WORKERS_HELP = (
    "Worker processes, 1 to the number of cores (default: all cores). Capped there because a "
    "worker beyond one per core adds no speed, only its ~50 MB of frame buffers."
)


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
    workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP)] = None,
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
    from relattr_viz.convert import ConvertOptions
    from relattr_viz.stages import ConvertRequest, GridOptions, SourceOptions, run_convert

    request = ConvertRequest(
        source=SourceOptions(root, fmt, session, images=images, tarball=tarball, groundtruth=groundtruth),
        out=out,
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
        ),
        grid=GridOptions(grid_cells, grid_bounds, grid_cell_size),
        model=model,
        descriptors=descriptors,
        force=force,
    )
    with _reported(out), _staged_progress() as progress:
        summary = run_convert(request, progress)
    _say(f"wrote {summary.output}: {summary.frames_written} frames in {summary.seconds:.1f} s")
    _say(f"  {'camera frames' if summary.groundtruth_rows else 'images'} seen: {summary.frames_seen}")
    for reason, n in sorted(summary.skipped.items()):
        _say(f"  skipped, {reason}: {n}")
    if summary.outside_grid:
        _say(f"  written without a place class (outside the grid): {summary.outside_grid}")
    for what, n in summary.groundtruth_fixes.items():
        if n:
            _say(f"  ground truth, {what}: {n}")
    for example in summary.unreadable_examples:
        _say(f"  unreadable: {example}")
    for example in summary.duplicate_examples:
        _say(f"  duplicate: {example}")
    for note in summary.notes:
        _say(f"  {note}")


@app.command("train-attributes")
def train_attributes(
    osr: Annotated[
        Path, typer.Option("--osr", help="OSR images: per-category folders or coast_*.jpg names.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model file to write (.safetensors).")],
    features: Annotated[
        str,
        typer.Option(
            help="Feature extractor: efficientnet-lite0-bands (the default model's), "
            "efficientnet-lite0-layout, efficientnet-lite0 or gist."
        ),
    ] = "efficientnet-lite0-bands",
    ranker: Annotated[
        str,
        typer.Option(help="Ranker kind: linear (per-image, the default model's), context, or both."),
    ] = "linear",
    augment_copies: Annotated[
        int,
        typer.Option(help="Photometric copies (night, exposure, low-res, haze) of each training image."),
    ] = TrainSettings.augment_copies,
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 0,
    train_per_category: Annotated[int, typer.Option(help="Training images per OSR category.")] = 100,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing model file.")] = False,
) -> None:
    """Train relative-attribute rankers on OSR; writes the model and its model card (JSON).

    The defaults reproduce the shipped default model (efficientnet-lite0-bands).
    """
    from relattr_viz.attributes.train import train_model

    if not 0 <= augment_copies <= 16:
        _err(f"--augment-copies must be in 0..16, got {augment_copies}")
        raise typer.Exit(EXIT_ERROR)

    with _reported(out), _progress("train") as progress:
        result = train_model(
            osr,
            features,
            ranker,
            out,
            seed=seed,
            train_per_category=train_per_category,
            settings=TrainSettings(augment_copies=augment_copies),
            progress=lambda _stage, done, total: progress(done, total),
            force=force,
        )
    _say(f"wrote {result.model} and {result.card}")
    for kind, acc in result.mean_accuracies().items():
        _say(f"  held-out mean pairwise accuracy, {kind}: {acc:.4f}")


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
        int | None,
        typer.Option(
            help="Threads that score the trials, 1 to the number of cores (default: all cores; "
            "more than one per core adds no speed)."
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
) -> None:
    """Place recognition between two converted sessions with the paper's protocol."""
    from relattr_viz.localization import ALL_METHODS, ProtocolConfig
    from relattr_viz.stages import LocalizeRequest, RecordOptions, run_localize

    with _reported(results):
        chosen = tuple(m.strip() for m in methods.split(",") if m.strip()) or ALL_METHODS
        config = ProtocolConfig(
            trials=trials, classes=classes, prototypes=prototypes, seed=seed, methods=chosen, top_k=top_k
        )
        request = LocalizeRequest(
            database,
            queries,
            config,
            model=model,
            results=results,
            recording=RecordOptions(rrd, spawn, connect, show_trial, show_method, force=force),
            workers=workers,
            force=force,
        )
        with _staged_progress() as progress:
            outcome = run_localize(request, progress, on_run=_print_table)
        if outcome.results is not None:
            _say(f"wrote {outcome.results}")
        if outcome.recording is not None:
            _say(f"wrote {outcome.recording} (open it with: rerun {outcome.recording})")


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
    workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP)] = None,
) -> None:
    """The whole job on the built-in sample campus: generate, convert, localize, record."""
    from relattr_viz.demo import run_demo
    from relattr_viz.localization import ProtocolConfig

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
        _say(f"converted {s.output}: {s.frames_written} frames")
    _print_table(result.run)
    _say(f"wrote {result.results_path}")
    if result.recording is not None:
        _say(f"wrote {result.recording}; open it with: rerun {result.recording}")
    _say(f"done in {result.seconds:.0f} s")


def _clock(seconds: float) -> str:
    m, sec = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def _progress_interval() -> float:
    try:
        value = float(os.environ.get(PROGRESS_SECONDS_ENV, _PROGRESS_SECONDS))
    except ValueError:
        return _PROGRESS_SECONDS
    return value if value >= 0 else _PROGRESS_SECONDS


class _PlainProgress:
    """Progress as plain stderr lines, one every ``interval`` seconds, for logs and pipes.

    Nothing is printed for a stage shorter than ``interval``; a stage that printed a line prints
    one more when it completes.
    """

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = interval
        self.clock = clock
        self.started: dict[str, float] = {}
        self.printed: dict[str, float] = {}
        self.finished: set[str] = set()

    def line(self, stage: str, done: int, total: int | None) -> str | None:
        """The line to print now, or None when none is due."""
        now = self.clock()
        t0 = self.started.setdefault(stage, now)
        if stage in self.finished:
            return None
        finished = total is not None and done >= total
        due = now - self.printed.get(stage, t0) >= self.interval
        if not due and not (finished and stage in self.printed):
            return None
        self.printed[stage] = now
        if finished:
            self.finished.add(stage)
        elapsed = now - t0
        text = f"{stage}: {done}" + (f"/{total}" if total is not None else "")
        if total:
            text += f" ({100 * done / total:.0f} %)"
        text += f", {_clock(elapsed)} elapsed"
        if total and 0 < done < total:
            text += f", ETA {_clock(elapsed / done * (total - done))}"
        return text

    def __call__(self, stage: str, done: int, total: int | None) -> None:
        text = self.line(stage, done, total)
        if text is not None:
            _say(text, err=True)


@contextmanager
def _staged_progress() -> Iterator[Callable[[str, int, int | None], None]]:
    """One progress bar per stage (``progress(stage, done, total)``) on a terminal; elsewhere
    (a log, a pipe, a scheduler) a plain line with the count and an ETA every few seconds."""
    if not sys.stderr.isatty():
        yield _PlainProgress(_progress_interval())
        return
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
    with Progress(*columns) as bar:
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
