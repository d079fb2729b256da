"""What a converted session was made from, as the files are now: a digest of every input file's
name, size and modification time.

convert stores it in the output's metadata (``inputs``), and a many-session rerun compares it with
the inputs as they are when it runs (:func:`~relattr_viz.cluster.verify.check_output`): an image
added, removed, rewritten or touched, a ground truth edited, another ``--grid-from`` session or
undistortion map, and the existing output no longer counts as done. Names, sizes and times are
read from the file system only (no file is read), so the check costs a listing, not a conversion.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["inputs_digest"]


def _files(root: Path) -> Iterator[tuple[str, os.stat_result]]:
    """Every regular file at or under ``root`` (symlinks followed to files, not into folders),
    with its path relative to ``root``, in a fixed order."""
    try:
        st = root.stat()
    except OSError:
        return
    if not stat.S_ISDIR(st.st_mode):
        if stat.S_ISREG(st.st_mode):
            yield "", st
        return
    for folder, dirs, names in os.walk(root):
        dirs.sort()
        for name in sorted(names):
            p = Path(folder, name)
            try:
                fst = p.stat()
            except OSError:
                continue  # a dangling link: no input
            if stat.S_ISREG(fst.st_mode):
                yield os.path.relpath(p, root), fst


def inputs_digest(inputs: Sequence[tuple[str, Path]]) -> dict[str, Any]:
    """``{"files", "bytes", "sha256"}`` over the ``(what, path)`` inputs: each file's role, path
    below its input, size and modification time (nanoseconds)."""
    digest = hashlib.sha256()
    files = size = 0
    for what, path in inputs:
        for rel, st in _files(Path(path)):
            entry = f"{what}\0{rel}\0{st.st_size}\0{st.st_mtime_ns}\n"
            digest.update(entry.encode("utf-8", "surrogateescape"))
            files += 1
            size += st.st_size
    return {"files": files, "bytes": size, "sha256": digest.hexdigest()}
