"""Tests of the adaptive impedance controller (pitrepro.control) on a pure-numpy rigid-body plant.

The plant is a free 6-DOF rigid body whose "joints" are the TCP twist itself (``J = I``, ``M = diag(m, m, m, I,
I, I)``), so the closed loop is exactly the object-frame impedance of Eqs. 29-30 and the expected responses are
known in closed form.  Tests on the PyBullet FR3 are in ``test_control_fr3``-named functions at the end (they
need :mod:`pitrepro.sim`).
"""

import math

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICLog, AICParameters
from pitrepro.robot import RobotState

DT = 1e-3
MASS = 2.0
INERTIA = 0.02
LIMITS = np.full(6, 200.0)
GRAVITY = np.array([0.0, 0.0, -9.81])


class RigidBodyPlant:
    """A free rigid body driven by the commanded wrench (its 6 "joint torques"), plus an external wrench.

    Semi-implicit Euler at ``dt``; the angular velocity is in the world frame and ``q ← exp(ω dt / 2) * q``.
    The wrist sensor reads the external wrench in the tool frame (environment on tool).
    """

    def __init__(self, position=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0), mass_matrix=True, inertia=INERTIA):
        self.dt = DT
        self.inertia = float(inertia)
        self.torque_limits = LIMITS.copy()
        self.p = np.array(position, dtype=float)
        self.q = Q.normalize(np.array(quaternion, dtype=float))
        self.v = np.zeros(3)
        self.w = np.zeros(3)
        self.rotvec = Q.to_rotation_vector(self.q)
        self.external = np.zeros(6)  # world-frame wrench applied by "the environment"
        self.tau = np.zeros(6)
        self.t = 0.0
        self.with_mass_matrix = mass_matrix

    def read(self) -> RobotState:
        R = Q.matrix_from_quaternion(self.q)
        wrench = np.concatenate([R.T @ self.external[:3], R.T @ self.external[3:]])
        return RobotState(
            t=self.t, q=np.concatenate([self.p, self.rotvec]), dq=np.concatenate([self.v, self.w]),
            position=self.p.copy(), quaternion=self.q.copy(), linear_velocity=self.v.copy(),
            angular_velocity=self.w.copy(), jacobian=np.eye(6),
            gravity=np.concatenate([-MASS * GRAVITY, np.zeros(3)]), wrench=wrench,
            mass_matrix=np.diag([MASS] * 3 + [self.inertia] * 3) if self.with_mass_matrix else None,
        )

    def command(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def step(self):
        force = self.tau[:3] + MASS * GRAVITY + self.external[:3]
        moment = self.tau[3:] + self.external[3:]
        self.v = self.v + force / MASS * self.dt
        self.w = self.w + moment / self.inertia * self.dt
        self.p = self.p + self.v * self.dt
        self.q = Q.normalize(Q.multiply(Q.exp(0.5 * self.w * self.dt), self.q))
        self.rotvec = Q.to_rotation_vector(self.q)
        self.t += self.dt


def make_controller(**changes):
    params = AICParameters(nominal_inertia=[MASS] * 3 + [INERTIA] * 3, k_n=0.0, **changes)
    return AdaptiveImpedanceController(params, LIMITS, DT)


def run(plant, controller, p_d, q_d, nu, omega, steps, push=None):
    """Close the loop for ``steps`` periods; ``push(t) -> (6,)`` sets the external world wrench. Logs arrays."""
    positions, quats, logs = [], [], []
    for _ in range(steps):
        if push is not None:
            plant.external = np.asarray(push(plant.t), dtype=float)
        state = plant.read()
        plant.command(controller.torques(state, p_d, q_d, nu, omega))
        logs.append(controller.last)
        plant.step()
        positions.append(plant.p.copy())
        quats.append(plant.q.copy())
    return np.array(positions), np.array(quats), logs


TILTED = Q.normalize(np.array([0.9, 0.2, -0.3, 0.25]))


# ----------------------------------------------------------------------------- parameters and stiffness


def test_parameters_reject_bad_values():
    with pytest.raises(ValueError, match="k_p_max"):
        AICParameters(k_p_max=[-1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="k_o_max"):
        AICParameters(k_o_max=[1.0, 2.0])
    with pytest.raises(ValueError, match="dither_error"):
        AICParameters(dither_error="max")
    with pytest.raises(ValueError, match="torque_rate_limit"):
        AICParameters(torque_rate_limit=0.0)
    with pytest.raises(ValueError, match="damping_ratio"):
        AICParameters(damping_ratio=float("nan"))
    with pytest.raises(ValueError, match="unknown"):
        AICParameters().replace(stiffness=3.0)
    with pytest.raises(ValueError, match="torque_limits"):
        AdaptiveImpedanceController(AICParameters(), [87.0, -1.0], DT)
    with pytest.raises(ValueError, match="dt"):
        AdaptiveImpedanceController(AICParameters(), LIMITS, 0.0)
    with pytest.raises(ValueError, match="k_n"):
        AdaptiveImpedanceController(AICParameters(k_n=np.ones(3)), LIMITS, DT)


def test_variable_stiffness_follows_eqs_31_33_and_respects_bounds():
    controller = make_controller(k_ps=1e5, k_os=200.0, k_p_max=[2000, 1500, 1500], k_o_max=[60, 50, 40])
    rng = np.random.default_rng(1)
    for _ in range(500):
        nu = rng.normal() * 10 ** rng.uniform(-4, 0)
        omega = rng.normal(size=3) * 10 ** rng.uniform(-3, 1)
        k = controller.stiffness(nu, omega)
        assert np.all(k >= 0)
        assert np.all(k[:3] <= [2000, 1500, 1500]) and np.all(k[3:] <= [60, 50, 40])
        assert k[1] == 0 and k[2] == 0  # Eq. 31: no lateral stiffness
        assert k[0] == pytest.approx(min(1e5 * abs(nu), 2000))
        np.testing.assert_allclose(k[3:], np.minimum(200 * np.abs(omega), [60, 50, 40]))
    constant = make_controller(variable_stiffness=False, k_p_max=[2000, 1500, 1500], k_o_max=[60, 50, 40])
    np.testing.assert_array_equal(constant.stiffness(0.0, np.zeros(3)), [2000, 1500, 1500, 60, 50, 40])


def test_logged_stiffness_bounded_in_closed_loop_and_world_omega_is_rotated():
    plant = RigidBodyPlant(quaternion=TILTED)
    controller = make_controller(k_os=1e4, k_o_max=[30, 30, 30])
    R = Q.matrix_from_quaternion(TILTED)
    omega_world = R @ np.array([0.0, 0.0, 0.5])  # about the object z axis
    controller.torques(plant.read(), plant.p, plant.q, 1.0, omega_world, omega_frame="world")
    np.testing.assert_allclose(controller.last.stiffness, [2000, 0, 0, 0, 0, 30], atol=1e-9)
    with pytest.raises(ValueError, match="omega_frame"):
        controller.torques(plant.read(), plant.p, plant.q, 1.0, omega_world, omega_frame="tool")


def test_critical_damping_uses_apparent_inertia_and_floor():
    plant = RigidBodyPlant(quaternion=TILTED)
    controller = make_controller(d_p_min=[7.0] * 3, d_o_min=[0.3] * 3, damping_ratio=0.8)
    controller.torques(plant.read(), plant.p, plant.q, 0.01, np.array([0.0, 0.0, 0.2]))
    log = controller.last
    # J = I, M = diag: the apparent inertia is m and I on every object-frame axis, whatever the orientation
    np.testing.assert_allclose(log.inertia, [MASS] * 3 + [INERTIA] * 3, rtol=1e-9)
    k = log.stiffness
    expected = np.maximum(2 * 0.8 * np.sqrt(k * log.inertia), [7.0] * 3 + [0.3] * 3)
    np.testing.assert_allclose(log.damping, expected)
    assert log.damping[1] == 7.0 and log.damping[3] == 0.3  # floors on the zero-stiffness axes
    # without a mass matrix the nominal inertia is used
    plant_nominal = RigidBodyPlant(mass_matrix=False)
    nominal = AdaptiveImpedanceController(AICParameters(nominal_inertia=[5, 5, 5, 0.1, 0.1, 0.1]), LIMITS, DT)
    nominal.torques(plant_nominal.read(), plant_nominal.p, plant_nominal.q, 0.0)
    np.testing.assert_array_equal(nominal.last.inertia, [5, 5, 5, 0.1, 0.1, 0.1])


# ----------------------------------------------------------------------------- closed-loop behaviour


@pytest.mark.parametrize("damping_ratio, rate_limit", [(1.0, 1000.0), (0.8, 1000.0), (1.0, 1e6)])
def test_step_along_stiff_axis_settles_without_overshoot(damping_ratio, rate_limit):
    plant = RigidBodyPlant(position=(0.3, -0.1, 0.5), quaternion=TILTED)
    controller = make_controller(damping_ratio=damping_ratio, torque_rate_limit=rate_limit)
    R = Q.matrix_from_quaternion(TILTED)
    step = 0.01
    p_d = plant.p + step * R[:, 0]  # a 1 cm step along the object x axis (the commanded tangent)
    positions, _, logs = run(plant, controller, p_d, plant.q.copy(), 0.05, np.zeros(3), 1500)
    progress = (positions - positions[0]) @ R[:, 0] / step
    assert logs[0].stiffness[0] == 2000.0  # k_ps |nu| = 5000 bounded to 2000
    assert progress.max() <= 1.05, f"overshoot {progress.max() - 1:.3f}"
    assert abs(progress[-1] - 1.0) < 0.01
    # it moved along the stiff axis only.  The lateral axes are pure dampers, so any lateral force moves the body
    # for good: the per-joint torque-rate limit bends the force direction while it ramps up (here the "joints"
    # are the world axes), which leaves < 1 mm lateral offset; without the rate limit there is none.
    lateral = (positions - positions[0]) @ R[:, 1:]
    assert np.abs(lateral).max() < (1e-3 if rate_limit <= 1000.0 else 1e-9)


@pytest.mark.parametrize("rate_limit", [1000.0, 1e6])
def test_rotation_step_about_stiff_axis_settles_without_overshoot(rate_limit):
    plant = RigidBodyPlant(quaternion=TILTED)
    controller = make_controller(k_o_max=[20.0, 20.0, 20.0], torque_rate_limit=rate_limit)
    angle = 0.2
    q_d = Q.multiply(TILTED, Q.from_rotation_vector([0.0, 0.0, angle]))  # about the object z axis
    omega = np.array([0.0, 0.0, 1.0])  # commanded rotation about z: stiff about z only (Eq. 33)
    _, quats, logs = run(plant, controller, plant.p.copy(), q_d, 0.0, omega, 1500)
    relative = Q.to_rotation_vector(Q.multiply(Q.conjugate(TILTED), quats))  # body-frame rotation done
    progress = relative[:, 2] / angle
    assert logs[0].stiffness[5] == 20.0 and np.all(logs[0].stiffness[3:5] == 0)
    assert progress.max() <= 1.05
    assert abs(progress[-1] - 1.0) < 0.01
    # as for the translation step: only the per-joint rate limit tilts the moment while it ramps up
    assert np.abs(relative[:, :2]).max() < (5e-3 if rate_limit <= 1000.0 else 1e-9)


def test_zero_stiffness_axis_yields_to_push_without_restoring_force():
    plant = RigidBodyPlant(position=(0.2, 0.0, 0.4), quaternion=TILTED)
    controller = make_controller(d_p_min=[20.0] * 3)
    R = Q.matrix_from_quaternion(TILTED)
    lateral = R[:, 1]  # object y: zero stiffness under Eq. 31
    push_force = 5.0

    def push(t):
        return np.concatenate([push_force * lateral, np.zeros(3)]) if t < 0.5 else np.zeros(6)

    p_d, q_d = plant.p.copy(), plant.q.copy()
    positions, _, logs = run(plant, controller, p_d, q_d, 0.02, np.zeros(3), 1500, push=push)
    y = (positions - positions[0]) @ lateral
    # while pushed it drifts at F / d_min (a pure damper), then it stays where it was pushed
    drift_speed = (y[450] - y[350]) / (100 * DT)
    assert drift_speed == pytest.approx(push_force / 20.0, rel=0.02)
    assert y[-1] > 0.1 and y[-1] >= 0.99 * y.max()
    assert all(log.stiffness[1] == 0.0 and log.stiffness[2] == 0.0 for log in logs)
    # the commanded lateral force is the damping force and nothing else
    state = plant.read()
    controller.torques(state, p_d, q_d, 0.02, np.zeros(3))
    v_lateral = state.linear_velocity @ lateral
    assert controller.last.wrench_impedance[1] == pytest.approx(-20.0 * v_lateral, abs=1e-12)
    # the stiff x axis held: position along x stayed at the desired one
    x = (positions - positions[0]) @ R[:, 0]
    assert np.abs(x).max() < 1e-3


def test_constant_stiffness_pulls_back_after_push():
    plant = RigidBodyPlant(quaternion=TILTED)
    controller = make_controller(variable_stiffness=False)
    lateral = Q.matrix_from_quaternion(TILTED)[:, 1]

    def push(t):
        return np.concatenate([5.0 * lateral, np.zeros(3)]) if t < 0.5 else np.zeros(6)

    positions, _, _ = run(plant, controller, plant.p.copy(), plant.q.copy(), 0.0, np.zeros(3), 1500, push=push)
    y = (positions - positions[0]) @ lateral
    assert y.max() == pytest.approx(5.0 / 2000.0, rel=0.05)  # F / k while pushed
    assert abs(y[-1]) < 0.05 * y.max()  # and back afterwards


# ----------------------------------------------------------------------------- force feedback and dither


def test_force_feedback_yields_along_the_contact_force_eqs_34_35():
    plant = RigidBodyPlant(quaternion=TILTED)
    R = Q.matrix_from_quaternion(TILTED)
    plant.external = np.concatenate([4.0 * R[:, 1], 0.5 * R[:, 2]])  # environment pushes the tool along +y_o
    controller = make_controller(k_f=[0.5] * 3, k_m=[0.2] * 3)
    controller.torques(plant.read(), plant.p, plant.q, 0.0)
    np.testing.assert_allclose(controller.last.wrench_feedback, [0, 2.0, 0, 0, 0, 0.1], atol=1e-12)
    np.testing.assert_allclose(controller.last.wrench_feedback_world[:3], 2.0 * R[:, 1], atol=1e-12)
    # f_d is the force the tool should exert on the environment: with no contact it pushes along f_d
    plant.external = np.zeros(6)
    controller = make_controller(k_f=[0.5] * 3, f_d=[0.0, 0.0, 3.0])
    controller.torques(plant.read(), plant.p, plant.q, 0.0)
    np.testing.assert_allclose(controller.last.wrench_feedback[:3], [0, 0, 1.5], atol=1e-12)


def test_the_sensor_reading_is_the_contact_wrench_the_tool_weight_is_not_removed_again():
    """The controller reads ``state.wrench`` as the environment's wrench on the tool (the sensor's owner removed the
    tool's weight): force feedback acts on it as read, and AICParameters has no tool mass to remove twice."""
    plant = RigidBodyPlant(quaternion=TILTED)
    R = Q.matrix_from_quaternion(TILTED)
    push_t = np.array([1.0, -2.0, 3.0])
    plant.external = np.concatenate([R @ push_t, np.zeros(3)])
    controller = make_controller(k_f=[1.0] * 3)
    controller.torques(plant.read(), plant.p, plant.q, 0.0)
    np.testing.assert_allclose(controller.last.contact_wrench[:3], push_t, atol=1e-12)
    np.testing.assert_allclose(controller.last.wrench_feedback[:3], push_t, atol=1e-12)  # K_f (f_d - f), f = -push
    with pytest.raises(TypeError):
        AICParameters(tool_mass=0.3)


@pytest.mark.parametrize("mode", ["norm", "tangential"])
def test_dither_is_tangential_with_period_8_eq_36(mode):
    plant = RigidBodyPlant(quaternion=TILTED)
    R = Q.matrix_from_quaternion(TILTED)
    kappa = 300.0
    controller = make_controller(dither=True, kappa=kappa, dither_error=mode)
    e_p = 0.01 * R[:, 0] + 0.02 * R[:, 1]
    forces = []
    for k in range(16):
        controller.torques(plant.read(), plant.p + e_p, plant.q, -0.02)
        forces.append(controller.last.dither_force)
        assert controller.last.step == k
        np.testing.assert_allclose(controller.last.wrench_dither_world[:3], forces[-1] * R[:, 0])
    magnitude = np.linalg.norm(e_p) if mode == "norm" else 0.01
    expected = -kappa * magnitude * (np.sin(np.arange(16) * np.pi / 4) + 1)  # sign of nu = -0.02
    np.testing.assert_allclose(forces, expected, atol=1e-9)
    controller.reset()
    controller.torques(plant.read(), plant.p + e_p, plant.q, 0.0)
    assert controller.last.dither_force == 0.0 and controller.last.step == 0


def test_dither_off_by_default():
    plant = RigidBodyPlant()
    controller = make_controller(kappa=100.0)
    controller.torques(plant.read(), plant.p + 0.01, plant.q, 0.05)
    assert controller.last.dither_force == 0.0


# ----------------------------------------------------------------------------- limits, null space, NaN


def random_state(rng, n=7):
    A = rng.normal(size=(n, n))
    return RobotState(
        t=0.0, q=rng.normal(size=n), dq=rng.normal(size=n), position=rng.normal(size=3),
        quaternion=Q.random(rng), linear_velocity=rng.normal(size=3), angular_velocity=rng.normal(size=3),
        jacobian=rng.normal(size=(6, n)), gravity=rng.normal(size=n) * 20, wrench=rng.normal(size=6) * 10,
        mass_matrix=A @ A.T + n * np.eye(n),
    )


def test_torques_finite_saturated_and_rate_limited():
    rng = np.random.default_rng(3)
    limits = np.array([87.0, 87, 87, 87, 12, 12, 12])
    controller = AdaptiveImpedanceController(
        AICParameters(variable_stiffness=False, k_f=[1.0] * 3, dither=True, kappa=1e4), limits, DT)
    previous = None
    for i in range(300):
        state = random_state(rng)
        p_d = state.position + rng.normal(size=3) * (1.0 if i % 2 else 0.001)
        tau = controller.torques(state, p_d, Q.random(rng), rng.normal(), rng.normal(size=3))
        assert np.all(np.isfinite(tau))
        assert np.all(np.abs(tau) <= limits + 1e-12)
        if previous is not None:
            assert np.all(np.abs(tau - previous) <= 1000.0 * DT + 1e-9)
        previous = tau
    assert controller.last.saturated or controller.last.rate_limited
    # after reset the first command starts from the (saturated) gravity torque
    controller.reset()
    state = random_state(rng)
    tau = controller.torques(state, state.position, state.quaternion, 0.0)
    start = np.clip(state.gravity, -limits, limits)
    assert np.all(np.abs(tau - start) <= 1000.0 * DT + 1e-9)


def test_reset_with_a_previous_torque_rate_limits_from_it():
    """A controller taking over from another starts its rate limit at the other's last torque."""
    rng = np.random.default_rng(5)
    limits = np.array([87.0, 87, 87, 87, 12, 12, 12])
    controller = AdaptiveImpedanceController(AICParameters(variable_stiffness=False), limits, DT)
    state = random_state(rng)
    handed_over = np.clip(state.gravity + rng.normal(size=7) * 5.0, -limits, limits)
    controller.reset(tau_prev=handed_over)
    tau = controller.torques(state, state.position + 0.5, state.quaternion, 0.0)
    assert np.all(np.abs(tau - handed_over) <= 1000.0 * DT + 1e-9)
    assert controller.last.rate_limited and controller.last.step == 0
    for bad in (np.zeros(6), np.full(7, np.nan)):
        with pytest.raises(ValueError, match="tau_prev"):
            controller.reset(tau_prev=bad)


def test_null_space_term_is_dissipative_and_in_the_null_space():
    rng = np.random.default_rng(4)
    state = random_state(rng)
    state.wrench = np.zeros(6)
    params = AICParameters(k_n=2.0, d_p_min=np.zeros(3), d_o_min=np.zeros(3), jacobian_damping=1e-6,
                           torque_rate_limit=1e9)
    controller = AdaptiveImpedanceController(params, np.full(7, 1e6), DT)
    tau = controller.torques(state, state.position, state.quaternion, 0.0)  # zero stiffness and damping
    tau_null = tau - state.gravity
    np.testing.assert_allclose(state.jacobian @ tau_null, 0.0, atol=1e-8)
    assert tau_null @ state.dq < 0
    # equal to -(I - J⁺J) K_n dq with the Moore-Penrose J⁺
    J = state.jacobian
    expected = -(np.eye(7) - np.linalg.pinv(J) @ J) @ (2.0 * state.dq)
    np.testing.assert_allclose(tau_null, expected, atol=1e-8)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("field", ["q", "dq", "position", "quaternion", "linear_velocity", "angular_velocity",
                                   "jacobian", "gravity", "wrench"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf_in_state_raises_naming_the_field(field, bad):
    rng = np.random.default_rng(5)
    controller = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), DT)
    state = random_state(rng)
    controller.torques(state, state.position, state.quaternion, 0.01)  # fills the cached M⁻¹
    value = getattr(state, field).copy()
    value.flat[1] = bad
    setattr(state, field, value)
    with pytest.raises(ValueError, match=field):
        controller.torques(state, state.position, state.quaternion, 0.01)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf_in_mass_matrix_raises_when_it_is_read(bad):
    # the mass matrix is read every inertia_update_period steps (the task inertia is refreshed then)
    rng = np.random.default_rng(5)
    controller = AdaptiveImpedanceController(AICParameters(inertia_update_period=3), np.full(7, 87.0), DT)
    state = random_state(rng)
    controller.torques(state, state.position, state.quaternion, 0.01)  # step 0 reads M
    value = state.mass_matrix.copy()
    value.flat[1] = bad
    state.mass_matrix = value
    for _ in range(2):  # steps 1 and 2 use the task inertia of step 0
        assert np.all(np.isfinite(controller.torques(state, state.position, state.quaternion, 0.01)))
    with pytest.raises(ValueError, match="mass_matrix"):
        controller.torques(state, state.position, state.quaternion, 0.01)  # step 3 reads it


@pytest.mark.parametrize("name", ["p_d", "q_d", "omega", "nu"])
def test_nan_in_command_raises(name):
    rng = np.random.default_rng(6)
    controller = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), DT)
    state = random_state(rng)
    command = {"p_d": state.position.copy(), "q_d": state.quaternion.copy(), "nu": 0.01,
               "omega": np.array([0.1, 0.0, 0.0])}
    if name == "nu":
        command["nu"] = float("nan")
    else:
        command[name] = command[name].copy()
        command[name][0] = np.nan
    with pytest.raises(ValueError, match=name):
        controller.torques(state, command["p_d"], command["q_d"], command["nu"], command["omega"])


def test_wrong_shapes_raise():
    rng = np.random.default_rng(7)
    controller = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), DT)
    state = random_state(rng)
    with pytest.raises(ValueError, match="p_d"):
        controller.torques(state, np.zeros(4), state.quaternion)
    state.jacobian = np.zeros((6, 6))
    with pytest.raises(ValueError, match="jacobian"):
        controller.torques(state, state.position, state.quaternion)


def test_orientation_error_is_body_frame():
    """A desired rotation about the object x axis gives a world moment along R_o e_x (not along e_x)."""
    plant = RigidBodyPlant(quaternion=TILTED)
    controller = make_controller(variable_stiffness=False, k_o_max=[10.0, 10.0, 10.0])
    q_d = Q.multiply(TILTED, Q.from_rotation_vector([0.1, 0.0, 0.0]))
    controller.torques(plant.read(), plant.p, q_d, 0.0)
    R = Q.matrix_from_quaternion(TILTED)
    np.testing.assert_allclose(controller.last.error[3:], [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(controller.last.wrench_impedance_world[3:], 1.0 * R[:, 0], atol=1e-12)
    assert isinstance(controller.last, AICLog)


def test_median_step_time_is_reported():
    from pitrepro.build.benchmarks import control as bench_control

    result = bench_control.run(n_calls=300)
    assert set(result) == {"median_us", "p99_us"}
    assert all(math.isfinite(v) and v > 0 for v in result.values())


# ----------------------------------------------------------------------------- the FR3 in PyBullet


@pytest.fixture(scope="module")
def fr3_world():
    from pitrepro.sim.world import World, WorldConfig

    world = World(WorldConfig(tool=None))
    yield world
    world.close()


def run_fr3(world, params, p_d, q_d, nu, omega, steps, push=None):
    """Close the loop on the FR3; ``push(t) -> (3,)`` is a world force applied at the TCP. Returns arrays."""
    import pybullet as p

    from pitrepro.sim import fr3

    world.reset(world.config.q0)
    robot = world.robot
    controller = AdaptiveImpedanceController(params, robot.torque_limits, robot.dt)
    positions, quats, taus = [], [], []
    for _ in range(steps):
        state = robot.read()
        robot.command(controller.torques(state, p_d, q_d, nu, omega))
        if push is not None:
            force = push(world.t)
            if np.any(force):  # applied for the next step only (PyBullet clears external forces each step)
                p.applyExternalForce(world.robot_id, fr3.HAND_LINK, force.tolist(), state.position.tolist(),
                                     p.WORLD_FRAME, physicsClientId=world.client)
        robot.step()
        positions.append(state.position)
        quats.append(state.quaternion)
        taus.append(controller.last.tau)
    return np.array(positions), np.array(quats), np.array(taus)


@pytest.mark.parametrize("variable", [True, False])
@pytest.mark.slow
def test_control_fr3_step_along_stiff_axis_settles(fr3_world, variable):
    fr3_world.reset(fr3_world.config.q0)
    start = fr3_world.robot.read()
    R = Q.matrix_from_quaternion(start.quaternion)
    step = 0.01
    params = AICParameters(variable_stiffness=variable)
    positions, quats, taus = run_fr3(fr3_world, params, start.position + step * R[:, 0], start.quaternion, 0.05,
                                     np.zeros(3), 1500)
    progress = (positions - start.position) @ R[:, 0] / step
    assert progress.max() <= 1.05, f"overshoot {progress.max() - 1:.3f}"
    assert abs(progress[-1] - 1.0) < 0.01
    assert np.all(np.abs(taus) <= fr3_world.robot.torque_limits + 1e-12)
    assert np.all(np.abs(np.diff(taus, axis=0)) <= 1000.0 * 1e-3 + 1e-9)
    lateral = np.abs((positions - start.position) @ R[:, 1:]).max()
    # the compliant lateral axes are pure dampers and their drift is sensitive to round-off: two controllers
    # whose torques agree to 4e-15 N·m every step gave 0.1 and 2.1 mm (variable stiffness), and the same run
    # with the state from the robot's double-precision model instead of PyBullet's single-precision link poses
    # 4.0 mm: the bound is on the order of magnitude (mm, where a stiff lateral axis would be needed for less)
    assert lateral < (6e-3 if variable else 1e-3)


def test_control_fr3_zero_stiffness_axis_yields_to_push(fr3_world):
    fr3_world.reset(fr3_world.config.q0)
    start = fr3_world.robot.read()
    R = Q.matrix_from_quaternion(start.quaternion)
    lateral = R[:, 1]

    def push(t):
        return 5.0 * lateral if 0.1 <= t < 0.4 else np.zeros(3)

    params = AICParameters(d_p_min=[20.0] * 3)
    positions, _, _ = run_fr3(fr3_world, params, start.position, start.quaternion, 0.05, np.zeros(3), 1200, push)
    y = (positions - start.position) @ lateral
    # a pure damper: ~F / d_min = 0.25 m/s while pushed (less while the arm accelerates), no pull back after
    assert y.max() > 0.03
    assert y[-1] >= 0.9 * y.max()
    # the stiff tangent held its position meanwhile
    assert np.abs((positions - start.position) @ R[:, 0]).max() < 5e-3
    # the constant-stiffness controller instead returns to the desired pose
    params = AICParameters(variable_stiffness=False)
    positions, _, _ = run_fr3(fr3_world, params, start.position, start.quaternion, 0.05, np.zeros(3), 1200, push)
    y = (positions - start.position) @ lateral
    assert 0.5 * 5.0 / 2000.0 < y.max() < 3 * 5.0 / 2000.0
    assert abs(y[-1]) < 0.1 * y.max()


@pytest.mark.slow
def test_control_fr3_tilted_rod_variable_compliance_reduces_lateral_force():
    from pitrepro.experiments.rod import RodScenario, run_tilted_rod

    scenario = RodScenario(tilt_deg=3.0, nu=0.02, travel=0.05)
    constant_run = run_tilted_rod(AICParameters(variable_stiffness=False), scenario)
    variable_run = run_tilted_rod(AICParameters(), scenario)
    constant, variable = constant_run.summary(), variable_run.summary()
    # the variable run's peak is one brief impact whose size depends on round-off (measured 0.5-3.9 N between
    # runs whose torques differ by 1e-14; RMS 0.05-0.14 N against 0.70 N constant, p99 0.5 N against 2.0 N)
    assert constant["lateral_force_rms_N"] > 3 * variable["lateral_force_rms_N"]
    p99 = [np.percentile(run.lateral_force[run.t >= 0], 99) for run in (constant_run, variable_run)]
    assert p99[0] > 2 * p99[1]
    for summary in (constant, variable):  # both still slide along the rod, the ring stays on it
        assert summary["progress_m"] > 0.04
        assert summary["penetration_max_mm"] < 0.5
    with pytest.raises(ValueError, match="start_s"):
        RodScenario(travel=0.3)


def test_omega_frame_is_checked_in_constant_stiffness_mode_too():
    from pitrepro.build.benchmarks.control import _state

    state = _state()
    controller = AdaptiveImpedanceController(AICParameters(variable_stiffness=False), [87.0] * 4 + [12.0] * 3, 1e-3)
    with pytest.raises(ValueError, match="omega_frame"):
        controller.torques(state, state.position, state.quaternion, 0.0, np.zeros(3), omega_frame="bdy")


# ----------------------------------------------------------------------------- compiled kernels


def test_the_compiled_refresh_equals_numpy_and_reports_singular_matrices():
    """The refresh of the task inertia and of the null space's inverse (written-out Cholesky factorisations)
    against numpy's inverses on random positive definite M and full-rank J: diag(R_oᵀ Λ R_o) per block, clipped
    at 0, and (J Jᵀ + λ² I)⁻¹; without M only the inverse; a singular or NaN M, or a NaN J, is reported (1 / 2)
    without touching the task inertia; and the Cholesky helpers are their Python."""
    from pitrepro import _linalg
    from pitrepro.control import _kernel as C

    rng = np.random.default_rng(13)
    for i in range(300):
        J = rng.normal(size=(6, 7)) * 10.0 ** rng.uniform(-1, 1)
        B = rng.normal(size=(7, 7))
        M = B @ B.T + 0.05 * np.eye(7)
        q = Q.random(rng)
        inertia, a_inv = np.full(6, -1.0), np.empty((6, 6))
        assert C.refresh(M, J, q, 1e-4, inertia, a_inv) == 0
        Lam = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        R = Q.matrix_from_quaternion(q)
        expected = np.maximum(np.concatenate([np.diag(R.T @ Lam[:3, :3] @ R), np.diag(R.T @ Lam[3:, 3:] @ R)]), 0.0)
        np.testing.assert_allclose(inertia, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())
        expected_inv = np.linalg.inv(J @ J.T + 1e-4 * np.eye(6))
        np.testing.assert_allclose(a_inv, expected_inv, rtol=1e-7, atol=1e-9 * np.abs(expected_inv).max())
    kept = np.full(6, 7.0)
    assert C.refresh(np.zeros((0, 0)), J, q, 1e-4, kept, a_inv) == 0 and np.all(kept == 7.0)  # no M: inverse only
    np.testing.assert_allclose(a_inv, np.linalg.inv(J @ J.T + 1e-4 * np.eye(6)), rtol=1e-7)
    singular = M.copy()
    singular[:, 3] = singular[3, :] = 0.0
    for bad_M, bad_J, status in ((singular, J, 1), (np.where(np.eye(7) > 0, np.nan, M), J, 1),
                                 (M, np.where(J > 1e9, 0.0, np.nan), 1), (np.zeros((0, 0)), J * np.nan, 2)):
        assert C.refresh(bad_M, bad_J, q, 1e-4, kept, np.empty((6, 6))) == status and np.all(kept == 7.0)
    for _ in range(50):
        B = rng.normal(size=(6, 6))
        A = B @ B.T + 0.1 * np.eye(6)
        L = np.full((6, 6), np.nan)
        assert _linalg.cholesky(A, L)
        np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=1e-10, atol=1e-12)
        rhs = rng.normal(size=(6, 3))
        X = np.empty((6, 3))
        _linalg.cholesky_solve(L, rhs, X)
        np.testing.assert_allclose(A @ X, rhs, atol=1e-9)
    assert not _linalg.cholesky(-A, L)
    gram = np.empty((6, 6))
    _linalg.damped_gram(J, 0.25, gram)
    np.testing.assert_allclose(gram, J @ J.T + 0.25 * np.eye(6), rtol=1e-12, atol=1e-12)


def test_kernel_object_frame_and_min_max_are_the_references():
    from pitrepro.control import _kernel as C

    rng = np.random.default_rng(14)
    for _ in range(200):
        quaternion = Q.random(rng)
        a = np.empty(9)
        C._object_frame(quaternion, a)
        np.testing.assert_allclose(a.reshape(3, 3), Q.matrix_from_quaternion(quaternion), atol=1e-12)
    for x, y in [(0.0, -0.0), (-0.0, 0.0), (np.nan, 1.0), (1.0, np.nan), (2.0, 3.0), (3.0, 2.0)]:
        for compiled, builtin in ((C._min, min), (C._max, max)):
            assert np.array([compiled(x, y)]).tobytes() == np.array([builtin(x, y)]).tobytes()


def test_last_log_of_a_step_is_not_changed_by_later_steps_and_tau_is_new():
    plant = RigidBodyPlant()
    controller = make_controller(k_f=[0.5] * 3, dither=True, kappa=100.0)
    logs, taus = [], []
    for i in range(12):
        state = plant.read()
        tau = controller.torques(state, plant.p + [0.01, 0.0, 0.0], plant.q, 0.02, [0.0, 0.0, 0.3 * (i % 2)])
        last = controller.last
        assert last.step == i and np.array_equal(last.tau, tau)
        logs.append((last, last.stiffness, last.tau, last.error, last.dither_force, last.rotation))
        taus.append(tau)
        tau[:] = 1e3  # the caller owns the returned array
        assert not np.array_equal(last.tau, tau)
        plant.command(last.tau)
        plant.step()
    for log, stiffness, tau, error, dither, rotation in logs:
        assert np.array_equal(log.stiffness, stiffness) and np.array_equal(log.tau, tau)
        assert np.array_equal(log.error, error) and log.dither_force == dither
        assert np.array_equal(log.rotation, rotation)
    assert logs[0][0].stiffness[5] == 0.0 and logs[1][0].stiffness[5] > 0.0  # each step's own numbers
    # the public constructor still builds a log from the parts
    log = AICLog(3, np.eye(3), *[np.arange(6.0) + i for i in range(6)], 0.5, np.ones(6), np.zeros(7),
                 np.ones(7), True, False)
    assert log.step == 3 and np.array_equal(log.rotation, np.eye(3)) and log.dither_force == 0.5
    assert np.array_equal(log.wrench_feedback, np.arange(6.0) + 5) and np.array_equal(log.contact_wrench, np.ones(6))
    assert log.saturated and not log.rate_limited and np.array_equal(log.tau, np.ones(7))


@pytest.mark.parametrize("field,size", [("quaternion", 3), ("position", 2), ("gravity", 6), ("angular_velocity", 1),
                                        ("linear_velocity", 4), ("wrench", 5), ("q", 8), ("dq", 6)])
def test_a_state_field_of_the_wrong_shape_raises_naming_it(field, size):
    """The kernels index the state's arrays without bounds checks: a field of the wrong length is refused first."""
    rng = np.random.default_rng(8)
    controller = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), DT)
    state = random_state(rng)
    setattr(state, field, np.resize(getattr(state, field), size))
    with pytest.raises(ValueError, match=f"state.{field} has shape"):
        controller.torques(state, state.position[:3] if field != "position" else np.zeros(3), TILTED, 0.01)


def test_parameters_are_read_when_the_controller_is_built():
    """Changing the parameters after construction changes nothing (the gains are copied once)."""
    rng = np.random.default_rng(9)
    state = random_state(rng)
    params = AICParameters()
    a = AdaptiveImpedanceController(params, np.full(7, 87.0), DT)
    b = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), DT)
    params.k_ps, params.k_n = 10 * params.k_ps, 2.0
    p_d = state.position + 0.01
    assert np.array_equal(a.torques(state, p_d, state.quaternion, 0.02), b.torques(state, p_d, state.quaternion, 0.02))
    assert np.array_equal(a.stiffness(0.02, [0.1, 0.0, 0.0]), b.stiffness(0.02, [0.1, 0.0, 0.0]))




# ----------------------------------------------------------------------------- the kernel against the reference


def _random_params(rng, i):
    """AICParameters with random gains and every switch drawn (the dither on in most draws)."""
    return AICParameters(
        k_ps=rng.uniform(0, 2e5), k_os=rng.uniform(0, 100), k_p_max=rng.uniform(0, 3000, 3),
        k_o_max=rng.uniform(0, 80, 3), variable_stiffness=bool(i % 2), damping_ratio=rng.uniform(0, 3),
        d_p_min=rng.uniform(0, 60, 3), d_o_min=rng.uniform(0, 6, 3), k_f=rng.uniform(0, 1, 3) * (i % 3 != 0),
        k_m=rng.uniform(0, 1, 3) * (i % 3 != 0), f_d=rng.normal(size=3), m_d=rng.normal(size=3),
        dither=bool(i % 4 != 1), kappa=rng.uniform(0, 500), dither_error="tangential" if i % 5 < 2 else "norm",
        velocity_feedforward=bool(i % 7 < 3), k_n=rng.uniform(0, 5) if i % 2 else rng.uniform(0, 5, 7),
        jacobian_damping=rng.uniform(1e-3, 0.1), torque_rate_limit=rng.uniform(100, 2000))


def _edge_case_command(rng, i, state):
    """``(p_d, q_d, nu, omega_o)``: random, with the edge cases in turn — zero velocity, ν = 0 (no dither, zero
    tangential stiffness), near half-turn orientation errors on both sides, the desired pose the measured one
    (the small-angle branch of the log), a large error (saturation)."""
    q = state.quaternion
    p_d = state.position + rng.normal(size=3) * 10.0 ** rng.uniform(-4, -1)
    q_d, nu, omega = Q.random(rng), rng.normal() * 0.05, rng.normal(size=3)
    case = i % 6
    if case == 0:
        state.linear_velocity[:], state.angular_velocity[:], state.dq[:] = 0.0, 0.0, 0.0
    elif case == 1:
        nu = 0.0
    elif case == 2:  # a rotation of pi - 1e-3 about a random axis, either way round
        axis = Q.normalize(np.concatenate([[0.0], rng.normal(size=3)]))[1:]
        half = (np.pi - 1e-3) / 2 * (1 if i % 12 < 6 else -1)
        q_d = Q.multiply(q, np.concatenate([[np.cos(half)], np.sin(half) * axis]))
    elif case == 3:
        p_d, q_d = state.position.copy(), q * (-1.0) ** i
    elif case == 4:
        p_d = state.position + rng.normal(size=3)  # a metre off: saturation
    return p_d, q_d, nu, omega


def test_the_compiled_period_computes_the_reference_eqs_28_36():
    """The kernel's torque and every logged quantity equal :func:`pitrepro.control.aic_reference` (allclose: the
    kernel sums in another order, e.g. Jᵀ(F + s) with s = A⁻¹ J y_n for Jᵀ F + (I - J⁺J) y_n) over seeded random
    states, parameters and commands, including the edge cases of :func:`_edge_case_command`, saturation and
    the rate limit (a previous command far from the desired one, or none)."""
    from pitrepro.control import _kernel
    from pitrepro.control import aic_reference

    rng = np.random.default_rng(21)
    seen = {"saturated": 0, "rate_limited": 0, "dither": 0}
    for i in range(600):
        params = _random_params(rng, i)
        state = random_state(rng)
        limits = rng.uniform(5, 90, 7)
        p_d, q_d, nu, omega = _edge_case_command(rng, i, state)
        inertia = rng.uniform(0, 5, 6)
        A = state.jacobian @ state.jacobian.T + params.jacobian_damping ** 2 * np.eye(6)
        a_inv = np.linalg.inv(A)
        have_prev = bool(i % 3)
        tau_prev = np.clip(state.gravity + rng.normal(size=7) * (30.0 if i % 2 else 0.1), -limits, limits)
        step = int(rng.integers(10000))
        work = _kernel.pack_work(params, limits, DT)
        work_inertia, work_prev = _kernel.work_parts(work, 7)
        work_inertia[:], work_prev[:] = inertia, tau_prev
        record = np.empty(_kernel.record_size(7))
        max_step = params.torque_rate_limit * DT
        assert _kernel.torque_step(state.jacobian, state.q, state.dq, state.gravity, state.position,
                                   state.quaternion, state.linear_velocity, state.angular_velocity, state.wrench,
                                   p_d, q_d, nu, omega, False, params.k_n, a_inv, work, step, max_step, have_prev,
                                   record)
        want = aic_reference(state, p_d, q_d, nu, omega, params, inertia, a_inv, step,
                             tau_prev if have_prev else None, limits, DT)
        for name, value in want.items():
            got = record[-7:] if name == "tau" else _kernel.record_part(record, name)
            if name == "rotation":
                got = got.reshape(3, 3)
            scale = max(1.0, float(np.max(np.abs(value))))
            np.testing.assert_allclose(got, value, rtol=1e-9, atol=1e-9 * scale, err_msg=f"case {i}: {name}")
        np.testing.assert_array_equal(work_prev, record[-7:])  # the next period's reference
        seen["saturated"] += want["saturated"]
        seen["rate_limited"] += want["rate_limited"]
        seen["dither"] += want["dither_force"] != 0.0
    assert min(seen.values()) > 30, seen  # every branch was exercised


def test_the_compiled_stiffness_is_the_reference():
    from pitrepro.control import _kernel, variable_stiffness

    rng = np.random.default_rng(22)
    for i in range(300):
        params = _random_params(rng, i)
        nu, omega = (0.0 if i % 4 == 0 else rng.normal() * 0.05), rng.normal(size=3) * (i % 5 != 0)
        k = np.empty(6)
        _kernel._stiffness(nu, *omega, _kernel.pack_work(params, np.ones(7), DT), k)
        np.testing.assert_array_equal(k, variable_stiffness(nu, omega, params))


@pytest.mark.parametrize("with_mass_matrix", [True, False])
def test_a_closed_loop_on_the_reference_follows_the_compiled_one(with_mass_matrix):
    """The controller on ``reference=True`` and on its kernel close the same loop on the rigid-body plant (a move
    along the stiff axis with force feedback and dither, a turn, a push): the paths agree to far below the
    millimetre (rounding only; the loop is stable, so differences do not grow)."""
    paths = []
    for reference in (False, True):
        plant = RigidBodyPlant(quaternion=TILTED, mass_matrix=with_mass_matrix)
        params = AICParameters(nominal_inertia=[MASS] * 3 + [INERTIA] * 3, k_n=0.0, k_f=[0.2] * 3, dither=True,
                               kappa=50.0, velocity_feedforward=True)
        controller = AdaptiveImpedanceController(params, LIMITS, DT, reference=reference)
        assert controller.offers_compiled_period == (not reference)
        R = Q.matrix_from_quaternion(TILTED)
        p_d, q_d = plant.p.copy(), plant.q.copy()
        path = []
        for k in range(600):
            p_d = p_d + 0.02 * DT * R[:, 0]
            plant.external = np.concatenate([2.0 * R[:, 1], np.zeros(3)]) if 200 <= k < 300 else np.zeros(6)
            tau = controller.torques(plant.read(), p_d, q_d, 0.02, [0.0, 0.0, 0.2])
            plant.command(tau)
            plant.step()
            path.append(np.concatenate([plant.p, plant.q, controller.last.stiffness]))
        paths.append(np.array(path))
    assert np.ptp(paths[0][:, :3], axis=0).max() > 0.005  # it moved
    np.testing.assert_allclose(paths[1], paths[0], rtol=0, atol=1e-9)


def test_the_damping_never_exceeds_the_sampled_dampers_bound():
    """Every logged damping is at most λ_i / Δt (the task inertia over the period), floors included. On a light
    body (λ = 2e-3 kg·m²: the bound is 2 N·m·s/rad at 1 kHz, and the default floor of 5 exceeds even the stability
    limit 2 λ / Δt = 4, beyond which the angular velocity would change sign every period) the damper alone stops a
    spinning start without oscillating."""
    light = 2e-3
    params = AICParameters(nominal_inertia=[MASS] * 3 + [light] * 3, k_n=0.0, d_o_min=[5.0] * 3,
                           variable_stiffness=False, k_o_max=[0.0] * 3)
    controller = AdaptiveImpedanceController(params, LIMITS, DT)
    plant = RigidBodyPlant(mass_matrix=False, inertia=light)
    plant.w = np.array([0.0, 0.0, 0.5])
    spins = []
    for _ in range(200):
        controller.torques(plant.read(), plant.p, plant.q, 0.0)
        assert np.all(controller.last.damping <= controller.last.inertia / DT * (1 + 1e-12))
        plant.command(controller.last.tau)
        plant.step()
        spins.append(plant.w[2])
    assert np.all(np.array(spins) >= -1e-12)  # never turned back
    assert abs(spins[-1]) < 1e-6


def test_control_fr3_free_space_torques_do_not_chatter_at_the_rate_limit(fr3_world):
    """On the FR3 holding the ring (the wrist's task inertia about the tool axis ~2e-3 kg·m²), a slow free-space
    move: the commanded torques' period-2 component (the second difference) stays far below the torque-rate limit's
    step (1 N·m per period at 1000 N·m/s), as it must for a damper within its sampled bound."""
    from pitrepro.experiments.episode import LineSource, run_episode

    world = fr3_world
    world.reset(world.config.q0)
    controller = AdaptiveImpedanceController(AICParameters(), world.robot.torque_limits, world.robot.dt)
    run = run_episode(world, LineSource(nu=0.01, travel=0.005), controller, t_max=0.4)
    second_difference = np.abs(run.tau[102:] - 2 * run.tau[101:-1] + run.tau[100:-2])
    assert np.median(second_difference, axis=0).max() < 0.05 * 1000.0 * world.robot.dt
