"""The train stage: relative-attribute rankers trained on OSR -> a model file and its model card
(:class:`TrainRequest` -> :class:`~relattr_viz.attributes.card.TrainResult`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.attributes.settings import (
    DEFAULT_FEATURES,
    DEFAULT_RANKER,
    DEFAULT_TRAIN_PER_CATEGORY,
    TrainSettings,
)
from relattr_viz.progress import StageProgress

if TYPE_CHECKING:  # imported where used: the CLI imports this module without torch
    from relattr_viz.attributes.card import TrainResult

__all__ = ["TrainRequest", "check_train", "run_train"]


@dataclass(frozen=True)
class TrainRequest:
    """What ``relattr-viz train-attributes`` asks for (each field is the flag of its name); the
    defaults reproduce the shipped default model."""

    osr: Path
    out: Path
    features: str = DEFAULT_FEATURES
    ranker: str = DEFAULT_RANKER
    augment_copies: int = TrainSettings.augment_copies
    seed: int = 0
    train_per_category: int = DEFAULT_TRAIN_PER_CATEGORY
    force: bool = False


def check_train(request: TrainRequest) -> TrainSettings:
    """The training settings of ``request``, checked before torch is imported (ConfigError)."""
    return TrainSettings(augment_copies=request.augment_copies)


def run_train(request: TrainRequest, progress: StageProgress | None = None) -> TrainResult:
    """Train (:func:`~relattr_viz.attributes.train.train_attributes`) and write the model file and
    its card; returns what was done. Progress is reported per training stage."""
    settings = check_train(request)
    from relattr_viz.attributes.train import train_attributes

    return train_attributes(
        request.osr,
        request.features,
        request.ranker,
        request.out,
        seed=request.seed,
        train_per_category=request.train_per_category,
        settings=settings,
        progress=progress,
        force=request.force,
    )
