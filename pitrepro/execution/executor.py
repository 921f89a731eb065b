"""Online execution of an invariant policy (Sec. II-B, Eqs. 23–27): phase by projection, lag compensation,
incremental next pose.

:class:`PolicyExecutor` turns a learned :class:`pitrepro.representation.InvariantPolicy` into desired poses, one
control period at a time, from the *measured* pose only; it knows nothing of the robot or simulator it drives.
One period (:func:`reference_step`, one line per equation):

1. the measured motion since the last period, projected on the object frame, advances the phase ``s`` (Eq. 23);
2. the signed difference of the commanded and measured phase rates is integrated into the compensated phase
   ``s* >= s`` (Eqs. 24–25), which makes a robot that sticks catch up;
3. the invariances ``ν̂(s*), ω̂(s*)`` are the commanded ones (Eqs. 26–27) and the desired pose is the measured
   pose composed with the policy's own path over ``[s, s + lead]`` (Eqs. 1, 4, 9): pose invariant;
4. optionally the tool presses on along x at the end of the policy and at *guards* (the demonstration's rests,
   :func:`rest_phases`) until it is stalled, which re-synchronises the phase at a contact.

Where and why this departs from the printed equations: ``docs/departures.md#online-execution``.

:func:`reference_step` is the readable numpy form of a period and :mod:`pitrepro.execution._kernel` its
compiled form, the one :meth:`PolicyExecutor.step` runs (``reference=True`` runs the reference instead). The
kernel works on three flat float64 arrays (the tabulated path, the constants, the running state); here the same
values have names (:class:`ExecutorState`).
"""

import math
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.execution._kernel import (GUARD_TOLERANCE, RATE_FLOOR, STATE_FIELDS, _N_STATE, _compose_cells,
                                        _invariances, _path_pose, _step, pack_config, pack_state, pack_table,
                                        unpack_state)
from pitrepro.representation import DEFAULT_PHASE_SMOOTHING, MIN_SAMPLES, encode, rbf_basis

#: Default lag-compensation gain δ of Eq. 25 (dimensionless: s* - s = δ × the integrated phase lag).
DEFAULT_DELTA = 1.0
#: Default look-ahead of the desired pose, s: 10 samples at 1 kHz (one sample does not move a compliant robot).
DEFAULT_LEAD_TIME = 0.01


@dataclass(frozen=True)
class ExecutorParams:
    """Parameters of :class:`PolicyExecutor`."""

    delta: float = DEFAULT_DELTA  #: lag-compensation gain δ (Eq. 25), >= 0; 0 switches the compensation off
    lead_time: float = DEFAULT_LEAD_TIME  #: look-ahead of the desired pose at the commanded phase rate, s
    max_lead: float = 0.05  #: bound of the compensated lead s* - s (anti-windup), phase units (m)
    min_phase_rate: float = 0.01  #: floor of the commanded phase rate in the phase error (Eq. 24), m/s
    rotation_reference: float = 0.05  #: commanded |ω̂| below which its axis is trusted only in proportion, rad/s
    end_tolerance: float = 2e-3  #: the execution is done when s >= L - end_tolerance, phase units (m)
    #: > 0: at the end of the policy, press on along the final x axis until stalled (``docs/departures.md``), m
    end_push: float = 0.0
    max_overrun: float = 0.01  #: with ``end_push``: done anyway after moving on this far past the end, m
    path_resolution: float = 1e-4  #: phase step of the tabulated policy path, m
    #: how the measured increment becomes a phase increment (Eq. 23): ``"sum"`` (translation on x plus the
    #: rotation on the commanded axis) or ``"path"`` (least squares on the policy's own direction at the phase)
    projection: str = "sum"
    #: with ``projection="path"``: weight of the translation against the rotation in the least squares (1: equal)
    translation_weight: float = 1.0
    #: phases (m, increasing, inside the policy) where the execution waits for contact: the phase stops there and
    #: the tool presses on along x until stalled (``guard_push``), then the phase resumes from the guard
    guards: tuple = ()
    guard_push: float = 0.005  #: full press at a guard, m (stalled once it is reached)
    guard_overrun: float = 0.03  #: a guard is passed anyway after the tool moved on this far while pressing, m

    def __post_init__(self):
        if not (math.isfinite(self.path_resolution) and self.path_resolution > 0):
            raise ValueError(f"path_resolution must be > 0, got {self.path_resolution!r}")
        for name in ("delta", "lead_time", "max_lead", "min_phase_rate", "end_tolerance", "end_push", "max_overrun",
                     "guard_push", "guard_overrun"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(self.translation_weight) and self.translation_weight > 0):
            raise ValueError(f"translation_weight must be finite and > 0, got {self.translation_weight!r}")
        if self.projection not in ("sum", "path"):
            raise ValueError(f"projection must be 'sum' or 'path', got {self.projection!r}")
        try:
            guards = tuple(float(g) for g in self.guards)
        except (TypeError, ValueError):
            raise ValueError(f"guards must be a sequence of phases, got {self.guards!r}") from None
        if any(not (math.isfinite(g) and g > 0) for g in guards) or list(guards) != sorted(set(guards)):
            raise ValueError(f"guards must be finite, positive and strictly increasing, got {self.guards!r}")
        if guards and self.guard_push <= 0:
            raise ValueError("guard_push must be > 0 when there are guards")
        object.__setattr__(self, "guards", guards)
        if not (math.isfinite(self.rotation_reference) and self.rotation_reference > 0):
            raise ValueError(f"rotation_reference must be > 0, got {self.rotation_reference!r}")


@dataclass(slots=True)
class Command:
    """What :meth:`PolicyExecutor.step` returns for one control period."""

    p_d: np.ndarray  #: (3,) desired position, m
    q_d: np.ndarray  #: (4,) desired orientation (w, x, y, z)
    nu: float  #: commanded speed ν̂(s*) along the object x axis, m/s (Eq. 26)
    omega: np.ndarray  #: (3,) commanded body angular velocity ω̂(s*), rad/s (Eq. 27)
    s: float  #: measured phase (Eq. 23), m
    s_star: float  #: compensated phase (Eq. 25), m
    e_s: float  #: phase error (Eq. 24, signed), m/s
    lead: float  #: how far ahead of the measured pose the desired pose lies along the policy, phase units (m)
    horizon: float  #: lead / ṡ_d: the time the policy takes to cover the lead (the Δt of an equivalent Eq. 9 step), s
    done: bool  #: the measured phase reached the end of the policy (within ``end_tolerance``; see ``end_push``)


@dataclass
class ExecutorState:
    """The running state of :class:`PolicyExecutor` between two periods, by name (the compiled step keeps the
    same values in a flat array: :func:`pitrepro.execution._kernel.unpack_state`)."""

    s: float  #: measured phase (Eq. 23), m
    lag: float  #: integral of the phase error (Eq. 25), phase units
    push: float  #: press past the end of the policy or at a guard, m
    overrun: float  #: how far the measured pose moved on along x while pressing, m
    guard: int  #: index of the next guard not yet passed
    guarding: bool  #: pressing at a guard (then ``guard`` indexes a guard)
    p: np.ndarray  #: (3,) previous measured position, m
    q: np.ndarray  #: (4,) previous measured orientation (normalised)
    omega: np.ndarray  #: (3,) ω̂ commanded at the previous period, rad/s
    nu: float  #: ν̂ commanded at the previous period (before any press), m/s
    rate: float  #: phase rate ν̂ + γ‖ω̂‖ commanded at the previous period, m/s
    q_d: np.ndarray  #: (4,) previous desired orientation (for its sign)


def on_grid(executor, values, s):
    """``values (n + 1, k)`` given on the nodes of the executor's phase grid, interpolated linearly at phase ``s``
    (clipped to ``[0, L]``); shape ``(k,)``."""
    x = min(max(s, 0.0), executor.length) / executor.grid_spacing
    i = min(int(x), len(values) - 2)
    return values[i] + (x - i) * (values[i + 1] - values[i])


def reference_step(executor, state: ExecutorState, p, q):
    """One period of :meth:`PolicyExecutor.step` in plain numpy (Eqs. 23–27, read as
    ``docs/departures.md#online-execution`` says): the reference of the compiled :func:`~pitrepro.execution._step`.

    Parameters
    ----------
    executor : PolicyExecutor
        Read only: ``params``, ``dt``, ``gamma``, ``length`` and the tabulated path ``path_positions (n+1, 3)``,
        ``path_quaternions (n+1, 4)``, ``path_invariances (n+1, 4)`` (ν̂, ω̂ on the phase grid).
    state : ExecutorState
        The running state after the previous period (not modified).
    p : ndarray, shape (3,)
    q : ndarray, shape (4,)
        The measured pose, ``q`` of unit norm.

    Returns
    -------
    command : Command
    state : ExecutorState
        The running state for the next period.
    """
    P, dt, gamma, L, x = executor.params, executor.dt, executor.gamma, executor.length, np.array([1.0, 0.0, 0.0])
    a = Q.rotate(state.q, x)                                            # object x axis a of the pose k-1
    dp_x = (p - state.p) @ a                                            # Eq. 23: the translation on a
    rot = Q.to_rotation_vector(Q.multiply(Q.conjugate(state.q), q))     # Eq. 23: ω_m Δt, body frame of k-1
    w_norm = np.linalg.norm(state.omega)
    if P.projection == "path" and state.rate > RATE_FLOOR:             # Eq. 23, least squares on (ν̂, γω̂)/ṡ
        alpha, beta, w = state.nu / state.rate, gamma * w_norm / state.rate, P.translation_weight
        ds = (w * alpha * dp_x + gamma ** 2 * (rot @ state.omega) / state.rate) / (w * alpha ** 2 + beta ** 2)
    else:                                                               # Eq. 23, rotation on the commanded axis
        ds = dp_x + gamma * (rot @ state.omega) / max(w_norm, P.rotation_reference)
    guard = P.guards[state.guard] if state.guard < len(P.guards) else L  # the phase stops at the next guard
    s = min(max(state.s + ds, 0.0), guard)                              # Eq. 23: s(k) = s(k-1) + Δs
    e_s = max(state.rate, P.min_phase_rate) - ds / dt                   # Eq. 24: signed phase-rate error
    lag = min(max(state.lag + e_s * dt, 0.0), executor.max_lag)         # Eq. 25: ∫ e_s dt, bounded
    s_star = min(s + P.delta * lag, guard)                              # Eq. 25: s* = s + δ ∫ e_s dt
    invariances = on_grid(executor, executor.path_invariances, s_star)
    nu, omega = invariances[0], invariances[1:]                         # Eqs. 26-27: ν̂(s*), ω̂(s*)
    rate = nu + gamma * np.linalg.norm(omega)                           # Eq. 16: the commanded phase rate ṡ_d
    lead = min(max(rate, 0.0) * P.lead_time + (s_star - s), guard - s)  # how far ahead along the path
    horizon = lead / rate if rate > RATE_FLOOR else 0.0                 # the Δt of an equivalent Eq. 9 step
    p_a, p_b = (on_grid(executor, executor.path_positions, t) for t in (s, s + lead))
    q_a, q_b = (Q.normalize(on_grid(executor, executor.path_quaternions, t)) for t in (s, s + lead))
    p_d = p + Q.rotate(q, Q.rotate(Q.conjugate(q_a), p_b - p_a))        # Eqs. 1, 4, 9: T T_path(s)⁻¹ T_path(s+lead)
    q_d = Q.multiply(q, Q.multiply(Q.conjugate(q_a), q_b))              # Eqs. 1, 4, 9: the orientation
    q_d = -q_d if q_d @ state.q_d < 0.0 else q_d                        # continuous in sign
    # the end and the guards (not in the paper): press on along x at the floor rate while the tool is slower
    at_guard, at_end = guard < L and s_star >= guard - GUARD_TOLERANCE, guard == L and s >= L - P.end_tolerance
    push, overrun, guarding, k, nu_pressed = state.push, state.overrun, at_guard, state.guard, nu
    if at_guard or (at_end and P.end_push > 0):
        push = min(max(push + P.min_phase_rate * dt - dp_x, 0.0), P.guard_push if at_guard else P.end_push)
        overrun += max(dp_x, 0.0)
        p_d = p_d + (P.min_phase_rate * P.lead_time + push) * Q.rotate(q_d, x)
        nu_pressed = max(nu, P.min_phase_rate)
    elif guard < L or P.end_push > 0:
        push = overrun = 0.0
    if at_guard and (push >= P.guard_push or overrun >= P.guard_overrun):  # stalled at the guard: resume
        s, lag, push, overrun, guarding, k = guard, 0.0, 0.0, 0.0, False, k + 1
    done = at_end and (P.end_push == 0.0 or push >= P.end_push or overrun >= P.max_overrun)
    command = Command(p_d, q_d, float(nu_pressed), omega, float(s), float(s_star), float(e_s), float(lead),
                      float(horizon), bool(done))
    return command, ExecutorState(float(s), float(lag), float(push), float(overrun), k, bool(guarding), p.copy(),
                                  q.copy(), omega, float(nu), float(rate), q_d)


# ------------------------------------------------------------------ the executor
def _check_position(p):
    if type(p) is np.ndarray and p.shape == (3,) and p.dtype == np.float64:
        x, y, z = p.tolist()  # the usual case, cheaply
    else:
        p = np.asarray(p, dtype=float)
        if p.shape != (3,):
            raise ValueError(f"measured position must have shape (3,), got {p.shape}")
        x, y, z = float(p[0]), float(p[1]), float(p[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"measured position contains NaN or inf: {p}")
    return (x, y, z)


def _check_quaternion(q, tolerance=Q.UNIT_TOLERANCE):
    if type(q) is np.ndarray and q.shape == (4,) and q.dtype == np.float64:
        w, x, y, z = q.tolist()  # the usual case, cheaply
    else:
        q = np.asarray(q, dtype=float)
        if q.shape != (4,):
            raise ValueError(f"measured quaternion must have shape (4,), got {q.shape}")
        w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n):
        raise ValueError(f"measured quaternion contains NaN or inf: {q}")
    if abs(n - 1.0) > tolerance:
        raise ValueError(f"measured quaternion is not a unit quaternion: |q| = {n:.6g} (tolerance {tolerance})")
    return (w / n, x / n, y / n, z / n)


def _state_entry(name: str, kind, doc: str) -> property:
    """A read-only attribute of :class:`PolicyExecutor`: the entry ``name`` of its running state, as ``kind``."""
    index = STATE_FIELDS[name][0]
    return property(lambda self: kind(self._state[index]), doc=doc)


class PolicyExecutor:
    """Execute an invariant policy online from measured poses (Sec. II-B, Eqs. 23–27).

    :meth:`step` is the checked public path: it validates the measured pose and runs one period in the compiled
    kernel (or, with ``reference=True``, in :func:`reference_step`: the same numbers to rounding, slowly).

    For a runner that calls the compiled step inside its own compiled code (one compiled call per control
    period), :attr:`step_kernel` is that kernel and :meth:`kernel_arguments` the arrays it reads. Such a caller
    must check the measured pose itself as :meth:`step` does (finite, ``q`` of unit norm within
    ``quaternion.UNIT_TOLERANCE``, normalised) and always runs the kernel, whatever ``reference`` says.

    Parameters
    ----------
    policy : InvariantPolicy
        Needs ``centers``, ``widths``, ``w_nu``, ``w_omega`` (Eqs. 18–22), ``length`` and ``gamma``.
    dt : float
        Control period, s (the interval between two calls of :meth:`step`).
    gamma : float, optional
        Rotation weight of the phase, m/rad (default: the policy's; another value makes the online phase
        inconsistent with the phase the policy was learned on).
    delta : float, optional
        Lag-compensation gain δ (Eq. 25), overrides ``params.delta``.
    params : ExecutorParams
    reference : bool
        Run :meth:`step` on the numpy reference :func:`reference_step` instead of the compiled kernel.

    Attributes
    ----------
    step_kernel : numba dispatcher
        The compiled period ``step_kernel(table, cfg, state, out, px, py, pz, qw, qx, qy, qz)`` with
        ``(table, cfg, state) = kernel_arguments()``, ``out`` a float64 array ``(10,)`` and the measured pose as
        floats (``q`` normalised). It updates ``state`` in place, writes ``p_d``, ``q_d``, ``ω̂`` into
        ``out[0:3]``, ``out[3:7]``, ``out[7:10]`` and returns ``(nu, s, s_star, e_s, lead, horizon, done)``, the
        scalar fields of :class:`Command`. Take it into a module global (``_step = PolicyExecutor.step_kernel``)
        to call it from numba code.

    Examples
    --------
    >>> executor = PolicyExecutor(policy, dt=1e-3)            # doctest: +SKIP
    >>> executor.reset(p0, q0)                                 # doctest: +SKIP
    >>> command = executor.step(p_measured, q_measured)        # doctest: +SKIP
    >>> robot.command_pose(command.p_d, command.q_d)           # doctest: +SKIP
    """

    step_kernel = staticmethod(_step)

    def __init__(self, policy, dt: float, gamma: float | None = None, delta: float | None = None,
                 params: ExecutorParams = ExecutorParams(), reference: bool = False):
        if not (np.isscalar(dt) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if delta is not None:
            if not (np.isscalar(delta) and math.isfinite(delta) and delta >= 0):
                raise ValueError(f"delta must be a finite number >= 0, got {delta!r}")
            params = ExecutorParams(**{**params.__dict__, "delta": float(delta)})
        gamma = policy.gamma if gamma is None else gamma
        if not (np.isscalar(gamma) and math.isfinite(gamma) and gamma >= 0):
            raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
        if not isinstance(reference, (bool, np.bool_)):
            raise ValueError(f"reference must be True or False, got {reference!r}")
        self.policy = policy
        self.dt = float(dt)
        self.gamma = float(gamma)
        self.params = params
        self.reference = bool(reference)
        self.length = float(policy.length)
        if params.guards and params.guards[-1] >= self.length - params.end_tolerance:
            raise ValueError(f"guards must lie inside the policy (below {self.length - params.end_tolerance:.4g} m),"
                             f" got {params.guards}")
        self._guards = list(params.guards)
        self._lag_max = params.max_lead / params.delta if params.delta > 0 else 0.0
        self._build_path(params.path_resolution)
        self._cfg = pack_config(self.dt, self.gamma, self.length, self._ds, self._lag_max, params)
        self._state = np.zeros(_N_STATE)  # the running state (ExecutorState, flat), set by reset()
        self._started = False

    def _build_path(self, resolution):
        """Tabulate the policy's own path in its start frame on a uniform phase grid (Eqs. 1, 4, 9).

        ``P[i], Qs[i]``: pose reached from the identity by composing the policy's increments from phase 0 to
        ``i Δs``. Each cell is one Eq. 9 step with the invariances at its midpoint and the time ``Δs / ṡ`` the
        policy takes to cover it, i.e. with the geometry per unit phase ``(ν̂, ω̂) / ṡ`` (bounded even where the
        policy slows down); cells where ``ṡ <= RATE_FLOOR`` (a pause) do not move.
        """
        n = max(int(math.ceil(self.length / resolution)), 2)
        self._ds = self.length / n
        mid = (np.arange(n) + 0.5) * self._ds
        values = rbf_basis(mid, self.policy.centers, self.policy.widths) @ self.policy.weights  # (n, 4)
        rate = values[:, 0] + self.gamma * np.linalg.norm(values[:, 1:], axis=1)
        dt = np.where(rate > RATE_FLOOR, self._ds / np.maximum(rate, RATE_FLOOR), 0.0)
        half = 0.5 * dt[:, None] * values[:, 1:]
        P, Qs = _compose_cells(np.ascontiguousarray(values[:, 0] * dt), np.ascontiguousarray(half))
        self.path_positions, self.path_quaternions = P, Qs
        # the invariances on the nodes of the same grid, interpolated linearly by invariances()
        nodes = rbf_basis(np.arange(n + 1) * self._ds, self.policy.centers, self.policy.widths) @ self.policy.weights
        self.path_invariances = nodes
        self._table = pack_table(P, Qs, nodes)  # one row per node for the kernels

    @property
    def grid_spacing(self) -> float:
        """Phase step of the tabulated path (``path_resolution`` rounded to divide the length), m."""
        return self._ds

    @property
    def max_lag(self) -> float:
        """Bound of the integrated phase lag (Eq. 25, anti-windup): ``max_lead / δ`` (0 for δ = 0), phase units."""
        return self._lag_max

    def path_pose(self, s: float):
        """Pose ``(position, quaternion)`` of the policy's path at phase ``s``, in the frame of phase 0 (tuples)."""
        return _path_pose(self._table, self.length, self._ds, float(s))

    @property
    def delta(self) -> float:
        return self.params.delta

    def invariances(self, s: float):
        """``(ν̂(s), ω̂(s))`` of Eqs. 26–27 at phase ``s`` as ``(float, tuple of 3 floats)``.

        Interpolated linearly between the RBF values (Eqs. 18–22) on the grid of the tabulated path (spacing
        ``path_resolution``, far below the basis widths), clipped to ``[0, L]``.
        """
        return _invariances(self._table, self.length, self._ds, float(s))

    # the running state, read from the kernel's array
    s = _state_entry("s", float, "The measured phase (Eq. 23), m.")
    lag = _state_entry("lag", float, "The integral of the phase error (Eq. 25), phase units.")
    push = _state_entry("push", float, "The press past the end of the policy or at a guard (``end_push``, "
                                       "``guard_push``), m.")
    overrun = _state_entry("overrun", float, "How far the measured pose moved on along x while pressing, m.")
    guarding = _state_entry("guarding", bool, "Pressing at a guard.")

    @property
    def state(self) -> ExecutorState:
        """A copy of the running state, by name."""
        return ExecutorState(**unpack_state(self._state))

    def kernel_arguments(self):
        """``(table, cfg, state)``: the arrays :attr:`step_kernel` reads, the executor's own (not copies).

        ``table (n+1, 11)`` is the tabulated path and ``cfg`` the constants (read only); ``state (22,)`` is the
        running state, which the kernel updates in place and :meth:`reset` sets (the layouts:
        :mod:`pitrepro.execution._kernel`). The same three arrays for the executor's whole life.
        """
        return self._table, self._cfg, self._state

    def reset(self, p, q, s: float = 0.0) -> None:
        """Start (or restart) the execution at the measured pose ``(p (3,), q (4,))`` and phase ``s``."""
        p = _check_position(p)
        q = _check_quaternion(q)
        if not (math.isfinite(s) and 0.0 <= s <= self.length):
            raise ValueError(f"start phase must be within [0, {self.length}], got {s!r}")
        s = float(s)
        guard = 0  # index of the next guard not yet passed
        while guard < len(self._guards) and self._guards[guard] <= s:
            guard += 1
        nu, omega = self.invariances(s)
        rate = nu + self.gamma * math.sqrt(omega[0] ** 2 + omega[1] ** 2 + omega[2] ** 2)
        pack_state({"s": s, "lag": 0.0, "push": 0.0, "overrun": 0.0, "guard": guard, "guarding": 0.0, "p": p,
                    "q": q, "omega": omega, "nu": nu, "rate": rate, "q_d": q}, self._state)
        self._started = True

    def step(self, p_measured, q_measured) -> Command:
        """One control period: measured pose in, desired pose and commanded invariances out.

        Parameters
        ----------
        p_measured : array-like, shape (3,)
        q_measured : array-like, shape (4,)
            Unit quaternion (w, x, y, z); either sign. ``| |q| - 1 | > 1e-3`` raises.

        Returns
        -------
        Command

        Raises
        ------
        ValueError
            NaN/inf in the measured pose, wrong shapes, non-unit quaternion, or no :meth:`reset` before.
        """
        if not self._started:
            raise ValueError("call reset(p, q) before step()")
        px, py, pz = _check_position(p_measured)
        qw, qx, qy, qz = _check_quaternion(q_measured)
        if self.reference:
            command, state = reference_step(self, self.state, np.array([px, py, pz]), np.array([qw, qx, qy, qz]))
            pack_state(vars(state), self._state)
            return command
        out = np.empty(10)  # p_d, q_d, ω̂ (the Command's arrays are views of it)
        nu, s, s_star, e_s, lead, h, done = _step(self._table, self._cfg, self._state, out,
                                                  px, py, pz, qw, qx, qy, qz)
        return Command(out[0:3], out[3:7], nu, out[7:10], s, s_star, e_s, lead, h, done)


def rest_phases(policy, fraction: float = 0.2, gamma: float | None = None) -> tuple:
    """Phases where the demonstration came to rest between two motions: the guards of :class:`ExecutorParams`.

    A rest has no length in phase (Eq. 17 counts motion only), so in the fitted policy it shows as a dip of the
    phase rate ``ν̂ + γ‖ω̂‖`` between two parts that move: every stretch of the phase where the rate is below
    ``fraction`` of its largest value and that has faster stretches on both sides gives the phase of its minimum
    (the rests at the start and the end of the policy are not interior and give nothing).

    Returns
    -------
    tuple of float
        Increasing phases, m.
    """
    if not (math.isfinite(fraction) and 0.0 < fraction < 1.0):
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    gamma = policy.gamma if gamma is None else gamma
    if not (isinstance(gamma, (int, float, np.floating, np.integer)) and math.isfinite(gamma) and gamma >= 0):
        raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
    gamma = float(gamma)
    s = np.linspace(0.0, float(policy.length), max(int(math.ceil(policy.length / 1e-4)), 2) + 1)
    rate = policy.nu(s) + gamma * np.linalg.norm(policy.omega(s), axis=1)  # Eq. 16 with this gamma
    slow = rate < fraction * rate.max()
    edges = np.flatnonzero(np.diff(slow.astype(int)))  # i: slow[i] != slow[i + 1]
    out = []
    for begin, end in zip(edges[:-1], edges[1:]):
        if not slow[begin] and slow[begin + 1]:  # fast -> slow at begin, slow -> fast at end
            i = begin + 1 + int(np.argmin(rate[begin + 1:end + 1]))
            out.append(float(s[i]))
    return tuple(out)


@dataclass(slots=True)
class ReplayCommand:
    """What :meth:`Replay.step` returns: the demonstrated world pose of the current sample and the
    demonstration's own invariances there."""

    p_d: np.ndarray  #: (3,)
    q_d: np.ndarray  #: (4,)
    k: int  #: sample index
    done: bool  #: the last sample is being commanded
    nu: float = 0.0  #: the demonstration's ν at this sample (Eq. 13, low-pass filtered), m/s
    omega: tuple = (0.0, 0.0, 0.0)  #: the demonstration's body-frame ω at this sample (Eq. 14, filtered), rad/s


class Replay:
    """Replay of a demonstrated world-frame trajectory, sample by sample, ignoring the measured pose.

    The baseline the paper's Fig. 6 (left) compares against: the trajectory stays where it was demonstrated, so
    when the object is elsewhere (or moves) the robot is pulled off the constraint.

    Parameters
    ----------
    positions : array-like, shape (T, 3)
    quaternions : array-like, shape (T, 4)
    dt : float
        Sampling interval of the demonstration; one sample is replayed per call of :meth:`step`, so the
        replay runs at the demonstrated speed only when the control period equals ``dt``.
    smoothing : float
        Standard deviation (s) of the Gaussian low-pass applied to the demonstration's invariances ν, ω that
        :meth:`step` yields with each sample (the same filter as the fitting phase of
        :func:`pitrepro.representation.fitting_phase`; 0: the raw Eqs. 13-14, sensor noise included).

    Attributes
    ----------
    nu : ndarray, shape (T,)
        The demonstration's ν at each sample (the increment into the sample; sample 0 takes the first).
    omega : ndarray, shape (T, 3)
        Its body-frame ω at each sample.
    """

    def __init__(self, positions, quaternions, dt, smoothing: float = DEFAULT_PHASE_SMOOTHING):
        self.positions = np.asarray(positions, dtype=float)
        self.quaternions = Q.check_unit(np.asarray(quaternions, dtype=float), "replay quaternions")
        if self.positions.ndim != 2 or self.positions.shape[1] != 3 or len(self.positions) != len(self.quaternions):
            raise ValueError("positions must have shape (T, 3) matching quaternions (T, 4)")
        if not np.all(np.isfinite(self.positions)):
            raise ValueError("replay positions contain NaN or inf")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self.dt = float(dt)  # one demonstrated sample is replayed per control period of this length
        if not (math.isfinite(smoothing) and smoothing >= 0):
            raise ValueError(f"smoothing must be >= 0, got {smoothing!r}")
        self.nu, self.omega = _sample_invariances(self.positions, self.quaternions, self.dt, smoothing)
        self._nu = self.nu.tolist()
        self._omega = [tuple(row) for row in self.omega.tolist()]
        self._rows = list(zip(self.positions, self.quaternions))  # views of each sample's row (cheap to index)
        self.k = 0

    def reset(self, p=None, q=None) -> None:
        """Restart at the first sample (the measured pose is ignored)."""
        self.k = 0

    def step(self, p_measured=None, q_measured=None) -> ReplayCommand:
        """The next demonstrated sample (the last one is held)."""
        last = len(self._rows) - 1
        k = min(self.k, last)
        self.k += 1
        p, q = self._rows[k]
        return ReplayCommand(p, q, k, k == last, self._nu[k], self._omega[k])


def moved_to_start(positions, quaternions, p_start, q_start):
    """A demonstrated trajectory moved rigidly so that its first pose is ``(p_start, q_start)``.

    The world-frame motion :math:`\\mathbf{q}_m = \\mathbf{q}^* \\bar{\\mathbf{q}}(0)` carries every sample:

    .. math:: \\mathbf{p}'(k) = \\mathbf{p}^* + R(\\mathbf{q}_m)(\\mathbf{p}(k) - \\mathbf{p}(0)), \\qquad
       \\mathbf{q}'(k) = \\mathbf{q}_m \\mathbf{q}(k)

    What a teach-in replay does relative to a located start: the shape of the path is kept in the world, so a
    :class:`Replay` of the moved samples still ignores where the object goes after the start.

    Parameters
    ----------
    positions : array-like, shape (T, 3)
    quaternions : array-like, shape (T, 4)
    p_start : array-like, shape (3,)
    q_start : array-like, shape (4,)

    Returns
    -------
    positions, quaternions : ndarray, shapes (T, 3), (T, 4)
    """
    p = np.asarray(positions, dtype=float)
    q = Q.check_unit(np.asarray(quaternions, dtype=float), "quaternions")
    p_star = np.asarray(p_start, dtype=float)
    q_star = Q.check_unit(np.asarray(q_start, dtype=float), "q_start")
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != (len(p), 4) or p_star.shape != (3,) or not np.all(
            np.isfinite(p)) or not np.all(np.isfinite(p_star)):
        raise ValueError("positions (T, 3) and quaternions (T, 4) must match and p_start must be 3 finite numbers")
    q_m = Q.multiply(q_star, Q.conjugate(q[0]))  # the rigid motion's rotation
    R_m = Q.matrix_from_quaternion(q_m)
    return p_star + (p - p[0]) @ R_m.T, Q.canonical(Q.multiply(q_m, q))


def _sample_invariances(positions, quaternions, dt, smoothing):
    """ν (T,) and ω (T, 3) of a sampled trajectory per sample: Eqs. 13-14 of the increment into each sample
    (sample 0 takes the first increment), low-pass filtered over ``smoothing`` seconds."""
    from scipy.ndimage import gaussian_filter1d

    if len(positions) < MIN_SAMPLES:
        return np.zeros(len(positions)), np.zeros((len(positions), 3))
    inv = encode(positions, quaternions, dt)
    nu = np.concatenate([inv.nu[:1], inv.nu])
    omega = np.vstack([inv.omega[:1], inv.omega])
    if smoothing > 0:
        nu = gaussian_filter1d(nu, smoothing / dt, mode="nearest")
        omega = gaussian_filter1d(omega, smoothing / dt, axis=0, mode="nearest")
    return nu, omega


# ------------------------------------------------------------------ phases of recorded trajectories (analysis)
def world_arc_length(positions, quaternions, gamma):
    """The plain weighted arc length of Eq. 17 of a world-frame trajectory, cumulated: shape (T,), ``s[0] = 0``.

    .. math:: s(k) = \\sum_{i \\le k} \\|\\mathbf{p}(i) - \\mathbf{p}(i-1)\\| + 2\\gamma\\|\\log(\\mathbf{q}(i)
       \\bar{\\mathbf{q}}(i-1))\\|

    Every motion counts, including the motion of the object the robot is in contact with: that is why it cannot
    serve as the online phase when the object moves.
    """
    p = np.asarray(positions, dtype=float)
    q = Q.check_unit(np.asarray(quaternions, dtype=float), "quaternions")
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)  # |p(k) - p(k-1)|
    turns = 2.0 * np.linalg.norm(Q.log(Q.multiply(q[1:], Q.conjugate(q[:-1]))), axis=1)  # 2 |log(q(k) q̄(k-1))|
    return np.concatenate([[0.0], np.cumsum(steps + gamma * turns)])
