"""Input files read whole: a model file, a model card, a VPR-Bench ground truth, an undistortion map
and its cache. Each is opened without blocking, refused unless it is a regular file within a size
limit (a FIFO would block for ever, ``/dev/zero`` never ends, a sparse file of terabytes fills
memory), and parsed without running code: JSON, or ``.npy`` read from its header first.

A ``.npy`` header is read and checked before its data: the format version, the header's length,
the dtype (never Python objects, which need unpickling) and the shape, whose size must be the
bytes the file holds after the header. A 240-byte file that declares ``(2**40,)`` int64 values is
refused without allocating anything.

Every refusal is the caller's exception class (``error``), naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
import os
import stat
import struct
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import RelattrError

__all__ = ["MAX_NPY_HEADER", "NpyHeader", "open_regular", "read_json", "read_limited", "read_npy", "read_npz"]

ErrorType = type[RelattrError]
#: the longest .npy header read (numpy's own default limit; a plain array's header is 128 bytes)
MAX_NPY_HEADER = 10_000
_MAGIC = b"\x93NUMPY"
#: dimensions a .npy array may declare (numpy's own limit is 64)
_MAX_NDIM = 32


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _size(n: int) -> str:
    for unit, scale in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:,} bytes"


def open_regular(path: Path, error: ErrorType, what: str, limit: int) -> tuple[IO[bytes], int]:
    """``path`` opened for reading, and its size: a regular file of at most ``limit`` bytes (a link
    is followed to what it names). Opened without blocking, so a FIFO is refused, not waited on."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f"cannot read the {what}: {exc.strerror or exc}", path) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"cannot read the {what}: it is {_kind(st.st_mode)}, not a regular file", path)
        if st.st_size > limit:
            raise error(
                f"the {what} is {_size(st.st_size)}, more than one can be ({_size(limit)}); not read", path
            )
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb"), int(st.st_size)
    except BaseException:
        os.close(fd)
        raise


def read_limited(path: Path, error: ErrorType, what: str, limit: int) -> bytes:
    """The bytes of ``path`` (:func:`open_regular`); a file that grew past ``limit`` meanwhile is refused."""
    fh, _ = open_regular(path, error, what, limit)
    try:
        with fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"cannot read the {what}: {exc.strerror or exc}", path) from None
    if len(data) > limit:
        raise error(f"the {what} grew past {_size(limit)} while it was read; not read", path)
    return data


def read_json(path: Path, error: ErrorType, what: str, limit: int) -> Any:
    """The JSON document of ``path`` (UTF-8, at most ``limit`` bytes)."""
    data = read_limited(path, error, what, limit)
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise error(f"the {what} is not UTF-8 text (byte {exc.start})", path) from None
    except RecursionError:
        raise error(f"the {what} is not valid JSON: it is nested too deeply", path) from None
    except ValueError as exc:  # JSONDecodeError
        raise error(f"the {what} is not valid JSON: {exc}", path) from None


@dataclass(frozen=True)
class NpyHeader:
    """What a ``.npy`` header declares, and where its data starts."""

    dtype: np.dtype[Any]
    shape: tuple[int, ...]
    fortran_order: bool
    offset: int

    @property
    def count(self) -> int:
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        return self.count * self.dtype.itemsize

    def describe(self) -> str:
        return f"shape {self.shape} of {self.dtype}"


def _npy_header(fh: IO[bytes], path: Path, error: ErrorType) -> NpyHeader:
    """The header of the ``.npy`` data at ``fh``'s start, checked before anything else is read."""
    from numpy.lib import format as npy

    head = fh.read(len(_MAGIC) + 2)
    if not head:
        raise error("is empty (0 bytes), not a .npy array", path)
    if not head.startswith(_MAGIC) or len(head) < len(_MAGIC) + 2:
        raise error(
            "is not a .npy array: it does not start with the .npy magic (\\x93NUMPY); it may be a "
            "text file or a pickle",
            path,
        )
    version = (head[-2], head[-1])
    if version not in ((1, 0), (2, 0)):
        raise error(f"is a .npy of format version {version[0]}.{version[1]}; only 1.0 and 2.0 are read", path)
    size_field = fh.read(2 if version == (1, 0) else 4)
    if len(size_field) != (2 if version == (1, 0) else 4):
        raise error("is a truncated .npy array (it ends inside its header)", path)
    (length,) = struct.unpack("<H" if version == (1, 0) else "<I", size_field)
    if length > MAX_NPY_HEADER:
        raise error(
            f"has a .npy header of {_size(length)}, more than the {_size(MAX_NPY_HEADER)} a plain array "
            "needs; not read",
            path,
        )
    fh.seek(len(_MAGIC) + 2)
    reader = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
    try:
        shape, fortran, dtype = reader(fh, max_header_size=MAX_NPY_HEADER)
    except (ValueError, TypeError, SyntaxError, RecursionError, MemoryError) as exc:
        text = " ".join(str(exc).split())[:120]
        raise error(f"has a malformed .npy header: {text}", path) from None
    if len(shape) > _MAX_NDIM:
        raise error(f"declares a .npy array of {len(shape)} dimensions (at most {_MAX_NDIM})", path)
    return NpyHeader(np.dtype(dtype), tuple(int(n) for n in shape), bool(fortran), fh.tell())


def _npy_data(
    fh: IO[bytes],
    header: NpyHeader,
    held: int,
    path: Path,
    error: ErrorType,
    check: Callable[[NpyHeader], None],
) -> npt.NDArray[Any]:
    """The array of a checked header, whose data are the ``held`` bytes after it."""
    if header.dtype.hasobject:
        check(header)  # the caller's own words for it, where it has them
        raise error(
            "holds Python objects (a pickled object array); relattr-viz never unpickles a file (that can "
            "run code)",
            path,
        )
    if header.nbytes != held:
        raise error(
            f"declares a .npy array of {header.describe()} ({_size(header.nbytes)}) but holds "
            f"{_size(held)} of data; it is truncated or damaged",
            path,
        )
    check(header)
    data = fh.read(header.nbytes)
    if len(data) != header.nbytes:
        raise error("ended while its data were read (it changed meanwhile)", path)
    try:
        flat = np.frombuffer(bytearray(data), dtype=header.dtype, count=header.count)
        return flat.reshape(header.shape, order="F" if header.fortran_order else "C")
    except ValueError as exc:  # e.g. a dtype of 0 bytes
        raise error(f"declares a .npy array numpy cannot make ({header.describe()}): {exc}", path) from None


def _no_check(_header: NpyHeader) -> None:
    return None


def read_npy(
    path: Path, error: ErrorType, limit: int, check: Callable[[NpyHeader], None] = _no_check
) -> npt.NDArray[Any]:
    """The array of the ``.npy`` file ``path`` (a regular file of at most ``limit`` bytes), its
    header checked (module doc) and given to ``check`` (the caller's dtype and shape rules, which
    raise) before any data is read."""
    fh, size = open_regular(path, error, ".npy array", limit)
    try:
        with fh:
            header = _npy_header(fh, path, error)
            return _npy_data(fh, header, size - header.offset, path, error, check)
    except OSError as exc:
        raise error(f"cannot read the .npy array: {exc.strerror or exc}", path) from None


def read_npz(
    path: Path,
    error: ErrorType,
    limit: int,
    names: Iterable[str],
    check: Callable[[NpyHeader], None] = _no_check,
) -> dict[str, npt.NDArray[Any]]:
    """The arrays ``names`` of the ``.npz`` file ``path`` (as ``numpy.savez`` writes it, members
    stored uncompressed), each read as :func:`read_npy` reads a file."""
    fh, _ = open_regular(path, error, ".npz archive", limit)
    out: dict[str, npt.NDArray[Any]] = {}
    try:
        with fh, zipfile.ZipFile(fh) as zf:
            for name in names:
                try:
                    info = zf.getinfo(f"{name}.npy")
                except KeyError:
                    raise error(f"holds no array {name!r}", path) from None
                if info.file_size > limit:
                    raise error(
                        f"its array {name!r} is {_size(info.file_size)}, more than {_size(limit)}", path
                    )
                with zf.open(info) as member:
                    header = _npy_header(member, path, error)
                    out[name] = _npy_data(member, header, info.file_size - header.offset, path, error, check)
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise error(f"cannot read the .npz archive: {exc}", path) from None
    return out
