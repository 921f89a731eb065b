"""The FR3 through franky (pitrepro.hardware), end to end against franky-sim on a loopback address: the state's
frames and signs, holding a pose, following a taught line, the dry run, the safety stops, the watchdog and the
loop's timing.

The taught line runs on the simulator without its joints' Coulomb friction
(``franky_sim_server(joint_friction=False)``): the FR3 tracks commanded link-side torques with a torque sensor in
every joint, while franky-sim applies them to MuJoCo joints with up to 1.1 N·m of friction and nothing to make up
for it; the AIC has no integral action and the executor composes each desired pose on the measured one, so that
friction stalls the wrist's share of the motion and tilts the tool (notebook 07 shows both). Everything else runs
on the simulator as it comes, whose friction also holds a floating arm still as the real one's does (the dry
run). The tool load is the hand's two fingers (30 g), which the simulator's own load model leaves out.
"""

import contextlib
import gc
import math
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("franky_sim")]  # one worker holds the servers

franky = pytest.importorskip("franky")
pytest.importorskip("franky_sim")

from pitrepro import quaternion as Q  # noqa: E402
from pitrepro.control import AdaptiveImpedanceController, AICParameters  # noqa: E402
from pitrepro.experiments.episode import PolicySource, ProtectiveStop, Workspace  # noqa: E402
from pitrepro.hardware import (FrankyRobot, HoldSource, ToolData, franky_sim_server,  # noqa: E402
                               joint_limits_from_urdf, run_on_robot)
from pitrepro.representation import InvariantPolicy  # noqa: E402
from pitrepro.robot import RobotState  # noqa: E402

FINGERS = ToolData(mass=0.03, com=[0.0, 0.0, 0.0584])  # the two fingers, 58.4 mm beyond the flange


class _Simulators:
    """One franky-sim at a time (two would share the two cores): the one asked for, started on first use and
    replaced when the other kind is asked for."""

    def __init__(self):
        self.joint_friction, self.arm, self.stack = None, None, None

    def get(self, joint_friction: bool):
        if joint_friction != self.joint_friction:
            self.close()
            self.stack = contextlib.ExitStack()
            address = self.stack.enter_context(franky_sim_server(joint_friction=joint_friction))
            assert address.startswith("127.")
            robot = franky.Robot(address, realtime_config=franky.RealtimeConfig.Ignore)
            self.arm, self.joint_friction = (FrankyRobot(robot, tool=FINGERS), np.array(robot.state.q)), joint_friction
        return self.arm

    def close(self):
        self.arm = self.joint_friction = None
        gc.collect()  # the client's connection goes before its server
        if self.stack is not None:
            self.stack.close()


@pytest.fixture(scope="module")
def simulators():
    simulators = _Simulators()
    yield simulators
    simulators.close()


@pytest.fixture
def arm(simulators):
    """franky-sim as it comes."""
    return simulators.get(joint_friction=True)


def _home(arm):
    """Back to the start configuration, at rest."""
    robot, home = arm
    robot.robot.move(franky.JointMotion(home))
    start = robot.clock()
    while robot.clock() - start < 0.2:
        time.sleep(0.01)
    return robot


def _aic(robot, **changes):
    return AdaptiveImpedanceController(AICParameters(**changes), robot.torque_limits, robot.dt)


def line_demo(p0, q0, length=0.07, duration=1.5, rest=0.3, dt=1e-3):
    """A minimum-jerk straight line of ``length`` m along the tool's x axis from ``(p0, q0)``, orientation fixed,
    with rests at both ends."""
    t = np.arange(int(round((duration + 2 * rest) / dt)) + 1) * dt
    u = np.clip((t - rest) / duration, 0.0, 1.0)
    s = length * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    return p0 + s[:, None] * Q.rotate(q0, np.array([1.0, 0.0, 0.0])), np.tile(q0, (len(t), 1))


def _path_error(positions, start, end):
    """Distance of each position from the segment ``start``-``end``, m."""
    axis = (end - start) / np.linalg.norm(end - start)
    along = (positions - start) @ axis
    closest = start + np.clip(along, 0.0, np.linalg.norm(end - start))[:, None] * axis
    return np.linalg.norm(positions - closest, axis=1)


def _drift(run):
    return (np.linalg.norm(run.position - run.position[0], axis=1).max(),
            Q.angle_between(run.quaternion, run.quaternion[0]).max())


# ------------------------------------------------------------------------------------------------ the state
def test_the_state_has_the_robots_pose_jacobian_and_no_gravity(arm):
    """The TCP pose is franky's O_T_EE (its quaternion reordered to (w, x, y, z)), the twist is J dq, the mass
    matrix symmetric positive definite, the joint limits the robot description's, and gravity zero: the robot
    compensates it itself."""
    robot = _home(arm)
    state = robot.read()
    T = np.asarray(robot.robot.state.O_T_EE.matrix)
    np.testing.assert_allclose(state.position, T[:3, 3], atol=1e-4)  # the arm rests: two reads within 0.1 mm
    np.testing.assert_allclose(Q.matrix_from_quaternion(state.quaternion), T[:3, :3], atol=1e-3)
    np.testing.assert_allclose(state.linear_velocity, state.jacobian[:3] @ state.dq, atol=1e-12)
    assert state.jacobian.shape == (6, 7) and np.all(state.gravity == 0.0)
    M = state.mass_matrix
    assert np.allclose(M, M.T, atol=1e-9) and np.all(np.linalg.eigvalsh(M) > 0)
    lower, upper, effort = joint_limits_from_urdf(robot.robot.model_urdf)
    np.testing.assert_array_equal(robot.torque_limits, effort)
    assert np.all(lower < state.q) and np.all(state.q < upper)
    np.testing.assert_allclose(robot.torque_limits, [87, 87, 87, 87, 12, 12, 12])  # the FR3's datasheet


def test_the_wrench_estimate_is_the_environments_wrench_on_the_tool_in_the_tool_frame(arm):
    """libfranka's O_F_ext_hat_K is positive for the robot pushing the environment: a tool pressing down on a
    table (+z base force on the table) feels the table push up, -z in the base frame; in a tool frame turned half
    round x (z down) that is +z."""
    robot, _ = arm
    R = np.diag([1.0, -1.0, -1.0])  # the tool's z axis points down
    wrench = robot.estimated_wrench(np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]), R)
    np.testing.assert_allclose(wrench, [0.0, 0.0, 5.0, 0.0, 0.0, 0.0], atol=1e-12)
    wrench = robot.estimated_wrench(np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]), R)
    np.testing.assert_allclose(wrench, [0.0, 0.0, 0.0, -1.0, 0.0, 0.0], atol=1e-12)


def test_tool_data_is_checked():
    for bad, name in ((dict(mass=-1.0), "mass"), (dict(com=[0, 0]), "com"), (dict(inertia=np.eye(2)), "inertia"),
                      (dict(inertia=-np.eye(3)), "inertia"), (dict(flange_to_tcp=np.eye(3)), "flange_to_tcp"),
                      (dict(flange_to_tcp=2 * np.eye(4)), "flange_to_tcp")):
        with pytest.raises(ValueError, match=name):
            ToolData(**bad)


# ------------------------------------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def hold(simulators):
    """The AIC at zero commanded motion for 5 s of the robot's clock, in its constant-stiffness mode: at ν = 0,
    ω = 0 the variable mode has no stiffness at all (Eqs. 31-33), nothing to hold a pose with."""
    robot = _home(simulators.get(joint_friction=True))
    state = robot.read()
    return run_on_robot(robot, HoldSource(), _aic(robot, variable_stiffness=False),
                        (state.position, state.quaternion), send_torques=True, t_max=5.0)


def test_the_aic_holds_a_pose(hold):
    assert hold.ended == "t_max" and hold.outcome == {"success": True, "failure": None}
    assert hold.t[-1] == pytest.approx(5.0, abs=2e-3)
    distance, angle = _drift(hold)
    assert distance <= 1e-3 and angle <= math.radians(0.5)


def test_the_dry_run_does_not_move_the_arm_and_logs_the_controllers_torques(arm):
    """Zero torque on top of the robot's gravity compensation: the arm stays within 0.5 mm; the logged torques are
    what a fresh controller gives for the logged states and commands, period by period (to rounding)."""
    robot = _home(arm)
    state = robot.read()
    positions, quaternions = line_demo(state.position, state.quaternion)
    policy = InvariantPolicy.fit(positions, quaternions, robot.dt)
    run = run_on_robot(robot, PolicySource(policy), _aic(robot), (positions[0], quaternions[0]), t_max=1.5)
    assert run.info["send_torques"] is False and run.ended == "t_max"
    assert _drift(run)[0] <= 0.5e-3
    assert np.abs(run.tau).max() > 0.1  # the policy commanded a motion the robot did not get
    logged = run.info["state"]
    again = _aic(robot)
    for k in range(len(run.t)):
        state = RobotState(t=logged["state_t"][k], q=run.q[k], dq=logged["dq"][k], position=run.position[k],
                           quaternion=run.quaternion[k], linear_velocity=logged["linear_velocity"][k],
                           angular_velocity=logged["angular_velocity"][k], jacobian=logged["jacobian"][k],
                           gravity=np.zeros(7), wrench=run.wrench[k], mass_matrix=logged["mass_matrix"][k])
        tau = again.torques(state, run.desired[k], logged["desired_quaternion"][k], run.nu[k], run.omega[k])
        # to rounding: franky's arrays are column-major (Eigen), the log's row-major, so sums run in another order
        np.testing.assert_allclose(tau, run.tau[k], rtol=1e-9, atol=1e-12)


class _Paused(HoldSource):
    """Holds the pose, and in period ``at`` stops the loop until the robot's clock has run ``pause`` s."""

    def __init__(self, at, pause):
        self.at, self.pause, self.k = at, pause, 0

    def start(self, robot, state):
        super().start(robot, state)
        self.robot = robot

    def __call__(self, state):
        self.k += 1
        if self.k == self.at:
            start = self.robot.clock()
            while self.robot.clock() - start < self.pause:
                time.sleep(0.005)
        return super().__call__(state)


def test_a_pause_longer_than_the_signal_timeout_ends_the_run_as_a_named_failure(arm):
    """100 ms without a torque (twice the 50 ms watchdog): franky ends the motion, the run returns with the named
    failure and no exception, and the arm is left holding its pose."""
    robot = _home(arm)
    state = robot.read()
    run = run_on_robot(robot, _Paused(at=200, pause=0.1), _aic(robot, variable_stiffness=False),
                       (state.position, state.quaternion), send_torques=True, t_max=3.0)
    assert run.ended.startswith("TorqueSignalTimeout") and run.outcome["failure"] == "TorqueSignalTimeout"
    assert len(run.t) == 200 and not robot.in_control
    held = robot.read().position
    start = robot.clock()
    while robot.clock() - start < 0.3:
        time.sleep(0.01)
    assert np.linalg.norm(robot.read().position - held) <= 1e-3
    assert np.linalg.norm(held - state.position) <= 1e-3


def test_the_start_pose_check_refuses_a_run_away_from_the_start(arm):
    robot = _home(arm)
    state = robot.read()
    with pytest.raises(ValueError, match=r"start_pose: the TCP is 10\.0 mm"):
        run_on_robot(robot, HoldSource(), _aic(robot), (state.position + [0.0, 0.01, 0.0], state.quaternion))
    turned = Q.multiply(state.quaternion, Q.from_rotation_vector([0.0, 0.0, math.radians(5.0)]))
    with pytest.raises(ValueError, match=r"and 5\.0 deg"):
        run_on_robot(robot, HoldSource(), _aic(robot), (state.position, turned))
    assert not robot.in_control  # nothing was started


class _Pressed:
    """A wrist sensor reading ``force`` N along the tool's z axis from its read number ``after`` on."""

    def __init__(self, force, after):
        self.force, self.after, self.reads = force, after, 0

    def read(self):
        self.reads += 1
        return np.array([0.0, 0.0, self.force if self.reads > self.after else 0.0, 0.0, 0.0, 0.0])


def test_a_sustained_press_ends_the_run_as_a_protective_stop(arm):
    """An external sensor reads 30 N from the 100th period on: the 5 ms average crosses the 20 N limit in the
    fourth period of the press, and the run ends there as ``protective_stop``."""
    robot = _home(arm)
    robot.sensor = _Pressed(30.0, after=101)  # the run's first read is its start-pose check
    try:
        state = robot.read()
        run = run_on_robot(robot, HoldSource(), _aic(robot, variable_stiffness=False),
                           (state.position, state.quaternion), send_torques=True, t_max=2.0,
                           protective_stop=ProtectiveStop(20.0, 0.005))
    finally:
        robot.sensor = None
    assert run.ended.startswith("protective_stop") and run.outcome["failure"] == "protective_stop"
    pressed = np.flatnonzero(np.abs(run.wrench[:, 2]) > 0)
    assert len(pressed) == 4 and pressed[-1] == len(run.t) - 1  # (0 + 30 * 4) / 5 = 24 N > 20 N
    assert run.contact_force[-1] == pytest.approx(24.0) and run.contact_force[-2] == pytest.approx(18.0)


# ------------------------------------------------------------------------------------------------ timing
def test_the_loop_keeps_the_robots_period(hold):
    """One period per robot state: the median period is the robot's 1 ms. The computer's work of a period (state
    read to torque published) must fit in the period for 1 kHz on the arm: its median does, and its 99th
    percentile stays far below the watchdog's 50 ms (a shared, non-real-time machine; notebook 07 reports the
    numbers)."""
    info = hold.info
    assert info["period_us_median"] == pytest.approx(1000.0, abs=1.0)
    assert info["late_periods"] <= 0.01 * info["periods"]
    assert info["work_us_median"] < 1000.0
    assert info["work_us_p99"] < 50_000.0


class TestOnFrictionlessJoints:
    """The taught line (module docstring: why without the joints' friction)."""

    @pytest.fixture
    def frictionless_arm(self, simulators):
        return simulators.get(joint_friction=False)

    @pytest.fixture(scope="class")
    def line(self, simulators):
        frictionless_arm = simulators.get(joint_friction=False)
        robot = _home(frictionless_arm)
        state = robot.read()
        positions, quaternions = line_demo(state.position, state.quaternion)
        policy = InvariantPolicy.fit(positions, quaternions, robot.dt)
        runs = {}
        for mode, variable in (("constant", False), ("variable", True)):
            robot = _home(frictionless_arm)
            runs[mode] = run_on_robot(robot, PolicySource(policy), _aic(robot, variable_stiffness=variable),
                                      (positions[0], quaternions[0]), send_torques=True, t_max=6.0)
        return positions, quaternions, policy, runs

    def test_a_taught_line_is_followed_to_its_end(self, line):
        """Stiff on every axis (the AIC's constant mode), the TCP stays within 2 mm of the taught line and the phase
        reaches its end. In the paper's variable mode the lateral axes and the rotations are pure dampers in free space
        and each desired pose is composed on the measured one, so what the arm's dynamics couple into them (the task
        inertia, the rotors' inertia the model leaves out) is never pulled back: it reaches the end too, within a few
        millimetres."""
        positions, _, policy, runs = line
        end_tolerance = PolicySource(policy).params.end_tolerance
        for mode, bound in (("constant", 2e-3), ("variable", 8e-3)):
            run = runs[mode]
            assert run.ended == "done" and run.outcome["success"], (mode, run.ended)
            assert run.phase[-1] >= policy.length - end_tolerance
            assert _path_error(run.position, positions[0], positions[-1]).max() <= bound, mode
            travelled = np.linalg.norm(run.position[-1] - positions[0])
            assert travelled == pytest.approx(policy.length, abs=end_tolerance + bound)

    def test_leaving_the_workspace_ends_the_run(self, line, frictionless_arm):
        """The taught line in a box reaching 10 mm along it: the run ends as ``left_workspace`` when the command
        crosses the face, with the TCP still inside (it lags its command)."""
        positions, quaternions, policy, _ = line
        robot = _home(frictionless_arm)
        box = Workspace(centre=positions[0], half_extents=[0.01, 0.05, 0.05])  # the line runs along world x here
        run = run_on_robot(robot, PolicySource(policy), _aic(robot, variable_stiffness=False),
                           (positions[0], quaternions[0]), send_torques=True, t_max=6.0,
                           workspace=box)
        assert run.ended.startswith("left_workspace: the commanded position")
        assert run.outcome["failure"] == "left_workspace"
        assert box.excess(run.position[-1]) <= 0.0
