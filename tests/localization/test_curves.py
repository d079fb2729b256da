"""The whole-database curves: interpolated PR precision and chance's Recall@N in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relattr_viz.localization.config import PR_RECALL_LEVELS, RECALL_CURVE_KS
from relattr_viz.localization.metric_space import PrCurve
from relattr_viz.localization.results import interpolated_precision
from relattr_viz.localization.wholedb_geometry import QUANTILE_BINS, PairQuantiles, chance_metrics
from relattr_viz.localization.wholedb_recall import metric_recalls


def _curve(precision: list[float], recall: list[float]) -> PrCurve:
    p, r = np.array(precision), np.array(recall)
    return PrCurve(np.arange(p.size, dtype=np.float64), p, r, float("nan"), float("nan"))


def test_interpolated_precision_is_the_best_precision_at_or_beyond_each_recall_level() -> None:
    # four queries accepted one by one: correct, wrong, correct, correct (all four have a positive)
    got = interpolated_precision(_curve([1.0, 0.5, 2 / 3, 0.75], [0.25, 0.25, 0.5, 0.75]))
    levels = np.asarray(PR_RECALL_LEVELS)
    want = np.where(levels <= 0.25 + 1e-12, 1.0, np.where(levels <= 0.75 + 1e-12, 0.75, 0.0))
    assert np.allclose(got, want)
    assert all(math.isnan(v) for v in interpolated_precision(_curve([], [])))


def test_recall_at_every_n_matches_a_sort() -> None:
    rng = np.random.default_rng(1)
    d = rng.random((7, 400))
    pos = rng.random((7, 400)) < 0.02
    pos[0] = False  # a query without a positive: recall 0 at every N
    rec = metric_recalls(d, pos, RECALL_CURVE_KS)
    order = np.argsort(d, axis=1)
    for k in (1, 2, 37, 100):
        want = pos[np.arange(7)[:, None], order[:, :k]].any(axis=1).astype(float)
        assert np.array_equal(rec[k], want)


def test_chance_recall_curve_is_the_closed_form() -> None:
    num_pos = np.array([1, 3, 0, 10], dtype=np.int64)  # queries' positives among 50 frames
    n_db = 50
    qxy = np.zeros((4, 2))
    dxy = np.arange(n_db * 2, dtype=np.float64).reshape(n_db, 2)
    pairs = PairQuantiles(qxy, dxy)
    counts = np.zeros(QUANTILE_BINS, dtype=np.int64)  # no error quantiles: only the recalls matter
    m = chance_metrics(num_pos, n_db, pairs, counts, [slice(0, 4)])
    assert len(m.recall_curve) == len(RECALL_CURVE_KS)
    for k in (1, 10, 40, 100):
        want = np.mean(
            [1 - math.comb(n_db - r, k) / math.comb(n_db, k) if k < n_db else float(r > 0) for r in num_pos]
        )
        assert m.recall_curve[k - 1] == pytest.approx(want)
    assert m.recall_curve[0] == pytest.approx(m.recall_at[1])
