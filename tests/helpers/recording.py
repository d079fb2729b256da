"""Small synthetic localization runs to record, and reading a written .rrd back (its chunks and
timelines per entity)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rerun.chunk import RrdReader

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import (
    LocalizationResults,
    TrialDetail,
)
from relattr_viz.viz.recording import visualize
from relattr_viz.viz.session import SessionView

K = 3


def jpeg_of_text(text: str, size: tuple[int, int] = (320, 240)) -> bytes:
    img = np.full((size[1], size[0], 3), 90, dtype=np.uint8)
    cv2.putText(img, text, (10, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return bytes(buf.tobytes())


class Reader:
    """A JPEG reader that counts its calls (to prove that a failed check did no work)."""

    def __init__(self, n: int, prefix: str) -> None:
        self.images = {i: jpeg_of_text(f"{prefix}{i}") for i in range(n)}
        self.calls = 0

    def __call__(self, rows: Sequence[int]) -> dict[int, bytes]:
        self.calls += 1
        return {int(r): self.images[int(r)] for r in rows}


def synthetic_session(
    name: str, cells: Sequence[int], per_cell: int, grid: PlaceGrid, prefix: str
) -> SessionView:
    """``per_cell`` images in each cell, at points spread inside it, and one outside the grid."""
    xs: list[float] = []
    ys: list[float] = []
    for c in cells:
        e0, n0, e1, n1 = grid.cell_bounds(c)
        for j in range(per_cell):
            f = (j + 1) / (per_cell + 1)
            ys.append(e0 + f * (e1 - e0))
            xs.append(n0 + (1 - f) * (n1 - n0))
    xs.append(grid.north_max + 50.0)
    ys.append(grid.east_max + 50.0)
    x = np.array(xs)
    y = np.array(ys)
    n = x.size
    return SessionView(
        name=name,
        utime=(1_335_000_000_000_000 + 250_000 * np.arange(n)).astype(np.int64),
        x_north=x,
        y_east=y,
        class_id=grid.classify(x, y),
        jpeg=Reader(n, prefix),
    )


@dataclass
class Run:
    grid: PlaceGrid
    database: SessionView
    queries: SessionView
    results: LocalizationResults
    detail: TrialDetail


def write_recording(run: Run, path: Path, **kw: object) -> Path:
    out = visualize(run.grid, run.database, run.queries, run.results, run.detail, path, **kw)  # type: ignore[arg-type]
    assert out == path
    return path


def chunks(path: Path, entity: str) -> list[Any]:
    """The chunks of one entity in a written recording."""
    return [c for c in RrdReader(path).store().stream().to_chunks() if c.entity_path == entity]


def column(path: Path, entity: str, column: str, *, static: bool) -> list[Any]:
    """Every row of ``column`` in the entity's static or temporal chunks, in ``query`` order."""
    rows: list[tuple[int, Any]] = []
    for c in chunks(path, entity):
        if c.is_static != static:
            continue
        batch = c.to_record_batch()
        if column not in batch.schema.names:
            continue
        values = batch.column(column).to_pylist()
        order = batch.column("query").to_pylist() if not static else list(range(len(values)))
        rows += list(zip(order, values, strict=True))
    return [v for _, v in sorted(rows, key=lambda t: t[0])]


def times_of(path: Path, entity: str, timeline: str) -> list[object]:
    """Every value of ``timeline`` in the entity's temporal (non-static) chunks."""
    return [
        v
        for c in chunks(path, entity)
        if not c.is_static  # type: ignore[attr-defined]
        for v in c.to_record_batch().column(timeline).to_pylist()  # type: ignore[attr-defined]
    ]
