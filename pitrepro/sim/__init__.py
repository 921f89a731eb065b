"""PyBullet simulation of the Franka Research 3 (the "robot" of Sec. V).

- :mod:`pitrepro.sim.fr3`: the FR3 URDF generated from Franka's published parameters (limits, inertials, hand),
  ``urdf_path()``, ``JOINT_LIMITS_LOWER/UPPER``, ``VELOCITY_LIMITS``, ``TORQUE_LIMITS``, ``HOME_Q``.
- :mod:`pitrepro.sim.world`: ``World(WorldConfig(...))``, a DIRECT-mode world at 1 kHz with the arm under torque
  control holding a tool on a wrist force/torque sensor; ``world.robot`` implements :class:`pitrepro.robot.Robot`;
  ``SimulationDiverged`` is raised when the simulation blows up.
- :mod:`pitrepro.sim.kinematics`: ``ChainModel``, the robot's own model of the loaded URDF (TCP pose, Jacobian,
  hold torques, mass matrix in double precision; the world's state and IK come from it).
- :mod:`pitrepro.sim.scene`: environment bodies, static or driven through the dynamics (rods along a
  :class:`pitrepro.wire.Wire` with ``Rod.drive``, boxes) and ``demo_wire()``.
- :mod:`pitrepro.sim.thread`: ``ThreadSpec``, the thread at a rod's free end (a helical force law on the tool),
  ``ThreadState`` (engaged, advance, turns, seated).
- :mod:`pitrepro.sim.tools`: ``Tool`` (shapes, inertia, pose in the hand, sensor, friction) and its builders
  ``ring()``, ``rod_tip()``.

Controllers never import this package; they see only :class:`pitrepro.robot.RobotState`.
"""

from pitrepro.config import import_quietly as _import_quietly

_import_quietly("pybullet")  # pybullet prints its build time from C at import; keep it off the terminal
