"""A step-wise simulation: robot, odometry, LiDAR, ceiling camera and people in a world.

:class:`Simulation` advances a fixed physics clock (``physics_rate_hz``). Each sensor fires
at its own rate, at the first physics tick at or after its due time, and is stamped with
that tick's time. :meth:`Simulation.step` returns the events of one tick; :meth:`Simulation.run`
yields them until the goal is reached or ``max_duration`` passes. A caller that localizes
the robot feeds its estimate back with :meth:`Simulation.set_estimate` and, with
``steer_from="estimate"``, the robot steers from that estimate carried forward by
odometry (as move_base steers from tf map→odom→base_link). With ``steer_from="external"`` nothing
steers: the robot obeys :meth:`Simulation.set_command` (a ROS ``cmd_vel``) and the route never
completes by itself. The robot holds still for the first ``start_delay`` seconds.

Two things drive it (``drive``): ``graph``, pure pursuit along the route's waypoints (the
dissertation's runs, blind to anything not in the map), or ``nav``, the move_base-like
:class:`tagloc.planning.navigator.Navigator`: costmaps fed by the scans, A* to the route's last
node through its waypoints, DWA and recoveries. ``nav`` needs the LiDAR and a map (the map the
robot localizes on). Either steers from the pose ``steer_from`` says.

The robot is a circle of ``footprint_radius``: a physics step that would push it further into a
wall, door or obstacle is undone and the robot stops (a bump; the wheels stall, so odometry does
not move either). Such steps are counted in ``collision_ticks``. People do not block it.

Random streams: the seed is split (``numpy.random.SeedSequence.spawn``) into independent
streams for odometry, LiDAR, camera and people, so turning the camera or people on does
not change the LiDAR noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError, InputError
from tagloc.geometry import compose, inverse
from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import CostmapConfig
from tagloc.planning.dwa import DWAPlannerConfig
from tagloc.planning.navigator import NavConfig, Navigator
from tagloc.planning.pursuit import PurePursuit, PurePursuitConfig
from tagloc.sim.lidar import Lidar, LidarConfig
from tagloc.sim.people import People, PeopleConfig
from tagloc.sim.robot import DiffDriveRobot, RobotConfig
from tagloc.sim.world import World, rasterize

STEER_FROM = ("ground_truth", "estimate", "external")
DRIVES = ("graph", "nav")
#: A contact with a person counts as the robot's doing when it moves faster than this [m/s].
CONTACT_MOVING_SPEED = 0.05


@dataclass(frozen=True)
class SimConfig:
    """Clock and run limits: physics rate [Hz], longest run [s], the pose the robot steers from,
    what drives it (``graph``: pure pursuit on the waypoints; ``nav``: the navigation stack), and a
    still start [s]."""

    physics_rate_hz: float = 200.0
    max_duration: float = 900.0
    steer_from: str = "ground_truth"
    drive: str = "graph"
    start_delay: float = 0.0

    def __post_init__(self):
        check_range("physics_rate_hz", self.physics_rate_hz, 50.0)
        check_range("max_duration", self.max_duration, 1e-3)
        check_range("start_delay", self.start_delay, 0.0)
        if self.steer_from not in STEER_FROM:
            raise ValueError(f"steer_from={self.steer_from!r} is not one of {', '.join(STEER_FROM)}")
        if self.drive not in DRIVES:
            raise ValueError(f"drive={self.drive!r} is not one of {', '.join(DRIVES)}")


#: ``footprint_padding`` of the navigation stack in the simulator [m]: ROS's default (0.01) plus the
#: Localizer's worst position error with the markers (S2+: 0.034 m over the demo's runs,
#: docs/experiments.md), rounded up to the centimetre. The robot steers from its estimate, so its true
#: footprint can be that much nearer a wall than the one the planners keep clear (docs/navigation.md).
NAV_FOOTPRINT_PADDING = 0.05


def nav_config_for(robot: RobotConfig) -> NavConfig:
    """The navigation stack's config for ``robot``: its footprint radius padded by
    :data:`NAV_FOOTPRINT_PADDING`, and its velocity and acceleration limits; everything else at the
    defaults of :mod:`tagloc.planning`."""
    return NavConfig(
        costmap=CostmapConfig(robot_radius=robot.footprint_radius, footprint_padding=NAV_FOOTPRINT_PADDING),
        dwa=DWAPlannerConfig(max_vel_x=robot.max_vel_x, max_vel_theta=robot.max_vel_theta,
                             acc_lim_x=robot.acc_lim_x, acc_lim_theta=robot.acc_lim_theta),
    )


@dataclass(frozen=True)
class GroundTruth:
    """True pose ``base_in_map`` (3,) and twist (v [m/s], ω [rad/s]) at ``stamp`` [s]."""

    stamp: float
    base_in_map: np.ndarray
    twist: tuple


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry ``base_in_odom`` (3,) and its twist (v, ω) at ``stamp`` [s]."""

    stamp: float
    base_in_odom: np.ndarray
    twist: tuple


@dataclass(frozen=True)
class Scan:
    """LiDAR ranges (num_beams,) float32 [m] (inf: no return) at ``stamp`` [s].

    ``base_in_odom`` (3,) is the odometry at that instant (what tf would give a filter) and
    ``base_in_map`` (3,) the ground truth (for evaluation only).
    """

    stamp: float
    ranges: np.ndarray
    base_in_odom: np.ndarray
    base_in_map: np.ndarray


@dataclass(frozen=True)
class CameraFrame:
    """Ceiling camera image (H, W) uint8 at ``stamp`` [s], with odometry and ground truth as in :class:`Scan`."""

    stamp: float
    image: np.ndarray
    base_in_odom: np.ndarray
    base_in_map: np.ndarray


@dataclass(frozen=True)
class WaypointReached:
    """The follower reached route waypoint ``index`` (graph node ``node_id``) at ``stamp`` [s]."""

    stamp: float
    index: int
    node_id: int
    base_in_map: np.ndarray


@dataclass(frozen=True)
class GoalReached:
    """The route is complete at ``stamp`` [s]."""

    stamp: float
    base_in_map: np.ndarray


def start_pose(world: World, route: list[int]) -> np.ndarray:
    """Pose (3,) at the route's first node, facing the second [map frame]."""
    graph = world.waypoints
    p0 = graph.poses[graph.index(route[0])]
    if len(route) < 2:
        return p0.copy()
    p1 = graph.poses[graph.index(route[1])]
    return np.array([p0[0], p0[1], math.atan2(p1[1] - p0[1], p1[0] - p0[0])])


class _Clock:
    """Due times of one periodic sensor."""

    def __init__(self, rate_hz: float):
        self.period = 1.0 / rate_hz
        self.count = 0

    def due(self, t: float) -> bool:
        if t + 1e-9 >= self.count * self.period:
            self.count = int(math.floor((t + 1e-9) / self.period)) + 1
            return True
        return False


class Simulation:
    """Drive a robot along a route of a world's waypoint graph and produce its sensor data.

    Parameters
    ----------
    world : World
        Must have a waypoint graph.
    route : list of int
        Node ids to drive through, e.g. from ``world.waypoints.route("2")``.
    robot : RobotConfig, optional
    lidar : LidarConfig or None
        None: no scans.
    camera : object or None
        A ``tagloc.sim.camera.CeilingCameraConfig``; None: no camera frames.
    people : PeopleConfig, optional
        Default: nobody.
    seed : int
    config : SimConfig, optional
    follower : PurePursuitConfig or None
        ``drive="graph"``: defaults to the robot's velocity limits.
    nav : NavConfig or None
        ``drive="nav"``: defaults to :func:`nav_config_for` the robot.
    nav_map : OccupancyGrid or None
        ``drive="nav"``: the map the robot navigates on (default: the world rasterised at 5 cm).
    start : array_like, shape (3,), optional
        The robot's start pose [map frame] (default: the route's first node, facing the second).
    goal : array_like, shape (3,), optional
        ``drive="nav"``: drive to this free pose [map frame] instead of through the route (whose nodes
        then only name the :class:`WaypointReached` events).
    """

    def __init__(
        self,
        world: World,
        route: list[int],
        robot: RobotConfig | None = None,
        lidar: LidarConfig | None = None,
        camera=None,
        people: PeopleConfig | None = None,
        seed: int = 0,
        config: SimConfig | None = None,
        follower: PurePursuitConfig | None = None,
        nav: NavConfig | None = None,
        nav_map: OccupancyGrid | None = None,
        start=None,
        goal=None,
    ):
        robot = robot or RobotConfig()
        people = people or PeopleConfig()
        config = config or SimConfig()
        if world.waypoints is None:
            raise ConfigError(f"world {world.name!r} has no waypoint graph to drive on")
        if len(route) < 1:
            raise ConfigError("a route needs at least one waypoint")
        self.world = world
        self.route = [int(i) for i in route]
        self.config = config
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(4)]
        self._rng_odom, self._rng_lidar, self._rng_camera, rng_people = streams
        if goal is not None and config.drive != "nav":
            raise ConfigError("a goal pose needs drive='nav' (pure pursuit follows the route)")
        self.robot = DiffDriveRobot(robot, start_pose(world, self.route) if start is None else
                                    np.asarray(start, float))
        if follower is None:
            follower = PurePursuitConfig(max_vel_x=robot.max_vel_x, max_vel_theta=robot.max_vel_theta)
        graph = world.waypoints
        self.follower = PurePursuit(graph.poses[[graph.index(i) for i in self.route], :2], follower)
        self._first = 0
        self.lidar = Lidar(lidar, world) if lidar is not None else None
        self.navigator = None
        if config.drive == "nav":
            if lidar is None:
                raise ConfigError("drive=nav needs the LiDAR: its costmaps are built from the scans")
            self.navigator = Navigator(nav_map if nav_map is not None else rasterize(world, 0.05),
                                       nav or nav_config_for(robot), laser_in_base=lidar.laser_in_base)
            if goal is None:
                self._set_nav_goal(self.route, first=1)
            else:
                self._via_first = 0
                self.navigator.set_goal(np.asarray(goal, float))
            control_rate = self.navigator.config.dwa.controller_frequency
        else:
            control_rate = follower.controller_frequency
        self.camera = None
        if camera is not None:
            from tagloc.sim.camera import CeilingCamera

            self.camera = CeilingCamera(camera, markers=world.marker_database(), ceiling_height=world.ceiling_height)
        avoid = [self.robot.base_in_world[:2]] + ([np.asarray(goal, float)[:2]] if goal is not None else [])
        self.people = People(people, world, rng_people, avoid_xy=np.array(avoid))
        self.tick = 0
        self.dt = 1.0 / config.physics_rate_hz
        self._clocks = {
            "odom": _Clock(robot.odom_rate_hz),
            "control": _Clock(control_rate),
            "lidar": _Clock(lidar.rate_hz) if lidar is not None else None,
            "camera": _Clock(camera.rate_hz) if camera is not None else None,
        }
        self._cmd = (0.0, 0.0)
        self._external = (0.0, 0.0)
        self._odom_in_map = self.robot.base_in_world
        self._started = False
        self.done = False
        self.goal_reached = False
        self._clearance = world.clearance_at(self.robot.x, self.robot.y) - robot.footprint_radius
        self.min_clearance = self._clearance
        self.min_people_clearance = math.inf
        self.person_contacts = 0
        self.person_contacts_moving = 0
        self.person_contacts_by_robot = 0
        self._touching = False
        self._last_circles = None
        self.collision_ticks = 0

    @property
    def time(self) -> float:
        """Simulated time [s] of the next tick."""
        return self.tick * self.dt

    @property
    def base_in_map(self) -> np.ndarray:
        """True pose (3,) of base_link in the map frame."""
        return self.robot.base_in_world

    def set_estimate(self, base_in_map) -> None:
        """Tell the follower where the robot is now (3,) [map frame], as amcl's map→odom would."""
        est = np.asarray(base_in_map, float)
        self._odom_in_map = compose(est, inverse(self.robot.base_in_odom))

    def set_command(self, v: float, w: float) -> None:
        """The velocity command (v [m/s], ω [rad/s]) with ``steer_from="external"`` (ROS ``cmd_vel``)."""
        if self.config.steer_from != "external":
            raise ConfigError("set_command needs steer_from='external' (the path follower is steering)")
        if not (math.isfinite(v) and math.isfinite(w)):
            raise InputError(f"velocity command ({v}, {w}) must be finite")
        self._external = (float(v), float(w))

    def set_route(self, route: list[int]) -> None:
        """Drive through the nodes ``route`` from where the follower thinks the robot is now.

        Re-planning, as ``/robot_cedri`` does for a new goal: e.g.
        ``sim.set_route(graph.plan(estimate[:2], goal))``. :class:`WaypointReached` indices then
        refer to this route; its first node is not taken as reached at once.
        """
        graph = self.world.waypoints
        nodes = [int(i) for i in route]
        if not nodes:
            raise ConfigError("a route needs at least one waypoint")
        points = graph.poses[[graph.index(i) for i in nodes], :2]
        self.route = nodes
        self.follower = PurePursuit(np.vstack([self.steering_pose()[:2], points]), self.follower.config)
        self._first = 1
        if self.navigator is not None:
            self._set_nav_goal(nodes, first=0)
        self.done = self.goal_reached = False

    def _set_nav_goal(self, nodes: list[int], first: int) -> None:
        """Goal: the last node, facing along the last leg; via: the nodes from ``first`` before it."""
        graph = self.world.waypoints
        points = graph.poses[[graph.index(i) for i in nodes], :2]
        before = points[-2] if len(points) > 1 else self.steering_pose()[:2]
        yaw = math.atan2(points[-1][1] - before[1], points[-1][0] - before[0])
        self._via_first = first
        self.navigator.set_goal(np.array([*points[-1], yaw]), via=points[first:-1])

    def teleport(self, base_in_map) -> None:
        """Move the robot to ``base_in_map`` (3,) at once, at rest: a kidnapping. Odometry does not see it."""
        self.robot.x, self.robot.y, self.robot.yaw = (float(v) for v in base_in_map)
        self.robot.v = self.robot.w = 0.0
        self._clearance = self.world.clearance_at(self.robot.x, self.robot.y) - self.robot.config.footprint_radius

    def steering_pose(self) -> np.ndarray:
        """The pose (3,) the follower steers from: ground truth, or the estimate carried by odometry."""
        if self.config.steer_from == "ground_truth":
            return self.robot.base_in_world
        return compose(self._odom_in_map, self.robot.base_in_odom)

    def _people_clearance(self, xy: np.ndarray) -> None:
        """Closest approach to a person, and contacts: a contact starts when the footprint touches one
        (``person_contacts``, whoever moved). It counts in ``person_contacts_moving`` too when the robot
        is moving then, and in ``person_contacts_by_robot`` when the robot closes the gap faster than the
        person does (its speed towards the person above theirs towards it, from their positions one
        check apart): the robot drove into them, rather than a person walking into it."""
        circles = self.people.circles()
        t = self.time
        if len(circles):
            gaps = np.hypot(*(circles[:, :2] - xy).T) - circles[:, 2] - self.robot.config.footprint_radius
            k = int(np.argmin(gaps))
            gap = float(gaps[k])
            self.min_people_clearance = min(self.min_people_clearance, gap)
            if gap < 0.0 and not self._touching:
                robot = self.robot
                self.person_contacts += 1
                if abs(robot.v) > CONTACT_MOVING_SPEED:
                    self.person_contacts_moving += 1
                towards = circles[k, :2] - xy
                towards /= max(float(np.hypot(*towards)), 1e-9)
                robot_closing = robot.v * (math.cos(robot.yaw) * towards[0] + math.sin(robot.yaw) * towards[1])
                person_closing = 0.0
                if self._last_circles is not None and t > self._last_circles[0]:
                    person_closing = -float((circles[k, :2] - self._last_circles[1][k, :2]) @ towards) / (
                        t - self._last_circles[0])
                if robot_closing > max(person_closing, 0.0):
                    self.person_contacts_by_robot += 1
            self._touching = gap < 0.0
            self._last_circles = (t, circles.copy())

    def _move(self) -> None:
        """One physics step; a step that would push the robot's circle into a wall is undone (bump)."""
        robot = self.robot
        before = (robot.x, robot.y, robot.yaw, list(robot.odom), robot.odom_twist)
        radius = robot.config.footprint_radius
        old = self._clearance
        robot.step(self._cmd[0], self._cmd[1], self.dt, self._rng_odom)
        new = self.world.clearance_at(robot.x, robot.y) - radius
        if new < 0.0 and new < old:
            robot.x, robot.y, robot.yaw, robot.odom, robot.odom_twist = before
            robot.v = robot.w = robot.accel = 0.0
            self.collision_ticks += 1
        else:
            self._clearance = new
            self.min_clearance = min(self.min_clearance, new)

    def step(self) -> list:
        """Emit the events due at :attr:`time`, then advance the physics by one tick."""
        if self.done:
            return []
        t = self.time
        robot = self.robot
        events: list = []
        if not self._started:
            self._started = True
            events.append(WaypointReached(t, 0, self.route[0], robot.base_in_world))
        if self._clocks["odom"].due(t):
            events.append(GroundTruth(t, robot.base_in_world, (robot.v, robot.w)))
            events.append(Odometry(t, robot.base_in_odom, robot.odom_twist))
            self._people_clearance(robot.base_in_world[:2])
        if self.lidar is not None and self._clocks["lidar"].due(t):
            ranges = self.lidar.scan(robot.base_in_world, self._rng_lidar, self.people.circles())
            events.append(Scan(t, ranges, robot.base_in_odom, robot.base_in_world))
            if self.navigator is not None:
                cfg = self.lidar.config
                self.navigator.on_scan(t, self.steering_pose(), cfg.angles, ranges, cfg.range_min, cfg.range_max)
        if self.camera is not None and self._clocks["camera"].due(t):
            image = self.camera.render(
                robot.base_in_world, self._rng_camera, turn_rate=robot.w, accel=(robot.accel, robot.v * robot.w)
            )
            events.append(CameraFrame(t, image, robot.base_in_odom, robot.base_in_world))
        if t < self.config.start_delay:
            self._cmd = (0.0, 0.0)
        elif self.config.steer_from == "external":
            self._cmd = self._external
        elif self._clocks["control"].due(t):
            if self.navigator is None:
                v, w, reached = self.follower.command(self.steering_pose())
                indices = [k - self._first for k in reached]
            else:
                v, w, reached = self.navigator.command(t, self.steering_pose(), robot.odom_twist)
                indices = [j + self._via_first for j in reached]
                if self.navigator.state == "arrived":
                    indices.append(len(self.route) - 1)
            self._cmd = (v, w)
            for i in indices:
                events.append(WaypointReached(t, i, self.route[i], robot.base_in_world))
        finished = self.follower.done if self.navigator is None else self.navigator.state == "arrived"
        if finished and abs(robot.v) < 1e-3 and abs(robot.w) < 1e-3:
            self.done = self.goal_reached = True
            events.append(GoalReached(t, robot.base_in_world))
            return events
        if self.navigator is not None and self.navigator.state == "aborted":
            self.done = True
            return events
        if t >= self.config.max_duration:
            self.done = True
            return events
        self._move()
        self.people.advance(self.dt, (robot.x, robot.y, robot.config.footprint_radius))
        self.tick += 1
        return events

    def run(self) -> Iterator:
        """Yield every event, in time order, until the goal is reached or time runs out."""
        while not self.done:
            yield from self.step()
