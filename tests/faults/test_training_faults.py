"""Faults in training data (relattr_viz/attributes/osr.py, train.py): folders that are not UTF-8,
images whose header claims too many pixels, data that orders no attribute."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from relattr_viz.attributes.model import load_model
from tests.helpers.cli import sole_error_line
from tests.helpers.faults import no_output, non_utf8, osr_folder, snapshot, tiff_header, train_cli

pytestmark = pytest.mark.faults

# -- 1. paths that are not UTF-8 ------------------------------------------------------------------


def test_non_utf8_osr_folder_trains(tmp_path: Path) -> None:
    """issue 14 #1: cv2.imread on such a path crashed the interpreter (exit 139)."""
    osr = osr_folder(tmp_path / non_utf8("osr"))
    (osr / non_utf8("coast_9")).with_suffix(".jpg").write_bytes((osr / "coast_0.jpg").read_bytes())
    before = snapshot(osr)
    out = tmp_path / non_utf8("model") / "m.safetensors"
    r = train_cli(osr, out)
    assert r.exit_code == 0, r.output
    assert out.is_file() and (out.parent / "m.card.json").is_file()
    assert os.fsencode(out) in r.stdout_bytes  # printed as the bytes it is
    assert load_model(out).attribute_names
    assert snapshot(osr) == before


def test_osr_image_whose_header_claims_too_many_pixels_is_skipped(tmp_path: Path) -> None:
    """issue 14 #7: the same in train-attributes."""
    osr = osr_folder(tmp_path / "osr")
    (osr / "coast_1.jpg").write_bytes(tiff_header(40_000, 40_000))
    out = tmp_path / "m.safetensors"
    r = train_cli(osr, out)
    assert r.exit_code == 0, r.output
    card = json.loads((tmp_path / "m.card.json").read_text())
    assert card["data"]["skipped_unreadable"] == 1


# -- 10. training data that orders nothing ---------------------------------------------------------


@pytest.mark.parametrize(
    ("counts", "needle"),
    [
        ({"coast": 4}, "the training images come from 1 OSR category (coast)"),
        ({"coast": 4, "forest": 2}, "the held-out images come from 1 OSR category (coast)"),
    ],
    ids=["one-category", "held-out-of-one-category"],
)
def test_training_data_that_orders_no_attribute_is_refused(
    tmp_path: Path, counts: dict[str, int], needle: str
) -> None:
    """issue 14 #11: one category wrote a model and card with accuracy 0.0000 and exit 0; and mine:
    held-out images of one category, whose accuracy (over no pair) would read 0 as well."""
    osr = osr_folder(tmp_path / "osr", counts)
    out = tmp_path / "m.safetensors"
    sole_error_line(train_cli(osr, out), str(osr), needle, "nothing can be ordered")
    no_output(out)
    assert not (tmp_path / "m.card.json").exists()
