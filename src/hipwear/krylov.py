"""Right-preconditioned restarted GMRES (generic linear algebra, no physics).

Why not ``scipy.sparse.linalg.gmres``: SciPy's GMRES preconditions from the left and stops on
the preconditioned residual, scaled by ``‖M⁻¹b‖``; each call also spends one preconditioner
solve on ``‖M⁻¹b‖``, a second on the same vector to start the Arnoldi basis, and one product
with ``A`` for the true residual at the end. In the EHL Newton steps a call takes about three
iterations, so those extras were a third of the Krylov work, and the stopping test overshot
the requested tolerance by 3–10× in the true residual (measured at 64², session 5).

Here the Arnoldi process runs on ``A M⁻¹`` (right preconditioning), so the least-squares
residual that GMRES minimises is the true residual ``‖b − A x‖`` (in exact arithmetic) and the
stopping test ``‖b − A x‖ ≤ rtol ‖b‖`` means what it says. The preconditioned basis vectors
``z_k = M⁻¹ v_k`` are kept (flexible GMRES form), so ``x = Z y`` needs no further solve. Per
iteration: one product with ``A`` and one preconditioner solve; nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["GmresResult", "gmres", "norm2"]


@dataclass(frozen=True, eq=False)
class GmresResult:
    x: np.ndarray
    converged: bool
    iterations: int  # Arnoldi steps, all restarts together (= products with A and solves)
    residual: float  # ‖b − A x‖ / ‖b‖ as estimated by the Givens recurrence
    history: tuple  # relative residual estimate after each iteration


def norm2(x: np.ndarray) -> float:
    """‖x‖₂ of a real array, computed as ``numpy.linalg.norm`` computes it (the square root of
    ``x·x`` over the array flattened in memory order, so equal bit for bit) without its
    Python wrapper: the Newton and Krylov loops take a few dozen norms per EHL step, and at
    64² the wrapper was ≈ 2 % of a step (session 28)."""
    x = x.ravel(order="K")
    return math.sqrt(float(x.dot(x)))


def gmres(
    matvec: Callable[[np.ndarray], np.ndarray],
    b: np.ndarray,
    psolve: Callable[[np.ndarray], np.ndarray] | None = None,
    rtol: float = 1e-6,
    restart: int = 60,
    maxiter: int = 200,
) -> GmresResult:
    """Solve ``A x = b`` from ``x₀ = 0`` by GMRES(restart), right-preconditioned by ``psolve``
    (``psolve(v) ≈ A⁻¹ v``), until ``‖b − A x‖ ≤ rtol ‖b‖`` or ``maxiter`` iterations.

    Modified Gram–Schmidt Arnoldi with Givens rotations (Saad, Iterative Methods for Sparse
    Linear Systems, 2nd ed., Alg. 6.9 and 9.5). At a restart the true residual is recomputed
    (one extra product). A happy breakdown (the Krylov space is invariant) ends the solve
    with the exact solution of the projected problem.
    """
    if not (rtol > 0 and math.isfinite(rtol)):
        raise ValueError(f"gmres: rtol = {rtol!r}; must be a finite positive number")
    if restart < 1 or maxiter < 1:
        raise ValueError(f"gmres: restart = {restart}, maxiter = {maxiter}; both must be ≥ 1")
    b = np.asarray(b, float)
    n = b.shape[0]
    psolve = psolve or (lambda v: v)
    x = np.zeros(n)
    beta = norm2(b)
    if beta == 0.0:
        return GmresResult(x, True, 0, 0.0, ())
    target = rtol * beta
    m = min(restart, n)
    # the bases grow as the iterations need them (most solves take a few): allocating all
    # m + 1 rows up front made every call fault in fresh pages, ≈ 0.1 ms a call at 64²
    # against a few iterations' work (session 28)
    cap = min(m, _FIRST_ROWS)
    v = np.empty((cap + 1, n))
    z = np.empty((cap, n))
    h = np.zeros((m + 1, m))
    cs = np.zeros(m)
    sn = np.zeros(m)
    g = np.zeros(m + 1)
    history: list[float] = []
    its = 0
    r = b
    r_norm = beta
    while True:
        v[0] = r / r_norm
        g[:] = 0.0
        g[0] = r_norm
        k_used = 0
        done = False
        its_bad = False
        for k in range(m):
            if k == cap:
                cap = min(m, 2 * cap)
                v, z = _grown(v, cap + 1, k + 1), _grown(z, cap, k)
            z[k] = psolve(v[k])
            w = matvec(z[k])
            its += 1
            w_norm0 = norm2(w)
            for i in range(k + 1):  # modified Gram–Schmidt
                h[i, k] = float(np.dot(v[i], w))
                w -= h[i, k] * v[i]
            h_next = norm2(w)
            if not (math.isfinite(h_next) and math.isfinite(w_norm0)):
                # a non-finite product or preconditioner solve: stop, not converged, with
                # the iterate of the steps before
                its_bad = True
                break
            h[k + 1, k] = h_next
            breakdown = h_next <= 1e-14 * max(w_norm0, 1e-300)
            if not breakdown:
                v[k + 1] = w / h_next
            for i in range(k):  # the rotations so far, applied to the new column
                t = cs[i] * h[i, k] + sn[i] * h[i + 1, k]
                h[i + 1, k] = -sn[i] * h[i, k] + cs[i] * h[i + 1, k]
                h[i, k] = t
            rho = math.hypot(h[k, k], h[k + 1, k])
            if rho == 0.0:  # A z_k = 0 in the current basis: singular, nothing to gain
                breakdown = True
                # the rotation that moves g[k] on to g[k + 1]: the estimate stays the
                # residual before this column (y_k = 0), not 0 (which claimed convergence
                # with a zero preconditioner, session 23)
                cs[k], sn[k] = 0.0, 1.0
            else:
                cs[k], sn[k] = h[k, k] / rho, h[k + 1, k] / rho
            h[k, k] = rho
            h[k + 1, k] = 0.0
            g[k + 1] = -sn[k] * g[k]
            g[k] = cs[k] * g[k]
            k_used = k + 1
            history.append(abs(g[k + 1]) / beta)
            if abs(g[k + 1]) <= target or breakdown or its >= maxiter:
                done = True
                break
        # x += Z y with H y = g (upper triangular, k_used × k_used)
        x += _back_substitute(h, g, k_used) @ z[:k_used]
        if its_bad:
            return GmresResult(x, False, its, history[-1] if history else 1.0,
                               tuple(history))
        if done:
            est = history[-1]
            return GmresResult(x, est * beta <= target, its, est, tuple(history))
        r = b - matvec(x)
        r_norm = norm2(r)
        if r_norm <= target:
            return GmresResult(x, True, its, r_norm / beta, tuple(history))


_FIRST_ROWS = 8  # basis rows allocated at first (then doubled up to the restart length)


def _grown(a: np.ndarray, rows: int, used: int) -> np.ndarray:
    """``a`` with room for ``rows`` rows, its first ``used`` rows copied."""
    out = np.empty((rows, a.shape[1]))
    out[:used] = a[:used]
    return out


def _back_substitute(h: np.ndarray, g: np.ndarray, k: int) -> np.ndarray:
    """y with H[:k, :k] y = g[:k], H upper triangular after the Givens rotations."""
    y = np.zeros(k)
    for i in range(k - 1, -1, -1):
        if h[i, i] != 0.0:
            y[i] = (g[i] - float(np.dot(h[i, i + 1:k], y[i + 1:]))) / h[i, i]
    return y
