"""Online execution of an invariant policy (Sec. II-B, Eqs. 23–27): pitrepro.execution on the teaching plant."""

import math

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.data import demo_wire, load_demo
from pitrepro.execution import ExecutorParams, PolicyExecutor, Replay, world_arc_length
from pitrepro.plants import DEMO_THREAD, FRICTION, PlantParams, RingOnWire, Sway, relative_poses, run_closed_loop
from pitrepro.representation import InvariantPolicy, encode
from pitrepro.wire import Line, Wire


@pytest.fixture(scope="module")
def demo():
    return load_demo("ring_on_wire")


@pytest.fixture(scope="module")
def policy(demo):
    return InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)


def demo_plant(wire=None, friction=False, motion=None):
    params = PlantParams(**DEMO_THREAD, **(FRICTION if friction else {}))
    return RingOnWire(demo_wire() if wire is None else wire, params, motion=motion)


# ------------------------------------------------------------------ the executor alone
def test_invariances_are_the_policy_rbfs(policy):
    """Tabulated and interpolated: exact on the grid nodes, within 1e-4 of the largest value between them."""
    executor = PolicyExecutor(policy, 1e-3)
    scale_nu = np.abs(policy.nu(np.linspace(0, policy.length, 2001))).max()
    scale_omega = np.abs(policy.omega(np.linspace(0, policy.length, 2001))).max()
    rng = np.random.default_rng(3)
    for s in np.concatenate([np.linspace(0, policy.length, 7), rng.uniform(0, policy.length, 50)]):
        nu, omega = executor.invariances(s)
        assert nu == pytest.approx(policy.nu(s), abs=1e-4 * scale_nu)
        np.testing.assert_allclose(omega, policy.omega(s), atol=1e-4 * scale_omega)
    node = 17 * executor._ds
    assert executor.invariances(node)[0] == pytest.approx(policy.nu(node), abs=1e-12)
    assert executor.invariances(-1.0)[0] == pytest.approx(policy.nu(0.0), abs=1e-12)


def test_tabulated_path_is_the_policy_rollout(policy):
    executor = PolicyExecutor(policy, 1e-3)
    positions, quaternions = policy.rollout(np.zeros(3), np.array([1.0, 0, 0, 0]))
    p_end, q_end = executor.path_pose(policy.length)
    assert np.linalg.norm(np.array(p_end) - positions[-1]) < 2e-3
    assert Q.angle_between(np.array(q_end), quaternions[-1]) < 0.02


@pytest.mark.parametrize("projection", ["sum", "path"])
def test_measured_phase_of_the_demonstration_is_its_offline_phase(demo, policy, projection):
    """On a fixed object, the projection of Eq. 23 reproduces the phase of Eq. 17 (as encoded), both as the sum
    of its parts and as least squares on the policy's own direction (exact for a motion along the path)."""
    executor = PolicyExecutor(policy, demo.dt, params=ExecutorParams(delta=0.0, projection=projection))
    executor.reset(demo.positions[0], demo.quaternions[0])
    s = np.array([executor.step(p, q).s for p, q in zip(demo.positions[1:], demo.quaternions[1:])])
    offline = encode(demo.positions, demo.quaternions, demo.dt, policy.gamma).s[1:]
    assert np.max(np.abs(s - np.minimum(offline, policy.length))) < 0.01 * policy.length


def test_commands_move_rigidly_with_the_measured_poses(demo, policy):
    """Pose invariance: measured poses moved by a rigid motion give desired poses moved by the same motion."""
    rng = np.random.default_rng(2)
    dq, dp = Q.random(rng), rng.normal(size=3)
    moved_p = dp + Q.rotate(dq, demo.positions[:300])
    moved_q = Q.multiply(dq, demo.quaternions[:300])
    a, b = PolicyExecutor(policy, demo.dt), PolicyExecutor(policy, demo.dt)
    a.reset(demo.positions[0], demo.quaternions[0])
    b.reset(moved_p[0], moved_q[0])
    for k in range(1, 300, 37):
        ca = a.step(demo.positions[k], demo.quaternions[k])
        cb = b.step(moved_p[k], moved_q[k])
        np.testing.assert_allclose(cb.p_d, dp + Q.rotate(dq, ca.p_d), atol=1e-9)
        assert Q.angle_between(cb.q_d, Q.multiply(dq, ca.q_d)) < 1e-7
        assert cb.s == pytest.approx(ca.s, abs=1e-12)


def test_desired_pose_lies_ahead_by_the_named_lead(policy):
    """With δ = 0 the desired pose is ``lead_time`` times the commanded phase rate ahead along the path."""
    p0, q0 = np.zeros(3), np.array([1.0, 0, 0, 0])
    for lead_time in (1e-3, 0.05):
        executor = PolicyExecutor(policy, 1e-3, params=ExecutorParams(delta=0.0, lead_time=lead_time))
        executor.reset(p0, q0, s=0.1)
        command = executor.step(p0, q0)
        rate = command.nu + policy.gamma * np.linalg.norm(command.omega)
        assert command.horizon == pytest.approx(lead_time, rel=1e-9)
        assert command.lead == pytest.approx(rate * lead_time, rel=1e-9)
        # on the straight part the desired position is nu h ahead along x
        np.testing.assert_allclose(command.p_d, [rate * lead_time * command.nu / rate, 0, 0], atol=2e-5)


# ------------------------------------------------------------------ closed loop on the plant
def test_phase_by_projection_tracks_the_arc_length_on_a_moving_wire(policy):
    wire = demo_wire()
    plant = demo_plant(motion=Sway.out_of_plane(wire, amplitude=0.1, lift=0.03))
    executor = PolicyExecutor(policy, 1e-3)
    trace = run_closed_loop(plant, executor, 8.0)
    assert trace.reached_at is not None
    assert executor.step(plant.state.position, plant.state.quaternion).done
    # true phase: Eq. 17 of the ring's motion relative to the wire (what an observer on the wire sees)
    p_rel, q_rel = relative_poses(wire, trace.sigma, trace.psi)
    s_true = encode(p_rel, q_rel, 1e-3, policy.gamma).s
    s_online = trace.commands["s"][1:]  # the executor measures pose k-1 -> k at step k
    online_error = np.max(np.abs(s_online - s_true[:-1]))
    world = world_arc_length(trace.positions, trace.quaternions, policy.gamma)
    world_error = np.max(np.abs(world - s_true))
    assert online_error < 0.02 * policy.length
    assert world_error > 5 * online_error and world_error > 0.1 * policy.length


def test_lag_compensation_overcomes_friction(policy):
    """δ = 0 with friction stalls (not at the end within 2× the demonstrated duration); δ > 0 gets there in 1.3×."""
    stalled = run_closed_loop(demo_plant(friction=True), PolicyExecutor(policy, 1e-3, delta=0.0),
                              2.0 * policy.duration, stop_at_end=True)
    assert stalled.reached_at is None
    compensated = run_closed_loop(demo_plant(friction=True), PolicyExecutor(policy, 1e-3),
                                  1.3 * policy.duration, stop_at_end=True)
    assert compensated.reached_at is not None and compensated.reached_at <= 1.3 * policy.duration
    # the compensated phase ran ahead of the measured one while the ring stuck
    lead = compensated.commands["s_star"] - compensated.commands["s"]
    assert np.max(lead) > 1e-3


class NoisySensor:
    """Wraps a controller: adds white noise to the measured poses it receives (seeded)."""

    def __init__(self, inner, position_noise, orientation_noise, seed=0):
        self.inner, self.sp, self.sq = inner, position_noise, orientation_noise
        self.rng = np.random.default_rng(seed)

    def _noisy(self, p, q):
        turn = Q.from_rotation_vector(self.rng.normal(scale=self.sq, size=3))
        return p + self.rng.normal(scale=self.sp, size=3), Q.multiply(q, turn)

    def reset(self, p, q):
        self.inner.reset(*self._noisy(p, q))

    def step(self, p, q):
        return self.inner.step(*self._noisy(p, q))


def test_lag_compensation_with_sensor_noise(policy):
    """Ten times the demonstration's sensor noise (50 µm, 0.5 mrad per sample): still at the end in 1.3×."""
    executor = NoisySensor(PolicyExecutor(policy, 1e-3), 5e-5, 5e-4)
    trace = run_closed_loop(demo_plant(friction=True), executor, 1.3 * policy.duration, stop_at_end=True)
    assert trace.reached_at is not None
    assert np.all(np.isfinite(trace.commands["s_star"]))


def test_invariant_policy_reaches_the_end_of_a_displaced_wire_and_replay_does_not(demo, policy):
    rng = np.random.default_rng(11)
    base = demo_wire()
    for _ in range(2):
        dq = Q.from_rotation_vector(rng.normal(scale=0.15, size=3))
        dp = rng.normal(scale=0.02, size=3)
        wire = base.placed(base.position + dp, Q.multiply(dq, base.quaternion))
        invariant = run_closed_loop(demo_plant(wire), PolicyExecutor(policy, 1e-3), 1.3 * policy.duration)
        replay = run_closed_loop(demo_plant(wire), Replay(demo.positions, demo.quaternions, demo.dt),
                                 1.3 * policy.duration)
        assert invariant.reached_at is not None
        ratio = np.max(replay.constraint_force) / np.max(invariant.constraint_force)
        assert replay.reached_at is None or ratio > 5.0
        assert ratio > 5.0


# ------------------------------------------------------------------ degenerate input
def paused_policy(length=0.2, n_basis=40):
    """A policy that slides at 0.1 m/s, but whose ν and ω vanish (below 1e-7) around the middle of the phase."""
    centers = np.linspace(0.0, length, n_basis)
    spacing = centers[1] - centers[0]
    widths = np.full(n_basis, math.log(2.0) / (0.5 * spacing) ** 2)
    w_nu = np.where(np.abs(centers - 0.5 * length) < 0.06 * length, 0.0, 0.1)
    return InvariantPolicy(centers, widths, w_nu, np.zeros((3, n_basis)), 0.01, length, 2.0, 1e-3)


def test_a_pause_in_the_policy_is_crossed_with_lag_compensation():
    policy = paused_policy()
    assert abs(policy.nu(0.5 * policy.length)) < 1e-7
    wire = Wire([Line(0.2)])
    plant = RingOnWire(wire)
    crossed = run_closed_loop(plant, PolicyExecutor(policy, 1e-3), 5.0)
    assert crossed.reached_at is not None
    for values in crossed.commands.values():
        assert np.all(np.isfinite(values))
    plant = RingOnWire(wire)
    stuck = run_closed_loop(plant, PolicyExecutor(policy, 1e-3, delta=0.0), 5.0)
    assert stuck.reached_at is None and 0.3 * wire.length < stuck.sigma[-1] < 0.5 * wire.length
    assert all(np.all(np.isfinite(v)) for v in stuck.commands.values())


def test_zero_length_steps_and_flipped_quaternions_are_harmless(demo, policy):
    a, b = PolicyExecutor(policy, demo.dt), PolicyExecutor(policy, demo.dt)
    p, q = demo.positions[1000], demo.quaternions[1000]
    a.reset(p, q, s=0.2)
    b.reset(p, -q, s=0.2)
    for _ in range(5):  # standing still: zero-length steps
        ca, cb = a.step(p, q), b.step(p, -q)
        assert np.all(np.isfinite(ca.p_d)) and np.all(np.isfinite(ca.q_d))
        np.testing.assert_allclose(ca.p_d, cb.p_d, atol=1e-12)
        assert Q.angle_between(ca.q_d, cb.q_d) < 1e-9
        assert ca.s == cb.s == pytest.approx(0.2)
    # a sign flip between two measurements is no motion at all
    flipped = a.step(p, -q)
    assert flipped.s == pytest.approx(0.2, abs=1e-12)
    assert np.dot(flipped.q_d, ca.q_d) > 0  # the desired quaternion keeps its sign


def test_bad_input_raises_value_error(policy):
    executor = PolicyExecutor(policy, 1e-3)
    with pytest.raises(ValueError, match="reset"):
        executor.step(np.zeros(3), [1.0, 0, 0, 0])
    executor.reset(np.zeros(3), [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="position contains NaN"):
        executor.step([0.0, np.nan, 0.0], [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="quaternion contains NaN"):
        executor.step(np.zeros(3), [np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="quaternion contains NaN"):
        executor.step(np.zeros(3), [np.inf, 0, 0, 0])
    with pytest.raises(ValueError, match="not a unit quaternion"):
        executor.step(np.zeros(3), [1.01, 0, 0, 0])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        executor.step(np.zeros(4), [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="delta"):
        PolicyExecutor(policy, 1e-3, delta=-0.1)
    with pytest.raises(ValueError, match="dt"):
        PolicyExecutor(policy, 0.0)
    with pytest.raises(ValueError, match="lead_time"):
        ExecutorParams(lead_time=-1.0)
    # a quaternion within the 1e-3 tolerance is accepted (and normalised)
    command = executor.step(np.zeros(3), [1.0005, 0, 0, 0])
    assert np.linalg.norm(command.q_d) == pytest.approx(1.0)


def test_replay_yields_the_demonstrations_own_invariances():
    """With ``smoothing=0`` the replay's ν, ω are Eqs. 13-14 of the increment into each sample; filtered, they
    follow the fitted policy along the slide (the noise averaged out)."""
    from pitrepro.representation import encode

    demo = load_demo("ring_on_wire")
    raw = Replay(demo.positions, demo.quaternions, demo.dt, smoothing=0.0)
    inv = encode(demo.positions, demo.quaternions, demo.dt)
    commands = [raw.step() for _ in range(len(demo.t))]
    np.testing.assert_allclose([c.nu for c in commands[1:]], inv.nu, atol=1e-12)
    np.testing.assert_allclose([c.omega for c in commands[1:]], inv.omega, atol=1e-12)
    filtered = Replay(demo.positions, demo.quaternions, demo.dt)
    assert np.std(np.diff(filtered.nu)) < 0.1 * np.std(np.diff(raw.nu))
    policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
    assert filtered.nu.max() == pytest.approx(policy.nu(np.linspace(0, policy.length, 2001)).max(), rel=0.05)
    with pytest.raises(ValueError, match="smoothing"):
        Replay(demo.positions, demo.quaternions, demo.dt, smoothing=-1.0)


def test_end_push_presses_on_until_stalled(policy):
    """With ``end_push`` the executor at the end of the policy presses along the final x axis, the press growing
    at the floor rate while the tool stands still, and reports done only at the full press; a tool that keeps
    moving is done after ``max_overrun``; without it, done at once."""
    params = ExecutorParams(end_push=0.005, max_overrun=0.004)
    p0, q0 = np.array([0.1, -0.2, 0.3]), Q.normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    axis = Q.rotate(q0, np.array([1.0, 0.0, 0.0]))
    plain = PolicyExecutor(policy, 1e-3)
    plain.reset(p0, q0, s=policy.length)
    assert plain.step(p0, q0).done
    executor = PolicyExecutor(policy, 1e-3, params=params)
    executor.reset(p0, q0, s=policy.length)
    steps = [executor.step(p0, q0) for _ in range(600)]
    n_full = int(np.argmax([c.done for c in steps]))
    assert n_full == pytest.approx(params.end_push / (params.min_phase_rate * 1e-3), abs=2)
    press = (steps[n_full].p_d - p0) @ axis
    assert press == pytest.approx(params.end_push + params.min_phase_rate * params.lead_time, rel=0.05)
    assert np.linalg.norm(steps[n_full].p_d - p0 - press * axis) < 1e-3 * press + 1e-4
    assert all(c.nu >= params.min_phase_rate for c in steps)
    moving = PolicyExecutor(policy, 1e-3, params=params)
    moving.reset(p0, q0, s=policy.length)
    k, p = 0, p0.copy()
    while not moving.step(p, q0).done:
        p = p + 2 * params.min_phase_rate * 1e-3 * axis  # faster than the press: it never grows
        k += 1
        assert k < 1000
    assert (p - p0) @ axis == pytest.approx(params.max_overrun, abs=5e-5)
    with pytest.raises(ValueError, match="end_push"):
        ExecutorParams(end_push=-1.0)


def test_path_projection_discounts_motion_off_the_policys_direction(policy):
    """Where the policy mostly turns (its screw), a translation along x moves the least-squares phase by the
    translation's share of the direction, the plain sum by the whole translation."""
    executor = {name: PolicyExecutor(policy, 1e-3, params=ExecutorParams(delta=0.0, projection=name))
                for name in ("sum", "path")}
    s_grid = np.linspace(0.0, policy.length, 4001)
    values = [executor["path"].invariances(s) for s in s_grid]
    nu, omega = np.array([v[0] for v in values]), np.array([np.linalg.norm(v[1]) for v in values])
    share = nu / (nu + policy.gamma * omega)
    i = int(np.argmin(np.where(omega > 1.0, share, np.inf)))  # the most rotational point with a fast turn
    assert share[i] < 0.5
    p0, q0 = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    moved = {}
    for name, ex in executor.items():
        ex.reset(p0, q0, s=s_grid[i])
        moved[name] = ex.step(np.array([1e-4, 0.0, 0.0]), q0).s - s_grid[i]
    alpha, beta = share[i], 1.0 - share[i]
    assert moved["sum"] == pytest.approx(1e-4, rel=1e-6)
    assert moved["path"] == pytest.approx(1e-4 * alpha / (alpha ** 2 + beta ** 2), rel=1e-6)
    assert moved["path"] < 0.8 * moved["sum"]
    weighted = PolicyExecutor(policy, 1e-3, params=ExecutorParams(delta=0.0, projection="path",
                                                                   translation_weight=0.1))
    weighted.reset(p0, q0, s=s_grid[i])
    moved_weighted = weighted.step(np.array([1e-4, 0.0, 0.0]), q0).s - s_grid[i]
    assert moved_weighted == pytest.approx(1e-4 * 0.1 * alpha / (0.1 * alpha ** 2 + beta ** 2), rel=1e-6)


def test_a_guard_holds_the_phase_until_the_tool_is_stalled(policy):
    """At a guard the measured phase stops however far the tool moves (up to ``guard_overrun``), the command
    presses on along x, and once the tool stands still for the full press the phase resumes from the guard."""
    guard = 0.5 * policy.length
    params = ExecutorParams(guards=(guard,), guard_push=0.004, guard_overrun=0.02, delta=0.0)
    executor = PolicyExecutor(policy, 1e-3, params=params)
    p0, q0 = np.array([0.1, -0.2, 0.3]), Q.normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    axis = Q.rotate(q0, np.array([1.0, 0.0, 0.0]))
    executor.reset(p0, q0, s=guard - 0.002)
    p = p0.copy()
    for _ in range(800):  # 8 mm along x at the floor rate: past the guard, not past the overrun
        p = p + params.min_phase_rate * 1e-3 * axis
        c = executor.step(p, q0)
        assert c.s <= guard and not c.done
    assert c.s == guard and executor.guarding
    steps = []
    while executor.guarding:  # standing still: the press grows to guard_push
        steps.append(executor.step(p, q0))
        assert len(steps) < 2000
    assert len(steps) == pytest.approx(params.guard_push / (params.min_phase_rate * 1e-3), abs=2)
    press = (steps[-2].p_d - p) @ axis
    assert press == pytest.approx(params.guard_push, rel=0.05)
    assert steps[-1].s == guard
    c = executor.step(p + 1e-3 * axis, q0)
    assert c.s > guard  # the phase moves on from the guard


def test_rest_phases_find_the_demonstrated_pause():
    """The wire demonstration pauses between the slide and the screw (``wire.PAUSE``): one rest, at the offline
    phase of the middle of the pause (within 3 mm); the rests at the start and the end give no guard; a ``gamma``
    that is NaN, negative or not a number is refused."""
    from pitrepro.experiments import wire
    from pitrepro.execution import rest_phases
    from pitrepro.representation import fitting_phase

    demo = wire.demonstration(seed=7)
    policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
    rests = rest_phases(policy)
    s = fitting_phase(encode(demo.positions, demo.quaternions, demo.dt, policy.gamma))
    pause = s[int(np.searchsorted(demo.t, wire.SLIDE_DURATION + 0.5 * wire.PAUSE))]
    assert len(rests) == 1 and abs(rests[0] - pause) < 3e-3
    with pytest.raises(ValueError, match="fraction"):
        rest_phases(policy, fraction=1.5)
    for gamma in (float("nan"), -0.01, float("inf"), "0.01"):
        with pytest.raises(ValueError, match="gamma"):
            rest_phases(policy, gamma=gamma)


def test_new_executor_parameters_reject_bad_input(policy):
    with pytest.raises(ValueError, match="projection"):
        ExecutorParams(projection="nearest")
    for weight in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="translation_weight"):
            ExecutorParams(projection="path", translation_weight=weight)
    for guards in ((0.2, 0.1), (-0.1,), (float("nan"),), "abc"):
        with pytest.raises(ValueError, match="guards"):
            ExecutorParams(guards=guards)
    with pytest.raises(ValueError, match="guard_push"):
        ExecutorParams(guards=(0.1,), guard_push=0.0)
    with pytest.raises(ValueError, match="inside the policy"):
        PolicyExecutor(policy, 1e-3, params=ExecutorParams(guards=(policy.length,)))


# ------------------------------------------------------------------ the compiled kernels are their own Python
def _random_pose_stream(rng, n, policy_axis_speed=2e-5):
    """Measured poses drifting along their x axis with noise, sign flips and repeated samples."""
    p, q = np.array([0.3, 0.1, 0.2]), Q.normalize(rng.standard_normal(4))
    out = []
    for _ in range(n):
        if out and rng.random() < 0.05:  # standing still
            out.append(out[-1])
            continue
        p = p + rng.normal(0.0, 3e-5, 3) + policy_axis_speed * Q.rotate(q, np.array([1.0, 0.0, 0.0]))
        q = Q.normalize(Q.multiply(q, Q.exp(rng.normal(0.0, 2e-4, 3))))
        out.append((p.copy(), -q if rng.random() < 0.01 else q.copy()))
    return out


@pytest.mark.parametrize("params", [
    ExecutorParams(),
    ExecutorParams(projection="path", translation_weight=0.1, end_push=0.005),
    ExecutorParams(projection="path", delta=0.5, guard_push=0.001, guard_overrun=0.002, guards=(0.05, 0.1, 0.15)),
], ids=["sum", "path-end-push", "path-guards"])
def test_step_kernel_is_bit_for_bit_its_python(policy, params):
    """The compiled executor step and its uncompiled Python (``.py_func``) agree bit for bit, state included, on a
    seeded stream of measured poses that crosses guards, presses at the end and flips the quaternion's sign."""
    from pitrepro.execution import _GUARD, _check_position, _check_quaternion, _step

    executor = PolicyExecutor(policy, 1e-3, params=params)
    rng = np.random.default_rng(11)
    stream = _random_pose_stream(rng, 1500)
    executor.reset(*stream[0], s=0.04 if params.guards else policy.length - 0.001)
    seen = set()
    for p, q in stream[1:]:
        args = _check_position(p) + _check_quaternion(q)
        state_py, out_py, out = executor._state.copy(), np.empty(10), np.empty(10)
        expected = _step.py_func(executor._table, executor._cfg, state_py, out_py, *args)
        got = _step(executor._table, executor._cfg, executor._state, out, *args)
        assert got == expected
        assert np.array_equal(out, out_py) and np.array_equal(executor._state, state_py)
        seen.add((executor.guarding, executor.push + executor.overrun > 0.0, got[-1]))
    if params.guards:
        assert (True, True, False) in seen and executor._state[_GUARD] >= 1  # pressed at a guard, passed it
    else:
        assert any(done for _, _, done in seen)  # at the end (with end_push: pressed, then done)
        assert any(pressed for _, pressed, _ in seen) == (params.end_push > 0)


def test_interpolation_kernels_are_bit_for_bit_their_python(policy):
    """Path pose, invariances, the press and the quaternion helpers: compiled == Python on random inputs; a NaN
    phase raises instead of reading outside the table."""
    from pitrepro import execution as E

    executor = PolicyExecutor(policy, 1e-3)
    table, length, ds = executor._table, executor.length, executor._ds
    rng = np.random.default_rng(5)
    for s in np.concatenate([rng.uniform(-0.01, length + 0.01, 5000), [0.0, length, 17 * ds]]).tolist():
        assert E._path_pose(table, length, ds, s) == E._path_pose.py_func(table, length, ds, s)
        assert E._invariances(table, length, ds, s) == E._invariances.py_func(table, length, ds, s)
    for _ in range(300):
        q = tuple(Q.normalize(rng.standard_normal(4)).tolist())
        r = tuple(Q.normalize(rng.standard_normal(4)).tolist())
        v = tuple(rng.standard_normal(3).tolist())
        assert E._x_axis(q) == E.x_axis(q)
        assert E._qmul(q, r) == E.qmul(q, r) and E._qrot(q, v) == E.qrot(q, v)
        assert E._rotation_vector(E._qmul(E._qconj(q), r)) == E.rotation_vector(E.qmul(E.qconj(q), r))
        args = (v, q, float(rng.uniform(0, 0.1)), float(rng.uniform(0, 0.005)), float(rng.uniform(0, 0.01)),
                float(rng.normal(0, 1e-5)), 1e-3, 0.01, 0.01, 0.005)
        assert E._press(*args) == E._press.py_func(*args)
    for method in (executor.path_pose, executor.invariances):
        with pytest.raises(ValueError, match="NaN"):
            method(float("nan"))


def test_compiled_square_is_the_interpreters():
    """``square(x)`` compiled calls the C library's ``pow`` as ``x ** 2`` does, not ``x * x`` (which differs
    in the last bit for some arguments: the reason for it)."""
    import numba

    from pitrepro._jit import square

    @numba.njit
    def squares(values):
        out = np.empty_like(values)
        for i in range(values.size):
            out[i] = square(values[i])
        return out

    x = np.random.default_rng(2).standard_normal(100_000)
    interpreted = np.array([v ** 2 for v in x.tolist()])
    assert np.array_equal(squares(x), interpreted)
    assert np.any(x * x != interpreted)


def test_compiled_path_composition_is_the_interpreted_one():
    """The tabulated path (Eqs. 1, 4, 9 composed cell by cell) compiled gives the interpreted function's bits."""
    from pitrepro.execution import _compose_cells

    rng = np.random.default_rng(4)
    advance = rng.uniform(0.0, 2e-4, 3000)
    half = rng.normal(scale=2e-3, size=(3000, 3))
    half[::7] = 0.0  # pauses: cells that do not turn
    compiled = _compose_cells(advance, half)
    interpreted = _compose_cells.py_func(advance, half)
    for a, b in zip(compiled, interpreted):
        assert np.array_equal(a, b)
    assert np.allclose(np.linalg.norm(compiled[1], axis=1), 1.0, atol=1e-12)
