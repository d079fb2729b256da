"""The project's ROS 2 message definitions, registered in an independent reader (rosbags)."""

from __future__ import annotations

from tests.helpers.paths import REPO

SCHEMAS = REPO / "schemas" / "relattr_viz_msgs" / "msg"


def typestore() -> object:
    """ROS 2 Humble's type store with the project's messages (schemas/relattr_viz_msgs) registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for f in sorted(SCHEMAS.glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"relattr_viz_msgs/msg/{f.stem}"))
    store.register(types)
    return store
