"""The record stage: a Rerun recording of one trial of a localize run, to a file, a new viewer
or a URL (:class:`RecordOptions`).

:func:`check_record` refuses, before the run, a recording that could not be made of it (the
localize stage and the demo call it first); :func:`run_record` then works out what the recording
shows (:mod:`relattr_viz.viz.explain`) and writes it (:func:`relattr_viz.viz.recording.visualize`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_distinct

if TYPE_CHECKING:  # imported where used: the CLI imports this module for its defaults
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.localize import LocalizeRun
    from relattr_viz.viz.compare import PrCurves

__all__ = ["RecordOptions", "check_record", "default_shown_method", "run_record"]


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
        """Whether a recording is asked for at all (a file, a new viewer or a URL)."""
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
    from relattr_viz.viz.recording import check_request

    check_request(
        options.rrd,
        trial=options.trial,
        method=options.method,
        config=config,
        spawn=options.spawn,
        connect=options.connect,
        force=options.force,
    )


def run_record(run: LocalizeRun, options: RecordOptions, pr_curves: PrCurves | None = None) -> Path | None:
    """Record trial ``options.trial`` of ``run`` as ``options.method`` sees it; returns the .rrd
    written (None for a viewer only).

    ``pr_curves`` (``method -> (recall, precision)``) is the PR-curve view's data; by default each
    ranked method's top-1 curve of the trial (:func:`~relattr_viz.viz.explain.run_pr_curves`).
    """
    from relattr_viz.runs.localize import run_inputs
    from relattr_viz.viz.explain import explain_run, run_pr_curves, whole_database_view
    from relattr_viz.viz.recording import visualize
    from relattr_viz.viz.session import session_view

    if options.rrd is not None:
        check_distinct([("recording", Path(options.rrd))], run_inputs(run))
    check_record(options, run.results.config)
    if pr_curves is None:
        pr_curves = run_pr_curves(run, options.trial)
    detail, explanation = explain_run(run, options.trial, options.method, pr_curves)
    whole = whole_database_view(run, detail) if run.whole_database is not None else None
    return visualize(
        run.database.grid,
        session_view(run.database, "database"),
        session_view(run.queries, "queries"),
        run.results,
        detail,
        options.rrd,
        spawn=options.spawn,
        connect=options.connect,
        force=options.force,
        explanation=explanation,
        whole_database=whole,
        side_information=run.side_information,
    )
