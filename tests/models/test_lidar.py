"""Laser models against hand-derived values; the fast ray tracer against the exact DDA."""

import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.maps import OccupancyGrid, cast_ray
from tagloc.maps.distance import table_in_place
from tagloc.maps.raycast import blocking_mask
from tagloc.models import BeamModel, LaserSetup, LikelihoodFieldModel, LikelihoodFieldProbModel
from tagloc.models.beam import box_clearance, trace_rays
from tagloc.models.likelihood import surface_distance_field

Z_HIT, Z_RAND, SIGMA, RMAX, MAX_DIST = 0.8, 0.2, 1.0, 5.0, 3.0
REL = 1e-6  # the distance field is float32


def _grid5():
    """5 × 5 cells of 1 m, one obstacle at row 2, col 2 (centre (2.5, 2.5) m)."""
    data = np.zeros((5, 5), np.int8)
    data[2, 2] = 100
    return OccupancyGrid(data, 1.0, (0.0, 0.0, 0.0))


def _laser(angles=(0.0, math.pi / 2), pose=(0.0, 0.0, 0.0)):
    return LaserSetup(np.array(angles), pose, 0.1, RMAX, 2)


def _pz(d):
    return Z_HIT * math.exp(-d * d / (2 * SIGMA**2)) + Z_RAND / RMAX


def test_likelihood_field_on_a_hand_built_5x5_grid():
    model = LikelihoodFieldModel(_grid5(), _laser(), z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA,
                                 likelihood_max_dist=MAX_DIST)
    pose = np.array([[0.5, 2.5, 0.0]])
    w = np.ones(1)
    # beam 0 ends at (2.5, 2.5), on the obstacle; beam 1 at (0.5, 3.5), sqrt(5) m from it
    model.weigh(pose, 1, w, np.array([2.0, 1.0]))
    assert w[0] == pytest.approx(1 + _pz(0.0) ** 3 + _pz(math.sqrt(5.0)) ** 3, rel=REL)


def test_likelihood_field_prob_is_the_product_and_off_map_uses_the_cap():
    model = LikelihoodFieldProbModel(_grid5(), _laser(), z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA,
                                     likelihood_max_dist=MAX_DIST, do_beamskip=False, beam_skip_distance=0.5,
                                     beam_skip_threshold=0.3, beam_skip_error_threshold=0.9, max_particles=4)
    pose = np.array([[0.5, 2.5, 0.0]])
    w = np.ones(1)
    # beam 1 now ends at (0.5, 6.5), off the map: z = laser_likelihood_max_dist
    log_scale = model.weigh(pose, 1, w, np.array([2.0, 4.0]))
    assert w[0] * math.exp(log_scale) == pytest.approx(_pz(0.0) * _pz(MAX_DIST), rel=REL)


def test_laser_pose_in_base_is_applied():
    model = LikelihoodFieldModel(_grid5(), _laser(pose=(1.0, 0.0, math.pi / 2)), z_hit=Z_HIT, z_rand=Z_RAND,
                                 sigma_hit=SIGMA, likelihood_max_dist=MAX_DIST)
    # base at (1.5, 0.5) heading +x; laser 1 m ahead at (2.5, 0.5) looking +y; beam 0 range 2 → (2.5, 2.5)
    w = np.ones(1)
    model.weigh(np.array([[1.5, 0.5, 0.0]]), 1, w, np.array([2.0, 2.0]))
    # beam 1 (laser bearing +90°) points along −x: ends at (0.5, 0.5), sqrt(8) m from the obstacle
    assert w[0] == pytest.approx(1 + _pz(0.0) ** 3 + _pz(math.sqrt(8.0)) ** 3, rel=REL)


def test_scan_cleaning_follows_ros_rules():
    laser = LaserSetup(np.linspace(-1, 1, 7), (0.0, 0.0, 0.0), 0.1, RMAX, 4)
    assert laser.step == 2 and laser.used(laser.step).tolist() == [0, 2, 4, 6]
    obs, bearings = laser.clean(np.array([np.nan, 0, 0.05, 0, np.inf, 0, 7.0]), laser.step)
    assert obs.tolist() == [RMAX, RMAX, RMAX]  # short → max, inf → max, above max → max
    np.testing.assert_allclose(bearings, np.linspace(-1, 1, 7)[[2, 4, 6]])
    obs, _ = laser.clean(np.array([1.0, 0, -np.inf, 0, 2.5, 0, 3.0]), laser.step)
    assert obs.tolist() == [1.0, RMAX, 2.5, 3.0]


def test_beam_steps_of_1081_ranges_like_ros():
    # amcl_laser.cpp: BeamModel/LikelihoodFieldModel step (B − 1)/(max − 1), LikelihoodFieldModelProb ceil(B / max)
    for max_beams, n_field, n_prob in ((60, 61, 57), (180, 181, 155), (30, 30, 30)):
        laser = LaserSetup(np.zeros(1081), (0, 0, 0), 0.0, 10.0, max_beams)
        assert laser.used(laser.step).size == n_field
        assert laser.used(laser.prob_step).size == n_prob
        assert laser.prob_step == math.ceil(1081 / max_beams)


def test_each_field_model_weighs_the_beams_of_its_own_step():
    # 9 ranges, laser_max_beams 4: likelihood_field step 8 // 3 = 2 (beams 0, 2, 4, 6, 8),
    # likelihood_field_prob step ceil(9 / 4) = 3 (beams 0, 3, 6)
    angles = np.zeros(9)
    angles[[2, 8]] = math.pi / 2
    laser = LaserSetup(angles, (0.0, 0.0, 0.0), 0.1, RMAX, 4)
    ranges = np.where(angles == 0.0, 2.0, 1.0)  # from (0.5, 2.5): on the obstacle, or sqrt(5) m from it
    pose = np.array([[0.5, 2.5, 0.0]])
    field = LikelihoodFieldModel(_grid5(), laser, z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA,
                                 likelihood_max_dist=MAX_DIST)
    w = np.ones(1)
    field.weigh(pose, 1, w, ranges)
    assert w[0] == pytest.approx(1 + 3 * _pz(0.0) ** 3 + 2 * _pz(math.sqrt(5.0)) ** 3, rel=REL)
    prob = LikelihoodFieldProbModel(_grid5(), laser, z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA,
                                    likelihood_max_dist=MAX_DIST, do_beamskip=False, beam_skip_distance=0.5,
                                    beam_skip_threshold=0.3, beam_skip_error_threshold=0.9, max_particles=1)
    w = np.ones(1)
    log_scale = prob.weigh(pose, 1, w, ranges)
    assert w[0] * math.exp(log_scale) == pytest.approx(_pz(0.0) ** 3, rel=REL)


def test_scan_with_wrong_beam_count_is_one_line_input_error():
    with pytest.raises(InputError, match="scan has 3 ranges, the laser config .* has 2") as info:
        _laser().clean(np.ones(3), 1)
    assert "\n" not in str(info.value)


def test_surface_field_measures_depth_into_solid_blocks():
    data = np.zeros((7, 7), np.int8)
    data[1:6, 1:6] = 100
    d = surface_distance_field(OccupancyGrid(data, 1.0), 10.0)
    assert d[3, 3] == 2.0 and d[2, 3] == 1.0 and d[1, 1] == 0.0 and d[0, 0] == pytest.approx(math.sqrt(2))


def test_table_in_place_is_the_lookup_in_the_distances_own_memory():
    d2 = np.random.default_rng(2).integers(0, 1682, (37, 53)).astype(np.int32)
    lut = np.sqrt(np.arange(1682.0)) * 0.05
    expect = lut.astype(np.float32)[d2]
    table = table_in_place(d2, lut)
    assert table.dtype == np.float32 and np.shares_memory(table, d2)
    np.testing.assert_array_equal(table, expect)


def test_fast_tracer_equals_exact_dda_on_a_cluttered_map():
    rng = np.random.default_rng(5)
    data = np.where(rng.random((60, 80)) < 0.04, 100, 0).astype(np.int8)
    data[10:14, 20:50] = 100
    data[30:50, 60:62] = -1
    grid = OccupancyGrid(data, 0.05)
    blocked = blocking_mask(grid)
    clearance = box_clearance(blocked)
    nb = 97
    out, t, idx = np.empty(nb), np.empty(nb), np.empty(nb, np.int64)
    for _ in range(40):
        gx, gy = rng.uniform(0, 80), rng.uniform(0, 60)
        ang = rng.uniform(-math.pi, math.pi, nb)
        dxs, dys = np.cos(ang), np.sin(ang)
        trace_rays(blocked, clearance, gx, gy, dxs, dys, 70.0, out, t, idx)
        ref = np.array([cast_ray(blocked, gx, gy, dxs[i], dys[i], 70.0) for i in range(nb)])
        assert (np.isinf(out) == np.isinf(ref)).all()
        np.testing.assert_allclose(out[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-9)


def test_beam_model_in_a_rectangular_room():
    data = np.full((40, 60), 100, np.int8)
    data[1:39, 1:59] = 0  # free interior x ∈ [0.05, 2.95), y ∈ [0.05, 1.95) m
    grid = OccupancyGrid(data, 0.05)
    z = dict(z_hit=0.7, z_short=0.1, z_max=0.1, z_rand=0.1, sigma_hit=0.1, lambda_short=0.5)
    rmax = 4.0
    model = BeamModel(grid, LaserSetup(np.array([0.0, math.pi / 2, math.pi]), (0, 0, 0), 0.0, rmax, 3), **z)
    x, y = 1.0, 0.8
    walls = np.array([2.95 - x, 1.95 - y, x - 0.05])  # exact distances to the wall surfaces
    obs = walls + np.array([0.0, 0.05, -0.2])
    w = np.ones(1)
    model.weigh(np.array([[x, y, 0.0]]), 1, w, obs)
    zz = obs - walls
    pz = (z["z_hit"] * np.exp(-zz**2 / (2 * z["sigma_hit"] ** 2)) + z["z_rand"] / rmax
          + np.where(zz < 0, z["z_short"] * z["lambda_short"] * np.exp(-z["lambda_short"] * obs), 0.0))
    assert w[0] == pytest.approx(1 + np.sum(pz**3), rel=1e-9)


def _prob_model(**kw):
    args = dict(z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA, likelihood_max_dist=MAX_DIST, do_beamskip=True,
                beam_skip_distance=0.5, beam_skip_threshold=0.3, beam_skip_error_threshold=0.9, max_particles=4)
    args.update(kw)
    return LikelihoodFieldProbModel(_grid5(), _laser(), **args)


def test_beam_skipping_drops_beams_no_particle_explains_once_converged():
    poses = np.array([[0.5, 2.5, 0.0], [0.5, 2.4, 0.0]])
    ranges = np.array([2.0, 1.0])  # beam 0 hits the obstacle, beam 1 ends sqrt(5) m from it for both
    model = _prob_model()
    w = np.ones(2)
    m = model.weigh(poses, 2, w, ranges, converged=True)
    assert model.last_skipped == 1
    assert w[0] * math.exp(m) == pytest.approx(_pz(0.0), rel=REL)  # only beam 0
    w = np.ones(2)
    m = model.weigh(poses, 2, w, ranges, converged=False)  # ROS: no skipping before convergence
    assert model.last_skipped == 0
    assert w[0] * math.exp(m) == pytest.approx(_pz(0.0) * _pz(math.sqrt(5.0)), rel=REL)
    w = np.ones(2)
    model = _prob_model(beam_skip_error_threshold=0.4)  # 1 of 2 skipped >= 0.4 · 2: use every beam
    m = model.weigh(poses, 2, w, ranges, converged=True)
    assert model.last_skipped == 0
    assert w[0] * math.exp(m) == pytest.approx(_pz(0.0) * _pz(math.sqrt(5.0)), rel=REL)


def test_beam_skipping_counts_max_range_nan_and_empty_slots_as_ros():
    # 7 ranges, laser_max_beams 5: prob step ceil(7 / 5) = 2, beams 0, 2, 4, 6 and one empty slot.
    # Beam 0 ends on the obstacle for both particles, beam 2 sqrt(5) m from it, beam 4 is max-range,
    # beam 6 NaN. ROS (amcl_laser.cpp LikelihoodFieldModelProb) skips 4 of the 5 slots: beam 2 (no particle
    # near), beams 4 and 6 (no count) and the empty slot.
    angles = np.zeros(7)
    angles[2] = math.pi / 2
    laser = LaserSetup(angles, (0.0, 0.0, 0.0), 0.1, RMAX, 5)
    ranges = np.array([2.0, 9.0, 1.0, 9.0, RMAX, 9.0, np.nan])
    poses = np.array([[0.5, 2.5, 0.0], [0.5, 2.4, 0.0]])

    def weigh(error_threshold):
        model = LikelihoodFieldProbModel(_grid5(), laser, z_hit=Z_HIT, z_rand=Z_RAND, sigma_hit=SIGMA,
                                         likelihood_max_dist=MAX_DIST, do_beamskip=True, beam_skip_distance=0.5,
                                         beam_skip_threshold=0.3, beam_skip_error_threshold=error_threshold,
                                         max_particles=2)
        w = np.ones(2)
        m = model.weigh(poses, 2, w, ranges, converged=True)
        return w[0] * math.exp(m), model.last_skipped

    # 4 < 0.85 · 5: beam 0 alone
    assert weigh(0.85) == (pytest.approx(_pz(0.0), rel=REL), 4)
    # 4 >= 0.75 · 5: too much skipped, every valid beam (0 and 2) is used (counting valid beams only,
    # 1 of 2 skipped, would have skipped beam 2 here)
    assert weigh(0.75) == (pytest.approx(_pz(0.0) * _pz(math.sqrt(5.0)), rel=REL), 0)


@pytest.mark.parametrize("prob", [False, True])
def test_float32_tables_change_the_scan_likelihood_by_less_than_1e5(prob):
    """The per-cell float32 tables against float64 ones built from scipy's exact distance transform."""
    from scipy import ndimage

    rng = np.random.default_rng(8380)
    data = np.where(rng.random((120, 160)) < 0.03, 100, 0).astype(np.int8)
    data[20:24, 30:120] = 100
    grid = OccupancyGrid(data, 0.05)
    angles = np.linspace(-2.35, 2.35, 1081)
    laser = LaserSetup(angles, (0.0, 0.0, 0.0), 0.06, 10.0, 60)
    field = dict(z_hit=0.9, z_rand=0.1, sigma_hit=0.1, likelihood_max_dist=2.0)
    if prob:
        model = LikelihoodFieldProbModel(grid, laser, **field, do_beamskip=False, beam_skip_distance=0.5,
                                         beam_skip_threshold=0.3, beam_skip_error_threshold=0.9, max_particles=500)
    else:
        model = LikelihoodFieldModel(grid, laser, **field)
    poses = np.column_stack([rng.uniform(0.5, 7.5, 500), rng.uniform(0.5, 5.5, 500), rng.uniform(-3, 3, 500)])
    ranges = rng.uniform(0.1, 4.0, 1081)
    ours = model.log_likelihood(poses, ranges)
    dist = np.minimum(ndimage.distance_transform_edt(~grid.occupied) * 0.05, 2.0)
    pz = 0.9 * np.exp(-(dist**2) / (2 * 0.1**2)) + 0.1 / 10.0
    assert model.table.dtype == np.float32
    model.table = np.log(pz) if prob else pz**3
    ref = model.log_likelihood(poses, ranges)
    scale = np.abs(ref).max() if prob else 1.0
    assert np.abs(ours - ref).max() < 1e-5 * scale
    assert np.ptp(ref) > 0.1 * scale  # the poses differ: the comparison is not between constants
