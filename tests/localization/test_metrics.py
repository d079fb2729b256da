"""Tie-aware AP, chance level and Recall@K against brute force over every tie order."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from relattr_viz.errors import ConfigError
from relattr_viz.localization.metrics import (
    average_precision,
    chance_average_precision,
    chance_recall_at_k,
    metrics_for_block,
    recall_at_k,
    tie_groups,
)


def _ap_of_order(rel_in_order: list[bool]) -> float:
    hits, total = 0, 0.0
    for pos, r in enumerate(rel_in_order, start=1):
        if r:
            hits += 1
            total += hits / pos
    return total / hits


def _all_tie_orders(dist: list[float]) -> list[tuple[int, ...]]:
    """Every ordering of the items consistent with non-decreasing distance."""
    orders = []
    for perm in itertools.permutations(range(len(dist))):
        if all(dist[perm[i]] <= dist[perm[i + 1]] for i in range(len(perm) - 1)):
            orders.append(perm)
    return orders


def _brute_ap(dist: list[float], rel: list[bool]) -> float:
    orders = _all_tie_orders(dist)
    return float(np.mean([_ap_of_order([rel[i] for i in o]) for o in orders]))


def _brute_recall(dist: list[float], rel: list[bool], k: int) -> float:
    orders = _all_tie_orders(dist)
    return float(np.mean([any(rel[i] for i in o[:k]) for o in orders]))


CASES = [
    ([0, 0, 0, 0], [True, False, False, True]),
    ([1, 0, 1, 2, 1, 0], [True, False, True, False, False, True]),
    ([3, 3, 1, 1, 1, 2, 0], [False, True, True, False, False, True, False]),
    ([0, 1, 2, 3], [False, False, False, True]),
    ([2, 2, 2, 1, 1, 0, 0], [True, True, False, False, False, False, True]),
]


@pytest.mark.parametrize(("dist", "rel"), CASES)
def test_ap_matches_brute_force_over_all_tie_orders(dist: list[int], rel: list[bool]) -> None:
    want = _brute_ap([float(d) for d in dist], rel)
    got_int = average_precision(np.array([dist]), np.array([rel]))[0]
    got_float = average_precision(np.array([dist], dtype=np.float64) * 0.37, np.array([rel]))[0]
    assert got_int == pytest.approx(want, abs=1e-12)
    assert got_float == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize(("dist", "rel"), CASES)
@pytest.mark.parametrize("k", [1, 2, 3, 5, 10])
def test_recall_matches_brute_force(dist: list[int], rel: list[bool], k: int) -> None:
    want = _brute_recall([float(d) for d in dist], rel, k)
    got = recall_at_k(np.array([dist]), np.array([rel]), k)[0]
    assert got == pytest.approx(want, abs=1e-12)


def test_block_of_queries_equals_one_by_one() -> None:
    rng = np.random.default_rng(0)
    d = rng.integers(0, 6, size=(7, 40))
    r = rng.random((7, 40)) < 0.3
    r[:, 0] = True
    ap, rec = metrics_for_block(d, r, (1, 5))
    for i in range(7):
        assert ap[i] == pytest.approx(average_precision(d[i], r[i])[0])
        assert rec[5][i] == pytest.approx(recall_at_k(d[i], r[i], 5)[0])


@pytest.mark.parametrize(("r", "t"), [(1, 1), (1, 5), (2, 5), (5, 5), (3, 7)])
def test_chance_level_is_the_all_tied_ap(r: int, t: int) -> None:
    rel = [True] * r + [False] * (t - r)
    want = _brute_ap([0.0] * t, rel)
    assert chance_average_precision(r, t) == pytest.approx(want, abs=1e-12)
    assert average_precision(np.zeros((1, t)), np.array([rel]))[0] == pytest.approx(want, abs=1e-12)


def test_chance_level_against_simulation() -> None:
    rng = np.random.default_rng(1)
    r, t = 12, 90
    rel = np.zeros(t, dtype=bool)
    rel[:r] = True
    sims = [_ap_of_order(list(rel[rng.permutation(t)])) for _ in range(4000)]
    assert chance_average_precision(r, t) == pytest.approx(float(np.mean(sims)), abs=0.004)
    hits = [bool(rel[rng.permutation(t)][:5].any()) for _ in range(4000)]
    assert chance_recall_at_k(r, t, 5) == pytest.approx(float(np.mean(hits)), abs=0.02)
    exact = 1.0 - math.comb(t - r, 5) / math.comb(t, 5)
    assert chance_recall_at_k(r, t, 5) == pytest.approx(exact, abs=1e-12)


def test_chance_recall_when_k_exceeds_total() -> None:
    assert chance_recall_at_k(1, 3, 5) == 1.0
    assert chance_recall_at_k(0, 3, 5) == 0.0


def test_no_relevant_item_gives_nan() -> None:
    assert np.isnan(average_precision(np.array([[0, 1, 2]]), np.zeros((1, 3), dtype=bool))[0])
    assert np.isnan(chance_average_precision(0, 10))


def test_bad_input() -> None:
    with pytest.raises(ConfigError):
        average_precision(np.zeros((2, 3)), np.zeros((2, 4), dtype=bool))
    with pytest.raises(ConfigError):
        recall_at_k(np.zeros((1, 3)), np.ones((1, 3), dtype=bool), 0)
    with pytest.raises(ConfigError):
        average_precision(np.array([[np.nan, 1.0]]), np.array([[True, False]]))
    with pytest.raises(ConfigError):
        chance_average_precision(4, 3)


def test_tie_groups_counts() -> None:
    counts, rel = tie_groups(np.array([[2, 0, 2, 1]]), np.array([[True, False, False, True]]))
    np.testing.assert_array_equal(counts[0], [1, 1, 2])
    np.testing.assert_array_equal(rel[0], [0, 1, 1])


small = st.integers(min_value=1, max_value=30).flatmap(
    lambda n: st.tuples(
        st.lists(st.integers(0, 6), min_size=n, max_size=n),
        st.lists(st.booleans(), min_size=n, max_size=n).filter(any),
    )
)


@settings(max_examples=80, deadline=None)
@given(small)
def test_ap_in_unit_interval_and_order_invariant(case: tuple[list[int], list[bool]]) -> None:
    d = np.array([case[0]])
    r = np.array([case[1]])
    ap = average_precision(d, r)[0]
    assert 0.0 < ap <= 1.0 + 1e-12
    perm = np.random.default_rng(len(case[0])).permutation(d.shape[1])
    assert average_precision(d[:, perm], r[:, perm])[0] == pytest.approx(ap, abs=1e-12)
    assert average_precision(d.astype(np.float64) + 0.25, r)[0] == pytest.approx(ap, abs=1e-12)
    for k in (1, 5):
        rec = recall_at_k(d, r, k)[0]
        assert 0.0 <= rec <= 1.0
        assert recall_at_k(d[:, perm], r[:, perm], k)[0] == pytest.approx(rec, abs=1e-12)
    # AP is at least the chance level when all items tie; exactly chance then
    tied = average_precision(np.zeros_like(d), r)[0]
    assert tied == pytest.approx(chance_average_precision(int(r.sum()), r.shape[1])[()], abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(small)
def test_ap_is_one_when_relevant_strictly_closer(case: tuple[list[int], list[bool]]) -> None:
    rel = np.array([case[1]])
    d = np.where(rel, np.array([case[0]]), 100 + np.array([case[0]]))
    assert average_precision(d, rel)[0] == pytest.approx(1.0, abs=1e-12)
    assert recall_at_k(d, rel, 1)[0] == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(min_value=1, max_value=6).flatmap(
        lambda n: st.tuples(
            st.lists(st.integers(0, 2), min_size=n, max_size=n),
            st.lists(st.booleans(), min_size=n, max_size=n).filter(any),
        )
    )
)
def test_ap_and_recall_match_brute_force_property(case: tuple[list[int], list[bool]]) -> None:
    dist, rel = case
    assert average_precision(np.array([dist]), np.array([rel]))[0] == pytest.approx(
        _brute_ap([float(x) for x in dist], rel), abs=1e-12
    )
    assert recall_at_k(np.array([dist]), np.array([rel]), 2)[0] == pytest.approx(
        _brute_recall([float(x) for x in dist], rel, 2), abs=1e-12
    )
