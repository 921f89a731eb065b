"""Quaternion maps against scipy's Rotation, identities, and input checking."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers import assert_quaternions_close
from pitrepro import quaternion as Q

N = 10_000


def _random_rotations(rng):
    """Rotation vectors: generic angles, tiny angles 1e-12…1e-6 rad and angles within 1e-9 of pi."""
    axes = rng.normal(size=(3 * N, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([
        rng.uniform(0.0, np.pi, N),
        10.0 ** rng.uniform(-12, -6, N),
        np.pi - 10.0 ** rng.uniform(-12, -9, N),
    ])
    return axes * angles[:, None], angles


def test_exp_matches_scipy_rotation():
    rotvec, _ = _random_rotations(np.random.default_rng(0))
    ours = Q.exp(0.5 * rotvec)
    theirs = Q.from_xyzw(Rotation.from_rotvec(rotvec).as_quat())
    assert_quaternions_close(ours, theirs, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-15)


def test_log_inverts_exp_including_tiny_and_near_pi_angles():
    rotvec, angles = _random_rotations(np.random.default_rng(1))
    q = Q.from_xyzw(Rotation.from_rotvec(rotvec).as_quat())
    back = Q.to_rotation_vector(q)
    generic = angles < np.pi - 1e-6
    # relative accuracy, also for angles down to 1e-12 rad
    error = np.linalg.norm(back[generic] - rotvec[generic], axis=1) / angles[generic]
    assert error.max() < 1e-9
    # near pi the axis sign is ambiguous: compare the rotations themselves and the angle
    near = ~generic
    np.testing.assert_allclose(np.linalg.norm(back[near], axis=1), angles[near], atol=1e-9)
    assert_quaternions_close(Q.from_rotation_vector(back[near]), q[near], atol=1e-9)


def test_log_same_for_q_and_minus_q():
    q = Q.random(np.random.default_rng(2), 1000)
    np.testing.assert_array_equal(Q.log(q), Q.log(-q))
    assert np.all(np.linalg.norm(Q.log(q), axis=1) <= np.pi / 2 + 1e-15)


def test_log_exp_roundtrip_inside_half_ball():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(N, 3))
    v *= (rng.uniform(0, np.pi / 2, N) / np.linalg.norm(v, axis=1))[:, None]
    np.testing.assert_allclose(Q.log(Q.exp(v)), v, atol=1e-12)


def test_products_and_matrices_match_scipy():
    rng = np.random.default_rng(4)
    a, b = Q.random(rng, 1000), Q.random(rng, 1000)
    ra, rb = Rotation.from_quat(Q.to_xyzw(a)), Rotation.from_quat(Q.to_xyzw(b))
    assert_quaternions_close(Q.multiply(a, b), Q.from_xyzw((ra * rb).as_quat()), atol=1e-12)
    np.testing.assert_allclose(Q.matrix_from_quaternion(a), ra.as_matrix(), atol=1e-12)
    assert_quaternions_close(Q.quaternion_from_matrix(ra.as_matrix()), a, atol=1e-12)
    v = rng.normal(size=(1000, 3))
    np.testing.assert_allclose(Q.rotate(a, v), ra.apply(v), atol=1e-12)
    identity = Q.multiply(a, Q.conjugate(a))
    np.testing.assert_allclose(identity, np.tile([1.0, 0, 0, 0], (1000, 1)), atol=1e-15)


def test_quaternion_from_matrix_near_half_turns():
    # rotations by pi about the axes and close to them exercise every branch of the conversion
    for axis in np.eye(3):
        for angle in (np.pi, np.pi - 1e-7):
            R = Rotation.from_rotvec(axis * angle).as_matrix()
            assert_quaternions_close(Q.quaternion_from_matrix(R), Q.from_rotation_vector(axis * angle), atol=1e-9)


@pytest.mark.parametrize(
    "call",
    [
        lambda: Q.multiply([1, 0, 0], [1, 0, 0, 0]),
        lambda: Q.exp([np.nan, 0, 0]),
        lambda: Q.log(np.ones((2, 3))),
        lambda: Q.normalize([0, 0, 0, 0]),
        lambda: Q.check_unit([1.01, 0, 0, 0]),
        lambda: Q.quaternion_from_matrix(np.eye(4)),
        lambda: Q.rotate([1, 0, 0, 0], [np.inf, 0, 0]),
    ],
)
def test_bad_input_raises(call):
    with pytest.raises(ValueError):
        call()


def test_check_unit_normalises_small_deviations():
    q = np.array([1.0005, 0, 0, 0])
    np.testing.assert_allclose(Q.check_unit(q), [1, 0, 0, 0])
    with pytest.raises(ValueError, match="unit quaternion"):
        Q.check_unit([1.002, 0, 0, 0])


def test_scalar_kernels_match_the_vectorised_maps():
    rng = np.random.default_rng(11)
    for _ in range(50):
        a, b = Q.random(rng), Q.random(rng)
        v = rng.normal(size=3)
        assert np.allclose(Q.qmul(a, b), Q.multiply(a, b), atol=1e-14)
        assert np.allclose(Q.qrot(a, v), Q.rotate(a, v), atol=1e-13)
        assert np.allclose(Q.qmul(a, Q.qconj(a)), [1.0, 0.0, 0.0, 0.0], atol=1e-14)


def test_matrix_of_one_quaternion_is_the_batchs_row_bit_for_bit():
    """One quaternion takes a scalar path; it computes the same products as the batch, so the same bits."""
    q = np.random.default_rng(11).normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    batch = Q.matrix_from_quaternion(q)
    single = np.array([Q.matrix_from_quaternion(row) for row in q])
    assert single.shape == (500, 3, 3)
    np.testing.assert_array_equal(single, batch)
    with pytest.raises(ValueError, match="NaN"):
        Q.matrix_from_quaternion(np.array([1.0, np.nan, 0.0, 0.0]))
