"""The fit-codes stage through the library: the byte counts are read and checked as the flag
gives them, and a request adds the codes to a copy of a trained model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from relattr_viz.attributes.model_file import read_model_file
from relattr_viz.codes import Scheme
from relattr_viz.errors import ConfigError
from relattr_viz.stages.fit_codes import FitCodesRequest, code_sizes, run_fit_codes
from relattr_viz.stages.train import TrainRequest, run_train


def test_code_sizes_reads_comma_separated_byte_counts() -> None:
    assert code_sizes(None) == ()
    assert code_sizes("3, 27") == (3, 27)
    with pytest.raises(ConfigError, match=r"^bytes item 'x' is not a number in ASCII digits; give comma-sep"):
        code_sizes("3,x")
    with pytest.raises(ConfigError, match=r"^bytes item '65' is outside 1\.\.64; give comma-separated byte"):
        code_sizes("3,65")
    with pytest.raises(ConfigError, match=r"^bytes holds an empty item \('3, 27,'\)"):
        code_sizes("3, 27,")  # an empty item is refused, as localize --methods refuses one


def test_bad_sizes_are_refused_before_the_model_is_read(tmp_path: Path) -> None:
    out = tmp_path / "out.safetensors"
    request = FitCodesRequest(model=tmp_path / "absent", osr=tmp_path, out=out, bytes="0")
    with pytest.raises(ConfigError, match=r"1\.\.64"):
        run_fit_codes(request)
    assert not out.exists()


def test_run_fit_codes_adds_the_asked_sizes_to_a_copy_of_the_model(tmp_path: Path, osr_dir: Path) -> None:
    osr = osr_dir
    model = tmp_path / "m.safetensors"
    run_train(
        TrainRequest(osr=osr, out=model, features="gist", augment_copies=0, train_per_category=2, seed=5)
    )
    out = tmp_path / "coded.safetensors"
    fits = run_fit_codes(FitCodesRequest(model=model, osr=osr, out=out, bytes="2", train_per_category=2))
    assert set(fits.fits) == {(s, 2) for s in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ)}
    assert fits.train_images == 16 and fits.seed == 5  # the model's seed picks its split again
    before, after = read_model_file(model), read_model_file(out)
    for name, t in before.tensors.items():
        if not name.startswith("codes."):
            assert after.tensors[name].equal(t), name
    card = json.loads(out.with_name("coded.card.json").read_text())
    assert card["sha256"] == after.sha256 and card["model_file"] == "coded.safetensors"
