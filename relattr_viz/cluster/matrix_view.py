"""The long-term matrix as a Rerun recording, and its per-method trend with the time gap.

One 2D view per method shows the matrix as a heatmap image (row = database session, column =
query session, one pixel per cell, viridis from mAP 0 to 1; grey where a pair was not run or
failed), each cell labelled with its mAP and the sessions named along the edges. A time-series
view plots every cell's mAP against the time gap between its two sessions (the ``gap_days``
timeline, in whole days), one series per method, and a markdown table lists mAP ± std and chance.

Entities: ``matrix/<method>/heatmap`` (image), ``matrix/<method>/values`` and
``matrix/<method>/sessions`` (labels), ``gap/<method>`` (scalars on ``gap_days``), ``summary``.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import check_output_path, partial_path
from relattr_viz.cluster.matrix import MatrixRun
from relattr_viz.errors import OutputError

__all__ = ["MethodTrend", "column_key", "heatmap_rgb", "matrix_blueprint", "method_trends", "record_matrix"]

GAP_TIMELINE = "gap_days"
_NO_VALUE = (70, 70, 76)
# viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table), interpolated linearly between
_VIRIDIS = np.array(
    [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], dtype=np.float64
)


@dataclass(frozen=True)
class MethodTrend:
    """One method over the matrix: mean, min and max cell mAP, mean chance, and the least-squares
    slope of mAP against the absolute time gap (per 100 days; None with fewer than two gaps)."""

    method: str
    cells: int
    mean: float
    low: float
    high: float
    chance: float
    slope_per_100_days: float | None


def _values(run: MatrixRun, method: str, key: str = "map_mean") -> npt.NDArray[np.float64]:
    n = len(run.sessions)
    out = np.full((n, n), np.nan)
    for c in run.cells:
        if c.result is not None and method in c.result["summary"]:
            out[c.database, c.queries] = float(c.result["summary"][method][key])
    return out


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
        g, y = np.asarray(gaps), np.asarray(maps)
        known = np.isfinite(g)
        slope = None
        if np.unique(g[known]).size >= 2:
            slope = float(np.polyfit(g[known], y[known], 1)[0] * 100.0)
        trends.append(
            MethodTrend(
                m, len(maps), float(y.mean()), float(y.min()), float(y.max()), float(np.mean(chances)), slope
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


def _short(name: str, width: int = 14) -> str:
    return name if len(name) <= width else "…" + name[-(width - 1) :]


def column_key(i: int) -> str:
    """The letter that names column ``i`` (A..Z, then AA, AB, ...)."""
    key = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        key = chr(ord("A") + r) + key
    return key


def matrix_blueprint(methods: Sequence[str], n: int, gaps: tuple[int, int] = (0, 1)) -> Any:
    """Heatmaps in a grid on the left; the trend plot (x framed on ``gaps``, whole days, with room
    for the legend on the right) and the table on the right."""
    import rerun as rr
    import rerun.blueprint as rrb

    bounds = rrb.VisualBounds2D(x_range=(-3.4, n + 0.2), y_range=(-1.0, n + 0.2))
    # empty room right of the largest gap for the legend, so that it covers no point
    span = gaps[1] - gaps[0]
    x_range = rr.encodings.TimeRange(
        start=rr.encodings.TimeRangeBoundary.absolute(seq=gaps[0] - max(1, round(0.05 * span))),
        end=rr.encodings.TimeRangeBoundary.absolute(seq=gaps[1] + max(2, round(0.45 * span))),
    )
    heatmaps = [
        rrb.Spatial2DView(
            origin=f"matrix/{m}",
            name=f"{m} mAP",
            visual_bounds=bounds,
            background=(24, 24, 28),
        )
        for m in methods
    ]
    plot = rrb.TimeSeriesView(
        origin="gap",
        name="mAP against the time gap between the sessions (days)",
        axis_x=rrb.archetypes.TimeAxis(view_range=x_range),
        axis_y=rrb.ScalarAxis(range=(0.0, 1.0)),
        plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
    )
    table = rrb.TextDocumentView(origin="summary", name="Matrix")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Grid(*heatmaps, grid_columns=min(4, max(1, len(heatmaps)))),
            rrb.Vertical(plot, table, row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=GAP_TIMELINE, state="collapsed", play_state="paused"),
        auto_views=False,
    )


def _summary_markdown(run: MatrixRun) -> str:
    names = [s.session for s in run.sessions]
    cfg = run.config
    lines = [
        f"**{len(run.cells) - len(run.failed)} of {len(run.cells)} pairs**, {len(names)} sessions · "
        f"{cfg.trials} trials, {cfg.classes} classes, N = {cfg.prototypes}, seed {cfg.seed}",
        "",
        "| method | mean mAP | min | max | chance | per 100 days |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t in method_trends(run):
        slope = "" if t.slope_per_100_days is None else f"{t.slope_per_100_days:+.3f}"
        lines.append(f"| {t.method} | {t.mean:.3f} | {t.low:.3f} | {t.high:.3f} | {t.chance:.3f} | {slope} |")
    keys = ", ".join(f"{column_key(i)} {n}" for i, n in enumerate(names))
    lines += [
        "",
        f"Heatmaps: rows are the database sessions, columns the query sessions ({keys}).",
        "",
        "| database → queries | gap (days) | " + " | ".join(cfg.methods) + " |",
    ]
    lines.append("|---|---:|" + "---:|" * len(cfg.methods))
    for c in run.cells:
        gap = run.gap_days(c)
        gap_text = "" if gap is None else f"{gap:+.1f}"
        if c.result is None:
            lines.append(f"| {names[c.database]} → {names[c.queries]} | {gap_text} | failed: {c.error} |")
            continue
        s = c.result["summary"]
        vals = " | ".join(
            f"{s[m]['map_mean']:.3f} ± {s[m]['map_std']:.3f}" if m in s else "" for m in cfg.methods
        )
        lines.append(f"| {names[c.database]} → {names[c.queries]} | {gap_text} | {vals} |")
    return "\n".join(lines)


def _log(rec: Any, run: MatrixRun) -> None:
    import rerun as rr

    n = len(run.sessions)
    keys = [column_key(i) for i in range(n)]
    names = [f"{_short(s.session)}  {k}" for s, k in zip(run.sessions, keys, strict=True)]
    centres = np.arange(n, dtype=np.float32) + 0.5
    for m in run.config.methods:
        values = _values(run, m)
        base = f"matrix/{m}"
        rec.log(f"{base}/heatmap", rr.Image(heatmap_rgb(values), draw_order=0.0), static=True)
        rows, cols = np.nonzero(np.isfinite(values))
        if rows.size:
            rec.log(
                f"{base}/values",
                rr.Points2D(
                    np.stack([cols + 0.5, rows + 0.4], axis=1).astype(np.float32),
                    radii=0.0,
                    labels=[f"{values[r, c]:.2f}" for r, c in zip(rows, cols, strict=True)],
                    colors=(255, 255, 255, 255),
                    show_labels=True,
                    draw_order=2.0,
                ),
                static=True,
            )
        # database sessions down the left edge (name and letter), query sessions along the top
        # (their letters: the names would overlap)
        anchors = np.concatenate(
            [
                np.stack([np.full(n, -1.7), centres - 0.1], axis=1),
                np.stack([centres, np.full(n, -0.5)], axis=1),
            ]
        ).astype(np.float32)
        rec.log(
            f"{base}/sessions",
            rr.Points2D(
                anchors,
                radii=0.0,
                labels=[*names, *keys],
                colors=(200, 200, 200, 255),
                show_labels=True,
                draw_order=2.0,
            ),
            static=True,
        )
        gaps, maps = [], []
        for c in run.cells:
            gap = run.gap_days(c)
            if c.result is not None and gap is not None and m in c.result["summary"]:
                gaps.append(round(abs(gap)))
                maps.append(float(c.result["summary"][m]["map_mean"]))
        if gaps:
            order = np.argsort(gaps, kind="stable")
            rec.log(f"gap/{m}", rr.SeriesPoints(names=m, marker_sizes=4.0), static=True)
            rec.send_columns(
                f"gap/{m}",
                indexes=[rr.TimeColumn(GAP_TIMELINE, sequence=np.asarray(gaps, dtype=np.int64)[order])],
                columns=rr.Scalars.columns(scalars=np.asarray(maps, dtype=np.float64)[order]),
            )
    rec.log("summary", rr.TextDocument(_summary_markdown(run), media_type=rr.MediaType.MARKDOWN), static=True)


def record_matrix(
    run: MatrixRun, out: Path, *, force: bool = False, application_id: str = "relattr-viz"
) -> Path:
    """Write the recording of ``run`` to ``out`` (a ``.rrd``), whole or not at all."""
    import rerun as rr

    final = check_output_path(Path(out), force=force)
    if final.suffix != ".rrd":
        raise OutputError("a Rerun recording must end in .rrd", final)
    tmp = partial_path(final)
    rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
    rec.set_log_time_enabled(False)
    try:
        gaps = [abs(g) for g in map(run.gap_days, run.cells) if g is not None] or [0.0]
        blueprint = matrix_blueprint(
            run.config.methods, len(run.sessions), (round(min(gaps)), round(max(gaps)))
        )
        try:
            rec.save(tmp, default_blueprint=blueprint)
        except (RuntimeError, OSError, ValueError) as exc:
            raise OutputError(f"cannot open the recording's output: {exc}", tmp) from exc
        rec.send_recording_name(f"long-term matrix · {len(run.sessions)} sessions")
        _log(rec, run)
        rec.flush()
        rec.disconnect()
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if final.exists() and not force:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError("appeared while this run was writing it; not replaced", final)
    tmp.replace(final)
    return final
