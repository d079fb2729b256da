"""One function per verb, each taking typed options and returning a typed result.

- :func:`run_convert`: one session (NCLT, or a VPR image folder) -> one MCAP
  (:class:`ConvertRequest` -> :class:`~relattr_viz.convert.ConvertSummary`);
- :func:`run_localize`: two MCAPs -> results, optionally the results JSON and a recording
  (:class:`LocalizeRequest` -> :class:`LocalizeOutcome`);
- :func:`run_record`: a Rerun recording of one trial of a run (:class:`RecordOptions`);
- :func:`run_frontier`: two MCAPs -> the compression frontier's JSON, figure and recording
  (:class:`FrontierRequest` -> :class:`FrontierOutcome`).

The CLI, the demo, the benchmarks and the many-session runner call these and nothing below them.
Every check that can fail runs before any work, in the order the options are listed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct, check_output_path
from relattr_viz.convert import ConvertOptions, ConvertSummary, check_convert_paths, convert_session
from relattr_viz.grid import GridSpec
from relattr_viz.limits import resolve_workers
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.progress import StageProgress, for_stage
from relattr_viz.source import FrameSource, open_source

if TYPE_CHECKING:  # imported where used: convert needs neither torch nor the localization kernels
    from relattr_viz.frontier import FrontierRun
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.localization.frontier import FrontierConfig
    from relattr_viz.localize import LocalizeRun

__all__ = [
    "SAVED_RANKS",
    "ConvertRequest",
    "FrontierOutcome",
    "FrontierRequest",
    "GridOptions",
    "LocalizeOutcome",
    "LocalizeRequest",
    "RecordOptions",
    "SourceOptions",
    "check_record",
    "default_shown_method",
    "run_convert",
    "run_frontier",
    "run_localize",
    "run_record",
]


#: matches per query that ``--save-rankings`` keeps: enough for the metric Recall@20
SAVED_RANKS = 20


@dataclass(frozen=True)
class SourceOptions:
    """Where a session is: an NCLT dataset root or VPR folder, or NCLT's parts (see ``open_source``)."""

    root: Path | None = None
    fmt: str = "auto"
    session: str = ""
    images: Path | None = None
    tarball: Path | None = None
    groundtruth: Path | None = None
    condition: str = ""

    def open(self) -> FrameSource:
        return open_source(
            self.root,
            self.fmt,
            session=self.session,
            images=self.images,
            tarball=self.tarball,
            groundtruth=self.groundtruth,
            condition=self.condition,
        )


@dataclass(frozen=True)
class GridOptions:
    """The place-class grid as given in text (``COLSxROWS``, ``E0,E1,N0,N1``, a cell size)."""

    cells: str | None = None
    bounds: str | None = None
    cell_size: float | None = None

    def spec(self) -> GridSpec | None:
        """The grid asked for; None for the source's default."""
        if self.cells is None and self.bounds is None and self.cell_size is None:
            return None
        return GridSpec.parse(self.cells, self.bounds, self.cell_size)


@dataclass(frozen=True)
class ConvertRequest:
    """One convert: the session, the output, how to convert, and the model of the descriptors."""

    source: SourceOptions | FrameSource
    out: Path
    options: ConvertOptions = field(default_factory=ConvertOptions)
    grid: GridOptions = field(default_factory=GridOptions)
    model: Path | None = None  # None: the shipped default
    descriptors: bool = True
    force: bool = False


def run_convert(request: ConvertRequest, progress: StageProgress | None = None) -> ConvertSummary:
    """Convert one session to ``request.out``; returns what was written and skipped.

    Progress is reported as stage ``convert <session>``.
    """
    resolve_workers(request.options.workers)
    source = request.source.open() if isinstance(request.source, SourceOptions) else request.source
    grid = request.grid.spec()
    options = request.options if grid is None else replace(request.options, grid=grid)
    options.validate()  # before loading the model
    model_file = describer = None
    if request.descriptors:  # torch is imported only for descriptors
        from relattr_viz.attributes.model import default_model_path
        from relattr_viz.convert import load_describer

        model_file = request.model if request.model is not None else default_model_path()
    check_convert_paths(source, request.out, options, model_file, force=request.force)
    if request.descriptors:
        describer = load_describer(request.model)
    return convert_session(
        source,
        request.out,
        options,
        model=describer,
        force=request.force,
        progress=for_stage(progress, f"convert {source.session}"),
    )


@dataclass(frozen=True)
class RecordOptions:
    """A Rerun recording of one trial as one method sees it: to a file, a new viewer or a URL."""

    rrd: Path | None = None
    spawn: bool = False
    connect: str | None = None
    trial: int = 0
    method: str = "rrs"
    force: bool = False

    @property
    def wanted(self) -> bool:
        return self.rrd is not None or self.spawn or self.connect is not None


def default_shown_method(methods: tuple[str, ...] | None) -> str:
    """The method a recording shows when none is named: the first of the chosen ``methods`` that
    ranks the database (the first one named when none does, so that the check says why), and
    without a choice of methods (None) the paper's RRS."""
    if not methods:
        return RecordOptions.method
    from relattr_viz.localization.methods import is_method, method_spec

    ranked = [m for m in methods if is_method(m) and method_spec(m).ranked]
    return ranked[0] if ranked else methods[0]


def check_record(options: RecordOptions, config: ProtocolConfig) -> None:
    """Refuse, before a run, a recording that could not be made of it."""
    from relattr_viz.visualize import check_request

    check_request(
        options.rrd,
        trial=options.trial,
        method=options.method,
        config=config,
        spawn=options.spawn,
        connect=options.connect,
        force=options.force,
    )


def run_record(run: LocalizeRun, options: RecordOptions) -> Path | None:
    """Record one trial of ``run``; returns the .rrd written (None for a viewer only)."""
    from relattr_viz.record import record_run

    return record_run(
        run,
        options.rrd,
        trial=options.trial,
        method=options.method,
        spawn=options.spawn,
        connect=options.connect,
        force=options.force,
    )


@dataclass(frozen=True)
class LocalizeRequest:
    """Two converted sessions, the protocol, and what to write of the run."""

    database: Path
    queries: Path
    config: ProtocolConfig | None = None  # None: the paper's settings
    model: Path | None = None  # None: the shipped model that made the descriptors
    results: Path | None = None
    recording: RecordOptions | None = None
    workers: int | None = None
    force: bool = False
    rankings: int = 0  # > 0: the results file keeps each query's first ``rankings`` matches (CLI: 20)
    command: tuple[str, ...] | None = None  # the command line, recorded in the results file
    #: the VPR whole-database protocol beside the paper's (None: off); default 10 prototype draws
    whole_database: WholeDatabaseConfig | None = field(default_factory=WholeDatabaseConfig)


@dataclass(frozen=True)
class LocalizeOutcome:
    run: LocalizeRun
    results: Path | None
    recording: Path | None


def _check_localize_paths(request: LocalizeRequest) -> None:
    """No output of localize may be one of its inputs, or the other output."""
    inputs = [("database MCAP", request.database), ("query MCAP", request.queries)]
    if request.model is not None:
        inputs.append(("model file", request.model))
    rrd = request.recording.rrd if request.recording is not None else None
    outputs = [
        (what, p) for what, p in (("results file", request.results), ("recording", rrd)) if p is not None
    ]
    check_distinct(outputs, inputs)


def run_localize(
    request: LocalizeRequest,
    progress: StageProgress | None = None,
    on_run: Callable[[LocalizeRun], None] | None = None,
) -> LocalizeOutcome:
    """Localize, then write the results file and the recording where asked.

    ``on_run(run)`` is called once the protocol has run, before anything is written (the CLI
    prints the table there, so that it is shown even when a write fails). Progress is reported
    as stage ``localize``.
    """
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.localize import localize, write_results

    config = request.config or ProtocolConfig()
    resolve_workers(request.workers)
    _check_localize_paths(request)
    if request.results is not None:
        check_output_path(request.results, force=request.force)
    recording = request.recording if request.recording is not None and request.recording.wanted else None
    if recording is not None:
        check_record(recording, config)
    run = localize(
        request.database,
        request.queries,
        config,
        model=request.model,
        progress=for_stage(progress, "localize"),
        workers=request.workers,
        rankings=request.rankings,
        command=request.command,
        whole_database=request.whole_database,
        whole_database_progress=for_stage(progress, "whole database"),
    )
    if on_run is not None:
        on_run(run)
    results = (
        write_results(run, request.results, force=request.force) if request.results is not None else None
    )
    written = run_record(run, recording) if recording is not None else None
    return LocalizeOutcome(run=run, results=results, recording=written)


@dataclass(frozen=True)
class FrontierRequest:
    """Two converted sessions, what the frontier sweeps, and the folder its files go to."""

    database: Path
    queries: Path
    out: Path  # a folder: frontier.json, frontier.png/.svg, frontier.rrd
    config: FrontierConfig | None = None  # None: the paper's protocol, N = 2..15, codes of 1..64 B
    model: Path | None = None
    figure: bool = True
    recording: bool = True
    workers: int | None = None
    force: bool = False
    command: tuple[str, ...] | None = None


@dataclass(frozen=True)
class FrontierOutcome:
    run: FrontierRun
    written: tuple[Path, ...]


def run_frontier(request: FrontierRequest, progress: StageProgress | None = None) -> FrontierOutcome:
    """Sweep the compression frontier and write its files; progress as stage ``frontier``."""
    from relattr_viz.frontier import check_frontier_outputs, frontier, frontier_outputs, write_frontier

    resolve_workers(request.workers)
    outputs = frontier_outputs(request.out, request.figure, request.recording)
    inputs = [("database MCAP", request.database), ("query MCAP", request.queries)]
    if request.model is not None:
        inputs.append(("model file", request.model))
    check_frontier_outputs(outputs, inputs, request.force)
    if request.figure:
        from relattr_viz.viz.frontier_plot import check_plotting

        check_plotting()
    run = frontier(
        request.database,
        request.queries,
        request.config,
        model=request.model,
        progress=for_stage(progress, "frontier"),
        workers=request.workers,
        command=request.command,
    )
    return FrontierOutcome(run=run, written=tuple(write_frontier(run, outputs, force=request.force)))
