"""Verification ladder, rungs 1–2 (DESIGN.md §5): the elastic kernels against closed forms.

* ``elastic/love-cell`` – Love's closed form for a uniformly loaded cell vs quadrature.
* ``elastic/dcfft`` – the DC-FFT operator: one loaded cell vs Love everywhere on the grid,
  and equality with direct O(N²) summation.
* ``elastic/hertz-flat`` – a Hertz pressure field vs Johnson's surface displacement, with the
  error falling under grid refinement.
* ``elastic/layered-frf`` – the layered frequency-response function: both limits, the one-layer
  closed form, stacked identical layers, a Chebyshev solution of the Navier equations and the
  paper's compliance ratios.
* ``elastic/layered-kernel`` – the layered influence coefficients: thick layers → half-space,
  convergence of the extended domain, and a Hertz load vs a Hankel-transform reference.

Total runtime about 2–3 s.
"""

from __future__ import annotations

import math

import numpy as np

from hipwear import elasticity as el
from hipwear import reference as ref
from hipwear.verification import Row, register

_E, _NU = 210e9, 0.3
_HS = el.HalfSpaceModel.from_materials(_E, _NU, _E, _NU)
_PAPER = el.LayeredModel(el.PAPER_CUP_LAYERS, _E, _NU)


def _hertz_field(a: float, p0: float, cells_per_radius: int, half_width: float):
    ds = a / cells_per_radius
    n = 2 * int(math.ceil(half_width * cells_per_radius))
    x = (np.arange(n) - (n - 1) / 2) * ds
    xx, yy = np.meshgrid(x, x, indexing="ij")
    r = np.hypot(xx, yy)
    return p0 * np.sqrt(np.clip(1 - (r / a) ** 2, 0.0, None)), r, ds, n


@register("elastic/love-cell")
def love_cell() -> list[Row]:
    """Love's ∬1/r of a rectangle vs polar / dblquad quadrature (epsrel 1e-12): tol 1e-9."""
    case = "elastic/love-cell"
    a, b = 1.0, 0.6
    rows = []
    for label, (x, y) in {"centre": (0.0, 0.0), "corner": (a, b), "edge": (a, 0.0),
                          "inside": (0.3, -0.2), "outside": (2.5, 1.7),
                          "far": (10.0, -3.0)}.items():
        rows.append(Row.compare(case, f"∬dA/r at the {label} (x={x}, y={y})",
                                ref.rectangle_integral_quadrature(x, y, a, b),
                                float(el.rectangle_potential(x, y, a, b)), 1e-9))
    return rows


@register("elastic/dcfft")
def dcfft() -> list[Row]:
    """One loaded cell vs Love at every cell; DC-FFT vs direct summation (round-off: 1e-12)."""
    case = "elastic/dcfft"
    rows = []
    nt, nph, ds_t, ds_p = 23, 17, 2.0e-4, 3.1e-4
    single = el.HalfSpaceModel.single_body(_E, _NU)
    for backend in el.available_backends():
        op = el.DeformationOperator(single, nt, nph, ds_t, ds_p, backend=backend)
        p = np.zeros((nt, nph))
        p[5, 12] = 7e6
        x = (np.arange(nt) - 5)[:, None] * ds_t
        y = (np.arange(nph) - 12)[None, :] * ds_p
        love = el.love_rectangle_displacement(x, y, ds_t / 2, ds_p / 2, 7e6, _E, _NU)
        err = np.max(np.abs(op(p) - love)) / np.max(love)
        rows.append(Row.check(case, f"one cell vs Love, max rel. error over grid ({backend})",
                              err, 1e-12))
    rng = np.random.default_rng(1)
    for name, model in (("half-space", _HS), ("layered", _PAPER)):
        op = el.DeformationOperator(model, 13, 9, 3e-4, 2.5e-4)
        p = rng.random((13, 9)) * 1e7
        direct = op.direct(p)
        err = np.max(np.abs(op(p) - direct)) / np.max(np.abs(direct))
        rows.append(Row.check(case, f"DC-FFT vs direct O(N²) sum, {name}", err, 1e-12))
    return rows


@register("elastic/hertz-flat")
def hertz_flat() -> list[Row]:
    """Hertz pressure on a flat grid vs Johnson (Eq. 3.41), composite modulus E* = E′/2.

    Error relative to the central deflection, grid-wide maximum; the midpoint rule on the √
    edge of the pressure converges like ds^1.5: 6.8e-3, 2.5e-3, 8.1e-4 at 8, 16, 32 cells per
    radius. Pass: < 1e-3 at 32, and each refinement at least halves the error.
    """
    case = "elastic/hertz-flat"
    a, p0 = 1e-3, 1e8
    e_star = _HS.composite_modulus / 2
    u0 = math.pi * p0 * a / (2 * e_star)
    errs = []
    rows = []
    for cpr in (8, 16, 32):
        p, r, ds, n = _hertz_field(a, p0, cpr, 2.0)
        d = el.DeformationOperator(_HS, n, n, ds, ds)(p)
        u = ref.hertz_surface_displacement(r, a, p0, e_star)
        errs.append(float(np.max(np.abs(d - u)) / u0))
        if cpr == 32:
            i0 = n // 2
            rows.append(Row.compare(case, "deflection at the cell nearest the centre (m)",
                                    float(u[i0, i0]), float(d[i0, i0]), 1e-3))
            rows.append(Row.check(case, "max |δ − u_Johnson| / u(0), 32 cells per radius",
                                  errs[-1], 1e-3))
    order = math.log(errs[0] / errs[2], 4.0)
    rows.append(Row.check(case, "error ratio 16/8 cells per radius", errs[1] / errs[0], 0.5))
    rows.append(Row.check(case, "error ratio 32/16 cells per radius", errs[2] / errs[1], 0.5))
    # Hertz's pressure has a square-root edge: the max-norm error of the cell-wise constant
    # pressure converges at order 1.5; ± 0.15 (10 %) covers the two ratios' own orders
    # (1.46 and 1.61, the edge cutting the cells differently at each size)
    rows.append(Row.compare(case, "observed order of convergence (expected ~1.5)", 1.5, order,
                            0.1))
    return rows


@register("elastic/layered-frf")
def layered_frf_case() -> list[Row]:
    """The layered FRF against limits, the one-layer formula and a Chebyshev Navier solution."""
    case = "elastic/layered-frf"
    rows = []
    lay = el.ElasticLayer(_E, _NU, 9.5e-3)
    t = lay.thickness
    rows.append(Row.compare(case, "kt = 50: half-space 2(1−ν²)/(Ek)",
                            float(ref.halfspace_frf(50 / t, _E, _NU)),
                            float(el.layered_frf(50 / t, [lay])), 1e-12))
    rows.append(Row.compare(case, "kt = 1e-5: constrained column t(1−2ν)/(2μ(1−ν))",
                            ref.constrained_column_compliance(t, _E, _NU),
                            float(el.layered_frf(1e-5 / t, [lay])), 1e-8))
    k = np.logspace(-4, 2, 25) / t
    closed = ref.single_layer_frf(k, _E, _NU, t)
    one = el.layered_frf(k, [lay])
    two = el.layered_frf(k, [el.ElasticLayer(_E, _NU, 0.4 * t), el.ElasticLayer(_E, _NU, 0.6 * t)])
    rows.append(Row.check(case, "N=1 vs closed form, max rel. error, kt∈[1e-4,1e2]",
                          float(np.max(np.abs(one / closed - 1))), 1e-9))
    rows.append(Row.check(case, "two identical layers vs closed form, max rel. error",
                          float(np.max(np.abs(two / closed - 1))), 1e-9))
    layers = [(x.youngs_modulus, x.poisson_ratio, x.thickness) for x in el.PAPER_CUP_LAYERS]
    for lam in (5e-3, 20e-3, 50e-3, 200e-3):
        kk = 2 * math.pi / lam
        rows.append(Row.compare(case, f"paper stack vs Chebyshev Navier BVP, λ = {lam*1e3:g} mm",
                                ref.layered_mode_chebyshev(kk, layers, 48),
                                float(el.layered_frf(kk, el.PAPER_CUP_LAYERS)), 1e-6))
    top = el.PAPER_CUP_LAYERS[0]
    for lam, claim in ((20e-3, 1.1), (50e-3, 3.4)):
        kk = 2 * math.pi / lam
        ratio = float(el.layered_frf(kk, el.PAPER_CUP_LAYERS)
                      / ref.halfspace_frf(kk, top.youngs_modulus, top.poisson_ratio))
        rows.append(Row.compare(case, f"compliance / half-space at λ = {lam*1e3:g} mm "
                                "(DESIGN: about)", claim, ratio, 0.05))
    return rows


@register("elastic/layered-kernel")
def layered_kernel() -> list[Row]:
    """Layered influence coefficients: thick-layer limit, domain convergence, Hertz vs Hankel."""
    case = "elastic/layered-kernel"
    rows = []
    # thick layer: K − K_hs → a uniform offset A/(2πt)∫(tF(x/t) − c/x)x dx
    n, ds = 48, 5e-4
    kh = el.influence_coefficients(_HS, n, n, ds, ds)
    c = 2 * (1 - _NU**2) / _E
    x, w = np.polynomial.legendre.leggauss(32)
    edges = np.linspace(0.0, 40.0, 161)
    xs = (0.5 * (edges[1:] + edges[:-1])[:, None] + 0.5 * np.diff(edges)[:, None] * x).ravel()
    ws = (0.5 * np.diff(edges)[:, None] * w).ravel()
    integral = float(np.sum(ws * (ref.single_layer_frf(xs, _E, _NU, 1.0) * xs - c)))
    for t in (1.0, 10.0):
        model = el.LayeredModel((el.ElasticLayer(_E, _NU, t),), _E, _NU)
        diff = el.influence_coefficients(model, n, n, ds, ds) - kh
        rows.append(Row.compare(case, f"t = {t:g} m: centre offset K − K_hs (m/Pa)",
                                ds * ds * integral / (2 * math.pi * t), float(diff[n - 1, n - 1]),
                                1e-3))
        rows.append(Row.check(case, f"t = {t:g} m: max |K − K_hs| / K_hs(0)",
                              float(np.max(np.abs(diff)) / kh[n - 1, n - 1]), 2e-4 / t))
    # convergence of the extended domain, paper stack, Hertz load a = 6 mm, 8 cells per radius
    a, p0 = 6e-3, 36e6
    p, r, ds, n = _hertz_field(a, p0, 8, 2.0)
    base = el.influence_coefficients(_HS, n, n, ds, ds)

    def deflection(ff: float) -> np.ndarray:
        kern = base + el._layered_cup_correction(_PAPER, n, n, ds, ds, far_field=ff,
                                                 check_tail=False)
        return el.DeformationOperator(_HS, n, n, ds, ds, kernel=kern, backend="scipy")(p)

    ref_d = deflection(1.6)
    centre = float(ref_d[n // 2, n // 2])
    # the 50 mm far field already changes the deflection by less than 0.1 % (3.6e-4 measured),
    # and every longer one by less than the one before
    prev = 1e-3
    for ff in (0.05, 0.1, 0.2, 0.4):
        e = float(np.max(np.abs(deflection(ff) - ref_d)) / centre)
        rows.append(Row.check(case, f"far field {ff*1e3:g} mm vs 1.6 m: max rel. change "
                              "(must fall)", e, prev))
        prev = e
    default = el.DeformationOperator(_PAPER, n, n, ds, ds)(p)
    rows.append(Row.check(case, f"default far field ({_PAPER.default_far_field()*1e3:g} mm) vs "
                          "1.6 m: max rel. change", float(np.max(np.abs(default - ref_d))
                                                          / centre), 1e-6))
    # Hertz load on the paper stack + head: DC-FFT vs Johnson + Hankel quadrature of the FRF
    p, r, ds, n = _hertz_field(a, p0, 32, 1.6)
    d = el.DeformationOperator(_PAPER, n, n, ds, ds)(p)
    top = el.PAPER_CUP_LAYERS[0]
    ct = top.halfspace_compliance
    i0 = n // 2
    rr = r[i0, i0:]
    corr = np.array([ref.axisymmetric_deflection_hankel(
        lambda k: el.layered_frf(k, el.PAPER_CUP_LAYERS) - ct / k,
        lambda k: ref.hertz_radial_spectrum(k, a, p0), q, k_max=40 / top.thickness, length=a)
        for q in rr])
    total = ref.hertz_surface_displacement(rr, a, p0, _HS.composite_modulus / 2) + corr
    rows.append(Row.compare(case, "paper stack, Hertz a=6 mm: deflection near the centre (m)",
                            float(total[0]), float(d[i0, i0]), 1e-3))
    rows.append(Row.check(case, "paper stack, Hertz: max |δ − ref| / ref(0) along a radius",
                          float(np.max(np.abs(d[i0, i0:] - total)) / total[0]), 1e-3))
    return rows
