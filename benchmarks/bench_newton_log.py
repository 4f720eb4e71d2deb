"""Every GMRES solve of one wear update, step by step: where a later update's Newton
iterations go.

    python benchmarks/bench_newton_log.py CKPT [--size 256] [--solver FIELD=VALUE,...]
        [--slow 0.5] [--json FILE]

Solves the update after the checkpoint ``CKPT`` (a ``state.npz`` of ``bench_run.py
--checkpoint`` of the ``paper`` preset at ``--size``²) in this process (the segments one after
the other, the same result as a run's two processes, bit for bit), with ``SolverSettings``
fields set by ``--solver`` for a variant. Every GMRES call is recorded (global: the whole
mesh with the stored preconditioner; local: the cells of a local Newton step), with its
relative tolerance, iterations and seconds, and every Newton step with its residual history
and the cell of its largest residual after each evaluation (branch, pressure, film).

Printed: the update's counts (steps, Newton iterations, local steps, factorisations,
deformation evaluations), the global and local GMRES calls and iterations (the global ones
also by their tolerance), the GMRES iterations spent after a step's residual was within 10×
the tolerance, and the steps that took longer than ``--slow`` seconds, each with its residual
history and its calls (``G``: global, ``L<cells>``: local, ``:log10 rtol/iterations``).
Compare variants by the counts: a global iteration costs ≈ 6.7 WU at 256² and a local one
≈ 2.3 WU (session 38), and the seconds move with the host from hour to hour. The
instrumentation wraps the solver's calls; what they compute is unchanged.

Session 40's runs are in ``benchmarks/results/newton_log_session40.txt``, session 41's (the
new default) in ``newton_log_session41.txt``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from collections import Counter

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import solver_fields  # noqa: E402

import hipwear.lubrication.ehl as ehl  # noqa: E402
from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402


def _branch(phi_a: float, p: float, c: float) -> str:
    return "cav" if p <= min(phi_a, c) else ("rey" if phi_a <= c else "con")


def bench(state_file: str, n: int, solver: dict) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    model = build_model(sc)
    if solver:
        model.solver.settings = dataclasses.replace(model.solver.settings, **solver)
    sim = Simulation(model, processes=False)
    calls: list[tuple] = []  # (unknowns, rtol, iterations, converged, seconds)
    evals: list[tuple] = []  # (calls so far, i, j, phi/p_max, branch, p, h)
    steps: list[dict] = []
    gmres0 = ehl.krylov.gmres

    def gmres(matvec, b, psolve=None, rtol=1e-6, restart=60, maxiter=200):
        t0 = time.perf_counter()
        r = gmres0(matvec, b, psolve, rtol=rtol, restart=restart, maxiter=maxiter)
        calls.append((int(b.shape[0]), float(rtol), int(r.iterations), bool(r.converged),
                      time.perf_counter() - t0))
        return r

    solver_ = model.solver
    evaluate0, solve0 = solver_._evaluate, solver_.solve

    def evaluate(inp, p, e, ut, up, speed, scales, film=None):
        r = evaluate0(inp, p, e, ut, up, speed, scales, film=film)
        phi = r["phi"]
        k = int(np.argmax(np.abs(phi)))
        i, j = np.unravel_index(k, phi.shape)
        evals.append((len(calls), int(i), int(j), float(phi.flat[k]) / max(float(p.max()), 1.0),
                      _branch(float(r["a"].flat[k]), float(p.flat[k]), float(r["c"].flat[k])),
                      float(p.flat[k]), float(r["h"].flat[k])))
        return r

    def solve(*a, **kw):
        c0, e0 = len(calls), len(evals)
        r = solve0(*a, **kw)
        steps.append(dict(calls=[c0, len(calls)], evals=[e0, len(evals)],
                          newton=r.iterations, local=r.local_iterations,
                          factorizations=r.factorizations, matvecs=r.matvecs,
                          seconds=r.seconds, history=list(r.residual_history)))
        return r

    ehl.krylov.gmres = gmres
    solver_._evaluate, solver_.solve = evaluate, solve
    try:
        st = load_checkpoint(state_file)
        t0 = time.perf_counter()
        st = sim.step(st)
        seconds = time.perf_counter() - t0
    finally:
        ehl.krylov.gmres = gmres0
        sim.close()
    rec = st.records[-1]
    return dict(n=n, solver=solver, update=st.updates_done, seconds=seconds,
                steps_solved=rec["steps_solved"], cup_volume=rec["cup_volume"],
                tolerance=solver_.settings.pressure_tolerance,
                calls=calls, evals=evals, steps=steps)


def report(x: dict, slow: float) -> list[str]:
    N = x["n"] ** 2 + 3
    calls, steps = x["calls"], x["steps"]
    glob = [c for c in calls if c[0] == N]
    loc = [c for c in calls if c[0] != N]
    by_rtol, its_rtol = Counter(), Counter()
    for c in glob:
        key = round(math.log10(c[1]), 1)
        by_rtol[key] += 1
        its_rtol[key] += c[2]
    tail_its = tail_global = 0
    for s in steps:
        k = next((i for i, h in enumerate(s["history"]) if h < 10 * x["tolerance"]), None)
        if k is not None:
            tail = calls[s["calls"][0]:s["calls"][1]][k:]
            tail_its += sum(c[2] for c in tail)
            tail_global += sum(c[2] for c in tail if c[0] == N)
    out = [
        f"{x['n']}², update {x['update']} from the checkpoint ({x['solver'] or 'the default'}): "
        f"{x['seconds']:.1f} s with the restore, {sum(s['seconds'] for s in steps):.1f} s in "
        f"steps; {x['steps_solved']} steps, cup {x['cup_volume']:.10e} m³",
        f"  Newton {sum(s['newton'] for s in steps)}, local steps "
        f"{sum(s['local'] for s in steps)}, factorisations "
        f"{sum(s['factorizations'] for s in steps)}, deformations (products and evaluations) "
        f"{sum(s['matvecs'] for s in steps)}",
        f"  global GMRES {len(glob)} calls, {sum(c[2] for c in glob)} iterations; local "
        f"{len(loc)} calls, {sum(c[2] for c in loc)} iterations; after the residual was "
        f"within 10× the tolerance: {tail_its} iterations ({tail_global} global)",
        "  global by log10 rtol (calls, iterations): "
        + ", ".join(f"{k}: {by_rtol[k]}/{its_rtol[k]}" for k in sorted(by_rtol)),
    ]
    for i, s in enumerate(steps):
        if s["seconds"] < slow:
            continue
        out.append(f"  step {i}: {s['seconds']:.2f} s, {s['newton']} Newton, "
                   f"{s['factorizations']} factorisations; residual "
                   + " ".join(f"{h:.0e}" for h in s["history"]))
        out.append("     " + " ".join(
            f"{'G' if c[0] == N else 'L' + str(c[0] - 3)}:{math.log10(c[1]):.1f}/{c[2]}"
            for c in calls[s["calls"][0]:s["calls"][1]]))
        evals = x["evals"][s["evals"][0]:s["evals"][1]]
        if evals and s["newton"] > 4:  # where a long step's largest residual sat at the end
            out.append("     largest residual, last evaluations: " + "; ".join(
                f"({e[1]},{e[2]}) {e[4]} p {e[5]:.1e} Pa h {e[6] * 1e9:.0f} nm"
                for e in evals[-6:]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("state", help="a checkpoint (state.npz) of the paper preset at --size²")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--solver", default="", help="SolverSettings fields, e.g. local_tail=0")
    ap.add_argument("--slow", type=float, default=0.5,
                    help="list the steps that took longer than this (s)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    solver, _ = solver_fields(a.solver, "--solver")
    x = bench(a.state, a.size, solver)
    print("\n".join(report(x, a.slow)))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(x, fh)


if __name__ == "__main__":
    try:
        main()
    except ehl.ConvergenceError as exc:
        raise SystemExit(f"bench_newton_log: {exc}") from exc
