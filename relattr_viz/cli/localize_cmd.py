"""``relattr-viz localize``: place recognition between two converted sessions."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli import protocol_options as po
from relattr_viz.cli.app import command
from relattr_viz.cli.progress import staged_progress
from relattr_viz.cli.report import reported, say, warn
from relattr_viz.cli.table import print_results
from relattr_viz.stages.localize import SAVED_RANKS
from relattr_viz.stages.record import RecordOptions

if TYPE_CHECKING:
    from relattr_viz.runs.localize import LocalizeRun

__all__ = ["PairsFlags", "RecordFlags", "localize", "same_session"]


def same_session(run: LocalizeRun) -> str | None:
    """Why the database and the queries are one session (:attr:`LocalizeRun.same_session`: one
    file, or one session name), or None."""
    if not run.same_session:
        return None
    db, q = run.database, run.queries
    if db.path.resolve() == q.path.resolve():
        return f"the database and the queries are the same file ({db.path}): every query finds itself"
    return (
        f"the database and the queries are the same session ({db.session}): "
        "the results measure no change between sessions"
    )


def _show_run(wide: bool) -> Callable[[LocalizeRun], None]:
    def show(run: LocalizeRun) -> None:
        why = same_session(run)
        if why is not None:
            warn(why)
        print_results(run, wide=wide)

    return show


_RECORD = RecordOptions()

Database = Annotated[Path, typer.Argument(help="MCAP of the database session (from convert).")]
Queries = Annotated[Path, typer.Argument(help="MCAP of the query session (from convert).")]
Out = Annotated[
    Path | None, typer.Option("--out", "-o", help="Write the machine-readable results (JSON) here.")
]
Curves = Annotated[
    Path | None,
    typer.Option(
        "--curves",
        help="Draw the whole-database Recall@N and precision-recall curves as PATH.png and "
        "PATH.svg (needs the plot extra).",
    ),
]
SaveRankings = Annotated[
    bool,
    typer.Option(
        "--save-rankings",
        help=f"Keep each query's first {SAVED_RANKS} matches per method in the results file, in "
        "each trial and in the whole database (prototype draw 0) (large).",
    ),
]


@dataclass(frozen=True)
class PairsFlags:
    """hloc's retrieval pairs: where, by which method, how many matches a query."""

    pairs_out: Annotated[
        Path | None,
        typer.Option(
            "--pairs-out",
            help="Write hloc's retrieval pairs here: 'query_name db_name' lines, each query's first "
            "matches in the whole database.",
        ),
    ] = None
    pairs_method: Annotated[str, typer.Option(help="The method that ranks the pairs (one of the run's).")] = (
        "brs"
    )
    pairs_k: Annotated[int, typer.Option(help="Matches per query in the pairs file (1 to 100).")] = 20


@dataclass(frozen=True)
class RecordFlags:
    """The Rerun recording of one trial (:class:`RecordOptions`): where it goes, what it shows."""

    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Write a Rerun recording of one trial here (.rrd).")
    ] = _RECORD.rrd
    spawn: Annotated[bool, typer.Option("--spawn", help="Stream the recording to a new viewer.")] = (
        _RECORD.spawn
    )
    connect: Annotated[
        str | None, typer.Option(help="Stream the recording to a running viewer at this URL.")
    ] = _RECORD.connect
    show_trial: Annotated[int, typer.Option(help="Trial shown in the recording.")] = _RECORD.trial
    show_method: Annotated[
        str | None,
        typer.Option(
            help="Method shown in the recording (default: the first of --methods that ranks; "
            f"{RecordOptions.method} without --methods)."
        ),
    ] = None
    top_k: Annotated[int, typer.Option(help="Matches shown per query in the recording.")] = po.top_k_default

    def options(self, chosen: tuple[str, ...] | None, force: bool) -> RecordOptions:
        """The recording, showing ``--show-method`` or the first of the ``chosen`` methods that ranks."""
        from relattr_viz.stages.record import default_shown_method

        shown = self.show_method if self.show_method is not None else default_shown_method(chosen)
        return RecordOptions(self.rrd, self.spawn, self.connect, self.show_trial, shown, force=force)


@command()
def localize(
    database: Database,
    queries: Queries,
    protocol: po.ProtocolFlags = po.ProtocolFlags(),
    out: Out = None,
    model: o.DescriptorModel = None,
    recording: RecordFlags = RecordFlags(),
    wide: o.Wide = False,
    save_rankings: SaveRankings = False,
    curves: Curves = None,
    workers: o.ScoringThreads = None,
    whole_database: po.WholeDatabase = True,
    draws: po.Draws = po.draws_default,
    fit_session: po.FitSession = None,
    ext: o.Ext = None,
    pairs: PairsFlags = PairsFlags(),
    force: o.ReplaceOutputs = False,
) -> None:
    """Place recognition between two converted sessions with the paper's protocol."""
    from relattr_viz.localization.config import WholeDatabaseConfig
    from relattr_viz.runs.descriptor_files import ExternalSpec
    from relattr_viz.stages.localize import LocalizeRequest, run_localize

    t0 = time.perf_counter()
    with reported(out):
        config = protocol.config(top_k=recording.top_k)
        request = LocalizeRequest(
            database,
            queries,
            config,
            model=model,
            results=out,
            recording=recording.options(protocol.chosen(), force),
            workers=workers,
            force=force,
            rankings=SAVED_RANKS if save_rankings else 0,
            command=("relattr-viz", *sys.argv[1:]),
            whole_database=WholeDatabaseConfig(draws=draws) if whole_database else None,
            curves=curves,
            fit_session=fit_session,
            ext=tuple(ExternalSpec.parse(text) for text in ext or ()),
            pairs_out=pairs.pairs_out,
            pairs_method=pairs.pairs_method,
            pairs_k=pairs.pairs_k,
        )
        with staged_progress() as progress:
            outcome = run_localize(request, progress, on_run=_show_run(wide))
        for written in (outcome.results, outcome.pairs):
            if written is not None:
                say(f"wrote {written}")
        for figure in outcome.curves:
            say(f"wrote {figure}")
        if outcome.recording is not None:
            say(f"wrote {outcome.recording} (open it with: rerun {outcome.recording})")
    say(f"done in {time.perf_counter() - t0:.1f} s")
