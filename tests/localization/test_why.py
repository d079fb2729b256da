"""Each attribute's share of a BRS or RRS distance: the per-attribute terms, which sum to it."""

from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.descriptors import brs_distance, rrs_distance
from relattr_viz.errors import ConfigError
from relattr_viz.localization import Kind
from relattr_viz.localization.why import attribute_shares, share_kind


def test_shares_are_the_distance_per_attribute() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.integers(1, 10, size=(6, 9)).astype(np.uint8)
        b = rng.integers(1, 10, size=(6, 9)).astype(np.uint8)
        brs = attribute_shares(a, b, Kind.BRS)
        rrs = attribute_shares(a, b, Kind.RRS)
        assert brs.tolist() == np.abs(a[:, 0].astype(int) - b[:, 0]).tolist()
        assert int(brs.sum()) == int(brs_distance(a[None], b[None])[0, 0])
        assert int(rrs.sum()) == int(rrs_distance(a[None], b[None])[0, 0])
        assert np.all(rrs >= brs)  # a row's differences include its own-rank one


def test_shares_refuse_what_they_cannot_compare() -> None:
    with pytest.raises(ConfigError, match="cannot be compared"):
        attribute_shares(np.ones((6, 9)), np.ones((6, 8)), Kind.BRS)
    with pytest.raises(ConfigError, match="BRS and RRS"):
        attribute_shares(np.ones((6, 9)), np.ones((6, 9)), Kind.STRENGTH)
    assert share_kind("abs-brs") is Kind.BRS and share_kind("rrs-strength") is Kind.RRS
    with pytest.raises(ConfigError, match="chance"):
        share_kind("chance")
