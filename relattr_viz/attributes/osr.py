"""The OSR (Outdoor Scene Recognition) images and their relative-attribute orderings.

Orderings: the category-level relative-attribute strengths of

    D. Parikh and K. Grauman, "Relative Attributes", ICCV 2011 (OSR, 6 attributes x 8 categories),

as transcribed in ``OSR_matrix`` of ``src/Dataset.py`` in ``zihangm/RAL_GNN`` (the code of Meng et
al., "Efficient Relative Attribute Learning using Graph Neural Networks", ECCV 2018); see
``../shared/data/osr/SOURCE.md``. Higher = more of the attribute; equal = a tie.

Images: Oliva & Torralba, "Modeling the shape of the scene", IJCV 2001 (and Lazebnik et al.,
CVPR 2006, for the 15-Scene copy). Accepted layouts, category names matched case-insensitively:

- ``<root>/gray_15scene/{train,test}/<Category>/*.jpg`` or ``<root>/{train,test}/<Category>/*.jpg``
  (the 15-Scene copy; ``train`` / ``test`` is recorded as each image's ``split``);
- ``<root>/<Category>/*.jpg`` (per-category folders, e.g. ``Coast``, ``InsideCity``);
- ``<root>/*.jpg`` with OSR file-name prefixes (``coast_*.jpg``, ``insidecity_*.jpg`` ...).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from relattr_viz.errors import DatasetError
from relattr_viz.imagesize import header_size
from relattr_viz.limits import MAX_FRAME_BYTES, MAX_FRAME_PIXELS
from relattr_viz.progress import StageProgress

__all__ = [
    "ATTRIBUTE_NAMES",
    "CITATION",
    "IMAGE_SUFFIXES",
    "OSR_CATEGORIES",
    "OSR_ORDERINGS",
    "Orderings",
    "OsrDataset",
    "OsrImage",
    "attribute_pairs",
    "load_images",
    "load_orderings_csv",
    "read_osr",
    "strength_table",
]

CITATION = (
    'D. Parikh and K. Grauman, "Relative Attributes", ICCV 2011 (OSR category orderings, as in '
    "OSR_matrix of zihangm/RAL_GNN src/Dataset.py, Meng et al., ECCV 2018); images: A. Oliva and "
    'A. Torralba, "Modeling the shape of the scene", IJCV 2001.'
)

#: The 8 OSR scene categories (OSR file-name prefixes), in the order of the orderings table.
OSR_CATEGORIES: tuple[str, ...] = (
    "coast",
    "forest",
    "highway",
    "insidecity",
    "mountain",
    "opencountry",
    "street",
    "tallbuilding",
)

#: The 6 attributes, in Parikh's order (the paper's natural, open, perspective, large-objects,
#: diagonal-plane, close-depth).
ATTRIBUTE_NAMES: tuple[str, ...] = (
    "natural",
    "open",
    "perspective",
    "size-large",
    "diagonal-plane",
    "depth-close",
)

#: attribute -> strength of each category in ``OSR_CATEGORIES`` order (higher = stronger).
OSR_ORDERINGS: dict[str, tuple[int, ...]] = {
    "natural": (4, 4, 3, 2, 4, 4, 2, 1),
    "open": (4, 1, 4, 2, 3, 4, 2, 1),
    "perspective": (2, 3, 4, 5, 3, 1, 6, 7),
    "size-large": (4, 1, 4, 3, 2, 2, 3, 5),
    "diagonal-plane": (3, 1, 5, 4, 2, 2, 4, 6),
    "depth-close": (1, 4, 4, 4, 2, 3, 4, 4),
}

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".pgm", ".tif", ".tiff")


@dataclass(frozen=True)
class Orderings:
    """Category-level attribute strengths: ``table[j, k]`` = strength of category k on attribute j."""

    attribute_names: tuple[str, ...]
    categories: tuple[str, ...]
    table: NDArray[np.int64]
    source: str = CITATION

    @staticmethod
    def default() -> Orderings:
        """The shipped Parikh & Grauman orderings."""
        return Orderings(ATTRIBUTE_NAMES, OSR_CATEGORIES, strength_table())


def strength_table() -> NDArray[np.int64]:
    """The shipped orderings as a ``(6, 8)`` int array (a fresh copy)."""
    return np.array([OSR_ORDERINGS[a] for a in ATTRIBUTE_NAMES], dtype=np.int64)


def load_orderings_csv(path: Path) -> Orderings:
    """Read an orderings CSV: header ``attribute,<cat>,...``; one row per attribute, integer strengths."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise DatasetError(f"cannot read the orderings CSV: {exc.strerror or exc}", path) from exc
    if len(rows) < 2:
        raise DatasetError("orderings CSV needs a header and at least one attribute row", path)
    header = [c.strip().lower() for c in rows[0]]
    cats = tuple(header[1:])
    unknown = sorted(set(cats) - set(OSR_CATEGORIES))
    if unknown or len(set(cats)) != len(cats):
        raise DatasetError(
            f"orderings CSV header has unknown or repeated categories {unknown}; "
            f"expected {list(OSR_CATEGORIES)}",
            path,
            1,
        )
    names: list[str] = []
    values: list[list[int]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DatasetError(f"expected {len(header)} fields, got {len(row)}", path, lineno)
        try:
            values.append([int(c) for c in row[1:]])
        except ValueError:
            raise DatasetError("strengths must be integers", path, lineno) from None
        names.append(row[0].strip())
    # Reorder the columns into OSR_CATEGORIES order when all 8 are present.
    table = np.array(values, dtype=np.int64)
    if set(cats) == set(OSR_CATEGORIES):
        table = table[:, [cats.index(c) for c in OSR_CATEGORIES]]
        cats = OSR_CATEGORIES
    return Orderings(tuple(names), cats, table, source=str(path))


@dataclass(frozen=True)
class OsrImage:
    """One image file: its path, OSR category and split (``train`` / ``test`` / ``""`` if none)."""

    path: Path
    category: str
    split: str = ""


@dataclass(frozen=True)
class OsrDataset:
    """The images found under ``root`` and the layout they were found in."""

    root: Path
    layout: str
    images: tuple[OsrImage, ...]
    categories: tuple[str, ...] = OSR_CATEGORIES
    counts: dict[str, int] = field(default_factory=dict)

    def category_index(self) -> NDArray[np.int64]:
        """Index into ``categories`` of each image."""
        lookup = {c: i for i, c in enumerate(self.categories)}
        return np.array([lookup[im.category] for im in self.images], dtype=np.int64)


def _normalise(name: str) -> str:
    return name.lower().replace("_", "").replace("-", "").replace(" ", "")


def _category_of_folder(folder: Path) -> str:
    key = _normalise(folder.name)
    if key not in OSR_CATEGORIES:
        raise DatasetError(
            f"unknown OSR category folder {folder.name!r}; expected one of (any case) "
            + ", ".join(OSR_CATEGORIES),
            folder,
        )
    return key


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _read_category_folders(folder: Path, split: str) -> list[OsrImage]:
    out: list[OsrImage] = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        cat = _category_of_folder(sub)
        out.extend(OsrImage(p, cat, split) for p in _images_in(sub))
    return out


def read_osr(root: Path) -> OsrDataset:
    """Find the OSR images under ``root`` (see the module docstring for the layouts)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError("OSR folder not found", root)
    base = root / "gray_15scene" if (root / "gray_15scene").is_dir() else root
    images: list[OsrImage]
    if (base / "train").is_dir() or (base / "test").is_dir():
        layout = "split-folders"
        images = []
        for split in ("train", "test"):
            if (base / split).is_dir():
                images.extend(_read_category_folders(base / split, split))
    elif any(p.is_dir() and not p.name.startswith(".") for p in base.iterdir()):
        layout = "category-folders"
        images = _read_category_folders(base, "")
    else:
        layout = "flat"
        images = []
        for p in _images_in(base):
            prefix = p.name.split("_", 1)[0].lower()
            if "_" not in p.name or prefix not in OSR_CATEGORIES:
                raise DatasetError(
                    f"file {p.name!r} has no OSR category prefix; expected <category>_*.jpg with "
                    "category one of " + ", ".join(OSR_CATEGORIES),
                    base,
                )
            images.append(OsrImage(p, prefix, ""))
    if not images:
        raise DatasetError("no OSR images found", base)
    counts = {c: sum(1 for im in images if im.category == c) for c in OSR_CATEGORIES}
    return OsrDataset(base, layout, tuple(images), OSR_CATEGORIES, counts)


def _read_gray(path: Path) -> NDArray[np.uint8] | None:
    """A gray image read through Python (any file name, UTF-8 or not), or None if unreadable.

    OpenCV's own file reading takes a C string: a name that is not UTF-8 crashes it.
    """
    try:
        if path.stat().st_size > MAX_FRAME_BYTES:
            return None
        data = np.fromfile(path, dtype=np.uint8)
        claimed = header_size(data[:65536].tobytes())
        if claimed is not None and claimed[0] * claimed[1] > MAX_FRAME_PIXELS:
            return None  # never decoded: a small file may claim gigabytes of pixels
        img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    except (OSError, ValueError, MemoryError, cv2.error):  # e.g. a header claiming 2^31 pixels
        return None
    return None if img is None else np.asarray(img, dtype=np.uint8)


def load_images(
    images: Sequence[OsrImage],
    progress: StageProgress | None = None,
) -> tuple[list[NDArray[np.uint8]], list[int], list[Path]]:
    """Read images as gray uint8. Returns (arrays, indices kept, paths skipped as unreadable)."""
    arrays: list[NDArray[np.uint8]] = []
    kept: list[int] = []
    skipped: list[Path] = []
    for i, im in enumerate(images):
        arr = _read_gray(im.path)
        if arr is None or arr.ndim != 2 or arr.size == 0:
            skipped.append(im.path)
        else:
            arrays.append(np.asarray(arr, dtype=np.uint8))
            kept.append(i)
        if progress is not None and (i + 1) % 200 == 0:
            progress("read", i + 1, len(images))
    return arrays, kept, skipped


def attribute_pairs(
    category_idx: NDArray[np.int64], strengths: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """All ordered pairs (i, k) of images with strength[cat[i]] > strength[cat[k]] (one attribute).

    ``strengths`` is one row of an orderings table (per category). Pairs of equal strength (ties,
    including same-category pairs) are excluded.
    """
    s = strengths[category_idx]
    hi, lo = np.nonzero(s[:, None] > s[None, :])
    return hi.astype(np.int64), lo.astype(np.int64)
