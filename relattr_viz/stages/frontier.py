"""The frontier stage: two converted sessions -> the compression frontier's JSON, figure and
recording (:class:`FrontierRequest` -> :class:`FrontierOutcome`).

The run and its JSON are :mod:`relattr_viz.runs.frontier`'s; the figure and the recording are
views of it (:mod:`relattr_viz.viz.frontier_plot`, :mod:`relattr_viz.viz.frontier_view`). Every
output is checked before the sweep starts, and each file is written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct, check_output_path, folders_undone_on_failure
from relattr_viz.limits import resolve_workers
from relattr_viz.mcapio.ros2.bag import session_inputs
from relattr_viz.progress import StageProgress, for_stage

if TYPE_CHECKING:  # imported where used: convert needs neither torch nor the localization kernels
    from relattr_viz.localization.frontier_types import FrontierConfig
    from relattr_viz.runs.descriptor_files import ExternalSpec
    from relattr_viz.runs.frontier import FrontierRun

__all__ = [
    "FRONTIER_FILES",
    "FrontierOutcome",
    "FrontierRequest",
    "check_frontier_outputs",
    "frontier_outputs",
    "run_frontier",
]

#: the files of an output folder, by role
FRONTIER_FILES = {
    "results": "frontier.json",
    "figure": "frontier.png",
    "figure_svg": "frontier.svg",
    "recording": "frontier.rrd",
}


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
    #: another converted session whose features fit the ``<scheme>-<b>B-session`` series
    fit_session: Path | None = None
    #: descriptors computed elsewhere, each drawn as its own series (``ext-<name>``)
    ext: tuple[ExternalSpec, ...] = ()


@dataclass(frozen=True)
class FrontierOutcome:
    """The run, and the files written (the JSON first, then the figure and the recording)."""

    run: FrontierRun
    written: tuple[Path, ...]


def frontier_outputs(out_dir: Path, figure: bool, recording: bool) -> dict[str, Path]:
    """The files a run writes into ``out_dir``, by role."""
    roles = ["results"] + (["figure", "figure_svg"] if figure else []) + (["recording"] if recording else [])
    return {role: Path(out_dir) / FRONTIER_FILES[role] for role in roles}


def check_frontier_outputs(outputs: dict[str, Path], inputs: Sequence[tuple[str, Path]], force: bool) -> None:
    """Refuse, before any work, outputs that are inputs or exist without ``force`` (this module
    imports neither torch nor the sessions' readers: the check comes before seconds of loading)."""
    check_distinct([(f"frontier {role}", p) for role, p in outputs.items()], inputs)
    for p in outputs.values():
        check_output_path(p, force=force)


def run_frontier(request: FrontierRequest, progress: StageProgress | None = None) -> FrontierOutcome:
    """Sweep the compression frontier and write its files; progress as stages ``frontier`` (the
    scoring, from the start) and ``fitting codes`` (the codes fit before the first run).

    The outputs are checked first, before anything is loaded; the output folder this run creates
    is removed again when the run fails or is interrupted before writing into it."""
    resolve_workers(request.workers)
    outputs = frontier_outputs(request.out, request.figure, request.recording)
    inputs = session_inputs("database MCAP", request.database) + session_inputs("query MCAP", request.queries)
    if request.model is not None:
        inputs.append(("model file", request.model))
    if request.fit_session is not None:
        inputs += session_inputs("fit session", request.fit_session)
    from relattr_viz.runs.descriptor_files import external_inputs

    inputs += external_inputs(request.ext)
    with folders_undone_on_failure(request.out):
        check_frontier_outputs(outputs, inputs, request.force)
        if request.figure:
            from relattr_viz.viz.frontier_plot import check_plotting

            check_plotting()
        from relattr_viz.runs.frontier import frontier

        run = frontier(
            request.database,
            request.queries,
            request.config,
            model=request.model,
            progress=for_stage(progress, "frontier"),
            workers=request.workers,
            command=request.command,
            fit_progress=for_stage(progress, "fitting codes"),
            fit_session=request.fit_session,
            external=request.ext,
        )
        return FrontierOutcome(run=run, written=tuple(_write(run, outputs, request.force)))


def _write(run: FrontierRun, outputs: dict[str, Path], force: bool) -> list[Path]:
    """The JSON, then the figure and the recording where asked (``outputs`` by role, from
    :func:`frontier_outputs`); returns the files written."""
    from relattr_viz.runs.frontier import write_frontier_results

    written = [write_frontier_results(run, outputs["results"], force=force)]
    if "figure" in outputs:
        from relattr_viz.viz.frontier_plot import write_frontier_figure

        written += write_frontier_figure(
            outputs["figure"].with_suffix(""), run.results, run.title, force=force
        )
    if "recording" in outputs:
        from relattr_viz.viz.frontier_view import record_frontier

        written.append(record_frontier(run.results, outputs["recording"], run.title, force=force))
    return written
