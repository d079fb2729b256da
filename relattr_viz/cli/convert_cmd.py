"""``relattr-viz convert``: one session (NCLT, or a VPR image folder) into one MCAP file."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from relattr_viz.cli.app import app
from relattr_viz.cli.defaults import default
from relattr_viz.cli.progress import staged_progress
from relattr_viz.cli.report import reported, say
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import ConfigError
from relattr_viz.stages.convert import ConvertRequest, GridOptions, SourceOptions

if TYPE_CHECKING:
    from relattr_viz.conversion.options import ConvertSummary

__all__ = ["DEFAULT_OUT", "PROFILE_HELP", "WORKERS_HELP", "convert"]

#: where ``convert`` writes without ``-o`` (profile ros2: the bag folder ``session``)
DEFAULT_OUT = Path("session.mcap")

PROFILE_HELP = (
    "foxglove: one MCAP file of Foxglove's protobuf messages (Foxglove, Rerun). ros2: a rosbag2 "
    "folder (metadata.yaml + .mcap) of ROS 2 messages, for ros2 bag play and rviz2."
)

WORKERS_HELP = (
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
        list[str] | None,
        typer.Option(
            "--session",
            "-s",
            metavar="<str>",
            help="NCLT: the session date, e.g. 2012-08-04. VPR: a name (default: from the path).",
        ),
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="auto (from the folder), nclt or vpr.")] = default(
        SourceOptions, "fmt"
    ),
    condition: Annotated[
        str, typer.Option(help="Place = subfolder datasets: the condition folder to read, e.g. day.")
    ] = default(SourceOptions, "condition"),
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Output MCAP file (profile ros2: the rosbag2 folder). [default: session.mcap]"
        ),
    ] = None,
    profile: Annotated[str, typer.Option(help=PROFILE_HELP)] = default(ConvertOptions, "profile"),
    images: Annotated[
        Path | None, typer.Option(help="Unpacked images folder (.../<date>/lb3), instead of ROOT.")
    ] = None,
    tarball: Annotated[
        Path | None, typer.Option(help="The session's <date>_lb3.tar.gz, read as a stream.")
    ] = None,
    groundtruth: Annotated[Path | None, typer.Option(help="groundtruth_<date>.csv, instead of ROOT.")] = None,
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
    undistort: Annotated[
        Path | None, typer.Option(help="NCLT U2D map (U2D_Cam<k>_1616X1232.txt) to undistort with.")
    ] = default(ConvertOptions, "undistort_map"),
    min_distance: Annotated[
        float, typer.Option(help="Keep a frame only after moving this many metres (0: off).")
    ] = default(ConvertOptions, "min_distance"),
    every: Annotated[int, typer.Option(help="Keep every k-th frame.")] = default(ConvertOptions, "every"),
    max_gap: Annotated[
        float, typer.Option(help="Longest ground-truth gap (s) to interpolate a pose across.")
    ] = default(ConvertOptions, "max_gap_s"),
    grid_cells: Annotated[
        str | None, typer.Option(help="Place-class grid COLSxROWS (default 10x10).")
    ] = default(GridOptions, "cells"),
    grid_bounds: Annotated[
        str | None,
        typer.Option(
            help="Grid bounds E0,E1,N0,N1 in local metres (default: NCLT the paper's workspace, "
            "VPR the folder's extent)."
        ),
    ] = default(GridOptions, "bounds"),
    grid_cell_size: Annotated[
        float | None, typer.Option(help="Square grid cells of this many metres, instead of --grid-cells.")
    ] = default(GridOptions, "cell_size"),
    grid_from: Annotated[
        Path | None,
        typer.Option(help="Share the grid and local frame of this converted session (the database's MCAP)."),
    ] = default(ConvertOptions, "grid_from"),
    workers: Annotated[int | None, typer.Option(help=WORKERS_HELP)] = default(ConvertOptions, "workers"),
    model: Annotated[
        Path | None, typer.Option(help="Attribute model file for the descriptor channel (default: shipped).")
    ] = default(ConvertRequest, "model"),
    descriptors: Annotated[
        bool, typer.Option("--descriptors/--no-descriptors", help="Write the descriptor channel.")
    ] = default(ConvertRequest, "descriptors"),
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output.")] = False,
) -> None:
    """Convert one session (NCLT, or a VPR image folder) into one MCAP file (images, poses, place
    classes, descriptors)."""
    from relattr_viz.stages.convert import run_convert

    if out is None:
        out = DEFAULT_OUT.with_suffix("") if profile == "ros2" else DEFAULT_OUT
    with reported(out):
        if session is not None and len(session) > 1:  # click would keep the last one only
            raise ConfigError(
                f"is given {len(session)} times; convert writes one session: for several, use "
                f"relattr-viz convert-many ROOT {' '.join(f'-s {d}' for d in session)} -o FOLDER",
                option="session",
            )
    request = ConvertRequest(
        source=SourceOptions(
            root,
            fmt,
            session[0] if session else default(SourceOptions, "session"),
            images=images,
            tarball=tarball,
            groundtruth=groundtruth,
            condition=condition,
        ),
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
            profile=profile,
        ),
        grid=GridOptions(grid_cells, grid_bounds, grid_cell_size),
        model=model,
        descriptors=descriptors,
        force=force,
    )
    with reported(out), staged_progress() as progress:
        summary = run_convert(request, progress)
    print_summary(summary)


def print_summary(summary: ConvertSummary) -> None:
    """What one convert wrote and skipped."""
    say(f"wrote {summary.output}: {summary.frames_written} frames in {summary.seconds:.1f} s")
    say(f"  {'camera frames' if summary.groundtruth_rows else 'images'} seen: {summary.frames_seen}")
    if summary.grid:
        say(f"  grid: {summary.grid}; {summary.occupied_cells} cells occupied")
    for reason, n in sorted(summary.skipped.items()):
        say(f"  skipped, {reason}: {n}")
    if summary.outside_grid:
        say(f"  written without a place class (outside the grid): {summary.outside_grid}")
    for what, n in summary.groundtruth_fixes.items():
        if n:
            say(f"  ground truth, {what}: {n}")
    for example in summary.unreadable_examples:
        say(f"  unreadable: {example}")
    for example in summary.duplicate_examples:
        say(f"  duplicate: {example}")
    for note in summary.notes:
        say(f"  {note}")
    for warning in summary.warnings:
        say(f"  warning: {warning}")
