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
    for _ in range(max_iterations):
        jac = _jacobian(x, a, b, sqrt_info, trig, n)
        sw = np.repeat(np.sqrt(w), 3)
        jw = sp.diags(sw) @ jac
        rw = sw * r.ravel()
        hess = (jw.T @ jw).tocsc()[3:, 3:]
        grad = (jw.T @ rw)[3:]
        diag = hess.diagonal()
        improved = False
        for _attempt in range(6):
            lhs = hess + sp.diags(lam * diag + 1e-9)
            step = spla.splu(lhs.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0).solve(-grad)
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
