"""The options that several commands take, each declared once: its flag (the name of the field it
fills, with dashes: :func:`relattr_viz.errors.option_flag`), its help and its default (read from the
options dataclasses, :mod:`.defaults`).

A single option is an ``Annotated`` alias (``force: ReplaceOutputs = False``); options that go
together are a block, a dataclass that a command takes as one parameter (:mod:`.blocks` spreads
its fields into flags). The protocol's options are in :mod:`.protocol_options`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY
from relattr_viz.cli.defaults import default
from relattr_viz.cluster.engine import DEFAULT_CONNECT_TIMEOUT_S, RayOptions
from relattr_viz.cluster.runner import EngineOptions  # no Ray: it is imported when a command runs
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.stages.convert import ConvertRequest, GridOptions, SourceOptions

__all__ = [
    "DescriptorFlags",
    "DescriptorModel",
    "EngineFlags",
    "Ext",
    "FrameFlags",
    "GridFlags",
    "ModelOut",
    "Osr",
    "Profile",
    "RayFlags",
    "Reconvert",
    "ReplaceModel",
    "ReplaceOutputs",
    "ScoringThreads",
    "Session",
    "Sessions",
    "SourceFormat",
    "TaskWorkers",
    "TrainPerCategory",
    "Wide",
    "Workers",
    "convert_options",
]

#: the defaults, from the options dataclasses
_CONVERT = ConvertOptions()
_GRID = GridOptions()
_ENGINE = EngineOptions()
_DESCRIPTORS: bool = default(ConvertRequest, "descriptors")
format_default: str = default(SourceOptions, "fmt")
profile_default: str = _CONVERT.profile

# -- every command ---------------------------------------------------------------------------------

ReplaceOutputs = Annotated[bool, typer.Option("--force", help="Replace existing outputs.")]
Workers = Annotated[
    int | None,
    typer.Option(
        help="Worker processes, 1 to the number of cores (default: all cores). Capped there because a "
        "worker beyond one per core adds no speed, only its ~50 MB of frame buffers."
    ),
]
ScoringThreads = Annotated[
    int | None,
    typer.Option(
        help="Threads that score the trials, 1 to the number of cores (default: all cores; "
        "more than one per core adds no speed)."
    ),
]
DescriptorModel = Annotated[
    Path | None, typer.Option(help="Attribute model that made the descriptors (default: shipped).")
]
Ext = Annotated[
    list[str] | None,
    typer.Option(
        "--ext",
        metavar="NAME=FILE[,QFILE]",
        help="Import a descriptor computed elsewhere as method ext-NAME (with its codes at BRS's and "
        "RRS's sizes, fit on the map): hloc's global-features .h5, a .npy matrix with FILE.names.txt, "
        "or a .npz (descriptors, names); one file for both sessions, or the database's,queries'. "
        "Frames are found by their file names. Repeatable.",
    ),
]
Wide = Annotated[
    bool, typer.Option("--wide", help="Also show the metric-space results (recall in metres, errors).")
]

# -- convert and convert-many ----------------------------------------------------------------------

SourceFormat = Annotated[str, typer.Option("--format", help="auto (from the folder), nclt or vpr.")]
Profile = Annotated[
    str,
    typer.Option(
        help="foxglove: one MCAP file of Foxglove's protobuf messages (Foxglove, Rerun). ros2: a rosbag2 "
        "folder (metadata.yaml + .mcap) of ROS 2 messages, for ros2 bag play and rviz2."
    ),
]
Session = Annotated[
    list[str] | None,  # a list, so that a second -s is refused rather than kept in place of the first
    typer.Option(
        "--session",
        "-s",
        metavar="<str>",
        help="NCLT: the session date, e.g. 2012-08-04. VPR: a name (default: from the path).",
    ),
]
Sessions = Annotated[
    list[str] | None, typer.Option("--session", "-s", help="An NCLT session date (repeatable).")
]
TaskWorkers = Annotated[int, typer.Option(help="Decoding processes per session task.")]
Reconvert = Annotated[bool, typer.Option("--force", help="Convert again and replace outputs that exist.")]


@dataclass(frozen=True)
class FrameFlags:
    """How each frame is read and written, and which frames are kept (:class:`ConvertOptions`)."""

    camera: Annotated[int, typer.Option(help="Ladybug3 camera 0..5; Cam5 faces forward.")] = _CONVERT.camera
    scale: Annotated[
        float | None, typer.Option(help="Resize factor of the upright frame (default: NCLT 0.5, VPR 1).")
    ] = _CONVERT.scale
    grayscale: Annotated[bool, typer.Option("--grayscale", help="Keep grayscale frames.")] = (
        _CONVERT.grayscale
    )
    jpeg_quality: Annotated[int, typer.Option(help="JPEG quality 1..100.")] = _CONVERT.jpeg_quality
    undistort_map: Annotated[
        Path | None, typer.Option(help="NCLT U2D map (U2D_Cam<k>_1616X1232.txt) to undistort with.")
    ] = _CONVERT.undistort_map
    min_distance: Annotated[
        float, typer.Option(help="Keep a frame only after moving this many metres (0: off).")
    ] = _CONVERT.min_distance
    every: Annotated[int, typer.Option(help="Keep every k-th frame.")] = _CONVERT.every
    max_gap_s: Annotated[
        float, typer.Option(help="Longest ground-truth gap (s) to interpolate a pose across.")
    ] = _CONVERT.max_gap_s


@dataclass(frozen=True)
class GridFlags:
    """The place-class grid (:class:`GridOptions`), or the converted session to share it with."""

    grid_cells: Annotated[str | None, typer.Option(help="Place-class grid COLSxROWS (default 10x10).")] = (
        _GRID.cells
    )
    grid_bounds: Annotated[
        str | None,
        typer.Option(
            help="Grid bounds E0,E1,N0,N1 in local metres (default: NCLT the paper's workspace, "
            "VPR the folder's extent)."
        ),
    ] = _GRID.bounds
    grid_cell_size: Annotated[
        float | None, typer.Option(help="Square grid cells of this many metres, instead of --grid-cells.")
    ] = _GRID.cell_size
    grid_from: Annotated[
        Path | None,
        typer.Option(help="Share the grid and local frame of this converted session (the database's MCAP)."),
    ] = _CONVERT.grid_from

    def spec(self) -> GridOptions:
        """The grid as the convert stages take it (``grid_from`` goes to :class:`ConvertOptions`)."""
        return GridOptions(self.grid_cells, self.grid_bounds, self.grid_cell_size)


@dataclass(frozen=True)
class DescriptorFlags:
    """The descriptor channel: whether to write it, and the model that makes it."""

    model: Annotated[
        Path | None, typer.Option(help="Attribute model file for the descriptor channel (default: shipped).")
    ] = None  # the shipped model
    descriptors: Annotated[
        bool, typer.Option("--descriptors/--no-descriptors", help="Write the descriptor channel.")
    ] = _DESCRIPTORS


def convert_options(frames: FrameFlags, grid: GridFlags, profile: str, workers: int | None) -> ConvertOptions:
    """The options of one session's conversion, as convert and convert-many give them."""
    return ConvertOptions(
        camera=frames.camera,
        scale=frames.scale,
        grayscale=frames.grayscale,
        jpeg_quality=frames.jpeg_quality,
        undistort_map=frames.undistort_map,
        min_distance=frames.min_distance,
        every=frames.every,
        max_gap_s=frames.max_gap_s,
        grid_from=grid.grid_from,
        workers=workers,
        profile=profile,
    )


# -- the many-session commands (Ray) ---------------------------------------------------------------


@dataclass(frozen=True)
class RayFlags:
    """Where the work runs (:class:`RayOptions`)."""

    ray_address: Annotated[
        str | None,
        typer.Option(
            "--ray-address",
            envvar="RAY_ADDRESS",
            help="Join the Ray cluster at this address (default: start a local Ray instance on all cores).",
        ),
    ] = None
    ray_timeout: Annotated[
        float,
        typer.Option("--ray-timeout", help="Seconds to wait for --ray-address to answer before giving up."),
    ] = DEFAULT_CONNECT_TIMEOUT_S
    num_cpus: Annotated[
        int | None, typer.Option(help="CPUs of the local Ray instance (default: all cores).")
    ] = None

    def options(self) -> RayOptions:
        return RayOptions(self.ray_address, self.num_cpus, self.ray_timeout)


@dataclass(frozen=True)
class EngineFlags:
    """How convert-many spreads its work over the cluster (:class:`EngineOptions`)."""

    describers: Annotated[
        int | None,
        typer.Option(help="Describer actors (default: one per GPU, or one per node without GPUs)."),
    ] = _ENGINE.describers
    describer_threads: Annotated[
        int | None,
        typer.Option(
            help="Torch threads of a CPU describer (default: torch's own choice, as in convert; "
            "another value gives slightly different floats)."
        ),
    ] = _ENGINE.describer_threads
    session_cpus: Annotated[float, typer.Option(help="Logical CPUs a session task reserves.")] = (
        _ENGINE.session_cpus
    )
    max_retries: Annotated[int, typer.Option(help="Reruns of a session whose worker process died.")] = (
        _ENGINE.max_retries
    )

    def options(self) -> EngineOptions:
        return EngineOptions(self.describers, self.describer_threads, self.session_cpus, self.max_retries)


# -- train-attributes and fit-codes ----------------------------------------------------------------

Osr = Annotated[Path, typer.Option("--osr", help="OSR images: per-category folders or coast_*.jpg names.")]
ModelOut = Annotated[Path, typer.Option("--out", "-o", help="Model file to write (.safetensors).")]
TrainPerCategory = Annotated[int, typer.Option(help="Training images per OSR category.")]
ReplaceModel = Annotated[bool, typer.Option("--force", help="Replace an existing model file.")]
train_per_category_default: int = DEFAULT_TRAIN_PER_CATEGORY
