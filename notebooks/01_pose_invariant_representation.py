# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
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

# %%
import numpy as np

from pitrepro import quaternion as Q
from pitrepro.config import pick
from pitrepro.data import demo_wire, load_demo, ring_on_wire_demo
from pitrepro.plots import representation as plots
from pitrepro.representation import (DEFAULT_GAMMA, DEFAULT_N_BASIS, InvariantPolicy, decode, encode,
                                     integrate_printed_eq10, printed_world_omega)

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

# %% [markdown]
# ## 2. The demonstration and the object frame (Fig. 2)
#
# The demonstration (`data/ring_on_wire.csv`, regenerated bit for bit by `ring_on_wire_demo()`) is analytic: the
# ring slides 0.41 m along a wire made of a straight part, a quarter circle and another straight part, with a
# human-like minimum-jerk speed profile, pauses for 0.3 s, and is then screwed two turns onto a thread (1.5 mm
# pitch). It is sampled at 1 kHz with small sensor noise (5 µm, 5e-5 rad). The **object frame** rides on the
# ring; its x axis is the tangent of the wire.

# %%
demo = load_demo("ring_on_wire")
wire = demo_wire()
assert np.allclose(demo.positions, ring_on_wire_demo().positions, atol=1e-9)  # the file is regenerable
print(f"{len(demo.t)} samples at {1 / demo.dt:.0f} Hz, {demo.t[-1]:.1f} s, wire length {wire.length:.3f} m")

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
g = Q.from_rotation_vector([0.3, -0.5, 0.2])  # rotate the demonstration by 36 degrees
moved = Q.rotate(g, demo.positions), Q.multiply(g, demo.quaternions)
printed_change = np.abs(printed_world_omega(moved[1], demo.dt) - printed_world_omega(demo.quaternions, demo.dt))
ours_change = np.abs(encode(*moved, demo.dt).omega - inv.omega)
print(f"change of omega under the rotation: printed Eq. 14 {printed_change.max():.3f} rad/s, "
      f"body frame {ours_change.max():.1e} rad/s")

# %% [markdown]
# **Eq. 10** writes $\Delta\mathbf q = \exp(\boldsymbol\omega\Delta t)$. With Eq. 12's $\exp$ that rotates by
# $2\|\boldsymbol\omega\|\Delta t$, twice the demonstrated angle; Eq. 14's factor 2 requires
# $\Delta\mathbf q = \exp(\tfrac12\boldsymbol\omega\Delta t)$:

# %%
screw = slice(4300, 6800)  # the screwing part of the demonstration
q_ours = decode(demo.positions[0], demo.quaternions[screw.start], inv.nu[screw], inv.omega[screw], demo.dt)[1]
q_printed = integrate_printed_eq10(demo.quaternions[screw.start], inv.omega[screw], demo.dt)
true_turn = np.sum(inv.omega[screw, 0]) * demo.dt
print(f"demonstrated screw turn {np.degrees(true_turn):.0f} deg; rotation rate of the composition: "
      f"exp(omega dt/2) {np.degrees(np.sum(2 * Q.log(Q.multiply(Q.conjugate(q_ours[:-1]), q_ours[1:]))[:, 0])):.0f} deg, "
      f"printed exp(omega dt) {np.degrees(np.sum(2 * Q.log(Q.multiply(Q.conjugate(q_printed[:-1]), q_printed[1:]))[:, 0])):.0f} deg")

# %% [markdown]
# Eq. 13 takes $\nu = \|\Delta\mathbf p\|/\Delta t$. We use the signed projection on the x axis instead: the
# norm of sensor noise never averages out (at 1 kHz, 5 µm of noise would add about 0.05 m to a 0.4 m path),
# and the online phase of Eq. 23 uses the same projection.
#
# ## 5. Invariances and the phase (Eqs. 16–17; the analogue of Fig. 5, right)
#
# The phase $s$ is a weighted arc length: metres travelled plus $\gamma$ times radians turned, so that the
# screwing part, where the ring hardly advances, still moves the phase forward. $\gamma$ (m/rad) sets how much a
# radian counts; the default is 0.01 m/rad.

# %%
policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
print(f"gamma = {DEFAULT_GAMMA} m/rad, phase length {policy.length:.3f} m, {policy.n_basis} basis functions")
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
position_error, angle_error = plots.rbf_residuals(demo, n_basis_values, wire.length)
for n, e, a in zip(n_basis_values, position_error, angle_error):
    print(f"n_basis = {n:4d}: end position error {100 * e:6.3f} % of path, orientation {np.degrees(a):6.2f} deg")
plots.plot_rbf_residuals(n_basis_values, position_error, angle_error, save="rbf_residual_vs_n_basis");

# %% [markdown]
# Try it: the sliders refit the policy for a number of basis functions and a $\gamma$ and draw the encoded
# invariances (under nbconvert the cell runs once with the defaults).

# %%
import ipywidgets as widgets


def show_fit(n_basis=DEFAULT_N_BASIS, gamma=DEFAULT_GAMMA):
    fitted = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt, n_basis=n_basis, gamma=gamma)
    plots.plot_invariances(demo.t, encode(demo.positions, demo.quaternions, demo.dt, gamma), fitted)


widgets.interact(show_fit, n_basis=widgets.IntSlider(DEFAULT_N_BASIS, 5, 150, 5),
                 gamma=widgets.FloatLogSlider(DEFAULT_GAMMA, base=10, min=-3, max=-1, step=0.25));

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
# ## 8. Fig. 1, quantitatively
#
# If the object's orientation is estimated with a small error, a predefined trajectory ends far from where it
# should — the error grows with the size of the task. The invariant policy, started from the actual pose of the
# object (found, e.g., by the search of notebook 04), follows the real task:

# %%
angles = np.radians(pick([0.5, 1, 2, 3, 5], [1, 5]))
predefined, invariant = plots.fig1_end_errors(demo, policy, angles, rng=3)
for a, e1, e2 in zip(angles, predefined, invariant):
    print(f"{np.degrees(a):.1f} deg: predefined {1e3 * e1:5.1f} mm, invariant policy {1e3 * e2:4.2f} mm")
plots.plot_fig1(angles, predefined, invariant, save="fig1_orientation_error_end_error");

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
