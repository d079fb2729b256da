"""The Foxglove layout shipped in docs/: valid, complete, and naming only what convert writes."""

from __future__ import annotations

import json
from typing import Any

from relattr_viz.mcapio.schemas import MESSAGE_TYPES
from tests.helpers.foxglove import layout_leaves, topic_refs
from tests.helpers.paths import REPO

LAYOUT = REPO / "docs" / "foxglove-layout.json"


def _field_exists(message_class: Any, path: list[str]) -> bool:
    descriptor = message_class.DESCRIPTOR
    for name in path:
        field = descriptor.fields_by_name.get(name)
        if field is None:
            return False
        descriptor = field.message_type  # None for a scalar: the path must end there
        if descriptor is None and name != path[-1]:
            return False
    return True


def test_layout_is_valid_and_names_only_written_topics_and_fields() -> None:
    doc = json.loads(LAYOUT.read_text())
    panels = doc["configById"]
    leaves = list(layout_leaves(doc["layout"]))
    assert sorted(leaves) == sorted(panels), "every panel is placed once and every placed panel is configured"
    kinds = {pid.split("!", 1)[0] for pid in panels}
    assert {"Image", "map", "Plot"} <= kinds  # image, map (LocationFix) and pose plot panels
    refs = [r for cfg in panels.values() for r in topic_refs(cfg)]
    assert refs, "the layout names no topic"
    for ref in refs:
        topic, _, fields = ref.partition(".")
        assert topic in MESSAGE_TYPES, f"{ref!r} names a topic convert does not write"
        if fields:
            assert _field_exists(MESSAGE_TYPES[topic], fields.split(".")), f"{ref!r} names no such field"
    topics = {r.partition(".")[0] for r in refs}
    assert {"/camera/image/compressed", "/gps/fix", "/pose", "/place_class"} <= topics


def test_field_check_can_fail() -> None:
    assert not _field_exists(MESSAGE_TYPES["/pose"], ["pose", "position", "w"])
    assert _field_exists(MESSAGE_TYPES["/pose"], ["pose", "orientation", "w"])
