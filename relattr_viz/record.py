"""Stage 4 glue: a Rerun recording of one trial of a localization run (``localize --rrd``).

Explains the shown trial with :func:`relattr_viz.localization.explain_trial` and hands it, with the two
sessions' views, to :func:`relattr_viz.visualize.visualize`. Check a request before the run with
:func:`relattr_viz.visualize.check_request`.
"""

from __future__ import annotations

from pathlib import Path

from relattr_viz.localization import explain_trial
from relattr_viz.localize import LocalizeRun

__all__ = ["record_run"]


def record_run(
    run: LocalizeRun,
    rrd: Path | None,
    *,
    trial: int = 0,
    method: str = "rrs",
    spawn: bool = False,
    connect: str | None = None,
    force: bool = False,
) -> Path | None:
    """Record trial ``trial`` of ``run`` as seen by ``method``; returns the .rrd written (if any)."""
    from relattr_viz.atomic import check_distinct
    from relattr_viz.localize import run_inputs
    from relattr_viz.visualize import visualize
    from relattr_viz.viz.session import session_view

    if rrd is not None:
        check_distinct([("recording", Path(rrd))], run_inputs(run))
    context = run.model.context_strengths if run.model.has_context else None
    detail = explain_trial(
        run.database.descriptors,
        run.queries.descriptors,
        run.results.config,
        trial,
        method,
        context_strengths=context,
    )
    return visualize(
        run.database.grid,
        session_view(run.database, "database"),
        session_view(run.queries, "queries"),
        run.results,
        detail,
        rrd,
        spawn=spawn,
        connect=connect,
        force=force,
    )
