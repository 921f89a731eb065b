"""Small dense linear algebra for the compiled per-period kernels (:mod:`pitrepro._jit`), written out.

The controller's refresh of the task inertia and the null space (:mod:`pitrepro.control`) and the damped
least-squares IK (:mod:`pitrepro.sim.kinematics`) solve symmetric positive definite systems of size 6 or 7. Done
in the kernel itself they need no LAPACK call (whose Python wrappers cost more than the arithmetic at this size),
and their numbers do not depend on the BLAS/LAPACK build numpy or scipy was linked against.
"""

import math

from pitrepro._jit import kernel


@kernel
def cholesky(A, L) -> bool:
    """Lower Cholesky factor ``L`` of the symmetric ``A = L Lᵀ`` (its lower triangle is read); False when a pivot
    is not positive and finite (``A`` not positive definite, or NaN)."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not (d > 0.0 and math.isfinite(d)):
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel
def cholesky_solve(L, B, X):
    """``X = (L Lᵀ)⁻¹ B`` for the Cholesky factor ``L`` (n, n) and ``B`` (n, m): forward then back substitution."""
    n, m = B.shape
    for c in range(m):
        for i in range(n):  # L y = b
            v = B[i, c]
            for k in range(i):
                v -= L[i, k] * X[k, c]
            X[i, c] = v / L[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = y
            v = X[i, c]
            for k in range(i + 1, n):
                v -= L[k, i] * X[k, c]
            X[i, c] = v / L[i, i]


@kernel
def damped_gram(J, damping, out):
    """``out (r, r) = J Jᵀ + damping I`` for ``J (r, n)``: the matrix of a damped least-squares step."""
    r, n = J.shape
    for i in range(r):
        for j in range(r):
            v = damping if i == j else 0.0
            for k in range(n):
                v += J[i, k] * J[j, k]
            out[i, j] = v

