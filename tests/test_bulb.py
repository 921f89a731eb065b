"""Tests of the bayonet bulb (pitrepro.sim.bulb) in the casing, and of the bulb experiment
(pitrepro.experiments.bulb): physical outcomes, detection, lock, the trial's summary and bad input."""

import numpy as np
import pytest

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.sim.bulb import BulbGeometry, bulb, bulb_for, bulb_shapes, lock_state
from pitrepro.sim.casing import CasingGeometry, PlatePose, add_casing, pose_matrix
from pitrepro.sim.world import World, WorldConfig

from helpers import press_bulb  # noqa: E402

pytestmark = pytest.mark.slow  # closed-loop trials, notebooks or a browser: not in the quick tier


def test_bulb_is_a_tool_with_its_frame_on_the_pins():
    g = BulbGeometry()
    tool = bulb(g)
    assert tool.name == "bulb" and len(tool.shapes) == len(bulb_shapes(g)) == 4
    # tool x = hand z (the approach axis)
    assert np.allclose(Q.rotate(tool.quaternion, [1.0, 0.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)
    kind, (radius, length), position, quaternion = tool.shapes[0]
    assert kind == "capsule" and radius == g.base_radius
    assert position[0] + length / 2 + radius == pytest.approx(g.tip)  # the rounded bottom's front
    for kind, dims, position, quaternion in tool.shapes[1:3]:  # the pins along +y and -y, on the frame's origin
        assert kind == "box" and dims[0] == dims[2] == pytest.approx(g.pin_diameter / 2)
        assert position[0] == 0.0 and abs(position[1]) + dims[1] == pytest.approx(g.base_radius + g.pin_length)
    casing = CasingGeometry()
    made = bulb_for(casing)
    assert made.base_radius == casing.base_radius and made.pin_diameter == casing.pin_diameter
    # the locked bulb's rounded bottom stays clear of the bore's bottom
    assert casing.mouth_depth + casing.groove_width - made.pin_diameter / 2 + made.tip < casing.bore_depth


def test_bulb_rejects_bad_geometry():
    with pytest.raises(ValueError, match="base_radius"):
        BulbGeometry(base_radius=float("nan"))
    with pytest.raises(ValueError, match="mass"):
        BulbGeometry(mass=0.0)
    with pytest.raises(ValueError, match="front"):
        BulbGeometry(front=-1e-3)


def test_pins_in_the_slots_drop_in_pins_on_the_rim_do_not():
    """Pressed along the axis on an inclined plate: at the slots' angle the bulb drops past the mouth, centred in
    the bore within its radial clearance (plus 0.1 mm of contact penetration); turned by 15 deg its pins rest on
    the mouth's rim (depth = minus the pin radius), within a quarter of the experiment's drop threshold, so that
    resting there never looks like a drop; 2 mm off the axis, the rounded bottom centres the base in the bore and
    it drops in too."""
    from pitrepro.experiments.bulb import BulbScenario

    casing = CasingGeometry()
    pin_radius = BulbGeometry().pin_diameter / 2
    slots = press_bulb(angle_deg=0.0)
    assert slots[-1].depth > casing.mouth_depth and slots[-1].lateral < casing.radial_clearance + 1e-4
    rim = press_bulb(angle_deg=15.0)
    assert all(abs(s.depth + pin_radius) < 0.25 * BulbScenario().drop_threshold for s in rim[3:])
    assert not any(s.inserted for s in rim)
    off_axis = press_bulb(angle_deg=0.0, lateral_mm=2.0)
    assert off_axis[-1].depth > casing.mouth_depth


def test_lock_state_measures_depth_turn_and_lock():
    casing = CasingGeometry()
    C = np.eye(4)
    C[:3, 3] = [0.4, 0.1, 0.2]
    turned = Q.from_rotation_vector([casing.lock_angle, 0.0, 0.0])
    B = C @ pose_matrix([casing.groove_depth, 0.0, 0.0], turned)
    s = lock_state(B, C, casing)
    assert s.locked and s.inserted and s.depth == pytest.approx(casing.groove_depth)
    assert s.angle == pytest.approx(casing.lock_angle)
    # a half turn is the same bulb (two pins); not turned, or not deep enough, is not locked
    assert lock_state(B @ pose_matrix([0, 0, 0], Q.from_rotation_vector([np.pi, 0, 0])), C, casing).locked
    assert not lock_state(C @ pose_matrix([casing.groove_depth, 0, 0], [1.0, 0, 0, 0]), C, casing).locked
    assert not lock_state(C @ pose_matrix([0.002, 0, 0], turned), C, casing).locked
    with pytest.raises(ValueError, match="4x4"):
        lock_state(np.full((4, 4), np.nan), C)


# ------------------------------------------------------------------------------------------ the experiment
from pitrepro.experiments import bulb as experiment  # noqa: E402
from pitrepro.experiments import bulb_search  # noqa: E402
from pitrepro.experiments.bulb import BulbScenario, HousingDrive  # noqa: E402
from pitrepro.experiments.bulb_search import SearchSpace  # noqa: E402


@pytest.fixture(scope="module")
def trial():
    """One ergodic trial on a random inclined plate (seed 1), static housing."""
    plate = PlatePose.random(np.random.default_rng([1, 5]))
    return experiment.run_bulb_trial(BulbScenario(plate=plate, seed=1))


def test_a_trial_finds_the_slots_inserts_and_locks(trial):
    """Seed 1 of the committed sweep (figures/bulb_search_time.csv, ergodic, static housing: 29 of 30 plates
    locked). The registration's error stays inside the lateral offset from which the bulb's rounded bottom still
    centres the base in the bore (2 mm, :func:`test_pins_in_the_slots_drop_in_pins_on_the_rim_do_not`) and within
    3x the largest angle error over the sweep's 30 plates (0.62 deg; 0.88 mm the largest offset). Locked, the pins
    are in the groove: their axes within half the groove's axial clearance of its centre line, plus 0.1 mm of
    contact penetration."""
    s = trial.summary()
    for key in ("success", "failure", "search_time_s", "registration_error_mm", "registration_error_deg",
                "locked_at_s"):
        assert key in s
    assert s["success"] and s["failure"] is None, s["failure"]
    assert 0.0 < s["search_time_s"] < s["locked_at_s"] <= s["duration_s"]
    assert s["registration_error_mm"] < 2.0 and s["registration_error_deg"] < 3 * 0.62
    # the ground truth at the end: pins at the groove, turned by the lock angle
    m = trial.run.measurements
    casing = CasingGeometry()
    assert bool(m["locked"][-1]) and abs(m["depth"][-1] - casing.groove_depth) < casing.groove_clearance / 2 + 1e-4
    # the search was in the search mode until the detection, then the policy: the bulb had advanced past the rim
    k = int(np.searchsorted(m["t"], s["search_time_s"]))
    assert not m["mode"][max(k - 2, 0)] and m["mode"][min(k + 2, len(m["t"]) - 1)]
    assert m["depth"][min(k + 2, len(m["t"]) - 1)] > 0.0
    # the searcher's path starts at the prior's mean and respects its speed limit
    path = trial.path
    assert np.allclose(path[0], trial.space.mixture.mean())
    speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / bulb_search.SEARCH_DT
    assert speeds.max() <= trial.scenario.search_speed * (1 + 1e-9)


def test_the_bulb_tasks_one_call_period_logs_the_same_bits_as_its_general_path(trial, monkeypatch):
    """The episode runner calls the task's active AIC (search, then policy) by its kernel directly, after the weight
    removal; with AICs of a subclass it takes the general path through ``BulbTask.torques``: the same trial (seed
    1: search, detection, hand-over, insertion, lock) logs the same numbers either way."""
    from pitrepro.experiments import episode

    seen = []  # the controllers the one-call path ran, period by period
    chosen = episode._DelegatedAICPeriod._controller

    def spy(self):
        controller, torques = chosen(self)
        seen.append(controller)
        return controller, torques

    monkeypatch.setattr(episode._DelegatedAICPeriod, "_controller", spy)
    tasks = []
    one_call = experiment.run_bulb_trial(trial.scenario, task_hook=tasks.append)
    task = tasks[0]
    assert len(seen) == len(one_call.run.t)
    found = int(round(task.found_at / one_call.run.t[0])) if task.found_at else None
    assert found and all(c is task.search_controller for c in seen[:found - 1])
    assert all(c is task.policy_controller for c in seen[found:])

    class General(AdaptiveImpedanceController):  # offers no compiled period: the runner's general path
        offers_compiled_period = False

    monkeypatch.setattr(experiment, "AdaptiveImpedanceController", General)
    seen.clear()
    general = experiment.run_bulb_trial(trial.scenario)
    assert not seen and general.summary()["success"]
    assert one_call.summary()["search_time_s"] == general.summary()["search_time_s"]
    for name in ("t", "phase", "position", "quaternion", "desired", "wrench", "contact_force", "tau", "q",
                 "stiffness", "saturated", "nu", "omega"):
        np.testing.assert_array_equal(getattr(one_call.run, name), getattr(general.run, name), err_msg=name)
    for name, values in one_call.run.measurements.items():
        np.testing.assert_array_equal(values, general.run.measurements[name], err_msg=name)


def test_pins_on_the_rim_are_not_detected_and_the_trial_ends_with_a_named_failure():
    """The bulb turned 12 deg in the gripper, no grasp uncertainty in the prior: the search never reaches the slots;
    resting on the rim is not a detection, and the trial ends at the search limit with its reason."""
    result = experiment.run_bulb_trial(BulbScenario(seed=2, grasp_angle_deg=12.0, grasp_std_deg=0.0,
                                                    search_limit=3.0, t_max=3.5))
    s = result.summary()
    assert not s["success"] and s["search_time_s"] is None
    assert s["failure"] == "initial pose not found within 3 s"
    m = result.run.measurements
    assert not any(m["mode"]) and not any(m["inserted"])
    assert np.all(m["depth"][m["t"] > 1.5] < 0.0)  # resting on the rim
    assert result.run.t[-1] == pytest.approx(3.0, abs=0.01)


def test_search_space_maps_the_prior_and_poses():
    from pitrepro.search.gmm import GaussianMixture
    from pitrepro.vision.prior import PosePrior

    rng = np.random.default_rng(3)
    reference = Q.normalize(rng.normal(size=4))
    means = np.column_stack([0.4 + 1e-3 * rng.normal(size=(2, 3)), 0.01 * rng.normal(size=2)])
    covs = np.stack([np.diag([4e-6, 1e-6, 9e-6, 1e-3])] * 2)
    prior = PosePrior(GaussianMixture([0.5, 0.5], means, covs), reference)
    space = SearchSpace.from_prior(prior, grasp_std_deg=3.0)
    assert np.allclose(space.mixture.mean(), 0.0, atol=1e-12)
    R = Q.matrix_from_quaternion(reference)
    expected = R[:, 1] @ covs[0, :3, :3] @ R[:, 1] * 1e6
    assert space.mixture.covariances[0, 0, 0] == pytest.approx(expected)
    assert space.mixture.covariances[0, 2, 2] == pytest.approx(np.degrees(1.0) ** 2 * 1e-3 + 9.0)
    x = np.array([1.5, -2.0, 4.0])
    p_, q_ = space.pose(x, axial=0.003)
    back, axial = space.coordinates(p_, q_)
    assert np.allclose(back, x) and axial == pytest.approx(0.003)
    # the half-turned space describes the same poses with the lateral coordinates turned over
    turned = space.turned_half()
    p2, q2 = turned.pose(x * [-1.0, -1.0, 1.0], axial=0.003)
    assert np.allclose(p2, p_) and np.allclose(Q.rotate(q2, [1.0, 0, 0]), Q.rotate(q_, [1.0, 0, 0]))
    assert np.allclose(turned.mixture.mean(), 0.0, atol=1e-12)
    assert turned.mixture.covariances[0, 0, 2] == pytest.approx(-space.mixture.covariances[0, 0, 2])
    # lateral coordinates in units of 3 mm: the same poses, the lateral variances 9 times smaller
    coarse = SearchSpace.from_prior(prior, grasp_std_deg=3.0, lateral_unit=3e-3)
    p3, q3 = coarse.pose(x * [1 / 3, 1 / 3, 1.0], axial=0.003)
    assert np.allclose(p3, p_) and np.allclose(q3, q_)
    assert coarse.mixture.covariances[0, 0, 0] == pytest.approx(expected / 9)
    assert coarse.turned_half().lateral_unit == 3e-3
    with pytest.raises(ValueError, match="lateral_unit"):
        SearchSpace.from_prior(prior, lateral_unit=0.0)


def test_scenario_rejects_bad_input():
    with pytest.raises(ValueError, match="housing_amplitude"):
        BulbScenario(housing_amplitude=float("nan"))
    with pytest.raises(ValueError, match="search_speed"):
        BulbScenario(search_speed=float("nan"))
    with pytest.raises(ValueError, match="method"):
        BulbScenario(method="random walk")
    with pytest.raises(ValueError, match="insertion"):
        BulbScenario(insertion="teach")
    with pytest.raises(ValueError, match="bottom"):
        BulbScenario(bottom="pointed")
    with pytest.raises(ValueError, match="out of reach"):
        BulbScenario(plate=PlatePose(nominal=(1.2, 0.0, 0.1)))
    with pytest.raises(ValueError, match="plate must be a PlatePose"):
        BulbScenario(plate=(0.45, 0.0, 0.1))
    with pytest.raises(ValueError, match="search_limit"):
        BulbScenario(search_limit=50.0, t_max=40.0)
    with pytest.raises(ValueError, match="inclination"):
        PlatePose(inclination=np.radians(40.0))


def test_driven_housing_moves_through_its_velocity():
    """The hand's motion drives the housing through the dynamics: the body's velocity (what contacts see) equals
    the finite difference of its poses and the commanded velocity, and it tracks the commanded pose."""
    from pitrepro.experiments.disturbances import OperatorMotion

    with World(WorldConfig(tool=bulb())) as world:
        casing = add_casing(world.client, PlatePose(inclination=0.3), driven=True, dt=world.config.dt,
                            erp=world.config.contact_erp)
        world.add_body(casing.housing)
        motion = OperatorMotion(3.0, rng=1, translation_amplitude=0.003, translation_speed_cap=0.01,
                                speed_cap_deg=10.0)
        drive = HousingDrive(casing.housing, motion, world.config.dt)
        positions, velocities, commanded, errors = [], [], [], []
        for _ in range(1500):
            drive.apply(world.t + world.config.dt)
            world.robot.command(world.robot.read().gravity)
            world.robot.step()
            position, _ = casing.housing.pose()
            target = drive.pose(world.t)
            positions.append(position)
            velocities.append(casing.housing.velocity()[0])
            commanded.append(target[2])
            errors.append(np.linalg.norm(position - target[0]))
        finite_difference = np.diff(np.array(positions), axis=0) / world.config.dt
        v, c = np.array(velocities)[1:], np.array(commanded)[1:]
        assert np.linalg.norm(v, axis=1).mean() > 1e-3  # it does move
        assert np.abs(v - finite_difference).max() < 1e-6
        assert np.abs(v - c)[500:].max() < 5e-5
        assert max(errors[500:]) < 1e-6


@pytest.mark.parametrize("method", experiment.METHODS)
def test_each_searchers_path_starts_at_the_mean_and_keeps_the_speed_limit(method):
    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([0.6, 0.4], [[0.0, 0.0, 0.0], [1.0, -1.0, 2.0]],
                              [np.diag([9.0, 9.0, 12.0]), np.diag([6.0, 9.0, 9.0])])
    space = SearchSpace(mixture, np.array([0.45, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]))
    path = bulb_search.SearchPath(space, method, 5.0, 6.0, np.random.default_rng(0))
    samples = np.array([path.at(i) for i in range(path.n)])
    assert np.allclose(samples[0], mixture.mean())
    step = np.linalg.norm(np.diff(samples, axis=0), axis=1) / bulb_search.SEARCH_DT
    assert step.max() <= 6.0 * (1 + 1e-9) and np.median(step) > 3.0  # it moves, within the limit
    assert np.all(samples >= path.bounds[0] - 1e-9) and np.all(samples <= path.bounds[1] + 1e-9)
    # computed on demand or at once: the same path
    whole = bulb_search.search_path(space, method, 5.0, 6.0, np.random.default_rng(0))
    assert np.allclose(whole, samples)
    assert np.allclose(path.at(10 * path.n), samples[-1])  # held at the end
    with pytest.raises(ValueError, match="method"):
        bulb_search.SearchPath(space, "zigzag", 5.0, 6.0, np.random.default_rng(0))


def test_detection_fires_on_a_drop_beyond_the_rim_not_on_sliding_into_the_bore():
    """The detection rule alone, fed axial positions (m from the registered initial pose) in contact and at rest:
    resting 4 mm short of the rim (the rounded bottom on the mouth's edge) and then advancing by 2 mm is not a
    detection; advancing beyond the rim (the expected rest) by the threshold is; resting on the rim and
    dropping by the threshold is."""
    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([1.0], [[0.0, 0.0, 0.0]], [np.diag([1.0, 1.0, 4.0])])
    space = SearchSpace(mixture, np.array([0.45, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]))
    scenario = BulbScenario()
    path = bulb_search.SearchPath(space, "ergodic", 1.0, 6.0, np.random.default_rng(0))

    def detections(rest, moves):
        task = experiment.BulbTask(scenario, space, path, experiment.demonstration_policy(), np.full(7, 87.0), 1e-3)
        task.axial_force, task.axial_speed, task.axial = 2.0, 0.0, rest
        for _ in range(200):  # resting long enough to track the position
            assert not task._detect(0.0)
        out = []
        for axial in moves:
            task.axial_force, task.axial_speed, task.axial = 0.5, 0.02, axial
            out.append(task._detect(0.0))
        return out

    edge = scenario.expected_rest - 0.004
    assert detections(edge, [edge + 0.002]) == [False]
    assert detections(edge, [scenario.expected_rest + 1.1 * scenario.drop_threshold]) == [True]
    rim = scenario.expected_rest
    assert detections(rim, [rim + 0.5 * scenario.drop_threshold, rim + 1.1 * scenario.drop_threshold]) == [False, True]


def test_a_detection_the_insertion_does_not_confirm_resumes_the_search():
    """Fed poses along the prior's axis: the bulb rests on the rim, 'drops' past the threshold (detected, the policy
    runs), then stays there (as when the housing moved away under the pins): after ``verify_time`` the search
    resumes, the false detection is counted, and a bulb that has not rested again is not detected."""
    from types import SimpleNamespace

    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([1.0], [[0.0, 0.0, 0.0]], [np.diag([1.0, 1.0, 4.0])])
    origin = np.array([0.45, 0.0, 0.1])
    space = SearchSpace(mixture, origin, np.array([1.0, 0.0, 0.0, 0.0]))  # the axis is world x
    scenario = BulbScenario()
    path = bulb_search.SearchPath(space, "ergodic", 2.0, 6.0, np.random.default_rng(0))
    task = experiment.BulbTask(scenario, space, path, experiment.demonstration_policy(), np.full(7, 87.0), 1e-3)

    def state(axial, force, speed=0.0):
        return SimpleNamespace(position=origin + [axial, 0.0, 0.0], quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                               wrench=np.array([-force, 0, 0, 0, 0, 0.0]), linear_velocity=np.array([speed, 0, 0]))

    rim = scenario.expected_rest
    for _ in range(300):
        task(state(rim, 2.0))
    dropped = rim + 1.1 * scenario.drop_threshold
    task(state(dropped, 0.0, 0.02))  # dropping: moving, the contact force fading
    assert task.mode == "policy" and task.found_at is not None
    for _ in range(int(scenario.verify_time / 1e-3) + 2):
        task(state(dropped + 0.5 * scenario.verify_advance, 0.0))
    assert task.mode == "search" and task.found_at is None and task.false_detections == 1
    task(state(rim + 2.0 * scenario.drop_threshold, 0.0, 0.02))  # no resting position since: not a detection
    assert task.mode == "search"
    with pytest.raises(ValueError, match="verify_time"):
        BulbScenario(verify_time=-1.0)


def test_controller_hand_over_starts_from_the_outgoing_torque():
    """On a mode change the incoming controller restarts (dither counter) and its torque-rate limit moves from
    the outgoing controller's last torque, not from the stale command of its own earlier mode."""
    from pitrepro.robot import RobotState

    rng = np.random.default_rng(0)
    n, dt = 7, 1e-3
    A = rng.normal(size=(n, n))
    state = RobotState(t=0.0, q=np.zeros(n), dq=np.zeros(n), position=np.array([0.5, 0.0, 0.3]),
                       quaternion=np.array([1.0, 0.0, 0.0, 0.0]), linear_velocity=np.zeros(3),
                       angular_velocity=np.zeros(3), jacobian=rng.normal(size=(6, n)), gravity=rng.normal(size=n),
                       wrench=np.zeros(6), mass_matrix=A @ A.T + n * np.eye(n))
    limits = np.full(n, 80.0)
    params = AICParameters(variable_stiffness=False)
    outgoing, incoming = (AdaptiveImpedanceController(params, limits, dt) for _ in range(2))
    q = state.quaternion
    for _ in range(200):  # the incoming controller's earlier mode: pulled one way
        incoming.torques(state, state.position + [0.0, 0.05, 0.0], q)
    for _ in range(200):  # the outgoing controller: pulled the other way
        outgoing.torques(state, state.position - [0.0, 0.05, 0.0], q)
    step = params.torque_rate_limit * dt
    stale = incoming.last.tau.copy()
    assert np.max(np.abs(stale - outgoing.last.tau)) > 10 * step  # a stale command would be far off
    handed = outgoing.last.tau.copy()
    experiment._hand_over(outgoing, incoming)
    tau = incoming.torques(state, state.position + [0.0, 0.05, 0.0], q)
    assert np.all(np.abs(tau - handed) <= step + 1e-12)  # one rate-limited step from the outgoing torque
    assert incoming.last.step == 0  # restarted (dither phase, inertia refresh)


def test_housing_drive_rows_are_the_motion_at_each_period():
    """The drive evaluates the motion a block at a time: each period's pose is the motion at that time, the
    rotation about the housing frame's origin applied to the placed pose, whichever block it falls in."""
    from pitrepro.experiments.disturbances import OperatorMotion

    with World(WorldConfig(tool=None, visual_shapes=False)) as world:
        casing = add_casing(world.client, PlatePose(inclination=0.3), driven=True, dt=world.config.dt,
                            erp=world.config.contact_erp)
        motion = OperatorMotion(3.0, rng=2, translation_amplitude=0.002, translation_speed_cap=0.01)
        drive = HousingDrive(casing.housing, motion, world.config.dt, block=64)
        place_p, place_q = casing.housing.placed_pose()
        for k in (0, 1, 63, 64, 65, 300, 129, 5):  # across block edges, and back
            t = k * world.config.dt
            position, quaternion, velocity, angular = drive.pose(t)
            expected_q = Q.multiply(Q.from_rotation_vector(motion.rotation_vector(t)), place_q)
            np.testing.assert_allclose(position, place_p + motion.translation(t), rtol=0, atol=1e-15)
            np.testing.assert_allclose(quaternion, expected_q, rtol=0, atol=1e-15)
            np.testing.assert_allclose(velocity, motion.velocity(t), rtol=0, atol=1e-15)
            np.testing.assert_allclose(angular, motion.angular_velocity(t), rtol=0, atol=1e-15)


def test_the_camera_sees_the_casing_without_the_robots_meshes():
    """A trial's world skips the robot's visual meshes: the casing's cloud from the work camera (the arm at home,
    out of view) is the same point for point as with them."""
    clouds = []
    for visual in (True, False):
        with World(WorldConfig(tool=bulb(), visual_shapes=visual)) as world:
            casing = add_casing(world.client, PlatePose(inclination=0.4, yaw=2.0))
            camera = experiment.work_camera()
            clouds.append(camera.point_cloud(world.client, np.random.default_rng(3), casing.body_ids))
    assert len(clouds[0]) > 1000
    np.testing.assert_array_equal(np.asarray(clouds[0]), np.asarray(clouds[1]))


def test_the_force_budget_tells_the_phases_apart_and_explains_the_peak_by_the_arms_momentum(trial):
    """Every period is in one phase, in the trial's order (search, insertion, turn, locked), and the largest
    phase peak is the run's. The peak's force is the contact impulse of its one period over the period: the arm's
    reflected inertia times its change of velocity, ``|[Λ J Δq̇]_f| / dt``, plus what the controller, gravity and
    the press add in that period (a few N: the press, the torque-rate-limited command), within 15 % (the angular
    part of the contact's wrench couples into the force through Λ). The casing's contact is compliant and
    critically damped, so the peak is at most its damper's force at the arriving speed, ``b v``, plus the press.
    The static terms: no spring, no detent in the printed casing; friction the product of the two bodies'
    coefficients."""
    budget = experiment.force_budget(trial)
    phases, peak = budget["phases"], budget["peak"]
    assert set(phases) == set(experiment.BUDGET_PHASES)
    assert sum(p["periods"] for p in phases.values() if p) == len(trial.run.t)
    starts = [p["t_peak_s"] for p in phases.values() if p]
    assert phases["search"] and phases["locked"]  # seed 1 locks: every phase came
    assert max(p["peak_N"] for p in phases.values() if p) == pytest.approx(float(np.max(trial.run.contact_force)))
    assert phases[peak["phase"]]["peak_N"] == peak["force_N"] and len(starts) == 4
    press = trial.scenario.policy_press
    assert abs(peak["force_N"] - peak["impulse_N"]) <= 0.15 * peak["force_N"] + press
    assert peak["force_N"] <= peak["compliant_impact_N"] + press
    assert 0.5 < peak["effective_mass_kg"] < 20.0  # the FR3's links and the hand: kilograms at the TCP
    b = budget["budget"]
    assert b["bayonet_spring_N"] == 0.0 and b["detent_N"] == 0.0 and b["aic_press_N"] == press
    assert b["friction_coefficient"] == pytest.approx(BulbGeometry().friction * 0.3)
    with pytest.raises(ValueError, match="never ran"):
        experiment.force_budget(experiment.BulbResult(scenario=trial.scenario, outcome={}))


def test_a_refused_view_is_retried_from_another_camera_pose_and_the_trial_reports_its_views():
    """The first view half blocked (the half of the image beyond the casing's mouth unknown): vision refuses it
    (the view confirms too little of the found pose) and the camera's next pose, past the block, is accepted
    within the registration's goal (2 mm, 2 deg): two views. Every view blocked: the trial ends as a named
    registration failure after all of the camera's poses, before the arm moves."""
    from pitrepro.sim.casing import casing_frame

    plate = PlatePose.random(np.random.default_rng([2, 5]))
    mouth = experiment.work_camera().world_to_pixel(casing_frame(plate)[:3, 3][None])[0, 0]

    def half_blocked(image, n):
        if n > 1:
            return image
        u = np.broadcast_to(np.arange(image.depth.shape[1]), image.depth.shape)
        return image.masked(u > mouth)

    quick = dict(plate=plate, seed=2, search_limit=0.05, t_max=0.05)
    s = experiment.run_bulb_trial(BulbScenario(**quick), view_hook=half_blocked).summary()
    assert s["n_views"] == 2 and not (s["failure"] or "").startswith("registration"), s["failure"]
    assert s["registration_error_mm"] < 2.0 and s["registration_error_deg"] < 2.0
    blocked = experiment.run_bulb_trial(BulbScenario(**quick),
                                        view_hook=lambda image, n: image.masked(np.ones(image.depth.shape, bool)))
    s = blocked.summary()
    assert s["failure"].startswith("registration") and "all_refused" in s["failure"]
    assert s["n_views"] == len(experiment.RETRY_TURNS_DEG) and blocked.run is None and not s["success"]


# ------------------------------------------------------------------------------------------ safety and input
def _fed_task(scenario=None):
    """A :class:`BulbTask` on a prior whose axis is world x at ``origin``, and states to feed it."""
    from types import SimpleNamespace

    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([1.0], [[0.0, 0.0, 0.0]], [np.diag([1.0, 1.0, 4.0])])
    origin = np.array([0.45, 0.0, 0.1])
    space = SearchSpace(mixture, origin, np.array([1.0, 0.0, 0.0, 0.0]))
    scenario = scenario or BulbScenario()
    path = bulb_search.SearchPath(space, "ergodic", 3.0, 6.0, np.random.default_rng(0))
    task = experiment.BulbTask(scenario, space, path, experiment.demonstration_policy(), np.full(7, 87.0), 1e-3)

    def state(axial, force, speed=0.0):
        return SimpleNamespace(position=origin + [axial, 0.0, 0.0], quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                               wrench=np.array([-force, 0, 0, 0, 0, 0.0]), linear_velocity=np.array([speed, 0, 0]))

    return task, state


def test_an_advance_with_no_rest_on_the_casing_before_it_is_not_a_drop():
    """Fed poses along the prior's axis: a bulb moving in free space (no axial force) far beyond the rim is never
    detected; resting on the rim (the press force, within the band) for the rest time and then advancing is; so
    is an advance after touching the mouth's edge with the band's lower force; an advance after the rest window
    has passed, after a touch below the band, or under a press above it, is not."""
    scenario = BulbScenario()
    rim, beyond = scenario.expected_rest, scenario.expected_rest + 3.0 * scenario.drop_threshold
    task, state = _fed_task(scenario)
    for k in range(600):  # from the standoff to far beyond the rim, no contact
        task(state(-scenario.standoff + 2e-5 * k, 0.0, 0.02))
    assert task.mode == "search" and task.found_at is None and task.rested_at is None
    n_rest = int(np.ceil(scenario.rest_time / 1e-3)) + 100  # the force's low-pass settles in ~100 ms

    def after(force, axial, wait=0, advancing=0.0):
        task, state = _fed_task(scenario)
        for _ in range(n_rest):
            task(state(axial, force))
        for _ in range(wait):
            task(state(axial, 0.0))
        for _ in range(200):
            task(state(beyond, advancing, 0.02))
        return task.found_at is not None

    assert after(scenario.press_force, rim)
    assert after(1.5 * scenario.rest_force_min, rim - 0.002)  # on the mouth's edge, moving in
    assert not after(scenario.press_force, rim, wait=int(scenario.drop_window / 1e-3) + 200)
    assert not after(1.5 * scenario.rest_force_max, rim, advancing=1.5 * scenario.rest_force_max)  # pressed hard
    assert not after(0.5 * scenario.rest_force_min, rim)
    with pytest.raises(ValueError, match="rest band"):
        BulbScenario(rest_force_max=0.5 * BulbScenario().press_force)
    with pytest.raises(ValueError, match="rest_time"):
        BulbScenario(rest_time=0.0)


def _true_plate_height(result):
    """Heights (m) of the logged TCP positions above the true plate's top surface (its plane)."""
    T = result.scenario.plate.matrix()
    return (result.run.position - T[:3, 3]) @ T[:3, 2]


def test_a_bulb_that_never_touches_the_casing_is_never_detected():
    """The registration displaced 40 mm out of the casing along its axis: the bulb presses into free space,
    touches nothing, and the search ends at its limit without a detection (no drop without contact)."""
    result = experiment.run_bulb_trial(BulbScenario(seed=1, registration_offset_mm=(-40.0, 0.0, 0.0),
                                                    search_limit=3.0, t_max=3.5))
    s = result.summary()
    assert s["failure"] == "initial pose not found within 3 s" and s["search_time_s"] is None
    assert s["registration_error_mm"] > 35.0  # the located pose is the displaced one
    assert not any(result.run.measurements["mode"]) and np.max(result.run.contact_force) == 0.0
    assert np.min(_true_plate_height(result)) > CasingGeometry().height  # it stayed above the casing's mouth


def test_the_workspace_is_a_box_about_the_located_casings_axis():
    """From the standoff behind the mouth to a few mm beyond the demonstrated insertion, a few cm across; a hand
    moving the housing widens it by its peak motion."""
    casing = CasingGeometry()
    scenario = BulbScenario()
    frame = np.eye(4)
    frame[:3, :3] = Q.matrix_from_quaternion(Q.from_rotation_vector([0.3, -0.2, 1.0]))
    frame[:3, 3] = [0.45, 0.02, 0.13]
    box = experiment.workspace(frame, scenario, casing)
    axis, across = frame[:3, 0], frame[:3, 1]
    full = casing.groove_depth + experiment.PUSH_IN
    inside = [-scenario.standoff, 0.0, full, full + 0.5 * scenario.workspace_past_insertion]
    assert all(box.excess(frame[:3, 3] + d * axis) < 0 for d in inside)
    assert box.excess(frame[:3, 3] + (full + scenario.workspace_past_insertion + 1e-4) * axis) > 0
    assert box.excess(frame[:3, 3] - (scenario.workspace_back + 1e-4) * axis) > 0
    assert box.excess(frame[:3, 3] + 0.9 * scenario.workspace_lateral * across) < 0
    assert box.excess(frame[:3, 3] + 1.1 * scenario.workspace_lateral * across) > 0
    moved = experiment.workspace(frame, BulbScenario(housing_amplitude=2.0), casing)
    far = frame[:3, 3] + (full + scenario.workspace_past_insertion + 1.5e-3) * axis
    assert box.excess(far) > 0 > moved.excess(far)
    with pytest.raises(ValueError, match="workspace_back"):
        BulbScenario(workspace_back=0.5 * scenario.standoff)


def test_a_trial_stays_in_its_workspace(trial):
    """The standard trial's commanded and measured TCP positions stay inside the box about the located casing."""
    box = trial.info["workspace"]
    assert max(box.excess(p) for p in trial.run.position) < 0.0
    assert max(box.excess(p) for p in trial.run.desired) < 0.0


def test_a_wrong_registration_ends_at_the_workspace_above_the_plate():
    """The registration wrong by 15 mm across the axis and 30 deg about a lateral axis: the bulb rests on the
    casing's top, slides off its outside and the policy then pushes it along the wrong axis, out of the box about
    the located casing: the run ends as left_workspace at once (within 0.5 s of the first bound crossed), and the
    tool never goes below the true plate's surface."""
    result = experiment.run_bulb_trial(BulbScenario(seed=0, registration_offset_mm=(0.0, 15.0, 0.0),
                                                    registration_turn_deg=(0.0, 0.0, 30.0), search_limit=4.0,
                                                    t_max=6.0))
    s = result.summary()
    assert s["registration_error_mm"] == pytest.approx(15.0, abs=2.0)
    assert s["registration_error_deg"] == pytest.approx(30.0, abs=2.0)
    assert not s["success"] and s["failure"].startswith("left_workspace"), s["failure"]
    run, box = result.run, result.info["workspace"]
    crossed = [k for k in range(len(run.t)) if box.excess(run.position[k]) > 0 or box.excess(run.desired[k]) > 0]
    assert crossed and run.t[-1] - run.t[crossed[0]] <= 0.5
    assert np.min(_true_plate_height(result)) > 0.0
    # the plate far under the box's deepest point: the tool stopped within a few mm of the box
    assert max(box.excess(p) for p in run.position) < 0.003


def test_the_protective_stop_reads_the_contact_force_averaged_over_its_window():
    """A limit of 3 N (below the raw chatter of the bulb's contacts with the mouth): the run ends as a
    protective stop in the first period whose contact force, averaged over the window, exceeds the limit."""
    scenario = BulbScenario(seed=1, force_limit=3.0, search_limit=3.0, t_max=3.5)
    result = experiment.run_bulb_trial(scenario)
    s = result.summary()
    assert s["failure"].startswith("protective stop"), s["failure"]
    force = result.run.contact_force
    n = int(round(scenario.protective_window / 1e-3))
    average = np.array([force[max(0, k - n + 1):k + 1].mean() for k in range(len(force))])
    assert average[-1] > scenario.force_limit and np.all(average[:-1] <= scenario.force_limit)


def test_trial_arguments_are_checked_before_a_trial_runs():
    """Seeds, amplitudes, inclinations, methods and changes of a trial: a ValueError naming the field, raised
    before any simulation (run_trial and a sweep's check of every cell)."""
    check = experiment.check_trial_arguments
    assert check("ergodic", 2.0, 3, max_inclination_deg=30.0, search_limit=5.0, t_max=6.0).search_limit == 5.0
    for arguments, field in ((("ergodic", 0.0, -1), "seed"), (("ergodic", 0.0, 1.5), "seed"),
                             (("ergodic", 0.0, True), "seed"), (("ergodic", 0.0, float("nan")), "seed"),
                             (("ergodic", float("nan"), 0), "amplitude"), (("ergodic", -1.0, 0), "amplitude"),
                             (("ergodic", experiment.MAX_HOUSING_AMPLITUDE + 1, 0), "amplitude"),
                             (("zigzag", 0.0, 0), "method")):
        with pytest.raises(ValueError, match=field):
            check(*arguments)
        with pytest.raises(ValueError, match=field):
            experiment.run_trial(*arguments)
    for inclination in (35.0, float("nan"), float("inf"), -1.0):
        with pytest.raises(ValueError, match="max_inclination_deg"):
            experiment.run_trial("ergodic", 0.0, 0, max_inclination_deg=inclination)
    with pytest.raises(ValueError, match="colour"):
        check("ergodic", 0.0, 0, colour="red")
    with pytest.raises(ValueError, match="housing_amplitude"):
        check("ergodic", 0.0, 0, housing_amplitude=1.0)
    with pytest.raises(ValueError, match="search_limit"):
        check("ergodic", 0.0, 0, search_limit=50.0)
    with pytest.raises(ValueError, match="seed"):
        BulbScenario(seed=-1)
    with pytest.raises(ValueError, match="registration_turn_deg"):
        BulbScenario(registration_turn_deg=(0.0, float("nan"), 0.0))


def test_the_printed_casing_is_a_compliant_critically_damped_contact():
    """Every piece of the housing carries the PLA contact's stiffness (about (π/4) E* l with E* ≈ 4 GPa over
    0.3 mm: 0.7e6-1.3e6 N/m) and a damping critical for the arm's reflected mass, 2 √(k m); the plate keeps
    PyBullet's rigid contact."""
    import pybullet as p

    from pitrepro.sim.casing import (ARM_REFLECTED_MASS, CASING_CONTACT_DAMPING, CASING_CONTACT_STIFFNESS,
                                     add_casing)

    assert 0.7e6 <= CASING_CONTACT_STIFFNESS <= 1.3e6
    assert CASING_CONTACT_DAMPING == pytest.approx(2.0 * np.sqrt(CASING_CONTACT_STIFFNESS * ARM_REFLECTED_MASS))
    client = p.connect(p.DIRECT)
    try:
        casing = add_casing(client)
        for body in casing.housing.ids:
            info = p.getDynamicsInfo(body, -1, physicsClientId=client)
            assert info[9] == pytest.approx(CASING_CONTACT_STIFFNESS) and info[8] == pytest.approx(CASING_CONTACT_DAMPING)
        for body in casing.plate.ids:
            assert p.getDynamicsInfo(body, -1, physicsClientId=client)[9] < 0  # rigid: no contact stiffness set
    finally:
        p.disconnect(client)


def _box_space(lateral_std_mm, angle_std_deg, dims=bulb_search.SEARCH_DIMS):
    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([1.0], [[0.0, 0.0, 0.0]],
                              [np.diag([lateral_std_mm ** 2, lateral_std_mm ** 2, angle_std_deg ** 2])])
    return SearchSpace(mixture, np.array([0.45, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]), dims=dims)


def test_the_searched_coordinates_are_those_the_prior_leaves_beyond_the_parts_capture_range():
    """The rounded bottom's lateral capture range lies between the radial clearance and the bore radius (a
    hemisphere of the base radius on the mouth's edge, less the friction angle; more friction, less range); the
    pins' angular window is the slot clearance at the pin tips, well under a degree either side plus margin. A
    prior whose 3 sigma lie inside the lateral range and outside the angular one gives the angle alone; a wider
    lateral prior all three; a prior narrow in the angle and wide laterally the lateral pair."""
    casing, geometry = CasingGeometry(), bulb_for(CasingGeometry())
    capture = bulb_search.capture_ranges(casing, geometry)
    assert 1e3 * casing.radial_clearance < capture["lateral_mm"] < 1e3 * casing.bore_radius
    assert bulb_search.capture_ranges(casing, geometry, friction=0.5)["lateral_mm"] < capture["lateral_mm"]
    assert 0.0 < capture["angle_deg"] < np.degrees(casing.pin_clearance / (2 * geometry.base_radius))
    narrow = capture["lateral_mm"] / 4  # 4 sigma radially inside: more than 99.9 % of a 2-D Gaussian
    wide_angle = capture["angle_deg"] * 3
    assert bulb_search.choose_dims(_box_space(narrow, wide_angle), capture) == ("angle_deg",)
    assert bulb_search.choose_dims(_box_space(capture["lateral_mm"], wide_angle), capture) == bulb_search.SEARCH_DIMS
    assert bulb_search.choose_dims(_box_space(capture["lateral_mm"], capture["angle_deg"] / 4), capture) == \
        ("lateral_y_mm", "lateral_z_mm")
    # a prior the contact captures entirely still turns the pins into the slots
    assert bulb_search.choose_dims(_box_space(narrow, capture["angle_deg"] / 4), capture) == ("angle_deg",)
    share = bulb_search.captured(_box_space(narrow, wide_angle), capture)
    assert share["lateral"] > 0.999 and 0.2 < share["angle"] < 0.4  # +-1/3 sigma of a Gaussian: 0.26
    with pytest.raises(ValueError, match="coverage"):
        bulb_search.choose_dims(_box_space(narrow, wide_angle), capture, coverage=1.5)
    with pytest.raises(ValueError, match="lateral_mm"):
        bulb_search.choose_dims(_box_space(narrow, wide_angle), {"angle_deg": 1.0})
    with pytest.raises(ValueError, match="friction"):
        bulb_search.capture_ranges(friction=-0.1)
    with pytest.raises(ValueError, match="dims"):
        _box_space(1.0, 1.0, dims=("angle",))
    with pytest.raises(ValueError, match="dims"):
        _box_space(1.0, 1.0, dims=("angle_deg", "angle_deg"))
    with pytest.raises(ValueError, match="search_dims"):
        BulbScenario(search_dims="angle_deg")


@pytest.mark.parametrize("method", experiment.METHODS)
def test_a_searcher_in_the_angle_alone_starts_at_the_mean_stays_in_its_bounds_and_holds_the_lateral(method):
    from pitrepro.search.gmm import GaussianMixture

    mixture = GaussianMixture([0.6, 0.4], [[0.0, 0.0, 0.0], [1.0, -1.0, 2.0]],
                              [np.diag([9.0, 9.0, 12.0]), np.diag([6.0, 9.0, 9.0])])
    space = SearchSpace(mixture, np.array([0.45, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]), dims=("angle_deg",))
    assert space.searched.d == 1 and space.searched.mean()[0] == pytest.approx(mixture.mean()[2])
    path = bulb_search.SearchPath(space, method, 5.0, 6.0, np.random.default_rng(0))
    samples = np.array([path.at(i) for i in range(path.n)])
    angle = path.searched_samples
    assert path.bounds.shape == (2, 1) and angle.shape == (path.n, 1)
    assert np.allclose(samples[0], mixture.mean())
    assert np.allclose(samples[:, :2], mixture.mean()[:2]) and np.allclose(samples[:, 2], angle[:, 0])
    assert np.all(angle >= path.bounds[0] - 1e-9) and np.all(angle <= path.bounds[1] + 1e-9)
    step = np.abs(np.diff(angle[:, 0])) / bulb_search.SEARCH_DT
    assert step.max() <= 6.0 * (1 + 1e-9) and np.median(step) > 3.0  # it moves, within the limit
    sigma = np.sqrt(space.searched.covariance()[0, 0])
    assert np.ptp(angle) > sigma  # it sweeps both ways from the mean, not one side
    assert angle.min() < mixture.mean()[2] < angle.max()
    # the whole space searched: the path of the three coordinates as before
    assert space.with_dims(bulb_search.SEARCH_DIMS).searched.d == 3


def test_a_trial_searching_the_angle_alone_locks():
    """Seed 1's plate with the angle alone searched: the lateral position stays at the prior's mean, the rounded
    bottom centres the base in the bore (the registration's lateral error is within the capture range), the pins
    find the slots and the bulb locks."""
    plate = PlatePose.random(np.random.default_rng([1, 5]))
    result = experiment.run_bulb_trial(BulbScenario(plate=plate, seed=1, search_dims=("angle_deg",)))
    s = result.summary()
    assert s["success"], s["failure"]
    assert s["search_dims"] == "angle_deg" and result.space.dims == ("angle_deg",)
    assert np.allclose(result.path[:, :2], result.space.mixture.mean()[:2])
    assert s["registration_error_mm"] < bulb_search.capture_ranges()["lateral_mm"]


def test_the_force_summary_takes_each_methods_peaks_and_p99s():
    """Medians, the largest peak, the ratio and the count above 60 N per method, in the table's order; a run
    without forces (no episode) is left out."""
    table = [{"method": "spiral", "contact_force_peak_N": 70.0, "contact_force_p99_N": 2.0},
             {"method": "spiral", "contact_force_peak_N": 30.0, "contact_force_p99_N": 4.0},
             {"method": "ergodic", "contact_force_peak_N": 10.0, "contact_force_p99_N": 1.0},
             {"method": "ergodic", "contact_force_peak_N": None, "contact_force_p99_N": None}]
    spiral, ergodic = experiment.force_summary(table)
    assert spiral == {"method": "spiral", "n": 2, "peak_median_N": 50.0, "peak_max_N": 70.0, "p99_median_N": 3.0,
                      "ratio": pytest.approx(50.0 / 3.0), "above_60": 1}
    assert ergodic["n"] == 1 and ergodic["above_60"] == 0 and ergodic["ratio"] == 10.0


def test_the_replay_starts_at_the_found_pose_and_then_ignores_the_measured_pose_the_policy_follows():
    """The contrast of the moving housing: after the detection the policy's next pose is taken from the measured
    pose (the bulb moved with the housing: its command moves with it), the replay's is the demonstration's sample
    moved to the found pose, whatever is measured."""
    from pitrepro.execution import PolicyExecutor

    demo, policy = experiment.demonstration(), experiment.demonstration_policy()
    p0, q0 = np.array([0.45, 0.05, 0.12]), Q.from_rotation_vector([0.1, 2.0, 0.3])
    replay = experiment.ReplayInsertion(demo, 1e-3)
    replay.reset(p0, q0)
    first = replay.step(p0, q0)
    assert np.allclose(first.p_d, p0) and abs(abs(float(first.q_d @ q0)) - 1.0) < 1e-9 and not first.done
    executor = PolicyExecutor(policy, dt=1e-3)
    executor.reset(p0, q0)
    for _ in range(400):  # both well into the insertion
        c_policy = executor.step(p0, q0)
        c_replay = replay.step(p0, q0)
    shifted = p0 + Q.rotate(q0, np.array([0.0, 0.002, 0.0]))  # the housing carried the bulb 2 mm sideways
    moved_policy = executor.step(shifted, q0).p_d - c_policy.p_d
    moved_replay = replay.step(shifted, q0).p_d - c_replay.p_d
    assert np.linalg.norm(moved_policy - (shifted - p0)) < 0.5e-3  # follows (to the one period's own advance)
    assert np.linalg.norm(moved_replay) < 0.1e-3  # one demonstrated sample further, nothing of the 2 mm
    with pytest.raises(ValueError, match="sampled"):
        experiment.ReplayInsertion(demo, 2e-3)


def test_the_moving_housing_sweeps_conditions_are_checked_before_a_trial_runs():
    assert experiment.check_motion_arguments("replay_1Hz", 10.0, 3) == ("replay", 1.0)
    for arguments, field in ((("replay_2Hz", 1.0, 0), "condition"), (("policy_1Hz", 11.0, 0), "amplitude"),
                             (("policy_1Hz", 1.0, -2), "seed")):
        with pytest.raises(ValueError, match=field):
            experiment.check_motion_arguments(*arguments)
        with pytest.raises(ValueError, match=field):
            experiment.run_motion_trial(*arguments)
    with pytest.raises(ValueError, match="insertion"):
        experiment.run_motion_trial("policy_1Hz", 1.0, 0, insertion="replay")
    with pytest.raises(ValueError, match="housing_bandwidth"):
        experiment.check_motion_arguments("policy_1Hz", 1.0, 0, housing_bandwidth=2.0)


def test_the_replay_locks_on_a_static_housing():
    """On a static housing the replay from the found pose is the demonstration itself: it locks, as the
    policy does (the trial of test_a_trial_finds_the_slots_inserts_and_locks, the replay after the detection)."""
    row = experiment.run_motion_trial("replay_0.5Hz", 0.0, 3)
    assert row["insertion"] == "replay" and row["found"] and row["success"], row["failure"]
