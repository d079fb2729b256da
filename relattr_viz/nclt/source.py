"""An NCLT session opened for convert: each Ladybug3 frame posed by the ground truth.

Each image gets a pose by linear interpolation of position and slerp of rotation between the two
neighbouring ground-truth rows (:meth:`GroundTruth.lookup`); an image outside the ground truth's
time span, or across a gap longer than the tolerance, is passed on with the reason it has none.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

from relattr_viz.geo import NCLT_GEO
from relattr_viz.grid import PAPER_BOUNDS
from relattr_viz.nclt.frames import load_u2d
from relattr_viz.nclt.groundtruth import PoseStatus, load_groundtruth
from relattr_viz.nclt.images import RawFrame, iter_folder, iter_tarball
from relattr_viz.source import OpenedSession, PosedFrame, SessionReference, check_reference_format

if TYPE_CHECKING:
    from relattr_viz.convert import ConvertOptions
    from relattr_viz.nclt.session import SessionSource

__all__ = ["SKIP_GAP", "SKIP_OUTSIDE", "open_nclt"]

SKIP_OUTSIDE = "no pose: outside the ground-truth time span"
SKIP_GAP = "no pose: ground-truth gap longer than the tolerance"


def _frames(source: SessionSource, camera: int) -> tuple[Iterator[RawFrame], int | None]:
    if source.images_dir is not None:
        frames = list(iter_folder(source.images_dir, camera))  # one listing gives order and total
        return iter(frames), len(frames)
    assert source.tarball is not None
    return iter_tarball(source.tarball, camera), None


def open_nclt(
    source: SessionSource, options: ConvertOptions, reference: SessionReference | None = None
) -> OpenedSession:
    """The frames of ``source`` with their poses (see :class:`~relattr_viz.source.FrameSource`)."""
    if reference is not None:
        check_reference_format(reference, "nclt", "an NCLT session")
    gt = load_groundtruth(source.groundtruth)
    if options.undistort_map is not None:
        load_u2d(options.undistort_map)  # parse (and cache) once, in the main process, to fail early
    raw_frames, total = _frames(source, options.camera)
    max_gap_us = int(options.max_gap_s * 1e6)

    def posed() -> Iterator[PosedFrame]:
        for raw in raw_frames:
            look = gt.lookup([raw.utime], max_gap_us)
            status = int(look.status[0])
            if status == PoseStatus.OUTSIDE_SPAN:
                yield PosedFrame(raw, skip=SKIP_OUTSIDE)
            elif status == PoseStatus.GAP:
                yield PosedFrame(raw, skip=SKIP_GAP)
            else:
                yield PosedFrame(raw, xyz=look.xyz[0], quat_xyzw=look.quat_xyzw[0])

    return OpenedSession(
        frames=posed(),
        total=total,
        geo=NCLT_GEO,
        default_bounds=PAPER_BOUNDS,
        camera=options.camera,
        rotate_clockwise=True,
        default_scale=0.5,
        metadata={"source_images": str(source.images), "source_groundtruth": str(source.groundtruth)},
        groundtruth_rows=gt.rows_read,
        groundtruth_fixes={
            "non-finite rows dropped": gt.nonfinite_dropped,
            "duplicate times dropped": gt.duplicates_dropped,
            "rows put back in time order": gt.reordered,
        },
    )
