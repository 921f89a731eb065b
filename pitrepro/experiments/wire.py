"""The ring threaded along a bent rod by the invariant policy on the FR3: Sec. II (policy, executor) and Sec. III
(adaptive impedance controller) in one closed loop.

1. A demonstration of the ring sliding along the demo rod (:func:`pitrepro.sim.scene.demo_wire`: 0.15 m
   straight, then a 0.2 m arc of radius 0.15 m) is generated with :func:`pitrepro.data.ring_on_wire_demo`
   (no screw) and encoded as an :class:`~pitrepro.representation.InvariantPolicy`.
2. In the PyBullet world the rod is displaced: rotated about its clamped start by ``rod_rotation_deg`` (a
   rigid motion the policy never saw).  The ring starts threaded on the displaced rod.
3. Every 1 ms: the :class:`~pitrepro.execution.PolicyExecutor` turns the measured TCP pose into the next desired
   pose and the commanded invariances ``(ν, ω)`` (Eqs. 9, 23-25); the
   :class:`~pitrepro.control.AdaptiveImpedanceController` turns them into joint torques (Eqs. 28-35), stiff only
   along the commanded tangent and about the commanded rotation axis, so that the rod guides the ring.

The baseline (:func:`run_replay_on_rod`) replays the demonstrated world-frame poses with a constant stiff
impedance, as a predefined trajectory would be executed; it does not know where the rod is.  Optionally the rod
also sways about its clamp during the run (``sway_amplitude_deg``), the disturbance of the paper's Fig. 6.

A run ends when the policy (or the replay) is done, after ``t_max``, or with a protective stop when the rod
pushes the ring harder than ``force_limit`` (150 N; a real arm's collision reflex would stop it too).  The arc
length reached and the ring/rod misalignment are measured in the rod's own (moving) frame against its curve;
the contact force is the total rod force on the ring (PyBullet contact points, :meth:`World.contact_wrench`).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.data import Demo, RingDemoParameters, ring_on_wire_demo
from pitrepro.execution import ExecutorParams, PolicyExecutor, Replay
from pitrepro.representation import InvariantPolicy


@dataclass
class WireScenario:
    """Rod displacement and motion, contact and timing of a run (SI units, angles in degrees)."""

    rod_rotation_deg: tuple = (0.0, 0.0, 0.0)  #: rotation vector of the rod about its clamp, world axes, deg
    sway_amplitude_deg: float = 0.0  #: amplitude of a sinusoidal rotation of the rod about its clamp, deg
    sway_period: float = 3.0  #: period of the sway, s
    sway_axis: tuple = (0.0, 0.0, 1.0)  #: world axis of the sway
    rod_radius: float = 0.005  #: m (the ring leaves 1.5 mm of clearance on the default 5 mm)
    tool_friction: float = 0.3  #: ring-rod friction coefficient
    t_max: float = 9.0  #: give up after this long, s
    force_limit: float = 150.0  #: stop the run (a protective stop) when the rod pushes the ring harder, N
    curve_samples: int = 3501  #: samples of the rod curve for the arc length reached
    frame_every: int = 40  #: call ``on_frame`` every this many steps (25 frames/s at 1 kHz)

    def __post_init__(self):
        rotation = np.asarray(self.rod_rotation_deg, dtype=float)
        if rotation.shape != (3,) or not np.all(np.isfinite(rotation)) or np.linalg.norm(rotation) > 45.0:
            raise ValueError(f"rod_rotation_deg must be 3 finite numbers of norm <= 45, got {self.rod_rotation_deg}")
        axis = np.asarray(self.sway_axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
            raise ValueError(f"sway_axis must be a nonzero 3-vector, got {self.sway_axis}")
        if not (0.0 <= self.sway_amplitude_deg <= 20.0):
            raise ValueError(f"sway_amplitude_deg must be in [0, 20], got {self.sway_amplitude_deg}")
        for name in ("rod_radius", "t_max", "sway_period", "force_limit"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.curve_samples < 100 or self.frame_every < 1:
            raise ValueError("curve_samples must be >= 100 and frame_every >= 1")


@dataclass
class WireRun:
    """Logged arrays of one run (``n`` samples, one per control step)."""

    scenario: WireScenario
    t: np.ndarray  #: (n,) s
    arc_length: np.ndarray  #: (n,) arc length of the ring centre along the displaced rod, m
    phase: np.ndarray  #: (n,) online phase s of the executor
    contact_force: np.ndarray  #: (n,) |rod force on the ring|, N
    misalignment_deg: np.ndarray  #: (n,) angle between the ring axis and the rod tangent, deg
    tau: np.ndarray  #: (n, 7) commanded joint torques
    rod_length: float  #: m
    done_at: float | None  #: time the executor reached the end of the policy, s (None: never)
    stopped: str | None = None  #: why the run was stopped early (the contact-force limit), else None
    frames: list = field(default_factory=list)  #: what ``on_frame`` returned

    def summary(self) -> dict:
        """Success, the arc length reached, contact-force peak / 99th percentile and the largest misalignment."""
        return {
            "done_at_s": self.done_at,
            "stopped": self.stopped,
            "arc_length_reached_m": float(self.arc_length[-1]),
            "rod_length_m": self.rod_length,
            "contact_force_peak_N": float(self.contact_force.max()),
            "contact_force_p99_N": float(np.percentile(self.contact_force, 99)),
            "misalignment_max_deg": float(self.misalignment_deg.max()),
        }


def demonstration(slide_duration: float = 5.0, seed: int = 7) -> Demo:
    """A noisy demonstration sliding the ring along the demo rod in its home pose (no screw, 0.2 s hold);
    ``seed`` draws the sensor noise."""
    from pitrepro.sim import scene

    params = RingDemoParameters(slide_duration=slide_duration, pause=0.0, screw_turns=0.0, screw_duration=0.5,
                                hold=0.2, seed=seed)
    return ring_on_wire_demo(params, wire=scene.demo_wire())


def demonstration_policy(slide_duration: float = 5.0, seed: int = 7) -> InvariantPolicy:
    """The invariant policy of :func:`demonstration`."""
    demo = demonstration(slide_duration, seed)
    return InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)


def run_policy_on_rod(policy: InvariantPolicy, scenario: WireScenario | None = None,
                      aic: AICParameters | None = None, executor: ExecutorParams | None = None, on_frame=None,
                      seed: int = 0) -> WireRun:
    """Execute ``policy`` with the AIC on the FR3, the ring threaded on the displaced demo rod.

    Parameters
    ----------
    policy : InvariantPolicy
        E.g. :func:`demonstration_policy`.
    scenario : WireScenario, optional
    aic : AICParameters, optional
        Controller gains (defaults: :class:`~pitrepro.control.AICParameters`).
    executor : ExecutorParams, optional
    on_frame : callable, optional
        ``on_frame(world, t)`` every ``scenario.frame_every`` steps (e.g. :meth:`pitrepro.viz.Scene.capture`).
    seed : int

    Returns
    -------
    WireRun
        ``done_at`` is when the executor reached the end of the policy.
    """
    def make_command(robot):
        policy_executor = PolicyExecutor(policy, dt=robot.dt, params=executor or ExecutorParams())
        state = robot.read()
        policy_executor.reset(state.position, state.quaternion)

        def command(state):
            c = policy_executor.step(state.position, state.quaternion)
            return c.p_d, c.q_d, c.nu, c.omega, c.s, c.done

        return command

    return _run_on_rod(make_command, scenario, aic or AICParameters(), on_frame, seed)


def run_replay_on_rod(demo: Demo, scenario: WireScenario | None = None, aic: AICParameters | None = None,
                      on_frame=None, seed: int = 0) -> WireRun:
    """The baseline: replay the demonstrated world poses (one sample per control period) with a stiff impedance.

    Parameters
    ----------
    demo : Demo
        E.g. :func:`demonstration`; its time step must equal the control period (1 ms).
    aic : AICParameters, optional
        Default: constant stiffness (``variable_stiffness=False``, the upper bounds on every axis), the usual way
        a predefined trajectory is executed.

    Returns
    -------
    WireRun
        ``done_at`` is when the last sample was commanded; ``phase`` holds the replayed sample index times dt.
    """
    aic = aic or AICParameters(variable_stiffness=False)

    def make_command(robot):
        if abs(demo.dt - robot.dt) > 1e-12:
            raise ValueError(f"the demonstration is sampled at {demo.dt} s, the robot runs at {robot.dt} s")
        replay = Replay(demo.positions, demo.quaternions, demo.dt)
        zero3 = np.zeros(3)

        def command(state):
            c = replay.step()
            return c.p_d, c.q_d, 0.0, zero3, c.k * demo.dt, c.done

        return command

    return _run_on_rod(make_command, scenario, aic, on_frame, seed)


def _run_on_rod(make_command, scenario, aic, on_frame, seed) -> WireRun:
    """The closed loop shared by both runs; ``make_command(robot)`` returns ``command(state) -> (p_d, q_d, ν, ω,
    phase, done)``."""
    from pitrepro.sim import scene as sim_scene
    from pitrepro.sim.world import World, WorldConfig

    scenario = scenario or WireScenario()
    aic = aic.replace(tool_mass=0.0)  # the world removes the tool weight from the sensor below
    world = World(WorldConfig(tool="ring", seed=seed, tool_friction=scenario.tool_friction))
    try:
        rod = world.add_rod(sim_scene.demo_wire(), radius=scenario.rod_radius)
        static = np.radians(np.asarray(scenario.rod_rotation_deg, dtype=float))
        sway_axis = np.asarray(scenario.sway_axis, dtype=float) / np.linalg.norm(scenario.sway_axis)
        sway = np.radians(scenario.sway_amplitude_deg) * sway_axis
        rod.rotate_about_clamp(static)
        world.reset_tcp(*rod.current_wire().frame(0.0), actual=True)
        robot = world.robot
        controller = AdaptiveImpedanceController(aic, robot.torque_limits, robot.dt)
        command = make_command(robot)
        # the rod's curve in its own frame (its body frame is the clamped start), for the arc length reached
        local = rod.wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        sigma = np.linspace(0.0, local.length, scenario.curve_samples)
        curve, frames_q = local.frame(sigma)
        tangents = Q.rotate(frames_q, np.array([1.0, 0.0, 0.0]))
        log = {k: [] for k in ("t", "arc", "phase", "force", "angle", "tau")}
        frames, done_at, stopped = [], None, None
        for k in range(int(round(scenario.t_max / robot.dt))):
            if scenario.sway_amplitude_deg > 0.0:  # the rod swings about its clamp (moved between steps)
                rod.rotate_about_clamp(static + math.sin(2.0 * math.pi * world.t / scenario.sway_period) * sway)
            state = robot.read()
            p_d, q_d, nu, omega, phase, done = command(state)
            state.wrench = state.wrench - world.tool_gravity_wrench(state.quaternion)
            tau = controller.torques(state, p_d, q_d, nu, omega)
            robot.command(tau)
            if on_frame is not None and k % scenario.frame_every == 0:
                frames.append(on_frame(world, world.t))
            robot.step()
            # the actual ring (the robot only sees its TCP estimate) in the rod's frame
            ring_p, ring_q = world.tool_pose()
            rod_p, rod_q = rod.pose()
            inverse = Q.conjugate(rod_q)
            nearest = int(np.argmin(np.sum((curve - Q.rotate(inverse, ring_p - rod_p)) ** 2, axis=1)))
            cosine = float(tangents[nearest] @ Q.rotate(Q.multiply(inverse, ring_q), np.array([1.0, 0.0, 0.0])))
            log["t"].append(world.t)
            log["arc"].append(sigma[nearest])
            log["phase"].append(phase)
            log["force"].append(float(np.linalg.norm(world.contact_wrench(rod)[:3])))
            log["angle"].append(float(np.degrees(np.arccos(min(max(cosine, -1.0), 1.0)))))
            log["tau"].append(tau)
            if log["force"][-1] > scenario.force_limit:
                stopped = f"contact force {log['force'][-1]:.0f} N above the {scenario.force_limit:g} N limit"
                break
            if done:
                done_at = world.t
                break
        return WireRun(scenario=scenario, t=np.array(log["t"]), arc_length=np.array(log["arc"]),
                       phase=np.array(log["phase"]), contact_force=np.array(log["force"]),
                       misalignment_deg=np.array(log["angle"]), tau=np.array(log["tau"]), rod_length=local.length,
                       done_at=done_at, stopped=stopped, frames=frames)
    finally:
        world.close()
