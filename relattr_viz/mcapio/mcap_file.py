"""Opening an MCAP file for reading, before anything in it is trusted: a regular file (never a
FIFO or a device), an mcap reader on it, and a summary section that is present and passes its
CRC. Every problem is a :class:`~relattr_viz.errors.McapFormatError` that names the file."""

from __future__ import annotations

import stat
import struct
import zlib
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.reader import SeekingReader, make_reader
from mcap.summary import Summary

from relattr_viz.errors import McapFormatError

__all__ = ["check_summary_crc", "open_mcap", "read_summary", "unreadable"]


def unreadable(path: Path, exc: Exception) -> McapFormatError:
    """The error for bytes that the mcap library (or a message decoder) could not read."""
    return McapFormatError(f"unreadable MCAP ({type(exc).__name__}: {exc})", path)


_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary start, summary offset start, CRC


def check_summary_crc(fh: BinaryIO, path: Path) -> None:
    """Check the footer's CRC of the summary section (channels, statistics, chunk indexes).

    The mcap library validates chunk CRCs but not this one, so a flipped byte in a channel's
    metadata (the model's name and sha256) would otherwise be read as if it were true.
    """
    fh.seek(0, 2)
    size = fh.tell()
    footer_at = size - 8 - _FOOTER.size
    if footer_at < 8:
        return
    fh.seek(footer_at)
    opcode, _length, summary_start, _offsets, crc = _FOOTER.unpack(fh.read(_FOOTER.size))
    if opcode != 0x02 or crc == 0 or not 8 <= summary_start <= footer_at:
        return
    fh.seek(summary_start)
    covered = fh.read(footer_at + _FOOTER.size - 4 - summary_start)
    if zlib.crc32(covered) != crc:
        raise McapFormatError("summary section fails its CRC check: the file is corrupt", path)


def open_mcap(path: Path) -> BinaryIO:
    """``path`` opened for reading; McapFormatError when it is missing, unreadable or not a
    regular file (a FIFO would block the open until something writes to it, a device never ends)."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError as exc:
        raise McapFormatError("MCAP file not found", path) from exc
    except OSError as exc:
        raise McapFormatError(f"cannot open: {exc.strerror or exc}", path) from exc
    if stat.S_ISDIR(st.st_mode):
        raise McapFormatError("cannot open: it is a folder, not an MCAP file", path)
    if not stat.S_ISREG(st.st_mode):
        raise McapFormatError(
            "cannot open: not a regular file (a FIFO, socket or device), so not an MCAP file", path
        )
    try:
        return path.open("rb")
    except OSError as exc:
        raise McapFormatError(f"cannot open: {exc.strerror or exc}", path) from exc


def read_summary(fh: BinaryIO, path: Path) -> tuple[SeekingReader, Summary]:
    """A seeking mcap reader on ``fh`` (the file ``path``) and the file's summary, whose CRC is
    checked; McapFormatError for a truncated, unfinished or corrupt file."""
    try:
        # Chunks are stored uncompressed: only their CRC catches flipped bytes inside one.
        reader = make_reader(fh, validate_crcs=True)
        if not isinstance(reader, SeekingReader):
            raise McapFormatError("not a seekable file", path)
        summary = reader.get_summary()
    except McapFormatError:
        raise
    except (McapError, ValueError, EOFError, OSError, KeyError, AssertionError, struct.error) as exc:
        raise McapFormatError(
            f"not a complete MCAP file ({type(exc).__name__}: {exc}); it may be truncated", path
        ) from exc
    if summary is None:
        raise McapFormatError("MCAP file has no summary section; it is truncated or unfinished", path)
    check_summary_crc(fh, path)
    return reader, summary
