"""An NCLT session as a reader (:class:`SessionSource`: its files, found by
:func:`~relattr_viz.sources.nclt.session.locate_session`), opened for convert: each Ladybug3
frame posed by the ground truth.

Each image gets a pose by linear interpolation of position and slerp of rotation between the two
neighbouring ground-truth rows (:meth:`GroundTruth.lookup`); an image outside the ground truth's
time span, or across a gap longer than the tolerance, is passed on with the reason it has none.
A frame the reader could not use at all (a name out of range, a file too large to be a frame) is
passed on unposed with its ``problem``. When no frame is written, :func:`open_nclt`'s explanation
names the cause in NCLT's terms: no CamK frames, or the ground truth's and the frames' time spans
(with a hint when one looks like seconds, milliseconds or nanoseconds instead of microseconds).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.errors import option_flag, printable
from relattr_viz.geo import NCLT_GEO
from relattr_viz.grid import PAPER_BOUNDS
from relattr_viz.sources.nclt.frames import load_u2d
from relattr_viz.sources.nclt.groundtruth import PoseStatus, load_groundtruth
from relattr_viz.sources.nclt.images import iter_folder, iter_tarball
from relattr_viz.sources.types import (
    SKIP_GAP,
    SKIP_OUTSIDE,
    OpenedSession,
    PosedFrame,
    RawFrame,
    ReadOptions,
    SessionReference,
    check_reference_format,
)

__all__ = ["SessionSource", "open_nclt"]


@dataclass(frozen=True)
class SessionSource:
    """The files of one session: images (a folder or a tarball) and the ground truth."""

    session: str
    groundtruth: Path
    images_dir: Path | None = None
    tarball: Path | None = None

    @property
    def images(self) -> Path:
        p = self.images_dir if self.images_dir is not None else self.tarball
        assert p is not None  # guaranteed by locate_session
        return p

    def open(self, options: ReadOptions, reference: SessionReference | None = None) -> OpenedSession:
        """The session's frames posed by its ground truth (:func:`open_nclt`)."""
        return open_nclt(self, options, reference)

    def inputs(self) -> list[tuple[str, Path]]:
        """The ground truth and the images (folder or tarball), for the output-path checks."""
        found: list[tuple[str, Path]] = [("ground-truth file", self.groundtruth)]
        if self.images_dir is not None:
            found.append(("images folder", self.images_dir))
        if self.tarball is not None:
            found.append(("tarball", self.tarball))
        return found


def _frames(source: SessionSource, camera: int) -> tuple[Iterator[RawFrame], int | None]:
    if source.images_dir is not None:
        frames = list(iter_folder(source.images_dir, camera))  # one listing gives order and total
        return iter(frames), len(frames)
    assert source.tarball is not None
    return iter_tarball(source.tarball, camera), None


def _utc(utime: int) -> str:
    try:
        t = _dt.datetime.fromtimestamp(utime / 1e6, _dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"{utime:.3g} µs"
    return t.strftime("%Y-%m-%d %H:%M:%S UTC")


def _why_empty(
    source: SessionSource,
    camera: int,
    seen: int,
    skipped: Mapping[str, int],
    gt_span: tuple[int, int],
    image_span: tuple[int, int] | None,
    max_gap_s: float,
) -> str:
    """Why no frame of an NCLT session was written, in words a user can act on."""
    where = "tarball" if source.tarball is not None else "folder"
    if seen == 0:
        return f"the {where} holds no Cam{camera} frames (<utime>.tiff), so nothing was written"
    g0, g1 = gt_span
    if image_span is not None and skipped.get(SKIP_OUTSIDE, 0) and not skipped.get(SKIP_GAP, 0):
        i0, i1 = image_span
        msg = (
            f"no frame gets a pose: ground truth {source.groundtruth} spans {g0:.4g}..{g1:.4g} while "
            f"the Cam{camera} frame utimes span {i0:.4g}..{i1:.4g}"
        )
        ratio = i0 / g1 if g1 > 0 else 0.0
        if 1e5 <= ratio <= 1e7:
            return msg + ": are the ground-truth times in seconds? NCLT utimes are microseconds"
        if 1e2 <= ratio <= 1e4:
            return msg + ": are the ground-truth times in milliseconds? NCLT utimes are microseconds"
        if 1e-4 <= ratio <= 1e-2:
            return msg + ": are the frame utimes in nanoseconds? NCLT utimes are microseconds"
        return (
            msg + f" ({_utc(g0)} .. {_utc(g1)} vs {_utc(i0)} .. {_utc(i1)}): "
            "are the images and the ground truth of the same session?"
        )
    reasons = "; ".join(f"{r}: {n}" for r, n in sorted(skipped.items()) if n)
    msg = f"none of the {seen} Cam{camera} frames could be written ({reasons})"
    if skipped.get(SKIP_GAP, 0):
        msg += (
            f"; a frame in a ground-truth gap longer than {option_flag('max_gap_s')} {max_gap_s:g} s "
            "gets no pose"
        )
    return msg


def open_nclt(
    source: SessionSource, options: ReadOptions, reference: SessionReference | None = None
) -> OpenedSession:
    """The frames of ``source`` with their poses (see :class:`~relattr_viz.sources.types.FrameSource`)."""
    if reference is not None:
        check_reference_format(reference, "nclt", "an NCLT session")
    gt = load_groundtruth(source.groundtruth)
    if options.undistort_map is not None:
        load_u2d(options.undistort_map)  # parse (and cache) once, in the main process, to fail early
    raw_frames, total = _frames(source, options.camera)
    max_gap_us = int(options.max_gap_s * 1e6)
    span: list[int] = []  # [min, max] utime of the frames with a usable name, for why_empty

    def posed() -> Iterator[PosedFrame]:
        for raw in raw_frames:
            if raw.problem is not None:  # never read: convert counts raw.problem
                yield PosedFrame(raw)
                continue
            span[:] = [min(span[0], raw.utime), max(span[1], raw.utime)] if span else [raw.utime] * 2
            look = gt.lookup([raw.utime], max_gap_us)
            status = int(look.status[0])
            if status == PoseStatus.OUTSIDE_SPAN:
                yield PosedFrame(raw, skip=SKIP_OUTSIDE)
            elif status == PoseStatus.GAP:
                yield PosedFrame(raw, skip=SKIP_GAP)
            else:
                yield PosedFrame(raw, xyz=look.xyz[0], quat_xyzw=look.quat_xyzw[0])

    def why_empty(seen: int, skipped: Mapping[str, int]) -> str:
        image_span = (span[0], span[1]) if span else None
        return _why_empty(source, options.camera, seen, skipped, gt.span, image_span, options.max_gap_s)

    return OpenedSession(
        frames=posed(),
        total=total,
        geo=NCLT_GEO,
        default_bounds=PAPER_BOUNDS,
        camera=options.camera,
        rotate_clockwise=True,
        default_scale=0.5,
        metadata={
            "source_images": printable(str(source.images)),
            "source_groundtruth": printable(str(source.groundtruth)),
        },
        groundtruth_rows=gt.rows_read,
        groundtruth_fixes={
            "non-finite rows dropped": gt.nonfinite_dropped,
            "duplicate times dropped": gt.duplicates_dropped,
            "rows put back in time order": gt.reordered,
        },
        why_empty=why_empty,
    )
