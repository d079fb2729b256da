"""Turning a stored Ladybug3 image into the frame the project keeps.

Order matters: NCLT's undistortion maps refer to the stored orientation, so a frame is decoded,
undistorted (optional), rotated 90 degrees clockwise to upright, resized (optional), made grayscale
(optional), and JPEG-encoded. The upright image is returned beside its JPEG, so that the
attribute model's input is made from it without decoding the frame twice.

These functions run in worker processes: they are pure, take plain values and return plain values.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import DatasetError, RelattrError
from relattr_viz.imagesize import header_size
from relattr_viz.infiles import read_limited, read_npz
from relattr_viz.limits import MAX_FRAME_PIXELS, MAX_U2D_BYTES, ascii_number

__all__ = ["FrameOptions", "ProcessedFrame", "UndistortMap", "load_u2d", "parse_u2d", "process_image"]


@dataclass(frozen=True)
class FrameOptions:
    """How a stored frame becomes a kept frame."""

    scale: float = 0.5
    grayscale: bool = False
    jpeg_quality: int = 90
    rotate_clockwise: bool = True  # NCLT frames are stored on their side; other images are upright


@dataclass(frozen=True)
class UndistortMap:
    """An NCLT U2D map in the stored orientation, ready for cv2.remap."""

    width: int
    height: int
    map1: npt.NDArray[np.int16]
    map2: npt.NDArray[np.uint16]


@dataclass(frozen=True)
class ProcessedFrame:
    """The kept frame: its JPEG, and the upright image it encodes (BGR or gray)."""

    jpeg: bytes
    image: npt.NDArray[np.uint8]

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])


def process_image(
    data: bytes, options: FrameOptions, undistort: UndistortMap | None = None
) -> ProcessedFrame:
    """Decode, undistort, rotate upright (if asked), resize, encode. ValueError if undecodable, or
    if its header claims more than ``MAX_FRAME_PIXELS`` pixels (checked before decoding)."""
    claimed = header_size(data)
    if claimed is not None and claimed[0] * claimed[1] > MAX_FRAME_PIXELS:
        raise ValueError(
            f"header claims {claimed[0]} x {claimed[1]} pixels, more than the "
            f"{MAX_FRAME_PIXELS:,} a frame may decode to (not decoded)"
        )
    buf = np.frombuffer(data, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if options.grayscale else cv2.IMREAD_COLOR
    try:
        img = cv2.imdecode(buf, flag) if buf.size else None
    except cv2.error as exc:  # e.g. a header that claims more pixels than OpenCV allows
        raise ValueError(f"not decodable: {_cv2_reason(exc)}") from None
    if img is None or img.size == 0:
        raise ValueError("not a decodable image")
    if undistort is not None:
        h, w = img.shape[:2]
        if (w, h) != (undistort.width, undistort.height):
            raise ValueError(
                f"image is {w}x{h} but the undistortion map is {undistort.width}x{undistort.height}"
            )
        img = cv2.remap(img, undistort.map1, undistort.map2, interpolation=cv2.INTER_LINEAR)
    if options.rotate_clockwise:
        img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
    if options.scale != 1.0:  # never below 1 pixel a side, however small the image
        h, w = img.shape[:2]
        size = (max(1, round(w * options.scale)), max(1, round(h * options.scale)))
        interp = cv2.INTER_AREA if options.scale < 1.0 else cv2.INTER_LINEAR
        img = cv2.resize(img, size, interpolation=interp)
    try:
        ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)])
    except cv2.error as exc:  # e.g. a frame wider than JPEG's 65,535 pixels after --scale
        raise ValueError(f"JPEG encoding failed: {_cv2_reason(exc)}") from None
    if not ok:
        raise ValueError("JPEG encoding failed")
    return ProcessedFrame(jpeg=enc.tobytes(), image=np.asarray(img, dtype=np.uint8))


def _cv2_reason(exc: Exception) -> str:
    """The one line of an OpenCV error that says what was wrong (its message spans several)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return (lines[-1] if lines else type(exc).__name__)[:200]


# --- NCLT undistortion maps -------------------------------------------------------------------


#: the longest side a U2D map may give (as its rows and columns are bounded below)
_MAX_U2D_SIDE = 1_000_000


def _u2d_size(header: str, path: Path) -> tuple[int, int]:
    """The two numbers of a U2D map's first line (e.g. ``1616,1232``): ASCII digits only, each read
    bounded (a line of thousands of digits is never converted)."""
    digits = "".join(c if c in "0123456789" else " " for c in header).split() if len(header) <= 100 else []
    dims = [n for n in map(ascii_number, digits) if n is not None]
    if len(dims) < 2:
        raise DatasetError("first line must give the map size, e.g. '1616,1232'", path, 1)
    if max(dims[:2]) > _MAX_U2D_SIDE:
        raise DatasetError(f"first line gives a map size beyond {_MAX_U2D_SIDE} pixels a side", path, 1)
    return dims[0], dims[1]


def parse_u2d(text: str, path: Path) -> UndistortMap:
    """Parse an NCLT ``U2D_Cam<k>_1616X1232.txt`` map.

    One header line whose numbers give the size, then one ``row col v_src u_src`` line per pixel,
    row-major. ``mapu[row, col] = u_src`` and ``mapv[row, col] = v_src``.
    """
    header, _, body = text.partition("\n")
    dims = _u2d_size(header, path)
    try:
        values = np.array(body.split(), dtype=np.float64)
    except ValueError as exc:
        raise DatasetError(f"map body holds a non-number ({exc})", path) from exc
    if values.size == 0 or values.size % 4:
        raise DatasetError(
            f"map body must be 4 numbers per line (row col v u), got {values.size} numbers", path
        )
    table = values.reshape(-1, 4)
    if not np.all(np.isfinite(table)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(table), axis=1))[0])
        raise DatasetError("map line holds a non-finite number", path, bad + 2)
    rc = table[:, :2]
    if np.any(rc < 0) or np.any(rc != np.round(rc)) or np.any(rc > _MAX_U2D_SIDE):
        bad = int(np.flatnonzero(np.any((rc < 0) | (rc != np.round(rc)) | (rc > _MAX_U2D_SIDE), axis=1))[0])
        raise DatasetError(f"row and col must be whole numbers in 0..{_MAX_U2D_SIDE}", path, bad + 2)
    rows = table[:, 0].astype(np.int64)
    cols = table[:, 1].astype(np.int64)
    height = int(rows.max()) + 1
    width = int(cols.max()) + 1
    if {width, height} != set(dims) and (width, height) != dims:
        raise DatasetError(
            f"header says {dims[0]}x{dims[1]} but the lines cover {width}x{height} pixels", path, 1
        )
    if table.shape[0] != width * height or rows.min() < 0 or cols.min() < 0:
        raise DatasetError(
            f"expected {width * height} pixel lines for {width}x{height}, found {table.shape[0]}", path
        )
    covered = np.zeros((height, width), dtype=np.int64)
    np.add.at(covered, (rows, cols), 1)
    if np.any(covered != 1):
        r, c = (int(v[0]) for v in np.nonzero(covered != 1))
        n = int(covered[r, c])
        raise DatasetError(
            f"pixel (row {r}, col {c}) is given {n} times; each pixel needs exactly one line", path
        )
    mapu = np.full((height, width), -1.0, dtype=np.float32)
    mapv = np.full((height, width), -1.0, dtype=np.float32)
    mapv[rows, cols] = table[:, 2]
    mapu[rows, cols] = table[:, 3]
    map1, map2 = cv2.convertMaps(mapu, mapv, cv2.CV_16SC2)
    return UndistortMap(
        width=width,
        height=height,
        map1=np.asarray(map1, dtype=np.int16),
        map2=np.asarray(map2, dtype=np.uint16),
    )


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "relattr-viz" / "u2d"


def _cached_u2d(cached: Path) -> UndistortMap | None:
    """A parsed map from the cache, each array's ``.npy`` header checked before its data are read
    (a damaged or crafted entry never allocates what it claims); None for an entry that is not
    whole, which is parsed again and replaced."""
    names = ("width", "height", "map1", "map2")
    try:
        z = read_npz(cached, DatasetError, MAX_U2D_BYTES, names)
        width, height = int(z["width"]), int(z["height"])
        map1, map2 = z["map1"], z["map2"]
    except (RelattrError, TypeError, ValueError):
        return None
    if map1.shape != (height, width, 2) or map2.shape != (height, width):
        return None
    if map1.dtype != np.int16 or map2.dtype != np.uint16:
        return None
    return UndistortMap(width=width, height=height, map1=map1, map2=map2)


def load_u2d(path: Path, cache_dir: Path | None = None) -> UndistortMap:
    """Load a U2D map, parsing the 2-million-line text once and caching the parsed map (.npz).

    The cache key is the map file's absolute path, size and modification time, so an edited map
    is parsed again. The cache lives under ``$XDG_CACHE_HOME/relattr-viz/u2d`` by default; the
    input is never written to.
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise DatasetError("undistortion map not found", path) from exc
    ident = os.fsencode(path.resolve()) + f"|{st.st_size}|{st.st_mtime_ns}".encode()  # any file name
    key = hashlib.sha256(ident).hexdigest()[:24]
    cdir = cache_dir or _cache_dir()
    cached = cdir / f"{path.stem}-{key}.npz"
    if cached.is_file():
        umap = _cached_u2d(cached)
        if umap is not None:
            return umap
    # a regular file within a size limit, opened without blocking (a FIFO never blocks the run)
    data = read_limited(path, DatasetError, "undistortion map", MAX_U2D_BYTES)
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"cannot read undistortion map: {exc}", path) from exc
    umap = parse_u2d(text, path)
    try:
        with atomic_write(cached, force=True) as fh:
            np.savez(fh, width=umap.width, height=umap.height, map1=umap.map1, map2=umap.map2)
    except (OSError, RelattrError):
        pass  # a cache that cannot be written only costs time on the next run
    return umap
