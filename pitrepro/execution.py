"""Online execution of an invariant policy (Sec. II-B, Eqs. 23–27): phase by projection, lag compensation,
incremental next pose.

:class:`PolicyExecutor` turns a learned :class:`pitrepro.representation.InvariantPolicy` into desired poses, one
control period at a time, from the *measured* pose only. It knows nothing of the robot or simulator it drives.
Each :meth:`PolicyExecutor.step` does:

1. **Measured phase by projection (Eq. 23).** The measured motion since the last step is projected on the object
   frame: the translation on the x axis ``a = R(q(k-1)) e_x`` of the previous measured pose, the rotation on the
   *commanded* rotation axis,

   .. math:: \\Delta s = \\Delta\\mathbf{p}\\cdot\\mathbf{a} + \\gamma\\,\\Delta t\\,
      \\boldsymbol{\\omega}_m\\cdot\\hat{\\boldsymbol{\\omega}}/\\max(\\|\\hat{\\boldsymbol{\\omega}}\\|,\\omega_{ref})

   with ``ω_m = 2 log(q̄(k-1) q(k)) / Δt`` the measured body-frame angular velocity and ``ω̂`` the angular velocity
   commanded at the previous step. *Difference from the printed Eq. 23*, which projects ``Δp + 2γ log(Δq)`` on
   ``a``: the offline phase (Eq. 17, as encoded by :mod:`pitrepro.representation`) counts ``γ‖ω‖`` of *every*
   rotation, the bend of the wire included, while Eq. 23 as printed would count only the rotation about x. Projecting
   the measured rotation on the commanded axis counts the same rotations the policy counts (the screw about x, the
   bend along the arc) and ignores rotations of the wire about other axes. Below ``ω_ref`` (``rotation_reference``)
   the commanded axis is not trusted and the rotational term fades out linearly.

   *Least squares on the policy's direction* (``ExecutorParams.projection = "path"``, optional). The sum above
   counts a measured translation along x in full even where the policy mostly turns (a screw). With ``"path"``
   the measured increment ``m = (Δp·a, γ ω_m Δt)`` is projected on the policy's own direction at the phase,
   ``u = (α, β) = (ν̂, γ ω̂) / ṡ`` (``ṡ = ν̂ + γ‖ω̂‖``, the rotation on the commanded axis), by least squares::

       Δs = (w α Δp·a + γ² ω_m·ω̂ Δt / ṡ) / (w α² + β²)

   with ``w`` the weight of the translation against the rotation (``translation_weight``, 1: plain least
   squares). For a motion along the path (``Δp·a = α Δs``, rotation ``β Δs``) it is the same ``Δs`` as the sum,
   whatever ``w``, where ``‖ω̂‖ >= rotation_reference`` (below it the sum fades its rotational term out and the
   two differ); a motion off that direction moves the phase by its weighted component along it, so where the
   policy turns, an axial motion (e.g. carried by a moving object) weighs by its small share ``α`` (times
   ``w``).
2. **Lag compensation (Eqs. 24–25).** The phase error compares the commanded and measured *phase rates*, i.e. the
   tangential components of the desired and measured velocities::

       e_s = max(ν̂ + γ‖ω̂‖, min_phase_rate) - Δs/Δt      (signed)
       I   = clip(I + e_s Δt, 0, max_lead / δ)
       s*  = min(s + δ I, L)                               (Eq. 25)

   *Difference from the printed Eq. 24* (``‖ṗ_d - ṗ‖ + γ‖ω_d - ω‖``): a norm is never negative, so its integral
   can only grow and ``s*`` would run away as soon as the robot moves faster than commanded or the wire moves
   sideways; the signed tangential difference makes Eq. 25 an integral controller on the phase lag that stops
   growing once the robot moves at the commanded rate. The floor ``min_phase_rate`` lets ``s*`` cross a point where
   the policy's invariances vanish (a pause in the demonstration), where the phase would otherwise never advance.
3. **Invariances at s* and the next desired pose (Eqs. 26–27, Eqs. 1, 4, 9).** ``ν̂(s*)``, ``ω̂(s*)`` are evaluated
   (they are the commanded invariances and set the commanded phase rate ``ṡ_d = ν̂ + γ‖ω̂‖``). The desired pose is
   the measured pose composed with the policy's own increments over the phase interval ``[s, s + lead]``::

       lead = min(ṡ_d · lead_time + (s* - s), L - s)      (phase units, m)
       T_d  = T_measured · T_path(s)⁻¹ T_path(s + lead)    (Eq. 1/4: a product of Eq. 9 steps)

   ``T_path`` is the policy's path in its own start frame, tabulated once on a fine phase grid by Eq. 9 steps
   (body form, as :func:`pitrepro.representation.step_pose`) with the geometry per unit phase ``(ν̂, ω̂)/ṡ``;
   only the *relative* transform enters, so the command is pose invariant. For a lead of one sample this is exactly
   the one-step Eq. 9 from the measured pose; ``horizon = lead / ṡ_d`` is the equivalent time step.

   **How far ahead.** The lead is the commanded phase rate times ``lead_time`` (a named parameter, default
   :data:`DEFAULT_LEAD_TIME` = 10 samples at 1 kHz; the paper notes that an offset of one sample from the current
   pose may not move a compliant robot at all) plus the compensated lag ``s* - s``. This is where the lag
   compensation acts: while the robot sticks, ``s*`` runs ahead of ``s``, the desired pose moves further ahead and
   the impedance force grows until friction is overcome. Evaluating the invariances at ``s*`` alone would not do
   it: where the policy's speed is constant, ``ν̂(s*) = ν̂(s)``. Composing along the path (rather than one long
   Eq. 9 step along the current tangent) keeps the desired pose on the curve over long leads and carries the
   remaining translation of one part of the task into the next (the end of the slide into the screw). The lead
   never reaches past the end of the policy, so nothing is commanded after it.
4. **The end** (optional, ``ExecutorParams.end_push > 0``). The measured phase is an estimate: when the object
   itself moves (a rod swung about its clamp carries the ring along its tangent) it runs ahead or behind the
   true progress, and an executor that stops commanding at ``s = L`` leaves the tool short of the end. With
   ``end_push``, once ``s >= L - end_tolerance`` the desired pose is pressed on along the final x axis at the
   floor rate ``min_phase_rate``, the press growing (up to ``end_push``) while the tool moves slower than that,
   and ``done`` is reported only when the tool is stalled at the full press (an end stop, a seated thread) or
   has moved on ``max_overrun``.
5. **Guards** (optional, ``ExecutorParams.guards``, e.g. the demonstration's rests of :func:`rest_phases`). The
   measured and the compensated phase stop at the next guard; once ``s*`` is there the desired pose is pressed
   on along x exactly as at the end (floor rate, a press growing up to ``guard_push`` while the tool moves
   slower), and when the tool is stalled at the full press (the contact the demonstrator paused at) or has
   moved on ``guard_overrun``, the phase is set to the guard, the lag to zero, and the execution goes on. This
   re-synchronises a phase that has drifted from the tool's true progress (an object moving along its own
   tangent, which the tool's pose cannot tell from the tool's motion) at a contact event; not in the paper.

All per-step arithmetic is scalar (``math``) in one compiled kernel (:func:`_step`, :mod:`pitrepro._jit`): the
policy's path and its invariances are tabulated once on a fine phase grid (one float64 array) and interpolated; the
executor's running state lives in a small float64 array the kernel updates in place (``python -m pitrepro bench
execution`` times one step).
"""

import math
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro._jit import kernel, square
from pitrepro.quaternion import qconj, qmul, qrot  # noqa: F401  (scalar kernels, also importable from here)
from pitrepro.representation import DEFAULT_PHASE_SMOOTHING, MIN_SAMPLES, encode, rbf_basis

#: Default lag-compensation gain δ of Eq. 25 (dimensionless: s* - s = δ × the integrated phase lag).
DEFAULT_DELTA = 1.0
#: Default look-ahead of the desired pose, s: 10 samples at 1 kHz (one sample does not move a compliant robot).
DEFAULT_LEAD_TIME = 0.01
#: Phase rates below this (m/s) are treated as zero when converting a phase lead into a time horizon.
RATE_FLOOR = 1e-9
#: The compensated phase counts as at a guard within this of it, m (phase units).
GUARD_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ExecutorParams:
    """Parameters of :class:`PolicyExecutor`."""

    delta: float = DEFAULT_DELTA  #: lag-compensation gain δ (Eq. 25), >= 0; 0 switches the compensation off
    lead_time: float = DEFAULT_LEAD_TIME  #: look-ahead of the desired pose at the commanded phase rate, s
    max_lead: float = 0.05  #: bound of the compensated lead s* - s (anti-windup), phase units (m)
    min_phase_rate: float = 0.01  #: floor of the commanded phase rate in the phase error (Eq. 24), m/s
    rotation_reference: float = 0.05  #: commanded |ω̂| below which its axis is trusted only in proportion, rad/s
    end_tolerance: float = 2e-3  #: the execution is done when s >= L - end_tolerance, phase units (m)
    #: > 0: at the end of the policy, press on along the final x axis until stalled (see :class:`PolicyExecutor`), m
    end_push: float = 0.0
    max_overrun: float = 0.01  #: with ``end_push``: done anyway after moving on this far past the end, m
    path_resolution: float = 1e-4  #: phase step of the tabulated policy path, m
    #: how the measured increment becomes a phase increment (step 1): ``"sum"`` (translation on x plus the
    #: rotation on the commanded axis) or ``"path"`` (least squares on the policy's own direction at the phase)
    projection: str = "sum"
    #: with ``projection="path"``: weight of the translation against the rotation in the least squares (1: equal)
    translation_weight: float = 1.0
    #: phases (m, increasing, inside the policy) where the execution waits for contact: the phase stops there and
    #: the tool presses on along x until stalled (``guard_push``), then the phase resumes from the guard (step 5)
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


# ------------------------------------------------------------------ scalar quaternion kernels (tuples of floats)
# qmul, qconj, qrot live in pitrepro.quaternion (shared with the simulator's per-step code)
def x_axis(q):
    """First column of ``R(q)``: the object frame's x axis."""
    w, x, y, z = q
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y))


def qexp(vx, vy, vz):
    """``exp(v)`` of Eq. 12 for a pure vector ``v``: the rotation by angle ``2|v|`` about ``v``."""
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 1.0 - n * n / 6.0 if n < 1e-8 else math.sin(n) / n
    return (math.cos(n), c * vx, c * vy, c * vz)


def rotation_vector(q):
    """``2 log(q)`` in the hemisphere ``w >= 0``: the rotation vector (angle × axis) of ``q``."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    c = 2.0 / max(w, 1e-300) if n < 1e-12 else 2.0 * math.atan2(n, w) / n
    return (c * x, c * y, c * z)


# ------------------------------------------------------------------ the same functions compiled, for the kernel
_x_axis = kernel(x_axis)
_qmul, _qconj, _qrot = Q.compiled_qmul, Q.compiled_qconj, Q.compiled_qrot
_rotation_vector = kernel(rotation_vector)

_qexp = kernel(qexp)


@kernel
def _compose_cells(advance, half):
    """Eqs. 1, 4, 9 cell by cell from the identity: ``advance (n,)`` along the x axis of the previous pose and the
    body-frame rotation ``exp(half[i])`` (``half (n, 3)``) per cell; returns the poses ``P (n+1, 3)``,
    ``Qs (n+1, 4)`` of the nodes (the quaternion renormalised after each cell)."""
    n = advance.shape[0]
    P = np.zeros((n + 1, 3))
    Qs = np.zeros((n + 1, 4))
    q = (1.0, 0.0, 0.0, 0.0)
    Qs[0, 0] = 1.0
    for i in range(n):
        ax, ay, az = _x_axis(q)  # along x of the previous pose
        a = advance[i]
        P[i + 1, 0] = P[i, 0] + a * ax
        P[i + 1, 1] = P[i, 1] + a * ay
        P[i + 1, 2] = P[i, 2] + a * az
        q = _qmul(q, _qexp(half[i, 0], half[i, 1], half[i, 2]))  # body-frame rotation
        norm = math.sqrt(square(q[0]) + square(q[1]) + square(q[2]) + square(q[3]))
        q = (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)
        Qs[i + 1, 0], Qs[i + 1, 1], Qs[i + 1, 2], Qs[i + 1, 3] = q
    return P, Qs


# the tabulated path (PolicyExecutor._table): one row per grid node, columns
_TP = 0  #: [0:3] position of the policy's path in its start frame, m
_TQ = 3  #: [3:7] its orientation (w, x, y, z)
_TV = 7  #: [7:11] the invariances (ν̂, ω̂x, ω̂y, ω̂z) of Eqs. 26-27 at the node

# the constants (PolicyExecutor._cfg), then the guards from _N_CFG on
_DT, _GAMMA, _LENGTH, _DS, _DELTA, _LEAD_TIME, _LAG_MAX, _MIN_RATE, _ROT_REF = range(9)
_END_TOL, _END_PUSH, _MAX_OVERRUN, _PATH, _WEIGHT, _GUARD_PUSH, _GUARD_OVERRUN = range(9, 16)
_N_CFG = 16

# the running state (PolicyExecutor._state), updated in place by _step
_S, _LAG, _PUSH, _OVERRUN, _GUARD, _GUARDING = range(6)  # phase, lag, press, overrun, next guard's index, 0/1
_P = 6  #: [6:9] the previous measured position
_Q = 9  #: [9:13] the previous measured orientation (normalised)
_OMEGA = 13  #: [13:16] ω̂ commanded at the previous step
_NU = 16  #: ν̂ commanded at the previous step (before any press)
_RATE = 17  #: the phase rate ν̂ + γ|ω̂| commanded at the previous step
_QD = 18  #: [18:22] the previous desired orientation (for its sign)
_N_STATE = 22


@kernel
def _grid_cell(length, ds, n_nodes, s):
    """Cell ``i`` and fraction ``f`` of phase ``s`` (clipped to ``[0, L]``) on the grid of spacing ``ds``."""
    if s != s:
        raise ValueError("phase is NaN")
    x = min(max(s, 0.0), length) / ds
    i = min(int(x), n_nodes - 2)
    return i, x - i


@kernel
def _invariances(table, length, ds, s):
    """``(ν̂(s), ω̂(s))`` of Eqs. 26-27, interpolated linearly on the grid (:meth:`PolicyExecutor.invariances`)."""
    i, f = _grid_cell(length, ds, table.shape[0], s)
    a, b = table[i], table[i + 1]
    v = _TV
    return (a[v] + f * (b[v] - a[v]),
            (a[v + 1] + f * (b[v + 1] - a[v + 1]), a[v + 2] + f * (b[v + 2] - a[v + 2]),
             a[v + 3] + f * (b[v + 3] - a[v + 3])))


@kernel
def _path_pose(table, length, ds, s):
    """Pose of the policy's path at ``s`` in the frame of phase 0, interpolated (:meth:`PolicyExecutor.path_pose`)."""
    i, f = _grid_cell(length, ds, table.shape[0], s)
    a, b = table[i], table[i + 1]
    t, u = _TP, _TQ
    p = (a[t] + f * (b[t] - a[t]), a[t + 1] + f * (b[t + 1] - a[t + 1]), a[t + 2] + f * (b[t + 2] - a[t + 2]))
    q = (a[u] + f * (b[u] - a[u]), a[u + 1] + f * (b[u + 1] - a[u + 1]), a[u + 2] + f * (b[u + 2] - a[u + 2]),
         a[u + 3] + f * (b[u + 3] - a[u + 3]))
    n = math.sqrt(square(q[0]) + square(q[1]) + square(q[2]) + square(q[3]))
    return p, (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@kernel
def _press(p_d, q_d, nu, push, overrun, ds_translation, dt, min_rate, lead_time, limit):
    """Press on along the desired x axis at the floor rate (at a guard, or at the end): the press grows up to
    ``limit`` while the measured motion along x is slower than the floor rate (an integral as Eq. 25), and the
    motion made meanwhile accumulates in ``overrun``. Returns the pushed ``(p_d, nu)`` and the new ``push``,
    ``overrun``."""
    push = min(max(push + (min_rate * dt - ds_translation), 0.0), limit)
    overrun += max(ds_translation, 0.0)
    extra = min_rate * lead_time + push
    ax = _x_axis(q_d)
    p_d = (p_d[0] + extra * ax[0], p_d[1] + extra * ax[1], p_d[2] + extra * ax[2])
    return p_d, max(nu, min_rate), push, overrun


@kernel
def _step(table, cfg, state, out, px, py, pz, qw, qx, qy, qz):
    """One period of :meth:`PolicyExecutor.step` from the checked measured pose ``p, q`` (q normalised).

    Updates ``state`` in place, writes the desired position, orientation and the commanded ω̂ into ``out[0:3]``,
    ``out[3:7]``, ``out[7:10]`` and returns ``(nu, s, s_star, e_s, lead, horizon, done)``.
    """
    dt, gamma, length, ds_grid = cfg[_DT], cfg[_GAMMA], cfg[_LENGTH], cfg[_DS]
    min_rate, lead_time = cfg[_MIN_RATE], cfg[_LEAD_TIME]
    p = (px, py, pz)
    q = (qw, qx, qy, qz)
    p_prev = (state[_P], state[_P + 1], state[_P + 2])
    q_prev = (state[_Q], state[_Q + 1], state[_Q + 2], state[_Q + 3])
    # -- step 1, Eq. 23: measured phase by projection on the object frame of the previous measured pose
    a = _x_axis(q_prev)
    ds_translation = (p[0] - p_prev[0]) * a[0] + (p[1] - p_prev[1]) * a[1] + (p[2] - p_prev[2]) * a[2]
    rot = _rotation_vector(_qmul(_qconj(q_prev), q))  # ω_m Δt, body frame of pose k-1 (sign of q irrelevant)
    wx, wy, wz = state[_OMEGA], state[_OMEGA + 1], state[_OMEGA + 2]
    w_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    rate_prev = state[_RATE]
    if cfg[_PATH] != 0.0 and rate_prev > RATE_FLOOR:
        # least squares on the policy's direction u = (ν̂ a, γ ω̂) / ṡ in (translation, γ rotation) space:
        # exact for a motion along the path, and each part weighted by its share of the phase there
        alpha, beta = state[_NU] / rate_prev, gamma * w_norm / rate_prev
        ds_rotation = gamma * gamma * (rot[0] * wx + rot[1] * wy + rot[2] * wz) / rate_prev
        wt = cfg[_WEIGHT]
        ds = (wt * alpha * ds_translation + ds_rotation) / (wt * alpha * alpha + beta * beta)
    else:
        w_scale = max(w_norm, cfg[_ROT_REF])
        ds_rotation = gamma * (rot[0] * wx + rot[1] * wy + rot[2] * wz) / w_scale
        ds = ds_translation + ds_rotation
    k = int(state[_GUARD])
    guard = cfg[_N_CFG + k] if k < cfg.shape[0] - _N_CFG else length
    s = min(max(state[_S] + ds, 0.0), guard)
    # -- step 2, Eq. 24: signed phase-rate error (commanded at k-1 vs measured over k-1..k)
    e_s = max(rate_prev, min_rate) - ds / dt
    # -- Eq. 25: integrate (anti-windup to [0, max_lead / δ]) and compensate
    lag = min(max(state[_LAG] + e_s * dt, 0.0), cfg[_LAG_MAX])
    s_star = min(s + cfg[_DELTA] * lag, guard)
    # -- step 3, Eqs. 26-27: invariances at the compensated phase
    nu, omega = _invariances(table, length, ds_grid, s_star)
    ox, oy, oz = omega
    rate = nu + gamma * math.sqrt(ox * ox + oy * oy + oz * oz)
    nu_policy = nu
    # -- how far ahead: the commanded rate times lead_time plus the compensated lag, not past the end
    lead = min(max(rate, 0.0) * lead_time + (s_star - s), guard - s)
    h = lead / rate if rate > RATE_FLOOR else 0.0
    # -- Eqs. 1, 4, 9: compose the policy's increments over [s, s + lead] onto the measured pose
    p_a, q_a = _path_pose(table, length, ds_grid, s)
    p_b, q_b = _path_pose(table, length, ds_grid, s + lead)
    q_a_inv = _qconj(q_a)
    d = _qrot(q_a_inv, (p_b[0] - p_a[0], p_b[1] - p_a[1], p_b[2] - p_a[2]))  # in the frame at phase s
    d = _qrot(q, d)  # ... placed on the measured pose
    p_d = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
    q_d = _qmul(q, _qmul(q_a_inv, q_b))
    # keep the desired quaternion continuous in sign (the measured one may flip)
    if (q_d[0] * state[_QD] + q_d[1] * state[_QD + 1] + q_d[2] * state[_QD + 2] + q_d[3] * state[_QD + 3]
            < 0.0):
        q_d = (-q_d[0], -q_d[1], -q_d[2], -q_d[3])
    push, overrun, guarding = state[_PUSH], state[_OVERRUN], state[_GUARDING]
    done = guard == length and s >= length - cfg[_END_TOL]
    if guard < length:
        done = False
        if s_star >= guard - GUARD_TOLERANCE:
            # step 5, a guard: hold the phase and press on along x at the floor rate, the press growing while
            # the tool moves slower (as at the end); once stalled at the full press (the contact the
            # demonstration paused at) or moved on guard_overrun, the phase resumes from the guard
            guarding = 1.0
            p_d, nu, push, overrun = _press(p_d, q_d, nu, push, overrun, ds_translation, dt, min_rate, lead_time,
                                            cfg[_GUARD_PUSH])
            if push >= cfg[_GUARD_PUSH] or overrun >= cfg[_GUARD_OVERRUN]:
                s, lag, push, overrun, guarding = guard, 0.0, 0.0, 0.0, 0.0
                k += 1
        else:
            guarding = 0.0
            push = overrun = 0.0
    elif cfg[_END_PUSH] > 0.0:
        if done:
            # at the end of the policy: press on along the final x axis at the floor rate, the press growing
            # while the measured motion along x is slower (an integral as Eq. 25); done once it is stalled
            # with the full press (an end stop, the seated thread) or has moved on max_overrun
            p_d, nu, push, overrun = _press(p_d, q_d, nu, push, overrun, ds_translation, dt, min_rate, lead_time,
                                            cfg[_END_PUSH])
            done = push >= cfg[_END_PUSH] or overrun >= cfg[_MAX_OVERRUN]
        else:
            push = overrun = 0.0
    # -- bookkeeping for the next step
    state[_S], state[_LAG], state[_PUSH], state[_OVERRUN] = s, lag, push, overrun
    state[_GUARD], state[_GUARDING] = k, guarding
    for j in range(3):
        state[_P + j] = p[j]
        state[_OMEGA + j] = omega[j]
        out[j] = p_d[j]
        out[7 + j] = omega[j]
    for j in range(4):
        state[_Q + j] = q[j]
        state[_QD + j] = q_d[j]
        out[3 + j] = q_d[j]
    state[_NU] = nu_policy
    state[_RATE] = rate
    return nu, s, s_star, e_s, lead, h, done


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


def _state_entry(index: int, kind, doc: str) -> property:
    """A read-only attribute of :class:`PolicyExecutor`: entry ``index`` of its running state, as ``kind``."""
    return property(lambda self: kind(self._state[index]), doc=doc)


class PolicyExecutor:
    """Execute an invariant policy online from measured poses (Sec. II-B).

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

    Examples
    --------
    >>> executor = PolicyExecutor(policy, dt=1e-3)            # doctest: +SKIP
    >>> executor.reset(p0, q0)                                 # doctest: +SKIP
    >>> command = executor.step(p_measured, q_measured)        # doctest: +SKIP
    >>> robot.command_pose(command.p_d, command.q_d)           # doctest: +SKIP
    """

    def __init__(self, policy, dt: float, gamma: float | None = None, delta: float | None = None,
                 params: ExecutorParams = ExecutorParams()):
        if not (np.isscalar(dt) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if delta is not None:
            if not (np.isscalar(delta) and math.isfinite(delta) and delta >= 0):
                raise ValueError(f"delta must be a finite number >= 0, got {delta!r}")
            params = ExecutorParams(**{**params.__dict__, "delta": float(delta)})
        gamma = policy.gamma if gamma is None else gamma
        if not (np.isscalar(gamma) and math.isfinite(gamma) and gamma >= 0):
            raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
        self.policy = policy
        self.dt = float(dt)
        self.gamma = float(gamma)
        self.params = params
        self.length = float(policy.length)
        if params.guards and params.guards[-1] >= self.length - params.end_tolerance:
            raise ValueError(f"guards must lie inside the policy (below {self.length - params.end_tolerance:.4g} m),"
                             f" got {params.guards}")
        self._guards = list(params.guards)
        self._lag_max = params.max_lead / params.delta if params.delta > 0 else 0.0
        self._build_path(params.path_resolution)
        # the kernel's constants (indices _DT... of the module), then the guards
        constants = {_DT: self.dt, _GAMMA: self.gamma, _LENGTH: self.length, _DS: self._ds, _DELTA: params.delta,
                     _LEAD_TIME: params.lead_time, _LAG_MAX: self._lag_max, _MIN_RATE: params.min_phase_rate,
                     _ROT_REF: params.rotation_reference, _END_TOL: params.end_tolerance, _END_PUSH: params.end_push,
                     _MAX_OVERRUN: params.max_overrun, _PATH: float(params.projection == "path"),
                     _WEIGHT: params.translation_weight, _GUARD_PUSH: params.guard_push,
                     _GUARD_OVERRUN: params.guard_overrun}
        cfg = np.zeros(_N_CFG + len(self._guards))
        for index, value in constants.items():
            cfg[index] = value
        cfg[_N_CFG:] = self._guards
        self._cfg = cfg
        self._state = np.zeros(_N_STATE)  # the running state (indices _S... of the module), set by reset()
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
        # one row per node for the kernels: position, orientation, invariances (columns _TP, _TQ, _TV)
        self._table = np.ascontiguousarray(np.hstack([P, Qs, nodes]), dtype=np.float64)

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
    s = _state_entry(_S, float, "The measured phase (Eq. 23), m.")
    lag = _state_entry(_LAG, float, "The integral of the phase error (Eq. 25), phase units.")
    push = _state_entry(_PUSH, float, "The press past the end of the policy or at a guard (``end_push``, "
                                      "``guard_push``), m.")
    overrun = _state_entry(_OVERRUN, float, "How far the measured pose moved on along x while pressing, m.")
    guarding = _state_entry(_GUARDING, bool, "Pressing at a guard.")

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
        state = self._state
        state[_S] = s
        state[_LAG] = 0.0  # integral of the phase error (Eq. 25), phase units
        state[_PUSH] = 0.0  # the press past the end of the policy (end_push), m
        state[_OVERRUN] = 0.0  # how far the measured pose moved on along x while pressing, m
        state[_GUARD] = guard
        state[_GUARDING] = 0.0  # pressing at a guard
        state[_P:_P + 3] = p
        state[_Q:_Q + 4] = q
        state[_OMEGA:_OMEGA + 3] = omega
        state[_NU] = nu
        state[_RATE] = nu + self.gamma * math.sqrt(omega[0] ** 2 + omega[1] ** 2 + omega[2] ** 2)
        state[_QD:_QD + 4] = q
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
