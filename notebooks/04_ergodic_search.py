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
# # 04 — Searching for the initial pose with ergodic control (Sec. IV, Fig. 4)
#
# Vision gives the robot only a rough idea of where the assembly starts: a probability distribution $p(x)$ over
# the initial pose, here a Gaussian mixture (GMM). The robot must then *search*: move its tool until contact
# tells it that it has found the right spot. Nemec et al. use **ergodic control** (Mathew & Mezić 2011, [23]) for
# that search, with the tensor-train speed-up of Shetty, Silvério & Calinon 2022 ([24]) for high dimensions.
#
# A trajectory is *ergodic* with respect to $p$ when the fraction of time it spends in every region equals the
# probability of that region. An ergodic searcher therefore spends most of its time where the target most likely
# is, but never stops visiting the unlikely places — unlike a greedy searcher that keeps circling the peak.

# %% [markdown]
# Under `PITREPRO_FAST=1` the runs are shorter and use fewer trials. Every number the text states is printed or
# checked by a cell (`numbers.record`, `numbers.claim`), so the text holds for the run shown, in full and in FAST
# mode.

# %%
import time

import numpy as np

from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import fast_mode, live_kernel, pick
from pitrepro.plots.search import (
    plot_coverage_2d,
    plot_fig4,
    plot_metric_curves,
    plot_start_outside,
    plot_time_to_find,
)
from pitrepro.progress import bar
from pitrepro.search import (
    METHODS,
    WALL_MARGIN,
    ErgodicController,
    GaussianMixture,
    default_bounds,
    entry_point,
    ergodic_metric,
    evaluate,
    fig4_setting,
    gmm_coefficients,
    interior_bounds,
    sampling_trajectory,
    spiral_trajectory,
)

print_run_times("04_ergodic_search")
numbers.start("04_ergodic_search")
print("fast mode:", fast_mode())

# %% [markdown]
# ## 1. Measuring coverage with a Fourier basis
#
# On the search box $[L, U]$ we use products of cosines,
# $f_k(x) = \prod_i \cos(k_i \pi (x_i - L_i)/l_i)/\sqrt{h_{k_i}}$ with $0 \le k_i < K$. The distribution has
# coefficients $\phi_k = \int p\, f_k$, the trajectory has time averages $c_k = \frac1T\sum_t f_k(x_t)$, and the
# **ergodic metric** is $\varepsilon = \sum_k \Lambda_k (c_k - \phi_k)^2$ with
# $\Lambda_k = (1 + \|k\|^2)^{-(d+1)/2}$ — coarse mismatches count more than fine ones.
#
# For a Gaussian the coefficients have a closed form: write the product of cosines as an average of
# $2^{d-1}$ cosines of sign-reflected sums, $\prod_i\cos a_i = 2^{-(d-1)}\sum_s \cos(a_1 + s_2 a_2 + \dots)$, and
# use the Gaussian characteristic function. (Some public code takes only the first $d$ rows of a Hadamard matrix
# as the sign vectors; that is the full set for $d \le 3$ only — the tests show it fails in 4-D.)
#
# Left: a 2-D mixture. Right: what the controller "sees" — the density rebuilt from its $K^2$ coefficients.

# %%
g2 = GaussianMixture(
    [0.5, 0.3, 0.2],
    [[0.3, 0.35], [0.7, 0.6], [0.4, 0.75]],
    [[[0.008, 0.003], [0.003, 0.005]], [[0.004, -0.002], [-0.002, 0.006]], [[0.003, 0.0], [0.0, 0.003]]],
)
b2 = default_bounds(g2)
phi2 = gmm_coefficients(g2, b2, 10)
path2 = ErgodicController(g2, b2, n_basis=10, max_speed=0.5, dt=0.01).run(g2.mean(), 1500)
plot_coverage_2d(g2, path2, b2, coefficients=phi2, save="search_coverage_2d")

# %% [markdown]
# ## 2. The control law
#
# Let $S_k(t) = \sum_{\tau\le t}(f_k(x_\tau) - \phi_k)$ be the running mismatch of coefficient $k$. The direction
# that decreases the metric fastest for a point robot with speed limit $u_{\max}$ is
#
# $$ B(x) = \sum_k \Lambda_k S_k \nabla f_k(x), \qquad u = -u_{\max}\, B / \|B\| . $$
#
# The robot always moves at full speed, towards the places that are *under-visited* compared with $p$.
#
# **Walls.** Every cosine has zero slope normal to every face of the box, $\partial_x \cos(k\pi(x-L)/l) = 0$ at
# $x = L$, so *on* a face the normal component of $B$ is exactly zero: a searcher placed there slides along the
# face and never comes back in (section 5 shows what that cost). The controller therefore works in the
# **interior**, the box shrunk by a margin $m$ (`WALL_MARGIN`, a fraction of each side), where no normal slope
# vanishes, and
#
# 1. from any start outside the interior — on a face, in the margin or outside the box — it first travels in a
#    straight line at $u_{\max}$ to the nearest interior point, recording nothing in $S_k$ on the way; the
#    caller's start is never moved and the time to get in is part of the search;
# 2. inside, a step that would leave the interior is reflected at its face (the mirror symmetry the cosine
#    basis has anyway), so the integrated position never sits on a face.
#
# The same rule is applied by `ErgodicController.step`, one call per control step, so a robot can start the
# search wherever it happens to be; the baselines below share it.
#
# With a live Jupyter kernel, sliders re-run the 2-D search: fewer basis functions give a coarser, faster
# sweep; the speed changes how far the robot gets in the same time. In a batch run (FAST, nbconvert) the cell
# draws the default plot instead.

# %%
SLIDER_STEPS, SLIDER_DT = 1500, 0.01
print(f"wall margin m = {WALL_MARGIN} of each side; slider runs last {SLIDER_STEPS * SLIDER_DT:.0f} s")


def _show(n_basis=10, speed=0.5):
    path = ErgodicController(g2, b2, n_basis=n_basis, max_speed=speed, dt=SLIDER_DT).run(g2.mean(), SLIDER_STEPS)
    return plot_coverage_2d(g2, path, b2)


if live_kernel():
    from ipywidgets import FloatSlider, IntSlider, interact

    interact(_show, n_basis=IntSlider(value=10, min=2, max=20), speed=FloatSlider(value=0.5, min=0.1, max=1.0))
else:
    _show()

# %% [markdown]
# The ergodic metric of the ergodic path keeps falling; the GMM sampling search (straight lines between points
# drawn from $p$) and the spiral search of equal length cover the distribution less evenly.

# %%
s = fig4_setting()
g3, K = s.distribution, s.n_basis
b3 = default_bounds(g3)
n_steps = int(pick(6000, 2000))
erg3 = ErgodicController(g3, b3, n_basis=K, max_speed=s.max_speed, dt=s.dt).run(g3.mean(), n_steps)
smp3 = sampling_trajectory(g3, g3.mean(), n_steps, s.max_speed, s.dt, np.random.default_rng(0), b3)
spi3 = spiral_trajectory(g3, s.target_radius, g3.mean(), n_steps, s.max_speed, s.dt, b3)
phi3 = gmm_coefficients(g3, b3, K)
lengths = np.unique(np.geomspace(100, n_steps, 8).astype(int))
curves = {
    name: (lengths * s.dt, np.array([ergodic_metric(p[:n], g3, b3, K, coefficients=phi3) for n in lengths]))
    for name, p in [("ergodic", erg3), ("sampling", smp3), ("spiral", spi3)]
}
plot_metric_curves(curves, save="search_ergodic_metric")
final = {name: eps[-1] for name, (_, eps) in curves.items()}
print(f"ergodic metric after {n_steps * s.dt:.0f} s of search:")
for name, v in final.items():
    numbers.record(f"metric.{name}.final", v, rel=0.05)
numbers.claim("the ergodic metric of the ergodic path keeps falling", np.all(np.diff(curves["ergodic"][1]) < 0))
numbers.claim("the ergodic path ends with a lower ergodic metric than sampling and spiral search",
              final["ergodic"] < min(final["sampling"], final["spiral"]))

# %% [markdown]
# ## 3. Fig. 4: ergodic versus sampling-based search in 3-D
#
# Six equally weighted Gaussians (red spheres, one standard deviation), a hidden target (blue) drawn from the
# same distribution. Same start (the mixture mean), same speed and same duration for both searchers.

# %%
target = g3.sample(np.random.default_rng(7), 1)[0]
show = int(pick(3000, 1500))
plot_fig4(g3, erg3[:show], smp3[:show], target, s.target_radius, save="fig4_ergodic_vs_sampling")

# %% [markdown]
# ## 4. Time to find: ergodic, sampling and spiral search
#
# Each trial hides a target drawn from $p$; the searcher finds it when it passes within the detection radius.
# All methods: same targets, same speed, same budget `t_max`. The spiral is an Archimedean spiral around the
# mixture mean in the plane of the two main axes, on layers along the third, with pitch
# $2r/\sqrt{d-1}$ so that no point of the covered ellipsoid is farther than $r$ from the path.

# %%
n_trials = int(pick(1000, 200))
t0 = time.perf_counter()
results = {
    m: evaluate(m, g3, s.target_radius, n_trials, s.t_max, 2026, max_speed=s.max_speed, dt=s.dt, n_basis=K)
    for m in METHODS
}
print(f"{n_trials} trials per method, t_max = {s.t_max} s, speed = {s.max_speed}/s, "
      f"target radius = {s.target_radius} ({time.perf_counter() - t0:.1f} s)")
for m, r in results.items():
    print(f"{m:>9}: success {r.success_rate:.3f}  median over successes {r.median_time:5.1f} s  "
          f"median over all {r.median_time_all:5.1f} s  mean (failures = t_max) {r.mean_time_capped:5.1f} s")
    numbers.record(f"time_to_find.{m}.success_rate", r.success_rate, tol=0.02, quiet=True)
    numbers.record(f"time_to_find.{m}.median_over_successes_s", r.median_time, tol=1.0, unit="s", quiet=True)
    numbers.record(f"time_to_find.{m}.mean_failures_as_t_max_s", r.mean_time_capped, tol=1.0, unit="s", quiet=True)
plot_time_to_find(results, save="search_time_to_find")
erg, smp, spi = results["ergodic"], results["sampling"], results["spiral"]
numbers.claim("ergodic search finds more than 5 points more targets than sampling search and more than twice "
              "as many as spiral search", erg.success_rate > smp.success_rate + 0.05
              and erg.success_rate > 2 * spi.success_rate)
numbers.claim("over all trials ergodic search is faster than both baselines (median with failures as never "
              "found, mean with failures as t_max)",
              all(erg.median_time_all < o.median_time_all and erg.mean_time_capped < o.mean_time_capped
                  for o in (smp, spi)))
numbers.claim("over the successful trials alone the spiral has the shortest median",
              spi.median_time < min(erg.median_time, smp.median_time))
numbers.claim("over the successful trials ergodic and sampling search have medians within 5 s of each other",
              abs(erg.median_time - smp.median_time) < 5.0)
late = np.linspace(s.t_max / 3, s.t_max, 200)  # the CDFs from a third of the budget on


def found_by(r, t):
    return (r.times[:, None] <= t).mean(axis=0)  # NaN (not found) compares False


numbers.claim(f"from t = {s.t_max / 3:.0f} s (a third of the budget) on, ergodic search has found at least as "
              "many targets as either baseline",
              np.all(found_by(erg, late) >= np.maximum(found_by(smp, late), found_by(spi, late))))

# %% [markdown]
# **What we find.** Ergodic search finds clearly more targets within the budget than GMM sampling and far more
# than the spiral, and from a third of the budget on its time-to-find distribution (the CDF) lies above both
# (early on, sampling search's straight dashes find some near targets sooner): the paper's claim on success
# rate holds (more than 5 points above sampling and more than twice the spiral, checked above). The paper also
# says ergodic search is faster. Over *all* trials it is (shorter median and mean with failures counted). Over
# the *successful* trials alone it is not: the spiral has the shortest median because it only ever finds the
# targets close to the mean, and ergodic and sampling search are about tied (medians within 5 s of each other)
# — the ergodic searcher's successes include the hard targets the others never reach. We report this as it is.
#
# ## 5. Starting on a face or outside the box
#
# Every run so far started at the mixture mean, which never brings the searcher near a face. On the robot the
# search starts wherever the tool is after the approach, which may well be on or outside the prior's box.
# Before the start rule of section 2, a searcher started on a face (or outside, clipped onto it) slid along
# that face for the whole budget, because the normal component of $B$ is exactly zero there (checked below; in
# the interior it is not). Here is one run of the 2-D mixture from a start outside the box: the entry leg
# (blue) goes straight to the nearest interior point at the speed limit, then the ergodic search takes over.

# %%
probe = ErgodicController(g2, b2, n_basis=10, max_speed=0.5, dt=0.01)
probe.step(g2.mean())  # one recorded point, so that S_k is not zero
on_face, in_interior = np.array([b2[0, 0], 0.5]), np.array([probe.interior[0, 0], 0.5])
numbers.claim("on the lower x face the x component of B is exactly zero, at the interior's face it is not",
              probe.gradient(on_face)[0] == 0.0 and probe.gradient(in_interior)[0] != 0.0)

start_out = b2[0] - np.array([0.2, 0.1])  # below and left of the box
controller_out = ErgodicController(g2, b2, n_basis=10, max_speed=0.5, dt=0.01)
path_out = controller_out.run(start_out, 1500)
numbers.claim("the caller's start is not moved: it is the first sample of the path",
              np.array_equal(path_out[0], start_out))
print(f"start {start_out.round(3)}, entry point {entry_point(start_out, b2).round(3)}")
numbers.record("start_outside.entry_leg_s", np.linalg.norm(entry_point(start_out, b2) - start_out) / 0.5,
               tol=1e-6, unit="s")

# %%
plot_start_outside(g2, path_out, b2, controller_out.interior, save="search_start_outside")

# %% [markdown]
# The start-rule table for the Fig. 4 mixture, all three methods with the same start rule: from the mean, from
# just inside the interior, exactly on the lower $x$ face, and 0.1 outside it. The entry time (counted in every
# time to find) is printed; success from the face and from outside stays within 3 points of the success from
# just inside (checked).

# %%
n_table = int(pick(1000, 300))
inner3 = interior_bounds(b3)
mu3 = g3.mean()
starts3 = {"mean": mu3, "just inside": np.r_[inner3[0, 0] + 1e-3, mu3[1:]], "on the face": np.r_[b3[0, 0], mu3[1:]],
           "0.1 outside": np.r_[b3[0, 0] - 0.1, mu3[1:]]}
table = {m: {} for m in METHODS}
for m, k in bar([(m, k) for m in METHODS for k in starts3], desc="searches", unit="search"):
    table[m][k] = evaluate(m, g3, s.target_radius, n_table, s.t_max, 2026, max_speed=s.max_speed, dt=s.dt,
                           n_basis=K, start=starts3[k])
print(f"success rate, {n_table} targets, {s.t_max:.0f} s; entry time in brackets")
print(f"{'':>9} " + "".join(f"{k:>20}" for k in starts3))
for m, row in table.items():
    print(f"{m:>9} " + "".join(f"{r.success_rate:>12.3f} ({r.entry_time:.2f} s)" for r in row.values()))
for m, row in table.items():
    for k, r in row.items():
        numbers.record(f"start_rule.{m}.success_rate[{k}]", r.success_rate, tol=0.02, quiet=True)
numbers.claim("from the face and from 0.1 outside, every method's success is within 3 points of its success "
              "from just inside", all(abs(row[k].success_rate - row["just inside"].success_rate) <= 0.03
                                      for row in table.values() for k in ("on the face", "0.1 outside")))
numbers.claim("the ergodic searcher finds more than 40 % of the targets from the face and from outside",
              min(table["ergodic"][k].success_rate for k in ("on the face", "0.1 outside")) > 0.4)

# %% [markdown]
# ## 6. Why tensor trains make 6-D feasible
#
# With $K$ basis functions per dimension there are $K^d$ coefficients: $10^6$ in 6-D. The dense controller
# updates and contracts all of them at every step. A tensor train stores the coefficient tensor as $d$ small
# cores, $A[k_1..k_d] = G_1[k_1]\cdots G_d[k_d]$, and the gradient $B$ needs only contractions of those cores
# with the $d$ vectors of basis values at $x$ — $O(dKr^2)$ instead of $O(K^d)$. The coefficients of the GMM
# come from a TT-cross ([24]) of the closed form; the running mismatch $S_k$ is kept as a train too, with the
# newest points in a small buffer that is folded in and re-compressed every few steps.
#
# Timings on this machine (full numbers: `python -m pitrepro bench search`):

# %%
from pitrepro.build.benchmarks.search import time_controller  # noqa: E402

cases = pick([(3, 10, "dense"), (6, 5, "dense"), (6, 5, "tt"), (6, 10, "tt")],
             [(3, 10, "dense"), (4, 6, "dense"), (4, 6, "tt")])
for d, K_, method in bar(cases, desc="controllers timed", unit="controller"):
    r = time_controller(d, K_, method, n_calls=int(pick(300, 60)))
    print(f"d = {d}, K = {K_:2d}, {method:>5}: {K_ ** d:>8} coefficients, set-up {r['setup_s']:6.2f} s, "
          f"step median {r['median_us']:7.1f} µs")

# %% [markdown]
# The dense path is faster as long as $K^d$ is small; `ErgodicController(..., method="auto")` uses it up to
# `DENSE_MAX_SIZE` coefficients (printed below, e.g. 6-D with $K = 5$), the crossover measured by
# `python -m pitrepro bench search`. For 6-D with $K = 10$ the dense tensor alone takes the memory printed below
# and every step would touch all of it, so the TT path is the default there.

# %%
from pitrepro.search.ergodic import DENSE_MAX_SIZE  # noqa: E402

print(f"DENSE_MAX_SIZE = {DENSE_MAX_SIZE}; 6-D, K = 5: {5 ** 6} coefficients (dense); "
      f"6-D, K = 10: {10 ** 6} coefficients, {10 ** 6 * 8 / 1e6:.0f} MB as float64 (tensor train)")
numbers.claim("method='auto' is dense for 6-D with K = 5 and a tensor train for 6-D with K = 10",
              5**6 <= DENSE_MAX_SIZE < 10**6)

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
# ### Exercise 1: the density of a Gaussian mixture
#
# Write `gmm_pdf(x, weights, means, covariances)`: the density (N,) of the mixture at the points `x` (N, d), with
# `weights` (M,), `means` (M, d) and `covariances` (M, d, d):
#
# $$p(\mathbf x) = \sum_{m=1}^{M} w_m\,
#   \frac{\exp\!\big(-\tfrac12(\mathbf x - \boldsymbol\mu_m)^T\Sigma_m^{-1}(\mathbf x - \boldsymbol\mu_m)\big)}
#        {\sqrt{(2\pi)^d\det\Sigma_m}} .$$
#
# *Hint.* `np.linalg.solve(S, z.T)` applies $\Sigma^{-1}$ without forming it; `np.einsum` sums the quadratic form
# of every point at once. The cases go from 1-D to 6-D, with correlated covariances and unequal weights. The
# reference is `GaussianMixture.pdf`.

# %%
from pitrepro import exercises  # noqa: E402


def gmm_pdf(x, weights, means, covariances):
    """Density (N,) of the Gaussian mixture (weights (M,), means (M, d), covariances (M, d, d)) at x (N, d)."""
    raise NotImplementedError


# %%
exercises.check_or_demo(gmm_pdf, exercises.check_gmm_pdf)

# %% [markdown]
# ### Exercise 2: the ergodic metric of a trajectory (§1; Mathew & Mezić [23])
#
# Write `my_ergodic_metric(trajectory, phi, bounds)`: the metric (a float) of a trajectory (T, d) sampled at equal
# time steps against the coefficients `phi`, shape (K,)*d, of a distribution on the box `bounds` = $[L, U]$,
# shape (2, d), with side lengths $l_i = U_i - L_i$:
#
# $$c_k = \frac1T\sum_{t} f_k(\mathbf x_t),\quad
#   f_k(\mathbf x) = \prod_{i=1}^{d}\frac{\cos(k_i\pi(x_i - L_i)/l_i)}{\sqrt{h_{k_i}}},\ \ h_0 = l_i,\ h_{k>0} = l_i/2,
#   \qquad \varepsilon = \sum_k \Lambda_k (c_k - \phi_k)^2,\quad \Lambda_k = (1 + \|k\|^2)^{-(d+1)/2} .$$
#
# *Hint.* `np.ndindex(*phi.shape)` walks over all multi-indices $k$; the basis is a product of one-dimensional
# cosines, so you may also build the $d$ factors of shape (T, K) and combine them. The cases include a single
# sample, a trajectory stuck in a corner, a box that is not at the origin and has sides of different lengths, and
# 1, 2 and 3 dimensions. The reference is `ergodic_metric` of `pitrepro.search`.

# %%
def my_ergodic_metric(trajectory, phi, bounds):
    """Ergodic metric of a trajectory (T, d) against the coefficients phi (K,)*d on the box bounds (2, d)."""
    raise NotImplementedError


# %%
exercises.check_or_demo(my_ergodic_metric, exercises.check_ergodic_metric)
