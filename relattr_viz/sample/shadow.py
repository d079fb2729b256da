"""Cast shadows of buildings and tree crowns on the ground, as a raster per season."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.sample.season import Season
from relattr_viz.sample.world import World

__all__ = ["SHADOW_RES", "shadow_map"]

SHADOW_RES = 0.5
"""Metres per shadow texel (the grid shares the ground map's origin)."""


def shadow_map(world: World, season: Season) -> npt.NDArray[np.float32]:
    """How much direct sun each ground texel loses, in [0, 1] (0 = full sun).

    Building shadows are the footprint swept away from the sun by ``height / tan(elevation)``;
    a crown's shadow is an ellipse displaced the same way and stretched along the sun's azimuth.
    Bare winter crowns cast a faint shadow.
    """
    rows = int(np.ceil(world.ground.shape[0] * world.ground_res / SHADOW_RES))
    cols = int(np.ceil(world.ground.shape[1] * world.ground_res / SHADOW_RES))
    out = np.zeros((rows, cols), np.uint8)
    el = np.deg2rad(max(season.sun_elevation, 3.0))
    az = np.deg2rad(season.sun_azimuth)
    away = -np.array([np.cos(az), np.sin(az)])  # shadows fall away from the sun, (north, east)
    reach = 1.0 / np.tan(el)
    origin = np.array(world.ground_origin)

    def px(points: npt.NDArray[np.float64]) -> npt.NDArray[np.int32]:
        """(north, east) metres to OpenCV (x = column, y = row) at 1/4 texel precision (shift 2)."""
        ij = (points - origin) / SHADOW_RES * 4.0
        return np.asarray(np.round(ij[:, ::-1]), dtype=np.int32)

    for b in world.buildings:
        c = b.corners()
        hull = cv2.convexHull(px(np.concatenate([c, c + away * b.height * reach])))
        cv2.fillConvexPoly(out, hull, 255, lineType=cv2.LINE_8, shift=2)
    crown_value = 170 if season.foliage else 60
    angle = float(np.rad2deg(np.arctan2(away[0], away[1])))  # OpenCV angle from the x (east) axis
    for t in world.trees:
        mid = 0.5 * (t.height + t.crown_base)
        centre = np.array([t.north, t.east]) + away * mid * reach
        (cx, cy), r = px(centre[None])[0], t.radius / SHADOW_RES * 4.0
        axes = (round(float(r) / max(float(np.sin(el)), 0.2)), round(float(r)))
        value = 170 if t.conifer else crown_value
        cv2.ellipse(out, (int(cx), int(cy)), axes, angle, 0, 360, value, -1, cv2.LINE_8, 2)
    soft = cv2.GaussianBlur(out, (5, 5), 1.0)
    return np.asarray(soft, dtype=np.float32) / np.float32(255.0)
