"""Figures of the bulb experiment's vision step (Fig. 7): point clouds with the GMM prior and a search path.

Draw only: the clouds, mixtures and trajectories come from :mod:`pitrepro.vision.prior` and :mod:`pitrepro.search`.
"""

import matplotlib.pyplot as plt
import numpy as np

from pitrepro import quaternion as Q
from pitrepro.checks import finite_rows
from pitrepro.plots import finish_figure


_COMPONENT_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:cyan", "tab:olive",
                      "tab:pink")


def _ellipsoid(ax, mean, cov, n_std, color, alpha):
    """Surface of the ``n_std`` ellipsoid of a 3-D Gaussian (positions in mm)."""
    values, vectors = np.linalg.eigh(cov)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    points = sphere @ (vectors * (n_std * np.sqrt(np.maximum(values, 0.0)))).T + mean
    ax.computed_zorder = False  # the ellipsoids over the cloud, not hidden in the casing's bore
    ax.plot_surface(points[..., 0], points[..., 1], points[..., 2], color=color, alpha=alpha, linewidth=0,
                    shade=False, zorder=3)


def _ellipse(ax, mean, cov, n_std, color, **style):
    """The ``n_std`` ellipse of a 2-D Gaussian: the outline of the ``n_std`` ellipsoid's projection (the marginal
    of a Gaussian is the projection of its ellipsoids)."""
    values, vectors = np.linalg.eigh(cov)
    a = np.linspace(0.0, 2 * np.pi, 100)
    outline = (np.stack([np.cos(a), np.sin(a)], axis=1) * (n_std * np.sqrt(np.maximum(values, 0.0)))) @ vectors.T
    return ax.plot(*(outline + mean).T, color=color, **style)[0]


def _as_cloud(points):
    pts = finite_rows(points, 3, "points")
    if pts.ndim != 2 or len(pts) == 0:
        raise ValueError("points must be a non-empty (N, 3) array")
    return pts


def _subsample(pts, max_points, rng_seed):
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(rng_seed).choice(len(pts), max_points, replace=False)]
    return pts


def _equal_box(ax, points_mm):
    centre = 0.5 * (points_mm.min(axis=0) + points_mm.max(axis=0))
    half = 0.5 * np.max(np.ptp(points_mm, axis=0))
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)


def _label_3d(ax):
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")


_DEPTH = "along the insertion axis, from the prior's mean [mm]"


def _depth(pts, centre, frame):
    """Coordinate (mm) of ``pts`` along the insertion axis ``frame[0]`` from ``centre``: the casing's mouth near 0,
    the plate below it."""
    return (pts - centre) @ frame[0] * 1e3


def _cloud_3d(fig, ax, pts, depth):
    """The cloud (m) as dots coloured by ``depth`` (mm), with its colour bar."""
    size = float(np.clip(8000.0 / len(pts), 1.5, 6.0))  # a sparse single view with larger dots
    dots = ax.scatter(*(pts * 1e3).T, s=size, c=depth, cmap="viridis", alpha=0.5, depthshade=False, linewidths=0,
                      zorder=1)
    fig.colorbar(dots, ax=ax, orientation="horizontal", shrink=0.6, pad=0.1, label=_DEPTH)
    return dots


def _data_box(ax, points_mm):
    """Limits on the data with equal scales on the three axes (a box shaped like the data)."""
    lo, hi = points_mm.min(axis=0), points_mm.max(axis=0)
    span = np.maximum(hi - lo, 1e-3 * np.max(hi - lo))
    for setter, a, b in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lo, lo + span):
        setter(a, b)
    ax.set_box_aspect(span)


def _check_prior(mixture, n_std):
    if mixture.d < 3:
        raise ValueError(f"the mixture needs positions in its first three coordinates, got d = {mixture.d}")
    n_std = tuple(np.atleast_1d(np.asarray(n_std, dtype=float)))
    if not n_std or not all(np.isfinite(k) and k > 0 for k in n_std):
        raise ValueError(f"n_std must be positive, got {n_std}")
    return n_std


def _mouth_axes(orientation):
    """World directions ``(3, 3)`` of the x (insertion axis), y and z axes of ``orientation (4,)`` (w, x, y, z)."""
    return Q.matrix_from_quaternion(Q.normalize(np.asarray(orientation, dtype=float))).T


def _plane_panel(ax, pts, mixture, n_std, centre, frame, half_width, title):
    """2-D view along the insertion axis: the cloud near the axis and the components' projected ellipses, in mm
    relative to ``centre`` in the mouth's plane (axes ``frame[1], frame[2]``)."""
    basis = frame[1:3]
    rel = (pts - centre) @ basis.T * 1e3
    near = np.max(np.abs(rel), axis=1) <= 1e3 * half_width
    depth = _depth(pts, centre, frame)
    ax.scatter(*rel[near].T, s=4, c=depth[near], cmap="viridis", alpha=0.6, linewidths=0,
               vmin=depth.min(), vmax=depth.max())
    handles = []
    for k, (mean, cov, w) in enumerate(zip(mixture.means[:, :3], mixture.covariances[:, :3, :3], mixture.weights)):
        colour = _COMPONENT_COLOURS[k % len(_COMPONENT_COLOURS)]
        m2 = (mean - centre) @ basis.T * 1e3
        c2 = basis @ cov @ basis.T * 1e6
        for j, n in enumerate(n_std):
            line = _ellipse(ax, m2, c2, n, colour, lw=1.4 if j == 0 else 0.9, ls="-" if j == 0 else "--")
            if j == 0:
                handles.append((line, f"component {k + 1} (weight {w:.2f})"))
        ax.plot(*m2, "+", color=colour, ms=8, mew=1.5)
    ax.set_xlim(-1e3 * half_width, 1e3 * half_width)
    ax.set_ylim(-1e3 * half_width, 1e3 * half_width)
    ax.set_aspect("equal")
    ax.set_xlabel("across the axis, casing y [mm]")
    ax.set_ylabel("across the axis, casing z [mm]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return handles


def _sigma_handles(n_std):
    from matplotlib.lines import Line2D

    return [Line2D([], [], color="0.3", lw=1.4 if j == 0 else 0.9, ls="-" if j == 0 else "--",
                   label=f"{n:g}σ ellipse (projection of the ellipsoid)") for j, n in enumerate(n_std)] + [
        Line2D([], [], color="0.3", marker="+", ls="", ms=8, mew=1.5, label="component mean")]


def plot_cloud_with_prior(points, mixture, n_std=(1.0, 2.0), max_points: int = 20000, zoom: float | None = 0.03,
                          orientation=None, save: str | None = None):
    """Fig. 7 left: the casing cloud ``P_0`` and the positional GMM of the initial pose.

    Left: the cloud in 3-D (coloured by height) with each component's ``n_std[0]`` ellipsoid in its own colour.
    Right: the view along the insertion axis (``orientation``; default the world z axis): the cloud near the axis
    and each component's ``n_std`` ellipses (the projections of its ellipsoids), with its mean (+).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The cloud (m, world); at most ``max_points`` are drawn (a seeded subsample).
    mixture : pitrepro.search.GaussianMixture
        The prior; its first three coordinates are positions (m).
    n_std : float or sequence of float
        Ellipsoid sizes in standard deviations (the first is the one drawn in 3-D).
    zoom : float or None
        Half width (m) of the 3-D view around the mixture mean (None: the whole cloud).
    orientation : array_like, shape (4,), optional
        Reference orientation (w, x, y, z) of the initial pose; its x axis is the insertion axis.
    save : str, optional
        Figure name for :func:`pitrepro.plots.save_figure`.
    """
    n_std = _check_prior(mixture, n_std)
    if zoom is not None and not (np.isfinite(zoom) and zoom > 0):
        raise ValueError(f"zoom must be positive or None, got {zoom}")
    pts = _as_cloud(points)
    centre = mixture.mean()[:3]
    if zoom is not None:
        pts = pts[np.max(np.abs(pts - centre), axis=1) <= zoom]
    pts = _subsample(pts, max_points, 0)
    frame = _frame_or_vertical(orientation)
    fig = plt.figure(figsize=(11.5, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _cloud_3d(fig, ax, pts, _depth(pts, centre, frame))
    for k, (mean, cov) in enumerate(zip(mixture.means[:, :3], mixture.covariances[:, :3, :3])):
        colour = _COMPONENT_COLOURS[k % len(_COMPONENT_COLOURS)]
        _ellipsoid(ax, mean * 1e3, cov * 1e6, n_std[0], colour, 0.8)
    _equal_box(ax, (np.vstack([centre - zoom, centre + zoom]) if zoom is not None else pts) * 1e3)
    _label_3d(ax)
    ax.set_title(f"P0 and the {n_std[0]:g}σ ellipsoids of the prior", fontsize=10)
    bx = fig.add_subplot(1, 2, 2)
    half = max(0.012, 3.0 * float(np.sqrt(np.max(np.linalg.eigvalsh(mixture.covariance()[:3, :3])))))
    handles = _plane_panel(bx, pts, mixture, n_std, centre, frame, half,
                           "seen along the insertion axis, around the prior's mean")
    legend_handles = [h for h, _ in handles] + _sigma_handles(n_std)
    legend_names = [n for _, n in handles] + [h.get_label() for h in _sigma_handles(n_std)]
    from matplotlib.lines import Line2D

    cloud = Line2D([], [], color=plt.cm.viridis(0.6), marker="o", ls="", ms=3,
                   label=f"P0, {len(pts)} of the fused points (colour: along the axis)")
    fig.legend([cloud] + legend_handles, [cloud.get_label()] + legend_names, loc="lower center", ncol=3,
               fontsize=8, frameon=False)
    fig.suptitle(f"Fig. 7 left: the taught cloud P0 and the GMM prior of the initial pose "
                 f"({mixture.n_components} components)", fontsize=10)
    fig.subplots_adjust(bottom=0.24, wspace=0.25)
    return finish_figure(fig, save, tight=False)


def _frame_or_vertical(orientation):
    if orientation is None:
        return np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    q = np.asarray(orientation, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) == 0:
        raise ValueError(f"orientation must be a finite quaternion (4,), got {orientation!r}")
    return _mouth_axes(q)


def plot_cloud_with_search(points, trajectory, mixture=None, n_std=(1.0, 2.0), max_points: int = 20000,
                           orientation=None, save: str | None = None):
    """Fig. 7 right: the displaced cloud ``P_1``, the moved prior and the positional search trajectory.

    Left: the whole cloud (the casing on the inclined plate, coloured by height) in 3-D with the moved prior's
    ``n_std[0]`` ellipsoids and the path.  Right: the view along the insertion axis around the path: the cloud
    near it, the components' ``n_std`` ellipses and the path from its start to the detection.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        ``P_1`` (m, world).
    trajectory : array_like, shape (T, >=3)
        Positions (m) in its first three columns.
    mixture : pitrepro.search.GaussianMixture, optional
        The moved prior (positions in its first three coordinates).
    orientation : array_like, shape (4,), optional
        Reference orientation (w, x, y, z) of the search (its x axis: the insertion axis; default world z).
    """
    path = np.asarray(trajectory, dtype=float)
    if path.ndim != 2 or path.shape[1] < 3 or len(path) < 2 or not np.all(np.isfinite(path)):
        raise ValueError(f"trajectory must be a finite (T >= 2, >= 3) array, got shape {path.shape}")
    if mixture is not None:
        n_std = _check_prior(mixture, n_std)
    pts = _subsample(_as_cloud(points), max_points, 1)
    frame = _frame_or_vertical(orientation)
    path = path[:, :3]
    fig = plt.figure(figsize=(13.0, 5.8))
    grid = fig.add_gridspec(1, 2, width_ratios=(1.5, 1.0))
    ax = fig.add_subplot(grid[0], projection="3d")
    ax.view_init(elev=40.0, azim=-60.0)
    centre = path.mean(axis=0) if mixture is None else mixture.mean()[:3]
    _cloud_3d(fig, ax, pts, _depth(pts, centre, frame))
    if mixture is not None:
        for k, (mean, cov) in enumerate(zip(mixture.means[:, :3], mixture.covariances[:, :3, :3])):
            _ellipsoid(ax, mean * 1e3, cov * 1e6, n_std[0], _COMPONENT_COLOURS[k % len(_COMPONENT_COLOURS)], 0.8)
    ax.plot(*(path * 1e3).T, color="k", linewidth=1.0, zorder=4)
    _data_box(ax, pts * 1e3)
    _label_3d(ax)
    ax.set_title("P1: the casing on the inclined plate, the moved prior and the search", fontsize=10)
    bx = fig.add_subplot(grid[1])
    spread = np.max(np.abs((path - centre) @ frame[1:3].T))
    if mixture is not None:
        spread = max(spread, 2.5 * float(np.sqrt(np.max(np.linalg.eigvalsh(mixture.covariance()[:3, :3])))))
    half = max(0.008, 1.3 * spread)
    handles = []
    if mixture is not None:
        handles = _plane_panel(bx, pts, mixture, n_std, centre, frame, half, "seen along the insertion axis")
    else:
        rel = (pts - centre) @ frame[1:3].T * 1e3
        near = np.max(np.abs(rel), axis=1) <= 1e3 * half
        bx.scatter(*rel[near].T, s=4, c=_depth(pts[near], centre, frame), cmap="viridis", alpha=0.6, linewidths=0)
        bx.set(xlim=(-1e3 * half, 1e3 * half), ylim=(-1e3 * half, 1e3 * half), aspect="equal",
               xlabel="across the axis, y [mm]", ylabel="across the axis, z [mm]", title="seen along the axis")
    rel_path = (path - centre) @ frame[1:3].T * 1e3
    line, = bx.plot(*rel_path.T, color="k", lw=1.2)
    start, = bx.plot(*rel_path[0], "o", color="k", ms=6, mfc="white")
    end, = bx.plot(*rel_path[-1], "s", color="k", ms=6)
    ax.scatter(*(path[0] * 1e3), color="k", s=14, depthshade=False)
    from matplotlib.lines import Line2D

    cloud = Line2D([], [], color=plt.cm.viridis(0.6), marker="o", ls="", ms=3,
                   label=f"P1, {len(pts)} points of one view (colour: along the axis)")
    legend_handles = ([cloud, line, start, end] + [h for h, _ in handles]
                      + (_sigma_handles(n_std) if mixture is not None else []))
    legend_names = ([cloud.get_label(), f"search path, {len(path)} commands (lateral positions)",
                     "search start (the moved prior's mean)", "initial pose detected"]
                    + [n for _, n in handles] + ([h.get_label() for h in _sigma_handles(n_std)]
                                                 if mixture is not None else []))
    fig.legend(legend_handles, legend_names, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Fig. 7 right: the displaced cloud P1, the prior moved by the registration and the ergodic search",
                 fontsize=10)
    fig.subplots_adjust(bottom=0.24, wspace=0.25)
    return finish_figure(fig, save, tight=False)


def fig8_left_bulb_scene(picture, title: str = "the bulb (grey, in the FR3's gripper) entering the casing (beige) "
                                               "on the inclined plate (blue)", crop: bool = True,
                         save: str | None = None):
    """Fig. 8 left: a rendered picture (:class:`pitrepro.sim.render.Render` or an ``(H, W, 3)`` image) of the
    FR3 holding the bulb and the casing; ``crop``: cut the picture to what is drawn (the background rows and
    columns around it removed, with a few pixels of margin), given a Render's body mask."""
    rgb = np.asarray(getattr(picture, "rgb", picture))
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"picture must be an (H, W, 3) image or a Render, got shape {rgb.shape}")
    body = getattr(picture, "body", None)
    if crop and body is not None and np.any(body >= 0):
        rows, cols = np.nonzero(np.asarray(body) >= 0)
        pad = max(4, rgb.shape[0] // 60)
        rgb = rgb[max(rows.min() - pad, 0):rows.max() + pad + 1, max(cols.min() - pad, 0):cols.max() + pad + 1]
    height, width = rgb.shape[:2]
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * height / width + 0.4))
    ax.imshow(rgb)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)
    return finish_figure(fig, save)


def fig8_right_invariances_bulb(run, found_at: float, save: str | None = None):
    """Fig. 8 right: the phase and the commanded invariances (ν, ω about the bulb axis) of the insertion, from
    the detection of the initial pose (``found_at`` s) on.

    ``run``: a :class:`pitrepro.experiments.episode.Run` of the bulb experiment (its ``phase``, ``nu``,
    ``omega`` rows after ``found_at`` come from the policy's executor).
    """
    if found_at is None or not np.isfinite(found_at):
        raise ValueError("found_at must be the (finite) time the initial pose was found")
    keep = run.t > found_at
    if keep.sum() < 2:
        raise ValueError("the run has no policy phase after found_at")
    t = run.t[keep] - found_at
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 5.6), sharex=True)
    axes[0].plot(t, 1e3 * run.phase[keep], color="k", label="phase of the policy")
    axes[0].set_ylabel("phase s [mm]")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].plot(t, 1e3 * run.nu[keep], color="tab:blue", label="ν (along the bulb axis)")
    axes[1].set_ylabel("ν [mm/s]")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(t, run.omega[keep, 0], color="tab:red", label="$\\omega_x$ (about the bulb axis)")
    axes[2].plot(t, np.linalg.norm(run.omega[keep, 1:], axis=1), color="tab:gray",
                 label="$\\sqrt{\\omega_y^2 + \\omega_z^2}$ (about the other axes)")
    axes[2].set_ylabel("ω [rad/s]")
    peak = float(np.nanmax(np.abs(run.omega[keep]))) if np.any(np.isfinite(run.omega[keep])) else 0.0
    if peak > 0:
        axes[2].set_ylim(top=1.7 * peak)  # room for the legend above the curves
    axes[2].set_xlabel("time since the initial pose was found [s]")
    axes[2].legend(loc="upper left", fontsize=8)
    axes[0].set_title("Bulb insertion: phase and commanded invariances")
    return finish_figure(fig, save)


def _times_by_method(rows, methods):
    out = {}
    for method in methods:
        group = [r for r in rows if r.get("method", r.get("condition")) == method]
        if not group:
            raise ValueError(f"no rows for method {method!r}")
        out[method] = np.array([np.inf if (r.get("search_time_s") in (None, "") or not r.get("found", True))
                                else float(r["search_time_s"]) for r in group])
    return out


def bulb_search_time(rows, methods=("ergodic", "sampling", "spiral"), limit: float = 30.0,
                     save: str | None = None):
    """Search-time comparison on the simulated FR3: empirical CDFs of the time to find the initial pose (left)
    and the success rates within ``limit`` s and locked, with 95 % Wilson intervals (right).

    ``rows``: the sweep table of :func:`pitrepro.experiments.bulb.run_trial` (``method``, ``search_time_s``,
    ``success``).
    """
    from pitrepro.report import wilson_interval

    if not (np.isfinite(limit) and limit > 0):
        raise ValueError(f"limit must be positive, got {limit}")
    times = _times_by_method(rows, methods)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 3.8))
    colours = dict(zip(methods, ("tab:orange", "tab:blue", "tab:green", "tab:purple")))
    grid = np.linspace(0.0, limit, 301)
    for method, t in times.items():
        ax0.step(grid, [(t <= g).mean() for g in grid], where="post", color=colours[method],
                 label=f"{method} (mean {np.mean(t[np.isfinite(t)]) if np.isfinite(t).any() else np.nan:.1f} s)")
    ax0.set_xlabel("time to find the initial pose [s]")
    ax0.set_ylabel("fraction of trials found [–]")
    ax0.set_xlim(0.0, limit)
    ax0.set_ylim(0.0, 1.02)
    ax0.legend(loc="lower right", fontsize=8)
    found, locked = [], []
    for method in methods:
        group = [r for r in rows if r.get("method", r.get("condition")) == method]
        n = len(group)
        k_found = int(np.sum(times[method] <= limit))
        k_locked = sum(1 for r in group if str(r.get("success")).lower() in ("true", "1"))
        found.append((k_found / n, *wilson_interval(k_found, n)))
        locked.append((k_locked / n, *wilson_interval(k_locked, n)))
    x = np.arange(len(methods))
    from matplotlib.patches import Patch

    for offset, values, hatch in ((-0.18, found, None), (0.18, locked, "//")):
        rate = np.array([v[0] for v in values])
        err = np.array([[v[0] - v[1] for v in values], [v[2] - v[0] for v in values]])
        ax1.bar(x + offset, rate, 0.34, yerr=err, capsize=3, hatch=hatch, color=[colours[m] for m in methods],
                edgecolor="k")
    ax1.set_xticks(x, methods)
    ax1.set_ylim(0.0, 1.4)
    ax1.set_yticks(np.linspace(0.0, 1.0, 6))
    ax1.set_ylabel("success rate [–]")
    ax1.legend(handles=[Patch(facecolor="white", edgecolor="k", label=f"found within {limit:g} s (plain)"),
                        Patch(facecolor="white", edgecolor="k", hatch="//", label="locked (hatched)"),
                        plt.Line2D([], [], color="k", marker="_", ms=8, ls="-", lw=1,
                                   label="95 % Wilson interval")],
               loc="upper center", ncol=2, fontsize=8, framealpha=0.95)
    ax1.set_title("colours: the methods, as on the left", fontsize=9)
    fig.suptitle(f"Initial-pose search for the bulb: {len(rows)} trials")
    return finish_figure(fig, save)


def bulb_success_vs_motion(summary_rows, labels: dict | None = None, save: str | None = None):
    """Locked rate (95 % Wilson interval) and the runs' 99th-percentile contact force against the amplitude of the
    hand's motion of the housing, one line per condition.

    ``summary_rows``: :func:`pitrepro.report.summarize` rows (``amplitude_deg`` is the amplitude, degrees of
    rotation and millimetres of translation); ``labels``: a legend text per ``condition`` (default: the
    condition). A condition named ``replay...`` is drawn in blue, any other in orange; one ending in ``1Hz`` dashed.
    """
    rows = list(summary_rows)
    if not rows:
        raise ValueError("no rows")
    labels = labels or {}
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    fig, (ax, axf) = plt.subplots(1, 2, figsize=(10.0, 3.8))
    for k, condition in enumerate(conditions):
        cell = sorted((r for r in rows if r["condition"] == condition), key=lambda r: r["amplitude_deg"])
        a = np.array([r["amplitude_deg"] for r in cell], dtype=float)
        rate = np.array([r["success_rate"] for r in cell])
        err = np.array([rate - [r["ci_low"] for r in cell], [r["ci_high"] for r in cell] - rate])
        color = "tab:blue" if str(condition).startswith("replay") else "tab:orange"
        style = "--" if str(condition).endswith("1Hz") else "-"
        shift = 0.12 * (k - 0.5 * (len(conditions) - 1))  # side by side at one amplitude
        label = labels.get(condition, str(condition))
        ax.errorbar(a + shift, rate, yerr=err, marker="o", capsize=3, color=color, linestyle=style, label=label)
        for x, r in zip(a + shift, cell):
            ax.annotate(f"{r['successes']}/{r['n']}", (x, r["success_rate"]), textcoords="offset points",
                        xytext=(3, -11), fontsize=7, color=color)
        force = np.array([np.nan if r.get("force_median_N") is None else r["force_median_N"] for r in cell])
        axf.plot(a + shift, force, marker="o", color=color, linestyle=style, label=label)
    ax.set_xlabel("housing motion amplitude [deg] and [mm]")
    ax.set_ylabel("locked rate [–]")
    ax.set_ylim(0.0, 1.08)
    ax.set_title("Locked rate (bar: 95 % Wilson interval; text: locked / trials)", fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    axf.set_xlabel("housing motion amplitude [deg] and [mm]")
    axf.set_ylabel("median of the runs' p99 contact force [N]")
    axf.set_ylim(bottom=0.0)
    axf.set_title("Contact force (each run's 99th percentile, median over the runs)", fontsize=9)
    fig.suptitle("Bulb insertion with the housing held by a hand: invariant policy and replay, both with the AIC")
    return finish_figure(fig, save)
