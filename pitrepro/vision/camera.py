"""A simulated RGB-D camera (Sec. V: an Intel RealSense D435i) in PyBullet: depth image -> metric point cloud.

Conventions: the camera frame is the computer-vision one (x right, y down, z along the optical axis); pixel
``(u, v)`` is column ``u``, row ``v`` from the top-left, with integer coordinates at pixel centres, so a camera
point ``(X, Y, Z)`` lands at ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``.  The OpenGL matrices that PyBullet's
``getCameraImage`` takes are built from these intrinsics (column-major), and its depth buffer ``d`` is turned into
the depth along the optical axis by ``Z = far near / (far - (far - near) d)``.

Depth noise: Gaussian along the optical axis with a standard deviation growing with the square of the depth, as
for an active stereo sensor, ``sigma(Z) = sigma_ref (Z / z_ref)^2`` (default 1 mm at 0.5 m).  The segmentation
mask of the renderer crops the image to the bodies of interest (the casing and the plate).
"""

from dataclasses import dataclass

import numpy as np
import pybullet as p

from pitrepro.checks import finite_rows

#: Depth field of view (rad, vertical) of the D435i; its horizontal one (87 deg) follows from square pixels.
D435I_VERTICAL_FOV = np.deg2rad(58.0)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels) and the clipping range (m) of the renderer.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integer coordinates).
    near, far : float
        Clipping planes (m) of the renderer; also the valid depth range.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    near: float = 0.1
    far: float = 2.0

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or not 8 <= value <= 4096:
                raise ValueError(f"CameraIntrinsics.{name} must be an integer in 8..4096, got {value}")
        for name in ("fx", "fy", "cx", "cy", "near", "far"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"CameraIntrinsics.{name} must be finite, got {getattr(self, name)}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not 0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")

    @classmethod
    def d435i(cls, width: int = 424, height: int = 240, near: float = 0.1, far: float = 2.0) -> "CameraIntrinsics":
        """D435i-like depth intrinsics at a reduced resolution: 58 deg vertical field of view, square pixels."""
        f = 0.5 * height / np.tan(0.5 * D435I_VERTICAL_FOV)
        return cls(int(width), int(height), f, f, 0.5 * (width - 1), 0.5 * (height - 1), near, far)

    def project(self, points) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` (u, v) of camera-frame points ``(N, 3)`` with ``Z > 0``."""
        pts = np.atleast_2d(finite_rows(points, 3, "camera points"))
        if np.any(pts[:, 2] <= 0):
            raise ValueError("points behind the camera (Z <= 0) have no pixel")
        return np.stack([self.fx * pts[:, 0] / pts[:, 2] + self.cx, self.fy * pts[:, 1] / pts[:, 2] + self.cy], 1)

    def backproject(self, u, v, z) -> np.ndarray:
        """Camera-frame points ``(N, 3)`` of pixels ``u, v`` (arrays of N) at depths ``z`` (along the axis)."""
        u, v, z = (np.asarray(a, dtype=float).ravel() for a in (u, v, z))
        if not (u.shape == v.shape == z.shape):
            raise ValueError(f"u, v and z must have the same length, got {u.shape}, {v.shape}, {z.shape}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v)) and np.all(np.isfinite(z))):
            raise ValueError("u, v or z contains NaN or inf")
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=1)

    def projection_matrix(self) -> list:
        """PyBullet (OpenGL, column-major) projection matrix reproducing these intrinsics, 16 floats."""
        W, H, n, f = self.width, self.height, self.near, self.far
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * self.fx / W
        # the tiny renderer samples column j at x = j and row j at y = H - 1 - j of the OpenGL window (pixels
        # from the bottom-left corner), not at the pixel centres: shift the principal point accordingly
        P[0, 2] = 1.0 - 2.0 * self.cx / W
        P[1, 1] = 2.0 * self.fy / H
        P[1, 2] = 2.0 * (self.cy + 1.0) / H - 1.0
        P[2, 2] = -(f + n) / (f - n)
        P[2, 3] = -2.0 * f * n / (f - n)
        P[3, 2] = -1.0
        return P.T.ravel().tolist()

    def depth_from_buffer(self, buffer) -> np.ndarray:
        """Depth along the optical axis (m) from PyBullet's non-linear depth buffer values in [0, 1]."""
        d = np.asarray(buffer, dtype=float)
        return self.far * self.near / (self.far - (self.far - self.near) * d)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 world pose of a camera at ``eye`` looking at ``target`` (computer-vision axes: y down, z forward)."""
    eye, target, up = (np.asarray(a, dtype=float).reshape(3) for a in (eye, target, up))
    if not (np.all(np.isfinite(eye)) and np.all(np.isfinite(target)) and np.all(np.isfinite(up))):
        raise ValueError("eye, target and up must be finite")
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("the viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


@dataclass(frozen=True)
class DepthNoise:
    """Depth noise ``sigma(Z) = sigma_ref (Z / z_ref)^2`` (m), Gaussian along the optical axis."""

    sigma_ref: float = 1e-3
    z_ref: float = 0.5

    def __post_init__(self):
        if not (np.isfinite(self.sigma_ref) and self.sigma_ref >= 0):
            raise ValueError(f"DepthNoise.sigma_ref must be non-negative, got {self.sigma_ref}")
        if not (np.isfinite(self.z_ref) and self.z_ref > 0):
            raise ValueError(f"DepthNoise.z_ref must be positive, got {self.z_ref}")

    def sigma(self, z) -> np.ndarray:
        """Standard deviation (m) at depth ``z`` (m)."""
        return self.sigma_ref * (np.asarray(z, dtype=float) / self.z_ref) ** 2


@dataclass(frozen=True)
class DepthImage:
    """One capture: noisy metric depth ``(H, W)`` (``nan`` where nothing is seen), body ids ``(H, W)`` (-1: none)."""

    depth: np.ndarray
    body: np.ndarray
    pose: np.ndarray
    intrinsics: CameraIntrinsics


class Camera:
    """A depth camera at a world pose in a PyBullet client.

    Parameters
    ----------
    pose : array_like, shape (4, 4)
        World pose of the camera frame (x right, y down, z forward), e.g. from :func:`look_at`.
    intrinsics : CameraIntrinsics
    noise : DepthNoise
    """

    def __init__(self, pose, intrinsics: CameraIntrinsics | None = None, noise: DepthNoise = DepthNoise()):
        T = np.asarray(pose, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"camera pose must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise ValueError("the camera pose's rotation must be orthonormal with determinant +1")
        self.pose = T.copy()
        self.intrinsics = intrinsics if intrinsics is not None else CameraIntrinsics.d435i()
        self.noise = noise

    def view_matrix(self) -> list:
        """PyBullet (OpenGL, column-major) view matrix: world -> OpenGL camera (y up, looking along -z)."""
        T_gl = self.pose @ np.diag([1.0, -1.0, -1.0, 1.0])
        R, t = T_gl[:3, :3], T_gl[:3, 3]
        V = np.eye(4)
        V[:3, :3] = R.T
        V[:3, 3] = -R.T @ t
        return V.T.ravel().tolist()

    def world_to_pixel(self, points) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` of world points ``(N, 3)``."""
        pts = np.atleast_2d(finite_rows(points, 3, "world points"))
        cam = (pts - self.pose[:3, 3]) @ self.pose[:3, :3]
        return self.intrinsics.project(cam)

    def capture(self, client: int, rng: np.random.Generator) -> DepthImage:
        """Render a depth image and a segmentation mask with the tiny renderer, and add the depth noise."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        k = self.intrinsics
        _, _, _, depth_buffer, segmentation = p.getCameraImage(
            k.width, k.height, viewMatrix=self.view_matrix(), projectionMatrix=k.projection_matrix(),
            renderer=p.ER_TINY_RENDERER, physicsClientId=client)
        buffer = np.asarray(depth_buffer, dtype=float).reshape(k.height, k.width)
        seg = np.asarray(segmentation, dtype=np.int64).reshape(k.height, k.width)
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        z = k.depth_from_buffer(buffer)
        valid = (body >= 0) & (z < k.far * 0.999)
        z = z + rng.standard_normal(z.shape) * self.noise.sigma(z)
        z = np.where(valid & (z > k.near), z, np.nan)
        return DepthImage(depth=z, body=np.where(np.isfinite(z), body, -1), pose=self.pose.copy(), intrinsics=k)

    def point_cloud(self, client: int, rng: np.random.Generator, body_ids) -> np.ndarray:
        """World points ``(N, 3)`` of the pixels that see one of ``body_ids`` (the crop to the casing and plate)."""
        return image_to_points(self.capture(client, rng), body_ids)


def image_to_points(image: DepthImage, body_ids) -> np.ndarray:
    """World points ``(N, 3)`` of the pixels of ``image`` that see one of ``body_ids``."""
    ids = np.asarray(list(body_ids), dtype=np.int64)
    if ids.size == 0:
        raise ValueError("body_ids is empty: nothing to crop to")
    mask = np.isin(image.body, ids) & np.isfinite(image.depth)
    v, u = np.nonzero(mask)
    cam = image.intrinsics.backproject(u, v, image.depth[mask])
    return cam @ image.pose[:3, :3].T + image.pose[:3, 3]
