"""The FR3's own model (pitrepro.sim.kinematics) against PyBullet's, and its identities."""

import numpy as np
import pybullet as p
import pytest

from pitrepro import quaternion as Q
from pitrepro.sim import fr3
from pitrepro.sim.kinematics import ChainModel
from pitrepro.sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def world():
    w = World(WorldConfig(tool="ring", grasp_offset_position=(0.001, -0.002, 0.0005),
                          grasp_offset_rpy=(0.02, -0.01, 0.03)))
    yield w
    w.close()


def _random_q(rng):
    return rng.uniform(fr3.JOINT_LIMITS_LOWER, fr3.JOINT_LIMITS_UPPER)


def test_model_matches_pybullet(world):
    rng = np.random.default_rng(3)
    c, r = world.client, world.robot_id
    zeros = [0.0] * 7
    com_q = Q.from_xyzw(p.getDynamicsInfo(r, fr3.HAND_LINK, physicsClientId=c)[4])
    point = Q.rotate(Q.conjugate(com_q), world.model.tcp_p).tolist()
    for _ in range(50):
        q, dq = _random_q(rng), rng.normal(size=7)
        position, quaternion, jacobian, twist, gravity = world.model.state(q, dq)
        jl, ja = p.calculateJacobian(r, fr3.HAND_LINK, point, q.tolist(), dq.tolist(), zeros, physicsClientId=c)
        np.testing.assert_allclose(jacobian, np.vstack([jl, ja]), atol=1e-12)
        np.testing.assert_allclose(twist, jacobian @ dq, atol=1e-12)
        g = np.array(p.calculateInverseDynamics(r, q.tolist(), zeros, zeros, physicsClientId=c))
        np.testing.assert_allclose(gravity, g, rtol=1e-12, atol=1e-12 * np.abs(g).max())
        M = np.array(p.calculateMassMatrix(r, q.tolist(), physicsClientId=c))
        np.testing.assert_allclose(world.model.mass_matrix(q), M, atol=1e-9 * np.abs(M).max())
        world.reset(q)
        ls = p.getLinkState(r, fr3.HAND_LINK, computeForwardKinematics=1, physicsClientId=c)
        link_q = Q.from_xyzw(ls[5])  # PyBullet reports the link pose in single precision
        np.testing.assert_allclose(position, np.array(ls[4]) + Q.rotate(link_q, world.model.tcp_p), atol=1e-6)
        np.testing.assert_allclose(quaternion, Q.multiply(link_q, world.model.tcp_q), atol=1e-6)  # same sign


def test_twist_and_gravity_are_derivatives(world):
    """``J dq`` is the rate of the TCP pose, ``gravity`` the gradient of the potential energy (finite differences)."""
    model = world.model
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(10):
        q, dq = _random_q(rng), rng.normal(size=7)
        p0, q0, _, twist, gravity = model.state(q, dq)
        p1, q1, _, _, _ = model.state(q + h * dq, dq)
        np.testing.assert_allclose((p1 - p0) / h, twist[:3], atol=1e-5)
        w_body = 2 * Q.log(Q.multiply(Q.conjugate(q0), q1)) / h
        np.testing.assert_allclose(Q.rotate(q0, w_body), twist[3:], atol=1e-5)

        def potential(x):
            from pitrepro.sim.kinematics import _frames, _world_coms

            R, t, c = np.empty((7, 3, 3)), np.empty((7, 3)), np.empty((7, 3))
            _frames(x, model.joint_R, model.joint_t, R, t)
            _world_coms(R, t, model.coms, c)
            return model.gravity * float(model.masses @ c[:, 2])

        numeric = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(7)]
        np.testing.assert_allclose(gravity, numeric, atol=1e-6)


def test_mass_matrix_is_symmetric_positive_definite_and_holds_the_tool(world):
    model = world.model
    M = model.mass_matrix(_random_q(np.random.default_rng(5)))
    np.testing.assert_array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0
    # the ring tool is merged into the last link: the moving mass is the URDF's minus the fixed base
    total = sum(m for m, _, _ in fr3.LINK_INERTIALS[1:7]) + fr3.LINK_INERTIALS[7][0] + fr3.HAND_MASS \
        + 2 * fr3.FINGER_MASS + world.tool.mass
    assert model.masses.sum() == pytest.approx(total, rel=1e-12)


def test_bad_input_raises(world):
    model = world.model
    with pytest.raises(ValueError, match="q must be 7 finite"):
        model.state(np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="q must be 7 finite"):
        model.state(np.full(7, np.nan), np.zeros(7))
    with pytest.raises(ValueError, match="q must be 7 finite"):
        model.mass_matrix(np.zeros((7, 1)))
    with pytest.raises(ValueError, match="unit quaternion"):
        ChainModel(open(world.urdf).read(), (np.zeros(3), np.array([1.0, 1.0, 0.0, 0.0])))
    branched = ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
                '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/></joint>'
                '<joint name="j2" type="revolute"><parent link="a"/><child link="c"/></joint></robot>')
    with pytest.raises(ValueError, match="not a serial chain"):
        ChainModel(branched, (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
    prismatic = ('<robot name="r"><link name="a"/><link name="b"/>'
                 '<joint name="j" type="prismatic"><parent link="a"/><child link="b"/></joint></robot>')
    with pytest.raises(ValueError, match="not supported"):
        ChainModel(prismatic, (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
