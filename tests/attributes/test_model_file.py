"""The model file format (relattr_viz/attributes/model_file.py): round trips, and wrong tensors,
metadata or bytes refused with ModelError."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from relattr_viz.attributes.model import (
    load_model,
)
from relattr_viz.attributes.model_file import save_model
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, LinearRanker
from relattr_viz.errors import ModelError
from tests.helpers.attributes import model_meta, tiny_tensors


def test_model_roundtrip_and_context_strengths(tmp_path: Path) -> None:
    path = tmp_path / "m.safetensors"
    sha = save_model(path, tiny_tensors(), model_meta())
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
    t = tiny_tensors()
    edit(t)  # type: ignore[operator]
    path = tmp_path / "bad.safetensors"
    save_model(path, t, model_meta())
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
    save_model(path, t, model_meta(linear_hidden="16", context_config=cfg))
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
    save_model(bad, t, model_meta(linear_hidden="8", context_config=cfg))
    with pytest.raises(ModelError, match="shape"):
        load_model(bad)
    save_model(bad, t, model_meta(linear_hidden="x", context_config=cfg), force=True)
    with pytest.raises(ModelError, match="linear_hidden"):
        load_model(bad)


def test_wrong_metadata_gives_model_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.safetensors"
    save_model(path, tiny_tensors(), model_meta(feature_dim="1280"))
    with pytest.raises(ModelError, match="feature_dim"):
        load_model(path)
    save_model(path, tiny_tensors(), model_meta(feature_name="vgg"), force=True)
    with pytest.raises(ModelError, match="unknown feature"):
        load_model(path)


def test_tampered_truncated_and_garbage_files(tmp_path: Path) -> None:
    good = tmp_path / "m.safetensors"
    save_model(good, tiny_tensors(), model_meta())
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
