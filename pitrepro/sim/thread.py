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


def _rotate(q, v):
    """Rotate the 3-tuple ``v`` by the unit quaternion ``q`` given as PyBullet's ``(x, y, z, w)``."""
    return Q.qrot((q[3], q[0], q[1], q[2]), v)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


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
        self._inertial = rod.inertials[-1] if rod.inertials else None
        if self._inertial is not None:
            self._inertial_position = tuple(float(v) for v in self._inertial[0])
            self._inertial_conjugate = tuple(float(v) for v in Q.conjugate(self._inertial[1]))
        self._engaged = False
        self._psi = None  # unwrapped turn angle of the last evaluation, and its raw value
        self._psi_raw = 0.0
        self._psi0 = 0.0
        self._key = None
        self._skip = None  # (step, reset count) before which the ring cannot have reached the thread
        self._state = ThreadState(False, -math.inf, 0.0, False, 0.0, 0.0)
        self._forces = None

    # -------------------------------------------------------------------------------------------------- frames
    def _rod_frame(self):
        """Rod body frame (position tuple, xyzw tuple) and its centre of mass (None for a static rod); scalar code
        (called every step)."""
        pos, orn = p.getBasePositionAndOrientation(self._piece, physicsClientId=self.world.client)
        if self._inertial is None:
            return pos, orn, None
        ax, ay, az, aw = orn
        bw, bx, by, bz = self._inertial_conjugate
        body_q = (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                  aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)
        offset = _rotate(body_q, self._inertial_position)
        return (pos[0] - offset[0], pos[1] - offset[1], pos[2] - offset[2]), body_q, pos

    def state(self, fresh: bool = True) -> ThreadState:
        """The state at the current simulation state (evaluated at most once per step).

        ``fresh=False`` (the world's own call before each step): while the ring is far from the thread, it is
        only re-evaluated as often as the ring could have come near (at :data:`MAX_APPROACH_SPEED`), and the
        returned ``advance`` may be that of an earlier step.
        """
        world = self.world
        key = (world._steps, world._resets)
        if key != self._key:
            skip = self._skip
            if fresh or skip is None or key[1] != skip[1] or key[0] >= skip[0]:
                self._key = key
                self._skip = None
                self._evaluate()
        return self._state

    def _evaluate(self) -> None:
        world, spec = self.world, self.spec
        c = world.client
        self._forces = None
        if world.tool_link is None:
            return
        rod_p, rod_q, rod_com = self._rod_frame()
        t = _rotate(rod_q, self._axis)
        o = _rotate(rod_q, self._origin)
        o = (rod_p[0] + o[0], rod_p[1] + o[1], rod_p[2] + o[2])
        ls = p.getLinkState(world.robot_id, world.tool_link, computeLinkVelocity=1, computeForwardKinematics=1,
                            physicsClientId=c)
        ring_p, ring_q = ls[4], ls[5]
        d = (ring_p[0] - o[0], ring_p[1] - o[1], ring_p[2] - o[2])
        a = _dot(d, t)
        radial = math.sqrt(max(_dot(d, d) - a * a, 0.0))
        if not self._engaged and (a < -0.02 or a > spec.length + 0.02 or radial > 0.02):
            self._psi = None  # far from the thread: nothing to track until the ring may have come near
            self._state = ThreadState(False, a, 0.0, False, 0.0, 0.0)
            distance = max(-a - 0.02, a - spec.length - 0.02, radial - 0.02, 0.0)
            self._skip = (world._steps + int(distance / (MAX_APPROACH_SPEED * world.config.dt)), world._resets)
            return
        y_w, z_w = _rotate(rod_q, self._y), _rotate(rod_q, self._z)
        ring_y = _rotate(ring_q, (0.0, 1.0, 0.0))
        raw = math.atan2(_dot(ring_y, z_w), _dot(ring_y, y_w))
        if self._psi is None:
            psi = raw
        else:
            psi = self._psi + math.remainder(raw - self._psi_raw, 2.0 * math.pi)
        self._psi, self._psi_raw = psi, raw
        aligned = _dot(_rotate(ring_q, (1.0, 0.0, 0.0)), t) > math.cos(spec.capture_angle)
        first = spec.chamfer  # the first full flank
        if self._engaged:
            if a < first - spec.capture_radius or radial > 2.0 * spec.capture_radius:
                self._engaged = False
        elif first <= a <= (spec.length if spec.capture_depth is None else first + spec.capture_depth) \
                and radial < spec.capture_radius and aligned:
            self._engaged = True
            self._psi0 = psi - 2.0 * math.pi * a / spec.pitch
        blocked = (not self._engaged and spec.flank_stop and first < a <= first + FLANK_DEPTH
                   and radial < 2.0 * spec.capture_radius)
        if not self._engaged and not blocked:
            self._state = ThreadState(False, a, 0.0, False, 0.0, 0.0)
            return
        # velocities of the ring's centre and of the rod's material point there, relative, along t
        v_com, w_ring = ls[6], ls[7]
        com = ls[0]
        r = (ring_p[0] - com[0], ring_p[1] - com[1], ring_p[2] - com[2])
        v_ring = (v_com[0] + w_ring[1] * r[2] - w_ring[2] * r[1], v_com[1] + w_ring[2] * r[0] - w_ring[0] * r[2],
                  v_com[2] + w_ring[0] * r[1] - w_ring[1] * r[0])
        if rod_com is not None:
            v_rod, w_rod = p.getBaseVelocity(self._piece, physicsClientId=c)
            q = (ring_p[0] - rod_com[0], ring_p[1] - rod_com[1], ring_p[2] - rod_com[2])
            v_rod = (v_rod[0] + w_rod[1] * q[2] - w_rod[2] * q[1], v_rod[1] + w_rod[2] * q[0] - w_rod[0] * q[2],
                     v_rod[2] + w_rod[0] * q[1] - w_rod[1] * q[0])
        else:
            v_rod, w_rod = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        a_dot = _dot(v_ring, t) - _dot(v_rod, t)
        if blocked:  # not caught: the ring's own thread meets the first flank and cannot pass it
            axial = -max(spec.stop_stiffness * (a - first) + spec.damping * a_dot, 0.0)
            self._state = ThreadState(False, a, 0.0, False, axial, 0.0)
            self._forces = (ring_p, t, y_w, z_w, axial, 0.0)
            return
        lead = spec.pitch / (2.0 * math.pi)
        turns = (psi - self._psi0) / (2.0 * math.pi)
        error = a - spec.pitch * turns
        spin = _dot(w_ring, t) - _dot(w_rod, t)
        force = spec.stiffness * error + spec.damping * (a_dot - lead * spin)
        axial = -force
        if a > spec.length:  # end stop (compressive only)
            axial -= max(spec.stop_stiffness * (a - spec.length) + spec.damping * a_dot, 0.0)
        torque = force * lead
        seated = a >= spec.length - spec.seat_tolerance
        self._state = ThreadState(True, a, turns, seated, axial, error)
        self._forces = (ring_p, t, y_w, z_w, axial, torque)

    def apply(self) -> None:
        """Apply the thread's forces for the coming step (called by the world before each physics step)."""
        self.state(fresh=False)
        if self._forces is None:
            return
        ring_p, t, y_w, z_w, axial, torque = self._forces
        arm = self.spec.couple_arm
        f = torque / (2.0 * arm)  # a couple of +-f z_w at ring_p +- arm y_w: torque 2 arm f (y x z = t)
        half = 0.5 * axial
        c, world = self.world.client, self.world
        targets = [(world.robot_id, world.tool_link, 1.0)]
        if self.rod.driven:
            targets.append((self._piece, -1, -1.0))
        for sign_point in (1.0, -1.0):
            point = [ring_p[i] + sign_point * arm * y_w[i] for i in range(3)]
            force = [half * t[i] + sign_point * f * z_w[i] for i in range(3)]
            for body, link, sign in targets:
                p.applyExternalForce(body, link, [sign * v for v in force], point, p.WORLD_FRAME, physicsClientId=c)
