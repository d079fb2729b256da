"""Paired comparisons: the bootstrap interval, wins and ties, the headline pairs."""

from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.localization.paired import compare_pairs, headline_pairs, paired_comparison


def test_a_constant_gap_has_a_zero_width_interval_and_every_trial_won() -> None:
    b = np.linspace(0.2, 0.6, 50)
    c = paired_comparison("x", "y", b + 0.1, b, metric="map")
    assert c.mean_difference == pytest.approx(0.1)
    assert c.ci95 == pytest.approx((0.1, 0.1))
    assert (c.won, c.tied, c.lost) == (1.0, 0.0, 0.0)
    assert c.verdict == "x > y"


def test_the_interval_matches_the_normal_approximation_of_a_mean() -> None:
    rng = np.random.default_rng(3)
    d = rng.normal(0.02, 0.1, 400)
    c = paired_comparison("x", "y", d, np.zeros_like(d), metric="map", resamples=4000)
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    lo, hi = c.ci95
    assert lo < d.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert c.won == pytest.approx(np.mean(d > 0))


def test_a_comparison_against_a_map_fit_gives_no_verdict() -> None:
    b = np.linspace(0.2, 0.6, 50)
    c = paired_comparison("x", "y", b + 0.1, b, metric="map", reference=True)
    assert c.ci95 == pytest.approx((0.1, 0.1))  # the figures stay, only the verdict is withheld
    assert c.verdict == "no verdict (map fit)"
    assert c.to_dict()["second_fit_on_evaluated_database"] is True
    pairs = compare_pairs(
        {"x": b + 0.1, "y": b, "z": b},
        [("x", "y"), ("x", "z")],
        metric="map",
        unit="trials",
        seed=0,
        references={"z"},
    )
    assert [p.reference for p in pairs] == [False, True]


def test_equal_scores_are_ties_and_within_noise() -> None:
    a = np.array([0.3, 0.5, 0.5, 0.7])
    c = paired_comparison("x", "y", a, a.copy(), metric="map")
    assert (c.won, c.tied, c.lost) == (0.0, 1.0, 0.0)
    assert c.verdict == "within noise"


def test_a_pair_gives_the_same_interval_whatever_else_is_compared() -> None:
    rng = np.random.default_rng(0)
    scores = {m: rng.random(30) for m in ("brs", "pq-brs-osr", "chance")}
    alone = compare_pairs(scores, [("brs", "chance")], metric="map", unit="trials", seed=5)
    among = compare_pairs(
        scores, [("brs", "pq-brs-osr"), ("brs", "chance")], metric="map", unit="trials", seed=5
    )
    assert alone[0] == among[1]
    other_seed = compare_pairs(scores, [("brs", "chance")], metric="map", unit="trials", seed=6)
    assert other_seed[0].ci95 != alone[0].ci95


def test_nan_units_are_left_out_and_bad_input_is_refused() -> None:
    c = paired_comparison("x", "y", [0.5, np.nan, 0.7], [0.4, 0.1, np.nan], metric="map")
    assert c.n == 1
    with pytest.raises(ConfigError, match="same units"):
        paired_comparison("x", "y", [0.1, 0.2], [0.1], metric="map")
    with pytest.raises(ConfigError, match="no trials scored by both"):
        paired_comparison("x", "y", [np.nan], [0.1], metric="map")


def test_headline_pairs_put_each_paper_method_against_the_codes_of_its_size_and_chance() -> None:
    methods = ("brs", "rrs", "pq-brs-osr", "itq-rrs-map", "pq-rrs-osr", "nn-feature", "pq-8B-map", "chance")
    assert headline_pairs(methods) == [
        ("brs", "pq-brs-osr"),
        ("rrs", "itq-rrs-map"),
        ("rrs", "pq-rrs-osr"),
        ("brs", "chance"),
        ("pq-brs-osr", "chance"),
        ("rrs", "chance"),
        ("itq-rrs-map", "chance"),
        ("pq-rrs-osr", "chance"),
    ]
    assert headline_pairs(("nn-feature", "chance")) == []
