"""The ring-on-wire experiment of Sec. V (Figs. 5 left and 6): the FR3 slides a ring along a bent rod clamped at
one end and screws it onto the thread at the rod's free end, while an operator may move the rod.

A scenario of :func:`pitrepro.experiments.episode.run_episode`:

1. **Demonstration** (:func:`demonstration`): the kinesthetic-teaching stand-in of :func:`pitrepro.data.ring_on_wire_demo`
   on the rod's own shape at its home pose (any :class:`pitrepro.wire.Wire`; default :func:`wire_rod`): slide,
   pause, screw :data:`THREAD_TURNS` turns at :data:`THREAD_PITCH` onto the thread, hold; with sensor noise.
   Encoded once as an :class:`~pitrepro.representation.InvariantPolicy`. The ring is held on a bracket with its
   axis along joint 7 (:func:`ring_tool`), and the thread is half a turn: see :data:`THREAD_TURNS` for why.
2. **World** (:func:`build_world`): the rod (driven through the dynamics, :meth:`pitrepro.sim.scene.Rod.drive`)
   with the thread at its free end, placed with a rigid displacement about its clamp (unknown to the robot); the
   ring starts threaded on the placed rod at arc length 0. With ``WireScenario.bushing`` the ring is a sliding
   bearing (:mod:`pitrepro.sim.bushing`, ``World.add_bushing``) whose force law replaces its contacts.
3. **Episode**: a command source (the policy executor or a replay of the demonstration), the AIC, the operator's
   motion about the clamp (:mod:`pitrepro.experiments.disturbances`) and the stop rule of :func:`stop_rule`.

**Success is defined here, once** (:func:`judge`): the ring is seated on the thread (fully screwed on, as the
thread model measures it) before ``t_max``, without a protective stop (contact force above ``force_limit``),
with the joint positions inside the FR3 limits and no commanded torque at its limit. Each run reports why it
failed (:meth:`pitrepro.experiments.episode.Run.summary` adds the forces).

The paper's conditions (Fig. 6), all with the same demonstration (:data:`CONDITIONS`, :func:`run_trial`):

- ``"replay"`` (a): the demonstrated world poses replayed with a constant stiff impedance;
- ``"replay_aic"`` (b): the same replay with the AIC, its stiffness driven by the demonstration's own ν, ω at
  the replayed sample;
- ``"replay_aic_moving"`` (c): (b) with the operator moving the rod;
- ``"policy_aic_moving"`` (d): the invariant policy's incremental updates (Sec. II-B) with the AIC, operator moving;
- ``"policy_aic_displaced"`` (e): (d) on a static rod displaced by an unknown rigid rotation about its clamp.

Every condition places the rod with the seeded small error between teaching and execution of
:class:`TrialSettings` (a few mm and degrees).
"""

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
import pybullet as _pb

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.data import Demo, RingDemoParameters, ring_on_wire_demo
from pitrepro.execution import ExecutorParams
from pitrepro.experiments.episode import PolicySource, ProtectiveStop, ReplaySource, RodDrive, Run, run_episode
from pitrepro.representation import InvariantPolicy
from pitrepro.sim.bushing import BushingSpec
from pitrepro.wire import Wire

#: Advance of the thread at the rod's free end per turn, m.
THREAD_PITCH = 0.01
#: Turns of the thread (so ``THREAD_PITCH * THREAD_TURNS`` = 5 mm of thread).
#:
#: Why half a turn (a screw thread would ask for 2-3 turns of 5 mm): the ring is turned about its own axis, and on the
#: FR3 only joint 7 turns the hand about an axis without swinging the arm. Joint 7 spans 6.03 rad, less than
#: one turn, so no single grasp can screw a ring several turns; with the ring's axis across the hand (the
#: default :func:`pitrepro.sim.tools.ring`) a turn about the rod makes the hand circle the rod and joint 6 hits
#: its limit after about 0.4 turn. The ring is therefore held on a bracket with its axis parallel to joint 7
#: (:func:`pitrepro.sim.tools.bracket_ring`, :data:`GRASP_ROLL`) and the thread is half a turn: what the arm can
#: screw with joint 7 from a start that leaves it room (notebook 05 prints the measured margin).
THREAD_TURNS = 0.5
#: The thread's chamfer, m: the ring slides freely over the first ``LEAD_IN`` of the thread zone and is caught at
#: the first full flank (:class:`pitrepro.sim.thread.ThreadSpec` ``chamfer``), where pushing on without turning
#: meets the helix. The demonstrator pushed the ring this far onto the thread before turning (:data:`PUSH_IN`),
#: so the half turn from the flank screws the ring the remaining ``THREAD_TURNS * THREAD_PITCH - LEAD_IN`` to the
#: end stop and tightens it there by the rest (36 degrees at 1 mm).
LEAD_IN = 1e-3
#: Past the flank, the thread still catches the ring within this, m; a ring that arrives tilted more than
#: :data:`CAPTURE_ANGLE` is stopped at the flank until it is aligned (``ThreadSpec.flank_stop``).
CAPTURE_WINDOW = 1e-3
#: The lead-in catches a ring whose axis is within this of the thread's, rad (its chamfer): on the bent rod the
#: ring arrives tilted by up to about 20 degrees inside its 1.5 mm clearance.
CAPTURE_ANGLE = 0.5
#: Seated within this of the thread's end stop, m (at the 10 mm pitch, 0.2 mm is 7 degrees of turn).
SEAT_TOLERANCE = 2e-4
#: Stiffness of the helical constraint, N/m (near the explicit step's limit on the 0.2 kg ring at 1 kHz: a push
#: without turning advances the ring 1 mm per 150 N).
THREAD_STIFFNESS = 1.5e5
#: Roll of the bracket ring about the hand's axis (rad, :func:`pitrepro.sim.tools.bracket_ring`): chosen so that
#: joint 7 starts the screw near the lower part of its range and the half turn stays inside it.
GRASP_ROLL = float(np.radians(240.0))
#: Joint posture the inverse kinematics of the start pose begins from (the hand pointing forward, joint 7 low).
Q_START = (0.0, 0.0, 0.0, -2.0, 0.0, 2.5, 0.0)
#: The executor of the wire experiment (:class:`pitrepro.execution.ExecutorParams`; the guards are added per
#: policy by :func:`executor_params`): the phase by least squares on the policy's own direction
#: (``projection="path"``), the translation weighted 0.1 against the rotation, so that during the screw the
#: ring's turn, not its axial motion, measures the phase: a rod turned about its clamp carries the ring at its
#: lever arm (0.1-0.3 m per radian at the bend and the thread) while it turns it by the same radian, which the
#: phase counts as only ``gamma`` (0.01 m) per radian; and at the end of the policy it presses on along the rod
#: until the ring is stalled (seated) instead of stopping where the measured phase ends. The weight 0.1 was
#: chosen by hand, by trying a few values on a few seeds of condition (d) at one amplitude, seeds that are also
#: part of notebook 05's sweep (the notebook says which); it is not fitted, and the sweep does not test it on
#: held-out trials.
EXECUTOR = ExecutorParams(end_push=0.005, projection="path", translation_weight=0.1)
#: The largest amplitude of the operator's motion a scenario takes (its peak angle about the clamp), deg: beyond
#: it the rod's free end leaves the arm's reach.
MAX_AMPLITUDE_DEG = 20.0
#: The paper's conditions (Fig. 6 and Sec. V), in the order (a)-(e).
CONDITIONS = ("replay", "replay_aic", "replay_aic_moving", "policy_aic_moving", "policy_aic_displaced")


@dataclass
class WireScenario:
    """Rod shape, placement and motion, contact and timing of one run (SI units, angles in degrees).

    ``operator`` is any motion with ``rotation_vector(t)`` and ``angular_velocity(t)`` (world axes, relative to
    the placed rod), e.g. :class:`pitrepro.experiments.disturbances.OperatorMotion`; ``sway_amplitude_deg > 0``
    is a shortcut for a :class:`~pitrepro.experiments.disturbances.Sinusoid` about ``sway_axis``.
    """

    wire: Wire | None = None  #: the rod's shape at its home pose (default :func:`wire_rod`)
    #: the ring as a sliding bearing on the rod (:mod:`pitrepro.sim.bushing`: its length, clearance, friction),
    #: its force law in place of the ring's contact shapes; None: the ring of capsules with its wide clearance
    bushing: BushingSpec | None = None
    rod_rotation_deg: tuple = (0.0, 0.0, 0.0)  #: static rotation vector of the rod about its clamp, world, deg
    rod_translation: tuple = (0.0, 0.0, 0.0)  #: static shift of the clamp, world, m
    operator: object = None  #: motion of the rod about its clamp during the run (None: static)
    sway_amplitude_deg: float = 0.0  #: shortcut: sinusoidal sway of this amplitude about ``sway_axis``
    sway_period: float = 3.0  #: s
    sway_axis: tuple = (0.0, 0.0, 1.0)
    thread: bool = True  #: a thread of THREAD_TURNS turns at THREAD_PITCH at the free end (False: a plain rod)
    rod_radius: float = 0.005  #: m (the ring of capsules leaves 1.5 mm of clearance on the default 5 mm)
    tool_friction: float = 0.3  #: ring-rod friction coefficient of the capsules (a bushing has its own)
    t_max: float = 14.0  #: give up after this long, s
    force_limit: float = 150.0  #: protective stop when the rod pushes the ring harder (over the window), N
    force_window: float = 0.005  #: the protective stop's averaging window, s (a robot's collision reflex)
    linger: float = 1.0  #: after the command source ended, wait this long for the ring to seat, s
    hold: float = 0.3  #: a seated ring is judged this long after the command source ended (it may still turn), s
    stall_time: float = 3.0  #: stuck: the ring gained less than ``stall_distance`` along the rod in this long, s
    stall_distance: float = 1e-3  #: m (see ``stall_time``)
    end_tolerance: float = 2e-3  #: a rod without a thread counts as done within this of its end, m
    curve_samples: int = 3501  #: samples of the rod curve for the arc length reached
    measure_every: int = 10  #: measure the ring on the rod every this many steps
    frame_every: int = 40  #: call ``on_frame`` every this many steps (25 frames/s at 1 kHz)

    def __post_init__(self):
        rotation = np.asarray(self.rod_rotation_deg, dtype=float)
        if rotation.shape != (3,) or not np.all(np.isfinite(rotation)) or np.linalg.norm(rotation) > 45.0:
            raise ValueError(f"rod_rotation_deg must be 3 finite numbers of norm <= 45, got {self.rod_rotation_deg}")
        shift = np.asarray(self.rod_translation, dtype=float)
        if shift.shape != (3,) or not np.all(np.isfinite(shift)) or np.linalg.norm(shift) > 0.05:
            raise ValueError(f"rod_translation must be 3 finite numbers of norm <= 0.05 m, got {self.rod_translation}")
        axis = np.asarray(self.sway_axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
            raise ValueError(f"sway_axis must be a nonzero 3-vector, got {self.sway_axis}")
        if not (0.0 <= self.sway_amplitude_deg <= MAX_AMPLITUDE_DEG):
            raise ValueError(f"sway_amplitude_deg must be in [0, {MAX_AMPLITUDE_DEG:g}], got {self.sway_amplitude_deg}")
        for name in ("rod_radius", "t_max", "sway_period", "force_limit", "force_window", "end_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        for name in ("linger", "hold", "stall_time", "stall_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.hold > self.linger:
            raise ValueError(f"hold ({self.hold} s) must not exceed linger ({self.linger} s)")
        if self.curve_samples < 100 or self.frame_every < 1 or self.measure_every < 1:
            raise ValueError("curve_samples must be >= 100, frame_every and measure_every >= 1")
        if self.wire is not None:
            _check_wire(self.wire)
        if not (self.bushing is None or isinstance(self.bushing, BushingSpec)):
            raise ValueError(f"bushing must be a pitrepro.sim.bushing.BushingSpec or None, got {self.bushing!r}")
        if self.bushing is not None and self.bushing.clearance >= self.rod_radius:
            raise ValueError(f"bushing.clearance ({self.bushing.clearance} m) must be below rod_radius "
                             f"({self.rod_radius} m)")
        if self.operator is not None and not (hasattr(self.operator, "rotation_vector")
                                              and hasattr(self.operator, "angular_velocity")):
            raise ValueError("operator must have rotation_vector(t) and angular_velocity(t)")
        amplitude = getattr(self.operator, "amplitude_deg", 0.0)
        if not (isinstance(amplitude, (int, float)) and 0.0 <= amplitude <= MAX_AMPLITUDE_DEG):
            raise ValueError(f"operator.amplitude_deg must be in [0, {MAX_AMPLITUDE_DEG:g}], got {amplitude!r}")

    def rod_wire(self) -> Wire:
        """The rod's shape at its home pose."""
        return wire_rod() if self.wire is None else self.wire

    def motion(self):
        """The operator's motion (None for a static rod)."""
        if self.operator is not None:
            return self.operator
        if self.sway_amplitude_deg > 0.0:
            from pitrepro.experiments.disturbances import Sinusoid

            return Sinusoid(self.sway_amplitude_deg, self.sway_period, self.sway_axis)
        return None


def wire_rod() -> Wire:
    """The experiment's rod: the shape of :func:`pitrepro.sim.scene.demo_wire` (0.15 m straight, then a 0.2 m arc
    of radius 0.15 m), clamped at (0.5, 0, 0.5) m, running forward (world +x) and bending down.

    Placed so that the FR3 can hold the ring with its axis along the hand's approach axis all along the rod and
    turn it half a turn at the end (the demo rod of the earlier notebooks runs across the robot at 0.3 m height,
    where the hand pointing along the rod's end is out of reach).
    """
    from pitrepro.sim import scene

    shape = scene.demo_wire()
    about_x = np.array([math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0])  # frame y: down, z: world +y
    return Wire(list(shape.segments), (0.5, 0.0, 0.5), about_x)


def ring_tool(friction: float = 0.3):
    """The ring on its bracket (:func:`pitrepro.sim.tools.bracket_ring` at :data:`GRASP_ROLL`)."""
    from pitrepro.sim.tools import bracket_ring

    return bracket_ring(roll=GRASP_ROLL, friction=friction)


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as an int, or ``ValueError`` naming ``name`` unless it is a non-negative integer (not a bool)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_wire(wire):
    if not isinstance(wire, Wire):
        raise ValueError(f"the rod's shape must be a pitrepro.wire.Wire, got {type(wire).__name__}")
    length = float(wire.length)
    if not (math.isfinite(length) and length > THREAD_PITCH * THREAD_TURNS + 0.01):
        raise ValueError(f"the rod must be finite and longer than its thread plus 10 mm, got length {length!r}")
    if not (np.all(np.isfinite(wire.position)) and np.all(np.isfinite(wire.quaternion))):
        raise ValueError("the rod's pose contains NaN or inf")


# ------------------------------------------------------------------------------------------ the demonstration
#: How far the demonstrator pushes the ring onto the thread's start before turning, m (see :func:`demonstration`).
PUSH_IN = LEAD_IN
#: Duration of the demonstrated screw, s.
SCREW_DURATION = 1.5
#: Duration of the demonstrated slide, s (the default of :func:`demonstration`).
SLIDE_DURATION = 5.0
#: The demonstrator's pause between the slide and the screw, s (the rest the executor's guard finds).
PAUSE = 0.3


def demonstration(wire: Wire | None = None, seed: int = 7, slide_duration: float = SLIDE_DURATION,
                  screw: bool = True, push_in: float = PUSH_IN) -> Demo:
    """The noisy demonstration on the rod's shape at its home pose: slide, pause :data:`PAUSE`, screw
    :data:`THREAD_TURNS` turns at :data:`THREAD_PITCH` in :data:`SCREW_DURATION` (``screw=False``: no screw),
    hold 0.3 s;
    ``seed`` draws the sensor noise.

    The demonstrator presses the ring onto the thread as the turning starts: the slide ends ``push_in`` past the
    thread's start and the screw's advance of ``THREAD_TURNS * THREAD_PITCH`` follows (the demonstration's curve
    is the rod's, extended straight by ``push_in`` at its free end). What the robot then executes, the same
    press, is what makes the ring catch the thread's lead-in (:data:`LEAD_IN`) even when the phase of the slide
    ends early; the thread itself stops the ring at its end (the remaining ``push_in`` is a preload on the end
    stop).
    """
    from pitrepro.wire import Line

    wire = wire_rod() if wire is None else wire
    _check_wire(wire)
    if not (math.isfinite(push_in) and 0.0 <= push_in <= 0.01):
        raise ValueError(f"push_in must be in [0, 0.01] m, got {push_in!r}")
    if screw:
        params = RingDemoParameters(slide_duration=slide_duration, pause=PAUSE, screw_turns=THREAD_TURNS,
                                    thread_pitch=THREAD_PITCH, screw_duration=SCREW_DURATION, hold=0.3, seed=seed)
        if push_in > 0:
            wire = Wire(list(wire.segments) + [Line(push_in)], wire.position, wire.quaternion)
    else:
        params = RingDemoParameters(slide_duration=slide_duration, pause=0.0, screw_turns=0.0, screw_duration=0.5,
                                    hold=0.2, seed=seed)
    return ring_on_wire_demo(params, wire=wire)


def demonstration_policy(wire: Wire | None = None, seed: int = 7, slide_duration: float = 5.0,
                         screw: bool = True) -> InvariantPolicy:
    """The invariant policy of :func:`demonstration`."""
    demo = demonstration(wire, seed, slide_duration, screw)
    return InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)


@functools.lru_cache(maxsize=4)
def _default_demo(seed: int):
    """The demonstration and policy on the default rod (cached per process: every trial uses the same one)."""
    demo = demonstration(seed=seed)
    return demo, InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)


# ------------------------------------------------------------------------------------------ world and measurement
def build_world(scenario: WireScenario, seed: int = 0, visual_shapes: bool = True):
    """The FR3 with the ring threaded at arc length 0 on the placed rod; returns ``(world, rod)``.

    ``visual_shapes=False``: without the robot's meshes (:class:`pitrepro.sim.world.WorldConfig`), for a run that
    is not drawn."""
    from pitrepro.sim import fr3
    from pitrepro.sim.world import World, WorldConfig

    seed = check_seed(seed)
    world = World(WorldConfig(tool=ring_tool(scenario.tool_friction), seed=seed, visual_shapes=visual_shapes))
    try:
        kwargs = {}
        if scenario.thread:
            from pitrepro.sim.thread import ThreadSpec

            kwargs["thread"] = ThreadSpec(pitch=THREAD_PITCH, turns=THREAD_TURNS, seat_tolerance=SEAT_TOLERANCE,
                                          stiffness=THREAD_STIFFNESS, capture_depth=CAPTURE_WINDOW,
                                          chamfer=LEAD_IN, capture_angle=CAPTURE_ANGLE, flank_stop=True)
        rod = world.add_rod(scenario.rod_wire(), radius=scenario.rod_radius, **kwargs)
        wire = rod.wire
        dq = Q.from_rotation_vector(np.radians(np.asarray(scenario.rod_rotation_deg, dtype=float)))
        rod.set_pose(np.asarray(wire.position) + np.asarray(scenario.rod_translation, dtype=float),
                     Q.multiply(dq, wire.quaternion))
        start = rod.current_wire().frame(0.0)
        for attempt, q_start in enumerate((Q_START, fr3.HOME_Q[:6].tolist() + [Q_START[6]])):
            try:
                world.reset_tcp(*start, actual=True, q_start=q_start, max_iterations=600)
                break
            except ValueError:
                if attempt == 1:
                    raise
        if scenario.bushing is not None:  # the ring is a bushing: its law's stability checked on the arm here
            world.add_bushing(rod, scenario.bushing)
    except BaseException:
        world.close()
        raise
    return world, rod


_qmul, _qrot = Q.compiled_qmul, Q.compiled_qrot


@kernel
def _nearest(curve, point, lo, hi):
    """Index in ``[lo, hi)`` of the row of ``curve (N, 3)`` nearest to ``point`` (the first of equal distances,
    the first NaN if any). The squared distance is summed as ``(dx² + dz²) + dy²``: the order in which the
    interpreted version (an einsum) summed it, so that the committed results did not move."""
    best, best_d2 = lo, math.inf
    for i in range(lo, hi):
        dx, dy, dz = curve[i, 0] - point[0], curve[i, 1] - point[1], curve[i, 2] - point[2]
        d2 = (dx * dx + dz * dz) + dy * dy
        if d2 != d2:
            return i
        if d2 < best_d2 or i == lo:
            best, best_d2 = i, d2
    return best


@kernel
def _ring_on_rod(ring_p, ring_q, pos, orn, inertial, curve, frames_q, index, window):
    """:meth:`RingOnRod.__call__`'s arithmetic: the curve sample nearest to the ring and the ring's twist about
    the rod (rad) and tilt of its axis (deg) there. ``ring_q`` ``(w, x, y, z)``; ``pos, orn`` the rod's base as
    PyBullet reports it (``orn`` ``(x, y, z, w)``), ``inertial`` ``(has one, position, quaternion)`` of its
    centre-of-mass frame in the body frame; ``curve`` and ``frames_q`` the rod's samples in its body frame."""
    # the rod's body frame (what RingOnRod.rod_pose computes)
    rod_q = (orn[3], orn[0], orn[1], orn[2])
    rod_p = pos
    has_inertial, ip, iq = inertial
    if has_inertial:
        rod_q = _qmul(rod_q, (iq[0], -iq[1], -iq[2], -iq[3]))
        d = _qrot(rod_q, ip)
        rod_p = (pos[0] - d[0], pos[1] - d[1], pos[2] - d[2])
    # the ring's centre in the rod's body frame
    inverse = (rod_q[0], -rod_q[1], -rod_q[2], -rod_q[3])
    local_p = _qrot(inverse, (ring_p[0] - rod_p[0], ring_p[1] - rod_p[1], ring_p[2] - rod_p[2]))
    # the nearest sample, searched near the last one (all samples when found at the window's edge)
    n = curve.shape[0]
    lo, hi = max(index - window, 0), min(index + window + 1, n)
    i = _nearest(curve, local_p, lo, hi)
    if (i == lo and lo > 0) or (i == hi - 1 and hi < n):
        i = _nearest(curve, local_p, 0, n)
    # the ring relative to the rod's frame at the nearest point: twist about x (turns) and tilt of its axis
    frame_q = (frames_q[i, 0], -frames_q[i, 1], -frames_q[i, 2], -frames_q[i, 3])
    w, x, y, z = _qmul(frame_q, _qmul(inverse, ring_q))
    twist = 2.0 * math.atan2(x, w)
    tilt = math.degrees(math.acos(min(max(1.0 - 2.0 * (y * y + z * z), -1.0), 1.0)))
    return i, twist, tilt


class RingOnRod:
    """Where the actual ring is on the (moving) rod: arc length, misalignment, turns about the rod and the thread.

    Called by the episode every ``measure_every`` steps; a local search around the last arc length keeps it cheap.
    """

    def __init__(self, world, rod, samples: int):
        self.world, self.rod = world, rod
        local = rod.wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        self.length = float(local.length)
        self.sigma = np.linspace(0.0, self.length, samples)
        curve, frames_q = local.frame(self.sigma)
        # the rod's samples in its body frame, contiguous float arrays (the kernel's inputs)
        self.curve = np.ascontiguousarray(curve, dtype=float)
        self.frames_q = np.ascontiguousarray(frames_q, dtype=float)
        self.index = 0
        self.window = max(20, samples // 50)
        self.has_thread = getattr(rod, "thread", None) is not None
        inertials = getattr(rod, "inertials", ())
        # the rod's base is reported at its centre of mass: the body frame is that frame times the inverse offset
        self._inertial = None if not inertials else (tuple(map(float, inertials[0][0])),
                                                     tuple(map(float, inertials[0][1])))
        self._inertial_k = (False, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) if self._inertial is None \
            else (True,) + self._inertial

    def rod_pose(self):
        """The rod's body frame in the world as tuples ``(p, q)`` (scalar code: what ``Rod.pose`` computes)."""
        import pybullet as pb

        from pitrepro.execution import qconj, qmul, qrot

        pos, (x, y, z, w) = pb.getBasePositionAndOrientation(self.rod.ids[0], physicsClientId=self.rod.client)
        q = (w, x, y, z)
        if self._inertial is None:
            return pos, q
        ip, iq = self._inertial
        q = qmul(q, qconj(iq))
        d = qrot(q, ip)
        return (pos[0] - d[0], pos[1] - d[1], pos[2] - d[2]), q

    def __call__(self, world, t) -> dict:
        ring_p, ring_q = world.tool_pose()
        ring_p, ring_q = tuple(ring_p.tolist()), tuple(ring_q.tolist())
        pos, orn = _pb.getBasePositionAndOrientation(self.rod.ids[0], physicsClientId=self.rod.client)
        i, twist, tilt = _ring_on_rod(ring_p, ring_q, pos, orn, self._inertial_k, self.curve, self.frames_q,
                                      self.index, self.window)
        self.index = i
        arc_length = float(self.sigma[i])
        out = {"arc_length": arc_length, "misalignment_deg": tilt, "twist": twist}
        bushing = getattr(self.rod, "bushing", None)
        if bushing is not None:  # the bore's contact circles at the last step: how hard, how many, how far off
            law = bushing.bushing.law()
            out.update(bushing_normal=float(law.normal.sum()), bushing_contacts=int(law.contact.sum()),
                       bushing_offset=float(law.penetration.min() + bushing.spec.clearance))
        if self.has_thread:
            thread = world.thread_state(self.rod)
            out.update(engaged=bool(thread.engaged), advance=float(thread.advance), turns=float(thread.turns),
                       seated=bool(thread.seated), thread_force=float(thread.axial_force))
        else:
            out.update(engaged=False, advance=0.0, turns=0.0, thread_force=0.0,
                       seated=bool(arc_length >= self.length - self.end_tolerance))
        return out

    end_tolerance = 2e-3


class _Stall:
    """How long the ring has gone without gaining ``distance`` along the rod over its best so far (the ``stuck``
    rule of :class:`stop_rule`, online, and :func:`longest_stall`, over a logged run); on the thread it never
    stalls."""

    def __init__(self, distance: float):
        self.distance = distance
        self.best = -math.inf  # the longest arc length reached so far, m, and when it was reached
        self.best_t = 0.0

    def update(self, t: float, arc_length: float, engaged: bool) -> float:
        """The stalled time at ``t``, s, after this measurement."""
        if arc_length >= self.best + self.distance or engaged:
            self.best, self.best_t = max(arc_length, self.best), t
        return t - self.best_t


class stop_rule:
    """The wire experiment's stop rule (defined once, here), checked after every period:

    - ``"protective stop: ..."`` is the runner's (:class:`~pitrepro.experiments.episode.ProtectiveStop`): the
      contact force on the ring, averaged over ``force_window``, exceeds ``force_limit``;
    - ``"stuck: ..."``: while the command source has not ended and the ring is not on the thread, its arc
      length along the rod has not grown by ``stall_distance`` over its best so far for ``stall_time`` s: it is
      wedged, or pressing where the thread does not catch it. A failure of its own; it ends a hopeless run early
      (:func:`longest_stall` measures the same in a run that was not stopped);
    - ``"seated"``: the ring is seated on the thread ``hold`` s after the command source ended (the screw may
      tighten it after it first seats, so a run is not cut when the thread first counts it as seated); on a
      rod without a thread, as soon as the ring reaches the end (there is nothing to screw);
    - ``"command ended"``: the command source ended ``linger`` s ago and the ring is not seated.

    Otherwise the episode ends at ``t_max``. ``length`` is the rod's length, m (for the ``stuck`` message).

    The contact force is every force of the rod on the bearing. Without ``world`` it is the episode's
    ``contact_force`` (PyBullet's contact points with the ring's capsules; the thread's forces are external and not
    in it). With ``world`` (as the wire experiment runs it) it is that plus the force laws' (the thread's, and the
    bushing's when the ring is one: :meth:`pitrepro.sim.world.World.law_force`): the rule keeps it per
    period in :attr:`forces` and stops the run as ``"protective stop: ..."`` when its average over
    ``force_window`` exceeds ``force_limit`` (the runner's :class:`~pitrepro.experiments.episode.ProtectiveStop`
    reads only the contact points).
    """

    def __init__(self, scenario: WireScenario, length: float, world=None):
        length = float(length)
        if not (math.isfinite(length) and length > 0):
            raise ValueError(f"length (the rod's, m) must be finite and > 0, got {length!r}")
        self.scenario = scenario
        self.length = length  # the rod's length, m (for the message)
        self.stall = _Stall(scenario.stall_distance)
        self.world = world
        self.forces = []  #: the contact force on the bearing of each period, N
        self._reflex = ProtectiveStop(scenario.force_limit, scenario.force_window).reflex(
            1e-3 if world is None else world.config.dt)

    def __call__(self, step):
        sc = self.scenario
        if self.world is not None:  # the force laws' share of the contact force, and the stop on the sum
            fx, fy, fz = self.world.law_force()
            force = step.contact_force + math.sqrt(fx * fx + fy * fy + fz * fz)
            self.forces.append(force)
            reason = self._reflex(force)
            if reason:
                return reason
        m = step.measurement
        if m is None:
            return None
        seated = bool(m["seated"])
        if seated and (not sc.thread or (step.done_at is not None and step.t - step.done_at >= sc.hold)):
            return "seated"
        if step.done_at is not None:
            return "command ended" if step.t - step.done_at > sc.linger else None
        if self.stall.update(step.t, m["arc_length"], m["engaged"]) > sc.stall_time:
            return (f"stuck: less than {1e3 * sc.stall_distance:g} mm along the rod in {sc.stall_time:g} s, "
                    f"{1e3 * (self.length - m['arc_length']):.1f} mm before the end")
        return None


def longest_stall(run: Run, stall_distance: float = 1e-3) -> float:
    """The longest time (s) the ring went without gaining ``stall_distance`` along the rod over its best so far,
    while off the thread and before the command source ended: what the ``stuck`` rule of :class:`stop_rule`
    compares with ``stall_time``."""
    m = run.measurements
    stall, longest = _Stall(stall_distance), 0.0
    for t, arc, engaged in zip(m["t"], m["arc_length"], m["engaged"]):
        if run.done_at is not None and t > run.done_at:
            break
        longest = max(longest, stall.update(t, arc, engaged))
    return float(longest)


def bends(wire: Wire) -> list:
    """The arc-length spans ``[(start, end), ...]`` (m) of the rod's bent segments (its arcs)."""
    from pitrepro.wire import Arc

    spans, s0 = [], 0.0
    for seg in wire.segments:
        if isinstance(seg, Arc):
            spans.append((s0, s0 + float(seg.length)))
        s0 += float(seg.length)
    return spans


#: Normal force of the bore's circles (N, summed) above which a stalled bushing counts as wedged rather than
#: merely stopped: a few times the ring's weight (0.2 kg), which the bore carries when the bearing only rests.
WEDGE_FORCE = 10.0


def mechanism(run: Run, scenario: WireScenario, failure) -> dict:
    """Where and why a run ended, read from the run: ``{"where_m", "in_bend", "why"}``.

    ``where_m`` is the arc length the bearing reached (m), ``in_bend`` whether that is on one of the rod's arcs
    (:func:`bends`), ``why`` one of ``"seated"``; ``"wedged"`` (stalled off the thread in two-point contact,
    its bore's normal forces above :data:`WEDGE_FORCE` and rising over the stall, with no advance);
    ``"stalled"`` (stalled without that); ``"left the rod"`` (the bore's every circle beyond the rod's radius
    from its axis); ``"protective stop"``; ``"joint limit"``; ``"torque limit"``; ``"diverged"``; ``"short of
    the end"`` or ``"t_max"`` (the command ended, or time ran out, with the bearing neither wedged nor seated).
    """
    m = run.measurements
    arc = float(m["arc_length"][-1]) if len(m.get("arc_length", ())) else 0.0
    spans = run.info.get("bends") or bends(scenario.rod_wire())
    where = {"where_m": arc, "in_bend": bool(any(a <= arc <= b for a, b in spans))}
    kind = failure_kind(failure)
    if kind is None:
        return {**where, "why": "seated"}
    normal = np.asarray(m.get("bushing_normal", np.zeros(len(m["t"]))), dtype=float)
    contacts = np.asarray(m.get("bushing_contacts", np.zeros(len(m["t"]))), dtype=float)
    offset = np.asarray(m.get("bushing_offset", np.zeros(len(m["t"]))), dtype=float)
    if len(offset) and offset[-1] > scenario.rod_radius:
        return {**where, "why": "left the rod"}
    if kind in ("stuck", "short of the end", "t_max") and len(normal):
        # the stall: the measurements since the bearing last gained stall_distance along the rod
        t, arcs = np.asarray(m["t"]), np.asarray(m["arc_length"])
        start = int(np.nonzero(arcs < arcs[-1] - scenario.stall_distance)[0][-1]) + 1 \
            if np.any(arcs < arcs[-1] - scenario.stall_distance) else 0
        stall = slice(start, len(t))
        half = start + max(1, (len(t) - start) // 2)
        rising = normal[half:].mean() >= normal[start:half].mean() if half < len(t) else True
        if (t[-1] - t[start] >= 0.5 * scenario.stall_time and np.median(contacts[stall]) >= 2
                and np.median(normal[stall]) > WEDGE_FORCE and rising):
            return {**where, "why": "wedged"}
        if kind == "stuck":
            return {**where, "why": "stalled"}
    return {**where, "why": kind}


def judge(run: Run, scenario: WireScenario) -> dict:
    """Success as defined for the wire experiment (module docstring), why not, the time to seat and the turns.

    The contact force of the run (``contact_force``, and the protective stop of :class:`stop_rule`) is every force
    of the rod on the bearing: the bushing's and the thread's (helix, end stop, flank stop). ``thread_force_peak_N``
    reports the largest magnitude of the thread's axial force over the measured samples (every ``measure_every``
    steps); it does not enter success. ``mechanism_where_m``, ``mechanism_in_bend`` and ``mechanism_why`` say
    where along the rod and why the run ended (:func:`mechanism`).
    """
    from pitrepro.sim import fr3

    m = run.measurements
    turns = np.unwrap(m["twist"]) if len(m["twist"]) else np.zeros(1)
    seated = run.ended == "seated" or (run.ended == "t_max" and len(m["seated"]) > 0 and bool(m["seated"][-1]))
    inside = bool(np.all(run.q >= fr3.JOINT_LIMITS_LOWER) and np.all(run.q <= fr3.JOINT_LIMITS_UPPER))
    failure = None
    if not seated:
        failure = run.ended if run.ended != "t_max" else "not seated before t_max"
        if run.ended.startswith("simulation diverged"):  # the physics blew up: a failure of its own, named
            failure = "diverged: " + run.ended[len("simulation diverged: "):]
        if run.ended == "command ended":
            failure = f"command ended {1e3 * (scenario_length(run) - m['arc_length'][-1]):.1f} mm before the end"
    elif not inside:
        failure = "joint limit"
    elif bool(run.saturated.any()):
        failure = "torque limit"
    seated_at = np.asarray(m["seated"], dtype=bool)
    engaged = np.asarray(m["engaged"], dtype=bool)
    engaged_at = float(m["t"][int(np.argmax(engaged))]) if engaged.any() else None
    before = run.contact_force[run.t < engaged_at] if engaged_at is not None else run.contact_force
    return {
        "success": failure is None,
        "failure": failure,
        "time_to_seat_s": float(m["t"][int(np.argmax(seated_at))]) if seated and seated_at.any() else None,
        "engaged_at_s": engaged_at,
        "slide_contact_force_p99_N": float(np.percentile(before, 99)) if len(before) else 0.0,
        "slide_contact_force_peak_N": float(before.max()) if len(before) else 0.0,
        "arc_length_reached_m": float(m["arc_length"][-1]),
        "rod_length_m": scenario_length(run),
        "turns_executed": float((turns[-1] - turns[0]) / (2 * math.pi)),
        # the ring's position along the helix in turns from the thread's start (the thread state), and the
        # executed turn about the rod over the run against the demonstrated THREAD_TURNS
        "screw_turns": float(m["turns"][-1]) if len(m["turns"]) else 0.0,
        "screw_error_deg": float(360.0 * ((turns[-1] - turns[0]) / (2 * math.pi) - THREAD_TURNS)),
        "thread_advance_m": float(m["advance"][-1]),
        "thread_force_peak_N": float(np.max(np.abs(m["thread_force"]))) if len(m["thread_force"]) else 0.0,
        "misalignment_max_deg": float(np.max(m["misalignment_deg"])),
        "longest_stall_s": longest_stall(run, scenario.stall_distance),
        **{f"mechanism_{k}": v for k, v in mechanism(run, scenario, failure).items()},
    }


#: The kinds of failure :func:`judge` (and the sweep's recorded errors) report, by the start of the reason.
FAILURE_KINDS = {"diverged": "diverged", "command ended": "short of the end", "stuck": "stuck", "protective stop": "protective stop",
                 "simulation diverged": "diverged", "SimulationDiverged": "diverged", "torque limit": "torque limit",
                 "joint limit": "joint limit", "not seated before t_max": "t_max", "left_workspace": "left workspace"}


def failure_kind(failure) -> str | None:
    """The kind of a failure reason (:data:`FAILURE_KINDS`; ``None`` for a success, ``"other"`` if unknown)."""
    if failure is None or failure == "":
        return None
    for start, kind in FAILURE_KINDS.items():
        if str(failure).startswith(start):
            return kind
    return "other"


def scenario_length(run: Run) -> float:
    return float(run.info["rod_length_m"])


# ------------------------------------------------------------------------------------------ runs
def executor_params(policy: InvariantPolicy, base: ExecutorParams | None = None) -> ExecutorParams:
    """:data:`EXECUTOR` with a guard at each rest of the demonstration (:func:`pitrepro.execution.rest_phases`).

    The demonstrator paused where the ring met the thread, before screwing. On a moving rod the phase measured by
    projection (Eq. 23) drifts from the ring's true progress: the rod slides through the ring along its own
    tangent, which the ring's pose cannot tell from the ring's own motion. At the guard the executor holds the
    phase and presses on until the ring is stalled on the thread, then screws from there: the contact the
    demonstration paused at re-synchronises the phase.
    """
    from pitrepro.execution import rest_phases

    return dataclasses.replace(EXECUTOR if base is None else base, guards=rest_phases(policy))


def run_policy_on_rod(policy: InvariantPolicy, scenario: WireScenario | None = None,
                      aic: AICParameters | None = None, executor: ExecutorParams | None = None, on_frame=None,
                      seed: int = 0) -> Run:
    """Execute ``policy`` (its executor, Sec. II-B) with the AIC on the FR3, the ring threaded on the placed rod.

    Returns
    -------
    Run
        Judged: ``run.summary()`` has ``success``, ``failure``, ``time_to_seat_s`` ...
    """
    source = PolicySource(policy, executor or executor_params(policy))
    return _run(source, scenario, aic or AICParameters(), on_frame, seed)


def run_replay_on_rod(demo: Demo, scenario: WireScenario | None = None, aic: AICParameters | None = None,
                      on_frame=None, seed: int = 0, invariances: bool | None = None) -> Run:
    """Replay the demonstrated world poses (one sample per control period).

    ``aic`` defaults to a constant stiffness (``variable_stiffness=False``, the upper bounds on every axis), the
    usual way a predefined trajectory is executed. ``invariances`` (default: when the AIC has a variable
    stiffness) commands the demonstration's own ν, ω at the replayed sample, so Eqs. 31-33 are driven as the
    demonstration moved.
    """
    aic = aic or AICParameters(variable_stiffness=False)
    invariances = aic.variable_stiffness if invariances is None else invariances
    return _run(ReplaySource(demo.positions, demo.quaternions, demo.dt, invariances=invariances), scenario, aic,
                on_frame, seed)


def _run(source, scenario, aic, on_frame, seed) -> Run:
    scenario = scenario or WireScenario()
    world, rod = build_world(scenario, seed, visual_shapes=on_frame is not None)
    try:
        robot = world.robot
        controller = AdaptiveImpedanceController(aic, robot.torque_limits, robot.dt)
        motion = scenario.motion()
        measure = RingOnRod(world, rod, scenario.curve_samples)
        measure.end_tolerance = scenario.end_tolerance
        stop = stop_rule(scenario, measure.length, world)  # every force on the bearing: contacts, thread, bushing
        run = run_episode(world, source, controller, disturbance=RodDrive(rod, motion, robot.dt) if motion else None,
                          stop=stop, t_max=scenario.t_max, measure=measure,
                          measure_every=scenario.measure_every, contact_bodies=[rod], on_frame=on_frame,
                          frame_every=scenario.frame_every,
                          protective_stop=ProtectiveStop(scenario.force_limit, scenario.force_window))
        forces = np.asarray(stop.forces[:len(run.contact_force)], dtype=float)  # the force on the bearing (the rule's)
        run.contact_force[:len(forces)] = forces
        run.info.update(rod_length_m=measure.length, scenario=scenario, bends=bends(rod.wire))
        if "arc_length" not in run.measurements:  # it ended (diverged) before its first period was measured
            run.measurements = _first_measurement(measure, world)
        run.outcome = judge(run, scenario)
        return run
    finally:
        world.close()


def _first_measurement(measure, world) -> dict:
    """The measurements of a run that ended before its first: the world now, or the ring at the rod's start
    where the world's state is no longer finite."""
    try:
        row = measure(world, world.t)
    except ValueError:
        row = {"arc_length": 0.0, "misalignment_deg": 0.0, "twist": 0.0, "engaged": False, "advance": 0.0,
               "turns": 0.0, "seated": False, "thread_force": 0.0}
    return {"t": np.array([world.t]), **{name: np.array([value]) for name, value in row.items()}}


# ------------------------------------------------------------------------------------------ the conditions
@dataclass(frozen=True)
class TrialSettings:
    """What :func:`run_trial` draws and uses (SI units, degrees)."""

    placement_deg: float = 2.0  #: rotation of the teaching-to-execution error about the clamp, random axis, deg
    placement_mm: float = 2.0  #: shift of the clamp, random direction, mm
    bandwidth: float = 0.5  #: of the operator's motion, Hz
    speed_cap_deg: float = 30.0  #: of the operator's motion, deg/s
    demo_seed: int = 7  #: the one demonstration of every trial
    extra_time: float = 2.0  #: ``t_max`` = the demonstration's duration + this, s
    bushing: BushingSpec | None = None  #: the ring as a bushing (:attr:`WireScenario.bushing`)

    def __post_init__(self):
        for name in ("placement_deg", "placement_mm", "extra_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"TrialSettings.{name} must be finite and >= 0, got {value!r}")
        for name in ("bandwidth", "speed_cap_deg"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"TrialSettings.{name} must be positive and finite, got {value!r}")
        check_seed(self.demo_seed, "TrialSettings.demo_seed")
        if not (self.bushing is None or isinstance(self.bushing, BushingSpec)):
            raise ValueError(f"TrialSettings.bushing must be a BushingSpec or None, got {self.bushing!r}")


def trial_scenario(condition: str, amplitude_deg: float, seed: int,
                   settings: TrialSettings = TrialSettings()) -> WireScenario:
    """The scenario of one trial: the seeded placement error, plus the operator's motion of ``amplitude_deg``
    (conditions ``*_moving``, and ``replay``/``replay_aic`` when ``amplitude_deg > 0``) or a static rotation of
    ``amplitude_deg`` about a seeded axis (``policy_aic_displaced``)."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    seed = check_seed(seed)
    if not isinstance(settings, TrialSettings):
        raise ValueError(f"settings must be a TrialSettings, got {settings!r}")
    amplitude_deg = float(amplitude_deg)
    if not (math.isfinite(amplitude_deg) and 0.0 <= amplitude_deg <= MAX_AMPLITUDE_DEG):
        raise ValueError(f"amplitude_deg must be finite and in [0, {MAX_AMPLITUDE_DEG:g}], got {amplitude_deg!r}")
    rng = np.random.default_rng([seed, 9])
    axis = _unit(rng.normal(size=3))
    shift = _unit(rng.normal(size=3)) * settings.placement_mm * 1e-3
    rotation = settings.placement_deg * axis
    operator = None
    if condition == "policy_aic_displaced":
        rotation = Q.to_rotation_vector(Q.multiply(Q.from_rotation_vector(np.radians(amplitude_deg) * _unit(
            rng.normal(size=3))), Q.from_rotation_vector(np.radians(rotation))))
        rotation = np.degrees(rotation)
    elif amplitude_deg > 0.0:
        from pitrepro.experiments.disturbances import OperatorMotion

        operator = OperatorMotion(amplitude_deg, bandwidth=settings.bandwidth, speed_cap_deg=settings.speed_cap_deg,
                                  rng=np.random.default_rng([seed, 11]))
    demo, _ = _default_demo(settings.demo_seed)
    return WireScenario(rod_rotation_deg=tuple(rotation), rod_translation=tuple(shift), operator=operator,
                        t_max=float(demo.t[-1]) + settings.extra_time, bushing=settings.bushing)


def _unit(v):
    return v / np.linalg.norm(v)


def run_condition(condition: str, amplitude_deg: float, seed: int, settings: TrialSettings = TrialSettings(),
                  on_frame=None, wire: Wire | None = None) -> Run:
    """One judged run of ``condition`` (:data:`CONDITIONS`) at ``amplitude_deg`` with ``seed``; ``wire``: another
    rod shape (the demonstration is then taught on it)."""
    seed = check_seed(seed)
    scenario = trial_scenario(condition, amplitude_deg, seed, settings)
    if wire is None:
        demo, policy = _default_demo(settings.demo_seed)
    else:
        demo = demonstration(wire, seed=settings.demo_seed)
        policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
        scenario = dataclasses.replace(scenario, wire=wire, t_max=float(demo.t[-1]) + settings.extra_time)
    if condition == "replay":
        run = run_replay_on_rod(demo, scenario, AICParameters(variable_stiffness=False), on_frame, seed)
    elif condition in ("replay_aic", "replay_aic_moving"):
        run = run_replay_on_rod(demo, scenario, AICParameters(), on_frame, seed, invariances=True)
    else:
        run = run_policy_on_rod(policy, scenario, AICParameters(), on_frame=on_frame, seed=seed)
    run.info.update(condition=condition, amplitude_deg=float(amplitude_deg), seed=int(seed))
    return run


def run_bushing_cell(condition: str, clearance: float, friction: float, seed: int = 0) -> dict:
    """One run of ``condition`` on the rod at its taught pose with the ring a bushing of radial ``clearance`` (m)
    and friction coefficient ``friction``: a picklable row of the jamming map (:func:`jamming_map`)."""
    spec = BushingSpec(clearance=clearance, friction=friction)
    settings = TrialSettings(placement_deg=0.0, placement_mm=0.0, bushing=spec)
    outcome = run_condition(condition, 0.0, seed, settings).outcome
    return {"condition": condition, "clearance_mm": round(1e3 * clearance, 6), "friction": float(friction),
            "success": bool(outcome["success"]), "mechanism_why": outcome["mechanism_why"],
            "where_m": outcome["mechanism_where_m"]}


def jamming_map(clearances, frictions, conditions=("replay", "replay_aic"), seed: int = 0,
                executor=None, progress: bool | None = None) -> list[dict]:
    """The jamming map: one :func:`run_bushing_cell` per condition, clearance (m) and friction coefficient.

    On the taught rod a run is deterministic (the demonstration and the rod do not depend on ``seed``), so each
    cell is one run. The runs go to ``executor`` (default: :func:`pitrepro.experiments.sweep.default_executor`,
    one worker per core), with a progress bar (:func:`pitrepro.progress.bar`).

    Returns
    -------
    list of dict
        One row per run, in the order clearance, friction, condition.
    """
    from pitrepro.experiments.sweep import default_executor
    from pitrepro.progress import bar

    seed = check_seed(seed)
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        raise ValueError(f"conditions: unknown {unknown}; known: {CONDITIONS}")
    cells = [(name, float(c), float(mu)) for c in clearances for mu in frictions for name in conditions]
    for _, c, mu in cells:  # refused here, before the first run, with the field named
        BushingSpec(clearance=c, friction=mu)
    pool = default_executor() if executor is None else executor
    try:
        futures = [pool.submit(run_bushing_cell, name, c, mu, seed) for name, c, mu in cells]
        return [future.result() for future in bar(futures, desc="jamming map", unit="run", enabled=progress is not False)]
    finally:
        if executor is None:
            pool.shutdown()


def run_trial(condition: str, amplitude_deg: float, seed: int) -> dict:
    """One trial as a flat, picklable dict (for :mod:`pitrepro.experiments.sweep` over any executor); the same
    trial in FAST and full mode (FAST runs fewer of them).

    Returns
    -------
    dict
        ``condition, amplitude_deg, seed`` and :meth:`Run.summary` (``success, failure, time_to_seat_s``,
        contact-force peak and p99, sensor force/torque peaks and p99 in the ring's frame, ...).
    """
    seed = check_seed(seed)
    run = run_condition(condition, amplitude_deg, seed, TrialSettings())
    return {"condition": condition, "amplitude_deg": float(amplitude_deg), "seed": int(seed), **run.summary()}
