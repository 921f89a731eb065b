"""The policy executor and the AIC on the simulated FR3 thread the ring along the bent demo rod (Secs. II-III)."""

import numpy as np
import pytest

from pitrepro.control import AICParameters
from pitrepro.experiments.wire import (WireScenario, demonstration, demonstration_policy, run_policy_on_rod,
                                      run_replay_on_rod)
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
    away on the straight part and the ring wedges where the bend starts, until the protective stop (measured:
    179 N at 0.156 of 0.35 m)."""
    stiff = run_policy_on_rod(policy, WireScenario(t_max=7.0), aic=AICParameters(k_os=200.0)).summary()
    assert stiff["contact_force_p99_N"] > 50.0
    weak = run_policy_on_rod(policy, WireScenario(t_max=7.0),
                             aic=AICParameters(k_os=200.0, d_o_min=[0.5] * 3, d_p_min=[20.0] * 3))
    assert weak.done_at is None and weak.summary()["arc_length_reached_m"] < 0.2
    assert weak.stopped is not None and weak.contact_force.max() > 150.0


def test_the_replayed_demonstration_works_only_where_it_was_demonstrated():
    """The predefined trajectory (stiff replay of the demonstrated poses) passes on the rod where it was recorded,
    without touching it; on the displaced rod it tears at the ring until the protective stop (measured: 339 N
    after 0.275 m), where the invariant policy passes (test above)."""
    demo = demonstration()
    home = run_replay_on_rod(demo, WireScenario())
    assert home.done_at is not None and home.summary()["arc_length_reached_m"] > home.rod_length - 3e-3
    assert home.contact_force.max() < 1.0
    moved = run_replay_on_rod(demo, WireScenario(rod_rotation_deg=(12.4, -15.5, 2.5)))
    assert moved.stopped is not None and moved.contact_force.max() > 150.0
    assert moved.done_at is None


def test_the_policy_follows_a_swaying_rod_with_far_lower_forces_than_the_replay(policy):
    """The rod swings ±6° about its clamp (period 3 s) during the run (measured p99: policy 3.3 N, replay 44 N)."""
    scenario = WireScenario(sway_amplitude_deg=6.0)
    invariant = run_policy_on_rod(policy, scenario).summary()
    replay = run_replay_on_rod(demonstration(), scenario).summary()
    assert invariant["done_at_s"] is not None and invariant["arc_length_reached_m"] > 0.34
    assert invariant["contact_force_p99_N"] < 5.0
    assert replay["contact_force_p99_N"] > 5 * invariant["contact_force_p99_N"]


def test_wire_scenario_rejects_bad_parameters():
    with pytest.raises(ValueError, match="rod_rotation_deg"):
        WireScenario(rod_rotation_deg=(0.0, 90.0, 0.0))
    with pytest.raises(ValueError, match="t_max"):
        WireScenario(t_max=0.0)
    with pytest.raises(ValueError, match="sway_axis"):
        WireScenario(sway_amplitude_deg=3.0, sway_axis=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="sway_amplitude_deg"):
        WireScenario(sway_amplitude_deg=45.0)
