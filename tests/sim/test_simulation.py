"""Whole runs: routes to completion, closed-loop steering, people, determinism and the log."""

import math

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import ConfigError, InputError
from tagloc.maps import load_map
from tagloc.sim.lidar import LidarConfig
from tagloc.sim.log import load_run, simulate
from tagloc.sim.people import PeopleConfig
from tagloc.sim.simulation import GoalReached, Scan, SimConfig, Simulation, WaypointReached
from tagloc.sim.world import load_world, rasterize, world_from_mapping

COARSE = SimConfig(physics_rate_hz=50.0)


@pytest.fixture(scope="module")
def cedri():
    return load_world("cedri")


@pytest.mark.parametrize("route", ["1", "2", "3", "mapping"])
def test_routes_drive_to_completion_without_collision(cedri, route):
    nodes = cedri.waypoints.route(route)
    sim = Simulation(cedri, nodes, lidar=None, config=COARSE)
    events = list(sim.run())
    assert sim.goal_reached and isinstance(events[-1], GoalReached)
    assert sim.collision_ticks == 0 and sim.min_clearance > 0.05
    reached = [e.node_id for e in events if isinstance(e, WaypointReached)]
    assert reached == nodes
    goal = cedri.waypoints.poses[cedri.waypoints.index(nodes[-1]), :2]
    assert np.hypot(*(sim.base_in_map[:2] - goal)) <= sim.follower.config.xy_goal_tolerance
    length = cedri.waypoints.path_length(nodes)
    assert length / sim.time <= 1.0 + 1e-9  # never faster than 1 m/s on average


def test_closed_loop_steering_follows_the_given_estimate(cedri):
    # The estimate says the robot is 0.2 m further left (+y) than it is: the robot ends 0.2 m right.
    nodes = cedri.waypoints.route("0:9")
    bias = np.array([0.0, 0.2, 0.0])
    sim = Simulation(cedri, nodes, lidar=None, config=SimConfig(physics_rate_hz=50.0, steer_from="estimate"))
    while not sim.done:
        sim.set_estimate(sim.base_in_map + bias)
        sim.step()
    goal = cedri.waypoints.poses[cedri.waypoints.index(9), :2]
    assert sim.goal_reached
    np.testing.assert_allclose(sim.base_in_map[:2], goal - bias[:2], atol=0.16)


def test_the_robot_stops_at_walls(cedri):
    # An estimate 1.5 m too far left makes the follower steer the robot into the south wall (y = -1.25,
    # x in [6.8, 9.7]).
    config = SimConfig(physics_rate_hz=50.0, steer_from="estimate", max_duration=20.0)
    sim = Simulation(cedri, cedri.waypoints.route("5:7"), lidar=None, config=config)
    while not sim.done:
        sim.set_estimate(sim.base_in_map + [0.0, 1.5, 0.0])
        sim.step()
    assert not sim.goal_reached and sim.time == pytest.approx(20.0)
    assert sim.collision_ticks > 0
    assert sim.base_in_map[1] == pytest.approx(-1.25 + 0.25, abs=0.02) and 6.8 < sim.base_in_map[0] < 9.7
    assert sim.min_clearance >= 0.0


def test_kidnapped_robot_is_moved_but_odometry_does_not_see_it(cedri):
    sim = Simulation(cedri, cedri.waypoints.route("0:9"), lidar=None, config=COARSE)
    for _ in range(100):
        sim.step()
    odom_before = sim.robot.base_in_odom
    sim.teleport([5.0, 0.5, 0.0])
    np.testing.assert_array_equal(sim.base_in_map, [5.0, 0.5, 0.0])
    np.testing.assert_array_equal(sim.robot.base_in_odom, odom_before)
    while not sim.done:
        sim.step()
    assert sim.goal_reached


def test_people_only_shorten_beams_and_follow_the_seed(cedri):
    nodes = cedri.waypoints.route("0:7")
    lidar = LidarConfig(rate_hz=10.0)

    def scans(people):
        sim = Simulation(cedri, nodes, lidar=lidar, people=people, seed=3, config=COARSE)
        return np.array([e.ranges for e in sim.run() if isinstance(e, Scan)])

    empty = scans(PeopleConfig())
    crowd = scans(PeopleConfig(count=8, speed=1.2))
    again = scans(PeopleConfig(count=8, speed=1.2))
    assert np.array_equal(crowd, again)
    both = np.isfinite(empty) & np.isfinite(crowd)
    # Same seed → same noise draws; a person can only block a beam earlier.
    assert np.all(crowd[both] <= empty[both] + 1e-6)
    assert np.count_nonzero(crowd[both] < empty[both] - 0.05) > 100


def test_runs_are_byte_identical_for_a_seed(tmp_path):
    from tagloc.sim.camera import CeilingCameraConfig

    camera = CeilingCameraConfig.realistic(camera="d435i_480", rate_hz=2.0)
    kwargs = dict(route="0:3", people=PeopleConfig(count=3), sim_config=COARSE, camera=camera)
    a = simulate(tmp_path / "a", seed=7, **kwargs)
    simulate(tmp_path / "b", seed=7, **kwargs)
    simulate(tmp_path / "c", seed=8, **kwargs)
    assert a.goal_reached and a.counts["scans"] > 100
    names = sorted(str(p.relative_to(tmp_path / "a")) for p in (tmp_path / "a").rglob("*") if p.is_file())
    frames = [f"camera/{k:06d}.png" for k in range(a.counts["camera"])]
    logs = ["ground_truth.npz", "meta.json", "odom.npz", "people.npz", "scans.npz", "waypoints.npz"]
    assert names == sorted([*frames, "camera.npz", *logs]) and len(frames) > 5
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert (tmp_path / "a" / "scans.npz").read_bytes() != (tmp_path / "c" / "scans.npz").read_bytes()
    run = load_run(tmp_path / "a")
    assert run.meta["camera_rendered"] is True and run.meta["camera"]["noise_std"] > 0
    assert run.scans["ranges"].shape == (a.counts["scans"], 1081)
    stamps = run.scans["stamp"]
    np.testing.assert_allclose(np.diff(stamps), 1 / 40, atol=1 / 50 + 1e-9)
    assert run.ground_truth["base_in_map"].shape == (a.counts["ground_truth"], 3)
    # Poses at the scans equal the 50 Hz streams where the stamps coincide (every 50 ms).
    common, i, j = np.intersect1d(np.round(stamps, 9), np.round(run.odom["stamp"], 9), return_indices=True)
    assert len(common) > 20
    np.testing.assert_array_equal(run.scans["base_in_odom"][i], run.odom["base_in_odom"][j])
    np.testing.assert_array_equal(run.scans["base_in_map"][i], run.ground_truth["base_in_map"][j])


def test_failed_run_leaves_nothing_and_existing_run_needs_force(tmp_path, cedri):
    class Broken(Simulation):
        def step(self):
            if self.tick == 100:
                raise RuntimeError("sensor exploded")
            return super().step()

    from tagloc.sim.log import record_run

    sim = Broken(cedri, [0, 1], lidar=LidarConfig(), config=COARSE)
    with pytest.raises(RuntimeError, match="exploded"):
        record_run(sim, tmp_path / "run", {})
    assert list(tmp_path.iterdir()) == []
    simulate(tmp_path / "run", route="0:1", sim_config=COARSE, lidar=None)
    assert "not rendered" in load_run(tmp_path / "run").meta["camera_note"]
    with pytest.raises(ConfigError, match="exists; pass --force"):
        simulate(tmp_path / "run", route="0:1", sim_config=COARSE)
    with pytest.raises(InputError, match="unknown route"):
        simulate(tmp_path / "other", route="9x")
    with pytest.raises(ConfigError, match="unknown robot preset"):
        simulate(tmp_path / "other", robot="tank")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    summary = simulate(tmp_path / "run", route="0:1", sim_config=COARSE, force=True)
    assert summary.counts["scans"] > 0


def test_cli(tmp_path, capsys):
    assert main(["world", "export-map", "cedri", "--resolution", "0.1", "--out", str(tmp_path / "map")]) == 0
    grid = load_map(tmp_path / "map" / "cedri.yaml")
    assert np.array_equal(grid.data, rasterize(load_world("cedri"), 0.1).data)
    out = tmp_path / "run"
    args = ["simulate", "--route", "0:1", "--lidar", "rplidar_a1", "--out", str(out), "--no-progress"]
    assert main([*args, "--physics-rate", "50"]) == 0
    assert "goal reached" in capsys.readouterr().out
    assert main([*args, "--physics-rate", "50"]) == 1
    assert "exists; pass --force" in capsys.readouterr().err
    assert main([*args, "--force", "--lidar", "velodyne"]) == 1
    assert "unknown LiDAR preset 'velodyne'" in capsys.readouterr().err
    assert main([*args, "--force", "--camera", "gopro"]) == 1
    assert "gopro: cannot read camera calibration" in capsys.readouterr().err
    meta = load_run(out).meta
    assert meta["lidar_preset"] == "rplidar_a1" and math.isclose(meta["lidar"]["rate_hz"], 5.5)
    robot_yaml = tmp_path / "robot.yaml"
    robot_yaml.write_text("wheel_separation_error: 0.05\nslip_sigma: 0.0\n")
    cam_yaml = tmp_path / "camera.yaml"
    cam_yaml.write_text("camera: d435i_480\nrate_hz: 5.0\ncamera_in_base: [0.1, 0.0, 0.3, 0.0, 0.05, 0.0]\n")
    more = ["--robot", str(robot_yaml), "--camera-config", str(cam_yaml), "--physics-rate", "50", "--force"]
    assert main([*args, *more]) == 0
    meta = load_run(out).meta
    assert meta["robot_preset"] is None and meta["robot"]["wheel_separation_error"] == 0.05
    assert meta["camera"]["camera_in_base"] == [0.1, 0.0, 0.3, 0.0, 0.05, 0.0] and meta["camera"]["rate_hz"] == 5.0
    assert meta["outcome"]["counts"]["camera"] == pytest.approx(5.0 * meta["outcome"]["duration"], abs=1.5)
    robot_yaml.write_text("wheel_base: 0.3\n")
    assert main([*args, "--robot", str(robot_yaml), "--force"]) == 1
    assert "unknown parameter(s) wheel_base for RobotConfig" in capsys.readouterr().err


def test_camera_frames_show_the_markers_overhead(tmp_path, cedri):
    import cv2

    from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

    cfg = CeilingCameraConfig(camera="d435i_480")
    summary = simulate(tmp_path / "cam", route="0:1", camera=cfg, lidar=None, sim_config=COARSE)
    run = load_run(tmp_path / "cam")
    assert summary.camera_rendered and run.meta["camera_rendered"] is True
    assert len(run.camera["stamp"]) == summary.counts["camera"] >= 10 * int(summary.duration)
    np.testing.assert_allclose(np.diff(run.camera["stamp"]), 0.1, atol=1 / 50 + 1e-9)
    frame = run.camera_frame(0)
    assert frame.shape == (480, 640) and frame.dtype == np.uint8
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = detector.detectMarkers(frame)
    assert ids is not None and ids.ravel().tolist() == [0]
    # At t = 0 the robot is at the start pose: the corners are where the camera model puts them.
    expected = CeilingCamera(cfg, cedri.marker_database(), 2.5).expected_corners(run.ground_truth["base_in_map"][0])
    assert np.abs(corners[0].reshape(4, 2) - expected[0]).max() < 0.5


def test_simulator_core_imports_no_matplotlib():
    import os
    import subprocess
    import sys

    from tests.conftest import REPO

    mods = ["tagloc.sim.world", "tagloc.sim.simulation", "tagloc.sim.log", "tagloc.planning.pursuit"]
    code = f"import importlib, sys\nfor m in {mods!r}: importlib.import_module(m)\nprint('matplotlib' in sys.modules)"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "False"


def test_replanning_from_a_wrong_estimate_sends_the_robot_elsewhere(cedri):
    # As in the dissertation's scenario 3: planning from a bad estimate picks the wrong route.
    graph = cedri.waypoints
    sim = Simulation(cedri, [0], lidar=None, config=SimConfig(physics_rate_hz=50.0, steer_from="estimate"))
    sim.step()
    assert graph.plan([9.9, 0.3], 3) == [7, 5, 3]
    sim.set_route(graph.plan([0.2, -0.1], 5))
    assert sim.route == [0, 1, 3, 5]
    events = list(sim.run())
    reached = [(e.index, e.node_id) for e in events if isinstance(e, WaypointReached)]
    assert reached == [(0, 0), (1, 1), (2, 3), (3, 5)]
    assert sim.goal_reached and np.hypot(*(sim.base_in_map[:2] - [8.5, 0.0])) < 0.16


def test_external_commands_and_start_delay(cedri):
    nodes = cedri.waypoints.route("1")
    sim = Simulation(cedri, nodes, lidar=None,
                     config=SimConfig(physics_rate_hz=50.0, steer_from="external", start_delay=1.0))
    start = sim.base_in_map.copy()
    sim.set_command(0.5, 0.0)
    for _ in range(50):  # 1 s: held still
        sim.step()
    np.testing.assert_array_equal(sim.base_in_map, start)
    for _ in range(150):  # 3 s at 0.5 m/s after a 0.5 s ramp (acc_lim_x = 1 m/s²)
        sim.step()
    travelled = float(np.hypot(*(sim.base_in_map[:2] - start[:2])))
    assert travelled == pytest.approx(0.5 * 3.0 - 0.5 * 0.5 * 0.5, abs=0.011)
    assert not sim.done
    with pytest.raises(InputError):
        sim.set_command(float("nan"), 0.0)
    steered = Simulation(cedri, nodes, lidar=None, config=COARSE)
    with pytest.raises(ConfigError):
        steered.set_command(0.1, 0.0)


def test_nav_drive_reaches_every_waypoint_and_the_goal(cedri):
    nodes = cedri.waypoints.route("1")
    lidar = LidarConfig(angle_increment=math.radians(1.0))
    sim = Simulation(cedri, nodes, lidar=lidar, config=SimConfig(physics_rate_hz=50.0, drive="nav"))
    events = list(sim.run())
    assert sim.goal_reached and isinstance(events[-1], GoalReached)
    assert [e.node_id for e in events if isinstance(e, WaypointReached)] == nodes
    assert sim.collision_ticks == 0 and sim.min_clearance > 0.0
    goal = cedri.waypoints.poses[cedri.waypoints.index(nodes[-1]), :2]
    assert np.hypot(*(sim.base_in_map[:2] - goal)) <= sim.navigator.config.dwa.xy_goal_tolerance + 0.05
    assert sim.navigator.stats.recoveries == []


def _with_box(world, centre, half):
    """``world`` plus a square box (not in any map made before) centred at ``centre`` [m]."""
    import dataclasses

    from tagloc.sim.world import OBSTACLE, Obstacle, polyline_segments

    (cx, cy), h = centre, half
    box = np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])
    segs = polyline_segments(box, closed=True)
    return dataclasses.replace(
        world,
        segments=np.vstack([world.segments, segs]),
        segment_kind=np.concatenate([world.segment_kind, np.full(len(segs), OBSTACLE, world.segment_kind.dtype)]),
        segment_glass=np.concatenate([world.segment_glass, np.zeros(len(segs), bool)]),
        obstacles=(*world.obstacles, Obstacle("box", "box", box)),
    )


@pytest.mark.parametrize("drive", ["graph", "nav"])
def test_nav_drive_goes_around_a_box_the_map_lacks_and_pursuit_bumps_it(cedri, drive):
    world = _with_box(cedri, (4.5, 0.0), 0.25)
    nodes = cedri.waypoints.route("0:5")
    sim = Simulation(world, nodes, lidar=LidarConfig(angle_increment=math.radians(1.0)),
                     config=SimConfig(physics_rate_hz=50.0, drive=drive, max_duration=60.0),
                     nav_map=rasterize(cedri, 0.05))
    list(sim.run())
    if drive == "nav":
        assert sim.goal_reached and sim.collision_ticks == 0 and sim.min_clearance > 0.0
        assert sim.navigator.stats.blocked_replans >= 1
    else:
        assert sim.collision_ticks > 0 and not sim.goal_reached


def test_nav_drive_needs_the_lidar(cedri):
    with pytest.raises(ConfigError, match="LiDAR"):
        Simulation(cedri, cedri.waypoints.route("1"), lidar=None, config=SimConfig(drive="nav"))


def test_nav_drive_waits_for_a_person_crossing_in_front():
    # A hall; the robot drives +x along y = 0 from (3, 0) to (13, 0), a blind person walks +y across
    # x = 8 at 0.7 m/s, timed to reach the robot's line when the robot would. The stack sees them
    # only in the scans (tracker, velocities) and lets them pass.
    hall = world_from_mapping({
        "name": "hall", "ceiling_height": 2.5, "outline": [[0, -6], [16, -6], [16, 6], [0, 6]],
        "waypoints": {"nodes": [{"id": 0, "pose": [3.0, 0.0, 0.0]}, {"id": 1, "pose": [13.0, 0.0, 0.0]},
                                {"id": 2, "pose": [8.0, -5.0, 0.0]}, {"id": 3, "pose": [8.0, 5.0, 0.0]}],
                      "edges": [[0, 1], [2, 3]]}})

    def drive(predict_people: bool):
        sim = Simulation(hall, [0, 1], lidar=LidarConfig(angle_increment=math.radians(1.0)),
                         people=PeopleConfig(count=1, speed=0.7, speed_sigma=0.0, lateral_offset=0.0),
                         config=SimConfig(physics_rate_hz=50.0, drive="nav", max_duration=40.0))
        sim.people.a[0], sim.people.b[0], sim.people.s[0] = 2, 3, 1.0
        if not predict_people:
            # The stack as move_base has it: the person only in the costmap, as if standing where seen.
            sim.navigator.tracker.predict = lambda stamp: np.zeros((0, 5))
        list(sim.run())
        return sim

    sim = drive(True)
    assert sim.goal_reached and sim.person_contacts == 0
    assert sim.min_people_clearance >= sim.navigator.config.dwa.people_margin
    blind = drive(False)
    # Without the velocities it drives on into them: a contact while it moves, 0.3 m deep or more.
    assert blind.person_contacts_moving >= 1 and blind.min_people_clearance < -0.3
