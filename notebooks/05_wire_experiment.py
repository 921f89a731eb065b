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
# # 05 — The ring on the wire (Sec. V, Figs. 5 left and 6)
#
# The paper's first experiment puts everything of Secs. II–III together on a robot: a sliding bearing (the
# *ring*) carried by the arm is threaded along a bent rod clamped at one end, then screwed onto a thread at the
# rod's free end, while an operator may move the rod by hand. The claim is that a policy written in the
# object's own frame (the invariances $\nu(s)$, $\omega(s)$ of Sec. II) and executed with the adaptive impedance
# controller (Sec. III) finishes the task even when the rod moves, where a replay of the demonstrated
# trajectory does not.
#
# Here the robot is the simulated Franka Research 3 (PyBullet, 1 kHz torque control), and this notebook goes
# through the experiment in that order:
#
# 1. the mockup (Fig. 5 left): the FR3, the clamped rod, the ring and the thread;
# 2. the demonstration and its invariances;
# 3. the paper's conditions, one run each, and Fig. 6;
# 4. a Meshcat animation of the invariant policy under operator motion;
# 5. Monte Carlo: success rate and contact force against the operator's amplitude;
# 6. the ring as a sliding bearing (a bushing of 15 mm and 0.125 mm of play, which can jam): the paper's
#    protocol with it, and a map of where it jams.
#
# The library does the work: `pitrepro.experiments.wire` (the scenario: world, conditions, success),
# `pitrepro.experiments.disturbances` (the operator), `pitrepro.experiments.sweep` (seeded trials over a
# process pool), `pitrepro.sim.render` and `pitrepro.plots.wire` (pictures and figures). The sweep of section 5
# runs `SEEDS` seeds per cell in full mode (50 trials per cell) and 1 under `PITREPRO_FAST=1`; its wall
# time is printed with it (the target is 6 minutes); every number quoted below is printed by a cell and
# recorded (`numbers.record`), every statement that can be checked is (`numbers.claim`).

# %%
import numpy as np
from IPython.display import Markdown, display

from pitrepro import report
from pitrepro.build import numbers
from pitrepro.build.notebooks import print_run_times
from pitrepro.config import fast_mode, figures_dir, live_kernel, pick
from pitrepro.experiments import sweep, wire
from pitrepro.experiments.disturbances import OperatorMotion
from pitrepro.plots import wire as plots
from pitrepro.plots.representation import plot_invariances
from pitrepro.representation import InvariantPolicy, encode
from pitrepro.sim import fr3
from pitrepro.sim.render import render
from pitrepro.sim.thread import FLANK_DEPTH
from pitrepro.sim.world import SimulationDiverged

print("fast mode:", fast_mode())
print_run_times("05_wire_experiment")
numbers.start("05_wire_experiment")

# %% [markdown]
# ## 1. The mockup (Fig. 5 left)
#
# The rod has the shape of the demo rod of the earlier notebooks (0.15 m straight, then a 0.2 m arc of radius
# 0.15 m), clamped at its start, here running forward from the robot and bending down (`wire.wire_rod`); any
# `pitrepro.wire.Wire` can replace it (`WireScenario(wire=...)`), and the demonstration is then taught on that
# shape. Its free end carries a right-handed thread of **pitch 10 mm and half a turn (5 mm)**, whose first
# millimetre is a chamfer (`wire.LEAD_IN`, printed below): the ring slides over it freely and is caught at the
# first full flank, where pushing on without turning meets the helix (`pitrepro.sim.thread`,
# `ThreadSpec.chamfer`), if it arrives there within the catch window (`wire.CAPTURE_WINDOW` past the flank) with
# its axis within `wire.CAPTURE_ANGLE` of the thread's. A ring that reaches the flank too tilted to be caught is
# stopped there, as by the end stop, until it is aligned and caught (`ThreadSpec.flank_stop`). The flank stop
# is a force on the ring's centre that acts only within `thread.FLANK_DEPTH` past the flank and near the axis:
# a ring deeper than that or farther off the axis is not stopped, and a ring pressed past the catch window
# against it is not caught even when it aligns (the module docstring of `pitrepro.sim.thread` lists these
# limits). The ring starts threaded at the clamp.
#
# **The thread's forces are contact forces too.** The helix, the end stop and the flank stop act on the ring as
# external forces (`applyExternalForce`), not through PyBullet's contact points. The contact force reported below,
# and the protective stop built on it, is every force of the rod on the ring: PyBullet's contact points plus the
# thread's law (and the bushing's, § 6). Each run also reports the thread's peak axial force of its own
# (`thread_force_peak_N`, sampled with the ring's measurements).
#
# **Why half a turn, and why this grasp.** A screw thread would ask for 2–3 turns over 10–15 mm. The ring is screwed by
# turning it about its own axis, and on the FR3 only joint 7 turns the hand about an axis without swinging the
# arm; joint 7 spans less than one turn (printed below), so no single grasp screws a held ring several turns.
# With the ring's axis across the hand (the ring of notebook 03), a turn about the rod makes the whole hand
# circle the rod, and in our trials of that grasp joint 6 reached its limit before half a turn. So the ring is held on
# a **bracket beside the fingers with its axis parallel to joint 7** (`pitrepro.sim.tools.bracket_ring`, 50 mm
# off the hand's axis, so the rod passes beside the fingers rather than through the hand; arm collisions are
# off in the simulator), and the thread is the half turn that joint 7 can give from the start posture, with the
# margin to its limits measured in section 3. The hand then points along the rod, which the demo rod's
# placement of notebooks 01–03 (across the robot) does not allow at its end; hence the rod's
# placement here. In PyBullet the rod is a *driven* body: an operator's motion moves it
# through a constraint, so the contacts see a rod with a velocity rather than a teleported one.
#
# The picture is PyBullet's own offscreen renderer (`getCameraImage`, tiny renderer), framed on the task.

# %%
world, rod = wire.build_world(wire.WireScenario())
try:
    overview = render(world, yaw=135.0, pitch=-25.0, width=640, height=480, robot_links="all")
    closeup = render(world, yaw=-160.0, pitch=-25.0, width=640, height=480)
    placed = rod.current_wire()
    names = {"FR3 carrying the ring": [world.robot_id], "rod": list(rod.ids)}
    marks = {"clamp": placed.frame(0.0)[0],
             "thread": placed.frame(placed.length - 0.5 * wire.THREAD_PITCH * wire.THREAD_TURNS)[0]}
    shape = ", ".join(f"{type(seg).__name__} {seg.length:g} m" + (f" of radius {seg.radius:g} m"
                                                                    if hasattr(seg, "radius") else "")
                      for seg in placed.segments)
    print(f"rod: {shape}; {placed.length:.3f} m long, radius {rod.radius * 1e3:g} mm")
    print(f"control period: {world.robot.dt * 1e3:g} ms ({1 / world.robot.dt:g} Hz torque control)")
    print(f"grasp: ring axis along the hand's z axis, {1e3 * wire.ring_tool().meta['offset']:g} mm beside it")
    print(f"thread: {wire.THREAD_TURNS} turns of pitch {wire.THREAD_PITCH * 1e3:g} mm = "
          f"{wire.THREAD_TURNS * wire.THREAD_PITCH * 1e3:g} mm at the free end; chamfer (LEAD_IN) "
          f"{1e3 * wire.LEAD_IN:g} mm, catch window (CAPTURE_WINDOW) {1e3 * wire.CAPTURE_WINDOW:g} mm past the "
          f"flank within {np.degrees(wire.CAPTURE_ANGLE):.1f} deg (CAPTURE_ANGLE), flank stop within "
          f"{1e3 * FLANK_DEPTH:g} mm (FLANK_DEPTH); the demonstrator's push-in (PUSH_IN) {1e3 * wire.PUSH_IN:g} mm")
    span7 = fr3.JOINT_LIMITS_UPPER[6] - fr3.JOINT_LIMITS_LOWER[6]
    print(f"joint 7 spans {span7:.2f} rad = {span7 / (2 * np.pi):.2f} turn")
    numbers.claim("joint 7 spans less than one turn", span7 < 2 * np.pi)
    print(f"rod pixels: overview {overview.pixels_of(rod.ids)}, close-up {closeup.pixels_of(rod.ids)}")
    numbers.record("rod.length_m", placed.length, tol=1e-9, quiet=True)
    numbers.claim("the rod is in view in both pictures", min(overview.pixels_of(rod.ids),
                                                             closeup.pixels_of(rod.ids)) > 100)
finally:
    world.close()
plots.fig5_left_wire_mockup([overview, closeup], titles=["the FR3 and the rod", "ring, rod and thread"],
                            labels=[names, names],
                            points=[{"ring, at the clamp": marks["clamp"], "thread": marks["thread"]}] * 2,
                            save="fig5_left_wire_mockup");

# %% [markdown]
# ## 2. The demonstration and its invariances
#
# The kinesthetic demonstration is simulated (`pitrepro.data.ring_on_wire_demo`): the ring slides along the rod,
# the slide's last `wire.PUSH_IN` pressing it onto the thread over its chamfer, so that the slide ends at the
# first flank (`LEAD_IN` into the thread, i.e. the thread's length minus `LEAD_IN` before the rod's end); it
# pauses there (`wire.PAUSE`), is screwed the half turn, whose advance of the thread's length carries the ring
# `PUSH_IN` past the end stop (that part tightens it against the stop), and is held, with sensor noise on the
# recorded poses (all printed below). It is encoded once as an invariant policy; every condition below uses this
# one demonstration.
#
# The invariances must not invent motion the demonstration does not have: at the end of the policy, $\hat\nu$
# and $\hat\omega$ should be zero within the demonstration's own noise, and the screw the policy turns should be
# the demonstrated one.

# %%
demo = wire.demonstration(seed=wire.TrialSettings().demo_seed)
policy = InvariantPolicy.fit(demo.positions, demo.quaternions, demo.dt)
inv = encode(demo.positions, demo.quaternions, demo.dt)
plot_invariances(demo.t, inv, policy, save="wire_demonstration_invariances");

# %%
nu_end, omega_end = policy.evaluate(policy.length)
rest = demo.t[1:] >= demo.t[-1] - 0.25  # the last quarter second: the ring is held still
noise_nu, noise_omega = float(np.std(inv.nu[rest])), float(np.std(inv.omega[rest], axis=0).max())
screw_turns = wire.THREAD_TURNS
print(f"demonstration: {demo.t[-1]:.2f} s, {len(demo.t)} samples: slide {wire.SLIDE_DURATION:g} s ending "
      f"{1e3 * (wire.THREAD_TURNS * wire.THREAD_PITCH - wire.PUSH_IN):g} mm before the rod's end (at the flank), "
      f"pause {wire.PAUSE:g} s, screw {screw_turns} turns at {1e3 * wire.THREAD_PITCH:g} mm pitch = "
      f"{360 * screw_turns:.0f} deg in {wire.SCREW_DURATION:g} s, ending {1e3 * wire.PUSH_IN:g} mm past the end stop")
numbers.claim("the demonstrated slide ends at the thread's first flank", wire.PUSH_IN == wire.LEAD_IN)
print(f"policy at its end: |nu| = {1e3 * abs(nu_end):.2f} mm/s against the noise of the resting samples "
      f"{1e3 * noise_nu:.2f} mm/s; |omega| = {np.linalg.norm(omega_end):.3f} rad/s against {noise_omega:.3f} rad/s"
      f" -> {'within' if abs(nu_end) <= noise_nu and np.linalg.norm(omega_end) <= noise_omega else 'outside'}"
      " the noise")
numbers.record("policy.end_nu_mm_s", 1e3 * abs(nu_end), tol=0.05, rel=0.2, quiet=True)
numbers.record("policy.end_omega_rad_s", float(np.linalg.norm(omega_end)), tol=0.01, rel=0.2, quiet=True)

# %% [markdown]
# ## 3. The conditions and Fig. 6
#
# All with the same demonstration, and every rod placed with a small seeded error between teaching and
# execution (a few mm and degrees, `wire.TrialSettings`, printed below), as in the paper:
#
# | | condition | command | stiffness | rod | the paper |
# |---|---|---|---|---|---|
# | (a) | `replay` | demonstrated world poses | constant, stiff | static | "got stuck in the curved part" |
# | (b) | `replay_aic` | demonstrated world poses, with their own ν, ω | AIC (Eqs. 31–33) | static | succeeds |
# | (c) | `replay_aic_moving` | as (b) | AIC | moved by the operator | fails "if we randomly moved the other end of the rod extensively" |
# | (d) | `policy_aic_moving` | invariant policy, incremental updates (Sec. II-B) | AIC | moved by the operator | succeeds, "contact forces didn't increase substantially" |
# | (e) | `policy_aic_displaced` | as (d) | AIC | displaced by an unknown rotation, static | (pose invariance) |
#
# The operator is `OperatorMotion`: a seeded, band-limited random rotation of the rod about its clamp, with
# a peak angle (the *amplitude*), a bandwidth and a speed cap of a hand (printed below), starting from rest.
# **Success is defined once, in the library** (`wire.judge`): the ring is seated on the thread before `t_max`,
# with no protective stop (contact force above a limit), the joints inside the FR3's position limits and no
# torque at its limit. A run ends (`wire.stop_rule`) at a protective stop; when the ring is stuck (off the thread,
# less than 1 mm gained along the rod in 3 s: wedged, or pressing where the thread does not catch it, a failure
# reason of its own); or a short hold after the command source has ended, when the ring is judged (the screw may
# still tighten it after it first counts as seated, so a run is not cut there); `t_max` is the demonstration's
# duration plus 2 s (all printed below).
#
# **How the executor of (d) differs from Sec. II-B, and why.** On a moving rod the phase measured by projection
# (Eq. 23) is not the ring's progress along the rod: where the rod is bent, the operator's rotation about the
# clamp slides the rod through the ring along its own tangent, and the ring's pose cannot tell that from the
# ring's own motion: the measured phase drifts ahead of the ring or behind it, and the screw's half turn is then
# not turned where the thread is. The cell after the single runs below compares, on two seeds, the executor
# described here with the plain one (the printed sum, no guard) and with equal weights in its least squares,
# and prints where the ring was when the plain executor's phase reached the demonstration's rest. Three
# changes, in `pitrepro.execution` (all off by default; `wire.executor_params` switches them on):
#
# 1. **A guard at the demonstration's rest.** The demonstrator paused where the ring met the thread, before
#    screwing; a pause has no length in phase, so it shows in the policy as a dip of the phase rate
#    (`execution.rest_phases`). There the executor holds the phase and presses on along x at the floor rate
#    until the ring is stalled at the full press (caught by the thread's first flank), then screws from there:
#    the contact the demonstration paused at re-synchronises the phase with the rod. A ring that arrives early
#    (the phase behind) stalls there too; the lag compensation (Eq. 25) brings the phase up to the guard.
# 2. **The phase by least squares on the policy's own direction** (`projection="path"`): the measured increment
#    in (translation, γ·rotation) is projected on the policy's direction there, `(ν̂ a, γ ω̂)/ṡ`, the
#    translation weighted a tenth of the rotation (`translation_weight`). For a motion along the path this is
#    the printed sum (where ‖ω̂‖ is at least the executor's `rotation_reference`); where the policy mostly turns (the screw), the axial motion, which a moving rod carries
#    through the thread, hardly counts. Why the weight: a rod turned about its clamp moves the ring by its lever
#    arm (the thread's distance from the clamp, printed below) per radian, and turns it by that radian, which the
#    phase counts as only γ (printed below) per radian. **The weight 0.1 was chosen by hand**, by trying a few
#    values on seeds 0–7 of (d) at 12°; those seeds are part of the sweep of section 5, so its (d) cells are not
#    held out on them (the sweep also prints (d) on the seeds from 8 on alone, in full mode). The comparison
#    below uses seeds 8 and 9, outside them.
# 3. **At the end** the executor presses on along x until the ring is stalled (seated against the end stop)
#    before it reports done (`end_push`), as before.

# %%
AMPLITUDE = 12.0  # deg: the operator's peak angle in (c) and (d), the static displacement in (e)
SEED = 0
settings = wire.TrialSettings()
defaults = wire.WireScenario()
print(f"placement error: {settings.placement_deg:g} deg about a seeded axis, {settings.placement_mm:g} mm shift; "
      f"operator: bandwidth {settings.bandwidth:g} Hz, speed cap {settings.speed_cap_deg:g} deg/s; "
      f"protective stop above {defaults.force_limit:g} N")
print(f"stop rule: stuck when less than {1e3 * defaults.stall_distance:g} mm along the rod in "
      f"{defaults.stall_time:g} s off the thread; judged {defaults.hold:g} s after the command ended "
      f"(unseated: {defaults.linger:g} s); t_max = demonstration ({demo.t[-1]:.1f} s) + {settings.extra_time:g} s")
guards = wire.executor_params(policy).guards
home_rod = wire.wire_rod()
lever = np.linalg.norm(home_rod.frame(home_rod.length - wire.THREAD_TURNS * wire.THREAD_PITCH)[0]
                       - home_rod.frame(0.0)[0])
print(f"phase weight of rotation gamma = {1e3 * policy.gamma:g} mm/rad; the thread's distance from the clamp "
      f"{1e3 * lever:.0f} mm; executor: projection {wire.EXECUTOR.projection!r}, translation weight "
      f"{wire.EXECUTOR.translation_weight:g}")
print(f"guard of the executor (the demonstration's rest): phase {1e3 * guards[0]:.1f} mm of "
      f"{1e3 * policy.length:.1f} mm")
numbers.claim("the policy has one rest (the pause before the screw) and so one guard", len(guards) == 1)
motion = OperatorMotion(AMPLITUDE, bandwidth=settings.bandwidth, speed_cap_deg=settings.speed_cap_deg,
                        rng=np.random.default_rng([SEED, 11]))
t_grid = np.linspace(0.0, 15.0, 15001)
peak = np.degrees(np.linalg.norm(motion.rotation_vector(t_grid), axis=1).max())
speed = np.degrees(np.linalg.norm(motion.angular_velocity(t_grid), axis=1).max())
print(f"operator motion of seed {SEED}: peak {peak:.2f} deg, peak speed {speed:.1f} deg/s over 15 s")
numbers.record("operator.seed0.peak_deg_15s", peak, tol=1e-6, quiet=True)
numbers.record("operator.seed0.peak_speed_deg_s", speed, tol=1e-6, quiet=True)
numbers.claim("the operator's motion stays within its amplitude and its speed cap",
              peak <= AMPLITUDE + 1e-6 and speed <= settings.speed_cap_deg + 1e-6)

# %% [markdown]
# Run (d) also records a Meshcat animation (section 4), so it gets the scene's `capture` as `on_frame`.

# %%
from pitrepro.progress import bar  # noqa: E402
from pitrepro.viz import Scene  # noqa: E402

scene = Scene(fps=25, start_server=live_kernel())  # a live server only in a live kernel
if live_kernel():
    display(scene.live_link())
RUNS = (("replay", 0.0, {}), ("replay_aic", 0.0, {}), ("replay_aic_moving", AMPLITUDE, {}),
        ("policy_aic_moving", AMPLITUDE, {"on_frame": scene.capture}), ("policy_aic_displaced", AMPLITUDE, {}))
runs = {name: wire.run_condition(name, amplitude, SEED, **extra)
        for name, amplitude, extra in bar(RUNS, desc="single runs", unit="run")}
LETTERS = dict(zip(wire.CONDITIONS, "abcde"))
single = [{"condition": f"({LETTERS[name]}) {name}", **run.summary()} for name, run in runs.items()]
display(Markdown(report.markdown_table(single, {
    "condition": "condition", "success": "success", "failure": "why not", "time_to_seat_s": ("seated at [s]", ".2f"),
    "contact_force_peak_N": ("peak force [N]", ".1f"), "contact_force_p99_N": ("p99 force [N]", ".1f"),
    "thread_force_peak_N": ("thread peak |F| [N]", ".1f"),
    "sensor_fx_peak_N": ("peak |F_x| [N]", ".1f"), "screw_turns": ("screw [turns]", ".3f"),
    "real_time_factor": ("× real time", ".1f")})))

# %% [markdown]
# **The executor's changes, compared.** Run (d) at the same amplitude on two seeds outside the seeds the weight was
# chosen on, with three executors: the wire executor (the three changes above), the plain one (the printed sum,
# no guard; the end push kept) and the wire executor with equal weights (`translation_weight=1`). For the plain
# executor, the ring's distance short of the first flank when its measured phase reached the demonstration's rest
# (the guard's phase): positive when the phase ran ahead of the ring, negative when behind. The screw error is
# the executed turn about the rod minus the demonstrated half turn.

# %%
import dataclasses  # noqa: E402

from pitrepro.control import AICParameters  # noqa: E402

COMPARE_SEEDS = (8, 9)  # outside seeds 0-7, on which translation_weight was chosen
VARIANTS = {"wire executor": wire.executor_params(policy),
            "plain sum, no guard": dataclasses.replace(wire.EXECUTOR, projection="sum", translation_weight=1.0),
            "equal weights": wire.executor_params(policy, dataclasses.replace(wire.EXECUTOR, translation_weight=1.0))}
flank = home_rod.length - (wire.THREAD_TURNS * wire.THREAD_PITCH - wire.LEAD_IN)  # arc length of the first flank
compared = []
for seed in COMPARE_SEEDS:
    scenario = wire.trial_scenario("policy_aic_moving", AMPLITUDE, seed)
    for name, executor in VARIANTS.items():
        run = wire.run_policy_on_rod(policy, scenario, AICParameters(), executor=executor, seed=seed)
        row = {"seed": seed, "executor": name, **run.summary()}
        reached = np.flatnonzero(run.phase >= guards[0])
        row["ahead_mm"] = (1e3 * (flank - np.interp(run.t[reached[0]], run.measurements["t"],
                                                    run.measurements["arc_length"]))
                           if name.startswith("plain") and reached.size else None)
        compared.append(row)
        numbers.record(f"compare.seed{seed}.{name}.success", bool(row["success"]), quiet=True)
        numbers.record(f"compare.seed{seed}.{name}.screw_error_deg", row["screw_error_deg"], tol=2.0, quiet=True)
display(Markdown(report.markdown_table(compared, {
    "seed": "seed", "executor": "executor", "success": "success", "failure": "why not",
    "screw_error_deg": ("screw error [deg]", "+.1f"), "contact_force_p99_N": ("p99 force [N]", ".1f"),
    "ahead_mm": ("phase ahead at the rest [mm]", "+.1f")})))
by = {(row["seed"], row["executor"]): row for row in compared}
numbers.claim("the wire executor seats the ring on both seeds",
              all(by[(k, "wire executor")]["success"] for k in COMPARE_SEEDS))
numbers.claim("the plain executor fails on both seeds, its screw over-turned by more than the 10 deg goal",
              all(not by[(k, "plain sum, no guard")]["success"]
                  and by[(k, "plain sum, no guard")]["screw_error_deg"] > 10.0 for k in COMPARE_SEEDS))
numbers.claim("with equal weights the screw over-turns by more than 10 deg on both seeds, and by more than with "
              "the weight 0.1", all(by[(k, "equal weights")]["screw_error_deg"] > max(
                  10.0, by[(k, "wire executor")]["screw_error_deg"]) for k in COMPARE_SEEDS))
aheads = [by[(k, "plain sum, no guard")]["ahead_mm"] for k in COMPARE_SEEDS]
numbers.claim("the plain executor's phase ran ahead of the ring on one seed and behind it on the other",
              None not in aheads and min(aheads) < 0.0 < max(aheads))

# %% [markdown]
# Fig. 6 shows three of these runs as the paper does: the replay (a), the replay with the AIC (b), and the
# invariant policy with the AIC while the operator moves the rod (d). Rows: the measured TCP position against
# time (relative to the start), the wrist sensor's force and its torque, both in the ring's own frame ($x$
# along the rod: the axial force of screwing shows there). A dotted line marks the end of the command.

# %%
plots.fig6_wire_experiment({"(a) replay, constant stiffness": runs["replay"],
                            "(b) replay with the AIC": runs["replay_aic"],
                            f"(d) policy + AIC, operator {AMPLITUDE:g}°": runs["policy_aic_moving"]},
                           save="fig6_wire_experiment");

# %% [markdown]
# The paper's verdicts against these single runs (one seed; the Monte Carlo of section 5 gives the rates). A
# replay commands the demonstrated *world* poses; with the rod placed a few mm and degrees off between teaching
# and execution, the thread's catch window (`wire.CAPTURE_WINDOW` past its first flank) is not where the replay
# goes, and a ring that does not reach it is not caught (a failure says how far short of the rod's end the ring
# stopped). The invariant policy composes its motion on the measured pose, waits at the guard for the thread's flank and presses on at its
# end (`wire.executor_params`). The screw is judged by the ring's executed turn about the rod against the
# demonstrated half turn, within 10° on a static rod. On a moving rod the turn is counted relative to the rod,
# and the rod's own rotation about its axis is, to the ring's pose, the same as the screw's: there the executed
# turn can exceed the demonstrated one (the end stop takes the excess as tightening), and the sweep of section 5
# prints its range.

# %%
PAPER = {"replay": False, "replay_aic": True, "replay_aic_moving": False, "policy_aic_moving": True,
         "policy_aic_displaced": True}
for name, run in runs.items():
    ok = bool(run.outcome["success"])
    print(f"({LETTERS[name]}) {name:22s} paper: {'succeeds' if PAPER[name] else 'fails':8s} "
          f"simulation: {'succeeds' if ok else 'fails: ' + str(run.outcome['failure'])}"
          f"{'' if ok == PAPER[name] else '   <- differs from the paper'}")
for name, run in runs.items():
    o = run.outcome
    verdict = ("goal within 10 deg: " + ("met" if abs(o["screw_error_deg"]) <= 10 else "not met")
               if o["success"] else "not seated: the ring turned without being on the thread")
    print(f"({LETTERS[name]}) turned {o['turns_executed']:.3f} turns about the rod against the demonstrated "
          f"{screw_turns} ({o['screw_error_deg']:+.1f} deg), {o['screw_turns']:.3f} turns along the thread; {verdict}")
STATIC = ("replay", "replay_aic", "policy_aic_displaced")  # the rod does not move in these runs
seated_errors = [abs(runs[name].outcome["screw_error_deg"]) for name in STATIC if runs[name].outcome["success"]]
if seated_errors:
    numbers.claim("every seated run on a static rod turned within 10 deg of the demonstrated screw",
                  max(seated_errors) <= 10.0)
q7 = np.concatenate([run.q[:, 6] for run in runs.values()])
margin = min(q7.min() - fr3.JOINT_LIMITS_LOWER[6], fr3.JOINT_LIMITS_UPPER[6] - q7.max())
print(f"joint 7 over the five runs: {q7.min():.2f} to {q7.max():.2f} rad, smallest margin to its limits "
      f"{margin:.2f} rad ({np.degrees(margin):.0f} deg)")
numbers.claim("joint 7 stays inside its limits in every run", margin > 0)
for name, run in runs.items():
    summary_row = run.summary()
    numbers.record(f"single.{name}.success", bool(summary_row["success"]), quiet=True)
    numbers.record(f"single.{name}.contact_force_p99_N", summary_row["contact_force_p99_N"], tol=0.5, rel=0.1,
                   quiet=True)
    numbers.record(f"single.{name}.screw_turns", summary_row["screw_turns"], tol=0.05, quiet=True)

# %% [markdown]
# The paper's replays were executed on the rod where they were taught. The same two replays on the rod exactly at
# its taught pose (no placement error, static):

# %%
at_home = {"replay": wire.run_replay_on_rod(demo, wire.WireScenario(t_max=float(demo.t[-1]) + 4.0)),
           "replay_aic": wire.run_replay_on_rod(demo, wire.WireScenario(t_max=float(demo.t[-1]) + 4.0),
                                                AICParameters(), invariances=True)}
for name, run in at_home.items():
    o = run.summary()
    print(f"({LETTERS[name]}) {name:10s} on the taught rod: "
          f"{'seated at %.2f s' % o['time_to_seat_s'] if o['success'] else 'fails: ' + str(o['failure'])}, "
          f"p99 contact force {o['contact_force_p99_N']:.1f} N, turn {o['screw_error_deg']:+.1f} deg")
    numbers.record(f"taught_rod.{name}.success", bool(o["success"]), quiet=True)

# %% [markdown]
# ## 4. Meshcat animation of run (d)
#
# The scene mirrors every PyBullet body (the FR3 meshes, the ring, the rod and its thread) and plays the
# recorded run (d). It is embedded as static HTML, so it plays in the saved notebook without a Meshcat server.

# %%
scene.publish_animation(repetitions=2)
print(f"{scene.n_frames} frames recorded")
scene.show(height=480)

# %% [markdown]
# ## 5. Monte Carlo: success rate against the operator's amplitude
#
# Each cell (condition, amplitude) runs the same seeds: seed $k$ gives the same placement error and the same
# random shape of the operator's motion in every cell (scaled to the cell's amplitude, and slowed down where the
# speed cap requires it), so the conditions are compared on the same rods. Condition (b) at amplitude 0 is the
# static rod; at an amplitude above 0 it is (c). The trials are mapped over a process pool with one worker per
# core (`sweep.run_sweep`; a `dask.distributed` `Client.get_executor()` works the same and gives the same table),
# and the table is written as CSV beside the figure. A 95 % Wilson interval bounds each success rate. A trial
# whose simulation diverges (a joint far faster than its velocity limit) counts as a failure, with the reason in
# the table.

# %%
SWEEP_CONDITIONS = ["replay", "replay_aic_moving", "policy_aic_moving"]
AMPLITUDES = pick([0.0, 3.0, 6.0, 9.0, 12.0, 15.0], [0.0, 12.0])
SEEDS = pick(50, 1)  # 50 trials per cell
csv_path = figures_dir() / "wire_success_vs_disturbance.csv"
import time  # noqa: E402

started = time.perf_counter()
table = sweep.run_sweep(wire.run_trial, SWEEP_CONDITIONS, AMPLITUDES, SEEDS, csv_path=csv_path,
                        desc="wire trials", record_errors=(SimulationDiverged,))
sweep_wall = time.perf_counter() - started
timed = [row for row in table if row.get("duration_s") is not None]  # rows recorded as errors have no duration
simulated = sum(row["duration_s"] for row in timed)
print(f"sweep: {sweep_wall:.0f} s of wall time on {sweep.default_workers()} workers for {simulated:.0f} s simulated"
      f" ({simulated / max(sweep_wall, 1e-9):.1f} x real time in all; the {len(table) - len(timed)} trials "
      f"recorded as errors have no duration and are left out of the simulated time)")
diverged = [row for row in table if wire.failure_kind(row["failure"]) == "diverged"]
summary = report.summarize(table)
print(f"{len(table)} trials ({len(SWEEP_CONDITIONS)} conditions x {len(AMPLITUDES)} amplitudes x {SEEDS} seeds)"
      f" written to {csv_path.name}; {len(diverged)} diverged (counted as failures)")
numbers.claim("the CSV beside the figure holds the whole table", report.read_csv(csv_path) == report.read_csv(
    report.write_csv(table, csv_path.with_suffix(".check.csv"))) and len(report.read_csv(csv_path)) == len(table))
csv_path.with_suffix(".check.csv").unlink()
# Reproducible here, but another machine may flip a trial (its numpy rounds differently in the last bits): a rate
# to within one trial
for row in summary:
    key = f"sweep.{row['condition']}[{row['amplitude_deg']:g}]"
    numbers.record(f"{key}.success_rate", row["success_rate"], tol=1.0 / row["n"], quiet=True)
    if row["force_median_N"] is not None:
        numbers.record(f"{key}.force_p99_median_N", row["force_median_N"], tol=0.5, rel=0.1, quiet=True)

# %%
from collections import Counter  # noqa: E402

for row in summary:  # why the runs of each cell failed (wire.failure_kind)
    kinds = Counter(wire.failure_kind(r["failure"]) for r in table if r["condition"] == row["condition"]
                    and r["amplitude_deg"] == row["amplitude_deg"] and not r["success"])
    row["failures"] = ", ".join(f"{kind} {count}" for kind, count in kinds.most_common()) or "none"

# %%
LABELS = {"replay": "(a) replay", "replay_aic_moving": "(b)/(c) replay + AIC",
          "policy_aic_moving": "(d) policy + AIC"}
plots.wire_success_vs_disturbance(table, labels=LABELS, save="wire_success_vs_disturbance");

# %%
display(Markdown(report.markdown_table(summary, {
    "condition": "condition", "amplitude_deg": ("amplitude [deg]", ".0f"), "n": "n", "success_rate":
    ("success", ".0%"), "ci_low": ("95 % CI low", ".0%"), "ci_high": ("95 % CI high", ".0%"),
    "force_median_N": ("median p99 force [N]", ".1f"), "force_max_N": ("largest p99 force [N]", ".1f"),
    "failures": "failures"})))

# %% [markdown]
# The goal for the invariant policy (d): a success rate of at least 95 % at every amplitude up to 12°,
# with the p99 contact force at 12° at most twice its static value. The cell below measures both; it reports,
# it does not tune (with `SEEDS` seeds per cell, printed above, the rates are coarse in FAST mode). Seeds 0–7
# were used to choose the executor's translation weight at 12°; the rates of (d) on the other seeds alone are
# printed too (none in FAST mode).

# %%
cells = {(row["condition"], row["amplitude_deg"]): row for row in summary}
d_cells = [cells[("policy_aic_moving", a)] for a in AMPLITUDES if a <= 12.0]
worst = min(d_cells, key=lambda row: row["success_rate"])
print(f"(d) lowest success rate up to 12 deg: {worst['success_rate']:.0%} at {worst['amplitude_deg']:g} deg "
      f"(95 % CI {worst['ci_low']:.0%}-{worst['ci_high']:.0%}, n = {worst['n']})"
      f" -> goal >= 95 %: {'met' if worst['success_rate'] >= 0.95 else 'not met'}")
static, moving = cells[("policy_aic_moving", 0.0)], cells[("policy_aic_moving", 12.0)]
if static["force_median_N"] and moving["force_median_N"]:
    ratio = moving["force_median_N"] / static["force_median_N"]
    print(f"(d) median p99 contact force: {static['force_median_N']:.1f} N static, {moving['force_median_N']:.1f} N"
          f" at 12 deg: ratio {ratio:.2f} -> goal <= 2: {'met' if ratio <= 2.0 else 'not met'}")
turned = [(row["amplitude_deg"], row["screw_error_deg"]) for row in table
          if row["condition"] == "policy_aic_moving" and row["success"]]
for a in AMPLITUDES:
    errors = [e for amplitude, e in turned if amplitude == a]
    if errors:
        print(f"(d) at {a:g} deg: executed turn minus the demonstrated half turn, seated runs: "
              f"{min(errors):+.0f} to {max(errors):+.0f} deg")
for condition in ("replay", "replay_aic_moving"):
    rates = ", ".join(f"{cells[(condition, a)]['success_rate']:.0%}" for a in AMPLITUDES)
    print(f"{LABELS[condition]}: success {rates} at {', '.join(f'{a:g}' for a in AMPLITUDES)} deg")
held_out = [row for row in table if row["condition"] == "policy_aic_moving" and row["seed"] >= 8]
for a in AMPLITUDES:
    cell_rows = [row for row in held_out if row["amplitude_deg"] == a]
    if cell_rows:
        print(f"(d) at {a:g} deg on seeds 8 and up (not used to choose the weight): "
              f"{sum(bool(row['success']) for row in cell_rows)}/{len(cell_rows)} seated")

# %% [markdown]
# ## 6. The ring as a sliding bearing: a bushing that can jam
#
# The ring of sections 1–5 is a polygonal torus of capsules with 1.5 mm of radial clearance on the 10 mm rod: it
# tilts by about 35° before it touches the rod at two points, so nothing can wedge it. The paper's ring is a
# *sliding bearing*. `WireScenario(bushing=BushingSpec())` (or `TrialSettings(bushing=...)`) makes it one: a
# bore of length $L$ with a radial clearance $c$, modelled as a force law on the tool (`pitrepro.sim.bushing`),
# in place of the capsules' contacts, which then no longer touch the rod. The numbers and their sources
# (an ISO 286 H11/c11 loose running fit, a dry polyamide bore on steel) are in `docs/departures.md`, *The bushing*.
#
# **The play.** On a straight rod the bore tilts freely by $\theta_{max} \approx 2c/L$; beyond it, it touches at
# both ends, on opposite sides.
#
# **The bend.** In a bend of radius $R$ the straight bore must hold a piece of arc, which leaves its chord by
# the sagitta $L^2/(8R)$; the bore passes only when $c \ge L^2/(16R)$, and then only while it stays within
# $2\,(c - L^2/16R)/L$ of the chord. With less play, or turned further, it meets the rod at three points.
#
# **Jamming (the drawer rule).** A moment $M$ on the bore in two-point contact makes normal forces
# $N \approx M/L$ at its ends, whose friction $2\mu N$ resists the slide. A push $F$ along the axis at a lateral
# offset $a$ makes $M = aF$, so friction wins, whatever $F$, when $a > L/(2\mu)$ (Whitney's wedging). A stiff
# orientation controller holding the bore $\Delta\theta$ off the rod's tangent makes $M \approx K_o\,\Delta\theta$.
#
# **Stable on the arm.** The law's force is explicit (evaluated at the start of each 1 ms step). A spring $k$ and
# damper $b$ on an effective mass $m$ are kept at $(k\,\Delta t^2 + 2b\,\Delta t)/m \le 1$, a factor of two
# inside the semi-implicit Euler bound. The mass that matters is not the 0.2 kg ring's but what the tool frame
# carries of the arm, the operational-space inertia $\Lambda = (J M^{-1} J^T)^{-1}$ of the robot's own model
# (`bushing.effective_mass`). The rod's own bending ($k = 3EI/\ell^3 \approx 6.9$ kN/m at the free end of a
# 10 mm steel rod 0.35 m long) is not modelled: the driven rod is rigid.

# %%
from pitrepro.sim import bushing as bushing_law  # noqa: E402
from pitrepro.sim.bushing import BushingSpec  # noqa: E402

spec = BushingSpec()
arc_radius = home_rod.segments[1].radius
print(f"bushing: L = {1e3 * spec.length:g} mm, c = {1e3 * spec.clearance:g} mm, mu = {spec.friction:g}, "
      f"k = {spec.stiffness:.3g} N/m, b = {spec.damping:g} N s/m, {spec.stations} contact circles")
print(f"free tilt 2c/L = {np.degrees(spec.free_tilt):.2f} deg; the bend of R = {arc_radius:g} m needs "
      f"c >= L^2/16R = {1e3 * spec.bend_clearance(arc_radius):.3f} mm and holds the bore within "
      f"{np.degrees(2 * (spec.clearance - spec.bend_clearance(arc_radius)) / spec.length):.2f} deg of the chord; "
      f"drawer offset L/(2 mu) = {1e3 * spec.drawer_offset():.0f} mm")
world, rod = wire.build_world(wire.WireScenario(), visual_shapes=False)
try:
    arm_mass, arm_inertia = bushing_law.effective_mass(world.model, world.joint_state()[0])
    ring_mass, ring_inertia = world.tool.mass, world.tool.inertia[1]
finally:
    world.close()
print(f"effective mass at the bore: {arm_mass:.2f} kg, inertia across it {arm_inertia:.3f} kg m^2 (the ring "
      f"alone: {ring_mass:g} kg, {ring_inertia:.1e} kg m^2)")


def _stable(mass, inertia):
    try:
        bushing_law.check(spec, 1e-3, mass, inertia)
        return True
    except ValueError:
        return False


numbers.claim("the bushing's explicit law is stable on the arm's effective mass, not on the ring alone",
              _stable(arm_mass, arm_inertia) and not _stable(ring_mass, ring_inertia))
numbers.record("bushing.effective_mass_kg", arm_mass, rel=0.01, unit="kg")

# %% [markdown]
# **The paper's protocol with the bushing.** One parameter set for every condition. (a) the stiff replay and
# (b) the replay with the AIC on the rod at its *taught* pose (no placement error; on a static rod every seed is
# the same run), (c) the replay with the AIC and (d) the invariant policy with the AIC while the operator moves
# the free end by `AMPLITUDE` degrees. Each run says where it ended along the rod (arc length; the bend is
# 0.15–0.35 m) and why, read from the run (`wire.mechanism`): *wedged* (stalled in two-point contact with the
# bore's normal forces rising and no advance), *left the rod*, a *protective stop* (the force on the bearing,
# the bushing's and the thread's, over 5 ms above the limit), a joint or torque limit, *diverged*.

# %%
taught = wire.TrialSettings(placement_deg=0.0, placement_mm=0.0, bushing=spec)
bushing_runs = {"replay": wire.run_condition("replay", 0.0, SEED, taught),
                "replay_aic": wire.run_condition("replay_aic", 0.0, SEED, taught),
                "replay_aic_moving": wire.run_condition("replay_aic_moving", AMPLITUDE, SEED, taught),
                "policy_aic_moving": wire.run_condition("policy_aic_moving", AMPLITUDE, SEED, taught)}
rows = [{"condition": f"({LETTERS[name]}) {name}", **run.summary()} for name, run in bushing_runs.items()]
display(Markdown(report.markdown_table(rows, {
    "condition": "condition", "success": "success", "mechanism_why": "why", "mechanism_where_m": ("where [m]", ".3f"),
    "mechanism_in_bend": "in the bend", "contact_force_peak_N": ("peak force [N]", ".0f"),
    "sensor_fx_p99_N": ("p99 |F_x| [N]", ".0f"), "misalignment_max_deg": ("largest tilt [deg]", ".1f")})))
for name, run in bushing_runs.items():
    o = run.outcome
    ok = bool(o["success"])
    print(f"({LETTERS[name]}) paper: {'seated' if PAPER[name] else 'fails'}; with the bushing: "
          f"{'seated' if ok else o['mechanism_why'] + ' at %.3f m' % o['mechanism_where_m']}"
          f"{'' if ok == PAPER[name] else '   <- differs from the paper'}")
    numbers.record(f"bushing.{name}.success", ok, quiet=True)
    numbers.record(f"bushing.{name}.where_m", o["mechanism_where_m"], tol=0.02, quiet=True)
a_run = bushing_runs["replay"].outcome
numbers.claim("with the bushing, the stiff replay (a) on the taught rod does not seat: it ends in the bend",
              not a_run["success"] and a_run["mechanism_in_bend"])

# %% [markdown]
# The simulation agrees with the paper on (a): the stiff replay stops in the bend, the force along the ring's
# $x$ rising as it does. It does not reproduce (b) or (d) at this point (the runs print why). In the bend the
# bore is in three-point contact, and the margin $c - L^2/16R$ lets it turn only a quarter of a degree off the
# chord: any moment on it wedges it. A stiff replay makes that moment with $K_o\,\Delta\theta$ of a commanded
# orientation that runs ahead of the lagging ring; with the AIC the rotational stiffness across the motion is
# zero, but its damping floor still resists the turn that the bend imposes ($d_{o,min}\,\omega$ of a few N m), and
# the arm's inertia couples the tangential push into a turn of the hand. The law's stiffness, held down by the
# stability bound on the arm's effective mass, lets the bore tilt by several degrees at a few hundred newtons
# (`docs/departures.md`).
#
# **A jamming map.** The same two replays on the taught rod against the bore's clearance and friction
# coefficient (the model's point framed). On a static rod a run is deterministic, so each cell is one run.

# %%
CLEARANCES_MM = pick([0.1, 0.125, 0.2, 0.3], [0.125])
FRICTIONS = pick([0.1, 0.2, 0.3], [0.1, 0.3])
map_rows = wire.jamming_map([1e-3 * c for c in CLEARANCES_MM], FRICTIONS, seed=SEED)  # on every core
for row in map_rows:
    numbers.record(f"jamming_map.{row['condition']}[c={row['clearance_mm']:g},mu={row['friction']:g}].success",
                   row["success"], quiet=True)
display(Markdown(report.markdown_table(map_rows, {
    "condition": "condition", "clearance_mm": ("c [mm]", "g"), "friction": ("mu", "g"), "success": "seated",
    "mechanism_why": "why", "where_m": ("where [m]", ".3f")})))
plots.jamming_map(map_rows, conditions=("replay", "replay_aic"),
                  labels={"replay": "(a) replay, constant stiffness", "replay_aic": "(b) replay with the AIC"},
                  chosen=(1e3 * spec.clearance, spec.friction), save="wire_jamming_map");
cell = {(row["condition"], row["clearance_mm"], row["friction"]): row for row in map_rows}
numbers.claim("on a bore of the model's clearance with mu = 0.1 both replays seat on the taught rod",
              cell[("replay", round(1e3 * spec.clearance, 6), 0.1)]["success"]
              and cell[("replay_aic", round(1e3 * spec.clearance, 6), 0.1)]["success"])
