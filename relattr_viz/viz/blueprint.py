"""The default layout of a recording, built from the data (number of matches, grid extent)."""

from __future__ import annotations

import math

import rerun as rr
import rerun.blueprint as rrb

from relattr_viz.grid import PlaceGrid
from relattr_viz.viz import paths

__all__ = ["build_blueprint", "map_zoom"]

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


def build_blueprint(
    grid: PlaceGrid, k: int, methods: tuple[str, ...] = (), latitude: float | None = None
) -> rrb.Blueprint:
    """Map | query | geo map on top, the ``k`` matches in a row, then plots, rank matrix, summary.

    ``methods`` only names the per-trial plot's contents; the map view is framed on the grid
    (north up: the logged y is ``-north``, so the grid's north edge is at the top), the geo view
    zoomed to fit it around ``latitude`` (zoom 15 when None).
    """
    de, dn = grid.cell_size
    margin_e, margin_n = 0.15 * de, 0.15 * dn
    map_view = rrb.Spatial2DView(
        origin=paths.MAP,
        name="Map (metres; north up, east right)",
        visual_bounds=rrb.VisualBounds2D(
            x_range=(grid.east_min - margin_e, grid.east_max + margin_e),
            y_range=(-grid.north_max - margin_n, -grid.north_min + margin_n),
        ),
        background=(24, 24, 28),
    )
    query_view = rrb.Spatial2DView(
        origin=paths.QUERY, contents=["$origin/image", "$origin/frame"], name="Query"
    )
    query_info = rrb.TextDocumentView(origin=f"{paths.QUERY}/info", name="Query and its ranked list")
    geo_view = rrb.MapView(origin=paths.GEO, name="Trajectories (lat/lon)", zoom=map_zoom(grid, latitude))
    matches = rrb.Horizontal(
        *[rrb.Spatial2DView(origin=paths.match_path(r), name=f"Match #{r}") for r in range(1, k + 1)],
        name="Top matches",
    )
    ap_plot = rrb.TimeSeriesView(
        origin="plots/ap",
        name="AP per query and running mAP",
        axis_y=rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True),
        plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftBottom),
    )
    title = "mAP per trial" + (f" ({len(methods)} methods)" if methods else "")
    trial_chart = rrb.Spatial2DView(
        origin=paths.TRIAL_CHART,
        name=title,
        visual_bounds=rrb.VisualBounds2D(x_range=(-12.0, 185.0), y_range=(-108.0, 8.0)),
    )
    trial_plot = rrb.TimeSeriesView(
        origin=paths.TRIAL_MAP, name="mAP per trial (trial timeline)", axis_y=rrb.ScalarAxis(range=(0.0, 1.0))
    )
    rank_view = rrb.TensorView(
        origin=paths.RANK_MATRIX,
        name="Rank matrix of the query",
        scalar_mapping=rrb.TensorScalarMapping(colormap=rr.components.Colormap.Viridis),
    )
    summary = rrb.TextDocumentView(origin=paths.SUMMARY, name="Summary")
    layout = rrb.Vertical(
        rrb.Horizontal(
            map_view,
            rrb.Vertical(query_view, query_info, row_shares=[1, 1]),
            rrb.Vertical(geo_view, rank_view, row_shares=[1, 1]),
            column_shares=[5, 3, 3],
        ),
        matches,
        rrb.Horizontal(
            ap_plot,
            rrb.Tabs(trial_chart, trial_plot, active_tab=0),
            summary,
            column_shares=[3, 3, 5],
        ),
        row_shares=[4, 2, 4],
    )
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=paths.QUERY_TIMELINE, state="collapsed", play_state="paused", fps=2.0),
        auto_views=False,
    )
