"""The recording's markdown documents: the summary (how to read it first), the per-query ranked
list, and the trial's queries sorted by AP with their timeline positions.

Distances in these documents are descriptor distances (lower = more alike), never metres.
Rerun 0.41's markdown links (``recording://entity``) select an entity but cannot move the time
cursor, so the AP table states each query's ``query`` timeline value: type it into the time
panel's field, or click the *AP per query* plot at that x.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import LocalizationResults, QueryDetail, TrialDetail, twins
from relattr_viz.positive_kinds import describe_positives, metric_positions
from relattr_viz.viz import paths
from relattr_viz.viz.compare import MethodPick
from relattr_viz.viz.session import SessionView

__all__ = [
    "HELP",
    "HELP_FIRST",
    "info_markdown",
    "log_summary",
    "log_text",
    "queries_by_ap_markdown",
    "summary_markdown",
]

#: the first line of the summary, above its table; the rest of the help is under the table
HELP_FIRST = "**Reading it.** Scrub the `query` timeline. Green = same place class (correct), red = wrong."
HELP = (
    "The row of images under the matches is every method's top match. *descr. dist.* is the "
    "**descriptor distance** (lower = more alike); *m away* how far from the query a match was "
    "taken. The query's text says why its top match won: its rank column beside the top match's "
    "and the first correct match's, and each attribute's share of the distance."
)
MAP_HELP = (
    "**Map** (metres, north up): grey cells are the place classes, the coloured ones this trial's "
    "(named below the grid, with their prototypes); white dots the prototypes P0..; lines from the "
    "query (the large dot in its class colour) to its matches, green = correct, red = wrong. "
    "The geo view is in the map's second tab."
)


def summary_markdown(
    results: LocalizationResults,
    detail: TrialDetail,
    database: SessionView,
    queries: SessionView,
    grid: PlaceGrid,
    titles: Mapping[str, str] | None = None,
    side: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``titles`` (method -> its view's title) adds a legend of the titles that are short names;
    ``side`` (the run's side information, per method) adds each method's bytes per image.

    The per-method results (one row per distinct method: see
    :mod:`relattr_viz.localization.twins`), how to read the recording, the run's configuration."""
    cfg = results.config
    trial = results.trials[detail.trial_index]
    lines = [
        HELP_FIRST,
        "",
        f"**Shown:** `{detail.method}`, trial {detail.trial_index} of {len(results.trials)} "
        f"({trial.n_database} database images, {trial.n_queries} queries, {len(detail.queries)} shown)",
    ]
    fold = _folded(results, detail.method)
    lines += _method_table(results, detail.method, fold, side)
    note = twins.fold_note(cfg.methods, results.context_aware)
    lines += ["", f"*{note[0]} {note[1]}*"] if note else []
    short = [f"{t} = {m}" for m, t in (titles or {}).items() if t != m]
    lines += ["", f"Views' short titles: {', '.join(short)}"] if short else []
    lines += _metric_table(results, detail.method, set(fold), database.positives)
    lines += ["", HELP, ""]
    lines += _run_markdown(results, detail, database, queries, grid)
    return "\n".join(lines)


def _folded(results: LocalizationResults, shown: str) -> dict[str, str]:
    """The ``-pointwise`` methods folded into their twins (:func:`~relattr_viz.localization.twins.folded`);
    the ``shown`` method is never folded: its twin is, so that the row of the name asked for stays."""
    fold = twins.folded(results.config.methods, results.context_aware)
    if shown in fold:
        fold = {**{p: t for p, t in fold.items() if p != shown}, fold[shown]: shown}
    return fold


def _method_table(
    results: LocalizationResults,
    shown: str,
    folded: Mapping[str, str],
    side: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[str]:
    """The per-method results table, one row per method that is not ``folded``, ``shown`` marked;
    with ``side``, each method's bytes per image (code + side information over the database),
    a map fit marked † (fit on the evaluated database: an upper reference)."""
    cfg = results.config
    per_image = side is not None and all(m in side for m in results.summary)
    lines = [
        "",
        "| method | bytes/descr. |" + (" B/img |" if per_image else "")
        + " mAP (mean ± std over trials) | chance | R@1 | R@5 |",
        "|---|---:|" + ("---:|" if per_image else "") + "---:|---:|---:|---:|",
    ]  # fmt: skip
    marked = False
    for m in cfg.methods:
        s = results.summary.get(m)
        if s is None or m in folded:
            continue
        label = twins.label(m, cfg.methods, results.context_aware)
        name = f"**{label}** ◀" if m == shown else label
        extra = ""
        if per_image and side is not None:
            ref = bool(side[m].get("transductive"))
            marked |= ref
            name += " †" if ref else ""
            extra = f" {float(side[m]['bytes_per_image']):,.1f} |"
        lines.append(
            f"| {name} | {s['bytes_per_descriptor']:.0f} |{extra} {s['map_mean']:.3f} ± {s['map_std']:.3f} | "
            f"{s['chance_mean']:.3f} | {s['recall_at_1']:.3f} | {s['recall_at_5']:.3f} |"
        )
    if marked:
        lines += ["", "*† fit on the evaluated database (transductive): an upper reference, not a result.*"]
    return lines


def _run_markdown(
    results: LocalizationResults,
    detail: TrialDetail,
    database: SessionView,
    queries: SessionView,
    grid: PlaceGrid,
) -> list[str]:
    """The run's sessions and configuration, the trial's cells, and how to read the map."""
    cfg = results.config
    return [
        f"Means over {len(results.trials)} trials · **database** {database.name} ({len(database)} images) · "
        f"**queries** {queries.name} ({len(queries)} images)",
        "",
        "| trials | classes | prototypes | seed | top-k | grid | context-aware |",
        "|---|---|---|---|---|---|---|",
        f"| {cfg.trials} | {cfg.classes} | {cfg.prototypes} | {cfg.seed} | {cfg.top_k} | "
        f"{grid.cols} x {grid.rows} | {'yes' if results.context_aware else 'no'} |",
        "",
        f"Trial cells: {', '.join(grid.label(c) for c in detail.cells)} · dropped outside the grid: "
        f"{results.dropped_database} database, {results.dropped_queries} query images · "
        f"{len(results.eligible_cells)} eligible cells. The `trial` timeline holds the per-trial mAP "
        "series of every method, also drawn as the static *mAP per trial* chart.",
        "",
        MAP_HELP,
    ]


def _fmt(value: float, spec: str) -> str:
    return "-" if value != value else format(value, spec)  # NaN: not defined in any trial


def _metric_table(results: LocalizationResults, shown: str, folded: set[str], positives: str) -> list[str]:
    """The metric-space figures per method (means over trials), when the run has them; no metres
    where the positions are made up (``positives`` other than ``radius``)."""
    rows = [(m, s) for m, s in results.summary.items() if "metric_recall_at_1" in s and m not in folded]
    if not rows:
        return []
    radius = results.config.positive_radius
    metres = metric_positions(positives)
    what = (
        f"correct within {radius:g} m of the query; errors in metres"
        if metres
        else f"{describe_positives(positives, radius)}; the positions are made up, so no errors in metres"
    )
    lines = [
        "",
        f"**Metric space** ({what}):",
        "",
        "| method | R@1 | R@5 | R@10 | R@20 | median error | p90 error | AUC-PR | R@100%P |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m, s in rows:
        name = f"**{m}** ◀" if m == shown else m
        cells = [_fmt(s[f"metric_recall_at_{k}"], ".3f") for k in (1, 5, 10, 20)]
        cells += (
            [_fmt(s["error_median_m"], ".1f"), _fmt(s["error_p90_m"], ".1f")] if metres else ["n/a", "n/a"]
        )
        cells += [_fmt(s["auc_pr"], ".3f"), _fmt(s["recall_at_100_precision"], ".3f")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _cell(name: str) -> str:
    """A file name as a markdown table cell: in a code span, pipes and backticks made harmless."""
    return "`" + name.replace("`", "'").replace("|", "¦") + "`"


def info_markdown(
    grid: PlaceGrid,
    database: SessionView,
    qd: QueryDetail,
    pos: int,
    running: float,
    method: str,
    *,
    why: str = "",
    away: Sequence[float] | None = None,
) -> str:
    """The query, ``why`` (see :func:`relattr_viz.viz.why.why_markdown`), and the shown method's
    ranked list (rank, database row, class, descriptor distance, and ``away``: metres from the query)."""
    lines = [
        f"**Query {pos}** (row {qd.query_index}) · **{grid.label(qd.query_class)}** · "
        f"`{method}` AP **{qd.average_precision:.3f}** · mAP so far {running:.3f}",
        "",
    ]
    if why:
        lines += [why, ""]
    metres_col = away is not None and len(away) == len(qd.top_indices)
    lines += [
        "| rank | db row | image | class | descriptor distance | " + ("metres | |" if metres_col else "|"),
        "|---:|---:|---|---|---:|" + ("---:|---|" if metres_col else "---|"),
    ]
    for r, (row, dist, ok) in enumerate(
        zip(qd.top_indices, qd.top_distances, qd.top_correct, strict=True), 1
    ):
        c = grid.label(int(database.class_id[int(row)]))
        image = _cell(database.frame_name(int(row)))
        m = f" {float(away[r - 1]):.0f} |" if metres_col and away is not None else ""
        lines.append(
            f"| {r} | {int(row)} | {image} | {c} | {float(dist):.4g} |{m} {'correct' if ok else 'wrong'} |"
        )
    return "\n".join(lines)


def queries_by_ap_markdown(
    grid: PlaceGrid, queries: SessionView, detail: TrialDetail, pick: MethodPick | None = None
) -> str:
    """The trial's queries, worst AP first, each with its ``query`` timeline value and capture time.

    ``pick`` (the shown method's) adds the rank of each query's first correct match.
    """
    ap = np.array([q.average_precision for q in detail.queries], dtype=np.float64)
    order = np.argsort(ap, kind="stable")
    lines = [
        f"**{len(order)} queries of trial {detail.trial_index} by `{detail.method}` AP, worst first.** "
        "Jump to one: type its `query` value into the time panel's field (bottom right), or click the "
        "*AP per query* plot there.",
        "",
        "| AP | query | image | row | class | time (UTC) | top match | 1st correct |",
        "|---:|---:|---|---:|---|---|---|---:|",
    ]
    for pos in order:
        q = detail.queries[int(pos)]
        stamp = str(np.datetime64(int(queries.utime[q.query_index]), "us").astype("datetime64[ms]"))[11:]
        top = "–"
        first = "–"
        if len(q.top_correct):
            top = "correct" if bool(q.top_correct[0]) else "wrong"
        if pick is not None and int(pick.first_ranks[pos]) > 0:
            first = f"#{int(pick.first_ranks[pos])}"
        lines.append(
            f"| {q.average_precision:.3f} | **{int(pos)}** | {_cell(queries.frame_name(q.query_index))} | "
            f"{q.query_index} | {grid.label(q.query_class)} | "
            f"{stamp} | {top} | {first} |"
        )
    return "\n".join(lines)


def log_text(rec: rr.RecordingStream, entity: str, markdown: str) -> None:
    """A static markdown document (the summary, the AP table)."""
    rec.log(entity, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def log_summary(rec: rr.RecordingStream, markdown: str) -> None:
    """The markdown summary as a static text document."""
    log_text(rec, paths.SUMMARY, markdown)
