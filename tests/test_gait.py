"""Tests of hipwear.gait: frames, kinematics, angular velocities, loads, sliding velocity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hipwear.gait import (
    ConstantGait,
    GaitSamples,
    ISO14242Gait,
    ProSimGait,
    TableGait,
    anatomical_axes,
    periodic_interpolant,
    relative_motion,
    sample_gait,
    skew,
    sliding_components,
    sliding_speed,
    sliding_velocity,
    unskew,
)
from hipwear.grid import cup_grid, rotation_matrix

BETA = np.radians(45.0)
R_HEAD = 18e-3


def _prosim_table(n: int = 400) -> TableGait:
    """A TableGait sampled from the ProSim reconstruction (open table + period)."""
    g = ProSimGait()
    t = np.arange(n) / n
    fe, aa, ie = g.angles(t)
    load = g.load_reference(t, BETA)
    return TableGait(t, load, fe, aa, ie, period=1.0)


GAITS = {
    "prosim": ProSimGait(),
    "iso": ISO14242Gait(),
    "table": _prosim_table(),
    "constant": ConstantGait(angular_speed=1.5, axis="abduction_adduction"),
}


def _local_extrema(t: np.ndarray, y: np.ndarray, kind: str) -> np.ndarray:
    """Times of strict local maxima (or minima) of a periodic sampled curve."""
    s = y if kind == "max" else -y
    prev, nxt = np.roll(s, 1), np.roll(s, -1)
    return t[(s > prev) & (s >= nxt)]


# --- frames ------------------------------------------------------------------------------
def test_anatomical_axes_orthonormal_right_handed_and_contact_at_90_plus_beta():
    for beta in (0.0, BETA, np.radians(60.0)):
        m, v, a = anatomical_axes(beta)
        basis = np.stack([m, v, a])
        np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(np.cross(m, v), a, atol=1e-15)
        # a vertical load centres the contact at theta = 90 deg, phi = 90 deg + beta
        theta = np.arccos(v[2])
        phi = np.arctan2(v[1], v[0])
        assert theta == pytest.approx(np.pi / 2, abs=1e-15)
        assert phi == pytest.approx(np.pi / 2 + beta, abs=1e-14)


def test_skew_unskew_round_trip():
    w = np.array([0.3, -1.2, 2.5])
    u = np.array([-0.7, 0.4, 1.1])
    np.testing.assert_allclose(skew(w) @ u, np.cross(w, u), atol=1e-15)
    np.testing.assert_allclose(unskew(skew(w)), w, atol=1e-15)


# --- time levels ---------------------------------------------------------------------------
def test_sample_times_and_read_only_arrays():
    s = sample_gait(ProSimGait(period=1.2), 50, BETA)
    assert isinstance(s, GaitSamples)
    np.testing.assert_allclose(s.time, np.arange(50) * 1.2 / 50, rtol=0, atol=1e-15)
    assert s.dt == pytest.approx(1.2 / 50)
    assert s.period == pytest.approx(1.2)
    assert s.load.shape == (50, 3) and s.omega.shape == (50, 3)
    assert s.rotation.shape == (50, 3, 3) and s.fe.shape == (50,)
    with pytest.raises(ValueError):
        s.load[0, 0] = 1.0


# --- orientations --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(GAITS))
def test_rotations_orthonormal_and_identity_at_start(name):
    s = sample_gait(GAITS[name], 64, BETA)
    np.testing.assert_allclose(s.rotation[0], np.eye(3), atol=1e-14)
    qtq = np.einsum("nji,njk->nik", s.rotation, s.rotation)
    np.testing.assert_allclose(qtq, np.broadcast_to(np.eye(3), qtq.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(s.rotation), 1.0, atol=1e-14)


def test_prosim_orientation_against_scipy_rotations():
    """Q(t) = Cᵀ H (C(0)ᵀ H(0))ᵀ with C = Rot(M, FE), H = Rot(V, IE), built independently."""
    g = ProSimGait()
    m, v, _ = anatomical_axes(BETA)
    t = np.array([0.0, 0.13, 0.5, 0.77])
    fe, _, ie = g.angles(t)
    cup = Rotation.from_rotvec(fe[:, None] * m).as_matrix()
    head = Rotation.from_rotvec(ie[:, None] * v).as_matrix()
    q0 = cup[0].T @ head[0]
    expected = np.einsum("nji,njk->nik", cup, head) @ q0.T
    q, _ = relative_motion(g, t, BETA)
    np.testing.assert_allclose(q, expected, atol=1e-14)


@pytest.mark.parametrize("name", ["prosim", "iso", "table"])
def test_omega_matches_central_difference_of_q_second_order(name):
    """skew(ω) = Q̇ Qᵀ: central differences of Q converge to ω at second order."""
    g = GAITS[name]
    t = np.linspace(0.0, 1.0, 37, endpoint=False) + 0.011
    q, omega = relative_motion(g, t, BETA)

    def fd_error(h: float) -> float:
        qp, _ = relative_motion(g, t + h, BETA)
        qm, _ = relative_motion(g, t - h, BETA)
        w_fd = unskew((qp - qm) / (2 * h) @ np.swapaxes(q, 1, 2))
        return float(np.max(np.abs(w_fd - omega)))

    e1, e2 = fd_error(1e-2), fd_error(5e-3)
    scale = float(np.max(np.abs(omega)))
    # truncation error ~ h² |ω''| / 6 ≈ 1e-4 · (2π)² / 6 ≈ 7e-4 relative at h = 1e-2 T
    assert e1 / scale < 2e-3
    order = np.log2(e1 / e2)
    assert 1.9 < order < 2.1, (e1, e2, order)


@pytest.mark.parametrize("name", ["prosim", "iso"])
def test_head_field_carried_round_the_cycle_returns_to_itself(name):
    """Integrating ω over a cycle (exponential midpoint rule) brings Q back to I at O(dt²), and a
    head-fixed field seen from the cup returns to itself; the closed form has Q(T) = Q(0) = I."""
    g = GAITS[name]
    q_end, _ = relative_motion(g, g.period, BETA)
    np.testing.assert_allclose(q_end[0], np.eye(3), atol=1e-13)

    grid = cup_grid(24, 24, R_HEAD)
    n = grid.normals().reshape(3, -1)

    def field(x):  # a smooth head-fixed field, evaluated at head-frame directions x (3, N)
        return np.exp(0.8 * x[0] - 0.5 * x[1] + 0.3 * x[2])

    def carried(steps: int) -> tuple[float, float, float]:
        dt = g.period / steps
        _, w = relative_motion(g, (np.arange(steps) + 0.5) * dt, BETA)
        q = np.eye(3)
        mid_err = 0.0
        for k in range(steps):
            ang = np.linalg.norm(w[k]) * dt
            q = rotation_matrix(w[k], ang) @ q
            if k == steps // 2 - 1:  # compare with the closed form at mid-cycle
                q_ref, _ = relative_motion(g, (k + 1) * dt, BETA)
                mid_err = float(np.max(np.abs(q - q_ref[0])))
        seen = field(q.T @ n)  # the head field seen by the cup mesh after one cycle
        return float(np.max(np.abs(q - np.eye(3)))), float(np.max(np.abs(seen - field(n)))), mid_err

    e1, f1, m1 = carried(200)
    e2, f2, m2 = carried(400)
    assert e1 < 1e-4 and f1 < 1e-3 and m1 < 1e-4
    assert 3.6 < e1 / e2 < 4.4, (e1, e2)  # second order: halving dt quarters the error
    assert 3.6 < m1 / m2 < 4.4, (m1, m2)
    assert f2 < f1 / 3.6


def test_constant_gait_rotates_at_constant_speed_about_its_axis():
    for idx, axis in enumerate(("flexion_extension", "internal_external",
                                "abduction_adduction")):
        g = ConstantGait(load=2000.0, angular_speed=1.5, axis=axis)
        s = sample_gait(g, 20, BETA)
        ax = anatomical_axes(BETA)[idx]
        np.testing.assert_allclose(s.omega, np.broadcast_to(1.5 * ax, (20, 3)), atol=1e-15)
        q_ref = Rotation.from_rotvec(1.5 * s.time[:, None] * ax).as_matrix()
        np.testing.assert_allclose(s.rotation, q_ref, atol=1e-14)
        np.testing.assert_allclose(s.load, np.broadcast_to(2000.0 * anatomical_axes(BETA)[1],
                                                           (20, 3)), atol=1e-12)


# --- loads ---------------------------------------------------------------------------------
def test_prosim_load_periodic_with_documented_peaks():
    g = ProSimGait()
    t = np.arange(100_000) / 100_000
    w = g.load_magnitude(t)
    np.testing.assert_allclose(g.load_magnitude(t + 1.0), w, rtol=1e-13)
    np.testing.assert_allclose(g.load_magnitude(t - 3.0), w, rtol=1e-12)
    peaks = _local_extrema(t, w, "max")
    np.testing.assert_allclose(peaks, [0.2, 0.4], atol=2e-5)
    assert w.max() == pytest.approx(3000.0, rel=1e-12)  # PCHIP: no overshoot
    valleys = _local_extrema(t, w, "min")
    assert np.any(np.abs(valleys - 0.3) < 2e-5)
    assert g.load_magnitude(0.3)[0] == pytest.approx(1800.0)
    swing = w[(t >= 0.6)]
    np.testing.assert_allclose(swing, 300.0, rtol=1e-12)
    assert w.min() == pytest.approx(300.0, rel=1e-12)
    # C¹ across the period boundary: one-sided slopes agree
    d = g._load.derivative(np.array([1e-9, 1.0 - 1e-9]))
    assert abs(d[0] - d[1]) < 1e-3


def test_prosim_angles_hit_their_extremes():
    g = ProSimGait()
    fe, aa, ie = g.angles(np.array([0.0, 0.25, 0.5, 0.75]))
    np.testing.assert_allclose(np.degrees(fe), [30.0, 7.5, -15.0, 7.5], atol=1e-12)
    np.testing.assert_allclose(np.degrees(ie), [0.0, 10.0, 0.0, -10.0], atol=1e-12)
    np.testing.assert_allclose(aa, 0.0)


def test_iso_load_and_angles():
    g = ISO14242Gait()
    t = np.arange(100_000) / 100_000
    w = g.load_magnitude(t)
    np.testing.assert_allclose(g.load_magnitude(t + 2.0), w, rtol=1e-12)
    np.testing.assert_allclose(_local_extrema(t, w, "max"), [0.12, 0.50], atol=2e-5)
    assert w.max() == pytest.approx(3000.0, rel=1e-12)
    np.testing.assert_allclose(w[t >= 0.62], 300.0, rtol=1e-12)
    fe, aa, ie = (np.degrees(a) for a in g.angles(t))
    for arr, hi, lo in ((fe, 25.0, -18.0), (aa, 7.0, -4.0), (ie, 2.0, -11.0)):
        assert arr.max() == pytest.approx(hi, abs=1e-6)
        assert arr.min() == pytest.approx(lo, abs=1e-6)
    assert t[np.argmax(fe)] == pytest.approx(0.0, abs=1e-5)
    assert t[np.argmin(fe)] == pytest.approx(0.5, abs=1e-5)


def test_load_fixed_to_cup_and_fixed_in_space():
    g = ProSimGait()
    m, v, a = anatomical_axes(BETA)
    cup = sample_gait(g, 100, BETA, load_frame="cup")
    mag = g.load_magnitude(cup.time)
    np.testing.assert_allclose(cup.load, mag[:, None] * v, atol=1e-9)
    space = sample_gait(g, 100, BETA, load_frame="space")
    np.testing.assert_allclose(np.linalg.norm(space.load, axis=1), mag, rtol=1e-13)
    # pure flexion: W_cup = |W| (cos FE V − sin FE A)  (Rot(M, −FE) V, M × V = A)
    fe = space.fe
    expected = mag[:, None] * (np.cos(fe)[:, None] * v - np.sin(fe)[:, None] * a)
    np.testing.assert_allclose(space.load, expected, atol=1e-9)


def test_space_load_with_abduction_against_scipy():
    g = ISO14242Gait()
    m, v, a = anatomical_axes(BETA)
    s = sample_gait(g, 40, BETA, load_frame="space")
    cup = (Rotation.from_rotvec(s.fe[:, None] * m) * Rotation.from_rotvec(s.aa[:, None] * a))
    expected = cup.inv().apply(g.load_magnitude(s.time)[:, None] * v)
    np.testing.assert_allclose(s.load, expected, atol=1e-9)


# --- table gaits ---------------------------------------------------------------------------
def test_table_gait_reproduces_nodes_and_analytic_velocity():
    table = GAITS["table"]
    ref = ProSimGait()
    t_nodes = table.time[::17]
    fe_t, _, ie_t = table.angles(t_nodes)
    fe_r, _, ie_r = ref.angles(t_nodes)
    np.testing.assert_allclose(fe_t, fe_r, atol=1e-14)
    np.testing.assert_allclose(ie_t, ie_r, atol=1e-14)
    # between the nodes, the spline's derivative of sinusoids sampled at h = T/400 has error
    # ~ h³ (2π)⁴ max|angle| / 24 ≈ 3e-7 rad/s; allow 1e-5 relative to max|ω| ≈ 2.5 rad/s
    t = np.linspace(0.0, 1.0, 101)[:-1] + 0.0013
    _, w_t = relative_motion(table, t, BETA)
    _, w_r = relative_motion(ref, t, BETA)
    assert np.max(np.abs(w_t - w_r)) < 1e-5 * np.max(np.abs(w_r))
    # and its load reproduces the vertical load at the nodes
    np.testing.assert_allclose(table.load_reference(table.time, BETA),
                               table.load, atol=1e-9)


def test_table_gait_closure_rules():
    t = np.linspace(0.0, 1.0, 11)
    fe = 0.3 * np.cos(2 * np.pi * t)
    z = np.zeros_like(t)
    load = np.column_stack([z, 1000.0 + 500 * np.cos(2 * np.pi * t), z])
    closed = TableGait(t, load, fe, z, z)  # last row repeats the first: period = 1 s
    assert closed.period == pytest.approx(1.0)
    with pytest.raises(ValueError, match="period"):
        TableGait(t[:-1] * 1.0, load[:-1] + np.arange(10)[:, None], fe[:-1], z[:-1], z[:-1])
    opened = TableGait(t[:-1], load[:-1], fe[:-1], z[:-1], z[:-1], period=1.0)
    np.testing.assert_allclose(opened.angles(np.array([0.37]))[0], closed.angles(0.37)[0],
                               atol=1e-14)
    with pytest.raises(ValueError, match="period"):
        TableGait(t, load, fe, z, z, period=0.5)
    with pytest.raises(ValueError, match="load"):
        TableGait(t, load[:, :2], fe, z, z)


def test_periodic_pchip_is_periodic_and_monotone_between_nodes():
    f = periodic_interpolant(np.array([0.0, 0.3, 0.6]), np.array([1.0, 3.0, 2.0]), 1.0)
    s = np.linspace(0.0, 1.0, 2001)
    np.testing.assert_allclose(f(s + 1.0), f(s), atol=1e-13)
    y = f(s)
    assert y.max() <= 3.0 + 1e-12 and y.min() >= 1.0 - 1e-12
    assert f(np.array([1.0]))[0] == pytest.approx(1.0)
    # C¹ across the wrap where the data pass monotonically through the first node
    g = periodic_interpolant(np.array([0.0, 0.3, 0.6]), np.array([2.0, 3.0, 1.0]), 1.0)
    left, right = g.derivative(np.array([1.0 - 1e-10, 1e-10]))
    assert right > 1.0  # a real slope, not a flat extremum
    assert left == pytest.approx(right, rel=1e-6)
    for method in ("pchip", "spline"):
        h = periodic_interpolant(np.array([0.0, 0.25, 0.5, 0.75]),
                                 np.array([0.0, 1.0, 0.5, -1.0]), 2.0, method)
        d = h.derivative(np.array([2.0 - 1e-10, 1e-10, 4.0 + 1e-10]))
        np.testing.assert_allclose(d, d[1], rtol=1e-6)


# --- sliding velocity (Eq. 7–8) ------------------------------------------------------------
def test_sliding_velocity_matches_eq8():
    grid = cup_grid(33, 31, R_HEAD)
    th, ph = grid.mesh()
    n = grid.normals()
    e_t, e_p = grid.tangent_basis()
    wx, wy = 0.9, -1.7
    v = sliding_velocity(np.array([wx, wy, 0.0]), n, R_HEAD)
    v_theta = np.sum(v * e_t, axis=0)
    v_phi = np.sum(v * e_p, axis=0)
    r = R_HEAD
    # Eq. 8 as printed in the paper
    eq8_t = -r * wx * np.sin(ph) + r * wy * np.cos(ph)
    eq8_p = -r * wx * np.cos(ph) * np.cos(th) - r * wy * np.sin(ph) * np.cos(th)
    np.testing.assert_allclose(v_theta, eq8_t, atol=1e-16)
    np.testing.assert_allclose(v_phi, eq8_p, atol=1e-16)
    np.testing.assert_allclose(np.sum(v * n, axis=0), 0.0, atol=1e-17)  # tangential
    np.testing.assert_allclose(sliding_speed(np.array([wx, wy, 0.0]), n, R_HEAD),
                               np.hypot(eq8_t, eq8_p), atol=1e-16)  # Eq. 7
    # with a z component too
    w3 = np.array([wx, wy, 0.6])
    v3 = sliding_velocity(w3, n, R_HEAD)
    ct, cp = sliding_components(w3, th, ph, R_HEAD)
    np.testing.assert_allclose(np.sum(v3 * e_t, axis=0), ct, atol=1e-16)
    np.testing.assert_allclose(np.sum(v3 * e_p, axis=0), cp, atol=1e-16)


# --- bad input -------------------------------------------------------------------------------
def test_bad_input_raises_with_field_names():
    with pytest.raises(ValueError, match="inclination"):
        sample_gait(ProSimGait(), 100, 45.0)
    with pytest.raises(ValueError, match="steps_per_cycle"):
        sample_gait(ProSimGait(), 0, BETA)
    with pytest.raises(ValueError, match="load_frame"):
        sample_gait(ProSimGait(), 10, BETA, load_frame="pelvis")
    with pytest.raises(ValueError, match="load_times"):
        ProSimGait(load_times=(0.0, 0.5, 1.2), load_values=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="load_values"):
        ProSimGait(load_times=(0.0, 0.5), load_values=(1.0, -2.0))
    with pytest.raises(ValueError, match="period"):
        ProSimGait(period=0.0)
    with pytest.raises(ValueError, match="axis"):
        ConstantGait(axis="sideways")
    with pytest.raises(ValueError, match="fe_max_deg"):
        ISO14242Gait(fe_max_deg=-30.0)
    with pytest.raises(ValueError, match="omega"):
        sliding_velocity(np.zeros(2), np.zeros((3, 4)), R_HEAD)


def test_plot_gait_writes_png(tmp_path):
    from hipwear.plots import plot_gait

    out = plot_gait(sample_gait(ISO14242Gait(), 100, BETA), tmp_path / "gait.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_model_verification_cases_pass_quickly():
    import hipwear.verification as ver

    ver._load_cases()
    import hipwear.verification.model  # noqa: F401  (registers its cases if not yet loaded)

    cases = [(n, fn) for n, fn in ver.CASES if fn.__module__ == "hipwear.verification.model"]
    assert len(cases) >= 4
    rows = [r for _, fn in cases for r in fn()]
    failed = [r for r in rows if not r.passed]
    assert not failed, failed
