"""Stage 1: one session becomes one MCAP file (``relattr-viz convert``).

Data flows one way: a reader (:class:`~relattr_viz.source.FrameSource`: an NCLT session from
:mod:`relattr_viz.nclt`, or a VPR image folder from :mod:`relattr_viz.vpr`) gives each image with
its pose; convert subsamples, gives each kept image a place class, processes it in worker processes
(decode, undistort, rotate, resize, JPEG), optionally describes it with the attribute model, and
writes it with :class:`~relattr_viz.mcapio.SessionWriter`. The output is written atomically: an
error or Ctrl-C leaves nothing at the output path.
"""

from __future__ import annotations

import datetime as _dt
import math
import multiprocessing as mp
import os
import signal
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write, check_distinct, check_output_path
from relattr_viz.errors import ConfigError, DatasetError, printable
from relattr_viz.features.preprocess import preprocess
from relattr_viz.grid import NO_CLASS, GridSpec, PlaceGrid
from relattr_viz.limits import MAX_GAP_S, MAX_MIN_DISTANCE_M, resolve_workers
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter
from relattr_viz.nclt.frames import FrameOptions, UndistortMap, load_u2d, process_image
from relattr_viz.nclt.images import RawFrame
from relattr_viz.nclt.source import SKIP_GAP, SKIP_OUTSIDE
from relattr_viz.progress import Progress
from relattr_viz.source import FrameSource, OpenedSession, SessionReference, read_reference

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
    "creation_time",
    "load_describer",
    "output_metadata",
    "resolve_grid",
]

SKIP_UNREADABLE = "unreadable or undecodable image"
SKIP_SUBSAMPLED = "dropped by subsampling"
SKIP_DUPLICATE = "duplicate utime (an earlier file has the same time; the first is kept)"


class Describer(Protocol):
    """What convert needs of an attribute model (see :mod:`relattr_viz.attributes`)."""

    @property
    def input_size(self) -> int: ...

    @property
    def input_fit(self) -> str: ...

    def channel_info(self) -> DescriptorChannelInfo: ...

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        """(scores (B, M), absolute (B, K), features (B, D)) of square grayscale model inputs."""
        ...


@dataclass(frozen=True)
class ConvertOptions:
    """How a session is converted. ``camera``, ``undistort_map`` and ``max_gap_s`` apply to NCLT.

    ``scale`` None is the source's default (NCLT 0.5, VPR 1). ``grid`` None is the source's
    default grid (NCLT: the paper's; VPR: 10 x 10 over the folder's extent), a :class:`GridSpec`
    is resolved over the source's bounds where it gives none. ``grid_from`` is a converted
    session whose grid and local frame this one shares (a query session and its database).
    """

    camera: int = 5
    scale: float | None = None
    grayscale: bool = False
    jpeg_quality: int = 90
    undistort_map: Path | None = None
    min_distance: float = 0.0
    every: int = 1
    max_gap_s: float = 1.0
    grid: PlaceGrid | GridSpec | None = None
    workers: int | None = None
    batch_size: int = 32
    grid_from: Path | None = None
    created_utc: str | None = None  # the record's creation time; None: see creation_time()

    def validate(self) -> None:
        if self.camera not in range(6):
            raise ConfigError(f"must be 0..5, got {self.camera}", option="camera")
        if self.scale is not None and not 0.01 <= self.scale <= 4.0:
            raise ConfigError(f"must be in [0.01, 4], got {self.scale}", option="scale")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"must be in [1, 100], got {self.jpeg_quality}", option="jpeg_quality")
        if not (math.isfinite(self.min_distance) and 0 <= self.min_distance <= MAX_MIN_DISTANCE_M):
            raise ConfigError(
                f"must be in [0, {MAX_MIN_DISTANCE_M:g}] metres, got {self.min_distance}",
                option="min_distance",
            )
        if self.every < 1:
            raise ConfigError(f"must be >= 1, got {self.every}", option="every")
        if not (math.isfinite(self.max_gap_s) and 0 < self.max_gap_s <= MAX_GAP_S):
            raise ConfigError(
                f"must be in (0, {MAX_GAP_S:g}] seconds, got {self.max_gap_s}", option="max_gap_s"
            )
        resolve_workers(self.workers)
        if self.grid_from is not None and self.grid is not None:
            raise ConfigError("give --grid-from or the --grid-* options, not both")
        if self.created_utc is not None:
            try:
                _dt.datetime.fromisoformat(self.created_utc)
            except ValueError:
                raise ConfigError(f"created_utc must be an ISO 8601 time, got {self.created_utc!r}") from None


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
    notes: list[str] = field(default_factory=list)  # what the reader chose (e.g. VPR times, origin)


# -- worker side ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Kept:
    """What a worker sends back for one frame: the JPEG and the model's square gray input."""

    jpeg: bytes
    model_input: npt.NDArray[np.uint8] | None


_WorkItem = tuple[int, RawFrame]
_WorkResult = tuple[int, _Kept | None, str | None]
_FrameMeta = tuple[int, npt.NDArray[np.float64], npt.NDArray[np.float64], int, tuple[float, float] | None]


class _Worker:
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
            model_input = preprocess(frame.image, self.model_input_size, self.model_input_fit)
        return index, _Kept(jpeg=frame.jpeg, model_input=model_input), None


def _init_worker() -> None:
    """Workers leave Ctrl-C to the main process, and use one OpenCV thread each (one per core)."""
    import cv2

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)


# -- main side -------------------------------------------------------------------------------------

#: options that are not stored in the metadata's ``options`` (the grid is stored on its own)
_NOT_STORED = frozenset({"grid", "workers", "batch_size", "grid_from", "created_utc"})


def creation_time(source_date_epoch: str | None = None) -> str:
    """The metadata record's ``created_utc``: now, or ``source_date_epoch`` (Unix seconds, the
    reproducible-builds ``SOURCE_DATE_EPOCH`` convention) so that the same input and options give
    the same bytes. :func:`convert_session` reads ``SOURCE_DATE_EPOCH`` from the environment when
    ``ConvertOptions.created_utc`` is None."""
    if source_date_epoch is None or not source_date_epoch.strip():
        when = _dt.datetime.now(_dt.timezone.utc)
    else:
        try:
            when = _dt.datetime.fromtimestamp(int(source_date_epoch), _dt.timezone.utc)
        except (ValueError, OverflowError, OSError):
            raise ConfigError(
                f"SOURCE_DATE_EPOCH must be whole seconds since 1970, got {source_date_epoch!r}"
            ) from None
    return when.isoformat(timespec="seconds")


def output_metadata(
    source: FrameSource, options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None
) -> dict[str, Any]:
    """The metadata record convert writes for ``source`` (the scale resolved to the source's default);
    the writer adds grid, camera, frame count, geo and descriptors. A rerun checks an existing
    output against it."""
    options = replace(options, scale=opened.default_scale if options.scale is None else options.scale)
    metadata: dict[str, Any] = {
        "session": printable(source.session),
        "tool_version": _version(),
        "created_utc": options.created_utc or creation_time(os.environ.get("SOURCE_DATE_EPOCH")),
        **opened.metadata,
        "options": {
            k: (printable(str(v)) if isinstance(v, Path) else v)
            for k, v in asdict(options).items()
            if k not in _NOT_STORED | opened.unused_options
        },
    }
    if reference is not None:
        metadata["grid_from"] = printable(str(reference.path))
    return metadata


def resolve_grid(
    options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None
) -> PlaceGrid:
    """The place grid of the output: the reference's, the given one, or the source's default."""
    return _grid(options, opened, reference)


def _grid(options: ConvertOptions, opened: OpenedSession, reference: SessionReference | None) -> PlaceGrid:
    if reference is not None:
        return reference.grid
    if isinstance(options.grid, PlaceGrid):
        return options.grid
    return (options.grid or GridSpec()).resolve(opened.default_bounds)


def check_convert_paths(
    source: FrameSource,
    out: Path,
    options: ConvertOptions,
    model: Path | None = None,
    *,
    force: bool = False,
) -> Path:
    """Refuse, before any work, an output that cannot be written or would replace an input.

    The inputs are the source's own (:meth:`FrameSource.inputs`), the undistortion map, the
    ``--grid-from`` session and ``model``, the model file (None: the shipped one, or no
    descriptors). Returns the output path.
    """
    out = check_output_path(Path(out), force=force)
    inputs = list(source.inputs())
    if options.undistort_map is not None:
        inputs.append(("undistortion map", options.undistort_map))
    if options.grid_from is not None:
        inputs.append(("--grid-from session", options.grid_from))
    if model is not None:
        inputs.append(("model file", model))
    check_distinct([("output", out)], inputs)
    return out


def _why_empty(opened: OpenedSession, summary: ConvertSummary) -> str:
    """Why no frame was written: the source's explanation, else convert's own (any source)."""
    if opened.why_empty is not None:
        return opened.why_empty(summary.frames_seen, summary.skipped)
    if summary.frames_seen == 0:
        return "no image found, so nothing was written"
    reasons = "; ".join(f"{r}: {n}" for r, n in sorted(summary.skipped.items()) if n)
    return f"none of the {summary.frames_seen} images could be written ({reasons})"


def convert_session(  # noqa: C901, PLR0915 - issue 12: still to split
    source: FrameSource,
    out: Path,
    options: ConvertOptions | None = None,
    *,
    model: Describer | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> ConvertSummary:
    """Convert one session to ``out`` (MCAP); returns what was written and skipped."""
    options = options or ConvertOptions()
    options.validate()
    model_path = model.model.path if isinstance(model, ModelDescriber) else None
    out = check_convert_paths(source, Path(out), options, model_path, force=force)
    t0 = time.perf_counter()
    reference = read_reference(options.grid_from) if options.grid_from is not None else None
    opened = source.open(options, reference)
    grid = _grid(options, opened, reference)
    options = replace(options, scale=opened.default_scale if options.scale is None else options.scale)
    assert options.scale is not None
    summary = ConvertSummary(output=out, groundtruth_rows=opened.groundtruth_rows)
    summary.groundtruth_fixes = dict(opened.groundtruth_fixes)
    summary.notes = list(opened.notes)
    frame_opts = FrameOptions(
        scale=options.scale,
        grayscale=options.grayscale,
        jpeg_quality=options.jpeg_quality,
        rotate_clockwise=opened.rotate_clockwise,
    )
    total = opened.total
    # Per selected frame, until it is written: (utime, position, quaternion, class id, GPS fix).
    meta: dict[int, _FrameMeta] = {}
    first_of: dict[int, str] = {}  # utime -> the frame kept for it (duplicates are skipped)

    def selected() -> Iterator[_WorkItem]:
        last_xy: npt.NDArray[np.float64] | None = None
        for i, posed in enumerate(opened.frames):
            summary.frames_seen += 1
            if progress is not None:
                progress(summary.frames_seen, total)
            raw = posed.raw
            if raw.problem is not None:  # e.g. a name out of range, a file too large to be a frame
                summary.skipped[raw.problem] += 1
                if len(summary.unreadable_examples) < 5:
                    summary.unreadable_examples.append(printable(raw.source))
                continue
            if raw.utime in first_of:  # frames are keyed by time: one per utime, whatever the source
                summary.skipped[SKIP_DUPLICATE] += 1
                if len(summary.duplicate_examples) < 5:
                    kept = first_of[raw.utime]
                    summary.duplicate_examples.append(
                        printable(f"{raw.source} (same utime as {kept}, which is kept)")
                    )
                continue
            first_of[raw.utime] = raw.source
            if i % options.every:
                summary.skipped[SKIP_SUBSAMPLED] += 1
                continue
            if posed.skip is not None or posed.xyz is None or posed.quat_xyzw is None:
                summary.skipped[posed.skip or "no pose"] += 1
                continue
            xyz = posed.xyz
            moved = np.inf if last_xy is None else float(np.hypot(*(xyz[:2] - last_xy)))
            if options.min_distance > 0 and moved < options.min_distance:
                summary.skipped[SKIP_SUBSAMPLED] += 1
                continue
            last_xy = xyz[:2].copy()
            cid = int(grid.classify(xyz[0], xyz[1]))
            meta[i] = (posed.raw.utime, xyz, posed.quat_xyzw, cid, posed.latlon)
            yield i, posed.raw

    metadata = output_metadata(source, options, opened, reference)
    channel = model.channel_info() if model is not None else None
    workers = resolve_workers(options.workers)
    worker = _Worker(
        frame_opts,
        options.undistort_map,
        model.input_size if model is not None else None,
        model.input_fit if model is not None else "crop",
    )

    with atomic_write(out, force=force) as fh:
        writer = SessionWriter(
            stream=fh,
            grid=grid,
            camera=opened.camera,
            metadata=metadata,
            descriptors=channel,
            geo=opened.geo,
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
                utime, xyz, quat, cid, latlon = meta.pop(i)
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
                        latlon=latlon,
                    )
                )
            pending.clear()

        def handle(results: Iterator[_WorkResult]) -> None:
            for i, processed, err in results:
                if processed is None:
                    summary.skipped[SKIP_UNREADABLE] += 1
                    if len(summary.unreadable_examples) < 5:
                        summary.unreadable_examples.append(printable(str(err)))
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
            posed = " with a pose" if opened.groundtruth_rows else ""
            raise DatasetError(
                f"none of the {unreadable} frames{posed} could be read, so nothing was written; "
                f"first: {summary.unreadable_examples[0]}",
                source.images,
            )
        if summary.frames_written == 0:
            # an MCAP with no frame would look whole and hide the cause: say what it is instead
            raise DatasetError(_why_empty(opened, summary), source.images)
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

    @property
    def input_fit(self) -> str:
        return str(self.model.extractor.input_fit)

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
