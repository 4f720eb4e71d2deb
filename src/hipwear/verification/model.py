"""Verification cases of the model layer: frames and gait, cup shapes, rheology, grid.

Ladder items 7 (frames) and the building blocks under items 3–8 (DESIGN.md §5). Every case is
cheap (the whole module runs in well under a second).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np

from hipwear.gait import (
    ISO14242Gait,
    ProSimGait,
    relative_motion,
    sliding_velocity,
    unskew,
)
from hipwear.geometry import AlparabolaShape, ConchoidShape, EllipsoidShape, GaussianShape
from hipwear.grid import cup_grid, head_grid, interpolate, rotation_matrix
from hipwear.rheology import PAPER_CROSS
from hipwear.verification import Row, register

BETA = math.radians(45.0)
R_HEAD = 18e-3
R_CUP = 18e-3 + 25e-6


@register("model: gait frames")
def gait_frames() -> list[Row]:
    """Q(T) = Q(0) = I; ω against central differences of Q (with its observed order); the
    ω-integrated orientation returns to I; v = ω × R n against Eq. 8."""
    case = "model: gait frames"
    rows = []
    for name, g in (("ProSim", ProSimGait()), ("ISO 14242-1", ISO14242Gait())):
        q_end, _ = relative_motion(g, g.period, BETA)
        rows.append(Row.check(case, f"{name}: max|Q(T) − I|", np.max(np.abs(q_end[0] - np.eye(3))),
                              1e-13))
        t = np.linspace(0.0, g.period, 25, endpoint=False) + 0.013
        q, w = relative_motion(g, t, BETA)
        errs = []
        for h in (1e-2, 5e-3):
            qp, _ = relative_motion(g, t + h, BETA)
            qm, _ = relative_motion(g, t - h, BETA)
            w_fd = unskew((qp - qm) / (2 * h) @ np.swapaxes(q, 1, 2))
            errs.append(np.max(np.abs(w_fd - w)))
        # central differences: truncation error ∝ h²; at h = T/200 about 2e-4 of max|ω|
        rows.append(Row.compare(case, f"{name}: ω vs central difference of Q (h = 5 ms)",
                                0.0, errs[1], 1e-3, scale=np.max(np.abs(w))))
        rows.append(Row.compare(case, f"{name}: observed order of the difference", 2.0,
                                math.log2(errs[0] / errs[1]), 0.05))
        # exponential-midpoint integration of ω over the cycle: O(dt²) ≈ 1e-5 at dt = T/400
        steps = 400
        dt = g.period / steps
        _, wm = relative_motion(g, (np.arange(steps) + 0.5) * dt, BETA)
        qi = np.eye(3)
        for k in range(steps):
            qi = rotation_matrix(wm[k], np.linalg.norm(wm[k]) * dt) @ qi
        rows.append(Row.check(case, f"{name}: ω integrated over a cycle, max|Q − I|",
                              np.max(np.abs(qi - np.eye(3))), 1e-4))
    grid = cup_grid(16, 16, R_HEAD)
    th, ph = grid.mesh()
    e_t, e_p = grid.tangent_basis()
    wx, wy = 0.8, -1.3
    v = sliding_velocity(np.array([wx, wy, 0.0]), grid.normals(), R_HEAD)
    eq8_t = R_HEAD * (-wx * np.sin(ph) + wy * np.cos(ph))
    eq8_p = R_HEAD * (-wx * np.cos(ph) * np.cos(th) - wy * np.sin(ph) * np.cos(th))
    err = max(np.max(np.abs(np.sum(v * e_t, 0) - eq8_t)),
              np.max(np.abs(np.sum(v * e_p, 0) - eq8_p)))
    rows.append(Row.compare(case, "v = ω × R n vs Eq. 8 (max abs. error / max|v|)", 0.0, err,
                            1e-13, scale=np.max(np.abs(v))))
    return rows


@register("model: cup shapes")
def cup_shapes() -> list[Row]:
    """Departures against values worked by hand."""
    case = "model: cup shapes"
    rows = []
    sig = math.radians(15.0)
    g = GaussianShape(depth=1.25e-6, sigma=sig, theta0=math.pi / 2, phi0=math.pi / 2 + BETA)
    # one σ off the centre along θ: d e^{-1/2}; one σ along each: d e^{-1}
    rows.append(Row.compare(case, "Gaussian at (θ₀+σ, φ₀) (m)", 1.25e-6 * math.exp(-0.5),
                            g.departure(math.pi / 2 + sig, g.phi0, R_CUP), 1e-14))
    rows.append(Row.compare(case, "Gaussian at (θ₀+σ, φ₀+σ) (m)", 1.25e-6 * math.exp(-1.0),
                            g.departure(math.pi / 2 + sig, g.phi0 + sig, R_CUP), 1e-14))
    # Alparabola α = 0.9 along x: α r² = R² − α²k², k = R(1 − 1/α) → r = R √(0.99/0.9) = R √1.1
    a = AlparabolaShape(alpha=0.9)
    rows.append(Row.compare(case, "Alparabola α = 0.9 on the equator (m)",
                            R_CUP * (math.sqrt(1.1) - 1.0), a.departure(math.pi / 2, 0.0, R_CUP),
                            1e-12))
    rows.append(Row.compare(case, "Alparabola at the dome (m)", 0.0,
                            a.departure(math.pi / 2, math.pi / 2, R_CUP), 1e-12, scale=R_CUP))
    e = EllipsoidShape(ax=18.03e-3, ay=18.05e-3, az=18.04e-3)
    rows.append(Row.compare(case, "ellipsoid at the dome: a_y − R_c (m)", 25e-6,
                            e.departure(math.pi / 2, math.pi / 2, R_CUP), 1e-9))
    c = ConchoidShape(a=17e-3, b=1.025e-3)
    # ψ = 60° from the cup axis in the x–y plane: n_y = cos 60° = 1/2 → a + b/2 − R_c
    rows.append(Row.compare(case, "conchoid at ψ = 60° (m)", -0.5125e-3,
                            c.departure(math.pi / 2, math.pi / 2 - math.pi / 3, R_CUP), 1e-12))
    return rows


def _cross_decimal(rate: str) -> float:
    """Eq. 14 in 50-digit decimal arithmetic (paper's constants)."""
    with localcontext() as ctx:
        ctx.prec = 50
        e0, ei, al, be = Decimal("40"), Decimal("0.0009"), Decimal("9.54"), Decimal("0.73")
        g = Decimal(rate)
        power = Decimal(0) if g == 0 else (be * g.ln()).exp()
        return float(ei + (e0 - ei) / (1 + al * power))


@register("model: Cross rheology")
def cross_rheology() -> list[Row]:
    """Eq. 14 against 50-digit decimal values; the DESIGN's hip-range viscosities."""
    case = "model: Cross rheology"
    rows = []
    for rate in ("0", "1", "1e3", "5e4", "2e6"):
        rows.append(Row.compare(case, f"η(γ̇ = {rate} 1/s) (Pa·s)", _cross_decimal(rate),
                                float(PAPER_CROSS.viscosity(float(rate))), 1e-13))
    eta = PAPER_CROSS.viscosity(np.array([5e4, 2e6]))
    rows.append(Row.check(case, "η(5e4 1/s) ≤ 2.5 mPa·s (Pa·s)", float(eta[0]), 2.5e-3))
    rows.append(Row.check(case, "1 mPa·s − η(2e6 1/s) ≤ 0 (Pa·s)", 1e-3 - float(eta[1]), 0.0))
    g0, h = 5e4, 5.0
    fd = (PAPER_CROSS.viscosity(g0 + h) - PAPER_CROSS.viscosity(g0 - h)) / (2 * h)
    # central difference with h = 1e-4 γ̇: relative truncation error ~ 1e-8
    rows.append(Row.compare(case, "dη/dγ̇ at 5e4 1/s vs central difference", float(fd),
                            float(PAPER_CROSS.derivative(g0)), 1e-6))
    return rows


@register("model: grid")
def grid_checks() -> list[Row]:
    """Exact cell areas sum to the sphere's; bilinear interpolation's observed order."""
    case = "model: grid"
    rows = []
    for m in (16, 256):
        cup = cup_grid(m, m, R_HEAD)
        rows.append(Row.compare(case, f"cup {m}²: Σ A = 2πR² (m²)", 2 * math.pi * R_HEAD**2,
                                cup.cell_areas().sum(), 1e-12))
        head = head_grid(m, m, R_HEAD)
        rows.append(Row.compare(case, f"head {m}×{2 * m}: Σ A = 4πR² (m²)",
                                4 * math.pi * R_HEAD**2, head.cell_areas().sum(), 1e-12))
    rows.append(Row.compare(case, "bilinear interpolation: observed order (32→64→128)", 2.0,
                            interpolation_order(), 0.1))
    return rows


def interpolation_order(sizes: tuple[int, ...] = (32, 64, 128)) -> float:
    """Observed order of the bilinear interpolation of a smooth field from the cup mesh to a fixed
    random sample of rotated points at least 0.15 rad from the rim (last two refinements)."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(3, 20_000))
    x /= np.linalg.norm(x, axis=0)
    pts = rotation_matrix(np.array([1.0, 2.0, 3.0]), 0.4) @ x
    th = np.arccos(np.clip(pts[2], -1, 1))
    ph = np.mod(np.arctan2(pts[1], pts[0]), 2 * np.pi)
    keep = (th > 0.15) & (th < np.pi - 0.15) & (ph > 0.15) & (ph < np.pi - 0.15)
    pts, th, ph = pts[:, keep], th[keep], ph[keep]

    def f(x):
        return np.exp(0.7 * x[0] - 0.4 * x[1] + 0.5 * x[2])

    errs = []
    for m in sizes:
        grid = cup_grid(m, m, 1.0)
        vals = f(grid.normals())
        errs.append(np.max(np.abs(interpolate(grid, vals, th, ph) - f(pts))))
    return float(math.log2(errs[-2] / errs[-1]))
