"""Baseline searchers with the ergodic controller's speed limit: GMM sampling search and spiral search.

Both return positions sampled every ``dt`` along a path travelled at constant speed ``max_speed``, the same
format as :meth:`pitrepro.search.ergodic.ErgodicController.run`, so that the three methods are compared on the
same time budget.

Start rule, the same as the ergodic controller's (:mod:`pitrepro.search.ergodic`): a start outside the interior
``[L + m l, U - m l]`` (on a face, in the margin, or outside the box) first travels straight to the nearest
interior point (:func:`~pitrepro.search.ergodic.entry_point`) at ``max_speed``; that leg is part of the path
and of the time budget.  The caller's start is the first sample.
"""

import numpy as np

from pitrepro.search.ergodic import WALL_MARGIN, entry_point
from pitrepro.search.gmm import GaussianMixture, check_bounds, check_points, default_bounds


def check_motion(max_speed, dt):
    """``ValueError`` unless the speed limit and the time step are positive and finite."""
    if not (np.isfinite(max_speed) and max_speed > 0):
        raise ValueError(f"max_speed must be positive, got {max_speed}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt}")


def _check_search(distribution, start, n_steps, max_speed, dt, bounds):
    """Validated ``(n_steps, bounds (2, d), start (d,))`` shared by the baselines."""
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer, got {n_steps}")
    check_motion(max_speed, dt)
    d = distribution.d
    bounds = check_bounds(default_bounds(distribution) if bounds is None else bounds, d)
    return int(n_steps), bounds, check_points(start, d, "start").reshape(d)


def resample_polyline(vertices: np.ndarray, n_steps: int, step_length: float) -> np.ndarray:
    """Points at arc lengths ``0, s, 2 s, ..., n_steps s`` along a polyline (the last vertex is held).

    Parameters
    ----------
    vertices : ndarray, shape (V, d)
    n_steps : int
    step_length : float
        ``s = max_speed dt``.

    Returns
    -------
    ndarray, shape (n_steps + 1, d)
    """
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])  # arc length at each vertex
    s = np.minimum(np.arange(n_steps + 1) * step_length, arc[-1])
    return np.stack([np.interp(s, arc, vertices[:, i]) for i in range(vertices.shape[1])], axis=1)


def sampling_trajectory(distribution: GaussianMixture, start, n_steps: int, max_speed: float, dt: float,
                        rng: np.random.Generator, bounds=None, wall_margin: float = WALL_MARGIN) -> np.ndarray:
    """GMM sampling search: draw waypoints ``x_j ~ p`` and move to each in a straight line at ``max_speed``.

    Waypoints are clipped to ``bounds`` (default :func:`default_bounds`) and drawn until the path is longer
    than ``n_steps max_speed dt``.  From a start outside the interior the path first goes to
    :func:`~pitrepro.search.ergodic.entry_point` (the module's start rule, ``wall_margin`` as there).

    Returns
    -------
    ndarray, shape (n_steps + 1, d)
    """
    n_steps, bounds, start = _check_search(distribution, start, n_steps, max_speed, dt, bounds)
    need = n_steps * max_speed * dt
    entry = entry_point(start, bounds, wall_margin)
    vertices, length = [start, entry], float(np.linalg.norm(entry - start))
    while length <= need:
        batch = np.clip(distribution.sample(rng, 64), bounds[0], bounds[1])
        added = np.linalg.norm(np.diff(np.vstack([vertices[-1], batch]), axis=0), axis=1).sum()
        if added == 0.0:  # every waypoint clipped onto the current position: the search cannot move
            raise ValueError("the distribution has no mass inside bounds away from the current position")
        length += added
        vertices.extend(batch)
    return resample_polyline(np.array(vertices), n_steps, max_speed * dt)


def spiral_pitch(target_radius: float, d: int) -> float:
    """Spacing ``p = 2 r / sqrt(d - 1)`` of spiral turns and layers that leaves no gap for a detection radius ``r``.

    A point is at most ``p/2`` from the nearest turn in the spiral plane and ``p/2`` from the nearest layer in
    each of the other ``d - 2`` directions, so ``(d - 1) (p/2)^2 <= r^2``.  For d = 2 this is ``p = 2 r``.
    """
    return 2.0 * target_radius / np.sqrt(max(d - 1, 1))


def _archimedean(pitch: float, radius: float, outward: bool, points_per_turn: int = 64) -> np.ndarray:
    """Planar Archimedean spiral ``rho = pitch theta / (2 pi)`` from 0 to ``radius`` (or back), shape (V, 2)."""
    turns = max(radius / pitch, 1e-9)
    theta = np.linspace(0.0, 2 * np.pi * turns, max(int(points_per_turn * turns), 2) + 1)
    rho = pitch * theta / (2 * np.pi)
    xy = np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=1)
    return xy if outward else xy[::-1]


def spiral_vertices(distribution: GaussianMixture, target_radius: float, n_std: float = 3.0) -> np.ndarray:
    """Vertices of the spiral search pattern around the mixture mean, shape (V, d).

    The pattern is laid out in the principal axes ``e_1, e_2, ...`` of the mixture covariance (standard
    deviations ``sigma_1 >= sigma_2 >= ...``) and covers the ellipsoid of ``n_std`` standard deviations:

    - d = 1: a zig-zag of growing amplitude ``mu +- j p``;
    - d = 2: an Archimedean spiral of pitch ``p`` (:func:`spiral_pitch`) out to ``n_std sigma_1``;
    - d >= 3: such spirals in the ``(e_1, e_2)`` plane on layers offset by multiples of ``p`` along the other axes,
      visited nearest-first, alternately outward and inward, each out to the radius of the ellipsoid section.
    """
    if not (np.isfinite(target_radius) and target_radius > 0):
        raise ValueError(f"target_radius must be positive, got {target_radius}")
    d = distribution.d
    mu = distribution.mean()
    var, axes = np.linalg.eigh(distribution.covariance())
    order = np.argsort(var)[::-1]
    sigma, axes = np.sqrt(var[order]), axes[:, order]
    p = spiral_pitch(target_radius, d)
    if d == 1:
        amp = np.arange(1, int(np.ceil(n_std * sigma[0] / p)) + 1) * p
        return mu + (amp * (-1.0) ** np.arange(amp.size))[:, None] * axes[:, 0]
    semi = n_std * sigma  # semi-axes of the covered ellipsoid
    if d == 2:
        offsets = np.zeros((1, 0))
    else:
        ranges = [np.arange(-np.floor(semi[j] / p), np.floor(semi[j] / p) + 1) * p for j in range(2, d)]
        offsets = np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, d - 2)
        rho2 = ((offsets / semi[2:]) ** 2).sum(axis=1)  # squared normalised distance of the layer from mu
        keep = rho2 < 1.0
        offsets = offsets[keep][np.argsort(rho2[keep], kind="stable")]
    vertices, outward = [], True
    for z in offsets:
        radius = semi[0] * np.sqrt(max(1.0 - ((z / semi[2:]) ** 2).sum(), 0.0)) if d > 2 else semi[0]
        xy = _archimedean(p, max(radius, p), outward)
        local = np.hstack([xy, np.broadcast_to(z, (xy.shape[0], d - 2))])
        vertices.append(mu + local @ axes.T)  # principal-axes frame -> world
        outward = not outward
    return np.vstack(vertices)


def spiral_trajectory(distribution: GaussianMixture, target_radius: float, start, n_steps: int, max_speed: float,
                      dt: float, bounds=None, wall_margin: float = WALL_MARGIN) -> np.ndarray:
    """Spiral search from ``start`` (straight to the mixture mean first), sampled every ``dt``.

    The pattern of :func:`spiral_vertices` is clipped to ``bounds``; once it is complete the searcher stops.
    From a start outside the interior the path first goes to :func:`~pitrepro.search.ergodic.entry_point`
    (the module's start rule, ``wall_margin`` as there).

    Returns
    -------
    ndarray, shape (n_steps + 1, d)
    """
    n_steps, bounds, start = _check_search(distribution, start, n_steps, max_speed, dt, bounds)
    pattern = np.clip(spiral_vertices(distribution, target_radius), bounds[0], bounds[1])
    vertices = np.vstack([start, entry_point(start, bounds, wall_margin), pattern])
    return resample_polyline(vertices, n_steps, max_speed * dt)
