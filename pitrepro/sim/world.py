"""A PyBullet world: the FR3 under torque control at 1 kHz holding a tool, plus environment bodies.

Usage::

    world = World(WorldConfig(tool="ring"))           # or tool=pitrepro.sim.tools.ring(...), any Tool
    rod = world.add_rod(wire, radius=0.005, thread=ThreadSpec(pitch=0.005, turns=2.5))
    rod.rotate_about_clamp(rotation_vector)           # placement before the run (teleports)
    world.reset_tcp(*rod.current_wire().frame(0.05), actual=True)
    for k in range(n):
        rod.drive(r(t), omega(t))                     # the operator's motion, through the dynamics
        state = world.robot.read()
        world.robot.command(state.gravity)
        world.robot.step()
        thread = world.thread_state(rod)              # engaged, advance, turns, seated, ...

Model
-----
- The FR3 of :mod:`pitrepro.sim.fr3` (fixed base at the world origin, ``URDF_USE_INERTIA_FROM_FILE``), default
  velocity motors disabled, joint torques applied with ``TORQUE_CONTROL`` (zero-order hold between
  :meth:`SimRobot.command` calls), gravity ``-g z``, link damping set to zero (PyBullet's default is not
  physical). Optional viscous joint damping and Coulomb joint friction (a velocity motor with target 0 whose force
  is capped at the friction torque) are off by default.
- The tool (a :class:`pitrepro.sim.tools.Tool`: shapes, inertia, pose in the hand, sensor, friction) is an extra
  URDF link attached to the hand by a fixed joint ``tool_joint`` that carries the force/torque sensor (its parent
  is ``fr3_link7``, into which the flange, hand and fingers are merged, see :mod:`pitrepro.sim.fr3`; the joint
  origin is the hand frame :data:`fr3.HAND_IN_LINK` times the grasp pose). So the robot has 8 links: ``0..6`` arm
  links 1..7 (``6`` = :data:`fr3.HAND_LINK` with hand and fingers), ``7`` = :attr:`World.tool_link`. The tool's
  frame is the *object frame* of the paper. ``WorldConfig.tool`` takes a Tool or the shorthands ``"ring"`` /
  ``"rod_tip"`` (:func:`pitrepro.sim.tools.ring` / :func:`~pitrepro.sim.tools.rod_tip` from the config's
  ``ring_*``, ``peg_*``, ``tool_mass`` and ``tool_friction``); ``tool=None``: the TCP is the hand's TCP and the
  wrench reads zero.
- Grasp offset error: the tool is physically attached at ``nominal * offset(grasp_offset_position,
  grasp_offset_rpy)`` (offset in the nominal object frame, URDF roll-pitch-yaw), while the robot keeps reporting
  the **nominal** object frame, as a real robot that believes the nominal grasp would.
- Environment bodies (:mod:`pitrepro.sim.scene`): rods are *driven* by default, i.e. held by fixed constraints
  and moved through the dynamics by :meth:`scene.Rod.drive` (an operator's hand, the clamp), so that contacts see
  their velocity; boxes are static unless ``driven=True``. The world carries a driven body's weight (an external
  force at its centre of mass before every step) and applies the forces of the rods' threads
  (:mod:`pitrepro.sim.thread`).

Frames and sign conventions of :class:`pitrepro.robot.RobotState`
-----------------------------------------------------------------
- ``position``/``quaternion``: nominal object frame (TCP) in the world; ``linear_velocity``/``angular_velocity``
  ``= J dq``; ``jacobian`` (6, 7) of the TCP point, world frame, rows ``[linear; angular]``.
- ``wrench = (f, m)``: the wrench that the environment **and the tool's own gravity** exert on the tool, about
  the TCP, in the (nominal) tool frame. It is measured as minus the sensor joint's reaction wrench, so when the
  hand accelerates it also contains minus the tool's inertial force ``-m a`` (as a real wrist sensor does). At
  rest in free space it reads the tool weight ``m g`` pointing down (gravity is *not* removed; subtract
  :meth:`World.tool_gravity_wrench` for the contact part). A tool with ``sensor=False`` reads zero.
- ``gravity``: joint torques that hold arm + tool against gravity (what ``calculateInverseDynamics`` gives at
  zero velocity and acceleration). ``mass_matrix`` (7, 7) (computed when first read, :class:`SimState`)
  unless ``WorldConfig.mass_matrix=False``.

Contact parameters (:class:`WorldConfig`; see also :mod:`pitrepro.sim.scene` on collision margins)
----------------------------------------------------------------------------------------------
The ring/rod pair is a tight-clearance contact between compound convex shapes (the ring's capsules and handle box
on the rod's chain of capsules, held in link-less bodies, :mod:`pitrepro.sim.scene`). Capsule against capsule is
Bullet's cheapest convex pair (closed-form closest points), hence a ring of capsules rather than boxes.

- Collision margin: none is added to the nominal geometry. Capsules and spheres are exact; boxes and implicit
  cylinders keep their nominal faces (Bullet shrinks the core by the margin and adds it back). The URDF is loaded
  with ``URDF_USE_IMPLICIT_CYLINDER``: without it PyBullet turns cylinders into convex hulls whose margin makes
  them longer. So the nominal clearance of the ring on the rod is the simulated one.
- ``contactSlop = contact_slop`` (instead of PyBullet's 1 mm, which would eat most of the ring's clearance):
  PyBullet lets shapes rest this deep inside each other without correction, so the resting penetration equals
  the slop (``test_contact_wrench_matches_sensor_and_push``).
- ``contactERP = erp = frictionERP = contact_erp``: the fraction of any deeper penetration (and of a driving
  constraint's error, see :class:`scene.Body`) removed per step, a velocity-level correction. Split impulse does
  not act on these multibody contacts, so it is left at PyBullet's defaults.
- ``numSolverIterations = solver_iterations`` is only a cap: Bullet's solver (projected Gauss-Seidel, warm
  started from the previous step's impulses) stops after the first iteration in which the largest velocity
  change it applied to any row, squared, is at most ``solverResidualThreshold = solver_residual_threshold``
  ((m/s)^2; PyBullet's default 1e-7). Ours, 1e-5, ends an iteration sweep once no row moved by more than about
  3 mm/s, i.e. about 3 um per 1 ms step, well below ``contact_slop``; the contacts' iterations are a large part
  of each step, and this threshold ends them after a few instead of a few tens. A seeded mini-sweep of both
  experiments gave the same outcomes and contact forces as the default (see the README's speed notes). The
  threshold ends the driving constraints' rows too, so a driven rod yields a little more under a steady push
  (``test_a_driven_rod_at_rest_holds_a_50_newton_push``): still a small fraction of the ring's clearance, and far
  stiffer than a real rod of that size.
- Restitution 0, spinning/rolling friction 0, cone friction on (``enableConeFriction``). PyBullet multiplies the
  friction coefficients of the two bodies in contact: the tool gets its ``friction`` and environment bodies 1.0
  by default, so the pair coefficient is the tool's.
- ``contactBreakingThreshold = contact_breaking_threshold`` (half PyBullet's default). Bullet grows every AABB by
  this distance (broadphase pairs) and keeps contact points, including *speculative* ones at a positive distance,
  up to about ``threshold x`` the smaller shape's bounding radius. Those become solver rows, and setting up
  contact rows on the articulated arm is the largest part of ``stepSimulation`` on the ring/rod scene, so the
  smaller threshold is cheaper with the same trajectories; still smaller values weaken the speculative contacts
  that stop a ring thrown across its clearance (``test_ring_slammed_across_its_clearance_stays_tight``). **The
  value is process-global in PyBullet** (Bullet's ``gContactBreakingThreshold``, not per client): every
  :class:`World` sets it when created, and worlds alive at the same time share the value of the last one created.
- Arm collisions (``arm_collisions=False``, the default): the arm's links get collision group/mask 0, so only the
  tool touches the environment; a world without visual shapes (``visual_shapes=False``, a run that is not drawn)
  loads the arm without its collision meshes at all (a third of the URDF's load time: PyBullet builds a convex
  hull of each mesh at every load). This is a deliberate modelling choice: in these
  experiments the held tool is what touches the rods and boxes (the ring/rod trajectories are bitwise identical
  with and without arm collisions, ``test_arm_collisions_do_not_change_the_ring_on_rod_run``), and it saves the
  collision work for the hand's meshes near the rod. Set ``arm_collisions=True`` when the arm itself may hit
  something. The robot has no self-collision either way (no ``URDF_USE_SELF_COLLISION``).

The state's pose, Jacobian, twist, hold torques and mass matrix (and :meth:`World.tcp_pose`,
:meth:`World.tool_pose`, the IK of :meth:`World.reset_tcp`) come from the robot's own model of the loaded URDF
(:class:`pitrepro.sim.kinematics.ChainModel`, as a real FR3's controller uses its model), in double precision and
in one compiled call per period; PyBullet itself reports link poses in single precision (1e-7 m apart from the
model's, within 1e-6 m in ``tests/test_kinematics.py``). The joint positions and velocities and the sensor's reaction are
PyBullet's.

Determinism: one DIRECT client per world, ``deterministicOverlappingPairs=1``; nothing random happens inside
the physics, so the same configuration and command sequence give bitwise identical trajectories. ``seed``
initialises :attr:`World.rng` (for disturbances drawn by the caller).
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro.robot import RobotState
from pitrepro.sim import fr3, scene, tools
from pitrepro.sim.kinematics import ChainModel, damped_ik, state_kernel, state_slices


class SimulationDiverged(RuntimeError):
    """The simulation produced NaN or joint velocities far above the FR3 limits."""


@dataclass
class WorldConfig:
    """Parameters of :class:`World` (SI units)."""

    dt: float = 1e-3  #: physics and control period, s
    seed: int = 0  #: seed of :attr:`World.rng`
    #: a :class:`pitrepro.sim.tools.Tool`, or the shorthands "ring" / "rod_tip" (built from the fields below), or None
    tool: object = "ring"
    grasp_offset_position: tuple = (0.0, 0.0, 0.0)  #: grasp error, m, in the nominal object frame
    grasp_offset_rpy: tuple = (0.0, 0.0, 0.0)  #: grasp error, rad (URDF roll-pitch-yaw)
    gravity: float = 9.81  #: m/s^2, along -z
    q0: tuple = tuple(fr3.HOME_Q)  #: initial joint positions
    # ring tool
    ring_inner_radius: float = 0.0065  #: m (rod radius 5 mm + 1.5 mm clearance)
    ring_wall: float = 0.004  #: diameter of the ring's wire (torus tube), m
    ring_segments: int = 16  #: capsules forming the ring (a polygonal torus)
    ring_offset: float = 0.03  #: ring centre below the hand TCP along the hand's z axis, m
    # peg tool ("rod_tip")
    peg_radius: float = 0.006  #: m
    peg_length: float = 0.08  #: m
    peg_protrusion: float = 0.05  #: tip beyond the hand TCP, m
    tool_mass: float = 0.2  #: kg
    tool_friction: float = 0.3  #: Coulomb friction of the tool (times the body's, 1.0 by default)
    # joints
    joint_damping: float = 0.0  #: viscous joint damping, Nm s/rad (Franka's description: 0.003)
    joint_friction: float = 0.0  #: Coulomb joint friction, Nm (Franka's description: 0.2)
    # solver and contacts
    solver_iterations: int = 50
    #: (m/s)^2, the solver stops when no row's velocity change in an iteration, squared, exceeds it (PyBullet's
    #: ``solverResidualThreshold``, its default 1e-7)
    solver_residual_threshold: float = 1e-5
    contact_erp: float = 0.2
    contact_slop: float = 5e-5  #: m
    #: m, PyBullet's ``contactBreakingThreshold`` (its default 0.02); process-global, see the module docstring
    contact_breaking_threshold: float = 0.01
    #: let the arm (base, links 1-8, hand, fingers) collide with the environment; False: only the tool does
    arm_collisions: bool = False
    #: load the robot's (and tool's) visual meshes; False skips them (most of the load time of a world, nothing
    #: changes in the physics) for a world that is never drawn: PyBullet's camera and :mod:`pitrepro.viz` see
    #: no robot then
    visual_shapes: bool = True
    # divergence and state
    divergence_factor: float = 4.0  #: raise when |dq| > factor * velocity limit
    mass_matrix: bool = True  #: provide RobotState.mass_matrix

    def __post_init__(self):
        if not (np.isfinite(self.dt) and 0 < self.dt <= 0.01):
            raise ValueError(f"dt must be in (0, 0.01] s, got {self.dt}")
        if not (self.tool in ("ring", "rod_tip", None) or isinstance(self.tool, tools.Tool)):
            raise ValueError(f"tool must be 'ring', 'rod_tip', a pitrepro.sim.tools.Tool or None, got {self.tool!r}")
        for name in ("grasp_offset_position", "grasp_offset_rpy"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be 3 finite numbers, got {getattr(self, name)!r}")
        if len(self.q0) != fr3.N_JOINTS:
            raise ValueError(f"q0 must have {fr3.N_JOINTS} entries, got {len(self.q0)}")
        for name in ("ring_inner_radius", "ring_wall", "peg_radius", "peg_length", "tool_mass"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.ring_segments < 6:
            raise ValueError(f"ring_segments must be >= 6, got {self.ring_segments}")
        if self.joint_damping < 0 or self.joint_friction < 0:
            raise ValueError("joint_damping and joint_friction must be >= 0")
        if not (float(self.solver_iterations).is_integer() and self.solver_iterations >= 1):
            raise ValueError(f"solver_iterations must be an integer >= 1, got {self.solver_iterations!r}")
        for name in ("divergence_factor", "solver_residual_threshold", "contact_breaking_threshold"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")


# ----------------------------------------------------------------------------------------------- tool geometry
def _origin_xml(position, quaternion):
    rpy = p.getEulerFromQuaternion(Q.to_xyzw(quaternion).tolist())
    return f'<origin xyz="{fr3._fmt(position)}" rpy="{fr3._fmt(rpy)}"/>'


def _geometry_xml(kind, dims):
    """URDF geometry element of a tool shape (PyBullet's URDF parser also reads ``<capsule>``)."""
    if kind == "box":
        return f'<box size="{fr3._fmt(2 * np.asarray(dims))}"/>'
    if kind in ("cylinder", "capsule"):
        return f'<{kind} radius="{dims[0]:.10g}" length="{dims[1]:.10g}"/>'
    if kind == "sphere":
        return f'<sphere radius="{dims[0]:.10g}"/>'
    raise ValueError(f"unknown tool shape kind {kind!r}")


def tool_nominal_pose(config: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Nominal object frame in the hand frame ``fr3_hand``: ``position (3,)``, ``quaternion (4,)``."""
    tool = tools.from_config(config)
    if tool is None:
        return np.array([0.0, 0.0, fr3.HAND_TCP_Z]), np.array([1.0, 0.0, 0.0, 0.0])
    return tool.position.copy(), tool.quaternion.copy()


def tool_shapes(config: WorldConfig):
    """Collision shapes of the config's tool in its own (object) frame (:attr:`tools.Tool.shapes`), its centre of
    mass and principal-axis inertia ``(ixx, iyy, izz)`` (empty for no tool)."""
    tool = tools.from_config(config)
    if tool is None:
        return [], np.zeros(3), (0.0, 0.0, 0.0)
    return tool.shapes, tool.com, tool.inertia[:3]


def tool_urdf(config: WorldConfig) -> str:
    """URDF text of the tool link and its sensor joint (empty without a tool)."""
    tool = tools.from_config(config)
    if tool is None:
        return ""
    position, quaternion = tool.position, tool.quaternion
    error_q = Q.from_xyzw(p.getQuaternionFromEuler(list(map(float, config.grasp_offset_rpy))))
    error_p = np.asarray(config.grasp_offset_position, dtype=float)
    actual_p = position + Q.rotate(quaternion, error_p)
    actual_q = Q.multiply(quaternion, error_q)
    hand_p, hand_q = fr3.HAND_IN_LINK  # the hand is merged into fr3_link7: express the grasp in that link's frame
    actual_p, actual_q = hand_p + Q.rotate(hand_q, actual_p), Q.multiply(hand_q, actual_q)
    parts = ['<link name="tool">', fr3.inertial_xml(tool.mass, tool.com, tool.inertia)]
    for kind, dims, pos, quat in tool.shapes:
        parts.append(f'<collision>{_origin_xml(pos, quat)}<geometry>{_geometry_xml(kind, dims)}</geometry></collision>')
    rgba = " ".join(f"{v:.6g}" for v in tool.rgba)
    for kind, dims, pos, quat in tool.shapes:  # visuals for the Meshcat mirror / GUI
        parts.append(f'<visual>{_origin_xml(pos, quat)}<geometry>{_geometry_xml(kind, dims)}</geometry>'
                     f'<material name="tool"><color rgba="{rgba}"/></material></visual>')
    parts.append("</link>")
    parts.append(f'<joint name="tool_joint" type="fixed"><parent link="fr3_link7"/><child link="tool"/>'
                 f'{_origin_xml(actual_p, actual_q)}</joint>')
    return "\n".join(parts)


# ------------------------------------------------------------------------------------------------------ robot
_NO_REACTION = (0.0,) * 6  #: the reaction passed to _state_kernel without a sensor


class SimState(RobotState):
    """A :class:`pitrepro.robot.RobotState` of the simulated FR3 whose ``mass_matrix`` is computed when it is first
    read (the robot's model, :mod:`pitrepro.sim.kinematics`, at the state's joint positions: the same numbers as
    computing it at once): the AIC reads it only every ``inertia_update_period`` periods. Assigning
    ``mass_matrix`` replaces it."""

    _mass_of = None  #: the model whose mass matrix at ``q`` is pending, None once computed or assigned

    @property
    def mass_matrix(self):
        model = self._mass_of
        if model is not None:
            self._mass = model.mass_matrix_of(self.q)
            self._mass_of = None
        return self._mass

    @mass_matrix.setter
    def mass_matrix(self, value):
        self._mass = value
        self._mass_of = None


@kernel
def _saturate(tau, limits, out) -> bool:
    """``out = clip(tau, -limits, limits)`` (as Python's ``min(max(v, -l), l)``); False when ``tau`` holds NaN or
    inf (a non-finite sum)."""
    total = 0.0
    for i in range(tau.shape[0]):
        total += tau[i]
    if not math.isfinite(total):
        return False
    for i in range(tau.shape[0]):
        out[i] = min(max(tau[i], -limits[i]), limits[i])
    return True


@kernel
def _state_kernel(ql, dql, reaction, sensor, joint_R, joint_t, tcp_p, tcp_q, masses, coms, gravity, sensor_R, sensor_p,
                  out):
    """The per-period state into ``out (19 + 9 n,)``: ``q``, ``dq`` (from the tuples ``ql, dql`` PyBullet reported),
    then the model's evaluation (:func:`pitrepro.sim.kinematics.state_kernel`: position, quaternion, jacobian,
    twist, hold torques) and the wrist reading of :meth:`World.sensor_wrench` from the sensor joint's
    ``reaction`` (zeros without a ``sensor``), in the same arithmetic."""
    n = len(ql)
    if out.shape[0] != 19 + 9 * n:
        raise ValueError("_state_kernel: out must have 19 + 9 n entries")
    q, dq = out[0:n], out[n:2 * n]
    for i in range(n):
        q[i], dq[i] = ql[i], dql[i]
    state_kernel(q, dq, joint_R, joint_t, tcp_p, tcp_q, masses, coms, gravity, False, out[2 * n:13 + 9 * n])
    w = out[13 + 9 * n:19 + 9 * n]
    if sensor:
        _sensor_reading(reaction, sensor_R, sensor_p, w)
    else:
        for i in range(6):
            w[i] = 0.0


@kernel
def _sensor_reading(reaction, R, p, w):
    """The wrist reading :meth:`World.sensor_wrench` into ``w (6,)``: minus the sensor joint's ``reaction`` (the
    hand on the tool, about the tool's centre of mass, its inertial frame), rotated by ``R`` into the TCP frame
    and moved to the TCP (the centre of mass at ``p`` in the TCP frame)."""
    rx, ry, rz, rmx, rmy, rmz = reaction
    a, b, c = R[0, 0], R[0, 1], R[0, 2]
    d, e, f = R[1, 0], R[1, 1], R[1, 2]
    g, h, i = R[2, 0], R[2, 1], R[2, 2]
    fx, fy, fz = -(a * rx + b * ry + c * rz), -(d * rx + e * ry + f * rz), -(g * rx + h * ry + i * rz)
    px, py, pz = p[0], p[1], p[2]
    w[0], w[1], w[2] = fx, fy, fz
    w[3] = -(a * rmx + b * rmy + c * rmz) + py * fz - pz * fy
    w[4] = -(d * rmx + e * rmy + f * rmz) + pz * fx - px * fz
    w[5] = -(g * rmx + h * rmy + i * rmz) + px * fy - py * fx


class SimRobot:
    """The simulated FR3 as a :class:`pitrepro.robot.Robot` (created by :class:`World`; do not build directly).

    Attributes
    ----------
    dt : float
        Control period (= physics step), s.
    torque_limits, velocity_limits : ndarray, shape (7,)
        FR3 joint torque (Nm) and velocity (rad/s) limits; read-only (copies): :meth:`command` saturates to them.
    """

    def __init__(self, world: "World"):
        self._world = world
        self.dt = world.config.dt
        self._limits = fr3.TORQUE_LIMITS.copy()
        self._saturated = np.empty(fr3.N_JOINTS)  # command's work array
        self._velocity_limits = fr3.VELOCITY_LIMITS.copy()
        self._tau = [0.0] * fr3.N_JOINTS  # the held torque as Python floats
        self._state = None

    @property
    def torque_limits(self) -> np.ndarray:
        """FR3 joint torque limits, Nm, shape (7,) (a copy)."""
        return self._limits.copy()

    @property
    def velocity_limits(self) -> np.ndarray:
        """FR3 joint velocity limits, rad/s, shape (7,) (a copy)."""
        return self._velocity_limits.copy()

    @property
    def tau(self) -> np.ndarray:
        """The torque currently applied (after saturation), shape (7,)."""
        return np.array(self._tau)

    def command(self, tau) -> None:
        """Joint torques ``(7,)`` Nm held for the next periods; saturated to :attr:`torque_limits`.

        Raises
        ------
        ValueError
            If ``tau`` has the wrong shape or contains NaN or inf.
        """
        if type(tau) is not np.ndarray or tau.dtype != np.float64:
            tau = np.asarray(tau, dtype=float)
        if tau.shape != (fr3.N_JOINTS,):
            raise ValueError(f"tau must have shape ({fr3.N_JOINTS},), got {tau.shape}")
        saturated = self._saturated
        if not _saturate(tau, self._limits, saturated):
            raise ValueError(f"tau contains NaN or inf: {tau}")
        self._tau = saturated.tolist()

    def step(self) -> None:
        """Apply the held torque for one period and advance the physics.

        Raises
        ------
        SimulationDiverged
            When the joint state becomes NaN or a joint velocity exceeds ``divergence_factor`` times its limit.
        """
        self._world._step(self._tau)
        self._state = None

    def read(self) -> RobotState:
        """The current state (computed once per step and cached; arrays must not be modified in place)."""
        if self._state is None:
            self._state = self._world._compute_state()
        return self._state


# ------------------------------------------------------------------------------------------------------ world
class World:
    """A PyBullet DIRECT world with the FR3 and a tool; see the module docstring for frames and parameters.

    Parameters
    ----------
    config : WorldConfig, optional

    Attributes
    ----------
    client : int
        PyBullet client id.
    robot : SimRobot
        The :class:`pitrepro.robot.Robot` interface.
    robot_id : int
        PyBullet body id of the FR3 (with the tool link).
    tool_link : int or None
        PyBullet link index of the tool.
    bodies : list of int
        Body ids of everything in the world (robot first), for the Meshcat mirror.
    environment : list of scene.Body
        The environment bodies added with :meth:`add_rod` / :meth:`add_box`.
    rng : numpy.random.Generator
        Seeded with ``config.seed``.
    t : float
        Simulated time since the last :meth:`reset`, s.
    """

    def __init__(self, config: WorldConfig | None = None):
        self.config = config = config if config is not None else WorldConfig()
        self.rng = np.random.default_rng(config.seed)
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -config.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=config.dt, numSubSteps=0, numSolverIterations=config.solver_iterations,
            deterministicOverlappingPairs=1, erp=config.contact_erp, contactERP=config.contact_erp,
            frictionERP=config.contact_erp, contactSlop=config.contact_slop, enableConeFriction=1,
            contactBreakingThreshold=config.contact_breaking_threshold,
            solverResidualThreshold=config.solver_residual_threshold, physicsClientId=c)
        self.tool = tools.from_config(config)
        # the arm's collision meshes only where they are used: arm collisions, or a world that is drawn (the
        # Meshcat scene draws them in place of the large visual meshes, and the renders frame the arm by them)
        self.urdf = fr3.urdf_path(tool_urdf(config), collisions=config.arm_collisions or config.visual_shapes)
        self.robot_id = p.loadURDF(self.urdf, useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
                                   | (0 if config.visual_shapes else p.URDF_IGNORE_VISUAL_SHAPES),
                                   physicsClientId=c)
        n_links = p.getNumJoints(self.robot_id, physicsClientId=c)
        self.joints = list(range(fr3.N_JOINTS))
        self.tool_link = n_links - 1 if self.tool is not None else None
        self._sensor_link = self.tool_link if self.tool is not None and self.tool.sensor else None
        self._read_joints = self.joints + ([self._sensor_link] if self._sensor_link is not None else [])
        for link in range(-1, n_links):
            p.changeDynamics(self.robot_id, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             physicsClientId=c)
        for j in self.joints:
            p.changeDynamics(self.robot_id, j, jointDamping=config.joint_damping, physicsClientId=c)
        # motors off (or a velocity motor at zero speed capped at the Coulomb friction torque)
        p.setJointMotorControlArray(self.robot_id, self.joints, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * fr3.N_JOINTS,
                                    forces=[config.joint_friction] * fr3.N_JOINTS, physicsClientId=c)
        if not config.arm_collisions:
            # collision group 0 / mask 0: the arm links take part in no collision pair at all (the robot has
            # no self-collision anyway); only the tool link touches the environment
            for link in range(-1, n_links):
                if link != self.tool_link:
                    p.setCollisionFilterGroupMask(self.robot_id, link, 0, 0, physicsClientId=c)
        if self.tool_link is not None:
            p.changeDynamics(self.robot_id, self.tool_link, lateralFriction=self.tool.friction,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=0.0, physicsClientId=c)
            if self.tool.sensor:
                p.enableJointForceTorqueSensor(self.robot_id, self.tool_link, True, physicsClientId=c)
        # nominal TCP in the link frame of HAND_LINK (the hand frame is HAND_IN_LINK in it)
        tcp_p, tcp_q = tool_nominal_pose(config)
        hand_p, hand_q = fr3.HAND_IN_LINK
        tcp_in_link = (hand_p + Q.rotate(hand_q, tcp_p), Q.multiply(hand_q, tcp_q))
        with open(self.urdf) as urdf:  # the robot's own model of the same bodies (kinematics, gravity, inertia)
            self.model = ChainModel(urdf.read(), tcp_in_link, config.gravity)
        # the state's arrays in _state_kernel's buffer: q, dq, the model's evaluation (the twist split into its
        # linear and angular parts), the wrench
        n = fr3.N_JOINTS
        position, quaternion, jacobian, twist, hold = state_slices(n, 2 * n)
        self._state_slices = (slice(0, n), slice(n, 2 * n), position, quaternion, jacobian,
                              slice(twist.start, twist.start + 3), slice(twist.start + 3, twist.stop), hold,
                              slice(hold.stop, hold.stop + 6))
        self._inverse_velocity_limits = (1.0 / fr3.VELOCITY_LIMITS).tolist()
        self._divergence_factor = float(config.divergence_factor)  # read once, like every other config entry
        self._speed_bound = self._divergence_factor * float(np.min(fr3.VELOCITY_LIMITS))
        self.robot = SimRobot(self)
        self.bodies = [self.robot_id]
        self.environment = []
        self._threads = []
        self._weights = []
        self._steps = 0
        self._resets = 0
        self.t = 0.0
        self.reset(config.q0)
        # PyBullet reports the reaction of the sensor joint about the child's centre of mass, in the child's
        # inertial frame: the pose of that frame in the nominal object frame is constant
        if self.tool_link is not None:
            ls = p.getLinkState(self.robot_id, self.tool_link, computeForwardKinematics=1, physicsClientId=self.client)
            tp, tq = np.array(ls[0]), Q.from_xyzw(ls[1])
        else:
            tp, tq = self.tcp_pose()
        cp, cq = self.tcp_pose()
        self._sensor_in_tcp_q = Q.multiply(Q.conjugate(cq), tq)
        self._sensor_in_tcp_p = Q.rotate(Q.conjugate(cq), tp - cp)
        self._sensor_R = np.ascontiguousarray(Q.matrix_from_quaternion(self._sensor_in_tcp_q))

    # ------------------------------------------------------------------------------------------- state
    def reset(self, q) -> None:
        """Put the arm at joint positions ``q (7,)`` with zero velocity, zero the held torque and set ``t = 0``."""
        q = np.asarray(q, dtype=float)
        if q.shape != (fr3.N_JOINTS,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be {fr3.N_JOINTS} finite joint positions, got {q}")
        for j in self.joints:
            p.resetJointState(self.robot_id, j, float(q[j]), 0.0, physicsClientId=self.client)
        self.robot._tau = [0.0] * fr3.N_JOINTS
        self.robot._state = None
        self._joints = None
        self.t = 0.0
        self._resets += 1

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities, shapes (7,), (7,)."""
        q, dq, _ = self._joint_lists()
        return np.array(q), np.array(dq)

    def _joint_lists(self) -> tuple[list, list, tuple | None]:
        """Joint positions, velocities (Python lists) and the sensor joint's reaction (PyBullet's 6-tuple, or None
        without a tool), from one ``getJointStates`` call (each call copies the whole body state: hot path)."""
        states = p.getJointStates(self.robot_id, self._read_joints, self.client)  # positional: hot path
        n = fr3.N_JOINTS
        return [s[0] for s in states[:n]], [s[1] for s in states[:n]], states[n][2] if len(states) > n else None

    def _hand_pose(self):
        ls = p.getLinkState(self.robot_id, fr3.HAND_LINK, computeForwardKinematics=1, physicsClientId=self.client)
        return fr3.link_to_hand(ls[4], Q.from_xyzw(ls[5]))

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Nominal object frame in the world: ``position (3,)``, ``quaternion (4,)`` (w, x, y, z), from the robot's
        model at the current joint positions."""
        position, quaternion, _, _, _ = self._model_state(False)
        return position, quaternion

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Actual object frame (the tool link, including the grasp error) in the world, from the model (the tool's
        link frame, :attr:`pitrepro.sim.kinematics.ChainModel.end_p`)."""
        if self.tool_link is None:
            return self.tcp_pose()
        position, quaternion, _, _, _ = self._model_state(True)
        return position, quaternion

    def _model_state(self, end: bool):
        """The model at the current joint state (:meth:`pitrepro.sim.kinematics.ChainModel.evaluate`)."""
        ql, dql, _ = self._joints if self._joints is not None else self._joint_lists()
        if not math.isfinite(sum(ql) + sum(dql)):
            raise ValueError(f"the joint state is not finite: q={ql}, dq={dql}")
        return self.model.evaluate(np.array(ql), np.array(dql), end)

    def _compute_state(self) -> RobotState:
        # hot path (once per control period): the joint lists read right after the last step (``self._joints``)
        # and the robot's own model (pitrepro.sim.kinematics: TCP pose, Jacobian, twist and hold torques) with the
        # wrist reading in one compiled call, double precision, into one buffer that the state's arrays view
        ql, dql, reaction = self._joints if self._joints is not None else self._joint_lists()
        n, m = fr3.N_JOINTS, self.model
        out = np.empty(19 + 9 * n)
        _state_kernel(tuple(ql), tuple(dql), _NO_REACTION if reaction is None else reaction,
                      self._sensor_link is not None, m.joint_R, m.joint_t, m.tcp_p, m.tcp_q, m.masses, m.coms,
                      m.gravity, self._sensor_R, self._sensor_in_tcp_p, out)
        q, dq, position, quaternion, jacobian, linear, angular, hold, wrench = self._state_slices
        state = SimState(t=self.t, q=out[q], dq=out[dq], position=out[position], quaternion=out[quaternion],
                         linear_velocity=out[linear], angular_velocity=out[angular],
                         jacobian=out[jacobian].reshape(6, n), gravity=out[hold], wrench=out[wrench])
        if self.config.mass_matrix:
            state._mass_of = m
        return state

    def sensor_wrench(self, reaction=None) -> np.ndarray:
        """Wrist sensor reading ``(6,)``: wrench of environment + tool gravity on the tool, about the TCP, tool frame.

        ``reaction``: the sensor joint's reaction as PyBullet reports it (read now when not given).
        """
        if self._sensor_link is None:
            return np.zeros(6)
        if reaction is None:
            reaction = p.getJointState(self.robot_id, self.tool_link, physicsClientId=self.client)[2]
        reaction = tuple(float(v) for v in reaction)
        if len(reaction) != 6:
            raise ValueError(f"reaction must be 6 numbers (force, moment), got {len(reaction)}")
        w = np.empty(6)
        _sensor_reading(reaction, self._sensor_R, self._sensor_in_tcp_p, w)
        return w

    def tool_gravity_wrench(self, quaternion=None) -> np.ndarray:
        """Wrench ``(6,)`` of the tool's gravity about the TCP in the tool frame (at the current pose by default)."""
        if self.tool_link is None:
            return np.zeros(6)
        if quaternion is None:
            quaternion = self.tcp_pose()[1]
        com_tcp = self._sensor_in_tcp_p
        f = Q.rotate(Q.conjugate(quaternion), np.array([0.0, 0.0, -self.tool.mass * self.config.gravity]))
        return np.concatenate([f, np.cross(com_tcp, f)])

    # ------------------------------------------------------------------------------------ environment
    def add_rod(self, wire, radius: float = 0.005, friction: float = 1.0, max_sag: float = scene.DEFAULT_MAX_SAG,
                max_length: float = 0.1, thread=None, driven: bool = True, density: float = scene.DRIVEN_DENSITY,
                max_force: float = scene.DEFAULT_DRIVE_FORCE) -> scene.Rod:
        """Add a rod of ``radius`` m following ``wire`` (a chain of capsules, :func:`scene.add_rod`).

        Parameters
        ----------
        wire : pitrepro.wire.Wire
            The rod's shape and pose; its start frame is the clamp.
        radius : float
        friction : float
            Body friction coefficient (the pair coefficient is this times the tool's friction).
        max_sag, max_length : float
            Largest arc-to-chord deviation and capsule length, m (see :func:`scene.rod_pieces`).
        thread : pitrepro.sim.thread.ThreadSpec, optional
            A thread at the rod's free end (:mod:`pitrepro.sim.thread`); its state is :meth:`thread_state`.
        driven : bool
            True (default): a solid rod of ``density`` (:data:`scene.DRIVEN_DENSITY`: its mass is only seen by the
            solver) held at its pose by fixed constraints of at most ``max_force`` N (and N m), its weight
            carried by the hold, moved through the dynamics by :meth:`scene.Rod.drive`. False: a static
            (kinematic) rod.

        Returns
        -------
        scene.Rod
            ``rotate_about_clamp``/``set_pose`` place it before a run, ``drive`` moves it during a run.
        """
        if thread is not None:
            from pitrepro.sim.thread import Thread, check

            check(thread, wire.length, self)
        rod = scene.add_rod(self.client, wire, radius, friction, max_sag, max_length, driven=driven,
                            density=density, max_force=max_force, dt=self.config.dt, erp=self.config.contact_erp)
        self._register(rod)
        if thread is not None:
            rod.thread = Thread(self, rod, thread)
            self._threads.append(rod.thread)
        return rod

    def add_box(self, half_extents, position, quaternion=(1.0, 0.0, 0.0, 0.0), friction: float = 1.0,
                driven: bool = False, density: float = scene.DRIVEN_DENSITY,
                max_force: float = scene.DEFAULT_DRIVE_FORCE) -> scene.Body:
        """Add a box of ``half_extents (3,)`` m at a world pose (w, x, y, z); static unless ``driven`` (then a
        solid of ``density`` moved by :meth:`scene.Body.drive_pose`, see :meth:`add_rod`)."""
        box = scene.add_box(self.client, half_extents, position, quaternion, friction, driven=driven,
                            density=density, max_force=max_force, dt=self.config.dt, erp=self.config.contact_erp)
        self._register(box)
        return box

    def add_shapes(self, shapes, position, quaternion=(1.0, 0.0, 0.0, 0.0), *, name: str = "body",
                   friction: float = 1.0, driven: bool = False, density: float = scene.DRIVEN_DENSITY,
                   max_force: float = scene.DEFAULT_DRIVE_FORCE, rgba=(0.6, 0.6, 0.65, 1.0)) -> scene.Body:
        """Add an environment object given as data: convex ``shapes`` (see :func:`scene.create_compound_bodies`)
        with its frame at a world pose; static, or ``driven`` as in :meth:`add_rod`."""
        body = scene.make_body(self.client, shapes, position, quaternion, name=name, rgba=rgba, friction=friction,
                               driven=driven, density=density, max_force=max_force, dt=self.config.dt,
                               erp=self.config.contact_erp)
        self._register(body)
        return body

    def add_body(self, body: scene.Body) -> scene.Body:
        """Add a body made elsewhere in this world's client (e.g. by :func:`scene.make_body`): it joins
        :attr:`environment` and, when driven, the world carries its weight before every step.

        Raises
        ------
        ValueError
            If it belongs to another client, was added already, or is driven with another time step or ``erp``
            than this world's (its drive would lead by the wrong time).
        """
        if not isinstance(body, scene.Body):
            raise ValueError(f"body must be a pitrepro.sim.scene.Body, got {type(body).__name__}")
        if body.client != self.client:
            raise ValueError(f"body {body.name!r} belongs to PyBullet client {body.client}, not {self.client}")
        if any(existing is body for existing in self.environment):
            raise ValueError(f"body {body.name!r} was added already")
        lead = self.config.dt * (1.0 / self.config.contact_erp - 1.0)
        if body.driven and not (math.isclose(body.dt, self.config.dt) and math.isclose(body.lead, lead)):
            raise ValueError(f"driven body {body.name!r} was made for dt={body.dt}, lead={body.lead}; this world steps "
                             f"at dt={self.config.dt} with erp={self.config.contact_erp} (pass dt and erp to make_body)")
        self._register(body)
        return body

    def thread_state(self, rod):
        """The :class:`pitrepro.sim.thread.ThreadState` of ``rod``'s thread at the current state."""
        if getattr(rod, "thread", None) is None:
            raise ValueError("this rod has no thread (add it with add_rod(..., thread=ThreadSpec(...)))")
        return rod.thread.state()

    def _register(self, body: scene.Body) -> None:
        for k, piece in enumerate(body.ids) if body.driven else ():
            mass = p.getDynamicsInfo(piece, -1, physicsClientId=self.client)[0]
            self._weights.append((piece, body, k, [0.0, 0.0, mass * self.config.gravity]))
        self.bodies.extend(body.ids)
        self.environment.append(body)
        self.robot._state = None
        self._joints = None

    def contact_wrench(self, body) -> np.ndarray:
        """Total contact wrench ``(6,)`` that ``body`` exerts on the tool: ``(f, m)`` world frame, about the TCP.

        Summed over the contact points of the last step (normal force plus both friction directions);
        ``body`` is a :class:`scene.Body` or a body id. Zeros without a tool.
        """
        if self.tool_link is None:
            return np.zeros(6)
        points = self.tool_contacts(body)
        centre = self.tcp_pose()[0]
        f_total, m_total = np.zeros(3), np.zeros(3)
        for pt in points:
            f = (pt[9] * np.array(pt[7]) + pt[10] * np.array(pt[11]) + pt[12] * np.array(pt[13]))
            f_total += f
            m_total += np.cross(np.array(pt[5]) - centre, f)
        return np.concatenate([f_total, m_total])

    def penetration(self, body) -> float:
        """Deepest penetration (m, >= 0) between the tool and ``body`` at the last step."""
        if self.tool_link is None:
            return 0.0
        return max([0.0] + [-pt[8] for pt in self.tool_contacts(body)])

    def tool_contacts(self, body) -> list:
        """PyBullet contact points of the last step between the tool and ``body`` (a :class:`scene.Body` or an id)."""
        if self.tool_link is None:
            return []
        ids = body.ids if isinstance(body, scene.Body) else (int(body),)
        points = []
        for body_id in ids:
            points.extend(p.getContactPoints(bodyA=self.robot_id, bodyB=body_id, linkIndexA=self.tool_link,
                                             physicsClientId=self.client))
        return points

    # --------------------------------------------------------------------------------------------- IK
    def reset_tcp(self, position, quaternion, actual: bool = False, q_start=None, tolerance: float = 1e-7,
                  max_iterations: int = 200) -> np.ndarray:
        """Reset the arm so that the object frame is at a world pose (damped least-squares IK); return ``q (7,)``.

        Parameters
        ----------
        position : array-like, shape (3,)
        quaternion : array-like, shape (4,), (w, x, y, z)
        actual : bool
            Place the *actual* tool frame (including the grasp error) instead of the nominal TCP; use it to
            thread a ring on a rod despite a grasp error.
        q_start : array-like, shape (7,), optional
            Initial guess and null-space preference (default :data:`fr3.HOME_Q`).

        The first half of the ``max_iterations`` always pulls towards ``q_start`` in the null space (the posture);
        the second half converges to ``tolerance`` and stops there. Pose and Jacobian are the robot's model's.

        Raises
        ------
        ValueError
            If the pose is not reachable within the joint limits (residual above 1e-4 m / 1e-3 rad).
        """
        target_p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(target_p)):
            raise ValueError("target position contains NaN or inf")
        if int(max_iterations) != max_iterations or max_iterations < 2:
            raise ValueError(f"max_iterations must be an integer >= 2, got {max_iterations!r}")
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be positive and finite, got {tolerance!r}")
        target_q = Q.check_unit(quaternion, "target quaternion")
        q_pref = np.array(fr3.HOME_Q if q_start is None else q_start, dtype=float).reshape(-1)
        if q_pref.shape != (fr3.N_JOINTS,) or not np.all(np.isfinite(q_pref)):
            raise ValueError(f"q_start must be {fr3.N_JOINTS} finite joint positions, got {q_start!r}")
        lower, upper = fr3.JOINT_LIMITS_LOWER + 1e-3, fr3.JOINT_LIMITS_UPPER - 1e-3
        # the robot's model gives the pose and the Jacobian (double precision: the iteration reaches the tolerance),
        # the whole iteration in one compiled call (pitrepro.sim.kinematics.damped_ik)
        m = self.model
        end = bool(actual and self.tool_link is not None)
        frame_p, frame_q = (m.end_p, m.end_q) if end else (m.tcp_p, m.tcp_q)
        q, error = np.empty(fr3.N_JOINTS), np.empty(6)
        taken = damped_ik(target_p, target_q, q_pref, lower, upper, m.joint_R, m.joint_t, frame_p, frame_q, m.masses,
                          m.coms, end, float(tolerance), int(max_iterations), q, error)
        if taken < 0 or not (np.all(np.isfinite(q)) and np.all(np.isfinite(error))):
            raise ValueError("the IK produced a non-finite joint state (a non-finite model or target)")
        self.reset(q)
        if np.linalg.norm(error[:3]) > 1e-4 or np.linalg.norm(error[3:]) > 1e-3:
            raise ValueError(f"pose not reachable within the FR3 joint limits: residual "
                             f"{np.linalg.norm(error[:3]):.3g} m, {np.linalg.norm(error[3:]):.3g} rad")
        return q

    def _step(self, tau) -> None:
        p.setJointMotorControlArray(self.robot_id, self.joints, p.TORQUE_CONTROL, forces=tau,
                                    physicsClientId=self.client)
        for piece, body, k, force in self._weights:  # driven bodies: their weight is carried by the operator's hold
            p.applyExternalForce(piece, -1, force, body.com_tuples[k], p.WORLD_FRAME, self.client)
        for thread in self._threads:
            thread.apply()
        p.stepSimulation(physicsClientId=self.client)
        self._steps += 1
        self.t += self.config.dt
        self._joints = ql, dql, _ = self._joint_lists()
        # divergence check in scalar code (hot path): NaN or inf anywhere makes the sum non-finite; the per-joint
        # ratio is only computed when some speed exceeds the factor times the smallest velocity limit
        if not math.isfinite(sum(ql) + sum(dql)):
            raise SimulationDiverged(f"joint state became NaN/inf at t = {self.t:.4f} s: q={ql}, dq={dql}")
        if (max(dql) > self._speed_bound or min(dql) < -self._speed_bound) and max(
                [abs(v) * k for v, k in zip(dql, self._inverse_velocity_limits)]) > self._divergence_factor:
            j = int(np.argmax(np.abs(dql) * self._inverse_velocity_limits))
            raise SimulationDiverged(
                f"joint {j + 1} velocity {dql[j]:.3g} rad/s exceeds {self._divergence_factor:g} x its limit "
                f"{fr3.VELOCITY_LIMITS[j]} rad/s at t = {self.t:.4f} s (unstable controller or contact)")

    def step(self) -> None:
        """Advance one period with the held torque (same as ``world.robot.step()``)."""
        self.robot.step()

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
