"""``relattr-viz frontier``: accuracy against bytes per image for every kind of code."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli import protocol_options as po
from relattr_viz.cli.app import command
from relattr_viz.cli.progress import staged_progress
from relattr_viz.cli.report import reported, say
from relattr_viz.limits import MAX_PROTOTYPES, number_list

if TYPE_CHECKING:
    from relattr_viz.localization.config import ProtocolConfig, WholeDatabaseConfig
    from relattr_viz.localization.frontier_types import FrontierConfig

__all__ = ["frontier"]


Out = Annotated[Path, typer.Option("--out", "-o", help="Folder for frontier.json, .png, .svg and .rrd.")]
Prototypes = Annotated[
    int, typer.Option(help="N of the codes' and abs-* points (BRS and RRS sweep --prototype-range).")
]
WholeDatabase = Annotated[
    bool, typer.Option("--whole-database/--no-whole-database", help="Also score R@1 on the whole database.")
]


@dataclass(frozen=True)
class SweepFlags:
    """The frontier's points: BRS and RRS over N, the codes over their sizes, the OSR-fit codes."""

    prototype_range: Annotated[str, typer.Option(help="N of the BRS and RRS points.")] = "2-15"
    code_bytes: Annotated[
        str, typer.Option("--code-bytes", help="Sizes (bytes) of the PCA-sign, ITQ and PQ points.")
    ] = "1,2,3,4,8,16,27,32,64"


@dataclass(frozen=True)
class FrontierExtras:
    """The model file's OSR-fit codes as more points, and the figure and recording besides
    frontier.json."""

    osr: Annotated[bool, typer.Option("--osr/--no-osr", help="Add the model file's OSR-fit codes.")] = True
    figure: Annotated[bool, typer.Option("--figure/--no-figure", help="Write the PNG and SVG figure.")] = True
    rrd: Annotated[bool, typer.Option("--rrd/--no-rrd", help="Write the Rerun recording.")] = True


def _config(
    protocol: ProtocolConfig, sweep: SweepFlags, whole: WholeDatabaseConfig | None, osr: bool
) -> FrontierConfig:
    """The frontier's configuration; a malformed ``--prototype-range`` or ``--code-bytes`` is refused
    before a range is expanded (:func:`~relattr_viz.limits.number_list`, every command's parser)."""
    from relattr_viz.localization.frontier_types import FrontierConfig
    from relattr_viz.localization.methods import MAX_SIZED_BYTES

    prototypes = number_list(sweep.prototype_range, "prototype_range", 1, MAX_PROTOTYPES, ranges=True)
    sizes = number_list(sweep.code_bytes, "code_bytes", 1, MAX_SIZED_BYTES, ranges=True, what="byte counts")
    return FrontierConfig(
        protocol=protocol, whole=whole, prototype_range=prototypes, code_bytes=sizes, osr=osr
    )


@command()
def frontier(
    database: Annotated[Path, typer.Argument(help="MCAP of the database session (from convert).")],
    queries: Annotated[Path, typer.Argument(help="MCAP of the query session (from convert).")],
    out: Out,
    trials: po.Trials = po.trials_default,
    classes: po.Classes = po.classes_default,
    prototypes: Prototypes = po.prototypes_default,
    sweep: SweepFlags = SweepFlags(),
    seed: po.Seed = po.seed_default,
    positive_radius: po.PositiveRadius = po.radius_default,
    draws: po.Draws = po.draws_default,
    whole_database: WholeDatabase = True,
    extras: FrontierExtras = FrontierExtras(),
    model: o.DescriptorModel = None,
    fit_session: po.FitSession = None,
    ext: o.Ext = None,
    workers: o.ScoringThreads = None,
    force: o.ReplaceOutputs = False,
) -> None:
    """Accuracy against bytes per image: BRS and RRS over N, codes over size, references."""
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.localization.config import WholeDatabaseConfig
    from relattr_viz.runs.descriptor_files import ExternalSpec
    from relattr_viz.stages.frontier import FrontierRequest, run_frontier

    t0 = time.perf_counter()
    with reported(out):
        protocol = ProtocolConfig(
            trials=trials,
            classes=classes,
            prototypes=prototypes,
            seed=seed,
            methods=("brs",),
            positive_radius=positive_radius,
        )
        whole = WholeDatabaseConfig(draws=draws) if whole_database else None
        request = FrontierRequest(
            database,
            queries,
            out,
            _config(protocol, sweep, whole, extras.osr),
            model=model,
            figure=extras.figure,
            recording=extras.rrd,
            workers=workers,
            force=force,
            command=("relattr-viz", *sys.argv[1:]),
            fit_session=fit_session,
            ext=tuple(ExternalSpec.parse(text) for text in ext or ()),
        )
        with staged_progress() as progress:
            outcome = run_frontier(request, progress)
        from relattr_viz.viz.frontier_view import frontier_table

        for line in frontier_table(outcome.run.results).splitlines():
            say(line)
        for path in outcome.written:
            say(f"wrote {path}")
    say(f"done in {time.perf_counter() - t0:.1f} s")
