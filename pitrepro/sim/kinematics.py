"""The FR3's own model: forward kinematics, TCP Jacobian, gravity torques and mass matrix, in double precision.

A torque-controlled FR3 computes these from its model (libfranka's ``franka::Model``), not from a simulator;
here they come from the URDF the simulator loads (:mod:`pitrepro.sim.fr3` plus the tool's link), so the model
and the simulated robot are the same rigid bodies. :class:`ChainModel` reads a serial chain of revolute joints
(axis z of the joint frame) and fixed joints from URDF text: every link fixed to the last moving link (the tool)
is merged into it (one mass, centre of mass and inertia, :func:`pitrepro.sim.fr3.combine_inertials`).

For joint positions ``q`` (link ``i`` moves with joints ``1..i``), with ``T_i = T_{i-1} O_i R_z(q_i)`` the link
frames (``O_i`` the joint's URDF origin), ``z_i, o_i`` the axis and origin of joint ``i`` in the world, ``c_b``
the world centre of mass of body ``b`` of mass ``m_b`` and world inertia ``I_b``:

.. math::

    J_i = [z_i \\times (p - o_i);\\ z_i], \\qquad
    \\tau_{g,i} = -\\sum_{b \\ge i} (z_i \\times (c_b - o_i)) \\cdot m_b g, \\qquad
    M = \\sum_b m_b J_{v,b}^T J_{v,b} + J_{\\omega,b}^T I_b J_{\\omega,b}

(``g = (0, 0, -g)``: the torques that hold the arm, as PyBullet's ``calculateInverseDynamics`` at rest).

The per-period evaluation (:func:`state_kernel`) is compiled (:mod:`pitrepro._jit`). Its TCP orientation is the
quaternion of the last link's rotation matrix by Bullet's conversion (``btMatrix3x3::getRotation``: the same
sign choice as the poses PyBullet reports), times the TCP's constant rotation in that link. PyBullet itself
reports link poses in single precision; this model's are double.
"""

import math
import xml.etree.ElementTree as ET

import numpy as np

from pitrepro import quaternion as Q
from pitrepro._jit import kernel
from pitrepro._linalg import cholesky, cholesky_solve, damped_gram
from pitrepro.sim import fr3


def _matrix_from_rpy(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw -> rotation matrix ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _numbers(text, n) -> tuple:
    values = tuple(float(v) for v in (text or " ".join(["0"] * n)).split())
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ValueError(f"expected {n} finite numbers, got {text!r}")
    return values


def _origin(element):
    origin = element.find("origin")
    if origin is None:
        return np.eye(3), np.zeros(3)
    return _matrix_from_rpy(_numbers(origin.get("rpy"), 3)), np.array(_numbers(origin.get("xyz"), 3))


def _inertial(link):
    """``(mass, inertia (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), R (3, 3), com (3,))`` of a URDF link: the inertia about the
    centre of mass in the inertial frame's axes, and that frame's pose ``(R, com)`` in the link frame."""
    inertial = link.find("inertial")
    name = link.get("name")
    if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
        # PyBullet would give such a link a mass of 1 kg and a unit inertia: refuse rather than model another body
        raise ValueError(f"link {name!r} moves with the chain but has no <inertial> with <mass> and <inertia>")
    R, com = _origin(inertial)
    (mass,) = _numbers(inertial.find("mass").get("value"), 1)
    i = inertial.find("inertia")
    inertia = _numbers(" ".join(str(i.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")), 6)
    if mass < 0:
        raise ValueError(f"link {name!r} has a negative mass {mass}")
    return mass, inertia, R, com


class ChainModel:
    """Kinematics and rigid-body model of a fixed-base serial chain, read from URDF text.

    Parameters
    ----------
    urdf : str
        URDF text: one root link, revolute joints about their frame's z axis (limits ignored here) and fixed joints,
        each link the parent of at most one joint.
    tcp : (position (3,), quaternion (4,) (w, x, y, z))
        The frame whose pose and Jacobian are evaluated, in the frame of the last moving link.
    gravity : float
        ``g``, m/s², along ``-z`` of the world (the base frame).

    Attributes
    ----------
    n : int
        Number of revolute joints.
    joint_R, joint_t : ndarray, shapes (n, 3, 3), (n, 3)
        Joint origins in the parent link's frame.
    masses : ndarray, shape (n,)
    coms : ndarray, shape (n, 3)
        Centres of mass of the moving links (fixed children merged), link frames.
    inertias : ndarray, shape (n, 3, 3)
        Inertia tensors about the centres of mass, link-frame axes.
    """

    def __init__(self, urdf: str, tcp, gravity: float = 9.81):
        root = ET.fromstring(urdf)
        links = {link.get("name"): link for link in root.findall("link")}
        joints = {}
        for joint in root.findall("joint"):
            parent = joint.find("parent").get("link")
            if parent in joints:
                raise ValueError(f"link {parent!r} has more than one child joint: not a serial chain")
            joints[parent] = joint
        children = {joint.find("child").get("link") for joint in joints.values()}
        roots = [name for name in links if name not in children]
        if len(roots) != 1:
            raise ValueError(f"expected one root link, got {roots}")
        # walk the chain; the bodies of each moving link (the link and every link fixed to it) in its frame
        R_fixed, t_fixed = np.eye(3), np.zeros(3)  # pose of the current link in the last moving link's frame
        joint_R, joint_t, bodies = [], [], []
        name = roots[0]
        while True:
            if bodies:  # a link that moves: its inertial frame's pose in the last moving link's frame
                mass, inertia, R_in, com = _inertial(links[name])
                if mass > 0:
                    bodies[-1].append((mass, np.zeros(3), inertia, R_fixed @ R_in, R_fixed @ com + t_fixed))
            joint = joints.get(name)
            if joint is None:
                break
            R_o, t_o = _origin(joint)
            kind = joint.get("type")
            if kind == "revolute":
                axis = joint.find("axis")  # (URDF's default axis is x)
                if axis is None or _numbers(axis.get("xyz"), 3) != (0.0, 0.0, 1.0):
                    raise ValueError(f"joint {joint.get('name')!r}: only revolute joints with <axis xyz=\"0 0 1\"/> "
                                     f"are supported")
                joint_R.append(R_fixed @ R_o)
                joint_t.append(R_fixed @ t_o + t_fixed)
                R_fixed, t_fixed = np.eye(3), np.zeros(3)
                bodies.append([])
            elif kind == "fixed":
                R_fixed, t_fixed = R_fixed @ R_o, R_fixed @ t_o + t_fixed
            else:
                raise ValueError(f"joint {joint.get('name')!r} of type {kind!r} is not supported")
            name = joint.find("child").get("link")
        if not joint_R:
            raise ValueError("the chain has no revolute joint")
        #: pose of the chain's last link (e.g. the tool) in the last moving link's frame: position, quaternion
        self.end_p, self.end_q = t_fixed.copy(), Q.quaternion_from_matrix(R_fixed)
        self.n = len(joint_R)
        self.joint_R, self.joint_t = np.array(joint_R), np.array(joint_t)
        masses, coms, inertias = [], [], []
        for parts in bodies:
            if not parts:
                masses.append(0.0), coms.append(np.zeros(3)), inertias.append(np.zeros((3, 3)))
                continue
            mass, com, inertia = fr3.combine_inertials([(m, c, i, R, t) for m, c, i, R, t in parts])
            masses.append(mass), coms.append(com), inertias.append(fr3._inertia_matrix(inertia))
        self.masses, self.coms, self.inertias = np.array(masses), np.array(coms), np.array(inertias)
        tcp_p, tcp_q = tcp
        self.tcp_p = np.asarray(tcp_p, dtype=float).copy()
        self.tcp_q = np.asarray(tcp_q, dtype=float).copy()
        if (self.tcp_p.shape != (3,) or self.tcp_q.shape != (4,) or not np.all(np.isfinite(self.tcp_p))
                or not abs(np.linalg.norm(self.tcp_q) - 1.0) <= 1e-9):
            raise ValueError(f"tcp must be a position (3,) and a unit quaternion (4,), got {tcp!r}")
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ValueError(f"gravity must be finite and >= 0, got {gravity!r}")
        self.gravity = float(gravity)
        self._slices = state_slices(self.n)

    def _check_q(self, q, name: str = "q") -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=float)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be {self.n} finite joint values, got {q}")
        return q

    def state(self, q, dq, end: bool = False):
        """TCP ``position (3,)``, ``quaternion (4,)`` (w, x, y, z), ``jacobian (6, n)`` (world frame, rows linear;
        angular), ``twist (6,) = J dq`` and ``gravity (n,)`` hold torques at ``q`` (see :func:`state_kernel`);
        ``end=True``: of the chain's last link's frame instead of the TCP (its quaternion converted from its own
        rotation matrix, as PyBullet reports a link's)."""
        return self.evaluate(self._check_q(q), self._check_q(dq, "dq"), end)

    def evaluate(self, q, dq, end: bool = False):
        """:meth:`state` without its input checks, for ``q, dq`` already float64 arrays of shape ``(n,)`` that are
        finite (the world's per-period call). The five arrays are views of one new buffer that the kernel fills
        (the arrays a compiled function returns, boxed one by one, together cost more than the evaluation)."""
        n = self.n
        out = np.empty(13 + 7 * n)
        position, quaternion, jacobian, twist, hold = self._slices
        if end:
            state_kernel(q, dq, self.joint_R, self.joint_t, self.end_p, self.end_q, self.masses, self.coms,
                         self.gravity, True, out)
        else:
            state_kernel(q, dq, self.joint_R, self.joint_t, self.tcp_p, self.tcp_q, self.masses, self.coms,
                         self.gravity, False, out)
        return out[position], out[quaternion], out[jacobian].reshape(6, n), out[twist], out[hold]

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia ``M(q)`` ``(n, n)``."""
        return mass_matrix_kernel(self._check_q(q), self.joint_R, self.joint_t, self.masses, self.coms,
                                  self.inertias)

    def mass_matrix_of(self, q) -> np.ndarray:
        """:meth:`mass_matrix` for ``q`` already a float64 array (a robot state's): the kernel checks its length
        and finiteness itself (ValueError)."""
        return mass_matrix_kernel(q, self.joint_R, self.joint_t, self.masses, self.coms, self.inertias)


@kernel
def _frames(q, joint_R, joint_t, R, t):
    """World rotations ``R[i]`` and origins ``t[i]`` of the moving links (= joint ``i``'s frame turned by
    ``q[i]`` about z; the base at the world origin)."""
    n = q.shape[0]
    for i in range(n):
        c, s = math.cos(q[i]), math.sin(q[i])
        for r in range(3):
            if i == 0:
                p0, p1, p2 = joint_R[0, r, 0], joint_R[0, r, 1], joint_R[0, r, 2]
                t[0, r] = joint_t[0, r]
            else:
                p0 = R[i - 1, r, 0] * joint_R[i, 0, 0] + R[i - 1, r, 1] * joint_R[i, 1, 0] + R[i - 1, r, 2] * joint_R[i, 2, 0]
                p1 = R[i - 1, r, 0] * joint_R[i, 0, 1] + R[i - 1, r, 1] * joint_R[i, 1, 1] + R[i - 1, r, 2] * joint_R[i, 2, 1]
                p2 = R[i - 1, r, 0] * joint_R[i, 0, 2] + R[i - 1, r, 1] * joint_R[i, 1, 2] + R[i - 1, r, 2] * joint_R[i, 2, 2]
                t[i, r] = (t[i - 1, r] + R[i - 1, r, 0] * joint_t[i, 0] + R[i - 1, r, 1] * joint_t[i, 1]
                           + R[i - 1, r, 2] * joint_t[i, 2])
            # the joint's rotation about its z axis
            R[i, r, 0] = c * p0 + s * p1
            R[i, r, 1] = -s * p0 + c * p1
            R[i, r, 2] = p2


@kernel
def _world_coms(R, t, coms, out):
    for i in range(R.shape[0]):
        for r in range(3):
            out[i, r] = t[i, r] + R[i, r, 0] * coms[i, 0] + R[i, r, 1] * coms[i, 1] + R[i, r, 2] * coms[i, 2]


def state_slices(n: int, start: int = 0) -> tuple:
    """Where :func:`state_kernel` writes its results in its buffer, placed at ``start`` of a larger one: slices of
    the position (3), quaternion (4), jacobian (6 n, row by row), twist (6) and hold torques (n)."""
    j = start + 7 + 6 * n  # the twist's first entry
    return slice(start, start + 3), slice(start + 3, start + 7), slice(start + 7, j), slice(j, j + 6), \
        slice(j + 6, j + 6 + n)


@kernel
def state_kernel(q, dq, joint_R, joint_t, tcp_p, tcp_q, masses, coms, gravity, whole, out):
    """:meth:`ChainModel.state` (module docstring) written into ``out``, a contiguous float64 array of ``13 + 7 n``:
    position (3), quaternion (4), the jacobian (6, n) row by row, the twist (6) and the hold torques (n);
    ``whole``: the quaternion of the frame's own rotation matrix, else the last link's times ``tcp_q``."""
    n = q.shape[0]
    if out.shape[0] != 13 + 7 * n:
        raise ValueError("state_kernel: out must have 13 + 7 n entries")
    R = np.empty((n, 3, 3))
    t = np.empty((n, 3))
    _frames(q, joint_R, joint_t, R, t)
    last = n - 1
    position = out[0:3]
    quaternion = out[3:7]
    jacobian = out[7:7 + 6 * n].reshape(6, n)
    twist = out[7 + 6 * n:13 + 6 * n]
    hold = out[13 + 6 * n:13 + 7 * n]
    # TCP position; the last link's quaternion (Bullet's matrix -> quaternion), times the TCP's rotation
    for r in range(3):
        position[r] = t[last, r] + R[last, r, 0] * tcp_p[0] + R[last, r, 1] * tcp_p[1] + R[last, r, 2] * tcp_p[2]
    bw, bx, by, bz = tcp_q[0], tcp_q[1], tcp_q[2], tcp_q[3]
    if whole:  # the frame's rotation R_last R(tcp_q)
        B = np.empty((3, 3))
        B[0, 0], B[0, 1], B[0, 2] = 1 - 2 * (by * by + bz * bz), 2 * (bx * by - bw * bz), 2 * (bx * bz + bw * by)
        B[1, 0], B[1, 1], B[1, 2] = 2 * (bx * by + bw * bz), 1 - 2 * (bx * bx + bz * bz), 2 * (by * bz - bw * bx)
        B[2, 0], B[2, 1], B[2, 2] = 2 * (bx * bz - bw * by), 2 * (by * bz + bw * bx), 1 - 2 * (bx * bx + by * by)
        m = np.empty((3, 3))
        for r in range(3):
            for col in range(3):
                m[r, col] = R[last, r, 0] * B[0, col] + R[last, r, 1] * B[1, col] + R[last, r, 2] * B[2, col]
        bw, bx, by, bz = 1.0, 0.0, 0.0, 0.0
    else:
        m = R[last]
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    v = np.empty(4)  # x, y, z, w
    if trace > 0.0:
        s = math.sqrt(trace + 1.0)
        v[3] = s * 0.5
        s = 0.5 / s
        v[0] = (m[2, 1] - m[1, 2]) * s
        v[1] = (m[0, 2] - m[2, 0]) * s
        v[2] = (m[1, 0] - m[0, 1]) * s
    else:
        if m[0, 0] < m[1, 1]:
            i = 2 if m[1, 1] < m[2, 2] else 1
        else:
            i = 2 if m[0, 0] < m[2, 2] else 0
        j = (i + 1) % 3
        k = (i + 2) % 3
        s = math.sqrt(m[i, i] - m[j, j] - m[k, k] + 1.0)
        v[i] = s * 0.5
        s = 0.5 / s
        v[3] = (m[k, j] - m[j, k]) * s
        v[j] = (m[j, i] + m[i, j]) * s
        v[k] = (m[k, i] + m[i, k]) * s
    x, y, z, w = v[0], v[1], v[2], v[3]
    quaternion[0] = w * bw - x * bx - y * by - z * bz
    quaternion[1] = w * bx + x * bw + y * bz - z * by
    quaternion[2] = w * by - x * bz + y * bw + z * bx
    quaternion[3] = w * bz + x * by - y * bx + z * bw
    # Jacobian columns [z_i x (p - o_i); z_i] and the twist J dq
    for i in range(n):
        zx, zy, zz = R[i, 0, 2], R[i, 1, 2], R[i, 2, 2]
        dx, dy, dz = position[0] - t[i, 0], position[1] - t[i, 1], position[2] - t[i, 2]
        jacobian[0, i] = zy * dz - zz * dy
        jacobian[1, i] = zz * dx - zx * dz
        jacobian[2, i] = zx * dy - zy * dx
        jacobian[3, i] = zx
        jacobian[4, i] = zy
        jacobian[5, i] = zz
    for r in range(6):
        acc = 0.0
        for i in range(n):
            acc += jacobian[r, i] * dq[i]
        twist[r] = acc
    # hold torques: tau_i = g (z_i x (sum_b m_b (c_b - o_i)))_z over the links b >= i
    c = np.empty((n, 3))
    _world_coms(R, t, coms, c)
    mx = my = mz = 0.0  # sum of m_b c_b over b >= i
    total = 0.0
    for i in range(n - 1, -1, -1):
        mx += masses[i] * c[i, 0]
        my += masses[i] * c[i, 1]
        mz += masses[i] * c[i, 2]
        total += masses[i]
        ax, ay = mx - total * t[i, 0], my - total * t[i, 1]
        hold[i] = gravity * (R[i, 0, 2] * ay - R[i, 1, 2] * ax)


@kernel
def mass_matrix_kernel(q, joint_R, joint_t, masses, coms, inertias):
    """:meth:`ChainModel.mass_matrix`: ``M = sum_b m_b Jv_bᵀ Jv_b + Jw_bᵀ I_b Jw_b`` (module docstring); raises
    ValueError for a ``q`` of the wrong length or not finite."""
    n = q.shape[0]
    if n != joint_R.shape[0]:
        raise ValueError("mass_matrix_kernel: q must have one entry per joint")
    for i in range(n):
        if not math.isfinite(q[i]):
            raise ValueError("mass_matrix_kernel: q must be finite")
    R = np.empty((n, 3, 3))
    t = np.empty((n, 3))
    _frames(q, joint_R, joint_t, R, t)
    c = np.empty((n, 3))
    _world_coms(R, t, coms, c)
    M = np.zeros((n, n))
    jv = np.empty((n, 3))
    Iw = np.empty((3, 3))
    for b in range(n):
        # the body's world inertia R I Rᵀ
        for r in range(3):
            for s in range(3):
                acc = 0.0
                for u in range(3):
                    for w in range(3):
                        acc += R[b, r, u] * inertias[b, u, w] * R[b, s, w]
                Iw[r, s] = acc
        for i in range(b + 1):
            zx, zy, zz = R[i, 0, 2], R[i, 1, 2], R[i, 2, 2]
            dx, dy, dz = c[b, 0] - t[i, 0], c[b, 1] - t[i, 1], c[b, 2] - t[i, 2]
            jv[i, 0] = zy * dz - zz * dy
            jv[i, 1] = zz * dx - zx * dz
            jv[i, 2] = zx * dy - zy * dx
        for i in range(b + 1):
            for j in range(i, b + 1):
                lin = jv[i, 0] * jv[j, 0] + jv[i, 1] * jv[j, 1] + jv[i, 2] * jv[j, 2]
                ang = 0.0
                for r in range(3):
                    ang += R[i, r, 2] * (Iw[r, 0] * R[j, 0, 2] + Iw[r, 1] * R[j, 1, 2] + Iw[r, 2] * R[j, 2, 2])
                M[i, j] += masses[b] * lin + ang
    for i in range(n):
        for j in range(i):
            M[i, j] = M[j, i]
    return M


@kernel
def _pose_error(target_p, target_q, out, error):
    """``error (6,) = [p* - p, rotation vector of q* q̄]`` for the pose in the state buffer ``out`` (position
    ``out[0:3]``, quaternion ``out[3:7]``, :func:`state_slices`), the rotation vector in the hemisphere ``w >= 0``."""
    for i in range(3):
        error[i] = target_p[i] - out[i]
    w, x, y, z = Q.compiled_qmul((target_q[0], target_q[1], target_q[2], target_q[3]),
                                 (out[3], -out[4], -out[5], -out[6]))
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    u = math.sqrt(x * x + y * y + z * z)
    c = 2.0 / max(w, 1e-300) if u == 0.0 else 2.0 * math.atan2(u, w) / u
    error[3], error[4], error[5] = c * x, c * y, c * z


@kernel
def damped_ik(target_p, target_q, q_pref, lower, upper, joint_R, joint_t, frame_p, frame_q, masses, coms, whole,
              tolerance, max_iterations, q_out, error_out) -> int:
    """Damped least-squares IK of the chain's frame (``frame_p, frame_q`` on the last link, ``whole`` as in
    :func:`state_kernel`) to the pose ``target_p, target_q``, from ``q_pref`` clipped to ``[lower, upper]``.

    Each iteration ``Δq = Jᵀ (J Jᵀ + μ I)⁻¹ e`` for the pose error ``e`` (:func:`_pose_error`); the first half of
    the ``max_iterations`` also pulls towards ``q_pref`` in the null space, ``+ 0.1 (I - Jᵀ (J Jᵀ + μ I)⁻¹ J)
    (q_pref - q)`` with ``μ = 1e-4``; the second half takes plain steps (``μ = 1e-8``) and stops once
    ``|e_p| < tolerance`` and ``|e_r| < 10 tolerance``. Writes the joints into ``q_out`` and their pose error into
    ``error_out (6,)``; returns the number of iterations taken.
    """
    n = q_pref.shape[0]
    q = np.empty(n)
    for i in range(n):
        q[i] = min(max(q_pref[i], lower[i]), upper[i])
    zeros = np.zeros(n)
    out = np.empty(13 + 7 * n)
    A, L = np.empty((6, 6)), np.empty((6, 6))
    rhs, y = np.empty((6, 1)), np.empty((6, 1))
    Z = np.empty((6, n))
    pull = np.empty(n)
    J = np.empty((6, n))
    iterations = max_iterations
    stopped = False
    for iteration in range(max_iterations):
        state_kernel(q, zeros, joint_R, joint_t, frame_p, frame_q, masses, coms, 0.0, whole, out)
        _pose_error(target_p, target_q, out, error_out)
        for i in range(6):
            for k in range(n):
                J[i, k] = out[7 + i * n + k]
        late = iteration > max_iterations // 2
        e_p = math.sqrt(error_out[0] ** 2 + error_out[1] ** 2 + error_out[2] ** 2)
        e_r = math.sqrt(error_out[3] ** 2 + error_out[4] ** 2 + error_out[5] ** 2)
        if late and e_p < tolerance and e_r < 10.0 * tolerance:
            iterations, stopped = iteration, True
            break
        damped_gram(J, 1e-8 if late else 1e-4, A)
        if not cholesky(A, L):
            iterations, stopped = -1, True  # J Jᵀ + μ I is positive definite for a finite J: a non-finite state
            break
        for i in range(6):
            rhs[i, 0] = error_out[i]
        cholesky_solve(L, rhs, y)
        if not late:
            cholesky_solve(L, J, Z)  # (J Jᵀ + μ I)⁻¹ J
            for k in range(n):
                pull[k] = q_pref[k] - q[k]
        for k in range(n):
            step = 0.0
            for i in range(6):
                step += J[i, k] * y[i, 0]
            if not late:  # + 0.1 (I - Jᵀ Z) (q_pref - q)
                projected = pull[k]
                for j in range(n):
                    jz = 0.0
                    for i in range(6):
                        jz += J[i, k] * Z[i, j]
                    projected -= jz * pull[j]
                step += 0.1 * projected
            q_out[k] = min(max(q[k] + step, lower[k]), upper[k])
        for k in range(n):
            q[k] = q_out[k]
    if not stopped:  # the error at the q returned
        state_kernel(q, zeros, joint_R, joint_t, frame_p, frame_q, masses, coms, 0.0, whole, out)
        _pose_error(target_p, target_q, out, error_out)
    for k in range(n):
        q_out[k] = q[k]
    return iterations

