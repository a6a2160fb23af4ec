import numpy as np

from tagloc.maps import OccupancyGrid, distance_field, raycast


def room(res=0.05, w_m=4.0, h_m=3.0):
    """A rectangular room: free inside [0, w] x [0, h], one-cell walls outside, origin at (-res, -res)."""
    w, h = int(round(w_m / res)) + 2, int(round(h_m / res)) + 2
    data = np.zeros((h, w), np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    return OccupancyGrid(data, res, (-res, -res, 0.0))


def analytic_room_range(x, y, a, w, h):
    dx, dy = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, (w - x) / dx, np.where(dx < 0, -x / dx, np.inf))
        ty = np.where(dy > 0, (h - y) / dy, np.where(dy < 0, -y / dy, np.inf))
    return np.minimum(tx, ty)


def test_raycast_equals_analytic_distance_in_rectangular_room():
    g = room()
    rng = np.random.default_rng(3)
    x = rng.uniform(0.2, 3.8, 500)
    y = rng.uniform(0.2, 2.8, 500)
    a = rng.uniform(-np.pi, np.pi, 500)
    got = raycast(g, x, y, a, 20.0)
    np.testing.assert_allclose(got, analytic_room_range(x, y, a, 4.0, 3.0), atol=1e-9)


def test_raycast_axis_aligned_and_max_range():
    g = room()
    np.testing.assert_allclose(raycast(g, 1.0, 1.0, [0.0, np.pi / 2, np.pi, -np.pi / 2], 20.0), [3, 2, 1, 1])
    assert np.isinf(raycast(g, 1.0, 1.0, 0.0, 2.5))
    assert raycast(g, -0.02, 1.0, 0.0, 10.0) == 0.0  # starts inside a wall


def test_distance_field_hand_built_grid():
    data = np.zeros((5, 5), np.int8)
    data[2, 2] = 100
    d = distance_field(OccupancyGrid(data, 1.0), max_dist=2.0)
    expected = np.array(
        [
            [2.0, np.sqrt(5), 2.0, np.sqrt(5), 2.0],
            [np.sqrt(5), np.sqrt(2), 1.0, np.sqrt(2), np.sqrt(5)],
            [2.0, 1.0, 0.0, 1.0, 2.0],
            [np.sqrt(5), np.sqrt(2), 1.0, np.sqrt(2), np.sqrt(5)],
            [2.0, np.sqrt(5), 2.0, np.sqrt(5), 2.0],
        ]
    )
    np.testing.assert_allclose(d, np.minimum(expected, 2.0), rtol=1e-6)


def test_distance_field_equals_scipys_exact_transform_on_random_grids():
    """The bounded numba transform against scipy's exact EDT (the reference), capped, on 40 random grids."""
    from scipy import ndimage

    from tagloc.maps.distance import cap_cells, squared_cell_distances

    rng = np.random.default_rng(8380)
    for _ in range(40):
        h, w = (int(v) for v in rng.integers(1, 70, 2))
        occ = rng.random((h, w)) < rng.choice([0.0, 0.003, 0.05, 0.4])
        res, max_dist = float(rng.choice([0.05, 0.1, 1.0])), float(rng.uniform(0.05, 3.0))
        ref = ndimage.distance_transform_edt(~occ) if occ.any() else np.full((h, w), np.inf)
        cap = cap_cells(max_dist, res)
        np.testing.assert_array_equal(squared_cell_distances(occ, cap), np.minimum(np.rint(ref**2), cap * cap))
        data = np.where(occ, 100, 0).astype(np.int8)
        got = distance_field(OccupancyGrid(data, res), max_dist)
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, np.minimum(ref * res, max_dist), rtol=1e-6)
