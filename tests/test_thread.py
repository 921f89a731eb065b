"""Tests of the thread at the rod's free end (pitrepro.sim.thread).

The ring used here is held with its axis along the hand's z axis (a :class:`pitrepro.sim.tools.Tool` built by
``tools.ring(quaternion=...)``), so that turning it about its axis is a turn of joint 7; the rod hangs vertically
through it with its threaded free end down.
"""

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.sim import _thread_kernel as K
from pitrepro.sim import thread as TH
from pitrepro.sim import tools
from pitrepro.sim.thread import ThreadSpec
from pitrepro.sim.world import World, WorldConfig
from pitrepro.wire import Line, Wire

DOWN = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])  # x axis -> world -z
SPEC = ThreadSpec(pitch=0.005, turns=2.5)
WIRE = Wire([Line(0.15)], (0.45, 0.0, 0.45), DOWN)
THREAD_START = WIRE.length - SPEC.length


def _world(spec=SPEC):
    nut = tools.ring(quaternion=tools.X_ALONG_HAND_Z)  # ring x = hand z: joint 7 turns it
    world = World(WorldConfig(tool=nut))
    rod = world.add_rod(WIRE, radius=0.005, thread=spec)
    return world, rod


def _place(world, s, turn=0.0):
    position, quaternion = WIRE.frame(s)
    quaternion = Q.multiply(quaternion, Q.from_rotation_vector([turn, 0.0, 0.0]))
    q_start = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, -2.4])
    world.reset_tcp(position, quaternion, actual=True, q_start=q_start)


def _run(world, rod, n, target, push=0.0, k_o=8.0, on_step=None):
    """Cartesian impedance to ``target(k) -> (position, quaternion)``, plus ``push`` N along the rod axis."""
    robot = world.robot
    log = []
    for k in range(n):
        state = robot.read()
        p_d, q_d = target(k)
        axis = Q.rotate(q_d, np.array([1.0, 0.0, 0.0]))
        f = 1500.0 * (p_d - state.position) - 60.0 * state.linear_velocity + push * axis
        e_o = Q.to_rotation_vector(Q.multiply(q_d, Q.conjugate(state.quaternion)))
        m = k_o * e_o - 0.4 * state.angular_velocity
        robot.command(state.jacobian.T @ np.concatenate([f, m]) + state.gravity - 0.3 * state.dq)
        if on_step is not None:
            on_step(k)
        robot.step()
        thread = world.thread_state(rod)
        wrench = robot.read().wrench - world.tool_gravity_wrench()
        log.append((thread.engaged, thread.advance, thread.turns, thread.seated, thread.axial_force, wrench[0]))
    return np.array(log, dtype=float)


@pytest.mark.slow
def test_pushing_without_turning_does_not_advance():
    """The ring pushed onto the thread with about 30 N without turning advances < 1 mm; the thread's reaction is
    the wrist sensor's local x force."""
    world, rod = _world()
    try:
        _place(world, THREAD_START - 0.004)
        frame = WIRE.frame(WIRE.length)  # the target is the end of the thread: 1500 N/m x 16.5 mm, plus 5 N
        log = _run(world, rod, 2500, lambda k: frame, push=5.0)
        engaged, advance, turns, _, axial, sensor_x = log[-1]
        # the frictionless flank turns the ring a little against the robot's rotational stiffness
        assert engaged and 0.0 <= advance <= 1e-3 and abs(turns) < 0.05
        assert axial < -15.0  # the thread holds the ring back (the rest of the push goes into friction)
        assert sensor_x == pytest.approx(axial, abs=0.3)  # and the sensor reads it along the ring's x
    finally:
        world.close()


@pytest.mark.slow
def test_turning_at_the_pitch_advances_and_the_screw_force_shows_in_sensor_x():
    world, rod = _world()
    try:
        _place(world, THREAD_START - 0.002)
        speed, dt = 0.002, world.config.dt  # 2 mm/s, 0.4 turn/s

        def target(k):
            s = THREAD_START - 0.002 + speed * k * dt
            turn = 2.0 * np.pi * max(s - THREAD_START, 0.0) / SPEC.pitch
            position, quaternion = WIRE.frame(s)
            return position, Q.multiply(quaternion, Q.from_rotation_vector([turn, 0.0, 0.0]))

        log = _run(world, rod, 2500, target)  # 3 mm of thread, 0.6 turns
        engaged, advance, turns, seated, axial, sensor_x = log[-1]
        assert engaged and not seated
        assert advance == pytest.approx(SPEC.pitch * turns, abs=2e-4)  # on the helix
        assert 0.5 < turns < 0.7 and advance > 2.5e-3
        # the thread pulls or holds the ring along its axis; the sensor's local x sees that force
        on = log[:, 0] == 1.0
        assert np.max(np.abs(log[on, 4])) > 0.5
        assert np.allclose(log[on, 5], log[on, 4], atol=0.5)
    finally:
        world.close()


@pytest.mark.slow
def test_seated_at_the_end_stop():
    """Started on the thread 1.5 mm from its end and turned 0.5 turns, the ring is seated against the stop."""
    world, rod = _world()
    try:
        start = WIRE.length - 0.0015
        _place(world, start)
        assert world.thread_state(rod).engaged and not world.thread_state(rod).seated
        n = 2000

        def target(k):
            turn = np.pi * min(k / 1500, 1.0)
            position, quaternion = WIRE.frame(min(start + SPEC.pitch * turn / (2 * np.pi), WIRE.length + 1e-3))
            return position, Q.multiply(quaternion, Q.from_rotation_vector([turn, 0.0, 0.0]))

        log = _run(world, rod, n, target)
        engaged, advance, turns, seated, axial, _ = log[-1]
        assert engaged and seated and not log[0, 3]
        assert SPEC.length - SPEC.seat_tolerance <= advance <= SPEC.length + 3e-4  # held by the stop
        # turned 0.1 turn further than the stop lets it advance: the helix winds up (the tightening torque)
        assert world.thread_state(rod).error < -2e-4
    finally:
        world.close()


@pytest.mark.slow
def test_thread_moves_with_a_driven_rod():
    """An engaged ring on a rod swung by 0.05 rad about its clamp stays on the same point of the thread."""
    world, rod = _world()
    try:
        _place(world, THREAD_START + 0.002)
        start = world.thread_state(rod)
        assert start.engaged
        moved_p, _ = world.tool_pose()

        def target(k):  # a soft hold that follows the ring's actual pose
            return world.tool_pose()

        axis = np.array([1.0, 0.0, 0.0])

        def drive(k):
            angle = 0.05 * min(k / 1000, 1.0)
            rod.drive(angle * axis, 0.05e3 / 1000 * axis if k < 1000 else np.zeros(3))

        log = _run(world, rod, 1500, target, k_o=2.0, on_step=drive)
        end = world.thread_state(rod)
        assert end.engaged and abs(end.advance - start.advance) < 3e-4
        ring_p, _ = world.tool_pose()
        assert np.linalg.norm(ring_p - moved_p) > 4e-3  # the ring went with the rod
        assert np.all(log[:, 0] == 1.0)
    finally:
        world.close()


def test_a_lead_in_catches_the_ring_only_at_the_threads_start():
    """With ``capture_depth`` the ring placed 2 mm into the thread is not caught (a real thread catches at its
    start); placed within the lead-in it is, and without a lead-in anywhere on the thread."""
    for depth, s, caught in ((1e-3, THREAD_START + 0.002, False), (1e-3, THREAD_START + 0.0005, True),
                             (None, THREAD_START + 0.002, True)):
        spec = ThreadSpec(pitch=0.005, turns=2.5, capture_depth=depth)
        world, rod = _world(spec)
        try:
            _place(world, s)
            assert world.thread_state(rod).engaged == caught, (depth, s)
        finally:
            world.close()


def test_a_chamfer_lets_the_ring_slide_to_the_first_flank():
    """With a 1 mm chamfer the ring placed 0.5 mm into the thread zone is free; placed 1.5 mm in (0.5 mm past
    the first flank) it is caught, with the helix error zero there (the turns count from the zone's start)."""
    for s, caught in ((THREAD_START + 0.0005, False), (THREAD_START + 0.0015, True), (THREAD_START + 0.0025, False)):
        spec = ThreadSpec(pitch=0.005, turns=2.5, chamfer=1e-3, capture_depth=1e-3)
        world, rod = _world(spec)
        try:
            _place(world, s)
            state = world.thread_state(rod)
            assert state.engaged == caught, s
            if caught:
                assert state.turns == pytest.approx(state.advance / spec.pitch, abs=1e-9)
                assert state.error == pytest.approx(0.0, abs=1e-12)
        finally:
            world.close()


@pytest.mark.slow
def test_an_uncaught_ring_is_stopped_at_the_first_flank():
    """A ring the thread cannot catch (a capture angle of 1e-4 rad, the ring tilted 0.05 rad inside its
    clearance), pushed along the rod: with ``flank_stop`` it stays at the first flank (within 0.2 mm), held back
    by the flank's force; without, it passes through the thread zone."""
    tilt = Q.from_rotation_vector([0.0, 0.05, 0.0])
    advances = {}
    for stop in (True, False):
        spec = ThreadSpec(pitch=0.005, turns=2.5, chamfer=1e-3, capture_depth=1e-3, capture_angle=1e-4,
                          flank_stop=stop)
        world, rod = _world(spec)
        try:
            _place(world, THREAD_START - 0.003)
            end_p, end_q = WIRE.frame(WIRE.length)
            log = _run(world, rod, 2500, lambda k: (end_p, Q.multiply(end_q, tilt)), push=5.0)
            engaged, advance, _, _, axial, _ = log[-1]
            assert not engaged
            advances[stop] = (advance, axial)
        finally:
            world.close()
    assert 1e-3 <= advances[True][0] < 1.2e-3 and advances[True][1] < -5.0
    assert advances[False][0] > 3e-3


def test_thread_spec_rejects_bad_input():
    for chamfer in (-1e-3, float("nan"), 0.0125):
        with pytest.raises(ValueError, match="chamfer"):
            ThreadSpec(pitch=0.005, turns=2.5, chamfer=chamfer)
    with pytest.raises(ValueError, match="pitch"):
        ThreadSpec(pitch=0.0)
    with pytest.raises(ValueError, match="turns"):
        ThreadSpec(turns=float("nan"))
    with pytest.raises(ValueError, match="seat_tolerance"):
        ThreadSpec(pitch=0.001, turns=0.2, seat_tolerance=5e-4)
    for depth in (0.0, -1e-3, float("nan"), 1.0):
        with pytest.raises(ValueError, match="capture_depth"):
            ThreadSpec(capture_depth=depth)
    ThreadSpec(pitch=0.005, turns=1.0, chamfer=1e-3, capture_depth=4e-3)  # exactly the thread's length: fine
    with pytest.raises(ValueError, match="chamfer \\+ capture_depth"):
        ThreadSpec(pitch=0.005, turns=1.0, chamfer=1e-3, capture_depth=4.5e-3)
    for flag in (1, "yes", None):
        with pytest.raises(ValueError, match="flank_stop"):
            ThreadSpec(flank_stop=flag)
    world = World(WorldConfig(tool="ring"))
    try:
        with pytest.raises(ValueError, match="shorter than the rod"):
            world.add_rod(Wire([Line(0.01)]), thread=SPEC)
        with pytest.raises(ValueError, match="too high for an explicit force"):
            world.add_rod(WIRE, thread=ThreadSpec(stop_stiffness=1e6))  # 1e6 N/m x (1 ms)^2 on a 0.2 kg ring
        assert world.environment == []  # a rejected thread leaves no rod behind
        rod = world.add_rod(WIRE)
        with pytest.raises(ValueError, match="no thread"):
            world.thread_state(rod)
    finally:
        world.close()


# ------------------------------------------------------------------------------------------ compiled kernels
def _unit(rng, n):
    v = rng.normal(size=n)
    return tuple((v / np.linalg.norm(v)).tolist())


def _same(a, b):
    """Bit for bit equal as doubles, nested tuples of numbers and bools (NaN equal to NaN)."""
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return np.float64(a).tobytes() == np.float64(b).tobytes()


def test_remainder_kernel_is_math_remainder():
    import math

    from pitrepro.sim._thread_kernel import _remainder
    rng = np.random.default_rng(3)
    values = rng.normal(size=20000) * 10.0 ** rng.integers(-3, 4, size=20000)
    ties = [k * math.pi for k in range(-9, 10)] + [0.5, -0.5, 1.5, 2.5, -2.5, 0.0, -0.0]
    for x in values.tolist() + ties:
        for y in (2.0 * math.pi, 1.0, 2.0 * math.pi if x else 3.0):
            assert np.float64(_remainder(x, y)).tobytes() == np.float64(math.remainder(x, y)).tobytes()


_WHERE = {K._FAR: "far", K._FREE: "free", K._ENGAGED_RING: "engaged", K._BLOCKED_RING: "held"}


def _xyzw(q):
    return tuple(Q.to_xyzw(np.asarray(q, dtype=float)).tolist())


def _floats(v):
    return tuple(float(x) for x in v)


def _kernels_and_law(spec, frame, tracking, rod_p, rod_q, ring_p, ring_q, com, v, w, v_rod, w_rod):
    """The compiled kernels called as :meth:`Thread._evaluate` calls them and :func:`thread.force_law` on the
    same state: the same outcome, tracking, state and forces (rounding apart: the law rotates by matrices, the
    kernels by quaternions). Returns the law's answer."""
    packed_frame, params, memory, work = K.pack(spec, frame, tracking)
    what, advance, distance = K._locate(_floats(rod_p), _xyzw(rod_q), _floats(ring_p), _xyzw(ring_q), packed_frame,
                                        params, memory, work)
    law = TH.force_law(spec, frame, tracking, rod_p, rod_q, ring_p, ring_q, com, v, w, v_rod, w_rod)
    assert _WHERE[what] == law.where
    tracked = K.unpack(memory)
    assert (tracked.engaged, tracked.tracked) == (law.tracking.engaged, law.tracking.tracked)
    np.testing.assert_allclose(tracked[2:], law.tracking[2:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([advance, distance], [law.state.advance, law.distance], rtol=1e-12, atol=1e-12)
    if law.forces is None:
        assert what in (K._FAR, K._FREE) and law.torque == 0.0
        return law
    state, (point_plus, force_plus, point_minus, force_minus) = K._thread_forces(
        _floats(ring_p), _floats(com), _floats(v), _floats(w), _floats(rod_p), _floats(v_rod), _floats(w_rod),
        frame.com_position is not None, what == K._BLOCKED_RING, params, memory, work)
    assert (state[0], state[3]) == (law.state.engaged, law.state.seated)
    np.testing.assert_allclose([state[1], state[2], state[5]], [law.state.advance, law.state.turns, law.state.error],
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(state[4], law.state.axial_force, rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose([point_plus, point_minus], law.points, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([force_plus, force_minus], law.forces, rtol=1e-9, atol=1e-7)
    return law


def _random_frame(rng, driven):
    R = Q.matrix_from_quaternion(Q.random(rng))
    com = ((1e-3 * rng.normal(size=3), Q.normalize(np.array([1.0, 0.0, 0.0, 0.0]) + 0.1 * rng.normal(size=4)))
           if driven else (None, None))
    return TH.ThreadFrame(0.1 * rng.normal(size=3), R[:, 0], R[:, 1], R[:, 2], *com)


def test_thread_kernels_compute_the_numpy_force_law_on_random_states():
    """Seeded random rings near and far from the thread, aligned or not, with random memories, on driven and
    static rods, with and without chamfer, lead-in and flank stop: the kernels compute :func:`force_law`, and
    every outcome (far, free, engaged, held) occurs."""
    rng = np.random.default_rng(4)
    seen = set()
    for trial in range(1500):
        spec = ThreadSpec(pitch=0.005, turns=2.5, chamfer=(0.0, 1e-3)[trial % 2],
                          capture_depth=(None, 2e-3)[trial % 3 == 0], flank_stop=bool(trial % 5 < 3))
        driven = bool(trial % 4)
        frame = _random_frame(rng, driven)
        rod_p, rod_q = rng.normal(size=3), Q.random(rng)
        # the thread's axis and start in the world, from the law's own first steps
        body_q = Q.multiply(rod_q, Q.conjugate(frame.com_quaternion)) if driven else rod_q
        body_p = rod_p - Q.rotate(body_q, frame.com_position) if driven else rod_p
        t = Q.rotate(body_q, frame.axis)
        start = body_p + Q.rotate(body_q, frame.origin)
        # the ring near the thread most of the time, its axis along the thread's or anywhere
        ring_p = start + rng.uniform(-0.025, 0.04) * t + rng.normal(size=3) * 10.0 ** rng.uniform(-4, -2)
        turned = Q.from_rotation_vector([rng.uniform(-4.0, 4.0), 0.0, 0.0])  # about the ring's own axis
        along = Q.multiply(Q.multiply(body_q, _quaternion_of(frame)), turned)  # the ring's axis along t
        ring_q = Q.multiply(along, Q.from_rotation_vector(0.3 * rng.normal(size=3))) if trial % 2 else Q.random(rng)
        tracking = TH.Tracking(bool(rng.integers(0, 2)), bool(rng.integers(0, 2)), *rng.normal(size=3))
        com, v, w = (rng.normal(size=3) for _ in range(3))
        v_rod, w_rod = (rng.normal(size=3), rng.normal(size=3)) if driven else (np.zeros(3), np.zeros(3))
        law = _kernels_and_law(spec, frame, tracking, rod_p, rod_q, ring_p, ring_q, ring_p + 0.01 * com, v, w,
                               v_rod, w_rod)
        seen.add(law.where)
    assert seen == {"far", "free", "engaged", "held"}


def _quaternion_of(frame):
    """The rotation whose columns are the thread frame's ``(t, y, z)``."""
    return Q.quaternion_from_matrix(np.column_stack([frame.axis, frame.y, frame.z]))


def test_thread_kernels_compute_the_numpy_force_law_on_edge_cases():
    """Constructed states, kernels against :func:`force_law`, and what the law must give there: no engagement (far,
    tilted, off the axis), just engaged (zero helix error), turning at the pitch, pushing without turning, full
    depth against the end stop, a motion that reverses (turn and advance unwrapped across +-pi, the stops
    compressive only), zero velocity, release, the flank stop and its depth. The law has no friction (a
    frictionless flank), so there is no stick/slip boundary to test."""
    spec = ThreadSpec(pitch=0.005, turns=2.5)
    frame = TH.ThreadFrame(np.array([0.0, 0.0, 0.1]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]),
                           np.array([0.0, 0.0, 1.0]))
    k, c, lead = spec.stiffness, spec.damping, spec.pitch / (2.0 * np.pi)
    zero = np.zeros(3)
    rod = (zero, np.array([1.0, 0.0, 0.0, 0.0]))  # a static rod at the world frame

    def ring(a, turn=0.0, tilt=0.0, radial=0.0, a_dot=0.0, spin=0.0):
        """The ring at advance ``a``, turned by ``turn`` about the axis, its axis tilted by ``tilt``."""
        position = frame.origin + a * frame.axis + radial * frame.y
        quaternion = Q.multiply(Q.from_rotation_vector([turn, 0.0, 0.0]), Q.from_rotation_vector([0.0, 0.0, tilt]))
        return position, quaternion, position, a_dot * frame.axis, spin * frame.axis, zero, zero

    def law(tracking, *state, spec=spec):
        return _kernels_and_law(spec, frame, tracking, *rod, *state)

    # no engagement: far before the thread, tilted beyond capture_angle, off the axis
    far = law(TH.UNTRACKED, *ring(-0.05))
    assert far.where == "far" and far.distance == pytest.approx(0.03) and not far.tracking.tracked
    tilted = law(TH.UNTRACKED, *ring(0.004, tilt=0.5))
    off_axis = law(TH.UNTRACKED, *ring(0.004, radial=1.5 * spec.capture_radius))
    assert tilted.where == off_axis.where == "free" and not (tilted.tracking.engaged or off_axis.tracking.engaged)
    # just engaged, wherever the ring is turned: zero helix error, no force at rest, damping only when moving
    caught = law(TH.UNTRACKED, *ring(0.004, turn=1.0))
    assert caught.where == "engaged" and abs(caught.state.error) < 1e-15
    assert np.abs(caught.forces).max() < 1e-9 and abs(caught.torque) < 1e-12
    assert caught.state.turns == pytest.approx(0.004 / spec.pitch)
    moving = law(TH.UNTRACKED, *ring(0.004, turn=1.0, a_dot=0.01))
    assert moving.state.axial_force == pytest.approx(-c * 0.01)
    # turned on at the pitch: still on the helix; pushed on without turning: the helix spring holds it back
    on = law(caught.tracking, *ring(0.004 + spec.pitch * 0.1, turn=1.0 + 0.2 * np.pi))
    assert abs(on.state.error) < 1e-12 and abs(on.state.axial_force) < 1e-6
    pushed = law(caught.tracking, *ring(0.005, turn=1.0))
    assert pushed.state.error == pytest.approx(1e-3) and pushed.state.axial_force == pytest.approx(-k * 1e-3)
    assert pushed.torque == pytest.approx(k * 1e-3 * lead)
    np.testing.assert_allclose(pushed.forces.sum(axis=0), pushed.state.axial_force * frame.axis, atol=1e-9)
    moment = np.cross(pushed.points - frame.origin - 0.005 * frame.axis, pushed.forces).sum(axis=0)
    np.testing.assert_allclose(moment, pushed.torque * frame.axis, atol=1e-12)  # the couple is the torque
    # full depth: on the helix 0.2 mm past the end, the stop pushes back and the ring is seated
    deep = spec.length + 2e-4
    engaged_here = TH.Tracking(True, True, 1.0, 1.0, 1.0 - deep / lead)
    seated = law(engaged_here, *ring(deep, turn=1.0))
    assert seated.state.seated and abs(seated.state.error) < 1e-12
    assert seated.state.axial_force == pytest.approx(-spec.stop_stiffness * 2e-4)
    # a motion that reverses: pulled back fast the stop lets go (compressive only), the helix damping remains
    back = law(engaged_here, *ring(deep, turn=1.0, a_dot=-3.0))
    assert back.state.axial_force == pytest.approx(c * 3.0)
    # ... and a turn forward then back across +-pi: the turn is unwrapped, the kernels agree at every step
    tracking, turns = caught.tracking, []
    for turn in np.concatenate([np.linspace(1.0, 4.0, 13), np.linspace(4.0, 0.5, 15)]):
        a = 0.004 + lead * (turn - 1.0)
        step = law(tracking, *ring(a, turn=turn, a_dot=0.02 if turn < 3.9 else -0.02, spin=0.02 / lead))
        assert step.where == "engaged" and step.tracking.psi == pytest.approx(turn, abs=1e-12)
        tracking = step.tracking
        turns.append(step.state.turns)
    assert max(turns) == pytest.approx(3.0 / (2.0 * np.pi) + 0.004 / spec.pitch)
    # released when turned back out past the first flank
    out = law(caught.tracking, *ring(-1.5 * spec.capture_radius, turn=1.0 - 1.5 * spec.capture_radius / lead))
    assert out.where == "free" and not out.tracking.engaged
    # the flank stop: an uncaught (tilted) ring just past the first flank is pushed back, compressive only, no
    # torque; deeper than FLANK_DEPTH it passes
    flank = ThreadSpec(pitch=0.005, turns=2.5, chamfer=1e-3, flank_stop=True)
    held = law(TH.UNTRACKED, *ring(1.5e-3, tilt=0.5), spec=flank)
    assert held.where == "held" and held.state.axial_force == pytest.approx(-flank.stop_stiffness * 5e-4)
    assert held.torque == 0.0 and not held.state.engaged
    leaving = law(TH.UNTRACKED, *ring(1.5e-3, tilt=0.5, a_dot=-20.0), spec=flank)
    assert leaving.where == "held" and leaving.state.axial_force == 0.0
    through = law(TH.UNTRACKED, *ring(1e-3 + TH.FLANK_DEPTH + 5e-4, tilt=0.5), spec=flank)
    assert through.where == "free"


def test_a_thread_packs_its_frame_and_unpacks_its_tracking():
    """The records a Thread hands its kernels are :func:`_thread_kernel.pack` of its named frame and spec, and its
    tracking is the memory record unpacked: engaged once the ring is placed on the thread."""
    world, rod = _world()
    try:
        thread = rod.thread
        frame, params, memory, work = K.pack(SPEC, thread.frame)
        assert frame == thread._frame and params == thread._params and memory.shape == thread._memory.shape
        assert thread.tracking == TH.UNTRACKED
        _place(world, THREAD_START + 0.002)
        assert world.thread_state(rod).engaged and thread.tracking.engaged and thread.tracking.tracked
        assert K.pack(SPEC, thread.frame, thread.tracking)[2].tobytes() == thread._memory.tobytes()
    finally:
        world.close()


def test_ring_on_rod_kernels_match_their_python_and_einsum():
    """The nearest-sample search finds what ``argmin(einsum)`` finds (its sums, the first of equal ones, the first
    NaN); the whole measurement kernel agrees with its Python bit for bit."""
    from pitrepro.experiments import wire as WI
    rng = np.random.default_rng(5)
    for trial in range(300):
        n = int(rng.integers(1, 400))
        curve = np.ascontiguousarray(rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 0))
        if trial % 10 == 0:
            curve[rng.integers(0, n)] = curve[rng.integers(0, n)]  # a repeated sample: equal distances
        point = tuple(rng.normal(size=3).tolist())
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo + 1, n + 1))
        d = curve[lo:hi] - np.array(point)
        assert WI._nearest(curve, point, lo, hi) == lo + int(np.argmin(np.einsum("ij,ij->i", d, d)))
        if trial % 7 == 0:
            curve[(lo + hi) // 2, 1] = np.nan
            d = curve[lo:hi] - np.array(point)
            assert WI._nearest(curve, point, lo, hi) == lo + int(np.argmin(np.einsum("ij,ij->i", d, d)))
    s = np.linspace(0.0, 1.0, 500)
    curve = np.ascontiguousarray(np.stack([s, np.sin(3 * s), 0.2 * s * s], axis=1))
    frames = np.ascontiguousarray(rng.normal(size=(500, 4)))
    frames /= np.linalg.norm(frames, axis=1, keepdims=True)
    for trial in range(500):
        inertial = (bool(trial % 2), tuple(rng.normal(size=3).tolist()), _unit(rng, 4))
        args = (tuple(rng.normal(size=3).tolist()), _unit(rng, 4), tuple(rng.normal(size=3).tolist()), _unit(rng, 4),
                inertial, curve, frames, int(rng.integers(0, 500)), 20)
        assert _same(tuple(WI._ring_on_rod(*args)), tuple(WI._ring_on_rod.py_func(*args)))


def test_drive_kernels_match_their_python_and_bad_input_still_raises():
    from pitrepro.sim import scene as S
    rng = np.random.default_rng(6)
    for trial in range(2000):
        r = (rng.normal(size=3) * 10.0 ** rng.uniform(-10, 0)).tolist()
        assert _same(S._qexp(*r), S._qexp.py_func(*r))
        inertials = np.ascontiguousarray(rng.normal(size=(int(rng.integers(1, 4)), 3)))
        q, position = _unit(rng, 4), tuple(rng.normal(size=3).tolist())
        v, w = tuple(rng.normal(size=3).tolist()), tuple(rng.normal(size=3).tolist())
        out1, out2 = np.zeros_like(inertials), np.zeros_like(inertials)
        assert _same(S._drive_targets(position, q, v, w, 0.004, inertials, out1),
                     S._drive_targets.py_func(position, q, v, w, 0.004, inertials, out2))
        assert out1.tobytes() == out2.tobytes()
        assert _same(S._rotated(*r, q), S._rotated.py_func(*r, q))
    world, rod = _world()
    try:
        points = [list(point) for point in rod.com_points]
        for bad in ([0.0, float("nan"), 0.0], [0.0, 0.0], "abc"):
            with pytest.raises(ValueError, match="rotation_vector"):
                rod.drive(bad, [0.0, 0.0, 0.0])
            with pytest.raises(ValueError, match="angular_velocity"):
                rod.drive([0.0, 0.0, 0.0], bad)
        with pytest.raises(ValueError, match="quaternion"):
            rod.drive_pose(WIRE.position, [1.0, 0.1, 0.0, 0.0])
        assert [list(point) for point in rod.com_points] == points  # nothing moved by a rejected call
        rod.drive([0.0, 0.0, 0.01], [0.0, 0.0, 0.0])
        assert [list(point) for point in rod.com_points] != points
        static = world.add_rod(Wire([Line(0.1)], (0.3, 0.3, 0.3)), driven=False)
        with pytest.raises(ValueError, match="static"):
            static.drive([0.0, 0.0, 0.01], [0.0, 0.0, 0.0])
    finally:
        world.close()
