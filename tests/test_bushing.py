"""Tests of the bushing force law (pitrepro.sim.bushing): the compiled kernel against the numpy law, and a free
body on a rod that behaves as a plain bearing does: it slides when aligned, tilts by 2c/L and touches at both
ends, wedges when pushed beyond the drawer rule's offset, passes a bend only with the clearance the sagitta asks.

The free body is the tool alone (no arm, gravity off): 2 kg and 0.02 kg m^2 about every axis (an isotropic
inertia: no gyroscopic terms), its centre of mass at the bushing's centre. It is integrated either in numpy
(semi-implicit Euler, as PyBullet integrates) or in PyBullet with the law applied as external forces before each
step, as the thread is.
"""

import math

import numpy as np
import pybullet as p
import pytest

from pitrepro import quaternion as Q
from pitrepro.sim import _bushing_kernel as K
from pitrepro.sim import bushing as B
from pitrepro.sim.bushing import BushingSpec
from pitrepro.wire import Arc, Line, Wire

DT = 1e-3
MASS, INERTIA = 2.0, 0.02
RADIUS = 0.005  # the rod's, m
SPEC = BushingSpec()
STRAIGHT = Wire([Line(0.4)], (-0.2, 0.0, 0.0))  # along world x, the bushing starts at the origin


def _xyzw(q):
    return tuple(Q.to_xyzw(np.asarray(q, dtype=float)).tolist())


def _floats(v):
    return tuple(float(x) for x in v)


class _NumpyBody:
    """A free rigid body, semi-implicit Euler: ``v += F/m dt, w += M/I dt, p += v dt, q <- exp(w dt / 2) q``."""

    def __init__(self, position, quaternion):
        self.p, self.q = np.array(position, dtype=float), Q.normalize(np.asarray(quaternion, dtype=float))
        self.v, self.w = np.zeros(3), np.zeros(3)

    def state(self):
        return self.p, self.q, self.v, self.w

    def step(self, force, moment):
        self.v = self.v + DT * np.asarray(force) / MASS
        self.w = self.w + DT * np.asarray(moment) / INERTIA
        self.p = self.p + DT * self.v
        self.q = Q.normalize(Q.multiply(Q.exp(0.5 * DT * self.w), self.q))

    def close(self):
        pass


class _PyBulletBody:
    """The same body in PyBullet (no collision shape: the law is its only contact), the forces applied as the
    thread's are, at the start of each step."""

    def __init__(self, position, quaternion):
        self.client = c = p.connect(p.DIRECT)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=DT, numSubSteps=0, physicsClientId=c)
        self.id = p.createMultiBody(baseMass=MASS, baseCollisionShapeIndex=-1, basePosition=_floats(position),
                                    baseOrientation=_xyzw(quaternion), physicsClientId=c)
        p.changeDynamics(self.id, -1, localInertiaDiagonal=[INERTIA] * 3, linearDamping=0.0, angularDamping=0.0,
                         physicsClientId=c)

    def state(self):
        position, orientation = p.getBasePositionAndOrientation(self.id, self.client)
        v, w = p.getBaseVelocity(self.id, self.client)
        return np.array(position), Q.from_xyzw(orientation), np.array(v), np.array(w)

    def step(self, force, moment):
        c = self.client
        position = p.getBasePositionAndOrientation(self.id, c)[0]
        p.applyExternalForce(self.id, -1, _floats(force), position, p.WORLD_FRAME, c)
        p.applyExternalTorque(self.id, -1, _floats(moment), p.WORLD_FRAME, c)
        p.stepSimulation(physicsClientId=c)

    def close(self):
        p.disconnect(self.client)


def _simulate(body_type, spec, wire, n, load, position=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0)):
    """Run the body on the static rod ``wire`` for ``n`` steps with the bushing's law and ``load(k, p, q, v, w) ->
    (force, moment about the centre)``; returns per step the pose, velocity, angular velocity and the law."""
    bushing = B.Bushing(spec, B.rod_curve(wire), RADIUS, DT)
    rod_p, rod_q = _floats(wire.position), _xyzw(wire.quaternion)
    body = body_type(position, quaternion)
    log = []
    try:
        for k in range(n):
            pos, q, v, w = body.state()
            bushing.evaluate(rod_p, rod_q, _floats(pos), _xyzw(q), _floats(pos), _floats(v), _floats(w))
            force, moment = bushing.wrench()
            f_load, m_load = load(k, pos, q, v, w)
            log.append((pos, q, v, w, bushing.law()))
            body.step(np.add(force, f_load), np.add(moment, m_load))
    finally:
        body.close()
    return log


def _ramp(k, steps):
    """A smooth start, 0 -> 1 over ``steps`` steps (half a cosine)."""
    return 0.5 * (1.0 - math.cos(math.pi * min(k / steps, 1.0)))


def _tilt(q):
    """Angle of the body's x axis from world x, rad."""
    return math.acos(min(1.0, Q.rotate(q, np.array([1.0, 0.0, 0.0]))[0]))


#: A long straight rod for the pushes (the body must stay on it), along world x from x = -0.2 m.
LONG = Wire([Line(1.5)], (-0.2, 0.0, 0.0))


def _holder(spec, zeta=0.7):
    """Rotational damping of a compliant holder (Whitney's compliantly supported part), N m s/rad: ``zeta`` of
    critical for the tilt the two end contacts resist, stiffness ``k L^2 / 2`` on the inertia. It carries no
    load at rest, so quasi-static balances are those of the bushing alone; without it the tilt rings for
    seconds (the contact's own damping is bounded by the explicit step's stability)."""
    return 2.0 * zeta * math.sqrt(0.5 * spec.stiffness * spec.length ** 2 * INERTIA)


def _normal_bounds(spec, moment):
    """The end contacts' normal force under a moment ``M`` about a normal axis: ``N L`` balances ``M`` up to the
    friction couple of the two contacts, at the rod's radius on opposite sides, at most ``2 mu rho N``:
    ``M / (L + 2 mu rho) <= N <= M / (L - 2 mu rho)``."""
    arm = 2.0 * spec.friction * RADIUS
    return moment / (spec.length + arm), moment / (spec.length - arm)


@pytest.mark.slow
def test_an_aligned_bushing_slides_freely():
    """Centred on a straight rod and pushed along it with 5 N, the bushing touches nothing and accelerates at
    F / m exactly (no force of the law at all), without turning or leaving the axis."""
    force = 5.0
    log = _simulate(_PyBulletBody, SPEC, LONG, 300, lambda k, *_: (np.array([force, 0.0, 0.0]), np.zeros(3)))
    assert not any(law.contact.any() for *_, law in log)
    assert all(np.all(law.normal == 0.0) and np.all(law.force == 0.0) for *_, law in log)
    v = np.array([entry[2] for entry in log])
    k = np.arange(len(log))
    np.testing.assert_allclose(v[:, 0], force / MASS * DT * k, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-12)
    assert max(_tilt(entry[1]) for entry in log) < 1e-9


@pytest.mark.parametrize("body_type", [_PyBulletBody, _NumpyBody])
def test_a_sustained_moment_tilts_it_to_the_play_and_no_further(body_type):
    """A moment ``M`` about a normal axis tilts the bushing through its play and holds it at two-point contact:
    both ends touch, on opposite sides, the middle does not; each end's ``N`` balances ``M / L`` up to the
    friction couple (:func:`_normal_bounds`), and the tilt is the play's plus the two penetrations ``N / k`` over
    ``L / 2``: ``theta = 2 c / L + 2 N / (k L)``, i.e. ``2 c / L + 2 M / (k L^2)`` without friction. It stays
    there under the sustained moment."""
    spec, moment = SPEC, 0.5
    damping = _holder(spec)

    def load(k, p_, q, v, w):
        return np.zeros(3), np.array([0.0, 0.0, moment * _ramp(k, 200)]) - damping * w

    log = _simulate(body_type, spec, LONG, 800, load)
    low, high = _normal_bounds(spec, moment)
    tilt_low, tilt_high = (spec.free_tilt + 2.0 * n / (spec.stiffness * spec.length) for n in (low, high))
    assert tilt_low > 1.1 * spec.free_tilt  # the margin resolves the penetration's share of the tilt
    for _, q, v, w, law in log[400:]:
        assert tilt_low - 1e-4 < _tilt(q) < tilt_high + 1e-4
        assert list(law.contact) == [True, False, True]
    _, q, v, w, law = log[-1]
    assert tilt_low < _tilt(q) < tilt_high
    assert np.all((law.normal[[0, 2]] > low) & (law.normal[[0, 2]] < high))
    assert law.forces[0] @ law.forces[2] < 0.0  # opposite sides: a couple
    assert np.linalg.norm(law.force) < 1e-3 * law.normal[0]  # and nothing else
    np.testing.assert_allclose(law.moment[2], -moment, rtol=1e-3)  # it holds the moment


def _push_at_offset(spec, force, offset, steps):
    """Push the bushing along the rod with ``force`` at ``offset`` m from its axis (tool y), from rest at the tilt
    that push makes (its moment ``-a F`` about z turns it there); returns the log."""
    damping = _holder(spec)

    def load(k, p_, q, v, w):
        f = force * _ramp(k, 50) * np.array([1.0, 0.0, 0.0])
        return f, np.cross(Q.rotate(q, np.array([0.0, offset, 0.0])), f) - damping * w

    return _simulate(_PyBulletBody, spec, LONG, steps, load, quaternion=Q.from_rotation_vector([0, 0, -spec.free_tilt]))


def test_pushed_near_its_axis_it_slides_against_the_friction_of_the_tilt():
    """The drawer rule's sliding side, ``a = 0.7 L / (2 mu)``: the push's moment ``a F`` makes ``N = a F / L`` at
    the two ends (sliding friction couples cancel), whose friction ``2 mu N`` slows the slide to
    ``F (1 - 2 mu a / L) / m``; both ends slip."""
    spec, force = SPEC, 5.0
    offset = 0.7 * spec.drawer_offset()
    log = _push_at_offset(spec, force, offset, 500)
    v = np.array([entry[2][0] for entry in log])
    acceleration = (v[-1] - v[250]) / (DT * (len(log) - 1 - 250))
    expected = force * (1.0 - 2.0 * spec.friction * offset / spec.length) / MASS
    assert abs(acceleration - expected) < 0.1 * expected
    law = log[-1][4]
    assert list(law.sliding) == [True, False, True]
    np.testing.assert_allclose(law.normal[[0, 2]], offset * force / spec.length, rtol=0.05)


@pytest.mark.parametrize("force", [5.0, 20.0])
def test_pushed_beyond_the_drawer_offset_it_wedges(force):
    """Whitney's jamming, the drawer rule's other side, ``a = 1.4 L / (2 mu)``: the ends' friction ``2 mu a F / L``
    exceeds the push whatever it is; the bushing does not advance (beyond its tangential springs' stretch, at
    most ``mu N / k_t``), both ends stick and ``N`` grows with the push as ``a F / L``."""
    spec = SPEC
    offset = 1.4 * spec.drawer_offset()
    log = _push_at_offset(spec, force, offset, 700)
    x = np.array([entry[0][0] for entry in log])
    low, high = _normal_bounds(spec, offset * force)
    law = log[-1][4]
    assert np.all((law.normal[[0, 2]] > low) & (law.normal[[0, 2]] < high))
    creep = np.ptp(x[300:])
    assert creep < 2.0 * spec.friction * high / spec.tangential_stiffness
    assert not law.sliding.any() and list(law.contact) == [True, False, True]
    free = 0.5 * force / MASS * (DT * 400) ** 2  # what the push alone would do in that time
    assert creep < 1e-4 * free


BEND_RADIUS = 0.15  # the demo wire's bend
BEND = Wire([Line(0.03), Arc(0.08, BEND_RADIUS), Line(0.06)], (-0.015, 0.0, 0.0))  # the bushing starts on the line


def _through_the_bend(spec):
    """Drive the bushing along its own axis at its centre, no moment (free to align), as a hand would: 5 N less a
    viscous 50 N s/m (0.1 m/s at most); returns the log."""
    def load(k, p_, q, v, w):
        axis = Q.rotate(q, np.array([1.0, 0.0, 0.0]))
        return (5.0 * _ramp(k, 50) - 50.0 * (v @ axis)) * axis, np.zeros(3)

    return _simulate(_PyBulletBody, spec, BEND, 2500, load)


def test_with_the_sagittas_clearance_a_free_bushing_passes_the_bend():
    """``c = 1.5 L^2 / (16 R)``: the straight bore holds the bent rod, the bushing follows it round the arc and out."""
    spec = BushingSpec(clearance=1.5 * SPEC.bend_clearance(BEND_RADIUS))
    log = _through_the_bend(spec)
    centre = np.array([law.arc[spec.stations // 2] for *_, law in log])
    arc_end = BEND.segments[0].length + BEND.segments[1].length
    out = np.argmax(centre > arc_end + spec.length)
    assert out > 0  # out of the arc, the whole bore on the line after it
    # and at most twice as late as on a straight rod at the drive's 0.1 m/s (turning in and out of the arc
    # against its inertia costs it some speed, no more)
    assert out * DT < 2.0 * (arc_end + spec.length - centre[0]) / 0.1


def test_with_less_clearance_it_binds_in_the_bend():
    """``c = 0.5 L^2 / (16 R)``: the bent rod does not fit the straight bore; entering the arc the bushing touches
    at three points (the middle against the two ends, on the other side, ``N_middle = N_ends``), their friction
    reaches the push and it stops at the arc's entry."""
    spec = BushingSpec(clearance=0.5 * SPEC.bend_clearance(BEND_RADIUS))
    log = _through_the_bend(spec)
    centre = np.array([law.arc[1] for *_, law in log])
    arc_start = BEND.segments[0].length
    assert centre[-1] < arc_start + spec.length
    assert np.ptp(centre[-500:]) < 1e-5  # at rest
    law = log[-1][4]
    assert law.contact.all()
    assert law.forces[1] @ law.forces[0] < 0.0 and law.forces[1] @ law.forces[2] < 0.0
    np.testing.assert_allclose(law.normal[1], law.normal[0] + law.normal[2], rtol=0.2)
    assert spec.friction * law.normal.sum() > 5.0 * 0.9  # the friction holds the push


# ------------------------------------------------------------------------------- the kernel against the law
def _kernel_law(spec, curve, rod_radius, memory, rod_p, rod_q, tool_p, tool_q, com, v, w, v_rod, w_rod, dt):
    """The compiled law called as :meth:`pitrepro.sim.bushing.Bushing.evaluate` calls it."""
    bushing = B.Bushing(spec, curve, rod_radius, dt)
    bushing.memory[:] = np.asarray(memory, dtype=float).ravel()
    touching = bushing.evaluate(_floats(rod_p), _xyzw(rod_q), _floats(tool_p), _xyzw(tool_q), _floats(com),
                                _floats(v), _floats(w), _floats(v_rod), _floats(w_rod))
    law = bushing.law()
    assert touching == law.contact.sum()
    return law


def _same(kernel, law):
    """The kernel's answer is the law's (rounding apart: the law rotates by matrices, the kernel by quaternions)."""
    assert np.array_equal(kernel.contact, law.contact) and np.array_equal(kernel.sliding, law.sliding)
    for name in ("arc", "penetration", "points", "memory"):
        np.testing.assert_allclose(getattr(kernel, name), getattr(law, name), rtol=1e-9, atol=1e-12, err_msg=name)
    for name in ("normal", "forces", "force", "moment"):
        np.testing.assert_allclose(getattr(kernel, name), getattr(law, name), rtol=1e-8, atol=1e-9, err_msg=name)


def _random_wire(rng):
    segments = []
    for _ in range(rng.integers(1, 5)):
        if rng.random() < 0.4:
            segments.append(Line(rng.uniform(0.02, 0.2)))
        else:
            radius = rng.uniform(0.05, 0.5)
            span = rng.uniform(0.1, 1.6 * math.pi) if rng.random() < 0.3 else rng.uniform(0.05, 1.5)
            segments.append(Arc(min(span * radius, 0.6), radius, rng.uniform(-math.pi, math.pi)))
    return Wire(segments, rng.normal(size=3), Q.random(rng))


def test_the_kernel_computes_the_numpy_law_on_random_states():
    """Seeded random wires (lines, arcs, arcs beyond half a turn), static and driven rods, bushings near the rod
    (within and beyond the play, tilted, off its ends, deeper than the rod's radius) with random velocities and
    springs: the kernel computes :func:`pitrepro.sim.bushing.force_law`, and every outcome occurs."""
    rng = np.random.default_rng(7)
    seen = set()
    for trial in range(300):
        spec = BushingSpec(stations=int(rng.integers(2, 6)), clearance=rng.uniform(5e-5, 3e-4))
        wire = _random_wire(rng)
        driven = trial % 3 != 0
        com = (1e-2 * rng.normal(size=3), Q.random(rng)) if driven else (None, None)
        curve = B.rod_curve(wire, *com)
        # the rod piece's reported pose: its body frame (the wire's start) or its centre-of-mass frame
        rod_p, rod_q = wire.position, wire.quaternion
        if driven:
            rod_q = Q.multiply(wire.quaternion, com[1])
            rod_p = wire.position + Q.rotate(wire.quaternion, com[0])
        s = rng.uniform(-0.01, wire.length + 0.01)
        frame_p, frame_q = wire.frame(s)
        beyond = max(s - wire.length, 0.0) - max(-s, 0.0)  # along the tangent past an end
        tilt = Q.from_rotation_vector(rng.normal(size=3) * rng.uniform(0.0, 3.0) * spec.free_tilt)
        tool_q = Q.multiply(frame_q, tilt) if trial % 10 else Q.random(rng)
        radial = rng.normal(size=3)
        tangent = Q.rotate(frame_q, np.array([1.0, 0.0, 0.0]))
        radial -= (radial @ tangent) * tangent
        depth = spec.clearance * rng.uniform(0.0, 1.6) if trial % 7 else RADIUS * rng.uniform(1.0, 2.0)
        tool_p = frame_p + beyond * tangent + depth * radial / np.linalg.norm(radial)
        tool_com = tool_p + 0.02 * rng.normal(size=3)
        v, w = 0.05 * rng.normal(size=3), rng.normal(size=3)
        v_rod, w_rod = (0.05 * rng.normal(size=3), 0.5 * rng.normal(size=3)) if driven else (np.zeros(3),) * 2
        memory = 1e-5 * rng.normal(size=(spec.stations, 3))
        args = (spec, curve, RADIUS, memory, rod_p, rod_q, tool_p, tool_q, tool_com, v, w, v_rod, w_rod, DT)
        law = B.force_law(*args)
        _same(_kernel_law(*args), law)
        for i in range(spec.stations):
            if law.contact[i]:
                seen.add("sliding" if law.sliding[i] else ("sticking" if law.normal[i] > 0 else "separating"))
            elif law.penetration[i] <= 0:
                seen.add("in the play")
            elif law.penetration[i] >= RADIUS:
                seen.add("not on the rod")
            else:
                seen.add("off an end")
    assert seen == {"sliding", "sticking", "separating", "in the play", "not on the rod", "off an end"}


def _on_straight(spec, offset, tilt=0.0, shift=0.0):
    """A bushing on :data:`STRAIGHT` at ``shift`` m along it from the origin, its centre ``offset`` m off the
    axis toward +y, tilted by ``tilt`` about z."""
    return np.array([shift, offset, 0.0]), Q.from_rotation_vector([0.0, 0.0, tilt])


def test_the_kernel_computes_the_numpy_law_on_edge_cases():
    """Constructed states, kernel against law, and what the law must give there."""
    spec, zero = SPEC, np.zeros(3)
    curve = B.rod_curve(STRAIGHT)
    rod = (STRAIGHT.position, STRAIGHT.quaternion)
    memory = np.zeros((spec.stations, 3))

    def both(tool_p, tool_q, v=zero, w=zero, memory=memory, curve=curve, rod=rod, v_rod=zero, w_rod=zero):
        args = (spec, curve, RADIUS, memory, *rod, tool_p, tool_q, tool_p, v, w, v_rod, w_rod, DT)
        law = B.force_law(*args)
        _same(_kernel_law(*args), law)
        return law

    # centred: within the play, no force
    law = both(*_on_straight(spec, 0.0))
    assert not law.contact.any() and np.all(law.force == 0.0) and np.all(law.memory == 0.0)
    # shifted sideways by twice the clearance, at rest: every circle pushed back by k c toward -y, no friction
    law = both(*_on_straight(spec, 2.0 * spec.clearance))
    assert law.contact.all()
    np.testing.assert_allclose(law.normal, spec.stiffness * spec.clearance, rtol=1e-9)
    np.testing.assert_allclose(law.force, [0.0, -spec.stations * spec.stiffness * spec.clearance, 0.0], rtol=1e-9)
    np.testing.assert_allclose(law.points[:, 1], -RADIUS, rtol=1e-9)  # at the rod's surface
    # moving away from the axis faster than k (delta - c) / b: the damper takes the force to zero, not negative
    law = both(*_on_straight(spec, 2.0 * spec.clearance), v=np.array([0.0, -1.0, 0.0]))
    assert law.contact.all() and np.all(law.normal == 0.0) and np.all(law.force == 0.0)
    # sliding axially at contact: friction mu N against the motion, the springs at the bound
    law = both(*_on_straight(spec, 2.0 * spec.clearance), v=np.array([0.1, 0.0, 0.0]))
    assert law.sliding.all()
    np.testing.assert_allclose(law.force[0], -spec.friction * law.normal.sum(), rtol=1e-9)
    np.testing.assert_allclose(law.memory[:, 0], spec.friction * law.normal / spec.tangential_stiffness, rtol=1e-9)
    # turning about the rod's axis at contact: friction along the circumference, its moment about the rod's axis
    law = both(*_on_straight(spec, 2.0 * spec.clearance), w=np.array([10.0, 0.0, 0.0]))
    assert law.sliding.all()
    assert law.moment[0] < 0.0 and abs(law.force[2]) > 0.0
    # a stretched spring and no motion: sticking, the spring's force in the contact's plane
    stretched = np.tile([1e-6, 0.0, 0.0], (spec.stations, 1))
    law = both(*_on_straight(spec, 2.0 * spec.clearance), memory=stretched)
    assert not law.sliding.any()
    np.testing.assert_allclose(law.forces[:, 0], -spec.tangential_stiffness * 1e-6, rtol=1e-9)
    # half off the free end: the circle beyond it does not touch, the others do
    end = STRAIGHT.length + STRAIGHT.position[0]
    law = both(*_on_straight(spec, 2.0 * spec.clearance, shift=end - 0.25 * spec.length))
    assert list(law.contact) == [True, True, False]
    # shifted off the rod by more than its radius: not on it
    law = both(*_on_straight(spec, spec.clearance + 1.5 * RADIUS))
    assert not law.contact.any()
    # a driven rod carrying the bushing along rigidly: no relative motion, the normal springs only
    moving = (STRAIGHT.position + [0.02, 0.0, 0.0], np.array([1.0, 0.0, 0.0, 0.0]))  # its centre of mass
    com_curve = B.rod_curve(STRAIGHT, np.array([0.02, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    tool_p, tool_q = _on_straight(spec, 2.0 * spec.clearance)
    w_rod = np.array([0.0, 0.0, 0.3])
    v_tool = np.cross(w_rod, tool_p - moving[0])
    law = both(tool_p, tool_q, v=v_tool, w=w_rod, curve=com_curve, rod=moving, v_rod=zero, w_rod=w_rod)
    assert law.contact.all() and not law.sliding.any()
    np.testing.assert_allclose(law.normal, spec.stiffness * spec.clearance, rtol=1e-6)
    np.testing.assert_allclose(law.forces[:, [0, 2]], 0.0, atol=1e-9)


def test_the_closest_point_is_the_nearest_of_the_whole_curve():
    """:func:`pitrepro.sim.bushing.closest_point` against a dense sampling of the wire, arcs beyond half a turn
    included."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        wire = _random_wire(rng)
        curve = B.rod_curve(wire)
        local = wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        samples = np.linspace(0.0, wire.length, 20001)
        points = local.point(samples)
        step = wire.length / 20000
        for _ in range(10):
            x = local.point(rng.uniform(0.0, wire.length)) + 0.01 * rng.normal(size=3)
            s, position, tangent = B.closest_point(curve, x)
            nearest = np.min(np.linalg.norm(points - x, axis=1))
            assert np.linalg.norm(position - x) <= nearest + 1e-12
            assert np.linalg.norm(position - x) > nearest - step  # the sampling's resolution
            np.testing.assert_allclose(position, local.point(s), atol=1e-9)
            np.testing.assert_allclose(tangent, local.tangent(s), atol=1e-9)


# ------------------------------------------------------------------------------------ spec and stability
def test_the_spec_rejects_bad_input_and_check_bounds_the_explicit_force():
    for field, value in (("length", 0.0), ("clearance", -1e-4), ("friction", math.nan), ("stiffness", 0.0),
                         ("damping", -1.0), ("tangential_stiffness", math.inf), ("tangential_damping", -0.1),
                         ("stations", 1), ("stations", 2.0)):
        with pytest.raises(ValueError, match=field):
            BushingSpec(**{field: value})
    with pytest.raises(ValueError, match="clearance"):
        BushingSpec(length=0.01, clearance=0.006)
    B.check(SPEC, DT, MASS, INERTIA)  # the tests' body
    with pytest.raises(ValueError, match="normal"):
        B.check(SPEC, DT, 0.2, INERTIA)  # a light tool alone is beyond the bound
    with pytest.raises(ValueError, match="tangential"):
        B.check(BushingSpec(stiffness=1e5, tangential_stiffness=1e7), DT, MASS, INERTIA)
    with pytest.raises(ValueError, match="mass"):
        B.check(SPEC, DT, -1.0, INERTIA)
    # the bound is the explicit step's: beyond it the free body's lateral bounce in the play grows
    spec = SPEC.free_tilt, SPEC.bend_clearance(0.15), SPEC.drawer_offset()
    np.testing.assert_allclose(spec, [2.0 * SPEC.clearance / SPEC.length, SPEC.length ** 2 / 2.4,
                                      SPEC.length / (2.0 * SPEC.friction)])
    with pytest.raises(ValueError, match="wire"):
        B.rod_curve("rod")
    with pytest.raises(ValueError, match="rod_radius"):
        B.Bushing(SPEC, B.rod_curve(STRAIGHT), 0.0, DT)


def test_a_stiff_holder_off_the_tangent_wedges_it_in_a_bend_it_passes_free():
    """The same bend with the clearance that lets a free bushing pass, but its orientation held stiffly at the
    entry's (300 N m/rad, a stiff impedance controller's): past the arc's start the rod's tangent turns away,
    the bore runs out of play at ``2 c / L``, and the holder's moment ``K dtheta`` makes ends' normal forces
    ``K dtheta / L`` whose friction stops the 5 N drive once ``dtheta > F L / (2 mu K)``; the bushing stalls
    within ``R (2 c / L + F L / (2 mu K)) + L / 2`` of the arc's start, the push all held by friction."""
    spec = BushingSpec(clearance=1.5 * SPEC.bend_clearance(BEND_RADIUS))
    stiffness, force = 300.0, 5.0
    damping = 2.0 * 0.7 * math.sqrt(stiffness * INERTIA)
    held = np.array([1.0, 0.0, 0.0, 0.0])

    def load(k, p_, q, v, w):
        axis = Q.rotate(q, np.array([1.0, 0.0, 0.0]))
        error = Q.to_rotation_vector(Q.multiply(held, Q.conjugate(q)))
        return (force * _ramp(k, 50) - 50.0 * (v @ axis)) * axis, stiffness * error - damping * w

    log = _simulate(_PyBulletBody, spec, BEND, 2500, load)
    centre = np.array([law.arc[1] for *_, law in log])
    arc_start = BEND.segments[0].length
    reach = BEND_RADIUS * (spec.free_tilt + force * spec.length / (2.0 * spec.friction * stiffness))
    assert arc_start < centre[-1] < arc_start + reach + 0.5 * spec.length
    assert np.ptp(centre[-500:]) < 1e-5  # at rest
    law = log[-1][4]
    assert not law.sliding.any()
    axis = Q.rotate(log[-1][1], np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(law.force @ axis, -force, rtol=0.02)  # the rod holds the whole push


# ------------------------------------------------------------------------------------ on the arm
def test_on_the_arm_the_bushing_replaces_the_rings_contacts_and_is_stable():
    """The ring of the wire experiment made a bushing on its rod (``World.add_bushing``): the law's explicit
    force is stable on what the tool's frame carries, the arm's effective mass (well above the 0.2 kg tool's,
    which fails the bound), and once added the tool's shapes no longer touch the rod: the law is the only contact.
    A sideways push of 5 N at the bore's centre, the arm otherwise holding itself against gravity, is carried by
    the law: its force meets the push within a tenth, and the bore's centre stays within the clearance plus the
    spring's ``F / k`` of the rod's axis."""
    from pitrepro.experiments import wire

    world, rod = wire.build_world(wire.WireScenario(thread=False), visual_shapes=False)
    try:
        mass, inertia = B.effective_mass(world.model, world.joint_state()[0])
        assert mass > 2.0 * world.tool.mass
        with pytest.raises(ValueError, match="normal"):
            B.check(SPEC, world.config.dt, world.tool.mass, world.tool.inertia[1])
        bushing = world.add_bushing(rod, SPEC)
        with pytest.raises(ValueError, match="already"):
            world.add_bushing(rod, SPEC)
        push = 5.0
        for k in range(1500):
            state = world.robot.read()
            side = Q.rotate(state.quaternion, np.array([0.0, 1.0, 0.0]))
            force = push * min(k / 200.0, 1.0) * side
            world.robot.command(state.gravity + state.jacobian[:3].T @ force
                                - 0.5 * state.jacobian.T @ (state.jacobian @ world.joint_state()[1]))
            world.robot.step()
            assert not world.tool_contacts(rod)
        law = bushing.bushing.law()
        np.testing.assert_allclose(np.asarray(world.law_force()) @ side, -push, rtol=0.1)
        assert law.contact.any()
        centre = law.penetration[SPEC.stations // 2] + SPEC.clearance
        assert centre < SPEC.clearance + 2.0 * push / SPEC.stiffness
    finally:
        world.close()
