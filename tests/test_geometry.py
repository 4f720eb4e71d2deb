"""Tests of hipwear.geometry: cup shapes against values worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hipwear.geometry import (
    SHAPES,
    AlparabolaShape,
    ConchoidShape,
    EllipsoidShape,
    GaussianShape,
    MeasuredShape,
    SphereShape,
    departure,
    make_shape,
)
from hipwear.grid import cup_grid

R_C = 18.025e-3  # cup radius: 18 mm head + 25 µm clearance
DOME = (math.pi / 2, math.pi / 2)  # (θ, φ) of n = (0, 1, 0)
X_AXIS = (math.pi / 2, 0.0)  # n = (1, 0, 0)
Z_AXIS = (0.0, 0.0)  # n = (0, 0, 1)


def test_sphere_is_zero_with_broadcast_shape():
    th, ph = cup_grid(8, 6, R_C).mesh()
    d = SphereShape().departure(th, ph, R_C)
    assert d.shape == (8, 6) and np.all(d == 0.0)


def test_gaussian_hand_values():
    d, sig = 1.25e-6, math.radians(15.0)
    th0, ph0 = math.pi / 2, math.radians(135.0)
    g = GaussianShape(depth=d, sigma=sig, theta0=th0, phi0=ph0)
    # centre: exponent 0 → d = 1.25e-6 m
    assert g.departure(th0, ph0, R_C) == pytest.approx(1.25e-6, rel=1e-15)
    # one σ along θ: exp(−½) = 0.6065306597126334 → 7.581633246407918e-07 m
    assert g.departure(th0 + sig, ph0, R_C) == pytest.approx(7.581633246407918e-07, rel=1e-14)
    # one σ along both: exp(−1) = 0.36787944117144233 → 4.598493014643029e-07 m
    assert g.departure(th0 - sig, ph0 + sig, R_C) == pytest.approx(4.598493014643029e-07,
                                                                   rel=1e-14)
    # two σ along φ: exp(−2) = 0.1353352832366127 → 1.6916910404576588e-07 m
    assert g.departure(th0, ph0 - 2 * sig, R_C) == pytest.approx(1.6916910404576588e-07,
                                                                 rel=1e-14)


def test_gaussian_in_degrees_is_the_same_shape():
    """The paper's Eq. 3 with angles and σ = 15 in degrees equals ours in radians."""
    g = GaussianShape(depth=1.25e-6, sigma=math.radians(15.0), theta0=math.pi / 2,
                      phi0=math.radians(135.0))
    th_deg = np.array([70.0, 90.0, 101.0, 120.0])
    ph_deg = np.array([135.0, 150.0, 128.0, 90.0])
    paper = 1.25e-6 * np.exp(-0.5 * ((ph_deg - 135.0) ** 2 + (th_deg - 90.0) ** 2) / 15.0**2)
    ours = g.departure(np.radians(th_deg), np.radians(ph_deg), R_C)
    np.testing.assert_allclose(ours, paper, rtol=1e-13)


def test_alparabola_hand_values():
    a = AlparabolaShape(alpha=0.9)
    # dome, n = (0,1,0): α²(r − k)² = R² with k = R − R/α → r = k + R/α = R → departure 0
    assert a.departure(*DOME, R_C) == pytest.approx(0.0, abs=1e-18)
    # x axis, n = (1,0,0): α r² + α² k² = R², α k = −R(1 − α) = −0.1 R
    #   → r² = R²(1 − 0.01)/0.9 = 1.1 R² → departure = (√1.1 − 1) R = 0.04880884817015163 R
    assert a.departure(*X_AXIS, R_C) == pytest.approx(0.04880884817015163 * R_C, rel=1e-13)
    # z axis is the same by the rotational symmetry about y
    assert a.departure(*Z_AXIS, R_C) == pytest.approx(0.04880884817015163 * R_C, rel=1e-13)
    # 45° between x and y, n = (1,1,0)/√2: A = α/2 + α²/2 = 0.855, B = −2α²k/√2 = 0.18/√2 R,
    #   C = α²k² − R² = −0.99 R²; B² − 4AC = 0.0162 + 3.3858 = 3.402,
    #   r = (−0.1272792 + 1.8444511) / 1.71 R = 1.0041941037 R
    a_, b_, c_ = 0.855, 0.18 / math.sqrt(2.0), -0.99
    r45 = (-b_ + math.sqrt(b_ * b_ - 4 * a_ * c_)) / (2 * a_)
    assert r45 == pytest.approx(1.0041941037, abs=1e-10)
    assert a.departure(math.pi / 2, math.pi / 4, R_C) == pytest.approx((r45 - 1) * R_C, rel=1e-12)


def test_alparabola_points_lie_on_eq2_and_alpha_one_is_the_sphere():
    th, ph = cup_grid(20, 20, R_C).mesh()
    for alpha in (0.9, 0.999, 0.99999):
        shape = AlparabolaShape(alpha=alpha)
        r = shape.radius_along(th, ph, R_C)
        x, y, z = r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph), r * np.cos(th)
        big_r = R_C
        lhs = (x * x / (big_r**2 / alpha) + (y - big_r + big_r / alpha) ** 2
               / (big_r**2 / alpha**2) + z * z / (big_r**2 / alpha))
        np.testing.assert_allclose(lhs, 1.0, atol=1e-14)  # Eq. 2 to round-off
        d = shape.departure(th, ph, R_C)
        assert np.all(d >= -1e-18)  # never shallower than the reference sphere
    np.testing.assert_allclose(AlparabolaShape(alpha=1.0).departure(th, ph, R_C), 0.0,
                               atol=1e-18)
    # α close to 1: equator departure R(√((1 − (1−α)²)/α) − 1) ≈ R(1−α)/2 ≈ 0.9 µm for 1e-4
    d_eq = AlparabolaShape(alpha=0.9999).departure(*X_AXIS, R_C)
    assert d_eq == pytest.approx(R_C * (math.sqrt((1 - 1e-8) / 0.9999) - 1), rel=1e-9)
    assert d_eq == pytest.approx(0.9012e-6, rel=1e-3)


def test_ellipsoid_hand_values():
    e = EllipsoidShape(ax=18.03e-3, ay=18.05e-3, az=18.04e-3)
    # along each axis r = that semi-axis: 18.03 − 18.025 = 5 µm, 25 µm, 15 µm
    assert e.departure(*X_AXIS, R_C) == pytest.approx(5e-6, rel=1e-9)
    assert e.departure(*DOME, R_C) == pytest.approx(25e-6, rel=1e-9)
    assert e.departure(*Z_AXIS, R_C) == pytest.approx(15e-6, rel=1e-9)
    # n = (1,1,0)/√2: r = 1/√(½/a_x² + ½/a_y²) = √2 a_x a_y / √(a_x² + a_y²)
    #   = √(2 · 325.0809 · 325.8025 / 650.8834) mm = √325.44130 mm = 18.0399917 mm
    #   → departure 14.9917 µm
    r = math.sqrt(2) * 18.03e-3 * 18.05e-3 / math.hypot(18.03e-3, 18.05e-3)
    assert r == pytest.approx(18.0399917e-3, rel=1e-8)
    assert e.departure(math.pi / 2, math.pi / 4, R_C) == pytest.approx(r - R_C, rel=1e-9)
    # a sphere of radius R_C as an ellipsoid has no departure
    th, ph = cup_grid(10, 10, R_C).mesh()
    np.testing.assert_allclose(EllipsoidShape(R_C, R_C, R_C).departure(th, ph, R_C), 0.0,
                               atol=1e-18)


def test_conchoid_hand_values():
    c = ConchoidShape(a=17e-3, b=1.025e-3)
    # dome, ψ = 0: a + b − R_c = 17 + 1.025 − 18.025 mm = 0 (to the round-off of R_c's
    # binary representation, ~1e-15 R_c)
    assert c.departure(*DOME, R_C) == pytest.approx(0.0, abs=1e-15 * R_C)
    # rim, ψ = 90° (n_y = 0): a − R_c = −1.025 mm
    assert c.departure(*X_AXIS, R_C) == pytest.approx(-1.025e-3, rel=1e-12)
    # ψ = 60° (n = (sin 60°, cos 60°, 0), i.e. φ = 30°): a + b/2 − R_c = −0.5125 mm
    assert c.departure(math.pi / 2, math.radians(30.0), R_C) == pytest.approx(-0.5125e-3,
                                                                              rel=1e-12)


def test_measured_map_reproduces_bilinear_data_and_clamps():
    th = np.linspace(0.1, 3.0, 12)
    ph = np.linspace(0.2, 2.9, 9)

    def f(t, p):  # bilinear in (θ, φ): reproduced exactly by linear interpolation
        return 1e-6 * (0.3 + 0.2 * t - 0.1 * p + 0.05 * t * p)

    tt, pp = np.meshgrid(th, ph, indexing="ij")
    m = MeasuredShape(th, ph, f(tt, pp))
    qt = np.array([0.5, 1.234, 2.7])
    qp = np.array([0.3, 1.9, 2.0])
    np.testing.assert_allclose(m.departure(qt, qp, R_C), f(qt, qp), rtol=1e-12)
    # beyond the edges: the nearest edge value
    assert m.departure(0.0, 3.1, R_C) == pytest.approx(f(0.1, 2.9), rel=1e-12)
    with pytest.raises(ValueError, match="departure_map"):
        MeasuredShape(th, ph, f(tt, pp)[:, :-1])


def test_dispatch_by_kind_with_dict_or_object():
    th, ph = cup_grid(6, 6, R_C).mesh()
    params = {"depth": 1e-6, "sigma": 0.3, "theta0": 1.5, "phi0": 2.3}
    np.testing.assert_array_equal(departure("gaussian", params, th, ph, R_C),
                                  GaussianShape(**params).departure(th, ph, R_C))
    shape = ConchoidShape(a=17e-3, b=1e-3)
    np.testing.assert_array_equal(departure("conchoid", shape, th, ph, R_C),
                                  shape.departure(th, ph, R_C))
    assert np.all(departure("sphere", {}, th, ph, R_C) == 0)
    assert set(SHAPES) == {"sphere", "gaussian", "alparabola", "ellipsoid", "conchoid",
                           "measured"}


def test_bad_input_raises_with_field_names():
    with pytest.raises(ValueError, match="shape_kind"):
        make_shape("torus", {})
    with pytest.raises(ValueError, match="missing"):
        make_shape("gaussian", {"depth": 1e-6})
    with pytest.raises(ValueError, match="alpha"):
        AlparabolaShape(alpha=1.2)
    with pytest.raises(ValueError, match="sigma"):
        GaussianShape(depth=1e-6, sigma=0.0, theta0=1.0, phi0=1.0)
    with pytest.raises(ValueError, match="ay"):
        EllipsoidShape(ax=1e-3, ay=-1e-3, az=1e-3)
    with pytest.raises(ValueError, match="cup_radius"):
        SphereShape().departure(1.0, 1.0, 0.0)
