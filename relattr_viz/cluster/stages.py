"""One function per many-session verb, as :mod:`relattr_viz.stages` has for one session.

- :func:`run_convert_many`: many sessions -> one MCAP each (:class:`ConvertManyRequest` ->
  :class:`~relattr_viz.cluster.runner.ManyResult`);
- :func:`run_localize_many`: converted sessions -> the matrix JSON and optionally its recording
  (:class:`LocalizeManyRequest` -> :class:`LocalizeManyOutcome`).

Every check that can fail runs before Ray starts. Ray is imported only when the work starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_output_path
from relattr_viz.cluster.runner import EngineOptions, ManyResult, ProgressFn, SessionJob
from relattr_viz.convert import ConvertOptions
from relattr_viz.errors import OutputError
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

    address: str | None = None
    num_cpus: int | None = None  # None: all cores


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
    if on_plan is not None:
        on_plan(jobs)
    with ray_cluster(ray.address, num_cpus=ray.num_cpus) as cluster:
        return convert_many(
            jobs,
            cluster,
            options,
            descriptors=request.descriptors,
            model=request.model,
            force=request.force,
            engine=request.engine,
            progress=progress,
        )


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
    with ray_cluster(ray.address, num_cpus=ray.num_cpus):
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
