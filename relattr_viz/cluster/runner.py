"""Many sessions converted at once on Ray (``relattr-viz convert-many``).

Each session is one Ray task, since a gzip tarball is one sequential stream, and the task calls the
convert stage itself, ``convert_session(open_source(...), ...)``, with a :class:`RemoteDescriber`
in place of the in-process model, so there is no second copy of its logic. The describer actors
(:mod:`relattr_viz.cluster.describer`) serve the batches of every session. Retries are Ray's: a
session task whose worker process dies is run again from the start (``max_retries``; its half-written
temporary file is removed by the next attempt), a describer actor is restarted and the call it was
serving retried (``max_restarts``, ``max_task_retries``). A session that fails on its input (a
corrupt tarball, a missing ground truth) fails alone, with its one-line error, and the others go on.
A session whose output exists and passes :func:`~relattr_viz.cluster.verify.check_output` is skipped,
so a rerun resumes an interrupted run.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from relattr_viz.cluster.describer import DescriberPool, RemoteDescriber, start_describers, stop_describers
from relattr_viz.cluster.engine import ClusterInfo, import_ray
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.cluster.verify import check_output
from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.pipeline import convert_session, creation_time
from relattr_viz.errors import ConfigError, OutputError, RelattrError, printable

__all__ = ["EngineOptions", "ManyResult", "SessionOutcome", "SessionProgress", "convert_many"]

Status = Literal["waiting", "running", "converted", "skipped", "failed"]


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


@dataclass(frozen=True)
class SessionProgress:
    """One session as the progress display sees it."""

    name: str
    status: Status
    seen: int = 0
    total: int | None = None
    described: int = 0
    written: int = 0
    skipped: int = 0
    unreadable: int = 0
    error: str | None = None


@dataclass
class SessionOutcome:
    """How one session ended: converted (with convert's summary), skipped or failed (with why)."""

    job: SessionJob
    status: Status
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


ProgressFn = Callable[[Sequence[SessionProgress]], None]


# -- the session task (runs on a worker) ---------------------------------------------------------


class ProgressBoard:
    """Per-session counts, reported by the session tasks and read by the driver (a Ray actor)."""

    def __init__(self) -> None:
        self._rows: dict[int, tuple[int, int | None, int]] = {}

    def report(self, index: int, seen: int, total: int | None, described: int) -> None:
        self._rows[index] = (seen, total, described)

    def snapshot(self) -> dict[int, tuple[int, int | None, int]]:
        return dict(self._rows)


@dataclass
class _Reporter:
    """convert's progress callback inside a task: sends the counts to the board, at most twice a
    second (fire and forget: progress is for display only)."""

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


def convert_task(
    index: int,
    job: SessionJob,
    options: ConvertOptions,
    pool: DescriberPool | None,
    board: Any,
    force: bool,
    after: SessionOutcome | None = None,
) -> SessionOutcome:
    """Convert one session (a Ray task): the convert stage with the pool as its describer.

    A package error (bad input, an output that exists and does not verify) is returned as the
    session's failure; anything else is raised, and a dead worker makes Ray run it again.
    ``after``: the outcome of the database session whose grid this one shares (``job.grid_from``).
    """
    from relattr_viz.sources.registry import open_source

    if after is not None and after.status == "failed":
        return SessionOutcome(
            job=job, status="failed", error=f"not converted: its database {after.job.name} failed"
        )
    if job.grid_from is not None:
        options = replace(options, grid_from=job.grid_from)
    try:
        source = open_source(job.root, job.fmt, session=job.session)
        channel = pool.info.channel if pool is not None else None
        if job.out.exists() and not force:
            problem = check_output(job.out, source, options, channel)
            if problem is None:
                return SessionOutcome(job=job, status="skipped", reason="output exists and verifies")
            raise OutputError(f"exists but {problem}; use --force to replace it", job.out)
        describer = RemoteDescriber(pool, start=index) if pool is not None else None
        reporter = _Reporter(board, index, describer)
        summary = convert_session(source, job.out, options, model=describer, force=force, progress=reporter)
        reporter.send()
        return SessionOutcome(job=job, status="converted", summary=summary)
    except RelattrError as exc:
        return SessionOutcome(job=job, status="failed", error=printable(str(exc)))


# -- the driver ------------------------------------------------------------------------------------


def _failure_line(exc: BaseException) -> str:
    """One line for an exception that came back from Ray (a task's own error, or a lost worker)."""
    cause = getattr(exc, "cause", None)
    shown = cause if isinstance(cause, BaseException) else exc
    lines = [ln for ln in str(shown).strip().splitlines() if ln.strip()]
    text = lines[-1] if isinstance(cause, BaseException) and lines else (lines[0] if lines else "")
    return printable(f"{type(shown).__name__}: {text}".strip())


def convert_many(
    jobs: Sequence[SessionJob],
    cluster: ClusterInfo,
    options: ConvertOptions | None = None,
    *,
    descriptors: bool = True,
    model: Path | None = None,
    force: bool = False,
    engine: EngineOptions | None = None,
    progress: ProgressFn | None = None,
    poll_s: float = 0.5,
) -> ManyResult:
    """Convert every job on the connected cluster (see :func:`~relattr_viz.cluster.engine.ray_cluster`).

    Every output is the file a single ``convert`` with ``options`` writes. ``created_utc`` is
    taken once for the whole run (``options.created_utc``, else ``SOURCE_DATE_EPOCH``, else now).
    ``progress`` gets every session's state about every ``poll_s`` seconds.
    """
    ray = import_ray()
    t0 = time.perf_counter()
    engine = engine or EngineOptions()
    options = _run_options(options or ConvertOptions(), engine, jobs)
    created = options.created_utc
    assert created is not None
    board_rows = _Rows(jobs, progress)
    pool = (
        start_describers(
            cluster,
            model,
            count=engine.describers,
            threads=engine.describer_threads,
            leave_cpus=engine.session_cpus,
        )
        if descriptors
        else None
    )
    board = ray.remote(ProgressBoard).options(num_cpus=0, max_restarts=-1).remote()
    task = ray.remote(convert_task).options(
        num_cpus=engine.session_cpus, max_retries=engine.max_retries, retry_exceptions=False
    )
    refs: dict[Any, int] = {}
    by_out: dict[Path, Any] = {}
    for i, job in enumerate(jobs):  # a query session waits for its database (plan_jobs orders them)
        after = by_out.get(job.grid_from) if job.grid_from is not None else None
        ref = task.remote(i, job, options, pool, board, force, after)
        refs[ref] = i
        by_out[job.out] = ref
    try:
        outcomes = _collect(ray, refs, jobs, board, board_rows, described=pool is not None, poll_s=poll_s)
    except BaseException:
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        with contextlib.suppress(Exception):  # the killed tasks end before their files are swept
            ray.wait(list(refs), num_returns=len(refs), timeout=5.0)
        raise
    finally:
        stop_describers(pool)
        ray.kill(board)
    return ManyResult(
        outcomes=[outcomes[i] for i in range(len(jobs))],
        seconds=time.perf_counter() - t0,
        cluster=cluster,
        describers=pool.describe() if pool is not None else None,
        created_utc=created,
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


class _Rows:
    """Every session's progress row, shown to ``progress`` (when given) on each :meth:`show`."""

    def __init__(self, jobs: Sequence[SessionJob], progress: ProgressFn | None) -> None:
        self.rows = {i: SessionProgress(j.name, "waiting") for i, j in enumerate(jobs)}
        self.progress = progress
        self.show()

    def show(self) -> None:
        if self.progress is not None:
            self.progress([self.rows[i] for i in range(len(self.rows))])


def _collect(
    ray: Any,
    refs: dict[Any, int],
    jobs: Sequence[SessionJob],
    board: Any,
    rows: _Rows,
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
        for i, (seen, total, described_now) in counts.items():
            if i not in outcomes:
                rows.rows[i] = replace(
                    rows.rows[i], status="running", seen=seen, total=total, described=described_now
                )
        for i, o in outcomes.items():
            rows.rows[i] = _final_row(rows.rows[i], o, described=described)
        rows.show()
    return outcomes


def _final_row(row: SessionProgress, outcome: SessionOutcome, described: bool) -> SessionProgress:
    s = outcome.summary
    if s is None:
        return replace(row, status=outcome.status, error=outcome.error)
    from relattr_viz.sources.types import SKIP_UNREADABLE

    unreadable = s.skipped.get(SKIP_UNREADABLE, 0)
    return replace(
        row,
        status=outcome.status,
        seen=s.frames_seen,
        total=s.frames_seen,
        described=s.frames_written if described else 0,
        written=s.frames_written,
        skipped=sum(s.skipped.values()) - unreadable,
        unreadable=unreadable,
    )
