"""Shared test helpers: seeded random poses, quaternion comparison up to sign, a dask executor, a bulb pressed
into its casing."""

import contextlib
import os
import shutil
from pathlib import Path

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


def press_bulb(geometry=None, angle_deg=0.0, lateral_mm=0.0, plate=None, steps=1200):
    """The FR3 holds the bulb of ``geometry`` (default :class:`pitrepro.sim.bulb.BulbGeometry`) on the casing axis,
    pins 10 mm above the mouth, turned by ``angle_deg`` from the slots and shifted by ``lateral_mm`` along the
    casing's y axis, and presses it along the axis with a soft spring; returns the lock states every 100 steps."""
    from pitrepro.control import AdaptiveImpedanceController, AICParameters
    from pitrepro.sim.bulb import BulbGeometry, bulb, lock_state
    from pitrepro.sim.casing import PlatePose, add_casing
    from pitrepro.sim.world import World, WorldConfig

    plate = PlatePose(inclination=0.3, tilt_azimuth=0.5, yaw=1.0) if plate is None else plate
    world = World(WorldConfig(tool=bulb(BulbGeometry() if geometry is None else geometry)))
    try:
        casing = add_casing(world.client, plate)
        C = casing.frame()
        q = Q.multiply(Q.quaternion_from_matrix(C[:3, :3]), Q.from_rotation_vector([np.radians(angle_deg), 0, 0]))
        offset = 1e-3 * lateral_mm * C[:3, 1]
        world.reset_tcp(C[:3, 3] - 0.010 * C[:3, 0] + offset, q)
        aic = AICParameters(variable_stiffness=False, k_p_max=[300.0, 500.0, 500.0], k_o_max=[5.0, 0.5, 0.5])
        controller = AdaptiveImpedanceController(aic, world.robot.torque_limits, world.robot.dt)
        target = C[:3, 3] + 0.006 * C[:3, 0] + offset
        states = []
        for k in range(steps):
            state = world.robot.read()
            state.wrench = state.wrench - world.tool_gravity_wrench(state.quaternion)
            world.robot.command(controller.torques(state, target, q))
            world.robot.step()
            if k % 100 == 99:
                position, quaternion = world.tool_pose()
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = Q.matrix_from_quaternion(quaternion), position
                states.append(lock_state(T, casing.frame()))
        return states
    finally:
        world.close()


# Chromium as root in a container, with nothing that phones home; the two last flags turn the network off even
# for requests that bypass the offline emulation (every host resolves to nothing, every connection to a dead proxy)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-sync",
                 "--disable-background-networking", "--disable-component-update",
                 "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=http://127.0.0.1:9"]


def chromium_executable() -> str | None:
    for candidate in (os.environ.get("PITREPRO_CHROMIUM"), shutil.which("chromium"),
                      shutil.which("chromium-browser"), "/usr/lib/chromium/chromium"):
        if candidate and Path(candidate).exists():
            return candidate
    return None
