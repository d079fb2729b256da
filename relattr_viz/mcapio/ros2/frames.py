"""NCLT's axes to ROS's (REP 103 / REP 105), and the camera's static transform.

NCLT's local frame is x north, y east, z down (NED) and its body frame x forward, y right, z down
(FRD). The ``ros2`` profile writes a ``map`` frame with x east, y north, z up (ENU) and a
``base_link`` with x forward, y left, z up (FLU):

- position: ``(x_e, y_n, z_u) = (y_east, x_north, -z_down)``;
- orientation: ``R_map_base = C R_ned_frd D`` with ``C = [[0,1,0],[1,0,0],[0,0,-1]]`` (NED to ENU)
  and ``D = diag(1,-1,-1)`` (FLU to FRD); as quaternions ``q = q_C * q * q_D`` with
  ``q_C = (1/sqrt 2, 1/sqrt 2, 0, 0)`` and ``q_D = (1, 0, 0, 0)`` (x, y, z, w). A heading of NCLT
  yaw ``psi`` (from north, clockwise) becomes ``pi/2 - psi`` (from east, counter-clockwise).

The camera frame is an optical frame (z along the view, x to the right of the upright image, y
down). Its transform from ``base_link``: the Ladybug3 head's position from the NCLT paper (Table 4,
``x_body_lb3 = [0.035, 0.002, -1.23, ...]`` in FRD), and the camera's nominal direction on the head
(Cam5 forward, Cam1 71 degrees left, Cam4 73 degrees right, Cam2 and Cam3 144 degrees left and right,
Cam0 up). NCLT's per-camera calibration (``x_lb3_c<k>.csv``) is not read by the project, so this is
the camera's direction to a few degrees, not its calibrated pose. Images that are not from a
Ladybug3 camera get a forward-looking camera at ``base_link``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["camera_transform", "enu_to_ned", "ned_to_enu"]

_S = math.sqrt(0.5)
_Q_C = (_S, _S, 0.0, 0.0)
_Q_D = (1.0, 0.0, 0.0, 0.0)

#: the Ladybug3 head in base_link (FLU), metres: NCLT's x_body_lb3 (FRD) with y and z negated
HEAD_FLU = (0.035, -0.002, 1.23)
#: each camera's nominal direction, degrees counter-clockwise from forward (None: up)
CAMERA_AZIMUTH: dict[int, float | None] = {0: None, 1: 71.0, 2: 144.0, 3: -144.0, 4: -73.0, 5: 0.0}

Quat = tuple[float, float, float, float]


def _mul(a: Quat, b: Quat) -> Quat:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _conj(q: Quat) -> Quat:
    return (-q[0], -q[1], -q[2], q[3])


def ned_to_enu(xyz: tuple[float, float, float], quat_xyzw: Quat) -> tuple[tuple[float, float, float], Quat]:
    """A pose in NCLT's axes (NED world, FRD body) in ROS's (ENU map, FLU base_link)."""
    x, y, z = xyz
    return (y, x, -z), _mul(_mul(_Q_C, quat_xyzw), _Q_D)


def enu_to_ned(xyz: tuple[float, float, float], quat_xyzw: Quat) -> tuple[tuple[float, float, float], Quat]:
    """The inverse of :func:`ned_to_enu`."""
    x, y, z = xyz
    return (y, x, -z), _mul(_mul(_conj(_Q_C), quat_xyzw), _conj(_Q_D))


def _matrix_to_quat(m: npt.NDArray[np.float64]) -> Quat:
    """A rotation matrix as a unit quaternion (x, y, z, w), w >= 0."""
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2
    y = math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2
    z = math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2
    x = math.copysign(x, m[2, 1] - m[1, 2])
    y = math.copysign(y, m[0, 2] - m[2, 0])
    z = math.copysign(z, m[1, 0] - m[0, 1])
    return (x, y, z, w)


def camera_transform(camera: int | None) -> tuple[tuple[float, float, float], Quat]:
    """Translation and rotation of the camera's optical frame in ``base_link``."""
    if camera is None:
        azimuth: float | None = 0.0
        origin = (0.0, 0.0, 0.0)
    else:
        azimuth = CAMERA_AZIMUTH[camera]
        origin = HEAD_FLU
    if azimuth is None:  # looking up; the top of the image towards the rear
        cols = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    else:
        a = math.radians(azimuth)
        ca, sa = math.cos(a), math.sin(a)
        cols = ((sa, -ca, 0.0), (0.0, 0.0, -1.0), (ca, sa, 0.0))
    m = np.array(cols, dtype=np.float64).T  # columns: the optical x, y, z axes in base_link
    return origin, _matrix_to_quat(m)
