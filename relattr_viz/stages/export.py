"""The export stage: one converted session -> its descriptors in hloc's global-features HDF5,
``.npz`` or ``.npy`` + names (:class:`ExportRequest` -> the files written;
:mod:`relattr_viz.runs.export` holds the formats)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from relattr_viz.atomic import check_distinct, check_output_path

__all__ = ["ExportRequest", "run_export"]


@dataclass(frozen=True)
class ExportRequest:
    """The session to export, the file to write (its suffix picks the format) and the descriptor
    that hloc reads as ``global_descriptor`` (``features`` or ``scores``)."""

    session: Path
    out: Path
    descriptor: str = "features"
    force: bool = False


def run_export(request: ExportRequest) -> list[Path]:
    """Check the outputs (never the input, free or ``force``) before reading, then export."""
    from relattr_viz.runs.export import export_outputs, export_session
    from relattr_viz.runs.sessions import load_session

    outputs = export_outputs(request.out)
    check_distinct([("export", p) for p in outputs], [("session MCAP", request.session)])
    for path in outputs:
        check_output_path(path, force=request.force)
    return export_session(load_session(request.session), request.out, request.descriptor, request.force)
