"""Pedestrians who walk along the corridors (the waypoint graph's edges).

Each person walks an edge at their own speed, offset to one side by a fixed lateral offset
(shrunk where the corridor is narrow, so nobody walks through a door jamb; eased to the centre
line over the last metre before a node, so paths are continuous), and at each node
picks the next edge at random (from a stream of its own), turning back only at dead ends. They
walk lazily: :meth:`People.advance` adds time, :meth:`People.circles` catches up. ``standing`` more
people stand still on the corridors (on a random edge, anywhere across its free width: some in the
robot's way), drawn after the walkers so that adding them does not move anyone else. Nobody stands
within ``STAND_CLEARANCE`` of a *narrow stretch*, a point of an edge nearer than ``STAND_CLEARANCE``
to a wall (a door, an alcove, a passage narrower than 2 m): there, or just in front of it, they
would shut the way. The LiDAR sees
them all as circles; the map does not have them. Deterministic for the ``rng`` given.

By default (``reactive=False``) people are blind to the robot: they walk their way and walk into
it. With ``reactive=True`` a walker reacts to a robot ahead of them, a reactive rule in the spirit
of the social-force model (Helbing & Molnár 1995) and pedsim's, much simplified. The robot is in
their way when it lies ahead (along their walking direction, within ``look_ahead`` plus both radii)
and less than both radii plus ``pass_margin`` to either side. Then, with ``g`` the gap between the two
circles, they

* slow down: speed × clip((g − ``stop_gap``) / (``look_ahead`` − ``stop_gap``), 0, 1), so they
  stop ``stop_gap`` short of a robot that is not coming at them;
* step aside, at up to ``sidestep_speed``, to the far side of the corridor from the robot (as far
  as the corridor's free width allows; eased to the centre line near nodes like the lane offset),
  keep to that side while the robot is beside them and less than both radii plus twice
  ``pass_margin`` to the side, and drift back to their lane at the same rate after;
* turn back after walking at less than a tenth of their speed for ``patience`` seconds (a
  blocked door).

They do not see what is behind them (a robot catching up with a person must slow down itself), and
the standing people do not react. The robot is the circle given to :meth:`People.advance`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError
from tagloc.sim.world import World

_RAMP = 1.0
#: A point of the corridors' centre lines nearer than this to a wall is a narrow stretch (a door, a
#: narrow passage), and nobody stands nearer than this to one [m]: a person standing in it, or just
#: in front of it, would shut the way.
STAND_CLEARANCE = 1.0
#: Spacing of the centre-line points tested for narrow stretches [m].
_NARROW_STEP = 0.05


@dataclass(frozen=True)
class PeopleConfig:
    """How many people walk, how fast [m/s] (mean and std), how wide [m], how far off-centre [m], how
    far from the robot's start they start [m], and how many more stand still.

    ``reactive`` turns on the walkers' reaction to the robot (module docstring) with ``look_ahead``
    [m], ``stop_gap`` [m], ``pass_margin`` [m], ``sidestep_speed`` [m/s] and ``patience`` [s]; off, they
    are blind to it.
    """

    count: int = 0
    speed: float = 1.0
    speed_sigma: float = 0.2
    radius: float = 0.25
    lateral_offset: float = 0.5
    min_start_distance: float = 3.0
    standing: int = 0
    reactive: bool = False
    look_ahead: float = 2.0
    stop_gap: float = 0.3
    pass_margin: float = 0.2
    sidestep_speed: float = 0.5
    patience: float = 5.0

    def __post_init__(self):
        check_range("count", self.count, 0, 1000)
        check_range("standing", self.standing, 0, 1000)
        check_range("speed", self.speed, 0.0, 5.0)
        check_range("speed_sigma", self.speed_sigma, 0.0)
        check_range("radius", self.radius, 0.05, 1.0)
        check_range("lateral_offset", self.lateral_offset, 0.0)
        check_range("min_start_distance", self.min_start_distance, 0.0)
        check_range("stop_gap", self.stop_gap, 0.0)
        check_range("look_ahead", self.look_ahead, self.stop_gap + 1e-3)
        check_range("pass_margin", self.pass_margin, 0.0)
        check_range("sidestep_speed", self.sidestep_speed, 0.0)
        check_range("patience", self.patience, 0.0)


def narrow_stretches(world: World) -> np.ndarray:
    """Points (K, 2) [m, map frame] of the waypoint graph's edges nearer than ``STAND_CLEARANCE`` to a
    wall (doors, alcoves, narrow passages), every ``_NARROW_STEP`` along each edge."""
    graph = world.waypoints
    pts = []
    for a, b in graph.edges.tolist():
        p, q = graph.poses[a, :2], graph.poses[b, :2]
        n = max(2, int(np.ceil(np.hypot(*(q - p)) / _NARROW_STEP)) + 1)
        pts.append(p + np.linspace(0.0, 1.0, n)[:, None] * (q - p))
    pts = np.concatenate(pts) if pts else np.zeros((0, 2))
    return pts[world.clearance(pts) < STAND_CLEARANCE]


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
        # Reactive walkers: lateral step aside [m] (along the walking direction's right-hand normal),
        # and how long [s] each has stood still for the robot.
        self.dodge = np.zeros(n)
        self.waited = np.zeros(n)
        self._robot = None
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
        narrow = narrow_stretches(world) if config.standing else np.zeros((0, 2))
        for k in range(config.standing):
            for _ in range(100):
                a, b = edges[rng.integers(len(edges))]
                d = self._poses[b] - self._poses[a]
                normal = np.array([d[1], -d[0]]) / max(float(np.hypot(*d)), 1e-9)
                across = (2.0 * rng.random() - 1.0) * self._room[a, b]
                along = self._poses[a] + rng.random() * d
                self.standing[k] = along + across * normal
                if (np.hypot(*(self.standing[k] - avoid).T).min() >= config.min_start_distance
                        and (not len(narrow) or np.hypot(*(narrow - self.standing[k]).T).min() >= STAND_CLEARANCE)):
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
        room = self._room[a, b]
        lane = self.side[idx] * np.minimum(self.config.lateral_offset, room)
        offset = np.clip(lane + self.dodge[idx], -room, room) * ramp
        return self._poses[a] + d * (self.s[idx] / length)[:, None] + offset[:, None] * normal

    def advance(self, dt: float, robot=None) -> None:
        """Walk everyone forward by ``dt`` [s] (done lazily, when :meth:`circles` is next asked for).

        ``robot`` (x, y, radius) [m, map frame] is the robot reactive walkers react to (the latest
        one given is used for the pending time).
        """
        self._pending += dt
        if robot is not None:
            self._robot = np.asarray(robot, float)

    def _react(self, dt: float) -> np.ndarray:
        """Speed factors (N,) of the walkers for the robot, and their step aside over ``dt`` [s]."""
        cfg = self.config
        n = len(self.s)
        idx = np.arange(n)
        pos = self._positions(idx)
        a, b = self.a, self.b
        d = self._poses[b] - self._poses[a]
        d /= np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
        normal = np.stack([d[:, 1], -d[:, 0]], axis=-1)
        rel = self._robot[:2] - pos
        reach = cfg.radius + self._robot[2]
        ahead = np.einsum("ij,ij->i", rel, d)
        lateral = np.einsum("ij,ij->i", rel, normal)
        in_way = (ahead > 0.0) & (ahead < cfg.look_ahead + reach) & (np.abs(lateral) < reach + cfg.pass_margin)
        gap = np.hypot(rel[:, 0], rel[:, 1]) - reach
        factor = np.where(in_way, np.clip((gap - cfg.stop_gap) / (cfg.look_ahead - cfg.stop_gap), 0.0, 1.0), 1.0)
        # Step to the far side of the corridor from the robot (measured from the centre line).
        room = self._room[a, b]
        robot_side = np.einsum("ij,ij->i", self._robot[:2] - self._poses[a], normal)
        away = -np.where(robot_side == 0.0, -self.side, np.sign(robot_side))
        lane = self.side * np.minimum(cfg.lateral_offset, room)
        # Keep the step aside while the robot is beside them, and a margin wider than the one that stops them.
        beside = (ahead > -reach) & (ahead < cfg.look_ahead + reach) & (np.abs(lateral) < reach + 2.0 * cfg.pass_margin)
        target = np.where(beside, away * room - lane, 0.0)
        step = cfg.sidestep_speed * dt
        self.dodge += np.clip(target - self.dodge, -step, step)
        self.waited = np.where(factor < 0.1, self.waited + dt, 0.0)
        for k in np.flatnonzero(self.waited > cfg.patience):
            # Turn back: the same place on the reversed edge (the side and the step aside flip with it).
            length = self._length(int(self.a[k]), int(self.b[k]))
            self.a[k], self.b[k], self.s[k] = self.b[k], self.a[k], length - self.s[k]
            self.side[k], self.dodge[k], self.waited[k] = -self.side[k], -self.dodge[k], 0.0
        return factor

    def _walk(self) -> None:
        dt, self._pending = self._pending, 0.0
        factor = self._react(dt) if self.config.reactive and self._robot is not None else 1.0
        self.s += self.speed * factor * dt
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
