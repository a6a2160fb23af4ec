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
def _score_above(grid, cells, dc, dr, off, limit, top):
    """Sum of ``grid`` over the shifted cells, or −1 as soon as it cannot exceed ``limit``.

    ``top`` bounds every cell of ``grid`` from above. The sum is that of :func:`_score_cells` (times n).
    """
    h, w = grid.shape
    n = cells.shape[0]
    total = 0.0
    need = limit - n * top  # the sum after i points must exceed limit − (n − i)·top
    for i in range(n):
        c = cells[i, 0] + dc + off
        r = cells[i, 1] + dr + off
        if 0 <= r < h and 0 <= c < w:
            total += grid[r, c]
        need += top
        if total <= need:
            return -1.0
    return total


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
    n = points.shape[0]
    # The best score is at least that of the prediction (Δ = 0) itself. A candidate that can neither
    # reach it nor beat the best so far is dropped as soon as its partial sum shows it (cells are
    # probabilities, ≤ 1): the result is that of scoring every candidate.
    floor = _score_cells(prob, _rotated_cells(points, pose[0], pose[1], pose[2], res), 0, 0, 0)
    if floor <= 0.0:
        floor = -1.0
    best = np.array([pose[0], pose[1], pose[2]])
    best_score = -1.0
    raw_best = 0.0
    for a in range(-n_ang, n_ang + 1):
        da = a * angular_step
        cells = _rotated_cells(points, pose[0], pose[1], pose[2] + da, res)
        for dr in range(-n_lin, n_lin + 1):
            for dc in range(-n_lin, n_lin + 1):
                pen = translation_weight * math.hypot(dc * res, dr * res) + rotation_weight * abs(da)
                factor = math.exp(-pen * pen)
                limit = max(best_score, floor) * (1.0 - 1e-9) / factor * n
                total = _score_above(prob, cells, dc, dr, 0, limit, 1.0)
                if total < 0.0:
                    continue
                raw = total / n
                score = raw * factor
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
def _weighted_score(grid, cells, count, m, dc, dr, off):
    h, w = grid.shape
    total = 0.0
    for i in range(m):
        c = cells[i, 0] + dc + off
        r = cells[i, 1] + dr + off
        if 0 <= r < h and 0 <= c < w:
            total += count[i] * grid[r, c]
    return total


@numba.njit(cache=True, nogil=True)
def _score_children(grids, d, cells, count, m, box, dc, dr, valid, limit, parent_total, out):
    """Sums (into ``out`` (4,)) of the children of node (dc, dr) at level ``d``; −1 if one cannot exceed ``limit``.

    Child (i, j) ∈ {0, 1}² is (dc + j·h, dr + i·h) at level d − 1, h = 2^(d−1); ``valid`` (4,) marks the
    children inside the window and ``box`` the cells' (c_min, c_max, r_min, r_max). Each point's cell
    at level d − 1 is at most its cell at level d, so a child's sum so far plus the node's own sum
    over the points still to come (``parent_total`` minus what the points so far gave it) bounds the
    child's sum: the loop stops as soon as that bound is ≤ ``limit`` for every valid child. The sums
    are those of :func:`_weighted_score`.
    """
    grid = grids[d - 1]
    parent = grids[d]
    h, w = grid.shape
    half = 2 ** (d - 1)
    off = half - 1
    off_p = 2 * half - 1
    # A child outside the window starts at −inf and so never keeps the loop going.
    t00 = 0.0 if valid[0] else -np.inf
    t01 = 0.0 if valid[1] else -np.inf
    t10 = 0.0 if valid[2] else -np.inf
    t11 = 0.0 if valid[3] else -np.inf
    rest = parent_total
    inside = (box[0] + dc + off >= 0 and box[1] + dc + off_p < w and box[2] + dr + off >= 0
              and box[3] + dr + off_p < h)
    for i in range(m):
        k = count[i]
        c0 = cells[i, 0] + dc + off
        r0 = cells[i, 1] + dr + off
        c1 = c0 + half
        r1 = r0 + half
        if inside:
            rest -= k * parent[r1, c1]
            t00 += k * grid[r0, c0]
            t01 += k * grid[r0, c1]
            t10 += k * grid[r1, c0]
            t11 += k * grid[r1, c1]
        else:
            in_c0 = 0 <= c0 < w
            in_c1 = 0 <= c1 < w
            in_r0 = 0 <= r0 < h
            in_r1 = 0 <= r1 < h
            if in_r1 and in_c1:
                rest -= k * parent[r1, c1]
            if in_r0 and in_c0:
                t00 += k * grid[r0, c0]
            if in_r0 and in_c1:
                t01 += k * grid[r0, c1]
            if in_r1 and in_c0:
                t10 += k * grid[r1, c0]
            if in_r1 and in_c1:
                t11 += k * grid[r1, c1]
        if max(max(t00, t01), max(t10, t11)) <= limit - rest:
            out[:] = -1.0
            return
    out[0] = t00 if t00 > limit else -1.0
    out[1] = t01 if t01 > limit else -1.0
    out[2] = t10 if t10 > limit else -1.0
    out[3] = t11 if t11 > limit else -1.0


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
    if n == 0:
        return np.array([pose[0], pose[1], pose[2]]), -1.0
    # Consecutive points in the same cell are scored once, with their count. A score is a sum of float32
    # probabilities (a float32 ≥ 2^-20 is a multiple of 2^-43), which float64 holds exactly for up to
    # 2^10 points in any order and grouping: the scores are bit for bit those of :func:`_score_cells`.
    cells = np.empty((n_angles, n, 2), np.int64)
    counts = np.empty((n_angles, n))
    sizes = np.zeros(n_angles, np.int64)
    boxes = np.empty((n_angles, 4), np.int64)
    for a in range(n_angles):
        yaw = pose[2] + (a - n_ang) * angular_step
        co, si = math.cos(yaw), math.sin(yaw)
        m = -1
        for i in range(n):
            c = int(math.floor((pose[0] + co * points[i, 0] - si * points[i, 1]) / res))
            r = int(math.floor((pose[1] + si * points[i, 0] + co * points[i, 1]) / res))
            if m >= 0 and c == cells[a, m, 0] and r == cells[a, m, 1]:
                counts[a, m] += 1.0
                continue
            m += 1
            cells[a, m, 0], cells[a, m, 1], counts[a, m] = c, r, 1.0
            if m == 0:
                boxes[a, 0] = boxes[a, 1] = c
                boxes[a, 2] = boxes[a, 3] = r
            else:
                boxes[a, 0], boxes[a, 1] = min(boxes[a, 0], c), max(boxes[a, 1], c)
                boxes[a, 2], boxes[a, 3] = min(boxes[a, 2], r), max(boxes[a, 3], r)
        sizes[a] = m + 1
    top = depth - 1
    step = 2 ** top
    n_top = (2 * n_lin) // step + 1
    cap = n_angles * n_top * n_top + 8 * depth + 8
    st_a = np.empty(cap, np.int64)
    st_c = np.empty(cap, np.int64)
    st_r = np.empty(cap, np.int64)
    st_d = np.empty(cap, np.int64)
    st_s = np.empty(cap, np.float64)
    st_t = np.empty(cap, np.float64)
    k = 0
    off = step - 1
    for a in range(n_angles):
        for i in range(n_top):
            for j in range(n_top):
                dc = -n_lin + j * step
                dr = -n_lin + i * step
                st_a[k], st_c[k], st_r[k], st_d[k] = a, dc, dr, top
                st_t[k] = _weighted_score(grids[top], cells[a], counts[a], sizes[a], dc, dr, off)
                st_s[k] = st_t[k] / n
                k += 1
    order = np.argsort(st_s[:k])
    st_a[:k], st_c[:k], st_r[:k], st_d[:k], st_s[:k], st_t[:k] = (st_a[:k][order], st_c[:k][order], st_r[:k][order],
                                                                  st_d[:k][order], st_s[:k][order], st_t[:k][order])
    # Cells are probabilities (≤ 1). Children are scored together and dropped as soon as their partial
    # sums show that none can beat the best score so far, and the search starts from the score of
    # the guess itself (a leaf of the window): neither changes the pose found, only how much of the
    # tree is scored.
    best_score = min_score
    guess_score = _weighted_score(grids[0], cells[n_ang], counts[n_ang], sizes[n_ang], 0, 0, 0) / n
    if guess_score > min_score and guess_score > 0.0:
        best_score = max(min_score, guess_score * (1.0 - 1e-9))
    best_a, best_c, best_r = -1, 0, 0
    ch_c = np.empty(4, np.int64)
    ch_r = np.empty(4, np.int64)
    ch_s = np.empty(4, np.float64)
    ch_t = np.empty(4, np.float64)
    sums = np.empty(4, np.float64)
    valid = np.empty(4, np.bool_)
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
        for q in range(4):
            valid[q] = dc + (q % 2) * half <= n_lin and dr + (q // 2) * half <= n_lin
        _score_children(grids, d, cells[a], counts[a], sizes[a], boxes[a], dc, dr, valid,
                        best_score * (1.0 - 1e-9) * n, st_t[k], sums)
        m = 0
        for q in range(4):
            if valid[q]:
                ch_c[m], ch_r[m], ch_t[m] = dc + (q % 2) * half, dr + (q // 2) * half, sums[q]
                ch_s[m] = sums[q] / n if sums[q] >= 0.0 else -1.0
                m += 1
        idx = np.argsort(ch_s[:m])
        for q in range(m):
            p = idx[q]
            if ch_s[p] > best_score:
                st_a[k], st_c[k], st_r[k], st_d[k], st_s[k], st_t[k] = a, ch_c[p], ch_r[p], nd, ch_s[p], ch_t[p]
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
