"""Which method rows are one method: the -pointwise twins without a context-aware ranker."""

from __future__ import annotations

from relattr_viz.localization import ALL_METHODS, twins


def test_without_a_context_ranker_each_pointwise_method_folds_into_its_twin() -> None:
    assert twins.folded(ALL_METHODS, context_aware=False) == dict(twins.POINTWISE_TWINS)
    kept = twins.unfolded(ALL_METHODS, context_aware=False)
    assert kept == tuple(m for m in ALL_METHODS if not m.endswith("-pointwise"))
    assert twins.aliases(ALL_METHODS, context_aware=False) == {}
    assert twins.label("brs", ALL_METHODS, context_aware=False) == "brs"


def test_with_a_context_ranker_every_row_stays() -> None:
    assert twins.folded(ALL_METHODS, context_aware=True) == {}
    assert twins.unfolded(ALL_METHODS, context_aware=True) == ALL_METHODS
    assert twins.fold_note(ALL_METHODS, context_aware=True) == ()
    assert twins.label("brs-pointwise", ("brs-pointwise",), context_aware=True) == "brs-pointwise"


def test_a_pointwise_method_without_its_twin_is_its_alias() -> None:
    methods = ("brs-pointwise", "rrs", "rrs-pointwise")
    assert twins.folded(methods, context_aware=False) == {"rrs-pointwise": "rrs"}
    assert twins.aliases(methods, context_aware=False) == {"brs-pointwise": "brs"}
    assert twins.unfolded(methods, context_aware=False) == ("brs-pointwise", "rrs")
    assert twins.label("brs-pointwise", methods, context_aware=False) == "brs-pointwise (= brs)"
    note = twins.fold_note(methods, context_aware=False)
    assert len(note) == 2 and all(len(line) <= 80 for line in note)
    assert note[1] == "rrs-pointwise = rrs, brs-pointwise = brs"
