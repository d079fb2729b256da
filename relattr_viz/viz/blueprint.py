"""The default layout of a recording, built from the data (matches, methods, grid extent)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import rerun.blueprint as rrb

from relattr_viz.grid import PlaceGrid
from relattr_viz.viz import paths
from relattr_viz.viz.charts import CHART_BOUNDS
from relattr_viz.viz.rankmatrix import chart_bounds
from relattr_viz.viz.static import LEGEND_ROW, legend_rows

__all__ = ["FULL_TITLES", "SHORT_NAMES", "build_blueprint", "map_zoom", "method_titles"]

#: the geo view's zoom for a grid that fits in it (NCLT's campus)
MAX_ZOOM = 15.0
#: about how many pixels wide the geo view is in the default layout
_GEO_VIEW_PX = 400.0


def map_zoom(grid: PlaceGrid, latitude: float | None) -> float:
    """A web-map zoom level at which the grid fits the geo view (at most ``MAX_ZOOM``)."""
    if latitude is None or not math.isfinite(latitude):
        return MAX_ZOOM
    extent = max(grid.east_max - grid.east_min, grid.north_max - grid.north_min, 1.0)
    # metres per pixel at zoom z: 156543.03 * cos(latitude) / 2**z (256-pixel tiles)
    fit = math.log2(156543.03 * max(math.cos(math.radians(latitude)), 0.01) * _GEO_VIEW_PX / extent)
    return float(min(MAX_ZOOM, max(1.0, math.floor(fit * 2) / 2)))


def _map_views(
    grid: PlaceGrid, latitude: float | None, trial_classes: int, extra: Sequence[rrb.View] = ()
) -> rrb.Tabs:
    """The map in metres (framed on the grid and the legend below it, north up: the logged y is
    ``-north``) and, in a tab behind it, the geo view zoomed to fit the grid around ``latitude``."""
    de, dn = grid.cell_size
    # room for a prototype's label on the edge (drawn below its point, centred)
    margin_e, margin_n = 0.45 * de, 0.25 * dn
    below = (0.45 + LEGEND_ROW * legend_rows(trial_classes)) * dn
    map_view = rrb.Spatial2DView(
        origin=paths.MAP,
        name="Map (metres, north up)",
        visual_bounds=rrb.VisualBounds2D(
            x_range=(grid.east_min - margin_e, grid.east_max + margin_e),
            y_range=(-grid.north_max - margin_n, -grid.north_min + below),
        ),
        background=(24, 24, 28),
    )
    geo_view = rrb.MapView(origin=paths.GEO, name="Trajectories (lat/lon)", zoom=map_zoom(grid, latitude))
    return rrb.Tabs(map_view, geo_view, *extra, active_tab=0)


def _rank_view(rank_shape: tuple[int, int] | None) -> rrb.Spatial2DView:
    bounds = None
    if rank_shape is not None:
        x_range, y_range = chart_bounds(*rank_shape)
        bounds = rrb.VisualBounds2D(x_range=x_range, y_range=y_range)
    return rrb.Spatial2DView(origin=paths.RANK_MATRIX, name="Rank matrix of the query", visual_bounds=bounds)


def _matches_row(k: int) -> rrb.Horizontal:
    """The shown method's ``k`` matches, then its first correct match."""
    views = [rrb.Spatial2DView(origin=paths.match_path(r), name=f"Match #{r}") for r in range(1, k + 1)]
    views.append(rrb.Spatial2DView(origin=paths.FIRST_CORRECT, name="First correct match"))
    return rrb.Horizontal(*views, name="Top matches")


#: short names of the long method names, for view titles in a crowded row (the caption under
#: each image, and the summary's legend, give the full name)
SHORT_NAMES: dict[str, str] = {
    "rrs-strength": "rrs-s",
    "brs-pointwise": "brs-p",
    "rrs-pointwise": "rrs-p",
    "rrs-strength-pointwise": "rrs-s-p",
    "nn-feature": "nn",
}
#: at most this many views in the methods row keep the full names in their titles (1600 pixels)
FULL_TITLES = 6


def method_titles(compared: Sequence[str]) -> dict[str, str]:
    """Each compared method's view title: its name, or with more than ``FULL_TITLES`` views
    (their titles would be cut) its short name."""
    short = len(compared) > FULL_TITLES
    return {m: SHORT_NAMES.get(m, m) if short else m for m in compared}


def _methods_row(compared: Sequence[str]) -> rrb.Horizontal:
    titles = method_titles(compared)
    views = [rrb.Spatial2DView(origin=paths.method_path(m), name=titles[m]) for m in compared]
    return rrb.Horizontal(*views, name="Methods on this query: top match, rank of the first correct")


def _plots(methods: Sequence[str], pr_curve: bool, extra: Sequence[rrb.View] = ()) -> rrb.Tabs:
    """The AP plot, when given the PR curve, and the per-trial mAP (a static chart and a series)."""
    bounds = rrb.VisualBounds2D(x_range=CHART_BOUNDS[0], y_range=CHART_BOUNDS[1])
    tabs: list[rrb.View] = [
        rrb.TimeSeriesView(
            origin="plots/ap",
            name="AP per query",
            axis_y=rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True),
            plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftBottom),
        ),
    ]
    if pr_curve:  # second, so that its tab shows beside the first at 1600 x 1000
        tabs.append(rrb.Spatial2DView(origin=paths.PR_CURVE, name="PR curve", visual_bounds=bounds))
    tabs += [
        rrb.Spatial2DView(
            origin=paths.TRIAL_CHART,
            name="mAP per trial",
            visual_bounds=bounds,
        ),
        rrb.TimeSeriesView(
            origin=paths.TRIAL_MAP,
            name="mAP series",
            axis_y=rrb.ScalarAxis(range=(0.0, 1.0)),
        ),
    ]
    return rrb.Tabs(*tabs, *extra, active_tab=0)


def build_blueprint(
    grid: PlaceGrid,
    k: int,
    methods: tuple[str, ...] = (),
    latitude: float | None = None,
    *,
    compared: Sequence[str] = (),
    rank_shape: tuple[int, int] | None = None,
    pr_curve: bool = False,
    trial_classes: int = 8,
    whole_database: Sequence[rrb.View] = (),
) -> rrb.Blueprint:
    """Map | query | ranked list | rank matrix on top; the ``k`` matches and the first correct one;
    every ``compared`` method's top match; then plots, the queries by AP and the summary.

    ``methods`` names the per-trial plot's contents; ``rank_shape`` (rows, columns) frames the
    rank matrix; ``pr_curve`` adds the PR-curve tab; ``trial_classes`` sizes the map's legend;
    ``whole_database`` (:func:`relattr_viz.viz.wholedb.views`: its map, then its other views) adds
    a tab behind the map and tabs behind the plots.
    Sized for a 1600 x 1000 window.
    """
    rows: list[rrb.Container] = [
        rrb.Horizontal(
            _map_views(grid, latitude, trial_classes, whole_database[:1]),
            rrb.Spatial2DView(origin=paths.QUERY, contents=["$origin/image", "$origin/frame"], name="Query"),
            rrb.TextDocumentView(origin=f"{paths.QUERY}/info", name="Why its top match won; ranked list"),
            _rank_view(rank_shape),
            column_shares=[4, 2.2, 3.7, 3.2],
        ),
        _matches_row(k),
    ]
    shares = [33.0, 15.5]
    if compared:
        rows.append(_methods_row(compared))
        shares.append(15.5)
    rows.append(
        rrb.Horizontal(
            _plots(methods, pr_curve, whole_database[1:]),
            rrb.TextDocumentView(origin=paths.QUERIES_BY_AP, name="Queries by AP (worst first)"),
            rrb.TextDocumentView(origin=paths.SUMMARY, name="Summary and how to read it"),
            column_shares=[3, 3, 4],
        )
    )
    shares.append(36.0)
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=shares),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=paths.QUERY_TIMELINE, state="collapsed", play_state="paused", fps=2.0),
        auto_views=False,
    )
