"""The progress callbacks every stage takes (the one definition of each), and the per-session row
that a many-session convert reports."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

__all__ = ["ManyProgress", "Progress", "SessionProgress", "SessionStatus", "StageProgress", "for_stage"]

#: ``progress(done, total)``; ``total`` None when it is not known yet
Progress = Callable[[int, int | None], None]
#: ``progress(stage, done, total)``: one bar per named stage
StageProgress = Callable[[str, int, int | None], None]

#: where one session of a many-session convert is
SessionStatus = Literal["waiting", "running", "converted", "skipped", "failed"]


@dataclass(frozen=True)
class SessionProgress:
    """One session of a many-session convert as the progress display sees it."""

    name: str
    status: SessionStatus
    seen: int = 0
    total: int | None = None
    described: int = 0
    written: int = 0
    skipped: int = 0
    unreadable: int = 0
    error: str | None = None


#: ``progress(rows)``: every session's row of a many-session convert, in the order of its jobs
ManyProgress = Callable[[Sequence[SessionProgress]], None]


def for_stage(progress: StageProgress | None, name: str) -> Progress:
    """A :data:`Progress` that reports to ``progress`` as stage ``name`` (nothing when None)."""

    def report(done: int, total: int | None) -> None:
        if progress is not None:
            progress(name, done, total)

    return report
