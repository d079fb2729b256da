"""The Foxglove layout for the ros2 profile's topics (docs/foxglove-layout-ros2.json): valid,
complete, and naming only the topics and fields of the ROS 2 messages that convert writes."""

from __future__ import annotations

import json
from typing import Any

from relattr_viz.mcapio.ros2.encoder import MESSAGE_TYPES
from tests.helpers.foxglove import layout_leaves, topic_refs
from tests.helpers.paths import REPO
from tests.helpers.ros2 import typestore

LAYOUT = REPO / "docs" / "foxglove-layout-ros2.json"


def _store() -> Any:
    return typestore()


def _field_exists(store: Any, msgtype: str, path: list[str]) -> bool:
    for i, name in enumerate(path):
        fields = dict(store.fielddefs[msgtype][1])
        if name not in fields:
            return False
        node, info = fields[name]
        if node == 2:  # a message: the path may go on
            msgtype = info[0] if isinstance(info, tuple) else info
        elif i != len(path) - 1:
            return False
    return True


def test_ros2_layout_names_only_written_topics_and_fields() -> None:
    doc = json.loads(LAYOUT.read_text())
    panels = doc["configById"]
    assert sorted(layout_leaves(doc["layout"])) == sorted(panels)
    assert {"Image", "3D", "map", "Plot"} <= {pid.split("!", 1)[0] for pid in panels}
    refs = [r for cfg in panels.values() for r in topic_refs(cfg)]
    refs += [t for cfg in panels.values() for t in cfg.get("topics", {})]
    store = _store()
    for ref in refs:
        topic, _, fields = ref.partition(".")
        assert topic in MESSAGE_TYPES, f"{ref!r} names a topic convert does not write"
        if fields:
            assert _field_exists(store, MESSAGE_TYPES[topic], fields.split(".")), (
                f"{ref!r} names no such field"
            )
    assert {"/camera/image/compressed", "/gps/fix", "/pose", "/place_class"} <= {
        r.partition(".")[0] for r in refs
    }
    follow = [cfg["followTf"] for cfg in panels.values() if "followTf" in cfg]
    assert follow == ["base_link"]


def test_ros2_field_check_can_fail() -> None:
    store = _store()
    assert not _field_exists(store, MESSAGE_TYPES["/pose"], ["pose", "position", "w"])
    assert _field_exists(store, MESSAGE_TYPES["/pose"], ["pose", "orientation", "w"])
    assert not _field_exists(store, MESSAGE_TYPES["/place_class"], ["class_id", "x"])
