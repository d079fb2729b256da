"""The progress of a many-session convert: the session tasks report their counts to a board (a Ray
actor), and the driver reads it into one :class:`~relattr_viz.progress.SessionProgress` row per
session for the display.

Progress is for display only: a task sends its counts fire and forget, at most twice a second, and
a board that does not answer shows no counts for a moment instead of stopping the run."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from relattr_viz.cluster.describer import RemoteDescriber
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.conversion.options import ConvertSummary
from relattr_viz.progress import ManyProgress, SessionProgress, SessionStatus

__all__ = ["BoardReporter", "ProgressBoard", "SessionRows"]

#: what the board holds of a session: (frames seen, frames in all or None, frames described)
Counts = tuple[int, int | None, int]


class ProgressBoard:
    """Per-session counts, reported by the session tasks and read by the driver (a Ray actor)."""

    def __init__(self) -> None:
        self._rows: dict[int, Counts] = {}

    def report(self, index: int, seen: int, total: int | None, described: int) -> None:
        self._rows[index] = (seen, total, described)

    def snapshot(self) -> dict[int, Counts]:
        return dict(self._rows)


@dataclass
class BoardReporter:
    """A session task's progress callback (``reporter(seen, total)``): sends the counts of session
    ``index`` to the board, at most every ``interval_s`` seconds; :meth:`send` sends them now."""

    board: Any
    index: int
    describer: RemoteDescriber | None
    interval_s: float = 0.5
    _last: float = field(default=0.0, init=False)
    _seen: int = field(default=0, init=False)
    _total: int | None = field(default=None, init=False)

    def __call__(self, seen: int, total: int | None) -> None:
        self._seen, self._total = seen, total
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            self._last = now
            self.send()

    def send(self) -> None:
        described = self.describer.frames if self.describer is not None else 0
        self.board.report.remote(self.index, self._seen, self._total, described)


class SessionRows:
    """Every session's progress row on the driver, shown to ``progress`` (when given) on each
    :meth:`show`: waiting, then running with the board's counts, then how it ended."""

    def __init__(self, jobs: Sequence[SessionJob], progress: ManyProgress | None) -> None:
        self.rows = {i: SessionProgress(j.name, "waiting") for i, j in enumerate(jobs)}
        self.progress = progress
        self.show()

    def running(self, counts: dict[int, Counts], ended: Sequence[int]) -> None:
        """The board's counts of every session that has not ended."""
        for i, (seen, total, described) in counts.items():
            if i not in ended:
                self.rows[i] = replace(
                    self.rows[i], status="running", seen=seen, total=total, described=described
                )

    def ended(
        self,
        i: int,
        status: SessionStatus,
        summary: ConvertSummary | None,
        error: str | None,
        *,
        described: bool,
    ) -> None:
        """Session ``i`` ended: with convert's summary (its final counts), or skipped or failed."""
        row = self.rows[i]
        if summary is None:
            self.rows[i] = replace(row, status=status, error=error)
            return
        from relattr_viz.sources.types import SKIP_UNREADABLE

        unreadable = summary.skipped.get(SKIP_UNREADABLE, 0)
        self.rows[i] = replace(
            row,
            status=status,
            seen=summary.frames_seen,
            total=summary.frames_seen,
            described=summary.frames_written if described else 0,
            written=summary.frames_written,
            skipped=sum(summary.skipped.values()) - unreadable,
            unreadable=unreadable,
        )

    def show(self) -> None:
        if self.progress is not None:
            self.progress([self.rows[i] for i in range(len(self.rows))])
