"""Whether a stored preconditioner's changed rows can be corrected instead of refactorised:
how many rows change branch between a stored factorisation and the Newton system it serves,
and what an exact low-rank correction of those rows costs. Counts and seconds per solve.

    python benchmarks/bench_branch_update.py STATE [--updates 2] [--max-rows 600]
        [--timing-only] [--json FILE]

``STATE`` is a ``state.npz`` written by ``bench_run.py --checkpoint`` for the ``paper`` preset;
its mesh is read from it. The next ``--updates`` wear updates are solved in one process (the
same path as the run's two processes, step for step). At every global Newton solve that reuses
a stored preconditioner (built at an earlier iterate, often in the update before), the solve
is also repeated, without changing the run's path, with:

- ``fresh``: a factorisation of the preconditioner's matrix at the current iterate;
- ``stale + rows``: the stored factorisation with the rows whose branch changed (cavitated,
  Reynolds or contact) replaced by the current matrix's rows, exactly, by the Woodbury
  identity: ``M⁻¹ = M₀⁻¹ − W C⁻¹ D M₀⁻¹`` with ``D`` the m changed rows' difference,
  ``W = M₀⁻¹ E_S`` (one solve with m right-hand sides) and ``C = I + D W``. Only where
  m ≤ ``--max-rows``, since ``W`` is dense (n × m).

It reports m, the GMRES iterations of the three (to the tolerance Newton asked for) and the
seconds of a fresh factorisation against the correction's set-up. A preconditioner restored
from the checkpoint knows only its cavitated rows (its identity rows), so for those m counts
cavitated ↔ other changes; for the ones built in the run, every branch.

Every update is also split by where its time goes (the step's Newton solve, its global and
local linear solves, the residual and film evaluations, the row scales and Jacobian stencils,
the deformations, and the rest of the update outside the steps). ``--timing-only`` skips the
extra solves and reports only that split, undisturbed by them.

NOTES.md (solver decisions, session 37) and ``benchmarks/results/session37.txt`` read it. It
patches private parts of ``hipwear.lubrication.ehl`` (``_build_truncated``,
``_global_solve``, ``_Preconditioner``) for the measurement; the solver itself is unchanged.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import time_calls  # noqa: E402

from hipwear import krylov  # noqa: E402
from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.lubrication import ehl  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402


def _branch(rey, cav):
    return np.where(rey, 0, np.where(cav, 1, 2)).astype(np.int8)


class _RowCorrected:
    """The stored preconditioner ``pc`` with rows ``rows`` of its matrix replaced by those of
    ``m_cur`` (and of its load columns by ``e_cur``'s), exact by the Woodbury identity."""

    def __init__(self, pc, m_cur, e_cur, rows):
        self.pc, n, k = pc, pc.n, len(rows)
        m_old = pc.m_pp.tocsr()
        self.d = (m_cur.tocsr()[rows] - m_old[rows]).tocsr()
        t0 = time.perf_counter()
        e_s = np.zeros((n, k))
        e_s[rows, np.arange(k)] = 1.0
        self.w = pc.lu.solve(e_s, trans="T")
        self.c_inv = np.linalg.inv(np.eye(k) + self.d @ self.w)
        self.setup_s = time.perf_counter() - t0
        e_cols = pc.e_cols.copy()
        e_cols[rows] = e_cur[rows]
        self.x_e = self._m_inv(e_cols)
        self.s_inv = np.linalg.pinv(-pc.g_rows @ self.x_e, rcond=1e-12)

    def _m_inv(self, b):
        y = self.pc.lu.solve(b, trans="T")
        return y - self.w @ (self.c_inv @ (self.d @ y))

    def solve(self, r):
        n = self.pc.n
        z = self._m_inv(r[:n])
        y = self.s_inv @ (r[n:] - self.pc.g_rows @ z)
        return np.concatenate([z - self.x_e @ y, y])


TIMES: dict = {}


def _timed(cls, name: str, key: str, update: list) -> None:
    """Wrap ``cls.name`` so that its wall time adds up in ``TIMES[(update[0], key)]``."""
    def add(seconds):
        k = (update[0], key)
        TIMES[k] = TIMES.get(k, 0.0) + seconds

    time_calls(cls, name, add)


def instrument(max_rows: int, records: list, update: list, timing_only: bool = False) -> None:
    """Patch the solver so that each reusing global solve appends a record (see docstring)."""
    from hipwear.elasticity import DeformationOperator

    for cls, name, key in [(ehl.EHLSolver, "solve", "steps"),
                           (ehl.EHLSolver, "_local_solve", "local solves"),
                           (ehl.EHLSolver, "_evaluate", "residual and film evaluations"),
                           (ehl.EHLSolver, "_scales", "row scales and Jacobian stencils"),
                           (DeformationOperator, "__call__", "deformations (within the above)")]:
        _timed(cls, name, key, update)
    build0 = ehl.EHLSolver._build_truncated
    init0 = ehl._Preconditioner.__init__
    solve0 = ehl.EHLSolver._global_solve

    def build(self, jac, coupled, s_l, s_h, rey, cav, con):
        pc = build0(self, jac, coupled, s_l, s_h, rey, cav, con)
        pc.branch = _branch(rey, cav)
        return pc

    def init(self, m_pp, e_cols, g_rows, right=None, factor="lu"):
        init0(self, m_pp, e_cols, g_rows, right=right, factor=factor)
        if factor == "lu":  # cavitated rows are identity rows
            ip = np.asarray(m_pp.indptr)
            first = ip[:-1].clip(max=len(m_pp.data) - 1)
            self.cavitated = ((np.diff(ip) == 1)
                              & (np.asarray(m_pp.indices)[first] == np.arange(len(ip) - 1))
                              & (np.asarray(m_pp.data)[first] == 1.0))
            self.born = update[0]

    def global_solve(self, matvec, rhs, rtol, jac, bk, s_l, s_h, rey, cav, con, reuse):
        pc, rec = self._precond, None
        t_meas = time.perf_counter()
        if pc is not None and reuse and hasattr(pc, "cavitated") and not timing_only:
            full = hasattr(pc, "branch")
            rows = np.flatnonzero(_branch(rey, cav) != pc.branch if full
                                  else cav != pc.cavitated)
            rec = dict(m=int(len(rows)), full=full, age=update[0] - pc.born, rtol=rtol)
            count = self.factorizations
            t0 = time.perf_counter()
            fresh = build0(self, jac, bk, s_l, s_h, rey, cav, con)
            rec["fresh_s"] = time.perf_counter() - t0
            self.factorizations = count
            maxiter = self.settings.gmres_maxiter
            rec["its_fresh"] = krylov.gmres(matvec, rhs, fresh.solve, rtol=rtol, restart=60,
                                            maxiter=maxiter).iterations
            if 0 < len(rows) <= max_rows:
                m_cur, e_cur = self._truncated_matrix(jac, bk, s_l, s_h, rey, cav, con)
                corr = _RowCorrected(pc, m_cur, e_cur, rows)
                rec["rows_setup_s"] = corr.setup_s
                rec["its_rows"] = krylov.gmres(matvec, rhs, corr.solve, rtol=rtol, restart=60,
                                               maxiter=maxiter).iterations
            t0 = time.perf_counter()
            pc.solve(rhs)
            rec["solve_s"] = time.perf_counter() - t0
        measured_s = time.perf_counter() - t_meas
        count = self.factorizations
        t0 = time.perf_counter()
        x, its = solve0(self, matvec, rhs, rtol, jac, bk, s_l, s_h, rey, cav, con, reuse)
        solve_s = time.perf_counter() - t0
        if rec is None:  # a solve with a new factorisation: timed, not measured
            rec = dict(m=None, full=None, age=None, rtol=rtol, its_fresh=None)
        rec.update(its_stale=its, refreshed=self.factorizations > count, run_solve_s=solve_s,
                   factorizations=self.factorizations - count, measured_s=measured_s,
                   update=update[0])
        records.append(rec)
        return x, its

    ehl.EHLSolver._build_truncated = build
    ehl._Preconditioner.__init__ = init
    ehl.EHLSolver._global_solve = global_solve


def summary(records: list) -> list[str]:
    out = []
    groups = [("restored from the checkpoint (cavitated rows only)",
               [r for r in records if r["full"] is False]),
              ("built in an earlier update of this run",
               [r for r in records if r["full"] and r["age"] >= 1]),
              ("built earlier in the same update", [r for r in records if r["full"]
                                                    and r["age"] == 0])]
    for name, rr in groups:
        if not rr:
            continue
        m = np.array([r["m"] for r in rr])
        out.append(f"{name}: {len(rr)} solves; rows changed branch m median {np.median(m):.0f}"
                   f" (10-90 %: {np.percentile(m, 10):.0f}-{np.percentile(m, 90):.0f}, "
                   f"min {m.min()}, max {m.max()})")
        out.append(f"  GMRES iterations: stale {np.mean([r['its_stale'] for r in rr]):.1f}, "
                   f"fresh {np.mean([r['its_fresh'] for r in rr]):.1f}")
        w = [r for r in rr if "its_rows" in r]
        if w:
            setup = np.array([r["rows_setup_s"] for r in w])
            mw = np.array([r["m"] for r in w])
            out.append(
                f"  where corrected ({len(w)}): stale {np.mean([r['its_stale'] for r in w]):.1f},"
                f" fresh {np.mean([r['its_fresh'] for r in w]):.1f}, stale + rows "
                f"{np.mean([r['its_rows'] for r in w]):.1f}; set-up median "
                f"{1e3 * np.median(setup):.1f} ms ({1e3 * np.median(setup / mw):.2f} ms a row)"
                f" against a fresh factorisation {1e3 * np.median([r['fresh_s'] for r in rr]):.1f}"
                f" ms; one solve {1e3 * np.median([r['solve_s'] for r in rr]):.2f} ms")
    timed = [r for r in records if "run_solve_s" in r]
    if timed:
        fact = [r for r in timed if r["factorizations"] == 0]
        its = sum(r["its_stale"] for r in fact)
        total = sum(r["run_solve_s"] for r in timed)
        per_it = 1e3 * sum(r["run_solve_s"] for r in fact) / max(its, 1)
        out.append(f"the run's own global solves: {len(timed)}, {total:.1f} s in all, "
                   f"{sum(r['its_stale'] for r in timed)} GMRES iterations; "
                   f"{sum(r['factorizations'] for r in timed)} factorisations; those without "
                   f"one {per_it:.2f} ms an iteration")
    return out


def split(update_s: float, global_s: float, times: dict, measured_s: float) -> str:
    """One update's seconds by category (the measurements taken out of the steps')."""
    steps = times.get("steps", 0.0) - measured_s
    local = times.get("local solves", 0.0)
    rows = [("steps (Newton solves)", steps), ("  global linear solves", global_s),
            ("  local linear solves", local)]
    rows += [(f"  {k}", times.get(k, 0.0)) for k in ("residual and film evaluations",
                                                     "row scales and Jacobian stencils")]
    rows.append(("  the rest of the steps (line search, branches, assembly glue)",
                 steps - global_s - local - times.get("residual and film evaluations", 0.0)
                 - times.get("row scales and Jacobian stencils", 0.0)))
    rows.append(("outside the steps (cycle, wear, restore, start)", update_s - steps))
    rows.append(("deformations, wherever they are", times.get("deformations (within the above)",
                                                              0.0)))
    return "\n".join(f"    {k:62s} {v:7.1f} s {100 * v / update_s:5.1f} %" for k, v in rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("state")
    ap.add_argument("--updates", type=int, default=2)
    ap.add_argument("--max-rows", type=int, default=600)
    ap.add_argument("--timing-only", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    state = load_checkpoint(a.state)
    n_theta, n_phi = state.w_cup.shape
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n_theta,
                                             "numerics.n_phi": n_phi})
    records, update = [], [0]
    instrument(a.max_rows, records, update, a.timing_only)
    sim = Simulation(build_model(sc), processes=False)
    try:
        for u in range(a.updates):
            update[0] = u + 1
            t0 = time.perf_counter()
            state = sim.step(state)
            r = state.records[-1]
            wall = time.perf_counter() - t0
            mine = [x for x in records if x["update"] == u + 1]
            meas = sum(x["measured_s"] for x in mine)
            glob = sum(x["run_solve_s"] for x in mine)
            print(f"update {state.updates_done}: {wall:.1f} s, of which {meas:.1f} s the"
                  f" measurements; {r['steps_solved']} steps, cup {r['cup_volume']:.7e} m³",
                  flush=True)
            print(split(wall - meas, glob, {k: v for (uu, k), v in TIMES.items()
                                           if uu == u + 1}, meas), flush=True)
            if a.json:
                with open(a.json, "w") as f:
                    json.dump(records, f)
    finally:
        sim.close()
    print("\n".join(summary(records)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
