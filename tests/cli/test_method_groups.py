"""``--methods`` takes groups: default (the yardstick), paper (the old default), codes,
codes-map, codes-osr, all."""

from __future__ import annotations

from relattr_viz.cli.protocol_options import chosen_methods
from relattr_viz.localization import ALL_METHODS, CODE_METHODS, DEFAULT_METHODS, PAPER_METHODS, ProtocolConfig


def test_groups_expand_in_place_and_each_method_once() -> None:
    assert chosen_methods("") is None
    assert chosen_methods("all") == ALL_METHODS
    assert chosen_methods("default") == DEFAULT_METHODS == ProtocolConfig().methods
    assert chosen_methods("paper") == PAPER_METHODS
    assert chosen_methods("brs,codes-map,brs") == ("brs", *(m for m in CODE_METHODS if m.endswith("-map")))
    assert set(chosen_methods("paper,codes") or ()) == set(ALL_METHODS)
    assert not set(CODE_METHODS) & set(PAPER_METHODS)


def test_the_default_is_the_yardstick_at_both_sizes() -> None:
    # brs and rrs, each beside the PQ code of its bytes fit on disjoint data and on the map
    assert DEFAULT_METHODS == (
        "brs",
        "pq-brs-osr",
        "pq-brs-map",
        "rrs",
        "pq-rrs-osr",
        "pq-rrs-map",
        "nn-feature",
        "chance",
    )
    assert set(DEFAULT_METHODS) <= set(ALL_METHODS)
    assert len(CODE_METHODS) == 13 and "nn-feature-int8" in CODE_METHODS


def test_code_method_names_say_scheme_size_and_fit() -> None:
    for m in CODE_METHODS:
        if m == "nn-feature-int8":
            continue
        scheme, size, fit = m.rsplit("-", 2)
        assert scheme in ("pca-sign", "itq", "pq") and size in ("brs", "rrs") and fit in ("map", "osr")
