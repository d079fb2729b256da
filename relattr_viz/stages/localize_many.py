"""The localize-many stage: converted sessions -> the matrix JSON of every pair and optionally
its recording, on Ray (:class:`LocalizeManyRequest` -> :class:`LocalizeManyOutcome`).

Every check that can fail runs before Ray starts."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from relattr_viz.atomic import check_output_path
from relattr_viz.cluster.engine import RayOptions, import_ray
from relattr_viz.cluster.runner import EngineOptions
from relattr_viz.errors import ConfigError, OutputError, RelattrError, printable
from relattr_viz.localization import ProtocolConfig
from relattr_viz.progress import Progress
from relattr_viz.runs.matrix import Cell, SessionEntry

if TYPE_CHECKING:
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.matrix import MatrixRun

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
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.matrix import collect_mcaps, read_entries, resolve_pairs, write_matrix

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
        from relattr_viz.viz.matrix_view import record_matrix

        recording = record_matrix(run, request.rrd, force=request.force)
    return LocalizeManyOutcome(run=run, results=results, recording=recording)


def load_task(path: str) -> Any:
    """A converted session as arrays (LoadedSession), or its error as a string (a Ray task)."""
    from relattr_viz.runs.sessions import load_session

    try:
        return load_session(Path(path))
    except RelattrError as exc:
        return printable(str(exc))


def pair_task(database: Any, queries: Any, config: ProtocolConfig, model: str | None) -> dict[str, Any] | str:
    """``localize`` on one pair of loaded sessions (a Ray task): its results dict, or its error."""
    from relattr_viz.runs.localize import localize

    for side in (database, queries):
        if isinstance(side, str):
            return side
    try:
        run = localize(database, queries, config, model=None if model is None else Path(model), workers=1)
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
) -> MatrixRun:
    """Run every pair on the connected cluster; a failed pair fails alone (its ``error``)."""
    ray = import_ray()
    t0 = time.perf_counter()
    config = config or ProtocolConfig()
    if not pairs:
        raise ConfigError("no session pairs to localize")
    model_arg = None if model is None else str(Path(model).resolve())
    used = sorted({i for p in pairs for i in p})
    load = ray.remote(load_task).options(num_cpus=1, max_retries=max_retries)
    loaded = {i: load.remote(str(entries[i].path)) for i in used if entries[i].error is None}
    task = ray.remote(pair_task).options(num_cpus=1, max_retries=max_retries, retry_exceptions=False)
    refs: dict[Any, tuple[int, int]] = {}
    cells: dict[tuple[int, int], Cell] = {}
    for db, q in pairs:
        bad = entries[db].error or entries[q].error
        if bad is not None:
            cells[(db, q)] = Cell(db, q, error=bad)
        else:
            refs[task.remote(loaded[db], loaded[q], config, model_arg)] = (db, q)
    if progress is not None:
        progress(len(cells), len(pairs))
    try:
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
                progress(len(cells), len(pairs))
    except BaseException:
        started = [*refs, *loaded.values()]
        for ref in started:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        with contextlib.suppress(Exception):  # the killed tasks end before the driver does
            ray.wait(started, num_returns=len(started), timeout=5.0)
        raise
    return MatrixRun(
        sessions=tuple(entries),
        cells=tuple(cells[p] for p in pairs),
        config=config,
        seconds=time.perf_counter() - t0,
    )
