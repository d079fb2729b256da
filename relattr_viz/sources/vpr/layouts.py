"""The common place-recognition layouts whose images carry no position, read as sessions.

Recognised layouts (:func:`detect_layout`; :data:`LAYOUTS` says them in one line):

- ``place-folders``: place = subfolder. ``<root>/<place>/*.jpg``, or with condition folders
  ``<root>/<place>/<condition>/*.jpg`` (e.g. ``webcams-daynight/<camera>/{day,night}``); a session is
  one condition of every place (``condition``), the root is what is given.
- ``same-name``: the same file name is the same place across condition folders,
  ``<root>/<condition>/<name>.jpg`` (Nordland's seasons, GardensPoint's ``day_left``/``night_right``);
  a session is one condition folder, its places the file names (without extension) of all the
  condition folders beside it.
- ``vpr-bench``: VPR-Bench's dataset folders, ``<root>/ref/``, ``<root>/query/`` and
  ``<root>/ground_truth_new.npy``; a session is ``ref/`` or ``query/``. Each reference image is a
  place; a query's place is its first (lowest-index) matching reference. Indices count the images
  of each folder sorted by file name. The ground truth is read with ``allow_pickle=False`` only:
  VPR-Bench writes it as a pickled object array, which is refused (unpickling can run code); a
  plain integer array is accepted: ``(queries,)``, each query's reference index, or ``(pairs, 2)``,
  rows of (query index, reference index).

None of these gives positions: each place gets its own cell of a made-up grid (place ``k`` of the
dataset's sorted places at the centre of cell ``k``, cells of :data:`CELL_M` metres) and its own
made-up position there; times are synthetic, one second apart. The summary and the metadata
(``positions: made-up``, ``places``) say so. A session converted with ``--grid-from`` takes its
places' cells from the reference's ``places`` list, so a query session and its database agree.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.errors import DatasetError, printable
from relattr_viz.geo import UtmFrame
from relattr_viz.grid import PlaceGrid
from relattr_viz.limits import MAX_FRAME_BYTES
from relattr_viz.sources.types import (
    SKIP_TOO_LARGE,
    OpenedSession,
    PosedFrame,
    RawFrame,
    SessionReference,
    check_reference_format,
)
from relattr_viz.sources.vpr.names import IMAGE_EXTENSIONS, is_vpr_name

if TYPE_CHECKING:
    from relattr_viz.conversion.options import ConvertOptions

__all__ = [
    "CELL_M",
    "GROUND_TRUTH_NAME",
    "LAYOUTS",
    "SKIP_NO_MATCH",
    "PlaceLayoutSource",
    "detect_layout",
    "made_up_grid",
]

#: side of a made-up cell (metres): one place per cell
CELL_M = 10.0
GROUND_TRUTH_NAME = "ground_truth_new.npy"
#: skip reason of a VPR-Bench query that the ground truth gives no reference
SKIP_NO_MATCH = "no matching reference in the ground truth"
STEP_US = 1_000_000
_NCLT_ONLY = frozenset({"camera", "undistort_map", "max_gap_s"})

LAYOUTS = (
    "recognised layouts: an NCLT dataset root (images/, ground_truth/; with --session DATE); a VPR "
    "image folder (names @UTM_east@UTM_north@...@.jpg); place = subfolder (<root>/<place>/"
    "[<condition>/]*.jpg, with --condition); same file name = same place across condition folders "
    "(<root>/<condition>/<name>.jpg, e.g. Nordland, GardensPoint); VPR-Bench (<root>/ref/, "
    f"<root>/query/, <root>/{GROUND_TRUTH_NAME})"
)


@dataclass(frozen=True)
class PlaceImage:
    """One image of a session and the index of its place among the dataset's places."""

    path: Path
    place: int
    name: str  # relative to the session folder (or root), as stored in the MCAP


def made_up_grid(places: int) -> PlaceGrid:
    """The grid of ``places`` made-up cells: as square as it can be, :data:`CELL_M` a side."""
    cols = max(1, math.ceil(math.sqrt(places)))
    rows = max(1, math.ceil(places / cols))
    return PlaceGrid(0.0, cols * CELL_M, 0.0, rows * CELL_M, cols, rows)


def _made_up_position(place: int, grid: PlaceGrid) -> tuple[float, float]:
    """(x north, y east) of the centre of cell ``place``."""
    row, col = divmod(place, grid.cols)
    return ((row + 0.5) * CELL_M, (col + 0.5) * CELL_M)


@dataclass(frozen=True)
class PlaceLayoutSource:
    """A session of one of the layouts above (see the module docstring)."""

    folder: Path  # the session's images (for messages)
    root: Path  # the dataset root that the layout was recognised in
    session: str
    layout: str
    files: tuple[PlaceImage, ...]
    places: tuple[str, ...]
    notes: tuple[str, ...] = ()
    skipped: tuple[tuple[Path, str], ...] = ()  # images that are seen but not kept, with the reason

    @property
    def images(self) -> Path:
        return self.folder

    def inputs(self) -> list[tuple[str, Path]]:
        return [("image folder", self.root)]

    def open(self, options: ConvertOptions, reference: SessionReference | None = None) -> OpenedSession:
        """Made-up positions (one cell per place), synthetic times, no GPS."""
        if options.undistort_map is not None:
            from relattr_viz.errors import ConfigError

            raise ConfigError("applies to NCLT sessions only, not to an image folder", option="undistort_map")
        index = {name: k for k, name in enumerate(self.places)}
        places = self.places
        grid = made_up_grid(len(places))
        origin = "this dataset's places"
        if reference is not None:
            check_reference_format(reference, "vpr", "an image folder")
            theirs = reference.metadata.get("places")
            if reference.metadata.get("positions") != "made-up" or not isinstance(theirs, list):
                raise DatasetError(
                    f"{printable(str(reference.path))} has real positions, so its grid cannot place the "
                    f"images of a {self.layout} layout; convert both sessions from one layout",
                    self.folder,
                )
            theirs_index = {str(n): k for k, n in enumerate(theirs)}
            missing = [p for p in {self.places[f.place] for f in self.files} if p not in theirs_index]
            if missing:
                raise DatasetError(
                    f"{len(missing)} place(s) are not among the {len(theirs)} places of "
                    f"{printable(str(reference.path))} (first: {printable(sorted(missing)[0])})",
                    self.folder,
                )
            index = theirs_index
            places = tuple(str(n) for n in theirs)
            grid = reference.grid
            origin = f"the places of {printable(str(reference.path))}"
        own = [index[self.places[f.place]] for f in self.files]
        seen = len(set(own))
        notes = [
            f"layout: {self.layout} ({seen} places here, {len(places)} in all)",
            f"positions: made up, the layout has none: each place its own {CELL_M:g} m cell and a "
            f"position at its centre, in the order of {origin}",
            "time: synthetic, one second apart",
            *self.notes,
        ]
        metadata: dict[str, Any] = {
            "format": "vpr",
            "layout": self.layout,
            "positions": "made-up",
            "places": list(places),
            "source_images": printable(str(self.folder)),
            "time_source": "synthetic",
            "orientation": "identity",
            "gps_source": "none",
            "local_origin_from": "this session" if reference is None else printable(str(reference.path)),
        }
        return OpenedSession(
            frames=self._frames(own, grid),
            total=len(self.files) + len(self.skipped),
            geo=UtmFrame(0.0, 0.0, None, True),
            default_bounds=(grid.east_min, grid.east_max, grid.north_min, grid.north_max),
            default_grid=grid,
            metadata=metadata,
            unused_options=_NCLT_ONLY,
            notes=notes,
            place_labels=True,
        )

    def _frames(self, own: Sequence[int], grid: PlaceGrid) -> Iterator[PosedFrame]:
        quat = np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float64)
        k = 0
        for f, place in zip(self.files, own, strict=True):
            k += 1
            x, y = _made_up_position(place, grid)
            raw = RawFrame(utime=k * STEP_US, source=printable(str(f.path)), path=f.path, name=f.name)
            if _too_large(f.path):
                raw = RawFrame(utime=k * STEP_US, source=raw.source, problem=SKIP_TOO_LARGE, name=f.name)
            yield PosedFrame(raw=raw, xyz=np.array([x, y, 0.0], dtype=np.float64), quat_xyzw=quat)
        for path, why in self.skipped:
            k += 1
            raw = RawFrame(utime=k * STEP_US, source=printable(str(path)), path=path, name=path.name)
            yield PosedFrame(raw=raw, skip=why)


def _too_large(path: Path) -> bool:
    try:
        return path.stat().st_size > MAX_FRAME_BYTES
    except OSError:
        return False


# -- recognising a layout ---------------------------------------------------------------------------


def _is_image(name: str) -> bool:
    return PurePath(name).suffix.lower() in IMAGE_EXTENSIONS and not name.startswith(".")


def _scan(folder: Path) -> tuple[list[str], list[str]]:
    """(sorted image file names, sorted subfolder names) of ``folder``; empty when unreadable."""
    images: list[str] = []
    dirs: list[str] = []
    try:
        with os.scandir(folder) as it:
            for e in it:
                try:
                    if e.is_dir():
                        if not e.name.startswith("."):
                            dirs.append(e.name)
                    elif e.is_file() and _is_image(e.name):
                        images.append(e.name)
                except OSError:
                    continue
    except OSError:
        return [], []
    return sorted(images), sorted(dirs)


def _stem(name: str) -> str:
    return PurePath(name).stem


def detect_layout(folder: Path, condition: str = "") -> PlaceLayoutSource | None:
    """The layout session at ``folder`` (see the module docstring), None when none is recognised.

    DatasetError when ``folder`` is part of a layout but not a session of it (one place's folder,
    a VPR-Bench root), naming what to convert instead.
    """
    folder = Path(folder)
    images, dirs = _scan(folder)
    if (folder / GROUND_TRUTH_NAME).is_file() or (
        folder.name in ("ref", "query") and _vpr_bench_root(folder)
    ):
        return _vpr_bench(folder)
    if dirs and not images:
        found = _place_folders(folder, dirs, condition)
        if found is not None:
            return found
    if images and not any(is_vpr_name(n) for n in images):
        _refuse_part_of_place_folders(folder)
        return _same_name(folder, images)
    return None


def _vpr_bench_root(folder: Path) -> bool:
    return (folder.parent / GROUND_TRUTH_NAME).is_file() and (folder.parent / "ref").is_dir()


def _place_folders(root: Path, dirs: list[str], condition: str) -> PlaceLayoutSource | None:
    """``<root>/<place>/[<condition>/]*.jpg`` with at least two places; None when it is not that."""
    direct: dict[str, list[str]] = {}
    by_condition: dict[str, dict[str, list[str]]] = {}
    for place in dirs:
        imgs, subs = _scan(root / place)
        if imgs:
            direct[place] = imgs
        for sub in subs:
            sub_imgs, _ = _scan(root / place / sub)
            if sub_imgs:
                by_condition.setdefault(sub, {})[place] = sub_imgs
    if by_condition and not direct:
        places = sorted({p for per in by_condition.values() for p in per})
        if len(places) < 2:
            return None
        conditions = sorted(by_condition)
        if not condition:
            if len(conditions) > 1:
                raise DatasetError(
                    f"holds {len(places)} places (subfolders), each with condition folders "
                    f"({', '.join(printable(c) for c in conditions[:8])}): one condition is one session; "
                    f"give --condition {printable(conditions[0])}",
                    root,
                )
            condition = conditions[0]
        if condition not in by_condition:
            raise DatasetError(
                f"no place has a {printable(condition)!r} folder; the conditions are "
                f"{', '.join(printable(c) for c in conditions[:8])}",
                root,
            )
        chosen = by_condition[condition]
        files = [
            PlaceImage(root / p / condition / n, places.index(p), f"{p}/{condition}/{n}")
            for p in places
            for n in chosen.get(p, [])
        ]
        lacking = len(places) - len(chosen)
        notes = (f"{lacking} places have no {condition}/ folder",) if lacking else ()
        return PlaceLayoutSource(
            folder=root,
            root=root,
            session=printable(f"{root.resolve().name}/{condition}"),
            layout="place-folders",
            files=tuple(files),
            places=tuple(places),
            notes=notes,
        )
    if direct and len(direct) >= 2 and not by_condition:
        if condition:
            raise DatasetError(
                "holds one folder of images per place, without condition folders: --condition does not apply",
                root,
            )
        places = sorted(direct)
        files = [PlaceImage(root / p / n, k, f"{p}/{n}") for k, p in enumerate(places) for n in direct[p]]
        return PlaceLayoutSource(
            folder=root,
            root=root,
            session=printable(root.resolve().name),
            layout="place-folders",
            files=tuple(files),
            places=tuple(places),
        )
    return None


def _refuse_part_of_place_folders(folder: Path) -> None:
    """DatasetError when ``folder`` is one place's condition folder of a place = subfolder dataset."""
    place = folder.parent
    root = place.parent
    if root == place:
        return
    _, conditions = _scan(place)
    here = {c for c in conditions if _scan(place / c)[0]}

    def alike(p: str) -> bool:  # another place with this condition (and others of this place's)
        if p == place.name or not (root / p / folder.name).is_dir():
            return False
        return len(here) < 2 or len(here & set(_scan(root / p)[1])) >= 2

    others = [p for p in _scan(root)[1] if alike(p)]
    if len(others) >= 2:
        raise DatasetError(
            f"is the {printable(folder.name)!r} folder of one place ({printable(place.name)}) of a "
            f"place = subfolder dataset ({len(others) + 1} places); convert that condition of every "
            f"place at once: relattr-viz convert {printable(str(root))} --condition {printable(folder.name)}",
            folder,
        )


def _same_name(folder: Path, images: list[str]) -> PlaceLayoutSource | None:
    """``<root>/<condition>/<name>``: this folder's names recur in a sibling condition folder."""
    root = folder.parent
    _, siblings = _scan(root)
    stems = {_stem(n) for n in images}
    all_stems = set(stems)
    matched = False
    for s in siblings:
        if s == folder.name:
            continue
        theirs, _ = _scan(root / s)
        other = {_stem(n) for n in theirs}
        if other and len(stems & other) * 2 >= min(len(stems), len(other)):
            matched = True
            all_stems |= other
    if not matched:
        return None
    places = sorted(all_stems)
    index = {p: k for k, p in enumerate(places)}
    files = [PlaceImage(folder / n, index[_stem(n)], n) for n in images]
    return PlaceLayoutSource(
        folder=folder,
        root=folder,
        session=printable(f"{root.resolve().name}/{folder.name}"),
        layout="same-name",
        files=tuple(files),
        places=tuple(places),
    )


def _vpr_bench(folder: Path) -> PlaceLayoutSource:
    """A VPR-Bench session (``ref/`` or ``query/``); DatasetError for the root itself."""
    if (folder / GROUND_TRUTH_NAME).is_file():
        raise DatasetError(
            "is a VPR-Bench dataset root, not one session: convert ref/ and query/ one at a time "
            f"({printable(str(folder / 'ref'))}, {printable(str(folder / 'query'))})",
            folder,
        )
    root = folder.parent
    refs, _ = _scan(root / "ref")
    if not refs:
        raise DatasetError("VPR-Bench ref/ folder holds no images", root / "ref")
    places = tuple(_stem(n) for n in refs)
    if folder.name == "ref":
        files = tuple(PlaceImage(folder / n, k, n) for k, n in enumerate(refs))
        return PlaceLayoutSource(
            folder, folder, printable(f"{root.resolve().name}/ref"), "vpr-bench", files, places
        )
    queries, _ = _scan(folder)
    if not queries:
        raise DatasetError("VPR-Bench query/ folder holds no images", folder)
    match = read_ground_truth(root / GROUND_TRUTH_NAME, len(queries), len(refs))
    files = tuple(PlaceImage(folder / n, int(match[i]), n) for i, n in enumerate(queries) if match[i] >= 0)
    skipped = tuple((folder / n, SKIP_NO_MATCH) for i, n in enumerate(queries) if match[i] < 0)
    return PlaceLayoutSource(
        folder, folder, printable(f"{root.resolve().name}/query"), "vpr-bench", files, places, (), skipped
    )


def read_ground_truth(path: Path, n_queries: int, n_refs: int) -> np.ndarray[Any, np.dtype[np.int64]]:
    """Each query's place (its lowest matching reference index, -1: none) from a VPR-Bench
    ground truth in a form that loads without unpickling (see the module docstring)."""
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
    match = np.full(n_queries, -1, dtype=np.int64)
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
    for q, r in pairs:
        if match[q] < 0 or r < match[q]:
            match[q] = r
    return match
