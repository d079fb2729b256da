"""Old spellings of flags that were renamed to the fields they fill: one line naming the new
flag and exit 2, before anything is read or written (click would print its usage and a guess)."""

from __future__ import annotations

import typer
import typer.core

from relattr_viz.cli.report import EXIT_ERROR, err

__all__ = ["RENAMED", "RenamedFlagsCommand", "renamed_flag"]

#: convert's and convert-many's flags that now spell the field they fill
_FIELD_NAMES = {"--gray": "--grayscale", "--max-gap": "--max-gap-s", "--undistort": "--undistort-map"}
#: per command, an old spelling and the flag that replaced it
RENAMED: dict[str, dict[str, str]] = {
    "convert": _FIELD_NAMES,
    "convert-many": _FIELD_NAMES,
    "localize": {"--results": "--out"},
    "localize-many": {"--results": "--out"},
    "demo": {"--recording": "--rrd"},
}


def renamed_flag(command: str, args: list[str]) -> tuple[str, str] | None:
    """The first of ``args`` (before a ``--``) that is an old spelling of a flag of ``command``,
    with its new name (``--gray`` or ``--gray=...`` -> ``--grayscale``), or None."""
    renamed = RENAMED.get(command, {})
    for arg in args:
        if arg == "--":
            break
        old = arg.split("=", 1)[0]
        if old in renamed:
            return old, renamed[old]
    return None


class RenamedFlagsCommand(typer.core.TyperCommand):
    """A command that answers an old spelling of one of its flags with one line and exit 2."""

    def parse_args(self, ctx: typer.Context, args: list[str]) -> list[str]:  # type: ignore[override]
        found = renamed_flag(self.name or "", args)
        if found is not None:
            err(f"{found[0]} was renamed {found[1]}")
            ctx.exit(EXIT_ERROR)
        return super().parse_args(ctx, args)
