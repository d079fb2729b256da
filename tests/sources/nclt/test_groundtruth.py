from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relattr_viz.errors import DatasetError
from relattr_viz.sources.nclt.groundtruth import (
    PoseStatus,
    euler_to_quaternion,
    load_groundtruth,
    parse_groundtruth,
)


def _rot(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quaternion_matches_rz_ry_rx() -> None:
    r, p, y = 0.1, -0.2, 2.5
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    q = euler_to_quaternion([r, p, y])
    np.testing.assert_allclose(_rot(q), rz @ ry @ rx, atol=1e-12)


def test_interpolation_linear_position_and_slerp(tmp_path: Path) -> None:
    csv = tmp_path / "gt.csv"
    csv.write_text(
        "1000,nan,nan,nan,nan,nan,nan\n"
        "2000000,0.0,0.0,0.0,0.0,0.0,0.0\n"
        "3000000,10.0,-4.0,2.0,0.0,0.0,1.0\n"
        "9000000,10.0,-4.0,2.0,0.0,0.0,1.0\n"
    )
    gt = load_groundtruth(csv)
    assert len(gt) == 3 and gt.nonfinite_dropped == 1
    look = gt.lookup([2_250_000, 1_000_000, 5_000_000, 3_000_000, 2_000_000], max_gap_us=2_000_000)
    assert list(look.status) == [PoseStatus.OK, PoseStatus.OUTSIDE_SPAN, PoseStatus.GAP, 0, 0]
    np.testing.assert_allclose(look.xyz[0], [2.5, -1.0, 0.5])
    # slerp a quarter of the way from yaw 0 to yaw 1 is yaw 0.25
    np.testing.assert_allclose(look.quat_xyzw[0], euler_to_quaternion([0, 0, 0.25]), atol=1e-12)
    np.testing.assert_allclose(look.xyz[3], [10.0, -4.0, 2.0])
    np.testing.assert_allclose(look.xyz[4], [0.0, 0.0, 0.0])
    assert np.all(np.isnan(look.xyz[1]))


def test_duplicates_dropped_and_order_restored(tmp_path: Path) -> None:
    raw = b"3,1,1,1,0,0,0\n1,0,0,0,0,0,0\n1,5,5,5,0,0,0\n2,2,2,2,0,0,0\n"
    gt = parse_groundtruth(raw, tmp_path / "x.csv")
    assert list(gt.utime) == [1, 2, 3]
    assert gt.duplicates_dropped == 1 and gt.reordered > 0
    assert gt.xyz[0, 0] in (0.0, 5.0)


@pytest.mark.parametrize(
    ("content", "needle", "line"),
    [
        (b"", "empty", None),
        (b"1,2,3\n", "expected 7", 1),
        (b"1,0,0,0,0,0,0\n2,0,abc,0,0,0,0\n", "y is not a number", 2),
        (b"1,0,0,0,0,0,0\n", "at least 2", None),
        (b"nan,nan,nan,nan,nan,nan,nan\n", "at least 2", None),
        (b"\xff\xfe\x00\x01", "non-ASCII", 1),
    ],
)
def test_bad_ground_truth_names_file_and_line(
    tmp_path: Path, content: bytes, needle: str, line: int | None
) -> None:
    p = tmp_path / "groundtruth_bad.csv"
    p.write_bytes(content)
    with pytest.raises(DatasetError) as ei:
        load_groundtruth(p)
    msg = str(ei.value)
    assert str(p) in msg and needle in msg
    if line is not None:
        assert f"line {line}" in msg


def test_missing_ground_truth(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not found"):
        load_groundtruth(tmp_path / "nope.csv")
