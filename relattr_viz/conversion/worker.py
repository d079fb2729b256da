"""The worker side of convert: each kept frame decoded, undistorted (NCLT), rotated, resized and
JPEG-encoded, with the attribute model's square gray input cut beside it, in worker processes."""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.features.preprocess import preprocess
from relattr_viz.sources.nclt.frames import FrameOptions, UndistortMap, load_u2d, process_image
from relattr_viz.sources.types import RawFrame

__all__ = ["FrameWorker", "Processed", "WorkItem", "WorkResult", "processed_frames"]


@dataclass(frozen=True)
class Processed:
    """What a worker sends back for one frame: the JPEG and the model's square gray input."""

    jpeg: bytes
    model_input: npt.NDArray[np.uint8] | None


#: (the frame's index in the source, the frame)
WorkItem = tuple[int, RawFrame]
#: (index, the processed frame or None, why it could not be processed)
WorkResult = tuple[int, Processed | None, str | None]


class FrameWorker:
    """Holds a worker's per-process state (the undistortion map) without module globals."""

    def __init__(
        self,
        options: FrameOptions,
        undistort: Path | None,
        model_input_size: int | None,
        model_input_fit: str = "crop",
    ) -> None:
        self.options = options
        self.undistort_path = undistort
        self.model_input_size = model_input_size
        self.model_input_fit = model_input_fit
        self._map: UndistortMap | None = None

    def __call__(self, item: WorkItem) -> WorkResult:
        index, raw = item
        if self.undistort_path is not None and self._map is None:
            self._map = load_u2d(self.undistort_path)
        try:
            data = raw.data
            if data is None:
                assert raw.path is not None
                data = raw.path.read_bytes()
            frame = process_image(data, self.options, self._map)
        except (ValueError, OSError, MemoryError, cv2.error) as exc:  # one bad frame: a counted skip
            lines = str(exc).strip().splitlines()
            return index, None, f"{raw.source}: {lines[-1] if lines else type(exc).__name__}"
        model_input = None
        if self.model_input_size is not None:
            model_input = preprocess(frame.image, self.model_input_size, self.model_input_fit)
        return index, Processed(jpeg=frame.jpeg, model_input=model_input), None


def _init_worker() -> None:
    """Workers leave Ctrl-C to the main process, and use one OpenCV thread each (one per core)."""
    import cv2

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)


@contextmanager
def processed_frames(
    worker: FrameWorker, items: Iterable[WorkItem], workers: int
) -> Iterator[Iterator[WorkResult]]:
    """The results of ``worker`` on ``items``, in order: in this process when ``workers`` is 1,
    else in a pool of ``workers`` spawned processes that lives as long as the ``with`` block."""
    if workers == 1:
        yield map(worker, items)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker) as pool:
        yield pool.imap(worker, items, chunksize=2)
