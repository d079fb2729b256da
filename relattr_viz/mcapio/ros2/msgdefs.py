"""ROS 2 message definitions of the ``ros2`` profile, as rosbag2 writes them into an MCAP schema.

A schema's data is the type's own ``.msg`` text followed by each type it uses, every one after a
line of 80 ``=`` and a line ``MSG: pkg/Type`` (the ``ros2msg`` schema encoding), so that any reader
can decode the messages without the package. The standard types are ROS 2's own definitions
(common_interfaces, unchanged from Humble to Jazzy in their fields); the project's own types,
``relattr_viz_msgs/msg/PlaceClass``, ``PlacePositives`` and ``FrameDescriptor``, are the ``.msg`` files in
``schemas/relattr_viz_msgs/msg/`` at the top of the repository, of which ``msg/`` beside this
module is the copy that ships in the package (a test checks that they agree).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["MSG_DIR", "OWN_PACKAGE", "schema_text"]

OWN_PACKAGE = "relattr_viz_msgs"
MSG_DIR = Path(__file__).resolve().parent / "msg"

_SEPARATOR = "=" * 80

#: type (``pkg/msg/Name``) -> its own definition, without comments
_STANDARD: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "sensor_msgs/msg/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/msg/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
        "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
        "RegionOfInterest roi\n"
    ),
    "sensor_msgs/msg/NavSatStatus": (
        "int8 STATUS_NO_FIX = -1\nint8 STATUS_FIX = 0\nint8 STATUS_SBAS_FIX = 1\n"
        "int8 STATUS_GBAS_FIX = 2\nint8 status\nuint16 SERVICE_GPS = 1\nuint16 SERVICE_GLONASS = 2\n"
        "uint16 SERVICE_COMPASS = 4\nuint16 SERVICE_GALILEO = 8\nuint16 service\n"
    ),
    "sensor_msgs/msg/NavSatFix": (
        "std_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\n"
        "float64 altitude\nfloat64[9] position_covariance\nuint8 COVARIANCE_TYPE_UNKNOWN = 0\n"
        "uint8 COVARIANCE_TYPE_APPROXIMATED = 1\nuint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2\n"
        "uint8 COVARIANCE_TYPE_KNOWN = 3\nuint8 position_covariance_type\n"
    ),
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/msg/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
    ),
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}

#: type -> the types its definition uses, in the order they are appended
_USES: dict[str, tuple[str, ...]] = {
    "std_msgs/msg/Header": ("builtin_interfaces/msg/Time",),
    "sensor_msgs/msg/CompressedImage": ("std_msgs/msg/Header",),
    "sensor_msgs/msg/CameraInfo": ("std_msgs/msg/Header", "sensor_msgs/msg/RegionOfInterest"),
    "sensor_msgs/msg/NavSatFix": ("std_msgs/msg/Header", "sensor_msgs/msg/NavSatStatus"),
    "geometry_msgs/msg/Pose": ("geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"),
    "geometry_msgs/msg/PoseStamped": ("std_msgs/msg/Header", "geometry_msgs/msg/Pose"),
    "geometry_msgs/msg/Transform": ("geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion"),
    "geometry_msgs/msg/TransformStamped": ("std_msgs/msg/Header", "geometry_msgs/msg/Transform"),
    "tf2_msgs/msg/TFMessage": ("geometry_msgs/msg/TransformStamped",),
    f"{OWN_PACKAGE}/msg/PlaceClass": ("std_msgs/msg/Header",),
    f"{OWN_PACKAGE}/msg/PlacePositives": ("std_msgs/msg/Header",),
    f"{OWN_PACKAGE}/msg/FrameDescriptor": ("std_msgs/msg/Header",),
}


def own_definition(name: str) -> str:
    """The text of the project's own ``msg/<name>.msg``."""
    return (MSG_DIR / f"{name}.msg").read_text(encoding="utf-8")


def _definition(msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    if pkg == OWN_PACKAGE:
        return own_definition(name)
    return _STANDARD[msgtype]


def _closure(msgtype: str, seen: list[str]) -> None:
    for dep in _USES.get(msgtype, ()):
        if dep not in seen:
            seen.append(dep)
            _closure(dep, seen)


def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` schema of ``msgtype`` (``pkg/msg/Name``): its definition and every type it
    uses, each once."""
    deps: list[str] = []
    _closure(msgtype, deps)
    parts = [_definition(msgtype).rstrip("\n")]
    for dep in deps:
        pkg, _, name = dep.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {pkg}/{name}\n{_definition(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"
