"""The package's own exceptions.

Library code raises these; only the CLI turns them into a one-line message and an exit code.
Every message names what was wrong and where (the file, and the line where one applies).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = [
    "ClusterError",
    "ConfigError",
    "DatasetError",
    "McapFormatError",
    "ModelError",
    "OutputError",
    "RelattrError",
    "option_flag",
    "printable",
    "shown",
]

#: C0 controls, DEL and C1 controls: a line feed would start a new line of output, ESC a terminal
#: command (``ESC[2J`` clears the screen)
_CONTROLS = {c: f"\\x{c:02x}" for c in (*range(0x20), 0x7F, *range(0x80, 0xA0))}


def option_flag(field: str, *, negated: bool = False) -> str:
    """How the command line spells the option that is field ``field`` of an options dataclass:
    ``max_gap_s`` -> ``--max-gap-s`` (``negated``: the off switch of a boolean, ``--no-figure``).
    The one spelling rule: every flag is its field's name with dashes, so a message that points at
    another option names its field through this function and never spells a flag of its own."""
    return ("--no-" if negated else "--") + field.replace("_", "-")


def shown(text: str) -> str:
    """``text`` with control characters spelled ``\\xNN``, for a name put in a message: a name
    holding a line feed or a terminal escape prints as one plain line. Undecodable bytes (held as
    surrogates) are kept, for :func:`printable` or the CLI to spell."""
    return text.translate(_CONTROLS)


def printable(text: str) -> str:
    """``text`` safe to print and to store as UTF-8: the undecodable bytes of a file name (held as
    surrogates) are written as ``\\xNN``.

    File names on Linux are bytes; Python hands undecodable ones over as lone surrogates, which
    cannot be encoded into UTF-8 metadata or text. This keeps them readable and exact.
    """
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate that no file name made (e.g. from JSON)
        raw = text.encode("utf-8", "backslashreplace")
    return raw.decode("utf-8", "backslashreplace")


class RelattrError(Exception):
    """Base class of every error this package raises on purpose.

    ``option`` names the option (a field of an options dataclass, e.g. ``max_gap_s``) whose value
    is wrong; the message then starts with it (``max_gap_s must be ...``), and a front end that
    spells options its own way passes that spelling to :meth:`exact` (the CLI: :func:`option_flag`,
    ``--max-gap-s``).
    """

    def __init__(
        self,
        message: str,
        path: Path | str | None = None,
        line: int | None = None,
        *,
        option: str | None = None,
    ) -> None:
        self.path = Path(path) if path is not None else None
        self.line = line
        self.detail = message
        self.option = option
        super().__init__(self._compose(printable, option))

    def _compose(self, spell: Callable[[str], str], label: str | None) -> str:
        where = ""
        if self.path is not None:
            where = spell(shown(str(self.path)))
            if self.line is not None:
                where += f", line {self.line}"
            where += ": "
        return where + (f"{label} " if label else "") + self.detail

    def exact(self, option_label: Callable[[str], str] | None = None) -> str:
        """The message with the file name as the OS gave it (bytes that are not UTF-8 kept as
        surrogates), for a caller that writes them back as those bytes (the CLI); ``str()`` spells
        them ``\\xNN``. ``option_label`` turns :attr:`option` into the caller's name for it."""
        label = self.option
        if label is not None and option_label is not None:
            label = option_label(label)
        return self._compose(lambda text: text, label)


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
