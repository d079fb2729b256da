"""The many-session localize's driver on Ray (``relattr-viz localize-many``): one Ray task loads
each session once, one Ray task per (database, query) pair localizes it.

The tasks are the localize stage's (:func:`relattr_viz.stages.localize_many.load_task` and
:func:`~relattr_viz.stages.localize_many.pair_task`, which runs
:func:`~relattr_viz.stages.localize.run_localize`), given to :func:`run_pairs` as parameters, so
that every check of a single ``localize`` applies to each pair. A pair that fails (its error, a
worker lost past its retries) fails alone, as its cell's ``error``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from relattr_viz.cluster.engine import import_ray
from relattr_viz.errors import ConfigError, printable
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.progress import Progress
from relattr_viz.runs.matrix import Cell, MatrixRun, SessionEntry
from relattr_viz.signals import SignalHold

__all__ = ["LoadTask", "PairTask", "run_pairs"]

#: ``load(path)``: a converted session as arrays (whatever the pair task takes), or its error
LoadTask = Callable[[str], Any]
#: ``pair(database, queries, config, model, fit)``: one pair's results dict, or its error; ``fit``
#: is the loaded ``--fit-session`` (None without one)
PairTask = Callable[[Any, Any, ProtocolConfig, str | None, Any], dict[str, Any] | str]


def run_pairs(
    load: LoadTask,
    pair: PairTask,
    entries: Sequence[SessionEntry],
    pairs: Sequence[tuple[int, int]],
    config: ProtocolConfig,
    *,
    model: Path | None = None,
    progress: Progress | None = None,
    max_retries: int = 3,
    poll_s: float = 0.5,
    fit_session: Path | None = None,
) -> MatrixRun:
    """Run ``pair`` on every pair of sessions (``entries`` indices) on the connected cluster, each
    session loaded once by ``load`` (``fit_session`` too, given to every pair); ``progress(done,
    total)`` counts the pairs. A session that
    could not be read (its entry's ``error``) fails its pairs without a task. An interrupted run
    cancels nothing (``ray.cancel`` can abort Ray 2.61's driver: see
    :func:`~relattr_viz.cluster.engine.stop_tasks`): its tasks write no file, and end when the
    driver disconnects (Ray ends a finished job's workers, on a cluster as on a local instance)."""
    ray = import_ray()
    t0 = time.perf_counter()
    if not pairs:
        raise ConfigError("no session pairs to localize")
    model_arg = None if model is None else str(Path(model).resolve())
    used = sorted({i for p in pairs for i in p})
    load_remote = ray.remote(load).options(num_cpus=1, max_retries=max_retries)
    task = ray.remote(pair).options(num_cpus=1, max_retries=max_retries, retry_exceptions=False)
    loaded: dict[int, Any] = {}
    refs: dict[Any, tuple[int, int]] = {}
    cells: dict[tuple[int, int], Cell] = {}
    hold = SignalHold()  # a signal while submitting lands after it: every task then ends with the driver
    try:
        for i in used:
            if entries[i].error is None:
                loaded[i] = load_remote.remote(str(entries[i].path))
        fit = None if fit_session is None else load_remote.remote(str(Path(fit_session).resolve()))
        for db, q in pairs:
            bad = entries[db].error or entries[q].error
            if bad is not None:
                cells[(db, q)] = Cell(db, q, error=bad)
            else:
                refs[task.remote(loaded[db], loaded[q], config, model_arg, fit)] = (db, q)
    finally:
        hold.release()
    if progress is not None:
        progress(len(cells), len(pairs))
    _collect(ray, refs, cells, len(pairs), progress, poll_s)
    return MatrixRun(
        sessions=tuple(entries),
        cells=tuple(cells[p] for p in pairs),
        config=config,
        seconds=time.perf_counter() - t0,
    )


def _collect(
    ray: Any,
    refs: dict[Any, tuple[int, int]],
    cells: dict[tuple[int, int], Cell],
    total: int,
    progress: Progress | None,
    poll_s: float,
) -> None:
    """Wait for every pair task, filling in its cell (a task lost past its retries is an error)."""
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=len(pending), timeout=poll_s)
        for ref in done:
            db, q = refs[ref]
            try:
                out = ray.get(ref)
            except ray.exceptions.RayError as exc:
                cause = getattr(exc, "cause", None) or exc
                lines = [ln for ln in str(cause).splitlines() if ln.strip()]
                out = printable(f"{type(cause).__name__}: {lines[-1] if lines else ''}")
            cells[(db, q)] = Cell(db, q, error=out) if isinstance(out, str) else Cell(db, q, result=out)
        if progress is not None and done:
            progress(len(cells), total)
