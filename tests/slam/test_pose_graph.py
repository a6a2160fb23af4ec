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


def _drifting_loop(intra_sigmas, n=630, step=0.2, radius=20.0, drift=3e-4, per=60):
    """The mapper's graph of a circular drive whose local SLAM drifts 3e-4 rad per node (3.65 m open at the end).

    Nodes 0…n-1, then one submap per ``per`` nodes holding 2·per nodes (the overlap of local SLAM),
    consecutive-node edges (1 cm, 0.3°), and ten exact closures of the last nodes into submap 0.
    """
    from tagloc.geometry import compose

    th = np.arange(n) * step / radius
    truth = np.column_stack([radius * np.sin(th), radius * (1 - np.cos(th)), th])
    inc = relative(truth[:-1], truth[1:])
    inc[:, 2] += drift
    local = [truth[0]]
    for d in inc:
        local.append(compose(local[-1], d))
    local = np.array(local)
    starts = list(range(0, n, per))
    t_odom = [100.0, 100.0, 1 / np.radians(0.3)]
    t_ns = [1 / intra_sigmas[0], 1 / intra_sigmas[0], 1 / intra_sigmas[1]]
    edges = [(i - 1, i, relative(local[i - 1], local[i]), t_odom, False) for i in range(1, n)]
    edges += [(n + s, i, relative(local[s0], local[i]), t_ns, False)
              for s, s0 in enumerate(starts) for i in range(s0, min(s0 + 2 * per, n))]
    edges += [(n, i, relative(truth[0], truth[i]), [50.0, 50.0, 1 / np.radians(0.5)], True)
              for i in range(n - 40, n, 4)]
    a, b, z, info, robust = (np.array(v) for v in zip(*edges, strict=True))
    return truth, np.concatenate([local, local[starts]]), a, b, z, info, robust


def test_loose_node_submap_sigmas_let_dcs_keep_a_verified_loop():
    """With 2 cm / 0.5° node-submap edges DCS switches a 3.65 m loop's correct closures off; 10 cm / 2° closes it."""
    ends = {}
    for sigmas in ((0.02, np.radians(0.5)), (0.1, np.radians(2.0))):
        truth, x0, a, b, z, info, robust = _drifting_loop(sigmas)
        assert np.hypot(*(x0[629, :2] - truth[629, :2])) > 3.5
        x, _, _ = optimize_pose_graph(x0, a, b, z, info, robust, 3.0, 20)
        x, _, w = optimize_pose_graph(x, a, b, z, info, robust, 3.0, 20, dcs_phi=9.0)
        ends[sigmas[0]] = (np.hypot(*(x[629, :2] - truth[629, :2])), np.sqrt(w[robust]))
    assert ends[0.02][0] > 3.0 and ends[0.02][1].max() < 0.01  # all ten switched off, the loop open
    assert ends[0.1][0] < 0.05 and ends[0.1][1].min() == 1.0  # all on, closed to 2 cm (measured)
