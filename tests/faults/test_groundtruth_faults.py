"""Faults in NCLT ground truth (relattr_viz/sources/nclt/groundtruth.py): NaN, duplicate and unsorted
rows cleaned with counts, gaps, malformed rows and values out of range named by file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers.cli import sole_error_line
from tests.helpers.faults import (
    MakeSession,
    convert_cli,
    frames_of,
    gt_lines,
    no_output,
    shift_names,
    snapshot,
)

pytestmark = pytest.mark.faults


def _edit_nan_rows(lines: list[str]) -> tuple[list[str], str]:
    out: list[str] = []
    for i, ln in enumerate(lines):
        out.append(ln)
        if i % 10 == 5:  # a NaN row 1 us later: dropped, and the poses around it are unchanged
            out.append(f"{int(ln.split(',')[0]) + 1},nan,nan,nan,nan,nan,nan")
    return out, "non-finite rows dropped"


def _edit_duplicates(lines: list[str]) -> tuple[list[str], str]:
    out: list[str] = []
    for i, ln in enumerate(lines):
        out.append(ln)
        if i % 7 == 3:
            out.append(ln)
    return out, "duplicate times dropped"


def _edit_unsorted(lines: list[str]) -> tuple[list[str], str]:
    body = lines[1:]
    order = np.random.default_rng(0).permutation(300)
    body[100:400] = [body[100 + int(k)] for k in order]  # a shuffled block
    return [lines[0], *body[-50:], *body[:-50]], "rows put back in time order"  # the tail first


GT_CLEANED = {"nan-rows": _edit_nan_rows, "duplicates": _edit_duplicates, "unsorted": _edit_unsorted}


@pytest.mark.parametrize("case", sorted(GT_CLEANED))
def test_ground_truth_is_cleaned_with_counts_and_same_poses(
    make_session: MakeSession, tmp_path: Path, case: str
) -> None:
    sess = make_session(n_frames=6)
    clean = tmp_path / "clean.mcap"
    assert convert_cli(sess, clean).exit_code == 0
    lines, what = GT_CLEANED[case](gt_lines(sess))
    sess.gt_path.write_text("\n".join(lines) + "\n")
    before = snapshot(sess.root)
    out = tmp_path / "dirty.mcap"
    r = convert_cli(sess, out)
    assert r.exit_code == 0, r.output
    assert f"ground truth, {what}:" in r.stdout
    (u0, x0, c0), (u1, x1, c1) = frames_of(clean), frames_of(out)
    np.testing.assert_array_equal(u0, u1)
    np.testing.assert_allclose(x0, x1, atol=1e-9)
    np.testing.assert_array_equal(c0, c1)
    assert snapshot(sess.root) == before


def test_ground_truth_gap_skips_the_frames_inside_it(make_session: MakeSession, tmp_path: Path) -> None:
    sess = make_session(n_frames=10, extra=False)
    lo, hi = sess.utimes[3] - 100_000, sess.utimes[8] + 100_000  # frames 3..8 fall in a 1.2 s gap
    kept = [ln for ln in gt_lines(sess) if not lo < int(ln.split(",")[0]) < hi]
    sess.gt_path.write_text("\n".join(kept) + "\n")
    out = tmp_path / "g.mcap"
    r = convert_cli(sess, out)
    assert r.exit_code == 0, r.output
    assert "skipped, no pose: ground-truth gap longer than the tolerance: 6" in r.stdout
    assert list(frames_of(out)[0]) == sess.utimes[:3] + sess.utimes[9:]


def _bad_gt(kind: str, lines: list[str]) -> tuple[bytes, str]:
    if kind == "text-in-y":
        f = lines[56].split(",")
        f[2] = "abc"
        lines[56] = ",".join(f)
        return ("\n".join(lines) + "\n").encode(), "line 57: y is not a number"
    if kind == "short-row":
        lines[99] = ",".join(lines[99].split(",")[:6])
        return ("\n".join(lines) + "\n").encode(), "line 100: expected 7"
    if kind == "long-and-short-rows":  # 8 + 6 fields: the same total as two good rows
        a, b = lines[20].split(","), lines[21].split(",")
        lines[20], lines[21] = ",".join([*a, b[0]]), ",".join(b[1:])
        return ("\n".join(lines) + "\n").encode(), "line 21: expected 7"
    if kind == "header-row":
        return ("utime,x,y,z,roll,pitch,yaw\n" + "\n".join(lines)).encode(), "line 1: utime is not a number"
    if kind == "empty":
        return b"", "empty"
    if kind == "blank-lines":
        return b"\n\n  \n", "empty"
    if kind == "all-nan":
        return b"1,nan,nan,nan,nan,nan,nan\n2,nan,1,1,1,1,1\n", "needs at least 2 finite poses"
    if kind == "binary":
        return bytes(range(256)) * 8, "non-ASCII"
    if kind == "negative-utime":
        f = lines[30].split(",")
        f[0] = "-" + f[0]
        lines[30] = ",".join(f)
        return ("\n".join(lines) + "\n").encode(), "line 31: utime is out of range"
    raise AssertionError(kind)


GT_BAD = ["text-in-y", "short-row", "long-and-short-rows", "header-row", "empty", "blank-lines", "all-nan",
          "binary", "negative-utime"]  # fmt: skip


@pytest.mark.parametrize("kind", GT_BAD)
def test_malformed_ground_truth_is_a_one_line_error(
    make_session: MakeSession, tmp_path: Path, kind: str
) -> None:
    sess = make_session(n_frames=3)
    raw, needle = _bad_gt(kind, gt_lines(sess))
    sess.gt_path.write_bytes(raw)
    before = snapshot(sess.root)
    out = tmp_path / "x.mcap"
    sole_error_line(convert_cli(sess, out), str(sess.gt_path), needle)
    no_output(out)
    assert snapshot(sess.root) == before


def test_utimes_beyond_the_nanosecond_range(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #8: utimes of ~2.1e16 µs passed the check but overflowed the MCAP's ns (struct.error)."""
    sess = make_session(n_frames=2, extra=False)
    shift = 21_000_000_000_000_000 - sess.utimes[0]
    rows = [ln.split(",") for ln in gt_lines(sess)]
    sess.gt_path.write_text("\n".join(",".join([str(int(r[0]) + shift), *r[1:]]) for r in rows) + "\n")
    shift_names(sess.images_dir / "Cam5", shift)
    out = tmp_path / "x.mcap"
    sole_error_line(convert_cli(sess, out), str(sess.gt_path), "line 2: utime is out of range")
    no_output(out)


@pytest.mark.parametrize(
    ("column", "value", "needle"),
    [(2, "1e308", "x = 1e+308"), (3, "-1e308", "y = -1e+308"), (7, "1e5", "yaw = 100000")],
)
def test_groundtruth_values_out_of_range(
    make_session: MakeSession, tmp_path: Path, column: int, value: str, needle: str
) -> None:
    """issue 14 #8 (±1e308 positions wrote -inf into /pose, /tf, /gps/fix) and mine (a yaw of 1e5 rad)."""
    sess = make_session(n_frames=3)
    lines = gt_lines(sess)
    f = lines[40].split(",")
    f[column - 1] = value
    lines[40] = ",".join(f)
    sess.gt_path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "x.mcap"
    sole_error_line(convert_cli(sess, out), str(sess.gt_path), "line 41", needle, "out of range")
    no_output(out)
