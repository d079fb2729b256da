"""The entity path tree of a recording and the map's screen coordinates.

::

    /map                      2-D map in metres (east right, north up)
        grid                  every place class as a thin grey box         static
        trial_cells           the trial's classes, coloured and labelled   static
        trial_cells/labels    their ``r<row>c<col>`` labels (only these)   static
        database              database trajectory (trial classes coloured) static
        queries               query-session trajectory                     static
        prototypes            the trial's prototype images                 static
        query/position        the current query (class colour)             per query
        query/matches         lines query -> top-k matches (green/red)     per query
        query/match_points    the top-k matches' positions (no labels)     per query
    /geo                      the same on latitude / longitude
        database, queries     trajectories                                  static
        query, matches        current query, its matches, lines to them    per query
    /query/image              the query JPEG                               per query
    /query/frame              a box around it labelled with class and AP   per query
    /query/info               markdown: the query and its ranked list      per query
    /matches/rank_<r>/image   thumbnail of the r-th match (r = 1..k)       per query
    /matches/rank_<r>/frame   box labelled rank, class, descriptor distance per query
    /matches/first_correct    image + frame: the shown method's first      per query
                              correct match (its rank in the ranking)
    /methods/<method>/image   every ranked method's top match (thumbnail)  per query
    /methods/<method>/frame   green/red box, labelled with the method and
                              the rank of its first correct match          per query
    /rank_matrix/cells        the query's M x (N+1) rank matrix as boxes   per query
    /rank_matrix/values       the ranks written in the cells               per query
    /rank_matrix/rows         attribute names (rows), ``q P0 ..`` (columns) static
    /rank_matrix/legend       colour -> rank (1 = strongest)               static
    /queries_by_ap            markdown: the trial's queries sorted by AP   static
    /pr_curve/<method>        precision over recall, one line per method   static (when given)
    /plots/ap/running         running mAP over the queries so far          per query
    /plots/ap/query           the query's own AP                           per query
    /plots/trial_map/<method> mAP of every trial (``trial`` timeline)
    /trial_chart/<method>     the same as a static chart (any timeline)    static
    /summary                  markdown: configuration and results table    static

Per-query entities hold their styles (radii, draw order, label switches) as static components
and their data as columns (``send_columns``) on the ``query`` and ``utime`` timelines.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "FIRST_CORRECT",
    "GEO",
    "MAP",
    "MATCHES",
    "METHODS",
    "PR_CURVE",
    "QUERIES_BY_AP",
    "QUERY",
    "QUERY_TIMELINE",
    "TRIAL_TIMELINE",
    "UTIME_TIMELINE",
    "map_xy",
    "match_path",
    "method_path",
]

MAP = "map"
GEO = "geo"
QUERY = "query"
MATCHES = "matches"
FIRST_CORRECT = f"{MATCHES}/first_correct"
METHODS = "methods"
RANK_MATRIX = "rank_matrix"
QUERIES_BY_AP = "queries_by_ap"
PR_CURVE = "pr_curve"
RUNNING_AP = "plots/ap/running"
QUERY_AP = "plots/ap/query"
TRIAL_MAP = "plots/trial_map"
TRIAL_CHART = "trial_chart"
SUMMARY = "summary"

QUERY_TIMELINE = "query"
UTIME_TIMELINE = "utime"
TRIAL_TIMELINE = "trial"


def match_path(rank: int) -> str:
    """Entity of the ``rank``-th match (1-based)."""
    return f"{MATCHES}/rank_{rank}"


def method_path(method: str) -> str:
    """Entity of one method's top match in the side-by-side comparison."""
    return f"{METHODS}/{method}"


def map_xy(x_north: npt.ArrayLike, y_east: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """``(n, 2)`` screen positions of NCLT positions in the 2-D map view.

    Rerun's 2-D views have x to the right and y *down*; the map plots ``(east, -north)`` so that
    east points right and north points up on screen.
    """
    x = np.atleast_1d(np.asarray(x_north, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y_east, dtype=np.float64))
    return np.stack([y, -x], axis=1).astype(np.float32)
