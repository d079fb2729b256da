"""The ``convert-many`` and ``localize-many`` commands (registered on the CLI by :func:`register`).

Like the rest of the CLI they parse, call one stage (:func:`~relattr_viz.cluster.runner.convert_many`,
:func:`~relattr_viz.cluster.matrix.localize_many`), and report. Ray is imported only when one of
them runs. Exit status: 0 when everything succeeded, 1 when the run finished but some sessions or
pairs failed (each is listed with its error), 2 for an error that stopped the run, 130 on Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.cluster.display import ManyDisplay, pairs_progress, print_many, print_matrix
from relattr_viz.errors import RelattrError, printable
from relattr_viz.flags import flag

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
        typer.echo(f"error: {printable(exc.exact(flag))}", err=True)  # an option named as its flag
        raise typer.Exit(EXIT_ERROR) from None
    except KeyboardInterrupt:
        typer.echo("error: interrupted; finished sessions are kept, a rerun resumes", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


# -- convert-many ---------------------------------------------------------------------------------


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
        with ray_cluster(ray_address, num_cpus=num_cpus) as cluster, ManyDisplay() as display:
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
    print_many(result)
    if result.failed:
        raise typer.Exit(EXIT_FAILED)


# -- localize-many --------------------------------------------------------------------------------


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
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.matrix import (
        collect_mcaps,
        localize_many,
        read_entries,
        resolve_pairs,
        write_matrix,
    )
    from relattr_viz.errors import ConfigError
    from relattr_viz.protocol import ALL_METHODS, ProtocolConfig

    with _reported():
        chosen = tuple(m.strip() for m in methods.split(",") if m.strip()) or ALL_METHODS
        config = ProtocolConfig(
            trials=trials, classes=classes, prototypes=prototypes, seed=seed, methods=chosen
        )
        if max_retries < 0:
            raise ConfigError(f"--max-retries must be >= 0, got {max_retries}")
        _check_matrix_outputs(results, rrd, force)
        entries = read_entries(collect_mcaps(inputs))
        pairs = resolve_pairs(entries, pair or [])
        with ray_cluster(ray_address, num_cpus=num_cpus), pairs_progress() as progress:
            run = localize_many(
                entries, pairs, config, model=model, progress=progress, max_retries=max_retries
            )
        print_matrix(run)
        write_matrix(run, results, force=force)
        typer.echo(f"wrote {results}")
        if rrd is not None:
            from relattr_viz.cluster.matrix_view import record_matrix

            written = record_matrix(run, rrd, force=force)
            typer.echo(f"wrote {written} (open it with: rerun {written})")
    if run.failed:
        raise typer.Exit(EXIT_FAILED)


def _check_matrix_outputs(results: Path, rrd: Path | None, force: bool) -> None:
    """Refuse, before any work, outputs that cannot be written (or a recording not named .rrd)."""
    from relattr_viz.atomic import check_output_path
    from relattr_viz.errors import OutputError

    check_output_path(results, force=force)
    if rrd is not None:
        check_output_path(rrd, force=force)
        if rrd.suffix != ".rrd":
            raise OutputError("a Rerun recording must end in .rrd", rrd)


def register(app: typer.Typer) -> None:
    """Add ``convert-many`` and ``localize-many`` to the ``relattr-viz`` command line."""
    app.command("convert-many")(convert_many_command)
    app.command("localize-many")(localize_many_command)
