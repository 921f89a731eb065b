# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 — On a real FR3
#
# The chapters before ran the method on a simulated Franka Research 3 in PyBullet. This one runs the same
# objects — an `InvariantPolicy` executed by `PolicySource`, the `AdaptiveImpedanceController` — on a real arm,
# through [franky](https://github.com/TimSchneider42/franky) (`pip install 'pitrepro[robot]'`), the Python
# interface to libfranka's Franka Control Interface (FCI):
#
# 1. what the robot and the computer need (FCI, a real-time kernel, the network);
# 2. connecting to the robot's address;
# 3. the tool's load and TCP;
# 4. the dry run: everything computed and logged, zero torque sent;
# 5. the first motion;
# 6. the joints' friction;
# 7. the safety rules and the watchdog;
# 8. the loop's timing.
#
# So that this chapter runs anywhere (and in CI), the notebook starts **franky-sim**, an FR3 simulator that speaks
# libfranka's network protocol with MuJoCo behind it, on a loopback address of this computer, and connects to it
# exactly as to the arm. On the arm, set `ROBOT_IP` below and nothing else changes. Under `PITREPRO_FAST=1` the
# runs are shorter. Every number the text states is printed or checked by a cell (`numbers.record`,
# `numbers.claim`).

# %%
import contextlib
import math
import time

import matplotlib.pyplot as plt
import numpy as np

import franky
from pitrepro import quaternion as Q
from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import fast_mode, pick
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.experiments.episode import PolicySource, Workspace
from pitrepro.hardware import FrankyRobot, HoldSource, ToolData, franky_sim_server, run_on_robot
from pitrepro.plots import finish_figure
from pitrepro.representation import InvariantPolicy

print_run_times("07_real_robot")
numbers.start("07_real_robot")
print("fast mode:", fast_mode())

# %% [markdown]
# ## 1. What the robot and the computer need
#
# - **FCI** switched on in Desk (the robot's web interface: *Activate FCI*), the joints unlocked, the robot in
#   its execution mode, and the **external enabling / stop device in your hand** for every run below.
# - A computer on the robot's control network, by cable, with a **real-time kernel** (`PREEMPT_RT`): libfranka
#   expects a torque every millisecond and stops the robot when commands come late. Check with
#   `uname -v | grep PREEMPT_RT`, give your user real-time priority (`ulimit -r` shows 99 once it is in a group
#   with `rtprio 99` in `/etc/security/limits.conf`), and keep the computer free of other load. franky refuses to
#   run without real-time priority (`franky.RealtimeConfig.Enforce`); only the simulator below is run with
#   `RealtimeConfig.Ignore`.
# - The robot's system version must match franky's libfranka (franky's README lists them).
#
# ## 2. Connecting
#
# `ROBOT_IP = None` starts franky-sim on this computer; on the arm, put the address Desk is served on.

# %%
ROBOT_IP = None  # the arm's address (a string), or None for franky-sim on a loopback address

connection = contextlib.ExitStack()  # closed in the last cell (the simulator stops with it)
if ROBOT_IP is None:
    address, realtime = connection.enter_context(franky_sim_server()), franky.RealtimeConfig.Ignore
else:
    address, realtime = ROBOT_IP, franky.RealtimeConfig.Enforce
arm = franky.Robot(address, realtime_config=realtime)
print("connected to", address)

# %% [markdown]
# ## 3. The tool: its load and its TCP
#
# The robot compensates gravity itself: libfranka adds the gravity torque of the arm, of the end effector
# configured in Desk and of the **load** set with `set_load` to every torque it is sent. So `FrankyRobot` reports
# `state.gravity = 0`: Eq. 28's $\mathbf g$ is added once, by the robot. The load is the part the tool holds
# beyond the end effector Desk knows (here the hand's two fingers, 30 g, which the simulator's own model leaves
# out); its weight is then also removed from the robot's wrench estimate `O_F_ext_hat_K`, which `FrankyRobot`
# turns into what the controller reads: the environment's wrench on the tool, in the tool frame, about the TCP
# (libfranka's sign is the opposite: the wrench the robot exerts). `flange_to_tcp` would put the TCP — the
# policy's object frame, its $x$ axis the tangent of the motion — where the tool's is; here the robot's own
# end-effector frame is kept.

# %%
tool = ToolData(mass=0.03, com=[0.0, 0.0, 0.0584], inertia=np.zeros((3, 3)), flange_to_tcp=None)
robot = FrankyRobot(arm, tool=tool)  # sends nothing until a run is told to
home = np.array(arm.state.q)
state = robot.read()
print("TCP position", np.round(state.position, 4), "m, quaternion (w, x, y, z)", np.round(state.quaternion, 4))
print("gravity torque the controller adds:", state.gravity, "(the robot adds its own)")
print("torque limits", robot.torque_limits, "N m; torque rate", robot.torque_rate_limit, "N m/s")
numbers.claim("the controller adds no gravity torque", np.all(state.gravity == 0.0))


def go_home():
    """The start configuration, at rest (franky's joint motion, then 0.2 s of the robot's clock)."""
    arm.move(franky.JointMotion(home))
    start = robot.clock()
    while robot.clock() - start < 0.2:
        time.sleep(0.01)
    return robot.read()


# %% [markdown]
# ## 4. The task, and the dry run
#
# The task is a straight line along the tool's $x$ axis from where it is, taught as a minimum-jerk motion with
# rests at both ends and learned as an invariant policy (notebook 01). On the arm, a demonstration recorded by
# guiding the robot by hand takes its place. `run_on_robot` needs the pose the policy starts from and refuses to
# run (a `ValueError` naming the distance) when the TCP is more than 5 mm or 3° from it.
#
# A **dry run** is the default: the loop reads the real state, runs the policy and the controller, logs every
# torque, and sends zero torque on top of the robot's gravity compensation. The arm floats (a hand can move it)
# but nothing drives it. Since the arm never follows, the executor's lag compensation (Eq. 25) keeps moving the
# desired pose ahead and the computed torques grow until they meet the joints' limits: a dry run checks the
# connection, the frames, the signs and the timing, not the gains.

# %%
LENGTH, DURATION, REST = pick(0.07, 0.05), pick(1.5, 1.0), 0.3


def line_demo(p0, q0, dt=1e-3):
    t = np.arange(int(round((DURATION + 2 * REST) / dt)) + 1) * dt
    u = np.clip((t - REST) / DURATION, 0.0, 1.0)
    s = LENGTH * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    return p0 + s[:, None] * Q.rotate(q0, np.array([1.0, 0.0, 0.0])), np.tile(q0, (len(t), 1))


def aic(variable=True):
    return AdaptiveImpedanceController(AICParameters(variable_stiffness=variable), robot.torque_limits, robot.dt)


def path_error(run, positions):
    """Distance of each logged TCP position from the taught segment, m."""
    a, b = positions[0], positions[-1]
    axis = (b - a) / np.linalg.norm(b - a)
    along = np.clip((run.position - a) @ axis, 0.0, np.linalg.norm(b - a))
    return np.linalg.norm(run.position - a - along[:, None] * axis, axis=1)


state = go_home()
positions, quaternions = line_demo(state.position, state.quaternion)
policy = InvariantPolicy.fit(positions, quaternions, robot.dt)
start_pose = (positions[0], quaternions[0])
dry = run_on_robot(robot, PolicySource(policy), aic(), start_pose, t_max=pick(1.5, 0.5))
dry_drift = np.linalg.norm(dry.position - dry.position[0], axis=1).max()
print("ended:", dry.ended, "| torques sent:", dry.info["send_torques"])
numbers.record("dry_run.drift_mm", 1e3 * dry_drift, tol=0.3, unit="mm")
numbers.record("dry_run.tau_peak_Nm", float(np.abs(dry.tau).max()), tol=0.2, rel=0.5, unit="N m")
numbers.claim("the dry run moves the arm by less than 0.5 mm", dry_drift <= 0.5e-3)

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
axes[0].plot(dry.t, 1e3 * (dry.position - dry.position[0]))
axes[0].set(xlabel="robot time [s]", ylabel="TCP displacement [mm]", title="dry run: the arm stays")
axes[0].legend(["x", "y", "z"])
axes[1].plot(dry.t, dry.tau)
axes[1].set(xlabel="robot time [s]", ylabel="computed torque [N m]", title="the torques it would have sent")
finish_figure(fig, save="real_robot_dry_run");

# %% [markdown]
# ## 5. The first motion
#
# With `send_torques=True` the same call sends the controller's torques through franky's `SimpleTorqueMotion`,
# ramped by the robot's torque-rate limit and kept off the joint limits. First in the AIC's constant mode (stiff
# on every axis, the comparison baseline of notebook 03), then in the paper's variable mode (stiff only along
# the tangent).

# %%
def first_motion(variable):
    go_home()
    return run_on_robot(robot, PolicySource(policy), aic(variable), start_pose, send_torques=True, t_max=6.0)


runs = {"constant": first_motion(False), "variable": first_motion(True)}
for mode, run in runs.items():
    error = path_error(run, positions).max()
    angle = Q.angle_between(run.quaternion, quaternions[0]).max()
    print(f"{mode:8s}: ended {run.ended!r} at phase {run.phase[-1] * 1e3:.1f} of {policy.length * 1e3:.1f} mm, "
          f"path error {error * 1e3:.1f} mm, tool tilted {math.degrees(angle):.1f} deg")
    numbers.record(f"first_motion.{mode}.path_error_mm", 1e3 * error, tol=2.0, rel=0.5, unit="mm", quiet=True)
    numbers.record(f"first_motion.{mode}.reached_end", run.done_at is not None)

# %% [markdown]
# ## 6. The joints' friction
#
# In both modes the tool tilts by degrees and the path sags by millimetres (and the tangent's stiffness alone may
# stall before the end). franky-sim's
# MuJoCo arm has Coulomb friction in every joint (up to 1.1 N m) and nothing makes up for it, while the AIC has
# no integral action and the executor composes each desired pose on the *measured* one (pose invariance): what
# the friction holds back at the wrist — whose share of a straight-line motion needs only a fraction of a newton
# metre — tilts the tool, and nothing pulls the tilt back. On the FR3 the commanded torques are link-side
# torques that the robot's joint torque control tracks with a torque sensor in every joint. The same runs on the
# simulator without its joints' friction:

# %%
connection.close()  # the first simulator stops
connection = contextlib.ExitStack()
if ROBOT_IP is None:
    arm = franky.Robot(connection.enter_context(franky_sim_server(joint_friction=False)),
                       realtime_config=franky.RealtimeConfig.Ignore)
    robot = FrankyRobot(arm, tool=tool)
    smooth = {"constant": first_motion(False), "variable": first_motion(True)}
    for mode, run in smooth.items():
        error = path_error(run, positions).max()
        print(f"{mode:8s} without joint friction: ended {run.ended!r}, path error {error * 1e3:.1f} mm")
        numbers.record(f"no_friction.{mode}.path_error_mm", 1e3 * error, tol=1.0, rel=0.5, unit="mm", quiet=True)
    numbers.claim("stiff on every axis, the TCP follows the taught line within 2 mm to its end",
                  smooth["constant"].done_at is not None and path_error(smooth["constant"], positions).max() <= 2e-3)

# %%
if ROBOT_IP is None:
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for (label, group), style in zip((("joint friction", runs), ("none", smooth)), ("-", "--")):
        for mode, run in group.items():
            ax.plot(1e3 * run.phase, 1e3 * path_error(run, positions), style, label=f"{mode}, {label}")
    ax.set(xlabel="phase [mm]", ylabel="distance from the taught line [mm]", title="the first motion")
    ax.legend()
    finish_figure(fig, save="real_robot_first_motion");

# %% [markdown]
# ## 7. The safety rules and the watchdog
#
# `run_on_robot` ends a run, with the arm left holding, as a named failure: `left_workspace` when the commanded
# or the measured TCP leaves a box (default: the start ± the policy's length + 5 cm; pass a tighter
# `Workspace`), `protective_stop` when the contact force averaged over 5 ms exceeds a limit (20 N by default),
# and `TorqueSignalTimeout` when a torque comes later than the motion's watchdog (50 ms of the robot's clock) —
# a Python loop that stalls (here: a source that sleeps 100 ms) ends the motion, not the robot. No exception
# escapes: the run returns, logged up to the stall.

# %%
go_home()
try:
    run_on_robot(robot, HoldSource(), aic(False), (start_pose[0] + [0.0, 0.02, 0.0], start_pose[1]))
except ValueError as refused:
    print("refused:", refused)


class Stalling(HoldSource):
    """Holds the pose; in its 200th period stops the loop for 100 ms of the robot's clock."""

    def start(self, robot, state):
        super().start(robot, state)
        self.robot, self.k = robot, 0

    def __call__(self, state):
        self.k += 1
        if self.k == 200:
            start = self.robot.clock()
            while self.robot.clock() - start < 0.1:
                time.sleep(0.005)
        return super().__call__(state)


state = go_home()
stalled = run_on_robot(robot, Stalling(), aic(False), (state.position, state.quaternion), send_torques=True,
                       t_max=2.0)
print("ended:", stalled.ended, "| failure:", stalled.outcome["failure"], "| periods logged:", len(stalled.t))
numbers.claim("a 100 ms stall ends the run as TorqueSignalTimeout", stalled.outcome["failure"] == "TorqueSignalTimeout")
box = Workspace(centre=start_pose[0], half_extents=[0.01, 0.05, 0.05])
go_home()
boxed = run_on_robot(robot, PolicySource(policy), aic(False), start_pose, send_torques=True, t_max=6.0,
                     workspace=box)
print("in a box 10 mm along the line:", boxed.ended)
numbers.claim("the box ends the motion as left_workspace", boxed.outcome["failure"] == "left_workspace")

# %% [markdown]
# ## 8. The loop's timing
#
# The loop runs once per state of the robot (1 kHz on the FCI) in a thread of its own, on the robot's clock: the
# simulator runs slower than real time, and the policy's phase and the watchdog see the robot's time, as on the
# arm. What has to fit in the millisecond is the computer's work of a period, from reading the state to
# publishing the torque (`python -m pitrepro bench hardware` measures the same). Held for a few seconds:

# %%
state = go_home()
held = run_on_robot(robot, HoldSource(), aic(False), (state.position, state.quaternion), send_torques=True,
                    t_max=pick(3.0, 1.0), log_state=False)
timing = held.info
numbers.record("timing.period_us_median", timing["period_us_median"], tol=1.0, unit="us")
numbers.record("timing.late_periods_pct", 100 * timing["late_periods"] / timing["periods"], tol=2.0, unit="%")
numbers.record("timing.work_us_median", timing["work_us_median"], tol=300.0, rel=1.0, unit="us")
numbers.record("timing.work_us_p99", timing["work_us_p99"], tol=600.0, rel=1.0, unit="us")
numbers.record("timing.robot_clock_rate", timing["robot_clock_rate"], tol=0.3, rel=1.0)
print(f"drift while held: {1e3 * np.linalg.norm(held.position - held.position[0], axis=1).max():.2f} mm")
numbers.claim("the median work of a period fits in the robot's 1 ms period", timing["work_us_median"] < 1000.0)

# %% [markdown]
# The median fits with room to spare; the 99th percentile is what a shared computer without a real-time kernel
# adds (other processes, the simulator itself on the same cores). On the arm, run on the real-time kernel with
# nothing else on the computer, and look at `late_periods` after the dry run: the robot ran those periods on the
# previous torque.

# %%
connection.close()  # disconnects; the simulator stops
