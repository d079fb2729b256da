"""The robot's drive: a route through the road lattice and a timed, smooth trajectory along it.

The route is a random walk over the lattice's intersections (no U-turns, untravelled streets
preferred). The trajectory rounds the corners, keeps to the right-hand lane, varies its speed
around 1.25 m/s (slower in turns) and carries a little roll and pitch. Yaw is the heading from
north towards east, so the forward direction is ``(cos yaw, sin yaw)`` in ``(north, east)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.sample.world import World

__all__ = ["Trajectory", "drive", "plan_route"]

Array = npt.NDArray[np.float64]

LANE_OFFSET = 2.0
"""Metres right of the road's centre line."""
CORNER_WINDOW = 9.0
"""Length of the moving-average window that rounds the corners (metres)."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Densely sampled poses: time ``t`` (s from the start), ``north``, ``east``, ``z`` (down),
    ``roll``, ``pitch``, ``yaw`` (rad), and the arc length ``s`` driven so far (m)."""

    t: Array
    north: Array
    east: Array
    z: Array
    roll: Array
    pitch: Array
    yaw: Array
    s: Array

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0])

    def at(self, times: npt.ArrayLike) -> Array:
        """Poses at ``times`` as rows ``(north, east, z, roll, pitch, yaw)``, linearly interpolated
        (yaw unwrapped first), the way a reader matches image times to ground truth."""
        tq = np.asarray(times, dtype=np.float64)
        yaw_u = np.unwrap(self.yaw)
        cols = [
            np.interp(tq, self.t, a) for a in (self.north, self.east, self.z, self.roll, self.pitch, yaw_u)
        ]
        out = np.stack(cols, axis=-1)
        out[..., 5] = _wrap(out[..., 5])
        return out

    def time_at_distance(self, s: npt.ArrayLike) -> Array:
        """The time at which arc length ``s`` is reached."""
        return np.interp(np.asarray(s, dtype=np.float64), self.s, self.t)


def _wrap(a: Array) -> Array:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


def plan_route(world: World, rng: np.random.Generator, target_length: float) -> Array:
    """Intersections ``(north, east)`` of a random walk of at least ``target_length`` metres."""
    ne, nn = len(world.road_east), len(world.road_north)
    node = (int(rng.integers(ne)), int(rng.integers(nn)))
    prev: tuple[int, int] | None = None
    used: set[frozenset[tuple[int, int]]] = set()
    path = [node]
    length = 0.0
    while length < target_length:
        options = []
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nb = (node[0] + di, node[1] + dj)
            if 0 <= nb[0] < ne and 0 <= nb[1] < nn and nb != prev:
                options.append(nb)
        weights = np.array([0.1 if frozenset((node, o)) in used else 1.0 for o in options])
        nxt = options[int(rng.choice(len(options), p=weights / weights.sum()))]
        used.add(frozenset((node, nxt)))
        length += abs(world.road_east[nxt[0]] - world.road_east[node[0]])
        length += abs(world.road_north[nxt[1]] - world.road_north[node[1]])
        prev, node = node, nxt
        path.append(node)
    return np.array([[world.road_north[j], world.road_east[i]] for i, j in path], dtype=np.float64)


def _smooth(values: Array, window: int) -> Array:
    """Moving average along axis 0 with edge padding (keeps the length)."""
    pad = window // 2
    padded = np.pad(values, ((pad, pad), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(values.shape[1])], axis=1)


def drive(route: Array, rng: np.random.Generator, rate_hz: float = 50.0, speed: float = 1.25) -> Trajectory:
    """Drive ``route`` (intersection polyline) and sample the poses at ``rate_hz``."""
    if route.shape[0] < 2:
        raise ConfigError("a route needs at least two intersections")
    ds = 0.1
    seg = np.diff(route, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s_nodes = np.concatenate([[0.0], np.cumsum(seg_len)])
    s_dense = np.arange(0.0, s_nodes[-1], ds)
    centre = np.stack([np.interp(s_dense, s_nodes, route[:, k]) for k in range(2)], axis=1)
    centre = _smooth(centre, int(CORNER_WINDOW / ds) | 1)
    d = np.gradient(centre, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    right = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    path = centre + LANE_OFFSET * right
    step = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    # Speed: a slow wander around ``speed``, capped by a lateral acceleration of 0.2 m/s^2 in turns.
    curvature = np.abs(np.gradient(heading, s, edge_order=1))
    phase = rng.uniform(0, 2 * np.pi, 2)
    v = speed * (
        1 + 0.08 * np.sin(2 * np.pi * s / 97.0 + phase[0]) + 0.05 * np.sin(2 * np.pi * s / 23.0 + phase[1])
    )
    v = np.minimum(v, np.sqrt(0.2 / np.maximum(curvature, 1e-6)))
    v = _smooth(np.maximum(v, 0.45)[:, None], 41)[:, 0]
    t_dense = np.concatenate([[0.0], np.cumsum(np.diff(s) / (0.5 * (v[1:] + v[:-1])))])
    t = np.arange(0.0, t_dense[-1], 1.0 / rate_hz)
    s_t = np.interp(t, t_dense, s)
    north = np.interp(s_t, s, path[:, 0])
    east = np.interp(s_t, s, path[:, 1])
    yaw = np.interp(s_t, s, heading)

    # Small smooth roll/pitch (a few tenths of a degree) and a gently rolling ground.
    def wobble(amp: float, periods: tuple[float, ...]) -> Array:
        ph = rng.uniform(0, 2 * np.pi, len(periods))
        return (
            amp
            * sum((np.sin(2 * np.pi * t / p + q) for p, q in zip(periods, ph, strict=True)), np.zeros_like(t))
            / len(periods)
        )

    roll = wobble(0.008, (1.7, 3.1, 7.3))
    pitch = wobble(0.01, (1.3, 2.9, 11.0))
    z = wobble(0.15, (40.0, 130.0))
    return Trajectory(t=t, north=north, east=east, z=z, roll=roll, pitch=pitch, yaw=_wrap(yaw), s=s_t)
