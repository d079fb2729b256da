"""What the results file of a localize run records beside its figures: its schema version
(``schemas/localize-results.schema.json``), the notes that explain it, the inputs and the library
versions. The run writes the file (:func:`relattr_viz.runs.localize.write_results`)."""

from __future__ import annotations

import math
import platform
from typing import TYPE_CHECKING, Any

from relattr_viz.errors import printable
from relattr_viz.localization.side_info import SIDE_COUNTED
from relattr_viz.runs.sessions import LoadedSession

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel

__all__ = [
    "RESULTS_NOTES",
    "RESULTS_SCHEMA_VERSION",
    "VERSIONED",
    "describe_inputs",
    "json_ready",
    "run_versions",
]


#: the layout of the results file (schemas/localize-results.schema.json); raised on any change
RESULTS_SCHEMA_VERSION = 7


#: the distributions whose versions a results file records
VERSIONED = ("relattr-viz", "numpy", "numba", "torch", "rerun-sdk", "mcap")


#: what a reader of the results file needs to know to read the numbers
RESULTS_NOTES = {
    "side_information": SIDE_COUNTED,
    "ties": (
        "Every AP, recall, error quantile and PR figure is its exact expected value when database "
        "frames at equal descriptor distance are put in uniformly random order (never sampled); "
        "hence fractional recalls such as 0.65 for a single query."
    ),
    "class_protocol": (
        "map/recall_at_K: a match is correct when it lies in the query's place class (grid cell); "
        "map_std is the sample std over trials."
    ),
    "metric_space": (
        "metric_recall_at_K: a database frame within positive_radius_m metres is a positive; queries "
        "with none in the trial's database are left out (n_metric_queries were kept). error_*_m: "
        "metres from the query to its top match (tied top matches weighted equally, inverse-CDF "
        "quantiles). auc_pr, recall_at_100_precision: the top-1 precision-recall curve over the "
        "queries, ranked by their top match's descriptor distance (VPR-Bench), trapezoid from "
        "(recall 0, precision 1). NaN is written as null."
    ),
    "whole_database": (
        "whole_database: the VPR protocol on the same sessions. Every query ranks every database "
        "frame with a position (in the grid or not); positives are as the sessions define them "
        "(protocol.positives: radius, within positive_radius_m metres; place, the same place; list, "
        "the dataset's ground-truth list; under place and list the positions are made up, so "
        "positive_radius_m and the errors in metres are null); "
        "queries without one are left out (queries_left_out). Prototype-dependent methods are scored "
        "on each of `draws` seeded draws of N database frames (summary: mean and sample std over "
        "draws); the others once (std 0). null when the run was made without it."
    ),
    "paired": (
        "paired: the headline pairs (brs against each code at BRS's size, rrs against each code at "
        "RRS's size, each against chance) compared unit by unit (class protocol: trials) on the "
        "same sample: mean_difference = mean(first - second); ci95: the 2.5 and 97.5 percentiles of "
        "that mean over seeded bootstrap resamples of the units (10,000 over trials, 1,000 over "
        "queries); whole_database: over the scored queries, each query's expected R@1 (a prototype "
        "method's mean over its draws; chance's positives / database frames); won/tied/lost: the share of "
        "units where first scores more / the same (|d| <= 1e-12) / less; verdict: which is larger "
        "where ci95 excludes 0, else 'within noise'; second_fit_on_evaluated_database: the second "
        "method's code was fit on the evaluated database (a -map fit, transductive): an upper "
        "reference, and the verdict is 'no verdict (map fit)'"
    ),
    "distances": "descriptor distances (top_distance) are in descriptor units, not metres",
    "rankings": (
        "top_utime lists each query's first database frames, ties broken by database row; "
        "query_name and top_name name the same frames by their source (a VPR image's file name, "
        "an NCLT frame's Cam<k>/<utime>.tiff)"
    ),
    "folded": (
        "without a context-aware ranker each -pointwise method equals its twin (brs, rrs, "
        "rrs-strength): folded maps it to the twin whose summary row it shares; its per-trial "
        "figures stay under trials"
    ),
}


def describe_inputs(database: LoadedSession, queries: LoadedSession, model: AttributeModel) -> dict[str, Any]:
    """What a run read: both sessions (paths, sha256, frames), the model file and the grid."""
    return {
        "database": database.describe(),
        "queries": queries.describe(),
        "model": {
            "name": model.name,
            "path": printable(str(model.path.resolve())),
            "sha256": model.sha256,
            "feature_name": model.feature_name,
        },
        "grid": database.grid.to_dict(),
    }


def run_versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def json_ready(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value
