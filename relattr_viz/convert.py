"""Stage 1: one NCLT session becomes one MCAP file (``relattr-viz convert``).

Data flows one way: the session's ground truth and images are read (:mod:`relattr_viz.nclt`),
each image gets a pose and a place class, is processed in worker processes (decode, undistort,
rotate, resize, JPEG), optionally described by the attribute model, and written by
:class:`~relattr_viz.mcapio.SessionWriter`. The output is written atomically: an error or Ctrl-C
leaves nothing at the output path.
"""

from __future__ import annotations

import datetime as _dt
import math
import multiprocessing as mp
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write, check_distinct, check_output_path
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.features.preprocess import preprocess
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.limits import MAX_GAP_S, MAX_MIN_DISTANCE_M, printable, resolve_workers
from relattr_viz.mcapio.writer import DescriptorChannelInfo, FrameRecord, SessionWriter
from relattr_viz.nclt.frames import FrameOptions, UndistortMap, load_u2d, process_image
from relattr_viz.nclt.groundtruth import PoseStatus, load_groundtruth
from relattr_viz.nclt.images import RawFrame, iter_folder, iter_tarball
from relattr_viz.nclt.session import SessionSource

if TYPE_CHECKING:
    from relattr_viz.attributes.model import AttributeModel

__all__ = [
    "SKIP_GAP",
    "SKIP_OUTSIDE",
    "SKIP_UNREADABLE",
    "ConvertOptions",
    "ConvertSummary",
    "Describer",
    "ModelDescriber",
    "check_convert_paths",
    "convert_session",
    "load_describer",
]

SKIP_OUTSIDE = "no pose: outside the ground-truth time span"
SKIP_GAP = "no pose: ground-truth gap longer than the tolerance"
SKIP_UNREADABLE = "unreadable or undecodable image"
SKIP_SUBSAMPLED = "dropped by subsampling"
SKIP_DUPLICATE = "duplicate utime (an earlier file has the same time; the first is kept)"

ProgressFn = Callable[[int, int | None], None]


class Describer(Protocol):
    """What convert needs of an attribute model (see :mod:`relattr_viz.attributes`)."""

    @property
    def input_size(self) -> int: ...

    def channel_info(self) -> DescriptorChannelInfo: ...

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        """(scores (B, M), absolute (B, K), features (B, D)) of square grayscale model inputs."""
        ...


@dataclass(frozen=True)
class ConvertOptions:
    camera: int = 5
    scale: float = 0.5
    grayscale: bool = False
    jpeg_quality: int = 90
    undistort_map: Path | None = None
    min_distance: float = 0.0
    every: int = 1
    max_gap_s: float = 1.0
    grid: PlaceGrid = field(default_factory=PlaceGrid)
    workers: int | None = None
    batch_size: int = 32

    def validate(self) -> None:
        if self.camera not in range(6):
            raise ConfigError(f"--camera must be 0..5, got {self.camera}")
        if not 0.01 <= self.scale <= 4.0:
            raise ConfigError(f"--scale must be in [0.01, 4], got {self.scale}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be in [1, 100], got {self.jpeg_quality}")
        if not (math.isfinite(self.min_distance) and 0 <= self.min_distance <= MAX_MIN_DISTANCE_M):
            raise ConfigError(
                f"--min-distance must be in [0, {MAX_MIN_DISTANCE_M:g}] metres, got {self.min_distance}"
            )
        if self.every < 1:
            raise ConfigError(f"--every must be >= 1, got {self.every}")
        if not (math.isfinite(self.max_gap_s) and 0 < self.max_gap_s <= MAX_GAP_S):
            raise ConfigError(f"--max-gap must be in (0, {MAX_GAP_S:g}] seconds, got {self.max_gap_s}")
        resolve_workers(self.workers)


@dataclass
class ConvertSummary:
    output: Path
    frames_seen: int = 0
    frames_written: int = 0
    outside_grid: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    unreadable_examples: list[str] = field(default_factory=list)
    duplicate_examples: list[str] = field(default_factory=list)
    groundtruth_rows: int = 0
    groundtruth_fixes: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


# -- worker side ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Kept:
    """What a worker sends back for one frame: the JPEG and the model's square gray input."""

    jpeg: bytes
    model_input: npt.NDArray[np.uint8] | None


_WorkItem = tuple[int, RawFrame]
_WorkResult = tuple[int, _Kept | None, str | None]


class _Worker:
    """Holds a worker's per-process state (the undistortion map) without module globals."""

    def __init__(self, options: FrameOptions, undistort: Path | None, model_input_size: int | None) -> None:
        self.options = options
        self.undistort_path = undistort
        self.model_input_size = model_input_size
        self._map: UndistortMap | None = None

    def __call__(self, item: _WorkItem) -> _WorkResult:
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
            model_input = preprocess(frame.image, self.model_input_size)
        return index, _Kept(jpeg=frame.jpeg, model_input=model_input), None


def _init_worker() -> None:
    """Workers leave Ctrl-C to the main process, and use one OpenCV thread each (one per core)."""
    import cv2

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)


# -- main side -------------------------------------------------------------------------------------


def _frames(source: SessionSource, camera: int) -> tuple[Iterator[RawFrame], int | None]:
    if source.images_dir is not None:
        frames = list(iter_folder(source.images_dir, camera))  # one listing gives order and total
        return iter(frames), len(frames)
    assert source.tarball is not None
    return iter_tarball(source.tarball, camera), None


def check_convert_paths(
    source: SessionSource,
    out: Path,
    options: ConvertOptions,
    model: Path | None = None,
    *,
    force: bool = False,
) -> Path:
    """Refuse, before any work, an output that cannot be written or would replace an input.

    ``model`` is the model file (None: the shipped one, or no descriptors). Returns the output path.
    """
    out = check_output_path(Path(out), force=force)
    inputs: list[tuple[str, Path]] = [("ground-truth file", source.groundtruth)]
    if source.images_dir is not None:
        inputs.append(("images folder", source.images_dir))
    if source.tarball is not None:
        inputs.append(("tarball", source.tarball))
    if options.undistort_map is not None:
        inputs.append(("undistortion map", options.undistort_map))
    if model is not None:
        inputs.append(("model file", model))
    check_distinct([("output", out)], inputs)
    return out


def _utc(utime: int) -> str:
    try:
        t = _dt.datetime.fromtimestamp(utime / 1e6, _dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"{utime:.3g} µs"
    return t.strftime("%Y-%m-%d %H:%M:%S UTC")


def _why_empty(
    source: SessionSource,
    camera: int,
    summary: ConvertSummary,
    gt_span: tuple[int, int],
    image_span: tuple[int, int] | None,
    max_gap_s: float,
) -> str:
    """Why no frame was written, in words a user can act on."""
    seen = summary.frames_seen
    where = "tarball" if source.tarball is not None else "folder"
    if seen == 0:
        return f"the {where} holds no Cam{camera} frames (<utime>.tiff), so nothing was written"
    g0, g1 = gt_span
    if image_span is not None and summary.skipped[SKIP_OUTSIDE] and not summary.skipped[SKIP_GAP]:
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
    reasons = "; ".join(f"{r}: {n}" for r, n in sorted(summary.skipped.items()))
    msg = f"none of the {seen} Cam{camera} frames could be written ({reasons})"
    if summary.skipped[SKIP_GAP]:
        msg += f"; a frame in a ground-truth gap longer than --max-gap {max_gap_s:g} s gets no pose"
    return msg


def convert_session(
    source: SessionSource,
    out: Path,
    options: ConvertOptions | None = None,
    *,
    model: Describer | None = None,
    force: bool = False,
    progress: ProgressFn | None = None,
) -> ConvertSummary:
    """Convert one session to ``out`` (MCAP); returns what was written and skipped."""
    options = options or ConvertOptions()
    options.validate()
    model_path = model.model.path if isinstance(model, ModelDescriber) else None
    out = check_convert_paths(source, Path(out), options, model_path, force=force)
    t0 = time.perf_counter()
    gt = load_groundtruth(source.groundtruth)
    if options.undistort_map is not None:
        load_u2d(options.undistort_map)  # parse (and cache) once, in the main process, to fail early
    summary = ConvertSummary(output=out, groundtruth_rows=gt.rows_read)
    summary.groundtruth_fixes = {
        "non-finite rows dropped": gt.nonfinite_dropped,
        "duplicate times dropped": gt.duplicates_dropped,
        "rows put back in time order": gt.reordered,
    }
    frame_opts = FrameOptions(
        scale=options.scale, grayscale=options.grayscale, jpeg_quality=options.jpeg_quality
    )
    raw_frames, total = _frames(source, options.camera)
    max_gap_us = int(options.max_gap_s * 1e6)
    # Per selected frame, until it is written: (utime, position, quaternion, class id).
    meta: dict[int, tuple[int, npt.NDArray[np.float64], npt.NDArray[np.float64], int]] = {}
    first_of: dict[int, str] = {}  # utime -> the frame kept for it (duplicates are skipped)
    span: list[int] = []  # [min, max] utime of the frames with a usable name

    def selected() -> Iterator[_WorkItem]:
        last_xy: npt.NDArray[np.float64] | None = None
        for i, raw in enumerate(raw_frames):
            summary.frames_seen += 1
            if progress is not None:
                progress(summary.frames_seen, total)
            if raw.problem is not None:  # e.g. a name out of range, a member too large to be a frame
                summary.skipped[raw.problem] += 1
                if len(summary.unreadable_examples) < 5:
                    summary.unreadable_examples.append(raw.source)
                continue
            if raw.utime in first_of:
                summary.skipped[SKIP_DUPLICATE] += 1
                if len(summary.duplicate_examples) < 5:
                    kept = first_of[raw.utime]
                    summary.duplicate_examples.append(f"{raw.source} (same utime as {kept}, which is kept)")
                continue
            first_of[raw.utime] = raw.source
            span[:] = [min(span[0], raw.utime), max(span[1], raw.utime)] if span else [raw.utime] * 2
            if i % options.every:
                summary.skipped[SKIP_SUBSAMPLED] += 1
                continue
            look = gt.lookup([raw.utime], max_gap_us)
            status = int(look.status[0])
            if status == PoseStatus.OUTSIDE_SPAN:
                summary.skipped[SKIP_OUTSIDE] += 1
                continue
            if status == PoseStatus.GAP:
                summary.skipped[SKIP_GAP] += 1
                continue
            xyz = look.xyz[0]
            moved = np.inf if last_xy is None else float(np.hypot(*(xyz[:2] - last_xy)))
            if options.min_distance > 0 and moved < options.min_distance:
                summary.skipped[SKIP_SUBSAMPLED] += 1
                continue
            last_xy = xyz[:2].copy()
            cid = int(options.grid.classify(xyz[0], xyz[1]))
            meta[i] = (raw.utime, xyz, look.quat_xyzw[0], cid)
            yield i, raw

    metadata = {
        "session": source.session,
        "tool_version": _version(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "source_images": printable(str(source.images)),
        "source_groundtruth": printable(str(source.groundtruth)),
        "options": {
            k: (printable(str(v)) if isinstance(v, Path) else v)
            for k, v in asdict(options).items()
            if k not in ("grid", "workers", "batch_size")
        },
    }
    channel = model.channel_info() if model is not None else None
    workers = resolve_workers(options.workers)
    worker = _Worker(frame_opts, options.undistort_map, model.input_size if model is not None else None)

    with atomic_write(out, force=force) as fh:
        writer = SessionWriter(
            stream=fh, grid=options.grid, camera=options.camera, metadata=metadata, descriptors=channel
        )
        pending: list[tuple[int, _Kept]] = []

        def flush() -> None:
            if not pending:
                return
            scores = absolute = feats = None
            if model is not None:
                inputs = [p.model_input for _, p in pending]
                scores, absolute, feats = model.describe_prepared([x for x in inputs if x is not None])
            for j, (i, p) in enumerate(pending):
                utime, xyz, quat, cid = meta.pop(i)
                if cid == NO_CLASS:
                    summary.outside_grid += 1
                writer.add(
                    FrameRecord(
                        utime=utime,
                        jpeg=p.jpeg,
                        xyz=xyz,
                        quat_xyzw=quat,
                        class_id=cid,
                        scores=None if scores is None else scores[j],
                        absolute=None if absolute is None else absolute[j],
                        feature=None if feats is None else feats[j],
                    )
                )
            pending.clear()

        def handle(results: Iterator[_WorkResult]) -> None:
            for i, processed, err in results:
                if processed is None:
                    summary.skipped[SKIP_UNREADABLE] += 1
                    if len(summary.unreadable_examples) < 5:
                        summary.unreadable_examples.append(str(err))
                    del meta[i]
                    continue
                pending.append((i, processed))
                if len(pending) >= options.batch_size:
                    flush()
            flush()

        if workers == 1:
            handle(map(worker, selected()))
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_init_worker) as pool:
                handle(pool.imap(worker, selected(), chunksize=2))
        summary.frames_written = writer.frames_written
        unreadable = summary.skipped[SKIP_UNREADABLE]
        if summary.frames_written == 0 and unreadable:
            # e.g. an undistortion map of the wrong size: an empty file would only hide the cause
            raise DatasetError(
                f"none of the {unreadable} frames with a pose could be read, so nothing was written; "
                f"first: {summary.unreadable_examples[0]}",
                source.images,
            )
        if summary.frames_written == 0:
            # an MCAP with no frame would look whole and hide the cause: say what it is instead
            image_span = (span[0], span[1]) if span else None
            why = _why_empty(source, options.camera, summary, gt.span, image_span, options.max_gap_s)
            raise DatasetError(why, source.images)
        writer.finish()
    summary.seconds = time.perf_counter() - t0
    return summary


class ModelDescriber:
    """Adapts a loaded :class:`~relattr_viz.attributes.model.AttributeModel` to :class:`Describer`."""

    def __init__(self, model: AttributeModel) -> None:
        self.model = model

    @property
    def input_size(self) -> int:
        return int(self.model.extractor.input_size)

    def channel_info(self) -> DescriptorChannelInfo:
        m = self.model
        return DescriptorChannelInfo(
            model_name=m.name,
            model_sha256=m.sha256,
            feature_name=m.feature_name,
            feature_dim=m.feature_dim,
            attribute_names=tuple(m.attribute_names),
            absolute_names=tuple(m.scene_categories),
        )

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        d = self.model.describe(list(images))
        return d.scores, d.absolute, d.features


def load_describer(path: Path | None = None) -> ModelDescriber:
    """The attribute model at ``path`` (the shipped default when None), ready for convert."""
    from relattr_viz.attributes.model import load_model

    return ModelDescriber(load_model(path))


def _version() -> str:
    from relattr_viz import __version__

    return __version__
