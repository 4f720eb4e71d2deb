"""Reynolds discretisation on the sphere: conservation, Jacobians, squeeze-film closed form."""

import numpy as np
import pytest

from hipwear.grid import cup_grid
from hipwear.lubrication import reynolds
from hipwear.verification.lubrication import (
    couette_transport_error,
    squeeze_film_load,
    squeeze_film_pressure,
    squeeze_film_solution,
)


def _setup(omega=(0.3, 1.2, 0.7), seed=0):
    g = cup_grid(12, 10, 0.018)
    geo = reynolds.face_geometry(g)
    rng = np.random.default_rng(seed)
    p = rng.random(g.shape)
    h = 1e-6 * (1 + rng.random(g.shape))
    ut, up = reynolds.velocity_fluxes(g, np.array(omega))
    return g, geo, rng, p, h, ut, up


def test_velocity_fluxes_are_divergence_free():
    # v = ω × R n is a rigid rotation: the exact face integrals must cancel in every cell
    g, geo, _, _, _, ut, up = _setup()
    div = (ut[1:] - ut[:-1]) + (up[:, 1:] - up[:, :-1])
    assert np.abs(div).max() < 1e-12 * np.abs(ut).max()


def test_velocity_flux_matches_eq8_midpoint():
    # θ-face flux over a narrow face ≈ v_θ R sinθ_f Δφ with v_θ = −Rω_x sinφ + Rω_y cosφ (Eq. 8)
    g = cup_grid(40, 400, 0.018)
    wx, wy = 0.4, -1.3
    ut, _ = reynolds.velocity_fluxes(g, np.array([wx, wy, 0.0]))
    vt = g.radius * (-wx * np.sin(g.phi) + wy * np.cos(g.phi))
    mid = vt[None, :] * g.radius * np.sin(g.theta_faces)[:, None] * g.dphi
    assert np.allclose(ut, mid, rtol=1e-4, atol=1e-12 * np.abs(mid).max())


def test_uniform_film_has_no_couette_source():
    g, geo, _, _, _, ut, up = _setup()
    h = np.full(g.shape, 3e-6)
    res = reynolds.residual(geo, np.zeros(g.shape), h, h**3, ut, up, None, np.inf)
    assert np.abs(res).max() < 1e-12 * 3e-6 * np.abs(ut).max()


@pytest.mark.parametrize("scheme", [1, 2])
def test_jacobians_match_finite_differences(scheme):
    g, geo, rng, p, h, ut, up = _setup()
    eta, dt = 1e-3, 0.01
    h_old = 0.9 * h
    L0 = reynolds.residual(geo, p, h, h**3 / eta, ut, up, h_old, dt, scheme)
    A, B = reynolds.jacobians(geo, p, h, h**3 / eta, 3 * h**2 / eta, ut, up, dt, scheme)
    v = rng.random(g.shape)
    # L is linear in p at fixed film: the difference quotient is exact up to round-off
    fd = (reynolds.residual(geo, p + 1e-3 * v, h, h**3 / eta, ut, up, h_old, dt, scheme)
          - L0) / 1e-3
    assert np.allclose(fd.ravel(), A @ v.ravel(), rtol=1e-6, atol=1e-8 * np.abs(fd).max())
    # film perturbation 1e-12 m on 1e-6 m: second-order terms are ~1e-6 relative
    dh = 1e-12 * v
    h2 = h + dh
    L1 = reynolds.residual(geo, p, h2, h2**3 / eta, ut, up, h_old, dt, scheme)
    lin = B @ dh.ravel()
    assert np.abs((L1 - L0).ravel() - lin).max() < 1e-5 * np.abs(lin).max()


def test_first_order_fast_paths_equal_the_general_upwind_stencil():
    """The scheme-1 face film and Couette B terms by slices (reynolds._face_film and
    _couette_b) are the general upwind-stencil code's values, bit for bit, including faces
    with U = 0 (mixed signs: the velocity field of a rotation changes sign on the cup)."""
    g, geo, rng, p, h, ut, up = _setup(omega=(0.0, 1.2, 0.7))
    ut = ut.copy()
    ut[3, :4] = 0.0
    for axis, u in ((0, ut[1:-1]), (1, up[:, 1:-1])):
        take = reynolds._take(h, axis)
        general = sum(w * take(i) for i, w in reynolds._upwind_stencil(h, u, axis, 1))
        fast = reynolds._face_film(h, u, axis, 1)
        assert (u > 0).any() and (u < 0).any()
        np.testing.assert_array_equal(fast, general)
    slot = {o: k for k, o in enumerate(reynolds.OFFSETS_5)}
    b_fast = np.zeros((5, *g.shape))
    b_general = np.zeros((5, *g.shape))
    reynolds._couette_b(b_fast, slot, h, ut, up, 1)
    reynolds._couette_b(b_general, slot, h, ut, up, 1, general=True)
    assert np.abs(b_fast).max() > 0
    np.testing.assert_array_equal(b_fast, b_general)


def test_squeeze_film_closed_form_satisfies_reynolds():
    # independent check of the reference: finite differences of p(ψ) in the axisymmetric
    # equation (1/sinψ) d/dψ (sinψ h³/η dp/dψ) = −12 R² ė cosψ
    R, c, e, ed, eta = 0.018, 25e-6, 12e-6, 1e-6, 1e-3
    psi = np.linspace(0.2, 1.3, 5)
    d = 1e-4

    def flux(s):
        h = c - e * np.cos(s)
        dp = (squeeze_film_pressure(np.cos(s + d), R, c, e, ed, eta)
              - squeeze_film_pressure(np.cos(s - d), R, c, e, ed, eta)) / (2 * d)
        return np.sin(s) * h**3 / eta * dp

    lhs = (flux(psi + d) - flux(psi - d)) / (2 * d) / np.sin(psi)
    rhs = -12 * R**2 * ed * np.cos(psi)
    assert np.allclose(lhs, rhs, rtol=1e-5)
    # load: quadrature of the closed-form pressure
    from scipy.integrate import quad

    w = 2 * np.pi * R**2 * quad(
        lambda s: squeeze_film_pressure(np.cos(s), R, c, e, ed, eta) * np.cos(s) * np.sin(s),
        0, np.pi / 2, epsabs=0, epsrel=1e-12)[0]
    assert w == pytest.approx(squeeze_film_load(R, c, e, ed, eta), rel=1e-10)


def test_squeeze_film_second_order_convergence():
    errs, werrs = [], []
    for n in (16, 32, 64):
        _, p, p_ref, w, w_ref = squeeze_film_solution(n)
        errs.append(np.abs(p - p_ref).max() / np.abs(p_ref).max())
        werrs.append(abs(w / w_ref - 1))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 2) < 0.2), orders
    assert werrs[-1] < 2.0 / 64**2


def test_jacobians_on_a_patch_with_four_dirichlet_sides():
    from hipwear.grid import patch_grid

    g = patch_grid(9, 11, 0.018, (1.2, 1.9), (1.8, 2.6))
    geo = reynolds.face_geometry(g)
    assert geo.g_trim[0] > 0 and geo.g_trim[1] > 0
    rng = np.random.default_rng(3)
    p = rng.random(g.shape)
    h = 1e-6 * (1 + rng.random(g.shape))
    ut, up = reynolds.velocity_fluxes(g, np.array([0.3, 1.2, 0.7]))
    eta = 1e-3
    L0 = reynolds.residual(geo, p, h, h**3 / eta, ut, up, None, np.inf)
    A, B = reynolds.jacobians(geo, p, h, h**3 / eta, 3 * h**2 / eta, ut, up, np.inf)
    v = rng.random(g.shape)
    fd = (reynolds.residual(geo, p + v, h, h**3 / eta, ut, up, None, np.inf) - L0)
    assert np.allclose(fd.ravel(), A @ v.ravel(), rtol=1e-6, atol=1e-8 * np.abs(fd).max())
    dh = 1e-12 * v
    L1 = reynolds.residual(geo, p, h + dh, (h + dh)**3 / eta, ut, up, None, np.inf)
    assert np.abs((L1 - L0).ravel() - B @ dh.ravel()).max() < 1e-5 * np.abs(B @ dh.ravel()).max()
    # a uniform pressure leaks through all four sides: A·1 is negative on every edge cell
    leak = (A @ np.ones(g.shape).ravel()).reshape(g.shape)
    assert np.all(leak[0] < 0) and np.all(leak[-1] < 0)
    assert np.all(leak[:, 0] < 0) and np.all(leak[:, -1] < 0)


@pytest.mark.parametrize("scheme, order", [(1, 1.0), (2, 2.0)])
def test_couette_term_converges_at_its_order_to_the_closed_form(scheme, order):
    # manufactured film on the rigid rotation: ∇·(h v) = v·∇h in closed form
    # (verification.lubrication.couette_transport_error). Measured L1 errors 32² → 256²:
    # scheme 1 1.6e-1 … 2.0e-2 (order 0.97–1.00), scheme 2 3.1e-2 … 5.4e-4 (1.76–1.98), so at
    # 64² → 128² each is within 0.05 of its asymptotic order
    e = [couette_transport_error(n, scheme) for n in (32, 64, 128)]
    assert e[0] > e[1] > e[2]
    assert abs(np.log2(e[1] / e[2]) - order) < 0.05 * order
    # the second-order scheme is 5× the more accurate one already at 32² (3.1e-2 vs 1.6e-1)
    if scheme == 2:
        assert e[0] < 0.2 * couette_transport_error(32, 1)
