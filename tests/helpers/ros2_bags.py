"""Crafted rosbag2 folders for the fault suite: a converted bag copied under a new name, its
metadata.yaml edited, or its .mcap rewritten with another message definition for one topic (the
type's name kept) and its messages re-encoded or kept byte for byte."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import yaml

Edit = Callable[[dict[str, Any]], None]


def keep(data: bytes) -> bytes:
    """A message's bytes as they were (for :func:`rewrite_topic`'s ``raw``)."""
    return data


def append_sequence_count(count: int) -> Callable[[bytes], bytes]:
    """A message's bytes followed by a CDR sequence count (aligned to 4 after the header)."""

    def edit(data: bytes) -> bytes:
        pad = -(len(data) - 4) % 4
        return data + b"\x00" * pad + count.to_bytes(4, "little")

    return edit


def copy_bag(src: Path, dest: Path) -> Path:
    """``src`` copied to ``dest``, its .mcap renamed to ``dest``'s name as metadata.yaml says."""
    shutil.copytree(src, dest)
    (dest / f"{src.name}_0.mcap").rename(dest / f"{dest.name}_0.mcap")
    meta = dest / "metadata.yaml"
    meta.write_text(meta.read_text().replace(f"{src.name}_0.mcap", f"{dest.name}_0.mcap"))
    return dest


def edit_metadata(bag: Path, edit: Edit) -> None:
    """Change ``rosbag2_bagfile_information`` of the bag's metadata.yaml in place."""
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    edit(doc["rosbag2_bagfile_information"])
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))


def _plain(value: Any) -> Any:
    """A decoded message as dicts and lists (what mcap_ros2's encoder takes)."""
    if isinstance(value, SimpleNamespace) or hasattr(value, "__slots__"):
        return {k: _plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def rewrite_topic(
    bag: Path,
    topic: str,
    definition: str | None = None,
    edit: Edit | None = None,
    *,
    raw: Callable[[bytes], bytes] | None = None,
    only_first: bool = False,
) -> None:
    """Rewrite the bag's .mcap with ``definition`` as the schema of ``topic`` (None: its own) and
    each of its messages decoded with the old definition, changed by ``edit`` (only the first one
    when ``only_first``) and encoded with the new one; ``raw``: each message's bytes changed by it
    instead (``keep`` leaves them as they were)."""
    mcap = bag / f"{bag.name}_0.mcap"
    rewrite_mcap(mcap, mcap, topic, definition, edit, raw=raw, only_first=only_first)


def rewrite_mcap(
    src: Path,
    dest: Path,
    topic: str | None = None,
    definition: str | None = None,
    edit: Callable[[Any], None] | None = None,
    *,
    raw: Callable[[bytes], bytes] | None = None,
    only_first: bool = False,
    metadata: Edit | None = None,
) -> Path:
    """``src`` written again to ``dest`` record by record: ``topic`` as :func:`rewrite_topic` says
    (in the default profile ``edit`` gets the protobuf message), the relattr-viz metadata record
    changed by ``metadata``."""
    import io

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    reader = make_reader(io.BytesIO(src.read_bytes()))
    summary = reader.get_summary()
    assert summary is not None
    header = reader.get_header()
    out = io.BytesIO()
    w = Writer(out, compression=CompressionType.NONE)
    w.start(profile=header.profile, library=header.library)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    coders: dict[int, tuple[Any, Any]] = {}
    for ch in sorted(summary.channels.values(), key=lambda c: c.id):
        schema = summary.schemas[ch.schema_id]
        data = schema.data
        if ch.topic == topic and definition is not None:
            data = definition.encode()
        key = ch.schema_id if ch.topic != topic else -1 - ch.id
        if key not in schema_ids:
            schema_ids[key] = w.register_schema(schema.name, schema.encoding, data)
        channel_ids[ch.id] = w.register_channel(
            ch.topic, ch.message_encoding, schema_ids[key], dict(ch.metadata)
        )
        if ch.topic == topic:
            coders[ch.id] = _coders(header.profile, topic, schema.name, schema.data, data)
    first = True
    for _schema, ch, msg in reader.iter_messages(log_time_order=False):
        payload = msg.data
        if ch.id in coders and raw is not None:
            payload = raw(payload)
        elif ch.id in coders and (first or not only_first):
            dec, enc = coders[ch.id]
            m = dec(payload)
            if edit is not None:
                edit(m)
            payload = enc(m)
            first = False
        w.add_message(channel_ids[ch.id], msg.log_time, payload, msg.publish_time, msg.sequence)
    for md in reader.iter_metadata():
        fields = dict(md.metadata)
        if metadata is not None and md.name == "relattr_viz":
            record = json.loads(fields["json"])
            metadata(record)
            fields["json"] = json.dumps(record)
        w.add_metadata(md.name, fields)
    w.finish()
    dest.write_bytes(out.getvalue())
    return dest


def _coders(profile: str, topic: str, name: str, old: bytes, new: bytes) -> tuple[Any, Any]:
    """(decode, encode) of ``topic``'s messages: ROS 2 as dicts (decoded with the ``old``
    definition, encoded with the ``new`` one), protobuf as messages of the project's classes."""
    if profile != "ros2":
        from relattr_viz.mcapio import schemas as S

        cls = S.MESSAGE_TYPES[topic]

        def decode(data: bytes) -> Any:
            m = cls()
            m.ParseFromString(data)
            return m

        return decode, lambda m: m.SerializeToString()
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    dec = generate_dynamic(name, old.decode())[name]
    enc = serialize_dynamic(name, new.decode())[name]
    return (lambda data: _plain(dec(data))), enc
