"""Tests of hipwear.rheology (Eq. 14–15) against independent decimal arithmetic."""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pytest

from hipwear.rheology import (
    PAPER_CROSS,
    Cross,
    Newtonian,
    cross,
    cross_derivative,
    shear_rate,
)

RATES = ("0", "1", "1e3", "5e4", "2e6")


def _cross_decimal(rate: str, e0="40", ei="0.0009", al="9.54", be="0.73") -> Decimal:
    """Eq. 14 in 50-digit decimal arithmetic: η∞ + (η₀ − η∞)/(1 + α exp(β ln γ̇))."""
    with localcontext() as ctx:
        ctx.prec = 50
        e0, ei, al, be, g = (Decimal(x) for x in (e0, ei, al, be, rate))
        power = Decimal(0) if g == 0 else (be * g.ln()).exp()
        return ei + (e0 - ei) / (1 + al * power)


def _cross_derivative_decimal(rate: str) -> Decimal:
    with localcontext() as ctx:
        ctx.prec = 50
        e0, ei, al, be, g = (Decimal(x) for x in ("40", "0.0009", "9.54", "0.73", rate))
        gb = (be * g.ln()).exp()
        return -(e0 - ei) * al * be * gb / g / (1 + al * gb) ** 2


def test_cross_against_decimal_table():
    # float64 evaluation: pow and a few operations, error ≲ 1e-15 relative; allow 1e-13
    values = PAPER_CROSS.viscosity(np.array([float(r) for r in RATES]))
    for rate, v in zip(RATES, values, strict=True):
        assert v == pytest.approx(float(_cross_decimal(rate)), rel=1e-13), rate
    # the same through the function form
    np.testing.assert_allclose(cross(np.array([1e3]), 40.0, 0.9e-3, 9.54, 0.73),
                               float(_cross_decimal("1e3")), rtol=1e-13)


def test_cross_hip_range_matches_design():
    """DESIGN §3.3: at hip shear rates 5e4–2e6 1/s, η ≈ 1–2.5 mPa·s."""
    eta = PAPER_CROSS.viscosity(np.geomspace(5e4, 2e6, 50))
    assert np.all(np.diff(eta) < 0)  # shear thinning
    # regression values of the two ends (the 50-digit decimal test derives the Cross law
    # independently at such points)
    assert eta[0] == pytest.approx(2.4568e-3, rel=1e-4)
    assert eta[-1] == pytest.approx(1.0054e-3, rel=1e-4)
    assert np.all((eta >= 1.0e-3) & (eta <= 2.5e-3))
    # limits: η(0) = η₀, η(∞) → η∞
    assert PAPER_CROSS.viscosity(0.0) == pytest.approx(40.0, rel=1e-15)
    assert PAPER_CROSS.viscosity(1e30) == pytest.approx(0.9e-3, rel=1e-12)


@pytest.mark.parametrize("rate", ["1", "1e3", "5e4", "2e6"])
def test_cross_derivative_against_decimal_and_finite_difference(rate):
    g = float(rate)
    d = float(PAPER_CROSS.derivative(g))
    assert d == pytest.approx(float(_cross_derivative_decimal(rate)), rel=1e-12)
    assert float(cross_derivative(g, 40.0, 0.9e-3, 9.54, 0.73)) == d
    h = 1e-4 * g
    fd = (PAPER_CROSS.viscosity(g + h) - PAPER_CROSS.viscosity(g - h)) / (2 * h)
    # central difference, relative truncation error ~ (h/γ̇)² = 1e-8; round-off
    # ~ 1e-16 η / (h |η'|) ≲ 1e-10 here; allow 1e-6
    assert d == pytest.approx(float(fd), rel=1e-6)


def test_cross_derivative_at_rest():
    assert PAPER_CROSS.derivative(0.0) == -np.inf  # β < 1: vertical tangent
    lin = Cross(eta_zero=2.0, eta_inf=1.0, alpha=3.0, beta=1.0)
    assert lin.derivative(0.0) == pytest.approx(-3.0)  # −(η₀ − η∞) α
    h = 1e-7
    assert lin.derivative(0.0) == pytest.approx((lin.viscosity(h) - lin.viscosity(0.0)) / h,
                                                rel=1e-5)
    quad = Cross(eta_zero=2.0, eta_inf=1.0, alpha=3.0, beta=2.0)
    assert quad.derivative(0.0) == 0.0
    np.testing.assert_allclose(quad.derivative(np.array([0.0, 1.0])), [0.0, -6.0 / 16.0])


def test_newtonian_and_degenerate_cross():
    n = Newtonian(viscosity=0.9e-3)
    np.testing.assert_array_equal(n.viscosity(np.array([0.0, 1e6])), [0.9e-3, 0.9e-3])
    np.testing.assert_array_equal(n.derivative(np.array([0.0, 1e6])), [0.0, 0.0])
    flat = Cross(eta_zero=1e-3, eta_inf=1e-3, alpha=9.54, beta=0.73)
    np.testing.assert_allclose(flat.viscosity(np.geomspace(1, 1e7, 5)), 1e-3, rtol=1e-15)


def test_shear_rate_eq15():
    np.testing.assert_allclose(shear_rate(np.array([0.027, -0.027]), 50e-9), [5.4e5, 5.4e5],
                               rtol=1e-15)
    with pytest.raises(ValueError, match="film"):
        shear_rate(0.01, np.array([1e-8, 0.0]))


def test_bad_input_raises_with_field_names():
    with pytest.raises(ValueError, match="shear_rate"):
        PAPER_CROSS.viscosity(np.array([1.0, -2.0]))
    with pytest.raises(ValueError, match="eta_inf"):
        Cross(eta_zero=1.0, eta_inf=0.0, alpha=1.0, beta=1.0)
    with pytest.raises(ValueError, match="eta_zero"):
        Cross(eta_zero=1e-4, eta_inf=1e-3, alpha=1.0, beta=1.0)
    with pytest.raises(ValueError, match="beta"):
        Cross(eta_zero=1.0, eta_inf=1e-3, alpha=1.0, beta=0.0)
    with pytest.raises(ValueError, match="viscosity"):
        Newtonian(viscosity=-1.0)
