"""SE(2) and SE(3) helpers against hand-computed cases, matrices, round trips and the SE(2) projection."""

import numpy as np
import pytest

from tagloc.geometry import (
    compose,
    inverse,
    invert,
    matrix_from_rpy,
    pose_from_matrix,
    relative,
    rotation_from_rvec,
    rpy_from_matrix,
    rvec_from_rotation,
    se2_from_transform,
    se2_matrix,
    transform_from_se2,
    transform_from_xyzrpy,
    wrap_angle,
)


def test_compose_hand_case():
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([1.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(compose(a, b), [1.0, 3.0, -np.pi], atol=1e-12)


def test_inverse_and_relative_agree_with_matrices():
    rng = np.random.default_rng(8380)
    for _ in range(50):
        a = rng.uniform(-5, 5, 3)
        b = rng.uniform(-5, 5, 3)
        m = np.linalg.inv(se2_matrix(a)) @ se2_matrix(b)
        expected = pose_from_matrix(m)
        got = relative(a, b)
        np.testing.assert_allclose(got[:2], expected[:2], atol=1e-12)
        assert abs(wrap_angle(got[2] - expected[2])) < 1e-12
        np.testing.assert_allclose(compose(a, inverse(a)), [0, 0, 0], atol=1e-12)


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert a.min() >= -np.pi and a.max() < np.pi


def test_se3_hand_cases():
    # Yaw 90°: x -> y. A point 1 m ahead of a frame at (1, 2, 3) yawed 90° is at (1, 3, 3).
    t = transform_from_xyzrpy(1, 2, 3, 0, 0, np.pi / 2)
    assert np.allclose(t @ [1, 0, 0, 1], [1, 3, 3, 1])
    # Roll 90° about x: y -> z.
    assert np.allclose(matrix_from_rpy(np.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1])
    # Pitch 90° about y: z -> x.
    assert np.allclose(matrix_from_rpy(0, np.pi / 2, 0) @ [0, 0, 1], [1, 0, 0])
    # Composition: yaw 90° then 1 m forward = (0, 1); inverse maps it back.
    a = transform_from_xyzrpy(0, 0, 0, 0, 0, np.pi / 2)
    b = transform_from_xyzrpy(1, 0, 0, 0, 0, 0)
    assert np.allclose((a @ b)[:3, 3], [0, 1, 0])
    assert np.allclose(invert(a @ b) @ (a @ b), np.eye(4))


def test_rpy_and_rvec_round_trip():
    rng = np.random.default_rng(21)
    for _ in range(50):
        rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        r = matrix_from_rpy(*rpy)
        assert np.allclose(rpy_from_matrix(r), rpy, atol=1e-9)
        assert np.allclose(rotation_from_rvec(rvec_from_rotation(r)), r, atol=1e-9)
    flip = matrix_from_rpy(np.pi, 0, 0)
    assert np.allclose(rotation_from_rvec(rvec_from_rotation(flip)), flip, atol=1e-9)


def test_se2_projection_matches_planar_composition():
    rng = np.random.default_rng(22)
    for _ in range(20):
        p, q = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        t = transform_from_se2(p) @ transform_from_se2(q, z=0.7)
        assert se2_from_transform(t) == pytest.approx(compose(p, q), abs=1e-12)


def test_single_pose_path_equals_the_broadcast_path():
    """compose/inverse of one pose (the float fast path) give bit for bit the batched numpy result."""
    from tagloc.geometry import compose, inverse

    rng = np.random.default_rng(3)
    a = rng.uniform([-50, -50, -10], [50, 50, 10], size=(500, 3))
    b = rng.uniform([-50, -50, -10], [50, 50, 10], size=(500, 3))
    assert np.array_equal(np.array([compose(p, q) for p, q in zip(a, b, strict=True)]), compose(a, b))
    assert np.array_equal(np.array([inverse(p) for p in a]), inverse(a))
