"""``relattr-viz export``: a converted session's descriptors as hloc's HDF5, .npz or .npy."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli.app import command
from relattr_viz.cli.report import reported, say

__all__ = ["export"]


@command()
def export(
    session: Annotated[Path, typer.Argument(help="MCAP of a converted session (from convert).")],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help="File to write: .h5 (hloc's global features, one group per image name), .npz, or "
            ".npy (with FILE.names.txt and FILE.frames.csv beside it).",
        ),
    ],
    descriptor: Annotated[
        str,
        typer.Option(help="What hloc reads as global_descriptor: features (the backbone) or scores."),
    ] = "features",
    force: o.ReplaceOutputs = False,
) -> None:
    """Write a session's descriptors, positions and place ids in the field's formats."""
    from relattr_viz.stages.export import ExportRequest, run_export

    with reported(out):
        written = run_export(ExportRequest(session, out, descriptor, force))
    for path in written:
        say(f"wrote {path}")
