"""Rerun recordings of a localization run: every query, where it was taken, what was retrieved.

:func:`visualize` writes one ``.rrd`` (or streams to a viewer) for one trial and one method of
a :class:`~relattr_viz.localization.LocalizationResults`, from the
:class:`~relattr_viz.localization.TrialDetail` that :func:`~relattr_viz.localization.explain_trial`
made. Static: the place grid, the trial's cells,
both trajectories (metres and lat/lon), the prototypes, a markdown summary and the per-trial mAP
of every method. Per query (``query`` timeline = position in the trial, and ``utime`` = the
query's capture time): its image, its position and class, the top-k matches as thumbnails with
lines to them (green correct, red wrong), its rank matrix, its AP and the running mAP.
The entity tree is documented in :mod:`relattr_viz.viz.paths`.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from relattr_viz.atomic import check_output_path, partial_path
from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import LocalizationResults, ProtocolConfig, TrialDetail, check_trial_index
from relattr_viz.localization.methods import check_ranked
from relattr_viz.viz.blueprint import build_blueprint
from relattr_viz.viz.session import JpegReader, SessionView, session_view

__all__ = [
    "JpegReader",
    "SessionView",
    "build_blueprint",
    "check_inputs",
    "check_request",
    "session_view",
    "visualize",
]

#: queries whose images are read and logged together (bounds memory: one batch of JPEGs at a time)
QUERY_BATCH = 32


def check_inputs(
    grid: PlaceGrid,
    database: SessionView,
    queries: SessionView,
    results: LocalizationResults,
    detail: TrialDetail,
    thumbnail_width: int = 160,
) -> None:
    """Raise :class:`ConfigError` when ``detail`` does not belong to ``results`` or to the sessions."""
    methods = results.config.methods
    if detail.method not in methods or detail.method not in results.summary:
        raise ConfigError(f"method {detail.method!r} is not in this run; it has: {', '.join(methods)}")
    check_ranked(detail.method)
    check_trial_index(detail.trial_index, len(results.trials))
    trial = results.trials[detail.trial_index]
    if tuple(trial.cells) != tuple(detail.cells) or tuple(trial.prototypes) != tuple(detail.prototypes):
        raise ConfigError(
            f"the trial detail's cells/prototypes differ from trial {detail.trial_index} of the results "
            "(made from another run or seed?)"
        )
    if not 16 <= thumbnail_width <= 2048:
        raise ConfigError(f"thumbnail_width must be in 16..2048, got {thumbnail_width}")
    bad_cells = [c for c in detail.cells if not 0 <= c < grid.num_classes]
    if bad_cells:
        raise ConfigError(f"cells {bad_cells} are not in the {grid.cols} x {grid.rows} grid")
    n_db, n_q = len(database), len(queries)
    bad_protos = [p for p in detail.prototypes if not 0 <= p < n_db]
    if bad_protos:
        raise ConfigError(f"prototype rows {bad_protos[:5]} are not rows of the database ({n_db} rows)")
    for qd in detail.queries:
        if not 0 <= qd.query_index < n_q:
            raise ConfigError(f"query row {qd.query_index} is not a row of the queries ({n_q} rows)")
        top = np.asarray(qd.top_indices)
        if top.size and (top.min() < 0 or top.max() >= n_db):
            raise ConfigError(
                f"query row {qd.query_index}: match rows {top.tolist()} are not all in 0..{n_db - 1}"
            )
        if len(qd.top_distances) != top.size or len(qd.top_correct) != top.size:
            raise ConfigError(
                f"query row {qd.query_index}: top_indices, distances and correct differ in length"
            )


def _sink_choice(out: Path | None, spawn: bool, connect: str | None) -> None:
    if out is None and not spawn and connect is None:
        raise ConfigError("give an output path, spawn=True or connect=URL (or a path and one of them)")
    if spawn and connect is not None:
        raise ConfigError("give spawn=True or connect=URL, not both")


def check_request(
    out: Path | None,
    *,
    trial: int,
    method: str,
    config: ProtocolConfig,
    spawn: bool = False,
    connect: str | None = None,
    force: bool = False,
) -> Path | None:
    """Check a recording request before a run starts (the CLI calls this before localizing).

    Raises :class:`OutputError` when ``out`` cannot be written (or exists without ``force``) or
    is not a ``.rrd``, :class:`ConfigError` when ``method`` / ``trial`` are not in ``config``.
    Returns the checked path.
    """
    _sink_choice(out, spawn, connect)
    final: Path | None = None
    if out is not None:
        final = check_output_path(Path(out), force=force)
        if final.suffix != ".rrd":
            raise OutputError("a Rerun recording must end in .rrd", final)
    if method not in config.methods:
        raise ConfigError(f"method {method!r} is not in this run; it has: {', '.join(config.methods)}")
    check_ranked(method)
    check_trial_index(trial, config.trials)
    return final


@contextlib.contextmanager
def _sink_path(path: Path | None) -> Iterator[str | None]:
    """``path`` as text the Rerun SDK can take (it wants UTF-8).

    A folder whose name is not UTF-8 is reached through this process's open descriptor of it
    (``/proc/self/fd/N``, Linux), held open until the recording is closed; the file name itself
    is text already (see :func:`~relattr_viz.atomic.partial_path`).
    """
    if path is None:
        yield None
        return
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        if not Path("/proc/self/fd").is_dir():
            raise OutputError(
                "the Rerun SDK cannot write into a folder whose name is not UTF-8", path
            ) from None
        fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            yield f"/proc/self/fd/{fd}/{path.name}"
        finally:
            os.close(fd)
        return
    yield text


def _open_sinks(
    rr: Any, rec: Any, blueprint: Any, tmp: Path | None, spawn: bool, connect: str | None, target: str | None
) -> None:
    """A file (``rec.save``), a new viewer (``rec.spawn``), a running one (``rec.connect_grpc``),
    or a file and a viewer together (``rec.set_sinks``)."""
    try:
        if tmp is not None and not spawn and connect is None:
            rec.save(target, default_blueprint=blueprint)
        elif tmp is None and spawn:
            rec.spawn(default_blueprint=blueprint)
        elif tmp is None:
            rec.connect_grpc(connect, default_blueprint=blueprint)
        else:
            if spawn:
                rec.spawn(connect=False)
            grpc = rr.GrpcSink() if connect is None else rr.GrpcSink(connect)
            rec.set_sinks(rr.FileSink(target), grpc, default_blueprint=blueprint)
    except (RuntimeError, OSError, ValueError) as exc:
        raise OutputError(f"cannot open the recording's output: {exc}", tmp) from exc


def visualize(
    grid: PlaceGrid,
    database: SessionView,
    queries: SessionView,
    results: LocalizationResults,
    detail: TrialDetail,
    out: Path | None = None,
    *,
    spawn: bool = False,
    connect: str | None = None,
    thumbnail_width: int = 160,
    application_id: str = "relattr-viz",
    force: bool = False,
) -> Path | None:
    """Write the recording of ``detail`` (one trial, one method) to ``out``, or stream it.

    ``out`` (a ``.rrd`` path) is written whole or not at all (a temporary sibling, renamed at
    the end); ``spawn=True`` opens a local viewer, ``connect=URL`` streams to a running one
    (e.g. ``rerun+http://127.0.0.1:9876/proxy``); a path and one viewer option write the file
    and stream at once. Returns the path written, ``None`` when only streaming. Raises
    :class:`OutputError` / :class:`ConfigError` before any work when the path cannot be written
    or ``detail`` does not match ``results``.
    """
    import rerun as rr  # heavy: imported where used, so the CLI stays fast

    final = check_request(
        out,
        trial=detail.trial_index,
        method=detail.method,
        config=results.config,
        spawn=spawn,
        connect=connect,
        force=force,
    )
    check_inputs(grid, database, queries, results, detail, thumbnail_width)

    k = max([len(q.top_indices) for q in detail.queries], default=results.config.top_k)
    lat = database.lat_lon()[:, 0]
    lat = lat[np.isfinite(lat)]
    blueprint = build_blueprint(
        grid, k, tuple(results.config.methods), latitude=float(np.median(lat)) if lat.size else None
    )
    rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
    rec.set_log_time_enabled(False)  # only our own timelines: query, utime, trial
    tmp = partial_path(final) if final is not None else None
    with _sink_path(tmp) as target:
        _record(
            rr,
            rec,
            blueprint,
            (tmp, target),
            (spawn, connect),
            grid,
            database,
            queries,
            results,
            detail,
            k,
            thumbnail_width,
        )
    if final is None or tmp is None:
        return None
    if final.exists() and not force:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError("appeared while this run was writing it; not replaced", final)
    tmp.replace(final)
    return final


def _record(
    rr: Any,
    rec: Any,
    blueprint: Any,
    files: tuple[Path | None, str | None],
    viewer: tuple[bool, str | None],
    grid: PlaceGrid,
    database: SessionView,
    queries: SessionView,
    results: LocalizationResults,
    detail: TrialDetail,
    k: int,
    thumbnail_width: int,
) -> None:
    """Log everything into ``rec`` and close it; on any error the partial file is removed.

    ``files`` is (the partial file, the text path its sink writes to); ``viewer`` (spawn, connect).
    """
    tmp, target = files
    spawn, connect = viewer
    from relattr_viz.viz import static
    from relattr_viz.viz.queries import (
        Thumbnail,
        log_ap_series,
        log_query_batch,
        log_query_styles,
        make_thumbnail,
    )

    try:
        _open_sinks(rr, rec, blueprint, tmp, spawn, connect, target)
        rec.send_recording_name(f"{detail.method} · trial {detail.trial_index} · {queries.name}")
        static.log_annotations(rec, grid)
        static.log_grid(rec, grid)
        static.log_trial_cells(rec, grid, detail.cells)
        static.log_trajectories(rec, grid, database, queries)
        static.log_prototypes(rec, grid, database, detail.prototypes)
        static.log_geo_trajectories(rec, grid, database, queries)
        static.log_summary(rec, static.summary_markdown(results, detail, database, queries, grid))
        static.log_trial_maps(rec, results)
        static.log_plot_styles(rec)

        log_query_styles(rec, k)
        running = detail.running_map()
        thumbs: dict[int, Thumbnail] = {}
        for start in range(0, len(detail.queries), QUERY_BATCH):
            batch = detail.queries[start : start + QUERY_BATCH]
            q_jpegs = queries.read_jpegs([q.query_index for q in batch])
            need = sorted({int(r) for q in batch for r in q.top_indices} - thumbs.keys())
            for row, data in database.read_jpegs(need).items():
                thumbs[row] = make_thumbnail(data, thumbnail_width, f"database row {row}")
            log_query_batch(
                rec,
                grid,
                database,
                queries,
                batch,
                start,
                q_jpegs,
                thumbs,
                running[start : start + len(batch)],
                k,
            )
        log_ap_series(rec, queries, detail)
        try:
            rec.flush()
        except RuntimeError as exc:  # a viewer that cannot be reached
            raise OutputError(f"could not stream the recording to the Rerun viewer: {exc}") from exc
        rec.disconnect()  # closes the file sink: the .rrd is complete
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
        raise
