"""Attribute-model test data: the OSR data set in ../shared, tiny training settings, small
images, and tiny model tensors with their file metadata."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from relattr_viz.attributes.osr import (
    ATTRIBUTE_NAMES,
    OSR_CATEGORIES,
)
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, LinearRanker
from relattr_viz.attributes.settings import TrainSettings
from tests.helpers.paths import SHARED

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


def need_osr() -> None:
    if not OSR_TEST.is_dir():
        pytest.skip(f"OSR data not found at {OSR_ROOT} (../shared is absent)")


def write_gray(path: Path, value: int = 128) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(value).integers(0, 256, (64, 64), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)


def tiny_tensors(d: int = 512, m: int = 6, k: int = 8, seed: int = 0) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    ctx = ContextRanker(d, m, hidden=32, layers=1, heads=2)
    for p in ctx.parameters():
        p.data.normal_(0, 0.2)
    t: dict[str, torch.Tensor] = {"norm.mean": torch.zeros(d), "norm.std": torch.ones(d)}
    t.update({"linear." + n: v for n, v in LinearRanker(d, m).state_dict().items()})
    t.update({"absolute." + n: v for n, v in AbsoluteHead(d, k).state_dict().items()})
    t.update({"context." + n: v for n, v in ctx.state_dict().items()})
    return t


def model_meta(**over: str) -> dict[str, str]:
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
