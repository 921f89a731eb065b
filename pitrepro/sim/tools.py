"""Tools held by the simulated FR3, as data: shapes, inertia, pose in the hand, wrist sensor, friction.

A :class:`Tool` is everything :class:`pitrepro.sim.world.World` needs to attach a tool link to the hand; a new
tool (e.g. the bayonet bulb) is a new :class:`Tool`, built by a function like :func:`ring` or :func:`rod_tip`.
``WorldConfig(tool="ring")`` / ``"rod_tip"`` remain shorthands for ``ring(...)`` / ``rod_tip(...)`` built from
the config's ``ring_*``/``peg_*``/``tool_mass``/``tool_friction`` fields (:func:`from_config`).

The tool's frame is the *object frame* of the paper (its x axis the tangent of the assembly motion); the robot
reports the nominal object frame as its TCP (:mod:`pitrepro.sim.world`).
"""

from dataclasses import dataclass, field

import numpy as np

from pitrepro import quaternion as Q

#: Tool orientation in the hand with the tool's x axis along the hand's z axis (joint 7's axis): a ring held
#: this way is turned about its own axis by joint 7 alone (``ring(quaternion=X_ALONG_HAND_Z)``). Joint 7 spans
#: 6.03 rad (FR3 limits), so one grasp turns a ring by less than one turn; with the default ring (axis = hand
#: x) a turn about the ring's axis needs the whole wrist.
X_ALONG_HAND_Z = np.array([np.cos(-np.pi / 4), 0.0, np.sin(-np.pi / 4), 0.0])

_SHAPE_KINDS = ("capsule", "cylinder", "box", "sphere")


@dataclass
class Tool:
    """A rigid tool held in the FR3 hand.

    Attributes
    ----------
    name : str
    shapes : list of (kind, dims, position, quaternion)
        Collision (and visual) shapes in the tool frame, as for :func:`pitrepro.sim.scene.create_compound_bodies`:
        ``"capsule"`` / ``"cylinder"`` ``(radius, length)`` along z, ``"box"`` half extents, ``"sphere"``
        ``(radius,)``; quaternion ``(w, x, y, z)``.
    mass : float
        kg.
    com : ndarray, shape (3,)
        Centre of mass in the tool frame, m.
    inertia : tuple of 6 floats
        ``(ixx, iyy, izz, ixy, ixz, iyz)`` about the centre of mass, tool-frame axes, kg m^2.
    position, quaternion : ndarray, shapes (3,), (4,)
        Nominal pose of the tool frame in the hand frame ``fr3_hand`` (w, x, y, z).
    friction : float
        Coulomb friction coefficient of the tool (PyBullet multiplies it by the other body's).
    sensor : bool
        The tool hangs on a wrist force/torque sensor (the fixed joint's reaction); False: the wrench reads zero.
    rgba : tuple
        Visual colour.
    """

    name: str
    shapes: list
    mass: float
    com: np.ndarray
    inertia: tuple
    position: np.ndarray
    quaternion: np.ndarray
    friction: float = 0.3
    sensor: bool = True
    rgba: tuple = (0.85, 0.55, 0.2, 1.0)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.shapes:
            raise ValueError(f"tool {self.name!r}: no shapes")
        for kind, dims, position, quaternion in self.shapes:
            if kind not in _SHAPE_KINDS:
                raise ValueError(f"tool {self.name!r}: unknown shape kind {kind!r}")
            if not (np.all(np.isfinite(dims)) and np.all(np.asarray(dims, dtype=float) > 0)):
                raise ValueError(f"tool {self.name!r}: {kind} dimensions must be positive, got {dims}")
            Q.check_unit(quaternion, f"tool {self.name!r} shape quaternion")
            if np.asarray(position, dtype=float).shape != (3,):
                raise ValueError(f"tool {self.name!r}: shape position must be 3 numbers, got {position!r}")
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"tool {self.name!r}: mass must be positive, got {self.mass}")
        self.com = np.asarray(self.com, dtype=float)
        self.position = np.asarray(self.position, dtype=float)
        for name, value in (("com", self.com), ("position", self.position)):
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"tool {self.name!r}: {name} must be 3 finite numbers, got {value!r}")
        self.quaternion = Q.check_unit(self.quaternion, f"tool {self.name!r} quaternion")
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (6,) or not np.all(np.isfinite(inertia)):
            raise ValueError(f"tool {self.name!r}: inertia must be 6 finite numbers (ixx, iyy, izz, ixy, ixz, iyz)")
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if np.min(np.linalg.eigvalsh(tensor)) <= 0:
            raise ValueError(f"tool {self.name!r}: inertia tensor must be positive definite")
        self.inertia = tuple(float(v) for v in inertia)
        if not (np.isfinite(self.friction) and self.friction >= 0):
            raise ValueError(f"tool {self.name!r}: friction must be >= 0, got {self.friction}")


def _hand_tcp_z() -> float:
    from pitrepro.sim import fr3

    return fr3.HAND_TCP_Z


def ring(inner_radius: float = 0.0065, wall: float = 0.004, segments: int = 16, offset: float = 0.03,
         mass: float = 0.2, friction: float = 0.3, quaternion=(1.0, 0.0, 0.0, 0.0), handle: float | None = None,
         position=None) -> Tool:
    """The ring (sliding bearing): a ring bent from wire, hanging ``offset`` below the hand TCP on a handle.

    A polygonal torus of ``segments`` capsules of diameter ``wall`` whose axes form a regular n-gon of apothem
    ``inner_radius + wall / 2`` in the tool's y-z plane (the ring axis is tool x, along the rod it slides on), so
    the inner surface is at ``inner_radius`` mid-segment and ``(r + w/2)(1/cos(pi/n) - 1)`` further out at the
    joints; a massless box handle up to the fingers (tool -z, towards the hand). Inertia of a thin torus.
    ``quaternion``: the ring frame's orientation in the hand frame (default: ring axis = hand x); ``handle``: the
    handle's length from the ring's outer edge (default ``offset - (inner_radius + wall) + 0.01``); ``position``:
    the ring centre in the hand frame (default ``offset`` beyond the TCP on the hand's z axis).
    """
    r, w, n = float(inner_radius), float(wall), int(segments)
    if not (r > 0 and w > 0 and offset > 0):
        raise ValueError(f"inner_radius, wall and offset must be positive, got {r}, {w}, {offset}")
    if n < 6:
        raise ValueError(f"segments must be >= 6, got {n}")
    apothem = r + w / 2
    length = 2 * apothem * np.tan(np.pi / n)  # cylinder part; neighbouring end spheres coincide
    shapes = []
    for k in range(n):
        theta = 2 * np.pi * (k + 0.5) / n
        qk = np.array([np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0])  # about x: capsule z -> tangent
        shapes.append(("capsule", (w / 2, length), apothem * np.array([0.0, np.cos(theta), np.sin(theta)]), qk))
    top = r + w
    handle = offset - top + 0.01 if handle is None else float(handle)
    if not (np.isfinite(handle) and handle > 0):
        raise ValueError(f"handle must be positive, got {handle}")
    shapes.append(("box", (w / 2, 0.004, handle / 2), (0.0, 0.0, -(top + handle / 2)), (1.0, 0.0, 0.0, 0.0)))
    # thin torus of major radius R and tube radius a: I_axis = m (R^2 + 3/4 a^2), I_diameter = m (R^2/2 + 5/8 a^2)
    a = w / 2
    ix, iyz = mass * (apothem ** 2 + 0.75 * a ** 2), mass * (0.5 * apothem ** 2 + 0.625 * a ** 2)
    quaternion = Q.check_unit(quaternion, "ring quaternion")
    # the ring's centre lies offset below the TCP along the hand's z axis whatever the ring's orientation
    position = np.array([0.0, 0.0, _hand_tcp_z() + offset]) if position is None else np.asarray(position, float)
    return Tool(name="ring", shapes=shapes, mass=mass, com=np.zeros(3), inertia=(ix, iyz, iyz, 0.0, 0.0, 0.0),
                position=position, quaternion=quaternion, friction=friction,
                meta={"inner_radius": r, "wall": w, "segments": n, "offset": offset})


#: Sideways offset of the bracket ring's centre from the hand's z axis (:func:`bracket_ring`), m.
BRACKET_SIDE = 0.05


def bracket_ring(side: float = BRACKET_SIDE, reach: float = 0.0, roll: float = 0.0, inner_radius: float = 0.0065,
                 wall: float = 0.004, segments: int = 16, mass: float = 0.2, friction: float = 0.3) -> Tool:
    """The ring held on a bracket beside the fingers, its axis parallel to the hand's approach axis (joint 7).

    The ring's centre is ``side`` m along the hand's -x axis from the hand's z axis and ``reach`` m beyond the
    TCP along it; a handle (the bracket) runs from the ring's edge along the hand's +x axis to the hand's axis.
    The tool frame's x axis (the ring axis, along the rod) is the hand's z axis and its z axis the hand's -x
    (the bracket points "up" in the ring's frame, as the default ring's handle); ``roll`` (rad) turns the
    bracket and the ring about the hand's z axis (it sets where joint 7 is for a given ring pose). A rod threaded through the ring
    passes beside the fingers and the hand (at ``side`` from its axis) instead of through them, and a turn of
    the ring about its own axis is a turn of joint 7 with the wrist carried around the ring on a circle of
    radius ``side`` (the FR3's joint 7 spans 6.03 rad: less than one turn per grasp).
    """
    side, reach = float(side), float(reach)
    if not (np.isfinite(side) and side > inner_radius + wall + 0.01):
        raise ValueError(f"side must exceed the ring's outer radius plus 10 mm, got {side}")
    roll = float(roll)
    if not (np.isfinite(reach) and np.isfinite(roll)):
        raise ValueError(f"reach and roll must be finite, got {reach}, {roll}")
    about_z = np.array([np.cos(roll / 2), 0.0, 0.0, np.sin(roll / 2)])
    return ring(inner_radius, wall, segments, offset=side, mass=mass, friction=friction,
                quaternion=Q.multiply(about_z, X_ALONG_HAND_Z), handle=side - (inner_radius + wall),
                position=(-side * np.cos(roll), -side * np.sin(roll), _hand_tcp_z() + reach))


def rod_tip(radius: float = 0.006, length: float = 0.08, protrusion: float = 0.05, mass: float = 0.2,
            friction: float = 0.3) -> Tool:
    """A cylindrical peg held along the hand's approach axis; the tool frame is its tip (tool x = hand z)."""
    if not (radius > 0 and length > 0):
        raise ValueError(f"radius and length must be positive, got {radius}, {length}")
    q = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])  # cylinder z -> tool x
    shapes = [("cylinder", (radius, length), (-length / 2, 0.0, 0.0), q)]
    ix, iyz = mass * radius ** 2 / 2, mass * (3 * radius ** 2 + length ** 2) / 12
    half = -np.pi / 4  # rotation about y by -pi/2: tool x = hand z
    return Tool(name="rod_tip", shapes=shapes, mass=mass, com=np.array([-length / 2, 0.0, 0.0]),
                inertia=(ix, iyz, iyz, 0.0, 0.0, 0.0), position=np.array([0.0, 0.0, _hand_tcp_z() + protrusion]),
                quaternion=np.array([np.cos(half), 0.0, np.sin(half), 0.0]), friction=friction,
                meta={"radius": radius, "length": length, "protrusion": protrusion})


def from_config(config) -> Tool | None:
    """The tool of a :class:`pitrepro.sim.world.WorldConfig`: its ``tool`` if a :class:`Tool`, else the
    shorthand ``"ring"`` / ``"rod_tip"`` built from the config's fields, or None."""
    if config.tool is None or isinstance(config.tool, Tool):
        return config.tool
    if config.tool == "ring":
        return ring(config.ring_inner_radius, config.ring_wall, config.ring_segments, config.ring_offset,
                    config.tool_mass, config.tool_friction)
    if config.tool == "rod_tip":
        return rod_tip(config.peg_radius, config.peg_length, config.peg_protrusion, config.tool_mass,
                       config.tool_friction)
    raise ValueError(f"tool must be 'ring', 'rod_tip', a Tool or None, got {config.tool!r}")
