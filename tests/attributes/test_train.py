"""Training (relattr_viz/attributes/train.py): a synthetic flat folder with skipped images, and an
OSR subset that beats chance."""

from __future__ import annotations

import json
from pathlib import Path

from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.model import (
    load_model,
)
from relattr_viz.attributes.osr import (
    OSR_CATEGORIES,
)
from relattr_viz.attributes.train import train_attributes
from tests.helpers.attributes import OSR_ROOT, TINY, need_osr, write_gray


def test_training_on_synthetic_flat_folder_counts_skipped(tmp_path: Path) -> None:
    data = tmp_path / "osr"
    for k, cat in enumerate(OSR_CATEGORIES):
        for i in range(3):
            write_gray(data / f"{cat}_{i}.jpg", value=10 * k + i)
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


def test_training_on_osr_subset_beats_chance(tmp_path: Path) -> None:
    need_osr()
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
