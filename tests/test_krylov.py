"""Right-preconditioned GMRES (hipwear.krylov) against direct solves."""

import numpy as np
import pytest
import scipy.linalg as sla

from hipwear.krylov import gmres


def _system(n=120, seed=0, spread=1.0):
    rng = np.random.default_rng(seed)
    # nonsymmetric, eigenvalues around 1 ± spread/2: GMRES converges, not in one step
    a = np.eye(n) + spread * rng.standard_normal((n, n)) / (2 * np.sqrt(n))
    b = rng.standard_normal(n)
    return a, b


@pytest.mark.parametrize("rtol", [1e-3, 1e-8])
def test_the_true_residual_meets_the_tolerance_and_the_estimate_is_the_true_residual(rtol):
    a, b = _system()
    res = gmres(lambda x: a @ x, b, rtol=rtol)
    true = np.linalg.norm(b - a @ res.x) / np.linalg.norm(b)
    assert res.converged
    assert true <= rtol * (1 + 1e-8)
    # right preconditioning: the Givens estimate is the true residual (up to round-off,
    # ~1e-15 relative to ‖b‖ after a few dozen Gram–Schmidt steps)
    assert abs(res.residual - true) <= 1e-12 + 1e-6 * true
    # with the tight tolerance the solution is the direct one to cond(A) × rtol
    if rtol == 1e-8:
        x = np.linalg.solve(a, b)
        assert np.linalg.norm(res.x - x) / np.linalg.norm(x) <= np.linalg.cond(a) * rtol


def test_an_exact_preconditioner_converges_in_one_iteration():
    a, b = _system(spread=3.0)
    lu = sla.lu_factor(a)
    res = gmres(lambda x: a @ x, b, lambda v: sla.lu_solve(lu, v), rtol=1e-10)
    assert res.converged and res.iterations == 1
    np.testing.assert_allclose(res.x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)


def test_a_preconditioner_cuts_the_iterations_and_keeps_the_true_residual():
    # 1-D convection–diffusion (tridiagonal, nonsymmetric) plus a small dense coupling; the
    # tridiagonal part as the preconditioner
    n = 150
    rng = np.random.default_rng(1)
    t = (np.diag(np.full(n, 2.05)) + np.diag(np.full(n - 1, -1.3), -1)
         + np.diag(np.full(n - 1, -0.7), 1))
    a = t + 0.02 * rng.standard_normal((n, n)) / np.sqrt(n)
    b = rng.standard_normal(n)
    lu = sla.lu_factor(t)
    plain = gmres(lambda x: a @ x, b, rtol=1e-8, restart=n, maxiter=n)
    pre = gmres(lambda x: a @ x, b, lambda v: sla.lu_solve(lu, v), rtol=1e-8)
    assert plain.converged and pre.converged
    assert pre.iterations * 3 < plain.iterations
    for res in (plain, pre):
        assert np.linalg.norm(b - a @ res.x) <= 1e-8 * np.linalg.norm(b) * (1 + 1e-6)


def test_restarts_reach_the_tolerance():
    a, b = _system(spread=1.5)
    full = gmres(lambda x: a @ x, b, rtol=1e-8, restart=200)
    short = gmres(lambda x: a @ x, b, rtol=1e-8, restart=5, maxiter=2000)
    assert full.converged and short.converged
    assert short.iterations > 5 >= 1  # it did restart
    assert np.linalg.norm(b - a @ short.x) <= 1e-8 * np.linalg.norm(b) * (1 + 1e-6)
    # restarted GMRES is never better than full GMRES in iterations
    assert short.iterations >= full.iterations


def test_maxiter_is_reported_as_not_converged():
    a, b = _system(spread=3.0)
    res = gmres(lambda x: a @ x, b, rtol=1e-12, maxiter=3)
    assert not res.converged
    assert res.iterations == 3
    assert res.residual > 1e-12
    assert len(res.history) == 3 and all(np.diff(res.history) <= 1e-15)  # GMRES: monotone


def test_an_invariant_subspace_ends_the_solve_exactly():
    # b lies in a 3-dimensional invariant subspace of A: GMRES is exact after 3 steps
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.standard_normal((50, 50)))
    lam = np.concatenate([[2.0, 3.0, 5.0], rng.uniform(1, 10, 47)])
    a = q @ np.diag(lam) @ q.T
    b = q[:, :3] @ np.array([1.0, -2.0, 0.5])
    res = gmres(lambda x: a @ x, b, rtol=1e-14)
    assert res.iterations <= 3
    np.testing.assert_allclose(a @ res.x, b, rtol=0, atol=1e-12 * np.linalg.norm(b))


def test_a_zero_right_hand_side_and_bad_arguments():
    res = gmres(lambda x: 2 * x, np.zeros(4))
    assert res.converged and res.iterations == 0 and not res.x.any()
    with pytest.raises(ValueError, match="rtol"):
        gmres(lambda x: x, np.ones(3), rtol=0.0)
    with pytest.raises(ValueError, match="restart"):
        gmres(lambda x: x, np.ones(3), restart=0)


def test_a_non_finite_preconditioner_stops_the_solve_as_not_converged():
    a, b = _system()
    calls = []

    def bad(v):
        calls.append(1)
        return v if len(calls) < 3 else np.full_like(v, np.nan)

    res = gmres(lambda x: a @ x, b, bad, rtol=1e-12, maxiter=100)
    assert not res.converged
    assert res.iterations == 3 and len(calls) == 3
    assert np.all(np.isfinite(res.x))  # the iterate of the two good steps
    assert np.linalg.norm(b - a @ res.x) < np.linalg.norm(b)


def test_a_singular_direction_is_not_reported_as_converged():
    """A preconditioner that maps everything to 0 (or a product A z = 0) gains nothing: the
    Krylov step breaks down with the residual unchanged, so GMRES stops, not converged, with
    x = 0 and the estimate 1 (before session 23 the rotation zeroed the estimate and the
    solve claimed convergence)."""
    a, b = _system(n=30)
    res = gmres(lambda x: a @ x, b, lambda v: 0.0 * v, rtol=1e-6)
    assert not res.converged
    assert res.residual == pytest.approx(1.0)
    np.testing.assert_array_equal(res.x, 0.0)
    # a singular operator after a useful first direction: the estimate is what was reached
    d = np.diag(np.r_[1.0, np.zeros(29)])
    e = np.zeros(30)
    e[0], e[1] = 3.0, 4.0
    res = gmres(lambda x: d @ x, e, rtol=1e-6)
    assert not res.converged
    assert res.residual == pytest.approx(0.8)  # |(0, 4, 0, …)| / |(3, 4, 0, …)|
    np.testing.assert_allclose(d @ res.x, [3.0] + [0.0] * 29, atol=1e-12)


@pytest.mark.parametrize("restart", [60, 13])
def test_the_growing_bases_give_the_solve_of_bases_allocated_whole(monkeypatch, restart):
    """The Arnoldi bases start with a few rows and double (session 28); any first size gives
    the same iterate bit for bit, through growth and restarts (the same operations on the
    same numbers: only where the rows are stored differs)."""
    import hipwear.krylov as kr

    a, b = _system(n=90, spread=1.5)
    results = []
    for first in (1, 3, 8, 90):
        monkeypatch.setattr(kr, "_FIRST_ROWS", first)
        results.append(gmres(lambda x: a @ x, b, lambda v: v / 1.1, rtol=1e-10,
                             restart=restart, maxiter=500))
    assert results[0].converged and results[0].iterations > 20  # it grew (and restarted)
    for r in results[1:]:
        np.testing.assert_array_equal(r.x, results[0].x)
        assert r.history == results[0].history and r.iterations == results[0].iterations
