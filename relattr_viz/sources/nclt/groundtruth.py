"""NCLT ground truth: ``groundtruth_<date>.csv`` and pose lookup at image times.

The official file has no header and one row per pose, ``utime,x,y,z,roll,pitch,yaw`` (utime in
microseconds since the Unix epoch; metres in the local frame with x north, y east, z down;
radians, R = Rz(yaw) Ry(pitch) Rx(roll)), at about 150 Hz. Its first row is NaN. Rows that are not
finite are dropped; duplicate times keep their first row; rows out of time order are put in order.
Each of these is counted, so that a user sees what was done to the file.

A pose for an image time interpolates position linearly and rotation by slerp between the two
neighbouring rows. Image times outside the span, or between two rows further apart than a
tolerance, get no pose.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import DatasetError
from relattr_viz.limits import MAX_ABS_ANGLE_RAD, MAX_ABS_POSITION_M, MAX_UTIME_US

__all__ = [
    "GroundTruth",
    "PoseLookup",
    "PoseStatus",
    "euler_to_quaternion",
    "load_groundtruth",
    "parse_groundtruth",
]

_COLUMNS = 7


class PoseStatus(enum.IntEnum):
    OK = 0
    OUTSIDE_SPAN = 1
    GAP = 2


@dataclass(frozen=True)
class GroundTruth:
    """Poses sorted by strictly increasing time, with counts of what loading dropped or fixed."""

    path: Path
    utime: npt.NDArray[np.int64]
    xyz: npt.NDArray[np.float64]  # (n, 3) x north, y east, z down
    rpy: npt.NDArray[np.float64]  # (n, 3) roll, pitch, yaw
    rows_read: int
    nonfinite_dropped: int
    duplicates_dropped: int
    reordered: int

    def __len__(self) -> int:
        return int(self.utime.shape[0])

    @property
    def span(self) -> tuple[int, int]:
        return int(self.utime[0]), int(self.utime[-1])

    def lookup(self, utimes: npt.ArrayLike, max_gap_us: int = 1_000_000) -> PoseLookup:
        """Poses at the given image times (linear position, slerp rotation)."""
        t = np.asarray(utimes, dtype=np.int64).reshape(-1)
        ut = self.utime
        idx = np.searchsorted(ut, t, side="right")
        status = np.full(t.shape, PoseStatus.OK, dtype=np.int8)
        outside = (t < ut[0]) | (t > ut[-1])
        status[outside] = PoseStatus.OUTSIDE_SPAN
        i1 = np.clip(idx, 1, len(ut) - 1)
        i0 = i1 - 1
        dt = (ut[i1] - ut[i0]).astype(np.float64)
        gap = ~outside & (dt > max_gap_us) & (t != ut[i0])  # an exact row needs no interpolation
        status[gap] = PoseStatus.GAP
        w = np.where(dt > 0, (t - ut[i0]) / np.where(dt > 0, dt, 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)
        xyz = self.xyz[i0] + (self.xyz[i1] - self.xyz[i0]) * w[:, None]
        q0 = euler_to_quaternion(self.rpy[i0])
        q1 = euler_to_quaternion(self.rpy[i1])
        quat = _slerp(q0, q1, w)
        ok = status == PoseStatus.OK
        xyz[~ok] = np.nan
        quat[~ok] = np.nan
        return PoseLookup(utime=t, status=status, xyz=xyz, quat_xyzw=quat)


@dataclass(frozen=True)
class PoseLookup:
    utime: npt.NDArray[np.int64]
    status: npt.NDArray[np.int8]
    xyz: npt.NDArray[np.float64]
    quat_xyzw: npt.NDArray[np.float64]

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        return np.asarray(self.status == PoseStatus.OK)


def euler_to_quaternion(rpy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Quaternions (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll), shape (..., 4)."""
    a = np.asarray(rpy, dtype=np.float64)
    r, p, y = a[..., 0] / 2, a[..., 1] / 2, a[..., 2] / 2
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def _slerp(
    q0: npt.NDArray[np.float64], q1: npt.NDArray[np.float64], w: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    q = a[:, None] * q0 + b[:, None] * q1
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    return np.asarray(q / np.where(norm > 0, norm, 1.0))


def load_groundtruth(path: Path) -> GroundTruth:
    """Read an NCLT ground-truth CSV; raise DatasetError naming the file (and line) if it is bad."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetError("ground-truth file not found", path) from exc
    except OSError as exc:
        raise DatasetError(f"cannot read ground truth: {exc.strerror or exc}", path) from exc
    return parse_groundtruth(raw, path)


def _parse_fast(text: str) -> npt.NDArray[np.float64] | None:
    """All fields at once; None when the layout is not a clean n x 7 table of numbers."""
    lines = text.split()
    n = len(lines)
    if n == 0:
        return None
    flat = ",".join(lines)
    try:
        values = np.array(flat.split(","), dtype=np.float64)
    except ValueError:
        return None
    if values.size != n * _COLUMNS:
        return None
    # The total alone could hide a long row next to a short one (8 + 6 fields): check each line.
    if any(line.count(",") != _COLUMNS - 1 for line in lines):
        return None
    return values.reshape(n, _COLUMNS)


def _line_of_row(text: str, row: int) -> int:
    """1-based line number of the ``row``-th (0-based) non-blank line of ``text``."""
    seen = -1
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            seen += 1
            if seen == row:
                return lineno
    return row + 1


def _find_bad_line(text: str, path: Path) -> DatasetError:
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        fields = s.split(",")
        if len(fields) != _COLUMNS:
            return DatasetError(
                f"expected {_COLUMNS} comma-separated fields (utime,x,y,z,roll,pitch,yaw), "
                f"found {len(fields)}",
                path,
                lineno,
            )
        for name, field in zip(("utime", "x", "y", "z", "roll", "pitch", "yaw"), fields, strict=True):
            try:
                float(field)
            except ValueError:
                return DatasetError(f"{name} is not a number: {field.strip()[:40]!r}", path, lineno)
    return DatasetError("not an NCLT ground-truth table", path)


def _check_ranges(
    table: npt.NDArray[np.float64], finite: npt.NDArray[np.bool_], text: str, path: Path
) -> None:
    """Refuse values no NCLT row can hold, at their line: they would overflow later stages."""
    ut = table[:, 0]
    bad_time = finite & ((ut < 0) | (ut > MAX_UTIME_US))
    if np.any(bad_time):
        row = int(np.flatnonzero(bad_time)[0])
        hint = ""
        if 1e17 <= ut[row] <= 4.2e18:  # 1973..2100 in nanoseconds
            hint = " (is it in nanoseconds?)"
        raise DatasetError(
            f"utime is out of range for microseconds since the epoch: {ut[row]:.6g} is not in "
            f"0..{MAX_UTIME_US}{hint}",
            path,
            _line_of_row(text, row),
        )
    limits = (MAX_ABS_POSITION_M,) * 3 + (MAX_ABS_ANGLE_RAD,) * 3
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    bad = finite[:, None] & (np.abs(table[:, 1:]) > np.array(limits))
    if np.any(bad):
        row, col = (int(v[0]) for v in np.nonzero(bad))
        unit = "m" if col < 3 else "rad"
        raise DatasetError(
            f"{names[col]} = {table[row, col + 1]:.6g} is out of range (|{names[col]}| <= "
            f"{limits[col]:g} {unit})",
            path,
            _line_of_row(text, row),
        )


def parse_groundtruth(raw: bytes, path: Path) -> GroundTruth:
    """Parse the bytes of a ground-truth CSV (``path`` is used in messages)."""
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DatasetError("not a text CSV (non-ASCII bytes)", path, line) from exc
    if "\n" not in text and "," not in text and not text.strip():
        raise DatasetError("ground-truth file is empty", path)
    # Real lines never contain spaces; a space-separated line would break the fast path below.
    table = None if (" " in text or "\t" in text) else _parse_fast(text)
    if table is None:
        if not text.strip():
            raise DatasetError("ground-truth file is empty", path)
        raise _find_bad_line(text, path)
    rows_read = table.shape[0]
    finite = np.all(np.isfinite(table), axis=1)
    _check_ranges(table, finite, text, path)
    table = table[finite]
    nonfinite = rows_read - table.shape[0]
    utime = table[:, 0].astype(np.int64)
    order = np.argsort(utime, kind="stable")
    reordered = int(np.count_nonzero(order != np.arange(order.size)))
    utime = utime[order]
    table = table[order]
    keep = np.ones(utime.shape, dtype=bool)
    keep[1:] = utime[1:] != utime[:-1]
    duplicates = int(np.count_nonzero(~keep))
    utime = utime[keep]
    table = table[keep]
    if utime.size < 2:
        raise DatasetError(f"needs at least 2 finite poses, found {utime.size} (of {rows_read} rows)", path)
    return GroundTruth(
        path=path,
        utime=utime,
        xyz=np.ascontiguousarray(table[:, 1:4]),
        rpy=np.ascontiguousarray(table[:, 4:7]),
        rows_read=rows_read,
        nonfinite_dropped=nonfinite,
        duplicates_dropped=duplicates,
        reordered=reordered,
    )
