"""The shipped models (relattr_viz/attributes/model.py): present, reproduce their cards, and order
the held-out OSR images as BRS/RRS expect, checked against a local reference of rank matrices."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.evaluate import pairwise_accuracy
from relattr_viz.attributes.model import (
    DEFAULT_MODEL,
    AttributeModel,
    default_model_path,
    load_model,
    shipped_models,
)
from relattr_viz.attributes.osr import (
    ATTRIBUTE_NAMES,
    OSR_CATEGORIES,
    attribute_pairs,
    load_images,
    read_osr,
    strength_table,
)
from tests.helpers.attributes import OSR_ROOT, need_osr

# ----------------------------------------------------------------------------------------------
# Local reference for rank matrices, BRS and RRS (docs/method.md), independent of the package.


def ranks(strengths: np.ndarray) -> np.ndarray:
    """(M, N+1) strengths -> ranks: 1 + number of entries strictly greater in the row."""
    return 1 + (strengths[:, None, :] > strengths[:, :, None]).sum(axis=2)


def brs(r1: np.ndarray, r2: np.ndarray) -> int:
    return int(np.abs(r1[:, 0] - r2[:, 0]).sum())


def rrs(r1: np.ndarray, r2: np.ndarray) -> int:
    return int(np.abs(r1 - r2).sum())


def test_rank_reference() -> None:
    r = ranks(np.array([[0.0, 2.0, -1.0, 0.5]]))
    assert r.tolist() == [[3, 1, 4, 2]]


# ----------------------------------------------------------------------------------------------
# Shipped models


def _held_out_subset(per_category: int, seed: int = 123) -> tuple[list[np.ndarray], np.ndarray]:
    ds = read_osr(OSR_ROOT)
    rng = np.random.default_rng(seed)
    chosen = []
    for c in OSR_CATEGORIES:
        idx = [i for i, im in enumerate(ds.images) if im.category == c and im.split == "test"]
        chosen.extend(sorted(rng.choice(idx, per_category, replace=False).tolist()))
    arrays, _kept, skipped = load_images([ds.images[i] for i in chosen])
    assert not skipped
    cats = ds.category_index()[np.array(chosen)]
    return arrays, cats


@pytest.fixture(scope="module")
def held_out() -> tuple[list[np.ndarray], np.ndarray]:
    need_osr()
    return _held_out_subset(per_category=10)


def test_shipped_models_present() -> None:
    models = shipped_models()
    assert {"efficientnet-lite0-layout", "efficientnet-lite0", "gist"} <= set(models)
    assert default_model_path() == models[Path(DEFAULT_MODEL).stem]
    for path in models.values():
        assert card_path(path).is_file()


@pytest.fixture(scope="module")
def shipped_descriptors(
    held_out: tuple[list[np.ndarray], np.ndarray],
) -> dict[str, tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray]]:
    """Every shipped model's descriptors of the held-out subset (computed once per module)."""
    out = {}
    for name, path in shipped_models().items():
        model = load_model(path, device="cpu")
        d = model.describe(held_out[0])
        out[name] = (model, d.scores, d.features, held_out[1])
    return out


@pytest.fixture(scope="module")
def default_descriptors(
    shipped_descriptors: dict[str, tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray]:
    return shipped_descriptors[Path(DEFAULT_MODEL).stem]


@pytest.mark.parametrize("name", sorted(shipped_models()))
def test_shipped_model_reproduces_card(
    name: str,
    shipped_descriptors: dict[str, tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray]],
) -> None:
    """Per-image ranker accuracy on 80 held-out images (10 per category) matches the card.

    Tolerance: over 200 random 10-per-category subsets of the held-out set, the subset estimate of
    the mean pairwise accuracy had a standard deviation of 0.008 for the EfficientNet model (worst
    of 200: 0.026 off) and 0.014 for GIST (worst: 0.043 off); the tolerances (0.04, 0.07) are 5
    standard deviations. The subset is fixed (seed 123), so the test is deterministic. A wrong
    preprocessing, wrong weights or a shuffled head is off by far more (0.5 is chance).
    """
    path = shipped_models()[name]
    card = json.loads(card_path(path).read_text())
    model, scores, _, cats = shipped_descriptors[name]
    assert model.sha256 == card["sha256"]
    assert model.feature_name == card["feature_name"]
    accs, _ = pairwise_accuracy(scores, cats, strength_table())
    tolerance = 0.07 if model.feature_name == "gist" else 0.04
    assert abs(float(np.mean(accs)) - card["accuracy"]["linear"]["mean_accuracy"]) < tolerance


def test_pointwise_strengths_give_rrs_twice_brs_and_context_does_not(
    shipped_descriptors: dict[str, tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray]],
) -> None:
    """Prototypes: 8 held-out images of one category (close in score, as the frames of one campus
    are), queries: 40 other held-out images. With well-separated prototypes the context ranker's
    small set-dependent term rarely reorders them, so RRS = 2 x BRS can hold there too; with close
    prototypes it reorders them for many queries. (The shipped model with a context ranker.)"""
    model, scores, feats, cats = shipped_descriptors["efficientnet-lite0-layout"]
    assert model.has_context
    protos = np.nonzero(cats == OSR_CATEGORIES.index("coast"))[0][:8]
    queries = np.setdiff1d(np.arange(len(scores)), protos)[:40]
    # per-image ranker: strength of p_i w.r.t. q = s(p_i) - s(q); column 0 is q itself (0)
    point = np.concatenate(
        [
            np.zeros((len(queries), 6, 1)),
            (scores[protos][None] - scores[queries][:, None]).transpose(0, 2, 1),
        ],
        axis=2,
    )
    r_point = [ranks(s) for s in point]
    ctx = model.context_strengths(feats[queries], feats[protos])
    assert ctx.shape == (len(queries), 6, 9) and np.all(ctx[:, :, 0] == 0)
    r_ctx = [ranks(s) for s in ctx]
    n_pairs = n_equal = 0
    for a in range(len(queries)):
        for b in range(a + 1, len(queries)):
            assert rrs(r_point[a], r_point[b]) == 2 * brs(r_point[a], r_point[b])
            n_pairs += 1
            n_equal += rrs(r_ctx[a], r_ctx[b]) == 2 * brs(r_ctx[a], r_ctx[b])
    # the context ranker's strengths depend on q beyond a shift: the collapse breaks for many pairs
    assert n_equal < 0.9 * n_pairs


def test_fast_path_keeps_the_attribute_ranks(
    held_out: tuple[list[np.ndarray], np.ndarray],
    default_descriptors: tuple[AttributeModel, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """The default describer's fast path (folded batch norms, channels-last) orders the held-out
    pairs as the plain fp32 network does: the same order on >= 99.5 % of the pairs of different
    strength, per attribute (issue 11's bar for a faster path)."""
    model, fast_scores, _, cats = default_descriptors
    ext = model.extractor
    assert getattr(ext, "fast_path", False), "the default describer is expected to run the fast path"
    plain = type(ext)(device="cpu")
    plain.fast_path = False  # type: ignore[attr-defined]
    plain_scores, _ = model.heads_from_features(plain.extract(held_out[0]))
    table = strength_table()
    for j in range(table.shape[0]):
        hi, lo = attribute_pairs(cats, table[j])
        same = np.sign(fast_scores[hi, j] - fast_scores[lo, j]) == np.sign(
            plain_scores[hi, j] - plain_scores[lo, j]
        )
        assert same.mean() >= 0.995, (ATTRIBUTE_NAMES[j], float(same.mean()))
