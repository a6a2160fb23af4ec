"""Verification of loop-closure candidates before they enter the pose graph.

A candidate (a node matched into a finished submap by branch and bound) passes three checks:

1. **Score** (``min_score``): the mean submap probability at the scan's end points.
2. **Free space** (:func:`see_through_fraction`): at the found pose, the scan's rays must not pass
   through cells the submap knows to be walls. A false match in a self-similar corridor puts the
   end points on a wall of the right shape, but its rays then cross other walls of the submap.
3. **Odometry** (:func:`within_drift`): the correction the closure implies for the node, against
   its current estimate, must fit the drift that local SLAM can have built up: a base plus a
   growth per metre travelled since the last closure that ties the two together.

Candidates against *old* submaps (the risky ones, which close loops) then wait for a group: the
candidates found while the robot travels ``loop_group_distance`` are compared pairwise
(:func:`pairwise_consistent`, in the style of PCM, Mangelson et al., ICRA 2018). Two correct
closures agree on the relative pose of their two nodes with what local SLAM says. The largest set
of mutually consistent candidates (:func:`max_clique`) is accepted if it has at least
``loop_min_group_size`` members; the others are rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from tagloc.geometry import compose, inverse, wrap_angle

#: Cells at or above this probability count as walls for the free-space check.
WALL_PROBABILITY = 0.7


@dataclass
class Closure:
    """A loop-closure candidate that passed the score.

    Attributes
    ----------
    node, submap : int
        Graph node and finished submap.
    pose : ndarray, shape (3,)
        The node (laser) in the submap frame found by the match [m, rad].
    score : float
        Branch-and-bound score (mean cell probability).
    old : bool
        Against an old submap (a loop), so it waits for a group check.
    status : str
        ``accepted``, or the reason it was taken out: ``free_space``, ``odometry``, ``group``,
        ``switched_off`` (by the robust back-end).
    edge : int
        Index of its pose-graph edge once accepted, else -1.
    """

    node: int
    submap: int
    pose: np.ndarray
    score: float
    old: bool
    status: str = "pending"
    edge: int = -1


@numba.njit(cache=True, nogil=True)
def see_through_fraction(prob, points, pose, res, wall, margin):
    """Fraction of beams whose ray crosses a wall cell of ``prob`` before its end point.

    Parameters
    ----------
    prob : ndarray, shape (H, W)
        Submap probabilities, cell (r, c) covering x ∈ [c·res, (c+1)·res), y ∈ [r·res, (r+1)·res).
    points : ndarray, shape (K, 2)
        Scan end points in the laser frame [m].
    pose : ndarray, shape (3,)
        Laser in the grid frame [m, rad].
    res : float
        Cell size [m].
    wall : float
        Probability from which a cell is a wall.
    margin : float
        Length of ray before the end point that is not checked [m] (the wall the beam hit).
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    h, w = prob.shape
    step = 0.5 * res
    blocked = 0
    for i in range(points.shape[0]):
        px, py = points[i, 0], points[i, 1]
        length = math.hypot(px, py)
        n = int((length - margin) / step)
        if n <= 0:
            continue
        ux, uy = (c * px - s * py) / length, (s * px + c * py) / length
        for k in range(1, n + 1):
            x = pose[0] + ux * k * step
            y = pose[1] + uy * k * step
            col = int(math.floor(x / res))
            row = int(math.floor(y / res))
            if 0 <= row < h and 0 <= col < w and prob[row, col] >= wall:
                blocked += 1
                break
    return blocked / max(points.shape[0], 1)


def within_drift(delta, distance: float, translation: float, rotation: float, growth: float,
                 angular_growth: float) -> bool:
    """True if a pose difference (3,) fits the drift bound after ``distance`` metres travelled.

    The bound is ``translation + growth · distance`` [m] and ``rotation + angular_growth · distance`` [rad].
    """
    return (math.hypot(delta[0], delta[1]) <= translation + growth * distance
            and abs(wrap_angle(delta[2])) <= rotation + angular_growth * distance)


def pairwise_consistent(implied, estimated, travel, bound) -> np.ndarray:
    """Pairwise consistency matrix (C, C) of closures.

    Parameters
    ----------
    implied : ndarray, shape (C, 3)
        Each closure's node pose implied by the closure (submap pose ⊕ match), map frame.
    estimated : ndarray, shape (C, 3)
        Each closure's node pose as currently estimated, map frame.
    travel : ndarray, shape (C, 2)
        Distance travelled [m] at the closure's node and at its submap's first node.
    bound : callable
        ``bound(delta, distance) -> bool``, e.g. :func:`within_drift` with its limits.

    Two closures i, j are consistent when the relative pose of their nodes implied by the closures,
    ``implied_i⁻¹ ⊕ implied_j``, matches the estimated one ``estimated_i⁻¹ ⊕ estimated_j`` within the
    drift bound over the travel between the two nodes plus the travel between the two submaps.
    """
    n = len(implied)
    ok = np.eye(n, dtype=bool)
    i, j = np.triu_indices(n, 1)
    r_c = compose(inverse(implied[i]), implied[j])
    r_o = compose(inverse(estimated[i]), estimated[j])
    eps = compose(inverse(r_o), r_c)
    dist = np.abs(travel[i, 0] - travel[j, 0]) + np.abs(travel[i, 1] - travel[j, 1])
    for k in range(len(i)):
        ok[i[k], j[k]] = ok[j[k], i[k]] = bound(eps[k], dist[k])
    return ok


def max_clique(adjacent: np.ndarray) -> list[int]:
    """Indices of a maximum clique of a symmetric boolean adjacency matrix (Bron–Kerbosch with pivoting)."""
    n = len(adjacent)
    neighbours = [set(np.flatnonzero(adjacent[i]).tolist()) - {i} for i in range(n)]
    best: list[int] = []

    def expand(r: list[int], p: set[int], x: set[int]) -> None:
        nonlocal best
        if not p and not x:
            if len(r) > len(best):
                best = r
            return
        if len(r) + len(p) <= len(best):
            return
        pivot = max(p | x, key=lambda u: len(neighbours[u] & p))
        for v in list(p - neighbours[pivot]):
            expand(r + [v], p & neighbours[v], x & neighbours[v])
            p = p - {v}
            x = x | {v}

    expand([], set(range(n)), set())
    return sorted(best)
