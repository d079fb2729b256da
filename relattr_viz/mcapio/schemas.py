"""The message schemas of the project's MCAP files.

Images, poses, transforms and GPS use Foxglove's well-known protobuf schemas, which Foxglove and
Rerun decode natively. The place class, the place ids that define positives (``/positives``,
written only for sessions whose positives are by place) and the descriptor use the project's own
protobuf messages,
whose source is ``schemas/relattr_viz/*.proto`` at the top of the repository; the modules in
``_pb/`` are generated from those files by ``scripts/gen_proto.py`` (a test checks that they agree).
Each schema is written into the file as a serialized ``FileDescriptorSet`` with its dependencies.
"""

from __future__ import annotations

from typing import Any

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap_protobuf.schema import build_file_descriptor_set

from relattr_viz.mcapio._pb.relattr_viz.FrameDescriptor_pb2 import FrameDescriptor
from relattr_viz.mcapio._pb.relattr_viz.PlaceClass_pb2 import PlaceClass
from relattr_viz.mcapio._pb.relattr_viz.PlacePositives_pb2 import PlacePositives

__all__ = [
    "CAMERA_INFO_TOPIC",
    "DESCRIPTOR_TOPIC",
    "GPS_TOPIC",
    "IMAGE_TOPIC",
    "MESSAGE_TYPES",
    "METADATA_NAME",
    "OPTIONAL_TYPES",
    "PLACE_CLASS_TOPIC",
    "POSE_TOPIC",
    "POSITIVES_TOPIC",
    "PROFILE",
    "TF_TOPIC",
    "CameraCalibration",
    "CompressedImage",
    "FrameDescriptor",
    "FrameTransform",
    "LocationFix",
    "PlaceClass",
    "PlacePositives",
    "PoseInFrame",
    "schema_data",
]

PROFILE = ""  # protobuf channels use no MCAP profile
METADATA_NAME = "relattr_viz"
IMAGE_TOPIC = "/camera/image/compressed"
CAMERA_INFO_TOPIC = "/camera/camera_info"  # only where the source knows the camera's intrinsics
POSE_TOPIC = "/pose"
TF_TOPIC = "/tf"
GPS_TOPIC = "/gps/fix"
PLACE_CLASS_TOPIC = "/place_class"
DESCRIPTOR_TOPIC = "/descriptors"
#: each frame's place ids, where positives are by place (the metadata record's ``positives``)
POSITIVES_TOPIC = "/positives"

WORLD_FRAME = "nclt_local"
BODY_FRAME = "base_link"
CAMERA_FRAME = "camera"  # frame_id of images that are not from a Ladybug3 camera (VPR folders)

# topic -> message class
MESSAGE_TYPES: dict[str, Any] = {
    IMAGE_TOPIC: CompressedImage,
    POSE_TOPIC: PoseInFrame,
    TF_TOPIC: FrameTransform,
    GPS_TOPIC: LocationFix,
    PLACE_CLASS_TOPIC: PlaceClass,
    DESCRIPTOR_TOPIC: FrameDescriptor,
}
#: topic -> message class of the channels written only where the source knows what they need
OPTIONAL_TYPES: dict[str, Any] = {CAMERA_INFO_TOPIC: CameraCalibration, POSITIVES_TOPIC: PlacePositives}


def schema_data(message_class: Any) -> bytes:
    """The serialized FileDescriptorSet written as the schema of ``message_class``."""
    return bytes(build_file_descriptor_set(message_class).SerializeToString())
