"""Reference solutions used by the tests, ``hipwear verify`` and users alike.

A flat module of pure functions, each with its source in the docstring. They are deliberately
independent of the production code they check (nothing here imports the rest of ``hipwear``):
closed forms where the literature has them, and a few independent *numerical* references
(marked as such) where it has not.

Elasticity (DESIGN.md §3.4, §5.1–5.2; the paper's Eq. 17):

* :func:`hertz_surface_displacement` – Johnson's surface displacement under a Hertz pressure.
* :func:`hertz_radial_spectrum` – the Hankel transform of the Hertz pressure.
* :func:`halfspace_frf`, :func:`single_layer_frf`, :func:`constrained_column_compliance` –
  frequency-response functions ũ/p̃(k) of a normal pressure mode.
* :func:`rectangle_integral_quadrature` – ∬ 1/r over a rectangle by numerical quadrature.
* :func:`layered_mode_chebyshev` – one Fourier mode of a bonded layered solid solved as a
  boundary-value problem in depth (Chebyshev collocation of the Navier equations).
* :func:`axisymmetric_deflection_hankel` – surface deflection of an axisymmetric load from a
  frequency-response function by a Hankel-transform quadrature.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "hertz_surface_displacement",
    "hertz_radial_spectrum",
    "halfspace_frf",
    "single_layer_frf",
    "constrained_column_compliance",
    "rectangle_integral_quadrature",
    "layered_mode_chebyshev",
    "axisymmetric_deflection_hankel",
]


# --------------------------------------------------------------------------------------------
# Hertz
# --------------------------------------------------------------------------------------------
def hertz_surface_displacement(r, a: float, p0: float, reduced_modulus: float) -> np.ndarray:
    """Normal surface displacement under the Hertz pressure p = p0 √(1 − r²/a²).

    Johnson, *Contact Mechanics* (1985), Eq. 3.41: for r ≤ a

        u = π p0 (2a² − r²) / (4 a E*),

    and for r > a

        u = p0 / (2 a E*) · [(2a² − r²) arcsin(a/r) + r a √(1 − a²/r²)].

    ``reduced_modulus`` E* sets what deflects: E/(1 − ν²) for one body on its own;
    1/E* = (1 − ν₁²)/E₁ + (1 − ν₂²)/E₂ = 2/E′ for the total approach of two bodies.
    Returns metres; ``r`` (m) may be an array.
    """
    r = np.abs(np.asarray(r, dtype=float))
    inside = r <= a
    rr = np.where(inside, a, r)  # keeps arcsin's argument in range on the unused branch
    u_in = np.pi * p0 * (2 * a * a - r * r) / (4 * a * reduced_modulus)
    u_out = p0 / (2 * a * reduced_modulus) * (
        (2 * a * a - rr * rr) * np.arcsin(a / rr) + rr * a * np.sqrt(1 - (a / rr) ** 2)
    )
    return np.where(inside, u_in, u_out)


def hertz_radial_spectrum(k, a: float, p0: float) -> np.ndarray:
    """2-D Fourier transform P̂(k) = ∫ p(r) e^{-ik·x} dA of the Hertz pressure p0 √(1 − r²/a²).

    P̂(k) = 2π ∫₀^a p(r) J₀(kr) r dr = 2π p0 a² (sin ka − ka cos ka)/(ka)³, with
    P̂(0) = 2π p0 a²/3 (the load). Units: N (Pa·m²).
    """
    x = np.asarray(k, dtype=float) * a
    small = np.abs(x) < 1e-3
    xs = np.where(small, 1.0, x)
    f = (np.sin(xs) - xs * np.cos(xs)) / xs**3
    f = np.where(small, 1.0 / 3.0 - x * x / 30.0, f)  # Taylor series near 0
    return 2 * np.pi * p0 * a * a * f


# --------------------------------------------------------------------------------------------
# Frequency-response functions of a normal pressure mode
# --------------------------------------------------------------------------------------------
def halfspace_frf(k, youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """ũ/p̃ = 2(1 − ν²)/(E k) of an elastic half-space (Boussinesq in Fourier space), m/Pa·m."""
    k = np.asarray(k, dtype=float)
    return 2 * (1 - poisson_ratio**2) / (youngs_modulus * k)


def constrained_column_compliance(
    thickness: float, youngs_modulus: float, poisson_ratio: float
) -> float:
    """k → 0 limit of a layer bonded to a rigid base: t(1 − 2ν)/(2μ(1 − ν)) = t/(λ + 2μ)."""
    mu = youngs_modulus / (2 * (1 + poisson_ratio))
    return thickness * (1 - 2 * poisson_ratio) / (2 * mu * (1 - poisson_ratio))


def single_layer_frf(k, youngs_modulus: float, poisson_ratio: float, thickness: float):
    """ũ/p̃(k) of one layer bonded to a rigid base under a frictionless normal pressure mode.

    DESIGN.md §3.4 (after O'Sullivan & King 1988; Johnson 1985 §5.9):

        ũ/p̃ = (1−ν)/(μk) · [(3−4ν) sinh 2kt − 2kt] / [(3−4ν) cosh 2kt + 2(kt)² + 5 − 12ν + 8ν²]

    evaluated with numerator and denominator divided by cosh 2kt so that it does not
    overflow for large kt; at k = 0 it returns :func:`constrained_column_compliance`.
    """
    nu = poisson_ratio
    mu = youngs_modulus / (2 * (1 + nu))
    k = np.asarray(k, dtype=float)
    kt = k * thickness
    kap = 3 - 4 * nu
    e = np.exp(-2 * kt)
    sech = 2 * e / (1 + e * e)
    tanh = (1 - e * e) / (1 + e * e)
    num = kap * tanh - 2 * kt * sech
    den = kap + (2 * kt * kt + 5 - 12 * nu + 8 * nu * nu) * sech
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (1 - nu) / (mu * k) * num / den
    col = constrained_column_compliance(thickness, youngs_modulus, nu)
    # below kt = 1e-4 the series col·(1 + O(kt²)) is exact to 1e-8 and free of 0/0
    return np.where(kt < 1e-4, col, out)


# --------------------------------------------------------------------------------------------
# Independent numerical references
# --------------------------------------------------------------------------------------------
def rectangle_integral_quadrature(x: float, y: float, a: float, b: float) -> float:
    """∬ dx′dy′ / √((x−x′)² + (y−y′)²) over |x′| ≤ a, |y′| ≤ b, by numerical quadrature (m).

    Numerical reference for Love's closed form. Points outside the closed rectangle use
    ``scipy.integrate.dblquad`` on the smooth integrand. Points inside or on the boundary split
    the rectangle into four with a corner at the point; over each, polar coordinates about that
    corner remove the 1/r singularity, ∬ 1/r dA = ∫ ρ_max(ψ) dψ, done by ``scipy.integrate.quad``.
    Multiply by (1 − ν²)/(πE) for the displacement of a single half-space under unit pressure.
    """
    from scipy.integrate import dblquad, quad

    opts = {"epsabs": 0.0, "epsrel": 1e-12}
    if abs(x) > a or abs(y) > b:
        val, _ = dblquad(lambda yy, xx: 1.0 / np.hypot(x - xx, y - yy), -a, a, -b, b, **opts)
        return float(val)

    def corner(sx: float, sy: float) -> float:
        if sx <= 0 or sy <= 0:
            return 0.0
        psi0 = np.arctan2(sy, sx)
        v1, _ = quad(lambda t: sx / np.cos(t), 0.0, psi0, **opts)
        v2, _ = quad(lambda t: sy / np.sin(t), psi0, np.pi / 2, **opts)
        return v1 + v2

    return float(sum(corner(sx, sy) for sx in (a - x, a + x) for sy in (b - y, b + y)))


def _cheb(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev–Gauss–Lobatto nodes on [−1, 1] (from +1 to −1) and differentiation matrix."""
    j = np.arange(n + 1)
    x = np.cos(np.pi * j / n)
    c = np.where((j == 0) | (j == n), 2.0, 1.0) * (-1.0) ** j
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
    d -= np.diag(d.sum(axis=1))
    return x, d


def layered_mode_chebyshev(
    k: float,
    layers: Sequence[tuple[float, float, float]],
    n_cheb: int = 48,
) -> float:
    """ũ/p̃ of one normal pressure mode p̃ e^{ikx} on bonded layers over a rigid base (numerical).

    Independent numerical reference for the transfer-matrix solution: the Navier equations
    μ∇²u + (λ+μ)∇(∇·u) = 0 for plane strain with u_x = i U(z) e^{ikx}, u_z = W(z) e^{ikx}
    (z into the solid) reduce to

        μ U″ − (λ+2μ) k² U + (λ+μ) k W′ = 0,     (λ+2μ) W″ − μ k² W − (λ+μ) k U′ = 0,

    with σ_zz = (λ+2μ)W′ − λkU and σ_xz = i μ (U′ + kW). They are collocated on
    ``n_cheb`` + 1 Chebyshev points per layer, with the conditions σ_zz = −p̃, σ_xz = 0 on top,
    continuity of U, W, σ_zz, σ_xz at the bonded interfaces and U = W = 0 on the rigid base,
    and the dense system solved. ``layers`` lists (E, ν, t) from the top down. Returns W(0)/p̃
    (m/Pa). An isotropic solid's response to a mode of wave vector **k** depends on |k| only,
    so this plane-strain mode is also the 3-D answer.
    """
    k = float(k)
    if not k > 0:
        raise ValueError(f"layered_mode_chebyshev: k = {k!r}; must be > 0")
    n = int(n_cheb)
    x, d = _cheb(n)
    nl = len(layers)
    mu_ref = layers[0][0] / (2 * (1 + layers[0][1]))
    t_ref = sum(t for _, _, t in layers)
    kk = k * t_ref  # lengths in units of t_ref, moduli in units of mu_ref, p̃ = 1
    m = n + 1
    size = 2 * m * nl
    a = np.zeros((size, size))
    rhs = np.zeros(size)
    eye = np.eye(m)

    def ui(ell: int) -> slice:
        return slice(2 * m * ell, 2 * m * ell + m)

    def wi(ell: int) -> slice:
        return slice(2 * m * ell + m, 2 * m * (ell + 1))

    stress_rows = []
    for ell, (e_mod, nu, t) in enumerate(layers):
        mu = e_mod / (2 * (1 + nu)) / mu_ref
        lam = 2 * mu * nu / (1 - 2 * nu)
        dz = d * (-2.0 / (t / t_ref))  # x = +1 is the top (z = 0 of the layer): dz/dx = −t/2
        d2 = dz @ dz
        r_u, r_w = ui(ell), wi(ell)
        blk = np.zeros((2 * m, size))
        blk[:m, r_u] = mu * d2 - (lam + 2 * mu) * kk * kk * eye
        blk[:m, r_w] = (lam + mu) * kk * dz
        blk[m:, r_w] = (lam + 2 * mu) * d2 - mu * kk * kk * eye
        blk[m:, r_u] = -(lam + mu) * kk * dz
        a[2 * m * ell: 2 * m * (ell + 1)] = blk
        # traction rows of this layer at its top (node 0) and bottom (node n)
        szz = np.zeros((m, size))
        sxz = np.zeros((m, size))
        szz[:, r_w] = (lam + 2 * mu) * dz
        szz[:, r_u] = -lam * kk * eye
        sxz[:, r_u] = mu * dz
        sxz[:, r_w] = mu * kk * eye
        stress_rows.append((szz, sxz))

    for ell in range(nl):
        base = 2 * m * ell
        top_u, bot_u = base, base + n
        top_w, bot_w = base + m, base + m + n
        szz, sxz = stress_rows[ell]
        if ell == 0:  # loaded surface
            a[top_u] = sxz[0]
            rhs[top_u] = 0.0
            a[top_w] = szz[0]
            rhs[top_w] = -1.0
        if ell == nl - 1:  # rigid base
            a[bot_u] = 0.0
            a[bot_u, base + n] = 1.0
            a[bot_w] = 0.0
            a[bot_w, base + m + n] = 1.0
        else:  # interface with the layer below: displacement rows here, traction rows there
            nb = 2 * m * (ell + 1)
            a[bot_u] = 0.0
            a[bot_u, base + n] = 1.0
            a[bot_u, nb] = -1.0
            a[bot_w] = 0.0
            a[bot_w, base + m + n] = 1.0
            a[bot_w, nb + m] = -1.0
            szz_b, sxz_b = stress_rows[ell + 1]
            a[nb] = sxz[n] - sxz_b[0]
            a[nb + m] = szz[n] - szz_b[0]
            rhs[nb] = rhs[nb + m] = 0.0
    sol = np.linalg.solve(a, rhs)
    w0 = sol[m]  # W at the top node of layer 0, in units of p̃ t_ref / mu_ref
    return float(w0 * t_ref / mu_ref)


def axisymmetric_deflection_hankel(
    frf: Callable[[np.ndarray], np.ndarray],
    load_spectrum: Callable[[np.ndarray], np.ndarray],
    r: float,
    k_max: float,
    length: float,
    nodes_per_panel: int = 16,
) -> float:
    """Deflection u(r) = (1/2π) ∫₀^k_max F(k) P̂(k) J₀(kr) k dk of an axisymmetric load (m).

    ``frf`` is ũ/p̃(k) (m/Pa·m, vectorised), ``load_spectrum`` the 2-D Fourier transform P̂(k)
    of the pressure (e.g. :func:`hertz_radial_spectrum`), ``length`` the load's radius. The
    integrand must be smooth on [0, k_max] (true for F·k of a layered solid, or for the
    difference of two FRFs) and negligible beyond ``k_max``. Gauss–Legendre panels of width
    π/(4 max(length, r)) resolve the oscillations of P̂ and J₀ (spectral accuracy, ~1e-13).
    """
    from scipy.special import j0

    width = np.pi / (4.0 * max(float(length), abs(float(r))))
    n_pan = max(1, int(np.ceil(k_max / width)))
    x, w = np.polynomial.legendre.leggauss(int(nodes_per_panel))
    edges = np.linspace(0.0, float(k_max), n_pan + 1)
    half = 0.5 * (edges[1:] - edges[:-1])[:, None]
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    k = (mid + half * x[None, :]).ravel()
    wk = (half * w[None, :]).ravel()
    f = np.asarray(frf(k)) * np.asarray(load_spectrum(k)) * j0(k * r) * k
    return float(np.sum(wk * f) / (2 * np.pi))
