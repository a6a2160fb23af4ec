"""An adversarial event stream for tagloc.Localizer (issue 16, part 2), with hypothesis.

Random interleavings of odometry, scans, marker fixes, camera images and commands, with
duplicated, out-of-order and jumping stamps, broken scans, unknown marker ids, degenerate
marker transforms, bad covariances and maps swapped mid-run. After every event:

- the weights are finite, >= 0 and sum to 1; the particles are finite, yaw in [-pi, pi);
- the estimate (pose and covariance) and map->odom are finite;
- every rejected input is counted in ``status()`` (each scan is a laser scan or a drop, each
  frame with a fix has a fate, each raised tagloc error is counted as ``<stream>_invalid``);
- the only exceptions are tagloc's InputError / ConfigError / FormatError, and only for the
  plainly malformed calls that :func:`allowed_error` names; a call that raises changes nothing;
- a state saved with its particles loads back bit-identical.

Case counts: ``TAGLOC_FUZZ_EXAMPLES`` streams of 10 to 80 events (60 in the suite;
``benchmarks/localizer_events.py`` runs 2000 and prints the tables of
docs/reliability.md). Derandomized: the suite runs the same streams every time.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tagloc.errors import ConfigError, FormatError, InputError  # noqa: E402
from tagloc.filters import AmclConfig  # noqa: E402
from tagloc.geometry import invert, transform_from_se2, transform_from_xyzrpy  # noqa: E402
from tagloc.localizer import FATES, LaserSpec, Localizer, LocalizerConfig  # noqa: E402
from tagloc.maps import OccupancyGrid, raycast  # noqa: E402
from tagloc.markers.camera import camera_preset  # noqa: E402
from tagloc.markers.database import Marker, MarkerDatabase  # noqa: E402
from tagloc.markers.dictionaries import DEFAULT_DICTIONARY, get_dictionary  # noqa: E402

EXAMPLES = int(os.environ.get("TAGLOC_FUZZ_EXAMPLES", "60"))
BEAMS = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 61)
RANGE_MAX = 6.0
CAMERA_IN_BASE = (0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
CAMERA = camera_preset("d435i_480")
TAGLOC_ERRORS = (InputError, ConfigError, FormatError)


def _room(res=0.1, origin=(-1.0, -1.0, 0.0), shape=(40, 80)):
    """An 8 m x 4 m room (at 0.1 m cells) with one box."""
    data = np.full(shape, 100, np.int8)
    data[1:-1, 1:-1] = 0
    h, w = shape
    data[h // 2:h // 2 + h // 8, w // 2:w // 2 + w // 10] = 100
    return OccupancyGrid(data, res, origin)


GRID = _room()
MAPS = {
    "same": _room(),
    "finer": _room(0.05, shape=(80, 160)),
    "shifted": _room(origin=(-3.0, 0.5, 0.0)),
    "rotated": _room(origin=(0.0, 0.0, 0.7)),
    "tiny": OccupancyGrid(np.array([[100, 100, 100], [100, 0, 100], [100, 100, 100]], np.int8), 0.5),
}
NO_FREE = OccupancyGrid(np.full((5, 5), 100, np.int8), 0.1)
DB = MarkerDatabase([Marker(i, float(i) - 0.5, 1.0, 2.5) for i in range(7)], source="fuzz markers")

CONFIGS = {
    "likelihood_field+fuse": {},
    "prob+beamskip+inject": dict(amcl=dict(laser_model_type="likelihood_field_prob", do_beamskip=True),
                                 policy="fuse+inject"),
    "beam+reset": dict(amcl=dict(laser_model_type="beam", resample_interval=1), policy="reset"),
    "kld+request": dict(amcl=dict(min_particles=20, max_particles=400, update_min_d=0.0, update_min_a=0.0),
                        trigger="request"),
}


def make_localizer(name: str, seed: int) -> Localizer:
    spec = CONFIGS[name]
    amcl = dict(max_particles=300, min_particles=100, laser_max_beams=20, initial_pose_x=2.0, initial_pose_y=1.0)
    amcl.update(spec.get("amcl", {}))
    cfg = LocalizerConfig(amcl=AmclConfig(**amcl))
    corrector = {}
    if "trigger" in spec:
        corrector["trigger"] = spec["trigger"]
    if "policy" in spec:
        corrector["policy"] = dataclasses.replace(cfg.corrector.policy, policy=spec["policy"])
    cfg = dataclasses.replace(cfg, corrector=dataclasses.replace(cfg.corrector, **corrector))
    return Localizer(cfg, GRID, LaserSpec(BEAMS, 0.05, RANGE_MAX), markers=DB, camera=CAMERA,
                     camera_in_base=CAMERA_IN_BASE, rng=np.random.default_rng(seed))


# -- the events ------------------------------------------------------------------------------
STAMPS = ("next", "next", "next", "dup", "back", "jump_fwd", "jump_back", "far_future", "tiny_step")
stamps = st.sampled_from(STAMPS)
MOVES = ("still", "forward", "turn", "slip", "reverse", "teleport")
SCANS = ("true", "true", "nan", "inf", "max", "zero", "negative", "mixed", "huge", "short", "long", "empty",
         "2d", "text", "none")
FIXES = ("exact", "exact", "unknown_id", "negative_id", "identity", "zeros", "scaled", "far", "distant", "high",
         "behind", "nan", "wrong_shape", "empty", "not_pairs", "two_markers")
POSES = ("near", "nan", "short", "far", "enormous", "text")
COVS = ("diag", "zero", "nan", "inf", "negative", "asymmetric", "huge", "enormous", "wrong_shape", "rank1")
POSE_STAMPS = ("none", "now", "old", "future")
IMAGES = ("blank", "noise", "marker", "marker", "unknown_marker", "tiny", "wrong_size", "colour", "float", "empty")
STATES = ("particles", "pose", "garbage", "wrong_format", "too_many")

ticks = st.tuples(st.just("tick"), st.sampled_from(("forward", "forward", "turn", "still")), st.booleans())
events = st.one_of(
    ticks, ticks, ticks, ticks, ticks, ticks,
    st.tuples(st.just("odom"), stamps, st.sampled_from(MOVES), st.booleans()),
    st.tuples(st.just("scan"), stamps, st.sampled_from(SCANS), st.sampled_from(("history", "given", "given_nan"))),
    st.tuples(st.just("fix"), stamps, st.sampled_from(FIXES)),
    st.tuples(st.just("image"), stamps, st.sampled_from(IMAGES), st.integers(0, 2**16)),
    st.tuples(st.just("set_pose"), st.sampled_from(POSES), st.sampled_from(COVS), st.sampled_from(POSE_STAMPS)),
    st.tuples(st.just("command"), st.sampled_from(("global", "global", "nomotion", "navigation", "waypoint",
                                                   "request"))),
    st.tuples(st.just("set_map"), st.sampled_from((*MAPS, "no_free"))),
    st.tuples(st.just("state"), st.sampled_from(STATES)),
)


class Stream:
    """Drives one Localizer with events and checks the invariants after each."""

    def __init__(self, loc: Localizer, tmp_path, seed: int):
        self.loc = loc
        self.tmp = tmp_path
        self.rng = np.random.default_rng(seed)
        self.clock = 0.0
        self.truth = np.array([2.0, 1.0, 0.0])  # base_link in map
        self.odom = np.zeros(3)  # base_link in odom
        self.scans = 0
        self.frames = 0
        self.raised = 0
        self.log: list = []

    def stamp(self, kind: str) -> float:
        if kind == "next":
            self.clock += 0.05
        elif kind == "tiny_step":
            self.clock += 1e-9
        elif kind == "jump_fwd":
            self.clock += 30.0
        elif kind == "jump_back":
            self.clock -= 30.0
        elif kind == "back":
            return self.clock - 0.3
        elif kind == "far_future":
            return self.clock + 1e6
        return self.clock

    def move(self, kind: str) -> None:
        step = {"still": (0, 0, 0), "forward": (0.12, 0, 0), "turn": (0.02, 0, 0.4), "reverse": (-0.1, 0, -0.1),
                "slip": (0.5, 0.1, 0)}[kind]
        if kind != "slip":
            cand = _compose(self.truth, step)
            row, col = GRID.world_to_cell(cand[:2])
            if GRID.in_bounds(row, col) and GRID.free[row, col]:
                self.truth = cand
        self.odom = _compose(self.odom, step)

    # -- one method per event (allowed_error says which may raise) -------------------------------
    def tick_event(self, move, with_fix):
        """A well-formed step: odometry, a true scan and maybe a true fix, all at the next stamp."""
        self.move(move)
        self.clock += 0.05
        self.loc.on_odom(self.clock, self.odom)
        self.scan_event("dup", "true", "history")
        if with_fix:
            self.fix_event("dup", "exact")

    def odom_event(self, stamp_kind, move, bad):
        if move == "teleport":  # one glitch reading, not kept
            self.loc.on_odom(self.stamp(stamp_kind), [1e200, -1e200, 3.0])
            return
        self.move(move)
        self.loc.on_odom(self.stamp(stamp_kind), [math.nan, 0, 0] if bad else self.odom)

    def scan_event(self, stamp_kind, kind, odom_kind):
        ranges = _ranges(kind, self.truth, self.rng)
        odom = {"history": None, "given": self.odom, "given_nan": [0.0, math.inf, 0.0]}[odom_kind]
        self.scans += 1
        self.loc.on_scan(self.stamp(stamp_kind), ranges, base_in_odom=odom)

    def fix_event(self, stamp_kind, kind):
        poses = _fix_poses(kind, self.truth)
        out = self.loc.on_fix(self.stamp(stamp_kind), poses)
        if out is not None:
            self.frames += 1
            assert out.fate in FATES

    def image_event(self, stamp_kind, kind, seed):
        image = _image(kind, np.random.default_rng(seed))
        before = self.loc.status().frames
        out = self.loc.on_image(self.stamp(stamp_kind), image)
        assert self.loc.status().frames == before + 1
        self.frames += out is not None

    def set_pose_event(self, pose_kind, cov_kind, stamp_kind):
        pose = {"near": self.truth + [0.1, -0.1, 0.05], "nan": [math.nan, 0, 0], "short": [1.0, 2.0],
                "far": [1e6, -1e6, 40.0], "enormous": [1e200, 1e200, 1e200],
                "text": "pose"}[pose_kind]
        cov = _cov(cov_kind)
        stamp = {"none": None, "now": self.clock, "old": self.clock - 100.0, "future": self.clock + 100.0}[stamp_kind]
        self.loc.set_pose(pose, cov, stamp)

    def command_event(self, kind):
        {"global": self.loc.global_localization, "nomotion": self.loc.request_nomotion_update,
         "navigation": self.loc.on_navigation_start, "waypoint": self.loc.on_waypoint,
         "request": self.loc.request_correction}[kind]()

    def set_map_event(self, name):
        self.loc.set_map(NO_FREE if name == "no_free" else MAPS[name])

    def state_event(self, kind):
        path = self.tmp / "state.json"
        if kind in ("particles", "pose"):
            self.loc.save_state(path, particles=kind == "particles")
            before = self.loc.particles.copy()
            self.loc.load_state(path)
            if kind == "particles":
                np.testing.assert_array_equal(self.loc.particles, before)
            return
        if kind == "garbage":
            path.write_bytes(b"\x00\xff{")
        elif kind == "wrong_format":
            path.write_text('{"format": "tagloc-localizer-state", "pose": [0, 0, "a"], "cov": 1}')
        else:
            n = self.loc.config.amcl.max_particles + 1
            path.write_text('{"format": "tagloc-localizer-state", "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],'
                            f'[0,0,1]], "particles": {[[2.0, 1.0, 0.0]] * n}, "weights": {[1.0] * n}}}')
        self.loc.load_state(path)

    def run(self, event) -> None:
        kind, *args = event
        before = _snapshot(self.loc)
        try:
            getattr(self, f"{kind}_event")(*args)
        except TAGLOC_ERRORS as exc:
            assert allowed_error(event), f"{event} raised {type(exc).__name__}: {exc}"
            assert str(exc) and "\n" not in str(exc)
            self.raised += 1
            after = _snapshot(self.loc)
            np.testing.assert_array_equal(after[0], before[0], err_msg=f"{event} raised but changed the particles")
            np.testing.assert_array_equal(after[1], before[1], err_msg=f"{event} raised but changed the weights")
        self.check(event)

    def check(self, event) -> None:
        loc = self.loc
        w, p = loc.weights, loc.particles
        assert len(w) == len(p) >= 1, event
        assert np.isfinite(w).all() and (w >= 0).all(), event
        assert abs(w.sum() - 1.0) < 1e-9, (event, w.sum())
        assert np.isfinite(p).all(), event
        assert ((p[:, 2] >= -math.pi) & (p[:, 2] < math.pi)).all(), event
        est = loc.estimate()
        assert np.isfinite(est.pose).all() and np.isfinite(est.cov).all(), event
        assert np.isfinite(loc.odom_in_map()).all() and np.isfinite(loc.base_in_map()).all(), event
        status = loc.status()
        scan_drops = sum(v for k, v in status.drops.items() if k.startswith("scan_"))
        assert status.laser_scans + scan_drops == self.scans, (event, status)
        assert status.laser_updates <= status.laser_scans
        assert sum(status.fixes.values()) == self.frames, (event, status)
        assert set(status.fixes) <= set(FATES)
        assert sum(v for k, v in status.drops.items() if k.endswith("_invalid")) == self.raised, (event, status)


def allowed_error(event) -> bool:
    """Whether ``event`` is a plainly malformed call (a tagloc error is then the right answer)."""
    kind, *args = event
    if kind == "odom":  # a teleport to 1e200 m leaves MAX_COORD
        return args[2] or args[1] == "teleport"
    if kind == "scan":
        return args[1] in ("short", "long", "empty", "2d", "text", "none") or args[2] == "given_nan"
    if kind == "fix":
        return args[1] in ("nan", "wrong_shape", "not_pairs", "scaled", "zeros", "high")
    if kind == "image":
        return args[1] in ("tiny", "wrong_size", "float", "empty")
    if kind == "set_pose":  # a stamp may lie outside the odometry (the clock jumps)
        bad_cov = ("nan", "inf", "negative", "asymmetric", "enormous", "wrong_shape")
        return args[0] in ("nan", "short", "text", "enormous") or args[1] in bad_cov or args[2] != "none"
    if kind == "set_map":
        return args[0] == "no_free"
    if kind == "state":
        return args[0] in ("garbage", "wrong_format", "too_many")
    return False


# -- input makers ----------------------------------------------------------------------------------
def _compose(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1],
                     (a[2] + b[2] + math.pi) % (2 * math.pi) - math.pi])


def _ranges(kind, truth, rng):
    b = BEAMS.size
    true = raycast(GRID, truth[0], truth[1], truth[2] + BEAMS, RANGE_MAX)
    table = {
        "true": true, "nan": np.full(b, np.nan), "inf": np.full(b, np.inf),
        "max": np.full(b, RANGE_MAX), "zero": np.zeros(b), "negative": -true,
        "huge": np.full(b, 1e300),
        "mixed": np.where(rng.random(b) < 0.5, true, rng.choice([np.nan, np.inf, -np.inf, 0.0, 1e9], b)),
        "short": true[:-1], "long": np.append(true, 1.0), "empty": np.zeros(0),
        "2d": true[:, None], "text": "ranges", "none": None,
    }
    return table[kind]


def _seen(marker_id, base_in_map):
    camera_in_map = transform_from_se2(base_in_map) @ transform_from_xyzrpy(*CAMERA_IN_BASE)
    return invert(camera_in_map) @ DB.get(marker_id).marker_in_map()


def _fix_poses(kind, truth):
    near = int(np.clip(round(truth[0] + 0.5), 0, 6))
    exact = _seen(near, truth)
    if kind == "exact":
        return [(near, exact)]
    if kind == "two_markers":
        other = int(np.clip(near + 1, 0, 6))
        return [(near, exact), (other, _seen(other, truth))]
    scaled = exact.copy()
    scaled[:3, :3] *= 1e6
    far = exact.copy()
    far[:3, 3] *= 1e199  # along the same line of sight: the norm overflows
    distant = exact.copy()
    distant[:3, 3] *= 1e100  # rigid, passes the viewing-angle gate, puts the robot off the map
    behind = exact.copy()
    behind[2, 3] = -behind[2, 3]
    table = {
        "unknown_id": [(999, exact)], "negative_id": [(-3, exact)], "identity": [(near, np.eye(4))],
        "zeros": [(near, np.zeros((4, 4)))], "scaled": [(near, scaled)], "far": [(near, far)],
        "distant": [(near, distant)], "high": [(near, exact * [1, 1, 1, 1e3])], "behind": [(near, behind)],
        "nan": [(near, np.full((4, 4), np.nan))], "wrong_shape": [(near, np.eye(3))],
        "empty": [], "not_pairs": [(near,)],
    }
    return table[kind]


def _marker_image(marker_id, rng):
    img = np.full((CAMERA.height, CAMERA.width), 255, np.uint8)
    tag = cv2.aruco.generateImageMarker(get_dictionary(DEFAULT_DICTIONARY), marker_id, 80)
    tag = cv2.copyMakeBorder(tag, 20, 20, 20, 20, cv2.BORDER_CONSTANT, value=255)
    side = rng.uniform(40, 300)
    x0, y0 = rng.uniform(0, CAMERA.width - side), rng.uniform(0, CAMERA.height - side)
    src = np.float32([[0, 0], [120, 0], [120, 120], [0, 120]])
    dst = np.float32([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])
    dst += rng.normal(0, side * 0.08, (4, 2)).astype(np.float32)
    h = cv2.getPerspectiveTransform(src, dst)
    warped = cv2.warpPerspective(tag, h, (CAMERA.width, CAMERA.height), borderValue=255)
    return np.minimum(img, warped)


def _image(kind, rng):
    h, w = CAMERA.height, CAMERA.width
    table = {
        "blank": lambda: np.zeros((h, w), np.uint8),
        "noise": lambda: rng.integers(0, 256, (h, w), dtype=np.uint8),
        "marker": lambda: _marker_image(int(rng.integers(0, 7)), rng),
        "unknown_marker": lambda: _marker_image(40, rng),
        "colour": lambda: np.repeat(_marker_image(2, rng)[:, :, None], 3, axis=2),
        "tiny": lambda: np.zeros((4, 4), np.uint8),
        "wrong_size": lambda: np.zeros((h // 2, w), np.uint8),
        "float": lambda: np.full((h, w), np.nan),
        "empty": lambda: np.zeros((0, 0), np.uint8),
    }
    return table[kind]()


def _cov(kind):
    return {
        "diag": np.diag([0.04, 0.04, 0.01]), "zero": np.zeros((3, 3)), "nan": np.full((3, 3), np.nan),
        "inf": np.diag([np.inf, 1.0, 1.0]), "negative": np.diag([0.04, -0.04, 0.01]),
        "asymmetric": np.array([[0.04, 0.03, 0], [0.0, 0.04, 0], [0, 0, 0.01]]), "huge": np.eye(3) * 1e12,
        "enormous": np.eye(3) * 1e300,
        "wrong_shape": np.eye(2), "rank1": np.outer([0.2, 0.1, 0.05], [0.2, 0.1, 0.05]),
    }[kind]


def _snapshot(loc):
    return loc.particles.copy(), loc.weights.copy()


@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(config=st.sampled_from(sorted(CONFIGS)), seed=st.integers(0, 2**16),
       stream=st.lists(events, min_size=10, max_size=80))
def test_event_stream_keeps_the_invariants(tmp_path, config, seed, stream):
    loc = make_localizer(config, seed)
    runner = Stream(loc, tmp_path, seed)
    for event in stream:
        runner.run(event)
    if STATS:
        _add_stats(runner, config, stream)


STATS = os.environ.get("TAGLOC_FUZZ_STATS")


def _add_stats(runner, config, stream) -> None:
    """Tally what the streams exercised into the JSON file $TAGLOC_FUZZ_STATS (benchmarks/localizer_events.py)."""
    path = Path(STATS)
    tally = json.loads(path.read_text()) if path.exists() else {}
    status = runner.loc.status()
    rows = [("streams", config), *((f"event:{e[0]}", str(e[1:])) for e in stream),
            *(("fate", k) for k, v in status.fixes.items() for _ in range(v)),
            *(("drop", k) for k, v in status.drops.items() for _ in range(v))]
    for group, key in rows:
        tally.setdefault(group, {}).setdefault(key, 0)
        tally[group][key] += 1
    tally.setdefault("checks", {"events": 0})["events"] += len(stream)
    path.write_text(json.dumps(tally))
