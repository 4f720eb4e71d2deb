"""Tests of hipwear.wear: wear laws, cup/head accumulation, frame samplers, volumes, updates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hipwear.gait import ProSimGait, sample_gait, sliding_speed
from hipwear.grid import cup_grid, head_grid, interpolate, rotation_matrix
from hipwear.wear import (
    PAPER_WEAR_LAW,
    ArchardLaw,
    CupSampler,
    HeadSampler,
    WearLaw,
    apply_update,
    cycle_wear,
    to_mm3,
    to_mm3_per_mc,
    to_um,
    volume,
    wear_depth,
)

R = 18e-3
BETA = math.radians(45.0)
Z = np.array([0.0, 0.0, 1.0])
Y = np.array([0.0, 1.0, 0.0])


def identity_rotations(n):
    return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()


def samplers(m, rotations):
    cup = cup_grid(m, m, R)
    head = head_grid(m, m, R)
    return cup, head, HeadSampler.build(cup, head, rotations), CupSampler.build(cup, head,
                                                                                rotations)


def contact_fields(cup, load):
    """A Hertz-like pressure (radius 20°) around each step's load direction and a film rising
    away from it (crossing λ = 3 inside the contact), shapes (n, nθ, nφ)."""
    nrm = cup.normals()
    d = load / np.linalg.norm(load, axis=1, keepdims=True)
    c = np.einsum("ki,iab->kab", d, nrm)
    psi = np.arccos(np.clip(c, -1.0, 1.0))
    p = 36e6 * np.sqrt(np.clip(1.0 - (psi / 0.35) ** 2, 0.0, None))
    h = 20e-9 + 2e-6 * (1.0 - c)  # λ = 3 at ψ ≈ 18°
    return p, h


# --------------------------------------------------------------------------------------
# the law (Eq. 4–5)
# --------------------------------------------------------------------------------------
# p = 10 MPa, |v| = 0.02 m/s: k_w p |v| = 2e-17 · 1e7 · 0.02 = 4e-12 m/s. The film factor
# λ^(−2.24), worked with 40-digit decimal arithmetic: 0.5^(−2.24) = 2^2.24 = 4.723970645718...,
# 2.999^(−2.24) = 0.0854225863936905...; rates 1.889588258287249e-11 and 3.416903455747622e-13.
HAND = [
    (0.5, 1.889588258287248639e-11),
    (1.0, 4e-12),
    (2.999, 3.416903455747621619e-13),
    (3.0, 0.0),
    (5.0, 0.0),
]


@pytest.mark.parametrize("lam,expected", HAND)
def test_wear_law_hand_worked(lam, expected):
    law = WearLaw()
    h = lam * 40e-9
    rate = law.rate(10e6, 0.02, h)
    # the power is evaluated to a few ulp: 1e-14 relative
    assert rate == pytest.approx(expected, rel=1e-14, abs=0.0)


def test_cut_off_exactly_at_three():
    law = WearLaw()
    # decimal inputs at the cut-off give λ = 2.9999999999999996 or 3.0000000000000004 in binary
    # floating point; both are the cut-off: no wear
    for h in (120e-9, 3 * 40e-9, 3.0 * law.roughness):
        assert law.rate(10e6, 0.02, h) == 0.0
    # one part in 1e9 below the cut-off wears, at the rate k p v 3^(−a)
    h = 120e-9 * (1 - 1e-9)
    assert law.rate(10e6, 0.02, h) == pytest.approx(4e-12 * 3.0**-2.24, rel=1e-8)
    # another cut-off and exponent: λ = 1.5 < 2 wears with 1.5^(-1), λ = 2 does not
    other = WearLaw(coefficient=1e-16, exponent=1.0, roughness=20e-9, lambda_cutoff=2.0)
    np.testing.assert_allclose(other.rate(1e6, 0.1, np.array([30e-9, 40e-9, 60e-9])),
                               [1e-16 * 1e6 * 0.1 / 1.5, 0.0, 0.0], rtol=1e-15)


def test_power_law_slope_and_linearity():
    law = PAPER_WEAR_LAW
    h = np.array([10e-9, 20e-9, 40e-9, 80e-9])
    r = law.rate(5e6, 0.01, h)
    # halving h multiplies the rate by 2^a
    np.testing.assert_allclose(r[:-1] / r[1:], 2.0**2.24, rtol=1e-14)
    # linear in p and |v|
    assert law.rate(10e6, 0.01, 20e-9) == pytest.approx(2 * r[1], rel=1e-15)
    assert law.rate(5e6, 0.03, 20e-9) == pytest.approx(3 * r[1], rel=1e-15)
    np.testing.assert_allclose(law.film_factor(h), (40e-9 / h) ** 2.24, rtol=1e-15)
    assert law.film_factor(np.array([200e-9]))[0] == 0.0
    # Eq. 6: one step's depth is rate · Δt
    assert wear_depth(law, 5e6, 0.01, 20e-9, 0.01) == pytest.approx(r[1] * 0.01, rel=1e-15)


def test_law_rejects_bad_input():
    law = WearLaw()
    with pytest.raises(ValueError, match="film h"):
        law.rate(1e6, 0.01, 0.0)
    with pytest.raises(ValueError, match="pressure p"):
        law.rate(-1.0, 0.01, 1e-8)
    with pytest.raises(ValueError, match="sliding speed"):
        law.rate(1.0, np.nan, 1e-8)
    with pytest.raises(ValueError, match="WearLaw.roughness"):
        WearLaw(roughness=0.0)
    with pytest.raises(ValueError, match="WearLaw.coefficient"):
        WearLaw(coefficient=-1e-17)
    with pytest.raises(ValueError, match="WearLaw.lambda_cutoff"):
        WearLaw(lambda_cutoff=float("inf"))
    with pytest.raises(ValueError, match="both or neither"):
        ArchardLaw(1e-17, running_in_coefficient=2e-17)
    with pytest.raises(ValueError, match="running_in_cycles"):
        ArchardLaw(1e-17, running_in_coefficient=2e-17, running_in_cycles=0)
    with pytest.raises(ValueError, match="needs the film"):
        wear_depth(law, 1.0, 1.0, None, 0.1)
    with pytest.raises(ValueError, match="dt"):
        wear_depth(law, 1.0, 1.0, 1e-8, 0.0)


# --------------------------------------------------------------------------------------
# uniform fields: analytic volumes (Eq. 11–12)
# --------------------------------------------------------------------------------------
def test_uniform_field_volume_is_exact_on_cup_and_head():
    m, n, dt = 24, 7, 0.01
    law = WearLaw()
    p0, h0, v0 = 8e6, 30e-9, 0.015
    rate = law.rate(p0, v0, h0)
    cup, head, hs, _ = samplers(m, identity_rotations(n))
    # cup: n steps of the uniform field; the exact cell areas sum to 2πR² (round-off only)
    depth = sum(wear_depth(law, np.full(cup.shape, p0), np.full(cup.shape, v0),
                           np.full(cup.shape, h0), dt) for _ in range(n))
    exact = rate * dt * n * 2 * math.pi * R**2
    assert volume(cup, depth) == pytest.approx(exact, rel=1e-12)
    # head at Q = I: p and h interpolated onto the head cells inside the cup are the uniform
    # values (weights sum to one), outside they are 0; the inside cells cover the hemisphere
    ph = hs.to_head(np.full((n, *cup.shape), p0))
    hh = hs.to_head(np.full((n, *cup.shape), h0))
    inside = ph > 0
    np.testing.assert_allclose(ph[inside], p0, rtol=1e-14)
    np.testing.assert_allclose(hh[inside], h0, rtol=1e-14)
    assert np.all(inside[:, :, :m]) and not np.any(inside[:, :, m:])
    head_depth = sum(wear_depth(law, ph[k][inside[k]], v0, hh[k][inside[k]], dt)
                     * head.cell_areas()[inside[k]] for k in range(n))
    assert np.sum(head_depth) == pytest.approx(exact, rel=1e-12)


def test_head_equals_cup_at_identity_for_any_motion():
    """At Q = I the head cells with φ < π are the cup cells: same p, h and sliding speed."""
    m, n = 20, 5
    cup, head, hs, _ = samplers(m, identity_rotations(n))
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 30e6, (n, m, m)) * (rng.uniform(size=(n, m, m)) > 0.3)
    h = rng.uniform(20e-9, 150e-9, (n, m, m))
    omega = rng.normal(size=(n, 3))
    cw = cycle_wear(WearLaw(), cup, hs, p, h, omega, 0.01)
    assert cw.cup_volume > 0
    # the places Q X = X come back from arccos/arctan2 to within an ulp, so a neighbour may get
    # a weight of ~1e-16: round-off only
    np.testing.assert_allclose(cw.head_depth[:, :m], cw.cup_depth, rtol=1e-12,
                               atol=1e-12 * cw.cup_depth.max())
    assert np.all(cw.head_depth[:, m:] == 0.0)
    np.testing.assert_allclose(cw.head_step_volume, cw.cup_step_volume, rtol=1e-12)
    # the step volumes add up to the volume of the cycle's depth (Eq. 11)
    assert cw.cup_volume == pytest.approx(volume(cup, cw.cup_depth), rel=1e-12)
    assert cw.head_volume == pytest.approx(volume(head, cw.head_depth), rel=1e-12)


def test_uniform_field_rotating_about_z_converges_to_the_analytic_volume():
    """p, h uniform, ω = Ω ẑ: |v| = ΩR sinθ, volume per step k p Ω R³ (π²/2) λ^(−a) Δt;
    the cell sums of sinθ A are a midpoint rule: the error falls at second order."""
    law = WearLaw()
    p0, h0, omega, dt, n = 5e6, 25e-9, 1.3, 0.02, 3
    exact = law.coefficient * p0 * omega * R**3 * math.pi**2 / 2 * law.film_factor(
        np.array([h0]))[0] * dt * n
    errs = []
    for m in (16, 32, 64):
        cup, head, hs, _ = samplers(m, identity_rotations(n))
        cw = cycle_wear(law, cup, hs, np.full((n, m, m), p0), np.full((n, m, m), h0),
                        np.tile(omega * Z, (n, 1)), dt)
        errs.append(abs(cw.cup_volume - exact) / exact)
        assert cw.head_volume == pytest.approx(cw.cup_volume, rel=1e-12)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    np.testing.assert_allclose(orders, 2.0, atol=0.05)
    assert errs[-1] < 1e-3


# --------------------------------------------------------------------------------------
# frames: samplers and the head-fixed round trip
# --------------------------------------------------------------------------------------
def head_field(xyz):
    x, y, z = xyz
    return np.exp(0.7 * x - 0.4 * y) + x * z + 0.5 * y * z


MARGIN = math.radians(15.0)


def round_trip_error(m, samples, margin=MARGIN):
    """Max error of a head field carried onto the cup mesh through Q(t_k)ᵀ and back through
    Q(t_k), over the head cells sitting at least ``margin`` inside the cup rim and away from
    the head mesh's poles, all steps."""
    _, head, hs, cs = samplers(m, samples.rotation)
    x = head.normals()
    f = head_field(x)
    back = hs.to_head(cs.seen(f))
    placed = np.einsum("kij,jab->kiab", samples.rotation, x)
    valid = (placed[:, 1] > math.sin(margin)) & (np.abs(x[2]) < math.cos(margin))[None]
    return float(np.max(np.abs(back - f[None])[valid]) / np.max(np.abs(f)))


def test_head_field_round_trip_is_second_order():
    samples = sample_gait(ProSimGait(), 20, BETA)
    errs = [round_trip_error(m, samples) for m in (32, 64, 128)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    # two bilinear interpolations, each O(Δ²)
    assert np.all(np.abs(orders - 2.0) < 0.25), (errs, orders)
    assert errs[-1] < 1e-3


def test_cup_sampler_rigid_shifts_are_exact():
    """Q = Rot(z, s·Δφ) turns the head mesh by s cells: the cup cell (i, j) sees the head cell
    (i, j − s) (points land on cell centres: bilinear weights 1, 0, 0, 0)."""
    m = 16
    shifts = np.array([0, 1, 5, 17, 31])
    rot = rotation_matrix(Z, shifts * math.pi / m)
    cup, head, hs, cs = samplers(m, rot)
    f = np.random.default_rng(0).normal(size=head.shape)
    seen = cs.seen(f)
    for k, s in enumerate(shifts):
        expected = np.roll(f, s, axis=1)[:, :m]
        np.testing.assert_allclose(seen[k], expected, rtol=0, atol=1e-12)
    # and back: head cell (i, j) at step k sits on cup cell (i, j + s) when that is < m
    g = np.random.default_rng(1).uniform(1, 2, (len(shifts), m, m))
    back = hs.to_head(g)
    for k, s in enumerate(shifts):
        j = np.arange(2 * m)
        jc = (j + s) % (2 * m)
        ok = jc < m
        np.testing.assert_allclose(back[k][:, ok], g[k][:, jc[ok]], rtol=1e-12)
        assert np.all(back[k][:, ~ok] == 0.0)


def test_head_wear_matches_a_direct_per_step_evaluation():
    """Head wear from the sampler against an independent per-step evaluation with
    grid.interpolate and gait.sliding_speed at the head cells' places Q X (ProSim)."""
    m, n = 24, 10
    samples = sample_gait(ProSimGait(), n, BETA)
    cup, head, hs, _ = samplers(m, samples.rotation)
    p, h = contact_fields(cup, samples.load)
    law = WearLaw()
    cw = cycle_wear(law, cup, hs, p, h, samples.omega, samples.dt, head_sampling="fields")
    ref = np.zeros(head.shape)
    x = head.normals()
    for k in range(n):
        xc = np.einsum("ij,jab->iab", samples.rotation[k], x)
        th = np.arccos(np.clip(xc[2], -1, 1))
        ph = np.mod(np.arctan2(xc[1], xc[0]), 2 * math.pi)
        pk = interpolate(cup, p[k], th, ph)
        hk = interpolate(cup, h[k], th, ph)
        vk = sliding_speed(samples.omega[k], xc, R)
        worn = pk > 0
        ref[worn] += law.rate(pk[worn], vk[worn], hk[worn]) * samples.dt
    assert ref.max() > 0
    np.testing.assert_allclose(cw.head_depth, ref, rtol=1e-10, atol=1e-12 * ref.max())
    # the cup side against gait.sliding_speed too
    ref_cup = sum(law.rate(p[k], sliding_speed(samples.omega[k], cup.normals(), R), h[k])
                  * samples.dt for k in range(n))
    np.testing.assert_allclose(cw.cup_depth, ref_cup, rtol=1e-12, atol=1e-12 * ref_cup.max())


def test_head_wear_is_the_cup_pattern_smeared_along_phi():
    """Rotation about the mesh axis z, one head cell per step, a full turn per cycle; p uniform
    in a polar cap of half-angle α around the dome y, h uniform. Each head cell (row i) passes
    every cup cell of its row once, so its wear is Δt Σ_j rate_ij: the cup pattern summed along
    φ, over n (exact). Closed form: rate_i × the time inside the cap, (π − 2 asin(cos α /
    sin θ_i)) / Ω, to within the cap's discretisation (one cell, Δφ/Ω, per row)."""
    m = 32
    n = 2 * m
    period = 1.0
    big_omega = 2 * math.pi / period
    dt = period / n
    rot = rotation_matrix(Z, big_omega * np.arange(n) * dt)
    cup, head, hs, _ = samplers(m, rot)
    alpha = math.radians(40.0)
    in_cap = cup.normals()[1] > math.cos(alpha)
    p = np.where(in_cap, 20e6, 0.0)
    h = np.full(cup.shape, 50e-9)
    law = WearLaw()
    cw = cycle_wear(law, cup, hs, np.broadcast_to(p, (n, m, m)), np.broadcast_to(h, (n, m, m)),
                    np.tile(big_omega * Z, (n, 1)), dt)
    smeared = cw.cup_depth.sum(axis=1) / n
    np.testing.assert_allclose(cw.head_depth, np.repeat(smeared[:, None], 2 * m, axis=1),
                               rtol=1e-12, atol=1e-12 * smeared.max())
    # the cup wears at the rate for the whole cycle inside the cap
    rate_i = law.rate(20e6, big_omega * R * np.sin(cup.theta), 50e-9)
    np.testing.assert_allclose(cw.cup_depth[in_cap], np.broadcast_to(
        rate_i[:, None], cup.shape)[in_cap] * period, rtol=1e-12)
    # closed form for the time spent in the cap
    s = np.sin(cup.theta)
    arc = np.where(s > math.cos(alpha),
                   math.pi - 2 * np.arcsin(np.clip(math.cos(alpha) / s, -1, 1)), 0.0)
    analytic = rate_i * arc / big_omega
    bound = rate_i * cup.dphi / big_omega
    assert np.all(np.abs(smeared - analytic) <= bound * (1 + 1e-9))
    assert np.sum(analytic > 0) >= 10


def test_head_wear_under_rotation_about_the_cup_axis_with_a_symmetric_field():
    """Rotation about the cup axis y, p and h rotationally symmetric about y: every head point
    sees a constant field, so its wear per cycle is the cup's at the same place; the head
    interpolates p and h (O(Δ²)), the cup does not."""
    law = WearLaw()
    errs = []
    for m in (32, 64):
        n = 12
        rot = rotation_matrix(Y, np.linspace(0, 2 * math.pi, n, endpoint=False))
        cup, head, hs, _ = samplers(m, rot)
        c = cup.normals()[1]
        psi = np.arccos(np.clip(c, -1, 1))
        alpha = math.radians(35.0)
        p = 30e6 * np.clip(1 - (psi / alpha) ** 2, 0, None) ** 2  # C¹, zero beyond α
        h = 30e-9 + 60e-9 * (1 - c)  # λ < 3 over the whole loaded cap (no cut-off jump)
        assert np.all(h[p > 0] < 110e-9)
        cw = cycle_wear(law, cup, hs, np.broadcast_to(p, (n, m, m)),
                        np.broadcast_to(h, (n, m, m)), np.tile(1.5 * Y, (n, 1)), 1.0 / n,
                        head_sampling="fields")
        assert np.all(cw.head_depth[:, m:] == 0.0)
        errs.append(np.max(np.abs(cw.head_depth[:, :m] - cw.cup_depth)) / cw.cup_depth.max())
    # measured 2.4e-2, 7.2e-3 (and 1.8e-3 at 128²): largest where p → 0 at the cap's edge;
    # the order is 1.75 from 32² to 64², 1.98 from 64² to 128²
    assert errs[-1] < 1e-2
    assert math.log2(errs[0] / errs[1]) > 1.6, errs


# --------------------------------------------------------------------------------------
# dry Archard, updates, k_w × cycles
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def prosim_small():
    m, n = 20, 16
    samples = sample_gait(ProSimGait(), n, BETA)
    cup, head, hs, cs = samplers(m, samples.rotation)
    p, h = contact_fields(cup, samples.load)
    return samples, cup, head, hs, p, h


def test_dry_archard_is_constant_per_cycle_and_switches_after_running_in(prosim_small):
    samples, cup, head, hs, p, _ = prosim_small
    k = 1.3e-17
    dry = ArchardLaw(k)
    ref = cycle_wear(dry, cup, hs, p, None, samples.omega, samples.dt)
    assert ref.cup_volume > 0 and ref.head_volume > 0
    for done in (1, 25_000, 1_999_999):
        cw = cycle_wear(dry, cup, hs, p, None, samples.omega, samples.dt, cycles_done=done)
        assert np.array_equal(cw.cup_depth, ref.cup_depth)
        assert np.array_equal(cw.head_depth, ref.head_depth)
    # Archard: rate k p |v| with the speed of the head cell, whatever the film
    direct = sum(k * p[j] * sliding_speed(samples.omega[j], cup.normals(), R) * samples.dt
                 for j in range(samples.n_steps))
    np.testing.assert_allclose(ref.cup_depth, direct, rtol=1e-12, atol=1e-12 * direct.max())
    run = ArchardLaw(k, running_in_coefficient=4 * k, running_in_cycles=1000)
    assert run.coefficient_at(0) == 4 * k and run.coefficient_at(999) == 4 * k
    assert run.coefficient_at(1000) == k and run.coefficient_at(5000) == k
    before = cycle_wear(run, cup, hs, p, None, samples.omega, samples.dt, cycles_done=999)
    after = cycle_wear(run, cup, hs, p, None, samples.omega, samples.dt, cycles_done=1000)
    assert np.array_equal(after.cup_depth, ref.cup_depth)
    assert np.array_equal(before.cup_depth, 4 * ref.cup_depth)  # ×4 is exact in binary
    assert np.array_equal(before.head_depth, 4 * ref.head_depth)
    # an update loop: the volume grows by the same amount every update (constant rate)
    w_cup, w_head = np.zeros(cup.shape), np.zeros(head.shape)
    vols = []
    for u in range(6):
        cw = cycle_wear(run, cup, hs, p, None, samples.omega, samples.dt, cycles_done=u * 250)
        w_cup, w_head = apply_update(w_cup, w_head, cw, 250)
        vols.append(volume(cup, w_cup))
    inc = np.diff(np.concatenate([[0.0], vols]))
    np.testing.assert_allclose(inc[:4], 4 * 250 * ref.cup_volume, rtol=1e-12)
    np.testing.assert_allclose(inc[4:], 250 * ref.cup_volume, rtol=1e-12)
    # ∫ k dN over an update straddling the switch
    assert run.coefficient_cycles(900, 300) == pytest.approx(4 * k * 100 + k * 200, rel=1e-15)
    assert run.coefficient_cycles(0, 10) == pytest.approx(40 * k, rel=1e-15)
    assert dry.coefficient_cycles(7, 10) == pytest.approx(10 * k, rel=1e-15)


def test_only_kw_times_cycles_matters(prosim_small):
    samples, cup, head, hs, p, h = prosim_small
    w_cup0 = np.random.default_rng(5).uniform(0, 1e-7, cup.shape)
    w_head0 = np.random.default_rng(6).uniform(0, 1e-7, head.shape)
    for law, doubled in ((WearLaw(2e-17), WearLaw(4e-17)), (ArchardLaw(1e-17), ArchardLaw(2e-17))):
        a = cycle_wear(law, cup, hs, p, h, samples.omega, samples.dt)
        b = cycle_wear(doubled, cup, hs, p, h, samples.omega, samples.dt)
        assert a.cup_volume > 0 and a.head_volume > 0
        ua = apply_update(w_cup0, w_head0, a, 25_000)
        ub = apply_update(w_cup0, w_head0, b, 12_500)
        # scaling by a power of two is exact in binary floating point: identical bits
        assert np.array_equal(ua[0], ub[0]) and np.array_equal(ua[1], ub[1])


def test_apply_update_is_pure_and_linear(prosim_small):
    samples, cup, head, hs, p, h = prosim_small
    cw = cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt)
    w_cup, w_head = np.zeros(cup.shape), np.zeros(head.shape)
    new_cup, new_head = apply_update(w_cup, w_head, cw, 25_000)
    assert np.all(w_cup == 0) and np.all(w_head == 0)
    np.testing.assert_allclose(new_cup, 25_000 * cw.cup_depth, rtol=1e-15)
    np.testing.assert_allclose(new_head, 25_000 * cw.head_depth, rtol=1e-15)
    assert volume(cup, new_cup) == pytest.approx(25_000 * cw.cup_volume, rel=1e-12)
    # two updates of N equal one of 2N
    two = apply_update(*apply_update(w_cup, w_head, cw, 100), cw, 100)
    one = apply_update(w_cup, w_head, cw, 200)
    np.testing.assert_allclose(two[0], one[0], rtol=1e-14)
    with pytest.raises(ValueError, match="w_cup shape"):
        apply_update(np.zeros((3, 3)), w_head, cw, 1)
    with pytest.raises(ValueError, match="n_cycles"):
        apply_update(w_cup, w_head, cw, -1)


def test_head_volume_converges_to_the_cup_volume():
    """Both surfaces wear the same rate over the same contact for the same time: in the
    continuum the head's volume equals the cup's. The head interpolates p and h before the
    convex, cut-off law, so it falls short by O(Δ²) (measured 21 %, 5.6 %, 1.5 % at 32², 64²,
    128² for these fields); the dry law (p alone) much less. The head's wear is spread by the
    rotation: shallower than the cup's."""
    samples = sample_gait(ProSimGait(), 20, BETA)
    gaps, dry_gaps = [], []
    for m in (32, 64):
        cup, head, hs, _ = samplers(m, samples.rotation)
        p, h = contact_fields(cup, samples.load)
        cw = cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt,
                        head_sampling="fields")
        dry = cycle_wear(ArchardLaw(), cup, hs, p, None, samples.omega, samples.dt,
                         head_sampling="fields")
        gaps.append(1 - cw.head_volume / cw.cup_volume)
        dry_gaps.append(abs(1 - dry.head_volume / dry.cup_volume))
        assert cw.head_depth.max() < 0.5 * cw.cup_depth.max()
    assert gaps[0] > 0 and gaps[1] > 0  # a deficit, as measured (h^(−a) is convex)
    assert math.log2(gaps[0] / gaps[1]) > 1.7, gaps
    assert gaps[1] < 0.1
    assert dry_gaps[1] < 2e-3


def test_cycle_wear_rejects_bad_input(prosim_small):
    samples, cup, head, hs, p, h = prosim_small
    law = WearLaw()
    with pytest.raises(ValueError, match="h = None"):
        cycle_wear(law, cup, hs, p, None, samples.omega, samples.dt)
    with pytest.raises(ValueError, match="cycle_wear: p"):
        cycle_wear(law, cup, hs, p[:-1], h[:-1], samples.omega, samples.dt)
    bad = h.copy()
    bad[0, 3, 3] = 0.0
    with pytest.raises(ValueError, match="film h"):
        cycle_wear(law, cup, hs, p, bad, samples.omega, samples.dt)
    with pytest.raises(ValueError, match="omega"):
        cycle_wear(law, cup, hs, p, h, samples.omega[:, :2], samples.dt)
    with pytest.raises(ValueError, match="cup_grid"):
        cycle_wear(law, cup_grid(10, 10, R), hs, p, h, samples.omega, samples.dt)
    with pytest.raises(ValueError, match="rotation"):
        HeadSampler.build(cup, head, 2 * samples.rotation)
    with pytest.raises(ValueError, match="whole sphere"):
        CupSampler.build(cup, cup, samples.rotation)
    with pytest.raises(ValueError, match="head_values shape"):
        CupSampler.build(cup, head, samples.rotation).seen(np.zeros(cup.shape))


def test_unit_helpers():
    assert to_mm3(1e-9) == pytest.approx(1.0)
    assert to_um(1.04e-6) == pytest.approx(1.04)
    # 5e-17 m³ a cycle is 0.05 mm³ per million cycles (the paper's steady rate)
    assert to_mm3_per_mc(5e-17) == pytest.approx(0.05)
    np.testing.assert_allclose(to_mm3(np.array([1e-9, 2e-9])), [1.0, 2.0])


def test_sampler_memory_matches_the_documented_estimate():
    # 56 bytes a head sample (about half the head cells a step), 52 bytes a cup cell a step
    m, n = 32, 10
    samples = sample_gait(ProSimGait(), n, BETA)
    cup, head, hs, cs = samplers(m, samples.rotation)
    assert hs.n_samples == pytest.approx(n * 2 * m * m / 2, rel=0.02)
    assert hs.nbytes == pytest.approx(56 * hs.n_samples, rel=0.01)
    assert cs.nbytes == pytest.approx(52 * n * m * m, rel=0.01)


def test_wear_verification_cases_pass():
    import hipwear.verification as ver

    ver._load_cases()
    import hipwear.verification.wear  # noqa: F401  (registers its cases if not yet loaded)

    cases = [(n, fn) for n, fn in ver.CASES if fn.__module__ == "hipwear.verification.wear"]
    assert len(cases) == 6
    rows = [r for _, fn in cases for r in fn()]
    failed = [r for r in rows if not r.passed]
    assert not failed, failed


def test_rate_sampling_conserves_the_volume_between_cup_and_head():
    """The default head sampling interpolates the cup's wear-rate field itself (the same
    physical field, moved with the head): the head's volume equals the cup's up to the
    interpolation error of an integral, far below the 'fields' method's bias at 32² (21 %)."""
    samples = sample_gait(ProSimGait(), 20, BETA)
    gaps = []
    for m in (32, 64):
        cup, head, hs, _ = samplers(m, samples.rotation)
        p, h = contact_fields(cup, samples.load)
        cw = cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt)
        gaps.append(abs(1 - cw.head_volume / cw.cup_volume))
    # bilinear interpolation of a field integrates it to O(Δ²); measured below 1 % at 32²
    assert gaps[0] < 0.02 and gaps[1] < 0.01, gaps
    with pytest.raises(ValueError, match="head_sampling"):
        cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt, head_sampling="x")


def test_film_statistics_hand_worked():
    # two steps on a 4 × 4 cup mesh; R_a = 40 nm, cut-off λ = 3 (120 nm)
    from hipwear.wear import film_statistics

    cup = cup_grid(4, 4, R)
    area = cup.cell_areas()
    law = WearLaw(roughness=40e-9, lambda_cutoff=3.0)
    p = np.zeros((2, 4, 4))
    h = np.full((2, 4, 4), 400e-9)
    p[0, 0, 0], h[0, 0, 0] = 10e6, 40e-9     # λ = 1, loaded
    p[0, 1, 2], h[0, 1, 2] = 5e6, 200e-9     # λ = 5, loaded
    p[1, 3, 3], h[1, 3, 3] = 1e6, 80e-9      # λ = 2, loaded
    h[1, 2, 2] = 20e-9                        # λ = 0.5, not loaded: counts in the minima only
    st = film_statistics(law, cup, p, h)
    a0, a1, a3 = area[0, 0], area[1, 2], area[3, 3]
    assert st["h_min"] == 20e-9 and st["lambda_min"] == pytest.approx(0.5, rel=1e-15)
    # the steps' minimum films are 40 and 20 nm
    assert st["h_min_mean"] == pytest.approx(30e-9, rel=1e-15)
    assert st["low_lambda_fraction"] == pytest.approx((a0 + a3) / (a0 + a1 + a3), rel=1e-14)
    # λ averaged with the load p dA: 10, 5 and 1 MPa on λ = 1, 5, 2
    w0, w1, w3 = 10e6 * a0, 5e6 * a1, 1e6 * a3
    assert st["lambda_load_mean"] == pytest.approx((1 * w0 + 5 * w1 + 2 * w3)
                                                   / (w0 + w1 + w3), rel=1e-14)
    # nothing loaded: no loaded λ below the cut-off, the mean over the whole surface
    st0 = film_statistics(law, cup, np.zeros_like(p), h)
    assert st0["low_lambda_fraction"] == 0.0
    lam = h / 40e-9
    assert st0["lambda_load_mean"] == pytest.approx(
        float(np.sum(lam * area) / (2 * area.sum())), rel=1e-14)
    with pytest.raises(ValueError, match="film_statistics"):
        film_statistics(law, cup, p[:, :3], h[:, :3])
