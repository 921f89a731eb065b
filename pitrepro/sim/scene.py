"""Environment bodies of the PyBullet world: rods built from a :class:`pitrepro.wire.Wire`, boxes, the tool links.

Every environment body is kinematic (zero mass; :meth:`Body.set_pose` teleports it during a run) and made of
convex shapes held as **compound shapes in the base of link-less PyBullet bodies**: ``createCollisionShapeArray``
silently keeps only 16 child shapes, so a body of more shapes is split into pieces of at most
:data:`MAX_SHAPES_PER_PIECE` shapes, one PyBullet body each, all sharing the body frame (``Body.ids``).
Link-less bodies, not one link per shape: a rod built as a fixed multibody with one link per capsule made
``stepSimulation`` on the ring/rod scene about 30 % slower with the same trajectory (to ~2 µm), because every
contact with a link sets up solver rows for that multibody as well.

Collision margins: capsules are exact in Bullet (the margin is the radius); boxes and cylinders keep their
nominal outer dimensions (Bullet shrinks the core by the margin and adds it back, rounding edges by the margin,
``<= 0.1 x`` the smallest half extent, so ``<= 0.2`` mm for a 4 mm ring wall). No extra clearance is therefore
added to the nominal geometry; see :mod:`pitrepro.sim.world` for the contact parameters.
"""

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro.wire import Arc, Line, Wire

#: Largest distance (m) between an arc and the chord of the capsule that replaces it.
DEFAULT_MAX_SAG = 2e-4


@dataclass
class Body:
    """A kinematic environment body.

    Attributes
    ----------
    ids : tuple of int
        PyBullet body unique ids of the pieces (at most :data:`MAX_SHAPES_PER_PIECE` shapes each), all with their
        base frame at the body frame.
    client : int
        PyBullet client id.
    name : str
    """

    ids: tuple
    client: int
    name: str = "body"
    meta: dict = field(default_factory=dict)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the body frame: ``position (3,)``, ``quaternion (4,)`` ``(w, x, y, z)``."""
        pos, orn = p.getBasePositionAndOrientation(self.ids[0], physicsClientId=self.client)
        return np.array(pos), Q.from_xyzw(orn)

    def set_pose(self, position, quaternion) -> None:
        """Move the body (kinematically) so that its frame is at ``position (3,)``, ``quaternion (4,)`` (w,x,y,z).

        Call between steps; contacts resolve the motion over the next steps, so keep per-step motions small
        (well below the tool clearance, e.g. < 0.1 mm per 1 ms step).
        """
        position = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(position)):
            raise ValueError("body position contains NaN or inf")
        quaternion = Q.check_unit(quaternion, "body quaternion")
        position, xyzw = position.tolist(), Q.to_xyzw(quaternion).tolist()
        for body in self.ids:
            p.resetBasePositionAndOrientation(body, position, xyzw, physicsClientId=self.client)


@dataclass
class Rod(Body):
    """A rigid rod following a wire; its body frame is the wire's start frame (the clamped end)."""

    wire: Wire | None = None
    radius: float = 0.0

    def current_wire(self) -> Wire:
        """The wire at the rod's current pose (the rod may have been moved with :meth:`set_pose`)."""
        position, quaternion = self.pose()
        return self.wire.placed(position, quaternion)

    def rotate_about_clamp(self, rotation_vector) -> None:
        """Pose the rod rotated by ``rotation_vector (3,)`` (world axes, rad) about its clamped start point.

        The rotation is relative to the wire's original pose, so calling it with a slowly varying vector
        moves the free end along a smooth path (the disturbance of the paper's Fig. 6 right).
        """
        dq = Q.from_rotation_vector(np.asarray(rotation_vector, dtype=float).reshape(3))
        self.set_pose(self.wire.position, Q.multiply(dq, self.wire.quaternion))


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
    if len(shapes) == 0:
        raise ValueError(f"{name}: no shapes")
    for kind, dims, _, _ in shapes:
        if kind not in _GEOMETRY:
            raise ValueError(f"{name}: unknown shape kind {kind!r}")
        if not (np.all(np.isfinite(dims)) and np.all(np.asarray(dims, dtype=float) > 0)):
            raise ValueError(f"{name}: {kind} dimensions must be positive, got {dims}")
    base = dict(basePosition=list(map(float, base_position)),
                baseOrientation=Q.to_xyzw(np.asarray(base_quaternion, dtype=float)).tolist())
    ids = []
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
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                                 physicsClientId=client, **base)
        if visual:
            p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=client)
        p.changeDynamics(body, -1, lateralFriction=friction, spinningFriction=0.0, rollingFriction=0.0,
                         restitution=0.0, physicsClientId=client)
        if len(p.getCollisionShapeData(body, -1, physicsClientId=client)) != n:
            raise RuntimeError(f"{name}: PyBullet kept {len(p.getCollisionShapeData(body, -1, physicsClientId=client))}"
                               f" of {n} shapes")
        ids.append(body)
    return tuple(ids)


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
            max_length: float = 0.1, rgba=(0.7, 0.7, 0.75, 1.0)) -> Rod:
    """A fixed rod (a chain of capsules) of ``radius`` m following ``wire``; see :class:`Rod`."""
    shapes = rod_shapes(wire, radius, max_sag, max_length)
    ids = create_compound_bodies(client, shapes, wire.position, wire.quaternion, rgba, friction, name="rod")
    return Rod(ids=ids, client=client, name="rod", meta={"n_capsules": len(shapes)}, wire=wire, radius=radius)


def add_box(client, half_extents, position, quaternion=(1.0, 0.0, 0.0, 0.0), friction=1.0,
            rgba=(0.5, 0.5, 0.5, 1.0)) -> Body:
    """A fixed box of ``half_extents (3,)`` m at a world pose."""
    ids = create_compound_bodies(client, [("box", half_extents, (0, 0, 0), (1, 0, 0, 0))], position, quaternion,
                                 rgba, friction, name="box")
    return Body(ids=ids, client=client, name="box")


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
