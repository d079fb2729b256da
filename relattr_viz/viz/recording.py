"""Rerun recordings of a localization run: every query, where it was taken, what was retrieved, and why.

:func:`visualize` writes one ``.rrd`` (or streams to a viewer) for one trial and one method of
a :class:`~relattr_viz.localization.LocalizationResults`, from the
:class:`~relattr_viz.localization.TrialDetail` that :func:`~relattr_viz.localization.explain_trial`
made, and optionally an :class:`~relattr_viz.viz.compare.Explanation` (every method's pick, the
rank matrix's row names, PR curves; :func:`relattr_viz.viz.explain.explain_run` makes one). Static:
the place grid with the trial's cells coloured and named, both trajectories (metres and lat/lon),
the prototypes, the summary (how to read it first), the trial's queries sorted by AP, the per-trial
mAP of every method and the PR curves when given. Per query (``query`` timeline = position in the
trial, and ``utime`` = the query's capture time): its image, its position and class, the top-k
matches as thumbnails with lines to them (green correct, red wrong; captions beside or under the
image, with the descriptor distance and the metres from the query), the first correct match,
every distinct method's top match with the rank of its first correct match (a ``-pointwise``
method that equals its twin is folded into it, :mod:`relattr_viz.localization.twins`), why the
top match won (the query's rank column beside the top match's and the first correct one's, and
each attribute's share of the distance, :mod:`relattr_viz.viz.why`), the labelled rank matrix,
its AP and the running mAP. The entity tree is documented in :mod:`relattr_viz.viz.paths`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.errors import ConfigError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    LocalizationResults,
    ProtocolConfig,
    QueryDetail,
    TrialDetail,
    check_trial_index,
)
from relattr_viz.localization.methods import check_ranked
from relattr_viz.viz import paths
from relattr_viz.viz.blueprint import build_blueprint, method_titles
from relattr_viz.viz.compare import Explanation, MethodPick
from relattr_viz.viz.session import SessionView
from relattr_viz.viz.sinks import check_rrd_path, check_sinks, new_recording, publish

if TYPE_CHECKING:
    from relattr_viz.viz.wholedb import WholeDatabaseView

__all__ = ["check_inputs", "check_request", "visualize"]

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
    check_sinks(out, spawn, connect)
    final = check_rrd_path(out, force=force) if out is not None else None
    if method not in config.methods:
        raise ConfigError(f"method {method!r} is not in this run; it has: {', '.join(config.methods)}")
    check_ranked(method)
    check_trial_index(trial, config.trials)
    return final


def _blueprint(
    grid: PlaceGrid,
    database: SessionView,
    results: LocalizationResults,
    detail: TrialDetail,
    explanation: Explanation,
    k: int,
    whole: WholeDatabaseView | None = None,
) -> Any:
    from relattr_viz.viz import wholedb

    lat = database.lat_lon()[:, 0]
    lat = lat[np.isfinite(lat)]
    shape = np.asarray(detail.queries[0].rank_matrix).shape if detail.queries else None
    return build_blueprint(
        grid,
        k,
        tuple(results.config.methods),
        latitude=float(np.median(lat)) if lat.size else None,
        compared=[p.method for p in explanation.picks],
        rank_shape=(int(shape[0]), int(shape[1])) if shape is not None and len(shape) == 2 else None,
        pr_curve=bool(explanation.pr_curves),
        trial_classes=len(detail.cells),
        whole_database=wholedb.views(wholedb.bounds_of(database)) if whole is not None else (),
    )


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
    explanation: Explanation | None = None,
    whole_database: WholeDatabaseView | None = None,
    side_information: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path | None:
    """Write the recording of ``detail`` (one trial, one method) to ``out``, or stream it.

    ``whole_database`` adds the whole-database protocol's views (:mod:`relattr_viz.viz.wholedb`);
    ``side_information`` (the run's, per method) adds each method's bytes per image to the summary.

    ``explanation`` adds every method's top match side by side, the rank matrix's row names and
    the PR curves (see :class:`~relattr_viz.viz.compare.Explanation`); without it the shown
    method's first correct match is looked up in its top-k list only.

    ``out`` (a ``.rrd`` path) is written whole or not at all (a temporary sibling, renamed at
    the end); ``spawn=True`` opens a local viewer, ``connect=URL`` streams to a running one
    (e.g. ``rerun+http://127.0.0.1:9876/proxy``); a path and one viewer option write the file
    and stream at once. Returns the path written, ``None`` when only streaming. Raises
    :class:`OutputError` / :class:`ConfigError` before any work when the path cannot be written
    or ``detail`` does not match ``results``.
    """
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
    explanation = explanation or Explanation()
    explanation.check(detail)

    k = max([len(q.top_indices) for q in detail.queries], default=results.config.top_k)
    blueprint = _blueprint(grid, database, results, detail, explanation, k, whole_database)
    rec = new_recording(application_id)  # only our own timelines: query, utime, trial
    scene = _Scene(grid, database, queries, results, detail, explanation, k, thumbnail_width)
    scene = replace(scene, whole_database=whole_database, side_information=side_information)
    with publish(rec, blueprint, final, spawn=spawn, connect=connect, force=force):
        _log_static(rec, scene)
        _log_queries(rec, scene)
    return final


@dataclass(frozen=True)
class _Scene:
    """Everything one recording logs."""

    grid: PlaceGrid
    database: SessionView
    queries: SessionView
    results: LocalizationResults
    detail: TrialDetail
    explanation: Explanation
    k: int
    thumbnail_width: int
    whole_database: WholeDatabaseView | None = None
    side_information: Mapping[str, Mapping[str, Any]] | None = None

    @property
    def shown_pick(self) -> MethodPick:
        """The shown method's pick: from the explanation (whole ranking), else from its top-k."""
        return self.explanation.pick(self.detail.method) or MethodPick.from_detail(self.detail)


def _log_static(rec: Any, s: _Scene) -> None:
    """The data logged once: map, trajectories, documents, charts, the rank matrix's layout."""
    from relattr_viz.viz import charts, static, text
    from relattr_viz.viz.rankmatrix import log_rank_matrix_layout

    grid, detail = s.grid, s.detail
    rec.send_recording_name(f"{detail.method} · trial {detail.trial_index} · {s.queries.name}")
    static.log_annotations(rec, grid)
    static.log_grid(rec, grid)
    static.log_trial_cells(rec, grid, detail.cells)
    static.log_trial_legend(rec, grid, s.database, detail.cells, detail.prototypes)
    db_colors = static.trial_colors(grid, s.database.class_id, detail.cells)
    static.log_trajectories(rec, s.database, s.queries, db_colors)
    static.log_prototypes(rec, grid, s.database, detail.prototypes)
    static.log_geo_trajectories(rec, s.database, s.queries, db_colors)
    titles = method_titles([p.method for p in s.explanation.picks])
    side = s.side_information
    summary = text.summary_markdown(s.results, detail, s.database, s.queries, grid, titles, side)
    text.log_summary(rec, summary)
    text.log_text(
        rec, paths.QUERIES_BY_AP, text.queries_by_ap_markdown(grid, s.queries, detail, s.shown_pick)
    )
    charts.log_trial_maps(rec, s.results)
    if s.explanation.pr_curves:
        charts.log_pr_curves(rec, s.explanation.pr_curves, s.results.config.methods)
    static.log_plot_styles(rec)
    if detail.queries:
        m, cols = np.asarray(detail.queries[0].rank_matrix).shape
        log_rank_matrix_layout(rec, int(m), int(cols), s.explanation.row_names)
    if s.whole_database is not None:
        from relattr_viz.viz.wholedb import log_whole_database_static

        log_whole_database_static(rec, s.whole_database, s.database)


def _log_queries(rec: Any, s: _Scene) -> None:
    """Every query of the trial, ``QUERY_BATCH`` at a time (one batch of JPEGs in memory)."""
    from relattr_viz.viz.columns import Thumbnail, make_thumbnail
    from relattr_viz.viz.compare import log_first_correct, log_method_picks
    from relattr_viz.viz.queries import QueryBatch, log_ap_series, log_query_batch, log_query_styles
    from relattr_viz.viz.rankmatrix import log_rank_matrices

    picks, shown = s.explanation.picks, s.shown_pick
    log_query_styles(rec, s.k, [p.method for p in picks])
    running = s.detail.running_map()
    thumbs: dict[int, Thumbnail] = {}
    small: dict[int, Thumbnail] = {}  # the methods' row: narrow views, smaller images
    small_width = max(16, s.thumbnail_width * 3 // 5)
    for start in range(0, len(s.detail.queries), QUERY_BATCH):
        qb = QueryBatch.of(s.detail.queries[start : start + QUERY_BATCH], start, s.queries, running[start:])
        q_jpegs = s.queries.read_jpegs(qb.rows.tolist())
        tops = s.explanation.top_rows(qb.span)
        need = {int(r) for q in qb.details for r in q.top_indices} | tops
        need |= {int(r) for r in shown.first_rows[qb.span] if r >= 0}
        for row, data in s.database.read_jpegs(sorted(need - thumbs.keys())).items():
            thumbs[row] = make_thumbnail(data, s.thumbnail_width, f"database row {row}")
        for row in tops - small.keys():
            small[row] = make_thumbnail(thumbs[row].jpeg, small_width, f"database row {row}")
        sessions = (s.database, s.queries)
        whys = _whys(s, qb.details, qb.span)
        log_query_batch(rec, s.grid, sessions, qb, q_jpegs, thumbs, s.k, s.detail.method, whys)
        log_first_correct(rec, s.grid, sessions, shown, qb.span, qb.times, thumbs)
        log_method_picks(rec, picks, qb.span, qb.times, small, sessions, s.explanation.labels)
        log_rank_matrices(rec, qb.details, qb.times)
    log_ap_series(rec, s.queries, s.detail)
    if s.whole_database is not None:
        from relattr_viz.viz.wholedb import log_whole_database_queries

        every = QueryBatch.of(s.detail.queries, 0, s.queries, running)
        log_whole_database_queries(rec, s.whole_database, s.database, s.queries, every.times)


def _whys(s: _Scene, details: Sequence[QueryDetail], span: slice) -> list[str]:
    """For each query of a batch: why its top match won, against its first correct match (the
    query's rank column beside theirs, each attribute's share of the distance); none without
    the database's rank matrices."""
    from relattr_viz.localization import Kind, method_spec
    from relattr_viz.viz.columns import metres_apart
    from relattr_viz.viz.why import Side, why_markdown

    ranks = s.explanation.match_ranks
    if ranks is None:
        return []
    kind = method_spec(s.detail.method).kind
    note = "" if kind in (Kind.BRS, Kind.RRS) else f"; `{s.detail.method}` ranks by its own distance"
    shown = s.shown_pick
    firsts = shown.first_rows[span]
    out: list[str] = []
    for qd, first, first_rank in zip(details, firsts, shown.first_ranks[span], strict=True):
        rows = [int(qd.top_indices[0])] if len(qd.top_indices) else []
        tags = [(1, bool(qd.top_correct[0]))] if rows else []
        if rows and not tags[0][1] and first >= 0:
            rows.append(int(first))
            tags.append((int(first_rank), True))
        away = metres_apart(s.database, s.queries, rows, [qd.query_index] * len(rows))
        sides = []
        for row, (rank, ok), m in zip(rows, tags, away, strict=True):
            mat = ranks.of(row)
            if mat is None:
                break
            cls = s.grid.label(int(s.database.class_id[row]))
            sides.append(Side(rank, cls, float(m), ok, mat))
        if not sides or np.asarray(qd.rank_matrix).shape != sides[0].ranks.shape:
            out.append("")
            continue
        out.append(why_markdown(qd.rank_matrix, sides, ranks.kind, s.explanation.row_names, note))
    return out
