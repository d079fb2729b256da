"""A fitted code applied to two sessions: database codes encoded once, queries prepared once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.codes._fit import FittedCode, Scheme, fit_code
from relattr_viz.errors import ConfigError
from relattr_viz.packed_scan import PackedDatabase

__all__ = ["DatabaseView", "EncodedSet", "score_code"]

F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class DatabaseView:
    """Some database rows in the form a scan reads: packed codes, or decoded vectors (L2 codes)."""

    packed: PackedDatabase | None
    decoded: F32 | None
    sqnorm: F32 | None


@dataclass(frozen=True)
class EncodedSet:
    """``code`` applied to every row of a database and a query set (each encoded once).

    ``codes`` is the database's ``(n, nbytes)`` uint8 codes: :attr:`nbytes` is read from them.
    """

    code: FittedCode
    codes: npt.NDArray[np.uint8]
    queries: npt.NDArray[Any]

    @classmethod
    def build(cls, code: FittedCode, database: npt.ArrayLike, queries: npt.ArrayLike) -> EncodedSet:
        return cls(code=code, codes=code.encode(database), queries=code.prepare_queries(queries))

    @property
    def nbytes(self) -> int:
        """Bytes per database image, from the encoded codes themselves."""
        return int(self.codes.shape[1])

    def database_view(self, rows: I64 | None = None) -> DatabaseView:
        """The database rows ``rows`` (all when None) ready to scan."""
        codes = self.codes if rows is None else self.codes[np.asarray(rows, dtype=np.int64)]
        if self.code.scheme in (Scheme.SQ8, Scheme.FLOAT16):
            dec = self.code.decode(codes)
            return DatabaseView(None, dec, np.einsum("ij,ij->i", dec, dec))
        return DatabaseView(PackedDatabase.from_codes(codes), None, None)

    def distances(self, query_rows: I64 | slice, view: DatabaseView) -> npt.NDArray[Any]:
        """``(Q, n)`` distances of the query rows to the database view: Hamming (uint16) for the
        sign codes, asymmetric squared L2 (float32) for the others."""
        prepared = self.queries[query_rows]
        if view.packed is not None:
            return self.code.distances(prepared, view.packed)
        if view.decoded is None or view.sqnorm is None:  # pragma: no cover - built by database_view
            raise ConfigError("an empty database view")
        q = np.asarray(prepared, dtype=np.float32)
        d2 = q @ view.decoded.T
        d2 *= -2.0
        d2 += np.einsum("ij,ij->i", q, q)[:, None]
        d2 += view.sqnorm[None, :]
        out: F32 = np.maximum(d2, np.float32(0.0))
        return out


def score_code(
    scheme: Scheme | str,
    nbytes: int,
    database: npt.ArrayLike,
    queries: npt.ArrayLike,
    train: npt.ArrayLike | None = None,
    seed: int = 0,
) -> tuple[EncodedSet, npt.NDArray[Any]]:
    """Fit a code (on ``train``; default: the database, "fit on the map"), encode both sets and
    return them with the ``(n_queries, n_database)`` distance matrix (lower = more alike).

    The one call the compression frontier needs per scheme and size: ``score_code("pq", 5, db,
    q)``, ``score_code("int8", 0, db, q)``. The size is ``encoded.nbytes``.
    """
    fit_on = database if train is None else train
    what = "database session" if train is None else "given training set"
    code = fit_code(scheme, nbytes, fit_on, seed=seed, info={"fit": what})
    encoded = EncodedSet.build(code, database, queries)
    n_q = int(np.asarray(encoded.queries).shape[0])
    return encoded, encoded.distances(slice(0, n_q), encoded.database_view())
