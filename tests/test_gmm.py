"""GaussianMixture.transformed: the pose-prior convention (position, object-frame angles, rotation vector)."""

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.search import GaussianMixture
from pitrepro.search.gmm import left_jacobian


def random_transform(rng, max_angle=np.pi):
    T = np.eye(4)
    axis = rng.normal(size=3)
    angle = rng.uniform(0, max_angle)
    T[:3, :3] = Q.matrix_from_quaternion(Q.from_rotation_vector(axis / np.linalg.norm(axis) * angle))
    T[:3, 3] = rng.uniform(-0.3, 0.3, 3)
    return T


def pose_gmm(rng, m=3, spread=0.02, max_angle=1.0):
    means = np.hstack([rng.uniform(-0.2, 0.2, (m, 3)), rng.normal(size=(m, 3)) * max_angle / 2])
    A = rng.normal(size=(m, 6, 6)) * spread
    return GaussianMixture(np.full(m, 1 / m), means, A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(6))


def move_poses(T, x):
    """Exact rigid motion of pose samples (position, rotation vector)."""
    q = Q.multiply(np.tile(Q.quaternion_from_matrix(T[:3, :3]), (len(x), 1)), Q.from_rotation_vector(x[:, 3:]))
    return np.hstack([x[:, :3] @ T[:3, :3].T + T[:3, 3], Q.to_rotation_vector(q)])


def test_left_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for r in [rng.normal(size=3), np.array([1e-6, -2e-6, 0.0]), np.array([0.0, 0.0, 2.5])]:
        J = left_jacobian(r)
        h = 1e-6
        for k in range(3):
            dr = np.zeros(3)
            dr[k] = h
            # exp(r + dr) exp(r)^-1 = exp(J dr)
            dq = Q.multiply(Q.from_rotation_vector(r + dr), Q.conjugate(Q.from_rotation_vector(r)))
            assert np.allclose(Q.to_rotation_vector(dq) / h, J[:, k], atol=1e-5)


def test_rotation_vector_means_move_exactly_and_compose():
    rng = np.random.default_rng(1)
    g = pose_gmm(rng)
    T1, T2 = random_transform(rng), random_transform(rng)
    h = g.transformed(T1)
    assert np.allclose(h.means, move_poses(T1, g.means), atol=1e-12)
    # orientation coordinates do rotate (the bug: they were left as they were)
    assert np.max(np.abs(h.means[:, 3:] - g.means[:, 3:])) > 0.1
    both = h.transformed(T2)
    direct = g.transformed(T2 @ T1)
    assert np.allclose(both.means, direct.means, atol=1e-10)
    assert np.allclose(both.covariances, direct.covariances, atol=1e-10)
    identity = g.transformed(np.eye(4))
    assert np.allclose(identity.means, g.means) and np.allclose(identity.covariances, g.covariances)


def test_rotation_vector_covariance_matches_moved_samples():
    rng = np.random.default_rng(2)
    means = np.array([[0.1, -0.05, 0.2, 0.3, -0.4, 0.8]])
    L = np.diag([0.01, 0.02, 0.005, 0.03, 0.02, 0.04])
    L[4, 3] = 0.01
    g = GaussianMixture([1.0], means, (L @ L.T)[None])
    T = random_transform(rng)
    h = g.transformed(T)
    moved = move_poses(T, g.sample(np.random.default_rng(3), 200_000))
    assert np.allclose(moved.mean(axis=0), h.means[0], atol=2e-3)
    assert np.allclose(np.cov(moved.T), h.covariances[0], atol=2e-5, rtol=0.05)
    # the pdf of the moved mixture at moved points follows the moved samples' density (positions exactly)
    x = g.sample(np.random.default_rng(4), 20)
    assert np.allclose(h.pdf(move_poses(T, x)), g.pdf(x), rtol=0.05)


def test_object_frame_angles_are_invariant_and_positions_move():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(2, 4, 4)) * 0.02
    g = GaussianMixture([0.4, 0.6], rng.normal(size=(2, 4)) * 0.1, A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(4))
    T = random_transform(rng)
    h = g.transformed(T)
    assert np.allclose(h.means[:, 3], g.means[:, 3])
    assert np.allclose(h.means[:, :3], g.means[:, :3] @ T[:3, :3].T + T[:3, 3])
    x = g.sample(np.random.default_rng(6), 50)
    moved = np.hstack([x[:, :3] @ T[:3, :3].T + T[:3, 3], x[:, 3:]])
    assert np.allclose(h.pdf(moved), g.pdf(x))
    g6 = pose_gmm(rng)
    assert np.allclose(g6.transformed(T, orientation="object").means[:, 3:], g6.means[:, 3:])


@pytest.mark.parametrize("d, orientation, T, match", [
    (4, "rotation_vector", np.eye(4), "d = 6"),
    (6, "euler", np.eye(4), "orientation"),
    (6, "auto", np.eye(3), "shape"),
    (6, "auto", np.diag([1.0, 1.0, -1.0, 1.0]), "determinant"),
    (6, "auto", np.full((4, 4), np.nan), "finite"),
])
def test_transformed_rejects_bad_input(d, orientation, T, match):
    g = GaussianMixture([1.0], np.zeros((1, d)), np.eye(d)[None] * 0.01)
    with pytest.raises(ValueError, match=match):
        g.transformed(T, orientation=orientation)
