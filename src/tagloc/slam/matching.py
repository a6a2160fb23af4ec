"""Scan-to-grid matching: correlative search, branch-and-bound search and Gauss-Newton refinement.

All functions work in a grid frame: cell (r, c) covers x ∈ [c·res, (c+1)·res), y ∈ [r·res, (r+1)·res)
and ``prob[r, c]`` is its occupancy probability. ``points`` are scan end points (n, 2) in the
sensor frame [m]; a pose (x, y, yaw) [m, rad] is the sensor in the grid frame. A pose scores the
mean probability of the cells its transformed points fall in.

* :func:`correlative_search` — exhaustive search over a small window (Olson 2009, "Real-time
  correlative scan matching"), with Cartographer's penalty on the distance from the prediction.
* :func:`branch_and_bound` — the same score over a large window, pruned with precomputed max-pooled
  grids (Hess et al. 2016, Section V.C; :func:`precompute_grids`).
* :func:`refine` — Gauss-Newton on the bilinearly interpolated grid with quadratic priors on the
  translation and rotation (the Ceres scan matcher's cost, Hess et al. 2016 eq. (CS)).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _rotated_cells(points, x, y, yaw, res):
    c, s = math.cos(yaw), math.sin(yaw)
    n = points.shape[0]
    out = np.empty((n, 2), np.int64)
    for i in range(n):
        px = x + c * points[i, 0] - s * points[i, 1]
        py = y + s * points[i, 0] + c * points[i, 1]
        out[i, 0] = int(math.floor(px / res))
        out[i, 1] = int(math.floor(py / res))
    return out


@numba.njit(cache=True, nogil=True)
def _score_cells(grid, cells, dc, dr, off):
    h, w = grid.shape
    total = 0.0
    for i in range(cells.shape[0]):
        c = cells[i, 0] + dc + off
        r = cells[i, 1] + dr + off
        if 0 <= r < h and 0 <= c < w:
            total += grid[r, c]
    return total / cells.shape[0]


@numba.njit(cache=True, nogil=True)
def correlative_search(prob, points, pose, res, linear_window, angular_window, angular_step,
                       translation_weight, rotation_weight):
    """Best pose (3,) and its score in a window around ``pose``.

    Every cell offset within ±``linear_window`` [m] and every angle within ±``angular_window`` in
    steps of ``angular_step`` [rad] is scored; the score is multiplied by
    ``exp(-(translation_weight·|Δt| + rotation_weight·|Δyaw|)²)``.
    """
    n_lin = int(math.ceil(linear_window / res))
    n_ang = int(math.ceil(angular_window / angular_step))
    best = np.array([pose[0], pose[1], pose[2]])
    best_score = -1.0
    raw_best = 0.0
    for a in range(-n_ang, n_ang + 1):
        da = a * angular_step
        cells = _rotated_cells(points, pose[0], pose[1], pose[2] + da, res)
        for dr in range(-n_lin, n_lin + 1):
            for dc in range(-n_lin, n_lin + 1):
                raw = _score_cells(prob, cells, dc, dr, 0)
                pen = translation_weight * math.hypot(dc * res, dr * res) + rotation_weight * abs(da)
                score = raw * math.exp(-pen * pen)
                if score > best_score:
                    best_score = score
                    raw_best = raw
                    best[0] = pose[0] + dc * res
                    best[1] = pose[1] + dr * res
                    best[2] = pose[2] + da
    return best, raw_best


def precompute_grids(prob: np.ndarray, depth: int) -> np.ndarray:
    """Max-pooled grids for :func:`branch_and_bound`, stacked as (depth, H + 2^(depth-1) - 1, W + ...).

    Level d holds, at index (r + 2^d − 1, c + 2^d − 1), the maximum of ``prob`` over the cells
    [r, r + 2^d) × [c, c + 2^d) (cells outside the grid count 0), for r ≥ −(2^d − 1).
    """
    h, w = prob.shape
    top = 2 ** (depth - 1) - 1
    out = np.zeros((depth, h + top, w + top), np.float32)
    out[0, :h, :w] = prob
    prev = prob.astype(np.float32)
    for d in range(1, depth):
        half = 2 ** (d - 1)
        size = 2 ** d
        padded = np.pad(prev, half)
        n_r, n_c = h + size - 1, w + size - 1
        cur = np.maximum(
            np.maximum(padded[:n_r, :n_c], padded[half:half + n_r, :n_c]),
            np.maximum(padded[:n_r, half:half + n_c], padded[half:half + n_r, half:half + n_c]),
        )
        out[d, :n_r, :n_c] = cur
        prev = cur
    return out


@numba.njit(cache=True, nogil=True)
def branch_and_bound(grids, points, pose, res, linear_window, angular_window, angular_step, min_score):
    """Best pose (3,) and score of ``points`` in the window around ``pose``; score −1 if none beats ``min_score``.

    ``grids`` comes from :func:`precompute_grids`. The search is exact: it finds
    the maximum of the discretised score over the window (cell steps, ``angular_step`` steps).
    """
    depth = grids.shape[0]
    n_lin = int(math.ceil(linear_window / res))
    n_ang = int(math.ceil(angular_window / angular_step))
    n_angles = 2 * n_ang + 1
    n = points.shape[0]
    cells = np.empty((n_angles, n, 2), np.int64)
    for a in range(n_angles):
        cells[a] = _rotated_cells(points, pose[0], pose[1], pose[2] + (a - n_ang) * angular_step, res)
    top = depth - 1
    step = 2 ** top
    n_top = (2 * n_lin) // step + 1
    cap = n_angles * n_top * n_top + 8 * depth + 8
    st_a = np.empty(cap, np.int64)
    st_c = np.empty(cap, np.int64)
    st_r = np.empty(cap, np.int64)
    st_d = np.empty(cap, np.int64)
    st_s = np.empty(cap, np.float64)
    k = 0
    off = step - 1
    for a in range(n_angles):
        for i in range(n_top):
            for j in range(n_top):
                dc = -n_lin + j * step
                dr = -n_lin + i * step
                st_a[k], st_c[k], st_r[k], st_d[k] = a, dc, dr, top
                st_s[k] = _score_cells(grids[top], cells[a], dc, dr, off)
                k += 1
    order = np.argsort(st_s[:k])
    st_a[:k], st_c[:k], st_r[:k], st_d[:k], st_s[:k] = (st_a[:k][order], st_c[:k][order], st_r[:k][order],
                                                       st_d[:k][order], st_s[:k][order])
    best_score = min_score
    best_a, best_c, best_r = -1, 0, 0
    ch_c = np.empty(4, np.int64)
    ch_r = np.empty(4, np.int64)
    ch_s = np.empty(4, np.float64)
    while k > 0:
        k -= 1
        s = st_s[k]
        if s <= best_score:
            continue
        a, dc, dr, d = st_a[k], st_c[k], st_r[k], st_d[k]
        if d == 0:
            best_score, best_a, best_c, best_r = s, a, dc, dr
            continue
        nd = d - 1
        half = 2 ** nd
        off = half - 1
        m = 0
        for ii in range(2):
            for jj in range(2):
                cc = dc + jj * half
                rr = dr + ii * half
                if cc > n_lin or rr > n_lin:
                    continue
                ch_c[m], ch_r[m] = cc, rr
                ch_s[m] = _score_cells(grids[nd], cells[a], cc, rr, off)
                m += 1
        idx = np.argsort(ch_s[:m])
        for q in range(m):
            p = idx[q]
            if ch_s[p] > best_score:
                st_a[k], st_c[k], st_r[k], st_d[k], st_s[k] = a, ch_c[p], ch_r[p], nd, ch_s[p]
                k += 1
    out = np.array([pose[0], pose[1], pose[2]])
    if best_a < 0:
        return out, -1.0
    out[0] += best_c * res
    out[1] += best_r * res
    out[2] += (best_a - n_ang) * angular_step
    return out, best_score


@numba.njit(cache=True, nogil=True)
def _bilinear(prob, u, v, h, w, floor_value):
    c0 = int(math.floor(u))
    r0 = int(math.floor(v))
    a = u - c0
    b = v - r0
    m00 = prob[r0, c0] if 0 <= r0 < h and 0 <= c0 < w else floor_value
    m10 = prob[r0, c0 + 1] if 0 <= r0 < h and 0 <= c0 + 1 < w else floor_value
    m01 = prob[r0 + 1, c0] if 0 <= r0 + 1 < h and 0 <= c0 < w else floor_value
    m11 = prob[r0 + 1, c0 + 1] if 0 <= r0 + 1 < h and 0 <= c0 + 1 < w else floor_value
    val = (1 - a) * (1 - b) * m00 + a * (1 - b) * m10 + (1 - a) * b * m01 + a * b * m11
    du = (1 - b) * (m10 - m00) + b * (m11 - m01)
    dv = (1 - a) * (m01 - m00) + a * (m11 - m10)
    return val, du, dv


@numba.njit(cache=True, nogil=True)
def refine(prob, points, pose, prior, res, occupied_weight, translation_weight, rotation_weight, max_iterations,
           floor_value):
    """Gauss-Newton minimisation of Σ (w_occ/√n·(1 − M(T·p)))² + w_t²‖t − t_prior‖² + w_r²(θ − θ_prior)².

    ``M`` is the bilinear interpolation of ``prob`` between cell centres. Returns the pose (3,) and
    the mean interpolated probability at the result.
    """
    h, w = prob.shape
    n = points.shape[0]
    x = np.array([pose[0], pose[1], pose[2]])
    scale = occupied_weight / math.sqrt(n)
    inv = 1.0 / res
    cost_prev = 1e300
    mean_p = 0.0
    x_prev = x.copy()
    mean_prev = 0.0
    for _ in range(max_iterations):
        hm = np.zeros((3, 3))
        g = np.zeros(3)
        c, s = math.cos(x[2]), math.sin(x[2])
        cost = 0.0
        mean_p = 0.0
        for i in range(n):
            qx, qy = points[i, 0], points[i, 1]
            px = x[0] + c * qx - s * qy
            py = x[1] + s * qx + c * qy
            val, du, dv = _bilinear(prob, px * inv - 0.5, py * inv - 0.5, h, w, floor_value)
            mean_p += val
            r = scale * (1.0 - val)
            j0 = -scale * du * inv
            j1 = -scale * dv * inv
            j2 = j0 * (-s * qx - c * qy) + j1 * (c * qx - s * qy)
            jac = (j0, j1, j2)
            for a in range(3):
                g[a] += jac[a] * r
                for b in range(3):
                    hm[a, b] += jac[a] * jac[b]
            cost += r * r
        for a in range(2):
            r = translation_weight * (x[a] - prior[a])
            hm[a, a] += translation_weight * translation_weight
            g[a] += translation_weight * r
            cost += r * r
        dth = math.atan2(math.sin(x[2] - prior[2]), math.cos(x[2] - prior[2]))
        hm[2, 2] += rotation_weight * rotation_weight
        g[2] += rotation_weight * rotation_weight * dth
        cost += (rotation_weight * dth) ** 2
        mean_p /= n
        if cost > cost_prev:
            x = x_prev
            mean_p = mean_prev
            break
        cost_prev = cost
        x_prev = x.copy()
        mean_prev = mean_p
        for a in range(3):
            hm[a, a] += 1e-9
        step = np.linalg.solve(hm, -g)
        x += step
        if abs(step[0]) < 1e-5 and abs(step[1]) < 1e-5 and abs(step[2]) < 1e-6:
            break
    return x, mean_p
