"""Decoding a converted session's messages in either profile: Foxglove protobuf messages (the
default) or ROS 2 messages in CDR (``ros2``, decoded with the project's own definitions once the
file's are found to be the same, :mod:`.ros2.definitions`), each channel checked against the schema
its topic must have; poses in NCLT's axes, within the positions' bound."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.records import Channel, Schema

from relattr_viz.errors import McapFormatError, printable, shown
from relattr_viz.limits import MAX_ABS_POSITION_M
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.encoding import ROS2

__all__ = ["POSE_FIELDS", "check_poses", "message_decoder", "pose_values"]

#: the seven values of a pose, in NCLT's axes
POSE_FIELDS = ("x (north)", "y (east)", "z (down)", "qx", "qy", "qz", "qw")


def _expected(profile: str, topic: str) -> tuple[str, str]:
    """(schema name, message encoding) of ``topic`` in ``profile``."""
    if profile == ROS2:
        from relattr_viz.mcapio.ros2.encoder import MESSAGE_TYPES

        return MESSAGE_TYPES[topic], "cdr"
    return _protobuf_type(topic).DESCRIPTOR.full_name, "protobuf"


def _protobuf_type(topic: str) -> Any:
    """The message class of ``topic`` in the default profile (optional channels included)."""
    return S.MESSAGE_TYPES.get(topic) or S.OPTIONAL_TYPES[topic]


def message_decoder(
    profile: str, topic: str, channel: Channel | None, schema: Schema | None, path: Path
) -> Callable[[bytes], Any]:
    """A function from a message's bytes on ``topic`` (its ``channel`` and ``schema`` in the file
    ``path``) to the decoded message; McapFormatError when the channel is missing or has another
    schema or encoding than ``profile`` gives the topic."""
    name, encoding = _expected(profile, topic)
    if channel is None:
        raise McapFormatError(f"has no {topic} channel", path)
    if schema is None or schema.name != name or channel.message_encoding != encoding:
        found = printable(shown(schema.name))[:80] if schema is not None else "none"
        raise McapFormatError(
            f"channel {topic} has schema {found} ({printable(shown(channel.message_encoding))[:40]}), "
            f"expected {name} ({encoding})",
            path,
        )
    if profile == ROS2:
        return _ros2_decoder(topic, name, schema, path)
    cls = _protobuf_type(topic)

    def decode(data: bytes) -> Any:
        msg = cls()
        msg.ParseFromString(data)
        return msg

    return decode


def _ros2_decoder(topic: str, name: str, schema: Schema, path: Path) -> Callable[[bytes], Any]:
    """The decoder of ``topic``'s CDR messages: the file's definition must be the project's own
    (:func:`~relattr_viz.mcapio.ros2.definitions.check_definition`), and the messages are read
    with the project's, every array bounded by the bytes left."""
    from relattr_viz.mcapio.ros2.cdr_reader import CdrError, message_reader
    from relattr_viz.mcapio.ros2.definitions import check_definition, parse_definitions
    from relattr_viz.mcapio.ros2.msgdefs import schema_text

    if schema.encoding != "ros2msg":
        raise McapFormatError(
            f"channel {topic}: its schema encoding is {printable(shown(schema.encoding))[:40]!r}, "
            "not a ros2msg definition",
            path,
        )
    expected = parse_definitions(name, schema_text(name))
    check_definition(topic, name, schema.data, expected, path)
    read = message_reader(expected, name)

    def decode(data: bytes) -> Any:
        try:
            return read(data)
        except CdrError as exc:
            raise McapFormatError(f"channel {topic}: a message that is not a {name} ({exc})", path) from exc

    return decode


def pose_values(profile: str, m: Any) -> tuple[float, ...]:
    """x, y, z and the quaternion (x, y, z, w) of a decoded pose message, in NCLT's axes."""
    p, o = m.pose.position, m.pose.orientation
    if profile != ROS2:
        return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    from relattr_viz.mcapio.ros2.frames import enu_to_ned

    xyz, q = enu_to_ned((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
    return (*xyz, *q)


def check_poses(utime: npt.NDArray[np.int64], values: npt.NDArray[np.float64], path: Path) -> None:
    """McapFormatError at the first pose value (``values``: one row of :data:`POSE_FIELDS` per
    frame) that is neither NaN (a frame without a position) nor within ±1000 km, the bound of every
    position the tool reads (:data:`~relattr_viz.limits.MAX_ABS_POSITION_M`)."""
    with np.errstate(invalid="ignore"):
        bad = ~(np.isnan(values) | (np.abs(values) <= MAX_ABS_POSITION_M))
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise McapFormatError(
            f"the pose at utime {int(utime[i])} has {POSE_FIELDS[j]} {float(values[i, j]):g}, beyond the "
            f"±{MAX_ABS_POSITION_M / 1000:.0f} km that bounds every position",
            path,
        )
