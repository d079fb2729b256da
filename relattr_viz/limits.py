"""Bounds on values that come from outside: files, file names, headers, options.

Every number that enters the package from a file or the command line is checked against these
where it enters, so that an absurd value is refused with a message naming it instead of overflowing,
allocating without bound or running for hours. Each bound is far beyond what a real NCLT session,
OSR folder or model needs; the comment beside it says why it is where it is.
"""

from __future__ import annotations

import os
import re

from relattr_viz.errors import ConfigError  # printable: re-exported, one spelling

__all__ = [
    "MAX_ABS_ANGLE_RAD",
    "MAX_ABS_MAP_M",
    "MAX_ABS_POSITION_M",
    "MAX_CARD_BYTES",
    "MAX_FRAME_BYTES",
    "MAX_FRAME_PIXELS",
    "MAX_GAP_S",
    "MAX_GRID_CELLS",
    "MAX_GRID_SIDE",
    "MAX_GROUND_TRUTH_BYTES",
    "MAX_IMPORT_BYTES",
    "MAX_IMPORT_DIMS",
    "MAX_MESSAGE_DEFINITION_BYTES",
    "MAX_METADATA_YAML_BYTES",
    "MAX_MIN_DISTANCE_M",
    "MAX_MODEL_BYTES",
    "MAX_PROTOTYPES",
    "MAX_SAVED_MATCHES",
    "MAX_TOP_K",
    "MAX_TRIALS",
    "MAX_U2D_BYTES",
    "MAX_UTIME_US",
    "RANK_BITS",
    "ascii_number",
    "available_cores",
    "brief",
    "number_list",
    "resolve_workers",
]

#: A utime (µs since 1970) is written as nanoseconds in a signed 64-bit count: µs x 1000 must fit.
MAX_UTIME_US = (2**63 - 1) // 1000
#: A stored Ladybug3 frame is about 6 MB (1616 x 1232 x 3); a file or tarball member larger than
#: this cannot be a frame (a gzip bomb, a video, a disk image) and is skipped unread.
MAX_FRAME_BYTES = 64 * 1024 * 1024
#: NCLT positions are metres from an origin on campus (within a few km); 1000 km is absurd already.
MAX_ABS_POSITION_M = 1e6
#: Map coordinates in a VPR image name (UTM keeps east and north within 0..1e7 m).
MAX_ABS_MAP_M = 1e8
#: Roll, pitch and yaw are radians; NCLT keeps them within a few turns.
MAX_ABS_ANGLE_RAD = 1e3
#: Longest ground-truth gap a pose may be interpolated across (a day).
MAX_GAP_S = 86_400.0
#: Longest --min-distance (1000 km).
MAX_MIN_DISTANCE_M = 1e6
#: Pixels an image may decode to, read from its header before decoding (a Ladybug3 frame is 2 Mpx;
#: 100 Mpx is a large camera's photo, about 300 MB decoded in colour). A small file can claim far
#: more (a 560 KB PNG of 24,000 x 24,000 pixels decodes to 1.7 GB): such a frame is a counted skip.
MAX_FRAME_PIXELS = 100_000_000
#: Place-class grids: cells per side, and cells in all (the paper's grid is 10 x 10).
MAX_GRID_SIDE = 10_000
MAX_GRID_CELLS = 1_000_000
#: A rosbag2 metadata.yaml is a few KB (the project's bags: 5 KB for nine topics); a larger one is
#: refused before it is read (a link to /dev/zero, a sparse file of gigabytes).
MAX_METADATA_YAML_BYTES = 1024 * 1024
#: A ROS 2 message definition in an MCAP schema (a type and every type it uses: the project's
#: largest, CameraInfo, is 1 KB).
MAX_MESSAGE_DEFINITION_BYTES = 64 * 1024
#: Trials of the protocol (the paper runs 100; every trial is kept in memory and in the results).
MAX_TRIALS = 100_000
#: Matches ``--save-rankings`` may keep in a results file (trials x methods x queries x 20), each
#: about 40 bytes of JSON: at most about 80 MB of file and a few hundred MB of memory to write it.
MAX_SAVED_MATCHES = 2_000_000
#: Bytes an imported descriptor file (``--ext``) may hold in its matrix (or names list), checked
#: from the .npy header or the HDF5 shapes before any data is read: 30,000 images x 8,192 float32
#: dimensions is under 1 GiB.
MAX_IMPORT_BYTES = 4 * 1024**3
#: Dimensions of an imported descriptor.
MAX_IMPORT_DIMS = 65_536
#: Matches shown per query in a recording (one view per match).
MAX_TOP_K = 100
#: Bits of a stored rank; ranks run 1..N+1 and are stored as 0..N, so at most 15 prototypes (here,
#: not in :mod:`relattr_viz.descriptors`, so that the protocol's config loads without its kernels).
RANK_BITS = 4
MAX_PROTOTYPES = (1 << RANK_BITS) - 1
#: A model file: the shipped ones are 1.5 to 8.5 MB; the largest head the header may describe is a
#: few hundred MB. A file beyond this is no model (a disk image, /dev/zero behind a link) and is
#: refused before it is read, since the whole file is read into memory.
MAX_MODEL_BYTES = 1024 * 1024 * 1024
#: A model card (JSON beside the model): the shipped ones are about 10 kB.
MAX_CARD_BYTES = 16 * 1024 * 1024
#: A VPR-Bench ground truth (.npy of integers): 16 million (query, reference) pairs of int64.
MAX_GROUND_TRUTH_BYTES = 256 * 1024 * 1024
#: An NCLT U2D map (text, about 60 MB for 1616 x 1232 pixels) or its parsed cache (about 16 MB).
MAX_U2D_BYTES = 512 * 1024 * 1024
#: Digits a number in an option may have before it is refused as beyond every bound (``int()`` of
#: a text of thousands of digits is slow, and refused by Python past 4300 digits).
_MAX_DIGITS = 19
#: One item of a number list: ``12`` or, where ranges are allowed, ``2-15`` (ASCII digits only:
#: ``int()`` would also read full-width and other Unicode digits)
_ITEM = re.compile(r"([0-9]+)(?:-([0-9]+))?")


def brief(text: str, most: int = 40) -> str:
    """``text`` quoted for a message, cut to about ``most`` characters (an option may be huge)."""
    return repr(text if len(text) <= most else text[: most - 3] + "...")


def ascii_number(text: str) -> int | None:
    """The non-negative integer that ``text`` spells in ASCII digits (no sign, no spaces), or None.

    A number of more than 19 digits is returned as ``10**19``, beyond every bound here, so that a
    text of a million digits is never converted."""
    if not text.isascii() or not text.isdigit():
        return None
    digits = text.lstrip("0") or "0"
    return int(digits) if len(digits) <= _MAX_DIGITS else 10**_MAX_DIGITS


def number_list(
    text: str, option: str, low: int, high: int, *, ranges: bool = False, what: str = "numbers"
) -> tuple[int, ...]:
    """The numbers an option gives as ``text``: comma-separated ASCII integers in ``low..high`` (and,
    with ``ranges``, ``LOW-HIGH`` ranges of them), each once, in the order given.

    The one parser of every command's number lists. Every item is checked against the bounds
    before a range is expanded, so the result never holds more than ``high - low + 1`` numbers; an
    empty item (``3,,27``, a trailing comma, a blank text) is refused, not skipped. ConfigError
    names ``option`` and the item that is wrong, shown short."""
    form = f"comma-separated {what} in {low}..{high}" + (", or ranges of them like 2-15" if ranges else "")
    out: list[int] = []
    seen: set[int] = set()
    for raw in text.split(","):
        item = raw.strip(" \t")
        if not item:
            raise ConfigError(f"holds an empty item ({brief(text)}); give {form}", option=option)
        match = _ITEM.fullmatch(item) if item.isascii() else None
        if match is None or (match.group(2) is not None and not ranges):
            kind = "a number or a range" if ranges else "a number"
            raise ConfigError(f"item {brief(item)} is not {kind} in ASCII digits; give {form}", option=option)
        lo = ascii_number(match.group(1))
        hi = lo if match.group(2) is None else ascii_number(match.group(2))
        assert lo is not None and hi is not None  # the pattern holds ASCII digits only
        if lo > hi:
            raise ConfigError(f"range {brief(item)} runs backwards; give LOW-HIGH, e.g. 2-15", option=option)
        if lo < low or hi > high:
            raise ConfigError(f"item {brief(item)} is outside {low}..{high}; give {form}", option=option)
        for n in range(lo, hi + 1):
            if n in seen:
                raise ConfigError(f"lists {n} twice ({brief(text)}); give each once", option=option)
            seen.add(n)
            out.append(n)
    return tuple(out)


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | None) -> int:
    """The number of workers to use: all cores for ``None``; ConfigError outside 1..cores.

    More workers than cores give no speed: each worker holds its own frame buffers, OpenCV state
    and, for convert, tens of MB of memory, so 1000 workers would need tens of GB for nothing.
    """
    cores = available_cores()
    if workers is None:
        return cores
    if not 1 <= workers <= cores:
        raise ConfigError(
            f"must be between 1 and {cores} (the CPU cores here; more than one per core "
            f"only costs memory), got {workers}",
            option="workers",
        )
    return int(workers)
