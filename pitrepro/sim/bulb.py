"""The bayonet car bulb (BA15s-like) as a :class:`pitrepro.sim.tools.Tool` held by the FR3 (Sec. V, Fig. 8).

The bulb is held along the hand's approach axis, base first.  Its **object frame** (the tool frame, x = the bulb
axis, pointing out of the hand into the casing) has its origin on the axis at the height of the two radial pins,
so that the bulb is *locked* when this origin is at the casing's groove depth and the frame is turned by the
casing's lock angle about x (:func:`lock_state`).

Shapes (tool frame):

- the base: a capsule of radius ``base_radius`` (Ø15 mm) along x; its hemispherical front is the base's
  rounded bottom (the solder contact of a real bulb) and acts as the lead-in that centres the base in the bore.
  ``BulbGeometry(bottom="flat")`` is the ablation without that lead-in: a cylinder of the same radius and the
  same axial extent, its flat front face where the rounded bottom's apex was (:attr:`BulbGeometry.tip`), so
  only the shape of the bottom changes, not where the pins sit behind it;
- two pins along ``+y`` and ``-y``, ``pin_diameter`` wide (square section: boxes, whose flat faces give the
  slots' angular window ``±(slot width - pin width) / 2`` at the pins without the funnel of a round pin on the
  slot's edge) reaching ``pin_length`` beyond the base radius (BA15s: both at the same height, 180° apart, so the
  bulb fits in two ways);
- the glass bulb behind the base (a sphere, towards the hand).

The casing of :mod:`pitrepro.sim.casing` is made for it (:func:`bulb_for`); the mass is a car bulb's.
"""

import math
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.sim.casing import CasingGeometry
from pitrepro.sim import fr3
from pitrepro.sim.tools import Tool

#: Tool-frame orientation in the hand frame: a rotation by -90° about hand y, so tool x = hand z (approach axis).
_HAND_Q = np.array([np.cos(-np.pi / 4), 0.0, np.sin(-np.pi / 4), 0.0])
#: Shape quaternions: cylinder/capsule z -> tool x (about y by +90°), z -> tool y (about x by -90°).
_Z_TO_X = (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0)
_Z_TO_Y = (np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0)
#: The base's bottoms (:attr:`BulbGeometry.bottom`): the rounded lead-in, or a flat face (the ablation).
BOTTOMS = ("rounded", "flat")


@dataclass(frozen=True)
class BulbGeometry:
    """Dimensions (m) and mass (kg) of the bulb.

    Attributes
    ----------
    base_radius : float
        Radius of the cylindrical base (7.5 mm).
    front : float
        Axial length of the cylindrical part ahead of the pins' axis; the hemispherical bottom adds
        ``base_radius`` beyond it (the flat bottom's cylinder goes on that far instead).
    back : float
        Axial length of the cylindrical part behind the pins' axis.
    pin_diameter, pin_length : float
        Pin diameter and how far a pin reaches beyond the base radius.
    glass_radius : float
        Radius of the glass bulb (a sphere behind the base).
    protrusion : float
        Distance of the object frame (the pins' axis) beyond the hand TCP along the approach axis.
    mass : float
    friction : float
    bottom : str
        One of :data:`BOTTOMS`: ``"rounded"`` (a capsule, whose hemispherical front centres the base in the bore)
        or ``"flat"`` (a cylinder over the capsule's whole extent, ``-(back + base_radius) .. tip``: a flat front
        face at the same distance :attr:`tip` ahead of the pins, with no lead-in).
    """

    base_radius: float = 0.0075
    front: float = 0.001
    back: float = 0.008
    pin_diameter: float = 0.002
    pin_length: float = 0.002
    glass_radius: float = 0.009
    protrusion: float = 0.045
    mass: float = 0.05
    friction: float = 0.3
    bottom: str = "rounded"

    def __post_init__(self):
        if not isinstance(self.bottom, str) or self.bottom not in BOTTOMS:
            raise ValueError(f"BulbGeometry.bottom must be one of {BOTTOMS}, got {self.bottom!r}")
        for name in ("base_radius", "back", "pin_diameter", "pin_length", "glass_radius", "protrusion", "mass"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"BulbGeometry.{name} must be positive, got {value}")
        if not (np.isfinite(self.front) and 0 <= self.front):
            raise ValueError(f"BulbGeometry.front must be >= 0, got {self.front}")
        if not (np.isfinite(self.friction) and self.friction >= 0):
            raise ValueError(f"BulbGeometry.friction must be >= 0, got {self.friction}")
        if self.pin_diameter / 2 > self.back:
            raise ValueError("the pins must sit on the cylindrical part (pin_diameter / 2 <= back)")

    @property
    def tip(self) -> float:
        """Axial distance from the pins' axis to the front of the base: the rounded bottom's apex, or the flat
        bottom's face (at the same place)."""
        return self.front + self.base_radius


def bulb_for(casing: CasingGeometry = CasingGeometry(), **changes) -> BulbGeometry:
    """The bulb the casing is made for: its base radius and pin diameter (other fields from ``changes``)."""
    return BulbGeometry(base_radius=casing.base_radius, pin_diameter=casing.pin_diameter, **changes)


def bulb_shapes(geometry: BulbGeometry = BulbGeometry()) -> list:
    """Collision (and visual) shapes of the bulb in its tool frame, ``(kind, dims, position, quaternion)``: the
    base (a capsule, or a cylinder for the flat bottom), the two pins, the glass."""
    g = geometry
    length = g.front + g.back  # the capsule's cylindrical part, from -back to +front
    centre = (0.5 * (g.front - g.back), 0.0, 0.0)
    if g.bottom == "flat":  # the capsule's whole extent, -(back + r) .. front + r = tip, with flat ends
        shapes = [("cylinder", (g.base_radius, length + 2 * g.base_radius), centre, _Z_TO_X)]
    else:
        shapes = [("capsule", (g.base_radius, length), centre, _Z_TO_X)]
    pin_start = 0.6 * g.base_radius  # the pins are rooted inside the base
    pin_len = g.base_radius + g.pin_length - pin_start
    half = 0.5 * g.pin_diameter
    for sign in (1.0, -1.0):
        shapes.append(("box", (half, 0.5 * pin_len, half), (0.0, sign * (pin_start + 0.5 * pin_len), 0.0),
                       (1.0, 0.0, 0.0, 0.0)))
    glass_x = -(g.back + g.base_radius + 0.6 * g.glass_radius)
    shapes.append(("sphere", (g.glass_radius,), (glass_x, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))
    return shapes


def bulb(geometry: BulbGeometry = BulbGeometry()) -> Tool:
    """The bulb as a :class:`~pitrepro.sim.tools.Tool` for :class:`pitrepro.sim.world.WorldConfig` ``(tool=...)``.

    Inertia: the base as a solid cylinder of its capsule's radius and total length, the same for either bottom
    (the glass is thin-walled and light); centre of mass at the base's centre.
    """
    g = geometry
    shapes = bulb_shapes(g)
    total = g.front + g.back + 2 * g.base_radius
    ix = 0.5 * g.mass * g.base_radius ** 2
    iyz = g.mass * (3 * g.base_radius ** 2 + total ** 2) / 12
    com = np.array([0.5 * (g.front - g.back), 0.0, 0.0])
    return Tool(name="bulb", shapes=shapes, mass=g.mass, com=com, inertia=(ix, iyz, iyz, 0.0, 0.0, 0.0),
                position=np.array([0.0, 0.0, fr3.HAND_TCP_Z + g.protrusion]), quaternion=_HAND_Q.copy(),
                friction=g.friction, rgba=(0.8, 0.8, 0.75, 1.0),
                meta={"geometry": g, "base_radius": g.base_radius, "tip": g.tip})


@dataclass(frozen=True)
class LockState:
    """Where the bulb is in the casing (:func:`lock_state`).

    Attributes
    ----------
    depth : float
        Axial position of the pins' axis in the casing frame (m; 0 at the mouth, positive into the bore).
    lateral : float
        Distance of the bulb's origin from the casing axis (m).
    tilt_deg : float
        Angle between the bulb axis and the casing axis.
    angle : float
        Turn of the bulb about the casing axis (rad, in ``(-pi/2, pi/2]``: the two pins make the bulb symmetric
        under a half turn), 0 with the pins in the slots, ``+lock_angle`` locked.
    inserted, locked : bool
        Pins at the groove (within ``depth_tolerance`` of the groove depth); and turned to within
        ``angle_tolerance`` of the lock angle.
    """

    depth: float
    lateral: float
    tilt_deg: float
    angle: float
    inserted: bool
    locked: bool


def lock_state(bulb_frame, casing_frame, casing: CasingGeometry = CasingGeometry(),
               depth_tolerance: float = 0.6e-3, angle_tolerance: float = np.deg2rad(5.0)) -> LockState:
    """The bulb's depth, offset, tilt and turn in the casing from the two 4x4 world frames (ground truth).

    ``locked``: the pins at the groove (``|depth - groove_depth| <= depth_tolerance``) and the bulb turned to
    the lock angle (``|angle - lock_angle| <= angle_tolerance``), i.e. the pins under the mouth's wall.
    """
    B, C = np.asarray(bulb_frame, dtype=float), np.asarray(casing_frame, dtype=float)
    if B.shape != (4, 4) or C.shape != (4, 4) or not (np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
        raise ValueError("bulb_frame and casing_frame must be finite 4x4 matrices")
    # E = C^-1 B for rigid frames: (R_C^T R_B, R_C^T (p_B - p_C))
    R = C[:3, :3].T @ B[:3, :3]
    depth, ey, ez = (C[:3, :3].T @ (B[:3, 3] - C[:3, 3])).tolist()
    lateral = math.hypot(ey, ez)
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(R[0, 0])))))
    # the turn about x, 2 atan2(q_x, q_w) of E's quaternion: q_x / q_w = (R_21 - R_12) / (1 + trace R)
    angle = 2.0 * math.atan2(float(R[2, 1] - R[1, 2]), float(1.0 + R[0, 0] + R[1, 1] + R[2, 2]))
    angle = (angle + math.pi / 2) % math.pi - math.pi / 2
    inserted = abs(depth - casing.groove_depth) <= depth_tolerance
    locked = inserted and abs(angle - casing.lock_angle) <= angle_tolerance
    return LockState(depth=depth, lateral=lateral, tilt_deg=tilt, angle=angle, inserted=bool(inserted),
                     locked=bool(locked))
