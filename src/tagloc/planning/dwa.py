"""Dynamic-window local planner (Fox, Burgard & Thrun 1997), scored as ROS dwa_local_planner scores.

Each control step samples ``vx_samples`` × ``vth_samples`` target velocities inside the window the
accelerations reach within ``sim_time``, rolls each out for ``sim_time`` with the velocity ramping
from the current twist to the target at the acceleration limits, and keeps the cheapest trajectory
that stays clear. Deviation: this is base_local_planner's simulation (``use_dwa: false``);
dwa_local_planner holds each sample constant within the window of one control period, which with
the Magni's 1 m/s² leaves a robot at speed no braking trajectory (it stops only by failing). With the end point
``e`` of a trajectory and its forward point ``f`` (``forward_point_distance`` ahead of ``e``)::

    cost = path_distance_bias · (d_path(e) + d_path(f)) + goal_distance_bias · (d_goal(e) + d_front(f))
           + occdist_scale · max cost along the trajectory

in metres and costmap cost units, as dwa_local_planner's path, alignment, goal, goal-front and
obstacle critics with their scales (``bias × resolution`` per cell is ``bias`` per metre). The
alignment (``d_path(f)``) term is dropped within ``forward_point_distance`` of the goal, as there.
``d_path`` is the Euclidean distance to the local plan, ``d_goal`` to the local goal (the plan's
last point inside the local costmap) and ``d_front`` to that goal pushed ``forward_point_distance``
further along the line from the robot to it (so the nose is drawn past it). dwa_local_planner
measures these by a wavefront over the costmap, which equals ours where no obstacle is in between.

A trajectory is invalid where the robot's centre comes within the inscribed radius of an obstacle,
or onto an unknown cell. The costmap's distances are between cell centres; a point lies up to half a
cell's diagonal from its cell's centre, and an obstacle anywhere in its lethal cell (a wall touches
the cell, a return falls in it) up to as far from that cell's centre, so the check keeps a cell-centre
distance of the inscribed radius plus a whole cell's diagonal: then no point of any trajectory comes
nearer than the inscribed radius to an obstacle, wherever it lies in its cell. Deviation:
base_local_planner only checks the cost of the centre's cell (inscribed or not), which lets the
footprint touch a wall by up to that diagonal. Deviation: a robot already that close
(a person walked up to it) may take trajectories that never get closer than it is, so it can
back off instead of freezing. No valid trajectory means a zero command: the robot stops.

Within ``xy_goal_tolerance`` of the goal the planner stops, then turns in place to the goal's yaw
within ``yaw_goal_tolerance`` (LatchedStopRotateController). It counts as stopped below
``trans_stopped_vel`` and ``theta_stopped_vel``, and once stopped it keeps turning (ROS's
``rotating_to_goal_`` latch): the odometry's twist, noisy while turning in place, does not send it
back to braking. The oscillation critic of
base_local_planner forbids turning in place the other way once the robot turned in place one way,
until it has moved ``oscillation_reset_dist`` or turned ``oscillation_reset_angle``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from tagloc.config import check_range
from tagloc.planning.costmap import LETHAL_OBSTACLE, NO_INFORMATION, LocalCostmap


@dataclass(frozen=True)
class DWAPlannerConfig:
    """dwa_local_planner parameters (ROS names). Velocity and acceleration limits are the Magni's
    of :class:`tagloc.sim.robot.RobotConfig`; ``vx_samples`` is 6 (ROS: 3); the rest are ROS defaults.

    Attributes
    ----------
    max_vel_x, min_vel_x : float
        Forward speed limits [m/s].
    min_vel_trans : float
        A sample slower than this [m/s] that also turns slower than ``min_vel_theta`` is not a motion
        and is skipped, as base_local_planner's trajectory generator does.
    max_vel_theta, min_vel_theta : float
        Turn rate limit, and the least rate of a turn in place [rad/s] (``max_rot_vel``, ``min_rot_vel``).
    acc_lim_x, acc_lim_theta : float
        Acceleration limits [m/s²], [rad/s²].
    sim_time : float
        Roll-out horizon [s].
    sim_granularity, angular_sim_granularity : float
        Roll-out step [m], [rad].
    vx_samples, vth_samples : int
        Velocity samples.
    path_distance_bias, goal_distance_bias, occdist_scale : float
        Critic weights (see the module docstring).
    forward_point_distance : float
        Forward point ahead of the end point [m].
    xy_goal_tolerance, yaw_goal_tolerance : float
        Goal tolerances [m], [rad].
    trans_stopped_vel, theta_stopped_vel : float
        Below these [m/s], [rad/s] the robot counts as stopped at the goal, and turns to its yaw.
    oscillation_reset_dist, oscillation_reset_angle : float
        Motion that lifts the oscillation ban [m], [rad].
    controller_frequency : float
        Control rate [Hz] (move_base's).
    people_margin : float
        A trajectory that comes nearer than this [m] to where a tracked person will be, walking on
        or stopping where they are, is invalid (ours).
    people_comfort, people_scale : float
        Clearance [m] wanted from the people's predicted positions, and the cost per metre short of it (ours).
    """

    max_vel_x: float = 1.0
    min_vel_x: float = 0.0
    min_vel_trans: float = 0.1
    max_vel_theta: float = 1.0
    min_vel_theta: float = 0.4
    acc_lim_x: float = 1.0
    acc_lim_theta: float = 2.0
    sim_time: float = 1.7
    sim_granularity: float = 0.025
    angular_sim_granularity: float = 0.1
    vx_samples: int = 6
    vth_samples: int = 20
    path_distance_bias: float = 32.0
    goal_distance_bias: float = 24.0
    occdist_scale: float = 0.01
    forward_point_distance: float = 0.325
    xy_goal_tolerance: float = 0.1
    yaw_goal_tolerance: float = 0.05
    trans_stopped_vel: float = 0.1
    theta_stopped_vel: float = 0.1
    oscillation_reset_dist: float = 0.05
    oscillation_reset_angle: float = 0.2
    controller_frequency: float = 20.0
    people_margin: float = 0.1
    people_comfort: float = 0.4
    people_scale: float = 100.0

    def __post_init__(self):
        check_range("max_vel_x", self.max_vel_x, 1e-3)
        check_range("min_vel_x", self.min_vel_x, -self.max_vel_x, self.max_vel_x)
        check_range("min_vel_trans", self.min_vel_trans, 0.0, self.max_vel_x)
        check_range("max_vel_theta", self.max_vel_theta, 1e-3)
        check_range("min_vel_theta", self.min_vel_theta, 0.0, self.max_vel_theta)
        for name in ("acc_lim_x", "acc_lim_theta", "sim_time", "sim_granularity", "angular_sim_granularity",
                     "xy_goal_tolerance", "yaw_goal_tolerance", "trans_stopped_vel", "theta_stopped_vel",
                     "controller_frequency"):
            check_range(name, getattr(self, name), 1e-6)
        check_range("vx_samples", self.vx_samples, 1, 100)
        check_range("vth_samples", self.vth_samples, 1, 200)
        for name in ("path_distance_bias", "goal_distance_bias", "occdist_scale", "forward_point_distance",
                     "oscillation_reset_dist", "oscillation_reset_angle", "people_margin", "people_comfort",
                     "people_scale"):
            check_range(name, getattr(self, name), 0.0)


def rollout(pose, v, w, times, twist=None, acc=None) -> np.ndarray:
    """Poses (S, T, 3) [map frame] at ``times`` (T,) [s, increasing from > 0] from ``pose`` (3,) under the
    targets (``v``, ``w``) (S,).

    Without ``twist`` the velocities are the targets throughout (exact arcs). With ``twist`` (v0, w0)
    and ``acc`` (acc_x, acc_theta) they ramp from the twist to the targets at those accelerations
    (as base_local_planner simulates), each step an exact arc at the step's mean velocity.
    """
    v = np.asarray(v, float)[:, None]
    w = np.asarray(w, float)[:, None]
    t = np.asarray(times, float)[None, :]
    if twist is None:
        vt, wt = np.broadcast_to(v, (v.shape[0], t.shape[1])), np.broadcast_to(w, (w.shape[0], t.shape[1]))
        dts = np.diff(np.concatenate([[0.0], t[0]]))[None, :]
        vm, wm = vt, wt
    else:
        def ramp(start, target, a, tt):
            return start + np.clip(target - start, -a * tt, a * tt)

        t_all = np.concatenate([[0.0], t[0]])[None, :]
        vs = ramp(twist[0], v, acc[0], t_all)
        ws = ramp(twist[1], w, acc[1], t_all)
        dts = np.diff(t_all)
        # Trapezoid mean of each step (exact for a ramp that does not end mid-step).
        vm, wm = 0.5 * (vs[:, 1:] + vs[:, :-1]), 0.5 * (ws[:, 1:] + ws[:, :-1])
    dth = wm * dts
    th_end = pose[2] + np.cumsum(dth, axis=1)
    th_start = th_end - dth
    turning = np.abs(wm) > 1e-9
    safe_w = np.where(turning, wm, 1.0)
    dx = np.where(turning, vm / safe_w * (np.sin(th_end) - np.sin(th_start)), vm * dts * np.cos(th_start))
    dy = np.where(turning, -vm / safe_w * (np.cos(th_end) - np.cos(th_start)), vm * dts * np.sin(th_start))
    return np.stack([pose[0] + np.cumsum(dx, axis=1), pose[1] + np.cumsum(dy, axis=1), th_end], axis=-1)


@numba.njit(cache=True, nogil=True)
def _point_to_polyline(points, path, out):
    for i in range(points.shape[0]):
        px, py = points[i, 0], points[i, 1]
        best = (px - path[0, 0]) ** 2 + (py - path[0, 1]) ** 2
        for k in range(path.shape[0] - 1):
            ax, ay = path[k, 0], path[k, 1]
            bx, by = path[k + 1, 0] - ax, path[k + 1, 1] - ay
            t = ((px - ax) * bx + (py - ay) * by) / max(bx * bx + by * by, 1e-12)
            t = min(max(t, 0.0), 1.0)
            d = (px - ax - t * bx) ** 2 + (py - ay - t * by) ** 2
            best = min(best, d)
        out[i] = math.sqrt(best)


def clearance_floor(inscribed_radius: float, resolution: float) -> float:
    """Least cell-centre distance [m] to a lethal cell at which a point keeps ``inscribed_radius``
    from the obstacle in that cell, wherever the point and the obstacle lie in their cells (of
    ``resolution`` [m]): each is up to half a cell's diagonal from its cell's centre."""
    return inscribed_radius + resolution * math.sqrt(2.0)


def point_to_polyline(points, path) -> np.ndarray:
    """Distance [m] from each of ``points`` (N, 2) to the polyline ``path`` (K, 2) (a point when K = 1)."""
    out = np.empty(len(points))
    _point_to_polyline(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(path, dtype=float), out)
    return out


class DWAPlanner:
    """The local planner; :meth:`compute` is called once per control period.

    Parameters
    ----------
    config : DWAPlannerConfig
    inscribed_radius : float
        The footprint's inscribed radius [m].
    footprint : ndarray, shape (K, 2), optional
        Polygon [m, base_link]; when given its vertices must also stay off lethal cells.
    """

    def __init__(self, config: DWAPlannerConfig = DWAPlannerConfig(), inscribed_radius: float = 0.25,
                 footprint: np.ndarray | None = None):
        self.config = config
        self.inscribed_radius = float(inscribed_radius)
        self.footprint = None if footprint is None else np.asarray(footprint, float).reshape(-1, 2)
        self._osc_ban = 0.0
        self._osc_pose = None
        self._last_turn = 0.0
        self.latched = False
        self._rotating = False

    def reset(self) -> None:
        """Forget the goal latch and the oscillation flags (a new goal)."""
        self._osc_ban, self._osc_pose, self._last_turn, self.latched = 0.0, None, 0.0, False
        self._rotating = False

    def _window(self, v0: float, w0: float):
        cfg = self.config
        dt = cfg.sim_time
        vlo = max(cfg.min_vel_x, v0 - cfg.acc_lim_x * dt)
        vhi = min(cfg.max_vel_x, v0 + cfg.acc_lim_x * dt)
        wlo = max(-cfg.max_vel_theta, w0 - cfg.acc_lim_theta * dt)
        whi = min(cfg.max_vel_theta, w0 + cfg.acc_lim_theta * dt)
        vs = np.linspace(vlo, max(vlo, vhi), cfg.vx_samples)
        if vlo < cfg.min_vel_trans < vhi:
            # A creeping sample: the window spans sim_time, so its next sample up is 0.2 m/s, which
            # from rest overshoots a goal 0.1-0.2 m ahead by more than the goal tolerance.
            vs = np.append(vs, cfg.min_vel_trans)
        ws = np.linspace(wlo, max(wlo, whi), cfg.vth_samples)
        if wlo < 0.0 < whi:
            ws = np.append(ws, 0.0)
        v, w = np.meshgrid(vs, ws, indexing="ij")
        v, w = v.ravel(), w.ravel()
        moves = (np.abs(v) + 1e-4 >= cfg.min_vel_trans) | (np.abs(w) + 1e-4 >= cfg.min_vel_theta)
        return v[moves], w[moves]

    def _update_oscillation(self, pose, v: float, w: float) -> None:
        cfg = self.config
        if self._osc_pose is not None:
            moved = math.hypot(pose[0] - self._osc_pose[0], pose[1] - self._osc_pose[1])
            turned = abs((pose[2] - self._osc_pose[2] + math.pi) % (2 * math.pi) - math.pi)
            if moved > cfg.oscillation_reset_dist or turned > cfg.oscillation_reset_angle:
                self._osc_ban, self._osc_pose = 0.0, None
        if abs(v) < 1e-3 and abs(w) > 1e-3:
            if self._last_turn * w < 0.0 and self._osc_ban == 0.0:
                self._osc_ban = -math.copysign(1.0, w)
                self._osc_pose = np.array(pose, float)
            self._last_turn = w

    def compute(self, pose, twist, costmap: LocalCostmap, plan, goal, people=None) -> tuple[float, float, str]:
        """The command for this control period.

        Parameters
        ----------
        pose : array_like, shape (3,)
            base_link in the map [m, rad] (the robot's estimate).
        twist : tuple
            Current (v [m/s], ω [rad/s]).
        costmap : LocalCostmap
        plan : ndarray, shape (K, 2)
            The global plan from near the robot onwards [m, map frame].
        goal : array_like, shape (3,)
            The goal pose [m, rad].
        people : ndarray, shape (N, 5), optional
            Tracked people now: x, y [m, map frame], vx, vy [m/s], radius [m]
            (:class:`tagloc.planning.tracking.PeopleTracker`).

        Returns
        -------
        v, w : float
            Command [m/s], [rad/s].
        status : str
            ``"moving"``, ``"rotating"`` (at the goal, turning to its yaw), ``"arrived"``, or
            ``"blocked"`` (no valid trajectory; the command is zero).
        """
        cfg = self.config
        pose = np.asarray(pose, float)
        goal = np.asarray(goal, float)
        v0, w0 = (float(a) for a in twist)
        to_goal = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        if to_goal <= cfg.xy_goal_tolerance:
            self.latched = True
        if self.latched:
            return self._stop_rotate(pose, v0, w0, goal)
        v, w = self._window(v0, w0)
        if not len(v):
            return 0.0, 0.0, "blocked"
        if self._osc_ban:
            ban = (np.abs(v) < 1e-3) & (np.sign(w) == -self._osc_ban) & (np.abs(w) > 1e-3)
            v, w = v[~ban], w[~ban]
            if not len(v):
                return 0.0, 0.0, "blocked"
        vmax = max(float(np.max(np.abs(v))), 1e-6)
        wmax = max(float(np.max(np.abs(w))), 1e-6)
        dt = min(cfg.sim_granularity / vmax, cfg.angular_sim_granularity / wmax, cfg.sim_time)
        steps = max(1, int(math.ceil(cfg.sim_time / dt)))
        times = np.linspace(cfg.sim_time / steps, cfg.sim_time, steps)
        traj = rollout(pose, v, w, times, twist=(v0, w0), acc=(cfg.acc_lim_x, cfg.acc_lim_theta))
        cost, dist = costmap.lookup(traj[..., :2])
        _, start_dist = costmap.lookup(pose[:2])
        floor = min(clearance_floor(self.inscribed_radius, costmap.resolution), float(start_dist) - 1e-6)
        valid = ~np.any((cost == NO_INFORMATION) | (dist < floor), axis=1)
        if self.footprint is not None and valid.any():
            c, s = np.cos(traj[..., 2:3]), np.sin(traj[..., 2:3])
            fx, fy = self.footprint[:, 0], self.footprint[:, 1]
            corners = np.stack([traj[..., :1] + c * fx - s * fy, traj[..., 1:2] + s * fx + c * fy], axis=-1)
            valid &= ~np.any(costmap.lookup(corners)[0] >= LETHAL_OBSTACLE, axis=(1, 2))
        if not valid.any():
            return 0.0, 0.0, "blocked"
        people_clear = self._people_clearance(traj, times, people)
        people_cost = 0.0
        if people_clear is not None:
            safe = valid & (people_clear >= cfg.people_margin)
            if not safe.any():
                # Every trajectory comes too near someone: take the one that stays farthest from everyone.
                best = int(np.argmax(np.where(valid, people_clear, -np.inf)))
                bv, bw = float(v[best]), float(w[best])
                self._update_oscillation(pose, bv, bw)
                return bv, bw, "evading"
            valid = safe
            people_cost = cfg.people_scale * np.maximum(0.0, cfg.people_comfort - people_clear[valid])
        end = traj[valid, -1]
        occ = np.max(np.where(cost[valid] >= LETHAL_OBSTACLE, 253, cost[valid]), axis=1).astype(float)
        plan = np.asarray(plan, float).reshape(-1, 2)
        local_goal = plan[-1]
        # The nose is drawn to the local goal pushed forward along the robot→goal line (dwa_planner.cpp).
        heading = math.atan2(local_goal[1] - pose[1], local_goal[0] - pose[0])
        front_goal = local_goal + cfg.forward_point_distance * np.array([math.cos(heading), math.sin(heading)])
        fwd = end[:, :2] + cfg.forward_point_distance * np.stack([np.cos(end[:, 2]), np.sin(end[:, 2])], -1)
        score = (cfg.path_distance_bias * point_to_polyline(end[:, :2], plan)
                 + cfg.goal_distance_bias * np.hypot(*(end[:, :2] - local_goal).T)
                 + cfg.goal_distance_bias * np.hypot(*(fwd - front_goal).T)
                 + cfg.occdist_scale * occ + people_cost)
        if to_goal > cfg.forward_point_distance:
            score = score + cfg.path_distance_bias * point_to_polyline(fwd, plan)
        best = int(np.argmin(score))
        bv, bw = float(v[valid][best]), float(w[valid][best])
        self._update_oscillation(pose, bv, bw)
        return bv, bw, "moving"

    def _people_clearance(self, traj, times, people) -> np.ndarray | None:
        """Least gap (S,) [m] between the footprint's inscribed circle along each trajectory (S, T, 3)
        and the tracked ``people`` (N, 5), each both carried forward at their velocity to ``times``
        (T,) and standing where they are now (a person may stop, e.g. for the robot); None without
        people."""
        if people is None or not len(people):
            return None
        p = np.asarray(people, float)
        p = np.concatenate([p, np.column_stack([p[:, :2], np.zeros((len(p), 2)), p[:, 4:5]])])
        centres = p[:, None, :2] + p[:, None, 2:4] * np.asarray(times)[None, :, None]
        d = np.hypot(traj[:, :, None, 0] - centres[None, :, :, 0].transpose(0, 2, 1),
                     traj[:, :, None, 1] - centres[None, :, :, 1].transpose(0, 2, 1))
        return np.min(d - p[None, None, :, 4] - self.inscribed_radius, axis=(1, 2))

    def _stop_rotate(self, pose, v0: float, w0: float, goal) -> tuple[float, float, str]:
        cfg = self.config
        dt = 1.0 / cfg.controller_frequency
        err = (goal[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
        if not self._rotating and (abs(v0) > cfg.trans_stopped_vel or abs(w0) > cfg.theta_stopped_vel):
            # Brake first (stopWithAccLimits).
            v = math.copysign(max(0.0, abs(v0) - cfg.acc_lim_x * dt), v0)
            w = math.copysign(max(0.0, abs(w0) - cfg.acc_lim_theta * dt), w0)
            return v, w, "rotating"
        self._rotating = True
        if abs(err) <= cfg.yaw_goal_tolerance:
            return 0.0, 0.0, "arrived" if abs(w0) < 1e-3 else "rotating"
        # Turn at the rate that can still stop at the goal yaw (rotateToGoal).
        rate = min(cfg.max_vel_theta, math.sqrt(2.0 * cfg.acc_lim_theta * abs(err)), abs(w0) + cfg.acc_lim_theta * dt)
        rate = max(rate, cfg.min_vel_theta)
        return 0.0, math.copysign(rate, err), "rotating"
