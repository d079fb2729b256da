"""The convert-many stage: many sessions -> one MCAP each, on Ray
(:class:`ConvertManyRequest` -> :class:`~relattr_viz.cluster.runner.ManyResult`).

Every check that can fail runs before Ray starts. Ray is imported only when the work starts. Each
session is one Ray task, :func:`convert_task`, which runs the convert stage
(:func:`~relattr_viz.stages.convert.run_convert`, every check of a single ``convert`` included)
with the pool of describer actors in place of the in-process model; the Ray side (actors, the
progress board, submitting and collecting the tasks) is :mod:`relattr_viz.cluster`'s."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from relattr_viz.atomic import check_distinct, remove_stale_partials
from relattr_viz.cluster.board import BoardReporter
from relattr_viz.cluster.describer import DescriberPool, RemoteDescriber
from relattr_viz.cluster.engine import ClusterInfo, RayOptions
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.cluster.runner import EngineOptions, ManyResult, SessionOutcome
from relattr_viz.cluster.verify import check_output
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import OutputError, RelattrError, option_flag, printable
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.progress import ManyProgress
from relattr_viz.stages.convert import ConvertRequest, GridOptions, run_convert

__all__ = ["ConvertManyRequest", "convert_many", "convert_task", "run_convert_many"]


@dataclass(frozen=True)
class ConvertManyRequest:
    """Many sessions: NCLT roots with their session dates (or all of them), or VPR folders."""

    roots: Sequence[Path]
    out: Path  # the folder of the MCAPs, <session>.mcap
    sessions: Sequence[str] = ()
    all_sessions: bool = False
    fmt: str = "auto"
    options: ConvertOptions = field(default_factory=lambda: ConvertOptions(workers=1))
    grid: GridOptions = field(default_factory=GridOptions)
    engine: EngineOptions = field(default_factory=EngineOptions)
    model: Path | None = None  # None: the shipped default
    descriptors: bool = True
    force: bool = False


def run_convert_many(
    request: ConvertManyRequest,
    ray: RayOptions | None = None,
    progress: ManyProgress | None = None,
    on_plan: Callable[[Sequence[SessionJob]], None] | None = None,
) -> ManyResult:
    """Convert every planned session on Ray; ``on_plan(jobs)`` is called once they are known.

    A rerun skips the sessions whose output exists and verifies before Ray starts (and starts no
    Ray when none is left to do)."""
    from relattr_viz.cluster.engine import ray_cluster

    ray = ray or RayOptions()
    jobs, options = _checked_plan(request)
    if on_plan is not None:
        on_plan(jobs)
    t0 = time.perf_counter()
    done = _verified_outputs(request, jobs, options)
    todo = [j for i, j in enumerate(jobs) if i not in done]
    if not todo:
        return ManyResult(
            outcomes=[done[i] for i in range(len(jobs))],
            seconds=time.perf_counter() - t0,
            cluster=None,
            created_utc=options.created_utc or "",
        )
    try:
        with ray_cluster(ray.address, num_cpus=ray.num_cpus, timeout_s=ray.timeout_s) as cluster:
            result = convert_many(
                todo,
                cluster,
                options,
                descriptors=request.descriptors,
                model=request.model,
                force=request.force,
                engine=request.engine,
                progress=progress,
            )
    except BaseException:
        # an interrupted run (Ctrl-C, SIGTERM) or a lost cluster: the sessions' tasks are ended,
        # so their temporary files are removed (finished outputs are whole and kept)
        _remove_partials(todo)
        raise
    ran = iter(result.outcomes)
    result.outcomes = [done[i] if i in done else next(ran) for i in range(len(jobs))]
    result.seconds = time.perf_counter() - t0
    return result


def _checked_plan(request: ConvertManyRequest) -> tuple[list[SessionJob], ConvertOptions]:
    """The sessions to convert and the options of every one, after every check that needs no Ray."""
    from relattr_viz.cluster.plan import plan_jobs

    jobs = plan_jobs(
        request.roots,
        request.sessions,
        request.all_sessions,
        request.out,
        request.fmt,
        request.options.profile,
    )
    grid = request.grid.spec()
    options = request.options if grid is None else replace(request.options, grid=grid)
    options.validate()
    request.engine.validate()
    _check_many_outputs(request, jobs, options)
    return jobs, options


def _verified_outputs(
    request: ConvertManyRequest, jobs: Sequence[SessionJob], options: ConvertOptions
) -> dict[int, SessionOutcome]:
    """On a rerun (outputs exist, no ``force``): the outcome of each job whose output exists,
    checked before Ray starts (see :mod:`relattr_viz.cluster.resume`)."""
    if request.force or not any(j.out.exists() for j in jobs):
        return {}
    from relattr_viz.cluster.resume import check_existing, model_channel

    channel = model_channel(request.model) if request.descriptors else None
    return check_existing(jobs, options, channel)


def convert_many(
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
    """Convert every job on the connected cluster, one :func:`convert_task` each (see
    :func:`~relattr_viz.cluster.runner.run_sessions`): every output is the file a single
    ``convert`` with ``options`` writes."""
    from relattr_viz.cluster.runner import run_sessions

    return run_sessions(
        convert_task,
        jobs,
        cluster,
        options,
        descriptors=descriptors,
        model=model,
        force=force,
        engine=engine,
        progress=progress,
        poll_s=poll_s,
    )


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

    An output that exists and verifies is skipped (a rerun resumes). A package error (bad input,
    an output that exists and does not verify) is returned as the session's failure; anything
    else is raised, and a dead worker makes Ray run it again. ``after``: the outcome of the
    database session whose grid this one shares (``job.grid_from``).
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
        if job.out.exists() and not force:
            problem = check_output(job.out, source, options, pool.info.channel if pool is not None else None)
            if problem is None:
                return SessionOutcome(job=job, status="skipped", reason="output exists and verifies")
            raise OutputError(f"exists but {problem}; use {option_flag('force')} to replace it", job.out)
        describer = RemoteDescriber(pool, start=index) if pool is not None else None
        reporter = BoardReporter(board, index, describer)
        request = ConvertRequest(
            source,
            job.out,
            options,
            model=Path(pool.info.model_file) if pool is not None else None,
            descriptors=pool is not None,
            force=force,
        )
        summary = run_convert(request, lambda _stage, seen, total: reporter(seen, total), describer=describer)
        reporter.send()
        return SessionOutcome(job=job, status="converted", summary=summary)
    except RelattrError as exc:
        return SessionOutcome(job=job, status="failed", error=printable(str(exc)))


def _remove_partials(jobs: Sequence[SessionJob], wait_s: float = 5.0) -> None:
    """Remove the temporary files of the sessions' ended tasks, waiting up to ``wait_s`` for the
    killed workers to be gone (a partial of a live process, another run's, is left alone)."""
    deadline = time.monotonic() + wait_s
    while sum(remove_stale_partials(job.out) for job in jobs) and time.monotonic() < deadline:
        time.sleep(0.1)


def _check_many_outputs(
    request: ConvertManyRequest, jobs: Sequence[SessionJob], options: ConvertOptions
) -> None:
    """Before Ray starts: the output folder can be written, and no session's output is, or lies
    inside, an input of any session of the run (nor of the shared options and model)."""
    from relattr_viz.sources.registry import open_source

    out = Path(request.out)
    if out.exists() and not out.is_dir():
        raise OutputError("is not a folder (convert-many writes one <session>.mcap per session into it)", out)
    inputs: list[tuple[str, Path]] = []
    for job in jobs:
        if job.fmt == "vpr" and job.root is not None:
            inputs.append(("VPR image folder", job.root))
            continue
        try:  # NCLT: the session's own files; a session that cannot be found fails alone, later
            inputs += open_source(job.root, job.fmt, session=job.session).inputs()
        except RelattrError:
            continue
    if options.undistort_map is not None:
        inputs.append(("undistortion map", options.undistort_map))
    if options.grid_from is not None:  # a bag: its metadata.yaml and .mcap too, links resolved
        inputs += session_inputs(f"{option_flag('grid_from')} session", options.grid_from)
    if request.model is not None:
        inputs.append(("model file", request.model))
    # the folder itself is an output too: refused inside an input before it is made there
    check_distinct([("output folder", out)] + [(f"output of {job.name}", job.out) for job in jobs], inputs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", out) from exc
    if not os.access(out, os.W_OK):
        raise OutputError("the output folder is not writable (a read-only file system or no permission)", out)
