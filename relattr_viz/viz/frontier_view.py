"""The compression frontier as a Rerun recording: the two panels of the figure and a table.

Chart coordinates as in :mod:`relattr_viz.viz.charts`: x in [0, 100] across the chart (here
log 2 of the bytes per image, from 1 byte to the largest size of the run), y = -100 * value
(screen y points down). Entities: ``frontier/class`` and ``frontier/whole`` (axes, one line
strip and its points per series, a label at each series' last point, chance as a grey line),
``frontier/table`` (markdown, every point). The file is published as every recording is
(:func:`~relattr_viz.viz.sinks.publish`: a temporary sibling, renamed when complete).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from relattr_viz.localization.frontier_types import FrontierPoint, FrontierResults
from relattr_viz.localization.methods import Kind, method_spec
from relattr_viz.viz.charts import log_chart_axes
from relattr_viz.viz.frontier_plot import SERIES_COLOURS
from relattr_viz.viz.sinks import check_rrd_path, new_recording, publish

__all__ = ["frontier_table", "record_frontier"]

_PANELS = (("class", "mAP, class protocol"), ("whole", "Recall@1, whole database"))


def _hex_rgb(colour: str) -> tuple[int, int, int]:
    """The figure's colour on the viewer's dark background (its black, BRS's, drawn light grey)."""
    if colour == "#000000":
        return 230, 230, 230
    return int(colour[1:3], 16), int(colour[3:5], 16), int(colour[5:7], 16)


def _x(nbytes: float, top: float) -> float:
    return 100.0 * math.log2(max(nbytes, 1.0)) / top


def _value(p: FrontierPoint, panel: str) -> float | None:
    return p.class_map if panel == "class" else p.whole_r1


def _log_axes(rec: rr.RecordingStream, entity: str, title: str, top: float) -> None:
    sizes = [2**k for k in range(0, int(top) + 1, 2)]
    ticks = [[-7.0, -y] for y in (0, 25, 50, 75, 100)] + [[_x(b, top), 5.0] for b in sizes]
    labels = ["0", "0.25", "0.5", "0.75", "1"] + [f"{b:,} B" for b in sizes]
    ticks += [[50.0, 11.0], [50.0, -108.0]]
    labels += ["bytes per image (log scale)", title]
    log_chart_axes(rec, entity, ticks, labels)


def _log_panel(rec: rr.RecordingStream, results: FrontierResults, panel: str, title: str, top: float) -> None:
    entity = f"frontier/{panel}"
    _log_axes(rec, entity, title, top)
    chance = results.chance_map if panel == "class" else results.chance_r1
    if chance is not None and math.isfinite(chance):
        line = np.array([[0, -100 * chance], [100, -100 * chance]], dtype=np.float32)
        rec.log(
            f"{entity}/chance",
            rr.LineStrips2D([line], colors=(120, 120, 120, 255), radii=-0.7, labels=["chance"]),
            static=True,
        )
    series = list(results.series())
    step = 100.0 / max(len(series), 1)
    for i, (name, pts) in enumerate(series):
        xy = [(_x(p.nbytes, top), -100.0 * v) for p in pts if (v := _value(p, panel)) is not None]
        if not xy:
            continue
        colour = _hex_rgb(SERIES_COLOURS[i % len(SERIES_COLOURS)])
        arr: npt.NDArray[np.float32] = np.array(xy, dtype=np.float32)
        path = f"{entity}/series/{i:02d}"
        rec.log(
            path,
            rr.LineStrips2D([arr], colors=colour, radii=-1.2),
            rr.Points2D(arr, colors=colour, radii=-3.0),
            static=True,
        )
        # the legend, right of the chart, one row per series (no label over a line)
        rec.log(
            f"{path}/legend",
            rr.Points2D(
                [[106.0, -100.0 + (i + 0.5) * step]],
                colors=colour,
                radii=-4.0,
                labels=[name],
                show_labels=True,
            ),
            static=True,
        )


def frontier_table(results: FrontierResults) -> str:
    """Every point as a markdown table: series, method, N, code bytes, side bytes, bytes per image
    (a map fit marked †: fit on the evaluated database, an upper reference), both protocols'
    figures (whole-database R@1 ± its std over prototype draws; a method without prototypes is
    scored once: ``1 fit`` for a code, ``exact`` for the full feature)."""

    def cell(v: float | None, s: float | None, method: str | None = None) -> str:
        if v is None or not math.isfinite(v):
            return "-"
        if method is not None and not method_spec(method).uses_prototypes:
            # scored once on the whole database: no spread over draws to give
            return f"{v:.3f} ({'1 fit' if method_spec(method).kind is Kind.CODE else 'exact'})"
        return f"{v:.3f} ± {s:.3f}" if s is not None and math.isfinite(s) else f"{v:.3f}"

    rows = [
        "| series | method | N | bytes | side B | B/img | mAP (class) | R@1 (whole database) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, pts in results.series():
        for p in pts:
            mark = " †" if p.fit_on_evaluated else ""
            rows.append(
                f"| {name} | {p.method}{mark} | {p.prototypes} | {p.nbytes:,} | {p.side_bytes:,} | "
                f"{p.bytes_per_image:,.1f} | {cell(p.class_map, p.class_map_std)} | "
                f"{cell(p.whole_r1, p.whole_r1_std, p.method)} |"
            )
    r1 = "-" if results.chance_r1 is None else f"{results.chance_r1:.3f}"
    rows.append(f"| chance | chance | - | 0 | 0 | 0.0 | {results.chance_map:.3f} | {r1} |")
    if any(p.fit_on_evaluated for p in results.points):
        rows.append("")
        rows.append("† fit on the evaluated database (transductive): an upper reference, not a result")
    return "\n".join(rows)


def _blueprint(has_whole: bool) -> rrb.Blueprint:
    panels = [rrb.Spatial2DView(origin="frontier/class", name="mAP (class protocol) vs bytes")]
    if has_whole:
        panels.append(rrb.Spatial2DView(origin="frontier/whole", name="R@1 (whole database) vs bytes"))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*panels),
            rrb.TextDocumentView(origin="frontier/table", name="every point"),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def record_frontier(results: FrontierResults, out: Path, title: str, force: bool = False) -> Path:
    """Write the frontier recording to ``out`` (.rrd), atomically; returns ``out``."""
    final = check_rrd_path(out, force=force)
    has_whole = any(p.whole_r1 is not None for p in results.points)
    top = max(math.log2(max((p.nbytes for p in results.points), default=2)), 1.0)
    rec = new_recording("relattr-viz-frontier")
    with publish(rec, _blueprint(has_whole), final, force=force):
        for panel, name in _PANELS:
            if panel == "class" or has_whole:
                _log_panel(rec, results, panel, f"{name}: {title}", top)
        rec.log(
            "frontier/table",
            rr.TextDocument(frontier_table(results), media_type="text/markdown"),
            static=True,
        )
    return final
