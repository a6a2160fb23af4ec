"""When to correct: triggers, and the corrector that ties trigger, policy and consistency check.

- ``start+waypoint`` (the dissertation's): a request at navigation start stays pending until a
  marker fix arrives; a request at a waypoint applies only to the frame right after it (a marker
  must be in view when the robot reaches the waypoint).
- ``always``: every camera frame with a fix.
- ``request``: on demand; a request stays pending until a fix arrives.

Every trigger works with every policy (:mod:`tagloc.correction.policies`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tagloc.correction.consistency import ConsistencyConfig, ConsistencyMonitor
from tagloc.correction.policies import PolicyConfig, PolicyResult, apply_policy

TRIGGERS = ("start+waypoint", "always", "request")


@dataclass(frozen=True)
class CorrectorConfig:
    """Trigger, policy and consistency-check parameters of :class:`MarkerCorrector`."""

    trigger: str = "always"
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)

    def __post_init__(self):
        if self.trigger not in TRIGGERS:
            raise ValueError(f"trigger={self.trigger!r} is not one of {', '.join(TRIGGERS)}")


@dataclass(frozen=True)
class CorrectionEvent:
    """Outcome of one frame: ``action`` is ``none`` (not triggered or no fix), ``suspect`` (the
    marker is flagged by the consistency check) or the policy's action; ``result`` is set when the
    policy ran."""

    action: str
    marker_ids: tuple[int, ...] = ()
    result: PolicyResult | None = None


class MarkerCorrector:
    """Applies marker fixes to a particle filter when the trigger allows.

    Parameters
    ----------
    config : CorrectorConfig
    rng : numpy.random.Generator
        For resampling and injection.
    """

    def __init__(self, config: CorrectorConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.monitor = ConsistencyMonitor(config.consistency)
        self._start_pending = False
        self._waypoint_pending = False
        self._request_pending = False
        self.applied = 0

    def on_navigation_start(self) -> None:
        """Navigation began (``start+waypoint``: correct with the first fix that arrives)."""
        self._start_pending = True

    def on_waypoint(self) -> None:
        """A waypoint was reached (``start+waypoint``: correct if the next frame has a fix)."""
        self._waypoint_pending = True

    def request(self) -> None:
        """Ask for a correction (``request``: with the next fix that arrives)."""
        self._request_pending = True

    def _triggered(self, has_fix: bool) -> bool:
        trigger = self.config.trigger
        if trigger == "always":
            return has_fix
        if trigger == "request":
            fire = has_fix and self._request_pending
            if fire:
                self._request_pending = False
            return fire
        fire = has_fix and (self._start_pending or self._waypoint_pending)
        self._waypoint_pending = False
        if fire:
            self._start_pending = False
        return fire

    def on_frame(self, filt, fix) -> CorrectionEvent:
        """Process one camera frame; ``fix`` is a :class:`~tagloc.markers.localize.MarkerFix` or None."""
        if fix is not None:
            ids = tuple(fix.marker_ids)
            est = filt.estimate()
            suspect = [i for i in ids if self.monitor.is_flagged(i)]
            if len(ids) == 1:
                self.monitor.check(ids[0], fix.base_in_map, fix.cov, est.pose, est.cov)
            if suspect:
                self._triggered(False)
                return CorrectionEvent("suspect", ids)
        if not self._triggered(fix is not None):
            return CorrectionEvent("none", () if fix is None else tuple(fix.marker_ids))
        result = apply_policy(filt, fix.base_in_map, fix.cov, self.config.policy, self.rng)
        self.applied += 1
        return CorrectionEvent(result.action, tuple(fix.marker_ids), result)
