"""Tests of the bayonet bulb (pitrepro.sim.bulb) in the casing, and of the bulb experiment
(pitrepro.experiments.bulb): physical outcomes, detection, lock, the trial's summary and bad input."""

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.sim.bulb import BulbGeometry, bulb, bulb_for, bulb_shapes, lock_state
from pitrepro.sim.casing import CasingGeometry, PlatePose, add_casing
from pitrepro.sim.world import World, WorldConfig


def _frame(position, quaternion):
    T = np.eye(4)
    T[:3, :3] = Q.matrix_from_quaternion(quaternion)
    T[:3, 3] = position
    return T


def _press(angle_deg, lateral_mm=0.0, plate=PlatePose(inclination=0.3, tilt_azimuth=0.5, yaw=1.0), steps=1200):
    """The FR3 holds the bulb on the casing axis (pins 10 mm above the mouth), turned by ``angle_deg`` from the
    slots and shifted sideways, and presses it along the axis with a soft spring; returns the lock states."""
    world = World(WorldConfig(tool=bulb()))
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
                states.append(lock_state(_frame(*world.tool_pose()), casing.frame()))
        return states
    finally:
        world.close()


def test_bulb_is_a_tool_with_its_frame_on_the_pins():
    g = BulbGeometry()
    tool = bulb(g)
    assert tool.name == "bulb" and len(tool.shapes) == len(bulb_shapes(g)) == 4
    # tool x = hand z (the approach axis)
    assert np.allclose(Q.rotate(tool.quaternion, [1.0, 0.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)
    kind, (radius, length), position, quaternion = tool.shapes[0]
    assert kind == "capsule" and radius == g.base_radius
    assert position[0] + length / 2 + radius == pytest.approx(g.tip)  # the rounded bottom's front
    for kind, dims, position, quaternion in tool.shapes[1:3]:  # the pins along +y and -y, on the frame's origin
        assert kind == "box" and dims[0] == dims[2] == pytest.approx(g.pin_diameter / 2)
        assert position[0] == 0.0 and abs(position[1]) + dims[1] == pytest.approx(g.base_radius + g.pin_length)
    casing = CasingGeometry()
    made = bulb_for(casing)
    assert made.base_radius == casing.base_radius and made.pin_diameter == casing.pin_diameter
    # the locked bulb's rounded bottom stays clear of the bore's bottom
    assert casing.mouth_depth + casing.groove_width - made.pin_diameter / 2 + made.tip < casing.bore_depth


def test_bulb_rejects_bad_geometry():
    with pytest.raises(ValueError, match="base_radius"):
        BulbGeometry(base_radius=float("nan"))
    with pytest.raises(ValueError, match="mass"):
        BulbGeometry(mass=0.0)
    with pytest.raises(ValueError, match="front"):
        BulbGeometry(front=-1e-3)


def test_pins_in_the_slots_drop_in_pins_on_the_rim_do_not():
    """Pressed along the axis on an inclined plate: at the slots' angle the bulb drops to the groove; turned by
    15 deg its pins rest on the mouth's rim (depth = minus the pin radius); 2 mm off the axis, the rounded bottom
    centres the base in the bore and it drops in too."""
    casing = CasingGeometry()
    pin_radius = BulbGeometry().pin_diameter / 2
    slots = _press(0.0)
    assert slots[-1].depth > casing.mouth_depth and slots[-1].lateral < casing.radial_clearance + 1e-4
    rim = _press(15.0)
    assert all(abs(s.depth + pin_radius) < 0.3e-3 for s in rim[3:])
    assert not any(s.inserted for s in rim)
    off_axis = _press(0.0, lateral_mm=2.0)
    assert off_axis[-1].depth > casing.mouth_depth


def test_lock_state_measures_depth_turn_and_lock():
    casing = CasingGeometry()
    C = np.eye(4)
    C[:3, 3] = [0.4, 0.1, 0.2]
    turned = Q.from_rotation_vector([casing.lock_angle, 0.0, 0.0])
    B = C @ _frame([casing.groove_depth, 0.0, 0.0], turned)
    s = lock_state(B, C, casing)
    assert s.locked and s.inserted and s.depth == pytest.approx(casing.groove_depth)
    assert s.angle == pytest.approx(casing.lock_angle)
    # a half turn is the same bulb (two pins); not turned, or not deep enough, is not locked
    assert lock_state(B @ _frame([0, 0, 0], Q.from_rotation_vector([np.pi, 0, 0])), C, casing).locked
    assert not lock_state(C @ _frame([casing.groove_depth, 0, 0], [1.0, 0, 0, 0]), C, casing).locked
    assert not lock_state(C @ _frame([0.002, 0, 0], turned), C, casing).locked
    with pytest.raises(ValueError, match="4x4"):
        lock_state(np.full((4, 4), np.nan), C)
