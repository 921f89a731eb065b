"""Gaussian mixture model of the initial-pose distribution (Sec. IV), in d = 1 ... 6 dimensions.

The mixture ``p(x) = sum_m w_m N(x; mu_m, Sigma_m)`` is the input of the ergodic controller and of the
baselines.  :meth:`GaussianMixture.transformed` moves it rigidly, as the paper does with
``T_a T_b T_a^-1`` after registering the point clouds (Sec. IV); its docstring states the coordinate convention
of a pose prior (position, then object-frame angles for d = 4, 5 or the rotation vector ``2 log q`` for d = 6).
"""

from dataclasses import dataclass

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.checks import finite_rows

#: Dimensions handled by :mod:`pitrepro.search`.
MAX_DIM = 6
#: Tolerance on ``sum(weights) == 1`` and on the symmetry of the covariances.
_TOL = 1e-8


def check_dim(d: int) -> int:
    """Return ``d`` as an int, or raise ``ValueError`` when it is outside 1 ... 6."""
    if int(d) != d or not 1 <= d <= MAX_DIM:
        raise ValueError(f"dimension d must be an integer in 1..{MAX_DIM}, got {d}")
    return int(d)


def check_points(x, d: int, name: str = "x") -> np.ndarray:
    """``x`` as a float array of shape ``(d,)`` or ``(N, d)``; ``ValueError`` on a wrong shape or NaN/inf."""
    return finite_rows(x, d, name)


@dataclass(frozen=True, init=False, eq=False)
class GaussianMixture:
    """Mixture of ``M`` Gaussians in ``d`` dimensions.

    Parameters
    ----------
    weights : array-like, shape (M,)
        Non-negative mixing weights summing to 1.
    means : array-like, shape (M, d)
    covariances : array-like, shape (M, d, d)
        Symmetric positive definite covariance matrices.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __init__(self, weights, means, covariances):
        w = np.atleast_1d(np.asarray(weights, dtype=float))
        mu = np.asarray(means, dtype=float)
        cov = np.asarray(covariances, dtype=float)
        if w.ndim != 1 or w.size == 0:
            raise ValueError(f"weights must have shape (M,) with M >= 1, got {w.shape}")
        if mu.ndim != 2 or mu.shape[0] != w.size:
            raise ValueError(f"means must have shape ({w.size}, d), got {mu.shape}")
        d = check_dim(mu.shape[1])
        if cov.shape != (w.size, d, d):
            raise ValueError(f"covariances must have shape ({w.size}, {d}, {d}), got {cov.shape}")
        for name, a in (("weights", w), ("means", mu), ("covariances", cov)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contain NaN or inf")
        if np.any(w < 0) or abs(w.sum() - 1.0) > _TOL:
            raise ValueError(f"weights must be non-negative and sum to 1, got sum {w.sum():.12g}")
        scale = np.maximum(np.abs(cov).max(axis=(1, 2)), 1e-300)
        if np.any(np.abs(cov - cov.transpose(0, 2, 1)).max(axis=(1, 2)) > _TOL * scale):
            raise ValueError("covariances must be symmetric")
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise ValueError("covariances must be positive definite") from None
        for name, a in (("weights", w), ("means", mu), ("covariances", cov), ("_chol", chol)):
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def d(self) -> int:
        """Dimension of the space."""
        return self.means.shape[1]

    @property
    def n_components(self) -> int:
        """Number of components ``M``."""
        return self.weights.size

    def mean(self) -> np.ndarray:
        """Mixture mean ``sum_m w_m mu_m``, shape (d,)."""
        return self.weights @ self.means

    def covariance(self) -> np.ndarray:
        """Mixture covariance ``sum_m w_m (Sigma_m + mu_m mu_m^T) - mu mu^T``, shape (d, d)."""
        mu = self.mean()
        second = np.einsum("m,mij->ij", self.weights, self.covariances + self.means[:, :, None] * self.means[:, None, :])
        return second - np.outer(mu, mu)

    def pdf(self, x) -> np.ndarray:
        """Density ``p(x) = sum_m w_m N(x; mu_m, Sigma_m)``.

        Parameters
        ----------
        x : array-like, shape (d,) or (N, d)

        Returns
        -------
        float or ndarray, shape (N,)
        """
        x = check_points(x, self.d)
        pts = np.atleast_2d(x)
        # whitened offsets z = L_m^-1 (x - mu_m), shape (M, N, d)
        diff = pts[None, :, :] - self.means[:, None, :]
        z = np.linalg.solve(self._chol[:, None, :, :], diff[..., None])[..., 0]
        # log N = -1/2 |z|^2 - sum log diag L - d/2 log 2 pi
        log_norm = np.log(np.diagonal(self._chol, axis1=1, axis2=2)).sum(axis=1) + 0.5 * self.d * np.log(2 * np.pi)
        values = self.weights @ np.exp(-0.5 * (z**2).sum(axis=2) - log_norm[:, None])
        return values if x.ndim == 2 else float(values[0])

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` points, shape (n, d): component ``m ~ Cat(w)``, then ``x = mu_m + L_m z``, ``z ~ N(0, I)``."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        if int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n}")
        comp = rng.choice(self.n_components, size=int(n), p=self.weights)
        z = rng.standard_normal((int(n), self.d))
        return self.means[comp] + np.einsum("nij,nj->ni", self._chol[comp], z)

    def transformed(self, T, orientation: str = "auto") -> "GaussianMixture":
        """Mixture of the poses moved by the rigid transform ``T`` (the paper's ``T_a T_b T_a^-1``, Sec. IV).

        The coordinates of a pose prior (the convention of :mod:`pitrepro.search` and :mod:`pitrepro.vision`):

        - d = 2: a planar position ``(x, y)``; ``T`` of shape (3, 3).
        - d = 3: a position ``p``; ``T`` of shape (4, 4) for this and every larger d.
        - d = 4, 5: ``p`` and one or two angles about axes of the object's own frame (e.g. the rotation about
          the bulb's axis relative to a reference orientation).  A rigid motion of the object moves its frame
          and leaves such angles alone (``orientation="object"``); the caller moves the reference orientation.
        - d = 6: ``p`` and the rotation vector ``r = 2 log(q)`` of the world orientation ``q``
          (``orientation="rotation_vector"``, the default for d = 6).  A pose ``(p, R)`` moves to
          ``(R_T p + t, R_T R)``: each mean exactly, ``r' = log(R_T exp(r))``, and each covariance to first
          order, ``Sigma' = A Sigma A^T`` with ``A = blockdiag(R_T, J_l(r')^-1 R_T J_l(r))`` (``J_l`` the left
          Jacobian of SO(3), :func:`left_jacobian`).  This composes exactly:
          ``g.transformed(T1).transformed(T2) == g.transformed(T2 @ T1)``.  The coordinates are only meaningful
          while a component stays clear of the cut at ``|r| = pi``.

        Parameters
        ----------
        T : array_like, shape (3, 3) for d = 2, else (4, 4)
            Homogeneous rigid transform (rotation ``R_T``, translation ``t``).
        orientation : {"auto", "object", "rotation_vector"}
            How the coordinates after the position move: ``"auto"`` is ``"rotation_vector"`` for d = 6 and
            ``"object"`` for d = 4, 5.
        """
        T = np.asarray(T, dtype=float)
        if self.d == 1:
            raise ValueError("a rigid transform of the positional part needs d >= 2")
        if orientation not in ("auto", "object", "rotation_vector"):
            raise ValueError(f"orientation must be 'auto', 'object' or 'rotation_vector', got {orientation!r}")
        if orientation == "auto":
            orientation = "rotation_vector" if self.d == 6 else "object"
        if orientation == "rotation_vector" and self.d != 6:
            raise ValueError(f"rotation-vector coordinates need d = 6 (position + rotation vector), got d = {self.d}")
        n = 2 if self.d == 2 else 3
        if T.shape != (n + 1, n + 1) or not np.all(np.isfinite(T)):
            raise ValueError(f"T must be a finite homogeneous matrix of shape ({n + 1}, {n + 1}), got {T.shape}")
        R, p = T[:n, :n], T[:n, n]
        if not np.allclose(T[n], np.eye(n + 1)[n], atol=1e-9):
            raise ValueError("the last row of T must be (0, ..., 0, 1)")
        if not np.allclose(R.T @ R, np.eye(n), atol=1e-6) or np.linalg.det(R) <= 0:
            raise ValueError("the rotation part of T must be orthonormal with determinant +1")
        A = np.tile(np.eye(self.d), (self.n_components, 1, 1))
        A[:, :n, :n] = R
        means = self.means.copy()
        means[:, :n] = self.means[:, :n] @ R.T + p
        if orientation == "rotation_vector":
            r = self.means[:, 3:]
            q_T = Q.quaternion_from_matrix(R)
            r_new = Q.to_rotation_vector(Q.multiply(np.tile(q_T, (self.n_components, 1)), Q.from_rotation_vector(r)))
            means[:, 3:] = r_new
            A[:, 3:, 3:] = np.linalg.solve(left_jacobian(r_new), R @ left_jacobian(r))
        covariances = A @ self.covariances @ A.transpose(0, 2, 1)
        return GaussianMixture(self.weights, means, 0.5 * (covariances + covariances.transpose(0, 2, 1)))


left_jacobian = Q.left_jacobian  # kept importable from here


def default_bounds(distribution: GaussianMixture, n_std: float = 4.0) -> np.ndarray:
    """Axis-aligned box covering every component to ``n_std`` standard deviations, shape (2, d).

    The lower corner is ``min_m (mu_m - n_std sigma_m)`` and the upper one ``max_m (mu_m + n_std sigma_m)``,
    with ``sigma_m`` the marginal standard deviations; at ``n_std = 4`` less than 1e-4 of each marginal lies
    outside, so the closed-form (whole-space) Fourier coefficients are those of the box.
    """
    if not n_std > 0:
        raise ValueError(f"n_std must be positive, got {n_std}")
    sigma = np.sqrt(np.diagonal(distribution.covariances, axis1=1, axis2=2))
    return np.stack([(distribution.means - n_std * sigma).min(axis=0), (distribution.means + n_std * sigma).max(axis=0)])


def check_bounds(bounds, d: int) -> np.ndarray:
    """``bounds`` as a float array of shape (2, d) with ``lower < upper``; otherwise ``ValueError``."""
    b = np.asarray(bounds, dtype=float)
    if b.shape != (2, d):
        raise ValueError(f"bounds must have shape (2, {d}) (lower and upper corner), got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError("bounds contain NaN or inf")
    if np.any(b[0] >= b[1]):
        raise ValueError(f"bounds need lower < upper in every dimension, got lower {b[0]} and upper {b[1]}")
    return b
