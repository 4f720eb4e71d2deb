"""Verification cases of the lubrication model (DESIGN §5.3–§5.6)."""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from ..grid import cup_grid
from ..lubrication import reynolds
from . import Row, register


def squeeze_film_pressure(cos_psi, radius, clearance, e, e_dot, viscosity):
    """Closed-form squeeze-film pressure p(ψ) = (3ηR²ė/e)[1/(c − e cosψ)² − 1/c²] (DESIGN §5.3)."""
    return 3.0 * viscosity * radius**2 * e_dot / e * (
        1.0 / (clearance - e * cos_psi) ** 2 - 1.0 / clearance**2
    )


def squeeze_film_load(radius, clearance, e, e_dot, viscosity):
    """Closed-form load ∫ p cosψ dA of the squeeze film over the hemisphere (N)."""
    c = clearance
    bracket = (c / (c - e) - 1.0 + np.log((c - e) / c)) / e**2 - 1.0 / (2.0 * c**2)
    return 2.0 * np.pi * radius**2 * 3.0 * viscosity * radius**2 * e_dot / e * bracket


def squeeze_film_solution(n: int, eps_ratio: float = 0.5, radius: float = 0.018,
                          clearance: float = 25e-6, viscosity: float = 1e-3,
                          approach_speed: float = 1e-6):
    """Solve the rigid isoviscous squeeze film (head approaching along the cup axis y).

    Returns the grid, the numerical pressure, the closed-form pressure and the two loads.
    The film is h = c − e cosψ with cosψ = n_y; ∂h/∂t = −ė cosψ (exact rate).
    """
    g = cup_grid(n, n, radius)
    geom = reynolds.face_geometry(g)
    e = eps_ratio * clearance
    cos_psi = geom.normals[1]
    h = clearance - e * cos_psi
    eps = h**3 / viscosity
    zero = np.zeros(3)
    ut, up = reynolds.velocity_fluxes(g, zero)
    a_mat, _ = reynolds.jacobians(geom, np.zeros(g.shape), h, eps, 3 * h**2 / viscosity,
                                  ut, up, np.inf)
    # L(p) = A p − 12 A_i ∂h/∂t = 0
    rhs = 12.0 * geom.area * (-approach_speed * cos_psi)
    p = spla.spsolve(a_mat.tocsc(), rhs.ravel()).reshape(g.shape)
    p_ref = squeeze_film_pressure(cos_psi, radius, clearance, e, approach_speed,
                                            viscosity)
    w_num = float(np.sum(p * geom.area * cos_psi))
    w_ref = squeeze_film_load(radius, clearance, e, approach_speed, viscosity)
    return g, p, p_ref, w_num, w_ref


@register("squeeze film (rigid, isoviscous)", label="squeeze film")
def case_squeeze_film() -> list[Row]:
    rows = []
    errs = []
    sizes = (32, 64, 128)
    for n in sizes:
        _, p, p_ref, w_num, w_ref = squeeze_film_solution(n)
        err = float(np.abs(p - p_ref).max() / np.abs(p_ref).max())
        errs.append(err)
        # second-order scheme: measured errors are ≈ 0.85/n² (pressure) and ≈ 1.2/n² (load);
        # the bounds allow 1.7× that, so a first-order slip (error ∝ 1/n) fails them.
        rows.append(Row.compare("squeeze film", f"load, {n}x{n}", w_ref, w_num, 2.0 / n**2))
        rows.append(Row.check("squeeze film", f"max pressure error / p_max, {n}x{n}", err,
                              1.5 / n**2))
    order = float(np.log(errs[-2] / errs[-1]) / np.log(2.0))
    # second-order finite volumes: the observed order must be close to 2
    rows.append(Row.compare("squeeze film", "observed order of accuracy (pressure)", 2.0, order,
                            0.15))
    return rows


# --- the Couette term against its closed form ------------------------------------------------
def couette_transport_error(n: int, scheme: int, radius: float = 0.018,
                            omega=(0.4, 1.3, 0.0), axis=(0.6, 0.8, 0.0)) -> float:
    """Error of the discrete Couette term of Eq. 13 against its closed form, for a smooth film.

    The film h(n) = c [1 + 0.8 (n·m)²] on the rigid rotation v = ω × R n (Eq. 7–8) has, since v
    is divergence free, ∇·(h v) = v·∇h = (ω × n)·∇ₙh = 1.6 c (n·m) m·(ω × n) exactly. The
    residual of :func:`reynolds.residual` with p = 0 is −6 Σ_f s_f h_f U_f, so −L/(6A) is the
    scheme's cell average of ∇·(h v). Returns the area-weighted L1 error relative to the L1
    norm of the exact field, over the cells at least n/8 cells from the mesh edges (the
    rim faces are first order in both schemes by construction: zero-gradient film outside).
    First-order upwind (``scheme=1``) converges at order 1; the minmod-limited scheme
    (``scheme=2``) at order 2 in this norm (order 1 in the max norm: the limiter clips to
    first order at the film's extrema along the flow).
    """
    g = cup_grid(n, n, radius)
    geom = reynolds.face_geometry(g)
    w = np.asarray(omega, float)
    m = np.asarray(axis, float)
    nrm = geom.normals
    c = 25e-6
    nm = np.tensordot(m, nrm, axes=1)
    h = c * (1.0 + 0.8 * nm**2)
    exact = 1.6 * c * nm * np.tensordot(m, np.cross(w, nrm, axis=0), axes=1)
    ut, up = reynolds.velocity_fluxes(g, w)
    res = reynolds.residual(geom, np.zeros(g.shape), h, np.zeros(g.shape), ut, up, None,
                            np.inf, scheme)
    num = -res / (6.0 * geom.area)
    k = max(1, n // 8)
    inner = (slice(k, -k), slice(k, -k))
    a = geom.area[inner]
    return float(np.sum(np.abs(num - exact)[inner] * a) / np.sum(np.abs(exact)[inner] * a))


@register("Couette term: order of accuracy", label="Couette term")
def case_couette_order() -> list[Row]:
    """Observed L1 order of the discrete ∇·(h v) of both Couette schemes (64² → 128²) against
    the closed form of :func:`couette_transport_error`: 1.00 and 1.95 measured (0.97–1.00 and
    1.76–1.98 over the doublings from 16² to 256²)."""
    case = "Couette term"
    rows = []
    for scheme, order in ((1, 1.0), (2, 2.0)):
        e64, e128 = (couette_transport_error(n, scheme) for n in (64, 128))
        rows.append(Row.compare(case, f"scheme {scheme}: observed L1 order of div(h v), "
                                      "64² → 128²", order, np.log2(e64 / e128), 0.05))
    return rows


# --- steady EHL against Hamrock–Dowson (DESIGN §5.4) -------------------------------------------
CoCrMo = (210e9, 0.3)


def hamrock_dowson_films(load, surface_speed, viscosity, r_x, modulus):
    """Jin, Dowson & Fisher (1997) isoviscous–elastic films at ellipticity 1 (DESIGN §5.4):
    h_min = 2.80 R_x U^0.65 W^−0.21, h_c = 3.34 R_x U^0.64 W^−0.22 with U = ηu/(E′R_x),
    u = entraining speed = half the sliding speed, W = w/(E′R_x²). Returns (h_min, h_c), m."""
    u = 0.5 * surface_speed
    big_u = viscosity * u / (modulus * r_x)
    big_w = load / (modulus * r_x**2)
    return (2.80 * r_x * big_u**0.65 * big_w**-0.21, 3.34 * r_x * big_u**0.64 * big_w**-0.22)


def _newtonian_solver(grid, model, viscosity, boundary_film, max_iterations=150,
                      scheme=None):
    from ..elasticity import deformation_operator
    from ..lubrication.ehl import EHLSolver, SolverSettings

    op = deformation_operator(model, grid)
    return EHLSolver(grid, op, op.kernel, lambda r: np.full(np.shape(r), viscosity),
                     lambda r: np.zeros(np.shape(r)),
                     SolverSettings(boundary_film=boundary_film, max_iterations=max_iterations,
                                    couette_scheme=scheme or SolverSettings.couette_scheme))


def _hip_step(n, load, angular_speed, viscosity, dry=False, boundary_film=1e-9,
              radius=0.018, clearance=25e-6, inclination=np.radians(45.0), scheme=None):
    """A steady solve of the paper's joint (half-space, Newtonian), load along the superior
    direction, flexion about the medial–lateral axis. Returns (grid, solver, solution, E′, R_x)."""
    from ..elasticity import HalfSpaceModel
    from ..lubrication.ehl import StepInput

    model = HalfSpaceModel.from_materials(*CoCrMo, *CoCrMo)
    g = cup_grid(n, n, radius)
    solver = _newtonian_solver(g, model, viscosity, boundary_film, scheme=scheme)
    v = np.array([-np.sin(inclination), np.cos(inclination), 0.0])
    m = np.array([np.cos(inclination), np.sin(inclination), 0.0])
    inp = StepInput(load=load * v, omega=angular_speed * m, h_static=np.full(g.shape, clearance))
    sol = solver.solve_cold(inp, model.composite_modulus, clearance, dry=dry)
    return g, solver, sol, model.composite_modulus, radius * (radius + clearance) / clearance


def steady_hip(n: int, load: float, angular_speed: float, viscosity: float,
               boundary_film: float = 1e-9, radius: float = 0.018, clearance: float = 25e-6,
               inclination: float = np.radians(45.0), scheme: int | None = None):
    """Steady EHL of the paper's joint (half-space, Newtonian); ``scheme`` is the Couette
    scheme (``SolverSettings.couette_scheme``; ``None``: its default).
    Returns (solution, E′, R_x)."""
    _, _, sol, e_mod, r_x = _hip_step(n, load, angular_speed, viscosity, False, boundary_film,
                                      radius, clearance, inclination, scheme)
    return sol, e_mod, r_x


def steady_ball_on_plane(n: int, load: float, surface_speed: float, viscosity: float,
                         r_x: float, boundary_film: float = 1e-9, half_width: float = 3.0,
                         big_radius: float = 1.0, scheme: int | None = None):
    """The same solver on a ball-on-plane contact of equivalent radius ``r_x``.

    A patch of a sphere of radius 1 m around the load direction (so the contact, a ≈ 6 mm, is
    flat to a/R ≈ 0.006) with the rigid gap s²/(2R_x) of a ball on a plane, the same
    half-space and fluid, and the same sliding speed. ``half_width`` is in Hertz radii.
    Returns (solution, grid, Hertz a)."""
    from ..elasticity import HalfSpaceModel
    from ..grid import patch_grid
    from ..lubrication.ehl import StepInput

    model = HalfSpaceModel.from_materials(*CoCrMo, *CoCrMo)
    e_mod = model.composite_modulus
    a = (3.0 * load * r_x / (2.0 * e_mod)) ** (1.0 / 3.0)
    w = half_width * a / big_radius
    g = patch_grid(n, n, big_radius, (np.pi / 2 - w, np.pi / 2 + w),
                   (np.pi / 2 - w, np.pi / 2 + w))
    solver = _newtonian_solver(g, model, viscosity, boundary_film, scheme=scheme)
    th, ph = g.mesh()
    s2 = big_radius**2 * ((th - np.pi / 2) ** 2 + (ph - np.pi / 2) ** 2)
    # load along the patch centre normal (0, 1, 0); sliding along θ: ω about x
    inp = StepInput(load=np.array([0.0, load, 0.0]),
                    omega=np.array([surface_speed / big_radius, 0.0, 0.0]),
                    h_static=1e-6 + s2 / (2.0 * r_x))
    sol = solver.solve_cold(inp, e_mod, big_radius**2 / r_x)
    return sol, g, a


def dry_ball_on_plane(n: int = 64, load: float = 3000.0, r_x: float = 0.018 * 0.018025 / 25e-6,
                      half_width: float = 2.0, big_radius: float = 1.0):
    """The dry contact of the step solver (``solve_cold(..., dry=True)``) on a ball on a plane
    (a patch of a 1 m sphere, a/R ≈ 0.006, the rigid gap s²/(2R_x), the paper's CoCrMo
    half-spaces), where Hertz is exact: Returns (contact radius of the loaded cells' area,
    p_max, Hertz a, Hertz p₀). Measured: p_max −0.14 / −0.08 / −0.03 / −0.017 % from p₀ at
    48² / 64² / 96² / 128² (12–32 cells per radius, order ≈ 2); the radius +1.7 / +0.5 /
    +0.5 / +0.5 %, the loaded cells' edge a fraction of a cell out (session 45)."""
    from ..elasticity import HalfSpaceModel
    from ..grid import patch_grid
    from ..lubrication.ehl import StepInput

    model = HalfSpaceModel.from_materials(*CoCrMo, *CoCrMo)
    e_mod = model.composite_modulus
    a_h, p0_h = hertz_contact(load, r_x, e_mod)
    w = half_width * a_h / big_radius
    g = patch_grid(n, n, big_radius, (np.pi / 2 - w, np.pi / 2 + w),
                   (np.pi / 2 - w, np.pi / 2 + w))
    solver = _newtonian_solver(g, model, 1e-3, 1e-9)
    th, ph = g.mesh()
    s2 = big_radius**2 * ((th - np.pi / 2) ** 2 + (ph - np.pi / 2) ** 2)
    inp = StepInput(load=np.array([0.0, load, 0.0]), omega=np.zeros(3),
                    h_static=1e-6 + s2 / (2.0 * r_x))
    sol = solver.solve_cold(inp, e_mod, big_radius**2 / r_x, dry=True)
    a_num = float(np.sqrt(np.sum(solver.geom.area[sol.p > 0]) / np.pi))
    return a_num, float(sol.p_max), a_h, p0_h


def hertz_contact(load: float, r_x: float, modulus: float) -> tuple[float, float]:
    """Hertz point contact with equivalent radius R_x and E′ = 2E*: (a, p₀) (DESIGN §5.5)."""
    a = (3.0 * load * r_x / (2.0 * modulus)) ** (1.0 / 3.0)
    return a, 3.0 * load / (2.0 * np.pi * a * a)


@register("dry contact and its low-speed EHL limit", label="dry contact")
def case_dry_contact() -> list[Row]:
    rows = []
    n, w = 96, 3000.0
    g, solver, dry, e_mod, r_x = _hip_step(n, w, 0.0, 1e-3, dry=True)
    a_h, p0_h = hertz_contact(w, r_x, e_mod)
    area = float(np.sum(solver.geom.area[dry.p > 0]))
    # contact radius as the arc of the spherical cap of the same area
    a_num = g.radius * np.arccos(1.0 - area / (2 * np.pi * g.radius**2))
    # Hertz is only approximate at a/R ≈ 0.35 (conformal contact, DESIGN §5.5): the discrete
    # solution sits 2 % (radius) and 9 % (peak) from it, unchanged from 96² to 128² (39.07 vs
    # 39.09 MPa); the bounds leave room for that modelling difference, not for the numerics
    rows.append(Row.compare("dry contact", "contact radius vs Hertz (m)", a_h, a_num, 0.05))
    rows.append(Row.compare("dry contact", "peak pressure vs Hertz (Pa)", p0_h, dry.p_max, 0.12))
    # where Hertz is exact (a ball on a plane, a/R ≈ 0.006) the same dry solver meets it to
    # the discretisation: p₀ to order 2 (0.08 % at 64²), the radius to the loaded cells' edge
    a_bp, p_bp, a_ref, p_ref = dry_ball_on_plane(64)
    rows.append(Row.compare("dry contact", "ball on plane 64²: peak pressure vs Hertz (Pa)",
                            p_ref, p_bp, 5e-3))
    rows.append(Row.compare("dry contact", "ball on plane 64²: contact radius vs Hertz (m)",
                            a_ref, a_bp, 0.02))
    # EHL at a very low speed: the film vanishes and the pressure tends to the dry one
    _, _, slow, _, _ = _hip_step(n, w, 1e-3, 1e-3)
    rows.append(Row.compare("dry contact", "EHL p_max at 1e-3 rad/s vs dry p_max (Pa)",
                            dry.p_max, slow.p_max, 0.03))
    loaded = float(np.sum(solver.geom.area[slow.p > 0.01 * slow.p_max]))
    dry_loaded = float(np.sum(solver.geom.area[dry.p > 0.01 * dry.p_max]))
    rows.append(Row.compare("dry contact", "EHL area with p > 1 % p_max at 1e-3 rad/s vs dry (m²)",
                            dry_loaded, loaded, 0.05))
    return rows


def observed_order(sizes, values) -> float:
    """The order p of a quantity on three meshes of n cells per direction, from
    (v₂ − v₁)/(v₃ − v₂) = (n₁⁻ᵖ − n₂⁻ᵖ)/(n₂⁻ᵖ − n₃⁻ᵖ) (error ∝ n⁻ᵖ; any refinement ratios).
    ``nan`` where the differences change sign (not in the asymptotic range)."""
    from scipy.optimize import brentq

    n1, n2, n3 = (float(n) for n in sizes)
    v1, v2, v3 = (float(v) for v in values)
    q = (v2 - v1) / (v3 - v2)
    if not (np.isfinite(q) and q > 0):
        return float("nan")

    def f(p):
        return (n1**-p - n2**-p) / (n2**-p - n3**-p) - q

    try:
        return float(brentq(f, 0.05, 8.0))
    except ValueError:
        return float("nan")


def richardson_limit(sizes, values, order: float) -> float:
    """Richardson extrapolation of a quantity on two meshes to n → ∞ (error ∝ n⁻ᵖ)."""
    (n1, n2), (v1, v2) = sizes, values
    return float(v2 + (v2 - v1) / ((n2 / n1) ** order - 1.0))


#: (load N, angular speed rad/s, viscosity Pa s): spans 0.3–3 kN and 0.5–3 rad/s
HD_CASES = ((3000.0, 1.5, 0.9e-3), (300.0, 3.0, 0.9e-3), (3000.0, 0.5, 2.5e-3),
            (1000.0, 3.0, 10e-3))


def hd_table(sizes=(64, 96, 128), cases=HD_CASES, bop_size: int = 128,
             scheme: int | None = None) -> list[dict]:
    """Steady films of the hip and of a ball on a plane with the same R_x, against
    Hamrock–Dowson, for several grids (the table of docs/verification.md); ``scheme`` is the
    Couette scheme (``None``: the default)."""
    out = []
    for w, om, eta in cases:
        r, c = 0.018, 25e-6
        r_x = r * (r + c) / c
        e_mod = 2.0 / (2 * (1 - CoCrMo[1] ** 2) / CoCrMo[0])
        hm, hc = hamrock_dowson_films(w, om * r, eta, r_x, e_mod)
        u = 0.5 * om * r
        moes_m = (w / (e_mod * r_x**2)) * (2 * eta * u / (e_mod * r_x)) ** -0.75
        row = dict(load=w, angular_speed=om, viscosity=eta, moes_m=moes_m, hd_h_min=hm,
                   hd_h_c=hc, hip={})
        for n in sizes:
            sol, _, _ = steady_hip(n, w, om, eta, scheme=scheme)
            row["hip"][n] = (sol.h_min, sol.h_central)
        bop, _, _ = steady_ball_on_plane(bop_size, w, om * r, eta, r_x, scheme=scheme)
        row["ball_on_plane"] = (bop.h_min, bop.h_central)
        out.append(row)
    return out


def couette_scheme_table(sizes=(96, 128, 192), cases=HD_CASES[1::2],
                         schemes=(1, 2)) -> list[dict]:
    """Steady hip films (h_min, h_c) with the first-order and the second-order (the default
    since session 13) Couette scheme on several grids: the two approach the mesh-converged
    film from opposite sides (docs/verification.md). The default cases are the ones whose
    side lobes are resolved (300 N and 1000 N). The default scheme's films are
    :func:`hd_table`'s hip films (``scheme=None``), so a caller that has that table may ask
    for ``schemes=(1,)`` only."""
    out = []
    for w, om, eta in cases:
        for scheme in schemes:
            films = {}
            for n in sizes:
                sol, _, _ = steady_hip(n, w, om, eta, scheme=scheme)
                films[n] = (sol.h_min, sol.h_central)
            out.append(dict(load=w, angular_speed=om, viscosity=eta, scheme=scheme,
                            films=films))
    return out


@register("steady EHL vs Hamrock-Dowson", label="steady EHL")
def case_hamrock_dowson() -> list[Row]:
    """The steady cases whose contact 96² resolves (300 N, 1000 N: the 96² films are within
    3.5 % of their 192² ones). At 3 kN (Moes M ≈ 500) the 96² central film is still ≈ 15 %
    below its mesh limit (1.0 / 27.9 / 29.7 / 31.4 / 32.1 nm at 64²–256², limit ≈ 33 nm), so
    those cases are compared on finer meshes in docs/verification.md, not here."""
    rows = []
    for w, om, eta in HD_CASES[1::2]:
        r, c = 0.018, 25e-6
        r_x = r * (r + c) / c
        h96, _, _ = steady_hip(96, w, om, eta)
        tag = f"{w:.0f} N, {om:g} rad/s, {eta * 1e3:g} mPa s"
        if w == 300.0:
            # grid convergence of the central film: the second-order default converges at
            # its order, 70.80 / 72.20 / 73.21 nm at 96² / 128² / 192² (order 1.95)
            h128, _, _ = steady_hip(128, w, om, eta)
            h192, _, _ = steady_hip(192, w, om, eta)
            films = (h96.h_central, h128.h_central, h192.h_central)
            order = observed_order((96, 128, 192), films)
            rows.append(Row.compare("steady EHL", f"h_c observed order 96² → 128² → 192² ({tag})",
                                    2.0, order, 0.15))
            limit = richardson_limit((128, 192), films[1:], order)
            rows.append(Row.compare("steady EHL", f"h_c 192² vs its Richardson limit ({tag})",
                                    limit, films[2], 0.02))
        # the conformal joint against a ball on a plane of the same R_x: the geometry effect
        # (a/R ≈ 0.1–0.2), 2.9 % / 0.6 % measured at 96² for 300 / 1000 N; the bound leaves
        # room for that only. It compares the solver with itself: its own errors are for the
        # dry ball-on-plane rows (Hertz) and the Hamrock–Dowson row below
        bop, _, _ = steady_ball_on_plane(96, w, om * r, eta, r_x)
        rows.append(Row.compare("steady EHL", f"h_c hip vs ball-on-plane ({tag})",
                                bop.h_central, h96.h_central, 0.05))
    # the solver on the ball on a plane inside the range the formula was fitted on (M ≈ 1.5)
    w, speed, eta = 300.0, 0.27, 10e-3
    r_x = 0.018 * 0.018025 / 25e-6
    e_mod = 2.0 / (2 * (1 - CoCrMo[1] ** 2) / CoCrMo[0])
    bop, _, _ = steady_ball_on_plane(96, w, speed, eta, r_x)
    hm, hc = hamrock_dowson_films(w, speed, eta, r_x, e_mod)
    # Hamrock–Dowson's formula is a fit to their own numerical films (a few per cent), and
    # the 96² film is ≈ 3 % from its mesh limit: 10 % (6.6 % measured)
    rows.append(Row.compare("steady EHL", "ball-on-plane h_c vs Hamrock-Dowson (M = 1.5)", hc,
                            bop.h_central, 0.10))
    return rows


def prosim_cycle_invariants(n: int = 32, steps: int = 20):
    """A periodic ProSim cycle of the paper's joint (layered cup, Cross fluid) on a coarse grid."""
    from ..config import preset
    from ..lubrication.cycle import run_periodic_cycle
    from ..model import build_model, cycle_settings

    sc = preset("quick")
    sc = sc.model_copy(update={"numerics": sc.numerics.model_copy(
        update={"n_theta": n, "n_phi": n, "steps_per_cycle": steps})})
    model = build_model(sc)
    s = model.samples
    cyc = run_periodic_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(), model.cold,
                             settings=cycle_settings(sc))
    return model, cyc


def _rerun_rows(model, cyc) -> list[Row]:
    """DESIGN §3.7's definition of periodic: re-running the cycle changes h_min and the wear
    per cycle by less than the tolerance. The cycle's own test (end state = start state) is
    checked here against that definition by re-running it once."""
    from ..lubrication.cycle import run_cycle
    from ..wear import WearLaw, wear_depth

    s = model.samples
    again = run_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(), model.cold,
                      previous=cyc)
    w = model.scenario.wear
    law = WearLaw(w.wear_coefficient, w.exponent, w.roughness, w.lambda_cutoff)
    area = model.grid.cell_areas()

    def volume(c):
        return float(sum(np.sum(wear_depth(law, c.p[k], model.solver.speed(s.omega[k]), c.h[k],
                                           s.dt) * area) for k in range(c.n_steps)))

    tol = model.scenario.numerics.periodicity_tolerance
    v0, v1 = volume(cyc), volume(again)
    return [
        Row.check("ProSim cycle", "re-run: max_k |Δh_min,k|/h_min,k",
                  float(np.max(np.abs(again.h_min - cyc.h_min) / cyc.h_min)), tol),
        Row.check("ProSim cycle", "re-run: |Δ cup wear per cycle| / wear",
                  abs(v1 - v0) / max(v0, 1e-300), tol),
    ]


@register("invariants of a ProSim cycle", label="ProSim cycle")
def case_cycle_invariants() -> list[Row]:
    """The load balance recomputed from the cycle's final pressures and the grid's cell areas
    and normals (not the solver's own residual),
    h ≥ h_b, and periodicity by a re-run. (p ≥ 0, finite fields and the cycle's own
    periodicity test hold by construction, or the solver raises: not rows here.)"""
    model, cyc = prosim_cycle_invariants()
    hb = model.scenario.wear.boundary_film
    # Eq. 18–19 from p, the exact cell areas and the cells' normals
    geom = reynolds.face_geometry(model.grid)
    area = model.grid.cell_areas()
    load = model.samples.load
    balance = max(float(np.linalg.norm(np.einsum("ij,cij->c", cyc.p[k] * area, geom.normals)
                                       - load[k]) / np.linalg.norm(load[k]))
                  for k in range(cyc.n_steps))
    rows = [
        Row.check("ProSim cycle", "max |Σ p A n − W|/|W| over the steps, from p (Eq. 18–19)",
                  balance, model.scenario.numerics.load_tolerance),
        # h ≥ h_b holds to the solver's tolerance: |Φ| ≤ tol·p_ref in the contact branch means
        # h − h_b ≥ −tol·p_ref·K₀₀ (K₀₀ the self-influence coefficient)
        Row.check("ProSim cycle", "max(h_b − h)/h_b over the steps (h ≥ h_b)",
                  float(max(0.0, (hb - cyc.h.min()) / hb)),
                  2.0 * model.scenario.numerics.pressure_tolerance * float(cyc.p_max.max())
                  * model.solver.k_self / hb),
        *_rerun_rows(model, cyc),
    ]
    return rows


def _worn_prosim():
    """The ProSim cycle of :func:`prosim_cycle_invariants` and the same joint after a
    wear-like change of the surfaces (the cycle's own wear pattern, 200 nm deep): the model,
    the unworn periodic cycle, the worn static film, the worn cycle's periodic solution of
    whole re-runs to 1e-6 from the unworn one, the cup wear depth of a cycle (a function) and
    the cell areas."""
    from ..lubrication.cycle import CycleSettings, run_periodic_cycle
    from ..wear import WearLaw, wear_depth

    model, cyc = prosim_cycle_invariants()
    s = model.samples
    solver = model.solver
    w = model.scenario.wear
    law = WearLaw(w.wear_coefficient, w.exponent, w.roughness, w.lambda_cutoff)

    def depth(c):
        return sum(wear_depth(law, c.p[k], solver.speed(s.omega[k]), c.h[k], s.dt)
                   for k in range(c.n_steps))

    d = depth(cyc)
    worn = model.h_static() + d * (200e-9 / d.max())
    solver.reset()
    exact = run_periodic_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, cyc,
                               CycleSettings(periodicity_tolerance=1e-6, join=False,
                                             max_cycles=40))
    return model, cyc, worn, exact, depth, model.grid.cell_areas()


@register("a ProSim cycle marched in segments", label="cycle segments")
def case_cycle_segments() -> list[Row]:
    """numerics.cycle_segments (lubrication.cycle.run_segmented_cycle): after a wear-like
    change of the surfaces (the cycle's own wear pattern, 200 nm deep), the cycle marched in
    1, 2 and 4 segments, each from its own start film, against the periodic cycle of whole
    re-runs to 1e-6. One segment is the sequential march bit for bit. Every junction (the
    sequential march has one, at the cycle's end) ends within the periodicity tolerance
    (1e-3 here, the paper's), and each adds at most that to the films after it before the
    march's contraction damps it, so with S segments each loaded cell's film agrees within
    S × the tolerance, and the cycle's wear within 2.24 × that (λ^-2.24). Measured: 4.0e-4,
    7.8e-4 and 1.3e-3 for 1, 2 and 4 segments (the last of 5 steps each)."""
    from ..lubrication.cycle import (
        CycleSettings,
        run_periodic_cycle,
        run_segment,
        run_segmented_cycle,
    )

    model, cyc, worn, exact, depth, area = _worn_prosim()
    s = model.samples
    solver = model.solver
    tol = 1e-3
    st = CycleSettings(periodicity_tolerance=tol)
    solver.reset()
    one = run_periodic_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, cyc, st)
    w_exact = float(np.sum(depth(exact) * area))
    loaded = exact.p > 0

    def execute(tasks):
        return [run_segment(solver, s.load, s.omega, s.dt, model.cold, st, t) for t in tasks]

    rows = []
    for segments in (1, 2, 4):
        solver.reset()
        seg = run_segmented_cycle(execute, s.n_steps, s.dt, worn, cyc, st, segments)
        tag = f"{segments} segment{'s' if segments > 1 else ''}"
        if segments == 1:
            rows.append(Row.check("cycle segments", "1 segment: max |h − h_sequential| "
                                  "(bit for bit)", float(np.max(np.abs(seg.h - one.h))), 0.0))
        rows.append(Row.check("cycle segments", f"{tag}: max loaded |h − h_periodic|/h",
                              float(np.max(np.abs(seg.h - exact.h)[loaded]
                                           / exact.h[loaded])), segments * tol))
        rows.append(Row.compare("cycle segments", f"{tag}: cup wear per cycle", w_exact,
                                float(np.sum(depth(seg) * area)), 2.24 * segments * tol))
    return rows


@register("a worn ProSim cycle started from the halved mesh", label="coarse worn start")
def case_coarse_worn_cycle() -> list[Row]:
    """simulation.coarse_worn_cycle, the start of a running-in wear update: the worn cycle of
    the segments case (32², 20 steps) started from its own periodic cycle on the 16² mesh
    (worn part of the static film restricted by 2×2 means, periodic to 1e-2 there,
    interpolated back), instead of from the unworn cycle. The fine cycle is then solved and
    tested as any other (one junction, at the cycle's end), so its films agree with the
    periodic cycle of whole re-runs to 1e-6 within the tolerance (1e-3) and its wear within
    2.24 × that (λ^-2.24). Measured: 7.0e-4 and 1.5e-4. (What the start saves depends on
    the mesh: on these meshes its first periodicity change is 2.5 × that from the unworn
    cycle, so the default runs it only from 256² on; NOTES.md, session 26.)"""
    from ..lubrication.cycle import CycleSettings, run_periodic_cycle
    from ..simulation import coarse_worn_cycle

    model, cyc, worn, exact, depth, area = _worn_prosim()
    s = model.samples
    solver = model.solver
    tol = 1e-3
    st = CycleSettings(periodicity_tolerance=tol)
    start, _ = coarse_worn_cycle(model, worn, cyc, coarsest=16)
    solver.reset()
    pre = run_periodic_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, start, st)
    loaded = exact.p > 0
    return [
        Row.check("coarse worn start", "max loaded |h − h_periodic|/h",
                  float(np.max(np.abs(pre.h - exact.h)[loaded] / exact.h[loaded])), tol),
        Row.compare("coarse worn start", "cup wear per cycle",
                    float(np.sum(depth(exact) * area)), float(np.sum(depth(pre) * area)),
                    2.24 * tol),
    ]
