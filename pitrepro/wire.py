"""A rigid wire: a 3-D curve of straight lines and circular arcs, parameterised by arc length.

The wire carries the *object frame* of the paper (Fig. 2): its x axis is the tangent of the curve and the frame
is transported along the curve without twist (a bend only rotates it about the bend axis). It is used to generate
demonstrations (:mod:`pitrepro.data`), by the teaching plant (:mod:`pitrepro.plants`) and to build the PyBullet
rods.

Each segment is described in the frame at its own start:

- ``Line(length)``: ``p(u) = u e_x``, frame unchanged;
- ``Arc(length, radius, bend=phi)``: a circular arc bending about the axis ``b = R_x(phi) e_z`` (``phi = 0``
  bends toward ``+y``); ``p(u) = sin(u/r) r e_x + (1 - cos(u/r)) r (b x e_x)`` and the frame turns by ``u/r``
  about ``b``.
"""

from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q


@dataclass(frozen=True)
class Line:
    """A straight segment of ``length`` metres along the local x axis."""

    length: float


@dataclass(frozen=True)
class Arc:
    """A circular arc of ``length`` metres and ``radius`` metres bending about ``R_x(bend) e_z``."""

    length: float
    radius: float
    bend: float = 0.0


class Wire:
    """A piecewise line/arc curve placed at ``(position, quaternion)`` in the world.

    Parameters
    ----------
    segments : sequence of Line or Arc
    position : array-like, shape (3,)
        World position of the start of the wire.
    quaternion : array-like, shape (4,)
        World orientation ``(w, x, y, z)`` of the frame at the start (x axis = initial tangent).
    """

    def __init__(self, segments, position=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0)):
        if len(segments) == 0:
            raise ValueError("a wire needs at least one segment")
        for seg in segments:
            if not isinstance(seg, (Line, Arc)):
                raise ValueError(f"segments must be Line or Arc, got {seg!r}")
            if not (np.isfinite(seg.length) and seg.length > 0):
                raise ValueError(f"segment length must be positive and finite, got {seg.length}")
            if isinstance(seg, Arc) and not (np.isfinite(seg.radius) and seg.radius > 0):
                raise ValueError(f"arc radius must be positive and finite, got {seg.radius}")
        self.segments = tuple(segments)
        self.position = np.asarray(position, dtype=float).reshape(3)
        self.quaternion = Q.check_unit(quaternion, "wire quaternion")
        # frames at the start of each segment, in the wire's own frame (start at the origin)
        starts_p, starts_q, offsets = [np.zeros(3)], [np.array([1.0, 0, 0, 0])], [0.0]
        for seg in self.segments:
            dp, dq = _segment_local(seg, np.array([seg.length]))
            starts_p.append(starts_p[-1] + Q.rotate(starts_q[-1], dp[0]))
            starts_q.append(Q.multiply(starts_q[-1], dq[0]))
            offsets.append(offsets[-1] + seg.length)
        self._start_p = np.array(starts_p)
        self._start_q = np.array(starts_q)
        self._offsets = np.array(offsets)

    @property
    def length(self) -> float:
        """Total arc length, m."""
        return float(self._offsets[-1])

    def placed(self, position, quaternion) -> "Wire":
        """The same curve with its start at another world pose."""
        return Wire(self.segments, position, quaternion)

    def frame(self, s):
        """World pose of the object frame at arc length ``s`` (clipped to ``[0, length]``).

        Parameters
        ----------
        s : float or array-like, shape (N,)

        Returns
        -------
        positions : ndarray, shape (3,) or (N, 3)
        quaternions : ndarray, shape (4,) or (N, 4), ``(w, x, y, z)``; x axis = tangent
        """
        scalar = np.ndim(s) == 0
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if not np.all(np.isfinite(s)):
            raise ValueError("arc length contains NaN or inf")
        s = np.clip(s, 0.0, self.length)
        index = np.clip(np.searchsorted(self._offsets, s, side="right") - 1, 0, len(self.segments) - 1)
        p_local = np.empty((len(s), 3))
        q_local = np.empty((len(s), 4))
        for i, seg in enumerate(self.segments):
            mask = index == i
            if not np.any(mask):
                continue
            u = s[mask] - self._offsets[i]
            dp, dq = _segment_local(seg, u)
            # compose the segment-start frame with the local displacement along the segment
            p_local[mask] = self._start_p[i] + Q.rotate(self._start_q[i], dp)
            q_local[mask] = Q.multiply(self._start_q[i], dq)
        # place the wire in the world
        p = self.position + Q.rotate(self.quaternion, p_local)
        q = Q.multiply(self.quaternion, q_local)
        return (p[0], q[0]) if scalar else (p, q)

    def point(self, s):
        """World position at arc length ``s``."""
        return self.frame(s)[0]

    def tangent(self, s):
        """Unit tangent (object frame x axis) at arc length ``s``."""
        _, q = self.frame(s)
        return Q.rotate(q, np.array([1.0, 0.0, 0.0]))

    def project(self, p, s_guess, iterations=4):
        """Arc length of the point of the wire nearest ``p``, searched locally from ``s_guess``.

        Gauss-Newton on ``|point(s) - p|^2``: ``s <- s + t(s) . (p - point(s))``, clipped to the wire.
        """
        s = float(np.clip(s_guess, 0.0, self.length))
        p = np.asarray(p, dtype=float)
        for _ in range(iterations):
            point, q = self.frame(s)
            tangent = Q.rotate(q, np.array([1.0, 0.0, 0.0]))
            s = float(np.clip(s + tangent @ (p - point), 0.0, self.length))
        return s


def _segment_local(seg, u):
    """Displacement ``(N, 3)`` and rotation ``(N, 4)`` after arc length ``u`` along ``seg``, in its start frame."""
    u = np.asarray(u, dtype=float)
    if isinstance(seg, Line):
        dp = np.zeros((len(u), 3))
        dp[:, 0] = u
        dq = np.tile([1.0, 0.0, 0.0, 0.0], (len(u), 1))
        return dp, dq
    r = seg.radius
    b = np.array([0.0, -np.sin(seg.bend), np.cos(seg.bend)])  # bend axis R_x(phi) e_z
    n = np.cross(b, [1.0, 0.0, 0.0])  # direction to the centre of the arc
    angle = u / r
    dp = np.outer(np.sin(angle) * r, [1.0, 0.0, 0.0]) + np.outer((1.0 - np.cos(angle)) * r, n)
    dq = Q.exp(0.5 * np.outer(angle, b))
    return dp, dq
