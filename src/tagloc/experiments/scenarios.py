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
=========  ======================================================================

Every ``E<k>`` has an AMCL-only twin ``E<k>-amcl`` with the same world, sensors and seed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from tagloc.errors import ConfigError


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

    @property
    def uses_markers(self) -> bool:
        return self.policy is not None


_DISSERTATION = dict(policy="reset", trigger="start+waypoint", combine="closest", gated=False)
_OURS = dict(policy="fuse+inject", trigger="always", combine="fused", gated=True)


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
