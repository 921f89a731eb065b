"""Tensor-train path for d >= 4 (Shetty, Silverio & Calinon 2022, [24]), built on ``teneva``.

A tensor train (TT) stores a ``K^d`` array as cores ``G_i`` of shape ``(r_{i-1}, K, r_i)`` with
``A[k_1, ..., k_d] = G_1[:, k_1, :] ... G_d[:, k_d, :]``; contracting it with a rank-1 tensor
``v_1 x ... x v_d`` costs ``O(d K r^2)`` instead of ``O(K^d)``.

- :func:`tt_coefficients`: TT-cross ([24], Sec. IV; ``teneva.cross``) of the closed-form coefficients
  ``phi_k`` of :func:`~pitrepro.search.basis.gmm_coefficients`, started from the exact rank-``M`` train of the
  same mixture with diagonal covariances, then rounded.
- :class:`TTState`: the controller state ``S = C - t phi`` as a train, with the visited points since the last
  rounding kept as a buffer; ``B(x)`` is the contraction of ``Lambda * S`` (and of the buffer) with the rank-1
  gradient of the basis at ``x``.
"""

import numpy as np
import teneva

from pitrepro.search.basis import frequencies, normalisers, sign_reflections
from pitrepro.search.gmm import GaussianMixture


def _coefficient_function(distribution: GaussianMixture, bounds, n_basis: int):
    """``I -> phi_I`` for a batch of multi-indices ``I`` of shape (n, d) (the closed form of gmm_coefficients)."""
    d = distribution.d
    signs = sign_reflections(d)
    omega, norm = frequencies(bounds, n_basis), normalisers(bounds, n_basis)
    offset = distribution.means - bounds[0]
    dims = np.arange(d)
    w_m, cov = distribution.weights, distribution.covariances

    def f(I):
        w = omega[dims, I]  # (n, d)
        ws = (w[:, None, :] * signs[None]).reshape(-1, d)  # sign-reflected frequencies, (n S, d)
        phase = ws @ offset.T  # omega_s . (mu_m - L), (n S, M)
        quad = np.einsum("pd,mpd->pm", ws, ws @ cov)  # omega_s^T Sigma_m omega_s via one batched product
        terms = (np.cos(phase) * np.exp(-0.5 * quad)).reshape(I.shape[0], signs.shape[0], -1).mean(axis=1)
        return (terms @ w_m) * norm[dims, I].prod(axis=1)

    return f


def _diagonal_train(distribution: GaussianMixture, bounds, n_basis: int) -> list[np.ndarray]:
    """Exact rank-``M`` train of the coefficients of the mixture with the covariances' diagonals only.

    With ``Sigma_m`` diagonal each component factorises: ``prod_i cos(omega_i (mu_i - L_i)) exp(-omega_i^2
    sigma_i^2 / 2) / sqrt(h)``, so the mixture is a sum of ``M`` rank-1 terms (block-diagonal cores).
    """
    d, M = distribution.d, distribution.n_components
    omega, norm = frequencies(bounds, n_basis), normalisers(bounds, n_basis)
    cores = []
    for i in range(d):
        var = distribution.covariances[:, i, i]
        mu = distribution.means[:, i] - bounds[0, i]
        v = np.cos(omega[i] * mu[:, None]) * np.exp(-0.5 * omega[i] ** 2 * var[:, None]) * norm[i]  # (M, K)
        if d == 1:
            cores.append((distribution.weights @ v)[None, :, None])
        elif i == 0:
            cores.append((v * distribution.weights[:, None]).T[None])
        elif i == d - 1:
            cores.append(v[:, :, None])
        else:
            cores.append(np.einsum("mk,mn->mkn", v, np.eye(M)))
    return cores


def tt_coefficients(distribution: GaussianMixture, bounds, n_basis: int, tol: float = 1e-5, sweeps: int = 8,
                    round_tol: float = 1e-6, info: dict | None = None) -> list[np.ndarray]:
    """Fourier coefficients ``phi_k`` of a mixture as a tensor train (TT-cross of the closed form).

    Parameters
    ----------
    distribution : GaussianMixture
    bounds : ndarray, shape (2, d)
    n_basis : int
    tol : float
        Stopping tolerance of ``teneva.cross`` (relative change between sweeps).
    sweeps : int
        Maximum number of sweeps.
    round_tol : float
        Relative accuracy of the final rounding (``teneva.truncate``).
    info : dict, optional
        Filled by ``teneva.cross`` (number of evaluations ``m``, sweeps, stop reason).

    Returns
    -------
    list of ndarray
        Cores of shapes ``(r_{i-1}, K, r_i)``.
    """
    f = _coefficient_function(distribution, bounds, n_basis)
    start = _diagonal_train(distribution, bounds, n_basis)
    info = {} if info is None else info
    cores = teneva.cross(f, start, e=tol, nswp=sweeps, dr_min=1, dr_max=2, info=info)
    return teneva.truncate(cores, round_tol)


def lambda_train(d: int, n_basis: int, tol: float = 1e-6) -> list[np.ndarray]:
    """``Lambda_k = (1 + |k|^2)^(-(d+1)/2)`` as a rounded tensor train (TT-cross of the formula)."""
    f = lambda I: (1.0 + (I.astype(float) ** 2).sum(axis=1)) ** (-(d + 1) / 2)  # noqa: E731
    cores = teneva.cross(f, teneva.rand([n_basis] * d, 2, seed=0), e=tol, nswp=10, dr_min=1, dr_max=2)
    return teneva.truncate(cores, tol)


def contract_gradient(cores: list[np.ndarray], a: np.ndarray, da: np.ndarray) -> np.ndarray:
    """``B_i = <A, v_1 x ... x v_i' x ... x v_d>`` for a train ``A`` and a batch of rank-1 factors.

    Parameters
    ----------
    cores : list of ndarray, shapes (r_{i-1}, K, r_i)
    a, da : ndarray, shape (n, d, K)
        Factors ``v_i`` and the replacements ``v_i'`` (derivatives) of dimension ``i``.

    Returns
    -------
    ndarray, shape (n, d)
        Sum over the batch is left to the caller.
    """
    n, d, _ = a.shape
    g = [np.einsum("akb,nk->nab", G, a[:, i]) for i, G in enumerate(cores)]  # core i contracted with v_i
    dg = [np.einsum("akb,nk->nab", G, da[:, i]) for i, G in enumerate(cores)]  # ... with v_i'
    left = [np.ones((n, 1, 1))]  # prefix products g_1 ... g_{i-1}
    for i in range(d - 1):
        left.append(left[-1] @ g[i])
    right = np.ones((n, 1, 1))  # suffix product g_{i+1} ... g_d
    out = np.empty((n, d))
    for i in range(d - 1, -1, -1):
        out[:, i] = (left[i] @ dg[i] @ right)[:, 0, 0]
        right = g[i] @ right
    return out


def contract_weighted_gradient(S: list[np.ndarray], lam: list[np.ndarray], a: np.ndarray, da: np.ndarray) -> np.ndarray:
    """``B_i = <Lambda * S, v_1 x ... x v_i' x ... x v_d>`` for two trains ``S``, ``Lambda`` and one point.

    Left sweep ``L_{i+1}[b, e] = sum L_i[a, c] S_i[a, k, b] Lambda_i[c, k, e] v_i[k]``, the same sweep from the
    right, and ``B_i`` with ``v_i'`` in the middle: ``O(d K r_S r_L (r_S + r_L))`` operations.

    Parameters
    ----------
    S, lam : list of ndarray, shapes (r_{i-1}, K, r_i)
    a, da : ndarray, shape (d, K)

    Returns
    -------
    ndarray, shape (d,)
    """
    d = len(S)
    left, halves = [np.ones((1, 1))], []
    for i in range(d):  # left sweep, keeping T_i[c, k, b] = sum_a L_i[a, c] S_i[a, k, b]
        T = np.tensordot(left[i], S[i], axes=([0], [0]))
        halves.append(T)
        left.append(np.tensordot(T * a[i][None, :, None], lam[i], axes=([0, 1], [0, 1])))
    right = np.ones((1, 1))
    out = np.empty(d)
    for i in range(d - 1, -1, -1):  # right sweep with the derivative factor of dimension i in the middle
        U = np.tensordot(lam[i], right, axes=([2], [1]))  # (c, k, b)
        out[i] = np.tensordot(halves[i] * da[i][None, :, None], U, axes=([0, 1, 2], [0, 1, 2]))
        V = np.tensordot(S[i], right, axes=([2], [0])) * a[i][None, :, None]  # (a, k, e)
        right = np.tensordot(V, lam[i], axes=([1, 2], [1, 2]))  # (a, c)
    return out


def _cp_train(A: np.ndarray) -> list[np.ndarray]:
    """``sum_n a_{n,1} x ... x a_{n,d}`` as a train with diagonal cores of rank n; ``A`` of shape (n, d, K)."""
    n, d, _ = A.shape
    if d == 1:
        return [A[:, 0, :].sum(axis=0)[None, :, None]]
    cores = [A[:, 0, :].T[None]]
    for i in range(1, d - 1):
        cores.append(np.einsum("nk,nm->nkm", A[:, i, :], np.eye(n)))
    cores.append(A[:, d - 1, :][:, :, None])
    return cores


class TTState:
    """Running ``S = C - t phi`` of the ergodic controller as a tensor train plus a buffer of recent points.

    Between roundings ``S_true = S_tt + sum_{y in buffer} f(y) - b phi`` (``b`` points in the buffer); every
    ``fold_every`` steps the buffer is folded in, ``S_tt <- round(S_tt + CP(buffer) - b phi)``
    (``teneva.truncate`` with ``round_tol`` and the cap ``rank_max``).  ``B(x)`` is assembled from the weighted
    contraction of ``S_tt`` (:func:`contract_weighted_gradient`), the buffer kernel ``<Lambda, f(y) * grad
    f(x)>`` and ``-b <Lambda * phi, grad f(x)>``.
    """

    def __init__(self, distribution: GaussianMixture, bounds, n_basis: int, options):
        self.options = options
        self.d, self.K = distribution.d, n_basis
        self.phi = tt_coefficients(distribution, bounds, n_basis, tol=options.cross_tol, sweeps=options.cross_sweeps)
        self.lam = lambda_train(self.d, n_basis)
        self.P = teneva.truncate(teneva.mul(self.lam, self.phi), 1e-8)  # Lambda * phi
        self.S = None  # zero train
        self.buffer = np.empty((options.fold_every, self.d, n_basis))
        self.b = 0

    def _fold(self):
        scaled = [G.copy() for G in self.phi]
        scaled[0] = -float(self.b) * scaled[0]
        update = teneva.add(_cp_train(self.buffer[: self.b]), scaled)  # CP(buffer) - b phi
        total = update if self.S is None else teneva.add(self.S, update)
        self.S = teneva.truncate(total, self.options.round_tol, self.options.rank_max)
        self.b = 0

    def gradient(self, a: np.ndarray, da: np.ndarray) -> np.ndarray:
        """``B(x)`` for the current state; ``a``, ``da``: basis factors at ``x``, shape (d, K)."""
        B = -self.b * contract_gradient(self.P, a[None], da[None])[0]
        if self.S is not None:
            B += contract_weighted_gradient(self.S, self.lam, a, da)
        if self.b:
            A = self.buffer[: self.b]
            B += contract_gradient(self.lam, A * a, A * da).sum(axis=0)
        return B

    def add_and_gradient(self, a: np.ndarray, da: np.ndarray) -> np.ndarray:
        """Add the point with basis factors ``a`` to ``S`` and return ``B`` at that point."""
        if self.b == self.options.fold_every:
            self._fold()
        self.buffer[self.b] = a
        self.b += 1
        return self.gradient(a, da)
