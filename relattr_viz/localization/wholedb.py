"""The VPR-standard whole-database protocol, beside the paper's class protocol, on the same sessions.

Every query ranks the *whole* database (every database frame with a finite position, in the grid
or not); a database frame is a positive when it lies within ``positive_radius`` metres of the
query (VPR-methods-evaluation, VPR-Bench: 25 m). A query without any positive cannot be scored;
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
database frame with equal probability.

Scale: queries are scored ``query_block`` at a time on worker threads; each block computes its
positives once and every method's distances through :meth:`Trial.distances
<relattr_viz.localization.trial.Trial.distances>` (for BRS/RRS the packed-code scan), so memory
is a few ``query_block x n_database`` arrays, never ``Q x N``. Nothing here depends on a method
kind: a method added to the table runs in both protocols.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.limits import MAX_TOP_K, resolve_workers
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import METRIC_KS, ProtocolConfig, WholeDatabaseConfig
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet, check_inputs
from relattr_viz.localization.methods import MethodSpec, check_ranked, method_spec
from relattr_viz.localization.metric_space import TopMatches, pr_curve, squared_distances, top_matches
from relattr_viz.localization.metrics import chance_recall_at_k, metrics_for_block, sort_order
from relattr_viz.localization.results import METRIC_KEYS, MetricTrialMetrics
from relattr_viz.localization.trial import FeatureCache, Trial
from relattr_viz.progress import Progress

__all__ = [
    "WholeDatabaseDraw",
    "WholeDatabaseMatches",
    "WholeDatabaseResults",
    "draw_prototypes",
    "metric_recalls",
    "positioned_rows",
    "run_whole_database",
    "whole_database_matches",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
#: bins of the first pass of chance's exact pair-distance quantiles
_QUANTILE_BINS = 1 << 14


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
                "positive_radius_m": cfg.positive_radius,
            },
            "database_frames": self.n_database,
            "queries": self.n_queries,
            "queries_kept": self.n_kept,
            "queries_left_out": self.n_left_out,
            "no_position": {"database": self.no_position[0], "queries": self.no_position[1]},
            "draws": [d.to_dict() for d in self.per_draw],
            "once": {m: v.to_dict() for m, v in self.once.items()},
            "summary": self.summary,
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


def _xy(ds: DescriptorSet, rows: I64) -> F64:
    return np.stack([np.asarray(ds.x, np.float64)[rows], np.asarray(ds.y, np.float64)[rows]], axis=1)


def _blocks(n: int, step: int) -> list[slice]:
    return [slice(s, min(s + step, n)) for s in range(0, n, step)]


@kernel
def _geometry(
    qxy: F64, dxy: F64, r2: float, scale: float, nbins: int, positive: npt.NDArray[np.bool_], counts: I64
) -> None:
    # one pass over the block's pairs: positives (squared metres <= r2) and, when ``counts`` is
    # not empty, the histogram of squared distances in bins of 1 / scale (the last bin open)
    hist = counts.shape[0] > 0
    for i in range(qxy.shape[0]):
        qx = qxy[i, 0]
        qy = qxy[i, 1]
        for j in range(dxy.shape[0]):
            ex = qx - dxy[j, 0]
            ey = qy - dxy[j, 1]
            sq = ex * ex + ey * ey
            positive[i, j] = sq <= r2
            if hist:
                b = min(int(sq * scale), nbins - 1)
                counts[b] += 1


@kernel
def _collect_bin(qxy: F64, dxy: F64, scale: float, nbins: int, wanted: int, out: F64, start: int) -> int:
    # the squared distances of the block's pairs that fall in bin ``wanted``, from out[start]
    k = start
    for i in range(qxy.shape[0]):
        qx = qxy[i, 0]
        qy = qxy[i, 1]
        for j in range(dxy.shape[0]):
            ex = qx - dxy[j, 0]
            ey = qy - dxy[j, 1]
            sq = ex * ex + ey * ey
            if min(int(sq * scale), nbins - 1) == wanted:
                out[k] = sq
                k += 1
    return k


def _positives(qxy: F64, dxy: F64, r2: float) -> npt.NDArray[np.bool_]:
    out = np.empty((qxy.shape[0], dxy.shape[0]), dtype=bool)
    _geometry(qxy, dxy, r2, 1.0, 1, out, np.zeros(0, np.int64))
    return out


def _kept_queries(qxy: F64, dxy: F64, radius: float, step: int) -> npt.NDArray[np.bool_]:
    """Which queries have a database frame within ``radius``, a block of queries at a time."""
    out = np.zeros(qxy.shape[0], dtype=bool)
    for b in _blocks(qxy.shape[0], step):
        out[b] = _positives(np.ascontiguousarray(qxy[b]), dxy, radius**2).any(axis=1)
    return out


@kernel
def _kth_smallest(d: npt.NDArray[Any], k: int, thr: F64, counts: I64) -> None:
    # per row: the k-th smallest value (a max-heap of the k smallest so far) and how many values
    # are at or below it
    heap = np.empty(k, np.float64)
    for i in range(d.shape[0]):
        size = 0
        for j in range(d.shape[1]):
            v = np.float64(d[i, j])
            if size < k:  # sift up
                c = size
                heap[c] = v
                size += 1
                while c > 0:
                    parent = (c - 1) // 2
                    if heap[parent] >= heap[c]:
                        break
                    heap[parent], heap[c] = heap[c], heap[parent]
                    c = parent
            elif v < heap[0]:  # replace the largest, sift down
                heap[0] = v
                c = 0
                while True:
                    left = 2 * c + 1
                    if left >= k:
                        break
                    big = left
                    if left + 1 < k and heap[left + 1] > heap[left]:
                        big = left + 1
                    if heap[c] >= heap[big]:
                        break
                    heap[c], heap[big] = heap[big], heap[c]
                    c = big
        t = heap[0]
        thr[i] = t
        n = 0
        for j in range(d.shape[1]):
            if np.float64(d[i, j]) <= t:
                n += 1
        counts[i] = n


@kernel
def _first_frames(
    d: npt.NDArray[Any],
    positive: npt.NDArray[np.bool_],
    thr: F64,
    short: F64,
    short_pos: npt.NDArray[np.bool_],
) -> None:
    # each row's values at or below its threshold, in column order (the rest of ``short`` is +inf)
    for i in range(d.shape[0]):
        t = thr[i]
        k = 0
        for j in range(d.shape[1]):
            v = np.float64(d[i, j])
            if v <= t:
                short[i, k] = v
                short_pos[i, k] = positive[i, j]
                k += 1


def metric_recalls(distances: npt.NDArray[Any], positive: npt.NDArray[np.bool_]) -> dict[int, F64]:
    """Each query's expected Recall@K (K in ``METRIC_KS``) under random tie-breaking, as
    :func:`~relattr_viz.localization.metrics.metrics_for_block` gives it, without sorting whole rows.

    Only the frames at or below a row's ``max(K)``-th smallest distance can enter its first
    ``max(K)`` (its tie group at that place whole), so float distances are cut to those (padded
    with +inf, never positive) before they are scored; integer distances are counted as they are.
    """
    d = np.asarray(distances)
    kmax = max(METRIC_KS)
    if np.issubdtype(d.dtype, np.integer) or d.ndim != 2 or d.shape[1] <= 2 * kmax:
        _, rec = metrics_for_block(d, positive, METRIC_KS, sort_order(d))
        return rec
    d = np.ascontiguousarray(d)
    thr = np.empty(d.shape[0], dtype=np.float64)
    counts = np.empty(d.shape[0], dtype=np.int64)
    _kth_smallest(d, kmax, thr, counts)
    width = int(counts.max()) if counts.size else 0
    short = np.full((d.shape[0], width), np.inf, dtype=np.float64)
    short_pos = np.zeros((d.shape[0], width), dtype=bool)
    _first_frames(d, np.ascontiguousarray(positive, dtype=bool), thr, short, short_pos)
    _, rec = metrics_for_block(short, short_pos, METRIC_KS)
    return rec


@dataclass(frozen=True)
class _Unit:
    """One distinct set of distances to score: a method on one draw's trial (or once)."""

    key: tuple[Any, ...]
    trial: Trial
    spec: MethodSpec


@dataclass
class _BlockResult:
    hits: dict[tuple[Any, ...], dict[int, F64]]
    tops: dict[tuple[Any, ...], TopMatches]
    num_pos: I64
    bins: I64 | None


class _PairQuantiles:
    """Exact inverse-CDF quantiles of the distances of every (query, database frame) pair,
    without holding them: a histogram of the squared distances first (made with the positives),
    then only the values of the bins that hold the wanted ranks (chance's top match is any frame,
    equally weighted)."""

    def __init__(self, qxy: F64, dxy: F64) -> None:
        both = np.concatenate([qxy, dxy]) if qxy.size or dxy.size else np.zeros((1, 2))
        span = both.max(axis=0) - both.min(axis=0)
        self.scale = _QUANTILE_BINS / max(float((span**2).sum()) * (1.0 + 1e-9), 1e-300)
        self.qxy, self.dxy = qxy, dxy

    def quantiles(self, counts: I64, qs: tuple[float, ...], blocks: list[slice]) -> tuple[float, ...]:
        total = int(counts.sum())
        if total == 0:
            return tuple(float("nan") for _ in qs)
        ranks = [max(math.ceil(q * total) - 1, 0) for q in qs]
        cum = np.cumsum(counts)
        bins = [int(np.searchsorted(cum, r, side="right")) for r in ranks]
        found: dict[int, F64] = {}
        for b in sorted(set(bins)):
            vals = np.empty(int(counts[b]), dtype=np.float64)
            k = 0
            for blk in blocks:
                q = np.ascontiguousarray(self.qxy[blk])
                k = _collect_bin(q, self.dxy, self.scale, _QUANTILE_BINS, b, vals, k)
            found[b] = vals[:k]
        out = []
        for r, b in zip(ranks, bins, strict=True):
            at = r - (int(cum[b - 1]) if b else 0)
            out.append(float(np.sqrt(np.partition(found[b], at)[at])))
        return tuple(out)


def _units(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    rows: tuple[I64, I64],
    protos: list[I64],
    context: ContextStrengths | None,
    codes: CodeBook,
) -> tuple[list[_Unit], dict[tuple[str, int | None], tuple[Any, ...]], list[Trial], Trial]:
    """The distinct distances to score and, per (method, draw) (draw None: once), their key."""
    db_rows, q_rows = rows
    features = FeatureCache.build(database, queries, config.methods)
    once = Trial.from_rows(database, queries, db_rows, q_rows, (), config, context, features, codes)
    trials = [
        Trial.from_rows(database, queries, db_rows, q_rows, p, config, context, features, codes)
        for p in protos
    ]
    units: dict[tuple[Any, ...], _Unit] = {}
    which: dict[tuple[str, int | None], tuple[Any, ...]] = {}
    for m in config.methods:
        spec = method_spec(m)
        if not spec.ranked:
            continue
        if not spec.uses_prototypes:
            key: tuple[Any, ...] = ("once", m)
            units.setdefault(key, _Unit(key, once, spec))
            which[(m, None)] = key
            continue
        for d, trial in enumerate(trials):
            # without a context-aware ranker brs == brs-pointwise etc.: identical distances, scored once
            key = ("draw", d, trial.resolved(spec.family), spec.kind)
            units.setdefault(key, _Unit(key, trial, spec))
            which[(m, d)] = key
    return list(units.values()), which, trials, once


def run_whole_database(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    options: WholeDatabaseConfig | None = None,
    context_strengths: ContextStrengths | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    codes: CodeBook | None = None,
) -> WholeDatabaseResults:
    """Score every method of ``config.methods`` with the whole-database protocol (module doc).

    ``config`` gives the prototypes N, seed, methods, positive radius and query block; ``options``
    the number of draws. Blocks of queries are scored on ``workers`` threads (default: one per
    core); the results do not depend on ``workers`` or on the block size. ``progress(done,
    total)`` is called after each block. ``codes`` is the run's code book
    (``LocalizationResults.codebook``: the equal-bytes codes fit once, shared with the class
    protocol); by default one is made here (``*-map`` codes fit on the database session).
    """
    options = options or WholeDatabaseConfig()
    n_workers = resolve_workers(workers)
    check_inputs(database, queries, config.methods)
    db_rows, q_all = positioned_rows(database), positioned_rows(queries)
    if db_rows.size == 0:
        raise DatasetError("no database frame has a position: the whole-database protocol needs positions")
    dxy = _xy(database, db_rows)
    kept_mask = _kept_queries(_xy(queries, q_all), dxy, config.positive_radius, config.query_block)
    q_rows = q_all[kept_mask]
    need_protos = any(method_spec(m).uses_prototypes for m in config.methods)
    protos = draw_prototypes(db_rows, config.prototypes, config.seed, options.draws) if need_protos else []
    if codes is None:
        codes = CodeBook(database, queries, config.prototypes, config.seed, None, config.methods)
    units, which, trials, once = _units(
        database, queries, config, (db_rows, q_rows), protos, context_strengths, codes
    )
    qxy = _xy(queries, q_rows)
    for u in units if q_rows.size else ():  # the lazy caches are filled here, not by racing threads
        u.trial.distances(u.spec, slice(0, 1))
    with_chance = "chance" in config.methods
    pairs = _PairQuantiles(qxy, dxy)
    blocks = _blocks(q_rows.size, config.query_block)
    r2 = config.positive_radius**2

    def score(b: slice) -> _BlockResult:
        positive = np.empty((b.stop - b.start, dxy.shape[0]), dtype=bool)
        bins = np.zeros(_QUANTILE_BINS if with_chance else 0, dtype=np.int64)
        _geometry(np.ascontiguousarray(qxy[b]), dxy, r2, pairs.scale, _QUANTILE_BINS, positive, bins)
        res = _BlockResult({}, {}, positive.sum(axis=1), bins if with_chance else None)
        for u in units:
            dist = u.trial.distances(u.spec, b)
            res.hits[u.key] = metric_recalls(dist, positive)
            res.tops[u.key] = top_matches(dist, positive, qxy[b], dxy)
        return res

    scored = _map_blocks(score, blocks, min(n_workers, max(len(blocks), 1)), progress)

    def metrics_of(key: tuple[Any, ...]) -> MetricTrialMetrics:
        hits = {k: [r.hits[key][k] for r in scored] for k in METRIC_KS}
        return MetricTrialMetrics.from_blocks(hits, [r.tops[key] for r in scored])

    cache: dict[tuple[Any, ...], MetricTrialMetrics] = {}
    fixed: dict[str, MetricTrialMetrics] = {}
    per_draw: list[dict[str, MetricTrialMetrics]] = [{} for _ in protos]
    for (m, d), key in which.items():
        if key not in cache:
            cache[key] = metrics_of(key)
        if d is None:
            fixed[m] = cache[key]
        else:
            per_draw[d][m] = cache[key]
    if with_chance:
        num_pos = np.concatenate([r.num_pos for r in scored]) if scored else np.zeros(0, np.int64)
        counts = np.sum([r.bins for r in scored if r.bins is not None], axis=0) if scored else np.zeros(1)
        fixed["chance"] = _chance(num_pos, db_rows.size, pairs, np.asarray(counts), blocks)
    utime = np.asarray(database.utime)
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
        bytes_per={
            m: (trials[0] if trials and method_spec(m).uses_prototypes else once).bytes_per_descriptor(m)
            for m in config.methods
        },
    )


def _map_blocks(
    score: Callable[[slice], _BlockResult], blocks: list[slice], n_workers: int, progress: Progress | None
) -> list[_BlockResult]:
    """``score`` of every block, in block order, on ``n_workers`` threads."""
    if n_workers <= 1:
        out = []
        for i, b in enumerate(blocks, start=1):
            out.append(score(b))
            if progress is not None:
                progress(i, len(blocks))
        return out
    with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="relattr-wholedb") as pool:
        futures = [pool.submit(score, b) for b in blocks]
        try:
            for i, f in enumerate(futures, start=1):
                f.result()
                if progress is not None:
                    progress(i, len(blocks))
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return [f.result() for f in futures]


def _chance(
    num_pos: I64, n_db: int, pairs: _PairQuantiles, counts: I64, blocks: list[slice]
) -> MetricTrialMetrics:
    """A uniformly random ranking in closed form: recalls from the positive counts, errors over
    every pair, and one PR step accepting every query at once."""
    total = np.full(num_pos.size, n_db)
    recall = {
        k: float(chance_recall_at_k(num_pos, total, k).mean()) if num_pos.size else float("nan")
        for k in METRIC_KS
    }
    median, p90 = pairs.quantiles(counts, (0.5, 0.9), blocks)
    top = TopMatches(
        distance=np.zeros(num_pos.size),
        p_correct=num_pos / max(n_db, 1),
        has_positive=np.ones(num_pos.size, dtype=bool),
        errors=np.zeros(0),
        weights=np.zeros(0),
    )
    curve = pr_curve(top)
    return MetricTrialMetrics(recall, median, p90, curve.auc, curve.recall_at_full_precision)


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
) -> WholeDatabaseMatches:
    """The first ``k`` whole-database matches of ``query_rows`` for ``method`` on prototype draw
    ``draw`` (the same draws as :func:`run_whole_database`), a block of queries at a time."""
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
    dxy = _xy(database, db_rows)
    qxy = _xy(queries, rows)
    top_r, top_d, top_p = [], [], []
    for b in _blocks(rows.size, config.query_block):
        dist = np.asarray(trial.distances(spec, b))
        order = np.argsort(dist, axis=1, kind="stable")[:, :kk]
        q = qxy[b]
        sq = squared_distances(q[:, 0], q[:, 1], dxy[:, 0], dxy[:, 1])
        top_r.append(db_rows[order])
        top_d.append(np.take_along_axis(dist, order, axis=1).astype(np.float64))
        top_p.append(np.take_along_axis(sq, order, axis=1) <= config.positive_radius**2)
    empty = (0, kk)
    return WholeDatabaseMatches(
        query_rows=rows,
        top_rows=np.concatenate(top_r) if top_r else np.zeros(empty, np.int64),
        top_distances=np.concatenate(top_d) if top_d else np.zeros(empty),
        top_positive=np.concatenate(top_p) if top_p else np.zeros(empty, bool),
    )
