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
# # 06 — The bayonet bulb (Sec. IV–V, Figs. 7 and 8)
#
# The paper's second experiment inserts a car bulb with a bayonet base into its casing: a peg-in-hole along the
# axis, where two slots in the casing fix the bulb's orientation, then a turn that locks the pins under the
# casing's wall. The casing is mounted on an inclined plate whose position and rotation the robot does not know:
# a camera sees it, the point cloud is registered against the one taught, the prior of the initial pose is moved
# with it ($T_a T_b T_a^{-1}$), and an ergodic search by contact finds the pose from which the taught policy
# (the invariances of Sec. II, the AIC of Sec. III) inserts and locks the bulb. Finally a hand holds the housing
# and moves it during the insertion.
#
# Here everything runs on the simulated Franka Research 3 (PyBullet, 1 kHz torque control), in this order:
#
# 1. the casing, the bulb and the camera; the teaching views $P_0$ and the prior (Fig. 7 left);
# 2. one trial on a random inclined plate: $P_1$, the registration and the ergodic search (Fig. 7 right),
#    the picture of the FR3 with the bulb (Fig. 8 left), the phase and invariances of the insertion (Fig. 8
#    right) and a Meshcat animation of the whole run;
# 3. ergodic search, GMM sampling and spiral search on the same plate poses and seeds;
# 4. the housing moved by a hand: the locked rate and the contact force against the motion's amplitude, for the
#    invariant policy and for a replay, both with the AIC.
#
# The library does the work: `pitrepro.sim.bulb` (the bulb as a tool), `pitrepro.sim.casing` (casing and plate),
# `pitrepro.vision` (camera, registration, prior), `pitrepro.search` (the searchers),
# `pitrepro.experiments.bulb` (the scenario: teaching, vision, search, detection, insertion, success), the same
# episode runner and sweep runner as the wire experiment, and `pitrepro.plots.bulb`. Every number quoted below
# is printed by a cell and recorded (`numbers.record`); checkable statements are asserted (`numbers.claim`).

# %%
import numpy as np
from IPython.display import Markdown, display

from pitrepro import report
from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import fast_mode, figures_dir, live_kernel, pick
from pitrepro.experiments import bulb, bulb_search, sweep
from pitrepro.plots import bulb as plots
from pitrepro.sim.bulb import bulb_for
from pitrepro.sim import casing as casing_model
from pitrepro.sim.casing import CasingGeometry, PlatePose
from pitrepro.sim.render import render

print("fast mode:", fast_mode())
print_run_times("06_bulb_experiment")
numbers.start("06_bulb_experiment")

# %% [markdown]
# ## 1. Casing, bulb, camera and the prior (Fig. 7 left)
#
# The casing is built from boxes (a polygonal bore with two axial slots, a circumferential groove turning one
# side of the polygon from each slot, a bottom and an asymmetric mount block), standing on an L-shaped plate; the
# bulb is a capsule-shaped base (its rounded bottom is the lead-in) with two square pins, held along the hand's
# approach axis. The clearances are those of a tight 3D print, below what vision resolves:

# %%
casing = CasingGeometry()
bulb_geometry = bulb_for(casing)
window_deg = np.degrees((casing.slot_width - bulb_geometry.pin_diameter) / 2
                        / (bulb_geometry.base_radius + bulb_geometry.pin_length))
print(f"base Ø{2e3 * bulb_geometry.base_radius:g} mm in a bore of radius {1e3 * casing.bore_radius:g} mm: "
      f"radial clearance {1e3 * casing.radial_clearance:g} mm")
print(f"pins {1e3 * bulb_geometry.pin_diameter:g} mm in slots {1e3 * casing.slot_width:g} mm wide: the pins pass "
      f"the mouth within ±{window_deg:.2f} deg of the slots")
print(f"lock: turn {np.degrees(casing.lock_angle):g} deg at the groove depth {1e3 * casing.groove_depth:g} mm")
numbers.record("geometry.radial_clearance_mm", 1e3 * casing.radial_clearance, tol=1e-9, quiet=True)
numbers.record("geometry.slot_window_deg", window_deg, tol=1e-6, quiet=True)
numbers.record("geometry.lock_angle_deg", np.degrees(casing.lock_angle), tol=1e-9, quiet=True)

# %% [markdown]
# At the teaching pose (the plate horizontal) the camera (a D435i at 424 × 240 with its depth noise) takes 32
# views around the casing. Each view's centre and principal axes (open3d) are one vision estimate; their spread
# is the GMM prior of the initial pose (position and angle about the casing axis); the fused views are the
# model $P_0$. The taught initial pose is the casing frame: the pins' axis in the mouth's plane, over the slots.

# %%
teaching, frame_taught = bulb.teaching()
prior = teaching.prior.mixture
std = np.sqrt(np.diag(prior.covariance()))
print(f"{len(teaching.views)} views, {len(teaching.points())} points in P0; prior: {prior.n_components} components, "
      f"overall std {1e3 * std[0]:.1f}, {1e3 * std[1]:.1f}, {1e3 * std[2]:.1f} mm and {np.degrees(std[3]):.1f} deg")
numbers.record("teaching.n_views", len(teaching.views), tol=0, quiet=True)
numbers.record("teaching.angle_std_deg", float(np.degrees(std[3])), tol=0.3, rel=0.2, quiet=True)
plots.plot_cloud_with_prior(teaching.points(), prior, orientation=teaching.prior.reference,
                            save="fig7_left_point_cloud_gmm");

# %% [markdown]
# ## 2. One trial on an unknown inclined plate
#
# The plate is drawn at random (inclination up to 30°, position within ±5 cm, any rotation about its normal).
# The bulb sits in the gripper turned by a few degrees about its axis (a grasp error that vision cannot see), so
# the search distribution is the moved vision prior with that uncertainty added to its angle. The search
# coordinates are taken from the two lateral positions across the axis (mm) and the angle about it (degrees):
# the axial coordinate is what the light press sets and what the detection reads. Which of them are searched
# follows from what the prior leaves uncertain beyond the parts' own capture range (`bulb_search.choose_dims`,
# its numbers printed below): the rounded bottom centres the base in the bore from anywhere its front lands
# inside the mouth, less a friction margin, and the pins pass the slots only within the slots' clearance. A
# coordinate not searched is held at the prior's mean. The initial pose is detected from
# position and force only: the pins rest on the rim (an axial contact force, a settled axial position), then the
# bulb advances by more than the detection threshold — the pins dropped into the slots. The current pose is
# then the initial pose of the policy, which inserts to the groove and turns.

# %%
from pitrepro.viz import Scene  # noqa: E402

SEED = 1
scene = Scene(fps=25, start_server=live_kernel())  # a live server only in a live kernel
if live_kernel():
    display(scene.live_link())
pictures = {}


tasks = []


def on_frame(world, t):
    """Meshcat frames of the whole run, and one rendered picture half a second into the insertion."""
    scene.capture(world, t)
    found = tasks[0].found_at if tasks else None
    if "scene" not in pictures and found is not None and t > found + 0.5:
        pictures["scene"] = render(world, yaw=60.0, pitch=-20.0, width=960, height=720, robot_links=())


plate = PlatePose.random(np.random.default_rng([SEED, 5]))
result = bulb.run_bulb_trial(bulb.BulbScenario(plate=plate, seed=SEED), on_frame=on_frame, task_hook=tasks.append)
s = result.summary()
print(f"plate: inclination {np.degrees(plate.inclination):.1f} deg, offset {np.round(1e3 * np.array(plate.offset), 1)}"
      f" mm, yaw {np.degrees(plate.yaw):.0f} deg; bulb turned {result.info['grasp_angle_deg']:.1f} deg in the gripper")
print(f"registration: {s['registration_error_mm']:.2f} mm, {s['registration_error_deg']:.2f} deg "
      f"(axis {s['registration_axis_deg']:.2f} deg, about the axis {s['registration_about_axis_deg']:.2f} deg), "
      f"fitness {s['registration_fitness']:.2f}, {s['registration_s']:.2f} s")
print(f"found the initial pose after {s['search_time_s']:.2f} s, locked at {s['locked_at_s']:.2f} s; "
      f"peak contact force {s['contact_force_peak_N']:.0f} N; success: {s['success']}")
numbers.claim("the single trial finds the initial pose and locks the bulb", bool(s["success"]))
numbers.record("single.search_time_s", s["search_time_s"], tol=0.5, quiet=True)
numbers.record("single.registration_error_mm", s["registration_error_mm"], tol=0.3, quiet=True)
numbers.record("single.registration_error_deg", s["registration_error_deg"], tol=0.3, quiet=True)
capture = bulb_search.capture_ranges(casing, bulb_geometry)
share = bulb_search.captured(result.space, capture)
space_std = np.sqrt(np.diag(result.space.mixture.covariance()))
print(f"capture range: the rounded bottom centres the base from {capture['lateral_mm']:.1f} mm off the axis "
      f"(bore radius less the base radius times the friction angle's sine); the pins pass within "
      f"±{capture['angle_deg']:.2f} deg")
print(f"the prior: lateral std {space_std[0]:.1f} and {space_std[1]:.1f} mm, {100 * share['lateral']:.0f} % of it "
      f"within the lateral capture range; angle std {space_std[2]:.1f} deg, {100 * share['angle']:.0f} % within "
      f"the pins' window (needed to leave a coordinate to the contact: {100 * bulb_search.COVERAGE:.0f} %)")
print("searched coordinates:", ", ".join(result.space.dims))

# %% [markdown]
# Vision took `n_views` views: the camera's capture is checked against the found pose (free space, coverage,
# the plate as a second witness) and a refused view is retried from the camera turned about the plate's
# vertical.
#
# **Where the contact force peaks.** A run's 99th percentile of the contact force is a newton or two, its peak
# tens of newtons, in one period. `force_budget` takes the forces apart by phase and compares the peak with two
# impacts of the arm's reflected inertia $\Lambda = (J M^{-1} J^T)^{-1}$ arriving at speed $v$. On a rigid contact
# (PyBullet's default) it is stopped within one 1 ms period, at $|\Lambda J \Delta\dot q| / \Delta t$: a few
# kilograms at 15 mm/s is close to 100 N (printed below for the run). The printed casing is not rigid: a metal
# pin on a PLA wall has a contact stiffness of about
# $k \approx \frac{\pi}{4} E^* l \approx 10^6$ N/m ($E^* \approx 4$ GPa, a contact line of 0.3 mm), and its impact
# barely rebounds, so the contact is critically damped for the arm's reflected mass $m$, $b = 2\sqrt{k m}$. Such a
# contact meets the arriving arm with at most its damper's force $b v$: at $m \approx 5$ kg and 15 mm/s about
# 70 N. The speeds come from the task: the pins reach the groove's floor at the speed the policy's press gives a
# free bulb, press force over the AIC's damping; in the search the pins drop onto the rim when the rounded bottom
# slides off the mouth's edge. The steady terms are small: the press, friction (PyBullet multiplies the two
# bodies' coefficients), and neither a spring nor a detent: the printed casing's lock is the groove's geometry.

# %%
budget = bulb.force_budget(result)
for name, row in budget["phases"].items():
    if row:
        print(f"{name:9s}: peak {row['peak_N']:6.1f} N at {row['t_peak_s']:5.2f} s, p99 {row['p99_N']:5.2f} N "
              f"({row['periods']} periods)")
peak = budget["peak"]
print(f"the peak, {peak['force_N']:.0f} N in the {peak['phase']}: the arm's reflected mass "
      f"{peak['effective_mass_kg']:.1f} kg at {peak['speed_mm_s']:.0f} mm/s (the arm's change of momentum over "
      f"the step: {peak['impulse_N']:.0f} N); a rigid stop within one period would be {peak['rigid_impact_N']:.0f} "
      f"N, the compliant contact's damper b v is {peak['compliant_impact_N']:.0f} N")
print(f"casing contact: k = {casing_model.CASING_CONTACT_STIFFNESS:.0e} N/m, b = 2 sqrt(k m) = "
      f"{casing_model.CASING_CONTACT_DAMPING:.0f} N s/m for m = {casing_model.ARM_REFLECTED_MASS} kg")
print("steady terms:", {k: round(v, 2) for k, v in budget["budget"].items()}, "; views:", s["n_views"])
numbers.claim("the run's force peak is at most the compliant contact's impact b v plus the press",
              peak["force_N"] <= peak["compliant_impact_N"] + budget["budget"]["aic_press_N"])

# %% [markdown]
# Fig. 7 right: the displaced cloud $P_1$ and the positional part of the ergodic search (the commanded lateral
# positions in the mouth's plane, up to the detection; the angle, the coordinate that matters, is not drawn).

# %%
space = result.space
positions = np.array([space.pose(x)[0] for x in result.path])
plots.plot_cloud_with_search(result.cloud, positions, mixture=result.located.prior.mixture,
                             orientation=space.reference_quaternion, save="fig7_right_displaced_cloud_search");

# %% [markdown]
# Fig. 8 left: the FR3 holding the bulb in the casing during the insertion (PyBullet's offscreen renderer).
# Fig. 8 right: the phase and the commanded invariances of the insertion from the found pose — first the
# translation along the axis ($\nu$), then the turn about it ($\omega_x$).

# %%
plots.fig8_left_bulb_scene(pictures["scene"], save="fig8_left_bulb_scene");
plots.fig8_right_invariances_bulb(result.run, s["search_time_s"], save="fig8_right_invariances_bulb");

# %% [markdown]
# The whole run in Meshcat (search, insertion, lock), embedded as static HTML so that it plays in the saved
# notebook without a server.

# %%
scene.publish_animation(repetitions=2)
print(f"{scene.n_frames} frames recorded")
scene.show(height=480)

# %% [markdown]
# ## 3. Ergodic search, GMM sampling and spiral search
#
# The same seeded plate poses, grasp errors and camera noise for every method (seed $k$ is the same trial
# setting in each column), the same speed limit of the searcher and the same start at the prior's mean. A trial
# succeeds when the initial pose is found within the search limit (30 s; shorter in FAST mode, printed below)
# and the bulb is then locked. The trials run over a process pool (`sweep.run_sweep`) and the table is written
# as CSV beside the figure. Like the wire experiment, a trial is bitwise reproducible for its seed, whichever
# worker runs it: the registration runs open3d on one thread (its multi-threaded RANSAC moved the result from
# run to run by more than rounding, which the contacts then amplified). That was shown on this machine only;
# another machine of the same kind (the CI's) may round differently and flip a trial, so a fresh run's rates
# are checked to within one trial (1/n) and its mean and median search times to within 0.5 s (a reasoned
# margin: the time one searcher pass over the slots takes), not exactly.
#
# **What the failures taught us.** An earlier version held the bulb softly in tilt and about its axis during the
# search. Looking at the failing seeds showed three mechanisms: (i) the bulb entered the bore tilted and wedged
# its pins on a slot's edge; the policy's lag compensation then ran the phase on to the turn, which pressed the
# pins against the slot's side, and the lock turn stalled short of the groove's end; (ii) the rim's friction made
# the bulb's angle lag the searcher's by about the width of the slots' window, so that passes of the searcher
# over the slots were missed and the search took long; (iii) with GMM sampling's jumps, the rounded bottom
# rested on the mouth's edge off the axis and then slid into the bore, which the detection took for the pins'
# drop. The fixes are in the method, not in the clearances: vision gives the axis to a fraction of a degree (the
# registration errors are in the table below), so the search now holds the tilt and the angle several times
# stiffer (the stiffnesses in use are printed below); and the detection never takes the resting position
# shallower than the rim at the registered pose, so only an advance past the rim counts. Two other changes were
# tried and not kept: a faster searcher missed more passes, and bounding the policy's lead (so that the turn
# cannot start before the insertion ends) stalled the turn, because the policy needs its lead to skip the part
# of the demonstrated insertion the found pose has already done.

# %%
SEEDS = pick(30, 2)
LIMIT = pick(30.0, 10.0)
limits = {"search_limit": LIMIT, "t_max": LIMIT + 10.0}
print(f"{SEEDS} seeds per method, search limit {LIMIT:g} s")
defaults = bulb.BulbScenario()
print(f"search stiffness: tilt {defaults.tilt_stiffness:g} N m/rad, about the axis {defaults.twist_stiffness:g} "
      f"N m/rad, axial {defaults.press_stiffness:g} N/m, lateral {defaults.lateral_stiffness:g} N/m; searcher "
      f"speed limit {defaults.search_speed:g} units/s")
csv_path = figures_dir() / "bulb_search_time.csv"
for cell in sweep.cells(bulb.METHODS, [0.0], SEEDS):  # every trial's arguments checked before the first runs
    bulb.check_trial_arguments(*cell, **limits)
table = sweep.run_sweep(bulb.run_trial, list(bulb.METHODS), [0.0], SEEDS, csv_path=csv_path, desc="bulb trials",
                        **limits)
rows = []
for method in bulb.METHODS:
    group = [r for r in table if r["method"] == method]
    times = np.array([r["search_time_s"] for r in group if r["search_time_s"] is not None], dtype=float)
    locked = sum(bool(r["success"]) for r in group)
    low, high = report.wilson_interval(locked, len(group))
    rows.append({"method": method, "n": len(group), "found": len(times), "locked": locked, "ci_low": low,
                 "ci_high": high,
                 "mean_s": float(times.mean()) if len(times) else float("nan"),
                 "median_s": float(np.median(times)) if len(times) else float("nan"),
                 "reg_mm_max": max(r["registration_error_mm"] or 0.0 for r in group),
                 "reg_deg_max": max(r["registration_error_deg"] or 0.0 for r in group)})
display(Markdown(report.markdown_table(rows, {
    "method": "method", "n": "trials", "found": "found in time", "locked": "locked",
    "ci_low": ("locked 95 % low", ".2f"), "ci_high": ("95 % high", ".2f"), "mean_s": ("mean [s]", ".1f"),
    "median_s": ("median [s]", ".1f"), "reg_mm_max": ("max reg. error [mm]", ".2f"),
    "reg_deg_max": ("max reg. error [deg]", ".2f")})))
# Reproducible here, but another machine may flip a trial: a rate to within one trial, a time to within 0.5 s.
TIME_TOL = 0.5
for row in rows:
    key = f"methods.{row['method']}"
    rate_tol = 1.0 / row["n"]
    numbers.record(f"{key}.found_rate", row["found"] / row["n"], tol=rate_tol, quiet=True)
    numbers.record(f"{key}.locked_rate", row["locked"] / row["n"], tol=rate_tol, quiet=True)
    if np.isfinite(row["mean_s"]):
        numbers.record(f"{key}.mean_search_s", row["mean_s"], tol=TIME_TOL, quiet=True)
        numbers.record(f"{key}.median_search_s", row["median_s"], tol=TIME_TOL, quiet=True)
numbers.claim("every registration of the sweep is within 2 mm and 2 deg of the ground truth",
              all((r["registration_error_mm"] or 99) < 2.0 and (r["registration_error_deg"] or 99) < 2.0
                  for r in table))
plots.bulb_search_time(table, limit=LIMIT, save="bulb_search_time");

# %% [markdown]
# The goals of the full run (30 plates, 30 s limit): the ergodic search locks at least 95 % of the plates and
# finds the initial pose in at most 9 s on average (the paper's figure). They are checked below in the full
# run; FAST mode's shorter limit and two seeds say nothing about them. In the full run ergodic search is
# **not** the fastest searcher: at least one baseline has a shorter mean search time (checked below, and the
# baselines that do are printed; the table has the mean and median search times of each). With today's prior
# the search is three-dimensional (the rule's numbers are printed in section 2), but the angle is what the pins'
# window decides: a baseline that moves mostly in the angle — the GMM sampling's straight jumps, the spiral's
# tight loops around the prior's mean — can cross the slots' window sooner than the ergodic path, which spends
# its speed covering the lateral coordinates too.

# %%
ergodic = next(row for row in rows if row["method"] == "ergodic")
if LIMIT >= 30.0 and SEEDS >= 30:
    numbers.claim("ergodic search locks at least 95 % of the plates with the 30 s limit",
                  ergodic["locked"] >= 0.95 * ergodic["n"])
    numbers.claim("ergodic search finds the initial pose in at most 9 s on average", ergodic["mean_s"] <= 9.0)
    faster = [row["method"] for row in rows if row["mean_s"] < ergodic["mean_s"]]
    print("baselines with a shorter mean search time than ergodic search:", faster or "none")
    numbers.claim("in the full run ergodic search is not the fastest searcher: at least one baseline has a "
                  "shorter mean search time", len(faster) > 0)
else:
    print(f"FAST mode ({SEEDS} seeds, {LIMIT:g} s limit): the 30 s goals are checked in the full run")

# %% [markdown]
# **The contact force over the sweep.** Each run's peak (one period) and 99th percentile of the contact force on
# the bulb, per method. The goal asks for a median peak within three times the median p99 and no peak above
# 60 N. The peaks are the impacts of the section above: the arm's reflected inertia arriving at the speed the
# press gives a free bulb, met by the casing's compliant contact with about $b v$. The cell prints how far the
# runs are from the goal.

# %%
forces = bulb.force_summary(table)
display(Markdown(report.markdown_table(forces, {
    "method": "method", "n": "runs", "peak_median_N": ("median peak [N]", ".1f"),
    "peak_max_N": ("largest peak [N]", ".1f"),
    "p99_median_N": ("median p99 [N]", ".2f"), "ratio": ("median peak / median p99", ".1f"),
    "above_60": "peaks above 60 N"})))
for row in forces:
    numbers.record(f"forces.{row['method']}.peak_median_N", row["peak_median_N"], tol=5.0, rel=0.15, quiet=True)
    numbers.record(f"forces.{row['method']}.p99_median_N", row["p99_median_N"], tol=0.5, rel=0.2, quiet=True)

# %% [markdown]
# **The angle alone.** The registration's errors in the table above are a small fraction of the rounded
# bottom's lateral capture range (printed in section 2), so the angle alone looks like enough. The rule keeps
# the lateral coordinates because the taught prior (the spread of single views' estimates) is wider laterally
# than the registration's errors: the share of it within the capture range, printed in section 2, is short of
# the share needed. The same plates and seeds were searched in the angle alone (`search_dims=("angle_deg",)`,
# the lateral position held at the prior's mean), and it does not do better: in the full run fewer plates lock
# with ergodic search than with all three coordinates (checked below; the table has every method). In the full run its
# failures are printed with the bulb's final depth: searches that end at the limit with the pins resting on
# the rim (a depth of about minus the pin radius), and trials that leave the workspace with the pins already
# at the groove's depth. Neither is a start outside the lateral capture range, so the lateral motion helps in
# some other way than covering the prior; which way is not established here. The search stays in all three
# coordinates.

# %%
angle_table = sweep.run_sweep(bulb.run_trial, list(bulb.METHODS), [0.0], SEEDS, desc="bulb trials, angle alone",
                              csv_path=figures_dir() / "bulb_search_time_angle.csv", search_dims=("angle_deg",),
                              **limits)
compare = []
for dims, runs in (("all three", table), ("angle alone", angle_table)):
    for method in bulb.METHODS:
        group = [r for r in runs if r["method"] == method]
        times = np.array([r["search_time_s"] for r in group if r["search_time_s"] is not None], dtype=float)
        compare.append({"dims": dims, "method": method, "n": len(group), "found": len(times),
                        "locked": sum(bool(r["success"]) for r in group),
                        "mean_s": float(times.mean()) if len(times) else float("nan"),
                        "median_s": float(np.median(times)) if len(times) else float("nan")})
display(Markdown(report.markdown_table(compare, {
    "dims": "searched", "method": "method", "n": "trials", "found": "found in time", "locked": "locked",
    "mean_s": ("mean [s]", ".1f"), "median_s": ("median [s]", ".1f")})))
print(f"the pins on the rim: depth -{1e3 * bulb_geometry.pin_diameter / 2:g} mm; the groove at "
      f"{1e3 * casing.groove_depth:g} mm")
failed = [r for r in angle_table if not r["success"]]
for r in failed:
    depth = "none" if r.get("final_depth_mm") is None else f"{r['final_depth_mm']:.1f} mm"
    print(f"angle alone, {r['method']}, seed {r['seed']}: {str(r['failure']).split(':')[0]}, final depth {depth}")
print(f"{len(failed)} of {len(angle_table)} trials in the angle alone not locked")
if LIMIT >= 30.0 and SEEDS >= 30:
    both = {(row["dims"], row["method"]): row for row in compare}
    numbers.claim("searching the angle alone locks fewer plates than searching all three coordinates "
                  "(ergodic search)", both["angle alone", "ergodic"]["locked"] < both["all three", "ergodic"]["locked"])

# %% [markdown]
# **Without self-centring (an ablation).** The bulb's rounded bottom is what centres the base in the bore (its
# capture range is printed in section 2). A flat-bottomed bulb (`bottom="flat"`) has no lead-in: a sharp flat face
# on a sharp mouth enters only within the radial clearance. PyBullet, though, rounds every box's and cylinder's
# edges by its collision margin $m$, on the bulb's rim and on the mouth's edge alike, so the flat face still
# slides in from up to $c + 2m(1 - \sin\arctan\mu)$ off the axis (printed below; a press test in
# `tests/test_bulb_ablation.py` agrees). The rule then keeps the lateral coordinates for the flat bottom too
# (printed). Searches with the flat bottom are not part of this notebook's runs.

# %%
flat_geometry = bulb_for(casing, bottom="flat")
flat_capture = bulb_search.capture_ranges(casing, flat_geometry)
print(f"flat bottom: lateral capture {flat_capture['lateral_mm']:.2f} mm (radial clearance "
      f"{1e3 * casing.radial_clearance:.2f} mm, collision margin {1e3 * bulb_search.COLLISION_MARGIN:g} mm), "
      f"rounded {capture['lateral_mm']:.2f} mm; angle window ±{flat_capture['angle_deg']:.2f} deg both")
flat_share = bulb_search.captured(result.space, flat_capture)
print(f"the prior within the flat bottom's lateral capture: {100 * flat_share['lateral']:.0f} % (rounded: "
      f"{100 * share['lateral']:.0f} %); searched coordinates with the flat bottom: "
      f"{', '.join(bulb_search.choose_dims(result.space, flat_capture))}")
numbers.claim("the flat bottom's lateral capture range is a fraction of the rounded bottom's",
              flat_capture["lateral_mm"] < 0.5 * capture["lateral_mm"])

# %% [markdown]
# ## 4. The housing held by a hand
#
# The casing is now a driven body, moved through the dynamics by a seeded band-limited random motion (the
# operator motion of the wire experiment): a rotation about the mouth's centre of the given amplitude in
# degrees and a translation of the same number in millimetres, from the start of the search to the lock. The
# driven housing moves through its velocity (the contacts see it): `tests/test_bulb.py` checks that the body's
# velocity equals the finite difference of its poses and the commanded one.
#
# The paper's person performs random displacements of the housing. The sweep moves it by 6 and 10 degrees and
# millimetres, at bandwidths of 0.5 and 1 Hz, with 20 seeds per cell (FAST mode runs the cells printed below). A seed
# draws the plate, the grasp, the camera's noise and the hand's motion. Beside the invariant policy runs a
# replay with the same AIC (`bulb.ReplayInsertion`): from the found pose the demonstration's trajectory is
# replayed sample by sample, moved rigidly to start there, so its path stays where the housing was at the
# detection. It is the contrast the wire experiment draws between (b)/(c) and (d). The search is the same in
# both; only what runs after the detection differs. At amplitude 0 the bandwidth changes nothing: the static
# point of the policy is the ergodic search's trials of § 2 (the same plates and seeds), the replay's is run here.
#
# The insertion confirms a detection: shortly after it the bulb must have advanced along the axis (the numbers
# are printed below), or the detection was false and the search resumes. Without that check, the housing moving
# away under the pins resting on the rim looked like their drop, and the policy then turned the pins on the rim.

# %%
from collections import Counter  # noqa: E402

MOTION_AMPLITUDES = pick([6.0, 10.0], [6.0])
MOTION_SEEDS = pick(20, 1)
MOTION = pick(list(bulb.MOTION_CONDITIONS), ["policy_1Hz", "replay_1Hz"])
print(f"housing amplitudes {MOTION_AMPLITUDES} (deg and mm) x {MOTION} x {MOTION_SEEDS} seeds")
for cell in sweep.cells(MOTION, MOTION_AMPLITUDES, MOTION_SEEDS):  # every cell checked before the first trial
    bulb.check_motion_arguments(*cell, **limits)
motion_table = sweep.run_sweep(bulb.run_motion_trial, MOTION, MOTION_AMPLITUDES, MOTION_SEEDS,
                               csv_path=figures_dir() / "bulb_success_vs_motion.csv", desc="moving housing", **limits)
replay_static = sweep.run_sweep(bulb.run_motion_trial, ["replay_0.5Hz"], [0.0], MOTION_SEEDS,
                                desc="replay, static housing", **limits)
policy_static = [r for r in table if r["method"] == "ergodic"][:MOTION_SEEDS]
motion_rows = list(motion_table)
for condition in MOTION:  # the static trials at amplitude 0 of every bandwidth of their insertion
    static = policy_static if bulb.MOTION_CONDITIONS[condition][0] == "policy" else replay_static
    motion_rows += [dict(r, condition=condition, amplitude_deg=0.0) for r in static]
motion_summary = report.summarize(motion_rows)
for row in motion_summary:
    cell = [r for r in motion_rows if r["condition"] == row["condition"] and r["amplitude_deg"] == row["amplitude_deg"]]
    kinds = Counter(str(r["failure"]).split(":")[0] for r in cell if not r["success"])
    row["failures"] = ", ".join(f"{kind} {count}" for kind, count in kinds.most_common()) or "none"
display(Markdown(report.markdown_table(motion_summary, {
    "condition": "condition", "amplitude_deg": ("amplitude [deg, mm]", "g"), "n": "trials", "successes": "locked",
    "success_rate": ("rate", ".2f"), "ci_low": ("95 % low", ".2f"), "ci_high": ("95 % high", ".2f"),
    "force_median_N": ("median p99 force [N]", ".1f"), "failures": "why not locked"})))
for row in motion_summary:
    numbers.record(f"motion.{row['condition']}[{row['amplitude_deg']:g}].locked_rate", row["success_rate"],
                   tol=1.0 / row["n"], quiet=True)
print(f"a detection is confirmed by an advance of {1e3 * defaults.verify_advance:g} mm within "
      f"{defaults.verify_time:g} s; false detections (search resumed): "
      f"{sum(r.get('false_detections') or 0 for r in motion_table)} in {len(motion_table)} trials")
MOTION_LABELS = {"policy_0.5Hz": "invariant policy + AIC, 0.5 Hz", "policy_1Hz": "invariant policy + AIC, 1 Hz",
                 "replay_0.5Hz": "replay + AIC, 0.5 Hz", "replay_1Hz": "replay + AIC, 1 Hz"}
plots.bulb_success_vs_motion(motion_summary, labels=MOTION_LABELS, save="bulb_success_vs_motion");

# %% [markdown]
# **Why trials fail when the housing moves.** The detection reads the bulb's advance along the axis of the
# casing as it was located, before the hand moved it. A housing moving away along its axis carries the pressed
# bulb with it, which reads as the pins' drop, and the same motion then passes the confirmation (an advance
# shortly after the detection). The insertion then starts with the pins on the rim, and neither insertion locks
# from there: the replay ends with the pins turned on the rim by about the taught angle, the invariant policy
# turned the other way and further (the final angles are printed; why the policy turns that way is not
# established here). The cell counts the failures that end with a detection and the pins above the groove (a
# depth below zero), and checks the goal of 90 % at 6 degrees and 6 mm. The force does not tell the two apart
# either: a housing moving away faster than the pressed bulb follows releases the rest's contact, as the pins'
# drop does.

# %%
moving_failed = [r for r in motion_table if not r["success"]]
on_rim = [r for r in moving_failed if r.get("found") and r.get("final_depth_mm") is not None
          and r["final_depth_mm"] < 0.0]
print(f"{len(moving_failed)} of {len(motion_table)} trials with the housing moving not locked; {len(on_rim)} of them "
      f"detected the slots and ended with the pins above the groove (on the rim)")
for condition in MOTION:
    cell = [r for r in on_rim if r["condition"] == condition]
    angles = [r["final_angle_deg"] for r in cell if r.get("final_angle_deg") is not None]
    if angles:
        print(f"  {condition}: {len(cell)} on the rim, final angle {min(angles):.0f} to {max(angles):.0f} deg "
              f"(the lock is at {np.degrees(casing.lock_angle):.0f} deg)")
if not fast_mode():
    numbers.claim("with the housing moving, most failures are detections with the pins left on the rim",
                  len(on_rim) > 0.5 * len(moving_failed))
    numbers.claim("neither insertion reaches the goal of 90 % locked with the housing moved by 6 degrees and 6 mm",
                  all(row["success_rate"] < 0.9 for row in motion_summary if row["amplitude_deg"] == 6.0))

# %% [markdown]
# ## 5. Speed
#
# The real-time factor of the single trial above (simulated time over the wall time of the episode loop, and
# per control period without the preemptions of a shared machine); `python -m pitrepro bench bulb` (and `bench
# experiments`, as `experiments.bulb_rtf` and `experiments.registration_s`) measures the
# whole trial (world, capture, registration, search, insertion).

# %%
print(f"single trial: {s['real_time_factor']:.1f} x real time over the loop, "
      f"{s['real_time_factor_median']:.1f} x per period (median); registration {s['registration_s']:.2f} s")
if live_kernel():
    print("live kernel: the Meshcat scene above also runs live at", scene.url)
