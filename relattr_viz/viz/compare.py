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
from relattr_viz.localization import TrialDetail
from relattr_viz.viz import paths
from relattr_viz.viz.columns import GREEN, RED, BatchTimes, Thumbnail, send_thumbnails
from relattr_viz.viz.session import SessionView, short_name

__all__ = ["Explanation", "MethodPick", "log_first_correct", "log_method_picks"]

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

    def label(self, i: int) -> str:
        """``rrs`` / ``wrong · 1st correct #4`` for query ``i``."""
        r = int(self.first_ranks[i])
        if bool(self.top_correct[i]):
            verdict = "top match correct"
        else:
            verdict = f"wrong · 1st correct #{r}" if r else "wrong · none correct"
        return f"{self.method}\n{verdict}"


@dataclass(frozen=True)
class Explanation:
    """What a recording shows beyond the shown method's detail (all optional).

    ``picks``: every ranked method, side by side; ``row_names``: the rank matrix's rows (the
    model's attribute names); ``pr_curves``: ``method -> (recall, precision)`` for the PR-curve view.
    """

    picks: tuple[MethodPick, ...] = ()
    row_names: tuple[str, ...] = ()
    pr_curves: PrCurves | None = field(default=None)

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
    database: SessionView | None = None,
) -> None:
    """Queries ``sl``: each method's top match, framed green (correct) or red, labelled with the
    method, the rank of its first correct match and (with ``database``) the match's file name
    (``thumbs``: small ones, the views are narrow)."""
    for p in picks:
        idx = np.arange(p.top_rows.shape[0])[sl]
        have = idx[p.top_rows[idx] >= 0]
        sel = (have - idx[0]) if idx.size else have
        if have.size == 0:
            continue
        ths = [thumbs[int(r)] for r in p.top_rows[have]]
        colors = np.where(p.top_correct[have][:, None], GREEN, RED).astype(np.uint8)
        labels = [p.label(int(i)) for i in have]
        if database is not None:
            labels = [
                f"{lab}\n{short_name(database.frame_name(int(r)), 20)}"
                for lab, r in zip(labels, p.top_rows[have], strict=True)
            ]
        send_thumbnails(rec, paths.method_path(p.method), times(sel), ths, labels, colors)


def log_first_correct(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    database: SessionView,
    pick: MethodPick,
    sl: slice,
    times: BatchTimes,
    thumbs: Mapping[int, Thumbnail],
) -> None:
    """Queries ``sl``: the shown method's first correct match beside its wrong top match (cleared
    where none was found)."""
    idx = np.arange(pick.first_rows.shape[0])[sl]
    if idx.size == 0:
        return
    found = pick.first_rows[idx] >= 0
    have = idx[found]
    if have.size:
        rows = [int(r) for r in pick.first_rows[have]]
        labels = []
        for i, row in zip(have, rows, strict=True):
            r = int(pick.first_ranks[i])
            head = "#1 is correct" if r == 1 else f"first correct: #{r}"
            cls = grid.label(int(database.class_id[row]))
            labels.append(
                f"{head} · {cls}\n{short_name(database.frame_name(row))}\n"
                f"descriptor distance {float(pick.first_distances[i]):.3g}"
            )
        colors = np.repeat(GREEN[None, :], have.size, axis=0)
        send_thumbnails(
            rec, paths.FIRST_CORRECT, times(have - idx[0]), [thumbs[r] for r in rows], labels, colors
        )
    for j in np.flatnonzero(~found):
        times.set(rec, int(j))
        rec.log(paths.FIRST_CORRECT, rr.Clear(recursive=True))
