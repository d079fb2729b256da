"""The train stage through the library: a request with the flags' field names trains and writes
the model and its card; a setting out of range is refused before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from relattr_viz.attributes.card import card_path
from relattr_viz.attributes.model import load_model
from relattr_viz.attributes.osr import OSR_CATEGORIES
from relattr_viz.errors import ConfigError
from relattr_viz.stages.train import TrainRequest, run_train


def test_run_train_writes_the_model_and_its_card(tmp_path: Path, osr_dir: Path) -> None:
    request = TrainRequest(
        osr=osr_dir,
        out=tmp_path / "m.safetensors",
        features="gist",
        augment_copies=0,
        train_per_category=2,
        seed=3,
    )
    stages: set[str] = set()
    result = run_train(request, progress=lambda stage, _done, _total: stages.add(stage))
    assert result.model == request.out and result.card == card_path(request.out)
    card = json.loads(result.card.read_text())
    assert card["sha256"] == load_model(request.out).sha256 == result.sha256
    assert card["settings"]["seed"] == 3 and card["settings"]["augment_copies"] == 0
    assert card["split"]["train_images"] == 2 * len(OSR_CATEGORIES)
    assert result.rankers == ("linear",) and "linear" in result.mean_accuracies()
    assert "features" in stages  # the training stages report progress by name
    with pytest.raises(Exception, match="exists"):
        run_train(request)


def test_a_setting_out_of_range_is_refused_before_training(tmp_path: Path) -> None:
    out = tmp_path / "m.safetensors"
    request = TrainRequest(osr=tmp_path / "absent", out=out, augment_copies=99)
    with pytest.raises(ConfigError, match=r"augment_copies must be in 0\.\.16, got 99"):
        run_train(request)
    assert not out.exists()
