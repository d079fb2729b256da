"""``relattr-viz fit-codes``: equal-bytes codes fit on the OSR training images, added to a model file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.cli import options as o
from relattr_viz.cli.app import command
from relattr_viz.cli.progress import progress
from relattr_viz.cli.report import reported, say
from relattr_viz.stages.fit_codes import FitCodesRequest, code_sizes, run_fit_codes

__all__ = ["fit_codes"]


@command("fit-codes")
def fit_codes(
    model: Annotated[Path, typer.Option("--model", help="Model file to add the code fits to.")],
    osr: o.Osr,
    out: o.ModelOut,
    bytes_: Annotated[
        str | None,
        typer.Option(
            "--bytes",
            help="Code sizes in bytes, comma-separated (default: BRS's and RRS's for the model's M "
            "and N = 8, e.g. 3,27).",
        ),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed of the split and the fits (default: the model's training seed).")
    ] = None,
    train_per_category: o.TrainPerCategory = o.train_per_category_default,
    force: o.ReplaceModel = False,
) -> None:
    """Fit PCA-sign, ITQ and PQ codes of the model's feature on the OSR training images (no labels)
    and write a copy of the model with them (the rankers' tensors unchanged) and its card."""
    with reported(out):
        request = FitCodesRequest(
            model=model,
            osr=osr,
            out=out,
            bytes=bytes_,
            seed=seed,
            train_per_category=train_per_category,
            force=force,
        )
        code_sizes(request.bytes)  # checked before torch is imported and the bar is drawn
        with progress("fit-codes") as bar:
            fits = run_fit_codes(request, progress=lambda _stage, done, total: bar(done, total))
    held = ", ".join(f"{s.value} {b} B" for s, b in fits.fits)
    say(f"wrote {out}: {held}, fit on {fits.train_images} {fits.fit}")
