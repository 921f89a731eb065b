"""The bayonet-bulb experiment of Sec. V (Figs. 7 and 8): find the initial pose by vision and a search by
contact, then insert and lock the bulb with the invariant policy and the AIC, on an inclined plate whose pose the
robot does not know, optionally with the housing moved by a hand. A scenario of
:func:`pitrepro.experiments.episode.run_episode`, as the wire experiment is:

1. **Teaching** (:func:`teaching`, once per process): 32 views of the casing on the horizontal plate give the model
   ``P_0`` and the GMM prior of the initial pose (:mod:`pitrepro.vision.prior`); the demonstration
   (:func:`demonstration`: insert to the groove, pause, turn by the lock angle, hold) is encoded once as an
   :class:`~pitrepro.representation.InvariantPolicy`.
2. **Vision** at the trial: a view ``P_1`` registered against ``P_0`` and checked against the capture's depth
   image (:func:`pitrepro.vision.prior.locate`), retried from the further camera poses of :data:`RETRY_TURNS_DEG`
   when refused (``n_views``); the prior moved by ``T_a T_b T_a^-1``; every view refused ends the trial as
   ``"registration: ..."``.
3. **Search** (:class:`BulbTask`, mode ``"search"``): the AIC presses the bulb lightly along the prior's axis while
   the searcher (:mod:`pitrepro.experiments.bulb_search`) moves it over the moved prior, in the coordinates the
   prior leaves uncertain beyond the parts' capture range (:func:`choose_dims`); the pins dropping into
   the slots, read from position and force only (:meth:`BulbTask._detect`: a rest on the casing, then the
   advance), ends it (confirmed by the insertion advancing, else the search resumes).
4. **Insertion and lock** (mode ``"policy"``): from the found pose the policy's executor and the AIC with its
   variable stiffness insert and turn the bulb.

Success is judged once (:func:`judge`): the bulb locked (:func:`pitrepro.sim.bulb.lock_state`) before ``t_max``,
the initial pose found within ``search_limit``. The episode runner guards every period: a protective stop on the
contact force averaged over a few ms, and a :func:`workspace` about the located casing (what the robot knows)
that the commanded and the measured TCP must stay in. The housing held by a hand
(:class:`HousingDrive`) is a driven body moved through the dynamics by a seeded band-limited operator motion.
Why the search covers what it covers and how the detection decides: ``docs/departures.md#experiments``.
"""

import dataclasses
import functools
import math
import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.data import Demo
from pitrepro.execution import ExecutorParams, PolicyExecutor, Replay, moved_to_start, qmul
from pitrepro.experiments.bulb_search import (METHODS, SEARCH_DT, SearchPath, SearchSpace, capture_ranges, check_dims,
                                              choose_dims)
from pitrepro.experiments.episode import BlockTable, ProtectiveStop, Run, Workspace, run_episode, tuple_rows
from pitrepro.representation import InvariantPolicy
from pitrepro.sim.casing import (CASING_CONTACT_DAMPING, CASING_FRICTION, MAX_INCLINATION, CasingGeometry, PlatePose,
                                 add_casing, casing_frame, pose_matrix)

#: Work camera: 0.45 m from the nominal plate centre, above and to the side (as the vision bench).
WORK_CAMERA_OFFSET = (-0.2, 0.15, 0.38)
#: Teaching plate pose (horizontal, at the nominal position).
TEACHING_PLATE = PlatePose()
#: Farthest plate centre from the robot base that the FR3 reaches with the bulb (m).
MAX_REACH = 0.75
#: What runs from the found pose (:attr:`BulbScenario.insertion`): the invariant policy, or the demonstration's
#: replay (:class:`ReplayInsertion`).
INSERTIONS = ("policy", "replay")
#: Largest amplitude of the hand's motion of the housing (deg and mm), :attr:`BulbScenario.housing_amplitude`.
MAX_HOUSING_AMPLITUDE = 10.0


def _finite(value, name, low=None, high=None, positive=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")
    return value


def _seed(value, name="seed") -> int:
    """``value`` as a seed of :func:`numpy.random.default_rng`: a non-negative integer (a ValueError naming it)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class BulbScenario:
    """One trial: plate pose, housing motion, search method, seed and limits (SI units unless named).

    ``grasp_angle_deg = None`` draws the bulb's rotation in the gripper from ``seed`` (uniform in
    ``±grasp_max_deg``).
    """

    plate: PlatePose = field(default_factory=PlatePose)  #: where the casing is (unknown to the robot)
    method: str = "ergodic"  #: one of :data:`METHODS`
    #: what runs from the found pose (:data:`INSERTIONS`): ``"policy"``, the invariant policy's executor; ``"replay"``,
    #: the demonstration replayed sample by sample from the found pose (the baseline of the moving housing)
    insertion: str = "policy"
    #: the bulb's bottom (:data:`pitrepro.sim.bulb.BOTTOMS`): ``"rounded"`` centres the base in the bore from
    #: millimetres off the axis; ``"flat"`` is the ablation without that self-centring
    bottom: str = "rounded"
    seed: int = 0  #: camera noise, grasp error, sampling, housing motion
    housing_amplitude: float = 0.0  #: the hand's motion of the housing: peak rotation (deg) and translation (mm)
    housing_bandwidth: float = 0.5  #: Hz
    housing_speed_cap_deg: float = 10.0  #: deg/s (and the same number in mm/s for the translation)
    grasp_angle_deg: float | None = None  #: rotation of the bulb about its axis in the gripper
    grasp_max_deg: float = 5.0  #: bound of the drawn grasp rotation
    grasp_std_deg: float = 3.0  #: grasp uncertainty added to the prior's angle
    search_speed: float = 6.0  #: speed limit of the searcher, search units (lateral units, deg) per s
    search_lateral_unit_mm: float = 1.0  #: mm per lateral search unit (:class:`SearchSpace`)
    #: the searched coordinates (names of :data:`~pitrepro.experiments.bulb_search.SEARCH_DIMS`); None: chosen
    #: from the prior and the parts' capture ranges (:func:`~pitrepro.experiments.bulb_search.choose_dims`)
    search_dims: tuple | None = None
    search_limit: float = 30.0  #: the search fails after this long, s
    t_max: float = 40.0  #: the trial ends after this long, s
    standoff: float = 0.010  #: start this far back along the prior's axis, m
    approach_speed: float = 0.01  #: of the spring target along the axis, m/s
    press_depth: float = 0.004  #: spring target beyond the taught initial pose along the axis, m
    press_stiffness: float = 400.0  #: axial stiffness of the search, N/m
    policy_press: float = 3.0  #: axial force the AIC's force feedback keeps on the bulb during the policy, N
    lateral_stiffness: float = 100.0  #: lateral stiffness of the search, N/m
    twist_stiffness: float = 10.0  #: stiffness about the axis in the search, N m/rad
    tilt_stiffness: float = 3.0  #: stiffness of the tilt in the search, N m/rad
    #: the bulb rested on the casing while the low-passed axial contact force stayed within this band for
    #: ``rest_time``, N: the search's spring presses the pins on the rim with :attr:`press_force`; the lower bound
    #: (a tenth of it) is what a bulb sliding over the mouth's edge into the slots carries for a moment while the
    #: spring's target still comes in (free motion reads an order of magnitude less: the arm's inertia under the
    #: search's motion); above the upper bound (twice the press force) the spring is stretched twice as far as on
    #: the rim, so the bulb stopped some 5 mm short of it, on something other than the mouth (the casing's
    #: outside, the mount, the plate), or it is wedged
    rest_force_min: float = 0.2
    rest_force_max: float = 4.0
    #: the force within the band this long: the bulb rested on the casing (a few periods of the contact's chatter
    #: and of the force's 20 ms low-pass), s
    rest_time: float = 0.05
    #: the advance must come within this long of the end of that rest, s (a bulb sliding from the mouth's edge
    #: into the slots at ``approach_speed`` takes a few hundred ms; an advance long after the last rest is not a
    #: drop)
    drop_window: float = 1.0
    contact_force: float = 0.8  #: the resting position is tracked while the axial force is above this, N
    drop_threshold: float = 0.0012  #: axial advance beyond the resting position that detects the slots, m
    #: where the pins would rest on the rim relative to the prior's initial pose (minus the pin radius), m; the
    #: reference of the advance when the bulb was never still on the rim before it dropped in (it touched the
    #: mouth's edge and slid over it into the slots)
    expected_rest: float = -0.001
    force_limit: float = 150.0  #: protective stop, N (as the wire experiment)
    #: the protective stop reads the contact force averaged over this long (a robot's collision reflex), s
    protective_window: float = 0.005
    #: the workspace (:func:`workspace`), a box about the located casing's axis: this far behind the mouth (the
    #: start is ``standoff`` behind it), m
    workspace_back: float = 0.03
    workspace_past_insertion: float = 0.003  #: this far beyond the demonstrated insertion's depth, m
    workspace_lateral: float = 0.03  #: this far from the axis across it, m
    #: an error added to the registration, to test what a wrong one does: a shift (mm) and a rotation vector (deg)
    #: in the located casing frame (x along its axis, about the mouth's centre)
    registration_offset_mm: tuple = (0.0, 0.0, 0.0)
    registration_turn_deg: tuple = (0.0, 0.0, 0.0)
    hold: float = 0.2  #: locked this long ends the trial, s
    #: this long after a detection the bulb must have advanced by ``verify_advance`` along the axis, or the
    #: detection was false and the search resumes (0: never checked), s
    verify_time: float = 0.3
    verify_advance: float = 0.001  #: m
    measure_every: int = 10
    frame_every: int = 40

    def __post_init__(self):
        if not isinstance(self.plate, PlatePose):
            raise ValueError(f"plate must be a PlatePose, got {type(self.plate).__name__}")
        reach = float(np.linalg.norm(self.plate.position()))
        if reach > MAX_REACH:
            raise ValueError(f"plate out of reach: its centre is {reach:.2f} m from the robot base (max {MAX_REACH})")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.insertion not in INSERTIONS:
            raise ValueError(f"insertion must be one of {INSERTIONS}, got {self.insertion!r}")
        from pitrepro.sim.bulb import BOTTOMS

        if self.bottom not in BOTTOMS:
            raise ValueError(f"bottom must be one of {BOTTOMS}, got {self.bottom!r}")
        _seed(self.seed, "seed")
        _finite(self.housing_amplitude, "housing_amplitude", 0.0, MAX_HOUSING_AMPLITUDE)
        for name in ("housing_bandwidth", "housing_speed_cap_deg", "search_speed", "search_lateral_unit_mm",
                     "search_limit", "t_max",
                     "standoff", "approach_speed", "press_depth", "press_stiffness", "policy_press",
                     "lateral_stiffness", "twist_stiffness", "tilt_stiffness", "rest_force_min", "rest_force_max",
                     "rest_time", "contact_force", "drop_window", "drop_threshold", "force_limit", "protective_window",
                     "workspace_back", "workspace_past_insertion", "workspace_lateral", "hold"):
            _finite(getattr(self, name), name, positive=True)
        if not self.rest_force_min <= self.contact_force < self.press_force < self.rest_force_max:
            raise ValueError(f"the rest band [rest_force_min, rest_force_max] = [{self.rest_force_min:g}, "
                             f"{self.rest_force_max:g}] N must contain contact_force ({self.contact_force:g} N) and "
                             f"the press force ({self.press_force:g} N), in that order")
        if self.workspace_back <= self.standoff:
            raise ValueError(f"workspace_back must exceed standoff ({self.standoff:g} m: the start), got "
                             f"{self.workspace_back!r}")
        for name, bound in (("registration_offset_mm", 100.0), ("registration_turn_deg", 180.0)):
            value = getattr(self, name)
            if np.shape(value) != (3,):
                raise ValueError(f"{name} must be three numbers, got {value!r}")
            for v in value:
                _finite(v, name, -bound, bound)
        _finite(self.expected_rest, "expected_rest", -0.01, 0.01)
        _finite(self.verify_time, "verify_time", 0.0, 5.0)
        _finite(self.verify_advance, "verify_advance", positive=True)
        _finite(self.grasp_max_deg, "grasp_max_deg", 0.0, 20.0)
        _finite(self.grasp_std_deg, "grasp_std_deg", 0.0, 20.0)
        if self.grasp_angle_deg is not None:
            _finite(self.grasp_angle_deg, "grasp_angle_deg", -20.0, 20.0)
        if self.search_limit > self.t_max:
            raise ValueError("search_limit must not exceed t_max")
        if self.search_dims is not None:
            object.__setattr__(self, "search_dims", check_dims(self.search_dims, "search_dims"))
        if int(self.measure_every) < 1 or int(self.frame_every) < 1:
            raise ValueError("measure_every and frame_every must be >= 1")

    @property
    def press_force(self) -> float:
        """The search spring's force on the pins resting on the rim at the registered pose,
        ``press_stiffness (press_depth - expected_rest)``, N."""
        return self.press_stiffness * (self.press_depth - self.expected_rest)

    def grasp_angle(self) -> float:
        """The bulb's rotation in the gripper about its axis, rad."""
        if self.grasp_angle_deg is not None:
            return math.radians(self.grasp_angle_deg)
        rng = np.random.default_rng([int(self.seed), 31])
        return math.radians(rng.uniform(-self.grasp_max_deg, self.grasp_max_deg))


# ------------------------------------------------------------------------------------------ teaching
#: Durations (s) of the demonstration: insert, pause, turn, hold.
DEMO_TIMES = (1.0, 0.5, 1.2, 0.4)
#: How far beyond the groove depth the demonstrator pushes the bulb before turning, m (see :func:`demonstration`).
PUSH_IN = 0.001


def demonstration(casing: CasingGeometry = CasingGeometry(), plate: PlatePose = TEACHING_PLATE, seed: int = 7,
                  dt: float = 1e-3, position_noise: float = 5e-6, orientation_noise: float = 5e-5,
                  push_in: float = PUSH_IN) -> Demo:
    """The noisy demonstration at the teaching pose: from the casing frame (pins in the mouth's plane, over the
    slots) insert to ``push_in`` beyond the groove depth with a minimum-jerk profile (the demonstrator presses
    the pins onto the bottom of the slots; the casing stops them there), pause, turn by the lock angle about the
    axis, hold (:data:`DEMO_TIMES`)."""
    if not (math.isfinite(push_in) and 0.0 <= push_in <= 0.003):
        raise ValueError(f"push_in must be in [0, 3] mm, got {push_in!r}")
    from pitrepro.data import _minimum_jerk

    C = casing_frame(plate, casing)
    insert, pause, turn, hold = DEMO_TIMES
    t = np.arange(int(round(sum(DEMO_TIMES) / dt)) + 1) * dt
    depth = (casing.groove_depth + push_in) * _minimum_jerk(t / insert)
    angle = casing.lock_angle * _minimum_jerk((t - insert - pause) / turn)
    rng = np.random.default_rng(seed)
    positions = C[:3, 3] + np.outer(depth, C[:3, 0]) + rng.normal(scale=position_noise, size=(len(t), 3))
    qc = Q.quaternion_from_matrix(C[:3, :3])
    q = Q.multiply(qc, Q.from_rotation_vector(np.outer(angle, [1.0, 0.0, 0.0])))
    q = Q.multiply(q, Q.from_rotation_vector(rng.normal(scale=orientation_noise, size=(len(t), 3))))
    return Demo(t=t, positions=positions, quaternions=Q.canonical(q), dt=dt)


@functools.lru_cache(maxsize=2)
def demonstration_policy(seed: int = 7) -> InvariantPolicy:
    """The invariant policy of :func:`demonstration` (cached per process)."""
    demo = demonstration(seed=seed)
    return InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)


def work_camera(turn_deg: float = 0.0):
    """The work camera (424 x 240 D435i) looking at the nominal plate centre from :data:`WORK_CAMERA_OFFSET`,
    turned by ``turn_deg`` about the vertical through that centre (the further views of :data:`RETRY_TURNS_DEG`)."""
    from pitrepro.sim.casing import NOMINAL_PLATE_POSITION
    from pitrepro.sim.camera import Camera
    from pitrepro.vision.camera import CameraIntrinsics, look_at

    turn = math.radians(_finite(turn_deg, "turn_deg", -180.0, 180.0))
    c, s = math.cos(turn), math.sin(turn)
    x, y, z = WORK_CAMERA_OFFSET
    nominal = np.array(NOMINAL_PLATE_POSITION)
    eye = nominal + (c * x - s * y, s * x + c * y, z)
    return Camera(look_at(eye, nominal), CameraIntrinsics.d435i(424, 240))


#: The camera's views of a trial in turn until one is accepted (:func:`pitrepro.vision.prior.locate_with_retries`):
#: the work camera, then turned by these angles (deg) about the vertical through the nominal plate centre (the
#: same distance and elevation: another side of the casing, past what blocked the first view).
RETRY_TURNS_DEG = (0.0, 40.0, -40.0)


@functools.lru_cache(maxsize=2)
def teaching(n_views: int = 32, seed: int = 0):
    """The teaching of vision (cached per process): ``(Teaching, casing frame at the teaching pose (4, 4))``.

    ``n_views`` views at 424 x 240 of the casing on the horizontal plate; the taught initial pose is the casing
    frame.
    """
    import pybullet as p

    from pitrepro.vision.camera import CameraIntrinsics
    from pitrepro.vision.prior import capture_views, teach, teaching_cameras

    client = p.connect(p.DIRECT)
    try:
        casing = add_casing(client, TEACHING_PLATE)
        frame = casing.frame()
        cameras = teaching_cameras(frame[:3, 3], n=n_views, intrinsics=CameraIntrinsics.d435i(424, 240))
        views = capture_views(client, cameras, casing.body_ids, np.random.default_rng(seed))
    finally:
        p.disconnect(client)
    return teach(views, frame, np.random.default_rng(seed + 1)), frame


#: The bulb rests on something when its axial speed stays below this (m/s) for ``BulbScenario.rest_time`` s in
#: contact.
SETTLED_SPEED = 0.004
#: Per-step gain of the low-pass of the axial force (a 20 ms time constant at 1 kHz).
FORCE_FILTER = 0.05
# ------------------------------------------------------------------------------------------ the task
class BulbTask:
    """Command source and controller of one trial (both in one object: the search hands over to the policy).

    Mode ``"search"``: the spring target comes in along the axis at ``approach_speed`` up to ``press_depth``
    beyond the prior's initial pose, the lateral position and angle follow the searcher's path; constant-stiffness
    AIC.  Detection (module docstring) switches to mode ``"policy"``: a :class:`PolicyExecutor` from the measured
    pose and the variable-stiffness AIC.
    """

    def __init__(self, scenario: BulbScenario, space: SearchSpace, path, policy: InvariantPolicy,
                 torque_limits, dt: float, executor: ExecutorParams | None = None, aic: AICParameters | None = None):
        self.scenario, self.space, self.path, self.policy = scenario, space, path, policy
        self.dt = dt
        lateral, tilt = scenario.lateral_stiffness, scenario.tilt_stiffness
        search_aic = AICParameters(variable_stiffness=False, k_p_max=[scenario.press_stiffness, lateral, lateral],
                                   k_o_max=[scenario.twist_stiffness, tilt, tilt])
        self.search_controller = AdaptiveImpedanceController(search_aic, torque_limits, dt)
        aic = aic or AICParameters(k_f=[1.0, 0.0, 0.0], f_d=[scenario.policy_press, 0.0, 0.0])
        self.policy_controller = AdaptiveImpedanceController(aic, torque_limits, dt)
        if scenario.insertion == "policy":
            self.executor = PolicyExecutor(policy, dt=dt, params=executor or ExecutorParams())
        else:
            self.executor = ReplayInsertion(demonstration(), dt)
        self.mode = "search"
        self.k = 0
        self.found_at = None
        self.found_pose = None
        self.false_detections = 0  # detections the insertion did not confirm (the search resumed)
        self._check_at = None  # when to check the advance since the detection, s
        self._found_axial = 0.0
        self.rest = None  # low-passed axial position while resting on something
        self.rested_at = None  # the last time the bulb had rested on the casing for rest_time, s
        self.pressed = 0  # periods the axial force has been within the rest band
        self.axial = float("nan")
        self.axial_force = 0.0
        self.axial_speed = 0.0
        self.settled = 0
        R = Q.matrix_from_quaternion(space.reference_quaternion)
        self._axes = tuple(tuple(float(v) for v in R[:, j]) for j in range(3))  # the prior frame's x, y, z axes
        self._origin = tuple(float(v) for v in space.reference_position)
        self._q_ref = tuple(float(v) for v in space.reference_quaternion)
        self._lateral_unit = float(space.lateral_unit)
        self._segment_at, self._segment = None, None
        self._zero = np.zeros(3)

    # --- source
    def start(self, robot, state) -> None:
        self.k = 0

    def _search_command(self, t):
        scenario = self.scenario
        j = t / SEARCH_DT
        i = int(j)
        a = min(max(j - i, 0.0), 1.0)
        if i != self._segment_at:  # the path's samples i and i + 1 (the same for SEARCH_DT / dt periods)
            self._segment = self.path.at(i).tolist(), self.path.at(i + 1).tolist()
            self._segment_at = i
        x0, x1 = self._segment
        y, z, theta = ((1 - a) * x0[0] + a * x1[0], (1 - a) * x0[1] + a * x1[1], (1 - a) * x0[2] + a * x1[2])
        axial = min(-scenario.standoff + scenario.approach_speed * t, scenario.press_depth)
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = self._axes
        y, z = self._lateral_unit * y, self._lateral_unit * z
        px, py, pz = self._origin
        p_d = np.array((px + axial * ax + y * bx + z * cx, py + axial * ay + y * by + z * cy,
                        pz + axial * az + y * bz + z * cz))
        half = 0.5 * math.radians(theta)
        q_d = np.array(qmul(self._q_ref, (math.cos(half), math.sin(half), 0.0, 0.0)))
        return p_d, q_d

    def __call__(self, state):
        t = self.k * self.dt
        self.k += 1
        if self._check_at is not None and t >= self._check_at:
            self._check_at = None
            if self._axial_of(state.position) - self._found_axial < self.scenario.verify_advance:
                # the pins did not go in (e.g. the housing moved away under them): not the initial pose
                self.mode, self.found_at, self.found_pose = "search", None, None
                _hand_over(self.policy_controller, self.search_controller)
                self.false_detections += 1
                self.rest, self.rested_at, self.settled, self.pressed = None, None, 0, 0  # it must rest again
        if self.mode == "search":
            (ax, ay, az), (px, py, pz) = self._axes[0], self._origin
            x, y, z = state.position.tolist()
            self.axial = (x - px) * ax + (y - py) * ay + (z - pz) * az
            # the environment pushes the bulb back along -x; contacts chatter from step to step: a low-pass
            self.axial_force += FORCE_FILTER * (-float(state.wrench[0]) - self.axial_force)
            vx, vy, vz = state.linear_velocity.tolist()
            self.axial_speed = vx * ax + vy * ay + vz * az
            if self._detect(t):
                self.mode = "policy"
                _hand_over(self.search_controller, self.policy_controller)
                self.found_at = t
                self.found_pose = (state.position.copy(), state.quaternion.copy())
                self.executor.reset(state.position, state.quaternion)
                self._found_axial = self.axial
                if self.scenario.verify_time > 0:
                    self._check_at = t + self.scenario.verify_time
            else:
                p_d, q_d = self._search_command(t)
                return p_d, q_d, 0.0, self._zero, 0.0, False
        c = self.executor.step(state.position, state.quaternion)
        return c.p_d, c.q_d, c.nu, c.omega, c.s, c.done

    def _axial_of(self, position) -> float:
        (ax, ay, az), (px, py, pz) = self._axes[0], self._origin
        x, y, z = position.tolist()
        return (x - px) * ax + (y - py) * ay + (z - pz) * az

    def _detect(self, t) -> bool:
        """The pins dropped into the slots: the bulb rested on the casing (the axial force within the band
        ``rest_force_min .. rest_force_max`` for ``rest_time``), then, within ``drop_window`` of that rest,
        advanced by ``drop_threshold`` beyond where it rested (never shallower than the rim at the registered
        pose, ``expected_rest``). An advance with no rest before it (a bulb in free motion) is not a drop."""
        scenario = self.scenario
        force = self.axial_force
        if scenario.rest_force_min < force < scenario.rest_force_max:
            self.pressed += 1
            if self.pressed * self.dt >= scenario.rest_time:
                self.rested_at = t
        else:
            self.pressed = 0
        if force > scenario.contact_force and abs(self.axial_speed) < SETTLED_SPEED:
            self.settled += 1
            if self.settled * self.dt >= scenario.rest_time:  # resting on something: track where
                alpha = self.dt / 0.05  # 50 ms low-pass of the resting position
                self.rest = self.axial if self.rest is None else self.rest + alpha * (self.axial - self.rest)
            return False
        self.settled = 0
        # never rested on the casing, or long ago, or pressed harder than resting on it: not a drop
        if self.rested_at is None or t - self.rested_at > scenario.drop_window or force >= scenario.rest_force_max:
            return False
        # rested short of the rim (the rounded bottom on the mouth's edge off the axis, then sliding into the
        # bore: not a drop of the pins), or went in sliding over the edge: beyond the expected rest
        floor = scenario.expected_rest if self.rest is None else max(self.rest, scenario.expected_rest)
        return self.axial > floor + scenario.drop_threshold

    # --- controller
    @property
    def active_controller(self) -> AdaptiveImpedanceController:
        """The AIC of the current mode (what :meth:`torques` calls; the episode runner calls it directly)."""
        return self.search_controller if self.mode == "search" else self.policy_controller

    @property
    def last(self):
        """The active controller's log of its last period."""
        return self.active_controller.last

    def torques(self, state, p_d, q_d, nu, omega):
        return self.active_controller.torques(state, p_d, q_d, nu, omega)


class ReplayInsertion:
    """The baseline of the insertion: the demonstration replayed from the found pose, one sample per period.

    At :meth:`reset` the demonstrated trajectory is moved rigidly so that its first pose is the found pose
    (:func:`pitrepro.execution.moved_to_start`); from then on the measured pose is ignored, so a housing that moves
    after the detection leaves the replayed path where it was. The AIC is driven by the demonstration's own
    filtered ``ν, ω`` at each sample (:class:`pitrepro.execution.Replay`), as in the wire experiment's replay with
    the AIC. The command's phase is the replayed sample's time, s.
    """

    def __init__(self, demo: Demo, dt: float):
        if abs(demo.dt - dt) > 1e-12:
            raise ValueError(f"the demonstration is sampled at {demo.dt} s, the robot runs at {dt} s")
        self.demo, self.dt = demo, float(dt)
        self.replay = None

    def reset(self, position, quaternion) -> None:
        """Start the replay at the measured pose ``(position (3,), quaternion (4,))``."""
        positions, quaternions = moved_to_start(self.demo.positions, self.demo.quaternions, position, quaternion)
        self.replay = Replay(positions, quaternions, self.dt)

    def step(self, position=None, quaternion=None) -> "ReplayStep":
        c = self.replay.step()
        return ReplayStep(c.p_d, c.q_d, c.nu, np.array(c.omega), c.k * self.dt, c.done)


@dataclass(frozen=True, slots=True)
class ReplayStep:
    """One command of :class:`ReplayInsertion` (the fields :class:`BulbTask` reads of an executor's command)."""

    p_d: np.ndarray
    q_d: np.ndarray
    nu: float
    omega: np.ndarray
    s: float  #: the replayed sample's time, s
    done: bool


def _hand_over(outgoing: AdaptiveImpedanceController, incoming: AdaptiveImpedanceController) -> None:
    """Switch controllers without a torque jump: restart ``incoming`` from ``outgoing``'s last torque.

    ``incoming`` is reset (dither phase, inertia refresh) with its torque-rate limit starting from the last torque
    ``outgoing`` commanded (:meth:`AdaptiveImpedanceController.reset`), so that its first command moves from the
    torque the robot was given rather than from a stale one.
    """
    last = outgoing.last
    incoming.reset(tau_prev=None if last is None else last.tau)


class HousingDrive:
    """A hand moving the housing: ``drive_pose`` once per period with the pose at the end of the step.

    The motion (``rotation_vector``, ``angular_velocity``, ``translation``, ``velocity`` of ``t``) rotates the
    housing about its frame's origin (the mouth's centre) relative to its placed pose and shifts it.
    """

    def __init__(self, body, motion, dt: float, block: int = 1000):
        self.body, self.motion, self.dt = body, motion, dt
        self.place_p, self.place_q = body.placed_pose()
        self._table = BlockTable(self._rows, dt, block)

    def _rows(self, times):
        """The motion on a block of periods at once (the quaternions as one batch: the same numbers as row by
        row), as tuples of Python floats (what :meth:`apply` hands on per period)."""
        m = self.motion
        positions = self.place_p + np.asarray(m.translation(times))
        quaternions = Q.multiply(Q.from_rotation_vector(np.asarray(m.rotation_vector(times))), self.place_q)
        return tuple_rows(positions, quaternions, m.velocity(times), m.angular_velocity(times))

    def pose(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(position, quaternion, velocity, angular velocity)`` of the housing frame at time ``t``."""
        return tuple(np.array(v) for v in self._table.row(t))

    def apply(self, t) -> None:
        self.body.drive_pose(*self._table.row(t))


# ------------------------------------------------------------------------------------------ a trial
@dataclass
class BulbResult:
    """One judged trial: the episode's :class:`Run` (None when it never started), the vision and search data."""

    scenario: BulbScenario
    outcome: dict
    run: Run | None = None
    space: SearchSpace | None = None
    path: np.ndarray | None = None  #: the searcher's path up to the detection (or the end), (m, 3) search units
    cloud: np.ndarray | None = None
    located: object = None
    truth: np.ndarray | None = None  #: the true casing frame at the start (4, 4)
    info: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """``success, failure, search_time_s, registration_error_mm, registration_error_deg, locked_at_s, n_views``
        (the camera's views vision took) and the episode's summary (forces, duration, real-time factor) when it
        ran."""
        out = {"success": False, "failure": None, "search_time_s": None, "registration_error_mm": None,
               "registration_error_deg": None, "locked_at_s": None, "n_views": None}
        if self.run is not None:
            out.update(self.run.summary())
        out.update(self.outcome)
        return out


def _registration_outcome(located, before, after) -> dict:
    from pitrepro.vision.prior import registration_errors

    e = registration_errors(located.motion, before, after)
    E = np.linalg.inv(after) @ located.motion @ before
    angle = math.degrees(2.0 * math.acos(min(1.0, abs(float(Q.quaternion_from_matrix(E[:3, :3])[0])))))
    return {"registration_error_mm": e["position_mm"], "registration_error_deg": angle,
            "registration_axis_deg": e["axis_deg"], "registration_about_axis_deg": e["about_axis_deg"],
            "registration_fitness": float(getattr(located.registration, "fitness", float("nan")))}


def workspace(located_frame, scenario: BulbScenario, casing: CasingGeometry = CasingGeometry()) -> Workspace:
    """The box every motion of the trial stays in (enforced by the episode runner), about the located casing.

    Along the located casing's axis ``x`` (its frame ``located_frame (4, 4)``: what the robot knows, not the
    truth) from ``workspace_back`` behind the mouth to ``workspace_past_insertion`` beyond the demonstrated
    insertion's depth (``groove_depth + PUSH_IN``), ``workspace_lateral`` across it; a hand moving the housing
    widens it by the motion's peak translation and by its peak rotation's sweep at that depth.
    """
    frame = np.asarray(located_frame, dtype=float)
    if frame.shape != (4, 4) or not np.all(np.isfinite(frame)):
        raise ValueError(f"located_frame must be a finite 4x4 pose, got shape {frame.shape}")
    depth = casing.groove_depth + PUSH_IN + scenario.workspace_past_insertion
    hand = 1e-3 * scenario.housing_amplitude + depth * math.sin(math.radians(scenario.housing_amplitude))
    back, depth, lateral = scenario.workspace_back + hand, depth + hand, scenario.workspace_lateral + hand
    R = Q.matrix_from_quaternion(Q.quaternion_from_matrix(frame[:3, :3]))  # orthonormal to rounding
    return Workspace(frame[:3, 3] + 0.5 * (depth - back) * R[:, 0], (0.5 * (depth + back), lateral, lateral), R)


def _perturbed(located, scenario: BulbScenario, taught, frame_before):
    """``located`` with the scenario's registration error (``registration_offset_mm``, ``registration_turn_deg``
    in the located casing frame) added to its motion, and the prior moved by that motion; unchanged without."""
    if not any(scenario.registration_offset_mm) and not any(scenario.registration_turn_deg):
        return located
    E = pose_matrix(1e-3 * np.asarray(scenario.registration_offset_mm, dtype=float),
                    Q.from_rotation_vector(np.radians(np.asarray(scenario.registration_turn_deg, dtype=float))))
    motion = located.motion @ frame_before @ E @ np.linalg.inv(frame_before)
    T_a = taught.T_a
    return dataclasses.replace(located, motion=motion, T_b=np.linalg.inv(T_a) @ motion @ T_a,
                               prior=taught.prior.moved(motion))


def run_bulb_trial(scenario: BulbScenario, on_frame=None, world_hook=None, task_hook=None,
                   view_hook=None) -> BulbResult:
    """Run one trial (module docstring) and judge it.

    ``on_frame(world, t)`` is passed to the episode (e.g. :meth:`pitrepro.viz.Scene.capture`);
    ``world_hook(world, casing)`` is called once the world is built (e.g. to mirror it to Meshcat);
    ``task_hook(task)`` with the :class:`BulbTask` before the episode (its ``mode`` and ``found_at`` can be
    read during the run, e.g. by ``on_frame``); ``view_hook(image, n) -> image`` with each capture
    (:class:`pitrepro.vision.camera.DepthImage`, ``n`` from 1) before vision reads it (e.g. to block part of it).
    """
    from pitrepro.sim.bulb import bulb, bulb_for, lock_state
    from pitrepro.sim.world import SimulationDiverged, World, WorldConfig
    from pitrepro.sim.camera import Camera
    from pitrepro.vision.camera import image_to_points
    from pitrepro.vision.prior import locate_with_retries
    from pitrepro.vision.registration import RegistrationError

    taught, frame_before = teaching()
    policy = demonstration_policy()
    geometry = CasingGeometry()
    rng = np.random.default_rng([int(scenario.seed), 17])
    grasp = scenario.grasp_angle()
    # the robot's meshes only for a drawn run (the camera sees the casing alone, segmented)
    world = World(WorldConfig(tool=bulb(bulb_for(geometry, bottom=scenario.bottom)), seed=int(scenario.seed),
                              grasp_offset_rpy=(grasp, 0.0, 0.0),
                              visual_shapes=on_frame is not None or world_hook is not None))
    result = BulbResult(scenario=scenario, outcome={})
    try:
        driven = scenario.housing_amplitude > 0.0
        drive = dict(dt=world.config.dt, erp=world.config.contact_erp) if driven else {}
        casing = add_casing(world.client, scenario.plate, geometry, driven=driven, **drive)
        world.add_body(casing.housing)  # checks a driven housing's time step; the world carries its weight
        world.add_body(casing.plate)
        truth = casing.frame()
        result.truth = truth
        result.info["model"] = world.model  # the arm's rigid-body model (for force_budget)
        result.info.update(grasp_angle_deg=math.degrees(grasp))
        if world_hook is not None:
            world_hook(world, casing)
        # vision before the arm moves in (the arm at its home pose, out of the camera's view): the capture's
        # depth image, checked against the found pose (free space, coverage), and further views when refused
        cameras = [work_camera(turn) for turn in RETRY_TURNS_DEG]
        clouds = []

        def capture_at(pose):
            n = len(clouds) + 1
            draws = [int(scenario.seed), 19] if n == 1 else [int(scenario.seed), 19, n]
            image = Camera(pose, cameras[0].intrinsics).capture(world.client, np.random.default_rng(draws))
            if view_hook is not None:
                image = view_hook(image, n)
            cloud = image_to_points(image, casing.body_ids)
            clouds.append(cloud)
            return cloud, image

        started = time.perf_counter()
        try:
            located, n_views = locate_with_retries(capture_at, [c.pose for c in cameras], taught)
        except RegistrationError as error:
            result.cloud = clouds[-1] if clouds else None
            result.outcome = {"success": False, "failure": f"registration: {error}", "n_views": len(clouds)}
            return result
        result.cloud = clouds[n_views - 1]
        result.info["registration_s"] = time.perf_counter() - started
        result.info["n_views"] = n_views
        located = _perturbed(located, scenario, taught, frame_before)
        result.located = located
        bounds = workspace(located.motion @ frame_before, scenario, geometry)
        result.info["workspace"] = bounds
        registration = {**_registration_outcome(located, frame_before, truth), "n_views": n_views}
        space = SearchSpace.from_prior(located.prior, scenario.grasp_std_deg, 1e-3 * scenario.search_lateral_unit_mm)
        dims = scenario.search_dims or choose_dims(space, capture_ranges(geometry, bulb_for(geometry, bottom=scenario.bottom)))
        space = space.with_dims(dims)
        registration["search_dims"] = ",".join(dims)
        home_q = world.tcp_pose()[1]
        flipped = space.turned_half()
        if abs(float(home_q @ flipped.reference_quaternion)) > abs(float(home_q @ space.reference_quaternion)):
            space = flipped  # the half turn nearer the arm's home orientation
        path = SearchPath(space, scenario.method, scenario.search_limit, scenario.search_speed, rng)
        result.space, result.path = space, path
        start_p, start_q = space.pose(path.at(0), -scenario.standoff)
        try:
            world.reset_tcp(start_p, start_q)
        except ValueError as error:
            result.outcome = {"success": False, "failure": f"start pose not reachable: {error}", **registration}
            return result
        robot = world.robot
        task = BulbTask(scenario, space, path, policy, robot.torque_limits, robot.dt)
        if task_hook is not None:
            task_hook(task)
        disturbance = None
        if driven:
            from pitrepro.experiments.disturbances import OperatorMotion

            motion = OperatorMotion(scenario.housing_amplitude, bandwidth=scenario.housing_bandwidth,
                                    speed_cap_deg=scenario.housing_speed_cap_deg,
                                    rng=np.random.default_rng([int(scenario.seed), 23]),
                                    translation_amplitude=1e-3 * scenario.housing_amplitude,
                                    translation_speed_cap=1e-3 * scenario.housing_speed_cap_deg)
            disturbance = HousingDrive(casing.housing, motion, robot.dt)

        # a static housing does not move: its frame is the one read at the start
        casing_frame_now = casing.frame if driven else (lambda: truth)

        def measure(w, t):
            position, quaternion = w.tool_pose()
            state = lock_state(pose_matrix(position, quaternion), casing_frame_now(), geometry)
            return {"depth": state.depth, "angle": state.angle, "lateral": state.lateral, "tilt_deg": state.tilt_deg,
                    "inserted": state.inserted, "locked": state.locked, "mode": task.mode == "policy",
                    "axial": task.axial, "axial_force": task.axial_force,
                    "rest": float("nan") if task.rest is None else task.rest}

        locked_since = [None]

        def stop(step):
            if task.mode == "search" and step.t > scenario.search_limit:
                return f"initial pose not found within {scenario.search_limit:g} s"
            m = step.measurement
            if m is not None:
                if m["locked"]:
                    locked_since[0] = step.t if locked_since[0] is None else locked_since[0]
                    if step.t - locked_since[0] >= scenario.hold:
                        return "locked"
                else:
                    locked_since[0] = None
            return None

        try:
            run = run_episode(world, task, task, disturbance=disturbance, stop=stop, t_max=scenario.t_max,
                              measure=measure, measure_every=scenario.measure_every, contact_bodies=[casing.housing],
                              on_frame=on_frame, frame_every=scenario.frame_every, workspace=bounds,
                              protective_stop=ProtectiveStop(scenario.force_limit, window=scenario.protective_window))
        except SimulationDiverged as error:
            result.outcome = {"success": False, "failure": f"simulation diverged: {error}", **registration}
            return result
        run.info.update(found_at=task.found_at, scenario=scenario)
        result.run = run
        used = int(round((task.found_at if task.found_at is not None else float(run.t[-1])) / SEARCH_DT)) + 1
        result.path = np.array([path.at(i) for i in range(min(used, path.n))])
        result.outcome = {**judge(run, scenario, task, locked_since[0]), **registration,
                          "grasp_angle_deg": math.degrees(grasp), "registration_s": result.info["registration_s"],
                          "real_time_factor_median": run.real_time_factor_median,
                          "inclination_deg": math.degrees(scenario.plate.inclination)}
        return result
    finally:
        world.close()


def judge(run: Run, scenario: BulbScenario, task: BulbTask, locked_at) -> dict:
    """Success as defined for the bulb experiment (module docstring), why not, the search and lock times."""
    m = run.measurements
    failure = None
    if run.ended != "locked":
        if run.ended == "t_max":
            failure = "not locked before t_max" if task.found_at is not None else "not found before t_max"
        else:
            failure = run.ended
    depth = np.asarray(m.get("depth", np.zeros(0)))
    return {
        "success": failure is None,
        "failure": failure,
        "found": task.found_at is not None,
        "search_time_s": task.found_at,
        "locked_at_s": float(locked_at) if (locked_at is not None and failure is None) else None,
        "locked": failure is None,
        "final_depth_mm": float(1e3 * depth[-1]) if len(depth) else None,
        "false_detections": int(task.false_detections),
        "final_angle_deg": float(np.degrees(m["angle"][-1])) if len(depth) else None,
    }


#: The phases of a trial that :func:`force_budget` tells apart.
BUDGET_PHASES = ("search", "insertion", "turn", "locked")


def force_budget(result: BulbResult, casing: CasingGeometry = CasingGeometry()) -> dict:
    """Take a trial's contact forces apart: per phase, at the peak, and the steady terms of the insertion.

    Each period is in the phase of the last measurement before it: ``search`` (the searcher's mode),
    ``insertion`` (the policy, turned less than a tenth of the lock angle), ``turn``, ``locked``
    (:func:`pitrepro.sim.bulb.lock_state`). At the run's peak: the arm's change of momentum over the peak's step,
    ``|[Λ J Δq̇]_f| / dt`` (``impulse_N``; ``Λ = (J M⁻¹ J^T)⁻¹`` at the TCP, ``Δq̇`` the joint velocities' change
    over that step, from the log: the contact's impulse seen from the arm), and two impacts of the reflected mass
    ``m`` arriving at speed ``v``: on a rigid contact, stopped within one step, ``m v / dt``
    (``rigid_impact_N``); on the casing's compliant contact (:data:`pitrepro.sim.casing.CASING_CONTACT_STIFFNESS`,
    critically damped), at most its damper's ``b v`` (``compliant_impact_N``).

    Returns
    -------
    dict
        ``phases``: name -> ``{"peak_N", "p99_N", "t_peak_s", "periods"}`` (None where a phase never came);
        ``peak``: ``{"t_s", "phase", "force_N", "impulse_N", "rigid_impact_N", "compliant_impact_N",
        "effective_mass_kg"}`` (the reflected mass along the motion), ``speed_mm_s`` (the TCP's speed before the
        peak);
        ``budget``: the steady terms, N: ``aic_press_N`` (the policy's press, ``policy_press``),
        ``search_press_N``, ``friction_coefficient`` (PyBullet multiplies the bulb's and the casing's),
        ``turn_friction_N`` (at the pins, pressed), ``bayonet_spring_N`` and ``detent_N`` (the printed casing
        has neither: its lock is the groove's geometry).
    """
    run = result.run
    if run is None or not len(run.t):
        raise ValueError("result: the trial never ran its episode (e.g. every view refused): no forces")
    scenario, m = result.scenario, run.measurements
    rows = np.clip(np.searchsorted(m["t"], run.t, side="right") - 1, 0, len(m["t"]) - 1)
    policy, locked = np.asarray(m["mode"], bool)[rows], np.asarray(m["locked"], bool)[rows]
    turned = np.abs(np.asarray(m["angle"]))[rows] >= 0.1 * casing.lock_angle
    phase = np.where(~policy, 0, np.where(locked, 3, np.where(turned, 2, 1)))
    f = np.asarray(run.contact_force)
    phases = {}
    for i, name in enumerate(BUDGET_PHASES):
        fi = f[phase == i]
        phases[name] = None if not len(fi) else {
            "peak_N": float(fi.max()), "p99_N": float(np.percentile(fi, 99)),
            "t_peak_s": float(run.t[phase == i][int(np.argmax(fi))]), "periods": int(len(fi))}
    k = int(np.argmax(f))
    dt = float(run.t[1] - run.t[0]) if len(run.t) > 1 else float("nan")
    peak = {"t_s": float(run.t[k]), "phase": BUDGET_PHASES[int(phase[k])], "force_N": float(f[k]),
            "impulse_N": float("nan"), "rigid_impact_N": float("nan"), "compliant_impact_N": float("nan"),
            "effective_mass_kg": float("nan"), "speed_mm_s": float("nan")}
    model = result.info.get("model")
    if model is not None and 1 <= k < len(run.t) - 1:
        q = np.ascontiguousarray(run.q[k], dtype=float)
        J = model.state(q, np.zeros(len(q)))[2]
        M = model.mass_matrix(q)
        mobility = J @ np.linalg.solve(M, J.T)  # J M⁻¹ Jᵀ, the inverse of Λ
        Lam = np.linalg.inv(mobility)
        # the joint velocities before and after the peak's step (the log's q is read before each period's step)
        before, after = (run.q[k] - run.q[k - 1]) / dt, (run.q[k + 1] - run.q[k]) / dt
        stop = (Lam @ (J @ (after - before)))[:3]
        v = (J @ before)[:3]
        u = v / max(np.linalg.norm(v), 1e-12)
        mass = float(1.0 / (u @ mobility[:3, :3] @ u))  # the reflected mass along the motion
        peak.update(impulse_N=float(np.linalg.norm(stop) / dt), speed_mm_s=float(1e3 * np.linalg.norm(v)),
                    rigid_impact_N=mass * float(np.linalg.norm(v)) / dt,
                    compliant_impact_N=float(CASING_CONTACT_DAMPING * np.linalg.norm(v)), effective_mass_kg=mass)
    from pitrepro.sim.bulb import BulbGeometry

    mu = BulbGeometry().friction * CASING_FRICTION
    budget = {"aic_press_N": scenario.policy_press, "search_press_N": scenario.press_force,
              "friction_coefficient": mu, "turn_friction_N": mu * scenario.policy_press,
              "bayonet_spring_N": 0.0, "detent_N": 0.0}
    return {"phases": phases, "peak": peak, "budget": budget}


def force_summary(table) -> list[dict]:
    """Per method of a sweep's ``table`` (rows of :func:`run_trial`): the runs' contact-force peaks and p99s.

    Returns
    -------
    list of dict
        ``{"method", "n", "peak_median_N", "peak_max_N", "p99_median_N", "ratio", "above_60"}``: the median and
        the largest of the runs' peaks, the median p99, the median peak over the median p99, and the number of
        runs whose peak is above 60 N; runs that never reached the arm's motion (no force) are left out.
    """
    rows = []
    for method in dict.fromkeys(r["method"] for r in table):
        group = [r for r in table if r["method"] == method and r.get("contact_force_peak_N") is not None]
        if not group:
            continue
        peak = np.array([r["contact_force_peak_N"] for r in group], dtype=float)
        p99 = np.array([r["contact_force_p99_N"] for r in group], dtype=float)
        rows.append({"method": method, "n": len(group), "peak_median_N": float(np.median(peak)),
                     "peak_max_N": float(peak.max()), "p99_median_N": float(np.median(p99)),
                     "ratio": float(np.median(peak) / max(np.median(p99), 1e-9)), "above_60": int(np.sum(peak > 60.0))})
    return rows


#: The scenario's fields a trial sets itself from its arguments (:func:`run_trial`).
TRIAL_SET = ("plate", "method", "seed", "housing_amplitude")


def check_trial_arguments(method: str, amplitude: float, seed: int, fast: bool | None = None,
                          max_inclination_deg=30.0, **changes) -> BulbScenario:
    """Check the arguments of :func:`run_trial` before any trial runs (a ValueError naming the field).

    ``method`` one of :data:`METHODS`; ``seed`` a non-negative integer; ``amplitude`` finite in
    ``[0, MAX_HOUSING_AMPLITUDE]``; ``max_inclination_deg`` finite in ``[0, 30]`` (the plates
    :meth:`PlatePose.random` draws, :data:`pitrepro.sim.casing.MAX_INCLINATION`); ``changes`` fields of
    :class:`BulbScenario` other than :data:`TRIAL_SET`, with valid values. A sweep calls it for every cell
    before the first trial, :func:`run_trial` again for its own.

    Returns
    -------
    BulbScenario
        The trial's scenario on the nominal plate (the plate is drawn from the seed by :func:`run_trial`).
    """
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    seed = _seed(seed, "seed")
    amplitude = _finite(amplitude, "amplitude", 0.0, MAX_HOUSING_AMPLITUDE)
    _finite(max_inclination_deg, "max_inclination_deg", 0.0, round(math.degrees(MAX_INCLINATION), 9))
    if fast is not None and not isinstance(fast, (bool, np.bool_)):
        raise ValueError(f"fast must be None or a bool, got {fast!r}")
    fields = {f.name for f in dataclasses.fields(BulbScenario)}
    for name in changes:
        if name in TRIAL_SET:
            raise ValueError(f"{name} is set by the trial's arguments, not by a change")
        if name not in fields:
            raise ValueError(f"{name} is not a field of BulbScenario")
    return BulbScenario(method=method, seed=seed, housing_amplitude=amplitude, **changes)


def run_trial(method: str, amplitude: float, seed: int, fast: bool | None = None, max_inclination_deg=30.0,
              **changes) -> dict:
    """One trial as a flat, picklable dict (for :func:`pitrepro.experiments.sweep.run_sweep`).

    ``method`` one of :data:`METHODS`; ``amplitude`` of the housing's motion (deg and mm, 0: static); ``seed``
    draws the plate pose (:meth:`PlatePose.random`, inclination up to ``max_inclination_deg``), the grasp error,
    the camera noise and the motion.  ``fast`` is accepted for symmetry with the wire experiment (unused: a
    trial's length is set by its outcome). The arguments are checked first (:func:`check_trial_arguments`).
    """
    check_trial_arguments(method, amplitude, seed, fast, max_inclination_deg, **changes)
    rng = np.random.default_rng([int(seed), 5])
    plate = PlatePose.random(rng, max_inclination=math.radians(max_inclination_deg))
    scenario = BulbScenario(plate=plate, method=method, seed=int(seed), housing_amplitude=float(amplitude), **changes)
    result = run_bulb_trial(scenario)
    out = {"method": method, "amplitude": float(amplitude), "seed": int(seed), **result.summary()}
    return {k: v for k, v in out.items() if isinstance(v, (int, float, str, bool, type(None)))}


#: The conditions of the moving-housing sweep (:func:`run_motion_trial`): what runs from the found pose
#: (:data:`INSERTIONS`) and the bandwidth of the hand's motion (Hz). The search is the ergodic one throughout.
MOTION_CONDITIONS = {"policy_0.5Hz": ("policy", 0.5), "policy_1Hz": ("policy", 1.0),
                     "replay_0.5Hz": ("replay", 0.5), "replay_1Hz": ("replay", 1.0)}


def check_motion_arguments(condition: str, amplitude: float, seed: int, fast: bool | None = None,
                           max_inclination_deg=30.0, **changes) -> tuple[str, float]:
    """The checks of :func:`run_motion_trial` (a ValueError naming the field), for a sweep to run on every cell
    before the first trial: ``condition`` a key of :data:`MOTION_CONDITIONS`, then :func:`check_trial_arguments`.
    Returns the condition's ``(insertion, bandwidth_hz)``."""
    if not isinstance(condition, str) or condition not in MOTION_CONDITIONS:
        raise ValueError(f"condition must be one of {tuple(MOTION_CONDITIONS)}, got {condition!r}")
    insertion, bandwidth = MOTION_CONDITIONS[condition]
    for name in ("insertion", "housing_bandwidth"):
        if name in changes:
            raise ValueError(f"{name} is set by the condition {condition!r}, not by a change")
    check_trial_arguments("ergodic", amplitude, seed, fast, max_inclination_deg, insertion=insertion,
                          housing_bandwidth=bandwidth, **changes)
    return insertion, bandwidth


def run_motion_trial(condition: str, amplitude: float, seed: int, fast: bool | None = None,
                     max_inclination_deg=30.0, **changes) -> dict:
    """One trial of the moving-housing sweep: :func:`run_trial` with the ergodic search, the insertion and the
    hand's bandwidth of ``condition`` (a key of :data:`MOTION_CONDITIONS`), the housing moved by ``amplitude``
    (deg and mm). At ``amplitude = 0`` the bandwidth changes nothing: the trial is the static one of its insertion.

    Returns
    -------
    dict
        :func:`run_trial`'s row with ``condition``, ``insertion`` and ``bandwidth_hz``.
    """
    insertion, bandwidth = check_motion_arguments(condition, amplitude, seed, fast, max_inclination_deg, **changes)
    row = run_trial("ergodic", amplitude, seed, fast, max_inclination_deg, insertion=insertion,
                    housing_bandwidth=bandwidth, **changes)
    return {"condition": condition, "insertion": insertion, "bandwidth_hz": bandwidth, **row}
