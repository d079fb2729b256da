"""The localize-many stage: converted sessions -> the matrix JSON of every pair and optionally
its recording, on Ray (:class:`LocalizeManyRequest` -> :class:`LocalizeManyOutcome`).

Every check that can fail runs before Ray starts. Each session is loaded once by a Ray task
(:func:`load_task`), and each pair is the localize stage (:func:`pair_task` runs
:func:`~relattr_viz.stages.localize.run_localize`, every check of a single ``localize`` included);
the Ray side (submitting and collecting the tasks) is :mod:`relattr_viz.cluster.matrix`'s."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from relattr_viz.atomic import check_distinct, check_output_path
from relattr_viz.cluster.engine import RayOptions
from relattr_viz.cluster.runner import EngineOptions
from relattr_viz.errors import ConfigError, OutputError, RelattrError, printable
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.progress import Progress
from relattr_viz.runs.matrix import MatrixRun, SessionEntry
from relattr_viz.stages.localize import LocalizeRequest, run_localize

if TYPE_CHECKING:
    from relattr_viz.runs.sessions import LoadedSession

__all__ = [
    "LocalizeManyOutcome",
    "LocalizeManyRequest",
    "load_task",
    "localize_many",
    "pair_task",
    "run_localize_many",
]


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
    #: another converted session whose features fit every pair's ``-session`` codes (None: none)
    fit_session: Path | None = None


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


def _check_distinct(request: LocalizeManyRequest, sessions: Sequence[Path]) -> None:
    """No output is an input (a session, a bag's files, the model, the fit session) or the other
    output: checked before Ray starts."""
    inputs = [pair for path in sessions for pair in session_inputs("session", path)]
    if request.model is not None:
        inputs.append(("model file", request.model))
    fit = request.fit_session
    if fit is not None:
        if not fit.exists():
            raise ConfigError("does not exist", fit, option="fit_session")
        inputs += session_inputs("fit session", fit)
    outputs = [("matrix JSON", request.results)] + ([("recording", request.rrd)] if request.rrd else [])
    check_distinct(outputs, inputs)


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
    from relattr_viz.runs.matrix import collect_mcaps, read_entries, resolve_pairs, write_matrix

    ray = ray or RayOptions()
    config = request.config or ProtocolConfig()
    _check_outputs(request)
    sessions = collect_mcaps(request.inputs)
    _check_distinct(request, sessions)
    entries = read_entries(sessions)
    pairs = resolve_pairs(entries, request.pairs)
    with ray_cluster(ray.address, num_cpus=ray.num_cpus, timeout_s=ray.timeout_s):
        run = localize_many(
            entries,
            pairs,
            config,
            model=request.model,
            progress=progress,
            max_retries=request.max_retries,
            fit_session=request.fit_session,
        )
    if on_run is not None:
        on_run(run)
    results = write_matrix(run, request.results, force=request.force, command=request.command)
    recording = None
    if request.rrd is not None:
        from relattr_viz.viz.matrix_view import record_matrix

        recording = record_matrix(run, request.rrd, force=request.force)
    return LocalizeManyOutcome(run=run, results=results, recording=recording)


def load_task(path: str) -> LoadedSession | str:
    """A converted session as arrays, or its error as a string (a Ray task)."""
    from relattr_viz.runs.sessions import load_session

    try:
        return load_session(Path(path))
    except RelattrError as exc:
        return printable(str(exc))


def pair_task(
    database: LoadedSession | str,
    queries: LoadedSession | str,
    config: ProtocolConfig,
    model: str | None,
    fit: LoadedSession | str | None = None,
) -> dict[str, Any] | str:
    """The localize stage on one pair of loaded sessions (a Ray task): its results dict, or its
    error (a side that could not be loaded gives its own). ``fit``: the loaded ``--fit-session``."""
    if isinstance(database, str):
        return database
    if isinstance(queries, str):
        return queries
    if isinstance(fit, str):
        return fit
    request = LocalizeRequest(
        database,
        queries,
        config,
        model=None if model is None else Path(model),
        workers=1,
        whole_database=None,
        fit_session=fit,
    )
    try:
        run = run_localize(request).run
    except RelattrError as exc:
        return printable(str(exc))
    return run.to_dict()


def localize_many(
    entries: Sequence[SessionEntry],
    pairs: Sequence[tuple[int, int]],
    config: ProtocolConfig | None = None,
    *,
    model: Path | None = None,
    progress: Progress | None = None,
    max_retries: int = 3,
    poll_s: float = 0.5,
    fit_session: Path | None = None,
) -> MatrixRun:
    """Run every pair on the connected cluster, one :func:`pair_task` each (see
    :func:`~relattr_viz.cluster.matrix.run_pairs`); a failed pair fails alone (its ``error``).
    ``fit_session`` fits every pair's ``-session`` codes."""
    from relattr_viz.cluster.matrix import run_pairs

    return run_pairs(
        load_task,
        pair_task,
        entries,
        pairs,
        config or ProtocolConfig(),
        model=model,
        progress=progress,
        max_retries=max_retries,
        poll_s=poll_s,
        fit_session=fit_session,
    )
