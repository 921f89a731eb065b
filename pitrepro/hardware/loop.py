"""The 1 kHz loop on a real robot: :func:`run_on_robot` runs a command source and a controller on a
:class:`~pitrepro.hardware.franky.FrankyRobot` and logs the run as the simulation's
:class:`pitrepro.experiments.episode.Run`.

Each period, in a loop thread: read the robot, ask the source for ``(p_d, q_d, ν, ω, phase, done)``, ask the
controller for torques, publish them (zero in a dry run), log, check the safety rules, then wait for the robot's
next state. The loop follows the robot's clock (one period per robot state, 1 kHz on the FCI), not the computer's:
on a simulator slower than real time the executor's phase and the watchdog see the robot's time, as on the arm.
The same ``PolicySource`` and ``AdaptiveImpedanceController`` objects as in simulation are used unchanged.

It is safe by default:

- a **dry run** unless ``send_torques=True``: the arm floats in the robot's gravity compensation while the
  state is read and the torques are computed and logged;
- a **start-pose check** refuses the run (ValueError naming the distance) unless the TCP is within a few mm and
  degrees of the pose the policy is to start from;
- a **workspace box** and a **contact-force stop** (the force filtered by a moving average over a few ms) end the
  run as the named failures ``left_workspace`` and ``protective_stop``;
- a command later than the motion's signal timeout (robot clock) lets franky's watchdog end the motion; the run
  then ends as the named failure ``TorqueSignalTimeout``, no exception escapes and the arm is left holding.

The timing is returned in ``run.info``: the period on the robot's clock (median, 99th percentile), the late
periods (a robot cycle passed without a new torque), and the computer's work per period (state read to torque
published).
"""

import copy
import gc
import math
import threading
import time

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.experiments.episode import ProtectiveStop, Run, Workspace
from pitrepro.robot import RobotState

#: the run's failures by name (``run.outcome["failure"]``)
FAILURES = ("left_workspace", "protective_stop", "TorqueSignalTimeout", "robot_error")


class HoldSource:
    """Hold the first measured pose: ``p_d = p_0``, ``q_d = q_0``, ``ν = 0``, ``ω = 0``; never done."""

    def start(self, robot, state) -> None:
        self.p0, self.q0 = state.position.copy(), state.quaternion.copy()
        self._zero = np.zeros(3)

    def __call__(self, state):
        return self.p0, self.q0, 0.0, self._zero, 0.0, False


def pose_distance(position, quaternion, start_position, start_quaternion) -> tuple[float, float]:
    """``(|p - p_0|, angle between q and q_0)`` in m and rad."""
    d = float(np.linalg.norm(np.asarray(position, dtype=float) - np.asarray(start_position, dtype=float)))
    return d, float(Q.angle_between(np.asarray(quaternion, dtype=float), np.asarray(start_quaternion, dtype=float)))


def default_workspace(start_position, source, margin: float = 0.05) -> Workspace:
    """The cube ``start ± (L + margin)`` (``L``: the length of the source's policy, 0 without one), m."""
    half = float(getattr(getattr(source, "policy", None), "length", 0.0)) + margin
    return Workspace(centre=np.asarray(start_position, dtype=float), half_extents=np.full(3, half))


def _check_pose(value, name):
    try:
        position, quaternion = (np.asarray(v, dtype=float) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (position (3,), quaternion (4,)), got {value!r}") from None
    if position.shape != (3,) or quaternion.shape != (4,) or not (np.all(np.isfinite(position))
                                                                  and np.all(np.isfinite(quaternion))):
        raise ValueError(f"{name} must be (position (3,), quaternion (4,)), finite, got {value!r}")
    return position, Q.normalize(quaternion)


def run_on_robot(robot, source, controller, start_pose, *, send_torques: bool = False, t_max: float = 10.0,
                 workspace: Workspace | None = None, protective_stop: ProtectiveStop = ProtectiveStop(20.0, 0.005),
                 start_tolerance: tuple[float, float] = (0.005, math.radians(3.0)), signal_timeout: float = 0.05,
                 log_state: bool = True) -> Run:
    """Run ``source`` and ``controller`` on ``robot`` once per robot period until the source is done, ``t_max``
    passes or a safety rule ends the run.

    Parameters
    ----------
    robot : FrankyRobot
        Connected and configured (tool, load); its ``send_torques`` is set from the argument of the same name.
    source : CommandSource
        E.g. :class:`pitrepro.experiments.episode.PolicySource`, :class:`HoldSource`.
    controller : object with ``torques(state, p_d, q_d, nu, omega) -> tau``
        E.g. :class:`pitrepro.control.AdaptiveImpedanceController` built with ``robot.torque_limits`` and
        ``robot.dt``; reset before the run when it has ``reset``.
    start_pose : (array (3,), array (4,))
        The TCP pose the policy is to start from, base frame, quaternion ``(w, x, y, z)``.
    send_torques : bool
        False (default): a dry run, zero torque is published while everything is computed and logged.
    t_max : float
        Longest run on the robot's clock, s.
    workspace : Workspace, optional
        The box the commanded and the measured TCP position must stay in; default :func:`default_workspace`.
    protective_stop : ProtectiveStop
        The limit on the contact force ``|f|`` of ``state.wrench`` averaged over its window.
    start_tolerance : (float, float)
        Largest distance (m) and angle (rad) between the TCP and ``start_pose``.
    signal_timeout : float
        The motion's watchdog, s of the robot's clock: a torque later than this ends the motion.
    log_state : bool
        Also log what the controller read (``info["state"]``: ``dq``, ``jacobian``, ``mass_matrix``,
        ``linear_velocity``, ``angular_velocity``, ``desired_quaternion``, ``state_t``) so that the torques can be
        recomputed from the log.

    Returns
    -------
    Run
        The simulation's logged arrays, ``t`` on the robot's clock from the start (``contact_force``: the filtered
        ``|f|`` the stop reads); ``ended`` is ``"done"``, ``"t_max"`` or ``"<failure>: <why>"``; ``outcome =
        {"success", "failure"}`` with ``failure`` one of :data:`FAILURES` or None; ``info`` holds the timing
        (``period_us_median``, ``period_us_p99``, ``late_periods``, ``missed_cycles``, ``work_us_median``,
        ``work_us_p99``, ``robot_clock_rate``), ``send_torques`` and the state log.

    Raises
    ------
    ValueError
        Bad arguments, or the robot too far from ``start_pose`` or outside the workspace (before anything moves).
    """
    if not (math.isfinite(t_max) and t_max > 0):
        raise ValueError(f"t_max must be positive and finite, got {t_max!r}")
    if not isinstance(protective_stop, ProtectiveStop):
        raise ValueError(f"protective_stop must be a ProtectiveStop, got {protective_stop!r}")
    if not (math.isfinite(signal_timeout) and signal_timeout > robot.dt):
        raise ValueError(f"signal_timeout must be longer than one period, got {signal_timeout!r}")
    p_start, q_start = _check_pose(start_pose, "start_pose")
    state = robot.read()
    distance, angle = pose_distance(state.position, state.quaternion, p_start, q_start)
    if distance > start_tolerance[0] or angle > start_tolerance[1]:
        raise ValueError(f"start_pose: the TCP is {distance * 1e3:.1f} mm and {math.degrees(angle):.1f} deg from "
                         f"the policy's start (tolerance {start_tolerance[0] * 1e3:.1f} mm, "
                         f"{math.degrees(start_tolerance[1]):.1f} deg); move the robot there first")
    box = default_workspace(p_start, source) if workspace is None else workspace
    if not isinstance(box, Workspace):
        raise ValueError(f"workspace must be a Workspace, got {workspace!r}")
    if box.excess(state.position) > 0:
        raise ValueError(f"workspace: the TCP is {box.excess(state.position) * 1e3:.1f} mm outside the box")

    robot.send_torques = bool(send_torques)
    _warm_up(robot, source, controller, state)
    if hasattr(controller, "reset"):
        controller.reset()
    source.start(robot, state)
    dt = robot.dt
    n_max = int(round(t_max / dt))
    limit = protective_stop.limit
    log = _Log(n_max, len(state.q), log_state)
    result = {"ended": "t_max", "done_at": None, "error": None, "n": 0}

    def loop():
        clock = time.perf_counter
        reflex = protective_stop.reflex(dt)  # the moving average over the protective stop's window
        t0 = sent = robot.clock()
        for k in range(n_max):
            start = clock()
            state = robot.read()
            p_d, q_d, nu, omega, phase, done = source(state)
            tau = controller.torques(state, p_d, q_d, nu, omega)
            robot.command(tau)
            published = clock()
            previous, sent = sent, robot.clock()
            f = state.wrench
            magnitude = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
            reflex(magnitude)
            force = reflex.filtered
            t = state.t - t0
            log.row(k, t, state, p_d, q_d, nu, omega, phase, tau, force, getattr(controller, "last", None),
                    start, published)
            result["n"] = k + 1
            if done and result["done_at"] is None:
                result["done_at"] = t
            if sent - previous > signal_timeout:  # on the robot's clock, as its watchdog counts
                result["ended"] = (f"TorqueSignalTimeout: {1e3 * (sent - previous):.0f} ms without a torque "
                                   f"(timeout {1e3 * signal_timeout:.0f} ms)")
                return
            if not robot.in_control:
                result["ended"] = "robot_error: the motion ended"  # end_motion says why
                return
            for what, point in (("commanded position", p_d), ("TCP", state.position)):
                excess = box.excess(point)
                if excess > 0.0:
                    result["ended"] = f"left_workspace: the {what} is {1e3 * excess:.1f} mm outside the workspace"
                    return
            if force > limit:
                result["ended"] = (f"protective_stop: contact force {force:.0f} N (over "
                                   f"{1e3 * protective_stop.window:g} ms) above {limit:g} N")
                return
            if done:
                result["ended"] = "done"
                return
            if abort.is_set():
                result["ended"] = "interrupted"
                return
            if not robot.step():
                result["ended"] = "robot_error: no new state from the robot"
                return

    def guarded():
        try:
            loop()
        except BaseException as error:  # handed to the caller after the motion ended
            result["error"] = error

    abort = threading.Event()
    thread = threading.Thread(target=guarded, name="pitrepro-1kHz", daemon=True)
    robot.begin_motion(signal_timeout)
    wall = time.perf_counter()
    collecting = gc.isenabled()
    gc.disable()  # as in a real-time loop: no full collection inside a period
    try:
        thread.start()
        thread.join()
    finally:
        abort.set()  # e.g. a keyboard interrupt in the caller: the loop ends at its next period
        if thread.is_alive():
            thread.join()
        wall = time.perf_counter() - wall
        how = robot.end_motion()
        if collecting:
            gc.enable()
    if result["error"] is not None:
        raise result["error"]
    ended = result["ended"]
    name = ended.split(":")[0]
    if how is not None and name not in ("left_workspace", "protective_stop", "TorqueSignalTimeout"):
        ended, name = how, how.split(":")[0]  # the robot ended the motion (its watchdog, a reflex)
    failure = name if name in FAILURES else None
    return log.run(result["n"], ended, result["done_at"], wall, failure, bool(send_torques), dt)


def _warm_up(robot, source, controller, state) -> None:
    """One period on copies of the source and the controller, before the motion starts: their compiled kernels
    are compiled now, not in the loop's first period."""
    try:
        source, controller = copy.deepcopy(source), copy.deepcopy(controller)
    except (TypeError, copy.Error):  # holds something that cannot be copied: compiled in the first period then
        return
    source.start(robot, state)
    p_d, q_d, nu, omega, _, _ = source(state)
    controller.torques(state, p_d, q_d, nu, omega)


class _Log:
    """The run's preallocated arrays, one row per period."""

    def __init__(self, n_max, n, log_state):
        self.n_joints = n
        self.log_state = log_state
        zeros = np.zeros
        self.t, self.phase, self.contact_force, self.nu = zeros(n_max), zeros(n_max), zeros(n_max), zeros(n_max)
        self.position, self.quaternion, self.desired = zeros((n_max, 3)), zeros((n_max, 4)), zeros((n_max, 3))
        self.wrench, self.tau, self.q = zeros((n_max, 6)), zeros((n_max, n)), zeros((n_max, n))
        self.stiffness, self.saturated, self.omega = zeros((n_max, 6)), zeros(n_max, bool), zeros((n_max, 3))
        self.start, self.published = zeros(n_max), zeros(n_max)
        if log_state:
            self.state = {"dq": zeros((n_max, n)), "jacobian": zeros((n_max, 6, n)),
                          "mass_matrix": zeros((n_max, n, n)), "linear_velocity": zeros((n_max, 3)),
                          "angular_velocity": zeros((n_max, 3)),
                          "desired_quaternion": zeros((n_max, 4)), "state_t": zeros(n_max)}

    def row(self, k, t, state: RobotState, p_d, q_d, nu, omega, phase, tau, force, last, start, published):
        self.t[k], self.phase[k], self.contact_force[k], self.nu[k] = t, phase, force, nu
        self.position[k], self.quaternion[k], self.desired[k] = state.position, state.quaternion, p_d
        self.wrench[k], self.tau[k], self.q[k], self.omega[k] = state.wrench, tau, state.q, omega
        if last is not None:
            self.stiffness[k], self.saturated[k] = last.stiffness, last.saturated
        self.start[k], self.published[k] = start, published
        if self.log_state:
            s = self.state
            s["dq"][k], s["jacobian"][k], s["desired_quaternion"][k] = state.dq, state.jacobian, q_d
            s["linear_velocity"][k], s["angular_velocity"][k], s["state_t"][k] = (state.linear_velocity,
                                                                                 state.angular_velocity, state.t)
            if state.mass_matrix is not None:
                s["mass_matrix"][k] = state.mass_matrix

    def run(self, n, ended, done_at, wall, failure, sent, dt) -> Run:
        periods = np.diff(self.t[:n])  # on the robot's clock
        work = self.published[:n] - self.start[:n]  # reading the state to publishing the torque, wall clock
        info = {
            "send_torques": sent,
            "period_us_median": float(np.median(periods) * 1e6) if len(periods) else 0.0,
            "period_us_p99": float(np.percentile(periods, 99) * 1e6) if len(periods) else 0.0,
            "late_periods": int(np.sum(periods > 1.5 * dt)),
            "missed_cycles": int(np.sum(np.maximum(np.round(periods / dt) - 1, 0))),
            "periods": n,
            "work_us_median": float(np.median(work) * 1e6) if n else 0.0,
            "work_us_p99": float(np.percentile(work, 99) * 1e6) if n else 0.0,
            "robot_clock_rate": float(self.t[n - 1] / (self.start[n - 1] - self.start[0])) if n > 1 else 0.0,
        }
        if self.log_state:
            info["state"] = {name: value[:n].copy() for name, value in self.state.items()}
        return Run(t=self.t[:n].copy(), phase=self.phase[:n].copy(), position=self.position[:n].copy(),
                   quaternion=self.quaternion[:n].copy(), desired=self.desired[:n].copy(),
                   wrench=self.wrench[:n].copy(), contact_force=self.contact_force[:n].copy(),
                   tau=self.tau[:n].copy(), q=self.q[:n].copy(), stiffness=self.stiffness[:n].copy(),
                   saturated=self.saturated[:n].copy(), nu=self.nu[:n].copy(), omega=self.omega[:n].copy(),
                   measurements={"t": np.zeros(0)}, ended=ended, done_at=done_at, wall_time=wall,
                   step_wall=work.copy(),
                   outcome={"success": failure is None, "failure": failure}, info=info)
