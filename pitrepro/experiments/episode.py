"""One episode of a closed-loop experiment: a world, a command source, a controller, a disturbance and a stop rule,
run together once per control period and logged as one :class:`Run`.

Every experiment on the simulated FR3 is a *scenario* of :func:`run_episode` (:mod:`pitrepro.experiments.rod`,
:mod:`pitrepro.experiments.wire`): the scenario builds the world and the sources, says when to stop and judges
the run (success and why it failed) once; the loop itself knows nothing of rods, rings or threads.

Each period ``k`` (simulated time ``t`` before the step):

1. ``disturbance.apply(t + dt)`` moves the environment through the dynamics (e.g. :class:`RodDrive`: an
   operator turning a rod about its clamp; the motion is the one at the end of the coming step);
2. the robot is read and the tool's weight is removed from the wrist sensor (a calibrated offset): the source,
   the controller and the log see the wrench of the environment on the tool;
3. the command source turns the measured state into ``(p_d, q_d, ν, ω, phase, done)``
   (:class:`PolicySource`: the invariant policy's executor, Sec. II-B; :class:`ReplaySource`: a replay of the
   demonstrated world poses; :class:`LineSource`: a straight line) and the controller
   (:class:`pitrepro.control.AdaptiveImpedanceController`, Sec. III) returns joint torques;
4. the physics steps; the contact force of the environment bodies on the tool is summed from the contact points;
5. every ``measure_every`` periods ``measure(world, t)`` logs what the scenario wants to know of the world (what
   the robot does not see: the ring's arc length along the rod, the thread state); then ``stop(step)`` may end
   the episode with a reason.

The per-period arithmetic outside the simulator and the controller is scalar Python or a compiled kernel
(:mod:`pitrepro._jit`): at 1 kHz the overhead of numpy calls on 3-vectors costs more than the physics.
"""

import gc
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro.control import RECORD_SATURATED, RECORD_STIFFNESS, AdaptiveImpedanceController, AICLog
from pitrepro.execution import ExecutorParams, PolicyExecutor, Replay
from pitrepro.sim.world import SimulationDiverged


# ------------------------------------------------------------------------------------------------ sources
class CommandSource(Protocol):
    """What :func:`run_episode` asks of a reference: ``start`` once, then one call per period."""

    def start(self, robot, state) -> None:
        """Called once with the robot and its first state before the loop."""

    def __call__(self, state) -> tuple:
        """``(p_d (3,), q_d (4,), nu, omega (3,), phase, done)`` for the measured ``state`` (arrays or sequences;
        :func:`run_episode` copies what it logs)."""


class PolicySource:
    """The invariant policy executed online from the measured TCP pose (:class:`pitrepro.execution.PolicyExecutor`).

    ``phase`` is the executor's measured phase ``s`` (Eq. 23); ``done`` its end flag. ``reference=True`` runs the
    executor on its numpy reference of Eqs. 23-27 (slower, the same law).
    """

    def __init__(self, policy, params: ExecutorParams | None = None, reference: bool = False):
        self.policy = policy
        self.params = params or ExecutorParams()
        self.reference = bool(reference)
        self.executor = None

    def start(self, robot, state) -> None:
        self.executor = PolicyExecutor(self.policy, dt=robot.dt, params=self.params, reference=self.reference)
        self.executor.reset(state.position, state.quaternion)

    def __call__(self, state):
        c = self.executor.step(state.position, state.quaternion)
        return c.p_d, c.q_d, c.nu, c.omega, c.s, c.done

    @property
    def offers_compiled_step(self) -> bool:
        """A runner may run this source's periods through the executor's compiled step
        (:attr:`pitrepro.execution.PolicyExecutor.step_kernel` on ``executor.kernel_arguments()``): started, not on
        the reference, and not a subclass that changes the call."""
        return (self.executor is not None and not self.reference
                and type(self).__call__ is PolicySource.__call__)


class ReplaySource:
    """A replay of demonstrated world poses, one sample per period (:class:`pitrepro.execution.Replay`).

    Parameters
    ----------
    positions, quaternions : array-like, shapes (T, 3), (T, 4)
    dt : float
        Sampling interval; must equal the control period.
    invariances : bool
        Command the demonstration's own (filtered) ``ν, ω`` at the replayed sample, so that the AIC's variable
        stiffness (Eqs. 31-33) is driven as the demonstration moved; False: ``ν = 0, ω = 0`` (only meaningful with
        a constant stiffness).

    ``phase`` is the replayed sample's time, s.
    """

    def __init__(self, positions, quaternions, dt, invariances: bool = True):
        self.replay = Replay(positions, quaternions, dt)
        self.invariances = bool(invariances)
        self._zero = np.zeros(3)

    def start(self, robot, state) -> None:
        if abs(self.replay.dt - robot.dt) > 1e-12:
            raise ValueError(f"the demonstration is sampled at {self.replay.dt} s, the robot runs at {robot.dt} s")
        self.replay.reset()

    def __call__(self, state):
        c = self.replay.step()
        if self.invariances:
            return c.p_d, c.q_d, c.nu, np.array(c.omega), c.k * self.replay.dt, c.done
        return c.p_d, c.q_d, 0.0, self._zero, c.k * self.replay.dt, c.done


class LineSource:
    """A straight line from the first measured pose: ``p_d = p_0 + ν t a``, ``q_d = q_0``, after ``settle`` s at
    rest, for ``travel`` m (``a``: the initial object x axis). ``phase`` is the commanded progress ``ν t``, m."""

    def __init__(self, nu: float, travel: float, settle: float = 0.0):
        if not (nu > 0 and travel > 0 and settle >= 0):
            raise ValueError(f"nu and travel must be positive and settle >= 0, got {nu}, {travel}, {settle}")
        self.nu, self.travel, self.settle = float(nu), float(travel), float(settle)
        self._zero = np.zeros(3)

    def start(self, robot, state) -> None:
        self.p0, self.q0 = state.position.copy(), state.quaternion.copy()
        self.axis = Q.rotate(self.q0, np.array([1.0, 0.0, 0.0]))
        self.dt = robot.dt
        self.k = 0
        self.n_settle = int(round(self.settle / robot.dt))
        self.n_move = int(round(self.travel / self.nu / robot.dt))

    def __call__(self, state):
        t = (self.k - self.n_settle) * self.dt
        self.k += 1
        commanded = min(max(t, 0.0) * self.nu, self.travel)
        done = self.k >= self.n_settle + self.n_move
        return self.p0 + commanded * self.axis, self.q0, (self.nu if t >= 0 else 0.0), self._zero, commanded, done


# ------------------------------------------------------------------------------------------------ disturbances
class BlockTable:
    """Rows of a time function on the control grid ``k dt``, evaluated ``block`` periods at a time.

    ``rows(times)`` takes an array of times ``(block,)`` and returns one row per time (e.g. tuples of Python
    floats, which a per-period caller unpacks far cheaper than numpy rows); :meth:`row` returns the row of the
    period that ``t`` falls on, evaluating the next block when ``t`` leaves the current one.
    """

    def __init__(self, rows, dt: float, block: int = 1000):
        self.rows, self.dt, self.block = rows, float(dt), int(block)
        self._start, self._rows = 0, []

    def row(self, t: float):
        k = int(round(t / self.dt))
        if not (self._start <= k < self._start + len(self._rows)):
            self._start = k
            self._rows = self.rows((k + np.arange(self.block)) * self.dt)
        return self._rows[k - self._start]


def tuple_rows(*arrays) -> list:
    """``[(row of each array as a tuple of floats), ...]`` for arrays of equal length."""
    return list(zip(*(map(tuple, np.asarray(a, dtype=float).tolist()) for a in arrays)))


class RodDrive:
    """An operator moving a rod about its clamp: ``rod.drive(r(t), ω(t))`` once per period.

    ``motion`` has ``rotation_vector(t)`` rad and ``angular_velocity(t)`` rad/s (world axes, relative to the rod's
    placed pose), e.g. :class:`pitrepro.experiments.disturbances.OperatorMotion`. With ``dt`` given, the motion
    is evaluated on the time grid ``k dt`` a block of ``block`` periods at a time (one vectorised call per block,
    for motions that accept an array of times, :class:`BlockTable`) and read back per period.
    """

    def __init__(self, rod, motion, dt: float | None = None, block: int = 1000):
        self.rod, self.motion = rod, motion
        self._table = None if dt is None else BlockTable(
            lambda times: rod.drive_rows(motion.rotation_vector(times), motion.angular_velocity(times)), dt, block)

    def apply(self, t: float) -> None:
        if self._table is None:
            self.rod.drive(self.motion.rotation_vector(t), self.motion.angular_velocity(t))
            return
        self.rod.drive_row(self._table.row(t))


# ------------------------------------------------------------------------------------------------ safety
@dataclass(frozen=True)
class Workspace:
    """A box the task's motion must stay in, as a robot's Cartesian limits: the commanded and the measured TCP
    position, checked by :func:`run_episode` every period; a violation ends the run at once as
    ``"left_workspace: ..."``.

    Parameters
    ----------
    centre : array-like, shape (3,)
        The box's centre, world frame, m.
    half_extents : array-like, shape (3,)
        Half its side lengths along its own axes, m (positive).
    rotation : array-like, shape (3, 3)
        Its axes in the world frame (columns; orthonormal). Default: the world's.
    """

    centre: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        for name, shape in (("centre", (3,)), ("half_extents", (3,)), ("rotation", (3, 3))):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"Workspace.{name} must be a finite array of shape {shape}, got {value!r}")
            object.__setattr__(self, name, value)
        if np.any(self.half_extents <= 0):
            raise ValueError(f"Workspace.half_extents must be positive, got {self.half_extents}")
        if not np.allclose(self.rotation.T @ self.rotation, np.eye(3), atol=1e-9):
            raise ValueError("Workspace.rotation must be orthonormal")

    def excess(self, position):
        """How far ``position`` lies outside the box along its worst axis, m (negative inside).

        ``position`` of shape (3,) gives a float, of shape (n, 3) an array (n,): one point per row.
        """
        local = (np.asarray(position, dtype=float) - self.centre) @ self.rotation  # Rᵀ (p - c), row by row
        excess = (np.abs(local) - self.half_extents).max(axis=-1)
        return float(excess) if excess.ndim == 0 else excess


@dataclass(frozen=True)
class ProtectiveStop:
    """A robot's collision reflex: the run ends as ``"protective stop: ..."`` when the contact force on the tool,
    averaged over the last ``window`` seconds (a moving average, so that a single-period contact spike of the
    simulation does not trip it while a sustained press does), exceeds ``limit`` newtons."""

    limit: float
    window: float = 0.005

    def __post_init__(self):
        for name in ("limit", "window"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ProtectiveStop.{name} must be finite and positive, got {value!r}")
            object.__setattr__(self, name, value)

    def reflex(self, dt: float) -> "Reflex":
        """The stop's state for a run of period ``dt`` s: a moving average over ``window`` (:class:`Reflex`)."""
        return Reflex(self, dt)


class Reflex:
    """A :class:`ProtectiveStop` running: ``reflex(force)`` takes one period's contact force (N) and returns the
    failure ``"protective stop: ..."`` once its average over the window (:attr:`filtered`) exceeds the limit,
    else None."""

    def __init__(self, stop: ProtectiveStop, dt: float):
        self.stop = stop
        self.forces, self.total, self.k = np.zeros(max(1, int(round(stop.window / dt)))), 0.0, 0
        self.filtered = 0.0  #: N, the average over the window after the last period

    def __call__(self, force: float) -> str | None:
        i = self.k % self.forces.size
        self.total += force - self.forces[i]
        self.forces[i] = force
        self.k += 1
        self.filtered = filtered = self.total / min(self.k, self.forces.size)
        if filtered > self.stop.limit:
            return (f"protective stop: contact force {filtered:.0f} N (over {1e3 * self.stop.window:g} ms) "
                    f"above {self.stop.limit:g} N")
        return None


class _Guards:
    """The runner's checks of each period: the workspace and the filtered protective stop."""

    def __init__(self, workspace: Workspace | None, protective_stop: ProtectiveStop | None, dt: float):
        self.workspace = workspace
        self.reflex = protective_stop.reflex(dt) if protective_stop is not None else None
        self.points = np.empty((2, 3))  # the commanded and the measured TCP position, checked in one call

    def __call__(self, p_d, position, force) -> str | None:
        if self.reflex is not None:  # the moving average of the contact force over the window
            reason = self.reflex(force)
            if reason:
                return reason
        if self.workspace is not None:
            self.points[0], self.points[1] = p_d, position
            excess = self.workspace.excess(self.points)
            worst = int(excess.argmax())
            if excess[worst] > 0.0:
                what = ("commanded position", "TCP")[worst]
                return f"left_workspace: the {what} is {1e3 * excess[worst]:.1f} mm outside the workspace"
        return None


# ------------------------------------------------------------------------------------------------ the run
@dataclass
class Step:
    """What a stop rule sees after each period."""

    k: int  #: period index
    t: float  #: simulated time after the step, s
    done: bool  #: the command source reported its end
    done_at: float | None  #: first time it did
    contact_force: float  #: |contact force on the tool| of this step, N
    measurement: dict | None  #: the scenario's measurement of this step (None between measurements)


@dataclass
class Run:
    """Logged arrays of one episode (``n`` rows, one per control period) and its outcome."""

    t: np.ndarray  #: (n,) simulated time after each step, s
    phase: np.ndarray  #: (n,) the command source's phase
    position: np.ndarray  #: (n, 3) measured TCP position (nominal object frame), world, m
    quaternion: np.ndarray  #: (n, 4) measured TCP orientation (w, x, y, z)
    desired: np.ndarray  #: (n, 3) commanded position p_d, m
    wrench: np.ndarray  #: (n, 6) wrist sensor minus the tool weight (environment on tool), tool frame, N and N·m
    contact_force: np.ndarray  #: (n,) |force of the environment bodies on the tool| from the contact points, N
    tau: np.ndarray  #: (n, 7) commanded joint torques, N·m
    q: np.ndarray  #: (n, 7) joint positions, rad
    stiffness: np.ndarray  #: (n, 6) object-frame stiffness diagonal used by the controller (zeros if unknown)
    saturated: np.ndarray  #: (n,) bool, a joint torque hit its limit
    nu: np.ndarray  #: (n,) commanded ν
    omega: np.ndarray  #: (n, 3) commanded body ω
    measurements: dict  #: name -> (m,) or (m, ...) arrays of the scenario's measurements, with "t"
    ended: str  #: why the loop ended ("t_max" or the stop rule's reason)
    done_at: float | None  #: first time the command source reported done, s
    wall_time: float  #: wall-clock time of the loop, s
    step_wall: np.ndarray = None  #: (n,) wall-clock time of each period, s (its median ignores preemptions)
    outcome: dict = field(default_factory=dict)  #: the scenario's verdict (success, failure, time to seat ...)
    info: dict = field(default_factory=dict)  #: scenario data (geometry, condition, seed ...)
    frames: list = field(default_factory=list)  #: what ``on_frame`` returned

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time of the loop."""
        return float(self.t[-1] / self.wall_time) if len(self.t) and self.wall_time > 0 else 0.0

    @property
    def real_time_factor_median(self) -> float:
        """Control period / median wall time of one period (without the preemptions of a shared machine)."""
        if self.step_wall is None or len(self.step_wall) < 2:
            return 0.0
        return float((self.t[1] - self.t[0]) / np.median(self.step_wall))

    def summary(self) -> dict:
        """The outcome plus contact-force peak and 99th percentile and the sensor's peaks per tool-frame axis."""
        f = self.contact_force if len(self.contact_force) else np.zeros(1)
        w = np.abs(self.wrench) if len(self.wrench) else np.zeros((1, 6))
        out = {"success": None, "failure": None, **self.outcome}
        out.update({
            "ended": self.ended,
            "duration_s": float(self.t[-1]) if len(self.t) else 0.0,
            "done_at_s": self.done_at,
            "contact_force_peak_N": float(f.max()),
            "contact_force_p99_N": float(np.percentile(f, 99)),
        })
        for i, name in enumerate(("fx", "fy", "fz")):
            out[f"sensor_{name}_peak_N"] = float(w[:, i].max())
            out[f"sensor_{name}_p99_N"] = float(np.percentile(w[:, i], 99))
        for i, name in enumerate(("mx", "my", "mz")):
            out[f"sensor_{name}_peak_Nm"] = float(w[:, 3 + i].max())
            out[f"sensor_{name}_p99_Nm"] = float(np.percentile(w[:, 3 + i], 99))
        out["real_time_factor"] = self.real_time_factor
        out["real_time_factor_median"] = self.real_time_factor_median
        return out


def _tool_weight(world):
    """Tool weight in the world ``(0, 0, -m g)`` and its centre of mass in the TCP frame, as tuples (the gravity
    wrench ``f = Rᵀ g m``, ``m = c × f`` is linear: two readings of :meth:`World.tool_gravity_wrench` give ``c``)."""
    if world.tool_link is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    w0 = world.tool_gravity_wrench(np.array([1.0, 0.0, 0.0, 0.0]))  # f = (0, 0, -W): m = (-W c_y, W c_x, 0)
    weight = -float(w0[2])
    if weight == 0.0:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    s = math.sqrt(0.5)
    w1 = world.tool_gravity_wrench(np.array([s, s, 0.0, 0.0]))  # about x by 90°: f = Rᵀ(0,0,-W) = (0, -W, 0)
    cx, cy = float(w0[4]) / weight, -float(w0[3]) / weight
    cz = float(w1[3]) / weight  # m_x = c_y f_z - c_z f_y = c_z W
    return (0.0, 0.0, -weight), (cx, cy, cz)


def without_tool_weight(quaternion, sensor, weight, centre) -> np.ndarray:
    """The wrist reading every part of the loop sees: the sensor's wrench minus the tool's own weight, so that what
    remains is the wrench of the environment on the tool (a calibrated offset, as a robot's load model removes it).
    This is the one place the tool's weight is removed; :func:`_without_weight` is its compiled form.

    Parameters
    ----------
    quaternion : ndarray, shape (4,)
        The TCP orientation ``(w, x, y, z)``, world frame.
    sensor : ndarray, shape (6,)
        The sensor's wrench ``(f, m)`` in the TCP frame, N and N·m.
    weight : ndarray, shape (3,)
        The tool's weight in the world frame, ``m g``, N.
    centre : ndarray, shape (3,)
        The tool's centre of mass in the TCP frame, m.

    Returns
    -------
    ndarray, shape (6,)
    """
    R = Q.matrix_from_quaternion(quaternion)
    f = R.T @ weight  # the weight in the TCP frame
    m = np.cross(centre, f)  # its moment about the TCP
    return sensor - np.concatenate([f, m])


@kernel
def _without_weight(q, wrench, gx, gy, gz, cx, cy, cz, out):
    """:func:`without_tool_weight` compiled, into ``out (6,)`` (a compiled function's returned array costs more
    than this arithmetic)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    fx = (1 - 2 * (y * y + z * z)) * gx + 2 * (x * y + w * z) * gy + 2 * (x * z - w * y) * gz
    fy = 2 * (x * y - w * z) * gx + (1 - 2 * (x * x + z * z)) * gy + 2 * (y * z + w * x) * gz
    fz = 2 * (x * z + w * y) * gx + 2 * (y * z - w * x) * gy + (1 - 2 * (x * x + y * y)) * gz
    out[0], out[1], out[2] = wrench[0] - fx, wrench[1] - fy, wrench[2] - fz
    out[3] = wrench[3] - (cy * fz - cz * fy)
    out[4] = wrench[4] - (cz * fx - cx * fz)
    out[5] = wrench[5] - (cx * fy - cy * fx)


#: the compiled steps the fused period calls (the parts' public doors: PolicyExecutor.step_kernel,
#: AdaptiveImpedanceController.step_kernel); numba reads these globals when it compiles _policy_aic_kernel
_executor_step = PolicyExecutor.step_kernel
_torque_step = AdaptiveImpedanceController.step_kernel


@kernel
def _policy_aic_kernel(table, cfg, executor_state, command, jacobian, q, dq, gravity, position, quaternion,
                       linear_velocity, angular_velocity, sensor, weight, wrench, k_n, a_inv, work, step, max_step,
                       have_prev, record):
    """One period of :class:`PolicySource` (the executor's step), :func:`_without_weight` and the controller's
    kernel in one compiled call: the same kernels on the same numbers as the three calls they replace.

    ``command (10,)`` gets ``p_d, q_d, ω̂`` and ``wrench (6,)`` the sensor minus the weight ``weight = (g, c)``
    (here, not before the source as for other sources: the executor does not read the sensor, and one compiled
    call costs less than two); returns ``(status, ν, s, done)``: status 1 if the measured pose fails the
    executor's checks (nothing was computed), 2 if the controller's kernel found a non-finite number, else 0.
    """
    # the executor's input checks (PolicyExecutor.step): a finite position, a finite unit quaternion, normalised
    px, py, pz = position[0], position[1], position[2]
    w, x, y, z = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz) and math.isfinite(n)
            and abs(n - 1.0) <= Q.UNIT_TOLERANCE):
        return 1, 0.0, 0.0, False
    nu, s, _, _, _, _, done = _executor_step(table, cfg, executor_state, command, px, py, pz, w / n, x / n, y / n,
                                            z / n)
    _without_weight(quaternion, sensor, weight[0], weight[1], weight[2], weight[3], weight[4], weight[5], wrench)
    ok = _torque_step(jacobian, q, dq, gravity, position, quaternion, linear_velocity, angular_velocity, wrench,
                      command[0:3], command[3:7], nu, command[7:10], False, k_n, a_inv, work, step, max_step,
                      have_prev, record)
    return (0 if ok else 2), nu, s, done


def _is_vector(value, n) -> bool:
    """``value`` is already a float64 array of shape ``(n,)`` (what the kernels index without checks)."""
    return isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (n,)


def _weightless(state, weight) -> np.ndarray:
    """``state.wrench`` replaced by the sensor minus the tool's weight ``weight = (g, c)`` (six floats,
    :func:`_tool_weight`), and returned; a quaternion or wrench of the wrong shape is named (the kernel reads them
    without checks)."""
    q, sensor = state.quaternion, state.wrench
    if not (_is_vector(q, 4) and _is_vector(sensor, 6)):
        q, sensor = _logged_vector(q, 4, "state.quaternion"), _logged_vector(sensor, 6, "state.wrench")
    wrench = np.empty(6)
    _without_weight(q, sensor, *weight, wrench)
    state.wrench = wrench
    return wrench


class _AICPeriod:
    """The weight removal, any source, then the controller's compiled period through its public door
    (:class:`~pitrepro.control.AdaptiveImpedanceController`: ``begin_period``, ``step_kernel``, ``end_period``):
    the same numbers as ``controller.torques``. A command that is not float64 arrays of the right shapes, or a
    controller that offers no compiled period, goes through ``controller.torques`` (which converts the command
    or says what is wrong)."""

    def __init__(self, source, controller, weight):
        self.source, self.controller = source, controller
        self.weight = tuple(float(v) for v in weight)  # (g, c) of _tool_weight

    def _controller(self):
        """``(the controller of this period, the general call)``."""
        return self.controller, self.controller.torques

    def __call__(self, state):
        """``(p_d, q_d, ν, ω, phase, done, wrench, τ, record)`` of one period (``record``: the controller's, None
        when the command went through the general call); ``state.wrench`` becomes the weightless one."""
        wrench = _weightless(state, self.weight)
        p_d, q_d, nu, omega, phase, done = self.source(state)
        controller, torques = self._controller()  # after the source: it may switch the controller
        if not (_offers_compiled_period(controller) and _is_vector(p_d, 3) and _is_vector(q_d, 4)
                and _is_vector(omega, 3)):
            return p_d, q_d, nu, omega, phase, done, wrench, torques(state, p_d, q_d, nu, omega), None
        nu = float(nu)
        args = controller.begin_period(state)
        record = controller.new_record()
        if not controller.step_kernel(state.jacobian, state.q, state.dq, state.gravity, state.position,
                                      state.quaternion, state.linear_velocity, state.angular_velocity, wrench, p_d,
                                      q_d, nu, omega, False, *args, record):
            controller.raise_not_finite(state, p_d, q_d, nu, omega)
        return p_d, q_d, nu, omega, phase, done, wrench, controller.end_period(record), record


class _DelegatedAICPeriod(_AICPeriod):
    """A controller that hands each period to one of its AICs: ``controller.active_controller``, read after the
    source's call of the period (e.g. the bulb task switches from its search controller to its policy controller
    when the source detects the initial pose), whose compiled period is run as in :class:`_AICPeriod`; the
    delegating controller's own ``torques`` is then not called. A period whose active controller offers no
    compiled period goes through the delegator's ``torques``."""

    def __init__(self, source, delegator, weight):
        super().__init__(source, None, weight)  # the controller is the delegator's choice of each period
        self.delegator = delegator

    def _controller(self):
        return self.delegator.active_controller, self.delegator.torques


class _PolicyAICPeriod(_AICPeriod):
    """:class:`PolicySource`, the weight removal and the controller of one period in one compiled call
    (:func:`_policy_aic_kernel`, through the executor's and the controller's public doors); :func:`run_episode`
    uses it when the source's executor and the controller both offer their compiled steps (the same numbers as
    calling them one by one, which is what it falls back to for the error messages of bad input)."""

    def __init__(self, source, controller, weight):
        super().__init__(source, controller, weight)
        self._weight_array = np.array(self.weight)  # the kernel's argument

    def __call__(self, state):
        """``(p_d, q_d, ν, ω, s, done, wrench, τ, record)`` of one period (``τ`` a view of the controller's
        ``record``); ``state.wrench`` becomes the weightless one."""
        executor, controller = self.source.executor, self.controller
        args = controller.begin_period(state)
        command, wrench, record = np.empty(10), np.empty(6), controller.new_record()
        status, nu, s, done = _policy_aic_kernel(
            *executor.kernel_arguments(), command, state.jacobian, state.q, state.dq, state.gravity,
            state.position, state.quaternion, state.linear_velocity, state.angular_velocity, state.wrench,
            self._weight_array, wrench, *args, record)
        state.wrench = wrench
        p_d, q_d, omega = command[0:3], command[3:7], command[7:10]
        if status == 1:
            executor.step(state.position, state.quaternion)  # raises the executor's ValueError
        if status:
            controller.raise_not_finite(state, p_d, q_d, nu, omega)
        return p_d, q_d, nu, omega, s, done, wrench, controller.end_period(record), record


def _offers_compiled_step(source) -> bool:
    """The source says the runner may call its executor's compiled step (its ``offers_compiled_step``)."""
    return bool(getattr(source, "offers_compiled_step", False))


def _offers_compiled_period(controller) -> bool:
    """The controller says it may be run through its compiled period (its ``offers_compiled_period``)."""
    return bool(getattr(controller, "offers_compiled_period", False))


@kernel
def _log_row(log, k, t, phase, force, nu, position, quaternion, p_d, wrench, tau, q, omega, record, k_at, sat_at):
    """Row ``k`` of the episode's log (columns :func:`_log_columns`): the period's numbers copied in one compiled
    call; the stiffness and the saturation flag from ``record[k_at:k_at + 6]`` and ``record[sat_at]`` (zeros and
    False for ``k_at < 0``). The arrays must have their logged shapes (``q``, ``tau``: the same ``n``)."""
    n = q.shape[0]
    row = log[k]
    row[0], row[1], row[2], row[3] = t, phase, force, nu
    for i in range(3):
        row[4 + i] = position[i]
        row[11 + i] = p_d[i]
        row[27 + 2 * n + i] = omega[i]
    for i in range(4):
        row[7 + i] = quaternion[i]
    for i in range(6):
        row[14 + i] = wrench[i]
        row[20 + 2 * n + i] = record[k_at + i] if k_at >= 0 else 0.0
    for i in range(n):
        row[20 + i] = tau[i]
        row[20 + n + i] = q[i]
    row[26 + 2 * n] = (1.0 if record[sat_at] != 0.0 else 0.0) if sat_at >= 0 else 0.0


def _log_columns(n: int) -> dict:
    """Name -> column slice of the log rows of :func:`_log_row` for ``n`` joints (width ``30 + 2 n``)."""
    return {"t": 0, "phase": 1, "contact_force": 2, "nu": 3, "position": slice(4, 7), "quaternion": slice(7, 11),
            "desired": slice(11, 14), "wrench": slice(14, 20), "tau": slice(20, 20 + n), "q": slice(20 + n, 20 + 2 * n),
            "stiffness": slice(20 + 2 * n, 26 + 2 * n), "saturated": 26 + 2 * n, "omega": slice(27 + 2 * n, 30 + 2 * n)}


def _logged_vector(value, n: int, name: str) -> np.ndarray:
    """``value`` as a float64 array of shape ``(n,)`` for :func:`_log_row` (a ValueError naming it otherwise)."""
    if _is_vector(value, n):
        return value
    array = np.asarray(value, dtype=float)
    if array.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {array.shape}")
    return array


def _record_of(last) -> tuple:
    """``(record, k_at, sat_at)`` for :func:`_log_row` from a controller's ``last``: an
    :class:`~pitrepro.control.AICLog`'s own record, any other object's ``stiffness`` (6,) and ``saturated``, or
    nothing (zeros, False)."""
    if isinstance(last, AICLog):
        return last.record, RECORD_STIFFNESS, RECORD_SATURATED
    if last is None:
        return _NO_RECORD, -1, -1
    record = np.append(_logged_vector(last.stiffness, 6, "controller.last.stiffness"), float(bool(last.saturated)))
    return record, 0, 6


_NO_RECORD = np.zeros(7)


def run_episode(world, source, controller, disturbance=None, stop: Callable | None = None, t_max: float = 10.0,
                measure: Callable | None = None, measure_every: int = 10, contact_bodies=None,
                on_frame: Callable | None = None, frame_every: int = 40, workspace: Workspace | None = None,
                protective_stop: ProtectiveStop | None = None) -> Run:
    """Run one closed-loop episode on ``world`` and log it.

    Each period's numbers are copied into one preallocated log (one compiled call, :func:`_log_row`), so the
    robot, the source and the controller may reuse their arrays from period to period.

    Parameters
    ----------
    world : pitrepro.sim.world.World
        Built and placed by the scenario; not closed here.
    source : CommandSource
        E.g. :class:`PolicySource`, :class:`ReplaySource`, :class:`LineSource`.
    controller : object with ``torques(state, p_d, q_d, nu, omega) -> tau``
        E.g. :class:`pitrepro.control.AdaptiveImpedanceController` (its ``last.stiffness`` and ``last.saturated``
        are logged when present). A controller that hands each period to one of several AICs may say which in an
        ``active_controller`` attribute (read after the source's call of the period): when it is exactly an AIC
        at the start, the runner calls the active AIC's kernel directly each period, as it does for an AIC
        itself, and the controller's own ``torques`` only for a period whose active controller is not an AIC.
    disturbance : object with ``apply(t)``, optional
        Called once per period before the step with the time at its end (e.g. :class:`RodDrive`).
    stop : callable ``stop(step: Step) -> str | None``, optional
        Ends the episode when it returns a reason.
    t_max : float
        Longest simulated time, s.
    measure : callable ``measure(world, t) -> dict[str, float | array]``, optional
        The scenario's measurement of the world every ``measure_every`` periods (and after the last one).
    contact_bodies : list of scene.Body, optional
        The bodies whose contact force on the tool is logged (default: all of ``world.environment``).
    on_frame : callable ``on_frame(world, t)``, optional
        Every ``frame_every`` periods (e.g. :meth:`pitrepro.viz.Scene.capture`); its returns are kept.
    workspace : Workspace, optional
        The box the commanded and the measured TCP position must stay in; the run ends as
        ``"left_workspace: ..."`` in the period either leaves it.
    protective_stop : ProtectiveStop, optional
        The contact force's limit, filtered over a few ms; the run ends as ``"protective stop: ..."``.

    Returns
    -------
    Run
        ``outcome`` is empty: the scenario judges the run.
    """
    if not (math.isfinite(t_max) and t_max > 0):
        raise ValueError(f"t_max must be positive and finite, got {t_max!r}")
    if int(measure_every) < 1 or int(frame_every) < 1:
        raise ValueError(f"measure_every and frame_every must be >= 1, got {measure_every}, {frame_every}")
    robot = world.robot
    dt = robot.dt
    n_max = int(round(t_max / dt))
    bodies = list(world.environment if contact_bodies is None else contact_bodies)
    body_ids = [i for body in bodies for i in body.ids]
    client, robot_id, tool_link = world.client, world.robot_id, world.tool_link
    gravity, centre = _tool_weight(world)
    measured, frames, log_wall = [], [], []
    done_at, ended = None, "t_max"
    state = robot.read()
    n_joints = len(state.q)
    # one row per period, copied in by one compiled call (columns _log_columns): appending each period's arrays
    # to lists would keep them all alive, scattered over the heap, and stacking them at the end costs as much
    log = np.empty((n_max, 30 + 2 * n_joints))
    source.start(robot, state)
    # with the AIC (or the AIC a controller hands the period to, its active_controller) its kernel is called
    # directly; with the invariant policy's executor too, the executor, the weight removal and the controller are
    # one compiled call per period
    weight = (*gravity, *centre)
    fused = None
    if _offers_compiled_period(controller):
        fused = (_PolicyAICPeriod if _offers_compiled_step(source) else _AICPeriod)(source, controller, weight)
    elif _offers_compiled_period(getattr(controller, "active_controller", None)):
        fused = _DelegatedAICPeriod(source, controller, weight)
    if workspace is not None and not isinstance(workspace, Workspace):
        raise ValueError(f"workspace must be a Workspace, got {type(workspace).__name__}")
    if protective_stop is not None and not isinstance(protective_stop, ProtectiveStop):
        raise ValueError(f"protective_stop must be a ProtectiveStop, got {type(protective_stop).__name__}")
    guards = _Guards(workspace, protective_stop, dt) if workspace is not None or protective_stop is not None else None
    get_contacts = p.getContactPoints
    clock = time.perf_counter
    started = clock()
    # the cyclic garbage collector waits until the loop ends (as in a real-time loop): a full collection of every
    # object the process holds would otherwise land in some period; cycles made meanwhile (the library's sources
    # and controllers make none) are collected after it. Restored also when the loop raises
    collecting = gc.isenabled()
    gc.disable()
    try:
        for k in range(n_max):
            tick = clock()
            t = world.t
            if disturbance is not None:
                disturbance.apply(t + dt)
            state = robot.read()
            if fused is not None:
                p_d, q_d, nu, omega, phase, done, wrench, tau, record = fused(state)
            else:
                record = None
                # the wrist sensor without the tool's weight (a calibrated offset), as the source sees it
                wrench = _weightless(state, weight)
                p_d, q_d, nu, omega, phase, done = source(state)
                tau = controller.torques(state, p_d, q_d, nu, omega)
            robot.command(tau)
            if on_frame is not None and k % frame_every == 0:
                frames.append(on_frame(world, t))
            try:
                robot.step()
            except SimulationDiverged as error:
                ended = f"simulation diverged: {error}"
                break
            # contact force of the environment on the tool (normal plus both friction directions), scalar sums
            ax = ay = az = 0.0
            for body_id in body_ids:
                # positional (bodyA, bodyB, linkIndexA, linkIndexB = -2: any link, client): keywords cost PyBullet
                # 0.1-0.4 µs of parsing per call, here and in the world's other per-period calls
                for pt in get_contacts(robot_id, body_id, tool_link, -2, client):
                    n, f1, f2 = pt[9], pt[10], pt[12]
                    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = pt[7], pt[11], pt[13]
                    ax += n * a0 + f1 * b0 + f2 * c0
                    ay += n * a1 + f1 * b1 + f2 * c1
                    az += n * a2 + f1 * b2 + f2 * c2
            force = math.sqrt(ax * ax + ay * ay + az * az)
            t = world.t
            if record is None:  # any source and controller: their outputs checked for the log's shapes
                record, k_at, sat_at = _record_of(getattr(controller, "last", None))
                p_d, omega = _logged_vector(p_d, 3, "the source's p_d"), _logged_vector(omega, 3, "the source's omega")
                tau = _logged_vector(tau, n_joints, "the controller's tau")
                _log_row(log, k, t, float(phase), force, float(nu), _logged_vector(state.position, 3, "state.position"),
                         _logged_vector(state.quaternion, 4, "state.quaternion"), p_d, wrench, tau,
                         _logged_vector(state.q, n_joints, "state.q"), omega, record, k_at, sat_at)
            else:
                _log_row(log, k, t, float(phase), force, nu, state.position, state.quaternion, p_d, wrench, tau,
                         state.q, omega, record, RECORD_STIFFNESS, RECORD_SATURATED)
            if done and done_at is None:
                done_at = t
            if guards is not None:
                reason = guards(p_d, state.position, force)
                if reason:
                    ended = reason
                    log_wall.append(clock() - tick)
                    break
            measurement = None
            if measure is not None and (k % measure_every == 0):
                measurement = measure(world, t)
                measured.append((t, measurement))
            if stop is not None:
                reason = stop(Step(k, t, bool(done), done_at, force, measurement))
                if reason:
                    ended = reason
                    log_wall.append(clock() - tick)
                    break
            log_wall.append(clock() - tick)
    finally:
        if collecting:
            gc.enable()
    wall = clock() - started
    n = len(log_wall)
    rows = log[:n]
    if measure is not None and n > 0 and (not measured or measured[-1][0] != rows[n - 1, 0]):
        last_t = float(rows[n - 1, 0])
        measured.append((last_t, measure(world, last_t)))
    logged = {name: rows[:, column].copy() for name, column in _log_columns(n_joints).items()}
    logged["saturated"] = logged["saturated"] != 0.0
    return Run(**logged, measurements=_stack(measured), ended=ended, done_at=done_at, wall_time=wall,
               step_wall=np.array(log_wall, dtype=float), frames=frames)


def _stack(measured) -> dict:
    """``[(t, {name: value})]`` -> ``{"t": (m,), name: (m, ...)}``."""
    if not measured:
        return {"t": np.zeros(0)}
    out = {"t": np.array([t for t, _ in measured])}
    for name in measured[0][1]:
        out[name] = np.array([m[name] for _, m in measured])
    return out
