"""One function per many-session verb, as :mod:`relattr_viz.stages` has for one session.

- :func:`run_convert_many`: many sessions -> one MCAP each (:class:`ConvertManyRequest` ->
  :class:`~relattr_viz.cluster.runner.ManyResult`);
- :func:`run_localize_many`: converted sessions -> the matrix JSON and optionally its recording
  (:class:`LocalizeManyRequest` -> :class:`LocalizeManyOutcome`).

Every check that can fail runs before Ray starts. Ray is imported only when the work starts.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct, check_output_path, remove_stale_partials
from relattr_viz.cluster.engine import DEFAULT_CONNECT_TIMEOUT_S
from relattr_viz.cluster.runner import EngineOptions, ManyResult, ProgressFn, SessionJob, SessionOutcome
from relattr_viz.convert import ConvertOptions
from relattr_viz.errors import OutputError, RelattrError
from relattr_viz.progress import Progress
from relattr_viz.stages import GridOptions

if TYPE_CHECKING:
    from relattr_viz.cluster.matrix import MatrixRun
    from relattr_viz.localization import ProtocolConfig

__all__ = [
    "ConvertManyRequest",
    "LocalizeManyOutcome",
    "LocalizeManyRequest",
    "RayOptions",
    "run_convert_many",
    "run_localize_many",
]


@dataclass(frozen=True)
class RayOptions:
    """Where the work runs: an existing cluster's address, else a local instance of ``num_cpus``."""

    address: str | None = None  # None or "local": a local instance
    num_cpus: int | None = None  # None: all cores
    timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S  # joining an address that does not answer fails after this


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
    from relattr_viz.cluster.runner import convert_many, plan_jobs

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
    from relattr_viz.source import open_source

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


@dataclass(frozen=True)
class LocalizeManyRequest:
    """Converted sessions (MCAPs or folders of them), the pairs to localize, and the outputs."""

    inputs: Sequence[Path]
    results: Path
    pairs: Sequence[str] = ()  # DATABASE:QUERIES by session name or file; none: every ordered pair
    config: ProtocolConfig | None = None  # None: the paper's settings
    model: Path | None = None  # None: the shipped model that made the descriptors
    rrd: Path | None = None
    max_retries: int = EngineOptions.max_retries
    force: bool = False
    command: tuple[str, ...] | None = None  # the command line, recorded in the results file


@dataclass(frozen=True)
class LocalizeManyOutcome:
    run: MatrixRun
    results: Path
    recording: Path | None


def _check_outputs(request: LocalizeManyRequest) -> None:
    EngineOptions(max_retries=request.max_retries).validate()
    check_output_path(request.results, force=request.force)
    if request.rrd is not None:
        check_output_path(request.rrd, force=request.force)
        if request.rrd.suffix != ".rrd":
            raise OutputError("a Rerun recording must end in .rrd", request.rrd)


def run_localize_many(
    request: LocalizeManyRequest,
    ray: RayOptions | None = None,
    progress: Progress | None = None,
    on_run: Callable[[MatrixRun], None] | None = None,
) -> LocalizeManyOutcome:
    """Localize every pair on Ray, then write the matrix JSON and the recording where asked.

    ``on_run(run)`` is called once every pair has run, before anything is written (the CLI prints
    the matrix there, so that it is shown even when a write fails).
    """
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.matrix import (
        collect_mcaps,
        localize_many,
        read_entries,
        resolve_pairs,
        write_matrix,
    )
    from relattr_viz.localization import ProtocolConfig

    ray = ray or RayOptions()
    config = request.config or ProtocolConfig()
    _check_outputs(request)
    entries = read_entries(collect_mcaps(request.inputs))
    pairs = resolve_pairs(entries, request.pairs)
    with ray_cluster(ray.address, num_cpus=ray.num_cpus, timeout_s=ray.timeout_s):
        run = localize_many(
            entries, pairs, config, model=request.model, progress=progress, max_retries=request.max_retries
        )
    if on_run is not None:
        on_run(run)
    results = write_matrix(run, request.results, force=request.force, command=request.command)
    recording = None
    if request.rrd is not None:
        from relattr_viz.cluster.matrix_view import record_matrix

        recording = record_matrix(run, request.rrd, force=request.force)
    return LocalizeManyOutcome(run=run, results=results, recording=recording)
