"""Pedestrians who walk along the corridors (the waypoint graph's edges).

Each person walks an edge at their own speed, offset to one side by a fixed lateral offset
(shrunk where the corridor is narrow, so nobody walks through a door jamb; eased to the centre
line over the last metre before a node, so paths are continuous), and at each node
picks the next edge at random (from a stream of its own), turning back only at dead ends. They
walk lazily: :meth:`People.advance` adds time, :meth:`People.circles` catches up. ``standing`` more
people stand still on the corridors (on a random edge, anywhere across its free width: some in the
robot's way), drawn after the walkers so that adding them does not move anyone else. The LiDAR sees
them all as circles; the map does not have them. Deterministic for the ``rng`` given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError
from tagloc.sim.world import World

_RAMP = 1.0


@dataclass(frozen=True)
class PeopleConfig:
    """How many people walk, how fast [m/s] (mean and std), how wide [m], how far off-centre [m], how
    far from the robot's start they start [m], and how many more stand still."""

    count: int = 0
    speed: float = 1.0
    speed_sigma: float = 0.2
    radius: float = 0.25
    lateral_offset: float = 0.5
    min_start_distance: float = 3.0
    standing: int = 0

    def __post_init__(self):
        check_range("count", self.count, 0, 1000)
        check_range("standing", self.standing, 0, 1000)
        check_range("speed", self.speed, 0.0, 5.0)
        check_range("speed_sigma", self.speed_sigma, 0.0)
        check_range("radius", self.radius, 0.05, 1.0)
        check_range("lateral_offset", self.lateral_offset, 0.0)
        check_range("min_start_distance", self.min_start_distance, 0.0)


class People:
    """The pedestrians of a run.

    Parameters
    ----------
    config : PeopleConfig
    world : World
        Needs a waypoint graph when ``config.count > 0``.
    rng : numpy.random.Generator
        Drives every random choice (start edges, speeds, sides, turns).
    avoid_xy : array_like, shape (2,) or (K, 2)
        Nobody starts within ``min_start_distance`` of these points (the robot's start; its goal) [m].
    """

    def __init__(self, config: PeopleConfig, world: World, rng: np.random.Generator, avoid_xy=(0.0, 0.0)):
        self.config = config
        n = config.count
        graph = world.waypoints
        if (n or config.standing) and (graph is None or len(graph.edges) == 0):
            raise ConfigError(f"world {world.name!r} has no waypoint graph for people to walk on")
        anyone = bool(n or config.standing)
        self._poses = graph.poses[:, :2] if anyone else np.zeros((0, 2))
        self._adj = [[j for j, _ in row] for row in graph.neighbours()] if anyone else []
        self._room = np.zeros((len(self._poses), len(self._poses)))
        if anyone:
            for a, b in graph.edges.tolist():
                t = np.linspace(0.0, 1.0, 25)[:, None]
                pts = self._poses[a] + t * (self._poses[b] - self._poses[a])
                room = max(0.0, float(world.clearance(pts).min()) - config.radius - 0.05)
                self._room[a, b] = self._room[b, a] = room
        self._circles = None
        self._pending = 0.0
        self.a = np.zeros(n, np.int64)
        self.b = np.zeros(n, np.int64)
        self.s = np.zeros(n)
        self.speed = np.maximum(0.1, config.speed + config.speed_sigma * rng.standard_normal(n)) if n else np.zeros(0)
        self.side = rng.choice([-1.0, 1.0], size=n) if n else np.zeros(0)
        edges = graph.edges if anyone else np.zeros((0, 2), np.int64)
        avoid = np.asarray(avoid_xy, float).reshape(-1, 2)
        for k in range(n):
            for _ in range(100):
                e = edges[rng.integers(len(edges))]
                a, b = (e[0], e[1]) if rng.random() < 0.5 else (e[1], e[0])
                s = rng.random() * self._length(a, b)
                self.a[k], self.b[k], self.s[k] = a, b, s
                if np.hypot(*(self._xy(k) - avoid).T).min() >= config.min_start_distance:
                    break
        # One stream per person for the turns, so that their order in time does not matter.
        self._turn_rngs = [np.random.default_rng(int(s)) for s in rng.integers(0, 2**63 - 1, size=n)]
        self.standing = np.zeros((config.standing, 2))
        for k in range(config.standing):
            for _ in range(100):
                a, b = edges[rng.integers(len(edges))]
                d = self._poses[b] - self._poses[a]
                normal = np.array([d[1], -d[0]]) / max(float(np.hypot(*d)), 1e-9)
                across = (2.0 * rng.random() - 1.0) * self._room[a, b]
                self.standing[k] = self._poses[a] + rng.random() * d + across * normal
                if np.hypot(*(self.standing[k] - avoid).T).min() >= config.min_start_distance:
                    break

    def _length(self, a: int, b: int) -> float:
        return float(np.hypot(*(self._poses[b] - self._poses[a])))

    def _xy(self, k: int) -> np.ndarray:
        return self._positions(np.array([k]))[0]

    def _positions(self, idx: np.ndarray) -> np.ndarray:
        """Positions (len(idx), 2) [m] of the people ``idx``."""
        a, b = self.a[idx], self.b[idx]
        d = self._poses[b] - self._poses[a]
        length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        normal = np.stack([d[:, 1], -d[:, 0]], axis=-1) / length[:, None]
        # Full offset from 1 m into an edge to 1 m before its end, and on the centre line at nodes.
        ramp = np.clip(np.minimum(self.s[idx], length - self.s[idx]) / _RAMP, 0.0, 1.0)
        offset = self.side[idx] * np.minimum(self.config.lateral_offset, self._room[a, b]) * ramp
        return self._poses[a] + d * (self.s[idx] / length)[:, None] + offset[:, None] * normal

    def advance(self, dt: float) -> None:
        """Walk everyone forward by ``dt`` [s] (done lazily, when :meth:`circles` is next asked for)."""
        self._pending += dt

    def _walk(self) -> None:
        dt, self._pending = self._pending, 0.0
        self.s += self.speed * dt
        self._circles = None
        lengths = np.hypot(*(self._poses[self.b] - self._poses[self.a]).T)
        for k in np.flatnonzero(self.s >= lengths):
            while True:
                a, b = int(self.a[k]), int(self.b[k])
                over = self.s[k] - self._length(a, b)
                if over < 0:
                    break
                options = [j for j in self._adj[b] if j != a] or [a]
                turn = int(self._turn_rngs[k].integers(len(options)))
                self.a[k], self.b[k], self.s[k] = b, options[turn], over

    def circles(self) -> np.ndarray:
        """Current people (C, 3): x, y [m] in the map frame and radius [m]; the walkers, then those standing."""
        if self._pending > 0.0 and len(self.s):
            self._walk()
        if self._circles is None:
            n = len(self.s)
            xy = np.concatenate([self._positions(np.arange(n)) if n else np.zeros((0, 2)), self.standing])
            self._circles = np.concatenate([xy, np.full((len(xy), 1), self.config.radius)], axis=1)
        return self._circles
