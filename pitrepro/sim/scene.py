"""Environment bodies of the PyBullet world: rods built from a :class:`pitrepro.wire.Wire`, boxes, any convex shapes.

Every environment body is made of convex shapes held as **compound shapes in the base of link-less PyBullet
bodies**: ``createCollisionShapeArray`` silently keeps only 16 child shapes, so a body of more shapes is split into
pieces of at most :data:`MAX_SHAPES_PER_PIECE` shapes, one PyBullet body each, all sharing the body frame
(``Body.ids``). Link-less bodies, not one link per shape: every contact with a link of a multibody sets up solver
rows for that multibody's chain as well, which made such a rod slower with the same trajectory.

A body is either **static** (zero mass; :meth:`Body.set_pose` places it by teleporting) or **driven** (a heavy
solid held by one fixed constraint per piece, moved through the dynamics by :meth:`Body.drive_pose` /
:meth:`Rod.drive`, so that contacts see its velocity; see :class:`Body` and :func:`make_body`). Moving a body by
teleporting it during contact gives the solver a penetration instead of a velocity, so the contact forces of a
moving body would come from position correction (``test_a_driven_rod_pushes_the_ring_without_penetration_spikes``
compares both).

Collision margins: capsules are exact in Bullet (the margin is the radius); boxes and cylinders keep their
nominal outer dimensions (Bullet shrinks the core by the margin and adds it back, rounding the edges by the
margin: 1 mm on the bulb's cylinder and on the casing's boxes, measured with a probe sphere in
``tests/test_bulb_ablation.py``). No extra clearance is therefore added to the nominal geometry, but an edge is
a 1 mm round, not a sharp one; see :mod:`pitrepro.sim.world` for the contact parameters.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro.wire import Arc, Line, Wire

#: Largest distance (m) between an arc and the chord of the capsule that replaces it.
DEFAULT_MAX_SAG = 2e-4


@kernel
def _qexp(vx, vy, vz):
    """Unit quaternion (w, x, y, z) of the rotation vector ``(vx, vy, vz)`` (rad); scalar code (hot path)."""
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-8:  # second order: the norm differs from 1 by O(angle^4)
        return (1.0 - angle * angle / 8.0, 0.5 * vx, 0.5 * vy, 0.5 * vz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), vx * s, vy * s, vz * s)


_qmul = Q.compiled_qmul


@kernel
def _rotated(rx, ry, rz, q):
    """``q`` rotated on the left by the rotation vector ``(rx, ry, rz)``: ``exp(r / 2) q`` (Eq. 12)."""
    return _qmul(_qexp(rx, ry, rz), q)


@kernel
def _com_points(position, q, inertials, out):
    """Rows of ``out (n, 3)``: the world points of the pieces' centres of mass ``inertials (n, 3)`` (body frame)
    with the body frame at ``position``, ``q`` (w, x, y, z)."""
    w, x, y, z = q
    for k in range(inertials.shape[0]):
        vx, vy, vz = inertials[k, 0], inertials[k, 1], inertials[k, 2]
        tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
        out[k, 0] = position[0] + vx + w * tx + y * tz - z * ty
        out[k, 1] = position[1] + vy + w * ty + z * tx - x * tz
        out[k, 2] = position[2] + vz + w * tz + x * ty - y * tx


@kernel
def _drive_targets(position, q, v, w, lead, inertials, com_out):
    """One step of :meth:`Body._drive`: the centres of mass at the commanded pose ``position``, ``q`` into
    ``com_out``, and the constraints' target ``lead`` s ahead along the velocity ``v``, ``w`` (see :class:`Body`):
    ``(target position, target quaternion (x, y, z, w))``."""
    _com_points(position, q, inertials, com_out)
    target_q = _qmul(_qexp(w[0] * lead, w[1] * lead, w[2] * lead), q)
    target_p = (position[0] + v[0] * lead, position[1] + v[1] * lead, position[2] + v[2] * lead)
    return target_p, (target_q[1], target_q[2], target_q[3], target_q[0])


@kernel
def _drive_block(place_p, place_q, rotation_vectors, angular_velocities, lead, inertials, targets, coms, poses):
    """:meth:`Rod.drive` (no translation) for rows of rotation vectors and angular velocities at once: row ``k`` of
    ``targets (B, 7)`` the constraints' target (position, quaternion x, y, z, w), of ``coms (B, n, 3)`` the pieces'
    centres of mass and of ``poses (B, 4)`` the commanded body quaternion (w, x, y, z); the arithmetic of
    :func:`_rotated` and :func:`_drive_targets` row by row."""
    for k in range(rotation_vectors.shape[0]):
        q = _rotated(rotation_vectors[k, 0], rotation_vectors[k, 1], rotation_vectors[k, 2], place_q)
        target_p, target_xyzw = _drive_targets(place_p, q, (0.0, 0.0, 0.0), (
            angular_velocities[k, 0], angular_velocities[k, 1], angular_velocities[k, 2]), lead, inertials, coms[k])
        for i in range(3):
            targets[k, i] = target_p[i]
        for i in range(4):
            targets[k, 3 + i] = target_xyzw[i]
            poses[k, i] = q[i]


def _finite3(value, name) -> tuple:
    """Three floats from a sequence of 3 numbers; ValueError for a wrong length, NaN or inf (hot path)."""
    try:
        x, y, z = value
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if not math.isfinite(x + y + z):
        raise ValueError(f"{name} contains NaN or inf: {value!r}")
    return x, y, z


@dataclass
class Body:
    """An environment body: static (kinematic, zero mass) or *driven* (moved through the dynamics).

    A static body is placed with :meth:`set_pose`, which teleports it. A driven body (``driven=True`` when it is
    created) is a solid of its shapes (of :data:`DRIVEN_DENSITY` by default) held by one fixed constraint per
    piece (``createConstraint(JOINT_FIXED)`` to the world); :meth:`drive_pose` moves the constraints' targets,
    so the solver moves the body with a real velocity and contacts see that velocity instead of a penetration.
    Its weight is carried by the hold: :class:`pitrepro.sim.world.World` applies the opposite of it at
    :attr:`com_points` before every step, so the constraints do not sag under it.

    The constraint corrects the fraction ``erp`` (PyBullet's global ``erp``, :attr:`WorldConfig.contact_erp`) of
    its position error per step (a velocity-level correction: the body moves at ``erp / dt`` times its error to
    the target), so a target moving at a constant velocity would be followed a step behind plus ``v dt (1/erp -
    1)``. :meth:`drive_pose` therefore places the target ``lead = dt (1/erp - 1)`` ahead along the commanded
    velocity: the body then reaches the commanded pose at the end of the step, moving at the commanded velocity.

    Attributes
    ----------
    ids : tuple of int
        PyBullet body unique ids of the pieces (at most :data:`MAX_SHAPES_PER_PIECE` shapes each), all with their
        link frame at the body frame.
    client : int
        PyBullet client id.
    name : str
    inertials : tuple
        Per piece, the pose ``(position (3,), quaternion (4,))`` of its centre-of-mass frame in the body frame
        (empty for a static body: the identity). PyBullet reports and resets a base by that frame.
    constraints : tuple of int
        Per piece, the fixed constraint that drives it (empty for a static body).
    lead : float
        ``dt (1/erp - 1)``, s (driven bodies).
    max_force : float
        Largest force (N) and torque (N m) of each driving constraint.
    """

    ids: tuple
    client: int
    name: str = "body"
    meta: dict = field(default_factory=dict)
    inertials: tuple = ()
    constraints: tuple = ()
    lead: float = 0.0
    dt: float = 0.0
    max_force: float = 0.0
    _placed: tuple = field(default=None, init=False, repr=False)
    _last: tuple = field(default=None, init=False, repr=False)
    _placed_tuples: tuple = field(default=None, init=False, repr=False)
    _inertial_array: np.ndarray = field(default=None, init=False, repr=False, compare=False)
    _com_array: np.ndarray = field(default=None, init=False, repr=False, compare=False)
    #: per piece, the world centre of mass at the commanded pose (where the hold carries the weight): rows (3,) of
    #: the array the drive kernels write, so the world, which holds them, reads every update
    com_points: list = field(default=None, init=False, repr=False, compare=False)
    #: the same points as tuples of floats (what the world hands PyBullet each step: a tuple converts faster)
    com_tuples: list = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        self._placed = self.pose()
        self._placed_tuples = (tuple(self._placed[0].tolist()), tuple(self._placed[1].tolist()))
        # the kernels' arrays: the pieces' centres of mass in the body frame (n, 3) and their world points
        self._inertial_array = np.array([[float(v) for v in ip] for ip, _ in self.inertials],
                                        dtype=float).reshape(-1, 3)
        self._com_array = np.zeros((len(self.ids), 3))
        self.com_points = list(self._com_array)
        self.com_tuples = [tuple(row) for row in self._com_array.tolist()]
        if self.driven:
            self._update_com_points(tuple(self._placed[0].tolist()), tuple(self._placed[1].tolist()))

    def _update_com_points(self, position, quaternion) -> None:
        _com_points(position, quaternion, self._inertial_array, self._com_array)
        self.com_tuples = [tuple(row) for row in self._com_array.tolist()]

    @property
    def driven(self) -> bool:
        """True when the body is moved through the dynamics (:meth:`drive_pose`)."""
        return bool(self.constraints)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the body frame: ``position (3,)``, ``quaternion (4,)`` ``(w, x, y, z)``."""
        pos, orn = p.getBasePositionAndOrientation(self.ids[0], physicsClientId=self.client)
        q = Q.from_xyzw(orn)
        if not self.inertials:
            return np.array(pos), q
        ip, iq = self.inertials[0]
        q = Q.multiply(q, Q.conjugate(iq))
        return np.array(pos) - Q.rotate(q, ip), q

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """World velocity of the body frame's origin ``(3,)`` m/s and angular velocity ``(3,)`` rad/s (zeros for a
        static body)."""
        if not self.driven:
            return np.zeros(3), np.zeros(3)
        v, w = (np.array(a) for a in p.getBaseVelocity(self.ids[0], physicsClientId=self.client))
        position, quaternion = self.pose()
        com = position + Q.rotate(quaternion, self.inertials[0][0])
        return v + np.cross(w, position - com), w

    def placed_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose given to the last :meth:`set_pose` (or the creation pose): the reference of motions."""
        return self._placed[0].copy(), self._placed[1].copy()

    def set_pose(self, position, quaternion) -> None:
        """Place the body frame at ``position (3,)``, ``quaternion (4,)`` (w, x, y, z), at rest, by teleporting it.

        Use it to place a body before a run. Moving a body this way during contact teleports it (the solver sees
        a penetration, not a velocity); move a driven body with :meth:`drive_pose` instead. The pose becomes the
        :meth:`placed_pose`.
        """
        position = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(position)):
            raise ValueError("body position contains NaN or inf")
        quaternion = Q.check_unit(quaternion, "body quaternion")
        self._placed = (position.copy(), quaternion.copy())
        self._placed_tuples = (tuple(position.tolist()), tuple(quaternion.tolist()))
        self._last = None
        for k, body in enumerate(self.ids):
            if self.inertials:
                ip, iq = self.inertials[k]
                com_p, com_q = position + Q.rotate(quaternion, ip), Q.multiply(quaternion, iq)
            else:
                com_p, com_q = position, quaternion
            p.resetBasePositionAndOrientation(body, com_p.tolist(), Q.to_xyzw(com_q).tolist(),
                                              physicsClientId=self.client)
            if self.driven:
                p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.client)
        if self.driven:
            self._set_targets(tuple(position.tolist()), tuple(quaternion.tolist()))
            self._update_com_points(tuple(position.tolist()), tuple(quaternion.tolist()))

    def _set_targets(self, position, quaternion) -> None:
        self._set_targets_xyzw(position, (quaternion[1], quaternion[2], quaternion[3], quaternion[0]))

    def _set_targets_xyzw(self, position, xyzw) -> None:
        max_force, client = self.max_force, self.client
        for constraint in self.constraints:  # positional: jointChildPivot, jointChildFrameOrientation, maxForce
            p.changeConstraint(constraint, position, xyzw, max_force, physicsClientId=client)

    def drive_pose(self, position, quaternion, linear_velocity=None, angular_velocity=None) -> None:
        """Drive the body frame to a world pose through the dynamics; call once per step, before stepping.

        Parameters
        ----------
        position : array_like, shape (3,)
        quaternion : array_like, shape (4,)
            Pose of the body frame that it should reach at the end of the coming step (w, x, y, z).
        linear_velocity, angular_velocity : array_like, shape (3,), optional
            World velocity of the body frame's origin (m/s) and angular velocity (rad/s) at that pose; when
            omitted, the difference to the previous call's pose over ``dt`` (zero at the first call).

        Raises
        ------
        ValueError
            If the body is static, or an input has a wrong shape, NaN or inf, or the quaternion is not unit.
        """
        if not self.driven:
            raise ValueError(f"{self.name} is static (created with driven=False): place it with set_pose")
        px, py, pz = _finite3(position, "position")
        qw, qx, qy, qz = quaternion
        qw, qx, qy, qz = float(qw), float(qx), float(qy), float(qz)
        norm = qw * qw + qx * qx + qy * qy + qz * qz
        if not (math.isfinite(norm) and abs(norm - 1.0) < 1e-6):
            raise ValueError(f"quaternion must be a finite unit quaternion, got {quaternion!r}")
        self._drive((px, py, pz), (qw, qx, qy, qz),
                    None if linear_velocity is None else _finite3(linear_velocity, "linear_velocity"),
                    None if angular_velocity is None else _finite3(angular_velocity, "angular_velocity"))

    def _drive(self, position, q, v, w) -> None:
        """:meth:`drive_pose` on checked Python floats: ``position``, ``q`` (unit), ``v``, ``w`` tuples, or None for a
        velocity from the previous call's pose."""
        if v is None or w is None:
            px, py, pz = position
            if self._last is None:
                v_fd, w_fd = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            else:
                (lx, ly, lz), lq = self._last
                v_fd = ((px - lx) / self.dt, (py - ly) / self.dt, (pz - lz) / self.dt)
                d = Q.qmul(q, (lq[0], -lq[1], -lq[2], -lq[3]))  # world-frame increment q q_last^-1
                sign = 1.0 if d[0] >= 0.0 else -1.0
                s = math.sqrt(d[1] * d[1] + d[2] * d[2] + d[3] * d[3])
                scale = 0.0 if s < 1e-15 else sign * 2.0 * math.atan2(s, abs(d[0])) / s / self.dt
                w_fd = (d[1] * scale, d[2] * scale, d[3] * scale)
        self._last = (position, q)
        target_p, target_xyzw = _drive_targets(position, q, v_fd if v is None else v, w_fd if w is None else w,
                                               self.lead, self._inertial_array, self._com_array)
        self.com_tuples = [tuple(row) for row in self._com_array.tolist()]
        self._set_targets_xyzw(target_p, target_xyzw)


@dataclass
class Rod(Body):
    """A rigid rod following a wire; its body frame is the wire's start frame (the clamped end).

    Attributes
    ----------
    wire : pitrepro.wire.Wire
        The rod's shape at its creation pose.
    radius : float
    thread : pitrepro.sim.thread.ThreadSpec or None
        The thread at the free end (see :meth:`pitrepro.sim.world.World.add_rod`).
    """

    wire: Wire | None = None
    radius: float = 0.0
    thread: object = None

    def current_wire(self) -> Wire:
        """The wire at the rod's current pose."""
        position, quaternion = self.pose()
        return self.wire.placed(position, quaternion)

    def rotate_about_clamp(self, rotation_vector) -> None:
        """Place the rod rotated by ``rotation_vector (3,)`` (world axes, rad) about its clamped start point.

        The rotation is relative to the wire's creation pose and the result becomes the rod's placed pose (the
        reference of :meth:`drive`). For a placement before a run: it teleports the rod (see :meth:`Body.set_pose`).
        """
        dq = Q.from_rotation_vector(np.asarray(rotation_vector, dtype=float).reshape(3))
        self.set_pose(self.wire.position, Q.multiply(dq, self.wire.quaternion))

    def drive(self, rotation_vector, angular_velocity=None, translation=None, velocity=None) -> None:
        """Move a driven rod through the dynamics: rotated about its clamp relative to its placed pose.

        Call once per step before ``robot.step()`` with the operator's motion at the *end* of that step.

        Parameters
        ----------
        rotation_vector : array_like, shape (3,)
            Rotation about the clamp (the placed pose's origin), world axes, rad, applied on the left of the
            placed orientation.
        angular_velocity : array_like, shape (3,), optional
            World angular velocity of that rotation, rad/s (default: from the previous call).
        translation, velocity : array_like, shape (3,), optional
            An additional displacement of the clamp, m, and its velocity, m/s (default: no displacement; the
            velocity from the previous call).
        """
        place_p, place_q = self._placed_tuples
        rx, ry, rz = _finite3(rotation_vector, "rotation_vector")
        if translation is None:
            position = place_p
        else:
            tx, ty, tz = _finite3(translation, "translation")
            position = (place_p[0] + tx, place_p[1] + ty, place_p[2] + tz)
        if not self.driven:
            raise ValueError(f"{self.name} is static (created with driven=False): place it with set_pose")
        if angular_velocity is None or (translation is not None and velocity is None):
            linear, angular = None, None  # both from the previous call
        else:
            angular = _finite3(angular_velocity, "angular_velocity")
            linear = (0.0, 0.0, 0.0) if velocity is None else _finite3(velocity, "velocity")
        self._drive(position, _rotated(rx, ry, rz, place_q), linear, angular)  # q is unit: a product of unit ones


    def drive_rows(self, rotation_vectors, angular_velocities) -> list:
        """:meth:`drive` precomputed for a block of periods: rotation vectors and angular velocities ``(B, 3)``
        (no translation) -> one row per period for :meth:`drive_row` (the same numbers as calling :meth:`drive`
        with each pair)."""
        if not self.driven:
            raise ValueError(f"{self.name} is static (created with driven=False): place it with set_pose")
        r = np.ascontiguousarray(rotation_vectors, dtype=float)
        w = np.ascontiguousarray(angular_velocities, dtype=float)
        if r.ndim != 2 or r.shape[1] != 3 or w.shape != r.shape:
            raise ValueError(f"rotation_vectors and angular_velocities must both have shape (B, 3), got "
                             f"{r.shape}, {w.shape}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(w))):
            raise ValueError("rotation_vectors or angular_velocities contain NaN or inf")
        n = len(self.ids)
        targets, coms, poses = np.empty((len(r), 7)), np.empty((len(r), n, 3)), np.empty((len(r), 4))
        placed = self._placed_tuples
        _drive_block(placed[0], placed[1], r, w, self.lead, self._inertial_array, targets, coms, poses)
        return [(tuple(t[:3]), tuple(t[3:]), c, [tuple(point) for point in ct], tuple(q), placed)
                for t, c, ct, q in zip(targets.tolist(), coms, coms.tolist(), poses.tolist())]

    def drive_row(self, row) -> None:
        """Apply one row of :meth:`drive_rows` for the coming step (as :meth:`drive` would).

        Raises
        ------
        ValueError
            If the rod was placed anew (:meth:`set_pose`) after the row was computed.
        """
        target_p, target_xyzw, coms, com_tuples, q, placed = row
        if placed is not self._placed_tuples:
            raise ValueError(f"{self.name} was placed anew after its drive rows were computed: compute them again")
        self._last = (placed[0], q)
        self._com_array[:] = coms
        self.com_tuples = com_tuples
        self._set_targets_xyzw(target_p, target_xyzw)


def rod_pieces(wire: Wire, max_sag: float = DEFAULT_MAX_SAG, max_length: float = 0.1):
    """Chords of a wire, in the wire's start frame: ``(starts (K, 3), ends (K, 3))``.

    Arcs are cut so that each chord deviates from the arc by at most ``max_sag``; lines into pieces of at most
    ``max_length`` (long thin capsules give poor contact manifolds).
    """
    if max_sag <= 0 or max_length <= 0:
        raise ValueError(f"max_sag and max_length must be positive, got {max_sag}, {max_length}")
    local = wire.placed((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    knots, s0 = [0.0], 0.0
    for seg in wire.segments:
        if isinstance(seg, Arc):
            step = 2.0 * seg.radius * np.arccos(max(1.0 - max_sag / seg.radius, -1.0))
            step = min(step, max_length)
        else:
            step = max_length
        n = max(1, int(np.ceil(seg.length / step - 1e-9)))
        knots.extend(s0 + seg.length * np.arange(1, n + 1) / n)
        s0 += seg.length
    points = local.point(np.array(knots))
    return points[:-1], points[1:]


def _quaternion_z_to(direction):
    """Quaternion (w, x, y, z) rotating the z axis onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    d = direction / np.linalg.norm(direction)
    c = float(z @ d)
    if c < -1.0 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


#: Child shapes per PyBullet body (``createCollisionShapeArray`` silently drops any beyond 16).
MAX_SHAPES_PER_PIECE = 16

_GEOMETRY = {"capsule": p.GEOM_CAPSULE, "cylinder": p.GEOM_CYLINDER, "box": p.GEOM_BOX, "sphere": p.GEOM_SPHERE}


#: Density of steel, kg/m^3.
STEEL_DENSITY = 7850.0
#: Default density of driven bodies, kg/m^3: 100 times steel. A driven body is held by hard constraints, so it
#: follows its drive whatever its mass and its weight is carried by the hold (:class:`Body`); its mass is only
#: seen by the solver, which converges in far fewer iterations on a body much heavier than the tool touching it
#: (the constraints and the contacts on a light body held rigidly need the whole iteration cap).
DRIVEN_DENSITY = 100.0 * STEEL_DENSITY
#: Default force (N) and torque (N m) cap of the constraints that drive a body.
DEFAULT_DRIVE_FORCE = 1000.0


def mass_properties(shapes, density: float):
    """Mass, centre of mass and principal inertia of solid ``shapes`` of uniform ``density`` (kg/m^3).

    Parameters
    ----------
    shapes : list of (kind, dims, position, quaternion)
        As for :func:`create_compound_bodies`; overlaps (the end spheres shared by neighbouring capsules) are
        counted twice, a small excess for thin rods.
    density : float

    Returns
    -------
    mass : float
    com : ndarray, shape (3,)
        In the shapes' frame.
    principal : ndarray, shape (4,)
        Quaternion ``(w, x, y, z)`` of the principal axes in the shapes' frame.
    moments : ndarray, shape (3,)
        Principal moments of inertia about the centre of mass, kg m^2.
    """
    if not (np.isfinite(density) and density > 0):
        raise ValueError(f"density must be positive, got {density}")
    masses, centres, tensors = [], [], []
    for kind, dims, position, quaternion in shapes:
        if kind == "capsule":
            r, length = dims
            m_cyl, m_caps = density * np.pi * r * r * length, density * 4.0 / 3.0 * np.pi * r ** 3
            axial = m_cyl * r * r / 2 + m_caps * 2 * r * r / 5
            cross = (m_cyl * (length ** 2 / 12 + r * r / 4)
                     + m_caps * (2 * r * r / 5 + length ** 2 / 4 + 3 * length * r / 8))
            m, diagonal = m_cyl + m_caps, (cross, cross, axial)
        elif kind == "cylinder":
            r, length = dims
            m = density * np.pi * r * r * length
            diagonal = (m * (3 * r * r + length ** 2) / 12,) * 2 + (m * r * r / 2,)
        elif kind == "box":
            a, b, c = dims
            m = density * 8 * a * b * c
            diagonal = (m * (b * b + c * c) / 3, m * (a * a + c * c) / 3, m * (a * a + b * b) / 3)
        elif kind == "sphere":
            m = density * 4.0 / 3.0 * np.pi * dims[0] ** 3
            diagonal = (2 * m * dims[0] ** 2 / 5,) * 3
        else:
            raise ValueError(f"unknown shape kind {kind!r}")
        R = Q.matrix_from_quaternion(np.asarray(quaternion, dtype=float))
        masses.append(m)
        centres.append(np.asarray(position, dtype=float))
        tensors.append(R @ np.diag(diagonal) @ R.T)
    masses, centres = np.array(masses), np.array(centres)
    mass = float(masses.sum())
    com = masses @ centres / mass
    tensor = np.zeros((3, 3))
    for m, c, inertia in zip(masses, centres, tensors):
        d = c - com
        tensor += inertia + m * (d @ d * np.eye(3) - np.outer(d, d))
    moments, axes = np.linalg.eigh(tensor)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    return mass, com, Q.quaternion_from_matrix(axes), moments


def _check_shapes(shapes, name):
    if len(shapes) == 0:
        raise ValueError(f"{name}: no shapes")
    for kind, dims, _, _ in shapes:
        if kind not in _GEOMETRY:
            raise ValueError(f"{name}: unknown shape kind {kind!r}")
        if not (np.all(np.isfinite(dims)) and np.all(np.asarray(dims, dtype=float) > 0)):
            raise ValueError(f"{name}: {kind} dimensions must be positive, got {dims}")


def _create_pieces(client, shapes, base_position, base_quaternion, rgba, friction, name, visual, density):
    """PyBullet bodies of at most 16 shapes each; returns ``[(id, inertial or None), ...]``."""
    _check_shapes(shapes, name)
    base_quaternion = np.asarray(base_quaternion, dtype=float)
    base = dict(basePosition=list(map(float, base_position)), baseOrientation=Q.to_xyzw(base_quaternion).tolist())
    pieces = []
    for first in range(0, len(shapes), MAX_SHAPES_PER_PIECE):
        piece = shapes[first:first + MAX_SHAPES_PER_PIECE]
        n = len(piece)
        # every list has an entry per shape; PyBullet reads the ones that the shape type uses
        arrays = dict(shapeTypes=[_GEOMETRY[kind] for kind, _, _, _ in piece],
                      radii=[float(dims[0]) for _, dims, _, _ in piece],
                      lengths=[float(dims[1]) if kind in ("capsule", "cylinder") else 0.0
                               for kind, dims, _, _ in piece],
                      halfExtents=[list(map(float, dims)) if kind == "box" else [0.0, 0.0, 0.0]
                                   for kind, dims, _, _ in piece])
        frames = [list(map(float, position)) for _, _, position, _ in piece]
        orientations = [Q.to_xyzw(np.asarray(quaternion, dtype=float)).tolist() for _, _, _, quaternion in piece]
        col = p.createCollisionShapeArray(collisionFramePositions=frames, collisionFrameOrientations=orientations,
                                          physicsClientId=client, **arrays)
        vis = (p.createVisualShapeArray(visualFramePositions=frames, visualFrameOrientations=orientations,
                                        physicsClientId=client, **arrays) if visual else -1)
        if col < 0 or (visual and vis < 0):
            raise RuntimeError(f"{name}: PyBullet could not create the shapes")
        if density is None:
            inertial = None
            body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                                     physicsClientId=client, **base)
        else:
            mass, com, principal, moments = mass_properties(piece, density)
            inertial = (com, principal)
            body = p.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                                     baseInertialFramePosition=com.tolist(),
                                     baseInertialFrameOrientation=Q.to_xyzw(principal).tolist(),
                                     physicsClientId=client, **base)
            p.changeDynamics(body, -1, localInertiaDiagonal=moments.tolist(), linearDamping=0.0,
                             angularDamping=0.0, physicsClientId=client)
        if visual:
            p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=client)
        p.changeDynamics(body, -1, lateralFriction=friction, spinningFriction=0.0, rollingFriction=0.0,
                         restitution=0.0, physicsClientId=client)
        if len(p.getCollisionShapeData(body, -1, physicsClientId=client)) != n:
            raise RuntimeError(f"{name}: PyBullet kept {len(p.getCollisionShapeData(body, -1, physicsClientId=client))}"
                               f" of {n} shapes")
        pieces.append((body, inertial))
    return pieces


def create_compound_bodies(client, shapes, base_position, base_quaternion, rgba=(0.6, 0.6, 0.65, 1.0),
                           friction=1.0, name="body", visual=True) -> tuple:
    """Fixed link-less bodies holding ``shapes`` as compound shapes, at most 16 per body; returns their ids.

    Parameters
    ----------
    shapes : list of (kind, dims, position, quaternion)
        ``kind`` ``"capsule"`` (dims ``(radius, length)``, axis z), ``"box"`` (dims = half extents ``(3,)``),
        ``"cylinder"`` (``(radius, length)``, axis z) or ``"sphere"`` (``(radius,)``); pose in the body frame,
        quaternion ``(w, x, y, z)``.
    base_position : array_like, shape (3,)
    base_quaternion : array_like, shape (4,)
        Pose of the body frame in the world, ``(w, x, y, z)``.

    Returns
    -------
    tuple of int
        One PyBullet body per :data:`MAX_SHAPES_PER_PIECE` shapes, all with their base at the body frame.
    """
    pieces = _create_pieces(client, shapes, base_position, base_quaternion, rgba, friction, name, visual, None)
    return tuple(body for body, _ in pieces)


def make_body(client, shapes, position, quaternion, *, cls=Body, name="body", rgba=(0.6, 0.6, 0.65, 1.0),
              friction=1.0, driven=False, density=DRIVEN_DENSITY, max_force=DEFAULT_DRIVE_FORCE, dt=1e-3,
              erp=0.2, **attributes) -> Body:
    """An environment body (``cls``, :class:`Body` or a subclass) made of ``shapes`` at a world pose.

    Parameters
    ----------
    shapes, position, quaternion
        As for :func:`create_compound_bodies`.
    driven : bool
        False: static (zero mass, placed by :meth:`Body.set_pose`). True: solid of ``density`` kg/m^3 held by
        fixed constraints of at most ``max_force`` N (and N m) per piece, moved by :meth:`Body.drive_pose`.
    dt, erp : float
        The world's time step and its global ``erp`` (the drive's lead is ``dt (1/erp - 1)``).
    attributes
        Further fields of ``cls`` (e.g. ``wire``, ``radius`` of a :class:`Rod`).
    """
    if driven and not (np.isfinite(max_force) and max_force > 0):
        raise ValueError(f"max_force must be positive, got {max_force}")
    if driven and not (np.isfinite(dt) and dt > 0 and np.isfinite(erp) and 0 < erp <= 1):
        raise ValueError(f"dt must be positive and erp in (0, 1], got {dt}, {erp}")
    pieces = _create_pieces(client, shapes, position, quaternion, rgba, friction, name, True,
                            density if driven else None)
    ids = tuple(body for body, _ in pieces)
    if not driven:
        return cls(ids=ids, client=client, name=name, **attributes)
    quaternion = Q.check_unit(quaternion, f"{name} quaternion")
    constraints = []
    for body, (com, principal) in pieces:
        # the joint frame is the body frame, expressed in the piece's centre-of-mass frame
        inverse = Q.conjugate(principal)
        constraints.append(p.createConstraint(
            body, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0], parentFramePosition=(-Q.rotate(inverse, com)).tolist(),
            childFramePosition=list(map(float, position)), parentFrameOrientation=Q.to_xyzw(inverse).tolist(),
            childFrameOrientation=Q.to_xyzw(quaternion).tolist(), physicsClientId=client))
        p.changeConstraint(constraints[-1], maxForce=float(max_force), physicsClientId=client)
    for i, a in enumerate(ids):  # the pieces overlap at their joints: no contacts between them
        for b in ids[i + 1:]:
            p.setCollisionFilterPair(a, b, -1, -1, 0, physicsClientId=client)
    return cls(ids=ids, client=client, name=name, inertials=tuple(inertial for _, inertial in pieces),
               constraints=tuple(constraints), lead=dt * (1.0 / erp - 1.0), dt=dt, max_force=float(max_force),
               **attributes)


def rod_shapes(wire: Wire, radius: float, max_sag: float = DEFAULT_MAX_SAG, max_length: float = 0.1):
    """Capsule shapes (see :func:`create_compound_bodies`) of a rod of ``radius`` along ``wire``, in its start frame."""
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"rod radius must be positive, got {radius}")
    starts, ends = rod_pieces(wire, max_sag, max_length)
    shapes = []
    for a, b in zip(starts, ends):
        length = float(np.linalg.norm(b - a))
        shapes.append(("capsule", (radius, length), 0.5 * (a + b), _quaternion_z_to(b - a)))
    return shapes


def add_rod(client, wire: Wire, radius: float, friction: float = 1.0, max_sag: float = DEFAULT_MAX_SAG,
            max_length: float = 0.1, rgba=(0.7, 0.7, 0.75, 1.0), **drive) -> Rod:
    """A rod (a chain of capsules) of ``radius`` m following ``wire``; see :class:`Rod`.

    ``drive``: ``driven``, ``density``, ``max_force``, ``dt``, ``erp`` of :func:`make_body` (default static).
    """
    shapes = rod_shapes(wire, radius, max_sag, max_length)
    return make_body(client, shapes, wire.position, wire.quaternion, cls=Rod, name="rod", rgba=rgba,
                     friction=friction, meta={"n_capsules": len(shapes)}, wire=wire, radius=radius, **drive)


def add_box(client, half_extents, position, quaternion=(1.0, 0.0, 0.0, 0.0), friction=1.0,
            rgba=(0.5, 0.5, 0.5, 1.0), **drive) -> Body:
    """A box of ``half_extents (3,)`` m at a world pose (static unless ``driven=True``, see :func:`make_body`)."""
    return make_body(client, [("box", half_extents, (0, 0, 0), (1, 0, 0, 0))], position, quaternion, name="box",
                     rgba=rgba, friction=friction, **drive)


def demo_wire(straight: float = 0.15, arc_length: float = 0.2, arc_radius: float = 0.15,
              position=(0.40, -0.15, 0.30)) -> Wire:
    """A wire the FR3 with the ring tool can follow from its home posture (Fig. 5 mockup, simplified).

    Horizontal, starting at ``position`` and running along world +y, then bending away from the robot (towards
    world +x) in the horizontal plane; its frame's z axis points down, like the hand's
    at :data:`pitrepro.sim.fr3.HOME_Q`, so the ring hanging below the hand is threaded on it without twisting.
    """
    # x along world +y, z along world -z: rotation about z by +90 deg after a half turn about x
    half_turn_x = np.array([0.0, 1.0, 0.0, 0.0])
    yaw = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    return Wire([Line(straight), Arc(arc_length, arc_radius)], position, Q.multiply(yaw, half_turn_x))
