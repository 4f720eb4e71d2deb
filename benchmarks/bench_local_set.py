"""Where a local Newton step leaves its residual: inside its cells, or pushed outside them.

    python benchmarks/bench_local_set.py CKPT [--size 256] [--solver FIELD=VALUE,...]
        [--events 12]

Solves the update after the checkpoint ``CKPT`` (a ``state.npz`` of ``bench_run.py
--checkpoint`` of the ``paper`` preset at ``--size``²) in this process, as
``bench_newton_log.py`` does, with ``SolverSettings`` fields set by ``--solver``. At the first
``--events`` local steps taken near convergence (the iterate's residual between the tolerance
and 10× it, where session 41's log shows residuals that stay put for several local steps),
it prints the scaled residual max |Φ| / p_max (and its L2 norm) on the step's cells and on
the rest of the mesh: at the iterate, as the step's linear model predicts it (Φ + J x, the
exact Jacobian product of the step ``x``), and as it is after the full step. It also counts
the cells outside the step's set that the step pushed above the tolerance, with the least
ratio |diag(B K)| / |diag(A)| among them (the elastic coupling of their Reynolds rows, which
``SolverSettings.local_coupling`` compares) and their thickest film.

Session 43's runs are in ``benchmarks/results/local_set_session43.txt``: with
``local_coupling=0`` (the local set before session 43) the step solves its own rows to
≈ 5e-8 and the cells just outside, loaded cells of the contact, go from ≈ 1e-8 to 1–17e-6.
The instrumentation wraps the solver's calls; what they compute is unchanged.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import host, host_line, solver_fields  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402


def _norms(v: np.ndarray, mask: np.ndarray, p_ref: float) -> str:
    return f"max {np.abs(v[mask]).max() / p_ref:.2e} L2 {np.linalg.norm(v[mask]) / p_ref:.2e}"


def bench(state_file: str, n: int, solver: dict, events: int) -> list[str]:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    model = build_model(sc)
    if solver:
        model.solver.settings = dataclasses.replace(model.solver.settings, **solver)
    sim = Simulation(model, processes=False)
    s_ = model.solver
    tol = s_.settings.pressure_tolerance
    last: dict = {}
    lines: list[str] = []
    evaluate0, local0 = s_._evaluate, s_._local_solve

    def evaluate(inp, p, e, ut, up, speed, scales, film=None):
        r = evaluate0(inp, p, e, ut, up, speed, scales, film=film)
        last.update(args=(inp, p, e, ut, up, speed, scales), ev=r)
        return r

    def local_solve(cells, matvec_rows, jac, bk, s_l, s_h, rey, cav, con, rhs, rtol):
        out = local0(cells, matvec_rows, jac, bk, s_l, s_h, rey, cav, con, rhs, rtol)
        # the last evaluation is the iterate's (the Jacobian refresh evaluates nothing)
        inp, p, e, ut, up, speed, scales = last["args"]
        ev = last["ev"]
        p_ref = max(float(p.max()), 1.0)
        res = float(np.abs(ev["phi"]).max()) / p_ref
        if not (tol < res <= 10 * tol) or out[0] is None or len(lines) >= events:
            return out
        m = s_.n
        x = out[0]
        inside = np.zeros(m, bool)
        inside[cells] = True
        phi0 = ev["phi"].ravel()
        jx = np.empty(m)
        matvec_rows(x[:m].copy(), x[m:].copy(), jx)
        after = evaluate0(inp, np.maximum(p + x[:m].reshape(p.shape), 0.0), e + x[m:], ut, up,
                          speed, scales)
        phi1 = after["phi"].ravel()
        b_st = jac.b_st.reshape(len(jac.offsets_b), -1)
        bk_diag = np.dot(s_._kernel_row(jac.offsets_b), b_st).ravel()
        ratio = np.abs(bk_diag) / np.maximum(np.abs(jac.a_st[0].ravel()), 1e-300)
        pushed = (np.abs(phi1) / p_ref > tol) & ~inside
        h = ev["h"].ravel()
        lines.append(
            f"residual {res:.2e}, {len(cells)} cells, GMRES rtol {rtol:.3f} ({out[1]} its) | "
            f"iterate: cells {_norms(phi0, inside, p_ref)}, rest {_norms(phi0, ~inside, p_ref)}"
            f" | linear model: cells {_norms(phi0 + jx, inside, p_ref)}, rest "
            f"{_norms(phi0 + jx, ~inside, p_ref)} | after: cells {_norms(phi1, inside, p_ref)},"
            f" rest {_norms(phi1, ~inside, p_ref)} | pushed above the tolerance outside: "
            f"{int(pushed.sum())}"
            + (f" (coupling ratio ≥ {ratio[pushed].min():.1e}, h ≤ {h[pushed].max() * 1e9:.0f} nm)"
               if pushed.any() else ""))
        return out

    s_._evaluate, s_._local_solve = evaluate, local_solve
    try:
        sim.step(load_checkpoint(state_file))
    finally:
        sim.close()
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--solver", default="", help="SolverSettings fields, e.g. local_coupling=0")
    ap.add_argument("--events", type=int, default=12)
    args = ap.parse_args()
    fields, _ = solver_fields(args.solver, "--solver")
    print(host_line(host()))
    print(f"{args.size}², the update after {args.checkpoint}, solver {fields or 'default'}:")
    for line in bench(args.checkpoint, args.size, fields, args.events):
        print("  " + line)


if __name__ == "__main__":
    main()
