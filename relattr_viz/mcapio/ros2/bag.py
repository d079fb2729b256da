"""The rosbag2 folder of the ``ros2`` profile: ``<bag>/metadata.yaml`` and ``<bag>/<bag>_0.mcap``,
rosbag2's own layout and names (storage ``mcap``, metadata version 8, which Humble, Iron and Jazzy
read), and the check that a bag's metadata.yaml agrees with its .mcap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from relattr_viz.errors import McapFormatError, option_flag
from relattr_viz.mcapio.encoding import ChannelSpec

__all__ = [
    "METADATA_FILE",
    "BagMetadata",
    "bag_file_name",
    "is_bag_folder",
    "metadata_yaml",
    "read_bag_metadata",
]

METADATA_FILE = "metadata.yaml"
VERSION = 8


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
        where = self.path
        if set(types) != set(self.topics):
            extra = sorted(set(self.topics) - set(types))
            lacking = sorted(set(types) - set(self.topics))
            what = "; ".join(
                part
                for part in (
                    f"lists {', '.join(extra)}, which the .mcap lacks" if extra else "",
                    f"lacks {', '.join(lacking)}, which the .mcap holds" if lacking else "",
                )
                if part
            )
            raise McapFormatError(f"disagrees with {self.mcap.name}: it {what}", where)
        for topic, (msgtype, count) in sorted(self.topics.items()):
            if types[topic] != msgtype:
                raise McapFormatError(
                    f"disagrees with {self.mcap.name}: {topic} is {msgtype} here, {types[topic]} there", where
                )
            if counts.get(topic, 0) != count:
                raise McapFormatError(
                    f"disagrees with {self.mcap.name}: {count} messages on {topic} here, "
                    f"{counts.get(topic, 0)} there",
                    where,
                )
        if sum(counts.values()) != self.message_count:
            raise McapFormatError(
                f"disagrees with {self.mcap.name}: message_count {self.message_count}, "
                f"the .mcap holds {sum(counts.values())}",
                where,
            )
        if (self.start_ns, self.duration_ns) != (start_ns, end_ns - start_ns):
            raise McapFormatError(
                f"disagrees with {self.mcap.name} on the time span (starting_time {self.start_ns}, "
                f"duration {self.duration_ns} ns; the .mcap: {start_ns}, {end_ns - start_ns} ns)",
                where,
            )


def _int(node: Any, *keys: str) -> int:
    for k in keys:
        node = node[k]
    if not isinstance(node, int) or isinstance(node, bool):
        raise TypeError(f"{'.'.join(keys)} is not an integer")
    return node


def read_bag_metadata(folder: Path) -> BagMetadata:
    """The metadata.yaml of the bag ``folder``; McapFormatError naming it when it is missing,
    not YAML, not rosbag2's, or names no single .mcap of the folder."""
    path = Path(folder) / METADATA_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise McapFormatError(
            f"cannot open: a folder without {METADATA_FILE}, so not a rosbag2 (a session in the ros2 "
            f"profile is the folder that 'relattr-viz convert {option_flag('profile')} ros2' makes)",
            folder,
        ) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise McapFormatError(f"cannot be read ({exc})", path) from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise McapFormatError(f"is not valid YAML ({first})", path) from exc
    try:
        info = doc["rosbag2_bagfile_information"]
        storage = info["storage_identifier"]
        files = info["relative_file_paths"]
        topics: dict[str, tuple[str, int]] = {}
        for t in info["topics_with_message_count"]:
            meta = t["topic_metadata"]
            topics[str(meta["name"])] = (str(meta["type"]), _int(t, "message_count"))
        count = _int(info, "message_count")
        start = _int(info, "starting_time", "nanoseconds_since_epoch")
        duration = _int(info, "duration", "nanoseconds")
    except (KeyError, TypeError) as exc:
        raise McapFormatError(f"is not a rosbag2 metadata file ({type(exc).__name__}: {exc})", path) from exc
    if storage != "mcap":
        raise McapFormatError(f"names storage {storage!r}; only MCAP bags are read (storage 'mcap')", path)
    if not isinstance(files, list) or len(files) != 1 or not isinstance(files[0], str):
        raise McapFormatError(f"names {files!r} as the bag's files; a converted session is one .mcap", path)
    mcap = Path(folder) / Path(files[0]).name
    if not mcap.is_file():
        raise McapFormatError(f"names {files[0]}, which is not in the folder", path)
    return BagMetadata(
        path=path, mcap=mcap, topics=topics, message_count=count, start_ns=start, duration_ns=duration
    )
