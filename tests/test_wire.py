"""The policy executor and the AIC on the simulated FR3 thread the ring along the bent demo rod (Secs. II-III)."""

import numpy as np
import pytest

from pitrepro.control import AICParameters
from pitrepro.experiments.wire import WireScenario, demonstration_policy, run_policy_on_rod
from pitrepro.sim import fr3


@pytest.fixture(scope="module")
def policy():
    return demonstration_policy()


@pytest.mark.parametrize("rotation", [(0.0, 0.0, 0.0), (12.4, -15.5, 2.5), (-11.8, 14.5, -7.2)])
def test_invariant_policy_threads_the_ring_along_a_displaced_rod(policy, rotation):
    """Rod rotated by up to 20° about its clamp: the ring reaches the end of the rod within the demonstration's
    5 s slide (measured: 4.57-4.58 s; the lag compensation keeps the phase a little ahead), pressing on it with a
    few newtons (measured over 7 rod poses: p99 1.9-2.9 N, peaks 15-26 N in brief impacts on the bend)."""
    run = run_policy_on_rod(policy, WireScenario(rod_rotation_deg=rotation))
    summary = run.summary()
    assert summary["done_at_s"] is not None and summary["done_at_s"] < 5.0
    assert summary["arc_length_reached_m"] > run.rod_length - 3e-3
    assert summary["contact_force_p99_N"] < 5.0
    assert summary["contact_force_peak_N"] < 40.0
    assert np.all(np.abs(run.tau) <= fr3.TORQUE_LIMITS + 1e-12)


def test_stiffer_rotation_or_weaker_damping_press_the_ring_onto_the_rod(policy):
    """Why the defaults are what they are (measured): ``k_os = 200`` makes the turning ring fight the rod on the
    bend (p99 124 N); with in addition the rotational and lateral damping floors of 0.5 and 20 the hand turns
    away on the straight part and the ring wedges where the bend starts (0.151 of 0.35 m)."""
    stiff = run_policy_on_rod(policy, WireScenario(t_max=7.0), aic=AICParameters(k_os=200.0)).summary()
    assert stiff["contact_force_p99_N"] > 50.0
    weak = run_policy_on_rod(policy, WireScenario(t_max=7.0),
                             aic=AICParameters(k_os=200.0, d_o_min=[0.5] * 3, d_p_min=[20.0] * 3))
    assert weak.done_at is None and weak.summary()["arc_length_reached_m"] < 0.2
    assert np.median(weak.contact_force[-1000:]) > 20.0


def test_wire_scenario_rejects_bad_parameters():
    with pytest.raises(ValueError, match="rod_rotation_deg"):
        WireScenario(rod_rotation_deg=(0.0, 90.0, 0.0))
    with pytest.raises(ValueError, match="t_max"):
        WireScenario(t_max=0.0)
