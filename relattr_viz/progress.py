"""The progress callbacks every stage takes (the one definition of each)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Progress", "StageProgress", "for_stage"]

#: ``progress(done, total)``; ``total`` None when it is not known yet
Progress = Callable[[int, int | None], None]
#: ``progress(stage, done, total)``: one bar per named stage
StageProgress = Callable[[str, int, int | None], None]


def for_stage(progress: StageProgress | None, name: str) -> Progress:
    """A :data:`Progress` that reports to ``progress`` as stage ``name`` (nothing when None)."""

    def report(done: int, total: int | None) -> None:
        if progress is not None:
            progress(name, done, total)

    return report
