"""``relattr-viz demo``: the whole job on the built-in sample campus."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli import protocol_options as po
from relattr_viz.cli.app import command
from relattr_viz.cli.progress import staged_progress
from relattr_viz.cli.report import reported, say
from relattr_viz.cli.table import print_results
from relattr_viz.stages.demo import DEFAULT_FRAMES, DEFAULT_OUT_DIR, DEFAULT_RECORDING

__all__ = ["demo"]

Out = Annotated[Path, typer.Option("--out", "-o", help="Folder for the sample, MCAPs and results.")]
Rrd = Annotated[
    Path | None, typer.Option("--rrd", help=f"Rerun recording to write (default: {DEFAULT_RECORDING}).")
]
Seed = Annotated[int, typer.Option(help="Seed of the sample world and of the trials.")]
#: the sample's frames_per_session (not stored in any output, so the flag keeps its short name)
Frames = Annotated[int, typer.Option(help="Frames per sample session.")]


@command()
def demo(
    out: Out = DEFAULT_OUT_DIR,
    rrd: Rrd = None,
    seed: Seed = po.seed_default,
    frames: Frames = DEFAULT_FRAMES,
    trials: po.Trials = po.trials_default,
    positive_radius: po.PositiveRadius = po.radius_default,
    wide: o.Wide = False,
    workers: o.Workers = None,
    force: o.ReplaceOutputs = False,
) -> None:
    """The whole job on the built-in sample campus: generate, convert, localize, record."""
    from relattr_viz.localization import ALL_METHODS, ProtocolConfig
    from relattr_viz.stages.demo import run_demo

    with reported():
        # every method, the equal-bytes codes included (the shipped model holds their OSR fits)
        config = ProtocolConfig(
            trials=trials, seed=seed, positive_radius=positive_radius, methods=ALL_METHODS
        )
        typer.echo(
            f"built-in sample (not NCLT; its numbers are not the paper's): {frames} frames per session"
        )
        with staged_progress() as progress:
            result = run_demo(
                out,
                recording=rrd or DEFAULT_RECORDING,
                seed=seed,
                frames_per_session=frames,
                config=config,
                workers=workers,
                progress=progress,
                force=force,
                command=("relattr-viz", *sys.argv[1:]),
            )
    for s in result.converted:
        say(f"converted {s.output}: {s.frames_written} frames")
    print_results(result.run, wide=wide)
    say(f"wrote {result.results_path}")
    if result.recording is not None:
        say(f"wrote {result.recording}; open it with: rerun {result.recording}")
    say(f"done in {result.seconds:.0f} s")
