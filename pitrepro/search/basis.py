"""Cosine Fourier basis on a box, closed-form coefficients of a Gaussian mixture and the ergodic metric.

Mathew & Mezic 2011 ([23] in the paper), Sec. 2-3: on the box ``[L, U]`` (side lengths ``l = U - L``) the basis
functions are products of one-dimensional cosines,

    f_k(x) = prod_i phi_{k_i}(x_i),   phi_k(x) = cos(k pi (x - L) / l) / sqrt(h_k),   h_0 = l, h_k = l / 2,

``k = (k_1, ..., k_d)`` with ``0 <= k_i < K`` (``K = n_basis``), which makes them orthonormal on the box.  The
ergodic metric of a trajectory ``x(t)`` with time-averaged coefficients ``c_k`` against a distribution with
coefficients ``phi_k`` is

    epsilon = sum_k Lambda_k (c_k - phi_k)^2,   Lambda_k = (1 + |k|^2)^(-(d + 1) / 2).

Everything is separable: a point's basis values are the outer product of ``d`` vectors of length ``K``
(:func:`basis_1d`), which is what the dense and the tensor-train controllers exploit.
"""

import itertools

import numpy as np

from pitrepro.search.gmm import GaussianMixture, check_bounds, check_dim, check_points


def check_n_basis(n_basis) -> int:
    """``n_basis`` as an int >= 2, else ``ValueError``."""
    if int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2, got {n_basis}")
    return int(n_basis)


def frequencies(bounds, n_basis: int) -> np.ndarray:
    """Angular frequencies ``omega_{i,k} = k pi / l_i``, shape (d, K)."""
    lengths = bounds[1] - bounds[0]
    return np.pi * np.arange(n_basis)[None, :] / lengths[:, None]


def normalisers(bounds, n_basis: int) -> np.ndarray:
    """``1 / sqrt(h_k)`` per dimension, shape (d, K): ``h_0 = l_i``, ``h_k = l_i / 2`` (orthonormal basis)."""
    lengths = bounds[1] - bounds[0]
    h = np.full((lengths.size, n_basis), 0.5) * lengths[:, None]
    h[:, 0] = lengths
    return 1.0 / np.sqrt(h)


def basis_1d(x, bounds, n_basis: int, derivative: bool = False):
    """One-dimensional factors ``phi_k(x_i)`` (and ``phi_k'(x_i)``) of the basis at points ``x``.

    Parameters
    ----------
    x : ndarray, shape (d,) or (N, d)
    bounds : ndarray, shape (2, d)
    n_basis : int

    Returns
    -------
    values : ndarray, shape (..., d, K)
        ``cos(omega_k (x_i - L_i)) / sqrt(h_k)``.
    derivatives : ndarray, shape (..., d, K), only when ``derivative``
        ``-omega_k sin(omega_k (x_i - L_i)) / sqrt(h_k)``.
    """
    omega = frequencies(bounds, n_basis)
    norm = normalisers(bounds, n_basis)
    phase = omega * (np.asarray(x)[..., :, None] - bounds[0][:, None])  # omega_k (x_i - L_i)
    values = norm * np.cos(phase)
    if not derivative:
        return values
    return values, -omega * norm * np.sin(phase)


def outer_all(factors: np.ndarray) -> np.ndarray:
    """Outer products ``prod_i a_i[k_i]`` of per-dimension factors, shape (N, d, K) -> (N, K, ..., K)."""
    n, d, K = factors.shape
    out = factors[:, 0, :]
    for i in range(1, d):
        out = (out[:, :, None] * factors[:, i, None, :]).reshape(n, -1)  # append dimension i
    return out.reshape((n,) + (K,) * d)


def weights_lambda(d: int, n_basis: int) -> np.ndarray:
    """Metric weights ``Lambda_k = (1 + |k|^2)^(-(d+1)/2)`` ([23], Eq. 15 with s = (d+1)/2), shape (K,)*d."""
    k2 = np.zeros((n_basis,) * d)
    for i in range(d):  # |k|^2 = sum_i k_i^2 by broadcasting
        shape = [1] * d
        shape[i] = n_basis
        k2 = k2 + (np.arange(n_basis) ** 2).reshape(shape)
    return (1.0 + k2) ** (-(d + 1) / 2)


def sign_reflections(d: int) -> np.ndarray:
    """All ``2^(d-1)`` sign vectors ``(1, s_2, ..., s_d)``, ``s_i = +-1``, shape (2^(d-1), d).

    ``prod_i cos(a_i) = 2^-(d-1) sum_s cos(a_1 + s_2 a_2 + ... + s_d a_d)`` needs every one of them; the first
    ``d`` rows of a Hadamard matrix coincide with this set only for d <= 3.
    """
    check_dim(d)
    rest = np.array(list(itertools.product((1.0, -1.0), repeat=d - 1))).reshape(2 ** (d - 1), d - 1)
    return np.hstack([np.ones((rest.shape[0], 1)), rest])


def gmm_coefficients(distribution: GaussianMixture, bounds, n_basis: int, signs: np.ndarray | None = None,
                     chunk: int = 1 << 16) -> np.ndarray:
    """Closed-form Fourier coefficients ``phi_k = int p(x) f_k(x) dx`` of a Gaussian mixture (dense).

    For one component ``N(mu, Sigma)`` and ``omega_s = (omega_{1,k_1}, s_2 omega_{2,k_2}, ...)``:

        int N(x; mu, Sigma) prod_i cos(omega_i (x_i - L_i)) dx
            = 2^-(d-1) sum_s cos(omega_s . (mu - L)) exp(-omega_s^T Sigma omega_s / 2)

    (product-to-sum identity, then the Gaussian characteristic function).  The integral is over the whole space:
    it equals the box integral up to the mass outside the box (negligible for :func:`default_bounds`).

    Parameters
    ----------
    distribution : GaussianMixture
    bounds : array-like, shape (2, d)
    n_basis : int
        ``K``; the result has ``K^d`` entries.
    signs : ndarray, shape (S, d), optional
        Sign vectors of the product-to-sum expansion; default :func:`sign_reflections` (only for tests of wrong
        variants).
    chunk : int
        Multi-indices processed at once (memory bound).

    Returns
    -------
    ndarray, shape (K,)*d
    """
    d = distribution.d
    bounds = check_bounds(bounds, d)
    K = check_n_basis(n_basis)
    signs = sign_reflections(d) if signs is None else np.asarray(signs, dtype=float)
    omega = frequencies(bounds, K)
    norm = normalisers(bounds, K)
    offset = distribution.means - bounds[0]  # mu_m - L, shape (M, d)
    index = np.indices((K,) * d).reshape(d, -1).T  # all multi-indices k, shape (K^d, d)
    out = np.empty(index.shape[0])
    dims = np.arange(d)
    for start in range(0, index.shape[0], chunk):
        k = index[start:start + chunk]
        w = omega[dims, k]  # omega_{i, k_i}, shape (n, d)
        ws = w[:, None, :] * signs[None, :, :]  # sign-reflected frequency vectors, shape (n, S, d)
        phase = np.einsum("nsd,md->nsm", ws, offset)  # omega_s . (mu_m - L)
        quad = np.einsum("nsd,mde,nse->nsm", ws, distribution.covariances, ws)  # omega_s^T Sigma_m omega_s
        terms = np.cos(phase) * np.exp(-0.5 * quad)
        integral = terms.mean(axis=1)  # 2^-(d-1) sum_s (mean over the S = 2^(d-1) sign vectors)
        out[start:start + chunk] = (integral @ distribution.weights) * norm[dims, k].prod(axis=1)
    return out.reshape((K,) * d)


def trajectory_coefficients(trajectory, bounds, n_basis: int, chunk: int = 256) -> np.ndarray:
    """Time-averaged coefficients ``c_k = 1/T sum_t f_k(x_t)`` of a sampled trajectory, shape (K,)*d."""
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 2 or traj.shape[0] < 1:
        raise ValueError(f"trajectory must have shape (T, d) with T >= 1, got {traj.shape}")
    d = check_dim(traj.shape[1])
    check_points(traj, d, "trajectory")
    bounds = check_bounds(bounds, d)
    K = check_n_basis(n_basis)
    total = np.zeros((K,) * d)
    for start in range(0, traj.shape[0], chunk):
        total += outer_all(basis_1d(traj[start:start + chunk], bounds, K)).sum(axis=0)
    return total / traj.shape[0]


def ergodic_metric(trajectory, distribution: GaussianMixture, bounds, n_basis: int,
                   coefficients: np.ndarray | None = None) -> float:
    """Ergodic metric ``sum_k Lambda_k (c_k - phi_k)^2`` of a trajectory ([23], Eq. 15).

    Parameters
    ----------
    trajectory : array-like, shape (T, d)
        Positions sampled at equal time steps.
    distribution : GaussianMixture
    bounds : array-like, shape (2, d)
    n_basis : int
    coefficients : ndarray, shape (K,)*d, optional
        Precomputed ``phi_k`` of the distribution (saves the closed-form evaluation).
    """
    d = distribution.d
    bounds = check_bounds(bounds, d)
    phi = gmm_coefficients(distribution, bounds, n_basis) if coefficients is None else coefficients
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 2 or traj.shape[1] != d:
        raise ValueError(f"trajectory must have shape (T, {d}), got {traj.shape}")
    c = trajectory_coefficients(traj, bounds, n_basis)
    return float((weights_lambda(d, n_basis) * (c - phi) ** 2).sum())


def ergodic_metric_curve(trajectory, distribution: GaussianMixture, bounds, n_basis: int,
                         n_points: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Ergodic metric of the first ``T_j`` samples at ``n_points`` lengths ``T_j``; returns ``(T_j, epsilon_j)``.

    Uses one running sum of the basis values (cost of a single :func:`trajectory_coefficients`).
    """
    traj = np.asarray(trajectory, dtype=float)
    d = distribution.d
    bounds = check_bounds(bounds, d)
    if traj.ndim != 2 or traj.shape[1] != d or traj.shape[0] < n_points:
        raise ValueError(f"trajectory must have shape (T, {d}) with T >= n_points, got {traj.shape}")
    phi = gmm_coefficients(distribution, bounds, n_basis)
    lam = weights_lambda(d, n_basis)
    ends = np.unique(np.linspace(0, traj.shape[0], n_points + 1).astype(int)[1:])
    total = np.zeros_like(phi)
    values, start = [], 0
    for end in ends:
        total += trajectory_coefficients(traj[start:end], bounds, n_basis) * (end - start)
        values.append(float((lam * (total / end - phi) ** 2).sum()))
        start = end
    return ends, np.array(values)
