"""Per-run and per-scenario error metrics (dissertation chapter 6).

Errors are the distance between the estimate and ground truth at each estimate instant.
In global scenarios the statistics start at the filter's first converged estimate (see
:func:`first_converged`); the stretch before it is reported separately.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

from tagloc.geometry import wrap_angle

#: An AMCL-only estimate counts as converged once the position std (sqrt of the largest
#: eigenvalue of its xy covariance) is below this [m] and the heading std below
#: CONVERGED_YAW_STD [rad].
CONVERGED_XY_STD = 0.25
CONVERGED_YAW_STD = math.radians(10.0)

#: The dissertation's simulated results, Tables 6.1 and 6.2: route -> (min, max, mean) [m],
#: AMCL then AMCL + markers.
DISSERTATION = {
    "tracking": {
        1: ((0.13, 0.64, 0.56), (0.00, 0.05, 0.01)),
        2: ((0.09, 0.34, 0.21), (0.00, 1.15, 0.11)),
        3: ((0.16, 0.75, 0.63), (0.01, 0.09, 0.02)),
    },
    "global": {
        1: ((0.24, 6.65, 0.51), (0.01, 0.06, 0.01)),
        2: ((0.12, 21.04, 5.15), (0.00, 1.17, 0.11)),
        3: ((0.53, 13.05, 0.67), (0.00, 0.08, 0.02)),
    },
}


def first_converged(covs: np.ndarray, fixes: np.ndarray | None = None) -> int | None:
    """Index of the first converged estimate, or None.

    Parameters
    ----------
    covs : ndarray, shape (K, 3, 3)
        Estimate covariances (x, y [m], yaw [rad]).
    fixes : ndarray of bool, shape (K,), optional
        True where an accepted marker fix was applied at or before that estimate; the
        first such estimate counts as converged whatever its covariance.
    """
    covs = np.asarray(covs, float)
    if covs.shape[0] == 0:
        return None
    xy_std = np.sqrt(np.maximum(np.linalg.eigvalsh(covs[:, :2, :2])[:, -1], 0.0))
    yaw_std = np.sqrt(np.maximum(covs[:, 2, 2], 0.0))
    ok = (xy_std < CONVERGED_XY_STD) & (yaw_std < CONVERGED_YAW_STD)
    if fixes is not None:
        ok |= np.asarray(fixes, bool)
    idx = np.flatnonzero(ok)
    return int(idx[0]) if idx.size else None


def error_stats(err: np.ndarray) -> dict:
    """min, max, mean, RMSE and 95th percentile [m] of position errors ``err`` (K,)."""
    err = np.asarray(err, float)
    if err.size == 0:
        return {k: None for k in ("err_min_m", "err_max_m", "err_mean_m", "err_rmse_m", "err_p95_m")}
    return {
        "err_min_m": float(err.min()),
        "err_max_m": float(err.max()),
        "err_mean_m": float(err.mean()),
        "err_rmse_m": float(np.sqrt(np.mean(err**2))),
        "err_p95_m": float(np.percentile(err, 95)),
    }


def run_metrics(
    t: np.ndarray,
    est: np.ndarray,
    gt: np.ndarray,
    start: int | None,
    distance: np.ndarray,
) -> dict:
    """Metrics of one run.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Estimate times [s].
    est, gt : ndarray, shape (K, 3)
        Estimated and true base_in_map at those times.
    start : int or None
        First index that counts (the first converged estimate); None = never converged.
    distance : ndarray, shape (K,)
        Ground-truth distance travelled at each estimate [m].
    """
    t = np.asarray(t, float)
    est = np.asarray(est, float)
    gt = np.asarray(gt, float)
    err = np.hypot(est[:, 0] - gt[:, 0], est[:, 1] - gt[:, 1])
    herr = np.abs(wrap_angle(est[:, 2] - gt[:, 2]))
    k0 = len(err) if start is None else start
    out = error_stats(err[k0:])
    out["heading_err_mean_deg"] = float(np.degrees(herr[k0:].mean())) if k0 < len(err) else None
    out["first_fix_s"] = float(t[k0] - t[0]) if start is not None and len(t) else None
    out["first_fix_distance_m"] = float(distance[k0] - distance[0]) if start is not None and len(t) else None
    before = err[:k0]
    out["before_fix_err_mean_m"] = float(before.mean()) if before.size else None
    out["before_fix_err_max_m"] = float(before.max()) if before.size else None
    out["estimates"] = int(len(err))
    return out


def gain(ea_amcl: float | None, ea_markers: float | None) -> float | None:
    """Gain = (Ea_AMCL − Ea_markers) / Ea_AMCL · 100 [%] (dissertation eq. 6.1)."""
    if ea_amcl is None or ea_markers is None or ea_amcl == 0:
        return None
    return (ea_amcl - ea_markers) / ea_amcl * 100.0


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _std(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.std(vals)) if vals else None


def aggregate(runs: Iterable[dict]) -> list[dict]:
    """One summary record per (scenario, route), aggregated over seeds.

    ``err_max_m`` is the worst over seeds, ``err_min_m`` the best; the other error figures
    are means over seeds, ``err_mean_std_m`` the std of the per-seed means.
    """
    groups: dict[tuple[str, int], list[dict]] = {}
    for run in runs:
        groups.setdefault((run["scenario"], run["route"]), []).append(run)
    summary = []
    for (scenario, route), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        maxes = [r["err_max_m"] for r in rs if r["err_max_m"] is not None]
        mins = [r["err_min_m"] for r in rs if r["err_min_m"] is not None]
        summary.append(
            {
                "scenario": scenario,
                "route": route,
                "seeds": len(rs),
                "err_min_m": float(min(mins)) if mins else None,
                "err_max_m": float(max(maxes)) if maxes else None,
                "err_mean_m": _mean([r["err_mean_m"] for r in rs]),
                "err_mean_std_m": _std([r["err_mean_m"] for r in rs]),
                "err_rmse_m": _mean([r["err_rmse_m"] for r in rs]),
                "err_p95_m": _mean([r["err_p95_m"] for r in rs]),
                "heading_err_mean_deg": _mean([r["heading_err_mean_deg"] for r in rs]),
                "goal_reached": float(np.mean([bool(r["goal_reached"]) for r in rs])),
                "first_fix_s": _mean([r["first_fix_s"] for r in rs]),
                "converged": int(sum(r["first_fix_s"] is not None for r in rs)),
                "corrections_accepted": _mean([r["corrections_accepted"] for r in rs]),
                "corrections_rejected": _mean([r["corrections_rejected"] for r in rs]),
                "marker_vs_amcl_err_mean_m": _mean([r.get("marker_vs_amcl_err_mean_m") for r in rs]),
            }
        )
    summary.sort(key=lambda s: (s["route"], s["scenario"]))
    return summary
