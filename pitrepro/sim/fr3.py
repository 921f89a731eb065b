"""The Franka Research 3 (FR3) as a URDF generated from Franka's published parameters.

Sources of the numbers (facts, not copied files):

- Joint origins, joint position/velocity/torque limits, link masses, centres of mass and inertia tensors: Franka
  Robotics' robot description ``franka_description`` (``robots/fr3/kinematics.yaml``, ``dynamics.yaml``,
  ``inertials.yaml``, ``joint_limits.yaml``; Apache-2.0) and the FCI documentation "Robot and interface
  specifications / control parameters", as collected in the project note ``fr3-parameters.md``. The kinematics
  are the Panda's: the modified Denavit-Hartenberg table ``a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088)``,
  ``d = (0.333, 0, 0.316, 0, 0.384, 0, 0)``, ``alpha = (0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2)``, flange
  ``d = 0.107`` m.
- The Franka Hand: mounted on the flange rotated by ``-pi/4`` about z, TCP 0.1034 m along z from the flange,
  mass 0.6544 kg (+ 2 x 0.0291 kg fingers, here fixed: a grasped object is modelled as rigidly attached).
- Meshes: the Panda meshes installed with ``pybullet_data`` (``franka_panda/meshes``, Apache-2.0), referenced by
  absolute path; nothing is copied into the repository. The FR3's links look slightly different, which only
  matters for collisions of the arm itself (the contact tasks use the tool).

The URDF is written once into a cache folder (``$PITREPRO_CACHE`` or ``~/.cache/pitrepro``) under a name that
holds a hash of its text, so it is regenerated whenever the generator (or the mesh folder) changes. Load it with
``useFixedBase=True`` and ``flags=p.URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet recomputes the inertias
from the collision shapes).

Links of the generated model (PyBullet link index = joint index): ``0..5`` the arm links 1..6, ``6`` the last
body ``fr3_link7`` (revolute joints ``fr3_joint1..7``), then any extra links appended with ``extra_links`` (the tool,
see :mod:`pitrepro.sim.world`). Everything rigidly fixed to arm link 7 -- the flange, the hand and the two (fixed)
fingers -- is merged into that one link: one inertial (combined mass, centre of mass and inertia tensor by the
parallel-axis theorem, :func:`combine_inertials`) and the union of the collision and visual shapes. The dynamics
are those of the chain of fixed links (a fixed joint is rigid in PyBullet's multibody), but each contact row the
solver builds runs over 8 links instead of 12 (a third fewer). So :data:`FLANGE_LINK` and :data:`HAND_LINK` are
the same link, whose link frame is the link-7 frame; the flange and hand frames are the constant poses
:data:`FLANGE_IN_LINK` and :data:`HAND_IN_LINK` in it (:func:`link_to_hand`). PyBullet's own
``URDF_MERGE_FIXED_LINKS`` is not used: it merges *every* fixed child, the tool too, which removes the tool's
sensor joint (pybullet 3.2.7: 7 links left, the ring's boxes on ``fr3_link7``).
"""

import hashlib
import os
from pathlib import Path

import numpy as np

#: Number of arm joints.
N_JOINTS = 7

#: FR3 joint position limits, rad (Franka ``joint_limits.yaml``; the Panda's are different).
JOINT_LIMITS_LOWER = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
JOINT_LIMITS_UPPER = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
#: FR3 joint velocity limits, rad/s.
VELOCITY_LIMITS = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
#: FR3 joint torque limits, Nm.
TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: A comfortable configuration (hand pointing down, flange 0.59 m above the base plane).
HOME_Q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])

#: Joint origins ``(xyz, rpy)`` of joints 1..7 and of the flange (all axes z).
JOINT_ORIGINS = (
    ((0.0, 0.0, 0.333), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.0)),
    ((0.0, -0.316, 0.0), (np.pi / 2, 0.0, 0.0)),
    ((0.0825, 0.0, 0.0), (np.pi / 2, 0.0, 0.0)),
    ((-0.0825, 0.384, 0.0), (-np.pi / 2, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (np.pi / 2, 0.0, 0.0)),
    ((0.088, 0.0, 0.0), (np.pi / 2, 0.0, 0.0)),
)
FLANGE_ORIGIN = ((0.0, 0.0, 0.107), (0.0, 0.0, 0.0))
#: Hand mounted on the flange: rotation about z.
HAND_YAW = -np.pi / 4
#: Distance of the hand's TCP (between the fingertips) from the flange along z, m.
HAND_TCP_Z = 0.1034

#: Inertials of links 0..7: mass kg, centre of mass (m), (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) kg m^2.
LINK_INERTIALS = (
    (2.3966, (-0.0172, 0.0004, 0.0745), (0.0090, 0.0115, 0.0085, 0.0, 0.0020, 0.0)),
    (2.92747, (4e-7, -0.018125, -0.038604), (0.023927, 0.022482, 0.006350, 1.33e-5, -1.14e-4, -0.001995)),
    (2.93554, (0.003183, -0.074322, 0.008815), (0.041939, 0.025145, 0.061702, 2.03e-4, 0.004078, -0.004225)),
    (2.24490, (0.040702, -0.004820, -0.028973), (0.024101, 0.019741, 0.019044, 0.002405, -0.002856, -0.002104)),
    (2.61560, (-0.045910, 0.063049, -0.008519), (0.034530, 0.028882, 0.041255, 0.013226, 0.010151, -9.76e-4)),
    (2.32712, (-0.001604, 0.029254, -0.097297), (0.051610, 0.047877, 0.016424, -0.005715, -0.003567, 0.010674)),
    (1.81704, (0.059713, -0.041029, -0.010169), (0.005412, 0.014058, 0.016081, 0.006193, 0.001422, -0.001314)),
    (0.62714, (0.004523, 0.008626, -0.016163), (2.109e-4, 1.772e-4, 5.99e-5, -2.43e-5, 4.56e-5, 8.74e-5)),
)
HAND_MASS = 0.6544
HAND_COM = (-3.76e-5, 0.01191, 0.02073)
HAND_INERTIA = (0.00186, 0.00030, 0.00174, 0.0, 0.0, -2e-5)
FINGER_MASS = 0.0291
#: Height of the finger joints above the hand frame, m, and the finger opening used (closed on a tool), m.
FINGER_Z = 0.0584
FINGER_OPENING = 0.01

#: Joint damping (Nms/rad) and Coulomb friction (Nm) in Franka's description; the world decides whether to use them.
JOINT_DAMPING = 0.003
JOINT_FRICTION = 0.2

#: PyBullet link index of the body carrying the flange (arm link 7 with the flange, hand and fingers merged).
FLANGE_LINK = 6
#: PyBullet link index of the body carrying the hand (the same merged link as :data:`FLANGE_LINK`).
HAND_LINK = 6
#: Flange frame ``(position (3,), quaternion (w, x, y, z))`` in the link frame of :data:`FLANGE_LINK`.
FLANGE_IN_LINK = (np.array(FLANGE_ORIGIN[0]), np.array([1.0, 0.0, 0.0, 0.0]))
#: Hand frame ``fr3_hand`` (flange rotated by :data:`HAND_YAW` about z) in the link frame of :data:`HAND_LINK`.
HAND_IN_LINK = (np.array(FLANGE_ORIGIN[0]), np.array([np.cos(HAND_YAW / 2), 0.0, 0.0, np.sin(HAND_YAW / 2)]))


def mesh_dir() -> Path:
    """Folder of the Panda meshes installed with ``pybullet_data``."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes"


def _fmt(values) -> str:
    return " ".join(f"{float(v):.10g}" for v in values)


def inertial_xml(mass, com, inertia, rpy=(0.0, 0.0, 0.0)) -> str:
    """A URDF ``<inertial>`` element; ``inertia = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` about the centre of mass."""
    ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in inertia)
    return (
        f'<inertial><origin xyz="{_fmt(com)}" rpy="{_fmt(rpy)}"/><mass value="{float(mass):.10g}"/>'
        f'<inertia ixx="{ixx:.10g}" iyy="{iyy:.10g}" izz="{izz:.10g}" ixy="{ixy:.10g}" ixz="{ixz:.10g}" '
        f'iyz="{iyz:.10g}"/></inertial>'
    )


def _rz(angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rpy_from_matrix(R) -> tuple:
    """URDF roll-pitch-yaw (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of a rotation matrix."""
    pitch = np.arcsin(-np.clip(R[2, 0], -1.0, 1.0))
    return float(np.arctan2(R[2, 1], R[2, 2])), float(pitch), float(np.arctan2(R[1, 0], R[0, 0]))


def combine_inertials(parts):
    """Mass, centre of mass and inertia of rigidly joined bodies, all in one common frame.

    Parameters
    ----------
    parts : iterable of (mass, com (3,), inertia (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), R (3, 3), t (3,))
        Each body's inertial in its own frame, whose pose in the common frame is ``(R, t)``.

    Returns
    -------
    mass : float
    com : ndarray, shape (3,)
    inertia : tuple (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)
        About the combined centre of mass, common-frame axes (parallel-axis theorem).
    """
    parts = [(float(m), np.asarray(R) @ np.asarray(c, dtype=float) + np.asarray(t, dtype=float),
              np.asarray(R) @ _inertia_matrix(i) @ np.asarray(R).T) for m, c, i, R, t in parts]
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = c - com
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, (inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2])


def _inertia_matrix(inertia) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in inertia)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _mesh_xml(kind, name, mesh, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    path = mesh / kind / f"{name}.obj"
    tag = "visual" if kind == "visual" else "collision"
    return (f'<{tag}><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><geometry><mesh filename="{path}"/></geometry>'
            f'</{tag}>')


def _link_xml(name, inertial, mesh, meshes=(), collisions: bool = True) -> str:
    """A link with an inertial and the Panda meshes ``meshes = [(mesh name, xyz, rpy), ...]`` in its frame (as
    visual shapes, and as collision shapes with ``collisions``)."""
    parts = [f'<link name="{name}">', inertial]
    for mesh_name, xyz, rpy in meshes:
        visual = "visual" if (mesh / "visual" / f"{mesh_name}.obj").exists() else "collision"
        parts.append(_mesh_xml(visual, mesh_name, mesh, xyz, rpy))
    for mesh_name, xyz, rpy in meshes if collisions else ():
        parts.append(_mesh_xml("collision", mesh_name, mesh, xyz, rpy))
    parts.append("</link>")
    return "".join(parts)


def _joint_xml(name, kind, parent, child, xyz, rpy, limits=None) -> str:
    text = (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>')
    if kind == "revolute":
        lower, upper, velocity, effort = limits
        text += (f'<axis xyz="0 0 1"/><limit lower="{lower:.10g}" upper="{upper:.10g}" velocity="{velocity:.10g}" '
                 f'effort="{effort:.10g}"/><dynamics damping="0" friction="0"/>')
    return text + "</joint>"


def urdf_text(extra_links: str = "", collisions: bool = True) -> str:
    """The FR3 (arm; flange, hand and fixed fingers merged into ``fr3_link7``) as URDF text.

    Parameters
    ----------
    extra_links : str
        URDF ``<link>``/``<joint>`` elements appended inside ``<robot>`` (e.g. a tool fixed to ``fr3_link7``; the
        hand frame is :data:`HAND_IN_LINK` in that link's frame).
        Joint damping and friction are written as zero; the world adds them explicitly.
    collisions : bool
        The arm's own collision shapes (the Panda meshes). Without them the arm touches nothing and the URDF
        loads in a third of the time (PyBullet builds a convex hull of every collision mesh at each load).
    """
    mesh = mesh_dir()
    parts = ['<?xml version="1.0"?>', '<robot name="fr3">']
    zero = (0.0, 0.0, 0.0)
    for i in range(7):
        mass, com, inertia = LINK_INERTIALS[i]
        parts.append(_link_xml(f"fr3_link{i}", inertial_xml(mass, com, inertia), mesh, [(f"link{i}", zero, zero)],
                               collisions))
    # arm link 7 + flange (a frame, no mass) + hand + the two fixed fingers as one link in the link-7 frame
    eye, flange = np.eye(3), np.array(FLANGE_ORIGIN[0])
    hand_R = _rz(HAND_YAW)
    bodies = [(*LINK_INERTIALS[7], eye, np.zeros(3), "link7"),
              (HAND_MASS, HAND_COM, HAND_INERTIA, hand_R, flange, "hand")]
    finger_inertia = (2.3e-6, 2.3e-6, 7.5e-7, 0, 0, 0)
    for sign in (1.0, -1.0):
        yaw = 0.0 if sign > 0 else np.pi
        offset = np.array([0.0, sign * FINGER_OPENING / 2, FINGER_Z])
        bodies.append((FINGER_MASS, (0, 0.01, 0.02), finger_inertia, hand_R @ _rz(yaw), flange + hand_R @ offset,
                       "finger"))
    mass, com, inertia = combine_inertials([b[:5] for b in bodies])
    meshes = [(name, t, _rpy_from_matrix(R)) for _, _, _, R, t, name in bodies]
    parts.append(_link_xml("fr3_link7", inertial_xml(mass, com, inertia), mesh, meshes, collisions))
    for i, (xyz, rpy) in enumerate(JOINT_ORIGINS):
        limits = (JOINT_LIMITS_LOWER[i], JOINT_LIMITS_UPPER[i], VELOCITY_LIMITS[i], TORQUE_LIMITS[i])
        parts.append(_joint_xml(f"fr3_joint{i + 1}", "revolute", f"fr3_link{i}", f"fr3_link{i + 1}", xyz, rpy, limits))
    parts.append(extra_links)
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def cache_dir() -> Path:
    """Folder of generated files: ``$PITREPRO_CACHE`` or ``~/.cache/pitrepro``; created on demand."""
    path = Path(os.environ.get("PITREPRO_CACHE", Path.home() / ".cache" / "pitrepro"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_cached(text: str, stem: str) -> Path:
    """Write ``text`` to ``<cache>/<stem>-<sha1[:12]>.urdf`` unless that file exists; return its path."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = cache_dir() / f"{stem}-{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: concurrent writers produce the same content
    return path


def urdf_path(extra_links: str = "", collisions: bool = True) -> str:
    """Path of the generated FR3 URDF (:func:`urdf_text`), written once into the cache."""
    return str(write_cached(urdf_text(extra_links, collisions), "fr3"))


def link_to_hand(position, quaternion) -> tuple[np.ndarray, np.ndarray]:
    """Hand frame ``fr3_hand`` in the world from the world pose of :data:`HAND_LINK`'s link frame (w, x, y, z)."""
    from pitrepro import quaternion as Q

    q = np.asarray(quaternion, dtype=float)
    return (np.asarray(position, dtype=float) + Q.rotate(q, HAND_IN_LINK[0]), Q.multiply(q, HAND_IN_LINK[1]))


def flange_to_tcp() -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(position (3,), quaternion (w, x, y, z))`` of the hand TCP in the flange frame."""
    half = HAND_YAW / 2
    return np.array([0.0, 0.0, HAND_TCP_Z]), np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
