"""The relation-based SLAM metric of Kümmerle et al. (2009), "On measuring the accuracy of SLAM algorithms".

For each ground-truth relation ``(t1, t2, δ_ref)`` the estimate is ``δ_est = pose(t1)⁻¹ ⊕ pose(t2)``
with the poses taken from the trajectory at the nearest timestamp (within ``tolerance``, no
interpolation), and the error is ``ε = δ_est ⊖ δ_ref = δ_ref⁻¹ ⊕ δ_est``. The translational error
is ``‖ε_xy‖`` (which equals ``‖t_est − t_ref‖``) and the rotational error ``|ε_yaw|``, wrapped to
[0, π]. The report gives the mean and (population) std of the absolute and squared errors.
A relation whose t1 or t2 has no trajectory pose within the tolerance is *unmatched*: it is
counted in ``relations_unmatched`` and its file line is listed, never silently dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import compose, inverse, relative
from tagloc.io.relations import Relations

DEFAULT_TOLERANCE = 1e-4


@dataclass(frozen=True)
class RelationErrors:
    """Summary of the relation errors (translational [m], rotational [deg])."""

    trans_abs_mean_m: float
    trans_abs_std_m: float
    trans_sq_mean_m2: float
    trans_sq_std_m2: float
    trans_max_m: float
    rot_abs_mean_deg: float
    rot_abs_std_deg: float
    rot_sq_mean_deg2: float
    rot_sq_std_deg2: float
    rot_max_deg: float
    relations_used: int
    relations_unmatched: int
    unmatched_lines: tuple[int, ...] = ()

    def as_dict(self) -> dict:
        out = dict(self.__dict__)
        out["unmatched_lines"] = list(self.unmatched_lines)
        return out


def match_times(query, times, tolerance: float = DEFAULT_TOLERANCE) -> np.ndarray:
    """Index into sorted ``times`` (N,) of the nearest value to each ``query`` (K,), or -1 beyond ``tolerance`` [s]."""
    times = np.asarray(times, float)
    query = np.asarray(query, float)
    hi = np.clip(np.searchsorted(times, query), 1, len(times) - 1) if len(times) > 1 else np.zeros(len(query), int)
    lo = np.maximum(hi - 1, 0)
    pick = np.where(np.abs(times[lo] - query) <= np.abs(times[hi] - query), lo, hi)
    return np.where(np.abs(times[pick] - query) <= tolerance, pick, -1)


def relation_errors(times, poses, relations: Relations, tolerance: float = DEFAULT_TOLERANCE) -> RelationErrors:
    """Score a trajectory against ground-truth relations.

    Parameters
    ----------
    times : array_like, shape (N,)
        Trajectory timestamps [s] (any order).
    poses : array_like, shape (N, 3)
        Poses (x [m], y [m], yaw [rad]) in any fixed frame (the metric is frame-independent).
    relations : Relations
        Ground truth, see :func:`tagloc.io.read_relations`.
    tolerance : float
        Largest |trajectory time − relation time| accepted as a match [s].
    """
    times = np.asarray(times, float)
    poses = np.asarray(poses, float)
    if poses.ndim != 2 or poses.shape[1] != 3 or times.shape != (len(poses),) or len(times) == 0:
        raise InputError(f"trajectory needs times (N,) and poses (N, 3) with N > 0, got {times.shape}, {poses.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(poses))):
        raise InputError("trajectory times and poses must be finite")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise InputError(f"tolerance={tolerance} s must be a finite number >= 0")
    order = np.argsort(times, kind="stable")
    times, poses = times[order], poses[order]
    i1 = match_times(relations.t1, times, tolerance)
    i2 = match_times(relations.t2, times, tolerance)
    ok = (i1 >= 0) & (i2 >= 0)
    unmatched = tuple(int(v) for v in relations.lines[~ok])
    if not np.any(ok):
        raise InputError(
            f"no relation matches the trajectory timestamps within {tolerance} s "
            f"({len(unmatched)} unmatched; are the timestamps FLASER ipc_timestamps?)"
        )
    est = relative(poses[i1[ok]], poses[i2[ok]])
    err = compose(inverse(relations.delta[ok]), est)
    trans = np.hypot(err[:, 0], err[:, 1])
    rot = np.degrees(np.abs(np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2]))))
    return RelationErrors(
        trans_abs_mean_m=float(trans.mean()),
        trans_abs_std_m=float(trans.std()),
        trans_sq_mean_m2=float((trans**2).mean()),
        trans_sq_std_m2=float((trans**2).std()),
        trans_max_m=float(trans.max()),
        rot_abs_mean_deg=float(rot.mean()),
        rot_abs_std_deg=float(rot.std()),
        rot_sq_mean_deg2=float((rot**2).mean()),
        rot_sq_std_deg2=float((rot**2).std()),
        rot_max_deg=float(rot.max()),
        relations_used=int(ok.sum()),
        relations_unmatched=len(unmatched),
        unmatched_lines=unmatched,
    )
