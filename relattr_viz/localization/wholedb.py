"""The VPR-standard whole-database protocol, beside the paper's class protocol, on the same sessions.

Every query ranks the *whole* database (every database frame with a finite position, in the grid
or not). Its positives are as the sessions define them (``positives``,
:mod:`relattr_viz.localization.positives`): with real positions, the database frames within
``positive_radius`` metres of the query (VPR-methods-evaluation, VPR-Bench: 25 m); otherwise the
frames of the same place, or of the query's ground-truth list, and the errors in metres are not
defined (NaN: the positions are made up). A query without any positive cannot be scored;
it is left out of every figure and counted (``queries_left_out``). The figures are those of the
class protocol's metric view (:mod:`relattr_viz.localization.metric_space`, the same code): Recall@1/5/
10/20, the median and p90 error in metres of the top match, AUC-PR and recall at 100 % precision
of the top-1 PR curve, each the exact expected value under random tie-breaking.

Prototypes: BRS, RRS and every method whose distances depend on prototype images
(:attr:`~relattr_viz.localization.methods.MethodSpec.uses_prototypes`) are scored on ``draws``
draws of ``prototypes`` database frames, drawn without replacement from the frames with a
position by one ``numpy.random.Generator(seed)``, draw after draw (so draw ``i`` does not depend
on how many draws follow). They report the mean and the sample std (``ddof = 1``; 0 for one draw)
over draws. Methods that do not depend on prototypes (``nn-feature``, ``chance``, codes of the
feature) are scored once; their std is 0. ``chance`` is in closed form: its top match is any
database frame with equal probability, so its expected Recall@1 is the mean over scored queries
of (positives of the query) / (database frames).

Scale: queries are scored ``query_block`` at a time on worker threads; each block computes its
positives once and every method's distances through :meth:`Trial.distances
<relattr_viz.localization.trial.Trial.distances>` (for BRS/RRS the packed-code scan), so memory
is a few ``query_block x n_database`` arrays, never ``Q x N``. Nothing here depends on a method
kind: a method added to the table runs in both protocols.

The block-at-a-time scoring is :mod:`.wholedb_scoring`, the positions' side (positives, chance's
closed form) :mod:`.wholedb_geometry`, the cut Recall@K :mod:`.wholedb_recall`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.limits import MAX_TOP_K, resolve_workers
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import (
    METRIC_KS,
    PR_RECALL_LEVELS,
    RECALL_CURVE_KS,
    ProtocolConfig,
    WholeDatabaseConfig,
)
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet, check_inputs
from relattr_viz.localization.methods import check_ranked, method_spec
from relattr_viz.localization.metric_space import squared_distances
from relattr_viz.localization.positives import PlaceIndex, PlaceSets, kept_by_place, place_index, positives_of
from relattr_viz.localization.results import METRIC_KEYS, MetricTrialMetrics
from relattr_viz.localization.trial import Trial
from relattr_viz.localization.wholedb_geometry import kept_queries, query_blocks, xy
from relattr_viz.localization.wholedb_scoring import (
    BlockScorer,
    chance_from_blocks,
    gather_metrics,
    map_blocks,
    scoring_units,
)
from relattr_viz.positive_kinds import RADIUS, check_positives_kind, metric_positions
from relattr_viz.progress import Progress

__all__ = [
    "WholeDatabaseDraw",
    "WholeDatabaseMatches",
    "WholeDatabaseResults",
    "draw_prototypes",
    "positioned_rows",
    "run_whole_database",
    "whole_database_matches",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


def _nan_mean_rows(rows: list[tuple[float, ...]]) -> F64:
    """The column means of ``rows``, NaN left out (NaN where a column has no value)."""
    a = np.array(rows, dtype=np.float64)
    ok = ~np.isnan(a)
    n = ok.sum(axis=0)
    out: F64 = np.where(n > 0, np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)
    return out


@dataclass(frozen=True)
class WholeDatabaseDraw:
    """One draw of prototypes and the figures of every prototype-dependent method on it."""

    index: int
    prototypes: tuple[int, ...]  # database rows
    prototype_utimes: tuple[int, ...]
    metrics: dict[str, MetricTrialMetrics]

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "prototype_rows": list(self.prototypes),
            "prototype_utimes": list(self.prototype_utimes),
            "methods": {m: v.to_dict() for m, v in self.metrics.items()},
        }


@dataclass(frozen=True)
class WholeDatabaseResults:
    """Every figure of a whole-database run: per draw, once, and the per-method summary."""

    config: ProtocolConfig
    draws: int
    n_database: int  # database frames ranked (those with a position)
    n_queries: int  # query frames with a position
    n_kept: int  # of those, the queries with a positive (the scored ones)
    no_position: tuple[int, int]  # (database, queries) frames without a finite position
    per_draw: tuple[WholeDatabaseDraw, ...]
    once: dict[str, MetricTrialMetrics]
    bytes_per: dict[str, int]
    positives: str = RADIUS  # how positives were defined (relattr_viz.localization.positives)

    @property
    def metric(self) -> bool:
        """Whether positions are real: the radius and the errors in metres mean something."""
        return metric_positions(self.positives)

    @property
    def n_left_out(self) -> int:
        """Queries with a position but no database frame within the radius."""
        return self.n_queries - self.n_kept

    def method_values(self, method: str) -> list[dict[str, float]]:
        """The figures of ``method``: one dict per draw, or one for a method scored once."""
        if method in self.once:
            return [self.once[method].to_dict()]
        return [d.metrics[method].to_dict() for d in self.per_draw]

    @property
    def summary(self) -> dict[str, dict[str, Any]]:
        """Per method: whether it is scored per draw, its bytes, and the mean and std of every
        figure over draws (NaN figures left out of the mean; NaN when defined in none)."""
        out: dict[str, dict[str, Any]] = {}
        for m in self.config.methods:
            values = self.method_values(m)
            mean: dict[str, float] = {}
            std: dict[str, float] = {}
            for key in METRIC_KEYS:
                arr = np.array([v[key] for v in values], dtype=np.float64)
                arr = arr[~np.isnan(arr)]
                mean[key] = float(arr.mean()) if arr.size else float("nan")
                std[key] = float(arr.std(ddof=1)) if arr.size > 1 else (0.0 if arr.size else float("nan"))
            out[m] = {
                "per_draw": m not in self.once,
                "draws": len(values),
                "bytes_per_descriptor": float(self.bytes_per[m]),
                "mean": mean,
                "std": std,
            }
        return out

    def curves(self) -> dict[str, Any]:
        """Per method, the mean over draws of its Recall@N curve (N = 1..100) and its
        interpolated PR curve (precision at recall 0, 0.01, ..., 1): the field's two figures."""
        methods: dict[str, Any] = {}
        for m in self.config.methods:
            runs = [self.once[m]] if m in self.once else [d.metrics[m] for d in self.per_draw]
            if not runs or not all(r.recall_curve and r.pr_precision for r in runs):
                continue
            rec = _nan_mean_rows([r.recall_curve for r in runs])
            pre = _nan_mean_rows([r.pr_precision for r in runs])
            methods[m] = {"recall_at_n": rec.tolist(), "precision": pre.tolist()}
        return {
            "recall_n": list(RECALL_CURVE_KS),
            "recall_levels": list(PR_RECALL_LEVELS),
            "methods": methods,
        }

    def to_dict(self) -> dict[str, Any]:
        """The results file's ``whole_database`` section (JSON-ready but for NaN)."""
        cfg = self.config
        return {
            "protocol": {
                "draws": self.draws,
                "prototypes": cfg.prototypes,
                "seed": cfg.seed,
                "methods": list(cfg.methods),
                "metric_recall_ks": list(METRIC_KS),
                "positives": self.positives,
                "positive_radius_m": cfg.positive_radius if self.metric else None,
            },
            "database_frames": self.n_database,
            "queries": self.n_queries,
            "queries_kept": self.n_kept,
            "queries_left_out": self.n_left_out,
            "no_position": {"database": self.no_position[0], "queries": self.no_position[1]},
            "draws": [d.to_dict() for d in self.per_draw],
            "once": {m: v.to_dict() for m, v in self.once.items()},
            "summary": self.summary,
            "curves": self.curves(),
        }


def positioned_rows(ds: DescriptorSet) -> I64:
    """The rows of ``ds`` with a finite position (those the whole-database protocol uses)."""
    x, y = np.asarray(ds.x, dtype=np.float64), np.asarray(ds.y, dtype=np.float64)
    out: I64 = np.flatnonzero(np.isfinite(x) & np.isfinite(y)).astype(np.int64)
    return out


def draw_prototypes(database_rows: I64, prototypes: int, seed: int, draws: int) -> list[I64]:
    """``draws`` draws of ``prototypes`` distinct rows of ``database_rows`` from ``seed`` (the
    first draws do not depend on ``draws``)."""
    if database_rows.size < prototypes:
        raise ConfigError(
            f"the database has {database_rows.size} frames with a position, too few for "
            f"{prototypes} distinct prototypes"
        )
    rng = np.random.default_rng(seed)
    return [rng.choice(database_rows, size=prototypes, replace=False).astype(np.int64) for _ in range(draws)]


def run_whole_database(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    options: WholeDatabaseConfig | None = None,
    context_strengths: ContextStrengths | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    codes: CodeBook | None = None,
    positives: str | None = None,
) -> WholeDatabaseResults:
    """Score every method of ``config.methods`` with the whole-database protocol (module doc).

    ``config`` gives the prototypes N, seed, methods, positive radius and query block; ``options``
    the number of draws. Blocks of queries are scored on ``workers`` threads (default: one per
    core); the results do not depend on ``workers`` or on the block size. ``progress(done,
    total)`` is called after each block. ``codes`` is the run's code book (the equal-bytes codes
    fit once, shared with the class protocol; by default ``*-map`` codes fit here on the database).
    ``positives``: ``radius``, ``place`` or ``list`` (module doc; None: as the sets' places say)."""
    options = options or WholeDatabaseConfig()
    n_workers = resolve_workers(workers)
    check_inputs(database, queries, config.methods)
    positives, (db_rows, q_all, q_rows), places = _scored_rows(database, queries, config, positives)
    need_protos = any(method_spec(m).uses_prototypes for m in config.methods)
    protos = draw_prototypes(db_rows, config.prototypes, config.seed, options.draws) if need_protos else []
    if codes is None:
        codes = CodeBook(database, queries, config.prototypes, config.seed, None, config.methods)
    units, which, trials, once = scoring_units(
        database, queries, config, (db_rows, q_rows), protos, context_strengths, codes
    )
    for u in units if q_rows.size else ():  # the lazy caches are filled here, not by racing threads
        u.trial.distances(u.spec, slice(0, 1))
    where = (xy(queries, q_rows), xy(database, db_rows))
    scorer = BlockScorer(units, *where, config.positive_radius**2, "chance" in config.methods, places)
    blocks = query_blocks(q_rows.size, config.query_block)
    scored = map_blocks(scorer.score, blocks, min(n_workers, max(len(blocks), 1)), progress)
    fixed, per_draw = gather_metrics(scored, which, len(protos))
    if scorer.with_chance:
        fixed["chance"] = chance_from_blocks(scored, int(db_rows.size), scorer.pairs, blocks)
    if not metric_positions(positives):  # made-up positions: no error in metres means anything
        fixed, per_draw = _without_errors(fixed), [_without_errors(d) for d in per_draw]
    utime = np.asarray(database.utime)
    bytes_of = {m: trials[0] if trials and method_spec(m).uses_prototypes else once for m in config.methods}
    return WholeDatabaseResults(
        config=config,
        draws=options.draws,
        n_database=int(db_rows.size),
        n_queries=int(q_all.size),
        n_kept=int(q_rows.size),
        no_position=(len(database) - int(db_rows.size), len(queries) - int(q_all.size)),
        per_draw=tuple(
            WholeDatabaseDraw(i, tuple(int(r) for r in p), tuple(int(u) for u in utime[p]), per_draw[i])
            for i, p in enumerate(protos)
        ),
        once={m: fixed[m] for m in config.methods if m in fixed},
        bytes_per={m: t.bytes_per_descriptor(m) for m, t in bytes_of.items()},
        positives=positives,
    )


def _scored_rows(
    database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig, positives: str | None
) -> tuple[str, tuple[I64, I64, I64], tuple[PlaceIndex, PlaceSets] | None]:
    """The positives (``positives``, or those the sets' places define); the database rows ranked,
    the query rows with a position and those of them with a positive (the scored ones); for place
    positives, the database's index and the scored queries' sets."""
    kind = positives_of(database.places, queries.places) if positives is None else positives
    check_positives_kind(kind)
    db_rows, q_all = positioned_rows(database), positioned_rows(queries)
    if db_rows.size == 0:
        raise DatasetError("no database frame has a position: the whole-database protocol needs positions")
    if kind == RADIUS:
        qxy, dxy = xy(queries, q_all), xy(database, db_rows)
        kept = kept_queries(qxy, dxy, config.positive_radius, config.query_block)
        return kind, (db_rows, q_all, q_all[kept]), None
    index, sets = place_index(database.places, queries.places, db_rows, q_all)
    kept = kept_by_place(index, sets, config.query_block)
    return kind, (db_rows, q_all, q_all[kept]), (index, sets.take(np.flatnonzero(kept)))


def _without_errors(metrics: dict[str, MetricTrialMetrics]) -> dict[str, MetricTrialMetrics]:
    """``metrics`` with their errors in metres undefined (NaN)."""
    nan = float("nan")
    return {m: replace(v, error_median_m=nan, error_p90_m=nan) for m, v in metrics.items()}


@dataclass(frozen=True)
class WholeDatabaseMatches:
    """The first matches of some queries in the whole database, for one method and draw."""

    query_rows: I64
    top_rows: I64  # (Q, k) database rows, ties broken by database row
    top_distances: F64
    top_positive: npt.NDArray[np.bool_]  # within the positive radius


def whole_database_matches(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    method: str,
    query_rows: npt.ArrayLike,
    k: int,
    draw: int = 0,
    context_strengths: ContextStrengths | None = None,
    positives: str | None = None,
) -> WholeDatabaseMatches:
    """The first ``k`` whole-database matches of ``query_rows`` for ``method`` on prototype draw
    ``draw`` (the same draws as :func:`run_whole_database`), a block of queries at a time;
    ``positives`` as there."""
    spec = check_ranked(method)
    if not 1 <= k <= MAX_TOP_K:
        raise ConfigError(f"k must be in 1..{MAX_TOP_K}, got {k}")
    if draw < 0:
        raise ConfigError(f"draw must be >= 0, got {draw}")
    check_inputs(database, queries, (method,))
    db_rows = positioned_rows(database)
    rows = np.asarray(query_rows, dtype=np.int64).reshape(-1)
    if rows.size and (rows.min() < 0 or rows.max() >= len(queries)):
        raise ConfigError(f"query rows must be in 0..{len(queries) - 1}")
    protos = (
        draw_prototypes(db_rows, config.prototypes, config.seed, draw + 1)[draw]
        if spec.uses_prototypes
        else ()
    )
    trial = Trial.from_rows(database, queries, db_rows, rows, protos, config, context_strengths)
    kk = min(k, db_rows.size)
    kind = positives_of(database.places, queries.places) if positives is None else positives
    positive = _positive_of(database, queries, db_rows, rows, config, kind)
    top_r, top_d, top_p = [], [], []
    for b in query_blocks(rows.size, config.query_block):
        dist = np.asarray(trial.distances(spec, b))
        order = np.argsort(dist, axis=1, kind="stable")[:, :kk]
        top_r.append(db_rows[order])
        top_d.append(np.take_along_axis(dist, order, axis=1).astype(np.float64))
        top_p.append(np.take_along_axis(positive(b), order, axis=1))
    empty = (0, kk)
    return WholeDatabaseMatches(
        query_rows=rows,
        top_rows=np.concatenate(top_r) if top_r else np.zeros(empty, np.int64),
        top_distances=np.concatenate(top_d) if top_d else np.zeros(empty),
        top_positive=np.concatenate(top_p) if top_p else np.zeros(empty, bool),
    )


def _positive_of(
    database: DescriptorSet,
    queries: DescriptorSet,
    db_rows: I64,
    rows: I64,
    config: ProtocolConfig,
    positives: str,
) -> Callable[[slice], npt.NDArray[np.bool_]]:
    """A block of ``rows``' positives among ``db_rows``: within the radius, or by place id."""
    check_positives_kind(positives)
    if positives != RADIUS:
        index, sets = place_index(database.places, queries.places, db_rows, rows)

        def by_place(b: slice) -> npt.NDArray[np.bool_]:
            return index.positives(sets.take(np.arange(b.start, b.stop)))

        return by_place
    dxy, qxy = xy(database, db_rows), xy(queries, rows)

    def within(b: slice) -> npt.NDArray[np.bool_]:
        q = qxy[b]
        sq = squared_distances(q[:, 0], q[:, 1], dxy[:, 0], dxy[:, 1])
        out: npt.NDArray[np.bool_] = sq <= config.positive_radius**2
        return out

    return within
