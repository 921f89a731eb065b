"""The ring-on-wire experiment (Sec. V): the episode runner's wire scenario on the simulated FR3."""

import math

import numpy as np
import pytest

from helpers import dask_executor
from pitrepro.control import AICParameters
from pitrepro.experiments import wire
from pitrepro.experiments.wire import (CONDITIONS, WireScenario, demonstration, demonstration_policy,
                                       run_policy_on_rod, run_replay_on_rod, run_trial, trial_scenario)
from pitrepro.sim import fr3
from pitrepro.wire import Line, Wire

pytestmark = pytest.mark.slow  # closed-loop trials, notebooks or a browser: not in the quick tier

PLAIN = dict(thread=False)  # the slide alone: a rod without a thread, the demonstration without the screw

# Statistics of the committed full-mode sweep, figures/wire_success_vs_disturbance.csv (50 seeds per condition and
# amplitude, the threaded rod, the seeded 2 mm / 2 deg placement error). A trial of ``run_condition`` is the row of
# that table with the same condition, amplitude and seed, bit for bit; the bounds below hold the whole cell.
#: condition (d), 12 deg operator: largest p99 contact force during the slide (before the thread engages), N
SLIDE_P99_MAX_D12 = 10.5
#: condition (d), 12 deg operator: largest p99 contact force over the whole trial, N
P99_MAX_D12 = 16.8
#: condition (d), 12 deg operator: largest |screw error| (executed turn minus the demonstrated half turn), deg
SCREW_ERROR_MAX_D12 = 18.9
#: condition (d), static rod: largest |screw error|, deg
SCREW_ERROR_MAX_D0 = 2.1
#: condition (b) (= (c) at 0 deg), static rod: largest |screw error| of the seated trials, deg
SCREW_ERROR_MAX_B0 = 7.8
#: condition (a), static rod: largest contact-force peak during the slide, N
SLIDE_PEAK_MAX_A0 = 32.8
#: condition (b) (= (c) at 0 deg): share seated, 21 of 50, Wilson 95 % interval 0.29-0.56
SEATED_B0_WILSON_HIGH = 0.56
#: stiff replay (a) against the replay with the AIC (b) on the same seed, static rod: the share of the 50 seeds on
#: which the ratio of their slide p99 contact forces is below 1.2 (median ratio 2.1, smallest 0.89)
STIFF_OVER_AIC_RATIO_BELOW_1_2 = 0.06


def _placement_reach(length):
    """How far the seeded placement error can move a point ``length`` from the clamp, m: the clamp's shift plus the
    chord of the rotation about it (:class:`pitrepro.experiments.wire.TrialSettings`)."""
    settings = wire.TrialSettings()
    return 1e-3 * settings.placement_mm + 2.0 * length * math.sin(math.radians(settings.placement_deg) / 2.0)


@pytest.fixture(scope="module")
def slide_policy():
    return demonstration_policy(screw=False)


def test_invariant_policy_threads_the_ring_along_a_displaced_rod(slide_policy):
    """Rod rotated by 20° about its clamp (a rigid motion the policy never saw): the ring reaches the rod's end
    no later than the demonstration did. The demonstrated slide (:data:`~pitrepro.experiments.wire.SLIDE_DURATION`)
    arrives at the end with zero speed, and a plain rod counts as done ``end_tolerance`` before it: a policy that
    moves along the rod at the demonstrated speed gets there before the slide's duration, one whose phase runs
    ahead of the ring on the bend (equal weights in the executor's least squares) after it. The slide's time
    varies little from seed to seed (the sweep's static condition (d): 0.3 s from the fastest to the slowest of
    50 seeds, screw included). The contact force stays a factor 2 below the protective stop in 99 % of the
    samples; the stiff replay on the same rod reaches that stop (next test). The ring on its bracket, the hand
    pointing along the rod, presses on the bend harder than on the sweep's nearly undisplaced rods."""
    scenario = WireScenario(rod_rotation_deg=(12.4, -15.5, 2.5), t_max=7.0, **PLAIN)
    run = run_policy_on_rod(slide_policy, scenario)
    summary = run.summary()
    assert summary["success"], summary["failure"]
    assert summary["time_to_seat_s"] < wire.SLIDE_DURATION
    assert summary["arc_length_reached_m"] >= summary["rod_length_m"] - scenario.end_tolerance
    assert summary["contact_force_p99_N"] < 0.5 * scenario.force_limit
    assert np.all(np.abs(run.tau) <= fr3.TORQUE_LIMITS + 1e-12)


def test_the_replayed_demonstration_works_only_where_it_was_demonstrated():
    """The stiff replay passes on the rod where it was recorded, pressing no harder than the sweep's stiff
    replays with a placement error do at worst (:data:`SLIDE_PEAK_MAX_A0`: without that error the replayed path is
    the rod's own centre line). The rotation of 20° about the clamp moves the rod's end 9 cm away from the
    replayed end (at most ``2 r sin(10°)``, 11 cm, for the end ``r`` = 32 cm from the clamp): the stiff spring
    (2000 N/m) would pull the ring with about 190 N there, beyond the protective stop (150 N), so the run ends at
    that stop or the arm, pulling against the rod's hold, diverges."""
    demo = demonstration(screw=False)
    home = run_replay_on_rod(demo, WireScenario(t_max=7.0, **PLAIN)).summary()
    assert home["success"] and home["contact_force_peak_N"] < SLIDE_PEAK_MAX_A0
    moved = run_replay_on_rod(demo, WireScenario(rod_rotation_deg=(12.4, -15.5, 2.5), t_max=7.0, **PLAIN))
    assert not moved.summary()["success"]
    assert moved.ended.startswith(("protective stop", "simulation diverged"))


def test_replay_with_the_aic_is_driven_by_the_demonstrations_invariances():
    """Eqs. 31-33 give zero stiffness for ν = ω = 0: a replay that sends no invariances never moves the ring (it
    moves less than the stop rule's stall distance); with the demonstration's own ν, ω at the replayed sample it
    slides along the rod (condition b), at least half as far as the demonstration in the same time, its stiffness
    along the tangent at the bound ``k_p_max`` (``k_ps ν`` exceeds it at the demonstrated speed)."""
    demo = demonstration(screw=False)
    scenario = WireScenario(t_max=3.0, **PLAIN)
    still = run_replay_on_rod(demo, scenario, AICParameters(), invariances=False)
    driven = run_replay_on_rod(demo, scenario, AICParameters(), invariances=True)
    k = min(int(round(driven.t[-1] / demo.dt)), len(demo.positions) - 1)
    demonstrated = np.linalg.norm(np.diff(demo.positions[:k + 1], axis=0), axis=1).sum()
    assert still.measurements["arc_length"][-1] < scenario.stall_distance
    assert driven.measurements["arc_length"][-1] > 0.5 * demonstrated
    np.testing.assert_array_equal(still.stiffness[:, 0], 0.0)
    aic = AICParameters()
    mean_speed = demonstrated / driven.t[-1]  # the peak speed is above the mean: k_ps ν reaches the bound
    assert aic.k_ps * mean_speed > aic.k_p_max[0]
    assert driven.stiffness[:, 0].max() == aic.k_p_max[0]


def test_the_demonstrated_screw_catches_the_thread():
    """The policy of the full demonstration (slide, press onto the thread, screw) brings the ring onto the
    thread: the thread engages at its first flank, past the chamfer and within the capture window after it, the
    ring's axis inside the lead-in's capture angle (the thread model's own limits: :data:`~pitrepro.experiments.
    wire.LEAD_IN`, ``CAPTURE_WINDOW``, ``CAPTURE_ANGLE``; on the bent rod the ring arrives tilted by up to about
    20°), while the executor holds the phase at the demonstration's rest (the guard) and presses on.
    (Engagement itself guarantees the advance is past the chamfer.)"""
    demo, policy = wire._default_demo(7)
    params = wire.executor_params(policy)
    assert len(params.guards) == 1
    run = run_policy_on_rod(policy, WireScenario(t_max=5.5), executor=params)
    engaged = run.measurements["engaged"]
    assert engaged.any()
    first = int(np.argmax(engaged))
    assert run.measurements["misalignment_deg"][first] < math.degrees(wire.CAPTURE_ANGLE)
    assert run.measurements["advance"][first] < wire.LEAD_IN + wire.CAPTURE_WINDOW
    i = int(np.searchsorted(run.t, run.measurements["t"][first]))
    assert run.phase[i] <= params.guards[0]  # the screw has not started: the phase waits at the guard


def test_trial_scenarios_follow_the_conditions():
    """Same seed, same placement error; the operator moves the rod in the moving conditions only at a nonzero
    amplitude (its peak over the motion's repeat period); the displaced condition rotates the rod by the amplitude."""
    base = trial_scenario("policy_aic_moving", 0.0, 3)
    moving = trial_scenario("policy_aic_moving", 6.0, 3)
    displaced = trial_scenario("policy_aic_displaced", 10.0, 3)
    assert base.operator is None and moving.operator is not None and displaced.operator is None
    assert base.rod_rotation_deg == moving.rod_rotation_deg and base.rod_translation == moving.rod_translation
    assert np.linalg.norm(base.rod_rotation_deg) == pytest.approx(2.0)
    assert np.linalg.norm(base.rod_translation) == pytest.approx(2e-3)
    assert 8.0 <= np.linalg.norm(displaced.rod_rotation_deg) <= 12.0
    peak = max(np.linalg.norm(moving.operator.rotation_vector(t)) for t in np.linspace(0, 40.0, 4001))
    assert math.degrees(peak) == pytest.approx(6.0, rel=0.05)
    other = trial_scenario("policy_aic_moving", 0.0, 4)
    assert other.rod_rotation_deg != base.rod_rotation_deg


def test_wire_scenario_and_trials_reject_bad_input():
    with pytest.raises(ValueError, match="rod_rotation_deg"):
        WireScenario(rod_rotation_deg=(0.0, 90.0, 0.0))
    with pytest.raises(ValueError, match="t_max"):
        WireScenario(t_max=0.0)
    with pytest.raises(ValueError, match="t_max"):
        WireScenario(t_max=float("nan"))
    with pytest.raises(ValueError, match="sway_axis"):
        WireScenario(sway_amplitude_deg=3.0, sway_axis=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="sway_amplitude_deg"):
        WireScenario(sway_amplitude_deg=45.0)
    with pytest.raises(ValueError, match="rod"):
        WireScenario(wire=Wire([Line(0.01)]))  # shorter than its thread
    with pytest.raises(ValueError, match="rod"):
        WireScenario(wire=Wire([Line(0.2)], position=(np.nan, 0.0, 0.0)))
    with pytest.raises(ValueError, match="operator"):
        WireScenario(operator=object())
    with pytest.raises(ValueError, match="condition"):
        run_trial("nonsense", 0.0, 0)
    for amplitude in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="amplitude_deg"):
            run_trial("policy_aic_moving", amplitude, 0)
    assert len(CONDITIONS) == 5


def _plain(condition, amplitude, seed):
    """A trial scenario of ``condition`` on the plain rod (no thread; the slide of the demonstration)."""
    import dataclasses

    return dataclasses.replace(trial_scenario(condition, amplitude, seed), thread=False, t_max=7.0)


def test_the_policy_follows_the_operator_to_the_rods_end(slide_policy):
    """Condition (d) on the plain rod, the operator turning it by up to 12°: the ring reaches the end (the slide
    reached the end on all 50 seeds of the sweep's cell, whose one failure came at the thread), its p99 contact
    force within the largest of that cell's slides (:data:`SLIDE_P99_MAX_D12`) plus a quarter."""
    scenario = _plain("policy_aic_moving", 12.0, 2)
    run = run_policy_on_rod(slide_policy, scenario, seed=2).summary()
    assert run["success"], run["failure"]
    assert run["contact_force_p99_N"] < 1.25 * SLIDE_P99_MAX_D12


def test_replay_stiff_presses_harder_than_replay_with_the_aic():
    """Conditions (a) and (b) on the plain rod placed with the small teaching-to-execution error, over a few
    seeds: both slide the ring along the rod to within the placement error's reach of its end (the replayed end
    is moved by at most the clamp's shift plus the rotation's chord, :func:`_placement_reach`; a replay may end
    that short, so reaching the end itself is not certain), and the stiff replay presses harder: in the sweep the
    stiff slide's p99 is twice the compliant one's on the median seed, but below 1.2 times it on 3 seeds in 50
    (:data:`STIFF_OVER_AIC_RATIO_BELOW_1_2`) and below it on one: the median ratio over three seeds is above 1.2
    but for a chance of 3 p² - 2 p³ = 1 % at that rate p."""
    demo = demonstration(screw=False)
    ratios = []
    for seed in (1, 2, 3):
        scenario = _plain("replay", 0.0, seed)
        stiff = run_replay_on_rod(demo, scenario, AICParameters(variable_stiffness=False), seed=seed).summary()
        compliant = run_replay_on_rod(demo, scenario, AICParameters(), seed=seed, invariances=True).summary()
        for run in (stiff, compliant):
            assert run["arc_length_reached_m"] > run["rod_length_m"] - _placement_reach(run["rod_length_m"])
            assert run["failure"] is None or run["failure"].startswith("command ended"), run["failure"]
        ratios.append(stiff["contact_force_p99_N"] / compliant["contact_force_p99_N"])
    p = STIFF_OVER_AIC_RATIO_BELOW_1_2
    assert 3 * p ** 2 - 2 * p ** 3 < 0.011
    assert np.median(ratios) > 1.2


def test_the_policy_seats_the_ring_with_the_demonstrated_half_turn_and_the_moved_replay_does_not_tear_at_it():
    """Condition (d) on the static rod (seed 0; the sweep's cell seated all 50 seeds) seats the ring, the executed
    turn about the rod within 5x the cell's largest error (:data:`SCREW_ERROR_MAX_D0`) of the demonstrated half
    turn, and the ring's place on the helix (turns from the thread zone's start, the chamfer's 0.1 turn included)
    is the half turn from the flank: seated means within ``SEAT_TOLERANCE`` of the end stop (0.02 turn at the
    pitch), and the press on the stop tightens it past the stop only elastically (the sweep's 50 seeds ended at
    most 0.006 turn past it); joint 7 inside its limits with room left. The replay with the AIC under a 12°
    operator (c, seed 0) seats on 76 % of the sweep's seeds (Wilson 63-86 %), so one seed's outcome is not
    certain; certain on all 50 is that it never tears at the ring: it either seats or ends short of the end when
    its command ends, without a protective stop, its contact force below half the stop's limit."""
    d = wire.run_condition("policy_aic_moving", 0.0, 0)
    summary = d.summary()
    assert summary["success"], summary["failure"]
    assert abs(summary["screw_error_deg"]) < 5.0 * SCREW_ERROR_MAX_D0
    seated_turns = wire.THREAD_TURNS + wire.LEAD_IN / wire.THREAD_PITCH
    assert summary["screw_turns"] == pytest.approx(seated_turns, abs=wire.SEAT_TOLERANCE / wire.THREAD_PITCH)
    margin = min(d.q[:, 6].min() - fr3.JOINT_LIMITS_LOWER[6], fr3.JOINT_LIMITS_UPPER[6] - d.q[:, 6].max())
    assert margin > 0.5
    c = wire.run_condition("replay_aic_moving", 12.0, 0).summary()
    assert c["failure"] is None or c["failure"].startswith("command ended"), c["failure"]
    assert c["contact_force_peak_N"] < 0.5 * wire.WireScenario().force_limit


def test_the_replay_with_the_aic_seats_only_on_the_rod_where_it_was_taught():
    """Condition (b) on the rod exactly at its taught pose seats the ring, the executed turn within the largest
    error of the sweep's seated replays with the AIC plus 2° (:data:`SCREW_ERROR_MAX_B0`: they under-screw by a
    few degrees). With the seeded 2 mm / 2° placement error it seats on only 21 of the sweep's 50 seeds (Wilson
    29-56 %): one seed's outcome is not certain, but over eight seeds at least one ends short of the end (if its
    rate were the interval's upper end, all eight would seat with probability 0.56^8 = 1 %), and none is
    stopped or diverges."""
    demo, _ = wire._default_demo(7)
    home = run_replay_on_rod(demo, WireScenario(t_max=float(demo.t[-1]) + 4.0), AICParameters(),
                             invariances=True).summary()
    assert home["success"], home["failure"]
    assert abs(home["screw_error_deg"]) < SCREW_ERROR_MAX_B0 + 2.0
    rows = [run_trial("replay_aic", 0.0, seed) for seed in range(8)]  # in this process: its demonstration is cached
    assert len(rows) == 8 and SEATED_B0_WILSON_HIGH ** 8 < 0.011
    assert not all(row["success"] for row in rows)
    assert all(row["success"] or str(row["failure"]).startswith("command ended") for row in rows)


def _step(t, arc=0.1, engaged=False, seated=False, done_at=None, force=0.0):
    from pitrepro.experiments.episode import Step

    m = {"arc_length": arc, "engaged": engaged, "seated": seated}
    return Step(int(round(t * 1e3)), t, done_at is not None, done_at, force, m)


def test_the_stop_rule_stuck_hold_and_protective_stop():
    """Stuck: off the thread and no millimetre gained along the rod for ``stall_time``; never while on the
    thread. A seated ring is judged ``hold`` s after the command ended (at once on a plain rod); an unseated one
    ``linger`` s after; a contact force above the limit stops at once."""
    scenario = WireScenario()
    rule = wire.stop_rule(scenario, 0.35)
    times = np.arange(0.0, scenario.stall_time + 0.5, 0.01)
    reasons = [rule(_step(t, arc=0.1 + 1e-4 * min(t, 1.0))) for t in times]
    first = next(i for i, r in enumerate(reasons) if r)
    assert reasons[first].startswith("stuck") and "249.9 mm before the end" in reasons[first]
    assert times[first] == pytest.approx(scenario.stall_time, abs=0.02)
    on_thread = wire.stop_rule(scenario, 0.35)
    assert not any(on_thread(_step(t, engaged=True)) for t in times)
    seated = wire.stop_rule(scenario, 0.35)
    assert seated(_step(5.0, seated=True)) is None  # the command has not ended: the screw may go on
    assert seated(_step(5.0 + 0.5 * scenario.hold, seated=True, done_at=5.0)) is None
    assert seated(_step(5.0 + scenario.hold + 1e-6, seated=True, done_at=5.0)) == "seated"
    assert seated(_step(5.0 + scenario.linger + 0.01, done_at=5.0)) == "command ended"
    plain = wire.stop_rule(WireScenario(thread=False), 0.35)
    assert plain(_step(2.0, seated=True)) == "seated"
    # the protective stop is the runner's (on the filtered force), not the rule's: a single period above the limit
    assert wire.stop_rule(scenario, 0.35)(_step(1.0, force=scenario.force_limit + 1.0)) is None
    assert [wire.failure_kind(f) for f in (None, "stuck: x", "command ended 3 mm before", "SimulationDiverged: x",
                                           "simulation diverged: y", "torque limit", "?")] == \
        [None, "stuck", "short of the end", "diverged", "diverged", "torque limit", "other"]


def test_stop_rule_settings_reject_bad_input():
    for name in ("hold", "stall_time", "stall_distance", "linger"):
        with pytest.raises(ValueError, match=name):
            WireScenario(**{name: -1.0})
    with pytest.raises(ValueError, match="hold"):
        WireScenario(hold=2.0, linger=1.0)
    for length in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="length"):
            wire.stop_rule(WireScenario(), length)


def test_the_policy_seats_the_ring_while_the_operator_moves_the_rod():
    """Condition (d) on the threaded rod under a 12° operator, seed 9: a seed outside 0-7, on which the wire
    executor's translation weight was chosen by hand (measured on seed 9 with the plain executor, no guard: its
    phase reached the rest 6.4 mm short of the thread's flank). The phase waits at the guard while the ring
    slides on to the flank: when the phase leaves the guard the ring is on the thread. Then the ring is seated
    (the sweep's cell seated 49 of 50 seeds, this one among them), the executed turn and the p99 contact force
    within the cell's largest (:data:`SCREW_ERROR_MAX_D12`, :data:`P99_MAX_D12`) plus a quarter."""
    run = wire.run_condition("policy_aic_moving", 12.0, 9)
    summary = run.summary()
    assert summary["success"], summary["failure"]
    guard = wire.executor_params(wire._default_demo(7)[1]).guards[0]
    at_guard = np.flatnonzero(np.abs(run.phase - guard) <= 1e-12)
    assert len(at_guard) > 0
    m = run.measurements
    left = np.searchsorted(m["t"], run.t[at_guard[-1]])  # the first measurement once the phase left the guard
    assert m["engaged"][min(left, len(m["t"]) - 1)]
    assert abs(summary["screw_error_deg"]) < 1.25 * SCREW_ERROR_MAX_D12
    assert summary["contact_force_p99_N"] < 1.25 * P99_MAX_D12
    # the thread's forces are external, not contacts: reported beside the contact force; a seated ring was pressed
    # onto the flank and the end stop (the smallest peak over the sweep's 300 trials of condition (d) is 6.2 N)
    forces = np.abs(run.measurements["thread_force"])
    assert summary["thread_force_peak_N"] == forces.max() > 1.0


def test_real_trials_give_the_same_table_on_the_process_pool_and_on_dask():
    """The sweep's own pool and dask's workers both compute on one BLAS thread (``one_thread_per_worker``; dask's
    nanny sets the thread variables to 1), so a real trial's numbers agree bit for bit between them: with the
    pool's workers on numpy's default of one BLAS thread per core they did not (a threaded matrix product rounds
    differently, and the policy's tables moved in their last bits)."""
    from pitrepro.experiments import sweep

    def timeless(rows):
        return [{k: v for k, v in row.items() if not k.startswith("real_time_factor")} for row in rows]

    pool = sweep.run_sweep(run_trial, ["policy_aic_moving"], [6.0], 2, max_workers=2, progress=False)
    with dask_executor() as executor:
        on_dask = sweep.run_sweep(run_trial, ["policy_aic_moving"], [6.0], 2, executor=executor, progress=False)
    assert all(row["success"] for row in pool)
    assert timeless(pool) == timeless(on_dask)


def test_seeds_amplitudes_placements_and_the_bushing_are_checked_before_a_run():
    """Bad input is refused with a ValueError naming the field, before any world is built."""
    from pitrepro.sim.bushing import BushingSpec

    for seed in (-1, 1.5, True, "0", None):
        for call in (lambda: trial_scenario("replay", 0.0, seed), lambda: run_trial("replay", 0.0, seed),
                     lambda: wire.build_world(WireScenario(), seed)):
            with pytest.raises(ValueError, match="seed"):
                call()
    with pytest.raises(ValueError, match="amplitude_deg"):
        trial_scenario("policy_aic_moving", wire.MAX_AMPLITUDE_DEG + 1.0, 0)
    from pitrepro.experiments.disturbances import OperatorMotion

    with pytest.raises(ValueError, match="operator.amplitude_deg"):
        WireScenario(operator=OperatorMotion(wire.MAX_AMPLITUDE_DEG + 5.0, rng=np.random.default_rng(0)))
    for name in ("placement_deg", "placement_mm", "extra_time", "bandwidth", "speed_cap_deg"):
        with pytest.raises(ValueError, match=name):
            wire.TrialSettings(**{name: -1.0})
    with pytest.raises(ValueError, match="demo_seed"):
        wire.TrialSettings(demo_seed=-3)
    for field, value in (("length", -0.015), ("clearance", -1e-4), ("friction", -0.3)):
        with pytest.raises(ValueError, match=field):
            WireScenario(bushing=BushingSpec(**{field: value}))
    with pytest.raises(ValueError, match="clearance"):  # a bore wider than the rod: no bearing at all
        WireScenario(bushing=BushingSpec(length=0.02, clearance=0.0055))
    with pytest.raises(ValueError, match="bushing"):
        WireScenario(bushing="tight")


def _measured(arcs, normal, contacts, offset, dt=0.01):
    from types import SimpleNamespace

    n = len(arcs)
    m = {"t": dt * np.arange(n), "arc_length": np.asarray(arcs, float), "bushing_normal": np.asarray(normal, float),
         "bushing_contacts": np.asarray(contacts, float), "bushing_offset": np.asarray(offset, float)}
    return SimpleNamespace(measurements=m, info={"bends": [(0.15, 0.35)]})


def test_the_mechanism_says_where_and_why_a_run_ended():
    """Wedged: stalled in two-point contact with the bore's normal forces above WEDGE_FORCE and not falling; a
    stall with the bearing only resting is not; off the rod is "left the rod"; the arc decides "in the bend"."""
    scenario = WireScenario()
    stall = 400  # 4 s of measurements at 10 ms
    arcs = np.concatenate([np.linspace(0.0, 0.2, 300), np.full(stall, 0.2)])
    rising = np.concatenate([np.zeros(300), np.linspace(20.0, 200.0, stall)])
    wedged = wire.mechanism(_measured(arcs, rising, np.full(700, 2), np.full(700, 1e-4)), scenario, "stuck: x")
    assert wedged == {"where_m": pytest.approx(0.2), "in_bend": True, "why": "wedged"}
    resting = wire.mechanism(_measured(arcs, np.full(700, 2.0), np.full(700, 1), np.full(700, 1e-4)), scenario,
                             "stuck: x")
    assert resting["why"] == "stalled"
    falling = wire.mechanism(_measured(arcs, rising[::-1], np.full(700, 2), np.full(700, 1e-4)), scenario,
                             "stuck: x")
    assert falling["why"] == "stalled"
    straight = np.concatenate([np.linspace(0.0, 0.1, 300), np.full(stall, 0.1)])
    off = wire.mechanism(_measured(straight, rising, np.full(700, 0), np.full(700, 0.02)), scenario, "stuck: x")
    assert off == {"where_m": pytest.approx(0.1), "in_bend": False, "why": "left the rod"}
    assert wire.mechanism(_measured(arcs, rising, np.full(700, 2), np.full(700, 1e-4)), scenario,
                          "protective stop: 160 N")["why"] == "protective stop"
    assert wire.mechanism(_measured(arcs, rising, np.full(700, 2), np.full(700, 1e-4)), scenario, None)["why"] == \
        "seated"
    assert wire.bends(wire.wire_rod()) == [(pytest.approx(0.15), pytest.approx(0.35))]


def test_with_the_bushing_the_stiff_replay_on_the_taught_rod_stops_in_the_bend_and_reports_every_force():
    """Condition (a) with the ring a bushing (15 mm long, 0.125 mm radial play: it passes the 0.15 m bend free,
    ``c >= L^2 / 16 R``), on the rod at its taught pose: the run does not seat, it ends in the bend, and the
    contact force it reports is the bushing's (the ring's capsules no longer touch the rod: without the law's
    force the reported contact force would be zero)."""
    from pitrepro.sim.bushing import BushingSpec

    settings = wire.TrialSettings(placement_deg=0.0, placement_mm=0.0, bushing=BushingSpec())
    run = wire.run_condition("replay", 0.0, 0, settings)
    outcome = run.outcome
    assert not outcome["success"]
    assert outcome["mechanism_in_bend"] and outcome["mechanism_why"] in ("wedged", "protective stop")
    assert run.contact_force.max() > 10.0


def test_a_divergence_ends_the_run_as_a_named_failure_and_closes_its_world(monkeypatch):
    """A run whose physics blows up (here: a divergence bound below any real joint speed) is judged, not raised:
    its failure is ``diverged: ...`` of kind ``diverged``, and its PyBullet client is closed."""
    import pybullet as pb

    built = []
    original = wire.build_world

    def fragile(scenario, seed=0, visual_shapes=True):
        world, rod = original(scenario, seed, visual_shapes)
        world._divergence_factor, world._speed_bound = 1e-9, 1e-9  # any motion at all counts as divergence
        built.append(world)
        return world, rod

    monkeypatch.setattr(wire, "build_world", fragile)
    scenario = WireScenario(thread=False, t_max=0.5)
    run = run_policy_on_rod(demonstration_policy(screw=False), scenario)
    assert run.outcome["success"] is False
    assert run.outcome["failure"].startswith("diverged: ")
    assert wire.failure_kind(run.outcome["failure"]) == "diverged" and run.outcome["mechanism_why"] == "diverged"
    assert not pb.isConnected(built[0].client)


def test_the_jamming_map_draws_a_panel_per_condition_and_refuses_incomplete_rows():
    from pitrepro.plots import wire as plots

    rows = [{"condition": c, "clearance_mm": x, "friction": mu, "success": mu < 0.2, "mechanism_why": "wedged"}
            for c in ("replay", "replay_aic") for x in (0.125, 0.3) for mu in (0.1, 0.3)]
    fig = plots.jamming_map(rows, chosen=(0.125, 0.3))
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["replay", "replay_aic"]
    image = panels[0].images[0].get_array()
    np.testing.assert_array_equal(image, [[1.0, 1.0], [0.0, 0.0]])  # rows: friction 0.1, 0.3
    with pytest.raises(ValueError, match="friction"):
        plots.jamming_map([{"condition": "replay", "clearance_mm": 0.1, "success": True}])
    with pytest.raises(ValueError, match="empty"):
        plots.jamming_map([])


def test_the_jamming_map_refuses_a_bad_cell_before_any_run():
    """An unknown condition, a negative clearance, a friction coefficient that is not finite or a negative seed
    is a ValueError naming the field, raised before the pool runs anything (no pool is even started: the
    executor below would fail the test if it were used)."""

    class NoPool:
        def submit(self, *args, **kwargs):
            raise AssertionError("a run was started before the cells were checked")

    for kwargs, field in ((dict(conditions=("stiff",)), "conditions"), (dict(clearances=[-1e-4]), "clearance"),
                          (dict(frictions=[float("nan")]), "friction"), (dict(seed=-1), "seed")):
        arguments = dict(clearances=[1.25e-4], frictions=[0.3], executor=NoPool()) | kwargs
        with pytest.raises(ValueError, match=field):
            wire.jamming_map(**arguments)
