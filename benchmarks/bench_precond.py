"""What the Krylov iterations of an EHL step are made of: preconditioner variants on a re-run
ProSim cycle (paper joint and gait), GMRES iterations per Newton iteration.

    python benchmarks/bench_precond.py [--n 32] [--variants chained,fresh,...]

A periodic cycle is run once (cold); then the same cycle is re-run twice, on surfaces 1 and
2 nm apart, each warm-started from the cycle before, and the second re-run is measured, with
each preconditioner variant:

- ``chained``    the sparse preconditioner (5-point Reynolds + truncated film derivative × K,
                 radius 1) made when needed and carried from step to step, refreshed after
                 20 GMRES iterations (``step_preconditioners = False``)
- ``slots``      the same, one stored per instant of the cycle (the default since session 3)
- ``fresh``      the sparse preconditioner refactorised at every Newton iteration
- ``exact``      the exact Jacobian (dense, full K), chained and refreshed like ``chained``
- ``exact-fresh`` the exact Jacobian refactorised at every Newton iteration (the floor: 1)
- ``S-fresh``    dense full K only on the elastically coupled Reynolds rows and the contact
                 rows (the set S), 5-point elsewhere, fresh
- ``distributive`` the distributive preconditioner (trunc(J R), R the Laplacian on the
                 coupled columns; ``SolverSettings.preconditioner``), one per instant;
                 ``distributive-fresh`` refactorised at every Newton iteration
- ``2L-b``       ``fresh`` plus a multiplicative coarse correction on b×b block aggregates of
                 S with the full kernel (Galerkin, rectangle sums of K); ``2L-1`` is exact on S
- ``2La-b``      the same correction added (additive two-level: no extra product)
- ``2Lb-b``      multiplicative, bilinear hats of half-width b on the coarse nodes in S
                 (prolongation masked to S; Galerkin with the full kernel); ``2Lb-1`` = ``2L-1``
- ``d2L-b``, ``d2Lb-b``  ``2L-b`` and ``2Lb-b`` on the distributive fine preconditioner

The multiplicative variants cost one more Jacobian product per application (the residual
after the coarse correction): ``matvecs/step`` counts it.

Dense variants are O(n³): keep n ≤ 32. Not a timing benchmark: it counts iterations.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.lubrication.cycle import run_cycle, run_periodic_cycle  # noqa: E402
from hipwear.model import build_model, cycle_settings  # noqa: E402


class _Dense:
    """LU of a dense approximate Jacobian, bordered with the load rows (as ehl._Preconditioner)."""

    def __init__(self, m_pp, e_cols, g_rows):
        self.lu = sla.lu_factor(m_pp)
        self.x_e = sla.lu_solve(self.lu, e_cols)
        self.g = g_rows
        self.s_inv = np.linalg.pinv(-g_rows @ self.x_e, rcond=1e-12)
        self.n = m_pp.shape[0]

    def solve(self, r):
        z = sla.lu_solve(self.lu, r[:self.n])
        y = self.s_inv @ (r[self.n:] - self.g @ z)
        return np.concatenate([z - self.x_e @ y, y])


class _TwoLevel:
    """Coarse Galerkin correction (block aggregates or bilinear hats on S, full kernel), then
    the fine (sparse) preconditioner on the residual; ``additive``: the two added."""

    def __init__(self, solver, fine, jac, s_l, s_h, rey, cav, con, coupled, b,
                 additive=False, bilinear=False):
        self.baseline = None  # EHLSolver._aged
        self.additive = additive
        nt, nph = solver.grid.shape
        n = nt * nph
        self.solver, self.fine, self.jac = solver, fine, jac
        self.s_l, self.s_h, self.rey, self.cav = s_l, s_h, rey, cav
        k = solver.kernel
        ii, jj = solver._offset_i, solver._offset_j
        s_set = (rey & coupled) | con
        build = self._bilinear if bilinear else self._blocks
        self.P, rect = build(k, nt, nph, ii, jj, s_set, b)  # rect(x): (K P)[x, :]
        nc = self.P.shape[1]
        ap = (jac.a @ self.P).toarray()
        jp = np.where(rey[:, None], -s_l[:, None] * ap, 0.0) + np.where(
            cav[:, None], self.P.toarray(), 0.0)
        rows = np.nonzero(rey & coupled)[0]
        bs = jac.b[rows]
        x = np.unique(bs.indices)
        jp[rows] += -s_l[rows, None] * (bs[:, x] @ rect(ii[x][:, None], jj[x][:, None]))
        rc = np.nonzero(con)[0]
        jp[rc] = s_h * rect(ii[rc][:, None], jj[rc][:, None])
        nrm = solver.normals_flat.T
        e_cols = (s_l * rey)[:, None] * (jac.b @ nrm) - s_h * con[:, None] * nrm
        jc = np.zeros((nc + 3, nc + 3))
        jc[:nc, :nc] = self.P.T @ jp
        jc[:nc, nc:] = self.P.T @ e_cols
        jc[nc:, :nc] = solver.area_n @ self.P
        self.lu = sla.lu_factor(jc)
        self.nc, self.n = nc, n

    extra_products = 0

    @staticmethod
    def _blocks(k, nt, nph, ii, jj, s_set, b):
        """Piecewise-constant P on the b×b blocks that meet S, and Σ_block K by a
        summed-area table."""
        n = nt * nph
        sat = np.zeros((k.shape[0] + 1, k.shape[1] + 1))
        sat[1:, 1:] = k.cumsum(0).cumsum(1)
        nbj = (nph + b - 1) // b
        blk = (ii // b) * nbj + jj // b
        blocks = np.unique(blk[s_set])
        nc = len(blocks)
        bmap = -np.ones(blk.max() + 1, int)
        bmap[blocks] = np.arange(nc)
        col = bmap[blk]
        inb = col >= 0
        P = sp.csr_matrix((np.ones(inb.sum()), (np.nonzero(inb)[0], col[inb])),
                          shape=(n, nc))
        a0 = (blocks // nbj) * b
        a1 = np.minimum(a0 + b, nt)
        b0 = (blocks % nbj) * b
        b1 = np.minimum(b0 + b, nph)

        def rect(xi, xj):  # Σ over block J of K(x − j), by the summed-area table
            r0 = nt - 1 + xi - (a1 - 1)
            r1 = nt - 1 + xi - a0
            c0 = nph - 1 + xj - (b1 - 1)
            c1 = nph - 1 + xj - b0
            return sat[r1 + 1, c1 + 1] - sat[r0, c1 + 1] - sat[r1 + 1, c0] + sat[r0, c0]

        return P, rect

    @staticmethod
    def _bilinear(k, nt, nph, ii, jj, s_set, b):
        """Bilinear hats of half-width b on the coarse nodes (every b-th cell) that are cells
        of S, masked to S, and K P column by column from the kernel."""
        n = nt * nph
        w1 = 1.0 - np.abs(np.arange(-b + 1, b)) / b  # 2b − 1 weights
        hat = np.outer(w1, w1)
        cn_i = np.arange(0, nt, b)
        cn_j = np.arange(0, nph, b)
        rows, cols, vals = [], [], []
        s2 = s_set.reshape(nt, nph)
        c_of = {}
        for a in cn_i:
            for c in cn_j:
                i0, i1 = max(a - b + 1, 0), min(a + b, nt)
                j0, j1 = max(c - b + 1, 0), min(c + b, nph)
                blockS = s2[i0:i1, j0:j1]
                if not s2[a, c]:  # nodes on S only: P is the identity on them, so full rank
                    continue
                col = c_of.setdefault((a, c), len(c_of))
                wi = hat[i0 - a + b - 1:i1 - a + b - 1, j0 - c + b - 1:j1 - c + b - 1]
                fi, fj = np.nonzero(blockS)
                rows.append((fi + i0) * nph + fj + j0)
                cols.append(np.full(len(fi), col))
                vals.append(wi[fi, fj])
        nc = len(c_of)
        P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, nc))
        P.sum_duplicates()
        pc = P.tocsc()

        def kp(xi, xj):  # (K P)[x, c] = Σ_f P[f, c] K(x − f), column by column
            xi = np.asarray(xi).ravel()
            xj = np.asarray(xj).ravel()
            out = np.zeros((len(xi), nc))
            for c in range(nc):
                f = pc.indices[pc.indptr[c]:pc.indptr[c + 1]]
                w = pc.data[pc.indptr[c]:pc.indptr[c + 1]]
                out[:, c] = k[nt - 1 + xi[:, None] - ii[f][None, :],
                              nph - 1 + xj[:, None] - jj[f][None, :]] @ w
            return out

        return P, kp

    def _jmul(self, x):
        _TwoLevel.extra_products += 1
        sv, n = self.solver, self.n
        dp, de = x[:n], x[n:]
        dh = sv.deform(dp.reshape(sv.grid.shape)).ravel() - de @ sv.normals_flat
        out = np.empty(n + 3)
        rr = -self.s_l * (self.jac.a @ dp + self.jac.b @ dh)
        out[:n] = np.where(self.rey, rr, np.where(self.cav, dp, self.s_h * dh))
        out[n:] = sv.area_n @ dp
        return out

    def solve(self, r):
        y = sla.lu_solve(self.lu, np.concatenate([self.P.T @ r[:self.n], r[self.n:]]))
        z1 = np.concatenate([self.P @ y[:self.nc], y[self.nc:]])
        if self.additive:
            z = self.fine.solve(r)
            z[:self.n] += z1[:self.n]
            return z
        return z1 + self.fine.solve(r - self._jmul(z1))


def _dense_builder(solver, only_coupled: bool):
    nt, nph = solver.grid.shape
    ii, jj = solver._offset_i, solver._offset_j
    kd = solver.kernel[nt - 1 + ii[:, None] - ii[None, :], nph - 1 + jj[:, None] - jj[None, :]]

    def build(jac, coupled, s_l, s_h, rey, cav, con):
        sel = rey & coupled if only_coupled else rey
        r = jac.a.toarray()
        r[sel] += jac.b.toarray()[sel] @ kd
        m = np.zeros((solver.n, solver.n))
        m[rey] = -s_l[rey, None] * r[rey]
        m[cav, np.nonzero(cav)[0]] = 1.0
        m[con] = s_h * kd[con]
        nrm = solver.normals_flat.T
        e_cols = (s_l * rey)[:, None] * (jac.b @ nrm) - s_h * con[:, None] * nrm
        solver.factorizations += 1
        return _Dense(m, e_cols, solver.area_n)

    return build


def measure(n: int, variant: str) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    m = build_model(sc)
    s = m.samples
    solver = m.solver
    cyc = run_periodic_cycle(solver, s.load, s.omega, s.dt, m.h_static(), m.cold,
                             settings=cycle_settings(sc))
    solver.reset()
    solver.settings = dataclasses.replace(
        solver.settings, step_preconditioners=variant in ("slots", "distributive"),
        preconditioner="distributive" if variant.startswith("distributive") else "truncated")
    sparse_build = solver._build_preconditioner
    if variant in ("exact", "exact-fresh"):
        solver._build_preconditioner = _dense_builder(solver, only_coupled=False)
    elif variant == "S-fresh":
        solver._build_preconditioner = _dense_builder(solver, only_coupled=True)
    elif variant.startswith(("2L-", "2La-", "d2L-", "2Lb-", "d2Lb-")):
        b = int(variant.split("-")[1])
        if variant.startswith(("d2L-", "d2Lb-")):
            solver.settings = dataclasses.replace(solver.settings,
                                                  preconditioner="distributive")

        def build(jac, coupled, s_l, s_h, rey, cav, con):
            fine = sparse_build(jac, coupled, s_l, s_h, rey, cav, con)
            return _TwoLevel(solver, fine, jac, s_l, s_h, rey, cav, con, coupled, b,
                             additive=variant.startswith("2La-"),
                             bilinear=variant.startswith(("2Lb-", "d2Lb-")))

        solver._build_preconditioner = build
    if variant.endswith("fresh") or variant.startswith(("2L-", "2La-", "d2L-", "2Lb-", "d2Lb-")):
        solve = solver.solve
        solver.solve = lambda inp, p0, e0, dry=False, reuse_preconditioner=True, slot=None: \
            solve(inp, p0, e0, dry=dry, reuse_preconditioner=False)
    # a first re-run on surfaces 1 nm apart fills the slots (and leaves the chained
    # preconditioner where the cycle ends); the second, 1 nm further, is measured
    cyc = run_cycle(solver, s.load, s.omega, s.dt, m.h_static() + 1e-9, m.cold, cyc)
    f0 = solver.factorizations
    x0 = _TwoLevel.extra_products
    again = run_cycle(solver, s.load, s.omega, s.dt, m.h_static() + 2e-9, m.cold, cyc)
    newton = float(again.iterations.sum())
    return {"variant": variant, "n": n, "newton_per_step": newton / again.n_steps,
            "gmres_per_newton": float(again.linear_iterations.sum()) / newton,
            "matvecs_per_step": float(again.matvecs.mean())
            + (_TwoLevel.extra_products - x0) / again.n_steps,
            "factorizations": solver.factorizations - f0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--variants", default="chained,slots,fresh,distributive,"
                                          "distributive-fresh,exact,exact-fresh,S-fresh,"
                                          "2L-4,2L-2,2L-1")
    a = ap.parse_args()
    print(f"{'variant':>12} {'Newton/step':>12} {'GMRES/Newton':>13} {'matvecs/step':>13} "
          f"{'factorisations':>15}   (re-run ProSim cycle, {a.n}², 100 steps)")
    for v in a.variants.split(","):
        r = measure(a.n, v)
        print(f"{v:>12} {r['newton_per_step']:12.2f} {r['gmres_per_newton']:13.2f} "
              f"{r['matvecs_per_step']:13.2f} {r['factorizations']:15d}", flush=True)


if __name__ == "__main__":
    main()
