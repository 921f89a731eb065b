"""The search space of the bulb experiment: coordinates of a pose prior, and the searcher's path over them.

:class:`SearchSpace` maps the moved vision prior (:class:`pitrepro.vision.prior.PosePrior`) to the search
coordinates :data:`SEARCH_DIMS` (two lateral offsets across the insertion axis and the angle about it) and back
to world poses; :class:`SearchPath` is the path of one of :data:`METHODS` (:mod:`pitrepro.search`) over them.
Used by :mod:`pitrepro.experiments.bulb`, whose module docstring explains the choice of the dimensions.
"""

import math
from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q

#: The search methods (:mod:`pitrepro.search`).
METHODS = ("ergodic", "sampling", "spiral")
#: Search coordinates: lateral offsets along the prior frame's y and z axes (mm) and the angle about its x axis (deg).
SEARCH_DIMS = ("lateral_y_mm", "lateral_z_mm", "angle_deg")


# ------------------------------------------------------------------------------------------ search space
@dataclass(frozen=True)
class SearchSpace:
    """The search coordinates (:data:`SEARCH_DIMS`) of a pose prior and the maps between them and poses.

    ``x = ((R_ref^T (p - p_ref))_y / u, (...)_z / u, deg(theta - theta_ref))`` for a pose ``(p, q_ref exp(theta
    e_x / 2))`` of the prior's coordinates; ``p_ref``, ``theta_ref`` the prior mixture's mean, ``u`` the lateral
    unit (m per search unit).
    """

    mixture: object  #: GaussianMixture, d = 3, in search units
    reference_position: np.ndarray  #: p_ref (3,)
    reference_quaternion: np.ndarray  #: q_ref exp(theta_ref e_x / 2) (4,)
    lateral_unit: float = 1e-3  #: m per lateral search unit

    @classmethod
    def from_prior(cls, prior, grasp_std_deg: float = 0.0, lateral_unit: float = 1e-3) -> "SearchSpace":
        """From a :class:`pitrepro.vision.prior.PosePrior` (its mixture mapped linearly, the axial coordinate
        marginalised out), with ``grasp_std_deg`` added to the angle's standard deviation of every component and
        the lateral positions in units of ``lateral_unit`` m."""
        from pitrepro.search.gmm import GaussianMixture

        lateral_unit = float(lateral_unit)
        if not (math.isfinite(lateral_unit) and lateral_unit > 0):
            raise ValueError(f"lateral_unit must be finite and positive, got {lateral_unit!r}")

        mix = prior.mixture
        mean = mix.mean()
        R = Q.matrix_from_quaternion(prior.reference)
        A = np.zeros((3, 4))
        A[0, :3], A[1, :3], A[2, 3] = R[:, 1] / lateral_unit, R[:, 2] / lateral_unit, np.degrees(1.0)
        means = (mix.means - mean) @ A.T
        covs = np.einsum("ij,kjl,ml->kim", A, mix.covariances, A)
        covs[:, 2, 2] += grasp_std_deg ** 2
        q_ref = Q.multiply(prior.reference, Q.from_rotation_vector(np.array([mean[3], 0.0, 0.0])))
        return cls(GaussianMixture(mix.weights, means, covs), mean[:3].copy(), q_ref, lateral_unit)

    def turned_half(self) -> "SearchSpace":
        """The same space about the reference turned by 180° about the axis: the two pins make the bulb
        symmetric under a half turn, so either reference inserts it (the robot picks the one it reaches best)."""
        from pitrepro.search.gmm import GaussianMixture

        q = Q.multiply(self.reference_quaternion, np.array([0.0, 1.0, 0.0, 0.0]))
        M = np.diag([-1.0, -1.0, 1.0])  # the lateral axes turn over
        m = self.mixture
        mixture = GaussianMixture(m.weights, m.means @ M, np.einsum("ij,kjl,lm->kim", M, m.covariances, M))
        return SearchSpace(mixture, self.reference_position.copy(), q, self.lateral_unit)

    def pose(self, x, axial: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """World pose ``(p (3,), q (4,))`` of search coordinates ``x (3,)`` at ``axial`` m along the axis."""
        R = Q.matrix_from_quaternion(self.reference_quaternion)
        u = self.lateral_unit
        p = self.reference_position + R @ np.array([axial, u * x[0], u * x[1]])
        return p, Q.multiply(self.reference_quaternion, Q.from_rotation_vector(np.array([np.radians(x[2]), 0, 0])))

    def coordinates(self, position, quaternion) -> tuple[np.ndarray, float]:
        """Search coordinates ``(3,)`` and the axial position (m) of a world pose."""
        R = Q.matrix_from_quaternion(self.reference_quaternion)
        local = R.T @ (np.asarray(position, dtype=float) - self.reference_position)
        dq = Q.multiply(Q.conjugate(self.reference_quaternion), np.asarray(quaternion, dtype=float))
        theta = 2.0 * math.atan2(dq[1], dq[0])
        theta = (theta + math.pi) % (2 * math.pi) - math.pi
        u = self.lateral_unit
        return np.array([local[1] / u, local[2] / u, math.degrees(theta)]), float(local[0])


#: Time step (s) of the searcher's path; the command is interpolated between its samples.
SEARCH_DT = 0.01
#: Detection radius (search units) given to the spiral search: about the angular window of the slots.
SPIRAL_RADIUS = 1.0


class SearchPath:
    """The searcher's path from the prior's mean in search units, one sample every :data:`SEARCH_DT` s.

    ``"ergodic"``: the :class:`~pitrepro.search.ErgodicController` is stepped on demand (a trial that finds the
    initial pose early never computes the rest); ``"sampling"`` / ``"spiral"``: the baselines' paths, computed
    at once for ``duration``.  :meth:`at` returns sample ``i``; :attr:`samples` those computed so far.
    """

    def __init__(self, space: SearchSpace, method: str, duration: float, speed: float, rng: np.random.Generator,
                 n_basis: int = 10):
        from pitrepro.search import ErgodicController, default_bounds, sampling_trajectory, spiral_trajectory

        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method
        self.n = int(math.ceil(duration / SEARCH_DT)) + 1
        start = space.mixture.mean()
        self.bounds = default_bounds(space.mixture)
        self.controller = None
        if method == "ergodic":
            self.controller = ErgodicController(space.mixture, self.bounds, n_basis=n_basis, max_speed=speed,
                                                dt=SEARCH_DT)
            self._samples = [start]
        elif method == "sampling":
            self._samples = list(sampling_trajectory(space.mixture, start, self.n - 1, speed, SEARCH_DT, rng,
                                                     self.bounds))
        else:
            self._samples = list(spiral_trajectory(space.mixture, SPIRAL_RADIUS, start, self.n - 1, speed,
                                                   SEARCH_DT, self.bounds))

    def at(self, i: int) -> np.ndarray:
        """Sample ``i`` (held at the last one beyond the duration), shape (3,)."""
        i = min(int(i), self.n - 1)
        while len(self._samples) <= i:
            x = self._samples[-1]
            self._samples.append(x + self.controller.step(x) * SEARCH_DT)
        return self._samples[i]

    @property
    def samples(self) -> np.ndarray:
        """The samples computed so far, shape (m, 3)."""
        return np.array(self._samples)


def search_path(space: SearchSpace, method: str, duration: float, speed: float, rng: np.random.Generator,
                n_basis: int = 10) -> np.ndarray:
    """The whole searcher's path over ``duration`` s, ``(n, 3)`` (see :class:`SearchPath`)."""
    path = SearchPath(space, method, duration, speed, rng, n_basis)
    path.at(path.n - 1)
    return path.samples
