"""OSR reader, rankers, the model file format, training, and the shipped models."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.evaluate import pairwise_accuracy
from relattr_viz.attributes.model import (
    DEFAULT_MODEL,
    AttributeModel,
    default_model_path,
    load_model,
    shipped_models,
)
from relattr_viz.attributes.model_file import save_model
from relattr_viz.attributes.osr import (
    ATTRIBUTE_NAMES,
    OSR_CATEGORIES,
    attribute_pairs,
    load_images,
    load_orderings_csv,
    read_osr,
    strength_table,
)
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, LinearRanker
from relattr_viz.attributes.settings import TrainSettings
from relattr_viz.attributes.train import train_attributes
from relattr_viz.errors import DatasetError, ModelError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
OSR_ROOT = SHARED / "data" / "osr"
OSR_TEST = OSR_ROOT / "gray_15scene" / "test"
TINY = TrainSettings(
    linear_steps=80,
    absolute_steps=80,
    context_steps=60,
    context_batch=16,
    context_hidden=32,
    context_layers=1,
    context_heads=2,
    eval_sets=200,
)


def _need_osr() -> None:
    if not OSR_TEST.is_dir():
        pytest.skip(f"OSR data not found at {OSR_ROOT} (../shared is absent)")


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
# OSR reader


def _write(path: Path, value: int = 128) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(value).integers(0, 256, (64, 64), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)


def test_orderings_match_shipped_csv() -> None:
    csv_path = OSR_ROOT / "relative_attributes" / "osr_category_orderings.csv"
    if not csv_path.is_file():
        pytest.skip(f"{csv_path} not found (../shared is absent)")
    o = load_orderings_csv(csv_path)
    assert o.attribute_names == ATTRIBUTE_NAMES
    assert o.categories == OSR_CATEGORIES
    np.testing.assert_array_equal(o.table, strength_table())


def test_read_category_folders_case_insensitive(tmp_path: Path) -> None:
    _write(tmp_path / "Coast" / "a.jpg")
    _write(tmp_path / "InsideCity" / "b.jpg")
    _write(tmp_path / "TALLBUILDING" / "c.png")
    ds = read_osr(tmp_path)
    assert ds.layout == "category-folders"
    assert sorted(im.category for im in ds.images) == ["coast", "insidecity", "tallbuilding"]


def test_read_flat_prefixes(tmp_path: Path) -> None:
    _write(tmp_path / "coast_arnat59.jpg")
    _write(tmp_path / "opencountry_x1.jpg")
    ds = read_osr(tmp_path)
    assert ds.layout == "flat"
    assert [im.category for im in ds.images] == ["coast", "opencountry"]


def test_unknown_category_folder(tmp_path: Path) -> None:
    _write(tmp_path / "Coast" / "a.jpg")
    _write(tmp_path / "Beach" / "b.jpg")
    with pytest.raises(DatasetError, match="Beach") as info:
        read_osr(tmp_path)
    assert "tallbuilding" in str(info.value) and "Beach" in str(info.value.path)


def test_unknown_flat_prefix(tmp_path: Path) -> None:
    _write(tmp_path / "beach_1.jpg")
    with pytest.raises(DatasetError, match=r"beach_1\.jpg"):
        read_osr(tmp_path)


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not found"):
        read_osr(tmp_path / "nope")


def test_unreadable_images_are_skipped_and_counted(tmp_path: Path) -> None:
    _write(tmp_path / "coast" / "ok.jpg")
    (tmp_path / "coast" / "bad.jpg").write_bytes(b"not a jpeg")
    ds = read_osr(tmp_path)
    arrays, kept, skipped = load_images(ds.images)
    assert len(arrays) == 1 and len(skipped) == 1 and skipped[0].name == "bad.jpg"
    assert kept == [i for i, im in enumerate(ds.images) if im.path.name == "ok.jpg"]


def test_pairs_exclude_ties() -> None:
    cats = np.array([0, 1, 7, 7])  # coast, forest, tallbuilding x2
    hi, lo = attribute_pairs(cats, strength_table()[0])  # natural: coast = forest > tallbuilding
    assert sorted(zip(hi.tolist(), lo.tolist(), strict=True)) == [(0, 2), (0, 3), (1, 2), (1, 3)]


# ----------------------------------------------------------------------------------------------
# Model file format


def _tiny_tensors(d: int = 512, m: int = 6, k: int = 8, seed: int = 0) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    ctx = ContextRanker(d, m, hidden=32, layers=1, heads=2)
    for p in ctx.parameters():
        p.data.normal_(0, 0.2)
    t: dict[str, torch.Tensor] = {"norm.mean": torch.zeros(d), "norm.std": torch.ones(d)}
    t.update({"linear." + n: v for n, v in LinearRanker(d, m).state_dict().items()})
    t.update({"absolute." + n: v for n, v in AbsoluteHead(d, k).state_dict().items()})
    t.update({"context." + n: v for n, v in ctx.state_dict().items()})
    return t


def _meta(**over: str) -> dict[str, str]:
    meta = {
        "feature_name": "gist",
        "feature_dim": "512",
        "feature_fingerprint": "test",
        "attribute_names": json.dumps(list(ATTRIBUTE_NAMES)),
        "scene_categories": json.dumps(list(OSR_CATEGORIES)),
        "rankers": json.dumps(["linear", "context"]),
        "context_config": json.dumps({"hidden": 32, "layers": 1, "heads": 2}),
        "backbone": "pretrained",
    }
    meta.update(over)
    return meta


def test_model_roundtrip_and_context_strengths(tmp_path: Path) -> None:
    path = tmp_path / "m.safetensors"
    sha = save_model(path, _tiny_tensors(), _meta())
    model = load_model(path, device="cpu")
    assert model.sha256 == sha and model.has_context and model.feature_dim == 512
    rng = np.random.default_rng(0)
    q, p = rng.normal(size=(5, 512)), rng.normal(size=(8, 512))
    s = model.context_strengths(q, p)
    assert s.shape == (5, 6, 9) and s.dtype == np.float32
    assert np.all(s[:, :, 0] == 0)
    with pytest.raises(ModelError, match="shape"):
        model.context_strengths(q[:, :10], p)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.update({"linear.fc.weight": torch.zeros(6, 100)}), "shape"),
        (lambda t: t.pop("absolute.fc.bias"), "missing tensor"),
        (lambda t: t.update({"context.readout.weight": torch.zeros(6, 7)}), "context ranker"),
        (lambda t: t.update({"norm.std": torch.zeros(512)}), "positive"),
    ],
)
def test_wrong_tensors_give_model_error(tmp_path: Path, edit: object, message: str) -> None:
    t = _tiny_tensors()
    edit(t)  # type: ignore[operator]
    path = tmp_path / "bad.safetensors"
    save_model(path, t, _meta())
    with pytest.raises(ModelError, match=message) as info:
        load_model(path)
    assert info.value.path == path


def _hidden_tensors(d: int = 512, m: int = 6, k: int = 8, hidden: int = 16) -> dict[str, torch.Tensor]:
    torch.manual_seed(1)
    lin = LinearRanker(d, m, hidden)
    ctx = ContextRanker(d, m, hidden=32, layers=1, heads=2, base_hidden=hidden)
    ctx.base.load_state_dict(lin.state_dict())
    t: dict[str, torch.Tensor] = {"norm.mean": torch.zeros(d), "norm.std": torch.ones(d)}
    t.update({"linear." + n: v for n, v in lin.state_dict().items()})
    t.update({"absolute." + n: v for n, v in AbsoluteHead(d, k).state_dict().items()})
    t.update({"context." + n: v for n, v in ctx.state_dict().items()})
    return t


def test_hidden_layer_ranker_round_trip_and_shape_checks(tmp_path: Path) -> None:
    cfg = json.dumps({"hidden": 32, "layers": 1, "heads": 2, "base_hidden": 16})
    path = tmp_path / "h.safetensors"
    t = _hidden_tensors()
    save_model(path, t, _meta(linear_hidden="16", context_config=cfg))
    model = load_model(path, device="cpu")
    x = np.random.default_rng(2).normal(size=(4, 512)).astype(np.float32)
    scores, _ = model.heads_from_features(x)
    w1, b1 = t["linear.hidden_fc.weight"].numpy(), t["linear.hidden_fc.bias"].numpy()
    w2, b2 = t["linear.fc.weight"].numpy(), t["linear.fc.bias"].numpy()
    h = x @ w1.T + b1
    want = (0.5 * h * (1 + np.vectorize(math.erf)(h / math.sqrt(2)))) @ w2.T + b2  # exact GELU
    np.testing.assert_allclose(scores, want, rtol=1e-4, atol=1e-4)
    # the per-image part of the context ranker has the same hidden layer
    assert model.context_strengths(x[:2], x[2:]).shape == (2, 6, 3)
    bad = tmp_path / "bad.safetensors"
    save_model(bad, t, _meta(linear_hidden="8", context_config=cfg))
    with pytest.raises(ModelError, match="shape"):
        load_model(bad)
    save_model(bad, t, _meta(linear_hidden="x", context_config=cfg), force=True)
    with pytest.raises(ModelError, match="linear_hidden"):
        load_model(bad)


def test_wrong_metadata_gives_model_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.safetensors"
    save_model(path, _tiny_tensors(), _meta(feature_dim="1280"))
    with pytest.raises(ModelError, match="feature_dim"):
        load_model(path)
    save_model(path, _tiny_tensors(), _meta(feature_name="vgg"), force=True)
    with pytest.raises(ModelError, match="unknown feature"):
        load_model(path)


def test_tampered_truncated_and_garbage_files(tmp_path: Path) -> None:
    good = tmp_path / "m.safetensors"
    save_model(good, _tiny_tensors(), _meta())
    data = bytearray(good.read_bytes())
    tampered = tmp_path / "tampered.safetensors"
    data[-10] ^= 0xFF  # a byte of tensor data
    tampered.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="tampered"):
        load_model(tampered)
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(good.read_bytes()[: len(data) - 100])
    with pytest.raises(ModelError, match=r"truncated|corrupt"):
        load_model(truncated)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x05\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(ModelError):
        load_model(garbage)
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "absent.safetensors")


# ----------------------------------------------------------------------------------------------
# Training


def test_training_on_synthetic_flat_folder_counts_skipped(tmp_path: Path) -> None:
    data = tmp_path / "osr"
    for k, cat in enumerate(OSR_CATEGORIES):
        for i in range(3):
            _write(data / f"{cat}_{i}.jpg", value=10 * k + i)
    (data / "coast_broken.jpg").write_bytes(b"\xff\xd8 broken")
    out = train_attributes(
        data, "gist", "linear", tmp_path / "m.safetensors", train_per_category=2, settings=TINY
    ).model
    card = json.loads(card_path(out).read_text())
    assert card["data"]["skipped_unreadable"] == 1
    # the card names its folder and files, not where they lay on the training machine
    assert card["data"]["folder"] == "osr" and card["data"]["skipped_files"] == ["coast_broken.jpg"]
    assert str(tmp_path) not in card_path(out).read_text()
    assert card["split"]["train_images"] == 16
    assert card["rankers"] == ["linear"]
    assert not load_model(out).has_context


def test_shipped_cards_record_no_absolute_path() -> None:
    models = Path(__file__).resolve().parents[1] / "relattr_viz" / "models"
    cards = sorted(models.glob("*.card.json"))
    assert cards
    for c in cards:
        folder = json.loads(c.read_text())["data"]["folder"]
        assert not Path(folder).is_absolute() and "/" not in folder, (c.name, folder)


def test_training_on_osr_subset_beats_chance(tmp_path: Path) -> None:
    _need_osr()
    out = tmp_path / "small.safetensors"
    train_attributes(
        OSR_ROOT,
        "gist",
        "both",
        out,
        seed=0,
        train_per_category=8,
        test_per_category=5,
        settings=TINY,
    )
    card = json.loads(card_path(out).read_text())
    assert card["split"]["train_images"] == 64 and card["split"]["test_images"] == 40
    assert card["accuracy"]["linear"]["mean_accuracy"] > 0.75  # chance is 0.5
    assert card["accuracy"]["context"]["mean_accuracy"] > 0.75
    model = load_model(out)
    assert model.has_context and model.sha256 == card["sha256"]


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
    _need_osr()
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
