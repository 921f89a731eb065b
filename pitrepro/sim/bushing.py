"""A sliding bearing (a bushing) on a rod, written as a force law on the tool: plain-bearing contact with play.

A bushing of length ``L`` and radial clearance ``c`` on a rod tilts freely by ``2 c / L`` and then touches the
rod at two points, one at each end, on opposite sides; in a bend of radius ``R`` its straight bore holds the
curved rod only if ``c >= L^2 / (16 R)``. A moment on a bushing in two-point contact makes normal forces
``N = M / L`` whose friction ``2 mu N`` resists the slide, so a push at a lateral offset ``a > L / (2 mu)``
wedges it (the drawer rule; Whitney's jamming). All of it hangs on a clearance of a fraction of a millimetre,
which a cage of contact shapes holds only as well as its polygon: the bore is a force law, like the thread's.

The law: ``stations`` contact circles along the bore (its two ends and, evenly between, interior ones: the
middle is where a bend's rod presses). For each, the closest point of the rod's centreline (exact, segment by
segment: lines and circular arcs of a :class:`pitrepro.wire.Wire`) and the circle centre's radial offset
``delta``; beyond the clearance a spring-damper ``N = max(k (delta - c) + b d(delta)/dt, 0)`` pushes the circle
back toward the axis at the rod's surface, and friction opposes the relative sliding there (axial and turning):
an elastic tangential spring while it sticks, bounded by ``mu N`` where it slips (a Coulomb law that holds a
wedged bushing at rest, with no creep). A circle beyond the rod's free end, or deeper than the rod's radius into
the wall, does not touch.

:func:`force_law` is the law in numpy, one named step per line. The simulation runs it compiled
(:mod:`pitrepro.sim._bushing_kernel`, tested against :func:`force_law`) once per physics step: an explicit
force, stable when :func:`check` holds. Modelling choices and sources: the bushing section of the departures.

Usage::

    spec = BushingSpec()
    bushing = Bushing(spec, rod_curve(rod.wire, com_p, com_q), rod.radius, dt)  # a driven piece's inertial
    bushing.evaluate(rod_p, rod_q, tool_p, tool_q, com, v, w, v_rod, w_rod)   # PyBullet's tuples, each period
    force, moment = bushing.wrench()      # on the tool, about its centre of mass; bushing.law(): named
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro.sim import _bushing_kernel as _K
from pitrepro.wire import Arc, Wire


@dataclass(frozen=True)
class BushingSpec:
    """A plain bearing on a 10 mm steel rod (SI units); the law is :func:`force_law`. Sources: the departures."""

    #: m, the bore's length ``L``: two contact circles this far apart along the bushing's axis (tool x)
    length: float = 0.015
    #: m, the radial clearance ``c``: ISO 286 H11/c11 (loose running fit) at 10 mm leaves 0.04-0.13 mm; chosen
    #: near its loose end so that the bushing passes a bend of 0.15 m (``c >= L^2 / (16 R)``)
    clearance: float = 1.25e-4
    #: Coulomb coefficient of the pair (a polyamide bushing on steel, dry), for sticking and slipping alike
    friction: float = 0.3
    #: N/m, normal stiffness of one contact circle (the explicit force's bound: :func:`check`)
    stiffness: float = 4e5
    #: N s/m, normal damping of one contact circle (compressive force only)
    damping: float = 100.0
    #: N/m, the tangential spring of a sticking contact (its stretch is at most ``mu N / k_t``)
    tangential_stiffness: float = 4e5
    #: N s/m, the tangential damping of a sticking contact
    tangential_damping: float = 100.0
    #: contact circles along the bore, evenly from one end to the other (2: the ends only; 3: with the middle,
    #: where the rod presses in a bend)
    stations: int = 3

    def __post_init__(self):
        for name in ("length", "clearance", "friction", "stiffness", "tangential_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"BushingSpec.{name} must be a positive finite number, got {value!r}")
        for name in ("damping", "tangential_damping"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"BushingSpec.{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.stations, int) and not isinstance(self.stations, bool) and self.stations >= 2):
            raise ValueError(f"BushingSpec.stations must be an integer >= 2, got {self.stations!r}")
        if self.clearance >= self.length / 2:
            raise ValueError(f"BushingSpec.clearance ({self.clearance!r} m) must be below half the length "
                             f"({self.length!r} m): small tilts")

    @property
    def free_tilt(self) -> float:
        """``2 c / L``, rad: the tilt at which a bushing on a straight rod first touches at both ends."""
        return 2.0 * self.clearance / self.length

    def bend_clearance(self, radius: float) -> float:
        """``L^2 / (16 R)``, m: the least clearance with which the straight bore holds a rod bent to ``radius``
        (half the sagitta of the arc over the bore's length)."""
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive and finite, got {radius!r}")
        return self.length ** 2 / (16.0 * radius)

    def drawer_offset(self) -> float:
        """``L / (2 mu)``, m: a push along the axis at a larger lateral offset wedges the bushing (drawer rule)."""
        return self.length / (2.0 * self.friction)

    def offsets(self) -> np.ndarray:
        """Positions of the contact circles along the bushing's axis from its centre, m, shape ``(stations,)``."""
        return np.linspace(-0.5 * self.length, 0.5 * self.length, self.stations)


def check(spec: BushingSpec, dt: float, mass: float, inertia: float) -> None:
    """Raise ``ValueError`` unless the explicit law is stable on a body of ``mass`` (kg) and ``inertia`` (kg m^2,
    the least about an axis normal to the bushing's through its centre) at the time step ``dt`` (s).

    A spring ``k`` and damper ``b`` evaluated at the start of a semi-implicit Euler step on an effective mass
    ``m`` are stable when ``k dt^2 / m < 4 - 2 b dt / m`` (``k < m (2 / dt)^2`` undamped). Two circles press in
    parallel and a circle at the end, ``L / 2`` off the centre, sees ``m_end = 1 / (1/m + L^2 / (4 I))``; the
    check keeps a factor of two: ``(k dt^2 + 2 b dt) / m_end <= 1``, for the normal and the tangential pair.
    """
    for name, value in (("dt", dt), ("mass", mass), ("inertia", inertia)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    m_end = 1.0 / (1.0 / mass + spec.length ** 2 / (4.0 * inertia))
    for label, k, b in (("normal", spec.stiffness, spec.damping),
                        ("tangential", spec.tangential_stiffness, spec.tangential_damping)):
        ratio = (k * dt ** 2 + 2.0 * b * dt) / m_end
        if ratio > 1.0:
            raise ValueError(f"the bushing's {label} stiffness/damping are too high for an explicit force on "
                             f"{m_end:.3g} kg at the bore's end, dt={dt} s ((k dt^2 + 2 b dt) / m = {ratio:.3g} "
                             f"must be <= 1)")


class RodCurve(NamedTuple):
    """A rod's centreline in the rod piece's body frame, segment by segment (arrays ``(S,)`` and ``(S, 3)``).

    A segment starts at ``starts[i]`` with the tangent ``tangents[i]``; an arc (``radii[i] > 0``; a line has 0)
    turns toward ``normals[i]`` (its centre is ``starts + radius * normals``) about ``binormals[i]``.
    """

    offsets: np.ndarray  #: arc length of each segment's start, m
    lengths: np.ndarray  #: m
    radii: np.ndarray  #: m (0: a line)
    starts: np.ndarray  #: m
    tangents: np.ndarray  #: unit
    normals: np.ndarray  #: unit, toward an arc's centre
    binormals: np.ndarray  #: unit, ``tangent x normal``
    #: the piece's centre-of-mass frame in its body frame (PyBullet reports a driven piece there); None: static
    com_position: np.ndarray | None = None
    com_quaternion: np.ndarray | None = None

    @property
    def length(self) -> float:
        """The rod's length, m."""
        return float(self.offsets[-1] + self.lengths[-1])


def rod_curve(wire: Wire, com_position=None, com_quaternion=None) -> RodCurve:
    """The centreline of a rod built along ``wire`` (its body frame is the wire's start frame, as
    :class:`pitrepro.sim.scene.Rod`'s), with the piece's centre-of-mass frame of a driven rod."""
    if not isinstance(wire, Wire):
        raise ValueError(f"wire must be a pitrepro.wire.Wire, got {type(wire).__name__}")
    if (com_position is None) != (com_quaternion is None):
        raise ValueError("com_position and com_quaternion must be given together")
    local = wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    offsets = np.concatenate([[0.0], np.cumsum([seg.length for seg in wire.segments])[:-1]])
    starts, frames = local.frame(offsets)
    frames = np.atleast_2d(frames)
    R = Q.matrix_from_quaternion(frames).reshape(-1, 3, 3)
    tangents, normals, binormals, radii = R[:, :, 0].copy(), np.zeros((len(offsets), 3)), R[:, :, 2].copy(), []
    for i, seg in enumerate(wire.segments):
        if isinstance(seg, Arc):
            b = np.array([0.0, -math.sin(seg.bend), math.cos(seg.bend)])  # the bend axis in the segment's frame
            binormals[i] = R[i] @ b
            normals[i] = R[i] @ np.cross(b, [1.0, 0.0, 0.0])
            radii.append(seg.radius)
        else:
            normals[i] = R[i][:, 1]
            radii.append(0.0)
    com = (None, None) if com_position is None else (np.asarray(com_position, float),
                                                     Q.check_unit(com_quaternion, "com_quaternion"))
    return RodCurve(offsets, np.array([seg.length for seg in wire.segments]), np.array(radii),
                    np.atleast_2d(starts), tangents, normals, binormals, *com)


def closest_point(curve: RodCurve, point):
    """The point of the centreline nearest ``point`` (body frame): ``(s, position (3,), tangent (3,))``.

    Each segment's nearest point in closed form (a line: the projection, clipped; an arc: the direction from
    its centre in its plane, clipped to its angle), then the nearest of them.
    """
    point = np.asarray(point, dtype=float)
    best = (math.inf, 0.0, None, None)
    for s0, length, radius, start, t0, n0, b0 in zip(curve.offsets, curve.lengths, curve.radii, curve.starts,
                                                     curve.tangents, curve.normals, curve.binormals):
        if radius == 0.0:  # a line: p(u) = start + u t0
            u = min(max((point - start) @ t0, 0.0), length)
            candidates = [(u, start + u * t0, t0)]
        else:  # an arc: p(phi) = centre + r (sin(phi) t0 - cos(phi) n0), phi = u / r
            centre = start + radius * n0
            w = point - centre
            w = w - (w @ b0) * b0  # in the arc's plane
            phi = math.atan2(w @ t0, -(w @ n0))
            span = length / radius
            if phi < 0.0 and phi + 2.0 * math.pi <= span:
                phi += 2.0 * math.pi
            ends = [(0.0, 0.0), (span, length)]  # (angle, arc length) at the arc's ends
            angles = [(phi, radius * phi)] if 0.0 <= phi <= span else ends  # outside the arc: one of its ends
            candidates = [(u, centre + radius * (math.sin(f) * t0 - math.cos(f) * n0),
                           math.cos(f) * t0 + math.sin(f) * n0) for f, u in angles]
        for u, position, tangent in candidates:
            distance = np.linalg.norm(point - position)
            if distance < best[0]:
                best = (distance, s0 + u, position, tangent)
    return best[1], best[2], best[3]


class BushingLaw(NamedTuple):
    """What :func:`force_law` finds at one instant (``K`` = ``spec.stations``, world frame)."""

    force: np.ndarray  #: ``(3,)`` total force of the rod on the tool, N
    moment: np.ndarray  #: ``(3,)`` its moment about the tool's centre of mass, N m
    contact: np.ndarray  #: ``(K,)`` bool, the circle touches the rod (beyond the clearance, on the rod)
    sliding: np.ndarray  #: ``(K,)`` bool, its friction is at the Coulomb bound ``mu N``
    normal: np.ndarray  #: ``(K,)`` normal force ``N`` of each circle, N
    penetration: np.ndarray  #: ``(K,)`` ``delta - c`` (negative: within the play), m
    arc: np.ndarray  #: ``(K,)`` arc length of each circle's nearest point on the rod, m
    points: np.ndarray  #: ``(K, 3)`` where each circle's force acts (the rod's surface), m
    forces: np.ndarray  #: ``(K, 3)`` each circle's force on the tool (a driven rod takes the opposite), N
    memory: np.ndarray  #: ``(K, 3)`` the stretch of each circle's tangential spring, for the next evaluation, m


def force_law(spec: BushingSpec, curve: RodCurve, rod_radius, memory, rod_position, rod_quaternion,
              tool_position, tool_quaternion, tool_com, tool_velocity, tool_angular_velocity,
              rod_velocity, rod_angular_velocity, dt) -> BushingLaw:
    """The bushing's force law on the tool, in numpy: the readable reference of the compiled kernel.

    Parameters
    ----------
    spec : BushingSpec
    curve : RodCurve
        The rod's centreline in the rod piece's body frame.
    rod_radius : float
        m; the force acts on the rod's surface (friction's moment about the rod's axis).
    memory : array-like, shape (K, 3)
        The stretch of each circle's tangential spring after the previous evaluation (zeros at first).
    rod_position : array-like, shape (3,)
    rod_quaternion : array-like, shape (4,), (w, x, y, z)
        The rod piece's pose as PyBullet reports it: its centre-of-mass frame (driven) or body frame (static).
    tool_position : array-like, shape (3,)
    tool_quaternion : array-like, shape (4,), (w, x, y, z)
        The bushing's frame (the tool link's): origin at its centre, x axis its axis.
    tool_com, tool_velocity, tool_angular_velocity : array-like, shape (3,)
        The tool link's centre of mass, its velocity and its angular velocity.
    rod_velocity, rod_angular_velocity : array-like, shape (3,)
        The rod piece's, at ``rod_position`` (zeros for a static rod).
    dt : float
        s, the period until the next evaluation (the tangential spring stretches by the slip times ``dt``).

    Returns
    -------
    BushingLaw
    """
    p_tool, q_tool, c_tool = (np.asarray(v, dtype=float) for v in (tool_position, tool_quaternion, tool_com))
    v_com, w_tool = np.asarray(tool_velocity, dtype=float), np.asarray(tool_angular_velocity, dtype=float)
    p_rod, q_rod = np.asarray(rod_position, dtype=float), np.asarray(rod_quaternion, dtype=float)
    v_rod_com, w_rod = np.asarray(rod_velocity, dtype=float), np.asarray(rod_angular_velocity, dtype=float)
    memory = np.array(memory, dtype=float).reshape(spec.stations, 3)
    c, k, b, mu = spec.clearance, spec.stiffness, spec.damping, spec.friction
    k_t, b_t = spec.tangential_stiffness, spec.tangential_damping

    # the rod's body frame in the world (the reported frame times the inverse centre-of-mass offset)
    q_body, p_body = q_rod, p_rod
    if curve.com_position is not None:
        q_body = Q.multiply(q_rod, Q.conjugate(curve.com_quaternion))
        p_body = p_rod - Q.rotate(q_body, curve.com_position)
    R_body = Q.matrix_from_quaternion(q_body)
    axis = Q.matrix_from_quaternion(q_tool)[:, 0]  # the bushing's axis
    K = spec.stations
    out = dict(contact=np.zeros(K, bool), sliding=np.zeros(K, bool), normal=np.zeros(K), penetration=np.zeros(K),
               arc=np.zeros(K), points=np.zeros((K, 3)), forces=np.zeros((K, 3)), memory=np.zeros((K, 3)))
    for i, u in enumerate(spec.offsets()):
        centre = p_tool + u * axis  # the contact circle's centre
        s, nearest, tangent = closest_point(curve, R_body.T @ (centre - p_body))
        nearest, tangent = p_body + R_body @ nearest, R_body @ tangent  # in the world
        d = centre - nearest
        along = d @ tangent
        off_rod = (s >= curve.length and along > 0.0) or (s <= 0.0 and along < 0.0)  # beyond the rod's ends
        radial = d - along * tangent
        delta = np.linalg.norm(radial)  # the circle centre's offset from the rod's axis
        out["arc"][i], out["penetration"][i] = s, delta - c
        if off_rod or not (c < delta < c + rod_radius):
            continue  # within the play, off the rod, or not on it at all
        n = radial / delta  # from the rod's axis toward the circle's centre
        point = nearest - rod_radius * n  # the rod's surface where the bore's wall presses
        # the relative velocity of the bore's material point there and the rod's
        v_rel = (v_com + np.cross(w_tool, point - c_tool)) - (v_rod_com + np.cross(w_rod, point - p_rod))
        rate = v_rel @ n  # d(delta)/dt
        normal = max(k * (delta - c) + b * rate, 0.0)  # N, compressive only
        v_slide = v_rel - rate * n  # sliding velocity: axial and turning
        stretch = memory[i] - (memory[i] @ n) * n + v_slide * dt  # the tangential spring, in the contact's plane
        friction = -k_t * stretch - b_t * v_slide
        magnitude, bound = np.linalg.norm(friction), mu * normal
        sliding = magnitude > bound
        if sliding:  # slipping: Coulomb's bound, the spring holding exactly that
            friction = friction * (bound / magnitude)
            stretch = -friction / k_t
        out["contact"][i], out["sliding"][i], out["normal"][i] = True, sliding and normal > 0.0, normal
        out["points"][i], out["forces"][i], out["memory"][i] = point, -normal * n + friction, stretch
    force = out["forces"].sum(axis=0)
    moment = np.cross(out["points"] - c_tool, out["forces"]).sum(axis=0)
    return BushingLaw(force, moment, **out)


class Bushing:
    """One bushing on one rod: the compiled law (:mod:`pitrepro.sim._bushing_kernel`) with its records.

    Parameters
    ----------
    spec : BushingSpec
    curve : RodCurve
    rod_radius : float
        m
    dt : float
        s, the period between evaluations.
    """

    def __init__(self, spec: BushingSpec, curve: RodCurve, rod_radius: float, dt: float):
        if not isinstance(spec, BushingSpec):
            raise ValueError(f"spec must be a BushingSpec, got {spec!r}")
        if not isinstance(curve, RodCurve):
            raise ValueError(f"curve must be a RodCurve, got {type(curve).__name__}")
        self.spec, self.curve, self.rod_radius, self.dt = spec, curve, float(rod_radius), float(dt)
        self._frame, self._segments, self._params, self.memory, self.out = _K.pack(spec, curve, rod_radius, dt)

    def evaluate(self, rod_position, rod_quaternion, tool_position, tool_quaternion, tool_com, tool_velocity,
                 tool_angular_velocity, rod_velocity=(0.0, 0.0, 0.0), rod_angular_velocity=(0.0, 0.0, 0.0)) -> int:
        """The law at one instant from PyBullet's tuples (quaternions ``(x, y, z, w)``; the arguments of
        :func:`force_law` otherwise); returns the number of circles in contact. Read :meth:`wrench`."""
        return _K._bushing_forces(rod_position, rod_quaternion, tool_position, tool_quaternion, tool_com,
                                  tool_velocity, tool_angular_velocity, rod_velocity, rod_angular_velocity,
                                  self._frame, self._segments, self._params, self.memory, self.out)

    def wrench(self) -> tuple:
        """``(force, moment)`` of the last evaluation, tuples ``(3,)``: on the tool (N), about its centre of
        mass (N m); a driven rod takes the opposite of each circle's force at its point (:meth:`law`)."""
        out = self.out
        return (out[0], out[1], out[2]), (out[3], out[4], out[5])

    def law(self) -> BushingLaw:
        """The last evaluation, named."""
        return _K.unpack(self.out, self.memory, self.spec.stations)

    def reset(self) -> None:
        """Forget the tangential springs' stretches (a bushing placed anew)."""
        self.memory[:] = 0.0


def effective_mass(model, q) -> tuple:
    """The arm's effective mass and inertia at its last link's frame (the bushing's), for :func:`check`.

    The operational-space inertia ``Lambda = (J M^-1 J^T)^-1`` of the chain :class:`pitrepro.sim.kinematics.
    ChainModel` at ``q (n,)`` (the tool link merged into the last moving link): ``mass`` is the least effective
    mass along any direction, ``1 / lambda_max(J_v M^-1 J_v^T)``, and ``inertia`` the least about any axis normal
    to the frame's x axis (the bore), ``1 / lambda_max`` of the rotational mobility's block across x. A tool on
    an arm is as heavy as what its joints carry along, far more than the tool alone.

    Returns
    -------
    (mass, inertia) : tuple of float
        kg, kg m^2.
    """
    q = np.asarray(q, dtype=float)
    _, quaternion, jacobian, _, _ = model.state(q, np.zeros_like(q), True)
    mobility = jacobian @ np.linalg.solve(model.mass_matrix(q), jacobian.T)  # J M^-1 J^T, (6, 6)
    R = Q.matrix_from_quaternion(quaternion)
    across = (R.T @ mobility[3:, 3:] @ R)[1:, 1:]  # rotations about the frame's y and z axes
    return 1.0 / float(np.linalg.eigvalsh(mobility[:3, :3])[-1]), 1.0 / float(np.linalg.eigvalsh(across)[-1])


def piece_spans(wire: Wire, piece_shapes: int, max_sag: float, max_length: float) -> np.ndarray:
    """Arc length at which each piece of a rod built by :func:`pitrepro.sim.scene.rod_shapes` starts, ``(P,)``
    (``piece_shapes`` capsules a piece, the capsules cut as :func:`pitrepro.sim.scene.rod_pieces` cuts them)."""
    knots, s0 = [0.0], 0.0
    for seg in wire.segments:  # the knots of scene.rod_pieces, as arc lengths
        step = max_length
        if isinstance(seg, Arc):
            step = min(2.0 * seg.radius * math.acos(max(1.0 - max_sag / seg.radius, -1.0)), max_length)
        n = max(1, int(math.ceil(seg.length / step - 1e-9)))
        knots.extend(s0 + seg.length * np.arange(1, n + 1) / n)
        s0 += seg.length
    return np.array(knots[:-1:piece_shapes])


class RodBushing:
    """The bushing of a :class:`pitrepro.sim.world.World`'s tool on one of its rods (``World.add_bushing``).

    Before each physics step (:meth:`apply`, beside the thread's) it reads the tool link's and one rod piece's
    state, evaluates the compiled law (:class:`Bushing`) and applies each contact circle's force at its point:
    on the tool, and its opposite on a driven piece. The piece is the one the bushing's centre was on at the last
    evaluation (a rod is a chain of pieces with one body frame); the law reads that piece's pose and velocity.

    Attributes
    ----------
    bushing : Bushing
        The law and its last evaluation (:meth:`Bushing.law`).
    force : tuple of float
        ``(3,)`` the total force applied on the tool for the coming step, N (world frame).
    """

    def __init__(self, world, rod, spec: BushingSpec, spans):
        self.world, self.rod, self.spec = world, rod, spec
        inertials = rod.inertials if rod.driven else ()
        curves = [rod_curve(rod.wire, *inertial) for inertial in inertials] or [rod_curve(rod.wire)]
        self.bushing = Bushing(spec, curves[0], rod.radius, world.config.dt)
        # one packed frame per piece (its centre-of-mass frame in the body frame); segments and records shared
        self._frames = [_K.pack(spec, curve, rod.radius, world.config.dt)[0] for curve in curves]
        self._spans = [float(s) for s in spans] if len(curves) > 1 else [0.0]
        self._piece = 0
        self.force = (0.0, 0.0, 0.0)

    def _choose_piece(self) -> int:
        """The piece whose span holds the arc length of the bore's centre at the last evaluation."""
        if len(self._spans) == 1:
            return 0
        out, K = self.bushing.out, self.spec.stations
        arc = out[_K._STATIONS + (K // 2) * _K.STATION_SIZE + _K._ARC]
        piece = 0
        for k, start in enumerate(self._spans):
            if arc >= start:
                piece = k
        return piece

    def apply(self) -> None:
        """Evaluate the law at the current state and apply its forces for the coming step."""
        world, rod = self.world, self.rod
        c, robot, link, frame = world.client, world.robot_id, world.tool_link, p.WORLD_FRAME
        k = self._piece
        piece = rod.ids[k]
        b = self.bushing
        pos, orn = p.getBasePositionAndOrientation(piece, c)
        ls = p.getLinkState(robot, link, 1, 1, c)
        if rod.driven:
            v_rod, w_rod = p.getBaseVelocity(piece, c)
        else:
            v_rod = w_rod = (0.0, 0.0, 0.0)
        touching = _K._bushing_forces(pos, orn, ls[4], ls[5], ls[0], ls[6], ls[7], v_rod, w_rod, self._frames[k],
                                      b._segments, b._params, b.memory, b.out)
        out = b.out
        self.force = (out[0], out[1], out[2])
        if touching:
            driven = rod.driven
            for i in range(self.spec.stations):
                row = _K._STATIONS + i * _K.STATION_SIZE
                if out[row + _K._CONTACT] == 0.0:
                    continue
                point = (out[row + _K._POINT], out[row + _K._POINT + 1], out[row + _K._POINT + 2])
                f = (out[row + _K._STATION_FORCE], out[row + _K._STATION_FORCE + 1],
                     out[row + _K._STATION_FORCE + 2])
                p.applyExternalForce(robot, link, f, point, frame, c)
                if driven:
                    p.applyExternalForce(piece, -1, (-f[0], -f[1], -f[2]), point, frame, c)
        self._piece = self._choose_piece()

    def reset(self) -> None:
        """Forget the tangential springs (a bushing placed anew)."""
        self.bushing.reset()
        self.force = (0.0, 0.0, 0.0)
