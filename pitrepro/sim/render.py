"""Rendered pictures of a PyBullet world (the mockup of the paper's Fig. 5 left), offscreen, no display needed.

PyBullet's CPU renderer (``getCameraImage`` with ``ER_TINY_RENDERER``) draws the visual shapes of every body
(FR3 meshes, the rod's capsules, the ring, the thread) in DIRECT mode.  :func:`render` frames the camera on the
task: the axis-aligned bounding boxes of the environment bodies and the tool (``getAABB``), seen from a yaw and
pitch, at the distance where their perspective projection fills the view (:func:`framing`).

The result keeps the segmentation mask, so that a test (or a caption) can say which bodies are in view.
"""

from dataclasses import dataclass

import numpy as np
import pybullet as p


@dataclass
class Render:
    """One camera image of a world."""

    rgb: np.ndarray  #: (height, width, 3) uint8
    body: np.ndarray  #: (height, width) int, the body unique id seen at each pixel (-1: background)
    target: np.ndarray  #: (3,) point the camera looks at, m
    distance: float  #: camera distance to the target, m
    yaw: float  #: deg
    pitch: float  #: deg
    view: np.ndarray = None  #: (4, 4) view matrix (world to camera, OpenGL convention)
    projection: np.ndarray = None  #: (4, 4) projection matrix

    def pixel(self, points) -> np.ndarray:
        """Image coordinates ``(column, row)`` of world ``points`` ``(3,)`` or ``(n, 3)``; they may lie outside
        the image."""
        points = np.asarray(points, dtype=float)
        flat = np.atleast_2d(points)
        if flat.shape[1] != 3 or not np.all(np.isfinite(flat)):
            raise ValueError(f"points must be finite (3,) or (n, 3), got shape {points.shape}")
        clip = np.c_[flat, np.ones(len(flat))] @ (self.projection @ self.view).T
        ndc = clip[:, :2] / clip[:, 3:]
        height, width = self.body.shape
        uv = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height])
        return uv[0] if points.ndim == 1 else uv

    def pixels_of(self, body_ids) -> int:
        """Number of pixels where one of ``body_ids`` (an int or a sequence) is the nearest surface."""
        ids = np.atleast_1d(np.asarray(body_ids, dtype=int))
        return int(np.isin(self.body, ids).sum())


def aabb_points(client: int, bodies) -> np.ndarray:
    """The 8 corners of the bounding box of every ``(body_id, link)`` in ``bodies``: ``(8 n, 3)``, m."""
    corners = []
    for body, link in bodies:
        lo, hi = (np.asarray(v, dtype=float) for v in p.getAABB(body, link, physicsClientId=client))
        corners.extend(np.where(np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)]), hi, lo))
    if not corners:
        raise ValueError("no bodies to frame")
    return np.array(corners)


def camera_axes(yaw: float, pitch: float) -> np.ndarray:
    """World directions of the camera's right, up and backward axes for PyBullet's ``yaw``/``pitch`` (deg, z up):
    rows of a ``(3, 3)`` array."""
    view = p.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=[0.0, 0.0, 0.0], distance=1.0, yaw=float(yaw),
                                               pitch=float(pitch), roll=0.0, upAxisIndex=2)
    return np.asarray(view, dtype=float).reshape(4, 4).T[:3, :3]  # column-major 4x4; rows: right, up, back


def framing(points, yaw: float = 45.0, pitch: float = -25.0, fov: float = 40.0, aspect: float = 4.0 / 3.0,
            margin: float = 1.1) -> tuple[np.ndarray, float]:
    """Target and camera distance at which every point is in a view of vertical field ``fov`` (deg) and width /
    height ``aspect``, seen from ``yaw``/``pitch``, with ``margin`` (> 1: room around the points).

    The target centres the points' extent across the view; the distance is the smallest at which the points'
    perspective projection fits, divided by ``margin`` in angle.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0 or not np.all(np.isfinite(points)):
        raise ValueError(f"points must be a non-empty finite (n, 3) array, got shape {points.shape}")
    if not (0.0 < fov < 180.0) or not margin > 0.0 or not aspect > 0.0:
        raise ValueError(f"fov must be in (0, 180) deg, margin and aspect > 0, got {fov}, {margin}, {aspect}")
    right, up, back = camera_axes(yaw, pitch)
    tan_v = np.tan(np.radians(fov) / 2.0) / margin
    tan_h = aspect * np.tan(np.radians(fov) / 2.0) / margin
    target = points.mean(axis=0)
    for _ in range(8):  # centre the perspective projection, then fit the distance; converges in a few rounds
        y = points - target
        across, vertical, depth = y @ right, y @ up, y @ back  # depth: toward the camera
        distance = float(np.max(np.maximum(depth + np.abs(vertical) / tan_v, depth + np.abs(across) / tan_h)))
        distance = max(distance, 1e-2)
        u = across / ((distance - depth) * tan_h)  # image coordinates in [-1, 1] (at this margin)
        v = vertical / ((distance - depth) * tan_v)
        target = target + 0.5 * distance * ((u.max() + u.min()) * tan_h * right + (v.max() + v.min()) * tan_v * up)
    y = points - target
    depth = y @ back
    distance = float(np.max(np.maximum(depth + np.abs(y @ up) / tan_v, depth + np.abs(y @ right) / tan_h)))
    return target, max(distance, 1e-2)


def camera_image(client: int, target, distance: float, yaw: float = 45.0, pitch: float = -25.0,
                 width: int = 800, height: int = 600, fov: float = 40.0, shadow: bool = True,
                 light_direction=(1.0, -1.0, 2.0)) -> Render:
    """Render the world of ``client`` from a camera orbiting ``target`` (PyBullet's yaw/pitch, deg, z up).

    Returns
    -------
    Render
    """
    target = np.asarray(target, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ValueError(f"target must be 3 finite numbers, got {target}")
    if not (np.isfinite(distance) and distance > 0.0):
        raise ValueError(f"distance must be positive, got {distance}")
    if int(width) < 8 or int(height) < 8:
        raise ValueError(f"width and height must be >= 8 pixels, got {width} x {height}")
    width, height = int(width), int(height)
    view = p.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=target.tolist(), distance=float(distance),
                                               yaw=float(yaw), pitch=float(pitch), roll=0.0, upAxisIndex=2,
                                               physicsClientId=client)
    near = max(1e-3, 0.05 * distance)
    projection = p.computeProjectionMatrixFOV(fov=float(fov), aspect=width / height, nearVal=near,
                                              farVal=20.0 * distance, physicsClientId=client)
    _, _, rgba, _, segmentation = p.getCameraImage(
        width, height, viewMatrix=view, projectionMatrix=projection, shadow=int(bool(shadow)),
        lightDirection=list(light_direction), renderer=p.ER_TINY_RENDERER, physicsClientId=client)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
    body = np.asarray(segmentation, dtype=np.int64).reshape(height, width)
    body = np.where(body < 0, -1, body & ((1 << 24) - 1))  # without the link index, if PyBullet packed it
    return Render(rgb=rgb, body=body, target=target, distance=float(distance), yaw=float(yaw),
                  pitch=float(pitch), view=np.asarray(view, dtype=float).reshape(4, 4).T,
                  projection=np.asarray(projection, dtype=float).reshape(4, 4).T)


def render(world, yaw: float = 45.0, pitch: float = -25.0, width: int = 800, height: int = 600,
           fov: float = 40.0, margin: float = 1.1, robot_links=(6, 7), shadow: bool = True) -> Render:
    """Render a :class:`pitrepro.sim.world.World`, framed on the task: its environment bodies and the tool.

    Parameters
    ----------
    world : pitrepro.sim.world.World
    yaw, pitch : float
        Camera direction about the framed centre, deg (PyBullet's convention).
    robot_links : sequence of int or "all"
        Arm links framed besides the environment and the tool (default the wrist and the hand; ``"all"``: the
        whole arm, ``()``: none).
    """
    targets = [(body_id, -1) for body in world.environment for body_id in body.ids]
    if world.tool_link is not None:
        targets.append((world.robot_id, world.tool_link))
    n_links = p.getNumJoints(world.robot_id, physicsClientId=world.client)
    if isinstance(robot_links, str):
        if robot_links != "all":
            raise ValueError(f"robot_links must be a sequence of link indices or 'all', got {robot_links!r}")
        robot_links = range(-1, n_links)
    for link in robot_links:
        if not -1 <= int(link) < n_links:
            raise ValueError(f"robot link {link} does not exist (the arm has links -1 .. {n_links - 1})")
        targets.append((world.robot_id, int(link)))
    target, distance = framing(aabb_points(world.client, targets), yaw, pitch, fov, width / height, margin)
    return camera_image(world.client, target, distance, yaw, pitch, width, height, fov, shadow)
