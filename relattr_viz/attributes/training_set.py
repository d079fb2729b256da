"""The images of a training run: the OSR split, read and decoded, their features, and what the
card says of them.

Training (:mod:`.train`) and the code fits added later (:mod:`.code_fit`) read the same training
images: the split's random choice is the first draw of the run's generator, so a seed names the
split (:func:`training_images`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from relattr_viz.attributes.augment import augmented_copies
from relattr_viz.attributes.card import SplitSummary, TrainData
from relattr_viz.attributes.osr import OsrDataset, load_images, read_osr
from relattr_viz.attributes.settings import DEFAULT_TRAIN_PER_CATEGORY, TrainSettings
from relattr_viz.attributes.split import split_images
from relattr_viz.errors import DatasetError
from relattr_viz.features import FeatureExtractor, extract_batches
from relattr_viz.progress import StageProgress, for_stage

__all__ = [
    "TrainingImages",
    "image_features",
    "read_training_images",
    "split_summary",
    "train_data",
    "training_images",
]


@dataclass
class TrainingImages:
    """The images of a run: pixel arrays, categories, and which rows train or are held out."""

    dataset: OsrDataset
    arrays: list[NDArray[np.uint8]]
    cats: NDArray[np.int64]
    tr: NDArray[np.int64]
    te: NDArray[np.int64]
    used: int
    skipped: list[Path]
    split: str


def read_training_images(
    osr_dir: Path,
    rng: np.random.Generator,
    per_cat: int,
    test_per_cat: int | None,
    progress: StageProgress | None,
) -> TrainingImages:
    """Split the OSR folder (``rng``'s first draws) and read only the images the split uses;
    unreadable ones are skipped and counted. DatasetError when too few are left to train and test."""
    dataset = read_osr(Path(osr_dir))
    all_idx = list(range(len(dataset.images)))
    tr_all, te_all, split_desc = split_images(dataset, all_idx, rng, per_cat, test_per_cat)
    use = np.concatenate([tr_all, te_all])
    arrays, kept_local, skipped = load_images([dataset.images[i] for i in use], progress)
    kept = use[np.array(kept_local, dtype=np.int64)] if kept_local else np.zeros(0, dtype=np.int64)
    is_train = np.isin(kept, tr_all)
    tr, te = np.nonzero(is_train)[0], np.nonzero(~is_train)[0]
    if len(tr) < 2 or len(te) < 2:
        raise DatasetError("too few readable images for a training and a held-out set", dataset.root)
    cats = dataset.category_index()[kept]
    return TrainingImages(dataset, arrays, cats, tr, te, len(kept), list(skipped), split_desc)


def training_images(
    osr_dir: Path,
    seed: int,
    per_cat: int = DEFAULT_TRAIN_PER_CATEGORY,
    progress: StageProgress | None = None,
) -> tuple[list[NDArray[np.uint8]], str]:
    """The training images of the split that :func:`~relattr_viz.attributes.train.train_attributes`
    with ``seed`` uses, and the split's description (its first random choice is the split, as in
    training)."""
    images = read_training_images(Path(osr_dir), np.random.default_rng(seed), per_cat, None, progress)
    return [images.arrays[i] for i in images.tr], images.split


def image_features(
    ext: FeatureExtractor,
    images: TrainingImages,
    s: TrainSettings,
    rng: np.random.Generator,
    progress: StageProgress | None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Features of every image, and of the photometric copies of the training images (``rng``
    draws the copies; progress stages ``features`` and ``features-augmented``)."""
    copies: list[NDArray[np.uint8]] = []
    for round_ in augmented_copies([images.arrays[i] for i in images.tr], s.augment_copies, rng):
        copies.extend(round_)

    feats = extract_batches(ext, images.arrays, 64, for_stage(progress, "features"))
    feats_aug = extract_batches(ext, copies, 64, for_stage(progress, "features-augmented"))
    return feats, feats_aug


def train_data(images: TrainingImages) -> TrainData:
    """The card's account of what was read: the folder, its layout, images found, used, skipped."""
    d = images.dataset
    return TrainData(d.root, d.layout, len(d.images), images.used, tuple(images.skipped))


def split_summary(images: TrainingImages) -> SplitSummary:
    """The card's account of the split: its description and per-category image counts."""
    cats_tr, cats_te = images.cats[images.tr], images.cats[images.te]
    per_category = {
        c: {"train": int((cats_tr == k).sum()), "test": int((cats_te == k).sum())}
        for k, c in enumerate(images.dataset.categories)
    }
    return SplitSummary(images.split, len(images.tr), len(images.te), per_category)
