"""A PyBullet world: the FR3 under torque control at 1 kHz holding a tool, plus environment bodies.

:class:`World` loads the FR3 of :mod:`pitrepro.sim.fr3` with the tool (:mod:`pitrepro.sim.tools`) as one more
link, on a fixed joint ``tool_joint`` that carries the wrist force/torque sensor; the tool's frame is the
paper's object frame. :class:`SimRobot` is its :class:`pitrepro.robot.Robot`: joint torques held for one period,
and the state read in one compiled call per period from PyBullet's joint state and the robot's own model of the
loaded URDF (:mod:`pitrepro.sim.kinematics`, as a real FR3's controller uses its model). Environment bodies
(:mod:`pitrepro.sim.scene`) are static or driven through the dynamics, a rod may carry a thread
(:mod:`pitrepro.sim.thread`), and the tool may be a bushing on a rod (:mod:`pitrepro.sim.bushing`).

Built so because the controller must see only what a real FR3 reports: the joint state, its model's pose and
Jacobian of the *nominal* object frame (the robot believes the nominal grasp) and a wrist sensor. The reading,
``RobotState.wrench``, is :func:`wrist_reading` (numpy; compiled in :mod:`pitrepro.sim._sensor_kernel`): the
wrench of the environment and the tool's gravity on the tool, about the TCP, in the nominal tool frame, with the
tool's weight in it (:meth:`World.tool_gravity_wrench` is that part). The same configuration and command sequence
give bitwise identical trajectories.

Modelling choices (joints, tool, contacts, solver, collision filtering, sensor): ``docs/departures.md#simulation``.

Usage::

    world = World(WorldConfig(tool="ring"))           # or tool=pitrepro.sim.tools.ring(...), any Tool
    rod = world.add_rod(wire, radius=0.005, thread=ThreadSpec(pitch=0.005, turns=2.5))
    rod.rotate_about_clamp(rotation_vector)           # placement before the run (teleports)
    world.reset_tcp(*rod.current_wire().frame(0.05), actual=True)
    world.add_bushing(rod, BushingSpec())             # optional: the tool a bushing on the rod (a force law)
    for k in range(n):
        rod.drive(r(t), omega(t))                     # the operator's motion, through the dynamics
        world.robot.command(world.robot.read().gravity)
        world.robot.step()
        thread = world.thread_state(rod)              # engaged, advance, turns, seated, ...
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro.robot import RobotState
from pitrepro.sim import fr3, scene, tools
from pitrepro.sim import _sensor_kernel as _S
from pitrepro.sim._sensor_kernel import _NO_REACTION, _sensor_reading, _state_kernel
from pitrepro.sim.kinematics import ChainModel, damped_ik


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
    #: m, PyBullet's ``contactBreakingThreshold`` (its default 0.02); process-global (``docs/departures.md#simulation``)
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


class SimState(RobotState):
    """A :class:`pitrepro.robot.RobotState` of the simulated FR3 whose ``mass_matrix`` is computed when it is first
    read (the robot's model, :mod:`pitrepro.sim.kinematics`, at the state's joint positions: the same numbers as
    computing it at once): the AIC reads it only every ``inertia_update_period`` periods. Assigning
    ``mass_matrix`` replaces it.

    Its arrays: ``position``, ``quaternion`` the nominal object frame (TCP) in the world; ``linear_velocity``,
    ``angular_velocity`` ``= J dq``; ``jacobian (6, 7)`` of the TCP point, world frame, rows ``[linear; angular]``;
    ``gravity (7,)`` the joint torques that hold arm and tool against gravity (at zero velocity and acceleration);
    ``wrench (6,)`` the wrist reading :func:`wrist_reading`; ``mass_matrix (7, 7)`` unless
    ``WorldConfig.mass_matrix=False``."""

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


def wrist_reading(reaction, sensor_position, sensor_quaternion) -> np.ndarray:
    """The wrist force/torque sensor's reading from the sensor joint's reaction, in numpy: the readable reference
    of the compiled reading (:mod:`pitrepro.sim._sensor_kernel`) that :meth:`World.sensor_wrench` and the state's
    ``wrench`` use; ``tests/test_sim.py`` checks that the kernels compute this.

    Parameters
    ----------
    reaction : array-like, shape (6,)
        The sensor joint ``tool_joint``'s reaction as PyBullet reports it (``getJointState(...)[2]``): the force
        (N) and moment (N m) of the hand on the tool, about the tool's centre of mass, in the tool's inertial frame.
    sensor_position : array-like, shape (3,)
        The tool's centre of mass in the nominal TCP frame, m.
    sensor_quaternion : array-like, shape (4,), (w, x, y, z)
        The tool's inertial frame in the nominal TCP frame.

    Returns
    -------
    ndarray, shape (6,)
        ``(f, m)``: the wrench that the environment and the tool's gravity exert on the tool (less its inertial
        force ``m a`` when the hand accelerates), about the TCP, in the nominal TCP frame. The tool's weight is in
        it (:meth:`World.tool_gravity_wrench` is that part).
    """
    reaction = np.asarray(reaction, dtype=float)
    if reaction.shape != (6,):
        raise ValueError(f"reaction must be 6 numbers (force, moment), got shape {reaction.shape}")
    f_hand, m_hand = reaction[:3], reaction[3:]  # the hand on the tool, about its centre of mass, inertial frame
    R = Q.matrix_from_quaternion(sensor_quaternion)  # the tool's inertial frame -> the nominal TCP frame
    f = -R @ f_hand  # the rest on the tool: minus the hand's force (the tool's own balance), TCP frame, N
    m = -R @ m_hand + np.cross(np.asarray(sensor_position, dtype=float), f)  # moved to the TCP: m + r_com x f, N m
    return np.concatenate([f, m])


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
    """A PyBullet DIRECT world with the FR3 and a tool (modelling choices: ``docs/departures.md#simulation``).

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
        PyBullet link index of the tool: links ``0..6`` are the arm's links 1..7 (``6`` = :data:`fr3.HAND_LINK`,
        with hand and fingers merged), the tool is ``7``.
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
        # the state's arrays in _state_kernel's record: q, dq, the model's evaluation, the wrench
        self._state_layout = _S.layout(fr3.N_JOINTS)
        self._inverse_velocity_limits = (1.0 / fr3.VELOCITY_LIMITS).tolist()
        self._divergence_factor = float(config.divergence_factor)  # read once, like every other config entry
        self._speed_bound = self._divergence_factor * float(np.min(fr3.VELOCITY_LIMITS))
        self.robot = SimRobot(self)
        self.bodies = [self.robot_id]
        self.environment = []
        self._threads = []
        self._bushings = []
        self._law_force = (0.0, 0.0, 0.0)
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
        self._sensor_R, self._sensor_in_tcp_p = _S.pack(self._sensor_in_tcp_p, self._sensor_in_tcp_q)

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
        m = self.model
        out = np.empty(self._state_layout.size)
        _state_kernel(tuple(ql), tuple(dql), _NO_REACTION if reaction is None else reaction,
                      self._sensor_link is not None, m.joint_R, m.joint_t, m.tcp_p, m.tcp_q, m.masses, m.coms,
                      m.gravity, self._sensor_R, self._sensor_in_tcp_p, out)
        state = SimState(t=self.t, **_S.unpack(out, self._state_layout))
        if self.config.mass_matrix:
            state._mass_of = m
        return state

    def sensor_wrench(self, reaction=None) -> np.ndarray:
        """Wrist sensor reading ``(6,)``: wrench of environment + tool gravity on the tool, about the TCP, tool frame
        (:func:`wrist_reading`, compiled).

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
        rod.meta.update(max_sag=float(max_sag), max_length=float(max_length))  # how its pieces were cut
        self._register(rod)
        if thread is not None:
            rod.thread = Thread(self, rod, thread)
            self._threads.append(rod.thread)
        return rod

    def add_bushing(self, rod: scene.Rod, spec=None):
        """Make the tool a bushing on ``rod``: a force law (:mod:`pitrepro.sim.bushing`) in place of the tool's
        contact shapes, which no longer touch the rod's pieces; returns the
        :class:`pitrepro.sim.bushing.RodBushing`.

        The tool frame is the bore's centre, its x axis the bore's axis. The law is stepped before each physics
        step beside the thread's; its force on the tool is in :meth:`law_force`. The explicit law must be stable
        on what the tool's frame carries, the arm's effective mass at the current joint positions
        (:func:`pitrepro.sim.bushing.effective_mass`; the tool alone is far lighter), else ``ValueError``.

        Parameters
        ----------
        rod : scene.Rod
            A rod of this world (:meth:`add_rod`).
        spec : pitrepro.sim.bushing.BushingSpec, optional
            Default ``BushingSpec()``.
        """
        from pitrepro.sim.bushing import BushingSpec, RodBushing, check, effective_mass, piece_spans

        spec = BushingSpec() if spec is None else spec
        if not isinstance(spec, BushingSpec):
            raise ValueError(f"spec must be a BushingSpec, got {spec!r}")
        if self.tool_link is None:
            raise ValueError("a bushing needs a tool (WorldConfig.tool)")
        if not isinstance(rod, scene.Rod) or not any(body is rod for body in self.environment):
            raise ValueError("rod must be a rod of this world (World.add_rod)")
        if any(b.rod is rod for b in self._bushings):
            raise ValueError("this rod has a bushing already")
        mass, inertia = effective_mass(self.model, self.joint_state()[0])
        check(spec, self.config.dt, mass, inertia)
        for piece in rod.ids:  # the law is the only contact between the tool and the rod
            p.setCollisionFilterPair(self.robot_id, piece, self.tool_link, -1, 0, physicsClientId=self.client)
        spans = piece_spans(rod.wire, scene.MAX_SHAPES_PER_PIECE, rod.meta.get("max_sag", scene.DEFAULT_MAX_SAG),
                            rod.meta.get("max_length", 0.1))
        bushing = RodBushing(self, rod, spec, spans)
        rod.bushing = bushing
        self._bushings.append(bushing)
        return bushing

    def law_force(self) -> tuple:
        """The force (N, world frame, ``(3,)`` tuple) that the force laws (bushings and threads) applied on the
        tool for the last step: the rod's force on the bearing where no contact shape carries it."""
        return self._law_force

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
        fx = fy = fz = 0.0  # the bushings' and threads' forces on the tool, summed for law_force
        for law in (*self._bushings, *self._threads):
            law.apply()
            fx, fy, fz = fx + law.force[0], fy + law.force[1], fz + law.force[2]
        self._law_force = (fx, fy, fz)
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
