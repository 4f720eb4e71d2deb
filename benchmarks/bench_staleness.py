"""What makes a stored preconditioner cost Krylov iterations after a wear update, and what an
exact treatment of the strongest elastic coupling would save. Counts, not times.

    python benchmarks/bench_staleness.py [--size 128] [--update 12] [--checkpoint FILE]
        [--every 10] [--threshold 1e-3] [--in-run] [--json FILE]

Runs the ``paper`` preset (the paper's numerics) on a ``--size``² mesh up to ``--update``
updates (or loads ``FILE``, a ``state.npz`` written by ``bench_run.py --checkpoint`` for the same
preset and mesh), then solves the next update and keeps, for every step of its first cycle, the
step's input, its warm start and its converged solution. For every ``--every``-th step it builds
the Newton system twice, at the warm start (what the first Newton iteration solves) and at the
converged solution (a later iterate), and counts the GMRES iterations (``krylov.gmres``, the
solver's own) to the relative tolerance Newton asks there (1e-3 at the warm start; 3e-3 at the
solution, where the inexact-Newton forcing loosens it), with these preconditioners:

- ``fresh``       the solver's truncated sparse preconditioner built at the iterate solved;
- ``stale``       the same built at the other iterate (what a stored preconditioner is);
- ``stale-values`` the other iterate's values (Jacobian stencils, row scales) with the branches
                  (cavitated / Reynolds / contact rows) of the iterate solved;
- ``stale-branches`` the iterate's own values with the other iterate's branches;
- ``fresh+S``, ``stale+S``  ``fresh`` / ``stale`` plus an additive correction that is exact on
                  the strongly coupled set S (Reynolds rows whose film-derivative × K diagonal
                  exceeds ``--threshold`` × the Reynolds diagonal, and the contact rows):
                  ``z_S ← z_S − J_SS⁻¹ (J_SS − M_SS) z_S`` after ``z = M⁻¹ r``, with J_SS the
                  exact (dense, full-kernel) Jacobian on S and M the sparse preconditioner.
                  It costs no Jacobian product. J_SS is checked against the Newton product
                  of ``newton_system`` (which, like the solver's, applies the deformation
                  FFT and ``kernels.reynolds_rows``).

``--in-run`` then solves the same update twice more, without carried preconditioners (every
one built in the update, so each carries the correction): as the solver does, and with the
``+S`` correction on every preconditioner; it reports Newton and GMRES iterations and
deformation evaluations of each.

Results in ``benchmarks/results/staleness.txt``; NOTES.md (solver decisions, session 17) reads
them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
from _instrument import count_deformations  # noqa: E402

from hipwear import krylov  # noqa: E402
from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.lubrication import ehl, reynolds  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402

VARIANTS = ("fresh", "stale", "stale-values", "stale-branches", "fresh+S", "stale+S")


@dataclasses.dataclass
class _System:
    """The Newton system of one iterate, as ``EHLSolver.solve`` forms it."""

    matvec: object
    rhs: np.ndarray
    jac: object
    coupled: np.ndarray
    s_l: np.ndarray
    s_h: float
    branches: tuple  # (rey, cav, con)
    ratio: np.ndarray  # |diag(B K)| / |diag(A)|


def newton_system(solver: ehl.EHLSolver, inp: ehl.StepInput, p: np.ndarray,
                  e: np.ndarray) -> _System:
    n, shape = solver.n, solver.grid.shape
    p = np.maximum(np.asarray(p, float), 0.0)
    omega = np.asarray(inp.omega, float)
    ut, up = reynolds.velocity_fluxes(solver.grid, omega)
    speed = solver.speed(omega)
    h, d = solver.film(inp, p, e)
    eps, deps, eta = solver._eps(h, speed)
    scales, jac, coupled = solver._scales(inp, p, h, eps, deps, ut, up)
    ev = solver._evaluate(inp, p, e, ut, up, speed, scales, film=(h, d, eps, deps, eta))
    a, c, pf = ev["a"].ravel(), ev["c"].ravel(), p.ravel()
    branch = np.where(pf <= np.minimum(a, c), 1, np.where(a <= c, 0, 2))
    rey, cav, con = branch == 0, branch == 1, branch == 2
    s_l, s_h = scales[0].ravel(), scales[1]

    def matvec(x):
        dh = solver.deform(x[:n].reshape(shape)).ravel() - x[n:] @ solver.normals_flat
        out = np.empty(n + 3)
        jac.rows(x[:n].reshape(shape), dh.reshape(shape), s_l, s_h, rey, cav, out[:n])
        out[n:] = solver.area_n @ x[:n]
        return out

    return _System(matvec, -np.concatenate([ev["phi"].ravel(), ev["load"]]), jac, coupled,
                   s_l, s_h, (rey, cav, con), coupling_ratio(solver, jac))


def coupling_ratio(solver: ehl.EHLSolver, jac) -> np.ndarray:
    """|diag(B K)| / |diag(A)| per cell: how strongly a Reynolds row feels the elasticity."""
    bk = np.abs(np.tensordot(solver._kernel_at(jac.offsets_b), jac.b_st, axes=1).ravel())
    return bk / np.maximum(np.abs(jac.a_st[0].ravel()), 1e-300)


def strong_set(sy: _System, threshold: float) -> np.ndarray:
    rey, _, con = sy.branches
    return np.flatnonzero((rey & sy.coupled & (sy.ratio > threshold)) | con)


def exact_on(solver: ehl.EHLSolver, sy: _System, s: np.ndarray) -> np.ndarray:
    """The exact Jacobian's pressure block on the cells ``s`` (dense, full kernel)."""
    nt, nph = solver.grid.shape
    ii, jj = np.divmod(s, nph)

    def k_at(ri, rj):  # K(row cell − column cell) for rows (ri, rj), columns s
        return solver.kernel[nt - 1 + ri[:, None] - ii[None, :],
                             nph - 1 + rj[:, None] - jj[None, :]]

    b_st = sy.jac.b_st.reshape(len(sy.jac.offsets_b), -1)
    bk = sum(b_st[k, s][:, None] * k_at(ii + di, jj + dj)
             for k, (di, dj) in enumerate(sy.jac.offsets_b))
    rey, cav, con = (m[s] for m in sy.branches)
    j = -(sy.s_l[s] * rey)[:, None] * (sy.jac.a[s][:, s].toarray() + bk)
    j[con] = sy.s_h * k_at(ii[con], jj[con])
    j[np.flatnonzero(cav), np.flatnonzero(cav)] = 1.0
    return j


class _WithS:
    """``pc`` followed by the additive exact-on-S correction (module docstring)."""

    def __init__(self, pc, j_ss: np.ndarray, s: np.ndarray):
        self.pc, self.s = pc, s
        d = j_ss - pc.m_pp[s][:, s].toarray()
        self.c = sla.lu_solve(sla.lu_factor(j_ss, check_finite=False), d, check_finite=False)

    def __getattr__(self, name):  # the rest (baseline, m_pp, …) is the sparse one's
        return getattr(self.pc, name)

    def solve(self, r):
        z = self.pc.solve(r)
        z[self.s] -= self.c @ z[self.s]
        return z


def build(solver, values: _System, branches: _System):
    rey, cav, con = branches.branches
    return solver._build_preconditioner(values.jac, values.coupled, values.s_l, values.s_h,
                                        rey, cav, con)


def with_s(solver, sy: _System, pc, threshold: float):
    s = strong_set(sy, threshold)
    if len(s) == 0:
        return pc, 0
    j_ss = exact_on(solver, sy, s)
    x = np.zeros(solver.n + 3)
    x[s] = np.random.default_rng(0).standard_normal(len(s))
    y = sy.matvec(x)[s]
    err = np.linalg.norm(j_ss @ x[s] - y) / np.linalg.norm(y)
    if err > 1e-10:
        raise SystemExit(f"J_SS differs from the solver's Jacobian product by {err:.1e}")
    return _WithS(pc, j_ss, s), len(s)


def iterations(sy: _System, pc, rtol: float) -> int:
    sol = krylov.gmres(sy.matvec, sy.rhs, pc.solve, rtol=rtol, restart=60, maxiter=200)
    return sol.iterations if sol.converged else -sol.iterations


def record_first_cycle(sim: Simulation, state):
    """Solve the update after ``state``; the first solve of every slot (its first cycle)."""
    solver = sim.model.solver
    solve = solver.solve
    steps: dict[int, dict] = {}

    def recorded(inp, p0, e0, *args, **kw):  # instrumentation only: the solve is unchanged
        sol = solve(inp, p0, e0, *args, **kw)
        slot = kw.get("slot")
        if slot is not None and slot not in steps and not kw.get("dry", False):
            steps[slot] = dict(inp=inp, p0=np.array(p0, float), e0=np.array(e0, float),
                               p=sol.p, e=sol.e)
        return sol

    solver.solve = recorded
    sim.step(state)
    solver.solve = solve
    return [steps[k] for k in sorted(steps)]


def _with_s_builder(solver: ehl.EHLSolver, threshold: float):
    """``solver._build_preconditioner`` with the correction on S added to every build."""
    plain = solver._build_preconditioner

    def build_with_s(jac, coupled, s_l, s_h, rey, cav, con):
        pc = plain(jac, coupled, s_l, s_h, rey, cav, con)
        sy = _System(None, None, jac, coupled, s_l, s_h, (rey, cav, con),
                     coupling_ratio(solver, jac))
        s = strong_set(sy, threshold)
        return _WithS(pc, exact_on(solver, sy, s), s) if len(s) else pc

    return build_with_s


def in_run(sim: Simulation, state, threshold: float) -> list[dict]:
    """The update after ``state`` without carried preconditioners, plain and with ``+S``."""
    solver = sim.model.solver
    count = count_deformations(solver)
    plain, solve = solver._build_preconditioner, solver.solve
    totals = {"newton": 0, "gmres": 0}

    def counted(*args, **kw):
        sol = solve(*args, **kw)
        totals["newton"] += sol.iterations
        totals["gmres"] += sol.linear_iterations
        return sol

    solver.solve = counted
    sim.keep_preconditioners = False
    out = []
    for variant in ("fresh per update", "fresh per update +S"):
        solver._build_preconditioner = (_with_s_builder(solver, threshold)
                                        if variant.endswith("+S") else plain)
        totals.update(newton=0, gmres=0)
        c0, f0 = count[0], solver.factorizations
        st = sim.step(state)
        out.append({"variant": variant, **totals, "deformations": count[0] - c0,
                    "factorizations": solver.factorizations - f0,
                    "cup_volume": st.records[-1]["cup_volume"]})
    solver.solve, solver._build_preconditioner = solve, plain
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--update", type=int, default=12)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--threshold", type=float, default=1e-3)
    ap.add_argument("--in-run", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    sc = override_scenario(preset("paper"), {"numerics.n_theta": a.size, "numerics.n_phi": a.size})
    m = build_model(sc)
    sim = Simulation(m)
    solver = m.solver
    if a.checkpoint:
        state = load_checkpoint(a.checkpoint)
    else:
        state = sim.initial_state()
        while state.updates_done < a.update:
            state = sim.step(state)
    sim.prepare(state)
    steps = record_first_cycle(sim, state)
    print(f"{a.size}², the first cycle of update {state.updates_done + 1}; GMRES iterations "
          f"(negative: not converged in 200); S: |B K| > {a.threshold:g} |A| on the diagonal")
    rows = []
    for k in range(0, len(steps), a.every):
        r = steps[k]
        at = {"start": newton_system(solver, r["inp"], r["p0"], r["e0"]),
              "solution": newton_system(solver, r["inp"], r["p"], r["e"])}
        flips = int(sum(np.count_nonzero(x != y) for x, y in
                        zip(at["start"].branches, at["solution"].branches)) // 2)
        row = {"step": k, "branch_flips": flips}
        for here, other, rtol in (("start", "solution", 1e-3), ("solution", "start", 3e-3)):
            sy, ot = at[here], at[other]
            pcs = {"fresh": build(solver, sy, sy), "stale": build(solver, ot, ot),
                   "stale-values": build(solver, ot, sy), "stale-branches": build(solver, sy, ot)}
            pcs["fresh+S"], n_s = with_s(solver, sy, pcs["fresh"], a.threshold)
            pcs["stale+S"], _ = with_s(solver, ot, pcs["stale"], a.threshold)
            row[here] = {v: iterations(sy, pcs[v], rtol) for v in VARIANTS}
            row[f"S_{here}"] = n_s
        rows.append(row)
        print(f"step {k:3d}: {flips:4d} cells change branch; |S| {row['S_start']:4d} / "
              f"{row['S_solution']:4d}; at the start: "
              + " ".join(f"{v} {row['start'][v]}" for v in VARIANTS)
              + "; at the solution: " + " ".join(f"{v} {row['solution'][v]}" for v in VARIANTS),
              flush=True)
    for here in ("start", "solution"):
        print(f"mean at the {here}: " + ", ".join(
            f"{v} {np.mean([abs(r[here][v]) for r in rows]):.2f}" for v in VARIANTS))
    runs = in_run(sim, state, a.threshold) if a.in_run else []
    for r in runs:
        print(f"in the run, {r['variant']}: {r['newton']} Newton, {r['gmres']} GMRES "
              f"iterations, {r['deformations']} deformations, {r['factorizations']} "
              f"factorisations; cup volume {r['cup_volume']:.7e} m³")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"size": a.size, "update": state.updates_done + 1, "steps": rows,
                       "in_run": runs}, fh, indent=1)


if __name__ == "__main__":
    main()
