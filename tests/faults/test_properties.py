"""Property-based bad input for the parsers, the MCAP reader, and the rank and AP functions.

Every ``@settings`` names ``max_examples`` so that docs/reliability.md can count the inputs tried.
The parsers must return a valid object or raise the package's own error, never anything else.
"""

from __future__ import annotations

import io
import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from relattr_viz.descriptors import brs_distance, pointwise_strengths, rank_matrix, rrs_distance
from relattr_viz.errors import ConfigError, DatasetError, McapFormatError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization.metrics import (
    average_precision,
    chance_average_precision,
    metrics_for_block,
    recall_at_k,
)
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter
from relattr_viz.sources.nclt.frames import parse_u2d
from relattr_viz.sources.nclt.groundtruth import GroundTruth, parse_groundtruth

pytestmark = pytest.mark.faults

GT = Path("groundtruth_2012-08-04.csv")
U2D = Path("U2D_Cam5_1616X1232.txt")


# -- ground truth ----------------------------------------------------------------------------------


def _assert_valid(gt: GroundTruth) -> None:
    assert len(gt) >= 2
    assert np.all(np.diff(gt.utime) > 0)
    assert gt.xyz.shape == (len(gt), 3) and gt.rpy.shape == (len(gt), 3)
    assert np.all(np.isfinite(gt.xyz)) and np.all(np.isfinite(gt.rpy))
    assert gt.nonfinite_dropped + gt.duplicates_dropped + len(gt) == gt.rows_read


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_groundtruth_arbitrary_bytes(raw: bytes) -> None:
    try:
        gt = parse_groundtruth(raw, GT)
    except DatasetError as exc:
        assert str(GT) in str(exc)
        return
    _assert_valid(gt)


GOOD_FIELDS = ["0", "1", "-2.5", "3e2", "1344081600000000", "1344081600000001", "7", "nan", "inf", "-inf"]
BAD_FIELDS = ["abc", "", "1.2.3", "--1", "0x10", "1,5"]
field_text = st.one_of(st.sampled_from(GOOD_FIELDS), st.integers(0, 50).map(str))


@st.composite
def near_valid_table(draw: st.DrawFn) -> tuple[str, list[list[str]], int | None]:
    """Rows of 7 fields, some broken: (text, rows as written, index of the first broken line)."""
    n = draw(st.integers(0, 12))
    rows = [[draw(st.integers(0, 30).map(str))] + [draw(field_text) for _ in range(6)] for _ in range(n)]
    if rows and draw(st.booleans()):  # duplicate a row somewhere
        rows.insert(draw(st.integers(0, len(rows))), list(rows[draw(st.integers(0, len(rows) - 1))]))
    first_bad: int | None = None
    if rows and draw(st.integers(0, 2)) == 0:
        i = draw(st.integers(0, len(rows) - 1))
        kind = draw(st.sampled_from(["short", "long", "text", "long-short"]))
        if kind == "short":
            rows[i] = rows[i][: draw(st.integers(1, 6))]
        elif kind == "long":
            rows[i] = [*rows[i], draw(field_text)]
        elif kind == "text":
            rows[i][draw(st.integers(0, 6))] = draw(st.sampled_from(BAD_FIELDS))
        elif i + 1 < len(rows):  # 8 fields then 6: the same total as two good rows
            rows[i], rows[i + 1] = [*rows[i], rows[i + 1][0]], rows[i + 1][1:]
        else:
            rows[i] = rows[i][:6]
        first_bad = i
    sep = draw(st.sampled_from(["\n", "\r\n"]))
    text = sep.join(",".join(r) for r in rows) + draw(st.sampled_from(["", sep]))
    return text, rows, first_bad


def _well_formed(row: list[str]) -> bool:
    if len(row) != 7:
        return False
    try:
        [float(f) for f in row]
    except ValueError:
        return False
    return True


def _out_of_range(row: list[float]) -> bool:
    return any(abs(v) > 1e6 for v in row[1:4]) or any(abs(v) > 1e3 for v in row[4:])


@settings(max_examples=400, deadline=None)
@given(near_valid_table())
def test_groundtruth_near_valid_tables_match_a_reference(
    case: tuple[str, list[list[str]], int | None],
) -> None:
    text, rows, _ = case
    bad_lines = [i + 1 for i, r in enumerate(rows) if not _well_formed(r)]
    table = [[float(f) for f in r] for r in rows] if not bad_lines else []
    # finite values beyond what a pose can hold (metres, radians) are refused at their line
    far = [i + 1 for i, r in enumerate(table) if all(map(math.isfinite, r)) and _out_of_range(r)]
    try:
        gt = parse_groundtruth(text.encode(), GT)
    except DatasetError as exc:
        if bad_lines or far:
            assert exc.line == (bad_lines or far)[0], (str(exc), bad_lines, far)
        return
    assert not bad_lines, "a malformed line was accepted"
    assert not far, "a value out of range was accepted"
    _assert_valid(gt)
    # reference: finite rows, stable-sorted by integer time, first of each time kept
    finite = [r for r in table if all(math.isfinite(v) for v in r)]
    finite.sort(key=lambda r: int(r[0]))
    kept: dict[int, list[float]] = {}
    for r in finite:
        kept.setdefault(int(r[0]), r)
    assert list(gt.utime) == sorted(kept)
    np.testing.assert_array_equal(gt.xyz, np.array([kept[u][1:4] for u in sorted(kept)]))


# -- U2D maps --------------------------------------------------------------------------------------


def _u2d(width: int, height: int) -> list[str]:
    return [f"{r} {c} {r + 0.5} {c - 0.25}" for r in range(height) for c in range(width)]


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet=st.sampled_from("0123456789 .,-\nxXe+naif"), max_size=200))
def test_u2d_arbitrary_text(text: str) -> None:
    try:
        m = parse_u2d(text, U2D)
    except DatasetError as exc:
        assert str(U2D) in str(exc)
        return
    assert m.map1.shape == (m.height, m.width, 2) and m.map2.shape == (m.height, m.width)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 6),
    st.integers(1, 6),
    st.sampled_from(["none", "drop", "duplicate", "swap-header", "noise", "nan", "fraction", "shuffle"]),
    st.randoms(use_true_random=False),
)
def test_u2d_near_valid_maps(width: int, height: int, edit: str, rnd: object) -> None:
    import random

    assert isinstance(rnd, random.Random)
    lines = _u2d(width, height)
    header = f"{width},{height}"
    valid = True
    i = rnd.randrange(len(lines))
    if edit == "drop":
        del lines[i]
        valid = False
    elif edit == "duplicate":
        lines.insert(rnd.randrange(len(lines) + 1), lines[i])
        valid = False
    elif edit == "swap-header":
        header = f"{height}X{width}"  # the header's order is accepted either way
    elif edit == "noise":
        lines[i] = lines[i] + " 7"
        valid = False
    elif edit == "nan":
        f = lines[i].split()
        f[rnd.randrange(4)] = "nan"
        lines[i] = " ".join(f)
        valid = False
    elif edit == "fraction":
        f = lines[i].split()
        f[rnd.randrange(2)] += ".5"
        lines[i] = " ".join(f)
        valid = False
    elif edit == "shuffle":
        rnd.shuffle(lines)  # any line order is fine: each line says which pixel it is
    text = header + "\n" + "\n".join(lines) + "\n"
    try:
        m = parse_u2d(text, U2D)
    except DatasetError:
        assert not valid, "a valid map was refused"
        return
    assert valid, f"an invalid map ({edit}) was accepted"
    assert (m.width, m.height) == (width, height)


# -- MCAP reader -----------------------------------------------------------------------------------


def _small_mcap() -> bytes:
    buf = io.BytesIO()
    info = DescriptorChannelInfo("m", "ab" * 32, "gist", 4, ("a", "b"), ("c",))
    w = SessionWriter(stream=buf, grid=PlaceGrid(), camera=5, metadata={"session": "s"}, descriptors=info)
    jpeg = cv2.imencode(".jpg", np.full((8, 8, 3), 90, np.uint8))[1].tobytes()
    for i in range(4):
        w.add(
            FrameRecord(
                utime=1_000 + i,
                jpeg=jpeg,
                xyz=np.array([1.0, 2.0 + i, 3.0]),
                quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
                class_id=3,
                scores=np.arange(2, dtype=np.float32),
                absolute=np.ones(1, np.float32),
                feature=np.arange(4, dtype=np.float16),
            )
        )
    w.finish()
    return buf.getvalue()


SMALL = _small_mcap()


@pytest.fixture(scope="module")
def mcap_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("prop-mcap") / "f.mcap"


def _read_all(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        reader = SessionReader(path)
    except McapFormatError as exc:
        assert str(path) in str(exc)
        return
    with reader:
        for call in (reader.frames, reader.descriptors, lambda: list(reader.images())):
            try:
                call()
            except McapFormatError as exc:
                assert str(path) in str(exc)


def test_the_small_mcap_is_valid(mcap_path: Path) -> None:
    mcap_path.write_bytes(SMALL)
    with SessionReader(mcap_path) as r:
        assert len(r.frames()) == 4 and r.descriptors().features.shape == (4, 4)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.binary(max_size=300), st.binary(max_size=300).map(lambda b: b"\x89MCAP0\r\n" + b)))
def test_reader_arbitrary_bytes(mcap_path: Path, data: bytes) -> None:
    _read_all(mcap_path, data)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, len(SMALL) - 1))
def test_reader_truncations(mcap_path: Path, cut: int) -> None:
    mcap_path.write_bytes(SMALL[:cut])
    with pytest.raises(McapFormatError):
        SessionReader(mcap_path)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, len(SMALL) - 1), st.integers(1, 255)), min_size=1, max_size=4))
def test_reader_byte_flips(mcap_path: Path, flips: list[tuple[int, int]]) -> None:
    data = bytearray(SMALL)
    for pos, mask in flips:
        data[pos] ^= mask
    _read_all(mcap_path, bytes(data))


# -- ranks and AP ----------------------------------------------------------------------------------

tied_strengths = hnp.arrays(
    np.float64,
    st.tuples(st.integers(1, 4), st.integers(1, 6), st.integers(1, 16)),
    elements=st.sampled_from([-3.0, -1.0, -0.25, 0.0, 0.5, 2.0, 1e6]),
)

MONOTONE = {
    "affine": lambda s: 3.0 * s + 7.0,
    "cube": lambda s: s**3,
    "tanh": lambda s: np.tanh(s / 1e6) * 1e6,  # keeps ties, stays strictly increasing in float64
    "arctan": np.arctan,
}


@settings(max_examples=150, deadline=None)
@given(tied_strengths, st.sampled_from(sorted(MONOTONE)))
def test_rank_matrix_invariant_under_monotone_transforms(s: np.ndarray, name: str) -> None:
    r = rank_matrix(s)
    t = MONOTONE[name](s)
    if np.array_equal(t[..., None] > t[..., None, :], s[..., None] > s[..., None, :]):  # no float collapse
        np.testing.assert_array_equal(rank_matrix(t), r)
    np.testing.assert_array_equal(rank_matrix(s.astype(np.float32)), r)
    # reversing the order: rank becomes 1 + #entries strictly smaller
    rev = rank_matrix(-s)
    np.testing.assert_array_equal(rev, 1 + (s[..., None, :] < s[..., :, None]).sum(axis=-1))
    assert r.min() >= 1 and r.max() <= s.shape[2]


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(1, 6)), elements=st.integers(-3, 3)),
    hnp.arrays(np.float64, st.tuples(st.integers(1, 8), st.just(6)), elements=st.integers(-3, 3)),
    st.floats(0.1, 10.0),
    st.floats(-5.0, 5.0),
)
def test_brs_rrs_invariant_under_score_scaling(q: np.ndarray, p: np.ndarray, a: float, b: float) -> None:
    q = q[:, :6] if q.shape[1] >= 6 else np.pad(q, ((0, 0), (0, 6 - q.shape[1])))
    r0 = rank_matrix(pointwise_strengths(q, p))
    r1 = rank_matrix(pointwise_strengths(np.round(a * q + b, 9), np.round(a * p + b, 9)))
    if np.array_equal(r0, r1):  # rounding kept every tie and order
        np.testing.assert_array_equal(brs_distance(r0, r0), brs_distance(r1, r1))
        np.testing.assert_array_equal(rrs_distance(r0, r0), rrs_distance(r1, r1))
    with pytest.raises(ConfigError):
        rank_matrix(np.where(np.ones_like(pointwise_strengths(q, p), bool), np.nan, 0.0))


@st.composite
def ranking(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(1, 30))
    d = np.array(draw(st.lists(st.integers(0, draw(st.integers(0, 6))), min_size=n, max_size=n)))
    rel = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    return d, rel


@settings(max_examples=200, deadline=None)
@given(ranking(), st.sampled_from(["exp", "affine", "float-sort-path", "sqrt"]))
def test_ap_bounds_and_monotone_invariance_with_random_ties(
    case: tuple[np.ndarray, np.ndarray], how: str
) -> None:
    d, rel = case
    ap = average_precision(d[None], rel[None])[0]
    n, r = d.size, int(rel.sum())
    if r == 0:
        assert math.isnan(ap)
        return
    worst = sum(i / (n - r + i) for i in range(1, r + 1)) / r  # every relevant item last
    assert worst - 1e-12 <= ap <= 1.0 + 1e-12
    t = {
        "exp": lambda x: np.exp(x.astype(np.float64)),
        "affine": lambda x: 5 * x + 3,
        "float-sort-path": lambda x: x * 100_000,  # beyond the bincount range: the sorting path
        "sqrt": lambda x: np.sqrt(x.astype(np.float64)),
    }[how](d)
    assert average_precision(t[None], rel[None])[0] == pytest.approx(ap, abs=1e-12)
    ks = [recall_at_k(d[None], rel[None], k)[0] for k in range(1, n + 1)]
    assert all(0.0 <= x <= 1.0 for x in ks) and all(b >= a - 1e-12 for a, b in itertools.pairwise(ks))
    assert ks[-1] == pytest.approx(1.0)
    chance = chance_average_precision(r, n)[()]
    assert average_precision(np.zeros((1, n)), rel[None])[0] == pytest.approx(chance, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(ranking(), min_size=1, max_size=5).filter(lambda cs: len({c[0].size for c in cs}) == 1))
def test_block_metrics_equal_one_query_at_a_time(cases: list[tuple[np.ndarray, np.ndarray]]) -> None:
    d = np.stack([c[0] for c in cases])
    rel = np.stack([c[1] for c in cases])
    ap_block, recalls = metrics_for_block(d, rel, (1, 5))
    for i in range(len(cases)):
        one = average_precision(d[i : i + 1], rel[i : i + 1])[0]
        got = float(ap_block[i])
        assert (math.isnan(one) and math.isnan(got)) or got == pytest.approx(one, abs=1e-12)
        for k in (1, 5):
            assert float(recalls[k][i]) == pytest.approx(
                recall_at_k(d[i : i + 1], rel[i : i + 1], k)[0], nan_ok=True
            )
