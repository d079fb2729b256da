"""Side information per method: a code's fit and BRS/RRS's prototypes and model, in bytes, the
bytes per image with them spread over the database, and the flag of a map fit that can index it."""

from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.codes import Scheme, fit_code, fit_code_set, side_bytes
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.side_info import map_fit_flag, side_information
from tests.helpers.code_sets import D, M, make_set

METHODS = (
    "brs",
    "rrs",
    "abs-brs",
    "pq-brs-map",
    "pq-rrs-map",
    "pq-brs-osr",
    "pca-sign-rrs-map",
    "nn-feature",
    "chance",
)
MODEL = {"norm": 100, "rankers": 1_000, "absolute": 500, "context": 0, "backbone": 7_000}
N = 8


@pytest.fixture(scope="module")
def side() -> dict[str, dict[str, object]]:
    db, q = make_set(160, 10, 1, absolute=True), make_set(40, 10, 2, absolute=True)
    osr = fit_code_set(make_set(300, 10, 3).features, [(Scheme.PQ, 3)], seed=0)
    book = CodeBook(db, q, N, seed=0, osr=osr, methods=METHODS)
    code_bytes = {"brs": 3, "rrs": 27, "abs-brs": 4, "nn-feature": 2 * D, "chance": 0}
    codes = [m for m in METHODS if method_spec(m).code is not None]
    code_bytes.update({m: book.encoded(method_spec(m)).nbytes for m in codes})
    return side_information(METHODS, db, book, code_bytes, context_aware=False, model=MODEL)


def test_pq_side_information_is_its_mean_basis_rotation_and_trained_centroids() -> None:
    train = make_set(300, 10, 3).features
    code = fit_code(Scheme.PQ, 3, train, seed=0)
    assert code.centroids_used == 256
    parts = side_bytes(code)
    assert parts == {
        "pca_mean": 4 * D,
        "pca_components": 2 * 24 * D,  # 24 directions of float16
        "rotation": 4 * 24 * 24,
        "centroids": 4 * 3 * 256 * 8,
    }
    assert side_bytes(fit_code(Scheme.PCA_SIGN, 3, train)) == {
        "pca_mean": 4 * D,
        "pca_components": 2 * 24 * D,
    }
    assert side_bytes(fit_code(Scheme.FLOAT16, 0, train)) == {}
    assert side_bytes(fit_code(Scheme.SQ8, 0, train)) == {"sq_ranges": 4 * 2 * D}


def test_bytes_per_image_spreads_the_side_information_over_the_database(
    side: dict[str, dict[str, object]],
) -> None:
    for s in side.values():
        assert s["database_frames"] == 160
        assert s["side_bytes"] == sum(s["side"].values())  # type: ignore[attr-defined]
        assert s["bytes_per_image"] == pytest.approx(s["code_bytes"] + s["side_bytes"] / 160)  # type: ignore[operator]
    # BRS and RRS hold N prototypes' M scores and the rankers over the normalised features
    assert side["brs"]["side"] == {"prototypes": 4 * N * M, "model": 100 + 1_000}
    assert side["rrs"]["side"] == side["brs"]["side"] and side["rrs"]["code_bytes"] == 27
    assert side["abs-brs"]["side"] == {"prototypes": 4 * N * 8, "model": 100 + 500}  # 8 absolute attributes
    assert side["nn-feature"]["side_bytes"] == 0 and side["chance"]["side_bytes"] == 0
    assert side["nn-feature"]["bytes_per_image"] == 2 * D
    # the backbone every method shares is listed apart, never counted
    assert side["brs"]["shared"] == side["pq-brs-osr"]["shared"] == {"backbone": 7_000}
    assert side["chance"]["shared"] == {}


def test_map_fits_are_transductive_and_flagged_where_the_database_is_smaller_than_the_codebook(
    side: dict[str, dict[str, object]],
) -> None:
    assert side["pq-brs-map"]["transductive"] and not side["pq-brs-osr"]["transductive"]
    assert not side["brs"]["transductive"]
    # 160 frames: PQ fits 128 centroids a sub-quantizer; 3 x 128 = 384 > 160, 27 x 128 more so
    for m in ("pq-brs-map", "pq-rrs-map"):
        assert "can index the database itself" in str(side[m]["flag"]), m
    assert "160 frames" in str(side["pq-brs-map"]["flag"]) and "3 x 128" in str(side["pq-brs-map"]["flag"])
    assert "216 principal directions" in str(side["pca-sign-rrs-map"]["flag"])  # 216 > 160 frames
    assert side["pq-brs-osr"]["flag"] is None  # fit on disjoint data: never flagged
    assert side["brs"]["flag"] is None


def test_the_flag_follows_the_frame_count() -> None:
    x = np.asarray(make_set(600, 10, 5).features, dtype=np.float32)
    code = fit_code(Scheme.PQ, 2, x, seed=0)  # 2 sub-quantizers x 256 centroids
    assert map_fit_flag(code, 511) is not None
    assert map_fit_flag(code, 512) is None
    sign = fit_code(Scheme.PCA_SIGN, 3, x)  # 24 directions
    assert map_fit_flag(sign, 24) is not None and map_fit_flag(sign, 25) is None
