"""The ROS 2 message definitions (relattr_viz/mcapio/ros2/msgdefs.py) ship with the package and parse
in rosbags."""

from __future__ import annotations

from relattr_viz.mcapio.ros2.encoder import MESSAGE_TYPES
from relattr_viz.mcapio.ros2.msgdefs import MSG_DIR, schema_text
from tests.helpers.ros2 import SCHEMAS


def test_message_definitions_ship_with_the_package_and_parse_in_rosbags() -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    assert sorted(p.name for p in SCHEMAS.glob("*.msg")) == sorted(p.name for p in MSG_DIR.glob("*.msg"))
    cmake = (SCHEMAS.parent / "CMakeLists.txt").read_text()
    for f in SCHEMAS.glob("*.msg"):
        assert (MSG_DIR / f.name).read_text() == f.read_text(), f"copy schemas/{f.name} into {MSG_DIR}"
        assert f'"msg/{f.name}"' in cmake, f"the ROS 2 package does not build {f.name}"
    # every standard type's written definition has the fields ROS 2 (Humble) gives it
    store = get_typestore(Stores.ROS2_HUMBLE)
    for msgtype in set(MESSAGE_TYPES.values()) - {
        "relattr_viz_msgs/msg/PlaceClass",
        "relattr_viz_msgs/msg/PlacePositives",
        "relattr_viz_msgs/msg/FrameDescriptor",
    }:
        first = schema_text(msgtype).split("=" * 80)[0]
        ours = get_types_from_msg(first, msgtype)[msgtype]
        theirs = store.fielddefs[msgtype]
        assert [f[0] for f in ours[1]] == [f[0] for f in theirs[1]], msgtype
