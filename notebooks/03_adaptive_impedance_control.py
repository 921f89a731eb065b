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
# # 03 — The adaptive impedance controller (Sec. III)
#
# The policy of Sec. II tells the robot *how fast* to move along the tangent of the task (the invariance $\nu$)
# and *how fast* to turn ($\omega$), always relative to where the object is now. Sec. III is the controller that
# executes such a command in contact: it is stiff only where the policy wants to go and compliant everywhere
# else, so that the environment (a rod, a thread, a socket) can guide the object.
#
# This notebook goes through the controller step by step on the simulated Franka Research 3 (PyBullet):
#
# 1. the task in the object frame and the impedance law (Eqs. 28–30);
# 2. the variable stiffness (Eqs. 31–33);
# 3. a ring pushed along a rod whose true axis is tilted from the one the robot believes: constant stiffness
#    against variable compliance;
# 4. force feedback (Eqs. 34–35);
# 5. dithering against friction (Eq. 36), with a slider for $\kappa$;
# 6. Fig. 3, the block scheme of the incremental controller;
# 7. a Meshcat view of the run.
#
# Under `PITREPRO_FAST=1` the pushes are shorter. Every number the text states is printed or checked by a cell
# (`numbers.record`, `numbers.claim`), so the text holds for the run shown, in full and in FAST mode.

# %%
import numpy as np

from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import fast_mode, live_kernel, pick
from pitrepro.control import AdaptiveImpedanceController, AICParameters
from pitrepro.experiments.rod import RodScenario, run_tilted_rod
from pitrepro.plots import control as plots
from pitrepro.progress import bar
from pitrepro.sim.world import WorldConfig

print_run_times("03_adaptive_impedance_control")
numbers.start("03_adaptive_impedance_control")
print("fast mode:", fast_mode())


def p99_lateral(run):
    """99th percentile of the lateral contact force during the motion, N (robust, unlike the peak: one impact)."""
    return float(np.percentile(run.lateral_force[run.t >= 0], 99))

# %% [markdown]
# ## 1. The task in the object frame
#
# The *object frame* $\mathbf{R}_o$ is attached to the tool centre point (here: the centre of the ring); its
# $x$ axis $\mathbf{a} = \mathbf{R}_o\mathbf{e}_x$ is the tangent of the task. The controller computes an
# impedance wrench in that frame and maps it to joint torques (Eq. 28, rigid-joint form):
#
# $$\boldsymbol\rho_c = \mathbf{J}^T\left(\begin{bmatrix}\mathbf{f}_c\\ \mathbf{m}_c\end{bmatrix} +
#   \begin{bmatrix}\mathbf{f}_a\\ \mathbf{m}_a\end{bmatrix}\right) + \mathbf{g}(\boldsymbol\theta)
#   - (\mathbf{I} - \mathbf{J}^+\mathbf{J})\mathbf{K}_n\dot{\boldsymbol\theta}$$
#
# $$\mathbf{f}_c = \mathbf{R}_o\left(\mathbf{K}_p\mathbf{R}_o^T\mathbf{e}_p - \mathbf{D}_p\mathbf{R}_o^T
#   \dot{\mathbf{p}}\right),\qquad
#   \mathbf{m}_c = \mathbf{R}_o\left(\mathbf{K}_o\mathbf{e}_q - \mathbf{D}_o\mathbf{R}_o^T\boldsymbol\omega\right)$$
#
# with $\mathbf{e}_p = \mathbf{p}_d - \mathbf{p}$ and $\mathbf{e}_q = 2\log(\bar{\mathbf{q}} * \mathbf{q}_d)$.
#
# Where this reading departs from the printed equations (Eq. 28 for rigid joints, the frame of $\mathbf{e}_q$ in
# Eq. 30, the frame of $\boldsymbol\omega_o$ in Eq. 32, the sign of the dither in Eq. 36) is written down once, in
# [`docs/departures.md`](../docs/departures.md#adaptive-impedance-controller).
#
# Damping is set per object-frame axis for critical damping, $d_i = 2\zeta\sqrt{k_i\lambda_i}$, with $\lambda_i$
# the diagonal of the object-frame task inertia $(\mathbf{J}\mathbf{M}^{-1}\mathbf{J}^T)^{-1}$, and never below
# a floor $d_{\min}$: on axes whose stiffness vanishes the robot is then a pure damper.

# %% [markdown]
# ### The law as code
#
# `pitrepro.control.aic_reference` is the whole of Eqs. 28–36 in numpy, one line per equation: read it beside the
# equations above. The controller runs a compiled copy of the same law at 1 kHz
# (`pitrepro.control._kernel`); `AdaptiveImpedanceController(..., reference=True)` runs this one instead, and
# the next cell checks on a random robot state that both give the same torque.

# %%
import inspect

from pitrepro import control as aic_module

signature, _docstring, body = inspect.getsource(aic_module.aic_reference).split('"""', 2)
print(signature.rstrip() + body)

# %%
from pitrepro.robot import RobotState  # noqa: E402

rng = np.random.default_rng(0)  # a random state of a 7-joint arm: J, M, g, the TCP's pose and twist, a wrench
A = rng.normal(size=(7, 7))
state = RobotState(t=0.0, q=rng.normal(size=7), dq=0.1 * rng.normal(size=7), position=np.array([0.5, 0.0, 0.4]),
                   quaternion=np.array([0.0, 1.0, 0.0, 0.0]), linear_velocity=0.05 * rng.normal(size=3),
                   angular_velocity=0.1 * rng.normal(size=3), jacobian=rng.normal(size=(6, 7)),
                   gravity=10.0 * rng.normal(size=7), wrench=rng.normal(size=6), mass_matrix=0.1 * A @ A.T + np.eye(7))
law = dict(p_d=state.position + [0.01, -0.005, 0.0], q_d=state.quaternion, nu=0.02, omega=np.array([0.0, 0.0, 0.1]))
compiled = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), 1e-3).torques(state, **law)
readable = AdaptiveImpedanceController(AICParameters(), np.full(7, 87.0), 1e-3, reference=True).torques(state, **law)
print("compiled torque:  ", np.round(compiled, 4))
print("reference torque: ", np.round(readable, 4))
numbers.claim("the compiled AIC computes the reference law", np.allclose(compiled, readable, rtol=1e-9, atol=1e-9))

# %% [markdown]
# ## 2. Variable stiffness (Eqs. 31–33)
#
# The stiffness along the tangent grows with the commanded speed, $k_x = k_{p_s}|\nu|$, and about each object
# axis with the commanded angular speed, $k_{r,i} = k_{o_s}|\omega_{o,i}|$; every other stiffness is zero, and
# all of them are capped ("to preserve stability, the diagonal elements … are limited by an upper bound").

# %%
params = AICParameters()
print(f"k_ps = {params.k_ps:g} N s/m^2, bounds k_p_max = {params.k_p_max} N/m")
print(f"k_os = {params.k_os:g} N m s/rad^2, bounds k_o_max = {params.k_o_max} N m/rad")
controller = AdaptiveImpedanceController(params, np.full(7, 87.0), 1e-3)
example_stiffness = controller.stiffness(0.02, [0.1, 0, 0])
print("stiffness for nu = 0.02 m/s, omega = (0.1, 0, 0) rad/s:", example_stiffness)
numbers.record("stiffness.example", list(example_stiffness), rel=1e-9, quiet=True)

# %%
plots.plot_variable_stiffness(params, save="aic_variable_stiffness")

# %% [markdown]
# ## 3. A ring on a tilted rod: constant stiffness vs variable compliance
#
# The FR3 holds a ring threaded on a rod with a little clearance. The robot *believes* the rod runs along its
# current object $x$ axis and commands a straight line along it at a constant $\nu$ with $\omega = 0$. The real
# rod is turned by a few degrees about the vertical, so that by the end of the push the believed line is farther
# from the rod than the clearance allows (the cell prints the geometry).
#
# * **Constant stiffness** (`variable_stiffness=False`, the full diagonal at the upper bounds `k_p_max` and
#   `k_o_max` printed above): the controller pulls the ring towards the believed line and the rod pushes back.
# * **Variable compliance** (Eqs. 31–33): stiff only along the ring axis, compliant laterally and in rotation;
#   the rod steers the ring, and the object frame (hence the direction of the push) turns with it.
#
# The lateral contact force is the rod's contact force on the ring perpendicular to the true rod axis, summed over
# the PyBullet contact points.

# %%
scenario = RodScenario(tilt_deg=3.0, nu=0.02, travel=pick(0.12, 0.05))
clearance = WorldConfig().ring_inner_radius - scenario.rod_radius
offset = scenario.travel * np.sin(np.radians(scenario.tilt_deg))
print(f"ring inner radius {1e3 * WorldConfig().ring_inner_radius:.1f} mm, rod radius {1e3 * scenario.rod_radius:.1f} mm: "
      f"clearance {1e3 * clearance:.1f} mm; nu = {100 * scenario.nu:g} cm/s, tilt {scenario.tilt_deg:g} deg")
print(f"after {100 * scenario.travel:g} cm the believed line is {1e3 * offset:.1f} mm from the rod, "
      f"{offset / clearance:.1f} times the clearance")
numbers.claim("by the end of the push the believed line is more than the clearance away from the rod",
              offset > clearance)
settings = {
    "constant stiffness": AICParameters(variable_stiffness=False),
    "variable compliance (Eqs. 31-33)": AICParameters(),
    "variable compliance, d_o,min = 0.5": AICParameters(d_o_min=[0.5] * 3),
}
runs = {label: run_tilted_rod(setting, scenario)
        for label, setting in bar(settings.items(), desc="pushes", unit="push")}
for (label, run), key in zip(runs.items(), ("constant", "variable", "variable_d_o_min_0.5")):
    summary = run.summary()
    print(f"{label:36s}", {k: round(v, 3) for k, v in summary.items()}, f"p99 {p99_lateral(run):.3f} N")
    # the peak and the rms of a few newtons of contact force move by up to a half and a fifth with last-bit
    # differences (another CPU's numpy, the solver's stopping threshold); the p99 and the progress much less
    numbers.record(f"tilted_rod.{key}.lateral_force_peak_N", summary["lateral_force_peak_N"], tol=1.5, rel=0.5,
                   quiet=True)
    numbers.record(f"tilted_rod.{key}.lateral_force_p99_N", p99_lateral(run), tol=0.1, rel=0.1, quiet=True)
    numbers.record(f"tilted_rod.{key}.lateral_force_rms_N", summary["lateral_force_rms_N"], tol=0.05, rel=0.2,
                   quiet=True)
    numbers.record(f"tilted_rod.{key}.progress_m", summary["progress_m"], tol=0.002, quiet=True)
constant, variable, low_floor = runs.values()
numbers.claim("with the variable compliance the lateral force stays small: RMS below a third of the "
              "constant stiffness's", variable.summary()["lateral_force_rms_N"]
              < constant.summary()["lateral_force_rms_N"] / 3)
numbers.claim("with the default damping floors the contact transients are smaller than with d_o,min = 0.5 (p99 "
              "of the lateral force)", p99_lateral(variable) < p99_lateral(low_floor))

# %%
plots.plot_lateral_force(runs, save="aic_tilted_rod_lateral_force")

# %%
plots.plot_rod_paths(runs, save="aic_tilted_rod_paths")

# %% [markdown]
# With constant stiffness the lateral force grows with the distance between the believed line and the rod once
# the clearance is used up (about $k\,(L\sin 3° - 1.5\,\mathrm{mm})$ at the end of a push of length $L$; the
# cell below compares it with the run), and a stiff orientation keeps the ring tilted against the rod as well.
# With the variable compliance the force stays small: what is left is the damping of the lateral motion and
# contact transients when the ring touches the rod.

# %%
predicted = AICParameters().k_p_max[1] * (offset - clearance)
print(f"constant stiffness: k (L sin tilt - clearance) = {predicted:.2f} N; "
      f"99th percentile of the run's lateral force {p99_lateral(constant):.2f} N")
numbers.claim("the constant-stiffness force is about k (L sin tilt - clearance) (within 30 %)",
              abs(p99_lateral(constant) / predicted - 1) < 0.3)

# %% [markdown]
# **The damping floors matter.** Where a stiffness is zero, only the floor $d_{\min}$ resists motion. The default
# floors ($d_{o,\min}$ and $d_{p,\min}$ of `AICParameters`, printed below) were chosen on the bent rod of
# `pitrepro.experiments.wire`, where the hand must not turn by itself: with only the tangent stiff, the arm's task
# inertia couples the tangential force into a small torque, and with a low rotational floor ($d_{o,\min} = 0.5$)
# the ring axis turns away along the straight part and the ring wedges where the bend starts (the test
# `tests/test_wire.py` runs that case). Here, on a straight rod, the ring has to turn by the tilt to line up with
# the rod. With $d_{o,\min} = 0.5$ (third run) the hand turns freely and the ring knocks against the rod: its
# contact transients are larger than with the default floors, which damp that motion. The cell with the three
# runs compares the 99th percentiles of the lateral force; the peak is a single impact and the least reproducible
# number of a run.
#
# Every damping, the floors included, is kept below the bound of a damper sampled at $\Delta t$, $d_i \le
# \lambda_i/\Delta t$ with $\lambda_i$ the task inertia of the axis: beyond $2\lambda_i/\Delta t$ the velocity would
# change sign every period. The FR3's wrist about the tool axis is light enough ($\lambda \approx 2\cdot10^{-3}$
# kg m²) that the default rotational floor would exceed that limit at 1 kHz; the next cell prints the damping
# the controller uses on each axis at the start of the run. See
# [`docs/departures.md`](../docs/departures.md#adaptive-impedance-controller).
# The default floors:

# %%
print(f"d_o,min = {params.d_o_min} N m s/rad, d_p,min = {params.d_p_min} N s/m")
from pitrepro.sim.world import World  # noqa: E402

cell = World(WorldConfig(tool="ring"))  # the FR3 holding the ring, at its start pose
state = cell.robot.read()
controller = AdaptiveImpedanceController(params, cell.robot.torque_limits, cell.robot.dt)
controller.torques(state, state.position, state.quaternion, 0.0)
bound = controller.last.inertia / cell.robot.dt
print("object-frame task inertia (x, y, z [kg], rx, ry, rz [kg m^2]):", np.round(controller.last.inertia, 5))
print("sampled bound lambda/dt:", np.round(bound, 2))
print("damping used:           ", np.round(controller.last.damping, 2))
numbers.claim("about one rotational axis the default floor exceeds the sampled bound and the bound is used",
              bool(np.any((params.d_o_min > bound[3:]) & np.isclose(controller.last.damping[3:], bound[3:]))))
cell.close()

# %% [markdown]
# ## 4. Force feedback (Eqs. 34–35)
#
# $\mathbf{f}_a = \mathbf{K}_f\mathbf{R}_o(\mathbf{f}_d - \mathbf{f})$, $\mathbf{m}_a = \mathbf{K}_m\mathbf{R}_o(\mathbf{m}_d - \mathbf{m})$.
# We read $\mathbf{f}$ as the force the tool exerts on the environment (minus the wrist-sensor reading of the
# environment's force on the tool, after removing the tool's weight), so that with $\mathbf{f}_d = 0$ the robot
# gives way to contact forces. Here it is added to both controllers with $K_f = K_m = 1$ (constant) and
# $0.5$ (variable).

# %%
feedback_runs = {
    "constant stiffness": runs["constant stiffness"],
    "constant + force feedback (K_f = 1)": run_tilted_rod(
        AICParameters(variable_stiffness=False, k_f=[1.0] * 3, k_m=[1.0] * 3), scenario),
    "variable compliance": runs["variable compliance (Eqs. 31-33)"],
    "variable + force feedback (K_f = 0.5)": run_tilted_rod(AICParameters(k_f=[0.5] * 3, k_m=[0.5] * 3), scenario),
}
for (label, run), key in zip(feedback_runs.items(), ("constant", "constant_feedback", "variable", "variable_feedback")):
    print(f"{label:40s} peak {run.summary()['lateral_force_peak_N']:.2f} N, "
          f"rms {run.summary()['lateral_force_rms_N']:.2f} N")
    numbers.record(f"feedback.{key}.lateral_force_rms_N", run.summary()["lateral_force_rms_N"], tol=0.05,
                   rel=0.2, quiet=True)  # as the rms above
rms = {key: run.summary()["lateral_force_rms_N"] for key, run in feedback_runs.items()}
numbers.claim("force feedback lowers the constant controller's RMS contact force",
              rms["constant + force feedback (K_f = 1)"] < rms["constant stiffness"])
numbers.claim("the variable compliance has a lower RMS contact force than the constant controller with force "
              "feedback", rms["variable compliance"] < rms["constant + force feedback (K_f = 1)"])

# %%
plots.plot_lateral_force(feedback_runs, save="aic_force_feedback_lateral_force")

# %% [markdown]
# Force feedback acts like a softer spring on every axis where a force is measured: with $K_f = 1$ the constant
# controller's contact force drops (RMS printed above; part of the commanded force $\mathbf{f}_c$ is met by an
# equal push-back). It does not remove the cause — the stiff pull towards the wrong line — which the variable
# compliance does.

# %% [markdown]
# ## 5. Dithering against friction (Eq. 36)
#
# With friction in the joints and between ring and rod, the ring lags behind the command: along the tangent
# the controller only has the stiffness $k_{p_s}|\nu|$, which at low speed is small. Eq. 36 superimposes an
# oscillating push along the tangent,
#
# $$\mathbf{f}_a(k) = \mathbf{R}_o\mathbf{e}_x\,\kappa\,|\mathbf{e}_p(k)|\,(\sin(k\pi/4) + 1),$$
#
# an oscillation with a period of 8 control steps (the cell prints its frequency at our control rate) whose
# amplitude grows with the tracking error. (We give it the sign of the commanded motion and, with
# `dither_error="tangential"`, use only the tangential error: the lateral error is what the compliant axes are
# supposed to accumulate.) The scenario below is slower, with ring–rod friction and Coulomb friction in every
# joint (printed below).

# %%
friction = RodScenario(tilt_deg=3.0, nu=0.01, travel=pick(0.05, 0.02), tool_friction=0.6, joint_friction=0.5)


def dither_run(kappa):
    return run_tilted_rod(AICParameters(k_ps=5e4, dither=kappa > 0, kappa=kappa, dither_error="tangential"),
                          friction)


k_x = AdaptiveImpedanceController(AICParameters(k_ps=5e4), np.full(7, 87.0), 1e-3).stiffness(friction.nu, [0, 0, 0])[0]
print(f"dither frequency {1 / (8 * 1e-3):.0f} Hz at 1 kHz; nu = {100 * friction.nu:g} cm/s, so k_x = {k_x:g} N/m; "
      f"ring-rod friction {friction.tool_friction}, joint friction {friction.joint_friction} N m")
kappas = (0.0, 2000.0, 10000.0)
dither_runs = {f"κ = {kappa:g} N/m": dither_run(kappa) for kappa in bar(kappas, desc="pushes", unit="push")}
for (label, run), kappa in zip(dither_runs.items(), kappas):
    print(f"{label:16s} final lag {run.summary()['lag_m'] * 1e3:.2f} mm, "
          f"peak lateral force {run.summary()['lateral_force_peak_N']:.2f} N")
    numbers.record(f"dither.final_lag_mm[kappa={kappa:g}]", run.summary()["lag_m"] * 1e3, tol=0.1, rel=0.1,
                   quiet=True)
lags = [run.summary()["lag_m"] for run in dither_runs.values()]
numbers.claim("a larger dither amplitude κ leaves a smaller final lag", lags[0] > lags[1] > lags[2])

# %%
plots.plot_tracking(dither_runs, save="aic_dither_tracking")

# %%
plots.plot_dither_force(dither_runs["κ = 2000 N/m"], save="aic_dither_force")

# %% [markdown]
# Try other amplitudes: in a live Jupyter kernel the slider re-runs the friction scenario for one κ and redraws
# the tracking plot, the run without dither for comparison (a run takes a few seconds; the plot follows when the
# slider is released). In an executed copy of this notebook the cell runs and draws it once, for κ = 5000 N/m.

# %%
def show_kappa(kappa=5000.0):
    run = dither_run(float(kappa))
    print(f"κ = {kappa:g} N/m: final lag {run.summary()['lag_m'] * 1e3:.2f} mm")
    plots.plot_tracking({"κ = 0 N/m (no dither)": dither_runs["κ = 0 N/m"], f"κ = {kappa:g} N/m": run})


if live_kernel():
    import ipywidgets as widgets

    widgets.interact(show_kappa, kappa=widgets.FloatSlider(value=2000.0, min=0.0, max=20000.0, step=500.0,
                                                           description="κ [N/m]", continuous_update=False));
else:
    show_kappa(5000.0)

# %% [markdown]
# ## 6. Fig. 3: the incremental controller
#
# The paper's block scheme, redrawn from the text: the policy evaluates the invariances at the compensated phase
# $s^*$, Eq. 9 turns them into the next desired pose relative to the current one, the AIC executes it with a
# stiffness set by the same invariances, and the measured pose closes the loop through the phase estimate
# (Eq. 23) and the lag compensation (Eqs. 24–25).

# %%
plots.draw_fig3_block_scheme(save="fig3_block_scheme")

# %% [markdown]
# ## 7. Meshcat view of the run
#
# The scene mirrors every PyBullet body (the FR3 meshes, the ring, the rod) and records an animation of the
# variable-compliance run; the camera is framed on the ring and the rod. It is embedded as static HTML, so it
# plays in the saved notebook without a Meshcat server. A live server is started only in a live Jupyter session
# (never under nbconvert, the notebook runner or `PITREPRO_FAST=1`); the cell then prints the link to its viewer,
# which follows the run of the next cell as it happens.

# %%
from IPython.display import display  # noqa: E402

from pitrepro.viz import Scene  # noqa: E402

scene = Scene(fps=25, start_server=live_kernel())  # with a live server: returns once the server is up
if live_kernel():
    display(scene.live_link())

# %%
viewed = run_tilted_rod(AICParameters(), RodScenario(tilt_deg=3.0, nu=0.02, travel=pick(0.12, 0.03)),
                        on_frame=scene.capture)
scene.publish_animation(repetitions=3)
print(f"{scene.n_frames} frames recorded")
numbers.record("meshcat.frames", scene.n_frames, tol=2, quiet=True)
scene.show(height=480)

# %% [markdown]
# ## Exercises
#
# Each exercise asks for one function: replace `raise NotImplementedError` in its cell by your code, run the cell,
# then run the check cell below it. The check runs your function on a fixed list of cases (among them the edge
# cases the exercise is about) and compares each answer with the library's own. It prints `all N cases pass`, or
# fails the cell naming the first failing case, its inputs (paste them back to try), the expected and the
# received value. While a stub is unsolved the check cell only says "not solved yet"; in an executed copy of this
# notebook (nbconvert, the HTML site, `PITREPRO_FAST=1`) it shows the check passing the library's reference.
#
# ### Exercise 1: the variable stiffness (Eqs. 31–33, bounded)
#
# Write `stiffness(nu, omega_o, k_ps, k_os, k_p_max, k_o_max)`: the diagonal of the object-frame stiffness,
# shape (6,), $(K_{p,xx}, K_{p,yy}, K_{p,zz}, K_{o,xx}, K_{o,yy}, K_{o,zz})$, for the commanded speed `nu` along
# the object's x axis and the commanded angular velocity `omega_o` (3,) in the object frame (Eq. 32), each bounded
# by its upper bound (`k_p_max`, `k_o_max`, shape (3,) each; Sec. III: "limited by an upper bound"):
#
# $$K_{p,xx} = \min(k_{ps}|\nu|,\, k_{p,\max,x}),\quad K_{p,yy} = K_{p,zz} = 0,\qquad
#   K_{o,ii} = \min(k_{os}|\omega_{o,i}|,\, k_{o,\max,i}),\ i = x, y, z .$$
#
# *Hint.* Stiff only where the policy commands motion, in proportion to it: a slide backwards is as stiff as a
# slide forwards, and the lateral axes stay compliant however fast the slide. The reference is
# `AdaptiveImpedanceController.stiffness`.

# %%
from pitrepro import exercises  # noqa: E402


def stiffness(nu, omega_o, k_ps, k_os, k_p_max, k_o_max):
    """Object-frame stiffness (6,) of Eqs. 31-33 for the command (nu, omega_o), bounded by k_p_max, k_o_max."""
    raise NotImplementedError


# %%
exercises.check_or_demo(stiffness, exercises.check_stiffness)

# %% [markdown]
# ### Exercise 2: critical damping with a floor
#
# $\mathbf D_p$ and $\mathbf D_o$ of Eqs. 29–30 are set "so that the overall system is critically damped", axis by
# axis in the object frame (§1). Write `critical_damping(k, inertia, zeta, d_min, dt)`: the damping (6,) for the
# stiffness `k` (6,), the task inertia $\lambda_i$ per axis `inertia` (6,: kg, kg m²), the damping ratio `zeta`,
# the floors `d_min` (6,) and the control period `dt` (s):
#
# $$d_i = \min\Big(\max\big(2\zeta\sqrt{k_i\,\lambda_i},\; d_{\min,i}\big),\; \lambda_i/\Delta t\Big) .$$
#
# *Hint.* Where Eqs. 31–33 make a stiffness zero, critical damping alone would leave that axis undamped (§3
# compares two floors); the bound $\lambda_i/\Delta t$ keeps a sampled damper from overshooting (§3). The reference
# is the damping `AdaptiveImpedanceController` applies in a step.

# %%
def critical_damping(k, inertia, zeta, d_min, dt):
    """Per-axis damping (6,): critical damping 2 zeta sqrt(k inertia), at least d_min, at most inertia / dt."""
    raise NotImplementedError


# %%
exercises.check_or_demo(critical_damping, exercises.check_critical_damping)
