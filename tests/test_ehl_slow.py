"""Slow verification (run with `pytest -m slow`): grid convergence of the steady films and the
ball-on-plane comparison at finer meshes than `hipwear verify` uses (docs/verification.md)."""

import pytest

from hipwear.verification.lubrication import (
    hamrock_dowson_films,
    observed_order,
    richardson_limit,
    steady_ball_on_plane,
    steady_hip,
)


@pytest.mark.slow
@pytest.mark.parametrize("load, omega, eta, min_order",
                         [(3000.0, 1.5, 0.9e-3, 1.5), (1000.0, 3.0, 10e-3, 1.8)])
def test_central_film_converges_at_second_order_and_matches_the_ball_on_plane(
        load, omega, eta, min_order):
    r, c = 0.018, 25e-6
    r_x = r * (r + c) / c
    sizes = (128, 192, 256)
    sols = [steady_hip(n, load, omega, eta) for n in sizes]
    films = [s[0].h_central for s in sols]
    e_mod = sols[0][1]
    # second-order Couette scheme (the default): observed order 1.73 at 3 kN, where the inlet
    # is a few cells wide, and 1.95 at 1000 N (docs/verification.md)
    order = observed_order(sizes, films)
    assert min_order < order < 2.2
    limit = richardson_limit(sizes[1:], films[1:], order)
    # 256² is 3.2 % (3 kN) and 0.2 % (1000 N) from the limit
    assert abs(films[-1] / limit - 1) < 0.04
    bop, _, _ = steady_ball_on_plane(192, load, omega * r, eta, r_x)
    # the conformal geometry changes the central film by ≤ 4.2 % (measured 4.2 % and 1.7 %)
    assert abs(bop.h_central / limit - 1) < 0.06
    hm, hc = hamrock_dowson_films(load, omega * r, eta, r_x, e_mod)
    # both sit well below the formula's h_c (regime, not geometry): the recorded finding
    # (0.62 and 0.57 of it)
    assert 0.5 < limit / hc < 0.7 and 0.5 < bop.h_central / hc < 0.7
