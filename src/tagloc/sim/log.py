"""Simulation run logs: one directory per run, written atomically and byte-for-byte deterministic.

Layout (documented in ``docs/sim.md``)::

    meta.json          world, route, seed, every config, outcome (sorted keys, no dates or paths)
    ground_truth.npz   stamp (N,), base_in_map (N, 3), twist (N, 2)
    odom.npz           stamp (N,), base_in_odom (N, 3), twist (N, 2)
    scans.npz          stamp (K,), ranges (K, B) float32 (inf: no return), base_in_odom (K, 3),
                       base_in_map (K, 3), angle_min, angle_increment, range_min, range_max,
                       laser_in_base (3,)
    waypoints.npz      stamp (W,), index (W,), node_id (W,), base_in_map (W, 3)
    people.npz         stamp (N,), circles (N, C, 3): x, y, radius
    camera.npz         stamp (F,), base_in_odom (F, 3), base_in_map (F, 3) — only with a camera
    camera/000000.png  one 8-bit grayscale PNG per frame, numbered as in camera.npz

The run is written into a hidden temporary directory beside ``out`` and renamed at the end,
so a failure never leaves a half-written log. The ``.npz`` members carry a fixed date, so the
same seed gives identical bytes.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tagloc.config import load_config
from tagloc.errors import ConfigError, FormatError
from tagloc.sim.lidar import LIDAR_PRESETS, LidarConfig, lidar_preset
from tagloc.sim.people import PeopleConfig
from tagloc.sim.robot import ROBOT_PRESETS, RobotConfig, robot_preset
from tagloc.sim.simulation import (
    CameraFrame,
    GroundTruth,
    Odometry,
    Scan,
    SimConfig,
    Simulation,
    WaypointReached,
)
from tagloc.sim.world import World, load_world

FORMAT = "tagloc-sim-run"
VERSION = 1
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def save_npz(path: Path, **arrays) -> None:
    """Like ``numpy.savez_compressed`` but with fixed member dates, so equal arrays give equal bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue(), compresslevel=6)


def _plain(value):
    """Configs and numpy values as JSON-friendly data."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


@dataclass(frozen=True)
class RunSummary:
    """What a run did: duration [s], whether it reached the goal, clearance [m], message counts."""

    out: Path
    duration: float
    goal_reached: bool
    min_clearance: float
    collision_ticks: int
    counts: dict
    camera_rendered: bool


def record_run(sim: Simulation, out: str | Path, meta: dict, force: bool = False, progress: bool = False,
               observer=None) -> RunSummary:
    """Run ``sim`` to the end and write its log to the directory ``out`` (see module doc).

    ``meta`` is stored in ``meta.json`` together with the outcome. An existing ``out`` is an
    error unless ``force``; it is replaced only once the new run is complete. ``observer(sim, event)``,
    when given, sees every simulator event as it happens (``tagloc simulate``'s run.mcap and live view).
    """
    out = Path(out)
    if out.exists() and not force:
        raise ConfigError(f"{out} exists; pass --force (force=True) to overwrite it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        tmp.chmod(0o755)
        summary = _record(sim, tmp, meta, progress, observer)
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dataclasses.replace(summary, out=out)


# Columns of each log file: name -> (dtype, shape of one row).
_COLUMNS = {
    "ground_truth": {"stamp": (np.float64, ()), "base_in_map": (np.float64, (3,)), "twist": (np.float64, (2,))},
    "odom": {"stamp": (np.float64, ()), "base_in_odom": (np.float64, (3,)), "twist": (np.float64, (2,))},
    "waypoints": {
        "stamp": (np.float64, ()),
        "index": (np.int64, ()),
        "node_id": (np.int64, ()),
        "base_in_map": (np.float64, (3,)),
    },
    "scans": {"stamp": (np.float64, ()), "base_in_odom": (np.float64, (3,)), "base_in_map": (np.float64, (3,))},
    "camera": {"stamp": (np.float64, ()), "base_in_odom": (np.float64, (3,)), "base_in_map": (np.float64, (3,))},
}


def _record(sim: Simulation, tmp: Path, meta: dict, progress: bool, observer=None) -> RunSummary:
    import cv2
    from tqdm import tqdm

    rows = {name: {key: [] for key in cols} for name, cols in _COLUMNS.items()}
    ranges, people = [], []
    graph = sim.world.waypoints
    estimate = graph.path_length(sim.route) / (0.7 * sim.follower.config.max_vel_x) + 2.0 * len(sim.route)
    bar = tqdm(total=round(estimate), unit="sim s", disable=not progress, file=sys.stderr, leave=False)
    shown = 0
    cam_dir = tmp / "camera"

    def add(name: str, ev) -> None:
        for key, column in rows[name].items():
            column.append(getattr(ev, key))

    for ev in sim.run():
        if observer is not None:
            observer(sim, ev)
        if isinstance(ev, GroundTruth):
            add("ground_truth", ev)
            people.append(sim.people.circles())
            if int(ev.stamp) > shown:
                bar.update(int(ev.stamp) - shown)
                shown = int(ev.stamp)
        elif isinstance(ev, Odometry):
            add("odom", ev)
        elif isinstance(ev, Scan):
            add("scans", ev)
            ranges.append(ev.ranges)
        elif isinstance(ev, CameraFrame):
            cam_dir.mkdir(exist_ok=True)
            ok, png = cv2.imencode(".png", ev.image, [cv2.IMWRITE_PNG_COMPRESSION, 3])
            if not ok:
                raise FormatError(f"camera frame {len(rows['camera']['stamp'])} could not be encoded as PNG")
            (cam_dir / f"{len(rows['camera']['stamp']):06d}.png").write_bytes(png.tobytes())
            add("camera", ev)
        elif isinstance(ev, WaypointReached):
            add("waypoints", ev)
    bar.close()

    arrays = {
        name: {key: np.array(rows[name][key], dtype).reshape(-1, *shape) for key, (dtype, shape) in cols.items()}
        for name, cols in _COLUMNS.items()
    }
    counts = {name: len(rows[name]["stamp"]) for name in _COLUMNS}
    for name in ("ground_truth", "odom", "waypoints"):
        save_npz(tmp / f"{name}.npz", **arrays[name])
    stamps = arrays["ground_truth"]["stamp"]
    save_npz(tmp / "people.npz", stamp=stamps, circles=np.array(people).reshape(len(stamps), -1, 3))
    if sim.lidar is not None:
        lidar = sim.lidar.config
        save_npz(
            tmp / "scans.npz",
            **arrays["scans"],
            ranges=np.array(ranges, np.float32).reshape(counts["scans"], lidar.num_beams),
            angle_min=np.float64(lidar.angle_min),
            angle_increment=np.float64(lidar.angle_increment),
            range_min=np.float64(lidar.range_min),
            range_max=np.float64(lidar.range_max),
            laser_in_base=lidar.laser_in_base,
        )
    if counts["camera"]:
        save_npz(tmp / "camera.npz", **arrays["camera"])
    outcome = {
        "duration": sim.time,
        "goal_reached": sim.goal_reached,
        "min_clearance": sim.min_clearance,
        "min_people_clearance": sim.min_people_clearance,
        "collision_ticks": sim.collision_ticks,
        "counts": counts,
    }
    full = {"format": FORMAT, "version": VERSION, **meta, "outcome": outcome}
    (tmp / "meta.json").write_text(json.dumps(_plain(full), indent=2, sort_keys=True) + "\n")
    return RunSummary(
        out=tmp,
        duration=sim.time,
        goal_reached=sim.goal_reached,
        min_clearance=sim.min_clearance,
        collision_ticks=sim.collision_ticks,
        counts=counts,
        camera_rendered=bool(counts["camera"]),
    )


def _preset_or_file(spec, cls, preset):
    """A config from a preset name, a YAML file of its keys (``*.yaml``/``*.yml``), or the config itself."""
    if isinstance(spec, str) and spec.endswith((".yaml", ".yml")):
        return load_config(cls, spec)
    return preset(spec) if isinstance(spec, str) else spec


def simulate(
    out: str | Path,
    world: str | World = "cedri",
    route: str = "1",
    seed: int = 0,
    robot: str | RobotConfig = "magni",
    lidar: str | LidarConfig | None = "ust10lx",
    camera=None,
    people: PeopleConfig | None = None,
    see_through_glass: bool = False,
    sim_config: SimConfig | None = None,
    force: bool = False,
    progress: bool = False,
    observer=None,
) -> RunSummary:
    """Simulate one run and write its log to ``out`` (the ``tagloc simulate`` command).

    Parameters
    ----------
    out : path
        Run directory to create.
    world : str or World
        Built-in world name or world YAML path.
    route : str
        A named route of the world's waypoint graph (``1``, ``2``, ``3``), ``mapping`` (drive
        every corridor) or ``START:GOAL`` node ids.
    seed : int
    robot, lidar : str or config
        Presets by name (``magni``/``cheap``; ``ust10lx``/``rplidar_a1``), YAML files of config keys
        (``*.yaml``), or configs; lidar None: no scans.
    camera : CeilingCameraConfig or None
        None: no camera frames (``meta.json`` says so).
    people : PeopleConfig, optional
    see_through_glass : bool
        Let the LiDAR's beams pass glass door panes.
    sim_config : SimConfig, optional
    force : bool
        Replace an existing ``out``.
    progress : bool
        Show a progress bar on stderr.
    observer : callable, optional
        Called with the Simulation and each of its events as it happens (:func:`record_run`).
    """
    out = Path(out)
    if out.exists() and not force:
        raise ConfigError(f"{out} exists; pass --force (force=True) to overwrite it")
    world_obj = load_world(world) if not isinstance(world, World) else world
    if world_obj.waypoints is None:
        raise ConfigError(f"world {world_obj.name!r} has no waypoint graph, so it has no routes")
    nodes = world_obj.waypoints.route(route)
    robot_cfg = _preset_or_file(robot, RobotConfig, robot_preset)
    lidar_cfg = _preset_or_file(lidar, LidarConfig, lidar_preset)
    if lidar_cfg is not None and see_through_glass:
        lidar_cfg = dataclasses.replace(lidar_cfg, see_through_glass=True)
    people = people or PeopleConfig()
    sim_config = sim_config or SimConfig()
    sim = Simulation(world_obj, nodes, robot_cfg, lidar_cfg, camera, people, seed, sim_config)
    meta = {
        "world": world_obj.name,
        "route": str(route),
        "route_nodes": nodes,
        "seed": int(seed),
        "start_pose": sim.base_in_map,
        "robot_preset": robot if isinstance(robot, str) and robot in ROBOT_PRESETS else None,
        "robot": robot_cfg,
        "lidar_preset": lidar if isinstance(lidar, str) and lidar in LIDAR_PRESETS else None,
        "lidar": lidar_cfg,
        "camera": camera,
        "camera_rendered": camera is not None,
        "camera_note": None if camera is not None else "camera frames were not rendered (no camera configured)",
        "people": people,
        "sim": sim_config,
        "follower": sim.follower.config,
        "markers": world_obj.marker_table(),
        "marker_dictionary": world_obj.marker_dictionary,
    }
    return record_run(sim, out, meta, force=force, progress=progress, observer=observer)


@dataclass(frozen=True)
class RunLog:
    """A run directory read back: ``meta`` and one dict of arrays per ``.npz`` (see module doc).

    ``scans`` and ``camera`` are None when the run had no LiDAR or no camera.
    """

    path: Path
    meta: dict
    ground_truth: dict
    odom: dict
    waypoints: dict
    people: dict
    scans: dict | None
    camera: dict | None

    def camera_frame(self, k: int) -> np.ndarray:
        """Camera frame ``k`` (H, W) uint8."""
        import cv2

        path = self.path / "camera" / f"{k:06d}.png"
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise FormatError(f"{path}: missing or not a PNG image")
        return image


def load_run(path: str | Path) -> RunLog:
    """Read a run directory written by :func:`record_run`."""
    path = Path(path)
    meta_path = path / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except OSError as exc:
        raise FormatError(f"{meta_path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"{meta_path}: not valid JSON: {exc}") from None
    if meta.get("format") != FORMAT:
        raise FormatError(f"{meta_path}: not a {FORMAT} log (format={meta.get('format')!r})")

    def arrays(name: str, required: bool = True):
        file = path / name
        if not file.exists():
            if required:
                raise FormatError(f"{file}: missing from the run directory")
            return None
        try:
            with np.load(file, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise FormatError(f"{file}: not a readable .npz: {exc}") from None

    camera = arrays("camera.npz", required=False)
    return RunLog(
        path=path,
        meta=meta,
        ground_truth=arrays("ground_truth.npz"),
        odom=arrays("odom.npz"),
        waypoints=arrays("waypoints.npz"),
        people=arrays("people.npz"),
        scans=arrays("scans.npz", required=False),
        camera=camera,
    )
