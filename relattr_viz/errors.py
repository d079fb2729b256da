"""The package's own exceptions.

Library code raises these; only the CLI turns them into a one-line message and an exit code.
Every message names what was wrong and where (the file, and the line where one applies).
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ClusterError",
    "ConfigError",
    "DatasetError",
    "McapFormatError",
    "ModelError",
    "OutputError",
    "RelattrError",
    "printable",
]


def printable(text: str) -> str:
    """``text`` safe to print and to store as UTF-8: the undecodable bytes of a file name (held as
    surrogates) are written as ``\\xNN``."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


class RelattrError(Exception):
    """Base class of every error this package raises on purpose."""

    def __init__(self, message: str, path: Path | str | None = None, line: int | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.line = line
        self.detail = message
        where = ""
        if self.path is not None:
            where = printable(str(self.path))
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)


class DatasetError(RelattrError):
    """An input dataset (NCLT session, OSR folder, ground truth, images) is missing or malformed."""


class McapFormatError(RelattrError):
    """An MCAP file is unreadable, truncated, or lacks the channels a stage needs."""


class ModelError(RelattrError):
    """A model file is missing, of the wrong shape, tampered with, or does not match the data."""


class ConfigError(RelattrError):
    """A configuration or option value is impossible."""


class OutputError(RelattrError):
    """An output path cannot be written, or exists and may not be replaced."""


class ClusterError(RelattrError):
    """The Ray cluster cannot be started or reached, or lost work it could not recover."""
