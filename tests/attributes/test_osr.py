"""The OSR reader (relattr_viz/attributes/osr.py): the shipped orderings, category folders and flat
prefixes, unknown names, unreadable images, and the training pairs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relattr_viz.attributes.osr import (
    ATTRIBUTE_NAMES,
    OSR_CATEGORIES,
    attribute_pairs,
    load_images,
    load_orderings_csv,
    read_osr,
    strength_table,
)
from relattr_viz.errors import DatasetError
from tests.helpers.attributes import OSR_ROOT, write_gray


def test_orderings_match_shipped_csv() -> None:
    csv_path = OSR_ROOT / "relative_attributes" / "osr_category_orderings.csv"
    if not csv_path.is_file():
        pytest.skip(f"{csv_path} not found (../shared is absent)")
    o = load_orderings_csv(csv_path)
    assert o.attribute_names == ATTRIBUTE_NAMES
    assert o.categories == OSR_CATEGORIES
    np.testing.assert_array_equal(o.table, strength_table())


def test_read_category_folders_case_insensitive(tmp_path: Path) -> None:
    write_gray(tmp_path / "Coast" / "a.jpg")
    write_gray(tmp_path / "InsideCity" / "b.jpg")
    write_gray(tmp_path / "TALLBUILDING" / "c.png")
    ds = read_osr(tmp_path)
    assert ds.layout == "category-folders"
    assert sorted(im.category for im in ds.images) == ["coast", "insidecity", "tallbuilding"]


def test_read_flat_prefixes(tmp_path: Path) -> None:
    write_gray(tmp_path / "coast_arnat59.jpg")
    write_gray(tmp_path / "opencountry_x1.jpg")
    ds = read_osr(tmp_path)
    assert ds.layout == "flat"
    assert [im.category for im in ds.images] == ["coast", "opencountry"]


def test_unknown_category_folder(tmp_path: Path) -> None:
    write_gray(tmp_path / "Coast" / "a.jpg")
    write_gray(tmp_path / "Beach" / "b.jpg")
    with pytest.raises(DatasetError, match="Beach") as info:
        read_osr(tmp_path)
    assert "tallbuilding" in str(info.value) and "Beach" in str(info.value.path)


def test_unknown_flat_prefix(tmp_path: Path) -> None:
    write_gray(tmp_path / "beach_1.jpg")
    with pytest.raises(DatasetError, match=r"beach_1\.jpg"):
        read_osr(tmp_path)


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not found"):
        read_osr(tmp_path / "nope")


def test_unreadable_images_are_skipped_and_counted(tmp_path: Path) -> None:
    write_gray(tmp_path / "coast" / "ok.jpg")
    (tmp_path / "coast" / "bad.jpg").write_bytes(b"not a jpeg")
    ds = read_osr(tmp_path)
    arrays, kept, skipped = load_images(ds.images)
    assert len(arrays) == 1 and len(skipped) == 1 and skipped[0].name == "bad.jpg"
    assert kept == [i for i, im in enumerate(ds.images) if im.path.name == "ok.jpg"]


def test_pairs_exclude_ties() -> None:
    cats = np.array([0, 1, 7, 7])  # coast, forest, tallbuilding x2
    hi, lo = attribute_pairs(cats, strength_table()[0])  # natural: coast = forest > tallbuilding
    assert sorted(zip(hi.tolist(), lo.tolist(), strict=True)) == [(0, 2), (0, 3), (1, 2), (1, 3)]
