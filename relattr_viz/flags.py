"""How the command line spells an option that a library error names (:attr:`RelattrError.option`,
a field of an options dataclass): ``max_gap_s`` -> ``--max-gap``. One table for every command."""

from __future__ import annotations

__all__ = ["FLAG_NAMES", "flag"]

#: option names (fields of the options dataclasses) that the command line spells otherwise;
#: every other option is its name with dashes (``grid_cells`` -> ``--grid-cells``)
FLAG_NAMES = {
    "max_gap_s": "max-gap",
    "grayscale": "gray",
    "undistort_map": "undistort",
    "frames_per_session": "frames",
}


def flag(option: str) -> str:
    """The command-line flag of ``option`` (``max_gap_s`` -> ``--max-gap``)."""
    return "--" + FLAG_NAMES.get(option, option.replace("_", "-"))
