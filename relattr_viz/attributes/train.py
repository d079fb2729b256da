"""Train relative-attribute models on OSR and write the model file plus its model card.

``train_attributes(osr_dir, features, ranker, out)`` runs the steps in order and returns a
:class:`~relattr_viz.attributes.card.TrainResult`. The steps, one module each:

1. split (:mod:`.split`, read by :mod:`.training_set`): training and held-out images, chosen on
   file names so that only the images used are read and featurised;
2. extract (here): optional backbone fine-tuning, photometric copies of the training images
   (:mod:`.augment`), features of every image, kept in memory for the run;
3. fit (:mod:`.fit`): the per-image RankNet ranker (always: it gives the per-image scores), the
   context-aware set ranker (``ranker`` = ``context`` or ``both``; the two are the same file,
   since the per-image ranker is always kept) and the absolute head; the weights are saved;
4. evaluate (:mod:`.evaluate`): held-out accuracy of the weights as stored;
5. codes (:mod:`.code_fit`): the equal-bytes codes of the feature (PCA-sign, ITQ, PQ at BRS's
   and RRS's sizes), fit without labels on the training images' features, stored with the weights;

and the card (:mod:`.card`) is built from the result and written beside the weights.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from relattr_viz.atomic import check_distinct, check_output_path
from relattr_viz.attributes.card import TrainResult, card_path, write_card
from relattr_viz.attributes.code_fit import code_fit_tensors, default_code_sizes, osr_code_fits
from relattr_viz.attributes.evaluate import best_ranker, evaluate_model
from relattr_viz.attributes.fit import finetune_backbone, fit_absolute, fit_context, fit_linear
from relattr_viz.attributes.model import load_model
from relattr_viz.attributes.model_file import save_model
from relattr_viz.attributes.osr import OSR_CATEGORIES, Orderings, OsrDataset, load_orderings_csv
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, LinearRanker
from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY, TrainSettings
from relattr_viz.attributes.split import check_orderable
from relattr_viz.attributes.training_set import (
    TrainingImages,
    image_features,
    read_training_images,
    split_summary,
    train_data,
)
from relattr_viz.codes import CodeFits
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.features import FeatureExtractor, get_extractor
from relattr_viz.features.efficientnet import EfficientNetLite0Extractor
from relattr_viz.progress import StageProgress

__all__ = ["RANKER_CHOICES", "train_attributes"]

RANKER_CHOICES = ("linear", "context", "both")


def _half(sd: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {prefix + k: v.detach().to(torch.float16) for k, v in sd.items()}


def _tensors(heads: _Heads, backbone: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The model file's tensors (see :mod:`relattr_viz.attributes.model_file`)."""
    tensors: dict[str, torch.Tensor] = {"norm.mean": heads.mean.float(), "norm.std": heads.std.float()}
    tensors.update(_half(heads.linear.state_dict(), "linear."))
    tensors.update(_half(heads.absolute.state_dict(), "absolute."))
    tensors.update({"backbone." + k: v for k, v in backbone.items()})
    if heads.context is not None:
        tensors.update(_half(heads.context.state_dict(), "context."))
    return tensors


def _extractor(extractor: FeatureExtractor | None, features: str, device: str | None) -> FeatureExtractor:
    """The caller's extractor (which must be ``features``), else a new one."""
    ext = extractor if extractor is not None else get_extractor(features, device=device)
    if ext.name != features:
        raise ConfigError(f"extractor {ext.name!r} does not match features={features!r}")
    return ext


def _metadata(
    ext: FeatureExtractor,
    orderings: Orderings,
    dataset: OsrDataset,
    rankers: list[str],
    s: TrainSettings,
    backbone: str,
    seed: int,
) -> dict[str, str]:
    return {
        "feature_name": ext.name,
        "feature_dim": str(ext.dim),
        "feature_fingerprint": ext.fingerprint,
        "attribute_names": json.dumps(list(orderings.attribute_names)),
        "scene_categories": json.dumps(list(dataset.categories)),
        "rankers": json.dumps(rankers),
        "linear_hidden": str(s.linear_hidden),
        "context_config": json.dumps(
            {
                "hidden": s.context_hidden,
                "layers": s.context_layers,
                "heads": s.context_heads,
                "base_hidden": s.linear_hidden,
            }
        ),
        "backbone": backbone,
        "orderings_source": orderings.source,
        "trained_on": str(dataset.root),
        "seed": str(seed),
    }


@dataclass(frozen=True)
class _Asked:
    """A training request, checked: the files it writes and the choices it made."""

    out: Path
    card: Path
    ranker: str
    seed: int
    train_per_category: int
    test_per_category: int | None
    settings: TrainSettings
    force: bool


def _check_request(
    osr_dir: Path, ranker: str, out: Path, per_cat: int, orderings_csv: Path | None, force: bool
) -> tuple[Path, Path]:
    """The ranker and split size in range, and outputs that may be written and are no input."""
    if ranker not in RANKER_CHOICES:
        raise ConfigError(f"ranker must be one of {list(RANKER_CHOICES)}, got {ranker!r}")
    if per_cat < 2:
        raise ConfigError(f"train_per_category must be at least 2, got {per_cat}")
    out = check_output_path(Path(out), force=force)
    card = check_output_path(card_path(out), force=force)
    inputs = [("OSR folder", Path(osr_dir))]
    if orderings_csv is not None:
        inputs.append(("orderings CSV", Path(orderings_csv)))
    check_distinct([("model file", out), ("model card", card)], inputs)
    return out, card


def _orderings(orderings_csv: Path | None) -> Orderings:
    orderings = load_orderings_csv(orderings_csv) if orderings_csv is not None else Orderings.default()
    if orderings.categories != OSR_CATEGORIES:
        raise DatasetError("the orderings CSV must cover all 8 OSR categories", orderings_csv)
    return orderings


def train_attributes(
    osr_dir: Path,
    features: str,
    ranker: str,
    out: Path,
    seed: int = 0,
    train_per_category: int = DEFAULT_TRAIN_PER_CATEGORY,
    test_per_category: int | None = None,
    orderings_csv: Path | None = None,
    settings: TrainSettings | None = None,
    device: str | None = None,
    extractor: FeatureExtractor | None = None,
    progress: StageProgress | None = None,
    force: bool = False,
) -> TrainResult:
    """Train on OSR, write ``out`` (safetensors) and ``<stem>.card.json``; returns what was done
    (the steps are the module doc's).

    ``extractor`` lets a caller pass an already-built extractor (its ``name`` must be ``features``).
    """
    t0 = time.time()
    s = settings or TrainSettings()
    out, card = _check_request(osr_dir, ranker, out, train_per_category, orderings_csv, force)
    asked = _Asked(out, card, ranker, seed, train_per_category, test_per_category, s, force)
    ext = _extractor(extractor, features, device)
    orderings = _orderings(orderings_csv)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    images = read_training_images(osr_dir, rng, train_per_category, test_per_category, progress)
    table = orderings.table
    check_orderable(images.cats[images.tr], images.cats[images.te], table, orderings, images.dataset)
    trained = _fit(ext, features, images, orderings, asked, rng, progress, device)
    sha = _save(trained, images, orderings, asked)
    names = orderings.attribute_names
    accuracy = evaluate_model(
        load_model(out, device="cpu"),
        trained.feats[images.te],
        images.cats[images.te],
        table,
        names,
        s,
        seed + 1,
    )
    result = _result(asked, trained, images, orderings, sha, accuracy, round(time.time() - t0, 1))
    write_card(result, force=force)
    return result


@dataclass(frozen=True)
class _Trained:
    """What a run fit, before it is saved: the extractor the heads were fit on and its fine-tuned
    backbone weights (none: pretrained), every image's features, the heads and the code fits."""

    ext: FeatureExtractor
    backbone: dict[str, torch.Tensor]
    feats: NDArray[np.float32]
    heads: _Heads
    fits: CodeFits

    @property
    def kind(self) -> str:
        """The model file's ``backbone``: ``fine-tuned`` or ``pretrained``."""
        return "fine-tuned" if self.backbone else "pretrained"

    @property
    def rankers(self) -> tuple[str, ...]:
        """The ranker kinds the file holds: ``linear``, and ``context`` where one was fit."""
        return ("linear",) + (("context",) if self.heads.context is not None else ())


def _fit(
    ext: FeatureExtractor,
    features: str,
    images: TrainingImages,
    orderings: Orderings,
    asked: _Asked,
    rng: np.random.Generator,
    progress: StageProgress | None,
    device: str | None,
) -> _Trained:
    """Fine-tune the backbone where asked, featurise every image and the photometric copies of
    the training images, then fit the heads and the codes (``images`` lets go of its pixels)."""
    s, table = asked.settings, orderings.table
    ext, backbone = _finetuned(ext, features, images, table, s, rng, progress, device)
    feats, feats_aug = image_features(ext, images, s, rng, progress)
    images.arrays = []
    heads = _fit_heads(feats, feats_aug, images, table, asked.ranker, s, rng, progress)
    seed = asked.seed
    source = f"{len(images.tr)} training images of {images.dataset.root.name} ({images.split}; seed {seed})"
    fits = osr_code_fits(feats[images.tr], default_code_sizes(len(orderings.attribute_names)), seed, source)
    return _Trained(ext, backbone, feats, heads, fits)


def _save(trained: _Trained, images: TrainingImages, orderings: Orderings, asked: _Asked) -> str:
    """Write the model file (heads, backbone, codes and metadata); returns its bytes' sha256."""
    rankers = list(trained.rankers)
    meta = _metadata(
        trained.ext, orderings, images.dataset, rankers, asked.settings, trained.kind, asked.seed
    )
    code_tensors, meta["codes"] = code_fit_tensors(trained.fits)
    tensors = {**_tensors(trained.heads, trained.backbone), **code_tensors}
    return save_model(asked.out, tensors, meta, force=asked.force)


def _result(
    asked: _Asked,
    trained: _Trained,
    images: TrainingImages,
    orderings: Orderings,
    sha: str,
    accuracy: dict[str, Any],
    seconds: float,
) -> TrainResult:
    """The run's account, from which the card is written."""
    return TrainResult(
        model=asked.out,
        card=asked.card,
        sha256=sha,
        feature_name=trained.ext.name,
        feature_fingerprint=trained.ext.fingerprint,
        rankers=trained.rankers,
        backbone=trained.kind,
        attribute_names=tuple(orderings.attribute_names),
        scene_categories=tuple(images.dataset.categories),
        orderings_source=orderings.source,
        data=train_data(images),
        split=split_summary(images),
        settings=asked.settings,
        ranker=asked.ranker,
        seed=asked.seed,
        train_per_category=asked.train_per_category,
        test_per_category=asked.test_per_category,
        accuracy=accuracy,
        best_ranker=best_ranker(accuracy),
        train_seconds=seconds,
        codes=trained.fits.describe(),
    )


def _finetuned(
    ext: FeatureExtractor,
    features: str,
    images: TrainingImages,
    table: NDArray[np.int64],
    s: TrainSettings,
    rng: np.random.Generator,
    progress: StageProgress | None,
    device: str | None,
) -> tuple[FeatureExtractor, dict[str, torch.Tensor]]:
    """The extractor to train the heads on, and the fine-tuned backbone's weights (none unless
    ``finetune_epochs`` asks for fine-tuning)."""
    if s.finetune_epochs <= 0:
        return ext, {}
    if features != "efficientnet-lite0":
        raise ConfigError(f"only efficientnet-lite0 can be fine-tuned, not {features!r}")
    arrays_tr = [images.arrays[i] for i in images.tr]
    backbone = finetune_backbone(arrays_tr, images.cats[images.tr], table, s, rng, progress)
    return EfficientNetLite0Extractor(device=device, state_dict=backbone), backbone


@dataclass(frozen=True)
class _Heads:
    """The trained heads and the feature statistics they normalise with."""

    mean: torch.Tensor
    std: torch.Tensor
    linear: LinearRanker
    absolute: AbsoluteHead
    context: ContextRanker | None


def _fit_heads(
    feats: NDArray[np.float32],
    feats_aug: NDArray[np.float32],
    images: TrainingImages,
    table: NDArray[np.int64],
    ranker: str,
    s: TrainSettings,
    rng: np.random.Generator,
    progress: StageProgress | None,
) -> _Heads:
    """Fit the linear ranker, the scene classifier and (unless ``ranker`` is linear) the context
    ranker on the normalised training features and their photometric copies."""
    x_orig = torch.from_numpy(feats[images.tr])
    mean = x_orig.mean(0)
    std = x_orig.std(0).clamp(min=1e-6 * float(x_orig.std()) + 1e-12)
    # the training pool: the originals, then each round of photometric copies (same categories)
    z_tr = (torch.cat([x_orig, torch.from_numpy(feats_aug)]) - mean) / std
    cats_tr = np.tile(images.cats[images.tr], 1 + s.augment_copies)
    linear = fit_linear(z_tr, cats_tr, table, s)
    if progress is not None:
        progress("train-linear", 1, 1)
    absolute = fit_absolute(z_tr, cats_tr, len(images.dataset.categories), s)
    context = fit_context(z_tr, cats_tr, table, linear, s, rng, progress) if ranker != "linear" else None
    return _Heads(mean, std, linear, absolute, context)
