"""Every method on the current query: its top match, and the first correct match in its ranking.

A :class:`MethodPick` holds, for each query of a trial, one method's top match and the first
correct database image of its ranking (from a :class:`~relattr_viz.localization.TrialDetail`
explained with the whole ranking, ``k`` = the trial's database size). :class:`Explanation` bundles
what the recording shows beyond the shown method's own detail.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.errors import ConfigError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import Kind, TrialDetail
from relattr_viz.viz import paths
from relattr_viz.viz.columns import GREEN, RED, BatchTimes, Thumbnail, metres, metres_apart, send_thumbnails
from relattr_viz.viz.session import SessionView, short_name

__all__ = ["Explanation", "MatchRanks", "MethodPick", "log_first_correct", "log_method_picks"]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]

#: ``method -> (recall, precision)``, each a 1-D array of the same length
PrCurves = Mapping[str, tuple[npt.NDArray[np.floating], npt.NDArray[np.floating]]]


@dataclass(frozen=True)
class MethodPick:
    """One method on every query of a trial (entry ``i`` = query ``i`` of the trial detail).

    ``first_ranks`` is the 1-based rank of the first correct match (0: none in the lists it was
    made from), ``first_rows`` its database row (-1: none); distances are descriptor distances.
    """

    method: str
    query_rows: I64
    top_rows: I64
    top_correct: npt.NDArray[np.bool_]
    top_distances: F64
    first_ranks: I64
    first_rows: I64
    first_distances: F64

    def __post_init__(self) -> None:
        n = self.query_rows.shape[0]
        for name in (
            "top_rows",
            "top_correct",
            "top_distances",
            "first_ranks",
            "first_rows",
            "first_distances",
        ):
            if getattr(self, name).shape != (n,):
                raise ConfigError(f"method pick {self.method!r}: {name} does not have {n} entries")

    @classmethod
    def from_detail(cls, detail: TrialDetail) -> MethodPick:
        """The pick of ``detail``'s method; a first correct match is found within its lists only."""
        n = len(detail.queries)
        top_rows = np.full(n, -1, dtype=np.int64)
        top_ok = np.zeros(n, dtype=bool)
        top_d = np.full(n, np.nan)
        ranks = np.zeros(n, dtype=np.int64)
        rows = np.full(n, -1, dtype=np.int64)
        dists = np.full(n, np.nan)
        for i, q in enumerate(detail.queries):
            ok = np.asarray(q.top_correct, dtype=bool)
            if ok.size == 0:
                continue
            top_rows[i], top_ok[i], top_d[i] = int(q.top_indices[0]), bool(ok[0]), float(q.top_distances[0])
            hit = np.flatnonzero(ok)
            if hit.size:
                ranks[i] = int(hit[0]) + 1
                rows[i] = int(q.top_indices[hit[0]])
                dists[i] = float(q.top_distances[hit[0]])
        qrows = np.array([q.query_index for q in detail.queries], dtype=np.int64)
        return cls(detail.method, qrows, top_rows, top_ok, top_d, ranks, rows, dists)

    def label(self, i: int, name: str = "", away: float | None = None) -> str:
        """``rrs`` / ``wrong`` / ``1st correct #4`` / ``231 m away`` for query ``i`` (``name``: the
        method's row name, default the method; ``away``: the top match's metres from the query)."""
        r = int(self.first_ranks[i])
        if bool(self.top_correct[i]):
            verdict = "top match correct"
        else:
            verdict = f"wrong\n1st correct #{r}" if r else "wrong\nnone correct"
        tail = "" if away is None else f"\n{metres(away)} away"
        return f"{name or self.method}\n{verdict}{tail}"


@dataclass(frozen=True)
class MatchRanks:
    """The rank matrices of a trial's database rows (``rows`` ascending, ``ranks[i]`` = row
    ``rows[i]``'s ``(M, N + 1)`` matrix) and the distance (BRS or RRS) whose shares explain a match."""

    rows: I64
    ranks: npt.NDArray[np.uint8]
    kind: Kind

    def __post_init__(self) -> None:
        if self.ranks.ndim != 3 or self.ranks.shape[0] != self.rows.shape[0]:
            raise ConfigError(f"match ranks: {self.rows.shape[0]} rows but ranks of shape {self.ranks.shape}")

    def of(self, row: int) -> npt.NDArray[np.uint8] | None:
        """Database row ``row``'s rank matrix; ``None`` when it is not in the trial."""
        i = int(np.searchsorted(self.rows, row))
        return self.ranks[i] if i < self.rows.shape[0] and int(self.rows[i]) == row else None


@dataclass(frozen=True)
class Explanation:
    """What a recording shows beyond the shown method's detail (all optional).

    ``picks``: every distinct ranked method, side by side; ``row_names``: the rank matrix's rows
    (the model's attribute names); ``pr_curves``: ``method -> (recall, precision)`` for the
    PR-curve view; ``match_ranks``: the database's rank matrices, to compare the query's with its
    matches'; ``labels``: a method's row name where it is not the method itself
    (``brs-pointwise (= brs)``, see :mod:`relattr_viz.localization.twins`).
    """

    picks: tuple[MethodPick, ...] = ()
    row_names: tuple[str, ...] = ()
    pr_curves: PrCurves | None = field(default=None)
    match_ranks: MatchRanks | None = None
    labels: Mapping[str, str] = field(default_factory=dict)

    def label(self, method: str) -> str:
        return self.labels.get(method, method)

    def pick(self, method: str) -> MethodPick | None:
        return next((p for p in self.picks if p.method == method), None)

    def check(self, detail: TrialDetail) -> None:
        """Raise :class:`ConfigError` when a pick is not of ``detail``'s queries."""
        rows = np.array([q.query_index for q in detail.queries], dtype=np.int64)
        for p in self.picks:
            if not np.array_equal(p.query_rows, rows):
                raise ConfigError(f"the pick of method {p.method!r} is not of the shown trial's queries")

    def top_rows(self, sl: slice) -> set[int]:
        """Database rows of every method's top match of queries ``sl`` (their thumbnails)."""
        return {int(r) for p in self.picks for r in p.top_rows[sl] if r >= 0}


def log_method_picks(
    rec: rr.RecordingStream,
    picks: Sequence[MethodPick],
    sl: slice,
    times: BatchTimes,
    thumbs: Mapping[int, Thumbnail],
    sessions: tuple[SessionView, SessionView] | None = None,
    names: Mapping[str, str] | None = None,
) -> None:
    """Queries ``sl``: each method's top match, framed green (correct) or red, captioned with the
    method (its row name in ``names``), the rank of its first correct match and, given the
    ``sessions`` (database, queries), the match's file name and its metres from the query
    (``thumbs``: small ones, the views are narrow)."""
    names = names or {}
    for p in picks:
        idx = np.arange(p.top_rows.shape[0])[sl]
        have = idx[p.top_rows[idx] >= 0]
        sel = (have - idx[0]) if idx.size else have
        if have.size == 0:
            continue
        ths = [thumbs[int(r)] for r in p.top_rows[have]]
        colors = np.where(p.top_correct[have][:, None], GREEN, RED).astype(np.uint8)
        away: list[float | None] = [None] * have.size
        if sessions is not None:
            away = [float(x) for x in metres_apart(*sessions, p.top_rows[have], p.query_rows[have])]
        labels = [p.label(int(i), names.get(p.method, p.method), a) for i, a in zip(have, away, strict=True)]
        if sessions is not None:
            labels = [
                f"{lab}\n{short_name(sessions[0].frame_name(int(r)), 20)}"
                for lab, r in zip(labels, p.top_rows[have], strict=True)
            ]
        send_thumbnails(rec, paths.method_path(p.method), times(sel), ths, labels, colors)


def log_first_correct(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    sessions: tuple[SessionView, SessionView],
    pick: MethodPick,
    sl: slice,
    times: BatchTimes,
    thumbs: Mapping[int, Thumbnail],
) -> None:
    """Queries ``sl``: the shown method's first correct match beside its wrong top match (cleared
    where none was found), with its metres from the query (``sessions``: database, queries)."""
    database = sessions[0]
    idx = np.arange(pick.first_rows.shape[0])[sl]
    if idx.size == 0:
        return
    found = pick.first_rows[idx] >= 0
    have = idx[found]
    if have.size:
        rows = [int(r) for r in pick.first_rows[have]]
        away = metres_apart(*sessions, rows, pick.query_rows[have])
        labels = []
        for i, row, m in zip(have, rows, away, strict=True):
            r = int(pick.first_ranks[i])
            head = "#1 is correct" if r == 1 else f"1st correct: #{r}"
            cls = grid.label(int(database.class_id[row]))
            labels.append(
                f"{head} · {cls}\n{short_name(database.frame_name(row))}\n"
                f"descr. dist. {float(pick.first_distances[i]):.3g}\n{metres(float(m))} away"
            )
        colors = np.repeat(GREEN[None, :], have.size, axis=0)
        send_thumbnails(
            rec, paths.FIRST_CORRECT, times(have - idx[0]), [thumbs[r] for r in rows], labels, colors
        )
    for j in np.flatnonzero(~found):
        times.set(rec, int(j))
        rec.log(paths.FIRST_CORRECT, rr.Clear(recursive=True))
