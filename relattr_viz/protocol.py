"""The paper's localization protocol on arrays: sampled trials, every method, tie-aware metrics.

One trial (``docs/method.md``, "Evaluation protocol"): sample ``classes`` cells among those that
hold at least one database and one query image; draw ``prototypes`` prototype images from the
sampled cells' database images; the database is every database image in those cells, the queries
every query image in them; relevant = same cell. Each method ranks the database for each query;
the trial's score is the mean tie-aware AP over its queries (see :mod:`relattr_viz.evaluation`).

Prototypes when ``prototypes != classes``: prototype slot ``i`` belongs to sampled cell
``i mod classes`` (round-robin), and each cell's prototypes are drawn from its database images
without replacement. With fewer prototypes than classes the last cells get none; a cell that
lacks enough distinct database images raises :class:`ConfigError`.

Randomness: one ``numpy.random.Generator(seed)`` draws, trial after trial, the cells
(``choice`` without replacement) and then, cell by cell in sampled order, its prototypes. Every
method is scored on the same trials.

Methods
=========================  ==================================================================  =========
name                       what ranks the database                                              bytes
=========================  ==================================================================  =========
``brs``                    BRS on relative-attribute ranks; strengths from the context-aware   ceil(M/2)
                           ranker when ``context_strengths`` is given, else pointwise scores
``rrs``                    RRS (the paper's equation, on ranks), same strengths as ``brs``     ceil(M(N+1)/2)
``rrs-strength``           RRS double sum on the real-valued strengths, same strengths          4 M N
``brs-pointwise``          BRS with ``S = s(p_i) - s(q)`` from the per-image ``scores``         ceil(M/2)
``rrs-pointwise``          RRS on ranks, pointwise strengths (equals 2 x BRS without ties)      ceil(M(N+1)/2)
``rrs-strength-pointwise`` RRS on pointwise real strengths (= N x L1 of the raw scores)         4 M N
``abs-brs``                BRS machinery on absolute attributes: ``a_k(p_i) - a_k(q)``          ceil(K/2)
``abs-rrs``                RRS machinery on absolute attributes                                 ceil(K(N+1)/2)
``nn-feature``             nearest neighbour, L2 on the full feature vector (not compressive)   2 D
``chance``                 a uniformly random ranking (exact expected values)                   0
=========================  ==================================================================  =========

Context-aware strengths are made relative to the query by subtracting column 0 (the paper's
boundary condition ``q = 0``); a provider that already returns 0 there is unchanged.

The database includes the prototype images themselves (the paper's "every database image in the
cells"); such an item ties with the query column of its own prototype, so even for pointwise
strengths ``rrs-pointwise`` can differ from ``brs-pointwise`` by a hair (RRS = 2 x BRS holds
exactly only without ties).

Real-valued strengths are counted as float32 without the always-zero query column (``M N``
values). Recall@1 and Recall@5 are always reported; ``top_k`` is the default length of the
ranked list that :func:`explain_trial` shows. ``map_std`` is the sample standard deviation
(``ddof = 1``) across trials, 0 for a single trial.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.descriptors import (
    MAX_PROTOTYPES,
    PackedDatabase,
    bytes_per_code,
    pack_ranks,
    pointwise_strengths,
    rank_matrix,
    scan_packed,
    strength_l1_distances,
)
from relattr_viz.errors import ConfigError, DatasetError, ModelError
from relattr_viz.evaluation import chance_average_precision, chance_recall_at_k, metrics_for_block
from relattr_viz.limits import MAX_TOP_K, MAX_TRIALS, resolve_workers

__all__ = [
    "ALL_METHODS",
    "RECALL_KS",
    "ContextStrengths",
    "DescriptorSet",
    "LocalizationResults",
    "MethodTrialMetrics",
    "ProtocolConfig",
    "QueryDetail",
    "TrialDetail",
    "TrialResult",
    "TrialSample",
    "explain_trial",
    "run_protocol",
    "sample_trials",
]

ALL_METHODS: tuple[str, ...] = (
    "brs",
    "rrs",
    "rrs-strength",
    "brs-pointwise",
    "rrs-pointwise",
    "rrs-strength-pointwise",
    "abs-brs",
    "abs-rrs",
    "nn-feature",
    "chance",
)
RECALL_KS: tuple[int, int] = (1, 5)

#: ``context_strengths(query_features (Q, D), prototype_features (N, D)) -> (Q, M, N+1)``
ContextStrengths = Callable[[npt.NDArray[Any], npt.NDArray[Any]], npt.NDArray[Any]]
Progress = Callable[[int, int], None]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

# method -> (strength family, distance kind)
_SPEC: dict[str, tuple[str, str]] = {
    "brs": ("relative", "brs"),
    "rrs": ("relative", "rrs"),
    "rrs-strength": ("relative", "strength"),
    "brs-pointwise": ("pointwise", "brs"),
    "rrs-pointwise": ("pointwise", "rrs"),
    "rrs-strength-pointwise": ("pointwise", "strength"),
    "abs-brs": ("absolute", "brs"),
    "abs-rrs": ("absolute", "rrs"),
    "nn-feature": ("feature", "l2"),
    "chance": ("none", "chance"),
}


@dataclass(frozen=True)
class ProtocolConfig:
    """Numbers that define a localization experiment (written next to every result)."""

    trials: int = 100
    classes: int = 8
    prototypes: int = 8
    seed: int = 0
    methods: tuple[str, ...] = ALL_METHODS
    top_k: int = 5
    query_block: int = 256

    def __post_init__(self) -> None:
        if not 1 <= self.trials <= MAX_TRIALS:
            raise ConfigError(f"trials must be in 1..{MAX_TRIALS}, got {self.trials}")
        if self.classes < 1:
            raise ConfigError(f"classes must be >= 1, got {self.classes}")
        if self.prototypes < 1:
            raise ConfigError(f"prototypes must be >= 1, got {self.prototypes}")
        if self.prototypes > MAX_PROTOTYPES:
            raise ConfigError(
                f"prototypes = {self.prototypes} do not fit 4-bit ranks (at most {MAX_PROTOTYPES})"
            )
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
        if not 1 <= self.top_k <= MAX_TOP_K:
            raise ConfigError(f"top_k must be in 1..{MAX_TOP_K}, got {self.top_k}")
        if self.query_block < 1:
            raise ConfigError(f"query_block must be >= 1, got {self.query_block}")
        if not self.methods:
            raise ConfigError("methods is empty; name at least one of " + ", ".join(ALL_METHODS))
        unknown = [m for m in self.methods if m not in _SPEC]
        if unknown:
            raise ConfigError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(ALL_METHODS)}")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods are listed twice: {', '.join(self.methods)}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "trials": self.trials,
            "classes": self.classes,
            "prototypes": self.prototypes,
            "seed": self.seed,
            "methods": list(self.methods),
            "top_k": self.top_k,
            "query_block": self.query_block,
            "recall_ks": list(RECALL_KS),
        }


@dataclass
class DescriptorSet:
    """Per-image arrays of one session (database or queries); row ``i`` is image ``i``.

    ``classes`` is the place class (``-1`` = outside the grid: dropped, with a count).
    ``absolute`` and ``features`` may be ``None``; methods that need them then raise.
    """

    utime: npt.NDArray[np.int64]
    x: npt.NDArray[np.float64]
    y: npt.NDArray[np.float64]
    classes: npt.NDArray[np.int32]
    scores: npt.NDArray[np.float32]
    absolute: npt.NDArray[np.float32] | None = None
    features: npt.NDArray[np.float16] | None = None

    def __post_init__(self) -> None:
        n = int(np.asarray(self.classes).shape[0]) if np.asarray(self.classes).ndim == 1 else -1
        if n < 0:
            raise DatasetError(f"classes must be 1-D, got shape {np.asarray(self.classes).shape}")
        for name in ("utime", "x", "y"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n,):
                raise DatasetError(f"{name} has shape {arr.shape}, expected ({n},) like classes")
        for name in ("scores", "absolute", "features"):
            val = getattr(self, name)
            if val is None:
                continue
            arr = np.asarray(val)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise DatasetError(f"{name} has shape {arr.shape}, expected ({n}, k) like classes")

    def __len__(self) -> int:
        return int(np.asarray(self.classes).shape[0])


@dataclass(frozen=True)
class TrialSample:
    """One trial's sampled cells and prototype indices (rows of the database set)."""

    index: int
    cells: tuple[int, ...]
    prototypes: tuple[int, ...]


@dataclass(frozen=True)
class MethodTrialMetrics:
    map: float
    chance: float
    recall_at_1: float
    recall_at_5: float

    def to_dict(self) -> dict[str, float]:
        return {
            "map": self.map,
            "chance": self.chance,
            "recall_at_1": self.recall_at_1,
            "recall_at_5": self.recall_at_5,
        }


@dataclass(frozen=True)
class TrialResult:
    index: int
    cells: tuple[int, ...]
    prototypes: tuple[int, ...]
    n_database: int
    n_queries: int
    metrics: dict[str, MethodTrialMetrics]

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "cells": list(self.cells),
            "prototypes": list(self.prototypes),
            "n_database": self.n_database,
            "n_queries": self.n_queries,
            "methods": {m: v.to_dict() for m, v in self.metrics.items()},
        }


@dataclass(frozen=True)
class LocalizationResults:
    """Every trial and the per-method summary of one protocol run."""

    config: ProtocolConfig
    trials: tuple[TrialResult, ...]
    summary: dict[str, dict[str, float]]
    dropped_database: int
    dropped_queries: int
    eligible_cells: tuple[int, ...]
    context_aware: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: configuration, every trial, and ``summary`` per method."""
        return {
            "config": self.config.to_dict(),
            "context_aware": self.context_aware,
            "dropped": {"database": self.dropped_database, "queries": self.dropped_queries},
            "eligible_cells": list(self.eligible_cells),
            "trials": [t.to_dict() for t in self.trials],
            "summary": {m: dict(v) for m, v in self.summary.items()},
        }


@dataclass(frozen=True)
class QueryDetail:
    """One query of an explained trial; indices are rows of the input descriptor sets."""

    query_index: int
    query_class: int
    top_indices: npt.NDArray[np.int64]
    top_distances: npt.NDArray[np.float64]
    top_correct: npt.NDArray[np.bool_]
    average_precision: float
    rank_matrix: npt.NDArray[np.uint8]


@dataclass(frozen=True)
class TrialDetail:
    """What the visualisation shows of one trial and one method."""

    trial_index: int
    method: str
    cells: tuple[int, ...]
    prototypes: tuple[int, ...]
    queries: tuple[QueryDetail, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------------------------


def _eligible_cells(database: DescriptorSet, queries: DescriptorSet) -> npt.NDArray[np.int64]:
    dc = np.asarray(database.classes, dtype=np.int64)
    qc = np.asarray(queries.classes, dtype=np.int64)
    return np.intersect1d(np.unique(dc[dc >= 0]), np.unique(qc[qc >= 0])).astype(np.int64)


def sample_trials(
    database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig, count: int | None = None
) -> list[TrialSample]:
    """The first ``count`` (default ``config.trials``) trials drawn from ``config.seed``.

    Raises :class:`ConfigError` when fewer than ``config.classes`` cells hold both database and
    query images, or a sampled cell lacks distinct database images for its prototypes.
    """
    eligible = _eligible_cells(database, queries)
    if eligible.size < config.classes:
        raise ConfigError(
            f"only {eligible.size} cells hold both database and query images; "
            f"classes = {config.classes} needs at least that many"
        )
    dc = np.asarray(database.classes, dtype=np.int64)
    order = np.argsort(dc, kind="stable")
    sorted_c = dc[order]
    rng = np.random.default_rng(config.seed)
    total = config.trials if count is None else count
    out: list[TrialSample] = []
    for t in range(total):
        cells = rng.choice(eligible, size=config.classes, replace=False)
        slots: list[int] = [0] * config.prototypes
        for ci, cell in enumerate(cells):
            mine = list(range(ci, config.prototypes, config.classes))
            if not mine:
                continue
            lo, hi = np.searchsorted(sorted_c, [cell, cell + 1])
            members = order[lo:hi]
            if members.size < len(mine):
                raise ConfigError(
                    f"cell {int(cell)} holds {members.size} database images, "
                    f"too few for {len(mine)} distinct prototypes"
                )
            picks = rng.choice(members, size=len(mine), replace=False)
            for slot, pick in zip(mine, picks, strict=True):
                slots[slot] = int(pick)
        out.append(TrialSample(index=t, cells=tuple(int(c) for c in cells), prototypes=tuple(slots)))
    return out


# ---------------------------------------------------------------------------------------------
# Per-trial descriptors and distances
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Features:
    """float32 copies of both sessions' features and their squared norms, made once per run."""

    db: npt.NDArray[np.float32]
    q: npt.NDArray[np.float32]
    db_sqnorm: npt.NDArray[np.float32]
    q_sqnorm: npt.NDArray[np.float32]

    @classmethod
    def build(
        cls, database: DescriptorSet, queries: DescriptorSet, methods: Sequence[str]
    ) -> _Features | None:
        if "nn-feature" not in methods or database.features is None or queries.features is None:
            return None
        db = np.asarray(database.features).astype(np.float32)
        q = np.asarray(queries.features).astype(np.float32)
        return cls(db=db, q=q, db_sqnorm=(db * db).sum(axis=1), q_sqnorm=(q * q).sum(axis=1))


class _Trial:
    """Lazily computed descriptors of one trial (database and query rows in the sampled cells)."""

    def __init__(
        self,
        database: DescriptorSet,
        queries: DescriptorSet,
        sample: TrialSample,
        config: ProtocolConfig,
        context: ContextStrengths | None,
        features: _Features | None = None,
    ) -> None:
        self.features = features
        self.database = database
        self.queries = queries
        self.sample = sample
        self.config = config
        self.context = context
        cells = np.asarray(sample.cells, dtype=np.int64)
        dcls = np.asarray(database.classes, dtype=np.int64)
        qcls = np.asarray(queries.classes, dtype=np.int64)
        self.db_idx = np.nonzero(np.isin(dcls, cells))[0]
        self.q_idx = np.nonzero(np.isin(qcls, cells))[0]
        self.db_cls = dcls[self.db_idx]
        self.q_cls = qcls[self.q_idx]
        self.protos = np.asarray(sample.prototypes, dtype=np.int64)
        self._strengths: dict[tuple[str, str], F64] = {}
        self._ranks: dict[tuple[str, str], npt.NDArray[np.uint8]] = {}
        self._cache: dict[tuple[str, ...], npt.NDArray[Any]] = {}
        self._packed_db: dict[tuple[str, str], PackedDatabase] = {}

    def family_strengths(self, family: str, side: str) -> F64:
        key = (family, side)
        if key in self._strengths:
            return self._strengths[key]
        ds = self.database if side == "db" else self.queries
        idx = self.db_idx if side == "db" else self.q_idx
        if family == "relative" and self.context is not None:
            s = self._context_strengths(ds, idx)
        elif family in ("relative", "pointwise"):
            s = pointwise_strengths(np.asarray(ds.scores)[idx], np.asarray(self.database.scores)[self.protos])
        elif family == "absolute":
            if ds.absolute is None or self.database.absolute is None:
                raise ConfigError("abs-* methods need absolute attributes in both descriptor sets")
            s = pointwise_strengths(
                np.asarray(ds.absolute)[idx], np.asarray(self.database.absolute)[self.protos]
            )
        else:  # pragma: no cover - guarded by _SPEC
            raise ConfigError(f"no strengths for family {family}")
        self._strengths[key] = s
        return s

    def _context_strengths(self, ds: DescriptorSet, idx: I64) -> F64:
        assert self.context is not None
        if ds.features is None or self.database.features is None:
            raise ConfigError("the context-aware ranker needs features in both descriptor sets")
        feats = np.asarray(ds.features)
        proto_feats = np.asarray(self.database.features)[self.protos]
        n_plus = self.protos.size + 1
        blocks: list[F64] = []
        step = self.config.query_block
        for start in range(0, idx.size, step):
            out = np.asarray(self.context(feats[idx[start : start + step]], proto_feats), dtype=np.float64)
            want = min(step, idx.size - start)
            if out.ndim != 3 or out.shape[0] != want or out.shape[2] != n_plus:
                raise ModelError(
                    f"context_strengths returned shape {out.shape}, expected ({want}, M, {n_plus})"
                )
            if not np.isfinite(out).all():
                raise ModelError("context_strengths returned NaN or infinite strengths")
            # the boundary condition: strengths are relative to the query (column 0 = 0)
            blocks.append(out - out[:, :, :1])
        if not blocks:
            return np.zeros((0, 0, n_plus), dtype=np.float64)
        return np.concatenate(blocks, axis=0)

    def ranks(self, family: str, side: str) -> npt.NDArray[np.uint8]:
        key = (family, side)
        if key not in self._ranks:
            self._ranks[key] = rank_matrix(self.family_strengths(family, side))
        return self._ranks[key]

    def resolved(self, family: str) -> str:
        """``relative`` is ``pointwise`` when no context-aware ranker is given."""
        return "pointwise" if family == "relative" and self.context is None else family

    def codes(self, family: str, kind: str, side: str) -> tuple[npt.NDArray[np.uint8], int]:
        """The packed codes (the compact form) and the number of ranks in each."""
        r = self.ranks(family, side)
        flat = r[:, :, 0] if kind == "brs" else r.reshape(r.shape[0], -1)
        return pack_ranks(flat), flat.shape[1]

    def _packed(self, family: str, kind: str) -> PackedDatabase:
        key = (family, kind)
        if key not in self._packed_db:
            self._packed_db[key] = PackedDatabase.from_codes(self.codes(family, kind, "db")[0])
        return self._packed_db[key]

    def _query_codes(self, family: str, kind: str) -> npt.NDArray[np.uint8]:
        key = ("codes", family, kind, "q")
        if key not in self._cache:
            self._cache[key] = self.codes(family, kind, "q")[0]
        return self._cache[key]

    def _rows(self, attr: str, side: str, dtype: type[np.generic]) -> npt.NDArray[Any]:
        key = (attr, side, np.dtype(dtype).str)
        if key not in self._cache:
            ds = self.database if side == "db" else self.queries
            idx = self.db_idx if side == "db" else self.q_idx
            arr = getattr(ds, attr)
            if arr is None:
                raise ConfigError(f"the {attr} arrays are missing from a descriptor set")
            self._cache[key] = np.asarray(arr)[idx].astype(dtype)
        return self._cache[key]

    def distances(self, method: str, block: slice) -> npt.NDArray[Any]:
        """``(b, n_db)`` distances of query rows ``block`` of this trial for ``method``.

        BRS/RRS distances are scanned from the packed 4-bit codes (:func:`scan_packed`), so they
        are exactly what the compact descriptor gives.
        """
        family, kind = _SPEC[method]
        family = self.resolved(family)
        if kind in ("brs", "rrs"):
            return scan_packed(self._query_codes(family, kind)[block], self._packed(family, kind))
        if kind == "strength":
            if family == "pointwise":
                # S - S' = s(q') - s(q) in every prototype column: N x L1 of the raw scores.
                sq = self._rows("scores", "q", np.float64)[block]
                sd = self._rows("scores", "db", np.float64)
                return float(self.protos.size) * strength_l1_distances(sq, sd)
            s_db = self.family_strengths(family, "db")
            s_q = self.family_strengths(family, "q")[block]
            return strength_l1_distances(
                s_q[:, :, 1:].reshape(s_q.shape[0], -1), s_db[:, :, 1:].reshape(s_db.shape[0], -1)
            )
        if kind == "l2":
            if self.features is None:
                self.features = _Features.build(self.database, self.queries, ("nn-feature",))
            if self.features is None:
                raise ConfigError("nn-feature needs features in both descriptor sets")
            f = self.features
            if ("features", "db") not in self._cache:
                self._cache[("features", "db")] = f.db[self.db_idx]
            qi = self.q_idx[block]
            d2 = f.q[qi] @ self._cache[("features", "db")].T
            d2 *= -2.0
            d2 += f.q_sqnorm[qi][:, None]
            d2 += f.db_sqnorm[self.db_idx][None, :]
            out: npt.NDArray[np.float32] = np.maximum(d2, np.float32(0.0))
            return out
        raise ConfigError(f"method {method} has no distances")  # chance

    def bytes_per_descriptor(self, method: str) -> int:
        family, kind = _SPEC[method]
        if kind == "chance":
            return 0
        if kind == "l2":
            feats = self.database.features
            return 0 if feats is None else 2 * int(np.asarray(feats).shape[1])
        s = self.family_strengths(family, "db")
        m, n_plus = int(s.shape[1]), int(s.shape[2])
        if kind == "brs":
            return bytes_per_code(m)
        if kind == "rrs":
            return bytes_per_code(m * n_plus)
        return 4 * m * (n_plus - 1)


def _check_inputs(database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig) -> None:
    for name, ds in (("database", database), ("queries", queries)):
        if len(ds) == 0:
            raise DatasetError(f"the {name} descriptor set is empty")
    if np.asarray(database.scores).shape[1] != np.asarray(queries.scores).shape[1]:
        raise DatasetError(
            f"database scores have {np.asarray(database.scores).shape[1]} attributes, "
            f"queries {np.asarray(queries.scores).shape[1]}"
        )
    needs_abs = any(_SPEC[m][0] == "absolute" for m in config.methods)
    if needs_abs and (database.absolute is None or queries.absolute is None):
        raise ConfigError("abs-brs/abs-rrs need absolute attributes in both descriptor sets")
    needs_feat = "nn-feature" in config.methods
    if needs_feat and (database.features is None or queries.features is None):
        raise ConfigError("nn-feature needs features in both descriptor sets")


def _score_trial(trial: _Trial, config: ProtocolConfig) -> dict[str, MethodTrialMetrics]:
    n_db = trial.db_idx.size
    n_q = trial.q_idx.size
    num_rel = (trial.q_cls[:, None] == trial.db_cls[None, :]).sum(axis=1) if n_q else np.zeros(0, np.int64)
    chance_ap = chance_average_precision(num_rel, np.full(n_q, n_db))
    chance_mean = float(np.mean(chance_ap))
    out: dict[str, MethodTrialMetrics] = {}
    # without a context-aware ranker, brs == brs-pointwise etc.: identical distances, scored once
    done: dict[tuple[str, str], MethodTrialMetrics] = {}
    for method in config.methods:
        if _SPEC[method][1] == "chance":
            r1 = chance_recall_at_k(num_rel, np.full(n_q, n_db), 1)
            r5 = chance_recall_at_k(num_rel, np.full(n_q, n_db), 5)
            out[method] = MethodTrialMetrics(chance_mean, chance_mean, float(r1.mean()), float(r5.mean()))
            continue
        dedupe_key = (trial.resolved(_SPEC[method][0]), _SPEC[method][1])
        if dedupe_key in done:
            out[method] = done[dedupe_key]
            continue
        aps: list[F64] = []
        hits: dict[int, list[F64]] = {k: [] for k in RECALL_KS}
        for start in range(0, n_q, config.query_block):
            block = slice(start, min(start + config.query_block, n_q))
            dist = trial.distances(method, block)
            rel = trial.q_cls[block][:, None] == trial.db_cls[None, :]
            ap, rec = metrics_for_block(dist, rel, RECALL_KS)
            aps.append(ap)
            for k in RECALL_KS:
                hits[k].append(rec[k])
        out[method] = MethodTrialMetrics(
            map=float(np.concatenate(aps).mean()),
            chance=chance_mean,
            recall_at_1=float(np.concatenate(hits[1]).mean()),
            recall_at_5=float(np.concatenate(hits[5]).mean()),
        )
        done[dedupe_key] = out[method]
    return out


def _run_trial(
    database: DescriptorSet,
    queries: DescriptorSet,
    sample: TrialSample,
    config: ProtocolConfig,
    context_strengths: ContextStrengths | None,
    features: _Features | None,
) -> tuple[TrialResult, dict[str, int]]:
    trial = _Trial(database, queries, sample, config, context_strengths, features)
    metrics = _score_trial(trial, config)
    result = TrialResult(
        index=sample.index,
        cells=sample.cells,
        prototypes=sample.prototypes,
        n_database=int(trial.db_idx.size),
        n_queries=int(trial.q_idx.size),
        metrics=metrics,
    )
    return result, {m: trial.bytes_per_descriptor(m) for m in config.methods}


def run_protocol(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    context_strengths: ContextStrengths | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
) -> LocalizationResults:
    """Run ``config.trials`` trials of every method in ``config.methods`` on the same samples.

    Trials are independent and are scored on ``workers`` threads (default: one per core; the
    heavy work releases the GIL). The samples are drawn up front from the seed and the results
    are kept in trial order, so they do not depend on ``workers``. ``context_strengths`` is then
    called from several threads at once. ``progress(done, total)`` is called, from the calling
    thread, after each trial.
    """
    wanted = resolve_workers(workers)
    _check_inputs(database, queries, config)
    samples = sample_trials(database, queries, config)
    features = _Features.build(database, queries, config.methods)
    n_workers = min(wanted, len(samples))
    results: list[TrialResult] = []
    bytes_per: dict[str, int] = {}
    if n_workers == 1:
        for sample in samples:
            result, bytes_per = _run_trial(database, queries, sample, config, context_strengths, features)
            results.append(result)
            if progress is not None:
                progress(len(results), len(samples))
    else:
        with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="relattr-trial") as pool:
            futures = [
                pool.submit(_run_trial, database, queries, sample, config, context_strengths, features)
                for sample in samples
            ]
            try:
                for done, future in enumerate(as_completed(futures), start=1):
                    future.result()  # re-raises a trial's error here, at once
                    if progress is not None:
                        progress(done, len(samples))
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
            for future in futures:
                result, bytes_per = future.result()
                results.append(result)
    summary: dict[str, dict[str, float]] = {}
    for m in config.methods:
        maps = np.array([t.metrics[m].map for t in results])
        summary[m] = {
            "map_mean": float(maps.mean()),
            "map_std": float(maps.std(ddof=1)) if maps.size > 1 else 0.0,
            "chance_mean": float(np.mean([t.metrics[m].chance for t in results])),
            "recall_at_1": float(np.mean([t.metrics[m].recall_at_1 for t in results])),
            "recall_at_5": float(np.mean([t.metrics[m].recall_at_5 for t in results])),
            "bytes_per_descriptor": float(bytes_per[m]),
        }
    dc = np.asarray(database.classes)
    qc = np.asarray(queries.classes)
    return LocalizationResults(
        config=config,
        trials=tuple(results),
        summary=summary,
        dropped_database=int((dc < 0).sum()),
        dropped_queries=int((qc < 0).sum()),
        eligible_cells=tuple(int(c) for c in _eligible_cells(database, queries)),
        context_aware=context_strengths is not None,
    )


def explain_trial(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial_index: int,
    method: str,
    k: int | None = None,
    context_strengths: ContextStrengths | None = None,
    query_subset: Sequence[int] | None = None,
) -> TrialDetail:
    """Per-query detail of one trial for one method (for the visualisation stage).

    The shown top-``k`` (default ``config.top_k``) list breaks ties by database row (stable
    sort); the AP is the tie-aware one. The rank matrix is the method's own (relative or
    absolute); ``nn-feature`` shows the relative-attribute one. ``query_subset`` restricts the
    output to those positions among the trial's queries.
    """
    if method not in _SPEC:
        raise ConfigError(f"unknown method {method}; known: {', '.join(ALL_METHODS)}")
    if method == "chance":
        raise ConfigError("the chance method has no ranking to explain")
    if not 0 <= trial_index < config.trials:
        raise ConfigError(f"trial {trial_index} is not in 0..{config.trials - 1}")
    kk = config.top_k if k is None else k
    if kk < 1:
        raise ConfigError(f"k must be >= 1, got {kk}")
    _check_inputs(
        database,
        queries,
        ProtocolConfig(
            trials=config.trials,
            classes=config.classes,
            prototypes=config.prototypes,
            seed=config.seed,
            methods=(method,),
            top_k=config.top_k,
            query_block=config.query_block,
        ),
    )
    sample = sample_trials(database, queries, config, count=trial_index + 1)[trial_index]
    trial = _Trial(database, queries, sample, config, context_strengths)
    family = _SPEC[method][0]
    rank_family = "relative" if family == "feature" else family
    q_ranks = trial.ranks(rank_family, "q")
    positions = range(trial.q_idx.size) if query_subset is None else list(query_subset)
    details: list[QueryDetail] = []
    for pos in positions:
        if not 0 <= pos < trial.q_idx.size:
            raise ConfigError(f"query position {pos} is not in 0..{trial.q_idx.size - 1}")
        dist = np.asarray(trial.distances(method, slice(pos, pos + 1)))[0]
        rel = trial.db_cls == trial.q_cls[pos]
        ap, _ = metrics_for_block(dist[None, :], rel[None, :], ())
        order = np.argsort(dist, kind="stable")[:kk]
        details.append(
            QueryDetail(
                query_index=int(trial.q_idx[pos]),
                query_class=int(trial.q_cls[pos]),
                top_indices=trial.db_idx[order].astype(np.int64),
                top_distances=dist[order].astype(np.float64),
                top_correct=rel[order],
                average_precision=float(ap[0]),
                rank_matrix=q_ranks[pos].copy(),
            )
        )
    return TrialDetail(
        trial_index=trial_index,
        method=method,
        cells=sample.cells,
        prototypes=sample.prototypes,
        queries=tuple(details),
    )
