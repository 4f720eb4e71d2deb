"""The compiled kernels (hipwear.lubrication.kernels) equal the numpy code they replace, bit
for bit: the Reynolds residual and Jacobian stencils, the Newton product's Reynolds rows, and
the Cross film terms; and a whole transient cycle solved with them equals one solved with the
plain forms.

The Cross film terms are bit-equal only where numpy's ``power`` is the C library's ``pow``,
which the compiled kernel calls. numpy may dispatch power to its own SIMD code, which differs
from ``pow`` by one unit in the last place in ≈ 5 % of values. That happened on an AMD Zen 5
host in session 16; with ``NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL"`` it was
libm's again, and both branches below were run there. Where it differs, the film terms are
compared to rounding, and the cycle test keeps the compiled film terms in both runs, so that
it still checks the other kernels bit for bit, then compares a run with the numpy film terms
to the step tolerance."""

import math

import numpy as np
import pytest

from hipwear import gait, krylov, rheology
from hipwear import grid as grid_mod
from hipwear.config import override_scenario, preset
from hipwear.grid import cup_grid, patch_grid
from hipwear.lubrication import ehl, kernels, reynolds
from hipwear.lubrication.cycle import run_periodic_cycle
from hipwear.model import build_model, cycle_settings


def _numpy_power_is_libm() -> bool:
    """Whether numpy's power gives the C library's pow, bit for bit, on this CPU (checked on
    the exponents of the Cross film terms over the range of their arguments)."""
    x = 10 ** np.random.default_rng(5).uniform(-3, 9, 4000)
    beta = rheology.PAPER_CROSS.beta
    return all(np.array_equal(np.power(x, b), np.array([math.pow(v, b) for v in x]))
               for b in (3.0, beta, beta - 1.0))


NUMPY_POWER_IS_LIBM = _numpy_power_is_libm()

GRIDS = {
    "cup 13x10": lambda: cup_grid(13, 10, 0.018),
    "cup 6x17": lambda: cup_grid(6, 17, 0.018),
    # θ-boundaries off the poles: the g_trim faces of the rim carry pressure
    "patch 9x8": lambda: patch_grid(9, 8, 0.5, (1.2, 1.9), (1.0, 2.2)),
}


def _fields(grid, seed, zero_faces=True):
    rng = np.random.default_rng(seed)
    p = rng.random(grid.shape) * 1e6
    p[rng.random(grid.shape) < 0.3] = 0.0  # cavitated cells
    h = 1e-8 * (1 + 5 * rng.random(grid.shape))
    ut, up = reynolds.velocity_fluxes(grid, np.array((0.3, 1.2, -0.7)))
    if zero_faces:
        ut = ut.copy()
        ut[2, :3] = 0.0  # U = 0 exactly: the upwind choice falls to the upper cell
    eps = h**3 / 2e-3
    deps = 3 * h**2 / 2e-3 * (1 + rng.random(grid.shape))
    return p, h, eps, deps, ut, up, h * (1 + 0.01 * rng.standard_normal(grid.shape))


@pytest.mark.parametrize("scheme", [1, 2])
@pytest.mark.parametrize("dt", [1e-2, np.inf])
@pytest.mark.parametrize("name", list(GRIDS))
def test_residual_and_jacobian_kernels_equal_the_plain_forms(name, dt, scheme):
    grid = GRIDS[name]()
    geom = reynolds.face_geometry(grid)
    for seed in range(3):
        p, h, eps, deps, ut, up, h_old = _fields(grid, seed)
        for old in (h_old, None):
            plain = reynolds.residual_plain(geom, p, h, eps, ut, up, old, dt, scheme)
            fast = reynolds.residual(geom, p, h, eps, ut, up, old, dt, scheme)
            assert np.abs(plain).max() > 0
            np.testing.assert_array_equal(fast, plain)
        a0, b0 = reynolds.jacobian_stencils_plain(geom, p, h, eps, deps, ut, up, dt, scheme)
        a1, b1 = reynolds.jacobian_stencils(geom, p, h, eps, deps, ut, up, dt, scheme)
        assert b1.shape == b0.shape == ((9 if scheme == 2 else 5), *grid.shape)
        np.testing.assert_array_equal(a1, a0)
        np.testing.assert_array_equal(b1, b0)
    if scheme == 2:
        # the second-order weights reach the (±2) slots of B, and the fields take the
        # limiter's three branches (1.5 / 0.5 / 1.0 on the upwind cell) on both face families
        assert np.abs(b1[5:]).max() > 0
        for axis, u in ((0, ut[1:-1]), (1, up[:, 1:-1])):
            w_up = reynolds._upwind_stencil(h, u, axis, 2)[0][1]
            assert {1.5, 0.5, 1.0} <= set(np.unique(w_up))


def test_residual_rejects_an_unknown_scheme():
    grid = cup_grid(6, 6, 0.018)
    geom = reynolds.face_geometry(grid)
    p, h, eps, deps, ut, up, _ = _fields(grid, 0)
    with pytest.raises(ValueError, match=r"couette_scheme = 3.*allowed: 1 or 2"):
        reynolds.residual(geom, p, h, eps, ut, up, None, np.inf, 3)
    with pytest.raises(ValueError, match=r"couette_scheme = 0.*allowed: 1 or 2"):
        reynolds.jacobian_stencils(geom, p, h, eps, deps, ut, up, np.inf, 0)


@pytest.mark.parametrize("scheme", [1, 2])
def test_reynolds_rows_equal_the_csr_product(scheme):
    """_Jacobian.rows = where(rey, −s_L (A dp + B dh), where(cav, dp, s_h dh)) with A, B the
    CSR matrices of the stencils, bit for bit (the kernel sums a row in column order)."""
    grid = cup_grid(11, 9, 0.018)
    geom = reynolds.face_geometry(grid)
    rng = np.random.default_rng(5)
    p, h, eps, deps, ut, up, _ = _fields(grid, 1)
    a_st, b_st = reynolds.jacobian_stencils(geom, p, h, eps, deps, ut, up, 1e-2, scheme)
    offs_b = reynolds.OFFSETS_9 if scheme == 2 else reynolds.OFFSETS_5
    jac = ehl._Jacobian(a_st, b_st, offs_b)
    n = grid.n_theta * grid.n_phi
    branch = rng.integers(0, 3, n)
    rey, cav = branch == 0, branch == 1
    s_l = rng.random(n) * 1e3
    dp = rng.standard_normal(grid.shape)
    dh = rng.standard_normal(grid.shape)
    out = np.empty(n)
    jac.rows(dp, dh, s_l, 0.37, rey, cav, out)
    ref = np.where(rey, -s_l * (jac.a @ dp.ravel() + jac.b @ dh.ravel()),
                   np.where(cav, dp.ravel(), 0.37 * dh.ravel()))
    np.testing.assert_array_equal(out, ref)
    # a local step's product: the rows of some cells only, in their order, the same bits
    # (the kernel reads cells beyond the stencils' reach from the edges by flat offsets and
    # the others with bounds tests: both kinds are among them, and every cell in the last)
    for cells in (np.sort(rng.choice(n, 40, replace=False)), np.arange(n)):
        part = np.full(len(cells), np.nan)
        jac.rows(dp, dh, s_l, 0.37, rey, cav, part, cells)
        np.testing.assert_array_equal(part, ref[cells])


def test_cross_film_terms_equal_the_solver_numpy_path():
    fluid = rheology.PAPER_CROSS
    rng = np.random.default_rng(2)
    h = 10 ** rng.uniform(-9.5, -5, (23, 17))
    h[0, :4] = 1e-14  # below the floor
    speed = rng.uniform(0, 0.05, h.shape)
    speed[3, :5] = 0.0  # at rest: no shear-thinning term
    grid = cup_grid(*h.shape, 0.018)
    solver = ehl.EHLSolver(grid, lambda p: 0 * p, np.zeros((2 * h.shape[0] - 1,
                                                             2 * h.shape[1] - 1)),
                           fluid.viscosity, fluid.derivative)
    plain = solver._eps(h, speed)
    fast = kernels.cross_film_terms(fluid)(h, speed, 1e-3 * solver.settings.boundary_film)
    for x, y in zip(plain, fast):
        assert np.all(np.isfinite(y))
        if NUMPY_POWER_IS_LIBM:
            np.testing.assert_array_equal(y, x)
        else:
            # one-ulp differences in each power (≤ 3 per term) and the sum in dε/dh, whose
            # shear-thinning term has the other sign: a few ulp of the larger term
            np.testing.assert_allclose(y, x, rtol=1e-13, atol=0)


def test_sliding_speed_equals_the_numpy_cross_product():
    grid = cup_grid(23, 17, 0.018)
    solver = ehl.EHLSolver(grid, lambda p: 0 * p, np.zeros((45, 33)), lambda r: 0 * r + 1.0,
                           lambda r: 0 * r)
    rng = np.random.default_rng(5)
    for omega in [*rng.normal(0, 2, (20, 3)), np.zeros(3), np.array([0.0, 0.0, -1.3])]:
        fast = solver.speed(omega)
        np.testing.assert_array_equal(fast, solver.speed_plain(omega))
    # Eq. 7–8: a spin about the cup axis z slides at ω R sinθ
    th, _ = grid.mesh()
    np.testing.assert_allclose(solver.speed([0, 0, 1.5]), 1.5 * 0.018 * np.sin(th),
                               rtol=1e-14)
    # and the gait module's Eq. 7 (R applied before the squares: equal to rounding)
    w = np.array([0.4, -1.1, 0.7])
    np.testing.assert_allclose(solver.speed(w), gait.sliding_speed(w, grid.normals(), 0.018),
                               rtol=1e-14)


def test_velocity_fluxes_equal_the_numpy_outer_products():
    rng = np.random.default_rng(8)
    for grid in (cup_grid(23, 17, 0.018), cup_grid(9, 30, 0.014)):
        for omega in [*rng.normal(0, 2, (12, 3)), np.zeros(3), np.array([0.0, 0.0, 1.1])]:
            fast = reynolds.velocity_fluxes(grid, omega)
            plain = reynolds.velocity_fluxes_plain(grid, omega)
            for a, b in zip(fast, plain):
                assert a.shape == b.shape
                np.testing.assert_array_equal(a, b)


def test_the_solver_s_norms_and_normal_products_are_numpy_s_bit_for_bit():
    """krylov.norm2 and EHLSolver._along_normals / the B K diagonal (session 28) make the
    very products numpy.linalg.norm and np.tensordot make, so the bits are theirs."""
    rng = np.random.default_rng(9)
    for shape in [(3,), (40,), (4099,), (23, 17)]:
        x = rng.standard_normal(shape) * 10.0 ** rng.uniform(-8, 8, shape)
        assert krylov.norm2(x) == float(np.linalg.norm(x))
    strided = rng.standard_normal((30, 40))[::3, 1::2].T  # not contiguous, transposed
    assert krylov.norm2(strided) == float(np.linalg.norm(strided))
    grid = cup_grid(23, 17, 0.018)
    solver = ehl.EHLSolver(grid, lambda p: 0 * p, rng.random((45, 33)), lambda r: 0 * r + 1.0,
                           lambda r: 0 * r)
    for e in rng.normal(0, 1e-4, (20, 3)):
        np.testing.assert_array_equal(solver._along_normals(e),
                                      np.tensordot(e, solver.geom.normals, axes=1))
    b_st = rng.standard_normal((9, 23, 17))
    np.testing.assert_array_equal(
        np.dot(solver._kernel_row(reynolds.OFFSETS_9), b_st.reshape(9, -1)).ravel(),
        np.tensordot(solver._kernel_at(reynolds.OFFSETS_9), b_st, axes=1).ravel())


@pytest.mark.parametrize("scheme", [1, 2])
def test_a_cycle_with_the_kernels_equals_one_with_the_plain_forms(monkeypatch, scheme):
    """A cold and a warm-started ProSim cycle (paper physics, 16², 12 steps): pressures,
    films, eccentricities and Krylov counts equal bit for bit with and without the kernels
    (the film terms' kernel only where numpy's power is libm's: module docstring)."""
    sc = override_scenario(preset("paper"), {
        "numerics.n_theta": 16, "numerics.n_phi": 16, "numerics.steps_per_cycle": 12,
        "numerics.couette_scheme": scheme})

    def run():
        m = build_model(sc)
        s, cs = m.samples, cycle_settings(sc)
        c1 = run_periodic_cycle(m.solver, s.load, s.omega, s.dt, m.h_static(), m.cold,
                                settings=cs)
        c2 = run_periodic_cycle(m.solver, s.load, s.omega, s.dt, m.h_static() + 1e-9,
                                m.cold, previous=c1, settings=cs)
        return m, c1, c2

    m, *fast = run()
    assert m.solver.film_terms is not None  # the paper's fluid is a Cross fluid

    def rows_csr(self, dp, dh, s_l, s_h, rey, cav, out, cells=None):
        rows = np.where(rey, -s_l * (self.a @ dp.ravel() + self.b @ dh.ravel()),
                        np.where(cav, dp.ravel(), s_h * dh.ravel()))
        out[:] = rows if cells is None else rows[cells]

    monkeypatch.setattr(reynolds, "residual", reynolds.residual_plain)
    monkeypatch.setattr(reynolds, "jacobian_stencils", reynolds.jacobian_stencils_plain)
    monkeypatch.setattr(reynolds, "velocity_fluxes", reynolds.velocity_fluxes_plain)
    monkeypatch.setattr(ehl._Jacobian, "rows", rows_csr)
    monkeypatch.setattr(ehl.EHLSolver, "speed", ehl.EHLSolver.speed_plain)
    monkeypatch.setattr(grid_mod, "interpolate_point",
                        lambda g, f, th, ph: float(grid_mod.interpolate(g, f, th, ph)))
    if NUMPY_POWER_IS_LIBM:
        monkeypatch.setattr(kernels, "cross_film_terms", lambda fluid: None)
    m, *plain = run()
    assert (m.solver.film_terms is None) == NUMPY_POWER_IS_LIBM
    for a, b in zip(fast, plain):
        for field in ("p", "h", "e", "matvecs", "iterations", "h_central"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    if not NUMPY_POWER_IS_LIBM:
        # the numpy film terms too: their ulps move the cycle by rounding only (measured on
        # the session-16 host: ≤ 6e-13 relative, the same Krylov counts); within the step
        # tolerance (1e-6 of p_ref) wherever a branch of the limiter or the active set flips
        monkeypatch.setattr(kernels, "cross_film_terms", lambda fluid: None)
        m, *numpy_terms = run()
        assert m.solver.film_terms is None
        for a, b in zip(fast, numpy_terms):
            np.testing.assert_allclose(b.p, a.p, rtol=0, atol=1e-6 * np.abs(a.p).max())
            np.testing.assert_allclose(b.h, a.h, rtol=1e-6)
            np.testing.assert_allclose(b.e, a.e, rtol=0, atol=1e-6 * np.abs(a.e).max())


@pytest.mark.parametrize("truncation", [1, 2])
def test_the_local_matrix_is_the_truncated_matrix_on_the_cells(truncation):
    # the compiled local assembly (kernels.local_truncated_matrix), its numpy definition and
    # the rows and columns `cells` of the whole truncated matrix agree: the same pattern, the
    # same entries to rounding (the influence sums are not in BLAS's order), the same e columns
    import dataclasses

    from scipy import ndimage

    model = build_model(override_scenario(preset("quick"), {
        "numerics.n_theta": 20, "numerics.n_phi": 20, "numerics.steps_per_cycle": 8,
        "numerics.couette_scheme": 2}))
    solver = model.solver
    solver.settings = dataclasses.replace(solver.settings, truncation=truncation,
                                          local_truncation=truncation)
    s = model.samples
    h_static = model.h_static()
    inp = ehl.StepInput(load=s.load[2], omega=s.omega[2],
                        h_static=h_static[2] if h_static.ndim == 3 else h_static)
    sol = solver.solve_cold(inp, *model.cold)
    p, e = sol.p * 1.01, sol.e  # an iterate off the solution: every branch present
    omega = np.asarray(inp.omega, float)
    ut, up = reynolds.velocity_fluxes(solver.grid, omega)
    h, _ = solver.film(inp, p, e)
    eps, deps, _ = solver._eps(h, solver.speed(omega))
    (s_l, s_h), jac, coupled = solver._scales(inp, p, h, eps, deps, ut, up)
    ev = solver._evaluate(inp, p, e, ut, up, solver.speed(omega), (s_l, s_h))
    a, c, pf = ev["a"].ravel(), ev["c"].ravel(), p.ravel()
    branch = np.where(pf <= np.minimum(a, c), 1, np.where(a <= c, 0, 2))
    rey, cav, con = branch == 0, branch == 1, branch == 2
    assert rey.any() and cav.any()
    cells = np.flatnonzero(ndimage.binary_dilation(
        (np.abs(ev["phi"]) > 1e-3 * p.max()), np.ones((3, 3), bool), iterations=2).ravel())
    assert 0 < len(cells) < solver.n
    args = (jac, coupled, s_l.ravel(), s_h, rey, cav, con)
    whole, e_whole = solver._truncated_matrix(*args)
    m_c, e_c = solver._local_matrix(*args, cells)
    m_p, e_p = solver._local_matrix_plain(*args, cells)
    ref = whole[cells][:, cells].tocsr()
    ref.eliminate_zeros()
    ref.sort_indices()
    for m in (m_c, m_p):
        assert np.array_equal(m.indptr, ref.indptr) and np.array_equal(m.indices, ref.indices)
        # sums of 9–25 products with cancellation: rounding of ≈ 1e-14 relative
        np.testing.assert_allclose(m.data, ref.data, rtol=1e-13,
                                   atol=1e-15 * np.abs(ref.data).max())
    for e_ in (e_c, e_p):
        np.testing.assert_allclose(e_, e_whole[cells], rtol=1e-14,
                                   atol=1e-14 * np.abs(e_whole).max())


def _csr(a):
    import scipy.sparse as sp

    m = sp.csr_matrix(a)
    m.sort_indices()
    return (np.ascontiguousarray(m.indptr, dtype=np.int64),
            np.ascontiguousarray(m.indices, dtype=np.int64), m.data.astype(float))


@pytest.mark.parametrize("kind", ["tridiagonal", "dense"])
def test_ilu0_is_the_exact_lu_where_the_pattern_takes_no_fill(kind):
    """kernels.ilu0 / ilu0_solve: on a tridiagonal or a dense matrix Gaussian elimination
    (without pivoting) creates no entry outside the pattern, so ILU(0) is the exact LU and
    its solve is the linear solve (diagonally dominant, condition ≈ 10: rounding only)."""
    rng = np.random.default_rng(5)
    n = 40
    a = rng.uniform(-1, 1, (n, n))
    if kind == "tridiagonal":
        a = np.triu(np.tril(a, 1), -1)
    a += np.diag(3.0 + np.abs(a).sum(axis=1))
    indptr, indices, data = _csr(a)
    lu, diag, ok = kernels.ilu0(indptr, indices, data)
    assert ok
    b = rng.uniform(-1, 1, (n, 3))
    x = kernels.ilu0_solve(indptr, indices, lu, diag, b)
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=0, atol=1e-13)


def test_ilu0_matches_the_matrix_on_its_pattern_and_drops_the_fill():
    """On a 9-point stencil (the local step's truncated matrix, radius 1) elimination fills
    in; ILU(0) keeps M's pattern and satisfies (LU)ᵢⱼ = Mᵢⱼ there (its defining property, to
    rounding), while LU ≠ M elsewhere: the dropped fill, so the factors are not the exact
    LU and the solve only approximates M⁻¹ (its residual is 2.3e-3 of b on this diagonally
    dominant matrix, measured; checked to lie well above rounding and below 0.1)."""
    import scipy.sparse as sp

    rng = np.random.default_rng(6)
    m = 12
    t = sp.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(m, m))
    pat = sp.kron(t, t).tocsr()
    a = pat.multiply(rng.uniform(-1, 1, pat.shape)).tocsr()
    a = a + sp.diags(12.0 + np.asarray(abs(a).sum(axis=1)).ravel())
    a = a.toarray()
    indptr, indices, data = _csr(a)
    lu, diag, ok = kernels.ilu0(indptr, indices, data)
    assert ok
    f = np.zeros_like(a)
    for i in range(a.shape[0]):
        f[i, indices[indptr[i]:indptr[i + 1]]] = lu[indptr[i]:indptr[i + 1]]
    lower = np.tril(f, -1) + np.eye(len(a))
    upper = np.triu(f)
    prod = lower @ upper
    on = a != 0
    np.testing.assert_allclose(prod[on], a[on], rtol=0, atol=1e-13 * np.abs(a).max())
    assert np.abs(prod[~on]).max() > 1e-3  # the fill it dropped
    b = rng.uniform(-1, 1, (len(a), 1))
    x = kernels.ilu0_solve(indptr, indices, lu, diag, b)
    err = np.linalg.norm(a @ x - b) / np.linalg.norm(b)
    assert 1e-6 < err < 0.1


def test_ilu0_reports_a_zero_pivot_or_a_missing_diagonal():
    a = np.array([[1.0, 2.0], [1.0, 2.0]])  # pivot 2 − 2·1 = 0
    assert not kernels.ilu0(*_csr(a))[2]
    b = np.array([[0.0, 1.0], [1.0, 1.0]])  # no stored diagonal in row 0
    assert not kernels.ilu0(*_csr(b))[2]


def test_the_solver_s_ilu0_sorts_a_matrix_s_columns_first():
    """ehl._ILU0 (the local steps' factorisation) needs ascending columns in each row: a CSR
    matrix stored with them unsorted is factorised as its sorted copy, the same solve."""
    import scipy.sparse as sp

    a = np.array([[4.0, 1.0, 0.0], [1.0, 5.0, 2.0], [0.0, 2.0, 6.0]])
    ref = sp.csr_matrix(a)
    # the same matrix with each row's entries reversed
    data, indices = [], []
    for i in range(3):
        sl = slice(ref.indptr[i], ref.indptr[i + 1])
        data += list(ref.data[sl][::-1])
        indices += list(ref.indices[sl][::-1])
    shuffled = sp.csr_matrix((data, indices, ref.indptr), shape=(3, 3))
    assert not shuffled.has_sorted_indices
    b = np.array([1.0, 2.0, 3.0])
    for m in (ref, shuffled):
        f = ehl._ILU0(m)
        assert f.ok
        np.testing.assert_allclose(f.solve(b), np.linalg.solve(a, b), rtol=1e-14)
