"""Step 4 of training: held-out accuracy of the stored weights (float16 heads, as a user loads them).

- per-image ranker: every held-out pair of images of different category-level strength (ties
  excluded), per attribute; a pair counts as correct when the stronger image scores higher
  (equal scores count 1/2);
- context ranker: ``eval_sets`` random held-out sets of ``set_size`` images (seeded); every ordered
  pair in a set of different strength is counted, scored with the set-conditioned scores. The
  per-image ranker is reported on the same sets too (``linear_on_sets``), for a like-for-like
  comparison;
- absolute head: top-1 scene-category accuracy.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from relattr_viz.attributes.fit import sample_sets
from relattr_viz.attributes.model import AttributeModel
from relattr_viz.attributes.osr import attribute_pairs
from relattr_viz.attributes.settings import TrainSettings

__all__ = ["accuracy_entry", "context_pair_accuracy", "evaluate_model", "pairwise_accuracy"]


def pairwise_accuracy(
    scores: NDArray[np.floating[Any]], category_idx: NDArray[np.int64], table: NDArray[np.int64]
) -> tuple[list[float], list[int]]:
    """Per-attribute accuracy over all pairs of different strength; returns (accuracies, pair counts)."""
    accs: list[float] = []
    counts: list[int] = []
    for j in range(table.shape[0]):
        hi, lo = attribute_pairs(category_idx, table[j])
        d = scores[hi, j] - scores[lo, j]
        accs.append(float(((d > 0).sum() + 0.5 * (d == 0).sum()) / max(1, len(d))))
        counts.append(len(d))
    return accs, counts


def context_pair_accuracy(
    set_scores: NDArray[np.floating[Any]], set_categories: NDArray[np.int64], table: NDArray[np.int64]
) -> tuple[list[float], list[int]]:
    """Accuracy over ordered pairs within sets: ``(S, L, M)`` scores, ``(S, L)`` category indices."""
    accs: list[float] = []
    counts: list[int] = []
    for j in range(table.shape[0]):
        t = table[j][set_categories]  # (S, L)
        mask = t[:, :, None] > t[:, None, :]
        d = set_scores[:, :, None, j] - set_scores[:, None, :, j]
        n = int(mask.sum())
        good = float((d[mask] > 0).sum() + 0.5 * (d[mask] == 0).sum())
        accs.append(good / max(1, n))
        counts.append(n)
    return accs, counts


def accuracy_entry(
    names: tuple[str, ...], accs: list[float], counts: list[int], protocol: str
) -> dict[str, Any]:
    return {
        "protocol": protocol,
        "per_attribute": {n: round(a, 5) for n, a in zip(names, accs, strict=True)},
        "pairs": {n: c for n, c in zip(names, counts, strict=True)},
        "mean_accuracy": round(float(np.mean(accs)), 5),
    }


def evaluate_model(
    model: AttributeModel,
    feats_te: NDArray[np.float32],
    cats_te: NDArray[np.int64],
    table: NDArray[np.int64],
    names: tuple[str, ...],
    s: TrainSettings,
    seed: int,
) -> dict[str, Any]:
    """The card's ``accuracy``: each ranker kind's held-out figures and the scene head's top-1."""
    scores_te, probs_te = model.heads_from_features(feats_te)
    accuracy: dict[str, Any] = {}
    accs, counts = pairwise_accuracy(scores_te, cats_te, table)
    accuracy["linear"] = accuracy_entry(names, accs, counts, "all held-out pairs")
    sets = sample_sets(np.random.default_rng(seed), len(cats_te), s.eval_sets, s.set_size)
    set_cats = cats_te[sets]
    on_sets = f"{s.eval_sets} held-out sets of {s.set_size}"
    accs_l, counts_l = context_pair_accuracy(scores_te[sets], set_cats, table)
    accuracy["linear_on_sets"] = accuracy_entry(names, accs_l, counts_l, on_sets)
    if model.has_context:
        accs_c, counts_c = context_pair_accuracy(model.context_scores(feats_te[sets]), set_cats, table)
        accuracy["context"] = accuracy_entry(names, accs_c, counts_c, on_sets)
    accuracy["absolute_top1"] = float((probs_te.argmax(1) == cats_te).mean())
    return accuracy


def best_ranker(accuracy: dict[str, Any]) -> str:
    """The ranker kind with the higher held-out mean accuracy (context on a tie)."""
    context = accuracy.get("context")
    if context is not None and context["mean_accuracy"] >= accuracy["linear"]["mean_accuracy"]:
        return "context"
    return "linear"
