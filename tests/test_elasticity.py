"""Tests of hipwear.elasticity: Love's cell, the DC-FFT operator, the layered FRF and kernels.

Every check is against a closed form (hipwear.reference), an independent numerical solution
(quadrature, Chebyshev collocation of the Navier equations, Hankel-transform quadrature) or a
direct O(N²) summation; each tolerance is justified next to it by the error of the method.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hipwear import elasticity as el
from hipwear import reference as ref
from hipwear.grid import cup_grid

E_COCR, NU_COCR = 210e9, 0.3
HS = el.HalfSpaceModel.from_materials(E_COCR, NU_COCR, E_COCR, NU_COCR)
PAPER = el.LayeredModel(el.PAPER_CUP_LAYERS, E_COCR, NU_COCR)
BACKENDS = el.available_backends()


def _layers_tuple(layers):
    return [(x.youngs_modulus, x.poisson_ratio, x.thickness) for x in layers]


def _hertz_field(a: float, p0: float, cells_per_radius: int, half_width: float):
    """Cell-centred Hertz pressure on a flat square grid covering |x|, |y| <= half_width·a."""
    ds = a / cells_per_radius
    n = 2 * int(math.ceil(half_width * cells_per_radius))
    x = (np.arange(n) - (n - 1) / 2) * ds
    xx, yy = np.meshgrid(x, x, indexing="ij")
    r = np.hypot(xx, yy)
    p = p0 * np.sqrt(np.clip(1 - (r / a) ** 2, 0.0, None))
    return p, r, ds, n


# --------------------------------------------------------------------------------------------
# Moduli and models
# --------------------------------------------------------------------------------------------
def test_composite_modulus_cocrmo():
    # hand value: 2 / (2 (1 − 0.09) / 210 GPa) = 210/0.91 GPa = 230.769 GPa (DESIGN: 230.8 GPa)
    assert el.composite_modulus(210e9, 0.3, 210e9, 0.3) == pytest.approx(210e9 / 0.91, rel=1e-14)
    assert HS.composite_modulus == pytest.approx(230.769e9, rel=1e-5)
    single = el.HalfSpaceModel.single_body(210e9, 0.3)
    assert single.coefficient == pytest.approx((1 - 0.09) / (math.pi * 210e9), rel=1e-14)


@pytest.mark.parametrize(
    ("ctor", "field"),
    [
        (lambda: el.ElasticLayer(-1.0, 0.3, 1e-3), "youngs_modulus"),
        (lambda: el.ElasticLayer(1e9, 0.5, 1e-3), "poisson_ratio"),
        (lambda: el.ElasticLayer(1e9, 0.3, 0.0), "thickness"),
        (lambda: el.ElasticLayer(1e9, 0.3, math.inf), "thickness"),
        (lambda: el.LayeredModel((), 1e9, 0.3), "layers"),
        (lambda: el.LayeredModel(el.PAPER_CUP_LAYERS, 0.0, 0.3), "head_modulus"),
        (lambda: el.LayeredModel(el.PAPER_CUP_LAYERS, 1e9, 0.3, far_field=-1.0), "far_field"),
        (lambda: el.HalfSpaceModel(float("nan")), "composite_modulus"),
        (lambda: el.influence_coefficients(HS, 0, 4, 1e-4, 1e-4), "n_theta"),
        (lambda: el.influence_coefficients(HS, 4, 4, 1e-4, -1.0), "ds_phi"),
        (lambda: el.influence_coefficients("rigid", 4, 4, 1e-4, 1e-4), "model"),
        (lambda: el.layered_frf(-1.0, el.PAPER_CUP_LAYERS), "k"),
        (lambda: el.DeformationOperator(HS, 4, 4, 1e-4, 1e-4, backend="numpy"), "backend"),
        (lambda: el.DeformationOperator(HS, 2, 2, 1e-4, 1e-4, kernel=np.arange(9.0).reshape(3, 3)),
         "kernel"),
    ],
)
def test_bad_input_raises_value_error_naming_the_field(ctor, field):
    with pytest.raises(ValueError, match=field):
        ctor()


# --------------------------------------------------------------------------------------------
# Love's closed form for a uniformly loaded rectangle
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("x", "y"),
    [(0.0, 0.0), (1.0, 0.6), (-1.0, 0.6), (0.3, -0.2), (1.0, 0.0), (0.0, -0.6), (0.99, 0.59),
     (1.2, 0.1), (2.5, 1.7), (10.0, -3.0), (40.0, 25.0)],
)
def test_love_cell_matches_quadrature(x, y):
    """Love's formula vs polar/dblquad quadrature of ∬1/r (epsrel 1e-12): agree to 1e-9.

    Points: centre, corners, edge midpoints, inside, just outside and far outside; the far
    points lose ~(r/a)² × 1e-16 to cancellation in the four-corner sum (< 1e-12 here).
    """
    a, b, E, nu, p = 1.0, 0.6, 200e9, 0.29, 3.0e6
    quad = ref.rectangle_integral_quadrature(x, y, a, b)
    closed = el.love_rectangle_displacement(x, y, a, b, p, E, nu)
    assert closed == pytest.approx((1 - nu**2) / (math.pi * E) * p * quad, rel=1e-9)


def test_love_cell_centre_and_far_field():
    a, b = 2e-4, 1e-4
    # centre: 4[a asinh(b/a) + b asinh(a/b)] (Johnson 1985 §3.2, evaluated by hand)
    centre = 4 * (a * math.asinh(b / a) + b * math.asinh(a / b))
    assert el.rectangle_potential(0.0, 0.0, a, b) == pytest.approx(centre, rel=1e-14)
    # far field: → A/r with a relative quadrupole correction O((a/r)²) (< 1e-6 at r = 1000a)
    r = 1000 * a
    assert el.rectangle_potential(r, 0.3 * r, a, b) == pytest.approx(
        4 * a * b / math.hypot(r, 0.3 * r), rel=1e-6)


@pytest.mark.parametrize(("x", "y", "h"), [(0.0, 0.0, 0.7), (1.3, 0.2, 0.7), (5.0, 5.0, 0.1),
                                           (0.5, 0.5, 10.0)])
def test_rectangle_potential_at_depth_matches_dblquad(x, y, h):
    """The regulariser's cell integral ∬ 1/√(r² + h²) vs dblquad (smooth integrand, 1e-12)."""
    from scipy.integrate import dblquad

    a, b = 1.0, 0.6
    q, _ = dblquad(lambda yy, xx: 1 / math.sqrt((x - xx) ** 2 + (y - yy) ** 2 + h * h),
                   -a, a, -b, b, epsabs=0.0, epsrel=1e-12)
    assert el.rectangle_potential(x, y, a, b, h) == pytest.approx(q, rel=1e-9)


# --------------------------------------------------------------------------------------------
# DC-FFT operator: single cell, direct summation, Hertz
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_dcfft_single_cell_reproduces_love_everywhere(backend):
    """One loaded cell on a non-square grid with unequal spacings: δ equals Love's formula at
    every cell centre to round-off (the DC-FFT is exact linear convolution)."""
    nt, nph, ds_t, ds_p = 23, 17, 2.0e-4, 3.1e-4
    single = el.HalfSpaceModel.single_body(E_COCR, NU_COCR)
    op = el.DeformationOperator(single, nt, nph, ds_t, ds_p, backend=backend)
    i0, j0, p0 = 5, 12, 7.0e6
    p = np.zeros((nt, nph))
    p[i0, j0] = p0
    d = op(p)
    x = (np.arange(nt) - i0)[:, None] * ds_t
    y = (np.arange(nph) - j0)[None, :] * ds_p
    love = el.love_rectangle_displacement(x, y, ds_t / 2, ds_p / 2, p0, E_COCR, NU_COCR)
    # FFT round-off: ~1e-15 relative to the largest value
    assert np.max(np.abs(d - love)) <= 1e-12 * np.max(np.abs(love))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model", [HS, PAPER], ids=["halfspace", "layered"])
def test_dcfft_equals_direct_summation(backend, model):
    nt, nph, ds_t, ds_p = 13, 9, 3.0e-4, 2.5e-4
    op = el.DeformationOperator(model, nt, nph, ds_t, ds_p, backend=backend)
    rng = np.random.default_rng(1)
    p = rng.random((nt, nph)) * 1e7
    d_fft = op(p)
    # independent direct sum over pairs, coefficients looked up by offset
    kern = op.kernel
    direct = np.zeros((nt, nph))
    for i in range(nt):
        for j in range(nph):
            for ii in range(nt):
                for jj in range(nph):
                    direct[i, j] += kern[i - ii + nt - 1, j - jj + nph - 1] * p[ii, jj]
    assert np.max(np.abs(d_fft - direct)) <= 1e-12 * np.max(np.abs(direct))
    assert np.max(np.abs(op.direct(p) - direct)) <= 1e-12 * np.max(np.abs(direct))


def test_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("pyfftw not installed: only the scipy backend")
    rng = np.random.default_rng(2)
    p = rng.random((40, 33)) * 1e7
    a = el.DeformationOperator(HS, 40, 33, 1e-4, 1.3e-4, backend="pyfftw")(p)
    b = el.DeformationOperator(HS, 40, 33, 1e-4, 1.3e-4, backend="scipy")(p)
    assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a))


def _hertz_error(model, reduced_modulus, cpr, half_width=2.0, a=1e-3, p0=1e8):
    p, r, ds, n = _hertz_field(a, p0, cpr, half_width)
    d = el.DeformationOperator(model, n, n, ds, ds)(p)
    u = ref.hertz_surface_displacement(r, a, p0, reduced_modulus)
    u0 = math.pi * p0 * a / (2 * reduced_modulus)
    return np.max(np.abs(d - u)) / u0


def test_hertz_composite_displacement_converges():
    """Cell-centred Hertz pressure: the grid-wide error relative to the central deflection
    falls like ds^1.5 (the √ edge of the pressure limits the midpoint rule); measured 6.8e-3,
    2.5e-3, 8.1e-4 at 8, 16, 32 cells per contact radius. At 32 it is below 1e-3."""
    e_star = HS.composite_modulus / 2  # total approach of both bodies: 1/E* = 2/E′
    errs = [_hertz_error(HS, e_star, cpr) for cpr in (8, 16, 32)]
    assert errs[1] < errs[0] / 2 and errs[2] < errs[1] / 2
    assert errs[2] < 1e-3


def test_hertz_single_body_displacement():
    """Single half-space of its own E, ν against Johnson with E/(1 − ν²), same 1e-3 bound."""
    single = el.HalfSpaceModel.single_body(E_COCR, NU_COCR)
    assert _hertz_error(single, E_COCR / (1 - NU_COCR**2), 32) < 1e-3


# --------------------------------------------------------------------------------------------
# Layered frequency-response function
# --------------------------------------------------------------------------------------------
def test_single_layer_formula_equals_general_code():
    """N = 1 of the global-matrix code vs the DESIGN closed form over kt ∈ [1e-5, 1e2].
    Tolerance 1e-9: the basis conditioning costs ~eps/kt (2e-11 measured at kt = 1e-5)."""
    E, nu, t = 210e9, 0.3, 9.5e-3
    k = np.logspace(-5, 2, 57) / t
    general = el.layered_frf(k, [el.ElasticLayer(E, nu, t)])
    closed = ref.single_layer_frf(k, E, nu, t)
    np.testing.assert_allclose(general, closed, rtol=1e-9)


def test_two_identical_layers_equal_one():
    k = np.logspace(-4, 1.5, 40) / 1e-2
    one = el.layered_frf(k, [el.ElasticLayer(2.27e9, 0.23, 1e-2)])
    two = el.layered_frf(k, [el.ElasticLayer(2.27e9, 0.23, 4e-3), el.ElasticLayer(2.27e9, 0.23,
                                                                                     6e-3)])
    np.testing.assert_allclose(two, one, rtol=1e-9)


def test_frf_limits():
    lay = el.ElasticLayer(210e9, 0.3, 9.5e-3)
    t = lay.thickness
    # kt → ∞: half-space 2(1 − ν²)/(Ek); the layer's correction ~ e^{−2kt} is 1e-17 at kt = 20
    for kt in (20.0, 50.0, 1e3, 1e7):
        k = kt / t
        assert el.layered_frf(k, [lay]) == pytest.approx(
            ref.halfspace_frf(k, lay.youngs_modulus, lay.poisson_ratio), rel=1e-13)
    # kt → 0: constrained column t(1 − 2ν)/(2μ(1 − ν)); relative deviation O((kt)²)
    col = ref.constrained_column_compliance(t, lay.youngs_modulus, lay.poisson_ratio)
    assert el.layered_frf(0.0, [lay]) == pytest.approx(col, rel=1e-15)
    for kt in (1e-7, 1e-5, 1e-4):
        assert el.layered_frf(kt / t, [lay]) == pytest.approx(col, rel=1e-7)
    dev = el.layered_frf(1e-2 / t, [lay]) / col - 1
    assert 1e-6 < dev < 1e-4  # (kt)² = 1e-4 times an O(0.1) coefficient (7.1e-6 measured)


def test_frf_vectorised_shape_and_no_overflow():
    k = np.array([[0.0, 1.0, 1e3], [1e5, 1e9, 1e12]])
    f = el.layered_frf(k, el.PAPER_CUP_LAYERS)
    assert f.shape == k.shape and np.all(np.isfinite(f)) and np.all(f > 0)


@pytest.mark.parametrize("wavelength", [1e-3, 5e-3, 20e-3, 50e-3, 200e-3])
def test_layered_frf_matches_chebyshev_navier_solution(wavelength):
    """Paper stack: global-matrix FRF vs Chebyshev collocation (48 nodes per layer) of the
    Navier equations of the mode, an independent discretisation. The collocation is spectral;
    the two agree to ~1e-9 (measured), tolerance 1e-6."""
    k = 2 * math.pi / wavelength
    cheb = ref.layered_mode_chebyshev(k, _layers_tuple(el.PAPER_CUP_LAYERS), n_cheb=48)
    assert el.layered_frf(k, el.PAPER_CUP_LAYERS) == pytest.approx(cheb, rel=1e-6)


def test_paper_stack_compliance_ratio():
    """DESIGN §3.4: the backing makes the cup ≈1.1× (20 mm) to 3.4× (50 mm) more compliant
    than a half-space. Computed: 1.131 and 3.403 (two-digit claims: tolerance ±0.05)."""
    top = el.PAPER_CUP_LAYERS[0]

    def ratio(lam):
        k = 2 * math.pi / lam
        return float(el.layered_frf(k, el.PAPER_CUP_LAYERS)
                     / ref.halfspace_frf(k, top.youngs_modulus, top.poisson_ratio))

    assert ratio(20e-3) == pytest.approx(1.1, abs=0.05)
    assert ratio(50e-3) == pytest.approx(3.4, abs=0.05)


def test_frf_interpolant_accuracy():
    """The spline used for the kernel's Fourier sum vs direct solves at off-node k: < 1e-10
    relative in the FRF (cubic spline error ~ (Δ log k)⁴ with 400 points per decade)."""
    lays = el.PAPER_CUP_LAYERS
    q = el._frf_interpolant(lays, 1.0, 1e5)
    k = np.geomspace(1.3, 0.9e5, 301)
    c = lays[0].halfspace_compliance
    np.testing.assert_allclose(c * (q(k) + 1) / k, el.layered_frf(k, lays), rtol=1e-10)


# --------------------------------------------------------------------------------------------
# Layered influence coefficients
# --------------------------------------------------------------------------------------------
def test_thick_layer_reduces_to_halfspace():
    """A layer of thickness t ≫ grid on a rigid base: K − K_hs → a uniform offset that falls
    like 1/t, equal to A/(2πt) ∫ (t·F(x/t) − c/x) x dx (the rigid base seen from far away),
    computed independently from the closed-form single-layer FRF by Gauss–Legendre panels.
    The offset varies across a 48-cell grid by O((r/t)²) ~ 1e-3 of itself at t = 1 m."""
    n, ds = 48, 5e-4
    kh = el.influence_coefficients(HS, n, n, ds, ds)
    k00 = kh[n - 1, n - 1]
    lay_e, lay_nu = E_COCR, NU_COCR
    c = 2 * (1 - lay_nu**2) / lay_e
    x, w = np.polynomial.legendre.leggauss(32)
    edges = np.linspace(0.0, 40.0, 161)
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    half = 0.5 * (edges[1:] - edges[:-1])[:, None]
    xs = (mid + half * x).ravel()
    ws = (half * w).ravel()
    integral = np.sum(ws * (ref.single_layer_frf(xs, lay_e, lay_nu, 1.0) * xs - c))
    offsets = []
    for t in (1.0, 10.0):
        model = el.LayeredModel((el.ElasticLayer(lay_e, lay_nu, t),), E_COCR, NU_COCR)
        diff = el.influence_coefficients(model, n, n, ds, ds) - kh
        offsets.append(diff[n - 1, n - 1])
        assert diff[n - 1, n - 1] == pytest.approx(ds * ds * integral / (2 * math.pi * t),
                                                   rel=1e-3)
        assert np.max(np.abs(diff)) < 2e-4 * k00 / t  # 9.8e-5/t measured
    assert offsets[0] / offsets[1] == pytest.approx(10.0, rel=1e-3)


def test_layered_kernel_far_field_convergence():
    """Paper stack, Hertz load (a = 6 mm): the deflection converges as the periodic domain of
    the layered correction grows (measured 9e-3, 3.6e-4, 4.0e-5, 4.7e-6, 1.7e-7 of the central
    deflection at margins of 25, 50, 100, 200, 400 mm vs 1.6 m; the raw sequence, without the
    a-posteriori widening). The default margin (0.46 m) is within 6.8e-8 (bound 1e-6), far
    below the 1e-3 discretisation error of the grid."""
    a, p0 = 6e-3, 36e6
    p, _r, ds, n = _hertz_field(a, p0, 8, 2.0)
    # head and top layer are both CoCrMo: layered kernel = composite half-space + correction
    base = el.influence_coefficients(HS, n, n, ds, ds)

    def deflection(ff):
        kern = base + el._layered_cup_correction(PAPER, n, n, ds, ds, far_field=ff,
                                                 check_tail=False)
        return el.DeformationOperator(HS, n, n, ds, ds, kernel=kern, backend="scipy")(p)

    ref_d = deflection(1.6)
    centre = ref_d[n // 2, n // 2]
    errs = [np.max(np.abs(deflection(ff) - ref_d)) / centre
            for ff in (0.025, 0.05, 0.1, 0.2, 0.4)]
    assert all(e2 < e1 for e1, e2 in zip(errs[:-1], errs[1:], strict=True))
    default = el.DeformationOperator(PAPER, n, n, ds, ds, backend="scipy")(p)
    assert np.max(np.abs(default - ref_d)) / centre < 1e-6


def test_layered_hertz_matches_hankel_reference():
    """Paper stack + CoCrMo head under a Hertz pressure (a = 6 mm, 32 cells per radius):
    DC-FFT deflection vs Johnson's half-space (composite) plus the Hankel-transform quadrature
    of (FRF_cup − FRF_halfspace)·P̂. The midpoint-rule error of the Hertz edge dominates
    (5.5e-4 of the central deflection measured; the layered part alone converges ~ds²)."""
    a, p0 = 6e-3, 36e6
    p, r, ds, n = _hertz_field(a, p0, 32, 1.6)
    d = el.DeformationOperator(PAPER, n, n, ds, ds)(p)
    top = el.PAPER_CUP_LAYERS[0]
    c = top.halfspace_compliance
    i0 = n // 2
    rr = r[i0, i0:]
    corr = np.array([ref.axisymmetric_deflection_hankel(
        lambda k: el.layered_frf(k, el.PAPER_CUP_LAYERS) - c / k,
        lambda k: ref.hertz_radial_spectrum(k, a, p0), q, k_max=40 / top.thickness, length=a)
        for q in rr])
    total = ref.hertz_surface_displacement(rr, a, p0, HS.composite_modulus / 2) + corr
    assert np.max(np.abs(d[i0, i0:] - total)) / total[0] < 1e-3
    # and the backing matters: the layered central deflection is 1.57× the half-space one
    assert total[0] / ref.hertz_surface_displacement(0.0, a, p0, HS.composite_modulus / 2) > 1.5


def test_far_field_widening_for_a_slowly_decaying_stack():
    """A stiff wall on a very soft thin backing decays more slowly than the default margin
    assumes: the a-posteriori check doubles the margin, cutting the kernel's image error from
    9.4e-7 to 7.8e-8 of the central coefficient (vs a 1.5 m domain)."""
    soft = el.LayeredModel((el.ElasticLayer(210e9, 0.3, 5e-3), el.ElasticLayer(1e8, 0.45, 1e-3)),
                           210e9, 0.3)
    n, ds = 24, 1.5e-3
    k0 = el.influence_coefficients(soft, n, n, ds, ds)[n - 1, n - 1]
    best = el._layered_cup_correction(soft, n, n, ds, ds, far_field=1.5, check_tail=False)
    checked = el._layered_cup_correction(soft, n, n, ds, ds)
    unchecked = el._layered_cup_correction(soft, n, n, ds, ds, check_tail=False)
    assert np.max(np.abs(checked - best)) < 2e-7 * k0
    assert np.max(np.abs(unchecked - best)) > 4 * np.max(np.abs(checked - best))


def test_too_thin_top_layer_is_refused():
    thin = el.LayeredModel((el.ElasticLayer(210e9, 0.3, 1e-6), el.ElasticLayer(2e9, 0.3, 1e-3)),
                           210e9, 0.3)
    with pytest.raises(ValueError, match="thickness"):
        el.influence_coefficients(thin, 8, 8, 1e-4, 1e-4)


def test_identical_split_layers_give_identical_kernel():
    one = el.LayeredModel((el.ElasticLayer(210e9, 0.3, 9.5e-3),), 210e9, 0.3)
    two = el.LayeredModel((el.ElasticLayer(210e9, 0.3, 5e-3), el.ElasticLayer(210e9, 0.3, 4.5e-3)),
                          210e9, 0.3, far_field=one.default_far_field())
    k1 = el.influence_coefficients(one, 20, 16, 4e-4, 5e-4)
    k2 = el.influence_coefficients(two, 20, 16, 4e-4, 5e-4)
    assert np.max(np.abs(k1 - k2)) <= 1e-10 * np.max(k1)


# --------------------------------------------------------------------------------------------
# Operator API
# --------------------------------------------------------------------------------------------
def test_operator_on_cup_grid_cached_and_read_only():
    grid = cup_grid(32, 24, 18e-3)
    op = el.deformation_operator(HS, grid)
    assert op is el.deformation_operator(HS, cup_grid(32, 24, 18e-3))
    assert op.ds_theta == pytest.approx(18e-3 * math.pi / 32)
    assert op.ds_phi == pytest.approx(18e-3 * math.pi / 24)
    tilted = el.deformation_operator(HS, grid, theta_m=math.pi / 3)
    assert tilted.ds_phi == pytest.approx(18e-3 * math.sin(math.pi / 3) * math.pi / 24)
    assert op.kernel.shape == (63, 47)
    with pytest.raises(ValueError):
        op.kernel[0, 0] = 1.0
    with pytest.raises(AttributeError):
        op.kernel = np.zeros((63, 47))
    with pytest.raises(ValueError, match="shape"):
        op(np.zeros((24, 32)))
    with pytest.raises(ValueError, match="theta_m"):
        el.deformation_operator(HS, grid, theta_m=0.0)
    # linear, symmetric (K even) and `out=` fills the given array
    rng = np.random.default_rng(3)
    p, q = rng.random((2, 32, 24))
    out = np.empty((32, 24))
    res = op(p, out=out)
    assert res is out
    np.testing.assert_allclose(op(2 * p + q), 2 * op(p) + op(q), rtol=1e-12, atol=0)
    assert np.sum(q * op(p)) == pytest.approx(np.sum(p * op(q)), rel=1e-12)
    assert op.coefficient(0, 0) == op.kernel[31, 23]


def test_time_work_unit_positive():
    t = el.time_work_unit(16, repeats=3, warmup=1)
    assert 0 < t and np.isfinite(t)  # a time, not a speed check (benchmarks measure those)


def test_work_unit_timer_times_as_often_as_asked_and_checks_its_count():
    timer = el.WorkUnitTimer(16, 12)
    times = timer(7)
    assert times.shape == (7,) and np.all(times > 0)
    assert timer(1, warmup=0).shape == (1,)
    with pytest.raises(ValueError, match="repeats = 0"):
        timer(0)


def test_layered_kernel_does_not_depend_on_the_callers_blas_threads():
    # the layered correction's cosine sums are matrix products; OpenBLAS splits their sums by
    # thread, so without the one-thread limit inside influence_coefficients a two-thread
    # process and a one-thread sweep worker built kernels differing in the last bits
    # (numpy 2.4 / OpenBLAS 0.3.31; tests/test_sweep.py compares their runs exactly)
    import threadpoolctl

    n, ds = 24, 0.018 * math.pi / 24
    kernels = []
    for threads in (1, 2):
        with threadpoolctl.threadpool_limits(limits=threads, user_api="blas"):
            kernels.append(el.influence_coefficients(PAPER, n, n, ds, ds))
    assert np.array_equal(kernels[0], kernels[1])
