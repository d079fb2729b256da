"""One trial's descriptors and distances: strengths, rank matrices, packed codes, scans.

Context-aware strengths are made relative to the query by subtracting column 0 (the paper's
boundary condition ``q = 0``); a provider that already returns 0 there is unchanged. BRS and RRS
codes come from :func:`~relattr_viz.descriptors.brs_code` / :func:`~relattr_viz.descriptors.rrs_code`
and are scanned packed, so their distances are exactly what the compact descriptors give.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.codes import DatabaseView
from relattr_viz.descriptors import (
    brs_code,
    bytes_per_code,
    pointwise_strengths,
    rank_matrix,
    rrs_code,
    strength_l1_distances,
)
from relattr_viz.errors import ConfigError, ModelError
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet
from relattr_viz.localization.methods import Family, Kind, MethodSpec, method_spec
from relattr_viz.localization.metric_space import squared_distances
from relattr_viz.localization.positives import PlaceIndex
from relattr_viz.localization.sampling import TrialSample
from relattr_viz.packed_scan import PackedDatabase, scan_packed

__all__ = ["FeatureCache", "Trial"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
#: which session a row set comes from: the database
DB = "db"
#: which session a row set comes from: the queries
Q = "q"


@dataclass(frozen=True)
class FeatureCache:
    """float32 copies of both sessions' features and their squared norms, made once per run;
    ``external``: the same of each imported descriptor that a method of the run ranks by L2."""

    db: npt.NDArray[np.float32]
    q: npt.NDArray[np.float32]
    db_sqnorm: npt.NDArray[np.float32]
    q_sqnorm: npt.NDArray[np.float32]
    external: dict[str, FeatureCache] = field(default_factory=dict)

    @classmethod
    def _of(cls, database: DescriptorSet | None, queries: DescriptorSet | None) -> FeatureCache:
        """The cache of two sets' ``features`` (empty when either has none, or for None)."""
        if database is None or queries is None or database.features is None or queries.features is None:
            empty = np.zeros((0, 0), dtype=np.float32)
            none = np.zeros(0, dtype=np.float32)
            return cls(db=empty, q=empty, db_sqnorm=none, q_sqnorm=none)
        db = np.asarray(database.features).astype(np.float32)
        q = np.asarray(queries.features).astype(np.float32)
        return cls(db=db, q=q, db_sqnorm=(db * db).sum(axis=1), q_sqnorm=(q * q).sum(axis=1))

    @classmethod
    def build(
        cls, database: DescriptorSet, queries: DescriptorSet, methods: tuple[str, ...]
    ) -> FeatureCache | None:
        specs = [method_spec(m) for m in methods]
        sources = list(dict.fromkeys(s.source for s in specs if s.kind is Kind.L2))
        if not sources or (sources == [None] and (database.features is None or queries.features is None)):
            return None
        own = cls._of(database, queries) if None in sources else cls._of(None, None)
        for source in sources:
            if source is not None:
                own.external[source] = cls._of(database.for_source(source), queries.for_source(source))
        return own

    def of(self, source: str | None) -> FeatureCache:
        """The cache of ``source``'s vectors (None: the session's own features)."""
        if source is None:
            return self
        if source not in self.external:
            raise ConfigError(f"ext-{source} needs the imported descriptor {source} in both sets")
        return self.external[source]


class Trial:
    """Lazily computed descriptors of one trial (database and query rows in the sampled cells)."""

    def __init__(
        self,
        database: DescriptorSet,
        queries: DescriptorSet,
        sample: TrialSample,
        config: ProtocolConfig,
        context: ContextStrengths | None,
        features: FeatureCache | None = None,
        codes: CodeBook | None = None,
        rows: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    ) -> None:
        self.features = features
        #: the run's fitted codes (equal-bytes methods); a trial made alone fits its own on use
        self.codebook = codes
        self.database = database
        self.queries = queries
        self.sample = sample
        self.config = config
        self.context = context
        cells = np.asarray(sample.cells, dtype=np.int64)
        dcls = np.asarray(database.classes, dtype=np.int64)
        qcls = np.asarray(queries.classes, dtype=np.int64)
        if rows is None:  # the paper's trial: every row in the sampled cells
            self.db_idx = np.nonzero(np.isin(dcls, cells))[0]
            self.q_idx = np.nonzero(np.isin(qcls, cells))[0]
        else:
            self.db_idx, self.q_idx = (np.asarray(r, dtype=np.int64).reshape(-1) for r in rows)
        self.db_cls = dcls[self.db_idx]
        self.q_cls = qcls[self.q_idx]
        self.protos = np.asarray(sample.prototypes, dtype=np.int64)
        self._strengths: dict[tuple[Family, str], F64] = {}
        self._ranks: dict[tuple[Family, str], npt.NDArray[np.uint8]] = {}
        self._cache: dict[tuple[Any, ...], npt.NDArray[Any]] = {}
        self._packed_db: dict[tuple[Family, Kind], PackedDatabase] = {}
        self._code_views: dict[str, DatabaseView] = {}
        self._places: PlaceIndex | None = None

    @property
    def metric_positions(self) -> bool:
        """Whether positives are by radius (real positions): False where both sets carry place
        ids (made-up positions: positives by place, errors in metres undefined)."""
        return self.database.places is None or self.queries.places is None

    @classmethod
    def from_rows(
        cls,
        database: DescriptorSet,
        queries: DescriptorSet,
        database_rows: npt.ArrayLike,
        query_rows: npt.ArrayLike,
        prototypes: npt.ArrayLike,
        config: ProtocolConfig,
        context: ContextStrengths | None,
        features: FeatureCache | None = None,
        codes: CodeBook | None = None,
    ) -> Trial:
        """A trial on explicit row sets instead of sampled cells (the whole-database protocol):
        ``database_rows`` and ``query_rows`` are rows of the two sets, ``prototypes`` database rows.
        Every method of the table computes its distances here exactly as in a paper's trial."""
        protos = tuple(int(p) for p in np.asarray(prototypes, dtype=np.int64).reshape(-1))
        sample = TrialSample(index=-1, cells=(), prototypes=protos)
        return cls(
            database, queries, sample, config, context, features, codes, rows=(database_rows, query_rows)
        )

    def xy(self, side: str) -> F64:
        """``(n, 2)`` positions (metres, the sessions' local frame) of one side's trial rows."""
        key = ("xy", side)
        if key not in self._cache:
            self._cache[key] = np.stack(
                [self._rows("x", side, np.float64), self._rows("y", side, np.float64)], 1
            )
        return self._cache[key]

    def positives(self, block: slice) -> npt.NDArray[np.bool_]:
        """``(b, n_db)``: which database frames lie within the positive radius of query rows ``block``,
        or share a place id with them where both sets carry place ids (made once per block and
        shared by every method: ``Q x n_db`` bytes for the trial)."""
        key = ("positives", block.start, block.stop)
        db_places, q_places = self.database.places, self.queries.places
        if key not in self._cache and db_places is not None and q_places is not None:
            if self._places is None:
                self._places = PlaceIndex(db_places, self.db_idx)
            self._cache[key] = self._places.positives(q_places.take(self.q_idx[block]))
        if key not in self._cache:
            q, d = self.xy(Q)[block], self.xy(DB)
            sq = squared_distances(q[:, 0], q[:, 1], d[:, 0], d[:, 1])
            self._cache[key] = sq <= self.config.positive_radius**2
        return self._cache[key]

    def metric_queries(self) -> int:
        """How many of the trial's queries have a database frame within the positive radius."""
        step = self.config.query_block
        n = self.q_idx.size
        return sum(
            int(self.positives(slice(s, min(s + step, n))).any(axis=1).sum()) for s in range(0, n, step)
        )

    def _side(self, side: str) -> tuple[DescriptorSet, I64]:
        return (self.database, self.db_idx) if side == DB else (self.queries, self.q_idx)

    def family_strengths(self, family: Family, side: str) -> F64:
        key = (family, side)
        if key in self._strengths:
            return self._strengths[key]
        ds, idx = self._side(side)
        if family is Family.RELATIVE and self.context is not None:
            s = self._context_strengths(ds, idx)
        elif family in (Family.RELATIVE, Family.POINTWISE):
            s = pointwise_strengths(np.asarray(ds.scores)[idx], np.asarray(self.database.scores)[self.protos])
        elif family is Family.ABSOLUTE:
            if ds.absolute is None or self.database.absolute is None:
                raise ConfigError("abs-* methods need absolute attributes in both descriptor sets")
            s = pointwise_strengths(
                np.asarray(ds.absolute)[idx], np.asarray(self.database.absolute)[self.protos]
            )
        else:  # pragma: no cover - guarded by the method table
            raise ConfigError(f"no strengths for family {family.value}")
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

    def ranks(self, family: Family, side: str) -> npt.NDArray[np.uint8]:
        key = (family, side)
        if key not in self._ranks:
            self._ranks[key] = rank_matrix(self.family_strengths(family, side))
        return self._ranks[key]

    def resolved(self, family: Family) -> Family:
        """``relative`` is ``pointwise`` when no context-aware ranker is given."""
        return Family.POINTWISE if family is Family.RELATIVE and self.context is None else family

    def codes(self, family: Family, kind: Kind, side: str) -> npt.NDArray[np.uint8]:
        """The packed codes (the compact form) of one side's rows."""
        code = brs_code if kind is Kind.BRS else rrs_code
        return code(self.ranks(family, side))

    def _packed(self, family: Family, kind: Kind) -> PackedDatabase:
        key = (family, kind)
        if key not in self._packed_db:
            self._packed_db[key] = PackedDatabase.from_codes(self.codes(family, kind, DB))
        return self._packed_db[key]

    def _query_codes(self, family: Family, kind: Kind) -> npt.NDArray[np.uint8]:
        key = ("codes", family, kind, Q)
        if key not in self._cache:
            self._cache[key] = self.codes(family, kind, Q)
        return self._cache[key]

    def _rows(self, attr: str, side: str, dtype: type[np.generic]) -> npt.NDArray[Any]:
        key = (attr, side, np.dtype(dtype).str)
        if key not in self._cache:
            ds, idx = self._side(side)
            arr = getattr(ds, attr)
            if arr is None:
                raise ConfigError(f"the {attr} arrays are missing from a descriptor set")
            self._cache[key] = np.asarray(arr)[idx].astype(dtype)
        return self._cache[key]

    def distances(self, method: str | MethodSpec, block: slice) -> npt.NDArray[Any]:
        """``(b, n_db)`` distances of query rows ``block`` of this trial for ``method``."""
        spec = method if isinstance(method, MethodSpec) else method_spec(method)
        family = self.resolved(spec.family)
        if spec.kind in (Kind.BRS, Kind.RRS):
            return scan_packed(self._query_codes(family, spec.kind)[block], self._packed(family, spec.kind))
        if spec.kind is Kind.STRENGTH:
            return self._strength_distances(family, block)
        if spec.kind is Kind.L2:
            return self._feature_distances(spec, block)
        if spec.kind is Kind.CODE:
            return self._code_distances(spec, block)
        raise ConfigError(f"method {spec.name} has no distances")  # chance

    def _codes(self) -> CodeBook:
        if self.codebook is None:
            self.codebook = CodeBook(self.database, self.queries, self.config.prototypes, self.config.seed)
        return self.codebook

    def _code_distances(self, spec: MethodSpec, block: slice) -> npt.NDArray[Any]:
        """A fitted code's distances: the run's codes of this trial's rows (Hamming or ADC)."""
        encoded = self._codes().encoded(spec)
        if spec.name not in self._code_views:
            self._code_views[spec.name] = encoded.database_view(self.db_idx)
        return encoded.distances(self.q_idx[block], self._code_views[spec.name])

    def _strength_distances(self, family: Family, block: slice) -> F64:
        if family is Family.POINTWISE:
            # S - S' = s(q') - s(q) in every prototype column: N x L1 of the raw scores.
            sq = self._rows("scores", Q, np.float64)[block]
            sd = self._rows("scores", DB, np.float64)
            return float(self.protos.size) * strength_l1_distances(sq, sd)
        s_db = self.family_strengths(family, DB)
        s_q = self.family_strengths(family, Q)[block]
        return strength_l1_distances(
            s_q[:, :, 1:].reshape(s_q.shape[0], -1), s_db[:, :, 1:].reshape(s_db.shape[0], -1)
        )

    def _feature_distances(self, spec: MethodSpec, block: slice) -> npt.NDArray[np.float32]:
        """Squared L2 on the full vectors: the session's features, or the imported descriptor
        ``spec.source``'s."""
        if self.features is None or (spec.source is not None and spec.source not in self.features.external):
            self.features = FeatureCache.build(self.database, self.queries, (spec.name,))
        if self.features is None:
            raise ConfigError("nn-feature needs features in both descriptor sets")
        f = self.features.of(spec.source)
        key = ("features", spec.source, DB)
        if key not in self._cache:
            self._cache[key] = f.db[self.db_idx]
        qi = self.q_idx[block]
        d2 = f.q[qi] @ self._cache[key].T
        d2 *= -2.0
        d2 += f.q_sqnorm[qi][:, None]
        d2 += f.db_sqnorm[self.db_idx][None, :]
        out: npt.NDArray[np.float32] = np.maximum(d2, np.float32(0.0))
        return out

    def bytes_per_descriptor(self, method: str) -> int:
        spec = method_spec(method)
        if spec.kind is Kind.CHANCE:
            return 0
        if spec.kind is Kind.L2:  # as stored: the features at float16, an import in its own dtype
            feats = self.database.for_source(spec.source).features
            if feats is None:
                return 0
            arr = np.asarray(feats)
            return (2 if spec.source is None else arr.itemsize) * int(arr.shape[1])
        if spec.kind is Kind.CODE:
            return self._codes().encoded(spec).nbytes  # from the encoded codes themselves
        s = self.family_strengths(spec.family, DB)
        m, n_plus = int(s.shape[1]), int(s.shape[2])
        if spec.kind is Kind.BRS:
            return bytes_per_code(m)
        if spec.kind is Kind.RRS:
            return bytes_per_code(m * n_plus)
        return 4 * m * (n_plus - 1)
