"""The localize stage: two converted sessions -> results, and the results file and recording
where asked (:class:`LocalizeRequest` -> :class:`LocalizeOutcome`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct, check_output_path
from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.limits import resolve_workers
from relattr_viz.localization.config import ProtocolConfig, WholeDatabaseConfig
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.progress import StageProgress, for_stage
from relattr_viz.stages.record import RecordOptions, check_record, run_record

if TYPE_CHECKING:  # imported where used: the CLI starts without the localization kernels
    from relattr_viz.runs.descriptor_files import ExternalSpec
    from relattr_viz.runs.localize import LocalizeRun
    from relattr_viz.runs.sessions import LoadedSession

__all__ = ["SAVED_RANKS", "LocalizeOutcome", "LocalizeRequest", "run_localize"]


#: matches per query that ``--save-rankings`` keeps: enough for the metric Recall@20
SAVED_RANKS = 20


@dataclass(frozen=True)
class LocalizeRequest:
    """Two converted sessions (MCAP paths, or sessions already loaded), the protocol, and what to
    write of the run."""

    database: Path | LoadedSession
    queries: Path | LoadedSession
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
    #: where to draw the whole-database curves (``<curves>.png`` and ``.svg``; None: not drawn)
    curves: Path | None = None
    #: another converted session whose features fit the ``-session`` codes (None: none)
    fit_session: Path | LoadedSession | None = None
    #: descriptors computed elsewhere for both sessions, each adding its ``ext-<name>`` methods
    ext: tuple[ExternalSpec, ...] = ()
    #: where to write hloc's retrieval pairs (None: not written), by which method, how many a query
    pairs_out: Path | None = None
    pairs_method: str = "brs"
    pairs_k: int = 20


@dataclass(frozen=True)
class LocalizeOutcome:
    run: LocalizeRun
    results: Path | None
    recording: Path | None
    curves: tuple[Path, ...] = ()
    pairs: Path | None = None


def _check_localize_paths(request: LocalizeRequest) -> None:
    """No output of localize may be one of its inputs, or the other output."""
    inputs = [  # a bag with its metadata.yaml and .mcap, which may be links to files elsewhere
        pair
        for what, side in (("database MCAP", request.database), ("query MCAP", request.queries))
        for pair in session_inputs(what, side if isinstance(side, Path) else side.path)
    ]
    if request.model is not None:
        inputs.append(("model file", request.model))
    fit = request.fit_session
    if fit is not None:
        inputs += session_inputs("fit session", fit if isinstance(fit, Path) else fit.path)
    from relattr_viz.runs.descriptor_files import external_inputs

    inputs += external_inputs(request.ext)
    rrd = request.recording.rrd if request.recording is not None else None
    named = (("results file", request.results), ("recording", rrd), ("pairs file", request.pairs_out))
    outputs = [(what, p) for what, p in named if p is not None]
    outputs += [("curves figure", p) for p in _curve_files(request)]
    check_distinct(outputs, inputs)


def _curve_files(request: LocalizeRequest) -> list[Path]:
    from relattr_viz.viz.frontier_plot import FIGURE_SUFFIXES

    stem = request.curves
    return [] if stem is None else [stem.with_name(stem.name + s) for s in FIGURE_SUFFIXES]


def _check_curves(request: LocalizeRequest) -> None:
    """Before any work: the curves need the whole-database protocol and matplotlib, and their
    files must be free (or ``force``)."""
    if request.curves is None:
        return
    from relattr_viz.viz.frontier_plot import check_plotting

    if request.whole_database is None:
        raise ConfigError(
            f"{option_flag('curves')} draws the whole-database curves: leave out "
            f"{option_flag('whole_database', negated=True)}",
            option="curves",
        )
    check_plotting()
    for path in _curve_files(request):
        check_output_path(path, force=request.force)


def _write_curves(run: LocalizeRun, request: LocalizeRequest) -> tuple[Path, ...]:
    from relattr_viz.viz.curves_plot import write_curves_figure

    if request.curves is None or run.whole_database is None:
        return ()
    curves = run.to_dict()["whole_database"]["curves"]  # folded twins left out, as in the file
    title = f"{run.database.session} (database) vs {run.queries.session} (queries), whole database"
    stem = request.curves.with_name(request.curves.name + ".png")  # with_suffix keeps "a.b" whole
    return tuple(write_curves_figure(stem, curves, title, force=request.force))


def _check_pairs(request: LocalizeRequest, config: ProtocolConfig) -> None:
    """Before any work: the pairs' method and K, and their file free (or ``force``)."""
    if request.pairs_out is None:
        return
    from relattr_viz.localization.methods import external_methods
    from relattr_viz.runs.pairs import check_pairs

    methods = (*config.methods, *(m for s in request.ext for m in external_methods(s.name)))
    check_pairs(request.pairs_method, request.pairs_k, methods)
    check_output_path(request.pairs_out, force=request.force)


def _write_pairs(run: LocalizeRun, request: LocalizeRequest) -> Path | None:
    if request.pairs_out is None:
        return None
    from relattr_viz.runs.pairs import write_pairs

    return write_pairs(run, request.pairs_out, request.pairs_method, request.pairs_k, force=request.force)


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
    from relattr_viz.runs.localize import localize, write_results

    config = request.config or ProtocolConfig()
    resolve_workers(request.workers)
    _check_localize_paths(request)
    if request.results is not None:
        check_output_path(request.results, force=request.force)
    _check_curves(request)
    _check_pairs(request, config)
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
        fit_session=request.fit_session,
        external=request.ext,
    )
    if on_run is not None:
        on_run(run)
    results = (
        write_results(run, request.results, force=request.force) if request.results is not None else None
    )
    figures = _write_curves(run, request)
    pairs = _write_pairs(run, request)
    written = run_record(run, recording) if recording is not None else None
    return LocalizeOutcome(run=run, results=results, recording=written, curves=figures, pairs=pairs)
