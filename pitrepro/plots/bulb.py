"""Figures of the bulb experiment's vision step (Fig. 7): point clouds with the GMM prior and a search path.

Draw only: the clouds, mixtures and trajectories come from :mod:`pitrepro.vision.prior` and :mod:`pitrepro.search`.
"""

import matplotlib.pyplot as plt
import numpy as np

from pitrepro.checks import finite_rows
from pitrepro.plots import finish_figure


def _ellipsoid(ax, mean, cov, n_std, color, alpha):
    """Surface of the ``n_std`` ellipsoid of a 3-D Gaussian (positions in mm)."""
    values, vectors = np.linalg.eigh(cov)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    points = sphere @ (vectors * (n_std * np.sqrt(np.maximum(values, 0.0)))).T + mean
    ax.plot_surface(points[..., 0], points[..., 1], points[..., 2], color=color, alpha=alpha, linewidth=0)


def _cloud_axes(points, max_points, rng_seed, centre=None, half_width=None):
    """A 3-D axes with the cloud in grey (mm); only points within ``half_width`` of ``centre`` (m) when given."""
    pts = finite_rows(points, 3, "points")
    if pts.ndim != 2 or len(pts) == 0:
        raise ValueError("points must be a non-empty (N, 3) array")
    if centre is not None:
        pts = pts[np.max(np.abs(pts - centre), axis=1) <= half_width]
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(rng_seed).choice(len(pts), max_points, replace=False)]
    fig = plt.figure(figsize=(6.0, 5.0))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*(pts * 1e3).T, s=0.6, c="0.5", alpha=0.3, depthshade=False)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    return fig, ax, pts


def _equal_box(ax, points_mm):
    centre = 0.5 * (points_mm.min(axis=0) + points_mm.max(axis=0))
    half = 0.5 * np.max(np.ptp(points_mm, axis=0))
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)


def plot_cloud_with_prior(points, mixture, n_std: float = 2.0, max_points: int = 20000, zoom: float | None = 0.03,
                          save: str | None = None):
    """Fig. 7 left: the casing cloud ``P_0`` (grey) and the positional GMM of the initial pose (ellipsoids).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The cloud (m, world); at most ``max_points`` are drawn (a seeded subsample).
    mixture : pitrepro.search.GaussianMixture
        The prior; its first three coordinates are positions (m).  Each component is drawn as its ``n_std``
        ellipsoid, coloured from yellow (lightest weight) to red (heaviest).
    zoom : float or None
        Half width (m) of the view around the mixture mean (None: the whole cloud).
    save : str, optional
        Figure name for :func:`pitrepro.plots.save_figure`.
    """
    if mixture.d < 3:
        raise ValueError(f"the mixture needs positions in its first three coordinates, got d = {mixture.d}")
    if not (np.isfinite(n_std) and n_std > 0):
        raise ValueError(f"n_std must be positive, got {n_std}")
    if zoom is not None and not (np.isfinite(zoom) and zoom > 0):
        raise ValueError(f"zoom must be positive or None, got {zoom}")
    centre = mixture.mean()[:3]
    fig, ax, pts = _cloud_axes(points, max_points, 0, None if zoom is None else centre, zoom)
    weights = mixture.weights
    span = np.ptp(weights)
    colours = plt.cm.autumn_r(0.15 + 0.85 * ((weights - weights.min()) / span if span > 0 else np.ones_like(weights)))
    for mean, cov, colour in zip(mixture.means[:, :3], mixture.covariances[:, :3, :3], colours):
        _ellipsoid(ax, mean * 1e3, cov * 1e6, n_std, colour, 0.55)
    _equal_box(ax, (np.vstack([centre - zoom, centre + zoom]) if zoom is not None else pts) * 1e3)
    ax.set_title(f"P0 (grey) and the GMM prior ({mixture.n_components} components, {n_std:g} sigma)")
    return finish_figure(fig, save)


def plot_cloud_with_search(points, trajectory, mixture=None, n_std: float = 2.0, max_points: int = 20000,
                           save: str | None = None):
    """Fig. 7 right: the displaced cloud ``P_1`` (grey) and a positional search trajectory (yellow).

    ``trajectory (T, >=3)``: positions (m) in its first three columns; ``mixture``, optional: the moved prior,
    drawn as faint ellipsoids.
    """
    path = np.asarray(trajectory, dtype=float)
    if path.ndim != 2 or path.shape[1] < 3 or len(path) < 2 or not np.all(np.isfinite(path)):
        raise ValueError(f"trajectory must be a finite (T >= 2, >= 3) array, got shape {path.shape}")
    middle = path[:, :3].mean(axis=0)
    reach = np.max(np.abs(path[:, :3] - middle)) + 0.01
    fig, ax, pts = _cloud_axes(points, max_points, 1, middle, reach)
    ax.plot(*(path[:, :3] * 1e3).T, color="gold", linewidth=1.2)
    ax.scatter(*(path[0, :3] * 1e3), color="k", s=12, label="start")
    if mixture is not None:
        for mean, cov in zip(mixture.means[:, :3], mixture.covariances[:, :3, :3]):
            _ellipsoid(ax, mean * 1e3, cov * 1e6, n_std, "tab:red", 0.15)
    _equal_box(ax, np.vstack([middle - reach, middle + reach]) * 1e3)
    ax.legend(loc="upper left")
    ax.set_title("P1 (grey) and the search trajectory")
    return finish_figure(fig, save)
