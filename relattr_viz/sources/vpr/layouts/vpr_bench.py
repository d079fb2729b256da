"""The ``vpr-bench`` layout: VPR-Bench's ``<root>/ref/``, ``<root>/query/`` and
``<root>/ground_truth_new.npy``; a session is ``ref/`` or ``query/``, each reference image a place,
a query's place (its made-up position) its lowest matching reference, and its positives every
matching reference (``list`` positives; see :mod:`relattr_viz.sources.vpr.layouts`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from relattr_viz.errors import DatasetError, printable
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
    return (folder.parent / GROUND_TRUTH_NAME).is_file() and (folder.parent / "ref").is_dir()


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


def read_ground_truth(path: Path, n_queries: int, n_refs: int) -> list[tuple[int, ...]]:
    """Each query's matching reference indices (ascending; empty: none) from a VPR-Bench ground
    truth in a form that loads without unpickling (see the module docstring)."""
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
            raise DatasetError(
                "is a pickled object array (VPR-Bench's own format), and relattr-viz never unpickles a "
                "file (that can run code); save it once as plain integers: a (queries,) array of each "
                "query's reference index, or a (pairs, 2) array of (query index, reference index) rows",
                path,
            ) from None
        raise DatasetError(f"cannot be read as a .npy array: {exc}", path) from None
    except OSError as exc:
        raise DatasetError(f"cannot be read: {exc.strerror or exc}", path) from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "iu":
        kind = getattr(arr, "dtype", type(arr))
        raise DatasetError(f"holds {kind}, expected integer reference indices", path)
    if arr.ndim == 1:
        if arr.shape[0] != n_queries:
            raise DatasetError(
                f"holds {arr.shape[0]} reference indices but query/ has {n_queries} images", path
            )
        pairs = np.stack([np.arange(n_queries), arr.astype(np.int64)], axis=1)
    elif arr.ndim == 2 and arr.shape[1] == 2:
        pairs = arr.astype(np.int64)
    else:
        raise DatasetError(
            f"has shape {arr.shape}; expected (queries,) or (pairs, 2) integer reference indices", path
        )
    bad_q = (pairs[:, 0] < 0) | (pairs[:, 0] >= n_queries)
    bad_r = (pairs[:, 1] < 0) | (pairs[:, 1] >= n_refs)
    if bad_q.any() or bad_r.any():
        row = int(np.flatnonzero(bad_q | bad_r)[0])
        raise DatasetError(
            f"row {row} ({int(pairs[row, 0])}, {int(pairs[row, 1])}) is out of range: there are "
            f"{n_queries} queries and {n_refs} references",
            path,
        )
    found: list[set[int]] = [set() for _ in range(n_queries)]
    for q, r in pairs:
        found[int(q)].add(int(r))
    return [tuple(sorted(f)) for f in found]
