"""A screw thread at a rod's free end, onto which the ring tool is screwed (the paper's Fig. 5 mockup).

Model
-----
The thread is not contact geometry but a **helical constraint as a force law**, active on the thread zone: the
last ``ThreadSpec.length = pitch * turns`` of the rod (a straight helix along the chord of the wire over that
length; on the demo rod's arc the chord is within ``length^2 / (8 R)`` of the arc). In the thread's frame (its
axis ``t``, pointing to the free end), the ring's centre has the advance ``a`` (m, from the thread's start along
``t``) and the ring has the turn ``psi`` about ``t`` (rad, unwrapped, measured on the ring's y axis). While
engaged, the thread enforces ``a = pitch (psi - psi_0) / (2 pi)`` (right-handed: turning the ring positively
about its x axis, the rod tangent, advances it toward the free end) with a stiff spring-damper on the helix
error ``e = a - pitch (psi - psi_0) / (2 pi)``::

    lambda = stiffness e + damping de/dt,    f_axial = -lambda,    torque_about_t = +lambda pitch / (2 pi)

(the generalised forces of the potential ``stiffness e^2 / 2`` in ``(a, psi)``: the flank's normal force of a
frictionless thread). At the thread's end (``a = length``) an end stop pushes back (``stop_stiffness``), so
that turning further tightens the ring against it. "Seated" is ``a >= length - seat_tolerance`` while engaged.

- **Engagement.** The ring engages when its centre enters the zone (``0 <= a <= length``, or only the lead-in
  ``0 <= a <= capture_depth`` when given: a real thread catches at its start; with a ``chamfer`` the first
  ``chamfer`` m are cut away, the ring slides over them freely and every bound above starts at ``chamfer``,
  the first full flank; with ``flank_stop`` see *The flank stop* below) within
  ``capture_radius`` of the axis and with its x axis within ``capture_angle`` of ``t``; ``psi_0`` is set so
  that the helix error is zero at that moment (the thread catches wherever the ring is). Pushing without turning
  then meets the helix spring; turning at the pitch advances the ring. It disengages when it is turned back out
  of the zone or leaves the axis.
- **The flank stop** (``flank_stop=True``). A ring that is not engaged, whose centre is past the first flank by
  at most :data:`FLANK_DEPTH` (``chamfer < a <= chamfer + FLANK_DEPTH``) and within ``2 capture_radius`` of the
  axis, is pushed back toward the flank by the end stop's law (``stop_stiffness`` on ``a - chamfer``, plus
  damping, compressive only); it is caught as soon as the engagement conditions above hold (for
  ``a <= chamfer + capture_depth``). Its limits, as modelled: a ring farther off the axis than
  ``2 capture_radius``, or found deeper than ``FLANK_DEPTH`` (placed there, or pushed through the stop's spring
  within one step), is not stopped and passes along the thread zone uncaught; a ring pressed against the stop
  deeper than ``capture_depth`` past the flank (between ``chamfer + capture_depth`` and ``chamfer +
  FLANK_DEPTH``) is held there but not caught even when it aligns, until it comes back within
  ``capture_depth``; and the stop acts on the ring's centre along the axis only (no flank contact geometry, no
  torque).
- **Forces** act on the tool link (an axial force at the ring's centre and the torque as a couple of two forces,
  ``applyExternalForce`` in world coordinates), so the wrist sensor reads them (``f_axial`` is along the ring's
  local x); the reaction acts on the rod's last piece when the rod is driven (a static rod takes it implicitly).
  They are external forces, not contacts: PyBullet's contact points (``getContactPoints``, hence a contact-force
  measure such as the episode's ``contact_force`` and a protective stop built on it) do not include them; the
  wrist sensor and ``ThreadState.axial_force`` do.
  They are computed from the state at the start of each step (explicit), which is stable for
  ``stiffness dt^2 < m`` and ``damping dt < m`` with ``m`` the tool's mass (checked when the rod is added; the
  arm behind the tool only adds mass).
- Velocities for the damping are relative to the rod (a driven rod carries its thread with it).

Usage::

    rod = world.add_rod(wire, radius=0.005, thread=ThreadSpec(pitch=0.005, turns=2.5))
    state = world.thread_state(rod)   # ThreadState(engaged, advance, turns, seated, axial_force, error)
"""

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro._jit import kernel


@dataclass(frozen=True)
class ThreadSpec:
    """A thread at the rod's free end (SI units); see the module docstring."""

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
    #: engagement conditions hold (see *The flank stop* in the module docstring for what it does not stop)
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


#: With ``ThreadSpec.flank_stop``: the stop acts on an uncaught ring only while its centre is at most this far
#: past the first flank, m; a ring found deeper (placed there, or through the stop's spring) is left alone and
#: passes the thread zone uncaught (module docstring, *The flank stop*).
FLANK_DEPTH = 2e-3

#: Bound on the speed (m/s) at which the ring can approach the thread (the FR3's Cartesian limit 3 m/s plus an
#: operator's motion of the rod): while the ring is far, the thread is evaluated only as often as needed.
MAX_APPROACH_SPEED = 5.0


@kernel
def _rotate_xyzw(q, v):
    """Rotate the 3-tuple ``v`` by the unit quaternion ``q`` given as PyBullet's ``(x, y, z, w)``."""
    return Q.compiled_qrot((q[3], q[0], q[1], q[2]), v)


@kernel
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def _remainder(x, y):
    """``math.remainder(x, y)`` for finite ``x`` and ``y != 0`` (CPython's algorithm; numba has no
    ``math.remainder``). The IEEE remainder is exact, so this is bit for bit the same."""
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:  # half way: round the quotient to even
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return np.copysign(1.0, x) * r


#: Indices into a thread's memory array (``Thread._memory``, kept between evaluations by the kernels).
_ENGAGED, _HAS_PSI, _PSI, _PSI_RAW, _PSI0 = 0, 1, 2, 3, 4
#: Indices into its work array (from :func:`_locate` to :func:`_thread_forces` in the same evaluation).
_T, _Y, _Z, _ADVANCE, _BLOCKED = 0, 3, 6, 9, 10

#: A thread's params tuple (``Thread._params``): length, capture radius, cos(capture angle), first full flank,
#: end of the catch window, flank stop (0/1), then from ``_PITCH`` on: pitch, stiffness, damping, stop stiffness,
#: seat tolerance, couple arm (the kernels unpack them in this order).
_PITCH = 6

#: What :func:`_locate` found: far from the thread, near it but free, on it (engaged) or held at the first flank.
_FAR, _FREE, _ENGAGED_RING, _BLOCKED_RING = 0, 1, 2, 3


@kernel
def _locate(pos, orn, ring_p, ring_q, frame, params, memory, work):
    """The ring's place on the thread from the rod's reported base pose ``pos, orn`` (xyzw) and the tool link's
    pose ``ring_p, ring_q`` (xyzw): updates the turn tracking and the engagement in ``memory``, writes the thread
    frame and the advance to ``work`` and returns ``(what, advance, distance)``, ``what`` one of ``_FAR``,
    ``_FREE``, ``_ENGAGED_RING``, ``_BLOCKED_RING``, ``distance`` the ring's distance to the zone near the
    thread (``_FAR`` only). ``frame``: the thread frame in the rod's body frame and the centre-of-mass frame
    (``Thread._frame``); ``params``: the spec's numbers (``Thread._params``)."""
    origin, axis, y_ref, z_ref, has_inertial, inertial_position, inertial_conjugate = frame
    length, capture_radius, cos_capture_angle, first, catch_end, flank_stop = params[:6]
    # the rod's body frame: the reported centre-of-mass frame times the inverse offset
    if has_inertial:
        ax, ay, az, aw = orn
        bw, bx, by, bz = inertial_conjugate
        rod_q = (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                 aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)
        offset = _rotate_xyzw(rod_q, inertial_position)
        rod_p = (pos[0] - offset[0], pos[1] - offset[1], pos[2] - offset[2])
    else:
        rod_q = orn
        rod_p = pos
    # the ring's centre in the thread frame: advance a along t, distance from the axis
    t = _rotate_xyzw(rod_q, axis)
    o = _rotate_xyzw(rod_q, origin)
    o = (rod_p[0] + o[0], rod_p[1] + o[1], rod_p[2] + o[2])
    d = (ring_p[0] - o[0], ring_p[1] - o[1], ring_p[2] - o[2])
    a = _dot3(d, t)
    radial = math.sqrt(max(_dot3(d, d) - a * a, 0.0))
    engaged = memory[_ENGAGED] != 0.0
    if not engaged and (a < -0.02 or a > length + 0.02 or radial > 0.02):
        memory[_HAS_PSI] = 0.0  # far from the thread: nothing to track until the ring may have come near
        return _FAR, a, max(-a - 0.02, a - length - 0.02, radial - 0.02, 0.0)
    # the turn psi about t, unwrapped from the last evaluation
    y_w, z_w = _rotate_xyzw(rod_q, y_ref), _rotate_xyzw(rod_q, z_ref)
    ring_y = _rotate_xyzw(ring_q, (0.0, 1.0, 0.0))
    raw = math.atan2(_dot3(ring_y, z_w), _dot3(ring_y, y_w))
    if memory[_HAS_PSI] == 0.0:
        psi = raw
    else:
        psi = memory[_PSI] + _remainder(raw - memory[_PSI_RAW], 2.0 * math.pi)
    memory[_HAS_PSI], memory[_PSI], memory[_PSI_RAW] = 1.0, psi, raw
    aligned = _dot3(_rotate_xyzw(ring_q, (1.0, 0.0, 0.0)), t) > cos_capture_angle
    # engagement: caught on the thread's first part, released when turned out of it or off the axis
    if engaged:
        if a < first - capture_radius or radial > 2.0 * capture_radius:
            engaged = False
    elif first <= a <= catch_end and radial < capture_radius and aligned:
        engaged = True
        memory[_PSI0] = psi - 2.0 * math.pi * a / params[_PITCH]
    memory[_ENGAGED] = 1.0 if engaged else 0.0
    blocked = (not engaged and flank_stop != 0.0 and first < a <= first + FLANK_DEPTH
               and radial < 2.0 * capture_radius)
    if not engaged and not blocked:
        return _FREE, a, 0.0
    for i in range(3):
        work[_T + i], work[_Y + i], work[_Z + i] = t[i], y_w[i], z_w[i]
    work[_ADVANCE] = a
    return (_BLOCKED_RING if blocked else _ENGAGED_RING), a, 0.0


@kernel
def _thread_forces(ring_p, com, v_com, w_ring, rod_com, v_rod, w_rod, moving, blocked, params, memory, work):
    """The thread's force law on the ring found engaged or held by :func:`_locate` (whose ``work`` it reads).

    ``com, v_com, w_ring``: the tool link's centre of mass, its velocity and angular velocity; ``rod_com, v_rod,
    w_rod``: the rod piece's (``moving`` False: a static rod, the velocities are zero). Returns the state
    ``(engaged, advance, turns, seated, axial_force, error)`` and the forces to apply, ``(point_plus,
    force_plus, point_minus, force_minus)`` on the tool (the rod takes their opposites): the axial force at the
    ring's centre, half at each of the couple's two points, plus the couple's ``+-f z_w``.
    """
    length, first = params[0], params[3]
    pitch, stiffness, damping, stop_stiffness, seat_tolerance, arm = params[6:12]
    t = (work[_T], work[_T + 1], work[_T + 2])
    y_w = (work[_Y], work[_Y + 1], work[_Y + 2])
    z_w = (work[_Z], work[_Z + 1], work[_Z + 2])
    a = work[_ADVANCE]
    # velocities of the ring's centre and of the rod's material point there, relative, along t
    r = (ring_p[0] - com[0], ring_p[1] - com[1], ring_p[2] - com[2])
    v_ring = (v_com[0] + w_ring[1] * r[2] - w_ring[2] * r[1], v_com[1] + w_ring[2] * r[0] - w_ring[0] * r[2],
              v_com[2] + w_ring[0] * r[1] - w_ring[1] * r[0])
    if moving:
        q = (ring_p[0] - rod_com[0], ring_p[1] - rod_com[1], ring_p[2] - rod_com[2])
        v_rod = (v_rod[0] + w_rod[1] * q[2] - w_rod[2] * q[1], v_rod[1] + w_rod[2] * q[0] - w_rod[0] * q[2],
                 v_rod[2] + w_rod[0] * q[1] - w_rod[1] * q[0])
    a_dot = _dot3(v_ring, t) - _dot3(v_rod, t)
    if blocked:  # not caught: the ring's own thread meets the first flank and cannot pass it
        axial = -max(stop_stiffness * (a - first) + damping * a_dot, 0.0)
        torque = 0.0
        state = (False, a, 0.0, False, axial, 0.0)
    else:  # the helix spring-damper lambda = k e + c de/dt on e = a - pitch (psi - psi_0) / (2 pi)
        lead = pitch / (2.0 * math.pi)
        turns = (memory[_PSI] - memory[_PSI0]) / (2.0 * math.pi)
        error = a - pitch * turns
        spin = _dot3(w_ring, t) - _dot3(w_rod, t)
        force = stiffness * error + damping * (a_dot - lead * spin)
        axial = -force
        if a > length:  # end stop (compressive only)
            axial -= max(stop_stiffness * (a - length) + damping * a_dot, 0.0)
        torque = force * lead
        state = (True, a, turns, a >= length - seat_tolerance, axial, error)
    # the axial force half at each point, the torque as a couple of +-f z_w at ring_p +- arm y_w (y x z = t)
    f = torque / (2.0 * arm)
    half = 0.5 * axial
    plus, minus = 1.0, -1.0
    point_plus = (ring_p[0] + plus * arm * y_w[0], ring_p[1] + plus * arm * y_w[1], ring_p[2] + plus * arm * y_w[2])
    force_plus = (half * t[0] + plus * f * z_w[0], half * t[1] + plus * f * z_w[1], half * t[2] + plus * f * z_w[2])
    point_minus = (ring_p[0] + minus * arm * y_w[0], ring_p[1] + minus * arm * y_w[1],
                   ring_p[2] + minus * arm * y_w[2])
    force_minus = (half * t[0] + minus * f * z_w[0], half * t[1] + minus * f * z_w[1],
                   half * t[2] + minus * f * z_w[2])
    return state, (point_plus, force_plus, point_minus, force_minus)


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
        # the thread frame in the rod's body frame (start point, axis t, reference y, z = t x y)
        self._origin, self._axis, self._y = tuple(start.tolist()), tuple(axis.tolist()), tuple(y.tolist())
        self._z = tuple(np.cross(axis, y).tolist())
        self._piece = rod.ids[-1]
        inertial = rod.inertials[-1] if rod.inertials else None
        self._moving = inertial is not None  # a driven rod (its base reported at its centre of mass)
        # the kernels' constant inputs: the thread frame and the centre-of-mass frame (zeros for a static rod),
        # and the spec's numbers (the end of the catching range: the lead-in's or the whole thread's)
        first = spec.chamfer
        self._frame = (self._origin, self._axis, self._y, self._z, self._moving,
                       (0.0, 0.0, 0.0) if inertial is None else tuple(float(v) for v in inertial[0]),
                       (1.0, 0.0, 0.0, 0.0) if inertial is None
                       else tuple(float(v) for v in Q.conjugate(inertial[1])))
        catch_end = spec.length if spec.capture_depth is None else first + spec.capture_depth
        self._params = tuple(float(v) for v in (
            spec.length, spec.capture_radius, math.cos(spec.capture_angle), first, catch_end, spec.flank_stop,
            spec.pitch, spec.stiffness, spec.damping, spec.stop_stiffness, spec.seat_tolerance, spec.couple_arm))
        self._memory = np.zeros(5)  # engaged, psi tracked, psi (unwrapped), its raw value, psi_0 (_locate)
        self._work = np.zeros(11)  # from _locate to _thread_forces
        self._steps = self._resets = None  # the step of the last evaluation
        self._skip = None  # (step, reset count) before which the ring cannot have reached the thread
        self._values = (False, -math.inf, 0.0, False, 0.0, 0.0)  # the ThreadState's fields, built when asked
        self._state = None
        self._forces = None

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
            return
        point_plus, force_plus, point_minus, force_minus = forces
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
