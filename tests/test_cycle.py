"""The transient cycle's periodicity test (DESIGN §3.7): a cycle that passes it is periodic."""

import math

import numpy as np
import pytest

from hipwear.config import scenario_from_dict
from hipwear.lubrication.cycle import (
    CycleSettings,
    run_cycle,
    run_periodic_cycle,
    run_segment,
    run_segmented_cycle,
    segment_bounds,
    state_change,
)
from hipwear.lubrication.ehl import ConvergenceError
from hipwear.model import build_model
from hipwear.wear import WearLaw, wear_depth

SMALL = {"name": "small-cycle",
         "numerics": {"n_theta": 24, "n_phi": 24, "steps_per_cycle": 16}}
TOL = 1e-3


@pytest.fixture(scope="module")
def periodic():
    model = build_model(scenario_from_dict(SMALL))
    s = model.samples
    cyc = run_periodic_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(), model.cold,
                             settings=CycleSettings(periodicity_tolerance=TOL))
    return model, cyc


@pytest.fixture(scope="module")
def whole(periodic):
    """The same periodic cycle from whole re-runs (no joining)."""
    model, _ = periodic
    s = model.samples
    model.solver.reset()
    return run_periodic_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(),
                              model.cold,
                              settings=CycleSettings(periodicity_tolerance=TOL, join=False))


def _law(model):
    w = model.scenario.wear
    return WearLaw(w.wear_coefficient, w.exponent, w.roughness, w.lambda_cutoff)


def _cycle_wear(model, cyc):
    """Cup wear volume of one cycle (Eq. 6, 9, 11), lubricated law of the scenario."""
    law = _law(model)
    s = model.samples
    depth = sum(wear_depth(law, cyc.p[k], model.solver.speed(s.omega[k]), cyc.h[k], s.dt)
                for k in range(cyc.n_steps))
    return float(np.sum(depth * model.grid.cell_areas()))


def _worn_after_unworn(model, cyc, deepest):
    """Surfaces worn by the cycle's wear pattern scaled to ``deepest`` (m), a re-run of the
    cycle on the unworn ones, and the preconditioners it stored (what a wear update meets)."""
    s = model.samples
    solver = model.solver
    depth = sum(wear_depth(_law(model), cyc.p[k], solver.speed(s.omega[k]), cyc.h[k], s.dt)
                for k in range(cyc.n_steps))
    worn = model.h_static() + depth * (deepest / depth.max())
    solver.reset()
    unworn = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 1e-9, model.cold, cyc)
    return worn, unworn, dict(solver._slots)


def test_cold_cycle_is_not_periodic_after_one_cycle():
    model = build_model(scenario_from_dict(SMALL))
    s = model.samples
    with pytest.raises(ConvergenceError, match="did not become periodic in 1 cycles"):
        run_periodic_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(), model.cold,
                           settings=CycleSettings(periodicity_tolerance=TOL, max_cycles=1))


def test_state_change_is_end_film_against_start_film(whole):
    cyc = whole
    assert cyc.joined_at is None
    expected = np.max(np.abs(cyc.h[-1] - cyc.h_start) / cyc.h_start)
    assert state_change(cyc) == pytest.approx(expected, rel=1e-15)
    assert cyc.periodicity_change == state_change(cyc) <= TOL
    assert cyc.cycles >= 2  # the start-up (steady state) is not the periodic state


def test_a_joined_rerun_equals_whole_reruns_within_the_tolerance(periodic, whole):
    """A re-run that joins the cycle before it after a few steps (CycleSettings.join) gives
    the periodic cycle of whole re-runs: every step's film and the cycle's wear agree within
    the periodicity tolerance, for fewer steps solved."""
    model, joined = periodic
    assert joined.joined_at is not None and joined.joined_at < joined.n_steps - 1
    assert joined.steps_solved < whole.steps_solved
    assert joined.periodicity_change <= TOL
    contact = whole.p > 0
    dh = np.abs(joined.h - whole.h)[contact] / whole.h[contact]
    assert dh.max() <= TOL
    w0, w1 = _cycle_wear(model, whole), _cycle_wear(model, joined)
    assert abs(w1 - w0) / w0 <= TOL


def test_rerunning_a_periodic_cycle_changes_films_and_wear_by_less_than_the_tolerance(periodic):
    """The criterion bounds the periodicity error: re-run the cycle from its own end state and
    compare every step's film, the minimum films and the cycle's wear."""
    model, cyc = periodic
    s = model.samples
    again = run_cycle(model.solver, s.load, s.omega, s.dt, model.h_static(), model.cold,
                      previous=cyc)
    contact = cyc.p > 0
    dh = np.abs(again.h - cyc.h)[contact] / cyc.h[contact]
    assert dh.max() <= TOL
    assert np.max(np.abs(again.h_min - cyc.h_min) / cyc.h_min) <= TOL
    w0, w1 = _cycle_wear(model, cyc), _cycle_wear(model, again)
    assert w0 > 0 and abs(w1 - w0) / w0 <= TOL


def test_step_preconditioners_change_cost_not_solution(periodic):
    """One stored factorisation per instant (SolverSettings.step_preconditioners): a re-run of
    the cycle needs no new factorisation and fewer Krylov products per step than chaining the
    last factorisation through the cycle (which may or may not need a refresh), and gives the
    same films to the solver's tolerance: two solutions that each meet it differ by its
    conditioned image (≈ 2e-5 relative in the film at 24², measured), bounded here at 1e-4,
    ten times below the periodicity tolerance. Checked on the global solve alone (no local
    Newton steps, which factorise on their own cells)."""
    import dataclasses

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    kept = solver.settings
    original = dataclasses.replace(kept, local_threshold=0.0)
    out = {}
    try:
        for on in (False, True):
            solver.settings = dataclasses.replace(original, step_preconditioners=on)
            solver.reset()
            # a first re-run 1 nm away fills the slots (or leaves the chained preconditioner
            # where the cycle ends); the second, 1 nm further, is measured
            first = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 1e-9,
                              model.cold, cyc)
            f0 = solver.factorizations
            again = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 2e-9,
                              model.cold, first)
            out[on] = (again, solver.factorizations - f0)
    finally:
        solver.settings = kept
    (chained, n_chained), (slots, n_slots) = out[False], out[True]
    assert n_slots == 0 <= n_chained
    assert slots.matvecs.sum() < chained.matvecs.sum()
    np.testing.assert_allclose(slots.h, chained.h, rtol=1e-4)
    np.testing.assert_allclose(slots.h_min, chained.h_min, rtol=1e-4)


def test_the_predictor_changes_cost_not_solution(periodic):
    """Warm starts with the correction of the step before (CycleSettings.predictor): on
    surfaces shifted by 1 nm the shift is an eccentricity change that the predictor carries
    from step to step, so the re-run needs fewer Newton iterations than starting every step
    from the previous cycle as it is; both meet the solver's tolerance, so their films agree
    to its conditioned image (bounded at 1e-4 as above)."""
    model, cyc = periodic
    s = model.samples
    solver = model.solver
    out = {}
    for on in (False, True):
        solver.reset()
        first = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 1e-9, model.cold,
                          cyc, CycleSettings(predictor=on))
        again = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 2e-9, model.cold,
                          first, CycleSettings(predictor=on))
        out[on] = again
    plain, predicted = out[False], out[True]
    assert predicted.iterations[0] == plain.iterations[0]  # step 0 has no step before it
    assert predicted.iterations.sum() < plain.iterations.sum()
    np.testing.assert_allclose(predicted.h, plain.h, rtol=1e-4)
    np.testing.assert_allclose(predicted.h_min, plain.h_min, rtol=1e-4)


def test_local_newton_steps_change_cost_not_solution(periodic):
    """SolverSettings.local_threshold (numerics.local_newton): after a step's first Newton
    iteration the Newton system is solved on the cells whose residual is not negligible, with
    a preconditioner factorised there. On surfaces worn by a cycle's wear pattern scaled to
    50 nm, under the unworn cycle's stored preconditioners (what a wear update meets), local
    steps are taken, every step meets the same tolerances (run_cycle raises otherwise), and
    the films agree with the global solve's to the solver's conditioned image (1.2e-4
    measured, at two cells of 24 and 74 nm next to the boundary film, with the local matrix's
    incomplete LU (the default) and with its exact LU alike, and with the strongly coupled
    cells in every local set, ``local_coupling``; bounded at 2e-4, five times below the
    periodicity tolerance). No local step stalls on this mesh, so the stall
    rule (``local_stall_mode``, ``local_stalls``; NOTES.md) does not show here: the cycle is
    bit for bit the same under both modes (checked in session 21). Cells over
    ``local_max_fraction`` of the mesh send the
    step back to the global solve: then the cycle is the global one bit for bit. (Fewer
    Krylov products show on finer meshes, where the residual sits on a small part of the
    mesh: benchmarks, NOTES.md session 19; here the contact is a third of the mesh.)"""
    import dataclasses

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = solver.settings
    worn, unworn, made_unworn = _worn_after_unworn(model, cyc, 50e-9)
    out = {}
    try:
        for name, kw in (("global", dict(local_threshold=0.0)),
                         ("local", dict(local_threshold=0.01)),
                         ("local, exact LU", dict(local_threshold=0.01,
                                                  local_factorization="lu")),
                         ("local, coupled cells too", dict(local_threshold=0.01,
                                                           local_coupling=1e-3)),
                         ("too many cells", dict(local_threshold=0.01,
                                                 local_max_fraction=1e-9))):
            solver.settings = dataclasses.replace(original, **kw)
            solver.restore({})
            solver._slots.update(made_unworn)
            l0 = solver.local_factorizations
            out[name] = (run_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, unworn),
                         solver.local_factorizations - l0)
    finally:
        solver.settings = original
        solver.reset()
    (plain, n_plain), (local, n_local), (fallback, n_fallback) = (
        out["global"], out["local"], out["too many cells"])
    local_lu, n_local_lu = out["local, exact LU"]
    coupled, n_coupled = out["local, coupled cells too"]
    assert n_plain == 0 == n_fallback < n_local
    assert n_local_lu > 0 and n_coupled > 0
    assert not np.array_equal(coupled.matvecs, local.matvecs)  # other cells, other steps
    for cyc_ in (local, local_lu, coupled):
        np.testing.assert_allclose(cyc_.h, plain.h, rtol=2e-4)
        np.testing.assert_allclose(cyc_.h_min, plain.h_min, rtol=2e-4)
    assert np.array_equal(fallback.h, plain.h) and np.array_equal(fallback.p, plain.p)
    assert np.array_equal(fallback.matvecs, plain.matvecs)


@pytest.mark.parametrize("failure", ["zero pivot", "gmres"])
def test_a_failed_incomplete_lu_falls_back_to_the_exact_one(periodic, monkeypatch, failure):
    """SolverSettings.local_factorization = "ilu0": where the incomplete LU of a local step's
    matrix meets a zero pivot, or GMRES fails with it (here: made to, by a preconditioner that
    returns 0), the local step is solved with the exact LU instead, so the cycle is the one
    of ``local_factorization = "lu"`` bit for bit (the same local solutions); a GMRES failure
    costs a second factorisation per local step."""
    import dataclasses

    from hipwear.lubrication import ehl

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = solver.settings
    worn, unworn, made_unworn = _worn_after_unworn(model, cyc, 50e-9)

    def run(**kw):
        solver.settings = dataclasses.replace(original, local_threshold=0.01, **kw)
        solver.restore({})
        solver._slots.update(made_unworn)
        l0 = solver.local_factorizations
        return (run_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, unworn),
                solver.local_factorizations - l0)

    try:
        exact, n_exact = run(local_factorization="lu")
        real_ilu0 = ehl.kernels.ilu0
        if failure == "zero pivot":
            monkeypatch.setattr(ehl.kernels, "ilu0",
                                lambda *a: (*real_ilu0(*a)[:2], False))
        else:
            monkeypatch.setattr(ehl._ILU0, "solve", lambda self, b, trans="T": 0.0 * b)
        failed, n_failed = run(local_factorization="ilu0")
    finally:
        solver.settings = original
        solver.reset()
    assert n_exact > 0
    assert n_failed == (n_exact if failure == "zero pivot" else 2 * n_exact)
    for field in ("p", "h", "e", "iterations"):
        np.testing.assert_array_equal(getattr(failed, field), getattr(exact, field))


@pytest.mark.parametrize("mode, stalls, tail", [("rest", 1, 0), ("rest", 3, 0), ("next", 1, 0),
                                                ("rest", 1, 2), ("next", 1, 2)])
def test_a_stalled_local_step_sends_the_rest_or_the_next_iteration_global(periodic, mode,
                                                                         stalls, tail):
    """SolverSettings.local_stall_mode: local steps made to stall (their correction replaced
    by zero, so the residual cannot halve) are followed by global iterations; with "rest"
    no local step comes after the ``local_stalls``-th stall (the default 1, and the option
    3), with "next" local steps resume after each global iteration. Stalls of a residual
    within ``local_tail`` × the tolerance (here every one: the bound is made huge) do not
    count, up to ``local_tail_stalls`` (``tail``) of them: that many more local steps come
    first. Either way the step meets the tolerances, and its film agrees with a step solved
    globally to the tolerance's image (bound 2e-4 as above)."""
    import dataclasses

    from hipwear.lubrication.ehl import EHLSolver, StepInput

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = solver.settings
    k = 5
    inp = StepInput(load=s.load[k], omega=s.omega[k], h_static=model.h_static() + 2e-9,
                    h_old=cyc.h[k - 1], dt=s.dt)
    calls = []
    real_local, real_global = EHLSolver._local_solve, EHLSolver._global_solve

    def zero_local(self, cells, *a, **kw):
        calls.append("L")
        x, its, mv = real_local(self, cells, *a, **kw)
        return (None if x is None else np.zeros_like(x)), its, mv

    def counted_global(self, *a, **kw):
        calls.append("G")
        return real_global(self, *a, **kw)

    try:
        solver.settings = dataclasses.replace(original, local_threshold=0.0)
        solver.reset()
        plain = solver.solve(inp, cyc.p[k], cyc.e[k])
        solver.settings = dataclasses.replace(original, local_threshold=0.01,
                                              local_max_fraction=1.0, local_stall_mode=mode,
                                              local_stalls=stalls,
                                              local_tail=1e12 if tail else 0.0,
                                              local_tail_stalls=tail)
        solver.reset()
        EHLSolver._local_solve, EHLSolver._global_solve = zero_local, counted_global
        sol = solver.solve(inp, cyc.p[k], cyc.e[k])
    finally:
        EHLSolver._local_solve, EHLSolver._global_solve = real_local, real_global
        solver.settings = original
        solver.reset()
    seq = "".join(calls)
    assert seq.startswith("L" * (tail + stalls) + "G")
    if mode == "rest":
        assert seq.count("L") == tail + stalls
    else:
        assert "LGL" in seq  # a local step again after the global one
    np.testing.assert_allclose(sol.h, plain.h, rtol=2e-4)


@pytest.mark.parametrize("r", [1, 2, 3])
def test_the_local_cells_grow_as_a_repeated_3x3_dilation(r):
    """ehl._dilate (the halo of a local Newton step) is ndimage.binary_dilation with a 3×3
    structure applied r times, without wrapping, at the edges too."""
    from scipy import ndimage

    from hipwear.lubrication.ehl import _dilate

    rng = np.random.default_rng(r)
    mask = rng.random((17, 23)) < 0.03
    mask[0, 5] = mask[16, 22] = mask[8, 0] = True  # on the edges and a corner
    ref = ndimage.binary_dilation(mask, structure=np.ones((3, 3), bool), iterations=r)
    np.testing.assert_array_equal(_dilate(mask, r), ref)
    assert _dilate(mask, r).sum() > mask.sum()
    # the solver's compiled form: the flat indices of that dilation of |phi| > threshold
    from hipwear.lubrication.kernels import halo_cells

    phi = rng.standard_normal(mask.shape) * np.where(mask, 10.0, 1e-3)
    for rr in (0, r):
        cells = halo_cells(phi.ravel(), 1.0, 17, 23, rr)
        ref_r = ndimage.binary_dilation(np.abs(phi) > 1.0, structure=np.ones((3, 3), bool),
                                        iterations=rr) if rr else np.abs(phi) > 1.0
        np.testing.assert_array_equal(cells, np.flatnonzero(ref_r.ravel()))


def test_a_local_step_takes_the_strongly_coupled_cells_too():
    """EHLSolver._local_cells (SolverSettings.local_coupling, session 43): the cells whose
    residual is above the threshold and the strongly coupled cells, both grown by the halo;
    without a cell above the threshold there is no local step, whatever the coupled cells;
    without ``strong`` the residual's cells alone, as before session 43."""
    from types import SimpleNamespace

    from hipwear.lubrication.ehl import EHLSolver, SolverSettings, _dilate

    nt, nph = 12, 15
    st = SolverSettings(local_threshold=0.01, local_halo=1, local_max_fraction=1.0)
    solver = SimpleNamespace(settings=st, grid=SimpleNamespace(shape=(nt, nph)), n=nt * nph)
    thr = st.local_threshold * st.pressure_tolerance  # p_ref = 1
    phi = np.zeros((nt, nph))
    phi[3, 4] = 5 * thr
    phi[3, 5] = -5 * thr
    phi[9, 12] = 0.5 * thr  # below the threshold
    strong = np.zeros((nt, nph), bool)
    strong[7:9, 1:3] = True
    strong[0, 14] = True  # a corner

    def cells(phi_, strong_):
        s_ = None if strong_ is None else strong_.ravel()
        return EHLSolver._local_cells(solver, phi_.ravel(), 1.0, s_)  # flat, as the solver's

    ref = _dilate(np.abs(phi) > thr, 1)
    np.testing.assert_array_equal(cells(phi, None), np.flatnonzero(ref.ravel()))
    np.testing.assert_array_equal(cells(phi, strong),
                                  np.flatnonzero((ref | _dilate(strong, 1)).ravel()))
    assert cells(0.5 * thr * np.ones((nt, nph)), strong) is None
    # more than local_max_fraction of the mesh (here 32 cells of 180 against all of them):
    # no local step
    solver.settings = SolverSettings(local_threshold=0.01, local_max_fraction=0.25)
    assert cells(phi, strong) is not None and cells(phi, np.ones((nt, nph), bool)) is None


def test_local_newton_settings_are_checked_by_name():
    from hipwear.lubrication.ehl import SolverSettings

    for kw, match in ((dict(local_threshold=-1.0), "local_threshold = -1.0"),
                      (dict(local_halo=-1), "local_halo = -1"),
                      (dict(local_from=0), "local_from = 0"),
                      (dict(local_stalls=0), r"local_stalls = 0; must be an integer ≥ 1"),
                      (dict(local_coupling=-1e-3), r"local_coupling = -0.001; must be a "),
                      (dict(local_coupling=math.nan), r"local_coupling = nan; must be a "),
                      (dict(local_tail=-1.0), r"local_tail = -1.0; must be a finite"),
                      (dict(local_tail=math.inf), r"local_tail = inf; must be a finite"),
                      (dict(local_tail_stalls=-1),
                       r"local_tail_stalls = -1; must be an integer ≥ 0"),
                      (dict(local_stall_mode="once"),
                       r"local_stall_mode = 'once'; allowed: 'next', 'rest'"),
                      (dict(local_max_fraction=0.0), r"local_max_fraction = 0.0; must be in"),
                      (dict(local_factorization="ilu"),
                       r"local_factorization = 'ilu'; allowed: 'ilu0', 'lu'")):
        with pytest.raises(ValueError, match=match):
            SolverSettings(**kw)


def test_aged_preconditioners_are_refreshed_cost_not_solution(periodic):
    """SolverSettings.refresh_growth: factorisations made on the unworn surfaces, then used on
    surfaces worn by a cycle's wear pattern scaled to 2 µm deep (what a carried preconditioner
    meets tens of updates later), are refreshed where GMRES needs more than 1.5× the
    iterations per decade of their first solve; the next cycle on those surfaces then needs
    fewer Krylov products than with the aged ones kept (measured 235 against 420 here), and
    the films agree to the solver's tolerance (bounded at 1e-4 as above; 4.4e-5 measured).
    The rule is checked on the global solve alone (no local Newton steps, which use fresh
    factorisations of their own; with them the films agree to 1.03e-4 here, one cell at 21 nm
    near the boundary film)."""
    import dataclasses

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = dataclasses.replace(solver.settings, local_threshold=0.0)
    kept_settings = solver.settings
    worn, unworn, made_unworn = _worn_after_unworn(model, cyc, 2e-6)
    out = {}
    try:
        for growth in (0.0, 1.5):
            solver.settings = dataclasses.replace(original, refresh_growth=growth)
            solver.restore({})
            solver._slots.update(made_unworn)
            f0 = solver.factorizations
            first = run_cycle(solver, s.load, s.omega, s.dt, worn, model.cold, unworn)
            refreshed = solver.factorizations - f0
            again = run_cycle(solver, s.load, s.omega, s.dt, worn + 1e-9, model.cold, first)
            out[growth] = (refreshed, again)
    finally:
        solver.settings = kept_settings
        solver.reset()
    (n_kept, kept), (n_refreshed, refreshed) = out[0.0], out[1.5]
    assert n_refreshed > n_kept + 5
    assert refreshed.matvecs.sum() < 0.8 * kept.matvecs.sum()
    np.testing.assert_allclose(refreshed.h, kept.h, rtol=1e-4)
    np.testing.assert_allclose(refreshed.h_min, kept.h_min, rtol=1e-4)


def test_the_aging_rule_compares_iterations_per_decade_with_the_first_solve():
    """EHLSolver._aged on hand-worked counts: the first solve sets the baseline (5 iterations
    for 3 decades); 6 for 3 decades is 2 per decade (≤ 1.5 × 5/3), 8 is 2.7 (refresh); 4
    iterations for one decade are 4 per decade but below refresh_min; growth 0 never
    refreshes."""
    import types

    from hipwear.lubrication.ehl import SolverSettings

    model = build_model(scenario_from_dict(SMALL))
    solver = model.solver
    pc = types.SimpleNamespace(baseline=None)
    assert not solver._aged(pc, 5, 1e-3) and pc.baseline == pytest.approx(5 / 3)
    assert not solver._aged(pc, 6, 1e-3)
    assert solver._aged(pc, 8, 1e-3)
    assert not solver._aged(pc, 4, 0.1)
    assert solver._aged(pc, 6, 0.1)
    solver.settings = SolverSettings(refresh_growth=0)
    assert not solver._aged(pc, 100, 1e-3)
    with pytest.raises(ValueError, match="refresh_growth = 0.5; must be 0"):
        SolverSettings(refresh_growth=0.5)
    with pytest.raises(ValueError, match="refresh_min = 0"):
        SolverSettings(refresh_min=0)


def _warm_cycles(model, cyc, field, values):
    """The cycle re-run on surfaces 1 nm further out, warm-started from ``cyc``, once per value
    of the ``SolverSettings`` field ``field`` (fresh factorisations each time)."""
    import dataclasses

    s = model.samples
    solver = model.solver
    original = solver.settings
    out = {}
    try:
        for v in values:
            solver.settings = dataclasses.replace(original, **{field: v})
            solver.reset()
            out[v] = run_cycle(solver, s.load, s.omega, s.dt, model.h_static() + 1e-9,
                               model.cold, cyc)
    finally:
        solver.settings = original
        solver.reset()
    return out


def _load_tolerance_image(model, cyc, base):
    """The film image of the load tolerance, per step: the largest film change (m) over the
    mesh when the cycle of :func:`_warm_cycles` (``base``: that cycle with the default
    settings) is solved for a load larger by ``load_tolerance`` (relative). Two solutions
    that each meet the tolerances may differ by about twice this (each load within the
    tolerance of W); on the 24² test cycle it is ≈ 0.3 nm (2.5e-3 of the film), about 30
    times what the solvers' paths differ by."""
    s = model.samples
    solver = model.solver
    solver.reset()
    raised = run_cycle(solver, s.load * (1.0 + solver.settings.load_tolerance), s.omega,
                       s.dt, model.h_static() + 1e-9, model.cold, cyc)
    solver.reset()
    return np.abs(raised.h - base.h).max(axis=(1, 2))


def test_the_distributive_preconditioner_is_the_truncated_product_with_the_laplacian(periodic):
    """SolverSettings.preconditioner = "distributive": its matrix is J R truncated to the
    radius-2 diamond, J the Jacobian the truncated preconditioner uses untruncated (a box
    radius of the whole mesh) and R the index-space Laplacian on the elastically coupled and
    contact columns, identity elsewhere; and it gives the same films as the default to the
    solver's tolerance (twice the load tolerance's image, _load_tolerance_image)."""
    import dataclasses

    from hipwear.lubrication import ehl

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = solver.settings
    captured, built = [], []

    class Keep(ehl._Preconditioner):
        def __init__(self, m_pp, *a, **kw):
            built.append(m_pp.toarray())
            super().__init__(m_pp, *a, **kw)

    build = solver._build_preconditioner
    plain = ehl._Preconditioner
    try:
        ehl._Preconditioner = Keep
        solver._build_preconditioner = lambda *a: (captured.append(a), build(*a))[1]
        k = cyc.n_steps // 2
        inp = ehl.StepInput(s.load[k], s.omega[k], model.h_static() + 1e-9, cyc.h[k - 1],
                            s.dt)
        solver.solve(inp, cyc.p[k], cyc.e[k], reuse_preconditioner=False)
        args = captured[0]
        # J R on the radius-2 diamond needs J on the radius-3 diamond: a box of radius 4
        solver.settings = dataclasses.replace(original, truncation=4)
        built.clear()
        solver._build_truncated(*args)
        j_full = built[-1]
        pre = solver._build_distributive(*args)
        m_dist = built[-1]
    finally:
        ehl._Preconditioner = plain
        solver._build_preconditioner = build
        solver.settings = original
    r = pre.right.toarray()
    ii, jj = solver._offset_i, solver._offset_j
    dist1 = np.abs(ii[:, None] - ii[None, :]) + np.abs(jj[:, None] - jj[None, :])
    cols = np.diag(r) == 4.0
    _, _, _, _, rey, cav, con = args
    assert cols.sum() > 0 and np.all(cols <= (rey | con))
    lap = 4.0 * (dist1 == 0) - 1.0 * (dist1 == 1)
    np.testing.assert_array_equal(r[:, cols], lap[:, cols])
    np.testing.assert_array_equal(r[:, ~cols], np.eye(len(cols))[:, ~cols])
    expected = np.where(dist1 <= 2, j_full @ r, 0.0)
    scale = np.abs(expected).max(axis=1, keepdims=True) + 1e-300
    np.testing.assert_allclose(m_dist / scale, expected / scale, rtol=0, atol=1e-12)

    out = _warm_cycles(model, cyc, "preconditioner", ("truncated", "distributive"))
    # the films: within twice the load tolerance's image (a bound derived from the tolerance,
    # not from the paths: on another host the two paths differed by 1.2e-4 of a 27 nm film,
    # 0.003 nm, over the path bound of 1e-4 used before; NOTES, noticed and left alone)
    image = _load_tolerance_image(model, cyc, out["truncated"])  # the default preconditioner
    d = np.abs(out["distributive"].h - out["truncated"].h)
    assert np.all(d <= 2.0 * image[:, None, None]), (d.max(), image.max())


def test_the_diamond_truncation_is_the_box_one_without_its_corners(periodic):
    """SolverSettings.truncation_shape = "diamond": the preconditioner's matrix equals the
    default (box) one on the offsets with |di| + |dj| ≤ r and is zero on the box's corners,
    its LU factors have fewer entries, and a warm cycle gives the same films to the
    solver's tolerance (the bound of the predictor test above)."""
    import dataclasses

    from hipwear.lubrication import ehl

    model, cyc = periodic
    s = model.samples
    solver = model.solver
    original = solver.settings
    captured, built = [], {}

    class Keep(ehl._Preconditioner):
        def __init__(self, m_pp, *a, **kw):
            super().__init__(m_pp, *a, **kw)
            self.matrix = m_pp.toarray()

    build = solver._build_preconditioner
    plain = ehl._Preconditioner
    try:
        solver._build_preconditioner = lambda *a: (captured.append(a), build(*a))[1]
        k = cyc.n_steps // 2
        inp = ehl.StepInput(s.load[k], s.omega[k], model.h_static() + 1e-9, cyc.h[k - 1],
                            s.dt)
        solver.solve(inp, cyc.p[k], cyc.e[k], reuse_preconditioner=False)
        ehl._Preconditioner = Keep
        for shape in ("box", "diamond"):
            solver.settings = dataclasses.replace(original, truncation_shape=shape)
            built[shape] = solver._build_truncated(*captured[0])
    finally:
        ehl._Preconditioner = plain
        solver._build_preconditioner = build
        solver.settings = original
    m_box, m_dia = built["box"].matrix, built["diamond"].matrix
    ii, jj = solver._offset_i, solver._offset_j
    dist1 = np.abs(ii[:, None] - ii[None, :]) + np.abs(jj[:, None] - jj[None, :])
    # equal to rounding: the stencil products group their sums by the number of offsets
    np.testing.assert_allclose(m_dia, np.where(dist1 <= 1, m_box, 0.0), rtol=1e-13, atol=0)
    assert np.all((m_dia == 0) == (np.where(dist1 <= 1, m_box, 0.0) == 0))
    assert np.count_nonzero(m_box[dist1 == 2]) > 0  # the corners the diamond drops

    def entries(pre):
        return pre.lu.L.nnz + pre.lu.U.nnz

    assert entries(built["diamond"]) < entries(built["box"])

    out = _warm_cycles(model, cyc, "truncation_shape", ("box", "diamond"))
    np.testing.assert_allclose(out["diamond"].h, out["box"].h, rtol=1e-4)


def test_an_unknown_truncation_shape_is_refused_by_name():
    from hipwear.lubrication.ehl import SolverSettings

    with pytest.raises(ValueError, match="truncation_shape = 'star'.*allowed: 'box'"):
        SolverSettings(truncation_shape="star")
    with pytest.raises(ValueError, match="truncation = 0"):
        SolverSettings(truncation=0)


def test_an_unknown_preconditioner_is_refused_by_name():
    from hipwear.lubrication.ehl import SolverSettings

    with pytest.raises(ValueError, match="preconditioner = 'ilu'.*allowed: 'truncated'"):
        SolverSettings(preconditioner="ilu")


def test_the_truncation_radius_grows_with_the_mesh(periodic):
    # one cell per 128 of the shorter direction (ehl.truncation_for, measured in session 15):
    # every mesh below 256² keeps radius 1, so its results are unchanged
    from hipwear.config import override_scenario, preset
    from hipwear.lubrication.ehl import truncation_for
    from hipwear.model import solver_settings

    assert [truncation_for((n, n)) for n in (8, 64, 128, 255, 256, 384, 512)] == \
        [1, 1, 1, 1, 2, 3, 4]
    assert truncation_for((512, 128)) == 1
    assert solver_settings(preset("paper")).truncation == 2  # 256²
    quick = preset("quick")
    assert solver_settings(quick).truncation == 1
    sc = override_scenario(quick, {"numerics.n_theta": 300, "numerics.n_phi": 260})
    assert solver_settings(sc).truncation == 2
    # a wider stencil changes only the Krylov path: the same steps to the solver's tolerance
    model, cyc = periodic
    out = _warm_cycles(model, cyc, "truncation", (1, 2))
    # the films: within twice the load tolerance's image, the bound of the preconditioner test
    # above (the 1e-4 relative used before session 41 held for GMRES solved to 1e-3; with the
    # 1e-2 default the paths differ by 1.01e-4 of a 79 nm film at one cell of 9 216, and by
    # 0.27 of this bound at most); p_max within 1e-4 (1.1e-5 measured)
    image = _load_tolerance_image(model, cyc, out[1])
    d = np.abs(out[2].h - out[1].h)
    assert np.all(d <= 2.0 * image[:, None, None]), (d.max(), image.max())
    np.testing.assert_allclose(out[2].p_max, out[1].p_max, rtol=1e-4)


def test_gmres_is_asked_for_1e_2_only_with_local_steps():
    # session 41: GMRES's floor 1e-2 and the tail rule were measured with local Newton steps;
    # a scenario without them (the quick preset) keeps 1e-3 (model.GMRES_RTOL_GLOBAL)
    from hipwear.config import override_scenario, preset
    from hipwear.model import GMRES_RTOL_GLOBAL, solver_settings

    paper = solver_settings(preset("paper"))
    assert (paper.gmres_rtol, paper.local_tail, paper.local_tail_stalls) == (1e-2, 10.0, 2)
    assert paper.local_threshold > 0
    quick = solver_settings(preset("quick"))
    assert quick.local_threshold == 0 and quick.gmres_rtol == GMRES_RTOL_GLOBAL == 1e-3
    local = solver_settings(override_scenario(preset("quick"), {"numerics.local_newton": True}))
    assert local.local_threshold > 0 and local.gmres_rtol == 1e-2


def _in_process(model, settings):
    s = model.samples

    def execute(tasks):
        return [run_segment(model.solver, s.load, s.omega, s.dt, model.cold, settings, t)
                for t in tasks]
    return execute


def test_one_segment_is_the_periodic_cycle_step_for_step(periodic):
    """run_segmented_cycle with one segment is run_periodic_cycle (its first cycle, then a
    re-run that joins), on surfaces worn by the cycle's pattern to 50 nm: the same films,
    pressures, rounds and steps solved, bit for bit."""
    model, cyc = periodic
    s = model.samples
    worn, _, _ = _worn_after_unworn(model, cyc, 50e-9)
    st = CycleSettings(periodicity_tolerance=TOL)
    model.solver.reset()
    ref = run_periodic_cycle(model.solver, s.load, s.omega, s.dt, worn, model.cold, cyc, st)
    model.solver.reset()
    seg = run_segmented_cycle(_in_process(model, st), s.n_steps, s.dt, worn, cyc, st, 1)
    assert ref.cycles == seg.cycles >= 2
    assert ref.steps_solved == seg.steps_solved
    assert np.array_equal(ref.h, seg.h) and np.array_equal(ref.p, seg.p)
    assert np.array_equal(ref.e, seg.e)
    assert seg.periodicity_change == ref.periodicity_change <= TOL


@pytest.mark.parametrize("segments", [2, 4])
def test_segments_give_the_periodic_cycle_within_the_tolerance(periodic, segments):
    """A cycle marched in segments, each from its own start film (numerics.cycle_segments),
    on surfaces worn by the cycle's pattern to 200 nm (a wear update's start 0.4–1.5 off in
    the film): every junction ends within the periodicity tolerance and adds at most that to
    the films after it (the sequential march has one junction), so with S segments the cycle
    agrees with the periodic cycle of whole re-runs to 1e-6 within S × the tolerance in every
    loaded cell's film (measured 1.5e-4 and 3.4e-4 for 2 and 4 segments; the sequential
    march: 4.0e-4; `hipwear verify`, 32² and 20 steps: 7.8e-4 and 1.3e-3), its wear within
    2.24 × that (the λ law goes as h^-2.24), and a whole sequential re-run from its end
    changes its films by less than S × the tolerance."""
    model, cyc = periodic
    s = model.samples
    worn, _, _ = _worn_after_unworn(model, cyc, 200e-9)
    st = CycleSettings(periodicity_tolerance=TOL)
    model.solver.reset()
    exact = run_periodic_cycle(model.solver, s.load, s.omega, s.dt, worn, model.cold, cyc,
                               CycleSettings(periodicity_tolerance=1e-6, join=False,
                                             max_cycles=30))
    model.solver.reset()
    seg = run_segmented_cycle(_in_process(model, st), s.n_steps, s.dt, worn, cyc, st,
                              segments)
    assert seg.cycles >= 2 and seg.periodicity_change <= TOL
    assert len(seg.history) == seg.cycles and seg.history[0] > TOL
    assert seg.n_steps == s.n_steps and np.all(seg.h > 0) and np.all(seg.p >= 0)
    loaded = exact.p > 0
    assert np.max(np.abs(seg.h - exact.h)[loaded] / exact.h[loaded]) <= segments * TOL
    w0 = sum(wear_depth(_law(model), exact.p[k], model.solver.speed(s.omega[k]), exact.h[k],
                        s.dt) for k in range(s.n_steps))
    w1 = sum(wear_depth(_law(model), seg.p[k], model.solver.speed(s.omega[k]), seg.h[k], s.dt)
             for k in range(s.n_steps))
    a = model.grid.cell_areas()
    assert abs(np.sum(w1 * a) / np.sum(w0 * a) - 1) <= 2.24 * segments * TOL
    again = run_cycle(model.solver, s.load, s.omega, s.dt, worn, model.cold, seg)
    loaded = seg.p > 0
    assert np.max(np.abs(again.h - seg.h)[loaded] / seg.h[loaded]) <= segments * TOL


def test_segment_bounds_cover_the_cycle_and_refuse_bad_counts():
    assert segment_bounds(100, 2) == ((0, 50), (50, 100))
    assert segment_bounds(7, 3) == ((0, 2), (2, 4), (4, 7))
    assert segment_bounds(5, 1) == ((0, 5),)
    for bad in (0, 6, 2.0, True):
        with pytest.raises(ValueError, match="segments = .*must be an integer from 1 to"):
            segment_bounds(5, bad)
