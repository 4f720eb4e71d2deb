"""Tests of hipwear.fitting: the Eq. 3 Gaussian fit of a worn-depth map (DESIGN §3.9).

References: synthetic Eq. 3 surfaces with known parameters (exact recovery), the same with
Gaussian noise (recovery within the estimated standard errors, and the standard errors
checked against the scatter over seeds), and an independent minimisation (Nelder–Mead on an
independently written area-weighted sum of squares) for non-Gaussian shapes.
"""

from __future__ import annotations

import json
import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from scipy.optimize import OptimizeResult, minimize

import hipwear.fitting as fitting
from hipwear.fitting import GaussianFit, fit_gaussian
from hipwear.geometry import GaussianShape
from hipwear.grid import cup_grid

R_C = 18.025e-3  # cup radius (m): 18 mm head + 25 µm clearance
rad = math.radians


def eq3(th, ph, d, sigma, theta0, phi0):
    """Eq. 3 written out here independently of the module (radians)."""
    return d * np.exp(-0.5 * ((ph - phi0) ** 2 + (th - theta0) ** 2) / sigma**2)


# (n, d [m], σ [deg], θ₀ [deg], φ₀ [deg])
CASES = {
    "paper": (128, 1.25e-6, 15.0, 90.0, 135.0),  # the paper's fit on a 128² mesh
    "off_centre": (64, 2.0e-6, 12.0, 70.0, 110.0),
    "small_sigma": (64, 1.0e-6, 5.0, 95.0, 130.0),  # σ ≈ 1.8 cells (Δ = 2.81°)
    "large_sigma": (64, 1.0e-6, 40.0, 80.0, 100.0),  # cut by the rim on all sides
    "near_rim": (64, 1.5e-6, 10.0, 25.0, 160.0),  # centre 20° from the φ = π rim line
}


def _case(name):
    n, d, s, t, p = CASES[name]
    grid = cup_grid(n, n, R_C)
    th, ph = grid.mesh()
    truth = (d, rad(s), rad(t), rad(p))
    return grid, eq3(th, ph, *truth), truth


@pytest.mark.parametrize("name", sorted(CASES))
def test_exact_recovery_without_noise(name):
    grid, dmap, truth = _case(name)
    fit = fit_gaussian(grid, dmap)
    # The data are Eq. 3 sampled exactly at the cell centres, so the minimum is at the true
    # parameters with zero residual; the optimiser's tolerances (1e-14) put it there to
    # round-off. 1e-6 relative (the brief) leaves eight orders of margin.
    for got, want in zip((fit.depth, fit.sigma, fit.theta0, fit.phi0), truth, strict=True):
        assert got == pytest.approx(want, rel=1e-6)
    assert fit.success and fit.n_cells == grid.n_theta * grid.n_phi
    assert fit.r_squared == pytest.approx(1.0, abs=1e-10)
    assert fit.residual_rms < 1e-9 * truth[0]


def test_paper_degrees_convention_is_the_same_shape():
    """The paper's 'σ = 15° with θ, φ in degrees' is the radian shape with σ = 15π/180."""
    grid = cup_grid(96, 96, R_C)
    th, ph = grid.mesh()
    thd, phd = np.degrees(th), np.degrees(ph)
    dmap = 1.25e-6 * np.exp(-0.5 * ((phd - 135.0) ** 2 + (thd - 90.0) ** 2) / 15.0**2)
    fit = fit_gaussian(grid, dmap)
    assert fit.sigma_deg == pytest.approx(15.0, rel=1e-6)
    assert fit.theta0_deg == pytest.approx(90.0, rel=1e-6)
    assert fit.phi0_deg == pytest.approx(135.0, rel=1e-6)
    assert fit.depth == pytest.approx(1.25e-6, rel=1e-6)


@pytest.mark.parametrize("name", ["paper", "off_centre", "small_sigma", "large_sigma", "near_rim"])
def test_noisy_recovery_within_estimated_standard_errors(name):
    """Noise of 2 % of d in every cell, 24 seeds: every parameter error must lie within 4
    estimated standard errors (P(|z| > 4) ≈ 6e-5 per draw, so ~0.6 % for the 96 draws), and the
    estimate itself must be right: the RMS of the z-scores over the 96 draws is 1 within its
    sampling error (≈ 1/√(2·96) ≈ 0.07 if independent; [0.75, 1.3] is > 3.5 of those)."""
    grid, clean, truth = _case(name)
    noise = 0.02 * truth[0]
    z = []
    for seed in range(24):
        rng = np.random.default_rng(1000 + seed)
        fit = fit_gaussian(grid, clean + noise * rng.standard_normal(clean.shape))
        se = fit.stderr
        est = (fit.depth, fit.sigma, fit.theta0, fit.phi0)
        for k, (got, want) in enumerate(zip(est, truth, strict=True)):
            s = se[("depth", "sigma", "theta0", "phi0")[k]]
            assert 0 < s < 0.05 * abs(want)  # a resolved parameter, not a vacuous bound
            z.append((got - want) / s)
    z = np.asarray(z)
    assert np.max(np.abs(z)) < 4.0
    assert 0.75 < math.sqrt(np.mean(z**2)) < 1.3


def test_standard_error_scales_with_noise_and_cells():
    """Linear LS theory: se ∝ noise / √(cells in the dimple); doubling n in θ and φ halves it."""
    ses = []
    for n in (48, 96):
        grid = cup_grid(n, n, R_C)
        th, ph = grid.mesh()
        clean = eq3(th, ph, 1e-6, rad(15), rad(90), rad(135))
        rng = np.random.default_rng(7)
        ses.append(fit_gaussian(grid, clean + 2e-8 * rng.standard_normal(clean.shape)).stderr)
    for k in ("depth", "sigma", "theta0", "phi0"):
        # the residual-based variance estimate scatters by ~1/√N ≈ 2 %: 10 % margin
        assert ses[1][k] / ses[0][k] == pytest.approx(0.5, rel=0.1)


def _independent_fit(grid, dmap, x0):
    """Nelder–Mead on Σ A (f − D)² written out here (a different algorithm and code path)."""
    th, ph = grid.mesh()
    band = np.cos(grid.theta_faces[:-1]) - np.cos(grid.theta_faces[1:])
    area = (R_C**2 * band * grid.dphi)[:, None] * np.ones(grid.n_phi)
    scale = dmap.max()

    def sse(x):
        return float(np.sum(area * (eq3(th, ph, x[0] * scale, *x[1:]) - dmap) ** 2)) / (
            scale**2 * area.sum())

    res = minimize(sse, [x0[0] / scale, *x0[1:]], method="Nelder-Mead",
                   options={"xatol": 1e-10, "fatol": 1e-16, "maxiter": 20000, "maxfev": 20000})
    assert res.success
    return np.array([res.x[0] * scale, *res.x[1:]]), sse


def _two_gaussians(grid):
    th, ph = grid.mesh()
    return (eq3(th, ph, 1.0e-6, rad(10), rad(90), rad(120))
            + eq3(th, ph, 0.6e-6, rad(10), rad(90), rad(150)))


def _cosine_cap(grid):
    th, ph = grid.mesh()
    rho = np.hypot(th - rad(90), ph - rad(135))
    a = rad(25)
    return 1.0e-6 * np.where(rho < a, np.cos(0.5 * np.pi * rho / a) ** 2, 0.0)


@pytest.mark.parametrize("maker", [_two_gaussians, _cosine_cap], ids=["two_gaussians", "cos_cap"])
def test_non_gaussian_shape_is_the_area_weighted_l2_optimum(maker):
    grid = cup_grid(64, 64, R_C)
    dmap = maker(grid)
    fit = fit_gaussian(grid, dmap)
    got = np.array([fit.depth, fit.sigma, fit.theta0, fit.phi0])
    ref, _ = _independent_fit(grid, dmap, got * np.array([1.1, 0.9, 1.0, 1.02]))
    # Nelder–Mead with xatol 1e-10 on O(1) unknowns agrees to ~1e-8; 1e-5 is a safe margin,
    # far below the differences a wrong weighting makes (≈ 1e-3–1e-2, see the next test)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-7)
    # not a Gaussian → R² < 1, but a sensible dimple
    assert fit.r_squared < 0.995
    assert fit.r_squared > 0.7
    assert 0.7 * dmap.max() < fit.depth < 1.3 * dmap.max()
    # R² and RMS agree with their definitions (area weighted), computed here
    th, ph = grid.mesh()
    area = grid.cell_areas()
    f = eq3(th, ph, *got)
    w = area / area.sum()
    rms = math.sqrt(np.sum(w * (f - dmap) ** 2))
    mean = np.sum(w * dmap)
    assert fit.residual_rms == pytest.approx(rms, rel=1e-12)
    assert fit.r_squared == pytest.approx(1 - rms**2 / np.sum(w * (dmap - mean) ** 2), rel=1e-12)


def test_area_weighting_matters_and_default_is_cell_areas():
    grid = cup_grid(64, 64, R_C)
    dmap = _two_gaussians(grid)
    default = fit_gaussian(grid, dmap)
    explicit = fit_gaussian(grid, dmap, weights=grid.cell_areas())
    flat = fit_gaussian(grid, dmap, weights=np.ones(grid.shape))
    assert explicit.depth == pytest.approx(default.depth, rel=1e-10)
    assert explicit.phi0 == pytest.approx(default.phi0, rel=1e-10)
    # the unweighted fit over-weights the cells near the θ-poles (A ∝ sinθ); on this map it
    # moves σ by 1.2 % and d by 0.8 % — far beyond the 1e-5 agreement with the independent
    # area-weighted minimum above, so that test does discriminate the weighting
    assert abs(flat.sigma - default.sigma) > 3e-3 * default.sigma
    assert abs(flat.depth - default.depth) > 3e-3 * default.depth


def test_zero_weights_mask_out_cells():
    """Garbage in the masked half must not change the fit of the Gaussian in the other half."""
    grid, dmap, truth = _case("off_centre")
    th, ph = grid.mesh()
    mask = ph < rad(150)
    bad = np.where(mask, dmap, 5e-6)
    fit = fit_gaussian(grid, bad, weights=grid.cell_areas() * mask)
    assert fit.n_cells == int(mask.sum())
    for got, want in zip((fit.depth, fit.sigma, fit.theta0, fit.phi0), truth, strict=True):
        assert got == pytest.approx(want, rel=1e-6)
    unmasked = fit_gaussian(grid, bad)
    assert abs(unmasked.depth - truth[0]) > 0.1 * truth[0]


def test_fix_centre_fits_depth_and_sigma_only():
    grid, dmap, truth = _case("paper")
    fit = fit_gaussian(grid, dmap, fix_centre=(truth[2], truth[3]))
    assert fit.fixed_centre
    assert (fit.theta0, fit.phi0) == (truth[2], truth[3])
    assert fit.depth == pytest.approx(truth[0], rel=1e-6)
    assert fit.sigma == pytest.approx(truth[1], rel=1e-6)
    assert fit.stderr["theta0"] == 0.0 and fit.stderr["phi0"] == 0.0
    # a wrong fixed centre (5° off) fits worse than the free fit
    off = fit_gaussian(grid, dmap, fix_centre=(truth[2], truth[3] + rad(5)))
    assert off.r_squared < 0.99
    assert off.phi0 == truth[3] + rad(5)


def test_explicit_initial_guess_is_used_and_checked():
    grid, dmap, truth = _case("off_centre")
    start = GaussianShape(depth=1e-6, sigma=rad(20), theta0=rad(80), phi0=rad(100))
    for init in (start, {"depth": 1e-6, "sigma": rad(20), "theta0": rad(80), "phi0": rad(100)},
                 (1e-6, rad(20), rad(80), rad(100))):
        fit = fit_gaussian(grid, dmap, initial=init)
        assert fit.sigma == pytest.approx(truth[1], rel=1e-6)
    with pytest.raises(ValueError, match="initial.*sigma"):
        fit_gaussian(grid, dmap, initial=(1e-6, 2.0, rad(80), rad(100)))  # σ > π/2
    with pytest.raises(ValueError, match="initial.*theta0"):
        fit_gaussian(grid, dmap, initial=(1e-6, 0.2, -0.1, rad(100)))
    with pytest.raises(ValueError, match="initial"):
        fit_gaussian(grid, dmap, initial={"depth": 1e-6})
    with pytest.raises(ValueError, match="initial"):
        fit_gaussian(grid, dmap, initial="wide")


def test_automatic_initial_guess_is_near_the_truth():
    """Half-depth disc radius σ√(2 ln 2) → σ guess within a cell or so of the truth."""
    grid, dmap, truth = _case("paper")
    d0, s0, t0, p0 = fitting._auto_initial(grid, dmap, grid.cell_areas())
    assert d0 == pytest.approx(truth[0], rel=0.01)  # max sampled within ½ cell of the peak
    # the disc's area is counted in whole cells: ± perimeter·Δ/2 ≈ ±8 % of the area at σ=15°
    assert s0 == pytest.approx(truth[1], rel=0.05)
    assert abs(t0 - truth[2]) < grid.dtheta and abs(p0 - truth[3]) < grid.dphi


def test_result_object():
    grid, dmap, truth = _case("paper")
    fit = fit_gaussian(grid, dmap)
    assert isinstance(fit, GaussianFit)
    with pytest.raises(FrozenInstanceError):
        fit.depth = 0.0  # type: ignore[misc]
    shape = fit.shape()
    assert isinstance(shape, GaussianShape)
    th, ph = grid.mesh()
    np.testing.assert_allclose(shape.departure(th, ph, R_C), dmap, rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(fit.evaluate(th, ph), shape.departure(th, ph, R_C), rtol=1e-15)
    d = fit.to_dict()
    json.dumps(d)  # plain Python only
    assert d["sigma_deg"] == pytest.approx(15.0, rel=1e-6)
    assert d["phi0_deg"] == pytest.approx(135.0, rel=1e-6)
    assert d["theta0_deg"] == pytest.approx(90.0, rel=1e-6)
    assert d["depth"] == fit.depth and d["sigma"] == fit.sigma
    assert d["n_cells"] == 128 * 128 and d["success"] is True
    assert all(math.isfinite(v) for v in d.values() if isinstance(v, float))


# --- bad input ----------------------------------------------------------------------------

def test_bad_depth_map_raises_naming_it():
    grid, dmap, _ = _case("off_centre")
    with pytest.raises(ValueError, match=r"depth_map has shape \(64, 63\)"):
        fit_gaussian(grid, dmap[:, :-1])
    with pytest.raises(ValueError, match=r"depth_map has shape \(64, 64\).*\(32, 32\)"):
        fit_gaussian(cup_grid(32, 32, R_C), dmap)
    with pytest.raises(ValueError, match="depth_map is all zero"):
        fit_gaussian(grid, np.zeros(grid.shape))
    with pytest.raises(ValueError, match="depth_map is nowhere positive"):
        fit_gaussian(grid, -dmap)
    nan = dmap.copy()
    nan[3, 5] = np.nan
    with pytest.raises(ValueError, match=r"depth_map has 1 non-finite.*\[3, 5\]"):
        fit_gaussian(grid, nan)
    with pytest.raises(ValueError, match="depth_map"):
        fit_gaussian(grid, np.full(grid.shape, np.inf))
    with pytest.raises(ValueError, match="grid"):
        fit_gaussian(np.zeros((4, 4)), dmap)  # type: ignore[arg-type]


def test_bad_weights_and_centre_raise():
    grid, dmap, _ = _case("off_centre")
    with pytest.raises(ValueError, match="weights has shape"):
        fit_gaussian(grid, dmap, weights=np.ones((3, 3)))
    with pytest.raises(ValueError, match="weights must be finite and >= 0"):
        fit_gaussian(grid, dmap, weights=-np.ones(grid.shape))
    with pytest.raises(ValueError, match="weights are zero"):
        fit_gaussian(grid, dmap, weights=np.zeros(grid.shape))
    with pytest.raises(ValueError, match="fix_centre"):
        fit_gaussian(grid, dmap, fix_centre=(1.0,))
    with pytest.raises(ValueError, match="fix_centre"):
        fit_gaussian(grid, dmap, fix_centre=(np.nan, 1.0))


def test_optimiser_failure_raises(monkeypatch):
    grid, dmap, _ = _case("off_centre")

    def failing(fun, x0, **kwargs):
        return OptimizeResult(x=np.asarray(x0), status=0, success=False,
                              message="The maximum number of function evaluations is exceeded.")

    monkeypatch.setattr(fitting, "least_squares", failing)
    with pytest.raises(ValueError, match="optimiser failed.*status 0"):
        fit_gaussian(grid, dmap)

    def nan_result(fun, x0, **kwargs):
        return OptimizeResult(x=np.full_like(x0, np.nan), status=1, success=True, message="ok")

    monkeypatch.setattr(fitting, "least_squares", nan_result)
    with pytest.raises(ValueError, match="non-finite"):
        fit_gaussian(grid, dmap)


def test_constant_map_reports_zero_r_squared():
    """No variance to explain: R² is defined as 0 (not a round-off-sized denominator's −1e29)."""
    grid = cup_grid(32, 32, R_C)
    fit = fit_gaussian(grid, np.full(grid.shape, 1e-6))
    assert fit.r_squared == 0.0
    assert fit.sigma == pytest.approx(fitting.SIGMA_MAX)  # widest allowed dimple
    assert all(math.isfinite(v) for v in (fit.depth, fit.theta0, fit.phi0))

