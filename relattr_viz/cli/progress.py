"""Progress on stderr: bars on a terminal, plain lines every few seconds elsewhere (logs, pipes)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from relattr_viz.cli.report import say

__all__ = ["PROGRESS_SECONDS_ENV", "_PlainProgress", "clock", "progress", "staged_progress"]

#: Seconds between the plain progress lines printed when stderr is not a terminal.
PROGRESS_SECONDS_ENV = "RELATTR_VIZ_PROGRESS_SECONDS"
_PROGRESS_SECONDS = 10.0


def clock(seconds: float) -> str:
    """``h:mm:ss``."""
    m, sec = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def _progress_interval() -> float:
    try:
        value = float(os.environ.get(PROGRESS_SECONDS_ENV, _PROGRESS_SECONDS))
    except ValueError:
        return _PROGRESS_SECONDS
    return value if value >= 0 else _PROGRESS_SECONDS


class _PlainProgress:
    """Progress as plain stderr lines, one every ``interval`` seconds, for logs and pipes.

    Nothing is printed for a stage shorter than ``interval``; a stage that printed a line prints
    one more when it completes.
    """

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = interval
        self.clock = clock
        self.started: dict[str, float] = {}
        self.printed: dict[str, float] = {}
        self.finished: set[str] = set()

    def line(self, stage: str, done: int, total: int | None) -> str | None:
        """The line to print now, or None when none is due."""
        now = self.clock()
        t0 = self.started.setdefault(stage, now)
        if stage in self.finished:
            return None
        finished = total is not None and done >= total
        due = now - self.printed.get(stage, t0) >= self.interval
        if not due and not (finished and stage in self.printed):
            return None
        self.printed[stage] = now
        if finished:
            self.finished.add(stage)
        elapsed = now - t0
        text = f"{stage}: {done}" + (f"/{total}" if total is not None else "")
        if total:
            text += f" ({100 * done / total:.0f} %)"
        text += f", {clock(elapsed)} elapsed"
        if total and 0 < done < total:
            text += f", ETA {clock(elapsed / done * (total - done))}"
        return text

    def __call__(self, stage: str, done: int, total: int | None) -> None:
        text = self.line(stage, done, total)
        if text is not None:
            say(text, err=True)


@contextmanager
def staged_progress() -> Iterator[Callable[[str, int, int | None], None]]:
    """One progress bar per stage (``progress(stage, done, total)``) on a terminal; elsewhere
    (a log, a pipe, a scheduler) a plain line with the count and an ETA every few seconds."""
    if not sys.stderr.isatty():
        yield _PlainProgress(_progress_interval())
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns) as bar:
        tasks: dict[str, TaskID] = {}

        def update(stage: str, done: int, total: int | None) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield update


@contextmanager
def progress(description: str) -> Iterator[Callable[[int, int | None], None]]:
    """A single progress bar (``progress(done, total)``)."""
    with staged_progress() as staged:
        yield lambda done, total: staged(description, done, total)
