"""The search space of the bulb experiment: coordinates of a pose prior, and the searcher's path over them.

:class:`SearchSpace` maps the moved vision prior (:class:`pitrepro.vision.prior.PosePrior`) to the search
coordinates :data:`SEARCH_DIMS` (two lateral offsets across the insertion axis and the angle about it) and back
to world poses; the searcher moves in a selectable subset of them (:attr:`SearchSpace.dims`), the others held at
the prior's mean. :class:`SearchPath` is the path of one of :data:`METHODS` (:mod:`pitrepro.search`) over them.

Which coordinates are searched follows from the prior and the parts (:func:`choose_dims`): a coordinate in
which the contact alone brings the bulb in from nearly all of the prior (:data:`COVERAGE` of it, from the
prior's mean, where the search holds what it does not search) need not be searched. The capture ranges come
from the geometry (:func:`capture_ranges`): the bulb's rounded bottom slides into the bore from anywhere its
front lands inside the mouth, less a friction margin (millimetres); a flat bottom (the ablation,
``BulbGeometry(bottom="flat")``) only from within the bore's clearance and the rounding of the two edges that
meet; the pins pass the slots only within the slots' clearance (about a degree). Used by
:mod:`pitrepro.experiments.bulb`.
"""

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from pitrepro import quaternion as Q

#: The search methods (:mod:`pitrepro.search`).
METHODS = ("ergodic", "sampling", "spiral")
#: Search coordinates: lateral offsets along the prior frame's y and z axes (mm) and the angle about its x axis (deg).
SEARCH_DIMS = ("lateral_y_mm", "lateral_z_mm", "angle_deg")


def check_dims(dims, name: str = "dims") -> tuple:
    """``dims`` as a tuple of distinct names of :data:`SEARCH_DIMS` (at least one), else ``ValueError`` naming
    ``name``."""
    if isinstance(dims, str) or not hasattr(dims, "__iter__"):
        raise ValueError(f"{name} must be a sequence of names from {SEARCH_DIMS}, got {dims!r}")
    dims = tuple(dims)
    if not dims or any(d not in SEARCH_DIMS for d in dims) or len(set(dims)) != len(dims):
        raise ValueError(f"{name} must be distinct names from {SEARCH_DIMS} (at least one), got {dims!r}")
    return dims


# ------------------------------------------------------------------------------------------ search space
@dataclass(frozen=True)
class SearchSpace:
    """The search coordinates (:data:`SEARCH_DIMS`) of a pose prior, the maps between them and poses, and the
    coordinates the searcher moves in (:attr:`dims`).

    ``x = ((R_ref^T (p - p_ref))_y / u, (...)_z / u, deg(theta - theta_ref))`` for a pose ``(p, q_ref exp(theta
    e_x / 2))`` of the prior's coordinates; ``p_ref``, ``theta_ref`` the prior mixture's mean, ``u`` the lateral
    unit (m per search unit). :attr:`mixture`, :meth:`pose` and :meth:`coordinates` are in all three coordinates;
    :attr:`searched` is the mixture's marginal over :attr:`dims` and :meth:`full` puts a point of it back into
    the three, the coordinates not searched at the mixture's mean.
    """

    mixture: object  #: GaussianMixture, d = 3, in search units
    reference_position: np.ndarray  #: p_ref (3,)
    reference_quaternion: np.ndarray  #: q_ref exp(theta_ref e_x / 2) (4,)
    lateral_unit: float = 1e-3  #: m per lateral search unit
    dims: tuple = SEARCH_DIMS  #: the searched coordinates, names of :data:`SEARCH_DIMS`

    def __post_init__(self):
        object.__setattr__(self, "dims", check_dims(self.dims))

    @classmethod
    def from_prior(cls, prior, grasp_std_deg: float = 0.0, lateral_unit: float = 1e-3,
                   dims=SEARCH_DIMS) -> "SearchSpace":
        """From a :class:`pitrepro.vision.prior.PosePrior` (its mixture mapped linearly, the axial coordinate
        marginalised out), with ``grasp_std_deg`` added to the angle's standard deviation of every component, the
        lateral positions in units of ``lateral_unit`` m and ``dims`` searched."""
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
        return cls(GaussianMixture(mix.weights, means, covs), mean[:3].copy(), q_ref, lateral_unit, dims)

    def with_dims(self, dims) -> "SearchSpace":
        """The same space with ``dims`` searched."""
        return replace(self, dims=dims)

    @property
    def index(self) -> list:
        """Positions of :attr:`dims` in :data:`SEARCH_DIMS`."""
        return [SEARCH_DIMS.index(d) for d in self.dims]

    @property
    def searched(self):
        """The mixture's marginal over :attr:`dims` (a GaussianMixture, d = ``len(dims)``)."""
        from pitrepro.search.gmm import GaussianMixture

        i = self.index
        m = self.mixture
        if self.dims == SEARCH_DIMS:
            return m
        return GaussianMixture(m.weights, m.means[:, i], m.covariances[:, i][:, :, i])

    def full(self, x) -> np.ndarray:
        """All three search coordinates ``(3,)`` of a point ``x (len(dims),)`` of the searched ones; the others
        at the mixture's mean."""
        out = self._mean.copy()
        out[self._index] = x
        return out

    @cached_property
    def _mean(self) -> np.ndarray:
        """The mixture's mean, computed once (:meth:`full` runs every control period of a search)."""
        return self.mixture.mean()

    @cached_property
    def _index(self) -> list:
        return self.index

    def turned_half(self) -> "SearchSpace":
        """The same space about the reference turned by 180° about the axis: the two pins make the bulb
        symmetric under a half turn, so either reference inserts it (the robot picks the one it reaches best)."""
        from pitrepro.search.gmm import GaussianMixture

        q = Q.multiply(self.reference_quaternion, np.array([0.0, 1.0, 0.0, 0.0]))
        M = np.diag([-1.0, -1.0, 1.0])  # the lateral axes turn over
        m = self.mixture
        mixture = GaussianMixture(m.weights, m.means @ M, np.einsum("ij,kjl,lm->kim", M, m.covariances, M))
        return SearchSpace(mixture, self.reference_position.copy(), q, self.lateral_unit, self.dims)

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


# ------------------------------------------------------------------------------------------ which coordinates
#: Share of the prior the contact alone must capture for a coordinate not to be searched (the lock rate aimed at).
COVERAGE = 0.95
#: m, the collision margin of PyBullet's boxes and cylinders (the URDF importer's and ``createCollisionShape``'s):
#: their outer dimensions stay nominal and their edges are rounded by it, so a flat bottom's rim and the mouth's
#: inner edge are two rounded edges of this radius.
COLLISION_MARGIN = 1e-3


def capture_ranges(casing=None, bulb=None, friction: float | None = None) -> dict:
    """How far off the contact itself still brings the bulb in: ``{"lateral_mm": e_max, "angle_deg": w}``.

    - lateral (mm, radial from the axis): the rounded bottom (a hemisphere of the base radius ``r``) pressed on
      the mouth's edge (at the bore radius ``R``) slides inwards while its contact normal is tilted from the axis
      by more than the friction angle, ``sin(beta) = (R - e) / r > sin(atan(mu))``: ``e < R - r sin(atan(mu))``;
      a flat bottom has no lead-in but the rounding ``m`` (:data:`COLLISION_MARGIN`) of its rim and of the
      mouth's edge: the two edge circles touch along the line of their centres, ``sin(beta) = (c - e + 2 m) /
      (2 m)`` with ``c = R - r`` the radial clearance, so ``e < c + 2 m (1 - sin(atan(mu)))`` (and a bottom
      with sharp edges, ``m = 0``, enters only within the clearance);
    - angle (deg, either side): the pins pass a slot only within its clearance, ``asin(c / (2 rho))`` with ``c``
      the slot width less the pin's and ``rho`` the pin's tip radius (the narrowest angular window).

    Parameters
    ----------
    casing : pitrepro.sim.casing.CasingGeometry, optional
    bulb : pitrepro.sim.bulb.BulbGeometry, optional
        Default: the one the casing is made for.
    friction : float, optional
        ``mu`` of the bulb on the casing, default the bulb's times the casing's (PyBullet's product).
    """
    from pitrepro.sim.bulb import bulb_for
    from pitrepro.sim.casing import CASING_FRICTION, CasingGeometry

    casing = CasingGeometry() if casing is None else casing
    bulb = bulb_for(casing) if bulb is None else bulb
    mu = bulb.friction * CASING_FRICTION if friction is None else friction
    if isinstance(mu, bool) or not (isinstance(mu, (int, float)) and math.isfinite(mu) and mu >= 0):
        raise ValueError(f"friction must be finite and >= 0, got {friction!r}")
    if bulb.bottom == "flat":
        clearance = casing.bore_radius - bulb.base_radius
        lateral = 1e3 * max(clearance + 2 * COLLISION_MARGIN * (1.0 - math.sin(math.atan(mu))), 0.0)
    else:
        lateral = 1e3 * max(casing.bore_radius - bulb.base_radius * math.sin(math.atan(mu)), 0.0)
    tip = bulb.base_radius + bulb.pin_length
    window = math.degrees(math.asin(min((casing.slot_width - bulb.pin_diameter) / (2.0 * tip), 1.0)))
    return {"lateral_mm": lateral, "angle_deg": window}


def captured(space: SearchSpace, capture: dict, n_samples: int = 20000) -> dict:
    """Share of the prior the contact alone captures from the prior's mean: ``{"lateral": P(|(y, z)| <=
    lateral_mm), "angle": P(|theta| <= angle_deg)}`` (offsets from the mixture's mean), from a fixed draw of
    ``n_samples`` points of :attr:`SearchSpace.mixture`.

    The search holds a coordinate it does not search at the mean, so a coordinate is left to the contact only
    when this share reaches :data:`COVERAGE` (:func:`choose_dims`).
    """
    for name in ("lateral_mm", "angle_deg"):
        value = capture.get(name) if isinstance(capture, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise ValueError(f"capture[{name!r}] must be a finite number >= 0, got {value!r}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    m = space.mixture
    x = m.sample(np.random.default_rng(0), int(n_samples)) - m.mean()
    unit = 1e3 * space.lateral_unit  # mm per lateral search unit
    radial = unit * np.hypot(x[:, 0], x[:, 1])
    return {"lateral": float(np.mean(radial <= capture["lateral_mm"])),
            "angle": float(np.mean(np.abs(x[:, 2]) <= capture["angle_deg"]))}


def choose_dims(space: SearchSpace, capture: dict, coverage: float = COVERAGE) -> tuple:
    """The coordinates to search: the lateral pair unless the contact captures at least ``coverage`` of the
    prior laterally, the angle unless it does so in the angle (:func:`captured`); at least the angle.

    Parameters
    ----------
    space : SearchSpace
        The prior in search units (all three coordinates in :attr:`SearchSpace.mixture`).
    capture : dict
        :func:`capture_ranges`, mm and deg.
    coverage : float
        In (0, 1], default :data:`COVERAGE`.

    Returns
    -------
    tuple of str
        Names of :data:`SEARCH_DIMS`, in its order.
    """
    if isinstance(coverage, bool) or not isinstance(coverage, (int, float)) or not 0 < coverage <= 1:
        raise ValueError(f"coverage must be in (0, 1], got {coverage!r}")
    share = captured(space, capture)
    dims = SEARCH_DIMS[:2] if share["lateral"] < coverage else ()
    return dims + ("angle_deg",) if share["angle"] < coverage or not dims else dims


#: Time step (s) of the searcher's path; the command is interpolated between its samples.
SEARCH_DT = 0.01
#: Detection radius (search units) given to the spiral search: about the angular window of the slots.
SPIRAL_RADIUS = 1.0


class SearchPath:
    """The searcher's path from the prior's mean over the space's searched coordinates (:attr:`SearchSpace.dims`),
    one sample every :data:`SEARCH_DT` s.

    ``"ergodic"``: the :class:`~pitrepro.search.ErgodicController` is stepped on demand (a trial that finds the
    initial pose early never computes the rest); ``"sampling"`` / ``"spiral"``: the baselines' paths, computed
    at once for ``duration``; all three on :attr:`SearchSpace.searched` within its :attr:`bounds`.  :meth:`at`
    returns sample ``i`` in all three search coordinates (:meth:`SearchSpace.full`); :attr:`samples` those
    computed so far, :attr:`searched_samples` the same in the searched coordinates.
    """

    def __init__(self, space: SearchSpace, method: str, duration: float, speed: float, rng: np.random.Generator,
                 n_basis: int = 10):
        from pitrepro.search import ErgodicController, default_bounds, sampling_trajectory, spiral_trajectory

        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method
        self.space = space
        self.n = int(math.ceil(duration / SEARCH_DT)) + 1
        searched = space.searched
        start = searched.mean()
        self.bounds = default_bounds(searched)  #: (2, len(dims)) box of the searched coordinates
        self.controller = None
        if method == "ergodic":
            self.controller = ErgodicController(searched, self.bounds, n_basis=n_basis, max_speed=speed,
                                                dt=SEARCH_DT)
            self._samples = [start]
        elif method == "sampling":
            self._samples = list(sampling_trajectory(searched, start, self.n - 1, speed, SEARCH_DT, rng,
                                                     self.bounds))
        else:
            self._samples = list(spiral_trajectory(searched, SPIRAL_RADIUS, start, self.n - 1, speed,
                                                   SEARCH_DT, self.bounds))
        self._all = space.dims == SEARCH_DIMS

    def at(self, i: int) -> np.ndarray:
        """Sample ``i`` (held at the last one beyond the duration) in all three search coordinates, shape (3,)."""
        i = min(int(i), self.n - 1)
        while len(self._samples) <= i:
            x = self._samples[-1]
            self._samples.append(x + self.controller.step(x) * SEARCH_DT)
        return self._samples[i] if self._all else self.space.full(self._samples[i])

    @property
    def searched_samples(self) -> np.ndarray:
        """The samples computed so far in the searched coordinates, shape (m, len(dims))."""
        return np.array(self._samples)

    @property
    def samples(self) -> np.ndarray:
        """The samples computed so far in all three search coordinates, shape (m, 3)."""
        return np.array([self.at(i) for i in range(len(self._samples))])


def search_path(space: SearchSpace, method: str, duration: float, speed: float, rng: np.random.Generator,
                n_basis: int = 10) -> np.ndarray:
    """The whole searcher's path over ``duration`` s in all three search coordinates, ``(n, 3)``
    (see :class:`SearchPath`)."""
    path = SearchPath(space, method, duration, speed, rng, n_basis)
    path.at(path.n - 1)
    return path.samples
