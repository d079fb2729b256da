"""The progress of a many-session convert: the session tasks report their counts to a board (a Ray
actor), and the driver reads it into one :class:`~relattr_viz.progress.SessionProgress` row per
session for the display.

Progress is for display only: a task sends its counts at most twice a second without waiting for
the answer, and a board that does not answer shows no counts for a moment instead of stopping the
run.

The board is also how an interrupted run stops its tasks (issue 33): the driver calls
:meth:`ProgressBoard.stop`, each report's answer says so, and the task's next progress call raises
:class:`RunStopped`, which unwinds the convert (its partial file removed) and returns the session
as failed. Nothing is ever cancelled through Ray: ``ray.cancel`` of a task whose reply is on its
way aborts Ray 2.61's driver ("Tried to complete task that was not pending", exit 1), gently or
forced."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from relattr_viz.cluster.describer import RemoteDescriber
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.conversion.options import ConvertSummary
from relattr_viz.errors import RelattrError
from relattr_viz.progress import ManyProgress, SessionProgress, SessionStatus

__all__ = ["BoardReporter", "ProgressBoard", "RunStopped", "SessionRows"]

#: what the board holds of a session: (frames seen, frames in all or None, frames described)
Counts = tuple[int, int | None, int]


class RunStopped(RelattrError):
    """The driver stopped the run (it was interrupted): raised in a session task to end it."""


class ProgressBoard:
    """Per-session counts, reported by the session tasks and read by the driver (a Ray actor);
    :meth:`stop` tells the tasks to end."""

    def __init__(self) -> None:
        self._rows: dict[int, Counts] = {}
        self._stopped = False

    def report(self, index: int, seen: int, total: int | None, described: int) -> bool:
        """Record the counts; the answer is whether the run was stopped."""
        self._rows[index] = (seen, total, described)
        return self._stopped

    def snapshot(self) -> dict[int, Counts]:
        return dict(self._rows)

    def stop(self) -> None:
        self._stopped = True


@dataclass
class BoardReporter:
    """A session task's progress callback (``reporter(seen, total)``): sends the counts of session
    ``index`` to the board, at most every ``interval_s`` seconds; :meth:`send` sends them now.
    A call that sends, after the board answered that the run was stopped, raises
    :class:`RunStopped` (so a task stops within about two intervals)."""

    board: Any
    index: int
    describer: RemoteDescriber | None
    interval_s: float = 0.5
    _last: float = field(default=0.0, init=False)
    _seen: int = field(default=0, init=False)
    _total: int | None = field(default=None, init=False)
    _answer: Any = field(default=None, init=False)  # the last report's answer, not yet read

    def __call__(self, seen: int, total: int | None) -> None:
        self._seen, self._total = seen, total
        now = time.monotonic()
        if now - self._last >= self.interval_s:  # a stop is read at this pace too, not every frame
            self._last = now
            self.check_stopped()
            self.send()

    def send(self) -> None:
        described = self.describer.frames if self.describer is not None else 0
        self._answer = self.board.report.remote(self.index, self._seen, self._total, described)

    def check_stopped(self) -> None:
        """Raise :class:`RunStopped` when the last report's answer has come and says so (never
        waits; a board that failed to answer is not a stop: progress is for display only)."""
        if self._answer is None:
            return
        from relattr_viz.cluster.engine import import_ray

        ray = import_ray()
        ready, _ = ray.wait([self._answer], timeout=0)
        if not ready:
            return
        answer, self._answer = self._answer, None
        try:
            stopped = bool(ray.get(answer))
        except ray.exceptions.RayError:
            return
        if stopped:
            raise RunStopped(f"stopped: the run was interrupted (session {self.index})")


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
