"""The main side of convert after the workers: processed frames described in batches by the
attribute model (when there is one) and handed, with their meta, to the MCAP writer."""

from __future__ import annotations

from collections.abc import Callable, Iterable

from relattr_viz.conversion.describer import Describer
from relattr_viz.conversion.options import ConvertSummary
from relattr_viz.conversion.selection import EXAMPLES, FrameMeta
from relattr_viz.conversion.worker import Processed, WorkResult
from relattr_viz.errors import printable
from relattr_viz.grid import NO_CLASS
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter
from relattr_viz.sources.types import SKIP_UNREADABLE

__all__ = ["write_frames"]


def write_frames(
    results: Iterable[WorkResult],
    meta: dict[int, FrameMeta],
    writer: SessionWriter,
    summary: ConvertSummary,
    *,
    model: Describer | None,
    batch_size: int,
    on_written: Callable[[], None] | None = None,
) -> None:
    """Write every processed frame of ``results`` (in order) with its meta, taken out of ``meta``;
    an unprocessable one is counted as unreadable. ``on_written`` is called after each batch."""
    pending: list[tuple[int, Processed]] = []
    for i, processed, err in results:
        if processed is None:
            summary.skipped[SKIP_UNREADABLE] += 1
            if len(summary.unreadable_examples) < EXAMPLES:
                summary.unreadable_examples.append(printable(str(err)))
            del meta[i]
            continue
        pending.append((i, processed))
        if len(pending) >= batch_size:
            _flush(pending, meta, writer, summary, model)
            if on_written is not None:
                on_written()
    _flush(pending, meta, writer, summary, model)
    if on_written is not None:
        on_written()


def _flush(
    pending: list[tuple[int, Processed]],
    meta: dict[int, FrameMeta],
    writer: SessionWriter,
    summary: ConvertSummary,
    model: Describer | None,
) -> None:
    """Describe and write the ``pending`` frames, and empty the list."""
    if not pending:
        return
    scores = absolute = feats = None
    if model is not None:
        inputs = [p.model_input for _, p in pending]
        scores, absolute, feats = model.describe_prepared([x for x in inputs if x is not None])
    for j, (i, p) in enumerate(pending):
        m = meta.pop(i)
        summary.cell_counts[m.class_id] += 1
        if m.class_id == NO_CLASS:
            summary.outside_grid += 1
        writer.add(
            FrameRecord(
                utime=m.utime,
                jpeg=p.jpeg,
                xyz=m.xyz,
                quat_xyzw=m.quat_xyzw,
                class_id=m.class_id,
                scores=None if scores is None else scores[j],
                absolute=None if absolute is None else absolute[j],
                feature=None if feats is None else feats[j],
                latlon=m.latlon,
                name=m.name,
                places=m.places,
            )
        )
    pending.clear()
