"""The ``vpr-bench`` layout: VPR-Bench's ``<root>/ref/``, ``<root>/query/`` and
``<root>/ground_truth_new.npy``; a session is ``ref/`` or ``query/``, each reference image a place,
a query's place (its made-up position) its lowest matching reference, and its positives every
matching reference (``list`` positives; see :mod:`relattr_viz.sources.vpr.layouts`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from relattr_viz.errors import DatasetError, printable
from relattr_viz.infiles import NpyHeader, read_npy
from relattr_viz.limits import MAX_GROUND_TRUTH_BYTES
from relattr_viz.positive_kinds import LIST
from relattr_viz.sources.vpr.layouts.scan import scan, stem
from relattr_viz.sources.vpr.layouts.session import PlaceImage, PlaceLayoutSource

__all__ = [
    "GROUND_TRUTH_NAME",
    "SKIP_NO_MATCH",
    "is_vpr_bench_session",
    "read_ground_truth",
    "vpr_bench_session",
]

GROUND_TRUTH_NAME = "ground_truth_new.npy"
#: skip reason of a VPR-Bench query that the ground truth gives no reference
SKIP_NO_MATCH = "no matching reference in the ground truth"


def is_vpr_bench_session(folder: Path) -> bool:
    """Whether ``folder`` (named ``ref`` or ``query``) lies in a VPR-Bench dataset root."""
    gt = folder.parent / GROUND_TRUTH_NAME
    # any entry of that name (a FIFO or a folder too): it is read, and refused there, not ignored
    return (gt.exists() or gt.is_symlink()) and (folder.parent / "ref").is_dir()


def vpr_bench_session(folder: Path) -> PlaceLayoutSource:
    """A VPR-Bench session (``ref/`` or ``query/``); DatasetError for the root itself."""
    if (folder / GROUND_TRUTH_NAME).is_file():
        raise DatasetError(
            "is a VPR-Bench dataset root, not one session: convert ref/ and query/ one at a time "
            f"({printable(str(folder / 'ref'))}, {printable(str(folder / 'query'))})",
            folder,
        )
    root = folder.parent
    refs, _ = scan(root / "ref")
    if not refs:
        raise DatasetError("VPR-Bench ref/ folder holds no images", root / "ref")
    places = tuple(stem(n) for n in refs)
    if folder.name == "ref":
        files = tuple(PlaceImage(folder / n, k, n) for k, n in enumerate(refs))
        session = printable(f"{root.resolve().name}/ref")
        return PlaceLayoutSource(
            folder, folder, session, "vpr-bench", files, places, positives=LIST, side="references"
        )
    queries, _ = scan(folder)
    if not queries:
        raise DatasetError("VPR-Bench query/ folder holds no images", folder)
    match = read_ground_truth(root / GROUND_TRUTH_NAME, len(queries), len(refs))
    files = tuple(PlaceImage(folder / n, match[i][0], n, match[i]) for i, n in enumerate(queries) if match[i])
    skipped = tuple((folder / n, SKIP_NO_MATCH) for i, n in enumerate(queries) if not match[i])
    several = sum(len(m) > 1 for m in match)
    notes = (f"{several} queries have several correct references, all positives",) if several else ()
    session = printable(f"{root.resolve().name}/query")
    return PlaceLayoutSource(
        folder, folder, session, "vpr-bench", files, places, notes, skipped, positives=LIST, side="queries"
    )


def _check_header(header: NpyHeader, n_queries: int, path: Path) -> None:
    """The ground truth's dtype and shape, checked from its header before its data are read."""
    if header.dtype.hasobject:
        raise DatasetError(
            "is a pickled object array (VPR-Bench's own format), and relattr-viz never unpickles a "
            "file (that can run code); save it once as plain integers: a (queries,) array of each "
            "query's reference index, or a (pairs, 2) array of (query index, reference index) rows",
            path,
        )
    if header.dtype.kind not in "iu":
        raise DatasetError(f"holds {header.dtype}, expected integer reference indices", path)
    shape = header.shape
    if len(shape) == 1 and shape[0] != n_queries:
        raise DatasetError(f"holds {shape[0]} reference indices but query/ has {n_queries} images", path)
    if not (len(shape) == 1 or (len(shape) == 2 and shape[1] == 2)):
        raise DatasetError(
            f"has shape {shape}; expected (queries,) or (pairs, 2) integer reference indices", path
        )


def read_ground_truth(path: Path, n_queries: int, n_refs: int) -> list[tuple[int, ...]]:
    """Each query's matching reference indices (ascending; empty: none) from a VPR-Bench ground
    truth in a form that loads without unpickling (see the module docstring). The ``.npy`` header
    is read and checked first (:func:`~relattr_viz.infiles.read_npy`): a regular file of at most
    :data:`~relattr_viz.limits.MAX_GROUND_TRUTH_BYTES`, whose declared size is what it holds."""
    arr = read_npy(
        path, DatasetError, MAX_GROUND_TRUTH_BYTES, lambda header: _check_header(header, n_queries, path)
    )
    # the indices are checked in their own dtype (a uint64 of 2**64 - 1 is not -1), then made int64
    if arr.ndim == 1:
        queries, refs = np.arange(n_queries), arr
    else:
        queries, refs = arr[:, 0], arr[:, 1]
    bad = (queries < 0) | (queries >= n_queries) | (refs < 0) | (refs >= n_refs)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"row {row} ({int(queries[row])}, {int(refs[row])}) is out of range: there are "
            f"{n_queries} queries and {n_refs} references",
            path,
        )
    pairs = np.stack([queries.astype(np.int64), refs.astype(np.int64)], axis=1)
    found: list[set[int]] = [set() for _ in range(n_queries)]
    for q, r in pairs:
        found[int(q)].add(int(r))
    return [tuple(sorted(f)) for f in found]
