"""Reading a Foxglove layout (docs/foxglove-layout*.json): its panels and the message paths they name."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any


def layout_leaves(node: Any) -> Iterator[str]:
    """The panel ids of a layout tree, checking each split on the way."""
    if isinstance(node, str):
        yield node
    else:
        assert set(node) >= {"first", "second", "direction"}, node
        assert node["direction"] in ("row", "column")
        yield from layout_leaves(node["first"])
        yield from layout_leaves(node["second"])


def topic_refs(config: dict[str, Any]) -> Iterator[str]:
    """Every message path (``/topic`` or ``/topic.field.sub``) a panel config names."""
    if "imageMode" in config:
        yield config["imageMode"]["imageTopic"]
    if "followTopic" in config:
        yield config["followTopic"]
    yield from config.get("topicColors", {})
    yield from config.get("disabledTopics", [])
    for p in config.get("paths", []):
        yield p["value"]
    if "topicPath" in config:
        yield config["topicPath"]
