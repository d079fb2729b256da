"""``relattr-viz convert``: one session (NCLT, or a VPR image folder) into one MCAP file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli.app import command
from relattr_viz.cli.defaults import default
from relattr_viz.cli.progress import staged_progress
from relattr_viz.cli.report import reported, say
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import ConfigError
from relattr_viz.stages.convert import ConvertRequest, SourceOptions

if TYPE_CHECKING:
    from relattr_viz.conversion.options import ConvertSummary

__all__ = ["DEFAULT_OUT", "NcltFiles", "convert", "print_summary"]

#: where ``convert`` writes without ``-o`` (profile ros2: the bag folder ``session``)
DEFAULT_OUT = Path("session.mcap")
#: the source's defaults
_SOURCE = SourceOptions()

Root = Annotated[
    Path | None,
    typer.Argument(
        help="NCLT dataset root (holding images/ and ground_truth/), or a VPR image folder "
        "(<dataset>/images/test/database, images named @UTM_east@UTM_north@...@.jpg)."
    ),
]
Condition = Annotated[
    str, typer.Option(help="Place = subfolder datasets: the condition folder to read, e.g. day.")
]
Out = Annotated[
    Path | None,
    typer.Option(
        "--out", "-o", help="Output MCAP file (profile ros2: the rosbag2 folder). [default: session.mcap]"
    ),
]


@dataclass(frozen=True)
class NcltFiles:
    """An NCLT session's files given one by one, instead of under ROOT."""

    images: Annotated[
        Path | None, typer.Option(help="Unpacked images folder (.../<date>/lb3), instead of ROOT.")
    ] = _SOURCE.images
    tarball: Annotated[
        Path | None, typer.Option(help="The session's <date>_lb3.tar.gz, read as a stream.")
    ] = _SOURCE.tarball
    groundtruth: Annotated[Path | None, typer.Option(help="groundtruth_<date>.csv, instead of ROOT.")] = (
        _SOURCE.groundtruth
    )


@command()
def convert(
    root: Root = None,
    session: o.Session = None,
    format_: o.SourceFormat = o.format_default,
    condition: Condition = _SOURCE.condition,
    out: Out = None,
    profile: o.Profile = o.profile_default,
    files: NcltFiles = NcltFiles(),
    frames: o.FrameFlags = o.FrameFlags(),
    grid: o.GridFlags = o.GridFlags(),
    workers: o.Workers = default(ConvertOptions, "workers"),
    descriptor: o.DescriptorFlags = o.DescriptorFlags(),
    force: o.Reconvert = False,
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
    source = SourceOptions(
        root,
        format_,
        session[0] if session else _SOURCE.session,
        images=files.images,
        tarball=files.tarball,
        groundtruth=files.groundtruth,
        condition=condition,
    )
    request = ConvertRequest(
        source,
        out,
        options=o.convert_options(frames, grid, profile, workers),
        grid=grid.spec(),
        model=descriptor.model,
        descriptors=descriptor.descriptors,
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
