"""Descriptors computed elsewhere, brought to two converted sessions (``--ext NAME=FILE``).

An :class:`~relattr_viz.runs.descriptor_files.ExternalSpec` names one descriptor and its file
(one file for both sessions, as hloc writes one global-features file for all its images) or its
two files (the database's, then the queries'). :func:`attach_external` reads them
(:mod:`.descriptor_files`), finds every frame of each session by its source file name (the
name each frame keeps from convert, as ``--save-rankings`` gives it), and returns the sessions
with the vectors added to their descriptor sets, ranked by the ``ext-<name>`` methods
(:func:`~relattr_viz.localization.methods.external_methods`).

A frame matches the file's entry of its own name, or else the one entry whose name ends in
``/<its name>`` (hloc names images by their path under its image folder:
``database/img.jpg``). Refused, in one line naming the file, before any work: a name that is
missing, twice in a file, a dimension that differs between the two files, NaN or infinite rows,
a file whose names match none of a session's frames (another session's file), one file for two
sessions that share frame names, and anything :func:`read_descriptor_file` refuses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError, option_flag, printable
from relattr_viz.runs.descriptor_files import DescriptorFile, ExternalSpec, read_descriptor_file
from relattr_viz.runs.sessions import LoadedSession, file_sha256

__all__ = ["attach_external", "describe_external", "match_rows"]


def _suffixes(names: Sequence[str]) -> dict[str, int]:
    """Each trailing path of each name (``b/c.jpg``, ``c.jpg`` of ``a/b/c.jpg``) -> its row;
    -1 where two names share one."""
    out: dict[str, int] = {}
    for i, n in enumerate(names):
        parts = n.split("/")
        for k in range(1, len(parts)):
            tail = "/".join(parts[k:])
            out[tail] = -1 if tail in out and out[tail] != i else i
    return out


def match_rows(frames: Sequence[str], entries: Sequence[str]) -> npt.NDArray[np.int64]:
    """For each frame name, the row of its entry among ``entries`` (module doc), -1 when none."""
    exact = {n: i for i, n in enumerate(entries)}
    tails: dict[str, int] | None = None
    out = np.full(len(frames), -1, dtype=np.int64)
    for i, name in enumerate(frames):
        row = exact.get(name)
        if row is None:
            tails = _suffixes(entries) if tails is None else tails
            row = tails.get(name, -1)
        out[i] = row
    return out


def _rows_of(session: LoadedSession, file: DescriptorFile, role: str) -> npt.NDArray[np.int64]:
    frames = [session.name(r) for r in range(len(session.descriptors))]
    rows = match_rows(frames, file.names)
    missing = np.flatnonzero(rows < 0)
    if missing.size == len(frames):
        raise DatasetError(
            f"names none of the {len(frames)} frames of the {role} session {session.session!r} "
            f"(its first entry {file.names[0]!r}, the session's first frame {frames[0]!r}): "
            "a file of another session?",
            file.path,
        )
    if missing.size:
        raise DatasetError(
            f"lacks {missing.size} of the {len(frames)} frames of the {role} session "
            f"{session.session!r} (first missing: {frames[int(missing[0])]!r})",
            file.path,
        )
    return rows


def _shared_names(db: LoadedSession, q: LoadedSession, path: Path) -> None:
    names = {db.name(r) for r in range(len(db.descriptors))}
    shared = [q.name(r) for r in range(len(q.descriptors)) if q.name(r) in names]
    if shared:
        raise DatasetError(
            f"is one file for two sessions that share {len(shared)} frame name(s) (first: "
            f"{shared[0]!r}); give each session its own: {option_flag('ext')} NAME=DB_FILE,QUERY_FILE",
            path,
        )


def _with(session: LoadedSession, name: str, vectors: npt.NDArray[Any]) -> LoadedSession:
    """``session`` with ``vectors`` as its imported descriptor ``name`` (the file it holds open
    is kept)."""
    ds = session.descriptors
    external = {**(ds.external or {}), name: vectors}
    out = dataclasses.replace(session, descriptors=dataclasses.replace(ds, external=external))
    held = session.__dict__.get("_held")
    if held is not None:
        object.__setattr__(out, "_held", held)
    return out


def attach_external(
    db: LoadedSession, q: LoadedSession, specs: Sequence[ExternalSpec]
) -> tuple[LoadedSession, LoadedSession]:
    """Both sessions with every imported descriptor of ``specs`` added (module doc)."""
    seen = [s.name for s in specs]
    twice = sorted({n for n in seen if seen.count(n) > 1})
    if twice:
        raise ConfigError(f"names the descriptor {twice[0]} twice", option="ext")
    for spec in specs:
        files = [read_descriptor_file(f) for f in spec.files]
        db_file, q_file = files[0], files[-1]
        if len(files) == 1:
            _shared_names(db, q, db_file.path)
        elif db_file.dim != q_file.dim:
            raise DatasetError(
                f"has {q_file.dim}-D descriptors, the database's file {db_file.path} {db_file.dim}-D",
                q_file.path,
            )
        db_rows, q_rows = _rows_of(db, db_file, "database"), _rows_of(q, q_file, "query")
        db, q = _with(db, spec.name, db_file.vectors[db_rows]), _with(q, spec.name, q_file.vectors[q_rows])
    return db, q


def describe_external(specs: Sequence[ExternalSpec], db: LoadedSession) -> list[dict[str, Any]]:
    """What the results file says of each import: its name, dimensions, dtype and files (path
    and sha256)."""
    out = []
    for spec in specs:
        vectors = (db.descriptors.external or {})[spec.name]
        files = [{"path": printable(str(f.resolve())), "sha256": file_sha256(f)} for f in spec.files]
        out.append(
            {"name": spec.name, "dim": int(vectors.shape[1]), "dtype": str(vectors.dtype), "files": files}
        )
    return out
