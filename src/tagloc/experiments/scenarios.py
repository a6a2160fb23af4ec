"""Scenarios of the dissertation (chapter 6) and our extensions.

=========  ======================================================================
S1         tracking, AMCL only (initial pose known)
S2         tracking, AMCL + markers, the dissertation's policy: ``reset`` at navigation
           start and at each waypoint with a marker in view, closest marker
S3         global localization, AMCL only
S4         global localization, AMCL + markers, same policy as S2
S2+, S4+   as S2 / S4 with our policy: ``fuse+inject`` on every camera frame, all
           markers in view fused, gated
E1         people walking in the hallways (S2+ setup); E1-amcl is its AMCL-only twin
E2         the kidnapped robot: teleported 3 m back along its heading mid-route
E3         one misplaced marker: marker 7's database entry off by 0.3 m and 10°
E4         bad lighting and camera noise
E5         a cheap LiDAR (RPLiDAR A1) and cheap odometry
F1, F2     the fault matrix (:mod:`tagloc.experiments.faults`; the route out and back
           twice, the fault 10 s in): LiDAR dropout of 2 s, of 10 s
F3         camera dropout of 30 s
F4         wheel slip: the odometry jumps 0.5 m forward
F5         wheel slip: odometry scale +20 % for 5 s
F6         clock jump: every stamp from then on is 100 s earlier (a clock reset)
F7         a marker removed: the one nearest the route's middle is not rendered
F8         lights off: no frames within 4 m of the route's middle
F9         furniture moved after mapping: the cabinet nearest the route 1 m along its
           long side from where the map has it
=========  ======================================================================

Every ``E<k>`` and ``F<k>`` has an AMCL-only twin (``E<k>-amcl``, ``F<k>-amcl``) with the same
world, sensors, faults and seed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from tagloc.errors import ConfigError
from tagloc.experiments.faults import FAULT_KINDS, LOOPS


@dataclass(frozen=True)
class Scenario:
    """What one scenario changes.

    Parameters
    ----------
    name : str
    init : str
        ``tracking`` (initial pose known) or ``global`` (uniform over free space).
    policy : str or None
        Marker correction policy (``reset``, ``fuse+inject``), None for AMCL only.
    trigger : str
        ``start+waypoint`` or ``always``.
    combine : str
        ``closest`` (the dissertation's) or ``fused``.
    gated : bool
        Gate marker fixes (viewing angle, reprojection error, edge margin).
    people : int
        Pedestrians in the hallways.
    kidnap : bool
        Teleport the robot mid-route.
    misplaced_marker : int or None
        Id of a marker whose database entry is wrong by 0.3 m and 10°.
    camera_realism : str
        ``clean`` or ``bad`` (noise, blur, vignetting, uneven lighting, exposure changes).
    lidar, robot : str
        Sensor presets of :mod:`tagloc.sim`.
    fault : str or None
        A fault of :data:`tagloc.experiments.faults.FAULT_KINDS`, injected
        :data:`~tagloc.experiments.faults.FAULT_AT` seconds into the run.
    fault_s : float
        The fault's duration [s] (dropouts, odometry scale).
    loops : int
        Drive the route out and back this many times after the first pass (0: once).
    """

    name: str
    init: str = "tracking"
    policy: str | None = None
    trigger: str = "always"
    combine: str = "fused"
    gated: bool = True
    people: int = 0
    kidnap: bool = False
    misplaced_marker: int | None = None
    camera_realism: str = "clean"
    lidar: str = "ust10lx"
    robot: str = "magni"
    fault: str | None = None
    fault_s: float = 0.0
    loops: int = 0

    def __post_init__(self):
        if self.fault is not None and self.fault not in FAULT_KINDS:
            raise ConfigError(f"scenario {self.name}: unknown fault {self.fault!r} (known: {', '.join(FAULT_KINDS)})")
        if not (self.fault_s >= 0 and self.loops >= 0):
            raise ConfigError(f"scenario {self.name}: fault_s={self.fault_s} and loops={self.loops} must be >= 0")

    @property
    def uses_markers(self) -> bool:
        return self.policy is not None


_DISSERTATION = dict(policy="reset", trigger="start+waypoint", combine="closest", gated=False)
_OURS = dict(policy="fuse+inject", trigger="always", combine="fused", gated=True)


#: The fault matrix F1, F2, ... in order: (fault, duration [s]).
FAULT_MATRIX = (
    ("lidar_dropout", 2.0), ("lidar_dropout", 10.0), ("camera_dropout", 30.0), ("odom_jump", 0.0),
    ("odom_scale", 5.0), ("clock_jump", 0.0), ("marker_removed", 0.0), ("lights_off", 0.0),
    ("furniture_moved", 0.0),
)


def _with_twin(name: str, **changes) -> list[Scenario]:
    ours = Scenario(name, **_OURS, **changes)
    return [ours, dataclasses.replace(ours, name=f"{name}-amcl", policy=None)]


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("S1"),
        Scenario("S2", **_DISSERTATION),
        Scenario("S3", init="global"),
        Scenario("S4", init="global", **_DISSERTATION),
        Scenario("S2+", **_OURS),
        Scenario("S4+", init="global", **_OURS),
        *_with_twin("E1", people=8),
        *_with_twin("E2", kidnap=True),
        *_with_twin("E3", misplaced_marker=7),
        *_with_twin("E4", camera_realism="bad"),
        *_with_twin("E5", lidar="rplidar_a1", robot="cheap"),
        *(s for k, (fault, length) in enumerate(FAULT_MATRIX, 1)
          for s in _with_twin(f"F{k}", fault=fault, fault_s=length, loops=LOOPS)),
    ]
}

#: What ``tagloc demo`` runs.
DEMO_SCENARIOS = ("S1", "S2", "S3", "S4", "S2+", "S4+")
ROUTES = (1, 2, 3)


def parse_scenarios(text: str) -> list[Scenario]:
    """Scenarios from a comma-separated list of names; ConfigError naming an unknown one."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown or not names:
        raise ConfigError(
            f"unknown scenario {', '.join(unknown) or repr(text)} (known: {', '.join(SCENARIOS)})"
        )
    return [SCENARIOS[n] for n in dict.fromkeys(names)]


def parse_routes(text: str) -> list[int]:
    """Route numbers from a comma-separated list; ConfigError for an unknown one."""
    out = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if part not in {str(r) for r in ROUTES}:
            raise ConfigError(f"unknown route {part!r} (known: {', '.join(map(str, ROUTES))})")
        out.append(int(part))
    if not out:
        raise ConfigError("no route given")
    return list(dict.fromkeys(out))
