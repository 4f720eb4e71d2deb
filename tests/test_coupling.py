"""The links between the models, each against an independent reference: the film's
elastic deformation (Eq. 17) and the dry contact through the step solver against Hertz and
Johnson, the transient term of the Reynolds equation (Eq. 13) against the rigid squeeze film,
the worn surfaces in the film (Eq. 16), and the dry Archard rate against k · W · sliding
distance (Eq. 5, dry)."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from hipwear.config import scenario_from_dict
from hipwear.model import build_model
from hipwear.simulation import Simulation

TINY = {"n_theta": 16, "n_phi": 16, "steps_per_cycle": 8, "cycles_per_update": 250_000,
        "total_cycles": 500_000}


def test_the_step_solver_s_dry_contact_is_hertz_on_a_ball_on_a_plane():
    # the whole step solver (its elastic operator, load balance and contact conditions) on a
    # contact where Hertz is exact; a compliance 20 % off would move p₀ by 11 %, a by 6 %
    from hipwear.verification.lubrication import dry_ball_on_plane

    a, p_max, a_h, p0_h = dry_ball_on_plane(64)
    # p₀: second order, 0.08 % measured at 64² (0.14 % at 48²); a: the loaded cells' edge,
    # 0.5 % measured (16 cells per radius)
    assert p_max == pytest.approx(p0_h, rel=5e-3)
    assert a == pytest.approx(a_h, rel=0.02)


def test_the_film_deforms_as_johnson_s_hertz_solution():
    # the deformation the step solver puts into the film (Eq. 16–17), built from a scenario
    # with half-space surfaces, under a Hertz pressure on the cup mesh near the contact
    # centre, against Johnson's closed form (Eq. 3.41) with E* = E′/2. The operator maps the
    # mesh flat at the equator (Δs = R Δθ, R Δφ): the patch is drawn in that map.
    from hipwear.elasticity import composite_modulus
    from hipwear.reference import hertz_surface_displacement

    sc = scenario_from_dict({"materials": {"elastic_model": "half_space"},
                             "numerics": {**TINY, "n_theta": 96, "n_phi": 96}})
    model = build_model(sc)
    g = model.grid
    th, ph = g.mesh()
    i0, j0 = g.n_theta // 2, g.n_phi // 2
    x = g.radius * (th - th[i0, j0])
    y = g.radius * (ph - ph[i0, j0])
    r = np.hypot(x, y)
    a, p0 = 6e-3, 40e6
    p = p0 * np.sqrt(np.clip(1.0 - (r / a) ** 2, 0.0, None))
    m = sc.materials
    e_star = composite_modulus(m.head.youngs_modulus, m.head.poisson_ratio,
                               m.cup.youngs_modulus, m.cup.poisson_ratio) / 2.0
    u = hertz_surface_displacement(r, a, p0, e_star)
    d = model.solver.deform(p)
    near = r < 2 * a
    # a/Δs ≈ 10 cells per radius: the DC-FFT of the cell-wise constant Hertz pressure is
    # 0.68 % / 0.25 % of u(0) off at 8 / 16 cells (elastic/hertz-flat); 1 % here
    assert np.max(np.abs(d[near] - u[near])) / u[i0, j0] < 0.01
    # and the kernel the Jacobian uses is the one the deformation applies
    unit = np.zeros(g.shape)
    unit[i0, j0] = 1.0
    assert model.solver.deform(unit)[i0, j0] == pytest.approx(model.solver.k_self, rel=1e-12)


@pytest.mark.parametrize("n", [32, 64])
def test_the_transient_term_at_a_finite_step_is_the_squeeze_film(n):
    # Eq. 13's ∂h/∂t by backward Euler, (h − h_old)/Δt, in both the compiled residual and
    # its plain definition, against the closed-form rigid squeeze film (the head approaching
    # along the cup axis at ė): the pressure that zeroes the residual is the closed form's,
    # to the squeeze case's second-order bounds (1.5/n² on p, 2/n² on the load)
    from hipwear.grid import cup_grid
    from hipwear.lubrication import reynolds
    from hipwear.verification.lubrication import squeeze_film_load, squeeze_film_pressure

    radius, c, eta, e_dot, dt = 0.018, 25e-6, 1e-3, 1e-6, 1e-3
    e = 0.5 * c
    g = cup_grid(n, n, radius)
    geom = reynolds.face_geometry(g)
    cos_psi = geom.normals[1]
    h = c - e * cos_psi
    h_old = h + e_dot * cos_psi * dt  # h = c − e cos ψ with e growing at ė
    eps = h**3 / eta
    ut, up = reynolds.velocity_fluxes(g, np.zeros(3))
    a_mat, _ = reynolds.jacobians(geom, np.zeros(g.shape), h, eps, 3 * h**2 / eta, ut, up, dt)
    p_ref = squeeze_film_pressure(cos_psi, radius, c, e, e_dot, eta)
    w_ref = squeeze_film_load(radius, c, e, e_dot, eta)
    for residual in (reynolds.residual, reynolds.residual_plain):
        r0 = residual(geom, np.zeros(g.shape), h, eps, ut, up, h_old, dt)  # linear in p
        p = spla.spsolve(a_mat.tocsc(), -r0.ravel()).reshape(g.shape)
        assert np.abs(p - p_ref).max() / np.abs(p_ref).max() < 1.5 / n**2
        w = float(np.sum(p * geom.area * cos_psi))
        assert w == pytest.approx(w_ref, rel=2.0 / n**2)


def test_the_worn_surfaces_enter_the_film():
    # Eq. 16: the static film of every step is c + f_cup + w_cup + w_head(Q(t)ᵀ n). Uniform
    # wear of either surface deepens it by the same everywhere, at every step (the head's
    # sampling weights sum to one); a cup wear map adds itself cell for cell
    sim = Simulation(build_model(scenario_from_dict({"numerics": TINY})))
    st = sim.initial_state()
    base = sim.h_static(st)
    assert base.shape == (sim.model.samples.n_steps, *sim.model.grid.shape)
    np.testing.assert_allclose(base, np.broadcast_to(sim.model.h_static(), base.shape),
                               rtol=0, atol=1e-21)
    worn = dataclasses.replace(st, w_cup=np.full(st.w_cup.shape, 3e-9),
                               w_head=np.full(st.w_head.shape, 2e-9))
    np.testing.assert_allclose(sim.h_static(worn) - base, 5e-9, rtol=1e-9, atol=0)
    rng = np.random.default_rng(1)
    w_cup = 1e-8 * rng.random(st.w_cup.shape)
    np.testing.assert_allclose(sim.h_static(dataclasses.replace(st, w_cup=w_cup)) - base,
                               np.broadcast_to(w_cup, base.shape), rtol=1e-9, atol=1e-22)


def test_the_dry_archard_rate_is_k_times_load_times_sliding_distance():
    # Archard (dry mode, k p |v|): the cycle's wear volume is k ∫∫ p |v| dA dt. With the
    # pressure concentrated about the load direction n_W and ∫ p dA ≈ |W|, it is
    # k Σ_k |W_k| |ω_k × R n_W,k| Δt to second order in the contact's angular size (a/R ≈
    # 0.2): measured 1.37 % / 1.38 % above it on 24² / 32² (the mesh does not move it)
    sc = scenario_from_dict({"wear": {"mode": "dry"},
                             "numerics": {**TINY, "n_theta": 24, "n_phi": 24}})
    model = build_model(sc)
    s = model.samples
    load = np.asarray(s.load)
    size = np.linalg.norm(load, axis=1)
    along = load / size[:, None]
    speed = np.linalg.norm(np.cross(np.asarray(s.omega), sc.bearing.head_radius * along), axis=1)
    estimate = sc.wear.dry_wear_coefficient * float(np.sum(size * speed * s.dt))
    rec = Simulation(model).run().records[0]
    assert rec["cup_rate"] == pytest.approx(estimate, rel=0.03)
    assert rec["head_rate"] == pytest.approx(estimate, rel=0.03)
