"""The whole-database protocol against brute force on tiny cases with ties, and its bookkeeping."""

from __future__ import annotations

import itertools
import math

import numpy as np
import numpy.typing as npt
import pytest

from relattr_viz.descriptors import brs_distance, pointwise_strengths, rank_matrix
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.localization import DescriptorSet, ProtocolConfig
from relattr_viz.localization.config import METRIC_KS, WholeDatabaseConfig
from relattr_viz.localization.methods import PAPER_METHODS, method_spec
from relattr_viz.localization.metric_space import planar_distances, top_matches
from relattr_viz.localization.metrics import metrics_for_block
from relattr_viz.localization.results import METRIC_KEYS, MetricTrialMetrics
from relattr_viz.localization.wholedb import (
    draw_prototypes,
    positioned_rows,
    run_whole_database,
    whole_database_matches,
)
from relattr_viz.localization.wholedb_recall import metric_recalls
from tests.helpers.pr_reference import brute_force
from tests.helpers.protocol_sets import context, make_set

F64 = npt.NDArray[np.float64]


def _tiny(seed: int, n_db: int = 6, n_q: int = 5) -> tuple[DescriptorSet, DescriptorSet]:
    """Positions on a line (some queries far from every frame), integer scores: ties everywhere."""
    rng = np.random.default_rng(seed)

    def one(n: int, far: int) -> DescriptorSet:
        x = np.round(rng.uniform(0, 60, size=n))
        x[:far] += 1000.0  # no database frame within the radius of these
        return DescriptorSet(
            utime=np.arange(n, dtype=np.int64) + 100 * far,
            x=x,
            y=np.zeros(n),
            classes=np.full(n, -1, dtype=np.int32),  # outside any grid: still in the whole database
            scores=rng.integers(0, 3, size=(n, 3)).astype(np.float32),
            features=rng.integers(0, 2, size=(n, 4)).astype(np.float16),
        )

    return one(n_db, 0), one(n_q, 1)


def _expected_recall(d: npt.NDArray[np.int64], pos: npt.NDArray[np.bool_], k: int) -> float:
    """Mean over queries of the hit rate over every order of the database (stable sort by
    distance of each permutation: every tie order equally likely)."""
    hits = []
    for row, prow in zip(d, pos, strict=True):
        perms = list(itertools.permutations(range(row.size)))
        hit = 0
        for perm in perms:
            order = sorted(perm, key=lambda j: row[j])
            hit += any(prow[j] for j in order[:k])
        hits.append(hit / len(perms))
    return float(np.mean(hits))


def _pooled_quantile(d: npt.NDArray[np.int64], err: F64, q: float) -> float:
    ties = [np.flatnonzero(row == row.min()) for row in d]
    lcm = math.lcm(*(len(t) for t in ties))
    pooled = np.concatenate([np.repeat(err[i, t], lcm // len(t)) for i, t in enumerate(ties)])
    return float(np.quantile(pooled, q, method="inverted_cdf"))


@pytest.mark.parametrize("seed", range(4))
def test_brs_per_draw_matches_brute_force_over_every_tie_order(seed: int) -> None:
    db, q = _tiny(seed)
    cfg = ProtocolConfig(prototypes=3, seed=seed, methods=("brs",), positive_radius=12.0)
    res = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=2), workers=1)
    keep = planar_distances(q.x, q.y, db.x, db.y).min(axis=1) <= 12.0
    assert res.n_queries == 5 and res.n_kept == int(keep.sum()) and res.n_left_out == 5 - res.n_kept
    assert res.n_left_out >= 1  # the far query is counted, not scored
    for draw, protos in zip(res.per_draw, draw_prototypes(np.arange(6), 3, seed, 2), strict=True):
        assert draw.prototypes == tuple(int(p) for p in protos)
        # distances written the plain way: strengths, ranks, BRS on the rank matrices
        ranks_db = rank_matrix(pointwise_strengths(db.scores, db.scores[protos]))
        ranks_q = rank_matrix(pointwise_strengths(q.scores[keep], db.scores[protos]))
        d = np.asarray(brs_distance(ranks_q, ranks_db), dtype=np.int64)
        err = planar_distances(q.x[keep], q.y[keep], db.x, db.y)
        pos = err <= 12.0
        got = draw.metrics["brs"]
        for k in METRIC_KS:
            assert got.recall_at[k] == pytest.approx(_expected_recall(d, pos, k), abs=1e-12)
        _, _, auc, full = brute_force(d, pos)
        assert got.auc_pr == pytest.approx(auc, abs=1e-12)
        assert got.recall_at_100_precision == pytest.approx(full, abs=1e-12)
        assert got.error_median_m == _pooled_quantile(d, err, 0.5)
        assert got.error_p90_m == _pooled_quantile(d, err, 0.9)


def test_chance_is_the_closed_form_of_an_all_tied_ranking() -> None:
    db, q = _tiny(7, n_db=9, n_q=8)
    cfg = ProtocolConfig(methods=("chance",), positive_radius=15.0, query_block=3)
    res = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=4), workers=1)
    assert res.per_draw == () and set(res.once) == {"chance"}
    keep = positioned_rows(q)[planar_distances(q.x, q.y, db.x, db.y).min(axis=1) <= 15.0]
    err = planar_distances(q.x[keep], q.y[keep], db.x, db.y)
    zeros = np.zeros(err.shape, dtype=np.int64)  # every frame tied: the generic path
    _, rec = metrics_for_block(zeros, err <= 15.0, METRIC_KS)
    scanned = MetricTrialMetrics.from_blocks(
        {k: [rec[k]] for k in METRIC_KS},
        [top_matches(zeros, err <= 15.0, np.c_[q.x[keep], q.y[keep]], np.c_[db.x, db.y])],
    )
    closed = res.once["chance"]
    assert closed.recall_at == pytest.approx(scanned.recall_at)
    assert closed.auc_pr == pytest.approx(scanned.auc_pr)
    assert closed.recall_at_100_precision == pytest.approx(scanned.recall_at_100_precision)
    assert closed.error_median_m == pytest.approx(scanned.error_median_m)
    assert closed.error_p90_m == pytest.approx(scanned.error_p90_m)
    assert closed.error_p90_m == np.quantile(err, 0.9, method="inverted_cdf")


@pytest.fixture(scope="module")
def sets() -> tuple[DescriptorSet, DescriptorSet]:
    cells = list(range(12))
    return make_set(120, [*cells, -1], seed=1), make_set(90, [*cells[:10], 50, -1], seed=2)


def test_every_method_runs_and_the_summary_is_mean_and_std_over_draws(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    cfg = ProtocolConfig(prototypes=4, seed=3, positive_radius=0.6, methods=PAPER_METHODS)
    res = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=3), context_strengths=context, workers=1)
    summary = res.summary
    assert list(summary) == list(cfg.methods)
    for m, s in summary.items():
        per_draw = m not in ("nn-feature", "chance")
        assert per_draw is method_spec(m).uses_prototypes
        assert s["per_draw"] is per_draw and s["draws"] == (3 if per_draw else 1)
        values = res.method_values(m)
        for key in METRIC_KEYS:
            arr = np.array([v[key] for v in values])
            assert s["mean"][key] == pytest.approx(float(arr.mean()))
            assert s["std"][key] == pytest.approx(float(arr.std(ddof=1)) if per_draw else 0.0)
    assert summary["brs"]["bytes_per_descriptor"] == 3 and summary["chance"]["bytes_per_descriptor"] == 0
    # three draws of different prototypes give different figures
    r1 = {d.metrics["rrs-strength"].recall_at[20] for d in res.per_draw}
    assert len(r1) > 1
    # with a context-aware ranker brs is not brs-pointwise
    assert any(d.metrics["brs"] != d.metrics["brs-pointwise"] for d in res.per_draw)


def test_results_do_not_depend_on_blocks_or_workers_and_follow_the_seed(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    methods = ("brs", "rrs", "nn-feature", "chance")
    base = ProtocolConfig(prototypes=4, seed=5, methods=methods, positive_radius=0.6)
    ref = run_whole_database(db, q, base, WholeDatabaseConfig(draws=2), workers=1).to_dict()
    for block, workers in ((1, 2), (7, 1), (1000, 2)):
        cfg = ProtocolConfig(prototypes=4, seed=5, methods=methods, positive_radius=0.6, query_block=block)
        assert run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=2), workers=workers).to_dict() == ref
    # more draws keep the first ones; another seed draws other prototypes
    more = run_whole_database(db, q, base, WholeDatabaseConfig(draws=3), workers=1).to_dict()
    assert more["draws"][:2] == ref["draws"]
    other = ProtocolConfig(prototypes=4, seed=6, methods=methods, positive_radius=0.6)
    moved = run_whole_database(db, q, other, WholeDatabaseConfig(draws=2), workers=1).to_dict()
    assert moved["draws"][0]["prototype_rows"] != ref["draws"][0]["prototype_rows"]
    assert moved["once"] == ref["once"]  # nn-feature and chance do not depend on prototypes


def test_frames_without_a_position_are_counted_and_the_grid_does_not_matter(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    x = db.x.copy()
    x[:5] = np.nan
    db2 = DescriptorSet(db.utime, x, db.y, db.classes, db.scores, db.absolute, db.features)
    cfg = ProtocolConfig(prototypes=4, methods=("brs", "chance"), positive_radius=0.6)
    res = run_whole_database(db2, q, cfg, WholeDatabaseConfig(draws=1), workers=1)
    assert res.no_position == (5, 0) and res.n_database == 115
    assert all(p >= 5 for p in res.per_draw[0].prototypes)
    # place classes (in the grid or not) play no part
    db3 = DescriptorSet(
        db.utime, db.x, db.y, np.full(len(db), -1, np.int32), db.scores, db.absolute, db.features
    )
    a = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=1), workers=1).to_dict()
    b = run_whole_database(db3, q, cfg, WholeDatabaseConfig(draws=1), workers=1).to_dict()
    assert a == b


def test_checks() -> None:
    db, q = _tiny(0)
    with pytest.raises(ConfigError, match="draws"):
        WholeDatabaseConfig(draws=0)
    with pytest.raises(ConfigError, match="too few"):
        run_whole_database(db, q, ProtocolConfig(prototypes=7, methods=("brs",)), workers=1)
    far = DescriptorSet(db.utime, np.full(6, np.nan), db.y, db.classes, db.scores, features=db.features)
    with pytest.raises(DatasetError, match="position"):
        run_whole_database(far, q, ProtocolConfig(methods=("chance",)), workers=1)
    with pytest.raises(ConfigError, match="chance"):
        whole_database_matches(db, q, ProtocolConfig(), "chance", [0], 3)


def test_no_query_with_a_positive_gives_undefined_figures() -> None:
    db, q0 = _tiny(1)
    q = DescriptorSet(q0.utime, q0.x + 5000.0, q0.y, q0.classes, q0.scores, features=q0.features)
    cfg = ProtocolConfig(prototypes=3, methods=("brs", "chance"), positive_radius=25.0)
    res = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=2), workers=1)
    assert res.n_kept == 0 and res.n_left_out == 5
    assert math.isnan(res.summary["brs"]["mean"]["metric_recall_at_1"])


def test_matches_are_the_first_frames_by_distance_then_row(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(prototypes=4, seed=2, positive_radius=0.6, query_block=4)
    got = whole_database_matches(db, q, cfg, "brs", [3, 0, 10], 5, draw=1)
    protos = draw_prototypes(np.arange(len(db)), 4, 2, 2)[1]
    d = brs_distance(
        rank_matrix(pointwise_strengths(q.scores[[3, 0, 10]], db.scores[protos])),
        rank_matrix(pointwise_strengths(db.scores, db.scores[protos])),
    )
    order = np.argsort(d, axis=1, kind="stable")[:, :5]
    np.testing.assert_array_equal(got.top_rows, order)
    np.testing.assert_array_equal(got.top_distances, np.take_along_axis(d, order, axis=1))
    metres = planar_distances(q.x[[3, 0, 10]], q.y[[3, 0, 10]], db.x, db.y)
    np.testing.assert_array_equal(got.top_positive, np.take_along_axis(metres, order, axis=1) <= 0.6)


@pytest.mark.parametrize("seed", range(6))
def test_recalls_from_the_first_frames_equal_those_of_whole_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(41, 120))
    d = np.round(rng.uniform(0, 6, size=(9, n)), 1).astype(np.float32)  # float ties, also at the 20th place
    d[0] = 1.0  # one row all tied
    pos = rng.random((9, n)) < 0.05
    _, want = metrics_for_block(d, pos, METRIC_KS)
    got = metric_recalls(d, pos)
    for k in METRIC_KS:
        np.testing.assert_allclose(got[k], want[k], atol=1e-12)


def test_equal_bytes_codes_run_once_in_the_whole_database_with_the_run_s_fits() -> None:
    from relattr_viz.localization import run_protocol

    def one(n: int, seed: int) -> DescriptorSet:
        rng = np.random.default_rng(seed)
        x = rng.uniform(0, 300, n)
        f = np.sin(x[:, None] / np.arange(1, 33)[None, :] * 3) + rng.normal(0, 0.3, (n, 32))
        scores = (f[:, :6] * 3).round().astype(np.float32)
        return DescriptorSet(
            np.arange(n, dtype=np.int64),
            x,
            np.zeros(n),
            (x // 30).astype(np.int32),
            scores,
            features=f.astype(np.float16),
        )

    db, q = one(300, 1), one(200, 2)
    methods = ("brs", "pca-sign-brs-map", "itq-brs-map", "pq-brs-map", "nn-feature", "chance")
    cfg = ProtocolConfig(trials=2, classes=4, methods=methods, positive_radius=5.0)
    res = run_protocol(db, q, cfg, workers=1)
    whole = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=2), workers=1, codes=res.codebook)
    for m in methods[1:4]:
        s = whole.summary[m]
        assert not s["per_draw"] and s["draws"] == 1 and s["bytes_per_descriptor"] == 3
        assert s["bytes_per_descriptor"] == res.summary[m]["bytes_per_descriptor"]
    # a code book of its own fits the same codes (fit on the database session)
    alone = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=2), workers=1)
    assert alone.to_dict()["summary"] == whole.to_dict()["summary"]
