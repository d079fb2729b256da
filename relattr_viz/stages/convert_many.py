"""The convert-many stage: many sessions -> one MCAP each, on Ray
(:class:`ConvertManyRequest` -> :class:`~relattr_viz.cluster.runner.ManyResult`).

Every check that can fail runs before Ray starts. Ray is imported only when the work starts."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct, remove_stale_partials
from relattr_viz.cluster.engine import RayOptions
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.cluster.runner import EngineOptions, ManyResult, ProgressFn, SessionOutcome
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import OutputError, RelattrError
from relattr_viz.stages.convert import GridOptions

if TYPE_CHECKING:
    pass

__all__ = ["ConvertManyRequest", "run_convert_many"]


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
    progress: ProgressFn | None = None,
    on_plan: Callable[[Sequence[SessionJob]], None] | None = None,
) -> ManyResult:
    """Convert every planned session on Ray; ``on_plan(jobs)`` is called once they are known."""
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.plan import plan_jobs
    from relattr_viz.cluster.runner import convert_many

    ray = ray or RayOptions()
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
    if on_plan is not None:
        on_plan(jobs)
    t0 = time.perf_counter()
    done: dict[int, SessionOutcome] = {}
    if not request.force and any(j.out.exists() for j in jobs):  # a rerun: check before Ray starts
        from relattr_viz.cluster.resume import check_existing, model_channel

        channel = model_channel(request.model) if request.descriptors else None
        done = check_existing(jobs, options, channel)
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
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", out) from exc
    if not os.access(out, os.W_OK):
        raise OutputError("the output folder is not writable (a read-only file system or no permission)", out)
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
    if options.grid_from is not None:
        inputs.append(("--grid-from session", options.grid_from))
    if request.model is not None:
        inputs.append(("model file", request.model))
    check_distinct([(f"output of {job.name}", job.out) for job in jobs], inputs)
