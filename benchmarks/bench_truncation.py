"""The preconditioner's truncation radius against the mesh: a ProSim cycle of the paper's joint
from the coarse-to-fine start, then the warm cycle after a 1 nm surface change, per radius.

    python benchmarks/bench_truncation.py [--sizes 128,256] [--radii 1,2,3] [--json FILE]

Reported per mesh and radius: the work unit, the first (periodic) cycle as ``hipwear cycle``
solves it and the warm cycle, in seconds; the warm cycle's Krylov products per step, Newton
iterations per step and GMRES iterations per Newton iteration; the mean factor entries
(L + U) of the stored preconditioners; the minimum film (the radii must agree to the
solver's tolerance). This is what ``ehl.truncation_for`` was chosen from (session 15).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.elasticity import time_work_unit  # noqa: E402
from hipwear.lubrication.cycle import run_periodic_cycle  # noqa: E402
from hipwear.model import build_model, cycle_settings  # noqa: E402
from hipwear.simulation import first_cycle  # noqa: E402


def bench(n: int, radius: int) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    wu = time_work_unit(n, n, repeats=30)
    m = build_model(sc)
    m.solver.settings = dataclasses.replace(m.solver.settings, truncation=radius)
    s = m.samples
    t0 = time.perf_counter()
    cyc = first_cycle(m)  # the coarser meshes keep their own default radius
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    warm = run_periodic_cycle(m.solver, s.load, s.omega, s.dt, m.h_static() + 1e-9, m.cold,
                              previous=cyc, settings=cycle_settings(sc))
    t_warm = time.perf_counter() - t0
    slots = m.solver._slots.values()
    return {"n": n, "radius": radius, "work_unit_s": wu, "first_cycle_s": t_first,
            "first_cycles": cyc.cycles, "warm_cycle_s": t_warm,
            "warm_products_per_step": float(np.mean(warm.matvecs)),
            "warm_newton_per_step": float(np.mean(warm.iterations)),
            "warm_gmres_per_newton": float(warm.linear_iterations.sum()
                                           / max(warm.iterations.sum(), 1)),
            "lu_entries": float(np.mean([p.lu.L.nnz + p.lu.U.nnz for p in slots])),
            "h_min_nm": float(warm.h_min.min() * 1e9)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="128,256")
    ap.add_argument("--radii", default="1,2,3")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    print(f"{'n':>5} {'r':>2} {'WU ms':>7} {'first cycle':>14} {'warm cycle':>11} "
          f"{'products':>9} {'Newton':>7} {'GMRES/N':>8} {'LU entries':>11} {'h_min nm':>9}")
    rows = []
    for n in (int(x) for x in a.sizes.split(",")):
        for r in (int(x) for x in a.radii.split(",")):
            x = bench(n, r)
            rows.append(x)
            print(f"{n:>5} {r:>2} {x['work_unit_s'] * 1e3:7.3f} {x['first_cycle_s']:9.1f}s "
                  f"({x['first_cycles']}c) {x['warm_cycle_s']:10.1f}s "
                  f"{x['warm_products_per_step']:9.2f} {x['warm_newton_per_step']:7.2f} "
                  f"{x['warm_gmres_per_newton']:8.2f} {x['lu_entries']:11.3g} "
                  f"{x['h_min_nm']:9.3f}", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
