"""The compact codes: sizes from the codes, determinism, Hamming and ADC against brute force and
faiss, small training sets, clear errors."""

from __future__ import annotations

import faiss
import numpy as np
import pytest

from relattr_viz.codes import (
    PQ_SUBDIM,
    EncodedSet,
    Scheme,
    code_tensors,
    codes_from_tensors,
    fit_code,
    fit_code_set,
    fit_pca,
    hamming_distances,
    pq_centroid_count,
    score_code,
)
from relattr_viz.errors import ConfigError, ModelError
from relattr_viz.packed_scan import PackedDatabase

D = 256


def features(n: int, seed: int, d: int = D) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scale = np.linspace(3.0, 0.1, d)  # a decaying spectrum, as real features have
    return (rng.standard_normal((n, d)) * scale + 0.5).astype(np.float16)


@pytest.fixture(scope="module")
def train() -> np.ndarray:
    return features(300, 0)


SIZES = [
    *((s, b) for s in ("pca-sign", "itq", "pq") for b in (1, 3, 5)),
    *((s, b) for s in ("pca-sign", "pq") for b in (27, 32)),
    # ITQ at 216 dims takes seconds on a loaded 2-core machine
    *(pytest.param("itq", b, marks=pytest.mark.slow) for b in (27, 32)),
]


@pytest.mark.parametrize(("scheme", "nbytes"), SIZES)
def test_each_code_takes_exactly_its_bytes(train: np.ndarray, scheme: str, nbytes: int) -> None:
    code = fit_code(scheme, nbytes, train)
    codes = code.encode(features(17, 1))
    assert codes.dtype == np.uint8 and codes.shape == (17, nbytes)
    enc = EncodedSet.build(code, features(9, 2), features(4, 3))
    assert enc.nbytes == nbytes
    assert code.describe()["bytes"] == nbytes and code.dims == 8 * nbytes


def test_flat_codes_take_d_and_2d_bytes(train: np.ndarray) -> None:
    for scheme, want in (("int8", D), ("float16", 2 * D)):
        enc, dist = score_code(scheme, 0, train[:50], train[50:60])
        assert enc.nbytes == want and dist.shape == (10, 50)
    with pytest.raises(ConfigError, match=f"take {D} bytes"):
        fit_code("int8", 3, train)


def test_int8_distances_are_close_to_float_l2(train: np.ndarray) -> None:
    db, q = train[:100].astype(np.float32), train[100:120].astype(np.float32)
    _, dist = score_code("int8", 0, db, q)
    exact = ((q[:, None, :] - db[None, :, :]) ** 2).sum(axis=2)
    assert np.abs(dist - exact).max() < 0.01 * exact.mean()
    assert (np.argmin(dist, axis=1) == np.argmin(exact, axis=1)).mean() >= 0.95


@pytest.mark.parametrize("scheme", ["pca-sign", "itq", "pq"])
def test_fits_are_deterministic_under_a_seed(train: np.ndarray, scheme: str) -> None:
    a, b = fit_code(scheme, 5, train, seed=3), fit_code(scheme, 5, train, seed=3)
    x = features(40, 9)
    np.testing.assert_array_equal(a.encode(x), b.encode(x))
    for field in ("rotation", "centroids"):
        va, vb = getattr(a, field), getattr(b, field)
        assert (va is None) == (vb is None)
        if va is not None:
            np.testing.assert_array_equal(va, vb)
    if scheme != "pca-sign":  # the random parts follow the seed
        other = fit_code(scheme, 5, train, seed=4)
        assert not np.array_equal(a.encode(x), other.encode(x))


def test_hamming_distances_equal_brute_force_on_unpacked_bits(train: np.ndarray) -> None:
    for scheme, nbytes in (("itq", 1), ("itq", 3), ("pca-sign", 27)):
        code = fit_code(scheme, nbytes, train)
        q, db = code.encode(features(13, 4)), code.encode(features(50, 5))
        bits_q = np.unpackbits(q, axis=1, bitorder="little").astype(np.int64)
        bits_d = np.unpackbits(db, axis=1, bitorder="little").astype(np.int64)
        brute = np.abs(bits_q[:, None, :] - bits_d[None, :, :]).sum(axis=2)
        got = hamming_distances(q, PackedDatabase.from_codes(db))
        np.testing.assert_array_equal(got, brute)
        assert got.max() <= 8 * nbytes


def test_sign_bits_are_the_signs_of_the_projections(train: np.ndarray) -> None:
    code = fit_code("pca-sign", 3, train)
    x = features(20, 6).astype(np.float32)
    assert code.basis is not None
    z = (x - code.basis.mean) @ code.basis.components[:24].T
    np.testing.assert_array_equal(np.unpackbits(code.encode(x), axis=1, bitorder="little"), z > 0)
    # PCA directions: orthonormal rows (to float16 rounding), in decreasing variance
    c = code.basis.components.astype(np.float64)
    assert np.abs(c @ c.T - np.eye(24)).max() < 2e-3
    var = ((train.astype(np.float32) - code.basis.mean) @ code.basis.components.T).var(axis=0)
    assert np.all(np.diff(var) <= 1e-3 * var[0])


def _itq_loss(z: np.ndarray, rotation: np.ndarray) -> float:
    v = z.astype(np.float64) @ rotation.astype(np.float64)
    return float(((np.where(v >= 0, 1.0, -1.0) - v) ** 2).sum())


def test_itq_rotation_is_orthonormal_and_quantizes_as_well_as_faiss_s(train: np.ndarray) -> None:
    # the rotation is fit in float64 (faiss's differs with the thread count); it must reach
    # ITQ's objective as well as faiss's own ITQMatrix does, and beat the plain PCA signs
    code = fit_code("itq", 3, train, seed=5)
    assert code.rotation is not None and code.basis is not None
    z = code.basis.project(train, 24)
    itq = faiss.ITQMatrix(24)
    itq.seed = 5
    itq.train(np.ascontiguousarray(z))
    faiss_r = faiss.vector_to_array(itq.A).reshape(24, 24).T
    ours, theirs = _itq_loss(z, code.rotation), _itq_loss(z, faiss_r)
    assert ours <= 1.01 * theirs
    assert ours < 0.98 * _itq_loss(z, np.eye(24))
    np.testing.assert_allclose(code.rotation @ code.rotation.T, np.eye(24), atol=1e-5)


def test_pq_codes_and_asymmetric_distances_equal_faiss_and_brute_force(train: np.ndarray) -> None:
    nbytes = 5
    code = fit_code("pq", nbytes, train)
    assert code.centroids is not None and code.centroids_used == 256
    x, q = features(60, 7), features(8, 8)
    codes = code.encode(x)
    zq = code.prepare_queries(q)
    zx = code.prepare_queries(x)
    # faiss's own PQ with these centroids encodes the same and makes the same tables
    pq = faiss.ProductQuantizer(nbytes * PQ_SUBDIM, nbytes, 8)
    faiss.copy_array_to_vector(code.centroids.ravel(), pq.centroids)
    assert (pq.compute_codes(zx) == codes).mean() > 0.99  # equal but for float near-ties
    tables = np.empty((8, nbytes, 256), dtype=np.float32)
    pq.compute_distance_tables(8, faiss.swig_ptr(np.ascontiguousarray(zq)), faiss.swig_ptr(tables))
    np.testing.assert_allclose(code.adc_tables(zq), tables, rtol=1e-4, atol=1e-4)
    # ADC = sum over sub-quantizers of |query sub-vector - its code's centroid|^2
    recon = np.concatenate([code.centroids[k, codes[:, k]] for k in range(nbytes)], axis=1)
    brute = ((zq[:, None, :] - recon[None, :, :]) ** 2).sum(axis=2)
    got = code.distances(zq, PackedDatabase.from_codes(codes))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, brute, rtol=1e-4, atol=1e-3)


def test_small_training_sets_keep_the_code_size(train: np.ndarray) -> None:
    small = train[:50]
    assert pq_centroid_count(50) == 32 and pq_centroid_count(300) == 256 and pq_centroid_count(2) == 2
    pq = fit_code("pq", 27, small)  # 216 dims from 50 images, 32 centroids
    desc = pq.describe()
    assert desc["centroids"] == 32 and desc["bits"] == 27 * 5 and desc["pca_rank"] == 49
    codes = pq.encode(features(30, 10))
    assert codes.shape == (30, 27) and codes.max() < 32
    sign = fit_code("pca-sign", 27, small)
    assert sign.basis is not None and sign.basis.rank == 49
    c = sign.basis.components.astype(np.float64)
    assert np.abs(c @ c.T - np.eye(216)).max() < 2e-3  # completed to an orthonormal basis
    bits = np.unpackbits(sign.encode(features(200, 11)), axis=1)
    assert bits[:, -8:].std(axis=0).min() > 0  # the completed directions still carry bits
    with pytest.raises(ConfigError, match="n >= 2"):
        fit_code("pq", 3, train[:1])


def test_clear_errors(train: np.ndarray) -> None:
    with pytest.raises(ConfigError, match="more than the 256 feature dimensions"):
        fit_code("pca-sign", 33, train)
    with pytest.raises(ConfigError, match=r"1\.\.64 bytes"):
        fit_code("itq", 0, train)
    with pytest.raises(ValueError, match="'hash'"):
        fit_code("hash", 3, train)
    bad = train.astype(np.float32)
    bad[3, 4] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        fit_code("pq", 3, bad)
    code = fit_code("pq", 3, train)
    with pytest.raises(ConfigError, match=r"\(n, 256\)"):
        code.encode(train[:, :10])


def test_a_shared_basis_gives_the_codes_of_a_basis_of_their_own(train: np.ndarray) -> None:
    basis = fit_pca(train, 216)
    x = features(30, 12)
    for scheme in ("pca-sign", "itq", "pq"):
        a = fit_code(scheme, 3, train, basis=basis)
        b = fit_code(scheme, 3, train)
        assert (a.encode(x) == b.encode(x)).mean() > 0.95, scheme  # equal up to float16 rounding


def test_code_set_round_trips_through_arrays_and_checks_them(train: np.ndarray, tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "m.safetensors"
    wanted = [(s, 3) for s in Scheme if s.uses_pca] + [(Scheme.PCA_SIGN, 27), (Scheme.PQ, 27)]
    fits = fit_code_set(train[:200], wanted, seed=1, source="test")
    arrays, meta = code_tensors(fits)
    back = codes_from_tensors(meta, arrays, path)
    x = features(25, 13)
    for key, code in fits.fits.items():
        np.testing.assert_array_equal(back.get(*key).encode(x), code.encode(x))
    assert back.train_images == 200 and back.fit == "OSR training images"
    with pytest.raises(ConfigError, match="not a 5-byte pq code"):
        back.get(Scheme.PQ, 5)
    broken = dict(arrays)
    broken["codes.pq.27.rotation"] = arrays["codes.pq.27.rotation"][:10]
    with pytest.raises(ModelError, match=r"codes.pq.27.rotation.*shape"):
        codes_from_tensors(meta, broken, path)
    del broken["codes.pq.27.rotation"]
    with pytest.raises(ModelError, match="lack tensor"):
        codes_from_tensors(meta, broken, path)
    with pytest.raises(ModelError, match="not JSON"):
        codes_from_tensors("{", arrays, path)
