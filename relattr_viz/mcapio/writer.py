"""Writing one session as an MCAP file.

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

from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.limits import printable
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.channels import DescriptorChannelInfo

__all__ = ["FrameRecord", "SessionWriter"]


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
    frame gets no fix).
    """

    stream: BinaryIO
    grid: PlaceGrid
    camera: int | None
    metadata: dict[str, Any]
    descriptors: DescriptorChannelInfo | None = None
    chunk_size: int = 4 * 1024 * 1024
    geo: GeoReference = NCLT_GEO
    _writer: Writer = field(init=False)
    _channels: dict[str, int] = field(init=False, default_factory=dict)
    _held: list[_Held] = field(init=False, default_factory=list)
    _count: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self._writer = Writer(self.stream, chunk_size=self.chunk_size, compression=CompressionType.NONE)
        from relattr_viz import __version__

        self._writer.start(profile=S.PROFILE, library=f"relattr-viz {__version__}")
        topics = [S.IMAGE_TOPIC, S.POSE_TOPIC, S.TF_TOPIC, S.GPS_TOPIC, S.PLACE_CLASS_TOPIC]
        if self.descriptors is not None:
            topics.append(S.DESCRIPTOR_TOPIC)
        for topic in topics:
            cls = S.MESSAGE_TYPES[topic]
            schema_id = self._writer.register_schema(
                name=cls.DESCRIPTOR.full_name, encoding="protobuf", data=S.schema_data(cls)
            )
            md: dict[str, str] = {}
            if topic == S.DESCRIPTOR_TOPIC and self.descriptors is not None:
                md = self.descriptors.to_metadata()
            if topic == S.IMAGE_TOPIC:
                md = {"camera": f"Cam{self.camera}"} if self.camera is not None else {}
            md = {k: printable(v) for k, v in md.items()}  # a model file name need not be UTF-8
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=schema_id, metadata=md
            )

    @property
    def frames_written(self) -> int:
        return self._count

    def add(self, frame: FrameRecord) -> None:
        """Write the frame's image now; hold its pose, transform, GPS fix, place class and
        descriptor for :meth:`finish`."""
        ns = int(frame.utime) * 1000
        stamp = divmod(ns, 1_000_000_000)
        frame_id = f"lb3_cam{self.camera}" if self.camera is not None else S.CAMERA_FRAME
        img = S.CompressedImage(frame_id=frame_id, format="jpeg", data=frame.jpeg)
        img.timestamp.seconds, img.timestamp.nanos = stamp
        self._writer.add_message(
            channel_id=self._channels[S.IMAGE_TOPIC],
            log_time=ns,
            publish_time=ns,
            data=img.SerializeToString(),
            sequence=self._count,
        )
        x, y, z = (float(v) for v in frame.xyz)
        self._hold_pose(ns, stamp, (x, y, z), tuple(float(v) for v in frame.quat_xyzw))
        if frame.latlon is not None or self.geo.georeferenced:
            self._hold_fix(ns, stamp, (x, y, z), frame.latlon)
        cid = int(frame.class_id)
        row, col = divmod(cid, self.grid.cols) if cid != NO_CLASS else (-1, -1)
        pc = S.PlaceClass(
            class_id=cid,
            row=row,
            col=col,
            label=self.grid.label(cid),
            x_north=x,
            y_east=y,
            source=printable(frame.name),
        )
        pc.timestamp.seconds, pc.timestamp.nanos = stamp
        self._hold(S.PLACE_CLASS_TOPIC, ns, pc)
        if self.descriptors is not None:
            self._hold_descriptor(ns, stamp, frame)
        self._count += 1

    def _hold_pose(
        self, ns: int, stamp: tuple[int, int], xyz: tuple[float, float, float], quat: tuple[float, ...]
    ) -> None:
        """The pose in the world frame and the world -> body transform."""
        x, y, z = xyz
        qx, qy, qz, qw = quat
        pose = S.PoseInFrame(frame_id=S.WORLD_FRAME)
        pose.timestamp.seconds, pose.timestamp.nanos = stamp
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self._hold(S.POSE_TOPIC, ns, pose)
        tf = S.FrameTransform(parent_frame_id=S.WORLD_FRAME, child_frame_id=S.BODY_FRAME)
        tf.timestamp.seconds, tf.timestamp.nanos = stamp
        tf.translation.x, tf.translation.y, tf.translation.z = x, y, z
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
        self._hold(S.TF_TOPIC, ns, tf)

    def _hold_fix(
        self,
        ns: int,
        stamp: tuple[int, int],
        xyz: tuple[float, float, float],
        latlon: tuple[float, float] | None,
    ) -> None:
        """The GPS fix: the frame's own, else its position through the geo reference."""
        x, y, z = xyz
        lat, lon, alt = self.geo.to_latlon(x, y, z) if self.geo.georeferenced else (0.0, 0.0, 0.0)
        if latlon is not None:
            lat, lon = latlon
            alt = self.geo.altitude - z
        fix = S.LocationFix(
            frame_id=S.BODY_FRAME, latitude=float(lat), longitude=float(lon), altitude=float(alt)
        )
        fix.timestamp.seconds, fix.timestamp.nanos = stamp
        fix.position_covariance_type = S.LocationFix.PositionCovarianceType.UNKNOWN
        self._hold(S.GPS_TOPIC, ns, fix)

    def _hold_descriptor(self, ns: int, stamp: tuple[int, int], frame: FrameRecord) -> None:
        if frame.scores is None or frame.feature is None or frame.absolute is None:
            raise ValueError("descriptor channel is on but the frame has no descriptor")
        feat = np.asarray(frame.feature, dtype="<f2").reshape(-1)
        d = S.FrameDescriptor(
            attribute_scores=[float(v) for v in frame.scores],
            absolute_attributes=[float(v) for v in frame.absolute],
            feature_f16=feat.tobytes(),
            feature_dim=int(feat.size),
        )
        d.timestamp.seconds, d.timestamp.nanos = stamp
        self._hold(S.DESCRIPTOR_TOPIC, ns, d)

    def _hold(self, topic: str, log_time: int, msg: Any) -> None:
        self._held.append(_Held(log_time, self._channels[topic], msg.SerializeToString()))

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
