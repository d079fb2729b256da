"""The paper's protocol on small generated descriptor sets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from relattr_viz.descriptors import pointwise_strengths
from relattr_viz.errors import ConfigError, DatasetError, ModelError
from relattr_viz.limits import available_cores
from relattr_viz.localization import (
    DEFAULT_METHODS,
    PAPER_METHODS,
    DescriptorSet,
    ProtocolConfig,
    explain_trial,
    run_protocol,
    sample_trials,
)
from relattr_viz.localization.metrics import average_precision
from relattr_viz.localization.results import METRIC_KEYS
from tests.helpers.protocol_sets import D, M, context, make_set

SUMMARY_KEYS = {
    "map_mean",
    "map_std",
    "chance_mean",
    "recall_at_1",
    "recall_at_5",
    "bytes_per_descriptor",
    *METRIC_KEYS,
}


@pytest.fixture(scope="module")
def sets() -> tuple[DescriptorSet, DescriptorSet]:
    cells = list(range(12))
    db = make_set(240, [*cells, -1], seed=1)
    q = make_set(200, [*cells[:10], 50, -1], seed=2)  # cells 10, 11 have no query; 50 no database
    return db, q


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"prototypes": 16}, "4-bit"),
        ({"prototypes": 0}, "prototypes"),
        ({"classes": 0}, "classes"),
        ({"trials": 0}, "trials"),
        ({"top_k": 0}, "top_k"),
        ({"query_block": 0}, "query_block"),
        ({"seed": -1}, "seed"),
        ({"methods": ()}, "methods"),
        ({"methods": ("brs", "nope")}, "nope"),
        ({"methods": ("brs", "brs")}, "twice"),
    ],
)
def test_config_errors(kwargs: dict[str, object], word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        ProtocolConfig(**kwargs)  # type: ignore[arg-type]


def test_config_to_dict_round_trips_through_json() -> None:
    d = ProtocolConfig(trials=3).to_dict()
    assert json.loads(json.dumps(d))["trials"] == 3
    assert d["methods"] == list(DEFAULT_METHODS)


def test_too_few_cells_says_how_many(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    with pytest.raises(ConfigError, match="only 10 cells"):
        sample_trials(db, q, ProtocolConfig(classes=11))


def test_sampler_is_reproducible_and_never_samples_an_empty_cell(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=30, seed=5)
    a = sample_trials(db, q, cfg)
    b = sample_trials(db, q, cfg)
    assert a == b
    assert a != sample_trials(db, q, ProtocolConfig(trials=30, seed=6))
    ok = set(range(10))
    for t in a:
        assert len(set(t.cells)) == 8 and set(t.cells) <= ok
        # one prototype per sampled cell, drawn from that cell's database images
        assert [int(db.classes[p]) for p in t.prototypes] == list(t.cells)


def test_round_robin_prototypes(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    for t in sample_trials(db, q, ProtocolConfig(trials=5, classes=4, prototypes=10)):
        assert [int(db.classes[p]) for p in t.prototypes] == [t.cells[i % 4] for i in range(10)]
        assert len(set(t.prototypes)) == 10
    for t in sample_trials(db, q, ProtocolConfig(trials=5, classes=8, prototypes=3)):
        assert [int(db.classes[p]) for p in t.prototypes] == list(t.cells[:3])


def test_cell_without_enough_prototypes() -> None:
    db = make_set(10, [0, 1], seed=3)
    q = make_set(10, [0, 1], seed=4)
    with pytest.raises(ConfigError, match="too few"):
        sample_trials(db, q, ProtocolConfig(trials=1, classes=2, prototypes=15))


def test_run_protocol_results(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    seen: list[tuple[int, int]] = []
    cfg = ProtocolConfig(trials=4, seed=1, methods=PAPER_METHODS)
    res = run_protocol(db, q, cfg, progress=lambda i, n: seen.append((i, n)))
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    d = json.loads(json.dumps(res.to_dict()))
    assert d["protocol"]["seed"] == 1
    assert len(d["trials"]) == 4
    assert set(d["summary"]) == set(PAPER_METHODS)
    for v in d["summary"].values():
        assert set(v) == SUMMARY_KEYS
    s = res.summary
    assert s["brs"]["bytes_per_descriptor"] == 3 and s["rrs"]["bytes_per_descriptor"] == 27
    assert s["abs-brs"]["bytes_per_descriptor"] == 3 and s["abs-rrs"]["bytes_per_descriptor"] == 23
    assert s["nn-feature"]["bytes_per_descriptor"] == 2 * D
    assert s["rrs-strength"]["bytes_per_descriptor"] == 4 * M * 8
    # without a context-aware ranker the relative methods are the pointwise ones
    assert s["brs"] == s["brs-pointwise"] and s["rrs"] == s["rrs-pointwise"]
    assert s["chance"]["map_mean"] == pytest.approx(s["chance"]["chance_mean"])
    assert s["nn-feature"]["map_mean"] > s["chance"]["map_mean"] + 0.3
    assert res.dropped_database == int((db.classes < 0).sum()) > 0
    assert res.dropped_queries == int((q.classes < 0).sum()) > 0
    for t in res.trials:
        assert t.n_database == int(np.isin(db.classes, t.cells).sum())
        for m in t.metrics.values():
            assert 0.0 <= m.map <= 1.0 and 0.0 <= m.recall_at_1 <= m.recall_at_5 <= 1.0


def test_same_trials_for_every_method_and_block_size_invariance(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    a = run_protocol(db, q, ProtocolConfig(trials=2, methods=("brs", "nn-feature"), query_block=7))
    b = run_protocol(db, q, ProtocolConfig(trials=2, methods=("nn-feature", "brs"), query_block=500))
    assert [t.cells for t in a.trials] == [t.cells for t in b.trials]
    for m in ("brs", "nn-feature"):
        assert a.summary[m]["map_mean"] == pytest.approx(b.summary[m]["map_mean"], abs=1e-12)


def test_results_do_not_depend_on_the_number_of_workers(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=6, methods=PAPER_METHODS)
    seen: list[tuple[int, int]] = []
    one = run_protocol(db, q, cfg, context_strengths=context, workers=1)
    many = min(3, available_cores())  # workers are capped at the cores (2 on the reference machine)
    three = run_protocol(
        db, q, cfg, context_strengths=context, workers=many, progress=lambda d, t: seen.append((d, t))
    )
    assert one.to_dict() == three.to_dict()  # every trial, bit for bit, in trial order
    assert seen == [(i, 6) for i in range(1, 7)]
    for bad in (0, available_cores() + 1):
        with pytest.raises(ConfigError, match="workers must be between 1 and"):
            run_protocol(db, q, cfg, workers=bad)


def test_a_failing_trial_fails_the_run_with_its_error(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    calls: list[int] = []

    def flaky(qf: np.ndarray, pf: np.ndarray) -> np.ndarray:
        calls.append(1)
        if len(calls) > 3:
            raise ModelError("ranker failed")
        return context(qf, pf)

    with pytest.raises(ModelError, match="ranker failed"):
        run_protocol(db, q, ProtocolConfig(trials=8, methods=("brs",)), context_strengths=flaky, workers=2)


def test_context_strengths_are_used(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=3, methods=("brs", "rrs", "rrs-strength", "brs-pointwise", "rrs-pointwise"))
    res = run_protocol(db, q, cfg, context_strengths=context)
    assert res.context_aware
    s = res.summary
    assert s["brs"]["map_mean"] != s["brs-pointwise"]["map_mean"]
    assert s["brs"]["map_mean"] != s["rrs"]["map_mean"]


def test_context_strengths_wrong_shape(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    with pytest.raises(ModelError, match="shape"):
        run_protocol(
            db,
            q,
            ProtocolConfig(trials=1, methods=("brs",)),
            context_strengths=lambda a, b: np.zeros((a.shape[0], M, 3)),
        )


def test_missing_arrays_for_methods(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    bare = DescriptorSet(utime=q.utime, x=q.x, y=q.y, classes=q.classes, scores=q.scores)
    with pytest.raises(ConfigError, match="absolute"):
        run_protocol(db, bare, ProtocolConfig(trials=1, methods=("abs-brs",)))
    with pytest.raises(ConfigError, match="features"):
        run_protocol(db, bare, ProtocolConfig(trials=1, methods=("nn-feature",)))
    res = run_protocol(db, bare, ProtocolConfig(trials=1, methods=("brs", "chance")))
    assert set(res.summary) == {"brs", "chance"}


def test_descriptor_set_shape_errors() -> None:
    with pytest.raises(DatasetError, match="scores"):
        DescriptorSet(
            utime=np.zeros(3, np.int64),
            x=np.zeros(3),
            y=np.zeros(3),
            classes=np.zeros(3, np.int32),
            scores=np.zeros((4, 6), np.float32),
        )
    with pytest.raises(DatasetError, match="utime"):
        DescriptorSet(
            utime=np.zeros(2, np.int64),
            x=np.zeros(3),
            y=np.zeros(3),
            classes=np.zeros(3, np.int32),
            scores=np.zeros((3, 6), np.float32),
        )


@pytest.mark.parametrize("method", ["brs", "rrs", "rrs-strength", "abs-rrs", "nn-feature"])
def test_explain_trial_matches_run(sets: tuple[DescriptorSet, DescriptorSet], method: str) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=3, seed=2, methods=(method,))
    res = run_protocol(db, q, cfg)
    det = explain_trial(db, q, cfg, 2, method, 4)
    assert det.cells == res.trials[2].cells and det.prototypes == res.trials[2].prototypes
    assert len(det.queries) == res.trials[2].n_queries
    aps = [qd.average_precision for qd in det.queries]
    assert float(np.mean(aps)) == pytest.approx(res.trials[2].metrics[method].map, abs=1e-12)
    for qd in det.queries:
        assert qd.query_class == int(q.classes[qd.query_index])
        assert qd.top_indices.shape == (4,)
        np.testing.assert_array_equal(qd.top_correct, db.classes[qd.top_indices] == qd.query_class)
        assert np.all(np.diff(qd.top_distances) >= 0)
        assert qd.rank_matrix.shape[1] == 9


def test_explain_trial_errors(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=2)
    with pytest.raises(ConfigError):
        explain_trial(db, q, cfg, 2, "brs", 5)
    with pytest.raises(ConfigError):
        explain_trial(db, q, cfg, 0, "chance", 5)
    with pytest.raises(ConfigError):
        explain_trial(db, q, cfg, 0, "nope", 5)


def test_trial_ap_equals_direct_computation(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    """brs-pointwise on one trial, recomputed from scratch with the descriptor functions."""
    from relattr_viz.descriptors import brs_distance, rank_matrix

    db, q = sets
    cfg = ProtocolConfig(trials=1, seed=9, methods=("brs-pointwise",))
    res = run_protocol(db, q, cfg)
    t = res.trials[0]
    di = np.nonzero(np.isin(db.classes, t.cells))[0]
    qi = np.nonzero(np.isin(q.classes, t.cells))[0]
    protos = db.scores[list(t.prototypes)].astype(np.float64)
    rd = rank_matrix(pointwise_strengths(db.scores[di].astype(np.float64), protos))
    rq = rank_matrix(pointwise_strengths(q.scores[qi].astype(np.float64), protos))
    ap = average_precision(brs_distance(rq, rd), q.classes[qi][:, None] == db.classes[di][None, :])
    assert float(ap.mean()) == pytest.approx(t.metrics["brs-pointwise"].map, abs=1e-12)


def test_context_strengths_nan_and_boundary(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=1, methods=("rrs-strength", "rrs"))
    with pytest.raises(ModelError, match="NaN"):
        run_protocol(db, q, cfg, context_strengths=lambda a, b: np.full((a.shape[0], M, 9), np.nan))

    def shifted(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return context(a, b) + 5.0  # column 0 no longer 0: made relative to the query again

    plain = run_protocol(db, q, cfg, context_strengths=context)
    moved = run_protocol(db, q, cfg, context_strengths=shifted)
    for m in cfg.methods:
        assert moved.summary[m]["map_mean"] == pytest.approx(plain.summary[m]["map_mean"], abs=1e-9)


def test_the_default_methods_leave_out_the_osr_codes_they_have_no_fits_for() -> None:
    from tests.helpers.code_sets import make_set as make_code_set  # 256-D: room for a 27-byte PQ

    db, q = make_code_set(160, 10, 1), make_code_set(120, 10, 2)
    res = run_protocol(db, q, ProtocolConfig(trials=2, seed=1), workers=1)  # no code fits given
    assert set(res.left_out) == {"pq-brs-osr", "pq-rrs-osr"}
    assert "no 3-byte pq fit of OSR images" in res.left_out["pq-brs-osr"]
    assert "no 27-byte pq fit" in res.left_out["pq-rrs-osr"]
    assert res.config.methods == tuple(m for m in DEFAULT_METHODS if not m.endswith("-osr"))
    assert list(res.summary) == list(res.config.methods)  # the map fits beside brs and rrs ran
    assert res.summary["pq-brs-map"]["bytes_per_descriptor"] == 3
    assert res.to_dict()["left_out"] == res.left_out
    with pytest.raises(ConfigError, match="OSR"):  # a method named is never left out
        run_protocol(db, q, ProtocolConfig(trials=2, methods=("brs", "pq-brs-osr")), workers=1)
