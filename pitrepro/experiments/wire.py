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

The arc length reached and the ring/rod misalignment are measured against the displaced rod's own curve; the
contact force is the total rod force on the ring (PyBullet contact points, :meth:`World.contact_wrench`).
"""

from dataclasses import dataclass, field

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.data import RingDemoParameters, ring_on_wire_demo
from pitrepro.execution import ExecutorParams, PolicyExecutor
from pitrepro.representation import InvariantPolicy


@dataclass
class WireScenario:
    """Demonstration, rod displacement and timing of the run (SI units, angles in degrees)."""

    rod_rotation_deg: tuple = (0.0, 0.0, 0.0)  #: rotation vector of the rod about its clamp, world axes, deg
    slide_duration: float = 5.0  #: duration of the demonstrated slide, s
    rod_radius: float = 0.005  #: m (the ring leaves 1.5 mm of clearance on the default 5 mm)
    tool_friction: float = 0.3  #: ring-rod friction coefficient
    t_max: float = 9.0  #: give up after this long, s
    curve_samples: int = 3501  #: samples of the rod curve for the arc length reached
    frame_every: int = 40  #: call ``on_frame`` every this many steps (25 frames/s at 1 kHz)

    def __post_init__(self):
        rotation = np.asarray(self.rod_rotation_deg, dtype=float)
        if rotation.shape != (3,) or not np.all(np.isfinite(rotation)) or np.linalg.norm(rotation) > 45.0:
            raise ValueError(f"rod_rotation_deg must be 3 finite numbers of norm <= 45, got {self.rod_rotation_deg}")
        for name in ("slide_duration", "rod_radius", "t_max"):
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
    frames: list = field(default_factory=list)  #: what ``on_frame`` returned

    def summary(self) -> dict:
        """Success, the arc length reached, contact-force peak / 99th percentile and the largest misalignment."""
        return {
            "done_at_s": self.done_at,
            "arc_length_reached_m": float(self.arc_length[-1]),
            "rod_length_m": self.rod_length,
            "contact_force_peak_N": float(self.contact_force.max()),
            "contact_force_p99_N": float(np.percentile(self.contact_force, 99)),
            "misalignment_max_deg": float(self.misalignment_deg.max()),
        }


def demonstration_policy(slide_duration: float = 5.0) -> InvariantPolicy:
    """The invariant policy of a noisy demonstration that slides the ring along the demo rod in its home pose."""
    from pitrepro.sim import scene

    params = RingDemoParameters(slide_duration=slide_duration, pause=0.0, screw_turns=0.0, screw_duration=0.5,
                                hold=0.2)
    demo = ring_on_wire_demo(params, wire=scene.demo_wire())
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
    """
    from pitrepro.sim import scene as sim_scene
    from pitrepro.sim.world import World, WorldConfig

    scenario = scenario or WireScenario()
    aic = (aic or AICParameters()).replace(tool_mass=0.0)  # the world removes the tool weight from the sensor
    world = World(WorldConfig(tool="ring", seed=seed, tool_friction=scenario.tool_friction))
    try:
        rod = world.add_rod(sim_scene.demo_wire(), radius=scenario.rod_radius)
        rod.rotate_about_clamp(np.radians(np.asarray(scenario.rod_rotation_deg, dtype=float)))
        wire = rod.current_wire()
        world.reset_tcp(*wire.frame(0.0), actual=True)
        robot = world.robot
        controller = AdaptiveImpedanceController(aic, robot.torque_limits, robot.dt)
        policy_executor = PolicyExecutor(policy, dt=robot.dt, params=executor or ExecutorParams())
        state = robot.read()
        policy_executor.reset(state.position, state.quaternion)
        # the displaced rod's curve, sampled, for the arc length and the tangent nearest to the ring
        sigma = np.linspace(0.0, wire.length, scenario.curve_samples)
        curve, frames_q = wire.frame(sigma)
        tangents = Q.rotate(frames_q, np.array([1.0, 0.0, 0.0]))
        log = {k: [] for k in ("t", "arc", "phase", "force", "angle", "tau")}
        frames, done_at = [], None
        for k in range(int(round(scenario.t_max / robot.dt))):
            state = robot.read()
            command = policy_executor.step(state.position, state.quaternion)
            state.wrench = state.wrench - world.tool_gravity_wrench(state.quaternion)
            tau = controller.torques(state, command.p_d, command.q_d, command.nu, command.omega)
            robot.command(tau)
            if on_frame is not None and k % scenario.frame_every == 0:
                frames.append(on_frame(world, world.t))
            robot.step()
            ring_p, ring_q = world.tool_pose()  # the actual ring (the robot itself only sees its TCP estimate)
            nearest = int(np.argmin(np.sum((curve - ring_p) ** 2, axis=1)))
            cosine = float(tangents[nearest] @ Q.rotate(ring_q, np.array([1.0, 0.0, 0.0])))
            log["t"].append(world.t)
            log["arc"].append(sigma[nearest])
            log["phase"].append(command.s)
            log["force"].append(float(np.linalg.norm(world.contact_wrench(rod)[:3])))
            log["angle"].append(float(np.degrees(np.arccos(min(max(cosine, -1.0), 1.0)))))
            log["tau"].append(tau)
            if command.done:
                done_at = world.t
                break
        return WireRun(scenario=scenario, t=np.array(log["t"]), arc_length=np.array(log["arc"]),
                       phase=np.array(log["phase"]), contact_force=np.array(log["force"]),
                       misalignment_deg=np.array(log["angle"]), tau=np.array(log["tau"]), rod_length=wire.length,
                       done_at=done_at, frames=frames)
    finally:
        world.close()
