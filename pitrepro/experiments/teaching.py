"""Kinesthetic teaching in simulation: the FR3 in gravity compensation, a hand pulling the bearing along the rod.

The paper teaches the wire experiment by hand, "by kinesthetic teaching with the robot in gravity compensation
mode" (Sec. V). Here the simulated FR3 holds only itself against gravity (its model's hold torques, plus a light
joint damping as a real arm's friction gives), the ring is a bushing on the rod
(:class:`pitrepro.sim.bushing.BushingSpec`), and the hand is a force on the tool: a spring-damper pulling the
bearing's centre toward a point that moves along the rod's centreline at the hand's own pace, capped at a
hand's strength, applied as the joint torques ``J^T F`` (what a force at the TCP does to the arm). The hand's
pace is irregular (a seeded speed that wanders, pauses of a few tenths of a second) and it trembles (a fraction of a millimetre at 8-12 Hz). Nothing holds the bearing's orientation: the bore
turns it along the rod, and the taught path carries what a hand-guided run carries, the bearing riding inside
its play. The run is recorded at 1 kHz as a :class:`pitrepro.data.Demo` of the measured TCP pose, with the
pose noise of the demonstrations of :mod:`pitrepro.data`. Each seed is another hand.

This is the slide only: the screw onto the thread by hand (a moment about the rod) is not modelled.

Usage::

    demo, record = teach(TeachingParameters(seed=3))   # record: the hand's force and target, the arc length
"""

import math
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.data import Demo


@dataclass(frozen=True)
class TeachingParameters:
    """The hand and the arm of a kinesthetic demonstration (SI units)."""

    travel: float = 0.3  #: arc length the hand pulls the bearing along the rod, from its start, m
    speed: float = 0.08  #: the hand's mean speed along the rod, m/s (a hand guiding an arm: 0.05-0.2)
    speed_variation: float = 0.3  #: relative spread of the hand's speed (a slowly wandering factor)
    pauses: int = 2  #: pauses of the hand along the way
    pause_duration: float = 0.3  #: s, each
    tremor: float = 2e-4  #: amplitude of the hand's tremor, m (0.1-0.5 mm)
    tremor_frequency: tuple = (8.0, 12.0)  #: its frequency is drawn in this band, Hz
    hand_stiffness: float = 2000.0  #: N/m of the hand's pull toward its target point
    hand_damping: float = 40.0  #: N s/m
    max_force: float = 20.0  #: the hand's largest force, N (5-20 N guiding an arm)
    joint_damping: float = 0.5  #: N m s/rad, the arm's own (gravity compensation is not frictionless)
    settle: float = 0.3  #: s of rest at the end (the demonstration's hold)
    position_noise: float = 5e-6  #: m, of the recorded pose
    orientation_noise: float = 5e-5  #: rad
    seed: int = 0  #: which hand

    def __post_init__(self):
        for name in ("travel", "speed", "pause_duration", "hand_stiffness", "max_force", "settle"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"TeachingParameters.{name} must be positive and finite, got {value!r}")
        for name in ("speed_variation", "tremor", "hand_damping", "joint_damping", "position_noise",
                     "orientation_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"TeachingParameters.{name} must be finite and >= 0, got {value!r}")
        if self.speed_variation >= 1.0:
            raise ValueError(f"TeachingParameters.speed_variation must be below 1, got {self.speed_variation!r}")
        low, high = self.tremor_frequency
        if not (0 < low <= high < 100):
            raise ValueError(f"TeachingParameters.tremor_frequency must be 0 < low <= high < 100 Hz, "
                             f"got {self.tremor_frequency!r}")
        for name in ("pauses", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"TeachingParameters.{name} must be a non-negative integer, got {value!r}")


def hand_target(params: TeachingParameters, dt: float = 1e-3) -> np.ndarray:
    """The arc length the hand aims at over time, ``(T,)`` m from the rod's start: its wandering speed, its
    pauses (at seeded places), then the rest of ``settle``; drawn from ``params.seed``."""
    rng = np.random.default_rng([params.seed, 31])
    duration = params.travel / params.speed
    # the speed factor: a smoothed random walk, 1 +- speed_variation
    knots = rng.uniform(-1.0, 1.0, size=int(math.ceil(duration)) + 2)
    t = np.arange(0.0, duration * (1.0 + params.speed_variation) + 1.0, dt)
    factor = 1.0 + params.speed_variation * np.interp(t, np.arange(knots.size), knots)
    s = np.minimum(np.cumsum(params.speed * factor * dt), params.travel)
    s = s[:int(np.searchsorted(s, params.travel)) + 1]
    for place in np.sort(rng.uniform(0.2, 0.8, size=params.pauses)) * params.travel:  # hold still there
        k = int(np.searchsorted(s, place))
        s = np.concatenate([s[:k], np.full(int(round(params.pause_duration / dt)), s[k]), s[k:]])
    return np.concatenate([s, np.full(int(round(params.settle / dt)), params.travel)])


def teach(params: TeachingParameters = TeachingParameters(), scenario=None):
    """One kinesthetic demonstration on the wire experiment's rod at its home pose.

    Parameters
    ----------
    params : TeachingParameters
    scenario : pitrepro.experiments.wire.WireScenario, optional
        The rod and the bearing (default: the experiment's rod without its thread, the ring a
        :class:`~pitrepro.sim.bushing.BushingSpec`); it must have a bushing.

    Returns
    -------
    demo : pitrepro.data.Demo
        The measured TCP pose at 1 kHz, with the pose noise.
    record : dict
        ``"hand_force" (T, 3)`` N (world), ``"target" (T,)`` the hand's arc length, ``"arc_length" (T,)`` the
        bearing's (the bore's middle circle), ``"normal" (T,)`` N, the bore's summed normal force.
    """
    from pitrepro.experiments import wire
    from pitrepro.sim.bushing import BushingSpec

    if not isinstance(params, TeachingParameters):
        raise ValueError(f"params must be TeachingParameters, got {params!r}")
    scenario = wire.WireScenario(thread=False, bushing=BushingSpec()) if scenario is None else scenario
    if getattr(scenario, "bushing", None) is None:
        raise ValueError("scenario.bushing must be a BushingSpec: the hand guides a bearing on the rod")
    world, rod = wire.build_world(scenario, params.seed, visual_shapes=False)
    try:
        curve = rod.current_wire()
        if params.travel > curve.length:
            raise ValueError(f"TeachingParameters.travel ({params.travel} m) is longer than the rod "
                             f"({curve.length:.3f} m)")
        robot, dt = world.robot, world.robot.dt
        target = hand_target(params, dt)
        rng = np.random.default_rng([params.seed, 37])
        frequency = rng.uniform(*params.tremor_frequency)
        phase = rng.uniform(0.0, 2.0 * math.pi, size=3)
        points = curve.point(target)  # the hand's target points on the rod, (T, 3)
        n = target.size
        positions, quaternions = np.empty((n, 3)), np.empty((n, 4))
        forces, arcs, normals = np.empty((n, 3)), np.empty(n), np.empty(n)
        bushing = rod.bushing
        for k in range(n):
            state = robot.read()
            tremor = params.tremor * np.sin(2.0 * math.pi * frequency * k * dt + phase)
            force = (params.hand_stiffness * (points[k] + tremor - state.position)
                     - params.hand_damping * state.linear_velocity)  # the hand on the bearing, N
            magnitude = float(np.linalg.norm(force))
            if magnitude > params.max_force:
                force *= params.max_force / magnitude
            # gravity compensation, the arm's own damping, and the hand's force through the arm's Jacobian
            robot.command(state.gravity + state.jacobian[:3].T @ force - params.joint_damping * state.dq)
            robot.step()
            positions[k], quaternions[k] = state.position, state.quaternion
            law = bushing.bushing.law()
            forces[k], arcs[k], normals[k] = force, law.arc[law.arc.size // 2], law.normal.sum()
    finally:
        world.close()
    noise = np.random.default_rng([params.seed, 41])
    positions = positions + params.position_noise * noise.normal(size=positions.shape)
    turns = Q.from_rotation_vector(params.orientation_noise * noise.normal(size=(n, 3)))
    quaternions = Q.multiply(turns, quaternions)
    demo = Demo(t=dt * np.arange(n), positions=positions, quaternions=quaternions, dt=dt)
    return demo, {"hand_force": forces, "target": target, "arc_length": arcs, "normal": normals}
