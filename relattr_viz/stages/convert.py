"""The convert stage: one session (NCLT, a VPR image folder or another layout) -> one MCAP
(:class:`ConvertRequest` -> :class:`~relattr_viz.conversion.options.ConvertSummary`).

Every check that can fail runs before any work, in the order the options are listed."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.pipeline import check_convert_paths, convert_session
from relattr_viz.grid import GridSpec
from relattr_viz.limits import resolve_workers
from relattr_viz.progress import StageProgress, for_stage
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.types import FrameSource

if TYPE_CHECKING:  # imported where used: convert without descriptors needs no torch
    from relattr_viz.conversion.describer import Describer

__all__ = ["ConvertRequest", "GridOptions", "SourceOptions", "run_convert"]


@dataclass(frozen=True)
class SourceOptions:
    """Where a session is: an NCLT dataset root or VPR folder, or NCLT's parts (see ``open_source``)."""

    root: Path | None = None
    fmt: str = "auto"
    session: str = ""
    images: Path | None = None
    tarball: Path | None = None
    groundtruth: Path | None = None
    condition: str = ""

    def open(self) -> FrameSource:
        return open_source(
            self.root,
            self.fmt,
            session=self.session,
            images=self.images,
            tarball=self.tarball,
            groundtruth=self.groundtruth,
            condition=self.condition,
        )


@dataclass(frozen=True)
class GridOptions:
    """The place-class grid as given in text (``COLSxROWS``, ``E0,E1,N0,N1``, a cell size)."""

    cells: str | None = None
    bounds: str | None = None
    cell_size: float | None = None

    def spec(self) -> GridSpec | None:
        """The grid asked for; None for the source's default."""
        if self.cells is None and self.bounds is None and self.cell_size is None:
            return None
        return GridSpec.parse(self.cells, self.bounds, self.cell_size)


@dataclass(frozen=True)
class ConvertRequest:
    """One convert: the session, the output, how to convert, and the model of the descriptors."""

    source: SourceOptions | FrameSource
    out: Path
    options: ConvertOptions = field(default_factory=ConvertOptions)
    grid: GridOptions = field(default_factory=GridOptions)
    model: Path | None = None  # None: the shipped default
    descriptors: bool = True
    force: bool = False


def run_convert(
    request: ConvertRequest,
    progress: StageProgress | None = None,
    *,
    describer: Describer | None = None,
) -> ConvertSummary:
    """Convert one session to ``request.out``; returns what was written and skipped.

    ``describer`` describes the frames in place of the model loaded from ``request.model`` (a
    many-session run gives each session task its pool of Ray actors); ``request.model`` then names
    the file the describer holds, for the checks. Progress is reported as stage ``convert <session>``.
    """
    resolve_workers(request.options.workers)
    source = request.source.open() if isinstance(request.source, SourceOptions) else request.source
    grid = request.grid.spec()
    options = request.options if grid is None else replace(request.options, grid=grid)
    options.validate()  # before loading the model
    model_file = None
    if request.descriptors:  # torch is imported only for descriptors
        model_file = request.model if request.model is not None else _default_model()
    check_convert_paths(source, request.out, options, model_file, force=request.force)
    if request.descriptors and describer is None:
        from relattr_viz.conversion.describer import load_describer

        describer = load_describer(request.model)
    return convert_session(
        source,
        request.out,
        options,
        model=describer if request.descriptors else None,
        force=request.force,
        progress=for_stage(progress, f"convert {source.session}"),
    )


def _default_model() -> Path:
    """The shipped model file (this imports torch)."""
    from relattr_viz.attributes.model import default_model_path

    return default_model_path()
