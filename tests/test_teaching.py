"""Kinesthetic teaching in simulation (pitrepro.experiments.teaching): a hand pulls the bearing along the rod."""

import numpy as np
import pytest

from pitrepro.experiments import teaching, wire
from pitrepro.experiments.teaching import TeachingParameters, hand_target, teach
from pitrepro.sim.bushing import BushingSpec

pytestmark = pytest.mark.slow  # closed-loop runs on the simulated FR3


def test_the_hands_target_wanders_pauses_and_differs_by_seed():
    """The target advances monotonically to the travel, holds still in its pauses, and another seed is another
    hand; the same seed is the same hand."""
    params = TeachingParameters(travel=0.2, pauses=2, pause_duration=0.3)
    s = hand_target(params)
    assert np.all(np.diff(s) >= 0.0) and s[-1] == pytest.approx(params.travel)
    still = np.diff(s) == 0.0
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]]))))[::2]
    assert np.sum(runs >= 0.3 / 1e-3 - 1) >= params.pauses  # the pauses (and the final rest)
    speed = np.diff(s)[~still] / 1e-3
    assert speed.max() <= params.speed * (1.0 + params.speed_variation) + 1e-9
    np.testing.assert_array_equal(s, hand_target(params))
    other = hand_target(TeachingParameters(travel=0.2, pauses=2, seed=1))
    assert s.size != other.size or np.any(s != other)


def test_a_taught_slide_follows_the_rod_inside_the_bearings_play():
    """The arm in gravity compensation, pulled by a hand of at most 20 N toward a point moving along the rod,
    carries the bearing past the start of the bend by more than its own length, never backwards: the bushing
    guides it, so the recorded TCP stays within the play plus the law's penetration under the hand's whole force
    of the rod's axis, and the hand never pulls harder than its cap. In the bend the bore carries normal forces
    above the hand's pull (a moment on the bearing: the arm's inertia turned by the bend)."""
    params = TeachingParameters(travel=0.2, speed=0.1, pauses=1, seed=2)
    demo, record = teach(params)
    assert demo.positions.shape == (record["target"].size, 3) and demo.dt == 1e-3
    hand = np.linalg.norm(record["hand_force"], axis=1)
    assert hand.max() <= params.max_force + 1e-9
    arc = record["arc_length"]
    bend = wire.bends(wire.wire_rod())[0][0]
    assert arc[-1] > bend + BushingSpec().length
    assert np.all(np.diff(arc) > -1e-4)  # it may rock inside its play, but it does not slide back
    in_bend = arc > bend
    assert record["normal"][in_bend].max() > hand[in_bend].max()
    rod = wire.wire_rod()
    samples = rod.point(np.linspace(0.0, rod.length, 3501))
    offset = np.array([np.min(np.linalg.norm(samples - p, axis=1)) for p in demo.positions[::20]])
    spec = BushingSpec()
    spacing = rod.length / 3500  # the samples' own error is at most half of it
    assert offset.max() < spec.clearance + 2.0 * params.max_force / spec.stiffness + 0.5 * spacing


def test_teaching_refuses_bad_input():
    for name, value in (("travel", 0.0), ("speed", -0.1), ("max_force", float("nan")), ("tremor", -1e-4),
                        ("speed_variation", 1.5), ("pauses", -1), ("seed", 1.5), ("seed", True)):
        with pytest.raises(ValueError, match=name):
            TeachingParameters(**{name: value})
    with pytest.raises(ValueError, match="tremor_frequency"):
        TeachingParameters(tremor_frequency=(12.0, 8.0))
    with pytest.raises(ValueError, match="bushing"):
        teach(TeachingParameters(), wire.WireScenario(thread=False))
    with pytest.raises(ValueError, match="params"):
        teach("hand")
    with pytest.raises(ValueError, match="travel"):
        teach(TeachingParameters(travel=1.0))
    assert teaching.TeachingParameters().max_force <= 20.0
