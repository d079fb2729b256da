"""The rosbag2 folder of the ``ros2`` profile: ``<bag>/metadata.yaml`` and ``<bag>/<bag>_0.mcap``,
rosbag2's own layout and names (storage ``mcap``, metadata version 8, which Humble, Iron and Jazzy
read), and the check that a bag's metadata.yaml agrees with its .mcap.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from relattr_viz.errors import McapFormatError, option_flag, printable, shown
from relattr_viz.limits import MAX_METADATA_YAML_BYTES
from relattr_viz.mcapio.encoding import ChannelSpec

__all__ = [
    "METADATA_FILE",
    "BagMetadata",
    "bag_file_name",
    "is_bag_folder",
    "metadata_yaml",
    "read_bag_metadata",
    "session_inputs",
]

METADATA_FILE = "metadata.yaml"
VERSION = 8
#: the metadata versions whose fields the reader reads (rosbag2 has written them since version 1)
READ_VERSIONS = range(1, 10)
#: libyaml's loader where PyYAML has it (it bounds nesting; the Python one recurses into a
#: RecursionError), else PyYAML's own
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def bag_file_name(folder: Path) -> str:
    """The .mcap's name in the bag folder, as ``ros2 bag record`` names it."""
    return f"{Path(folder).name}_0.mcap"


def is_bag_folder(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / METADATA_FILE).is_file()


def metadata_yaml(
    file_name: str, channels: list[ChannelSpec], counts: dict[str, int], start_ns: int, end_ns: int
) -> str:
    """The text of ``metadata.yaml`` for the one file ``file_name``."""
    total = sum(counts.get(c.topic, 0) for c in channels)
    duration = {"nanoseconds": end_ns - start_ns}
    starting = {"nanoseconds_since_epoch": start_ns}
    info: dict[str, Any] = {
        "version": VERSION,
        "storage_identifier": "mcap",
        "duration": duration,
        "starting_time": starting,
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.schema_name,
                    "serialization_format": c.message_encoding,
                    "offered_qos_profiles": c.metadata.get("offered_qos_profiles", ""),
                    "type_description_hash": "",
                },
                "message_count": counts.get(c.topic, 0),
            }
            for c in channels
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {"path": file_name, "starting_time": starting, "duration": duration, "message_count": total}
        ],
        "custom_data": {},
        "ros_distro": "",
    }
    return str(
        yaml.dump({"rosbag2_bagfile_information": info}, Dumper=_Dumper, sort_keys=False, allow_unicode=True)
    )


class _Dumper(yaml.SafeDumper):  # type: ignore[misc]
    """Writes a multi-line string (the QoS profiles) as a literal block, as rosbag2 does, and
    repeats equal values instead of using YAML aliases."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _str(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_Dumper.add_representer(str, _str)


@dataclass(frozen=True)
class BagMetadata:
    """What a bag's metadata.yaml says."""

    path: Path  # of metadata.yaml
    mcap: Path
    topics: dict[str, tuple[str, int]]  # topic -> (type, message count)
    message_count: int
    start_ns: int
    duration_ns: int

    def check(self, types: dict[str, str], counts: dict[str, int], start_ns: int, end_ns: int) -> None:
        """McapFormatError when the .mcap's topics, types, counts or time span (from its summary)
        are not what metadata.yaml says."""
        where, name = self.path, _short(self.mcap.name)
        if set(types) != set(self.topics):
            extra = sorted(set(self.topics) - set(types))
            lacking = sorted(set(types) - set(self.topics))
            what = "; ".join(
                part
                for part in (
                    f"lists {_names(extra)}, which the .mcap lacks" if extra else "",
                    f"lacks {_names(lacking)}, which the .mcap holds" if lacking else "",
                )
                if part
            )
            raise McapFormatError(f"disagrees with {name}: it {what}", where)
        for topic, (msgtype, count) in sorted(self.topics.items()):
            if types[topic] != msgtype:
                raise McapFormatError(
                    f"disagrees with {name}: {_short(topic)} is {_short(msgtype)} here, "
                    f"{_short(types[topic])} there",
                    where,
                )
            if counts.get(topic, 0) != count:
                raise McapFormatError(
                    f"disagrees with {name}: {count} messages on {_short(topic)} here, "
                    f"{counts.get(topic, 0)} there",
                    where,
                )
        if sum(counts.values()) != self.message_count:
            raise McapFormatError(
                f"disagrees with {name}: message_count {self.message_count}, "
                f"the .mcap holds {sum(counts.values())}",
                where,
            )
        if (self.start_ns, self.duration_ns) != (start_ns, end_ns - start_ns):
            raise McapFormatError(
                f"disagrees with {name} on the time span (starting_time {self.start_ns}, "
                f"duration {self.duration_ns} ns; the .mcap: {start_ns}, {end_ns - start_ns} ns)",
                where,
            )


# -- what a message shows of the file: never a whole untrusted structure --------------------------


def _short(text: str, limit: int = 60) -> str:
    """Text from the file, safe to print and at most ``limit`` characters."""
    text = printable(shown(text))
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _names(names: list[str], shown_at_most: int = 5) -> str:
    """A list of names from the file: the first few, and how many more."""
    head = ", ".join(_short(n) for n in names[:shown_at_most])
    more = len(names) - shown_at_most
    return head + (f" and {more:,} more" if more > 0 else "")


def _brief(value: Any) -> str:
    """What a value from the file is, in a few words: short text quoted, a number, or its kind."""
    if isinstance(value, str):
        return repr(_short(value))
    if value is None:
        return "empty"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float):
        try:
            return _short(str(value), 30)
        except ValueError:  # an integer of more digits than Python writes out
            return "a number of thousands of digits"
    if isinstance(value, list):
        return f"a list of {len(value):,} items"
    if isinstance(value, dict):
        return "a mapping"
    return _short(type(value).__name__)


_KINDS: dict[type, str] = {str: "text", int: "an integer", list: "a list", dict: "a mapping"}


def _value(node: Any, keys: tuple[str, ...], kind: type, path: Path, prefix: str = "") -> Any:
    """``node[keys[0]][keys[1]]...``, which must be of ``kind``; McapFormatError naming the key."""
    for k, key in enumerate(keys):
        if not isinstance(node, dict):
            above = prefix + ".".join(keys[:k]) if k or prefix else "the top level"
            raise McapFormatError(
                f"is not a rosbag2 metadata file: {above} is {_brief(node)}, not a mapping", path
            )
        if key not in node:
            raise McapFormatError(
                f"is not a rosbag2 metadata file: it has no {prefix}{'.'.join(keys[: k + 1])}", path
            )
        node = node[key]
    if not isinstance(node, kind) or (kind is int and isinstance(node, bool)):
        raise McapFormatError(
            f"is not a rosbag2 metadata file: {prefix}{'.'.join(keys)} is {_brief(node)}, not {_KINDS[kind]}",
            path,
        )
    return node


# -- reading metadata.yaml ------------------------------------------------------------------------


def _read_bytes(path: Path, folder: Path) -> bytes:
    """The bytes of metadata.yaml: a regular file (a FIFO would block the read for ever, a device
    never end) of at most MAX_METADATA_YAML_BYTES, checked on the open file before it is read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError as exc:
        if _is_link(path):
            raise McapFormatError("is a link to a file that does not exist", path) from exc
        raise McapFormatError(
            f"cannot open: a folder without {METADATA_FILE}, so not a rosbag2 (a session in the ros2 "
            f"profile is the folder that 'relattr-viz convert {option_flag('profile')} ros2' makes)",
            folder,
        ) from exc
    except OSError as exc:
        raise McapFormatError(f"cannot be read ({exc.strerror or exc})", path) from exc
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise McapFormatError("is a folder, not a rosbag2 metadata file", path)
        if not stat.S_ISREG(st.st_mode):
            raise McapFormatError(
                "is not a regular file (a FIFO, socket or device), so not a rosbag2 metadata file", path
            )
        chunks: list[bytes] = []
        size = 0
        while size <= MAX_METADATA_YAML_BYTES and st.st_size <= MAX_METADATA_YAML_BYTES:
            chunk = os.read(fd, MAX_METADATA_YAML_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise McapFormatError(f"cannot be read ({exc.strerror or exc})", path) from exc
    finally:
        os.close(fd)
    if max(size, st.st_size) > MAX_METADATA_YAML_BYTES:
        raise McapFormatError(
            f"is {max(size, st.st_size):,} bytes; a rosbag2 metadata.yaml is a few KB, and at most "
            f"{MAX_METADATA_YAML_BYTES:,} bytes are read",
            path,
        )
    return b"".join(chunks)


def _is_link(path: Path) -> bool:
    """Whether ``path`` is a symlink (False where it cannot be asked: a name too long, a NUL)."""
    try:
        return stat.S_ISLNK(path.lstat().st_mode)
    except (OSError, ValueError):
        return False


def _load_yaml(path: Path, folder: Path) -> Any:
    """metadata.yaml parsed; an alias (``*a``, which can make a few lines stand for billions of
    values) is refused before anything is built from it."""
    try:
        text = _read_bytes(path, folder).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise McapFormatError(
            f"cannot be read (not UTF-8 text: {exc.reason} at byte {exc.start})", path
        ) from exc
    try:
        for event in yaml.parse(text, Loader=_LOADER):
            if isinstance(event, yaml.AliasEvent):
                raise McapFormatError(
                    f"uses the YAML alias *{_short(str(event.anchor), 30)}: rosbag2 writes none, and "
                    "aliases can make a few lines stand for billions of values",
                    path,
                )
        return yaml.load(text, Loader=_LOADER)
    except (yaml.YAMLError, RecursionError) as exc:
        raise McapFormatError(f"is not valid YAML ({_yaml_problem(exc)})", path) from exc


def _yaml_problem(exc: BaseException) -> str:
    """What the YAML parser found wrong, and where, in one short line."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}" if mark is not None else ""
        return _short(": ".join(p for p in (exc.context, exc.problem) if p) + where, 120)
    lines = str(exc).strip().splitlines()
    return _short(lines[0] if lines else type(exc).__name__, 120)


def _member(folder: Path, files: Any, path: Path) -> Path:
    """The one .mcap that relative_file_paths names, which must be a regular file in ``folder``
    (older rosbag2 versions wrote the path with the bag's folder: only its name is used)."""
    if not isinstance(files, list) or len(files) != 1 or not isinstance(files[0], str):
        raise McapFormatError(
            f"names {_brief(files)} as the bag's files; a converted session is one .mcap", path
        )
    name = Path(files[0]).name
    what = f"names {_brief(files[0])}"
    if name in ("", ".", ".."):
        raise McapFormatError(f"{what} as the bag's file, which is not a file name", path)
    mcap = Path(folder) / name
    try:
        st = mcap.stat()
    except (OSError, ValueError) as exc:
        why = "a link to a file that does not exist" if _is_link(mcap) else "which is not in the folder"
        raise McapFormatError(f"{what}, {why}", path) from exc
    if stat.S_ISDIR(st.st_mode):
        raise McapFormatError(f"{what}, which is a folder, not an MCAP file", path)
    if not stat.S_ISREG(st.st_mode):
        raise McapFormatError(f"{what}, which is not a regular file (a FIFO, socket or device)", path)
    return mcap


def _check_version(info: dict[str, Any], path: Path) -> None:
    version = info.get("version")
    if isinstance(version, int) and not isinstance(version, bool) and version in READ_VERSIONS:
        return
    what = "has no version" if "version" not in info else f"is rosbag2 metadata version {_brief(version)}"
    raise McapFormatError(
        f"{what}; relattr-viz reads versions {READ_VERSIONS[0]} to {READ_VERSIONS[-1]} (it writes {VERSION})",
        path,
    )


def read_bag_metadata(folder: Path) -> BagMetadata:
    """The metadata.yaml of the bag ``folder``; McapFormatError naming it when it is missing, not a
    regular file, too large, not YAML (or YAML with aliases), not rosbag2's, of a version the reader
    does not know, or names no single .mcap of the folder. Nothing of the file is shown whole."""
    path = Path(folder) / METADATA_FILE
    doc = _load_yaml(path, Path(folder))
    if doc is None:
        raise McapFormatError("is empty, so not a rosbag2 metadata file", path)
    info = _value(doc, ("rosbag2_bagfile_information",), dict, path)
    _check_version(info, path)
    storage = _value(info, ("storage_identifier",), str, path)
    if storage != "mcap":
        raise McapFormatError(
            f"names storage {_brief(storage)}; only MCAP bags are read (storage 'mcap')", path
        )
    topics: dict[str, tuple[str, int]] = {}
    for k, t in enumerate(_value(info, ("topics_with_message_count",), list, path)):
        at = f"topics_with_message_count[{k}]."
        name = _value(t, ("topic_metadata", "name"), str, path, at)
        topics[name] = (
            _value(t, ("topic_metadata", "type"), str, path, at),
            _value(t, ("message_count",), int, path, at),
        )
    return BagMetadata(
        path=path,
        mcap=_member(Path(folder), _value(info, ("relative_file_paths",), list, path), path),
        topics=topics,
        message_count=_value(info, ("message_count",), int, path),
        start_ns=_value(info, ("starting_time", "nanoseconds_since_epoch"), int, path),
        duration_ns=_value(info, ("duration", "nanoseconds"), int, path),
    )


def session_inputs(what: str, path: Path) -> list[tuple[str, Path]]:
    """``(what, path)`` and, when ``path`` is a folder (a rosbag2), the files in it that a run
    reads: its metadata.yaml and the .mcap that names. Either may be a link to a file elsewhere, so
    :func:`~relattr_viz.atomic.check_distinct` must compare them, not only the folder, with every
    output."""
    path = Path(path)
    if not path.is_dir():
        return [(what, path)]
    bag = read_bag_metadata(path)
    return [(what, path), (f"{what}'s {METADATA_FILE}", bag.path), (f"{what}'s .mcap", bag.mcap)]
