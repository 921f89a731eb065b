"""Disturbances of the environment: how an operator moves the rod (or, later, the bulb housing) during a run.

The paper's Fig. 6 experiment moves the rod's free end by hand while the robot threads the ring ("if we randomly
moved the other end of the rod extensively").  A disturbance here is a rigid motion of a body relative to its
placed pose, given as functions of time:

- ``rotation_vector(t)``: rotation about the body's pivot (the rod's clamp), world axes, rad, ``(3,)``;
- ``angular_velocity(t)``: the world-frame angular velocity of that rotation, rad/s, ``(3,)`` (the exact time
  derivative, ``Ṙ Rᵀ = [ω]×``, not the derivative of the rotation vector);
- ``translation(t)`` and ``velocity(t)``: an additional displacement of the pivot, m and m/s, ``(3,)``.

``t`` may be a float (results ``(3,)``) or an array of ``n`` times (results ``(n, 3)``).

Three kinds, with the same interface:

- :class:`Static`: a constant displacement (the unknown rigid motion between teaching and execution);
- :class:`Sinusoid`: a sinusoidal sway about a fixed axis;
- :class:`OperatorMotion`: a seeded, band-limited random motion, a hand moving the body: a random Fourier
  series below the bandwidth, faded in from rest, scaled so that its peak angle (and peak displacement) is
  exactly the requested amplitude and slowed down, if needed, so that its speed never exceeds the speed cap.
"""

import math

import numpy as np
from scipy.optimize import minimize_scalar

from pitrepro import quaternion as Q


def _times(t):
    """``t`` as a float array and whether it was a scalar; rejects non-finite times."""
    array = np.asarray(t, dtype=float)
    if array.ndim > 1:
        raise ValueError(f"t must be a number or a 1-D array of times, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("t must be finite")
    return np.atleast_1d(array), array.ndim == 0


def _out(values, scalar):
    return values[0] if scalar else values


def _vector3(value, name) -> np.ndarray:
    vector = np.asarray(value, dtype=float)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return vector


def _nonnegative(value, name) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value}")
    return value


def _positive(value, name) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


left_jacobian = Q.left_jacobian  # J(r): ω = J(r) ṙ (kept importable from here)


def _left_jacobian_times(r, v) -> np.ndarray:
    """``J(r) v`` for one rotation vector ``r`` ``(3,)`` (the per-step fast path of :func:`left_jacobian`)."""
    theta2 = float(r @ r)
    if theta2 < 1e-8:
        a, b = 0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0
    else:
        theta = math.sqrt(theta2)
        a, b = (1.0 - math.cos(theta)) / theta2, (theta - math.sin(theta)) / (theta2 * theta)
    r0, r1, r2 = float(r[0]), float(r[1]), float(r[2])
    v0, v1, v2 = float(v[0]), float(v[1]), float(v[2])
    c0, c1, c2 = r1 * v2 - r2 * v1, r2 * v0 - r0 * v2, r0 * v1 - r1 * v0  # r × v
    d0, d1, d2 = r1 * c2 - r2 * c1, r2 * c0 - r0 * c2, r0 * c1 - r1 * c0  # r × (r × v)
    return np.array([v0 + a * c0 + b * d0, v1 + a * c1 + b * d1, v2 + a * c2 + b * d2])


class Disturbance:
    """A rigid motion relative to a placed pose; subclasses define :meth:`rotation_vector` and friends."""

    def rotation_vector(self, t) -> np.ndarray:
        """Rotation about the pivot, world axes, rad: ``(3,)`` for a float ``t``, ``(n, 3)`` for ``n`` times."""
        raise NotImplementedError

    def angular_velocity(self, t) -> np.ndarray:
        """World-frame angular velocity of :meth:`rotation_vector` (``Ṙ Rᵀ = [ω]×``), rad/s, same shape."""
        raise NotImplementedError

    def translation(self, t) -> np.ndarray:
        """Displacement of the pivot, world axes, m, same shape as :meth:`rotation_vector`."""
        raise NotImplementedError

    def velocity(self, t) -> np.ndarray:
        """Time derivative of :meth:`translation`, m/s."""
        raise NotImplementedError

    def state(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(rotation_vector(t), angular_velocity(t))``."""
        return self.rotation_vector(t), self.angular_velocity(t)

    def quaternion(self, t) -> np.ndarray:
        """The rotation as a unit quaternion ``(w, x, y, z)``: ``(4,)`` or ``(n, 4)``."""
        return Q.from_rotation_vector(self.rotation_vector(t))


class Static(Disturbance):
    """A constant displacement: ``rotation_deg`` (rotation vector, world axes, degrees) and ``translation`` (m)."""

    def __init__(self, rotation_deg=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)):
        self.rotation = np.radians(_vector3(rotation_deg, "rotation_deg"))
        if np.linalg.norm(self.rotation) >= math.pi:
            raise ValueError(f"rotation_deg must have a norm below 180, got {rotation_deg!r}")
        self.offset = _vector3(translation, "translation")

    def _const(self, value, t):
        times, scalar = _times(t)
        return _out(np.tile(value, (len(times), 1)), scalar)

    def rotation_vector(self, t):
        return self._const(self.rotation, t)

    def angular_velocity(self, t):
        return self._const(np.zeros(3), t)

    def translation(self, t):
        return self._const(self.offset, t)

    def velocity(self, t):
        return self._const(np.zeros(3), t)


class Sinusoid(Disturbance):
    """A sway about a fixed world axis: ``r(t) = amplitude · sin(2π t / period + phase) · axis`` (no translation)."""

    def __init__(self, amplitude_deg: float, period: float = 3.0, axis=(0.0, 0.0, 1.0), phase: float = 0.0):
        self.amplitude = math.radians(_nonnegative(amplitude_deg, "amplitude_deg"))
        if self.amplitude >= math.pi:
            raise ValueError(f"amplitude_deg must be below 180, got {amplitude_deg}")
        self.period = _positive(period, "period")
        axis = _vector3(axis, "axis")
        if np.linalg.norm(axis) < 1e-12:
            raise ValueError("axis must be a nonzero 3-vector")
        self.axis = axis / np.linalg.norm(axis)
        self.phase = float(phase)
        if not math.isfinite(self.phase):
            raise ValueError("phase must be finite")

    def rotation_vector(self, t):
        times, scalar = _times(t)
        angle = self.amplitude * np.sin(2.0 * math.pi * times / self.period + self.phase)
        return _out(angle[:, None] * self.axis, scalar)

    def angular_velocity(self, t):  # fixed axis: ω = ṙ
        times, scalar = _times(t)
        w = 2.0 * math.pi / self.period
        rate = self.amplitude * w * np.cos(w * times + self.phase)
        return _out(rate[:, None] * self.axis, scalar)

    def translation(self, t):
        times, scalar = _times(t)
        return _out(np.zeros((len(times), 3)), scalar)

    velocity = translation


class BandLimitedSignal:
    """A seeded random 3-vector signal ``x(t)``: peak norm ``amplitude``, speed ``|ẋ| <= speed_cap``, spectrum
    below ``bandwidth`` after a fade-in from rest.

    Built in a shape time ``τ`` as a Fourier series of the harmonics ``k / period`` up to ``bandwidth`` (Gaussian
    coefficients of equal variance, only on the axes where ``axes`` is nonzero, weighted by it), multiplied by a
    quintic fade-in ``w(τ)`` over ``1 / bandwidth`` (``w = ẇ = ẅ = 0`` at 0), scaled so that its peak norm is
    ``amplitude``, then played at ``t = τ / c`` with the largest ``c <= 1`` that keeps the speed under the cap.
    After the fade-in the signal repeats every ``period / c`` and holds only frequencies ``<= c · bandwidth``.

    Parameters
    ----------
    amplitude : float
        Peak of ``|x(t)|`` over all ``t >= 0`` (exact to the optimiser's tolerance, about 1e-9 relative).
    bandwidth : float
        Highest frequency, Hz (> 0).
    speed_cap : float
        Upper bound of ``|ẋ(t)|``, units of ``amplitude`` per second (> 0).
    rng : numpy.random.Generator or int or None
    period : float
        Repeat period in shape time, s; ``floor(bandwidth · period)`` harmonics (at least one).
    axes : (3,) array_like
        Weights of the world axes (e.g. ``(1, 1, 0)`` for motion in the xy plane only).
    velocity_map : callable, optional
        ``velocity_map(x, ẋ) -> (n, 3)``, linear in ``ẋ``: the speed that is capped (default ``ẋ`` itself; the
        angular velocity of a rotation vector for :class:`OperatorMotion`).
    """

    def __init__(self, amplitude, bandwidth, speed_cap, rng=None, period=20.0, axes=(1.0, 1.0, 1.0),
                 velocity_map=None):
        self.amplitude = _nonnegative(amplitude, "amplitude")
        self.bandwidth = _positive(bandwidth, "bandwidth")
        self.speed_cap = _positive(speed_cap, "speed_cap")
        self.shape_period = _positive(period, "period")
        weights = _vector3(axes, "axes")
        if np.all(weights == 0.0):
            raise ValueError("axes must have at least one nonzero weight")
        rng = np.random.default_rng(rng)
        n = max(1, int(math.floor(self.bandwidth * self.shape_period + 1e-9)))
        self.frequencies = np.arange(1, n + 1) / self.shape_period  # Hz in shape time
        self._omega = 2.0 * math.pi * self.frequencies
        self.cos_coef = rng.standard_normal((n, 3)) * weights
        self.sin_coef = rng.standard_normal((n, 3)) * weights
        self.fade = 1.0 / self.bandwidth
        self.scale, self.rate = 1.0, 1.0
        self._cache = None
        if self.amplitude == 0.0:
            self.scale = 0.0
            return
        peak = self._peak(lambda tau: self._shape(tau)[0], self.shape_period + self.fade)
        self.scale = self.amplitude / peak
        velocity_map = velocity_map or (lambda x, dx: dx)

        def velocity(tau):
            x, dx = self._shape(tau)
            return velocity_map(self.scale * x, self.scale * dx)

        speed = self._peak(velocity, self.shape_period + self.fade)
        self.rate = min(1.0, self.speed_cap / speed)

    def _shape(self, tau):
        """Unscaled signal and its τ-derivative at the shape times ``tau`` ``(n,)``: two ``(n, 3)`` arrays."""
        w = 2.0 * math.pi * self.frequencies
        phase = np.outer(tau, w)
        cos, sin = np.cos(phase), np.sin(phase)
        s = cos @ self.cos_coef + sin @ self.sin_coef
        ds = (-sin * w) @ self.cos_coef + (cos * w) @ self.sin_coef
        u = np.clip(tau / self.fade, 0.0, 1.0)
        fade = u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
        dfade = 30.0 * u ** 2 * (1.0 - u) ** 2 / self.fade
        return fade[:, None] * s, dfade[:, None] * s + fade[:, None] * ds

    def _peak(self, vector_of, horizon):
        """Largest ``|vector_of(τ)|`` on ``[0, horizon]`` (the whole signal: it repeats after the fade-in)."""
        grid = np.linspace(0.0, horizon, int(horizon * self.bandwidth * 400) + 2)
        norms = np.linalg.norm(vector_of(grid), axis=1)
        h = grid[1] - grid[0]
        best = float(norms.max())
        # refine every local grid maximum close to the best (the true peak is within a grid step of one of them)
        padded = np.concatenate([[-np.inf], norms, [-np.inf]])
        local = (norms >= padded[:-2]) & (norms >= padded[2:])
        for i in np.flatnonzero(local & (norms >= 0.99 * best)):
            lo, hi = max(grid[i] - h, 0.0), min(grid[i] + h, horizon)
            res = minimize_scalar(lambda tau: -np.linalg.norm(vector_of(np.array([tau]))[0]), bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-12})
            best = max(best, -float(res.fun))
        return best

    @property
    def period(self) -> float:
        """Repeat period after the fade-in, s."""
        return self.shape_period / self.rate

    @property
    def fade_in(self) -> float:
        """Duration of the fade-in from rest, s."""
        return self.fade / self.rate

    def both(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``x(t)`` and ``ẋ(t)`` in one evaluation: two ``(3,)`` or ``(n, 3)`` arrays."""
        if isinstance(t, (float, int)) and not isinstance(t, bool):
            if not math.isfinite(t):
                raise ValueError("t must be finite")
            return self._scalar(float(t))
        times, scalar = _times(t)
        x, dx = self._shape(self.rate * times)
        return _out(self.scale * x, scalar), _out(self.scale * self.rate * dx, scalar)

    def _scalar(self, t):
        """Fast path of :meth:`both` for one time (called once per control step; the last time is cached, so that
        ``rotation_vector(t)`` then ``angular_velocity(t)`` evaluates the series once)."""
        cached = self._cache
        if cached is not None and cached[0] == t:
            return cached[1].copy(), cached[2].copy()
        x, dx = self._evaluate_scalar(t)
        self._cache = (t, x, dx)
        return x.copy(), dx.copy()

    def _evaluate_scalar(self, t):
        if self.scale == 0.0:
            return np.zeros(3), np.zeros(3)
        tau = self.rate * t
        phase = self._omega * tau
        cos, sin = np.cos(phase), np.sin(phase)
        s = cos @ self.cos_coef + sin @ self.sin_coef
        ds = (cos * self._omega) @ self.sin_coef - (sin * self._omega) @ self.cos_coef
        u = min(max(tau / self.fade, 0.0), 1.0)
        if u >= 1.0:
            return self.scale * s, (self.scale * self.rate) * ds
        fade = u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
        dfade = 30.0 * u ** 2 * (1.0 - u) ** 2 / self.fade
        return self.scale * fade * s, (self.scale * self.rate) * (dfade * s + fade * ds)

    def value(self, t) -> np.ndarray:
        """``x(t)``: ``(3,)`` or ``(n, 3)``."""
        return self.both(t)[0]

    def derivative(self, t) -> np.ndarray:
        """``ẋ(t)``: ``(3,)`` or ``(n, 3)``."""
        return self.both(t)[1]


class OperatorMotion(Disturbance):
    """A hand moving the body about its pivot: a seeded, band-limited random rotation (and optionally translation).

    Parameters
    ----------
    amplitude_deg : float
        Peak rotation angle ``max_t |r(t)|``, degrees (>= 0, < 180).
    bandwidth : float
        Highest frequency of the motion, Hz (a hand: <= 0.5).
    speed_cap_deg : float
        Upper bound of the angular speed ``|ω(t)|``, deg/s (a hand: <= 30).
    rng : numpy.random.Generator or int or None
        Seed of the motion; the same seed gives the same motion.
    period : float
        Repeat period of the random series before any slow-down, s.
    axes : (3,) array_like
        Weights of the world rotation axes (default all three).
    translation_amplitude : float
        Peak displacement of the pivot, m (default 0: rotation only).
    translation_speed_cap : float
        Upper bound of the pivot's speed, m/s.
    translation_axes : (3,) array_like

    Notes
    -----
    The rotation vector ``r(t)`` is a :class:`BandLimitedSignal`; the angular velocity is ``ω = J(r) ṙ`` with the
    left Jacobian of SO(3) (``|ω| <= |ṙ|``); the cap applies to ``|ω|``.  The motion starts at
    rest at the placed pose (``r = ṙ = 0`` at ``t = 0``).
    """

    def __init__(self, amplitude_deg: float, bandwidth: float = 0.5, speed_cap_deg: float = 30.0, rng=None,
                 period: float = 20.0, axes=(1.0, 1.0, 1.0), translation_amplitude: float = 0.0,
                 translation_speed_cap: float = 0.05, translation_axes=(1.0, 1.0, 1.0)):
        amplitude_deg = _nonnegative(amplitude_deg, "amplitude_deg")
        if amplitude_deg >= 180.0:
            raise ValueError(f"amplitude_deg must be below 180, got {amplitude_deg}")
        _positive(bandwidth, "bandwidth")
        _positive(speed_cap_deg, "speed_cap_deg")
        rng = np.random.default_rng(rng)
        rotation_rng, translation_rng = rng.spawn(2)
        self.amplitude_deg, self.bandwidth, self.speed_cap_deg = amplitude_deg, float(bandwidth), float(speed_cap_deg)
        self.rotation = BandLimitedSignal(math.radians(amplitude_deg), bandwidth, math.radians(speed_cap_deg),
                                          rotation_rng, period, axes,
                                          velocity_map=lambda r, dr: np.einsum("nij,nj->ni", left_jacobian(r), dr))
        self.shift = BandLimitedSignal(translation_amplitude, bandwidth, translation_speed_cap, translation_rng,
                                       period, translation_axes)

    def rotation_vector(self, t):
        return self.rotation.value(t)

    def rotation_vector_rate(self, t):
        """``ṙ(t)``, the derivative of the rotation vector itself, rad/s."""
        return self.rotation.derivative(t)

    def angular_velocity(self, t):
        return self.state(t)[1]

    def state(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(rotation_vector(t), angular_velocity(t))`` in one evaluation (what a driven rod needs per step)."""
        r, dr = self.rotation.both(t)
        if r.ndim == 1:
            return r, _left_jacobian_times(r, dr)
        return r, np.einsum("nij,nj->ni", left_jacobian(r), dr)

    def translation(self, t):
        return self.shift.value(t)

    def velocity(self, t):
        return self.shift.derivative(t)
