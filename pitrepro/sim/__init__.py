"""PyBullet simulation of the Franka Research 3 (the "robot" of Sec. V).

- :mod:`pitrepro.sim.fr3`: the FR3 URDF generated from Franka's published parameters (limits, inertials, hand),
  ``urdf_path()``, ``JOINT_LIMITS_LOWER/UPPER``, ``VELOCITY_LIMITS``, ``TORQUE_LIMITS``, ``HOME_Q``.
- :mod:`pitrepro.sim.world`: ``World(WorldConfig(...))``, a DIRECT-mode world at 1 kHz with the arm under torque
  control holding a tool on a wrist force/torque sensor; ``world.robot`` implements :class:`pitrepro.robot.Robot`;
  ``SimulationDiverged`` is raised when the simulation blows up.
- :mod:`pitrepro.sim.scene`: kinematic environment bodies (rods along a :class:`pitrepro.wire.Wire`, boxes) and
  ``demo_wire()``.

Controllers never import this package; they see only :class:`pitrepro.robot.RobotState`.
"""
