"""Figures of notebook 05 (Sec. V, the ring-on-wire experiment): Fig. 5 left (the mockup), Fig. 6 (the three
conditions) and the Monte Carlo success rate against the operator's motion; and Fig. 1 measured on the FR3 (a
straight insertion with a wrong axis estimate, :mod:`pitrepro.experiments.insertion`).

These functions only draw: runs are :class:`pitrepro.experiments.episode.Run` objects (or anything with ``t``,
``position``, ``wrench`` and optionally ``done_at``/``ended``), pictures come from :mod:`pitrepro.sim.render`,
sweep tables from :mod:`pitrepro.experiments.sweep` (summarised by :mod:`pitrepro.report`).  Every function
returns its matplotlib figure and, given ``save="name"``, writes ``figures/name.png`` through
:func:`pitrepro.plots.save_figure`.
"""

import textwrap

import matplotlib.pyplot as plt
import numpy as np

from pitrepro.plots import finish_figure
from pitrepro.report import summarize

_AXES = ("x", "y", "z")
_COLOURS = ("tab:red", "tab:green", "tab:blue")


def fig5_left_wire_mockup(pictures, titles=None, labels=None, points=None, save: str | None = None):
    """The mockup as rendered pictures (FR3, clamped rod, ring, thread), side by side.

    Parameters
    ----------
    pictures : sequence of :class:`pitrepro.sim.render.Render` or ``(H, W, 3)`` arrays
    titles : sequence of str, optional
    labels : sequence of ``{text: body ids}``, optional
        Per picture, names written at the median pixel of those bodies (needs :class:`Render` pictures).
    points : sequence of ``{text: world point (3,)}``, optional
        Per picture, names written at world points (projected with :meth:`Render.pixel`; skipped off-image).
    """
    pictures = list(pictures)
    if not pictures:
        raise ValueError("pictures must not be empty")
    titles = list(titles) if titles is not None else [None] * len(pictures)
    labels = list(labels) if labels is not None else [None] * len(pictures)
    points = list(points) if points is not None else [None] * len(pictures)
    if len(titles) != len(pictures) or len(labels) != len(pictures) or len(points) != len(pictures):
        raise ValueError("titles, labels and points must have one entry per picture")
    fig, axes = plt.subplots(1, len(pictures), figsize=(5.2 * len(pictures), 4.2), squeeze=False)
    for ax, picture, title, names, marks in zip(axes[0], pictures, titles, labels, points):
        rgb = getattr(picture, "rgb", picture)
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"a picture must be an (H, W, 3) image, got shape {rgb.shape}")
        ax.imshow(rgb)
        for text, ids in (names or {}).items():
            if not hasattr(picture, "body"):
                raise ValueError("labels need Render pictures (with a body mask)")
            rows, cols = np.nonzero(np.isin(picture.body, np.atleast_1d(ids)))
            if len(rows) == 0:
                continue  # not in view: no label
            k = np.argsort(cols)[len(cols) // 2]
            _label(ax, text, (cols[k], rows[k]))
        for text, point in (marks or {}).items():
            if not hasattr(picture, "pixel"):
                raise ValueError("points need Render pictures (with their camera)")
            column, row = picture.pixel(point)
            if 0 <= column < rgb.shape[1] and 0 <= row < rgb.shape[0]:
                _label(ax, text, (column, row))
        if title:
            ax.set_title(title, fontsize=10)
        ax.axis("off")
    return finish_figure(fig, save)


def _label(ax, text, xy):
    ax.annotate(text, xy, xytext=(12, -18), textcoords="offset points", fontsize=9,
                arrowprops=dict(arrowstyle="-", color="k", lw=0.8),
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.6", alpha=0.9))


def _check_run(run, name):
    for attribute in ("t", "position", "wrench"):
        if not hasattr(run, attribute):
            raise ValueError(f"run {name!r} has no {attribute!r}: pass Run objects of pitrepro.experiments.episode")
    t, position, wrench = np.asarray(run.t), np.asarray(run.position), np.asarray(run.wrench)
    if t.ndim != 1 or len(t) == 0 or position.shape != (len(t), 3) or wrench.shape != (len(t), 6):
        raise ValueError(f"run {name!r}: t (n,), position (n, 3) and wrench (n, 6) expected, got "
                         f"{t.shape}, {position.shape}, {wrench.shape}")
    return t, position, wrench


def fig6_wire_experiment(runs: dict, save: str | None = None, every: int = 5):
    """Fig. 6: one column per run (the paper: replay; AIC; AIC + invariant policy under operator motion).

    Rows: the measured TCP position ``x, y, z`` against time (relative to the start, mm); the wrist sensor's
    force in the ring's local frame (environment on the tool, x the rod tangent: the axial force of screwing);
    the sensor's torque.  Rows share their y range across columns.  A dotted line marks the end of the command
    (``done_at``); the column title gives the run's verdict when ``run.outcome`` has one.

    Parameters
    ----------
    runs : dict
        ``{column title: Run}``.
    every : int
        Plot every this many samples (1 kHz logs).
    """
    if not runs:
        raise ValueError("runs must be a non-empty {title: Run} dictionary")
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    checked = {name: _check_run(run, name) for name, run in runs.items()}
    fig, axes = plt.subplots(3, len(runs), figsize=(4.2 * len(runs), 7.4), sharex="col", sharey="row",
                             squeeze=False)
    for col, (name, run) in enumerate(runs.items()):
        t, position, wrench = (a[::every] for a in checked[name])
        for i in range(3):
            axes[0, col].plot(t, (position[:, i] - position[0, i]) * 1e3, color=_COLOURS[i], label=_AXES[i])
            axes[1, col].plot(t, wrench[:, i], color=_COLOURS[i], lw=0.8, label=f"$F_{_AXES[i]}$")
            axes[2, col].plot(t, wrench[:, 3 + i], color=_COLOURS[i], lw=0.8, label=f"$M_{_AXES[i]}$")
        outcome = getattr(run, "outcome", None) or {}
        verdict = ""
        if outcome.get("success") is not None:
            verdict = "seated" if outcome["success"] else f"failed: {outcome.get('failure') or '?'}"
            verdict = "\n" + "\n".join(textwrap.wrap(verdict, 36))
        axes[0, col].set_title(f"{name}{verdict}", fontsize=10)
        done_at = getattr(run, "done_at", None)
        for row in range(3):
            if done_at is not None:
                axes[row, col].axvline(done_at, color="0.4", ls=":", lw=1, label="end of the command")
            axes[row, col].grid(alpha=0.3)
        axes[2, col].set_xlabel("t [s]")
    axes[0, 0].set_ylabel("TCP position − start [mm]")
    axes[1, 0].set_ylabel("sensor force, ring frame [N]")
    axes[2, 0].set_ylabel("sensor torque, ring frame [N m]")
    for row, what in enumerate(("TCP, world axes", "force, ring axes", "torque, ring axes")):
        handles, names = axes[row, -1].get_legend_handles_labels()
        unique = dict(zip(names, handles))  # one entry per name (the dotted line is in every column)
        axes[row, -1].legend(unique.values(), unique.keys(), title=what, title_fontsize=8, fontsize=8,
                             loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return finish_figure(fig, save)


def _cell_summary(table):
    rows = list(table)
    if not rows:
        raise ValueError("the sweep table is empty")
    return summarize(rows) if "seed" in rows[0] else rows


def wire_success_vs_disturbance(table, labels: dict | None = None, save: str | None = None):
    """Success rate (95 % Wilson interval) and contact force against the operator's amplitude, per condition.

    Parameters
    ----------
    table : list of dict
        A sweep table (:func:`pitrepro.experiments.sweep.run_sweep`: one row per trial, with ``success`` and
        ``contact_force_p99_N``) or its :func:`~pitrepro.report.summarize` rows.
    labels : dict, optional
        ``{condition: legend text}``; also selects and orders the conditions drawn.

    The right panel shows, per cell, the median over the runs of each run's 99th-percentile contact force, the
    bar reaching the largest.
    """
    summary = _cell_summary(table)
    conditions = list(dict.fromkeys(row["condition"] for row in summary))
    if labels is not None:
        missing = [c for c in labels if c not in conditions]
        if missing:
            raise ValueError(f"conditions {missing} are not in the table (it has {conditions})")
        conditions = list(labels)
    labels = labels or {c: c for c in conditions}
    fig, (ax_rate, ax_force) = plt.subplots(1, 2, figsize=(11, 3.8))
    n_conditions = len(conditions)
    for j, condition in enumerate(conditions):
        cells = sorted((r for r in summary if r["condition"] == condition), key=lambda r: r["amplitude_deg"])
        amplitude = np.array([r["amplitude_deg"] for r in cells], dtype=float)
        offset = 0.12 * (j - (n_conditions - 1) / 2)  # keep the error bars apart
        rate = np.array([r["success_rate"] for r in cells]) * 100
        low = rate - np.array([r["ci_low"] for r in cells]) * 100
        high = np.array([r["ci_high"] for r in cells]) * 100 - rate
        line = ax_rate.errorbar(amplitude + offset, rate, yerr=[low, high], marker="o", capsize=3,
                                label=f"{labels[condition]} (n = {cells[0]['n']})")
        force = [r.get("force_median_N") for r in cells]
        known = [k for k, f in enumerate(force) if f is not None]
        if known:
            med = np.array([force[k] for k in known])
            top = np.array([cells[k]["force_max_N"] for k in known])
            ax_force.errorbar(amplitude[known] + offset, med, yerr=[np.zeros_like(med), top - med], marker="o",
                              capsize=3, color=line[0].get_color(), label=labels[condition])
    ax_rate.set(xlabel="operator amplitude [deg]", ylabel="success rate [%]", ylim=(-5, 105),
                title="seated on the thread (95 % Wilson interval)")
    ax_force.set(xlabel="operator amplitude [deg]", ylabel="p99 contact force [N]", yscale="log",
                 title="contact force per run: median (bar: largest)")
    for ax in (ax_rate, ax_force):
        ax.grid(alpha=0.3, which="both")
    fig.legend(*ax_rate.get_legend_handles_labels(), fontsize=8, loc="lower center", ncol=min(n_conditions, 4),
               bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))  # room for the legend below the panels
    return finish_figure(fig, save, tight=False)


def fig1_measured_end_error(table, travel: float | None = None, save: str | None = None):
    """Fig. 1 measured: end error and peak contact force against the orientation error of the axis estimate.

    Parameters
    ----------
    table : list of dict
        Rows of :func:`pitrepro.experiments.insertion.insertion_trial` (``condition`` the method,
        ``amplitude_deg`` the orientation error, ``end_error_m``, ``planned_end_error_m``,
        ``contact_force_peak_N``), e.g. from :func:`pitrepro.experiments.sweep.run_sweep`.
    travel : float, optional
        Insertion length, m: draws Fig. 1's ``2 sin(a/2) L`` for comparison.

    Each method shows the median over seeds, the bars spanning the smallest to the largest.
    """
    rows = list(table)
    if not rows:
        raise ValueError("the table is empty")
    for key in ("condition", "amplitude_deg", "end_error_m", "contact_force_peak_N"):
        if key not in rows[0]:
            raise ValueError(f"the table has no {key!r} column: pass insertion_trial rows")
    fig, (ax_err, ax_force) = plt.subplots(1, 2, figsize=(10, 3.8))
    for method in dict.fromkeys(r["condition"] for r in rows):
        errors = sorted({r["amplitude_deg"] for r in rows if r["condition"] == method})
        n_seeds = min(sum(1 for r in rows if r["condition"] == method and r["amplitude_deg"] == a) for a in errors)
        spread = f", bar: smallest to largest of {n_seeds} seeds" if n_seeds > 1 else ""
        for ax, key, scale in ((ax_err, "end_error_m", 1e3), (ax_force, "contact_force_peak_N", 1.0)):
            values = [np.array([r[key] for r in rows if r["condition"] == method and r["amplitude_deg"] == a],
                               dtype=float) * scale for a in errors]
            med = np.array([np.median(v) for v in values])
            lo = med - np.array([v.min() for v in values])
            hi = np.array([v.max() for v in values]) - med
            name = {"predefined": "predefined trajectory", "invariant": "invariant policy"}.get(method, method)
            ax.errorbar(errors, med, yerr=[lo, hi], marker="o", capsize=3, label=f"{name} (median{spread})")
    if travel is not None:
        a = np.linspace(0.0, max(r["amplitude_deg"] for r in rows), 100)
        ax_err.plot(a, 2e3 * np.sin(np.radians(a) / 2) * travel, "k--", lw=1,
                    label=f"planned end's offset 2 L sin(a/2), insertion length L = {1e3 * travel:g} mm")
    ax_err.set(xlabel="orientation error of the estimated axis a [deg]", ylabel="end error [mm]",
               title="distance of the ring's final position from the true end")
    ax_force.set(xlabel="orientation error of the estimated axis a [deg]", ylabel="peak contact force [N]",
                 title="largest ring–rod contact force of the run")
    for ax in (ax_err, ax_force):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="upper left")
    return finish_figure(fig, save)


def jamming_map(rows, conditions=None, labels: dict | None = None, chosen=None, save: str | None = None):
    """Success of the bushing against its radial clearance and friction coefficient, one panel per condition.

    Parameters
    ----------
    rows : sequence of dict
        One per run: ``condition``, ``clearance_mm``, ``friction``, ``success`` (several runs of a cell are
        averaged) and optionally ``mechanism_why``, written in the cell.
    conditions : sequence of str, optional
        The panels, in order (default: the conditions of ``rows`` in their first order).
    labels : dict, optional
        Panel titles by condition.
    chosen : (clearance_mm, friction), optional
        The model's own point, marked in every panel.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("rows must not be empty")
    for row in rows:
        for key in ("condition", "clearance_mm", "friction", "success"):
            if key not in row:
                raise ValueError(f"every row needs {key!r}, got {sorted(row)}")
    if conditions is None:
        conditions = list(dict.fromkeys(row["condition"] for row in rows))
    clearances = sorted({float(row["clearance_mm"]) for row in rows})
    frictions = sorted({float(row["friction"]) for row in rows})
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.2 * len(conditions), 3.6), squeeze=False,
                             layout="constrained")
    for k, (ax, condition) in enumerate(zip(axes[0], conditions)):
        rate = np.full((len(frictions), len(clearances)), np.nan)
        why = [[""] * len(clearances) for _ in frictions]
        for i, mu in enumerate(frictions):
            for j, c in enumerate(clearances):
                cell = [row for row in rows if row["condition"] == condition and float(row["friction"]) == mu
                        and float(row["clearance_mm"]) == c]
                if cell:
                    rate[i, j] = np.mean([bool(row["success"]) for row in cell])
                    kinds = [row.get("mechanism_why", "") for row in cell if not row["success"]]
                    why[i][j] = max(set(kinds), key=kinds.count) if kinds else ""
        image = ax.imshow(rate, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
        for i in range(len(frictions)):
            for j in range(len(clearances)):
                if np.isfinite(rate[i, j]):
                    ax.text(j, i, f"{rate[i, j]:.0%}" + (f"\n{why[i][j]}" if why[i][j] else ""), ha="center",
                            va="center", fontsize=7)
        ax.set_xticks(range(len(clearances)), [f"{c:g}" for c in clearances])
        ax.set_yticks(range(len(frictions)), [f"{mu:g}" for mu in frictions])
        ax.set_xlabel("radial clearance c [mm]")
        if k == 0:
            ax.set_ylabel("friction coefficient μ")
        ax.set_title((labels or {}).get(condition, condition), fontsize=9)
        if chosen is not None and chosen[0] in clearances and chosen[1] in frictions:
            ax.add_patch(plt.Rectangle((clearances.index(chosen[0]) - 0.5, frictions.index(chosen[1]) - 0.5), 1, 1,
                                       fill=False, edgecolor="black", linewidth=2))
    fig.colorbar(image, ax=axes[0].tolist(), label="seated", shrink=0.8)
    return finish_figure(fig, save, tight=False)
