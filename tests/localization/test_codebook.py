"""The equal-bytes methods on the protocol's trials: sizes derived from M and N, fits made once
per run, the OSR fits from the caller, the results' ``codes`` section, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from relattr_viz.codes import Scheme, fit_code_set
from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig, explain_trial, run_protocol
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.methods import CODE_METHODS, METHODS
from tests.helpers.code_sets import D, make_set

FAST = (  # every scheme and fit at both sizes, but ITQ at 27 bytes (slow in faiss; its own test)
    "pca-sign-brs-map",
    "itq-brs-map",
    "pq-brs-map",
    "pca-sign-rrs-map",
    "pq-rrs-map",
    "pca-sign-brs-osr",
    "itq-brs-osr",
    "pq-brs-osr",
    "pq-rrs-osr",
    "nn-feature-int8",
    "nn-feature",
    "brs",
    "rrs",
    "chance",
)


@pytest.fixture(scope="module")
def sets() -> tuple[DescriptorSet, DescriptorSet]:
    return make_set(160, 10, 1), make_set(120, 10, 2)


@pytest.fixture(scope="module")
def osr() -> object:
    train = make_set(300, 10, 3).features
    wanted = [(s, b) for s in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ) for b in (3,)] + [(Scheme.PQ, 27)]
    return fit_code_set(train, wanted, seed=0, source="synthetic")


def test_code_methods_run_on_the_same_trials(sets: tuple[DescriptorSet, DescriptorSet], osr: object) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=4, classes=4, prototypes=8, seed=2, methods=FAST)
    res = run_protocol(db, q, cfg, code_fits=osr, workers=1)  # type: ignore[arg-type]
    s = res.summary
    for m in FAST:
        if METHODS[m].code is not None and METHODS[m].code.size == "brs":  # type: ignore[union-attr]
            assert s[m]["bytes_per_descriptor"] == s["brs"]["bytes_per_descriptor"] == 3
        elif METHODS[m].code is not None and METHODS[m].code.size == "rrs":  # type: ignore[union-attr]
            assert s[m]["bytes_per_descriptor"] == s["rrs"]["bytes_per_descriptor"] == 27
    assert s["nn-feature-int8"]["bytes_per_descriptor"] == D
    # well-separated classes: every code localizes far above chance, and they are not all equal
    for m in FAST:
        if m != "chance":
            assert s[m]["map_mean"] > s["chance"]["map_mean"] + 0.1, m
    assert len({round(s[m]["map_mean"], 9) for m in FAST if METHODS[m].code is not None}) > 3
    d = json.loads(json.dumps(res.to_dict()))
    codes = d["codes"]
    assert set(codes) == {m for m in FAST if m in CODE_METHODS}
    assert codes["pq-rrs-map"] == {
        **codes["pq-rrs-map"],
        "scheme": "pq",
        "bytes": 27,
        "bits": 27 * 7,  # 160 database images: 128 centroids per sub-quantizer
        "centroids": 128,
        "fit": "database session",
        "train_images": 160,
        "size_of": "rrs",
    }
    assert codes["pq-rrs-osr"]["fit"] == "OSR training images" and codes["pq-rrs-osr"]["centroids"] == 256
    assert codes["itq-brs-osr"]["train_images"] == 300
    assert codes["nn-feature-int8"]["scheme"] == "int8" and codes["nn-feature-int8"]["bytes"] == D


def test_sizes_follow_m_and_n(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=1, classes=3, prototypes=3, methods=("pca-sign-rrs-map", "rrs"))
    res = run_protocol(db, q, cfg)
    assert (
        res.summary["pca-sign-rrs-map"]["bytes_per_descriptor"]
        == 12
        == res.summary["rrs"]["bytes_per_descriptor"]
    )


def test_map_fits_are_made_once_per_run(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    book = CodeBook(db, q, prototypes=8, seed=0, methods=("pq-brs-map", "pca-sign-rrs-map"))
    a = book.encoded(METHODS["pq-brs-map"])
    assert book.encoded(METHODS["pq-brs-map"]) is a
    b = book.encoded(METHODS["pca-sign-rrs-map"])
    assert a.code.basis is b.code.basis  # one PCA for the run's map codes
    assert a.codes.shape == (len(db), 3) and b.codes.shape == (len(db), 27)


def test_explain_trial_matches_the_run_and_reuses_its_codes(
    sets: tuple[DescriptorSet, DescriptorSet],
) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=2, classes=4, seed=1, methods=("pq-brs-map", "itq-brs-map"))
    res = run_protocol(db, q, cfg)
    for method in cfg.methods:
        for fits in (None, res.codebook):
            det = explain_trial(db, q, cfg, 1, method, 3, code_fits=fits)
            ap = float(np.mean([x.average_precision for x in det.queries]))
            assert ap == pytest.approx(res.trials[1].metrics[method].map, abs=1e-12)


def test_osr_methods_without_fits_fail_before_any_trial(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    cfg = ProtocolConfig(trials=2, methods=("brs", "pq-brs-osr"))
    with pytest.raises(ConfigError, match="pq-brs-osr needs code fits of the OSR training images"):
        run_protocol(db, q, cfg)
    few = fit_code_set(db.features, [(Scheme.PQ, 3)], source="x")
    with pytest.raises(ConfigError, match="not a 27-byte pq code"):
        run_protocol(db, q, ProtocolConfig(trials=1, methods=("pq-rrs-osr",)), code_fits=few)


def test_codes_need_features(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    db, q = sets
    bare = DescriptorSet(utime=q.utime, x=q.x, y=q.y, classes=q.classes, scores=q.scores)
    with pytest.raises(ConfigError, match="pca-sign-brs-map needs features"):
        run_protocol(db, bare, ProtocolConfig(trials=1, methods=("pca-sign-brs-map",)))
