"""Online execution of an invariant policy (Sec. II-B, Eqs. 23–27): pitrepro.execution on the teaching plant."""

import math

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.data import demo_wire, load_demo
from pitrepro.execution import ExecutorParams, PolicyExecutor, Replay, moved_to_start, world_arc_length
from pitrepro.experiments.plants import run_closed_loop
from pitrepro.plants import DEMO_THREAD, FRICTION, PlantParams, RingOnWire, Sway, relative_poses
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


# ------------------------------------------------------------------ the compiled step is its numpy reference
# The compiled kernel and the numpy reference compute the same formulas with other rounding (hypot against sqrt
# of squares in a norm, the order of a dot product, atan2 in another form): each output differs by a few ulps of
# the operands, O(1) m and rad here, i.e. ~1e-15, which e_s = ... - Δs/Δt multiplies by 1/Δt = 1e3. ATOL leaves a
# factor 100 above that; a wrong or missing term moves an output by at least one increment (>= 1e-6 here). RTOL
# covers the outputs that are large (a pose 10 m away, the horizon where the commanded rate is small).
RTOL, ATOL = 1e-9, 1e-10


def stopped_policy(length=0.4, n_basis=80):
    """Slides at 0.1 m/s, stops (ν̂ = ω̂ = 0 exactly: the other basis functions underflow) around the middle of
    the phase, then screws at 2 rad/s about x."""
    centers = np.linspace(0.0, length, n_basis)
    spacing = centers[1] - centers[0]
    widths = np.full(n_basis, math.log(2.0) / (0.5 * spacing) ** 2)
    still = np.abs(centers - 0.5 * length) < 0.25 * length
    w_nu = np.where(still, 0.0, 0.1)
    w_omega = np.zeros((3, n_basis))
    w_omega[0] = np.where(centers > 0.75 * length, 2.0, 0.0)
    return InvariantPolicy(centers, widths, w_nu, w_omega, 0.01, length, 6.0, 1e-3)


def random_state(executor, rng, **fixed):
    """A running state the executor can be in (phase below the next guard, the lag within its bound), seeded;
    ``fixed`` overrides fields."""
    from pitrepro.execution import ExecutorState

    guards, length = executor.params.guards, executor.length
    s = float(fixed.pop("s", rng.uniform(0.0, length)))
    k = int(np.searchsorted(guards, s, side="right"))  # the next guard not passed
    nu, omega = executor.invariances(rng.uniform(0.0, length))
    values = dict(s=s, lag=rng.uniform(0.0, executor.max_lag), push=rng.uniform(0.0, 0.004),
                  overrun=rng.uniform(0.0, 0.004), guard=k, guarding=k < len(guards) and bool(rng.random() < 0.5),
                  p=rng.normal(size=3), q=Q.random(rng), omega=np.array(omega), nu=nu,
                  rate=nu + executor.gamma * math.hypot(*omega), q_d=Q.random(rng))
    values.update(fixed)
    return ExecutorState(**values)


def measured_after(state, rng, move=1e-4, turn=2e-3):
    """A measured pose one period after ``state``: moved by ``move`` along its x axis (and a third of it at
    random), turned by ~``turn`` at random."""
    q = Q.multiply(state.q, Q.exp(rng.normal(scale=turn, size=3)))
    p = state.p + move * Q.rotate(state.q, np.array([1.0, 0.0, 0.0])) + rng.normal(scale=abs(move) / 3, size=3)
    return p, (-q if rng.random() < 0.2 else q)


def assert_kernel_is_reference(executor, state, p, q):
    """One period from ``state``: the compiled step (on a packed copy of the state) and the numpy reference agree
    to rounding, outputs and next state; returns the reference's command."""
    from pitrepro.execution import reference_step
    from pitrepro.execution._kernel import pack_state, unpack_state

    p, q = np.asarray(p, dtype=float), Q.normalize(np.asarray(q, dtype=float))
    table, cfg, _ = executor.kernel_arguments()
    flat, out = pack_state(vars(state)), np.empty(10)
    got = PolicyExecutor.step_kernel(table, cfg, flat, out, *p.tolist(), *q.tolist())
    command, after = reference_step(executor, state, p, q)
    expected = (command.nu, command.s, command.s_star, command.e_s, command.lead, command.horizon)
    np.testing.assert_allclose(got[:6], expected, rtol=RTOL, atol=ATOL)
    assert got[6] == command.done
    np.testing.assert_allclose(out, np.concatenate([command.p_d, command.q_d, command.omega]), rtol=RTOL, atol=ATOL)
    for name, value in unpack_state(flat).items():
        if name in ("guard", "guarding"):
            assert value == getattr(after, name), name
        else:
            np.testing.assert_allclose(value, getattr(after, name), rtol=RTOL, atol=ATOL, err_msg=name)
    return command


PARAMS = {"sum": ExecutorParams(),
          "path-end-push": ExecutorParams(projection="path", translation_weight=0.1, end_push=0.005),
          "path-guards": ExecutorParams(projection="path", delta=0.5, guard_push=0.001, guard_overrun=0.002,
                                        guards=(0.05, 0.1, 0.15)),
          "no-compensation": ExecutorParams(delta=0.0)}


@pytest.mark.parametrize("name", PARAMS)
def test_step_kernel_is_the_reference_on_random_states(policy, name):
    """Seeded random states and measured poses (sign flips included) on the wire demonstration's policy."""
    executor = PolicyExecutor(policy, 1e-3, params=PARAMS[name])
    rng = np.random.default_rng(11)
    for _ in range(300):
        state = random_state(executor, rng)
        assert_kernel_is_reference(executor, state, *measured_after(state, rng))


@pytest.mark.parametrize("name", PARAMS)
def test_step_kernel_is_the_reference_at_the_edges(name):
    """The edges of a period: the phase at 0 moved backwards and at the end (done; pressing with ``end_push``),
    a stretch where ν̂ = ω̂ = 0 (no commanded rate, no axis to project on), a pose 10 m and a half turn away, the
    lag at 0 and at its bound, the press at its limits, a guard reached and passed."""
    policy = stopped_policy()
    guards = (0.05, 0.5 * policy.length, 0.35) if PARAMS[name].guards else ()  # one in the stop
    params = ExecutorParams(**{**PARAMS[name].__dict__, "guards": guards})
    executor = PolicyExecutor(policy, 1e-3, params=params)
    length, rng = policy.length, np.random.default_rng(5)
    assert executor.invariances(0.5 * length) == (0.0, (0.0, 0.0, 0.0))
    half_turn = np.array([0.0, 0.6, -0.48, 0.64])  # exactly: w = 0, the first component > 0 (no sign ambiguity)
    far = dict(move=10.0, turn=1.0)
    cases = [  # (fixed fields of the state, measured pose arguments); each is run from five random states
        ({"s": 0.0}, dict(move=-1e-3)),  # at 0, moving backwards: clipped at 0
        ({"s": length, "push": 0.0, "overrun": 0.0}, {}),  # at the end: done (or starting to press)
        ({"s": length, "push": 0.0049}, dict(move=0.0, turn=0.0)),  # stalled: the press reaches end_push
        ({"s": length, "overrun": 0.0099}, dict(move=1e-3)),  # moving on: the overrun passes max_overrun
        ({"s": length, "overrun": 0.005}, dict(move=-1e-4)),  # pushed back while pressing: no overrun
        ({"s": length - 1e-3, "lag": 0.0}, {}),  # near the end, lead cut at the end
        ({"s": 0.5 * length, "nu": 0.0, "omega": np.zeros(3), "rate": 0.0}, {}),  # in the stop, resting
        ({"s": 0.5 * length}, dict(move=0.0)),  # in the stop, commanded rate 0: horizon 0
        ({"s": 0.9 * length}, far),  # a pose 10 m away: s at the end at once, the lag to 0
        ({"s": 0.2 * length, "lag": executor.max_lag}, dict(move=0.0, turn=0.0)),  # stuck: the lag at its bound
        ({"s": 0.2 * length, "lag": 0.0}, dict(move=1e-2)),  # faster than commanded: the lag clipped at 0
    ]
    for k, guard in enumerate(params.guards):
        cases += [({"s": guard - 1e-6, "guard": k, "push": 0.0, "overrun": 0.0}, {}),  # s* reaches the guard
                  ({"s": guard, "guard": k, "guarding": True, "push": 0.00099}, dict(move=0.0, turn=0.0)),
                  ({"s": guard, "guard": k, "guarding": True, "overrun": 0.00199}, dict(move=1e-3)),
                  ({"s": guard, "guard": k, "guarding": True, "overrun": 0.001}, dict(move=-1e-4))]
    seen = set()
    for fixed, motion in cases:
        for _ in range(5):
            state = random_state(executor, rng, **fixed)
            command = assert_kernel_is_reference(executor, state, *measured_after(state, rng, **motion))
            seen.add((command.done, command.horizon == 0.0, command.s == 0.0))
    for _ in range(5):  # a measured half turn since the last period, exactly and nearly
        state = random_state(executor, rng, q=np.array([1.0, 0.0, 0.0, 0.0]))
        assert_kernel_is_reference(executor, state, state.p, half_turn)
        state = random_state(executor, rng)
        nearly = Q.multiply(state.q, Q.normalize(half_turn + [1e-6, 0.0, 0.0, 0.0]))
        assert_kernel_is_reference(executor, state, state.p, nearly)
    assert {done for done, _, _ in seen} == {True, False}
    assert any(zero_horizon for _, zero_horizon, _ in seen) and any(at_zero for _, _, at_zero in seen)


class StartingAt:
    """An executor that starts at phase ``s`` (whatever the pose: the policy is pose invariant)."""

    def __init__(self, executor, s):
        self.executor, self.start = executor, s

    def reset(self, p, q):
        self.executor.reset(p, q, s=self.start)

    def step(self, p, q):
        return self.executor.step(p, q)


@pytest.mark.parametrize("name, start", [("sum", 0.0), ("path-guards", 0.0), ("path-end-push", -0.03)])
def test_reference_executor_runs_the_same_closed_loop(policy, name, start):
    """``reference=True`` on the teaching plant (from the start across the guards; 3 cm before the end, pressing
    at the end): the same commands as the compiled kernel to rounding. The plant and the phase integrate the
    per-period differences (~1e-15, RTOL/ATOL above) over 1500 periods: at most ~1e-12, against 1e-9 here."""
    start = start % policy.length
    record = ("s", "s_star", "e_s", "nu", "omega", "lead", "q_d", "done")
    compiled, reference = (
        run_closed_loop(demo_plant(), StartingAt(PolicyExecutor(policy, 1e-3, params=PARAMS[name],
                                                                reference=reference), start), 1.5, record=record)
        for reference in (False, True))
    assert compiled.commands["s"][-1] > start + 0.02  # it moved on
    assert np.array_equal(reference.commands.pop("done"), compiled.commands.pop("done"))
    np.testing.assert_allclose(reference.desired_positions, compiled.desired_positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reference.positions, compiled.positions, rtol=0, atol=1e-9)
    for key, values in compiled.commands.items():
        np.testing.assert_allclose(reference.commands[key], values, rtol=1e-9, atol=1e-9, err_msg=key)


def test_the_kernel_seam_is_the_executors_step(policy):
    """``step_kernel`` is the compiled step itself, ``kernel_arguments()`` the executor's own arrays: calling
    the kernel on them is exactly :meth:`PolicyExecutor.step` (the same bits), the state read back by name."""
    from pitrepro.execution import _step

    assert PolicyExecutor.step_kernel is _step
    a, b = PolicyExecutor(policy, 1e-3), PolicyExecutor(policy, 1e-3)
    assert b.step_kernel is _step
    table, cfg, state = b.kernel_arguments()
    assert state is b.kernel_arguments()[2]
    rng = np.random.default_rng(3)
    p, q = np.array([0.1, 0.2, 0.3]), Q.random(rng)
    a.reset(p, q)
    b.reset(p, q)
    for _ in range(50):
        p = p + 1e-4 * Q.rotate(q, np.array([1.0, 0.0, 0.0]))
        expected, out = a.step(p, q), np.empty(10)
        got = b.step_kernel(table, cfg, state, out, *p.tolist(), *q.tolist())
        assert got == (expected.nu, expected.s, expected.s_star, expected.e_s, expected.lead, expected.horizon,
                       expected.done)
        assert np.array_equal(out, np.concatenate([expected.p_d, expected.q_d, expected.omega]))
    assert b.s == b.state.s == a.s > 0.0
    with pytest.raises(ValueError, match="reference"):
        PolicyExecutor(policy, 1e-3, reference="yes")


def test_interpolation_kernels_are_the_grid_interpolation(policy):
    """Path pose and invariances compiled: the reference's linear interpolation on the grid (clipped to
    ``[0, L]``); the scalar quaternion helpers compiled: bit for bit their plain Python; a NaN phase raises
    instead of reading outside the table."""
    from pitrepro import execution as E

    executor = PolicyExecutor(policy, 1e-3)
    length, ds = executor.length, executor.grid_spacing
    rng = np.random.default_rng(5)
    for s in np.concatenate([rng.uniform(-0.01, length + 0.01, 2000), [0.0, length, 17 * ds]]).tolist():
        p, q = executor.path_pose(s)
        np.testing.assert_allclose(p, E.on_grid(executor, executor.path_positions, s), rtol=0, atol=ATOL)
        np.testing.assert_allclose(q, Q.normalize(E.on_grid(executor, executor.path_quaternions, s)), atol=ATOL)
        nu, omega = executor.invariances(s)
        np.testing.assert_allclose([nu, *omega], E.on_grid(executor, executor.path_invariances, s), atol=ATOL)
    for _ in range(300):
        q = tuple(Q.normalize(rng.standard_normal(4)).tolist())
        r = tuple(Q.normalize(rng.standard_normal(4)).tolist())
        v = tuple(rng.standard_normal(3).tolist())
        assert E._x_axis(q) == E.x_axis(q)
        assert E._qmul(q, r) == E.qmul(q, r) and E._qrot(q, v) == E.qrot(q, v)
        assert E._rotation_vector(E._qmul(E._qconj(q), r)) == E.rotation_vector(E.qmul(E.qconj(q), r))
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


def test_compiled_path_composition_is_the_products_of_eq_9_steps():
    """The tabulated path (Eqs. 1, 4, 9 composed cell by cell) compiled: the same products with the numpy
    quaternions, to the rounding of 3000 cells (~3000 × 1e-16 relative)."""
    from pitrepro.execution import _compose_cells

    rng = np.random.default_rng(4)
    advance = rng.uniform(0.0, 2e-4, 3000)
    half = rng.normal(scale=2e-3, size=(3000, 3))
    half[::7] = 0.0  # pauses: cells that do not turn
    P, Qs = _compose_cells(advance, half)
    p, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    for i in range(3000):
        p = p + advance[i] * Q.rotate(q, np.array([1.0, 0.0, 0.0]))  # along x of the previous pose
        q = Q.normalize(Q.multiply(q, Q.exp(half[i])))  # body-frame rotation
        np.testing.assert_allclose(P[i + 1], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Qs[i + 1], q, rtol=0, atol=1e-12)
    assert np.allclose(np.linalg.norm(Qs, axis=1), 1.0, atol=1e-12)


def test_a_trajectory_moved_to_a_start_keeps_its_shape_in_its_first_pose_frame():
    rng = np.random.default_rng(3)
    positions = np.cumsum(rng.normal(scale=1e-3, size=(50, 3)), axis=0)
    quaternions = Q.canonical(Q.from_rotation_vector(np.cumsum(rng.normal(scale=0.02, size=(50, 3)), axis=0)))
    p_start, q_start = np.array([0.4, -0.1, 0.3]), Q.from_rotation_vector([0.3, -1.2, 2.0])
    p, q = moved_to_start(positions, quaternions, p_start, q_start)
    assert np.allclose(p[0], p_start) and abs(abs(float(q[0] @ q_start)) - 1.0) < 1e-12
    # every sample seen from the first pose is where it was: R(q(0))^T (p(k) - p(0)) and q̄(0) q(k)
    R0, R0_moved = Q.matrix_from_quaternion(quaternions[0]), Q.matrix_from_quaternion(q[0])
    assert np.allclose((positions - positions[0]) @ R0, (p - p[0]) @ R0_moved, atol=1e-12)
    rel = Q.canonical(Q.multiply(Q.conjugate(quaternions[0]), quaternions))
    rel_moved = Q.canonical(Q.multiply(Q.conjugate(q[0]), q))
    assert np.allclose(rel, rel_moved, atol=1e-12)
    for bad, field in (((positions[:, :2], quaternions, p_start, q_start), "positions"),
                       ((positions, quaternions, [0.0, np.nan, 0.0], q_start), "p_start"),
                       ((positions, quaternions, p_start, [1.0, 1.0, 0.0, 0.0]), "q_start")):
        with pytest.raises(ValueError, match=field):
            moved_to_start(*bad)
