"""Where the warm start of the first cycle after a wear update is off, and what it costs.

    python benchmarks/bench_update_start.py [--size 64] [--update 12] [--json FILE]

Runs a ``paper``-preset wear run (the paper's numerics) on a ``--size``² mesh up to update
``--update`` and records each step solved in that update's first cycle:

* the residual its warm start begins from (``residual_history[0]``: max |Φ| / p_ref, or the
  load residual where that is larger) and the Newton iterations the step takes;
* the start's pressure error ``e = (p − p_start) / p_ref`` (the converged pressure minus the
  extrapolated warm start): the cells where |e| > 1e-3, where its maximum sits (p / p_max
  and the film there);
* the part of ``e`` that block means over 2×2 and 4×4 cells do not hold, in the max and L2
  norms. A small part says that the error is smooth: a correction computed on a mesh 2× or
  4× coarser would remove most of it.

The last lines give the Newton iterations per step by the start residual's decade. Against the
1e-6 tolerance a start at 1e-2 costs two iterations at 128², and so does one below 1e-3
(``benchmarks/results/update_start.txt``; NOTES.md, session 16, has the residual histories).
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation  # noqa: E402


def _not_block_mean(err: np.ndarray, b: int) -> tuple[float, float]:
    """(max, L2) of ``err`` minus its b×b block means, relative to ``err``'s own norms."""
    nt, nph = err.shape
    c = err[: nt // b * b, : nph // b * b].reshape(nt // b, b, nph // b, b).mean(axis=(1, 3))
    rest = err.copy()
    rest[: nt // b * b, : nph // b * b] -= np.kron(c, np.ones((b, b)))
    return (float(np.abs(rest).max() / max(np.abs(err).max(), 1e-300)),
            float(np.linalg.norm(rest) / max(np.linalg.norm(err), 1e-300)))


def bench(n: int, update: int) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    m = build_model(sc)
    sim = Simulation(m)
    solver = m.solver
    rows: list[dict] = []
    recording = [False]
    solve = solver.solve

    def recorded(inp, p0, e0, *args, **kw):  # instrumentation only: the solve is unchanged
        sol = solve(inp, p0, e0, *args, **kw)
        if recording[0] and not kw.get("dry", False):
            p_start = np.maximum(np.asarray(p0, float), 0.0)
            p_ref = max(float(p_start.max()),
                        float(np.linalg.norm(inp.load)) / float(solver.geom.area.sum()))
            err = (sol.p - p_start) / p_ref
            k = np.unravel_index(np.argmax(np.abs(err)), err.shape)
            r2, r4 = _not_block_mean(err, 2), _not_block_mean(err, 4)
            rows.append({"slot": kw.get("slot"), "load_N": float(np.linalg.norm(inp.load)),
                         "start_residual": float(sol.residual_history[0]),
                         "newton": int(sol.iterations),
                         "cells_err_above_1e-3": int((np.abs(err) > 1e-3).sum()),
                         "err_max": float(np.abs(err).max()),
                         "p_at_err_max": float(sol.p[k] / sol.p.max()),
                         "h_at_err_max_nm": float(sol.h[k] * 1e9),
                         "not_2x2_max": r2[0], "not_2x2_l2": r2[1],
                         "not_4x4_max": r4[0], "not_4x4_l2": r4[1]})
        return sol

    solver.solve = recorded
    st = sim.initial_state()
    while st.updates_done < update:
        recording[0] = st.updates_done == update - 1
        st = sim.step(st)
    first = rows[:len(m.samples.load)]  # the update's first cycle (the re-runs follow it)
    col = {key: np.array([r[key] for r in first]) for key in first[0]}
    med = {key: float(np.median(v)) for key, v in col.items() if key != "slot"}
    return {"n": n, "update": update, "steps_in_update": st.records[-1]["steps_solved"],
            "newton_per_step": float(col["newton"].mean()), "median": med, "steps": first}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--update", type=int, default=12, help="the update whose first cycle "
                    "is recorded (≥ 3: its warm start is extrapolated from two cycles)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    if a.update < 3:
        raise SystemExit(f"--update = {a.update}; must be ≥ 3 (the warm start of updates 1 "
                         f"and 2 is not extrapolated)")
    x = bench(a.size, a.update)
    md = x["median"]
    print(f"{a.size}², update {a.update}: {x['steps_in_update']} steps solved; first cycle "
          f"{x['newton_per_step']:.2f} Newton iterations per step")
    print(f"  medians over its steps: start residual {md['start_residual']:.2e}; start "
          f"pressure error {md['err_max']:.2e} (max), {md['cells_err_above_1e-3']:.0f} cells "
          f"above 1e-3, its maximum at p = {md['p_at_err_max']:.2f} p_max, h = "
          f"{md['h_at_err_max_nm']:.0f} nm")
    print(f"  not held by 2×2 block means: {md['not_2x2_max']:.2f} (max), "
          f"{md['not_2x2_l2']:.2f} (L2); by 4×4: {md['not_4x4_max']:.2f}, "
          f"{md['not_4x4_l2']:.2f}")
    print("  Newton iterations per step by start residual:")
    start = np.array([r["start_residual"] for r in x["steps"]])
    newton = np.array([r["newton"] for r in x["steps"]])
    for lo, hi in ((0, 1e-3), (1e-3, 1e-2), (1e-2, 1e-1), (1e-1, np.inf)):
        sel = (start >= lo) & (start < hi)
        if sel.any():
            print(f"    [{lo:.0e}, {hi:.0e}): {sel.sum():3d} steps, {newton[sel].mean():.2f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(x, fh, indent=1)


if __name__ == "__main__":
    main()
