"""Slow verification (run with `pytest -m slow`): grid convergence of the steady films and the
ball-on-plane comparison at finer meshes than `hipwear verify` uses (docs/verification.md)."""

import pytest

from hipwear.verification.lubrication import (
    hamrock_dowson_films,
    steady_ball_on_plane,
    steady_hip,
)


@pytest.mark.slow
@pytest.mark.parametrize("load, omega, eta", [(3000.0, 1.5, 0.9e-3), (1000.0, 3.0, 10e-3)])
def test_central_film_converges_and_matches_the_ball_on_plane(load, omega, eta):
    r, c = 0.018, 25e-6
    r_x = r * (r + c) / c
    h128, e_mod, _ = steady_hip(128, load, omega, eta)
    h192, _, _ = steady_hip(192, load, omega, eta)
    # first-order upwind Couette term: measured changes 0.3–1.8 % from 128² to 192²
    assert abs(h192.h_central / h128.h_central - 1) < 0.03
    bop, _, _ = steady_ball_on_plane(128, load, omega * r, eta, r_x)
    # the conformal geometry changes the central film by 5–8 % (docs/verification.md)
    assert abs(bop.h_central / h192.h_central - 1) < 0.10
    hm, hc = hamrock_dowson_films(load, omega * r, eta, r_x, e_mod)
    # both sit well below the formula's h_c (regime, not geometry): the recorded finding
    assert 0.5 < h192.h_central / hc < 0.8 and 0.5 < bop.h_central / hc < 0.8
