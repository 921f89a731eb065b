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
# # 02 — Executing an invariant policy online: phase, lag compensation, next pose (Sec. II-B)
#
# Notebook 01 turned a demonstration into a *policy*: the speed $\hat\nu(s)$ along the object's own x axis and
# the body angular velocity $\hat{\boldsymbol\omega}(s)$, both functions of the phase $s$ (a weighted arc length,
# metres travelled plus $\gamma$ times radians turned). This notebook runs that policy on a robot, one control
# period (1 ms) at a time, from the *measured* pose only. Three things must be decided at every step:
#
# 1. **where along the task we are** — the phase $s$, measured online (Eq. 23);
# 2. **how much the robot lags** behind where it should be, and how to make up for it (Eqs. 24–25);
# 3. **the next desired pose**, from the invariances at the compensated phase (Eqs. 26–27) and Eq. 9.
#
# The robot here is `pitrepro.plants.RingOnWire`, a small teaching plant in pure numpy: a ring on a rigid wire
# (the wire of the demonstration: a straight part, a quarter circle, a straight part ending in a two-turn
# thread), pulled toward the desired pose by an impedance law (a spring and a damper, as Eqs. 29–30 of the paper
# with constant stiffness), with Coulomb and viscous friction along and about the wire. The wire can be moved
# and turned while the ring runs, and the plant reports the force the wire has to take (the *constraint force*).
# Every run below simulates the whole task at 1 kHz in numpy; every number the text states is printed or
# checked (`numbers.record`, `numbers.claim`) by the cells, in full and in `PITREPRO_FAST=1` mode.

# %%
import numpy as np

from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import live_kernel, pick
from pitrepro.data import demo_wire, load_demo
from pitrepro.execution import DEFAULT_DELTA, DEFAULT_LEAD_TIME, ExecutorParams, PolicyExecutor
from pitrepro.experiments import plants as experiments
from pitrepro.plants import FRICTION
from pitrepro.plots import execution as plots
from pitrepro.representation import InvariantPolicy

print_run_times("02_phase_and_lag_compensation")
numbers.start("02_phase_and_lag_compensation")
demo = load_demo("ring_on_wire")
policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
plant_params = experiments.demo_plant().params
print(f"policy: phase length {policy.length:.3f} m, demonstrated duration {policy.duration:.1f} s, "
      f"gamma = {policy.gamma} m/rad; control period {1e3 * demo.dt:g} ms")
print("plant:", plant_params)
print("executor defaults:", ExecutorParams())

# %% [markdown]
# ## 1. Why the offline phase (Eq. 17) cannot serve online
#
# Offline, the phase is the arc length of the demonstrated motion,
# $s(k) = \sum \|\mathbf p(k) - \mathbf p(k-1)\| + 2\gamma\|\log(\mathbf q(k)\bar{\mathbf q}(k-1))\|$ (Eq. 17).
# Online the robot is *compliant*: when the object it works on moves, the robot moves with it. Eq. 17 would count
# all of that motion as progress along the task, although the ring has not advanced along the wire at all. What
# matters is the motion *relative to the wire*, and the only direction the ring can move relative to the wire is
# the wire's tangent — the x axis $\mathbf a(k)$ of the object frame. The paper therefore projects the measured
# motion on that axis (Eq. 23):
#
# $$s(k) = \sum \big(\mathbf p(k) - \mathbf p(k-1) + 2\gamma\log(\mathbf q(k)\bar{\mathbf q}(k-1))\big)\cdot
#   \mathbf a(k).$$
#
# **Our variant.** The translation part is as printed, with $\mathbf a$ the x axis of the previous measured pose
# (the same projection `encode` uses for $\nu$). For the rotation part, the printed equation keeps only the
# rotation *about x*. But the offline phase counts $\gamma\|\boldsymbol\omega\|$ of every rotation the object
# makes, including the turn of the frame along the bend of the wire; projecting on x would drop that and the
# online phase would fall behind the policy's phase on every curve. We project the measured body rotation on the
# axis of the rotation the policy *commands*:
#
# $$\Delta s = \Delta\mathbf p\cdot\mathbf a + \gamma\,\Delta t\;\boldsymbol\omega_m\cdot
#   \frac{\hat{\boldsymbol\omega}}{\max(\|\hat{\boldsymbol\omega}\|, \omega_{ref})},\qquad
#   \boldsymbol\omega_m = 2\log(\bar{\mathbf q}(k-1)\mathbf q(k))/\Delta t .$$
#
# This counts the screw (about x) and the bend (about the bend axis), and ignores rotations of the wire about any
# other axis. Where the policy commands almost no rotation ($\|\hat{\boldsymbol\omega}\| < \omega_{ref}$ =
# 0.05 rad/s) its axis is noise, and the rotation term fades out.
#
# The experiment: the wire sways while the policy runs — it rolls about its first straight part (the free end
# swings out of the plane of the wire) and is lifted and lowered (amplitudes printed below). Both motions are
# orthogonal to the wire everywhere, as the paper requires ("the assembled object must never move in the
# direction of the current tangent"). The *true* phase is Eq. 17 applied to the ring's motion relative to the
# wire.

# %%
roll, lift = 0.1, 0.03
print(f"the wire rolls by ±{roll} rad and is lifted by ±{100 * lift:g} cm")
tracking = experiments.run_phase_tracking(policy, amplitude=roll, lift=lift)
print(f"largest error, as a fraction of the phase length: projection (Eq. 23) {100 * tracking.projected_error:.2f} %, "
      f"world arc length (Eq. 17) {100 * tracking.world_error:.0f} %")
numbers.record("phase.projected_error_pct", 100 * tracking.projected_error, tol=0.05, rel=0.05, quiet=True)
numbers.record("phase.world_error_pct", 100 * tracking.world_error, tol=0.5, rel=0.05, quiet=True)
numbers.claim("the projected phase stays within about 1 % (< 1.5 %) of the true phase",
              tracking.projected_error < 0.015)
numbers.claim("the world arc length is off by more than ten times as much", tracking.world_error > 10 * tracking.projected_error)

# %%
plots.plot_phase_tracking(tracking, save="execution_phase_on_moving_wire");

# %% [markdown]
# The projected phase stays within about 1 % of the truth (the rest is the ring slipping in rotation while the
# wire rolls under it); the world arc length keeps growing with every sway of the wire. A policy evaluated at that
# phase would run ahead of the ring and command the screwing before the ring has even reached the thread.
#
# ## 2. The stalling problem
#
# The executor forms the next desired pose from the *current measured* pose, a little ahead along the policy's
# path. How far ahead is a real decision. A desired pose one sample ahead (1 ms at the commanded speed, a fraction
# of a millimetre) produces an impedance force of a fraction of a newton — the paper notes that "the robot often
# may not move at all". With friction it does not move; without friction it creeps at the speed where the small
# spring force balances the damping.
#
# We place the desired pose `lead_time` × (commanded phase rate) ahead, with `lead_time` a named parameter
# (default `DEFAULT_LEAD_TIME`, printed in the table). That alone still does not do it, as the table shows
# (δ = 0 switches the lag compensation of the next section off):

# %%
def run_without_compensation(friction, lead_time):
    params = ExecutorParams(delta=0.0, lead_time=lead_time)
    return experiments.run_lag_compensation(policy, deltas=(0.0,), friction=friction, params=params)[0.0]


wire_length = demo_wire().length
stalls = {}
for friction in (False, True):
    for lead_time in pick((1e-3, DEFAULT_LEAD_TIME, 0.05, 0.1), (1e-3, DEFAULT_LEAD_TIME, 0.1)):
        trace = run_without_compensation(friction, lead_time)
        result = (f"end reached at {trace.reached_at:.2f} s" if trace.reached_at
                  else f"after {trace.t[-1]:.0f} s the ring is at {100 * trace.sigma[-1] / wire_length:.0f} % of the wire")
        print(f"{'with' if friction else 'without'} friction, δ = 0, lead_time = {1e3 * lead_time:4.0f} ms: {result}")
        key = f"{'friction' if friction else 'frictionless'}, lead {1e3 * lead_time:g} ms"
        numbers.record(f"stall.reached[{key}]", trace.reached_at is not None, quiet=True)
        numbers.record(f"stall.progress_pct[{key}]", 100 * trace.sigma[-1] / wire_length, tol=0.5, quiet=True)
        stalls[friction, lead_time] = trace
print(f"(demonstrated duration {policy.duration:.1f} s; friction: {FRICTION})")
numbers.claim("with friction, the default lead alone does not bring the ring to the end",
              stalls[True, DEFAULT_LEAD_TIME].reached_at is None)

# %% [markdown]
# Without friction the ring moves at the speed where the spring force of the lead balances the damper,
# $K_p\,\hat\nu\,t_{lead} = D\,v$: it follows the policy's speed only if $t_{lead} \approx D/K_p$ (printed
# below for this plant); shorter, it creeps, longer, it runs ahead of the demonstrated speed. Friction adds a
# dead band on top. A fixed lead would have to be tuned to the robot's stiffness, damping and friction, which
# change with the task.

# %%
damping = 2 * plant_params.damping_ratio * np.sqrt(plant_params.stiffness * plant_params.mass)
print(f"D / K_p = {1e3 * damping / plant_params.stiffness:.1f} ms (D = {damping:.0f} N s/m, "
      f"K_p = {plant_params.stiffness:g} N/m)")

# %% [markdown]
# ## 3. Adaptive lag compensation (Eqs. 24–25)
#
# The paper measures how far the robot falls behind and moves the phase at which the policy is read ahead by that
# much. The phase error compares desired and measured velocities (Eq. 24); we compare exactly the part of them
# that moves the phase — the commanded phase rate $\dot s_d = \hat\nu + \gamma\|\hat{\boldsymbol\omega}\|$
# against the measured one, $\Delta s/\Delta t$ — and keep the sign:
#
# $$e_s = \max(\dot s_d, \dot s_{min}) - \Delta s/\Delta t,\qquad
#   s^* = s + \delta \int e_s\,dt \quad\text{(Eq. 25, the integral clipped to } [0, s_{max}/\delta]).$$
#
# *Why not the printed norm* $\|\dot{\mathbf p}_d - \dot{\mathbf p}\| + \gamma\|\boldsymbol\omega_d -
# \boldsymbol\omega\|$? A norm is never negative: its integral only grows, so $s^*$ would run away as soon as the
# robot moves faster than commanded or the wire moves sideways. With the sign, Eq. 25 is an integral controller on
# the phase lag: the lag stops growing when the robot moves at the commanded rate. The floor $\dot s_{min}$
# (`min_phase_rate` of the executor defaults printed at the top) lets $s^*$ cross a point where the policy's
# invariances vanish (a pause), where the measured phase alone would never advance.
#
# **Where the compensation acts.** The invariances are read at $s^*$ (Eqs. 26–27), and the desired pose is placed
# `lead_time` × $\dot s_d$ **plus** $s^* - s$ ahead of the measured pose along the policy's path: the measured pose
# composed with the policy's own increments from $s$ to $s + \text{lead}$ (Eq. 1/4, a product of Eq. 9 steps;
# for a one-sample lead it is exactly Eq. 9). While the ring sticks, $s^*$ runs ahead, the desired pose moves
# further ahead and the spring force grows until the friction gives way. Reading the invariances at $s^*$ alone
# would not be enough: where the policy's speed is constant, $\hat\nu(s^*) = \hat\nu(s)$.

# %%
lag = experiments.run_lag_compensation(policy, deltas=(0.0, DEFAULT_DELTA), friction=True)
for delta, trace in lag.items():
    reached = f"at {trace.reached_at:.2f} s" if trace.reached_at else "never"
    lead_max = np.max(trace.commands['s_star'] - trace.commands['s'])
    print(f"δ = {delta:g}: end reached {reached}; largest s* - s = {1e3 * lead_max:.1f} mm")
    numbers.record(f"lag.reached[delta={delta:g}]", trace.reached_at is not None, quiet=True)
    numbers.record(f"lag.largest_lead_mm[delta={delta:g}]", 1e3 * lead_max, tol=0.2, rel=0.05, quiet=True)
    if trace.reached_at is not None:
        numbers.record(f"lag.reached_at_s[delta={delta:g}]", trace.reached_at, tol=0.05, quiet=True)
compensated = lag[DEFAULT_DELTA]
compensated_lead = np.max(compensated.commands['s_star'] - compensated.commands['s'])
numbers.claim("with δ = 0 the ring never reaches the end", lag[0.0].reached_at is None)
numbers.claim(f"with δ = {DEFAULT_DELTA:g} the compensated phase runs millimetres (1-20 mm) ahead",
              1e-3 < compensated_lead < 2e-2)
numbers.claim(f"with δ = {DEFAULT_DELTA:g} the ring reaches the end within the demonstrated duration",
              compensated.reached_at is not None and compensated.reached_at < policy.duration)

# %%
plots.plot_lag_compensation(lag, policy, save="execution_lag_compensation");

# %% [markdown]
# With δ = 0 the desired pose sits `lead_time` ahead of a ring that does not move: the spring pulls with a
# fraction of a newton (the cell below prints it), friction holds, the measured phase never advances, and the
# commanded invariances stay those of the very start. With δ = 1 the compensated phase runs millimetres ahead
# of the measured one while the ring accelerates (top right; the largest lead is printed above), and shrinks
# again when the demonstration slows down: the ring slides, turns the thread and reaches the end within the
# demonstrated time. (It is even faster than the demonstration: phase-driven execution skips the
# demonstrator's pause and hold, and the RBF fit does not reproduce the very slow start and end of a
# minimum-jerk motion.)

# %%
uncompensated = PolicyExecutor(policy, demo.dt, params=ExecutorParams(delta=0.0))
uncompensated.reset(demo.positions[0], demo.quaternions[0])
first = uncompensated.step(demo.positions[0], demo.quaternions[0])  # the ring has not moved
spring = plant_params.stiffness * first.lead
print(f"δ = 0: desired pose {1e3 * first.lead:.3f} mm ahead, spring force {spring:.2f} N; "
      f"Coulomb friction {FRICTION['coulomb_force']} N")
numbers.claim("the default lead's spring force at the start is a fraction of a newton, below the friction",
              spring < 1.0 and spring < FRICTION["coulomb_force"])

# %% [markdown]
# Try other gains: in a live Jupyter session the slider re-runs the friction scenario for one δ. In an executed
# copy of this notebook the cell draws the same plot once, for δ = 3.

# %%
def show_delta(delta=DEFAULT_DELTA):
    traces = experiments.run_lag_compensation(policy, deltas=(0.0, delta), friction=True)
    plots.plot_lag_compensation(traces, policy)


if live_kernel():
    import ipywidgets as widgets

    widgets.interact(show_delta, delta=widgets.FloatSlider(DEFAULT_DELTA, min=0.0, max=5.0, step=0.25,
                                                           continuous_update=False));
else:
    show_delta(3.0)

# %% [markdown]
# ### One period as code
#
# `pitrepro.execution.executor.reference_step` is one period of the executor in numpy, one line per equation
# (Eq. 23 the phase by projection, Eqs. 24–25 the lag compensation, Eqs. 26–27 and 9 the next pose along the
# path): read it beside the equations above. The executor runs a compiled copy of the same step at 1 kHz;
# `PolicyExecutor(..., reference=True)` runs this one instead. Where it departs from the printed equations is in
# [`docs/departures.md`](../docs/departures.md#online-execution).

# %%
import inspect  # noqa: E402

from pitrepro.execution import executor as executor_module  # noqa: E402

signature, _docstring, body = inspect.getsource(executor_module.reference_step).split('"""', 2)
print(signature.rstrip() + body)

# %% [markdown]
# ## 4. The same policy on a moving wire: invariant execution versus replay
#
# The point of the whole representation: the policy never refers to where the wire is. We let the wire sway
# harder (twice the roll of §1; amplitudes printed below) and compare
#
# * the invariant policy, executed as above, and
# * a **replay** of the demonstrated world-frame trajectory, sample by sample — what a position-controlled robot
#   taught by demonstration would do.
#
# The plant's wire takes the part of the impedance force orthogonal to it (the constraint force); past
# `jam_force` (printed below) the ring wedges on the wire and cannot move for that step (cf. the stuck replay of
# the paper's Fig. 6, left).

# %%
roll, lift = 0.2, 0.03
print(f"the wire rolls by ±{roll} rad and is lifted by ±{100 * lift:g} cm; jam_force = {plant_params.jam_force:g} N")
versus = experiments.run_invariant_vs_replay(policy, demo, amplitude=roll, lift=lift)
for name in ("invariant", "replay"):
    trace = versus[name]
    reached = f"at {trace.reached_at:.2f} s" if trace.reached_at else "never"
    print(f"{name:9s}: end reached {reached}; constraint force max {trace.constraint_force.max():6.1f} N, "
          f"median {np.median(trace.constraint_force):5.1f} N; jammed {100 * trace.jammed.mean():4.1f} % of the time")
    numbers.record(f"versus.{name}.reached", trace.reached_at is not None, quiet=True)
    numbers.record(f"versus.{name}.constraint_force_max_N", trace.constraint_force.max(), tol=0.5, rel=0.05,
                   quiet=True)
    numbers.record(f"versus.{name}.constraint_force_median_N", np.median(trace.constraint_force), tol=0.5,
                   rel=0.05, quiet=True)
    numbers.record(f"versus.{name}.jammed_pct", 100 * trace.jammed.mean(), tol=1.0, rel=0.05, quiet=True)
ratio = versus['replay'].constraint_force.max() / versus['invariant'].constraint_force.max()
print(f"ratio of the largest constraint forces: {ratio:.1f}")
replay, invariant = versus["replay"], versus["invariant"]
numbers.claim("the replay pulls with well over the jam force and does not finish",
              replay.constraint_force.max() > plant_params.jam_force and replay.reached_at is None)
numbers.claim("the invariant policy reaches the end and never jams",
              invariant.reached_at is not None and not invariant.jammed.any())
numbers.claim("the invariant policy's largest constraint force is at most a fifth of the replay's", ratio >= 5)

# %%
plots.plot_invariant_vs_replay(versus, demo, save="execution_invariant_vs_replay_moving_wire");

# %% [markdown]
# The replay pulls the ring toward where the wire *was*; the wire has to push back with well over the jam
# force, the ring jams again and again and does not finish the screw. The invariant policy follows the wire:
# its desired pose is always a few millimetres ahead of where the ring *is*, along the policy's own path. The
# force it leaves to the wire (printed above, a fraction of the replay's) is not the policy's doing: it is the
# plant's damper resisting the motion of the wire that carries the ring (the damping acts on the absolute
# velocity, as in Eq. 29). A fully compliant controller in the directions orthogonal to the task, as Sec. III
# proposes, would remove most of it.
#
# ## 5. Limits worth knowing
#
# * **Motion along the tangent.** Eq. 23 cannot tell a ring sliding along the wire from a wire sliding under the
#   ring; a wire moved along its own tangent (or turned about it, for the rotational part) corrupts the phase.
#   The paper states the same limitation.
# * **One scalar phase for two motions.** The phase adds metres and $\gamma$ × radians. When translation sticks
#   while rotation moves freely, the rotation advances the phase and the translation is lost. Near the end of the
#   slide the fitted policy already blends in the screw rotation (the demonstrator's pause has no phase length),
#   and the ring stops translating a little short of the end of the slide. The plant's thread catches it in a
#   chamfer (`thread_lead_in` of the plant parameters printed at the top) and from then on couples the two
#   motions (the ring advances only by screwing, as on a real thread); without the chamfer the ring would turn
#   the whole screw in place, short of the thread.
# * **Friction dead band.** An offset-driven impedance stops wherever the spring force drops below Coulomb
#   friction, $F_c/K_p$ (printed below); the paper's controller adds a dithering force (Eq. 36, notebook 03).
# * **Speed.** `python -m pitrepro bench execution` measures the time of one executor step.

# %%
print(f"friction dead band F_c / K_p = {1e3 * FRICTION['coulomb_force'] / plant_params.stiffness:.1f} mm")
executor = PolicyExecutor(policy, demo.dt)
executor.reset(demo.positions[0], demo.quaternions[0])
command = executor.step(demo.positions[1], demo.quaternions[1])
print(command)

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
# ### Exercise 1: the measured phase by projection (Eq. 23, our variant of §1)
#
# Write `phase_increment(p_prev, q_prev, p, q, omega_hat, gamma, dt, omega_ref)`: how far the phase moves when
# the measured pose goes from `(p_prev, q_prev)` to `(p, q)` in one period `dt`, while the policy commands the body
# angular velocity `omega_hat` (3,). Return a float:
#
# $$\Delta s = \big(\mathbf p(k) - \mathbf p(k-1)\big)\cdot\mathbf a + \gamma\,\Delta t\;\boldsymbol\omega_m\cdot
#   \frac{\hat{\boldsymbol\omega}}{\max(\|\hat{\boldsymbol\omega}\|, \omega_{ref})},\qquad
#   \mathbf a = \mathbf R(\mathbf q(k-1))\,\mathbf e_x,\quad
#   \boldsymbol\omega_m = 2\log\big(\bar{\mathbf q}(k-1) * \mathbf q(k)\big)/\Delta t .$$
#
# *Hint.* $\mathbf a$ is the x axis of the *previous* measured pose (`Q.rotate(q_prev, [1, 0, 0])`), not the world
# x axis and not the new pose's; $\boldsymbol\omega_m$ is the body-frame increment of notebook 01 (`Q.log` takes
# care of the sign of `q`). The cases include a sideways step, a turn about an axis the policy does not command,
# a commanded $\|\hat{\boldsymbol\omega}\|$ below $\omega_{ref}$ and $\hat{\boldsymbol\omega} = \mathbf 0$
# (why the $\max$?).

# %%
from pitrepro import exercises  # noqa: E402
from pitrepro import quaternion as Q  # noqa: E402


def phase_increment(p_prev, q_prev, p, q, omega_hat, gamma, dt, omega_ref):
    """Change of the measured phase over one step (Eq. 23, rotation on the commanded axis), m."""
    raise NotImplementedError


# %%
exercises.check_or_demo(phase_increment, exercises.check_phase_increment)

# %% [markdown]
# ### Exercise 2: one step of the lag compensation (Eqs. 24–25, signed)
#
# Write `lag_step(lag, s, ds, commanded_rate, dt, delta, min_phase_rate, max_lead, length)`: given the integrated
# phase lag $I$ before this step (`lag`), the measured phase after it (`s`) and its increment over the step (`ds`),
# and the phase rate $\dot s_d$ commanded at the previous step, return `(e_s, lag, s_star)` as §3 defines them:
#
# $$e_s = \max(\dot s_d, \dot s_{min}) - \Delta s/\Delta t,\qquad
#   I \leftarrow \operatorname{clip}\big(I + e_s\,\Delta t,\; 0,\; s_{max}/\delta\big),\qquad
#   s^* = \min(s + \delta I,\; L) .$$
#
# ($\dot s_{min}$ is `min_phase_rate`, $s_{max}$ `max_lead`, $L$ the policy's `length`; $\delta > 0$.)
#
# *Hint.* The expected values come from `PolicyExecutor` itself, run step by step on a robot that is stuck, one
# that moves faster than commanded, a pause of the policy, the last millimetres of the policy and changing
# speeds. The bound is on $I$, so that $s^* - s = \delta I$ stays below $s_{max}$ whatever $\delta$.

# %%
def lag_step(lag, s, ds, commanded_rate, dt, delta, min_phase_rate, max_lead, length):
    """(e_s, lag, s_star) of one step of the lag compensation (Eqs. 24-25, signed phase-rate error)."""
    raise NotImplementedError


# %%
exercises.check_or_demo(lag_step, exercises.check_lag_step)
