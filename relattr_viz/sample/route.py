"""The robot's drive: a route through the road lattice and a timed, smooth trajectory along it.

The first route is a random walk over the lattice's intersections (no U-turns, untravelled streets
preferred); a second one (:func:`follow_route`) mostly retraces a first one in the same direction,
with detours round a block and streets of its own, as NCLT's sessions do. The trajectory rounds
the corners, keeps to the right-hand lane, varies its speed around 1.25 m/s (slower in turns) and
carries a little roll and pitch. Yaw is the heading from north towards east, so the forward
direction is ``(cos yaw, sin yaw)`` in ``(north, east)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.sample.world import World

__all__ = ["Trajectory", "drive", "follow_route", "plan_route"]

Array = npt.NDArray[np.float64]

LANE_OFFSET = 1.5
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


Node = tuple[int, int]
"""An intersection as ``(index into road_east, index into road_north)``."""


def _inside(world: World, node: Node) -> bool:
    return 0 <= node[0] < len(world.road_east) and 0 <= node[1] < len(world.road_north)


def _edge_length(world: World, a: Node, b: Node) -> float:
    return abs(world.road_east[b[0]] - world.road_east[a[0]]) + abs(
        world.road_north[b[1]] - world.road_north[a[1]]
    )


def _walk(
    world: World,
    rng: np.random.Generator,
    path: list[Node],
    length: float,
    target_length: float,
    used: set[frozenset[Node]],
) -> float:
    """Extend ``path`` by a random walk (no U-turns, untravelled streets preferred) until it is
    ``target_length`` long; returns the new length."""
    while length < target_length:
        node = path[-1]
        prev = path[-2] if len(path) > 1 else None
        options = []
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nb = (node[0] + di, node[1] + dj)
            if _inside(world, nb) and nb != prev:
                options.append(nb)
        weights = np.array([0.1 if frozenset((node, o)) in used else 1.0 for o in options])
        nxt = options[int(rng.choice(len(options), p=weights / weights.sum()))]
        used.add(frozenset((node, nxt)))
        length += _edge_length(world, node, nxt)
        path.append(nxt)
    return length


def _coords(world: World, path: list[Node]) -> Array:
    return np.array([[world.road_north[j], world.road_east[i]] for i, j in path], dtype=np.float64)


def _nodes(world: World, route: Array) -> list[Node]:
    """The inverse of :func:`_coords`: intersection indices of a route's vertices."""
    ie = [int(np.argmin(np.abs(np.asarray(world.road_east) - e))) for e in route[:, 1]]
    jn = [int(np.argmin(np.abs(np.asarray(world.road_north) - n))) for n in route[:, 0]]
    return list(zip(ie, jn, strict=True))


def plan_route(world: World, rng: np.random.Generator, target_length: float) -> Array:
    """Intersections ``(north, east)`` of a random walk of at least ``target_length`` metres."""
    start = (int(rng.integers(len(world.road_east))), int(rng.integers(len(world.road_north))))
    path = [start]
    _walk(world, rng, path, 0.0, target_length, set())
    return _coords(world, path)


def follow_route(
    world: World,
    rng: np.random.Generator,
    lead: Array,
    target_length: float,
    detour_p: float = 0.12,
) -> Array:
    """A second drive that mostly retraces ``lead`` (a :func:`plan_route` result) in the same
    direction, as NCLT's sessions do, but not all of it: it joins ``lead`` up to a fifth of the way
    in, goes round a block instead of along a street now and then (probability ``detour_p`` per
    street, never twice in a row), and once past ``lead``'s end goes on by a random walk until it
    is ``target_length`` metres long. Returns intersections ``(north, east)`` like ``lead``."""
    nodes = _nodes(world, lead)
    if len(nodes) < 2:
        raise ConfigError("a route needs at least two intersections")
    k = int(rng.integers(0, max(1, (len(nodes) - 1) // 5)))
    path = [nodes[k]]
    length = 0.0
    used: set[frozenset[Node]] = set()
    detoured = False
    while length < target_length and k + 1 < len(nodes):
        a, b = nodes[k], nodes[k + 1]
        after = nodes[k + 2] if k + 2 < len(nodes) else None
        before = path[-2] if len(path) > 1 else None
        d = (b[0] - a[0], b[1] - a[1])
        sides = [(d[1], d[0]), (-d[1], -d[0])]
        legal = [
            p
            for p in sides
            if _inside(world, (a[0] + p[0], a[1] + p[1]))
            and _inside(world, (b[0] + p[0], b[1] + p[1]))
            and (a[0] + p[0], a[1] + p[1]) != before
            and (b[0] + p[0], b[1] + p[1]) != after
        ]
        if legal and not detoured and k > 0 and rng.random() < detour_p:
            p = legal[int(rng.integers(len(legal)))]
            hops = [(a[0] + p[0], a[1] + p[1]), (b[0] + p[0], b[1] + p[1]), b]
            detoured = True
        else:
            hops = [b]
            detoured = False
        for h in hops:
            used.add(frozenset((path[-1], h)))
            length += _edge_length(world, path[-1], h)
            path.append(h)
        k += 1
    _walk(world, rng, path, length, target_length, used)
    return _coords(world, path)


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
