"""The bayonet casing of the bulb experiment (Sec. V, Fig. 8) on an inclined plate, built from boxes as data.

Geometry (casing frame: origin at the centre of the bore's mouth, **x axis = the bulb's insertion axis**, pointing
into the bore; the two axial slots at the ``+y`` and ``-y`` sides):

- a bore of radius :attr:`CasingGeometry.bore_radius` for the Ø15 mm base (radial clearance
  ``bore_radius - base_radius``), a regular polygon of :attr:`CasingGeometry.n_sides` wall boxes whose flat inner
  faces sit at the bore radius;
- two axial slots, cut through the wall from the mouth down to the groove, ``slot_width`` wide (the pin diameter
  plus the gap clearance), parallel-sided;
- a circumferential groove through the wall, ``groove_width`` long axially (the pin plus ``groove_clearance``),
  turning by ``lock_angle`` (one polygon side, ``360° / n_sides``) towards ``+z`` from each slot: a bulb turned by ``lock_angle`` about ``+x`` at the
  groove depth has its pins under the wall of the mouth layer, i.e. locked;
- a bottom disc, and an asymmetric mount block on the ``+z`` side (it resolves the half-turn symmetry of the two
  slots for the registration, :mod:`pitrepro.vision.registration`).

Every piece is a box (PyBullet boxes keep their nominal outer dimensions; only edges are rounded by the collision
margin).  The shapes are data (``(kind, dims, position, quaternion)`` tuples for
:func:`pitrepro.sim.scene.make_body` / ``create_compound_bodies``, which split them into bodies of at most 16
shapes), so the same list gives the collision and the visual geometry that :mod:`pitrepro.viz` mirrors to Meshcat.

The casing stands on a plate whose pose the robot does not know (:class:`PlatePose`: inclination 0-30°, position
within ±5 cm of a nominal point, any rotation about the plate normal); the casing axis is the plate's inward
normal.
"""

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro.sim.scene import Body, make_body

#: World position (m) of the plate's top-surface centre at the teaching pose (in front of the FR3 base).
NOMINAL_PLATE_POSITION = (0.45, 0.0, 0.10)
#: Largest plate inclination (rad) and position offset per axis (m) of :class:`PlatePose`.
MAX_INCLINATION = np.deg2rad(30.0)
MAX_OFFSET = 0.05
#: Coulomb friction of the casing and the plate (PyBullet multiplies it with the bulb's for a contact).
CASING_FRICTION = 0.3
#: N/m, the contact stiffness of the printed casing: a metal pin on a PLA wall along a contact line of l ≈ 0.3 mm,
#: ``k ≈ (π/4) E* l`` with ``E* = E / (1 - ν²) ≈ 4.0 GPa`` (PLA: E ≈ 3.5 GPa, ν ≈ 0.36, from PLA resin
#: datasheets such as NatureWorks Ingeo 4043D's 3.6 GPa), about 1e6 N/m. PyBullet's default contact is rigid: it
#: stops whatever moves against a face within one time step, at ``Λ v / Δt``.
CASING_CONTACT_STIFFNESS = 1.0e6
#: kg, the arm's reflected inertia along the insertion at the casing (``Λ = (J M⁻¹ Jᵀ)⁻¹`` at the TCP, the median
#: over the 30 plates of notebook 06's sweep, measured by :func:`pitrepro.experiments.bulb.force_budget`).
ARM_REFLECTED_MASS = 5.3
#: N·s/m, the contact damping: critical for the arm's reflected inertia, ``2 √(k m)`` (a printed part's impact
#: barely rebounds). A critically damped contact meets a mass arriving at speed ``v`` with at most ``b v``.
CASING_CONTACT_DAMPING = 2.0 * float(np.sqrt(CASING_CONTACT_STIFFNESS * ARM_REFLECTED_MASS))


@dataclass(frozen=True)
class CasingGeometry:
    """Dimensions (m) of the bayonet casing (BA15s-like) and of the bulb it is made for.

    Attributes
    ----------
    base_radius : float
        Radius of the bulb's cylindrical base (7.5 mm: Ø15 mm).
    radial_clearance : float
        ``bore_radius - base_radius``, at most 0.3 mm.
    pin_diameter : float
        Diameter of the bulb's radial pins.
    pin_clearance : float
        How much wider than the pin the slots are (0.3-0.5 mm).
    groove_clearance : float
        How much longer (axially) than the pin the groove is: the pins turn into it even with the bulb tilted in
        its bore's clearance.
    wall : float
        Radial wall thickness.
    mouth_depth : float
        Axial length of the wall above the groove (from the mouth down to the groove).
    below_groove : float
        Axial length of the bore below the groove.
    bottom : float
        Thickness of the bottom disc.
    n_sides : int
        Wall boxes around the bore; ``lock_angle = 2 pi / n_sides``.
    mount : tuple of float
        Half extents (x, y, z) of the mount block at the ``+z`` side (x along the casing axis).
    """

    base_radius: float = 0.0075
    radial_clearance: float = 0.00025
    pin_diameter: float = 0.002
    pin_clearance: float = 0.0004
    groove_clearance: float = 0.001
    wall: float = 0.003
    mouth_depth: float = 0.005
    below_groove: float = 0.009
    bottom: float = 0.002
    n_sides: int = 12
    mount: tuple = (0.006, 0.009, 0.007)

    def __post_init__(self):
        for name in ("base_radius", "pin_diameter", "wall", "mouth_depth", "below_groove", "bottom"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"CasingGeometry.{name} must be positive, got {value}")
        if not (np.isfinite(self.radial_clearance) and 0 < self.radial_clearance <= 3e-4):
            raise ValueError(f"CasingGeometry.radial_clearance must be in (0, 0.3 mm], got {self.radial_clearance}")
        if not (np.isfinite(self.groove_clearance) and 3e-4 <= self.groove_clearance <= 2e-3):
            raise ValueError(f"CasingGeometry.groove_clearance must be in [0.3, 2] mm, got {self.groove_clearance}")
        if not (np.isfinite(self.pin_clearance) and 3e-4 <= self.pin_clearance <= 5e-4):
            raise ValueError(f"CasingGeometry.pin_clearance must be in [0.3, 0.5] mm, got {self.pin_clearance}")
        if int(self.n_sides) != self.n_sides or not 12 <= self.n_sides <= 24 or self.n_sides % 2:
            raise ValueError(f"CasingGeometry.n_sides must be an even integer in 12..24 (lock turn 30-15 deg), "
                             f"got {self.n_sides}")
        if not (np.all(np.isfinite(self.mount)) and np.all(np.asarray(self.mount) > 0) and len(self.mount) == 3):
            raise ValueError(f"CasingGeometry.mount must be three positive half extents, got {self.mount}")
        # the neighbouring wall box reaches this far (tangentially) into a slot's side; it must stay clear of it
        a, s = 2.0 * np.pi / self.n_sides, (self.bore_radius + self.wall) * np.tan(np.pi / self.n_sides)
        if self.bore_radius * np.sin(a) - s * np.cos(a) <= self.slot_width / 2:
            raise ValueError("the slots are too wide for the wall sides (neighbouring boxes close them); use fewer "
                             "sides, a thinner wall or narrower pins")

    @property
    def bore_radius(self) -> float:
        """Radius of the bore (the apothem of the wall polygon)."""
        return self.base_radius + self.radial_clearance

    @property
    def slot_width(self) -> float:
        """Width of the axial slots and axial length of the groove: pin diameter + clearance."""
        return self.pin_diameter + self.pin_clearance

    @property
    def groove_width(self) -> float:
        """Axial length of the circumferential groove: pin diameter + groove clearance."""
        return self.pin_diameter + self.groove_clearance

    @property
    def lock_angle(self) -> float:
        """Turn (rad, about the casing's +x axis) from the slot to the locked position: one wall side."""
        return 2.0 * np.pi / self.n_sides

    @property
    def groove_depth(self) -> float:
        """Depth (casing x) of the groove's centre line: where the pin axes are when the bulb is locked."""
        return self.mouth_depth + 0.5 * self.groove_width

    @property
    def bore_depth(self) -> float:
        """Depth (casing x) of the bore's bottom face."""
        return self.mouth_depth + self.groove_width + self.below_groove

    @property
    def height(self) -> float:
        """Outer height of the casing along its axis (bore + bottom)."""
        return self.bore_depth + self.bottom

    @property
    def outer_radius(self) -> float:
        """Circumradius of the outer wall polygon."""
        return (self.bore_radius + self.wall) / np.cos(np.pi / self.n_sides)


def _box(centre, half, angle=0.0):
    """A box shape with ``half`` extents, rotated by ``angle`` about the casing x axis."""
    return ("box", tuple(float(h) for h in half), tuple(float(c) for c in centre),
            tuple(Q.from_rotation_vector(np.array([angle, 0.0, 0.0]))))


def casing_shapes(geometry: CasingGeometry = CasingGeometry()) -> list:
    """Convex pieces of the casing (walls, bottom, mount) in the casing frame, see :func:`create_compound_bodies`.

    Wall box ``k`` has its inner face normal at the angle ``theta_k = k 2 pi / n`` from ``+y`` towards ``+z``.  Its
    tangential half length reaches the outer polygon's corner, so neighbouring boxes overlap inside the wall and
    the bore stays a closed polygon.  Along the axis each box covers the layers where its side is solid: the mouth
    layer (``0 .. mouth_depth``, slots at ``theta = 0, pi``), the groove layer (groove from the slot to
    ``theta = +lock_angle``) and the layer below the groove (closed).

    Returns
    -------
    list of (kind, dims, position, quaternion)
    """
    g = geometry
    n, r, t, w = g.n_sides, g.bore_radius, g.wall, g.slot_width
    s = (r + t) * np.tan(np.pi / n)  # tangential half length of a wall box
    layers = [(0.0, g.mouth_depth), (g.mouth_depth, g.mouth_depth + g.groove_width), (g.mouth_depth + g.groove_width,
                                                                                       g.bore_depth)]
    shapes = []

    def wall(k, x0, x1, u0=-s, u1=s):
        """Wall box ``k`` over depth ``x0..x1`` and tangential coordinate ``u0..u1`` (along +theta)."""
        theta = 2.0 * np.pi * k / n
        u_mid, rad = 0.5 * (u0 + u1), r + 0.5 * t
        normal, tangent = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
        yz = rad * normal + u_mid * tangent
        shapes.append(_box((0.5 * (x0 + x1), yz[0], yz[1]), (0.5 * (x1 - x0), 0.5 * t, 0.5 * (u1 - u0)), theta))

    slot_sides = (0, n // 2)  # slots at +y and -y
    lock_sides = (1, n // 2 + 1)  # the groove ends one side further towards +theta
    (a0, a1), (b0, b1), (c0, c1) = layers
    for k in range(n):
        if k in slot_sides:
            wall(k, a0, b1, -s, -w / 2)  # the slot's -theta side, mouth and groove layers
            wall(k, a0, a1, w / 2, s)  # the slot's +theta side, mouth layer (the groove runs under it)
            wall(k, c0, c1)
        elif k in lock_sides:
            wall(k, a0, c1, w / 2, s)  # beyond the groove's end: all layers
            wall(k, a0, a1, -s, w / 2)
            wall(k, c0, c1, -s, w / 2)
        else:
            wall(k, a0, c1)
    # bottom: a square plate holding the wall polygon
    half_side = g.outer_radius
    shapes.append(_box((g.bore_depth + 0.5 * g.bottom, 0.0, 0.0), (0.5 * g.bottom, half_side, half_side)))
    # mount block at the +z side, standing on the plate (its base flush with the casing bottom)
    mx, my, mz = g.mount
    shapes.append(_box((g.height - mx, 0.0, half_side + mz), (mx, my, mz)))
    return shapes


@dataclass(frozen=True)
class PlatePose:
    """Pose of the inclined plate relative to the teaching pose (plate horizontal at ``nominal``).

    The plate frame: origin at the centre of the plate's top surface, z = its outward normal.  Its rotation is
    ``R = R_tilt R_z(yaw)``, ``R_tilt`` a rotation by ``inclination`` about the horizontal axis at
    ``tilt_azimuth`` (rad from world x), so the normal is inclined by ``inclination`` from world z and the plate
    is turned by ``yaw`` about its own normal.

    Parameters
    ----------
    offset : array_like, shape (3,)
        Position of the plate centre relative to ``nominal`` (m), each component within ±5 cm.
    inclination : float
        Angle (rad) between the plate normal and world z, 0 ... 30°.
    tilt_azimuth : float
        Direction (rad) of the tilt axis; any value.
    yaw : float
        Rotation (rad) about the plate normal; any value.
    nominal : array_like, shape (3,)
        World position of the plate centre at zero offset.
    """

    offset: tuple = (0.0, 0.0, 0.0)
    inclination: float = 0.0
    tilt_azimuth: float = 0.0
    yaw: float = 0.0
    nominal: tuple = field(default=NOMINAL_PLATE_POSITION)

    def __post_init__(self):
        for name in ("offset", "nominal"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,):
                raise ValueError(f"PlatePose.{name} must have shape (3,), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"PlatePose.{name} contains NaN or inf: {value}")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if np.max(np.abs(self.offset)) > MAX_OFFSET + 1e-12:
            raise ValueError(f"PlatePose.offset must be within ±{MAX_OFFSET} m per axis, got {self.offset}")
        for name in ("inclination", "tilt_azimuth", "yaw"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"PlatePose.{name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        if not 0.0 <= self.inclination <= MAX_INCLINATION + 1e-12:
            raise ValueError(f"PlatePose.inclination must be in [0, 30] deg, got {np.rad2deg(self.inclination):.3g}")

    @classmethod
    def random(cls, rng: np.random.Generator, max_inclination: float = MAX_INCLINATION,
               max_offset: float = MAX_OFFSET) -> "PlatePose":
        """A uniformly random pose: offset in the cube ``±max_offset``, inclination, azimuth and yaw uniform."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        return cls(offset=tuple(rng.uniform(-max_offset, max_offset, 3)),
                   inclination=float(rng.uniform(0.0, max_inclination)),
                   tilt_azimuth=float(rng.uniform(-np.pi, np.pi)), yaw=float(rng.uniform(-np.pi, np.pi)))

    def quaternion(self) -> np.ndarray:
        """World orientation of the plate frame, ``(w, x, y, z)``."""
        axis = np.array([np.cos(self.tilt_azimuth), np.sin(self.tilt_azimuth), 0.0])
        tilt = Q.from_rotation_vector(self.inclination * axis)
        return Q.multiply(tilt, Q.from_rotation_vector(np.array([0.0, 0.0, self.yaw])))

    def position(self) -> np.ndarray:
        """World position of the plate frame's origin (the top surface centre), shape (3,)."""
        return np.asarray(self.nominal) + np.asarray(self.offset)

    def matrix(self) -> np.ndarray:
        """Homogeneous 4x4 pose of the plate frame in the world."""
        return pose_matrix(self.position(), self.quaternion())


def pose_matrix(position, quaternion) -> np.ndarray:
    """4x4 homogeneous matrix of ``position (3,)`` and ``quaternion (4,)`` ``(w, x, y, z)``."""
    T = np.eye(4)
    T[:3, :3] = Q.matrix_from_quaternion(np.asarray(quaternion, dtype=float))
    T[:3, 3] = position
    return T


#: Casing frame in the plate frame: x = -plate normal (into the plate), y = plate y, z = x cross y = plate x.
_CASING_IN_PLATE_R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class PlateGeometry:
    """The plate (a box) and where the casing stands on it.

    Attributes
    ----------
    half_extents : tuple of float
        Half extents (x, y, z) of the plate's bounding box (m); its top face is the plate frame's xy plane.
    notch : tuple of float
        Size (x, y) of the rectangle cut from the plate's ``(+x, +y)`` corner: an L-shaped plate has no
        rotational symmetry, so its outline fixes the rotation about the normal for the registration.
    casing_position : tuple of float
        Position (x, y) of the casing axis on the plate (m).
    """

    half_extents: tuple = (0.05, 0.04, 0.003)
    notch: tuple = (0.04, 0.03)
    casing_position: tuple = (-0.012, -0.008)

    def __post_init__(self):
        if len(self.half_extents) != 3 or not (np.all(np.isfinite(self.half_extents))
                                               and np.all(np.asarray(self.half_extents) > 0)):
            raise ValueError(f"PlateGeometry.half_extents must be three positive numbers, got {self.half_extents}")
        if len(self.casing_position) != 2 or not np.all(np.isfinite(self.casing_position)):
            raise ValueError(f"PlateGeometry.casing_position must be two finite numbers, got {self.casing_position}")
        hx, hy, _ = self.half_extents
        if len(self.notch) != 2 or not (0 < self.notch[0] < 2 * hx and 0 < self.notch[1] < 2 * hy):
            raise ValueError(f"PlateGeometry.notch must be two positive numbers smaller than the plate, got "
                             f"{self.notch}")

    def shapes(self) -> list:
        """The plate as two boxes (an L) in the plate frame, top faces at z = 0."""
        hx, hy, hz = self.half_extents
        nx, ny = self.notch
        q = (1.0, 0.0, 0.0, 0.0)
        # the full-width strip below the notch, and the strip beside it
        return [("box", (hx, hy - 0.5 * ny, hz), (0.0, -0.5 * ny, -hz), q),
                ("box", (hx - 0.5 * nx, 0.5 * ny, hz), (-0.5 * nx, hy - 0.5 * ny, -hz), q)]


def casing_in_plate(casing: CasingGeometry = CasingGeometry(), plate: PlateGeometry = PlateGeometry()) -> np.ndarray:
    """4x4 pose of the casing frame in the plate frame (the casing bottom on the plate's top face)."""
    T = np.eye(4)
    T[:3, :3] = _CASING_IN_PLATE_R
    T[:3, 3] = [plate.casing_position[0], plate.casing_position[1], casing.height]
    return T


def casing_frame(plate_pose: PlatePose, casing: CasingGeometry = CasingGeometry(),
                 plate: PlateGeometry = PlateGeometry()) -> np.ndarray:
    """True 4x4 world pose of the casing frame (x = insertion axis) for a plate pose."""
    return plate_pose.matrix() @ casing_in_plate(casing, plate)


@dataclass
class Casing:
    """The casing and the plate in a PyBullet world (returned by :func:`add_casing`).

    Attributes
    ----------
    housing : pitrepro.sim.scene.Body
        Walls, bottom and mount; body frame = the casing frame.
    plate : pitrepro.sim.scene.Body
        The plate; body frame = the plate frame.
    plate_pose : PlatePose
    geometry : CasingGeometry
    plate_geometry : PlateGeometry
    """

    housing: Body
    plate: Body
    plate_pose: PlatePose
    geometry: CasingGeometry
    plate_geometry: PlateGeometry

    @property
    def body_ids(self) -> tuple:
        """PyBullet ids of every piece of the housing and the plate (for the camera's segmentation)."""
        return tuple(self.housing.ids) + tuple(self.plate.ids)

    def frame(self) -> np.ndarray:
        """Current 4x4 world pose of the casing frame (x = insertion axis), read from the simulator."""
        position, quaternion = self.housing.pose()
        return pose_matrix(position, quaternion)


def add_casing(client: int, plate_pose: PlatePose = PlatePose(), geometry: CasingGeometry = CasingGeometry(),
               plate: PlateGeometry = PlateGeometry(), friction: float = CASING_FRICTION, driven: bool = False,
               **drive) -> Casing:
    """Create the plate and the casing on it at ``plate_pose`` in the PyBullet ``client``.

    Parameters
    ----------
    driven : bool
        False: the housing is static (placed with ``Body.set_pose``).  True: it is a solid held by fixed
        constraints and moved through the dynamics with ``Body.drive_pose`` (a housing held by a hand); it then
        does not collide with the plate it starts on.
    drive
        Passed to :func:`pitrepro.sim.scene.make_body` for a driven housing (``density``, ``max_force``, ``dt``,
        ``erp``).

    Returns
    -------
    Casing
        The bodies and the geometry; ``Casing.frame()`` is the true casing frame (equal to
        :func:`casing_frame` ``(plate_pose, geometry, plate)``).
    """
    if not isinstance(plate_pose, PlatePose):
        raise ValueError(f"plate_pose must be a PlatePose, got {type(plate_pose).__name__}")
    if not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction must be non-negative, got {friction}")
    if drive and not driven:
        raise ValueError(f"drive parameters {sorted(drive)} need driven=True")
    T_plate = plate_pose.matrix()
    T_casing = T_plate @ casing_in_plate(geometry, plate)
    shapes = casing_shapes(geometry)
    housing = make_body(client, shapes, T_casing[:3, 3], Q.quaternion_from_matrix(T_casing[:3, :3]), name="casing",
                        rgba=(0.85, 0.8, 0.7, 1.0), friction=friction, driven=driven, meta={"n_shapes": len(shapes)},
                        **drive)
    for body in housing.ids:  # the printed casing's compliance (CASING_CONTACT_STIFFNESS), not a rigid contact
        p.changeDynamics(body, -1, contactStiffness=CASING_CONTACT_STIFFNESS, contactDamping=CASING_CONTACT_DAMPING,
                         physicsClientId=client)
    plate_body = make_body(client, plate.shapes(), T_plate[:3, 3], plate_pose.quaternion(), name="plate",
                           rgba=(0.35, 0.45, 0.55, 1.0), friction=friction)
    if driven:
        for a in housing.ids:
            for b in plate_body.ids:
                p.setCollisionFilterPair(a, b, -1, -1, 0, physicsClientId=client)
    return Casing(housing=housing, plate=plate_body, plate_pose=plate_pose, geometry=geometry, plate_geometry=plate)
