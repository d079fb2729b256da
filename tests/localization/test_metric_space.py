"""Metric-space figures against brute force: every tie-breaking enumerated on small cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig, run_protocol, sample_trials
from relattr_viz.localization.metric_space import planar_distances, pr_curve, top_matches, weighted_quantile
from relattr_viz.localization.metrics import chance_recall_at_k, recall_at_k
from relattr_viz.localization.trial import Trial
from tests.helpers.pr_reference import brute_force


@pytest.mark.parametrize("seed", range(12))
def test_pr_curve_auc_and_full_precision_recall_match_enumeration(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_q, n_db = int(rng.integers(2, 6)), int(rng.integers(2, 6))
    d = rng.integers(0, 3, size=(n_q, n_db))  # few values: many ties at the top and between queries
    pos = rng.random((n_q, n_db)) < 0.4
    pos[0, 0] = True
    curve = pr_curve(top_matches(d, pos, np.zeros((n_q, 2)), np.zeros((n_db, 2))))
    p, r, auc, full = brute_force(d, pos)
    np.testing.assert_allclose(curve.precision, p, atol=1e-12)
    np.testing.assert_allclose(curve.recall, r, atol=1e-12)
    assert curve.auc == pytest.approx(auc, abs=1e-12)
    assert curve.recall_at_full_precision == pytest.approx(full, abs=1e-12)
    np.testing.assert_array_equal(curve.threshold, np.unique(d.min(axis=1)))


def test_pr_curve_without_ties_is_the_plain_curve() -> None:
    d = np.array([[1.0, 9.0], [2.0, 9.0], [3.0, 9.0], [4.0, 9.0]])
    pos = np.array([[True, False], [False, True], [True, False], [False, False]])
    curve = pr_curve(top_matches(d, pos, np.zeros((4, 2)), np.zeros((2, 2))))
    # top matches: correct, wrong, correct, wrong (the last query has no positive at all)
    np.testing.assert_allclose(curve.precision, [1.0, 0.5, 2 / 3, 0.5])
    np.testing.assert_allclose(curve.recall, [1 / 3, 1 / 3, 2 / 3, 2 / 3])
    assert curve.recall_at_full_precision == pytest.approx(1 / 3)
    expected = (1 / 3) * (1 + 1) / 2 + 0 + (1 / 3) * (0.5 + 2 / 3) / 2 + 0
    assert curve.auc == pytest.approx(expected)


def test_pr_curve_is_nan_when_no_query_has_a_positive() -> None:
    d = np.array([[1, 2]])
    curve = pr_curve(top_matches(d, np.zeros((1, 2), dtype=bool), np.zeros((1, 2)), np.ones((2, 2))))
    assert math.isnan(curve.auc) and math.isnan(curve.recall_at_full_precision)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("q", [0.5, 0.9, 0.0, 1.0])
def test_error_quantiles_weight_each_querys_tied_top_matches_equally(seed: int, q: float) -> None:
    rng = np.random.default_rng(seed)
    d = rng.integers(0, 3, size=(5, 6))
    qxy = np.round(rng.uniform(0, 100, size=(5, 2)))
    dxy = np.round(rng.uniform(0, 100, size=(6, 2)))
    err = planar_distances(qxy[:, 0], qxy[:, 1], dxy[:, 0], dxy[:, 1])
    top = top_matches(d, err <= 25, qxy, dxy)
    # brute force: each query's tied errors repeated so that every query carries the same count
    ties = [np.flatnonzero(row == row.min()) for row in d]
    lcm = math.lcm(*(len(t) for t in ties))
    pooled = np.concatenate([np.repeat(err[i, t], lcm // len(t)) for i, t in enumerate(ties)])
    assert weighted_quantile(top.errors, top.weights, q) == np.quantile(pooled, q, method="inverted_cdf")


def test_error_quantile_without_ties_is_numpys_inverted_cdf() -> None:
    values = np.array([5.0, 1.0, 3.0, 2.0, 4.0])
    for q in (0.1, 0.5, 0.9):
        got = weighted_quantile(values, np.ones(5), q)
        assert got == np.quantile(values, q, method="inverted_cdf")
    with pytest.raises(ConfigError, match="quantile"):
        weighted_quantile(values, np.ones(5), 1.5)


def test_planar_distances_are_metres_in_the_local_frame() -> None:
    out = planar_distances(np.array([0.0]), np.array([0.0]), np.array([3.0, 0.0]), np.array([4.0, -2.0]))
    np.testing.assert_allclose(out, [[5.0, 2.0]])


def _line_sets(seed: int) -> tuple[DescriptorSet, DescriptorSet]:
    """Two sessions along a line, 20 m apart in x per cell, with descriptors that tie often."""
    rng = np.random.default_rng(seed)

    def one(n: int, offset: float) -> DescriptorSet:
        x = rng.uniform(0, 200, size=n) + offset
        classes = np.minimum((x // 20).astype(np.int32), 9)
        scores = (np.round(x / 40)[:, None] + rng.integers(0, 2, size=(n, 6))).astype(np.float32)
        return DescriptorSet(
            utime=np.arange(n, dtype=np.int64) * 1000 + int(offset),
            x=x,
            y=rng.normal(0, 3, size=n),
            classes=classes,
            scores=scores,
        )

    return one(120, 0.0), one(90, 1.0)


def test_protocol_metric_recall_and_chance_match_independent_computations() -> None:
    db, q = _line_sets(3)
    cfg = ProtocolConfig(
        trials=3, classes=4, prototypes=4, seed=2, methods=("brs", "chance"), positive_radius=12.0
    )
    res = run_protocol(db, q, cfg, workers=1)
    for sample, trial in zip(sample_trials(db, q, cfg), res.trials, strict=True):
        t = Trial(db, q, sample, cfg, None)
        dist = np.asarray(t.distances("brs", slice(0, t.q_idx.size)))
        metres = planar_distances(q.x[t.q_idx], q.y[t.q_idx], db.x[t.db_idx], db.y[t.db_idx])
        pos = metres <= 12.0
        keep = pos.any(axis=1)
        assert trial.n_metric_queries == int(keep.sum())
        brs = trial.metrics["brs"].metric
        chance = trial.metrics["chance"].metric
        assert brs is not None and chance is not None
        for k in (1, 5, 10, 20):
            assert brs.recall_at[k] == pytest.approx(float(recall_at_k(dist, pos, k)[keep].mean()))
            want = chance_recall_at_k(pos.sum(axis=1), np.full(pos.shape[0], pos.shape[1]), k)[keep].mean()
            assert chance.recall_at[k] == pytest.approx(float(want))
        # chance's top match is any database frame: its error quantiles are those of all pairs
        assert chance.error_median_m == np.quantile(metres, 0.5, method="inverted_cdf")
        assert brs.error_median_m <= brs.error_p90_m
    summary = res.summary["brs"]
    assert summary["metric_recall_at_1"] <= summary["metric_recall_at_20"]
    assert summary["metric_recall_at_1"] > res.summary["chance"]["metric_recall_at_1"]


def test_positive_radius_is_checked() -> None:
    for bad in (0.0, -1.0, float("nan"), 1e9):
        with pytest.raises(ConfigError, match="positive_radius"):
            ProtocolConfig(positive_radius=bad)


def test_rankings_keep_the_first_frames_by_distance_then_row() -> None:
    db, q = _line_sets(4)
    cfg = ProtocolConfig(trials=2, classes=4, prototypes=4, seed=0, methods=("brs", "rrs"))
    res = run_protocol(db, q, cfg, workers=1, rankings=3)
    trial = res.trials[0]
    assert trial.rankings is not None and set(trial.rankings) == {"brs", "rrs"}
    ranked = trial.rankings["brs"]
    t = Trial(db, q, sample_trials(db, q, cfg)[0], cfg, None)
    dist = np.asarray(t.distances("brs", slice(0, t.q_idx.size)))
    order = np.argsort(dist, axis=1, kind="stable")[:, :3]
    np.testing.assert_array_equal(ranked.top_utime, db.utime[t.db_idx[order]])
    np.testing.assert_array_equal(ranked.query_utime, q.utime[t.q_idx])
    assert np.all(np.diff(ranked.top_distance, axis=1) >= 0)
    assert run_protocol(db, q, cfg, workers=1).trials[0].rankings is None
    with pytest.raises(ConfigError, match="rankings"):
        run_protocol(db, q, cfg, rankings=-1)


def test_chance_closed_form_equals_scoring_an_all_tied_ranking() -> None:
    from relattr_viz.localization.run import _chance_metric
    from relattr_viz.localization.scan import scan_method

    db, q = _line_sets(5)
    cfg = ProtocolConfig(trials=2, classes=4, prototypes=4, seed=1, positive_radius=15.0, query_block=16)
    for sample in sample_trials(db, q, cfg):
        trial = Trial(db, q, sample, cfg, None)
        closed = _chance_metric(trial, cfg)
        scanned = scan_method(trial, None, cfg, 0).metric()  # every frame tied: the generic path
        assert closed.recall_at == pytest.approx(scanned.recall_at)
        assert closed.error_median_m == pytest.approx(scanned.error_median_m)
        assert closed.error_p90_m == pytest.approx(scanned.error_p90_m)
        assert closed.auc_pr == pytest.approx(scanned.auc_pr)
        assert closed.recall_at_100_precision == pytest.approx(scanned.recall_at_100_precision)
