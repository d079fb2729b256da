"""Axes of the ros2 profile (relattr_viz/mcapio/ros2/frames.py): NED to ENU as REP 103 says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relattr_viz.mcapio.ros2.frames import camera_transform, enu_to_ned, ned_to_enu


def _quat_matrix(q: tuple[float, ...]) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_axes_conversion_is_rep103() -> None:
    # NCLT: heading north (yaw 0), body x forward, y right, z down
    yaw = 0.3  # clockwise from north
    q_ned = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    xyz, q = ned_to_enu((10.0, 20.0, -3.0), q_ned)
    assert xyz == (20.0, 10.0, 3.0)
    r = _quat_matrix(q)
    # base_link's x (forward) points at heading yaw from north: in ENU (sin yaw, cos yaw, 0)
    np.testing.assert_allclose(r[:, 0], [math.sin(yaw), math.cos(yaw), 0.0], atol=1e-12)
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # z up
    back_xyz, back_q = enu_to_ned(xyz, q)
    assert back_xyz == (10.0, 20.0, -3.0)
    np.testing.assert_allclose(back_q, q_ned, atol=1e-15)
    # Cam5's optical axis looks forward, its image x to the right, y down
    _, qc = camera_transform(5)
    rc = _quat_matrix(qc)
    np.testing.assert_allclose(rc[:, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rc[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(rc[:, 1], [0, 0, -1], atol=1e-12)
    for cam in range(6):
        m = _quat_matrix(camera_transform(cam)[1])
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)
