"""Tests of hipwear.grid: areas, normals, rotations, angles and bilinear interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hipwear.grid import (
    SphereGrid,
    bilinear_weights,
    cartesian_to_angles,
    cup_grid,
    head_grid,
    interpolate,
    interpolate_point,
    rotation_matrix,
)

R = 18e-3


@pytest.mark.parametrize("n_theta,n_phi", [(2, 2), (16, 16), (37, 53), (256, 256)])
def test_cell_areas_sum_to_sphere_areas(n_theta, n_phi):
    # exact band areas R²(cos θ₋ − cos θ₊)Δφ telescope to 2R² · π: only round-off remains
    cup = cup_grid(n_theta, n_phi, R)
    assert cup.cell_areas().sum() == pytest.approx(2 * math.pi * R**2, rel=1e-12)
    assert np.all(cup.cell_areas() > 0)
    head = head_grid(n_theta, n_phi, R)
    assert head.cell_areas().sum() == pytest.approx(4 * math.pi * R**2, rel=1e-12)
    assert head.shape == (n_theta, 2 * n_phi)


def test_eq12_midpoint_areas_converge_at_second_order():
    """Eq. 12, (πR/m)² sin θ, is the midpoint rule of the exact area: error O(m⁻²)."""
    errs = []
    for m in (16, 32, 64):
        g = cup_grid(m, m, R)
        th, _ = g.mesh()
        eq12 = (math.pi * R / m) ** 2 * np.sin(th)
        errs.append(abs(eq12.sum() - 2 * math.pi * R**2) / (2 * math.pi * R**2))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    np.testing.assert_allclose(orders, 2.0, atol=0.02)


def test_normals_points_and_tangent_basis():
    g = cup_grid(19, 23, R)
    n = g.normals()
    np.testing.assert_allclose(np.sum(n * n, axis=0), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(g.points(), axis=0), R, rtol=1e-15)
    e_t, e_p = g.tangent_basis()
    for a, b in ((e_t, e_t), (e_p, e_p)):
        np.testing.assert_allclose(np.sum(a * b, axis=0), 1.0, atol=1e-15)
    for a, b in ((e_t, e_p), (e_t, n), (e_p, n)):
        np.testing.assert_allclose(np.sum(a * b, axis=0), 0.0, atol=1e-15)
    # (n, e_θ, e_φ) is right-handed: e_θ × e_φ = n
    np.testing.assert_allclose(np.cross(e_t, e_p, axis=0), n, atol=1e-15)
    # the dome (θ, φ) = (90°, 90°) is the cup axis y
    i, j = g.index_of(math.pi / 2, math.pi / 2)
    assert (i, j) == (9, 11)
    np.testing.assert_allclose(n[:, i, j], [0.0, 1.0, 0.0], atol=0.1)


def test_cup_mesh_covers_the_y_positive_hemisphere():
    n = cup_grid(30, 30, R).normals()
    assert np.all(n[1] > 0)  # sin θ sin φ > 0 at every cell centre


def test_rotation_matrices_orthonormal_right_handed_and_match_scipy():
    rng = np.random.default_rng(1)
    for _ in range(20):
        axis = rng.normal(size=3)
        ang = rng.uniform(-math.pi, math.pi)
        q = rotation_matrix(axis, ang)
        np.testing.assert_allclose(q.T @ q, np.eye(3), atol=1e-15)
        assert np.linalg.det(q) == pytest.approx(1.0, abs=1e-15)
        unit = axis / np.linalg.norm(axis)
        np.testing.assert_allclose(q @ unit, unit, atol=1e-15)  # the axis stays put
        np.testing.assert_allclose(q, Rotation.from_rotvec(ang * unit).as_matrix(), atol=1e-14)
    # right-handed: a quarter turn about z takes x to y, about x takes y to z
    np.testing.assert_allclose(rotation_matrix([0, 0, 1], math.pi / 2) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)
    np.testing.assert_allclose(rotation_matrix([1, 0, 0], math.pi / 2) @ [0, 1, 0], [0, 0, 1],
                               atol=1e-15)
    batch = rotation_matrix([0.0, 2.0, 0.0], np.array([0.0, 0.5, 1.0]))
    assert batch.shape == (3, 3, 3)
    np.testing.assert_allclose(batch[0], np.eye(3), atol=1e-16)
    np.testing.assert_allclose(batch[2], rotation_matrix([0, 1, 0], 1.0), atol=1e-16)


def test_cartesian_to_angles_round_trip():
    g = head_grid(12, 12, R)
    th, ph = g.mesh()
    t2, p2 = cartesian_to_angles(g.points())
    np.testing.assert_allclose(t2, th, atol=1e-14)
    np.testing.assert_allclose(p2, ph, atol=1e-14)


def test_interpolation_exact_at_centres_and_zero_outside_the_cup():
    g = cup_grid(10, 14, R)
    th, ph = g.mesh()
    vals = np.cos(th) * np.sin(ph) + th * ph
    np.testing.assert_allclose(interpolate(g, vals, th, ph), vals, atol=1e-14)
    # a point in φ ∈ (π, 2π) is outside the cup hemisphere
    out = interpolate(g, np.ones(g.shape), np.array([1.0, 2.0]), np.array([3.5, -0.2]))
    np.testing.assert_array_equal(out, [0.0, 0.0])
    # inside, the weights are a partition of unity
    _, w, inside = bilinear_weights(g, np.array([0.01, 1.3, 3.1]), np.array([0.02, 1.7, 3.13]))
    assert np.all(inside)
    np.testing.assert_allclose(w.sum(axis=0), 1.0, atol=1e-15)


def test_interpolation_reproduces_bilinear_functions_of_the_angles():
    """Bilinear in (θ, φ) is reproduced exactly between cell centres (also across φ = 0 on the
    periodic head mesh for a 2π-periodic function)."""
    g = cup_grid(20, 24, 1.0)
    th, ph = g.mesh()

    def f(t, p):
        return 0.3 + 1.2 * t - 0.7 * p + 0.4 * t * p

    qt = np.array([0.2, 1.0, 2.9])
    qp = np.array([0.1, 1.5, 3.0])
    # between the first and last centres only (outside them the scheme is constant)
    qt = np.clip(qt, g.theta[0], g.theta[-1])
    qp = np.clip(qp, g.phi[0], g.phi[-1])
    np.testing.assert_allclose(interpolate(g, f(th, ph), qt, qp), f(qt, qp), atol=1e-13)
    h = head_grid(20, 24, 1.0)
    ht, hp = h.mesh()
    c = np.cos(hp)  # at φ = 0.01 (between the last and first centres) the wrap is used
    lin = np.cos(h.phi[-1]) + (np.cos(h.phi[0]) - np.cos(h.phi[-1])) * (
        (0.01 + 2 * math.pi - h.phi[-1]) / h.dphi
    )
    assert interpolate(h, c, np.array([1.0]), np.array([0.01]))[0] == pytest.approx(lin,
                                                                                   rel=1e-13)


def _rotated_points(interior: float = 0.15, n: int = 20_000):
    """Many directions (a fixed random sample), rotated by Q, inside the cup hemisphere and at
    least ``interior`` rad from its rim. Many points, so that the maximum error samples every
    position inside a cell and converges smoothly with the grid."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(3, n))
    x /= np.linalg.norm(x, axis=0)
    pts = rotation_matrix(np.array([1.0, 2.0, 3.0]), 0.4) @ x
    th, ph = cartesian_to_angles(pts)
    keep = ((th > interior) & (th < np.pi - interior) & (ph > interior)
            & (ph < np.pi - interior))
    return pts[:, keep], th[keep], ph[keep]


def _field(x):
    return np.exp(0.7 * x[0] - 0.4 * x[1] + 0.5 * x[2])


def _cup_errors(interior: float) -> np.ndarray:
    pts, th, ph = _rotated_points(interior)
    errs = []
    for m in (16, 32, 64, 128):
        g = cup_grid(m, m, 1.0)
        errs.append(np.max(np.abs(interpolate(g, _field(g.normals()), th, ph) - _field(pts))))
    return np.array(errs)


def test_bilinear_interpolation_to_rotated_points_is_second_order():
    """Observed order ≈ 2 over three refinements (16 → 32 → 64 → 128) for points a fixed
    distance (0.15 rad) from the rim."""
    errs = _cup_errors(0.15)
    orders = np.log2(errs[:-1] / errs[1:])
    print("cup-mesh bilinear max errors", errs, "orders", orders)
    # bilinear error ≤ (Δθ² |f_θθ| + Δφ² |f_φφ|)/8 with Δ = π/128 and |f''| ≲ 2.6 here
    # (|∇f| ≤ 0.95, f ≤ e^0.95): ≈ 2e-4
    assert errs[-1] < 2e-4
    np.testing.assert_allclose(orders, 2.0, atol=0.1)


def test_bilinear_interpolation_near_the_rim_is_first_order():
    """Within half a cell of the rim the scheme extrapolates the edge value (constant), so the
    maximum error over the whole hemisphere falls only at first order (documented behaviour;
    the rim carries no pressure and no wear)."""
    errs = _cup_errors(0.0)
    orders = np.log2(errs[:-1] / errs[1:])
    print("cup-mesh bilinear max errors incl. rim band", errs, "orders", orders)
    assert np.all(orders > 0.9) and np.all(orders < 1.5)


def test_head_mesh_interpolation_is_second_order_over_the_whole_sphere():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3, 20_000))
    x /= np.linalg.norm(x, axis=0)
    th, ph = cartesian_to_angles(x)
    keep = (th > 0.15) & (th < np.pi - 0.15)  # the θ-poles use constant extrapolation
    x, th, ph = x[:, keep], th[keep], ph[keep]
    errs = []
    for m in (16, 32, 64, 128):
        g = head_grid(m, m, 1.0)
        errs.append(np.max(np.abs(interpolate(g, _field(g.normals()), th, ph) - _field(x))))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("head-mesh bilinear errors", errs, "orders", orders)
    np.testing.assert_allclose(orders, 2.0, atol=0.1)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="n_theta"):
        SphereGrid(1, 4, R)
    with pytest.raises(ValueError, match="radius"):
        cup_grid(4, 4, -1.0)
    for span in (0.0, 7.0):
        with pytest.raises(ValueError, match="phi_span"):
            SphereGrid(4, 4, R, phi_span=span)


def test_restriction_is_exact_for_linear_fields_and_second_order_for_smooth_ones():
    from hipwear.grid import restrict

    fine, coarse = cup_grid(32, 24, 0.018), cup_grid(16, 12, 0.018)
    th, ph = fine.mesh()
    tc, pc = coarse.mesh()
    # the mean of each 2×2 block sits at the coarse cell centre in (θ, φ)
    lin = restrict(np.stack([1.0 + 2.0 * th - 0.5 * ph, 3.0 * ph]))
    assert lin.shape == (2, 16, 12)
    assert np.allclose(lin[0], 1.0 + 2.0 * tc - 0.5 * pc, rtol=0, atol=1e-13)
    assert np.allclose(lin[1], 3.0 * pc, rtol=0, atol=1e-13)
    # smooth: the error falls by 4 when both meshes are refined by 2
    errs = []
    for n in (16, 32, 64):
        f, c = cup_grid(2 * n, 2 * n, 0.018), cup_grid(n, n, 0.018)
        t, p = f.mesh()
        t2, p2 = c.mesh()
        errs.append(np.abs(restrict(np.sin(2 * t) * np.cos(p)) - np.sin(2 * t2) * np.cos(p2)).max())
    assert 3.6 < errs[0] / errs[1] < 4.4 and 3.6 < errs[1] / errs[2] < 4.4
    with pytest.raises(ValueError, match="even lengths"):
        restrict(np.zeros((5, 4)))


@pytest.mark.parametrize("kind", ["cup", "head", "patch"])
def test_interpolation_at_one_point_equals_the_array_form_bit_for_bit(kind):
    if kind == "cup":
        g = cup_grid(13, 19, R)
    elif kind == "head":
        g = head_grid(12, 20, R)
    else:
        g = SphereGrid(9, 11, R, phi_span=0.8, theta_min=0.9, theta_max=2.1, phi_min=0.3)
    rng = np.random.default_rng(11)
    f = rng.normal(size=g.shape)
    # inside, outside, across φ = 0 and 2π, beyond the last cell centres and the poles
    th = np.concatenate([rng.uniform(0, np.pi, 400), [0.0, np.pi, 1e-9, 0.95, 2.05]])
    ph = np.concatenate([rng.uniform(-7, 7, 400), [0.0, 6.28, -1e-9, 0.31, 1.09]])
    ref = interpolate(g, f, th, ph)
    got = np.array([interpolate_point(g, f, a, b) for a, b in zip(th, ph)])
    np.testing.assert_array_equal(got, ref)
    assert np.any(ref == 0.0) == (kind != "head")
    assert math.isnan(interpolate_point(g, f, math.nan, 1.0))
    assert math.isnan(interpolate_point(g, f, 1.0, math.inf))
