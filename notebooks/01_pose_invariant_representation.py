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
# # 01 — A pose-invariant representation of contact motions (Sec. II-A)
#
# Nemec et al. describe an assembly motion not as a list of poses in the world but as what the object does
# *relative to its own previous pose*: it moves forward along its own x axis with speed $\nu$ and turns with the
# angular velocity $\boldsymbol\omega$. Both numbers are unchanged when the whole task is moved or rotated, so
# the same description reproduces the task wherever the object happens to be. This notebook builds that
# representation step by step on a demonstration of a ring slid along a curved wire and screwed at its end.
#
# Conventions used throughout `pitrepro`: quaternions are `(w, x, y, z)`; increments are taken in the **body
# frame**, $\Delta\mathbf q(k) = \bar{\mathbf q}(k-1)\,\mathbf q(k)$ — see "Where we differ from the printed
# equations" below.

# %% [markdown]
# Every number this notebook states is printed or checked by a cell (`numbers.record` prints a value and stores
# it, with a tolerance, in the notebook's numbers file beside the figures; `numbers.claim` asserts a sentence of
# the text), so the text holds for the run shown, in full and in `PITREPRO_FAST=1` mode. The cell below also
# prints how long the whole notebook takes in each mode, as the notebook runner measured it; a loop that runs for
# more than a few seconds shows a progress bar with the time left.

# %%
import numpy as np

from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro import quaternion as Q
from pitrepro.config import live_kernel, pick
from pitrepro.data import RingDemoParameters, demo_wire, load_demo, ring_on_wire_demo
from pitrepro.plots import representation as plots
from pitrepro.progress import bar
from pitrepro.representation import (DEFAULT_GAMMA, DEFAULT_N_BASIS, InvariantPolicy, decode, encode,
                                     integrate_printed_eq10, printed_world_omega)

print_run_times("01_pose_invariant_representation")
numbers.start("01_pose_invariant_representation")

# %% [markdown]
# ## 1. Quaternion exponential and logarithm (Eqs. 12 and 15)
#
# A unit quaternion $\mathbf q = \cos(\theta/2) + \sin(\theta/2)\,\mathbf n$ rotates by $\theta$ about the
# unit axis $\mathbf n$. The exponential map of Eq. 12,
# $\exp(\mathbf v) = \cos\|\mathbf v\| + \sin\|\mathbf v\|\,\mathbf v/\|\mathbf v\|$, therefore gives the
# rotation by the angle $2\|\mathbf v\|$, and the logarithm is its inverse. The paper prints the logarithm with
# $\arccos(w)$ (Eq. 15); near $w = 1$ — the tiny rotations between two samples at 1 kHz — $\arccos$ loses all
# its digits. We compute $\log$ with $\operatorname{atan2}(\|\mathbf u\|, w)$, exact down to $10^{-12}$ rad:

# %%
plots.plot_log_accuracy(save="log_accuracy_atan2_vs_arccos");

# %%
q = Q.from_rotation_vector([1e-9, 0.0, 0.0])
print("rotation of 1e-9 rad:  2 log(q) =", Q.to_rotation_vector(q)[0], "  2 arccos(w) =", 2 * np.arccos(q[0]))
ours, printed = plots.log_accuracy(np.array([1e-12, 1e-9, 1e-6]))
numbers.record("log.atan2_relative_error_max", ours.max(), tol=1e-12)
numbers.record("log.arccos_relative_error[1e-9 rad]", printed[1], tol=1e-6)
numbers.claim("atan2 recovers rotations down to 1e-12 rad (relative error < 1e-6)", ours.max() < 1e-6)

# %% [markdown]
# ## 2. The demonstration and the object frame (Fig. 2)
#
# The demonstration (`data/ring_on_wire.csv`, regenerated bit for bit by `ring_on_wire_demo()`) is analytic: the
# ring slides along a wire made of a straight part, a quarter circle and another straight part, with a
# human-like minimum-jerk speed profile, pauses, and is then screwed onto a thread. It is sampled with small
# sensor noise. The cell prints the parameters: length, durations, turns, pitch, rate and noise. The **object
# frame** rides on the ring; its x axis is the tangent of the wire.

# %%
demo = load_demo("ring_on_wire")
wire = demo_wire()
assert np.allclose(demo.positions, ring_on_wire_demo().positions, atol=1e-9)  # the file is regenerable
demo_params = RingDemoParameters()
print(f"{len(demo.t)} samples at {1 / demo.dt:.0f} Hz, {demo.t[-1]:.1f} s")
print(f"slide {demo_params.slide_duration} s, pause {demo_params.pause} s, screw {demo_params.screw_turns:g} turns "
      f"of {1e3 * demo_params.thread_pitch:g} mm pitch in {demo_params.screw_duration} s, hold {demo_params.hold} s; "
      f"noise {1e6 * demo_params.position_noise:g} µm, {demo_params.orientation_noise:g} rad")
numbers.record("demo.wire_length_m", wire.length, tol=1e-6, unit="m")
numbers.record("demo.samples", len(demo.t), tol=0)

# %%
plots.plot_fig2(wire, demo, n_frames=12, save="fig2_object_frames_along_wire");

# %% [markdown]
# ## 3. Incremental composition (Eqs. 1–4 and 9)
#
# Each pose is the previous one times a small increment, $\mathbf T(k) = \mathbf T(k-1)\,\Delta\mathbf T(k)$,
# where $\Delta\mathbf T$ translates only along x. In quaternion form (our body-frame version of Eq. 9):
#
# $$\mathbf p(k) = \mathbf p(k-1) + \nu(k)\,\Delta t\; \mathbf R(\mathbf q(k-1))\,\mathbf e_x,\qquad
#   \mathbf q(k) = \mathbf q(k-1) * \exp\!\big(\tfrac12 \boldsymbol\omega(k)\,\Delta t\big).$$
#
# `encode` computes $\nu(k)$ — the step projected on the x axis of pose $k-1$, divided by $\Delta t$ — and
# $\boldsymbol\omega(k) = 2\log(\bar{\mathbf q}(k-1)\mathbf q(k))/\Delta t$; `decode` composes them again.

# %%
inv = encode(demo.positions, demo.quaternions, demo.dt)
p_rec, q_rec = decode(demo.positions[0], demo.quaternions[0], inv.nu, inv.omega, demo.dt)
print(f"decode(encode(demo)): largest position error {np.abs(p_rec - demo.positions).max() * 1e3:.3f} mm, "
      f"largest orientation error {np.degrees(Q.angle_between(q_rec, demo.quaternions).max()):.4f} deg")
numbers.record("decode_encode.position_error_max_mm", np.abs(p_rec - demo.positions).max() * 1e3, tol=0.01,
               unit="mm", quiet=True)

# %% [markdown]
# The small residual is the part of each step that is *not* along the x axis — sensor noise and the chord of
# the curved wire (half a sample of turning). A demonstration whose motion obeys the convention is reproduced
# exactly; the tests check `decode(encode(·))` to 1e-9 on such trajectories.
#
# ## 4. Where we differ from the printed equations
#
# **Eqs. 9 and 14** take the increment as $\mathbf q(k)\,\bar{\mathbf q}(k-1)$, a rotation expressed in the
# *world* frame. Rotate the whole demonstration and that $\boldsymbol\omega$ rotates with it — it is not an
# invariance. The body-frame increment $\bar{\mathbf q}(k-1)\,\mathbf q(k)$ is:

# %%
g = Q.from_rotation_vector([0.3, -0.5, 0.2])  # rotate the demonstration
moved = Q.rotate(g, demo.positions), Q.multiply(g, demo.quaternions)
printed_change = np.abs(printed_world_omega(moved[1], demo.dt) - printed_world_omega(demo.quaternions, demo.dt))
ours_change = np.abs(encode(*moved, demo.dt).omega - inv.omega)
print(f"rotation of the demonstration: {np.degrees(np.linalg.norm(Q.to_rotation_vector(g))):.0f} deg")
print(f"change of omega under the rotation: printed Eq. 14 {printed_change.max():.3f} rad/s, "
      f"body frame {ours_change.max():.1e} rad/s")
numbers.record("invariance.printed_eq14_omega_change_rad_s", printed_change.max(), rel=1e-3, unit="rad/s",
               quiet=True)
numbers.claim("the body-frame omega is unchanged by the rotation (< 1e-9 rad/s)", ours_change.max() < 1e-9)

# %% [markdown]
# **Eq. 10** writes $\Delta\mathbf q = \exp(\boldsymbol\omega\Delta t)$. With Eq. 12's $\exp$ that rotates by
# $2\|\boldsymbol\omega\|\Delta t$, twice the demonstrated angle; Eq. 14's factor 2 requires
# $\Delta\mathbf q = \exp(\tfrac12\boldsymbol\omega\Delta t)$:

# %%
screw = slice(4300, 6800)  # the screwing part of the demonstration
q_ours = decode(demo.positions[0], demo.quaternions[screw.start], inv.nu[screw], inv.omega[screw], demo.dt)[1]
q_printed = integrate_printed_eq10(demo.quaternions[screw.start], inv.omega[screw], demo.dt)
true_turn = np.sum(inv.omega[screw, 0]) * demo.dt
turn_ours = np.degrees(np.sum(2 * Q.log(Q.multiply(Q.conjugate(q_ours[:-1]), q_ours[1:]))[:, 0]))
turn_printed = np.degrees(np.sum(2 * Q.log(Q.multiply(Q.conjugate(q_printed[:-1]), q_printed[1:]))[:, 0]))
print(f"demonstrated screw turn {np.degrees(true_turn):.0f} deg; rotation rate of the composition: "
      f"exp(omega dt/2) {turn_ours:.0f} deg, printed exp(omega dt) {turn_printed:.0f} deg")
numbers.record("eq10.turn_ours_deg", turn_ours, tol=0.5, unit="deg", quiet=True)
numbers.record("eq10.turn_printed_deg", turn_printed, tol=1.0, unit="deg", quiet=True)
numbers.claim("the printed Eq. 10 turns twice the demonstrated angle", abs(turn_printed - 2 * turn_ours) < 1.0)

# %% [markdown]
# Eq. 13 takes $\nu = \|\Delta\mathbf p\|/\Delta t$. We use the signed projection on the x axis instead: the
# norm of sensor noise never averages out (the cell below adds up the norms of the noisy steps of the
# demonstration: they add centimetres to the wire's length), and the online phase of Eq. 23 uses the same
# projection.

# %%
norm_path = np.linalg.norm(np.diff(demo.positions, axis=0), axis=1).sum()
projected_path = np.sum(inv.nu) * demo.dt
print(f"wire length {wire.length:.3f} m; path as the sum of step norms (Eq. 13) {norm_path:.3f} m, "
      f"as the sum of projected steps {projected_path:.3f} m")
numbers.record("eq13.norm_path_excess_m", norm_path - wire.length, tol=0.002, unit="m")
numbers.record("eq13.projected_path_excess_m", projected_path - wire.length, tol=0.002, unit="m")
numbers.claim("the norms of the noisy steps add centimetres to the path, the projections less than a millimetre",
              norm_path - wire.length > 0.01 and abs(projected_path - wire.length) < 0.001)

# %% [markdown]
# ## 5. Invariances and the phase (Eqs. 16–17; the analogue of Fig. 5, right)
#
# The phase $s$ is a weighted arc length: metres travelled plus $\gamma$ times radians turned, so that the
# screwing part, where the ring hardly advances, still moves the phase forward. $\gamma$ (m/rad) sets how much a
# radian counts; the default is 0.01 m/rad.

# %%
policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
print(f"gamma = {DEFAULT_GAMMA} m/rad, phase length {policy.length:.3f} m, {policy.n_basis} basis functions")
numbers.record("policy.phase_length_m", policy.length, tol=1e-4, unit="m", quiet=True)
plots.plot_invariances(demo.t, inv, policy, save="fig5_right_invariances_ring_on_wire");

# %% [markdown]
# ## 6. Encoding with radial basis functions (Eqs. 18–22)
#
# $\nu(s)$ and $\boldsymbol\omega(s)$ are written as weighted sums of $M$ normalised Gaussians spread evenly
# over the phase. The weights come from regularised least squares in which every sample counts by the phase
# it covers: samples recorded while the demonstrator paused carry no weight, and sensor noise is filtered
# before the phase used for fitting is formed (`fitting_phase`). The figure shows the end-pose error of the
# rollout against $M$ (goal: below 1 % of the path length).

# %%
n_basis_values = pick([5, 10, 20, 30, 40, 60, 80, 120], [10, 30, 60])
fits = [plots.rbf_residuals(demo, [n], wire.length) for n in bar(n_basis_values, desc="fits", unit="fit")]
position_error, angle_error = (np.concatenate(errors) for errors in zip(*fits))
for n, e, a in zip(n_basis_values, position_error, angle_error):
    print(f"n_basis = {n:4d}: end position error {100 * e:6.3f} % of path, orientation {np.degrees(a):6.2f} deg")
    numbers.record(f"rbf.end_position_error_pct[n={n}]", 100 * e, tol=0.01, rel=0.05, quiet=True)
    numbers.record(f"rbf.end_orientation_error_deg[n={n}]", np.degrees(a), tol=0.05, rel=0.05, quiet=True)
numbers.claim(f"with the default {DEFAULT_N_BASIS} basis functions the end error is below 1 % of the path",
              position_error[list(n_basis_values).index(DEFAULT_N_BASIS)] < 0.01)
plots.plot_rbf_residuals(n_basis_values, position_error, angle_error, save="rbf_residual_vs_n_basis");

# %% [markdown]
# Try it: in a live Jupyter session the sliders refit the policy for a number of basis functions and a
# $\gamma$ and draw the encoded invariances. In an executed copy of this notebook (nbconvert, the HTML site,
# `PITREPRO_FAST=1`) the cell draws the same plot once, with a coarser fit (20 basis functions) than the
# default, so that the difference to the figure above is visible.

# %%
def show_fit(n_basis=DEFAULT_N_BASIS, gamma=DEFAULT_GAMMA):
    fitted = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt, n_basis=n_basis, gamma=gamma)
    plots.plot_invariances(demo.t, encode(demo.positions, demo.quaternions, demo.dt, gamma), fitted)


if live_kernel():
    import ipywidgets as widgets

    widgets.interact(show_fit, n_basis=widgets.IntSlider(DEFAULT_N_BASIS, 5, 150, 5),
                     gamma=widgets.FloatLogSlider(DEFAULT_GAMMA, base=10, min=-3, max=-1, step=0.25));
else:
    show_fit(n_basis=20)

# %% [markdown]
# ## 7. Reconstruction from other start poses
#
# The policy knows nothing about where the task is. Started from a different pose it draws the same motion,
# moved and rotated with that pose:

# %%
rng = np.random.default_rng(1)
starts = []
for _ in range(2):
    g = Q.from_rotation_vector(rng.normal(scale=0.6, size=3))
    starts.append((demo.positions[0] + rng.uniform(-0.15, 0.15, 3), Q.multiply(g, demo.quaternions[0])))
rollouts = [policy.rollout(p0, q0) for p0, q0 in starts]
plots.plot_reconstructions(demo, rollouts, ["rollout from start pose A", "rollout from start pose B"],
                           save="reconstruction_from_two_start_poses");


# %% [markdown]
# "The same motion" exactly: moving the demonstration rigidly onto each start pose, the rollout ends as far from
# the moved demonstration's end as the rollout from the demonstration's own start does from its end.

# %%
def end_error(rollout_end, p0, q0):
    """Distance of a rollout's end from the end of the demonstration moved rigidly onto (p0, q0)."""
    g = Q.multiply(q0, Q.conjugate(demo.quaternions[0]))
    return np.linalg.norm(rollout_end - (p0 + Q.rotate(g, demo.positions[-1] - demo.positions[0])))


own = end_error(policy.rollout(demo.positions[0], demo.quaternions[0])[0][-1], demo.positions[0],
                demo.quaternions[0])
others = [end_error(p[-1], p0, q0) for (p, _), (p0, q0) in zip(rollouts, starts)]
print(f"end error from the demonstration's start {1e3 * own:.3f} mm; from A and B "
      + ", ".join(f"{1e3 * e:.3f} mm" for e in others))
numbers.record("reconstruction.end_error_mm", 1e3 * own, tol=0.01, rel=0.05, unit="mm", quiet=True)
numbers.claim("rollouts from other start poses end exactly as the moved demonstration (within 1 µm)",
              all(abs(e - own) < 1e-6 for e in others))

# %% [markdown]
# ## 8. Fig. 1, measured on the robot
#
# If the object's orientation is estimated with a small error, a predefined trajectory ends far from where it
# should — the error grows with the size of the task: the paper's Fig. 1 draws the end off by $2\sin(a/2)L$ for
# an orientation error $a$ over an insertion of length $L$. Drawn like that, the picture shows only geometry.
# Here it is *measured* on the simulated FR3 (PyBullet, 1 kHz, the closed loop of notebooks 03 and 05): the ring
# is slid a length $L$ along a long straight rod whose axis the robot estimates wrongly by $a$
# (`pitrepro.experiments.insertion`). The *predefined* trajectory is the demonstration moved into the estimated
# frame and replayed with a constant stiff impedance; the *invariant* policy is executed online from the measured
# pose with the adaptive impedance controller of notebook 03, started where the ring actually is. The end error is
# the distance of the ring at the end from the true end of the insertion; the contact force is what the rod
# exerts on the ring.

# %%
from pitrepro.experiments import insertion
from pitrepro.plots import wire as wire_plots

errors_deg = pick([0.5, 1.0, 2.0, 3.0, 5.0], [1.0, 5.0])
fig1_table = insertion.measure_fig1(errors_deg, seeds=pick(3, 1))
travel = insertion.InsertionScenario().travel


def fig1_median(method, error, key):
    return float(np.median([r[key] for r in fig1_table
                            if r["condition"] == method and r["amplitude_deg"] == error]))


for error in errors_deg:
    print(f"{error:.1f} deg: " + ", ".join(
        f"{m} ends {1e3 * fig1_median(m, error, 'end_error_m'):5.1f} mm off, "
        f"peak {fig1_median(m, error, 'contact_force_peak_N'):5.1f} N" for m in insertion.METHODS))
    # a contact transient's peak moves by up to a third with last-bit differences (another CPU's numpy, the
    # solver's stopping threshold): hence its wide tolerance. The invariant policy's end error (one and the same
    # run at every error and seed) moved by 0.21 mm when only the policy's last bits changed (fitted with a one-
    # instead of a two-thread BLAS: 0.94 mm against 1.15 mm; the predefined trajectory's did not move): hence 0.5 mm
    for m in insertion.METHODS:
        numbers.record(f"fig1.{m}[{error:g}].end_error_mm", 1e3 * fig1_median(m, error, "end_error_m"),
                       tol=0.5 if m == "invariant" else 0.2, rel=0.1, unit="mm", quiet=True)
        numbers.record(f"fig1.{m}[{error:g}].peak_force_N", fig1_median(m, error, "contact_force_peak_N"), tol=1.0,
                       rel=0.35, unit="N", quiet=True)
small, large = errors_deg[0], errors_deg[-1]
invariant_ends = [fig1_median("invariant", e, "end_error_m") for e in errors_deg]
numbers.claim("the invariant policy ends the same at every orientation error (within 0.5 mm)",
              max(invariant_ends) - min(invariant_ends) < 5e-4)
numbers.claim("at the largest error the predefined trajectory ends further off than the invariant policy",
              fig1_median("predefined", large, "end_error_m") > fig1_median("invariant", large, "end_error_m"))
numbers.claim("the predefined trajectory presses harder at the largest error than at the smallest",
              fig1_median("predefined", large, "contact_force_peak_N")
              > fig1_median("predefined", small, "contact_force_peak_N"))
chord = 2.0 * np.sin(np.radians(large) / 2.0) * travel
numbers.claim("at the largest error the predefined trajectory ends closer to the true end than the drawn chord",
              fig1_median("predefined", large, "end_error_m") < chord)
stops = sum(1 for r in fig1_table if r["stopped"])
print(f"drawn chord at {large:g} deg: {1e3 * chord:.1f} mm; protective stops: {stops} of {len(fig1_table)} runs")
wire_plots.fig1_measured_end_error(fig1_table, travel=travel, save="fig1_orientation_error_end_error");

# %% [markdown]
# The measured predefined trajectory ends closer than the drawn chord: the rod's constraint pulls the ring back
# towards its axis, and pays for it with contact force, which grows with the error (where the force exceeds the
# protective limit the simulated robot stops, as a real arm's collision reflex would; the cell prints how many
# runs that ended). The invariant policy does not
# use the estimate at all, so its end error and force do not depend on it. The purely kinematic version of this
# figure (rollouts from an estimated start pose, no contact) is `pitrepro.plots.representation.fig1_end_errors`.

# %% [markdown]
# ## 9. Store the policy
#
# Policies are stored as versioned, human-readable JSON and validated on load. From the shell,
# `python -m pitrepro fit my_demo.csv -o policy.json` encodes your own demonstration (a CSV with the header
# `t,x,y,z,qw,qx,qy,qz`).

# %%
import tempfile
from pathlib import Path

path = Path(tempfile.mkdtemp()) / "ring_on_wire_policy.json"
policy.save(path)
print(path.read_text()[:300], "...")
assert np.allclose(InvariantPolicy.load(path).nu(0.2), policy.nu(0.2))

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
# ### Exercise 1: the quaternion logarithm with atan2 (Eq. 15)
#
# Write `quat_log(q)`: the logarithm, shape (3,), of a unit quaternion $\mathbf q = w + \mathbf u$ given as
# `(w, x, y, z)`, shape (4,), the inverse of the exponential of Eq. 12:
#
# $$\log(\mathbf q) = \operatorname{atan2}(\|\mathbf u\|, w)\,\frac{\mathbf u}{\|\mathbf u\|}
#   \quad (w \ge 0), \qquad \log(1 + \mathbf 0) = \mathbf 0 .$$
#
# Eq. 15 prints $\arccos(w)$ in place of $\operatorname{atan2}(\|\mathbf u\|, w)$; the two are equal in exact
# arithmetic. Before you start, find out why the check tries rotations of $10^{-12}$ to $10^{-6}$ rad: for a
# rotation by $\theta$, $w = \cos(\theta/2) \approx 1 - \theta^2/8$. What is `np.cos(0.5e-9)` in double precision,
# and what does `np.arccos` make of it? (The figure of §1 shows the answer for every angle.)
#
# *Hint.* $\mathbf q$ and $-\mathbf q$ are the same rotation and `log(q)` must equal `log(-q)`: move
# $\mathbf q$ to the hemisphere $w \ge 0$ first. Treat $\mathbf u = \mathbf 0$ apart (0/0). A half turn
# ($w = 0$) has two logarithms, $\pm\frac{\pi}{2}\mathbf n$; the check accepts either.

# %%
from pitrepro import exercises  # noqa: E402


def quat_log(q):
    """Logarithm (3,) of the unit quaternion q = (w, x, y, z), shape (4,) (Eq. 15 with atan2)."""
    raise NotImplementedError


# %%
exercises.check_or_demo(quat_log, exercises.check_quat_log)

# %% [markdown]
# ### Exercise 2: the invariances of one sample step (Eqs. 13–14, body frame)
#
# Write `invariances(p_prev, q_prev, p, q, dt)`: from two consecutive poses (positions (3,), quaternions (4,))
# sampled `dt` apart, return `(nu, omega)`, the speed along the x axis of the previous pose (a float, m/s) and the
# body-frame angular velocity (3,), rad/s, as `encode` computes them (§3 and §4):
#
# $$\nu(k) = \Big(\mathbf R(\mathbf q(k-1))^T\big(\mathbf p(k) - \mathbf p(k-1)\big)\Big)_x\Big/\Delta t, \qquad
#   \boldsymbol\omega(k) = 2\log\big(\bar{\mathbf q}(k-1) * \mathbf q(k)\big)/\Delta t .$$
#
# *Hint.* `Q.rotate(Q.conjugate(q_prev), v)` expresses a world vector `v` in the frame of the previous pose;
# `Q.multiply` and `Q.conjugate` give the body-frame increment; use your `quat_log` (or `Q.log`). Why the
# factor 2? Eq. 12's $\exp(\mathbf v)$ turns by $2\|\mathbf v\|$. The cases include a step backwards (Eq. 13's
# norm cannot be negative), a sideways step, a turned start pose (the world-frame increment of the printed Eq. 14
# differs there), a sign-flipped quaternion and a turn of $10^{-7}$ rad.

# %%
def invariances(p_prev, q_prev, p, q, dt):
    """(nu, omega) of the step from pose (p_prev, q_prev) to (p, q) in dt seconds (Eqs. 13-14, body frame)."""
    raise NotImplementedError


# %%
exercises.check_or_demo(invariances, exercises.check_invariances)
