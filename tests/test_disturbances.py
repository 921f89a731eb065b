"""Operator disturbances: amplitude, speed cap, band limit, determinism, exact derivatives, bad input."""

import math

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.experiments.disturbances import (BandLimitedSignal, OperatorMotion, Sinusoid, Static,
                                               left_jacobian)

SEEDS = [0, 1, 2, 3, 4]


def _angles_deg(r):
    return np.degrees(np.linalg.norm(r, axis=-1))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("amplitude", [3.0, 12.0, 40.0])
def test_operator_peak_angle_is_the_amplitude(seed, amplitude):
    motion = OperatorMotion(amplitude, rng=seed)
    t = np.linspace(0.0, 3 * motion.rotation.period, 30001)
    angles = _angles_deg(motion.rotation_vector(t))
    assert angles.max() <= amplitude * (1.0 + 1e-9)
    assert angles.max() >= 0.99 * amplitude  # the peak is reached (sampled at 3 ms)
    # the motion starts at rest at the placed pose
    assert np.allclose(motion.rotation_vector(0.0), 0.0)
    assert np.allclose(motion.angular_velocity(0.0), 0.0)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("amplitude, cap", [(12.0, 30.0), (15.0, 10.0), (40.0, 30.0)])
def test_operator_speed_cap(seed, amplitude, cap):
    motion = OperatorMotion(amplitude, speed_cap_deg=cap, rng=seed)
    t = np.linspace(0.0, motion.rotation.fade_in + motion.rotation.period, 40001)
    speed = np.degrees(np.linalg.norm(motion.angular_velocity(t), axis=1))
    assert speed.max() <= cap * (1.0 + 1e-6)
    # a 40 deg motion below 0.5 Hz is faster than 30 deg/s unless slowed down: the cap then binds exactly
    if amplitude == 40.0:
        assert motion.rotation.rate < 1.0
        assert speed.max() >= 0.99 * cap


@pytest.mark.parametrize("seed", SEEDS)
def test_operator_spectrum_below_bandwidth(seed):
    bandwidth = 0.5
    motion = OperatorMotion(12.0, bandwidth=bandwidth, rng=seed, translation_amplitude=0.01)
    n = 4096
    period = motion.rotation.period
    t = motion.rotation.fade_in + np.arange(n) * period / n  # one period after the fade-in
    freq = np.fft.rfftfreq(n, d=period / n)
    for signal in (motion.rotation_vector(t), motion.translation(t)):
        power = np.abs(np.fft.rfft(signal, axis=0)) ** 2
        above = power[freq > bandwidth + 1e-9].sum()
        assert above <= 1e-12 * power.sum()
        assert power[(freq > 0) & (freq <= bandwidth)].sum() > 0.99 * power.sum()


def test_operator_same_seed_same_motion():
    t = np.linspace(0.0, 20.0, 2001)
    a = OperatorMotion(9.0, rng=11, translation_amplitude=0.02)
    b = OperatorMotion(9.0, rng=np.random.default_rng(11), translation_amplitude=0.02)
    c = OperatorMotion(9.0, rng=12, translation_amplitude=0.02)
    assert np.array_equal(a.rotation_vector(t), b.rotation_vector(t))
    assert np.array_equal(a.translation(t), b.translation(t))
    assert not np.allclose(a.rotation_vector(t), c.rotation_vector(t))


@pytest.mark.parametrize("motion", [OperatorMotion(12.0, rng=5, translation_amplitude=0.01),
                                    OperatorMotion(60.0, speed_cap_deg=30.0, rng=6),
                                    Sinusoid(10.0, period=2.0, axis=(1.0, 2.0, 2.0), phase=0.3),
                                    Static((3.0, -4.0, 1.0), (0.01, 0.0, 0.0))],
                         ids=["operator", "operator-capped", "sinusoid", "static"])
def test_derivatives_match_finite_differences(motion):
    """ω from R(t+h) R(t-h)ᵀ = exp(2h [ω]×), the translation rate from central differences; scalar == vector."""
    h = 1e-5
    t = np.linspace(0.05, 12.0, 37)
    q_plus, q_minus = motion.quaternion(t + h), motion.quaternion(t - h)
    omega_fd = Q.to_rotation_vector(Q.multiply(q_plus, Q.conjugate(q_minus))) / (2 * h)
    omega = motion.angular_velocity(t)
    assert np.allclose(omega, omega_fd, atol=1e-7 * max(1.0, np.abs(omega).max()))
    v_fd = (motion.translation(t + h) - motion.translation(t - h)) / (2 * h)
    assert np.allclose(motion.velocity(t), v_fd, atol=1e-8)
    for k in (0, 17, 36):
        r, w = motion.state(float(t[k]))
        assert r.shape == (3,) and np.allclose(r, motion.rotation_vector(t)[k], atol=1e-15)
        assert np.allclose(w, omega[k], atol=1e-15)


def test_rotation_vector_rate_differs_from_angular_velocity_off_a_fixed_axis():
    motion = OperatorMotion(40.0, rng=8)
    t = np.linspace(3.0, 10.0, 50)
    dr_fd = (motion.rotation_vector(t + 1e-6) - motion.rotation_vector(t - 1e-6)) / 2e-6
    assert np.allclose(motion.rotation_vector_rate(t), dr_fd, atol=1e-7)
    assert not np.allclose(motion.rotation_vector_rate(t), motion.angular_velocity(t), atol=1e-3)
    # |ω| <= |ṙ|: the left Jacobian never amplifies
    assert np.all(np.linalg.norm(motion.angular_velocity(t), axis=1)
                  <= np.linalg.norm(motion.rotation_vector_rate(t), axis=1) + 1e-12)


def test_left_jacobian_small_angle_branch_is_continuous():
    rng = np.random.default_rng(0)
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    inside, outside = left_jacobian(0.99e-4 * axis), left_jacobian(1.01e-4 * axis)
    assert np.allclose(inside, outside, atol=1e-5)
    assert np.allclose(left_jacobian(np.zeros(3)), np.eye(3))


def test_axes_restrict_the_motion():
    motion = OperatorMotion(10.0, rng=2, axes=(0.0, 0.0, 1.0))
    r = motion.rotation_vector(np.linspace(0.0, 30.0, 301))
    assert np.all(r[:, :2] == 0.0) and np.abs(r[:, 2]).max() > 0.0


def test_zero_amplitude_is_at_rest():
    motion = OperatorMotion(0.0, rng=1)
    t = np.linspace(0.0, 5.0, 11)
    assert np.all(motion.rotation_vector(t) == 0.0) and np.all(motion.angular_velocity(t) == 0.0)
    assert np.all(motion.state(2.5)[1] == 0.0)


def test_static_and_sinusoid_values():
    static = Static((0.0, 0.0, 6.0), translation=(0.0, 0.01, 0.0))
    assert np.allclose(static.rotation_vector(3.0), [0.0, 0.0, math.radians(6.0)])
    assert static.translation(np.zeros(4)).shape == (4, 3)
    sway = Sinusoid(6.0, period=4.0, axis=(0.0, 0.0, 2.0))
    assert np.allclose(sway.rotation_vector(1.0), [0.0, 0.0, math.radians(6.0)])  # a quarter period
    assert np.allclose(_angles_deg(sway.rotation_vector(np.linspace(0, 8, 8001))).max(), 6.0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(amplitude_deg=-1.0), "amplitude_deg"),
    (dict(amplitude_deg=float("nan")), "amplitude_deg"),
    (dict(amplitude_deg=200.0), "amplitude_deg"),
    (dict(amplitude_deg=5.0, bandwidth=0.0), "bandwidth"),
    (dict(amplitude_deg=5.0, bandwidth=float("nan")), "bandwidth"),
    (dict(amplitude_deg=5.0, speed_cap_deg=0.0), "speed_cap_deg"),
    (dict(amplitude_deg=5.0, speed_cap_deg=-3.0), "speed_cap_deg"),
    (dict(amplitude_deg=5.0, axes=(0.0, 0.0, 0.0)), "axes"),
    (dict(amplitude_deg=5.0, translation_amplitude=-0.1), "amplitude"),
])
def test_operator_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        OperatorMotion(rng=0, **kwargs)


def test_bad_input_elsewhere():
    with pytest.raises(ValueError, match="amplitude_deg"):
        Sinusoid(float("nan"))
    with pytest.raises(ValueError, match="period"):
        Sinusoid(5.0, period=0.0)
    with pytest.raises(ValueError, match="axis"):
        Sinusoid(5.0, axis=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="rotation_deg"):
        Static((float("nan"), 0.0, 0.0))
    with pytest.raises(ValueError, match="t must be finite"):
        OperatorMotion(5.0, rng=0).rotation_vector(float("inf"))
    with pytest.raises(ValueError, match="t must be finite"):
        OperatorMotion(5.0, rng=0).state(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="speed_cap"):
        BandLimitedSignal(1.0, 0.5, 0.0)
