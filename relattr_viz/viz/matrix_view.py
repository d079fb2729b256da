"""The long-term matrix as a Rerun recording, and its per-method trend with the time gap.

One 2D view per method shows the matrix as a heatmap image (row = database session, column =
query session, one pixel per cell, viridis from mAP 0 to 1; grey where a pair was not run or
failed), each cell labelled with its mAP and the sessions named along the edges. A time-series
view plots every cell's mAP against the time gap between its two sessions (the ``gap_days``
timeline, a duration in days; only pairs whose sessions have real times), one series and one
colour per method, and a markdown table names the sessions by key and lists mAP ± std and
chance. The slope of mAP against the gap is fitted only where the times are real and the gaps span
``MIN_SLOPE_SPAN_DAYS`` or more (else a note says why not).

Entities: ``matrix/<method>/heatmap`` (image), ``matrix/<method>/values`` and
``matrix/<method>/sessions`` (labels), ``gap/<method>`` (scalars on ``gap_days``), ``summary``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.runs.matrix import MatrixRun, short_reason
from relattr_viz.viz.sinks import check_rrd_path, new_recording, publish
from relattr_viz.viz.static import method_colors  # one palette for every recording's methods

__all__ = [
    "MIN_SLOPE_SPAN_DAYS",
    "MethodTrend",
    "column_key",
    "heatmap_rgb",
    "matrix_blueprint",
    "method_trends",
    "record_matrix",
    "session_labels",
    "shown_methods",
    "slope_notes",
]

GAP_TIMELINE = "gap_days"
_NO_VALUE = (70, 70, 76)
# viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table), interpolated linearly between
_VIRIDIS = np.array(
    [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], dtype=np.float64
)


#: the time-gap slope is fitted only to gaps that span at least this many days
MIN_SLOPE_SPAN_DAYS = 3.0


@dataclass(frozen=True)
class MethodTrend:
    """One method over the matrix: mean, min and max cell mAP, mean chance, and the least-squares
    slope of mAP against the absolute time gap (per 100 days), fitted only where the sessions'
    times are real and the gaps span at least ``MIN_SLOPE_SPAN_DAYS``: else None, and
    ``slope_note`` says why."""

    method: str
    cells: int
    mean: float
    low: float
    high: float
    chance: float
    slope_per_100_days: float | None
    slope_note: str = ""


def _slope(
    gaps: npt.NDArray[np.float64], maps: npt.NDArray[np.float64], made_up: bool
) -> tuple[float | None, str]:
    """The slope per 100 days of ``maps`` against ``gaps`` (NaN: unknown), or None and why."""
    known = np.isfinite(gaps)
    g, y = gaps[known], maps[known]
    if g.size == 0:
        return None, "no slope: the session times are made up" if made_up else "no slope: no session times"
    span = float(g.max() - g.min())
    if np.unique(g).size < 2 or span < MIN_SLOPE_SPAN_DAYS:
        return (
            None,
            f"no slope: the time gaps span {span:.1f} days (a slope needs {MIN_SLOPE_SPAN_DAYS:g} or more)",
        )
    return float(np.polyfit(g, y, 1)[0] * 100.0), ""


def _values(run: MatrixRun, method: str, key: str = "map_mean") -> npt.NDArray[np.float64]:
    n = len(run.sessions)
    out = np.full((n, n), np.nan)
    for c in run.cells:
        if c.result is not None and method in c.result["summary"]:
            out[c.database, c.queries] = float(c.result["summary"][method][key])
    return out


def shown_methods(run: MatrixRun) -> list[str]:
    """The run's methods that some cell's summary holds (a folded ``-pointwise`` twin is in none)."""
    held = {m for c in run.cells if c.result is not None for m in c.result["summary"]}
    return [m for m in run.config.methods if m in held]


def method_trends(run: MatrixRun) -> list[MethodTrend]:
    """Per method, how its mAP holds up over the matrix (see :class:`MethodTrend`)."""
    trends = []
    for m in run.config.methods:
        maps, chances, gaps = [], [], []
        for c in run.cells:
            if c.result is None or m not in c.result["summary"]:
                continue
            s = c.result["summary"][m]
            maps.append(float(s["map_mean"]))
            chances.append(float(s["chance_mean"]))
            gap = run.gap_days(c)
            gaps.append(np.nan if gap is None else abs(gap))
        if not maps:
            continue
        g, y = np.asarray(gaps, dtype=np.float64), np.asarray(maps, dtype=np.float64)
        slope, note = _slope(g, y, any(e.made_up_time for e in run.sessions))
        trends.append(
            MethodTrend(
                m,
                len(maps),
                float(y.mean()),
                float(y.min()),
                float(y.max()),
                float(np.mean(chances)),
                slope,
                note,
            )
        )
    return trends


def heatmap_rgb(values: npt.NDArray[np.float64]) -> npt.NDArray[np.uint8]:
    """``(rows, cols)`` mAP in [0, 1] (NaN: no value) as viridis RGB, one pixel per cell."""
    v = np.clip(np.nan_to_num(values, nan=0.0), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    lo = np.minimum(np.floor(v).astype(np.int64), len(_VIRIDIS) - 2)
    frac = (v - lo)[..., None]
    rgb = _VIRIDIS[lo] * (1.0 - frac) + _VIRIDIS[lo + 1] * frac
    rgb[np.isnan(values)] = _NO_VALUE
    out: npt.NDArray[np.uint8] = np.round(rgb).astype(np.uint8)
    return out


def session_labels(names: Sequence[str], width: int = 18) -> list[str]:
    """Short names that tell the sessions apart: path-like names lose the folders that every one
    of them has (``essex3in1/images/test/database`` and ``sped/images/test/queries`` read
    ``essex3in1/database`` and ``sped/queries``); each is cut to ``width``."""
    parts = [n.split("/") for n in names]
    if len(parts) > 1:
        common = set(parts[0]).intersection(*parts[1:])
        kept = [[c for c in p if c not in common] for p in parts]
        if all(kept) and len({"/".join(k) for k in kept}) == len(kept):
            parts = kept
    out = ["/".join(p) for p in parts]
    return [n if len(n) <= width else n[: width - 1] + "…" for n in out]


def column_key(i: int) -> str:
    """The letter that names column ``i`` (A..Z, then AA, AB, ...)."""
    key = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        key = chr(ord("A") + r) + key
    return key


#: how far a heatmap's value label's anchor sits above its cell's centre, in cells (the viewer
#: draws a point's label below the point)
_LABEL_LIFT = 0.22
#: where the row names are centred, left of the heatmap (in cells)
_NAME_X = -1.9


def matrix_blueprint(methods: Sequence[str], n: int, gaps: tuple[float, float] | None = (0.0, 1.0)) -> Any:
    """Heatmaps in a grid on the left; the trend plot (x framed on ``gaps`` in days, with room
    for the legend on the right; ``None``: no real gaps, no plot) and the table on the right."""
    import rerun as rr
    import rerun.blueprint as rrb

    bounds = rrb.VisualBounds2D(x_range=(_NAME_X - 1.9, n + 0.2), y_range=(-1.0, n + 0.2))
    heatmaps = [
        rrb.Spatial2DView(
            origin=f"matrix/{m}", name=f"{m} mAP", visual_bounds=bounds, background=(24, 24, 28)
        )
        for m in methods
    ]
    table = rrb.TextDocumentView(origin="summary", name="Matrix: sessions, methods, pairs")
    right: list[Any] = [table]
    if gaps is not None:
        # empty room right of the largest gap for the legend, so that it covers no point
        span = max(gaps[1] - gaps[0], 1.0)
        day = 86_400.0
        x_range = rr.encodings.TimeRange(
            start=rr.encodings.TimeRangeBoundary.absolute(seconds=(gaps[0] - 0.05 * span) * day),
            end=rr.encodings.TimeRangeBoundary.absolute(seconds=(gaps[1] + 0.45 * span) * day),
        )
        plot = rrb.TimeSeriesView(
            origin="gap",
            name="mAP against the time gap between the sessions",
            axis_x=rrb.archetypes.TimeAxis(view_range=x_range),
            axis_y=rrb.ScalarAxis(range=(0.0, 1.0)),
            plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
        )
        right = [plot, table]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Grid(*heatmaps, grid_columns=min(3, max(1, len(heatmaps)))),
            rrb.Vertical(*right, row_shares=[3, 2] if len(right) == 2 else [1]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=GAP_TIMELINE, state="collapsed", play_state="paused"),
        auto_views=False,
    )


def slope_notes(trends: Sequence[MethodTrend]) -> list[str]:
    """The distinct reasons why a slope was not fitted."""
    return list(dict.fromkeys(t.slope_note for t in trends if t.slope_note))


def _summary_markdown(run: MatrixRun) -> str:
    names = [s.session for s in run.sessions]
    cfg = run.config
    methods = shown_methods(run)
    trends = method_trends(run)
    lines = [
        f"**{len(run.cells) - len(run.failed)} of {len(run.cells)} pairs**, {len(names)} sessions · "
        f"{cfg.trials} trials, {cfg.classes} classes, N = {cfg.prototypes}, seed {cfg.seed}. "
        "Heatmaps: rows = database session, columns = query session.",
        "",
        "| key | session | starts (UTC) |",
        "|---|---|---|",
    ]
    for i, e in enumerate(run.sessions):
        when = e.start_utc or "?"
        if e.made_up_time:
            when = f"{when} (made up)"
        lines.append(f"| **{column_key(i)}** | {e.session} | {when} |")
    lines += [
        "",
        "| method | mean mAP | min | max | chance | per 100 days |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t in trends:
        slope = "–" if t.slope_per_100_days is None else f"{t.slope_per_100_days:+.3f}"
        lines.append(f"| {t.method} | {t.mean:.3f} | {t.low:.3f} | {t.high:.3f} | {t.chance:.3f} | {slope} |")
    lines += [f"\n*{n}*" for n in slope_notes(trends)]
    lines += [
        "",
        "Each pair's mAP (database → queries; ± std over trials in matrix.json):",
        "",
        "| pair | gap (days) | " + " | ".join(methods) + " |",
        "|---|---:|" + "---:|" * len(methods),
    ]
    failures = []
    for c in run.cells:
        gap = run.gap_days(c)
        gap_text = "–" if gap is None else f"{gap:+.1f}"
        pair = f"{column_key(c.database)} → {column_key(c.queries)}"
        if c.result is None:
            lines.append(f"| {pair} | {gap_text} | failed |" + " |" * max(0, len(methods) - 1))
            failures.append(f"- {pair}: {short_reason(c.error or '')}")
            continue
        s = c.result["summary"]
        vals = " | ".join(f"{s[m]['map_mean']:.3f}" if m in s else "" for m in methods)
        lines.append(f"| {pair} | {gap_text} | {vals} |")
    if failures:
        lines += ["", f"**{len(failures)} failed:**", "", *failures]
    return "\n".join(lines)


def _log_heatmap(rec: Any, run: MatrixRun, method: str, labels: Sequence[str]) -> None:
    import rerun as rr

    n = len(run.sessions)
    keys = [column_key(i) for i in range(n)]
    centres = np.arange(n, dtype=np.float32) + 0.5
    values = _values(run, method)
    base = f"matrix/{method}"
    rec.log(f"{base}/heatmap", rr.Image(heatmap_rgb(values), draw_order=0.0), static=True)
    rows, cols = np.nonzero(np.isfinite(values))
    if rows.size:
        rec.log(
            f"{base}/values",
            rr.Points2D(
                np.stack([cols + 0.5, rows + 0.5 - _LABEL_LIFT], axis=1).astype(np.float32),
                radii=0.0,
                labels=[f"{values[r, c]:.2f}" for r, c in zip(rows, cols, strict=True)],
                colors=(255, 255, 255, 255),
                show_labels=True,
                draw_order=2.0,
            ),
            static=True,
        )
    # database sessions down the left edge (short name and key), query sessions along the top
    # (their keys: the names would overlap); the summary gives each key's full name
    anchors = np.concatenate(
        [
            np.stack([np.full(n, _NAME_X), centres - _LABEL_LIFT], axis=1),
            np.stack([centres, np.full(n, -0.5 - _LABEL_LIFT)], axis=1),
        ]
    ).astype(np.float32)
    rec.log(
        f"{base}/sessions",
        rr.Points2D(
            anchors,
            radii=0.0,
            labels=[*(f"{k} {lb}" for k, lb in zip(keys, labels, strict=True)), *keys],
            colors=(200, 200, 200, 255),
            show_labels=True,
            draw_order=2.0,
        ),
        static=True,
    )


def _log(rec: Any, run: MatrixRun) -> None:
    import rerun as rr

    methods = shown_methods(run)
    colors = method_colors(methods)
    labels = session_labels([s.session for s in run.sessions])
    for m in methods:
        _log_heatmap(rec, run, m, labels)
        gaps, maps = [], []
        for c in run.cells:
            gap = run.gap_days(c)
            if c.result is not None and gap is not None and m in c.result["summary"]:
                gaps.append(abs(gap))
                maps.append(float(c.result["summary"][m]["map_mean"]))
        if gaps:
            order = np.argsort(gaps, kind="stable")
            rec.log(f"gap/{m}", rr.SeriesPoints(names=m, colors=colors[m], marker_sizes=4.0), static=True)
            rec.send_columns(
                f"gap/{m}",
                indexes=[
                    rr.TimeColumn(GAP_TIMELINE, duration=np.asarray(gaps, dtype=np.float64)[order] * 86_400.0)
                ],
                columns=rr.Scalars.columns(scalars=np.asarray(maps, dtype=np.float64)[order]),
            )
    rec.log("summary", rr.TextDocument(_summary_markdown(run), media_type=rr.MediaType.MARKDOWN), static=True)


def record_matrix(
    run: MatrixRun, out: Path, *, force: bool = False, application_id: str = "relattr-viz"
) -> Path:
    """Write the recording of ``run`` to ``out`` (a ``.rrd``), whole or not at all."""
    final = check_rrd_path(out, force=force)
    gaps = [abs(g) for c in run.cells if c.result is not None and (g := run.gap_days(c)) is not None]
    blueprint = matrix_blueprint(
        shown_methods(run), len(run.sessions), (min(gaps), max(gaps)) if gaps else None
    )
    rec = new_recording(application_id)
    with publish(rec, blueprint, final, force=force):
        rec.send_recording_name(f"long-term matrix · {len(run.sessions)} sessions")
        _log(rec, run)
    return final
