"""Stage 1: one session becomes one MCAP file (``relattr-viz convert``).

Data flows one way: a reader (:class:`~relattr_viz.sources.types.FrameSource`: an NCLT session from
:mod:`relattr_viz.sources.nclt`, or a VPR image folder from :mod:`relattr_viz.sources.vpr`) gives
each image with its pose; convert subsamples, gives each kept image a place class, processes it
in worker processes (decode, undistort, rotate, resize, JPEG), optionally describes it with the
attribute model, and
writes it with :class:`~relattr_viz.mcapio.writer.SessionWriter`. The output is written atomically: an
error or Ctrl-C leaves nothing at the output path.
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from relattr_viz.atomic import check_distinct
from relattr_viz.conversion.batches import write_frames
from relattr_viz.conversion.describer import Describer, ModelDescriber
from relattr_viz.conversion.digest import inputs_digest
from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.selection import FrameSelection
from relattr_viz.conversion.worker import FrameWorker, processed_frames
from relattr_viz.errors import ConfigError, DatasetError, option_flag, printable
from relattr_viz.grid import GridSpec, PlaceGrid
from relattr_viz.limits import resolve_workers
from relattr_viz.mcapio.output import check_session_output, session_output
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.mcapio.writer import SessionWriter
from relattr_viz.positive_kinds import metric_positions
from relattr_viz.progress import Progress
from relattr_viz.sources.nclt.frames import FrameOptions
from relattr_viz.sources.types import (
    SKIP_UNREADABLE,
    FrameSource,
    OpenedSession,
    SessionReference,
    read_reference,
)

__all__ = ["check_convert_paths", "convert_session", "creation_time", "output_metadata", "resolve_grid"]


#: options that are not stored in the metadata's ``options`` (the grid is stored on its own)
#: (the profile is the output's own: an MCAP file, or a rosbag2 folder with the MCAP profile "ros2")
_NOT_STORED = frozenset({"grid", "workers", "batch_size", "grid_from", "created_utc", "profile"})


def creation_time(source_date_epoch: str | None = None) -> str:
    """The metadata record's ``created_utc``: now, or ``source_date_epoch`` (Unix seconds, the
    reproducible-builds ``SOURCE_DATE_EPOCH`` convention) so that the same input and options give
    the same bytes. :func:`convert_session` reads ``SOURCE_DATE_EPOCH`` from the environment when
    ``ConvertOptions.created_utc`` is None."""
    if source_date_epoch is None or not source_date_epoch.strip():
        when = _dt.datetime.now(_dt.timezone.utc)
    else:
        try:
            when = _dt.datetime.fromtimestamp(int(source_date_epoch), _dt.timezone.utc)
        except (ValueError, OverflowError, OSError):
            raise ConfigError(
                f"SOURCE_DATE_EPOCH must be whole seconds since 1970, got {source_date_epoch!r}"
            ) from None
    return when.isoformat(timespec="seconds")


def output_metadata(
    source: FrameSource, options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None
) -> dict[str, Any]:
    """The metadata record convert writes for ``source`` (the scale resolved to the source's default);
    the writer adds grid, camera, frame count, geo and descriptors. A rerun checks an existing
    output against it."""
    options = replace(options, scale=opened.default_scale if options.scale is None else options.scale)
    metadata: dict[str, Any] = {
        "session": printable(source.session),
        "tool_version": _version(),
        "created_utc": options.created_utc or creation_time(os.environ.get("SOURCE_DATE_EPOCH")),
        "positives": opened.positives,
        **opened.metadata,
        "options": {
            k: (printable(str(v)) if isinstance(v, Path) else v)
            for k, v in asdict(options).items()
            if k not in _NOT_STORED | opened.unused_options
        },
    }
    if reference is not None:
        metadata["grid_from"] = printable(str(reference.path))
    metadata["inputs"] = inputs_digest(_digested_inputs(source, options))
    return metadata


def _digested_inputs(source: FrameSource, options: ConvertOptions) -> list[tuple[str, Path]]:
    """The files an output is made from (the model is recorded by its own sha256)."""
    inputs = list(source.inputs())
    if options.undistort_map is not None:
        inputs.append(("undistortion map", options.undistort_map))
    if options.grid_from is not None:
        inputs.append((f"{option_flag('grid_from')} session", options.grid_from))
    return inputs


def resolve_grid(
    options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None
) -> PlaceGrid:
    """The place grid of the output: the reference's, the given one, or the source's default."""
    return _grid(options, opened, reference)


def _grid(options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None) -> PlaceGrid:
    if reference is not None:
        return reference.grid
    if isinstance(options.grid, PlaceGrid):
        return options.grid
    if options.grid is None and opened.default_grid is not None:
        return opened.default_grid
    return (options.grid or GridSpec()).resolve(opened.default_bounds)


def check_convert_paths(
    source: FrameSource,
    out: Path,
    options: ConvertOptions,
    model: Path | None = None,
    *,
    force: bool = False,
) -> Path:
    """Refuse, before any work, an output that cannot be written or would replace an input.

    The inputs are the source's own (:meth:`FrameSource.inputs`), the undistortion map, the
    ``--grid-from`` session and ``model``, the model file (None: the shipped one, or no
    descriptors). Returns the output path.
    """
    out = check_session_output(Path(out), options.profile, force=force)
    inputs = list(source.inputs())
    if options.undistort_map is not None:
        inputs.append(("undistortion map", options.undistort_map))
    if options.grid_from is not None:  # a bag: its metadata.yaml and .mcap too, links resolved
        inputs += session_inputs(f"{option_flag('grid_from')} session", options.grid_from)
    if model is not None:
        inputs.append(("model file", model))
    check_distinct([("output", out)], inputs)
    return out


def _why_empty(opened: OpenedSession, summary: ConvertSummary) -> str:
    """Why no frame was written: the source's explanation, else convert's own (any source)."""
    if opened.why_empty is not None:
        return opened.why_empty(summary.frames_seen, summary.skipped)
    if summary.frames_seen == 0:
        return "no image found, so nothing was written"
    reasons = "; ".join(f"{r}: {n}" for r, n in sorted(summary.skipped.items()) if n)
    return f"none of the {summary.frames_seen} images could be written ({reasons})"


def convert_session(
    source: FrameSource,
    out: Path,
    options: ConvertOptions | None = None,
    *,
    model: Describer | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> ConvertSummary:
    """Convert one session to ``out`` (an MCAP file, or a rosbag2 folder with ``options.profile``
    ``ros2``); returns what was written and skipped."""
    options = options or ConvertOptions()
    options.validate()
    model_path = model.model.path if isinstance(model, ModelDescriber) else None
    out = check_convert_paths(source, Path(out), options, model_path, force=force)
    t0 = time.perf_counter()
    reference = read_reference(options.grid_from) if options.grid_from is not None else None
    opened = source.open(options.read_options(), reference)
    grid = _grid(options, opened, reference)
    options = replace(options, scale=opened.default_scale if options.scale is None else options.scale)
    summary = ConvertSummary(output=out, groundtruth_rows=opened.groundtruth_rows)
    summary.groundtruth_fixes = dict(opened.groundtruth_fixes)
    summary.notes = list(opened.notes)
    selection = FrameSelection(opened, grid, options, summary, progress)
    metadata = output_metadata(source, options, opened, reference)
    channel = model.channel_info() if model is not None else None
    workers = resolve_workers(options.workers)
    worker = _frame_worker(options, opened, model)
    with session_output(out, options.profile, camera=opened.camera, force=force) as output:
        writer = SessionWriter(
            stream=output.stream,
            grid=grid,
            camera=opened.camera,
            metadata=metadata,
            descriptors=channel,
            geo=opened.geo,
            encoder=output.encoder,
            intrinsics=opened.intrinsics,
            positives=not metric_positions(opened.positives),
        )
        with processed_frames(worker, selection.frames(), workers) as results:
            write_frames(
                results,
                selection.meta,
                writer,
                summary,
                model=model,
                batch_size=options.batch_size,
                on_written=selection.report,
            )
        summary.frames_written = writer.frames_written
        _refuse_empty(source, opened, summary)
        output.finish(writer)
    summary.grid = describe_grid(grid, _grid_origin(options, opened, reference))
    summary.warnings += grid_warnings(grid, summary)
    summary.seconds = time.perf_counter() - t0
    return summary


def _grid_origin(options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None) -> str:
    if reference is not None:
        return f"from {printable(str(reference.path))}"
    if options.grid is not None:
        return "as given"
    if opened.default_grid is not None:
        return "one made-up cell per place"
    return "default"


def describe_grid(grid: PlaceGrid, origin: str) -> str:
    """``10 x 10 cells of 87.0 x 45.0 m over east -740..130, north -330..120 (default)``."""
    de, dn = grid.cell_size
    return (
        f"{grid.cols} x {grid.rows} cells of {de:.4g} x {dn:.4g} m over east "
        f"{grid.east_min:.6g}..{grid.east_max:.6g}, "
        f"north {grid.north_min:.6g}..{grid.north_max:.6g} ({origin})"
    )


def grid_warnings(grid: PlaceGrid, summary: ConvertSummary) -> list[str]:
    """Warnings on a grid that merges labelled places or whose cells are slivers."""
    out: list[str] = []
    shared = {c: len(p) for c, p in summary.places_per_cell.items() if c >= 0 and len(p) > 1}
    if shared:
        merged = sum(shared.values())
        worst = max(shared, key=lambda c: shared[c])
        out.append(
            f"{merged} labelled places share {len(shared)} cells (up to {shared[worst]} in "
            f"{grid.label(worst)}): their images get one place class; give a finer grid "
            f"({option_flag('grid_cells')}) or leave the default, one cell per place"
        )
    de, dn = grid.cell_size
    if max(de, dn) > 20 * min(de, dn) and summary.occupied_cells > 1:
        out.append(
            f"the grid's cells are {de:.3g} x {dn:.3g} m (east x north): places along the short side "
            f"share a class; give {option_flag('grid_cell_size')} or {option_flag('grid_bounds')}"
        )
    return out


def _frame_worker(options: ConvertOptions, opened: OpenedSession, model: Describer | None) -> FrameWorker:
    """The per-frame work of ``options`` (its scale resolved) on ``opened``'s images."""
    assert options.scale is not None
    frame_opts = FrameOptions(
        scale=options.scale,
        grayscale=options.grayscale,
        jpeg_quality=options.jpeg_quality,
        rotate_clockwise=opened.rotate_clockwise,
    )
    return FrameWorker(
        frame_opts,
        options.undistort_map,
        model.input_size if model is not None else None,
        model.input_fit if model is not None else "crop",
    )


def _refuse_empty(source: FrameSource, opened: OpenedSession, summary: ConvertSummary) -> None:
    """DatasetError when no frame was written: an MCAP with no frame would look whole and hide
    the cause, so say what it is instead."""
    if summary.frames_written:
        return
    unreadable = summary.skipped[SKIP_UNREADABLE]
    if unreadable:
        # e.g. an undistortion map of the wrong size: an empty file would only hide the cause
        posed = " with a pose" if opened.groundtruth_rows else ""
        raise DatasetError(
            f"none of the {unreadable} frames{posed} could be read, so nothing was written; "
            f"first: {summary.unreadable_examples[0]}",
            source.images,
        )
    raise DatasetError(_why_empty(opened, summary), source.images)


def _version() -> str:
    from relattr_viz import __version__

    return __version__
