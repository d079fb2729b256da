"""Which of a source's frames convert keeps, in the source's order: one frame per utime (the first),
every ``every``-th, only with a pose, at least ``min_distance`` from the last kept one. Each frame
that is not kept is counted in the summary under its reason (a few named as examples); each kept
frame is given its place class."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.worker import WorkItem
from relattr_viz.errors import printable
from relattr_viz.grid import PlaceGrid
from relattr_viz.progress import Progress
from relattr_viz.sources.types import SKIP_DUPLICATE, SKIP_SUBSAMPLED, OpenedSession, PosedFrame

__all__ = ["EXAMPLES", "FrameMeta", "FrameSelection"]

#: how many skipped frames of a kind the summary names
EXAMPLES = 5


@dataclass(frozen=True)
class FrameMeta:
    """What is written beside a kept frame's image."""

    utime: int
    xyz: npt.NDArray[np.float64]
    quat_xyzw: npt.NDArray[np.float64]
    class_id: int
    latlon: tuple[float, float] | None
    name: str = ""  # the frame's source name (RawFrame.name)
    places: tuple[int, ...] = ()  # the place ids of its positives (PosedFrame.places)


class FrameSelection:
    """One pass over ``opened.frames`` (:meth:`frames`); :attr:`meta` holds each kept frame's
    :class:`FrameMeta` by its index until the writer takes it."""

    def __init__(
        self,
        opened: OpenedSession,
        grid: PlaceGrid,
        options: ConvertOptions,
        summary: ConvertSummary,
        progress: Progress | None = None,
    ) -> None:
        self.opened = opened
        self.grid = grid
        self.options = options
        self.summary = summary
        self.progress = progress
        self.meta: dict[int, FrameMeta] = {}
        self._first_of: dict[int, str] = {}  # utime -> the frame kept for it (duplicates are skipped)
        self._last_xy: npt.NDArray[np.float64] | None = None

    def frames(self) -> Iterator[WorkItem]:
        """The kept frames, with their index in the source, as they are read."""
        summary = self.summary
        for i, posed in enumerate(self.opened.frames):
            summary.frames_seen += 1
            kept = self._keep(i, posed)
            self.report()
            if kept:
                yield i, posed.raw

    def report(self) -> None:
        """Progress: the frames whose work is done, skipped or written (a kept frame counts once
        the writer has taken it, after its descriptor), so the bar follows the real work."""
        if self.progress is not None:
            self.progress(self.summary.frames_seen - len(self.meta), self.opened.total)

    def _keep(self, i: int, posed: PosedFrame) -> bool:
        """Whether frame ``i`` is kept (its meta noted); else its reason counted."""
        summary, raw = self.summary, posed.raw
        if raw.problem is not None:  # e.g. a name out of range, a file too large to be a frame
            summary.skipped[raw.problem] += 1
            if len(summary.unreadable_examples) < EXAMPLES:
                summary.unreadable_examples.append(printable(raw.source))
            return False
        if raw.utime in self._first_of:  # frames are keyed by time: one per utime, whatever the source
            summary.skipped[SKIP_DUPLICATE] += 1
            if len(summary.duplicate_examples) < EXAMPLES:
                kept = self._first_of[raw.utime]
                summary.duplicate_examples.append(
                    printable(f"{raw.source} (same utime as {kept}, which is kept)")
                )
            return False
        self._first_of[raw.utime] = raw.source
        if i % self.options.every:
            summary.skipped[SKIP_SUBSAMPLED] += 1
            return False
        if posed.skip is not None or posed.xyz is None or posed.quat_xyzw is None:
            summary.skipped[posed.skip or "no pose"] += 1
            return False
        xyz = posed.xyz
        moved = np.inf if self._last_xy is None else float(np.hypot(*(xyz[:2] - self._last_xy)))
        if self.options.min_distance > 0 and moved < self.options.min_distance:
            summary.skipped[SKIP_SUBSAMPLED] += 1
            return False
        self._last_xy = xyz[:2].copy()
        cid = int(self.grid.classify(xyz[0], xyz[1]))
        if self.opened.place_labels:
            summary.places_per_cell.setdefault(cid, set()).add((float(xyz[0]), float(xyz[1])))
        self.meta[i] = FrameMeta(raw.utime, xyz, posed.quat_xyzw, cid, posed.latlon, raw.name, posed.places)
        return True
