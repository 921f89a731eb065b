"""Meshcat mirror of a PyBullet world: live view, recorded animation and a static HTML export.

:class:`Scene` reads the visual shapes of PyBullet bodies (``getVisualShapeData``: Panda/FR3 meshes, boxes,
spheres, cylinders, capsules, several shapes on one link, multi-link bodies) and builds the same objects in a Meshcat scene tree
``/meshcat/pitrepro/body<id>/link<l>/shape<i>``.  Every command is kept by the scene itself, so that

- :meth:`Scene.static_html` always works, with or without a running Meshcat server: it packs the recorded
  commands (objects, last poses, animation) with Meshcat's bundled viewer script into one self-contained HTML
  page;
- :meth:`Scene.show` returns an ``IPython.display.HTML`` iframe whose ``srcdoc`` is that page: it stays in the
  notebook output after nbconvert and needs no server to be viewed;
- a live Meshcat server (``meshcat.Visualizer()``, a zmq/websocket process on localhost) is optional.  It is
  started in a background thread that the constructor waits for (``wait`` seconds at most), so that the address
  printed by the cell that made the scene works once that cell ends (:meth:`Scene.live_link`); commands issued
  before the server is up are replayed when it is.  It is skipped under ``PITREPRO_FAST=1`` unless ``force=True``.

Camera: framed on the task by default (:meth:`Scene.set_camera`, :func:`frame_box`): the bounding box of the
environment bodies and the tool fills most of the view, seen across its long axis from where the robot's arm
hides the least of it.

Frames: PyBullet reports a visual shape's local frame relative to its **link frame** (for the base: the base link
frame, not the centre of mass that ``getBasePositionAndOrientation`` returns; the two differ by the inertial
offset of ``getDynamicsInfo``); collision shapes are relative to the link's centre of mass.  Both are used here.

Meshes: OBJ/STL/DAE files are embedded as they are.  Meshes above ``mesh_budget_bytes`` (the 1-2 MB Panda visual
meshes) are replaced by the link's collision shapes when it has any (the Panda collision meshes, ~20-140 kB),
so that an exported notebook stays a few MB.  Meshes built from vertex lists (no file) are drawn from
``getMeshData`` when PyBullet returns their vertices and listed in :attr:`Scene.skipped` otherwise.
"""

import base64
import html
import os
import threading
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.config import fast_mode

_GEOM_SPHERE, _GEOM_BOX, _GEOM_CYLINDER, _GEOM_MESH, _GEOM_PLANE, _GEOM_CAPSULE = 2, 3, 4, 5, 6, 7


def _pose_matrix(position, quaternion_xyzw) -> np.ndarray:
    """4x4 homogeneous matrix of a PyBullet pose (quaternion ``(x, y, z, w)``)."""
    T = np.eye(4)
    T[:3, :3] = Q.matrix_from_quaternion(Q.from_xyzw(quaternion_xyzw))
    T[:3, 3] = position
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def _colour(rgba) -> tuple[int, float]:
    r, g, b, a = (float(c) for c in rgba)
    value = (int(round(np.clip(r, 0, 1) * 255)) << 16) | (int(round(np.clip(g, 0, 1) * 255)) << 8) \
        | int(round(np.clip(b, 0, 1) * 255))
    return value, float(np.clip(a, 0, 1))


#: Vertical field of view of Meshcat's default camera (``PerspectiveCamera(75, ...)`` in its viewer), degrees.
MESHCAT_FOV_DEG = 75.0


def _box(box) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = (np.asarray(v, dtype=float) for v in box)
    if lower.shape != (3,) or upper.shape != (3,) or not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError(f"a box is two finite corners (3,), got {box!r}")
    if np.any(upper < lower):
        raise ValueError(f"box corners out of order: lower {lower} > upper {upper}")
    return lower, upper


def _long_axis(extent) -> np.ndarray | None:
    """Unit horizontal axis (x or y, as a (3,) vector) along which a box is clearly longest, or None."""
    if max(extent[0], extent[1]) > 1.5 * min(extent[0], extent[1]):
        return np.array([1.0, 0.0, 0.0]) if extent[0] >= extent[1] else np.array([0.0, 1.0, 0.0])
    return None


def occlusion(box, position, target, obstacles, fov_deg: float = MESHCAT_FOV_DEG, aspect: float = 2.0) -> float:
    """Fraction of the points ``obstacles`` ``(N, 3)`` seen by the camera in front of the task box.

    A point counts when it lies in the camera's field of view and closer to the camera than the nearest corner
    of ``box`` (so it hides part of the task, or at least crowds the picture between the camera and the task).
    """
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    if len(obstacles) == 0:
        return 0.0
    lower, upper = _box(box)
    forward = np.asarray(target, dtype=float) - np.asarray(position, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    corners = np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1])
                        for z in (lower[2], upper[2])])
    nearest = float(np.min((corners - position) @ forward))
    rel = obstacles - position
    depth = rel @ forward
    tan_v = np.tan(np.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (depth > 1e-6) & (np.abs(rel @ right) < depth * tan_v * aspect) & (np.abs(rel @ up) < depth * tan_v)
    return float(np.mean(inside & (depth < nearest)))


def view_direction(box, obstacles=None, elevation_deg: float = 30.0, n_azimuths: int = 24, fill: float = 0.8,
                   aspect: float = 2.0, foreshortening: float = 0.3) -> np.ndarray:
    """Unit direction ``(3,)`` from the centre of ``box`` to a camera that shows the task well.

    Among ``n_azimuths`` directions around the vertical, ``elevation_deg`` above the horizontal, the camera
    placed by :func:`frame_box` is chosen that has the fewest ``obstacles`` (points ``(N, 3)`` along the robot
    arm) between it and the task (:func:`occlusion`), plus ``foreshortening`` times ``|cos|`` of the angle
    between the view and the box's long horizontal axis when it has one (a rod is seen across, not end-on).
    Ties go to the first candidate counted from the -y side.
    """
    lower, upper = _box(box)
    if not 0 < int(n_azimuths):
        raise ValueError(f"n_azimuths must be positive, got {n_azimuths}")
    centre = 0.5 * (lower + upper)
    long_axis = _long_axis(upper - lower)
    e = np.radians(elevation_deg)
    best, best_score = None, np.inf
    for k in range(int(n_azimuths)):
        azimuth = -np.pi / 2 + 2 * np.pi * k / int(n_azimuths)  # from -y, counter-clockwise
        horizontal = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        direction = np.cos(e) * horizontal + np.array([0.0, 0.0, np.sin(e)])
        score = 0.0 if long_axis is None else foreshortening * abs(horizontal @ long_axis)
        if obstacles is not None:
            position = frame_box((lower, upper), direction, fill=fill, aspect=aspect)
            score += occlusion((lower, upper), position, centre, obstacles, aspect=aspect)
        if score < best_score - 1e-12:
            best, best_score = direction, score
    return best


def frame_box(box, direction, target=None, fill: float = 0.8, aspect: float = 2.0,
              fov_deg: float = MESHCAT_FOV_DEG, min_distance: float = 0.05) -> np.ndarray:
    """Camera position ``(3,)`` on ``target + D * direction`` with the smallest ``D`` that keeps ``box`` in view.

    Every corner of the box lies within ``fill`` of the half-height (vertical field of view ``fov_deg``) and
    of the half-width (``aspect`` times as wide) of a camera looking from there at ``target`` (default: the box
    centre) with the world z axis up.  ``D`` is at least ``min_distance``.
    """
    lower, upper = _box(box)
    direction = np.asarray(direction, dtype=float)
    if direction.shape != (3,) or not np.all(np.isfinite(direction)) or np.linalg.norm(direction) == 0:
        raise ValueError(f"direction must be a finite non-zero (3,) vector, got {direction!r}")
    if not (0 < fill <= 1) or not aspect > 0 or not 0 < fov_deg < 180:
        raise ValueError(f"need 0 < fill <= 1, aspect > 0, 0 < fov_deg < 180; got {fill}, {aspect}, {fov_deg}")
    direction = direction / np.linalg.norm(direction)
    target = 0.5 * (lower + upper) if target is None else np.asarray(target, dtype=float)
    forward = -direction
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight down or up
        right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    corners = np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1])
                        for z in (lower[2], upper[2])]) - target
    tan_v = np.tan(np.radians(fov_deg) / 2) * fill
    tan_h = tan_v * aspect
    depth = corners @ direction  # towards the camera
    needed = np.maximum(depth + np.abs(corners @ right) / tan_h, depth + np.abs(corners @ up) / tan_v)
    distance = max(float(np.max(needed)), float(min_distance))
    return target + distance * direction


@dataclass
class _Element:
    """One drawn node: a shape of a link, posed as ``frame(body, link, kind) @ local``."""

    path: str
    body: int
    link: int
    kind: str  # "link" (visual shapes) or "com" (collision shapes)
    local: np.ndarray  # (4, 4)


class Scene:
    """A Meshcat scene that mirrors PyBullet bodies; see the module docstring.

    Parameters
    ----------
    world : pitrepro.sim.world.World, optional
        Mirror ``world.bodies`` of ``world.client`` now (else on the first :meth:`capture` / :meth:`mirror`).
    start_server : bool, optional
        Start a live Meshcat server (background thread).  Default: yes, except under ``PITREPRO_FAST=1``.
    force : bool
        Start the server even under ``PITREPRO_FAST=1``.
    wait : float
        Seconds (>= 0) the constructor waits for a live server it starts (it returns as soon as the server is
        up); 0 returns at once and leaves the server starting in the background.
    fps : float
        Frame rate of the recorded animation (one frame per :meth:`capture` call).
    mesh_budget_bytes : int
        Mesh files larger than this are replaced by the link's collision shapes when possible.

    Attributes
    ----------
    skipped : list of str
        Shapes that could not be drawn (e.g. a vertex-list mesh whose vertices PyBullet does not return).
    n_frames : int
        Animation frames recorded so far.
    """

    ROOT = "/meshcat/pitrepro"

    def __init__(self, world=None, start_server: bool | None = None, force: bool = False, fps: float = 25.0,
                 mesh_budget_bytes: int = 300_000, wait: float = 30.0):
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        if not (np.isfinite(wait) and wait >= 0):
            raise ValueError(f"wait must be a number of seconds >= 0, got {wait}")
        self.fps = float(fps)
        self.mesh_budget_bytes = int(mesh_budget_bytes)
        self.skipped: list[str] = []
        self._elements: list[_Element] = []
        self._mirrored: set[tuple[int, int]] = set()  # (client, body)
        self._client = None
        self._objects: dict[str, bytes] = {}  # path -> packed set_object
        self._transforms: dict[str, bytes] = {}  # path -> packed set_transform (latest)
        self._properties: dict[tuple[str, str], bytes] = {}  # (path, property) -> packed set_property
        self._animation = None  # meshcat.animation.Animation
        self._animation_packed = None
        self.n_frames = 0
        self._camera = {"fill": 0.8, "aspect": 2.0}  # set_camera() settings; empty = frame the task box
        self._task_box = None  # (lower, upper) (3,)
        self._robot = None  # PyBullet body id of the robot (from a World), excluded from the task box
        self._tool_link = None
        self._robot_points = None  # (N, 3) along the arm, first frame: what the camera avoids
        self._sent_position = self._sent_target = None
        self._lock = threading.Lock()
        self._vis = None
        self._server_error = None
        self._thread = None
        if start_server is None:
            start_server = not fast_mode()
        if force:
            start_server = True
        if start_server:
            # import meshcat here, in the caller's thread: importing it in the server thread at the same time as
            # the commands below import meshcat.commands leaves one of them with a partially initialised module
            import meshcat  # noqa: F401
            import meshcat.animation  # noqa: F401
            import meshcat.commands  # noqa: F401
            import meshcat.geometry  # noqa: F401

            self._thread = threading.Thread(target=self._start_server, daemon=True)
            self._thread.start()
            if wait > 0:
                self.wait_for_server(wait)
        if world is not None:
            self.mirror(world)

    # ------------------------------------------------------------------ server
    def _start_server(self):
        try:
            import meshcat

            vis = meshcat.Visualizer()  # prints its URL (also in `url`)
        except Exception as error:  # no server: the offline recording still works
            self._server_error = f"{type(error).__name__}: {error}"
            return
        with self._lock:
            self._vis = vis
            for path, data in self._objects.items():
                self._forward("set_object", path, data)
            for path, data in self._transforms.items():
                self._forward("set_transform", path, data)
            for (path, _), data in self._properties.items():
                self._forward("set_property", path, data)
            if self._animation_packed is not None:
                self._forward("set_animation", "", self._animation_packed)

    def _forward(self, kind: str, path: str, data: bytes):
        socket = self._vis.window.zmq_socket
        socket.send_multipart([kind.encode("utf-8"), path.encode("utf-8"), data])
        socket.recv()

    def wait_for_server(self, timeout: float = 10.0) -> bool:
        """Wait up to ``timeout`` s for the live server; True when it runs."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self._vis is not None

    @property
    def url(self) -> str | None:
        """Web address of the live viewer, or None (no server, or not up yet)."""
        return self._vis.url() if self._vis is not None else None

    def live_link(self, timeout: float = 30.0):
        """A link to the live viewer, displayed by a notebook cell (``IPython.display.HTML``).

        Waits up to ``timeout`` s for the server first, so that the link works when the cell ends. Without a
        server the text says why: none was started, it failed (:attr:`server_error`) or is not up yet.
        """
        from IPython.display import HTML

        if self._thread is None:
            return HTML("<p>No live Meshcat server (the scene is shown as a static recording below).</p>")
        if not self.wait_for_server(timeout):
            why = self._server_error or f"not up after {timeout:g} s; try scene.live_link() again"
            return HTML(f"<p>Live Meshcat viewer unavailable: {html.escape(why)}</p>")
        url = html.escape(self.url, quote=True)
        return HTML(f'<p>Live Meshcat viewer: <a href="{url}" target="_blank">{url}</a> (opens in a new tab; '
                    "it follows the simulation while it runs)</p>")

    @property
    def server_error(self) -> str | None:
        """Why the live server could not start, if it failed."""
        return self._server_error

    def close(self) -> None:
        """Stop the live server (if this scene started one); the recorded scene stays exportable."""
        if self._thread is not None:
            self._thread.join(10.0)
        if self._vis is not None:
            proc = getattr(self._vis.window, "server_proc", None)
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
            self._vis = None

    # ------------------------------------------------------------------ commands
    def _send(self, command) -> None:
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
        kind, path = data["type"], data["path"]
        with self._lock:
            if kind == "set_object":
                self._objects[path] = packed
            elif kind == "set_transform":
                self._transforms[path] = packed
            elif kind == "set_animation":
                self._animation_packed = packed
            elif kind == "set_property":
                self._properties[(path, data["property"])] = packed
            if self._vis is not None:
                self._forward(kind, path, packed)

    def _set_object(self, path: str, geometry, rgba) -> None:
        from meshcat.commands import SetObject
        from meshcat.geometry import MeshPhongMaterial
        from meshcat.path import Path

        colour, opacity = _colour(rgba)
        material = MeshPhongMaterial(color=colour, opacity=opacity, transparent=opacity < 1.0)
        self._send(SetObject(geometry, material, Path(tuple(path.strip("/").split("/")))))

    def _set_transform(self, path: str, T: np.ndarray) -> None:
        from meshcat.commands import SetTransform
        from meshcat.path import Path

        self._send(SetTransform(np.asarray(T, dtype=float), Path(tuple(path.strip("/").split("/")))))

    def set_camera(self, position=None, target=None, direction=None, fill: float = 0.8,
                   aspect: float = 2.0) -> None:
        """Point the viewer's camera at ``target`` from ``position`` (world coordinates, m, z up).

        By default both are chosen by :func:`frame_box` from the *task box* (see :attr:`task_box`): the
        axis-aligned bounding box of the environment bodies (every mirrored body except the robot) and of the
        tool link over all recorded frames, or of every mirrored body when the scene mirrors a bare PyBullet
        client.  The default framing is kept up to date as bodies are mirrored and frames captured, until an
        explicit ``position`` is given.

        Parameters
        ----------
        position : array_like (3,), optional
            Camera position.  Default: on the line through ``target`` along ``direction``, as close as the task
            box allows (:func:`frame_box`).
        target : array_like (3,), optional
            Point the camera looks at and orbits about.  Default: the centre of the task box.
        direction : array_like (3,), optional
            Direction from the target to the camera when ``position`` is not given (default: see
            :func:`view_direction`).
        fill : float
            Fraction of the view's half-width / half-height the task box may fill, in (0, 1].
        aspect : float
            Width / height of the view the framing is computed for (the notebook iframes are about 2:1).

        Notes
        -----
        Meshcat 0.3's viewer orbits about the origin of its scene and has no command to move the orbit target,
        so the mirrored bodies (``/meshcat/pitrepro``), the grid and the axes are shifted by ``-target`` and the
        camera is placed at ``position - target``: the picture is that of a camera at ``position`` looking at
        ``target``, and dragging orbits about the target.  :meth:`poses` stays in world coordinates.
        """
        values = {}
        for name, value in (("position", position), ("target", target), ("direction", direction)):
            if value is not None:
                value = np.asarray(value, dtype=float)
                if value.shape != (3,) or not np.all(np.isfinite(value)):
                    raise ValueError(f"camera {name} must be 3 finite numbers, got {value!r}")
                values[name] = value
        if "direction" in values and np.linalg.norm(values["direction"]) == 0:
            raise ValueError("camera direction must not be the zero vector")
        if not (np.isfinite(fill) and 0 < fill <= 1):
            raise ValueError(f"fill must be in (0, 1], got {fill}")
        if not (np.isfinite(aspect) and aspect > 0):
            raise ValueError(f"aspect must be positive, got {aspect}")
        self._camera = dict(values, fill=float(fill), aspect=float(aspect))
        self._apply_camera()

    @property
    def task_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lower, upper)`` corners ``(3,)`` of the task box (see :meth:`set_camera`), or None before mirroring."""
        if self._task_box is None:
            return None
        return self._task_box[0].copy(), self._task_box[1].copy()

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(position, target)`` ``(3,)`` of the camera as it is set now (world coordinates)."""
        settings = self._camera
        box = self._task_box
        if box is None:
            box = (np.zeros(3), np.zeros(3))
        target = settings.get("target", 0.5 * (box[0] + box[1]))
        if "position" in settings:
            return settings["position"].copy(), np.array(target, dtype=float)
        direction = settings.get("direction")
        if direction is None:
            direction = view_direction(box, self._robot_points, fill=settings["fill"],
                                       aspect=settings["aspect"])
        position = frame_box(box, direction, target=target, fill=settings["fill"], aspect=settings["aspect"])
        return position, np.array(target, dtype=float)

    def _apply_camera(self) -> None:
        from meshcat.commands import SetProperty

        if self._task_box is None and not ({"position", "target"} & set(self._camera)):
            return  # nothing to frame yet: Meshcat's default camera
        position, target = self.camera_pose()
        if np.array_equal(target, self._sent_target) and np.array_equal(position, self._sent_position):
            return
        shift = np.eye(4)
        shift[:3, 3] = -target
        for path in (self.ROOT, "/Grid", "/Axes"):
            self._set_transform(path, shift)
        x, y, z = position - target
        from meshcat.path import Path

        self._send(SetProperty("position", [x, z, -y], Path(("Cameras", "default", "rotated", "<object>"))))
        self._sent_position, self._sent_target = position, target

    def _grow_task_box(self) -> None:
        """Add the current bounding boxes of the task bodies (environment + tool link) to :attr:`task_box`."""
        import pybullet as p

        c = self._client
        if c is None or not p.isConnected(c):
            return
        parts = []
        for (client, body) in self._mirrored:
            if body == self._robot:
                continue
            for link in range(-1, p.getNumJoints(body, physicsClientId=c)):
                parts.append(p.getAABB(body, link, physicsClientId=c))
        if self._robot is not None and self._tool_link is not None:
            parts.append(p.getAABB(self._robot, self._tool_link, physicsClientId=c))
        if not parts:
            return
        lower = np.min([np.asarray(a, dtype=float) for a, _ in parts], axis=0)
        upper = np.max([np.asarray(b, dtype=float) for _, b in parts], axis=0)
        if self._task_box is not None:
            lower, upper = np.minimum(lower, self._task_box[0]), np.maximum(upper, self._task_box[1])
        self._task_box = (lower, upper)
        if self._robot is not None and self._robot_points is None:  # the arm as a polyline through its links
            links = [p.getBasePositionAndOrientation(self._robot, physicsClientId=c)[0]]
            links += [p.getLinkState(self._robot, link, physicsClientId=c)[0]
                      for link in range(p.getNumJoints(self._robot, physicsClientId=c)) if link != self._tool_link]
            links = np.asarray(links, dtype=float)
            u = np.linspace(0.0, 1.0, 20, endpoint=False)[:, None]
            self._robot_points = np.concatenate([a + u * (b - a) for a, b in zip(links[:-1], links[1:])]
                                                + [links[-1:]])

    # ------------------------------------------------------------------ mirroring
    def mirror(self, world=None, client: int | None = None, bodies=None) -> None:
        """Add the bodies of a world (``world.bodies``) or of a PyBullet ``client`` (all bodies, or ``bodies``).

        Bodies already mirrored are skipped; call it again after adding bodies to the world.
        """
        import pybullet as p

        if world is not None:
            client = world.client
            bodies = list(world.bodies) if bodies is None else bodies
            self._robot = getattr(world, "robot_id", None)
            self._tool_link = getattr(world, "tool_link", None)
        if client is None:
            raise ValueError("mirror needs a world or a PyBullet client id")
        if self._client is not None and client != self._client:
            raise ValueError(f"this scene mirrors PyBullet client {self._client}, not {client}")
        self._client = client
        if bodies is None:
            bodies = [p.getBodyUniqueId(i, physicsClientId=client) for i in range(p.getNumBodies(physicsClientId=client))]
        for body in bodies:
            if (client, body) not in self._mirrored:
                self._mirror_body(p, client, int(body))
                self._mirrored.add((client, body))
        self.update()
        self._grow_task_box()
        self._apply_camera()

    def _mirror_body(self, p, client: int, body: int) -> None:
        visual = p.getVisualShapeData(body, physicsClientId=client)
        by_link: dict[int, list] = {}
        for shape in visual:
            by_link.setdefault(shape[1], []).append(shape)
        for link, shapes in sorted(by_link.items()):
            too_big = [s for s in shapes if s[2] == _GEOM_MESH and self._file_size(s[4]) > self.mesh_budget_bytes]
            collision = p.getCollisionShapeData(body, link, physicsClientId=client) if too_big else ()
            if too_big and collision:
                rgba = too_big[0][7]
                for i, shape in enumerate(collision):
                    geom_type, dims, filename, pos, orn = shape[2], shape[3], shape[4], shape[5], shape[6]
                    self._add_shape(p, client, body, link, "com", i, geom_type, dims, filename, pos, orn, rgba)
            else:
                for i, shape in enumerate(shapes):
                    self._add_shape(p, client, body, link, "link", i, shape[2], shape[3], shape[4], shape[5],
                                    shape[6], shape[7])

    @staticmethod
    def _file_size(filename) -> int:
        name = filename.decode("utf-8") if isinstance(filename, bytes) else str(filename)
        try:
            return os.path.getsize(name)
        except OSError:
            return 0

    def _add_shape(self, p, client, body, link, kind, index, geom_type, dims, filename, pos, orn, rgba) -> None:
        from meshcat import geometry as g

        path = f"{self.ROOT}/body{body}/link{link}/{kind}{index}"
        name = filename.decode("utf-8") if isinstance(filename, bytes) else str(filename)
        local = _pose_matrix(pos, orn)
        parts = []  # (sub-path, geometry, fixed transform of the part in the shape frame)
        z_from_y = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # meshcat cylinders: y
        if geom_type == _GEOM_BOX:
            parts.append(("/geom", g.Box([float(d) for d in dims[:3]]), np.eye(4)))
        elif geom_type == _GEOM_SPHERE:
            parts.append(("/geom", g.Sphere(float(dims[0])), np.eye(4)))
        elif geom_type in (_GEOM_CYLINDER, _GEOM_CAPSULE):
            length, radius = float(dims[0]), float(dims[1])
            parts.append(("/cylinder", g.Cylinder(length, radius), z_from_y))
            if geom_type == _GEOM_CAPSULE:
                for sign, tag in ((1.0, "/cap_top"), (-1.0, "/cap_bottom")):
                    T = np.eye(4)
                    T[2, 3] = sign * length / 2
                    parts.append((tag, g.Sphere(radius), T))
        elif geom_type == _GEOM_MESH:
            scale = np.diag([float(d) for d in dims[:3]] + [1.0])
            extension = os.path.splitext(name)[1].lower()
            loaders = {".obj": g.ObjMeshGeometry, ".stl": g.StlMeshGeometry, ".dae": g.DaeMeshGeometry}
            if extension in loaders and os.path.exists(name):
                parts.append(("/geom", loaders[extension].from_file(name), scale))
            else:
                count, vertices = p.getMeshData(body, link, physicsClientId=client)
                vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
                if count >= 3 and len(vertices) >= 3:
                    n = len(vertices) // 3 * 3  # PyBullet lists triangle corners in order
                    faces = np.arange(n).reshape(-1, 3)
                    # getMeshData vertices are in the link's centre-of-mass frame for collision meshes
                    parts.append(("/geom", g.TriangularMeshGeometry(vertices[:n], faces), np.eye(4)))
                    kind = "com"
                    local = np.eye(4)
                else:
                    self.skipped.append(f"body {body} link {link}: mesh {name or '(vertex list)'} has no data")
                    return
        elif geom_type == _GEOM_PLANE:
            parts.append(("/geom", g.Box([4.0, 4.0, 1e-3]), np.eye(4)))
        else:
            self.skipped.append(f"body {body} link {link}: geometry type {geom_type} not supported")
            return
        # the node at `path` carries the world pose (updated per frame); its children the fixed part offsets
        for sub, geometry, part_local in parts:
            self._set_object(path + sub, geometry, rgba)
            if not np.allclose(part_local, np.eye(4)):
                self._set_transform(path + sub, part_local)
        self._elements.append(_Element(path, body, link, kind, local))

    # ------------------------------------------------------------------ poses
    def _frames(self, p) -> dict:
        frames = {}
        c = self._client
        for element in self._elements:
            key = (element.body, element.link, element.kind)
            if key in frames:
                continue
            if element.link == -1:
                com = _pose_matrix(*p.getBasePositionAndOrientation(element.body, physicsClientId=c))
                if element.kind == "com":
                    frames[key] = com
                else:  # base link frame = centre of mass ∘ inverse(local inertial frame)
                    info = p.getDynamicsInfo(element.body, -1, physicsClientId=c)
                    frames[key] = com @ _inverse(_pose_matrix(info[3], info[4]))
            else:
                state = p.getLinkState(element.body, element.link, computeForwardKinematics=1, physicsClientId=c)
                frames[key] = _pose_matrix(state[0], state[1]) if element.kind == "com" else \
                    _pose_matrix(state[4], state[5])
        return frames

    def poses(self) -> dict[str, np.ndarray]:
        """World transform ``(4, 4)`` of every mirrored shape node at the current PyBullet state."""
        import pybullet as p

        if self._client is None or not p.isConnected(self._client):
            return {}
        frames = self._frames(p)
        return {e.path: frames[(e.body, e.link, e.kind)] @ e.local for e in self._elements}

    def update(self) -> None:
        """Send the current poses of every mirrored body (live view and the static export's last frame)."""
        for path, T in self.poses().items():
            self._set_transform(path, T)

    def capture(self, world=None, t: float | None = None) -> int:
        """Record one animation frame of the current poses (and update the live view); return its index.

        Mirrors ``world`` on the first call, so it can be passed as ``on_frame`` to the experiment loops
        (``on_frame(world, t)``).
        """
        from meshcat.animation import Animation, AnimationFrameVisualizer
        from meshcat.path import Path

        if world is not None and not self._mirrored:
            self.mirror(world)
        if self._animation is None:
            self._animation = Animation(default_framerate=self.fps)
        frame = self.n_frames
        poses = self.poses()
        for path, T in poses.items():
            node = AnimationFrameVisualizer(self._animation, Path(tuple(path.strip("/").split("/"))), frame)
            node.set_transform(T)
        self.n_frames += 1
        self._grow_task_box()
        if self._vis is not None:
            for path, T in poses.items():
                self._set_transform(path, T)
        return frame

    def publish_animation(self, play: bool = True, repetitions: int = 1) -> None:
        """Attach the recorded frames as the scene's animation (played in the live and the static viewer)."""
        from meshcat.commands import SetAnimation

        if self._animation is None or self.n_frames == 0:
            raise ValueError("no animation frames recorded: call capture() during the run")
        self._apply_camera()  # frame the task box as it grew over the recorded frames
        self._send(SetAnimation(self._animation, play=play, repetitions=repetitions))

    # ------------------------------------------------------------------ export
    def static_html(self) -> str:
        """One self-contained HTML page with Meshcat's viewer and every recorded command (no server needed)."""
        import meshcat

        self._apply_camera()
        viewer_js = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")
        with open(viewer_js, encoding="utf-8") as f:
            script = f.read()
        with self._lock:
            blobs = list(self._objects.values()) + list(self._transforms.values()) + list(self._properties.values())
            if self._animation_packed is not None:
                blobs.append(self._animation_packed)
        encoded = ",\n".join(f'"{base64.b64encode(b).decode("ascii")}"' for b in blobs)
        return (
            "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>pitrepro scene</title>\n"
            "<style>html, body {margin: 0; height: 100%; overflow: hidden} #scene {width: 100vw; height: 100vh}"
            "</style></head>\n<body><div id='scene'></div>\n<script>" + script.replace("</script", "<\\/script")
            + "</script>\n<script>\n"
            "const viewer = new MeshCat.Viewer(document.getElementById('scene'));\n"
            "const commands = [" + encoded + "];\n"
            "for (const text of commands) {\n"
            "  const raw = atob(text); const bytes = new Uint8Array(raw.length);\n"
            "  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);\n"
            "  viewer.handle_command_bytearray(bytes);\n"
            "}\n</script></body></html>\n"
        )

    def save_html(self, path) -> str:
        """Write :meth:`static_html` to ``path``; return the path."""
        with open(path, "w", encoding="utf-8") as f:
            f.write(self.static_html())
        return str(path)

    def iframe_html(self, height: int = 480) -> str:
        """An ``<iframe srcdoc=...>`` holding :meth:`static_html` (survives nbconvert, no server needed)."""
        return (f'<iframe srcdoc="{html.escape(self.static_html(), quote=True)}" '
                f'style="width: 100%; height: {int(height)}px; border: none"></iframe>')

    def show(self, height: int = 480):
        """The static scene as ``IPython.display.HTML`` (the last expression of a notebook cell displays it)."""
        import warnings

        from IPython.display import HTML

        with warnings.catch_warnings():  # IPython suggests IFrame, which needs a URL; srcdoc needs none
            warnings.simplefilter("ignore", UserWarning)
            return HTML(self.iframe_html(height))
