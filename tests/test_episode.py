"""The episode runner: sources, the sensor's tool-weight removal, stop rules, the logged Run."""

import copy

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.experiments.episode import LineSource, ReplaySource, Run, _tool_weight, run_episode


@pytest.fixture(scope="module")
def world():
    from pitrepro.sim.world import World, WorldConfig

    w = World(WorldConfig(tool="ring", grasp_offset_position=(0.002, -0.003, 0.004)))
    yield w
    w.close()


def _controller(world, **changes):
    return AdaptiveImpedanceController(AICParameters(**changes), world.robot.torque_limits, world.robot.dt)


def test_tool_weight_removal_matches_the_world_at_random_orientations(world):
    """The episode's scalar gravity wrench (weight and centre of mass read once) equals
    ``World.tool_gravity_wrench`` at any orientation, with a grasp offset (centre of mass off the TCP)."""
    (gx, gy, gz), c = _tool_weight(world)
    assert gz == pytest.approx(-world.config.tool_mass * world.config.gravity)
    assert np.linalg.norm(c) > 1e-3
    rng = np.random.default_rng(5)
    for q in Q.normalize(rng.normal(size=(20, 4))):
        expected = world.tool_gravity_wrench(q)
        f = Q.rotate(Q.conjugate(q), np.array([gx, gy, gz]))
        np.testing.assert_allclose(np.concatenate([f, np.cross(c, f)]), expected, atol=1e-12)


def test_an_episode_at_rest_logs_every_step_and_reads_no_contact(world):
    """A line source with nothing to do (settling only): the arm holds still, the sensor without the tool weight
    reads about zero, no contact, the stop rule ends the run at the step it names."""
    world.reset(world.config.q0)
    source = LineSource(nu=0.01, travel=0.01, settle=1.0)
    seen = []

    def measure(world, t):
        seen.append(t)
        return {"t_world": world.t}

    def stop(step):
        return "enough" if step.k == 199 else None

    run = run_episode(world, source, _controller(world), stop=stop, t_max=1.0, measure=measure, measure_every=50)
    assert isinstance(run, Run) and run.ended == "enough"
    assert len(run.t) == 200 and run.t[-1] == pytest.approx(0.2)
    np.testing.assert_allclose(np.diff(run.t), world.robot.dt)
    assert run.contact_force.max() == 0.0
    # the tool's weight (1.96 N) is removed: what is left averages out (the reading at rest flips by a few tenths
    # of a newton with the arm's small oscillation under zero stiffness)
    assert np.abs(run.wrench[1:, :3].mean(axis=0)).max() < 0.2
    assert np.linalg.norm(run.position[-1] - run.position[0]) < 1e-3
    np.testing.assert_allclose(run.measurements["t"], [0.001, 0.051, 0.101, 0.151, 0.2], atol=1e-9)
    np.testing.assert_allclose(run.measurements["t_world"], run.measurements["t"])
    summary = run.summary()
    assert summary["ended"] == "enough" and summary["success"] is None and summary["contact_force_p99_N"] == 0.0


def test_the_source_sees_the_sensor_without_the_tools_weight(world):
    """The source reads the wrench the controller gets and the log keeps: the sensor minus the tool's weight
    (1.96 N), on the one-call path and the general one alike (the bulb's detection reads it)."""

    class Recording(LineSource):
        def start(self, robot, state):
            super().start(robot, state)
            self.seen = []

        def __call__(self, state):
            self.seen.append(state.wrench.copy())
            return super().__call__(state)

    class General(AdaptiveImpedanceController):  # offers no compiled period: the runner's general path
        offers_compiled_period = False

    weight = world.config.tool_mass * world.config.gravity
    for controller_class in (AdaptiveImpedanceController, General):
        world.reset(world.config.q0)
        source = Recording(nu=0.01, travel=0.01, settle=1.0)
        controller = controller_class(AICParameters(), world.robot.torque_limits, world.robot.dt)
        run = run_episode(world, source, controller, t_max=0.2)
        seen = np.array(source.seen)
        np.testing.assert_array_equal(seen, run.wrench)
        assert np.abs(seen[1:, :3].mean(axis=0)).max() < 0.1 * weight


def test_a_line_source_moves_the_tcp_along_its_x_axis(world):
    world.reset(world.config.q0)
    start = world.robot.read()
    axis = Q.rotate(start.quaternion, np.array([1.0, 0.0, 0.0]))
    run = run_episode(world, LineSource(nu=0.05, travel=0.02, settle=0.05), _controller(world), t_max=1.0)
    progress = (run.position - start.position) @ axis
    assert progress[-1] == pytest.approx(0.02, abs=2e-3)
    lateral = run.position - start.position - np.outer(progress, axis)
    assert np.abs(lateral).max() < 3e-3
    assert run.done_at == pytest.approx(0.05 + 0.4, abs=2e-3)
    np.testing.assert_array_equal(run.stiffness[:, 1:3], 0.0)  # Eq. 31: compliant laterally


def test_replay_source_checks_the_sampling_and_yields_the_demonstrations_invariances(world):
    from pitrepro.data import ring_on_wire_demo

    demo = ring_on_wire_demo()
    source = ReplaySource(demo.positions, demo.quaternions, demo.dt)
    state = world.robot.read()
    source.start(world.robot, state)
    p_d, q_d, nu, omega, phase, done = source(state)
    np.testing.assert_array_equal(p_d, demo.positions[0])
    assert not done and phase == 0.0
    values = [source(state) for _ in range(2000)]
    assert max(v[2] for v in values) > 0.01  # the demonstrated slide speed drives the stiffness
    bad = ReplaySource(demo.positions, demo.quaternions, 2 * demo.dt)
    with pytest.raises(ValueError, match="sampled"):
        bad.start(world.robot, state)


def test_episode_rejects_bad_arguments(world):
    with pytest.raises(ValueError, match="t_max"):
        run_episode(world, LineSource(0.01, 0.01), _controller(world), t_max=float("nan"))
    with pytest.raises(ValueError, match="measure_every"):
        run_episode(world, LineSource(0.01, 0.01), _controller(world), measure_every=0)
    with pytest.raises(ValueError, match="nu and travel"):
        LineSource(nu=0.0, travel=0.01)


def test_rod_drive_tabulates_the_operators_motion_exactly():
    """Tabulated a block at a time (RodDrive with dt: Rod.drive_rows) or driven once per period (Rod.drive) with
    the same motion values: the same constraint targets and weight points, bit for bit."""
    import pybullet as p

    from pitrepro.experiments.disturbances import OperatorMotion
    from pitrepro.experiments.episode import RodDrive
    from pitrepro.sim import scene
    from pitrepro.sim.world import World, WorldConfig

    motion = OperatorMotion(6.0, rng=3)
    worlds = [World(WorldConfig(tool="ring", visual_shapes=False)) for _ in range(2)]
    try:
        rods = [w.add_rod(scene.demo_wire(), radius=0.005) for w in worlds]
        block = 300
        a = RodDrive(rods[0], motion, 1e-3, block=block)
        for k in range(1, 1000):
            if (k - 1) % block == 0:  # the block that a evaluates now
                times = (k + np.arange(block)) * 1e-3
                rotations, rates = motion.rotation_vector(times), motion.angular_velocity(times)
            a.apply(k * 1e-3)
            rods[1].drive(rotations[(k - 1) % block], rates[(k - 1) % block])
            np.testing.assert_allclose(rotations[(k - 1) % block], motion.rotation_vector(k * 1e-3), atol=1e-15)
            np.testing.assert_allclose(rates[(k - 1) % block], motion.angular_velocity(k * 1e-3), atol=1e-15)
            for c0, c1 in zip(rods[0].constraints, rods[1].constraints):
                assert (p.getConstraintInfo(c0, physicsClientId=worlds[0].client)
                        == p.getConstraintInfo(c1, physicsClientId=worlds[1].client))
            for x, y in zip(rods[0].com_points, rods[1].com_points):
                np.testing.assert_array_equal(x, y)
            for rod in rods:  # the tuples the world hands PyBullet are the same points, on both paths
                assert rod.com_tuples == [tuple(point.tolist()) for point in rod.com_points]
            assert rods[0]._last == rods[1]._last
        assert np.linalg.norm(motion.angular_velocity(0.999)) > 0
        with pytest.raises(ValueError, match="NaN or inf"):
            rods[0].drive_rows(np.full((2, 3), np.nan), np.zeros((2, 3)))
        with pytest.raises(ValueError, match="shape"):
            rods[0].drive_rows(np.zeros((2, 3)), np.zeros((3, 3)))
        rows = rods[0].drive_rows(np.zeros((2, 3)), np.zeros((2, 3)))
        rods[0].rotate_about_clamp([0.0, 0.0, 0.01])
        with pytest.raises(ValueError, match="placed anew"):
            rods[0].drive_row(rows[0])
    finally:
        for w in worlds:
            w.close()


def test_the_garbage_collector_is_paused_in_the_loop_and_restored_even_when_it_raises(world):
    """The loop pauses the cyclic collector (a full collection would land in some period) and switches it back
    on afterwards, also when a callback raises; a collector the caller had switched off stays off."""
    import gc

    world.reset(world.config.q0)
    seen = []

    def stop(step):
        seen.append(gc.isenabled())
        if step.k == 5:
            raise RuntimeError("a failing stop rule")
        return None

    assert gc.isenabled()
    with pytest.raises(RuntimeError, match="failing stop rule"):
        run_episode(world, LineSource(nu=0.01, travel=0.01), _controller(world), stop=stop, t_max=0.1)
    assert seen == [False] * 6 and gc.isenabled()
    gc.disable()
    try:
        run_episode(world, LineSource(nu=0.01, travel=0.01), _controller(world), t_max=0.01)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_the_weight_removal_kernel_computes_its_reference():
    """The compiled removal of the tool's weight from the wrist sensor equals the numpy reference
    ``without_tool_weight`` (f = Rᵀ m g, m = c × f), and the reference removes a hanging tool's reading exactly."""
    from pitrepro import quaternion as Q
    from pitrepro.experiments.episode import _without_weight, without_tool_weight

    rng = np.random.default_rng(11)
    for _ in range(200):
        q, wrench = Q.random(rng), rng.normal(size=6) * 10
        g, c = rng.normal(size=3), rng.normal(size=3) * 0.05
        compiled = np.full(6, np.nan)
        _without_weight(q, wrench, *g, *c, compiled)
        np.testing.assert_allclose(compiled, without_tool_weight(q, wrench, g, c), rtol=1e-12, atol=1e-12)
    # the tool hanging straight down, its centre of mass off the axis: its weight and moment are removed exactly
    hanging = np.array([1.0, 0.0, 0.0, 0.0])
    centre, weight = np.array([0.01, 0.0, 0.05]), np.array([0.0, 0.0, -2.0])
    reading = np.concatenate([weight, np.cross(centre, weight)])
    np.testing.assert_allclose(without_tool_weight(hanging, reading, weight, centre), np.zeros(6), atol=1e-15)
    out = np.full(6, np.nan)
    _without_weight(hanging, reading, *weight, *centre, out)
    np.testing.assert_allclose(out, np.zeros(6), atol=1e-15)


def test_the_weight_removal_names_a_sensor_reading_of_the_wrong_shape(world):
    """The compiled weight removal indexes the quaternion and the wrench without checks: a state whose reading has
    the wrong shape is named before it runs; lists are converted (the same numbers as arrays)."""
    from pitrepro.experiments.episode import _tool_weight, _weightless

    gravity, centre = _tool_weight(world)
    weight = (*gravity, *centre)
    world.reset(world.config.q0)
    world.step()
    state = world.robot.read()  # the cached reading: each case below works on a copy
    reference = _weightless(copy.copy(state), weight)
    assert np.abs(reference - state.wrench).max() > 0.5  # the tool's weight (1.96 N) was removed
    for name, value in (("wrench", state.wrench[:5]), ("quaternion", np.zeros(3))):
        bad = copy.copy(state)
        setattr(bad, name, value)
        with pytest.raises(ValueError, match=f"state.{name} must have shape"):
            _weightless(bad, weight)
    listed = copy.copy(state)
    listed.wrench, listed.quaternion = state.wrench.tolist(), state.quaternion.tolist()
    np.testing.assert_array_equal(_weightless(listed, weight), reference)


@pytest.mark.slow
def test_the_one_call_policy_period_logs_the_same_bits_as_the_three_calls(monkeypatch):
    """With an invariant policy and the AIC the runner makes one compiled call per period (executor, weight
    removal, controller); a subclass of the source takes the general path of three calls: on a moving rod, through
    the contact and a few inertia refreshes, every logged number is the same."""
    from pitrepro.experiments import episode, wire

    class ThreeCalls(episode.PolicySource):
        pass

    _, policy = wire._default_demo(7)
    runs = []
    for source_class in (episode.PolicySource, ThreeCalls):
        monkeypatch.setattr(wire, "PolicySource", source_class)
        scenario = wire.trial_scenario("policy_aic_moving", 12.0, 3, wire.TrialSettings())
        scenario.t_max = 1.5
        runs.append(wire.run_policy_on_rod(policy, scenario, seed=3))
    fused, general = runs
    assert len(fused.t) == 1500 and fused.contact_force.max() > 1.0  # in contact with the rod
    for name in ("t", "phase", "position", "quaternion", "desired", "wrench", "contact_force", "tau", "q",
                 "stiffness", "saturated", "nu", "omega"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(general, name), err_msg=name)


@pytest.mark.slow
def test_the_one_call_policy_period_raises_the_executors_and_the_controllers_errors(world):
    """Bad input to the one-call period gives the same ValueErrors as the separate calls, naming the problem:
    a NaN or non-unit measured pose (the executor's checks), a NaN joint velocity (the controller's)."""
    from pitrepro.experiments.episode import PolicySource, _PolicyAICPeriod
    from pitrepro.representation import InvariantPolicy

    world.reset(world.config.q0)
    state = world.robot.read()
    t = np.linspace(0.0, 1.0, 101)
    positions = state.position + np.outer(t, [0.05, 0.0, 0.0])
    policy = InvariantPolicy.fit(positions, np.tile(state.quaternion, (101, 1)), 0.01)

    def period():
        source = PolicySource(policy)
        source.start(world.robot, world.robot.read())
        return _PolicyAICPeriod(source, _controller(world), (0.0,) * 6)

    ok = period()(world.robot.read())
    assert np.all(np.isfinite(ok[7])) and ok[7].shape == (7,)  # the torque
    cases = [("position", lambda s: s.position.__setitem__(1, np.nan), "measured position contains NaN"),
             ("quaternion", lambda s: s.quaternion.__setitem__(0, 0.9), "not a unit quaternion"),
             ("dq", lambda s: s.dq.__setitem__(2, np.nan), "dq")]
    for name, spoil, message in cases:
        world.reset(world.config.q0)  # a new state (reading again without a step returns the same one)
        bad = world.robot.read()
        spoil(bad)
        with pytest.raises(ValueError, match=message):
            period()(bad)


@pytest.mark.slow
def test_the_one_call_controller_period_of_any_source_logs_the_same_bits(monkeypatch):
    """Any source with the AIC: the runner calls the controller's kernel directly; a subclass of the
    controller takes the general path. A replay with the AIC on a moving rod logs the same numbers either way."""
    from pitrepro.control import AdaptiveImpedanceController as AIC
    from pitrepro.experiments import wire

    class Separate(AIC):
        pass

    runs = []
    for controller_class in (AIC, Separate):
        monkeypatch.setattr(wire, "AdaptiveImpedanceController", controller_class)
        runs.append(wire.run_condition("replay_aic_moving", 9.0, 4))
    one, separate = runs
    assert len(one.t) > 1000 and one.contact_force.max() > 1.0
    for name in ("t", "phase", "position", "wrench", "contact_force", "tau", "q", "stiffness", "saturated", "nu",
                 "omega"):
        np.testing.assert_array_equal(getattr(one, name), getattr(separate, name), err_msg=name)


def test_a_source_commanding_lists_takes_the_controllers_conversion(world):
    """A source may return lists or tuples: the one-call period hands them to ``controller.torques``, which
    converts them, so the run is the same as with arrays; a wrong shape is named."""

    class Lists(LineSource):
        def __call__(self, state):
            p_d, q_d, nu, omega, phase, done = super().__call__(state)
            return p_d.tolist(), tuple(q_d), nu, list(omega), phase, done

    logs = []
    for source in (LineSource(nu=0.02, travel=0.01), Lists(nu=0.02, travel=0.01)):
        world.reset(world.config.q0)
        logs.append(run_episode(world, source, _controller(world), t_max=0.3))
    np.testing.assert_array_equal(logs[0].tau, logs[1].tau)
    np.testing.assert_array_equal(logs[0].desired, logs[1].desired)

    class Short(LineSource):
        def __call__(self, state):
            p_d, q_d, nu, omega, phase, done = super().__call__(state)
            return p_d[:2], q_d, nu, omega, phase, done

    world.reset(world.config.q0)
    with pytest.raises(ValueError, match="p_d, q_d, omega must have shapes"):
        run_episode(world, Short(nu=0.02, travel=0.01), _controller(world), t_max=0.1)


def test_the_log_copies_each_period_so_sources_may_reuse_their_arrays(world):
    """Each period's numbers are copied into the log: a source that writes its command into the same arrays
    every period is logged period by period, on the one-call path and the general one alike; the log's row
    kernel is its Python; a command of the wrong shape is named."""
    from pitrepro.experiments.episode import _log_columns, _log_row

    class Reusing(LineSource):
        def start(self, robot, state):
            super().start(robot, state)
            self.p_buffer, self.q_buffer = np.empty(3), np.empty(4)

        def __call__(self, state):
            p_d, q_d, nu, omega, phase, done = super().__call__(state)
            self.p_buffer[:], self.q_buffer[:] = p_d, q_d
            return self.p_buffer, self.q_buffer, nu, omega, phase, done

    class General(AdaptiveImpedanceController):  # offers no compiled period: the runner's general path
        offers_compiled_period = False

    runs = []
    for source, controller_class in ((LineSource, AdaptiveImpedanceController), (Reusing, AdaptiveImpedanceController),
                                     (Reusing, General)):
        world.reset(world.config.q0)
        controller = controller_class(AICParameters(), world.robot.torque_limits, world.robot.dt)
        runs.append(run_episode(world, source(nu=0.02, travel=0.01), controller, t_max=0.2))
    expected = runs[0]
    travel = np.linalg.norm(expected.desired[-1] - expected.desired[0])
    assert travel == pytest.approx(0.02 * (0.2 - 0.001), rel=1e-6)
    for run in runs[1:]:
        for name in ("desired", "tau", "stiffness", "saturated", "position", "q", "nu", "phase"):
            np.testing.assert_array_equal(getattr(run, name), getattr(expected, name), err_msg=name)
        # the first reading after world.reset is the sensor's reaction of the step before the reset (PyBullet
        # computes it in a step), so the wrench is compared from the second period on
        np.testing.assert_array_equal(run.wrench[1:], expected.wrench[1:])

    rng = np.random.default_rng(3)
    n = 7
    width = 30 + 2 * n
    for k_at in (-1, 9):
        args = [rng.normal(size=s) for s in (3, 4, 3, 6, n, n, 3)]
        record = rng.normal(size=70)
        compiled = np.full((2, width), np.nan)
        _log_row(compiled, 1, 0.5, 2.0, 3.0, 0.1, *args, record, k_at, 52 if k_at >= 0 else -1)
        assert np.all(np.isfinite(compiled[1]))  # every column written
        columns = _log_columns(n)
        for name, value in zip(("t", "phase", "contact_force", "nu"), (0.5, 2.0, 3.0, 0.1)):
            assert compiled[1, columns[name]] == value
        for name, value in zip(("position", "quaternion", "desired", "wrench", "tau", "q", "omega"), args):
            np.testing.assert_array_equal(compiled[1, columns[name]], value, err_msg=name)
        assert compiled[1, columns["saturated"]] == (float(record[52] != 0.0) if k_at >= 0 else 0.0)
        np.testing.assert_array_equal(compiled[1, columns["stiffness"]], record[9:15] if k_at >= 0 else 0.0)

    class Short(LineSource):
        def __call__(self, state):
            p_d, q_d, nu, omega, phase, done = super().__call__(state)
            return p_d, q_d, nu, omega[:2], phase, done

    world.reset(world.config.q0)
    with pytest.raises(ValueError, match="omega must have shape"):
        run_episode(world, Short(nu=0.02, travel=0.01), _controller(world), t_max=0.1)


def test_the_runner_on_the_readable_references_follows_the_compiled_loop(world):
    """The invariant policy's executor and the AIC on their numpy references (``reference=True``) run the same
    closed loop as their compiled periods: a 0.3 s free-space insertion on the FR3 stays within 1 µm and 1e-4 N·m
    of the compiled run; the runner took the general path for the references (they offer no compiled period) and
    the one-call path otherwise (the loop is contracting: the damping respects its sampled bound, so last-bit
    differences of the two paths are not amplified)."""
    from pitrepro.experiments.episode import PolicySource
    from pitrepro.representation import InvariantPolicy

    world.reset(world.config.q0)
    state = world.robot.read()
    t = np.linspace(0.0, 1.0, 101)
    positions = state.position + np.outer(t, [0.04, 0.0, 0.01])
    policy = InvariantPolicy.fit(positions, np.tile(state.quaternion, (101, 1)), 0.01)
    runs = []
    for reference in (False, True):
        world.reset(world.config.q0)
        controller = AdaptiveImpedanceController(AICParameters(), world.robot.torque_limits,
                                                 world.robot.dt, reference=reference)
        source = PolicySource(policy, reference=reference)
        assert controller.offers_compiled_period == (not reference)
        runs.append(run_episode(world, source, controller, t_max=0.3))
        assert source.offers_compiled_step == (not reference)
    compiled, readable = runs
    assert np.ptp(compiled.position[:, 0]) > 1e-3  # it moved
    np.testing.assert_allclose(readable.position, compiled.position, rtol=0, atol=1e-6)
    np.testing.assert_allclose(readable.tau, compiled.tau, rtol=0, atol=1e-4)
    np.testing.assert_allclose(readable.phase, compiled.phase, rtol=0, atol=1e-6)


def test_a_controller_subclass_that_changes_the_law_is_called_not_bypassed(world):
    """The runner uses a controller's compiled period only when the controller offers it: a subclass that
    overrides ``torques`` is called every period."""
    calls = []

    class Scaled(AdaptiveImpedanceController):
        def torques(self, state, p_d, q_d, nu=0.0, omega=np.zeros(3)):
            calls.append(1)
            return super().torques(state, p_d, q_d, nu, omega)

    world.reset(world.config.q0)
    controller = Scaled(AICParameters(), world.robot.torque_limits, world.robot.dt)
    assert not controller.offers_compiled_period
    run = run_episode(world, LineSource(nu=0.01, travel=0.01), controller, t_max=0.05)
    assert len(calls) == len(run.t) == 50


def test_a_workspace_bound_ends_the_run_when_the_command_leaves_it(world):
    """A straight line commanded 40 mm along x at 20 mm/s in a box that reaches 10 mm along x: the run ends as
    ``left_workspace`` when the commanded position crosses the face (after 10 mm / 20 mm/s = 0.5 s, plus the
    source's settle), and the measured TCP is then still inside the box (it lags its command)."""
    from pitrepro.experiments.episode import Workspace

    world.reset(world.config.q0)
    start = world.robot.read().position.copy()
    box = Workspace(centre=start, half_extents=[0.010, 0.05, 0.05])
    controller = AdaptiveImpedanceController(AICParameters(), world.robot.torque_limits, world.robot.dt)
    run = run_episode(world, LineSource(nu=0.02, travel=0.04), controller, t_max=4.0, workspace=box)
    assert run.ended.startswith("left_workspace: the commanded position")
    crossed = run.desired[-1, 0] - start[0]
    assert 0.010 <= crossed < 0.010 + 0.02 * 2e-3  # the first period past the face
    assert np.all(np.abs(run.position - start) <= [0.010, 0.05, 0.05])
    for bad in (dict(centre=[0, 0], half_extents=[1, 1, 1]), dict(centre=[0, 0, 0], half_extents=[1, 0, 1]),
                dict(centre=[0, 0, np.nan], half_extents=[1, 1, 1]),
                dict(centre=[0, 0, 0], half_extents=[1, 1, 1], rotation=2 * np.eye(3))):
        with pytest.raises(ValueError, match="Workspace"):
            Workspace(**bad)
    with pytest.raises(ValueError, match="workspace"):
        run_episode(world, LineSource(nu=0.02, travel=0.04), controller, t_max=0.01, workspace=(0, 0, 0))


def test_a_rotated_workspace_measures_each_point_along_its_own_axes():
    """A box turned 90° about z: a point 30 mm along world x lies along the box's second axis (half extent
    20 mm), so it is 10 mm outside; one along world y is 30 - 50 = -20 mm (inside). Rows of an (n, 3) array give
    the same excess as the points one by one."""
    from pitrepro.experiments.episode import Workspace

    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns: the box's axes in the world
    box = Workspace(centre=[0.5, 0.0, 0.2], half_extents=[0.05, 0.02, 0.1], rotation=turned)
    points = np.array([[0.53, 0.0, 0.2], [0.5, 0.03, 0.2], [0.5, 0.0, 0.2]])
    assert box.excess(points[0]) == pytest.approx(0.010)
    assert box.excess(points[1]) == pytest.approx(-0.020)
    assert box.excess(points[2]) == pytest.approx(-0.020)  # the centre: the narrowest half extent inside
    np.testing.assert_allclose(box.excess(points), [box.excess(p) for p in points])


def test_the_protective_stop_reads_the_force_filtered_over_its_window():
    """A single-period spike far above the limit does not trip the stop; a press above the limit held for the
    window does, in the period its average crosses the limit."""
    from pitrepro.experiments.episode import ProtectiveStop, _Guards

    limit, window, dt = 150.0, 0.005, 1e-3
    guards = _Guards(None, ProtectiveStop(limit, window), dt)
    forces = [3.0] * 20 + [290.0] + [3.0] * 20  # a 1 ms spike: its 5 ms average is 60 N
    assert all(guards(None, None, f) is None for f in forces)
    reasons = [guards(None, None, 200.0) for _ in range(5)]
    crossing = 1 + next(i for i, r in enumerate(reasons) if r)  # average > 150 once 4 of 5 samples are 200 N
    assert crossing == 4 and reasons[crossing - 1].startswith("protective stop: contact force")
    for bad in (dict(limit=0.0), dict(limit=150.0, window=np.nan), dict(limit=-1.0)):
        with pytest.raises(ValueError, match="ProtectiveStop"):
            ProtectiveStop(**bad)
