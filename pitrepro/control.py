"""Adaptive impedance controller (AIC) of Sec. III, Eqs. 28-36: numba kernels (:mod:`pitrepro._jit`) for the per-step
arithmetic (BLAS through numba for the products with the Jacobian) and for the refresh of the task inertia
(written-out Cholesky factorisations, :mod:`pitrepro._linalg`).

The controller sees the robot only through :class:`pitrepro.robot.RobotState` and returns joint torques; it never
imports pybullet, so the same code runs on the PyBullet FR3, on the small analytic plants of the tests and, in
principle, on a real robot.

Frames and conventions
----------------------
- The *object frame* ``R_o`` of the paper is the TCP frame of the state (``state.quaternion``); its x axis
  ``a = R_o e_x`` is the commanded tangent (Sec. II, Fig. 2).  Quaternions are ``(w, x, y, z)``.
- All impedance computations are done in the object frame and the resulting wrench is rotated to the world
  frame once: with ``T = blockdiag(R_o, R_o)``

  .. math:: \\mathbf{F} = \\mathbf{T}\\,(\\mathbf{K}\\,\\mathbf{T}^T\\mathbf{e} - \\mathbf{D}\\,\\mathbf{T}^T
     \\dot{\\mathbf{x}}) + \\mathbf{F}_a ,

  which for the position part is exactly Eq. 29, ``f_c = -R_o D_p R_oᵀ ṗ + R_o K_p R_oᵀ e_p``.
- Orientation error.  ``e_q = 2 log(q̄ * q_d)`` (Eq. 30) is the rotation vector of ``q_d`` relative to ``q``
  **expressed in the object (body) frame**, not in the world frame.  The printed Eq. 30 applies
  ``R_o K_o R_oᵀ`` to it, i.e. treats it as a world-frame vector, which mixes frames; here it is used directly as
  the object-frame error, ``m_c = R_o (K_o e_q - D_o R_oᵀ ω)``, the frame-consistent form.
- Commanded rotation.  Eq. 32 writes ``ω_o = R_o ω``.  If ``ω`` is a world-frame angular velocity the object-frame
  components are ``ω_o = R_oᵀ ω``; if it is already a body-frame velocity (as produced by the policy executor of
  this package) ``ω_o = ω``.  :meth:`AdaptiveImpedanceController.torques` takes ``omega`` in the body frame by
  default and applies ``R_oᵀ`` when ``omega_frame="world"``.
- The wrist sensor (``state.wrench``) reports the wrench the environment (and the tool's weight) exerts on the
  tool, in the tool frame.  The paper's ``f, m`` of Eqs. 34-35 are read as the wrench the *tool exerts on the
  environment*, ``f = -(wrench - tool weight)``, so that ``f_a = K_f R_o (f_d - f)`` with ``f_d = 0`` yields to
  contact forces (the remote-centre-of-compliance behaviour the paper describes) and ``f_d`` is the force the
  tool should apply to the environment.

Simplifications against the paper
---------------------------------
- Eq. 28 was designed for flexible joints [15]: ``ρ_c = B B_Θ⁻¹ u + (I - B B_Θ⁻¹) ρ`` shapes the motor inertia
  ``B`` to ``B_Θ`` using the measured joint torques ``ρ``.  A rigid-joint robot (PyBullet, or the FR3 torque
  interface, which hides motor dynamics) has no separate motor coordinate; with ``B_Θ = B`` the law reduces to
  ``ρ_c = u = Jᵀ([f_c; m_c] + [f_a; m_a]) + g(θ) + N(θ) θ̇_0``, which is what is implemented.  Coriolis and
  centrifugal terms are not compensated (the paper does not list them in ``u`` either); at assembly speeds they
  are small against the damping.
- Null space (Eq. 28): ``N = I - J⁺J`` with ``θ̇_0 = -K_n θ̇`` (energy dissipation, [18]).  ``J⁺`` is the damped
  least-squares pseudo-inverse ``Jᵀ(JJᵀ + λ²I)⁻¹``, the 6x6 inverse refreshed with the task inertia every
  ``inertia_update_period`` steps (no SVD); for ``λ → 0``
  and full-rank ``J`` it is the Moore-Penrose inverse of the paper.  Because ``I - J⁺J`` is symmetric it is also
  the torque-level projector ``I - Jᵀ J⁺ᵀ``.
- Critical damping: per object-frame axis ``d_i = max(2 ζ sqrt(k_i λ_i), d_min,i)`` where ``λ_i`` is the i-th
  diagonal element of the object-frame task inertia ``Tᵀ Λ T``, ``Λ = (J M⁻¹ Jᵀ)⁻¹``, when the state has a mass
  matrix ``M``, and the parameter ``nominal_inertia`` otherwise.  Using the diagonal ignores the coupling
  between axes (the damping is diagonal in the object frame, as in the paper); ``Λ`` and that diagonal are
  recomputed every ``inertia_update_period`` steps, the only steps that read ``state.mass_matrix`` (whether the
  state has one is decided then too; a NaN in it is reported then).
- Damping floor: where the variable stiffness vanishes (every axis but the commanded ones, Eqs. 31-33) the
  critical-damping formula gives zero damping; ``d_min`` keeps those axes dissipative.  A zero-stiffness axis is
  then a pure damper: it yields to a constant external force ``F`` with velocity ``F / d_min`` and never pulls
  back (no restoring force).
- Dithering (Eq. 36): ``f_a = R_o e_x κ |e_p| (sin(kπ/4) + 1)``, with ``k`` the step counter of the controller
  (a 125 Hz oscillation at 1 kHz).  The printed law always pushes along ``+x``; here the sign follows the
  commanded motion ``sign(ν)`` (no dither when ``ν = 0``).  ``|e_p|`` is the norm of the position error as printed
  (``dither_error="norm"``) or its tangential component ``|a · e_p|`` (``dither_error="tangential"``), which
  ignores the lateral error that the compliant axes are meant to accumulate.
- Limits: the torque is first limited in rate (``torque_rate_limit`` Nm/s against the previous command) and then
  saturated to ``torque_limits``, so both always hold.  After :meth:`~AdaptiveImpedanceController.reset` the
  previous command is taken to be the gravity torque (the robot is assumed to be held against gravity when the
  controller takes over, as the FR3 is by its own controller).
"""

from dataclasses import dataclass, field, fields
import math

import numpy as np

from pitrepro._jit import kernel
from pitrepro._linalg import cholesky as _cholesky
from pitrepro._linalg import cholesky_solve as _cholesky_solve
from pitrepro._linalg import damped_gram
from pitrepro.robot import RobotState


def _vector(value, n, name, nonnegative=True):
    array = np.array(value, dtype=float).reshape(-1)
    if array.size == 1:
        array = np.full(n, float(array[0]))
    if array.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf: {array}")
    if nonnegative and np.any(array < 0):
        raise ValueError(f"{name} must be non-negative, got {array}")
    return array


def _scalar(value, name, positive=False):
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be a finite {'positive' if positive else 'non-negative'} number, got {value}")
    return value


@dataclass
class AICParameters:
    """Gains and limits of the adaptive impedance controller (units SI, object-frame axes x, y, z).

    Attributes
    ----------
    k_ps : float
        Translational stiffness per unit commanded speed, N·s/m² (Eq. 31: ``K_p,xx = k_ps |ν|``).
    k_os : float
        Rotational stiffness per unit commanded angular speed, N·m·s/rad² (Eq. 33: ``K_o,ii = k_os |ω_o,i|``).
        The default was chosen on the FR3 threading the ring along the bent demo rod
        (:mod:`pitrepro.experiments.wire`): much stiffer, the turning ring fights the rod on the bend and wedges;
        much softer, it turns too little and hits the rod (``tests/test_wire.py``).
    k_p_max : array (3,)
        Upper bounds of the translational stiffness, N/m (Sec. III: "limited by an upper bound").  In the
        constant-stiffness mode these are the (full diagonal) stiffness.
    k_o_max : array (3,)
        Upper bounds of the rotational stiffness, N·m/rad; constant-mode rotational stiffness.
    variable_stiffness : bool
        True: Eqs. 31-33.  False: constant diagonal stiffness ``k_p_max``, ``k_o_max`` (the comparison baseline).
    damping_ratio : float
        ``ζ`` of the per-axis critical damping ``d = 2 ζ sqrt(k λ)``.
    d_p_min, d_o_min : array (3,)
        Damping floors, N·s/m and N·m·s/rad, used where the stiffness (nearly) vanishes.  With the tangent
        stiff and every rotation compliant, the arm's task inertia couples the tangential force into a small
        torque that turns the hand, and moves the compliant lateral axes; the floors keep both small (notebook 03
        compares a ten times lower ``d_o_min``; ``tests/test_control.py`` the lateral drift of a step along x).
        A floor ``d`` makes a zero-stiffness axis yield to a push ``F`` at ``F / d``.
    nominal_inertia : array (6,)
        Apparent task-space inertia (kg, kg·m²) per object-frame axis, used when the state has no mass matrix.
    k_f, k_m : array (3,)
        Force / torque feedback gains of Eqs. 34-35 (dimensionless, applied per object-frame axis).
    f_d, m_d : array (3,)
        Desired force / torque the tool exerts on the environment, in the object frame (Eqs. 34-35).
    dither : bool
        Superimpose the tangential dithering force of Eq. 36.
    kappa : float
        Dither amplitude per metre of error, N/m (``κ`` of Eq. 36).
    dither_error : {"norm", "tangential"}
        Which error sets the dither amplitude: ``|e_p|`` as printed, or ``|a · e_p|``.
    velocity_feedforward : bool
        Damp the velocity error relative to the commanded motion, ``D (ẋ_d - ẋ)`` with ``ẋ_d = (ν e_x, ω_o)`` in
        the object frame, instead of ``-D ẋ`` (Eqs. 29-30 as printed).  As printed, the damping resists the
        commanded motion itself: the robot lags a commanded rotation by ``d_o / k_o`` of it per unit of look-ahead
        and, since the incremental policy composes the next pose on the measured one, never recovers the lag.
    inertia_update_period : int
        The task inertia ``Λ = (J M⁻¹ Jᵀ)⁻¹`` used for the damping and its object-frame diagonal are recomputed
        every this many steps (the configuration hardly changes in a few ms); the mass matrix of the state is
        read only on those steps.
    k_n : float or array (n,)
        Null-space damping gain, N·m·s/rad (``θ̇_0 = -K_n θ̇``).
    jacobian_damping : float
        ``λ`` of the damped least-squares pseudo-inverse in the null-space projector.
    torque_rate_limit : float
        Maximum change of the commanded torque, N·m/s (FR3: 1000).
    tool_mass : float
        Mass of the tool below the wrist sensor, kg; its weight is removed from the sensor reading.
    tool_com : array (3,)
        Centre of mass of that tool in the tool frame, m.
    gravity : array (3,)
        Gravity in the world frame, m/s².
    """

    k_ps: float = 1.0e5
    k_os: float = 50.0
    k_p_max: np.ndarray = field(default_factory=lambda: np.array([2000.0, 2000.0, 2000.0]))
    k_o_max: np.ndarray = field(default_factory=lambda: np.array([60.0, 60.0, 60.0]))
    variable_stiffness: bool = True
    damping_ratio: float = 1.0
    d_p_min: np.ndarray = field(default_factory=lambda: np.array([50.0, 50.0, 50.0]))
    d_o_min: np.ndarray = field(default_factory=lambda: np.array([5.0, 5.0, 5.0]))
    nominal_inertia: np.ndarray = field(default_factory=lambda: np.array([3.0, 3.0, 3.0, 0.05, 0.05, 0.05]))
    k_f: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    f_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    m_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dither: bool = False
    kappa: float = 0.0
    dither_error: str = "norm"
    velocity_feedforward: bool = False
    inertia_update_period: int = 5
    k_n: float | np.ndarray = 1.0
    jacobian_damping: float = 1.0e-2
    torque_rate_limit: float = 1000.0
    tool_mass: float = 0.0
    tool_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))

    def __post_init__(self):
        self.k_ps = _scalar(self.k_ps, "k_ps")
        self.k_os = _scalar(self.k_os, "k_os")
        self.k_p_max = _vector(self.k_p_max, 3, "k_p_max")
        self.k_o_max = _vector(self.k_o_max, 3, "k_o_max")
        self.damping_ratio = _scalar(self.damping_ratio, "damping_ratio")
        self.d_p_min = _vector(self.d_p_min, 3, "d_p_min")
        self.d_o_min = _vector(self.d_o_min, 3, "d_o_min")
        self.nominal_inertia = _vector(self.nominal_inertia, 6, "nominal_inertia")
        if np.any(self.nominal_inertia == 0):
            raise ValueError(f"nominal_inertia must be positive, got {self.nominal_inertia}")
        self.k_f = _vector(self.k_f, 3, "k_f")
        self.k_m = _vector(self.k_m, 3, "k_m")
        self.f_d = _vector(self.f_d, 3, "f_d", nonnegative=False)
        self.m_d = _vector(self.m_d, 3, "m_d", nonnegative=False)
        self.kappa = _scalar(self.kappa, "kappa")
        if self.dither_error not in ("norm", "tangential"):
            raise ValueError(f"dither_error must be 'norm' or 'tangential', got {self.dither_error!r}")
        if int(self.inertia_update_period) != self.inertia_update_period or self.inertia_update_period < 1:
            raise ValueError(f"inertia_update_period must be a positive integer, got {self.inertia_update_period}")
        self.inertia_update_period = int(self.inertia_update_period)
        k_n = np.array(self.k_n, dtype=float)
        if not np.all(np.isfinite(k_n)) or np.any(k_n < 0):
            raise ValueError(f"k_n must be finite and non-negative, got {self.k_n}")
        self.k_n = k_n if k_n.ndim else float(k_n)
        self.jacobian_damping = _scalar(self.jacobian_damping, "jacobian_damping")
        self.torque_rate_limit = _scalar(self.torque_rate_limit, "torque_rate_limit", positive=True)
        self.tool_mass = _scalar(self.tool_mass, "tool_mass")
        self.tool_com = _vector(self.tool_com, 3, "tool_com", nonnegative=False)
        self.gravity = _vector(self.gravity, 3, "gravity", nonnegative=False)
        self.variable_stiffness = bool(self.variable_stiffness)
        self.velocity_feedforward = bool(self.velocity_feedforward)
        self.dither = bool(self.dither)

    def replace(self, **changes) -> "AICParameters":
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise ValueError(f"unknown AIC parameter(s) {sorted(unknown)}")
        values.update(changes)
        return AICParameters(**values)


# ---------------------------------------------------------------------------------------------------- kernels
# The per-step arithmetic of AdaptiveImpedanceController.torques, compiled (pitrepro._jit).  Every operation is
# the one of the scalar Python it replaces, in the same order, so the results are the same bits.  A plain step is
# one call of _torque_step; its products with the Jacobian and the 6x6 inverse are numba's np.dot, which calls
# BLAS (dgemv, through scipy) like numpy's dot does (tests/test_control.py checks the two agree bit for bit).  The
# refresh of the task inertia and of that inverse (every inertia_update_period steps) is one call of _refresh.

# the record of one step (one float64 array, the storage of AICLog): offsets of its parts
_REC_ROTATION = 0  # R_o, 9, row-major
_REC_STIFFNESS = 9  # the following six are 6 each, object frame
_REC_DAMPING = 15
_REC_INERTIA = 21
_REC_ERROR = 27
_REC_WRENCH_IMPEDANCE = 33
_REC_WRENCH_FEEDBACK = 39
_REC_CONTACT = 45
_REC_DITHER = 51
_REC_SATURATED = 52  # 1.0 or 0.0
_REC_RATE_LIMITED = 53
_REC_TAU_DESIRED = 54  # n, then tau, n
_REC_SIZE = 54  # + 2 n

# the controller's constants (one float64 array built from AICParameters): offsets of its parts; the switches are
# 1.0 or 0.0 (one array argument is cheaper to hand to a kernel than six booleans)
_P_K_PS = 0
_P_K_OS = 1
_P_K_MAX = 2  # 6: k_p_max, k_o_max
_P_D_MIN = 8  # 6: d_p_min, d_o_min
_P_K_FF = 14  # 6: k_f, k_m
_P_W_D = 20  # 6: f_d, m_d
_P_TWO_ZETA = 26
_P_TOOL_WEIGHT = 27  # 3, world frame
_P_TOOL_COM = 30  # 3, tool frame
_P_KAPPA = 33
_P_VARIABLE_STIFFNESS = 34  # switches: Eqs. 31-33 (else the constant k_max)
_P_VELOCITY_FEEDFORWARD = 35  # damp the error to the commanded twist
_P_TOOL = 36  # remove the tool's weight from the sensor wrench (tool_mass > 0)
_P_FEEDBACK = 37  # Eqs. 34-35 (a non-zero k_f or k_m)
_P_DITHER = 38  # Eq. 36 (dither on and κ > 0)
_P_DITHER_TANGENTIAL = 39  # dither amplitude from |a · e_p| (else |e_p|)
_P_SIZE = 40
# the controller's working array: the constants above, then the object-frame task inertia (6), the torque limits (n)
# and the previous command (n, the rate limit's reference)
_W_INERTIA = _P_SIZE
_W_LIMITS = _P_SIZE + 6


@kernel
def _min(a, b):
    """Python's ``min(a, b)`` (the first unless the second is smaller: the same for NaN and signed zeros)."""
    return b if b < a else a


@kernel
def _max(a, b):
    """Python's ``max(a, b)``."""
    return b if b > a else a


@kernel
def _object_frame(quaternion, rotation):
    """``R_o`` from the TCP quaternion ``(w, x, y, z)`` into ``rotation`` (9, row-major)."""
    w, x, y, z = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    rotation[0] = 1 - 2 * (y * y + z * z)
    rotation[1] = 2 * (x * y - w * z)
    rotation[2] = 2 * (x * z + w * y)
    rotation[3] = 2 * (x * y + w * z)
    rotation[4] = 1 - 2 * (x * x + z * z)
    rotation[5] = 2 * (y * z - w * x)
    rotation[6] = 2 * (x * z - w * y)
    rotation[7] = 2 * (y * z + w * x)
    rotation[8] = 1 - 2 * (x * x + y * y)


@kernel
def _refresh(M, J, quaternion, lambda2, inertia_out, a_inv_out) -> int:
    """The steps that refresh every ``inertia_update_period`` periods, in one compiled call (Cholesky
    factorisations of small symmetric positive definite matrices, written out: no LAPACK call):

    1. ``X = M⁻¹ Jᵀ``, the task-space inertia ``Λ = (J X)⁻¹`` (Sec. III's critical damping) and its object-frame
       diagonal ``max(diag(R_oᵀ Λ_pp R_o), 0)``, ``max(diag(R_oᵀ Λ_oo R_o), 0)`` into ``inertia_out (6,)``, with
       ``R_o`` the TCP ``quaternion``'s rotation (skipped without ``M``: an empty array);
    2. the damped least-squares inverse ``(J Jᵀ + λ² I)⁻¹`` of Eq. 28's null space into ``a_inv_out (6, 6)``.

    Returns 0, or 1 if ``M`` or ``J M⁻¹ Jᵀ`` is not positive definite (or not finite), 2 if ``J Jᵀ + λ² I`` is
    not; ``inertia_out`` is written only on success.
    """
    m = J.shape[1]
    inertia = np.empty(6)
    A = np.empty((6, 6))
    L6 = np.empty((6, 6))
    I6 = np.zeros((6, 6))
    for i in range(6):
        I6[i, i] = 1.0
    if M.shape[0] > 0:
        for i in range(m):
            for j in range(m):
                if not math.isfinite(M[i, j]):
                    return 1
        Lm = np.empty((m, m))
        if not _cholesky(M, Lm):
            return 1
        X = np.empty((m, 6))
        _cholesky_solve(Lm, J.T.copy(), X)  # X = M⁻¹ Jᵀ
        for i in range(6):
            for j in range(6):
                v = 0.0
                for k in range(m):
                    v += J[i, k] * X[k, j]
                A[i, j] = v
        if not _cholesky(A, L6):
            return 1
        Lam = np.empty((6, 6))
        _cholesky_solve(L6, I6, Lam)  # Λ = (J M⁻¹ Jᵀ)⁻¹
        R = np.empty(9)
        _object_frame(quaternion, R)
        for j in range(3):  # (R_oᵀ Λ_pp R_o)_jj and (R_oᵀ Λ_oo R_o)_jj
            vp = 0.0
            vo = 0.0
            for a in range(3):
                for b in range(3):
                    vp += R[3 * a + j] * Lam[a, b] * R[3 * b + j]
                    vo += R[3 * a + j] * Lam[3 + a, 3 + b] * R[3 * b + j]
            inertia[j] = _max(vp, 0.0)
            inertia[3 + j] = _max(vo, 0.0)
    damped_gram(J, lambda2, A)
    if not _cholesky(A, L6):
        return 2
    _cholesky_solve(L6, I6, a_inv_out)
    if M.shape[0] > 0:
        inertia_out[:] = inertia
    return 0


@kernel
def _stiffness(nu, ox, oy, oz, gains, k):
    """Eqs. 31-33 into ``k (6,)``: the diagonal object-frame stiffness for the commanded ``ν`` and ``ω_o``, bounded
    by ``k_max``; in the constant mode ``k_max`` itself."""
    if gains[_P_VARIABLE_STIFFNESS] != 0.0:
        k_ps, k_os = gains[_P_K_PS], gains[_P_K_OS]
        k[0] = _min(k_ps * abs(nu), gains[_P_K_MAX])  # Eq. 31: stiff only along the commanded tangent, ∝ speed
        k[1] = 0.0  # Eq. 31: compliant laterally
        k[2] = 0.0
        k[3] = _min(k_os * abs(ox), gains[_P_K_MAX + 3])  # Eq. 33: stiff only about the commanded axes (Eq. 32)
        k[4] = _min(k_os * abs(oy), gains[_P_K_MAX + 4])
        k[5] = _min(k_os * abs(oz), gains[_P_K_MAX + 5])
    else:
        k[:] = gains[_P_K_MAX:_P_K_MAX + 6]


@kernel
def _object_frame_wrench(quaternion, position, linear_velocity, angular_velocity, wrench, p_d, q_d, nu, omega,
                         omega_world, s, inertia, gains, step, record, wrench_s):
    """Eqs. 29-36 of step ``step``: object-frame quantities into ``record`` (``_REC_*``), the wrench to ``wrench_s``.

    ``gains`` holds the constants and switches (``_P_*``), ``inertia`` the object-frame task inertia.

    ``wrench_s`` receives ``T wrench_o + s``: the commanded wrench rotated to the world frame plus the null-space
    term ``s = (J Jᵀ + λ² I)⁻¹ J y_n`` (computed by the caller), ready for ``Jᵀ``.
    """
    # object frame R_o from the TCP quaternion (w, x, y, z)
    _object_frame(quaternion, record[_REC_ROTATION:_REC_ROTATION + 9])
    r00, r01, r02 = record[0], record[1], record[2]
    r10, r11, r12 = record[3], record[4], record[5]
    r20, r21, r22 = record[6], record[7], record[8]

    # orientation error e_q = 2 log(q̄ * q_d), a rotation vector in the object (body) frame (Eq. 30)
    w, x, y, z = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    dw, dx, dy, dz = q_d[0], q_d[1], q_d[2], q_d[3]
    ew = w * dw + x * dx + y * dy + z * dz
    ex = w * dx - x * dw - y * dz + z * dy
    ey = w * dy + x * dz - y * dw - z * dx
    ez = w * dz - x * dy + y * dx - z * dw
    if ew < 0.0:  # q and -q are the same rotation: take the short way
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    norm_u = math.sqrt(ex * ex + ey * ey + ez * ez)
    scale = 2.0 * math.atan2(norm_u, ew) / norm_u if norm_u > 1e-12 else 2.0 / _max(ew, 1e-300)

    # position error e_p = p_d - p (world frame); errors and twist in the object frame:
    # e = [R_oᵀ e_p, e_q], xdot_o = [R_oᵀ ṗ; R_oᵀ ω]
    epx, epy, epz = p_d[0] - position[0], p_d[1] - position[1], p_d[2] - position[2]
    error = record[_REC_ERROR:_REC_ERROR + 6]
    error[0] = r00 * epx + r10 * epy + r20 * epz
    error[1] = r01 * epx + r11 * epy + r21 * epz
    error[2] = r02 * epx + r12 * epy + r22 * epz
    error[3] = scale * ex
    error[4] = scale * ey
    error[5] = scale * ez
    vx, vy, vz = linear_velocity[0], linear_velocity[1], linear_velocity[2]
    wx, wy, wz = angular_velocity[0], angular_velocity[1], angular_velocity[2]
    t0, t1, t2 = r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r02 * vx + r12 * vy + r22 * vz
    t3, t4, t5 = r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz, r02 * wx + r12 * wy + r22 * wz

    # Eqs. 31-33: variable stiffness (omega_o = omega in the body frame, R_oᵀ omega for a world-frame omega)
    ox, oy, oz = omega[0], omega[1], omega[2]
    if omega_world:
        ox, oy, oz = (r00 * ox + r10 * oy + r20 * oz, r01 * ox + r11 * oy + r21 * oz,
                      r02 * ox + r12 * oy + r22 * oz)
    k = record[_REC_STIFFNESS:_REC_STIFFNESS + 6]
    _stiffness(nu, ox, oy, oz, gains, k)
    if gains[_P_VELOCITY_FEEDFORWARD] != 0.0:  # damp the error to the commanded twist (ν e_x, ω_o)
        t0, t3, t4, t5 = t0 - nu, t3 - ox, t4 - oy, t5 - oz

    # critical damping with a floor where the stiffness vanishes (inertia: diag(Tᵀ Λ T) or the nominal one);
    # Eqs. 29-30 in the object frame: K e - D xdot_o
    record[_REC_INERTIA:_REC_INERTIA + 6] = inertia
    two_zeta = gains[_P_TWO_ZETA]
    damping = record[_REC_DAMPING:_REC_DAMPING + 6]
    for i in range(6):
        damping[i] = _max(two_zeta * math.sqrt(k[i] * inertia[i]), gains[_P_D_MIN + i])
    wrench_imp = record[_REC_WRENCH_IMPEDANCE:_REC_WRENCH_IMPEDANCE + 6]
    wrench_imp[0] = k[0] * error[0] - damping[0] * t0
    wrench_imp[1] = k[1] * error[1] - damping[1] * t1
    wrench_imp[2] = k[2] * error[2] - damping[2] * t2
    wrench_imp[3] = k[3] * error[3] - damping[3] * t3
    wrench_imp[4] = k[4] * error[4] - damping[4] * t4
    wrench_imp[5] = k[5] * error[5] - damping[5] * t5

    # Eqs. 34-35: force feedback on the contact wrench (sensor minus tool weight, tool frame)
    contact = record[_REC_CONTACT:_REC_CONTACT + 6]
    contact[:] = wrench
    if gains[_P_TOOL] != 0.0:
        gx, gy, gz = gains[_P_TOOL_WEIGHT], gains[_P_TOOL_WEIGHT + 1], gains[_P_TOOL_WEIGHT + 2]
        fx = r00 * gx + r10 * gy + r20 * gz
        fy = r01 * gx + r11 * gy + r21 * gz
        fz = r02 * gx + r12 * gy + r22 * gz
        cx, cy, cz = gains[_P_TOOL_COM], gains[_P_TOOL_COM + 1], gains[_P_TOOL_COM + 2]
        contact[0] = wrench[0] - fx
        contact[1] = wrench[1] - fy
        contact[2] = wrench[2] - fz
        contact[3] = wrench[3] - (cy * fz - cz * fy)
        contact[4] = wrench[4] - (cz * fx - cx * fz)
        contact[5] = wrench[5] - (cx * fy - cy * fx)
    # f = -contact is the wrench the tool exerts on the environment: f_a = K_f (f_d - f)
    wrench_fb = record[_REC_WRENCH_FEEDBACK:_REC_WRENCH_FEEDBACK + 6]
    a0, a1, a2 = wrench_imp[0], wrench_imp[1], wrench_imp[2]
    b0, b1, b2 = wrench_imp[3], wrench_imp[4], wrench_imp[5]
    if gains[_P_FEEDBACK] != 0.0:
        for i in range(6):
            wrench_fb[i] = gains[_P_K_FF + i] * (gains[_P_W_D + i] + contact[i])
        a0, a1, a2 = a0 + wrench_fb[0], a1 + wrench_fb[1], a2 + wrench_fb[2]
        b0, b1, b2 = b0 + wrench_fb[3], b1 + wrench_fb[4], b2 + wrench_fb[5]
    else:
        wrench_fb[:] = 0.0

    # Eq. 36: tangential dither along ±x of the object frame (dither: on, κ > 0 and ν ≠ 0)
    dither_force = 0.0
    if gains[_P_DITHER] != 0.0 and nu != 0.0:
        if gains[_P_DITHER_TANGENTIAL] != 0.0:
            magnitude = abs(error[0])  # |a · e_p|
        else:
            magnitude = math.sqrt(epx * epx + epy * epy + epz * epz)  # |e_p|
        dither_force = math.copysign(gains[_P_KAPPA] * magnitude * (math.sin(step * math.pi / 4.0) + 1.0), nu)
        a0 += dither_force
    record[_REC_DITHER] = dither_force

    # F = T wrench_o in the world frame, plus the null-space term s
    wrench_s[0] = (r00 * a0 + r01 * a1 + r02 * a2) + s[0]
    wrench_s[1] = (r10 * a0 + r11 * a1 + r12 * a2) + s[1]
    wrench_s[2] = (r20 * a0 + r21 * a1 + r22 * a2) + s[2]
    wrench_s[3] = (r00 * b0 + r01 * b1 + r02 * b2) + s[3]
    wrench_s[4] = (r10 * b0 + r11 * b1 + r12 * b2) + s[4]
    wrench_s[5] = (r20 * b0 + r21 * b1 + r22 * b2) + s[5]


@kernel
def _limited_torque(jt_wrench, gravity, y_n, q, limits, max_step, tau_prev, have_prev, record):
    """Eq. 28's torque ``Jᵀ (F + s) + g - y_n``, tested finite, then rate-limited and saturated.

    ``jt_wrench = Jᵀ (F + s)`` (numpy), ``y_n = K_n θ̇``.  The torque before and after the limits and the two
    flags go to ``record`` (``_REC_*``), the limited torque to ``tau_prev`` too (the next step's reference; with
    ``have_prev`` False it starts from the saturated gravity torque).  Returns False, writing only
    ``record``'s ``tau_desired``, if the torque, ``q`` or the contact wrench in ``record`` is not finite.
    """
    n = limits.size
    tau_desired = record[_REC_TAU_DESIRED:_REC_TAU_DESIRED + n]
    finite = True
    for i in range(n):
        tau_desired[i] = jt_wrench[i] + gravity[i] - y_n[i]
        finite = finite and math.isfinite(tau_desired[i]) and math.isfinite(q[i])
    for i in range(6):
        finite = finite and math.isfinite(record[_REC_CONTACT + i])
    if not finite:
        return False

    # rate limit against the previous command, then saturation (both hold afterwards)
    if not have_prev:
        for i in range(n):
            tau_prev[i] = _min(_max(gravity[i], -limits[i]), limits[i])
    tau = record[_REC_TAU_DESIRED + n:_REC_TAU_DESIRED + 2 * n]
    rate_limited = False
    saturated = False
    for i in range(n):
        rated = _min(_max(tau_desired[i], tau_prev[i] - max_step), tau_prev[i] + max_step)
        tau[i] = _min(_max(rated, -limits[i]), limits[i])
        rate_limited = rate_limited or rated != tau_desired[i]
        saturated = saturated or tau[i] != rated
        tau_prev[i] = tau[i]
    record[_REC_SATURATED] = 1.0 if saturated else 0.0
    record[_REC_RATE_LIMITED] = 1.0 if rate_limited else 0.0
    return True


@kernel
def _torque_step(jacobian, q, dq, gravity, position, quaternion, linear_velocity, angular_velocity, wrench, p_d, q_d,
                 nu, omega, omega_world, k_n, a_inv, work, step, max_step, have_prev, record):
    """One step of Eq. 28 with Eqs. 29-36: the torque into ``record`` (``_REC_*``) and the previous command.

    ``k_n`` is the null-space gain (a float or an array of n), ``a_inv = (J Jᵀ + λ² I)⁻¹`` (refreshed by the
    caller), ``work`` the controller's working array (``_P_*``, ``_W_*``: the constants, the task inertia, the
    torque limits and the previous command, which is updated).  Returns what :func:`_limited_torque` returns: False
    if the torque, ``q`` or the contact wrench is not finite.
    """
    n = dq.size
    inertia = work[_W_INERTIA:_W_INERTIA + 6]
    limits = work[_W_LIMITS:_W_LIMITS + n]
    tau_prev = work[_W_LIMITS + n:_W_LIMITS + 2 * n]
    # Eq. 28 (rigid-joint form): u = Jᵀ F + g + N θ̇_0 with θ̇_0 = -K_n θ̇, N = I - J⁺J (damped J⁺);
    # s = (J Jᵀ + λ² I)⁻¹ J y_n, so that Jᵀ s = J⁺J y_n
    y_n = k_n * dq
    s = np.dot(a_inv, np.dot(jacobian, y_n))
    # Eqs. 29-36 in the object frame: the wrench F = T wrench_o rotated to the world frame, plus s
    wrench_s = np.empty(6)
    _object_frame_wrench(quaternion, position, linear_velocity, angular_velocity, wrench, p_d, q_d, nu, omega,
                         omega_world, s, inertia, work, step, record, wrench_s)
    # Jᵀ (F + s) + g - K_n θ̇ = Jᵀ F + g - (I - J⁺J) K_n θ̇; tested finite, rate-limited and saturated
    return _limited_torque(np.dot(jacobian.T, wrench_s), gravity, y_n, q, limits, max_step,
                           tau_prev, have_prev, record)


#: the RobotState fields :meth:`AdaptiveImpedanceController.torques` hands to its kernels, in the order of its
#: shape check
_STATE_FIELDS = ("jacobian", "q", "dq", "gravity", "position", "quaternion", "linear_velocity", "angular_velocity",
                 "wrench")

class AICLog:
    """What the controller computed in its last step (for logging and plots).

    Object-frame quantities have the axis order ``(x, y, z, rx, ry, rz)``.  The wrenches are stored in the object
    frame (cheap to log at 1 kHz); the ``*_world`` properties rotate them to the world frame, ``(f, m)``.  The
    controller keeps the numbers it computed in one array per step (the kernels' output, never written again);
    each array attribute is a new copy of its part, built when it is read.

    Attributes
    ----------
    step : int
        Step counter ``k`` used by the dither (Eq. 36).
    rotation : ndarray, shape (3, 3)
        Object frame ``R_o`` (columns: object axes in the world frame).
    stiffness : ndarray, shape (6,)
        Diagonal of ``K_p, K_o`` in the object frame (Eqs. 31-33).
    damping : ndarray, shape (6,)
        Diagonal of ``D_p, D_o`` in the object frame.
    inertia : ndarray, shape (6,)
        Diagonal of the object-frame task inertia used for the damping.
    error : ndarray, shape (6,)
        ``[R_oᵀ e_p, e_q]`` in the object frame.
    wrench_impedance : ndarray, shape (6,)
        ``R_oᵀ [f_c; m_c]`` of Eqs. 29-30, object frame.
    wrench_feedback : ndarray, shape (6,)
        ``R_oᵀ [f_a; m_a]`` of Eqs. 34-35, object frame.
    dither_force : float
        The force of Eq. 36 along the object x axis, N.
    contact_wrench : ndarray, shape (6,)
        Sensor wrench minus the tool's weight, tool frame (environment on tool).
    tau_desired : ndarray, shape (n,)
        Torque of Eq. 28 before the rate limit and saturation.
    tau : ndarray, shape (n,)
        Commanded torque.
    saturated, rate_limited : bool
        A joint hit its torque limit / the torque-rate limit.
    """

    __slots__ = ("step", "_record")

    def __init__(self, step, rotation, stiffness, damping, inertia, error, wrench_impedance, wrench_feedback,
                 dither_force, contact_wrench, tau_desired, tau, saturated, rate_limited):
        self.step = step
        self._record = np.concatenate([
            np.asarray(rotation, dtype=float).reshape(9), np.asarray(stiffness, dtype=float).reshape(6),
            np.asarray(damping, dtype=float).reshape(6), np.asarray(inertia, dtype=float).reshape(6),
            np.asarray(error, dtype=float).reshape(6), np.asarray(wrench_impedance, dtype=float).reshape(6),
            np.asarray(wrench_feedback, dtype=float).reshape(6), np.asarray(contact_wrench, dtype=float).reshape(6),
            [float(dither_force), float(bool(saturated)), float(bool(rate_limited))],
            np.asarray(tau_desired, dtype=float).reshape(-1), np.asarray(tau, dtype=float).reshape(-1)])

    @classmethod
    def _of_record(cls, step, record):
        """The log of step ``step`` over a record laid out as ``_REC_*`` (not copied: it must not change later)."""
        log = cls.__new__(cls)
        log.step = step
        log._record = record
        return log

    @property
    def rotation(self) -> np.ndarray:
        return self._record[_REC_ROTATION:_REC_ROTATION + 9].reshape(3, 3).copy()

    @property
    def dither_force(self) -> float:
        return float(self._record[_REC_DITHER])

    @property
    def saturated(self) -> bool:
        return bool(self._record[_REC_SATURATED] != 0.0)

    @property
    def rate_limited(self) -> bool:
        return bool(self._record[_REC_RATE_LIMITED] != 0.0)

    @property
    def tau_desired(self) -> np.ndarray:
        n = (self._record.size - _REC_TAU_DESIRED) // 2
        return self._record[_REC_TAU_DESIRED:_REC_TAU_DESIRED + n].copy()

    @property
    def tau(self) -> np.ndarray:
        n = (self._record.size - _REC_TAU_DESIRED) // 2
        return self._record[_REC_TAU_DESIRED + n:].copy()

    def _world(self, wrench_o):
        wrench_o = np.asarray(wrench_o, dtype=float)
        return np.concatenate([self.rotation @ wrench_o[:3], self.rotation @ wrench_o[3:]])

    @property
    def wrench_impedance_world(self) -> np.ndarray:
        """(6,) ``[f_c; m_c]`` of Eqs. 29-30 in the world frame."""
        return self._world(self.wrench_impedance)

    @property
    def wrench_feedback_world(self) -> np.ndarray:
        """(6,) ``[f_a; m_a]`` of Eqs. 34-35 in the world frame."""
        return self._world(self.wrench_feedback)

    @property
    def wrench_dither_world(self) -> np.ndarray:
        """(6,) the dither force of Eq. 36 (zero moment) in the world frame."""
        return np.concatenate([self.dither_force * self.rotation[:, 0], np.zeros(3)])


def _log_vector(offset):
    return property(lambda self: self._record[offset:offset + 6].copy())


for _name, _offset in (("stiffness", _REC_STIFFNESS), ("damping", _REC_DAMPING), ("inertia", _REC_INERTIA),
                       ("error", _REC_ERROR), ("wrench_impedance", _REC_WRENCH_IMPEDANCE),
                       ("wrench_feedback", _REC_WRENCH_FEEDBACK), ("contact_wrench", _REC_CONTACT)):
    setattr(AICLog, _name, _log_vector(_offset))


_ZERO3 = np.zeros(3)
_NO_MASS_MATRIX = np.zeros((0, 0))  # _refresh without a mass matrix (the nominal inertia)


class AdaptiveImpedanceController:
    """Object-frame impedance with variable stiffness, force feedback and dither (Sec. III, Eqs. 28-36).

    Parameters
    ----------
    params : AICParameters
    torque_limits : array-like, shape (n,)
        Absolute joint torque limits, N·m (``robot.torque_limits``).
    dt : float
        Control period, s.

    The parameters and torque limits are read once, when the controller is built: changing ``params`` or
    ``torque_limits`` afterwards has no effect (build a new controller, e.g. from ``params.replace(...)``).

    Attributes
    ----------
    last : AICLog or None
        The quantities of the last :meth:`torques` call.

    Examples
    --------
    >>> controller = AdaptiveImpedanceController(AICParameters(), robot.torque_limits, robot.dt)  # doctest: +SKIP
    >>> tau = controller.torques(robot.read(), p_d, q_d, nu=0.02, omega=np.zeros(3))  # doctest: +SKIP
    """

    def __init__(self, params: AICParameters, torque_limits, dt: float):
        if not isinstance(params, AICParameters):
            raise ValueError(f"params must be AICParameters, got {type(params).__name__}")
        limits = np.array(torque_limits, dtype=float).reshape(-1)
        if limits.size == 0 or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
            raise ValueError(f"torque_limits must be finite and positive, got {limits}")
        dt = float(dt)
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt}")
        if np.ndim(params.k_n) and np.shape(params.k_n) != limits.shape:
            raise ValueError(f"k_n has shape {np.shape(params.k_n)}, expected a scalar or {limits.shape}")
        self.params = params
        self.torque_limits = limits
        self.dt = dt
        self.n = n = limits.size
        self._state_shapes = ((6, n), (n,), (n,), (n,), (3,), (4,), (3,), (3,), (6,))  # as _STATE_FIELDS
        self._max_step = params.torque_rate_limit * dt
        self._k_n = params.k_n
        self._inertia_period = params.inertia_update_period
        self._k_max = np.concatenate([params.k_p_max, params.k_o_max])
        self._lambda2 = params.jacobian_damping ** 2
        # the constant gains of the kernels, one array (offsets _P_*)
        gains = np.zeros(_P_SIZE)
        gains[_P_K_PS], gains[_P_K_OS] = params.k_ps, params.k_os
        gains[_P_K_MAX:_P_K_MAX + 6] = self._k_max
        gains[_P_D_MIN:_P_D_MIN + 6] = np.concatenate([params.d_p_min, params.d_o_min])
        gains[_P_K_FF:_P_K_FF + 6] = np.concatenate([params.k_f, params.k_m])
        gains[_P_W_D:_P_W_D + 6] = np.concatenate([params.f_d, params.m_d])
        gains[_P_TWO_ZETA] = 2.0 * params.damping_ratio
        gains[_P_TOOL_WEIGHT:_P_TOOL_WEIGHT + 3] = params.tool_mass * params.gravity
        gains[_P_TOOL_COM:_P_TOOL_COM + 3] = params.tool_com
        gains[_P_KAPPA] = params.kappa
        gains[_P_VARIABLE_STIFFNESS] = params.variable_stiffness
        gains[_P_VELOCITY_FEEDFORWARD] = params.velocity_feedforward
        gains[_P_TOOL] = params.tool_mass > 0.0
        gains[_P_FEEDBACK] = np.any(gains[_P_K_FF:_P_K_FF + 6] != 0.0)
        gains[_P_DITHER] = params.dither and params.kappa > 0.0
        gains[_P_DITHER_TANGENTIAL] = params.dither_error == "tangential"
        self._gains = gains
        self._nominal = params.nominal_inertia.copy()
        # the kernel's working array: the constants, the task inertia, the limits, the previous command (_W_*)
        self._work = np.concatenate([gains, np.zeros(6), limits, np.zeros(self.n)])
        self._task_inertia = self._work[_W_INERTIA:_W_INERTIA + 6]  # diag(Tᵀ Λ T) or the nominal one, in place
        self._record_size = _REC_SIZE + 2 * self.n  # one step's record (_REC_*)
        self._tau_prev = self._work[_W_LIMITS + self.n:]  # the previous command (the rate limit's reference)
        self.reset()

    def reset(self, tau_prev=None) -> None:
        """Forget the previous command and restart the dither counter and the inertia refresh.

        Parameters
        ----------
        tau_prev : array-like, shape (n,), optional
            The torque applied last (e.g. by the controller this one takes over from): the torque-rate limit
            starts from it. Default: from the gravity torque of the first state.

        Raises
        ------
        ValueError
            If ``tau_prev`` has the wrong shape or is not finite.
        """
        if tau_prev is not None:
            tau_prev = np.asarray(tau_prev, dtype=float)
            if tau_prev.shape != (self.n,) or not np.all(np.isfinite(tau_prev)):
                raise ValueError(f"tau_prev must be a finite array of shape ({self.n},), got {tau_prev!r}")
            self._tau_prev[:] = tau_prev
        self._have_prev = tau_prev is not None
        self._k = 0
        self._a_inv = None
        self.last = None

    # ------------------------------------------------------------------ Eqs. 31-33
    def stiffness(self, nu: float, omega_o) -> np.ndarray:
        """Diagonal object-frame stiffness ``(k_x, k_y, k_z, k_rx, k_ry, k_rz)`` (Eqs. 31-33, bounded).

        Parameters
        ----------
        nu : float
            Commanded speed along the object-frame x axis, m/s.
        omega_o : array-like, shape (3,)
            Commanded angular velocity in the object frame, rad/s.

        Returns
        -------
        ndarray, shape (6,)
            ``min(k_ps |ν|, k_p,max,x), 0, 0, min(k_os |ω_o,i|, k_o,max,i)``; in the constant mode ``k_max``.
        """
        wx, wy, wz = np.asarray(omega_o, dtype=float).reshape(3).tolist()
        k = np.empty(6)
        _stiffness(float(nu), wx, wy, wz, self._gains, k)
        return k

    # ------------------------------------------------------------------ one step
    def torques(self, state: RobotState, p_d, q_d, nu: float = 0.0, omega=_ZERO3,
                omega_frame: str = "body") -> np.ndarray:
        """Joint torques for one control period (Eq. 28 with Eqs. 29-36).

        Parameters
        ----------
        state : RobotState
            Current reading of the robot.
        p_d : array-like, shape (3,)
            Desired TCP position, world frame, m.
        q_d : array-like, shape (4,)
            Desired TCP orientation ``(w, x, y, z)``.
        nu : float
            Commanded speed along the object-frame x axis, m/s (the invariance ``ν`` of Eq. 5).
        omega : array-like, shape (3,)
            Commanded angular velocity, rad/s, in the object (body) frame, or in the world frame with
            ``omega_frame="world"`` (then ``ω_o = R_oᵀ ω``, the consistent reading of Eq. 32).
        omega_frame : {"body", "world"}

        Returns
        -------
        ndarray, shape (n,)
            Finite commanded torques within the torque limits and the rate limit.

        Raises
        ------
        ValueError
            On NaN/inf in the state or the command (naming the field), or on wrong shapes.
        """
        p_d = _as3(p_d, 3)
        q_d = _as3(q_d, 4)
        omega = _as3(omega, 3)
        nu = float(nu)
        if p_d.shape != (3,) or q_d.shape != (4,) or omega.shape != (3,):
            raise ValueError(f"p_d, q_d, omega must have shapes (3,), (4,), (3,), got "
                             f"{p_d.shape}, {q_d.shape}, {omega.shape}")
        if omega_frame not in ("body", "world"):
            raise ValueError(f"omega_frame must be 'body' or 'world', got {omega_frame!r}")
        self._prepare(state)
        # Eqs. 28-36 (kernel): errors, stiffness, damping, force feedback, dither, the torque tested finite,
        # rate-limited and saturated, into this step's record
        record = np.empty(self._record_size)
        if not _torque_step(state.jacobian, state.q, state.dq, state.gravity, state.position, state.quaternion,
                            state.linear_velocity, state.angular_velocity, state.wrench, p_d, q_d, nu, omega,
                            omega_frame == "world", self._k_n, self._a_inv, self._work, self._k, self._max_step,
                            self._have_prev, record):
            self._raise_not_finite(state, p_d, q_d, nu, omega)
        self._finish(record)
        return record[_REC_TAU_DESIRED + self.n:].copy()

    def _prepare(self, state: RobotState) -> None:
        """The shape check of ``state`` and, every ``inertia_update_period`` steps, the task inertia and the
        null-space inverse (:func:`_refresh`). The first part of :meth:`torques` (and of the episode runner's one
        compiled call per period, :mod:`pitrepro.experiments.episode`)."""
        J = state.jacobian
        shapes = (J.shape, state.q.shape, state.dq.shape, state.gravity.shape, state.position.shape,
                  state.quaternion.shape, state.linear_velocity.shape, state.angular_velocity.shape, state.wrench.shape)
        if shapes != self._state_shapes:  # the kernels index these arrays without bounds checks
            wrong = [f"{name} has shape {got}, expected {want}" for name, got, want
                     in zip(_STATE_FIELDS, shapes, self._state_shapes) if got != want]
            raise ValueError("state." + "; state.".join(wrong))
        # task inertia per object-frame axis: diag(Tᵀ Λ T), else the nominal inertia, and the null space's 6x6
        # inverse (J Jᵀ + λ² I)⁻¹, refreshed every inertia_update_period steps in one compiled call (_refresh), the
        # only steps that read state.mass_matrix (a simulator may compute it on demand)
        if self._a_inv is None or self._k % self._inertia_period == 0:
            M = state.mass_matrix
            if M is None:
                self._task_inertia[:] = self._nominal
                M = _NO_MASS_MATRIX
            elif type(M) is not np.ndarray or M.dtype != np.float64 or M.shape != (self.n, self.n):
                M = np.asarray(M, dtype=float)
                if M.shape != (self.n, self.n):
                    raise ValueError(f"state.mass_matrix has shape {M.shape}, expected {(self.n, self.n)}")
            a_inv = np.empty((6, 6))
            status = _refresh(M, J, state.quaternion, self._lambda2, self._task_inertia, a_inv)
            if status:
                state.check_finite()
                raise ValueError("state.mass_matrix or state.jacobian is singular" if status == 1 else
                                 "state.jacobian gives a singular damped least-squares system")
            self._a_inv = a_inv

    def _raise_not_finite(self, state, p_d, q_d, nu, omega):
        """The ValueError for a step whose kernel found a non-finite number (naming the field if it can)."""
        state.check_finite()
        for name, value in (("p_d", p_d), ("q_d", q_d), ("omega", omega), ("nu", nu)):
            if not np.all(np.isfinite(value)):
                raise ValueError(f"command {name} contains NaN or inf")
        raise ValueError("the controller produced a non-finite torque from a finite state")

    def _finish(self, record) -> None:
        """The last part of :meth:`torques` after the kernel filled ``record`` (whose last ``n`` entries are the
        commanded torque): the log and the step counter."""
        self._have_prev = True
        self.last = AICLog._of_record(self._k, record)
        self._k += 1


def _as3(value, n):
    """``value`` as a float64 array (no copy for one already)."""
    if type(value) is np.ndarray and value.dtype == np.float64:
        return value
    return np.asarray(value, dtype=float)
