"""A screw thread at a rod's free end, onto which the ring tool is screwed (the paper's Fig. 5 mockup).

The thread is a helical constraint written as a force law, not contact geometry. On the thread zone (the last
``pitch * turns`` of the rod) the ring's centre has the advance ``a`` along the thread axis ``t`` and the ring
the turn ``psi`` about it; once the ring is caught, a stiff spring-damper acts on the helix error
``e = a - pitch (psi - psi_0) / (2 pi)`` (the flank's normal force of a frictionless right-handed thread), an
end stop holds it at the thread's end, and a chamfer, a lead-in and a stop at the first flank are options of
:class:`ThreadSpec`. Built so because what the experiments need of a thread (it catches the ring, advances it
at the pitch as it turns, seats it against the end) follows from the law itself, with no flank geometry for
the contact solver.

:func:`force_law` is the law in numpy, one named step per line: read it to see what the thread does. The
simulation runs the same law compiled (:mod:`pitrepro.sim._thread_kernel`, tested against :func:`force_law`)
once per physics step, where the interpreter would cost more than the step. :class:`Thread` applies the forces
to the tool link (the wrist sensor reads them) and their opposites to a driven rod.

Modelling choices and their limits (engagement, flank stop, forces outside PyBullet's contact points, the
explicit force's stability bound): ``docs/departures.md#simulation``.

Usage::

    rod = world.add_rod(wire, radius=0.005, thread=ThreadSpec(pitch=0.005, turns=2.5))
    state = world.thread_state(rod)   # ThreadState(engaged, advance, turns, seated, axial_force, error)
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro.sim import _thread_kernel as _K
from pitrepro.sim._thread_kernel import _BLOCKED_RING, _FAR, _FREE, _locate, _thread_forces


@dataclass(frozen=True)
class ThreadSpec:
    """A thread at the rod's free end (SI units); the law is :func:`force_law`."""

    pitch: float = 0.005  #: advance per turn, m
    turns: float = 2.5  #: turns from the thread's start to its end stop
    stiffness: float = 5e4  #: N/m on the helix error
    damping: float = 20.0  #: N s/m on the helix error rate
    stop_stiffness: float = 2e5  #: N/m of the end stop
    capture_radius: float = 0.003  #: m, ring centre within this distance of the thread axis to engage
    capture_angle: float = 0.35  #: rad, ring axis within this angle of the thread axis to engage
    seat_tolerance: float = 5e-4  #: m, seated when within this of the end stop
    couple_arm: float = 0.01  #: m, half distance between the two forces of the torque couple
    #: m, the ring engages only within this of the thread's first flank (a lead-in); None: anywhere on the thread
    capture_depth: float | None = None
    #: m, the first part of the thread zone is a chamfer: the ring slides over it freely and is caught at its end
    #: (the first full flank, where the helix starts); 0: the helix starts at the zone's start
    chamfer: float = 0.0
    #: a ring not caught at the first flank (tilted beyond ``capture_angle``, off the axis) is pushed back to it
    #: (``stop_stiffness``) while it is within :data:`FLANK_DEPTH` past it and near the axis; caught once the
    #: engagement conditions hold (what it does not stop: ``docs/departures.md#simulation``)
    flank_stop: bool = False

    def __post_init__(self):
        for name in ("pitch", "turns", "stiffness", "stop_stiffness", "capture_radius", "capture_angle",
                     "seat_tolerance", "couple_arm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"ThreadSpec.{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"ThreadSpec.damping must be >= 0, got {self.damping!r}")
        if self.capture_depth is not None and not (isinstance(self.capture_depth, (int, float))
                                                   and math.isfinite(self.capture_depth)
                                                   and 0 < self.capture_depth <= self.length):
            raise ValueError(f"ThreadSpec.capture_depth must be in (0, length], got {self.capture_depth!r}")
        if not (isinstance(self.chamfer, (int, float)) and math.isfinite(self.chamfer)
                and 0.0 <= self.chamfer < self.length - self.seat_tolerance):
            raise ValueError(f"ThreadSpec.chamfer must be in [0, length - seat_tolerance), got {self.chamfer!r}")
        if not isinstance(self.flank_stop, bool):
            raise ValueError(f"ThreadSpec.flank_stop must be a bool, got {self.flank_stop!r}")
        if self.capture_depth is not None and self.chamfer + self.capture_depth > self.length:
            raise ValueError(f"ThreadSpec.chamfer + capture_depth ({self.chamfer!r} + {self.capture_depth!r} m) must "
                             f"not exceed the thread length {self.length!r} m")
        if self.seat_tolerance >= self.length:
            raise ValueError(f"seat_tolerance {self.seat_tolerance} must be below the thread length {self.length}")

    @property
    def length(self) -> float:
        """Length of the thread, ``pitch * turns``, m."""
        return self.pitch * self.turns


@dataclass(frozen=True)
class ThreadState:
    """The ring on the thread at one instant.

    Attributes
    ----------
    engaged : bool
        The ring is on the thread (the helical constraint is active).
    advance : float
        Ring centre along the thread axis from the thread's start, m (``length`` at the end stop; negative
        before the thread).
    turns : float
        Turns of the ring about the thread axis since engagement (0 when not engaged).
    seated : bool
        Engaged and within ``seat_tolerance`` of the end stop: fully screwed on.
    axial_force : float
        Force of the thread (and end stop) on the ring along the thread axis, N (positive toward the free end).
    error : float
        Helix error ``a - pitch * turns`` (m, 0 when not engaged).
    """

    engaged: bool
    advance: float
    turns: float
    seated: bool
    axial_force: float
    error: float


class Tracking(NamedTuple):
    """What the thread remembers between evaluations: the engagement and the ring's unwrapped turn."""

    engaged: bool  #: the ring is caught on the thread
    tracked: bool  #: ``psi`` continues from the previous evaluation (False: the ring came from far away)
    psi: float  #: the ring's turn about the thread axis, unwrapped, rad
    psi_raw: float  #: the same turn in [-pi, pi], as last measured, rad
    psi_0: float  #: the turn at which the helix passes through the thread zone's start (set on engagement), rad


#: Nothing caught, nothing tracked: a thread's tracking when it is made.
UNTRACKED = Tracking(False, False, 0.0, 0.0, 0.0)


class ThreadFrame(NamedTuple):
    """The thread in the rod piece's body frame (SI units; vectors ``(3,)``, quaternion ``(4,)`` (w, x, y, z))."""

    origin: np.ndarray  #: the thread zone's start on the axis, m
    axis: np.ndarray  #: ``t``, unit, toward the free end
    y: np.ndarray  #: unit, normal to ``t``: where the ring's y axis points at the turn ``psi = 0``
    z: np.ndarray  #: ``t x y``
    #: the piece's centre-of-mass frame in its body frame (PyBullet reports a driven piece there); None: static
    com_position: np.ndarray | None = None
    com_quaternion: np.ndarray | None = None


class ThreadLaw(NamedTuple):
    """What :func:`force_law` finds at one instant."""

    where: str  #: "far" (from the thread zone), "free" (near, not caught), "engaged" or "held" (at the first flank)
    state: ThreadState  #: what :meth:`Thread.state` reports
    tracking: Tracking  #: updated, for the next evaluation
    distance: float  #: m from the ring to the zone around the thread in which its turn is tracked ("far" only)
    torque: float  #: N m about ``t`` on the ring
    points: np.ndarray | None  #: ``(2, 3)`` world points where the two forces act on the ring (None: no force)
    forces: np.ndarray | None  #: ``(2, 3)`` the forces on the ring, N (the rod takes their opposites)


#: With ``ThreadSpec.flank_stop``: the stop acts on an uncaught ring only while its centre is at most this far
#: past the first flank, m; a ring found deeper (placed there, or through the stop's spring) is left alone and
#: passes the thread zone uncaught (``docs/departures.md#simulation``).
FLANK_DEPTH = _K.FLANK_DEPTH

#: m: farther than this from the thread zone (before it, after it, off its axis) a ring that is not caught is
#: not tracked and the law stops there (the kernels' literal 0.02).
NEAR = 0.02

#: Bound on the speed (m/s) at which the ring can approach the thread (the FR3's Cartesian limit 3 m/s plus an
#: operator's motion of the rod): while the ring is far, the thread is evaluated only as often as needed.
MAX_APPROACH_SPEED = 5.0


def force_law(spec: ThreadSpec, frame: ThreadFrame, tracking: Tracking, rod_position, rod_quaternion,
              ring_position, ring_quaternion, ring_com, ring_velocity, ring_angular_velocity,
              rod_velocity, rod_angular_velocity) -> ThreadLaw:
    """The thread's force law on the ring, in numpy: the readable reference of the compiled kernels.

    The simulation runs :mod:`pitrepro.sim._thread_kernel` (scalar code on flat records, evaluated before each
    physics step from the state at its start, an explicit force); ``tests/test_thread.py`` checks that it
    computes this.

    Parameters
    ----------
    spec : ThreadSpec
        Pitch, stiffnesses, damping, capture bounds (each one's meaning is on its field).
    frame : ThreadFrame
        Where the thread is on the rod piece.
    tracking : Tracking
        The engagement and the turn after the previous evaluation (:data:`UNTRACKED` at first).
    rod_position : array-like, shape (3,)
    rod_quaternion : array-like, shape (4,), (w, x, y, z)
        The rod piece's pose as PyBullet reports it: its centre-of-mass frame (driven) or body frame (static).
    ring_position : array-like, shape (3,)
    ring_quaternion : array-like, shape (4,), (w, x, y, z)
        The tool link's frame: origin at the ring's centre, x axis the ring's axis.
    ring_com, ring_velocity, ring_angular_velocity : array-like, shape (3,)
        The tool link's centre of mass, its velocity and its angular velocity (world frame).
    rod_velocity, rod_angular_velocity : array-like, shape (3,)
        The rod piece's, at ``rod_position`` (zeros for a static rod).

    Returns
    -------
    ThreadLaw
    """
    p_ring, q_ring, c_ring = (np.asarray(v, dtype=float) for v in (ring_position, ring_quaternion, ring_com))
    v_com, w_ring = np.asarray(ring_velocity, dtype=float), np.asarray(ring_angular_velocity, dtype=float)
    p_rod, q_rod = np.asarray(rod_position, dtype=float), np.asarray(rod_quaternion, dtype=float)
    v_rod_com, w_rod = np.asarray(rod_velocity, dtype=float), np.asarray(rod_angular_velocity, dtype=float)
    length = spec.length  # m, the thread zone, pitch * turns
    lead = spec.pitch / (2.0 * np.pi)  # m/rad, advance per radian of turn
    first = spec.chamfer  # m, the first full flank (the helix starts there)
    catch_end = length if spec.capture_depth is None else first + spec.capture_depth  # m, end of the catch window

    # the thread frame in the world (the rod's body frame: the reported frame times the inverse offset)
    q_body, p_body = q_rod, p_rod
    if frame.com_position is not None:
        q_body = Q.multiply(q_rod, Q.conjugate(frame.com_quaternion))  # the body frame's orientation
        p_body = p_rod - Q.rotate(q_body, frame.com_position)  # the body frame's origin
    R_body = Q.matrix_from_quaternion(q_body)
    t, y_w, z_w = R_body @ frame.axis, R_body @ frame.y, R_body @ frame.z  # thread axis and turn reference
    start = p_body + R_body @ frame.origin  # the thread zone's start

    # the ring's centre in the thread frame
    d = p_ring - start
    a = d @ t  # advance along t, m
    radial = math.sqrt(max(d @ d - a * a, 0.0))  # distance from the axis, m
    if not tracking.engaged and (a < -NEAR or a > length + NEAR or radial > NEAR):
        distance = max(-a - NEAR, a - length - NEAR, radial - NEAR, 0.0)
        return ThreadLaw("far", _untouched(a), tracking._replace(tracked=False), distance, 0.0, None, None)

    # the ring's turn psi about t: its y axis in (y_w, z_w), unwrapped from the previous evaluation
    R_ring = Q.matrix_from_quaternion(q_ring)
    ring_x, ring_y = R_ring[:, 0], R_ring[:, 1]  # the ring's axis and its turn reference
    psi_raw = math.atan2(ring_y @ z_w, ring_y @ y_w)  # rad
    psi = tracking.psi + math.remainder(psi_raw - tracking.psi_raw, 2.0 * np.pi) if tracking.tracked else psi_raw
    aligned = ring_x @ t > math.cos(spec.capture_angle)  # the ring's axis within capture_angle of t

    # engagement: caught in the catch window, on the axis and aligned, wherever the turn is (psi_0 makes e = 0
    # there); released when turned back out past the first flank or pushed off the axis
    engaged, psi_0 = tracking.engaged, tracking.psi_0
    if engaged:
        engaged = not (a < first - spec.capture_radius or radial > 2.0 * spec.capture_radius)
    elif first <= a <= catch_end and radial < spec.capture_radius and aligned:
        engaged, psi_0 = True, psi - 2.0 * np.pi * a / spec.pitch
    tracking = Tracking(engaged, True, psi, psi_raw, psi_0)
    held = (not engaged and spec.flank_stop and first < a <= first + FLANK_DEPTH
            and radial < 2.0 * spec.capture_radius)  # an uncaught ring against the first flank
    if not engaged and not held:
        return ThreadLaw("free", _untouched(a), tracking, 0.0, 0.0, None, None)

    # the axial speed of the ring's centre relative to the rod's material point there (the rod carries its thread)
    v_ring = v_com + np.cross(w_ring, p_ring - c_ring)  # m/s, the ring's centre
    v_rod = v_rod_com + np.cross(w_rod, p_ring - p_rod)  # m/s, the rod's material point at the ring's centre
    a_dot = (v_ring - v_rod) @ t  # m/s
    if held:
        # flank stop: a compressive spring-damper on the depth past the first flank, no torque
        axial = -max(spec.stop_stiffness * (a - first) + spec.damping * a_dot, 0.0)  # N along t
        torque = 0.0
        state = ThreadState(False, a, 0.0, False, axial, 0.0)
    else:
        turns = (psi - psi_0) / (2.0 * np.pi)  # turns since the helix's start
        error = a - spec.pitch * turns  # helix error e, m
        error_rate = a_dot - lead * ((w_ring - w_rod) @ t)  # de/dt, m/s
        flank = spec.stiffness * error + spec.damping * error_rate  # lambda = k e + c de/dt, N (the flank's push)
        stop = max(spec.stop_stiffness * (a - length) + spec.damping * a_dot, 0.0) if a > length else 0.0  # N
        axial = -flank - stop  # N along t: the generalised force of -k e^2 / 2 in a, plus the end stop's
        torque = flank * lead  # N m about t: the generalised force of -k e^2 / 2 in psi
        state = ThreadState(True, a, turns, a >= length - spec.seat_tolerance, axial, error)

    # applied as two forces at ring_position +- arm y_w: half the axial force each, plus the couple +-f z_w
    # whose moment 2 arm f (y_w x z_w) is the torque about t
    arm = spec.couple_arm
    side = np.array([[1.0], [-1.0]])
    points = p_ring + side * arm * y_w
    forces = 0.5 * axial * t + side * (torque / (2.0 * arm)) * z_w
    return ThreadLaw("engaged" if engaged else "held", state, tracking, 0.0, torque, points, forces)


def _untouched(advance: float) -> ThreadState:
    """The state of a ring the thread does not act on."""
    return ThreadState(False, advance, 0.0, False, 0.0, 0.0)


def check(spec, rod_length: float, world) -> None:
    """Raise ``ValueError`` unless ``spec`` is a :class:`ThreadSpec` that fits a rod of ``rod_length`` m and whose
    explicit force law is stable on the world's tool at its time step."""
    if not isinstance(spec, ThreadSpec):
        raise ValueError(f"thread must be a ThreadSpec, got {spec!r}")
    if spec.length >= rod_length:
        raise ValueError(f"the thread ({spec.length} m) must be shorter than the rod ({rod_length} m)")
    if world.tool is not None:
        ratio = max(spec.stiffness, spec.stop_stiffness) * world.config.dt ** 2 / world.tool.mass
        if ratio > 1.0 or spec.damping * world.config.dt / world.tool.mass > 1.0:
            raise ValueError(f"the thread's stiffness/damping are too high for an explicit force on a "
                             f"{world.tool.mass} kg tool at dt={world.config.dt} s (k dt^2 / m = {ratio:.3g} "
                             f"must be <= 1, c dt / m <= 1)")


class Thread:
    """The thread of one rod in one :class:`pitrepro.sim.world.World` (created by ``World.add_rod``)."""

    def __init__(self, world, rod, spec: ThreadSpec):
        check(spec, rod.wire.length, world)
        wire = rod.wire
        self.world, self.rod, self.spec = world, rod, spec
        local = wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        start, end = local.point(wire.length - spec.length), local.point(wire.length)
        axis = (end - start) / np.linalg.norm(end - start)
        y = Q.rotate(local.frame(wire.length - spec.length)[1], np.array([0.0, 1.0, 0.0]))
        y = y - (y @ axis) * axis
        y /= np.linalg.norm(y)
        self._piece = rod.ids[-1]
        inertial = rod.inertials[-1] if rod.inertials else None
        self._moving = inertial is not None  # a driven rod (its base reported at its centre of mass)
        #: the thread frame in the rod's body frame (start point, axis t, reference y, z = t x y) and the
        #: piece's centre-of-mass frame (driven rod)
        self.frame = ThreadFrame(start, axis, y, np.cross(axis, y), *((None, None) if inertial is None else inertial))
        # the kernels' records (pitrepro.sim._thread_kernel.pack): the frame and the spec's numbers (constant),
        # the memory kept between evaluations and the work passed from _locate to _thread_forces
        self._frame, self._params, self._memory, self._work = _K.pack(spec, self.frame)
        self._steps = self._resets = None  # the step of the last evaluation
        self._skip = None  # (step, reset count) before which the ring cannot have reached the thread
        self._values = (False, -math.inf, 0.0, False, 0.0, 0.0)  # the ThreadState's fields, built when asked
        self._state = None
        self._forces = None
        self.force = (0.0, 0.0, 0.0)  #: N, world frame: the thread's force on the tool for the coming step (apply)

    def state(self, fresh: bool = True) -> ThreadState:
        """The state at the current simulation state (evaluated at most once per step).

        ``fresh=False`` (the world's own call before each step): while the ring is far from the thread, it is
        only re-evaluated as often as the ring could have come near (at :data:`MAX_APPROACH_SPEED`), and the
        returned ``advance`` may be that of an earlier step.
        """
        self._update(fresh)
        if self._state is None:
            self._state = ThreadState(*self._values)
        return self._state

    @property
    def tracking(self) -> Tracking:
        """The engagement and the ring's unwrapped turn after the last evaluation."""
        return _K.unpack(self._memory)

    def _update(self, fresh: bool) -> None:
        """:meth:`state` without building the :class:`ThreadState`."""
        world = self.world
        steps, resets = world._steps, world._resets
        if steps != self._steps or resets != self._resets:
            skip = self._skip
            if fresh or skip is None or resets != skip[1] or steps >= skip[0]:
                self._steps, self._resets = steps, resets
                self._skip = None
                self._evaluate()

    def _evaluate(self) -> None:
        world = self.world
        c = world.client
        self._forces = None
        if world.tool_link is None:
            return
        # positional arguments (PyBullet parses keywords at a cost, and these calls are per period): the link's
        # state with its velocity (computeLinkVelocity=1) and forward kinematics (computeForwardKinematics=1)
        pos, orn = p.getBasePositionAndOrientation(self._piece, c)
        ls = p.getLinkState(world.robot_id, world.tool_link, 1, 1, c)
        what, a, distance = _locate(pos, orn, ls[4], ls[5], self._frame, self._params, self._memory, self._work)
        self._state = None
        if what == _FAR:
            self._values = (False, a, 0.0, False, 0.0, 0.0)
            self._skip = (world._steps + int(distance / (MAX_APPROACH_SPEED * world.config.dt)), world._resets)
            return
        if what == _FREE:
            self._values = (False, a, 0.0, False, 0.0, 0.0)
            return
        if self._moving:
            v_rod, w_rod = p.getBaseVelocity(self._piece, c)
        else:
            v_rod = w_rod = (0.0, 0.0, 0.0)
        self._values, self._forces = _thread_forces(ls[4], ls[0], ls[6], ls[7], pos, v_rod, w_rod, self._moving,
                                                    what == _BLOCKED_RING, self._params, self._memory, self._work)

    def apply(self) -> None:
        """Apply the thread's forces for the coming step (called by the world before each physics step)."""
        self._update(False)
        forces = self._forces
        if forces is None:
            self.force = (0.0, 0.0, 0.0)
            return
        point_plus, force_plus, point_minus, force_minus = forces
        self.force = (force_plus[0] + force_minus[0], force_plus[1] + force_minus[1], force_plus[2] + force_minus[2])
        c, world, frame = self.world.client, self.world, p.WORLD_FRAME
        robot, link = world.robot_id, world.tool_link
        # the tool takes the forces, a driven rod their opposites, point by point
        if self.rod.driven:
            piece = self._piece
            p.applyExternalForce(robot, link, force_plus, point_plus, frame, c)
            p.applyExternalForce(piece, -1, (-1.0 * force_plus[0], -1.0 * force_plus[1], -1.0 * force_plus[2]),
                                 point_plus, frame, c)
            p.applyExternalForce(robot, link, force_minus, point_minus, frame, c)
            p.applyExternalForce(piece, -1, (-1.0 * force_minus[0], -1.0 * force_minus[1], -1.0 * force_minus[2]),
                                 point_minus, frame, c)
        else:
            p.applyExternalForce(robot, link, force_plus, point_plus, frame, c)
            p.applyExternalForce(robot, link, force_minus, point_minus, frame, c)
