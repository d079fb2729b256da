"""Code fits in the model file: round trip, tamper detection, fit-codes keeps every other tensor,
the shipped default model holds them, a model without them gives a clear error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from relattr_viz.attributes import code_fit
from relattr_viz.attributes.code_fit import add_code_fits, code_fit_tensors, default_code_sizes, osr_code_fits
from relattr_viz.attributes.model import default_model_path, load_model
from relattr_viz.attributes.model_file import read_model_file, save_model
from relattr_viz.codes import Scheme
from relattr_viz.errors import ConfigError, ModelError
from tests.helpers.attributes import model_meta, tiny_tensors

D = 512  # the tiny model's (gist) feature dimension


def _train(n: int = 120, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, D)) * np.linspace(2, 0.1, D)).astype(np.float32)


def _model_with_codes(path: Path) -> tuple[Path, object]:
    fits = osr_code_fits(_train(), (3,), seed=0, source="synthetic")
    tensors, meta_codes = code_fit_tensors(fits)
    save_model(path, {**tiny_tensors(), **tensors}, model_meta(codes=meta_codes))
    return path, fits


def test_default_sizes_are_brs_and_rrs() -> None:
    assert default_code_sizes(6) == (3, 27)
    assert default_code_sizes(6, 10) == (3, 33)
    assert default_code_sizes(5) == (3, 23)


def test_code_fits_round_trip_through_the_model_file(tmp_path: Path) -> None:
    path, fits = _model_with_codes(tmp_path / "m.safetensors")
    model = load_model(path, device="cpu")
    assert model.code_fits is not None
    x = _train(30, 5)
    for key, code in fits.fits.items():  # type: ignore[attr-defined]
        np.testing.assert_array_equal(model.code_fits.get(*key).encode(x), code.encode(x))
    assert model.code_fits.describe()["fit"] == "OSR training images"
    assert model.code_fits.path == path


def test_edited_code_tensors_are_detected(tmp_path: Path) -> None:
    path, _ = _model_with_codes(tmp_path / "m.safetensors")
    data = bytearray(path.read_bytes())
    header_len = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + header_len])
    start, _end = header["codes.pca.mean"]["data_offsets"]
    data[8 + header_len + start] ^= 0xFF  # one byte of a code fit's tensor
    tampered = tmp_path / "t.safetensors"
    tampered.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="tampered or corrupt"):
        load_model(tampered, device="cpu")


def test_code_tensors_without_their_metadata_are_refused(tmp_path: Path) -> None:
    fits = osr_code_fits(_train(), (3,), seed=0, source="synthetic")
    tensors, _ = code_fit_tensors(fits)
    save_model(tmp_path / "m.safetensors", {**tiny_tensors(), **tensors}, model_meta())
    with pytest.raises(ModelError, match="no 'codes' metadata"):
        load_model(tmp_path / "m.safetensors", device="cpu")
    wrong = {**tensors, "codes.pq.3.centroids": torch.zeros(3, 300, 8)}
    save_model(tmp_path / "w.safetensors", {**tiny_tensors(), **wrong}, model_meta(codes=_meta_codes(fits)))
    with pytest.raises(ModelError, match="300 centroids"):
        load_model(tmp_path / "w.safetensors", device="cpu")


def _meta_codes(fits: object) -> str:
    return code_fit_tensors(fits)[1]  # type: ignore[arg-type]


def test_a_model_without_code_fits_names_its_file(tmp_path: Path) -> None:
    path = tmp_path / "bare.safetensors"
    save_model(path, tiny_tensors(), model_meta())
    model = load_model(path, device="cpu")
    assert model.code_fits is not None and not model.code_fits.fits
    with pytest.raises(ConfigError, match=r"bare\.safetensors: holds no code fits .*fit-codes"):
        model.code_fits.get(Scheme.PQ, 3)


def test_fit_codes_keeps_every_other_tensor_byte_identical(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = tmp_path / "src.safetensors"
    save_model(src, tiny_tensors(), model_meta(seed="4"))
    (tmp_path / "src.card.json").write_text(json.dumps({"model_file": "src.safetensors", "sha256": "x"}))
    seen: list[int] = []

    def fake_features(model_path: Path, osr_dir: Path, seed: int, per_cat: int, progress: object) -> object:
        seen.append(seed)
        return _train(150, seed), "synthetic features"

    monkeypatch.setattr(code_fit, "_training_features", fake_features)
    out = tmp_path / "out.safetensors"
    fits = add_code_fits(src, tmp_path, out, sizes=(3, 5))
    assert seen == [4]  # the model's training seed picks the split
    a, b = read_model_file(src), read_model_file(out)
    for name, t in a.tensors.items():
        assert b.tensors[name].dtype == t.dtype and torch.equal(b.tensors[name], t), name
    assert {k: v for k, v in b.metadata.items() if k not in ("codes", "tensors_sha256")} == {
        k: v for k, v in a.metadata.items() if k != "tensors_sha256"
    }
    assert set(fits.fits) == {(s, n) for s in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ) for n in (3, 5)}
    card = json.loads((tmp_path / "out.card.json").read_text())
    assert card["sha256"] == b.sha256 and card["model_file"] == "out.safetensors"
    assert card["codes"]["fit"] == "OSR training images" and card["codes"]["train_images"] == 150
    with pytest.raises(Exception, match="exists"):
        add_code_fits(src, tmp_path, out, sizes=(3,))


def test_the_shipped_default_model_holds_its_osr_code_fits() -> None:
    model = load_model(default_model_path(), device="cpu")
    assert model.code_fits is not None
    held = set(model.code_fits.fits)
    assert held == {(s, b) for s in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ) for b in (3, 27)}
    card = json.loads(default_model_path().with_name("efficientnet-lite0-bands.card.json").read_text())
    assert card["sha256"] == model.sha256
    assert card["codes"]["train_images"] == model.code_fits.train_images == 800
    pq = model.code_fits.get(Scheme.PQ, 27)
    assert pq.centroids_used == 256 and pq.encode(np.zeros((2, model.feature_dim))).shape == (2, 27)
