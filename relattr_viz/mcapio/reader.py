"""Reading the project's own MCAP files, so that no later stage knows the NCLT layout.

:class:`SessionReader` checks that a file is whole and was made by ``relattr-viz convert``, and
gives the frames' times, poses and place classes, the descriptors with the model that made them,
and any frame's JPEG. It reads both profiles, told apart by the MCAP header's profile: the default
one (Foxglove protobuf messages in one file) and ``ros2`` (ROS 2 messages in CDR, read with the
project's own definitions once the file's are found the same), given as the rosbag2 folder, whose
metadata.yaml must agree with the .mcap, or as the .mcap in it. Poses come back in NCLT's axes either way.
Every problem is a :class:`~relattr_viz.errors.McapFormatError` that names the file and says what
is missing and how to make it. Opening the file safely is :mod:`.mcap_file`'s, decoding the
messages of either profile :mod:`.decoding`'s.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
from mcap.exceptions import McapError

from relattr_viz.errors import ConfigError, McapFormatError, option_flag, printable, shown
from relattr_viz.geo import NCLT_GEO, GeoReference, geo_from_dict
from relattr_viz.grid import PlaceGrid
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.decoding import check_poses, message_decoder, pose_values
from relattr_viz.mcapio.encoding import FOXGLOVE, ROS2
from relattr_viz.mcapio.mcap_file import open_mcap, read_summary, unreadable

__all = ["DescriptorArrays", "FrameTable", "GpsFixes", "SessionInfo", "SessionReader", "session_file"]

_REQUIRED = (S.IMAGE_TOPIC, S.POSE_TOPIC, S.PLACE_CLASS_TOPIC)


@dataclass(frozen=True)
class SessionInfo:
    """The metadata record: ``camera`` None for images not from a Ladybug3 camera, ``geo`` the
    local frame's place on the Earth (NCLT's when the record has none), ``format`` the reader that
    made the session (``nclt`` or ``vpr``)."""

    session: str
    camera: int | None
    grid: PlaceGrid
    tool_version: str
    metadata: dict[str, Any]
    geo: GeoReference = NCLT_GEO
    format: str = "nclt"


@dataclass(frozen=True)
class GpsFixes:
    """The GPS channel: one row per fix, sorted by time (frames without a fix have no row)."""

    utime: npt.NDArray[np.int64]
    latitude: npt.NDArray[np.float64]
    longitude: npt.NDArray[np.float64]


@dataclass(frozen=True)
class FrameTable:
    """One row per kept frame, sorted by time. ``names``: where each image came from (the place
    class's ``source``; the utime as text in files written before it was stored)."""

    utime: npt.NDArray[np.int64]
    xyz: npt.NDArray[np.float64]
    quat_xyzw: npt.NDArray[np.float64]
    class_id: npt.NDArray[np.int32]
    names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.utime.shape[0])


@dataclass(frozen=True)
class PlaceIds:
    """The ``/positives`` channel: each frame's place ids (indices into the metadata record's
    ``places``), sorted by time."""

    utime: npt.NDArray[np.int64]
    ids: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class DescriptorArrays:
    info: DescriptorChannelInfo
    utime: npt.NDArray[np.int64]
    scores: npt.NDArray[np.float32]
    absolute: npt.NDArray[np.float32]
    features: npt.NDArray[np.float16]


def session_file(path: Path) -> Path:
    """The MCAP file of a converted session: ``path`` itself, or the .mcap that a rosbag2
    folder's metadata.yaml names."""
    path = Path(path)
    if not path.is_dir():
        return path
    from relattr_viz.mcapio.ros2.bag import read_bag_metadata

    return read_bag_metadata(path).mcap


class SessionReader:
    """A read-only view of one converted session (an MCAP file, or a rosbag2 folder). Use as a
    context manager or call close()."""

    def __init__(self, path: Path, stream: BinaryIO | None = None) -> None:
        """Open ``path``; or read ``stream``, a file already open on it (its descriptor is
        duplicated, so closing the reader leaves ``stream`` open), named ``path`` in messages."""
        self.path = Path(path)
        bag = None
        if self.path.is_dir():
            from relattr_viz.mcapio.ros2.bag import read_bag_metadata

            bag = read_bag_metadata(self.path)
            self.path = bag.mcap
        if stream is not None:
            try:
                self._fh: BinaryIO = os.fdopen(os.dup(stream.fileno()), "rb")
                self._fh.seek(0)  # the duplicate shares the offset, wherever the last reader left it
            except OSError as exc:
                raise McapFormatError(f"cannot read: {exc.strerror or exc}", self.path) from exc
        else:
            self._fh = open_mcap(self.path)
        try:
            self._reader, summary = read_summary(self._fh, self.path)
        except McapFormatError:
            self.close()
            raise
        self._summary = summary
        self._topic_channel = {ch.topic: ch for ch in summary.channels.values()}
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        try:
            self.profile = self._read_profile()
            if bag is not None:
                types, counts, start, end = self._contents()
                bag.check(types, counts, start, end)
            self._info = self._read_info()
        except McapFormatError:
            self.close()
            raise

    # -- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> SessionReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- metadata ----------------------------------------------------------------------------
    def _read_profile(self) -> str:
        """``foxglove`` (MCAP profile "") or ``ros2``; another profile is a foreign file."""
        try:
            profile = self._reader.get_header().profile
        except (McapError, ValueError, EOFError, OSError, struct.error) as exc:
            raise unreadable(self.path, exc) from exc
        if profile == S.PROFILE:
            return FOXGLOVE
        if profile == ROS2:
            return ROS2
        raise McapFormatError(
            f"has the MCAP profile {printable(profile)!r}: not a file made by 'relattr-viz convert' "
            "(which writes protobuf channels, or the ros2 profile)",
            self.path,
        )

    def _contents(self) -> tuple[dict[str, str], dict[str, int], int, int]:
        """Type and message count per topic and the messages' time span, from the summary."""
        stats = self._summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        types: dict[str, str] = {}
        per_topic: dict[str, int] = {}
        for ch in self._summary.channels.values():
            schema = self._summary.schemas.get(ch.schema_id)
            types[ch.topic] = schema.name if schema is not None else ""
            per_topic[ch.topic] = int(counts.get(ch.id, 0))
        if stats is None or not stats.message_count:
            return types, per_topic, 0, 0
        return types, per_topic, int(stats.message_start_time), int(stats.message_end_time)

    @property
    def topics(self) -> set[str]:
        return set(self._topic_channel)

    @property
    def info(self) -> SessionInfo:
        return self._info

    def _read_info(self) -> SessionInfo:
        missing = [t for t in _REQUIRED if t not in self._topic_channel]
        md: dict[str, Any] | None = None
        try:
            for rec in self._reader.iter_metadata():
                if rec.name == S.METADATA_NAME:
                    md = json.loads(rec.metadata["json"])
        except (McapError, ValueError, KeyError, EOFError, OSError, struct.error, RecursionError) as exc:
            raise unreadable(self.path, exc) from exc
        if md is not None and not isinstance(md, dict):
            raise McapFormatError(
                f"malformed '{S.METADATA_NAME}' metadata record (not a JSON object)", self.path
            )
        if md is None or missing:
            what = []
            if missing:
                what.append("channels " + ", ".join(missing))
            if md is None:
                what.append(f"the '{S.METADATA_NAME}' metadata record")
            raise McapFormatError(
                f"lacks {' and '.join(what)}: not a file made by 'relattr-viz convert' "
                f"(make one with: relattr-viz convert ROOT {option_flag('session')} DATE "
                f"{option_flag('out')} FILE.mcap)",
                self.path,
            )
        try:
            grid = PlaceGrid.from_dict(md["grid"])
            camera = md.get("camera", 5)
            if camera is not None and (type(camera) is not int or camera not in range(6)):
                raise ValueError(f"camera {printable(shown(repr(camera)))[:40]}: not one of the six, 0..5")
            return SessionInfo(
                session=printable(str(md.get("session", ""))),
                camera=None if camera is None else int(camera),
                grid=grid,
                tool_version=str(md.get("tool_version", "")),
                metadata=md,
                geo=geo_from_dict(md.get("geo")),
                format=str(md.get("format", "nclt")),
            )
        except (KeyError, TypeError, ValueError, ConfigError) as exc:
            raise McapFormatError(
                f"malformed '{S.METADATA_NAME}' metadata record ({exc})", self.path
            ) from exc

    def descriptor_info(self) -> DescriptorChannelInfo | None:
        ch = self._topic_channel.get(S.DESCRIPTOR_TOPIC)
        if ch is None:
            return None
        try:
            return DescriptorChannelInfo.from_metadata(dict(ch.metadata))
        except (KeyError, ValueError) as exc:
            raise McapFormatError(f"descriptor channel metadata is malformed ({exc})", self.path) from exc

    def message_count(self, topic: str) -> int:
        ch = self._topic_channel.get(topic)
        stats = self._summary.statistics
        if ch is None or stats is None:
            return 0
        return int(stats.channel_message_counts.get(ch.id, 0))

    # -- messages ----------------------------------------------------------------------------
    def _decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A function from a message's bytes to the decoded message, checked once per topic."""
        dec = self._decoders.get(topic)
        if dec is None:
            ch = self._topic_channel.get(topic)
            schema = self._summary.schemas.get(ch.schema_id) if ch is not None else None
            dec = message_decoder(self.profile, topic, ch, schema, self.path)
            self._decoders[topic] = dec
        return dec

    def _iter(self, topic: str, start_ns: int | None = None, end_ns: int | None = None) -> Iterator[Any]:
        decode = self._decoder(topic)
        try:
            for _schema, _channel, message in self._reader.iter_messages(
                topics=[topic], starting_at=start_ns, ending_before=end_ns
            ):
                yield message.log_time, decode(message.data)
        except McapFormatError:
            raise
        except Exception as exc:  # the mcap, protobuf and CDR decoders raise many kinds on bad bytes
            raise unreadable(self.path, exc) from exc

    def _read(self, topic: str, fields: Callable[[Any], Any]) -> Iterator[tuple[int, Any]]:
        """(utime, ``fields`` of the message) of every message on ``topic``; a field the message
        lacks or holds in another type is an error naming the file, the topic and the frame."""
        for t, m in self._iter(topic):
            try:
                yield t // 1000, fields(m)
            except (AttributeError, TypeError, ValueError, OverflowError) as exc:
                raise McapFormatError(f"{topic} message at utime {t // 1000}: {exc}", self.path) from exc

    def frames(self) -> FrameTable:
        """Times, poses and place classes of every frame, sorted by time; poses within the bound."""
        poses = list(self._read(S.POSE_TOPIC, lambda m: pose_values(self.profile, m)))
        classes = list(self._read(S.PLACE_CLASS_TOPIC, lambda m: (int(m.class_id), getattr(m, "source", ""))))
        ut = np.asarray([u for u, _ in poses], dtype=np.int64)
        if not np.array_equal(ut, np.asarray([u for u, _ in classes], dtype=np.int64)):
            raise McapFormatError("pose and place-class channels do not hold the same frames", self.path)
        arr = np.asarray([v for _, v in poses], dtype=np.float64).reshape(-1, 7)
        check_poses(ut, arr, self.path)
        return FrameTable(
            utime=ut,
            xyz=np.ascontiguousarray(arr[:, :3]),
            quat_xyzw=np.ascontiguousarray(arr[:, 3:]),
            class_id=np.asarray([c for _, (c, _) in classes], dtype=np.int32),
            names=tuple(source or str(u) for u, (_, source) in classes),
        )

    def place_ids(self) -> PlaceIds | None:
        """Each frame's place ids (``/positives``), sorted by time; None in a file without them
        (positives by radius, or written before they were stored)."""
        if S.POSITIVES_TOPIC not in self._topic_channel:
            return None
        ts: list[int] = []
        ids: list[tuple[int, ...]] = []
        for t, m in self._iter(S.POSITIVES_TOPIC):
            ts.append(t // 1000)
            ids.append(tuple(int(v) for v in m.place_ids))
        return PlaceIds(np.asarray(ts, dtype=np.int64), tuple(ids))

    def gps(self) -> GpsFixes:
        """Time, latitude and longitude of every GPS fix."""
        ts: list[int] = []
        ll: list[tuple[float, float]] = []
        if S.GPS_TOPIC in self._topic_channel:
            for t, m in self._iter(S.GPS_TOPIC):
                ts.append(t // 1000)
                ll.append((m.latitude, m.longitude))
        arr = np.asarray(ll, dtype=np.float64).reshape(-1, 2)
        return GpsFixes(
            utime=np.asarray(ts, dtype=np.int64),
            latitude=np.ascontiguousarray(arr[:, 0]),
            longitude=np.ascontiguousarray(arr[:, 1]),
        )

    def descriptors(self) -> DescriptorArrays:
        """Every frame's descriptor; McapFormatError if the file has none."""
        info = self.descriptor_info()
        if info is None:
            raise McapFormatError(
                f"has no {S.DESCRIPTOR_TOPIC} channel (convert again without "
                f"{option_flag('descriptors', negated=True)} to compute descriptors)",
                self.path,
            )
        ts: list[int] = []
        scores: list[list[float]] = []
        absolute: list[list[float]] = []
        feats: list[bytes] = []
        m_dim = len(info.attribute_names)
        for t, m in self._iter(S.DESCRIPTOR_TOPIC):
            if (
                m.feature_dim != info.feature_dim
                or len(m.feature_f16) != 2 * info.feature_dim
                or len(m.attribute_scores) != m_dim
            ):
                raise McapFormatError(
                    f"descriptor at utime {t // 1000} does not match the channel's dimensions", self.path
                )
            ts.append(t // 1000)
            scores.append(list(m.attribute_scores))
            absolute.append(list(m.absolute_attributes))
            feats.append(bytes(m.feature_f16))
        n = len(ts)
        k = len(absolute[0]) if absolute else 0
        if any(len(a) != k for a in absolute):
            raise McapFormatError("absolute attributes differ in length between frames", self.path)
        return DescriptorArrays(
            info=info,
            utime=np.asarray(ts, dtype=np.int64),
            scores=np.asarray(scores, dtype=np.float32).reshape(n, m_dim),
            absolute=np.asarray(absolute, dtype=np.float32).reshape(n, k),
            features=np.frombuffer(b"".join(feats), dtype="<f2")
            .astype(np.float16)
            .reshape(n, info.feature_dim),
        )

    def images(self, utimes: Sequence[int] | None = None) -> Iterator[tuple[int, bytes]]:
        """(utime, JPEG bytes) of the given frames (all when None), in time order."""
        if utimes is None:
            for t, m in self._iter(S.IMAGE_TOPIC):
                yield t // 1000, bytes(m.data)
            return
        for u in sorted(set(int(v) for v in utimes)):
            ns = u * 1000
            found = False
            for t, m in self._iter(S.IMAGE_TOPIC, ns, ns + 1):
                found = True
                yield t // 1000, bytes(m.data)
                break
            if not found:
                raise McapFormatError(f"has no image at utime {u}", self.path)
