"""Step 1 of training: which OSR images train and which are held out, and whether they can teach.

Split: when the folder has ``train/`` and ``test/`` (the 15-Scene copy) the course split is used:
``train/`` (100 images per category) for training, ``test/`` (the other 1,888) held out. Otherwise
a seeded random split per category: ``train_per_category`` images for training, the rest held out.
``train_per_category`` / ``test_per_category`` also cap the course split (seeded subsample; used by
the tests).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from relattr_viz.attributes.osr import Orderings, OsrDataset, attribute_pairs
from relattr_viz.errors import DatasetError

__all__ = ["check_orderable", "split_images"]


def split_images(
    dataset: OsrDataset,
    kept: list[int],
    rng: np.random.Generator,
    train_per_category: int,
    test_per_category: int | None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], str]:
    """Indices (into ``kept``) of training and held-out images, and a description of the split."""
    cats = dataset.category_index()[kept]
    splits = np.array([dataset.images[i].split for i in kept])
    course = bool(np.isin(splits, ["train", "test"]).all())
    train: list[int] = []
    test: list[int] = []
    for c in range(len(dataset.categories)):
        idx = np.nonzero(cats == c)[0]
        if course:
            tr = idx[splits[idx] == "train"]
            te = idx[splits[idx] == "test"]
            if len(tr) > train_per_category:
                tr = np.sort(rng.choice(tr, train_per_category, replace=False))
        else:
            perm = rng.permutation(idx)
            tr, te = np.sort(perm[:train_per_category]), np.sort(perm[train_per_category:])
        if test_per_category is not None and len(te) > test_per_category:
            te = np.sort(rng.choice(te, test_per_category, replace=False))
        train.extend(tr.tolist())
        test.extend(te.tolist())
    if course:
        desc = (
            "course split of the 15-Scene copy: train/ for training (at most "
            f"{train_per_category} per category), test/ held out"
        )
    else:
        desc = f"seeded random split per category: {train_per_category} for training, the rest held out"
    if test_per_category is not None:
        desc += f"; held-out capped at {test_per_category} per category (seeded)"
    return np.array(train, dtype=np.int64), np.array(test, dtype=np.int64), desc


def check_orderable(
    cats_tr: NDArray[np.int64],
    cats_te: NDArray[np.int64],
    table: NDArray[np.int64],
    orderings: Orderings,
    dataset: OsrDataset,
) -> None:
    """Refuse data on which no attribute can be learned or measured (e.g. one category only).

    A pair teaches (or tests) an attribute only when its two images' categories differ in
    strength; with none, training would write a model that orders nothing, with accuracy 0.
    """
    for what, cats in (("training", cats_tr), ("held-out", cats_te)):
        if not any(len(attribute_pairs(cats, row)[0]) for row in table):
            present = sorted({dataset.categories[c] for c in np.unique(cats).tolist()})
            raise DatasetError(
                f"the {what} images come from {len(present)} OSR categor"
                f"{'y' if len(present) == 1 else 'ies'} ({', '.join(present)}), which no attribute "
                f"of {', '.join(orderings.attribute_names)} tells apart: nothing can be ordered; "
                "relative attributes need images of categories of different strength",
                dataset.root,
            )
