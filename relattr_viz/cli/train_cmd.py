"""``relattr-viz train-attributes``: relative-attribute rankers trained on OSR."""

from __future__ import annotations

from typing import Annotated

import typer

from relattr_viz.attributes.settings import (
    DEFAULT_FEATURES,
    DEFAULT_RANKER,
    MAX_AUGMENT_COPIES,
    TrainSettings,
)
from relattr_viz.cli import options as o
from relattr_viz.cli.app import command
from relattr_viz.cli.defaults import default
from relattr_viz.cli.progress import progress
from relattr_viz.cli.report import reported, say
from relattr_viz.stages.train import TrainRequest, check_train, run_train

__all__ = ["train_attributes"]


@command("train-attributes")
def train_attributes(
    osr: o.Osr,
    out: o.ModelOut,
    features: Annotated[
        str,
        typer.Option(
            help="Feature extractor: efficientnet-lite0-bands (the default model's), "
            "efficientnet-lite0-layout, efficientnet-lite0 or gist."
        ),
    ] = DEFAULT_FEATURES,
    ranker: Annotated[
        str,
        typer.Option(help="Ranker kind: linear (per-image, the default model's), context, or both."),
    ] = DEFAULT_RANKER,
    augment_copies: Annotated[
        int,
        typer.Option(
            help="Photometric copies (night, exposure, low-res, haze) of each training image, "
            f"0..{MAX_AUGMENT_COPIES}."
        ),
    ] = default(TrainSettings, "augment_copies"),
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 0,
    train_per_category: o.TrainPerCategory = o.train_per_category_default,
    force: o.ReplaceModel = False,
) -> None:
    """Train relative-attribute rankers on OSR; writes the model and its model card (JSON).

    The defaults reproduce the shipped default model (efficientnet-lite0-bands).
    """
    with reported(out):
        request = TrainRequest(
            osr=osr,
            out=out,
            features=features,
            ranker=ranker,
            augment_copies=augment_copies,
            seed=seed,
            train_per_category=train_per_category,
            force=force,
        )
        check_train(request)  # before torch is imported and the bar is drawn
        with progress("train") as bar:
            result = run_train(request, progress=lambda _stage, done, total: bar(done, total))
    say(f"wrote {result.model} and {result.card}")
    for kind, acc in result.mean_accuracies().items():
        say(f"  held-out mean pairwise accuracy, {kind}: {acc:.4f}")
