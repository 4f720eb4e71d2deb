"""Verification cases of the wear model (DESIGN §3.8, §5 item 7: frames and wear volumes).

Every case is cheap (the whole module runs in about a second): the law against hand-worked
values, uniform fields against analytic volumes, the head-fixed round trip through a ProSim
cycle (second order in the grid spacing), the head's wear under a rotation against the closed
form of the time spent in a loaded cap, the dry Archard mode and the k_w × cycles invariance.
"""

from __future__ import annotations

import math

import numpy as np

from hipwear.gait import ProSimGait, sample_gait
from hipwear.grid import cup_grid, head_grid, rotation_matrix
from hipwear.verification import Row, register
from hipwear.wear import (
    ArchardLaw,
    CupSampler,
    HeadSampler,
    WearLaw,
    apply_update,
    cycle_wear,
    volume,
    wear_depth,
)

R = 18e-3
BETA = math.radians(45.0)
_Z = np.array([0.0, 0.0, 1.0])


def _samplers(m: int, rotations: np.ndarray):
    cup = cup_grid(m, m, R)
    head = head_grid(m, m, R)
    return cup, head, HeadSampler.build(cup, head, rotations)


@register("wear: law (Eq. 4–5)")
def case_law() -> list[Row]:
    """k_w p |v| λ^(−a) at p = 10 MPa, |v| = 0.02 m/s (k_w p |v| = 4e-12 m/s) against values
    worked with 40-digit decimal arithmetic; zero at and above the cut-off λ = 3."""
    case = "wear: law (Eq. 4–5)"
    law = WearLaw()
    rows = []
    for lam, ref in ((0.5, 1.889588258287248639e-11), (1.0, 4e-12),
                     (2.999, 3.416903455747621619e-13)):
        # the power is evaluated to a few ulp
        rows.append(Row.compare(case, f"rate at λ = {lam} (m/s)", ref,
                                law.rate(10e6, 0.02, lam * law.roughness), 1e-14))
    for h in (120e-9, 200e-9):
        rows.append(Row.check(case, f"rate at λ = {h / 40e-9:g} (h = {h * 1e9:g} nm), m/s",
                              abs(float(law.rate(10e6, 0.02, h))), 0.0))
    return rows


@register("wear: uniform field volumes (Eq. 11–12)")
def case_uniform_volume() -> list[Row]:
    """Uniform p, h, |v| for n steps: V = rate Δt n 2πR² on the cup mesh and, at Q = I, on the
    head cells inside the cup (round-off only). With ω = Ω ẑ (|v| = ΩR sinθ) the cell sums are
    a midpoint rule of V = k p Ω R³ (π²/2) λ^(−a) Δt n: second order."""
    case = "wear: uniform field volumes (Eq. 11–12)"
    law = WearLaw()
    p0, h0, v0, dt, n = 8e6, 30e-9, 0.015, 0.01, 4
    rows = []
    m = 32
    cup, head, hs = _samplers(m, np.broadcast_to(np.eye(3), (n, 3, 3)).copy())
    exact = float(law.rate(p0, v0, h0)) * dt * n * 2 * math.pi * R**2
    depth = sum(wear_depth(law, np.full(cup.shape, p0), v0, np.full(cup.shape, h0), dt)
                for _ in range(n))
    rows.append(Row.compare(case, "cup volume, uniform |v| (m³)", exact, volume(cup, depth),
                            1e-12))
    ph = hs.to_head(np.full((n, *cup.shape), p0))
    hh = hs.to_head(np.full((n, *cup.shape), h0))
    vol = 0.0
    for k in range(n):
        inside = ph[k] > 0
        vol += float(np.sum(wear_depth(law, ph[k][inside], v0, hh[k][inside], dt)
                            * head.cell_areas()[inside]))
    rows.append(Row.compare(case, "head volume at Q = I, uniform |v| (m³)", exact, vol, 1e-12))
    omega = 1.3
    exact_z = (law.coefficient * p0 * omega * R**3 * math.pi**2 / 2
               * (h0 / law.roughness) ** -law.exponent * dt * n)
    errs = []
    for m in (16, 32, 64):
        cup, head, hs = _samplers(m, np.broadcast_to(np.eye(3), (n, 3, 3)).copy())
        cw = cycle_wear(law, cup, hs, np.full((n, m, m), p0), np.full((n, m, m), h0),
                        np.tile(omega * _Z, (n, 1)), dt)
        errs.append(abs(cw.cup_volume - exact_z) / exact_z)
        vol_z = cw.cup_volume
        if m == 64:
            rows.append(Row.compare(case, "ω = Ω ẑ: head volume = cup volume at Q = I",
                                    cw.cup_volume, cw.head_volume, 1e-12))
    # midpoint rule: error ≈ Δθ²/12-ish relative, 2e-4 at 64²
    rows.append(Row.compare(case, "ω = Ω ẑ: cup volume at 64² (m³)", exact_z, vol_z, 1e-3))
    rows.append(Row.compare(case, "ω = Ω ẑ: observed order 32² → 64²", 2.0,
                            math.log2(errs[1] / errs[2]), 0.05))
    return rows


def _head_field(xyz: np.ndarray) -> np.ndarray:
    x, y, z = xyz
    return np.exp(0.7 * x - 0.4 * y) + x * z + 0.5 * y * z


@register("wear: head-fixed field round trip (ProSim)")
def case_round_trip() -> list[Row]:
    """A smooth head field carried to the cup mesh through Q(t_k)ᵀ and back through Q(t_k) at
    20 steps of the ProSim cycle returns to itself; error (max over the head cells 15° or more
    inside the rim and away from the head mesh's poles, relative to max|f|) falls at second
    order (two bilinear interpolations)."""
    case = "wear: head-fixed field round trip (ProSim)"
    samples = sample_gait(ProSimGait(), 20, BETA)
    margin = math.radians(15.0)
    errs = []
    sizes = (32, 64, 128)
    for m in sizes:
        cup, head, hs = _samplers(m, samples.rotation)
        cs = CupSampler.build(cup, head, samples.rotation)
        x = head.normals()
        f = _head_field(x)
        back = hs.to_head(cs.seen(f))
        placed = np.einsum("kij,jab->kiab", samples.rotation, x)
        valid = (placed[:, 1] > math.sin(margin)) & (np.abs(x[2]) < math.cos(margin))[None]
        errs.append(float(np.max(np.abs(back - f[None])[valid]) / np.max(np.abs(f))))
    rows = [Row.check(case, f"max round-trip error at {sizes[-1]}² (rel.)", errs[-1], 1e-3)]
    for a, b, ea, eb in zip(sizes[:-1], sizes[1:], errs[:-1], errs[1:], strict=True):
        rows.append(Row.compare(case, f"observed order {a}² → {b}²", 2.0, math.log2(ea / eb),
                                0.125))
    return rows


@register("wear: head wear smeared along φ (time in a cap)")
def case_time_in_cap() -> list[Row]:
    """Rotation about the mesh axis z, one head cell per step, a full turn per cycle; p uniform
    in a cap of half-angle 40° around the dome y: head wear = Δt Σ_j (cup rate) along its row
    (exact), and against the closed form rate × (π − 2 asin(cos α / sin θ))/Ω, to within the
    cap's discretisation of one cell (Δφ/Ω) per row."""
    case = "wear: head wear smeared along φ (time in a cap)"
    m = 32
    n = 2 * m
    big_omega = 2 * math.pi
    dt = 1.0 / n
    cup, head, hs = _samplers(m, rotation_matrix(_Z, big_omega * np.arange(n) * dt))
    alpha = math.radians(40.0)
    in_cap = cup.normals()[1] > math.cos(alpha)
    p = np.broadcast_to(np.where(in_cap, 20e6, 0.0), (n, m, m))
    h = np.full((n, m, m), 50e-9)
    law = WearLaw()
    cw = cycle_wear(law, cup, hs, p, h, np.tile(big_omega * _Z, (n, 1)), dt)
    smeared = cw.cup_depth.sum(axis=1) / n
    rows = [Row.compare(case, "max |head − cup pattern summed along φ / n| / max", 0.0,
                        float(np.max(np.abs(cw.head_depth - smeared[:, None]))), 1e-12,
                        scale=float(smeared.max()))]
    rate_i = law.rate(20e6, big_omega * R * np.sin(cup.theta), 50e-9)
    s = np.sin(cup.theta)
    arc = np.where(s > math.cos(alpha),
                   math.pi - 2 * np.arcsin(np.clip(math.cos(alpha) / s, -1, 1)), 0.0)
    analytic = rate_i * arc / big_omega
    bound = rate_i * cup.dphi / big_omega
    rows.append(Row.check(case, "max over rows |head − closed form| / (rate Δφ/Ω)",
                          float(np.max(np.abs(smeared - analytic) / bound)), 1.0))
    # the head carries the same rate over the same area and time: equal volumes (exact here,
    # the rotated cells land on cell centres)
    rows.append(Row.compare(case, "head volume / cup volume", 1.0,
                            cw.head_volume / cw.cup_volume, 1e-12))
    return rows


def _contact_fields(cup, load):
    """Hertz-like p (radius 20°) about each step's load direction, a film crossing λ = 3 at
    about 18° from the centre; (n, nθ, nφ)."""
    d = load / np.linalg.norm(load, axis=1, keepdims=True)
    c = np.einsum("ki,iab->kab", d, cup.normals())
    psi = np.arccos(np.clip(c, -1.0, 1.0))
    p = 36e6 * np.sqrt(np.clip(1.0 - (psi / 0.35) ** 2, 0.0, None))
    return p, 20e-9 + 2e-6 * (1.0 - c)


@register("wear: head volume = cup volume (ProSim)")
def case_volume_balance() -> list[Row]:
    """Both surfaces wear the same rate over the same contact for the same time, so in the
    continuum the head's volume equals the cup's. With the paper's head sampling (p and h
    interpolated before the convex, cut-off law) the deficit falls at second order; with the
    default (the wear-rate field interpolated) it is the small error of an integral."""
    case = "wear: head volume = cup volume (ProSim)"
    samples = sample_gait(ProSimGait(), 20, BETA)
    gaps = {}
    for m in (32, 64, 128):
        cup, head, hs = _samplers(m, samples.rotation)
        p, h = _contact_fields(cup, samples.load)
        cw = cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt,
                        head_sampling="fields")
        gaps[m] = abs(cw.head_volume / cw.cup_volume - 1.0)
        if m == 32:
            cr = cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt)
            # rate sampling: measured 0.3 % at 32²
            rows_rate = [Row.compare(case, "rate sampling at 32²: head / cup volume", 1.0,
                                     cr.head_volume / cr.cup_volume, 0.02)]
        if m == 64:
            dry = cycle_wear(ArchardLaw(), cup, hs, p, None, samples.omega, samples.dt,
                             head_sampling="fields")
            # p alone is smooth but for the √ edge: much smaller deficit
            rows = rows_rate + [Row.compare(case, "dry Archard at 64²: head / cup volume", 1.0,
                                            dry.head_volume / dry.cup_volume, 2e-3)]
    # measured deficits 0.21, 0.056, 0.015 (orders 1.9): 0.05 bounds the 128² value
    rows.append(Row.compare(case, "field sampling at 128²: head / cup volume", 1.0,
                            1.0 - gaps[128], 0.05))
    rows.append(Row.compare(case, "field sampling: observed order of the deficit 64² → 128²", 2.0,
                            math.log2(gaps[64] / gaps[128]), 0.25))
    return rows


@register("wear: dry Archard and k_w × cycles")
def case_archard_and_scaling() -> list[Row]:
    """Dry Archard: the same wear every cycle for fixed fields, ×4 before the end of running-in
    (coefficient 4k for 1000 cycles); doubling k_w and halving the cycles per update gives the
    same surfaces bit for bit (lubricated and dry)."""
    case = "wear: dry Archard and k_w × cycles"
    m, n = 24, 16
    samples = sample_gait(ProSimGait(), n, BETA)
    cup, head, hs = _samplers(m, samples.rotation)
    p, h = _contact_fields(cup, samples.load)
    k = 1.3e-17
    run = ArchardLaw(k, running_in_coefficient=4 * k, running_in_cycles=1000)
    w = {done: cycle_wear(run, cup, hs, p, None, samples.omega, samples.dt, cycles_done=done)
         for done in (0, 999, 1000, 25_000, 1_999_999)}
    steady = w[1000].cup_volume
    rows = [
        Row.compare(case, "dry: cup volume per cycle at 25 000 / at 1000 cycles", 1.0,
                    w[25_000].cup_volume / steady, 0.0),
        Row.compare(case, "dry: cup volume per cycle at 1 999 999 / at 1000 cycles", 1.0,
                    w[1_999_999].cup_volume / steady, 0.0),
        Row.compare(case, "dry: running-in (999 cycles done) / steady", 4.0,
                    w[999].cup_volume / steady, 1e-15),
        Row.compare(case, "dry: head volume running-in / steady", 4.0,
                    w[0].head_volume / w[1000].head_volume, 1e-15),
    ]
    w_cup0, w_head0 = np.full(cup.shape, 1e-7), np.full(head.shape, 2e-7)
    for name, a_law, b_law, hh in (("lubricated", WearLaw(2e-17), WearLaw(4e-17), h),
                                   ("dry", ArchardLaw(1e-17), ArchardLaw(2e-17), None)):
        a = cycle_wear(a_law, cup, hs, p, hh, samples.omega, samples.dt)
        b = cycle_wear(b_law, cup, hs, p, hh, samples.omega, samples.dt)
        ua = apply_update(w_cup0, w_head0, a, 25_000)
        ub = apply_update(w_cup0, w_head0, b, 12_500)
        diff = max(float(np.max(np.abs(ua[0] - ub[0]))), float(np.max(np.abs(ua[1] - ub[1]))))
        rows.append(Row.check(case, f"{name}: max |w(k, N) − w(2k, N/2)| (m), exact", diff, 0.0))
        rows.append(Row.compare(case, f"{name}: cup volume per cycle, 2k / k", 2.0,
                                b.cup_volume / a.cup_volume, 0.0))
    return rows
