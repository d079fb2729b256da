"""Rank descriptors, packing, BRS/RRS distances and packed scans."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from relattr_viz.descriptors import (
    brs_code,
    brs_distance,
    bytes_per_code,
    pack_ranks,
    pointwise_strengths,
    rank_l1_distances,
    rank_matrix,
    rrs_code,
    rrs_distance,
    rrs_strength_distance,
    strength_l1_distances,
    unpack_ranks,
)
from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_PROTOTYPES
from relattr_viz.packed_scan import PackedDatabase, nibble_l1_tables, scan_dtype, scan_packed


def _brute_ranks(s: np.ndarray) -> np.ndarray:
    out = np.zeros(s.shape, dtype=np.int64)
    for idx in np.ndindex(s.shape[:-1]):
        row = s[idx]
        for i, v in enumerate(row):
            out[(*idx, i)] = 1 + sum(1 for w in row if w > v)
    return out


def test_rank_matrix_hand_computed_with_ties() -> None:
    s = np.array([[[0.0, 0.5, -1.0, 0.5], [0.0, -2.0, -1.0, 3.0]]])
    r = rank_matrix(s)
    assert r.dtype == np.uint8
    # row 0: 0.5, 0.5 share rank 1 (competition ranking), 0 is 3rd, -1 is 4th
    np.testing.assert_array_equal(r[0, 0], [3, 1, 4, 1])
    # row 1: 3 > 0 > -1 > -2
    np.testing.assert_array_equal(r[0, 1], [2, 4, 3, 1])


def test_pointwise_strengths_shape_and_values() -> None:
    q = np.array([[1.0, 2.0]])
    p = np.array([[3.0, 0.0], [1.0, 5.0], [0.0, 2.0]])
    s = pointwise_strengths(q, p)
    assert s.shape == (1, 2, 4)
    np.testing.assert_array_equal(s[0, :, 0], [0.0, 0.0])
    np.testing.assert_array_equal(s[0, 0, 1:], [2.0, 0.0, -1.0])
    np.testing.assert_array_equal(s[0, 1, 1:], [-2.0, 3.0, 0.0])
    # attribute 0 strengths (0, 2, 0, -1): ranks 2, 1, 2, 4
    np.testing.assert_array_equal(rank_matrix(s)[0, 0], [2, 1, 2, 4])


def test_brs_rrs_small_case_by_hand() -> None:
    ra = np.array([[[1, 2, 3], [3, 1, 2]]], dtype=np.uint8)
    rb = np.array([[[3, 1, 2], [3, 2, 1]]], dtype=np.uint8)
    assert brs_distance(ra, rb)[0, 0] == 2 + 0
    assert rrs_distance(ra, rb)[0, 0] == (2 + 1 + 1) + (0 + 1 + 1)
    sa = np.array([[[0.0, 1.5, -1.0]]])
    sb = np.array([[[0.0, -0.5, 2.0]]])
    assert rrs_strength_distance(sa, sb)[0, 0] == pytest.approx(2.0 + 3.0)


def test_rrs_is_twice_brs_for_pointwise_strengths_without_ties() -> None:
    rng = np.random.default_rng(1)
    m, n = 6, 8
    protos = rng.normal(size=(n, m))
    q = rng.normal(size=(40, m))
    d = rng.normal(size=(60, m))
    rq = rank_matrix(pointwise_strengths(q, protos))
    rd = rank_matrix(pointwise_strengths(d, protos))
    np.testing.assert_array_equal(rrs_distance(rq, rd), 2 * brs_distance(rq, rd))


def test_rrs_differs_from_twice_brs_for_context_strengths() -> None:
    rng = np.random.default_rng(2)
    m, n = 6, 8
    protos = rng.normal(size=(n, m))

    def context(x: np.ndarray) -> np.ndarray:
        # a set model: the strength of p_i w.r.t. q depends on q beyond a shift
        s = pointwise_strengths(x, protos)
        s[:, :, 1:] += np.tanh(3.0 * x[:, :, None] * protos.T[None, :, :])
        return s

    q = rng.normal(size=(30, m))
    d = rng.normal(size=(50, m))
    rq, rd = rank_matrix(context(q)), rank_matrix(context(d))
    assert np.any(rrs_distance(rq, rd) != 2 * brs_distance(rq, rd))


def test_pointwise_rrs_strength_is_n_times_score_l1() -> None:
    rng = np.random.default_rng(3)
    protos = rng.normal(size=(8, 6))
    q, d = rng.normal(size=(5, 6)), rng.normal(size=(7, 6))
    got = rrs_strength_distance(pointwise_strengths(q, protos), pointwise_strengths(d, protos))
    want = 8 * np.abs(q[:, None, :] - d[None, :, :]).sum(axis=2)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_codes_have_the_paper_sizes() -> None:
    r = rank_matrix(np.random.default_rng(0).normal(size=(4, 6, 9)))
    assert brs_code(r).shape == (4, 3)
    assert rrs_code(r).shape == (4, 27)
    assert bytes_per_code(6) == 3 and bytes_per_code(54) == 27


@pytest.mark.parametrize("length", [1, 2, 5, 6, 54, 55])
def test_pack_unpack_round_trip(length: int) -> None:
    rng = np.random.default_rng(length)
    r = rng.integers(1, 17, size=(11, length)).astype(np.uint8)
    p = pack_ranks(r)
    assert p.shape == (11, (length + 1) // 2)
    np.testing.assert_array_equal(unpack_ranks(p, length), r)


def test_pack_rejects_out_of_range() -> None:
    with pytest.raises(ConfigError):
        pack_ranks(np.array([[0, 1]]))
    with pytest.raises(ConfigError):
        pack_ranks(np.array([[17]]))
    with pytest.raises(ConfigError):
        unpack_ranks(np.zeros((2, 3), dtype=np.uint8), 8)


def test_rank_matrix_rejects_bad_input() -> None:
    with pytest.raises(ConfigError):
        rank_matrix(np.array([[[0.0, np.nan]]]))
    with pytest.raises(ConfigError):
        rank_matrix(np.zeros((1, 2, MAX_PROTOTYPES + 2)))
    with pytest.raises(ConfigError):
        rank_matrix(np.zeros((2, 3)))


@pytest.mark.parametrize("nbytes_ranks", [6, 7, 54, 3])
def test_scan_packed_matches_reference(nbytes_ranks: int) -> None:
    rng = np.random.default_rng(nbytes_ranks)
    length = nbytes_ranks
    db = rng.integers(1, 10, size=(300, length)).astype(np.uint8)
    q = rng.integers(1, 10, size=(4, length)).astype(np.uint8)
    packed = PackedDatabase.from_codes(pack_ranks(db))
    assert packed.memory_bytes == 300 * bytes_per_code(length)
    got = scan_packed(pack_ranks(q), packed)
    want = np.abs(q[:, None, :].astype(int) - db[None, :, :].astype(int)).sum(axis=2)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(rank_l1_distances(q, db), want)
    np.testing.assert_array_equal(scan_packed(pack_ranks(q)[0], packed)[0], want[0])


def test_nibble_tables() -> None:
    t = nibble_l1_tables(np.array([[0x21]], dtype=np.uint8))
    assert t.shape == (1, 1, 256)
    assert t[0, 0, 0x21] == 0
    assert t[0, 0, 0x00] == 1 + 2
    assert t[0, 0, 0xF3] == 2 + 13


def test_strength_l1_matches_brute_force() -> None:
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(4, 10)), rng.normal(size=(6, 10))
    np.testing.assert_allclose(strength_l1_distances(a, b), np.abs(a[:, None] - b[None]).sum(axis=2))


strengths = hnp.arrays(
    np.float64,
    hnp.array_shapes(min_dims=3, max_dims=3, min_side=1, max_side=6).filter(lambda s: s[2] <= 16),
    elements=st.sampled_from([-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0]),
)


@settings(max_examples=60, deadline=None)
@given(strengths)
def test_rank_matrix_is_competition_ranking(s: np.ndarray) -> None:
    r = rank_matrix(s)
    np.testing.assert_array_equal(r, _brute_ranks(s))
    assert r.min() >= 1 and r.max() <= s.shape[2]
    assert np.all(r.min(axis=2) == 1)


@settings(max_examples=60, deadline=None)
@given(strengths)
def test_rank_matrix_is_permutation_equivariant(s: np.ndarray) -> None:
    perm = np.random.default_rng(s.size).permutation(s.shape[2])
    np.testing.assert_array_equal(rank_matrix(s[:, :, perm]), rank_matrix(s)[:, :, perm])


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.uint8, st.tuples(st.integers(1, 5), st.integers(1, 30)), elements=st.integers(1, 16)))
def test_pack_round_trip_property(r: np.ndarray) -> None:
    np.testing.assert_array_equal(unpack_ranks(pack_ranks(r), r.shape[1]), r)


@settings(max_examples=40, deadline=None)
@given(
    hnp.arrays(
        np.uint8,
        st.tuples(st.integers(1, 4), st.integers(1, 6), st.integers(2, 10)),
        elements=st.integers(1, 10),
    ),
)
def test_distances_are_metrics(r: np.ndarray) -> None:
    b = brs_distance(r, r)
    rr = rrs_distance(r, r)
    assert np.all(np.diag(b) == 0) and np.all(np.diag(rr) == 0)
    np.testing.assert_array_equal(b, b.T)
    np.testing.assert_array_equal(rr, rr.T)
    assert np.all(rr >= b)


@pytest.mark.parametrize("length", [1, 6, 15, 16, 17, 18, 54, 90])
def test_scan_packed_is_exact_at_the_extremes(length: int) -> None:
    """Largest possible distances (all 1 against all 16), across the uint8/uint16 boundary
    (8 bytes) and across the kernel's 8-byte groups and item tiles."""
    rng = np.random.default_rng(length)
    n = 8192 + 37  # more than one tile of items
    db = rng.integers(1, 17, size=(n, length)).astype(np.uint8)
    db[0] = 16
    db[-1] = 16
    q = rng.integers(1, 17, size=(3, length)).astype(np.uint8)
    q[0] = 1
    packed = PackedDatabase.from_codes(pack_ranks(db))
    np.testing.assert_array_equal(packed.chunk_codes(10, 20), pack_ranks(db[10:20]))
    want = np.abs(q[:, None, :].astype(int) - db[None, :, :].astype(int)).sum(axis=2)
    got = scan_packed(pack_ranks(q), packed)
    assert got.dtype == scan_dtype(bytes_per_code(length))
    assert int(want.max()) == 15 * length
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(scan_packed(pack_ranks(q[1]), packed)[0], want[1])


def test_scan_dtype_holds_the_largest_distance() -> None:
    for nbytes in range(1, 40):
        assert np.iinfo(scan_dtype(nbytes)).max >= 30 * nbytes
    assert scan_dtype(3) == np.uint8
    assert scan_dtype(27) == np.uint16


def test_scan_packed_rejects_bad_queries() -> None:
    packed = PackedDatabase.from_codes(np.zeros((5, 3), dtype=np.uint8))
    with pytest.raises(ConfigError, match="query codes"):
        scan_packed(np.zeros((2, 4), dtype=np.uint8), packed)
    assert scan_packed(np.zeros((0, 3), dtype=np.uint8), packed).shape == (0, 5)
