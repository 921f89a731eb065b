"""Shared test helpers: seeded random poses, quaternion comparison up to sign, a dask executor."""

import contextlib

import numpy as np
import pytest

from pitrepro import quaternion as Q


def assert_quaternions_close(a, b, atol=1e-9):
    """Assert that unit quaternions ``a`` and ``b`` (shape (4,) or (N, 4)) are equal up to sign."""
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    np.testing.assert_allclose(a, b, atol=atol, rtol=0)


def random_rigid_motion(rng):
    """A random rigid motion ``(R (3,3), t (3,), q (4,))`` with translation in a 1 m cube."""
    q = Q.random(rng)
    return Q.matrix_from_quaternion(q), rng.uniform(-1.0, 1.0, 3), q


def transform_trajectory(positions, quaternions, rotation_q, translation):
    """Apply the rigid motion ``G = (rotation_q, translation)`` to a pose trajectory: ``G T(k)``."""
    return Q.rotate(rotation_q, positions) + translation, Q.multiply(rotation_q, quaternions)


def random_invariances(rng, n, dt):
    """Smooth random invariances: ``nu`` (n,) positive and ``omega`` (n, 3), sums of a few sinusoids."""
    t = np.arange(n) * dt
    nu = 0.05 + 0.03 * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
    omega = np.stack([rng.uniform(-1, 1) * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
                      for _ in range(3)], axis=1)
    return nu, omega


@contextlib.contextmanager
def dask_executor():
    """A ``concurrent.futures`` executor of a local dask cluster: 2 worker processes of one thread (skips the test
    without ``distributed``)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as client:
        yield client.get_executor()
