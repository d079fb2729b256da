"""Is an existing output the file that converting this session with these options would write?

A many-session run skips a session whose output already exists and passes :func:`check_output`,
so that an interrupted run resumes where it stopped. Outputs are written atomically (a killed run
leaves no file at the final path), so what this guards against is a file that is damaged, or was
made from other inputs, with other options, another model, or another version of the tool.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from pathlib import Path
from typing import Any

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import output_metadata, resolve_grid
from relattr_viz.errors import McapFormatError, RelattrError
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.reader import SessionReader, session_file
from relattr_viz.positive_kinds import RADIUS, metric_positions
from relattr_viz.sources.types import FrameSource, read_reference

__all__ = ["check_output"]

#: what the metadata record holds besides convert's own entries (written by SessionWriter)
_WRITER_KEYS = ("grid", "camera", "frames", "geo", "descriptors")
_EVERY_FRAME = (S.IMAGE_TOPIC, S.POSE_TOPIC, S.TF_TOPIC, S.PLACE_CLASS_TOPIC)


def _plain(value: Any) -> Any:
    """A value as the metadata record's JSON holds it (tuples become lists, and so on)."""
    return json.loads(json.dumps(value, sort_keys=True))


def _counts(path: Path) -> Counter[str]:
    """Messages per topic, read through every chunk with its CRC checked."""
    from mcap.reader import make_reader

    counts: Counter[str] = Counter()
    try:
        with session_file(path).open("rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            for _schema, channel, _message in reader.iter_messages():
                counts[channel.topic] += 1
    except Exception as exc:  # the mcap library raises many kinds on damaged bytes
        raise McapFormatError(f"unreadable MCAP ({type(exc).__name__}: {exc})", path) from exc
    return counts


def _inputs_text(entry: Any) -> str:
    if not isinstance(entry, dict):
        return "no record of them"
    return f"{entry.get('files')} files of {entry.get('bytes')} bytes, digest {str(entry.get('sha256'))[:12]}"


def _differs(stored: dict[str, Any], expected: dict[str, Any]) -> str | None:
    for key in sorted(set(stored) | set(expected)):
        if key == "created_utc":
            continue
        a, b = stored.get(key), _plain(expected.get(key))
        if a == b:
            continue
        if key == "inputs":
            return f"was made from other inputs ({_inputs_text(a)} then, {_inputs_text(b)} now)"
        if key == "options" and isinstance(a, dict) and isinstance(b, dict):
            names = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            shown = ", ".join(f"{k} {a.get(k)!r}, now {b.get(k)!r}" for k in names[:3])
            return f"was made with other options ({shown})"
        return f"has another {key!r} in its metadata ({a!r}, now {b!r})"
    return None


def check_output(
    out: Path, source: FrameSource, options: ConvertOptions, channel: DescriptorChannelInfo | None
) -> str | None:
    """None when ``out`` is whole (every CRC, one message per frame on every per-frame channel)
    and was made from ``source`` with ``options`` and the model of ``channel`` (None: no
    descriptors) by this version of the tool; otherwise what is wrong, in a few words."""
    out = Path(out)
    try:
        with SessionReader(out) as reader:
            info = reader.info
            stored_channel = reader.descriptor_info()
            profile = reader.profile
        counts = _counts(out)
    except McapFormatError as exc:
        return f"is not a complete converted session ({exc.detail})"
    if profile != options.profile:
        return f"was written in the {profile} profile, this run writes {options.profile}"
    if stored_channel != channel:
        have = "no descriptors" if stored_channel is None else f"descriptors of {stored_channel.model_name}"
        want = "none" if channel is None else f"those of {channel.model_name}"
        return f"holds {have}, this run writes {want}"
    try:
        reference = read_reference(options.grid_from) if options.grid_from is not None else None
        opened = source.open(options.read_options(), reference)
        expected = output_metadata(source, options, opened, reference)
        grid = resolve_grid(options, opened, reference)
    except RelattrError as exc:
        return f"cannot be checked against its inputs ({exc})"
    except (OSError, struct.error) as exc:
        return f"cannot be checked against its inputs ({type(exc).__name__}: {exc})"
    stored = {k: v for k, v in info.metadata.items() if k not in _WRITER_KEYS}
    problem = _differs(stored, expected)
    if problem is not None:
        return problem
    if info.grid != grid:
        return "has another place grid"
    if info.camera != opened.camera:
        return f"holds camera {info.camera}, this run converts camera {opened.camera}"
    frames = info.metadata.get("frames")
    if not isinstance(frames, int):
        return "has no frame count in its metadata"
    topics: tuple[str, ...] = (*_EVERY_FRAME, S.DESCRIPTOR_TOPIC) if channel is not None else _EVERY_FRAME
    if not metric_positions(str(expected.get("positives", RADIUS))):  # each frame's place ids too
        topics = (*topics, S.POSITIVES_TOPIC)
    for topic in topics:
        if counts[topic] != frames:
            return f"holds {counts[topic]} messages on {topic}, but its metadata says {frames} frames"
    if counts[S.GPS_TOPIC] > frames:
        return f"holds more GPS fixes ({counts[S.GPS_TOPIC]}) than frames ({frames})"
    return None
