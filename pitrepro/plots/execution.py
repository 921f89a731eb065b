"""Experiments and figures of notebook 02 (Sec. II-B): online phase, lag compensation, invariant policy vs replay.

The ``run_*`` functions run the :class:`pitrepro.execution.PolicyExecutor` (or a :class:`~pitrepro.execution.Replay`)
on the teaching plant :class:`pitrepro.plants.RingOnWire` and return plain results; every ``plot_*`` function
returns its matplotlib figure and, given ``save="name"``, writes ``figures/name.png`` through
:func:`pitrepro.plots.save_figure`.
"""

from dataclasses import dataclass

import matplotlib.pyplot as plt
from matplotlib.ticker import MaxNLocator
import numpy as np

from pitrepro.data import demo_wire
from pitrepro.execution import DEFAULT_DELTA, ExecutorParams, PolicyExecutor, Replay, world_arc_length
from pitrepro.plants import DEMO_THREAD, FRICTION, PlantParams, RingOnWire, Sway, Trace, relative_poses, \
    run_closed_loop
from pitrepro.plots import finish_figure
from pitrepro.representation import encode


def demo_plant(friction=False, motion=None, wire=None, **overrides) -> RingOnWire:
    """The plant of the shipped demonstration: its wire (or ``wire``), its thread, optional friction and motion."""
    params = {**DEMO_THREAD, **(FRICTION if friction else {}), **overrides}
    return RingOnWire(demo_wire() if wire is None else wire, PlantParams(**params), motion=motion)


# ------------------------------------------------------------------ 1. phase on a moving wire
@dataclass
class PhaseTracking:
    """Phases of one run on a moving wire, all of shape (K,) on the time grid ``t``."""

    t: np.ndarray
    true: np.ndarray  #: Eq. 17 of the ring's motion relative to the wire
    projected: np.ndarray  #: the executor's measured phase (Eq. 23, our variant)
    world: np.ndarray  #: plain Eq. 17 of the measured world poses
    length: float  #: the policy's phase length
    trace: Trace

    @property
    def projected_error(self) -> float:
        """Largest ``|projected - true|`` as a fraction of the phase length."""
        return float(np.max(np.abs(self.projected - self.true)) / self.length)

    @property
    def world_error(self) -> float:
        """Largest ``|world - true|`` as a fraction of the phase length."""
        return float(np.max(np.abs(self.world - self.true)) / self.length)


def run_phase_tracking(policy, amplitude=0.1, lift=0.03, duration=8.0, delta=DEFAULT_DELTA) -> PhaseTracking:
    """Execute ``policy`` on the demo wire swaying out of its plane and compare three phases (Eqs. 17, 23)."""
    wire = demo_wire()
    plant = demo_plant(motion=Sway.out_of_plane(wire, amplitude=amplitude, lift=lift))
    trace = run_closed_loop(plant, PolicyExecutor(policy, plant.params.dt, delta=delta), duration)
    p_rel, q_rel = relative_poses(wire, trace.sigma, trace.psi)
    true = encode(p_rel, q_rel, plant.params.dt, policy.gamma).s
    world = world_arc_length(trace.positions, trace.quaternions, policy.gamma)
    # the executor measures the motion from pose k-1 to pose k at step k: shift by one to align with the trace
    projected = np.append(trace.commands["s"][1:], trace.commands["s"][-1])
    return PhaseTracking(trace.t, true, projected, world, policy.length, trace)


def plot_phase_tracking(result: PhaseTracking, save=None):
    """Measured phase by projection vs plain world arc length vs the true phase along the moving wire."""
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(11, 3.8))
    ax.plot(result.t, result.true, "k", lw=2.5, label="true phase (relative to the wire)")
    ax.plot(result.t, result.projected, "tab:blue", label="projection, Eq. 23 (online)")
    ax.plot(result.t, result.world, "tab:red", label="world arc length, Eq. 17")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("phase s [m]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("phase while the wire moves")
    ax_err.plot(result.t, 100 * (result.projected - result.true) / result.length, "tab:blue", label="Eq. 23")
    ax_err.plot(result.t, 100 * (result.world - result.true) / result.length, "tab:red", label="Eq. 17 (world)")
    ax_err.axhline(2, color="0.5", ls=":", lw=1)
    ax_err.axhline(-2, color="0.5", ls=":", lw=1)
    ax_err.set_xlabel("t [s]")
    ax_err.set_ylabel("error [% of phase length]")
    ax_err.set_yscale("symlog", linthresh=2)
    ax_err.legend(fontsize=8)
    ax_err.set_title("phase error")
    return finish_figure(fig, save)


# ------------------------------------------------------------------ 2. lag compensation
def run_lag_compensation(policy, deltas=(0.0, DEFAULT_DELTA), friction=True, duration=None,
                         params: ExecutorParams = ExecutorParams()) -> dict:
    """Execute ``policy`` on the (fixed) demo wire with friction, once per δ; return ``{δ: Trace}``.

    ``duration`` defaults to twice the demonstrated duration.
    """
    duration = 2.0 * policy.duration if duration is None else duration
    traces = {}
    for delta in deltas:
        plant = demo_plant(friction=friction)
        executor = PolicyExecutor(policy, plant.params.dt, delta=delta, params=params)
        traces[float(delta)] = run_closed_loop(plant, executor, duration)
    return traces


def plot_lag_compensation(traces: dict, policy, save=None):
    """Measured and compensated phase, commanded invariances and progress along the wire for each δ."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (delta, trace), colour in zip(traces.items(), colours):
        c = trace.commands
        label = f"δ = {delta:g}"
        axes[0, 0].plot(trace.t, c["s"], color=colour, label=f"{label}: measured s")
        axes[0, 0].plot(trace.t, c["s_star"], color=colour, ls="--", label=f"{label}: compensated s*")
        axes[0, 1].plot(trace.t, 1e3 * (c["s_star"] - c["s"]), color=colour, label=label)
        axes[1, 0].plot(trace.t, c["nu"], color=colour, label=f"{label}: ν̂(s*)")
        axes[1, 0].plot(trace.t, policy.gamma * np.linalg.norm(c["omega"], axis=1), color=colour, ls=":",
                        label=f"{label}: γ‖ω̂(s*)‖")
        axes[1, 1].plot(trace.t, trace.sigma, color=colour,
                        label=f"{label}: end {'at %.2f s' % trace.reached_at if trace.reached_at else 'not reached'}")
    for ax in axes.ravel():
        ax.axvline(policy.duration, color="0.5", ls=":", lw=1)
    axes[0, 0].axhline(policy.length, color="k", lw=0.8)
    axes[0, 0].set_ylabel("phase [m]")
    axes[0, 0].set_title("measured and compensated phase (Eqs. 23, 25)")
    axes[0, 1].set_ylabel("s* − s [mm]")
    axes[0, 1].set_title("compensated lead δ∫e_s dt")
    axes[1, 0].set_ylabel("[m/s]")
    axes[1, 0].set_title("commanded invariances (Eqs. 26–27)")
    axes[1, 1].set_ylabel("σ [m]")
    axes[1, 1].set_title("arc length of the ring along the wire")
    axes[1, 1].axhline(demo_wire().length, color="k", lw=0.8)
    for ax in axes[1]:
        ax.set_xlabel("t [s]  (dotted: demonstrated duration)")
    for ax in axes.ravel():
        ax.legend(fontsize=7)
    return finish_figure(fig, save)


# ------------------------------------------------------------------ 3. invariant policy vs replay on a moving wire
def run_invariant_vs_replay(policy, demo, amplitude=0.2, lift=0.03, duration=None) -> dict:
    """The same swaying wire, driven by the invariant policy and by a replay of the demonstration.

    Returns ``{"invariant": Trace, "replay": Trace, "plant": RingOnWire}`` (the plant of the invariant run, for
    drawing the wire).
    """
    duration = 1.3 * policy.duration if duration is None else duration
    wire = demo_wire()
    sway = Sway.out_of_plane(wire, amplitude=amplitude, lift=lift)
    plant = demo_plant(motion=sway)
    invariant = run_closed_loop(plant, PolicyExecutor(policy, plant.params.dt), duration)
    replay = run_closed_loop(demo_plant(motion=sway), Replay(demo.positions, demo.quaternions, demo.dt), duration)
    return {"invariant": invariant, "replay": replay, "plant": plant}


def plot_invariant_vs_replay(result: dict, demo, save=None, n_wires=5):
    """Ring paths on the moving wire (3-D) and the constraint forces, invariant policy vs replay (cf. Fig. 6)."""
    invariant, replay, plant = result["invariant"], result["replay"], result["plant"]
    fig = plt.figure(figsize=(12.5, 4.4))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    s = np.linspace(0.0, plant.length, 80)
    for t in np.linspace(0.0, invariant.t[-1], n_wires):
        points = plant.wire_at(t).point(s)
        ax.plot(*points.T, color="0.6", lw=1)
    ax.plot(*demo.positions.T, "k:", lw=1, label="demonstration (world)")
    ax.plot(*invariant.positions.T, "tab:blue", lw=1.5, label="invariant policy")
    ax.plot(*replay.positions.T, "tab:red", lw=1.5, label="replay")
    ax.set_title("ring on the swaying wire (grey); axes in m", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(3))
    ax_f = fig.add_subplot(1, 3, 2)
    ax_f.plot(invariant.t, invariant.constraint_force, "tab:blue", label="invariant policy")
    ax_f.plot(replay.t, replay.constraint_force, "tab:red", label="replay")
    ax_f.axhline(plant.params.jam_force, color="0.4", ls="--", lw=1, label="jam bound")
    ax_f.set_yscale("log")
    ax_f.set_ylim(0.1, 3 * max(plant.params.jam_force, np.max(replay.constraint_force)))
    ax_f.set_xlabel("t [s]")
    ax_f.set_ylabel("constraint force [N]")
    ax_f.set_title("force the wire takes")
    ax_f.legend(fontsize=7)
    ax_s = fig.add_subplot(1, 3, 3)
    for trace, colour, name in ((invariant, "tab:blue", "invariant policy"), (replay, "tab:red", "replay")):
        reached = f"end at {trace.reached_at:.2f} s" if trace.reached_at else "end not reached"
        ax_s.plot(trace.t, trace.sigma, colour, label=f"{name}: {reached}")
    ax_s.axhline(plant.length, color="k", lw=0.8)
    ax_s.set_xlabel("t [s]")
    ax_s.set_ylabel("σ [m]")
    ax_s.set_title("progress along the wire")
    ax_s.legend(fontsize=7)
    return finish_figure(fig, save)
