"""Writing one session as an MCAP file, in either profile (see :mod:`relattr_viz.mcapio.encoding`).

Images stream into the file as they come; the small per-frame channels (pose, transform, GPS fix,
place class, descriptor) are held back and written after the images, so that they sit in chunks of
their own and a later stage reads them without unpacking a single image chunk.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from relattr_viz.errors import printable
from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.encoding import (
    CameraIntrinsics,
    ChannelSpec,
    DescriptorFacts,
    FrameFacts,
    MessageEncoder,
)
from relattr_viz.mcapio.protobuf import ProtobufEncoder

__all__ = ["FrameRecord", "SessionWriter", "WrittenStats"]


@dataclass(frozen=True)
class FrameRecord:
    """Everything kept for one frame."""

    utime: int
    jpeg: bytes
    xyz: npt.NDArray[np.float64]
    quat_xyzw: npt.NDArray[np.float64]
    class_id: int
    scores: npt.NDArray[np.float32] | None = None
    absolute: npt.NDArray[np.float32] | None = None
    feature: npt.NDArray[np.float16] | None = None
    latlon: tuple[float, float] | None = None  # a fix of its own; None: from the writer's geo reference
    name: str = ""  # where the image came from (PlaceClass.source): file name, or Cam<k>/<utime>.tiff
    places: tuple[int, ...] = ()  # place ids that define its positives (``/positives``, where written)


@dataclass
class _Held:
    log_time: int
    channel: int
    data: bytes


@dataclass
class SessionWriter:
    """Writes frames to an already-open binary stream (a file, or io.BytesIO in tests).

    ``camera`` is the Ladybug3 camera of NCLT frames, None for other images. ``geo`` places the
    local frame on the Earth for the GPS fixes; any other reference than NCLT's is stored in the
    metadata record's ``geo`` entry (a frame without a fix of its own and without a georeferenced
    frame gets no fix). ``encoder`` is the profile's (default: Foxglove's protobuf schemas).
    """

    stream: BinaryIO
    grid: PlaceGrid
    camera: int | None
    metadata: dict[str, Any]
    descriptors: DescriptorChannelInfo | None = None
    chunk_size: int = 4 * 1024 * 1024
    geo: GeoReference = NCLT_GEO
    encoder: MessageEncoder = field(default_factory=ProtobufEncoder)
    intrinsics: CameraIntrinsics | None = None  # the camera's model, where the source knows it
    positives: bool = False  # write each frame's place ids (``/positives``: positives by place)
    _writer: Writer = field(init=False)
    _channels: dict[str, int] = field(init=False, default_factory=dict)
    _specs: dict[str, ChannelSpec] = field(init=False, default_factory=dict)
    _held: list[_Held] = field(init=False, default_factory=list)
    _count: int = field(init=False, default=0)
    _stats: WrittenStats = field(init=False)

    def __post_init__(self) -> None:
        self._writer = Writer(self.stream, chunk_size=self.chunk_size, compression=CompressionType.NONE)
        from relattr_viz import __version__

        self._writer.start(profile=self.encoder.mcap_profile, library=f"relattr-viz {__version__}")
        topics = [S.IMAGE_TOPIC, S.POSE_TOPIC, S.TF_TOPIC, S.GPS_TOPIC, S.PLACE_CLASS_TOPIC]
        if self.positives:
            topics.append(S.POSITIVES_TOPIC)
        if self.intrinsics is not None:
            topics.insert(1, S.CAMERA_INFO_TOPIC)
        if self.descriptors is not None:
            topics.append(S.DESCRIPTOR_TOPIC)
        own: dict[str, dict[str, str]] = {}
        if self.descriptors is not None:
            own[S.DESCRIPTOR_TOPIC] = self.descriptors.to_metadata()
        own[S.IMAGE_TOPIC] = {"camera": f"Cam{self.camera}"} if self.camera is not None else {}
        for spec in self.encoder.channels(topics, own):
            schema_id = self._writer.register_schema(
                name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
            )
            md = {k: printable(v) for k, v in spec.metadata.items()}  # a model file name need not be UTF-8
            self._channels[spec.topic] = self._writer.register_channel(
                topic=spec.topic, message_encoding=spec.message_encoding, schema_id=schema_id, metadata=md
            )
            self._specs[spec.topic] = spec
        self._stats = WrittenStats()

    @property
    def frames_written(self) -> int:
        return self._count

    @property
    def channels(self) -> list[ChannelSpec]:
        """The channels registered, in order."""
        return list(self._specs.values())

    @property
    def stats(self) -> WrittenStats:
        """Messages written per topic and their time span (complete after :meth:`finish`)."""
        return self._stats

    def add(self, frame: FrameRecord) -> None:
        """Write the frame's image now; hold its pose, transform, GPS fix, place class and
        descriptor for :meth:`finish`."""
        facts = self._facts(frame)
        self._writer.add_message(
            channel_id=self._channels[S.IMAGE_TOPIC],
            log_time=facts.ns,
            publish_time=facts.ns,
            data=self.encoder.image(facts),
            sequence=self._count,
        )
        self._stats.note(S.IMAGE_TOPIC, facts.ns)
        for topic, data in self.encoder.held(facts, first=self._count == 0):
            self._held.append(_Held(facts.ns, self._channels[topic], data))
            self._stats.note(topic, facts.ns)
        self._count += 1

    def _facts(self, frame: FrameRecord) -> FrameFacts:
        """What is written of ``frame``, in the local frame."""
        x, y, z = (float(v) for v in frame.xyz)
        qx, qy, qz, qw = (float(v) for v in frame.quat_xyzw)
        cid = int(frame.class_id)
        row, col = divmod(cid, self.grid.cols) if cid != NO_CLASS else (-1, -1)
        return FrameFacts(
            ns=int(frame.utime) * 1000,
            frame_id=f"lb3_cam{self.camera}" if self.camera is not None else S.CAMERA_FRAME,
            jpeg=frame.jpeg,
            xyz=(x, y, z),
            quat_xyzw=(qx, qy, qz, qw),
            fix=self._fix((x, y, z), frame.latlon),
            class_id=cid,
            row=row,
            col=col,
            label=self.grid.label(cid),
            source=printable(frame.name),
            descriptor=self._descriptor(frame) if self.descriptors is not None else None,
            intrinsics=self.intrinsics,
            places=tuple(sorted({int(p) for p in frame.places})) if self.positives else None,
        )

    def _fix(
        self, xyz: tuple[float, float, float], latlon: tuple[float, float] | None
    ) -> tuple[float, float, float] | None:
        """The GPS fix: the frame's own, else its position through the geo reference; None
        when there is neither."""
        if latlon is None and not self.geo.georeferenced:
            return None
        x, y, z = xyz
        lat, lon, alt = self.geo.to_latlon(x, y, z) if self.geo.georeferenced else (0.0, 0.0, 0.0)
        if latlon is not None:
            lat, lon = latlon
            alt = self.geo.altitude - z
        return float(lat), float(lon), float(alt)

    @staticmethod
    def _descriptor(frame: FrameRecord) -> DescriptorFacts:
        if frame.scores is None or frame.feature is None or frame.absolute is None:
            raise ValueError("descriptor channel is on but the frame has no descriptor")
        feat = np.asarray(frame.feature, dtype="<f2").reshape(-1)
        return DescriptorFacts(
            scores=tuple(float(v) for v in frame.scores),
            absolute=tuple(float(v) for v in frame.absolute),
            feature_f16=feat.tobytes(),
            feature_dim=int(feat.size),
        )

    def finish(self) -> None:
        """Write the held channels, the metadata record, and the summary."""
        seq: dict[int, int] = {}
        for h in self._held:
            n = seq.get(h.channel, 0)
            seq[h.channel] = n + 1
            self._writer.add_message(
                channel_id=h.channel, log_time=h.log_time, publish_time=h.log_time, data=h.data, sequence=n
            )
        self._held.clear()
        md = dict(self.metadata)
        md["grid"] = self.grid.to_dict()
        md["camera"] = self.camera
        md["frames"] = self._count
        if self.geo != NCLT_GEO:
            md["geo"] = self.geo.to_dict()
        if self.descriptors is not None:
            md["descriptors"] = self.descriptors.to_metadata()
        flat = {
            k: (printable(v) if isinstance(v, str) else json.dumps(v, sort_keys=True)) for k, v in md.items()
        }
        flat["json"] = json.dumps(md, sort_keys=True)
        self._writer.add_metadata(S.METADATA_NAME, flat)
        self._writer.finish()  # type: ignore[no-untyped-call]


@dataclass
class WrittenStats:
    """Messages per topic and the time span of all messages (nanoseconds)."""

    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None

    def note(self, topic: str, ns: int) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.start_ns = ns if self.start_ns is None else min(self.start_ns, ns)
        self.end_ns = ns if self.end_ns is None else max(self.end_ns, ns)
