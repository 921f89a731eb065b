"""The small robot interface between controllers and a robot (simulated or real).

Controllers (:mod:`pitrepro.control`) and the control loop read a :class:`RobotState` and send joint torques;
they never import pybullet. :mod:`pitrepro.sim.world` implements :class:`Robot` for the PyBullet FR3.

Frames and signs

- ``position``, ``quaternion`` ``(w, x, y, z)``: the tool centre point (the object frame of the paper, Sec. III)
  in the world (robot base) frame.
- ``linear_velocity``, ``angular_velocity``: the TCP twist in world coordinates.
- ``jacobian``: shape ``(6, n)``, rows ``[linear; angular]`` of the TCP twist in world coordinates.
- ``wrench``: ``(fx, fy, fz, mx, my, mz)`` measured by the wrist force/torque sensor, **expressed in the tool
  frame**, equal to the wrench the environment (and gravity of the tool) exerts on the tool, about the TCP.
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class RobotState:
    """One reading of the robot; all arrays are float numpy arrays (see module docstring for frames)."""

    t: float
    q: np.ndarray  # (n,) joint positions, rad
    dq: np.ndarray  # (n,) joint velocities, rad/s
    position: np.ndarray  # (3,) TCP position, m
    quaternion: np.ndarray  # (4,) TCP orientation (w, x, y, z)
    linear_velocity: np.ndarray  # (3,) m/s, world
    angular_velocity: np.ndarray  # (3,) rad/s, world
    jacobian: np.ndarray  # (6, n) world-frame TCP Jacobian, rows [linear; angular]
    gravity: np.ndarray  # (n,) joint torques that hold the robot (and tool) against gravity
    wrench: np.ndarray  # (6,) wrist sensor reading in the tool frame
    mass_matrix: np.ndarray | None = None  # (n, n) joint-space inertia, when the robot provides it

    def check_finite(self) -> None:
        """Raise ``ValueError`` naming the first field that holds NaN or inf."""
        for name in ("q", "dq", "position", "quaternion", "linear_velocity", "angular_velocity", "jacobian",
                     "gravity", "wrench"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"robot state field {name!r} contains NaN or inf")
        if self.mass_matrix is not None and not np.all(np.isfinite(self.mass_matrix)):
            raise ValueError("robot state field 'mass_matrix' contains NaN or inf")


class Robot(Protocol):
    """What a controller may use of a robot."""

    dt: float  #: control period, s
    torque_limits: np.ndarray  #: (n,) absolute joint torque limits, Nm

    def read(self) -> RobotState:
        """The current state."""

    def command(self, tau: np.ndarray) -> None:
        """Joint torques for the next period (the robot itself adds nothing, not even gravity compensation)."""

    def step(self) -> None:
        """Advance one control period."""
