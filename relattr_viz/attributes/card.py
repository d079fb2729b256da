"""The model card: what a training run did and how well it did, from its :class:`TrainResult`.

The card is written beside the weights as ``<out stem>.card.json`` (``x.safetensors`` ->
``x.card.json``). Its top-level ``mean_accuracy`` is that of the best ranker kind in the file,
named by ``mean_accuracy_ranker``; each kind's own figure is under ``accuracy``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from relattr_viz.atomic import atomic_write
from relattr_viz.attributes.settings import TrainSettings

__all__ = ["SplitSummary", "TrainData", "TrainResult", "build_card", "card_path", "write_card"]


def card_path(out: Path) -> Path:
    """Where the model card of ``out`` goes: ``<stem>.card.json`` beside it."""
    out = Path(out)
    return out.with_name(out.stem + ".card.json")


@dataclass(frozen=True)
class TrainData:
    """What was read: the OSR folder, its layout, and the images found, used and skipped."""

    folder: Path
    layout: str
    images_found: int
    images_used: int
    skipped: tuple[Path, ...]


@dataclass(frozen=True)
class SplitSummary:
    description: str
    train_images: int
    test_images: int
    per_category: dict[str, dict[str, int]]


@dataclass(frozen=True)
class TrainResult:
    """One training run: what it wrote, on what, with which settings, and how well it does."""

    model: Path
    card: Path
    sha256: str
    feature_name: str
    feature_fingerprint: str
    rankers: tuple[str, ...]
    backbone: str
    attribute_names: tuple[str, ...]
    scene_categories: tuple[str, ...]
    orderings_source: str
    data: TrainData
    split: SplitSummary
    settings: TrainSettings
    ranker: str
    seed: int
    train_per_category: int
    test_per_category: int | None
    accuracy: dict[str, Any]
    best_ranker: str
    train_seconds: float
    #: the equal-bytes code fits stored with the weights (what they were fit on, which codes)
    codes: dict[str, Any] | None = None

    def mean_accuracies(self) -> dict[str, float]:
        """Held-out mean pairwise accuracy of each ranker kind."""
        return {
            kind: float(entry["mean_accuracy"])
            for kind, entry in self.accuracy.items()
            if isinstance(entry, dict) and isinstance(entry.get("mean_accuracy"), float)
        }


def _evaluation_text(s: TrainSettings, seed: int) -> str:
    return (
        "pairwise accuracy on held-out images of different category-level strength (ties "
        "excluded; equal scores count 1/2). linear: all held-out pairs. context and "
        f"linear_on_sets: ordered pairs within {s.eval_sets} random held-out sets of {s.set_size} "
        f"images (seed {seed + 1}). Heads evaluated as stored (float16)."
    )


def _relative(path: Path, folder: Path) -> str:
    """``path`` relative to the training folder (its name alone when it lies elsewhere)."""
    try:
        return str(Path(path).relative_to(folder))
    except ValueError:
        return Path(path).name


def build_card(result: TrainResult) -> dict[str, Any]:
    """The card's JSON document."""
    r = result
    return {
        "model_file": r.model.name,
        "sha256": r.sha256,
        "feature_name": r.feature_name,
        "feature_fingerprint": r.feature_fingerprint,
        "rankers": list(r.rankers),
        "backbone": r.backbone,
        "attribute_names": list(r.attribute_names),
        "scene_categories": list(r.scene_categories),
        "orderings_source": r.orderings_source,
        "data": {
            # the folder's name, not where it lay on the training machine (a card ships)
            "folder": r.data.folder.name,
            "layout": r.data.layout,
            "images_found": r.data.images_found,
            "images_used": r.data.images_used,
            "skipped_unreadable": len(r.data.skipped),
            "skipped_files": [_relative(p, r.data.folder) for p in r.data.skipped[:20]],
        },
        "split": {
            "description": r.split.description,
            "seed": r.seed,
            "train_images": r.split.train_images,
            "test_images": r.split.test_images,
            "per_category": r.split.per_category,
        },
        "settings": {
            **asdict(r.settings),
            "ranker": r.ranker,
            "seed": r.seed,
            "train_per_category": r.train_per_category,
            "test_per_category": r.test_per_category,
        },
        "evaluation": _evaluation_text(r.settings, r.seed),
        "accuracy": r.accuracy,
        "mean_accuracy": r.accuracy[r.best_ranker]["mean_accuracy"],
        "mean_accuracy_ranker": r.best_ranker,
        "train_seconds": r.train_seconds,
        **({"codes": r.codes} if r.codes is not None else {}),
    }


def write_card(result: TrainResult, *, force: bool = False) -> Path:
    """Write the card of ``result`` atomically at ``result.card``."""
    with atomic_write(result.card, force=force) as fh:
        fh.write((json.dumps(build_card(result), indent=2) + "\n").encode())
    return result.card
