"""Sparse 2-D pose-graph optimisation (sparse pose adjustment, Konolige et al. 2010).

Each edge (a, b, z) says that pose b seen from pose a is z: residual
``e = [R_aᵀ(t_b − t_a) − z_xy, wrap(θ_b − θ_a − z_θ)]``, whitened by per-component sigmas. Edges
flagged robust get a robust loss on their whitened squared residual χ², applied by iteratively
reweighted least squares: a Huber loss, or dynamic covariance scaling (DCS, Agarwal, Tipaldi,
Spinello, Stachniss, Burgard, ICRA 2013). DCS scales the edge's information by s², with
``s = min(1, 2Φ / (Φ + χ²))``, the closed-form optimum of the switch variable of switchable
constraints (Sünderhauf and Protzel, IROS 2012). Its loss ``ρ(χ²) = χ²`` for χ² ≤ Φ and
``Φ(3χ² − Φ)/(χ² + Φ)`` above, so dρ/dχ² = s², is bounded by 3Φ: a closure that disagrees with
the rest of the graph is switched off, where the Huber loss keeps pulling with constant force.

The solver is Levenberg-Marquardt on the sparse normal equations,
factorised with SuperLU without pivoting (the damped normal matrix is positive definite) after a
minimum-degree ordering of AᵀA (``MMD_AT_PLUS_A``, the symmetric ordering). Pose 0 is held fixed.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tagloc.geometry import wrap_angle


def _residuals(x, a, b, z, sqrt_info):
    ca, sa = np.cos(x[a, 2]), np.sin(x[a, 2])
    dx = x[b, 0] - x[a, 0]
    dy = x[b, 1] - x[a, 1]
    ex = ca * dx + sa * dy - z[:, 0]
    ey = -sa * dx + ca * dy - z[:, 1]
    et = wrap_angle(x[b, 2] - x[a, 2] - z[:, 2])
    return np.column_stack([ex, ey, et]) * sqrt_info, (ca, sa, dx, dy)


def _robust_weights(r, robust, huber, dcs_phi):
    chi2 = np.einsum("ij,ij->i", r, r)
    w = np.ones(len(r))
    if dcs_phi is None:
        norm = np.sqrt(chi2)
        big = robust & (norm > huber)
        w[big] = huber / norm[big]
        cost = np.where(big, 2.0 * huber * norm - huber**2, chi2)
    else:
        big = robust & (chi2 > dcs_phi)
        w[big] = dcs_scale(chi2[big], dcs_phi) ** 2
        cost = np.where(big, dcs_phi * (3.0 * chi2 - dcs_phi) / (chi2 + dcs_phi), chi2)
    return w, float(cost.sum())


def dcs_scale(chi2, phi: float):
    """DCS scale ``s = min(1, 2Φ/(Φ + χ²))`` of an edge with whitened squared residual ``chi2``."""
    return np.minimum(1.0, 2.0 * phi / (phi + np.asarray(chi2, float)))


def _jacobian(x, a, b, sqrt_info, trig, n_vars):
    ca, sa, dx, dy = trig
    e = len(a)
    rows = np.arange(3 * e).reshape(e, 3)
    # d e_xy / d t_a = -R_aᵀ, d t_b = R_aᵀ, d θ_a = dR_aᵀ/dθ (t_b - t_a); d e_θ / d θ_a = -1, d θ_b = 1
    blocks = [
        (rows[:, 0], 3 * a, -ca), (rows[:, 0], 3 * a + 1, -sa), (rows[:, 0], 3 * a + 2, -sa * dx + ca * dy),
        (rows[:, 0], 3 * b, ca), (rows[:, 0], 3 * b + 1, sa),
        (rows[:, 1], 3 * a, sa), (rows[:, 1], 3 * a + 1, -ca), (rows[:, 1], 3 * a + 2, -ca * dx - sa * dy),
        (rows[:, 1], 3 * b, -sa), (rows[:, 1], 3 * b + 1, ca),
        (rows[:, 2], 3 * a + 2, -np.ones(e)), (rows[:, 2], 3 * b + 2, np.ones(e)),
    ]
    comp = [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2]
    r = np.concatenate([blk[0] for blk in blocks])
    c = np.concatenate([blk[1] for blk in blocks])
    v = np.concatenate([blk[2] * sqrt_info[:, k] for blk, k in zip(blocks, comp, strict=True)])
    return sp.csr_matrix((v, (r, c)), shape=(3 * e, 3 * n_vars))


@numba.njit(cache=True, nogil=True)
def _pattern_slots(a, b, indptr, indices):
    """Slot in the CSC data of each entry of each edge's four 3 × 3 blocks (−1: a row or column of pose 0)."""
    e = a.shape[0]
    slots = np.full((e, 4, 3, 3), -1, np.int64)
    for k in range(e):
        for blk in range(4):
            p = a[k] if blk < 2 else b[k]
            q = a[k] if blk % 2 == 0 else b[k]
            if p == 0 or q == 0:
                continue
            for i in range(3):
                for j in range(3):
                    row, col = 3 * (p - 1) + i, 3 * (q - 1) + j
                    lo, hi = indptr[col], indptr[col + 1]
                    while lo < hi:
                        mid = (lo + hi) // 2
                        if indices[mid] < row:
                            lo = mid + 1
                        else:
                            hi = mid
                    slots[k, blk, i, j] = lo
    return slots


@numba.njit(cache=True, nogil=True)
def _assemble(slots, a, b, sqrt_info, r, ca, sa, dx, dy, w, n_data, size):
    """Hessian data JᵀWJ in the CSC slots and gradient JᵀWr (pose 0 left out) of the whitened edges."""
    data = np.zeros(n_data)
    grad = np.zeros(size + 3)
    jac = np.zeros((2, 3, 3))
    for k in range(a.shape[0]):
        jac[:] = 0.0
        jac[0, 0, 0], jac[0, 0, 1], jac[0, 0, 2] = -ca[k], -sa[k], -sa[k] * dx[k] + ca[k] * dy[k]
        jac[0, 1, 0], jac[0, 1, 1], jac[0, 1, 2] = sa[k], -ca[k], -ca[k] * dx[k] - sa[k] * dy[k]
        jac[0, 2, 2] = -1.0
        jac[1, 0, 0], jac[1, 0, 1] = ca[k], sa[k]
        jac[1, 1, 0], jac[1, 1, 1] = -sa[k], ca[k]
        jac[1, 2, 2] = 1.0
        for side in range(2):
            for m in range(3):
                for j in range(3):
                    jac[side, m, j] *= sqrt_info[k, m]
        for blk in range(4):
            p, q = blk // 2, blk % 2
            for i in range(3):
                for j in range(3):
                    slot = slots[k, blk, i, j]
                    if slot < 0:
                        continue
                    v = 0.0
                    for m in range(3):
                        v += jac[p, m, i] * jac[q, m, j]
                    data[slot] += w[k] * v
        for side in range(2):
            v0 = a[k] if side == 0 else b[k]
            for i in range(3):
                g = 0.0
                for m in range(3):
                    g += jac[side, m, i] * r[k, m]
                grad[3 * v0 + i] += w[k] * g
    return data, grad[3:]


class _NormalEquations:
    """The damped normal equations ``(JᵀWJ + D) δ = −JᵀWr`` of one graph, assembled block by block.

    The sparsity pattern (3 × 3 blocks aa, ab, ba, bb of each edge, pose 0 left out) is found once;
    each iteration sums the blocks into it. The fill-reducing ordering comes from the first
    factorisation (``MMD_AT_PLUS_A``) and is reused for the later ones, which have the same pattern.
    """

    def __init__(self, a, b, n_vars):
        self.a, self.b = a, b
        self.size = 3 * (n_vars - 1)
        key = np.unique(np.concatenate([a * n_vars + a, a * n_vars + b, b * n_vars + a, b * n_vars + b]))
        blocks = np.column_stack([key // n_vars, key % n_vars])
        blocks = blocks[(blocks[:, 0] > 0) & (blocks[:, 1] > 0)] - 1
        k = np.arange(3)
        rows = (3 * blocks[:, 0, None, None] + k[:, None]).repeat(3, axis=2).ravel()
        cols = (3 * blocks[:, 1, None, None] + k[None, :]).repeat(3, axis=1).ravel()
        pattern = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.size, self.size))
        pattern.sort_indices()
        self.indices, self.indptr = pattern.indices, pattern.indptr
        self.slots = _pattern_slots(a, b, self.indptr.astype(np.int64), self.indices.astype(np.int64))
        self.diag = np.flatnonzero(self.indices == np.repeat(np.arange(self.size), np.diff(self.indptr)))
        self.order = None

    def assemble(self, sqrt_info, r, trig, w):
        """Hessian data (in the pattern's slots) and gradient (3(V−1),) with edge weights ``w`` (E,)."""
        ca, sa, dx, dy = trig
        return _assemble(self.slots, self.a, self.b, sqrt_info, r, ca, sa, dx, dy, w, len(self.indices), self.size)

    def solve(self, data, grad, lam):
        """The step δ of the system damped by ``lam`` times its diagonal."""
        damped = data.copy()
        damped[self.diag] += lam * data[self.diag] + 1e-9
        lhs = sp.csc_matrix((damped, self.indices, self.indptr), shape=(self.size, self.size))
        if self.order is None:
            lu = spla.splu(lhs, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
            self.order = np.argsort(lu.perm_c)
            return lu.solve(-grad)
        q = self.order
        lu = spla.splu(lhs[q][:, q].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0)
        step = np.empty_like(grad)
        step[q] = lu.solve(-grad[q])
        return step


def optimize_pose_graph(poses, a, b, z, sqrt_info, robust, huber: float, max_iterations: int = 20,
                        dcs_phi: float | None = None):
    """Optimise poses (V, 3) given edges; returns the new poses (V, 3), the final cost and the edge weights.

    Parameters
    ----------
    poses : ndarray, shape (V, 3)
        Initial poses (x, y, yaw) in the common frame [m, rad]; pose 0 stays fixed.
    a, b : ndarray of int, shape (E,)
        Edge endpoints.
    z : ndarray, shape (E, 3)
        Measured pose of b in a's frame.
    sqrt_info : ndarray, shape (E, 3)
        1/sigma of (x, y, yaw) per edge [1/m, 1/m, 1/rad].
    robust : ndarray of bool, shape (E,)
        Edges that get the robust loss: Huber (threshold ``huber`` in sigmas), or DCS when
        ``dcs_phi`` (Φ, in units of χ²) is given.

    Returns
    -------
    poses : ndarray, shape (V, 3)
    cost : float
        Robust cost at the solution.
    weights : ndarray, shape (E,)
        IRLS weight of each edge at the solution (1 for non-robust edges; s² under DCS).
    """
    x = np.array(poses, float)
    n = len(x)
    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    z = np.asarray(z, float)
    sqrt_info = np.asarray(sqrt_info, float)
    robust = np.asarray(robust, bool)
    if len(a) == 0 or n < 2:
        return x, 0.0, np.ones(len(a))
    r, trig = _residuals(x, a, b, z, sqrt_info)
    w, cost = _robust_weights(r, robust, huber, dcs_phi)
    lam = 1e-6
    normal = _NormalEquations(a, b, n)
    for _ in range(max_iterations):
        hess, grad = normal.assemble(sqrt_info, r, trig, w)
        improved = False
        for _attempt in range(6):
            step = normal.solve(hess, grad, lam)
            x_new = x.copy()
            x_new[1:] += step.reshape(-1, 3)
            x_new[:, 2] = wrap_angle(x_new[:, 2])
            r_new, trig_new = _residuals(x_new, a, b, z, sqrt_info)
            w_new, cost_new = _robust_weights(r_new, robust, huber, dcs_phi)
            if cost_new <= cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        rel = (cost - cost_new) / max(cost, 1e-12)
        x, r, trig, w, cost = x_new, r_new, trig_new, w_new, cost_new
        lam = max(lam / 10.0, 1e-9)
        if rel < 1e-6 or np.abs(step).max() < 1e-7:
            break
    return x, cost, w


def marginal_covariances(poses, a, b, z, sqrt_info, weights, variables) -> np.ndarray:
    """Marginal covariances (M, 3, 3) of the poses ``variables`` (M,) at a solution of :func:`optimize_pose_graph`.

    The 3 × 3 blocks of ``(JᵀWJ)⁻¹`` with pose 0 held fixed (its own block is zero), ``J`` the
    whitened Jacobian at ``poses`` and ``W`` the final IRLS ``weights`` (E,) of the edges.
    """
    x = np.asarray(poses, float)
    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    sqrt_info = np.asarray(sqrt_info, float)
    _, trig = _residuals(x, a, b, np.asarray(z, float), sqrt_info)
    jw = sp.diags(np.repeat(np.sqrt(np.asarray(weights, float)), 3)) @ _jacobian(x, a, b, sqrt_info, trig, len(x))
    hess = (jw.T @ jw).tocsc()[3:, 3:]
    variables = np.asarray(variables, np.int64)
    out = np.zeros((len(variables), 3, 3))
    free = variables > 0
    if not free.any():
        return out
    cols = (3 * (variables[free] - 1)[:, None] + np.arange(3)).ravel()
    rhs = np.zeros((hess.shape[0], len(cols)))
    rhs[cols, np.arange(len(cols))] = 1.0
    sol = spla.splu(hess.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0).solve(rhs)
    out[free] = np.stack([sol[cols[3 * k:3 * k + 3], 3 * k:3 * k + 3] for k in range(int(free.sum()))])
    return out
