"""What one Krylov iteration of a wear update's Newton steps costs, part by part, in work units;
and whether the local Newton steps could do without Krylov iterations at all.

    python benchmarks/bench_iteration_parts.py STATE [--updates 2] [--local {gmres,lu,ilu0}]
        [--json FILE]
    python benchmarks/bench_iteration_parts.py STATE --identity-rows [SLOT ...]

``STATE`` is a ``state.npz`` written by ``bench_run.py --checkpoint`` for the ``paper`` preset;
its mesh is read from it. The next ``--updates`` wear updates are solved in one process (the
run's path, step for step, with the default ``--local gmres``).

Every GMRES iteration of the steps is split into its parts: the Jacobian-vector product (its
DC-FFT deformation, and the rest: the Reynolds rows, the film's eccentricity term and the load
rows), the preconditioner's application (the sparse triangular solves and the load border) and
GMRES's own work (Arnoldi, Givens rotations, the update of x). Global solves (the whole mesh,
the stored factorisation) and local solves (the cells of a local Newton step, ILU(0)) are
counted apart. Each part is given in milliseconds and in work units, the work unit measured
after each update in the same process (DESIGN.md §7).

``--local lu`` / ``--local ilu0``: a local Newton step takes the direction of its truncated
matrix alone (one exact / incomplete LU solve of the local system, no GMRES and so no exact
products), a variant of the solver (not an option of it) to see whether the local steps' Krylov
iterations pay for themselves. The update's seconds, steps, deformations and solves are
printed for each.

``--identity-rows``: no updates; for the stored whole-mesh matrices of the checkpoint's slots
(default 0 20 40 60 80), whether the cavitated cells' identity rows (≈ 40 % of a 256² matrix)
cost fill or solve time: the LU of the whole matrix as the solver makes it, against the LU of
the block without those rows and columns (the identity rows' unknowns are the right-hand side's
there, moved to the right-hand side of the rest), with the same ordering and options; nonzeros,
the best of 3 factorisations and of 10 solves, and the two solutions' largest difference.

NOTES.md (solver decisions, session 38) and ``benchmarks/results/session38.txt`` read it. It
patches ``krylov.gmres`` as the lubrication solver sees it, ``DeformationOperator.__call__``
and ``EHLSolver._local_solve``/``_global_solve`` for the measurement; with ``--local gmres``
the solver's path is unchanged. The compiled kernels ``jacobian_stencils`` and ``reynolds_rows``
are also timed per call (the first update of a process includes their compile where numba's
cache is cold).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import time_calls  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.elasticity import DeformationOperator, time_work_unit  # noqa: E402
from hipwear.lubrication import ehl, kernels  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402

PARTS = ("gmres", "product", "deformation", "preconditioner")
# compiled kernels timed per call (called from Python, so a wrapper on the module sees them)
KERNELS = ("jacobian_stencils", "reynolds_rows")


def _zero() -> dict:
    c = {f"{kind} {p}": 0.0 for kind in ("global", "local") for p in PARTS}
    c.update({"global iterations": 0, "local iterations": 0, "global solves": 0,
              "local solves": 0, "deformations": 0})
    for name in ("factorisation", *KERNELS):
        c[f"{name} calls"] = 0
        c[f"{name} s"] = 0.0
    return c


def instrument(counts: dict, local_mode: str) -> None:
    """Patch the solver's view of GMRES, the deformation operator and the solves."""
    where = [None]  # "global" / "local" while inside that GMRES, else None
    call0 = DeformationOperator.__call__

    def deform(self, *args, **kw):
        counts["deformations"] += 1
        if where[0] is None:
            return call0(self, *args, **kw)
        t0 = time.perf_counter()
        try:
            return call0(self, *args, **kw)
        finally:
            counts[f"{where[0]} deformation"] += time.perf_counter() - t0

    gmres0 = ehl.krylov.gmres

    def gmres(matvec, b, psolve=None, **kw):
        kind = where[0] or "global"

        def mv(x):
            t0 = time.perf_counter()
            try:
                return matvec(x)
            finally:
                counts[f"{kind} product"] += time.perf_counter() - t0

        def ps(x):
            t0 = time.perf_counter()
            try:
                return psolve(x)
            finally:
                counts[f"{kind} preconditioner"] += time.perf_counter() - t0

        prev, where[0] = where[0], kind
        t0 = time.perf_counter()
        try:
            sol = gmres0(mv, b, ps, **kw)
        finally:
            counts[f"{kind} gmres"] += time.perf_counter() - t0
            where[0] = prev
        counts[f"{kind} iterations"] += sol.iterations
        return sol

    def tagged(kind, f0):
        """``f0`` counted as a ``kind`` solve, the GMRES calls inside it booked to ``kind``."""
        def f(self, *args, **kw):
            counts[f"{kind} solves"] += 1
            prev, where[0] = where[0], kind
            try:
                return f0(self, *args, **kw)
            finally:
                where[0] = prev
        return f

    def local_direct(self, cells, matvec_rows, jac, bk, s_l, s_h, rey, cav, con, rhs, rtol):
        # the local system solved with its truncated matrix alone: no GMRES, no products
        counts["local solves"] += 1
        n = self.n
        m_loc, e_loc = self._local_matrix(jac, bk, s_l, s_h, rey, cav, con, cells)
        g_loc = np.ascontiguousarray(self.area_n[:, cells])
        pc = ehl._Preconditioner(m_loc, e_loc, g_loc, factor=local_mode)
        if not pc.ok:
            pc = ehl._Preconditioner(m_loc, e_loc, g_loc)
        self.local_factorizations += 1
        y = pc.solve(np.concatenate([rhs[:n][cells], rhs[n:]]))
        x = np.zeros(n + 3)
        x[cells] = y[:len(cells)]
        x[n:] = y[len(cells):]
        return x, 1, 0

    def add(key):
        def f(seconds):
            counts[f"{key} calls"] += 1
            counts[f"{key} s"] += seconds
        return f

    time_calls(ehl.EHLSolver, "_build_truncated", add("factorisation"))
    for name in KERNELS:
        time_calls(kernels, name, add(name))
    DeformationOperator.__call__ = deform
    ehl.krylov.gmres = gmres
    ehl.EHLSolver._local_solve = (tagged("local", ehl.EHLSolver._local_solve)
                                  if local_mode == "gmres" else local_direct)
    ehl.EHLSolver._global_solve = tagged("global", ehl.EHLSolver._global_solve)


def table(c: dict, wu: float) -> list[str]:
    out = [f"    {'per iteration':<16} {'iterations':>10} {'total':>8} {'product':>16} "
           f"{'(deformation)':>16} {'preconditioner':>16} {'GMRES own':>16}"]
    for kind in ("global", "local"):
        its = c[f"{kind} iterations"]
        if not its:
            continue
        tot = c[f"{kind} gmres"]
        prod, dfm, pre = (c[f"{kind} {p}"] for p in ("product", "deformation",
                                                      "preconditioner"))
        own = tot - prod - pre

        cells = [f"{1e3 * s / its:6.2f} ms {s / its / wu:4.2f} WU" for s in (prod, dfm, pre, own)]
        out.append(f"    {kind:<16} {its:>10} {tot:7.1f}s " + " ".join(f"{x:>16}" for x in cells))
    return out


def _best(f, repeats: int):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _factor(a):
    """The LU as ``ehl._Preconditioner`` makes it: Mᵀ from M's CSR arrays, solved with "T"."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    at = sp.csc_matrix((a.data, a.indices, a.indptr), shape=a.shape[::-1])
    return spla.splu(at, permc_spec="MMD_AT_PLUS_A", **ehl._LU_OPTIONS)


def _compare_slot(z, k: int, b_seed: int) -> dict:
    """One stored matrix: its LU against the LU without its identity rows and columns."""
    import scipy.sparse as sp

    d, ind, ip = (z[f"precond.{k}.{a}"] for a in ("data", "indices", "indptr"))
    n = len(ip) - 1
    m = sp.csr_matrix((d, ind, ip), shape=(n, n))
    t_full, lu = _best(lambda: _factor(m), 3)
    b = np.random.default_rng(b_seed).standard_normal(n)
    s_full, x = _best(lambda: lu.solve(b, trans="T"), 10)
    first = ip[:-1].clip(max=len(d) - 1)
    ident = (np.diff(ip) == 1) & (ind[first] == np.arange(n)) & (d[first] == 1.0)
    r, c = np.flatnonzero(~ident), np.flatnonzero(ident)
    m_rr, m_rc = m[r][:, r].tocsr(), m[r][:, c].tocsr()
    t_red, lu_r = _best(lambda: _factor(m_rr), 3)

    def solve_reduced():
        y = np.empty(n)
        y[c] = b[c]
        y[r] = lu_r.solve(b[r] - m_rc @ b[c], trans="T")
        return y

    s_red, y = _best(solve_reduced, 10)
    return dict(slot=k, n=n, identity_fraction=float(ident.mean()),
                full_nnz=int(lu.L.nnz + lu.U.nnz), full_factor_s=t_full, full_solve_s=s_full,
                reduced_n=len(r), reduced_nnz=int(lu_r.L.nnz + lu_r.U.nnz),
                reduced_factor_s=t_red, reduced_solve_s=s_red,
                difference=float(np.abs(y - x).max() / np.abs(x).max()))


def identity_rows(path: str, slots: list[int]) -> list[dict]:
    """Full against reduced LU of stored whole-mesh matrices (``--identity-rows``)."""
    z = np.load(path, allow_pickle=False)
    rows = []
    for k in slots:
        row = _compare_slot(z, k, b_seed=k)
        rows.append(row)
        print(f"slot {k}: identity rows {row['identity_fraction']:.3f} of {row['n']}; whole LU "
              f"{row['full_nnz']:.3g} nonzeros, factorise {1e3 * row['full_factor_s']:.0f} ms,"
              f" solve {1e3 * row['full_solve_s']:.2f} ms | without them {row['reduced_n']} "
              f"unknowns, {row['reduced_nnz']:.3g} nonzeros, "
              f"{1e3 * row['reduced_factor_s']:.0f} ms, {1e3 * row['reduced_solve_s']:.2f} ms"
              f" | difference {row['difference']:.1e}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("state")
    ap.add_argument("--updates", type=int, default=2)
    ap.add_argument("--local", choices=("gmres", "lu", "ilu0"), default="gmres")
    ap.add_argument("--identity-rows", type=int, nargs="*", metavar="SLOT")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if a.identity_rows is not None:
        rows = identity_rows(a.state, a.identity_rows or [0, 20, 40, 60, 80])
        if a.json:
            with open(a.json, "w") as f:
                json.dump(rows, f, indent=1)
        return 0
    state = load_checkpoint(a.state)
    n_theta, n_phi = state.w_cup.shape
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n_theta,
                                             "numerics.n_phi": n_phi})
    counts = _zero()
    instrument(counts, a.local)
    sim = Simulation(build_model(sc), processes=False)
    rows = []
    try:
        for _ in range(a.updates):
            counts.update(_zero())
            t0 = time.perf_counter()
            state = sim.step(state)
            wall = time.perf_counter() - t0
            r = state.records[-1]
            wu = time_work_unit(n_theta, n_phi, repeats=50)
            row = dict(counts, update=state.updates_done, local=a.local, wall_s=wall,
                       steps=r["steps_solved"], cup_volume=r["cup_volume"], work_unit_s=wu)
            rows.append(row)
            print(f"update {state.updates_done} (local steps: {a.local}): {wall:.1f} s = "
                  f"{wall / wu:.3g} WU, {r['steps_solved']} steps, {counts['deformations']}"
                  f" deformations, {counts['global solves']} global / {counts['local solves']}"
                  f" local solves, {counts['factorisation calls']} factorisations "
                  f"({counts['factorisation s']:.1f} s); cup {r['cup_volume']:.8e} m³; "
                  f"work unit {1e3 * wu:.3f} ms", flush=True)
            print("\n".join(table(counts, wu)), flush=True)
            per_call = {k: 1e3 * counts[f"{k} s"] / max(1, counts[f"{k} calls"]) for k in KERNELS}
            print("    kernels: " + ", ".join(f"{k} {counts[f'{k} calls']} calls {per_call[k]:.3f}"
                                           f" ms a call" for k in KERNELS), flush=True)
            if a.json:
                with open(a.json, "w") as f:
                    json.dump(rows, f, indent=1)
    finally:
        sim.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
