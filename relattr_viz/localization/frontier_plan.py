"""The frontier's checks before any work, and the work of each of its runs (for an honest ETA).

:func:`check_frontier_draws` draws, for every N the sweep will use, the class protocol's trials
exactly as its runs will (:func:`~relattr_viz.localization.sampling.sample_trials`, same seed and
rule) and the whole-database prototypes; any N that cannot be drawn stops the sweep before its
first run, in one line naming ``--prototype-range`` (or ``--prototypes``) and ``--classes``.
Drawing is a few thousand seeded choices: milliseconds, against minutes of scoring.

:class:`WorkMeter` reports the sweep's progress in shares of its whole work, counted as query x
database pairs scored per method (a class-protocol trial: the queries and the database images of
its sampled cells; a whole-database run: every kept query against every positioned database
image, once per prototype draw for the methods with prototypes), so a run that scores ten times
more pairs moves the bar ten times further and the ETA stays honest between runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.inputs import DescriptorSet
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.sampling import TrialSample, eligible_cells, sample_trials
from relattr_viz.localization.wholedb import positioned_rows
from relattr_viz.progress import Progress

__all__ = [
    "WORK_STEPS",
    "WorkMeter",
    "check_frontier_draws",
    "class_run_work",
    "run_works",
    "spans",
    "whole_run_work",
]

#: the steps of the sweep's progress bar (its total)
WORK_STEPS = 1000


def spans(values: Sequence[int]) -> str:
    """``2-8,11,13-15``: sorted numbers with their runs joined (as ``--prototype-range`` reads)."""
    out: list[str] = []
    ns = sorted(set(values))
    i = 0
    while i < len(ns):
        j = i
        while j + 1 < len(ns) and ns[j + 1] == ns[j] + 1:
            j += 1
        out.append(str(ns[i]) if i == j else f"{ns[i]}-{ns[j]}")
        i = j + 1
    return ",".join(out)


def _cell_counts(database: DescriptorSet, cells: np.ndarray) -> np.ndarray:
    dc = np.asarray(database.classes, dtype=np.int64)
    return np.array([int((dc == c).sum()) for c in cells], dtype=np.int64)


def _refusal(
    database: DescriptorSet,
    queries: DescriptorSet,
    protocol: ProtocolConfig,
    prototype_range: Sequence[int],
    failed: list[int],
    why: str,
) -> ConfigError:
    cells = eligible_cells(database, queries)
    counts = _cell_counts(database, cells)
    classes = protocol.classes
    fewest = int(counts.min())
    small = int(cells[int(np.argmin(counts))])
    safe = classes * fewest  # each sampled cell gives at most ceil(N / classes) prototypes
    in_range = [n for n in failed if n in prototype_range]
    asked = (
        f"{option_flag('prototype_range')} {spans(prototype_range)}"
        if in_range
        else f"{option_flag('prototypes')} {protocol.prototypes}"
    )
    return ConfigError(
        f"{asked} cannot be drawn with {option_flag('classes')} {classes} at N = {spans(failed)} "
        f"({why}); {cells.size} cells hold both sessions' images, the fewest database images in one "
        f"is {fewest} (cell {small}), so N up to {safe} always works; lower the N or raise "
        f"{option_flag('classes')} (up to {cells.size}) so that each cell gives fewer prototypes"
    )


def check_frontier_draws(
    database: DescriptorSet,
    queries: DescriptorSet,
    protocol: ProtocolConfig,
    prototype_range: Sequence[int],
    whole: bool,
) -> dict[int, list[TrialSample]]:
    """Every N of the sweep (``protocol.prototypes`` and ``prototype_range``) drawn as its runs
    will draw it (the whole-database prototypes too when ``whole``); :class:`ConfigError` naming
    the options when some N cannot be. Returns each N's class-protocol trials."""
    drawn: dict[int, list[TrialSample]] = {}
    failed: list[int] = []
    why = ""
    for n in dict.fromkeys((protocol.prototypes, *prototype_range)):
        try:
            drawn[n] = sample_trials(database, queries, replace(protocol, prototypes=n))
        except ConfigError as exc:
            if eligible_cells(database, queries).size < protocol.classes:
                raise  # too few cells for --classes at any N: sampling's own message says so
            failed.append(n)
            why = why or str(exc)
    if failed:
        raise _refusal(database, queries, protocol, prototype_range, failed, why)
    if whole:
        _check_whole_draws(database, max((protocol.prototypes, *prototype_range)), prototype_range)
    return drawn


def _check_whole_draws(database: DescriptorSet, wanted: int, prototype_range: Sequence[int]) -> None:
    have = int(positioned_rows(database).size)
    if have < wanted:
        raise ConfigError(
            f"{option_flag('prototype_range')} {spans(prototype_range)} needs {wanted} distinct "
            f"prototypes for the whole-database protocol, and only {have} database images have a "
            f"position; lower the N (this does not depend on {option_flag('classes')})"
        )


def class_run_work(database: DescriptorSet, queries: DescriptorSet, samples: list[TrialSample]) -> int:
    """Query x database pairs one method scores over ``samples`` (the class protocol's trials)."""
    dc = np.bincount(np.asarray(database.classes)[np.asarray(database.classes) >= 0])
    qc = np.bincount(np.asarray(queries.classes)[np.asarray(queries.classes) >= 0])
    total = 0
    for s in samples:
        cells = np.asarray(s.cells, dtype=np.int64)
        total += int(dc[cells[cells < dc.size]].sum()) * int(qc[cells[cells < qc.size]].sum())
    return max(total, 1)


def whole_run_work(
    database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig, draws: int
) -> int:
    """Query x database pairs a whole-database run scores (methods with prototypes on each draw)."""
    per = int(positioned_rows(database).size) * int(positioned_rows(queries).size)
    units = sum(draws if method_spec(m).uses_prototypes else 1 for m in config.methods)
    return max(per * units, 1)


class WorkMeter:
    """The sweep's progress as ``WORK_STEPS`` steps of its whole work, run by run: ``part(i)`` is
    the progress callback of run ``i`` (weight ``works[i]``), fed by that run's own counts."""

    def __init__(self, report: Progress, works: Sequence[int]) -> None:
        self.report = report
        self.works = [max(int(w), 1) for w in works]
        self.total = float(sum(self.works))
        self.before = [float(sum(self.works[:i])) for i in range(len(self.works))]
        self.shown = -1

    def _show(self, work: float) -> None:
        step = min(WORK_STEPS, int(WORK_STEPS * work / self.total))
        if step != self.shown:
            self.shown = step
            self.report(step, WORK_STEPS)

    def start(self) -> None:
        self._show(0.0)

    def part(self, index: int) -> Progress:
        def report(done: int, total: int | None) -> None:
            share = done / total if total else 0.0
            self._show(self.before[index] + share * self.works[index])

        return report

    def finished(self, index: int) -> None:
        self._show(self.before[index] + self.works[index])


def run_works(
    database: DescriptorSet,
    queries: DescriptorSet,
    protocol: ProtocolConfig,
    whole_draws: int | None,
    jobs: Sequence[tuple[int, tuple[str, ...]]],
    drawn: dict[int, Any],
) -> list[int]:
    """Each run's work (query x database pairs, module doc): per job (its N and methods) its
    class-protocol run, then its whole-database run of ``whole_draws`` draws (None: not run)."""
    out: list[int] = []
    for prototypes, methods in jobs:
        out.append(class_run_work(database, queries, drawn[prototypes]) * len(methods))
        if whole_draws is not None:
            proto = replace(protocol, prototypes=prototypes, methods=methods)
            out.append(whole_run_work(database, queries, proto, whole_draws))
    return out
