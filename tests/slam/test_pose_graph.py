import numpy as np

from tagloc.geometry import relative, wrap_angle
from tagloc.slam.pose_graph import optimize_pose_graph


def _ring(n=12, radius=3.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), wrap_angle(a + np.pi / 2)])


def _edges(truth, extra=()):
    n = len(truth)
    a = np.array(list(range(n - 1)) + [n - 1] + [e[0] for e in extra])
    b = np.array(list(range(1, n)) + [0] + [e[1] for e in extra])
    z = relative(truth[a], truth[b])
    return a, b, z


def test_consistent_loop_is_recovered_exactly():
    rng = np.random.default_rng(11)
    truth = _ring()
    a, b, z = _edges(truth, extra=[(0, 6), (3, 9)])
    init = truth.copy()
    init[1:] += rng.normal(scale=[0.3, 0.3, 0.1], size=(len(truth) - 1, 3))
    info = np.tile([50.0, 50.0, 100.0], (len(a), 1))
    x, cost, _ = optimize_pose_graph(init, a, b, z, info, np.zeros(len(a), bool), huber=1.0, max_iterations=50)
    np.testing.assert_allclose(x[:, :2], truth[:, :2], atol=1e-6)
    np.testing.assert_allclose(wrap_angle(x[:, 2] - truth[:, 2]), 0, atol=1e-7)
    assert cost < 1e-9


def test_huber_limits_a_wrong_loop_closure():
    truth = _ring()
    a, b, z = _edges(truth, extra=[(0, 6)])
    z[-1, :2] += [1.5, -1.0]  # the (0, 6) closure is wrong by 1.8 m
    info = np.tile([50.0, 50.0, 100.0], (len(a), 1))
    robust = np.zeros(len(a), bool)
    robust[-1] = True
    errs = []
    for huber in (1e6, 1.0):
        x, _, _ = optimize_pose_graph(truth, a, b, z, info, robust, huber=huber, max_iterations=100)
        errs.append(np.abs(x[:, :2] - truth[:, :2]).max())
    assert errs[0] > 0.1
    assert errs[1] < 0.2 * errs[0]


def test_dcs_switches_a_wrong_loop_closure_off():
    truth = _ring()
    a, b, z = _edges(truth, extra=[(0, 6), (3, 9)])
    z[-2, :2] += [1.5, -1.0]  # the (0, 6) closure is wrong by 1.8 m; (3, 9) is right
    info = np.tile([50.0, 50.0, 100.0], (len(a), 1))
    robust = np.zeros(len(a), bool)
    robust[-2:] = True
    x_h, _, _ = optimize_pose_graph(truth, a, b, z, info, robust, huber=1.0, max_iterations=100)
    x_d, cost, w = optimize_pose_graph(x_h, a, b, z, info, robust, huber=1.0, max_iterations=100, dcs_phi=1.0)
    err_h = np.abs(x_h[:, :2] - truth[:, :2]).max()
    err_d = np.abs(x_d[:, :2] - truth[:, :2]).max()
    assert err_h > 0.05
    assert err_d < 1e-3 < err_h / 50  # the wrong closure is out, the rest is exact again
    assert w[-2] < 1e-4 and w[-1] == 1.0 and np.all(w[:-2] == 1.0)
    # The switched-off edge costs at most 3 Φ: chi2 = 50² · 1.8² ≫ Φ.
    assert 2.9 < cost < 3.0


def test_dcs_scale_closed_form():
    from tagloc.slam.pose_graph import dcs_scale

    np.testing.assert_allclose(dcs_scale([0.0, 1.0, 3.0, 99.0], 1.0), [1.0, 1.0, 0.5, 0.02])


def test_normal_equations_match_the_sparse_jacobian():
    """The block-assembled JᵀWJ and JᵀWr equal those of the explicit Jacobian, on a ring with two closures."""
    import scipy.sparse as sp

    from tagloc.slam.pose_graph import _jacobian, _NormalEquations, _residuals

    rng = np.random.default_rng(5)
    truth = _ring()
    a, b, z = _edges(truth, extra=[(0, 6), (3, 9), (9, 3)])
    x = truth + rng.normal(scale=[0.2, 0.2, 0.1], size=truth.shape)
    info = rng.uniform(5.0, 50.0, size=(len(a), 3))
    w = rng.uniform(0.1, 1.0, size=len(a))
    r, trig = _residuals(x, a, b, z, info)
    normal = _NormalEquations(a, b, len(x))
    data, grad = normal.assemble(info, r, trig, w)
    hess = sp.csc_matrix((data, normal.indices, normal.indptr), shape=(normal.size, normal.size)).toarray()
    jw = sp.diags(np.repeat(np.sqrt(w), 3)) @ _jacobian(x, a, b, info, trig, len(x))
    np.testing.assert_allclose(hess, (jw.T @ jw).toarray()[3:, 3:], atol=1e-9)
    np.testing.assert_allclose(grad, (jw.T @ (np.repeat(np.sqrt(w), 3) * r.ravel()))[3:], atol=1e-9)
    # The step with the reused ordering (second solve) equals the one with a fresh ordering (first).
    first = normal.solve(data, grad, 1e-3)
    np.testing.assert_allclose(normal.solve(data, grad, 1e-3), first, atol=1e-9)
    np.testing.assert_allclose(first, np.linalg.solve(hess + np.diag(1e-3 * np.diag(hess) + 1e-9), -grad), atol=1e-8)
