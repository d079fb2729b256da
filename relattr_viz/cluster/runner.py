"""The many-session convert's driver on Ray (``relattr-viz convert-many``): one Ray task per
session, the describer actors (:mod:`relattr_viz.cluster.describer`) serving the batches of every
session, the progress board (:mod:`relattr_viz.cluster.board`) polled for the display.

The task itself is the convert stage's (:func:`relattr_viz.stages.convert_many.convert_task`, which
calls :func:`~relattr_viz.stages.convert.run_convert` with a :class:`RemoteDescriber` in place of the
in-process model), given to :func:`run_sessions` as a parameter, so that every check of a single
``convert`` applies on the cluster and there is no second copy of its logic. Retries are Ray's: a
session task whose worker process dies is run again from the start (``max_retries``; its
half-written temporary file is removed by the next attempt), a describer actor is restarted and the
call it was serving retried (``max_restarts``, ``max_task_retries``). A session that fails on its
input (a corrupt tarball, a missing ground truth) fails alone, with its one-line error, and the
others go on. A session whose output exists and passes
:func:`~relattr_viz.cluster.verify.check_output` is skipped, so a rerun resumes an interrupted run.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from relattr_viz.cluster.board import ProgressBoard, SessionRows
from relattr_viz.cluster.describer import DescriberPool, start_describers, stop_describers
from relattr_viz.cluster.engine import ClusterInfo, import_ray, stop_tasks
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.pipeline import creation_time
from relattr_viz.errors import ConfigError, printable
from relattr_viz.progress import ManyProgress, SessionStatus
from relattr_viz.signals import SignalHold

__all__ = ["EngineOptions", "ManyResult", "SessionOutcome", "SessionTask", "run_sessions"]


@dataclass(frozen=True)
class EngineOptions:
    """How the work is spread over the cluster (none of it changes the output files).

    ``describers`` and ``describer_threads``: see :func:`start_describers`. ``session_cpus`` is the
    logical CPUs a session task reserves (its decoding), ``max_retries`` how often a session task
    whose worker died is run again.
    """

    describers: int | None = None
    describer_threads: int | None = None
    session_cpus: float = 1.0
    max_retries: int = 3

    def validate(self) -> None:
        if not 0 < self.session_cpus <= 1024:
            raise ConfigError(f"must be > 0, got {self.session_cpus}", option="session_cpus")
        if self.session_cpus > 1 and self.session_cpus != int(self.session_cpus):
            raise ConfigError(f"above 1 must be whole, got {self.session_cpus}", option="session_cpus")
        if self.max_retries < 0:
            raise ConfigError(f"must be >= 0, got {self.max_retries}", option="max_retries")


@dataclass
class SessionOutcome:
    """How one session ended: converted (with convert's summary), skipped or failed (with why)."""

    job: SessionJob
    status: SessionStatus
    summary: ConvertSummary | None = None
    error: str | None = None
    reason: str | None = None  # why a session was skipped


@dataclass
class ManyResult:
    outcomes: list[SessionOutcome]
    seconds: float
    cluster: ClusterInfo | None  # None: every output existed and verified, so Ray never started
    describers: str | None = None
    created_utc: str = ""

    @property
    def failed(self) -> list[SessionOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]


#: one session's Ray task: ``task(index, job, options, pool, board, force, after)`` -> its outcome;
#: ``pool`` is None without descriptors, ``board`` the progress board's handle, ``after`` the
#: outcome of the database session whose grid it shares (``job.grid_from``), else None
SessionTask = Callable[
    [int, SessionJob, ConvertOptions, DescriberPool | None, Any, bool, SessionOutcome | None],
    SessionOutcome,
]


def _failure_line(exc: BaseException) -> str:
    """One line for an exception that came back from Ray (a task's own error, or a lost worker)."""
    cause = getattr(exc, "cause", None)
    shown = cause if isinstance(cause, BaseException) else exc
    lines = [ln for ln in str(shown).strip().splitlines() if ln.strip()]
    text = lines[-1] if isinstance(cause, BaseException) and lines else (lines[0] if lines else "")
    return printable(f"{type(shown).__name__}: {text}".strip())


def run_sessions(
    task: SessionTask,
    jobs: Sequence[SessionJob],
    cluster: ClusterInfo,
    options: ConvertOptions | None = None,
    *,
    descriptors: bool = True,
    model: Path | None = None,
    force: bool = False,
    engine: EngineOptions | None = None,
    progress: ManyProgress | None = None,
    poll_s: float = 0.5,
) -> ManyResult:
    """Run ``task`` for every job on the connected cluster (see
    :func:`~relattr_viz.cluster.engine.ray_cluster`), with the describer actors of ``model`` when
    ``descriptors``, and wait for them all.

    ``created_utc`` is taken once for the whole run (``options.created_utc``, else
    ``SOURCE_DATE_EPOCH``, else now). ``progress`` gets every session's state about every
    ``poll_s`` seconds. An interrupted run (Ctrl-C, a lost cluster) ends every task it started.
    """
    ray = import_ray()
    t0 = time.perf_counter()
    engine = engine or EngineOptions()
    options = _run_options(options or ConvertOptions(), engine, jobs)
    rows = SessionRows(jobs, progress)
    pool = _describers(cluster, model, engine) if descriptors else None
    board = ray.remote(ProgressBoard).options(num_cpus=0, max_restarts=-1).remote()
    refs: dict[Any, int] = {}
    try:
        try:
            hold = SignalHold()  # a signal while submitting ends every task, also the ones after it
            try:
                _submit(ray.remote(task), jobs, options, pool, board, force, engine, refs)
            finally:
                hold.release()
            outcomes = _collect(ray, refs, jobs, board, rows, described=pool is not None, poll_s=poll_s)
        except BaseException:
            # on a cluster the tasks are told to stop (the board) and end on their own, removing
            # their partial files; a local instance's end with its shutdown, and the stage sweeps
            # their files. Never ray.cancel: it can abort Ray 2.61's driver, exit 1 (issue 33)
            if cluster.address is not None:
                stop_tasks(ray, board, list(refs))
            raise
    finally:
        stop_describers(pool)
        ray.kill(board)
    assert options.created_utc is not None
    return ManyResult(
        outcomes=[outcomes[i] for i in range(len(jobs))],
        seconds=time.perf_counter() - t0,
        cluster=cluster,
        describers=pool.describe() if pool is not None else None,
        created_utc=options.created_utc,
    )


def _run_options(
    options: ConvertOptions, engine: EngineOptions, jobs: Sequence[SessionJob]
) -> ConvertOptions:
    """``options`` checked, with one ``created_utc`` for the whole run (``options.created_utc``,
    else ``SOURCE_DATE_EPOCH``, else now) and 1 decoding worker per session unless given."""
    options.validate()
    engine.validate()
    created = options.created_utc or creation_time(os.environ.get("SOURCE_DATE_EPOCH"))
    options = replace(options, created_utc=created, workers=options.workers or 1)
    if not jobs:
        raise ConfigError("no sessions to convert")
    if len({j.out for j in jobs}) != len(jobs):
        raise ConfigError("two sessions share an output path")
    return options


def _describers(cluster: ClusterInfo, model: Path | None, engine: EngineOptions) -> DescriberPool:
    """The describer actors of ``model``, leaving a session task's CPUs free."""
    return start_describers(
        cluster,
        model,
        count=engine.describers,
        threads=engine.describer_threads,
        leave_cpus=engine.session_cpus,
    )


def _submit(
    task: Any,
    jobs: Sequence[SessionJob],
    options: ConvertOptions,
    pool: DescriberPool | None,
    board: Any,
    force: bool,
    engine: EngineOptions,
    refs: dict[Any, int],
) -> None:
    """Start one ``task`` (a Ray remote function) per job, each entered in ``refs`` with its job
    index. A query session's task is given its database's (``plan_jobs`` puts databases first), and
    waits for it."""
    task = task.options(num_cpus=engine.session_cpus, max_retries=engine.max_retries, retry_exceptions=False)
    by_out: dict[Path, Any] = {}
    for i, job in enumerate(jobs):
        after = by_out.get(job.grid_from) if job.grid_from is not None else None
        ref = task.remote(i, job, options, pool, board, force, after)
        refs[ref] = i
        by_out[job.out] = ref


def _collect(
    ray: Any,
    refs: dict[Any, int],
    jobs: Sequence[SessionJob],
    board: Any,
    rows: SessionRows,
    *,
    described: bool,
    poll_s: float,
) -> dict[int, SessionOutcome]:
    """Wait for every session task, polling the progress board every ``poll_s`` seconds; a task
    that failed (its worker died past its retries, say) is a failed outcome."""
    outcomes: dict[int, SessionOutcome] = {}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=len(pending), timeout=poll_s)
        for ref in done:
            i = refs[ref]
            try:
                outcome: SessionOutcome = ray.get(ref)
            except ray.exceptions.RayError as exc:
                outcome = SessionOutcome(job=jobs[i], status="failed", error=_failure_line(exc))
            outcomes[i] = outcome
        try:
            counts = ray.get(board.snapshot.remote(), timeout=max(5.0, 10 * poll_s))
        except ray.exceptions.RayError:
            counts = {}
        rows.running(counts, list(outcomes))
        for i, o in outcomes.items():
            rows.ended(i, o.status, o.summary, o.error, described=described)
        rows.show()
    return outcomes
